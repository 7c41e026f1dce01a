"""``volmap export --baseline OLD``: the new tables of a re-calibrated compensated machine.

A map measured with the controller's compensation on (``volmap run --compensation on``) is the
machine's *residual*: the error e left by the tables T_old active then (each value an error,
actual − nominal, of the output coordinate, as the tables describe it),

    e_res(p) = e(p) − T_old(p)                                                        (1)

(T_old(p) = Σ_i h_io(p_i), the tables interpolated linearly as the controller does). Its
tables alone are increments ΔT to T_old (``--increment``); ``--baseline`` writes the tables
to load in their place,

    T_new = T_old + ΔT,   ΔT = the export's fit of e_res                              (2)

node by node, so beyond the re-check's measured range the old values are kept and only the
increment is held. Every figure the export states is of the error without compensation,
e = e_res + T_old (1): "uncompensated" is the machine without any table, "left by the
tables" is e − T_new = e_res − ΔT, what the increments leave.

OLD is either

- the files volmap export wrote of the compensation active during the re-check, in the
  export's format, read by the controller's rules: LinuxCNC (the ``[JOINT_0..2] COMP_FILE``
  tables of ``ini-snippet.ini``; trivkins: no matrix) or SINUMERIK (``$AA_ENC_COMP`` of
  ``AX_EEC*.INI`` and ``$AN_CEC`` of ``NC_CEC.INI``, at MIN + N·STEP); or
- the old map (model.json, a map folder or a session) those tables were made from: T_old is
  the export's tables of that map with this export's options (the same tool offset, table
  method, extrapolation and ``--set``), each of its own measured range.

Refused in one line (exit 2, nothing written): a baseline whose nodes are not the export's
(travel and pitch of each axis), whose axes are not the export's (names, a table the format
does not hold), a map recorded with compensation on or of another kinematics, a LinuxCNC set
with a matrix, a format without a reader (HEIDENHAIN, FANUC: give the old map; grid, ISG:
not 1-D tables).
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path

import numpy as np

from app.errors import InputError

FLAG = "--baseline"
AXES = ("X", "Y", "Z")
#: The formats whose 1-D tables --baseline adds to; those whose files it reads.
BASELINE_FORMATS = ("linuxcnc", "sinumerik", "heidenhain", "fanuc")
FILE_READERS = ("linuxcnc", "sinumerik")
NODE_TOLERANCE_MM = 1e-6


@dataclasses.dataclass(frozen=True)
class Baseline:
    """The tables active during the re-check, as errors (actual − nominal, mm).

    Attributes
    ----------
    tables : dict of (input, output) to (n,) float
        At the export's nodes of the input axis (``CompensationInput.positions``).
    source : str
        Where they came from, for the headers (ASCII).
    """

    tables: dict[tuple[str, str], np.ndarray]
    source: str


class BaselineError:
    """``CompensationInput.volumetric`` with the baseline: e = e_res + T_old (1), mm; keeps
    the residual map (``model``, for the u of the re-check figures) and a fingerprint of
    both (reports/export/tables.py keeps fits by it)."""

    def __init__(self, residual, tables, nodes) -> None:
        self.residual = residual
        self.model = getattr(residual, "model", None)
        self.tables = tables
        self.nodes = nodes

    def baseline(self, p: np.ndarray) -> np.ndarray:
        from reports.export.tables import table_sum

        return table_sum(self.tables, self.nodes, p)

    def __call__(self, p: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.asarray(self.residual(p, t), dtype=float) + self.baseline(p)

    @property
    def fingerprint(self) -> str | None:
        mark = getattr(self.residual, "fingerprint", None)
        if not isinstance(mark, str):
            return None
        h = hashlib.sha256(mark.encode())
        for key in sorted(self.tables):
            h.update(repr(key).encode() + np.asarray(self.tables[key], float).tobytes())
        return "baseline:" + h.hexdigest()


def with_baseline(inp, baseline: Baseline):
    """``inp`` (a CompensationInput of the residual map) with ``baseline`` added (1, 2)."""
    nodes = {a: inp.positions(a) for a in AXES}
    return dataclasses.replace(inp, volumetric=BaselineError(inp.volumetric, baseline.tables,
                                                             nodes),
                               baseline=dict(baseline.tables))


def baseline_note(baseline: Baseline) -> str:
    """The headers' and README's compensation statement of a ``--baseline`` export."""
    return ("EXPORTED WITH --baseline: THE NEW TABLES = THE TABLES ACTIVE DURING THE RE-CHECK "
            f"({baseline.source}) + THE INCREMENTS of this map (measured with the controller's "
            "compensation on): load them in place of those tables, do not add them; the "
            "uncompensated figures are of the machine without any table (the re-check's error "
            "plus the old tables)")


def _nodes_match(axis: str, got: np.ndarray, want: np.ndarray, what: str, where: str) -> None:
    if got.shape != want.shape or not np.allclose(got, want, rtol=0, atol=NODE_TOLERANCE_MM):
        def show(q: np.ndarray) -> str:
            step = (q[-1] - q[0]) / (len(q) - 1) if len(q) > 1 else 0.0
            return f"{q[0]:g}..{q[-1]:g} mm at {step:g} mm ({len(q)} nodes)"

        raise InputError(f"{FLAG}: {what} of axis {axis} is on {show(got)}, the export's on "
                         f"{show(want)}: the grids do not match (export the new map at the "
                         "old pitch over the same travel); nothing written", where)


def load_baseline(path: Path, fmt: str, inp, options: dict, where: str) -> Baseline:
    """The baseline of ``--baseline PATH`` for ``--format fmt`` of ``inp`` (the residual map's
    CompensationInput, with the export's tool offset), the writer ``options``.

    Raises
    ------
    InputError
        One line naming the file and what does not match (module docstring).
    """
    from app.paths import check_input

    label = str(path)
    if fmt not in BASELINE_FORMATS:
        raise InputError(f"{FLAG} applies to the 1-D table formats ({', '.join(BASELINE_FORMATS)}"
                         f"), not --format {fmt}: export its increments with --increment and "
                         "add them node by node")
    if fmt == "linuxcnc" and options.get("kinematics", "trivkins") != "trivkins":
        raise InputError(f"{FLAG} with --kinematics {options['kinematics']}: the matrix of the "
                         "new set would hold the residual squareness only, the old matrix's "
                         "lost; use trivkins (the tables alone)")
    if not path.exists():
        raise InputError("file not found", label)
    if _is_map(path):
        return _from_map(path, fmt, inp, options, label)
    if fmt not in FILE_READERS:
        raise InputError(f"{FLAG}: volmap reads no --format {fmt} table files; give the old "
                         "map (model.json or session) the active tables were made from",
                         label)
    if path.is_file():
        check_input(path)
    return (_from_linuxcnc if fmt == "linuxcnc" else _from_sinumerik)(path, inp, options,
                                                                     label)


def _is_map(path: Path) -> bool:
    if path.is_dir():
        return (path / "model.json").is_file()
    if path.suffix.lower() == ".json":
        return True
    with open(path, "rb") as f:
        return f.read(8) == b"\x89HDF\r\n\x1a\n"


def _from_map(path: Path, fmt: str, inp, options: dict, label: str) -> Baseline:
    """T_old: the export's tables of the old map, with this export's options."""
    from app.compensation import compensation_input, load_map
    from app.machine_state import state_of
    from reports.export.base import ExportError
    from reports.export.tables import export_fit

    source = path / "model.json" if path.is_dir() else path
    m, data = load_map(source)
    state = state_of(data, label)
    if state.compensation == "on":
        raise InputError(f"{FLAG}: the old map was itself measured with the compensation on "
                         "(its tables are increments, not the active tables); give the files "
                         "of the active tables", label)
    kin = m.kinematics
    for what, old, new in (("travel", dict(kin.travel), inp.travel),
                           ("tool chain", tuple(kin.tool_chain), tuple(inp.tool_chain)),
                           ("work chain", tuple(kin.work_chain), tuple(inp.work_chain))):
        if (what == "travel" and any(not np.allclose(old[a], new[a], rtol=0,
                                                     atol=NODE_TOLERANCE_MM)
                                     for a in AXES)) or (what != "travel" and old != new):
            raise InputError(f"{FLAG}: the old map's {what} {old} is not the export's {new}: "
                             "not the same machine's axes; nothing written", label)
    pitch = (data.get("kinematics") or {}).get("pitch")
    if not pitch:
        raise InputError(f"{FLAG}: the old map states no compensation pitch", label)
    old = compensation_input(m, data, pitch, inp.tool_offset)
    for a in AXES:
        _nodes_match(a, old.positions(a), inp.positions(a), "the old map's table", label)
    try:
        fit = export_fit(old, fmt, options)
    except ExportError as exc:
        raise InputError(f"{FLAG}: its tables: {exc}", label) from None
    return Baseline({k: np.array(v, dtype=float) for k, v in fit.tables.items()},
                    f"the --format {fmt} tables of the old map {_ascii(label)}, this export's "
                    "options, its measured range")


def _ascii(text: str) -> str:
    return "".join(c if 32 <= ord(c) < 127 else "?" for c in str(text))


def _from_linuxcnc(path: Path, inp, options: dict, label: str) -> Baseline:
    """T_old of a LinuxCNC trivkins set: joint j = axis X, Y, Z, its error −(forward +
    reverse)/2 of the COMP_FILE trims (the backlash ±b/2 cancels), read by LinuxCNC's rules
    (drivers/linuxcnc_files.py)."""
    from drivers.linuxcnc_files import read_linuxcnc

    try:
        comp = read_linuxcnc(path)
    except (ValueError, OSError, KeyError) as exc:
        raise InputError(f"{FLAG}: not a LinuxCNC set volmap reads: {exc}", label) from None
    if not np.array_equal(comp.matrix, np.eye(3)):
        raise InputError(f"{FLAG}: the set has a {comp.source} kinematics matrix; volmap adds "
                         "to trivkins tables only", label)
    tables: dict[tuple[str, str], np.ndarray] = {}
    for j, a in enumerate(AXES):
        t = comp.tables[j]
        if t is None:
            continue
        if t.errors:
            raise InputError(f"{FLAG}: [JOINT_{j}] COMP_FILE: {t.errors[0]}", label)
        _nodes_match(a, t.nominal, inp.positions(a), f"[JOINT_{j}] COMP_FILE", label)
        lash = t.forward - t.reverse
        if np.ptp(lash) > 1e-6:
            raise InputError(f"{FLAG}: [JOINT_{j}] COMP_FILE's forward and reverse trims "
                             "differ by more than a constant backlash (a reversal table); "
                             "volmap adds to one table per joint", label)
        tables[(a, a)] = -(t.forward + t.reverse) / 2.0
    if not tables:
        raise InputError(f"{FLAG}: no COMP_FILE table in the set", label)
    return Baseline(tables, f"the LinuxCNC COMP_FILE tables of {_ascii(label)}")


_ENC = re.compile(r"^\$AA_ENC_COMP(_STEP|_MIN|_MAX|_IS_MODULO)?\[\s*(\d+)\s*,"
                  r"(?:\s*(\d+)\s*,)?\s*([A-Z_][A-Z0-9_]*)\s*\]\s*=\s*(\S+)\s*$", re.I)
_CEC = re.compile(r"^\$AN_CEC(_INPUT_AXIS|_OUTPUT_AXIS|_STEP|_MIN|_MAX|_DIRECTION|"
                  r"_MULT_BY_TABLE|_IS_MODULO)?\[\s*(\d+)\s*(?:,\s*(\d+)\s*)?\]\s*=\s*(\S+)\s*$",
                  re.I)


def _number(text: str, what: str, label: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{FLAG}: {what}: {text!r} is not a number", label) from None
    if not np.isfinite(v):
        raise InputError(f"{FLAG}: {what}: {text!r} is not a finite number", label)
    return v


def _k3_positions(entry: dict, what: str, label: str) -> np.ndarray:
    """The positions of a K3 table's points, MIN + N·STEP, N = 0 … k (MAX = MIN + k·STEP)."""
    for key in ("STEP", "MIN", "MAX"):
        if key not in entry:
            raise InputError(f"{FLAG}: {what} has no _{key}", label)
    n = sorted(entry["values"])
    if n != list(range(len(n))) or len(n) < 2:
        raise InputError(f"{FLAG}: {what}: its points are not N = 0 … k", label)
    q = entry["MIN"] + entry["STEP"] * np.arange(len(n))
    if abs(q[-1] - entry["MAX"]) > NODE_TOLERANCE_MM:
        raise InputError(f"{FLAG}: {what}: _MAX {entry['MAX']:g} is not MIN + k STEP = "
                         f"{q[-1]:g}", label)
    return q


def _from_sinumerik(path: Path, inp, options: dict, label: str) -> Baseline:
    """T_old of SINUMERIK files (docs/export-sinumerik.md): ``$AA_ENC_COMP[e,N,AXi]`` (the
    error) of the export's encoder, and ``$AN_CEC[t,N]`` (the error with ``cec_holds=error``,
    its negative with ``correction``) summed per (input, output) axis pair; machine axis names
    as the export's ``axis_names``."""
    from reports.export.sinumerik import DEFAULT_AXIS_NAMES

    names = {**DEFAULT_AXIS_NAMES, **{str(k).upper(): v for k, v in
                                      dict(options.get("axis_names") or {}).items()}}
    axis_of = {v.upper(): a for a, v in names.items()}
    encoder = int(options.get("encoder", 0))
    sign = -1.0 if options.get("cec_holds", "error") == "correction" else 1.0
    files = sorted(path.glob("*.INI")) + sorted(path.glob("*.ini")) if path.is_dir() else [path]
    if not files:
        raise InputError(f"{FLAG}: no .INI file in the folder", label)
    enc: dict[str, dict] = {}
    cec: dict[int, dict] = {}
    for f in dict.fromkeys(files):
        for n, raw in enumerate(f.read_text(encoding="latin-1").splitlines(), 1):
            line = raw.split(";", 1)[0].strip()
            if not line.startswith("$"):
                continue
            where = f"{f.name}, line {n}"
            if mt := _ENC.match(line):
                kind, e, point, name, value = mt.groups()
                if int(e) != encoder or kind == "_IS_MODULO":
                    continue
                a = axis_of.get(name.upper())
                if a is None:
                    raise InputError(f"{FLAG}: {where}: machine axis {name} is none of the "
                                     f"export's axis_names {names}: the axes do not match",
                                     label)
                entry = enc.setdefault(a, {"values": {}})
                if kind is None:
                    entry["values"][int(point)] = _number(value, where, label)
                else:
                    entry[kind[1:].upper()] = _number(value, where, label)
            elif mt := _CEC.match(line):
                kind, t, point, value = mt.groups()
                entry = cec.setdefault(int(t), {"values": {}})
                kind = (kind or "")[1:].upper()
                if not kind:
                    entry["values"][int(point)] = _number(value, where, label)
                elif kind in ("INPUT_AXIS", "OUTPUT_AXIS"):
                    name = value.strip("()").upper()
                    if name not in axis_of:
                        raise InputError(f"{FLAG}: {where}: machine axis {name} is none of "
                                         f"the export's axis_names {names}: the axes do not "
                                         "match", label)
                    entry[kind] = axis_of[name]
                elif kind in ("STEP", "MIN", "MAX"):
                    entry[kind] = _number(value, where, label)
                elif _number(value, where, label) != 0:  # direction, multiplication, modulo
                    raise InputError(f"{FLAG}: {where}: $AN_CEC_{kind}[{t}] = {value}: volmap "
                                     "adds to tables of both directions, without "
                                     "multiplication, not modulo", label)
    tables: dict[tuple[str, str], np.ndarray] = {}
    for a, entry in enc.items():
        what = f"$AA_ENC_COMP[{encoder},N,{names[a]}]"
        q = _k3_positions(entry, what, label)
        _nodes_match(a, q, inp.positions(a), what, label)
        tables[(a, a)] = np.array([entry["values"][i] for i in range(len(q))])
    for t, entry in sorted(cec.items()):
        what = f"$AN_CEC[{t},N]"
        for key in ("INPUT_AXIS", "OUTPUT_AXIS"):
            if key not in entry:
                raise InputError(f"{FLAG}: {what} has no $AN_CEC_{key}", label)
        i, o = entry["INPUT_AXIS"], entry["OUTPUT_AXIS"]
        if i == o:
            raise InputError(f"{FLAG}: {what}: input and output are both {names[i]}", label)
        q = _k3_positions(entry, what, label)
        _nodes_match(i, q, inp.positions(i), what, label)
        v = sign * np.array([entry["values"][n] for n in range(len(q))])
        tables[(i, o)] = tables.get((i, o), 0.0) + v
    if not tables:
        raise InputError(f"{FLAG}: no $AA_ENC_COMP[{encoder},...] or $AN_CEC table in "
                         f"{', '.join(f.name for f in files)}", label)
    return Baseline(tables, f"the SINUMERIK tables of {_ascii(label)}")


__all__ = ["BASELINE_FORMATS", "Baseline", "baseline_note", "load_baseline", "with_baseline"]
