"""SINUMERIK 840D sl compensation tables: leadscrew (MSEC) and sag / cross-error (CEC) tables.

Writes part-program text the control loads into its static user memory (format, sign convention,
limits and sources: docs/export-sinumerik.md):

- ``AX_EEC.INI`` (or ``AX_EEC_<axis>.INI`` per axis): the measuring-system / leadscrew error
  compensation ``$AA_ENC_COMP[e,N,AXi]`` with ``$AA_ENC_COMP_STEP``, ``_MIN``, ``_MAX`` and
  ``_IS_MODULO``, framed ``%_N_AX_EEC_INI`` / ``CHANDATA(1)`` … ``M17``. One table per axis
  holds its positioning error (EXX, EYY, EZZ).
- ``NC_CEC.INI``: the sag / angularity compensation ``$AN_CEC[t,N]`` with ``$AN_CEC_INPUT_AXIS``,
  ``_OUTPUT_AXIS``, ``_STEP``, ``_MIN``, ``_MAX``, ``_DIRECTION``, ``_MULT_BY_TABLE`` and
  ``_IS_MODULO``, framed ``%_N_NC_CEC_INI`` / ``CHANDATA(1)`` … ``M17``. One table per
  straightness component (EYX: input X, output Y; EZX; EXY; EZY; EXZ; EYZ). Squareness is a
  linear function of the input axis with the same input/output pair as a straightness table
  (EC0Y: input Y, output X; EB0Z: input Z, output X; EA0Z: input Z, output Y), i.e. an
  "angularity error" table in the K3 manual's terms; by default it is added to that straightness
  table, or written as its own table.

Every table holds the ERROR of the output coordinate (actual − nominal, mm): the K3 manual states
for MSEC that a positive compensation value moves the axis in the negative direction. A work-chain
axis moves the workpiece, so its component errors enter the tool-to-workpiece error with a minus
sign (DESIGN.md "Error model"); the tables hold that effective error.

Angular components (EA*, EB*, EC*) act through lever arms that depend on the other axes'
positions; a one-dimensional table cannot hold them and these files do not. The header comments
state how much of the modelled volumetric error the tables remove.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reports.export.base import AXES, CompensationInput, ExportError, override_note, state_notes

#: (input axis, output axis) -> straightness component: the output coordinate's error as a
#: function of the input axis' position.
STRAIGHTNESS: dict[tuple[str, str], str] = {
    ("X", "Y"): "EYX", ("X", "Z"): "EZX",
    ("Y", "X"): "EXY", ("Y", "Z"): "EZY",
    ("Z", "X"): "EXZ", ("Z", "Y"): "EYZ",
}

#: (input axis, output axis) -> (squareness term, factor): error of the output coordinate =
#: factor · term · input position (DESIGN.md: Δx = −EC0Y·y + EB0Z·z, Δy = −EA0Z·z).
SQUARENESS_TERMS: dict[tuple[str, str], tuple[str, float]] = {
    ("Y", "X"): ("EC0Y", -1.0),
    ("Z", "X"): ("EB0Z", +1.0),
    ("Z", "Y"): ("EA0Z", -1.0),
}

SQUARENESS_MODES = ("merge", "separate", "none")

DEFAULT_AXIS_NAMES = {"X": "X1", "Y": "Y1", "Z": "Z1"}

#: A machine axis name, matched whole (``fullmatch``: ``$`` of ``match`` accepts a final line
#: break, which would split the assignment written with it).
_AXIS_NAME = re.compile(r"[A-Z_][A-Z0-9_]*")


@dataclass(frozen=True)
class AxisTable:
    """One-dimensional error table: the error of ``output_axis`` as a function of ``input_axis``.

    Attributes
    ----------
    input_axis, output_axis : {"X", "Y", "Z"}
        ISO axis whose position is the argument, and axis whose coordinate error the values are.
    positions : (n,) float
        Equidistant input-axis positions over the travel, mm.
    values : (n,) float
        Effective error (actual − nominal) of the output coordinate at ``positions``, mm, with the
        work-chain sign applied.
    sources : tuple of str
        What the values are made of, e.g. ``("EXY", "EC0Y")``.
    """

    input_axis: str
    output_axis: str
    positions: np.ndarray
    values: np.ndarray
    sources: tuple[str, ...]

    @property
    def kind(self) -> str:
        """``"positioning"`` (input = output) or ``"cross"``."""
        return "positioning" if self.input_axis == self.output_axis else "cross"

    def at(self, q: np.ndarray) -> np.ndarray:
        """Linear interpolation between the points, the end values beyond them, mm."""
        return np.interp(np.asarray(q, dtype=float), self.positions, self.values)


def chain_sign(inp: CompensationInput, axis: str) -> float:
    """+1 for a tool-chain axis, −1 for a work-chain axis (it moves the workpiece)."""
    if axis in inp.tool_chain:
        return 1.0
    if axis in inp.work_chain:
        return -1.0
    raise ExportError(f"axis {axis} is in neither the tool chain {list(inp.tool_chain)} nor "
                      f"the work chain {list(inp.work_chain)}")


def sampled(inp: CompensationInput, name: str, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """A component at the compensation positions of ``axis`` (travel at the pitch).

    Components sampled on another grid that covers the travel are interpolated linearly.

    Raises
    ------
    ExportError
        The component is missing, does not cover the travel or holds a non-finite value.
    """
    q = inp.positions(axis)
    pos, val = inp.component(name)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(val))):
        raise ExportError(f"component {name} holds a value that is not a finite number")
    tol = 1e-9 * max(1.0, float(np.ptp(q)))
    if len(pos) == len(q) and np.allclose(pos, q, rtol=0.0, atol=tol):
        return q, val.copy()
    if len(pos) < 2 or pos[0] > q[0] + tol or pos[-1] < q[-1] - tol:
        raise ExportError(f"component {name} is sampled over {pos[0]:g}..{pos[-1]:g} mm, which "
                          f"does not cover the {axis} travel {q[0]:g}..{q[-1]:g} mm")
    return q, np.interp(q, pos, val)


def effective_tables(inp: CompensationInput, *, squareness: str = "merge", tables: str = "lsq",
                     extrapolation: str = "hold", volume=None, reference_point=None
                     ) -> list[AxisTable]:
    """The error map as one-dimensional tables (positioning, straightness, squareness).

    Parameters
    ----------
    inp : CompensationInput
    squareness : {"merge", "separate", "none"}
        ``merge``: add each squareness term to the straightness table with the same input and
        output axes; ``separate``: three more tables holding only the squareness terms;
        ``none``: leave squareness out.
    tables, extrapolation, volume
        ``tables="lsq"`` (default): the values that leave the least volumetric error over the
        fit volume (reports/export/tables.py; ``extrapolation`` and ``volume`` as there);
        ``"lines"``: the component values along the reference lines.
    reference_point : mapping axis to mm, optional
        Every table zero at its input axis's reference point (:func:`write_sinumerik`).

    Returns
    -------
    list of AxisTable
        EXX, EYY, EZZ (input = output), then the six straightness tables in the order of
        :data:`STRAIGHTNESS`, then (``separate``) the squareness tables.
    """
    lines, extra = _line_tables(inp, squareness)
    return _fitted(inp, lines, squareness, tables_method=tables, extrapolation=extrapolation,
                   volume=volume, reference_point=reference_point) + extra


def _line_tables(inp: CompensationInput, squareness: str
                 ) -> tuple[list[AxisTable], list[AxisTable]]:
    """The tables of :func:`effective_tables` before the fit: the component values along the
    reference lines (the positions, sources and order the fitted tables keep), and the
    squareness tables of ``separate``."""
    if squareness not in SQUARENESS_MODES:
        raise ExportError(f"squareness must be one of {', '.join(SQUARENESS_MODES)}, not "
                          f"{squareness!r}")
    tables: list[AxisTable] = []
    for axis in AXES:
        name = f"E{axis}{axis}"
        q, v = sampled(inp, name, axis)
        tables.append(AxisTable(axis, axis, q, chain_sign(inp, axis) * v, (name,)))
    extra: list[AxisTable] = []
    for (src, out), name in STRAIGHTNESS.items():
        q, v = sampled(inp, name, src)
        values = chain_sign(inp, src) * v
        sources: tuple[str, ...] = (name,)
        if (src, out) in SQUARENESS_TERMS and squareness != "none":
            term, factor = SQUARENESS_TERMS[(src, out)]
            angle = float(inp.squareness.get(term, 0.0))
            if not np.isfinite(angle):
                raise ExportError(f"squareness {term} is not a finite number")
            linear = factor * angle * q
            if squareness == "merge":
                values = values + linear
                sources = (name, term)
            else:
                extra.append(AxisTable(src, out, q, linear, (term,)))
        tables.append(AxisTable(src, out, q, values, sources))
    return tables, extra


def _fitted(inp: CompensationInput, tables: list[AxisTable], squareness: str, *,
            tables_method: str, extrapolation: str, volume, reference_point=None, fit=None
            ) -> list[AxisTable]:
    """The tables' values replaced by those of reports/export/tables.py (the squareness part
    of a straightness table kept out when it has a table of its own or is left out); ``fit``:
    that fit already made with these options (:func:`write_sinumerik`)."""
    from reports.export.tables import export_fit

    if fit is None:
        fit = export_fit(inp, "sinumerik", {"tables": tables_method,
                                            "extrapolation": extrapolation, "volume": volume,
                                            "squareness": squareness,
                                            "reference_point": reference_point})
    return [AxisTable(t.input_axis, t.output_axis, t.positions,
                      fit.table(t.input_axis, t.output_axis), t.sources) for t in tables]


def table_sum(tables: list[AxisTable], commanded: np.ndarray) -> np.ndarray:
    """The error the tables describe at commanded positions (n, 3), mm: Σ of interpolations."""
    p = np.atleast_2d(np.asarray(commanded, dtype=float))
    out = np.zeros_like(p)
    for t in tables:
        out[:, AXES.index(t.output_axis)] += t.at(p[:, AXES.index(t.input_axis)])
    return out


def coverage(inp: CompensationInput, tables: list[AxisTable], n: int | None = None, *,
             extrapolation: str = "hold", volume=None) -> dict[str, float]:
    """RMS and max of the modelled volumetric error before and after the tables, mm.

    Before: :func:`reports.export.tables.before_tables` over the fit volume (the verdict's
    figure in the measured region). After: evaluated on the grid the fit's own residual is
    stated on (:func:`reports.export.tables.evaluation_grid`; with ``n``, an n × n × n grid),
    over the fit volume (the measured range unless ``extrapolation="model"`` or ``volume``
    says otherwise, reports/export/tables.py) with the export's tool offset: so the files'
    header, ``volmap export`` and the report state one figure (they said 2.10 and 2.13 µm on
    the demo when the header took a 25-point linspace grid).
    """
    from reports.export.tables import before_tables, fit_volume, residual

    region = fit_volume(inp, volume, extrapolation)
    if n is None:
        rms, peak = residual(inp, region, inp.tool_offset, lambda p: table_sum(tables, p))
    else:
        axes = [np.linspace(*region[a], n) for a in AXES]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        vol = np.asarray(inp.volumetric(grid, np.asarray(inp.tool_offset, dtype=float)), float)
        after = np.linalg.norm(vol - table_sum(tables, grid), axis=1)
        rms, peak = float(np.sqrt(np.mean(after**2))), float(after.max())
    # before: the one volumetric figure (the verdict's in the measured region)
    before = before_tables(inp, region, inp.tool_offset)
    return {"rms_before": before["rms"], "max_before": before["max"], "rms_after": rms,
            "max_after": peak}


def check_values(label: str, table: AxisTable, values: np.ndarray, limit: float,
                 what: str) -> None:
    """Refuse a non-finite value or one beyond ±limit, naming the table and the point."""
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.argmax(bad))
        raise ExportError(f"{label}: point N={i} ({table.input_axis} = "
                          f"{table.positions[i]:g} mm) is not a finite number")
    i = int(np.argmax(np.abs(values)))
    if abs(values[i]) > limit:
        raise ExportError(f"{label}: value {values[i]:+.6f} mm at point N={i} "
                          f"({table.input_axis} = {table.positions[i]:g} mm) is beyond "
                          f"±{limit:g} mm ({what})")


def _num(value: float, decimals: int) -> str:
    """A REAL literal with at most ``decimals`` decimals, no trailing zeros, no ``-0``
    (only a fraction's zeros are cut: with 0 decimals 10 stays 10)."""
    text = f"{value:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


def _grid(positions: np.ndarray) -> tuple[float, float, float, int]:
    """MIN, STEP, MAX (= MIN + k·STEP exactly as written) and k for equidistant positions."""
    k = len(positions) - 1
    lo = float(positions[0])
    step = float(round((positions[-1] - positions[0]) / k, 9))
    if step <= 0:
        raise ExportError("the compensation positions are not increasing")
    lo = round(lo, 9)
    return lo, step, round(lo + k * step, 9), k


def _axis_names(axis_names: Mapping[str, str] | None) -> dict[str, str]:
    names = dict(DEFAULT_AXIS_NAMES)
    for key, value in (axis_names or {}).items():
        axis = str(key).upper()
        if axis not in AXES:
            raise ExportError(f"axis_names: {key!r} is not one of X, Y, Z")
        if not isinstance(value, str) or not _AXIS_NAME.fullmatch(value):
            raise ExportError(f"axis_names: {value!r} for {axis} is not a SINUMERIK machine "
                              "axis name (letters, digits, underscore; e.g. X1 or AX1)")
        names[axis] = value
    if len(set(names.values())) != len(names):
        raise ExportError(f"axis_names: the machine axis names {names} are not distinct")
    return names


def _safe(text: str) -> str:
    """Text for a comment line: one line, printable ASCII."""
    return "".join(c if 32 <= ord(c) < 127 else "?" for c in " ".join(str(text).split()))


def write_sinumerik(
    inp: CompensationInput,
    out_dir: str | Path,
    *,
    axis_names: Mapping[str, str] | None = None,
    max_points: int = 2000,
    cec_max_points: int = 2000,
    per_axis: bool = False,
    squareness: str = "merge",
    cec_holds: str = "error",
    encoder: int = 0,
    first_cec_table: int = 0,
    max_abs_value: float = 1.0,
    cec_max_sum: float = 1.0,
    decimals: int = 6,
    tables: str = "lsq",
    extrapolation: str = "hold",
    volume=None,
    reference_point: float | Mapping[str, float] | None = None,
) -> list[Path]:
    """Write SINUMERIK MSEC and CEC tables for an error map (docs/export-sinumerik.md).

    Parameters
    ----------
    inp : CompensationInput
    out_dir : path
        Created if missing. Nothing is written when the tables are refused.
    axis_names : mapping, optional
        ISO axis -> SINUMERIK machine axis name (default X1, Y1, Z1; e.g. AX1 in multi-channel
        systems).
    max_points : int
        Interpolation points configured per MSEC table (MD38000 $MA_MM_ENC_COMP_MAX_POINTS).
    cec_max_points : int
        Interpolation points configured per CEC table (MD18342 $MN_MM_CEC_MAX_POINTS[t]).
    per_axis : bool
        One ``AX_EEC_<name>.INI`` per axis instead of one ``AX_EEC.INI``.
    squareness : {"merge", "separate", "none"}
        Squareness added to the straightness table with the same input/output axes, as its own
        CEC table, or left out.
    cec_holds : {"error", "correction"}
        Sign of the CEC values: the error (default, as MSEC) or its negative. See the docs: the
        CEC sign is to be confirmed on the target control.
    encoder : int
        Measuring system index e of ``$AA_ENC_COMP[e,N,AXi]`` (0: first encoder).
    first_cec_table : int
        Index t of the first CEC table written (the control may already use others).
    max_abs_value : float
        Plausibility limit of any table value, mm (volmap's guard; the K3 manual says MSEC values
        are not limited but large ones trip other monitoring).
    cec_max_sum : float
        Limit of the sum of the CEC tables acting on one axis (MD32720 $MA_CEC_MAX_SUM), mm.
    decimals : int
        Decimals of the values written (6: 1 nm).
    reference_point : float or mapping axis to float, optional
        The axes' reference points, mm (machine axis positions: MD34100 $MA_REFP_SET_POS; one
        number for every axis, or per axis): every MSEC table zero at its axis's, every CEC
        table zero at its input axis's (reports/export/tables.py (2), (3)), so the tables
        add nothing with the axes there: no step when the compensation becomes active after
        referencing (K3 recommends zero at the reference point). Must lie in the travel; not
        with ``squareness="separate"`` (those tables are linear terms zero at position 0).

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ExportError
        A table needs more points than configured, holds a value beyond the limits, a component
        is missing, or an argument is invalid.
    """
    names = _axis_names(axis_names)
    if cec_holds not in ("error", "correction"):
        raise ExportError(f"cec_holds must be 'error' or 'correction', not {cec_holds!r}")
    for arg, value, low in (("max_points", max_points, 2), ("cec_max_points", cec_max_points, 2),
                            ("encoder", encoder, 0), ("first_cec_table", first_cec_table, 0),
                            ("decimals", decimals, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ExportError(f"{arg} must be an integer of at least {low}, not {value!r}")
    for arg, value in (("max_abs_value", max_abs_value), ("cec_max_sum", cec_max_sum)):
        if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
            raise ExportError(f"{arg} must be a positive number (mm), not {value!r}")

    pin = pinned_reference(inp, reference_point, squareness)
    # the number of points does not depend on the values: refused before the fit (seconds
    # at a fine pitch)
    _check_points(_line_tables(inp, squareness), names, encoder, first_cec_table, max_points,
                  cec_max_points)
    from reports.export.stated import reference_value_warnings
    from reports.export.tables import describe, export_fit

    tables_method = tables
    # the fit once, for the tables (effective_tables) and the header (an input without a
    # map's fingerprint, as the tests make them, is not kept by fit_tables: fitted twice)
    fit = export_fit(inp, "sinumerik", {"tables": tables_method, "extrapolation": extrapolation,
                                        "volume": volume, "squareness": squareness,
                                        "reference_point": pin})
    lines, extra = _line_tables(inp, squareness)
    tables = _fitted(inp, lines, squareness, tables_method=tables_method,
                     extrapolation=extrapolation, volume=volume, reference_point=pin,
                     fit=fit) + extra
    lec = [t for t in tables if t.kind == "positioning"]
    cec = [t for t in tables if t.kind == "cross"]
    cov = coverage(inp, tables, extrapolation=extrapolation, volume=volume)
    from reports.export.stated import reference_warnings

    header = _header(inp, cov, squareness) + (
        [f";{fit.recheck_text()[1:]}"] if fit.recheck_text() else []) + [
        f"; {pinned_note(pin, names)}" if pin else
        "; tables not pinned to the reference points (reference_point not given)"] + [
        f"; {line}" for line in describe(inp, tables_method, extrapolation, volume, pin)] + [
        f"; {w}" for w in [*(reference_warnings(inp, "sinumerik", pinned_at=pin) if pin else []),
                           *reference_value_warnings(inp, fit, "sinumerik", at=pin)]]

    eec_blocks: dict[str, list[str]] = {}
    for t in lec:
        name = names[t.input_axis]
        label = f"leadscrew table $AA_ENC_COMP[{encoder},N,{name}] (axis {t.input_axis})"
        check_values(label, t, t.values, max_abs_value, "volmap's plausibility limit")
        eec_blocks[name] = _eec_block(t, name, encoder, decimals)

    sign = 1.0 if cec_holds == "error" else -1.0
    cec_lines: list[str] = []
    sums: dict[str, float] = {}
    for i, t in enumerate(cec):
        index = first_cec_table + i
        label = _cec_label(t, index, names)
        check_values(label, t, t.values, max_abs_value, "volmap's plausibility limit")
        sums[t.output_axis] = sums.get(t.output_axis, 0.0) + float(np.max(np.abs(t.values)))
        cec_lines += _cec_block(t, index, names, sign * t.values, decimals)
    for axis, total in sums.items():
        if total > cec_max_sum:
            raise ExportError(f"the CEC tables acting on {names[axis]} (axis {axis}) can add up "
                              f"to {total:.6f} mm, beyond MD32720 $MA_CEC_MAX_SUM = "
                              f"{cec_max_sum:g} mm")

    eec_note = ["; $AA_ENC_COMP holds the error (actual - nominal, mm): a positive value moves "
                "the axis in the negative direction (SINUMERIK K3, MSEC)",
                "; configure MD38000 $MA_MM_ENC_COMP_MAX_POINTS[" + str(encoder) + "] of "
                + ", ".join(f"{names[t.input_axis]} >= {len(t.positions)}" for t in lec),
                "; load with MD32700 $MA_ENC_COMP_ENABLE[" + str(encoder) + "] = 0, then set it "
                "to 1 and reference the axis"]
    files: dict[str, list[str]] = {}
    if per_axis:
        for name, block in eec_blocks.items():
            files[f"AX_EEC_{name}.INI"] = _frame("AX_EEC", header + eec_note, block)
    else:
        files["AX_EEC.INI"] = _frame("AX_EEC", header + eec_note,
                                     [line for block in eec_blocks.values() for line in block])
    holds = ("the error (actual - nominal, mm), as MSEC" if cec_holds == "error"
             else "the correction (nominal - actual, mm)")
    cec_note = [f"; $AN_CEC holds {holds}; to be confirmed on the control "
                "(docs/export-sinumerik.md)",
                "; configure MD18342 $MN_MM_CEC_MAX_POINTS[t] >= "
                + ", ".join(f"[{first_cec_table + i}] {len(t.positions)}" for i, t in
                            enumerate(cec)),
                "; load with MD32710 $MA_CEC_ENABLE = 0, then enable MD32710 and "
                "SD41300 $SN_CEC_TABLE_ENABLE[t]"]
    files["NC_CEC.INI"] = _frame("NC_CEC", header + cec_note, cec_lines)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for fname, lines in files.items():
        path = out / fname
        path.write_text("\n".join(lines) + "\n", encoding="ascii")
        written.append(path)
    return written


def pinned_reference(inp: CompensationInput, reference_point, squareness: str = "merge"
                     ) -> dict[str, float] | None:
    """``reference_point`` (one number, or per axis; None: not pinned) as {axis: mm},
    checked: finite, inside the travel, not with ``squareness="separate"``.

    Raises
    ------
    ExportError
        One line naming the axis.
    """
    if reference_point is None:
        return None
    given = (dict(reference_point) if isinstance(reference_point, Mapping)
             else dict.fromkeys(AXES, reference_point))
    out = {}
    for key, value in given.items():
        a = str(key).upper()
        if a not in AXES:
            raise ExportError(f"reference_point: {key!r} is not one of X, Y, Z")
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(
                value):
            raise ExportError(f"reference_point.{a} must be a finite number of mm, not "
                              f"{value!r}")
        lo, hi = (float(v) for v in inp.travel[a])
        if not lo - 1e-9 <= float(value) <= hi + 1e-9:
            raise ExportError(f"reference_point.{a}: {float(value):g} mm is outside the travel "
                              f"{lo:g}..{hi:g} mm")
        out[a] = float(value)
    if squareness == "separate":
        raise ExportError("reference_point with squareness=separate: the squareness tables are "
                          "linear terms zero at axis position 0, not at the reference points; "
                          "use squareness=merge (pinned with the straightness) or none")
    return out


def pinned_note(pin: Mapping[str, float], names: Mapping[str, str]) -> str:
    """The header's statement of ``reference_point``."""
    where = ", ".join(f"{names[a]} {v:g}" for a, v in pin.items())
    return (f"pinned: every table is zero at its input axis's reference point ({where} mm, "
            "reference_point = MD34100 $MA_REFP_SET_POS), so with the axes there the tables add "
            "nothing: no step when the compensation becomes active after referencing")


def _cec_label(t: AxisTable, index: int, names: Mapping[str, str]) -> str:
    return (f"CEC table $AN_CEC[{index},N] ({'+'.join(t.sources)}: input "
            f"{names[t.input_axis]}, output {names[t.output_axis]})")


def _check_points(tables: tuple[list[AxisTable], list[AxisTable]], names: Mapping[str, str],
                  encoder: int, first_cec_table: int, max_points: int, cec_max_points: int
                  ) -> None:
    """Refuse a table with more interpolation points than configured (MD38000 for the
    leadscrew tables, MD18342 for each CEC table), in the order the files hold them."""
    every = tables[0] + tables[1]
    for t in (t for t in every if t.kind == "positioning"):
        n = len(t.positions)
        if n > max_points:
            raise ExportError(_too_many(
                f"leadscrew table $AA_ENC_COMP[{encoder},N,{names[t.input_axis]}] (axis "
                f"{t.input_axis})", t, n, max_points, "MD38000 $MA_MM_ENC_COMP_MAX_POINTS"))
    for i, t in enumerate(t for t in every if t.kind == "cross"):
        n, index = len(t.positions), first_cec_table + i
        if n > cec_max_points:
            raise ExportError(_too_many(_cec_label(t, index, names), t, n, cec_max_points,
                                        f"MD18342 $MN_MM_CEC_MAX_POINTS[{index}]"))


def _too_many(label: str, t: AxisTable, n: int, limit: int, md: str) -> str:
    lo, hi = float(t.positions[0]), float(t.positions[-1])
    step = (hi - lo) / (n - 1)
    need = (hi - lo) / (limit - 1)
    return (f"{label}: {n} interpolation points (travel {lo:g}..{hi:g} mm at pitch {step:g} mm) "
            f"exceed {md} = {limit}; use a pitch of at least {need:g} mm or configure more points")


def _header(inp: CompensationInput, cov: dict[str, float], squareness: str) -> list[str]:
    t = inp.tool_offset
    sq = {"merge": "added to the straightness table with the same input/output axes",
          "separate": "in CEC tables of their own", "none": "not included"}[squareness]
    return [
        f"; volmap error map of machine {_safe(inp.machine_name)}",
        # the files are ASCII: user text in a note (a machine file's path) as the machine
        # name, each character beyond printable ASCII a '?' (session 10)
        *([f"; {_safe(override_note(inp))}"] if override_note(inp) else []),
        *[f"; {_safe(n)}" for n in state_notes(inp)],
        "; units mm; positions are machine axis positions",
        "; work-chain axes: component errors enter with a minus sign (they move the workpiece)",
        f"; squareness EC0Y, EB0Z, EA0Z: {sq}",
        "; not in these tables: angular errors EA*, EB*, EC* and their lever-arm effects",
        f"; modelled volumetric error (tool offset {t[0]:g}, {t[1]:g}, {t[2]:g} mm) RMS "
        f"{cov['rms_before'] * 1e3:.2f} um, max {cov['max_before'] * 1e3:.2f} um; left by all "
        f"tables: RMS {cov['rms_after'] * 1e3:.2f} um, max {cov['max_after'] * 1e3:.2f} um",
    ]


def _frame(name: str, comments: list[str], body: list[str]) -> list[str]:
    return [f"%_N_{name}_INI", "CHANDATA(1)", *comments, *body, "M17"]


def _eec_block(t: AxisTable, name: str, e: int, decimals: int) -> list[str]:
    lo, step, hi, _ = _grid(t.positions)
    lines = [f"; axis {t.input_axis}: {'+'.join(t.sources)}"]
    lines += [f"$AA_ENC_COMP[{e},{i},{name}]={_num(v, decimals)}" for i, v in enumerate(t.values)]
    lines += [f"$AA_ENC_COMP_STEP[{e},{name}]={_num(step, 9)}",
              f"$AA_ENC_COMP_MIN[{e},{name}]={_num(lo, 9)}",
              f"$AA_ENC_COMP_MAX[{e},{name}]={_num(hi, 9)}",
              f"$AA_ENC_COMP_IS_MODULO[{e},{name}]=0"]
    return lines


def _cec_block(t: AxisTable, index: int, names: Mapping[str, str], values: np.ndarray,
               decimals: int) -> list[str]:
    lo, step, hi, _ = _grid(t.positions)
    lines = [f"; table {index}: {'+'.join(t.sources)}, error of {t.output_axis} as a function of "
             f"{t.input_axis}"]
    lines += [f"$AN_CEC[{index},{i}]={_num(v, decimals)}" for i, v in enumerate(values)]
    lines += [f"$AN_CEC_INPUT_AXIS[{index}]=({names[t.input_axis]})",
              f"$AN_CEC_OUTPUT_AXIS[{index}]=({names[t.output_axis]})",
              f"$AN_CEC_STEP[{index}]={_num(step, 9)}",
              f"$AN_CEC_MIN[{index}]={_num(lo, 9)}",
              f"$AN_CEC_MAX[{index}]={_num(hi, 9)}",
              f"$AN_CEC_DIRECTION[{index}]=0",
              f"$AN_CEC_MULT_BY_TABLE[{index}]=0",
              f"$AN_CEC_IS_MODULO[{index}]=0"]
    return lines
