"""SINUMERIK export: MSEC ($AA_ENC_COMP) and CEC ($AN_CEC) tables read back by the control's rules.

The reader below follows the K3 function manual (docs/export-sinumerik.md): a file framed
``%_N_<name>_INI`` / ``CHANDATA(1)`` … ``M17``; every other line a comment (``;``) or one
assignment ``$VAR[indices]=value``; table N runs 0..k with position MIN + N·STEP, MAX the position
of point k; the control interpolates linearly between points and holds the first / last value
beyond MIN / MAX. Truth: the simulator's ErrorModel, sampled at the pitch.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivers.sim.machine_model import DEFAULT_TRAVEL, ErrorModel
from reports.export.base import AXES, CompensationInput, ExportError
from reports.export.sinumerik import write_sinumerik

TRAVEL = {a.upper(): v for a, v in DEFAULT_TRAVEL.items()}
PITCH = {"X": 100.0, "Y": 100.0, "Z": 100.0}
NAMES = {"X": "X1", "Y": "Y1", "Z": "Z1"}


def make_input(model: ErrorModel, travel=TRAVEL, pitch=PITCH, drop=()) -> CompensationInput:
    """A CompensationInput from the simulator's truth, components sampled at the pitch."""
    rows = []
    for axis in AXES:
        lo, hi = travel[axis]
        q = np.linspace(lo, hi, round((hi - lo) / pitch[axis]) + 1)
        for e in ("EX", "EY", "EZ", "EA", "EB", "EC"):
            name = f"{e}{axis}"
            if name in drop:
                continue
            for qq, v in zip(q, model.component(name, q), strict=True):
                rows.append((axis, float(qq), name, float(v), 0.0))
    frame = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])
    return CompensationInput("test machine", dict(travel), dict(pitch), model.tool_chain,
                             model.work_chain, frame, dict(model.squareness), model.error)


def translations_only(model: ErrorModel) -> ErrorModel:
    comps = {k: v for k, v in model.components.items() if k[1] in "XYZ"}
    return ErrorModel(model.tool_chain, model.work_chain, comps, dict(model.squareness),
                      model.reference)


# ----------------------------------------------------------------------------- the reader

_NUMBER = re.compile(r"^-?\d+(\.\d+)?$")
_ASSIGN = re.compile(r"^\$([A-Z_]+)\[([^\]]*)\]=(.+)$")
_AXIS = re.compile(r"^\(([A-Z_][A-Z0-9_]*)\)$")


def read_ini(path: Path) -> tuple[str, dict[str, dict[tuple, object]], list[str]]:
    """(name, {variable: {indices: value}}, comments) of an INI file, by the control's rules."""
    raw = path.read_bytes()
    raw.decode("ascii")  # the control reads ASCII part programs
    text = raw.decode("ascii")
    assert text.endswith("\n") and "\r" not in text and "\t" not in text
    lines = text.split("\n")[:-1]
    head = re.match(r"^%_N_([A-Z0-9_]+)_INI$", lines[0])
    assert head, f"first line {lines[0]!r} is not %_N_<name>_INI"
    assert lines[1] == "CHANDATA(1)"
    assert lines[-1] == "M17"
    assert "M17" not in lines[:-1]
    variables: dict[str, dict[tuple, object]] = {}
    comments = []
    for line in lines[2:-1]:
        code, _, comment = line.partition(";")
        if comment:
            comments.append(comment.strip())
        code = code.strip()
        if not code:
            continue
        m = _ASSIGN.match(code)
        assert m, f"not an assignment: {line!r}"
        var, idx, value = m.groups()
        indices = tuple(int(i) if i.isdigit() else i for i in idx.split(","))
        if _NUMBER.match(value):
            parsed: object = float(value)
        else:
            axis = _AXIS.match(value)
            assert axis, f"value {value!r} is neither a number nor an axis"
            parsed = axis.group(1)
        table = variables.setdefault(var, {})
        assert indices not in table, f"{var}{list(indices)} assigned twice"
        table[indices] = parsed
    return head.group(1), variables, comments


class Table:
    """One interpolation table as the control holds it."""

    def __init__(self, values: list[float], step: float, lo: float, hi: float):
        self.values = np.asarray(values, float)
        self.step, self.lo, self.hi = step, lo, hi
        k = len(values) - 1
        assert step > 0
        # MAX is the position of the last point: MIN + k·STEP.
        assert math.isclose(lo + k * step, hi, rel_tol=0, abs_tol=1e-9), (lo, k, step, hi)
        self.positions = lo + step * np.arange(k + 1)

    def at(self, q: np.ndarray) -> np.ndarray:
        """First value below MIN, last beyond MAX, linear in between."""
        q = np.asarray(q, float)
        u = np.clip((q - self.lo) / self.step, 0, len(self.values) - 1)
        i = np.minimum(np.floor(u).astype(int), len(self.values) - 2)
        f = u - i
        return self.values[i] * (1 - f) + self.values[i + 1] * f


def enc_tables(variables, encoder=0, max_points=2000) -> dict[str, Table]:
    out = {}
    comp = variables["AA_ENC_COMP"]
    for axis in {k[2] for k in comp}:
        points = sorted(k[1] for k in comp if k[2] == axis)
        assert all(k[0] == encoder for k in comp)
        assert points == list(range(len(points))), f"{axis}: N does not run 0..k"
        assert len(points) <= max_points
        assert variables["AA_ENC_COMP_IS_MODULO"][(encoder, axis)] == 0
        out[axis] = Table([comp[(encoder, n, axis)] for n in points],
                          variables["AA_ENC_COMP_STEP"][(encoder, axis)],
                          variables["AA_ENC_COMP_MIN"][(encoder, axis)],
                          variables["AA_ENC_COMP_MAX"][(encoder, axis)])
    for var in ("AA_ENC_COMP_STEP", "AA_ENC_COMP_MIN", "AA_ENC_COMP_MAX",
                "AA_ENC_COMP_IS_MODULO"):
        assert {k[1] for k in variables[var]} == set(out)
    return out


def cec_tables(variables, max_points=2000) -> dict[int, tuple[str, str, Table]]:
    out = {}
    comp = variables["AN_CEC"]
    for t in sorted({k[0] for k in comp}):
        points = sorted(k[1] for k in comp if k[0] == t)
        assert points == list(range(len(points))), f"table {t}: N does not run 0..k"
        assert len(points) <= max_points
        assert variables["AN_CEC_DIRECTION"][(t,)] == 0
        assert variables["AN_CEC_MULT_BY_TABLE"][(t,)] == 0
        assert variables["AN_CEC_IS_MODULO"][(t,)] == 0
        out[t] = (variables["AN_CEC_INPUT_AXIS"][(t,)], variables["AN_CEC_OUTPUT_AXIS"][(t,)],
                  Table([comp[(t, n)] for n in points], variables["AN_CEC_STEP"][(t,)],
                        variables["AN_CEC_MIN"][(t,)], variables["AN_CEC_MAX"][(t,)]))
    return out


def read_export(files: list[Path]):
    by_name = {f.name: f for f in files}
    name, eec, _ = read_ini(by_name["AX_EEC.INI"])
    assert name == "AX_EEC"
    name, cec, comments = read_ini(by_name["NC_CEC.INI"])
    assert name == "NC_CEC"
    return enc_tables(eec), cec_tables(cec), comments


def control_error(enc, cec, p: np.ndarray, names=NAMES) -> np.ndarray:
    """What the tables say the error is at commanded positions p (n, 3), mm."""
    axis_of = {v: k for k, v in names.items()}
    out = np.zeros_like(p)
    for name, table in enc.items():
        i = AXES.index(axis_of[name])
        out[:, i] += table.at(p[:, i])
    for inp_axis, out_axis, table in cec.values():
        out[:, AXES.index(axis_of[out_axis])] += table.at(p[:, AXES.index(axis_of[inp_axis])])
    return out


def node_grid(inp: CompensationInput, n: int = 5) -> np.ndarray:
    """Commanded positions on table points (no interpolation error), a few per axis."""
    axes = []
    for a in AXES:
        q = inp.positions(a)
        axes.append(q[np.unique(np.linspace(0, len(q) - 1, n).round().astype(int))])
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


# ----------------------------------------------------------------------------- tests


def test_framing_and_tables_hold_the_components(tmp_path):
    model = ErrorModel.default()
    inp = make_input(model)
    files = write_sinumerik(inp, tmp_path, tables="lines")
    assert sorted(f.name for f in files) == ["AX_EEC.INI", "NC_CEC.INI"]
    enc, cec, comments = read_export(files)

    assert set(enc) == {"X1", "Y1", "Z1"}
    for axis, name in NAMES.items():
        t = enc[name]
        lo, hi = TRAVEL[axis]
        assert t.lo == lo and t.hi == hi and t.step == PITCH[axis]
        np.testing.assert_allclose(t.positions, inp.positions(axis), atol=1e-9)
        # tool-chain axis: the table holds the component error itself
        np.testing.assert_allclose(t.values, model.component(f"E{axis}{axis}", t.positions),
                                   atol=5e-7)

    assert len(cec) == 6
    pairs = {(i, o): t for i, o, t in cec.values()}
    assert set(pairs) == {("X1", "Y1"), ("X1", "Z1"), ("Y1", "X1"), ("Y1", "Z1"),
                          ("Z1", "X1"), ("Z1", "Y1")}
    sq = model.squareness
    expected = {
        ("X1", "Y1"): lambda q: model.component("EYX", q),
        ("X1", "Z1"): lambda q: model.component("EZX", q),
        ("Y1", "X1"): lambda q: model.component("EXY", q) - sq["EC0Y"] * q,
        ("Y1", "Z1"): lambda q: model.component("EZY", q),
        ("Z1", "X1"): lambda q: model.component("EXZ", q) + sq["EB0Z"] * q,
        ("Z1", "Y1"): lambda q: model.component("EYZ", q) - sq["EA0Z"] * q,
    }
    for key, f in expected.items():
        t = pairs[key]
        np.testing.assert_allclose(t.values, f(t.positions), atol=5e-7)
    assert any("to be confirmed" in c for c in comments)
    assert any("MD18342" in c for c in comments)


def test_tables_reproduce_the_rigid_translation_model_machine_tool(tmp_path):
    """Independent truth: with no angular errors, the tables ARE the model (at the points).

    Machine tool: table on X on Y (work chain), tool on Z; reference off the origin.
    """
    base = ErrorModel.default()
    comps = {k: v for k, v in base.components.items() if k[1] in "XYZ"}
    model = ErrorModel(("Z",), ("Y", "X"), comps, dict(base.squareness),
                       reference=(300.0, 200.0, -400.0))
    inp = make_input(model)
    enc, cec, comments = read_export(write_sinumerik(inp, tmp_path, tables="lines"))
    p = node_grid(inp)
    np.testing.assert_allclose(control_error(enc, cec, p), model.error(p), atol=3e-6)
    # work-chain X and Y: the tables hold minus the carriage's own errors
    np.testing.assert_allclose(enc["X1"].values, -model.component("EXX", enc["X1"].positions),
                               atol=5e-7)
    np.testing.assert_allclose(enc["Z1"].values, model.component("EZZ", enc["Z1"].positions),
                               atol=5e-7)
    left = next(c for c in comments if "left by all tables" in c)
    rms, peak = (float(v) for v in re.findall(r"left by all tables: RMS (\S+) um, max (\S+) um",
                                                left)[0])
    assert rms < 0.05 and peak < 0.1, left  # linear interpolation of the bows between points


def test_bridge_translation_model_between_points_is_linear_interpolation(tmp_path):
    model = translations_only(ErrorModel.default())
    inp = make_input(model, pitch={"X": 25.0, "Y": 25.0, "Z": 25.0})
    enc, cec, _ = read_export(write_sinumerik(inp, tmp_path))
    rng = np.random.default_rng(3)
    lo = np.array([TRAVEL[a][0] for a in AXES])
    hi = np.array([TRAVEL[a][1] for a in AXES])
    p = lo + (hi - lo) * rng.random((200, 3))
    # bows of a few µm sampled at 25 mm: linear interpolation is within 0.1 µm
    np.testing.assert_allclose(control_error(enc, cec, p), model.error(p), atol=1e-4)
    # beyond MIN / MAX the control holds the end values
    np.testing.assert_allclose(enc["X1"].at(np.array([-50.0, 1600.0])),
                               enc["X1"].values[[0, -1]])


def test_angular_errors_are_not_in_the_tables_and_the_header_says_how_much(tmp_path):
    model = ErrorModel.default()
    inp = make_input(model)
    enc, cec, comments = read_export(write_sinumerik(inp, tmp_path))
    assert any("angular errors" in c for c in comments)
    line = next(c for c in comments if "left by all tables" in c)
    before, after = (float(x) for x in re.findall(r"RMS (\d+\.\d+) um", line))
    # independent evaluation: before is the volume RMS over the fit volume (the verdict's
    # figure, app/errormap/volumetric.py): Gauss-Legendre quadrature, 12 nodes per axis (the
    # header's composite 2-point rule between the pitch nodes agrees with it to well within 1 %)
    x, w = np.polynomial.legendre.leggauss(12)
    q = [(TRAVEL[a][0] + TRAVEL[a][1]) / 2 + x * (TRAVEL[a][1] - TRAVEL[a][0]) / 2 for a in AXES]
    gauss = np.stack(np.meshgrid(*q, indexing="ij"), axis=-1).reshape(-1, 3)
    weight = np.einsum("i,j,k->ijk", w, w, w).ravel() / 8.0
    volume_rms = np.sqrt(weight @ np.sum(model.error(gauss) ** 2, 1)) * 1e3
    assert before == pytest.approx(volume_rms, rel=0.01)
    # after: on the grid the header states, the fit's own residual grid (per axis the nodes,
    # the mid-points and the edges of the fit volume, here the travel: 0, 50, …, 1500 mm)
    from reports.export.tables import EVAL_PER_AXIS, evaluation_grid, export_fit, fit_volume

    grid = evaluation_grid(inp, fit_volume(inp))
    assert len(np.unique(grid[:, 0])) <= EVAL_PER_AXIS and grid[:, 0].max() == TRAVEL["X"][1]
    vol = model.error(grid)
    rest = vol - control_error(enc, cec, grid)
    assert after == pytest.approx(np.sqrt(np.mean(np.sum(rest**2, 1))) * 1e3, abs=0.01)
    assert after < before
    # one figure: the header states what volmap export and the report state (the fit's)
    assert f"{after:.2f}" == f"{export_fit(inp, 'sinumerik').rms_after * 1e3:.2f}"


def test_uneven_pitch_step_min_max_consistent(tmp_path):
    travel = {"X": (0.0, 1000.0), "Y": (-250.0, 950.0), "Z": (-700.0, 0.0)}
    pitch = {"X": 300.0, "Y": 70.0, "Z": 33.0}
    model = translations_only(ErrorModel.default())
    inp = make_input(model, travel, pitch)
    enc, cec, _ = read_export(write_sinumerik(inp, tmp_path))
    for axis, name in NAMES.items():
        t = enc[name]
        assert len(t.values) == len(inp.positions(axis))
        np.testing.assert_allclose(t.positions, inp.positions(axis), atol=1e-6)
        assert t.lo == travel[axis][0]
        assert t.hi == pytest.approx(travel[axis][1], abs=1e-6)
    axis_of = {v: k for k, v in NAMES.items()}
    assert len(cec) == 6
    for i, _, t in cec.values():  # MIN + k·STEP == MAX checked by Table
        np.testing.assert_allclose(t.positions, inp.positions(axis_of[i]), atol=1e-6)


def test_squareness_separate_and_none(tmp_path):
    model = ErrorModel.default()
    inp = make_input(model)
    _, sep, _ = read_export(write_sinumerik(inp, tmp_path / "sep", squareness="separate",
                                             tables="lines"))
    assert len(sep) == 9
    sq = model.squareness
    extra = {(i, o): t for i, o, t in (sep[k] for k in (6, 7, 8))}
    np.testing.assert_allclose(extra[("Y1", "X1")].values,
                               -sq["EC0Y"] * extra[("Y1", "X1")].positions, atol=5e-7)
    np.testing.assert_allclose(extra[("Z1", "X1")].values,
                               sq["EB0Z"] * extra[("Z1", "X1")].positions, atol=5e-7)
    np.testing.assert_allclose(extra[("Z1", "Y1")].values,
                               -sq["EA0Z"] * extra[("Z1", "Y1")].positions, atol=5e-7)
    _, none, _ = read_export(write_sinumerik(inp, tmp_path / "none", squareness="none",
                                              tables="lines"))
    exy = next(t for i, o, t in none.values() if (i, o) == ("Y1", "X1"))
    np.testing.assert_allclose(exy.values, model.component("EXY", exy.positions), atol=5e-7)
    # separate and merged describe the same error
    p = node_grid(inp)
    enc, merged, _ = read_export(write_sinumerik(inp, tmp_path / "merge", tables="lines"))
    np.testing.assert_allclose(control_error(enc, merged, p), control_error(enc, sep, p),
                               atol=2e-6)


def test_cec_correction_sign_flips_only_cec(tmp_path):
    inp = make_input(ErrorModel.default())
    enc_e, cec_e, _ = read_export(write_sinumerik(inp, tmp_path / "e"))
    enc_c, cec_c, comments = read_export(write_sinumerik(inp, tmp_path / "c",
                                                         cec_holds="correction"))
    for name in enc_e:
        np.testing.assert_array_equal(enc_e[name].values, enc_c[name].values)
    for t in cec_e:
        np.testing.assert_allclose(cec_c[t][2].values, -cec_e[t][2].values, atol=1e-12)
    assert any("correction" in c for c in comments)


def test_per_axis_files_names_encoder_and_first_table(tmp_path):
    inp = make_input(ErrorModel.default())
    names = {"X": "AX1", "Y": "AX2", "Z": "AX3"}
    files = write_sinumerik(inp, tmp_path, axis_names=names, per_axis=True, encoder=1,
                            first_cec_table=4)
    assert sorted(f.name for f in files) == ["AX_EEC_AX1.INI", "AX_EEC_AX2.INI",
                                             "AX_EEC_AX3.INI", "NC_CEC.INI"]
    for f in files[:3]:
        name, variables, _ = read_ini(f)
        assert name == "AX_EEC"
        tables = enc_tables(variables, encoder=1)
        assert list(tables) == [f.stem.removeprefix("AX_EEC_")]
    _, cec, _ = read_ini(tmp_path / "NC_CEC.INI")
    tables = cec_tables(cec)
    assert sorted(tables) == [4, 5, 6, 7, 8, 9]
    assert {i for i, _, _ in tables.values()} == {"AX1", "AX2", "AX3"}


def test_refuses_too_many_leadscrew_points(tmp_path):
    inp = make_input(ErrorModel.default(), pitch={"X": 1.0, "Y": 100.0, "Z": 100.0})
    out = tmp_path / "out"
    with pytest.raises(ExportError) as err:
        write_sinumerik(inp, out, max_points=1000)
    msg = str(err.value)
    assert "X1" in msg and "1501" in msg and "MD38000" in msg and "1000" in msg
    assert not out.exists()
    # exactly the configured number is fine, one more is refused: the boundary at 151 points
    # (X every 10 mm; the 1501 points of a 1 mm pitch took 11 s of CPU to fit and write)
    coarse = make_input(ErrorModel.default(), pitch={"X": 10.0, "Y": 100.0, "Z": 100.0})
    with pytest.raises(ExportError, match=r"\b151\b.*\b150\b"):
        write_sinumerik(coarse, out, max_points=150)
    assert not out.exists()
    enc, _, _ = read_export(write_sinumerik(coarse, out, max_points=151))
    assert len(enc["X1"].values) == 151


def test_too_many_points_are_refused_before_any_fit(tmp_path):
    """The number of points does not depend on the values: no evaluation of the error (the
    fit's seconds at a fine pitch) before the refusal."""
    import dataclasses

    inp = make_input(ErrorModel.default(), pitch={"X": 1.0, "Y": 100.0, "Z": 100.0})
    calls = []

    def error(p, t):
        calls.append(len(p))
        return inp.volumetric(p, t)

    counted = dataclasses.replace(inp, volumetric=error)
    for kwargs in ({"max_points": 1000}, {"cec_max_points": 1000}):
        with pytest.raises(ExportError, match="MD38000" if "max_points" in kwargs else "MD18342"):
            write_sinumerik(counted, tmp_path / "out", **kwargs)
    assert calls == [] and not (tmp_path / "out").exists()


def test_refuses_too_many_cec_points(tmp_path):
    inp = make_input(ErrorModel.default())
    with pytest.raises(ExportError) as err:
        write_sinumerik(inp, tmp_path / "out", cec_max_points=12)
    msg = str(err.value)
    assert "$AN_CEC[0,N]" in msg and "EYX" in msg and "16" in msg and "MD18342" in msg
    assert not (tmp_path / "out").exists()


def test_refuses_values_out_of_range(tmp_path):
    base = ErrorModel.default()
    comps = dict(base.components)
    comps["EYY"] = (1.0e-3,)  # 1.2 mm at y = 1200: a unit error, not a machine
    inp = make_input(ErrorModel(base.tool_chain, (), comps, dict(base.squareness)))
    with pytest.raises(ExportError, match=r"Y1.*\+1\.200000 mm.*N=12.*beyond ±1 mm"):
        write_sinumerik(inp, tmp_path / "a", tables="lines")
    inp = make_input(base)
    with pytest.raises(ExportError, match=r"acting on [XYZ]1 .*MD32720"):
        write_sinumerik(inp, tmp_path / "b", cec_max_sum=0.005, tables="lines")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_refuses_missing_component_and_bad_arguments(tmp_path):
    inp = make_input(ErrorModel.default(), drop=("EZY",))
    with pytest.raises(ExportError, match="EZY"):
        write_sinumerik(inp, tmp_path)
    inp = make_input(ErrorModel.default())
    with pytest.raises(ExportError, match="axis_names"):
        write_sinumerik(inp, tmp_path, axis_names={"X": "x 1"})
    with pytest.raises(ExportError, match="distinct"):
        write_sinumerik(inp, tmp_path, axis_names={"X": "Y1"})
    with pytest.raises(ExportError, match="squareness"):
        write_sinumerik(inp, tmp_path, squareness="both")
    with pytest.raises(ExportError, match="cec_holds"):
        write_sinumerik(inp, tmp_path, cec_holds="either")
    with pytest.raises(ExportError, match="max_points"):
        write_sinumerik(inp, tmp_path, max_points=1)
    assert list(tmp_path.iterdir()) == []


def test_tables_not_zero_at_the_reference_point_are_warned_of(tmp_path):
    """Review 2, finding 9: docs/export-sinumerik.md has the engineer make the map's reference
    the axes' reference points, where K3 wants the compensation zero; the least-squares tables
    are not zero there, and the export says by how much, in both files' headers and on the
    console (stated): the MSEC values at the reference position as this file's reader
    interpolates them, and the sum of every table acting on the axis there. The components
    themselves (``lines`` with the model's extrapolation) are zero there: no warning."""
    import dataclasses

    from reports.export.stated import stated

    inp = dataclasses.replace(make_input(ErrorModel.default()), reference={
        "X": 0.0, "Y": 0.0, "Z": 0.0}, measured_range={
        "X": (150.0, 1350.0), "Y": (120.0, 1080.0), "Z": (-900.0, -100.0)})
    files = write_sinumerik(inp, tmp_path / "lsq")
    enc, cec, _ = read_export(files)
    at = np.zeros((1, 3))
    own = {a: float(enc[NAMES[a]].at(at[:, 0])[0]) for a in AXES}
    total = control_error(enc, cec, at)[0]
    assert max(abs(v) for v in own.values()) > 1e-3  # the case the warning is for
    text = ("X 0, Y 0, Z 0 mm): " + ", ".join(f"{a} {own[a] * 1e3:+.2f}" for a in AXES)
            + " um (all tables acting on the axis, the cross tables at the reference too: "
            + ", ".join(f"{a} {total[i] * 1e3:+.2f}" for i, a in enumerate(AXES)) + " um)")
    for f in files:
        header = [line for line in f.read_text().splitlines() if line.startswith("; warning")]
        assert any("not zero at the map's reference position" in h and text in h
                   for h in header), f.name
    fit = stated(inp, "sinumerik")["fit"]  # and what a re-check would show (finding 25)
    assert fit.recheck_text().startswith("; as a re-check map shows it")
    for f in files:
        assert f";{fit.recheck_text()[1:]}" in f.read_text().splitlines(), f.name
    said = stated(inp, "sinumerik")["warnings"]
    assert sum(text in w.text for w in said) == 1
    heid = stated(inp, "heidenhain")["warnings"]
    assert sum("own column are not zero" in w.text and text in w.text for w in heid) == 1
    comps = {"tables": "lines", "extrapolation": "model"}
    assert not any("not zero" in w.text for w in stated(inp, "sinumerik", comps)["warnings"])
    files = write_sinumerik(inp, tmp_path / "lines", **comps)
    assert not any("not zero" in f.read_text() for f in files)


def test_the_header_states_the_modelled_error_before_the_tables(tmp_path: Path) -> None:
    """Review 5 S4: the header's "modelled volumetric error … RMS …, max …" (before the
    tables) against the simulator's truth itself: |e| of the model on a 31³ grid over the
    travel at tool offset 0 for the max (the grid's is a lower bound of the refined one,
    within 1 % for these smooth components), and the RMS over the volume by numpy's
    Gauss-Legendre rule, to the header's 0.01 µm."""
    model = ErrorModel.default()
    inp = make_input(model)
    _enc, _cec, comments = read_export(write_sinumerik(inp, tmp_path))
    line = next(c for c in comments if "modelled volumetric error" in c)
    rms, peak = (float(v) for v in re.findall(
        r"modelled volumetric error \(tool offset 0, 0, 0 mm\) RMS (\S+) um, max (\S+) um",
        line)[0])
    axes = [np.linspace(*TRAVEL[a], 31) for a in AXES]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    e = np.linalg.norm(model.error(p), axis=1) * 1e3
    assert e.max() * 0.999 <= peak <= e.max() * 1.01, (peak, e.max())
    # the RMS over the volume: numpy's 12-point Gauss-Legendre rule per axis (|e|² of these
    # cubic components is a polynomial of degree ≤ 6 per axis: exact)
    x, w = np.polynomial.legendre.leggauss(12)
    axes = [(lo + hi) / 2 + (hi - lo) / 2 * x for lo, hi in (TRAVEL[a] for a in AXES)]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    weights = np.einsum("i,j,k->ijk", w, w, w).ravel() / 8.0
    e2 = np.sum(model.error(p) ** 2, axis=1) * 1e6
    assert rms == pytest.approx(float(np.sqrt(weights @ e2)), abs=0.006), line
