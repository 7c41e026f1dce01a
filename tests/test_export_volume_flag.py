"""``volmap export --volume X=LO..HI,…``: the fit volume of the 1-D tables from the command line.

Through the real entry point (app.cli.main). The flag is checked as the machine file's
``[compensation] volume`` is (finite lengths within 1 km, LO <= HI, not wholly outside the
travel), each refusal one ``volmap: error:`` line naming the flag, exit status 2, nothing
written; it overrides the file, and the output says where the volume came from. The fit volume
the tables were fitted over is read back from what the written files say (the SINUMERIK
header's "tables: least squares … over X 300..1100, …" line and the summary).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.test_compensation_table import export, line_of, machine_file, options_line
from tests.test_export_linuxcnc import model_json  # noqa: F401  (the fixture)

#: The map's travel (drivers/sim/machine_model.DEFAULT_TRAVEL) and measured range (the
#: simulated grid of tests/test_errormap.simulated_csv: 100 mm inside the travel).
MEASURED = {"X": (100.0, 1400.0), "Y": (100.0, 1100.0), "Z": (-900.0, -100.0)}


def fitted_volume(text: str) -> dict[str, tuple[float, float]]:
    """The fit volume a file or the output states ("… tables over X 300..1100, … mm")."""
    found = re.search(r"over (X (\S+)\.\.(\S+), Y (\S+)\.\.(\S+), Z (\S+)\.\.(\S+)) mm", text)
    assert found, text
    v = [float(x.rstrip(",")) for x in found.groups()[1:]]
    return {"X": (v[0], v[1]), "Y": (v[2], v[3]), "Z": (v[4], v[5])}


def test_volume_flag_is_the_fit_volume(model_json: Path, tmp_path: Path, capsys) -> None:  # noqa: F811
    code, out, err = export(model_json, tmp_path / "s", "sinumerik", "--volume",
                            "X=300..1100,z=-600..-200", capsys=capsys)
    assert code == 0, err
    header = (tmp_path / "s" / "AX_EEC.INI").read_text(encoding="ascii")
    want = {"X": (300.0, 1100.0), "Y": MEASURED["Y"], "Z": (-600.0, -200.0)}
    assert fitted_volume(header) == want  # axes not given: the measured range
    assert fitted_volume(out) == want
    assert "volume X 300..1100, Z -600..-200 (--volume)" in options_line(out)
    # partly outside the travel: clipped into it, as the machine file's volume is
    code, out, err = export(model_json, tmp_path / "l", "linuxcnc",
                            "--set", "backlash=0", "--volume",
                            "X=-500..700", capsys=capsys)
    assert code == 0, err
    assert fitted_volume(out)["X"] == (0.0, 700.0)


def test_volume_flag_overrides_the_machine_file(model_json: Path, tmp_path: Path,  # noqa: F811
                                                capsys) -> None:
    machine = machine_file(tmp_path, "\n[compensation]\nvolume = { X = [200.0, 800.0] }\n")
    code, out, err = export(model_json, tmp_path / "f", "fanuc", "--machine", str(machine),
                            capsys=capsys)
    assert code == 0, err
    line = line_of(machine, "volume")
    assert f"volume X 200..800 ({machine}, line {line} [compensation])" in options_line(out)
    assert fitted_volume(out)["X"] == (200.0, 800.0)
    code, out, err = export(model_json, tmp_path / "g", "fanuc", "--machine", str(machine),
                            "--volume", "X=400..900", capsys=capsys)
    assert code == 0, err
    assert (f"volume X 400..900 (--volume, overrides {machine}, line {line} [compensation])"
            in options_line(out))
    assert fitted_volume(out)["X"] == (400.0, 900.0)
    params = (tmp_path / "g" / "PARAMETERS.TXT").read_text(encoding="utf-8")
    assert fitted_volume(params)["X"] == (400.0, 900.0)


@pytest.mark.parametrize(("fmt", "value", "message"), [
    ("sinumerik", "X=900..300", "--volume X=900..300: X: min 900 mm is greater than max 300 mm"),
    ("sinumerik", "X=2000..3000", "--volume X=2000..3000: X: 2000..3000 mm lies outside the "
     "travel 0..1500 mm of axis X"),
    ("linuxcnc", "Z=1..5", "--volume Z=1..5: Z: 1..5 mm lies outside the travel -1000..0 mm"),
    ("fanuc", "X=nan..300", "--volume X=nan..300: X: "),
    ("fanuc", "X=0..inf", "--volume X=0..inf: X: "),
    ("fanuc", "Y=0..1e300", "--volume Y=0..1e300: "),
    ("heidenhain", "X=100", "--volume X=100: X: expected LO..HI (mm), not '100'"),
    ("heidenhain", "W=0..100", "--volume W=0..100: expected X=LO..HI"),
    ("heidenhain", "X=0..100,X=0..200", "--volume X=0..100,X=0..200: axis X given twice"),
    ("sinumerik", "X=0..1,5..6", "--volume X=0..1,5..6: expected X=LO..HI"),
    ("grid", "X=0..100", "--volume applies to the 1-D tables (linuxcnc, sinumerik, heidenhain, "
     "fanuc), not --format grid"),
    ("csv", "X=0..100", "--volume applies to the 1-D tables"),
])
def test_volume_flag_refusals(model_json: Path, tmp_path: Path, capsys, fmt, value,  # noqa: F811
                              message) -> None:
    out_dir = tmp_path / "out"
    code, _out, err = export(model_json, out_dir, fmt, "--volume", value, capsys=capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("volmap: error: ") and message in lines[0], lines[0]
    assert "Traceback" not in err and not out_dir.exists()


def test_a_volume_beyond_the_measured_range_is_labelled_extrapolated(
        model_json: Path, tmp_path: Path, capsys) -> None:  # noqa: F811
    """Review 4, finding 15: a fit volume larger than the measured range (X 100..1400 here,
    nodes every 100 mm) fits the model's extrapolation beyond it; the nodes there were called
    "measured". Now the header and the output say which nodes are measured (inside the measured
    range) and which are extrapolated (inside the volume only); within the measured range the
    labels are as before."""
    code, out, err = export(model_json, tmp_path / "s", "sinumerik", "--volume",
                            "X=0..1500", capsys=capsys)
    assert code == 0, err
    header = (tmp_path / "s" / "AX_EEC.INI").read_text(encoding="ascii")
    for text in (header, out):
        assert "axis X nodes: measured 100..1400; extrapolated 0, 1500 mm (extrapolated: " \
               "inside the fit volume but beyond the measured range 100..1400 mm" in text
        assert "axis Y nodes: measured 100..1100; held 0, 1200 mm" in text  # no volume on Y
    code, out, err = export(model_json, tmp_path / "t", "sinumerik", capsys=capsys)
    assert code == 0, err
    assert "extrapolated" not in out.split("axis X nodes:")[1].split("\n")[0]
