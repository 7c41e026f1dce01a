"""The LinuxCNC export's home position and its trim-at-home warning (reports/export/linuxcnc.py
``_home``, ``home_trim_warning``) against their rules written out by hand.

The home is ``home`` (one number for every axis, or per axis), else the map's reference
position, else 0; a default is clipped into the travel, a given one refused outside it (1e-9 mm
of slack). LinuxCNC applies no trim to a joint that has not moved since start-up, so the
export warns when a trim at home (forward or reverse) exceeds the limit: one warning, its full
line and its short form for the report's cell, as written out below. Fast (no fit), for mutation
testing (docs/testing.md); the warning through the command and LinuxCNC's reading of the
written tables is tests/test_export_warnings.py.
"""

from __future__ import annotations

import pandas as pd
import pytest

from reports.export.base import CompensationInput, ExportError
from reports.export.linuxcnc import _home, home_trim_warning

TRAVEL = {"X": (100.0, 1500.0), "Y": (-200.0, 1200.0), "Z": (-1000.0, 0.0)}


def bare(reference: dict[str, float] | None, travel=TRAVEL) -> CompensationInput:
    """An input with only what the home rules read: the travel and the reference."""
    comps = pd.DataFrame(columns=["axis", "position", "component", "value", "u"])
    return CompensationInput("bench", dict(travel), {"X": 100.0, "Y": 100.0, "Z": 100.0},
                             ("X", "Y", "Z"), (), comps, {}, lambda p, t: p * 0.0,
                             reference=reference)


def test_the_default_home_is_the_reference_clipped_into_the_travel() -> None:
    """Reference (−50, 600, 10): X clipped up to 100, Z down to 0, Y kept; without a
    reference 0, clipped: X 100, Y 0, Z 0; a reference without an axis: 0 for it."""
    assert _home(bare({"X": -50.0, "Y": 600.0, "Z": 10.0}), None) == {
        "X": 100.0, "Y": 600.0, "Z": 0.0}
    assert _home(bare(None), None) == {"X": 100.0, "Y": 0.0, "Z": 0.0}
    assert _home(bare({"Y": 1300.0}), None) == {"X": 100.0, "Y": 1200.0, "Z": 0.0}


def test_a_given_home_per_axis_or_for_all() -> None:
    """One number: every axis; per axis: those axes, the others the default; the travel's
    bounds and less than 1e-9 mm beyond them are accepted; ints become floats."""
    inp = bare({"X": 700.0, "Y": 250.0, "Z": -400.0})
    wide = {"X": (-500.0, 1500.0), "Y": (-200.0, 1200.0), "Z": (-1000.0, 0.0)}
    assert _home(bare({"X": 700.0}, wide), -100.0) == {"X": -100.0, "Y": -100.0, "Z": -100.0}
    assert _home(bare(None), {"X": 700, "Z": -380.5}) == {"X": 700.0, "Y": 0.0, "Z": -380.5}
    got = _home(inp, {"Y": 1200.0 + 5e-10, "X": 100.0 - 5e-10})
    assert got == {"X": 100.0 - 5e-10, "Y": 1200.0 + 5e-10, "Z": -400.0}
    assert all(type(v) is float for v in _home(inp, {"X": 700, "Y": 3, "Z": -1}).values())


@pytest.mark.parametrize("home, message", [
    ({"A": 1.0}, "home: unknown axis 'A' (X, Y, Z)"),
    ({"X": True}, "home.X: must be a finite number of mm, not True"),
    ({"Y": "5"}, "home.Y: must be a finite number of mm, not '5'"),
    ({"Z": float("nan")}, "home.Z: must be a finite number of mm, not nan"),
    ({"Z": float("-inf")}, "home.Z: must be a finite number of mm, not -inf"),
    ({"X": 1500.0 + 2e-9}, "home.X: 1500 mm is outside the travel 100 … 1500 mm"),
    ({"Y": -200.5}, "home.Y: -200.5 mm is outside the travel -200 … 1200 mm"),
    (50.0, "home.X: 50 mm is outside the travel 100 … 1500 mm"),
])
def test_a_home_outside_the_travel_or_not_a_number_is_refused(home, message) -> None:
    with pytest.raises(ExportError) as info:
        _home(bare(None), home)
    assert str(info.value) == message


BLIND = ("LinuxCNC applies no trim until a joint first moves, so a joint homed without a move "
         "is uncompensated at home and its first move steps it by that much (a step inside the "
         "comp filter's blind window, 5..10 µm at 20000 mm/s^2 and 1 ms, is never applied: "
         "docs/export-linuxcnc.md); after homing, move each joint once (away and back) before "
         "measuring or cutting, ")


def test_the_trim_at_home_warning_as_written_by_hand() -> None:
    """Forward trims 12.3, −0.5, 0 µm at home, Y's reverse 21.3 µm: above 1 µm, one warning
    naming the home, each trim to 0.01 µm (the reverse only where it differs), the limit, and
    the way out — for least-squares tables the lines tables, zero at the map's reference."""
    homes = {"X": 100.0, "Y": 600.0, "Z": 0.0}
    at = {"X": (0.0123, 0.0123), "Y": (-0.0005, 0.0213), "Z": (0.0, 0.0)}
    inp = bare({"X": -50.0, "Y": 600.0, "Z": 10.0})
    (w,) = home_trim_warning(inp, homes, at, 0.001, "lsq")
    assert w.text == (
        "warning: the tables' trim at the home position (X 100, Y 600, Z 0 mm) is "
        "X +12.30 µm, Y -0.50 µm (reverse +21.30 µm), Z +0.00 µm, above 1 µm: " + BLIND
        + "or export --tables lines --extrapolation model (the component values, zero at the "
        "map's reference position X -50, Y 600, Z 10 mm)")
    assert str(w) == w.text
    assert w.short == ("trim at home (X 100, Y 600, Z 0 mm): X +12.30, Y -0.50, Z +0.00 µm, "
                       "above 1 µm: move each joint once after homing, or --tables lines "
                       "--extrapolation model")
    (w,) = home_trim_warning(bare(None), homes, at, 0.001, "lsq")  # no reference: 0
    assert w.text.endswith("(the component values, zero at the map's reference position X 0, "
                           "Y 0, Z 0 mm)")
    (w,) = home_trim_warning(bare({"Y": 250.0}), homes, at, 0.001, "lsq")
    assert w.text.endswith("reference position X 0, Y 250, Z 0 mm)")
    (w,) = home_trim_warning(bare(None), homes, at, 0.0005, "lines")
    assert w.text.endswith(", above 0.5 µm: " + BLIND + "or give the home position "
                           "(--set home=X=...,Y=...,Z=...) if it differs")
    assert w.short.endswith("above 0.5 µm: move each joint once after homing")


def test_the_trim_at_home_warning_from_both_sides_of_the_limit() -> None:
    """No warning when every trim at home, forward and reverse, is at most the limit (equal
    included, 0 with a limit of 0); a reverse trim alone above it warns."""
    homes = {"X": 100.0, "Y": 0.0, "Z": 0.0}
    inp = bare(None)
    at = {"X": (0.001, -0.001), "Y": (-0.001, 0.0), "Z": (0.0, 0.0)}
    assert home_trim_warning(inp, homes, at, 0.001, "lsq") == []
    zero = {a: (0.0, 0.0) for a in "XYZ"}
    assert home_trim_warning(inp, homes, zero, 0.0, "lsq") == []
    reverse_only = {"X": (0.0, 0.0), "Y": (0.0009, -0.0011), "Z": (0.0, 0.0)}
    (w,) = home_trim_warning(inp, homes, reverse_only, 0.001, "lines")
    assert "Y +0.90 µm (reverse -1.10 µm)" in w.text
    (w,) = home_trim_warning(inp, homes, {**zero, "Z": (-0.0011, -0.0011)}, 0.001, "lines")
    assert "X +0.00 µm, Y +0.00 µm, Z -1.10 µm, above 1 µm" in w.text
