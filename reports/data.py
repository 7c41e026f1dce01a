"""What the reports read: error maps from sessions or model.json files, tolerances, verdicts.

Pure reading and arithmetic (no HTML): :func:`load_map` gives an error map with its machine name,
tolerances and time from either a session (``/results/map``) or a ``model.json``;
:func:`tolerance_for` finds the machine file's tolerance of a component; :func:`verdict` checks a
map against the tolerances. Units: the maps hold mm and rad; tolerances are µm / µrad.
"""

from __future__ import annotations

import json
import os
import tempfile
import tomllib
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from app.errormap.model import AXES, COMPONENTS, SQUARENESS, is_rotation, is_straightness
from app.errormap.volumetric import grid_nodes, region_axes, volumetric_with_u  # noqa: F401
from app.errors import InputError, VolmapError

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
SAMPLES = 51
"""Positions per axis at which components are sampled (compare, ranges)."""


class ReportError(VolmapError):
    """Bad input to report / compare / history (exit status 2)."""


def is_session(path: str | Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(8) == HDF5_MAGIC
    except OSError:
        return False


def machine_tolerances(machine_text: str) -> dict:
    """The ``[tolerances]`` table of a machine TOML text ({} if none or unreadable)."""
    if not machine_text:
        return {}
    try:
        doc = tomllib.loads(machine_text)
    except tomllib.TOMLDecodeError:
        return {}
    tol = doc.get("tolerances", {})
    return tol if isinstance(tol, dict) else {}


def volumetric_labels(max_offset_mm: float, grid_offset_mm=(0.0, 0.0, 0.0)) -> dict[str, str]:
    """The one wording of the two largest volumetric errors (the demo summary and the report).

    ``measured``: at the measured reflector positions, whose offsets from the tool point (up
    to ``max_offset_mm`` long) add the angular errors times their lever arms; ``grid``: the
    modelled error in the measured region (edges and corners included) at the tool offset the
    map was made for (0 by default), which is what the verdict checks
    (:func:`app.errormap.volumetric.volumetric_with_u`).
    """
    t = ", ".join(f"{v:g}" for v in grid_offset_mm)
    t = "0" if all(v == 0 for v in grid_offset_mm) else f"({t}) mm"
    return {"measured": f"at the measured reflector positions (offsets up to "
                        f"{max_offset_mm:.0f} mm)",
            "grid": f"in the measured region at tool offset {t} (the verdict's)"}


def session_machine_text(s) -> str:
    """The machine file of a session: the one it holds (a run, ``volmap import --machine``),
    else the one its error map was made with (``volmap map --machine``, kept in
    ``/results/map/machine_toml``); "" if neither."""
    if s.machine_text:
        return s.machine_text
    found = s.results.get("map")
    text = found.arrays.get("machine_toml", "") if found is not None else ""
    return str(text) if text else ""


NOT_RECORDED = ("not recorded in the imported data (give the machine file to volmap import "
                "--machine or volmap map --machine)")
"""What a report says for the machine of an imported session that names none."""


def machine_info(machine_text: str) -> dict:
    """The ``[machine]`` table of a machine TOML text ({} if none or unreadable)."""
    try:
        info = tomllib.loads(machine_text).get("machine", {}) if machine_text else {}
    except tomllib.TOMLDecodeError:
        return {}
    return info if isinstance(info, dict) else {}


def machine_compensation(machine_text: str, where: str):
    """The ``[compensation]`` table of a session's machine file
    (:class:`procedures.machine.CompensationConfig`), or None when there is none.

    Raises
    ------
    InputError
        The machine file is refused by the machine-file reader (``where`` names it).
    """
    config = machine_config(machine_text, where)
    return None if config is None else config.compensation


def machine_config(machine_text: str, where: str):
    """A session's machine file as :func:`procedures.machine.load_machine` reads it, or
    None when the session has none (raises as :func:`machine_compensation`)."""
    if not machine_text.strip():
        return None
    from procedures.machine import load_machine

    with tempfile.TemporaryDirectory(prefix="volmap-") as folder:
        tmp = Path(folder) / "machine.toml"
        tmp.write_text(machine_text, encoding="utf-8")
        try:
            return load_machine(tmp)
        except InputError as exc:
            raise InputError(exc.message, where, exc.line) from None


def model_from_json_text(text: str, where: str):
    """(ErrorMap, data) from model.json text (as :func:`app.errormap.io.read_model`)."""
    from app.errormap.io import read_model

    fd, name = tempfile.mkstemp(suffix=".json")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        try:
            return read_model(name)
        except InputError as exc:
            raise InputError(exc.message, path=where) from None
    finally:
        os.unlink(name)


@dataclass
class MapSource:
    """An error map and what is known about where it came from.

    Attributes
    ----------
    path : str
    model : ErrorMap
    data : dict
        The model.json content.
    machine : str
        The machine name (model.json's ``machine``).
    tolerances : dict
        From the session's machine file ({} for a bare model.json).
    started : str
        ISO time of the measurement (session metadata ``started``, else its creation; a bare
        model.json: the file's modification time).
    summary : dict
        The map summary stored in the session ({} for a bare model.json).
    kind : str
        ``"session"`` or ``"model"``.
    recorded_machine : str
        The machine the session says it measured (a run: its machine file's name; an import:
        the table's ``# machine:`` line); "" for a bare model.json or an unnamed import.
    serial : str
        The machine's serial number where the session's machine file states one.
    not_determined : dict
        Component -> why, for what the map reports as not determined (model.json
        ``not_determined``, where the map states it).
    measured_at : str
        ISO time the measurement started, where the session records it (its metadata's
        ``started``: the run's start, or an imported table's ``# started:`` line); "" for a
        bare model.json or a session without it (``started`` is then a file's time).
    readings : str
        A digest of a session's readings (station, segment, point, distance of every row):
        two sessions with equal digests hold one measurement; "" for a bare model.json.
    reading_keys : frozenset of str
        One key per reading (:func:`reading_keys`: station, segment, point, distance and,
        where recorded, time): how many readings two sessions share; empty for a bare
        model.json.
    """

    path: str
    model: object
    data: dict
    machine: str
    tolerances: dict = field(default_factory=dict)
    started: str = ""
    summary: dict = field(default_factory=dict)
    kind: str = "model"
    recorded_machine: str = ""
    serial: str = ""
    not_determined: dict = field(default_factory=dict)
    measured_at: str = ""
    readings: str = ""
    reading_keys: frozenset = field(default_factory=frozenset)


def readings_digest(observations) -> str:
    """SHA-256 of the readings' station, segment, point and distance (the raw measurement: a
    map made again from them, with other options or excluded readings, is of the same
    measurement)."""
    import hashlib

    h = hashlib.sha256()
    for column in ("station", "segment", "point"):
        if column in observations.columns:
            h.update("\x1f".join(observations[column].astype(str)).encode("utf-8"))
        h.update(b"\x1e")
    h.update(np.ascontiguousarray(observations["distance"].to_numpy(float)).tobytes())
    return h.hexdigest()


def reading_keys(observations) -> frozenset:
    """One key per reading: its station, segment, point, distance (every bit of the float)
    and, where the table records it, its time (s since 1970). Two sessions of different runs
    share none (another tracker placement and time for every reading); a session resumed or
    copied and partly re-measured shares most of them with its original (review 3, finding
    14). Rows with equal keys count once."""
    n = len(observations)
    parts = [observations[c].astype(str).to_numpy() if c in observations.columns
             else np.full(n, "") for c in ("station", "segment", "point")]
    parts.append(np.array([float(v).hex() for v in observations["distance"].to_numpy(float)]))
    if "time" in observations.columns:
        parts.append(np.array([float(v).hex() for v in observations["time"].to_numpy(float)]))
    return frozenset("\x1f".join(row) for row in zip(*parts, strict=True))


def _map_summary(text) -> dict:
    """The stored map's summary.json as far as compare and history use it: an object whose
    ``volumetric_mm`` figures are finite numbers (a damaged or edited one: {} or fewer keys)."""
    import math

    try:
        summary = json.loads(str(text))
    except (json.JSONDecodeError, RecursionError):
        return {}
    if not isinstance(summary, dict):
        return {}
    vol = summary.get("volumetric_mm")
    vol = vol if isinstance(vol, dict) else {}
    summary["volumetric_mm"] = {k: float(v) for k, v in vol.items() if isinstance(v, int | float)
                                and not isinstance(v, bool) and math.isfinite(v)}
    return summary


def load_map(path: str | Path) -> MapSource:
    """A :class:`MapSource` from a session (with ``/results/map``) or a model.json file."""
    where = str(path)
    if not Path(path).is_file():
        if Path(path).exists():
            from app.paths import check_input

            check_input(Path(path))  # names a folder, FIFO or device
        raise InputError("not found (a session file or a model.json)", path=where)
    if is_session(path):
        from app.session import read_session

        s = read_session(path)
        if "map" not in s.results or "model_json" not in s.results["map"].arrays:
            raise InputError("the session has no error map yet (run volmap map first)",
                             path=where)
        m, data = model_from_json_text(str(s.results["map"].arrays["model_json"]), where)
        summary = _map_summary(s.results["map"].attrs.get("summary_json", "{}"))
        started = s.metadata.get("started") or s.created
        # which machine was measured is the session's own record (a run's machine file, an
        # import's --machine or '# machine:' line), never the file the map was made with
        recorded = str(s.machine_name or s.metadata.get("machine") or "")
        serial = str(machine_info(s.machine_text).get("serial") or "")
        check_finite(m, where)
        return MapSource(where, m, data, str(data.get("machine") or s.machine_name),
                         machine_tolerances(session_machine_text(s)), started, summary,
                         "session",
                         recorded, serial, not_determined_of(data),
                         str(s.metadata.get("started") or ""), readings_digest(s.observations),
                         reading_keys(s.observations))
    from app.errormap.io import read_model

    m, data = read_model(path)
    check_finite(m, where)
    mtime = datetime.fromtimestamp(Path(path).stat().st_mtime, UTC)
    return MapSource(where, m, data, str(data.get("machine", "")), {},
                     mtime.isoformat(timespec="seconds").replace("+00:00", "Z"), {}, "model",
                     not_determined=not_determined_of(data))


def check_finite(model, where: str) -> None:
    """Refuse a map whose parameters or covariance are not finite numbers (one line)."""
    bad = [p.label for p, c in zip(model.params, model.coef, strict=True) if not np.isfinite(c)]
    if bad:
        raise InputError(f"the error map's parameter {bad[0]} is not a finite number", path=where)
    cov = np.asarray(model.cov, float)
    if not np.all(np.isfinite(cov)):
        i = int(np.argwhere(~np.isfinite(cov))[0][0])
        raise InputError(f"the error map's covariance of {model.params[i].label} is not finite",
                         path=where)
    if np.any(np.diag(cov) < 0):
        i = int(np.flatnonzero(np.diag(cov) < 0)[0])
        raise InputError(f"the error map's variance of {model.params[i].label} is negative",
                         path=where)


def not_determined_of(data: dict) -> dict:
    """Component -> reason from model.json ``not_determined`` (a list or a table), if any."""
    nd = data.get("not_determined") if isinstance(data, dict) else None
    if isinstance(nd, dict):
        return {str(k): str(v) for k, v in nd.items()}
    if isinstance(nd, list):
        return {str(k): "not determined" for k in nd}
    return {}


def positions(model, axis: str, n: int = SAMPLES, region: dict | None = None) -> np.ndarray:
    """``n`` equally spaced positions of ``axis``, mm, ends included: over ``region[axis]``
    when a region (:func:`measured_region`) is given, else over the travel."""
    lo, hi = region[axis] if region else model.kinematics.travel[axis]
    return np.linspace(lo, hi, n)


def unit_of(name: str) -> tuple[str, float]:
    """Display unit and factor from mm / rad: ("µrad", 1e6) or ("µm", 1e3)."""
    if name in SQUARENESS or is_rotation(name):
        return "µrad", 1e6
    return "µm", 1e3


def component_group(name: str) -> str:
    if name in SQUARENESS:
        return "squareness"
    if is_rotation(name):
        return "angular"
    if is_straightness(name):
        return "straightness"
    return "positioning"


def _number(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if np.isfinite(value) else None


def tolerance_for(name: str, tolerances: dict) -> tuple[float | None, str]:
    """The tolerance of a component or squareness in display units (µm / µrad) and its key.

    Looked up as ``<NAME>_um`` / ``<NAME>_urad`` (e.g. ``EXX_um``, ``EBX_urad``), then a table
    ``squareness_urad = {EC0Y = …}``, then the group: ``squareness_urad``, ``positioning_um``,
    ``straightness_um``, ``angular_urad`` (or ``rotation_urad``). (None, "") if not set.
    """
    unit = "urad" if unit_of(name)[0] == "µrad" else "um"
    own = f"{name}_{unit}"
    if _number(tolerances.get(own)) is not None:
        return _number(tolerances[own]), own
    group = component_group(name)
    keys = {"squareness": ["squareness_urad"], "angular": ["angular_urad", "rotation_urad"],
            "straightness": ["straightness_um"], "positioning": ["positioning_um"]}[group]
    for key in keys:
        value = tolerances.get(key)
        if isinstance(value, dict) and _number(value.get(name)) is not None:
            return _number(value[name]), f"{key}.{name}"
        if _number(value) is not None:
            return _number(value), key
    return None, ""


def component_range(model, name: str) -> tuple[float, float]:
    """(max - min, max |value|) of a component over its travel, display units."""
    q = positions(model, name[2])
    v, _ = model.component(name, q)
    f = unit_of(name)[1]
    return float((v.max() - v.min()) * f), float(np.abs(v).max() * f)


def volumetric_grid(model, pitch: dict | None = None, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    """|modelled error| on a grid over the travel, µm."""
    return np.linalg.norm(model.error(grid_nodes(model, pitch), t), axis=1) * 1e3


def measured_region(model, data: dict | None) -> dict | None:
    """Axis -> (lo, hi) mm measured, where model.json states it (``measured_range_mm``) and it
    is narrower than the travel on some axis; else None."""
    rng = (data or {}).get("measured_range_mm") if isinstance(data, dict) else None
    if not isinstance(rng, dict):
        return None
    try:
        region = {a: (float(rng[a][0]), float(rng[a][1])) for a in AXES}
    except (KeyError, TypeError, ValueError, IndexError):
        return None
    travel = model.kinematics.travel
    narrower = any(region[a][0] > travel[a][0] + 1e-6 or region[a][1] < travel[a][1] - 1e-6
                   for a in AXES)
    return region if narrower else None


RANGE_DRAWS = 4000
"""Monte Carlo draws for the u of a component's range (fixed seed: reports are reproducible)."""


def component_range_with_u(model, name: str, region: dict | None = None
                           ) -> tuple[float, float]:
    """Range (max − min, :data:`SAMPLES` positions) of a component and its 1σ (display units),
    over ``region[axis]`` (the measured part of the travel, :func:`measured_region`) when a
    region is given, else over the travel.

    The range is not linear in the parameters (where the extremes lie moves with them), so its
    u is a Monte Carlo: the standard deviation of the range over :data:`RANGE_DRAWS` draws of
    the component's parameters from N(value, covariance) (seed 0).
    """
    from app.errormap.model import basis

    q = positions(model, name[2], region=region)
    idx = [j for j, p in enumerate(model.params) if p.name == name]
    f = unit_of(name)[1]
    if not idx:
        return 0.0, 0.0
    B = np.column_stack([basis(model.kinematics, name, model.params[j].order, q) for j in idx])
    v = B @ model.coef[idx]
    C = model.cov[np.ix_(idx, idx)]
    w, V = np.linalg.eigh((C + C.T) / 2.0)
    root = V * np.sqrt(np.clip(w, 0.0, None))  # C = root rootᵀ (also when C is singular)
    rng = np.random.default_rng(0)
    draws = B @ (model.coef[idx][:, None] + root @ rng.standard_normal((len(idx), RANGE_DRAWS)))
    ranges = draws.max(axis=0) - draws.min(axis=0)
    return float((v.max() - v.min()) * f), float(np.std(ranges, ddof=1) * f)


POSITIONING = ("EXX", "EYY", "EZZ")
"""The components whose range the length-scale terms change to first order."""


def _complete(check: dict, gaps: list[str]) -> dict:
    """``check`` as judged when its U lacks the length-scale terms ``gaps``
    (:func:`reports.decision.u_gaps`): a proven decision becomes "undecided" with the gaps as
    ``incomplete`` (what it would be with this U alone stays in ``decision_without_gaps``)."""
    if not gaps:
        return check
    return {**check, "decision_without_gaps": check["decision"], "decision": "undecided",
            "incomplete": list(gaps)}


def undetermined_of(summary: dict | None) -> dict[str, str]:
    """Components and squareness of the map (summary.json ``not_determined``) whose values
    carry a truncation bias that no u covers: orders the rank analysis fixed to 0, a fixed
    parameter merged into them, or not identified at all (app/errormap/assess.py). Between the
    measured positions such a component is whatever the fixed orders make it: a B-spline map
    of 3 spans on 5 positions an axis put the datum-free volumetric max at 42.3 µm, noise
    free, where the simulated machine has 29.9 µm, with u 1.2 µm. A component whose only
    reason is a large u is not here: its U covers it."""
    nd = (summary or {}).get("not_determined") or {}
    if isinstance(nd, list):
        nd = {str(k): "not determined" for k in nd}
    return {str(k): str(v) for k, v in nd.items()
            if "truncation bias" in str(v) or str(v).startswith(("not identified",
                                                                 "not determined"))}


def _determined(check: dict, names: list[str]) -> dict:
    """``check`` as judged when its value rests on the components ``names`` that the data do
    not determine (:func:`undetermined_of`): a proven decision becomes "undecided" with the
    names as ``undetermined`` (the decision with this U alone in ``decision_determined``)."""
    if not names:
        return check
    return {**check, "decision_determined": check.get("decision_without_gaps",
                                                      check["decision"]),
            "decision": "undecided", "undetermined": sorted(names)}


def verdict(model, summary: dict, tolerances: dict, pitch: dict | None = None,
            region: dict | None = None) -> dict:
    """Check an error map — the machine before compensation — against the machine file's
    tolerances with the ISO 14253-1 decision rule, U = 2u (:func:`reports.decision.iso14253`).

    Returns ``{"verdict": "pass"|"fail"|"undecided"|"no tolerances", "checks": [...],
    "unchecked": [...]}``: "fail" when any check proves non-conformance (value − U >
    tolerance), "pass" when every check proves conformance (value + U ≤ tolerance), else
    "undecided". Each check: name, what, value, u, U, tolerance, unit, key, decision. A check
    of a length (volumetric, EXX/EYY/EZZ) whose U lacks the machine temperature or the
    tracker's scale (:func:`reports.decision.u_gaps`, review 2 finding 1) is "undecided" with
    ``incomplete`` (the gaps, also the verdict's ``incomplete``) whatever its value. The
    volumetric checks use the modelled error over the grid (``pitch``, tool offset 0, frame
    terms removed; :func:`volumetric_with_u`); squareness its magnitude; components their range
    (max − min, u by Monte Carlo: :func:`component_range_with_u`). With a ``region``
    (:func:`measured_region`) the grid and the ranges are judged inside it only:
    outside, the map extrapolates and its values are not determined by the data.
    """
    from app.uncertainty_scope import network_statement
    from reports.decision import iso14253, u_gaps

    checks = []
    used = set()
    gaps = u_gaps(summary)  # review 2, finding 1: no proof from a U without its scale terms
    # and none from a figure the data do not determine: the volumetric error rests on every
    # component, a component's range or a squareness on itself
    undetermined = undetermined_of(summary)
    vol = volumetric_with_u(model, pitch, region)
    ref = ", ".join(f"{a} {float(r):g}" for a, r in zip("XYZ", model.kinematics.reference,
                                                        strict=True))
    where = ("the measured region (edges included), tool offset 0" if region else
             "the whole travel (the map states no measured region), tool offset 0"
             ) + f", relative to the reference {ref} mm"
    # u of a rejected model fit holds its lack of fit (a bias the Birge factor does not
    # cover, volumetric_with_u); not known (an older model.json): no decision
    known = vol["lack_of_fit"] != "unknown"
    for key, value, u, u_b, what in (
            ("volumetric_max_um", vol["max_um"], vol["u_max_um"], vol["u_lof_max_um"],
             f"max volumetric error in {where}"),
            ("volumetric_rms_um", vol["rms_um"], vol["u_rms_um"], vol["u_lof_rms_um"],
             f"RMS volumetric error in {where}")):
        tol = _number(tolerances.get(key))
        if tol is not None:
            used.add(key)
            checks.append(_determined(_complete(
                {"name": "volumetric " + key.split("_")[1], "what": what, "value": value,
                 "u": u, "u_lack_of_fit": u_b, "U": 2 * u, "tolerance": tol, "unit": "µm",
                 "key": key, "decision": iso14253(value, u, tol) if known else "undecided"},
                gaps), list(undetermined)))
    for name in (*SQUARENESS, *COMPONENTS):
        tol, key = tolerance_for(name, tolerances)
        if tol is None:
            continue
        used.add(key.split(".")[0])
        unit = unit_of(name)[0]
        if name in SQUARENESS:
            value, u = (abs(x) * 1e6 for x in model.scalar(name))
            what = "|squareness|"
        else:
            value, u = component_range_with_u(model, name, region)
            if region:
                lo, hi = region[name[2]]
                what = (f"range over the measured part of the travel ({name[2]} {lo:g}..{hi:g}"
                        f" mm; over the whole travel, extrapolated: "
                        f"{component_range(model, name)[0]:.2f} {unit}, not judged)")
            else:
                what = "range over the travel"
        check = {"name": name, "what": what, "value": value, "u": u, "U": 2 * u,
                 "tolerance": tol, "unit": unit, "key": key,
                 "decision": iso14253(value, u, tol)}
        # positioning (EXX, EYY, EZZ) carries the scales' expansion and the tracker's scale;
        # angles, squareness and straightness only to second order (k · slope, ~1e-10)
        check = _complete(check, gaps) if name in POSITIONING else check
        checks.append(_determined(check, [name] if name in undetermined else []))
    unchecked = sorted(k for k in tolerances if k not in used)
    decisions = {c["decision"] for c in checks}
    if not checks:
        v = "no tolerances"
    elif "does not conform" in decisions:
        v = "fail"
    elif decisions == {"conforms"}:
        v = "pass"
    else:
        v = "undecided"
    from app.errormap.datum import datum_summary

    # the figures above are relative to the reference position; the datum-free ones beside
    # them (not judged; docs/errormap.md "The reference position")
    return {"verdict": v, "checks": checks, "unchecked": unchecked, "volumetric": vol,
            "incomplete": gaps if any(c.get("incomplete") for c in checks) else [],
            "undetermined": sorted({n for c in checks for n in c.get("undetermined", ())}),
            "region": region, "u_statement": "; ".join(filter(None, (
                network_statement(summary.get("adjustment")), getattr(model, "u_statement", "")))),
            "datum": datum_summary(model, pitch, region)}


def model_pitch(model_or_data) -> dict:
    """The compensation pitch of a model.json dict ({} if not stated)."""
    if isinstance(model_or_data, dict):
        return dict((model_or_data.get("kinematics") or {}).get("pitch") or {})
    return {}
