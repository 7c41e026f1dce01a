"""Every numeric ``volmap export --set`` key has a range, refused beyond it in one line.

Through the real entry point (app.cli.main). The ranges are written out here by hand (the
statement the code is held to), and every numeric key of app/export_settings.SETTINGS must be
in this table, so a new numeric key without a range fails. Each boundary is tested from both
sides: the bound itself is accepted, the nearest number beyond it (the next float, or the next
integer) is refused. An accepted value is seen to pass the setting's check by the export going
on to the next check: the source file, which these tests leave missing, so no map is fitted.
The machine file's ``[compensation.<format>]`` takes the same ranges (one case per kind).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from app.export_settings import SETTINGS
from tests.test_export_linuxcnc import run_cli

#: (format, key): (lo, hi, integer, per_axis_only). Lengths in mm, rapid traverse in mm/min.
RANGES = {
    ("sinumerik", "max_points"): (2, 100_000, True, False),
    ("sinumerik", "cec_max_points"): (2, 100_000, True, False),
    ("sinumerik", "encoder"): (0, 1, True, False),
    ("sinumerik", "first_cec_table"): (0, 999, True, False),
    ("sinumerik", "cec_max_sum"): (0.001, 10.0, False, False),
    ("sinumerik", "max_abs_value"): (0.001, 10.0, False, False),
    ("heidenhain", "max_points"): (2, 100_000, True, False),
    ("heidenhain", "max_total_points"): (2, 1_000_000, True, False),
    ("heidenhain", "max_abs_value"): (0.001, 10.0, False, False),
    ("fanuc", "detection_unit"): (1e-6, 0.01, False, False),
    ("fanuc", "interval"): (0.001, 10_000.0, False, False),
    ("fanuc", "reference_position"): (-1e6, 1e6, False, False),
    ("sinumerik", "reference_point"): (-1e6, 1e6, False, False),
    ("fanuc", "reference_point"): (0, 65_535, True, True),
    ("fanuc", "magnification"): (1, 100, True, False),
    ("fanuc", "axis_numbers"): (1, 32, True, True),
    ("fanuc", "max_increment"): (1, 32_767, True, False),
    ("fanuc", "max_point"): (1, 65_535, True, False),
    ("fanuc", "rapid_mm_min"): (1.0, 1e6, False, False),
    ("linuxcnc", "max_trim"): (0.001, 10.0, False, False),
    ("linuxcnc", "home"): (-1e6, 1e6, False, False),
    ("linuxcnc", "home_trim_limit"): (0.0, 1.0, False, False),
    ("linuxcnc", "backlash"): (0.0, 1.0, False, False),
    ("grid", "spacing"): (0.1, 10_000.0, False, False),
}


def _numeric(parse) -> bool:
    kind = getattr(parse, "kind", None)
    return kind in ("integer", "number") or (
        isinstance(kind, tuple) and kind[0] in ("per_axis", "axis_or_all")
        and getattr(kind[1], "kind", None) in ("integer", "number"))


def test_every_numeric_key_has_a_range_stated_here() -> None:
    numeric = {(f, k) for f, keys in SETTINGS.items() for k, p in keys.items() if _numeric(p)}
    assert numeric == set(RANGES)


def _cases():
    for (fmt, key), (lo, hi, integer, per_axis) in RANGES.items():
        if integer:
            sides = [(lo, True), (lo - 1, False), (hi, True), (hi + 1, False)]
        else:
            sides = [(lo, True), (math.nextafter(lo, -math.inf), False), (hi, True),
                     (math.nextafter(hi, math.inf), False)]
        for value, ok in sides:
            text = str(value) if integer else repr(float(value))
            yield pytest.param(fmt, key, ("Y=" if per_axis else "") + text, ok,
                               id=f"{fmt}-{key}-{text}")
    yield pytest.param("linuxcnc", "max_trim", "1e300", False, id="linuxcnc-max_trim-1e300")
    yield pytest.param("fanuc", "interval", "X=100,Z=1e-300", False, id="fanuc-interval-Z")


@pytest.mark.parametrize(("fmt", "key", "value", "accepted"), list(_cases()))
def test_boundaries_from_both_sides(tmp_path: Path, capsys, fmt, key, value, accepted) -> None:
    missing = tmp_path / "no-such-model.json"
    code, _out, err = run_cli(["export", str(missing), "--format", fmt, "-o",
                              str(tmp_path / "out"), "--set", f"{key}={value}"], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("volmap: error: "), err
    assert "Traceback" not in err and not (tmp_path / "out").exists()
    if accepted:  # past the setting's check, refused for the missing source
        assert "no-such-model.json" in lines[0] and "must be" not in lines[0], lines[0]
        return
    lo, hi, _integer, _per_axis = RANGES[(fmt, key)]
    assert lines[0].startswith(f"volmap: error: --set {key}={value}: "), lines[0]
    assert f"must be {lo:g} … {hi:g}" in lines[0], lines[0]
    if "=" in value:  # the axis is named
        assert f": {value.split('=')[-2][-1]}: must be" in lines[0], lines[0]


@pytest.mark.parametrize(("table", "value", "accepted"), [
    ("linuxcnc", "max_trim = 10.0", True),
    ("linuxcnc", "max_trim = 1e300", False),
    ("fanuc", "magnification = { X = 1, Y = 101 }", False),
    ("sinumerik", "encoder = 2", False),
])
def test_machine_file_takes_the_same_ranges(tmp_path: Path, capsys, table, value,
                                            accepted) -> None:
    from tests.test_compensation_table import line_of, machine_file

    machine = machine_file(tmp_path, f"\n[compensation.{table}]\n{value}\n")
    model = tmp_path / "not-a-model.json"  # read after the machine file: refused next
    model.write_text("{}", encoding="utf-8")
    code, _out, err = run_cli(["export", str(model), "--format", table, "-o",
                               str(tmp_path / "out"), "--machine", str(machine)], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    if accepted:
        assert "not-a-model.json: not a volmap error map" in lines[0], lines[0]
        return
    assert str(machine) in lines[0] and f"line {line_of(machine, value)}" in lines[0], lines[0]
    assert "must be" in lines[0], lines[0]
