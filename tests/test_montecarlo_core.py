"""The Monte Carlo check of the reported uncertainty (app/adjustment/montecarlo.py) on the small
hand-built networks of tests/helpers_small_networks.py (16 points, 6 stations, 78 or 110
readings; one adjustment ~20 ms), fast enough for mutation testing (docs/testing.md).

The truth it is held against: the scatter of the re-adjusted points must be the covariance the
adjustment reported (analytic against Monte Carlo, per coordinate, with a stated false-alarm
rate); each copy must be the adjusted network's computed readings plus normal noise of the
reported sigma (sigma_j · sqrt(covariance_scale)), in the units the model compares them in (the
readings divided by the air's index where the tracker did not compensate it); the copies must
be adjusted with the caller's options but without blunder rejection; and the empirical 1-sigma
is the root mean square of the copies' points about the adjusted ones, written out here.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from helpers_small_networks import build
from scipy.stats import chi2

import app.adjustment.montecarlo as montecarlo_module
from app.adjustment.montecarlo import MonteCarloResult, monte_carlo
from app.adjustment.network import DISTANCE, HZ, Network
from app.adjustment.solve import Instrument, SolveOptions, adjust

# The data of build() have 2e-4 mm of noise on distances and 1e-6 rad (0.21″) on angles: these
# sigmas are 3× too optimistic, so the global test fails and the covariance is scaled by
# σ0² ≈ 9 (a Monte Carlo that forgot the scale would scatter 3× too little).
OPTIMISTIC = SolveOptions(sigma_offset=2e-4 / 3, sigma_ppm=0.0, sigma_angle=0.07)
# a worse tracker at S3: the copies must weigh its readings as the adjustment did
WITH_INSTRUMENT = replace(OPTIMISTIC, instruments={"S3": Instrument(sigma_offset=2e-3,
                                                                    sigma_ppm=0.0)})
AIR = 1.00027  # refractive index of air at 20 °C, 1013 hPa (≈ 270 ppm above vacuum)


def air_network(net: Network) -> Network:
    """The same measurement by trackers that did not compensate the air: every distance reading
    counts optical path, n · (geometric reading) (network.py, eq. 1 with the index)."""
    n = np.where(net.obs_kind == DISTANCE, AIR, 1.0)
    return replace(net, observed=net.observed * n, refraction=n)


def spied(monkeypatch) -> list[tuple[Network, SolveOptions, object]]:
    """Record every (copy, options, result) that monte_carlo adjusts."""
    calls: list[tuple[Network, SolveOptions, object]] = []

    def recording(net: Network, options: SolveOptions):
        result = adjust(net, options)
        calls.append((net, options, result))
        return result

    monkeypatch.setattr(montecarlo_module, "adjust", recording)
    return calls


def coordinate_bounds(runs: int, k: int, alpha: float = 0.001) -> tuple[float, float]:
    """Two-sided interval of sqrt(χ²_runs / runs), Bonferroni over k coordinates: the RMS of
    ``runs`` standard normals. The union bound holds whatever the correlation between the
    coordinates, so all k inside it has probability ≥ 1 − alpha when u is right."""
    a = alpha / k
    return float(np.sqrt(chi2.ppf(a / 2, runs) / runs)), float(np.sqrt(chi2.ppf(1 - a / 2, runs)
                                                                        / runs))


@pytest.mark.parametrize("case", ["distances", "with-angles", "instrument", "air"])
def test_the_scatter_of_the_copies_is_the_reported_uncertainty(case: str) -> None:
    """Analytic against Monte Carlo: every coordinate's ratio empirical / reported inside the
    α = 0.001 interval of sqrt(χ²_R/R) (Bonferroni over the 48 coordinates; a coordinate of
    the linearised adjustment is normal, so its mean square over R independent copies is
    exactly χ²_R/R times its variance). False-alarm rate ≤ 0.1 % per case.

    R = 20 gives the margin against the mutants this is for (measured, seed 5): a noise without
    sqrt(covariance_scale) (σ0 ≈ 2.7–2.9 here) gives ratios 0.19 … 0.53, under the lower
    bound 0.41 (at R = 10: 0.17 … 0.53 against 0.23, too close); one of sigma · scale gives
    ratios near 3, the copies weighed without the S3 instrument 1.05 … 11.8, the air bug
    (noise and scale on optical readings) 50 … 160, all over the upper bound 1.72. On the
    fixed code: ratios 0.53 … 1.46 over the four cases.
    """
    net, _ = build(case == "with-angles")
    options = WITH_INSTRUMENT if case == "instrument" else OPTIMISTIC
    if case == "air":
        net = air_network(net)
    result = adjust(net, options)
    assert result.covariance_scale > 3  # the scale matters here
    runs = 20
    mc = monte_carlo(result, options, runs=runs, seed=5)
    lo, hi = coordinate_bounds(runs, 3 * net.n_points)
    ratio = mc.ratio[:, :3]
    assert lo < ratio.min() and ratio.max() < hi, (ratio.min(), ratio.max(), lo, hi)
    assert mc.runs == runs and mc.u.shape == mc.ratio.shape == (net.n_points, 4)


@pytest.mark.parametrize("case", ["with-angles", "air"])
def test_each_copy_is_the_adjusted_readings_plus_noise_of_the_reported_sigma(
        case: str, monkeypatch) -> None:
    """The copies' readings minus the adjusted network's (observed + residual: what the model
    computes at the solution), over sigma_j · sqrt(covariance_scale), are independent standard
    normals: with R·N = 5 · 110 = 550 of them, Σz² inside the two-sided α = 0.001 interval of
    χ²_550 (0.81 … 1.21 of 550) and the mean within 3.29/sqrt(550) of 0 (α = 0.001). A noise
    without the scale would give Σz²/550 ≈ 9, one with sigma · scale ≈ 1/9."""
    net, _ = build(True)
    if case == "air":
        net = air_network(net)
    options = replace(WITH_INSTRUMENT, reject=True)  # the copies must not reject
    result = adjust(net, options)
    calls = spied(monkeypatch)
    runs = 5
    mc = monte_carlo(result, options, runs=runs, seed=3)
    assert len(calls) == runs
    ref = result.network
    clean = ref.observed_geometric + result.residual  # residual = computed − observed
    hz = ref.obs_kind == HZ
    z = []
    for copy, opts, _ in calls:
        # the copy is the adjusted network with other readings, nothing else changed
        assert copy.point_ids == ref.point_ids and copy.segment_ids == ref.segment_ids
        np.testing.assert_array_equal(copy.obs_kind, ref.obs_kind)
        np.testing.assert_array_equal(copy.obs_point, ref.obs_point)
        if ref.refraction is None:
            assert copy.refraction is None
        else:
            np.testing.assert_array_equal(copy.refraction, ref.refraction)
        # the caller's options, all of them, but without blunder rejection
        assert not opts.reject
        assert replace(opts, reject=False) == replace(options, reject=False)
        d = copy.observed_geometric - clean
        d[hz] = (d[hz] + np.pi) % (2 * np.pi) - np.pi
        z.append(d / (result.sigma * np.sqrt(result.covariance_scale)))
    z = np.asarray(z)
    k = z.size
    assert chi2.ppf(0.0005, k) < np.sum(z**2) < chi2.ppf(0.9995, k), np.sum(z**2) / k
    assert abs(z.mean()) < 3.29 / np.sqrt(k), z.mean()
    # every copy has noise of its own (independent copies: |r| ~ 1/sqrt(110) = 0.095, > 0.5 in
    # one of the 10 pairs with probability < 1e-6)
    assert np.all(np.abs(np.corrcoef(z)[np.triu_indices(runs, 1)]) < 0.5)

    # the empirical 1-sigma: RMS of the copies' points about the adjusted ones, per coordinate,
    # and u = sqrt(ux² + uy² + uz²); the ratio to the reported (ux, uy, uz, u)
    dev = np.array([r.state.points for _, _, r in calls]) - result.state.points
    u_xyz = np.sqrt(np.mean(dev**2, axis=0))
    np.testing.assert_allclose(mc.u[:, :3], u_xyz, rtol=1e-12)
    np.testing.assert_allclose(mc.u[:, 3], np.sqrt(np.sum(u_xyz**2, axis=1)), rtol=1e-12)
    np.testing.assert_allclose(mc.ratio, mc.u / result.point_uncertainty, rtol=1e-12)
    assert mc.runs == runs


def test_the_seed_makes_the_result_reproducible() -> None:
    net, _ = build(False)
    result = adjust(net, OPTIMISTIC)
    a = monte_carlo(result, OPTIMISTIC, runs=2, seed=0)
    np.testing.assert_array_equal(monte_carlo(result, OPTIMISTIC, runs=2, seed=0).u, a.u)
    np.testing.assert_array_equal(monte_carlo(result, OPTIMISTIC, runs=2).u, a.u)  # default 0
    assert np.all(monte_carlo(result, OPTIMISTIC, runs=2, seed=1).u != a.u)


def test_summary_by_hand() -> None:
    u = np.array([[1.0, 2.0, 2.0, 3.0], [0.0, 0.0, 4.0, 4.0], [0.0, 6.0, 8.0, 10.0],
                  [1.0, 1.0, 1.0, 2.0]])
    ratio = np.array([[9.0, 9.0, 9.0, 1.5], [0.1, 0.1, 0.1, 0.5], [5.0, 5.0, 5.0, 1.25],
                      [7.0, 7.0, 7.0, 0.75]])
    s = MonteCarloResult(runs=7, u=u, ratio=ratio).summary()
    # the u column (the last): medians of an even count are the mean of the middle two
    assert s == {"runs": 7, "ratio_median": (0.75 + 1.25) / 2, "ratio_min": 0.5,
                 "ratio_max": 1.5, "empirical_u_median_mm": (3.0 + 4.0) / 2}
    assert all(type(v) is float for k, v in s.items() if k != "runs")
