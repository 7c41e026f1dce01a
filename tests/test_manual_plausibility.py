"""The typed-reading check of the manual tracker (drivers/manual_tracker.py, ExpectedChange).

Truth: a tracker standing anywhere within ROUGH_MM of the plan's rough position (uniform in the
ball), reflector positions uniform in the demo CMM's travel, machine errors of 20 µm (1σ per
axis) and a dead path of 100 mm. Both checks are bounds (triangle inequality; the first-order
bound of the predicted change for a station within the trust radius), so a true reading is never
refused: 0 false alarms in 6000 readings, of which about 4500 are checked against the station
located from the segment's readings. Typos: a reading ×10 is always caught, a wrong hundreds
digit (±100 mm) in about 77 % of the readings (measured with this seed; the limit 60 % is far
below it: the binomial σ of the rate over ~5700 checks is 0.6 %).
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers.manual_tracker import ROUGH_MM, ExpectedChange, ManualTracker

ROUGH = np.array([-400.0, -300.0, -1300.0])
LO, HI = np.array([0.0, 0.0, -1000.0]), np.array([1500.0, 1200.0, 0.0])


def test_true_readings_pass_and_typos_are_caught() -> None:
    rng = np.random.default_rng(1)
    false_alarms = readings = located = 0
    caught: dict[str, list[bool]] = {"x10": [], "hundreds": []}
    for _ in range(300):
        v = rng.normal(size=3)
        station = ROUGH + v / np.linalg.norm(v) * ROUGH_MM * rng.random() ** (1 / 3)
        check = ExpectedChange()
        check.reset("S1", "S1", tuple(ROUGH))
        for p in rng.uniform(LO, HI, size=(20, 3)):
            d = float(np.linalg.norm(p + rng.normal(0.0, 0.02, 3) - station)) - 100.0
            false_alarms += check.problem(p, d) is not None
            readings += 1
            if check.history:
                caught["x10"].append(check.problem(p, 10.0 * d) is not None)
                caught["hundreds"].append(
                    check.problem(p, d + float(rng.choice([-100.0, 100.0]))) is not None)
            check.add(p, d)
            located += check.located is not None
    assert readings == 6000 and false_alarms == 0
    assert located > 4000  # the located station was used for most of them
    assert all(caught["x10"])
    assert np.mean(caught["hundreds"]) > 0.6


def test_the_issue_example_is_refused() -> None:
    """0.0000, then a 150 mm move and 15012.34: refused (the range cannot change by 15 m)."""
    typed = iter(["0.0000", "15012.34", "148.2000"])
    shown: list[str] = []
    tracker = ManualTracker(prompt=lambda text: next(typed), echo=shown.append)
    tracker.expect(station="S1", segment="S1", target=(300.0, 300.0, -300.0), rough=None)
    assert tracker.measure(1).distance == 0.0
    tracker.expect(station="S1", segment="S1", target=(450.0, 300.0, -300.0), rough=None)
    assert tracker.measure(1).distance == 148.2
    assert len(shown) == 1 and "moved only 150.0 mm" in shown[0]


def test_the_last_reading_typed_again_after_a_long_move_is_asked_again() -> None:
    """Review 2, finding 13: 100.25 typed again after a 600 mm move was accepted without a
    question. Asked once (not impossible: typed again, it is accepted); after a short move
    (≤ 10 mm) the same value is not questioned."""
    typed = iter(["100.25", "100.25", "100.25", "100.2500"])
    shown: list[str] = []
    tracker = ManualTracker(prompt=lambda text: next(typed), echo=shown.append)
    tracker.expect(station="S1", segment="S1", target=(150.0, 120.0, -100.0), rough=None)
    assert tracker.measure(1).distance == 100.25
    tracker.expect(station="S1", segment="S1", target=(750.0, 120.0, -100.0), rough=None)
    assert tracker.measure(1).distance == 100.25  # confirmed by typing it again
    assert len(shown) == 1, shown
    assert "100.2500 mm is the last reading again, after a move of 600.0 mm" in shown[0]
    assert "the same value again accepts it" in shown[0]
    tracker.expect(station="S1", segment="S1", target=(759.0, 120.0, -100.0), rough=None)
    assert tracker.measure(1).distance == 100.25  # a 9 mm move: not questioned
    assert len(shown) == 1, shown


def test_the_predicted_change_tolerates_a_station_anywhere_within_the_trust_radius() -> None:
    """tol = MARGIN_MM + e·|P − P_prev| / (R − e) (module docstring): a station up to e from the
    rough position sees ranges up to e shorter than R. Rough position 0, e = ROUGH_MM = 500 mm,
    P_prev = (1010, 0, 0), a 100 mm move at 81°: tol = 0.5 + 500·100/510 = 98.539 mm. The true
    station 495 mm from the rough one (at 63.75°) changes the range by 50.057 mm more than the
    rough one predicts: within tol (the bound e·move/R = 50.005 mm would refuse a true reading).
    """
    rough = np.zeros(3)
    p_prev = np.array([1010.0, 0.0, 0.0])
    a, t = np.radians(81.0), np.radians(63.75)
    p = p_prev + 100.0 * np.array([np.cos(a), np.sin(a), 0.0])
    station = 495.0 * np.array([np.cos(t), np.sin(t), 0.0])
    assert np.linalg.norm(station - rough) < ROUGH_MM
    d_prev = float(np.linalg.norm(p_prev - station)) - 100.0  # dead path 100 mm
    d = float(np.linalg.norm(p - station)) - 100.0
    predicted = float(np.linalg.norm(p) - np.linalg.norm(p_prev))
    assert abs((d - d_prev) - predicted) == pytest.approx(50.057, abs=1e-3)  # the truth's miss
    check = ExpectedChange()
    check.reset("S1", "S1", tuple(rough))
    check.add(p_prev, d_prev)
    assert check.problem(p, d) is None  # the true reading is accepted
    # a reading 99 mm off the prediction is beyond tol, and the message states tol
    why = check.problem(p, d_prev + predicted - 99.0)
    assert why is not None and not why[1]  # questioned, not physically impossible
    assert f"predicts {predicted:+.1f} ± 98.5 mm" in why[0], why[0]
