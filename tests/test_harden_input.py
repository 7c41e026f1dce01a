"""Bad cells and lines through the real command line (session 3 hardening): every refusal is
one line naming file, line and column, exit status 2, nothing written.

Runs :func:`app.cli.main` in-process like ``tests/test_adversarial_io.py``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.test_adversarial_io import SEED000, one_line_error, session_file, volmap

__all__ = ["session_file"]  # the fixture


@pytest.fixture(scope="module")
def stations_csv(tmp_path_factory) -> Path:
    """stations.csv of seed000, as ``volmap solve`` writes it."""
    out = tmp_path_factory.mktemp("solve")
    with pytest.raises(SystemExit) as info:
        from app.cli import main
        main(["solve", str(SEED000), "--out", str(out / "s")])
    assert info.value.code in (0, None)
    return out / "s" / "stations.csv"


def stations_lines(path: Path) -> tuple[list[str], list[str]]:
    """stations.csv as (its leading '#' lines: units, meaning, k; the table's lines)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    n = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    return lines[:n], lines[n:]


def seed000_lines() -> list[str]:
    return SEED000.read_text(encoding="utf-8").splitlines()


def write_lines(folder: Path, lines: list[str], name: str = "m.csv", end: str = "\n") -> Path:
    path = folder / name
    path.write_bytes((end.join(lines) + end).encode("utf-8"))
    return path


def nothing_new(folder: Path, before: set[str]) -> None:
    assert {p.name for p in folder.iterdir()} == before


def samples(folder: Path, distance: str = "100") -> Path:
    path = folder / "samples.csv"
    rows = [f"0,S{k},{distance if k == 1 else 100}" for k in range(1, 5)]
    path.write_text("time,station,distance\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path


# ---------------------------------------------------------------- absurd magnitudes (1, 3)


@pytest.mark.parametrize("distance", ["1e300", "-2e6"])
def test_locate_refuses_an_absurd_distance_at_read(tmp_path, capsys, stations_csv,
                                                   distance) -> None:
    path = samples(tmp_path, distance)
    before = {p.name for p in tmp_path.iterdir()}
    code, _, err = volmap(capsys, "locate", "--stations", stations_csv, path)
    one_line_error(code, err, "samples.csv, line 2, column 'distance': distance = ",
                   "beyond ±1 km")
    nothing_new(tmp_path, before)


def test_locate_refuses_an_absurd_station_coordinate(tmp_path, capsys, stations_csv) -> None:
    head, lines = stations_lines(stations_csv)
    assert any(h.startswith("# units: ") for h in head)  # read past by locate
    fields = lines[2].split(",")
    fields[3] = "1e200"  # Y of S2
    bad = write_lines(tmp_path, [*head, lines[0], lines[1], ",".join(fields), *lines[3:]],
                      "st.csv")
    path = samples(tmp_path)
    before = {p.name for p in tmp_path.iterdir()}
    code, _, err = volmap(capsys, "locate", "--stations", bad, path)
    one_line_error(code, err, f"st.csv, line {len(head) + 3}, column 'y': y = 1e+200 mm is "
                   "beyond ±1 km")
    nothing_new(tmp_path, before)


@pytest.mark.parametrize(("column", "index"), [("x", 3), ("y", 4), ("z", 5)])
def test_solve_names_the_coordinate_of_1e200_not_a_distance(tmp_path, capsys, column,
                                                            index) -> None:
    lines = seed000_lines()
    for i, line in enumerate(lines):  # every row of P1-01: consistent, but absurd
        fields = line.split(",")
        if len(fields) == 7 and fields[2] == "P1-01":
            fields[index] = "1e200"
            lines[i] = ",".join(fields)
    path = write_lines(tmp_path, lines)
    before = {p.name for p in tmp_path.iterdir()}
    code, _, err = volmap(capsys, "solve", path)
    one_line_error(code, err, f"m.csv, line 4, column '{column}': {column} = 1e+200 mm")
    assert "distance" not in err
    nothing_new(tmp_path, before)


# ---------------------------------------------------------------- comment lines (2)


@pytest.mark.parametrize("comment", ["# beam break, re-homed", "  #S1,S1,P1-01,1,2,3,4",
                                     "# distance: absolute", '# "quoted'])
def test_a_comment_line_after_the_header_is_refused_with_its_line(tmp_path, capsys,
                                                                   comment) -> None:
    lines = seed000_lines()
    lines.insert(5, comment)  # file line 6: after the header and two rows
    path = write_lines(tmp_path, lines)
    for command in (["solve", path], ["import", path, "-o", tmp_path / "s.h5"]):
        before = {p.name for p in tmp_path.iterdir()}
        code, _, err = volmap(capsys, *command)
        one_line_error(code, err, "m.csv, line 6: a '#' line after the header row")
        nothing_new(tmp_path, before)


def test_a_hash_inside_an_id_is_still_an_id(tmp_path, capsys) -> None:
    lines = [line.replace("P1-01", "P1#01") for line in seed000_lines()]
    path = write_lines(tmp_path, lines)
    code, _, err = volmap(capsys, "solve", path, "--out", tmp_path / "out")
    assert code == 0, err
    assert "P1#01" in (tmp_path / "out" / "points.csv").read_text(encoding="utf-8")


def test_locate_refuses_comment_lines_in_samples_and_stations(tmp_path, capsys,
                                                             stations_csv) -> None:
    path = samples(tmp_path)
    path.write_text(path.read_text(encoding="utf-8") + "# end\n", encoding="utf-8")
    code, _, err = volmap(capsys, "locate", "--stations", stations_csv, path)
    one_line_error(code, err, "samples.csv, line 6: a '#' line after the header row")
    head, lines = stations_lines(stations_csv)
    st = write_lines(tmp_path, [*head, lines[0], "# S0 moved", *lines[1:]], "st.csv")
    code, _, err = volmap(capsys, "locate", "--stations", st, samples(tmp_path))
    one_line_error(code, err, f"st.csv, line {len(head) + 2}: a '#' line after the header row")


# ---------------------------------------------------------------- line ends (4)


@pytest.mark.parametrize("at", [2, 3, 10])
def test_a_double_carriage_return_names_its_line(tmp_path, capsys, at) -> None:
    lines = seed000_lines()
    path = tmp_path / "m.csv"
    text = "\r\n".join(lines[:at]) + "\r\r\n" + "\r\n".join(lines[at:]) + "\r\n"
    path.write_bytes(text.encode("utf-8"))
    code, _, err = volmap(capsys, "solve", path)
    one_line_error(code, err, f"m.csv, line {at}: ", "carriage return (U+000D)")


# ---------------------------------------------------------------- number cells (5)


@pytest.mark.parametrize(("cell", "why"), [
    ("1_000", "not a decimal number: '1_000' (underscores not allowed)"),
    ("１２３", "not a decimal number: '１２３' (only the ASCII digits 0-9, not '１' U+FF11"),
    ("1\u00a0000", "not a decimal number: '1\\u00a0000' (U+00A0 NO-BREAK SPACE"),
    ('"600,5"', "not a decimal number: '600,5' (a comma: the decimal mark is '.'"),
    ("6OO", "not a decimal number: '6OO'"),
])
def test_solve_and_locate_say_why_a_cell_is_not_a_number(tmp_path, capsys, stations_csv,
                                                        cell, why) -> None:
    lines = seed000_lines()
    fields = lines[3].split(",")
    fields[3] = cell
    lines[3] = ",".join(fields)
    code, _, err = volmap(capsys, "solve", write_lines(tmp_path, lines))
    one_line_error(code, err, f"m.csv, line 4, column 'x': {why}")
    path = samples(tmp_path)
    text = path.read_text(encoding="utf-8").replace("0,S3,100", f"0,S3,{cell}")
    path.write_text(text, encoding="utf-8")
    code, _, err = volmap(capsys, "locate", "--stations", stations_csv, path)
    one_line_error(code, err, f"samples.csv, line 4, column 'distance': {why}")


@pytest.mark.parametrize(("sep", "what"), [(";", "semicolons"), ("\t", "tabs")])
def test_a_semicolon_or_tab_file_is_named_as_such(tmp_path, capsys, sep, what) -> None:
    lines = [line.replace(",", sep) for line in seed000_lines()]
    code, _, err = volmap(capsys, "solve", write_lines(tmp_path, lines))
    one_line_error(code, err, f"m.csv, line 3: the header row is separated by {what}, "
                   "not commas")



# ---------------------------------------------------------------- wrong kinds of file


@pytest.mark.parametrize(("name", "text", "phrase"), [
    ("plan.toml", '# a plan\nmachine = "m.toml"   # the machine file, relative\n',
     "line 2: 'machine = \"m.toml\"   # the machine fi...' is not the header row of a "
     "comma-separated table (it looks like TOML: a plan or machine file?)"),
    ("machine.toml", "[machine]\nname = 'x'\n", "line 1: '[machine]' is not the header row"),
    ("model.json", '{\n  "schema": "volmap.errormap"\n}\n', "(it looks like JSON: a model.json?)"),
    ("list.json", "[1, 2, 3]\n", "(it looks like JSON: a model.json?)"),
    ("one.csv", "abc\n1\n", "line 1: 'abc' is not the header row of a comma-separated table"),
])
def test_a_file_of_another_kind_is_named_as_such(tmp_path, capsys, stations_csv, name, text,
                                                 phrase) -> None:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    for args in (["solve", path], ["import", path, "-o", tmp_path / "s.h5"],
                 ["locate", "--stations", stations_csv, path],
                 ["locate", "--stations", path, samples(tmp_path)]):
        before = {p.name for p in tmp_path.iterdir()}
        code, _, err = volmap(capsys, *args)
        one_line_error(code, err, f"{name}, {phrase}" if phrase.startswith("line") else phrase)
        nothing_new(tmp_path, before)


def test_a_session_given_where_a_table_belongs_is_named(tmp_path, capsys, stations_csv) -> None:
    session = tmp_path / "s.h5"
    code, _, err = volmap(capsys, "import", SEED000, "-o", session)
    assert code == 0, err
    for args in (["import", session, "-o", tmp_path / "t.h5"],
                 ["locate", "--stations", stations_csv, session],
                 ["locate", "--stations", session, samples(tmp_path)]):
        code, _, err = volmap(capsys, *args)
        one_line_error(code, err, "s.h5: an HDF5 file (a volmap session?), not a CSV table")


# ---------------------------------------------------------------- volmap predict --at


@pytest.mark.parametrize(("text", "phrase"), [
    ("# m: 1\nx,y,z\n700,600,-600\n\n800,abc,-600\n",
     "at.csv, line 5, column 'y': not a decimal number: 'abc'"),  # blank line counted
    ("x,y,z\n700,600,-600\n800,1_0,-600\n",
     "line 3, column 'y': not a decimal number: '1_0' (underscores not allowed)"),
    ("x,y,z\n700,600,-600\n# 800,600,-600\n", "line 3: a '#' line after the header row"),
    ("x,y\n700,600\n", "line 1, column 'z': missing required column 'z'"),
    ("x,y,z\n700,600\n", "line 2: 2 fields, but the header has 3 columns"),
    ("x,y,z\n700,600,-6e300\n", "line 2, column 'z': z = -6e+300 mm is beyond ±1 km"),
    ("", "at.csv: the file is empty"),
    ("\x89HDF\r\n\x1a\n", "an HDF5 file (a volmap session?), not a CSV table"),
    ('machine = "m.toml"\n', "(it looks like TOML: a plan or machine file?)"),
])
def test_predict_positions_are_refused_at_their_line(tmp_path, capsys, session_file, text,
                                                      phrase) -> None:
    at = tmp_path / "at.csv"
    at.write_bytes(text.encode("latin-1"))  # ASCII, and the HDF5 signature byte 0x89
    # the session's map (one reflector offset) does not determine every component: predict
    # refuses it without --allow-undetermined (review 3, finding 6); here the --at file is read
    code, out, err = volmap(capsys, "predict", session_file, "--at", at, "--allow-undetermined")
    one_line_error(code, err, phrase)
    assert out == ""


def test_predict_into_a_missing_folder_is_one_line(tmp_path, capsys, session_file) -> None:
    at = tmp_path / "at.csv"
    at.write_text("x,y,z\n700,600,-600\n", encoding="utf-8")
    code, _, err = volmap(capsys, "predict", session_file, "--at", at, "--out",
                          tmp_path / "no" / "p.csv", "--allow-undetermined")  # one offset
    one_line_error(code, err, "p.csv: cannot write the file (No such file or directory)")
    code, _, err = volmap(capsys, "predict", session_file, "--at", at, "--out", tmp_path / "p.csv",
                          "--allow-undetermined")
    assert code == 0, err
    text = (tmp_path / "p.csv").read_text(encoding="utf-8")
    assert text.startswith("# units: ") and "\nx,y,z,tx,ty,tz,dx" in text  # # lines, header
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".volmap-")]


# ---------------------------------------------------------------- model.json readers


@pytest.mark.parametrize(("text", "phrase"), [
    ('machine = "m.toml"\n[grid]\nx = [1, 2, 3]\n', "plan.toml, line 1: not JSON (Expecting value; "
     "column 1): not a model.json (a TOML plan or machine file?)"),
    ("# distance: relative\nstation,point,x,y,z,distance\n", "(a CSV table?)"),
    ('{\n  "schema": "volmap.errormap",\n  "x": "unterminated\n', "plan.toml, line 3: not JSON "
     "(Invalid control character at; column 21): not a model.json"),
    ("", "plan.toml: the file is empty: not a model.json"),
    ("{\n\x82", "plan.toml, line 2: not UTF-8 text (byte 0x82): not a model.json"),
])
def test_a_model_that_is_not_json_is_named_in_one_line(tmp_path, capsys, session_file, text,
                                                       phrase) -> None:
    path = tmp_path / "plan.toml"
    path.write_bytes(text.encode("latin-1"))
    for args in (["compare", session_file, path], ["history", session_file, path],
                 ["export", path, "--format", "grid", "-o", tmp_path / "g"],
                 ["predict", path, "--at", path]):
        code, _, err = volmap(capsys, *args)
        one_line_error(code, err, phrase)
    assert not (tmp_path / "g").exists()


def test_a_folder_given_as_a_map_is_named_a_folder(tmp_path, capsys, session_file) -> None:
    for args in (["compare", tmp_path, session_file], ["history", session_file, tmp_path]):
        code, _, err = volmap(capsys, *args)
        one_line_error(code, err, f"{tmp_path}: is a folder, not a file")


# ---------------------------------------------------------------- FIFOs, binary TOML


@pytest.mark.parametrize("args", [
    ["solve", SEED000, "--instruments", "{fifo}"],
    ["sim", "--compensation", "{fifo}"],
    ["sim", "--machine-errors", "{fifo}"],
])
def test_a_fifo_flag_file_is_refused_not_waited_on(tmp_path, capsys, args) -> None:
    import os

    fifo = tmp_path / "x.csv"
    os.mkfifo(fifo)
    code, _, err = volmap(capsys, *[str(a).replace("{fifo}", str(fifo)) for a in args])
    one_line_error(code, err, "x.csv: is a FIFO (named pipe), not a regular file")


@pytest.mark.parametrize(("flag", "what"), [("--instruments", "not a TOML instrument file"),
                                             ("--machine-errors", "not a TOML error-model file")])
def test_binary_toml_flag_files_name_the_byte_and_line(tmp_path, capsys, flag, what) -> None:
    path = tmp_path / "x.toml"
    path.write_bytes(b"[default]\n\x82\x00")
    args = ["solve", SEED000, flag, path] if flag == "--instruments" else ["sim", flag, path]
    code, _, err = volmap(capsys, *args)
    one_line_error(code, err, "x.toml, line 2: not UTF-8 text (byte 0x82): " + what)


def test_a_session_given_as_a_plan_or_machine_file_is_named(tmp_path, capsys,
                                                           session_file) -> None:
    for args in (["plan", "check", session_file], ["map", session_file, "--machine",
                                                   session_file]):
        code, _, err = volmap(capsys, *args)
        one_line_error(code, err, "line 1: not UTF-8 text (byte 0x89): an HDF5 file (a volmap "
                       "session?), not a TOML file")


# ---------------------------------------------------------------- --tool-offset


@pytest.mark.parametrize(("value", "why"), [
    ("1,2", "expected three numbers X,Y,Z (mm), got 2"),
    ("nan,0,0", "X: not a finite number: 'nan'"),
    ("0,inf,0", "Y: not a finite number: 'inf'"),
    ("1_0,0,0", "X: not a decimal number: '1_0' (underscores not allowed)"),
    ("0,0,１", "Z: not a decimal number: '１' (only the ASCII digits 0-9"),
    ("1e300,0,0", "X = 1e+300 mm is beyond ±1 km"),
])
def test_tool_offset_flags_are_refused_with_the_part_and_why(tmp_path, capsys, session_file,
                                                             value, why) -> None:
    for args in (["export", session_file, "--format", "grid", "-o", tmp_path / "g"],
                 ["map", session_file, "--out", tmp_path / "m"]):
        code, _, err = volmap(capsys, *args, f"--tool-offset={value}")
        one_line_error(code, err, f"--tool-offset {value}: {why}")
    assert not (tmp_path / "g").exists() and not (tmp_path / "m").exists()


def test_run_refuses_a_folder_as_session_or_journal(tmp_path, capsys) -> None:
    from tests.test_run import SMALL, write_plan

    plan = write_plan(tmp_path, **SMALL)
    folder = tmp_path / "s.h5"
    folder.mkdir()
    args = ["run", plan, "--machine", "modbus://127.0.0.1:1", "--tracker",
            "socket://127.0.0.1:1", "--yes"]
    for extra in ([], ["--force"], ["--resume"]):
        code, _, err = volmap(capsys, *args, "--session", folder, *extra)
        one_line_error(code, err, f"--session {folder}: is a folder, not a file")
    (tmp_path / "t.h5.journal").mkdir()
    code, _, err = volmap(capsys, *args, "--session", tmp_path / "t.h5", "--resume")
    one_line_error(code, err, "its journal", "t.h5.journal: is a folder, not a file")
    assert folder.is_dir() and not list(folder.iterdir())


# ---------------------------------------------------------------- absurd plan and machine files


ROOT = SEED000.parents[2]


@pytest.mark.parametrize(("old", "new", "phrase"), [
    ("settle_s = 2.0", "settle_s = 1e308",  # was an OverflowError traceback in the duration
     "line 74: measure.settle_s: must be at most 86400 (a day), not 1e+308"),
    ("sample_s = 0.1", "sample_s = 1e9", "line 73: measure.sample_s: must be at most 86400"),
    ("approach_mm = 2.0", "approach_mm = 1e300",
     "line 77: measure.approach_mm: must be at most 1e+06"),
    ("position = [-150.0, -180.0, -1300.0]", "position = [1e300, -180.0, -1300.0]",  # was exit 1
     "line 52: stations[1].position: entry 1 = 1e+300 mm is beyond ±1 km"),
    ("t = [0.0, 0.0, -100.0]", "t = [0.0, 0.0, -1e300]",  # was 'the same nominal position'
     "line 37: offsets[1].t: entry 3 = -1e+300 mm is beyond ±1 km"),
])
def test_absurd_plan_numbers_are_refused_at_their_line(tmp_path, capsys, old, new,
                                                       phrase) -> None:
    import shutil

    shutil.copy(ROOT / "examples" / "machine-cmm.toml", tmp_path / "machine-cmm.toml")
    text = (ROOT / "examples" / "plan-seed000.toml").read_text(encoding="utf-8")
    assert old in text
    plan = tmp_path / "plan.toml"
    plan.write_text(text.replace(old, new, 1), encoding="utf-8")
    for args in (["plan", "check", plan], ["run", plan, "--machine", "manual", "--tracker",
                                           "manual", "--session", tmp_path / "s.h5",
                                           "--dry-run"]):
        code, _, err = volmap(capsys, *args)
        one_line_error(code, err, f"plan.toml, {phrase}")


def test_an_absurd_travel_is_refused_at_its_line(tmp_path, capsys) -> None:
    text = (ROOT / "examples" / "machine-cmm.toml").read_text(encoding="utf-8")
    machine = tmp_path / "m.toml"
    machine.write_text(text.replace("min = 0.0\nmax = 1500.0\npitch = 100.0",
                                    "min = -1e300\nmax = 1e300\npitch = 1e299", 1),
                       encoding="utf-8")
    code, _, err = volmap(capsys, "plan", "new", machine, "-o", tmp_path / "p.toml")
    one_line_error(code, err, "m.toml, line 15: axes.X.min: -1e+300 mm is beyond ±1 km")
    assert not (tmp_path / "p.toml").exists()


@pytest.mark.parametrize(("args", "phrase"), [
    (["solve", SEED000, "--monte-carlo", "3", "--seed", "-1"],  # was a numpy traceback
     "Invalid value for '--seed': -1 is not in the range x>=0."),
    (["solve", SEED000, "--monte-carlo", "100000000000"],  # ran for ever
     "Invalid value for '--monte-carlo': 100000000000 is not in the range 0<=x<=100000."),
    (["demo", "--seed", "-1"], "Invalid value for '--seed': -1 is not in the range x>=0."),
])
def test_seed_and_monte_carlo_flags_are_bounded(tmp_path, capsys, args, phrase) -> None:
    code, _, err = volmap(capsys, *args, "--out", tmp_path / "o")
    one_line_error(code, err, phrase)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("insert", "phrase"), [
    ("\ufeffS1,S1,P9-01,1,2,3,4", "line 184: field 1 contains an invisible U+FEFF ZERO WIDTH "
     "NO-BREAK SPACE (files joined together?)"),  # was a station '\ufeffS1' of one reading
    ("S1,S1\u200b,P9-01,1,2,3,4",
     "line 184: field 2 contains an invisible U+200B ZERO WIDTH SPACE"),
    ("S1,S1,P\u202e10-9P,1,2,3,4", "field 3 contains an invisible U+202E RIGHT-TO-LEFT OVERRIDE"),
    ("station,segment,point,x,y,z,distance",  # was "not a decimal number: 'x'"
     "line 184: the header row again (the header is line 3): files joined together?"),
])
def test_joined_files_and_invisible_characters_are_named(tmp_path, capsys, insert,
                                                         phrase) -> None:
    lines = seed000_lines()
    assert len(lines) == 183
    path = write_lines(tmp_path, [*lines, insert, *lines[3:10]])
    code, _, err = volmap(capsys, "solve", path)
    one_line_error(code, err, f"m.csv, {phrase}" if phrase.startswith("line") else phrase)


def test_a_measurement_table_given_as_stations_is_named(tmp_path, capsys) -> None:
    code, _, err = volmap(capsys, "locate", "--stations", SEED000, samples(tmp_path))
    one_line_error(code, err, "seed000.csv, line 3: a measurement table (columns point and "
                   "distance), not stations")


@pytest.mark.parametrize(("typed", "value", "phrase"), [
    ("1234.5", 1234.5, None), (" 12 ", 12.0, None), ("-.5", -0.5, None),
    ("1_234.5", None, "(ASCII digits 0-9 only: no underscores"),  # float() would take 1234.5
    ("１２３", None, "(ASCII digits 0-9 only"),
    ("inf", None, "Not a finite number: 'inf'"),
    ("abc", None, "Not a number: 'abc'; type the distance in mm, e.g. 1234.5678."),
])
def test_a_typed_reading_follows_the_csv_number_rule(typed, value, phrase) -> None:
    """The manual tracker's prompt accepts what a CSV number cell accepts (app/cells.py)."""
    import math

    from drivers.manual_tracker import ManualTracker

    tracker = ManualTracker.__new__(ManualTracker)  # only the parser: no prompt, no echo
    tracker.max_abs = 1e6
    got, why = tracker._parse(typed)
    if value is not None:
        assert (got, why) == (value, None)
    else:
        assert math.isnan(got) and phrase in why, why


@pytest.mark.parametrize(("hz", "vt", "phrase"), [
    ("1e300", "90", "line 2, column 'hz': hz = 1e+300 degrees is outside [-360, 360]"),
    ("10", "-1", "line 2, column 'vt': vt = -1.0 degrees is outside [0, 180]"),
    ("10", "180.5", "line 2, column 'vt': vt = 180.5 degrees is outside [0, 180]"),
])
def test_locate_refuses_angles_outside_their_range(tmp_path, capsys, hz, vt, phrase) -> None:
    """hz = 1e300 degrees was located (sin and cos of a huge angle), as if it were a reading."""
    stations = tmp_path / "st.csv"
    stations.write_text("station,segment,X,Y,Z,dead_path,rx,ry,rz\nT1,T1,0,0,0,,0,0,0\n",
                        encoding="utf-8")
    path = tmp_path / "samples.csv"
    path.write_text(f"time,station,distance,hz,vt\n0,T1,5000,{hz},{vt}\n", encoding="utf-8")
    before = {p.name for p in tmp_path.iterdir()}
    code, _, err = volmap(capsys, "locate", "--stations", stations, path, "--distance",
                          "absolute")
    one_line_error(code, err, f"samples.csv, {phrase}")
    nothing_new(tmp_path, before)
