"""The export's warnings: the LinuxCNC trim at home, a reference outside the measured range.

Through the real entry point (app.cli.main), warnings on stderr as ``volmap export: warning:``
lines, exit status 0. Truth:

- LinuxCNC applies no trim until a joint first moves (docs/export-linuxcnc.md), so what the
  operator meets at home is the trim of the written COMP_FILE there, read by LinuxCNC's own
  rules (drivers/sim/compensation.read_comp_file: fgets/sscanf, float trims, linear between
  entries). The warning states it per axis to 0.01 µm; it is given above the threshold
  (1 µm, or ``--set home_trim_limit``), tested from both sides of it.
- The map of tests/test_export_linuxcnc.model_json was measured 100 mm inside the travel
  (tests/test_errormap.simulated_csv), its reference position is 0, 0, 0: outside the measured
  range on every axis. A map whose reference lies inside gets no such warning.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from drivers.sim.compensation import read_comp_file
from reports.export.base import AXES
from tests.test_compensation_table import export
from tests.test_export_linuxcnc import model_json  # noqa: F401  (the fixture)

MEASURED = {"X": (100.0, 1400.0), "Y": (100.0, 1100.0), "Z": (-900.0, -100.0)}


def warnings_of(err: str) -> list[str]:
    lines = err.strip().splitlines()
    assert all(line.startswith("volmap export: warning: ") for line in lines), err
    return [line.removeprefix("volmap export: ") for line in lines]


def trims_at(folder: Path, home: dict[str, float]) -> dict[str, float]:
    """The forward trim at ``home`` of each written COMP_FILE, by LinuxCNC's rules, mm."""
    return {a: float(read_comp_file(folder / f"{a.lower()}-comp.txt").trim(
        np.array([home[a]]))[0]) for a in AXES}


def home_warning(found: list[str]) -> str:
    hits = [w for w in found if "trim at the home position" in w]
    assert len(hits) <= 1, found
    return hits[0] if hits else ""


def test_linuxcnc_warns_of_the_trim_at_home(model_json: Path, tmp_path: Path,  # noqa: F811
                                            capsys) -> None:
    code, _out, err = export(model_json, tmp_path / "l", "linuxcnc",
                             "--set", "backlash=0", capsys=capsys)
    assert code == 0, err
    home = {a: 0.0 for a in AXES}  # the map's reference position, inside the travel
    trims = trims_at(tmp_path / "l", home)
    worst = max(abs(v) for v in trims.values())
    assert worst > 0.001  # least-squares tables are not zero at home (the mean Abbe effect)
    line = home_warning(warnings_of(err))
    assert line.startswith("warning: the tables' trim at the home position (X 0, Y 0, Z 0 mm) "
                           "is " + ", ".join(f"{a} {trims[a] * 1e3:+.2f} µm" for a in AXES)
                           + ", above 1 µm: "), line
    assert "move each joint once" in line and "--tables lines --extrapolation model" in line
    ini = (tmp_path / "l" / "ini-snippet.ini").read_text(encoding="utf-8")
    assert "# " + line.replace("µ", "u") in ini.splitlines()
    assert ini.isascii()
    # the threshold from both sides (the trim read back is the float32 one: a relative 1e-6)
    for limit, warned in ((worst * (1 - 1e-5), True), (worst * (1 + 1e-5), False)):
        code, _out, err = export(model_json, tmp_path / f"l{warned}", "linuxcnc",
                                 "--set", "backlash=0", "--set",
                                 f"home_trim_limit={limit!r}", capsys=capsys)
        assert code == 0, err
        assert bool(home_warning(warnings_of(err))) is warned, (limit, err)


def test_linuxcnc_home_position_and_lines_tables(model_json: Path, tmp_path: Path,  # noqa: F811
                                                 capsys) -> None:
    home = {"X": 700.0, "Y": 250.0, "Z": -400.0}
    code, _out, err = export(model_json, tmp_path / "h", "linuxcnc", "--set", "backlash=0", "--set",
                             "home=X=700,Y=250,Z=-400", "--set", "home_trim_limit=0",
                             capsys=capsys)
    assert code == 0, err
    trims = trims_at(tmp_path / "h", home)
    line = home_warning(warnings_of(err))
    assert "(X 700, Y 250, Z -400 mm) is " + ", ".join(
        f"{a} {trims[a] * 1e3:+.2f} µm" for a in AXES) in line, line
    # --tables lines --extrapolation model: the component values, zero at the map's reference
    # position (its home); the warning's advice
    code, _out, err = export(model_json, tmp_path / "n", "linuxcnc",
                             "--set", "backlash=0", "--tables", "lines",
                             "--extrapolation", "model", capsys=capsys)
    assert code == 0, err
    assert max(abs(v) for v in trims_at(tmp_path / "n", {a: 0.0 for a in AXES}).values()) < 1e-9
    assert home_warning(warnings_of(err)) == ""
    # a home outside the travel is refused in one line, nothing written
    code, _out, err = export(model_json, tmp_path / "o", "linuxcnc",
                             "--set", "backlash=0", "--set", "home=X=1600",
                             capsys=capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "home.X: 1600 mm is outside the travel" in lines[0]
    assert not (tmp_path / "o").exists()


def expected_reference_text(values: dict[str, float], axes) -> str:
    return ", ".join(f"{a} = {values[a]:g} mm (measured {MEASURED[a][0]:g}..{MEASURED[a][1]:g} "
                     "mm)" for a in axes)


@pytest.mark.parametrize("fmt", ["linuxcnc", "sinumerik", "heidenhain", "fanuc"])
def test_reference_outside_the_measured_range_is_named(model_json: Path, tmp_path: Path,  # noqa: F811
                                                       capsys, fmt) -> None:
    code, _out, err = export(model_json, tmp_path / fmt, fmt,
                             *(["--set", "backlash=0"] if fmt == "linuxcnc" else []),
                             capsys=capsys)
    assert code == 0, err
    found = [w for w in warnings_of(err) if "trim at the home position" not in w
             and "does not record whether the controller's compensation" not in w
             and "are not zero at the map's reference position" not in w
             and not w.startswith("warning: sign assumed")]  # tests/test_export_sign.py
    zero = {a: 0.0 for a in AXES}
    assert found[0].startswith("warning: the map is zero at its reference position "
                               + expected_reference_text(zero, AXES) + ", outside the measured "
                               "range: the map extrapolates there"), found[0]
    if fmt != "fanuc":
        assert len(found) == 1, found
        return
    assert len(found) == 2, found
    assert found[1].startswith("warning: FANUC's compensation is zero at its reference position "
                               + expected_reference_text(zero, AXES)), found[1]
    params = (tmp_path / fmt / "PARAMETERS.TXT").read_text(encoding="utf-8")
    assert found[0] in params and found[1] in params
    # FANUC's reference position inside the measured range on X and Y: only Z is named
    code, _out, err = export(model_json, tmp_path / "f2", "fanuc", "--set",
                             "reference_position=X=600,Y=400,Z=0", capsys=capsys)
    assert code == 0, err
    pinned = [w for w in warnings_of(err) if w.startswith("warning: FANUC's")]
    assert len(pinned) == 1 and "reference position Z = 0 mm (measured -900..-100 mm), " \
        "outside" in pinned[0], pinned


def test_no_reference_warning_inside_the_measured_range() -> None:
    from drivers.sim.machine_model import ErrorModel
    from reports.export.stated import reference_warnings
    from tests.test_export_sinumerik import make_input

    inp = dataclasses.replace(make_input(ErrorModel.default()), measured_range=MEASURED,
                              reference={"X": 100.0, "Y": 1100.0, "Z": -500.0})
    assert reference_warnings(inp, "sinumerik") == []  # on the edges: measured
    assert reference_warnings(inp, "fanuc", {"X": 100.0, "Y": 600.0, "Z": -900.0}) == []
    outside = dataclasses.replace(inp, reference={"X": 100.0, "Y": 1100.001, "Z": -500.0})
    (w,) = reference_warnings(outside, "sinumerik")
    assert "Y = 1100 mm (measured 100..1100 mm)" in w.text and "X =" not in w.text
    assert re.search(r"lies outside the measured range: Y 1100 \(measured 100\.\.1100\) mm$",
                     w.short), w.short
