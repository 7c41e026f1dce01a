"""The FANUC writer's pieces against the rules of docs/export-fanuc.md written out by hand (fast).

reports/export/fanuc.py: ``pitch_text`` (``%``, one block ``N<10000 + point>P<value>`` per point
in point order, LF, ``%``; the negative-direction table from 3626), ``applied_compensation``
(at ``ref + k·I`` the sum of the values of points R+1 … R+k (k > 0) or minus the sum of points
R+k+1 … R (k ≤ 0), times detection unit × magnification; linear between the points, the end
value beyond them), the magnification (the smallest 1 … 3623's limit that keeps every increment
of the rounded cumulative correction within the per-point limit), the point-number, interval
and overlap refusals, and the checks of text and numbers. No error map, no fit, no subprocess:
each test well under a CPU-second (mutation testing: docs/testing.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from reports.export.base import ExportError
from reports.export.fanuc import (
    SERIES,
    AxisPitch,
    _check_interval,
    _check_overlap,
    _check_points,
    _magnification,
    _number,
    _per_axis,
    applied_compensation,
    check_text,
    pitch_text,
)

LIMITS = SERIES["0i"]


def axis(name="X", *, r=3, smallest=2, values=(0, 2, -1, 3), mag=1, interval=10.0, ref=0.0,
         reverse_first=None, reverse_values=None) -> AxisPitch:
    """An axis whose points smallest … smallest + len(values) − 1 hold ``values``."""
    values = np.array(values, dtype=np.int64)
    largest = smallest + len(values) - 1
    k = np.arange(smallest - 1, largest + 1) - r
    bounds = ref + k * interval
    rv = None if reverse_values is None else np.array(reverse_values, dtype=np.int64)
    return AxisPitch(name, 1, r, smallest, largest, mag, interval, ref, values, reverse_first,
                     rv, None, bounds, np.zeros(bounds.size), np.zeros(bounds.size, bool))


def test_the_series_limits() -> None:
    """docs/export-fanuc.md "Limits": points 0 … 1023 (0i) / 1535 (30i), ±7 units, 3623 ≤ 100,
    3624 ≥ rapid / 7500."""
    assert [(s.name, s.max_point, s.max_increment, s.max_magnification, s.min_interval_divisor)
            for s in SERIES.values()] == [("FANUC Series 0i", 1023, 7, 100, 7500.0),
                                          ("FANUC Series 30i", 1535, 7, 100, 7500.0)]
    assert list(SERIES) == ["0i", "30i"]


def test_pitch_text_blocks_in_point_order() -> None:
    """Points of every axis and of the negative-direction table, sorted by point number,
    N<10000 + point> with 5 digits, the value with its sign only when negative."""
    plan = {"axes": {
        "X": axis("X", r=13, smallest=12, values=(0, 5, -7)),
        "Y": axis("Y", r=1, smallest=0, values=(0, 1), reverse_first=20,
                  reverse_values=(-2, 0)),
        "Z": axis("Z", r=5, smallest=5, values=(0, -1, 7)),
    }}
    assert pitch_text(plan) == ("%\nN10000P0\nN10001P1\nN10005P0\nN10006P-1\nN10007P7\n"
                                "N10012P0\nN10013P5\nN10014P-7\nN10020P-2\nN10021P0\n%\n")
    plan = {"axes": {"X": axis("X", r=0, smallest=0, values=(3,))}}
    assert pitch_text(plan) == "%\nN10000P3\n%\n"


def test_applied_compensation_by_the_manual() -> None:
    """R = 3 over points 2 … 5 holding 0, 2, −1, 3 (I = 10 mm, reference at 0, m = 2, unit
    0.001 mm): at ref + k·I the compensation is Σ v_{R+1..R+k} (k > 0), −Σ v_{R+k+1..R}
    (k ≤ 0), × 0.002 mm; boundaries −20 (k = −2), −10, 0, 10, 20 mm."""
    a = axis(mag=2)
    assert a.boundaries.tolist() == [-20.0, -10.0, 0.0, 10.0, 20.0]
    # k = -2: -(v2 + v3) = -2; k = -1: -v3 = -2; k = 0: 0; k = 1: v4 = -1; k = 2: v4 + v5 = 2
    by_hand = np.array([-2.0, -2.0, 0.0, -1.0, 2.0]) * 0.002
    got = applied_compensation(a, 0.001, a.boundaries)
    assert got == pytest.approx(by_hand, abs=1e-15)
    # linear between the points, the end values beyond them
    got = applied_compensation(a, 0.001, np.array([-30.0, -15.0, 5.0, 15.0, 35.0]))
    assert got == pytest.approx([-0.004, -0.004, -0.001, 0.001, 0.004], abs=1e-15)
    # the reference position at the negative end: point R = smallest covers the section below
    a = axis(r=2, smallest=2, values=(0, 4, 1), ref=100.0, interval=5.0)
    assert a.boundaries.tolist() == [95.0, 100.0, 105.0, 110.0]
    got = applied_compensation(a, 0.0001, a.boundaries)
    assert got == pytest.approx([0.0, 0.0, 0.0004, 0.0005], abs=1e-15)
    assert applied_compensation(a, 0.0001, [102.5]) == pytest.approx([0.0002], abs=1e-15)


def test_magnification_the_smallest_that_fits() -> None:
    """Increments of the rounded cumulative correction within ±7 units: 0.0149 mm over one
    section is 15 units at m = 1, 7 at m = 2 (0.0149 / 0.002 = 7.45 -> 7); a fixed
    magnification is checked against the same rule; the reverse table counts too."""
    corr = np.array([0.0, 0.0149, 0.0149])
    assert _magnification("X", corr, None, 0.001, None, LIMITS) == 2
    assert _magnification("X", corr, None, 0.001, 2, LIMITS) == 2
    assert _magnification("X", corr, None, 0.001, 100, LIMITS) == 100
    assert _magnification("X", np.array([0.0, 0.007]), None, 0.001, None, LIMITS) == 1
    assert _magnification("X", np.array([0.0, 0.0071]), None, 0.001, None, LIMITS) == 1
    assert _magnification("X", np.array([0.0, 0.0075]), None, 0.001, None, LIMITS) == 2
    # 0.0075 at m = 1: np.round gives 8 (half to even), beyond 7
    assert _magnification("X", np.array([0.0, 0.0]), np.array([0.0, 0.0149]), 0.001, None,
                          LIMITS) == 2
    assert _magnification("X", np.array([0.0, -0.0149]), None, 0.001, None, LIMITS) == 2
    with pytest.raises(ExportError) as err:
        _magnification("Y", corr, None, 0.001, 1, LIMITS)
    assert str(err.value) == (
        "axis Y: a compensation value of 15 units (detection unit 0.001 mm x magnification 1) "
        "is beyond the 7 per point assumed for FANUC Series 0i (the correction changes by "
        "14.90 um over one interval); use a finer interval or a larger max_increment if the "
        "control allows it")
    # 0.71 mm over one section: 710 / m < 7.5 from m = 95 (7.47 -> 7; at 94: 7.55 -> 8)
    assert _magnification("Z", np.array([0.0, 0.0, 0.71, 0.71]), None, 0.001, None,
                          LIMITS) == 95
    with pytest.raises(ExportError) as err:
        _magnification("Z", np.array([0.0, 0.0, 0.75, 0.75]), None, 0.001, None, LIMITS)
    assert str(err.value).startswith(
        "axis Z: a compensation value of 8 units (detection unit 0.001 mm x magnification 100) "
        "is beyond the 7 per point assumed for FANUC Series 0i (the correction changes by "
        "750.00 um over one interval)")
    with pytest.raises(ExportError) as err:
        _magnification("X", corr, None, 0.001, 101, LIMITS)
    assert str(err.value) == "magnification.X: 101 is beyond parameter 3623's 100"
    with pytest.raises(ExportError) as err:
        _magnification("X", corr, None, 0.001, 0, LIMITS)
    assert str(err.value) == "magnification.X: must be a positive finite number, not 0"


def test_point_numbers_within_the_series() -> None:
    """0 and max_point are allowed; −1 and max_point + 1 are refused, naming both ends."""
    _check_points("axis X", 0, 1023, LIMITS)
    for lo, hi in ((-1, 10), (5, 1024)):
        with pytest.raises(ExportError) as err:
            _check_points("axis X", lo, hi, LIMITS)
        assert str(err.value) == (
            f"axis X: compensation points {lo} … {hi} are beyond FANUC Series 0i's 0 … 1023 "
            "(assumed; max_point overrides it); use a coarser interval or other reference_point")


def test_minimum_interval_for_the_rapid_traverse() -> None:
    """3624 ≥ rapid / 7500 (15 000 mm/min -> 2 mm, docs/export-fanuc.md), the minimum itself
    allowed; the refusal names a loadable interval in whole detection units."""
    _check_interval("X", 2.0, 15000.0, LIMITS, 0.001)
    _check_interval("X", 2.0, 15000.0 * (1 + 0.5e-12), LIMITS, 0.001)
    with pytest.raises(ExportError) as err:
        _check_interval("Y", 20.0, 150007.5, LIMITS, 0.001)
    assert str(err.value) == (
        "axis Y: compensation interval 20 mm is below the minimum 20.001 mm for a rapid "
        "traverse of 150007.5 mm/min (maximum feedrate / 7500, FANUC parameter manual, "
        "parameter 3624; unverified, docs/export-fanuc.md); use an interval of at least "
        "20.001 mm")
    with pytest.raises(ExportError) as err:
        _check_interval("Z", 1.0, 15000.0 * (1 + 1e-9), LIMITS, 0.0001)
    assert str(err.value).endswith("use an interval of at least 2.0001 mm")
    with pytest.raises(ExportError) as err:
        _check_interval("Z", 1.0, 15000.0, LIMITS, 1.0)
    assert str(err.value).endswith("use an interval of at least 2 mm")
    with pytest.raises(ExportError) as err:
        _check_interval("Z", 1.0, 16000.0, LIMITS, 0.01)
    assert "minimum 2.133333 mm" in str(err.value)
    assert str(err.value).endswith("use an interval of at least 2.14 mm")


def test_point_ranges_must_not_overlap() -> None:
    """Ranges sharing a point are refused naming both and the first shared point; adjacent ones
    pass; the negative-direction table counts."""
    _check_overlap({"X": axis("X", r=1, smallest=0, values=(0, 1)),
                    "Y": axis("Y", r=2, smallest=2, values=(0, 1))}, "")
    with pytest.raises(ExportError) as err:
        _check_overlap({"X": axis("X", r=1, smallest=0, values=(0, 1, 2)),
                        "Y": axis("Y", r=2, smallest=2, values=(0, 1))}, "")
    assert str(err.value) == ("compensation points of X (positive direction) and Y (positive "
                              "direction) overlap (point 2)")
    with pytest.raises(ExportError) as err:
        _check_overlap({"Y": axis("Y", r=5, smallest=5, values=(0, 1)),
                        "X": axis("X", r=1, smallest=0, values=(0, 1), reverse_first=6,
                                  reverse_values=(0, 0))}, "with the negative-direction tables")
    assert str(err.value) == ("compensation points of Y (positive direction) and X (negative "
                              "direction) overlap with the negative-direction tables (point 6)")
    _check_overlap({"Y": axis("Y", r=5, smallest=5, values=(0, 1)),
                    "X": axis("X", r=1, smallest=0, values=(0, 1), reverse_first=7,
                              reverse_values=(0, 0))}, "x")


@pytest.mark.parametrize("text, where", [
    ("a\nb", "'\\n' at position 1"), ("\tab", "'\\t' at position 0"),
    ("ab\u2028", "'\\u2028' at position 2"), ("a\u2029", "'\\u2029' at position 1"),
    ("a\u202eb", "'\\u202e' at position 1"), ("a\x00", "'\\x00' at position 1"),
    ("a\ue000", "'\\ue000' at position 1"), ("a\ud800", "'\\ud800' at position 1"),
    ("a\U000e0001", "'\\U000e0001' at position 1"),
    ("a\u0378", "'\\u0378' at position 1"),
])
def test_check_text_refuses_control_and_separator_characters(text, where) -> None:
    with pytest.raises(ExportError) as err:
        check_text("machine name", text)
    assert str(err.value) == (f"machine name: character {where} is a control or separator "
                              "character; remove it")


def test_check_text_keeps_the_rest() -> None:
    assert check_text("m", "Mill  ÄÖ 3 – µ") == "Mill  ÄÖ 3 – µ"
    assert check_text("m", 42) == "42"


def test_numbers() -> None:
    """Numbers (numpy too), integers, positive and finite as asked; each refusal names it."""
    assert _number("a", 3) == 3.0 and type(_number("a", 3)) is float
    assert _number("a", np.int64(4), integer=True) == 4
    assert type(_number("a", 4.0, integer=True)) is int
    assert _number("a", np.float32(0.5), positive=True) == 0.5
    assert _number("a", -2.5) == -2.5 and _number("a", 0) == 0.0
    for value, kw, message in (
            (True, {}, "a: must be a number, not True"),
            ("1", {}, "a: must be a number, not '1'"),
            (None, {}, "a: must be a number, not None"),
            (1.5, {"integer": True}, "a: must be an integer, not 1.5"),
            (float("nan"), {}, "a: must be a finite number, not nan"),
            (float("inf"), {"positive": True}, "a: must be a positive finite number, not inf"),
            (0, {"positive": True}, "a: must be a positive finite number, not 0"),
            (-1e-9, {"positive": True}, "a: must be a positive finite number, not -1e-09")):
        with pytest.raises(ExportError) as err:
            _number("a", value, **kw)
        assert str(err.value) == message


def test_per_axis_values() -> None:
    """None: the defaults; one value: every axis; a mapping: the defaults overridden."""
    default = {"X": 1, "Y": 2, "Z": 3}
    got = _per_axis("n", None, default)
    assert got == default and got is not default
    assert _per_axis("n", 7, default) == {"X": 7, "Y": 7, "Z": 7}
    got = _per_axis("n", {"Y": 9}, default)
    assert got == {"X": 1, "Y": 9, "Z": 3} and default == {"X": 1, "Y": 2, "Z": 3}
    with pytest.raises(ExportError) as err:
        _per_axis("interval", {"x": 1}, default)
    assert str(err.value) == "interval: unknown axis 'x' (X, Y, Z)"


def test_the_edges_mutmut_found() -> None:
    """The interval at exactly the minimum less its 1e-12 slack passes; the change the
    magnification refusal states is over the section of the largest increment, not from 0; the
    negative-direction table of points smallest ≠ 0 ends at reverse_first + largest − smallest."""
    _check_interval("X", 2.0 * (1.0 - 1e-12), 15000.0, LIMITS, 0.001)
    with pytest.raises(ExportError) as err:
        _magnification("X", np.array([0.001, 0.0159, 0.0100]), None, 0.001, 1, LIMITS)
    assert "value of 15 units" in str(err.value)
    assert "(the correction changes by 14.90 um over one interval)" in str(err.value)
    x = axis("X", r=3, smallest=2, values=(0, 1), reverse_first=10, reverse_values=(0, 0))
    _check_overlap({"X": x, "Y": axis("Y", r=12, smallest=12, values=(0, 1))}, "")
    with pytest.raises(ExportError, match=r"X \(negative direction\) and Y \(positive "
                                          r"direction\) overlap \(point 11\)$"):
        _check_overlap({"X": x, "Y": axis("Y", r=11, smallest=11, values=(0, 1))}, "")
