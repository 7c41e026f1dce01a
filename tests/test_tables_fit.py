"""Least-squares 1-D tables (reports/export/tables.py) against independent truth.

- Optimality: the fitted node values minimise the sum of squared residuals over the fit sample;
  every perturbation of them increases it (the objective is quadratic, so this holds for any
  direction; 40 random directions, fixed seed, deterministic).
- The controller's rules: SINUMERIK tables read back by tests/test_export_sinumerik.py's reader
  (the K3 rules) leave, at points that are not nodes, what the fit predicted; LinuxCNC tables
  loaded by the simulator's own COMP_FILE reader (drivers/sim/compensation.py, LinuxCNC's rules)
  leave in the simulated machine's closed loop what the fit predicted.
- The edge values beyond the measured range are held, and the files say which nodes are which.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from drivers.sim.compensation import load_compensation
from drivers.sim.machine_model import ErrorModel, MachineSim
from reports.export.base import AXES, ExportError
from reports.export.linuxcnc import write_linuxcnc
from reports.export.sinumerik import write_sinumerik
from reports.export.tables import _grid, _samples, fit_tables, table_sum
from tests.test_export_sinumerik import TRAVEL, control_error, make_input, read_export


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def off_node_points(n: int = 9, volume=TRAVEL) -> np.ndarray:
    """A regular grid that avoids the table nodes (offset by odd amounts), mm."""
    axes = [np.linspace(lo + 7.3, hi - 11.9, n) for lo, hi in volume.values()]
    return _grid(dict(zip(AXES, axes, strict=True)))


def objective(inp, fit, tables) -> float:
    s = {a: _samples(fit.positions[a], *fit.volume[a]) for a in AXES}
    p = _grid(s)
    e = inp.volumetric(p, np.zeros(3))
    return float(np.sum((e - table_sum(tables, fit.positions, p)) ** 2))


@pytest.mark.parametrize("structure", ["positioning", "cross"])
def test_least_squares_is_a_minimum(structure: str) -> None:
    inp = make_input(ErrorModel.default())
    fit = fit_tables(inp, structure)
    best = objective(inp, fit, fit.tables)
    rng = np.random.default_rng(13)
    for _ in range(40):
        step = {k: v + 1e-4 * rng.standard_normal(v.shape) for k, v in fit.tables.items()}
        assert objective(inp, fit, step) > best
    lines = fit_tables(inp, structure, method="lines")
    assert objective(inp, fit, lines.tables) > best


def test_default_cmm_numbers() -> None:
    """The issue measured 8.34 µm RMS left by the reference-line tables vs 3.43 µm for
    least-squares tables on a 9³ grid; here the same on the fit's own evaluation grid."""
    inp = make_input(ErrorModel.default())
    lsq, lines = fit_tables(inp, "cross"), fit_tables(inp, "cross", method="lines")
    print(lsq.summary(), lines.summary(), sep="\n")
    assert lsq.rms_before == pytest.approx(lines.rms_before)
    assert 3.0e-3 < lsq.rms_after < 3.6e-3 and 7.9e-3 < lines.rms_after < 8.6e-3
    assert lsq.max_after < lines.max_after


def test_sinumerik_tables_leave_what_the_fit_predicts(tmp_path: Path) -> None:
    model = ErrorModel.default()
    inp = make_input(model)
    enc, cec, comments = read_export(write_sinumerik(inp, tmp_path))
    fit = fit_tables(inp, "cross")
    p = off_node_points()
    left = model.error(p, np.zeros(3)) - control_error(enc, cec, p)
    predicted = model.error(p, np.zeros(3)) - table_sum(fit.tables, fit.positions, p)
    np.testing.assert_allclose(left, predicted, atol=2e-6)  # 6 decimals in the file
    lines_enc, lines_cec, _ = read_export(write_sinumerik(inp, tmp_path / "l", tables="lines"))
    left_lines = model.error(p, np.zeros(3)) - control_error(lines_enc, lines_cec, p)
    print(f"SINUMERIK off-node RMS left: lsq {rms(left) * 1e3:.2f} µm, lines "
          f"{rms(left_lines) * 1e3:.2f} µm")
    assert rms(left) < 0.5 * rms(left_lines)
    assert any("least squares" in c for c in comments)


@pytest.mark.parametrize("kinematics", ["trivkins", "volmapkins"])
def test_linuxcnc_closed_loop_leaves_what_the_fit_predicts(tmp_path: Path,
                                                           kinematics: str) -> None:
    model = ErrorModel.default()
    inp = make_input(model)
    write_linuxcnc(inp, tmp_path / "lsq", kinematics=kinematics)
    write_linuxcnc(inp, tmp_path / "lines", kinematics=kinematics, tables="lines")
    p = off_node_points()
    after = {}
    for name in ("lsq", "lines"):
        sim = MachineSim(model=model,
                         compensation=load_compensation(tmp_path / name / "ini-snippet.ini"))
        after[name] = sim.reflector_at(p) - p
    fit = fit_tables(inp, "positioning", without_squareness=kinematics != "trivkins")
    predicted = model.error(p, np.zeros(3)) - table_sum(fit.tables, fit.positions, p)
    if kinematics != "trivkins":  # the matrix carries squareness
        sq = model.squareness
        predicted[:, 0] -= -sq["EC0Y"] * p[:, 1] + sq["EB0Z"] * p[:, 2]
        predicted[:, 1] -= -sq["EA0Z"] * p[:, 2]
    # first-order model vs the simulator's exact kinematics and float32 trims: a few nm
    assert np.max(np.abs(after["lsq"] - predicted)) < 5e-6
    print(f"LinuxCNC {kinematics} closed loop RMS left: lsq {rms(after['lsq']) * 1e3:.2f} µm, "
          f"lines {rms(after['lines']) * 1e3:.2f} µm")
    assert rms(after["lsq"]) < rms(after["lines"])


def test_edge_values_held_beyond_the_measured_range(tmp_path: Path) -> None:
    model = ErrorModel.default()
    inp = dataclasses.replace(make_input(model), measured_range={
        "X": (250.0, 1250.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)})
    fit = fit_tables(inp, "cross")
    x = fit.positions["X"]
    assert list(fit.status["X"][:3]) == ["held", "held", "edge"]
    assert list(fit.status["X"][-3:]) == ["edge", "held", "held"]
    for i, o in [("X", "X"), ("X", "Y"), ("X", "Z")]:
        v = fit.table(i, o)
        # held: the fitted function at the measured edge (250 lies between the edge node 200
        # and the measured node 300), not the edge node's own value
        at_edge = np.interp([250.0, 1250.0], x, v)
        assert v[0] == v[1] == pytest.approx(at_edge[0], abs=1e-15)
        assert v[-1] == v[-2] == pytest.approx(at_edge[1], abs=1e-15)
    assert fit.volume["X"] == (250.0, 1250.0) and x[0] == 0.0
    # the model's extrapolation on request: the whole travel is fitted
    model_fit = fit_tables(inp, "cross", extrapolation="model")
    assert set(model_fit.status["X"]) == {"measured"}
    # lines: the component's value at the edge of the measured range holds beyond it
    lines = fit_tables(inp, "positioning", method="lines")
    edge = np.interp([250.0, 1250.0], x, model.component("EXX", x))  # the table at the edge
    assert lines.table("X", "X")[0] == pytest.approx(edge[0])
    assert lines.table("X", "X")[-1] == pytest.approx(edge[1])
    # every node beyond the range, the edge nodes 200 and 1300 included: lines has no fit
    # reaching out from the range, only the components' value at its edge
    np.testing.assert_allclose(lines.table("X", "X")[:3], edge[0], rtol=1e-12)
    np.testing.assert_allclose(lines.table("X", "X")[-3:], edge[1], rtol=1e-12)
    np.testing.assert_allclose(lines.table("X", "X")[3:-3], model.component("EXX", x[3:-3]),
                               rtol=1e-12)
    files = write_sinumerik(inp, tmp_path)
    text = files[0].read_text(encoding="ascii")
    assert "; axis X nodes: measured 300..1200; edge 200, 1300; held 0..100, 1400..1500 mm " \
        "(edge: fitted from the measured part of its interval; held: the table's value at " \
        "that range's edge)" in text
    assert "; tables: least squares: the values that leave the least volumetric error over " \
        "X 250..1250, Y 0..1200, Z -1000..0 mm" in text


def test_held_value_is_the_fit_at_the_measured_edge() -> None:
    """Hand-computed: a pure positioning error EXX = k·x (no other component) is fitted exactly
    by the piecewise-linear table inside the measured range 250..1250 mm, so the edge nodes
    200 and 1300 carry k·200 and k·1300 (the line continued), and the held nodes 0, 100 and
    1400, 1500 must carry the value at the measured edges, k·250 and k·1250 (not k·200 and
    k·1300, the edge nodes' values one half pitch outside)."""
    k = 2e-5  # 20 µm/m
    base = make_input(ErrorModel.default())

    def volumetric(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        out = np.zeros_like(np.atleast_2d(p), dtype=float)
        out[:, 0] = k * p[:, 0]
        return out

    inp = dataclasses.replace(base, volumetric=volumetric, measured_range={
        "X": (250.0, 1250.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)})
    fit = fit_tables(inp, "positioning")
    x, v = fit.positions["X"], fit.table("X", "X")
    expected = np.where(x < 200.0, k * 250.0, np.where(x > 1300.0, k * 1250.0, k * x))
    assert list(fit.status["X"][[0, 1, 2, -3, -2, -1]]) == ["held", "held", "edge", "edge",
                                                           "held", "held"]
    np.testing.assert_allclose(v, expected, rtol=0, atol=1e-12)
    assert fit.rms_after < 1e-12  # the line is inside the tables' reach
    np.testing.assert_allclose(fit.table("Y", "Y"), 0.0, atol=1e-15)


def test_working_volume_and_tool_offset() -> None:
    inp = make_input(ErrorModel.default())
    vol = {"X": (200.0, 800.0), "Y": (100.0, 600.0), "Z": (-400.0, 0.0)}
    fit = fit_tables(inp, "cross", volume=vol, tool_offset=(0.0, 0.0, -150.0))
    assert fit.volume == vol and fit.tool_offset == (0.0, 0.0, -150.0)
    p = off_node_points(7, vol)
    e = inp.volumetric(p, np.array([0.0, 0.0, -150.0]))
    general = fit_tables(inp, "cross")
    here = rms(e - table_sum(fit.tables, fit.positions, p))
    there = rms(e - table_sum(general.tables, general.positions, p))
    assert here < there  # tables made for the working volume and tool do better there
    with pytest.raises(ExportError, match="outside the travel"):
        fit_tables(inp, volume={"X": (2000.0, 3000.0)})
    with pytest.raises(ExportError, match="tables must be one of"):
        fit_tables(inp, method="spline")


def test_refusals_name_what_is_wrong() -> None:
    """Each refusal of the fit says what it refused, as written here (the CLI prints it after
    "volmap: error: ")."""
    import re

    inp = make_input(ErrorModel.default())
    cases = [({"method": "spline"}, "tables must be one of lsq, lines, not 'spline'"),
             ({"structure": "volumetric"},
              "structure must be 'positioning' or 'cross', not 'volumetric'"),
             ({"tool_offset": (0.0, 1.0)}, "tool offset (0, 1) mm is not three finite numbers"),
             ({"tool_offset": (0.0, np.nan, -150.0)},
              "tool offset (0, nan, -150) mm is not three finite numbers"),
             ({"tool_offset": (0.0, None, -150.0)},  # a JSON null read as None
              "tool offset (0, nan, -150) mm is not three finite numbers")]
    # zero_at with cross tables pins them too (SINUMERIK reference_point,
    # tests/test_export_sinumerik_pin.py), no longer refused
    for kwargs, message in cases:
        with pytest.raises(ExportError, match=f"^{re.escape(message)}$"):
            fit_tables(inp, **kwargs)

    def infinite(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        e = inp.volumetric(p, t)
        e[p[:, 0] > 1400.0, 1] = np.inf  # beyond X 1400 mm, inside the fit volume
        return e

    def undefined(p: np.ndarray, t: np.ndarray) -> list:  # a model that cannot say: None
        return [[0.0, None, 0.0] for _ in p]

    for method in ("lsq", "lines"):  # lines: found when the residual is evaluated
        for bad in (infinite, undefined):
            with pytest.raises(ExportError, match=r"^the volumetric error is not finite over "
                                                  r"the fit volume$"):
                fit_tables(dataclasses.replace(inp, volumetric=bad), "cross", method=method)


def test_grid_closed_loop_holds_the_edge_beyond_the_measured_range(tmp_path: Path) -> None:
    """The simulator applies grid.csv by its own reader: inside the measured range the residual
    is the grid's interpolation error; beyond it, what the held edge value leaves:
    e(p) − e(nearest point of the measured box)."""
    from reports.export.grid import write_grid

    model = ErrorModel.default()
    box = {"X": (250.0, 1250.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
    inp = dataclasses.replace(make_input(model), measured_range=box)
    write_grid(inp, tmp_path / "hold")
    write_grid(inp, tmp_path / "model", extrapolation="model")
    meta = (tmp_path / "hold" / "grid.csv").read_text(encoding="utf-8")
    assert "# measured_range: X 250..1250; Y 0..1200; Z -1000..0" in meta
    assert "# beyond_measured: edge value held" in meta
    p = off_node_points()
    lo, hi = np.array([box[a] for a in AXES]).T
    held = model.error(p, np.zeros(3)) - model.error(np.clip(p, lo, hi), np.zeros(3))
    for name in ("hold", "model"):
        sim = MachineSim(model=model,
                         compensation=load_compensation(tmp_path / name / "grid.csv"))
        left = sim.reflector_at(p) - p
        inside = np.all((p >= lo) & (p <= hi), axis=1)
        assert inside.any() and (~inside).any()
        assert rms(left[inside]) < 0.5e-3  # trilinear interpolation of the map at 100 mm
        if name == "hold":
            # beyond the range: what holding leaves, to the interpolation error
            assert np.max(np.abs(left[~inside] - held[~inside])) < 1.5e-3
            assert rms(held[~inside]) > 1e-3  # the test tells hold from the model
        else:
            assert rms(left[~inside]) < 0.5e-3  # the model's own extrapolation: same model


@pytest.mark.parametrize("squareness", ["merge", "separate", "none"])
def test_stated_residual_is_what_the_sinumerik_files_leave(tmp_path: Path,
                                                           squareness: str) -> None:
    """The residual ``volmap export`` states (export_fit, also the report's) equals what the
    written files, read back by the K3 rules, leave on the same evaluation grid: with the
    squareness merged into the straightness tables, in tables of its own, or left out (then
    the residual holds it), to the files' 6 decimals."""
    from reports.export.tables import EVAL_PER_AXIS, _thin, export_fit

    inp = make_input(ErrorModel.default())
    fit = export_fit(inp, "sinumerik", {"squareness": squareness})
    enc, cec, _ = read_export(write_sinumerik(inp, tmp_path, squareness=squareness))
    p = _grid({a: _thin(_samples(fit.positions[a], *fit.volume[a]), EVAL_PER_AXIS)
               for a in AXES})
    left = np.linalg.norm(inp.volumetric(p, np.zeros(3)) - control_error(enc, cec, p), axis=1)
    assert float(np.sqrt(np.mean(left**2))) == pytest.approx(fit.rms_after, abs=2e-6)
    assert float(left.max()) == pytest.approx(fit.max_after, abs=2e-6)
    if squareness == "none":  # the test tells the cases apart: squareness stays in
        assert fit.rms_after > export_fit(inp, "sinumerik").rms_after + 1e-4


def test_zero_at_the_reference_is_the_constrained_minimum() -> None:
    """FANUC's tables are zero at the reference position: with the reference inside the fit
    volume (X 600 in the measured range 250..1250, Y 0 and Z 0 at its edges) the fit under that
    constraint (2) holds it exactly after the edge values are held, and every perturbation
    that keeps the constraint increases the objective (40 random directions projected onto the
    constraint, fixed seed); dropping the constraint by subtracting the value at the
    reference, as a controller would, leaves more."""
    from reports.export.tables import _hat, _hold_matrix, export_fit

    model = ErrorModel.default()
    inp = dataclasses.replace(make_input(model), measured_range={
        "X": (250.0, 1250.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)})
    at = {"X": 600.0, "Y": 0.0, "Z": 0.0}
    fit = export_fit(inp, "fanuc", {"reference_position": at})
    free = fit_tables(inp, "positioning")
    assert list(fit.status["X"][:3]) == ["held", "held", "edge"]  # none goes "to zero"
    for a in AXES:
        assert abs(np.interp(at[a], fit.positions[a], fit.table(a, a))) < 1e-15
    best = objective(inp, fit, fit.tables)
    rng = np.random.default_rng(3)
    for _ in range(40):
        step = {}
        for (i, o), v in fit.tables.items():
            a = _hold_matrix(fit.positions[i], fit.status[i], fit.volume[i])
            c = _hat(fit.positions[i], np.array([at[i]])).toarray()[0] @ a  # constraint row
            d = rng.standard_normal(v.size)
            d -= c * (c @ d) / (c @ c)  # keeps the value at the reference 0
            step[(i, o)] = v + 1e-4 * (a @ d)
            assert abs(np.interp(at[i], fit.positions[i], step[(i, o)])) < 1e-12
        assert objective(inp, fit, step) > best
    shifted = {k: v - np.interp(at[k[0]], free.positions[k[0]], v)
               for k, v in free.tables.items()}
    assert objective(inp, fit, shifted) > best
    assert objective(inp, free, free.tables) <= best


@pytest.mark.parametrize("measured, reference", [
    # the demo's ranges (reference 0 on a node, one held node on X and Y, two on Z)
    ({"X": (150.0, 1350.0), "Y": (120.0, 1080.0), "Z": (-900.0, -100.0)}, 0.0),
    # the reference between two held nodes (X 50, Y 50) and below the range (Z -1000)
    ({"X": (350.0, 1350.0), "Y": (320.0, 1080.0), "Z": (-700.0, -100.0)},
     {"X": 50.0, "Y": 50.0, "Z": -1000.0}),
])
def test_fanuc_reference_beyond_the_measured_range_goes_to_zero_outside_it(
        measured, reference) -> None:
    """Finding 32: with FANUC's reference position beyond the measured range, the zero there
    is reached over the travel no sample sees, (3): every fitted node (measured and edge) is
    the unconstrained least-squares table's (LinuxCNC's) to 1e-12 mm, so the fit leaves what
    that leaves; the nodes between the reference and the measured edge lie on the line from
    the table's value at the edge to 0 at the reference and are marked "to zero", the nodes
    beyond the reference hold. Constraining the held edge value instead (the old fit) gave
    the demo's X table 0, +3.2, -3.2 um at 0, 100, 200 mm against LinuxCNC's -3.7, -4.1,
    -3.2: 7.4 um apart at the edge node."""
    from reports.export.tables import describe, export_fit

    model = ErrorModel.default()
    inp = dataclasses.replace(make_input(model), measured_range=measured)
    fit = export_fit(inp, "fanuc", {"reference_position": reference})
    free = export_fit(inp, "linuxcnc")
    assert fit.rms_after == pytest.approx(free.rms_after, abs=1e-12)
    refs = {a: reference if isinstance(reference, float) else reference[a] for a in AXES}
    lines = describe(inp, "lsq", "hold", None, refs)
    for a in AXES:
        q, v, s, ref = fit.positions[a], fit.table(a, a), fit.status[a], refs[a]
        assert abs(np.interp(ref, q, v)) < 1e-15
        fitted = (s == "measured") | (s == "edge")
        np.testing.assert_allclose(v[fitted], free.table(a, a)[fitted], rtol=0, atol=1e-12)
        lo, hi = fit.volume[a]
        edge = lo if ref < lo else hi
        at_edge = np.interp(edge, q[fitted], v[fitted])
        ramp = s == "to zero"
        assert ramp.any() and not (ramp & ((q > lo) & (q < hi))).any()
        between = ramp & ((q >= ref - 1e-9) if ref < lo else (q <= ref + 1e-9))
        np.testing.assert_allclose(v[between], at_edge * (q[between] - ref) / (edge - ref),
                                   rtol=0, atol=1e-15)
        beyond = ramp & ~between
        if beyond.any():  # the first value beyond the reference, held
            assert np.ptp(v[beyond]) == 0.0
            assert abs(v[beyond][0]) <= abs(at_edge) * inp.pitch[a] / abs(edge - ref) + 1e-15
        assert f"to zero {q[ramp].min():g}" in lines[1 + AXES.index(a)]


def test_squareness_only_machine_by_hand() -> None:
    """A machine whose only error is EC0Y (the map has no EB0Z or EA0Z: a missing term is 0):
    DESIGN.md's Δx = −EC0Y·y is linear, so every table structure holds it exactly. The
    SINUMERIK and HEIDENHAIN fits by default merge it into the Y→X table, −EC0Y·(y − mean of
    the nodes) (each cross table has zero mean); every other cross table is 0 and nothing is
    left. Without squareness (a matrix carries it) every table is 0; ``lines`` writes
    −EC0Y·y into Y→X and nothing into Z→X, Z→Y."""
    from reports.export.tables import export_fit

    ec0y = -9e-6
    inp = make_input(ErrorModel(("X", "Y", "Z"), (), {}, {"EC0Y": ec0y}))
    assert inp.squareness == {"EC0Y": ec0y}
    y = inp.positions("Y")
    for fmt in ("sinumerik", "heidenhain"):
        fit = export_fit(inp, fmt)
        np.testing.assert_allclose(fit.table("Y", "X"), -ec0y * (y - y.mean()), atol=1e-12)
        for pair in [("X", "Y"), ("X", "Z"), ("Y", "Z"), ("Z", "X"), ("Z", "Y")]:
            np.testing.assert_allclose(fit.table(*pair), 0.0, atol=1e-12)
        assert fit.rms_after < 1e-12 and fit.max_before == pytest.approx(
            abs(ec0y) * max(abs(v) for v in TRAVEL["Y"]), rel=1e-9)
        none = export_fit(inp, fmt, {"squareness": "none"})  # nothing carries it: all left
        for v in none.tables.values():
            np.testing.assert_allclose(v, 0.0, atol=1e-12)
        assert none.max_after == pytest.approx(none.max_before, rel=1e-9)
    matrix = fit_tables(inp, "cross", without_squareness=True)
    for v in matrix.tables.values():
        np.testing.assert_allclose(v, 0.0, atol=1e-12)
    # by default the residual is what is left once the matrix has taken the squareness: 0
    assert matrix.rms_after < 1e-12 and matrix.max_before == pytest.approx(
        abs(ec0y) * max(abs(v) for v in TRAVEL["Y"]), rel=1e-9)
    lines = fit_tables(inp, "cross", method="lines")
    np.testing.assert_allclose(lines.table("Y", "X"), -ec0y * y, atol=1e-15)
    for v in fit_tables(inp, "cross", method="lines", without_squareness=True).tables.values():
        np.testing.assert_allclose(v, 0.0, atol=1e-15)  # the matrix carries it, not Y→X
    for pair in [("Z", "X"), ("Z", "Y")]:
        np.testing.assert_allclose(lines.table(*pair), 0.0, atol=1e-15)
    with pytest.raises(ExportError, match="--format grid writes no 1-D tables"):
        export_fit(inp, "grid")


@pytest.mark.parametrize("reference, zero_at", [(500.0, {"X": 500.0, "Y": 500.0, "Z": 0.0}),
                                                ({"X": 250.0}, {"X": 250.0, "Y": 0.0, "Z": 0.0}),
                                                (-5000.0, {"X": 0.0, "Y": 0.0, "Z": -1000.0})])
def test_fanuc_tables_are_zero_at_the_reference_position(reference, zero_at) -> None:
    """docs/export-fanuc.md: the pitch error compensation is 0 at the reference position
    (``reference_position``, one value or per axis, default 0, clipped into the travel)."""
    from reports.export.tables import export_fit

    model = ErrorModel.default()
    inp = make_input(model)
    assert {a: inp.travel[a] for a in AXES} == {"X": (0.0, 1500.0), "Y": (0.0, 1200.0),
                                                "Z": (-1000.0, 0.0)}
    fit = export_fit(inp, "fanuc", {"reference_position": reference})
    for a, at in zero_at.items():
        v = fit.table(a, a)
        assert abs(np.interp(at, fit.positions[a], v)) < 1e-15
        assert np.max(np.abs(v)) > 1e-3  # a real table, not zero everywhere
    # the component values (every axis carries the tool): EKK minus its value at the reference
    lines = export_fit(inp, "fanuc", {"reference_position": reference, "tables": "lines"})
    for a, at in zero_at.items():
        q = lines.positions[a]
        np.testing.assert_allclose(lines.table(a, a), model.component(f"E{a}{a}", q)
                                   - np.interp(at, q, model.component(f"E{a}{a}", q)),
                                   rtol=0, atol=1e-15)


def dense_hat_fit(nodes: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares node values of a piecewise-linear function (linear between the nodes) to
    values y at samples s, written out: the dense design column j is the interpolation of the
    j-th unit vector (np.interp), solved by np.linalg.lstsq."""
    h = np.stack([np.interp(s, nodes, np.eye(len(nodes))[j]) for j in range(len(nodes))], axis=1)
    return np.linalg.lstsq(h, y, rcond=None)[0]


@pytest.mark.parametrize("travel, pitch", [
    # every axis thinned for the other two: 301, 97, 81 samples
    ({"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)},
     {"X": 10.0, "Y": 25.0, "Z": 25.0}),
    # 15001 nodes on X (a SINUMERIK max_points above 11111): the other axes down to their ends
    ({"X": (0.0, 1500.0), "Y": (0.0, 200.0), "Z": (-200.0, 0.0)},
     {"X": 0.1, "Y": 100.0, "Z": 100.0}),
])
def test_thinned_marginals_stay_within_the_budget_and_exact_for_an_additive_error(
        travel, pitch) -> None:
    """With many nodes `_lsq` thins the other axes so that one marginal takes at most
    MAX_EVALUATIONS model evaluations (its docstring), each axis's own samples all kept and the
    other axes' ends kept. For an error that is a sum of functions of one axis each,
    e_o = Σ_i f_io(p_i), the marginal mean over any sub-grid of the other axes is f_io plus a
    constant, so thinning changes no table beyond its constant: each cross table is the
    piecewise-linear least-squares fit of f_io over the axis's samples (nodes and mid-points),
    minus the samples' mean of f_io, and each positioning table that fit up to a constant —
    both against dense_hat_fit, written out independently (cubic f: not in the tables' reach,
    so the fit is a real least-squares problem); on the 15001-node axis f is linear, where
    the fit is f itself."""
    from reports.export.tables import CROSS, MAX_EVALUATIONS, _lsq

    nodes = {a: np.linspace(lo, hi, round((hi - lo) / pitch[a]) + 1)
             for a, (lo, hi) in travel.items()}
    samples = {a: np.sort(np.r_[q, (q[:-1] + q[1:]) / 2]) for a, q in nodes.items()}
    fine = max(len(q) for q in nodes.values()) > 1000
    rng = np.random.default_rng(21)
    coef = {(i, o): rng.normal(0.0, 1e-3, 4) for i in AXES for o in AXES}
    if fine:  # linear on the fine axis (a dense design of 30001 x 15001 is too large)
        for o in AXES:
            coef[("X", o)][2:] = 0.0

    def f(i: str, o: str, q: np.ndarray) -> np.ndarray:
        lo, hi = travel[i]
        u = (2 * q - lo - hi) / (hi - lo)  # -1..1 over the travel
        return np.polynomial.polynomial.polyval(u, coef[(i, o)])

    calls: list[np.ndarray] = []

    def error(p: np.ndarray) -> np.ndarray:
        calls.append(p.copy())
        assert len(p) <= MAX_EVALUATIONS, len(p)  # before any work on a grid too large
        return np.stack([sum(f(i, o, p[:, AXES.index(i)]) for i in AXES) for o in AXES],
                        axis=1)

    pairs = [(a, a) for a in AXES] + list(CROSS)
    tables = _lsq(error, samples, nodes, pairs)
    full = set()  # the axes whose samples a grid holds all of (one grid may serve two axes)
    for p in calls:
        assert len(p) < np.prod([len(s) for s in samples.values()])  # thinned
        for a in AXES:
            seen = np.unique(p[:, AXES.index(a)])
            assert seen[0] == samples[a][0] and seen[-1] == samples[a][-1]  # the ends kept
            if len(seen) == len(samples[a]):
                np.testing.assert_array_equal(seen, samples[a])
                full.add(a)
    assert full == set(AXES)
    for (i, o), v in tables.items():
        s = samples[i]
        if fine and i == "X":
            want = f(i, o, nodes[i])
        else:
            want = dense_hat_fit(nodes[i], s, f(i, o, s))
        if i == o:
            np.testing.assert_allclose(v - v.mean(), want - want.mean(), rtol=0, atol=1e-12)
        else:
            np.testing.assert_allclose(v, want - f(i, o, s).mean(), rtol=0, atol=1e-12)


def test_constants_go_into_the_positioning_tables() -> None:
    """A constant can move between the tables of one output coordinate without changing their
    sum (the module's docstring): volmap leaves every cross table with zero mean over its
    nodes, after the held nodes took the edge value, and the positioning table carries the
    constant, so the sum at any point is the same as the tables' before the move (held by
    test_least_squares_is_a_minimum). Measured range 250..1250 on X: held nodes there."""
    inp = dataclasses.replace(make_input(ErrorModel.default()), measured_range={
        "X": (250.0, 1250.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)})
    fit = fit_tables(inp, "cross")
    for (i, o), v in fit.tables.items():
        if i != o:
            assert abs(np.mean(v)) < 1e-15, (i, o)
            assert np.max(np.abs(v)) > 1e-4  # a real table
    by_hand = fit_tables(inp, "cross", method="lines")  # lines: nothing moved
    assert abs(np.mean(by_hand.table("X", "Y"))) > 1e-4


def test_fit_states_its_settings_and_the_error_before_over_the_fit_volume() -> None:
    """An error e = (k·(y + t_y), 0, 0) (linear in y at the tool offset t): by hand, over the
    fit volume Y 100..600 mm at t_y = −2.5 mm, |e| is at most k·597.5 and its volume RMS is
    k·√((597.5³ − 97.5³) / (3·500)) (y uniform over the range; the figure's Gauss quadrature
    is exact for |e|² of degree 2); the cross tables hold it exactly (Y→X linear), so nothing
    is left. The fit names its method, structure, extrapolation and tool offset as given."""
    k = 3e-6
    base = make_input(ErrorModel.default())

    def volumetric(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        out = np.zeros_like(np.atleast_2d(p), dtype=float)
        out[:, 0] = k * (p[:, 1] + t[1])
        return out

    inp = dataclasses.replace(base, volumetric=volumetric)
    vol = {"X": (200.0, 800.0), "Y": (100.0, 600.0), "Z": (-400.0, 0.0)}
    for method in ("lsq", "lines"):
        fit = fit_tables(inp, "cross", method=method, volume=vol,
                         tool_offset=(1.5, -2.5, -150.0))
        assert (fit.method, fit.structure, fit.extrapolation) == (method, "cross", "hold")
        assert fit.tool_offset == (1.5, -2.5, -150.0) and fit.volume == vol
        assert fit.max_before == pytest.approx(k * 597.5, rel=1e-12)
        rms = k * np.sqrt((597.5**3 - 97.5**3) / (3 * 500.0))
        assert fit.rms_before == pytest.approx(rms, rel=1e-12)
    fit = fit_tables(inp, "cross", volume=vol, tool_offset=(1.5, -2.5, -150.0))
    assert fit.rms_after < 1e-12
    assert fit.summary() == (
        "lsq cross tables over X 200..800, Y 100..600, Z -400..0 mm (tool offset 1.5, -2.5, "
        f"-150 mm): volumetric error RMS {rms * 1e3:.2f} um, max {k * 597.5 * 1e3:.2f} um; "
        "left by the tables: RMS 0.00 um, max 0.00 um; as a re-check map shows it (best-fit "
        "rigid motion removed): RMS 0.00 um, max 0.00 um")
    model = fit_tables(inp, "positioning", extrapolation="model")
    assert (model.structure, model.extrapolation) == ("positioning", "model")


def test_a_rigid_motion_left_is_not_what_a_recheck_shows() -> None:
    """Review 2, finding 25, by hand: a machine whose whole error is a rotation ω about Z
    through the origin (EYX = ω·x, EC0Y = ω: Δx = −ω y, Δy = ω x) and a scale error of X
    (EXX = s·x). LinuxCNC's positioning tables take the scale and the mean translation; what
    they leave is the rotation about the travel's centre (the samples are symmetric), RMS
    ω·√(mean((x − x̄)² + (y − ȳ)²)) on the grid the residual is stated on, which a re-check
    map, with its frame removed, cannot see: its figure is 0."""
    from reports.export.tables import evaluation_grid, export_fit

    omega, scale = 8e-6, 5e-6
    inp = make_input(ErrorModel(("Y", "X", "Z"), (), {"EYX": (omega,), "EXX": (scale,)},
                                {"EC0Y": omega}))
    fit = export_fit(inp, "linuxcnc")
    assert fit.rms_recheck < 1e-9 and fit.max_recheck < 1e-9
    assert fit.u_rms_recheck is None  # the simulator's truth carries no covariance
    assert fit.rms_after > 1e-3  # the rotation is left, micrometres of it
    p = evaluation_grid(inp, fit.volume)
    centre = [np.mean(TRAVEL[a]) for a in ("X", "Y")]
    by_hand = omega * np.sqrt(np.mean((p[:, 0] - centre[0]) ** 2 + (p[:, 1] - centre[1]) ** 2))
    assert fit.rms_after == pytest.approx(by_hand, rel=1e-9)
