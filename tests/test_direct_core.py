"""Direct identification (app/errormap/direct.py), fast, against independent truth.

- Noise-free distances of a simulated machine that a degree-2 model holds exactly (the
  simulator's ``ErrorModel``, its polynomials converted to Legendre coefficients here with
  numpy's ``Polynomial.convert``): the map's parameters are the machine's, the stations and
  dead paths the simulated ones, the trilaterated points the true reflectors, χ² = 0.
- With noise: the covariance of all unknowns = (JᵀJ)⁻¹ of a central-difference Jacobian of
  eq. 1 (tests/test_errormap_direct.py ``fd_jacobian``), the redundancy numbers 1 − diag(H) of
  the same Jacobian, the statistics of a least-squares fit (σ0², χ² = Σ v²/σ²).
- ``_solve`` and ``_covariance`` against ``numpy.linalg.lstsq`` and ``inv``; ``trilaterate``
  against points whose distances are written from known stations; ``absorbed`` on two Z planes
  (an even order of Z is a translation there).
- The refusals: their one-line messages.

Fast (about a second a test) so that mutation testing runs it for every mutant of the module
(docs/testing.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers_maps import OFFSETS4, STATIONS, TRAVEL, _kin
from numpy.polynomial import Legendre, Polynomial
from test_errormap_direct import OPTIONS, SIM, fd_jacobian, quadratic_machine, small_geometry

from app.adjustment import NetworkError, SolveOptions
from app.adjustment.model import State
from app.adjustment.network import DISTANCE
from app.errormap import direct
from app.errormap.direct import DATUM, DIVERGED_MM, absorbed, identify_direct, trilaterate
from app.errormap.identify import RANK_RTOL
from app.errormap.model import SQUARENESS, Kinematics, Parameter, parameters
from app.simulation import _build
from drivers.sim.machine_model import ErrorModel

DEAD = np.array([210.0, 330.0, 180.0, 420.0, 275.0])


def network(truth: ErrorModel, p, t, noise: float, seed: int = 1, stations=STATIONS):
    """Relative distances of every station to the true reflectors, dead paths DEAD."""
    rng = np.random.default_rng(seed)
    ids = [f"P{i:03d}" for i in range(len(p))]
    actual = np.vstack([truth.actual(p[i:i + 1], t[i]) for i in range(len(p))])
    sim = _build("direct-core", SIM | {"noise": noise}, ids, np.zeros(len(p), int), p, p + t,
                 actual, stations, DEAD[: len(stations)], rng)
    return sim.network(), actual


def legendre_truth(truth: ErrorModel, kin: Kinematics, params) -> np.ndarray:
    """The machine's components as coefficients of P_k(u) − P_k(u_ref), k >= 1."""
    out = []
    for par in params:
        if par.name in SQUARENESS:
            out.append(truth.squareness.get(par.name, 0.0))
            continue
        axis = "XYZ".index(par.name[2])
        lo, hi = kin.travel[par.name[2]]
        ref = truth.reference[axis]
        # w = q − ref = (u (hi − lo) + lo + hi) / 2 − ref
        w_of_u = Polynomial([(lo + hi) / 2 - ref, (hi - lo) / 2])
        f = Polynomial([0.0, *truth.components.get(par.name, ())])(w_of_u)
        leg = f.convert(kind=Legendre).coef
        out.append(leg[par.order] if par.order < len(leg) else 0.0)
    return np.array(out)


@pytest.fixture(scope="module")
def exact():
    truth = quadratic_machine()
    p, t = small_geometry()
    net, actual = network(truth, p, t, noise=0.0)
    return truth, p, t, net, actual, identify_direct(_kin(truth), net, p, t, 2, OPTIONS)


def test_noise_free_distances_give_the_machine(exact):
    truth, p, t, net, actual, d = exact
    kin = _kin(truth)
    m = d.map
    assert m.fixed == {}
    assert [q.label for q in m.params] == [q.label for q in parameters(2, frame=False)]
    want = legendre_truth(truth, kin, m.params)
    assert np.abs(want).max() > 1e-3  # mm and rad: 1e-9 is ~1e-6 of the largest
    assert np.abs(m.coef - want).max() < 1e-9
    assert np.abs(d.state.stations - STATIONS).max() < 1e-7
    assert np.abs(d.state.dead_path - DEAD).max() < 1e-7
    assert np.abs(d.state.points - actual).max() < 1e-8
    assert np.abs(m.measured_error - (actual - p - t)).max() < 1e-8
    assert np.abs(m.residual).max() < 1e-8
    assert np.abs(d.residual).max() < 1e-8
    P, q = len(m.params), 3 * len(STATIONS) + len(STATIONS)
    assert m.dof == d.test.dof == net.n_observations - P - q
    assert m.chi2 == pytest.approx(0.0, abs=1e-6)
    assert d.covariance_scale == 1.0 == m.cov_scale
    assert 1 <= d.iterations <= 4
    assert d.cov_full.shape == (P + q, P + q)
    assert np.array_equal(m.cov, d.cov_full[:P, :P])
    assert np.array_equal(d.cov_stations, d.cov_full[P:, P:])
    assert d.point_cov.shape == (len(p), 3, 3) and np.isfinite(d.point_cov).all()
    assert [w.split(";")[0] for w in d.warnings] == ["global test: sigma0 = 0.000 < 1"]
    assert d.network.n_observations == net.n_observations == len(d.residual)
    assert DATUM.startswith("frame terms TX0..RZ0 fixed to 0")


def test_covariance_redundancy_and_statistics_with_noise():
    truth = ErrorModel.default()
    kin = _kin(truth)
    p, t = small_geometry()
    net, _ = network(truth, p, t, noise=1.0, seed=2)
    d = identify_direct(kin, net, p, t, 2, OPTIONS)
    J = fd_jacobian(kin, d.map.params, p, t, d.network, d.state, d.sigma)
    crb = np.linalg.inv(J.T @ J)
    sd = np.sqrt(np.diag(crb))
    cov = d.cov_full / d.covariance_scale
    assert np.max(np.abs(cov - crb) / np.outer(sd, sd)) < 1e-6
    H = J @ crb @ J.T
    assert d.redundancy == pytest.approx(1.0 - np.diag(H), abs=1e-6)
    assert d.redundancy.sum() == pytest.approx(d.test.dof, rel=1e-8)
    chi2 = float(np.sum((d.residual / d.sigma) ** 2))
    assert d.test.chi2 == pytest.approx(chi2, rel=1e-9)
    assert d.map.chi2 == d.test.chi2 and d.map.dof == d.test.dof
    assert d.normalized_residual == pytest.approx(
        d.residual / d.sigma / np.sqrt(d.redundancy), rel=1e-6)
    # the trilaterated points' covariance with the stations held: (Σ a aᵀ / σ²)⁻¹ × scale
    a = _units(d, 7)
    assert d.point_cov[7] == pytest.approx(np.linalg.inv(a.T @ a) * d.covariance_scale,
                                           rel=1e-6)


def test_a_rejected_fit_scales_the_covariance():
    """σ 10× too optimistic: χ²/dof ≈ 100, the covariance × χ²/dof (Birge)."""
    truth = ErrorModel.default()
    p, t = small_geometry()
    net, _ = network(truth, p, t, noise=10.0, seed=5)
    d = identify_direct(_kin(truth), net, p, t, 2, OPTIONS)
    ratio = d.test.chi2 / d.test.dof
    assert 60 < ratio < 150
    assert d.covariance_scale == pytest.approx(ratio, rel=1e-12)
    assert d.map.cov_scale == d.covariance_scale
    J = fd_jacobian(_kin(truth), d.map.params, p, t, d.network, d.state, d.sigma)
    crb = np.linalg.inv(J.T @ J)
    assert np.diag(d.cov_full) == pytest.approx(np.diag(crb) * ratio, rel=1e-5)
    assert d.point_cov[0] == pytest.approx(np.linalg.inv(
        sum(np.outer(a, a) for a in _units(d, 0))) * ratio, rel=1e-6)
    assert d.warnings == [
        f"global test rejected: sigma0 = {np.sqrt(ratio):.3f} > 1; the covariance is scaled by "
        "sigma0^2 (the instrument sigma is too optimistic, there are blunders, or the machine "
        "has errors the model does not describe)"]


def _units(d, i):
    """Whitened unit vectors station → trilaterated point i."""
    rows = np.flatnonzero(d.network.obs_point == i)
    k = d.network.segment_station[d.network.obs_segment[rows]]
    a = d.map.measured_error[i] + d.network.nominal[i] - d.state.stations[k]
    return a / np.linalg.norm(a, axis=1)[:, None] / d.sigma[rows, None]


def test_angles_noise_free():
    """Stations that observe hz and vt too (orientation unknowns): the same machine, the
    orientations found."""
    from app.adjustment.model import ARCSEC

    truth = quadratic_machine()
    p, t = small_geometry(3, OFFSETS4[:3])
    ids = [f"P{i:03d}" for i in range(len(p))]
    actual = np.vstack([truth.actual(p[i:i + 1], t[i]) for i in range(len(p))])
    rng = np.random.default_rng(4)
    orient = rng.normal(0, 0.3, (len(STATIONS), 3))
    sim = _build("direct-angles", SIM | {"noise": 0.0}, ids, np.zeros(len(p), int), p, p + t,
                 actual, STATIONS, DEAD, rng, orientations=orient,
                 angle_stations=np.ones(len(STATIONS), bool), sigma_angle=ARCSEC)
    net = sim.network()
    options = SolveOptions(sigma_offset=1e-4, sigma_ppm=0.15, sigma_angle=1.0)
    d = identify_direct(_kin(truth), net, p, t, 2, options)
    assert np.abs(d.map.coef - legendre_truth(truth, _kin(truth), d.map.params)).max() < 1e-9
    assert np.abs(d.state.stations - STATIONS).max() < 1e-7
    assert np.abs(d.residual).max() < 1e-9
    assert d.cov_full.shape[0] == len(d.map.params) + 7 * len(STATIONS)
    # weighed out: the angles dropped, the same map from the distances
    off = identify_direct(_kin(truth), net, p, t, 2, dataclasses.replace(options,
                                                                          angle_weight=0.0))
    assert off.network.n_observations == int((net.obs_kind == DISTANCE).sum())
    assert np.abs(off.map.coef - d.map.coef).max() < 1e-9


def test_bspline_noise_free():
    """The B-spline basis: a machine of straight lines and bows that cubic splines hold: the
    modelled error equals the true one at the points but for a rigid motion of them all (on 3
    positions per axis the splines, zero at the reference corner outside them, can make one:
    the datum is then where the rank analysis put it, not the frame; assess.py's rigid-part
    rule is about this)."""
    truth = quadratic_machine()
    p, t = small_geometry()
    net, actual = network(truth, p, t, noise=0.0)
    kin = Kinematics(truth.tool_chain, truth.work_chain, TRAVEL, truth.reference, "bspline", 2)
    d = identify_direct(kin, net, p, t, 2, OPTIONS)
    from test_assess_core import rigid_rows

    from app.errormap.model import design

    diff = design(kin, d.map.params, p, t) @ d.map.coef - (actual - p - t)
    G = rigid_rows(p + t - (p + t).mean(axis=0))
    rigid = G @ np.linalg.lstsq(G, diff.ravel(), rcond=None)[0]
    assert np.abs(diff.ravel() - rigid).max() < 1e-6
    assert np.abs(d.residual).max() < 1e-6
    assert d.map.params == [q for q in parameters(2, frame=False, kin=kin)
                            if q.label not in d.map.fixed]


def test_refusals(exact):
    truth, p, t, net, _, _ = exact
    kin = _kin(truth)
    with pytest.raises(ValueError, match=r"^degree must be at least 2 \(straightness starts "
                                         r"at P2\)$"):
        identify_direct(kin, net, p, t, 1, OPTIONS)
    assert identify_direct(kin, net, p, t, options=OPTIONS).map.degree == 4  # the default
    with pytest.raises(ValueError, match=r"^net\.nominal must be commanded \+ offset: point "
                                         r"P000 is 0\.1 mm off \(tolerance 1e-06 mm; "
                                         rf"{len(p)} point\(s\)\)$"):
        identify_direct(kin, net, p, t + 0.1, 2, OPTIONS)
    with pytest.raises(ValueError, match=r"net\.nominal must be commanded"):
        identify_direct(kin, net, p[::-1], t[::-1], 2, OPTIONS)  # another order of the points
    few = net.subset(np.isin(net.obs_point, [0, 1, 2]))  # 15 distances, 20 station unknowns
    with pytest.raises(NetworkError, match=r"^15 observations for 20 station unknowns alone "
                                           r"\(positions, orientations, dead paths\): nothing "
                                           r"is left for the error model$"):
        identify_direct(kin, few, p, t, 2, OPTIONS)
    # 4 points: 20 distances for 20 station unknowns: still nothing left
    four = net.subset(np.isin(net.obs_point, [0, 1, 2, 3]))
    with pytest.raises(NetworkError, match=r"^20 observations for 20 station unknowns"):
        identify_direct(kin, four, p, t, 2, OPTIONS)
    # one reading per segment only: nothing at all
    single = net.subset(net.obs_point == 0)
    with pytest.raises(NetworkError, match=r"^no dead-path segment has 2 readings: nothing to "
                                           r"identify the map from$"):
        identify_direct(kin, single, p, t, 2, OPTIONS)


@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_zero_degrees_of_freedom_are_solved_not_refused(noise: float):
    """4 stations on the 2 × 2 × 2 grid less 5 distances (S1 at P000-P002 and P004, S2 at
    P003): 27 distances for 11 model parameters + 16 station unknowns. The direct adjustment
    is then a square system, solved as the network solve solves N = unknowns: it reproduces
    every distance, noise or not; H = I, so r = 0 everywhere, w and σ0 undefined, nothing
    scaled and nothing warned (``volmap map --reject`` refuses such a map itself,
    app/cli/options.py ``refuse_untestable``)."""
    truth = quadratic_machine() if noise == 0 else ErrorModel.default()
    p, t = small_geometry(2, OFFSETS4[:1])
    net, _ = network(truth, p, t, noise, seed=4, stations=STATIONS[:4])
    drop = np.zeros(net.n_observations, bool)
    for i, k in [(0, 0), (1, 0), (2, 0), (4, 0), (3, 1)]:
        drop |= (net.obs_point == i) & (net.obs_station == k)
    d = identify_direct(_kin(truth), net.subset(~drop), p, t, 2, OPTIONS)
    P, q = len(d.map.params), 3 * 4 + 4
    assert (d.network.n_observations, P) == (27, 11)
    assert d.test.dof == d.map.dof == 0
    assert np.abs(d.residual / d.sigma).max() < 1e-6  # σ of 0.1 µm + 0.15 ppm
    assert d.test.chi2 < 1e-12
    assert np.abs(d.redundancy).max() < 1e-9
    assert np.isnan(d.normalized_residual).all() and np.isnan(d.test.sigma0)
    assert d.covariance_scale == 1.0 and d.warnings == []
    assert d.cov_full.shape == (P + q, P + q) and np.isfinite(d.cov_full).all()


def test_iteration_limit_and_divergence():
    truth = ErrorModel.default()
    p, t = small_geometry()
    net, _ = network(truth, p, t, noise=1.0, seed=3)
    kin = _kin(truth)
    once = dataclasses.replace(OPTIONS, max_iterations=1)
    with pytest.raises(NetworkError, match=r"^the direct adjustment did not converge in 1 "
                                           r"iterations \(last correction [0-9.e-]+ mm > "
                                           r"0\.0001 mm\)$"):
        identify_direct(kin, net, p, t, 2, dataclasses.replace(once, tolerance=1e-4))
    d = identify_direct(kin, net, p, t, 2, dataclasses.replace(OPTIONS, tolerance=1.0))
    assert d.iterations == 1  # the first correction (~10 µm) is below 1 mm
    d2 = identify_direct(kin, net, p, t, 2, OPTIONS)
    assert d2.iterations >= 2
    assert np.abs(d.map.coef - d2.map.coef).max() < 1e-6


def test_divergence_is_refused(monkeypatch):
    """A correction above DIVERGED_MM (or not finite) stops the iteration with a message."""
    truth = quadratic_machine()
    p, t = small_geometry()
    net, _ = network(truth, p, t, noise=0.0)
    assert DIVERGED_MM == 1e3
    real = direct._solve
    for factor, text in ((2e6, r"correction of 2e\+03 mm"), (np.nan, "correction of nan mm")):
        def huge(J, b, factor=factor):
            x = real(J, b)
            return x / np.abs(x).max() * 1e-3 * factor  # the largest correction, mm

        monkeypatch.setattr(direct, "_solve", huge)
        with pytest.raises(NetworkError, match=r"^the direct adjustment diverged at iteration 1 "
                           rf"\({text}\)$"):
            identify_direct(_kin(truth), net, p, t, 2, OPTIONS)
    # 999 mm on the last unknown (a dead path) at every iteration: not diverged
    monkeypatch.setattr(direct, "_solve", lambda J, b: 999.0 * (np.arange(J.shape[1])
                                                               == J.shape[1] - 1))
    with pytest.raises(NetworkError, match=r"did not converge in 2 iterations \(last "
                                           r"correction 999 mm"):
        identify_direct(_kin(truth), net, p, t, 2, dataclasses.replace(OPTIONS,
                                                                        max_iterations=2))


def test_single_reading_segment_note_comes_first(exact):
    truth, p, t, net, _, _ = exact
    # a sixth segment of station 1 with one reading: that reading moves to it
    j = int(np.flatnonzero(net.obs_segment == 0)[3])
    seg = net.obs_segment.copy()
    seg[j] = net.n_segments
    re_homed = dataclasses.replace(net, segment_ids=[*net.segment_ids, "S1b"],
                                   segment_station=np.append(net.segment_station, 0),
                                   obs_segment=seg)
    d = identify_direct(_kin(truth), re_homed, p, t, 2, OPTIONS)
    assert d.warnings[0].startswith("segment S1b has one reading")
    assert d.network.n_observations == net.n_observations - 1


def test_solve_and_covariance_against_numpy():
    rng = np.random.default_rng(9)
    J = rng.normal(size=(40, 6)) * np.array([1e-6, 1.0, 1e3, 5.0, 0.1, 2e4])
    b = rng.normal(size=40)
    assert direct._solve(J, b) == pytest.approx(np.linalg.lstsq(J, b, rcond=None)[0],
                                                rel=1e-9)
    cov, rows = direct._covariance(J)
    inv = np.linalg.inv(J.T @ J)
    sd = np.sqrt(np.diag(inv))
    assert np.abs(cov - inv).max() / sd.max() ** 2 < 1e-9
    assert np.abs((cov - inv) / np.outer(sd, sd)).max() < 1e-9
    assert np.array_equal(cov, cov.T)
    assert np.sum(rows**2, axis=1) == pytest.approx(np.diag(J @ inv @ J.T), rel=1e-9)
    # a zero column is not divided by 0
    Jz = np.hstack([J, np.zeros((40, 1))])
    with pytest.raises(NetworkError, match="normal matrix is singular"):
        direct._solve(Jz, b)
    Jd = np.hstack([J, J[:, :1] * 2.0])
    with pytest.raises(NetworkError, match="the stations and the model cannot be separated"):
        direct._solve(Jd, b)


def trilateration_network(seen_by: list[list[int]], truth_pts: np.ndarray,
                          stations: np.ndarray, dead: np.ndarray):
    from app.adjustment.network import Network

    point = np.array([i for i, ks in enumerate(seen_by) for _ in ks], int)
    seg = np.array([k for ks in seen_by for k in ks], int)
    length = np.linalg.norm(truth_pts[point] - stations[seg], axis=1)
    m = len(stations)
    return Network([f"P{i}" for i in range(len(seen_by))], truth_pts + 0.3,
                   [f"S{k}" for k in range(m)], [f"S{k}" for k in range(m)], np.arange(m),
                   point, seg, length - dead[seg], True)


def test_trilaterate_from_known_stations():
    """Points from 4 and from 3 stations: found, with (Σ a aᵀ / σ²)⁻¹; from 2 stations, from
    none (the last point), or from 3 stations in one plane with the point (directions of rank
    2), or 0.1 µm out of that plane (det N / (tr N)³ ~ 1e-14 < 1e-12): NaN. The rule is
    relative: σ of 1e-6 mm or 1000 mm finds the same points."""
    rng = np.random.default_rng(6)
    stations = np.array([[-900.0, -700.0, 0.0], [950.0, -650.0, 0.0], [100.0, 1000.0, 0.0],
                         [50.0, 100.0, 900.0]])
    dead = np.array([100.0, 200.0, 300.0, 400.0])
    truth_pts = np.vstack([rng.uniform(-300, 300, (4, 3)) * [1, 1, 0.5] + [0, 0, 300],
                           [[10.0, 20.0, 0.0], [10.0, 20.0, 1e-4], [0.0, 0.0, 200.0]]])
    seen_by = [[0, 1, 2, 3], [0, 1, 2, 3], [0, 1, 3], [1, 2], [0, 1, 2], [0, 1, 2], []]
    net = trilateration_network(seen_by, truth_pts, stations, dead)
    off = rng.normal(0, 0.5, truth_pts.shape)
    off[4:6] = 0.0  # the two flat ones start where they are (in, and 0.1 µm out of, the plane)
    state = State(truth_pts + off, stations, dead)
    start = state.points.copy()
    sigma = np.full(net.n_observations, 2e-3)
    pts, cov = trilaterate(net, state, sigma)
    assert np.abs(pts[:3] - truth_pts[:3]).max() < 1e-9
    assert np.isnan(pts[3:]).all() and np.isnan(cov[3:]).all()
    for i in range(3):
        a = truth_pts[i] - stations[seen_by[i]]
        a /= np.linalg.norm(a, axis=1)[:, None]
        assert cov[i] == pytest.approx(np.linalg.inv(a.T @ a / 2e-3**2), rel=1e-6)
    assert np.array_equal(state.points, start)  # the state itself not moved
    for s in (1e-6, 1e3):
        again, c = trilaterate(net, state, np.full(net.n_observations, s))
        assert np.abs(again[:3] - truth_pts[:3]).max() < 1e-9, s
        assert np.isnan(again[3:]).all(), s
        assert c[0] == pytest.approx(cov[0] * (s / 2e-3) ** 2, rel=1e-6)
    # one iteration from 0.5 mm off: not yet there
    one, _ = trilaterate(net, state, sigma, iterations=1)
    assert np.abs(one[:3] - truth_pts[:3]).max() > 1e-9


def test_absorbed_on_two_planes():
    """On two Z planes every even order of Z takes the same value on both: the effect of
    EXZ[P2] is a translation along X (the measurement frame's TX0), of EBZ[P2] with the
    reflector offset t = (50, 0, −100) mm (the lever arm of Z, last in the tool chain) the
    constant e_y × t = (−100, 0, −50): TX0 and TZ0."""
    kin = Kinematics(("Y", "X", "Z"), (), TRAVEL, (0.0, 0.0, 0.0))
    grid = np.array([[x, y, z] for x in (300.0, 900.0, 1200.0) for y in (200.0, 800.0)
                     for z in (-800.0, -200.0)])
    t = np.tile([50.0, 0.0, -100.0], (len(grid), 1))
    params = [Parameter("EXZ", 2), Parameter("EBZ", 2), Parameter("EXX", 2),
              Parameter("EYZ", 2)]
    norms = np.ones(4)
    got = absorbed(kin, params, grid, t, norms, np.array([0.0, 1e-12, 1e-12, 2 * RANK_RTOL]))
    assert set(got) == {0, 1, 2}
    assert got[0] == "not separable from the measurement frame's TX0: fixed to 0"
    assert got[1] == ("not separable from the measurement frame's TX0, the measurement "
                      "frame's TZ0: fixed to 0")
    # EXX[P2] is no rigid motion of the points: the dead paths take it
    assert got[2] == ("not separable from the stations' positions and dead paths on these "
                      "observations: fixed to 0")
    # the dead paths' parameter first: the others are still named
    order = [params[2], params[0], params[1]]
    assert absorbed(kin, order, grid, t, np.ones(3), np.zeros(3)) == {
        0: got[2], 1: got[0], 2: got[1]}
    assert absorbed(kin, params, grid, t, np.zeros(4), np.zeros(4)) == {}  # no effect: not
    assert absorbed(kin, params, grid, t, norms, norms) == {}
    assert absorbed(kin, params, grid, t, norms, np.full(4, RANK_RTOL)) != {}
    # squareness: Δx = EB0Z z on two planes is a shear, no rigid motion
    sq = absorbed(kin, [Parameter("EB0Z", 0)], grid, t, np.ones(1), np.zeros(1))
    assert sq == {0: got[2]}
    # a translation along Z: EZZ[P2] (even) on the two planes
    zz = absorbed(kin, [Parameter("EZZ", 2), Parameter("EZZ", 1)], grid, t, np.ones(2),
                  np.array([0.0, 1.0]))
    assert zz == {0: "not separable from the measurement frame's TZ0: fixed to 0"}


@pytest.mark.parametrize("coefficient", [2e-6, 0.5e-6, None])
def test_absorbed_names_frame_terms_by_their_share_of_unit_columns(coefficient):
    """On one X position the squareness EC0Y (Δx = −EC0Y·y) is a rotation of the reflectors:
    the measurement frame's RZ0 (ω × (p + t) = (−y, a, 0), t_y = 0, a = x + t_x) less a·TY0.
    ``absorbed`` names the frame terms by their coefficients with every column scaled to unit
    norm (so that neither a parameter's unit nor a lever arm decides): EC0Y's is
    (‖RZ0‖ / ‖y‖)·RZ0 − (a·√n / ‖y‖)·TY0, TY0 named above 1e-6, not at 0.5e-6 (the reflectors
    1.2 and 0.3 µm from the frame's x = 0), and at a = 500 mm (``None``) as a plain rotation about
    a point off the origin: RZ0 and TY0 both."""
    kin = Kinematics(("Y", "X", "Z"), (), TRAVEL, (0.0, 0.0, 0.0))
    grid = np.array([[300.0, y, z] for y in (200.0, 500.0, 800.0, 1100.0)
                     for z in (-800.0, -500.0, -200.0)])
    y = grid[:, 1]
    a = 500.0 if coefficient is None else coefficient * np.linalg.norm(y) / np.sqrt(len(y))
    t = np.tile([a - 300.0, 0.0, -100.0], (len(grid), 1))
    got = absorbed(kin, [Parameter("EC0Y", 0)], grid, t, np.ones(1), np.zeros(1))
    named = ("the measurement frame's RZ0, the measurement frame's TY0"
             if coefficient != 0.5e-6 else "the measurement frame's RZ0")
    assert got == {0: f"not separable from {named}: fixed to 0"}


def test_two_planes_direct_map_fixes_the_even_z_orders():
    truth = quadratic_machine()
    axes = [np.linspace(200, 1300, 3), np.linspace(200, 1000, 3), np.array([-800.0, -200.0])]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    offs = OFFSETS4[:3]
    p = np.vstack([grid] * len(offs))
    t = np.vstack([np.tile(o, (len(grid), 1)) for o in offs])
    net, _ = network(truth, p, t, noise=1.0, seed=8)
    d = identify_direct(_kin(truth), net, p, t, 2, OPTIONS)
    assert d.map.fixed["EXZ[P2]"] == "not separable from the measurement frame's TX0: fixed to 0"
    assert d.map.fixed["EYZ[P2]"] == "not separable from the measurement frame's TY0: fixed to 0"
    assert "EXZ[P2]" not in [q.label for q in d.map.params]


def test_reject_removes_a_blunder_and_re_solves_the_same_way():
    """--reject: a 50 σ blunder on one distance is removed and the result is the direct map of
    the network without that reading, computed with the same kinematics, points, degree and
    options (exactly: the same arithmetic)."""
    truth = quadratic_machine()
    p, t = small_geometry()
    net, _ = network(truth, p, t, noise=1.0, seed=4)
    kin = _kin(truth)
    reject = dataclasses.replace(OPTIONS, reject=True)
    clean = identify_direct(kin, net, p, t, 2, reject)
    assert clean.rejected == []
    j = 17
    observed = net.observed.copy()
    observed[j] += 50 * clean.sigma[j]
    bad = dataclasses.replace(net, observed=observed)
    d = identify_direct(kin, bad, p, t, 2, reject)
    assert [(r["station"], r["point"]) for r in d.rejected] == [
        (net.station_ids[net.obs_station[j]], net.point_ids[net.obs_point[j]])]
    without = identify_direct(kin, bad.subset(np.arange(net.n_observations) != j), p, t, 2,
                              OPTIONS)
    assert d.network.n_observations == net.n_observations - 1
    assert np.array_equal(d.map.coef, without.map.coef)
    assert np.array_equal(d.map.cov, without.map.cov)
    assert d.map.degree == 2 and d.map.kinematics == kin


def angles_network():
    """The quadratic machine at 3 offsets seen by STATIONS that observe angles too (1"
    noise, turned orientations): (truth, nominal p, offsets t, network)."""
    from app.adjustment.model import ARCSEC

    truth = quadratic_machine()
    p, t = small_geometry(3, OFFSETS4[:3])
    ids = [f"P{i:03d}" for i in range(len(p))]
    actual = np.vstack([truth.actual(p[i:i + 1], t[i]) for i in range(len(p))])
    rng = np.random.default_rng(4)
    sim = _build("direct-angles", SIM, ids, np.zeros(len(p), int), p, p + t, actual, STATIONS,
                 DEAD, rng, orientations=rng.normal(0, 0.3, (len(STATIONS), 3)),
                 angle_stations=np.ones(len(STATIONS), bool), sigma_angle=ARCSEC)
    return truth, p, t, sim.network()


def test_weights_reach_the_sigma():
    """Range and angle weights divide the instrument σ (app.adjustment.model.sigma_model): the
    direct map weighs the readings as the network solve does."""
    from app.adjustment import adjust

    truth, p, t, net = angles_network()
    options = SolveOptions(sigma_offset=1e-4, sigma_ppm=0.15, sigma_angle=1.0,
                           range_weight=0.8, angle_weight=0.5)
    d = identify_direct(_kin(truth), net, p, t, 2, options)
    plain = identify_direct(_kin(truth), net, p, t, 2, dataclasses.replace(
        options, range_weight=1.0, angle_weight=1.0))
    dist = net.obs_kind == DISTANCE
    assert d.sigma[dist] == pytest.approx(plain.sigma[dist] / 0.8, rel=1e-12)
    assert d.sigma[~dist] == pytest.approx(plain.sigma[~dist] / 0.5, rel=1e-12)
    res = adjust(net, options)
    assert d.sigma == pytest.approx(res.sigma, rel=1e-6)


def test_the_largest_correction_counts_points_stations_and_turns(monkeypatch):
    """The iteration's size: the largest move of a reflector (A dθ), of a station position or
    dead path, and of an orientation × the network's rms size sqrt(mean |nominal − centre|²)
    (a turn of the stations moves points that far), mm: one iteration with a given step
    reports it in its refusal."""
    from app.adjustment.layout import Layout
    from app.errormap.model import design

    truth, p, t, net = angles_network()
    layout = Layout.of(net)
    first_turn, first_dead = int(layout.rotation[0]), int(layout.dead_path[0])
    assert first_dead == first_turn + 3 * len(STATIONS)  # right after the last turns
    size = float(np.sqrt(np.mean(np.sum((net.nominal - net.nominal.mean(axis=0)) ** 2,
                                        axis=1))))
    options = SolveOptions(sigma_offset=1e-4, sigma_ppm=0.15, sigma_angle=1.0,
                           max_iterations=1, tolerance=1e-12)
    kin = _kin(truth)
    params = parameters(2, frame=False, kin=kin)
    column = params.index(Parameter("EXX", 1))
    A = design(kin, params, p, t)

    def run(where: str, value: float) -> str:
        def step(J, b):
            x = np.zeros(J.shape[1])
            P = J.shape[1] - layout.q
            x[{"turn": P + first_turn, "dead": P + first_dead, "model": column,
               "position": P + 4}[where]] = value
            return x

        monkeypatch.setattr(direct, "_solve", step)
        with pytest.raises(NetworkError) as info:
            identify_direct(kin, net, p, t, 2, options)
        return str(info.value)

    want = {"turn": size * 1e-4, "dead": 2e-4, "position": 3e-4,
            "model": float(np.abs(A[:, :, column]).max() * 1e-3)}
    for where, value in (("turn", 1e-4), ("dead", 2e-4), ("position", 3e-4), ("model", 1e-3)):
        assert run(where, value) == (
            "the direct adjustment did not converge in 1 iterations (last correction "
            f"{want[where]:.3g} mm > 1e-12 mm)"), where


@pytest.mark.parametrize(("shift_mm", "refused"), [(0.9e-6, False), (1.1e-6, True),
                                                   (4e-3, True), (np.nan, True)])
def test_the_nominal_must_be_commanded_plus_offset_to_a_nanometre(shift_mm, refused) -> None:
    """``net.nominal`` against ``commanded + offset``: absolute 1e-6 mm on every coordinate
    (direct.NOMINAL_TOLERANCE_MM). 4 µm on X at 1550 mm passed np.allclose's default rtol
    (1e-5 · 1550 = 15.5 µm) and went into the measured errors (session 10)."""
    truth = quadratic_machine()
    p, t = small_geometry(2, OFFSETS4[:3])
    net, _ = network(truth, p, t, noise=0.0)
    i = int(np.argmax(np.abs(p + t)[:, 0]))
    assert abs((p + t)[i, 0]) == 1550.0
    nominal = net.nominal.copy()
    nominal[i, 0] += shift_mm
    moved = dataclasses.replace(net, nominal=nominal)
    if refused:
        with pytest.raises(ValueError) as exc:
            identify_direct(_kin(truth), moved, p, t, 2)
        assert str(exc.value) == (
            f"net.nominal must be commanded + offset: point {net.point_ids[i]} is "
            f"{abs(shift_mm):.3g} mm off (tolerance 1e-06 mm; 1 point(s))")
    else:
        identify_direct(_kin(truth), moved, p, t, 2)
    n = len(p)
    with pytest.raises(ValueError, match=rf"^commanded \+ offset has shape \({n - 1}, 3\), net\."
                                         rf"nominal \({n}, 3\): one row per point of the network$"):
        identify_direct(_kin(truth), net, p[1:], t[1:], 2)
