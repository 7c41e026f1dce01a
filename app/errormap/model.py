"""First-order rigid-body error model with smooth ISO 230-1 components (DESIGN.md "Error model").

    Δp = Σ_tool [δ_k + ε_k × r_k] − Σ_work [δ_k + ε_k × r_k] + squareness + frame

δ_k = (EXk, EYk, EZk) mm and ε_k = (EAk, EBk, ECk) rad of axis k at its own position; r_k the
lever arm from carriage k's reference point to the reflector: for the tool chain the positions
of the axes after k plus the tool offset t; for the work chain (carriages that move the part by
−q) the tool-chain positions + t + the work axes up to and including k. Squareness (X primary,
Y secondary): Δx = −EC0Y·y + EB0Z·z, Δy = −EA0Z·z. Frame: the rigid motion t0 + ω0 × (p + t)
between the measurement frame and the machine frame, estimated with the components; it acts on
the reflector, at its nominal position p + t, not on the commanded position p.

Every component is a sum of Legendre polynomials P_k of u = (2 q − lo − hi) / (hi − lo) over the
axis' travel, shifted to be zero at the reference position: f(q) = Σ_k c_k (P_k(u) − P_k(u_ref)).
Straightness components (EYX, EZX, EXY, EZY, EXZ, EYZ) start at k = 2: P_k (k ≥ 2) is orthogonal
to P_1 over the travel, so they have no slope of their least-squares line; the slopes are
squareness and frame rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

from .memo import ArrayMemo, array_key

AXES = ("X", "Y", "Z")
TRANSLATION = ("EX", "EY", "EZ")
ROTATION = ("EA", "EB", "EC")
COMPONENTS = tuple(f"{e}{k}" for k in AXES for e in (*TRANSLATION, *ROTATION))
SQUARENESS = ("EC0Y", "EB0Z", "EA0Z")
FRAME = ("TX0", "TY0", "TZ0", "RX0", "RY0", "RZ0")


def is_straightness(name: str) -> bool:
    """EYX, EZX, EXY, EZY, EXZ, EYZ: translation across the moving axis."""
    return name[:2] in TRANSLATION and name[1] != name[2]


def is_rotation(name: str) -> bool:
    return name[:2] in ROTATION


@dataclass(frozen=True)
class Parameter:
    """One unknown: a Legendre coefficient of a component, a squareness or a frame term."""

    name: str  # component (EXX…), squareness (EC0Y…) or frame (TX0…)
    order: int  # Legendre order for components, 0 otherwise

    @property
    def label(self) -> str:
        return f"{self.name}[P{self.order}]" if self.order else self.name


@dataclass(frozen=True)
class Kinematics:
    """Chains and travel of a three-axis machine.

    Attributes
    ----------
    tool_chain, work_chain : tuple of str
        Axes from the base to the tool and to the workpiece.
    travel : dict of str to (float, float)
        "X", "Y", "Z" -> (min, max), mm.
    reference : (float, float, float)
        Axis positions where every component is zero, mm.
    basis : {"legendre", "bspline"}
        Component functions: Legendre polynomials (orders 1..degree) or cubic B-splines on
        ``spans`` uniform spans of the travel (a function's index as its order).
    spans : int
    """

    tool_chain: tuple[str, ...]
    work_chain: tuple[str, ...]
    travel: dict[str, tuple[float, float]]
    reference: tuple[float, float, float]
    basis: str = "legendre"  # or "bspline": cubic B-splines on uniform spans of the travel
    spans: int = 4  # B-spline spans over the travel (bspline only)

    def __post_init__(self) -> None:
        if sorted(self.tool_chain + self.work_chain) != sorted(AXES):
            raise ValueError(f"chains {self.tool_chain} + {self.work_chain} must hold X, Y, Z "
                             "exactly once")

    def normalized(self, axis: str, q: np.ndarray) -> np.ndarray:
        lo, hi = self.travel[axis]
        return (2.0 * np.asarray(q, float) - lo - hi) / (hi - lo)

    def lever_arms(self, p: np.ndarray, t: np.ndarray) -> dict[str, np.ndarray]:
        """r_k for every axis, (n, 3) mm (module docstring)."""
        along = {a: np.where(np.arange(3) == AXES.index(a), p, 0.0) for a in AXES}
        arms = {}
        for i, axis in enumerate(self.tool_chain):
            arms[axis] = t + sum((along[a] for a in self.tool_chain[i + 1:]), np.zeros_like(p))
        tool_point = t + sum((along[a] for a in self.tool_chain), np.zeros_like(p))
        for i, axis in enumerate(self.work_chain):
            arms[axis] = tool_point + sum((along[a] for a in self.work_chain[: i + 1]),
                                          np.zeros_like(p))
        return arms

    def sign(self, axis: str) -> float:
        return 1.0 if axis in self.tool_chain else -1.0


def _bspline(kin: Kinematics, index: int, u: np.ndarray) -> np.ndarray:
    """Cubic B-spline number ``index`` on uniform spans of u in [-1, 1]."""
    from scipy.interpolate import BSpline

    inner = np.linspace(-1.0, 1.0, kin.spans + 1)
    knots = np.concatenate([[-1.0] * 3, inner, [1.0] * 3])
    coef = np.zeros(len(knots) - 4)
    coef[index] = 1.0
    return BSpline(knots, coef, 3, extrapolate=True)(np.clip(u, -1.0, 1.0))


def basis(kin: Kinematics, name: str, order: int, q: np.ndarray) -> np.ndarray:
    """Basis function ``order`` of component ``name`` at its own axis positions q, zero at the
    reference position; for straightness also without slope of its least-squares line."""
    axis = name[2]
    u = kin.normalized(axis, q)
    if kin.basis == "legendre":
        return _legendre(u, order) - _legendre_at_reference(kin, axis, order)
    u_ref = kin.normalized(axis, kin.reference[AXES.index(axis)])
    value, ref = _bspline(kin, order, u), _bspline(kin, order, np.array(u_ref))
    if is_straightness(name):  # remove the slope of its least-squares line over the travel
        grid = np.linspace(-1.0, 1.0, 401)
        slope = np.polyfit(grid, _bspline(kin, order, grid), 1)[0]
        value, ref = value - slope * u, ref - slope * u_ref
    return value - ref


def _legendre(u: np.ndarray, order: int) -> np.ndarray:
    """The Legendre polynomial P_order at u (numpy's ``legval``, Clenshaw)."""
    c = np.zeros(order + 1)
    c[order] = 1.0
    return legendre.legval(u, c)


_AT_REFERENCE: dict[tuple[float, float, float, int], np.float64] = {}
"""P_order at the normalized reference coordinate of an axis, by (lo, hi, reference, order):
the same number every call (:func:`basis` asks for it once per basis function and call, tens
of thousands of times in a Monte Carlo study)."""


def _legendre_at_reference(kin: Kinematics, axis: str, order: int) -> np.float64:
    lo, hi = kin.travel[axis]
    ref = kin.reference[AXES.index(axis)]
    key = (float(lo), float(hi), float(ref), order)
    value = _AT_REFERENCE.get(key)
    if value is None:
        value = _AT_REFERENCE[key] = _legendre(kin.normalized(axis, ref), order)
    return value


def parameters(degree: int, frame: bool = True, kin: Kinematics | None = None
               ) -> list[Parameter]:
    """All unknowns: Legendre orders up to ``degree``, or the B-splines of ``kin``.

    Cubic B-splines sum to one and reproduce straight lines, so after the reference (and, for
    straightness, the slope) is removed the first one (two) depend on the others: they are
    left out.
    """
    out = []
    bspline = kin is not None and kin.basis == "bspline"
    for name in COMPONENTS:
        first = 2 if is_straightness(name) else 1
        if bspline:
            out += [Parameter(name, k) for k in range(first, kin.spans + 3)]
        else:
            out += [Parameter(name, k) for k in range(first, degree + 1)]
    out += [Parameter(s, 0) for s in SQUARENESS]
    if frame:
        out += [Parameter(f, 0) for f in FRAME]
    return out


def _shared_basis(kin: Kinematics, par: Parameter, p: np.ndarray,
                  bases: dict[tuple[str, int, bool], np.ndarray]) -> np.ndarray:
    """The basis function of ``par`` at p (n, 3), from ``bases`` when another parameter of
    the same axis and order has it: the components of one axis share them, the straightness
    B-splines aside, which lose their slope ((axis, order, own slope) -> f; (axis, -1, False)
    holds the axis's normalized coordinate of the Legendre basis)."""
    axis = par.name[2]
    key = (axis, par.order, kin.basis != "legendre" and is_straightness(par.name))
    f = bases.get(key)
    if f is None:
        if kin.basis == "legendre":  # basis(), with the axis's normalized u computed once
            u = bases.get((axis, -1, False))
            if u is None:
                u = bases[(axis, -1, False)] = kin.normalized(axis, p[:, AXES.index(axis)])
            f = bases[key] = _legendre(u, par.order) - _legendre_at_reference(kin, axis,
                                                                               par.order)
        else:
            f = bases[key] = basis(kin, par.name, par.order, p[:, AXES.index(axis)])
    return f


def _unit_cross(k: int, r: np.ndarray) -> np.ndarray:
    """The unit vector of axis k crossed with each row of r (n, 3): ``np.cross(unit, r)``,
    the same operations (a1·r2 − a2·r1, …, so the same bits, signed zeros included) without
    its generic broadcasting, which cost more than the products on the refinement's 1372
    positions."""
    a = [0.0, 0.0, 0.0]
    a[k] = 1.0
    r0, r1, r2 = r[:, 0], r[:, 1], r[:, 2]
    out = np.empty(r.shape)
    out[:, 0] = a[1] * r2 - a[2] * r1
    out[:, 1] = a[2] * r0 - a[0] * r2
    out[:, 2] = a[0] * r1 - a[1] * r0
    return out


def design(kin: Kinematics, params: list[Parameter], p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """d Δp / d parameter at commanded positions p (n, 3) with tool offsets t (n, 3).

    A component's column is sign · f(q) · direction: the unit vector of a translation, or
    unit × r_k for a rotation. Each basis function f (one per axis and order: the components
    of one axis share them, the straightness B-splines aside, which lose their slope) and each
    direction unit × r_k is evaluated once per call, not once per parameter (the same numbers:
    half the time of the design matrices the volumetric figures and the tables evaluate).

    Returns
    -------
    ndarray, shape (n, 3, P)
    """
    arms = kin.lever_arms(p, t)
    # filled parameter by parameter as (P, n, 3), each column one contiguous block, then laid
    # out as (n, 3, P): the same numbers as writing the columns of (n, 3, P) in place (a
    # stride of P values per element), in half the time
    At = np.zeros((len(params), len(p), 3))
    bases: dict[tuple[str, int, bool], np.ndarray] = {}  # (axis, order, own slope) -> f
    turns: dict[tuple[int, str], np.ndarray] = {}  # (rotation, axis) -> unit × r_k
    for j, par in enumerate(params):
        if par.name in COMPONENTS:
            axis = par.name[2]
            f = _shared_basis(kin, par, p, bases)
            if par.name[:2] in TRANSLATION:
                unit = np.zeros(3)
                unit[TRANSLATION.index(par.name[:2])] = 1.0
                np.multiply(kin.sign(axis) * f[:, None], unit, out=At[j])
            else:
                k = ROTATION.index(par.name[:2])
                turn = turns.get((k, axis))
                if turn is None:
                    turn = turns[(k, axis)] = _unit_cross(k, arms[axis])
                np.multiply(kin.sign(axis) * f[:, None], turn, out=At[j])
        elif par.name == "EC0Y":
            At[j, :, 0] = -p[:, 1]
        elif par.name == "EB0Z":
            At[j, :, 0] = p[:, 2]
        elif par.name == "EA0Z":
            At[j, :, 1] = -p[:, 2]
        elif par.name in FRAME[:3]:
            At[j, :, FRAME.index(par.name)] = 1.0
        else:  # small rotation of the frame, acting on the reflector: omega x (p + t)
            At[j] = _unit_cross(FRAME.index(par.name) - 3, p + t)
    return np.ascontiguousarray(At.transpose(1, 2, 0))


def evaluate(kin: Kinematics, params: list[Parameter], coef: np.ndarray, p: np.ndarray,
             t: np.ndarray) -> np.ndarray:
    """The modelled error A(p) θ at commanded positions p (n, 3) with tool offsets t (n, 3),
    mm, without the design matrix A: per axis δ_k + ε_k × r_k from the components' values
    (Σ_order c · f(q)), plus squareness and frame.

    The same sum as ``design(kin, params, p, t) @ coef`` in another order, so equal to it to
    rounding (~1e-16 of |Δp|; tests/test_memo.py holds 1e-12), at a tenth of the time on the
    refinement's 1372 positions of the volumetric max (:mod:`.volumetric`). For the Legendre
    basis each axis's six components at once (:func:`_legendre_axis`).

    Returns
    -------
    ndarray, shape (n, 3)
    """
    coef = np.asarray(coef, float)
    out = np.zeros((len(p), 3))
    omega = _squareness_and_frame(params, coef, p, out)
    if kin.basis == "legendre":
        terms: dict[str, list[tuple[int, int, float]]] = {}  # axis -> (order, slot, c)
        for c, par in zip(coef, params, strict=True):
            if par.name in COMPONENTS:
                terms.setdefault(par.name[2], []).append((par.order, _SLOT[par.name[:2]], c))
        for axis in AXES:
            if axis in terms:
                _legendre_axis(kin, axis, terms[axis], p, t, out)
    else:
        _spline_components(kin, params, coef, p, t, out)
    if omega.any():
        out += np.cross(omega, p + t)
    return out


_SLOT = {e: i for i, e in enumerate((*TRANSLATION, *ROTATION))}
"""A component's column in :func:`_legendre_axis`'s (n, 6) values: δ_x, δ_y, δ_z, ε_x, ε_y, ε_z."""


def _squareness_and_frame(params: list[Parameter], coef: np.ndarray, p: np.ndarray,
                          out: np.ndarray) -> np.ndarray:
    """Squareness and frame translation added to ``out`` (n, 3) mm; the frame rotation ω
    (3,) rad returned (it acts on p + t, added last)."""
    omega = np.zeros(3)
    for c, par in zip(coef, params, strict=True):
        if par.name in COMPONENTS:
            continue
        if par.name == "EC0Y":
            out[:, 0] -= c * p[:, 1]
        elif par.name == "EB0Z":
            out[:, 0] += c * p[:, 2]
        elif par.name == "EA0Z":
            out[:, 1] -= c * p[:, 2]
        elif par.name in FRAME[:3]:
            out[:, FRAME.index(par.name)] += c
        else:
            omega[FRAME.index(par.name) - 3] += c
    return omega


def _legendre_axis(kin: Kinematics, axis: str, terms: list[tuple[int, int, float]],
                   p: np.ndarray, t: np.ndarray, out: np.ndarray) -> None:
    """Axis ``axis``'s sign · (δ_k + ε_k × r_k) added to ``out`` (n, 3) mm, its components
    given as ``terms`` (order, :data:`_SLOT`, coefficient).

    F = (V − V_ref) C: V the Legendre-Vandermonde matrix of the axis's normalized positions
    (:func:`_legendre_rows`: P_0..P_top by their three-term recurrence), V_ref its row at the
    reference, C (top + 1, 6) the coefficients by order and component: the six component
    values at every position in one product, then ε_k × r_k written out (as
    :func:`_unit_cross`). The same sums as adding c · (P_k(u) − P_k(u_ref)) parameter by
    parameter, equal to rounding (bench/evaluate_vectorized.py)."""
    k = AXES.index(axis)
    top = max(order for order, _, _ in terms)
    C = np.zeros((top + 1, 6))
    for order, slot, c in terms:
        C[order, slot] += c
    C[0] = 0.0  # P_0 − P_0(u_ref) = 0: no component has an order 0 (parameters())
    V = _legendre_rows(kin.normalized(axis, p[:, k]), top)
    V -= _legendre_rows(kin.normalized(axis, np.array([kin.reference[k]])), top)[:, :1]
    F = V.T @ C
    turn = np.array(F[:, :3])  # δ_k, then + ε_k × r_k
    if C[:, 3:].any():
        # r_k (Kinematics.lever_arms): t plus the tool chain's axes after k, or, for the work
        # chain, t plus the whole tool chain and the work chain's axes up to k
        if axis in kin.tool_chain:
            chain = kin.tool_chain[kin.tool_chain.index(axis) + 1:]
        else:
            chain = kin.tool_chain + kin.work_chain[: kin.work_chain.index(axis) + 1]
        r = np.array(np.broadcast_to(t, p.shape), float)
        for a in chain:
            r[:, AXES.index(a)] += p[:, AXES.index(a)]
        e = F[:, 3:]
        turn[:, 0] += e[:, 1] * r[:, 2] - e[:, 2] * r[:, 1]
        turn[:, 1] += e[:, 2] * r[:, 0] - e[:, 0] * r[:, 2]
        turn[:, 2] += e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0]
    if kin.sign(axis) > 0:
        out += turn
    else:
        out -= turn


def _legendre_rows(u: np.ndarray, top: int) -> np.ndarray:
    """P_0..P_top at u (n,) as rows (top + 1, n): numpy's ``legvander(u, top).T``, by the same
    recurrence in the same order (so the same bits), P_k = (P_{k−1} u (2k − 1) − P_{k−2}
    (k − 1)) / k, without its argument handling (a third of :func:`evaluate`'s time)."""
    V = np.empty((top + 1, len(u)))
    V[0] = 1.0
    if top > 0:
        V[1] = u
    for i in range(2, top + 1):
        V[i] = (V[i - 1] * u * (2 * i - 1) - V[i - 2] * (i - 1)) / i
    return V


def _spline_components(kin: Kinematics, params: list[Parameter], coef: np.ndarray,
                       p: np.ndarray, t: np.ndarray, out: np.ndarray) -> None:
    """The components' sign · (δ_k + ε_k × r_k) added to ``out`` (n, 3) mm, parameter by
    parameter (each basis function once per call, :func:`_shared_basis`): the B-spline
    basis."""
    values: dict[str, np.ndarray] = {}  # component -> Σ_order c f(q)
    bases: dict[tuple[str, int, bool], np.ndarray] = {}
    for c, par in zip(coef, params, strict=True):
        if par.name in COMPONENTS:
            f = _shared_basis(kin, par, p, bases)
            v = values.get(par.name)
            values[par.name] = c * f if v is None else v + c * f
    arms = kin.lever_arms(p, t) if any(k[:2] in ROTATION for k in values) else {}
    for axis in AXES:
        s = kin.sign(axis)
        for i, e in enumerate(TRANSLATION):  # δ_k
            v = values.get(f"{e}{axis}")
            if v is not None:
                out[:, i] += s * v
        a, b, c = (values.get(f"{e}{axis}") for e in ROTATION)  # ε_k × r_k
        if a is None and b is None and c is None:
            continue
        r = arms[axis]
        if a is not None:  # (a, 0, 0) × r = (0, −a r_z, a r_y)
            out[:, 1] -= s * a * r[:, 2]
            out[:, 2] += s * a * r[:, 1]
        if b is not None:  # (0, b, 0) × r = (b r_z, 0, −b r_x)
            out[:, 0] += s * b * r[:, 2]
            out[:, 2] -= s * b * r[:, 0]
        if c is not None:  # (0, 0, c) × r = (−c r_y, c r_x, 0)
            out[:, 0] -= s * c * r[:, 1]
            out[:, 1] += s * c * r[:, 0]


def shared_design(kin: Kinematics, params: list[Parameter], p: np.ndarray, t: np.ndarray
                  ) -> np.ndarray:
    """:func:`design`, kept by content (kinematics, parameters, p, t) for the next call with
    equal inputs: read-only, the same numbers.

    For positions that do not depend on a map's coefficients (the node grid and quadrature
    points of the volumetric figures): two maps of one machine, or the maps of a Monte Carlo
    study, share the matrices of the same grid."""
    p, t = np.asarray(p, float), np.asarray(t, float)
    key = (repr((kin.tool_chain, kin.work_chain, sorted(kin.travel.items()), kin.reference,
                 kin.basis, kin.spans, [(q.name, q.order) for q in params])),
           array_key(p, t))
    return _DESIGNS.get(key, lambda: design(kin, params, p, t))


_DESIGNS = ArrayMemo()
"""The design matrices :func:`shared_design` keeps in this process."""
