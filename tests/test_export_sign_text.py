"""The sign each controller's tables rest on (reports/export/sign.py), from hand-built tables
(fast).

Held against the sign rules of docs/export-tables.md "The sign" and the formats' pages, worked
by hand here: a value the control treats as an ERROR is removed (the axis moves by −value:
SINUMERIK MSEC by K3, its CEC assumed so; HEIDENHAIN's ``*.COM``; ISG's error list), a
CORRECTION is added (LinuxCNC by its source, FANUC assumed); the opposite sign turns round
SINUMERIK's CEC tables only (MSEC's sign is the manual's), every table of the others (eq. 1);
the one-node test names the node where a table moves its output axis most, the other axes at
the map's reference position clipped into the travel, and the move −described(p) to expect.
Each test well under a CPU-second (mutation testing: docs/testing.md).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from reports.export.base import CompensationInput
from reports.export.sign import (
    SIGNS,
    node_check,
    opposite_residual,
    sign_warning,
    table_described,
    volumetric_check,
)
from reports.export.stated import ExportWarning

TRAVEL = {"X": (0.0, 200.0), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)}
SQUARE = {"EC0Y": 1e-5, "EB0Z": 2e-5, "EA0Z": -3e-5}


def make_input(volumetric=None, reference=None, measured_range=None, squareness=None,
               tool_offset=(0.0, 0.0, 0.0)) -> CompensationInput:
    frame = pd.DataFrame([], columns=["axis", "position", "component", "value", "u"])
    return CompensationInput("m", dict(TRAVEL), {"X": 100.0, "Y": 50.0, "Z": 50.0}, ("Z",),
                             ("Y", "X"), frame, dict(SQUARE if squareness is None else squareness),
                             volumetric or (lambda p, t: np.zeros_like(p)), tool_offset,
                             reference=reference, measured_range=measured_range)


#: Hand tables: X's own (positioning), Y → X and Z → Y (cross).
FIT = SimpleNamespace(
    tables={("X", "X"): np.array([0.0, 0.001]), ("Y", "X"): np.array([0.0, 0.002]),
            ("Z", "Y"): np.array([0.003, 0.0])},
    positions={"X": np.array([0.0, 100.0]), "Y": np.array([0.0, 100.0]),
               "Z": np.array([-100.0, 0.0])},
    volume={"X": (0.0, 200.0), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)},
    tool_offset=(0.0, 0.0, 0.0))
#: At (50, 25, -50): X's own 0.0005, Y → X 0.0005, Z → Y 0.0015 mm; the squareness field
#: Δx = −EC0Y·y + EB0Z·z = −0.00125, Δy = −EA0Z·z = −0.0015 mm.
P = np.array([[50.0, 25.0, -50.0], [150.0, 200.0, 10.0]])


@pytest.mark.parametrize(("fmt", "square", "flip", "assumed_only", "want"), [
    ("sinumerik", "merge", False, False, [0.001, 0.0015, 0.0]),
    ("sinumerik", "merge", True, False, [0.0, -0.0015, 0.0]),  # the CEC tables only
    ("sinumerik", "merge", False, True, [0.0005, 0.0015, 0.0]),  # CEC only
    ("sinumerik", "merge", True, True, [-0.0005, -0.0015, 0.0]),
    ("sinumerik", "none", False, False, [0.001, 0.0015, 0.0]),
    ("sinumerik", "separate", False, False, [-0.00025, 0.0, 0.0]),  # + the squareness tables
    ("sinumerik", "separate", True, False, [0.00125, 0.0, 0.0]),  # which flip with the CEC
    ("heidenhain", "merge", True, False, [-0.001, -0.0015, 0.0]),  # every table
    ("heidenhain", "merge", False, True, [0.001, 0.0015, 0.0]),  # all its signs assumed
    ("heidenhain", "separate", False, False, [0.001, 0.0015, 0.0]),  # no squareness tables
    ("fanuc", "merge", True, True, [-0.001, -0.0015, 0.0]),
])
def test_table_described_worked_by_hand(fmt, square, flip, assumed_only, want) -> None:
    described = table_described(make_input(), FIT, fmt, square, flip=flip,
                                assumed_only=assumed_only)
    got = described(P)
    np.testing.assert_allclose(got[0], want, rtol=0, atol=1e-15)
    # beyond the tables' ends: the end values (x 150 → 0.001, y 200 → 0.002, z 10 → 0)
    s_own = -1.0 if flip and fmt != "sinumerik" else 1.0
    s_cross = -1.0 if flip else 1.0
    own = 0.0 if assumed_only and fmt == "sinumerik" else 0.001
    far = np.array([s_own * own + s_cross * 0.002, 0.0, 0.0])
    if fmt == "sinumerik" and square == "separate":
        far += s_cross * np.array([-1e-5 * 200.0 + 2e-5 * 10.0, 3e-5 * 10.0, 0.0])
    np.testing.assert_allclose(got[1], far, rtol=0, atol=1e-15)


def test_table_described_defaults_are_merge_and_the_assumed_sign() -> None:
    np.testing.assert_allclose(table_described(make_input(), FIT, "sinumerik")(P[:1])[0],
                               [0.001, 0.0015, 0.0], rtol=0, atol=1e-15)


def test_opposite_residual_is_the_residual_of_what_is_described() -> None:
    """On the stated residual's grid over the fit's volume at its tool offset: a constant
    (3, 4, 0) µm error and nothing described leave 5 µm; described exactly, nothing."""
    c = np.array([0.003, 0.004, 0.0])
    seen = []

    def vol(p, t):
        seen.append(np.array(t))
        return np.broadcast_to(c, p.shape).copy()

    inp = make_input(vol)
    fit = SimpleNamespace(**{**vars(FIT), "tool_offset": (1.0, 2.0, 3.0),
                             "volume": {"X": (50.0, 60.0), "Y": (0.0, 100.0),
                                        "Z": (-100.0, 0.0)}})
    grids = []

    def described(p):
        grids.append(p)
        return np.zeros_like(p)

    assert opposite_residual(inp, fit, described) == pytest.approx((0.005, 0.005), rel=1e-12)
    np.testing.assert_array_equal(seen[-1], [1.0, 2.0, 3.0])
    assert grids[-1][:, 0].min() == 50.0 and grids[-1][:, 0].max() == 60.0
    rms, peak = opposite_residual(inp, fit, lambda p: np.broadcast_to(c, p.shape))
    assert rms == 0.0 and peak == 0.0


def test_the_sign_warning_word_for_word() -> None:
    w = sign_warning("sinumerik", (0.00213, 0.0092), (0.013034, 0.0331551))
    assert isinstance(w, ExportWarning)
    assert w.text == (
        "warning: sign assumed (docs/export-sinumerik.md): confirm with the one-node test "
        "before use (README.txt of the export): the CEC ($AN_CEC) sign is not stated by the "
        "sources found; with the CEC tables' opposite sign these tables would leave RMS "
        "13.03 µm, max 33.16 µm (instead of RMS 2.13 µm, max 9.20 µm)")
    assert w.short == ("sign assumed (docs/export-sinumerik.md): confirm with the one-node "
                       "test (with the CEC tables' opposite sign they would leave RMS 13.03, "
                       "max 33.16 µm)")
    w = sign_warning("isg", (0.0125, 0.0375), (0.0191, 0.05961))
    assert w.text == (
        "warning: sign assumed (docs/export-grid-isg.md): confirm with the one-node test "
        "before use (README.txt of the export): the sign of the error list (negate unset) is "
        "not stated by the sources found; with the opposite sign these tables would leave RMS "
        "19.10 µm, max 59.61 µm (instead of RMS 12.50 µm, max 37.50 µm)")
    assert w.short == ("sign assumed (docs/export-grid-isg.md): confirm with the one-node test "
                       "(with the opposite sign they would leave RMS 19.10, max 59.61 µm)")


def test_the_signs_of_the_formats() -> None:
    """What each format's value is and what the opposite sign turns round (the formats'
    pages, "Sign")."""
    assert {f: (b.holds, b.flips, bool(b.assumed)) for f, b in SIGNS.items()} == {
        "linuxcnc": ("correction", "all", False), "sinumerik": ("error", "cross", True),
        "heidenhain": ("error", "all", True), "fanuc": ("correction", "all", True),
        "isg": ("error", "all", True), "grid": ("correction", "all", False)}
    assert {f: b.doc for f, b in SIGNS.items()} == {
        "linuxcnc": "docs/export-linuxcnc.md", "sinumerik": "docs/export-sinumerik.md",
        "heidenhain": "docs/export-heidenhain.md", "fanuc": "docs/export-fanuc.md",
        "isg": "docs/export-grid-isg.md", "grid": "docs/export-grid-isg.md"}


#: Nodes beyond the travel (X -50, 250) hold the largest |value| but cannot be moved to.
TABLES = {("X", "X"): np.array([0.9, 0.001, -0.002, 0.9]),
          ("Y", "Z"): np.array([0.0, 0.0015, -0.0005]),
          ("Z", "Y"): np.array([0.0004, 0.0, 0.0])}
NODES = {"X": np.array([-50.0, 0.0, 100.0, 250.0]), "Y": np.array([0.0, 50.0, 100.0]),
         "Z": np.array([-100.0, -50.0, 0.0])}


def removed(p: np.ndarray) -> np.ndarray:
    """What the tables remove at p: their sum, linear between the nodes."""
    out = np.zeros_like(p)
    for (i, o), v in TABLES.items():
        out[:, "XYZ".index(o)] += np.interp(p[:, "XYZ".index(i)], NODES[i], v)
    return out


def test_node_check_heidenhain_the_largest_move_inside_the_travel() -> None:
    """Of X's nodes inside the travel, X 100 (|−0.002|; the 0.9 at X −50 and 250 are beyond
    it); the other axes at the reference (Y 500 clipped to 100, Z not given: 0); the move
    there is +2.00 µm, larger than Y → Z's 1.5 (at Y 50) and Z → Y's 0.4 (at Z −100)."""
    inp = make_input(reference={"X": 50.0, "Y": 500.0})
    lines = node_check(inp, "heidenhain", removed, TABLES, NODES)
    assert lines == [
        "One-node test (settles the assumed sign; docs/export-heidenhain.md, \"Sign\"): move "
        "to X 100, Y 100, Z 0 mm (the node of axis X where the tables move X most) and measure "
        "the X position with a dial indicator or the laser with the compensation off (the "
        "*.CMA line not active) and on.",
        "  Expected: with the compensation on, X stands +2.00 um from where it stands with it "
        "off (the position display unchanged).",
        "  If it stands -2.00 um off instead, the sign is the opposite one: the tables must be "
        "negated; do not use them."]


def test_node_check_sinumerik_only_the_cec_tables() -> None:
    """SINUMERIK: the MSEC tables' sign is the manual's, so only a CEC table is tested: Y → Z
    at Y 50 (X at the reference 50, Z at 0): Z moves −(0.0015 + Z's own 0) mm."""
    inp = make_input(reference={"X": 50.0, "Y": 500.0, "Z": 0.0})
    lines = node_check(inp, "sinumerik", removed, TABLES, NODES)
    assert lines[0] == (
        "One-node test (settles the assumed sign; docs/export-sinumerik.md, \"Sign\"): move to "
        "X 50, Y 50, Z 0 mm (the node of axis Y where the tables move Z most) and measure the "
        "Z position with a dial indicator or the laser with the CEC tables off (MD32710 "
        "$MA_CEC_ENABLE = 0 or SD41300 $SN_CEC_TABLE_ENABLE[t] = 0) and on.")
    assert lines[1:] == [
        "  Expected: with the compensation on, Z stands -1.50 um from where it stands with it "
        "off (the position display unchanged).",
        "  If it stands +1.50 um off instead, the sign is the opposite one: export again with "
        "the other --set cec_holds= (error / correction)."]


@pytest.mark.parametrize(("fmt", "off", "then"), [
    ("fanuc", "the pitch error compensation off and on (or the laser reading with and without "
     "the data)", "the data must be negated; do not use them."),
    ("linuxcnc", "the COMP_FILE lines removed (the joint's BACKLASH then applies again) and in "
     "place (restart between), after a move in +", "LinuxCNC is not applying these files as "
     "its source does; do not use them."),
    ("grid", "the compensation off and on", "do not use the tables."),
])
def test_node_check_of_the_other_formats(fmt, off, then) -> None:
    """A table with one value: the reference clipped into the travel from below (X −10 → 0,
    Y −5 → 0, Z −300 → −100); LinuxCNC's sign is sourced ("confirms the sign")."""
    inp = make_input(reference={"X": -10.0, "Y": -5.0, "Z": -300.0})
    tables = {("Y", "Y"): np.array([0.0, -0.00125, 0.0])}

    def described(p):
        return np.stack([np.zeros(len(p)), np.interp(p[:, 1], NODES["Y"], tables["Y", "Y"]),
                         np.zeros(len(p))], axis=1)

    lines = node_check(inp, fmt, described, tables, NODES)
    what = "confirms the sign" if fmt in ("linuxcnc", "grid") else "settles the assumed sign"
    assert lines == [
        f"One-node test ({what}; {SIGNS[fmt].doc}, \"Sign\"): move to X 0, Y 50, Z -100 mm (the "
        f"node of axis Y where the tables move Y most) and measure the Y position with a dial "
        f"indicator or the laser with {off}.",
        "  Expected: with the compensation on, Y stands +1.25 um from where it stands with it "
        "off (the position display unchanged).",
        f"  If it stands -1.25 um off instead, the sign is the opposite one: {then}"]


def test_node_check_ties_nothing_to_test_and_nodes_at_the_travel_ends() -> None:
    """Equal moves: the first table's node is kept; no table, only tables beyond the travel,
    or (SINUMERIK) only MSEC tables: nothing to test. A node within 1e-9 mm of the travel's
    end can be moved to."""
    inp = make_input()
    ties = {("X", "Y"): np.array([0.0, 0.001]), ("Z", "Y"): np.array([0.001, 0.0])}
    nodes = {"X": np.array([0.0, 200.0 + 5e-10]), "Z": np.array([-100.0 - 5e-10, 0.0])}

    def described(p):
        return np.stack([np.zeros(len(p)), np.full(len(p), 0.001), np.zeros(len(p))], axis=1)

    lines = node_check(inp, "heidenhain", described, ties, nodes)
    assert "move to X 200, Y 0, Z 0 mm (the node of axis X where the tables move Y most)" \
        in lines[0]
    lines = node_check(inp, "heidenhain", described, dict(reversed(ties.items())), nodes)
    assert "move to X 0, Y 0, Z -100 mm (the node of axis Z where the tables move Y most)" \
        in lines[0]
    assert node_check(inp, "heidenhain", described) == []
    assert node_check(inp, "heidenhain", described, {}, {}) == []
    far = {"X": np.array([-1.0, 200.0 + 2e-9]), "Z": np.array([-100.0 - 2e-9, 0.5])}
    assert node_check(inp, "heidenhain", described, ties, far) == []
    # a table beyond the travel, then one inside it: the second is tested; 12.50 um
    lines = node_check(inp, "heidenhain", lambda p: np.full_like(p, -0.0125), ties,
                       {"X": far["X"], "Z": nodes["Z"]})
    assert "move to X 0, Y 0, Z -100 mm (the node of axis Z where" in lines[0]
    assert "Y stands +12.50 um from" in lines[1] and "If it stands -12.50 um off" in lines[2]
    own = {("X", "X"): np.array([0.0, 0.001])}
    assert node_check(inp, "sinumerik", described, own, nodes) == []
    # moves of zero: the first table that can be moved to
    assert "move to X 200, Y 0, Z 0 mm" in node_check(inp, "heidenhain",
                                                      lambda p: np.zeros_like(p), ties, nodes)[0]


def test_volumetric_check_the_largest_error_inside_the_measured_range() -> None:
    """The map's pitch nodes inside the measured range (to 1e-9 mm): X 100 (0 and 200 are
    beyond 50..150), Y 0, 50, 100 (the range a hair wider), Z -100, -50, 0; the error
    e = (x·1e-5, −y·2e-5, z·1e-5) mm at the tool offset is largest at Y 100 (−2 µm): the move
    +2.00 um."""
    seen = []

    def vol(p, t):
        seen.append((p.copy(), np.array(t)))
        return np.stack([p[:, 0] * 1e-5, -p[:, 1] * 2e-5, p[:, 2] * 1e-5], axis=1)

    inp = make_input(vol, measured_range={"X": (50.0, 150.0), "Y": (-1e-10, 100.0 + 1e-10),
                                          "Z": (-100.0, 0.0)}, tool_offset=(1.0, 2.0, 3.0))
    lines = volumetric_check(inp, "isg")
    grid, t = seen[-1]
    np.testing.assert_array_equal(t, [1.0, 2.0, 3.0])
    assert sorted(set(grid[:, 0])) == [100.0] and sorted(set(grid[:, 1])) == [0.0, 50.0, 100.0]
    assert sorted(set(grid[:, 2])) == [-100.0, -50.0, 0.0] and len(grid) == 9
    assert lines == [
        "One-node test (settles the assumed sign; docs/export-grid-isg.md): move to X 100, "
        "Y 100, Z -100 mm (a node of the map's pitch, inside the measured range, where the "
        "map's error is largest) and measure the Y position with the laser with the volumetric "
        "compensation off and on.",
        "  Expected: with it on, Y stands +2.00 um from where it stands with it off (the "
        "correction of the map's error there).",
        "  If it stands -2.00 um off instead, the sign is the opposite one: do not use the "
        "tables."]


def test_volumetric_check_without_a_range_and_with_an_axis_outside_it() -> None:
    """No measured range: the whole travel; a range between two nodes of an axis: that axis's
    nodes all (none is inside); the largest of the three coordinates of the largest vector;
    grid's sign confirmed, not assumed."""
    def vol(p, t):
        x, y, z = p[:, 0] / 200.0, p[:, 1] / 100.0, p[:, 2]
        return np.stack([x * 0.002, -y * x * 0.001, z * 3e-5 * x * y], axis=1)

    lines = volumetric_check(make_input(vol), "grid")
    # the largest vector (2, -1, -3) µm at (200, 100, -100); its largest coordinate Z, the
    # move +3.00 um
    assert lines[0] == (
        "One-node test (confirms the sign; docs/export-grid-isg.md): move to X 200, Y 100, "
        "Z -100 mm (a node of the map's pitch, inside the measured range, where the map's "
        "error is largest) and measure the Z position with the laser with the volumetric "
        "compensation off and on.")
    assert lines[1].startswith("  Expected: with it on, Z stands +3.00 um ")
    assert lines[2].startswith("  If it stands -3.00 um off instead")
    lines = volumetric_check(make_input(vol, measured_range={
        "X": (0.0, 200.0), "Y": (10.0, 40.0), "Z": (-100.0, 0.0)}), "isg")
    assert "move to X 200, Y 100, Z -100 mm" in lines[0]
    lines = volumetric_check(make_input(vol, measured_range={
        "X": (0.0, 150.0), "Y": (0.0, 60.0), "Z": (-60.0, 0.0)}), "isg")
    # X 100: 1 µm on X at every Y and Z, the first node of the grid (x slowest, z fastest)
    assert "move to X 100, Y 0, Z -50 mm" in lines[0]
    assert "the X position" in lines[0]
    assert lines[1].startswith("  Expected: with it on, X stands -1.00 um ")


def test_volumetric_check_ties_go_to_the_first_node_x_slowest() -> None:
    """Of equal errors the first node in the grid's order (x slowest, z fastest: the C order
    of the map's grid) is named; the range's tolerance is 1e-9 mm, not more (a range 0.5 mm
    inside the end nodes leaves them out); a 12.5 µm move is written 12.50."""
    def vol(p, t):
        x, y = p[:, 0], p[:, 1]
        hit = ((x == 0.0) & (y == 50.0)) | ((x == 100.0) & (y == 0.0))
        return np.stack([np.where(hit, 0.0125, 0.0), 0 * x, 0 * x], axis=1)

    lines = volumetric_check(make_input(vol), "isg")
    assert "move to X 0, Y 50, Z -100 mm" in lines[0]
    assert "X stands -12.50 um" in lines[1] and "If it stands +12.50 um off" in lines[2]
    lines = volumetric_check(make_input(vol, measured_range={
        "X": (0.5, 199.5), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)}), "isg")
    assert "move to X 100, Y 0, Z -100 mm" in lines[0]

    def rising(p, t):  # largest at Y 100, then at Y 50
        return np.stack([0.001 * (p[:, 1] == 100.0) + 0.0005 * (p[:, 1] == 50.0),
                         0 * p[:, 0], 0 * p[:, 0]], axis=1)

    lines = volumetric_check(make_input(rising, measured_range={
        "X": (0.0, 200.0), "Y": (0.0, 99.5), "Z": (-100.0, 0.0)}), "isg")
    assert "move to X 0, Y 50, Z -100 mm" in lines[0]
