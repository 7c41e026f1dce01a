"""The layout and angle rules of procedures/reading_check.py, against values computed by hand."""

from __future__ import annotations

import math

import pytest

from drivers.base import ImplausibleReading, TrackerReading
from procedures.reading_check import ReadingCheck

TRAVEL = {"x": (0, 1000), "y": (0, 1000), "z": (0, 1000)}


def reading(distance: float = 100.0, hz: float = math.nan, vt: float = math.nan) -> TrackerReading:
    return TrackerReading(distance=distance, hz=hz, vt=vt, std=1e-4, samples=10,
                          temperature=20.0, pressure=101325.0, humidity=45.0, timestamp=0.0)


def test_the_largest_distance_widens_the_box_by_the_largest_reflector_offset() -> None:
    # offsets 0 and (30, 40, 0): reach 50 mm, the box is [-50, 1050]^3. From the corner (0, 0, 0)
    # the farthest corner is 1050*sqrt(3) = 1818.65 mm away: R_max = 2*1818.65 + 1000 = 4637.31.
    # Unplaced: the diagonal 1100*sqrt(3) = 1905.26, R_max = 2*1905.26 + 10000 = 13810.51 mm.
    check = ReadingCheck(TRAVEL, [(0, 0, 0), (30, 40, 0)], {"S1": (0, 0, 0), "S2": None})
    assert check.limit("S1") == pytest.approx(2 * 1050 * math.sqrt(3) + 1000, abs=1e-9)
    assert check.limit("S1") == pytest.approx(4637.307, abs=1e-3)
    assert check.limit("S2") == pytest.approx(2 * 1100 * math.sqrt(3) + 10_000, abs=1e-9)
    check(reading(4637.0), {"key": "a"}, "S1")  # within the widened box's reach: kept
    check(reading(-4637.0), {"key": "b"}, "S1")
    with pytest.raises(ImplausibleReading, match="beyond the 4637 mm"):
        check(reading(4638.0), {"key": "c"}, "S1")
    # no offsets: the bare box, R_max = 2*1000*sqrt(3) + 1000 = 4464.10 mm
    bare = ReadingCheck(TRAVEL, [], {"S1": (0, 0, 0)})
    assert bare.limit("S1") == pytest.approx(4464.102, abs=1e-3)


def test_a_station_keeps_to_angles_or_no_angles_for_the_whole_run() -> None:
    check = ReadingCheck(TRAVEL, [], {"S1": None, "S2": None})
    check(reading(hz=10.0, vt=90.0), {"key": "S1/1"}, "S1")
    with pytest.raises(ImplausibleReading, match="station S1 reported angles so far, this "
                                                 "reading has none"):
        check(reading(), {"key": "S1/2"}, "S1")
    check(reading(hz=-20.0, vt=45.0), {"key": "S1/3"}, "S1")  # angles again: kept
    # another station is its own: no angles first, then angles are refused
    check(reading(), {"key": "S2/1"}, "S2")
    with pytest.raises(ImplausibleReading, match="station S2 reported no angles so far, this "
                                                 "reading has"):
        check(reading(hz=5.0, vt=60.0), {"key": "S2/2"}, "S2")
    check(reading(), {"key": "S2/3"}, "S2")
