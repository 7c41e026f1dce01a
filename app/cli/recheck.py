"""``volmap recheck``: does a re-check map show what ``volmap export`` predicted?

The export prints what its 1-D tables leave "as a re-check map shows it" (the datum-free RMS
and max, ± U of the prediction) and its README.txt holds the same line. This command takes
that prediction (``--export FOLDER``; ``--rms`` / ``--max``, the printed numbers, are checked
against it) and the re-check map (a session measured with the tables loaded, ``volmap run
--compensation on``, and mapped) and gives the re-check verdict of reports/recheck.py: each
figure within k √(u_p² + u_r²), u_r the re-check map's own 1σ (review 3, finding 13). Exit 0
agrees, 1 differs, 2 bad input.

The prediction is over the export's fit volume at its tool offset; ``--export FOLDER`` reads
both (and the prediction) from the folder's README.txt, and the re-check's figures are those of
that volume and offset: summary.json's ``datum`` when it is of the same, else recomputed from
the re-check's model as ``volmap map`` computes its datum (review 5: a re-check at another
offset or over another region was judged against the prediction as if it were the same).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import click

from app.cli.options import DECIMAL
from app.errors import InputError


def figure_flag(text: str, flag: str) -> tuple[float, float]:
    """``--rms VALUE,U`` / ``--max VALUE,U`` (µm, as the export prints them: the figure and
    its U = 2u): the figure and its 1σ in mm.

    Raises
    ------
    InputError
        One line naming the flag and why.
    """
    from app.cells import decimal, not_a_number

    parts = text.split(",")
    if len(parts) != 2:
        raise InputError(f"{flag} {text}: expected VALUE,U (µm, as volmap export prints "
                         f"'RMS 5.39 +- 0.12 um'), got {len(parts)} part(s)")
    values = []
    for what, part in zip(("VALUE", "U"), parts, strict=True):
        value = decimal(part)
        if value is None or not math.isfinite(value):
            raise InputError(f"{flag} {text}: {what}: {not_a_number(part)}")
        if not 0.0 < value < 1e6 and not (what == "VALUE" and value == 0.0):
            raise InputError(f"{flag} {text}: {what} must be " + (
                "at least 0" if what == "VALUE" else "above 0") + " and below 1e6 µm")
        values.append(value)
    return values[0] * 1e-3, values[1] / 2.0 * 1e-3


PREDICTION = re.compile(
    r"tables over (?P<volume>.+?) mm \(tool offset (?P<t>[^)]*) mm\): .*; as a re-check map "
    r"shows it \(best-fit rigid motion removed\): RMS (?P<rms>[\d.]+) \+- (?P<u_rms>[\d.]+) "
    r"um, max (?P<max>[\d.]+) \+- (?P<u_max>[\d.]+) um \(U = 2u\)")
"""README.txt's summary line of a 1-D export (reports/export/tables.TableFit.summary): the fit
volume, the tool offset and the prediction with its U (µm)."""


def export_prediction(folder: Path) -> dict:
    """The prediction of the export in ``folder``, from its README.txt: ``volume`` (axis ->
    (lo, hi) mm, the fit volume), ``tool_offset`` (3 mm), ``rms``, ``u_rms``, ``max``,
    ``u_max`` (mm, 1σ = U / 2) and ``text`` (the volume and offset as written).

    Raises
    ------
    InputError
        No README.txt, or not exactly one re-check prediction in it.
    """
    from reports.export.readme import README_NAME

    readme = folder / README_NAME
    try:
        text = readme.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read the export's {README_NAME} ({exc.strerror or exc}): "
                         "--export is the folder volmap export -o wrote", str(readme)) from None
    found = [m for m in map(PREDICTION.search, text.splitlines()) if m]
    if len(found) != 1:
        raise InputError(f"{len(found)} re-check predictions ('tables over ... (tool offset "
                         "...): ... as a re-check map shows it ...: RMS V +- U um, max V +- U um "
                         "(U = 2u)'), expected 1: only a 1-D export (linuxcnc, sinumerik, "
                         "heidenhain, fanuc) of a map with its covariance predicts one",
                         str(readme))
    m = found[0]
    try:
        volume = {}
        for part in m["volume"].split(", "):
            axis, span = part.split(" ")
            lo, hi = span.split("..")
            volume[axis] = (float(lo), float(hi))
        t = tuple(float(v) for v in m["t"].split(", "))
    except ValueError:
        volume, t = {}, ()
    if sorted(volume) != ["X", "Y", "Z"] or len(t) != 3:
        raise InputError(f"the re-check prediction's volume '{m['volume']}' or tool offset "
                         f"'{m['t']}' is not 'X lo..hi, Y lo..hi, Z lo..hi' and 'x, y, z'",
                         str(readme))
    return {"volume": volume, "tool_offset": t, "text": (m["volume"], m["t"]),
            **{k: float(m[k]) * 1e-3 / (2.0 if k.startswith("u_") else 1.0)
               for k in ("rms", "u_rms", "max", "u_max")}}


def _box(region: dict) -> str:
    """``X 150..1350, Y 120..1080, Z -850..-150`` as the export writes a volume (%g)."""
    return ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in region.items())


def _offset(t) -> str:
    return ", ".join(f"{float(v):g}" for v in t)


def recheck_datum(path: Path, prediction: dict) -> tuple[dict, str, str]:
    """The re-check map's datum-free figures over the prediction's fit volume at its tool
    offset (:func:`export_prediction`): summary.json ``datum`` of a session when it is of that
    volume (its measured region) and offset, else computed from the re-check's model as
    ``volmap map`` computes that datum (app/errormap/datum.datum_summary); what they are of
    (one phrase) and the compensation state ("on", "not recorded"; "off" is refused).

    Raises
    ------
    InputError
        Compensation off, or the fit volume not inside the re-check's measured region (the
        re-check map does not measure it): the message names both.
    """
    from app.errormap.model import AXES
    from app.machine_state import state_of
    from reports.data import load_map, measured_region

    src = load_map(path)
    state = state_of(src.data, str(path)).compensation
    if state == "off":
        raise InputError("was measured with the controller's compensation off (volmap run "
                         "--compensation off): not a re-check of loaded tables; give the map of "
                         "a run with --compensation on", str(path))
    region = measured_region(src.model, src.data) or {
        a: tuple(float(v) for v in src.model.kinematics.travel[a]) for a in AXES}
    volume, t = prediction["volume"], prediction["tool_offset"]
    if not all(region[a][0] - 1e-6 <= volume[a][0] <= volume[a][1] <= region[a][1] + 1e-6
               for a in AXES):
        raise InputError(f"the export's fit volume {_box(volume)} mm is not inside the "
                         f"re-check's measured region {_box(region)} mm: the re-check map does "
                         "not measure what the prediction is of; re-check over the fit volume",
                         str(path))
    datum = (src.summary or {}).get("datum")
    keys = ("datum_free_rms_mm", "datum_free_u_rms_mm", "datum_free_max_mm",
            "datum_free_u_max_mm")
    stored = isinstance(datum, dict) and all(k in datum for k in keys)
    mapped_at = datum.get("tool_offset_mm") if stored else None
    if (stored and _box(region) == _box(volume) and isinstance(mapped_at, list)
            and len(mapped_at) == 3 and _offset(mapped_at) == _offset(t)):
        return datum, f"summary.json's datum (the re-check's measured region {_box(region)} " \
            f"mm at tool offset {_offset(t)} mm, as the export's)", state
    from app.errormap.datum import datum_summary

    pitch = (src.data.get("kinematics") or {}).get("pitch") or None
    same = _box(region) == _box(volume)
    datum = datum_summary(src.model, pitch, region if same else volume, t)
    was = (f"; summary.json's datum is at tool offset {_offset(mapped_at)} mm over "
           f"{_box(region)} mm" if isinstance(mapped_at, list) else "")
    return datum, (f"recomputed from the re-check's model over the export's fit volume "
                   f"{_box(volume)} mm at its tool offset {_offset(t)} mm{was}"), state


@click.command("recheck")
@click.argument("recheck", type=click.Path(path_type=Path))
@click.option("--export", "export", required=True, type=click.Path(path_type=Path),
              metavar="FOLDER", help="The export whose prediction is judged (the folder volmap "
              "export -o wrote): its README.txt gives the prediction, the fit volume and the "
              "tool offset it is of.")
@click.option("--rms", "rms", metavar="VALUE,U",
              help="The export's predicted datum-free RMS and its U, µm, as printed ('as a "
              "re-check map shows it ...: RMS 5.39 +- 0.12 um' gives 5.39,0.12): checked "
              "against README.txt's.")
@click.option("--max", "peak", metavar="VALUE,U",
              help="The export's predicted datum-free max and its U, µm: checked as --rms.")
@click.option("--alpha", "alpha", type=DECIMAL, default=0.001, show_default=True,
              help="False-alarm rate: a right prediction is called 'differs' with probability "
              "at most alpha.")
@click.option("--json", "as_json", is_flag=True, help="Print the verdict as JSON.")
def recheck_command(recheck: Path, export: Path, rms: str | None, peak: str | None,
                    alpha: float, as_json: bool) -> None:
    """Judge the re-check map RECHECK (a session or model.json measured with the tables of
    the export FOLDER loaded) against that export's prediction, over its fit volume at its
    tool offset: each datum-free figure within k sqrt(u_p^2 + u_r^2), u_r RECHECK's own
    1-sigma (docs/errormap.md, "A re-check's verdict"). Exit 0 agrees, 1 differs, 2 bad
    input."""
    from reports.recheck import recheck_verdict

    if not 0.0 < alpha <= 0.5:
        raise InputError(f"--alpha {alpha:g}: must be in (0, 0.5]")
    given = {f: figure_flag(text, flag) for f, flag, text in (
        ("rms", "--rms", rms), ("max", "--max", peak)) if text is not None}
    p = export_prediction(export)
    for f, (value, u) in given.items():  # printed at 0.01 µm: the same prediction or another
        if abs(value - p[f]) > 6e-6 or abs(u - p[f"u_{f}"]) > 3e-6:
            raise InputError(f"--{f} {rms if f == 'rms' else peak}: not the prediction of "
                             f"--export {export} ({f.upper() if f == 'rms' else f} "
                             f"{p[f] * 1e3:.2f} +- {2 * p[f'u_{f}'] * 1e3:.2f} um over "
                             f"{p['text'][0]} mm at tool offset {p['text'][1]} mm)")
    datum, of, state = recheck_datum(recheck, p)
    try:
        v = recheck_verdict(p, datum, alpha)
    except ValueError as exc:
        raise InputError(str(exc), str(recheck)) from None
    where = f"the re-check's figures: {of}"
    note = ("" if state == "on" else "; the re-check map does not record its compensation "
            "state (volmap run --compensation on)")
    if as_json:
        click.echo(json.dumps({**v, "where": where, "compensation": state,
                               "fit_volume_mm": p["volume"],
                               "tool_offset_mm": list(p["tool_offset"])}, indent=2))
    else:
        click.echo(f"volmap recheck: {v['text']}")
        click.echo(f"  {where}{note}")
    raise SystemExit(0 if v["verdict"] == "agrees" else 1)


__all__ = ["PREDICTION", "export_prediction", "figure_flag", "recheck_command",
           "recheck_datum"]
