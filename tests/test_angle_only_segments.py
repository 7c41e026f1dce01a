"""A dead-path segment of angles alone (through the API: every row of a measurement table has
a distance): with relative distances its dead path enters no observation, so the network solve
and the direct map refuse it naming the segment (was scipy's "Initial guess is outside of
provided bounds" from the start values, a NaN dead-path start); with absolute distances it has
no dead path and is adjusted like its station's other readings (session 10)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers_small_networks import STATIONS, build

from app.adjustment import NetworkError, adjust
from app.adjustment.network import DISTANCE, HZ, Network

REFUSAL = ("segment S1b (station S1) has angles but no distance reading: its dead path is "
           "determined by nothing; put its angles on a segment of the same station that has "
           "distances, or leave them out")


def angles_apart(net: Network, from_point: int) -> Network:
    """``net`` with station S1's angles of the points from ``from_point`` on a new segment
    S1b (S1's distances stay on S1)."""
    seg = net.obs_segment.copy()
    seg[(net.obs_station == 0) & (net.obs_kind != DISTANCE) & (net.obs_point >= from_point)] = (
        net.n_segments)
    return dataclasses.replace(net, segment_ids=[*net.segment_ids, "S1b"],
                               segment_station=np.append(net.segment_station, 0),
                               obs_segment=seg)


def absolute(net: Network, truth: np.ndarray) -> Network:
    """The network with absolute distances to the true points (no dead path), angles kept."""
    length = np.linalg.norm(truth[net.obs_point] - STATIONS[net.obs_station], axis=1)
    return dataclasses.replace(net, relative=False, observed=np.where(
        net.obs_kind == DISTANCE, length, net.observed))


@pytest.mark.parametrize("from_point", [0, 8])
def test_relative_distances_refuse_a_segment_of_angles_alone(from_point: int) -> None:
    """All of S1's angles, or those of half its points, on a segment without a distance: the
    refusal names the segment and its first reading."""
    net = angles_apart(build(angles=True)[0], from_point)
    with pytest.raises(NetworkError) as exc:
        adjust(net)
    assert str(exc.value) == REFUSAL
    assert exc.value.column == "segment"
    assert exc.value.observation == int(np.flatnonzero(net.obs_segment == net.n_segments - 1)[0])


def test_the_direct_map_refuses_it_alike() -> None:
    from test_direct_core import _kin, angles_network

    from app.errormap.direct import identify_direct

    truth, p, t, net = angles_network()
    with pytest.raises(NetworkError, match=r"^segment S1b \(station S1\) has angles but no "):
        identify_direct(_kin(truth), angles_apart(net, 8), p, t, 2)


def test_absolute_distances_adjust_a_segment_of_angles_alone() -> None:
    """No dead path: the segment is only a label, and the points are those of the same
    readings on one segment (to 1e-9 mm) with the same σ0."""
    net, truth = build(angles=True)
    plain = adjust(absolute(net, truth))
    apart = adjust(absolute(angles_apart(net, 8), truth))
    np.testing.assert_allclose(apart.state.points, plain.state.points, rtol=0, atol=1e-9)
    assert apart.test.sigma0 == pytest.approx(plain.test.sigma0, rel=1e-9)


def test_a_station_of_angles_alone_is_refused() -> None:
    """S6's distances turned into hz readings (absolute, where no dead path would complain):
    eq. 9-13 have nothing to start it from."""
    net, truth = build(angles=True)
    net = absolute(net, truth)
    kind = np.where(net.obs_station == 5, HZ, net.obs_kind).astype(np.int8)
    net = Network(net.point_ids, net.nominal, net.station_ids, net.segment_ids,
                  net.segment_station, net.obs_point, net.obs_segment, net.observed, False,
                  obs_kind=kind)
    with pytest.raises(NetworkError) as exc:
        adjust(net)
    assert str(exc.value) == ("station S6 has no distance reading, only angles: a station "
                              "needs distances (its start values, eq. 9-13, are made of them)")
