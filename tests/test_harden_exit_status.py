"""Bad input through the real entry point ends in one ``volmap: error:`` line and exit status 2,
never a traceback (session 10, the hardening pass): the defects found, each held here.

Most cases run in-process (:func:`app.cli.main`); each fix has at least one check through
``python -m app.cli`` in a subprocess, where a traceback would print as Python prints it.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = [sys.executable, "-m", "app.cli"]


def run(*args, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([*PY, *(str(a) for a in args)], capture_output=True, text=True,
                          cwd=cwd, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})


def no_traceback(proc: subprocess.CompletedProcess) -> None:
    assert "Traceback" not in proc.stderr and "Error:" not in proc.stderr.replace(
        "volmap: error:", ""), proc.stderr


# ------------------------------------------------------------ 1. a note beyond ASCII (ISG, 840D)


@pytest.mark.parametrize(("fmt", "files"), [("isg", ["volcomp.csv", "volcomp.lis"]),
                                            ("sinumerik", ["AX_EEC.INI", "NC_CEC.INI"])])
def test_a_machine_file_named_beyond_ascii_in_the_thermal_note(tmp_path, demo_run, fmt,
                                                               files) -> None:
    """``--temperature 20`` of a map measured as-measured names the machine file in the
    THERMAL BASIS note of every header: a name beyond ASCII was a UnicodeEncodeError
    traceback (exit 1) from the ASCII writers of ISG and SINUMERIK; now a '?' for each such
    character, as in the machine name, and the export succeeds."""
    demo = demo_run(1).out
    data = json.loads((demo / "map" / "model.json").read_text(encoding="utf-8"))
    thermal = data["machine_state"]["thermal"]
    thermal["corrected"] = False
    thermal.pop("correction_ppm", None)
    model = tmp_path / "model.json"
    model.write_text(json.dumps(data), encoding="utf-8")
    machine = tmp_path / "maschine-gr\u00f6\u00dfe.toml"
    shutil.copy(demo / "machine.toml", machine)
    proc = run("export", model, "--format", fmt, "-o", tmp_path / "out", "--machine", machine,
               "--temperature", "20")
    no_traceback(proc)
    assert proc.returncode == 0, proc.stderr
    for name in files:
        text = (tmp_path / "out" / name).read_bytes().decode("ascii")
        assert "maschine-gr??e.toml's [thermal] expansion coefficient" in text, name


# ------------------------------------------ 3. stations in one plane (app/adjustment/checks.py)


def test_six_stations_on_a_circle_at_one_height_exit_2_naming_the_conic(tmp_path) -> None:
    """6 stations at one height on a circle around the grid: one flex beyond the datum (the
    rule of app/adjustment/checks.py), refused in one line that says why, although 6 in one
    plane elsewhere are solved (tests/test_coplanar_rule.py)."""
    import numpy as np

    from app.simulation import seed000

    a = np.linspace(0, 2 * np.pi, 7)[:6] + 0.3
    centre = [900.0, 700.0]
    stations = np.column_stack([centre[0] + 1300 * np.cos(a), centre[1] + 1300 * np.sin(a),
                                np.full(6, -1100.0)])
    table = tmp_path / "circle.csv"
    seed000(stations=stations).to_csv(table)
    proc = run("solve", table, "--out", tmp_path / "o")
    no_traceback(proc)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("volmap: error: ") and (
        "6 stations in one plane on one conic (a circle or an ellipse through all of them) "
        "leave 1 undetermined") in proc.stderr, proc.stderr
    assert not (tmp_path / "o").exists()


# ------------------------------------------- 4. identify_direct's nominal, to 1e-6 mm absolute


def test_map_direct_of_a_real_table_meets_the_nanometre_nominal(tmp_path) -> None:
    """The tolerance of app/errormap/direct.NOMINAL_TOLERANCE_MM (was np.allclose's 1e-5
    relative, 10 µm at 1 m) is met by what ``volmap map --direct`` builds from a measurement
    table (nominal and commanded + offset from the same cells), points 600 … 1200 mm out."""
    from tests.test_adversarial_io import SEED000, seed000_machine

    proc = run("map", SEED000, "--machine", seed000_machine(tmp_path), "--degree", "2",
               "--direct", "--out", tmp_path / "d")
    no_traceback(proc)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "d" / "model.json").exists()
