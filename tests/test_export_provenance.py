"""README.txt in every export folder and the assumed sign (review 2, findings 8, 3, 20, 37).

- The opposite-sign figure is held against the written files read back by each controller's
  rules (the readers of tests/test_export_sinumerik.py, _heidenhain.py, _fanuc.py,
  _grid_isg.py): SINUMERIK with its CEC tables negated, HEIDENHAIN, FANUC and ISG (review 3,
  finding 12) with every value negated, on the grid of the stated residual; the same
  read-back with the written sign gives the stated residual.
- README.txt: the map's SHA-256 is hashlib's of model.json, the statements equal what the
  command prints and the headers hold, the one-node test's move is the files' own value at the
  node it names, user text is escaped, and an existing README.txt is not replaced without
  --force.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from reports.export.base import AXES
from tests.test_compensation_table import export
from tests.test_export_linuxcnc import model_json  # noqa: F401  (the fixture)

FORMATS = ("linuxcnc", "sinumerik", "heidenhain", "fanuc", "isg", "grid")
EXTRA = {"linuxcnc": ["--set", "backlash=0"]}
#: How far a figure recomputed from the files may lie from the printed one, µm: the printing
#: (0.005) and the files' decimals — SINUMERIK 6 (1 nm), HEIDENHAIN 4: each value rounded by
#: up to 0.05 µm, three tables on each coordinate, so |e - T| moves by up to 0.15·√3 µm;
#: FANUC's data are whole units, as the stated residual takes them.
TOL_UM = {"sinumerik": 0.006, "heidenhain": 0.27, "fanuc": 0.006, "linuxcnc": 0.006,
          "isg": 0.006}  # ISG: 1 nm, 1 nrad (over <= 1.5 m: 1.5 nm)
SIGN = re.compile(r"warning: sign assumed \((docs/export-[a-z-]+\.md)\): confirm with the "
                  r"one-node test before use .*?would leave RMS ([\d.]+) µm, max ([\d.]+) µm "
                  r"\(instead of RMS ([\d.]+) µm, max ([\d.]+) µm\)")


def grid_and_error(model: Path) -> tuple[np.ndarray, np.ndarray]:
    """The grid the stated residual is taken on (the fit volume: the measured range) and the
    map's error there, tool offset 0."""
    from app.compensation import compensation_input, load_map
    from reports.export.tables import evaluation_grid, fit_volume

    m, data = load_map(model)
    inp = compensation_input(m, data, data["kinematics"]["pitch"])
    grid = evaluation_grid(inp, fit_volume(inp))
    return grid, m.error(grid, np.zeros(3))


def left(e: np.ndarray, described: np.ndarray) -> tuple[float, float]:
    r = np.linalg.norm(e - described, axis=1) * 1e3
    return float(np.sqrt(np.mean(r**2))), float(r.max())


def read_back(fmt: str, folder: Path, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(what the written tables remove with their sign as written, with the opposite sign)
    at ``grid``, mm, from the files by the controller's rules."""
    if fmt == "sinumerik":
        from tests.test_export_sinumerik import control_error, read_export

        enc, cec, _ = read_export(sorted(folder.iterdir()))
        msec, cross = control_error(enc, {}, grid), control_error({}, cec, grid)
        return msec + cross, msec - cross  # only the CEC sign is assumed
    if fmt == "heidenhain":
        from tests.test_export_heidenhain import control_error, read_export

        same = control_error(read_export(folder), grid)
        return same, -same
    from tests.test_export_fanuc import (
        compensation_at_points,
        interval_mm,
        read_parameters,
        read_pitch,
    )

    if fmt == "isg":
        same = isg_kernel_error(folder, grid)
        return same, -same  # negate set on every axis: the kernel adds the error list
    data, params = read_pitch(folder / "PITCH.TXT"), read_parameters(folder / "PARAMETERS.TXT")
    text = (folder / "PARAMETERS.TXT").read_text(encoding="utf-8")
    comp = np.zeros_like(grid)
    for i, a in enumerate(AXES):
        k, c = compensation_at_points(data, params[a])
        ref = float(re.search(rf"axis {a}: reference position ([-\d.]+) mm", text).group(1))
        comp[:, i] = np.interp(grid[:, i], ref + k * interval_mm(params[a]), c)  # linear
    return -comp, comp  # the data are the correction: the error removed is −compensation


def isg_kernel_error(folder: Path, grid: np.ndarray) -> np.ndarray:
    """The error the ISG kernel describes at ``grid`` (tool offset 0), mm, from volcomp.csv
    parsed by the ISG CSV rules (tests/test_export_grid_isg.parse_isg_csv), each component
    linearly between its records (``interpolation GRID``, volcomp.lis), and DESIGN.md's first
    order model of the bridge CMM (chain YXZ, no workpiece axes): Δp = Σ_k δ_k + ε_k × r_k with
    r_Y = (x, 0, z), r_X = (0, 0, z), r_Z = 0, and Δx = −C0Y·y + B0Z·z, Δy = −A0Z·z."""
    from tests.test_export_grid_isg import parse_isg_csv

    lis = dict(line.split(None, 1) for line in (folder / "volcomp.lis").read_text()
               .splitlines() if line and not line.startswith("#"))
    assert (lis["chain"], lis["workpiece_axes"], lis["interpolation"]) == ("YXZ", "0", "GRID")
    (names, position), *blocks = parse_isg_csv((folder / "volcomp.csv").read_text())
    sq = dict(zip(names, position[0], strict=True))
    x, y, z = grid.T
    zero = np.zeros_like(x)
    arms = {"Y": np.stack([x, zero, z], 1), "X": np.stack([zero, zero, z], 1),
            "Z": np.zeros_like(grid)}
    out = np.zeros_like(grid)
    for header, rows in blocks:
        a = header[0]
        col = {n: np.interp(grid[:, "XYZ".index(a)], rows[:, 0], rows[:, j])
               for j, n in enumerate(header[1:], start=1)}
        delta = np.stack([col[f"E{d}{a}"] for d in "XYZ"], 1)
        eps = np.stack([col[f"E{d}{a}"] for d in "ABC"], 1)
        out += delta + np.cross(eps, arms[a])
    out[:, 0] += -sq["C0Y"] * y + sq["B0Z"] * z
    out[:, 1] += -sq["A0Z"] * z
    return out


@pytest.mark.parametrize("fmt", ["sinumerik", "heidenhain", "fanuc", "isg"])
def test_the_opposite_sign_figure_is_what_the_files_leave_negated(
        model_json: Path, tmp_path: Path, capsys, fmt: str) -> None:  # noqa: F811
    code, out, err = export(model_json, tmp_path / fmt, fmt, capsys=capsys)
    assert code == 0, err
    (found,) = SIGN.findall(err)
    doc, rms_opp, max_opp, rms, peak = found
    assert doc == f"docs/export-{'grid-isg' if fmt == 'isg' else fmt}.md"
    grid, e = grid_and_error(model_json)
    same, opposite = read_back(fmt, tmp_path / fmt, grid)
    # the stated residual, recomputed from the files with their sign: to the printed 0.01 µm
    assert left(e, same) == pytest.approx((float(rms), float(peak)), abs=TOL_UM[fmt])
    assert f"left by the tables: RMS {rms} um, max {peak} um" in out
    # with the opposite sign: what the warning says (measured: SINUMERIK 13.3 / 34.4 µm,
    # HEIDENHAIN 19.4 / 53.6 µm, FANUC 15.3 / 37.6 µm on this map against 2.35 / 10.32 µm;
    # ISG about twice the error, its error list leaving only the interpolation between records)
    assert left(e, opposite) == pytest.approx((float(rms_opp), float(max_opp)),
                                              abs=TOL_UM[fmt])
    assert float(rms_opp) > 2 * float(rms)
    # the README states the same, with its one-node test
    readme = (tmp_path / fmt / "README.txt").read_text(encoding="utf-8")
    assert f"SIGN ASSUMED ({doc}): confirm with the one-node test before use (below)" in readme
    assert f"would leave RMS {rms_opp} um, max {max_opp} um" in readme


def one_node(readme: str) -> tuple[np.ndarray, str, float]:
    """(position, axis, move mm) of README.txt's one-node test."""
    where = re.search(r"move to X ([-\d.]+), Y ([-\d.]+), Z ([-\d.]+) mm .*?measure the "
                      r"([XYZ]) position", readme)
    move = re.search(r"Expected: with (?:the compensation|it) on, [XYZ] stands ([-+\d.]+) um",
                     readme)
    assert where and move, readme
    p = np.array([[float(where.group(i)) for i in (1, 2, 3)]])
    return p, where.group(4), float(move.group(1)) * 1e-3


@pytest.mark.parametrize("fmt", ["sinumerik", "heidenhain", "fanuc", "linuxcnc", "isg"])
def test_the_one_node_test_names_the_files_own_move(model_json: Path, tmp_path: Path,  # noqa: F811
                                                    capsys, fmt: str) -> None:
    """The move README.txt expects at its node is the written tables' correction there, read
    back by the controller's rules (SINUMERIK: the CEC tables only, their sign is the one
    assumed; ISG, whose sign is assumed too: the kernel's rules applied to the error lists,
    review 5 N2)."""
    lash = {"X": 0.012, "Y": 0.008, "Z": 0.004}
    extra = ["--set", "backlash=X=0.012,Y=0.008,Z=0.004"] if fmt == "linuxcnc" else []
    code, _out, err = export(model_json, tmp_path / fmt, fmt, *extra, capsys=capsys)
    assert code == 0, err
    p, axis, move = one_node((tmp_path / fmt / "README.txt").read_text(encoding="utf-8"))
    i = AXES.index(axis)
    if fmt == "linuxcnc":
        from drivers.sim.compensation import read_comp_file

        table = read_comp_file(tmp_path / fmt / f"{axis.lower()}-comp.txt", 1)
        # the trim is added; without the COMP_FILE the INI's BACKLASH gives +b/2 after a move
        # in + (compute_screw_comp): the move is the difference
        expected = float(table.trim(p[:, i], 1.0)[0]) - lash[axis] / 2
    elif fmt == "sinumerik":
        from tests.test_export_sinumerik import control_error, read_export

        _enc, cec, _ = read_export(sorted((tmp_path / fmt).iterdir()))
        expected = -float(control_error({}, cec, p)[0, i])  # the error removed
    else:
        expected = -float(read_back(fmt, tmp_path / fmt, p)[0][0, i])
    assert move == pytest.approx(expected, abs=TOL_UM[fmt] * 1e-3)
    assert abs(move) > 1e-3  # a move a dial indicator shows


def test_every_export_folder_has_a_readme_with_its_provenance(model_json: Path,  # noqa: F811
                                                              tmp_path: Path, capsys) -> None:
    sha = hashlib.sha256(model_json.read_bytes()).hexdigest()
    made_from = json.loads((model_json.parent / "summary.json").read_text())["input"]
    for fmt in FORMATS:
        code, out, err = export(model_json, tmp_path / fmt, fmt, *EXTRA.get(fmt, []),
                                capsys=capsys)
        assert code == 0, err
        readme = (tmp_path / fmt / "README.txt").read_text(encoding="utf-8")
        lines = readme.splitlines()
        assert lines[0].startswith(f"volmap compensation tables: --format {fmt}, machine ")
        assert f"map: {model_json}; its model.json SHA-256 {sha}" in lines
        # the map's record of the tracker's certificate (review 3, finding 8): none here
        assert (f"session: input {made_from} (named by summary.json beside the map); "
                "tracker_calibration not recorded (no certificate in the session's record nor "
                "its plan)") in lines
        assert any(ln.startswith("written: ") and "UTC by volmap " in ln for ln in lines)
        # the statements the command prints, word for word
        printed = [ln.removeprefix("volmap export: ") for ln in out.splitlines()]
        thermal = next(ln for ln in printed if ln.startswith("THERMAL BASIS"))
        assert thermal in lines
        assert next(ln for ln in printed if ln.startswith("the map itself")).replace(
            "±", "+-") in lines
        if fmt in ("linuxcnc", "sinumerik", "heidenhain", "fanuc"):
            summary = next(ln for ln in printed if "left by the tables" in ln
                           and "the map itself" not in ln)
            assert summary in lines
            assert any(ln.startswith("axis X nodes: measured ") for ln in lines)
        assert any(ln.startswith("COMPENSATION STATE: the map does not record whether")
                   for ln in lines)  # this model.json records no state
        assert ("SIGN ASSUMED" in readme) is (fmt not in ("linuxcnc", "grid"))
        assert "One-node test" in readme
        if fmt in ("isg", "grid"):  # what the files hold: the ISO error (ISG), −error (grid),
            # as test_export_grid_isg's test_isg_csv_holds_iso_errors and
            # test_grid_csv_layout_and_sign read them back (review 7 CM5)
            holds = "error" if fmt == "isg" else "correction"
            assert any(ln.startswith(f"volumetric tables: the map's {holds} at the nodes ")
                       for ln in lines), readme
        files = sorted(p.name for p in (tmp_path / fmt).iterdir() if p.name != "README.txt")
        listed = lines[lines.index("Files") + 2:]
        assert [ln.split(":")[0] for ln in listed] == [
            f for f in [p.name for p in sorted((tmp_path / fmt).iterdir())] if f in files] \
            or sorted(ln.split(":")[0] for ln in listed) == files
        assert all(ln.isascii() for ln in lines)  # volmap's words: ASCII (µ written u)


def test_readme_escapes_user_text_and_is_not_replaced_without_force(
        model_json: Path, tmp_path: Path, capsys) -> None:  # noqa: F811
    """A session path with an escape sequence and a line break (a legal file name) is written
    escaped; so are session texts (defence in depth: the loaders refuse them). A folder
    holding a README.txt is not written into without --force."""
    from reports.export.readme import Provenance, readme_text

    odd = tmp_path / "evil\x1b[2J\nmap: forged\u202e.json"
    shutil.copy(model_json, odd)
    code, _out, err = export(odd, tmp_path / "g", "grid", capsys=capsys)
    assert code == 0, err
    readme = (tmp_path / "g" / "README.txt").read_text(encoding="utf-8")
    assert "\x1b" not in readme and "\u202e" not in readme
    assert "evil\\x1b[2J\\x0amap: forged\\u202e.json" in readme
    assert not any(ln.startswith("map: forged") for ln in readme.splitlines())
    # session metadata with control characters: escaped, cut at 200 characters
    from app.compensation import compensation_input, load_map

    m, data = load_map(model_json)
    inp = compensation_input(m, data, data["kinematics"]["pitch"])
    text = readme_text(inp, "grid", ["grid.csv"], Provenance(
        "s.h5", session={"operator": "A\r\n[JOINT_0]\nCOMP_FILE = x\x00" + "y" * 500}))
    line = next(ln for ln in text.splitlines() if ln.startswith("session: "))
    assert "\\x0d\\x0a[JOINT_0]\\x0aCOMP_FILE = x\\x00" in line and line.endswith("…")
    assert len(line) < 260 and not any(ln.startswith("[JOINT_0]") for ln in text.splitlines())
    # an existing README.txt is not replaced without --force
    folder = tmp_path / "kept"
    folder.mkdir()
    (folder / "README.txt").write_text("mine\n")
    code, _out, err = export(model_json, folder, "grid", capsys=capsys)
    assert code == 2 and "not empty (--force writes into it)" in err
    assert (folder / "README.txt").read_text() == "mine\n"
    code, _out, err = export(model_json, folder, "grid", "--force", capsys=capsys)
    assert code == 0, err
    assert (folder / "README.txt").read_text(encoding="utf-8").startswith("volmap compensation")
