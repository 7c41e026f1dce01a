"""HEIDENHAIN export: *.COM compensation value tables and the *.CMA assignment, read back by the
table rules in docs/export-heidenhain.md.

The reader: line 1 ``BEGIN <NAME>.<EXT> [MM|INCH]`` naming the file; line 2 the column names,
whose positions fix the columns (a column runs from its name to the next name); one row per line,
cut at those positions; ``[END]`` as the last line. *.COM: NR runs 0, 1, …; AXISPOS strictly
increasing; one column per compensated axis. *.CMA: [axis of a *.COM column] =
F(axis of the *.CMA column the *.COM is entered in); the line marked ``*`` in ACTIVE is active.
Between compensation points the control interpolates linearly. Truth: the simulator's
ErrorModel.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from test_export_sinumerik import TRAVEL, make_input, node_grid, translations_only

from drivers.sim.machine_model import ErrorModel
from reports.export.base import AXES, ExportError
from reports.export.heidenhain import write_heidenhain
from tests.test_export_linuxcnc import model_json  # noqa: F401  (the fixture)

_BEGIN = re.compile(r"^BEGIN (?P<name>[A-Z0-9_]+)\.(?P<ext>[A-Z]{3})(?P<unit> MM| INCH)?$")
_COLUMN = re.compile(r"[A-Za-z0-9_:.\-]+")
_NUMBER = re.compile(r"^[+-]?\d+(\.\d+)?$")


def read_table(path: Path) -> dict:
    """{"name", "ext", "unit", "columns", "rows"} of a HEIDENHAIN table file."""
    text = path.read_bytes().decode("ascii")
    assert text.endswith("\n") and "\t" not in text and "\r" not in text
    lines = text.split("\n")[:-1]
    head = _BEGIN.match(lines[0])
    assert head, f"{path.name}: first line {lines[0]!r}"
    assert f"{head['name']}.{head['ext']}" == path.name.upper()
    assert lines[-1] == "[END]" and "[END]" not in lines[:-1]
    header = lines[1]
    starts = [(m.group(), m.start()) for m in _COLUMN.finditer(header)]
    assert starts and starts[0][1] == 0
    names = [n for n, _ in starts]
    assert len(set(names)) == len(names)
    bounds = [s for _, s in starts] + [None]
    rows = []
    for line in lines[2:-1]:
        row = {}
        for (name, start), end in zip(starts, bounds[1:], strict=True):
            cell = line[start:end]
            if end is not None:
                # a value may not run into the next column
                assert cell == "" or cell[-1] == " " or len(line) <= end, (line, name)
            row[name] = cell.strip()
        rows.append(row)
    return {"name": head["name"], "ext": head["ext"], "unit": (head["unit"] or "").strip(),
            "columns": names, "rows": rows}


def read_com(path: Path, max_points: int = 256) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    table = read_table(path)
    assert table["ext"] == "COM" and table["unit"] == "MM"
    cols = table["columns"]
    assert cols[:2] == ["NR", "AXISPOS"] and len(cols) > 2
    rows = table["rows"]
    assert 2 <= len(rows) <= max_points
    assert [r["NR"] for r in rows] == [str(i) for i in range(len(rows))]
    for r in rows:
        for c in cols[1:]:
            assert _NUMBER.match(r[c]), (c, r[c])
    pos = np.array([float(r["AXISPOS"]) for r in rows])
    assert np.all(np.diff(pos) > 0), "AXISPOS must be strictly increasing"
    return pos, {c: np.array([float(r[c]) for r in rows]) for c in cols[2:]}


def read_export(out: Path, cma: str = "CONFIG.CMA", max_points: int = 256):
    """[(argument axis, AXISPOS, {compensated axis: values})] of the active CMA line."""
    table = read_table(out / cma)
    assert table["ext"] == "CMA"
    cols = table["columns"]
    assert cols[0] == "NR" and cols[-1] == "ACTIVE"
    active = [r for r in table["rows"] if r["ACTIVE"] == "*"]
    assert len(active) == 1
    out_tables = []
    for axis in cols[1:-1]:
        com = active[0][axis]
        if not com:
            continue
        pos, values = read_com(out / com, max_points)
        out_tables.append((axis, pos, values))
    return out_tables


def control_error(tables, p: np.ndarray, names=None) -> np.ndarray:
    names = names or {"X": "X", "Y": "Y", "Z": "Z"}
    index = {v: AXES.index(k) for k, v in names.items()}
    out = np.zeros_like(p)
    for arg, pos, values in tables:
        q = p[:, index[arg]]
        assert np.all((q >= pos[0]) & (q <= pos[-1]))  # the rule beyond the ends is not known
        for axis, v in values.items():
            out[:, index[axis]] += np.interp(q, pos, v)
    return out


def test_files_framing_and_values(tmp_path):
    model = ErrorModel.default()
    inp = make_input(model)
    files = write_heidenhain(inp, tmp_path, tables="lines")
    assert [f.name for f in files] == ["VOLMAP_X.COM", "VOLMAP_Y.COM", "VOLMAP_Z.COM",
                                       "CONFIG.CMA"]
    tables = read_export(tmp_path)
    assert [t[0] for t in tables] == ["X", "Y", "Z"]
    sq = model.squareness
    for arg, pos, values in tables:
        np.testing.assert_allclose(pos, inp.positions(arg), atol=5e-5)
        assert sorted(values) == ["X", "Y", "Z"]
        for out, v in values.items():
            expected = model.component(f"E{out}{arg}", pos)
            if (arg, out) == ("Y", "X"):
                expected = expected - sq["EC0Y"] * pos
            elif (arg, out) == ("Z", "X"):
                expected = expected + sq["EB0Z"] * pos
            elif (arg, out) == ("Z", "Y"):
                expected = expected - sq["EA0Z"] * pos
            np.testing.assert_allclose(v, expected, atol=5.1e-5)  # 4 decimals


def test_tables_reproduce_the_rigid_translation_model_machine_tool(tmp_path):
    """Independent truth: without angular errors the tables are the model (at the points)."""
    base = ErrorModel.default()
    comps = {k: v for k, v in base.components.items() if k[1] in "XYZ"}
    model = ErrorModel(("Z",), ("Y", "X"), comps, dict(base.squareness),
                       reference=(300.0, 200.0, -400.0))
    inp = make_input(model)
    write_heidenhain(inp, tmp_path, decimals=6, tables="lines")
    tables = read_export(tmp_path)
    p = node_grid(inp)
    np.testing.assert_allclose(control_error(tables, p), model.error(p), atol=2e-6)
    x_pos, x_values = tables[0][1], tables[0][2]
    np.testing.assert_allclose(x_values["X"], -model.component("EXX", x_pos), atol=1e-6)


def test_interpolation_between_points_and_custom_names(tmp_path):
    model = translations_only(ErrorModel.default())
    inp = make_input(model, pitch={"X": 25.0, "Y": 25.0, "Z": 25.0})
    names = {"X": "X", "Y": "Y", "Z": "W"}
    files = write_heidenhain(inp, tmp_path, axis_names=names, prefix="M1_", cma_name="m1.cma")
    assert [f.name for f in files][-1] == "M1.CMA"
    tables = read_export(tmp_path, "M1.CMA")
    assert [t[0] for t in tables] == ["X", "Y", "W"]
    rng = np.random.default_rng(5)
    lo = np.array([TRAVEL[a][0] for a in AXES])
    hi = np.array([TRAVEL[a][1] for a in AXES])
    p = lo + (hi - lo) * rng.random((200, 3))
    np.testing.assert_allclose(control_error(tables, p, names), model.error(p), atol=2e-4)


def test_squareness_none(tmp_path):
    model = ErrorModel.default()
    write_heidenhain(make_input(model), tmp_path, squareness="none", tables="lines")
    y_pos, y_values = read_export(tmp_path)[1][1:]
    np.testing.assert_allclose(y_values["X"], model.component("EXY", y_pos), atol=5.1e-5)


def test_refuses_too_many_points(tmp_path):
    inp = make_input(ErrorModel.default(), pitch={"X": 5.0, "Y": 100.0, "Z": 100.0})
    with pytest.raises(ExportError) as err:
        write_heidenhain(inp, tmp_path / "a")
    msg = str(err.value)
    assert "VOLMAP_X.COM" in msg and "301" in msg and "256" in msg
    assert not (tmp_path / "a").exists()
    write_heidenhain(inp, tmp_path / "b", max_points=301)
    read_export(tmp_path / "b", max_points=301)
    with pytest.raises(ExportError, match="in total"):
        write_heidenhain(inp, tmp_path / "c", max_points=400, max_total_points=300)
    assert not (tmp_path / "c").exists()


def test_refuses_values_and_positions_it_cannot_write(tmp_path):
    base = ErrorModel.default()
    comps = dict(base.components)
    comps["EZX"] = (0.0, -2.0e-6)  # −4.5 mm at x = 1500
    inp = make_input(ErrorModel(base.tool_chain, (), comps, dict(base.squareness)))
    with pytest.raises(ExportError, match=r"VOLMAP_X\.COM column Z.*-4\.5.*beyond ±1 mm"):
        write_heidenhain(inp, tmp_path / "a", tables="lines")
    travel = {"X": (0.0, 2.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
    inp = make_input(translations_only(base), travel, {"X": 0.4, "Y": 100.0, "Z": 100.0})
    with pytest.raises(ExportError, match="strictly increasing"):
        write_heidenhain(inp, tmp_path / "b", decimals=0, tables="lines")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_refuses_bad_arguments_and_missing_components(tmp_path):
    inp = make_input(ErrorModel.default())
    for kwargs, match in (({"squareness": "separate"}, "squareness"),
                          ({"axis_names": {"X": "x"}}, "axis_names"),
                          ({"axis_names": {"X": "NR"}}, "columns"),
                          ({"axis_names": {"Z": "Y"}}, "distinct"),
                          ({"prefix": "a b"}, "prefix"),
                          ({"cma_name": "config.txt"}, "cma"),
                          ({"max_points": 1}, "max_points")):
        with pytest.raises(ExportError, match=match):
            write_heidenhain(inp, tmp_path, **kwargs)
    with pytest.raises(ExportError, match="EXZ"):
        write_heidenhain(make_input(ErrorModel.default(), drop=("EXZ",)), tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_tnc4xx_is_refused_with_what_is_missing(tmp_path):
    """The TNC 4xx generation is refused before anything else, naming what the public sources
    leave open (the file layout) and what they settle (datum, 2^n spacing, 0 at the datum, 256)."""
    inp = make_input(ErrorModel.default())
    for kwargs in ({}, {"max_points": 1}):  # refused first, whatever else is asked
        with pytest.raises(ExportError) as err:
            write_heidenhain(inp, tmp_path / "o", generation="tnc4xx", **kwargs)
        msg = str(err.value)
        assert msg.startswith("generation tnc4xx: not written")
        for part in ("datum", "2^n x 0.1 um", "0 at the datum", "256 points", "laid out",
                     "generation=tnc640", "docs/export-heidenhain.md"):
            assert part in msg, part
        assert "\n" not in msg
    assert not (tmp_path / "o").exists()
    with pytest.raises(ExportError, match="generation must be"):
        write_heidenhain(inp, tmp_path / "o", generation="tnc426")


def test_export_command_tnc4xx_refused(model_json, tmp_path, capsys):  # noqa: F811
    from tests.test_export_linuxcnc import run_cli

    code, out, err = run_cli(["export", str(model_json), "--format", "heidenhain", "-o",
                              str(tmp_path / "h"), "--set", "generation=tnc4xx"], capsys)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "generation tnc4xx: not written" in err and "Traceback" not in err
    assert not (tmp_path / "h").exists()
    code, _out, err = run_cli(["export", str(model_json), "--format", "heidenhain", "-o",
                               str(tmp_path / "h"), "--set", "generation=tnc640"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "h").iterdir()) == [
        "CONFIG.CMA", "README.txt", "VOLMAP_X.COM", "VOLMAP_Y.COM", "VOLMAP_Z.COM"]
