"""Review 3, finding 18 (small contradictions and wording), each through the real entry point
where it is user-visible: summary.json's largest u is README.txt's, the grid's README names
its own sign line, compare prints no ``z = -0.0``, and ``volmap map`` of a session a live run
is writing says so instead of "file not found"."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

from tests.test_compensation_table import export
from tests.test_export_linuxcnc import (
    model_json,  # noqa: F401  (the fixture)
    run_cli,
)


def test_summary_states_readmes_largest_u_beside_the_u_of_the_max(
        model_json: Path, tmp_path: Path, capsys) -> None:  # noqa: F811
    """README.txt's "U = 2u up to" is the largest u of the error vector in the measured region
    (tool offset 0); summary.json's ``grid_u_max_measured_region`` is the u of the volumetric
    max, which it bounds (a Rayleigh quotient: n̂ᵀ Σ n̂ <= λ_max); the largest is now beside it
    under its own name, with where."""
    code, _out, err = export(model_json, tmp_path / "g", "grid", capsys=capsys)
    assert code == 0, err
    readme = (tmp_path / "g" / "README.txt").read_text(encoding="utf-8")
    said = re.search(r"U = 2u up to ([\d.]+) um \(k = 2\) of the modelled error in the "
                     r"measured region \(at ([-\d.]+), ([-\d.]+), ([-\d.]+) mm\)", readme)
    assert said, readme
    vol = json.loads((model_json.parent / "summary.json").read_text())["volumetric_mm"]
    assert f"{2 * vol['grid_u_largest_measured_region'] * 1e3:.3g}" == said.group(1)
    assert vol["grid_u_largest_at_mm"] == [float(said.group(i)) for i in (2, 3, 4)]
    assert vol["grid_u_largest_measured_region"] >= vol["grid_u_max_measured_region"]


def test_grid_readme_names_the_files_own_sign_line(model_json: Path, tmp_path: Path,  # noqa: F811
                                                   capsys) -> None:
    code, _out, err = export(model_json, tmp_path / "g", "grid", capsys=capsys)
    assert code == 0, err
    readme = (tmp_path / "g" / "README.txt").read_text(encoding="utf-8")
    (line,) = [s for s in (tmp_path / "g" / "grid.csv").read_text().splitlines()
               if s.startswith("# sign: ")]
    assert f"sign: the file's own sign line (volmap's own format, no controller's source): " \
           f"'{line}' in grid.csv" in readme
    assert "controller's own source" not in readme


def test_compare_prints_no_negative_zero() -> None:
    from reports.compare import signed

    assert [signed(z) for z in (-0.04, -0.0, 0.04, -0.05001, 2.26, -3.0)] == [
        "0.0", "0.0", "0.0", "-0.1", "2.3", "-3.0"]
    assert signed(-0.004, 2) == "0.00" and signed(-0.006, 2) == "-0.01"


HOLD = textwrap.dedent("""
    import sys
    from app.lock import session_lock
    with session_lock(sys.argv[1], "volmap run plan.toml --session s.h5"):
        print("held", flush=True)
        sys.stdin.read()
""")


def test_map_of_a_session_a_live_run_is_writing_names_the_run(tmp_path: Path, capsys) -> None:
    """The session file is written when the run ends; while ``volmap run`` holds its lock,
    ``volmap map`` says a run is writing it (the holder's pid and command), exit 2, one line;
    once the holder is gone (its lock released) the same path is "file not found" again."""
    session = tmp_path / "s.h5"
    root = Path(__file__).resolve().parents[1]
    child = subprocess.Popen([sys.executable, "-c", HOLD, str(session)], cwd=root,
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "held"
        code, out, err = run_cli(["map", str(session)], capsys)
        assert code == 2 and out == ""
        assert err == (f"volmap: error: {session}: not written yet: a run is writing it (pid "
                       f"{child.pid}: volmap run plan.toml --session s.h5); the session file "
                       "is written when the run ends\n"), err
    finally:
        child.communicate("")
    assert child.returncode == 0
    code, _out, err = run_cli(["map", str(session)], capsys)
    assert code == 2 and err == f"volmap: error: {session}: file not found\n", err


def test_a_killed_holders_sidecar_is_not_a_live_run(tmp_path: Path, capsys) -> None:
    """A SIGKILLed run leaves its sidecar with its pid: no process has it, so not "a run is
    writing it"."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    session = tmp_path / "s.h5"
    session.with_name("s.h5.lock").write_text(f"pid {dead.pid}: volmap run plan.toml\n")
    code, _out, err = run_cli(["map", str(session)], capsys)
    assert code == 2 and err == f"volmap: error: {session}: file not found\n", err

