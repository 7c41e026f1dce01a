"""Machine-file bounds at their edges (review 7 MC1, MC2): the Modbus map's base address must
leave room for the 36 registers (docs/machine-modbus.md), an axis's pitch may not exceed its
travel. One line naming the file, line and key; the value just inside the bound loads."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.errors import InputError
from procedures.machine import load_machine

ROOT = Path(__file__).resolve().parents[1]
MACHINE = (ROOT / "examples" / "machine-cmm.toml").read_text(encoding="utf-8")


def machine_with(tmp_path: Path, old: str, new: str) -> Path:
    assert old in MACHINE
    path = tmp_path / "machine.toml"
    path.write_text(MACHINE.replace(old, new, 1), encoding="utf-8")
    return path


def test_the_register_map_must_fit_below_65536(tmp_path: Path) -> None:
    assert load_machine(machine_with(tmp_path, "base = 0 ", "base = 65499 ")).controller.base \
        == 65499  # registers 65499 .. 65534
    with pytest.raises(InputError, match=r"base.*must leave room for the 36-register map, not "
                                         "65500") as info:
        load_machine(machine_with(tmp_path, "base = 0 ", "base = 65500 "))
    assert "machine.toml" in str(info.value) and "\n" not in str(info.value)


def test_a_pitch_longer_than_its_travel_is_refused(tmp_path: Path) -> None:
    """[axes.X] min 0, max 1500: a pitch of 1500 mm (two nodes) loads, 1501 mm is refused."""
    old = "max = 1500.0\npitch = 100.0"
    assert load_machine(machine_with(tmp_path, old, "max = 1500.0\npitch = 1500.0"))
    with pytest.raises(InputError, match="pitch 1501 mm is longer than the travel 1500 mm"
                       ) as info:
        load_machine(machine_with(tmp_path, old, "max = 1500.0\npitch = 1501.0"))
    assert "machine.toml" in str(info.value) and "\n" not in str(info.value)


def test_an_axis_whose_min_is_its_max_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="min 1500 mm must be less than max 1500 mm"):
        load_machine(machine_with(tmp_path, "min = 0.0\nmax = 1500.0",
                                  "min = 1500.0\nmax = 1500.0"))
