"""Machine files, plans, grids, `volmap plan new` / `plan check` and the uncertainty prediction."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers_machines import VMC, paper_grid, paper_plan_text

from app import cli as cli_module
from app.adjustment import SolveOptions, adjust
from app.errors import InputError
from app.simulation import SEED000_STATIONS, seed000
from drivers.modbus_machine import ModbusMachine
from procedures.grid import perimeter
from procedures.machine import load_machine
from procedures.plan import load_plan
from procedures.predict import check_plan, estimate_duration, predict_uncertainty

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
MACHINE = EXAMPLES / "machine-cmm.toml"
PLAN = EXAMPLES / "plan-seed000.toml"

def run(capsys, *args: str) -> tuple[int, str, str]:
    """``volmap ARGS`` through the real entry point: (exit status, stdout, stderr)."""
    with pytest.raises(SystemExit) as exc:
        cli_module.main(list(args))
    out = capsys.readouterr()
    return int(exc.value.code), out.out, out.err


def edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    """A folder with copies of both examples."""
    shutil.copy(MACHINE, tmp_path / "machine-cmm.toml")
    shutil.copy(PLAN, tmp_path / "plan.toml")
    return tmp_path


def seed_plan(folder: Path, stations=SEED000_STATIONS, offsets: str = "") -> Path:
    """The seed-000 grid with one offset (the simulated experiment) at ``stations``."""
    text = paper_grid((folder / "plan.toml").read_text())
    text = text[: text.index("\n[[offsets]]")] + offsets + text[text.index("\n[measure]"):]
    text += "".join(f'\n[[stations]]\nid = "S{k + 1}"\nposition = [{x}, {y}, {z}]\n'
                    for k, (x, y, z) in enumerate(np.asarray(stations, float).tolist()))
    path = folder / "seed.toml"
    path.write_text(text)
    return path


# ---------------------------------------------------------------- examples and round trip


def test_example_files_load() -> None:
    machine = load_machine(MACHINE)
    assert machine.kind == "cmm" and machine.travel["X"] == (0.0, 1500.0)
    assert machine.tool_chain == ("Y", "X", "Z") and machine.work_chain == ()
    assert machine.reference == {"X": 0.0, "Y": 0.0, "Z": 0.0}
    assert machine.tolerances["volumetric_max_um"] == 15.0
    drv = ModbusMachine(**machine.modbus_kwargs())  # the controller section configures the driver
    assert (drv.port, drv.feed, drv.travel["z"]) == (5020, 50.0, (-1000.0, 0.0))

    plan = load_plan(PLAN)
    assert plan.machine_path == MACHINE
    assert [o.name for o in plan.offsets] == ["T1", "T2", "T3"]
    assert len(plan.points()) == 108 and len(plan.stops()) == 108
    assert plan.points()[0].id == "P1-01@T1"
    p = plan.points()[40]  # P1-05 with T2
    assert p.id == "P1-05@T2"
    assert p.nominal == pytest.approx(np.add(p.commanded, (100.0, 0.0, -100.0)))
    assert [s.point.offset for s in plan.stops("T2")] == ["T2"] * 36
    report = check_plan(plan)
    assert report.usable and report.stops == 540 and report.warnings == []


def test_plan_new_then_check_round_trip(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sub" / "new.toml"
    out.parent.mkdir()
    code, stdout, _ = run(capsys, "plan", "new", str(MACHINE), "-o", str(out))
    assert code == 0 and out.exists() and "plan check" in stdout
    plan = load_plan(out)
    assert plan.machine_path.resolve() == MACHINE.resolve()
    assert (len(plan.grid.planes), len(plan.grid.points), len(plan.offsets),
            len(plan.stations)) == (3, 36, 3, 5)
    assert len({s.position[2] for s in plan.stations}) == 5  # five different heights

    code, stdout, stderr = run(capsys, "plan", "check", str(out), "--json")
    report = json.loads(stdout)
    assert code == 0 and report["usable"] and report["solvable"], stderr
    assert report["stops"] == 5 * 3 * 36 and report["warnings"] == []
    assert 0 < report["predicted"]["u_median_mm"] <= report["predicted"]["u_max_mm"] < 0.005
    assert len(report["predicted"]["points"]) == 108

    before = out.read_text()
    code, _, stderr = run(capsys, "plan", "new", str(MACHINE), "-o", str(out))
    assert code == 2 and "--force" in stderr and out.read_text() == before
    code, _, _ = run(capsys, "plan", "new", str(MACHINE), "-o", str(out), "--force")
    assert code == 0
    assert [p.name for p in out.parent.iterdir()] == ["new.toml"]  # no temporary left




def test_plan_new_puts_the_tracker_on_a_moving_table(tmp_path: Path, capsys) -> None:
    """A machine tool whose table carries Y and X: the stations go on the table, in its frame
    (inside the X/Y travel, clear of the planned tool and reflector positions), at five
    heights, and the prediction of `plan check` solves the map with a finite u."""
    from procedures.predict import predict_map

    machine = tmp_path / "vmc.toml"
    machine.write_text(VMC, encoding="utf-8")
    out = tmp_path / "plan.toml"
    code, stdout, stderr = run(capsys, "plan", "new", str(machine), "-o", str(out))
    assert code == 0 and "on the table" in stdout, stderr
    assert "ON THE TABLE" in out.read_text(encoding="utf-8")
    plan = load_plan(out)
    xyz = np.array([s.position for s in plan.stations], dtype=float)
    assert len(set(xyz[:, 2])) == 5
    for a, (lo, hi) in zip("XY", (plan.machine.travel["X"], plan.machine.travel["Y"]),
                           strict=True):
        k = "XY".index(a)
        assert np.all((xyz[:, k] >= lo) & (xyz[:, k] <= hi))  # on the part the tool reaches
    reach = np.array([p.commanded for p in plan.points()] + [p.nominal for p in plan.points()])
    lo, hi = reach.min(axis=0), reach.max(axis=0)
    gap = np.max([lo[0] - xyz[:, 0], xyz[:, 0] - hi[0], lo[1] - xyz[:, 1], xyz[:, 1] - hi[1]],
                 axis=0)
    assert np.all(gap >= 50.0), gap  # neither the spindle nor a reflector comes over one
    code, stdout, stderr = run(capsys, "plan", "check", str(out), "--json")
    report = json.loads(stdout)
    assert code == 0 and report["usable"] and report["warnings"] == [], (stderr, report)
    for m in predict_map(plan):
        assert m.solvable, m
        assert np.isfinite(m.volumetric_u_max_mm) and 0 < m.volumetric_u_max_mm < 0.005, m
        assert all(np.isfinite(u) for u in m.squareness_u_rad.values())
    # a station moved under the grid is warned about
    text = out.read_text(encoding="utf-8")
    s5 = f"position = {_vec(xyz[4])}"
    assert text.count(s5) == 1
    moved = tmp_path / "moved.toml"
    moved.write_text(text.replace(s5, "position = [400.0, 200.0, -300.0]"), encoding="utf-8")
    warnings = check_plan(load_plan(moved)).warnings
    assert any("S5" in w and "may hit the tracker" in w for w in warnings), warnings


def _vec(v) -> str:
    from procedures.plan import _vec as vec

    return vec(list(v))


def test_plan_new_refuses_a_floor_tracker_for_a_moving_table(tmp_path: Path, capsys) -> None:
    machine = tmp_path / "vmc.toml"
    machine.write_text(VMC, encoding="utf-8")
    out = tmp_path / "plan.toml"
    code, _, stderr = run(capsys, "plan", "new", str(machine), "-o", str(out),
                          "--tracker-on", "floor")
    assert code == 2 and stderr.count("\n") == 1 and "work_chain" in stderr, stderr
    assert "Traceback" not in stderr and not out.exists()


def test_plan_new_for_a_cmm_beside_or_on_its_table(tmp_path: Path, capsys) -> None:
    """A bridge CMM (fixed table): beside it by default (outside the travel), on its table
    with --tracker-on table; both solvable by the prediction."""
    from procedures.predict import predict_map

    for where in ("floor", "table"):
        out = tmp_path / f"{where}.toml"
        code, _, stderr = run(capsys, "plan", "new", str(MACHINE), "-o", str(out),
                                   *(["--tracker-on", "table"] if where == "table" else []))
        assert code == 0, stderr
        plan = load_plan(out)
        inside = [plan.machine.outside_travel(s.position) is None for s in plan.stations]
        assert not any(inside) if where == "floor" else all(inside), (where, inside)
        assert all(m.solvable and np.isfinite(m.volumetric_u_max_mm) for m in predict_map(plan))


def test_plan_check_text_output(capsys) -> None:
    code, stdout, _ = run(capsys, "plan", "check", str(PLAN))
    assert code == 0
    assert "stops: 540 (108 per station)" in stdout and "plan is usable" in stdout
    assert "predicted 1-sigma" in stdout


# ---------------------------------------------------------------- grids


def test_perimeter_reproduces_the_seed000_points(folder: Path) -> None:
    sim = seed000()
    plan = load_plan(seed_plan(folder))
    points = plan.points()
    assert [p.id for p in points] == sim.point_ids
    np.testing.assert_allclose([p.commanded for p in points], sim.commanded, atol=1e-9)
    first = perimeter((600.498, 1200.498), (550.831, 850.831), 12)
    np.testing.assert_allclose(first, sim.commanded[:12, :2], atol=1e-9)


def test_perimeter_splits_sides_into_equal_steps() -> None:
    xy = np.array(perimeter((0.0, 400.0), (0.0, 400.0), 8))
    assert xy.tolist() == [[0, 0], [200, 0], [400, 0], [400, 200], [400, 400], [200, 400],
                           [0, 400], [0, 200]]
    corners = {(0.0, 0.0), (900.0, 0.0), (900.0, 300.0), (0.0, 300.0)}
    assert corners <= set(perimeter((0.0, 900.0), (0.0, 300.0), 10))


def grid_plan(folder: Path, grid: str) -> Path:
    text = (folder / "plan.toml").read_text()
    start, end = text.index("\n[grid]"), text.index("\n# Reflector")
    path = folder / "grid.toml"
    path.write_text(text[:start] + "\n" + grid + "\n" + text[end:])
    return path


def test_rectangular_line_and_list_patterns(folder: Path) -> None:
    rect = load_plan(grid_plan(folder, '[grid]\npattern = "rectangular"\nplanes = [-100.0]\n'
                                       'x = [100.0, 500.0]\ny = [100.0, 300.0]\nnx = 3\nny = 2'))
    assert [g.xyz[:2] for g in rect.grid.points] == [(100, 100), (300, 100), (500, 100),
                                                     (500, 300), (300, 300), (100, 300)]
    line = load_plan(grid_plan(folder, '[grid]\npattern = "line"\naxis = "Y"\nfrom = 100.0\n'
                                       'to = 1000.0\ncount = 4\nplanes = {count = 2, from = '
                                       '-200.0, to = -600.0}\nat = { X = 700.0 }'))
    assert [g.id for g in line.grid.points][3:5] == ["P1-04", "P2-01"]
    assert [g.xyz for g in line.grid.points][2:5] == [(700, 700, -200), (700, 1000, -200),
                                                      (700, 100, -600)]
    vertical = load_plan(grid_plan(folder, '[grid]\npattern = "line"\naxis = "Z"\nfrom = -50.0\n'
                                           'to = -950.0\ncount = 4\nat = { X = 700.0, Y = 600.0 }'))
    assert [g.xyz for g in vertical.grid.points] == [(700, 600, z) for z in (-50, -350, -650, -950)]
    listed = load_plan(grid_plan(folder, '[grid]\npattern = "list"\npoints = [[1.0, 2.0, -3.0], '
                                         '[4.0, 5.0, -6.0]]'))
    assert [(g.id, g.xyz) for g in listed.grid.points] == [("P1-01", (1, 2, -3)),
                                                           ("P1-02", (4, 5, -6))]


# ---------------------------------------------------------------- stops and duration


def test_stops_repeats_approach_and_duration(folder: Path) -> None:
    text = (folder / "plan.toml").read_text()
    text = edit(text, "repeats = 1 ", "repeats = 2 ")
    text = edit(text, 'approach = "direct" ', 'approach = "positive" ')
    (folder / "plan.toml").write_text(text)
    plan = load_plan(grid_plan(folder, '[grid]\npattern = "list"\npoints = [[100.0, 100.0, '
                                       '-100.0], [400.0, 500.0, -100.0]]'))
    stops = plan.stops("T1")
    assert [(s.index, s.point.id, s.repeat) for s in stops] == [
        (1, "P1-01@T1", 1), (2, "P1-02@T1", 1), (3, "P1-01@T1", 2), (4, "P1-02@T1", 2)]
    assert stops[1].pre == (398.0, 498.0, -102.0) and stops[1].target == (400.0, 500.0, -100.0)
    assert len({s.key for s in plan.stops()}) == 12
    # one station: reference (0, 0, 0) -> pre -> target, then 11 moves target -> pre -> target
    d = estimate_duration(plan, 1)
    approach = np.sqrt(3 * 2.0**2)
    first = np.linalg.norm([98.0, 98.0, -102.0]) + approach
    to_p2 = np.linalg.norm([298.0, 398.0, -2.0]) + approach  # P1-01 -> pre of P1-02
    to_p1 = np.linalg.norm([-302.0, -402.0, -2.0]) + approach  # P1-02 -> pre of P1-01
    assert d.path_mm == pytest.approx(first + 6 * to_p2 + 5 * to_p1)
    assert d.move_s == pytest.approx(d.path_mm / 50.0)
    assert d.settle_s == pytest.approx(12 * 2.0) and d.measure_s == pytest.approx(12 * 10 * 0.1)
    two = estimate_duration(plan, 2)  # the second station starts where the first ended
    assert two.path_mm == pytest.approx(2 * d.path_mm - first + to_p1)
    assert two.total_s == pytest.approx(two.move_s + 2 * (d.settle_s + d.measure_s))


# ---------------------------------------------------------------- refusals

MACHINE_CASES = [
    ("min = 0.0\nmax = 1500.0", "min = 1600.0\nmax = 1500.0", "axes.X.min", "less than max"),
    ("pitch = 50.0", "pitch = 50.0\npich = 5.0", "axes.Z.pich", "unknown key"),
    ("pitch = 50.0", "pitch = 0", "axes.Z.pitch", "positive"),
    ('tool_chain = ["Y", "X", "Z"]', 'tool_chain = ["Y", "X", "W"]', "kinematics.tool_chain",
     "'W'"),
    ('work_chain = []', 'work_chain = ["X"]', "kinematics.tool_chain", "exactly once"),
    ("reference = { X = 0.0,", "reference = { X = -5.0,", "kinematics.reference.X",
     "outside the travel"),
    ('kind = "cmm"', 'kind = "lathe"', "machine.kind", "'machine-tool'"),
    ("port = 5020", 'port = "5020"', "controller.port", "integer"),
    ("feed = 50.0 ", "feed = true ", "controller.feed", "number"),
    # session 10: an inf time estimate, round() of it an OverflowError traceback (plan check)
    ("feed = 50.0 ", "feed = 1e-320 ", "controller.feed", "at least 0.001, not 9.99989e-321"),
    ("feed = 50.0 ", "feed = 1e308 ", "controller.feed", "at most 100000 (100 m/s)"),
    ("pitch = 50.0", "pitch = 1e-320", "axes.Z.pitch", "more than 1e308 compensation nodes"),
    ("[axes.Y]", "[axes.Q]", "axes.Q", "unknown axis"),
    ('[machine]\nname = "Bridge CMM 15-12-10"', '[machine]\nnmae = "x"', "machine.name",
     "missing"),
]


@pytest.mark.parametrize(("old", "new", "key", "words"), MACHINE_CASES)
def test_machine_file_refusals_name_file_and_key(folder: Path, old, new, key, words) -> None:
    path = folder / "machine-cmm.toml"
    path.write_text(edit(path.read_text(), old, new))
    with pytest.raises(InputError) as exc:
        load_plan(folder / "plan.toml")
    assert exc.value.path == str(path)
    assert f"{key}:" in str(exc.value) and words in str(exc.value)


PLAN_CASES = [
    ("x = [150.0, 1350.0]", "x = [150.0, 1600.0]", "grid.x",
     "P1-05 X = 1600 mm is outside the travel [0, 1500]"),
    ("planes = [-100.0, -500.0, -900.0]", "planes = [-100.0, -500.0, -1050.0]",
     "grid.planes", "P3-01 Z = -1050 mm is outside the travel"),
    ("planes = [-100.0, -500.0, -900.0]", "planes = []", "grid.planes", "empty"),
    ('[grid]\npattern = "perimeter"', '[grid]\npattern = "spiral"', "grid.pattern",
     "'perimeter'"),
    ("points = 12 ", "points = 11 ", "grid.points", "even"),
    ("points = 12 ", "points = 12\nnx = 3 ", "grid.nx", "unknown key"),
    ('id = "S2"', 'id = "S1"', "stations[2].id", "duplicate station id 'S1'"),
    ('machine = "machine-cmm.toml"', 'machine = "missing.toml"', "machine", "does not exist"),
    ("samples = 10 ", "samples = 0 ", "measure.samples", "at least 1"),
    # passed plan check and then failed in run (the tracker protocol's limit)
    ("samples = 10 ", "samples = 200000 ", "measure.samples", "at most 100000"),
    ("settle_s = 2.0 ", "settle_s = nan ", "measure.settle_s", "finite"),
    ("repeats = 1 ", "repeat = 1 ", "measure.repeat", "unknown key"),
    ('approach = "direct"', 'approach = "sideways"', "measure.approach", "'positive'"),
    ("t = [100.0, 0.0, -100.0]", "t = [100.0, 0.0]", "offsets[2].t", "3 numbers"),
    ('name = "T3"', 'name = "T2"', "offsets[3].name", "twice"),
    ("std_limit_mm = 0.002 ", "std_limit_mm = 0.002\ncolour = 1 ", "measure.colour",
     "unknown key"),
]


@pytest.mark.parametrize(("old", "new", "key", "words"), PLAN_CASES)
def test_plan_refusals_name_file_key_and_line(folder: Path, old, new, key, words) -> None:
    path = folder / "plan.toml"
    path.write_text(edit(path.read_text(), old, new))
    with pytest.raises(InputError) as exc:
        load_plan(path)
    message = str(exc.value)
    assert exc.value.path == str(path) and f"{key}:" in message and words in message
    assert exc.value.line is not None
    line = path.read_text().splitlines()[exc.value.line - 1]
    assert key.split(".")[-1].split("[")[0] in line or line.startswith("[")


def test_approach_outside_travel_is_refused(folder: Path) -> None:
    path = grid_plan(folder, '[grid]\npattern = "list"\npoints = [[0.0, 100.0, -100.0]]')
    path.write_text(edit(path.read_text(), 'approach = "direct"', 'approach = "positive"'))
    with pytest.raises(InputError, match=r"measure\.approach_mm: .*P1-01 starts at X = -2 mm"):
        load_plan(path)


def test_same_nominal_position_twice_is_refused(folder: Path) -> None:
    path = folder / "plan.toml"
    path.write_text(edit(path.read_text(), "t = [100.0, 0.0, -100.0]", "t = [400.0, 0.0, -100.0]"))
    with pytest.raises(InputError, match=r"offsets\[2\]\.t: points P1-02@T1 and P1-01@T2"):
        load_plan(path)


def test_toml_syntax_error_gives_the_line(folder: Path, capsys) -> None:
    path = folder / "plan.toml"
    text = path.read_text()
    path.write_text(edit(text, "samples = 10 ", "samples = 10 10 "))
    code, _, stderr = run(capsys, "plan", "check", str(path))
    line = text[: text.index("samples = 10 ")].count("\n") + 1
    assert code == 2 and f"plan.toml, line {line}: not valid TOML" in stderr
    assert len(stderr.strip().splitlines()) == 1


def test_bad_file_exits_2_with_one_line(folder: Path, capsys) -> None:
    path = folder / "plan.toml"
    path.write_text(edit(path.read_text(), "x = [150.0, 1350.0]", "x = [150.0, 1600.0]"))
    code, stdout, stderr = run(capsys, "plan", "check", str(path), "--json")
    assert code == 2 and stdout == ""
    assert stderr.startswith(f"volmap: error: {path}, line ") and "grid.x" in stderr


# ---------------------------------------------------------------- prediction


def test_prediction_agrees_with_solving_the_simulated_seed000(folder: Path) -> None:
    plan = load_plan(seed_plan(folder))
    predicted = predict_uncertainty(plan)
    sim = seed000()
    solved = adjust(sim.network(), SolveOptions(sigma_offset=1e-4, sigma_ppm=0.15))
    assert predicted.point_ids == sim.point_ids
    # the same geometry and instrument σ: the a-priori covariance differs only by where it is
    # linearized (nominal vs the simulated truth, µm to mm over ~1 m ranges: ~1e-4 relative,
    # measured 1.0000–1.0003), so every point's u must agree within 1 %
    assert solved.covariance_scale == 1.0  # the global test passed: u is the a-priori one
    ratio = predicted.u / solved.point_uncertainty
    np.testing.assert_allclose(ratio, 1.0, rtol=0.01)
    assert predicted.u_max == pytest.approx(solved.point_uncertainty[:, 3].max(), rel=0.01)


def test_prediction_agrees_with_solving_what_the_run_measured(demo_run) -> None:
    """The demo's plan (5 stations, 3 reflector offsets) predicted, and the demo's session (540
    readings made by the real run engine on the simulators) solved: the run re-homes at every
    reflector change, 15 dead-path segments, and the prediction must count them as the run does.
    The seed-000 test above cannot see this: one offset is one segment per station either way
    (counting one per station here predicted 338 unknowns and u 0.505/0.972 µm median/max
    against the solve's 354 and 0.536/0.995 µm: ratios down to 0.94)."""
    from app.session import session_to_table

    out = demo_run(1).out
    plan = load_plan(out / "plan.toml")
    check = check_plan(plan)
    table = session_to_table(out / "session.h5")
    solved = adjust(table.to_network(relative=True),
                    SolveOptions(sigma_offset=plan.measure.sigma_offset_mm,
                                 sigma_ppm=plan.measure.sigma_ppm))
    summary = solved.summary()
    s = check.solvability
    assert (s.observations, s.unknowns, s.segments, s.redundancy) == (
        summary["observations"], summary["unknowns"], summary["segments"],
        summary["redundancy"]) == (540, 354, 15, 192)
    assert solved.covariance_scale == 1.0  # the global test passed: u is the a-priori one
    predicted = check.prediction
    order = [predicted.point_ids.index(p) for p in solved.network.point_ids]
    # linearized at nominal vs at the adjusted points (µm against ~1 m ranges): within 1 %
    ratio = predicted.u[order] / solved.point_uncertainty
    np.testing.assert_allclose(ratio, 1.0, rtol=0.01)
    assert predicted.u_max == pytest.approx(solved.point_uncertainty[:, 3].max(), rel=0.01)


def test_coplanar_stations_exit_1_naming_them(folder: Path, capsys) -> None:
    flat = SEED000_STATIONS.copy()
    flat[:, 2] = -1100.0  # all at one height
    path = seed_plan(folder, flat)
    code, stdout, stderr = run(capsys, "plan", "check", str(path), "--json")
    report = json.loads(stdout)
    assert code == 1 and not report["usable"] and report["predicted"] is None
    assert "S1, S2, S3, S4, S5" in report["problems"][0] and "one height" in report["problems"][0]
    assert "S1, S2, S3, S4, S5" in stderr and len(stderr.strip().splitlines()) == 1

    tilted = SEED000_STATIONS.copy()
    tilted[:, 2] = -900.0 - 0.2 * tilted[:, 0] + 0.1 * tilted[:, 1]  # one sloping plane
    code, _, stderr = run(capsys, "plan", "check", str(seed_plan(folder, tilted)))
    assert code == 1 and "S1, S2, S3, S4, S5" in stderr and "one plane" in stderr


def test_nearly_coplanar_stations_are_warned_about(folder: Path) -> None:
    weak = SEED000_STATIONS.copy()
    weak[:, 2] = -1100.0 + np.array([20.0, -20.0, 20.0, -20.0, 0.0])
    report = check_plan(load_plan(seed_plan(folder, weak)))
    assert report.prediction is not None  # adjusted: warnings, not a problem of the stations
    assert any("nearly in one plane" in w for w in report.warnings)
    assert any("one height" in w for w in report.warnings)


def test_unsolvable_plan_exits_1(folder: Path, capsys) -> None:
    path = grid_plan(folder, '[grid]\npattern = "list"\npoints = [[100.0, 100.0, -100.0]]')
    code, stdout, stderr = run(capsys, "plan", "check", str(path), "--json")
    report = json.loads(stdout)
    assert code == 1 and report["solvable"] is False and "not solvable" in stderr


def test_no_stations_assumes_the_minimum_and_predicts_nothing(folder: Path) -> None:
    text = (folder / "plan.toml").read_text()
    text = text[: text.index("[[stations]]")] + text[text.index("# How every stop"):]
    path = folder / "plan.toml"
    path.write_text(text)
    report = check_plan(load_plan(path)).to_dict()
    assert report["station_ids"] == [] and report["stations"] == 4
    assert report["stops"] == 4 * 108 and report["predicted"] is None and report["solvable"]
    assert any("no stations planned" in w for w in report["warnings"])


def test_tolerance_and_offset_warnings(folder: Path) -> None:
    machine = folder / "machine-cmm.toml"
    machine.write_text(edit(machine.read_text(), "volumetric_max_um = 15.0",
                            "volumetric_max_um = 15.0\nuncertainty_max_um = 0.2"))
    report = check_plan(load_plan(folder / "plan.toml"))
    assert report.usable  # the map's u 0.58 µm: above the 1σ limit, U well inside 15 µm
    warned = [w for w in report.warnings if "from tolerances.uncertainty_max_um" in w]
    assert len(warned) == 1 and "predicted volumetric u (tool offset 0, measured region" in \
        warned[0] and "exceeds 0.20 µm" in warned[0], report.warnings
    report = check_plan(load_plan(seed_plan(folder)))
    assert any("only 1 reflector offset" in w for w in report.warnings)


# ---------------------------------------------------------------- can the map decide?


def paper_plan(folder: Path) -> Path:
    """helpers_machines.paper_plan_text of the example plan, written to ``folder``."""
    path = folder / "paper.toml"
    path.write_text(paper_plan_text((folder / "plan.toml").read_text()))
    return path


def verdict_u(report: dict) -> tuple[float, dict]:
    """The two-step map's predicted verdict u (µm) and squareness u (µrad) of a --json report."""
    two = report["predicted_map"]["methods"][0]
    assert two["method"] == "two-step" and two["solvable"]
    return two["verdict_u_mm"] * 1e3, {k: v * 1e6 for k, v in two["squareness_u_rad"].items()}


def test_a_plan_whose_map_cannot_decide_is_a_problem(folder: Path, capsys) -> None:
    """Review finding 1: the seed-000 experiment's grid on this 1500 × 1200 × 1000 mm machine
    predicts a map u far above the tolerances; plan check says it cannot prove conformance
    (exit 1), where it used to say "plan is usable"."""
    code, stdout, stderr = run(capsys, "plan", "check", str(paper_plan(folder)), "--json")
    report = json.loads(stdout)
    u, sq = verdict_u(report)
    assert code == 1 and not report["usable"]
    assert 100.0 < u < 200.0 and all(v > 10.0 for v in sq.values()), (u, sq)  # 148; 33..116
    vol = [p for p in report["problems"] if p.startswith("predicted volumetric u")]
    assert len(vol) == 1 and f"U = 2u = {2 * u:.3g} µm exceeds the tolerance " \
        "volumetric_max_um = 15 µm" in vol[0] and "cannot prove conformance" in vol[0]
    for name in ("EC0Y", "EB0Z", "EA0Z"):
        assert sum(p.startswith(f"predicted {name} u") and "squareness_urad = 20 µrad" in p
                   for p in report["problems"]) == 1, report["problems"]
    assert stderr.startswith("volmap: error: ") and "plan is not usable: predicted " \
        "volumetric u" in stderr and stderr.count("\n") == 1
    # the example plan (the same pattern over the travel): usable, nothing to warn about
    code, stdout, stderr = run(capsys, "plan", "check", str(folder / "plan.toml"))
    assert code == 0 and "plan is usable" in stdout and "warning" not in stdout, stdout
    assert "the verdict's u (two-step map): volumetric (tool offset 0, measured region, " \
        "worst direction) u (noise only) 0.578 µm (U = 2u 1.157 µm)" in stdout


@pytest.mark.parametrize("side", ["inside", "outside"])
def test_map_u_against_the_tolerance_from_both_sides(folder: Path, capsys, side) -> None:
    """Tolerances placed 1 % either side of the predicted U = 2u: the volumetric one and EA0Z's
    own (``EA0Z_urad``, ahead of ``squareness_urad``), one inside and one outside at a time, so
    that each check is seen deciding on its own."""
    _, stdout, _ = run(capsys, "plan", "check", str(folder / "plan.toml"), "--json")
    u, sq = verdict_u(json.loads(stdout))
    vol, ea = (1.01, 0.99) if side == "inside" else (0.99, 1.01)
    machine = folder / "machine-cmm.toml"
    machine.write_text(edit(machine.read_text(), "volumetric_max_um = 15.0",
                            f"volumetric_max_um = {2 * u * vol!r}\n"
                            f"EA0Z_urad = {2 * sq['EA0Z'] * ea!r}"))
    code, stdout, stderr = run(capsys, "plan", "check", str(folder / "plan.toml"), "--json")
    report = json.loads(stdout)
    assert code == 1 and len(report["problems"]) == 1, report
    problem = report["problems"][0]
    if side == "inside":  # the volumetric U fits (a warning: above a quarter), EA0Z's not
        assert problem.startswith("predicted EA0Z u") and "EA0Z_urad" in problem
        assert any(w.startswith("predicted volumetric u") for w in report["warnings"])
    else:
        assert problem.startswith("predicted volumetric u") and "volumetric_max_um" in problem
        assert any(w.startswith("predicted EA0Z u") and "EA0Z_urad / 8" in w
                   for w in report["warnings"])
    assert "plan is not usable" in stderr


def test_the_predicted_verdict_u_is_the_map_a_run_gets(folder: Path) -> None:
    """Independent of the prediction's own arithmetic: (1) its region and worst node against a
    dense evaluation of the predicted map's covariance over the box of the commanded positions;
    (2) a simulated measurement of the plan (a perfect machine, the plan's instrument σ as
    noise), adjusted and identified at degree 4 as ``volmap map`` does: the largest 1σ of that
    map in the predicted direction at the predicted node, and the u of its verdict
    (``volumetric_with_u`` over the measured region, the report's), within 1 % of (below) the
    prediction (linearized at nominal vs at the noisy solution: ~1e-4 apart)."""
    import dataclasses

    from app.errormap.identify import identify
    from app.errormap.information import point_information
    from app.errormap.model import FRAME, design
    from app.errormap.volumetric import volumetric_with_u
    from procedures.calibration import layout
    from procedures.predict import _noise_free, predict_map

    plan = load_plan(paper_plan(folder))
    lay = layout(plan)
    two = predict_map(plan, lay=lay)[0]
    commanded = lay.commanded
    net = _noise_free(plan, lay)
    options = SolveOptions(sigma_offset=plan.measure.sigma_offset_mm,
                           sigma_ppm=plan.measure.sigma_ppm)
    sigma = options.sigma_offset + options.sigma_ppm * 1e-6 * net.observed
    rng = np.random.default_rng(20261222)
    noisy = dataclasses.replace(net, observed=net.observed
                                + sigma * rng.standard_normal(len(sigma)))
    res = adjust(noisy, options)
    m = identify(two_kinematics(plan), commanded, lay.t, res.correction, res.cov_points, 4,
                 point_information(res))
    use = [j for j, q in enumerate(m.params) if q.name not in FRAME]
    C = m.cov[np.ix_(use, use)]

    def sigma3(p):
        A = design(m.kinematics, [m.params[j] for j in use], p, np.zeros_like(p))
        return np.einsum("nij,jk,nlk->nil", A, C, A)

    lo, hi = commanded.min(axis=0), commanded.max(axis=0)
    dense = np.stack(np.meshgrid(*[np.linspace(a, b, 25) for a, b in zip(lo, hi, strict=True)],
                                 indexing="ij"), axis=-1).reshape(-1, 3)
    worst = np.sqrt(np.linalg.eigvalsh(sigma3(dense))[:, -1])
    at = np.array(two.verdict_u_at_mm)
    assert np.all((at >= lo - 1e-9) & (at <= hi + 1e-9))
    # the nodes (pitch lines and the bounds) find the largest u of the dense grid to 1 %
    assert two.verdict_u_mm == pytest.approx(worst.max(), rel=0.01)
    w = np.linalg.eigvalsh(sigma3(at[None, :])[0])
    assert np.sqrt(w[-1]) == pytest.approx(two.verdict_u_mm, rel=0.01)
    region = {a: (float(lo[i]), float(hi[i])) for i, a in enumerate("XYZ")}
    found = volumetric_with_u(m, dict(plan.machine.pitch), region)
    assert m.cov_scale == 1.0 and found["u_max_um"] <= two.verdict_u_mm * 1e3 * 1.01
    assert found["u_max_um"] > 0.5 * two.verdict_u_mm * 1e3  # 140 of 148 µm (finding 1)


def two_kinematics(plan):
    """The error-model kinematics of the plan's machine (as procedures.predict builds them)."""
    from app.errormap.model import AXES, Kinematics

    mach = plan.machine
    return Kinematics(tuple(mach.tool_chain), tuple(mach.work_chain),
                      {a: tuple(mach.travel[a]) for a in AXES},
                      tuple(mach.reference[a] for a in AXES))


# ---------------------------------------------------------------- the stated Type B terms


def _type_b_plan(folder: Path, demo: Path, temperature: float | None = 23.0,
                 scale_u_ppm: float | None = 0.2, centring_um: float | None = None) -> Path:
    """The demo's plan and machine file with the scales' expansion (11.5 ± 1.0 ppm/K), the
    machine's temperature (± 0.2 K) and the tracker's scale u, as review 2 finding 6 had them,
    and a centring u of the reflector T1 (None: not stated)."""
    machine = (demo / "machine.toml").read_text()
    # the demo's machine file states its simulated scales' 11.5 ± 1.0 ppm/K already
    assert "expansion_ppm_per_k = 11.5\nexpansion_u_ppm_per_k = 1.0\n" in machine
    (folder / "machine.toml").write_text(machine)
    text = (demo / "plan.toml").read_text()
    # the demo's plan states the simulated tracker's scale u (0.15 ppm), its simulated
    # certificate and no temperature (its run records the simulator's): take its [tracker] (the
    # plan's last table) out, the test states its own
    text, cut, tracker = text.partition("\n[tracker]\n")
    assert cut and tracker.endswith("scale_u_ppm = 0.15\n") and "[" not in tracker
    text += "\n"
    assert "[conditions]" not in text and "[tracker]" not in text
    if centring_um is not None:
        text = edit(text, 't = [0.0, 0.0, -100.0]\n',
                    f't = [0.0, 0.0, -100.0]\ncentring_u_um = {centring_um!r}\n')
    if temperature is not None:
        text += (f"\n[conditions]\nmachine_temperature_c = {temperature!r}\n"
                 "machine_temperature_u_c = 0.2\n")
    if scale_u_ppm is not None:
        text += f"\n[tracker]\nscale_u_ppm = {scale_u_ppm!r}\n"
    (folder / "plan.toml").write_text(text)
    return folder / "plan.toml"


@pytest.mark.parametrize("terms", [{"temperature": 23.0, "scale_u_ppm": 0.2},
                                   {"temperature": None, "scale_u_ppm": 2.0,
                                    "centring_um": 2.0}], ids=["thermal", "scale+centring"])
def test_the_predicted_type_b_u_is_what_the_map_of_the_run_carries(demo_run, tmp_path,
                                                                   terms) -> None:
    """Review 2, finding 6 (and issue 16: the prediction held to what the map of the same plan
    reports): the demo's run (540 readings of the simulators) with the plan stating 23.0 ±
    0.2 °C, the machine file 11.5 ± 1.0 ppm/K and the tracker 0.2 ppm (the thermal term
    dominates), or the tracker 2 ppm and T1's centring 2 µm, solved and mapped by ``volmap
    map`` (its own re-solving of every Type B term). The prediction's verdict u (the largest u
    in the worst direction over the measured region) against the same figure of that map:
    within 2 % (linearized at nominal vs at the run's solution: measured 7.400 vs 7.400 µm and
    3.56 vs 3.56 µm); the noise alone is 0.578 µm, so leaving out a term or a factor of it
    fails it (planted: the thermal term left out, the scale's ppm × 3, the centring not added).
    The verdict's own u (at the max, in its direction) is at most the prediction and most of it
    (6.47 of 7.40 µm)."""
    from app.errormap.io import read_model
    from app.errormap.volumetric import largest_u
    from app.journal import Journal, read_journal
    from app.session import build_session
    from tests.test_run import volmap

    demo = demo_run(1).out
    plan = load_plan(_type_b_plan(tmp_path, demo, **terms))
    check = check_plan(plan)
    two = check.map_prediction[0]
    assert two.method == "two-step" and two.solvable
    stated = check.to_dict()["predicted_map"]["type_b"]["included"]
    assert ("reflector centring up to 2 µm" in stated) == ("centring_um" in terms), stated
    session = tmp_path / "session.h5"  # the run's readings with these files as the run's own
    # without the temperatures the demo's run recorded (the simulator's 20 °C, which the map
    # prefers to a plan's [conditions]): the map takes the plan's stated 23.0 ± 0.2 °C
    records = [r for r in read_journal(Journal.journal_path(demo / "session.h5"))
               if r.get("kind") not in ("machine_temperature", "machine_temperature_source")]
    build_session(records, session, (tmp_path / "machine.toml").read_text(),
                  (tmp_path / "plan.toml").read_text())
    assert volmap("solve", session) == 0
    assert volmap("map", session, "--degree", "4", "--out", tmp_path / "map") == 0
    summary = json.loads((tmp_path / "map" / "summary.json").read_text())
    assert summary["adjustment"]["covariance_scale"] == 1.0 and summary["fit"][
        "residuals_explained"]  # no scaling by the data: u is the propagated one
    assert summary["scale_type_b"]["propagated"] and ("centring_um" not in terms or summary[
        "centring"]["propagated"])
    if terms["temperature"] is not None:  # the plan's temperature, as the prediction's
        assert summary["thermal"]["propagated"] and summary["thermal"][
            "temperature_source"]["kind"] == "plan"
    else:
        assert "propagated" not in summary.get("thermal", {})
    m, data = read_model(tmp_path / "map" / "model.json")
    region = {a: tuple(v) for a, v in data["measured_range_mm"].items()}
    found, _ = largest_u(m, data["kinematics"]["pitch"], region)
    print(f"\npredicted {two.verdict_u_mm * 1e3:.3f} µm (noise {two.verdict_u_noise_mm * 1e3:.3f}"
          f"), the map's {found * 1e3:.3f} µm, its verdict's "
          f"{summary['volumetric_mm']['grid_u_max_measured_region'] * 1e3:.3f} µm")
    assert two.verdict_u_mm == pytest.approx(found, rel=0.02)
    assert two.verdict_u_mm > 5 * two.verdict_u_noise_mm
    assert two.verdict_u_noise_mm * 1e3 == pytest.approx(0.578, abs=5e-4)
    verdict_u = summary["volumetric_mm"]["grid_u_max_measured_region"]
    assert 0.5 * two.verdict_u_mm < verdict_u <= two.verdict_u_mm * 1.02


def test_plan_check_says_noise_only_with_type_b_and_what_it_excludes(demo_run, tmp_path,
                                                                     capsys) -> None:
    """Finding 6: the printed u says "noise only" and, with the stated terms, the total the
    map will carry; the uncertainty warning and the problem rule take the total (23 °C:
    U 14.8 of 15 µm, a warning; 25 °C: (T − 20) u(α) = 5 ppm, U beyond the tolerance, exit
    1); without [conditions] the output says the prediction excludes the temperature."""
    demo = demo_run(1).out
    code, stdout, _ = run(capsys, "plan", "check", str(_type_b_plan(tmp_path, demo)), "--json")
    report = json.loads(stdout)
    u, _ = verdict_u(report)
    two = report["predicted_map"]["methods"][0]
    noise = two["verdict_u_noise_mm"] * 1e3
    assert code == 0 and 15.0 / 8 < u < 7.5 and noise == pytest.approx(0.578, abs=5e-4)
    assert report["predicted_map"]["type_b"] == {
        "included": ["tracker scale 0.2 ppm",
                     "machine temperature 23 ± 0.2 °C with expansion 11.5 ± 1 ppm/K"],
        "excluded": ["the reflector centring (no [[offsets]] centring_u_um)"]}
    warned = [w for w in report["warnings"] if w.startswith("predicted volumetric u")]
    assert len(warned) == 1 and "with the stated Type B terms: tracker scale 0.2 ppm" in \
        warned[0] and f"= {u:.2f} µm exceeds 1.88 µm" in warned[0]
    code, stdout, _ = run(capsys, "plan", "check", str(tmp_path / "plan.toml"))
    assert code == 0 and (f"u (noise only) {noise:.3f} µm; with the stated Type B terms "
                          "(tracker scale 0.2 ppm, machine temperature 23 ± 0.2 °C with "
                          f"expansion 11.5 ± 1 ppm/K) {u:.3f} µm (U = 2u {2 * u:.3f} µm)"
                          in stdout), stdout
    assert "the predicted u excludes the reflector centring (no [[offsets]] centring_u_um)" \
        in stdout and "excludes the machine temperature" not in stdout
    # (the Type B note; the certificate's line says its own: tests/test_tracker_calibration.py)
    assert "the verdict proves no length" not in stdout
    code, stdout, stderr = run(capsys, "plan", "check",
                               str(_type_b_plan(tmp_path, demo, temperature=25.0)), "--json")
    report = json.loads(stdout)
    u, _ = verdict_u(report)
    assert code == 1 and 2 * u > 15.0 and "plan is not usable: predicted volumetric u" in stderr
    assert "with the stated Type B terms" in report["problems"][0]
    code, stdout, _ = run(capsys, "plan", "check",
                          str(_type_b_plan(tmp_path, demo, temperature=None, scale_u_ppm=None)))
    assert code == 0 and "u (noise only) 0.578 µm (U = 2u 1.157 µm)" in stdout
    assert ("the predicted u excludes the machine temperature (the plan states no "
            "[conditions] machine_temperature_c; a temperature the run records enters the "
            "map, not this prediction: its value is not known before the run); the tracker "
            "scale (the plan states no [tracker] scale_u_ppm); the reflector centring") in stdout
    assert "the verdict proves no length: 'undecided: U incomplete'" in stdout
