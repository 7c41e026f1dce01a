"""Self-contained HTML pages: plotly.js embedded once, no reference to anything outside the file.

:func:`page` assembles a page from sections; :func:`figure_html` turns a plotly figure into a
``<div>`` + inline script (plotly's JSON escapes ``<``, ``>`` and ``/``); :func:`safe_json` does
the same for our own JSON in ``<script>``. Every piece of text that may come from a user goes
through :func:`esc` (``html.escape``). The session report itself is :func:`session_report`.
"""

from __future__ import annotations

import html
import json
import math
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import plotly.io as pio
import plotly.offline

from app import __version__
from app.errors import VolmapError

PLOTLY_CONFIG = {"displaylogo": False, "responsive": True, "showSendToCloud": False,
                 "toImageButtonOptions": {"format": "png"}}

CSS = """
body { font-family: sans-serif; margin: 0 auto; max-width: 1400px; padding: 0 1.5em 3em;
       color: #222; }
h1 { margin-bottom: .2em; } h2 { border-bottom: 2px solid #ddd; padding-top: .6em; }
table { border-collapse: collapse; margin: .5em 0 1em; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.verdict { display: inline-block; padding: .3em .8em; border-radius: 4px; font-weight: bold;
           color: #fff; }
.pass { background: #2ca02c; } .fail { background: #d62728; } .none { background: #777; }
.undecided { background: #e08a00; }
.missing { color: #8a5a00; background: #fff6e0; border-left: 4px solid #e0a000;
           padding: .5em 1em; }
.note { color: #555; font-size: 13px; }
nav a { margin-right: 1em; } pre { white-space: pre-wrap; background: #f7f7f7; padding: .5em; }
img.print-still { display: none; }
@media print { canvas.has-print-still { display: none; } img.print-still { display: block; } }
"""

PRINT_STILLS = """<script type="text/javascript">
// A WebGL 3-D scene prints blank (plotly keeps no drawing buffer on a desktop browser): over the
// canvas of each drawn scene lies a still of its current view (the scene's own toImage: one
// redraw read back), shown only in print; the scene's titles and labels are SVG and print.
(function () {
  function still(gd) {
    var full = gd._fullLayout, ids = full && full._subplots && full._subplots.gl3d;
    (ids || []).forEach(function (id) {
      var scene = full[id] && full[id]._scene, canvas = scene && scene.glplot
        && scene.glplot.canvas;
      if (!canvas) return;
      var img = scene.container.querySelector("img.print-still");
      if (!img) {
        img = document.createElement("img");
        img.className = "print-still";
        img.alt = "the 3-D scene, as printed";
        scene.container.appendChild(img);
      }
      img.src = scene.toImage("png");
      img.style.cssText = "position: absolute; left: " + canvas.offsetLeft + "px; top: "
        + canvas.offsetTop + "px; width: " + canvas.clientWidth + "px; height: "
        + canvas.clientHeight + "px;";
      canvas.classList.add("has-print-still");
    });
  }
  function watch(gd) {
    var timer = null;
    function later() { clearTimeout(timer); timer = setTimeout(function () { still(gd); }, 200); }
    gd.on("plotly_afterplot", later);
    gd.on("plotly_relayout", later);
    later();
  }
  window.addEventListener("load", function () {
    Array.prototype.forEach.call(document.querySelectorAll(".plotly-graph-div"), function (gd) {
      if (gd.on) watch(gd);
    });
  });
})();
</script>
"""
"""Print stand-ins for the WebGL scenes (Chromium prints their canvas as one blank colour)."""

HEADER_KEYS = {"machine", "started", "operator", "notes", "plan", "software", "compensation"}
"""Session metadata the report's header shows (not repeated below it)."""
INTERRUPTIONS = {"interruption", "choice", "skip", "remeasure", "not_remeasured", "resume",
                 "fault", "abort", "beam_break", "pause", "std_limit"}


def esc(text) -> str:
    """HTML-escape anything (quotes too)."""
    return html.escape("" if text is None else str(text), quote=True)


def safe_json(obj) -> str:
    """JSON safe inside ``<script>``: no ``</script>``, ``<!--``, U+2028/9 can break out."""
    text = json.dumps(obj, ensure_ascii=False, allow_nan=False)
    for a, b in (("<", "\\u003c"), (">", "\\u003e"), ("&", "\\u0026"), ("/", "\\u002f"),
                 ("\u2028", "\\u2028"), ("\u2029", "\\u2029")):
        text = text.replace(a, b)
    return text


def figure_html(fig: dict, height: int | None = None) -> str:
    """A figure dict (reports/figures.py) as a ``<div>`` and the script that draws it, numpy
    arrays as plotly's typed arrays (base64), the figure not validated again (its builders
    write plotly's JSON; tests/test_report_figures.py validates them)."""
    h = height or fig["layout"].get("height") or 450
    return pio.to_html(_typed_arrays(fig), include_plotlyjs=False, full_html=False,
                       config=PLOTLY_CONFIG, default_width="100%",
                       default_height=f"{int(h)}px", validate=False)


def _typed_arrays(value):
    """A copy of a figure dict with its numpy arrays as plotly.js typed-array specs, as
    ``plotly.graph_objects.Figure.to_dict`` converts them (``range`` and the like excepted)."""
    from _plotly_utils.utils import is_skipped_key, to_typed_array_spec

    def copy(value):  # only into dicts, lists and tuples: a figure's hover texts and numbers
        # are long lists of leaves, each returned as it is (as a call for each did)
        if isinstance(value, dict):
            return {k: v if is_skipped_key(k) else to_typed_array_spec(v)
                    if isinstance(v, np.ndarray) else copy(v) if isinstance(v, NESTED) else v
                    for k, v in value.items()}
        # arrays in lists stay (plotly writes them as lists)
        return [copy(v) if isinstance(v, NESTED) else v for v in value]

    return copy(value) if isinstance(value, NESTED) else value


NESTED = (dict, list, tuple)
"""What :func:`_typed_arrays` looks into."""


def fmt(value, digits: int = 2, scale: float = 1.0) -> str:
    if value is None:
        return "—"
    try:
        v = float(value) * scale
    except (TypeError, ValueError):
        return esc(value)
    if not math.isfinite(v):
        return "—"
    return f"{v:.{digits}f}"


def table(header: list[str], rows: list[list], numeric: set[int] | None = None) -> str:
    """An HTML table; header and cells are escaped (pass pre-escaped markup as ``Markup``).

    A cell with nothing in it shows "—" (an empty cell reads as a rendering fault)."""
    numeric = numeric or set()
    out = ["<table><thead><tr>", *(f"<th>{esc(h)}</th>" for h in header), "</tr></thead><tbody>"]
    for row in rows:
        out.append("<tr>")
        for i, cell in enumerate(row):
            text = cell.html if isinstance(cell, Markup) else esc(cell)
            if not text.strip():
                text = "—"
            out.append(f'<td class="num">{text}</td>' if i in numeric else f"<td>{text}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


class Markup:
    """Already-safe HTML for :func:`table`."""

    def __init__(self, html_text: str) -> None:
        self.html = html_text


def missing(text: str) -> str:
    return f'<p class="missing">{esc(text)}</p>'


def verdict_badge(verdict: str) -> str:
    cls = {"pass": "pass", "fail": "fail", "undecided": "undecided"}.get(verdict, "none")
    return f'<span class="verdict {cls}">{esc(verdict.upper())}</span>'


def page(title: str, header_html: str, sections: list[tuple[str, str, str]],
         report_id: str | None = None, draft: bool = False) -> str:
    """A complete HTML document. ``sections``: (anchor id, heading, body HTML). With
    ``report_id`` (a session report) every printed page carries it and "page x of y"
    (reports/identification.py), and the page ends with "End of report …"."""
    from reports.identification import print_css

    nav = " ".join(f'<a href="#{esc(a)}">{esc(h)}</a>' for a, h, _ in sections)
    body = "\n".join(f'<section id="{esc(a)}"><h2>{esc(h)}</h2>\n{b}\n</section>'
                     for a, h, b in sections)
    made = datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    paged = print_css(report_id, draft) if report_id is not None else ""
    end = (f'<p class="end">End of report {esc(report_id)}.</p>\n'
           if report_id is not None else "")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
        f"<title>{esc(title)}</title>\n<style>{CSS}{paged}</style>\n"
        f"<script type=\"text/javascript\">{plotly.offline.get_plotlyjs()}</script>\n"
        f"{PRINT_STILLS}"
        "</head><body>\n"
        f"{header_html}\n<nav>{nav}</nav>\n{body}\n"
        f'<p class="note">Made by volmap {esc(__version__)} on {esc(made)}. Self-contained: '
        "plotly.js is embedded; this file makes no network requests.</p>\n"
        f"{end}</body></html>\n"
    )


def _section(fn, *args) -> str:
    """A section's body, or a notice if it cannot be made (a report is never lost)."""
    try:
        return fn(*args)
    except Exception as exc:
        return missing(f"This part could not be shown: {type(exc).__name__}: {exc}")


def iso(epoch: float) -> str:
    if epoch is None or not math.isfinite(epoch):
        return ""
    return datetime.fromtimestamp(float(epoch), UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]


# -- the session report -------------------------------------------------------------------------
class _Data:
    """The parts of a session the report uses (each may be missing)."""

    def __init__(self, s) -> None:
        from reports.data import (
            NOT_RECORDED,
            machine_info,
            machine_tolerances,
            model_from_json_text,
            session_machine_text,
        )

        self.s = s
        self.meta = dict(s.metadata)
        self.machine_text = session_machine_text(s)
        own = str(s.machine_name or self.meta.get("machine", ""))
        mapped = str(machine_info(self.machine_text).get("name") or "")
        self.machine_name = own or mapped
        # Machine in the header: the session's own record; else the machine file the error map
        # was made with (an import mapped with --machine), said so; never a bare dash
        if own and mapped and mapped != own:
            self.machine_shown = f"{own} (error map made with the machine file of {mapped!r})"
        elif own:
            self.machine_shown = own
        elif mapped:
            self.machine_shown = (f"{mapped} (from the machine file the error map was made "
                                  "with; the imported data do not name the machine)")
        else:
            self.machine_shown = (NOT_RECORDED if str(s.source).startswith("csv")
                                  else "not recorded in the session")
        self.tolerances = machine_tolerances(self.machine_text)
        obs = s.observations
        first = obs.drop_duplicates("point").set_index("point")
        self.point_rows = first
        self.solve = s.results.get("solve")
        self.solve_summary = _json_attr(self.solve)
        self.map = s.results.get("map")
        self.map_summary = _json_attr(self.map)
        self.model = self.model_data = None
        self.model_error = ""
        if self.map is not None and "model_json" in self.map.arrays:
            try:
                self.model, self.model_data = model_from_json_text(
                    str(self.map.arrays["model_json"]), s.path)
            except Exception as exc:
                self.model_error = str(exc)
        self.points = None
        if self.solve is not None and "points" in self.solve.arrays:
            p = self.solve.arrays["points"]
            ids = [str(i) for i in p["point"]]
            known = [i for i in ids if i in first.index]
            sel = np.array([i in first.index for i in ids])
            rows = first.loc[known]
            commanded = rows[["x", "y", "z"]].to_numpy(float)
            t = rows[["tx", "ty", "tz"]].to_numpy(float)
            t = np.where(np.isfinite(t), t, 0.0)
            col = {k: np.asarray(p[k], float)[sel] for k in ("dx", "dy", "dz", "ux", "uy",
                                                             "uz", "u")}
            self.points = {"ids": known, "commanded": commanded, "t": t,
                           "nominal": commanded + t,
                           "d": np.column_stack([col["dx"], col["dy"], col["dz"]]),
                           "u3": np.column_stack([col["ux"], col["uy"], col["uz"]]),
                           "u": col["u"],
                           "group": [_group(rows, i) for i in known]}

    def groups(self, ids):
        return [_group(self.point_rows, i) for i in ids]


def _group(rows, point_id) -> str:
    off = rows.at[point_id, "offset"] if "offset" in rows.columns else ""
    if isinstance(off, str) and off:
        return off
    t = rows.loc[point_id, ["tx", "ty", "tz"]].to_numpy(float)
    if np.all(np.isfinite(t)) and np.any(t != 0):
        return f"t = {t[0]:g}, {t[1]:g}, {t[2]:g}"
    return "points"


def _json_attr(result) -> dict:
    if result is None:
        return {}
    try:
        out = json.loads(str(result.attrs.get("summary_json", "{}")))
    except json.JSONDecodeError:
        return {}
    return out if isinstance(out, dict) else {}


def _verdict(d: _Data) -> dict | None:
    from reports.data import measured_region, model_pitch, verdict

    if d.model is None:
        return None
    return verdict(d.model, d.map_summary, d.tolerances, model_pitch(d.model_data),
                   measured_region(d.model, d.model_data))


def _no_tolerances(d: _Data) -> str:
    """Why there are no tolerances to check: none in the machine file, or no machine file."""
    if d.machine_text:
        return "the machine file states no tolerances this report can check."
    return ("the session holds no machine file (" + ("imported from a table: give it to volmap "
            "import --machine or volmap map --machine" if str(d.s.source).startswith("csv")
            else "none was recorded") + "), so there are no tolerances to check.")


def _header(d: _Data, v: dict | None, ident) -> str:
    """The report's head: title, identification (``ident``: reports/identification.py), the
    run, the relation statement, the verdict and the decision rule."""
    from reports.decision import COVERAGE
    from reports.identification import RELATION, title_of

    s = d.s
    meta = d.meta
    fields = [*ident.rows, ("Operator", meta.get("operator", "")),
              ("Notes", meta.get("notes", "")), ("Plan", s.plan_name or meta.get("plan", "")),
              ("Software (measurement)", s.software or meta.get("software", "")),
              ("Software (report)", f"volmap {__version__}"), ("Session file", s.path),
              ("Source", s.source)]
    run = run_state(d)
    if run is not None:
        fields.insert(len(ident.rows), ("Run", run["text"]))
    rows = "".join(f"<tr><th>{esc(k)}</th><td>{esc(val) or '—'}</td></tr>" for k, val in fields)
    if v is None:
        verdict_html = ("<p>Verdict: " + verdict_badge("no map") + " the session has no error "
                        "map yet, so it cannot be checked against the tolerances.</p>")
    elif v["verdict"] == "no tolerances":
        verdict_html = ("<p>Verdict: " + verdict_badge("no tolerances") + " "
                        + esc(_no_tolerances(d)) + "</p>")
    else:
        failed = [c["name"] for c in v["checks"] if c["decision"] == "does not conform"]
        from reports.decision import gaps_text

        open_ = [c["name"] for c in v["checks"] if c["decision"] == "undecided"
                 and not c.get("incomplete") and not c.get("undetermined")]
        short = [c["name"] for c in v["checks"] if c.get("incomplete")]
        from reports.decision import undetermined_text

        undetermined = [c["name"] for c in v["checks"] if c.get("undetermined")]
        verdict_html = (f"<p>Verdict on {esc(_machine_state(d))}, against the machine "
                        "file's tolerances (ISO 14253-1, U = 2u): "
                        + verdict_badge(v["verdict"])
                        + (f" out of tolerance (proven): {esc(', '.join(failed))}." if failed
                           else "")
                        + (f" Undecided (the uncertainty straddles the tolerance): "
                           f"{esc(', '.join(open_))}." if open_ else "")
                        + (f" Undecided, {esc(gaps_text(v['incomplete']))}: "
                           f"{esc(', '.join(short))} (no proof from a U without them)."
                           if short else "")
                        + (f" Undecided, {esc(undetermined_text(v['undetermined']))}: "
                           f"{esc(', '.join(undetermined))}." if undetermined else "")
                        + (" Based on a map whose network residuals are not in this session "
                           "(no volmap solve)." if d.solve is None else "")
                        + (f" The run did not finish ({esc(run['status'])}): the map rests on "
                           f"what was measured ({esc(run['measured'])})."
                           if run is not None and run["status"] != "finished" else "")
                        + "</p>")
    rule = ("<p>Decision rule (ISO/IEC 17025 7.8.6): ISO 14253-1 with "
            f"{esc(COVERAGE)}, as the verdict section states it; specification: "
            f"{esc(ident.specification)}.</p>")
    return (f"<header><h1>{esc(title_of(ident))}</h1><table>{rows}</table><p>{esc(RELATION)}</p>"
            f"{verdict_html}{rule}</header>")


def run_state(d: _Data) -> dict | None:
    """How the run of the session ended (its journal's last ``stop`` record, and a later
    ``unsolvable`` event), for the header's "Run" row and the verdict (review 2, finding 35:
    an aborted run's report gave its verdict without a word of it); None for a session not
    made by ``volmap run`` (imported).

    Returns {"status", "measured" (text), "text" (the row)}."""
    records = d.s.event_records()
    stop = next((r for r in reversed(records) if r.get("type") == "stop"), None)
    if stop is None:
        return None
    status = str(stop.get("kind") or "?")
    if any(r.get("kind") == "unsolvable" for r in records):
        status = "incomplete"
    n = len(d.s.observations)
    planned, left = stop.get("planned"), stop.get("left")
    measured = f"{n} reading{'' if n == 1 else 's'}"
    if isinstance(planned, int) and isinstance(left, int):
        measured += f"; {left} of {planned} planned stops not measured"
    text = f"{status}: {measured}"
    if isinstance(left, int) and left and status != "finished":
        text += " (volmap run --resume measures them)"
    reasons = [str(r.get("message") or "") for r in records
               if r is stop or r.get("kind") == "unsolvable"]
    text += "".join(f"; {why}" for why in reasons if why)
    return {"status": status, "measured": measured, "text": text}


def _machine_state(d: _Data) -> str:
    """Which machine the map describes: the session's ``compensation`` (``volmap run
    --compensation on|off``, or an imported table's ``# compensation:`` line)."""
    state = str(d.meta.get("compensation", "")).strip().lower()
    if state == "on":
        text = ("the machine as measured, with the controller's compensation active (recorded "
                "at the run): a re-check of the compensated machine")
    elif state == "off":
        text = ("the machine as measured, with the controller's compensation off (recorded at "
                "the run): the machine before compensation")
    else:
        text = ("the machine as measured, with whatever compensation the controller had "
                "active (not recorded: volmap run --compensation on|off)")
    return text + _thermal_state(d)


def _thermal_state(d: _Data) -> str:
    """The map's thermal basis for the verdict's statement of the machine (review 2, findings
    3 and 19): corrected to 20 °C from T, or the machine at its (recorded) temperature."""
    from app.errors import InputError
    from app.machine_state import Thermal, state_of, thermal_text

    summary = d.map_summary if isinstance(d.map_summary, dict) else {}
    try:
        thermal = state_of(summary).thermal
    except InputError:  # not what volmap writes: the report states nothing of it
        return ""
    if thermal.corrected is None:  # a map of an older volmap: its summary's own record
        thermal = Thermal(bool((summary.get("thermal") or {}).get("corrected")) or None)
        if thermal.corrected:
            return "; corrected to 20 °C (the plan's [conditions], see Temperature)"
    if thermal.corrected is False and thermal.temperature_c:
        return ("; WARNING: " + thermal_text(thermal, "°C") + ": every value is of the "
                "machine at that temperature, not at 20 °C")
    return "; " + thermal_text(thermal, "°C") if thermal.corrected is not None else ""


def _sec_verdict(d: _Data, v: dict | None) -> str:
    from reports.data import not_determined_of

    parts = []
    if v is None:
        parts.append(missing("No error map in this session (volmap map), so no verdict."))
    elif v["checks"]:
        from reports.decision import COVERAGE, decision_text, verdict_error_rate

        state = _machine_state(d)
        parts.append(f'<p class="note">{esc(state[0].upper() + state[1:])}. ISO 14253-1 with '
                     f"{COVERAGE}: pass when value + U ≤ tolerance, FAIL when value − U &gt; "
                     "tolerance, otherwise undecided (value − U = tolerance exactly: "
                     f"undecided); {esc(verdict_error_rate(len(v['checks'])))}. The volumetric "
                     "error is the modelled one at tool offset 0 "
                     "in the measured region, its edges and corners included (the Volumetric "
                     "error section sets it beside the maximum at the measured reflector "
                     "positions); its u is propagated from the map's covariance at the place "
                     "of the maximum. Errors and squareness are relative to the reference "
                     f"position {esc(_reference_text(d.model))}, where every component is "
                     "zero (the machine file's kinematics.reference)."
                     + (f" <strong>{esc(v['u_statement'])}.</strong>" if v.get("u_statement")
                        else "")
                     + (" <strong>No proof is claimed for a length from this U: it lacks "
                        + esc(", ".join(v["incomplete"])) + " (docs/reports.md, "
                        "\"Verdict\": the scales' expansion and the tracker's scale act on "
                        "every length and are not in U)</strong>." if v.get("incomplete")
                        else "") + "</p>")
        parts.append(table(["check", "what", "value", "u (1σ)", "U = 2u", "tolerance", "unit",
                            "machine-file key", "result"],
                           [[c["name"], c["what"], fmt(c["value"]), fmt(c["u"]), fmt(c["U"]),
                             fmt(c["tolerance"]), c["unit"], c["key"], decision_text(c)]
                            for c in v["checks"]], numeric={2, 3, 4, 5}))
    else:
        parts.append(missing(_no_tolerances(d)[0].upper() + _no_tolerances(d)[1:]))
    if v is not None and v.get("datum"):
        parts.append(_datum_note(d, v["datum"]))
    if _unsolved_note(d):
        parts.append(missing(_unsolved_note(d)))
    nd = not_determined_of(d.model_data) if d.model is not None else {}
    if nd:
        parts.append(missing("Not determined by these data (why: ISO 230-1 components): "
                             + ", ".join(nd) + "."))
    if v is not None and v["unchecked"]:
        parts.append('<p class="note">Tolerances in the machine file not checked here: '
                     + esc(", ".join(f"{k} = {json.dumps(d.tolerances.get(k))}"
                                     if k in d.tolerances else k for k in v["unchecked"]))
                     + ".</p>")
    elif v is None and d.tolerances:
        parts.append('<p class="note">Tolerances in the machine file: '
                     + esc(", ".join(f"{k} = {json.dumps(val)}"
                                     for k, val in d.tolerances.items())) + ".</p>")
    meta_rows = [[k, val] for k, val in d.meta.items() if k not in HEADER_KEYS]
    if meta_rows:
        parts.append("<h3>Further session metadata</h3>" + table(["key", "value"], meta_rows))
    return "".join(parts)


STD_LIMIT_DEFAULT_MM = 0.002
"""The plan's ``[measure] std_limit_mm`` when it gives none (docs/plan-format.md)."""


def std_limit_rows(s) -> list[list]:
    """The setup rows of the readings' spread limit: the plan's ``std_limit_mm`` (µm) and the
    stops whose readings stayed above it after the last re-measure, none kept (review 4,
    finding 4); none for a session without a plan (an imported table)."""
    import tomllib

    try:
        measure = tomllib.loads(s.plan_text or "").get("measure", {})
    except tomllib.TOMLDecodeError:
        return []
    if not s.plan_text or not isinstance(measure, dict):
        return []
    limit = measure.get("std_limit_mm", STD_LIMIT_DEFAULT_MM)
    over = {str(r.get("key")) for r in s.event_records() if r.get("kind") == "std_limit"}
    return [["sample std limit (std_limit_mm), µm",
             fmt(limit * 1e3, 3) if isinstance(limit, int | float) else str(limit)],
            ["stops above it after the re-measures (readings not kept)", len(over)]]


def _sec_setup(d: _Data) -> str:
    from reports import figures

    s = d.s
    stations = {}
    notes = []
    if d.solve is not None and "stations" in d.solve.arrays:
        st = d.solve.arrays["stations"]
        for i, name in enumerate(st["station"]):
            stations.setdefault(str(name), np.array([st["X"][i], st["Y"][i], st["Z"][i]],
                                                    float))
    else:
        notes.append(missing("No network solve yet: the station positions are not known "
                             "(volmap solve); only the planned reflector positions are shown."))
    rows = d.point_rows
    if len(rows) == 0:
        return missing("The session holds no observations.")
    ids = list(rows.index)
    c = rows[["x", "y", "z"]].to_numpy(float)
    t = rows[["tx", "ty", "tz"]].to_numpy(float)
    nominal = c + np.where(np.isfinite(t), t, 0.0)
    groups = d.groups(ids)
    offsets = {}
    for g, tt in zip(groups, t, strict=True):
        offsets.setdefault(g, np.where(np.isfinite(tt), tt, 0.0))
    obs = s.observations
    info = [["observations", len(obs)], ["points", len(ids)],
            ["stations", obs["station"].nunique()], ["dead-path segments",
                                                     obs["segment"].nunique()],
            ["reflector offsets", len(offsets)], *std_limit_rows(s)]
    off_rows = [[g, fmt(tt[0], 3), fmt(tt[1], 3), fmt(tt[2], 3)] for g, tt in offsets.items()]
    st_rows = [[n, fmt(p[0], 3), fmt(p[1], 3), fmt(p[2], 3)] for n, p in stations.items()]
    return ("".join(notes) + table(["in this session", "count"], info, {1})
            + table(["reflector offset", "tx / mm", "ty / mm", "tz / mm"], off_rows,
                    {1, 2, 3})
            + (table(["station", "X / mm", "Y / mm", "Z / mm"], st_rows, {1, 2, 3})
               if st_rows else "")
            + figure_html(figures.setup_3d(stations, nominal, ids, groups, offsets)))


def _scaled(key: str, value):
    """A summary value with its unit for display: *_mm -> µm."""
    if key.endswith("_mm"):
        return key[:-3], fmt(value, 3, 1e3), "µm"
    for suffix, unit in (("_ppm", "ppm"), ("_arcsec", "arcsec"), ("_urad", "µrad")):
        if key.endswith(suffix):
            return key[: -len(suffix)], fmt(value, 3), unit
    return key, fmt(value, 0) if isinstance(value, int) else fmt(value, 3), ""


def _sec_residuals(d: _Data) -> str:
    from reports import figures

    if d.solve is None:
        return missing(_unsolved_note(d) or "No network solve in this session yet (volmap "
                       "solve): no residuals.")
    from reports.decision import flag_error_rate

    sm = d.solve_summary
    parts = []
    general = [["σ0 (a posteriori)", fmt(sm.get("sigma0"), 3)],
               ["global χ² test", _chi2(sm.get("chi2_test"))],
               ["observations / rejected", f"{sm.get('observations', '—')} / "
                                           f"{sm.get('rejected_observations', '—')}"],
               ["redundancy", sm.get("redundancy", "—")],
               ["flagged observations", f"{sm.get('flagged_observations', '—')} "
                                        f"({sm.get('flag_test', '')}; "
                                        f"{flag_error_rate(_count(sm.get('observations')))})"],
               ["datum", sm.get("datum", "—")],
               ["largest point uncertainty (1σ)",
                f"{fmt(sm.get('max_point_uncertainty_mm'), 2, 1e3)} µm"],
               ["solver", f"{sm.get('solver', '—')}: {sm.get('message', '')}"]]
    parts.append(table(["network adjustment", "result"], general))
    for w in sm.get("warnings") or []:
        parts.append(missing(f"warning: {w}"))
    parts.append(_residuals_by_type(sm.get("residuals_by_type") or {}))
    res = d.solve.arrays.get("residuals")
    if res is not None and len(res.get("residual", [])):
        flagged = np.asarray(res["flagged"], float) > 0
        w = np.asarray(res["normalized_residual"], float)
        line = np.asarray(res["line"], float)
        # plain text: figures.normalized_residuals escapes it where it enters plotly markup
        labels = [f"{a} → {b} ({k})" for a, b, k in
                  zip(res["station"], res["point"], res["kind"], strict=True)]
        limit = 3.29
        test = str(sm.get("flag_test", ""))
        if ">" in test:
            try:
                limit = float(test.split(">")[-1])
            except ValueError:
                pass
        parts.append(figure_html(figures.normalized_residuals(line, w, flagged, labels,
                                                              limit)))
        idx = np.flatnonzero(flagged | (np.asarray(res.get("rejected", np.zeros(len(w))),
                                                   float) > 0))
        if len(idx):
            brow = []
            for i in idx:
                unit = str(res["unit"][i]) if "unit" in res else "mm"
                r = float(res["residual"][i])
                shown = (f"{r * 1e3:.2f} µm" if unit == "mm" else f"{r:.3f} {unit}")
                brow.append([res["station"][i], res["segment"][i], res["point"][i],
                             int(line[i]), res["kind"][i], shown, fmt(w[i]),
                             fmt(res["redundancy"][i], 3),
                             "rejected" if float(res["rejected"][i]) > 0 else "flagged"])
            parts.append("<h3>Flagged blunders</h3>" + _flagged_points(
                [str(res["point"][i]) for i in idx], [str(res["station"][i]) for i in idx])
                + table(
                ["station", "segment", "point", "line", "type", "residual", "w", "redundancy",
                 "status"], brow, {3, 5, 6, 7}))
        else:
            parts.append("<p>No observation flagged.</p>")
    return "".join(parts)


STAT_NAMES = {"rms": "RMS", "max": "max |v|", "avg": "mean |v|", "mean": "mean"}
"""Column names of the residual statistics: ``avg`` is the mean of the magnitudes (review 2,
finding 28: shown as "mean" beside the RMS it read as a bias), ``mean`` the signed mean."""


def _residuals_by_type(by_type: dict) -> str:
    """Residual statistics: one row per observation type, one column per statistic and unit."""
    rows, columns = [], {}
    for kind, part in by_type.items():
        if kind == "counts" or not isinstance(part, dict):
            continue
        cells = {}
        for k, v in part.items():
            if k == "n":
                continue
            stat, value, unit = _scaled(k, v)
            head = f"{STAT_NAMES.get(stat, stat)} / {unit}" if unit else STAT_NAMES.get(stat, stat)
            columns.setdefault(head, None)
            cells[head] = value
        rows.append((kind, part.get("n", "—"), cells))
    if not rows:
        return ""
    heads = list(columns)
    return ("<h3>Residuals per observation type</h3>"
            + table(["type", "n", *heads], [[k, n, *(c.get(h, "—") for h in heads)]
                                            for k, n, c in rows],
                    set(range(1, len(heads) + 2))))


def _flagged_points(points: list[str], stations: list[str]) -> str:
    """Say how many points the flagged readings are at (several readings of one point are
    one point: its reflector or machine position, more likely than each reading, is wrong)."""
    by_point: dict[str, list[str]] = {}
    for pt, st in zip(points, stations, strict=True):
        by_point.setdefault(pt, []).append(st)
    n, m = len(points), len(by_point)
    text = (f"{n} flagged reading{'' if n == 1 else 's'} at {m} point{'' if m == 1 else 's'}.")
    shared = {pt: sts for pt, sts in by_point.items() if len(sts) > 1}
    if shared:
        text += (" Flagged from more than one station (one point, so look at the point — "
                 "reflector seating, machine position — before the readings): "
                 + "; ".join(f"{pt}: {len(sts)} readings ({', '.join(sts)})"
                             for pt, sts in shared.items()) + ".")
    return f"<p>{esc(text)}</p>"


def _count(n) -> int | None:
    return n if isinstance(n, int) and not isinstance(n, bool) and n > 0 else None


def _chi2(t) -> str:
    from app.adjustment.statistics import GLOBAL_TEST_ALPHA

    if not isinstance(t, dict):
        return "—"
    return (f"{fmt(t.get('statistic'), 1)} with {t.get('dof')} dof, 95 % interval "
            f"{fmt(t.get('lower_95'), 1)} … {fmt(t.get('upper_95'), 1)}: "
            f"{'passed' if t.get('passed') else 'REJECTED'} (false-alarm rate "
            f"{100 * GLOBAL_TEST_ALPHA:g} %: rejects correctly stated σ in 1 run in "
            f"{1 / GLOBAL_TEST_ALPHA:.0f})")


def _sec_corrections(d: _Data) -> str:
    from reports import figures

    if d.points is None:
        return missing("No network solve yet: no point deviations.")
    p = d.points
    z = np.round(p["commanded"][:, 2], 3)
    planes = []
    for zz in sorted(set(z.tolist()), reverse=True):
        sel = np.flatnonzero(z == zz)
        series = []
        for g in dict.fromkeys(p["group"][i] for i in sel):
            idx = [i for i in sel if p["group"][i] == g]
            series.append({"name": g, "index": np.arange(1, len(idx) + 1),
                           "ids": [p["ids"][i] for i in idx], "d": p["d"][idx] * 1e3,
                           "u": p["u3"][idx] * 1e3, "xy": p["commanded"][idx, :2]})
        planes.append({"name": f"plane z = {zz:g} mm", "series": series})
    return ('<p class="note">Deviation = adjusted − nominal reflector position (the '
            "correction is its negative; the adjustment's datum: inner constraints), in µm, "
            "one row per plane; along the x axis the points of the plane are numbered in the "
            "order the grid visits them (a count, not a length: hover for the point's id and "
            "position).</p>"
            + figure_html(figures.corrections_by_plane(planes)))


def _machine_error_at_points(d: _Data):
    """Measured error with the map's frame terms removed (µm), or the raw corrections."""
    p = d.points
    if d.model is not None:
        frame = d.model.error(p["commanded"], p["t"], frame=True) - d.model.error(
            p["commanded"], p["t"])
        return (p["d"] - frame) * 1e3, True
    return p["d"] * 1e3, False


def _sec_vectors(d: _Data) -> str:
    from reports import figures

    if d.points is None:
        return missing("No network solve yet: no error vectors.")
    e, frame_free = _machine_error_at_points(d)
    note = ("measured error with the measurement-frame terms of the error map removed"
            if frame_free else
            "point deviations (adjusted − nominal) in the adjustment's datum (no error map yet)")
    return (f'<p class="note">Vectors: {esc(note)}, µm, drawn exaggerated; the slider sets the '
            "exaggeration.</p>" + figure_html(figures.error_vectors(d.points["nominal"], e,
                                                                   d.points["ids"])))


def _no_map(d: _Data) -> str:
    if d.model_error:
        return missing(f"The stored error map cannot be read: {d.model_error}")
    return missing("No error map in this session yet (volmap map).")


def _sec_components(d: _Data) -> str:
    from app.errormap.identify import FIT_TEST_ALPHA
    from app.errormap.model import AXES
    from reports import figures
    from reports.data import measured_region, not_determined_of, positions, tolerance_for, unit_of

    if d.model is None:
        return _no_map(d)
    m = d.model
    unidentified = m.unidentified()
    not_determined = not_determined_of(d.model_data)
    region = measured_region(m, d.model_data)
    parts = []
    for axis in AXES:
        curves, tol, notes = {}, {}, {}
        for e in ("EX", "EY", "EZ", "EA", "EB", "EC"):
            name = f"{e}{axis}"
            unit, f = unit_of(name)
            q = positions(m, axis, 101)
            v, u = m.component(name, q)
            curves[name] = {"q": q, "v": v * f, "u": u * f, "unit": unit}
            tol[name] = tolerance_for(name, d.tolerances)[0]
            if name in unidentified:
                notes[name] = "not identified"
            elif name in not_determined:
                notes[name] = "not determined"
        parts.append(figure_html(figures.components_of_axis(
            axis, curves, tol, notes, region[axis] if region else None)))
    fixed = d.model_data.get("fixed") or {}
    fit = d.model_data.get("fit") or {}
    rows = [[k, why] for k, why in fixed.items()]
    info = (f"<p>Legendre degree {esc(d.model_data.get('degree'))}, {len(m.params)} parameters; "
            f"fit χ² {fmt(fit.get('chi2'), 1)} / {esc(fit.get('dof'))} dof (p = "
            f"{fmt(fit.get('p_value'), 3)}): residuals "
            f"{'within' if fit.get('residuals_explained') else 'BEYOND'} the measurement "
            f"uncertainty (test at {100 * FIT_TEST_ALPHA:g} %: a correct model is rejected in "
            f"{100 * FIT_TEST_ALPHA:g} % of maps). Each component is zero at the reference "
            "position "
            f"{esc(_reference_text(m))}; bands ±2u."
            + (" Grey: outside the measured part of the axis ("
               + ", ".join(f"{a} {lo:g}..{hi:g} mm" for a, (lo, hi) in region.items())
               + "), where the curve is the model's extrapolation, not determined by the data."
               if region else "") + "</p>")
    info += _resolution_note(d)
    if not_determined:
        info += ("<h3>Not determined</h3>" + missing(
            "These components' values are not determined by the data (measure more offsets "
            "or positions rather than trust them; their curves are shown, with the large u "
            "that enters every check using them):")
            + table(["component", "why"], [[k, why] for k, why in not_determined.items()]))
    if unidentified:
        info += missing("Not identified by these data (fixed to 0): " + ", ".join(
            f"{k} ({why})" for k, why in unidentified.items()))
    if rows:
        info += "<h3>Parameters fixed to zero</h3>" + table(["parameter", "why"], rows)
    return info + "".join(parts)


def _resolution_note(d: _Data) -> str:
    """How densely the data sample each axis, and what that leaves to the model (review 4,
    finding 6): between measured positions a component is the polynomial's interpolation."""
    res = (d.map_summary or {}).get("resolution") or {}
    n, gap = res.get("positions") or {}, res.get("gap_mm") or {}
    if not n:
        return ""
    axes = [f"{esc(a)} {esc(n[a])}" + (f" (largest gap {gap[a]:g} mm)"
                                       if isinstance(gap.get(a), int | float) and gap[a] > 0
                                       else "") for a in n]
    pitch = {a: v for a, v in (d.model_data.get("kinematics", {}).get("pitch") or {}).items()
             if isinstance(v, int | float)}
    finer = [f"{esc(a)} {pitch[a]:g} mm" for a in pitch
             if isinstance(gap.get(a), int | float) and 0 < pitch[a] < gap[a]]
    return ('<p class="note">Measured positions per axis: ' + ", ".join(axes) + ". Between "
            "measured positions each component is the model's interpolation: an error of a "
            "shorter wavelength than about twice the gap (a ball-screw pitch error, guideway "
            "waviness) is not seen by these data and is not in u."
            + (" The compensation pitch (" + ", ".join(finer) + ") is finer than the gap: "
               "the tables' values between measured positions are the model's."
               if finer else "") + "</p>")


def _datum_note(d: _Data, z: dict) -> str:
    """What the reference position decides in the volumetric figures, and the datum-free
    figures beside them (app/errormap/datum.py; review 4, finding 5)."""
    rigid, spread = z["rigid_part"], z["reference_based_max_mm_with_reference_in_region"]
    shift = float(np.linalg.norm(rigid["translation_mm"])) * 1e3
    turn = float(np.linalg.norm(rigid["rotation_rad"])) * 1e6
    at = ", ".join(f"{a} {v:g}" for a, v in zip("XYZ", z["datum_free_max_at_mm"], strict=True))
    return ('<p class="note" id="datum">The volumetric figures (and the compensation tables) '
            f"are relative to the reference position {esc(_reference_text(d.model))} (the "
            "machine file's kinematics.reference, "
            + ("inside" if z["reference_inside_measured_region"] else "outside")
            + " the measured region): they hold the rigid motion the map carries over the "
            f"measured region, which the reference alone decides (here {fmt(shift)} µm and "
            f"{fmt(turn)} µrad at its centre)"
            + (f", and with the reference at the measured region's centre or one of its "
               f"corners the max would be {fmt(spread['min'] * 1e3)}–"
               f"{fmt(spread['max'] * 1e3)} µm" if spread.get("min") is not None else "")
            + ". With the best-fit rigid motion over the measured "
            "region removed, which no choice of reference changes: max "
            f"{fmt(z['datum_free_max_mm'] * 1e3)} ± {fmt(2 * z['datum_free_u_max_mm'] * 1e3)} "
            f"µm (U, k = 2) at {esc(at)} mm, RMS {fmt(z['datum_free_rms_mm'] * 1e3)} ± "
            f"{fmt(2 * z['datum_free_u_rms_mm'] * 1e3)} µm (U). The pass/fail is decided on the "
            "figure relative to the reference.</p>")


def _reference_text(model) -> str:
    """The map's reference position, e.g. "X 0, Y 0, Z 0 mm" ("not stated" without a map)."""
    if model is None:
        return "(not stated)"
    ref = model.kinematics.reference
    return ", ".join(f"{a} {float(v):g}" for a, v in zip("XYZ", ref, strict=True)) + " mm"


def _sec_squareness(d: _Data) -> str:
    from app.errormap.model import SQUARENESS
    from reports import figures
    from reports.data import not_determined_of, tolerance_for

    if d.model is None:
        return _no_map(d)
    names = list(SQUARENESS)
    vals = np.array([d.model.scalar(n)[0] for n in names]) * 1e6
    us = np.array([d.model.scalar(n)[1] for n in names]) * 1e6
    tol = {n: tolerance_for(n, d.tolerances)[0] for n in names}
    nd = not_determined_of(d.model_data)
    from app.errormap.datum import line_squareness, region_squareness
    from reports.data import measured_region, model_pitch

    ref = d.model.kinematics.reference
    lines = line_squareness(d.model, ref)
    region = region_squareness(d.model, model_pitch(d.model_data),
                               measured_region(d.model, d.model_data))
    rows = [[n + (" (not determined)" if n in nd else ""), fmt(v), fmt(u), fmt(v / 4.8481368),
             fmt(tol[n]) if tol[n] is not None else "—", fmt(lines[n][0] * 1e6),
             fmt(lines[n][1] * 1e6), fmt(region[n][0] * 1e6), fmt(region[n][1] * 1e6)]
            for n, v, u in zip(names, vals, us, strict=True)]
    origin = all(float(r) == 0.0 for r in ref) and not d.model.kinematics.work_chain
    return ('<p class="note">The model\'s squareness, with every component zero at the '
            f"reference position {esc(_reference_text(d.model))} (the machine file's "
            "kinematics.reference): the angular errors are zero there, and with another "
            "reference their lever arms trade with the squareness, so the values belong to "
            "this reference"
            + (" (at the machine origin: the squareness of the axis lines through it). "
               if origin else
               " and to the machine origin, the lever arms' zero (they are not the squareness "
               "of the lines through the reference, given beside them: that needs the "
               "reference at the origin and every axis carrying the tool). ")
            + "Beside them, as ISO 230-1 defines squareness (the deviation from 90° of the "
            "angle between the least-squares reference straight lines of the trajectories, "
            "tool offset 0): of the lines through the reference position over the travel, and "
            "of the mean lines over the measured region — the last does not depend on the "
            "reference. EC0Y &gt; 0: the angle between +X and +Y is larger than 90°; "
            "Δx = −EC0Y·y + EB0Z·z, Δy = −EA0Z·z.</p>"
            + table(["squareness", "value / µrad", "u (1σ) / µrad", "value / arcsec",
                     "tolerance / µrad", "lines through the reference / µrad", "u / µrad",
                     "over the measured region / µrad", "u / µrad"], rows,
                    {1, 2, 3, 4, 5, 6, 7, 8})
            + figure_html(figures.squareness(names, vals, us, tol)))


def _largest_offset(d: _Data) -> float:
    """The longest reflector offset of the session's points, mm (from the observations: the
    same with or without a network solve; 0 where none is recorded)."""
    t = d.point_rows[["tx", "ty", "tz"]].to_numpy(float)
    t = np.where(np.isfinite(t), t, 0.0)
    return float(np.linalg.norm(t, axis=1).max()) if len(t) else 0.0


def _unsolved_note(d: _Data) -> str:
    """What a map without a stored network solve rests on ("" when the session has a solve):
    ``volmap map`` adjusted the network itself; its σ0 and χ² test are in the map's summary,
    the residuals and flagged readings are not stored."""
    if d.solve is not None or d.model is None:
        return ""
    adj = d.map_summary.get("adjustment") or {}
    sigma0 = adj.get("sigma0")
    passed = adj.get("chi2_passed")
    test = ("" if sigma0 is None else f": σ0 = {fmt(sigma0, 3)}, global χ² test "
            + ("passed" if passed else "REJECTED" if passed is not None else "not recorded"))
    return ("No network solve stored in this session: the error map's own adjustment of the "
            f"network (volmap map){test}; its residuals and flagged readings are not stored, so "
            "this report cannot show them (volmap solve SESSION stores them).")


def _sec_volumetric(d: _Data) -> str:
    from reports import figures

    if d.model is None:
        return _no_map(d)
    vol = d.map_summary.get("volumetric_mm") or {}
    before = after = None
    if d.points is not None:
        e, _ = _machine_error_at_points(d)
        before = np.linalg.norm(e, axis=1)
        resid = d.points["d"] - d.model.error(d.points["commanded"], d.points["t"], frame=True)
        after = np.linalg.norm(resid, axis=1) * 1e3
    if vol:
        s = {"before_max": vol.get("measured_max", float("nan")) * 1e3,
             "before_rms": vol.get("measured_rms", float("nan")) * 1e3,
             "after_max": vol.get("after_compensation_max", float("nan")) * 1e3,
             "after_rms": vol.get("after_compensation_rms", float("nan")) * 1e3}
    elif before is not None:
        s = {"before_max": before.max(), "before_rms": float(np.sqrt(np.mean(before**2))),
             "after_max": after.max(), "after_rms": float(np.sqrt(np.mean(after**2)))}
    else:
        return missing("No volumetric summary in the stored map.")
    tol = d.tolerances.get("volumetric_max_um")
    tol = float(tol) if isinstance(tol, int | float) and not isinstance(tol, bool) else None
    from reports.data import volumetric_labels

    t = vol.get("grid_tool_offset_mm") or [0, 0, 0]
    where = volumetric_labels(_largest_offset(d), t)
    # the one place that says which maximum is which: at the measured reflector positions
    # (lever arms of the offsets included) and on the modelled grid (what the verdict checks)
    rows = [[f"max {where['measured']}", fmt(s["before_max"]), fmt(s["after_max"])],
            [f"RMS {where['measured']}", fmt(s["before_rms"]), fmt(s["after_rms"])]]
    grid = ""
    if vol.get("grid_max_measured_region") is not None:
        rows.append([f"max {where['grid']}", fmt(vol["grid_max_measured_region"], 2, 1e3),
                     "0 (by construction)"])
        grid = ("<p>The measured reflector positions carry the offsets' lever arms, so the "
                "angular errors weigh more there than on the grid at the tool offset. After "
                "compensation the model predicts zero on the grid by construction; only the "
                "measured points can show what is left.")
        if vol.get("grid_max") is not None:
            grid += (" The whole compensation grid, extrapolated beyond the measured region "
                     f"too: max {fmt(vol['grid_max'], 2, 1e3)} µm.")
        grid += "</p>"
    return (table(["volumetric error", "before / µm", "after compensation (modelled) / µm"],
                  rows, {1, 2}) + grid
            + (f"<p>Tolerance volumetric_max_um = {fmt(tol)} µm.</p>" if tol is not None else "")
            + figure_html(figures.volumetric(s, before, after, tol)))


#: The 1-D table formats in the order the report lists them.
_TABLE_ROWS = ("linuxcnc", "fanuc", "sinumerik", "heidenhain")


def _sec_compensation(d: _Data) -> str:
    """The predicted residual of the 1-D compensation tables ``volmap export`` writes for this
    map, with the options of the session's machine file ([compensation]) or the defaults:
    what the export states (reports/export/stated.stated), so the numbers and warnings are
    the ones ``volmap export SESSION --format F`` prints."""
    from app.compensation import compensation_input
    from app.export_claims import map_u_line
    from app.export_thermal import shifted_map, temperature_shift
    from app.machine_state import state_of, thermal_text
    from reports.data import machine_config
    from reports.export.base import ExportError
    from reports.export.stated import stated
    from reports.recheck import RECHECK_ALPHA, limit

    if d.model is None:
        return _no_map(d)
    pitch = (d.model_data.get("kinematics") or {}).get("pitch")
    if not pitch:
        return missing("The error map states no compensation pitch: no tables to predict.")
    try:
        config = machine_config(d.s.machine_text, f"{d.s.path} (its machine file)")
    except VolmapError as exc:
        return missing(f"The session's machine file is refused: {exc}")
    c = None if config is None else config.compensation
    t = tuple(c.tool_offset) if c is not None and c.tool_offset is not None else (0.0, 0.0, 0.0)
    common = {k: getattr(c, k) for k in ("tables", "extrapolation", "volume")
              if c is not None and getattr(c, k) is not None}
    # the thermal basis volmap export writes (--temperature; the machine file's [compensation]
    # temperature, else the map's own): the tables predicted here are of that basis
    choice = getattr(c, "temperature", None)
    model, refused = d.model, ""
    try:
        dk, thermal, _said = temperature_shift(
            state_of(d.model_data).thermal, choice, getattr(config, "expansion", None),
            str(d.s.path), "the session's machine file")
        if dk is not None:
            model = shifted_map(d.model, dk)
    except VolmapError as exc:
        thermal, refused = state_of(d.model_data).thermal, str(exc)
    basis = (f"Thermal basis of these tables: {thermal_text(thermal, '°C')} ("
             + (f"the machine file's [compensation] temperature = {choice}" if choice and
                not refused else "the map's own basis, what volmap export writes without "
                "--temperature") + "); volmap export --temperature 20 | as-measured writes "
             "the tables of the machine at 20 °C (ISO 1) or at its temperature during the run, "
             "and every file's header and README.txt state the basis written "
             "(docs/export-tables.md)."
             + (f" The machine file's [compensation] temperature = {choice} is refused by "
                f"volmap export: {refused}" if refused else ""))
    inp = compensation_input(model, d.model_data, pitch, t)
    rows, notes = [], []
    for fmt_name in _TABLE_ROWS:
        opts = {**common, **(c.formats.get(fmt_name, {}) if c is not None else {})}
        kins = opts.get("kinematics", "trivkins")
        try:
            said = stated(inp, fmt_name, opts)
        except ExportError as exc:  # the export refuses these options: say so in the row
            rows.append([fmt_name, f"refused by volmap export: {exc}", *["—"] * 9])
            continue
        fit = said["fit"]
        how = (f"{fit.method} {fit.structure.replace('cross', 'positioning + cross')}, "
               f"{fit.extrapolation}" + (f", {kins}" if fmt_name == "linuxcnc" else ""))
        volume = ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in fit.volume.items())
        warned = "; ".join(w.short for w in said["warnings"]) or "none"
        notes += [f"{fmt_name}: {w.text.removeprefix('warning: ')}" for w in said["warnings"]]
        rows.append([fmt_name, how, ", ".join(f"{v:g}" for v in fit.tool_offset), volume,
                     fmt(fit.rms_before, 2, 1e3), fmt(fit.max_before, 2, 1e3),
                     fmt(fit.rms_after, 2, 1e3), fmt(fit.max_after, 2, 1e3),
                     _with_u(fit.rms_recheck, fit.u_rms_recheck),
                     _with_u(fit.max_recheck, fit.u_max_recheck), warned])
    rows.append(_isg_row(inp, {**common, **(c.formats.get("isg", {}) if c is not None
                                            else {})}, notes))
    source = ("the session's machine file, [compensation]" if c is not None else
              "the defaults (the session's machine file has no [compensation] table)")
    return (f"<p>What the 1-D compensation tables of <code>volmap export SESSION --format F</code>"
            " leave of the modelled volumetric error |e| over their fit volume (the measured "
            "range, or the working volume the machine file gives), RMS and max on a grid of up "
            "to 25 samples per axis: the export's own fit (FANUC: PITCH.TXT as the control "
            "applies it, its whole units at its compensation points), with the options of "
            f"{esc(source)}; the export prints the same numbers and warnings. A re-check map "
            "(the machine measured again with the tables loaded) is zero at its reference and "
            "has its frame removed, so it shows what the tables leave up to a rigid motion: "
            "compare its datum-free figure (best-fit rigid motion removed) with the columns "
            "'as a re-check shows it' (± U, k = 2, of the prediction: from this map's "
            "covariance), not with 'left by the tables'. The re-check agrees when its RMS and "
            f"max each lie within {limit():.2f} √(u² + u_re²) of them, u = U/2 and u_re the "
            "re-check map's own 1σ (its noise, not this map's; false-alarm rate "
            f"{100 * RECHECK_ALPHA:g} %, reports/recheck.py). ISG's error list (its row: the "
            "components as the kernel interpolates them) and the grid hold the full 3-D error "
            "model; ISG: sign assumed (with the opposite sign it would leave about twice the "
            "error; its warning). The grid (volmap's own format) states its sign in the file "
            "and is zero at its nodes, the interpolation error between. "
            "docs/export-tables.md.</p>"
            + table(["format", "tables", "tool offset / mm", "fit volume / mm",
                     "uncompensated RMS / µm", "uncompensated max / µm",
                     "left by the tables: RMS / µm", "left by the tables: max / µm",
                     "as a re-check shows it: RMS / µm", "as a re-check shows it: max / µm",
                     "warnings"],
                    rows, {4, 5, 6, 7, 8, 9})
            + f'<p class="note">{esc(map_u_line(d.model, d.model_data, t))}.</p>'
            + f'<p class="note" id="tables-thermal">{esc(basis)}</p>'
            + ("<p>The warnings in full, as <code>volmap export</code> prints them:</p><ul>"
               + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>" if notes else ""))


def _isg_row(inp, opts: dict, notes: list[str]) -> list[str]:
    """The report's row of ``--format isg`` (review 3, finding 12): what its error list leaves
    as the kernel evaluates it and, its sign assumed, the warning with the opposite sign's
    figure (reports/export/stated.stated_isg: what ``volmap export --format isg`` prints)."""
    from reports.export.base import ExportError
    from reports.export.stated import stated_isg
    from reports.export.tables import fit_volume

    extrapolation = str(opts.get("extrapolation", "hold"))
    try:
        said = stated_isg(inp, extrapolation)
    except ExportError as exc:
        return ["isg", f"refused by volmap export: {exc}", *["—"] * 9]
    notes += [f"isg: {w.text.removeprefix('warning: ')}" for w in said["warnings"]]
    volume = ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in fit_volume(inp).items())
    (rms0, max0), (rms1, max1) = said["before"], said["after"]
    return ["isg", f"volumetric error list (GRID), {extrapolation}",
            ", ".join(f"{v:g}" for v in inp.tool_offset), volume,
            fmt(rms0, 2, 1e3), fmt(max0, 2, 1e3), fmt(rms1, 2, 1e3), fmt(max1, 2, 1e3),
            "—", "—", "; ".join(w.short for w in said["warnings"])]


def _with_u(value: float | None, u: float | None) -> str:
    """``5.73 ± 0.11`` (µm, ± U = 2u) of a figure in mm; ``—`` when not known."""
    if value is None:
        return "—"
    return fmt(value, 2, 1e3) + ("" if u is None else f" ± {2 * u * 1e3:.2f}")


def _sec_uncertainty(d: _Data) -> str:
    from reports import figures

    if d.points is None:
        return missing("No network solve yet: no point uncertainties.")
    u = {"u (3D)": d.points["u"] * 1e3, "ux": d.points["u3"][:, 0] * 1e3,
         "uy": d.points["u3"][:, 1] * 1e3, "uz": d.points["u3"][:, 2] * 1e3}
    pu = d.solve_summary.get("point_uncertainty") or {}
    rows = [[k.replace("_mm", ""), fmt(v, 3, 1e3)] for k, v in pu.items() if k.endswith("_mm")]
    return ((table(["point uncertainty u (3D, 1σ)", "µm"], rows, {1}) if rows else "")
            + figure_html(figures.uncertainty(u)))


def _sec_air(d: _Data) -> str:
    from reports import figures

    obs = d.s.observations
    series = {}
    for col, name, unit, f in (("temperature", "temperature", "°C", 1.0),
                               ("pressure", "pressure", "hPa", 0.01),
                               ("humidity", "humidity", "%RH", 1.0)):
        v = obs[col].to_numpy(float) if col in obs else np.array([])
        if len(v) and np.isfinite(v).any():
            series[name] = (v * f, unit)
    if not series:
        return missing("The session holds no air data (temperature, pressure, humidity).")
    t = obs["time"].to_numpy(float)
    if np.isfinite(t).all():
        times = [iso(x) for x in t]
        fig = figures.air(times, series)
    else:
        fig = figures.air(list(range(1, len(obs) + 1)), series,
                          x_title="reading (no times recorded)")
    rows = [[n, fmt(np.nanmin(v), 2), fmt(np.nanmax(v), 2), fmt(np.nanmax(v) - np.nanmin(v), 2),
             u] for n, (v, u) in series.items()]
    return table(["air", "min", "max", "span", "unit"], rows, {1, 2, 3}) + figure_html(fig)


def _sec_events(d: _Data) -> str:
    from reports import figures

    try:
        records = d.s.event_records()
    except (ValueError, TypeError):
        records = [dict(r) for r in d.s.events.to_dict("records")]
    if not records:
        return missing("The session records no events.")
    times, kinds, msgs, flags, rows = [], [], [], [], []
    for r in records:
        kind = str(r.get("kind") or r.get("type") or "")
        label = str(r.get("type", "")) + (f": {kind}" if kind and kind != r.get("type") else "")
        is_int = kind in INTERRUPTIONS or str(r.get("type")) in INTERRUPTIONS
        times.append(iso(r.get("time", float("nan"))))
        kinds.append(label)
        msgs.append(str(r.get("message", "")))
        flags.append(is_int)
        rows.append([r.get("seq", ""), iso(r.get("time", float("nan"))), r.get("type", ""),
                     r.get("kind", ""), r.get("message") or _event_details(r),
                     "yes" if is_int else "no"])
    n_int = sum(flags)
    head = (f"<p>{len(records)} events; {n_int} interruption"
            f"{'' if n_int == 1 else 's'} (faults, choices, skips, re-measurements, "
            "resumes).</p>")
    return (head + figure_html(figures.events_timeline(times, kinds, msgs, flags))
            + table(["seq", "time (UTC)", "type", "kind", "message / details",
                     "interruption"], rows, {0}))


EVENT_PLAIN = {"seq", "time", "type", "kind", "message", "created"}


def _event_details(r: dict) -> str:
    """The fields of an event other than its seq, time, type, kind and message, compactly."""
    parts = []
    for k, v in r.items():
        if k in EVENT_PLAIN or v is None or v == "":
            continue
        if isinstance(v, float):
            v = f"{v:g}"
        elif isinstance(v, list | tuple):
            v = "[" + ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) + "]"
        elif isinstance(v, dict):
            v = json.dumps(v, ensure_ascii=False)
        parts.append(f"{k}: {v}")
    return "; ".join(parts)


def _sec_traceability(d: _Data) -> str:
    from reports.traceability import section

    return section(d)


def session_report(path: str | Path, fields: dict[str, str] | None = None) -> str:
    """The HTML report of a session file (whatever parts it holds).

    ``fields``: the report's identification the laboratory gives on the command line
    (app/report_fields.py, ``volmap report --set``), over the plan's ``[report]``; InputError
    for a field the session's plan states wrongly or an impossible date of issue."""
    from app.session import read_session
    from reports.identification import identification

    s = read_session(path)
    d = _Data(s)
    ident = identification(d, dict(fields or {}))
    v = _section(lambda: _verdict(d)) if d.model is not None else None
    failed = v if isinstance(v, str) else ""  # the verdict failed: said in its section
    if failed:
        v = None
    sections = [
        ("verdict", "Verdict and tolerances", failed or _section(_sec_verdict, d, v)),
        ("traceability", "Traceability and conditions", _section(_sec_traceability, d)),
        ("setup", "Setup", _section(_sec_setup, d)),
        ("residuals", "Residuals and blunders", _section(_sec_residuals, d)),
        ("corrections", "Point deviations (adjusted − nominal) by plane",
         _section(_sec_corrections, d)),
        ("vectors", "Error vectors", _section(_sec_vectors, d)),
        ("components", "ISO 230-1 components", _section(_sec_components, d)),
        ("squareness", "Squareness", _section(_sec_squareness, d)),
        ("volumetric", "Volumetric error", _section(_sec_volumetric, d)),
        ("compensation", "Compensation tables: predicted residual",
         _section(_sec_compensation, d)),
        ("uncertainty", "Uncertainty", _section(_sec_uncertainty, d)),
        ("air", "Air data", _section(_sec_air, d)),
        ("events", "Events and interruptions", _section(_sec_events, d)),
    ]
    title = f"{ident.report_id}: volmap report of {d.machine_name or 'an unnamed machine'}"
    return page(title, _header(d, v, ident), sections, report_id=ident.report_id,
                draft=bool(ident.missing))


def write_html(path: str | Path, text: str) -> Path:
    """Write ``text`` atomically (an earlier file is replaced)."""
    from app.session import atomic_write

    def fill(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    return atomic_write(path, fill, overwrite=True)
