"""Redundancy numbers (app/adjustment/statistics.py: ``local_redundancy``,
``redundancy_numbers``) of small hand-built networks against a dense, independent truth:
r_j = (Q_vv P)_jj = 1 - diag(H)_jj, H = J J⁺, with J the whitened Jacobian of the residuals
built here by central differences of ``model.residuals`` (not the solver's Jacobian) and J⁺
numpy's pinv; Σ r_j = degrees of freedom. Fast (well under a CPU-second per network, no
subprocess), so mutation testing can run it for every mutant (docs/testing.md).

The networks mix points seen by 3, 4, 5 and 6 stations in a shuffled observation order, a
station with two dead-path segments, and one station that also measures hz and vt (three
orientation unknowns), so that every group of station columns is exercised."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_small_networks import build, dense_jacobian_by_differences

from app.adjustment.layout import Layout
from app.adjustment.model import State, linearize, rigid_motion_basis
from app.adjustment.network import DATUM_DEFECT, Network
from app.adjustment.solve import adjust
from app.adjustment.sparse import covariance, reduce
from app.adjustment.statistics import local_redundancy, redundancy_numbers


@pytest.mark.parametrize("angles", [False, True], ids=["distances", "with-angles"])
def test_redundancy_numbers_are_one_minus_the_dense_hat_diagonal(angles: bool) -> None:
    net, _ = build(angles)
    result = adjust(net)
    J = dense_jacobian_by_differences(net, result.state, result.sigma)
    n_unknowns = J.shape[1]
    rank = np.linalg.matrix_rank(J, tol=1e-8 * np.linalg.norm(J, 2))
    assert rank == n_unknowns - DATUM_DEFECT
    H = J @ np.linalg.pinv(J, rcond=1e-8)
    np.testing.assert_allclose(result.redundancy, 1.0 - np.diag(H), atol=1e-7)
    dof = net.n_observations - rank
    assert result.test.dof == dof
    assert result.redundancy.sum() == pytest.approx(dof, abs=1e-8)
    assert result.redundancy.min() >= 0.0 and result.redundancy.max() <= 1.0


def fixed_stations_truth(net: Network, state: State, sigma: np.ndarray) -> np.ndarray:
    """1 - diag(A_i A_i⁺) per point with the stations held fixed (only the point's 3 columns),
    dense; 0 for points seen by no more than 3 observations."""
    J = dense_jacobian_by_differences(net, state, sigma)[:, : 3 * net.n_points]
    r = np.zeros(net.n_observations)
    for i in range(net.n_points):
        rows = np.flatnonzero(net.obs_point == i)
        A = J[rows][:, 3 * i: 3 * i + 3]
        r[rows] = 1.0 - np.diag(A @ np.linalg.pinv(A)) if len(rows) > 3 else 0.0
    return r


@pytest.mark.parametrize("angles", [False, True], ids=["distances", "with-angles"])
def test_local_redundancy_is_that_of_each_point_with_the_stations_fixed(angles: bool) -> None:
    net, _ = build(angles)
    result = adjust(net)
    lin = linearize(net, result.state, result.sigma)
    r_local = local_redundancy(net, lin)
    truth = fixed_stations_truth(net, result.state, result.sigma)
    np.testing.assert_allclose(r_local, truth, atol=1e-7)
    counts = np.bincount(net.obs_point)
    # each point's local share sums to its readings less its 3 coordinates
    per_point = np.bincount(net.obs_point, weights=r_local)
    np.testing.assert_allclose(per_point, np.maximum(counts - 3, 0), atol=1e-10)
    assert np.all(r_local[counts[net.obs_point] == 3] == 0.0)


def test_redundancy_numbers_take_any_g_inverse_of_the_station_normals() -> None:
    """Qss + E X Eᵀ (E the stations' rigid motions, dead paths untouched) is another g-inverse
    of the station normals: the redundancy numbers do not change (z_j ⟂ the datum)."""
    net, _ = build(False)
    result = adjust(net)
    lin = linearize(net, result.state, result.sigma)
    cols = Layout.of(net)
    G = rigid_motion_basis(net.nominal, net.nominal.mean(axis=0), 500.0)
    red = reduce(net, lin, cols, np.ascontiguousarray(G.transpose(2, 1, 0)), np.zeros(6))
    _, Qss = covariance(red)
    r = redundancy_numbers(net, lin, cols, red, Qss)
    np.testing.assert_allclose(r, result.redundancy, atol=1e-9)
    E = np.zeros((cols.q, 6))
    motions = rigid_motion_basis(result.state.stations, net.nominal.mean(axis=0), 500.0)
    for k in range(net.n_stations):
        E[cols.position[k]: cols.position[k] + 3] = motions[k]
    X = np.random.default_rng(0).standard_normal((6, 6))
    added = E @ (X @ X.T) @ E.T  # mm², as large as Qss's own station part or more
    assert np.abs(added).max() > np.abs(Qss).max()
    r2 = redundancy_numbers(net, lin, cols, red, Qss + added)
    # z_j E = 0 to ~1e-8 of |c_j E| (σ = 0.1 mm: c ~ 1e4 / mm): r moves by ~3e-8
    np.testing.assert_allclose(r2, r, atol=1e-6)
