"""The adjustment held against independent truth: the seed-000 simulation with known errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import chdtri

from app.adjustment import DATUM_DEFECT, Network, NetworkError, SolveOptions, adjust
from app.simulation import seed000

ONE_HEIGHT = np.array([[100, 150, -1100], [1700, 250, -1100], [1600, 1250, -1100],
                       [150, 1250, -1100], [1000, -50, -1100.0]])


def rigid_residual(delta: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    """``delta`` (n, 3) minus its least-squares infinitesimal rigid motion about the centroid.

    Written here from scratch (not the library's basis) so that the test is independent.
    """
    r = nominal - nominal.mean(axis=0)
    rows = []
    for x, y, z in r:
        rows += [[1, 0, 0, 0, z, -y], [0, 1, 0, -z, 0, x], [0, 0, 1, y, -x, 0]]
    A = np.array(rows, dtype=float)
    theta, *_ = np.linalg.lstsq(A, delta.ravel(), rcond=None)
    return (delta.ravel() - A @ theta).reshape(-1, 3)


@pytest.mark.parametrize("solver", ["sparse", "svd"])
@pytest.mark.parametrize("relative", [True, False])
def test_noise_free_recovered_below_a_nanometre(solver: str, relative: bool) -> None:
    sim = seed000(noise=0.0, relative=relative)
    result = adjust(sim.network(), SolveOptions(solver=solver))
    assert result.converged and result.iterations <= 10
    error = rigid_residual(result.correction - sim.true_correction, sim.nominal)
    assert np.abs(error).max() < 1e-6  # mm: 1 nm
    # the stations and dead paths too (same rigid motion is not removed there: compare ranges)
    if relative:  # dead paths are datum-free
        assert np.abs(result.state.dead_path - sim.dead_path).max() < 1e-9


def test_inner_constraint_datum_holds() -> None:
    sim = seed000(seed=3)
    result = adjust(sim.network())
    d = result.correction
    r = sim.nominal - sim.nominal.mean(axis=0)
    assert np.abs(d.sum(axis=0)).max() < 1e-9
    assert np.abs(np.cross(r, d).sum(axis=0)).max() < 1e-6  # mm^2 over ~36 points of ~300 mm


RUNS = 300  # Monte Carlo draws of the seed-000 noise


def chi2_ratio_bounds(dof: int, alpha: float) -> tuple[float, float]:
    """Two-sided (1 − alpha) interval of sqrt(χ²_dof / dof): the RMS of dof standard normals."""
    return (float(np.sqrt(chdtri(dof, 1 - alpha / 2) / dof)),
            float(np.sqrt(chdtri(dof, alpha / 2) / dof)))


def test_monte_carlo_error_agrees_with_reported_uncertainty() -> None:
    """300 noise draws: the scatter of every point coordinate about the truth against the
    analytic (a-priori) u of the same run, and the global test's rejection rate.

    If u is right and the errors are normal, mean over runs of (e/u)² is χ²_300/300 for each of
    the K = 108 point coordinates (runs are independent; coordinates may correlate). Limits, each
    with a false-failure rate ≤ 0.1 % for the whole test:
    - per coordinate: the two-sided α = 0.001/K interval of sqrt(χ²_300/300), Bonferroni over K
      (valid whatever the correlation): 0.82 … 1.19 (u wrong by 20 % fails);
    - all coordinates pooled: the α = 0.001 interval of one coordinate (the pooled mean of K
      correlated χ²_300/300 varies at most as much as one): 0.87 … 1.14;
    - per point u = sqrt(ux² + uy² + uz²): each draw (e_tot/u)² is a weighted sum of χ²_1 with mean
      1, whose tails are at most those of χ²_1, so the coordinate interval is conservative;
    - global χ² test (95 %, two-sided): rejections in 300 runs are Binomial(300, 0.05); 4 … 30
      holds with probability 0.9997.
    The a-priori u (the covariance before any σ0² scaling) is the analytic one the scatter must
    match; a run that fails the global test only scales it. Checked on 8 further blocks of 300
    seeds (300–2699): per-coordinate ratios 0.875 … 1.149, pooled 0.964 … 1.014, totals 0.909 …
    1.084, 12 … 19 rejections: all inside.
    """
    errors, u, rejected = [], [], 0
    for seed in range(RUNS):
        sim = seed000(seed=seed)
        result = adjust(sim.network())
        # truth in the same datum: remove the rigid part of (true - nominal) as the constraint does
        truth = rigid_residual(sim.true_correction, sim.nominal)
        errors.append(result.correction - truth)
        u.append(result.point_uncertainty / np.sqrt(result.covariance_scale))
        rejected += not result.test.passed
    errors, u = np.asarray(errors), np.asarray(u)  # (runs, n, 3), (runs, n, 4)
    k = errors.shape[1] * 3
    lo, hi = chi2_ratio_bounds(RUNS, 0.001 / k)
    ratio = np.sqrt(np.mean((errors / u[:, :, :3]) ** 2, axis=0))  # (n, 3)
    assert np.all((ratio > lo) & (ratio < hi)), (ratio.min(), ratio.max(), lo, hi)
    lo1, hi1 = chi2_ratio_bounds(RUNS, 0.001)
    pooled = np.sqrt(np.mean(ratio**2))
    assert lo1 < pooled < hi1, pooled
    total = np.sqrt(np.mean(np.sum(errors**2, axis=2) / u[:, :, 3] ** 2, axis=0))  # (n,)
    assert np.all((total > lo) & (total < hi)), (total.min(), total.max())
    assert 4 <= rejected <= 30, rejected


def test_sigma0_and_global_test_follow_the_noise() -> None:
    passed = [adjust(seed000(seed=s).network()).test.passed for s in range(40)]
    assert sum(passed) >= 33  # 95 % test: P(Binomial(40, 0.95) ≤ 32) = 0.07 %
    result = adjust(seed000(seed=1).network(), SolveOptions(sigma_offset=1e-5, sigma_ppm=0.015))
    assert not result.test.passed and result.test.sigma0 > 5
    assert result.covariance_scale == pytest.approx(result.test.sigma0**2)
    assert any("sigma0" in w for w in result.warnings)


def plane_means(correction: np.ndarray) -> np.ndarray:
    return np.array([correction[12 * k: 12 * k + 12].mean(axis=0) for k in range(3)])


@pytest.mark.parametrize("amplitude", [0.005, 0.05])
def test_square_wave_sign_pattern_and_amplitude(amplitude: float) -> None:
    with_wave = adjust(seed000(square_wave_mm=amplitude, seed=7).network())
    means = plane_means(with_wave.correction)
    signs = np.sign(means)
    if amplitude == 0.05:  # dominant over the CMM's own few-µm error (seed 000, Fig. 6)
        np.testing.assert_array_equal(signs, [[-1, -1, 1], [1, 1, -1], [-1, -1, 1]])
    # the wave itself: the difference to the same machine without it (same noise seed)
    without = adjust(seed000(square_wave_mm=0.0, seed=7).network())
    wave = plane_means(with_wave.correction - without.correction)
    # added error +a,+a,-a on planes 1 and 3 and -a,-a,+a on plane 2; the datum removes its mean
    expected = -amplitude * np.array([[1, 1, -1], [-1, -1, 1], [1, 1, -1]]) * 1.0
    expected -= expected.mean(axis=0)
    np.testing.assert_allclose(wave, expected, atol=0.5e-3)  # 0.5 µm of noise
    assert np.ptp(wave[:, 0]) == pytest.approx(2 * amplitude, abs=1e-3)


def test_sparse_and_svd_agree() -> None:
    net = seed000(seed=11).network()
    sparse = adjust(net, SolveOptions(solver="sparse"))
    dense = adjust(net, SolveOptions(solver="svd"))
    assert np.abs(sparse.correction - dense.correction).max() < 1e-9
    assert np.abs(sparse.state.stations - dense.state.stations).max() < 1e-8
    np.testing.assert_allclose(sparse.cov_points, dense.cov_points, rtol=1e-7, atol=1e-16)
    np.testing.assert_allclose(sparse.redundancy, dense.redundancy, atol=1e-9)
    assert dense.dropped_singular_values == DATUM_DEFECT
    assert not dense.warnings or all("beyond" not in w for w in dense.warnings)


def without(net: Network, drop: np.ndarray) -> Network:
    """``net`` without the observations where ``drop`` is True."""
    keep = ~drop
    return Network(net.point_ids, net.nominal, net.station_ids, net.segment_ids,
                   net.segment_station, net.obs_point[keep], net.obs_segment[keep],
                   net.observed[keep], net.relative)


@pytest.mark.parametrize("seen_by", ["5", "5-4-3"])
def test_redundancy_numbers_match_the_hat_matrix(seen_by: str) -> None:
    sim = seed000(seed=5)
    net = sim.network()
    if seen_by == "5-4-3":  # points 0–5 seen by 4 stations, 6–8 by 3 (no local redundancy)
        p, k = net.obs_point, net.obs_station
        net = without(net, ((p < 6) & (k == 0)) | ((p >= 6) & (p < 9) & (k <= 1)))
        counts = np.bincount(net.obs_point)
        assert sorted(set(counts.tolist())) == [3, 4, 5]
    result = adjust(net)
    # independent: dense Jacobian by finite differences, hat matrix from numpy's pinv
    x0 = np.concatenate([result.state.points.ravel(), result.state.stations.ravel(),
                         result.state.dead_path])

    def model(x: np.ndarray) -> np.ndarray:
        p = x[: 3 * net.n_points].reshape(-1, 3)
        s = x[3 * net.n_points: 3 * net.n_points + 3 * net.n_stations].reshape(-1, 3)
        d = x[3 * net.n_points + 3 * net.n_stations:]
        return (np.linalg.norm(p[net.obs_point] - s[net.obs_station], axis=1)
                - d[net.obs_segment]) / result.sigma

    J = np.empty((net.n_observations, len(x0)))
    for c in range(len(x0)):
        e = np.zeros_like(x0)
        e[c] = 1e-3
        J[:, c] = (model(x0 + e) - model(x0 - e)) / 2e-3
    H = J @ np.linalg.pinv(J, rcond=1e-9)
    np.testing.assert_allclose(result.redundancy, 1 - np.diag(H), atol=1e-6)
    assert result.redundancy.sum() == pytest.approx(result.test.dof, abs=1e-8)
    assert np.all((result.redundancy >= 0) & (result.redundancy <= 1))


def with_blunder(sim, j: int, size_mm: float) -> Network:
    net = sim.network()
    distance = net.observed.copy()
    distance[j] += size_mm
    return Network(net.point_ids, net.nominal, net.station_ids, net.segment_ids,
                   net.segment_station, net.obs_point, net.obs_segment, distance, net.relative)


def test_blunder_flagged_and_rejected() -> None:
    sim = seed000(seed=2)
    j = 40
    net = with_blunder(sim, j, 0.02)
    result = adjust(net)
    assert result.flagged[j]
    assert abs(result.normalized_residual[j]) == np.nanmax(np.abs(result.normalized_residual))
    cleaned = adjust(net, SolveOptions(reject=True))
    assert len(cleaned.rejected) >= 1
    first = cleaned.rejected[0]
    assert (first["station"], first["point"]) == (net.station_ids[net.obs_station[j]],
                                                  net.point_ids[net.obs_point[j]])
    assert not cleaned.flagged.any()
    assert cleaned.network.n_observations == net.n_observations - len(cleaned.rejected)
    clean = rigid_residual(cleaned.correction - sim.true_correction, sim.nominal)
    # every coordinate within its own u: two-sided α = 0.001 / 108 coordinates (Bonferroni)
    assert (np.abs(clean) < 4.43 * cleaned.point_uncertainty[:, :3]).all()


def test_re_homed_station_gets_a_second_dead_path_segment() -> None:
    sim = seed000(noise=0.0, seed=0)
    net = sim.network()
    # station S2 re-homed after its 20th point: a new segment whose readings are 37.5 mm shorter
    second = (net.obs_station == 1) & (net.obs_point >= 20)
    obs_segment = np.where(second, net.n_segments, net.obs_segment)
    distance = np.where(second, net.observed - 37.5, net.observed)
    two = Network(net.point_ids, net.nominal, net.station_ids, [*net.segment_ids, "S2b"],
                  np.append(net.segment_station, 1), net.obs_point, obs_segment, distance, True)
    result = adjust(two)
    error = rigid_residual(result.correction - sim.true_correction, sim.nominal)
    assert np.abs(error).max() < 1e-6
    shift = result.state.dead_path[-1] - result.state.dead_path[1]
    assert shift == pytest.approx(37.5, abs=1e-6)


@pytest.mark.parametrize("count", [4, 5])
@pytest.mark.parametrize("solver", ["sparse", "svd"])
def test_coplanar_stations_are_refused(count: int, solver: str) -> None:
    with pytest.raises(NetworkError, match=r"one height.*rank defect"):
        adjust(seed000(stations=ONE_HEIGHT[:count]).network(), SolveOptions(solver=solver))


def test_tilted_plane_of_stations_is_refused() -> None:
    tilted = ONE_HEIGHT.copy()
    tilted[:, 2] = -1100 + 0.2 * tilted[:, 0] - 0.1 * tilted[:, 1]
    with pytest.raises(NetworkError, match="in one plane"):
        adjust(seed000(stations=tilted).network())


@pytest.mark.parametrize("count", [4, 5])
@pytest.mark.parametrize("solver", ["sparse", "svd"])
def test_stations_in_a_plane_through_the_volume_are_refused(count: int, solver: str) -> None:
    # start values lie ~1 mm off this plane, so the defect only shows as the iteration proceeds
    st = seed000().stations.copy()
    st[:, 2] = -1000 + 0.3 * st[:, 0] + 0.2 * st[:, 1]
    with pytest.raises(NetworkError, match=r"degenerate layout.*one plane"):
        adjust(seed000(stations=st[:count]).network(), SolveOptions(solver=solver))


def test_non_convergence_is_reported() -> None:
    with pytest.raises(NetworkError, match="did not converge in 1 iterations"):
        adjust(seed000().network(), SolveOptions(max_iterations=1))


def test_svd_threshold_dropping_more_than_the_datum_warns() -> None:
    result = adjust(seed000(seed=4).network(), SolveOptions(solver="svd", svd_threshold=5e-2))
    assert result.dropped_singular_values > DATUM_DEFECT
    assert any("biased" in w for w in result.warnings)


def test_svd_threshold_keeping_datum_singular_values_is_refused() -> None:
    with pytest.raises(NetworkError, match="datum singular values"):
        adjust(seed000().network(), SolveOptions(solver="svd", svd_threshold=1e-30))


def test_global_test_bounds_are_the_chi_square_quantiles() -> None:
    from scipy import stats

    result = adjust(seed000(seed=8).network())
    dof = result.test.dof
    assert result.test.lower == pytest.approx(stats.chi2.ppf(0.025, dof), rel=1e-10)
    assert result.test.upper == pytest.approx(stats.chi2.ppf(0.975, dof), rel=1e-10)
    assert result.test.sigma0 == pytest.approx(np.sqrt(result.test.chi2 / dof))


def test_reject_is_capped_and_uses_pope_when_sigma_is_too_optimistic() -> None:
    options = SolveOptions(sigma_offset=1e-5, sigma_ppm=0.015, reject=True)
    result = adjust(seed000(seed=1).network(), options)
    assert len(result.rejected) <= 9  # 5 % of 180
    assert "pope" in result.summary()["flag_test"]


def test_a_wild_reading_is_refused_with_its_observation() -> None:
    net = seed000(seed=0).network()
    net.observed[41] = 1e9
    with pytest.raises(NetworkError, match="blunder") as info:
        adjust(net)
    assert info.value.observation == 41 and info.value.column == "distance"
    net.observed[41] = 1e300
    with pytest.raises(NetworkError, match="blunder") as info:
        adjust(net)
    assert info.value.observation == 41
    net.observed[41] = seed000(seed=0).network().observed[41] + 80.0  # a typo, in range
    with pytest.raises(NetworkError, match="off the sphere") as info:
        adjust(net)
    assert info.value.observation == 41


def test_distance_only_transform_uses_a_frame_of_three_stations() -> None:
    sim = seed000(noise=0.0)
    summary = adjust(sim.network()).summary()
    t = summary["transform"]
    assert t["frame"].startswith("origin S1, x towards S2")
    result = adjust(sim.network())
    assert np.allclose(t["translation_mm"], result.state.stations[0], atol=1e-6)
    assert summary["nominal_to_computed"]["rms_mm"] == pytest.approx(
        np.sqrt(np.mean(np.sum(rigid_residual(sim.true_correction, sim.nominal) ** 2, axis=1))),
        rel=1e-3)
