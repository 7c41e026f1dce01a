"""drivers/linuxcnc_files.py against LinuxCNC 2.9's own rules, one rule per test (review 7).

Each expectation is LinuxCNC's behaviour as its source has it, not the project's writer read back:
``IniFile::Find`` takes the first value of a repeated key; ``[JOINT_n]COMP_FILE_TYPE`` defaults
to 0 (``inijoint.cc``: ``comp_file_type = 0`` before the ``Find``); ``compute_screw_comp``
uses the forward table unless the joint moves down (``vel_cmd < 0``); ``halcmd`` ends a line
at ``#``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drivers.linuxcnc_files import CompTable, read_ini, read_linuxcnc, read_matrixkins


def test_a_joint_at_rest_is_trimmed_by_the_forward_table() -> None:
    """Direction 0 takes the forward trims, as no direction does (``CompTable.trim``: the
    simulated controller's stop approached by no move, such as the home position)."""
    table = CompTable(np.array([0.0, 100.0]), np.array([0.001, 0.003]),
                      np.array([-0.002, -0.004]))
    q = np.array([0.0, 50.0, 100.0])
    assert table.trim(q, 0.0) == pytest.approx([0.001, 0.002, 0.003], abs=1e-9)
    assert table.trim(q, 1.0) == pytest.approx([0.001, 0.002, 0.003], abs=1e-9)
    assert table.trim(q, -1.0) == pytest.approx([-0.002, -0.003, -0.004], abs=1e-9)


def test_a_repeated_ini_key_keeps_its_first_value(tmp_path: Path) -> None:
    ini = tmp_path / "machine.ini"
    ini.write_text("[JOINT_0]\nCOMP_FILE = first.txt\n# COMP_FILE = comment.txt\n"
                   "COMP_FILE = second.txt\n[JOINT_1]\n; a comment\nTYPE = LINEAR\n")
    assert read_ini(ini) == {"JOINT_0": {"COMP_FILE": "first.txt"},
                             "JOINT_1": {"TYPE": "LINEAR"}}


def test_comp_file_type_defaults_to_0_positions_not_trims(tmp_path: Path) -> None:
    """Without COMP_FILE_TYPE the file holds (nominal, forward position, reverse position):
    LinuxCNC trims by nominal − position."""
    (tmp_path / "x-comp.txt").write_text("0 0.001 -0.002\n100 100.003 99.996\n")
    (tmp_path / "machine.ini").write_text("[JOINT_0]\nCOMP_FILE = x-comp.txt\n")
    x = read_linuxcnc(tmp_path / "machine.ini").tables[0]
    assert x.forward == pytest.approx([-0.001, -0.003], abs=1e-12)
    assert x.reverse == pytest.approx([0.002, 0.004], abs=1e-12)
    (tmp_path / "machine.ini").write_text(
        "[JOINT_0]\nCOMP_FILE = x-comp.txt\nCOMP_FILE_TYPE = 1\n")
    x = read_linuxcnc(tmp_path / "machine.ini").tables[0]
    assert x.forward == pytest.approx([0.001, 100.003], abs=1e-12)


def test_a_hal_line_ends_at_its_comment(tmp_path: Path) -> None:
    hal = tmp_path / "kins.hal"
    hal.write_text("setp matrixkins.C_xy 0.001 # squareness of X to Y, mm/mm\n"
                   "# setp matrixkins.C_xz 5\n"
                   "setp matrixkins.C_yz -0.002\n")
    c = read_matrixkins(hal)
    expected = np.eye(3)
    expected[0, 1], expected[1, 2] = 0.001, -0.002
    assert np.array_equal(c, expected)
