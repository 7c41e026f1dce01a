"""FANUC pitch error compensation (Series 0i, 30i): the data as a backup file holds them, and the
parameters 3605#0, 3620-3627 as text to enter.

Format, semantics, sign convention, limits, sources and what is assumed: docs/export-fanuc.md.

- ``PITCH.TXT``: ``%``, then one block ``N<10000 + point number>P<value>`` per compensation point
  (end of block LF), then ``%``. Nothing else: no comment, no user text.
- ``PARAMETERS.TXT``: the values of 3605#0 and 3620-3627 per controlled axis, a summary and what
  must be confirmed on the control (text for the engineer; it is not loaded).

Semantics (FANUC parameter manuals, docs/export-fanuc.md): per axis, 3620 is the number R of the
compensation point at the reference position, 3621 / 3622 the smallest / largest point numbers,
3623 the magnification m, 3624 the interval I. Point n covers the section
``[ref + (n - R - 1)·I, ref + (n - R)·I]`` and holds the INCREMENT of the compensation over that
section, an integer in units of (detection unit × m). The compensation is zero at the reference
position, so the compensation at ``ref + k·I`` is the sum of the values of points R+1 … R+k (k > 0)
or minus the sum of points R+k+1 … R (k < 0).

The values are CORRECTIONS (−error): the amount the control adds to the axis's motion. The
increments are differences of the ROUNDED cumulative correction, so the sums reproduce the
correction at every point to half a unit (detection unit × m).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import unicodedata
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reports.export.base import (
    AXES,
    POSITIONING,
    CompensationInput,
    ExportError,
    override_note,
    state_notes,
)

PITCH_NAME = "PITCH.TXT"
PARAMETERS_NAME = "PARAMETERS.TXT"
#: Block number of compensation point 0 in the backup file.
FIRST_BLOCK = 10000
DEFAULT_AXIS_NUMBERS = {"X": 1, "Y": 2, "Z": 3}
#: Widths of the parameter column and of an axis column in PARAMETERS.TXT.
KEY = 8
COLUMN = 22


@dataclass(frozen=True)
class Series:
    """The limits volmap assumes for one control series (docs/export-fanuc.md says which are
    assumed and which a public source states).

    Attributes
    ----------
    name : str
    max_point : int
        Largest compensation point number (point numbers 0 … max_point, shared by all axes).
    max_increment : int
        Largest |value| of one point, in units of detection unit × magnification.
    max_magnification : int
        Largest value of parameter 3623.
    min_interval_divisor : float
        The minimum compensation interval (3624) is the axis's maximum feedrate (rapid
        traverse, mm/min) divided by this number, mm (FANUC parameter manuals, 3624; the
        figure is unverified here, docs/export-fanuc.md).
    """

    name: str
    max_point: int
    max_increment: int
    max_magnification: int
    min_interval_divisor: float = 7500.0


SERIES: dict[str, Series] = {
    "0i": Series("FANUC Series 0i", 1023, 7, 100),
    "30i": Series("FANUC Series 30i", 1535, 7, 100),
}


@dataclass(frozen=True)
class AxisPitch:
    """One axis's pitch error compensation, as written.

    Attributes
    ----------
    axis : {"X", "Y", "Z"}
    number : int
        Controlled axis number (1 …) the parameters are entered for.
    reference_point, smallest, largest : int
        Parameters 3620, 3621, 3622.
    magnification : int
        Parameter 3623.
    interval : float
        Parameter 3624, mm.
    reference_position : float
        Machine coordinate of the reference position, mm.
    values : (largest - smallest + 1,) int
        The data of points smallest … largest (positive-direction table).
    reverse_first : int or None
        Parameter 3626 (bidirectional only): the number of the first point of the
        negative-direction table.
    reverse_values : (n,) int or None
        Negative-direction data (bidirectional only), same sections as ``values``.
    reverse_at_reference : int or None
        Parameter 3627: absolute compensation at the reference position for travel in the
        negative direction, units (bidirectional only).
    boundaries : (n + 1,) float
        Section boundaries (point positions), mm: boundaries[i + 1] is point smallest + i.
    correction : (n + 1,) float
        Correction (−error) at the boundaries relative to the reference position, mm.
    held : (n + 1,) bool
        Boundaries beyond the axis travel, where the correction holds the edge value.
    rapid_mm_min : float or None
        The axis's maximum feedrate (rapid traverse) the interval was checked against, mm/min
        (None: not given, not checked).
    """

    axis: str
    number: int
    reference_point: int
    smallest: int
    largest: int
    magnification: int
    interval: float
    reference_position: float
    values: np.ndarray
    reverse_first: int | None
    reverse_values: np.ndarray | None
    reverse_at_reference: int | None
    boundaries: np.ndarray
    correction: np.ndarray
    held: np.ndarray
    rapid_mm_min: float | None = None


def check_text(label: str, text: str) -> str:
    """Refuse text with control characters or line/paragraph separators (they would break the
    file or a line of it); return it with runs of spaces kept as they are."""
    for i, ch in enumerate(str(text)):
        if unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp", "Cs", "Co", "Cn"):
            raise ExportError(f"{label}: character {ch!r} at position {i} is a control or "
                              "separator character; remove it")
    return str(text)


def _per_axis(name: str, value, default, kind=float) -> dict:
    if value is None:
        return dict(default)
    if isinstance(value, Mapping):
        out = dict(default)
        for key, v in value.items():
            if key not in AXES:
                raise ExportError(f"{name}: unknown axis {key!r} (X, Y, Z)")
            out[key] = v
        return out
    return {a: value for a in AXES}


def _number(name: str, value, *, integer: bool = False, positive: bool = False):
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ExportError(f"{name}: must be a number, not {value!r}")
    if integer and float(value) != int(value):
        raise ExportError(f"{name}: must be an integer, not {value!r}")
    if not math.isfinite(float(value)) or (positive and value <= 0):
        raise ExportError(f"{name}: must be a {'positive ' if positive else ''}finite number, "
                          f"not {value!r}")
    return int(value) if integer else float(value)


def _effective_positioning(inp: CompensationInput, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """(positions, effective positioning error) of ``axis``, mm (work-chain sign applied)."""
    if axis in inp.tool_chain:
        sign = 1.0
    elif axis in inp.work_chain:
        sign = -1.0
    else:
        raise ExportError(f"axis {axis} is in neither the tool chain nor the work chain")
    q, v = inp.component(POSITIONING[axis])
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        raise ExportError(f"component {POSITIONING[axis]} holds a value that is not finite")
    return q, sign * v


def plan_fanuc(
    inp: CompensationInput,
    *,
    series: str = "0i",
    detection_unit: float = 0.001,
    interval: float | Mapping[str, float] | None = None,
    reference_position: float | Mapping[str, float] | None = None,
    reference_point: int | Mapping[str, int] | None = None,
    magnification: int | Mapping[str, int] | None = None,
    axis_numbers: Mapping[str, int] | None = None,
    reverse: Mapping[str, Sequence[float]] | None = None,
    reverse_first: Mapping[str, int] | None = None,
    max_increment: int | None = None,
    max_point: int | None = None,
    rapid_mm_min: float | Mapping[str, float] | None = None,
    tables: str = "lsq",
    extrapolation: str = "hold",
    volume=None,
) -> dict:
    """Every number :func:`write_fanuc` writes, after every check (no files).

    Parameters
    ----------
    inp : CompensationInput
    series : {"0i", "30i"}
        The control series whose limits apply (:data:`SERIES`).
    detection_unit : float
        The axis's detection unit, mm (0.001: IS-B; 0.0001: IS-C).
    interval : float or mapping, optional
        Compensation interval (3624) per axis, mm; default the map's pitch.
    reference_position : float or mapping, optional
        Machine coordinate of the reference position per axis, mm (default 0 clipped into the
        travel). Point boundaries are the reference position ± k·interval.
    reference_point : int or mapping, optional
        Parameter 3620 per axis; default: the axes' points consecutive from point 0 in the
        order X, Y, Z.
    magnification : int or mapping, optional
        Parameter 3623 per axis; default the smallest that keeps every value within the
        per-point limit.
    axis_numbers : mapping, optional
        Controlled axis number of X, Y, Z (default 1, 2, 3).
    reverse : mapping of axis to sequence of float, optional
        Positioning error (EXX …, mm) for travel in the negative direction at
        :meth:`CompensationInput.positions`: writes bidirectional compensation (3605#0 = 1) for
        those axes.
    reverse_first : mapping, optional
        Parameter 3626 per bidirectional axis (default: after every positive-direction table).
    max_increment, max_point : int, optional
        Override the series' assumed per-point limit and largest point number.
    rapid_mm_min : float or mapping, optional
        Maximum feedrate (rapid traverse) per axis, mm/min (commonly FANUC parameter 1420;
        not verified here). An interval below rapid_mm_min / 7500 mm is refused (the minimum
        interval of parameter 3624); not checked when None.
    tables, extrapolation, volume
        ``tables="lsq"`` (default): the positioning tables that leave the least volumetric
        error over the fit volume (reports/export/tables.py); ``"lines"``: EXX, EYY, EZZ.

    Returns
    -------
    dict
        ``axes`` {axis: AxisPitch}, ``series`` Series, ``detection_unit``, ``fit`` TableFit,
        ``describe`` header lines.

    Raises
    ------
    ExportError
        A value beyond the per-point limit at the largest magnification, point numbers beyond
        the series' range or overlapping, an interval below the minimum for the rapid
        traverse, an invalid argument.
    """
    if series not in SERIES:
        raise ExportError(f"series must be one of {', '.join(SERIES)}, not {series!r}")
    limits = SERIES[series]
    unit = _number("detection_unit", detection_unit, positive=True)
    if max_increment is not None:
        limits = dataclasses.replace(limits, max_increment=_number(
            "max_increment", max_increment, integer=True, positive=True))
    if max_point is not None:
        limits = dataclasses.replace(limits, max_point=_number(
            "max_point", max_point, integer=True, positive=True))
    check_text("machine name", inp.machine_name)
    intervals = _per_axis("interval", interval, inp.pitch)
    refs = _per_axis("reference_position", reference_position,
                     {a: min(max(0.0, inp.travel[a][0]), inp.travel[a][1]) for a in AXES})
    ref_points = _per_axis("reference_point", reference_point, {a: None for a in AXES}, int)
    mags = _per_axis("magnification", magnification, {a: None for a in AXES}, int)
    rapids = _per_axis("rapid_mm_min", rapid_mm_min, {a: None for a in AXES})
    numbers = _per_axis("axis_numbers", axis_numbers, DEFAULT_AXIS_NUMBERS, int)
    reverse = dict(reverse or {})
    for key in list(reverse) + list(reverse_first or {}):
        if key not in AXES:
            raise ExportError(f"reverse: unknown axis {key!r} (X, Y, Z)")
    nums = [_number(f"axis_numbers.{a}", numbers[a], integer=True, positive=True) for a in AXES]
    if len(set(nums)) != len(nums):
        raise ExportError(f"axis_numbers: {numbers} are not distinct")

    from reports.export.tables import describe, fit_tables

    zero_at = {a: min(max(_number(f"reference_position.{a}", refs[a]), inp.travel[a][0]),
                      inp.travel[a][1]) for a in AXES}  # outside: refused below
    fit = fit_tables(inp, "positioning", method=tables, extrapolation=extrapolation,
                     volume=volume, zero_at=zero_at)  # zero at the reference position
    axes: dict[str, AxisPitch] = {}
    next_free = 0
    for axis in AXES:
        lo, hi = (float(v) for v in inp.travel[axis])
        step = _number(f"interval.{axis}", intervals[axis], positive=True)
        if abs(step / unit - round(step / unit)) > 1e-6:
            raise ExportError(f"interval.{axis}: {step:g} mm is not a whole number of detection "
                              f"units ({unit:g} mm)")
        rapid = None
        if rapids[axis] is not None:
            rapid = _number(f"rapid_mm_min.{axis}", rapids[axis], positive=True)
            _check_interval(axis, step, rapid, limits, unit)
        ref = _number(f"reference_position.{axis}", refs[axis])
        if not lo - 1e-9 <= ref <= hi + 1e-9:
            raise ExportError(f"reference_position.{axis}: {ref:g} mm is outside the travel "
                              f"{lo:g} … {hi:g} mm")
        n_neg = math.ceil((ref - lo) / step - 1e-9)
        n_pos = math.ceil((hi - ref) / step - 1e-9)
        below = max(n_neg - 1, 0)  # points below R: R covers [ref - I, ref]
        if ref_points[axis] is None:
            r = next_free + below
        else:
            r = _number(f"reference_point.{axis}", ref_points[axis], integer=True)
        smallest, largest = r - below, r + n_pos
        _check_points(f"axis {axis}", smallest, largest, limits)
        next_free = max(next_free, largest + 1)
        k = np.arange(smallest - 1, largest + 1) - r
        bounds = ref + k * step
        q, err = _effective_positioning(inp, axis)
        fitted = fit.table(axis, axis)
        if q[0] > lo + 1e-6 or q[-1] < hi - 1e-6:
            raise ExportError(f"{POSITIONING[axis]} is sampled over {q[0]:g} … {q[-1]:g} mm, "
                              f"short of the {axis} travel {lo:g} … {hi:g} mm")
        held = (bounds < lo - 1e-9) | (bounds > hi + 1e-9)
        rev_delta = None
        if axis in reverse:
            at = inp.positions(axis)
            rev_delta = np.interp(at, q, err)  # the reversal is relative to the component
        q, err = fit.positions[axis], fitted
        corr_ref = -float(np.interp(ref, q, err))
        corr = -np.interp(bounds, q, err) - corr_ref  # np.interp holds the end values
        rev_corr = None
        if axis in reverse:
            rev = np.asarray(reverse[axis], dtype=float)
            at = inp.positions(axis)
            if rev.shape != at.shape or not np.all(np.isfinite(rev)):
                raise ExportError(f"reverse.{axis}: needs {at.size} finite values (one per "
                                  f"position of {lo:g} … {hi:g} mm at the pitch)")
            sign = 1.0 if axis in inp.tool_chain else -1.0
            rev_err = np.interp(at, q, err) + sign * rev - rev_delta
            rev_corr = -np.interp(bounds, at, rev_err) - corr_ref
        mag = _magnification(axis, corr, rev_corr, unit, mags[axis], limits)
        scale = unit * mag
        cum = np.round(corr / scale).astype(np.int64)
        values = np.diff(cum)
        rev_values = rev_at_ref = None
        if rev_corr is not None:
            rcum = np.round(rev_corr / scale).astype(np.int64)
            rev_values = np.diff(rcum)
            rev_at_ref = int(rcum[r - smallest + 1])
        axes[axis] = AxisPitch(axis, int(numbers[axis]), r, smallest, largest, mag, step, ref,
                               values, None, rev_values, rev_at_ref, bounds, corr, held, rapid)
    _check_overlap(axes, "")
    for axis in AXES:
        a = axes[axis]
        if a.reverse_values is None:
            continue
        first = (reverse_first or {}).get(axis)
        if first is None:
            first = next_free
        first = _number(f"reverse_first.{axis}", first, integer=True)
        _check_points(f"axis {axis} negative-direction table", first,
                      first + a.largest - a.smallest, limits)
        next_free = max(next_free, first + a.largest - a.smallest + 1)
        axes[axis] = AxisPitch(**{**a.__dict__, "reverse_first": first})
    _check_overlap(axes, "with the negative-direction tables")
    from reports.export.stated import reference_warnings

    applied = applied_fit(inp, fit, axes, unit)
    # the largest |value| of either direction's table: a stepwise control applies the
    # negative-direction table's sections while the axis moves down
    steps = {a: float(np.max(np.abs(np.r_[p.values, [] if p.reverse_values is None
                                          else p.reverse_values]), initial=0))
             * unit * p.magnification for a, p in axes.items()}
    between = ("between the compensation points the residual assumes the control interpolates "
               "linearly; one that applies each section's value stepwise leaves up to one "
               "point's value more on the axis: at most "
               + ", ".join(f"{a} {steps[a] * 1e3:.2f} um" for a in AXES)
               + " (docs/export-fanuc.md)")
    return {"axes": axes, "series": limits, "detection_unit": unit, "fit": fit,
            "applied": applied, "between": between,
            "warnings": reference_warnings(inp, "fanuc", {a: axes[a].reference_position
                                                          for a in AXES}),
            "describe": describe(inp, tables, extrapolation, volume, zero_at)}


def applied_compensation(pitch: AxisPitch, unit: float, at: np.ndarray) -> np.ndarray:
    """The compensation (correction, mm) the control applies at positions ``at`` of the axis,
    from the written data by the rules of docs/export-fanuc.md: at the compensation point
    ref + k·I the sum of the values of points R+1 … R+k (k > 0) or minus the sum of points
    R+k+1 … R (k ≤ 0), times detection unit × magnification; linear between the points,
    the end value beyond them (positive-direction table)."""
    sums = np.concatenate([[0], np.cumsum(pitch.values)])  # at boundaries[0], [1], …
    at_ref = sums[pitch.reference_point - pitch.smallest + 1]  # boundaries[i] = ref + k·I
    comp = (sums - at_ref) * unit * pitch.magnification
    return np.interp(np.asarray(at, dtype=float), pitch.boundaries, comp)


def applied_fit(inp: CompensationInput, fit, axes: Mapping[str, AxisPitch], unit: float):
    """``fit`` with the residual PITCH.TXT leaves as the control applies it
    (:func:`applied_compensation` on every axis; the error the tables remove is −compensation)
    on the fit's own grid (reports/export/tables.residual), not the fit's own residual at its
    nodes: the points lie at the compensation interval, which need not be the fit's pitch, and
    hold whole units."""
    from reports.export.tables import recheck, residual

    def described(p: np.ndarray) -> np.ndarray:
        return np.stack([-applied_compensation(axes[a], unit, p[:, i])
                         for i, a in enumerate(AXES)], axis=1)

    rms, peak = residual(inp, fit.volume, fit.tool_offset, described)
    again = recheck(inp, fit.volume, fit.tool_offset, described)
    intervals = ", ".join(f"{a} {axes[a].interval:g}" for a in AXES)
    how = (f"PITCH.TXT as the control applies it: its whole units at the compensation points "
           f"every {intervals} mm, linear between them")
    return dataclasses.replace(fit, rms_after=rms, max_after=peak, **again,
                               notes={**fit.notes, "left": how})


def _check_points(label: str, smallest: int, largest: int, limits: Series) -> None:
    if smallest < 0 or largest > limits.max_point:
        raise ExportError(f"{label}: compensation points {smallest} … {largest} are beyond "
                          f"{limits.name}'s 0 … {limits.max_point} (assumed; max_point "
                          "overrides it); use a coarser interval or other reference_point")


def _check_interval(axis: str, step: float, rapid: float, limits: Series, unit: float) -> None:
    """Refuse an interval the control cannot follow at rapid traverse: 3624 ≥ rapid / 7500."""
    minimum = rapid / limits.min_interval_divisor  # mm = (mm/min) / 7500
    if step < minimum * (1.0 - 1e-12):
        decimals = max(0, -math.floor(math.log10(unit) + 1e-9))
        least = math.ceil(minimum / unit - 1e-9) * unit  # whole detection units
        raise ExportError(
            f"axis {axis}: compensation interval {step:g} mm is below the minimum "
            f"{minimum:.7g} mm for a rapid traverse of {rapid:.10g} mm/min (maximum feedrate / "
            f"{limits.min_interval_divisor:g}, FANUC parameter manual, parameter 3624; "
            f"unverified, docs/export-fanuc.md); use an interval of at least "
            f"{least:.{decimals}f} mm")


def _check_overlap(axes: Mapping[str, AxisPitch], what: str) -> None:
    ranges = []
    for a in axes.values():
        ranges.append((a.smallest, a.largest, f"{a.axis} (positive direction)"))
        if a.reverse_first is not None:
            ranges.append((a.reverse_first, a.reverse_first + a.largest - a.smallest,
                           f"{a.axis} (negative direction)"))
    ranges.sort()
    for (_, hi1, n1), (lo2, _, n2) in itertools.pairwise(ranges):
        if lo2 <= hi1:
            raise ExportError(f"compensation points of {n1} and {n2} overlap {what}".strip()
                              + f" (point {lo2})")


def _magnification(axis: str, corr: np.ndarray, rev: np.ndarray | None, unit: float,
                   fixed: int | None, limits: Series) -> int:
    def worst(m: int) -> int:
        out = 0
        for c in (corr, rev):
            if c is not None:
                out = max(out, int(np.max(np.abs(np.diff(np.round(c / (unit * m)))))))
        return out

    if fixed is not None:
        m = _number(f"magnification.{axis}", fixed, integer=True, positive=True)
        if m > limits.max_magnification:
            raise ExportError(f"magnification.{axis}: {m} is beyond parameter 3623's "
                              f"{limits.max_magnification}")
        candidates = [m]
    else:
        candidates = list(range(1, limits.max_magnification + 1))
    for m in candidates:
        if worst(m) <= limits.max_increment:
            return m
    m = candidates[-1]
    i = int(np.argmax(np.abs(np.diff(corr))))
    raise ExportError(f"axis {axis}: a compensation value of {worst(m)} units (detection unit "
                      f"{unit:g} mm x magnification {m}) is beyond the {limits.max_increment} "
                      f"per point assumed for {limits.name} (the correction changes by "
                      f"{abs(corr[i + 1] - corr[i]) * 1e3:.2f} um over one interval); use a "
                      "finer interval or a larger max_increment if the control allows it")


def write_fanuc(inp: CompensationInput, out_dir: str | Path, **options) -> list[Path]:
    """Write ``PITCH.TXT`` and ``PARAMETERS.TXT`` for ``inp`` (options: :func:`plan_fanuc`).

    Nothing is written unless every check passes. Returns the files written.
    """
    plan = plan_fanuc(inp, **options)
    texts = {PITCH_NAME: pitch_text(plan), PARAMETERS_NAME: parameters_text(inp, plan)}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in texts.items():
        path = out / name
        path.write_bytes(text.encode("utf-8" if name == PARAMETERS_NAME else "ascii"))
        written.append(path)
    return written


def pitch_text(plan: dict) -> str:
    """The backup file: ``%``, ``N<10000 + point>P<value>`` blocks in point order, ``%``."""
    blocks: dict[int, int] = {}
    for a in plan["axes"].values():
        for i, v in enumerate(a.values):
            blocks[a.smallest + i] = int(v)
        if a.reverse_values is not None:
            for i, v in enumerate(a.reverse_values):
                blocks[a.reverse_first + i] = int(v)
    lines = ["%", *(f"N{FIRST_BLOCK + n:05d}P{blocks[n]}" for n in sorted(blocks)), "%"]
    return "\n".join(lines) + "\n"


def parameters_text(inp: CompensationInput, plan: dict) -> str:
    """The parameter values to enter, with the summary (text for the engineer)."""
    axes = list(plan["axes"].values())
    unit = plan["detection_unit"]
    limits: Series = plan["series"]
    name = check_text("machine name", inp.machine_name) or "machine"
    t = inp.tool_offset
    head = ["param".ljust(KEY)] + [f"axis {a.number} ({a.axis})".ljust(COLUMN) for a in axes]
    rows = [("3605#0", [1 if a.reverse_values is not None else 0 for a in axes],
             "bidirectional pitch error compensation (1: on)"),
            ("3620", [a.reference_point for a in axes], "point number of the reference position"),
            ("3621", [a.smallest for a in axes], "smallest point number (positive direction)"),
            ("3622", [a.largest for a in axes], "largest point number (positive direction)"),
            ("3623", [a.magnification for a in axes], "magnification"),
            ("3624", [f"{a.interval:g} mm ({round(a.interval / unit)} u)" for a in axes],
             "compensation interval, mm (u: in detection units, for series that take them)"),
            ("3626", ["-" if a.reverse_first is None else a.reverse_first for a in axes],
             "first point of the negative-direction table (bidirectional)"),
            ("3627", ["-" if a.reverse_at_reference is None else a.reverse_at_reference
                      for a in axes],
             "compensation at the reference position, negative direction (units)")]
    lines = [f"volmap: FANUC pitch error compensation for {name}",
             *([override_note(inp)] if override_note(inp) else []),
             *state_notes(inp),
             f"Series: {limits.name}; detection unit {unit:g} mm; limits assumed: points 0 … "
             f"{limits.max_point}, at most {limits.max_increment} units per point, 3623 at most "
             f"{limits.max_magnification}, 3624 at least the rapid traverse / "
             f"{limits.min_interval_divisor:g} (docs/export-fanuc.md).",
             f"Tool offset of the map: {t[0]:g}, {t[1]:g}, {t[2]:g} mm.",
             "PITCH.TXT holds the CORRECTION (-error) increments: N<10000 + point>P<value>, the",
             "value in units of detection unit x magnification. The sign is to be confirmed on",
             "the control (docs/export-fanuc.md): move to a point, compare with the laser.",
             "Enter these parameters (power off and on, then reference return), then load",
             "PITCH.TXT as pitch error compensation data.",
             "",
             "".join(head)]
    for key, values, meaning in rows:
        cells = [str(v) for v in values]
        if any(len(c) >= COLUMN for c in cells):
            raise ExportError(f"parameter {key}: a value {cells} does not fit its column")
        lines.append(key.ljust(KEY) + "".join(c.ljust(COLUMN) for c in cells) + meaning)
    lines.append("")
    for a in axes:
        left = a.correction - np.cumsum(np.r_[0, a.values]) * unit * a.magnification
        left = left - left[a.reference_point - a.smallest + 1]
        measured = ~a.held
        lines.append(
            f"axis {a.axis}: reference position {a.reference_position:g} mm = point "
            f"{a.reference_point}; points {a.smallest} … {a.largest}: sections of "
            f"{a.interval:g} mm from {a.boundaries[0]:g} to {a.boundaries[-1]:g} mm; correction "
            f"{a.correction.min() * 1e3:+.2f} … {a.correction.max() * 1e3:+.2f} um; rounding "
            f"leaves at most {np.max(np.abs(left)) * 1e3:.2f} um at the points")
        most = a.interval * limits.min_interval_divisor
        if a.rapid_mm_min is None:
            lines.append(f"  interval {a.interval:g} mm: the rapid traverse of axis {a.axis} must "
                         f"not exceed {most:g} mm/min (interval x "
                         f"{limits.min_interval_divisor:g}); not checked (rapid_mm_min not given)")
        else:
            lines.append(f"  interval {a.interval:g} mm: allows a rapid traverse up to {most:g} "
                         f"mm/min; checked against {a.rapid_mm_min:.10g} mm/min")
        if (~measured).any():
            lines.append(f"  positions beyond the travel {inp.travel[a.axis][0]:g} … "
                         f"{inp.travel[a.axis][1]:g} mm hold the edge value: "
                         + ", ".join(f"{b:g}" for b in a.boundaries[a.held]) + " mm")
    lines += [plan["applied"].summary(), plan["between"], *plan["describe"],
              *(str(w) for w in plan["warnings"])]
    lines.append("Not in these tables: straightness, angular errors and squareness (pitch error "
                 "compensation acts on each axis's own position only).")
    return "\n".join(lines) + "\n"
