"""ISO 230-2 figures per axis (app/errormap/iso2302.py) of eight hand-made points against values
worked out by hand: mean deviation x̄_j per target, E = max x̄_j − min x̄_j, R = 4 max s_j over
repeat passes (``<id>~<k>``, s with n − 1), the rounding of the commanded positions into
targets, and the figures that cannot be computed, word for word. Fast (no map, no solve)."""

from __future__ import annotations

import numpy as np
import pytest

from app.errormap.iso2302 import iso230_2

# id, commanded x y z (mm), error ex ey ez (mm); P0~2 and P4~2 repeat P0 and P4
POINTS = [
    ("P0", 0.0, 0.0, 0.0, 0.001, 0.002, 0.0),
    ("P1", 100.0, 0.0, 0.0, 0.003, -0.001, 0.0),
    ("P2", 200.0, 0.0, 0.0, -0.002, 0.000, 0.0),
    ("P3", 0.0, 50.0, 0.0, 0.005, 0.004, 0.0),
    ("P4", 100.0, 50.0, 0.0, 0.001, 0.002, 0.0),
    ("P5", 200.0004, 50.0, 0.0, 0.000, -0.003, 0.0),
    ("P0~2", 0.0, 0.0, 0.0, 0.002, 0.001, 0.0),
    ("P4~2", 100.0, 50.0, 0.0, -0.001, 0.004, 0.0),
]


def data(rows=POINTS):
    ids = [r[0] for r in rows]
    values = np.array([r[1:] for r in rows])
    return values[:, :3], values[:, 3:], ids


def test_mean_deviation_systematic_error_and_repeatability_by_hand() -> None:
    commanded, error, ids = data()
    out = iso230_2(commanded, error, ids)
    x = out["X"]
    assert x["available"] is True
    assert x["targets_mm"] == [0.0, 100.0, 200.0]  # 200.0004 rounds to 200.000 (3 decimals)
    # X = 0: P0, P3, P0~2 → (1 + 5 + 2) / 3 µm; 100: P1, P4, P4~2 → 1 µm; 200: P2, P5 → −1 µm
    np.testing.assert_allclose(x["mean_deviation_mm"], [0.008 / 3, 0.001, -0.001], atol=1e-15)
    assert x["systematic_E_mm"] == pytest.approx(0.011 / 3, abs=1e-15)
    assert x["points_per_target"] == [3, 3, 2]
    # repeats: P0 (1, 2 µm): s = 0.7071 µm; P4 (1, −1 µm): s = 1.4142 µm → R = 4 × 1.4142 µm
    assert x["repeatability_R_mm"] == pytest.approx(4 * np.sqrt(2) * 1e-3, rel=1e-12)
    assert "repeatability_reason" not in x
    assert x["bidirectional_M_mm"] is None
    assert x["bidirectional_reason"] == "the approach direction of each reading is not recorded"
    assert x["note"] == "per target over points spread over the other axes, not along one line"
    y = out["Y"]
    assert y["targets_mm"] == [0.0, 50.0]
    # Y = 0: (2 − 1 + 0 + 1) / 4 µm; 50: (4 + 2 − 3 + 4) / 4 µm; repeats P0 (2, 1), P4 (2, 4)
    np.testing.assert_allclose(y["mean_deviation_mm"], [0.0005, 0.00175], atol=1e-15)
    assert y["systematic_E_mm"] == pytest.approx(0.00125, abs=1e-15)
    assert y["points_per_target"] == [4, 4]
    assert y["repeatability_R_mm"] == pytest.approx(4 * np.sqrt(2) * 1e-3, rel=1e-12)
    assert out["Z"] == {"available": False, "reason": "the plan visits one Z position"}
    assert list(out) == ["X", "Y", "Z"]


def test_more_decimals_split_a_target_and_one_repeat_gives_r_from_it_alone() -> None:
    commanded, error, ids = data()
    x = iso230_2(commanded, error, ids, decimals=4)["X"]
    assert x["targets_mm"] == [0.0, 100.0, 200.0, 200.0004]
    np.testing.assert_allclose(x["mean_deviation_mm"], [0.008 / 3, 0.001, -0.002, 0.0],
                               atol=1e-15)
    assert x["points_per_target"] == [3, 3, 1, 1]
    rows = [r for r in POINTS if r[0] != "P4~2"]  # only P0 repeated: s = 0.7071 µm
    commanded, error, ids = data(rows)
    x = iso230_2(commanded, error, ids)["X"]
    assert x["repeatability_R_mm"] == pytest.approx(4 * np.sqrt(0.5) * 1e-3, rel=1e-12)


def test_no_repeat_pass_gives_no_repeatability_and_says_why() -> None:
    rows = [r for r in POINTS if "~" not in r[0]]
    commanded, error, ids = data(rows)
    for axis in ("X", "Y"):
        entry = iso230_2(commanded, error, ids)[axis]
        assert entry["repeatability_R_mm"] is None
        assert entry["repeatability_reason"] == ("no repeated measurement of a point (plan "
                                                 "repeats)")
    # a repeat pass at another position is another point's target, not a repeat of its base id
    moved = [(*r[:1], 300.0, *r[2:]) if r[0] == "P0~2" else r for r in POINTS
             if r[0] != "P4~2"]
    commanded, error, ids = data(moved)
    x = iso230_2(commanded, error, ids)["X"]
    assert x["targets_mm"] == [0.0, 100.0, 200.0, 300.0]
    assert x["repeatability_R_mm"] is None


def test_an_axis_at_one_position_does_not_stop_the_axes_after_it() -> None:
    commanded, error, ids = data()
    commanded = commanded[:, [2, 1, 0]]  # X at one position, Z at three
    error = error[:, [2, 1, 0]]
    out = iso230_2(commanded, error, ids)
    assert out["X"] == {"available": False, "reason": "the plan visits one X position"}
    assert out["Y"]["targets_mm"] == [0.0, 50.0]
    assert out["Z"]["targets_mm"] == [0.0, 100.0, 200.0]
    np.testing.assert_allclose(out["Z"]["mean_deviation_mm"], [0.008 / 3, 0.001, -0.001],
                               atol=1e-15)
