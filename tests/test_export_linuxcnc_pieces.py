"""The LinuxCNC writer's small functions against their rules written out by hand (fast).

reports/export/linuxcnc.py: ``backlash_of`` / ``backlash_note`` (LinuxCNC ignores ``[JOINT_n]
BACKLASH`` with a COMP_FILE, control.c ``compute_screw_comp``, so the tables carry ±b/2 and
every joint's b must be stated), ``_joint_map`` (joint numbers 0 … EMCMOT_MAX_JOINTS − 1 = 15,
one axis per joint; matrixkins and volmapkins map joints 0, 1, 2 to X, Y, Z), the squareness
statements (DESIGN.md: x error = −EC0Y·y + EB0Z·z, y error = −EA0Z·z), the headers' stamp and
the trims' text. No LinuxCNC here (tests/test_linuxcnc.py runs the real one); each test well
under a CPU-second (mutation testing: docs/testing.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from reports.export.base import ExportError
from reports.export.linuxcnc import (
    _check_finite,
    _check_matrix,
    _fmt_trim,
    _joint_map,
    _joint_room_note,
    _stamp,
    backlash_note,
    backlash_of,
    comp_file_name,
    hal_file_name,
    squareness_left,
    squareness_notes,
)
from tests.test_export_linuxcnc_plan import Clock, hand_map

HEAD = ("[JOINT_n] BACKLASH: LinuxCNC ignores it while a COMP_FILE is loaded (src/emc/motion/"
        "control.c, compute_screw_comp); these tables replace it")


def test_backlash_of_one_number_or_every_axis_in_0_to_1_mm() -> None:
    """One number for all three joints, or X, Y and Z each (an int is mm too); 0 and 1 mm are
    the ends of the accepted range; each refusal names the axis and the value."""
    assert backlash_of(None) is None
    assert backlash_of(0.005) == {"X": 0.005, "Y": 0.005, "Z": 0.005}
    got = backlash_of({"Z": 1, "X": 0.0, "Y": 0.25})
    assert got == {"X": 0.0, "Y": 0.25, "Z": 1.0} and list(got) == ["X", "Y", "Z"]
    assert all(type(v) is float for v in got.values())
    assert backlash_of(1.0) == {"X": 1.0, "Y": 1.0, "Z": 1.0}
    every = "must be a number of mm in 0 … 1, not"
    cases = [
        ({"X": 0.01}, "backlash: Y, Z not stated: give every axis (backlash=X=...,Y=...,Z=..., "
                      "mm; 0 for a joint without backlash), or one number for all"),
        ({"X": 0.0, "Z": 0.0}, "backlash: Y not stated: give every axis (backlash=X=...,Y=...,"
                               "Z=..., mm; 0 for a joint without backlash), or one number for all"),
        ({"X": 0, "Y": 0, "Z": 0, "B": 0, "A": 0}, "backlash: unknown axis 'A' (X, Y, Z)"),
        ({"x": 0, "Y": 0, "Z": 0}, "backlash: unknown axis 'x' (X, Y, Z)"),
        (-1e-9, f"backlash.X: {every} -1e-09"),
        (1.0000001, f"backlash.X: {every} 1.0000001"),
        ({"X": 0.0, "Y": float("nan"), "Z": 0.0}, f"backlash.Y: {every} nan"),
        ({"X": 0.0, "Y": 0.0, "Z": float("inf")}, f"backlash.Z: {every} inf"),
        (True, f"backlash.X: {every} True"),
        ({"X": 0.0, "Y": 0.0, "Z": "0.01"}, f"backlash.Z: {every} '0.01'"),
    ]
    for bad, message in cases:
        with pytest.raises(ExportError) as info:
            backlash_of(bad)
        assert str(info.value) == message


def test_backlash_note_says_what_the_tables_carry() -> None:
    """Not stated, stated 0 for every joint (also 0 as an int), stated per joint."""
    assert backlash_note(None) == (
        HEAD + ": backlash NOT STATED, the tables carry none (reverse = forward; the map "
        "records no approach direction): state it with --set backlash=X=...,Y=...,Z=... (mm) "
        "or backlash=0")
    zero = (HEAD + ": backlash stated 0 for every joint, the tables carry none (reverse = "
            "forward; the map records no approach direction)")
    assert backlash_note({"X": 0.0, "Y": 0.0, "Z": 0.0}) == zero
    assert backlash_note({"X": 0, "Y": 0, "Z": 0}) == zero
    assert backlash_note({"X": 0.0, "Y": 0.0, "Z": 0.012}) == (
        HEAD + " and carry the backlash stated, forward = trim + b/2, reverse = trim - b/2 "
        "(LinuxCNC's own rule): X b = 0 mm, Y b = 0 mm, Z b = 0.012 mm; the map records no "
        "approach direction, so the reversal is that b alone")


def test_joint_map_numbers_one_axis_per_joint_below_16() -> None:
    """X→0, Y→1, Z→2 by default; any one-to-one mapping onto 0 … 15 with trivkins (numpy
    integers too, returned as int); every refusal's line; a matrix kinematics only with the
    default."""
    assert _joint_map(None, "trivkins") == {"X": 0, "Y": 1, "Z": 2}
    got = _joint_map({"Z": np.int64(0), "X": 15, "Y": 7}, "trivkins")
    assert got == {"Z": 0, "X": 15, "Y": 7} and all(type(v) is int for v in got.values())
    assert _joint_map({"X": 0, "Y": 1, "Z": 2}, "volmapkins") == {"X": 0, "Y": 1, "Z": 2}
    cases = [
        ({"X": 0, "Y": 1}, "trivkins", "joints: needs exactly the axes X, Y, Z, got ['X', 'Y']"),
        ({"X": 0, "Y": 1, "Z": 2, "A": 3}, "trivkins",
         "joints: needs exactly the axes X, Y, Z, got ['A', 'X', 'Y', 'Z']"),
        ({"X": 0, "Y": 16, "Z": 2}, "trivkins",
         "joints.Y: joint number must be an integer 0 … 15, not 16"),
        ({"X": -1, "Y": 1, "Z": 2}, "trivkins",
         "joints.X: joint number must be an integer 0 … 15, not -1"),
        ({"X": 0, "Y": 1, "Z": True}, "trivkins",
         "joints.Z: joint number must be an integer 0 … 15, not True"),
        ({"X": 0, "Y": 1, "Z": 2.0}, "trivkins",
         "joints.Z: joint number must be an integer 0 … 15, not 2.0"),
        ({"X": 3, "Y": 1, "Z": 3}, "trivkins",
         "joints: two axes on one joint: {'X': 3, 'Y': 1, 'Z': 3}"),
        ({"X": 1, "Y": 0, "Z": 2}, "matrixkins",
         "matrixkins maps joints 0, 1, 2 to X, Y, Z; another joint mapping needs "
         "kinematics='trivkins' (squareness then not compensated)"),
        ({"X": 0, "Y": 1, "Z": 3}, "volmapkins",
         "volmapkins maps joints 0, 1, 2 to X, Y, Z; another joint mapping needs "
         "kinematics='trivkins' (squareness then not compensated)"),
    ]
    for joints, kinematics, message in cases:
        with pytest.raises(ExportError) as info:
            _joint_map(joints, kinematics)
        assert str(info.value) == message


def test_squareness_left_and_the_notes_on_an_asymmetric_travel() -> None:
    """X 0..400, Y 0..300, Z −200..0 mm; EC0Y = −3e-5, EB0Z = 5e-6, EA0Z = −1e-5 rad: EC0Y
    changes the x error by 30 µrad · 300 mm = 9 µm over Y, EB0Z by 5 µrad · 200 mm = 1 µm over
    Z, EA0Z the y error by 10 µrad · 200 mm = 2 µm over Z (magnitudes: the sign does not change
    the range); with a matrix kinematics the notes state the terms it carries, signed."""
    inp = hand_map()
    square = {"EC0Y": -3e-5, "EB0Z": 5e-6, "EA0Z": -1e-5}
    left = squareness_left(inp, square)
    assert left == pytest.approx({"EC0Y": 0.009, "EB0Z": 0.001, "EA0Z": 0.002}, rel=1e-12)
    moved = dataclasses.replace(inp, travel={"X": (0.0, 400.0), "Y": (-50.0, 250.0),
                                             "Z": (-150.0, 50.0)})
    assert squareness_left(moved, square) == pytest.approx(left, rel=1e-12)
    assert squareness_notes(inp, square, "trivkins")[1:5] == [
        "  EC0Y = -30.00 µrad leaves an x error that changes by 9.00 µm over the Y travel",
        "  EB0Z = +5.00 µrad leaves an x error that changes by 1.00 µm over the Z travel",
        "  EA0Z = -10.00 µrad leaves a y error that changes by 2.00 µm over the Z travel",
        "  together up to 10.00 µm in x and 2.00 µm in y across the working volume (corner to "
        "corner);"]
    assert squareness_notes(inp, square, "matrixkins") == [
        "squareness compensated by matrixkins (EC0Y = -30.00 µrad, EB0Z = +5.00 µrad, EA0Z = "
        "-10.00 µrad)",
        "LinuxCNC 2.10 and later only: 2.9 has no matrixkins and does not start with it."]


def test_the_notes_round_their_numbers_once() -> None:
    """Numbers just below a rounding step stay below it: EC0Y = 5.0000049 mrad is +5000.00
    µrad (not +5000.01), EA0Z = 24.97 µrad leaves 24.97 µrad · 200 mm = 4.994 µm, printed
    4.99 (not 5.00), with trivkins and with a matrix kinematics."""
    square = {"EC0Y": 5.0000049e-3, "EB0Z": 0.0, "EA0Z": 2.497e-5}
    notes = squareness_notes(hand_map(), square, "trivkins")
    assert notes[1] == ("  EC0Y = +5000.00 µrad leaves an x error that changes by 1500.00 µm "
                        "over the Y travel")
    assert notes[3] == ("  EA0Z = +24.97 µrad leaves a y error that changes by 4.99 µm over "
                        "the Z travel")
    assert notes[4] == ("  together up to 1500.00 µm in x and 4.99 µm in y across the working "
                        "volume (corner to corner);")
    assert squareness_notes(hand_map(), square, "volmapkins")[0] == (
        "squareness compensated by volmapkins (EC0Y = +5000.00 µrad, EB0Z = +0.00 µrad, EA0Z = "
        "+24.97 µrad)")


def test_joint_room_note_is_the_largest_shift_of_a_corner_per_joint() -> None:
    """joint − p = (C − I)·p at the 8 corners of X 0..400, Y 0..300, Z −200..0 mm, by hand for
    C − I with C_xy = 1e-5, C_xz = 2e-5, C_yx = −3e-5, C_zz = 4e-5: x max |1e-5 y + 2e-5 z| =
    3 µm (y 300, z 0) vs 4 µm (y 0, z −200): 4.0; y max |−3e-5 x| = 12.0; z max |4e-5 z| =
    8.0 µm; with C_zz = 1 + 4.995e-4, z 99.9 µm (just below 100.0)."""
    c = np.eye(3)
    c[0, 1], c[0, 2], c[1, 0], c[2, 2] = 1e-5, 2e-5, -3e-5, 1 + 4e-5
    assert _joint_room_note(hand_map(), c) == (
        "joint = C*p reaches beyond the axis travel at its corners by up to X 4.0 µm, Y 12.0 µm, "
        "Z 8.0 µm: the [JOINT_n] MIN_LIMIT/MAX_LIMIT need that room beyond the [AXIS_] limits")
    c[2, 2] = 1 + 4.995e-4
    assert _joint_room_note(hand_map(), c).startswith(
        "joint = C*p reaches beyond the axis travel at its corners by up to X 4.0 µm, Y 12.0 µm, "
        "Z 99.9 µm: ")


def test_the_stamp_names_the_machine_the_utc_time_and_the_notes(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """'<machine>, written by volmap <UTC time>' then '; <note>' for the override and each
    state note the map carries, in that order (compensation before thermal, whatever the
    order given); a map without a name is 'machine'."""
    monkeypatch.setattr("reports.export.linuxcnc.datetime", Clock)
    when = "written by volmap 2026-12-22 10:00:05 UTC"
    inp = hand_map()
    assert _stamp(inp) == f"hand map, {when}"
    noted = dataclasses.replace(inp, notes={"thermal": "at 20 C", "override": "",
                                            "compensation": "an increment", "other": "x"})
    assert _stamp(noted) == f"hand map, {when}; an increment; at 20 C"
    assert _stamp(dataclasses.replace(inp, notes={"override": "undetermined"})) == (
        f"hand map, {when}; undetermined")
    assert _stamp(dataclasses.replace(inp, machine_name="")) == f"machine, {when}"
    # a name with a line break cannot reach here (CompensationInput refuses it); others pass
    assert _stamp(dataclasses.replace(inp, machine_name="Fräse 3")) == f"Fräse 3, {when}"


def test_the_trim_text_has_nine_decimals_and_no_negative_zero() -> None:
    """A trim below 0.5e-9 mm in magnitude prints as 0.000000000 whatever its sign; else
    nine decimals, rounded; the file names follow the axis and the kinematics."""
    assert _fmt_trim(-4e-10) == "0.000000000"
    assert _fmt_trim(4e-10) == "0.000000000"
    assert _fmt_trim(-0.0) == "0.000000000"
    assert _fmt_trim(-6e-10) == "-0.000000001"
    assert _fmt_trim(0.0123456789) == "0.012345679"
    assert (comp_file_name("Y"), hal_file_name("volmapkins")) == ("y-comp.txt",
                                                                   "volmapkins.hal")


def test_check_finite_names_the_first_bad_value_and_where() -> None:
    """The first value that is not finite, with its position; finite values pass."""
    at = np.array([0.0, 50.0, 100.0, 150.0])
    _check_finite(np.array([0.0, -1.0, 1e300, 2.0]), "EXX", at)
    with pytest.raises(ExportError) as info:
        _check_finite(np.array([0.0, 1.0, np.inf, np.nan]), "reverse.X", at)
    assert str(info.value) == "reverse.X: value inf at 100 mm is not finite"
    with pytest.raises(ExportError) as info:
        _check_finite(np.array([np.nan, 1.0, 2.0, 3.0]), "EYY", at)
    assert str(info.value) == "EYY: value nan at 0 mm is not finite"


def test_check_matrix_limits_the_corner_shift_to_max_trim_inclusive() -> None:
    """C − I = diag(0, 0, 2⁻²⁰) moves the corners at z = −200 mm by exactly 200·2⁻²⁰ mm
    (binary-exact): accepted with that max_trim, refused just below it; a matrix that is not
    finite is refused before the corners are tried."""
    inp = hand_map()
    c = np.eye(3)
    c[2, 2] += 2.0**-20
    shift = 200 * 2.0**-20
    _check_matrix(inp, c, shift)
    with pytest.raises(ExportError) as info:
        _check_matrix(inp, c, shift * (1 - 1e-12))
    assert str(info.value) == ("matrixkins matrix moves a corner of the travel by 0.000190735 "
                               "mm, beyond 0.000190735 mm (units? a bad fit?)")
    c[0, 1] = np.nan
    with pytest.raises(ExportError) as info:
        _check_matrix(inp, c, 1.0)
    assert str(info.value) == "matrixkins matrix is not finite"
