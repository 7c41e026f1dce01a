"""LinuxCNC's tables carry the joints' backlash (review 2, finding 37).

LinuxCNC ignores ``[JOINT_n] BACKLASH`` while a COMP_FILE is loaded: ``compute_screw_comp``
(src/emc/motion/control.c) uses ``±0.5 * joint->backlash`` only in its branch for a joint
without comp entries (its own comment: a one-entry table of fwd_trim = +b/2, rev_trim = −b/2
gives exactly that result). The tables volmap writes must therefore carry b: forward = trim +
b/2, reverse = trim − b/2, and the export is refused until b is stated. Read back here by
drivers/sim/compensation.read_comp_file, which follows LinuxCNC's loader (fgets/sscanf, float
trims); the real LinuxCNC 2.9: tests/test_linuxcnc.py::test_backlash_in_the_tables_replaces_
joint_backlash.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drivers.sim.compensation import read_comp_file
from tests.test_compensation_table import export
from tests.test_export_linuxcnc import model_json  # noqa: F401  (the fixture)

BACKLASH = {"X": 0.012, "Y": 0.008, "Z": 0.0}
#: float32 trims (|trim| <= 0.1 mm): 6e-9 mm each
FLOAT_TOL = 2e-8


def tables(folder: Path) -> dict:
    return {a: read_comp_file(folder / f"{a.lower()}-comp.txt", 1) for a in "XYZ"}


def test_tables_carry_the_stated_backlash_by_linuxcncs_rule(model_json: Path,  # noqa: F811
                                                            tmp_path: Path, capsys) -> None:
    code, _out, err = export(model_json, tmp_path / "b0", "linuxcnc", "--set", "backlash=0",
                             capsys=capsys)
    assert code == 0, err
    code, out, err = export(model_json, tmp_path / "b", "linuxcnc", "--set",
                            "backlash=X=0.012,Y=0.008,Z=0", capsys=capsys)
    assert code == 0, err
    none, lash = tables(tmp_path / "b0"), tables(tmp_path / "b")
    rng = np.random.default_rng(37)
    for a, b in BACKLASH.items():
        t0, t = none[a], lash[a]
        assert t.errors == [] and t.lines_read == t.nominal.size
        np.testing.assert_array_equal(t0.forward, t0.reverse)  # no approach direction: none
        np.testing.assert_allclose(t.forward, t0.forward + b / 2, atol=FLOAT_TOL)
        np.testing.assert_allclose(t.reverse, t0.reverse - b / 2, atol=FLOAT_TOL)
        # as LinuxCNC applies them: a reversal anywhere steps the trim by b
        q = rng.uniform(t.nominal[0], t.nominal[-1], 50)
        np.testing.assert_allclose(t.trim(q, 1.0) - t.trim(q, -1.0), b, atol=FLOAT_TOL)
    # the command, the INI snippet and README.txt say that the tables replace BACKLASH
    for text in (out, (tmp_path / "b" / "ini-snippet.ini").read_text(),
                 (tmp_path / "b" / "README.txt").read_text()):
        flat = " ".join(text.split())
        assert ("[JOINT_n] BACKLASH: LinuxCNC ignores it while a COMP_FILE is loaded "
                "(src/emc/motion/control.c, compute_screw_comp); these tables replace it") in flat
        assert "X b = 0.012 mm, Y b = 0.008 mm, Z b = 0 mm" in flat
    ini = (tmp_path / "b" / "ini-snippet.ini").read_text()
    assert "# axis X; keep your BACKLASH = line: ignored with this COMP_FILE, this table " \
           "carries backlash 0.012 mm (+-b/2)" in ini
    assert ini.isascii()
    assert "backlash stated 0 for every joint" in (tmp_path / "b0" / "ini-snippet.ini").read_text()


def test_export_refused_until_the_backlash_is_stated(model_json: Path, tmp_path: Path,  # noqa: F811
                                                     capsys) -> None:
    def refused(target: Path, *extra: str) -> str:
        code, out, err = export(model_json, target, "linuxcnc", *extra, capsys=capsys)
        assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
        assert err.startswith("volmap: error: ") and "Traceback" not in err
        assert not target.exists()  # nothing written
        return err

    err = refused(tmp_path / "none")
    assert "--format linuxcnc: state the joints' backlash first: LinuxCNC ignores [JOINT_n] " \
           "BACKLASH while a COMP_FILE is loaded" in err and "--set backlash=0" in err
    assert "Y, Z not stated" in refused(tmp_path / "part", "--set", "backlash=X=0.01")
    assert "must be 0 … 1 mm" in refused(tmp_path / "neg", "--set", "backlash=-0.001")
    # the machine file's [compensation.linuxcnc] states it: written, and the options say whence
    machine = tmp_path / "machine.toml"
    from tests.test_errormap import MACHINE

    machine.write_text(MACHINE + "\n[compensation.linuxcnc]\nbacklash = { X = 0.012, "
                       "Y = 0.008, Z = 0.0 }\n")
    code, out, err = export(model_json, tmp_path / "m", "linuxcnc", "--machine", str(machine),
                            capsys=capsys)
    assert code == 0, err
    assert f"backlash X=0.012,Y=0.008,Z=0 ({machine}, line" in out
    np.testing.assert_allclose(tables(tmp_path / "m")["X"].forward
                               - tables(tmp_path / "m")["X"].reverse, 0.012, atol=FLOAT_TOL)


def test_plan_linuxcnc_backlash_rules() -> None:
    """backlash_of by hand: one number for every axis, all three axes or none, 0 … 1 mm."""
    from reports.export.base import ExportError
    from reports.export.linuxcnc import backlash_of

    assert backlash_of(None) is None
    assert backlash_of(0.005) == {"X": 0.005, "Y": 0.005, "Z": 0.005}
    assert backlash_of({"X": 0.01, "Y": 0, "Z": 1.0}) == {"X": 0.01, "Y": 0.0, "Z": 1.0}
    for bad, message in (({"X": 0.01}, "Y, Z not stated"), ({"X": 0, "Y": 0, "Z": 0, "A": 0},
                                                            "unknown axis 'A'"),
                         (-1e-9, "must be a number of mm in 0"), (1.0001, "0 … 1"),
                         (float("nan"), "not nan"), (True, "not True")):
        with pytest.raises(ExportError, match=message):
            backlash_of(bad)


def test_the_report_row_warns_of_an_unstated_backlash() -> None:
    """reports/export/stated.stated (the report's "Compensation tables" row): without a stated
    backlash the LinuxCNC row says the export would be refused; stated, no such warning."""
    from drivers.sim.machine_model import ErrorModel
    from reports.export.stated import stated
    from tests.test_export_linuxcnc import make_input

    inp = make_input(ErrorModel.default())
    unstated = [w for w in stated(inp, "linuxcnc")["warnings"] if "backlash" in w.text]
    assert [w.short for w in unstated] == ["backlash not stated: volmap export refuses until it "
                                           "is"]
    assert "LinuxCNC ignores [JOINT_n] BACKLASH while a COMP_FILE is loaded" in unstated[0].text
    said = stated(inp, "linuxcnc", {"backlash": 0.0})
    assert not [w for w in said["warnings"] if "backlash" in w.text]
    assert said["backlash"] == {"X": 0.0, "Y": 0.0, "Z": 0.0}
