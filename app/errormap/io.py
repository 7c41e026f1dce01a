"""model.json: everything needed to evaluate an error map, with units and conventions stated."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from app.errors import InputError
from app.textcheck import a_described, control_character, printable

from .identify import ErrorMap
from .model import AXES, COMPONENTS, FRAME, SQUARENESS, Kinematics, Parameter, is_straightness

BASES = ("legendre", "bspline")

SCHEMA = "volmap.errormap"
VERSION = 1

CONVENTIONS = (
    "error = actual - nominal (ISO 230-2); correction = -error. Components per ISO 230-1 "
    "(EXX positioning, EYX/EZX straightness, EAX/EBX/ECX roll/pitch/yaw of X, ...), each a "
    "function of its own axis position: sum_k c_k (P_k(u) - P_k(u_ref)), P_k Legendre (or "
    "cubic B-splines on uniform spans, basis 'bspline'), u = (2 q - min - max) / (max - min) "
    "over the travel; zero at the reference position; straightness without slope of its "
    "least-squares line over the travel (Legendre from P_2). Volumetric "
    "error: dp = sum_tool [delta_k + eps_k x r_k] - sum_work [delta_k + eps_k x r_k] + "
    "squareness (dx = -EC0Y y + EB0Z z, dy = -EA0Z z); r_k = positions of the tool-chain axes "
    "after k + tool offset (work chain: tool-chain positions + t + work axes up to k). "
    "A, B, C right-handed about +X, +Y, +Z. Frame terms (TX0..RZ0) are the measurement frame, "
    "not machine errors."
)


MAX_TRAVEL_MM = 100_000.0
"""Largest |position| of a travel limit, mm (100 m)."""
MAX_AXIS_NODES = 10_001
"""Largest number of compensation grid nodes along one axis ((max - min) / pitch + 1)."""
MAX_GRID_NODES = 2_000_000
"""Largest number of nodes of the volumetric grid (product over the axes)."""
MAX_VALUE = 10.0
"""Largest |coefficient| of a parameter, mm or rad (a 10 mm or 10 rad error is no map)."""


def to_json(m: ErrorMap, machine_name: str, pitch: dict[str, float] | None = None,
            claims=None) -> dict:
    """The model as JSON-ready dict; ``pitch`` (mm per axis) is the compensation pitch;
    ``claims`` (:class:`app.errormap.assess.Assessment`) adds the measured range and which
    components are determined."""
    k = m.kinematics
    p_value = m.p_value
    out = {
        "schema": SCHEMA, "version": VERSION, "machine": machine_name,
        "units": {"translation": "mm", "rotation": "rad", "positions": "mm"},
        "conventions": CONVENTIONS,
        "kinematics": {"tool_chain": list(k.tool_chain), "work_chain": list(k.work_chain),
                       "travel": {a: list(v) for a, v in k.travel.items()},
                       "reference": list(k.reference), "basis": k.basis, "spans": k.spans,
                       "pitch": dict(pitch) if pitch else None},
        "basis": k.basis, "degree": m.degree,
        "parameters": [{"name": p.name, "order": p.order, "value": float(c)}
                       for p, c in zip(m.params, m.coef, strict=True)],
        "covariance": m.cov.tolist(),
        "fixed": m.fixed,
        "fit": {"chi2": m.chi2, "dof": m.dof,
                "p_value": p_value if np.isfinite(p_value) else None,
                "residuals_explained": m.residuals_explained,
                "covariance_scale": float(m.cov_scale),
                "residual_max_mm": m.residual_max_mm, "residual_rms_mm": m.residual_rms_mm,
                **({} if m.cov_type_b is None else
                   {"type_b_factor": np.asarray(m.cov_type_b, float).tolist()})},
    }
    if claims is not None:
        out["measured_range_mm"] = {a: list(v) for a, v in claims.measured_range.items()}
        out["determined"] = {n: bool(v["determined"]) for n, v in claims.components.items()}
        out["not_determined"] = {n: v["reason"] for n, v in claims.components.items()
                                 if not v["determined"]}
    return out


def write_model(m: ErrorMap, machine_name: str, path: Path) -> None:
    Path(path).write_text(json.dumps(to_json(m, machine_name), indent=1) + "\n",
                          encoding="utf-8")


class _Bad(Exception):
    """A key of model.json that is wrong: (key, what is wrong)."""


def _get(data: dict, key: str, where: str):
    if not isinstance(data, dict):
        raise _Bad(where.rsplit(".", 1)[0] or where, "must be an object")
    if key not in data:
        raise _Bad(f"{where}", "missing")
    return data[key]


def _number(value, key: str, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Bad(key, f"must be a number (got {value!r:.40})")
    try:
        value = float(value)
    except OverflowError:  # an integer literal of hundreds of digits: JSON allows it
        raise _Bad(key, "must be a finite number (got an integer too large for a float)") from None
    if not math.isfinite(value):
        raise _Bad(key, f"must be a finite number (got {value})")
    if lo is not None and value < lo:
        raise _Bad(key, f"{value:g} is below {lo:g}")
    if hi is not None and value > hi:
        raise _Bad(key, f"{value:g} is above {hi:g}")
    return value


def _integer(value, key: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise _Bad(key, f"must be an integer in {lo}..{hi} (got {value!r:.40})")
    return value


def _bad_value(node) -> str | None:
    """Why a JSON value (or key) cannot stand in a model.json: not finite, or a text holding a
    control character (it would reach controller files and the reports); else None."""
    if isinstance(node, float) and not math.isfinite(node):
        return "not a finite number (NaN or Infinity)"
    if isinstance(node, str) and control_character(node) is not None:
        return (f"contains {a_described(control_character(node))}; control characters and "
                "line breaks are not allowed in text")
    return None


def _first_bad(node, key: str = "") -> tuple[str, str] | None:
    """(key, why) of the first value of a parsed JSON value that :func:`_bad_value` refuses
    (keys included), or None."""
    why = _bad_value(node)
    if why:
        return key or "(top level)", why
    items = node.items() if isinstance(node, dict) else (
        enumerate(node) if isinstance(node, list) else ())
    for k, v in items:
        if isinstance(k, str) and _bad_value(k):  # named with the character escaped: one line
            shown = printable(k, 40)
            return (f"{key}.{shown}" if key else shown), f"key {_bad_value(k)}"
        if v is None or isinstance(v, int) or (isinstance(v, float) and math.isfinite(v)):
            continue  # nothing _bad_value refuses, and no items: the covariance's numbers
        sub = f"{key}.{k}" if key and isinstance(k, str) else f"{key}[{k}]" if key else str(k)
        found = _first_bad(v, sub)
        if found:
            return found
    return None


MAX_TYPE_B_COLUMNS = 16
"""Most columns of ``fit.type_b_factor`` (one per Type B input: the tracker scale, three
axes' expansion coefficients)."""


def _type_b_factor(value, n: int) -> np.ndarray | None:
    """``fit.type_b_factor`` (optional; an older volmap did not write it): n rows of K ≤
    MAX_TYPE_B_COLUMNS finite numbers, the factor F of the Type B covariance F Fᵀ the
    covariance holds (ErrorMap.cov_type_b); raises _Bad."""
    if value is None:
        return None
    key = "fit.type_b_factor"
    if not isinstance(value, list) or len(value) != n:
        raise _Bad(key, f"must be a list of {n} rows (one per parameter)")
    widths = {len(row) if isinstance(row, list) else -1 for row in value}
    if len(widths) != 1 or not 0 < next(iter(widths)) <= MAX_TYPE_B_COLUMNS:
        raise _Bad(key, f"every row must be a list of the same 1 to {MAX_TYPE_B_COLUMNS} "
                   "numbers")
    return np.array([[_number(v, key, -MAX_VALUE, MAX_VALUE) for v in row] for row in value],
                    float)


def validate(data) -> tuple[Kinematics, int, list[Parameter], np.ndarray, np.ndarray,
                            dict[str, str], dict]:
    """Check every key of a parsed model.json (docs/errormap.md, "model.json"); raises _Bad."""
    if not isinstance(data, dict):
        raise _Bad("(top level)", "must be an object")
    k = _get(data, "kinematics", "kinematics")
    chains = []
    for key in ("tool_chain", "work_chain"):
        chain = _get(k, key, f"kinematics.{key}")
        if not isinstance(chain, list) or not all(a in AXES for a in chain):
            raise _Bad(f"kinematics.{key}", "must be a list of axis names X, Y, Z")
        chains.append(tuple(chain))
    if sorted(chains[0] + chains[1]) != sorted(AXES):
        raise _Bad("kinematics", "tool_chain + work_chain must hold X, Y, Z exactly once")
    travel_in = _get(k, "travel", "kinematics.travel")
    if not isinstance(travel_in, dict) or sorted(travel_in) != sorted(AXES):
        raise _Bad("kinematics.travel", "must map exactly X, Y, Z to [min, max] mm")
    travel = {}
    for a in AXES:
        key = f"kinematics.travel.{a}"
        v = travel_in[a]
        if not isinstance(v, list) or len(v) != 2:
            raise _Bad(key, "must be [min, max] mm")
        lo, hi = (_number(x, key, -MAX_TRAVEL_MM, MAX_TRAVEL_MM) for x in v)
        if not lo < hi:
            raise _Bad(key, f"min {lo:g} must be below max {hi:g}")
        travel[a] = (lo, hi)
    ref_in = _get(k, "reference", "kinematics.reference")
    if not isinstance(ref_in, list) or len(ref_in) != 3:
        raise _Bad("kinematics.reference", "must be three numbers x, y, z mm")
    reference = []
    for a, v in zip(AXES, ref_in, strict=True):
        lo, hi = travel[a]
        reference.append(_number(v, f"kinematics.reference.{a}", lo, hi))
    basis = k.get("basis", data.get("basis", "legendre"))
    for key, value in (("kinematics.basis", basis), ("basis", data.get("basis", basis))):
        if value not in BASES:
            raise _Bad(key, f"{value!r:.40} is not one of {', '.join(BASES)}")
    if data.get("basis", basis) != basis:
        raise _Bad("basis", f"{data['basis']!r} differs from kinematics.basis {basis!r}")
    spans = _integer(k.get("spans", 4), "kinematics.spans", 1, 50)
    pitch = k.get("pitch")
    if pitch is not None:
        if not isinstance(pitch, dict) or sorted(pitch) != sorted(AXES):
            raise _Bad("kinematics.pitch", "must map X, Y, Z to a pitch in mm (or be null)")
        total = 1
        for a in AXES:
            lo, hi = travel[a]
            step = _number(pitch[a], f"kinematics.pitch.{a}", 0.0, hi - lo)
            nodes = (hi - lo) / step + 1 if step > 0 else math.inf
            if not nodes <= MAX_AXIS_NODES:
                raise _Bad(f"kinematics.pitch.{a}", f"{step:g} mm gives more than "
                           f"{MAX_AXIS_NODES} nodes over the travel {lo:g}..{hi:g} mm")
            total *= round(nodes)
        if total > MAX_GRID_NODES:
            raise _Bad("kinematics.pitch", f"the grid would have {total} nodes (at most "
                       f"{MAX_GRID_NODES})")
    kin = Kinematics(chains[0], chains[1], travel, tuple(reference), basis, spans)
    degree = _integer(_get(data, "degree", "degree"), "degree", 2, 12)
    plist = _get(data, "parameters", "parameters")
    if not isinstance(plist, list):
        raise _Bad("parameters", "must be a list")
    params, coef, seen = [], [], set()
    for i, p in enumerate(plist):
        key = f"parameters[{i}]"
        name = _get(p, "name", f"{key}.name")
        order = _get(p, "order", f"{key}.order")
        if name in COMPONENTS:
            first = 2 if is_straightness(name) else 1
            last = spans + 2 if basis == "bspline" else degree
            order = _integer(order, f"{key}.order", first, last)
        elif name in SQUARENESS or name in FRAME:
            order = _integer(order, f"{key}.order", 0, 0)
        else:
            raise _Bad(f"{key}.name", f"unknown parameter {name!r:.40}")
        if (name, order) in seen:
            raise _Bad(key, f"{name} order {order} given twice")
        seen.add((name, order))
        params.append(Parameter(name, order))
        coef.append(_number(_get(p, "value", f"{key}.value"), f"{key}.value", -MAX_VALUE,
                            MAX_VALUE))
    cov_in = _get(data, "covariance", "covariance")
    n = len(params)
    if (not isinstance(cov_in, list) or len(cov_in) != n
            or not all(isinstance(r, list) and len(r) == n for r in cov_in)):
        raise _Bad("covariance", f"must be a {n} x {n} matrix (one row per parameter)")
    cov = np.array([[_number(v, f"covariance[{i}]") for v in row]
                    for i, row in enumerate(cov_in)], float).reshape(n, n)
    var = np.diag(cov)
    if n and (np.any(var < 0) or np.any(np.abs(cov - cov.T)
                                        > 1e-6 * np.sqrt(np.outer(var, var)) + 1e-300)):
        raise _Bad("covariance", "must be symmetric with non-negative variances")
    cov = (cov + cov.T) / 2
    fixed = data.get("fixed", {})
    if not isinstance(fixed, dict) or not all(isinstance(v, str) for v in fixed.values()):
        raise _Bad("fixed", "must map parameter labels to reasons (text)")
    fit = _get(data, "fit", "fit")
    _number(_get(fit, "chi2", "fit.chi2"), "fit.chi2", 0.0)
    _integer(_get(fit, "dof", "fit.dof"), "fit.dof", 0, 10**9)
    rng = data.get("measured_range_mm")
    if rng is not None:
        if not isinstance(rng, dict) or sorted(rng) != sorted(AXES):
            raise _Bad("measured_range_mm", "must map X, Y, Z to [min, max] mm")
        for a in AXES:
            key = f"measured_range_mm.{a}"
            v = rng[a]
            if not isinstance(v, list) or len(v) != 2:
                raise _Bad(key, "must be [min, max] mm")
            lo, hi = (_number(x, key, *travel[a]) for x in v)
            if lo > hi:
                raise _Bad(key, f"min {lo:g} above max {hi:g}")
    return kin, degree, params, np.array(coef, float), cov, dict(fixed), fit


def _kind_of_text(text: str) -> str:
    """`` (a CSV table?)`` or `` (a TOML plan or machine file?)`` for a text that is not JSON."""
    if text.lstrip()[:1] in ("{", "["):
        return ""
    first = next((ln.strip() for ln in text.splitlines()[:200]
                  if ln.strip() and not ln.lstrip().startswith("#")), "")
    if re.match(r"(\[[\w. \"-]+\]|[\w.\"-]+\s*=)", first):
        return " (a TOML plan or machine file?)"
    return " (a CSV table?)" if first.count(",") >= 2 else ""


def read_model(path: str | Path) -> tuple[ErrorMap, dict]:
    """An ErrorMap from model.json (for predict, export, compare), every key checked.

    Raises
    ------
    InputError
        A foreign or newer file, or any key that is missing, unknown, non-finite or absurd,
        named in one line (``<file>: <key>: <what is wrong>``).
    """
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("model file not found", path=where) from None
    except UnicodeDecodeError as exc:
        raw = Path(path).read_bytes()
        line = raw.count(b"\n", 0, exc.start) + 1
        kind = " (an HDF5 file: a volmap session?)" if raw.startswith(b"\x89HDF") else ""
        raise InputError(f"not UTF-8 text (byte 0x{raw[exc.start]:02x}): not a model.json{kind}",
                         path=where, line=line) from None
    except OSError as exc:
        raise InputError(f"cannot read the file ({exc.strerror or exc})", path=where) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        if not text.strip():
            raise InputError("the file is empty: not a model.json", path=where) from None
        raise InputError(f"not JSON ({exc.msg}; column {exc.colno}): not a model.json"
                         f"{_kind_of_text(text)}", path=where, line=exc.lineno) from None
    except (RecursionError, ValueError) as exc:
        raise InputError(f"not a readable model.json: {exc}", path=where) from None
    try:
        bad = _first_bad(data)
    except RecursionError:
        raise InputError("not a readable model.json: nested too deeply", path=where) from None
    if bad:
        raise InputError(f"{bad[0]}: {bad[1]}", path=where)
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise InputError(f"not a volmap error map (schema must be '{SCHEMA}')", path=where)
    if data.get("version") != VERSION:
        raise InputError(f"error map version {data.get('version')!r:.40}: this volmap reads "
                         f"version {VERSION}", path=where)
    if not isinstance(data.get("machine", ""), str):
        raise InputError(f"machine: must be a text (the machine's name), not "
                         f"{type(data['machine']).__name__}", path=where)
    try:
        kin, degree, params, coef, cov, fixed, fit = validate(data)
    except _Bad as exc:
        key, what = exc.args
        raise InputError(f"{key}: {what}", path=where) from None
    scale = fit.get("covariance_scale", 1.0)
    try:
        scale = float(scale) if isinstance(scale, int | float) and not isinstance(scale, bool) \
            else 1.0
    except OverflowError:  # an integer too large for a float
        scale = 1.0
    scale = scale if math.isfinite(scale) and scale > 0 else 1.0
    try:  # optional (an older volmap did not write them): the lack-of-fit term
        sizes = [_number(fit[k], f"fit.{k}", 0.0, MAX_VALUE) if fit.get(k) is not None
                 else None for k in ("residual_max_mm", "residual_rms_mm")]
        factor = _type_b_factor(fit.get("type_b_factor"), len(coef))
    except _Bad as exc:
        key, what = exc.args
        raise InputError(f"{key}: {what}", path=where) from None
    m = ErrorMap(kin, degree, params, coef, cov, fixed, np.zeros((0, 3)), float(fit["chi2"]),
                 int(fit["dof"]), cov_scale=scale, residual_max_mm=sizes[0],
                 residual_rms_mm=sizes[1], cov_type_b=factor)
    return m, data
