"""HEIDENHAIN nonlinear axis-error compensation of the MANUALplus 620 / TNC 640 generation:
compensation value tables (*.COM) and the assignment table (*.CMA).

Format, sign convention, limits, sources and what is assumed: docs/export-heidenhain.md. The
TNC 4xx generation (TNC 407 … 430) is refused: see :data:`TNC4XX_REFUSAL`.

One ``*.COM`` table per axis whose position is the argument (X, Y, Z): column ``AXISPOS`` holds
that axis' positions, one column per compensated axis holds the error of that axis' coordinate
there (positioning in the table's own axis column, straightness in the other two). The ``*.CMA``
table enters each ``*.COM`` in the column of its argument axis, following the relationship
``[axis of the *.COM column] = F(axis of the *.CMA column the *.COM is entered in)``, and marks
the line active with ``*``. Squareness is a linear function of one axis with the same argument
and compensated axis as a straightness column (EC0Y: X = F(Y); EB0Z: X = F(Z); EA0Z: Y = F(Z))
and is added to that column (or left out).

Tables use HEIDENHAIN's table file layout: ``BEGIN <NAME>.<EXT> [MM]``, a line of column names
whose positions fix the columns, one row per line, ``[END]``. Values are the ERROR
(actual − nominal, mm), positive if the axis travels too far.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from reports.export.base import AXES, CompensationInput, ExportError
from reports.export.sinumerik import (
    AxisTable,
    _line_tables,
    check_values,
    effective_tables,
)

DEFAULT_AXIS_NAMES = {"X": "X", "Y": "Y", "Z": "Z"}

#: Column widths (characters, including the separating spaces).
NR_WIDTH = 6
VALUE_WIDTH = 16

_NAME = re.compile(r"[A-Z][A-Z0-9_]*")

#: Why ``generation="tnc4xx"`` is refused (docs/export-heidenhain.md, "TNC 4xx"): the public
#: TNC 4xx manuals found state the semantics but not the text layout of their *.COM files.
TNC4XX_REFUSAL = (
    "generation tnc4xx: not written: the public TNC 4xx technical manuals found state what the "
    "tables mean (a datum, a spacing of 2^n x 0.1 um, the error curve 0 at the datum, at most "
    "256 points per .COM) but not how a TNC 4xx .COM/.CMA file is laid out (header, columns, "
    "where the datum and the spacing exponent go), so volmap cannot write a file the control "
    "is known to load; enter the curve in the control's table editor, or use generation=tnc640 "
    "for a MANUALplus 620 / TNC 640 generation control (docs/export-heidenhain.md, TNC 4xx)")


def _axis_names(axis_names: Mapping[str, str] | None) -> dict[str, str]:
    names = dict(DEFAULT_AXIS_NAMES)
    for key, value in (axis_names or {}).items():
        axis = str(key).upper()
        if axis not in AXES:
            raise ExportError(f"axis_names: {key!r} is not one of X, Y, Z")
        if (not isinstance(value, str) or not _NAME.fullmatch(value)
                or len(value) > VALUE_WIDTH - 2):
            raise ExportError(f"axis_names: {value!r} for {axis} is not an axis key of "
                              "CfgAxes/axisList (capital letter, then letters, digits, _)")
        names[axis] = value
    if len(set(names.values())) != len(names):
        raise ExportError(f"axis_names: the axis keys {names} are not distinct")
    if {"NR", "AXISPOS", "ACTIVE"} & set(names.values()):
        raise ExportError("axis_names: NR, AXISPOS and ACTIVE are table columns, not axis keys")
    return names


def _row(cells: list[str], widths: list[int]) -> str:
    for cell, width in zip(cells, widths, strict=True):
        if len(cell) >= width:
            raise ExportError(f"table cell {cell!r} does not fit its column ({width - 1} chars)")
    return "".join(cell.ljust(width) for cell, width in zip(cells, widths, strict=True)).rstrip()


def _header(cells: list[str], widths: list[int]) -> str:
    # The header keeps its trailing spaces: the column names' positions define the columns.
    return "".join(cell.ljust(width) for cell, width in zip(cells, widths, strict=True))


def _label(prefix: str, names: Mapping[str, str], axis: str) -> str:
    """The table of input ``axis`` as a message names it: its file and columns."""
    return f"{prefix}{names[axis]}.COM ({names[axis]} = F({names[axis]}), " + ", ".join(
        f"{names[o]} = F({names[axis]})" for o in AXES if o != axis) + ")"


def _fmt(value: float, decimals: int) -> str:
    text = f"{value:+.{decimals}f}"
    return "+" + text[1:] if float(text) == 0.0 else text


def write_heidenhain(
    inp: CompensationInput,
    out_dir: str | Path,
    *,
    axis_names: Mapping[str, str] | None = None,
    max_points: int = 256,
    max_total_points: int | None = None,
    squareness: str = "merge",
    max_abs_value: float = 1.0,
    decimals: int = 4,
    prefix: str = "VOLMAP_",
    cma_name: str = "CONFIG.CMA",
    tables: str = "lsq",
    extrapolation: str = "hold",
    volume=None,
    generation: str = "tnc640",
) -> list[Path]:
    """Write HEIDENHAIN *.COM compensation value tables and the *.CMA assignment.

    Parameters
    ----------
    inp : CompensationInput
    out_dir : path
        Created if missing. Nothing is written when the tables are refused.
    axis_names : mapping, optional
        ISO axis -> axis key of CfgAxes/axisList, the column names (default X, Y, Z).
    max_points : int
        Compensation points allowed per *.COM table (256: the TNC 4xx figure, assumed for
        this generation, see the docs).
    max_total_points : int, optional
        Compensation points allowed over all tables of the active *.CMA line (not checked when
        None).
    squareness : {"merge", "none"}
        Squareness added to the straightness column with the same axes, or left out.
    max_abs_value : float
        Plausibility limit of any value, mm (volmap's guard).
    decimals : int
        Decimals of the values and positions written (4: 0.1 µm).
    prefix : str
        File-name prefix: the tables are ``<prefix><axis key>.COM``.
    cma_name : str
        File name of the assignment table (the standard name is config.cma).
    tables, extrapolation, volume
        The table values (reports/export/tables.py; default least squares).
    generation : {"tnc640", "tnc4xx"}
        The control generation: ``tnc640`` (the MANUALplus 620 / TNC 640 layout written);
        ``tnc4xx`` is refused with :data:`TNC4XX_REFUSAL` (its file layout is not public).

    Returns
    -------
    list of Path
        The *.COM files, then the *.CMA file.

    Raises
    ------
    ExportError
        Too many points, a value beyond the limit, a missing component or an invalid argument.
    """
    if generation == "tnc4xx":
        raise ExportError(TNC4XX_REFUSAL)
    if generation != "tnc640":
        raise ExportError(f"generation must be 'tnc640' or 'tnc4xx', not {generation!r}")
    names = _axis_names(axis_names)
    if squareness not in ("merge", "none"):
        raise ExportError(f"squareness must be 'merge' or 'none' for HEIDENHAIN, not "
                          f"{squareness!r}")
    if isinstance(max_points, bool) or not isinstance(max_points, int) or max_points < 2:
        raise ExportError(f"max_points must be an integer of at least 2, not {max_points!r}")
    if max_total_points is not None and (isinstance(max_total_points, bool) or
                                         not isinstance(max_total_points, int)):
        raise ExportError(f"max_total_points must be an integer, not {max_total_points!r}")
    if isinstance(decimals, bool) or not isinstance(decimals, int) or not 0 <= decimals <= 9:
        raise ExportError(f"decimals must be an integer 0..9, not {decimals!r}")
    if not (isinstance(max_abs_value, int | float) and np.isfinite(max_abs_value)
            and max_abs_value > 0):
        raise ExportError(f"max_abs_value must be a positive number (mm), not {max_abs_value!r}")
    if not re.fullmatch(r"[A-Z0-9_]*", prefix):
        raise ExportError(f"prefix {prefix!r}: use capital letters, digits and _ only")
    if not re.fullmatch(r"[A-Z0-9_]+\.CMA", cma_name.upper()):
        raise ExportError(f"cma_name {cma_name!r} must be a file name ending in .cma")

    # the number of points does not depend on the values: refused before the fit (seconds at
    # a fine pitch), from the tables' positions, which the fit keeps
    line_tables, _ = _line_tables(inp, squareness)
    total = 0
    for axis in AXES:
        q = next(t.positions for t in line_tables if t.input_axis == t.output_axis == axis)
        n = len(q)
        total += n
        if n > max_points:
            lo, hi = float(q[0]), float(q[-1])
            raise ExportError(f"{_label(prefix, names, axis)}: {n} compensation points (travel "
                              f"{lo:g}..{hi:g} mm at pitch {(hi - lo) / (n - 1):g} mm) exceed "
                              f"the {max_points} allowed per table; use a pitch of at least "
                              f"{(hi - lo) / (max_points - 1):g} mm")
    if max_total_points is not None and total > max_total_points:
        raise ExportError(f"the tables of {cma_name} hold {total} compensation points, beyond "
                          f"the {max_total_points} allowed in total")

    tables = effective_tables(inp, squareness=squareness, tables=tables,
                              extrapolation=extrapolation, volume=volume)
    by_input: dict[str, dict[str, AxisTable]] = {a: {} for a in AXES}
    for t in tables:
        by_input[t.input_axis][t.output_axis] = t

    files: dict[str, str] = {}
    for axis in AXES:
        fname = f"{prefix}{names[axis]}.COM"
        columns = by_input[axis]
        q = columns[axis].positions
        n = len(q)
        label = _label(prefix, names, axis)
        for out in AXES:
            check_values(f"{fname} column {names[out]}", columns[out], columns[out].values,
                         max_abs_value, "volmap's plausibility limit")
        pos_text = [_fmt(p, decimals) for p in q]
        if len(set(pos_text)) != n or any(float(b) <= float(a) for a, b in
                                          itertools.pairwise(pos_text)):
            raise ExportError(f"{label}: the positions are not strictly increasing at "
                              f"{decimals} decimals")
        head = ["NR", "AXISPOS", *(names[o] for o in AXES)]
        widths = [max(NR_WIDTH, len(str(n)) + 2)] + [VALUE_WIDTH] * 4
        lines = [f"BEGIN {fname} MM", _header(head, widths)]
        for i in range(n):
            cells = [str(i), pos_text[i], *(_fmt(columns[o].values[i], decimals) for o in AXES)]
            lines.append(_row(cells, widths))
        lines.append("[END]")
        files[fname] = "\n".join(lines) + "\n"

    com_names = [f"{prefix}{names[a]}.COM" for a in AXES]
    width = max(VALUE_WIDTH, max(len(c) for c in com_names) + 2)
    head = ["NR", *(names[a] for a in AXES), "ACTIVE"]
    widths = [NR_WIDTH, width, width, width, 8]
    cma = [f"BEGIN {cma_name.upper()}", _header(head, widths),
           _row(["0", *com_names, "*"], widths), "[END]"]
    files[cma_name.upper()] = "\n".join(cma) + "\n"

    out_path = Path(out_dir)
    out_path.mkdir(parents=True, exist_ok=True)
    written = []
    for fname, text in files.items():
        path = out_path / fname
        path.write_text(text, encoding="ascii")
        written.append(path)
    return written
