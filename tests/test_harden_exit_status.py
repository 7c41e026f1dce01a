"""Bad input through the real entry point ends in one ``volmap: error:`` line and exit status 2,
never a traceback (session 10, the hardening pass): the defects found, each held here.

Most cases run in-process (:func:`app.cli.main`); each fix has at least one check through
``python -m app.cli`` in a subprocess, where a traceback would print as Python prints it.
"""

from __future__ import annotations

import json
import os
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


# ------------------------------ 5. the adversarial pass: instrument sigmas and weights, --out ''

SEED000 = ROOT / "app" / "examples" / "seed000.csv"
LOCATE = ["locate", "samples.csv", "--stations", "stations.csv"]


def volmap(capsys, *args) -> tuple[int, str]:
    """``volmap ARGS`` in-process (app.cli.main): (exit status, stderr)."""
    from app.cli import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    return int(info.value.code or 0), capsys.readouterr().err


def one_line(code: int, err: str, *needles: str) -> None:
    assert code == 2, err
    assert err.startswith("volmap: error: ") and err.count("\n") == 1, err
    for needle in needles:
        assert needle in err, (needle, err)


@pytest.mark.parametrize(("head", "option", "value", "shown"), [
    # beyond the limits the weights 1/σ² overflowed: numpy RuntimeWarnings on stderr and
    # "the station directions do not span 3D space" (solve), a ZeroDivisionError or
    # OverflowError traceback (locate)
    (["solve", SEED000], "--sigma-offset", "1e308", "1e+308"),
    (["solve", SEED000], "--sigma-offset", "1e-320", "9.99989e-321"),
    (["solve", SEED000], "--sigma-ppm", "1e308", "1e+308"),
    (["solve", SEED000], "--sigma-angle", "1296000", "1.296e+06"),
    (["solve", SEED000], "--range-weight", "1e-320", "9.99989e-321"),
    (["solve", SEED000], "--range-weight", "1e308", "1e+308"),
    (["solve", SEED000], "--angle-weight", "1e308", "1e+308"),
    (["map", SEED000], "--sigma-offset", "1e308", "1e+308"),
    (["map", SEED000], "--sigma-ppm", "1e6", "1e+06"),
    (LOCATE, "--sigma-angle", "1e308", "1e+308"),
    (LOCATE, "--sigma-angle", "1e-320", "9.99989e-321"),
    (LOCATE, "--sigma-offset", "1e308", "1e+308"),
])
def test_instrument_sigmas_and_weights_beyond_their_range(tmp_path, capsys, head, option,
                                                          value, shown) -> None:
    code, err = volmap(capsys, *head, option, value, "--out", tmp_path / "o")
    one_line(code, err, f"Invalid value for '{option}': must be ", f"(got {shown})")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args", [
    ["--sigma-offset", "999999", "--sigma-ppm", "0", "--range-weight", "1e-6"],
    ["--sigma-offset", "1e-9", "--sigma-ppm", "0", "--range-weight", "999999"],
    ["--sigma-offset", "0", "--sigma-ppm", "999999"]])
def test_the_ends_of_the_ranges_solve_without_numpy_warnings(tmp_path, capsys, args) -> None:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning (printed on stderr) fails the test
        code, err = volmap(capsys, "solve", SEED000, *args, "--out", tmp_path / "o")
    assert code == 0 and err == "", err


def test_locate_sigma_angle_subprocess_and_an_empty_out(tmp_path, demo_run) -> None:
    """Through ``python -m app.cli``: ``--sigma-angle 1e-320`` was a ZeroDivisionError
    traceback (exit 1); ``--out ''`` (the current folder) a ValueError traceback from the
    default --failed name ("PosixPath('.') has an empty name")."""
    stations = demo_run(1).out / "solve" / "stations.csv"
    samples = tmp_path / "samples.csv"
    samples.write_text("# distance: absolute\ntime,station,distance\n0,S1,1000\n",
                       encoding="utf-8")
    for extra, needle in ((["--sigma-angle", "1e-320", "--out", tmp_path / "p.csv"],
                           "Invalid value for '--sigma-angle': must be >= 1e-06 and < "
                           "1.296e+06 arc seconds (got 9.99989e-321)"),
                          (["--out", ""], "--out .: is a folder, not a file")):
        proc = run("locate", samples, "--stations", stations, *extra, cwd=tmp_path)
        no_traceback(proc)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
        assert needle in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["samples.csv"]


def test_sim_compensation_of_another_json_shape_subprocess(tmp_path) -> None:
    """``volmap sim --compensation grid.json`` holding a JSON list was an AttributeError
    traceback (exit 1); the rest of the sim refusals are in tests/test_sim_command.py."""
    grid = tmp_path / "grid.json"
    grid.write_text("[1, 2]\n", encoding="utf-8")
    proc = run("sim", "--machine-port", "0", "--tracker-port", "0", "--compensation", grid)
    no_traceback(proc)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "grid.json: not a volmap grid or LinuxCNC set" in proc.stderr


# ------------------------------ 5d. an export folder that is a mount point (a USB stick's root)


def _mount_tmpfs(folder: Path) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    folder.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(folder)],
                          capture_output=True).returncode == 0


@pytest.mark.parametrize("fmt", ["isg", "sinumerik", "heidenhain", "grid", "fanuc", "linuxcnc"])
def test_export_into_the_root_of_another_file_system(tmp_path, capsys, demo_run, fmt) -> None:
    """The files were staged beside -o, on the parent's file system, and renamed into it:
    "cannot write the folder (Invalid cross-device link)", exit 2, when -o is a mount point
    (the root of a USB stick, how files reach a controller). Now staged inside it."""
    usb = tmp_path / "usb"
    if not _mount_tmpfs(usb):
        pytest.skip("needs root to mount a tmpfs")
    try:
        extra = ["--set", "backlash=0"] if fmt == "linuxcnc" else []
        code, err = volmap(capsys, "export", demo_run(1).out / "map" / "model.json", "--format",
                           fmt, "-o", usb, *extra)
        assert code == 0 and "volmap: error" not in err, err
        names = sorted(p.name for p in usb.iterdir())
        assert "README.txt" in names and not [n for n in names if n.startswith(".")], names
        if fmt == "isg":  # once through the installed entry point, into a second stick
            second = tmp_path / "usb2"
            assert _mount_tmpfs(second)
            try:
                proc = run("export", demo_run(1).out / "map" / "model.json", "--format", "isg",
                           "-o", second)
                no_traceback(proc)
                assert proc.returncode == 0, proc.stderr
                assert sorted(p.name for p in second.iterdir()) == names
            finally:
                subprocess.run(["umount", "-l", str(second)], capture_output=True)
    finally:
        subprocess.run(["umount", "-l", str(usb)], capture_output=True)


# ------------------------------------------------ 5e. a machine file's pitch of 1e-320 mm


def test_a_denormal_pitch_subprocess(tmp_path) -> None:
    """travel / 1e-320 is inf: math.floor of it raised OverflowError (a traceback, exit 1)
    in the machine file's node count; now the refusal of too many nodes (the in-process cases
    are test_adversarial_io.py's absurd node counts)."""
    machine = tmp_path / "m.toml"
    text = (ROOT / "examples" / "machine-cmm.toml").read_text(encoding="utf-8")
    machine.write_text(text.replace("pitch = 50.0", "pitch = 1e-320", 1), encoding="utf-8")
    proc = run("plan", "new", machine, "-o", tmp_path / "p.toml")
    no_traceback(proc)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "pitch 9.99989e-321 mm gives more than 1e308 compensation nodes" in proc.stderr
    assert not (tmp_path / "p.toml").exists()


def test_a_denormal_feed_subprocess(tmp_path) -> None:
    """[controller] feed = 1e-320 mm/s: ``plan check``'s time estimate was inf and round()
    of it an OverflowError traceback (exit 1); now refused at the key (1 µm/s … 100 m/s)."""
    shutil.copy(ROOT / "examples" / "plan-seed000.toml", tmp_path / "plan.toml")
    text = (ROOT / "examples" / "machine-cmm.toml").read_text(encoding="utf-8")
    assert "feed = 50.0 " in text
    (tmp_path / "machine-cmm.toml").write_text(text.replace("feed = 50.0 ", "feed = 1e-320 "),
                                              encoding="utf-8")
    proc = run("plan", "check", tmp_path / "plan.toml")
    no_traceback(proc)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "controller.feed: must be at least 0.001, not 9.99989e-321" in proc.stderr


def test_a_machine_url_with_a_superscript_port_subprocess(tmp_path) -> None:
    """``volmap run --machine modbus://127.0.0.1:²``: '²' passed str.isdigit and int() raised
    ValueError, a traceback (exit 1), before anything was measured; now one line, nothing
    written (the in-process URL cases are in tests/test_run.py)."""
    shutil.copy(ROOT / "examples" / "plan-seed000.toml", tmp_path / "plan.toml")
    shutil.copy(ROOT / "examples" / "machine-cmm.toml", tmp_path / "machine-cmm.toml")
    proc = subprocess.run([*PY, "run", str(tmp_path / "plan.toml"), "--machine",
                           "modbus://127.0.0.1:\u00b2", "--tracker", "manual", "--session",
                           str(tmp_path / "s.h5"), "--yes"], capture_output=True, text=True,
                          cwd=ROOT, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT),
                                         "PYTHONIOENCODING": "utf-8"},
                          stdin=subprocess.DEVNULL)
    no_traceback(proc)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "--machine modbus://127.0.0.1:\u00b2: expected modbus://HOST:PORT" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["machine-cmm.toml", "plan.toml"]


# --------------------------------- 5h. digits that are not ASCII: a lock's pid, a segment's n


def test_a_lock_sidecar_naming_a_superscript_pid_subprocess(tmp_path) -> None:
    """``s.h5.lock`` (a damaged or hand-edited sidecar) reading ``pid ²: ...`` beside a
    missing session: app.lock.live_holder took '²' as a pid (str.isdigit) and int() raised
    ValueError, a traceback (exit 1) instead of "file not found"."""
    (tmp_path / "s.h5.lock").write_text("pid \u00b2: volmap run\n", encoding="utf-8")
    proc = run("solve", tmp_path / "s.h5", cwd=tmp_path)
    no_traceback(proc)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.endswith("s.h5: file not found\n"), proc.stderr


@pytest.mark.parametrize(("segment", "n"), [("S1.2", 2), ("S1.\u00b2", 0), ("S1.\u0663", 0),
                                            ("S2.2", 0), ("S1.x", 0)])
def test_a_segments_home_number_is_ascii_digits(segment, n) -> None:
    """The journal's segment ``S1.²`` (a damaged journal) raised ValueError in int()."""
    from app.journal import _home_number

    assert _home_number("S1", segment) == n


# ------------------------------------ 5i. plan new -o a dangling link: an earlier output too


@pytest.mark.parametrize("target", ["elsewhere.toml", "p.toml"])  # dangling, a loop
def test_plan_new_keeps_a_dangling_link_without_force(tmp_path, capsys, target) -> None:
    """Path.exists() follows the link and says no: ``plan new`` replaced it without --force,
    where every other writer refuses a dangling link (test_harden_cli's earlier result)."""
    out = tmp_path / "p.toml"
    out.symlink_to(target)
    machine = ROOT / "examples" / "machine-cmm.toml"
    code, err = volmap(capsys, "plan", "new", machine, "-o", out)
    one_line(code, err, f"-o {out}: exists; use --force to overwrite it")
    assert out.is_symlink() and str(out.readlink()) == target
    assert volmap(capsys, "plan", "new", machine, "-o", out, "--force")[0] == 0
    assert not out.is_symlink() and out.read_text(encoding="utf-8").startswith("# volmap plan")


@pytest.mark.parametrize("command", ["compare", "history"])
def test_compare_and_history_keep_a_dangling_link_without_force(tmp_path, capsys, demo_run,
                                                                command) -> None:
    """The same for their -o (app/cli/report.check_output): replaced without --force."""
    from helpers_maps import second_map

    a = demo_run(1).out / "map" / "model.json"
    second_map(a, tmp_path / "b.json")
    b = tmp_path / "b.json"
    out = tmp_path / "r.html"
    out.symlink_to("elsewhere.html")
    code, err = volmap(capsys, command, a, b, "-o", out)
    one_line(code, err, f"{out}: the output exists (--force replaces it)")
    assert out.is_symlink() and not (tmp_path / "elsewhere.html").exists()


def test_plan_new_dangling_link_subprocess(tmp_path) -> None:
    out = tmp_path / "p.toml"
    out.symlink_to("elsewhere.toml")
    proc = run("plan", "new", ROOT / "examples" / "machine-cmm.toml", "-o", out)
    no_traceback(proc)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert out.is_symlink() and not (tmp_path / "elsewhere.toml").exists()


def test_history_dangling_link_subprocess(tmp_path, demo_run) -> None:
    from helpers_maps import second_map

    a = demo_run(1).out / "map" / "model.json"
    second_map(a, tmp_path / "b.json")
    html = tmp_path / "h.html"
    html.symlink_to("elsewhere.html")
    proc = run("history", a, tmp_path / "b.json", "-o", html)
    no_traceback(proc)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "the output exists (--force replaces it)" in proc.stderr
    assert html.is_symlink() and not (tmp_path / "elsewhere.html").exists()


# ------------------------------ 5k. --baseline: the old map's travel to 1e-6 mm, not 1e-5 of it


def test_a_baseline_map_of_another_travel_is_named_as_such(tmp_path, demo_run) -> None:
    """The old map's travel was compared with np.allclose's default rtol (1e-5: 15 µm at
    X 1500 mm): X 0..1500.005 passed as the same axes and was refused later as grids that
    "do not match" although both print 0..1500; now the travel itself, to NODE_TOLERANCE_MM."""
    demo = demo_run(1).out
    data = json.loads((demo / "map" / "model.json").read_text(encoding="utf-8"))
    old = json.loads(json.dumps(data))
    old["kinematics"]["travel"]["X"][1] = 1500.005
    (tmp_path / "old.json").write_text(json.dumps(old), encoding="utf-8")
    data["machine_state"]["compensation"] = "on"  # a re-check
    (tmp_path / "recheck.json").write_text(json.dumps(data), encoding="utf-8")
    proc = run("export", tmp_path / "recheck.json", "--format", "sinumerik", "-o",
               tmp_path / "out", "--baseline", tmp_path / "old.json")
    no_traceback(proc)
    one_line(proc.returncode, proc.stderr, "--baseline: the old map's travel {'X': (0.0, "
             "1500.005)", "not the same machine's axes; nothing written")
    assert not (tmp_path / "out").exists()


# --------------------------------------------- 5l. a terminal that cannot show µ (ASCII)


def test_an_ascii_terminal_gets_question_marks_not_a_traceback(tmp_path) -> None:
    """``PYTHONIOENCODING=ascii`` (a serial console, a stripped-down controller PC): the µm
    of solve's summary table was a UnicodeEncodeError traceback, exit 1, after the results
    were written; now '?m' (app/cli/group.py)."""
    proc = subprocess.run([*PY, "solve", str(SEED000), "--out", str(tmp_path / "o")],
                          capture_output=True, cwd=ROOT,
                          env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT),
                               "PYTHONIOENCODING": "ascii"})
    err = proc.stderr.decode("ascii")  # nothing beyond ASCII reached the streams
    assert "Traceback" not in err and proc.returncode == 0, err
    assert "0.504 ?m" in proc.stdout.decode("ascii")


def test_an_ascii_terminal_typing_a_degree_sign_is_asked_again(tmp_path) -> None:
    """``volmap run`` at an ASCII terminal: the technician's ``20.3 °C`` (bytes beyond ASCII)
    was a UnicodeDecodeError traceback in the middle of the run; now the prompt does not
    understand it and asks again, and ``q`` aborts as documented (exit 1)."""
    shutil.copy(ROOT / "examples" / "plan-seed000.toml", tmp_path / "plan.toml")
    shutil.copy(ROOT / "examples" / "machine-cmm.toml", tmp_path / "machine-cmm.toml")
    proc = subprocess.run([*PY, "run", str(tmp_path / "plan.toml"), "--machine", "manual",
                           "--tracker", "manual", "--session", str(tmp_path / "s.h5")],
                          input="20.3 \u00b0C\nq\n".encode("utf-8"), capture_output=True,
                          cwd=ROOT, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT),
                                         "PYTHONIOENCODING": "ascii"}, timeout=120)
    out, err = proc.stdout.decode("ascii"), proc.stderr.decode("ascii")
    assert "Traceback" not in err and proc.returncode == 1, err
    assert "not understood" in out + err and "aborted by the technician" in err, out + err
