"""The machine state an error map describes (review 2, findings 3, 4, 19, 20), through the real
``volmap`` entry point on sessions run against the simulators.

Two runs of the small plan of tests/test_run.py on one simulated machine: ``--compensation on``
(a re-check) and ``--compensation off`` with the plan's ``[conditions]`` (scales at 23 °C) and
the machine file's ``[thermal]`` (α 11.5 ppm/K), so its map is corrected to 20 °C. The second
run's readings exported as a CSV and imported again (no plan: not corrected; with and without
its ``# compensation:`` line, with a ``machine_temperature`` column) give the other states.

Truth: what each run was told (``--compensation``), the plan's temperature and the machine
file's coefficient (the correction −α(T − 20) = −34.5 ppm by hand); the controllers' rules for
where a comment may stand (tests/test_export_determined.py ``_header_lines``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from drivers.sim.world import World
from tests.test_export_determined import NO_COMMENTS, _header_lines
from tests.test_run import MACHINE, TIME_SCALE, plan_text

THERMAL = "\n[thermal]\nexpansion_ppm_per_k = 11.5\nexpansion_u_ppm_per_k = 1.0\n"
CONDITIONS = "\n[conditions]\nmachine_temperature_c = 23.0\nmachine_temperature_u_c = 0.2\n"
# every compensation format with the files it writes (LinuxCNC with its matrix: a .hal too)
FORMATS = [("grid", []), ("isg", []), ("sinumerik", []), ("heidenhain", []), ("fanuc", []),
           ("linuxcnc", ["--kinematics", "volmapkins", "--set", "backlash=0"])]


def volmap(capsys, *args) -> tuple[int, str, str]:
    """``volmap ARGS`` in-process: exit status, stdout, stderr."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    return int(info.value.code or 0), out, err


def _run(folder: Path, world: World, compensation: str, extra_plan: str = "",
         extra_machine: str = "") -> Path:
    folder.mkdir(parents=True)
    (folder / "machine.toml").write_text(MACHINE + extra_machine, encoding="utf-8")
    (folder / "plan.toml").write_text(plan_text() + extra_plan, encoding="utf-8")
    session = folder / "s.h5"
    a = world.addresses
    with pytest.raises(SystemExit) as info:
        main(["run", str(folder / "plan.toml"), "--machine", a.machine_url, "--tracker",
              a.tracker_url, "--session", str(session), "--yes", "--compensation",
              compensation])
    assert info.value.code in (0, None)
    return session



def _call(*args) -> int:
    """``volmap ARGS`` in-process (a module fixture has no capsys): the exit status."""
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    return int(info.value.code or 0)


def _model(session: Path) -> dict:
    return json.loads((session.parent / f"{session.stem}.map" / "model.json").read_text())


def _import(root: Path, name: str, csv_text: str, machine: Path) -> Path:
    (root / f"{name}.csv").write_text(csv_text, encoding="utf-8")
    session = root / f"{name}.h5"
    assert _call("import", root / f"{name}.csv", "-o", session, "--machine", machine) == 0
    return session


@pytest.fixture(scope="module")
def maps(tmp_path_factory) -> dict:
    """Sessions by state, each mapped (degree 2): ``on`` (a re-check), ``warm`` (off,
    corrected to 20 °C from 23 °C), and the warm run's readings imported without its plan (not
    corrected): ``off`` (its ``# compensation: off`` kept), ``unrecorded`` (that line
    removed), ``recorded`` (off, with a ``machine_temperature`` column of 23.0 °C)."""
    root = tmp_path_factory.mktemp("state")
    with World(seed=1, time_scale=TIME_SCALE) as world:
        # a machine with no thermometer the run could read (finding 2: else the run records
        # the simulator's and the plan's [conditions] is only the fallback)
        world.tracker.machine_temperature = None
        out = {"on": _run(root / "on", world, "on"),
               "warm": _run(root / "warm", world, "off", CONDITIONS, THERMAL)}
    assert _call("export", out["warm"], "--format", "csv", "-o", root / "warm.csv") == 0
    text = (root / "warm.csv").read_text(encoding="utf-8")
    assert "# compensation: off\n" in text
    machine = root / "warm" / "machine.toml"
    out["off"] = _import(root, "off", text, machine)
    out["unrecorded"] = _import(root, "unrecorded", text.replace("# compensation: off\n", ""),
                                machine)
    head, _, body = text.partition("\nstation,")
    rows = ("station," + body).splitlines()
    out["recorded"] = _import(root, "recorded", head + "\n" + "\n".join(
        [rows[0] + ",machine_temperature", *(r + ",23.0" for r in rows[1:])]) + "\n", machine)
    for session in out.values():
        assert _call("map", session, "--degree", "2") == 0
    return out


def test_the_map_records_the_state_it_was_measured_in(maps) -> None:
    """model.json (and the session's stored map) carry what each run was told; the corrected
    map its temperature, coefficient and −α(T − 20) = −11.5 · 3 = −34.5 ppm by hand."""
    from app.session import read_session

    state = {k: _model(s)["machine_state"] for k, s in maps.items()}
    assert {k: v["compensation"] for k, v in state.items()} == {
        "on": "on", "warm": "off", "off": "off", "unrecorded": "not recorded",
        "recorded": "off"}
    warm = state["warm"]["thermal"]
    assert warm["corrected"] is True
    assert warm["temperature_c"] == {"X": 23.0, "Y": 23.0, "Z": 23.0}
    assert warm["expansion_ppm_per_k"]["X"] == 11.5
    assert warm["correction_ppm"]["Y"] == pytest.approx(-34.5, abs=1e-9)
    for k in ("on", "off", "unrecorded"):
        assert state[k]["thermal"]["corrected"] is False
        assert "temperature_c" not in state[k]["thermal"]
    assert state["recorded"]["thermal"] == {"corrected": False, "reference_temperature_c": 20.0,
                                            "temperature_c": {"X": 23.0, "Y": 23.0, "Z": 23.0}}
    stored = json.loads(read_session(maps["on"]).results["map"].arrays["model_json"])
    assert stored["machine_state"]["compensation"] == "on"


def test_a_recheck_is_not_exported_as_replacement_tables(maps, capsys, tmp_path) -> None:
    """Finding 20: one line naming --increment, exit 2, nothing written, for every format."""
    for fmt, extra in FORMATS:
        out = tmp_path / fmt
        code, stdout, err = volmap(capsys, "export", maps["on"], "--format", fmt, "-o", out,
                                   *extra, "--allow-undetermined")
        assert code == 2 and stdout == "" and err.count("\n") == 1, (fmt, err)
        assert err.startswith(f"volmap: error: {maps['on']}: was measured with the "
                              "controller's compensation on")
        assert "--increment" in err and not out.exists()
    code, _, err = volmap(capsys, "export", maps["warm"], "--format", "grid", "-o",
                          tmp_path / "x", "--increment")
    assert code == 2 and "records it off" in err and err.count("\n") == 1


def _notes(path: Path, keys: tuple[str, ...]) -> list[str]:
    """The header comments of a written file (grid.json: its ``keys``)."""
    if path.suffix == ".json":
        return [str(json.loads(path.read_text()).get(k, "")) for k in keys]
    if path.suffix == ".TXT":  # FANUC's PARAMETERS.TXT: prose, its notes are lines of their own
        return [ln for ln in path.read_text().splitlines()
                if ln.startswith(("volmap", "EXPORTED", "THERMAL"))]
    return _header_lines(path)


@pytest.mark.parametrize("fmt, extra", FORMATS)
def test_increments_say_so_in_every_header(maps, capsys, tmp_path, fmt, extra) -> None:
    out = tmp_path / "out"
    code, stdout, err = volmap(capsys, "export", maps["on"], "--format", fmt, "-o", out,
                               *extra, "--increment", "--allow-undetermined")
    assert code == 0, err
    note = "INCREMENTS TO THE TABLES ACTIVE DURING THE RE-CHECK"
    assert f"volmap export: WARNING: EXPORTED WITH --increment: {note}" in err
    assert "THERMAL BASIS: tables of the machine at its temperature during the run" in stdout
    commented = [p for p in sorted(out.iterdir()) if p.name not in NO_COMMENTS]
    for path in commented:
        lines = _notes(path, ("compensation", "thermal"))
        assert any(note in ln for ln in lines), path.name
        assert any("THERMAL BASIS" in ln and "not corrected to 20 C" in ln for ln in lines), \
            path.name
    assert commented or fmt == "heidenhain"  # its .COM/.CMA have no comment lines


@pytest.mark.parametrize("fmt, extra", FORMATS)
def test_tables_of_a_map_at_20c_say_so(maps, capsys, tmp_path, fmt, extra) -> None:
    """Finding 3: the header and the console state the basis: 20 °C, from 23 °C, −34.5 ppm."""
    out = tmp_path / "out"
    code, stdout, err = volmap(capsys, "export", maps["warm"], "--format", fmt, "-o", out,
                               *extra, "--allow-undetermined")
    assert code == 0, err
    basis = ("THERMAL BASIS: tables of the machine at 20 C (ISO 1): corrected from scales at "
             "23.00 C +- 0.2 K with expansion 11.5 ppm/K +- 1 ppm/K (correction -34.5 ppm")
    assert f"volmap export: {basis}" in stdout
    assert "INCREMENT" not in stdout + err and "compensation was on" not in err
    for path in (p for p in sorted(out.iterdir()) if p.name not in NO_COMMENTS):
        lines = _notes(path, ("thermal",))
        assert any(basis in ln for ln in lines), path.name
        assert all(ln.isascii() for ln in lines if "THERMAL" in ln)


def test_an_unrecorded_state_is_warned_of(maps, capsys, tmp_path) -> None:
    code, _, err = volmap(capsys, "export", maps["unrecorded"], "--format", "grid", "-o",
                          tmp_path / "g", "--allow-undetermined")
    assert code == 0
    assert ("volmap export: warning: the map does not record whether the controller's "
            "compensation was on") in err
    code, _, err = volmap(capsys, "export", maps["off"], "--format", "grid", "-o",
                          tmp_path / "h", "--allow-undetermined")
    assert code == 0 and "does not record whether" not in err


def test_a_map_of_an_older_volmap_reads_as_not_recorded(maps, capsys, tmp_path) -> None:
    model = _model(maps["on"])
    del model["machine_state"]
    old = tmp_path / "model.json"
    old.write_text(json.dumps(model), encoding="utf-8")
    code, stdout, err = volmap(capsys, "export", old, "--format", "grid", "-o",
                               tmp_path / "g", "--allow-undetermined")
    assert code == 0, err
    assert "does not record whether the controller's compensation was on" in err
    assert "thermal basis not recorded (a map of an older volmap)" in stdout
    model["machine_state"] = {"compensation": "maybe"}
    old.write_text(json.dumps(model), encoding="utf-8")
    code, _, err = volmap(capsys, "export", old, "--format", "grid", "-o", tmp_path / "h")
    assert code == 2 and "machine_state.compensation: must be" in err and err.count("\n") == 1


def test_compare_refuses_maps_on_different_thermal_bases(maps, capsys) -> None:
    """Finding 4: the warm run's readings corrected to 20 °C against the same readings not
    corrected differ by the 34.5 ppm expansion alone; compare refuses the pair."""
    code, stdout, err = volmap(capsys, "compare", maps["off"], maps["warm"])
    assert code == 2 and stdout == "" and err.count("\n") == 1, err
    assert err.startswith(f"volmap: error: different thermal bases: {maps['warm']} is "
                          f"corrected to 20 °C, {maps['off']} is the machine at its "
                          "temperature during the run")


def test_compare_states_both_states(maps, capsys) -> None:
    # the fixture ran "on" before "warm" (whose readings "off" holds): given in the order of
    # a re-check after the uncompensated run, --order-as-given (compare refuses it otherwise)
    code, stdout, err = volmap(capsys, "compare", maps["off"], maps["on"], "--json",
                               "--order-as-given")
    assert code in (0, 1), err
    result = json.loads(stdout)
    assert result["a"]["compensation"] == "off" and result["b"]["compensation"] == "on"
    assert result["a"]["thermal"]["basis"] == result["b"]["thermal"]["basis"] == "as measured"
    code, stdout, _ = volmap(capsys, "compare", maps["off"], maps["on"], "--order-as-given")
    line = stdout.splitlines()[0]
    assert "A compensation off, B compensation on (a re-check)" in line
    assert ("(worse) only if both runs were at the same scale temperature (not recorded)"
            in line)
    # with a recorded temperature the caveat goes and the temperatures are stated ("on"
    # against "recorded": "recorded" and "off" hold the same readings, refused as one
    # measurement)
    code, stdout, _ = volmap(capsys, "compare", maps["on"], maps["recorded"])
    line = stdout.splitlines()[0]
    assert "only if both runs" not in line
    assert "A compensation on (a re-check), B compensation off" in line


def test_the_report_states_a_recorded_machine_temperature(maps, capsys, tmp_path) -> None:
    """Finding 19: an imported machine_temperature column (23.0 °C) reaches the report's
    Temperature paragraph and a warning in the verdict (the map is not corrected); the
    corrected map's verdict says 20 °C from 23.00 °C."""
    import html

    texts = {}
    for key in ("recorded", "warm", "off"):
        code, _, err = volmap(capsys, "report", maps[key], "-o", tmp_path / f"{key}.html")
        assert code == 0, err
        texts[key] = html.unescape((tmp_path / f"{key}.html").read_text(encoding="utf-8"))
    rec = texts["recorded"]
    # the one record of finding 9 (review 3): the map's, the verdict's and the exports'
    assert ("Machine scale temperature recorded with the readings (the table's "
            "machine_temperature column): 120 readings, 23.000 °C at the start") in rec
    assert "Machine temperatures are not recorded" not in rec
    assert ("WARNING: the machine at its temperature during the run, 23.00 °C (recorded with "
            "the readings), NOT corrected to 20 °C: every value is of the machine at that "
            "temperature") in rec
    assert "corrected from scales at 23.00 °C ± 0.2 K" in texts["warm"]
    assert "Machine temperatures are not recorded" in texts["off"]
    assert "WARNING: the machine at its temperature" not in texts["off"]


def test_history_names_each_maps_state(maps, capsys, tmp_path) -> None:
    """Finding 4: history's rows (JSON and the HTML table) say which map is compensated and
    on which thermal basis."""
    import html

    page = tmp_path / "h.html"
    code, stdout, err = volmap(capsys, "history", maps["off"], maps["on"], maps["warm"], "-o",
                               page, "--json")
    assert code == 0, err
    rows = {r["path"]: (r["compensation"], r["thermal"]["basis"])
            for r in json.loads(stdout)["maps"]}
    assert rows == {str(maps["off"]): ("off", "as measured"),
                    str(maps["on"]): ("on", "as measured"), str(maps["warm"]): ("off", "20 C")}
    text = html.unescape(page.read_text(encoding="utf-8"))
    assert "thermal basis" in text and "the machine at 20 C (ISO 1)" in text


def test_linuxcnc_increments_carry_no_backlash(maps, capsys, tmp_path) -> None:
    """Review 3, finding 3: the tables active during a re-check carry the backlash already
    (±b/2), so increments added to them carry none: every line forward = reverse, whatever the
    machine file states; an explicit non-zero backlash with --increment is refused."""
    out = tmp_path / "inc"
    code, stdout, err = volmap(capsys, "export", maps["on"], "--format", "linuxcnc", "-o", out,
                               "--kinematics", "volmapkins", "--increment",
                               "--allow-undetermined")
    assert code == 0, err
    assert "backlash 0 (--increment: the backlash stays in the tables" in stdout + err
    for axis in "xyz":
        rows = [line.split() for line in (out / f"{axis}-comp.txt").read_text().splitlines()]
        assert rows and all(len(r) == 3 and float(r[1]) == float(r[2]) for r in rows), axis
    code, stdout, err = volmap(capsys, "export", maps["on"], "--format", "linuxcnc", "-o",
                               tmp_path / "refused", "--kinematics", "volmapkins", "--increment",
                               "--allow-undetermined", "--set", "backlash=0.01")
    assert code == 2 and err.count("\n") == 1 and "--increment with --set backlash" in err
    assert not (tmp_path / "refused").exists()


# ------------------------------------------------- --temperature (review 2, finding 3)


def _grid(capsys, session: Path, out: Path, *extra: str):
    """(nodes (n, 3), corrections (n, 3), the grid.csv text) of ``volmap export SESSION
    --format grid``, grid.csv read by its documented rules (docs/export-grid-isg.md: '# key:
    value' lines, a header row, x, y, z, dx, dy, dz per row)."""
    import numpy as np

    code, _out, err = volmap(capsys, "export", session, "--format", "grid", "-o", out,
                             "--allow-undetermined", *extra)
    assert code == 0, err
    text = (out / "grid.csv").read_text(encoding="utf-8")
    rows = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    assert rows[0] == "x,y,z,dx,dy,dz"
    values = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    return values[:, :3], values[:, 3:], text


def test_temperature_as_measured_is_the_map_of_the_same_readings_not_corrected(
        maps, capsys, tmp_path) -> None:
    """``--temperature as-measured`` of the map corrected to 20 °C gives the tables of the
    same readings mapped without the correction ("off": the warm run's readings imported, no
    plan), to 1e-9 mm; the default is the 20 °C map, which differs by the expansion
    −k (q − q_ref) with k = 11.5 ppm/K × 3 K by hand (the reference is 0, 0, 0)."""
    import numpy as np

    p, warm, _ = _grid(capsys, maps["warm"], tmp_path / "w")
    q, back, text = _grid(capsys, maps["warm"], tmp_path / "b", "--temperature", "as-measured")
    r, off, _ = _grid(capsys, maps["off"], tmp_path / "o")
    assert np.array_equal(p, q) and np.array_equal(p, r)
    np.testing.assert_allclose(back, off, rtol=0, atol=1e-9)
    k = 11.5e-6 * (23.0 - 20.0)
    rng = _model(maps["warm"])["measured_range_mm"]  # beyond it the grid holds the edge value
    held = np.stack([np.clip(p[:, i], *rng[a]) for i, a in enumerate("XYZ")], axis=1)
    np.testing.assert_allclose(back - warm, -k * held, rtol=0, atol=1e-9)  # correction = −e
    assert np.abs(back - warm).max() > 0.04  # 34.5 ppm over 1500 mm: 52 µm
    # stated in the header and README.txt's THERMAL BASIS
    (thermal,) = [ln for ln in text.splitlines() if ln.startswith("# thermal: ")]
    for said in (thermal, (tmp_path / "b" / "README.txt").read_text(encoding="utf-8")):
        assert ("THERMAL BASIS: tables of the machine at its temperature during the run, 23.00 "
                "C (recorded with the readings), NOT corrected to 20 C") in said
        assert ("--temperature as-measured: the map's correction to 20 C (X -34.5, Y -34.5, Z "
                "-34.5 ppm of the positions from the reference) taken back out") in said


def test_temperature_20_corrects_a_map_with_a_recorded_temperature(maps, capsys,
                                                                   tmp_path) -> None:
    """``--temperature 20`` of the map not corrected whose readings carry a machine
    temperature (23.0 °C) and whose machine file gives α (11.5 ppm/K) equals the map the run
    corrected from the same 23.0 °C with that α, to 1e-9 mm; its header and README say so."""
    import numpy as np

    _p, warm, _ = _grid(capsys, maps["warm"], tmp_path / "w")
    _q, plain, _ = _grid(capsys, maps["recorded"], tmp_path / "r")
    _r, to20, text = _grid(capsys, maps["recorded"], tmp_path / "t", "--temperature", "20")
    np.testing.assert_allclose(to20, warm, rtol=0, atol=1e-9)
    assert np.abs(plain - warm).max() > 0.04
    (thermal,) = [ln for ln in text.splitlines() if ln.startswith("# thermal: ")]
    for said in (thermal, (tmp_path / "t" / "README.txt").read_text(encoding="utf-8")):
        assert ("THERMAL BASIS: tables of the machine at 20 C (ISO 1): corrected from scales at "
                "23.00 C with expansion 11.5 ppm/K +- 1 ppm/K (correction -34.5 ppm") in said
        assert "--temperature 20: corrected to 20 C at the export" in said
    # the map's own basis, named: the same tables as without the flag
    _s, same, text = _grid(capsys, maps["warm"], tmp_path / "s", "--temperature", "20")
    assert np.array_equal(same, warm) and "--temperature 20: the map's own basis" in text


def test_temperature_20_is_refused_without_a_temperature_or_a_coefficient(maps, capsys,
                                                                         tmp_path) -> None:
    """One line, exit 2, nothing written: ``20`` of a map not corrected whose machine
    temperature is not recorded, or whose machine file gives no expansion coefficient; either
    flag of a map that does not record its thermal basis; a value not offered."""
    out = tmp_path / "out"
    code, stdout, err = volmap(capsys, "export", maps["off"], "--format", "grid", "-o", out,
                               "--temperature", "20")
    assert (code, stdout, err.count("\n")) == (2, "", 1), err
    assert err.startswith(f"volmap: error: {maps['off']}: --temperature 20: the map is of the "
                          "machine at its temperature during the run, not corrected to 20 C, "
                          "and the machine temperature is not recorded with the readings")
    assert "expansion_ppm_per_k" not in err  # the session's machine file gives it
    bare = maps["on"].parent / "machine.toml"  # the same machine without [thermal]
    code, stdout, err = volmap(capsys, "export", maps["recorded"], "--format", "grid", "-o", out,
                               "--temperature", "20", "--machine", bare)
    assert (code, stdout, err.count("\n")) == (2, "", 1), err
    assert (f"{bare} gives no [thermal] expansion_ppm_per_k (the scales' expansion "
            "coefficient): it cannot be corrected to 20 C; nothing written") in err
    model = _model(maps["warm"])
    del model["machine_state"]
    old = tmp_path / "model.json"
    old.write_text(json.dumps(model), encoding="utf-8")
    for choice in ("20", "as-measured"):
        code, _, err = volmap(capsys, "export", old, "--format", "grid", "-o", out,
                              "--temperature", choice)
        assert code == 2 and err.count("\n") == 1, err
        assert (f"--temperature {choice}: the map does not record its thermal basis (a map of "
                "an older volmap)") in err
    code, _, err = volmap(capsys, "export", maps["warm"], "--format", "grid", "-o", out,
                          "--temperature", "23")
    assert code == 2 and err.count("\n") == 1 and "'23' is not one of" in err, err
    code, _, err = volmap(capsys, "export", maps["warm"], "--format", "csv", "-o",
                          tmp_path / "x.csv", "--temperature", "20")
    assert code == 2 and "--temperature applies to the compensation formats" in err, err
    assert not out.exists() and not (tmp_path / "x.csv").exists()


def test_the_machine_files_temperature_chooses_the_basis_of_export_and_report(
        maps, capsys, tmp_path) -> None:
    """``[compensation] temperature = 20`` in the machine file: ``volmap export`` writes the
    20 °C tables of the map not corrected (23.0 °C recorded, α from the same file) and says
    where the choice came from (the flag overrides it); the report's compensation section
    predicts the same tables (its SINUMERIK row is the figure the export prints) and states
    their basis; without it the report names the map's own basis."""
    import html
    import re

    machine = tmp_path / "machine.toml"
    text = (maps["warm"].parent / "machine.toml").read_text(encoding="utf-8")
    machine.write_text(text.replace("[compensation.linuxcnc]",
                                    "[compensation]\ntemperature = 20\n\n[compensation.linuxcnc]"),
                       encoding="utf-8")
    session = _import(tmp_path, "chosen", (maps["recorded"].parent / "recorded.csv").read_text(
        encoding="utf-8"), machine)
    assert _call("map", session, "--degree", "2") == 0
    _p, by_file, text20 = _grid(capsys, session, tmp_path / "g")
    _q, by_flag, _ = _grid(capsys, maps["recorded"], tmp_path / "f", "--temperature", "20")
    import numpy as np

    np.testing.assert_allclose(by_file, by_flag, rtol=0, atol=1e-12)
    assert "--temperature 20: corrected to 20 C at the export" in text20
    code, out, err = volmap(capsys, "export", session, "--format", "sinumerik", "-o",
                            tmp_path / "s", "--allow-undetermined")
    assert code == 0, err
    assert re.search(r"temperature 20 \(\S+ \(its machine file\), line \d+ \[compensation\]\)",
                     out), out
    left = re.search(r"left by the tables: RMS ([\d.]+) um, max ([\d.]+) um", out).groups()
    code, out, err = volmap(capsys, "export", session, "--format", "grid", "-o",
                            tmp_path / "a", "--allow-undetermined", "--temperature",
                            "as-measured")
    assert code == 0 and "temperature as-measured (--temperature, overrides " in out, err
    code, _, err = volmap(capsys, "report", session, "-o", tmp_path / "r.html")
    assert code == 0, err
    page = html.unescape((tmp_path / "r.html").read_text(encoding="utf-8"))
    assert ("Thermal basis of these tables: the machine at 20 °C (ISO 1): corrected from "
            "scales at 23.00 °C with expansion 11.5 ppm/K ± 1 ppm/K") in page
    assert "(the machine file's [compensation] temperature = 20)" in page
    row = re.search(r"<tr><td>sinumerik</td>(.*?)</tr>", page, re.S).group(1)
    cells = re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)
    assert [cells[5], cells[6]] == list(left), (cells, left)
    code, _, err = volmap(capsys, "report", maps["recorded"], "-o", tmp_path / "own.html")
    assert code == 0, err
    own = html.unescape((tmp_path / "own.html").read_text(encoding="utf-8"))
    assert ("Thermal basis of these tables: the machine at its temperature during the run, "
            "23.00 °C (recorded with the readings), NOT corrected to 20 °C (the map's own "
            "basis, what volmap export writes without --temperature)") in own
    bad = tmp_path / "bad.toml"
    bad.write_text(machine.read_text(encoding="utf-8").replace("temperature = 20",
                                                               'temperature = "21"'))
    code, stdout, err = volmap(capsys, "export", session, "--format", "grid", "-o",
                               tmp_path / "x", "--machine", bad)
    assert (code, stdout, err.count("\n")) == (2, "", 1), err
    assert "temperature: must be one of 'as-measured', '20', not '21'" in err, err
    assert not (tmp_path / "x").exists()
