"""The column layout of the station unknowns and the observation groups
(app/adjustment/layout.py) of networks built by hand, every column counted on the fingers:
positions 3 per station, then orientations 3 per station that observes angles, then one dead
path per segment (relative distances only)."""

from __future__ import annotations

import numpy as np
import pytest

from app.adjustment.layout import Layout
from app.adjustment.model import Linearization
from app.adjustment.network import DISTANCE, HZ, VT, Network

# (point, segment, kind), interleaved on purpose; segments G0 (S0), G1 (S1), G2 (S2)
OBS = [(0, 1, HZ), (2, 0, DISTANCE), (0, 1, DISTANCE), (0, 0, DISTANCE), (1, 1, VT),
       (1, 0, DISTANCE), (2, 2, HZ), (1, 1, DISTANCE), (2, 1, DISTANCE), (1, 2, DISTANCE)]


def network(obs=OBS, relative: bool = True, refraction=None) -> Network:
    kinds = np.array([k for _, _, k in obs], dtype=np.int8)
    return Network(point_ids=["P0", "P1", "P2"], nominal=np.zeros((3, 3)),
                   station_ids=["S0", "S1", "S2"], segment_ids=["G0", "G1", "G2"],
                   segment_station=np.array([0, 1, 2]),
                   obs_point=np.array([p for p, _, _ in obs]),
                   obs_segment=np.array([g for _, g, _ in obs]),
                   observed=np.where(kinds == DISTANCE, 1000.0, 0.1), obs_kind=kinds,
                   relative=relative, refraction=refraction)


def test_columns_of_positions_orientations_and_dead_paths_by_hand() -> None:
    """S1 and S2 observe angles: positions 0, 3, 6; orientations 9 (S1), 12 (S2); dead paths
    15, 16, 17: q = 18. Absolute distances: no dead path, q = 15."""
    lay = Layout.of(network())
    assert lay.q == 18 and lay.width == 6
    assert lay.position.tolist() == [0, 3, 6]
    assert lay.rotation.tolist() == [-1, 9, 12]
    assert lay.dead_path.tolist() == [15, 16, 17]
    assert lay.refraction is None
    lay = Layout.of(network(relative=False))
    assert lay.q == 15 and lay.dead_path.tolist() == [-1, -1, -1]
    assert next(g.columns.tolist() for g in lay.groups if g.kind == DISTANCE) == [0, 1, 2]


def test_groups_by_segment_then_kind_with_their_points_by_hand() -> None:
    """Groups in the order (segment, kind): G0 distances (readings 1, 3, 5: points 2, 0, 1,
    every point but not in order), G1 distances (2, 7, 8: points 0, 1, 2, every point in
    order), G1 hz (0), G1 vt (4), G2 distances (9), G2 hz (6)."""
    lay = Layout.of(network())
    got = [(g.segment, g.kind, g.station, g.index.tolist(), g.points.tolist(), g.all_points,
            g.columns.tolist()) for g in lay.groups]
    assert got == [
        (0, DISTANCE, 0, [1, 3, 5], [2, 0, 1], False, [0, 1, 2, 15]),
        (1, DISTANCE, 1, [2, 7, 8], [0, 1, 2], True, [3, 4, 5, 16]),
        (1, HZ, 1, [0], [0], False, [3, 4, 5, 9, 10, 11]),
        (1, VT, 1, [4], [1], False, [3, 4, 5, 9, 10, 11]),
        (2, DISTANCE, 2, [9], [1], False, [6, 7, 8, 17]),
        (2, HZ, 2, [6], [2], False, [6, 7, 8, 12, 13, 14]),
    ]


def test_consecutive_points_short_of_all_are_not_every_point() -> None:
    """G0 reads P1, P2 in order (consecutive, but not P0): not every point."""
    obs = [(0, 1, DISTANCE), (1, 1, DISTANCE), (2, 1, DISTANCE), (1, 0, DISTANCE),
           (2, 0, DISTANCE), (0, 2, DISTANCE), (2, 2, DISTANCE)]
    flags = [(g.segment, g.all_points) for g in Layout.of(network(obs)).groups]
    assert flags == [(0, False), (1, True), (2, False)]


def test_a_point_read_twice_in_a_group_is_named() -> None:
    """P0 twice in G1 (exactly twice: the count is > 1)."""
    obs = [(0, 0, DISTANCE), (1, 0, DISTANCE), (0, 1, DISTANCE), (1, 1, DISTANCE),
           (0, 1, DISTANCE)]
    with pytest.raises(ValueError, match=r"^segment G1 observes a point twice$"):
        Layout.of(network(obs))


def test_the_dead_path_column_is_compensated_for_the_air_like_its_reading() -> None:
    """Distance rows: -a, then -w / n (n the reading's air index); angle rows: -a, then rot."""
    n = np.linspace(1.0002, 1.0003, len(OBS))
    net = network(refraction=n)
    lay = Layout.of(net)
    assert lay.refraction is n
    j = np.arange(len(OBS), dtype=float)
    lin = Linearization(a=np.column_stack([j + 1, -j, 2 * j]), w=1 / (j + 2),
                        rot=np.column_stack([j, j + 5, -j]), f=np.zeros(len(OBS)),
                        v=np.zeros(len(OBS)))
    g0, _, hz = lay.groups[:3]
    assert lay.values(g0, lin).tolist() == np.column_stack(
        [-lin.a[[1, 3, 5]], -lin.w[[1, 3, 5]] / n[[1, 3, 5]]]).tolist()
    assert lay.values(hz, lin).tolist() == [[*(-lin.a[0]), *lin.rot[0]]]
