"""The report's "Traceability and conditions" section: what a calibration certificate states.

Three parts, each from what the session records and nothing else:

- **Traceability**: the tracker's identity (its answer to ``*IDN?``, journaled at the run's
  start), its calibration certificate and due date (the plan's ``[tracker]`` table), the
  machine's name and serial, the software's version and git commit.
- **Temperature**: the reference temperature (20 °C, ISO 1), whether the distances were
  compensated for the air and by whom, the air temperature range, the machine's scale
  temperatures and expansion coefficient and the correction to 20 °C made with them (the map's
  ``thermal``, app/errormap/thermal.py), or that none was recorded and none applied.
- **What the uncertainty contains** (:mod:`app.uncertainty_scope`).
"""

from __future__ import annotations

import datetime
import math

import numpy as np

from reports.html import esc, fmt, table

NO_CALIBRATION = "the tracker's calibration is not recorded in this session"
REFERENCE_TEMPERATURE = ("Reference temperature 20 °C (ISO 1): the lengths a calibration "
                         "states are those at 20 °C.")
MACHINE_TEMPERATURE_COLUMNS = ("machine_temperature", "scale_temperature",
                               "workpiece_temperature")
"""Observation columns (a table's extra columns) that would hold machine temperatures."""


def _meta(d, key: str) -> str:
    return str(d.meta.get(key, "") or "").strip()


def tracker_identity_text(d) -> str:
    """``Acme AT960, serial 4711, firmware 2.3`` or why it is not known."""
    maker, model = _meta(d, "tracker_maker"), _meta(d, "tracker_model")
    serial, firmware = _meta(d, "tracker_serial"), _meta(d, "tracker_firmware")
    if maker or model or serial:
        return (f"{maker} {model}".strip() + (f", serial {serial}" if serial else "")
                + (f", firmware {firmware}" if firmware else ""))
    answer = _meta(d, "tracker_identity")
    if answer:
        return f"not known: the tracker's identity query was {answer}"
    return "not recorded in this session"


def calibration_text(d) -> str:
    """The traceability sentence on the tracker's calibration (certificate, due date)."""
    cert, due = _meta(d, "tracker_certificate"), _meta(d, "tracker_calibration_due")
    done = _meta(d, "tracker_calibrated")
    if not cert and not due:
        return NO_CALIBRATION[0].upper() + NO_CALIBRATION[1:] + (
            " (give the certificate number and due date in the plan's [tracker] table: "
            "certificate, calibrated_by, calibrated, calibration_due)") + "."
    lab = _meta(d, "tracker_calibrated_by")
    parts = [f"The tracker's calibration certificate: {cert or 'number not given'}"
             + (f", issued by {lab}" if lab else ", issuing laboratory not given")
             + (f", calibrated {done}" if done else "")
             + (f", next calibration due {due}" if due else ", due date not given") + "."]
    run_day = _run_date(d)
    before = _day(done) is not None and run_day is not None and run_day < _day(done)
    if before:  # a certificate covers what was measured after the calibration, not before
        parts.append(f"The run ({run_day.isoformat()}) was BEFORE that calibration: the "
                     "certificate does not cover it.")
    elif due and run_day and _day(due) is not None:
        parts.append(f"At the run ({run_day.isoformat()}) the calibration was "
                     + ("OVERDUE." if _day(due) < run_day else "within its period."))
    return " ".join(parts)


def _day(text: str) -> datetime.date | None:
    """An ISO date of the session's metadata, or None if it is not one."""
    try:
        return datetime.date.fromisoformat(text)
    except ValueError:
        return None


def _run_date(d) -> datetime.date | None:
    text = _meta(d, "started") or str(getattr(d.s, "created", "") or "")
    try:
        return datetime.date.fromisoformat(text[:10])
    except ValueError:
        return None


def traceability_rows(d) -> list[list[str]]:
    """(what, value) rows of the traceability table."""
    from reports.data import machine_info

    info = machine_info(d.machine_text)
    serial = _meta(d, "machine_serial") or str(info.get("serial") or "")
    commit = _meta(d, "software_commit")
    return [["tracker", tracker_identity_text(d)],
            ["tracker calibration certificate", _meta(d, "tracker_certificate")
             or "not recorded"],
            ["tracker calibrated by", _meta(d, "tracker_calibrated_by") or "not recorded"],
            ["tracker calibrated / next due", f"{_meta(d, 'tracker_calibrated') or '—'} / "
             f"{_meta(d, 'tracker_calibration_due') or 'not recorded'}"],
            ["machine", str(d.machine_name or "not recorded")],
            ["machine serial", serial or "not recorded"],
            ["software (measurement)", str(d.s.software or _meta(d, "software")
                                          or "not recorded")],
            ["software commit (measurement)", commit or "not recorded in this session"],
            ["plan (SHA-256 of the text the run used)",
             input_digest_text(d, "plan_sha256", str(getattr(d.s, "plan_text", "") or ""))],
            ["machine file (SHA-256 of the text the run used)",
             input_digest_text(d, "machine_sha256",
                               str(getattr(d.s, "machine_text", "") or ""))]]


def input_digest_text(d, key: str, held: str) -> str:
    """The SHA-256 the run journaled of its plan or machine file (metadata ``key``), checked
    against the text the session holds (review 4, finding 3: a session built from files
    edited during the run judged against another tolerance)."""
    import hashlib

    recorded = _meta(d, key)
    if not recorded:
        return "not recorded by the run (a session of an older volmap, or imported)"
    if hashlib.sha256(held.encode("utf-8")).hexdigest() != recorded:
        return f"{recorded} (NOT the text this session holds)"
    return recorded


def air_compensation_text(d) -> str:
    """Who compensated the distances for the air (the solve's ``air``, the tracker protocol)."""
    air = str(d.solve_summary.get("air", "") or "")
    if air.startswith("edlen"):
        return (f"The network solve compensated the distances for the air itself ({air}, "
                "volmap solve --air edlen) from the air logged at every reading, taking them "
                "as uncompensated readings; the error map (volmap map) uses the distances as "
                "read, i.e. as the tracker compensated them.")
    source = str(d.s.source or "")
    if source.startswith("csv"):
        return ("The distances were taken as already compensated for the air by the tracker "
                "(imported table; volmap applied no air compensation).")
    return ("The distances are compensated for the air by the tracker itself (the tracker "
            "protocol's MEAS distances are air-compensated, docs/tracker-protocol.md); volmap "
            "applied no further air compensation.")


def temperature_parts(d) -> list[str]:
    """Sentences of the temperature paragraph."""
    obs = d.s.observations
    parts = [REFERENCE_TEMPERATURE, air_compensation_text(d)]
    t = obs["temperature"].to_numpy(float) if "temperature" in obs else np.array([])
    if len(t) and np.isfinite(t).any():
        parts.append(f"Air temperature at the tracker: {fmt(np.nanmin(t))} … "
                     f"{fmt(np.nanmax(t))} °C (span {fmt(np.nanmax(t) - np.nanmin(t))} K; "
                     "see Air data).")
    else:
        parts.append("No air temperature is recorded in this session.")
    thermal = d.map_summary.get("thermal") if isinstance(d.map_summary, dict) else None
    if isinstance(thermal, dict) and thermal.get("corrected"):
        parts.append(thermal_text(thermal))
        return parts
    recorded = (thermal.get("temperature_source") or {}) if isinstance(thermal, dict) else {}
    if recorded.get("kind") == "recorded":  # recorded, not corrected (findings 2, 9)
        when = ("with the readings" if str(recorded.get("source", "")).startswith(
            "the table's") else "during the run")
        parts.append(f"Machine scale temperature recorded {when} "
                     f"({recorded.get('source')}): {recorded_text(recorded)}. The map is not "
                     "corrected to 20 °C: "
                     f"{str(thermal.get('note', '')).removesuffix(': not corrected')}.")
        return parts
    # an imported table's extra columns are kept apart from the observations (review 2, 19)
    columns = {c: obs[c] for c in obs.columns} | {c: d.s.extra[c] for c in d.s.extra.columns}
    found = [c for c in MACHINE_TEMPERATURE_COLUMNS if c in columns]
    ranges = []
    for c in found:
        try:
            v = np.asarray(columns[c], float)
        except (TypeError, ValueError):
            continue
        if np.isfinite(v).any():
            ranges.append(f"{c.replace('_', ' ')} {fmt(np.nanmin(v))} … {fmt(np.nanmax(v))} °C")
    if ranges:
        parts.append("Machine temperatures recorded: " + "; ".join(ranges)
                     + ". No thermal expansion correction of the machine was applied: the "
                     "map is that of the machine at that temperature, not at 20 °C.")
    else:
        parts.append("Machine temperatures are not recorded in this session (no machine, "
                     "scale or workpiece temperature, no expansion coefficient), and no "
                     "thermal expansion correction of the machine was applied: the map is "
                     "that of the machine at its temperature during the run, not at 20 °C.")
    return parts


def thermal_text(thermal: dict) -> str:
    """The sentence on the machine's temperature when the map was corrected to 20 °C."""
    def axes(key: str, unit: str, digits: str = ".2f") -> str:
        v = thermal.get(key) or {}
        values = [float(v[a]) for a in "XYZ" if a in v]
        if len(values) == 3 and max(values) - min(values) < 1e-12:
            return f"{values[0]:{digits}} {unit}"
        return ", ".join(f"{a} {float(v[a]):{digits}}" for a in "XYZ" if a in v) + f" {unit}"

    src = thermal.get("temperature_source") or {}
    where = (f"recorded during the run ({src.get('source')}: {recorded_text(src)}; the mean "
             "is used, its u includes the drift, rectangular over the span, GUM 4.3.7)"
             if src.get("kind") == "recorded" else "the plan's [conditions]")
    drift = ("Gradients along the machine are not corrected." if src.get("kind") == "recorded"
             else "Temperature changes during the run and gradients along the machine are not "
             "corrected.")
    return (f"Machine scale temperatures ({where}): "
            + axes("temperature_c", "°C") + " (u " + axes("temperature_u_c", "K", "#.2g")
            + "); "
            "expansion coefficient of the scales (the machine file's [thermal]): "
            + axes("expansion_ppm_per_k", "ppm/K", ".3g") + " (u "
            + axes("expansion_u_ppm_per_k", "ppm/K", ".3g") + "). The error map is corrected "
            "to 20 °C for the scales' expansion, " + axes("correction_ppm", "ppm", ".3g")
            + " of the positions from the reference, with u " + axes("u_ppm", "ppm", ".3g")
            + " in the map's uncertainty (Type B). " + drift)


def recorded_text(src: dict) -> str:
    """The run's machine temperature readings in a few words (summary.json
    ``thermal.temperature_source``)."""
    return (f"{src.get('readings')} readings, {src['start_c']:.3f} °C at the start, "
            f"{src['end_c']:.3f} °C at the end, mean {src['mean_c']:.3f} °C, span "
            f"{src['span_k']:.3f} K")


def contents(d) -> dict:
    """The uncertainty contents: the map's summary.json's, else from the solve's sigma."""
    from app.uncertainty_scope import uncertainty_contents

    stored = d.map_summary.get("uncertainty_contents")
    if isinstance(stored, dict) and stored.get("included"):
        return stored
    sm = d.solve_summary
    scale = _meta(d, "tracker_scale_u_ppm")
    try:
        scale_ppm = float(scale) if scale else None
    except ValueError:
        scale_ppm = None
    fit = d.map_summary.get("fit") if isinstance(d.map_summary.get("fit"), dict) else None
    adjustment = {"sigma0": sm.get("sigma0"), "covariance_scale": sm.get("covariance_scale"),
                  "dof": sm.get("redundancy")}
    return uncertainty_contents(_number(sm.get("sigma_offset_mm")), _number(sm.get("sigma_ppm")),
                                fit, scale_ppm if scale_ppm is None or math.isfinite(scale_ppm)
                                else None, adjustment=adjustment)


def _number(v) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def section(d) -> str:
    """The section's HTML (every user text escaped)."""
    c = contents(d)
    rows = ([["included", i["name"], i["what"]] for i in c.get("included", [])]
            + [["NOT included", i["name"], i["what"]] for i in c.get("not_included", [])]
            + [["compared, not in u", i["name"], i["what"]] for i in c.get("compared", [])])
    return ("<h3>Traceability</h3>"
            + table(["traceability", "recorded"], traceability_rows(d))
            + f"<p>{esc(calibration_text(d))}</p>"
            + "<h3>Temperature</h3><p>" + esc(" ".join(temperature_parts(d))) + "</p>"
            + "<h3>What the uncertainty contains</h3>"
            + f'<p class="note">{esc(c.get("coverage", ""))}; {esc(c.get("type", ""))}. The '
            "effects listed as not included are systematic for the whole session and are not "
            "in any u, U or verdict of this report"
            + ("; those listed as compared are stated beside u, not added to it"
               if c.get("compared") else "") + ".</p>"
            + table(["in u", "contribution", "what"], rows))


__all__ = ["NO_CALIBRATION", "section"]
