"""Beckhoff TwinCAT CNC / ISG kernel Volumetric Compensation (TF5280): ISG CSV error parameters.

The ISG kernel documentation (Beckhoff Information System, TF5280 "Volumetric Compensation",
pages "ISG CSV format", "List of parameters supported", "Units of measure"; TF5200 parameters
P-VOLC-00001 … 00014, P-STUP-00100/00101) describes:

- an ISG CSV parameter file: a header row naming the columns (arguments X, Y, Z … and parameter
  names), one record per row below, values separated by white space; ``//`` starts a comment
  row; a row ``#`` is a "file break" after which a new header and records follow;
- parameter names after DIN ISO 230: component errors EXX, EYX, … ECZ (functions of their axis,
  given as lookup tables with the axis as argument) and position errors ``X0Y`` … ``C0Z``
  (constants; first letter the error direction, ``0``, the axis) — volmap's squareness EC0Y,
  EB0Z, EA0Z are written ``C0Y``, ``B0Z``, ``A0Z``;
- units: parameter values in mm (offsets) and rad (angles), arguments in mm (linear axes);
- the values are error parameters of the machine's kinematic model (the kernel computes the
  compensation; ``negate`` flips it per Cartesian axis): so volmap writes ERRORS
  (actual − nominal), not corrections;
- interpolation ``GRID`` (default): data on a grid, linear interpolation;
- the compensation list (P-STUP-00101 ``vol_comp[i].file_name``) names the axes (``X 1`` …,
  logical axis numbers), the chain, ``workpiece_axes``, ``interpolation``, ``file[j]`` and
  ``file_format[j]`` (``ISG_CSV``); ``vol_comp[i].max_records`` (P-STUP-00100) bounds the
  number of records read.

What the documentation pages found do not settle, and the user must check against the
[FCT-C26] documentation of their kernel version: the exact meaning of ``chain`` order and
``workpiece_axes`` (volmap writes the workpiece axes first, from the workpiece to the base,
then the tool axes from the base to the tool, and workpiece_axes = their count), whether the
kernel's lever-arm convention matches DESIGN.md's (carriage reference point at the machine origin
when the axes after it are at zero, tool zero position P0X/P0Y/P0Z = 0) and the number format it
accepts (volmap writes plain fixed-point decimals). See docs/export-grid-isg.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from reports.export.base import (
    AXES,
    ROTATIONS,
    SQUARENESS,
    TRANSLATIONS,
    CompensationInput,
    ExportError,
    comment_text,
    override_note,
    state_notes,
)

CSV_NAME = "volcomp.csv"
LIST_NAME = "volcomp.lis"
STARTUP_NAME = "hochlauf-snippet.lis"
#: ISO 230-1 squareness (DESIGN.md) → ISG position-error name.
POSITION_ERROR_NAMES = {"EC0Y": "C0Y", "EB0Z": "B0Z", "EA0Z": "A0Z"}
DEFAULT_AXIS_NUMBERS = {"X": 1, "Y": 2, "Z": 3}
#: volmap's sanity limits on what it writes (the ISG pages give none): mm and rad.
MAX_TRANSLATION_MM = 1.0
MAX_ROTATION_RAD = 0.01


def write_isg(
    inp: CompensationInput,
    out_dir: str | Path,
    *,
    axis_numbers: Mapping[str, int] | None = None,
    file_path: str | None = None,
    max_records: int | None = None,
    extrapolation: str = "hold",
) -> list[Path]:
    """Write ``volcomp.csv`` (ISG CSV, errors), ``volcomp.lis`` (compensation list) and
    ``hochlauf-snippet.lis`` (startup-list lines) into ``out_dir``.

    Parameters
    ----------
    inp : CompensationInput
    out_dir : path
    axis_numbers : mapping, optional
        Logical axis number of X, Y, Z (default 1, 2, 3).
    file_path : str, optional
        Path of ``volcomp.csv`` on the controller, for ``file[0]`` (default ``volcomp.csv``;
        the kernel wants the path as its file system sees it, e.g. ``C:\\vc\\volcomp.csv``).
    max_records : int, optional
        The controller's ``vol_comp[i].max_records``; refuse a file with more records.
    extrapolation : {"hold", "model"}
        Beyond the map's measured range (``inp.measured_range``): every component holds its
        value at the measured edge (default, as the grid and the 1-D tables), or the model's
        extrapolation. Both files say which (:func:`extent_lines`).

    Raises
    ------
    ExportError
        A value that is not finite or beyond volmap's sanity limits (1 mm, 0.01 rad), too many
        records, a bad axis number.
    """
    numbers = dict(DEFAULT_AXIS_NUMBERS if axis_numbers is None else axis_numbers)
    if sorted(numbers) != sorted(AXES):
        raise ExportError(f"axis_numbers: needs X, Y and Z, got {sorted(numbers)}")
    for axis, n in numbers.items():
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 0 <= n <= 65535:
            raise ExportError(f"axis_numbers.{axis}: a logical axis number 0 … 65535, not {n!r}")
    if extrapolation not in EXTRAPOLATIONS:
        raise ExportError(f"extrapolation must be 'hold' or 'model', not {extrapolation!r}")
    text, records = isg_csv_text(inp, extrapolation)
    if max_records is not None and records > max_records:
        raise ExportError(f"{records} records, more than vol_comp[].max_records = {max_records}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, lis_path, stup_path = out / CSV_NAME, out / LIST_NAME, out / STARTUP_NAME
    csv_path.write_text(text, encoding="ascii", newline="\n")
    lis_path.write_text(_list_text(inp, numbers, file_path or CSV_NAME, extrapolation),
                        encoding="ascii", newline="\n")
    stup_path.write_text(_startup_text(records), encoding="ascii", newline="\n")
    return [csv_path, lis_path, stup_path]


def chain_and_workpiece_axes(inp: CompensationInput) -> tuple[str, int]:
    """``chain`` (workpiece axes from the workpiece to the base, then tool axes from the base
    to the tool) and ``workpiece_axes`` for the compensation list."""
    work = "".join(reversed(inp.work_chain))
    return work + "".join(inp.tool_chain), len(inp.work_chain)


EXTRAPOLATIONS = ("hold", "model")


def held_positions(inp: CompensationInput, axis: str, extrapolation: str = "hold"
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(nodes, positions the components are taken at) of ``axis``, mm: with ``hold`` and a
    measured range, each node beyond it takes the component at the nearest measured edge (the
    node clipped into the range: the grid's rule, reports/export/grid.build_grid); otherwise
    the node itself (the model, extrapolated beyond the measured range)."""
    q = inp.positions(axis)
    rng = inp.measured_range or {}
    if extrapolation == "hold" and axis in rng:
        lo, hi = (float(v) for v in rng[axis])
        return q, np.clip(q, lo, hi)
    return q, q


def extent_lines(inp: CompensationInput, extrapolation: str = "hold") -> list[str]:
    """What the ISG files hold beyond the measured range: the range and the rule, then one
    line per axis naming the measured and the held (or extrapolated) nodes (ASCII; the
    comment rows of volcomp.csv and volcomp.lis, and the command's output)."""
    from reports.export.tables import node_ranges

    rng = inp.measured_range
    if not rng:
        return ["measured range: not recorded in the map (made by an older volmap): every node "
                "is the model's value, beyond the measured range its extrapolation"]
    rule = ("each component holds its value at the measured edge (--extrapolation hold)"
            if extrapolation == "hold" else "the model's polynomial extrapolation "
            "(--extrapolation model)")
    out = ["measured range: " + ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in rng.items())
           + f" mm; beyond it: {rule}"]
    kind = "held" if extrapolation == "hold" else "extrapolated"
    for a in AXES:
        if a not in rng:
            continue
        q = inp.positions(a)
        lo, hi = (float(v) for v in rng[a])
        inside = (q >= lo - 1e-9) & (q <= hi + 1e-9)
        parts = [f"{k} {node_ranges(q, m)}" for k, m in (("measured", inside),
                                                          (kind, ~inside)) if m.any()]
        if not (~inside).any():
            why = ""
        elif extrapolation == "hold":
            why = f" ({kind}: each component's value at {a} {lo:g} or {hi:g} mm, the nearer)"
        else:
            why = f" ({kind}: the model beyond {a} {lo:g}..{hi:g} mm)"
        out.append(f"axis {a} nodes: " + "; ".join(parts) + " mm" + why)
    return out


def isg_csv_text(inp: CompensationInput, extrapolation: str = "hold") -> tuple[str, int]:
    """The ISG CSV parameter file text and its number of records (data rows); beyond the
    measured range the components hold their edge value or follow the model
    (``extrapolation``, :func:`held_positions`)."""
    t = inp.tool_offset
    chain, nwork = chain_and_workpiece_axes(inp)
    rows = [
        f"// volmap: Volumetric Compensation error parameters, ISG CSV, {_stamp(inp)}",
        "// Values are ERRORS (actual - nominal) after ISO 230-1: mm for translations, rad for",
        "// rotations; arguments X, Y, Z in mm (machine commanded coordinates).",
        f"// Kinematic chain {chain}, {nwork} workpiece axes; map made for tool (reflector)",
        f"// offset {t[0]:g}, {t[1]:g}, {t[2]:g} mm.",
        "// Position errors: squareness EC0Y -> C0Y, EB0Z -> B0Z, EA0Z -> A0Z.",
        "// SIGN ASSUMED (errors with negate unset; docs/export-grid-isg.md): confirm with the",
        "// one-node test of README.txt before use (the opposite sign doubles the error).",
        *(f"// {line}" for line in extent_lines(inp, extrapolation)),
    ]
    names = [POSITION_ERROR_NAMES[s] for s in SQUARENESS]
    values = []
    for s in SQUARENESS:
        v = float(inp.squareness.get(s, 0.0))
        _check_value(s, v, None)
        values.append(_fmt(v, rotation=True))
    rows += _aligned([names, values])
    records = 1
    for axis in AXES:
        present = [c for c in (*TRANSLATIONS[axis], *ROTATIONS[axis])
                   if (inp.components["component"] == c).any()]
        if not present:
            continue
        q, at = held_positions(inp, axis, extrapolation)
        block = [[axis, *present]]
        columns = {}
        for name in present:
            columns[name] = _sampled(inp, name, at)
        for i, qi in enumerate(q):
            row = [f"{qi:.4f}"]
            for name in present:
                v = float(columns[name][i])
                _check_value(name, v, float(qi))
                row.append(_fmt(v, rotation=name[1] in "ABC"))
            block.append(row)
        rows.append("#")
        rows.append(f"// component errors of the {axis} axis")
        rows += _aligned(block)
        records += len(q)
    return "\n".join(rows) + "\n", records


def _sampled(inp: CompensationInput, name: str, at: np.ndarray) -> np.ndarray:
    q, v = inp.component(name)
    bad = ~np.isfinite(v)
    if bad.any():
        i = int(np.argmax(bad))
        raise ExportError(f"{name}: value {v[i]} at {q[i]:g} mm is not finite")
    if q.size == 1:
        return np.full_like(at, v[0])
    tol = 1e-9 * max(1.0, float(np.max(np.abs(q))))
    if at[0] < q[0] - tol or at[-1] > q[-1] + tol:
        raise ExportError(f"{name}: sampled over {q[0]:g} … {q[-1]:g} mm, the table needs "
                          f"{at[0]:g} … {at[-1]:g} mm")
    return np.interp(at, q, v)


def _check_value(name: str, v: float, at: float | None) -> None:
    where = "" if at is None else f" at {at:g} mm"
    if not math.isfinite(v):
        raise ExportError(f"{name}: value {v}{where} is not finite")
    rotation = name[1] in "ABC" or name in SQUARENESS
    limit = MAX_ROTATION_RAD if rotation else MAX_TRANSLATION_MM
    if abs(v) > limit:
        unit = "rad" if rotation else "mm"
        raise ExportError(f"{name}: {v:.6g} {unit}{where} is beyond {limit:g} {unit} "
                          "(units? a bad fit?)")


ROTATION_DECIMALS, TRANSLATION_DECIMALS = 9, 6
"""Decimals of the values (the units ISG documents: rad, mm): 1 nrad and 1 nm, as components.csv
writes them. A component's u is 0.01-1 µrad or µm, so the value keeps at least 2 significant
digits of it and the rounding (at most 0.5 nrad, 0.5 nm; 1 nrad over a 1 m lever is 1 nm) adds
under 0.05 % to it in quadrature; more digits (1 prad, 1 pm) would mean nothing."""


def _fmt(v: float, *, rotation: bool) -> str:
    text = f"{v:.{ROTATION_DECIMALS if rotation else TRANSLATION_DECIMALS}f}"
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def _aligned(rows: list[list[str]]) -> list[str]:
    width = max(len(c) for r in rows for c in r) + 2
    return ["".join(c.ljust(width) for c in r).rstrip() for r in rows]


def _stamp(inp: CompensationInput) -> str:
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    # the files are ASCII: user text in a note (a machine file's path) as the machine name,
    # each character beyond printable ASCII a '?' (comment_text; session 10)
    notes = [override_note(inp)] if override_note(inp) else []
    note = "".join(f"; {comment_text(n, ascii_only=True)}" for n in [*notes, *state_notes(inp)])
    return f"{comment_text(inp.machine_name, ascii_only=True) or 'machine'}, written {when}{note}"


def _list_text(inp: CompensationInput, numbers: Mapping[str, int], file_path: str,
               extrapolation: str = "hold") -> str:
    chain, nwork = chain_and_workpiece_axes(inp)
    return "\n".join([
        f"# volmap: Volumetric Compensation list for {_stamp(inp)}",
        "# Named by vol_comp[0].file_name in the startup list (see hochlauf-snippet.lis).",
        *(f"# {line}" for line in extent_lines(inp, extrapolation)),
        "# Logical axis numbers of the ISO 230 axes:",
        f"X                        {numbers['X']}",
        f"Y                        {numbers['Y']}",
        f"Z                        {numbers['Z']}",
        "# Kinematic chain: workpiece axes (workpiece -> base), then tool axes (base -> tool);",
        "# check against [FCT-C26] for your kernel version.",
        f"chain                    {chain}",
        f"workpiece_axes           {nwork}",
        "interpolation            GRID",
        f"file[0]                  {file_path}",
        "file_format[0]           ISG_CSV",
        "",
    ])


def _startup_text(records: int) -> str:
    return "\n".join([
        "# volmap: lines for the controller startup list (hochlauf.lis),",
        "# P-STUP-00100 and P-STUP-00101",
        "# (use the index i of this compensation if the controller has more than one)",
        f"vol_comp[0].max_records  {records}",
        "vol_comp[0].file_name    volcomp.lis",
        "",
    ])


def read_isg_csv(text: str) -> tuple[dict[str, float], dict[str, tuple[np.ndarray, dict]]]:
    """(position errors, {axis: (arguments, {component: values})}) of an ISG CSV parameter
    file, by the rules of "ISG CSV format": ``//`` starts a comment row, a ``#`` row is a file
    break, the first row after one is the header naming the columns, the records follow,
    white-space separated. The first column of a component block is its argument (the axis)."""
    blocks: list[tuple[list[str], list[list[float]]]] = []
    header: list[str] | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("//"):
            continue
        if line == "#":
            header = None
            continue
        if header is None:
            header = line.split()
            blocks.append((header, []))
            continue
        blocks[-1][1].append([float(v) for v in line.split()])
    position: dict[str, float] = {}
    tables: dict[str, tuple[np.ndarray, dict]] = {}
    for head, rows in blocks:
        values = np.array(rows, dtype=float).reshape(len(rows), len(head))
        if head[0] in AXES:
            tables[head[0]] = (values[:, 0], {n: values[:, j] for j, n in
                                              enumerate(head[1:], start=1)})
        else:
            position.update({n: float(values[0, j]) for j, n in enumerate(head)})
    return position, tables


def kernel_error(inp: CompensationInput, text: str):
    """The volumetric error the kernel describes from the ISG CSV ``text`` at commanded
    positions (n, 3) and tool offset t (3,), mm: each component linearly interpolated between
    its records (``interpolation GRID``; the end record beyond the ends), and the kinematic
    model of DESIGN.md "Error model" (what volmap assumes the kernel's is, docs/export-grid-isg
    .md "Check against the ISG documentation"): Δp = Σ_tool [δ_k + ε_k × r_k] − Σ_work [δ_k +
    ε_k × r_k], Δx −= C0Y·y − B0Z·z, Δy −= A0Z·z. With ``negate`` unset the kernel removes it
    (the sign assumed, reports/export/sign.py)."""
    from app.errormap.model import Kinematics

    position, tables = read_isg_csv(text)
    kin = Kinematics(tuple(inp.tool_chain), tuple(inp.work_chain), dict(inp.travel),
                     (0.0, 0.0, 0.0))

    def error(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(p, dtype=float))
        arms = kin.lever_arms(p, np.asarray(t, dtype=float).reshape(1, 3))
        out = np.zeros_like(p)
        for axis, (q, cols) in tables.items():
            at = p[:, AXES.index(axis)]

            def value(name: str, q=q, cols=cols, at=at) -> np.ndarray:
                return np.interp(at, q, cols[name]) if name in cols else np.zeros_like(at)

            delta = np.stack([value(n) for n in TRANSLATIONS[axis]], axis=1)
            eps = np.stack([value(n) for n in ROTATIONS[axis]], axis=1)
            out += kin.sign(axis) * (delta + np.cross(eps, arms[axis]))
        out[:, 0] += -position.get("C0Y", 0.0) * p[:, 1] + position.get("B0Z", 0.0) * p[:, 2]
        out[:, 1] += -position.get("A0Z", 0.0) * p[:, 2]
        return out

    return error
