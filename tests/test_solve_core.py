"""The network adjustment (app/adjustment/solve.py) of small hand-built networks against a dense
solution written here with numpy: Gauss-Newton on the whitened residuals with a Jacobian by
central differences of ``model.residuals`` (tests/helpers_small_networks.py), the datum as the
inner constraints Gᵀ (p − p_nominal) = 0 on the points (G the rigid motions of the nominal
points about their centroid, DESIGN.md) through the bordered normal equations, and the cofactor
matrix as the top-left block of their inverse. Fast (a few CPU-seconds, no subprocess), so
mutation testing can run it for every mutant (docs/testing.md)."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest
from helpers_small_networks import STATIONS, build, dense_jacobian_by_differences, seen_by_all
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from app.adjustment.model import ARCSEC, State, ranges, residuals, rigid_motion_basis
from app.adjustment.network import DATUM_DEFECT, DISTANCE, Network, NetworkError
from app.adjustment.solve import Instrument, SolveOptions, adjust
from app.adjustment.start import self_calibrate
from app.adjustment.statistics import BAARDA_CRITICAL


def dense_solution(net: Network, start: State, sigma: np.ndarray, iterations: int = 8):
    """(state, Q) minimising Σ (v/σ)² with Gᵀ (p − p_nominal) = 0; Q the cofactor of all
    unknowns (points, stations, orientations, dead paths), mm²."""
    n3 = 3 * net.n_points
    centre = net.nominal.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((net.nominal - centre) ** 2, axis=1))))
    G = rigid_motion_basis(net.nominal, centre, scale).reshape(n3, 6)
    state = start.copy()
    oriented = np.flatnonzero(net.station_angles)
    for _ in range(iterations):
        J = dense_jacobian_by_differences(net, state, sigma)
        f = residuals(net, state) / sigma
        C = np.zeros((J.shape[1], 6))
        C[:n3] = G
        K = np.block([[J.T @ J, C], [C.T, np.zeros((6, 6))]])
        h = -G.T @ (state.points - net.nominal).ravel()
        delta = np.linalg.solve(K, np.concatenate([-J.T @ f, h]))[: J.shape[1]]
        state.points += delta[:n3].reshape(-1, 3)
        m3 = 3 * net.n_stations
        state.stations += delta[n3: n3 + m3].reshape(-1, 3)
        at = n3 + m3
        for k in oriented:
            state.orientation[k] = Rotation.from_rotvec(delta[at: at + 3]).as_matrix() \
                @ state.orientation[k]
            at += 3
        if net.relative:
            state.dead_path += delta[at:]
    J = dense_jacobian_by_differences(net, state, sigma)
    C = np.zeros((J.shape[1], 6))
    C[:n3] = G
    K = np.block([[J.T @ J, C], [C.T, np.zeros((6, 6))]])
    Q = np.linalg.inv(K)[: J.shape[1], : J.shape[1]]
    return state, Q


@pytest.mark.parametrize("solver", ["sparse", "svd"])
@pytest.mark.parametrize("angles", [False, True], ids=["distances", "with-angles"])
def test_adjustment_is_the_dense_constrained_least_squares_solution(angles: bool,
                                                                    solver: str) -> None:
    net, truth = build(angles)
    # svd: a threshold below the smallest non-datum singular value (condition ~800 here, and
    # the default 1e-3 drops one more: test_the_svd_threshold_truncates_and_warns)
    result = adjust(net, SolveOptions(solver=solver, svd_threshold=1e-6))
    assert result.dropped_singular_values == (DATUM_DEFECT if solver == "svd" else None)
    assert not any("truncated" in w for w in result.warnings)
    # start the dense solution from the truth (not from the solver's start)
    start = State(truth.copy(), STATIONS.copy(), np.zeros(net.n_segments))
    if net.relative:
        start.dead_path[:] = np.bincount(
            net.obs_segment[net.obs_kind == DISTANCE],
            weights=(ranges(net, start) - net.observed)[net.obs_kind == DISTANCE],
            minlength=net.n_segments) / np.bincount(net.obs_segment[net.obs_kind == DISTANCE],
                                                    minlength=net.n_segments)
    state, Q = dense_solution(net, start, result.sigma)
    np.testing.assert_allclose(result.state.points, state.points, atol=1e-8)
    np.testing.assert_allclose(result.state.stations, state.stations, atol=1e-7)
    np.testing.assert_allclose(result.state.dead_path, state.dead_path, atol=1e-7)
    np.testing.assert_allclose(result.state.orientation, state.orientation, atol=1e-10)
    # the datum: no net translation or rotation of the deviations against nominal
    centre = net.nominal.mean(axis=0)
    G = rigid_motion_basis(net.nominal, centre, 1.0).reshape(-1, 6)
    assert np.abs(G.T @ result.correction.ravel()).max() < 1e-9
    # the cofactor, scaled by the covariance factor
    n3, q = 3 * net.n_points, Q.shape[0] - 3 * net.n_points
    s = result.covariance_scale
    blocks = np.stack([Q[3 * i: 3 * i + 3, 3 * i: 3 * i + 3] for i in range(net.n_points)])
    np.testing.assert_allclose(result.cov_points, blocks * s, rtol=1e-6, atol=1e-14)
    assert result.cov_stations.shape == (q, q)
    np.testing.assert_allclose(result.cov_stations, Q[n3:, n3:] * s, rtol=1e-6,
                               atol=1e-6 * np.abs(Q[n3:, n3:]).max() * s)
    # the global test, the rank
    rank = Q.shape[0] - DATUM_DEFECT
    assert result.rank == rank
    assert result.test.dof == net.n_observations - rank
    chi2_value = float(np.sum((result.residual / result.sigma) ** 2))
    assert result.test.chi2 == pytest.approx(chi2_value, rel=1e-9)
    assert result.converged and result.solver == solver
    assert result.iterations >= 2
    assert result.message == (f"converged in {result.iterations} iterations (largest last "
                              "correction < 1e-09 mm)")
    # both solvers' redundancy numbers: 1 - diag(J J⁺) of the dense Jacobian
    J = dense_jacobian_by_differences(net, state, result.sigma)
    np.testing.assert_allclose(result.redundancy, 1 - np.diag(J @ np.linalg.pinv(J, rcond=1e-8)),
                               atol=1e-7)


def test_the_svd_threshold_truncates_and_warns() -> None:
    net, _ = build(False)
    result = adjust(net, SolveOptions(solver="svd"))  # eps = 1e-3 max(s): one more dropped
    assert result.dropped_singular_values == DATUM_DEFECT + 1
    assert result.rank == net.n_unknowns - DATUM_DEFECT - 1
    assert result.test.dof == net.n_observations - result.rank
    assert ("truncated SVD dropped 7 singular values, 1 beyond the 6 of the datum (eps = "
            "0.001 max(s)): the solution and its covariance are biased") in result.warnings
    kept = adjust(net, SolveOptions(solver="svd", svd_threshold=1e-6))
    assert 1e3 < kept.condition_number < 1e6  # why 1e-3 cuts one (~1700) and 1e-6 none
    assert kept.rank == net.n_unknowns - DATUM_DEFECT


def test_residuals_are_computed_minus_observed_at_the_solution() -> None:
    net, _ = build(False)
    result = adjust(net)
    st = result.state
    computed = np.linalg.norm(st.points[net.obs_point] - st.stations[net.obs_station], axis=1) \
        - st.dead_path[net.obs_segment]
    np.testing.assert_allclose(result.residual, computed - net.observed, atol=1e-12)
    np.testing.assert_allclose(result.correction, st.points - net.nominal, atol=0)


def test_sigma_is_offset_plus_ppm_of_the_range_divided_by_the_weight() -> None:
    net, _ = build(True)
    opts = SolveOptions(sigma_offset=2e-3, sigma_ppm=3.0, sigma_angle=2.0, range_weight=0.5,
                        angle_weight=0.25)
    result = adjust(net, opts)
    dist = net.obs_kind == DISTANCE
    rng = ranges(net, self_calibrate(net))[dist]  # σ is set once, at the start (eq. 9-13)
    assert np.abs(rng - ranges(net, result.state)[dist]).max() > 0.1  # not the solution
    np.testing.assert_allclose(result.sigma[dist], (2e-3 + 3.0e-6 * rng) / 0.5, rtol=1e-6)
    np.testing.assert_allclose(result.sigma[~dist], 2.0 * ARCSEC / 0.25, rtol=1e-12)


def test_a_station_instrument_sets_its_own_sigmas() -> None:
    net, _ = build(False)
    inst = {"S3": Instrument(sigma_offset=5e-3, sigma_ppm=0.0, sigma_angle=1.0)}
    result = adjust(net, SolveOptions(sigma_offset=1e-4, sigma_ppm=0.0, instruments=inst))
    at_s3 = net.obs_station == 2
    np.testing.assert_allclose(result.sigma[at_s3], 5e-3, rtol=1e-12)
    np.testing.assert_allclose(result.sigma[~at_s3], 1e-4, rtol=1e-12)


def test_too_optimistic_sigma_scales_the_covariance_and_flags_by_pope() -> None:
    net, _ = build(False)
    good = adjust(net)
    bad = adjust(net, SolveOptions(sigma_offset=1e-5, sigma_ppm=0.0))
    assert good.test.passed and good.covariance_scale == 1.0
    assert not bad.test.passed
    s0 = bad.test.sigma0
    assert s0 > 5 and bad.covariance_scale == pytest.approx(s0**2, rel=1e-12)
    assert bad.test.chi2 > chi2.ppf(0.975, bad.test.dof)
    w = bad.normalized_residual
    np.testing.assert_array_equal(bad.flagged, np.abs(w) / s0 > BAARDA_CRITICAL)
    # the same points, the same cofactor shape: the covariance is σ0² times the a-priori one
    # of this weighting (equal σ: the cofactor of σ = 1e-5 is (1e-5)² times that of unit σ)
    unit = adjust(net, SolveOptions(sigma_offset=1.0, sigma_ppm=0.0))
    np.testing.assert_allclose(bad.cov_points, unit.cov_points * 1e-10 * s0**2, rtol=1e-6)
    np.testing.assert_allclose(bad.cov_stations, unit.cov_stations * 1e-10 * s0**2, rtol=1e-5,
                               atol=1e-6 * np.abs(bad.cov_stations).max())
    np.testing.assert_allclose(bad.state.points, unit.state.points, atol=1e-9)
    assert any("sigma0" in w for w in bad.warnings)


@pytest.mark.parametrize("angles", [False, True], ids=["distances", "with-angles"])
def test_svd_condition_number_is_that_of_the_jacobian_with_orientations_at_network_size(
        angles: bool) -> None:
    """eq. 17 compares like with like: the orientation columns (rad) are multiplied by the
    network's size, the rms distance of the nominal points from their centroid (mm); the
    condition number is s_max / s_min of the non-datum singular values of that matrix."""
    net, _ = build(angles)
    result = adjust(net, SolveOptions(solver="svd", svd_threshold=1e-6))
    J = dense_jacobian_by_differences(net, result.state, result.sigma)
    centre = net.nominal.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((net.nominal - centre) ** 2, axis=1))))
    D = np.ones(J.shape[1])
    at = 3 * net.n_points + 3 * net.n_stations
    D[at: at + 3 * net.n_oriented] = 1.0 / scale
    s = np.linalg.svd(J * D, compute_uv=False)
    assert result.condition_number == pytest.approx(s[0] / s[-DATUM_DEFECT - 1], rel=1e-6)
    if angles:  # the unscaled matrix would differ by orders of magnitude
        s1 = np.linalg.svd(J, compute_uv=False)
        assert not s1[0] / s1[-DATUM_DEFECT - 1] == pytest.approx(result.condition_number,
                                                                   rel=0.01)


def with_one_reading_segment(net: Network, relative: bool = True) -> tuple[Network, int]:
    """``net`` with station S4's reading of its first point moved to a new segment S4b (a
    re-home right after its first stop), 37.5 mm shorter (the new dead path)."""
    j = int(np.flatnonzero((net.obs_station == 3) & (net.obs_kind == DISTANCE))[0])
    obs_segment = net.obs_segment.copy()
    obs_segment[j] = net.n_segments
    observed = net.observed.copy()
    observed[j] -= 37.5 if relative else 0.0
    rows = np.arange(net.n_observations) + 10  # file lines
    return Network(net.point_ids, net.nominal, net.station_ids, [*net.segment_ids, "S4b"],
                   np.append(net.segment_station, 3), net.obs_point, obs_segment, observed,
                   relative, obs_rows=rows, obs_kind=net.obs_kind), j


@pytest.mark.parametrize("angles", [False, True], ids=["distances", "with-angles"])
def test_a_segment_of_one_reading_is_left_out_with_a_note(angles: bool) -> None:
    net, _ = build(angles)
    one, j = with_one_reading_segment(net)
    result = adjust(one)
    assert result.warnings[0] == (
        f"segment S4b has one reading (line {j + 10}, point {net.point_ids[net.obs_point[j]]}): "
        "its dead path absorbs it, so it is left out")
    assert result.network.segment_ids == net.segment_ids
    assert result.network.n_observations == net.n_observations - 1
    # the rest is the network without that reading, solved
    keep = np.arange(net.n_observations) != j
    np.testing.assert_allclose(result.state.points, adjust(net.subset(keep)).state.points,
                               atol=1e-9)


def test_absolute_distances_keep_a_segment_of_one_reading() -> None:
    net, truth = build(False)
    diff = truth[net.obs_point] - STATIONS[net.obs_station]
    absolute = Network(net.point_ids, net.nominal, net.station_ids, net.segment_ids,
                       net.segment_station, net.obs_point, net.obs_segment,
                       np.linalg.norm(diff, axis=1) + 1e-4 * np.sin(np.arange(len(diff))),
                       False)
    one, _ = with_one_reading_segment(absolute, relative=False)
    result = adjust(one)
    assert not any("one reading" in w for w in result.warnings)
    assert result.network.n_segments == net.n_segments + 1
    assert result.network.n_observations == net.n_observations
    assert np.all(result.state.dead_path == 0.0)


def test_weighed_out_angles_are_dropped_with_their_orientation_unknowns() -> None:
    net, _ = build(True)
    dist = net.obs_kind == DISTANCE
    assert (~dist).sum() == 2 * 16 and net.n_oriented == 1
    plain = adjust(replace(net.subset(dist), station_angles=np.zeros(6, dtype=bool)))
    by_weight = adjust(net, SolveOptions(angle_weight=0.0))
    by_station = adjust(net, SolveOptions(instruments={
        "S1": Instrument(sigma_offset=1e-4, sigma_ppm=0.15, sigma_angle=1.0, use_angles=False)}))
    for result in (by_weight, by_station):
        assert np.all(result.network.obs_kind == DISTANCE)
        assert result.network.n_observations == dist.sum()
        assert not result.network.station_angles.any()
        assert result.network.n_unknowns == net.n_unknowns - 3
        assert result.cov_stations.shape == plain.cov_stations.shape
        np.testing.assert_allclose(result.state.points, plain.state.points, atol=1e-10)
    kept = adjust(net)  # the angles count: a different solution
    assert kept.network.n_observations == net.n_observations and kept.network.n_oriented == 1
    assert np.abs(kept.state.points - plain.state.points).max() > 1e-6


@pytest.mark.parametrize("solver", ["sparse", "svd"])
def test_the_sparse_solver_runs_blas_on_one_thread(solver: str, monkeypatch) -> None:
    """Its products are tall-skinny (~40 columns): one thread is as fast and immune to
    OpenBLAS's collapse on shared cores; the dense SVD keeps the caller's threads."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import app.adjustment.solve as solve
    seen = []
    inner = solve._adjust_with_rejection

    def spy(net, options):
        seen.append(sorted({i["num_threads"] for i in threadpool_info()
                            if i["user_api"] == "blas"}))
        return inner(net, options)

    monkeypatch.setattr(solve, "_adjust_with_rejection", spy)
    net, _ = build(False)
    with threadpool_limits(limits=2, user_api="blas"):
        outside = sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
        solve.adjust(net, SolveOptions(solver=solver, svd_threshold=1e-6))
    if outside == [1]:
        pytest.skip("this BLAS runs one thread only")
    assert seen == [[1] if solver == "sparse" else outside]


@pytest.mark.parametrize("solver", ["sparse", "svd"])
def test_reject_removes_a_blunder_and_solves_the_rest(solver: str) -> None:
    net, _ = build(False)
    j = int(np.flatnonzero((net.obs_point == 0) & (net.obs_station == 2))[0])  # seen by 6
    observed = net.observed.copy()
    observed[j] += 0.05  # 200 σ
    blunder = replace(net, observed=observed)
    opts = SolveOptions(solver=solver, svd_threshold=1e-6)
    assert adjust(blunder, opts).flagged[j]
    cleaned = adjust(blunder, replace(opts, reject=True))
    assert [(r["station"], r["point"]) for r in cleaned.rejected] == [("S3", "P0")]
    assert cleaned.network.n_observations == net.n_observations - 1
    assert cleaned.solver == solver
    keep = np.arange(net.n_observations) != j
    np.testing.assert_allclose(cleaned.state.points, adjust(net.subset(keep), opts).state.points,
                               atol=1e-9)


def test_an_unknown_solver_is_named() -> None:
    net, _ = build(False)
    with pytest.raises(ValueError, match=r"^unknown solver 'dense'$"):
        adjust(net, SolveOptions(solver="dense"))


def test_an_adjustment_that_has_not_converged_is_refused_not_returned() -> None:
    net, _ = build(False)
    iterations = adjust(net).iterations
    assert iterations >= 2
    with pytest.raises(NetworkError, match=r"did not converge in 1 iterations \(last correction "
                       r"[0-9.e+-]+ mm > 1e-09 mm\)"):
        adjust(net, SolveOptions(max_iterations=1))
    assert adjust(net, SolveOptions(max_iterations=iterations)).iterations == iterations
    with pytest.raises(NetworkError, match=f"did not converge in {iterations - 1} iterations"):
        adjust(net, SolveOptions(max_iterations=iterations - 1))


def test_the_iteration_count_is_the_number_of_gauss_newton_steps(monkeypatch) -> None:
    """One linearization per step and one at the solution for the statistics."""
    import app.adjustment.solve as solve
    calls = []
    inner = solve.linearize
    monkeypatch.setattr(solve, "linearize", lambda *a: calls.append(1) or inner(*a))
    net, _ = build(False)
    result = solve.adjust(net)
    assert len(calls) == result.iterations + 1


@pytest.mark.parametrize("solver", ["sparse", "svd"])
def test_four_stations_at_one_height_are_refused_as_weak_geometry(solver: str) -> None:
    """Coplanar stations with relative distances leave the network undetermined beyond the
    datum: the Jacobian at the truth (central differences, not the solver's) has more than 6
    null directions, while lifting one station out of the plane leaves exactly the 6."""
    def null_directions(stations: np.ndarray) -> int:
        net, truth, dead = seen_by_all(stations)
        J = dense_jacobian_by_differences(net, State(truth.copy(), stations.copy(), dead.copy()),
                                          np.full(net.n_observations, 1e-4))
        s = np.linalg.svd(J, compute_uv=False)
        return J.shape[1] - int(np.sum(s > 1e-7 * s[0]))

    flat = STATIONS[:4].copy()
    flat[:, 2] = 400.0
    lifted = flat.copy()
    lifted[3, 2] = 900.0
    assert null_directions(flat) > DATUM_DEFECT
    assert null_directions(lifted) == DATUM_DEFECT
    assert adjust(seen_by_all(lifted)[0], SolveOptions(solver=solver)).converged
    with pytest.raises(NetworkError, match=(
            r"^degenerate layout: the 4 stations \(S1, S2, S3, S4\) are all at one height "
            r"\(out-of-plane spread [0-9.]+ mm\): 1 rank defect\(s\) beyond the 6 of the datum "
            r"\(4 stations in one plane leave 2 direction\(s\) undetermined\); move at least one "
            r"station out of that plane$")):
        adjust(seen_by_all(flat)[0], SolveOptions(solver=solver))


def test_a_correction_beyond_a_metre_is_refused_as_divergence(monkeypatch) -> None:
    """A start outside the linear region (every station 100 times too close to the origin): the
    first Gauss-Newton step, written out here as the bordered normal equations with the
    Jacobian by central differences, is larger than DIVERGED_MM (1 m); the refusal names the
    iteration and that step's largest component."""
    import app.adjustment.solve as solve

    net, _ = build(False)
    start = State(net.nominal.copy(), STATIONS / 100, np.zeros(net.n_segments))
    monkeypatch.setattr(solve, "self_calibrate", lambda _net: start.copy())
    sigma = 1e-4 + 0.15e-6 * ranges(net, start)  # the default instrument, σ = offset + ppm R
    J = dense_jacobian_by_differences(net, start, sigma)
    n3 = 3 * net.n_points
    centre = net.nominal.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((net.nominal - centre) ** 2, axis=1))))
    C = np.zeros((J.shape[1], 6))
    C[:n3] = rigid_motion_basis(net.nominal, centre, scale).reshape(n3, 6)
    K = np.block([[J.T @ J, C], [C.T, np.zeros((6, 6))]])
    f = residuals(net, start) / sigma
    delta = np.linalg.solve(K, np.concatenate([-J.T @ f, np.zeros(6)]))[: J.shape[1]]
    largest = float(np.abs(delta).max())
    assert largest > solve.DIVERGED_MM
    text = f"the adjustment diverged at iteration 1 (correction of {largest:.3g} mm)"
    with pytest.raises(NetworkError, match=f"^{re.escape(text)}$"):
        solve.adjust(net)


def test_the_flat_layout_warning_states_the_largest_scaled_point_uncertainty() -> None:
    """Stations squeezed to a tenth of their height spread (flatness ~0.03 < 0.1), with too
    optimistic σ (covariance scaled by σ0² ~ 270): the warning's max u is √(max trace) of the
    returned (scaled) point covariances, in µm; flatness and spread from the SVD of the
    adjusted stations about their centroid."""
    import helpers_small_networks

    squeezed = STATIONS.copy()
    z0 = squeezed[:, 2].mean()
    squeezed[:, 2] = z0 + 0.1 * (squeezed[:, 2] - z0)
    saved = helpers_small_networks.STATIONS
    helpers_small_networks.STATIONS = squeezed
    try:
        net, _ = build(False)
    finally:
        helpers_small_networks.STATIONS = saved
    result = adjust(net, SolveOptions(sigma_offset=1e-5, sigma_ppm=0.0))
    assert result.covariance_scale > 100
    u = np.sqrt(max(np.trace(c) for c in result.cov_points))
    assert 1e-3 < u < 1e-2  # mm: a few µm, the a-priori one a tenth of it
    s = np.linalg.svd(result.state.stations - result.state.stations.mean(axis=0),
                      compute_uv=False)
    assert s[-1] / s[0] < 0.1
    assert result.warnings[-1] == (
        f"weak layout: the 6 stations (S1, S2, S3, S4, S5, S6) lie nearly in one plane "
        f"(flatness {s[-1] / s[0]:.2g} < 0.1, out-of-plane spread {s[-1] / np.sqrt(6):.3g} mm): "
        "the point uncertainty grows as they near the plane (6 or more in one plane stay "
        f"determined, weakly, while not on one circle or ellipse) (max u = {u * 1e3:.1f} µm); "
        "move at least one station out of that plane")


@pytest.mark.parametrize("case", ["a station largest", "an orientation largest"])
def test_the_largest_correction_counts_orientations_at_the_network_size(case: str) -> None:
    """Points, station positions and dead paths in mm as they are; the orientation (rad) times
    the network's size: hand-set corrections on the layout of the network with angles (S1's
    orientation columns 18..20, then the 7 dead paths)."""
    from app.adjustment.layout import Layout
    from app.adjustment.solve import _largest_correction

    net, _ = build(True)
    cols = Layout.of(net)
    assert list(cols.rotation) == [18, -1, -1, -1, -1, -1] and cols.dead_path[0] == 21
    delta_p = np.zeros((net.n_points, 3))
    delta_p[3, 1] = -1e-3
    delta_s = np.zeros(cols.q)
    delta_s[[19, 20]] = [2e-7, -1e-5]  # rad: 4e-3 mm at 400 mm
    delta_s[21] = 3e-3  # S1's dead path, the column after its orientation
    delta_s[7] = 5e-3 if case == "a station largest" else -2e-3  # S3's y
    expected = 5e-3 if case == "a station largest" else 400.0 * 1e-5
    assert _largest_correction(delta_p, delta_s, cols, 400.0) == pytest.approx(expected,
                                                                             rel=1e-12)
