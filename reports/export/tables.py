"""One-dimensional compensation tables that leave the least volumetric error.

A controller's 1-D table holds, at equidistant nodes of one axis, a value it interpolates
linearly and adds to one output coordinate: a positioning table (LinuxCNC COMP_FILE, SINUMERIK
$AA_ENC_COMP, FANUC pitch error, HEIDENHAIN column of the table's own axis) is a function of the
output axis's own position; a cross table (SINUMERIK $AN_CEC, HEIDENHAIN other columns) of
another input axis. What the tables can describe is therefore additive per output coordinate:

    T_o(p) = Σ_i h_io(p_i),  h_io piecewise linear on the nodes of axis i          (1)

The angular errors' Abbe effects (ε × r, r depending on the other axes) are not additive, so
the component values along the reference lines (where r = 0) are not the best tables: this
module fits the node values that minimise Σ |e(p, t) − T(p)|² over a sample of the fit volume
(every node, every mid-point between nodes and the volume's edges, on each axis), for each
output coordinate separately (the squared norm is the sum over the coordinates).

Fit volume: the measured range of the map (``CompensationInput.measured_range``) by default, or
the volume and tool offset the user gives; ``extrapolation="model"`` fits over the whole travel
with the model's extrapolation instead. Beyond the fit volume the tables hold the edge value:
nodes whose interpolation interval reaches into the volume are fitted ("edge"), nodes beyond
them take the fitted tables' value at the volume's edge ("held").

Constants: a constant can move between the tables of one output coordinate without changing
T; volmap puts it into the positioning table (each cross table has zero mean over its nodes).
A controller whose positioning table is zero at a reference position (FANUC) gets the fit under
that constraint, ``zero_at``:

    min Σ |e_o − h_oo|²  subject to  h_oo(reference) = 0                            (2)

When the reference lies beyond the fit volume among the held nodes (the demo: reference 0,
measured from 150 mm), no sample sees the held nodes, so (2) is met there instead: the fitted
nodes are the unconstrained fit and the held nodes on the reference's side go linearly from
the table's value at the volume's edge f(lo) to 0 at the reference r,

    h_oo(q_j) = f(lo) · (q_j − r) / (lo − r)  ("to zero"; beyond r: held)              (3)

Holding f(lo) and constraining it to 0 instead made the edge node take the constraint (its
interval holds only the measured edge): 0, +3.2, −3.2 µm at X 0, 100, 200 mm (finding 32).

A map measured with the controller's compensation on (a re-check) exported with
``--baseline`` (``CompensationInput.baseline``, app/export_baseline.py): ``inp.volumetric``
is e = e_res + T_old, the fit is of e_res, and the tables are

    h_io = h_io,old + Δh_io  (node by node; Δh the fit of e_res by (1)–(3))            (4)

so what they leave, e − T, is what the increments leave of e_res.

Values are ERRORS (actual − nominal, mm) of the output coordinate, as the writers' effective
tables: a writer converts them to its controller's sign.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from app.errormap.memo import Memo, items
from reports.export.base import AXES, CompensationInput, ExportError

METHODS = ("lsq", "lines")
STRUCTURES = ("positioning", "cross")
EXTRAPOLATIONS = ("hold", "model")
#: (input, output) pairs of the cross tables, in the writers' order (EYX, EZX, EXY, EZY, EXZ, EYZ).
CROSS = (("X", "Y"), ("X", "Z"), ("Y", "X"), ("Y", "Z"), ("Z", "X"), ("Z", "Y"))
#: Squareness as a linear function of the input: (input, output) -> (term, factor),
#: Δx = −EC0Y·y + EB0Z·z, Δy = −EA0Z·z (DESIGN.md).
SQUARENESS_TERMS = {("Y", "X"): ("EC0Y", -1.0), ("Z", "X"): ("EB0Z", 1.0),
                    ("Z", "Y"): ("EA0Z", -1.0)}


@dataclass(frozen=True)
class TableFit:
    """Fitted 1-D tables and what they leave.

    Attributes
    ----------
    tables : dict of (input, output) to (n,) float
        Error (actual − nominal) of the output coordinate at the nodes of the input axis, mm.
    positions : dict of str to (n,) float
        The nodes of each axis (:meth:`CompensationInput.positions`), mm.
    status : dict of str to (n,) str
        Per node: "measured" (inside the fit volume), "edge" (outside, fitted from the volume
        part of its interval), "held" (the fitted value at the volume's edge), "to zero"
        (``zero_at`` beyond the volume: on the line from that value to 0 there, (3)).
    volume : dict of str to (float, float)
        The fit volume, mm.
    tool_offset : (3,) float
    method, structure, extrapolation : str
    rms_before, max_before, rms_after, max_after : float
        Volumetric error |e| before and after the tables over the fit volume's sample, mm.
    rms_recheck, max_recheck, u_rms_recheck, u_max_recheck : float or None
        What the tables leave as a re-check map states it (its datum-free figure): |e − T|
        after the least-squares rigid motion over the fit volume is removed, on the map's own
        nodes and quadrature, and its 1σ from the map's covariance (:func:`recheck`), mm;
        None when not computed (u: when ``inp`` carries no map).
    """

    tables: dict[tuple[str, str], np.ndarray]
    positions: dict[str, np.ndarray]
    status: dict[str, np.ndarray]
    volume: dict[str, tuple[float, float]]
    tool_offset: tuple[float, float, float]
    method: str
    structure: str
    extrapolation: str
    rms_before: float
    max_before: float
    rms_after: float
    max_after: float
    notes: dict[str, str] = field(default_factory=dict)
    rms_recheck: float | None = None
    max_recheck: float | None = None
    u_rms_recheck: float | None = None
    u_max_recheck: float | None = None

    def table(self, input_axis: str, output_axis: str) -> np.ndarray:
        return self.tables[(input_axis, output_axis)]

    def summary(self) -> str:
        """One line: the residual beside the uncompensated error, µm, and the volume (and, in
        ``notes["left"]``, how the residual was taken when not from the fitted tables)."""
        v = ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in self.volume.items())
        t = self.tool_offset
        how = f" ({self.notes['left']})" if self.notes.get("left") else ""
        return (f"{self.method} {self.structure} tables over {v} mm (tool offset {t[0]:g}, "
                f"{t[1]:g}, {t[2]:g} mm): volumetric error RMS {self.rms_before * 1e3:.2f} um, "
                f"max {self.max_before * 1e3:.2f} um; left by the tables: RMS "
                f"{self.rms_after * 1e3:.2f} um, max {self.max_after * 1e3:.2f} um{how}"
                + self.recheck_text())

    def recheck_text(self) -> str:
        """``; as a re-check map shows it …`` (the datum-free figure), or "" when not known."""
        if self.rms_recheck is None or self.max_recheck is None:
            return ""
        known = self.u_rms_recheck is not None and self.u_max_recheck is not None
        u_rms = f" +- {2 * self.u_rms_recheck * 1e3:.2f}" if known else ""
        u_max = f" +- {2 * self.u_max_recheck * 1e3:.2f}" if known else ""
        return (f"; as a re-check map shows it (best-fit rigid motion removed): RMS "
                f"{self.rms_recheck * 1e3:.2f}{u_rms} um, max {self.max_recheck * 1e3:.2f}"
                f"{u_max} um" + (" (U = 2u)" if known else ""))

    def extent(self, axis: str) -> str:
        """Which nodes of ``axis`` are measured and which are held (one line)."""
        q, s = self.positions[axis], self.status[axis]
        parts = []
        for kind in ("measured", "edge", "held", "to zero"):
            sel = q[s == kind]
            if sel.size:
                parts.append(f"{kind} {_ranges(q, s == kind)}")
        return f"axis {axis} nodes: " + "; ".join(parts) + " mm"


def node_ranges(q: np.ndarray, mask: np.ndarray) -> str:
    """The nodes ``q`` (mm) where ``mask`` holds, as runs: ``0..100, 1400..1500``."""
    return _ranges(q, mask)


def _ranges(q: np.ndarray, mask: np.ndarray) -> str:
    out, i = [], 0
    while i < len(q):
        if mask[i]:
            j = i
            while j + 1 < len(q) and mask[j + 1]:
                j += 1
            out.append(f"{q[i]:g}" if i == j else f"{q[i]:g}..{q[j]:g}")
            i = j + 1
        else:
            i += 1
    return ", ".join(out)


def fit_volume(inp: CompensationInput, volume: Mapping[str, tuple[float, float]] | None = None,
               extrapolation: str = "hold") -> dict[str, tuple[float, float]]:
    """The fit volume: ``volume`` (clipped into the travel), else the travel with
    ``extrapolation="model"``, else the map's measured range, else the travel; mm."""
    if extrapolation not in EXTRAPOLATIONS:
        raise ExportError(f"extrapolation must be 'hold' or 'model', not {extrapolation!r}")
    out = {}
    for a in AXES:
        lo, hi = (float(v) for v in inp.travel[a])
        if volume is not None and a in volume:
            vlo, vhi = (float(v) for v in volume[a])
            if not (np.isfinite(vlo) and np.isfinite(vhi) and vlo <= vhi):
                raise ExportError(f"volume.{a}: [{vlo:g}, {vhi:g}] is not a range")
            if vhi < lo or vlo > hi:
                raise ExportError(f"volume.{a}: {vlo:g}..{vhi:g} mm lies outside the travel "
                                  f"{lo:g}..{hi:g} mm")
            out[a] = (max(vlo, lo), min(vhi, hi))
        elif extrapolation == "hold" and inp.measured_range and a in inp.measured_range:
            mlo, mhi = (float(v) for v in inp.measured_range[a])
            out[a] = (max(mlo, lo), min(mhi, hi))
        else:
            out[a] = (lo, hi)
    return out


def describe(inp: CompensationInput, method: str = "lsq", extrapolation: str = "hold",
             volume: Mapping[str, tuple[float, float]] | None = None,
             zero_at: Mapping[str, float] | None = None) -> list[str]:
    """Lines for a file's header: how the tables were made, which nodes are measured and which
    hold the edge value (``zero_at``, as :func:`fit_tables`: which go to 0 at the reference
    position beyond the fit volume, (3))."""
    vol = fit_volume(inp, volume, extrapolation)
    how = ("least squares: the values that leave the least volumetric error over"
           if method == "lsq" else "component values along the reference lines; fit volume")
    out = [f"tables: {how} " + ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in vol.items())
           + " mm" + ("" if extrapolation == "hold" else " (the model's extrapolation)")]
    rng = inp.measured_range or {}
    for a in AXES:
        q = inp.positions(a)
        s = _status(q, *vol[a])
        if a in rng:  # inside a fit volume larger than what was measured: the model's
            lo, hi = (float(v) for v in rng[a])  # extrapolation, not measured (review 4, #15)
            s = np.where((s == "measured") & ((q < lo - 1e-9) | (q > hi + 1e-9)),
                         "extrapolated", s)
        side = (to_zero_nodes(q, _status(q, *vol[a]), vol[a], float(zero_at[a]))
                if method == "lsq" and zero_at and a in zero_at else None)
        if side is not None:
            s = np.where(side, "to zero", s)
        parts = [f"{k} {_ranges(q, s == k)}" for k in ("measured", "extrapolated", "edge",
                                                       "held", "to zero") if (s == k).any()]
        why = [w for k, w in (("extrapolated", "extrapolated: inside the fit volume but beyond "
                               f"the measured range {_ranges_of(rng.get(a))}, the tables fit "
                               "the model's extrapolation there; --extrapolation hold holds "
                               "only beyond the fit volume"),
                              ("edge", "edge: fitted from the measured part of its interval"),
                              ("held", "held: the table's value at that range's edge"),
                              ("to zero", "to zero: from the table's value at that range's "
                               "edge linearly to 0 at the reference position "
                               f"{a} {float((zero_at or {}).get(a, 0.0)):g} mm, where the "
                               "control's compensation is zero, then held"))
               if (s == k).any()]
        out.append(f"axis {a} nodes: " + "; ".join(parts) + " mm"
                   + (f" ({'; '.join(why)})" if why else ""))
    return out


def _ranges_of(rng) -> str:
    return f"{float(rng[0]):g}..{float(rng[1]):g} mm" if rng is not None else "(not stated)"


def _hat(nodes: np.ndarray, s: np.ndarray):
    """Sparse (len(s), len(nodes)) linear-interpolation weights (the controllers'
    interpolation; beyond the end nodes the end value)."""
    from scipy.sparse import csr_matrix

    n = len(nodes)
    if n == 1:
        return csr_matrix(np.ones((len(s), 1)))
    j = np.clip(np.searchsorted(nodes, s, side="right") - 1, 0, n - 2)
    f = np.clip((s - nodes[j]) / (nodes[j + 1] - nodes[j]), 0.0, 1.0)
    rows = np.r_[np.arange(len(s)), np.arange(len(s))]
    return csr_matrix((np.r_[1.0 - f, f], (rows, np.r_[j, j + 1])), shape=(len(s), n))


def _solve(hat, target: np.ndarray, zero: np.ndarray | None = None) -> np.ndarray:
    """Least-squares node values: the normal equations (tridiagonal); nodes without any
    sample get 0 (the caller holds them). ``zero`` (n,): the constraint zero · v = 0 (2),
    by the bordered normal equations [[HᵀH, zᵀ], [z, 0]] [v, λ] = [Hᵀy, 0]."""
    from scipy.sparse import bmat, csc_matrix, diags
    from scipy.sparse.linalg import spsolve

    normal = (hat.T @ hat).tocsc()
    empty = normal.diagonal() <= 1e-12
    normal = normal + diags(empty.astype(float))
    if zero is None:
        return np.atleast_1d(spsolve(normal, hat.T @ target))
    row = csc_matrix(np.asarray(zero, dtype=float)[None, :])
    kkt = bmat([[normal, row.T], [row, None]], format="csc")
    return np.atleast_1d(spsolve(kkt, np.r_[hat.T @ target, 0.0]))[:-1]


def _samples(nodes: np.ndarray, lo: float, hi: float) -> np.ndarray:
    mids = (nodes[:-1] + nodes[1:]) / 2 if len(nodes) > 1 else nodes
    s = np.concatenate([nodes, mids, [lo, hi]])
    return np.unique(s[(s >= lo - 1e-9) & (s <= hi + 1e-9)])


def _status(nodes: np.ndarray, lo: float, hi: float) -> np.ndarray:
    out = np.full(len(nodes), "held", dtype=object)
    inside = (nodes >= lo - 1e-9) & (nodes <= hi + 1e-9)
    out[inside] = "measured"
    for j in np.flatnonzero(~inside):
        left = nodes[j - 1] if j > 0 else nodes[j]
        right = nodes[j + 1] if j + 1 < len(nodes) else nodes[j]
        if left < hi - 1e-9 and right > lo + 1e-9:  # its interval reaches into the volume
            out[j] = "edge"
    return out.astype(str)


def _squareness_field(inp: CompensationInput, p: np.ndarray) -> np.ndarray:
    out = np.zeros_like(p)
    for (i, o), (term, factor) in SQUARENESS_TERMS.items():
        out[:, AXES.index(o)] += factor * float(inp.squareness.get(term, 0.0)) * p[:, AXES.index(i)]
    return out


def fit_tables(
    inp: CompensationInput,
    structure: str = "cross",
    *,
    method: str = "lsq",
    volume: Mapping[str, tuple[float, float]] | None = None,
    tool_offset: tuple[float, float, float] | None = None,
    extrapolation: str = "hold",
    without_squareness: bool = False,
    squareness_left: bool = False,
    zero_at: Mapping[str, float] | None = None,
) -> TableFit:
    """Fit the 1-D tables of ``structure`` to the volumetric error of ``inp``.

    Parameters
    ----------
    inp : CompensationInput
    structure : {"positioning", "cross"}
        ``positioning``: one table per axis, a function of its own position (LinuxCNC, FANUC);
        ``cross``: also the six cross tables (input ≠ output: SINUMERIK CEC, HEIDENHAIN).
    method : {"lsq", "lines"}
        ``lsq``: least squares over the fit volume (1); ``lines``: the component values along
        the reference lines (positioning EXX…, straightness and squareness for the cross
        tables; the work-chain sign applied), as volmap wrote before.
    volume : mapping, optional
        Fit volume per axis, mm (default: the measured range, see :func:`fit_volume`).
    tool_offset : (3,) float, optional
        The tool offset the tables are for, mm (default ``inp.tool_offset``).
    extrapolation : {"hold", "model"}
        Beyond the measured range: hold the edge value, or use the model's extrapolation (fit
        over the whole travel).
    without_squareness : bool
        Leave squareness out of the fitted error (a matrix kinematics carries it).
    squareness_left : bool
        With ``without_squareness``: nothing carries the squareness (SINUMERIK and HEIDENHAIN
        ``squareness="none"``), so the residual includes it; otherwise the residual is the one
        left once something else (a matrix, a table of its own) has removed it.
    zero_at : mapping axis to position (mm), optional
        Every table whose input is that axis is 0 at that position of it (FANUC: the
        compensation is zero at the reference position; SINUMERIK ``reference_point``: each
        MSEC and CEC table zero at its input axis's reference point, so no axis steps when the
        compensation becomes active there). ``lsq`` fits under that constraint (2), or (3)
        beyond the fit volume; ``lines`` subtracts the value there, as the controller does.
        A pinned cross table keeps its constant (it is not moved into the positioning
        table).

    Returns
    -------
    TableFit

    A map's fit (``inp.volumetric`` with a ``fingerprint``, as :func:`app.compensation.
    compensation_input` makes it) is computed once per input and arguments in a process: the
    demo, each writer and the report ask for the same tables.
    """
    args = (structure, method, volume, tool_offset, extrapolation, without_squareness,
            squareness_left, zero_at)
    key = _key(inp, args)
    if key is None:
        return _fit_tables(inp, *args)
    return _FITS.get(key, lambda: _fit_tables(inp, *args))


_FITS = Memo()
"""The table fits made in this process (:func:`fit_tables`)."""
_BEFORE = Memo()
"""The uncompensated figures made in this process (:func:`before_tables`)."""


def _key(inp: CompensationInput, args: tuple) -> tuple | None:
    """Everything a fit or figure of ``inp`` depends on, with ``args``; None when ``inp``'s
    volumetric error carries no fingerprint of its map (nothing is then kept) or an argument
    is not a plain number (the fit refuses it)."""
    mark = getattr(inp.volumetric, "fingerprint", None)
    if not isinstance(mark, str):
        return None
    c = inp.components
    try:
        parts = tuple(items(a) if isinstance(a, Mapping) else
                      tuple(float(v) for v in a) if isinstance(a, tuple | list | np.ndarray)
                      else a for a in args)
        return (mark, items(inp.travel), items(inp.pitch), tuple(inp.tool_chain),
                tuple(inp.work_chain), items(inp.squareness), tuple(map(float, inp.tool_offset)),
                items(inp.measured_range),
                tuple(c["axis"].astype(str)), tuple(c["component"].astype(str)),
                c[["position", "value", "u"]].to_numpy(float).tobytes(),
                parts, EVAL_PER_AXIS, MAX_EVALUATIONS)
    except (TypeError, ValueError, KeyError):
        return None


def _fit_tables(inp: CompensationInput, structure: str, method: str, volume, tool_offset,
                extrapolation: str, without_squareness: bool, squareness_left: bool,
                zero_at) -> TableFit:
    if method not in METHODS:
        raise ExportError(f"tables must be one of {', '.join(METHODS)}, not {method!r}")
    if structure not in STRUCTURES:
        raise ExportError(f"structure must be 'positioning' or 'cross', not {structure!r}")
    t = np.asarray(inp.tool_offset if tool_offset is None else tool_offset, dtype=float)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise ExportError(f"tool offset ({', '.join(f'{v:g}' for v in t.ravel())}) mm is not "
                          "three finite numbers")
    vol = fit_volume(inp, volume, extrapolation)
    nodes = {a: inp.positions(a) for a in AXES}
    status = {a: _status(nodes[a], *vol[a]) for a in AXES}
    samples = {a: _samples(nodes[a], *vol[a]) for a in AXES}

    base = dict(inp.baseline or {})  # --baseline: the tables active during a re-check (4)

    def base_sum(p: np.ndarray) -> np.ndarray | float:
        return table_sum(base, nodes, p) if base else 0.0

    def error(p: np.ndarray) -> np.ndarray:  # with a baseline: e_res, what the increments fit
        e = np.asarray(inp.volumetric(p, t), dtype=float) - base_sum(p)
        if e.shape != p.shape or not np.all(np.isfinite(e)):
            raise ExportError("the volumetric error is not finite over the fit volume")
        return e - _squareness_field(inp, p) if without_squareness else e

    pairs = [(a, a) for a in AXES] + (list(CROSS) if structure == "cross" else [])
    for i, o in base:
        if (i, o) not in pairs:
            raise ExportError(f"the baseline holds a table of input {i}, output {o}, which "
                              f"{structure} tables do not hold")
    zero = dict(zero_at or {})  # every table of input axis a zero at zero[a] (2), (3)
    # lsq, the reference beyond the fit volume: the fitted nodes stay the unconstrained fit,
    # the held nodes on the reference's side go to 0 there (3); else the constrained fit (2)
    ramps = {a: r for a in zero if method == "lsq"
             and (r := to_zero_nodes(nodes[a], status[a], vol[a], zero[a])) is not None}
    constrained = {a: at for a, at in zero.items() if a not in ramps}
    if method == "lines":
        tables = _lines(inp, pairs, nodes, without_squareness)
    else:
        tables = _lsq(error, samples, nodes, pairs,
                      {a: _hold_matrix(nodes[a], status[a], vol[a]) for a in constrained},
                      constrained)
    for (i, _o), v in tables.items():  # beyond the volume: hold (edge nodes keep their fit)
        _hold(v, nodes[i], status[i], vol[i], method)
    for a, side in ramps.items():
        for (i, _o), v in tables.items():
            if i == a:
                _to_zero(v, nodes[a], status[a], vol[a], zero[a], side)
        status[a] = np.where(side, "to zero", status[a])
    for (i, _o), v in tables.items():  # lsq: 0 there already (to rounding); lines: as the
        if i in zero:  # controller
            v -= float(np.interp(zero[i], nodes[i], v))
    if method == "lsq":  # constants into the positioning table (not of a pinned table)
        for (i, o), v in tables.items():
            if i != o and i not in zero and o not in zero:
                c = float(np.mean(v))
                v -= c
                tables[(o, o)] += c
    grid = evaluation_grid(inp, vol)
    err = error(grid)
    # before: the one volumetric figure of the fit volume (= the verdict's in the measured
    # region, edges and corners included: app/errormap/volumetric.py)
    before = before_tables(inp, vol, t)
    def described(p: np.ndarray) -> np.ndarray:  # what the tables (and a matrix) remove, mm
        return table_sum(tables, nodes, p) + (  # with a baseline: the increments' share
            _squareness_field(inp, p) if without_squareness and not squareness_left else 0)

    left = np.linalg.norm(err - table_sum(tables, nodes, grid)
                          + (_squareness_field(inp, grid)
                             if without_squareness and squareness_left else 0), axis=1)
    checked = recheck(inp, vol, t, described, base_sum)
    # (4): the new tables = the baseline + the increments, node by node (beyond the fit
    # volume the old values kept, the increment held); what they leave of e = e_res + T_old
    # is what the increments leave of e_res
    tables = {k: v + base[k] if k in base else v for k, v in tables.items()}
    return TableFit(tables, nodes, status, vol, (float(t[0]), float(t[1]), float(t[2])), method,
                    structure, extrapolation, before["rms"], before["max"],
                    float(np.sqrt(np.mean(left**2))), float(left.max()), **checked)


def recheck(inp: CompensationInput, volume: Mapping[str, tuple[float, float]], t,
            described, baseline=None) -> dict[str, float | None]:
    """What tables leave as a re-check map states it, mm (review 2, finding 25): the
    TableFit fields ``rms_recheck``, ``max_recheck``, ``u_rms_recheck``, ``u_max_recheck``.

    A re-check map (the machine measured again with the tables loaded) is zero at its
    reference and has the measurement frame removed, so it cannot show the part of what the
    tables leave, e(p, t) − ``described(p)`` (``described``: (n, 3) mm -> (n, 3) mm, what
    the tables remove), that is a rigid motion over the measured region — the tables'
    constant at the reference included: its reference-based figure differs from "left by the
    tables" by such a motion (the demo's LinuxCNC set: RMS 6.77 µm left, 11.95 µm in the
    re-check's verdict figure). Its datum-free figure removes the least-squares rigid motion
    over the region (app/errormap/datum.py); this is that figure of the residual over
    ``volume``, on the map's nodes and quadrature (:func:`app.errormap.volumetric.
    region_axes_of`), so it is the one a re-check map's summary.json gives
    (``datum.datum_free_rms_mm``, ``_max_mm``) when ``volume`` is its measured region (the
    demo: 5.74 / 17.95 µm predicted, 5.67 ± 0.05 / 18.12 ± 0.34 µm (1σ) re-checked). u: from the
    map's covariance when ``inp.volumetric`` is a map's (app/compensation.MapError), else
    None. ``baseline`` ((n, 3) mm -> (n, 3) mm, ``--baseline``): the old tables, which
    ``inp.volumetric`` includes and the map (the residual) does not; ``described`` is then
    the increments'."""
    from app.errormap.datum import residual_free_with_u, rigid_free_figures
    from app.errormap.volumetric import region_axes_of

    t = np.asarray(t, float)
    axes = region_axes_of(inp.travel, inp.pitch, volume)
    model = getattr(inp.volumetric, "model", None)
    if model is not None and hasattr(model, "cov"):
        found = residual_free_with_u(model, axes, t, described)
        return {"rms_recheck": float(found["rms"]), "max_recheck": float(found["max"]),
                "u_rms_recheck": found["u_rms"], "u_max_recheck": found["u_max"]}
    found = rigid_free_figures(lambda p: np.asarray(inp.volumetric(p, t), float)
                               - (0.0 if baseline is None else baseline(p)) - described(p),
                               axes, t)
    return {"rms_recheck": float(found["rms"]), "max_recheck": float(found["max"]),
            "u_rms_recheck": None, "u_max_recheck": None}


def before_tables(inp, volume: dict, t) -> dict:
    """Max and RMS of the modelled volumetric error over ``volume`` at tool offset t, mm, by
    :func:`app.errormap.volumetric.max_and_rms` on the nodes of
    :func:`app.errormap.volumetric.region_axes_of` (the verdict's figure when ``volume`` is
    the measured region)."""
    key = _key(inp, ("before", volume, tuple(np.broadcast_to(np.asarray(t, float), 3))))
    if key is None:
        return _before_tables(inp, volume, t)
    return _BEFORE.get(key, lambda: _before_tables(inp, volume, t))


def _before_tables(inp, volume: dict, t) -> dict:
    from app.errormap.volumetric import max_and_rms, region_axes_of

    t = np.asarray(t, dtype=float)
    return max_and_rms(lambda p: np.asarray(inp.volumetric(p, t), float),
                       region_axes_of(inp.travel, inp.pitch, volume))


#: Samples per axis of the grid the residual is reported on.
EVAL_PER_AXIS = 25
#: Largest number of model evaluations for one axis's marginal mean.
MAX_EVALUATIONS = 200_000


def evaluation_grid(inp: CompensationInput, volume: Mapping[str, tuple[float, float]]
                    ) -> np.ndarray:
    """The commanded positions (n, 3) every stated residual is taken on, mm: per axis up to
    EVAL_PER_AXIS of the fit's samples in ``volume`` (nodes, mid-points, the edges), so that
    the fit, the files' headers and the tables read back by the controller's rules are
    stated on one grid."""
    return _grid({a: _thin(_samples(inp.positions(a), *volume[a]), EVAL_PER_AXIS)
                  for a in AXES})


def residual(inp: CompensationInput, volume: Mapping[str, tuple[float, float]], t,
             described) -> tuple[float, float]:
    """(RMS, max) of |e − described(p)| on :func:`evaluation_grid`, mm: what tables that
    describe the error ``described(p)`` ((n, 3) mm, e.g. read back from written files by the
    controller's rules) leave of the modelled volumetric error e at tool offset t."""
    grid = evaluation_grid(inp, volume)
    e = np.asarray(inp.volumetric(grid, np.asarray(t, dtype=float)), dtype=float)
    left = np.linalg.norm(e - np.asarray(described(grid), dtype=float), axis=1)
    return float(np.sqrt(np.mean(left**2))), float(left.max())


def _grid(axes: Mapping[str, np.ndarray]) -> np.ndarray:
    return np.stack(np.meshgrid(*(axes[a] for a in AXES), indexing="ij"), axis=-1).reshape(-1, 3)


def _thin(s: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` of the samples ``s``, evenly spread, the ends kept."""
    if len(s) <= n:
        return s
    return s[np.unique(np.round(np.linspace(0, len(s) - 1, n)).astype(int))]


def table_sum(tables: Mapping[tuple[str, str], np.ndarray], nodes: Mapping[str, np.ndarray],
              p: np.ndarray) -> np.ndarray:
    """The error the tables describe at commanded positions (n, 3), mm (linear interpolation,
    end values beyond the nodes)."""
    p = np.atleast_2d(np.asarray(p, dtype=float))
    out = np.zeros_like(p)
    for (i, o), v in tables.items():
        out[:, AXES.index(o)] += np.interp(p[:, AXES.index(i)], nodes[i], v)
    return out


def _hold_matrix(q: np.ndarray, status: np.ndarray, vol) -> np.ndarray:
    """(n, n) A with table = A · fitted values after :func:`_hold` (``lsq``): the identity
    on the fitted nodes, the interpolation weights at the volume's edge for the held ones."""
    n = len(q)
    a = np.eye(n)
    keep = np.flatnonzero(status != "held")
    if keep.size == 0 or keep.size == n:
        return a
    for j in np.flatnonzero(status == "held"):
        edge = vol[0] if q[j] < vol[0] else vol[1]
        a[j] = 0.0
        a[j, keep] = _hat(q[keep], np.array([edge])).toarray()[0]
    return a


def _lsq(error, samples, nodes, pairs, holds=None, zero=None
         ) -> dict[tuple[str, str], np.ndarray]:
    """Least-squares node values of the additive model (1) on a product grid of samples.

    On a product grid with equal weights, additive functions of different axes with zero mean
    are orthogonal to each other, to the constants and to every interaction term; the hat
    functions of one axis span the constants. So the least-squares h_io is the 1-D
    least-squares fit (hat functions on the samples of axis i) to the marginal mean of e_o
    over the other axes, the mean removed, and the overall mean goes into the positioning table
    (exact on the full grid; with many nodes the other axes are thinned so that one marginal
    takes at most MAX_EVALUATIONS model evaluations).
    """
    tables: dict[tuple[str, str], np.ndarray] = {}
    inputs = sorted({i for i, _ in pairs}, key=AXES.index)
    means: dict[str, np.ndarray] = {}
    overall = np.zeros(3)
    evaluated: dict[tuple[bytes, ...], np.ndarray] = {}  # the grid is often the same for all
    for i in inputs:
        others = [a for a in AXES if a != i]
        per_other = max(2, int(np.sqrt(MAX_EVALUATIONS / len(samples[i]))))
        axes = {a: samples[a] if a == i else _thin(samples[a], per_other) for a in AXES}
        shape = tuple(len(axes[a]) for a in AXES)
        key = tuple(axes[a].tobytes() for a in AXES)
        if key not in evaluated:
            evaluated[key] = error(_grid(axes)).reshape(*shape, 3)
        e = evaluated[key]
        mean = e.mean(axis=tuple(AXES.index(a) for a in others))  # (n_i, 3)
        means[i] = mean
        overall = mean.mean(axis=0)
    hats = {i: _hat(nodes[i], samples[i]) for i in inputs}
    zero = zero or {}
    if zero and any(i != o for i, o in pairs):  # pinned cross tables: one joint fit (5)
        return _lsq_pinned(means, hats, nodes, pairs, holds, zero)
    for i, o in pairs:
        target = means[i][:, AXES.index(o)] - means[i][:, AXES.index(o)].mean()
        tables[(i, o)] = _solve(hats[i], target)
    for o in AXES:
        if o in zero:  # the overall mean stays in, under the constraint (2)
            c = (_hat(nodes[o], np.array([float(zero[o])])) @ holds[o])[0]
            tables[(o, o)] = _solve(hats[o], means[o][:, AXES.index(o)], c)
        else:
            tables[(o, o)] = tables[(o, o)] + float(overall[AXES.index(o)])
    return tables


def _lsq_pinned(means, hats, nodes, pairs, holds, zero) -> dict[tuple[str, str], np.ndarray]:
    """The tables of (1) with every table of an input axis in ``zero`` zero at that
    position (SINUMERIK ``reference_point``): the constant no longer moves freely between the
    tables of one output, so they are fitted jointly. On the product grid of samples (equal
    weights, n_i samples of axis i, H_i its hat matrix, ē_i the marginal mean of e_o) the
    objective per output o is, divided by the number of grid points,

        Q = Σ_i |H_i h_i|² / n_i − 2 Σ_i ē_iᵀ H_i h_i / n_i
            + Σ_{i≠j} (1ᵀ H_i h_i)(1ᵀ H_j h_j) / (n_i n_j)                               (5)

    minimised subject to c_i h_i = 0 for the pinned inputs (c_i: the value at the position
    after the edge values are held, as (2)) by the bordered normal equations; nodes without
    a sample get 0 (held later). Minimum-norm where constants of unpinned tables trade."""
    out: dict[tuple[str, str], np.ndarray] = {}
    for o in AXES:
        ins = [i for i, oo in pairs if oo == o]
        sizes = [len(nodes[i]) for i in ins]
        start = np.concatenate([[0], np.cumsum(sizes)])
        n = int(start[-1])
        a = np.zeros((n, n))
        b = np.zeros(n)
        ones = []
        for k, i in enumerate(ins):
            h = hats[i].toarray()
            ni = h.shape[0]
            sl = slice(start[k], start[k + 1])
            a[sl, sl] += h.T @ h / ni
            b[sl] = h.T @ means[i][:, AXES.index(o)] / ni
            ones.append(h.sum(axis=0) / ni)
        for k in range(len(ins)):
            for m in range(len(ins)):
                if k != m:
                    a[start[k]:start[k + 1], start[m]:start[m + 1]] += np.outer(ones[k],
                                                                                ones[m])
        empty = np.diag(a) <= 1e-12
        a[empty, empty] = 1.0
        rows = []
        for k, i in enumerate(ins):
            if i in zero:
                c = np.zeros(n)
                c[start[k]:start[k + 1]] = (_hat(nodes[i], np.array([float(zero[i])]))
                                            @ holds[i])[0]
                rows.append(c)
        c = np.array(rows).reshape(len(rows), n)
        kkt = np.block([[a, c.T], [c, np.zeros((len(rows), len(rows)))]])
        sol = np.linalg.lstsq(kkt, np.r_[b, np.zeros(len(rows))], rcond=None)[0][:n]
        for k, i in enumerate(ins):
            out[(i, o)] = sol[start[k]:start[k + 1]]
    return out


def _hold(v: np.ndarray, q: np.ndarray, status: np.ndarray, vol, method: str) -> None:
    """Nodes beyond the volume take the edge value: the table's value at the volume's edge.

    ``lsq``: the fitted piecewise-linear function evaluated at the edge, f(lo) and f(hi); lo
    lies between the "edge" node and the first "measured" node (or on a node), both fitted, so
    the held value is the fit at the measured edge, not the edge node's value (which lies up to
    one pitch outside and is partly extrapolated). The edge node keeps its fitted value: the
    table between it and the first measured node is the fit inside the volume.
    ``lines``: the table's value at the edge (the component values interpolated)."""
    lo, hi = vol
    keep = status != "held" if method == "lsq" else status == "measured"
    if not keep.any():
        return
    fitted = v.copy()
    if method == "lsq":  # interpolate among the fitted nodes only (held nodes hold 0 now)
        at_lo, at_hi = np.interp([lo, hi], q[keep], fitted[keep])
    else:
        at_lo, at_hi = np.interp([lo, hi], q, fitted)
    v[(q < lo) & ~keep] = at_lo
    v[(q > hi) & ~keep] = at_hi


def to_zero_nodes(q: np.ndarray, status: np.ndarray, vol, at: float) -> np.ndarray | None:
    """The nodes that go to 0 at a reference position ``at`` (mm) beyond the fit volume (3):
    the held nodes on its side, when the reference lies among them (at or beyond the held
    node next to the volume); None when it does not (inside the volume, or within the
    interval of the outermost fitted node: the constrained fit (2) then applies)."""
    lo, hi = vol
    held = status == "held"
    if at < lo - 1e-9:
        side = held & (q < lo)
        ok = side.any() and at <= q[side].max() + 1e-9
    elif at > hi + 1e-9:
        side = held & (q > hi)
        ok = side.any() and at >= q[side].min() - 1e-9
    else:
        return None
    return side if ok else None


def _to_zero(v: np.ndarray, q: np.ndarray, status: np.ndarray, vol, at: float,
             side: np.ndarray) -> None:
    """The held nodes ``side`` (:func:`to_zero_nodes`) on the line from the table's value at
    the volume's edge to 0 at the reference position ``at`` (3); the nodes beyond the
    reference hold the line's value at the first node at or beyond it (0 when the reference
    is a node), so the table is exactly 0 there and goes from its fitted value to 0 outside the
    fit volume, where no data constrain it: the fitted nodes are those of the unconstrained
    fit (finding 32: the constraint on the held value moved the barely determined edge node
    instead, 0, +3.2, −3.2 µm at X 0, 100, 200 mm on the demo)."""
    lo, hi = vol
    edge = lo if at < lo else hi
    keep = status != "held"
    f = float(np.interp(edge, q[keep], v[keep]))
    line = f * (q - at) / (edge - at)
    beyond = side & ((q < at - 1e-9) if at < lo else (q > at + 1e-9))
    v[side & ~beyond] = line[side & ~beyond]
    if beyond.any():  # the first node at or beyond the reference: the reference itself (0)
        reached = side & ((q <= at + 1e-9) if at < lo else (q >= at - 1e-9))  # when a node
        first = int(np.flatnonzero(reached)[-1 if at < lo else 0])
        v[beyond] = line[first]


def _lines(inp: CompensationInput, pairs, nodes, without_squareness: bool):
    names = {(a, a): f"E{a}{a}" for a in AXES}
    names.update({(i, o): f"E{o}{i}" for i, o in CROSS})
    tables = {}
    for i, o in pairs:
        q, v = inp.component(names[(i, o)])
        sign = 1.0 if i in inp.tool_chain else -1.0
        values = sign * np.interp(nodes[i], q, v)
        if (i, o) in SQUARENESS_TERMS and not without_squareness:
            term, factor = SQUARENESS_TERMS[(i, o)]
            values = values + factor * float(inp.squareness.get(term, 0.0)) * nodes[i]
        tables[(i, o)] = values
    return tables


#: The formats whose files are 1-D tables, and the table structure each can hold.
TABLE_FORMATS = {"linuxcnc": "positioning", "sinumerik": "cross", "heidenhain": "cross",
                 "fanuc": "positioning"}
#: LinuxCNC kinematics that carry squareness in a matrix (reports/export/linuxcnc.py).
_MATRIX_KINS = ("volmapkins", "matrixkins")


def export_fit(inp: CompensationInput, fmt: str, options: Mapping | None = None) -> TableFit:
    """The tables ``volmap export --format fmt`` writes with the writer ``options`` (tables,
    extrapolation, volume; LinuxCNC kinematics; SINUMERIK / HEIDENHAIN squareness), fitted as
    the writer fits them, with what they leave: what the
    export's summary line and the report's "Compensation tables" section state (FANUC: they
    state what PITCH.TXT leaves as the control applies it, fanuc.plan_fanuc's ``applied``;
    reports/export/stated.stated).

    Raises
    ------
    ExportError
        ``fmt`` writes no 1-D tables, or the options are out of range.
    """
    if fmt not in TABLE_FORMATS:
        raise ExportError(f"--format {fmt} writes no 1-D tables")
    o = dict(options or {})
    # SINUMERIK merge|separate|none, HEIDENHAIN merge|none; the other formats have no such
    # option (LinuxCNC: a matrix kinematics carries it, FANUC: the tables fit it)
    square = o.get("squareness", "merge") if fmt in ("sinumerik", "heidenhain") else "merge"
    without = (o.get("kinematics") in _MATRIX_KINS if fmt == "linuxcnc"
               else square != "merge")
    zero = None
    pin = o.get("reference_position") if fmt == "fanuc" else (
        o.get("reference_point") if fmt == "sinumerik" else None)
    if fmt == "fanuc" or pin is not None:  # zero at the reference position (FANUC: default
        ref = pin  # 0) or the SINUMERIK reference points, clipped into the travel
        zero = {}
        for a in AXES:
            lo, hi = (float(v) for v in inp.travel[a])
            r = ref.get(a) if isinstance(ref, Mapping) else ref
            if r is None and fmt == "sinumerik":  # an axis not given: not pinned
                continue
            zero[a] = min(max(0.0 if r is None else float(r), lo), hi)
    return fit_tables(inp, TABLE_FORMATS[fmt], method=o.get("tables", "lsq"),
                      extrapolation=o.get("extrapolation", "hold"), volume=o.get("volume"),
                      without_squareness=without, squareness_left=square == "none",
                      zero_at=zero)
