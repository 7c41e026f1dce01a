"""The network's data (app/adjustment/network.py) on a network small enough to write out by
hand: 3 points, 2 stations, 3 segments (S1 re-homed), 7 readings of which 2 angles. Fast, for
mutation testing (docs/testing.md)."""

from __future__ import annotations

import numpy as np
import pytest

from app.adjustment.network import DATUM_DEFECT, DISTANCE, HZ, VT, Network, NetworkError

#                     0         1    2   3         4   5         6
OBS_POINT = np.array([0,        1,   2,  0,        2,  1,        2])
OBS_SEGMENT = np.array([0,      0,   2,  1,        1,  1,        1])
OBS_KIND = np.array([DISTANCE, HZ, DISTANCE, DISTANCE, VT, DISTANCE, DISTANCE], dtype=np.int8)
OBSERVED = np.array([100.0,    0.5, 300.0, 400.0,  1.2, 600.0,    700.0])


def tiny(**kw) -> Network:
    """Segments A (S1), B (S2) and A2 (S1 re-homed); S1 reads an hz in A, S2 a vt in B."""
    args = dict(point_ids=["P1", "P2", "P3"], nominal=np.arange(9.0).reshape(3, 3),
                station_ids=["S1", "S2"], segment_ids=["A", "B", "A2"],
                segment_station=np.array([0, 1, 0]), obs_point=OBS_POINT,
                obs_segment=OBS_SEGMENT, observed=OBSERVED, obs_kind=OBS_KIND)
    return Network(**{**args, **kw})


def test_defaults_and_counts() -> None:
    net = tiny()
    np.testing.assert_array_equal(net.obs_rows, [-1] * 7)
    assert net.obs_rows.dtype.kind == "i"  # file lines, printed in messages ("line -1")
    np.testing.assert_array_equal(net.station_angles, [True, True])
    assert net.station_angles.dtype == bool
    np.testing.assert_array_equal(net.obs_station, [0, 0, 0, 1, 1, 1, 1])
    assert (net.n_points, net.n_stations, net.n_segments, net.n_observations) == (3, 2, 3, 7)
    assert net.relative and net.refraction is None and net.n_oriented == 2
    assert net.n_unknowns == 3 * 3 + 3 * 2 + 3 * 2 + 3
    np.testing.assert_array_equal(net.kind_mask(VT), OBS_KIND == VT)
    assert net.observed_geometric is net.observed
    assert DATUM_DEFECT == 6
    # only the angles of S2: S1 has no orientation unknowns
    kind = np.where(OBS_KIND == HZ, DISTANCE, OBS_KIND).astype(np.int8)
    one = tiny(obs_kind=kind)
    np.testing.assert_array_equal(one.station_angles, [False, True])
    assert one.n_unknowns == 9 + 6 + 3 + 3 and one.n_oriented == 1
    plain = tiny(obs_kind=None, relative=False)
    np.testing.assert_array_equal(plain.obs_kind, [DISTANCE] * 7)
    assert plain.obs_kind.dtype == np.int8
    np.testing.assert_array_equal(plain.station_angles, [False, False])
    assert plain.n_unknowns == 9 + 6
    rows = np.arange(7) + 20
    assert tiny(obs_rows=rows).obs_rows is rows


def test_observed_geometric_divides_by_the_air_index() -> None:
    n = np.array([1.0, 1.0, 1.0003, 1.0002, 1.0, 1.0001, 1.0002])
    net = tiny(refraction=n)
    np.testing.assert_array_equal(net.observed_geometric, OBSERVED / n)


def test_subset_keeps_ids_and_indices() -> None:
    n = 1.0 + np.arange(7) * 1e-5
    net = tiny(obs_rows=np.arange(7) + 20, refraction=n)
    keep = np.array([True, True, True, False, False, True, False])
    sub = net.subset(keep)
    assert (sub.point_ids, sub.station_ids, sub.segment_ids) == (net.point_ids, net.station_ids,
                                                                 net.segment_ids)
    assert sub.nominal is net.nominal and sub.relative
    np.testing.assert_array_equal(sub.segment_station, [0, 1, 0])
    np.testing.assert_array_equal(sub.obs_point, [0, 1, 2, 1])
    np.testing.assert_array_equal(sub.obs_segment, [0, 0, 2, 1])
    np.testing.assert_array_equal(sub.observed, [100.0, 0.5, 300.0, 600.0])
    np.testing.assert_array_equal(sub.obs_rows, [20, 21, 22, 25])
    np.testing.assert_array_equal(sub.obs_kind, [DISTANCE, HZ, DISTANCE, DISTANCE])
    flags = net.subset(keep.astype(int).tolist())  # 0/1 flags, not indices
    np.testing.assert_array_equal(flags.obs_rows, sub.obs_rows)
    np.testing.assert_array_equal(sub.refraction, n[keep])
    np.testing.assert_array_equal(sub.station_angles, [True, True])  # kept, not re-derived
    assert tiny(relative=False).subset(keep).relative is False
    assert tiny().subset(keep).refraction is None


def test_without_segments_reindexes_what_is_left() -> None:
    net = tiny(obs_rows=np.arange(7) + 20)
    out = net.without_segments(np.array([1, 0, 0]))  # segment A (0/1 are taken as booleans)
    assert out.segment_ids == ["B", "A2"]
    np.testing.assert_array_equal(out.segment_station, [1, 0])
    np.testing.assert_array_equal(out.obs_segment, [1, 0, 0, 0, 0])
    np.testing.assert_array_equal(out.obs_rows, [22, 23, 24, 25, 26])
    np.testing.assert_array_equal(out.obs_point, [2, 0, 2, 1, 2])
    mid = net.without_segments(np.array([False, True, False]))  # B: A2 becomes 1
    assert mid.segment_ids == ["A", "A2"]
    np.testing.assert_array_equal(mid.segment_station, [0, 0])
    np.testing.assert_array_equal(mid.obs_segment, [0, 0, 1])
    np.testing.assert_array_equal(mid.observed, [100.0, 0.5, 300.0])
    with pytest.raises(IndexError):  # one flag per segment
        net.without_segments(np.array([False, True]))


def test_a_network_error_names_its_observation_and_column() -> None:
    e = NetworkError("station S1 sees 2 point(s)", observation=4, column="station")
    assert (str(e), e.observation, e.column) == ("station S1 sees 2 point(s)", 4, "station")
    bare = NetworkError("network cannot be solved")
    assert (bare.observation, bare.column) == (None, None)
    assert isinstance(bare, ValueError)
