"""LinuxCNC export: COMP_FILE tables read back by LinuxCNC's own reading rules, the INI snippet
(trivkins by default, LinuxCNC 2.9), the matrixkins matrix (2.10), refusals, the command's
options, and the closed loop on the simulated machine. The real LinuxCNC: tests/test_linuxcnc.py.

The reader (drivers/sim/compensation.py) mirrors LinuxCNC's source: ``usrmotLoadComp`` (fgets +
``sscanf("%lf %lf %lf")``, stop at the first line that is not three numbers), the motion module's
``EMCMOT_SET_JOINT_COMP`` (≤ 256 entries, strictly increasing nominal, else the entry is refused)
and ``compute_screw_comp`` (linear between entries, end values outside, forward/reverse by the
direction of motion). The first tests hold that reader against hand-written files."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivers.sim.compensation import (
    fgets_lines,
    load_compensation,
    read_comp_file,
    read_ini,
    read_matrixkins,
    sscanf_doubles,
)
from drivers.sim.machine_model import COMPONENTS, DEFAULT_TRAVEL, ErrorModel, MachineSim
from reports.export.base import CompensationInput, ExportError
from reports.export.linuxcnc import EMCMOT_COMP_SIZE, MATRIX_NAMES, plan_linuxcnc, write_linuxcnc

TRAVEL = {a.upper(): v for a, v in DEFAULT_TRAVEL.items()}
PITCH = {"X": 100.0, "Y": 100.0, "Z": 50.0}


def make_input(model: ErrorModel, pitch=PITCH, travel=TRAVEL, tool_offset=(0.0, 0.0, 0.0),
               edit=None) -> CompensationInput:
    """The CompensationInput of the simulator's TRUE error model: every component sampled at the
    pitch over the travel, ``volumetric`` = ErrorModel.error."""
    rows = []
    for axis in "XYZ":
        lo, hi = travel[axis]
        q = np.linspace(lo, hi, round((hi - lo) / pitch[axis]) + 1)
        for name in (c for c in COMPONENTS if c[2] == axis):
            rows += [(axis, qi, name, vi, 0.0) for qi, vi in zip(q, model.component(name, q),
                                                                strict=True)]
    comps = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])
    if edit is not None:
        edit(comps)
    return CompensationInput("Bridge CMM (simulated)", dict(travel), dict(pitch),
                             model.tool_chain, model.work_chain, comps, dict(model.squareness),
                             lambda p, t: model.error(p, t), tuple(tool_offset))


def machine_tool_model() -> ErrorModel:
    """Workpiece on X on Y, tool on Z; every component non-zero."""
    rng = np.random.default_rng(5)
    comps = {}
    for name in COMPONENTS:
        scale = 2e-3 if name[1] in "XYZ" else 1e-5
        comps[name] = tuple(rng.normal(0, scale) / 1000.0**k for k in (1, 2, 3))
    return ErrorModel(("Z",), ("Y", "X"), comps, {"EC0Y": -9e-6, "EB0Z": 6e-6, "EA0Z": 3e-6})


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def volume_points(n: int = 10) -> np.ndarray:
    """A regular n×n×n grid over the travel, offset from the table nodes."""
    axes = [np.linspace(lo + 7.3, hi - 11.9, n) for lo, hi in TRAVEL.values()]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


# ------------------------------------------------------------------ LinuxCNC's reading rules


def test_sscanf_like_c() -> None:
    assert sscanf_doubles("  1.5 -2e-3\t+3 trailing", 3) == [1.5, -0.002, 3.0]
    assert sscanf_doubles("1,2,3", 3) == [1.0]  # ',' is not white space: the 2nd %lf fails
    assert sscanf_doubles("1 2", 3) == [1.0, 2.0]
    assert sscanf_doubles("# comment", 3) == []
    assert sscanf_doubles("", 3) == []
    assert sscanf_doubles("1e 2 3", 3) == [1.0]  # "1e" → 1, then "e" fails
    assert sscanf_doubles("0x10 .5 5.", 3) == [16.0, 0.5, 5.0]
    assert np.isnan(sscanf_doubles("nan 1 2", 3)[0]) and sscanf_doubles("-inf", 1) == [-np.inf]
    assert fgets_lines("a" * 300 + "\nb") == ["a" * 254, "a" * 46 + "\n", "b"]


def test_reader_stops_at_first_line_that_is_not_three_numbers(tmp_path: Path) -> None:
    for stopper in ("# a comment", "", "10 0.1", "nominal fwd rev", "1;2;3"):
        f = tmp_path / "c.txt"
        f.write_text(f"0 0.001 0.002\n5 0.003 0.004 anything after three numbers\n{stopper}\n"
                     "20 0.5 0.5\n")
        t = read_comp_file(f, 1)
        assert t.lines_read == 2, stopper
        np.testing.assert_array_equal(t.nominal, [0.0, 5.0])
        np.testing.assert_array_equal(t.forward, [0.001, 0.003])
        np.testing.assert_array_equal(t.reverse, [0.002, 0.004])
    f.write_text("# header first\n0 1 1\n")
    assert read_comp_file(f, 1).nominal.size == 0


def test_reader_motion_module_refusals(tmp_path: Path) -> None:
    f = tmp_path / "c.txt"
    f.write_text("0 0 0\n10 1 1\n10 2 2\n5 3 3\n20 4 4\n")
    t = read_comp_file(f, 1)
    np.testing.assert_array_equal(t.nominal, [0, 10, 20])  # refused entries skipped, reading on
    assert len(t.errors) == 2 and all("must increase" in e for e in t.errors)
    f.write_text("".join(f"{i} 0 0\n" for i in range(EMCMOT_COMP_SIZE + 3)))
    t = read_comp_file(f, 1)
    assert t.nominal.size == EMCMOT_COMP_SIZE and len(t.errors) == 3
    assert "too many" in t.errors[0]


def test_reader_type_0_holds_positions(tmp_path: Path) -> None:
    """Type 0: nominal, forward position, reverse position; trim = nominal − position."""
    f = tmp_path / "c.txt"
    f.write_text("0.0 0.0 -0.001279\n0.1 0.098742 0.051632\n")
    t = read_comp_file(f, 0)
    np.testing.assert_allclose(t.forward, [0.0, 0.1 - 0.098742])
    np.testing.assert_allclose(t.reverse, [0.001279, 0.1 - 0.051632])


def test_trim_interpolation_as_compute_screw_comp(tmp_path: Path) -> None:
    f = tmp_path / "c.txt"
    f.write_text("0 0.0 1.0\n10 0.010 1.010\n20 0.0 1.0\n")
    t = read_comp_file(f, 1)
    q = np.array([-5.0, 0.0, 5.0, 10.0, 15.0, 25.0])
    np.testing.assert_allclose(t.trim(q), [0, 0, 0.005, 0.010, 0.005, 0.0], atol=1e-9)
    np.testing.assert_allclose(t.trim(q, -1.0), [1.0, 1.0, 1.005, 1.010, 1.005, 1.0], atol=1e-7)


# ------------------------------------------------------------------ the exported files


@pytest.mark.parametrize("which", ["cmm", "machine-tool"])
def test_tables_follow_linuxcnc_rules_and_hold_the_correction(tmp_path: Path, which) -> None:
    model = ErrorModel.default() if which == "cmm" else machine_tool_model()
    inp = make_input(model)
    files = write_linuxcnc(inp, tmp_path, tables="lines")
    names = sorted(p.name for p in files)
    assert names == ["ini-snippet.ini", "x-comp.txt", "y-comp.txt", "z-comp.txt"]  # trivkins
    for axis in "XYZ":
        path = tmp_path / f"{axis.lower()}-comp.txt"
        lines = path.read_text().splitlines()
        table = read_comp_file(path, 1)
        # every line is read (nothing else in the file), no entry refused
        assert table.lines_read == len(lines) == table.nominal.size <= EMCMOT_COMP_SIZE
        assert table.errors == []
        assert all(len(line.split()) == 3 for line in lines)
        assert np.all(np.diff(table.nominal) > 0)
        q = inp.positions(axis)
        np.testing.assert_allclose(table.nominal, q, atol=1e-6)
        # the trim is the correction of the commanded coordinate: −EXX for an axis carrying the
        # tool, +EXX for one carrying the workpiece (DESIGN.md: Δp = Σ_tool δ − Σ_work δ)
        sign = -1.0 if axis in model.work_chain else 1.0
        expected = -sign * model.component(f"E{axis}{axis}", q)
        np.testing.assert_allclose(table.forward, expected, atol=1e-9)
        np.testing.assert_array_equal(table.forward, table.reverse)
    if which == "cmm":
        x = read_comp_file(tmp_path / "x-comp.txt", 1)
        assert x.forward[1] == pytest.approx(-(2e-6 * 100 + 1e-9 * 100**2), abs=1e-12)


def test_ini_snippet_default_trivkins(tmp_path: Path) -> None:
    """The default loads on LinuxCNC 2.9: no [KINS] or [HAL] lines (the user's trivkins stays),
    only the joints' COMP_FILEs; the file says squareness is not compensated."""
    write_linuxcnc(make_input(ErrorModel.default()), tmp_path)
    ini = read_ini(tmp_path / "ini-snippet.ini")
    assert sorted(ini) == ["JOINT_0", "JOINT_1", "JOINT_2"]
    for j, axis in enumerate("xyz"):
        assert ini[f"JOINT_{j}"] == {"COMP_FILE": f"{axis}-comp.txt", "COMP_FILE_TYPE": "1"}
    text = (tmp_path / "ini-snippet.ini").read_text(encoding="ascii")  # ASCII only
    assert "mm" in text and "CORRECTION" in text and "squareness is NOT compensated" in text
    assert "matrixkins" in text and "2.10" in text  # how to get it compensated


@pytest.mark.parametrize("kinematics", ["trivkins", "volmapkins", "matrixkins"])
def test_ini_snippet_states_the_tool_offset_of_the_map(kinematics: str) -> None:
    plan = plan_linuxcnc(make_input(ErrorModel.default(), tool_offset=(1.5, -2.5, 30.0)),
                         kinematics=kinematics)
    assert "# Tool (reflector) offset of the map: 1.5, -2.5, 30 mm." in plan["ini"].splitlines()


def test_ini_snippet_matrixkins(tmp_path: Path) -> None:
    write_linuxcnc(make_input(ErrorModel.default()), tmp_path, kinematics="matrixkins")
    ini = read_ini(tmp_path / "ini-snippet.ini")
    assert ini["KINS"] == {"KINEMATICS": "matrixkins"}
    assert ini["HAL"] == {"HALFILE": "matrixkins.hal"}
    assert "2.10 and later only" in (tmp_path / "ini-snippet.ini").read_text()


def test_volmapkins_set(tmp_path: Path) -> None:
    """volmapkins: the module's source, its HAL parameters (the same matrix as matrixkins')
    and the INI lines; read back by the simulated controller."""
    from reports.export.linuxcnc_kins import VOLMAPKINS_COMP

    model = ErrorModel.default()
    files = write_linuxcnc(make_input(model), tmp_path, kinematics="volmapkins")
    assert sorted(p.name for p in files) == ["ini-snippet.ini", "volmapkins.comp",
                                             "volmapkins.hal", "x-comp.txt", "y-comp.txt",
                                             "z-comp.txt"]
    assert (tmp_path / "volmapkins.comp").read_text() == VOLMAPKINS_COMP
    assert "component volmapkins" in VOLMAPKINS_COMP and "halcompile --install" in VOLMAPKINS_COMP
    ini = read_ini(tmp_path / "ini-snippet.ini")
    assert ini["KINS"] == {"KINEMATICS": "volmapkins"}
    assert ini["HAL"] == {"HALFILE": "volmapkins.hal"}
    c = read_matrixkins(tmp_path / "volmapkins.hal", "volmapkins")
    np.testing.assert_array_equal(c, plan_linuxcnc(make_input(model),
                                                   kinematics="matrixkins")["matrix"].round(12))
    assert read_matrixkins(tmp_path / "volmapkins.hal")[0, 1] == 0.0  # other component: not C
    comp = load_compensation(tmp_path)
    np.testing.assert_allclose(comp.matrix, c)


def test_squareness_left_is_what_the_trivkins_tables_leave(tmp_path: Path) -> None:
    """The stated µm: the error left by the trivkins tables on a machine with only positioning
    and squareness errors, over the travel's corners, changes by exactly what the notes say."""
    model = ErrorModel.default()
    only = {k: v for k, v in model.components.items() if k in ("EXX", "EYY", "EZZ")}
    machine = ErrorModel(model.tool_chain, model.work_chain, only, dict(model.squareness))
    inp = make_input(machine)
    plan = plan_linuxcnc(inp)
    write_linuxcnc(inp, tmp_path)
    sim = MachineSim(model=machine, compensation=load_compensation(tmp_path))
    corners = np.array(np.meshgrid(*TRAVEL.values(), indexing="ij")).reshape(3, -1).T
    left = sim.reflector_at(corners) - corners
    x_range = np.ptp(left[:, 0])
    y_range = np.ptp(left[:, 1])
    sq = model.squareness
    assert abs(sq["EC0Y"]) > 0 and abs(sq["EA0Z"]) > 0  # the test machine has squareness
    text = "\n".join(plan["notes"])
    assert f"up to {x_range * 1e3:.2f} µm in x and {y_range * 1e3:.2f} µm in y" in text
    assert np.ptp(left[:, 2]) < 1e-6  # z: nothing left (positioning compensated)


def test_custom_joint_mapping_with_trivkins(tmp_path: Path) -> None:
    files = write_linuxcnc(make_input(ErrorModel.default()), tmp_path,
                           joints={"X": 0, "Y": 2, "Z": 1}, kinematics="trivkins")
    assert "matrixkins.hal" not in [p.name for p in files]
    ini = read_ini(tmp_path / "ini-snippet.ini")
    assert ini["JOINT_2"]["COMP_FILE"] == "y-comp.txt"
    assert ini["JOINT_1"]["COMP_FILE"] == "z-comp.txt"
    assert "KINS" not in ini
    assert "NOT compensated" in (tmp_path / "ini-snippet.ini").read_text()


def test_matrixkins_parameters(tmp_path: Path) -> None:
    model = ErrorModel.default()
    write_linuxcnc(make_input(model), tmp_path, kinematics="matrixkins")
    hal = (tmp_path / "matrixkins.hal").read_text().splitlines()
    setp = [line.split() for line in hal if not line.startswith("#")]
    assert [w[1] for w in setp] == [f"matrixkins.{n}" for row in MATRIX_NAMES for n in row]
    c = read_matrixkins(tmp_path / "matrixkins.hal")
    sq = model.squareness
    # the linear error moves the axes to (I + S)·joint; joint = C·p must land on p
    s = np.eye(3)
    s[0, 1], s[0, 2], s[1, 2] = -sq["EC0Y"], sq["EB0Z"], -sq["EA0Z"]
    np.testing.assert_allclose(s @ c, np.eye(3), atol=1e-12)
    assert c[0, 1] == pytest.approx(sq["EC0Y"], rel=1e-6)  # C_xy = +EC0Y
    assert c[1, 2] == pytest.approx(sq["EA0Z"], rel=1e-6)  # C_yz = +EA0Z
    np.testing.assert_array_equal(np.diag(c), 1.0)


def test_scale_in_matrix(tmp_path: Path) -> None:
    """scale='matrix': the slope goes to C_xx …, the tables keep the rest; together the
    positioning correction is still −EXX at the table positions."""
    model = ErrorModel.default()
    inp = make_input(model)
    plan = plan_linuxcnc(inp, scale="matrix", kinematics="matrixkins", tables="lines")
    write_linuxcnc(inp, tmp_path, scale="matrix", kinematics="matrixkins", tables="lines")
    comp = load_compensation(tmp_path)
    c = read_matrixkins(tmp_path / "matrixkins.hal")
    for i, axis in enumerate("XYZ"):
        q = inp.positions(axis)
        slope = plan["scale"][axis]
        assert c[i, i] == pytest.approx(1.0 / (1.0 + slope), abs=1e-12)
        assert abs(slope) > 1e-6  # the default machine has a scale error on every axis
        p = np.zeros((q.size, 3))
        p[:, i] = q
        total = comp.correction(p)[:, i]
        # equal to second order (the table is looked up at the scaled joint position)
        np.testing.assert_allclose(total, -model.component(f"E{axis}{axis}", q), atol=1e-7)


@pytest.mark.parametrize("scale", ["matrix", "table"])
def test_hal_file_says_where_the_scale_went(tmp_path: Path, scale: str) -> None:
    """The HAL file's comment states the scale D = diag(C)⁻¹ − 1 of the matrix it sets (to its
    6 significant digits) when the scale is in the matrix, and that the diagonal stays 1 when
    the tables hold it."""
    write_linuxcnc(make_input(ErrorModel.default()), tmp_path, kinematics="matrixkins",
                   scale=scale)
    text = (tmp_path / "matrixkins.hal").read_text()
    c = read_matrixkins(tmp_path / "matrixkins.hal")
    said = re.search(r"^# D scale \(.*\): X (\S+), Y (\S+), Z (\S+)$", text, re.MULTILINE)
    carries = "squareness and scale" if scale == "matrix" else "squareness"
    assert (f"# matrixkins (3-axis XYZ only) carries {carries}; keep your JOINTS = line."
            in (tmp_path / "ini-snippet.ini").read_text().splitlines())
    if scale == "table":
        assert said is None and "# Scale: in the COMP_FILE tables (diagonal stays 1)." in text
        np.testing.assert_array_equal(np.diag(c), 1.0)
        return
    d = 1.0 / np.diag(c) - 1.0
    assert np.all(np.abs(d) > 1e-6)
    np.testing.assert_allclose([float(v) for v in said.groups()], d, rtol=1e-5)


def test_reverse_table(tmp_path: Path) -> None:
    model = ErrorModel.default()
    inp = make_input(model)
    q = inp.positions("X")
    backlash = 0.004
    rev = model.component("EXX", q) + backlash
    write_linuxcnc(inp, tmp_path, reverse={"X": rev}, tables="lines")
    t = read_comp_file(tmp_path / "x-comp.txt", 1)
    np.testing.assert_allclose(t.reverse, -rev, atol=1e-9)
    np.testing.assert_allclose(t.forward - t.reverse, backlash, atol=1e-9)

    # the simulated controller uses the reverse table after a move in −X, as LinuxCNC does
    sim = MachineSim(model=model, compensation=load_compensation(tmp_path))
    move(sim, [500.0, 600.0, -500.0], 1)
    up = sim.reflector()
    move(sim, [1000.0, 600.0, -500.0], 2)
    move(sim, [500.0, 600.0, -500.0], 3)
    down = sim.reflector()
    assert down[0] - up[0] == pytest.approx(-backlash, abs=1e-7)
    np.testing.assert_array_equal(sim.position, [500.0, 600.0, -500.0])  # scales: nominal


def move(sim: MachineSim, target, seq: int) -> None:
    assert sim.command(1, seq, target, 500.0)
    for _ in range(10000):
        sim.tick(0.05)
        if np.array_equal(sim.position, target):
            return
    raise AssertionError("move did not finish")


# ------------------------------------------------------------------ refusals


def test_too_many_points_refused(tmp_path: Path) -> None:
    inp = make_input(ErrorModel.default(), pitch={"X": 5.0, "Y": 100.0, "Z": 50.0})
    with pytest.raises(ExportError, match=r"axis X: 301 compensation points.*at most 256"):
        write_linuxcnc(inp, tmp_path)
    assert list(tmp_path.iterdir()) == []  # nothing written
    ok = make_input(ErrorModel.default(), pitch={"X": 1500 / 255, "Y": 100.0, "Z": 50.0})
    plan = plan_linuxcnc(ok)
    assert plan["tables"]["X"].count("\n") == EMCMOT_COMP_SIZE


def test_non_finite_refused(tmp_path: Path) -> None:
    def poison(comps):
        comps.loc[(comps.component == "EYY") & (comps.position == 300.0), "value"] = np.nan

    with pytest.raises(ExportError, match=r"EYY.*300.*not finite"):
        write_linuxcnc(make_input(ErrorModel.default(), edit=poison), tmp_path)
    model = ErrorModel.default()
    inp = make_input(model)
    bad = CompensationInput(inp.machine_name, inp.travel, inp.pitch, inp.tool_chain,
                            inp.work_chain, inp.components, {**inp.squareness, "EB0Z": np.inf},
                            inp.volumetric)
    with pytest.raises(ExportError, match="EB0Z is not finite"):
        write_linuxcnc(bad, tmp_path)
    with pytest.raises(ExportError, match=r"reverse.X"):
        write_linuxcnc(inp, tmp_path, reverse={"X": [np.nan] * inp.positions("X").size})
    assert list(tmp_path.iterdir()) == []


def test_other_refusals(tmp_path: Path) -> None:
    inp = make_input(ErrorModel.default())
    with pytest.raises(ExportError, match=r"exceeds 0.001 mm"):
        write_linuxcnc(inp, tmp_path, max_trim=0.001)
    with pytest.raises(ExportError, match="matrixkins maps joints"):
        write_linuxcnc(inp, tmp_path, joints={"X": 1, "Y": 0, "Z": 2}, kinematics="matrixkins")
    with pytest.raises(ExportError, match="needs kinematics='volmapkins' or 'matrixkins'"):
        write_linuxcnc(inp, tmp_path, scale="matrix")
    with pytest.raises(ExportError, match="kinematics must be"):
        write_linuxcnc(inp, tmp_path, kinematics="matrixkins9")
    with pytest.raises(ExportError, match="two axes on one joint"):
        write_linuxcnc(inp, tmp_path, joints={"X": 0, "Y": 0, "Z": 2}, kinematics="trivkins")
    with pytest.raises(ExportError, match="scale"):
        write_linuxcnc(inp, tmp_path, scale="both")
    with pytest.raises(ExportError, match=r"reverse.Y: needs"):
        write_linuxcnc(inp, tmp_path, reverse={"Y": [0.0, 1.0]})
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kinematics", ["volmapkins", "matrixkins"])
def test_matrix_that_moves_a_corner_beyond_max_trim_is_refused(tmp_path: Path,
                                                               kinematics: str) -> None:
    """EC0Y = 1 mrad alone: C = (I + S)⁻¹ has C_xy = EC0Y, so joint = C·p moves the corner
    at Y = 1200 mm by 1.2 mm in X, beyond the default 1 mm; 0.8 mrad (0.96 mm) is written."""
    model = ErrorModel.default()

    def machine(ec0y: float) -> CompensationInput:
        return make_input(ErrorModel(model.tool_chain, model.work_chain, model.components,
                                     {"EC0Y": ec0y}))

    with pytest.raises(ExportError, match=r"^matrixkins matrix moves a corner of the travel by "
                                          r"1\.2 mm, beyond 1 mm \(units\? a bad fit\?\)$"):
        write_linuxcnc(machine(1e-3), tmp_path, kinematics=kinematics)
    assert list(tmp_path.iterdir()) == []
    write_linuxcnc(machine(0.8e-3), tmp_path, kinematics=kinematics)
    assert read_matrixkins(tmp_path / f"{kinematics}.hal", kinematics)[0, 1] == 0.8e-3


# ------------------------------------------------------------------ closed loop


@pytest.mark.parametrize("kinematics", ["trivkins", "volmapkins", "matrixkins"])
def test_closed_loop_linuxcnc_removes_positioning(tmp_path: Path, kinematics) -> None:
    """Map = the simulator's true components → export → load into the simulator. LinuxCNC's
    tables carry only EXX, EYY, EZZ (matrixkins also squareness): what remains is exactly the
    error of the other 15 components (straightness, angular errors with their Abbe arms), and
    with trivkins the squareness."""
    model = ErrorModel.default()
    write_linuxcnc(make_input(model), tmp_path, kinematics=kinematics, tables="lines")
    sim = MachineSim(model=model, compensation=load_compensation(tmp_path / "ini-snippet.ini"))
    p = volume_points()
    before = model.error(p, np.zeros(3))
    after = sim.reflector_at(p) - p
    rest = {k: v for k, v in model.components.items() if k not in ("EXX", "EYY", "EZZ")}
    square = dict(model.squareness) if kinematics == "trivkins" else {}  # left by trivkins
    remaining = ErrorModel(model.tool_chain, model.work_chain, rest, square).error(
        p, np.zeros(3))
    # positioning and squareness removed to table-interpolation level (a few nm)
    assert np.max(np.abs(after - remaining)) < 5e-6
    reduction = 1.0 - rms(after) / rms(before)
    print(f"linuxcnc closed loop ({kinematics}): RMS {rms(before) * 1e3:.3f} µm → "
          f"{rms(after) * 1e3:.3f} µm ({reduction:.1%} less)")
    # on the default machine: 32 % with a matrix (positioning and squareness), 12 % without
    assert reduction > (0.10 if kinematics == "trivkins" else 0.30)


# ------------------------------------------------------------------ the command's options


@pytest.fixture(scope="module")
def model_json(tmp_path_factory) -> Path:
    """A model.json made by ``volmap map`` from a simulated measurement table."""
    from app.cli import main
    from tests.test_errormap import MACHINE, OFFSETS3, simulated_csv

    tmp = tmp_path_factory.mktemp("map")
    csv = simulated_csv(tmp, ErrorModel.default(), OFFSETS3)
    machine = tmp / "machine.toml"
    machine.write_text(MACHINE)
    with pytest.raises(SystemExit) as info:
        main(["map", str(csv), "--machine", str(machine), "--degree", "3", "--out",
              str(tmp / "map")])
    assert info.value.code == 0
    return tmp / "map" / "model.json"


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    from app.cli import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main(args)
    out = capsys.readouterr()
    return int(info.value.code or 0), out.out, out.err


def test_export_command_default_is_trivkins_and_says_what_squareness_leaves(
        model_json: Path, tmp_path: Path, capsys) -> None:
    code, out, err = run_cli(["export", str(model_json), "--format", "linuxcnc",
                              "--set", "backlash=0", "-o",
                              str(tmp_path / "lc"), "--tables", "lines",
                              "--extrapolation", "model"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "lc").iterdir()) == [
        "README.txt", "ini-snippet.ini", "x-comp.txt", "y-comp.txt", "z-comp.txt"]
    assert "squareness is NOT compensated with trivkins" in out and "µm over the Y travel" in out
    # the whole positioning correction (scale included) is in the tables: −EXX of the map
    from app.compensation import compensation_input, load_map

    m, data = load_map(model_json)
    inp = compensation_input(m, data, data["kinematics"]["pitch"])
    for axis in "XYZ":
        table = read_comp_file(tmp_path / "lc" / f"{axis.lower()}-comp.txt", 1)
        assert table.lines_read == table.nominal.size and table.errors == []
        q, v = inp.component(f"E{axis}{axis}")
        np.testing.assert_allclose(table.nominal, q, atol=1e-6)
        np.testing.assert_allclose(table.forward, -v, atol=1e-9)


def test_export_command_matrixkins_and_scale_options(model_json: Path, tmp_path: Path,
                                                     capsys) -> None:
    code, out, err = run_cli(["export", str(model_json), "--format", "linuxcnc",
                              "--set", "backlash=0", "-o",
                              str(tmp_path / "m"), "--kinematics", "matrixkins", "--scale",
                              "matrix"], capsys)
    assert code == 0, err
    c = read_matrixkins(tmp_path / "m" / "matrixkins.hal")
    assert np.max(np.abs(np.diag(c) - 1.0)) > 1e-6  # the scale went into the matrix
    assert "compensated by matrixkins" in out
    # refusals: one line, exit 2, nothing written
    for args, message in (
            (["--scale", "matrix"], "--scale matrix needs --kinematics volmapkins or "
                                    "matrixkins"),
            (["--format", "grid", "--kinematics", "trivkins"], "applies to --format linuxcnc"),
            (["--kinematics", "genserkins"], "Invalid value for '--kinematics'")):
        target = tmp_path / "refused"
        fmt = [] if "--format" in args else ["--format", "linuxcnc"]
        code, out, err = run_cli(["export", str(model_json), *fmt, "-o", str(target), *args],
                                 capsys)
        assert code == 2 and message in err, (args, err)
        assert "Traceback" not in err and not target.exists()


@pytest.mark.parametrize("kinematics, scale", [("trivkins", "table"), ("volmapkins", "table"),
                                               ("matrixkins", "matrix")])
def test_every_line_follows_the_ini_and_hal_syntax(kinematics: str, scale: str) -> None:
    """LinuxCNC's INI syntax (docs/src/config/ini-config.adoc): a line is empty, a comment
    (``#`` or ``;`` first), a ``[SECTION]`` or ``NAME = value``; halcmd's: a comment or a
    command, here only ``setp <kinematics>.C_ij <number>``. The snippet is ASCII and names only
    the keys docs/export-linuxcnc.md lists."""
    plan = plan_linuxcnc(make_input(machine_tool_model()), kinematics=kinematics, scale=scale)
    keys = {"KINS": {"KINEMATICS"}, "HAL": {"HALFILE"},
            **{f"JOINT_{j}": {"COMP_FILE", "COMP_FILE_TYPE"} for j in range(3)}}
    plan["ini"].encode("ascii")
    section = None
    for line in plan["ini"].splitlines():
        if not line or line[0] in "#;":
            continue
        if re.fullmatch(r"\[[A-Z0-9_]+\]", line):
            section = line[1:-1]
            assert section in keys, line
            continue
        name, sep, value = line.partition(" = ")
        assert sep and section is not None and name in keys[section] and value, line
    if kinematics == "trivkins":
        assert plan["hal"] is None
        return
    setp = 0
    for line in plan["hal"].splitlines():
        if line.startswith("#"):
            continue
        assert re.fullmatch(rf"setp {kinematics}\.C_[xyz][xyz] -?\d+\.\d{{12}}", line), line
        setp += 1
    assert setp == 9


# ------------------------------------------------------------------ plan_linuxcnc by hand


def test_plan_refusals_name_what_and_where() -> None:
    """Every refusal of plan_linuxcnc as written out here. The trims beyond max_trim by hand
    from the default machine's EXX = 2e-6·x + 1e-9·x² (mm; X carries the tool, trim = −EXX
    with ``tables="lines"``): the largest is −0.00525 mm at X = 1500 mm; a reverse table
    EXX + 2 µm has its largest trim −0.00725 mm there."""
    model = ErrorModel.default()
    inp = make_input(model)
    x = inp.positions("X")
    cases = [
        ({"scale": "both"}, "scale must be 'table' or 'matrix', not 'both'"),
        ({"kinematics": "matrixkins9"},
         "kinematics must be one of trivkins, volmapkins, matrixkins, not 'matrixkins9'"),
        ({"scale": "matrix"}, "scale='matrix' needs kinematics='volmapkins' or 'matrixkins' "
                              "(trivkins has no matrix)"),
        ({"max_trim": 0.0}, "max_trim must be a positive number of mm, not 0.0"),
        ({"max_trim": -1.0}, "max_trim must be a positive number of mm, not -1.0"),
        ({"max_trim": float("inf")}, "max_trim must be a positive number of mm, not inf"),
        ({"max_trim": float("nan")}, "max_trim must be a positive number of mm, not nan"),
        ({"home_trim_limit": -1e-3}, "home_trim_limit must be a number of mm >= 0, not -0.001"),
        ({"home_trim_limit": float("nan")},
         "home_trim_limit must be a number of mm >= 0, not nan"),
        ({"reverse": {"W": x}}, "reverse: unknown axis 'W' (X, Y, Z)"),
        ({"reverse": {"Y": [0.0, 1.0]}},
         "reverse.Y: needs 13 values (one per table position), got 2"),
        ({"reverse": {"Y": [0.0, None] + [0.0] * 11}},  # a JSON null read as None
         "reverse.Y: value nan at 100 mm is not finite"),
        ({"tables": "lines", "max_trim": 0.001},
         "axis X: forward trim -0.00525 mm at 1500 mm exceeds 0.001 mm (units? a bad fit?)"),
        ({"tables": "lines", "max_trim": 0.006,
          "reverse": {"X": model.component("EXX", x) + 0.002}},
         "axis X: reverse trim -0.00725 mm at 1500 mm exceeds 0.006 mm (units? a bad fit?)"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ExportError, match=f"^{re.escape(message)}$"):
            plan_linuxcnc(inp, **kwargs)
    plan_linuxcnc(inp, home_trim_limit=0.0)  # 0 is a limit (every trim at home warns)
    fine = make_input(model, pitch={"X": 5.0, "Y": 100.0, "Z": 50.0},
                      travel={**TRAVEL, "X": (-100.0, 1400.0)})
    with pytest.raises(ExportError, match="^" + re.escape(
            "axis X: 301 compensation points (pitch 5 mm over -100 … 1400 mm); LinuxCNC "
            "accepts at most 256 per joint (EMCMOT_COMP_SIZE): use a pitch of at least "
            "5.88235 mm") + "$"):  # 1500 mm / 255 intervals
        plan_linuxcnc(fine)


def test_nominal_that_six_decimals_cannot_tell_apart_is_refused() -> None:
    """LinuxCNC refuses a table entry whose nominal does not increase; the file holds 6
    decimals (1 nm), so with a 0.4 nm pitch (a 0.1 µm travel) the first two nodes, 0 and
    0.0000004 mm, both read 0.000000: refused before writing. A 1 nm pitch (0.000001 apart)
    is written and reads back strictly increasing."""
    model = ErrorModel.default()
    with pytest.raises(ExportError, match=r"^axis X: nominal 0\.000000 does not increase "
                                          r"\(pitch too fine for 6 decimals\)$"):
        plan_linuxcnc(make_input(model, pitch={**PITCH, "X": 4e-7},
                                 travel={**TRAVEL, "X": (0.0, 1e-4)}))
    ok = plan_linuxcnc(make_input(model, pitch={**PITCH, "X": 1e-6},
                                  travel={**TRAVEL, "X": (0.0, 2e-4)}))
    nominal = [line.split()[0] for line in ok["tables"]["X"].splitlines()]
    assert nominal == [f"0.{k:06d}" for k in range(201)]


def test_reverse_table_of_a_work_chain_axis_and_the_trims_at_home(tmp_path: Path) -> None:
    """X carries the workpiece (machine_tool_model): the error of the commanded coordinate is
    −EXX (DESIGN.md: Δp = Σ_tool δ − Σ_work δ), so the forward trim (the correction) is +EXX
    and a reverse positioning error rev gives the reverse trim +rev (``tables="lines"``); with
    the least-squares tables the reverse table differs from the forward one by the reversal
    error in the same sign, rev − EXX. The trims at the home position are LinuxCNC's
    interpolation of the written file there (``compute_screw_comp``, the reader)."""
    model = machine_tool_model()
    inp = make_input(model)
    x = inp.positions("X")
    exx = model.component("EXX", x)
    rev = exx + 0.004 + 1e-6 * x  # a reversal error of 4 µm growing by 1 µm/m
    home = {"X": 705.0, "Z": -380.0}
    for tables in ("lines", "lsq"):
        out = tmp_path / tables
        plan = plan_linuxcnc(inp, reverse={"X": rev}, tables=tables, home=home)
        write_linuxcnc(inp, out, reverse={"X": rev}, tables=tables, home=home)
        t = read_comp_file(out / "x-comp.txt", 1)
        if tables == "lines":
            np.testing.assert_allclose(t.forward, exx, atol=1e-9)
            np.testing.assert_allclose(t.reverse, rev, atol=1e-9)
        np.testing.assert_allclose(t.reverse - t.forward, rev - exx, atol=2e-9)
        nominal, fwd, back = plan["trims"]["X"]
        np.testing.assert_array_equal(nominal, x)
        np.testing.assert_allclose(fwd, t.forward, atol=1e-9)
        np.testing.assert_allclose(back, t.reverse, atol=1e-9)
        assert plan["home"] == {"X": 705.0, "Y": 0.0, "Z": -380.0}  # Y: the reference, 0
        for a in "XYZ":
            table = read_comp_file(out / f"{a.lower()}-comp.txt", 1)
            at = np.array([plan["home"][a]])
            assert plan["home_trims"][a] == pytest.approx(
                (float(table.trim(at, 1.0)[0]), float(table.trim(at, -1.0)[0])), abs=1e-9)
        f, r = plan["home_trims"]["X"]
        assert abs(r - f) > 3e-3  # the reverse trim at home is the reverse table's
    # the slope in the matrix: both tables lose the same line, the reversal stays between them
    plan = plan_linuxcnc(inp, reverse={"X": rev}, scale="matrix", kinematics="matrixkins")
    _, fwd, back = plan["trims"]["X"]
    assert abs(plan["scale"]["X"]) > 1e-6
    np.testing.assert_allclose(back - fwd, rev - exx, rtol=0, atol=1e-12)


def test_squareness_the_map_lacks_is_zero() -> None:
    """A map with EC0Y only (no EB0Z, EA0Z): the missing terms are 0. With a matrix,
    C = (I + S)⁻¹ has C_xy = EC0Y and no other off-diagonal term; with trivkins nothing
    limits the matrix (there is none), so 1 mrad, which moves a matrix corner 1.2 mm, is
    written, and the notes state the x error it leaves, 1 mrad × 1200 mm = 1200 µm, and
    nothing in y."""
    model = ErrorModel.default()
    for ec0y, kinematics in ((2e-5, "matrixkins"), (1e-3, "trivkins")):
        machine = ErrorModel(model.tool_chain, model.work_chain, model.components,
                             {"EC0Y": ec0y})
        plan = plan_linuxcnc(make_input(machine), kinematics=kinematics)
        if kinematics == "matrixkins":
            expected = np.eye(3)
            expected[0, 1] = ec0y
            np.testing.assert_allclose(plan["matrix"], expected, rtol=0, atol=1e-15)
            assert ("# S squareness (DESIGN.md): EC0Y = 2e-05, EB0Z = 0, EA0Z = 0 rad"
                    in plan["hal"].splitlines())
            assert plan["notes"][0] == ("squareness compensated by matrixkins (EC0Y = +20.00 "
                                        "µrad, EB0Z = +0.00 µrad, EA0Z = +0.00 µrad)")
        else:
            assert plan["hal"] is None
            assert plan["notes"][1:5] == [
                "  EC0Y = +1000.00 µrad leaves an x error that changes by 1200.00 µm over the "
                "Y travel",
                "  EB0Z = +0.00 µrad leaves an x error that changes by 0.00 µm over the Z travel",
                "  EA0Z = +0.00 µrad leaves a y error that changes by 0.00 µm over the Z travel",
                "  together up to 1200.00 µm in x and 0.00 µm in y across the working volume "
                "(corner to corner);"]


def test_ini_states_what_the_written_tables_leave_and_which_nodes_are_held(
        tmp_path: Path) -> None:
    """The INI snippet's comments: the residual the COMP_FILEs leave as LinuxCNC applies them
    (the files read back by its rules; trivkins, every axis carries the tool, so what is left
    is e + trim of each axis), before and after, on the stated evaluation grid, to the two
    decimals (µm) it prints; the measured, edge and held nodes of the measured range
    250..1250 mm on X as written out here; and, with a home trim limit of 0, the warning."""
    from reports.export.tables import evaluation_grid

    model = ErrorModel.default()
    box = {"X": (250.0, 1250.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
    inp = dataclasses.replace(make_input(model), measured_range=box)
    plan = plan_linuxcnc(inp, home_trim_limit=0.0)
    write_linuxcnc(inp, tmp_path, home_trim_limit=0.0)
    ini = (tmp_path / "ini-snippet.ini").read_text(encoding="ascii").splitlines()
    p = evaluation_grid(inp, box)
    trim = np.stack([read_comp_file(tmp_path / f"{a.lower()}-comp.txt", 1).trim(p[:, i])
                     for i, a in enumerate("XYZ")], axis=1)
    left = np.linalg.norm(model.error(p, np.zeros(3)) + trim, axis=1)
    rms_left, max_left = np.sqrt(np.mean(left**2)), left.max()
    said = [line for line in ini if line.startswith("# lsq positioning tables over ")]
    assert len(said) == 1, ini
    m = re.fullmatch(r"# lsq positioning tables over X 250\.\.1250, Y 0\.\.1200, Z -1000\.\.0 "
                     r"mm \(tool offset 0, 0, 0 mm\): volumetric error RMS (\S+) um, max (\S+) "
                     r"um; left by the tables: RMS (\S+) um, max (\S+) um; as a re-check map "
                     r"shows it \(best-fit rigid motion removed\): RMS (\S+) um, max (\S+) um",
                     said[0])
    assert m, said[0]
    assert float(m[3]) == pytest.approx(rms_left * 1e3, abs=0.006)
    assert float(m[4]) == pytest.approx(max_left * 1e3, abs=0.006)
    assert float(m[3]) == pytest.approx(plan["fit"].rms_after * 1e3, abs=0.006)
    assert float(m[1]) > float(m[3]) + 1.0  # the tables do something
    # the re-check's figure (tests/test_closed_loop.py holds it to a re-check)
    assert float(m[5]) == pytest.approx(plan["fit"].rms_recheck * 1e3, abs=0.006)
    assert ("# axis X nodes: measured 300..1200; edge 200, 1300; held 0..100, 1400..1500 mm "
            "(edge: fitted from the measured part of its interval; held: the table's value at "
            "that range's edge)") in ini
    assert "# axis Y nodes: measured 0..1200 mm" in ini
    assert len(plan["warnings"]) == 1 and str(plan["warnings"][0]).startswith(
        "warning: the tables' trim at the home position (X 0, Y 0, Z 0 mm) is ")
    assert str(plan["warnings"][0]).endswith(  # least-squares tables: the way out is lines
        "or export --tables lines --extrapolation model (the component values, zero at the "
        "map's reference position X 0, Y 0, Z 0 mm)")
    assert "# " + str(plan["warnings"][0]).replace("µ", "u") in ini


def test_plan_fits_the_volume_given(tmp_path: Path) -> None:
    """``volume`` reaches the fit: the INI states the volume, and the COMP_FILEs read back by
    LinuxCNC's rules leave over it what the INI says, less than the tables made for the whole
    travel leave there."""
    from reports.export.tables import evaluation_grid

    model = ErrorModel.default()
    inp = make_input(model)
    vol = {"X": (200.0, 800.0), "Y": (100.0, 600.0), "Z": (-400.0, 0.0)}
    p = evaluation_grid(inp, vol)
    left = {}
    for name, volume in (("volume", vol), ("travel", None)):
        plan = plan_linuxcnc(inp, volume=volume)
        write_linuxcnc(inp, tmp_path / name, volume=volume)
        trim = np.stack([read_comp_file(tmp_path / name / f"{a.lower()}-comp.txt", 1).trim(
            p[:, i]) for i, a in enumerate("XYZ")], axis=1)
        left[name] = np.linalg.norm(model.error(p, np.zeros(3)) + trim, axis=1)
        if volume is not None:
            assert plan["fit"].volume == vol
            said = [line for line in plan["ini"].splitlines()
                    if line.startswith("# lsq positioning tables over X 200..800, Y 100..600, "
                                       "Z -400..0 mm (tool offset 0, 0, 0 mm)")]
            assert len(said) == 1
            rms = float(re.search(r"left by the tables: RMS (\S+) um", said[0])[1])
            assert rms == pytest.approx(np.sqrt(np.mean(left[name] ** 2)) * 1e3, abs=0.006)
    assert np.sqrt(np.mean(left["volume"] ** 2)) < np.sqrt(np.mean(left["travel"] ** 2))


def test_scale_in_the_matrix_on_axes_of_one_and_two_nodes() -> None:
    """``scale="matrix"``: the slope of an axis with two nodes (Y 0..100 mm at a 100 mm pitch)
    is the line through them, so all of it goes into C_yy = 1/(1 + slope) and the two trims
    left in the table are equal; an axis with one node (Z at −300 mm) has no slope: C_zz = 1
    and its table holds the whole correction."""
    inp = make_input(ErrorModel.default(), travel={**TRAVEL, "Y": (0.0, 100.0),
                                                   "Z": (-300.0, -300.0)})
    plan = plan_linuxcnc(inp, scale="matrix", kinematics="matrixkins")
    fit = plan["fit"]
    y = fit.table("Y", "Y")
    slope = (y[1] - y[0]) / 100.0
    assert abs(slope) > 1e-6
    assert plan["scale"]["Y"] == pytest.approx(slope, rel=1e-9)
    assert plan["matrix"][1, 1] == pytest.approx(1.0 / (1.0 + slope), rel=1e-12)
    _, fwd, rev = plan["trims"]["Y"]
    assert fwd[0] == pytest.approx(fwd[1], abs=1e-15) and rev[0] == pytest.approx(rev[1],
                                                                                  abs=1e-15)
    assert plan["scale"]["Z"] == 0.0 and plan["matrix"][2, 2] == 1.0
    np.testing.assert_allclose(plan["trims"]["Z"][1], -fit.table("Z", "Z"), rtol=0, atol=0)
