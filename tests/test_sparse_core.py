"""The sparse solver's pieces (app/adjustment/sparse.py) against the dense normal equations
written out here with numpy: N = JᵀJ and g = −Jᵀf of the whitened Jacobian by central
differences of ``model.residuals`` (tests/helpers_small_networks.py), the Schur complement of
the point blocks bordered by the inner constraints G, numpy's Cholesky factors and triangular
solves. Fast (a few CPU-seconds), for mutation testing (docs/testing.md)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_small_networks import STATIONS, build, dense_jacobian_by_differences, seen_by_all
from scipy.spatial.transform import Rotation

from app.adjustment import sparse
from app.adjustment.layout import Layout
from app.adjustment.model import linearize, ranges, rigid_motion_basis, sigma_model
from app.adjustment.network import NetworkError
from app.adjustment.start import self_calibrate


def linearized(case: str):
    """(net, state, sigma, lin, layout, J) at the start values of a small network: the
    shuffled one of helpers_small_networks.build, with or without S1's angles, or one whose
    every (segment, kind) group reads every point in order (the solver's contiguous path)."""
    if case == "in-order":
        turns = Rotation.from_rotvec(np.linspace(-1, 1, 15).reshape(5, 3)).as_matrix()
        net = seen_by_all(STATIONS[:5], n=10, turns=turns)[0]
    else:
        net, _ = build(case == "with-angles")
    state = self_calibrate(net)
    sigma = sigma_model(net, ranges(net, state), 1e-4, 0.15)
    return (net, state, sigma, linearize(net, state, sigma), Layout.of(net),
            dense_jacobian_by_differences(net, state, sigma))


@pytest.fixture(scope="module", params=["distances", "with-angles", "in-order"])
def small(request):
    return linearized(request.param)


def test_point_blocks_and_their_cholesky_factors(small) -> None:
    net, _, _, lin, _, J = small
    n3 = 3 * net.n_points
    Npp = sparse.point_blocks(net, lin)
    N = J.T @ J
    for i in range(net.n_points):
        block = N[3 * i: 3 * i + 3, 3 * i: 3 * i + 3]
        np.testing.assert_allclose(Npp[:, :, i], block, rtol=1e-6, atol=1e-6 * block.max())
    assert np.abs(N[:n3, :n3] - np.kron(np.eye(net.n_points), np.ones((3, 3))) * N[:n3, :n3]
                  ).max() < 1e-6 * np.abs(N).max()  # points do not share rows
    C = sparse.cholesky_point_blocks(net, Npp)
    for i in range(net.n_points):
        np.testing.assert_allclose(C[:, :, i], np.linalg.cholesky(Npp[:, :, i]), rtol=1e-12,
                                   atol=1e-12 * np.sqrt(Npp[:, :, i].max()))
    X = np.random.default_rng(5).normal(size=(4, 3, net.n_points))
    fwd, bwd = sparse.forward(C, X.copy()), sparse.backward(C, X.copy())
    for i in range(net.n_points):
        np.testing.assert_allclose(fwd[:, :, i].T, np.linalg.solve(C[:, :, i], X[:, :, i].T),
                                   rtol=1e-10)
        np.testing.assert_allclose(bwd[:, :, i].T, np.linalg.solve(C[:, :, i].T, X[:, :, i].T),
                                   rtol=1e-10)


def test_the_reduced_system_is_the_bordered_schur_complement(small) -> None:
    """R = [N_ss 0; 0 0] − [N_sp; Gᵀ] N_pp⁻¹ [N_ps G], rhs = [g_s; h] − [N_sp; Gᵀ] N_pp⁻¹ g_p;
    the step solves the bordered normal equations; the cofactor is their inverse's top-left."""
    net, _, _, lin, layout, J = small
    n3, q = 3 * net.n_points, layout.q
    centre = net.nominal.mean(axis=0)
    G = rigid_motion_basis(net.nominal, centre, 321.0)
    h = np.arange(1.0, 7.0) * 1e-3  # a required Gᵀ δp, as after the first iteration
    red = sparse.reduce(net, lin, layout, np.ascontiguousarray(G.transpose(2, 1, 0)), h)
    N, g = J.T @ J, -J.T @ (lin.f)
    Npp, Nps, Nss = N[:n3, :n3], N[:n3, n3:], N[n3:, n3:]
    B = np.hstack([Nps, G.reshape(n3, 6)])
    top = np.zeros((q + 6, q + 6))
    top[:q, :q] = Nss
    R = top - B.T @ np.linalg.solve(Npp, B)
    scale = np.abs(R).max()
    np.testing.assert_allclose(red.R, R, rtol=1e-6, atol=1e-7 * scale)
    np.testing.assert_allclose(red.R_ss, R[:q, :q], rtol=1e-6, atol=1e-7 * scale)
    np.testing.assert_allclose(red.N_ss, Nss, rtol=1e-6, atol=1e-7 * np.abs(Nss).max())
    rhs = np.concatenate([g[n3:], h]) - B.T @ np.linalg.solve(Npp, g[:n3])
    np.testing.assert_allclose(red.rhs, rhs, rtol=1e-6, atol=1e-7 * np.abs(rhs).max())
    assert red.q == q
    # the step and the cofactor of the bordered system K = [N C; Cᵀ 0]
    Cb = np.zeros((n3 + q, 6))
    Cb[:n3] = G.reshape(n3, 6)
    K = np.block([[N, Cb], [Cb.T, np.zeros((6, 6))]])
    delta = np.linalg.solve(K, np.concatenate([g, h]))[: n3 + q]
    dp, ds = sparse.solve_step(red)
    np.testing.assert_allclose(dp, delta[:n3].reshape(-1, 3), rtol=1e-5,
                               atol=1e-6 * np.abs(delta).max())
    np.testing.assert_allclose(ds, delta[n3:], rtol=1e-5, atol=1e-6 * np.abs(delta).max())
    Q = np.linalg.inv(K)[: n3 + q, : n3 + q]
    Qpp, Qss = sparse.covariance(red)
    blocks = np.stack([Q[3 * i: 3 * i + 3, 3 * i: 3 * i + 3] for i in range(net.n_points)])
    np.testing.assert_allclose(Qpp, blocks, rtol=1e-5, atol=1e-6 * np.abs(blocks).max())
    np.testing.assert_allclose(Qss, Q[n3:, n3:], rtol=1e-5, atol=1e-6 * np.abs(Q[n3:, n3:]).max())


def test_station_normals_are_those_of_the_station_columns(small) -> None:
    net, _, _, lin, layout, J = small
    every = [g.all_points for g in layout.groups]
    assert all(every) if net.n_stations == 5 else not any(every)
    values = [layout.values(g, lin) for g in layout.groups]
    Nss, gs = sparse.station_normals(lin, layout, values)
    Js = J[:, 3 * net.n_points:]
    np.testing.assert_allclose(Nss, Js.T @ Js, rtol=1e-6, atol=1e-7 * np.abs(Nss).max())
    np.testing.assert_allclose(gs, -Js.T @ lin.f, rtol=1e-6, atol=1e-7 * np.abs(gs).max())


def test_points_whose_directions_do_not_span_space_are_named() -> None:
    """A point block diag(1, 1, ε) is refused when its last pivot ε < 1e-10 × trace; NaN too;
    the message names the first five, the observation is the first of the first point."""
    net, _ = build(False)
    base = np.repeat(np.eye(3)[:, :, None], net.n_points, axis=2)
    ok = base.copy()
    ok[2, 2, 4] = 3e-10  # 3e-10 > 1e-10 × (2 + 3e-10): kept
    C = sparse.cholesky_point_blocks(net, ok)
    assert C[2, 2, 4] == pytest.approx(np.sqrt(3e-10), rel=1e-12)
    weak = base.copy()
    for i in (11, 3, 7, 9, 12, 14):
        weak[2, 2, i] = 1e-10
    weak[:, :, 5] = np.nan
    with pytest.raises(NetworkError) as exc:
        sparse.cholesky_point_blocks(net, weak)
    assert str(exc.value) == ("point(s) P3, P5, P7, P9, P11: the station directions do not span "
                              "3D space (seen from fewer than 3 stations, or from stations in a "
                              "line with it)")
    assert exc.value.observation == int(np.flatnonzero(net.obs_point == 3)[0])
    assert exc.value.column == "point"
    assert exc.value.observation > 0  # the observations are not sorted by point


def test_a_singular_station_system_is_refused_not_solved(small) -> None:
    net, _, _, lin, layout, _ = small
    G = rigid_motion_basis(net.nominal, net.nominal.mean(axis=0), 300.0)
    red = sparse.reduce(net, lin, layout, np.ascontiguousarray(G.transpose(2, 1, 0)),
                        np.zeros(6))
    red.R[:, 0] = red.R[0] = 0.0
    with pytest.raises(NetworkError, match=r"^the station system is singular beyond the datum$"):
        sparse.solve_step(red)


def test_a_point_in_the_plane_of_its_three_stations_is_refused_in_the_reduction() -> None:
    """P11 is seen by 3 stations only; moved into their plane, its directions span 2-D."""
    net, _ = build(False)
    state = self_calibrate(net)
    i = 10
    k = np.unique(net.obs_station[net.obs_point == i])
    assert len(k) == 3
    a, b, c = state.stations[k]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    state.points[i] -= normal * ((state.points[i] - a) @ normal)
    sigma = sigma_model(net, ranges(net, state), 1e-4, 0.15)
    G = rigid_motion_basis(net.nominal, net.nominal.mean(axis=0), 300.0)
    with pytest.raises(NetworkError, match=r"^point\(s\) P10: the station directions do not span"):
        sparse.reduce(net, linearize(net, state, sigma), Layout.of(net),
                      np.ascontiguousarray(G.transpose(2, 1, 0)), np.zeros(6))
