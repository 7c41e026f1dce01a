"""Adversarial file handling (issue 11, rules 1, 3, 4 and 7): outputs never replace inputs,
user text never becomes controller code or rich markup, damaged sessions, FIFOs, read-only and
full folders all end in one line and exit status 2.

Every command runs through :func:`app.cli.main` in-process; "one line" means stderr holds
exactly one line starting ``volmap: error:`` and no traceback.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from helpers_maps import second_map
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.cli import main
from app.errors import InputError
from app.measurements import read_measurements
from app.textcheck import CONTROL, control_character

ROOT = Path(__file__).resolve().parents[1]
SEED000 = ROOT / "app" / "examples" / "seed000.csv"
MACHINE = ROOT / "examples" / "machine-cmm.toml"


def volmap(capsys, *args) -> tuple[int, str, str]:
    """``volmap ARGS`` in-process: (exit status, stdout, stderr)."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    code = info.value.code
    out, err = capsys.readouterr()
    return (0 if code is None else int(code)), out, err


def one_line_error(code: int, err: str, *needles: str) -> None:
    assert code == 2, err
    assert err.startswith("volmap: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)


def seed000_machine(folder: Path) -> Path:
    """The example machine with the travel of seed000's grid (so that its map exports)."""
    text = MACHINE.read_text(encoding="utf-8")
    for axis, (lo, hi, pitch) in {"X": (600.0, 1201.0, 50.0), "Y": (550.0, 851.0, 50.0),
                                  "Z": (-851.0, -550.0, 50.0)}.items():
        start = text.index(f"[axes.{axis}]")
        end = text.index("\n\n", start)
        text = text[:start] + f"[axes.{axis}]\nmin = {lo}\nmax = {hi}\npitch = {pitch}" + text[end:]
    text = text.replace("reference = { X = 0.0, Y = 0.0, Z = 0.0 }",
                        "reference = { X = 900.0, Y = 700.0, Z = -700.0 }")
    path = folder / "machine.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def session_file(tmp_path_factory) -> Path:
    """A real session: seed000 imported, solved and mapped (results in /results)."""
    folder = tmp_path_factory.mktemp("session")
    path = folder / "s.h5"
    for args in (["import", SEED000, "-o", path], ["solve", path],
                 ["map", path, "--machine", seed000_machine(folder), "--degree", "2"]):
        with pytest.raises(SystemExit) as info:
            main([str(a) for a in args])
        assert info.value.code in (0, None), args
    return path


# -- rule 1: no output replaces an input or an existing file --------------------------------------
def test_locate_never_overwrites_its_inputs(tmp_path, capsys) -> None:
    samples, stations = tmp_path / "samples.csv", tmp_path / "st.csv"
    samples.write_bytes(b"readings")
    stations.write_bytes(b"stations")
    link = tmp_path / "hard.csv"
    os.link(samples, link)
    sym = tmp_path / "sym.csv"
    sym.symlink_to(stations)
    for extra in (["--out", samples], ["--failed", stations], ["--out", link, "--force"],
                  ["--failed", sym, "--force"], ["--out", tmp_path / "." / "samples.csv"]):
        code, _, err = volmap(capsys, "locate", samples, "--stations", stations, *extra)
        one_line_error(code, err, "input file", "never overwritten")
    assert samples.read_bytes() == b"readings" and stations.read_bytes() == b"stations"
    # an existing output (not an input) needs --force
    taken = tmp_path / "old.csv"
    taken.write_text("old")
    code, _, err = volmap(capsys, "locate", samples, "--stations", stations, "--out", taken)
    one_line_error(code, err, "exists already", "--force")
    assert taken.read_text() == "old"


def test_predict_import_export_report_plan_never_overwrite_inputs(tmp_path, capsys,
                                                                   session_file) -> None:
    pos = tmp_path / "pos.csv"
    pos.write_text("x,y,z\n1,2,3\n")
    model = tmp_path / "model.json"
    model.write_text("{}")
    code, _, err = volmap(capsys, "predict", model, "--at", pos, "--out", pos)
    one_line_error(code, err, "input file")
    assert pos.read_text() == "x,y,z\n1,2,3\n"
    code, _, err = volmap(capsys, "predict", model, "--at", pos, "--out", model)
    one_line_error(code, err, "input file")
    code, _, err = volmap(capsys, "predict", model, "--at", pos, "--out", pos, "--force")
    one_line_error(code, err, "input file")  # an input, even with --force
    taken = tmp_path / "taken.csv"
    taken.write_text("old")
    code, _, err = volmap(capsys, "predict", model, "--at", pos, "--out", taken)
    one_line_error(code, err, "exists already", "--force")
    assert taken.read_text() == "old"

    csv = tmp_path / "t.csv"
    shutil.copy(SEED000, csv)
    code, _, err = volmap(capsys, "import", csv, "-o", csv, "--force")
    one_line_error(code, err, "input file")
    assert csv.read_bytes() == SEED000.read_bytes()

    s = tmp_path / "s.h5"
    shutil.copy(session_file, s)
    before = s.read_bytes()
    hard = tmp_path / "s-link.h5"
    os.link(s, hard)
    for args in (["export", s, "-o", hard, "--force"], ["report", s, "-o", hard, "--force"],
                 ["export", s, "--format", "grid", "-o", s, "--force"]):
        code, _, err = volmap(capsys, *args)
        one_line_error(code, err, "input file")
    assert s.read_bytes() == before

    # an explicit -o file that exists is replaced only with --force
    page = tmp_path / "page.html"
    page.write_text("mine")
    code, _, err = volmap(capsys, "report", s, "-o", page)
    one_line_error(code, err, "exists already")
    assert page.read_text() == "mine"

    machine = tmp_path / "m.toml"
    shutil.copy(MACHINE, machine)
    code, _, err = volmap(capsys, "plan", "new", machine, "-o", machine, "--force")
    one_line_error(code, err, "input file")
    assert machine.read_bytes() == MACHINE.read_bytes()


def test_folder_outputs_never_replace_an_input(tmp_path, capsys, session_file) -> None:
    """map --out, solve --out and the compensation exports write known file names into a
    folder: none of them may be an input of the same command."""
    folder = tmp_path / "out"
    folder.mkdir()
    machine = folder / "summary.json"  # a machine file that happens to bear a result's name
    shutil.copy(MACHINE, machine)
    code, _, err = volmap(capsys, "map", session_file, "--machine", machine, "--out", folder)
    one_line_error(code, err, "input file", "summary.json")
    assert machine.read_bytes() == MACHINE.read_bytes()

    table = folder / "points.csv"
    shutil.copy(SEED000, table)
    code, _, err = volmap(capsys, "solve", table, "--out", folder)
    one_line_error(code, err, "input file", "points.csv")
    assert table.read_bytes() == SEED000.read_bytes()

    grid_in = tmp_path / "g"
    grid_in.mkdir()
    model = grid_in / "grid.json"
    data = json.loads((session_file.parent / "s.map" / "model.json").read_text())
    for p in data["parameters"]:
        p["value"] *= 1e-3  # an error map small enough for the grid writer's limit
    model.write_text(json.dumps(data))
    before = model.read_bytes()
    # this small session's map leaves terms undetermined (tests/test_export_determined.py
    # holds that refusal): --allow-undetermined, so that the input guard is what is tested
    code, _, err = volmap(capsys, "export", model, "--format", "grid", "-o", grid_in, "--force",
                          "--allow-undetermined")
    one_line_error(code, err, "input file", "grid.json")
    assert model.read_bytes() == before
    assert sorted(p.name for p in grid_in.iterdir()) == ["grid.json"]  # nothing half-written
    code, _, err = volmap(capsys, "export", model, "--format", "grid", "-o", tmp_path / "g2",
                          "--allow-undetermined")
    assert code == 0, err


# -- rule 3: user text never becomes controller code or markup -----------------------------------
INJECTION = 'CMM 1\\nsetp matrixkins.C_xx 2.0\\n[JOINT_0]\\nCOMP_FILE = ../../other.comp'


@pytest.mark.parametrize("text", [INJECTION, "CMM\\u0000one", "CMM\\rone", "CMM\\u001bone",
                                  "CMM\\u0085one", "CMM\\u2028one"])
def test_machine_text_with_control_characters_is_refused_at_load(tmp_path, capsys,
                                                                 text) -> None:
    machine = tmp_path / "m.toml"
    machine.write_text(MACHINE.read_text().replace(
        'name = "', f'name = "{text}" # was "', 1), encoding="utf-8")
    code, _, err = volmap(capsys, "plan", "new", machine, "-o", tmp_path / "p.toml")
    one_line_error(code, err, str(machine), "machine.name", "line ")
    assert not (tmp_path / "p.toml").exists()


def test_control_character_in_any_toml_text_or_key_is_refused(tmp_path) -> None:
    from procedures.machine import load_machine

    base = MACHINE.read_text()
    for text in (base.replace("[tolerances]\n", '[tolerances]\n"bad\\nkey" = 1.0\n', 1),
                 re.sub(r'(?m)^serial = ".*"', r'serial = "a\\tb\\u0007"', base, count=1)):
        assert text != base
        path = tmp_path / "m.toml"
        path.write_text(text, encoding="utf-8")
        with pytest.raises(InputError, match=r"control character|contains a"):
            load_machine(path)


@pytest.mark.parametrize("bad", ["\x00", "\x01", "\x1b", "\x7f", "\u0085", "\u2028"])
def test_control_character_in_a_csv_id_is_refused_with_its_line(tmp_path, capsys, bad) -> None:
    lines = SEED000.read_text(encoding="utf-8").splitlines(keepends=True)
    lines[7] = lines[7].replace("P1-05", f"P1{bad}05", 1)
    path = tmp_path / "t.csv"
    path.write_text("".join(lines), encoding="utf-8")
    code, _, err = volmap(capsys, "solve", path)
    one_line_error(code, err, f"{path}, line 8", "field 3")
    code, _, err = volmap(capsys, "import", path, "-o", tmp_path / "s.h5")
    one_line_error(code, err, "line 8")
    assert not (tmp_path / "s.h5").exists()


def test_export_writers_refuse_text_that_would_start_a_line() -> None:
    """Defence in depth: a CompensationInput with a line break in a text cannot be made."""
    from reports.export.base import CompensationInput, ExportError, comment_text

    with pytest.raises(ExportError, match="line feed"):
        CompensationInput("CMM\nsetp x 1", {}, {}, (), (), None, {}, lambda p, t: p)
    with pytest.raises(ExportError, match="NUL"):
        CompensationInput("CMM", {}, {}, (), (), None, {}, lambda p, t: p, notes={"n": "\0"})
    assert comment_text("Größe 1", ascii_only=True) == "Gr??e 1"
    with pytest.raises(ExportError):
        comment_text("a\rb")


MARKUP = ["[/]", "[bold red]x", "[link=file:///etc]y[/link]", "[/bold]"]


def test_rich_markup_in_ids_prints_literally(tmp_path, capsys) -> None:
    """Station ids with rich markup: solve neither crashes nor styles them; the rejected
    line and the summary print them as written."""
    text = SEED000.read_text(encoding="utf-8")
    for k, mark in enumerate(MARKUP, start=1):
        text = text.replace(f"\nS{k},S{k},", f"\nS{k}{mark},S{k}{mark},")
    (tmp_path / "[").mkdir()
    path = tmp_path / "[" / "]x[bold red].csv"  # the path reads "[/]x[bold red].csv"
    path.write_text(text, encoding="utf-8")
    code, out, err = volmap(capsys, "solve", path, "--reject")
    assert code == 0, err
    assert "[/]x[boldred].csv" in "".join(out.split())  # the title, literally (wrapped)


def test_interactive_pause_prints_tracker_text_literally(monkeypatch) -> None:
    import io

    from rich.console import Console

    from app.cli.run import Screen, interactive_decide

    class Fault:
        key = "S1/T1/P[/]"

        def describe(self) -> str:
            return "tracker said ERR [/] [bold red]beam[/bold red]"

    console = Console(record=True, width=200, force_terminal=False)
    monkeypatch.setattr("sys.stdin", io.StringIO("q\n"))  # the technician answers q
    choice = interactive_decide(Screen(console))(Fault())
    assert choice.value == "abort"
    assert "ERR [/] [bold red]beam[/bold red] (stop S1/T1/P[/])" in console.export_text()


def test_skip_is_refused_for_a_step_that_belongs_to_no_stop(monkeypatch) -> None:
    """A failed home or station prompt has no stop: "skip" would only try the step again, so
    the menu says so and asks again; "s" at a stop is taken."""
    import io

    from rich.console import Console

    from app.cli.run import Screen, interactive_decide

    class Fault:
        key = None

        def describe(self) -> str:
            return "DeviceTimeout during home: tracker silent"

    console = Console(record=True, width=200, force_terminal=False)
    monkeypatch.setattr("sys.stdin", io.StringIO("s\nskip\nq\n"))
    assert interactive_decide(Screen(console))(Fault()).value == "abort"
    assert console.export_text().count("nothing to skip: this step belongs to no stop") == 2
    Fault.key = "S1/P1:1"
    monkeypatch.setattr("sys.stdin", io.StringIO("s\n"))
    assert interactive_decide(Screen(console))(Fault()).value == "skip"


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(min_size=1, max_size=12))
def test_any_machine_name_either_loads_verbatim_or_is_refused(tmp_path_factory, name) -> None:
    """Property: load_machine returns the name exactly, or refuses it in one line, and it
    refuses exactly the names holding a control character (or only whitespace)."""
    import json

    from procedures.machine import load_machine

    path = tmp_path_factory.mktemp("m") / "m.toml"
    text = MACHINE.read_text(encoding="utf-8")
    start = text.index('name = "')
    end = text.index("\n", start)
    if any(0xD800 <= ord(c) <= 0xDFFF for c in name):
        return  # not encodable as UTF-8
    # a TOML basic string: JSON's escapes (\\n, \\u0000, \\", \\\\) are TOML escapes too
    quoted = json.dumps(name, ensure_ascii=False)
    path.write_text(text[:start] + f"name = {quoted}" + text[end:], encoding="utf-8")
    try:
        config = load_machine(path)
    except InputError as exc:
        assert "\n" not in str(exc)
        assert control_character(name) is not None or not name.strip(), (name, str(exc))
        return
    assert config.name == name
    assert control_character(name) is None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300), st.integers(min_value=0, max_value=2000))
def test_csv_reader_never_fails_but_in_one_line(tmp_path_factory, junk, at) -> None:
    """Property: bytes spliced anywhere into a valid table are read or refused with an
    InputError; a table read has no control character in any id."""
    raw = SEED000.read_bytes()
    at = min(at, len(raw))
    path = tmp_path_factory.mktemp("csv") / "t.csv"
    path.write_bytes(raw[:at] + junk + raw[at:])
    try:
        table = read_measurements(path)
    except InputError as exc:
        assert "\n" not in str(exc).rstrip("\n")
        return
    for name in ("station", "segment", "point"):
        assert not any(CONTROL.search(v) for v in table.frame[name].astype(str)), name


@pytest.mark.parametrize("at", [0, 21, 175, -3])
def test_a_lone_carriage_return_is_refused_in_one_line(tmp_path, at) -> None:
    """Found by the property above: a CR not followed by LF (here after 'À') reached the csv
    module as a line end inside a row (_csv.Error); CR LF line ends stay accepted."""
    raw = SEED000.read_bytes()
    path = tmp_path / "t.csv"
    path.write_bytes(raw[:at] + b"\xc3\x80\r" + raw[at:])
    with pytest.raises(InputError, match="carriage return"):
        read_measurements(path)
    path.write_bytes(raw.replace(b"\n", b"\r\n"))
    assert len(read_measurements(path).frame) == len(read_measurements(SEED000).frame)


# -- rule 4 (parts) ------------------------------------------------------------------------------
@pytest.mark.parametrize("pitch", ["1e-9", "0.01", "1e-320"])  # 1e-320: an OverflowError
def test_a_pitch_giving_absurd_node_counts_is_refused(tmp_path, capsys, pitch) -> None:
    machine = tmp_path / "m.toml"
    machine.write_text(MACHINE.read_text().replace("pitch = 50.0", f"pitch = {pitch}", 1))
    code, _, err = volmap(capsys, "plan", "new", machine, "-o", tmp_path / "p.toml")
    one_line_error(code, err, "pitch", "nodes")


def test_import_refuses_what_solve_refuses(tmp_path, capsys) -> None:
    lines = SEED000.read_text(encoding="utf-8").splitlines(keepends=True)
    few = "".join(line for line in lines if not line.startswith(("S3,", "S4,", "S5,")))
    path = tmp_path / "two.csv"
    path.write_text(few, encoding="utf-8")
    code, _, solve_err = volmap(capsys, "solve", path)
    assert code == 2
    code, _, err = volmap(capsys, "import", path, "-o", tmp_path / "s.h5")
    one_line_error(code, err)
    assert err.split(": ", 2)[2] == solve_err.split(": ", 2)[2]  # the same message
    assert not (tmp_path / "s.h5").exists()


def test_grid_writer_refuses_beyond_one_mm(tmp_path) -> None:
    from reports.export.base import CompensationInput, ExportError
    from reports.export.grid import write_grid

    inp = CompensationInput("CMM", {a: (0.0, 100.0) for a in "XYZ"},
                            {a: 50.0 for a in "XYZ"}, ("Y", "X", "Z"), (), None, {},
                            lambda p, t: np.full_like(p, 1e300))
    with pytest.raises(ExportError, match="beyond volmap's sanity limit of 1 mm"):
        write_grid(inp, tmp_path / "g")
    assert not (tmp_path / "g").exists()
    ok = CompensationInput("CMM", inp.travel, inp.pitch, inp.tool_chain, (), None, {},
                           lambda p, t: np.full_like(p, 0.999))
    assert len(write_grid(ok, tmp_path / "g")) == 2


# -- rule 7: damaged sessions, FIFOs, read-only and full folders ---------------------------------
CORRUPTION_CHILD = r"""
import contextlib, io, json, sys
from pathlib import Path
import numpy as np
sys.path.insert(0, "tests")
from helpers_corruption import corrupted
from app.cli import main
raw, first, n = Path(sys.argv[1]).read_bytes(), int(sys.argv[2]), int(sys.argv[3])
rng = np.random.default_rng(11)
folder = Path(sys.argv[4])
for k in range(n):
    data = corrupted(raw, rng, k % 4)  # the same sequence in every child
    if k < first:
        continue
    target = folder / "c.h5"
    target.write_bytes(data)
    for step, args in enumerate((["export", target, "-o", folder / "c.csv", "--force"],
                                 ["export", target, "--format", "grid", "-o", folder / "g",
                                  "--force"])):
        print(json.dumps({"k": k, "step": step, "start": True}), flush=True)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                main([str(a) for a in args])
                code = 0
            except SystemExit as exc:
                code = 0 if exc.code is None else exc.code
            except BaseException as exc:
                code = f"{type(exc).__name__}: {exc}"
        print(json.dumps({"k": k, "step": step, "code": code, "err": err.getvalue()}),
              flush=True)
"""


def test_damaged_sessions_fail_in_one_line(tmp_path, session_file) -> None:
    """60 corruptions of a real session (random bytes, zeroed 512-byte blocks, flipped bits,
    truncation, at uniformly drawn offsets, seed 11), each read by ``export`` (csv) and
    ``export --format grid``: every one works or is refused in one line naming the file,
    exit 2. A read that HDF5 never finishes (a zeroed global heap) is probed in a forked
    process first and given up after VOLMAP_READ_TIMEOUT (here 1 s, + 2 s per MB: 1.5 s for
    this 0.24 MB session) in one line.

    The limit is what the test's CPU is: the probe of a read that never ends spins until it is
    killed, and three of the 60 never end (cases 8, 25, 45; each read twice): at 5 s they
    were 33 of the test's 38.5 s of CPU on a quiet machine. A good read of this session takes
    ~0.06 s of CPU, 25 times less than the limit; one given up by a very loaded machine is
    still refused in one line naming the file, so the shorter limit cannot make the test fail
    wrongly."""
    n, first, outcomes = 60, 0, []
    env = {**os.environ, "VOLMAP_READ_TIMEOUT": "1"}
    while first < n:
        proc = subprocess.run([sys.executable, "-c", CORRUPTION_CHILD, str(session_file),
                               str(first), str(n), str(tmp_path)], capture_output=True,
                              text=True, cwd=ROOT, env=env, timeout=600)
        lines = [json.loads(line) for line in proc.stdout.splitlines()]
        done = [r for r in lines if "code" in r]
        outcomes += done
        if proc.returncode == 0:
            break
        # the watchdog ended the child during the last started read
        last = lines[-1]
        assert "start" in last, proc.stderr
        pytest.fail(f"case {last['k']} ended the process: {proc.returncode} {proc.stderr}")
    refused = 0
    for r in outcomes:
        assert r["code"] in (0, 2), r
        if r["code"] == 2:
            one_line_error(r["code"], r["err"], str(tmp_path / "c.h5"))
            refused += 1
    assert refused > 20  # the corruptions are real: most are refused


def test_fifo_input_is_refused_not_waited_on(tmp_path, capsys) -> None:
    fifo = tmp_path / "in.fifo"
    os.mkfifo(fifo)
    done = threading.Event()
    results = []

    def run_all() -> None:
        for args in (["solve", fifo], ["import", fifo, "-o", tmp_path / "s.h5"],
                     ["plan", "check", fifo], ["plan", "new", fifo, "-o", tmp_path / "p"],
                     ["export", fifo, "-o", tmp_path / "x.csv"],
                     ["export", fifo, "--format", "grid", "-o", tmp_path / "g"],
                     ["report", fifo], ["map", fifo, "--machine", MACHINE],
                     ["map", SEED000, "--machine", fifo]):
            results.append((args[0], volmap(capsys, *args)))
        done.set()

    worker = threading.Thread(target=run_all, daemon=True)
    worker.start()
    if not done.wait(60):
        with open(fifo, "wb"):  # unblock the reader so that the thread can end
            pass
        pytest.fail(f"a command blocked on the FIFO after {[r[0] for r in results]}")
    for _name, (code, _, err) in results:
        one_line_error(code, err, "FIFO")


def _mount_tmpfs(folder: Path, options: str) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    folder.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)],
                          capture_output=True).returncode == 0


def _umount(folder: Path) -> None:
    subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def test_read_only_folder_gives_one_line_for_every_writer(tmp_path, capsys,
                                                          session_file) -> None:
    ro = tmp_path / "ro"
    if not _mount_tmpfs(ro, "ro,size=1m"):
        pytest.skip("needs root to mount a read-only tmpfs")
    try:
        for args in (["import", SEED000, "-o", ro / "s.h5"],
                     ["export", session_file, "-o", ro / "x.csv"],
                     ["export", session_file, "--format", "linuxcnc",
                      "--set", "backlash=0", "-o", ro / "lc",
                      "--allow-undetermined"],  # a thin map: the write is what is tested
                     ["report", session_file, "-o", ro / "r.html"],
                     ["compare", session_file.parent / "s.map" / "model.json",  # names its machine
                      second_map(session_file.parent / "s.map" / "model.json",
                                 tmp_path / "b.json"), "-o", ro / "c.html"],
                     ["map", session_file, "--machine", session_file.parent / "machine.toml",
                      "--degree", "2", "--out", ro / "m", "--force"],  # it holds a map
                     ["plan", "new", MACHINE, "-o", ro / "p.toml"],
                     ["predict", session_file.parent / "s.map" / "model.json", "--at",
                      SEED000, "--out", ro / "pred.csv", "--allow-undetermined"],  # thin map
                     ["solve", SEED000, "--out", ro / "sv"],
                     ["demo", "--out", ro / "d"]):
            code, _, err = volmap(capsys, *args)
            one_line_error(code, err, "Read-only file system")
            assert ".tmp" not in err, err  # the target is named, not a hidden temporary
        assert list(ro.iterdir()) == []
    finally:
        _umount(ro)


def test_full_disk_in_the_session_build_gives_one_line(tmp_path, capsys) -> None:
    full = tmp_path / "full"
    if not _mount_tmpfs(full, "size=64k"):
        pytest.skip("needs root to mount a tiny tmpfs")
    try:
        code, _, err = volmap(capsys, "import", SEED000, "-o", full / "s.h5")
        one_line_error(code, err, str(full / "s.h5"), "No space left on device")
        assert not [p for p in full.iterdir() if not p.name.endswith(".lock")]
    finally:
        _umount(full)


def test_enospc_in_the_session_build_is_one_line_without_a_tmpfs(tmp_path, monkeypatch) -> None:
    """The same as above wherever mounting is impossible: HDF5 reports the failed write as a
    RuntimeError with errno = 28 when it flushes."""
    import app.session as session_mod
    from app.journal import read_journal  # noqa: F401  (the module the run builds from)

    def full(*args, **kwargs):
        raise RuntimeError("Disable slist on flush dest failure failed (file write failed: "
                           "errno = 28, error message = 'No space left on device', buf = 0)")

    monkeypatch.setattr(session_mod, "_write_events", full)
    with pytest.raises(InputError, match="No space left on device") as info:
        session_mod.build_session([], tmp_path / "s.h5")
    assert str(tmp_path / "s.h5") in str(info.value)
    assert [p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")] == []


def test_plan_new_on_a_tiny_machine_names_the_machine_not_a_temp_file(tmp_path,
                                                                      capsys) -> None:
    machine = tmp_path / "tiny.toml"
    text = MACHINE.read_text()
    for axis in ("X", "Y", "Z"):
        start = text.index(f"[axes.{axis}]")
        end = text.index("\n\n", start)
        lo = "-1.0" if axis == "Z" else "0.0"
        hi = "0.0" if axis == "Z" else "1.0"
        text = text[:start] + f"[axes.{axis}]\nmin = {lo}\nmax = {hi}\npitch = 0.5" + text[end:]
    machine.write_text(text)
    code, _, err = volmap(capsys, "plan", "new", machine, "-o", tmp_path / "p.toml")
    if code == 0:
        return  # a starter plan fits after all
    one_line_error(code, err, str(machine))
    assert ".tmp" not in err and not list(tmp_path.glob(".*"))


def test_no_traceback_from_the_installed_entry_point_for_a_bad_session(tmp_path) -> None:
    bad = tmp_path / "s.h5"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(200))
    proc = subprocess.run([sys.executable, "-m", "app.cli", "export", str(bad), "-o",
                           str(tmp_path / "x.csv")], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
