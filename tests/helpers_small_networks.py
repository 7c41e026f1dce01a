"""Small hand-built multilateration networks and a dense Jacobian of their residuals by central
differences, for fast tests of the adjustment against independent truth
(test_redundancy_core.py, test_solve_core.py)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from app.adjustment.model import State, residuals
from app.adjustment.network import DISTANCE, HZ, VT, Network

STATIONS = np.array([[-900.0, -700.0, 300.0], [950.0, -650.0, 500.0], [1000.0, 800.0, 200.0],
                     [-850.0, 900.0, 650.0], [50.0, -1100.0, 900.0], [100.0, 1200.0, -300.0]])
SEEN_BY = [6, 6, 6, 6, 5, 5, 5, 4, 4, 4, 3, 3, 6, 4, 5, 6]  # stations that see point i


def build(angles: bool, seed: int = 3) -> tuple[Network, np.ndarray]:
    """A 6-station, 16-point network; station 1 re-homed half way (a second segment); with
    ``angles`` station 0 measures hz and vt too. Returns it and the true points, mm."""
    rng = np.random.default_rng(seed)
    truth = rng.uniform(-400, 400, (len(SEEN_BY), 3)) * [1, 1, 0.5]
    point, station, kind = [], [], []
    for i, m in enumerate(SEEN_BY):
        # which m stations: a different subset per point, station 0 always (its angles)
        others = rng.permutation(np.arange(1, len(STATIONS)))[: m - 1]
        for k in [0, *others]:
            for what in (DISTANCE, HZ, VT) if angles and k == 0 else (DISTANCE,):
                point.append(i)
                station.append(k)
                kind.append(what)
    point, station, kind = np.array(point), np.array(station), np.array(kind, dtype=np.int8)
    order = rng.permutation(len(point))  # not sorted by point
    point, station, kind = point[order], station[order], kind[order]
    segment = station.copy()
    segment[(station == 1) & (point >= 6)] = len(STATIONS)  # S2 re-homed: segment S2b
    segment_station = np.append(np.arange(len(STATIONS)), 1)
    dead = rng.uniform(100, 300, len(segment_station))
    diff = truth[point] - STATIONS[station]
    length = np.linalg.norm(diff, axis=1)
    observed = np.where(kind == DISTANCE, length - dead[segment], 0.0)
    observed[kind == HZ] = np.arctan2(diff[kind == HZ, 1], diff[kind == HZ, 0])
    observed[kind == VT] = np.arctan2(np.hypot(diff[kind == VT, 0], diff[kind == VT, 1]),
                                      diff[kind == VT, 2])
    observed += np.where(kind == DISTANCE, 2e-4, 1e-6) * rng.standard_normal(len(observed))
    net = Network([f"P{i}" for i in range(len(SEEN_BY))], truth + rng.normal(0, 0.05, truth.shape),
                  [f"S{k + 1}" for k in range(len(STATIONS))],
                  [f"S{k + 1}" for k in range(len(STATIONS))] + ["S2b"], segment_station,
                  point, segment, observed, True, obs_kind=kind)
    return net, truth


def dense_jacobian_by_differences(net: Network, state: State, sigma: np.ndarray) -> np.ndarray:
    """Whitened Jacobian d(v/σ)/d(points, stations, orientations, dead paths) (the order of
    app/adjustment/layout.py), central
    differences (h = 1e-4 mm, 1e-7 rad) of ``model.residuals``: independent of the solver."""
    columns = []

    def v(s: State) -> np.ndarray:
        return residuals(net, s) / sigma

    def shifted(name: str) -> None:
        values = getattr(state, name)
        for idx in np.ndindex(values.shape):
            plus, minus = state.copy(), state.copy()
            getattr(plus, name)[idx] += 1e-4
            getattr(minus, name)[idx] -= 1e-4
            columns.append((v(plus) - v(minus)) / 2e-4)

    shifted("points")
    shifted("stations")
    for k in np.flatnonzero(net.station_angles):
        for c in range(3):
            plus, minus = state.copy(), state.copy()
            e = np.zeros(3)
            e[c] = 1e-7
            plus.orientation[k] = Rotation.from_rotvec(e).as_matrix() @ plus.orientation[k]
            minus.orientation[k] = Rotation.from_rotvec(-e).as_matrix() @ minus.orientation[k]
            columns.append((v(plus) - v(minus)) / 2e-7)
    if net.relative:
        shifted("dead_path")
    return np.column_stack(columns)


def seen_by_all(stations: np.ndarray, n: int = 12, seed: int = 1, noise: float = 2e-4,
                turns: np.ndarray | None = None) -> tuple[Network, np.ndarray, np.ndarray]:
    """Relative distances from every station to each of ``n`` points (one segment per station,
    dead paths 100..300 mm, noise ``noise`` mm); nominal = truth + 0.05 mm. With ``turns``
    (m, 3, 3), the rotations from each tracker's frame to the network frame, every reading has
    hz and vt too (noise ``noise`` / 1000 rad), measured in the tracker's frame
    x_l = R_kᵀ (p_i − S_k). Returns the network, the true points and the true dead paths, mm."""
    rng = np.random.default_rng(seed)
    truth = rng.uniform(-400, 400, (n, 3)) * [1, 1, 0.5]
    m = len(stations)
    point, segment = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
    dead = rng.uniform(100, 300, m)
    observed = np.linalg.norm(truth[point] - stations[segment], axis=1) - dead[segment]
    observed += noise * rng.standard_normal(len(point))
    kind = np.full(len(point), DISTANCE, dtype=np.int8)
    if turns is not None:
        local = np.einsum("nji,nj->ni", turns[segment], truth[point] - stations[segment])
        hz = np.arctan2(local[:, 1], local[:, 0])
        vt = np.arctan2(np.hypot(local[:, 0], local[:, 1]), local[:, 2])
        angles = np.column_stack([hz, vt]) + noise / 1000 * rng.standard_normal((len(point), 2))
        observed = np.column_stack([observed, angles]).ravel()
        kind = np.tile(np.array([DISTANCE, HZ, VT], dtype=np.int8), len(point))
        point, segment = np.repeat(point, 3), np.repeat(segment, 3)
    names = [f"S{k + 1}" for k in range(m)]
    net = Network([f"P{i}" for i in range(n)], truth + rng.normal(0, 0.05, truth.shape), names,
                  names, np.arange(m), point, segment, observed, True, obs_kind=kind)
    return net, truth, dead
