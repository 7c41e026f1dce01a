"""The dense truncated-SVD solver (app/adjustment/svd.py, eq. 14-18) on matrices built by hand,
whose singular values, minimum-norm solutions and redundancy numbers are written down without
an SVD: a diagonal J (its singular values are its diagonal) and the same J turned by
orthogonal matrices on both sides, which keeps the singular values and turns the solution."""

from __future__ import annotations

import numpy as np
import pytest

from app.adjustment.layout import Layout
from app.adjustment.model import Linearization
from app.adjustment.network import DISTANCE, HZ, Network, NetworkError
from app.adjustment.svd import (
    MAX_UNKNOWNS,
    datum_transform,
    dense_jacobian,
    redundancy_from_svd,
    truncated_solve,
)

# 11 observations, 10 unknowns: singular values 4, 2, 1, 0.5 and six near-datum ones of
# 6e-9 ... 1e-9; the last row is zero
DIAG = np.array([4.0, 2.0, 1.0, 0.5, 6e-9, 5e-9, 4e-9, 3e-9, 2e-9, 1e-9])
F = np.array([8.0, -6.0, 3.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 5.0])
ZEROS = [0.0] * 6


def diagonal_j() -> np.ndarray:
    J = np.zeros((11, 10))
    J[np.arange(10), np.arange(10)] = DIAG
    return J


def turned(seed: int, n: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(n, n)))
    return q


def test_the_minimum_norm_solution_keeps_the_values_at_or_above_the_threshold() -> None:
    """threshold 0.125: eps = 0.125 * 4 = 0.5, so 4, 2, 1 and 0.5 (= eps, kept: s_i >= eps,
    eq. 18) are kept; delta_i = -f_i / s_i for them (-2, 3, -3, -2) and 0 for the dropped
    (eq. 17)."""
    step = truncated_solve(diagonal_j(), F, 0.125)
    assert step.kept == 4
    assert step.delta == pytest.approx([-2.0, 3.0, -3.0, -2.0, *ZEROS], abs=1e-12)
    assert step.singular_values == pytest.approx(DIAG, rel=1e-12, abs=1e-15)
    assert step.U.shape == (11, 10) and step.V.shape == (10, 10)
    # just above 1 / 8: the fourth value goes
    step = truncated_solve(diagonal_j(), F, 0.1250001)
    assert step.kept == 3
    assert step.delta == pytest.approx([-2.0, 3.0, -3.0, 0.0, *ZEROS], abs=1e-12)


def test_the_solution_turns_with_the_matrix() -> None:
    """J' = P J Q^T (P, Q orthogonal) has the same singular values; J' d' = -f' with
    f' = P f is solved by d' = Q d (same threshold, same kept values)."""
    P, Q = turned(1, 11), turned(2, 10)
    step = truncated_solve(P @ diagonal_j() @ Q.T, P @ F, 0.1)
    assert step.kept == 4
    assert step.delta == pytest.approx(Q @ [-2.0, 3.0, -3.0, -2.0, *ZEROS], abs=1e-9)
    assert step.V.T @ step.V == pytest.approx(np.eye(10), abs=1e-12)


def test_redundancy_numbers_are_the_unkept_part_of_every_row() -> None:
    """Full U: the observations of the kept unknowns have r = 0, those of the dropped ones and
    the zero row r = 1 (sum 11 - kept); turned by P, r_j = sum over the unkept columns of
    (P row j)^2 = 1 - |P[j, :kept]|^2."""
    step = truncated_solve(diagonal_j(), F, 0.25, full=True)
    assert step.U.shape == (11, 11) and step.kept == 3
    assert redundancy_from_svd(step) == pytest.approx([0, 0, 0, *[1] * 8], abs=1e-12)
    P, Q = turned(3, 11), turned(4, 10)
    step = truncated_solve(P @ diagonal_j() @ Q.T, P @ F, 0.25, full=True)
    assert redundancy_from_svd(step) == pytest.approx(1 - np.sum(P[:, :3] ** 2, axis=1),
                                                      abs=1e-9)


def test_a_threshold_that_keeps_datum_values_or_drops_all_is_refused() -> None:
    """10 unknowns, datum defect 6: at most 4 may be kept. 1e-12 keeps all 10 (the 6 datum
    values among them: 'keeps 6 of the 6'); 1.4e-9 (eps 5.6e-9) keeps 5 ('keeps 1'); above 1
    none; 0.125 keeps 4 (10 - 4 = 6: allowed)."""
    with pytest.raises(NetworkError, match=r"^--svd-threshold 1e-12 keeps 6 of the 6 datum "
                       r"singular values \(s_min = 1e-09\): the solution is unbounded; raise "
                       r"the threshold$"):
        truncated_solve(diagonal_j(), F, 1e-12)
    with pytest.raises(NetworkError, match=r"^--svd-threshold 1.4e-09 keeps 1 of the 6 datum "
                       r"singular values \(s_min = 1e-09\)"):
        truncated_solve(diagonal_j(), F, 1.4e-9)
    with pytest.raises(NetworkError, match=r"^--svd-threshold 1.5 drops every singular value$"):
        truncated_solve(diagonal_j(), F, 1.5)
    assert truncated_solve(diagonal_j(), F, 0.125).kept == 4


def test_the_datum_transform_annihilates_the_rigid_motions_and_meets_the_datum() -> None:
    """E = (1, 1), C = (1, 0): C^T E = 1, T = I - E C^T = [[0, 0], [-1, 1]] (by hand);
    T E = 0 and C^T T = 0 for a random 5 x 2 pair."""
    T = datum_transform(np.array([[1.0], [1.0]]), np.array([[1.0], [0.0]]))
    assert T.tolist() == [[0.0, 0.0], [-1.0, 1.0]]
    rng = np.random.default_rng(5)
    E, C = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    T = datum_transform(E, C)
    assert T @ E == pytest.approx(np.zeros((5, 2)), abs=1e-12)
    assert C.T @ T == pytest.approx(np.zeros((2, 5)), abs=1e-12)
    assert T @ T == pytest.approx(T, abs=1e-12)


def network(obs: list[tuple[int, int, int]], n_points: int = 2) -> Network:
    """Stations S0 (segment G0) and S1 (G1); ``obs``: (point, segment, kind) in order
    (relative distances: one dead path per segment)."""
    kinds = np.array([k for _, _, k in obs], dtype=np.int8)
    return Network(point_ids=[f"P{i}" for i in range(n_points)],
                   nominal=np.zeros((n_points, 3)), station_ids=["S0", "S1"],
                   segment_ids=["G0", "G1"], segment_station=np.array([0, 1]),
                   obs_point=np.array([p for p, _, _ in obs]),
                   obs_segment=np.array([g for _, g, _ in obs]),
                   observed=np.where(kinds == DISTANCE, 1000.0, 0.1), obs_kind=kinds)


def linearization(n_obs: int) -> Linearization:
    """Distinct hand-picked values: a_j = (j+1, j+2, -j), w_j = 1/(j+1), rot_j = (7j, 1, -2)."""
    j = np.arange(n_obs, dtype=float)
    return Linearization(a=np.column_stack([j + 1, j + 2, -j]), w=1 / (j + 1),
                         rot=np.column_stack([7 * j, np.ones(n_obs), -2 * np.ones(n_obs)]),
                         f=np.zeros(n_obs), v=np.zeros(n_obs))


def test_the_dense_jacobian_of_distances_by_hand() -> None:
    """Columns: P0 (0-2), P1 (3-5), S0 (6-8), S1 (9-11), dead paths G0 (12), G1 (13). Row j:
    +a_j at its point, -a_j at its station, -w_j at its dead path (model.Linearization)."""
    rows = [(0, 0, 12), (1, 0, 12), (1, 1, 13), (0, 1, 13)]  # point, station, dead-path column
    net = network([(p, st, DISTANCE) for p, st, _ in rows])
    lin = linearization(4)
    J = dense_jacobian(net, lin, Layout.of(net))
    want = np.zeros((4, 14))
    for j, (point, station, dead) in enumerate(rows):
        want[j, 3 * point: 3 * point + 3] = lin.a[j]
        want[j, 6 + 3 * station: 9 + 3 * station] = -lin.a[j]
        want[j, dead] = -lin.w[j]
    assert J.tolist() == want.tolist()


def test_the_dense_jacobian_with_an_angle_keeps_the_padded_distance_rows() -> None:
    """S0 also measures hz to P0: it gets orientation columns 12-14, the dead paths move to
    15, 16; the angle row has +a, -a and rot_j there (no dead path), and the distance rows,
    padded to the angle row's 6 station columns with zeros, keep their -a (the padding adds
    0 to a column already set)."""
    obs = [(0, 0, DISTANCE), (1, 0, DISTANCE), (0, 0, HZ), (1, 1, DISTANCE), (0, 1, DISTANCE)]
    net = network(obs)
    lin = linearization(5)
    J = dense_jacobian(net, lin, Layout.of(net))
    want = np.zeros((5, 17))
    for j, (point, segment, kind) in enumerate(obs):
        want[j, 3 * point: 3 * point + 3] = lin.a[j]
        want[j, 6 + 3 * segment: 9 + 3 * segment] = -lin.a[j]
        if kind == DISTANCE:
            want[j, 15 + segment] = -lin.w[j]
        else:
            want[j, 12:15] = lin.rot[j]
    assert J.tolist() == want.tolist()


def one_station_network(n_points: int) -> Network:
    """S0 (segment G0) measures every point once: 3 n + 3 + 1 unknowns."""
    return Network(point_ids=[f"P{i}" for i in range(n_points)],
                   nominal=np.zeros((n_points, 3)), station_ids=["S0"], segment_ids=["G0"],
                   segment_station=np.array([0]), obs_point=np.arange(n_points),
                   obs_segment=np.zeros(n_points, dtype=int), observed=np.full(n_points, 1e3))


def test_a_network_beyond_the_dense_limit_is_named() -> None:
    """1332 points (3996 columns) + 1 station (3) + 1 dead path = 4000: allowed; 1333 points:
    4003 > 4000, refused with both numbers."""
    net = one_station_network(1333)
    with pytest.raises(NetworkError, match=rf"^--solver svd is dense and limited to "
                       rf"{MAX_UNKNOWNS} unknowns; this network has 4003: use --solver sparse$"):
        dense_jacobian(net, linearization(1333), Layout.of(net))
    net = one_station_network(1332)
    assert dense_jacobian(net, linearization(1332), Layout.of(net)).shape == (1332, 4000)
