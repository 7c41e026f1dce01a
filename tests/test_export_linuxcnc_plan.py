"""plan_linuxcnc's numbers and texts against hand computations and LinuxCNC's rules (fast).

A small hand-built map (no simulator run, no demo): X 0..400, Y 0..300 at 100 mm, Z −200..0 at
100 mm; positioning errors given at the nodes (mm) and linear between them, squareness set per
test. The volumetric error is DESIGN.md's (x error = s_x·EXX − EC0Y·y + EB0Z·z, y error =
s_y·EYY − EA0Z·z, z error = s_z·EZZ, s = +1 for a tool-chain axis, −1 for a work-chain one), so
the least-squares positioning tables (piecewise linear between the nodes, as LinuxCNC
interpolates) fit a piecewise-linear EKK exactly: every trim below is written out by hand.

LinuxCNC 2.9's rules (src/emc/motion/usrmotintf.cc ``usrmotLoadComp``, command.c
``EMCMOT_SET_JOINT_COMP``, control.c ``compute_screw_comp``): a COMP_FILE_TYPE 1 line is
``nominal forward_trim reverse_trim``, the trim is added to the joint's commanded position (the
correction, −error), the nominals must increase, the trim is linear between entries and the end
value beyond them, forward while the joint moves up, reverse while it moves down; with a
COMP_FILE loaded ``[JOINT_n] BACKLASH`` is not used, so the tables carry ±b/2. Each test takes
well under a CPU-second (mutation testing: docs/testing.md); the closed loop on the simulated
machine and the command are tests/test_export_linuxcnc.py, the real LinuxCNC
tests/test_linuxcnc.py.
"""

from __future__ import annotations

import dataclasses
import re
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivers.sim.compensation import read_comp_file
from reports.export.base import CompensationInput, ExportError
from reports.export.linuxcnc import plan_linuxcnc, write_linuxcnc

TRAVEL = {"X": (0.0, 400.0), "Y": (0.0, 300.0), "Z": (-200.0, 0.0)}
PITCH = {"X": 100.0, "Y": 100.0, "Z": 100.0}
#: Positioning errors at the nodes, mm (zero at the reference position X 0, Y 0, Z 0).
EXX = [0.0, 0.002, 0.003, 0.001, -0.002]
EYY = [0.0, -0.001, 0.0005, 0.004]
EZZ = [0.003, 0.001, 0.0]
NODES = {"X": [0.0, 100.0, 200.0, 300.0, 400.0], "Y": [0.0, 100.0, 200.0, 300.0],
         "Z": [-200.0, -100.0, 0.0]}
SQUARE = {"EC0Y": 2e-5, "EB0Z": 1e-5, "EA0Z": 2e-5}
#: The INI snippet's backlash comment for "not stated" and the backlash note's head.
NOT_STATED = ("[JOINT_n] BACKLASH: LinuxCNC ignores it while a COMP_FILE is loaded (src/emc/"
              "motion/control.c, compute_screw_comp); these tables replace it: backlash NOT "
              "STATED, the tables carry none (reverse = forward; the map records no approach "
              "direction): state it with --set backlash=X=...,Y=...,Z=... (mm) or backlash=0")


def hand_map(*, square=None, work=(), values=None, component_pitch=None, **fields
             ) -> CompensationInput:
    """The hand-built map: positioning errors ``values`` (default EXX, EYY, EZZ at the nodes,
    linear between), sampled every ``component_pitch`` mm (default the nodes), squareness
    ``square`` (rad), the axes in ``work`` on the work chain; ``fields`` go to the input."""
    values = values or {"X": EXX, "Y": EYY, "Z": EZZ}
    square = dict(square or {})
    sign = {a: -1.0 if a in work else 1.0 for a in "XYZ"}
    rows = []
    for a in "XYZ":
        lo, hi = TRAVEL[a]
        step = (component_pitch or PITCH)[a]
        q = np.linspace(lo, hi, round((hi - lo) / step) + 1)
        v = np.interp(q, NODES[a], values[a])
        rows += [(a, qi, f"E{a}{a}", vi, 0.0) for qi, vi in zip(q, v, strict=True)]
    comps = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])

    def volumetric(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        e = np.stack([sign[a] * np.interp(p[:, i], NODES[a], values[a])
                      for i, a in enumerate("XYZ")], axis=1)
        e[:, 0] += -square.get("EC0Y", 0.0) * p[:, 1] + square.get("EB0Z", 0.0) * p[:, 2]
        e[:, 1] += -square.get("EA0Z", 0.0) * p[:, 2]
        return e

    tool = tuple(a for a in "XYZ" if a not in work)
    return CompensationInput("hand map", dict(TRAVEL), dict(PITCH), tool, tuple(work), comps,
                             square, volumetric, **fields)


def rows(text: str) -> list[tuple[float, float, float]]:
    """The COMP_FILE's lines as numbers (each line exactly three numbers, nothing else)."""
    out = []
    for line in text.splitlines():
        assert re.fullmatch(r"-?\d+\.\d{6} -?\d+\.\d{9} -?\d+\.\d{9}", line), line
        out.append(tuple(float(w) for w in line.split()))
    return out


def comp_table(tmp_path: Path, text: str):
    path = tmp_path / "comp.txt"
    path.write_text(text, encoding="ascii")
    return read_comp_file(path, 1)


# ------------------------------------------------------------------ the COMP_FILE numbers


@pytest.mark.parametrize("tables", ["lines", "lsq"])
def test_comp_files_hold_minus_the_error_at_the_nodes_as_written_by_hand(tables: str) -> None:
    """Every axis carries the tool: the trim (the correction) is −EKK at each node, forward =
    reverse without backlash or reversal error; the lines as written out here (6 decimals for
    the nominal, 9 for the trims, no ``-0.000000000``)."""
    plan = plan_linuxcnc(hand_map(), tables=tables)
    assert plan["tables"]["X"] == ("0.000000 0.000000000 0.000000000\n"
                                   "100.000000 -0.002000000 -0.002000000\n"
                                   "200.000000 -0.003000000 -0.003000000\n"
                                   "300.000000 -0.001000000 -0.001000000\n"
                                   "400.000000 0.002000000 0.002000000\n")
    assert plan["tables"]["Y"] == ("0.000000 0.000000000 0.000000000\n"
                                   "100.000000 0.001000000 0.001000000\n"
                                   "200.000000 -0.000500000 -0.000500000\n"
                                   "300.000000 -0.004000000 -0.004000000\n")
    assert plan["tables"]["Z"] == ("-200.000000 -0.003000000 -0.003000000\n"
                                   "-100.000000 -0.001000000 -0.001000000\n"
                                   "0.000000 0.000000000 0.000000000\n")
    for a, e in (("X", EXX), ("Y", EYY), ("Z", EZZ)):
        nominal, fwd, rev = plan["trims"][a]
        np.testing.assert_array_equal(nominal, NODES[a])
        np.testing.assert_allclose(fwd, -np.array(e), rtol=0, atol=1e-15)
        np.testing.assert_allclose(rev, -np.array(e), rtol=0, atol=1e-15)
    assert plan["scale"] == {"X": 0.0, "Y": 0.0, "Z": 0.0}
    assert plan["backlash"] is None and plan["hal"] is None


def test_backlash_is_carried_as_plus_and_minus_half_and_read_back_by_linuxcncs_rules(
        tmp_path: Path) -> None:
    """b = 4, 2, 0 µm: forward = −EKK + b/2, reverse = −EKK − b/2 (compute_screw_comp's own
    rule for a joint without a table, which BACKLASH no longer gets); read back as LinuxCNC
    does, the trim between nodes is the line between them (X 150 mm: −2.5 ± 2 µm), beyond the
    ends the end value; the trims at home (X 150, Y 250 mm) are that interpolation."""
    lash = {"X": 0.004, "Y": 0.002, "Z": 0.0}
    plan = plan_linuxcnc(hand_map(), tables="lines", backlash=lash,
                         home={"X": 150.0, "Y": 250.0})
    assert plan["backlash"] == lash
    assert rows(plan["tables"]["X"]) == [(0.0, 0.002, -0.002), (100.0, 0.0, -0.004),
                                         (200.0, -0.001, -0.005), (300.0, 0.001, -0.003),
                                         (400.0, 0.004, 0.0)]
    assert rows(plan["tables"]["Y"]) == [(0.0, 0.001, -0.001), (100.0, 0.002, 0.0),
                                         (200.0, 0.0005, -0.0015), (300.0, -0.003, -0.005)]
    assert rows(plan["tables"]["Z"]) == [(-200.0, -0.003, -0.003), (-100.0, -0.001, -0.001),
                                         (0.0, 0.0, 0.0)]
    x = comp_table(tmp_path, plan["tables"]["X"])
    assert x.errors == [] and x.lines_read == 5
    # float32 trims and slopes in the motion module: |trim| <= 0.005 mm to 3e-10 mm
    np.testing.assert_allclose(x.trim(np.array([-50.0, 150.0, 350.0, 450.0]), 1.0),
                               [0.002, -0.0005, 0.0025, 0.004], rtol=0, atol=1e-9)
    np.testing.assert_allclose(x.trim(np.array([-50.0, 150.0, 350.0, 450.0]), -1.0),
                               [-0.002, -0.0045, -0.0015, 0.0], rtol=0, atol=1e-9)
    assert plan["home"] == {"X": 150.0, "Y": 250.0, "Z": 0.0}
    assert plan["home_trims"]["X"] == pytest.approx((-0.0005, -0.0045), rel=0, abs=1e-15)
    assert plan["home_trims"]["Y"] == pytest.approx((-0.00125, -0.00325), rel=0, abs=1e-15)
    assert plan["home_trims"]["Z"] == (0.0, 0.0)
    ini = plan["ini"].splitlines()
    for joint, axis, b in ((0, "X", 0.004), (1, "Y", 0.002), (2, "Z", 0)):
        at = ini.index(f"[JOINT_{joint}]")
        assert ini[at:at + 4] == [
            f"[JOINT_{joint}]",
            f"# axis {axis}; keep your BACKLASH = line: ignored with this COMP_FILE, this table "
            f"carries backlash {b} mm (+-b/2)",
            f"COMP_FILE = {axis.lower()}-comp.txt", "COMP_FILE_TYPE = 1"]
    assert plan["notes"][6] == (
        "[JOINT_n] BACKLASH: LinuxCNC ignores it while a COMP_FILE is loaded (src/emc/motion/"
        "control.c, compute_screw_comp); these tables replace it and carry the backlash "
        "stated, forward = trim + b/2, reverse = trim - b/2 (LinuxCNC's own rule): X b = 0.004 "
        "mm, Y b = 0.002 mm, Z b = 0 mm; the map records no approach direction, so the "
        "reversal is that b alone")


def test_a_reversal_error_of_a_work_chain_axis_gives_the_reverse_trim(tmp_path: Path) -> None:
    """X carries the workpiece: the error of the commanded coordinate is −EXX, so the forward
    trim is +EXX; a reverse positioning error rev (EXX + 3 µm + 2e-6·x) gives the reverse trim
    +rev, with the lines tables and with the least-squares ones (which fit −EXX exactly).
    The components sampled every 200 mm only: the table's 100 mm nodes interpolate them."""
    x = np.array(NODES["X"])
    exx = np.interp(x, [0.0, 200.0, 400.0], [0.0, 0.003, -0.002])
    rev = exx + 0.003 + 2e-6 * x
    values = {"X": [0.0, 0.0015, 0.003, 0.0005, -0.002], "Y": EYY, "Z": EZZ}
    assert np.allclose(values["X"], exx)
    inp = hand_map(work=("X",), values=values,
                   component_pitch={"X": 200.0, "Y": 100.0, "Z": 100.0})
    for tables in ("lines", "lsq"):
        plan = plan_linuxcnc(inp, tables=tables, reverse={"X": list(rev)}, home={"X": 250.0})
        nominal, fwd, back = plan["trims"]["X"]
        np.testing.assert_array_equal(nominal, x)
        np.testing.assert_allclose(fwd, exx, rtol=0, atol=1e-15)
        np.testing.assert_allclose(back, rev, rtol=0, atol=1e-15)
        np.testing.assert_allclose(plan["trims"]["Y"][2], -np.array(EYY), rtol=0, atol=1e-15)
        t = comp_table(tmp_path, plan["tables"]["X"])
        np.testing.assert_allclose(t.reverse, rev, rtol=0, atol=1e-9)
        # home X 250 mm: the line between the nodes 200 and 300
        assert plan["home_trims"]["X"] == pytest.approx(
            ((exx[2] + exx[3]) / 2, (rev[2] + rev[3]) / 2), rel=0, abs=1e-15)


@pytest.mark.parametrize("tables", ["lines", "lsq"])
def test_a_trim_beyond_max_trim_is_refused_and_one_equal_to_it_is_written(tables: str) -> None:
    """max_trim is the largest |trim| accepted: 3 µm (X's trim at 200 mm, exactly) is written,
    below it the forward or the reverse trim (with 2 µm of backlash: −4 µm) is refused, naming
    the axis, the table, the trim and where."""
    inp = hand_map()
    plan_linuxcnc(inp, tables="lines", max_trim=0.004)
    plan = plan_linuxcnc(hand_map(values={"X": EXX, "Y": [0.0] * 4, "Z": [0.0] * 3}),
                         tables="lines", max_trim=0.003)
    assert rows(plan["tables"]["X"])[2] == (200.0, -0.003, -0.003)
    cases = [({"max_trim": 0.0025}, "axis X: forward trim -0.003 mm at 200 mm exceeds 0.0025 mm "
                                     "(units? a bad fit?)"),
             ({"max_trim": 0.0035, "backlash": {"X": 0.002, "Y": 0.0, "Z": 0.0}},
              "axis X: reverse trim -0.004 mm at 200 mm exceeds 0.0035 mm (units? a bad fit?)"),
             ({"max_trim": 0.0039, "backlash": 0.0},
              "axis Y: forward trim -0.004 mm at 300 mm exceeds 0.0039 mm (units? a bad fit?)")]
    for kwargs, message in cases:
        with pytest.raises(ExportError) as info:
            plan_linuxcnc(inp, tables=tables, **kwargs)
        assert str(info.value) == message


def test_refusals_of_the_comp_file_numbers() -> None:
    """The map's squareness not finite; a component that does not cover the table; a table
    axis in neither chain; two nominals that six decimals cannot tell apart (what the motion
    module would refuse: 'compensation values must increase'): each refused, naming it."""
    cases = [
        (dataclasses.replace(hand_map(), squareness={"EC0Y": 0.0, "EB0Z": float("nan")}), {},
         "squareness EB0Z is not finite (nan)"),
        (dataclasses.replace(hand_map(), squareness={"EA0Z": float("inf")}), {},
         "squareness EA0Z is not finite (inf)"),
        (dataclasses.replace(hand_map(), travel={**TRAVEL, "X": (0.0, 500.0)}),
         {"tables": "lsq", "reverse": {"X": [0.0] * 6}},
         "EXX: sampled over 0 … 400 mm, the table needs 0 … 500 mm"),
        (dataclasses.replace(hand_map(), tool_chain=("X", "Z")), {"tables": "lsq"},
         "axis Y is in neither the tool chain ('X', 'Z') nor the work chain ()"),
        (hand_map(), {"reverse": {"Y": [0.0, 0.0, float("nan"), 0.0]}},
         "reverse.Y: value nan at 200 mm is not finite"),
        (dataclasses.replace(hand_map(), components=hand_map().components.assign(
            value=lambda c: c["value"].where(
                (c["component"] != "EYY") | (c["position"] != 100.0), -np.inf))), {},
         "EYY: value -inf at 100 mm is not finite"),
    ]
    for inp, kwargs, message in cases:
        with pytest.raises(ExportError) as info:
            plan_linuxcnc(inp, **kwargs)
        assert str(info.value) == message
    fine = dataclasses.replace(hand_map(), travel={**TRAVEL, "Z": (-2e-6, 0.0)},
                               pitch={**PITCH, "Z": 4e-7})
    with pytest.raises(ExportError) as info:  # −0.0000020, −0.0000016: both −0.000002
        plan_linuxcnc(fine, tables="lines")
    assert str(info.value) == ("axis Z: nominal -0.000002 does not increase (pitch too fine "
                               "for 6 decimals)")


def bench(travel: dict, samples: dict, pitch=None) -> CompensationInput:
    """A map whose volumetric error is zero (so the least-squares tables are 0) and whose
    positioning components are ``samples`` {axis: (positions, values)}: only the reverse
    table reads the components, rev_err = fitted table + (reverse − EKK)."""
    rows = [(a, q, f"E{a}{a}", v, 0.0) for a, (qs, vs) in samples.items()
            for q, v in zip(qs, vs, strict=True)]
    comps = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])
    return CompensationInput("bench", dict(travel), dict(pitch or PITCH), ("X", "Y", "Z"), (),
                             comps, {}, lambda p, t: np.zeros_like(p))


def test_a_component_of_one_or_two_samples_gives_the_reverse_table() -> None:
    """Y 0..100 mm (two nodes, EYY sampled at both: 1, 3 µm), Z one node at −100 mm (EZZ one
    sample there: 2 µm); reverse errors 4 µm on Y and 5 µm on Z: the reverse trims are
    −(0 + rev − EKK) = −3, −1 µm and −3 µm (tool chain, sign +1). One sample cannot cover a
    Z table of three nodes."""
    x = (NODES["X"], [0.0] * 5)
    inp = bench({**TRAVEL, "Y": (0.0, 100.0), "Z": (-100.0, -100.0)},
                {"X": x, "Y": ([0.0, 100.0], [0.001, 0.003]), "Z": ([-100.0], [0.002])})
    plan = plan_linuxcnc(inp, reverse={"Y": [0.004, 0.004], "Z": [0.005]})
    np.testing.assert_allclose(plan["trims"]["Y"][2], [-0.003, -0.001], rtol=0, atol=1e-15)
    np.testing.assert_allclose(plan["trims"]["Z"][2], [-0.003], rtol=0, atol=1e-15)
    np.testing.assert_allclose(plan["trims"]["Y"][1], [0.0, 0.0], rtol=0, atol=1e-15)
    wide = bench(TRAVEL, {"X": x, "Y": (NODES["Y"], [0.0] * 4), "Z": ([-100.0], [0.002])})
    with pytest.raises(ExportError) as info:
        plan_linuxcnc(wide)
    assert str(info.value) == "EZZ: one sample at -100 mm cannot cover -200 … 0 mm"


def test_the_scale_in_the_matrix_on_axes_of_two_nodes_and_of_one() -> None:
    """``scale="matrix"`` with the lines tables: Y 0..100 mm has two nodes (EYY 1, 3 µm): its
    slope is the line through them, 2e-5, C_yy = 1/(1 + 2e-5), and the table keeps
    −(e − slope·q) = −1 µm at both; Z has one node (EZZ 2 µm at −100 mm): no slope, C_zz = 1,
    the table −2 µm; X (EXX 0) slope 0."""
    x = (NODES["X"], [0.0] * 5)
    inp = bench({**TRAVEL, "Y": (0.0, 100.0), "Z": (-100.0, -100.0)},
                {"X": x, "Y": ([0.0, 100.0], [0.001, 0.003]), "Z": ([-100.0], [0.002])})
    plan = plan_linuxcnc(inp, tables="lines", kinematics="volmapkins", scale="matrix")
    assert plan["scale"]["X"] == 0.0 and plan["scale"]["Z"] == 0.0
    assert plan["scale"]["Y"] == pytest.approx(2e-5, rel=1e-9)
    np.testing.assert_allclose(plan["matrix"], np.diag([1.0, 1 / (1 + 2e-5), 1.0]), rtol=0,
                               atol=1e-15)
    np.testing.assert_allclose(plan["trims"]["Y"][1], [-0.001, -0.001], rtol=0, atol=1e-15)
    np.testing.assert_allclose(plan["trims"]["Z"][1:], [[-0.002], [-0.002]], rtol=0,
                               atol=1e-15)


def test_a_component_must_cover_the_table_to_1e_9_relative() -> None:
    """The table's nodes must lie within the component's samples, with a slack of 1e-9 of the
    largest |position| (at least 1e-9 mm) for rounding: EXX ending 3e-7 mm short of 400 mm
    (slack 4e-7) is accepted, 5e-7 short refused, and one starting at 50 mm refused; on a
    0.5 mm travel the slack is 1e-9 mm: 0.8e-9 short accepted, 1.5e-9 short refused, exactly
    1e-9 short at both ends accepted."""
    rest = {"Y": (NODES["Y"], [0.0] * 4), "Z": (NODES["Z"], [0.0] * 3)}
    for last, ok in ((400.0 - 3e-7, True), (400.0 - 5e-7, False)):
        inp = bench(TRAVEL, {"X": ([0.0, 200.0, last], [0.0, 0.0, 0.0]), **rest})
        if ok:
            plan_linuxcnc(inp)
            continue
        with pytest.raises(ExportError) as info:
            plan_linuxcnc(inp)
        assert str(info.value) == "EXX: sampled over 0 … 400 mm, the table needs 0 … 400 mm"
    with pytest.raises(ExportError) as info:
        plan_linuxcnc(bench(TRAVEL, {"X": ([50.0, 400.0], [0.0, 0.0]), **rest}))
    assert str(info.value) == "EXX: sampled over 50 … 400 mm, the table needs 0 … 400 mm"
    tiny = {**TRAVEL, "X": (0.0, 0.5)}
    for last, ok in ((0.5 - 0.8e-9, True), (0.5 - 1.5e-9, False)):
        inp = bench(tiny, {"X": ([0.0, last], [0.0, 0.0]), **rest}, {**PITCH, "X": 0.25})
        if ok:
            plan_linuxcnc(inp, tables="lines")
            continue
        with pytest.raises(ExportError) as info:
            plan_linuxcnc(inp, tables="lines")
        assert str(info.value) == "EXX: sampled over 0 … 0.5 mm, the table needs 0 … 0.5 mm"
    # exactly the slack short at both ends (1e-9 − 1e-9 and 0.499999999 + 1e-9 are exact)
    inp = bench(tiny, {"X": ([1e-9, 0.5 - 1e-9], [0.0, 0.0]), **rest}, {**PITCH, "X": 0.25})
    assert plan_linuxcnc(inp, tables="lines")["trims"]["X"][0].tolist() == [0.0, 0.25, 0.5]


# ------------------------------------------------------------------ squareness and the matrix


def test_trivkins_writes_no_matrix_and_says_what_squareness_leaves() -> None:
    """trivkins: no HAL file, squareness not compensated and not limited by max_trim (there is
    no matrix to move a corner); the notes in order: what each term leaves over the travel by
    hand (EC0Y·300 mm = 6 µm in x, EB0Z·200 mm = 2 µm in x, EA0Z·200 mm = 4 µm in y), the
    backlash, the fit's line and the node lines; the INI holds each of them as a comment, in
    ASCII, and the [JOINT_n] sections of the mapping given, and no [KINS]."""
    inp = hand_map(square=SQUARE)
    plan = plan_linuxcnc(inp, tables="lines", max_trim=0.005, joints={"X": 2, "Y": 0, "Z": 1})
    assert plan["hal"] is None
    assert plan["notes"][:6] == [
        "squareness is NOT compensated with trivkins (per-joint tables cannot hold an error of "
        "one axis that grows with another axis's position):",
        "  EC0Y = +20.00 µrad leaves an x error that changes by 6.00 µm over the Y travel",
        "  EB0Z = +10.00 µrad leaves an x error that changes by 2.00 µm over the Z travel",
        "  EA0Z = +20.00 µrad leaves a y error that changes by 4.00 µm over the Z travel",
        "  together up to 8.00 µm in x and 4.00 µm in y across the working volume (corner to "
        "corner);",
        "  to compensate it: --kinematics volmapkins (LinuxCNC 2.9 and later, a module built "
        "with halcompile) or matrixkins (2.10 and later)."]
    assert plan["notes"][6] == NOT_STATED
    assert plan["notes"][7] == plan["fit"].summary()
    assert plan["notes"][7].startswith("lines positioning tables over X 0..400, Y 0..300, "
                                       "Z -200..0 mm (tool offset 0, 0, 0 mm): ")
    assert plan["notes"][8:] == ["axis X nodes: measured 0..400 mm",
                                 "axis Y nodes: measured 0..300 mm",
                                 "axis Z nodes: measured -200..0 mm"]
    assert plan["warnings"] == []
    ini = plan["ini"].splitlines()
    assert "[KINS]" not in ini and not any(line.startswith("HALFILE") for line in ini)
    comments = [line for line in ini if line.startswith("# ")]
    for note in plan["notes"]:
        assert "# " + note.replace("µ", "u") in comments
    plan["ini"].encode("ascii")
    for joint, axis in ((2, "X"), (0, "Y"), (1, "Z")):
        at = ini.index(f"[JOINT_{joint}]")
        assert ini[at + 1].startswith(f"# axis {axis}; keep your BACKLASH = line: ignored with "
                                      "this COMP_FILE, backlash not stated: none carried")
        assert ini[at + 2] == f"COMP_FILE = {axis.lower()}-comp.txt"
    # 1 mrad of EC0Y alone: written (trivkins has no matrix), 300 µm left in x
    big = plan_linuxcnc(hand_map(square={"EC0Y": 1e-3}), tables="lines", max_trim=0.005)
    assert big["notes"][1:5] == [  # the terms the map lacks are 0
        "  EC0Y = +1000.00 µrad leaves an x error that changes by 300.00 µm over the Y travel",
        "  EB0Z = +0.00 µrad leaves an x error that changes by 0.00 µm over the Z travel",
        "  EA0Z = +0.00 µrad leaves a y error that changes by 0.00 µm over the Z travel",
        "  together up to 300.00 µm in x and 0.00 µm in y across the working volume (corner "
        "to corner);"]


@pytest.mark.parametrize("kinematics", ["matrixkins", "volmapkins"])
def test_the_matrix_carries_squareness_as_written_by_hand(kinematics: str) -> None:
    """joint = C·p with C = (I + S)⁻¹, S from DESIGN.md (x error = −EC0Y·y + EB0Z·z, y error =
    −EA0Z·z): for the unit upper-triangular I + S, C = I − S + S², i.e. C_xy = EC0Y, C_yz =
    EA0Z, C_xz = −EB0Z + EC0Y·EA0Z = −9.9996e-6; the HAL lines to 12 decimals. The tables fit
    the error without squareness (−EKK). The notes: compensated, the version, the backlash,
    how far joint = C·p reaches beyond the travel at its corners (x: max |C_xy y + C_xz z| =
    2e-5·300 + 9.9996e-6·200 mm = 8.0 µm; y: EA0Z·200 mm = 4.0 µm; z: 0), the fit, the nodes;
    the INI loads the kinematics and the HAL file."""
    plan = plan_linuxcnc(hand_map(square=SQUARE), kinematics=kinematics, tables="lsq",
                         backlash=0)
    c = np.array([[1.0, 2e-5, -1e-5 + 2e-5 * 2e-5], [0.0, 1.0, 2e-5], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(plan["matrix"], c, rtol=0, atol=1e-17)
    s = np.array([[0.0, -2e-5, 1e-5], [0.0, 0.0, -2e-5], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose((np.eye(3) + s) @ plan["matrix"], np.eye(3), rtol=0, atol=1e-17)
    setp = [line for line in plan["hal"].splitlines() if not line.startswith("#")]
    assert setp == [f"setp {kinematics}.C_{n} {v}" for n, v in (
        ("xx", "1.000000000000"), ("xy", "0.000020000000"), ("xz", "-0.000009999600"),
        ("yx", "0.000000000000"), ("yy", "1.000000000000"), ("yz", "0.000020000000"),
        ("zx", "0.000000000000"), ("zy", "0.000000000000"), ("zz", "1.000000000000"))]
    assert "# Scale: in the COMP_FILE tables (diagonal stays 1)." in plan["hal"].splitlines()
    assert plan["hal"].startswith(f"# volmap: {kinematics} calibration matrix for hand map, ")
    for a, e in (("X", EXX), ("Y", EYY), ("Z", EZZ)):
        np.testing.assert_allclose(plan["trims"][a][1], -np.array(e), rtol=0, atol=1e-15)
    version = {"matrixkins": "LinuxCNC 2.10 and later only: 2.9 has no matrixkins and does not "
                             "start with it.",
               "volmapkins": "LinuxCNC 2.9 and later; build and install the module once: sudo "
                             "halcompile --install volmapkins.comp (linuxcnc-uspace-dev)."}
    assert plan["notes"][:4] == [
        f"squareness compensated by {kinematics} (EC0Y = +20.00 µrad, EB0Z = +10.00 µrad, "
        "EA0Z = +20.00 µrad)", version[kinematics],
        "[JOINT_n] BACKLASH: LinuxCNC ignores it while a COMP_FILE is loaded (src/emc/motion/"
        "control.c, compute_screw_comp); these tables replace it: backlash stated 0 for every "
        "joint, the tables carry none (reverse = forward; the map records no approach "
        "direction)",
        "joint = C*p reaches beyond the axis travel at its corners by up to X 8.0 µm, Y 4.0 µm, "
        "Z 0.0 µm: the [JOINT_n] MIN_LIMIT/MAX_LIMIT need that room beyond the [AXIS_] limits"]
    assert plan["notes"][4] == plan["fit"].summary()
    assert plan["notes"][5:] == ["axis X nodes: measured 0..400 mm",
                                 "axis Y nodes: measured 0..300 mm",
                                 "axis Z nodes: measured -200..0 mm"]
    ini = plan["ini"].splitlines()
    at = ini.index("[KINS]")
    assert ini[at:at + 7] == [
        "[KINS]", f"# {kinematics} (3-axis XYZ only) carries squareness; keep your JOINTS = "
        "line.", f"KINEMATICS = {kinematics}", "", "[HAL]",
        "# after the main HAL file (the one that loads [KINS]KINEMATICS)",
        f"HALFILE = {kinematics}.hal"]
    for note in plan["notes"]:
        assert "# " + note.replace("µ", "u") in ini
    # the corner limit is max_trim: 8.0 µm refused at 7.9 µm
    with pytest.raises(ExportError) as info:
        plan_linuxcnc(hand_map(square=SQUARE), kinematics=kinematics, max_trim=0.0079)
    assert str(info.value) == ("matrixkins matrix moves a corner of the travel by 0.00799992 "
                               "mm, beyond 0.0079 mm (units? a bad fit?)")


def test_the_scale_in_the_matrix_is_the_least_squares_slope_by_hand() -> None:
    """``scale="matrix"``: the slope of each table's error over its nodes, Σ(q − q̄)e / Σ(q −
    q̄)², by hand: X −0.5/1e5 = −5e-6, Y 0.675/5e4 = 1.35e-5, Z −0.3/2e4 = −1.5e-5; C =
    (I + S + D)⁻¹ (so (I + S + D)·C = I), the tables keep −(e − slope·q) (X: 0, −2.5, −4,
    −2.5, 0 µm); the HAL states the slopes, the INI that the matrix carries the scale."""
    plan = plan_linuxcnc(hand_map(square=SQUARE), kinematics="volmapkins", scale="matrix",
                         tables="lines")
    slope = {"X": -5e-6, "Y": 1.35e-5, "Z": -1.5e-5}
    assert plan["scale"] == pytest.approx(slope, rel=1e-9)
    m = np.array([[1 - 5e-6, -2e-5, 1e-5], [0.0, 1 + 1.35e-5, -2e-5], [0.0, 0.0, 1 - 1.5e-5]])
    np.testing.assert_allclose(m @ plan["matrix"], np.eye(3), rtol=0, atol=1e-15)
    assert plan["matrix"][0, 0] == pytest.approx(1 / (1 - 5e-6), rel=1e-12)
    expected = {"X": [0.0, -0.0025, -0.004, -0.0025, 0.0], "Y": [0.0, 0.00235, 0.0022, 0.00005],
                "Z": [0.0, 0.0005, 0.0]}
    for a in "XYZ":
        np.testing.assert_allclose(plan["trims"][a][1], expected[a], rtol=0, atol=1e-12)
        np.testing.assert_allclose(plan["trims"][a][2], expected[a], rtol=0, atol=1e-12)
    hal = plan["hal"].splitlines()
    assert ("# D scale (least-squares slope of the positioning error, in the matrix, not in the "
            "COMP_FILEs): X -5e-06, Y 1.35e-05, Z -1.5e-05") in hal
    values = {line.split()[1]: float(line.split()[2]) for line in hal if line.startswith("setp")}
    assert values["volmapkins.C_zz"] == pytest.approx(1 / (1 - 1.5e-5), rel=0, abs=1e-12)
    assert ("# volmapkins (3-axis XYZ only) carries squareness and scale; keep your JOINTS = "
            "line.") in plan["ini"].splitlines()


# ------------------------------------------------------------------ volume, warnings, the INI


def test_beyond_the_measured_range_hold_or_the_models_extrapolation() -> None:
    """Measured X 0..300 mm of the 0..400 travel: the least-squares table holds the value at
    300 mm (−1 µm) at the node 400 by default, and fits −EXX(400) = +2 µm there with
    ``extrapolation="model"``; the node lines say which."""
    inp = hand_map(measured_range={"X": (0.0, 300.0)})
    for extrapolation, last in (("hold", -0.001), ("model", 0.002)):
        plan = plan_linuxcnc(inp, extrapolation=extrapolation)
        np.testing.assert_allclose(plan["trims"]["X"][1], [0.0, -0.002, -0.003, -0.001, last],
                                   rtol=0, atol=1e-15)
    assert plan["notes"][-3].startswith("axis X nodes: measured 0..300; extrapolated 400 mm")


def test_a_fit_volume_holds_the_nodes_beyond_it() -> None:
    """volume X 100..300 mm: the least-squares table fits the nodes 100..300 (exactly: −EXX),
    the nodes 0 and 400 hold the value at the volume's edge (−2 and −1 µm); the INI's node
    lines say so."""
    plan = plan_linuxcnc(hand_map(), volume={"X": (100.0, 300.0)})
    np.testing.assert_allclose(plan["trims"]["X"][1], [-0.002, -0.002, -0.003, -0.001, -0.001],
                               rtol=0, atol=1e-15)
    assert plan["fit"].volume == {"X": (100.0, 300.0), "Y": (0.0, 300.0), "Z": (-200.0, 0.0)}
    assert plan["notes"][-3:] == [
        "axis X nodes: measured 100..300; held 0, 400 mm (held: the table's value at that "
        "range's edge)", "axis Y nodes: measured 0..300 mm", "axis Z nodes: measured -200..0 mm"]
    assert ("# axis X nodes: measured 100..300; held 0, 400 mm (held: the table's value at "
            "that range's edge)") in plan["ini"].splitlines()


@pytest.mark.parametrize("tables", ["lsq", "lines"])
def test_the_warnings_name_the_trim_at_home_and_a_reference_outside_the_measured_range(
        tables: str) -> None:
    """Measured X 100..400 mm, reference X 0 (outside it) and home X 150 mm: the trim there
    (−2.5 µm; with 2 µm of backlash on X, −1.5 µm forward, −3.5 µm reverse) is above 1 µm, so a
    warning names the home, the trims and, for least-squares tables, the lines tables as the
    way out; a second one that the reference lies outside the measured range (--format
    linuxcnc). Both are in the INI as comments."""
    inp = hand_map(measured_range={"X": (100.0, 400.0)}, reference={"X": 0.0, "Y": 0.0,
                                                                     "Z": 0.0})
    plan = plan_linuxcnc(inp, tables=tables, home={"X": 150.0},
                         backlash={"X": 0.002, "Y": 0.0, "Z": 0.0})
    assert plan["home_trims"]["X"] == pytest.approx((-0.0015, -0.0035), rel=0, abs=1e-15)
    assert [w.text[:9] for w in plan["warnings"]] == ["warning: "] * 2
    home, ref = (w.text for w in plan["warnings"])
    assert home.startswith(
        "warning: the tables' trim at the home position (X 150, Y 0, Z 0 mm) is X -1.50 µm "
        "(reverse -3.50 µm), Y +0.00 µm, Z +0.00 µm, above 1 µm: LinuxCNC applies no trim ")
    hint = ("or export --tables lines --extrapolation model (the component values, zero at the "
            "map's reference position X 0, Y 0, Z 0 mm)" if tables == "lsq" else
            "or give the home position (--set home=X=...,Y=...,Z=...) if it differs")
    assert home.endswith("move each joint once (away and back) before measuring or cutting, "
                         + hint)
    assert ref == (
        "warning: the map is zero at its reference position X = 0 mm (measured 100..400 mm), "
        "outside the measured range: the map extrapolates there, so the --format linuxcnc "
        "tables are relative to an extrapolated zero on X; measure a range that includes the "
        "reference position, or put the machine file's [kinematics] reference inside the "
        "measured range and map again")
    comments = plan["ini"].splitlines()
    for w in plan["warnings"]:
        assert "# " + w.text.replace("µ", "u") in comments
    # the limit: 3.5 µm at home is within 3.6 µm, nothing but the reference warning
    quiet = plan_linuxcnc(inp, tables=tables, home={"X": 150.0}, home_trim_limit=0.0036,
                          backlash={"X": 0.002, "Y": 0.0, "Z": 0.0})
    assert [w.text for w in quiet["warnings"]] == [ref]


# ------------------------------------------------------------------ the files


class Clock:
    """``datetime`` for reports/export/linuxcnc.py with the clock stopped at 2026-12-22
    10:00:05 UTC, in a local zone one hour ahead of UTC (so a header written in local time, or
    a clock that moves between the plan and the files, shows)."""

    when = datetime(2026, 12, 22, 10, 0, 5, tzinfo=UTC)

    @classmethod
    def now(cls, tz=None):
        return cls.when.astimezone(tz) if tz is not None else datetime(2026, 12, 22, 11, 0, 5)


#: The stamp of the headers for hand_map with NOTES, at Clock's time.
STAMP = ("hand map, written by volmap 2026-12-22 10:00:05 UTC; written with "
         "--allow-undetermined; an increment; at 20 C")
NOTES = {"override": "written with --allow-undetermined", "compensation": "an increment",
         "thermal": "at 20 C"}


@pytest.mark.parametrize("kinematics", ["trivkins", "volmapkins", "matrixkins"])
def test_write_linuxcnc_writes_the_plan_as_files(tmp_path: Path, kinematics: str,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """The files LinuxCNC loads, named as the INI snippet says (x-comp.txt …, the HAL file
    after the kinematics, volmapkins' source), each the plan's text byte for byte (ASCII
    COMP_FILEs, LF line ends), in a folder created on the way; the headers name the machine,
    the time in UTC and the map's override and state notes."""
    monkeypatch.setattr("reports.export.linuxcnc.datetime", Clock)
    inp = dataclasses.replace(hand_map(square=SQUARE), notes=NOTES)
    out = tmp_path / "a" / "b"
    written = plan_linuxcnc(inp, kinematics=kinematics, backlash=0.001)
    files = write_linuxcnc(inp, out, kinematics=kinematics, backlash=0.001)
    names = ["x-comp.txt", "y-comp.txt", "z-comp.txt", "ini-snippet.ini"] + {
        "trivkins": [], "matrixkins": ["matrixkins.hal"],
        "volmapkins": ["volmapkins.hal", "volmapkins.comp"]}[kinematics]
    assert files == [out / n for n in names]
    assert sorted(p.name for p in out.iterdir()) == sorted(names)
    for a in "XYZ":
        assert (out / f"{a.lower()}-comp.txt").read_bytes() == written["tables"][a].encode(
            "ascii")
    ini = (out / "ini-snippet.ini").read_bytes()
    assert ini == written["ini"].encode("utf-8") and b"\r" not in ini
    assert ini.decode().splitlines()[0] == "# volmap: LinuxCNC compensation for " + STAMP
    if kinematics != "trivkins":
        hal = (out / f"{kinematics}.hal").read_bytes()
        assert hal == written["hal"].encode("utf-8") and b"\r" not in hal
        assert hal.decode().splitlines()[0] == (f"# volmap: {kinematics} calibration matrix "
                                                "for " + STAMP)
    if kinematics == "volmapkins":
        from reports.export.linuxcnc_kins import VOLMAPKINS_COMP

        assert (out / "volmapkins.comp").read_bytes() == VOLMAPKINS_COMP.encode("ascii")


#: Each option of write_linuxcnc with a value that changes what is written (against the
#: defaults on hand_map(square=SQUARE) with 1 µm of backlash), with the kinematics it needs.
OPTIONS = {
    "joints": {"joints": {"X": 2, "Y": 0, "Z": 1}},
    "scale": {"kinematics": "volmapkins", "scale": "matrix"},
    "reverse": {"reverse": {"Y": [0.0, -0.001, 0.0015, 0.004]}},
    "tables": {"tables": "lines"},
    "extrapolation": {"extrapolation": "model"},
    "volume": {"volume": {"X": (100.0, 300.0)}},
    "home": {"home": {"X": 150.0}},
    "home_trim_limit": {"home": {"X": 150.0}, "home_trim_limit": 0.003},
}


@pytest.mark.parametrize("option", sorted(OPTIONS))
def test_write_linuxcnc_passes_each_option_on_to_the_plan(
        tmp_path: Path, option: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every file written with an option is the plan's with that option, and differs from the
    plan without it (the option reaches the files): joints renumber the [JOINT_n] sections, the
    matrix scale moves the slope into the HAL file, a reverse error changes Y's reverse
    column, the lines tables and the model's extrapolation change the fit's note, a fit volume
    holds X's end nodes, home X 150 mm adds the trim-at-home warning (−2.5 ∓ 0.5 µm, above
    1 µm) and a limit of 3 µm takes it away again."""
    monkeypatch.setattr("reports.export.linuxcnc.datetime", Clock)
    inp = hand_map(square=SQUARE, measured_range={"X": (0.0, 300.0)})
    kwargs = {"backlash": 0.001, **OPTIONS[option]}
    files = write_linuxcnc(inp, tmp_path, **kwargs)
    plan = plan_linuxcnc(inp, **kwargs)
    base = {**kwargs, **{k: v for k, v in OPTIONS["home"].items() if option == "home_trim_limit"}}
    base.pop(option)
    if option == "scale":
        base["kinematics"] = "volmapkins"
    without = plan_linuxcnc(inp, **base)

    def texts(p: dict) -> dict[str, str]:
        out = {comp_file_name: p["tables"][a] for a, comp_file_name in
               (("X", "x-comp.txt"), ("Y", "y-comp.txt"), ("Z", "z-comp.txt"))}
        out["ini-snippet.ini"] = p["ini"]
        if p["hal"] is not None:
            out[f"{kwargs.get('kinematics', 'trivkins')}.hal"] = p["hal"]
        return out

    on_disk = {p.name: p.read_text(encoding="utf-8") for p in files if p.suffix != ".comp"}
    assert on_disk == texts(plan)
    assert texts(plan) != texts(without)


def test_a_refused_write_leaves_the_folder_as_it_was(tmp_path: Path) -> None:
    """Nothing is written unless every check passes: a trim beyond max_trim (X's 3 µm at
    200 mm against 2.5 µm) creates no folder and leaves an existing one's files as they were;
    an existing folder is written into (the command's --force decides about old files)."""
    inp = hand_map()
    missing = tmp_path / "new"
    with pytest.raises(ExportError, match=r"^axis X: forward trim -0\.003 mm at 200 mm exceeds "
                                          r"0\.0025 mm"):
        write_linuxcnc(inp, missing, max_trim=0.0025, backlash=0.0)
    assert not missing.exists()
    old = tmp_path / "old"
    old.mkdir()
    (old / "x-comp.txt").write_text("0.0 0.1 0.1\n", encoding="ascii")
    with pytest.raises(ExportError):
        write_linuxcnc(inp, old, max_trim=0.0025, backlash=0.0)
    assert [p.name for p in old.iterdir()] == ["x-comp.txt"]
    assert (old / "x-comp.txt").read_text(encoding="ascii") == "0.0 0.1 0.1\n"
    files = write_linuxcnc(inp, old, max_trim=0.005, backlash=0.0)
    assert (old / "x-comp.txt").read_text(encoding="ascii") == plan_linuxcnc(
        inp, backlash=0.0)["tables"]["X"]
    assert len(files) == 4


def test_refusals_of_the_options_and_of_too_many_points() -> None:
    """Every option's refusal as written out here; home_trim_limit 0 is a limit (a trim of
    0.5 µm at home warns, not with a limit of 0.5 µm); LinuxCNC takes at most
    EMCMOT_COMP_SIZE = 256 entries per joint: X 0..400 mm at 400/256 mm is 257 points, refused
    with the coarsest pitch that fits (400/255 = 1.56863 mm), which gives 256 lines; so is Z
    −200..0 mm at 200/256 mm (the pitch from the travel's length, not its ends)."""
    inp = hand_map()
    cases = [
        ({"scale": "both"}, "scale must be 'table' or 'matrix', not 'both'"),
        ({"kinematics": "trivkins2"},
         "kinematics must be one of trivkins, volmapkins, matrixkins, not 'trivkins2'"),
        ({"scale": "matrix"}, "scale='matrix' needs kinematics='volmapkins' or 'matrixkins' "
                              "(trivkins has no matrix)"),
        ({"max_trim": 0.0}, "max_trim must be a positive number of mm, not 0.0"),
        ({"max_trim": -0.01}, "max_trim must be a positive number of mm, not -0.01"),
        ({"max_trim": float("inf")}, "max_trim must be a positive number of mm, not inf"),
        ({"max_trim": float("nan")}, "max_trim must be a positive number of mm, not nan"),
        ({"home_trim_limit": -1e-9}, "home_trim_limit must be a number of mm >= 0, not -1e-09"),
        ({"home_trim_limit": float("inf")},
         "home_trim_limit must be a number of mm >= 0, not inf"),
        ({"reverse": {"X": [0.0] * 5, "x": [0.0] * 5}}, "reverse: unknown axis 'x' (X, Y, Z)"),
        ({"kinematics": "matrixkins", "joints": {"X": 1, "Y": 0, "Z": 2}},
         "matrixkins maps joints 0, 1, 2 to X, Y, Z; another joint mapping needs "
         "kinematics='trivkins' (squareness then not compensated)"),
        ({"reverse": {"Z": [0.0, 0.0]}},
         "reverse.Z: needs 3 values (one per table position), got 2"),
        ({"reverse": {"Z": [[0.0, 0.0, 0.0]]}},
         "reverse.Z: needs 3 values (one per table position), got 3"),
        ({"reverse": {"Z": [0.0, None, 0.0]}},  # a JSON null
         "reverse.Z: value nan at -100 mm is not finite"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ExportError) as info:
            plan_linuxcnc(inp, **kwargs)
        assert str(info.value) == message
    for limit, warned in ((0.0, 1), (0.0005, 0)):  # home X 25 mm: trim -0.5 µm
        plan = plan_linuxcnc(inp, home_trim_limit=limit, tables="lines", home={"X": 25.0})
        assert len(plan["warnings"]) == warned
    fine = dataclasses.replace(inp, pitch={**PITCH, "X": 400 / 256})
    with pytest.raises(ExportError) as info:
        plan_linuxcnc(fine, tables="lines")
    assert str(info.value) == (
        "axis X: 257 compensation points (pitch 1.5625 mm over 0 … 400 mm); LinuxCNC accepts "
        "at most 256 per joint (EMCMOT_COMP_SIZE): use a pitch of at least 1.56863 mm")
    most = plan_linuxcnc(dataclasses.replace(inp, pitch={**PITCH, "X": 400 / 255}),
                         tables="lines")
    assert most["tables"]["X"].count("\n") == 256
    # an axis not starting at 0: Z −200..0 mm at 200/256 mm, at least 200/255 = 0.784314 mm
    fine = dataclasses.replace(inp, pitch={**PITCH, "Z": 200 / 256})
    with pytest.raises(ExportError) as info:
        plan_linuxcnc(fine, tables="lines")
    assert str(info.value) == (
        "axis Z: 257 compensation points (pitch 0.78125 mm over -200 … 0 mm); LinuxCNC accepts "
        "at most 256 per joint (EMCMOT_COMP_SIZE): use a pitch of at least 0.784314 mm")


#: The INI snippet's first lines, every kinematics (after the stamp).
INI_HEAD = [
    "# Merge into the machine's INI file. Machine units must be mm ([TRAJ]LINEAR_UNITS = mm).",
    "# COMP_FILE_TYPE = 1: each line of a COMP_FILE is 'nominal forward_trim reverse_trim';",
    "# the trim is the CORRECTION (-error) added to the joint's commanded position.",
    "# Tool (reflector) offset of the map: 10, -20, 150 mm.",
    "# COMP_FILE paths are opened relative to the directory LinuxCNC runs in (the INI's own",
    "# directory when started by the linuxcnc script): keep the files next to the INI file.",
    ""]
BACKLASH_HEAD = ("# [JOINT_n] BACKLASH: LinuxCNC ignores it while a COMP_FILE is loaded (src/emc/"
                 "motion/control.c, compute_screw_comp); these tables replace it")


def joint_section(joint: int, axis: str, b: str) -> list[str]:
    """A [JOINT_n] section as LinuxCNC's inijoint.cc reads it: COMP_FILE, COMP_FILE_TYPE 1."""
    return [f"[JOINT_{joint}]", f"# axis {axis}; keep your BACKLASH = line: ignored with this "
            f"COMP_FILE, this table carries backlash {b} mm (+-b/2)",
            f"COMP_FILE = {axis.lower()}-comp.txt", "COMP_FILE_TYPE = 1", ""]


def test_the_ini_snippet_line_by_line(monkeypatch: pytest.MonkeyPatch) -> None:
    """The whole INI snippet written out, for trivkins on joints X→2, Y→0, Z→1 with backlash
    4, 0, 10 µm, and for volmapkins with the scale in the matrix: the header (the map's tool
    offset 10, −20, 150 mm), the notes as ASCII comments (µ → u), the warning that X and Z
    have trims at home (±b/2: +2/−2 and +5/−5 µm), [KINS]/[HAL] only for the matrix, one
    [JOINT_n] per axis in X, Y, Z order; nothing else (only the fit's summary line, held by
    tests/test_tables_fit.py, is taken from the plan)."""
    monkeypatch.setattr("reports.export.linuxcnc.datetime", Clock)
    inp = dataclasses.replace(hand_map(square=SQUARE), tool_offset=(10.0, -20.0, 150.0))
    stamp = ("# volmap: LinuxCNC compensation for hand map, written by volmap 2026-12-22 "
             "10:00:05 UTC")
    plan = plan_linuxcnc(inp, tables="lines", joints={"X": 2, "Y": 0, "Z": 1}, max_trim=0.01,
                         backlash={"X": 0.004, "Y": 0.0, "Z": 0.01})
    assert plan["ini"].split("\n") == [
        stamp, *INI_HEAD,
        "# Kinematics: keep your [KINS] section (trivkins, LinuxCNC 2.9 and later). The",
        "# tables hold the whole positioning correction, the scale included.",
        "# squareness is NOT compensated with trivkins (per-joint tables cannot hold an error of "
        "one axis that grows with another axis's position):",
        "#   EC0Y = +20.00 urad leaves an x error that changes by 6.00 um over the Y travel",
        "#   EB0Z = +10.00 urad leaves an x error that changes by 2.00 um over the Z travel",
        "#   EA0Z = +20.00 urad leaves a y error that changes by 4.00 um over the Z travel",
        "#   together up to 8.00 um in x and 4.00 um in y across the working volume (corner to "
        "corner);",
        "#   to compensate it: --kinematics volmapkins (LinuxCNC 2.9 and later, a module built "
        "with halcompile) or matrixkins (2.10 and later).",
        BACKLASH_HEAD + " and carry the backlash stated, forward = trim + b/2, reverse = trim "
        "- b/2 (LinuxCNC's own rule): X b = 0.004 mm, Y b = 0 mm, Z b = 0.01 mm; the map "
        "records no approach direction, so the reversal is that b alone",
        "# " + plan["fit"].summary().replace("µ", "u"),
        "# axis X nodes: measured 0..400 mm", "# axis Y nodes: measured 0..300 mm",
        "# axis Z nodes: measured -200..0 mm",
        "# warning: the tables' trim at the home position (X 0, Y 0, Z 0 mm) is X +2.00 um "
        "(reverse -2.00 um), Y +0.00 um, Z +5.00 um (reverse -5.00 um), above 1 um: LinuxCNC "
        "applies no trim until a joint first moves, so a joint homed without a move is "
        "uncompensated at home and its first move steps it by that much (a step inside the "
        "comp filter's blind window, 5..10 um at 20000 mm/s^2 and 1 ms, is never applied: "
        "docs/export-linuxcnc.md); after homing, move each joint once (away and back) before "
        "measuring or cutting, or give the home position (--set home=X=...,Y=...,Z=...) if it "
        "differs",
        "", *joint_section(2, "X", "0.004"), *joint_section(0, "Y", "0"),
        *joint_section(1, "Z", "0.01")]
    assert plan["fit"].summary().startswith("lines positioning tables over X 0..400, Y 0..300, "
                                            "Z -200..0 mm (tool offset 10, -20, 150 mm): ")
    matrix = plan_linuxcnc(inp, tables="lines", kinematics="volmapkins", scale="matrix",
                           backlash=0)
    assert matrix["ini"].split("\n") == [
        stamp, *INI_HEAD,
        "# squareness compensated by volmapkins (EC0Y = +20.00 urad, EB0Z = +10.00 urad, EA0Z "
        "= +20.00 urad)",
        "# LinuxCNC 2.9 and later; build and install the module once: sudo halcompile --install "
        "volmapkins.comp (linuxcnc-uspace-dev).",
        BACKLASH_HEAD + ": backlash stated 0 for every joint, the tables carry none (reverse = "
        "forward; the map records no approach direction)",
        "# joint = C*p reaches beyond the axis travel at its corners by up to X 10.0 um, Y 8.0 "
        "um, Z 3.0 um: the [JOINT_n] MIN_LIMIT/MAX_LIMIT need that room beyond the [AXIS_] "
        "limits",
        "# " + matrix["fit"].summary().replace("µ", "u"),
        "# axis X nodes: measured 0..400 mm", "# axis Y nodes: measured 0..300 mm",
        "# axis Z nodes: measured -200..0 mm",
        "[KINS]", "# volmapkins (3-axis XYZ only) carries squareness and scale; keep your "
        "JOINTS = line.", "KINEMATICS = volmapkins", "",
        "[HAL]", "# after the main HAL file (the one that loads [KINS]KINEMATICS)",
        "HALFILE = volmapkins.hal", "",
        *joint_section(0, "X", "0"), *joint_section(1, "Y", "0"), *joint_section(2, "Z", "0")]


def upper_inverse(m: np.ndarray) -> np.ndarray:
    """The inverse of an upper-triangular 3 × 3 matrix written out (back substitution)."""
    a, b, c, d, e, f = m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2]
    return np.array([[1 / a, -b / (a * d), (b * e - c * d) / (a * d * f)],
                     [0.0, 1 / d, -e / (d * f)], [0.0, 0.0, 1 / f]])


@pytest.mark.parametrize("kinematics", ["volmapkins", "matrixkins"])
def test_the_hal_file_line_by_line(kinematics: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The whole HAL file: the header (stamp, what C is, S from DESIGN.md, where the scale
    is), then the nine ``setp`` lines in row order, each C entry to 12 decimals from the
    upper-triangular inverse of I + S + D written out here: with volmapkins the scale in the
    matrix (D = diag(−5e-6, 1.35e-5, −1.5e-5), the slopes by hand in
    ::test_the_scale_in_the_matrix_is_the_least_squares_slope_by_hand), with matrixkins in
    the tables (D = 0)."""
    monkeypatch.setattr("reports.export.linuxcnc.datetime", Clock)
    matrix = kinematics == "volmapkins"
    plan = plan_linuxcnc(hand_map(square=SQUARE), tables="lines", kinematics=kinematics,
                         scale="matrix" if matrix else "table", backlash=0)
    d = [-5e-6, 1.35e-5, -1.5e-5] if matrix else [0.0, 0.0, 0.0]
    c = upper_inverse(np.array([[1 + d[0], -2e-5, 1e-5], [0.0, 1 + d[1], -2e-5],
                                [0.0, 0.0, 1 + d[2]]]))
    scale = ("# D scale (least-squares slope of the positioning error, in the matrix, not in "
             "the COMP_FILEs): X -5e-06, Y 1.35e-05, Z -1.5e-05" if matrix else
             "# Scale: in the COMP_FILE tables (diagonal stays 1).")
    names = [f"C_{i}{j}" for i in "xyz" for j in "xyz"]
    setp = [f"setp {kinematics}.{n} {v:.12f}".replace("-0.000000000000", "0.000000000000")
            for n, v in zip(names, c.ravel(), strict=True)]
    assert plan["hal"].split("\n") == [
        f"# volmap: {kinematics} calibration matrix for hand map, written by volmap 2026-12-22 "
        "10:00:05 UTC",
        f"# {kinematics}: X_joint = C_xx*X + C_xy*Y + C_xz*Z, likewise Y_joint and Z_joint.",
        "# C = inverse(I + S + D): the linear part of the machine's error moves it to",
        "# (I + S + D)*joint, so joint = C*commanded lands on the commanded position.",
        "# S squareness (DESIGN.md): EC0Y = 2e-05, EB0Z = 1e-05, EA0Z = 2e-05 rad",
        "#   (x error = -EC0Y*y + EB0Z*z, y error = -EA0Z*z).", scale,
        f"# Replaces (does not add to) an earlier matrix; load after {kinematics} is loaded.",
        *setp, ""]
    assert setp[0] == (f"setp {kinematics}.C_xx 1.000005000025" if matrix else
                       f"setp {kinematics}.C_xx 1.000000000000")


def test_a_c_entry_that_rounds_to_zero_is_written_without_its_sign() -> None:
    """EB0Z = 1e-13, EC0Y = −1e-13 rad: C_xz = −EB0Z + EC0Y·EA0Z = −1e-13 and C_xy = EC0Y =
    −1e-13, which 12 decimals print as −0.000000000000; the HAL file writes 0.000000000000
    (a sign on a zero is noise)."""
    plan = plan_linuxcnc(hand_map(square={"EB0Z": 1e-13, "EC0Y": -1e-13}),
                         kinematics="matrixkins", tables="lines", backlash=0)
    assert plan["matrix"][0, 1:].tolist() == pytest.approx([-1e-13, -1e-13], rel=1e-6)
    setp = [line for line in plan["hal"].splitlines() if line.startswith("setp")]
    assert setp[1:3] == ["setp matrixkins.C_xy 0.000000000000",
                         "setp matrixkins.C_xz 0.000000000000"]
