"""Weighted trilateration with angles (seed 001) held against independent truth.

The Cramér-Rao bound is computed here from scratch: a finite-difference Jacobian of an
independently written observation model (scipy rotations, rotation-vector orientation), the
normal matrix with the same inner-constraint datum, and a dense inverse.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from app.adjustment import NetworkError, SolveOptions, adjust
from app.adjustment.network import DISTANCE, HZ, VT
from app.simulation import seed001

#: pytest-xdist (``--dist loadgroup``): the module on one worker, so that its module fixture
#: (the Cramér-Rao bound and its 25 solves)
#: is made once, not once per worker that runs one of its tests
pytestmark = pytest.mark.xdist_group("angles")

ARCSEC = np.pi / 648000.0
OPTIONS = SolveOptions(sigma_offset=1e-3, sigma_ppm=1.0, sigma_angle=1.0)


def observe(p, s, rotvec, kind):
    """Independent model: distance |p - s|, hz and vt of R^T (p - s) (DESIGN.md conventions)."""
    d = p - s
    local = Rotation.from_rotvec(rotvec).inv().apply(d)
    x, y, z = local.T
    return np.select([kind == DISTANCE, kind == HZ],
                     [np.linalg.norm(d, axis=1), np.arctan2(y, x)],
                     np.arctan2(np.hypot(x, y), z))


def bound(sim, sigma: np.ndarray, noise_sigma: np.ndarray | None = None) -> np.ndarray:
    """Per-point 3x3 covariance in the inner-constraint datum (n, 3, 3).

    With ``noise_sigma`` different from the weights ``sigma`` the sandwich covariance of the
    mis-weighted estimator; otherwise the Cramér-Rao bound."""
    net = sim.network()
    n, m = net.n_points, net.n_stations
    k, i, kind = net.obs_station, net.obs_point, net.obs_kind
    oriented = net.station_angles
    rot_col = -np.ones(m, dtype=int)
    rot_col[oriented] = 3 * n + 3 * m + 3 * np.arange(oriented.sum())
    n_par = 3 * n + 3 * m + 3 * int(oriented.sum())
    p, s, r = sim.true_points[i], sim.stations[k], sim.orientations[k]
    rows, cols, vals = [], [], []
    h = 1e-4
    for block, base in (("p", 3 * i), ("s", 3 * n + 3 * k), ("r", rot_col[k])):
        for c in range(3):
            e = np.zeros(3)
            e[c] = h if block != "r" else 1e-7
            args = {"p": (p, s, r), "s": (p, s, r), "r": (p, s, r)}[block]
            plus = [a + e if name == block else a for name, a in zip("psr", args, strict=True)]
            minus = [a - e if name == block else a for name, a in zip("psr", args, strict=True)]
            deriv = (observe(*plus, kind) - observe(*minus, kind))
            deriv = (deriv + np.pi) % (2 * np.pi) - np.pi  # hz across the cut
            deriv /= 2 * e[c]
            use = base >= 0
            rows.append(np.flatnonzero(use))
            cols.append(base[use] + c)
            vals.append(deriv[use])
    J = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(net.n_observations, n_par))
    W = sp.diags(1.0 / sigma**2)
    N = J.T @ W @ J
    centred = net.nominal - net.nominal.mean(axis=0)
    G = np.zeros((n_par, 6))
    for a in range(3):
        G[3 * np.arange(n) + a, a] = 1.0
    x, y, z = centred.T / 1000.0
    G[3 * np.arange(n), 4], G[3 * np.arange(n), 5] = z, -y
    G[3 * np.arange(n) + 1, 3], G[3 * np.arange(n) + 1, 5] = -z, x
    G[3 * np.arange(n) + 2, 3], G[3 * np.arange(n) + 2, 4] = y, -x
    idx = 3 * np.arange(n)[:, None] + np.arange(3)
    if noise_sigma is not None:  # the sandwich needs all of Q: dense (the small networks)
        M = np.block([[N.toarray(), G], [G.T, np.zeros((6, 6))]])
        Q = np.linalg.inv(M)[:n_par, :n_par]
        B = (J.T @ sp.diags(noise_sigma**2 / sigma**4) @ J).toarray()
        Q = Q @ B @ Q
        return Q[idx[:, :, None], idx[:, None, :]]
    # the bound needs only the points' 3x3 blocks of Q = M⁻¹. The points' block of M is block
    # diagonal (a point's readings involve no other point), so by the inverse of a
    # partitioned matrix, with A those 3x3 blocks, B the points' rows of the other columns
    # (stations, orientations, the datum's G) and D the rest:
    #     Q_pp = A⁻¹ + A⁻¹ B S⁻¹ Bᵀ A⁻¹,  S = D − Bᵀ A⁻¹ B  (42 x 42 for seed 001)
    # the same numbers as the dense inverse of M (4530 x 4530: 8 s of CPU), to 1e-12
    P = 3 * n
    Ncoo = N.tocoo()
    pp = (Ncoo.row < P) & (Ncoo.col < P)
    assert np.all(Ncoo.row[pp] // 3 == Ncoo.col[pp] // 3)  # block diagonal
    A = np.zeros((n, 3, 3))
    np.add.at(A, (Ncoo.row[pp] // 3, Ncoo.row[pp] % 3, Ncoo.col[pp] % 3), Ncoo.data[pp])
    Ncsr = N.tocsr()
    B = np.hstack([Ncsr[:P, P:].toarray(), G[:P]]).reshape(n, 3, -1)
    D = np.block([[Ncsr[P:, P:].toarray(), G[P:]], [G[P:].T, np.zeros((6, 6))]])
    A_inv = np.linalg.inv(A)
    AiB = A_inv @ B
    S = D - np.einsum("nij,nik->jk", B, AiB)
    return A_inv + AiB @ np.linalg.inv(S) @ AiB.transpose(0, 2, 1)


def noise_sigma(sim) -> np.ndarray:
    return sim.sigma  # the simulator's 1-sigma: 1 µm + 1 ppm, 1 arcsec


def test_noise_free_panel_recovers_points_stations_and_orientations() -> None:
    sim = seed001(noise=0.0)
    result = adjust(sim.network(), OPTIONS)
    assert np.abs(result.correction).max() < 1e-6  # true = nominal, datum = nominal frame
    assert np.abs(result.state.stations - sim.stations).max() < 1e-6
    recovered = Rotation.from_matrix(result.state.orientation)
    angle = (recovered * Rotation.from_rotvec(sim.orientations).inv()).magnitude()
    assert angle.max() < 1e-10


@pytest.fixture(scope="module")
def crb_and_runs():
    sim = seed001(noise=0.0)
    crb = bound(sim, noise_sigma(sim))
    runs = [adjust(seed001(seed=s).network(), OPTIONS) for s in range(25)]
    return sim, crb, runs


def test_error_reaches_the_cramer_rao_bound(crb_and_runs) -> None:
    _, crb, runs = crb_and_runs
    errors = np.array([r.correction for r in runs])  # true = nominal
    rms_error = np.sqrt(np.mean(errors**2))
    rms_bound = np.sqrt(np.mean(np.einsum("nii->ni", crb)))
    assert rms_error / rms_bound == pytest.approx(1.0, abs=0.10)


def test_reported_uncertainty_agrees_with_the_bound(crb_and_runs) -> None:
    _, crb, runs = crb_and_runs
    u_bound = np.sqrt(np.einsum("nii->n", crb))
    ratio = runs[0].point_uncertainty[:, 3] / u_bound
    assert np.all((ratio > 0.8) & (ratio < 1.25))
    assert np.median(ratio) == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize("weight", [0.2, 0.0])
def test_angle_weights_change_results_as_the_covariance_predicts(weight: float) -> None:
    options = SolveOptions(sigma_offset=1e-3, sigma_ppm=1.0, sigma_angle=1.0,
                           angle_weight=weight)
    small = dict(grid_mm=250.0)
    sim = seed001(noise=0.0, **small)
    net = sim.network()
    truth_sigma = noise_sigma(sim)
    if weight == 0:
        keep = net.obs_kind == DISTANCE
        weighted = truth_sigma.copy()
        sim_d = seed001(noise=0.0, angle_stations=(False,) * 4, **small)
        predicted = bound(sim_d, noise_sigma(sim_d))
    else:
        weighted = np.where(net.obs_kind == DISTANCE, truth_sigma, truth_sigma / weight)
        predicted = bound(sim, weighted, truth_sigma)
        keep = None
    runs = [adjust(seed001(seed=s, **small).network(), options) for s in range(60)]
    errors = np.array([r.correction for r in runs])
    rms_error = np.sqrt(np.mean(errors**2))
    rms_predicted = np.sqrt(np.mean(np.einsum("nii->ni", predicted)))
    assert rms_error / rms_predicted == pytest.approx(1.0, abs=0.10)
    reported = runs[0].point_uncertainty[:, 3]
    if weight == 0:  # weights equal the noise again: reported = the distance-only bound
        assert runs[0].network.n_observations == int(keep.sum())
        ratio = reported / np.sqrt(np.einsum("nii->n", predicted))
        assert np.all((ratio > 0.8) & (ratio < 1.25))
    else:  # angles 5x less precise than they are: the reported u is conservative
        assert np.median(reported / np.sqrt(np.einsum("nii->n", predicted))) > 1.0


def test_tracker_to_tracker_distances_agree_with_truth() -> None:
    normalized = []
    for s in range(10):
        sim = seed001(seed=s)
        pairs = adjust(sim.network(), OPTIONS).summary()["station_distances"]
        for pair in pairs:
            true = np.linalg.norm(sim.stations[pair["index_a"]] - sim.stations[pair["index_b"]])
            normalized.append((pair["distance_mm"] - true) / pair["sigma_mm"])
    normalized = np.array(normalized)
    assert np.all(np.abs(normalized) < 4)
    assert 0.6 < np.sqrt(np.mean(normalized**2)) < 1.5  # 60 pairs


def test_transform_to_a_rotated_frame_is_recovered() -> None:
    from app.adjustment.transform import fit_transform

    result = adjust(seed001(seed=3).network(), OPTIONS)
    rotation = Rotation.from_euler("ZXZ", [40.0, 12.0, -75.0], degrees=True)
    translation = np.array([1200.0, -350.0, 80.0])
    target = rotation.apply(result.network.nominal) + translation
    fit = fit_transform(result.state.points, target)
    assert np.abs(fit.rotation - rotation.as_matrix()).max() < 1e-5
    assert np.abs(fit.translation - translation).max() < 0.01
    assert fit.rms_mm < 3 * result.point_uncertainty[:, 3].max()


def test_mixed_network_of_angle_and_distance_only_trackers() -> None:
    sim = seed001(noise=0.0, angle_stations=(True, False, True, False))
    net = sim.network()
    assert net.station_angles.tolist() == [True, False, True, False]
    result = adjust(net, OPTIONS)
    assert np.abs(result.correction).max() < 1e-6
    assert np.isnan(result.orientation_uncertainty[1]).all()
    assert np.isfinite(result.orientation_uncertainty[0]).all()


def test_relative_distances_with_angles() -> None:
    sim = seed001(noise=0.0, relative=True)
    result = adjust(sim.network(), OPTIONS)
    assert np.abs(result.correction).max() < 1e-6
    assert np.abs(result.state.dead_path - sim.dead_path).max() < 1e-6


def test_sparse_and_svd_agree_with_angles() -> None:
    sim = seed001(seed=2, grid_mm=500.0)
    a = adjust(sim.network(), OPTIONS)
    b = adjust(sim.network(), SolveOptions(**{**OPTIONS.__dict__, "solver": "svd"}))
    assert b.dropped_singular_values == 6
    assert np.abs(a.correction - b.correction).max() < 1e-9
    np.testing.assert_allclose(a.cov_points, b.cov_points, rtol=1e-6)
    np.testing.assert_allclose(a.redundancy, b.redundancy, atol=1e-9)


def test_angle_blunder_is_flagged() -> None:
    sim = seed001(seed=4, grid_mm=250.0)
    net = sim.network()
    j = int(np.flatnonzero(net.obs_kind == HZ)[17])
    net.observed[j] += 20 * ARCSEC
    result = adjust(net, OPTIONS)
    assert result.flagged[j] and np.nanargmax(np.abs(result.normalized_residual)) == j
    cleaned = adjust(net, SolveOptions(**{**OPTIONS.__dict__, "reject": True}))
    assert cleaned.rejected[0]["kind"] == "hz" and cleaned.rejected[0]["unit"] == "arcsec"
    # v = computed − observed of a blunder b: −r b plus noise of sd σ √r (σ = 1″ simulated and
    # assumed, r its redundancy number); 3.29 sd: two-sided 0.1 % (measured: 1.0 sd)
    r = result.redundancy[j]
    assert abs(cleaned.rejected[0]["residual"] + r * 20.0) < 3.29 * 1.0 * np.sqrt(r)


def test_station_with_angles_but_no_complete_polar_points_is_refused() -> None:
    sim = seed001(noise=0.0, grid_mm=500.0)
    net = sim.network()
    # drop every VT of station T1: its orientation cannot be started
    keep = ~((net.obs_station == 0) & (net.obs_kind == VT))
    with pytest.raises(NetworkError, match="orientation"):
        adjust(net.subset(keep), OPTIONS)


def test_reported_transform_recovers_the_first_tracker_pose() -> None:
    sim = seed001(seed=6)
    result = adjust(sim.network(), OPTIONS)
    t = result.summary()["transform"]
    assert t["frame"] == "tracker frame of T1"
    rotation = np.array(t["matrix"])[:3, :3]
    true = Rotation.from_rotvec(sim.orientations[0]).as_matrix()
    assert np.abs(rotation - true).max() < 2e-6  # rad, a few arc seconds' worth of noise / 5 m
    assert np.abs(np.array(t["translation_mm"]) - sim.stations[0]).max() < 0.05


def test_hz_in_0_to_360_degrees_is_wrapped() -> None:
    sim = seed001(seed=7, grid_mm=250.0)
    net = sim.network()
    shifted = net.observed.copy()
    hz = net.obs_kind == HZ
    shifted[hz] = np.mod(shifted[hz], 2 * np.pi)  # trackers that report 0..360 degrees
    assert (shifted[hz] > np.pi).any()
    from dataclasses import replace

    a = adjust(net, OPTIONS)
    b = adjust(replace(net, observed=shifted), OPTIONS)
    assert np.abs(a.correction - b.correction).max() < 1e-9
    # and a reading just across the cut from its computed value is a small residual: the
    # reading j moved 2 arc seconds off its computed value (v = computed − observed) and written
    # on the other branch (± 2π), so that observed and computed differ by ~2π unless wrapped
    j = int(np.flatnonzero(hz)[0])
    computed = shifted[j] + a.residual[j]
    step = 2.0 / 3600.0 * np.pi / 180.0  # 2 arc seconds, rad
    across = shifted.copy()
    across[j] = computed + step + (-2.0 * np.pi if computed > 0 else 2.0 * np.pi)
    c = adjust(replace(net, observed=across), OPTIONS)
    assert abs(c.residual[j]) < 3 * step  # wrapped: arc seconds, not 2π
    assert np.abs(c.residual[hz]).max() < 1e-3  # rad: no other reading went round the circle
    assert np.abs(c.correction - a.correction).max() < 1e-3  # mm: one reading moved 2″ at ≤ 5 m


def test_the_range_weight_divides_the_distance_sigma_only() -> None:
    """Review 5 A5: W = 0.2 makes the distances five times LESS precise (seed 001's Run 2):
    σ = (offset + ppm · 1e-6 · R) / W for distances, by hand; the angles' σ unchanged. (The
    multiplying mutant passed every test: the default W = 1 hides it.)"""
    from app.adjustment.model import ARCSEC, sigma_model

    net = seed001(noise=0.0, grid_mm=250.0).network()
    rng = np.linspace(100.0, 3000.0, net.n_observations)
    dist = net.obs_kind == DISTANCE
    assert dist.any() and (~dist).any()
    for w in (0.2, 1.0, 4.0):
        sigma = sigma_model(net, rng, 1e-3, 1.0, 2.0, range_weight=w)
        np.testing.assert_allclose(sigma[dist], (1e-3 + 1e-6 * rng[dist]) / w, rtol=1e-12)
        np.testing.assert_allclose(sigma[~dist], 2.0 * ARCSEC, rtol=1e-12)
