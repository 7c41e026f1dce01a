"""The error model (app/errormap/model.py) against an independent forward model and hand values.

Truth:

- the simulated machine ``drivers.sim.machine_model.ErrorModel`` (its own lever arms, cross
  product and squareness, DESIGN.md "Error model"): a Legendre parameter c of component k is
  the polynomial c (P_k(u(q)) − P_k(u(q_ref))) in w = q − q_ref, u = (2 q − lo − hi) / (hi − lo),
  written out with numpy's ``Legendre.convert`` to a power series (not ``legval``), which the
  simulator evaluates;
- P1..P4 written out by hand (P2 = (3u² − 1)/2, P3 = (5u³ − 3u)/2, P4 = (35u⁴ − 30u² + 3)/8);
- the cubic B-splines of the ``bspline`` basis by the Cox–de Boor recursion written here, the
  slope of a straightness B-spline's least-squares line over the model's 401 uniform samples
  of u in [−1, 1] as Σ u B(u) / Σ u² (within 3 % of the continuous line's, 3/2 ∫ u B du);
- the lever arms of DESIGN.md's two examples (bridge CMM, machine tool) by hand; the frame
  term t0 + ω0 × (p + t) by hand.

Fast (well under a second a test) so that mutation testing runs it for every mutant of the
module (docs/testing.md).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from numpy.polynomial import Legendre, Polynomial, legendre
from scipy.integrate import quad
from scipy.special import eval_legendre

from app.errormap import model
from app.errormap.model import (
    COMPONENTS,
    FRAME,
    SQUARENESS,
    Kinematics,
    Parameter,
    basis,
    design,
    evaluate,
    is_rotation,
    is_straightness,
    parameters,
    shared_design,
)
from drivers.sim.machine_model import ErrorModel

TRAVEL = {"X": (0.0, 800.0), "Y": (-100.0, 500.0), "Z": (-500.0, 0.0)}
REF = (200.0, 50.0, -100.0)  # inside the travel, at no end: u_ref = −0.5, −0.5, 0.6
CHAINS = {"machine tool": (("Z",), ("Y", "X")), "bridge CMM": (("Y", "X", "Z"), ()),
          "mixed": (("X", "Z"), ("Y",))}
OFFSETS = [np.array([0.0, 0.0, 0.0]), np.array([30.0, -40.0, 150.0])]


def kin_of(chain: str, basis_: str = "legendre", spans: int = 4) -> Kinematics:
    tool, work = CHAINS[chain]
    return Kinematics(tool, work, TRAVEL, REF, basis_, spans)


def points(n: int = 9, seed: int = 3) -> np.ndarray:
    """Positions inside the travel and two outside it (the Legendre model extrapolates)."""
    rng = np.random.default_rng(seed)
    lo = np.array([TRAVEL[a][0] for a in "XYZ"])
    hi = np.array([TRAVEL[a][1] for a in "XYZ"])
    p = lo + (hi - lo) * rng.random((n, 3))
    return np.vstack([p, lo - 60.0, hi + 45.0])


def legendre_in_w(name: str, order: int) -> tuple[float, ...]:
    """(c1, c2, …) of P_order(u(q)) − P_order(u(q_ref)) as a power series in w = q − q_ref."""
    axis = "XYZ".index(name[2])
    lo, hi = TRAVEL[name[2]]
    u_ref = (2 * REF[axis] - lo - hi) / (hi - lo)
    p_of_u = Legendre.basis(order).convert(kind=Polynomial)
    series = p_of_u(Polynomial([u_ref, 2.0 / (hi - lo)])).coef  # u = u_ref + 2 w / (hi − lo)
    assert series[0] == pytest.approx(p_of_u(u_ref), abs=1e-12)
    return tuple(series[1:])


def simulated(chain: str, components=None, squareness=None) -> ErrorModel:
    tool, work = CHAINS[chain]
    return ErrorModel(tool, work, components or {}, squareness or {}, REF)


def each_offset(p: np.ndarray):
    for t in OFFSETS:
        yield t, np.broadcast_to(t, p.shape).copy()


# ------------------------------------------------------------------ names, parameters


def test_names_and_kinds():
    assert COMPONENTS[:6] == ("EXX", "EYX", "EZX", "EAX", "EBX", "ECX")
    assert len(COMPONENTS) == 18 and COMPONENTS[-1] == "ECZ"
    assert [n for n in COMPONENTS if is_straightness(n)] == ["EYX", "EZX", "EXY", "EZY", "EXZ",
                                                             "EYZ"]
    assert [n for n in COMPONENTS if is_rotation(n)] == [
        "EAX", "EBX", "ECX", "EAY", "EBY", "ECY", "EAZ", "EBZ", "ECZ"]
    assert Parameter("EXX", 2).label == "EXX[P2]"
    assert Parameter("EC0Y", 0).label == "EC0Y"
    assert Parameter("TX0", 0).label == "TX0"


def test_parameters_legendre_counted_by_hand():
    out = parameters(4)
    # 12 components × P1..P4 + 6 straightness × P2..P4 + 3 squareness + 6 frame
    assert len(out) == 12 * 4 + 6 * 3 + 3 + 6
    assert out[:5] == [Parameter("EXX", k) for k in (1, 2, 3, 4)] + [Parameter("EYX", 2)]
    assert out[-9:] == [Parameter(s, 0) for s in (*SQUARENESS, *FRAME)]
    assert parameters(4, frame=False) == out[:-6]
    assert len(parameters(2, frame=False)) == 12 * 2 + 6 + 3
    # a Legendre kinematics is the same as none
    assert parameters(3, kin=kin_of("bridge CMM")) == parameters(3)


def test_parameters_bspline_counted_by_hand():
    kin = kin_of("bridge CMM", "bspline", spans=5)  # 5 + 3 = 8 functions, 0..7
    out = parameters(99, kin=kin)  # the degree does not count
    exx = [p.order for p in out if p.name == "EXX"]
    eyx = [p.order for p in out if p.name == "EYX"]
    assert exx == list(range(1, 8)) and eyx == list(range(2, 8))
    assert len(out) == 12 * 7 + 6 * 6 + 3 + 6
    assert len(parameters(99, frame=False, kin=kin)) == 12 * 7 + 6 * 6 + 3


# ------------------------------------------------------------------ kinematics


def test_chains_must_hold_each_axis_once():
    for tool, work in ((("X", "Y"), ()), (("X", "Y", "Z"), ("X",)), (("X", "Y", "Y"), ())):
        with pytest.raises(ValueError, match="must hold X, Y, Z exactly once"):
            Kinematics(tool, work, TRAVEL, REF)
    Kinematics(("Z",), ("X", "Y"), TRAVEL, REF)  # any order of the work chain


def test_normalized_by_hand():
    kin = kin_of("bridge CMM")
    assert kin.normalized("X", np.array([0.0, 200.0, 400.0, 800.0, 1000.0])).tolist() == [
        -1.0, -0.5, 0.0, 1.0, 1.5]
    assert kin.normalized("Y", 200.0) == pytest.approx(0.0)
    assert kin.normalized("Z", -500.0) == -1.0 and kin.normalized("Z", -100.0) == pytest.approx(
        0.6)
    assert kin.normalized("X", [200]).dtype == float


def test_lever_arms_of_design_examples():
    p = np.array([[100.0, 200.0, -300.0], [700.0, -50.0, -20.0]])
    t = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, 60.0]])
    x, y, z = (p[:, i] for i in range(3))
    zero = np.zeros(2)
    # bridge CMM (tool chain Y, X, Z): r_Y = (x, 0, z) + t, r_X = (0, 0, z) + t, r_Z = t
    arms = kin_of("bridge CMM").lever_arms(p, t)
    assert np.array_equal(arms["Y"], np.c_[x, zero, z] + t)
    assert np.array_equal(arms["X"], np.c_[zero, zero, z] + t)
    assert np.array_equal(arms["Z"], t)
    # machine tool (work chain Y, X; tool chain Z): r_Z = t, r_Y = (0, y, z) + t, r_X = p + t
    arms = kin_of("machine tool").lever_arms(p, t)
    assert np.array_equal(arms["Z"], t)
    assert np.array_equal(arms["Y"], np.c_[zero, y, z] + t)
    assert np.array_equal(arms["X"], p + t)
    # tool chain X, Z; work chain Y: r_X = (0, 0, z) + t, r_Z = t, r_Y = p + t
    arms = kin_of("mixed").lever_arms(p, t)
    assert np.array_equal(arms["X"], np.c_[zero, zero, z] + t)
    assert np.array_equal(arms["Z"], t)
    assert np.array_equal(arms["Y"], p + t)
    kin = kin_of("mixed")
    assert (kin.sign("X"), kin.sign("Y"), kin.sign("Z")) == (1.0, -1.0, 1.0)


def test_unit_cross_is_the_cross_product():
    r = np.random.default_rng(1).normal(size=(5, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        assert np.array_equal(model._unit_cross(k, r), np.cross(e, r))


# ------------------------------------------------------------------ the basis functions


def test_legendre_basis_by_hand():
    kin = kin_of("bridge CMM")
    q = np.array([0.0, 200.0, 333.0, 800.0, 900.0])
    u = (2 * q - 800.0) / 800.0
    hand = {1: lambda u: u, 2: lambda u: (3 * u**2 - 1) / 2, 3: lambda u: (5 * u**3 - 3 * u) / 2,
            4: lambda u: (35 * u**4 - 30 * u**2 + 3) / 8}
    for order, P in hand.items():
        for name in ("EXX", "EYX", "EAX"):  # straightness is the same polynomial in Legendre
            got = basis(kin, name, order, q)
            assert got == pytest.approx(P(u) - P(-0.5), abs=1e-14), (name, order)
            assert got[1] == 0.0  # zero at the reference position
    # Z: u_ref = (2·(−100) + 500) / 500 = 0.6
    qz = np.array([-500.0, -250.0, 0.0])
    uz = (2 * qz + 500.0) / 500.0
    assert basis(kin, "EZZ", 2, qz) == pytest.approx(hand[2](uz) - hand[2](0.6), abs=1e-14)


def cox_de_boor(knots: np.ndarray, i: int, k: int, u: float) -> float:
    """B_{i,k}(u) by the recursion (degree k), right end included."""
    if k == 0:
        if knots[i] <= u < knots[i + 1]:
            return 1.0
        last = np.flatnonzero(knots < knots[-1]).max()  # the last non-empty span
        return 1.0 if (u == knots[-1] and i == last) else 0.0
    out = 0.0
    if knots[i + k] > knots[i]:
        out += (u - knots[i]) / (knots[i + k] - knots[i]) * cox_de_boor(knots, i, k - 1, u)
    if knots[i + k + 1] > knots[i + 1]:
        out += ((knots[i + k + 1] - u) / (knots[i + k + 1] - knots[i + 1])
                * cox_de_boor(knots, i + 1, k - 1, u))
    return out


def spline(spans: int, i: int, u: float) -> float:
    """Cubic B-spline i on ``spans`` uniform spans of [−1, 1], clamped, u clipped to [−1, 1]."""
    knots = np.r_[[-1.0] * 3, np.linspace(-1.0, 1.0, spans + 1), [1.0] * 3]
    return cox_de_boor(knots, i, 3, float(np.clip(u, -1.0, 1.0)))


@functools.cache
def spline_slope(spans: int, i: int) -> float:
    """Slope of the least-squares line of B_i over the 401 uniform samples of u in [−1, 1]
    that the model fits (their mean is 0: Σ u B_i(u) / Σ u²); 1/400 of it from the slope of
    the continuous line, 3/2 ∫ u B_i du."""
    u = np.linspace(-1.0, 1.0, 401)
    b = np.array([spline(spans, i, v) for v in u])
    slope = float(u @ b / (u @ u))
    continuous = 1.5 * quad(lambda v: v * spline(spans, i, v), -1.0, 1.0, limit=200,
                            points=list(np.linspace(-1, 1, spans + 1)))[0]
    assert slope == pytest.approx(continuous, rel=0.03, abs=1e-12)
    return slope


@pytest.mark.parametrize("spans", [3, 4])
def test_bspline_basis_against_cox_de_boor(spans):
    kin = kin_of("bridge CMM", "bspline", spans)
    q = np.array([-100.0, 0.0, 150.0, 200.0, 470.0, 800.0, 950.0])  # X: u −1.25 … 1.375
    u = (2 * q - 800.0) / 800.0
    assert sum(spline(spans, i, 0.3) for i in range(spans + 3)) == pytest.approx(1.0)
    for i in range(spans + 3):
        want = np.array([spline(spans, i, v) - spline(spans, i, -0.5) for v in u])
        assert basis(kin, "EXX", i, q) == pytest.approx(want, abs=1e-12), i
        assert basis(kin, "ECX", i, q) == pytest.approx(want, abs=1e-12), i
        # straightness: less the slope of its least-squares line, still zero at the reference
        slope = spline_slope(spans, i)
        straight = want - slope * (u + 0.5)
        got = basis(kin, "EYX", i, q)
        assert got == pytest.approx(straight, abs=1e-12), i
        assert got[3] == pytest.approx(0.0, abs=1e-15)
        # and the line fitted to it over those samples of the travel has no slope
        grid = np.linspace(0.0, 800.0, 401)
        assert abs(np.polyfit(grid, basis(kin, "EZX", i, grid), 1)[0]) < 1e-12
    assert any(abs(spline_slope(spans, i)) > 0.1 for i in range(spans + 3))


# ------------------------------------------------------------------ design and evaluate


@pytest.mark.parametrize("chain", list(CHAINS))
def test_every_component_column_is_the_simulated_machine(chain):
    """Column of EXX[Pk] … ECZ[Pk] (k = 1..3) = the simulator with that component alone, a
    polynomial equal to c (P_k(u) − P_k(u_ref)); evaluate likewise, one parameter at a time."""
    kin, p = kin_of(chain), points()
    params = [Parameter(n, k) for n in COMPONENTS for k in (1, 2, 3)]
    c = 1e-3
    for t, tt in each_offset(p):
        A = design(kin, params, p, tt)
        assert A.shape == (len(p), 3, len(params))
        for j, par in enumerate(params):
            coef = tuple(c * v for v in legendre_in_w(par.name, par.order))
            truth = simulated(chain, {par.name: coef}).error(p, t)
            assert np.abs(truth).max() > 1e-6 or not t.any(), par.label
            assert c * A[:, :, j] == pytest.approx(truth, abs=1e-12), (chain, par.label)
            alone = evaluate(kin, [par], np.array([c]), p, tt)
            assert alone == pytest.approx(truth, abs=1e-12), (chain, par.label)


@pytest.mark.parametrize("chain", list(CHAINS))
def test_squareness_and_frame_columns_by_hand(chain):
    kin, p = kin_of(chain), points()
    params = [Parameter(n, 0) for n in (*SQUARENESS, *FRAME)]
    for t, tt in each_offset(p):
        A = design(kin, params, p, tt)
        for j, name in enumerate(SQUARENESS):
            truth = simulated(chain, squareness={name: 1.0}).error(p, t)
            assert np.array_equal(A[:, :, j], truth + 0.0), name
            assert evaluate(kin, [params[j]], np.array([2.0]), p, tt) == pytest.approx(2 * truth)
        r = p + t
        for j, name in enumerate(FRAME):
            e = np.zeros(3)
            e[j % 3] = 1.0
            want = np.broadcast_to(e, p.shape) if j < 3 else np.cross(e, r)
            assert np.array_equal(A[:, :, 3 + j], want), name
            got = evaluate(kin, [params[3 + j]], np.array([0.5]), p, tt)
            assert got == pytest.approx(0.5 * want, abs=1e-12), name


@pytest.mark.parametrize("chain", list(CHAINS))
def test_a_whole_machine_is_the_simulated_machine(chain):
    """All components at P1..P3, the squareness and the frame at once: design @ θ and
    evaluate = the simulator's Δp + t0 + ω0 × (p + t)."""
    kin, p = kin_of(chain), points()
    params = parameters(3, kin=kin)
    rng = np.random.default_rng(7)
    theta = rng.normal(size=len(params)) * 1e-3
    comps: dict[str, np.ndarray] = {}
    square, frame = {}, {}
    for c, par in zip(theta, params, strict=True):
        if par.name in COMPONENTS:
            series = np.zeros(3)
            series[: par.order] = legendre_in_w(par.name, par.order)
            comps[par.name] = comps.get(par.name, 0.0) + c * series
        elif par.name in SQUARENESS:
            square[par.name] = c
        else:
            frame[par.name] = c
    machine = simulated(chain, {k: tuple(v) for k, v in comps.items()}, square)
    t0 = np.array([frame["TX0"], frame["TY0"], frame["TZ0"]])
    w0 = np.array([frame["RX0"], frame["RY0"], frame["RZ0"]])
    for t, tt in each_offset(p):
        truth = machine.error(p, t) + t0 + np.cross(w0, p + t)
        assert design(kin, params, p, tt) @ theta == pytest.approx(truth, abs=1e-12)
        assert evaluate(kin, params, theta, p, tt) == pytest.approx(truth, abs=1e-12)
    # without the frame, a reflector offset per point
    tt = np.array(OFFSETS)[np.arange(len(p)) % 2]
    keep = [j for j, q in enumerate(params) if q.name not in FRAME]
    truth = np.vstack([machine.error(p[i: i + 1], tt[i]) for i in range(len(p))])
    sub = [params[j] for j in keep]
    assert design(kin, sub, p, tt) @ theta[keep] == pytest.approx(truth, abs=1e-12)
    assert evaluate(kin, sub, theta[keep], p, tt) == pytest.approx(truth, abs=1e-12)


@pytest.mark.parametrize("chain", ["machine tool", "bridge CMM"])
def test_bspline_columns_are_the_splines_along_the_simulated_directions(chain):
    """A B-spline column = f(q) × the direction of that component (the simulator's Δp of the
    component w = q − q_ref, divided by w); straightness and positioning of one axis in one
    list (they must not share a function: the straightness one has lost its slope)."""
    spans = 4
    kin, p = kin_of(chain, "bspline", spans), points(7)
    params = [Parameter(n, i) for i in (2, 5) for n in COMPONENTS]
    params = [*params[::-1], Parameter("EC0Y", 0), Parameter("RZ0", 0)]
    rng = np.random.default_rng(11)
    theta = rng.normal(size=len(params)) * 1e-3
    for t, tt in each_offset(p):
        A = design(kin, params, p, tt)
        for j, par in enumerate(params[:-2]):
            axis = "XYZ".index(par.name[2])
            lo, hi = TRAVEL[par.name[2]]
            u = (2 * p[:, axis] - lo - hi) / (hi - lo)
            u_ref = (2 * REF[axis] - lo - hi) / (hi - lo)
            f = np.array([spline(spans, par.order, v) - spline(spans, par.order, u_ref)
                          for v in u])
            if is_straightness(par.name):
                f = f - spline_slope(spans, par.order) * (u - u_ref)
            w = p[:, axis] - REF[axis]
            direction = simulated(chain, {par.name: (1.0,)}).error(p, t) / w[:, None]
            assert A[:, :, j] == pytest.approx(f[:, None] * direction, abs=1e-12), par.label
        assert evaluate(kin, params, theta, p, tt) == pytest.approx(A @ theta, abs=1e-15)


@pytest.mark.parametrize("basis_", ["legendre", "bspline"])
def test_evaluate_is_design_times_coefficients_for_any_subset(basis_):
    """Subsets that leave one or two of a carriage's rotations out (each branch of the ε × r
    sum alone), translations alone, rotations alone, the frame alone; for both bases (evaluate
    sums each in its own code: _legendre_axis, _spline_components)."""
    kin, p = kin_of("machine tool", basis_), points()
    tt = np.array(OFFSETS)[np.arange(len(p)) % 2]
    allp = parameters(2, kin=kin)
    rng = np.random.default_rng(5)
    for names in (["EAX"], ["EBY"], ["ECZ"], ["EAX", "EBX"], ["EBZ", "ECZ"], ["EAY", "ECY"],
                  ["EXX", "EYY", "EZX"], ["EAX", "EBY", "ECZ", "EXY"], ["RX0", "RY0"],
                  ["TZ0", "EC0Y"], [n for n in COMPONENTS if is_rotation(n)]):
        sub = [q for q in allp if q.name in names]
        theta = rng.normal(size=len(sub)) * 1e-3
        want = design(kin, sub, p, tt) @ theta
        assert np.abs(want).max() > 1e-7, names
        assert evaluate(kin, sub, theta, p, tt) == pytest.approx(want, abs=1e-13), names
    assert np.array_equal(evaluate(kin, [], np.zeros(0), p, tt), np.zeros(p.shape))
    with pytest.raises(ValueError):
        evaluate(kin, allp[:3], np.zeros(2), p, tt)  # one coefficient per parameter


def test_shared_design_is_design_and_keys_by_everything(monkeypatch):
    monkeypatch.delenv("VOLMAP_NO_MEMO", raising=False)
    model._DESIGNS.clear()
    p, t = points(5), np.zeros((7, 3))
    base = dict(tool_chain=("Z",), work_chain=("Y", "X"), travel=TRAVEL, reference=REF)
    variants = [Kinematics(**base), Kinematics(**{**base, "tool_chain": ("Y", "X", "Z"),
                                                  "work_chain": ()}),
                Kinematics(**{**base, "work_chain": ("X", "Y")}),
                Kinematics(**{**base, "travel": {**TRAVEL, "X": (0.0, 900.0)}}),
                Kinematics(**{**base, "reference": (0.0, 50.0, -100.0)}),
                Kinematics(**base, basis="bspline"), Kinematics(**base, basis="bspline", spans=3)]
    params = [Parameter("EXX", 2), Parameter("EAX", 2), Parameter("EYX", 2),
              Parameter("EAY", 1)]
    other = [Parameter("EXX", 3), Parameter("EAX", 2), Parameter("EYX", 2), Parameter("EAY", 1)]
    moved = [Parameter("EAX", 2), Parameter("EXX", 2), Parameter("EYX", 2), Parameter("EAY", 1)]
    seen = []
    for kin in variants:
        for ps in (params, other, moved):
            for q, tq in ((p, t), (p + 1.0, t), (p, t + 1.0)):
                got = shared_design(kin, ps, q, tq)
                assert np.array_equal(got, design(kin, ps, q, tq))
                assert np.array_equal(shared_design(kin, ps, q.tolist(), tq), got)
                seen.append(got)
    for i, a in enumerate(seen):  # every input made its own matrix
        assert not any(np.array_equal(a, b) for b in seen[:i])
    assert shared_design(variants[0], params, p, t) is shared_design(variants[0], params, p, t)
    model._DESIGNS.clear()


@pytest.mark.parametrize("basis_", ["legendre", "bspline"])
def test_each_basis_function_and_direction_is_evaluated_once_per_call(monkeypatch, basis_):
    """design's docstring: one basis function per axis and order (the straightness B-splines
    aside, which lose their slope) and one direction unit × r_k per rotation and axis, however
    many parameters share them (counted by wrapping model.basis and model._unit_cross); and
    evaluate's: the same for the B-splines, every Legendre order of an axis in one call
    (model._legendre_rows)."""
    kin, p = kin_of("machine tool", basis_, spans=2), points(4)
    tt = np.broadcast_to(OFFSETS[1], p.shape)
    params = parameters(3, kin=kin)
    want = design(kin, params, p, tt)
    calls = {"basis": [], "cross": 0}
    real_basis, real_cross, real_legendre = model.basis, model._unit_cross, model._legendre

    def counted_basis(kin_, name, order, q):
        calls["basis"].append((name[2], order, basis_ == "bspline" and is_straightness(name)))
        return real_basis(kin_, name, order, q)

    def counted_legendre(u, order):  # the Legendre basis at the positions (not the reference)
        if np.ndim(u) == 1:
            calls["basis"].append((float(u[0]), order, False))
        return real_legendre(u, order)

    def counted_cross(k, r):
        calls["cross"] += 1
        return real_cross(k, r)

    real_normalized = Kinematics.normalized
    normalized = []

    def counted_normalized(self, axis, q):
        normalized.append(axis)
        return real_normalized(self, axis, q)

    monkeypatch.setattr(model, "basis", counted_basis)
    monkeypatch.setattr(model, "_legendre", counted_legendre)
    monkeypatch.setattr(model, "_unit_cross", counted_cross)
    monkeypatch.setattr(Kinematics, "normalized", counted_normalized)
    assert np.array_equal(design(kin, params, p, tt), want)
    if basis_ == "legendre":  # each axis's u once (the values at the reference are kept)
        assert sorted(normalized) == ["X", "Y", "Z"]
    orders = 3 if basis_ == "legendre" else 4  # orders 1..3, or B-splines 1..4 of spans + 3
    straight = 2 if basis_ == "legendre" else 3  # straightness from order 2
    shared = 3 * orders + (3 * straight if basis_ == "bspline" else 0)
    assert len(calls["basis"]) == len(set(calls["basis"])) == shared
    assert calls["cross"] == 9 + 3  # EA, EB, EC of X, Y, Z; the frame's RX0, RY0, RZ0
    calls["basis"].clear()
    rows: list[tuple[int, int]] = []  # evaluate's Legendre basis: (positions, top order)
    real_rows = model._legendre_rows

    def counted_rows(u, top):
        rows.append((len(u), top))
        return real_rows(u, top)

    monkeypatch.setattr(model, "_legendre_rows", counted_rows)
    assert evaluate(kin, params, np.ones(len(params)), p, tt) == pytest.approx(
        want @ np.ones(len(params)), abs=1e-12)
    if basis_ == "legendre":  # every order of an axis at once: per axis one call at the
        # positions and one at the reference, and no basis function on its own
        assert calls["basis"] == [] and rows == [(len(p), orders), (1, orders)] * 3, rows
    else:
        assert len(calls["basis"]) == shared and rows == []


# ------------------------------------------------------------------ P_n and P_n(u_ref)

HAND_P = {0: lambda u: np.ones_like(u), 1: lambda u: u, 2: lambda u: (3 * u**2 - 1) / 2,
          3: lambda u: (5 * u**3 - 3 * u) / 2, 4: lambda u: (35 * u**4 - 30 * u**2 + 3) / 8}


def test_legendre_is_p0_to_p4_by_hand_and_scipys_beyond():
    """_legendre(u, n) = P_n(u): P0..P4 written out, P5..P12 by scipy's eval_legendre (its own
    recurrence), inside [−1, 1], at its ends and outside it (the model extrapolates); a 0-d u
    (the reference) gives a 0-d value."""
    u = np.array([-1.4, -1.0, -0.6, -0.25, 0.0, 0.3, 0.75, 1.0, 1.2])
    for order, P in HAND_P.items():
        assert model._legendre(u, order) == pytest.approx(P(u), abs=1e-13), order
    for order in range(5, 13):
        assert model._legendre(u, order) == pytest.approx(eval_legendre(order, u), rel=1e-12,
                                                          abs=1e-12), order
    for order in (11, 12):  # P_n(±1) = (±1)^n
        assert model._legendre(u[[1, 7]], order) == pytest.approx([(-1) ** order, 1.0],
                                                                  abs=1e-13)
    value = model._legendre(np.float64(0.6), 2)
    assert np.ndim(value) == 0 and value == pytest.approx(0.04, abs=1e-15)  # (3·0.36 − 1)/2


def test_legendre_rows_are_numpys_vandermonde_and_p0_to_p4_by_hand():
    """_legendre_rows(u, top) = legvander(u, top).T bit for bit (its docstring: the same
    recurrence in the same order), P0..P4 by hand, for every top from 0 (P_0 alone) to 12."""
    u = np.array([-1.4, -1.0, -0.6, -0.25, 0.0, 0.3, 0.75, 1.0, 1.2])
    for top in range(13):
        rows = model._legendre_rows(u, top)
        assert rows.shape == (top + 1, len(u))
        assert np.array_equal(rows, legendre.legvander(u, top).T), top
        for order in range(min(top, 4) + 1):
            assert rows[order] == pytest.approx(HAND_P[order](u), abs=1e-13), (top, order)


def test_evaluate_takes_integer_positions_and_offsets():
    """Positions and a tool offset given as integers (a tuple (0, 0, 100)) are the same
    numbers as floats: evaluate equals design @ θ of the float arrays, rotations included."""
    kin = kin_of("machine tool")
    params = parameters(2, kin=kin)
    theta = np.random.default_rng(2).normal(size=len(params)) * 1e-3
    p = np.array([[100, 0, -50], [700, 450, -400], [0, -100, 0]])
    tt = np.broadcast_to([0.0, 0.0, 100.0], p.shape)
    for q in (p, p + 0.5):  # integer positions; float positions with an integer offset
        want = design(kin, params, q.astype(float), tt) @ theta
        assert np.abs(want).max() > 1e-4
        assert evaluate(kin, params, theta, q, (0, 0, 100)) == pytest.approx(want, abs=1e-13)
        assert evaluate(kin, params, list(theta), q, np.array([0, 0, 100])) == pytest.approx(
            want, abs=1e-13)


def test_the_reference_value_is_kept_by_travel_reference_and_order(monkeypatch):
    """P_n(u_ref) is kept by (lo, hi, reference, order): kinematics that differ from the first
    in any one of them get their own value (each P_n(u_ref) by hand, u_ref = (2 ref − lo − hi)
    / (hi − lo)), and the design column of each is zero at its own reference; asked again,
    nothing is computed."""
    monkeypatch.setattr(model, "_AT_REFERENCE", {})
    travel = {"X": (0.0, 800.0), "Y": (-100.0, 500.0), "Z": (-500.0, 0.0)}
    ref = (200.0, 50.0, -100.0)

    def kin(x=(0.0, 800.0), x_ref=200.0):
        return Kinematics(("X", "Y", "Z"), (), {**travel, "X": x}, (x_ref, *ref[1:]))

    cases = [  # (kinematics, order, u_ref by hand)
        (kin(), 2, -0.5),  # (400 − 800) / 800
        (kin(x=(-400.0, 800.0)), 2, 0.0),  # another lo: (400 − 400) / 1200
        (kin(x=(0.0, 400.0)), 2, 0.0),  # another hi: (400 − 400) / 400
        (kin(x_ref=800.0), 2, 1.0),  # another reference: (1600 − 800) / 800
        (kin(), 3, -0.5),  # another order
        (kin(), 1, -0.5)]
    for k, order, u_ref in cases:
        assert model._legendre_at_reference(k, "X", order) == pytest.approx(
            HAND_P[order](u_ref), abs=1e-15), (k.travel["X"], k.reference, order)
        column = design(k, [Parameter("EXX", order)], np.array([[k.reference[0], 0.0, 0.0]]),
                        np.zeros((1, 3)))
        assert np.array_equal(column, np.zeros((1, 3, 1))), (k.travel["X"], k.reference, order)
    assert len(model._AT_REFERENCE) == len(cases)
    calls = []
    real = model._legendre
    monkeypatch.setattr(model, "_legendre", lambda u, order: calls.append(order) or real(u, order))
    for k, order, u_ref in cases:
        assert model._legendre_at_reference(k, "X", order) == pytest.approx(
            HAND_P[order](u_ref), abs=1e-15)
    assert calls == []
