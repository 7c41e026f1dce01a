"""Thin points left out (app/adjustment/prune.py, review 4 #2) on networks built by hand, so
that every rule is held by a case whose answer is counted on the fingers (review 6, PR1, PR2):
a point needs 3 stations unless an angle observes it; leaving a point out can leave a
dead-path segment with a single reading, which goes too, and the network returned is the one
without it."""

from __future__ import annotations

import numpy as np

from app.adjustment.network import DISTANCE, HZ, VT, Network
from app.adjustment.prune import leave_out_thin_points, thin_points, without_points


def network(points: list[str], segments: list[tuple[str, int]],
            obs: list[tuple[str, str, int]], stations: int) -> Network:
    """``obs``: (point, segment, kind) in order; distances 1000 mm + row, angles 0.1 rad."""
    seg_ids = [s for s, _ in segments]
    kinds = np.array([k for _, _, k in obs], dtype=np.int8)
    return Network(point_ids=points, nominal=np.arange(3.0 * len(points)).reshape(-1, 3),
                   station_ids=[f"S{i}" for i in range(stations)], segment_ids=seg_ids,
                   segment_station=np.array([st for _, st in segments]),
                   obs_point=np.array([points.index(p) for p, _, _ in obs]),
                   obs_segment=np.array([seg_ids.index(s) for _, s, _ in obs]),
                   observed=np.where(kinds == DISTANCE, 1000.0 + np.arange(len(obs)), 0.1),
                   obs_rows=np.arange(1, len(obs) + 1), obs_kind=kinds)


def test_an_angle_observed_point_needs_no_third_station() -> None:
    """P seen from S0 and S1 with S0's hz and vt: its angles fix what a third distance would;
    Q seen from the same two stations by distances only is thin (review 6, PR1)."""
    segs = [("S0", 0), ("S1", 1), ("S2", 2)]
    obs = [(p, s, DISTANCE) for p in ("A", "B") for s in ("S0", "S1", "S2")]
    obs += [("P", "S0", DISTANCE), ("P", "S0", HZ), ("P", "S0", VT), ("P", "S1", DISTANCE)]
    obs += [("Q", "S0", DISTANCE), ("Q", "S1", DISTANCE)]
    net = network(["A", "B", "P", "Q"], segs, obs, 3)
    assert thin_points(net).tolist() == [3]


def test_a_segment_left_with_one_reading_goes_and_the_network_is_the_one_without_it() -> None:
    """Q is seen from S0 and from S3's second dead-path segment S3.2, which it shares with G0:
    Q is left out (2 stations), then S3.2 holds G0's reading alone, which its own dead path
    absorbs: left out too, in the second pass, and the network returned has neither (review 6,
    PR2: it returned the network of the first pass, S3.2 still in it)."""
    segs = [("S0", 0), ("S1", 1), ("S2", 2), ("S3", 3), ("S3.2", 3)]
    goods = ["G0", "G1", "G2", "G3"]
    obs = [(g, s, DISTANCE) for g in goods for s in ("S0", "S1", "S2", "S3")]
    obs += [("Q", "S0", DISTANCE), ("Q", "S3.2", DISTANCE), ("G0", "S3.2", DISTANCE)]
    net = network([*goods, "Q"], segs, obs, 4)
    assert thin_points(net).tolist() == [4]
    out, notes = leave_out_thin_points(net)
    assert out.point_ids == goods and out.segment_ids == ["S0", "S1", "S2", "S3"]
    assert out.n_observations == 16 and out.obs_rows.tolist() == list(range(1, 17))
    assert len(notes) == 2
    assert notes[0].startswith("left out: point Q is seen from 2 stations (S0, S3), a point "
                               "needs at least 3")
    assert notes[1] == ("segment S3.2 has one reading (line 19, point G0): its dead path "
                        "absorbs it, so it is left out")
    assert thin_points(out).size == 0


def test_a_network_with_no_thin_point_is_returned_as_it_is() -> None:
    segs = [("S0", 0), ("S1", 1), ("S2", 2)]
    obs = [(p, s, DISTANCE) for p in ("A", "B") for s in ("S0", "S1", "S2")]
    net = network(["A", "B"], segs, obs, 3)
    out, notes = leave_out_thin_points(net)
    assert out is net and notes == []


def test_a_single_reading_segment_alone_is_left_to_the_solver() -> None:
    """No thin point, but S2.2 holds one reading of A: the network is returned as it is and
    without a note (the solver leaves such a segment out itself, with its own note)."""
    segs = [("S0", 0), ("S1", 1), ("S2", 2), ("S2.2", 2)]
    obs = [(p, s, DISTANCE) for p in ("A", "B") for s in ("S0", "S1", "S2")]
    obs += [("A", "S2.2", DISTANCE)]
    net = network(["A", "B"], segs, obs, 3)
    out, notes = leave_out_thin_points(net)
    assert out is net and notes == []


def test_without_points_keeps_the_rest_re_indexed() -> None:
    """Dropping the middle point B of A, B, C: its 2 readings go, C becomes point 1, the
    nominals, values and file lines of the rest are the same rows as before (counted by
    hand); stations and segments are untouched."""
    segs = [("S0", 0), ("S1", 1)]
    obs = [("A", "S0", DISTANCE), ("B", "S0", DISTANCE), ("C", "S1", DISTANCE),
           ("B", "S1", DISTANCE), ("A", "S1", DISTANCE)]
    net = network(["A", "B", "C"], segs, obs, 2)
    out = without_points(net, np.array([False, True, False]))
    assert out.point_ids == ["A", "C"]
    assert out.nominal.tolist() == [[0.0, 1.0, 2.0], [6.0, 7.0, 8.0]]
    assert out.obs_point.tolist() == [0, 1, 0]
    assert out.observed.tolist() == [1000.0, 1002.0, 1004.0]
    assert out.obs_rows.tolist() == [1, 3, 5]
    assert out.obs_segment.tolist() == [0, 1, 1]
    assert out.segment_ids == ["S0", "S1"] and out.station_ids == ["S0", "S1"]
    again = without_points(net, np.array([0, 1, 0]))  # any truthy mask, as bool
    assert again.point_ids == ["A", "C"] and again.obs_point.tolist() == [0, 1, 0]


def test_a_segment_left_empty_goes_and_the_note_names_every_reading() -> None:
    """Q and W are each seen from S0 and from S0.2 and S3.2, segments of their readings only:
    both are left out (2 stations, 3 readings each), S0.2 and S3.2 are then empty and removed;
    they had 2 readings each, so no segment note (hand-written notes)."""
    segs = [("S0", 0), ("S0.2", 0), ("S1", 1), ("S2", 2), ("S3", 3), ("S3.2", 3)]
    goods = ["G0", "G1", "G2", "G3"]
    obs = [(g, s, DISTANCE) for g in goods for s in ("S0", "S1", "S2", "S3")]
    obs += [("Q", "S3.2", DISTANCE), ("W", "S0", DISTANCE), ("W", "S3.2", DISTANCE),
            ("Q", "S0", DISTANCE), ("Q", "S0.2", DISTANCE), ("W", "S0.2", DISTANCE)]
    net = network([*goods, "Q", "W"], segs, obs, 4)
    out, notes = leave_out_thin_points(net)
    assert out.point_ids == goods and out.segment_ids == ["S0", "S1", "S2", "S3"]
    assert out.segment_station.tolist() == [0, 1, 2, 3]
    assert out.n_observations == 16 and out.obs_rows.tolist() == list(range(1, 17))
    assert notes == ["left out: point Q is seen from 2 stations (S0, S3), a point needs at "
                     "least 3: its 3 readings are not used (S0/Q, S3/Q)",
                     "left out: point W is seen from 2 stations (S0, S3), a point needs at "
                     "least 3: its 3 readings are not used (S0/W, S3/W)"]


def test_notes_of_one_station_one_reading_and_of_no_reading() -> None:
    """R has one reading from S1, U none at all: both are thin (1 and 0 stations < 3), and
    the notes say so in the singular and without a list (hand-written)."""
    segs = [("S0", 0), ("S1", 1), ("S2", 2)]
    obs = [(p, s, DISTANCE) for p in ("A", "B") for s in ("S0", "S1", "S2")]
    obs += [("R", "S1", DISTANCE)]
    net = network(["A", "U", "B", "R"], segs, obs, 3)
    assert thin_points(net).tolist() == [1, 3]
    out, notes = leave_out_thin_points(net)
    assert out.point_ids == ["A", "B"] and out.obs_point.tolist() == [0, 0, 0, 1, 1, 1]
    assert notes == [
        "left out: point U is seen from 0 stations, a point needs at least 3: its 0 readings "
        "are not used",
        "left out: point R is seen from 1 station (S1), a point needs at least 3: its 1 "
        "reading is not used (S1/R)",
    ]


def test_leaving_out_cascades_through_a_segment_to_a_second_point() -> None:
    """Q (S0, S3.2) is thin; without it S3.2 holds R's reading alone and goes; R, seen from
    S1, S2 and S3.2 until then, is left with S1 and S2 and goes in the third pass (counted by
    hand: Q's note, the segment's, then R's)."""
    segs = [("S0", 0), ("S1", 1), ("S2", 2), ("S3", 3), ("S3.2", 3)]
    goods = ["G0", "G1", "G2", "G3"]
    obs = [(g, s, DISTANCE) for g in goods for s in ("S0", "S1", "S2", "S3")]
    obs += [("Q", "S0", DISTANCE), ("Q", "S3.2", DISTANCE), ("R", "S3.2", DISTANCE),
            ("R", "S1", DISTANCE), ("R", "S2", DISTANCE)]
    net = network([*goods, "Q", "R"], segs, obs, 4)
    assert thin_points(net).tolist() == [4]
    out, notes = leave_out_thin_points(net)
    assert out.point_ids == goods and out.segment_ids == ["S0", "S1", "S2", "S3"]
    assert out.n_observations == 16 and out.obs_rows.tolist() == list(range(1, 17))
    assert len(notes) == 3
    assert notes[0].startswith("left out: point Q is seen from 2 stations (S0, S3)")
    assert notes[1] == ("segment S3.2 has one reading (line 19, point R): its dead path "
                        "absorbs it, so it is left out")
    assert notes[2] == ("left out: point R is seen from 2 stations (S1, S2), a point needs at "
                        "least 3: its 2 readings are not used (S1/R, S2/R)")
