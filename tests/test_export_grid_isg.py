"""Generic grid (CSV/JSON) and Beckhoff/ISG Volumetric Compensation CSV exports; the closed loop
through the simulator with the grid loaded; ``volmap sim --compensation``."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import app.cli.sim
import drivers.sim.world
from app.cli import main
from drivers.sim.compensation import GridCompensation, load_compensation, read_grid_file
from drivers.sim.machine_model import COMPONENTS, DEFAULT_TRAVEL, ErrorModel, MachineSim
from reports.export.base import CompensationInput, ExportError
from reports.export.grid import GridFormatError, build_grid, read_grid, write_grid
from reports.export.isg import write_isg

TRAVEL = {a.upper(): v for a, v in DEFAULT_TRAVEL.items()}
PITCH = {"X": 100.0, "Y": 100.0, "Z": 50.0}


def make_input(model: ErrorModel, pitch=PITCH, travel=TRAVEL, tool_offset=(0.0, 0.0, 0.0),
               volumetric=None) -> CompensationInput:
    """The CompensationInput of the simulator's TRUE error model (components sampled at the
    pitch, ``volumetric`` = ErrorModel.error)."""
    rows = []
    for axis in "XYZ":
        lo, hi = travel[axis]
        q = np.linspace(lo, hi, round((hi - lo) / pitch[axis]) + 1)
        for name in (c for c in COMPONENTS if c[2] == axis):
            rows += [(axis, qi, name, vi, 0.0) for qi, vi in zip(q, model.component(name, q),
                                                                strict=True)]
    comps = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])
    return CompensationInput("Bridge CMM (simulated)", dict(travel), dict(pitch),
                             model.tool_chain, model.work_chain, comps, dict(model.squareness),
                             volumetric or (lambda p, t: model.error(p, t)), tuple(tool_offset))


def machine_tool_model() -> ErrorModel:
    rng = np.random.default_rng(5)
    comps = {}
    for name in COMPONENTS:
        scale = 2e-3 if name[1] in "XYZ" else 1e-5
        comps[name] = tuple(rng.normal(0, scale) / 1000.0**k for k in (1, 2, 3))
    return ErrorModel(("Z",), ("Y", "X"), comps, {"EC0Y": -9e-6, "EB0Z": 6e-6, "EA0Z": 3e-6})


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def volume_points(n: int = 10) -> np.ndarray:
    axes = [np.linspace(lo + 7.3, hi - 11.9, n) for lo, hi in TRAVEL.values()]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


# ------------------------------------------------------------------ grid files


def test_grid_csv_layout_and_sign(tmp_path: Path) -> None:
    model = ErrorModel.default()
    t = (0.0, 0.0, -150.0)
    csv_path, json_path = write_grid(make_input(model, tool_offset=t), tmp_path)
    assert (csv_path.name, json_path.name) == ("grid.csv", "grid.json")
    lines = csv_path.read_text().splitlines()
    meta = dict(line[2:].split(": ", 1) for line in lines if line.startswith("# "))
    assert meta["format"] == "volmap-grid 1"
    assert meta["units"] == "mm"
    assert meta["sign"].startswith("correction = -(actual - nominal)")
    assert meta["tool_offset"] == "0.0,0.0,-150.0"
    assert meta["machine"] == "Bridge CMM (simulated)"
    assert meta["nodes"] == "16,13,21"
    header = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    assert lines[header] == "x,y,z,dx,dy,dz"
    data = np.array([[float(v) for v in line.split(",")] for line in lines[header + 1 :]])
    assert data.shape == (16 * 13 * 21, 6)
    # correction = −error of the reflector with the map's tool offset
    np.testing.assert_allclose(data[:, 3:], -model.error(data[:, :3], np.array(t)), atol=1e-15)
    # x slowest, z fastest
    assert data[1, 2] - data[0, 2] == pytest.approx(50.0) and data[1, 0] == data[0, 0]


def test_grid_round_trip_csv_and_json(tmp_path: Path) -> None:
    inp = make_input(ErrorModel.default(), tool_offset=(5.0, -3.0, -120.0))
    expected = build_grid(inp)
    csv_path, json_path = write_grid(inp, tmp_path)
    doc = json.loads(json_path.read_text())
    assert doc["units"] == "mm" and doc["sign"].startswith("correction")
    assert np.asarray(doc["correction"]).shape == (16, 13, 21, 3) == tuple(doc["shape"])
    for path in (csv_path, json_path):
        g = read_grid(path)
        for a, b in zip(g.axes, expected.axes, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12)
        np.testing.assert_allclose(g.correction, expected.correction, rtol=1e-11, atol=1e-18)
        assert g.tool_offset == (5.0, -3.0, -120.0)
        assert g.machine == "Bridge CMM (simulated)"
        # the simulator's own reader agrees
        s = read_grid_file(path)
        np.testing.assert_allclose(s.values, g.correction, rtol=1e-11, atol=1e-18)
        assert s.tool_offset == g.tool_offset


def test_grid_spacing(tmp_path: Path) -> None:
    inp = make_input(ErrorModel.default())
    assert build_grid(inp, 250.0).shape == (7, 6, 5)  # 1200 / 250 → 5 steps
    assert build_grid(inp, {"X": 500.0, "Y": 600.0, "Z": 1000.0}).shape == (4, 3, 2)
    for bad in (0.0, -5.0, float("nan"), "10"):
        with pytest.raises(ExportError, match="spacing"):
            build_grid(inp, bad)
    with pytest.raises(ExportError, match="coarser spacing"):
        write_grid(inp, tmp_path, 1.0)
    assert list(tmp_path.iterdir()) == []


def test_grid_refuses_non_finite(tmp_path: Path) -> None:
    model = ErrorModel.default()

    def broken(p, t):
        e = model.error(p, t)
        e[7, 1] = np.nan
        return e

    with pytest.raises(ExportError, match="not finite"):
        write_grid(make_input(model, volumetric=broken), tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_read_grid_refusals(tmp_path: Path) -> None:
    csv_path, json_path = write_grid(make_input(ErrorModel.default()), tmp_path, 500.0)
    lines = csv_path.read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(GridFormatError, match="complete"):
        read_grid(bad)
    bad.write_text("\n".join([*lines[:-1], "1500,1200,0,nan,0,0"]) + "\n")
    with pytest.raises(GridFormatError, match=r"line .*not finite"):
        read_grid(bad)
    bad.write_text("\n".join(line.replace("units: mm", "units: inch") for line in lines))
    with pytest.raises(GridFormatError, match="units"):
        read_grid(bad)
    bad.write_text("\n".join(line.replace("# sign: correction", "# sign: error")
                             for line in lines))
    with pytest.raises(GridFormatError, match="sign"):
        read_grid(bad)
    doc = json.loads(json_path.read_text())
    doc["correction"] = doc["correction"][:-1]
    bad_json = tmp_path / "bad.json"
    bad_json.write_text(json.dumps(doc))
    with pytest.raises(GridFormatError, match="shape"):
        read_grid(bad_json)


def test_trilinear_is_exact_for_linear_fields_and_holds_outside() -> None:
    x, y, z = np.array([0.0, 10.0, 30.0]), np.array([0.0, 5.0]), np.array([-10.0, 0.0])
    g = np.stack(np.meshgrid(x, y, z, indexing="ij"), axis=-1)
    a = np.array([[1e-3, 2e-3, -1e-3], [0.0, 4e-4, 1e-4], [3e-4, 0.0, 2e-3]])
    comp = GridCompensation(x, y, z, g @ a.T + 0.01)
    p = np.array([[3.0, 1.0, -7.0], [25.0, 4.9, -0.1], [30.0, 5.0, 0.0]])
    np.testing.assert_allclose(comp.correction(p), p @ a.T + 0.01, atol=1e-15)
    outside = comp.correction(np.array([[-50.0, 2.0, -5.0]]))
    np.testing.assert_allclose(outside, comp.correction(np.array([[0.0, 2.0, -5.0]])))


# ------------------------------------------------------------------ closed loop, grid


@pytest.mark.parametrize(("which", "name", "tool"), [
    ("cmm", "grid.csv", (0.0, 0.0, 0.0)),
    ("cmm", "grid.json", (20.0, -15.0, -150.0)),
    ("machine-tool", "grid.json", (0.0, 0.0, -100.0)),
])
def test_closed_loop_grid_reduces_rms_by_80_percent(tmp_path: Path, which, name, tool) -> None:
    """The simulator's true components → grid export → loaded in the simulated controller →
    the reflector's RMS volumetric error over the volume drops by ≥ 80 %."""
    model = ErrorModel.default() if which == "cmm" else machine_tool_model()
    write_grid(make_input(model, tool_offset=tool), tmp_path)
    comp = load_compensation(tmp_path / name)
    sim = MachineSim(model=model, tool_offset=tool, compensation=comp)
    p = volume_points()
    before = model.error(p, np.asarray(tool))
    after = sim.reflector_at(p) - p - np.asarray(tool)
    reduction = 1.0 - rms(after) / rms(before)
    print(f"grid closed loop ({which}, {name}): RMS {rms(before) * 1e3:.3f} µm → "
          f"{rms(after) * 1e3:.4f} µm ({reduction:.2%} less), max "
          f"{np.max(np.linalg.norm(after, axis=1)) * 1e3:.4f} µm")
    assert reduction >= 0.80
    # and through the motion logic: the hook is applied where the machine stands
    target = [733.0, 421.0, -612.0]
    assert sim.command(1, 1, target, 500.0)
    for _ in range(1000):
        sim.tick(0.1)
    np.testing.assert_array_equal(sim.position, target)  # the scales report the nominal
    np.testing.assert_allclose(sim.reflector(), sim.reflector_at([target])[0], atol=0)
    assert np.linalg.norm(sim.reflector() - target - tool) < 0.2 * np.linalg.norm(
        model.error(np.array([target]), np.asarray(tool)))


def test_load_compensation_refusals(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"no ini-snippet.ini"):
        load_compensation(tmp_path)
    (tmp_path / "x.toml").write_text("")
    with pytest.raises(ValueError, match="expected a grid"):
        load_compensation(tmp_path / "x.toml")
    (tmp_path / "g.csv").write_text("x,y,z,dx,dy,dz\n0,0,0,0,0,0\n")
    with pytest.raises(ValueError, match="not a volmap-grid"):
        load_compensation(tmp_path / "g.csv")
    with pytest.raises(FileNotFoundError):
        load_compensation(tmp_path / "missing.json")


# ------------------------------------------------------------------ volmap sim --compensation


@pytest.fixture
def captured_world(monkeypatch: pytest.MonkeyPatch) -> list:
    """``volmap sim`` registered, stops at once; the World it builds is recorded."""
    worlds: list = []

    class Recording(drivers.sim.world.World):
        def __init__(self, **kw):
            super().__init__(**kw)
            worlds.append(self)

    monkeypatch.setattr(app.cli.sim, "_wait_until", lambda stop_requested: None)
    monkeypatch.setattr(drivers.sim.world, "World", Recording)
    return worlds


def run_sim(args: list[str], capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as info:
        main(["sim", "--machine-port", "0", "--tracker-port", "0", *args])
    out, err = capsys.readouterr()
    return int(info.value.code or 0), out, err


def test_sim_command_loads_compensation(tmp_path: Path, captured_world, capsys) -> None:
    write_grid(make_input(ErrorModel.default(), tool_offset=(0.0, 0.0, -150.0)), tmp_path)
    code, out, err = run_sim(["--compensation", str(tmp_path / "grid.json")], capsys)
    assert code == 0 and len(out.splitlines()) == 2
    assert "compensation active: grid" in err
    assert "warning: the grid is for tool offset" in err  # the reflector sits at 0, 0, 0
    machine = captured_world[0].machine
    assert isinstance(machine.compensation, GridCompensation)
    code, out, err = run_sim(["--compensation", str(tmp_path / "grid.json"),
                              "--tool-offset", "0,0,-150"], capsys)
    assert code == 0 and "warning" not in err


def test_sim_command_bad_compensation(tmp_path: Path, captured_world, capsys) -> None:
    (tmp_path / "bad.csv").write_text("# format: something else\nx,y\n")
    for path in (tmp_path / "bad.csv", tmp_path / "nothing.json"):
        code, out, err = run_sim(["--compensation", str(path)], capsys)
        assert code == 2 and out == ""
        assert len(err.splitlines()) == 1 and "--compensation" in err, err


# ------------------------------------------------------------------ ISG CSV


_ISG_NAME = re.compile(r"^(?:[XYZABC]|[XYZABC]0[XYZABC]|E[XYZABC][XYZABC]|P0[XYZ]|N0[XYZ])$")


def decimals_of(name: str) -> int:
    """The decimals an ISG CSV column holds: arguments (mm) to 0.1 µm, translations (mm) to
    1 nm, rotations (rad: the unit ISG documents) to 1 nrad — components.csv's resolution,
    below 1/20 of any component's u (0.01–1 µm, µrad)."""
    return 4 if len(name) == 1 else 9 if name[1] in "ABC" or name in ("C0Y", "B0Z", "A0Z") else 6


def parse_isg_csv(text: str) -> list[tuple[list[str], np.ndarray]]:
    """Blocks (header, records) of an ISG CSV parameter file by its documented rules: a header
    row names the columns, records below, white-space separated; ``//`` starts a comment row; a
    ``#`` row is a file break after which a new header follows. Identifiers must be ones the
    kernel supports and must not repeat within a header (ID 70468 / 70469)."""
    blocks: list[tuple[list[str], list[list[float]]]] = []
    header: list[str] | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line.startswith("//"):
            continue
        assert line, f"line {number}: empty row"
        if line == "#":
            header = None
            continue
        if header is None:
            header = line.split()
            assert all(_ISG_NAME.match(h) for h in header), f"line {number}: {header}"
            assert len(set(header)) == len(header), f"line {number}: repeated identifier"
            blocks.append((header, []))
            continue
        values = line.split()
        assert len(values) == len(header), f"line {number}: {len(values)} values"
        assert all(re.fullmatch(rf"-?\d+\.\d{{{decimals_of(h)}}}", v)
                   for h, v in zip(header, values, strict=True)), f"line {number}: {values}"
        blocks[-1][1].append([float(v) for v in values])
    return [(h, np.array(r)) for h, r in blocks]


@pytest.mark.parametrize("which", ["cmm", "machine-tool"])
def test_isg_csv_holds_iso_errors(tmp_path: Path, which: str) -> None:
    model = ErrorModel.default() if which == "cmm" else machine_tool_model()
    inp = make_input(model)
    files = write_isg(inp, tmp_path)
    assert [p.name for p in files] == ["volcomp.csv", "volcomp.lis", "hochlauf-snippet.lis"]
    blocks = parse_isg_csv((tmp_path / "volcomp.csv").read_text())
    header, rows = blocks[0]
    assert header == ["C0Y", "B0Z", "A0Z"] and rows.shape == (1, 3)
    # errors, not corrections: the squareness as DESIGN.md defines it, in rad
    # read back to half the last digit written (0.5 nrad, 0.5 nm)
    np.testing.assert_allclose(rows[0], [model.squareness[s] for s in ("EC0Y", "EB0Z", "EA0Z")],
                               rtol=0, atol=0.5e-9 * (1 + 1e-6))
    assert [b[0][0] for b in blocks[1:]] == ["X", "Y", "Z"]
    for header, rows in blocks[1:]:
        axis = header[0]
        assert header[1:] == [f"E{d}{axis}" for d in "XYZABC"]
        np.testing.assert_allclose(rows[:, 0], inp.positions(axis), atol=1e-4)
        for j, name in enumerate(header[1:], start=1):
            np.testing.assert_allclose(rows[:, j], model.component(name, rows[:, 0]), rtol=0,
                                       atol=0.5 * 10.0 ** -decimals_of(name) * (1 + 1e-6))
    records = sum(len(r) for _, r in blocks)
    lis = dict(line.split(None, 1) for line in (tmp_path / "volcomp.lis").read_text()
               .splitlines() if line and not line.startswith("#"))
    assert lis["file_format[0]"] == "ISG_CSV" and lis["file[0]"] == "volcomp.csv"
    assert lis["interpolation"] == "GRID"
    assert (lis["X"], lis["Y"], lis["Z"]) == ("1", "2", "3")
    if which == "cmm":
        assert (lis["chain"], lis["workpiece_axes"]) == ("YXZ", "0")
    else:
        assert (lis["chain"], lis["workpiece_axes"]) == ("XYZ", "2")
    stup = (tmp_path / "hochlauf-snippet.lis").read_text()
    assert f"vol_comp[0].max_records  {records}" in stup


@pytest.mark.parametrize("extrapolation", ["hold", "model"])
def test_isg_beyond_the_measured_range_holds_the_edge_and_says_so(tmp_path: Path,
                                                                  extrapolation: str) -> None:
    """Review 2, finding 10: beyond the map's measured range the ISG tables hold each
    component's value at the nearer measured edge (default, the grid's rule) or follow the
    model (``model``), and both files' comment rows say the range, the rule and which nodes
    are which. Truth: the simulator's components at the nodes, and at the edge as the kernel
    interpolates the map's nodes (linear, GRID)."""
    import dataclasses

    model = ErrorModel.default()
    rng = {"X": (150.0, 1350.0), "Y": (120.0, 1080.0), "Z": (-900.0, -100.0)}
    inp = dataclasses.replace(make_input(model), measured_range=rng)
    write_isg(inp, tmp_path, **({} if extrapolation == "hold" else {"extrapolation": "model"}))
    text = (tmp_path / "volcomp.csv").read_text()
    blocks = parse_isg_csv(text)
    for header, rows in blocks[1:]:
        axis = header[0]
        q = rows[:, 0]
        lo, hi = rng[axis]
        inside = (q >= lo) & (q <= hi)
        assert inside.any() and (~inside).any()
        for j, name in enumerate(header[1:], start=1):
            nodes = inp.positions(axis)
            truth = model.component(name, q)
            if extrapolation == "hold":
                at_edge = np.interp(np.clip(q, lo, hi), nodes, model.component(name, nodes))
                truth = np.where(inside, truth, at_edge)
            np.testing.assert_allclose(rows[:, j], truth, rtol=0,
                                       atol=0.5 * 10.0 ** -decimals_of(name) * (1 + 1e-6))
        if extrapolation == "hold":  # constant beyond each edge
            assert np.ptp(rows[q < lo, 1:], axis=0).max() == 0.0
            assert np.ptp(rows[q > hi, 1:], axis=0).max() == 0.0
    rule = ("each component holds its value at the measured edge (--extrapolation hold)"
            if extrapolation == "hold" else "the model's polynomial extrapolation")
    kind = "held" if extrapolation == "hold" else "extrapolated"
    for name, mark in (("volcomp.csv", "// "), ("volcomp.lis", "# ")):
        lines = (tmp_path / name).read_text().splitlines()
        assert any(line.startswith(f"{mark}measured range: X 150..1350, Y 120..1080, Z "
                                   "-900..-100 mm; beyond it: " + rule) for line in lines), name
        assert f"{mark}axis X nodes: measured 200..1300; {kind} 0..100, 1400..1500 mm" in text \
            if name == "volcomp.csv" else any(line.startswith(
                f"{mark}axis Z nodes: measured -900..-100; {kind} -1000..-950, -50..0 mm")
                for line in lines)


def test_isg_refusals(tmp_path: Path) -> None:
    model = ErrorModel.default()
    inp = make_input(model)
    with pytest.raises(ExportError, match="max_records"):
        write_isg(inp, tmp_path, max_records=10)
    bad = CompensationInput(inp.machine_name, inp.travel, inp.pitch, inp.tool_chain,
                            inp.work_chain, inp.components.assign(
                                value=np.where(inp.components.component == "EBY", np.inf,
                                               inp.components.value)),
                            inp.squareness, inp.volumetric)
    with pytest.raises(ExportError, match=r"EBY.*not finite"):
        write_isg(bad, tmp_path)
    huge = CompensationInput(inp.machine_name, inp.travel, inp.pitch, inp.tool_chain,
                             inp.work_chain, inp.components, {**inp.squareness, "EC0Y": 0.5},
                             inp.volumetric)
    with pytest.raises(ExportError, match=r"EC0Y.*beyond"):
        write_isg(huge, tmp_path)
    with pytest.raises(ExportError, match="axis_numbers"):
        write_isg(inp, tmp_path, axis_numbers={"X": 1, "Y": 2})
    assert list(tmp_path.iterdir()) == []
