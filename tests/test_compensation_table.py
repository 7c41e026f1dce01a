"""The machine file's ``[compensation]`` table: the options of ``volmap export`` per machine.

All through the real CLI entry (app.cli.main): a good file reaches the writers (the files show
the settings, the summary the volume and tool offset); an unknown format, an unknown key, a value
of the wrong type and a control character are refused in one line naming the file, the key and
its line (exit status 2, nothing written); ``--set`` and the flags override the file, and the
output says where every option came from.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from tests.test_errormap import MACHINE
from tests.test_export_linuxcnc import model_json, run_cli  # noqa: F401  (the fixture)

GOOD = """
[compensation]
tool_offset = [0.0, 0.0, -100.0]
extrapolation = "hold"
volume = { X = [200.0, 800.0], Y = [100.0, 900.0] }

[compensation.sinumerik]
cec_holds = "correction"
axis_names = { X = "AX1", Y = "AX2", Z = "AX3" }
max_points = 500
per_axis = false

[compensation.linuxcnc]
kinematics = "volmapkins"
max_trim = 0.5

[compensation.fanuc]
series = "30i"
interval = 100
magnification = { X = 1, Y = 1, Z = 1 }
"""


def machine_file(tmp_path: Path, extra: str, name: str = "machine.toml") -> Path:
    path = tmp_path / name
    path.write_text(MACHINE + extra, encoding="utf-8")
    return path


def line_of(path: Path, text: str) -> int:
    """1-based line of the first line of ``path`` that starts with ``text``."""
    lines = path.read_text(encoding="utf-8").splitlines()
    return next(i for i, line in enumerate(lines, 1) if line.startswith(text))


def export(model: Path, out: Path, fmt: str, *extra: str, capsys) -> tuple[int, str, str]:
    return run_cli(["export", str(model), "--format", fmt, "-o", str(out), *extra], capsys)


def options_line(out: str) -> str:
    found = [line for line in out.splitlines() if line.startswith("volmap export: options: ")]
    assert len(found) == 1, out
    return found[0]


def test_good_file_reaches_the_writers(model_json: Path, tmp_path: Path,  # noqa: F811
                                       capsys) -> None:
    from procedures.machine import load_machine

    machine = machine_file(tmp_path, GOOD)
    c = load_machine(machine).compensation
    assert c is not None and c.tool_offset == (0.0, 0.0, -100.0)
    assert c.volume == {"X": (200.0, 800.0), "Y": (100.0, 900.0)}
    assert c.formats["sinumerik"] == {"cec_holds": "correction", "per_axis": False,
                                      "axis_names": {"X": "AX1", "Y": "AX2", "Z": "AX3"},
                                      "max_points": 500}
    assert c.formats["fanuc"]["interval"] == 100.0 and isinstance(
        c.formats["fanuc"]["interval"], float)

    code, out, err = export(model_json, tmp_path / "s", "sinumerik", "--machine", str(machine),
                            capsys=capsys)
    assert code == 0, err
    eec = (tmp_path / "s" / "AX_EEC.INI").read_text(encoding="ascii")
    cec = (tmp_path / "s" / "NC_CEC.INI").read_text(encoding="ascii")
    assert "$AA_ENC_COMP[0,0,AX1]=" in eec and "$AN_CEC holds the correction" in cec
    # the fit volume and tool offset of the file: in the headers and the summary
    assert "over X 200..800, Y 100..900, Z -900..-100 mm" in eec
    assert "(tool offset 0, 0, -100 mm)" in out
    opts = options_line(out)
    here = f"{machine}, line {line_of(machine, 'cec_holds')} [compensation.sinumerik]"
    assert f"cec_holds correction ({here})" in opts
    assert f"tool offset 0, 0, -100 mm ({machine}, line {line_of(machine, 'tool_offset')} " \
        "[compensation])" in opts
    assert "tables lsq (default)" in opts
    assert f"volume X 200..800, Y 100..900 ({machine}, line {line_of(machine, 'volume')} " \
        "[compensation])" in opts

    # the summary equals the fit with the file's volume and tool offset
    from app.compensation import compensation_input, load_map
    from reports.export.tables import fit_tables

    m, data = load_map(model_json)
    inp = compensation_input(m, data, data["kinematics"]["pitch"], (0.0, 0.0, -100.0))
    fit = fit_tables(inp, "cross", volume=c.volume)
    assert fit.summary() in out

    code, out, err = export(model_json, tmp_path / "l", "linuxcnc",
                            "--set", "backlash=0", "--machine", str(machine),
                            capsys=capsys)
    assert code == 0, err
    assert (tmp_path / "l" / "volmapkins.comp").exists()
    assert "kinematics volmapkins (" in options_line(out)
    # grid takes no volume: the output says the file's volume is not used
    code, out, err = export(model_json, tmp_path / "g", "grid", "--machine", str(machine),
                            capsys=capsys)
    assert code == 0, err
    assert "(not used by --format grid)" in options_line(out)


def test_command_line_overrides_the_machine_file(model_json: Path, tmp_path: Path,  # noqa: F811
                                                 capsys) -> None:
    machine = machine_file(tmp_path, GOOD)
    code, out, err = export(model_json, tmp_path / "s", "sinumerik", "--machine", str(machine),
                            "--set", "cec_holds=error", "--tool-offset", "0,0,0",
                            "--extrapolation", "model", capsys=capsys)
    assert code == 0, err
    cec = (tmp_path / "s" / "NC_CEC.INI").read_text(encoding="ascii")
    assert "$AN_CEC holds the error" in cec and "$AN_CEC holds the correction" not in cec
    assert "AX1" in cec  # what the command line does not give still comes from the file
    opts = options_line(out)
    line = line_of(machine, "cec_holds")
    assert f"cec_holds error (--set, overrides {machine}, line {line} [compensation.sinumerik])" \
        in opts
    assert "tool offset 0, 0, 0 mm (--tool-offset, overrides " in opts
    assert "extrapolation model (--extrapolation, overrides " in opts
    assert "(tool offset 0, 0, 0 mm)" in out
    # --kinematics over the file's volmapkins
    code, out, err = export(model_json, tmp_path / "l", "linuxcnc",
                            "--set", "backlash=0", "--machine", str(machine),
                            "--kinematics", "trivkins", capsys=capsys)
    assert code == 0, err
    assert not (tmp_path / "l" / "volmapkins.comp").exists()
    assert "kinematics trivkins (--kinematics, overrides " in options_line(out)


def test_session_machine_file_is_used(demo_run, tmp_path: Path, capsys) -> None:
    """A session's own machine file gives the options when no --machine is given."""
    import h5py

    demo = demo_run(1).out
    session = tmp_path / "session.h5"
    shutil.copy(demo / "session.h5", session)
    with h5py.File(session, "r+") as f:
        text = f["machine/toml"].asstr()[()]
        del f["machine/toml"]
        f["machine"].create_dataset("toml", data=text + '\n[compensation.sinumerik]\n'
                                    'cec_holds = "correction"\n', dtype=h5py.string_dtype())
    code, out, err = export(session, tmp_path / "s", "sinumerik", capsys=capsys)
    assert code == 0, err
    assert "$AN_CEC holds the correction" in (tmp_path / "s" / "NC_CEC.INI").read_text(
        encoding="ascii")
    assert f"cec_holds correction ({session} (its machine file), line " in options_line(out)


@pytest.mark.parametrize("extra, key, message", [
    ("[compensation.okuma]\nmax_points = 10\n", "[compensation.okuma]",
     "compensation.okuma: unknown key: not an option nor a format"),
    ("[compensation.sinumerik]\ncolour = \"red\"\n", "colour",
     "compensation.sinumerik.colour: unknown key: --format sinumerik takes no setting 'colour'"),
    ("[compensation.isg]\nspacing = 50\n", "spacing",
     "compensation.isg.spacing: unknown key: --format isg takes no setting 'spacing' (it "
     "takes: none)"),
    ("[compensation]\ntool = [0, 0, 0]\n", "tool =",
     "compensation.tool: unknown key: not an option nor a format"),
    ("[compensation.sinumerik]\nmax_points = \"many\"\n", "max_points",
     "compensation.sinumerik.max_points: must be an integer, not 'many'"),
    ("[compensation.sinumerik]\nmax_points = 1000.0\n", "max_points",
     "must be an integer, not 1000.0"),
    ("[compensation.sinumerik]\ncec_holds = \"maybe\"\n", "cec_holds",
     "cec_holds: must be one of 'error', 'correction', not 'maybe'"),
    ("[compensation.sinumerik]\nper_axis = 1\n", "per_axis", "must be true or false, not 1"),
    ("[compensation.sinumerik]\naxis_names = \"AX1\"\n", "axis_names",
     "must be a table of axes"),
    ("[compensation.sinumerik]\naxis_names = { Q = \"AX1\" }\n", "axis_names",
     "'Q' is not an axis"),
    ("[compensation.fanuc]\ndetection_unit = \"0.001\"\n", "detection_unit",
     "must be a number, not '0.001'"),
    ("[compensation.fanuc]\ndetection_unit = nan\n", "detection_unit",
     "must be a finite number, not nan"),
    ("[compensation.linuxcnc]\nkinematics = \"genserkins\"\n", "kinematics",
     "must be one of 'trivkins', 'volmapkins', 'matrixkins'"),
    ("[compensation]\ntool_offset = [0, 0]\n", "tool_offset", "must hold 3 numbers, not 2"),
    ("[compensation]\ntables = \"spline\"\n", "tables", "must be one of 'lsq', 'lines'"),
    ("[compensation.volume]\nX = [900.0, 100.0]\n", "X =", "min 900 mm is greater than max"),
    ("[compensation.volume]\nX = [2000.0, 3000.0]\n", "X =", "lies outside the travel"),
    ("[compensation.volume]\nW = [0.0, 1.0]\n", "W =", "unknown axis"),
    ("[compensation.sinumerik]\naxis_names = { X = \"AX1\\nM30\" }\n", "axis_names",
     "contains a line feed (U+000A)"),
    ("[compensation.heidenhain]\naxis_names = { X = \"X\\u0000\" }\n", "axis_names",
     "contains a NUL (U+0000)"),
])
def test_bad_compensation_table_is_refused(model_json: Path, tmp_path: Path,  # noqa: F811
                                           capsys, extra: str, key: str, message: str) -> None:
    machine = machine_file(tmp_path, extra)
    out_dir = tmp_path / "o"
    fmt = re.search(r"compensation\.(sinumerik|heidenhain|fanuc|linuxcnc|isg)", extra)
    code, _out, err = export(model_json, out_dir, fmt.group(1) if fmt else "sinumerik",
                             "--machine", str(machine), capsys=capsys)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert f"{machine}, line {line_of(machine, key)}: " in err and message in err, err
    assert not out_dir.exists() or not any(out_dir.iterdir())
    # the same file is refused wherever volmap reads a machine file
    code, _out, err2 = run_cli(["plan", "new", str(machine), "-o", str(tmp_path / "p.toml")],
                               capsys)
    assert code == 2 and message in err2, err2


def test_scale_matrix_from_the_file_needs_a_matrix_kinematics(model_json: Path,  # noqa: F811
                                                              tmp_path: Path, capsys) -> None:
    machine = machine_file(tmp_path, '[compensation.linuxcnc]\nscale = "matrix"\n')
    code, _out, err = export(model_json, tmp_path / "o", "linuxcnc",
                             "--set", "backlash=0", "--machine", str(machine),
                             capsys=capsys)
    assert code == 2 and "scale matrix (" in err and "not trivkins (default)" in err, err
    code, _out, err = export(model_json, tmp_path / "o", "linuxcnc",
                             "--set", "backlash=0", "--machine", str(machine),
                             "--kinematics", "volmapkins", capsys=capsys)
    assert code == 0, err
    assert "scale matrix (" in options_line(_out) or "scale matrix" in _out
