"""Adversarial pass on what session 3 added (the traceability section, the plan's ``[tracker]``
table, the machine file's ``[compensation]`` table, compare / history inputs), through the real
entry point :func:`app.cli.main`.

Each finding is held here: a tracker's ``*IDN?`` answer with control characters or markup
(the line protocol passes any ASCII; a NUL made the session impossible to build after every
stop was measured), a model.json whose machine name holds an escape sequence or a NUL (a
traceback in export, raw bytes in the compare / history HTML and on the terminal), odd
calibration dates, absurd scale uncertainties, axis names that only the writer refused (so
``import --machine`` kept a machine file no export could use, and the error named the session,
not the file and line).
"""

from __future__ import annotations

import datetime
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from app.session import read_session
from app.textcheck import printable
from tests.helpers_maps import second_map
from tests.test_adversarial_io import SEED000, one_line_error, seed000_machine, volmap
from tests.test_run import plan_text, write_plan

# ---------------------------------------------------------------- the tracker's *IDN? answer


def test_printable_escapes_what_a_device_sends() -> None:
    assert printable("Acme\x00<b>\x1b[2J\x7f\u2028") == "Acme\\x00<b>\\x1b[2J\\x7f\\u2028"
    assert printable("AT-960, fw 2.3") == "AT-960, fw 2.3"  # plain text untouched
    long = printable("S" * 1000)
    assert len(long) == 200 and long.endswith("…")


def test_an_odd_identity_answer_is_recorded_escaped_and_the_report_shows_it_as_text(
        tmp_path: Path, capsys, monkeypatch) -> None:
    """A tracker answering ``*IDN?`` with a NUL, an ANSI escape sequence and HTML markup (all
    ASCII, so the line protocol passes them): the run finishes and its session is built (a NUL
    in an HDF5 text was a ValueError after the last stop), the metadata hold the escaped text,
    the report shows it as text (escaped, no raw control character)."""
    from drivers.lineproto import checksum, parse_reply
    from drivers.serial_tracker import SerialTracker
    from tests.test_traceability import _run

    answer = "IDN Acme\x00Metrology,<script>alert(1)</script>,SN\x1b[2J4711,2.3\x7f"
    wire = f"{answer}*{checksum(answer)}\n".encode("ascii")
    assert parse_reply(wire) == answer  # the line protocol takes any ASCII: a tracker can
    # send this (the simulator sends printable text only, so the reply is put on the driver)
    real = SerialTracker.query

    def query(self, command: str, **kw) -> str:
        reply = real(self, command, **kw)
        return parse_reply(wire) if command == "*IDN?" else reply

    monkeypatch.setattr(SerialTracker, "query", query)
    session = _run(tmp_path)
    meta = read_session(session).metadata
    assert meta["tracker_maker"] == "Acme\\x00Metrology"
    assert meta["tracker_serial"] == "SN\\x1b[2J4711" and meta["tracker_firmware"] == "2.3\\x7f"
    assert meta["tracker_model"] == "<script>alert(1)</script>"  # text, kept as sent
    assert volmap(capsys, "solve", session)[0] == 0
    report = tmp_path / "report.html"
    code, _, err = volmap(capsys, "report", session, "-o", report)
    assert code == 0, err
    page = report.read_text(encoding="utf-8")
    assert "<script>alert(1)" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "SN\\x1b[2J4711" in page
    assert not any(c in page for c in "\x00\x1b\x7f")


# ---------------------------------------------------------------- the plan's [tracker] table


def _tomorrow_plus(days: int) -> str:
    return (datetime.date.today() + datetime.timedelta(days=days)).isoformat()


@pytest.mark.parametrize("table, phrase", [
    ('[tracker]\ncalibrated = "20260301"\n', "'20260301' is not a date YYYY-MM-DD"),
    ('[tracker]\ncalibrated = "2026-W09-7"\n', "'2026-W09-7' is not a date YYYY-MM-DD"),
    ('[tracker]\ncalibration_due = "2027-3-1"\n', "'2027-3-1' is not a date YYYY-MM-DD"),
    ('[tracker]\ncalibrated = "\uff12\uff10\uff12\uff16-03-01"\n', "is not a date YYYY-MM-DD"),
    (f'[tracker]\ncalibrated = {_tomorrow_plus(30)}\n',
     f"tracker.calibrated: {_tomorrow_plus(30)} is in the future"),
    ('[tracker]\nscale_u_ppm = 1e300\n', "tracker.scale_u_ppm: must be at most 100"),
    ('[tracker]\nscale_u_ppm = 100.5\n', "tracker.scale_u_ppm: must be at most 100"),
    (f'[tracker]\ncertificate = "{"C" * 201}"\n', "tracker.certificate: 201 characters: at "
     "most 200"),
])
def test_odd_tracker_tables_are_refused_in_one_line(tmp_path: Path, capsys, table: str,
                                                    phrase: str) -> None:
    plan = write_plan(tmp_path)
    plan.write_text(plan_text() + table, encoding="utf-8")
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = volmap(capsys, "plan", "check", plan)
    one_line_error(code, err, "plan.toml, line", phrase)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("table", [
    f"[tracker]\ncalibrated = {datetime.date.today().isoformat()}\n",  # calibrated today
    '[tracker]\ncalibrated = " 2026-03-01 "\nscale_u_ppm = 100\n',       # the bounds themselves
    f'[tracker]\ncertificate = "{"C" * 200}"\n',
    '[tracker]\ncertificate = "<b>DAkkS</b> [bold red]D-K-1[/]"\n',    # markup is just text
])
def test_plain_tracker_tables_are_taken(tmp_path: Path, capsys, table: str) -> None:
    plan = write_plan(tmp_path)
    plan.write_text(plan_text() + table, encoding="utf-8")
    code, _, err = volmap(capsys, "plan", "check", plan)
    # taken: no error at a line of the plan. The plan (one reflector offset) is then not
    # usable for what it predicts (its map will not determine the angular errors; with 100 ppm
    # the U ≈ 385 µm exceeds the tolerance), which is plan check's verdict on it, not a refusal
    assert "plan.toml, line" not in err, err
    assert code == 1 and "plan is not usable: " in err, err
    assert "will not determine" in err or "tracker scale 100 ppm" in err, err


def _data(**meta):
    return SimpleNamespace(meta=meta, s=SimpleNamespace(created=""))


def test_a_run_before_its_calibration_date_is_not_covered() -> None:
    """The certificate covers readings made after the calibration: a run dated before it was
    said to be "within its period"."""
    from reports.traceability import calibration_text

    early = _data(tracker_certificate="C-7", tracker_calibrated="2026-12-16",
                  tracker_calibration_due="2027-12-16", started="2026-12-15T08:00:00Z")
    assert calibration_text(early).endswith("The run (2026-12-15) was BEFORE that calibration: "
                                            "the certificate does not cover it.")
    on_day = _data(tracker_certificate="C-7", tracker_calibrated="2026-12-15",
                   tracker_calibration_due="2027-12-15", started="2026-12-15T08:00:00Z")
    assert calibration_text(on_day).endswith("the calibration was within its period.")
    # a due date the session holds that is not a date: no verdict rather than a wrong one
    odd = _data(tracker_certificate="C-7", tracker_calibration_due="soon",
                started="2026-12-15T08:00:00Z")
    assert "within its period" not in calibration_text(odd)
    assert "OVERDUE" not in calibration_text(odd)


def test_markup_in_imported_traceability_metadata_stays_text(tmp_path: Path, capsys) -> None:
    """The traceability rows of an imported table's metadata lines (``# tracker_certificate:
    …``): escaped in the report, and the rich console of solve prints them literally."""
    table = tmp_path / "m.csv"
    table.write_text("# tracker_certificate: <img src=x onerror=alert(1)>\n"
                     "# tracker_calibration_due: 2027-01-01\n"
                     "# machine: [bold red]M[/] <i>1</i>\n"
                     + SEED000.read_text(encoding="utf-8"), encoding="utf-8")
    session = tmp_path / "s.h5"
    assert volmap(capsys, "import", table, "-o", session)[0] == 0
    assert volmap(capsys, "solve", session)[0] == 0
    code, _, err = volmap(capsys, "report", session, "-o", tmp_path / "r.html")
    assert code == 0, err
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert "<img src=x" not in page and "&lt;img src=x onerror=alert(1)&gt;" in page
    assert "<i>1</i>" not in page


# ---------------------------------------------------------------- model.json texts


def _model_variant(folder: Path, source: Path, name: str, machine) -> Path:
    data = json.loads(source.read_text(encoding="utf-8"))
    data["machine"] = machine
    path = folder / f"{name}.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def model_json(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("model")
    machine = seed000_machine(folder)
    with pytest.raises(SystemExit) as info:
        from app.cli import main
        main([str(a) for a in ("map", SEED000, "--machine", machine, "--degree", "2", "--out",
                               folder / "m")])
    assert info.value.code in (0, None)
    return folder / "m" / "model.json"


@pytest.mark.parametrize("machine, phrase", [
    ("CMM\x1b[2J", "machine: contains an escape (U+001B)"),
    ("CMM\x00", "machine: contains a NUL (U+0000)"),
    ("CMM 1\nsetp matrixkins.C_xx 2.0", "machine: contains a line feed (U+000A)"),
    (7, "machine: must be a text (the machine's name), not int"),
])
@pytest.mark.parametrize("command", ["compare", "history", "export", "predict"])
def test_a_model_json_with_a_bad_machine_name_is_refused(tmp_path: Path, capsys, model_json,
                                                         machine, phrase, command) -> None:
    """Was: export a traceback (the writer's ExportError), compare / history an HTML page and
    a terminal line with the raw escape sequence or NUL."""
    a = _model_variant(tmp_path, model_json, "a", machine)
    b = _model_variant(tmp_path, model_json, "b", machine)
    (tmp_path / "at.csv").write_text("x,y,z\n900,700,-700\n", encoding="utf-8")
    args = {"compare": ["compare", a, b, "-o", tmp_path / "c.html"],
            "history": ["history", a, b, "-o", tmp_path / "h.html"],
            "export": ["export", a, "--format", "linuxcnc",
                       "--set", "backlash=0", "-o", tmp_path / "lcnc"],
            "predict": ["predict", a, "--at", tmp_path / "at.csv", "--out",
                        tmp_path / "p.csv"]}[command]
    before = sorted(p.name for p in tmp_path.iterdir())
    code, out, err = volmap(capsys, *args)
    one_line_error(code, err, "a.json: ", phrase)
    assert out == "" and sorted(p.name for p in tmp_path.iterdir()) == before


def test_markup_in_a_model_json_machine_name_stays_text(tmp_path: Path, capsys,
                                                        model_json) -> None:
    a = _model_variant(tmp_path, model_json, "a", "<script>x</script> [bold red]M[/]")
    b = second_map(_model_variant(tmp_path, model_json, "b", "<script>x</script> [bold red]M[/]"),
                   tmp_path / "b.json")  # compare refuses one map twice
    for args in (["compare", a, b, "-o", tmp_path / "c.html"],
                 ["history", a, b, "-o", tmp_path / "h.html"]):
        code, out, err = volmap(capsys, *args)
        assert code == 0, err
        page = Path(args[-1]).read_text(encoding="utf-8")
        assert "<script>x" not in page and "&lt;script&gt;x&lt;/script&gt;" in page
    assert "[bold red]M[/]" in out  # printed literally, not as rich markup


# ---------------------------------------------------------------- the [compensation] table


@pytest.mark.parametrize("name", ["AX1; M30", "AX1]=0 N10 G0 X", "1AX", "AX 1", "AX\u00e91",
                                  "A" * 33, "X\""])
@pytest.mark.parametrize("fmt", ["sinumerik", "heidenhain"])
def test_axis_names_that_are_not_names_are_refused_at_load(tmp_path: Path, capsys, name,
                                                           fmt) -> None:
    """The writers refused them (nothing reached a part program), but only at export, naming
    the session: ``import --machine`` kept the machine file. Now the machine file's line is
    named wherever it is loaded."""
    machine = seed000_machine(tmp_path)
    axes = json.dumps({"X": name, "Y": "AX2", "Z": "AX3"}, ensure_ascii=False)
    toml_table = "{ " + ", ".join(f"{k} = {json.dumps(v, ensure_ascii=False)}"
                                  for k, v in json.loads(axes).items()) + " }"
    machine.write_text(machine.read_text(encoding="utf-8")
                       + f"\n[compensation.{fmt}]\naxis_names = {toml_table}\n", encoding="utf-8")
    line = machine.read_text(encoding="utf-8").splitlines().index(
        f"axis_names = {toml_table}") + 1
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = volmap(capsys, "import", SEED000, "-o", tmp_path / "s.h5", "--machine",
                          machine)
    one_line_error(code, err, f"machine.toml, line {line}: compensation.{fmt}.axis_names: X: ",
                   "is not an axis name")
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    code, _, err = volmap(capsys, "export", SEED000, "--format", fmt, "--set",
                          f"axis_names=X={name},Y=AX2,Z=AX3", "-o", tmp_path / "out")
    one_line_error(code, err, "--set axis_names=")
    assert not (tmp_path / "out").exists()


def test_plain_axis_names_are_taken(tmp_path: Path, capsys) -> None:
    machine = seed000_machine(tmp_path)
    machine.write_text(machine.read_text(encoding="utf-8") + '\n[compensation.sinumerik]\n'
                       'axis_names = { X = "AX1", Y = "MY_2", Z = "_Z3" }\n', encoding="utf-8")
    code, _, err = volmap(capsys, "import", SEED000, "-o", tmp_path / "s.h5", "--machine",
                          machine)
    assert code == 0, err


# ---------------------------------------------------------------- bidirectional controls


@pytest.mark.parametrize("char", ["\u202e", "\u2066", "\u200f", "\u061c"])
def test_bidirectional_controls_are_refused_in_user_text(tmp_path: Path, capsys, model_json,
                                                         char) -> None:
    """A right-to-left override in a certificate number or machine name makes the report (and
    a controller file's comment) show other text than is stored ("Trojan Source"): refused
    like the other control characters, in the plan, the machine file, the measurement table
    and model.json."""
    name = f"U+{ord(char):04X}"
    plan = write_plan(tmp_path / "p")
    plan.write_text(plan_text() + f'[tracker]\ncertificate = "C-1{char}7-0"\n', encoding="utf-8")
    code, _, err = volmap(capsys, "plan", "check", plan)
    one_line_error(code, err, "plan.toml, line", "tracker.certificate: contains a "
                   f"bidirectional control ({name})")
    machine = seed000_machine(tmp_path)
    machine.write_text(machine.read_text(encoding="utf-8").replace(
        'name = "Bridge CMM 15-12-10"', f'name = "CMM{char}01"'), encoding="utf-8")
    code, _, err = volmap(capsys, "import", SEED000, "-o", tmp_path / "s.h5", "--machine",
                          machine)
    one_line_error(code, err, "machine.toml, line", f"bidirectional control ({name})")
    table = tmp_path / "m.csv"
    table.write_text(SEED000.read_text(encoding="utf-8").replace("S1,", f"S{char}1,", 1),
                     encoding="utf-8")
    code, _, err = volmap(capsys, "solve", table)
    one_line_error(code, err, "m.csv, line", f"field 1 contains an invisible {name} ")
    a = _model_variant(tmp_path, model_json, "a", f"CMM{char}01")
    code, _, err = volmap(capsys, "predict", a, "--at", table)
    one_line_error(code, err, "a.json: machine: contains a bidirectional control")
    assert not (tmp_path / "s.h5").exists() and not (tmp_path / "m.solve").exists()


# ---------------------------------------------------------------- a session's stored summary


@pytest.mark.parametrize("summary", ['[1, 2]', '"x"', '{"volumetric_mm": [1]}',
                                     '{"volumetric_mm": {"measured_max": "big"}, "degree": 2}'])
def test_a_damaged_map_summary_in_a_session_is_no_traceback(tmp_path: Path, capsys,
                                                            summary) -> None:
    """``/results/map``'s summary_json edited into a list, a string or odd figures: compare
    and history were an AttributeError; now they go on without those figures (the map
    itself is model_json, checked in full), and map still refuses to replace it in one line."""

    import h5py

    machine = seed000_machine(tmp_path)
    table = tmp_path / "named.csv"
    table.write_text("# machine: Bridge CMM 15-12-10\n" + SEED000.read_text(encoding="utf-8"),
                     encoding="utf-8")
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    # b: another measurement (one reading 0.1 µm longer; compare refuses one measurement twice,
    # and maps sharing their other readings unless --allow-shared-readings: review 3 #14)
    head, rows = table.read_text(encoding="utf-8").split("\nstation,", 1)
    lines = ("station," + rows).splitlines()
    at = lines[0].split(",").index("distance")
    first = lines[1].split(",")
    first[at] = repr(float(first[at]) + 1e-4)
    other = tmp_path / "other.csv"
    other.write_text("\n".join([head, lines[0], ",".join(first), *lines[2:]]) + "\n",
                     encoding="utf-8")
    for session, csv in ((a, table), (b, other)):
        assert volmap(capsys, "import", csv, "-o", session, "--machine", machine)[0] == 0
        assert volmap(capsys, "map", session, "--degree", "2", "--out",
                      tmp_path / f"m-{session.stem}")[0] == 0
    with h5py.File(b, "r+") as f:
        f["results/map"].attrs["summary_json"] = summary
    code, out, err = volmap(capsys, "compare", a, b, "--allow-shared-readings")
    assert code == 0 and "unchanged" in out, err
    code, _, err = volmap(capsys, "history", a, b, "-o", tmp_path / "h.html")
    assert code == 0 and (tmp_path / "h.html").exists(), err
    code, _, err = volmap(capsys, "map", b, "--degree", "2", "--out", tmp_path / "m2")
    one_line_error(code, err, "b.h5: already holds an error map (/results/map")


# ---------------------------------------------------------------- which machine was measured


def test_a_machine_file_of_another_machine_is_refused_by_import_and_map(tmp_path: Path,
                                                                         capsys) -> None:
    """A table whose '# machine:' line names one machine, imported or mapped with the machine
    file of another: accepted before (the session then recorded two machines, and compare
    refused its map only later); now one line naming both, nothing written."""
    machine = seed000_machine(tmp_path)  # 'Bridge CMM 15-12-10'
    table = tmp_path / "other.csv"
    table.write_text("# machine: Other CMM 9\n" + SEED000.read_text(encoding="utf-8"),
                     encoding="utf-8")
    before = sorted(p.name for p in tmp_path.iterdir())
    for args in (["import", table, "-o", tmp_path / "s.h5", "--machine", machine],
                 ["map", table, "--machine", machine, "--degree", "2", "--out", tmp_path / "m"]):
        code, _, err = volmap(capsys, *args)
        one_line_error(code, err, "other.csv: its '# machine:' line names 'Other CMM 9', "
                       "another machine than --machine", "('Bridge CMM 15-12-10')")
        assert sorted(p.name for p in tmp_path.iterdir()) == before
    # a session recording its machine, mapped with another machine's file
    session = tmp_path / "s.h5"
    assert volmap(capsys, "import", table, "-o", session)[0] == 0
    stored = session.read_bytes()
    code, _, err = volmap(capsys, "map", session, "--machine", machine, "--degree", "2",
                          "--out", tmp_path / "m")
    one_line_error(code, err, "s.h5: the session's record of its machine names 'Other CMM 9'")
    assert session.read_bytes() == stored and not (tmp_path / "m").exists()
    # the same name, spaced differently, is the same machine
    table.write_text("# machine:  Bridge  CMM 15-12-10\n" + SEED000.read_text(encoding="utf-8"),
                     encoding="utf-8")
    code, _, err = volmap(capsys, "import", table, "-o", tmp_path / "t.h5", "--machine", machine)
    assert code == 0, err
