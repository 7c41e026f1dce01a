"""The refusals and warnings of app/adjustment/checks.py, word for word, on networks and station
layouts written out by hand (counts, rank defects of hand-made matrices, station planes).
Fast (no adjustment), for mutation testing (docs/testing.md)."""

from __future__ import annotations

import numpy as np
import pytest

from app.adjustment import checks
from app.adjustment.model import State
from app.adjustment.network import DISTANCE, HZ, VT, Network, NetworkError

CUBE = np.array([[0, 0, 0], [1000, 0, 0], [0, 1000, 0], [0, 0, 1000], [1000, 1000, 1000],
                 [1000, 0, 1000], [0, 1000, 1000], [1000, 1000, 0]], dtype=float)


def network(seen: dict[int, list[int]], n: int, relative: bool = True,
            angles: dict[int, list[int]] | None = None, segments: list[int] | None = None,
            ) -> Network:
    """Station k reads a distance to every point in seen[k] (in that order) and hz + vt to every
    point in angles[k]; one segment per station unless ``segments`` gives each segment's
    station (a station's readings then go to its segments in turn)."""
    m = len(seen)
    seg_station = np.arange(m) if segments is None else np.array(segments)
    point, segment, kind = [], [], []
    for k in range(m):
        own = np.flatnonzero(seg_station == k)
        for j, i in enumerate(seen[k]):
            point.append(i)
            segment.append(own[j % len(own)])
            kind.append(DISTANCE)
        for i in (angles or {}).get(k, []):
            point += [i, i]
            segment += [own[0]] * 2
            kind += [HZ, VT]
    return Network([f"P{i + 1}" for i in range(n)], np.zeros((n, 3)),
                   [f"S{k + 1}" for k in range(m)],
                   [f"G{g + 1}" for g in range(len(seg_station))], seg_station,
                   np.array(point), np.array(segment), np.ones(len(point)), relative,
                   obs_kind=np.array(kind, dtype=np.int8))


def refusal(net: Network) -> NetworkError:
    with pytest.raises(NetworkError) as exc:
        checks.check_counts(net)
    return exc.value


ALL12 = list(range(12))


def test_a_network_with_enough_readings_passes() -> None:
    checks.check_counts(network({k: ALL12 for k in range(4)}, 12))  # 48 >= 36 + 12 + 4 - 6
    checks.check_counts(network({k: ALL12[:9] for k in range(4)}, 9, relative=False))
    assert checks.min_points_per_station(True) == 5 and checks.min_points_per_station(False) == 4


def test_a_point_seen_from_two_stations_is_named_with_its_first_reading() -> None:
    two_of = [i for i in ALL12 if i not in (4, 9)]  # P5 and P10 seen by S1 and S2 only
    seen = {0: ALL12, 1: ALL12, 2: two_of, 3: two_of}
    net = network(seen, 12)
    e = refusal(net)
    assert str(e) == ("point P5 is seen from 2 station(s); a point needs at least 3 (2 point(s) "
                      "affected)")
    assert (e.observation, e.column) == (4, "point")
    # a point with angles needs no third station
    checks.check_counts(network(seen, 12, angles={0: ALL12}))
    # none left
    none = network({0: ALL12[1:], 1: ALL12[1:], 2: ALL12[1:], 3: ALL12[1:]}, 12)
    e = refusal(none)
    assert str(e) == ("point P1 is seen from 0 station(s) (none left: its readings are on "
                      "dead-path segments of a single reading, left out); a point needs at least "
                      "3 (1 point(s) affected)")
    assert e.observation is None


@pytest.mark.parametrize("relative", [True, False])
def test_a_station_that_sees_too_few_points_is_named(relative: bool) -> None:
    need = 5 if relative else 4
    seen = {0: ALL12, 1: ALL12, 2: ALL12, 3: ALL12, 4: ALL12[3: 3 + need - 1]}
    e = refusal(network(seen, 12, relative))
    kind = "relative" if relative else "absolute"
    assert str(e) == (f"station S5 sees {need - 1} point(s); a station with {kind} distances "
                      f"needs at least {need}")
    assert (e.observation, e.column) == (48, "station")
    seen[4] = ALL12[3: 3 + need]
    checks.check_counts(network(seen, 12, relative))


def test_a_station_with_nothing_left_says_why() -> None:
    net = network({0: ALL12, 1: ALL12, 2: ALL12, 3: ALL12, 4: []}, 12)
    e = refusal(net)
    assert str(e) == ("station S5 sees 0 point(s) (none left: a dead-path segment of a single "
                      "reading carries no information, a point seen from too few stations has "
                      "no position: both are left out); a station with relative distances needs "
                      "at least 5")
    assert e.observation is None


def test_a_segment_of_one_observation_is_named() -> None:
    # S1's readings alternate between G1 and G5; G5 gets one of its 11
    seen = {0: ALL12[:11], 1: ALL12, 2: ALL12, 3: ALL12}
    net = network(seen, 12, segments=[0, 1, 2, 3, 0])
    obs_segment = np.where(np.arange(net.n_observations) < 11, 0, net.obs_segment)
    obs_segment[7] = 4
    net = Network(net.point_ids, net.nominal, net.station_ids, net.segment_ids,
                  net.segment_station, net.obs_point, obs_segment, net.observed, True)
    e = refusal(net)
    assert str(e) == ("segment G5 has 1 observation; its dead path would absorb it (a segment "
                      "needs at least 2)")
    assert (e.observation, e.column) == (7, "segment")
    absolute = Network(net.point_ids, net.nominal, net.station_ids, net.segment_ids,
                       net.segment_station, net.obs_point, obs_segment, net.observed, False)
    checks.check_counts(absolute)  # no dead path to absorb it
    obs_segment[8] = 4  # two observations: enough
    checks.check_counts(Network(net.point_ids, net.nominal, net.station_ids, net.segment_ids,
                                net.segment_station, net.obs_point, obs_segment, net.observed,
                                True))
    obs_segment[[7, 8]] = 0  # none: the last segment is still named
    e = refusal(Network(net.point_ids, net.nominal, net.station_ids, net.segment_ids,
                        net.segment_station, net.obs_point, obs_segment, net.observed, True))
    assert str(e) == ("segment G5 has 0 observation; its dead path would absorb it (a segment "
                      "needs at least 2)")
    assert e.observation is None


def test_too_few_observations_name_the_count_rule() -> None:
    # 4 stations x 10 points: 40 observations, 3·10 + 3·4 + 4 - 6 = 40 unknowns: solvable
    checks.check_counts(network({k: ALL12[:10] for k in range(4)}, 10))
    e = refusal(network({k: ALL12[:9] for k in range(4)}, 9))
    assert str(e) == ("network cannot be solved: 36 observations from 4 stations to 9 points, "
                      "but 3n + 3m + s - 6 = 3·9 + 3·4 + 4 - 6 = 37 unknowns (m·n >= 3n + 4m - 6 "
                      "with one segment per station)")
    assert (e.observation, e.column) == (None, None)
    e = refusal(network({k: ALL12[:5] for k in range(4)}, 5, relative=False))
    assert str(e) == ("network cannot be solved: 20 observations from 4 stations to 5 points, "
                      "but 3n + 3m - 6 = 3·5 + 3·4 - 6 = 21 unknowns (m·n >= 3n + 3m - 6)")
    # S1 with angles to P1: 3 orientation unknowns, the angles count
    net = network({k: ALL12[:9] for k in range(4)}, 9, angles={0: [0]})
    e = refusal(net)
    assert str(e) == ("network cannot be solved: 38 observations from 4 stations to 9 points, "
                      "but 3n + 3m + 3·1 oriented + 4 dead paths - 6 = 40 unknowns (every "
                      "observation counts: distances and angles)")
    net = network({k: ALL12[:5] for k in range(4)}, 5, relative=False, angles={0: [0], 1: [1]})
    e = refusal(net)
    assert str(e) == ("network cannot be solved: 24 observations from 4 stations to 5 points, "
                      "but 3n + 3m + 3·2 oriented - 6 = 27 unknowns (every observation counts: "
                      "distances and angles)")


def test_distinct_counts() -> None:
    key = np.array([0, 0, 0, 2, 2, 1])
    value = np.array([3, 3, 1, 0, 4, 4])
    np.testing.assert_array_equal(checks._distinct_counts(key, value, 4), [2, 1, 2, 0])
    np.testing.assert_array_equal(checks._distinct_counts(key[:0], value[:0], 2), [0, 0])


def test_station_rank_defect_of_hand_made_systems() -> None:
    """Eigenvalues of R_ss scaled by N_ss's diagonal: 1e-11 of the largest is zero, 1e-9 not;
    the first 6 count as the datum whatever they are; the condition is √(max/min) of the rest."""
    q = 9
    rng = np.random.default_rng(2)
    basis, _ = np.linalg.qr(rng.normal(size=(q, q)))
    eig = np.array([0, 0, 0, 0, 0, 0, 1e-11, 0.04, 1.0])
    d = np.array([1.0, 4.0, 9.0, 1e2, 1e4, 1.0, 25.0, 1.0, 1e-2])  # N_ss diagonal
    scaled = basis @ np.diag(eig) @ basis.T
    R = scaled * np.outer(np.sqrt(d), np.sqrt(d))
    defect, null, condition = checks.station_rank_defect(R, np.diag(d))
    assert defect == 7
    assert condition == pytest.approx(np.sqrt(1.0 / 0.04), rel=1e-8)
    # the null vectors, scaled back: R null = 0, and they span the 7 zero directions
    assert np.abs(R @ null).max() < 1e-9 * np.abs(R).max()
    expected = basis[:, :7] / np.sqrt(d)[:, None]
    _, s, _ = np.linalg.svd(np.hstack([null, expected]))
    assert s[7] < 1e-6 * s[0]  # the same 7-dimensional space
    eig[6] = 1e-9
    R = (basis @ np.diag(eig) @ basis.T) * np.outer(np.sqrt(d), np.sqrt(d))
    defect, null, condition = checks.station_rank_defect(R, np.diag(d))
    assert defect == 6 and null.shape == (q, 6)
    assert condition == pytest.approx(np.sqrt(1.0 / 1e-9), rel=1e-4)
    # the datum's 6 count even if rounding makes them positive; a small system is all datum
    eig[:6] = 0.5
    R = (basis @ np.diag(eig) @ basis.T) * np.outer(np.sqrt(d), np.sqrt(d))
    assert checks.station_rank_defect(R, np.diag(d))[0] == 6
    defect, null, condition = checks.station_rank_defect(np.eye(4) * 1e-20, np.eye(4))
    assert (defect, null.shape, condition) == (4, (4, 4), float("inf"))
    # eigenvalues all below 1: "zero" is relative to max(largest, 1)
    small = (basis @ np.diag([0, 0, 0, 0, 0, 0, 7e-11, 1e-3, 0.5]) @ basis.T)
    assert checks.station_rank_defect(small, np.eye(q))[0] == 7  # not 1e-10 × 0.5
    small = (basis @ np.diag([0, 0, 0, 0, 0, 0, 2e-10, 1e-3, 0.5]) @ basis.T)
    assert checks.station_rank_defect(small, np.eye(q))[0] == 6
    # a largest eigenvalue above 1 scales the tolerance up
    large = (basis @ np.diag([0, 0, 0, 0, 0, 0, 2e-10, 0.5, 3.0]) @ basis.T)
    assert checks.station_rank_defect(large, np.eye(q))[0] == 7
    # an empty diagonal entry (a dead path without readings) does not divide by zero
    d0 = d.copy()
    d0[4] = 0.0
    defect, _, _ = checks.station_rank_defect(R * 0 + np.diag(d0), np.diag(d0))
    assert defect == 6


def state_of(stations: np.ndarray) -> State:
    return State(np.zeros((1, 3)), np.asarray(stations, dtype=float), np.zeros(len(stations)))


def stations_network(m: int, angles: bool = False) -> Network:
    return network({k: list(range(5)) for k in range(m)}, 5, angles={0: [0]} if angles else None)


RECT = np.array([[0, 0], [4000, 0], [4000, 1000], [0, 1000]], dtype=float)
"""Four stations on a 4 × 1 m rectangle: centred singular values 4000 and 1000 mm in the plane
(the largest and the middle one differ)."""


def on_rect(z) -> np.ndarray:
    return np.column_stack([RECT, np.asarray(z, dtype=float)])


def svals(stations: np.ndarray) -> np.ndarray:
    return np.linalg.svd(stations - stations.mean(axis=0), compute_uv=False)


def test_flat_layout_warning() -> None:
    """Flatness = s_min / s_max of the centred stations; the out-of-plane spread s_min / √m."""
    stations = on_rect([0.0, 0.0, 0.0, 200.0])
    s = svals(stations)
    assert s[-1] / s[0] < 0.1 and abs(s[-1] / s[1] - s[-1] / s[0]) > 0.05
    net = stations_network(4)
    assert checks.flat_layout_warning(net, state_of(stations), 0.9876) == [
        f"weak layout: the 4 stations (S1, S2, S3, S4) lie nearly in one plane (flatness "
        f"{s[-1] / s[0]:.2g} < 0.1, out-of-plane spread {s[-1] / 2:.3g} mm): the point "
        "uncertainty grows as 1 / flatness (max u = 987.6 µm); move at least one station out of "
        "that plane"]
    assert checks.flat_layout_warning(stations_network(4, angles=True), state_of(stations),
                                      0.01) == []
    assert checks.flat_layout_warning(stations_network(3), state_of(stations[:3]), 0.01) == []
    lifted = on_rect([0.0, 0.0, 0.0, 2000.0])
    assert svals(lifted)[-1] / svals(lifted)[0] > 0.1
    assert checks.flat_layout_warning(net, state_of(lifted), 0.01) == []
    # a solid layout a millimetre across is not flat; coincident stations are (flatness 0)
    tiny = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0], [0, 0, 0.5]])
    assert checks.flat_layout_warning(net, state_of(tiny), 0.01) == []
    assert "(flatness 0 < 0.1" in checks.flat_layout_warning(net, state_of(np.zeros((4, 3))),
                                                             0.0)[0]
    # either side of the ratio
    t = np.array([1.0, -1.0, 1.0, -1.0])
    square = np.column_stack([[-1000.0, 1000.0, 1000.0, -1000.0],
                              [-1000.0, -1000.0, 1000.0, 1000.0], 100.0 * t])
    ratio = svals(square)[-1] / svals(square)[0]
    assert ratio == pytest.approx(0.1, rel=1e-12)
    assert checks.flat_layout_warning(net, state_of(square * [1, 1, 1.001]), 0.01) == []
    assert len(checks.flat_layout_warning(net, state_of(square * [1, 1, 0.999]), 0.01)) == 1


def test_failure_cause_names_nearly_coplanar_stations() -> None:
    net = stations_network(4)
    for height, named in ((30.0, True), (100.0, False)):
        st = on_rect([0.0, 0.0, 0.0, height])
        s = svals(st)
        assert (s[-1] < 1e-2 * s[0]) == named and s[-1] > 1e-2 * s[1]
        text = checks.failure_cause(net, state_of(st), "it diverged")
        if named:
            assert text == ("degenerate layout: the 4 stations (S1, S2, S3, S4) lie nearly in "
                            f"one plane (out-of-plane spread {s[-1] / 2:.2f} mm), so it "
                            "diverged; move at least one station out of that plane")
        else:
            assert text == "it diverged"
    two = stations_network(2)
    assert checks.failure_cause(two, state_of(np.zeros((2, 3))), "it diverged") == "it diverged"
    st3 = np.array([[0, 0, 0], [1000, 0, 0], [0, 1000, 0.0]])
    assert checks.failure_cause(stations_network(3), state_of(st3), "x").startswith(
        "degenerate layout: the 3 stations (S1, S2, S3) lie nearly in one plane")


def test_weak_geometry_names_the_plane_or_the_height() -> None:
    net = stations_network(4)
    flat = on_rect([300.0, 300.0, 300.0, 303.0])  # 3 mm: below 1e-3 × 4000, above 1e-3 × 1000
    s = svals(flat)
    assert s[-1] > 1e-3 * s[1]
    assert checks.describe_weak_geometry(net, state_of(flat), 7) == (
        f"degenerate layout: the 4 stations (S1, S2, S3, S4) are all at one height (out-of-plane "
        f"spread {s[-1] / 2:.3f} mm): 1 rank defect(s) beyond the 6 of the datum (4 stations in "
        "one plane leave 2 direction(s) undetermined); move at least one station out of that "
        "plane")
    tilted = on_rect(0.5 * RECT[:, 0])  # a tilted plane: heights 0..2000 mm
    assert checks.describe_weak_geometry(net, state_of(tilted), 8) == (
        "degenerate layout: the 4 stations (S1, S2, S3, S4) are in one plane (out-of-plane "
        "spread 0.000 mm): 2 rank defect(s) beyond the 6 of the datum (4 stations in one plane "
        "leave 2 direction(s) undetermined); move at least one station out of that plane")
    solid = on_rect([0.0, 0.0, 0.0, 800.0])
    assert checks.describe_weak_geometry(net, state_of(solid), 7) == (
        "degenerate layout: 1 rank defect(s) beyond the 6 of the datum; the station geometry "
        "(S1, S2, S3, S4) does not determine the network")
    three = np.array([[0.0, 0.0, 0.0], [1000.0, 0.0, 500.0], [0.0, 1000.0, 0.0]])
    assert checks.describe_weak_geometry(stations_network(3), state_of(three), 7) == (
        "degenerate layout: the 3 stations (S1, S2, S3) are in one plane (out-of-plane spread "
        "0.000 mm): 1 rank defect(s) beyond the 6 of the datum (3 stations in one plane leave 3 "
        "direction(s) undetermined); move at least one station out of that plane")
    pair = np.array([[0.0, 0.0, 0.0], [1000.0, 0.0, 0.0]])  # fewer than 3: no plane named
    assert checks.describe_weak_geometry(stations_network(2), state_of(pair), 7) == (
        "degenerate layout: 1 rank defect(s) beyond the 6 of the datum; the station geometry "
        "(S1, S2) does not determine the network")
