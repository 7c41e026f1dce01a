"""What a map can claim (app/errormap/assess.py) against values computed independently.

Maps with hand-set parameters (tests/helpers_hand_maps.py: tool chain X, Y, Z, travel X 0..1500,
Y 0..1200, Z −1000..0 mm, reference (0, 0, 0), Legendre basis). The truth:

- a parameter's effect at the points and grid nodes from the simulated machine
  (``drivers.sim.machine_model.ErrorModel``, the Legendre function written as a power series in
  q − q_ref with numpy's ``Legendre.convert``), not from ``model.design``;
- the best-fit rigid motion of a set of errors by least squares on T + ω × (r − c) written out
  here ([I | −[r]×] rows, ``numpy.linalg.lstsq``), c the mean reflector position; "datum-free"
  is what is left;
- the grid nodes of the checks written out: per axis ``linspace(lo, hi, n)`` with
  n = ceil((hi − lo) / pitch) + 1, at most 21, one node when the axis was not moved;
- B = max(E, 3 σ_p) and the rules of the module docstring: refused when the rigid part less
  3 u exceeds 5 B, else when the datum-free u exceeds B / 3, else when the datum-free modelled
  error less 3 u exceeds 2 B.

Fast (well under a second a test) so that mutation testing runs it for every mutant of the
module (docs/testing.md).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from helpers_hand_maps import KIN, TRAVEL, map_of
from numpy.polynomial import Legendre, Polynomial

from app.errormap.assess import (
    Assessment,
    _rigid_basis,
    assess,
    inside,
    measured_range,
    not_determined_terms,
    resolution,
    truncated,
)
from app.errormap.identify import ErrorMap
from app.errormap.model import COMPONENTS, SQUARENESS, Kinematics, parameters
from drivers.sim.machine_model import ErrorModel

PITCH = {"X": 100.0, "Y": 50.0, "Z": 10.0}
X, Y, Z = (600.0, 750.0, 900.0), (300.0, 600.0), (-500.0, -200.0)
COMMANDED = np.array(list(itertools.product(X, Y, Z)))  # 12 positions
OFFSETS = (np.zeros(3), np.array([0.0, 0.0, 100.0]))
P = np.vstack([COMMANDED] * 2)  # every position at both offsets
T = np.vstack([np.broadcast_to(t, COMMANDED.shape) for t in OFFSETS])
#: the nodes the checks use: X 600..900 at 100 (4), Y 300..600 at 50 (7), Z at 10: 31 > 21
NODES = np.array(list(itertools.product(np.linspace(600, 900, 4), np.linspace(300, 600, 7),
                                        np.linspace(-500, -200, 21))))


def effect(label: str, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The error (n, 3) mm of parameter ``label`` = 1 at p with offsets t, by the simulator."""
    name, _, order = label.partition("[P")
    machine = ErrorModel(("X", "Y", "Z"), ())
    if name in SQUARENESS:
        machine = ErrorModel(("X", "Y", "Z"), (), {}, {name: 1.0})
    else:
        lo, hi = TRAVEL[name[2]]
        k = int(order.rstrip("]"))
        u_ref = (0.0 - lo - hi) / (hi - lo)  # the reference 0: −1 for X and Y, +1 for Z
        series = Legendre.basis(k).convert(kind=Polynomial)(Polynomial([u_ref, 2.0 / (hi - lo)]))
        machine = ErrorModel(("X", "Y", "Z"), (), {name: tuple(series.coef[1:])})
    out = np.zeros(p.shape)
    for offset in np.unique(t, axis=0):
        rows = (t == offset).all(axis=1)
        out[rows] = machine.error(p[rows], offset)
    return out


def rigid_rows(r: np.ndarray) -> np.ndarray:
    """d(T + ω × r)/d(T, ω): rows [I | −[r]×], (3n, 6)."""
    out = []
    for x, y, z in r:
        skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        out.append(np.hstack([np.eye(3), -skew]))
    return np.vstack(out)


def rigid_fit(values: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(T, ω) of the best-fit rigid motion of ``values`` (n, 3) at r − c."""
    return np.linalg.lstsq(rigid_rows(r), values.ravel(), rcond=None)[0]


CENTRE = (P + T).mean(axis=0)


def datum_free(values: np.ndarray) -> np.ndarray:
    r = P + T - CENTRE
    return values - (rigid_rows(r) @ rigid_fit(values, r)).reshape(-1, 3)


def figures(labels: list[str], coef: np.ndarray, cov: np.ndarray) -> dict[str, float]:
    """The modelled error over the region, datum-free, and its rigid part (module docstring)."""
    r = P + T - CENTRE
    cols_pts = [effect(k, P, T) for k in labels]
    out = {"max": 0.0, "u": 0.0, "worst": 0.0, "rigid": 0.0}
    for t in OFFSETS:
        tn = np.broadcast_to(t, NODES.shape)
        M, R = [], []
        for k, col in zip(labels, cols_pts, strict=True):
            rigid = rigid_rows(NODES + t - CENTRE) @ rigid_fit(col, r)
            R.append(rigid.reshape(-1, 3))
            M.append(effect(k, NODES, tn) - R[-1])
        M, R = np.stack(M, axis=-1), np.stack(R, axis=-1)  # (nodes, 3, k)
        value = M @ coef
        u = np.sqrt(np.einsum("nij,jk,nik->ni", M, cov, M))
        mag, umag = np.linalg.norm(value, axis=1), np.linalg.norm(u, axis=1)
        out["max"] = max(out["max"], mag.max())
        out["u"] = max(out["u"], umag.max())
        out["worst"] = max(out["worst"], (mag - 3 * umag).max())
        urigid = np.linalg.norm(np.sqrt(np.einsum("nij,jk,nik->ni", R, cov, R)), axis=1)
        out["rigid"] = max(out["rigid"], (np.linalg.norm(R @ coef, axis=1) - 3 * urigid).max())
    return out


def block(m: ErrorMap, labels: list[str]) -> tuple[np.ndarray, np.ndarray]:
    at = [[p.label for p in m.params].index(k) for k in labels]
    return m.coef[at], m.cov[np.ix_(at, at)]


# ------------------------------------------------------------------ range, resolution


def test_measured_range_and_inside():
    rng = measured_range(COMMANDED)
    assert rng == {"X": (600.0, 900.0), "Y": (300.0, 600.0), "Z": (-500.0, -200.0)}
    assert all(type(v) is float for pair in rng.values() for v in pair)
    p = np.array([[600.0, 300.0, -500.0], [900.0 + 0.9e-6, 600.0, -200.0],
                  [900.0 + 1.1e-6, 450.0, -300.0], [750.0, 299.0, -300.0],
                  [750.0, 450.0, -199.0], [750.0, 450.0, -501.0], [599.0, 450.0, -300.0]])
    assert inside(rng, p).tolist() == [True, True, False, False, False, False, False]
    assert inside(rng, p, tol=2.0).tolist() == [True] * 7
    assert inside(rng, p, tol=0.0).tolist() == [True, False, False, False, False, False, False]
    ends = np.array([[900.0, 600.0, -200.0], [600.0, 300.0, -500.0]])  # both ends, no tol
    assert inside(rng, ends, tol=0.0).tolist() == [True, True]


def hand_map(fixed: dict[str, str], kin: Kinematics = KIN, drop: tuple[str, ...] = ()):
    params = [p for p in parameters(3, kin=kin) if p.label not in fixed and p.name not in drop]
    n = len(params)
    return ErrorMap(kin, 3, params, np.zeros(n), np.zeros((n, n)), fixed, np.zeros((0, 3)),
                    10.0, 20)


def test_resolution_counts_distinct_positions_to_the_micrometre():
    commanded = np.array([[0.0, 0.0, -100.0], [500.0, 600.0, -100.0], [1000.0, 0.0, -100.0],
                          [1000.0004, 600.0, -100.0], [1000.0, 0.0, -100.0]])
    fixed = {"EXX[P3]": "not determined by these data: fixed to 0",
             "EXX[P2]": "not separable from EAY: fixed to 0",
             "EYY[P2]": "not determined by these data: fixed to 0",
             "EZZ[P1]": "not determined by these data: fixed to 0",
             "EC0Y": "not separable from EXY: fixed to 0"}
    res = resolution(hand_map(fixed), commanded)
    assert res["positions"] == {"X": 3, "Y": 2, "Z": 1}
    assert res["gap_mm"] == {"X": 500.0, "Y": 600.0, "Z": 0.0}
    assert type(res["gap_mm"]["X"]) is float
    # P_k with k >= n along that axis: a lower degree; EXX[P2] (2 < 3) is a merge
    assert res["fixed"] == ["EXX[P3]", "EYY[P2]", "EZZ[P1]"]
    bs = Kinematics(KIN.tool_chain, KIN.work_chain, TRAVEL, KIN.reference, "bspline")
    assert resolution(hand_map(fixed, bs), commanded)["fixed"] == []
    # 0.4 mm apart: two positions (rounded to the µm, not to the mm)
    near = np.array([[0.0, 0.0, -100.0], [0.4, 0.0, -100.0], [500.0, 0.0, -100.0]])
    res = resolution(hand_map({}), near)
    assert res["positions"]["X"] == 3 and res["gap_mm"]["X"] == pytest.approx(499.6)


def test_truncated_and_not_determined_terms():
    commanded = np.array([[0.0, 0.0, -100.0], [500.0, 600.0, -500.0], [1000.0, 300.0, -100.0]])
    fixed = {"EXX[P3]": "not determined by these data: fixed to 0",  # beyond: X has 3
             "EYY[P2]": "not separable from EAY, the measurement frame's TX0: fixed to 0",
             "ECZ[P1]": "not separable from EC0Y or this component's other orders: fixed to 0"}
    m = hand_map(fixed, drop=("EZX",))
    res = resolution(m, commanded)
    assert res["fixed"] == ["EXX[P3]"]
    fixed_own, merged = truncated(m, res)
    assert fixed_own == {"EYY", "ECZ"}
    assert merged == {"EAY", "EC0Y"}  # never the frame's TX0
    assert not_determined_terms(m, commanded) == ["EZX", "EYY", "EAY", "ECZ", "EC0Y"]
    assert not_determined_terms(hand_map({}), commanded) == []


def test_rigid_basis_by_hand():
    p = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 7.0]])
    c = np.array([0.5, -1.0, 2.0])
    G = _rigid_basis(p, c)
    assert G.shape == (2, 3, 6)
    for i in range(2):
        assert np.array_equal(G[i, :, :3], np.eye(3))
        r = p[i] - c
        for k in range(3):
            omega = np.zeros(3)
            omega[k] = 1.0
            assert np.array_equal(G[i, :, 3 + k], np.cross(omega, r))


# ------------------------------------------------------------------ assess


def test_bound_is_the_largest_datum_free_error_or_three_sigma():
    rng = np.random.default_rng(8)
    rigid = rigid_rows(P + T - CENTRE) @ np.array([0.01, -0.02, 0.005, 2e-5, -1e-5, 3e-5])
    bump = np.zeros(P.shape)
    bump[5] = [0.004, -0.003, 0.0]
    bump += rng.normal(size=P.shape) * 1e-4
    correction = rigid.reshape(-1, 3) + bump
    E = np.linalg.norm(datum_free(correction), axis=1).max()
    assert 0.002 < E < 0.006
    m = map_of({})
    out = assess(m, P, T, correction, 1e-4, PITCH)
    assert out.bound_mm == pytest.approx(E, rel=1e-9)
    assert out.measured_range == measured_range(COMMANDED)
    assert assess(m, P, T, correction, E / 2.9, PITCH).bound_mm == pytest.approx(E * 3 / 2.9)
    assert out.refusal is None and out.model_max_mm == 0.0 and out.rigid_max_mm == 0.0
    assert out.to_json() == {"measured_range_mm": {"X": [600.0, 900.0], "Y": [300.0, 600.0],
                                                   "Z": [-500.0, -200.0]},
                             "bound_mm": out.bound_mm, "components": out.components,
                             "model_max_mm": 0.0, "model_u_max_mm": 0.0, "rigid_max_mm": 0.0,
                             "resolution": out.resolution, "refusal": None}
    assert out.to_json()["resolution"]["positions"] == {"X": 3, "Y": 2, "Z": 2}


def test_component_u_and_determined():
    var = {"EXX[P1]": 4e-4, "EXX[P2]": 1e-4, "EYZ[P2]": 9e-4, "EAY[P1]": 1e-10,
           "EC0Y": 1e-10, "EB0Z": 1.0}
    m = map_of({}, var=var, cov={("EXX[P1]", "EXX[P2]"): -1.5e-4})
    sigma = 1e-3  # B = 3 µm: nothing measured
    out = assess(m, P, T, np.zeros(P.shape), sigma, PITCH)
    assert out.bound_mm == pytest.approx(3e-3)
    for name in (*COMPONENTS, *SQUARENESS):
        labels = [p.label for p in m.params if p.name == name]
        A = np.stack([datum_free(effect(k, P, T)) for k in labels], axis=-1)
        _, C = block(m, labels)
        u = np.sqrt(np.einsum("nij,jk,nik->ni", A, C, A).sum(axis=1)).max()
        status = out.components[name]
        assert status["u_effect_mm"] == pytest.approx(u, rel=1e-7, abs=1e-15), name
        assert status["determined"] == (u <= 3e-3), name
        assert out.determined(name) == (u <= 3e-3)
    for name in ("EXX", "EYZ", "EB0Z"):  # u of 4.2, 6.7 and 1.3e5 µm (EAY 2, EC0Y 1.1)
        assert not out.determined(name)
    u = out.components["EYZ"]["u_effect_mm"]
    assert out.components["EYZ"]["reason"] == (
        f"u {u * 1e3:.3g} µm exceeds the largest measured error 3 µm: more offsets, a richer "
        "grid along Z or a lower --degree")
    assert out.components["EB0Z"]["reason"].endswith("a richer grid along Z or a lower --degree")
    # the two numbers of that reason in µm, at 3 digits: B = 1.2345 µm is "1.23"
    odd = assess(m, P, T, np.zeros(P.shape), 1.2345e-3 / 3, PITCH).components["EYZ"]["reason"]
    assert odd == (f"u {u * 1e3:.3g} µm exceeds the largest measured error 1.23 µm: more "
                   "offsets, a richer grid along Z or a lower --degree")
    assert out.components["EAY"] == {"determined": True, "reason": "",
                                     "u_effect_mm": out.components["EAY"]["u_effect_mm"]}
    assert out.components["EAY"]["u_effect_mm"] > 0
    assert out.determined("EC0Y") and not out.determined("NOPE")
    assert out.to_json()["components"] is out.components


def test_reasons_for_fixed_merged_and_unidentified():
    fixed = {"EXX[P2]": "not separable from EAY: fixed to 0",
             "EXX[P3]": "not separable from EAY: fixed to 0",
             "EZZ[P1]": "not separable from EAX: fixed to 0",
             "EZZ[P2]": "not separable from EAX: fixed to 0",
             "EZZ[P3]": "not separable from EAX: fixed to 0"}
    m = hand_map(fixed, drop=("EYY",))
    out = assess(m, P, T, np.zeros(P.shape), 1e-3, PITCH)
    assert out.components["EXX"] == {
        "determined": False, "u_effect_mm": 0.0,
        "reason": "order(s) P2, P3 fixed to 0 (not separable): their truncation bias is not in "
                  "u; a richer grid along X or a lower --degree"}
    assert out.components["EAY"]["reason"] == (
        "a parameter fixed to 0 merges into it (its truncation bias is not in u): more "
        "reflector offsets or a richer grid")
    assert out.components["EAX"]["reason"] == out.components["EAY"]["reason"]
    assert out.components["EZZ"] == {"determined": False, "u_effect_mm": None,
                                     "reason": "not identified: not separable from EAX: fixed "
                                               "to 0"}
    assert out.components["EYY"] == {"determined": False, "u_effect_mm": None,
                                     "reason": "not identified: no parameter"}
    assert [n for n in (*COMPONENTS, *SQUARENESS) if not out.determined(n)] == [
        "EXX", "EAX", "EYY", "EAY", "EZZ"]
    bs = Kinematics(KIN.tool_chain, KIN.work_chain, TRAVEL, KIN.reference, "bspline")
    out = assess(hand_map({"EXX[P2]": "not separable from EAY: fixed to 0"}, bs), P, T,
                 np.zeros(P.shape), 1e-3, PITCH)
    assert out.components["EXX"]["reason"].endswith("along X or fewer --spans")


def test_figures_over_the_nodes_against_the_simulated_field():
    """A bow of Y along X (its datum-free maximum between the nodes of X 600, 700, 800, 900:
    at 750 with 5 nodes), a bow of X along Z (largest at Z −350, the middle one of 21 nodes),
    a roll of Z (its effect depends on the offset) and squareness, with covariances."""
    values = {"EYX[P2]": 2e-3, "EXZ[P2]": -1.5e-3, "EAZ[P1]": 4e-5, "EC0Y": 1e-5,
              "EXX[P1]": 5e-4}
    var = {"EYX[P2]": 1e-8, "EXZ[P2]": 4e-8, "EAZ[P1]": 1e-12, "EC0Y": 1e-14, "EXX[P1]": 1e-9}
    m = map_of(values, var=var, cov={("EYX[P2]", "EXZ[P2]"): -5e-9})
    out = assess(m, P, T, np.zeros(P.shape), 1e-2, PITCH)
    labels = list(values)
    coef, C = block(m, labels)
    want = figures(labels, coef, C)
    assert out.model_max_mm == pytest.approx(want["max"], rel=1e-9)
    assert out.model_u_max_mm == pytest.approx(want["u"], rel=1e-9)
    assert out.rigid_max_mm == pytest.approx(want["rigid"], rel=1e-9)
    assert out.refusal is None and want["worst"] > 0


def test_refusals_and_their_order():
    values = {"EXX[P1]": 0.01}  # 2 c x / 1500: the region's mean moves by c = 10 µm (x̄ 750)
    # σ_c such that the datum-free u, 0.2 σ_c, is 0.40949 µm: "0.409" at 3 digits (a µm
    # figure off by 0.1 % would read "0.41")
    sigma_c = 0.40949e-3 / 0.2
    m = map_of(values, var={"EXX[P1]": sigma_c**2})
    coef, C = block(m, ["EXX[P1]"])
    want = figures(["EXX[P1]"], coef, C)
    assert want["rigid"] == pytest.approx(0.01 - 3 * sigma_c, rel=1e-9)  # |c| − 3 u at x̄ 750
    assert want["u"] == pytest.approx(sigma_c * 2 * 150 / 1500, rel=1e-9)
    assert want["max"] == pytest.approx(0.01 * 2 * 150 / 1500, rel=1e-9)
    advice = "measure more reflector offsets or a richer grid, or use a lower --degree"
    # B from σ: rigid 4 µm > 5 B
    sigma = want["rigid"] / 5 / 3 * 0.99
    out = assess(m, P, T, np.zeros(P.shape), sigma, PITCH)
    B = 3 * sigma
    assert out.refusal == (
        f"the map moves the whole measured region by {want['rigid'] * 1e3:.4g} µm against its "
        f"reference position, {want['rigid'] / B:.0f} times the largest measured error: that "
        "comes from extrapolating the components to the reference, not from the data: measure "
        f"over more of the travel, {advice}")
    assert out.to_json()["refusal"] == out.refusal
    # just inside 5 B: then the u rule (u 0.41 µm > B / 3)
    B = want["rigid"] / 5 * 1.01
    assert want["u"] > B / 3
    out = assess(m, P, T, np.zeros(P.shape), B / 3, PITCH)
    assert out.refusal == (
        "the map's uncertainty over the measured region (0.409 µm) is more than a third of the "
        f"largest measured error ({B * 1e3:.3g} µm): {advice}")
    # the overshoot rule alone: a stretch about the middle of X, f = a (u² + u), with
    # u = k |f| everywhere (the two coefficients fully correlated, relative u k = 5 %): the
    # rule's "less 3 u" decides between B at 0.99 and at 1.01 of (max |f| − 3 u) / 2
    labels, c1, c2, k = ["EXX[P1]", "EXX[P2]"], 0.01, 0.01 / 1.5, 0.05
    m = map_of({"EXX[P1]": c1, "EXX[P2]": c2}, var={"EXX[P1]": (k * c1) ** 2,
                                                    "EXX[P2]": (k * c2) ** 2},
               cov={("EXX[P1]", "EXX[P2]"): k**2 * c1 * c2})
    coef, C = block(m, labels)
    want = figures(labels, coef, C)
    assert want["worst"] == pytest.approx((1 - 3 * k) * want["max"], rel=1e-9)
    assert want["u"] == pytest.approx(k * want["max"], rel=1e-9)
    assert want["rigid"] < 0.2 * want["worst"]
    for share, refused in ((0.99, True), (1.01, False)):
        B = want["worst"] / 2 * share
        out = assess(m, P, T, np.zeros(P.shape), B / 3, PITCH)
        assert (out.refusal is not None) == refused, share
    # B where its 3 digits in µm are at their edge (0.1 % more would read otherwise)
    B = next(b for b in want["worst"] / 2 * np.linspace(0.95, 0.995, 91)
             if f"{b * 1e3:.3g}" != f"{b * 1.001e3:.3g}")
    out = assess(m, P, T, np.zeros(P.shape), B / 3, PITCH)
    assert out.refusal == (
        f"the modelled error over the measured region ({want['max'] * 1e3:.4g} µm) exceeds "
        f"what the measured corrections ({B * 1e3:.3g} µm) can explain: {advice}")
    # the u rule at its edge
    m = map_of({}, var={"EYX[P2]": 1e-6})
    coef, C = block(m, ["EYX[P2]"])
    u = figures(["EYX[P2]"], coef, C)["u"]
    for share, refused in ((0.99, True), (1.01, False)):
        out = assess(m, P, T, np.zeros(P.shape), u * share, PITCH)  # B = 3 σ = 3 u · share
        assert (out.refusal is not None) == refused, share
    bs = Kinematics(KIN.tool_chain, KIN.work_chain, TRAVEL, KIN.reference, "bspline")
    mb = map_of({})
    mb.kinematics = bs
    mb.params = parameters(2, kin=bs)
    mb.coef = np.zeros(len(mb.params))
    mb.cov = np.eye(len(mb.params)) * 1e-4
    assert assess(mb, P, T, np.zeros(P.shape), 1e-4, PITCH).refusal.endswith("fewer --spans")


def test_one_plane_and_a_single_node_axis():
    """Z not moved: one node along Z (the plane of the points); a pitch larger than the range:
    the two ends."""
    commanded = COMMANDED[COMMANDED[:, 2] == -200.0]
    t = np.zeros(commanded.shape)
    m = map_of({"EXZ[P2]": 1e-3, "EYX[P2]": 1e-3})
    out = assess(m, commanded, t, np.zeros(commanded.shape), 1.0,
                 {"X": 5000.0, "Y": 5000.0, "Z": 10.0})
    assert out.measured_range["Z"] == (-200.0, -200.0)
    nodes = np.array(list(itertools.product([600.0, 900.0], [300.0, 600.0], [-200.0])))
    centre = commanded.mean(axis=0)
    field = 1e-3 * (effect("EXZ[P2]", commanded, t) + effect("EYX[P2]", commanded, t))
    fit = rigid_fit(field, commanded - centre)
    at_nodes = 1e-3 * (effect("EXZ[P2]", nodes, np.zeros(nodes.shape))
                       + effect("EYX[P2]", nodes, np.zeros(nodes.shape)))
    rigid = (rigid_rows(nodes - centre) @ fit).reshape(-1, 3)
    assert out.model_max_mm == pytest.approx(np.linalg.norm(at_nodes - rigid, axis=1).max(),
                                             rel=1e-9)
    assert out.rigid_max_mm == pytest.approx(np.linalg.norm(rigid, axis=1).max(), rel=1e-9)
    assert out.model_u_max_mm == 0.0
    assert isinstance(out, Assessment) and out.to_json()["measured_range_mm"]["Z"] == [
        -200.0, -200.0]
    assert math.isclose(out.to_json()["bound_mm"], 3.0)
