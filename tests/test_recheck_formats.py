"""``volmap recheck`` reads the prediction of every 1-D export (review 4 left it tested with
LinuxCNC's README.txt only): SINUMERIK, HEIDENHAIN and LinuxCNC folders of the shared demo
(seed 1) each give their own prediction, and the re-check's figures (the demo's own map as a
stand-in, labelled compensation on; the export's fit volume = its measured region, tool offset
0) are the same whatever the format; the grid and ISG exports, which predict no re-check, are
refused in one line.

Independent of ``app.cli.recheck.PREDICTION``: each README's prediction is read here with a
plain split of its line, and the expected fit volume is the map summary's measured range.
"""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from app.cli import main

ONE_D = ("linuxcnc", "sinumerik", "heidenhain")


def recheck(*args) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            main(["recheck", *(str(a) for a in args)])
        except SystemExit as exc:
            return int(exc.code or 0), out.getvalue()
    return 0, out.getvalue()


def stated(readme: str) -> dict[str, float]:
    """The README's 'as a re-check map shows it ...: RMS a +- b um, max c +- d um' in mm, 1σ."""
    lines = [ln for ln in readme.splitlines() if "as a re-check map shows it" in ln]
    assert len(lines) == 1, readme
    words = lines[0].split("removed): ", 1)[1].replace(",", "").split()
    # RMS a +- b um max c +- d um (U = 2u)
    assert words[0] == "RMS" and words[2] == "+-" and words[5] == "max", words
    return {"rms": float(words[1]) * 1e-3, "u_rms": float(words[3]) * 1e-3 / 2,
            "max": float(words[6]) * 1e-3, "u_max": float(words[8]) * 1e-3 / 2}


def stand_in(demo, tmp_path):
    """The demo's map as the re-check map: its model.json, labelled as measured with the
    tables loaded (the demo measured with the compensation off, which recheck refuses)."""
    data = json.loads((demo / "map" / "model.json").read_text(encoding="utf-8"))
    assert data["machine_state"]["compensation"] == "off"
    data["machine_state"]["compensation"] = "on"
    model = tmp_path / "model.json"
    model.write_text(json.dumps(data), encoding="utf-8")
    return model


def test_every_1d_export_gives_its_prediction_and_the_same_recheck_figures(demo_run,
                                                                           tmp_path) -> None:
    demo = demo_run(1).out
    model = stand_in(demo, tmp_path)
    span = json.loads((demo / "map" / "summary.json").read_text())["measured_range_mm"]
    found = {}
    for fmt in ONE_D:
        folder = demo / "compensation" / fmt
        expected = stated((folder / "README.txt").read_text(encoding="utf-8"))
        code, said = recheck(model, "--export", folder, "--json")
        v = json.loads(said)
        # the demo's map is the uncompensated machine: far from what any of the tables leave
        assert code == 1 and v["verdict"] == "differs", said
        assert v["compensation"] == "on"
        assert v["fit_volume_mm"] == {a: list(lo_hi) for a, lo_hi in span.items()}
        assert v["tool_offset_mm"] == [0.0, 0.0, 0.0]
        for key in ("rms", "max"):
            assert v[key]["predicted"] == pytest.approx(expected[key], abs=1e-12)
            assert v[key]["u_predicted"] == pytest.approx(expected[f"u_{key}"], abs=1e-12)
        found[fmt] = {key: (v[key]["found"], v[key]["u_found"]) for key in ("rms", "max")}
        # the text verdict names the same re-check figures
        code, text = recheck(model, "--export", folder)
        assert code == 1 and text.startswith("volmap recheck: re-check differs"), text
    assert found["sinumerik"] == found["linuxcnc"] == found["heidenhain"], found


@pytest.mark.parametrize("fmt", ["grid", "isg"])
def test_an_export_that_predicts_no_recheck_is_refused_in_one_line(demo_run, tmp_path,
                                                                   fmt) -> None:
    demo = demo_run(1).out
    code, said = recheck(stand_in(demo, tmp_path), "--export", demo / "compensation" / fmt)
    assert code == 2 and len(said.splitlines()) == 1, said
    assert "0 re-check predictions" in said and "only a 1-D export (linuxcnc, sinumerik, " \
        "heidenhain, fanuc)" in said and f"{fmt}/README.txt" in said, said


def test_a_stated_prediction_must_be_the_exports_in_value_and_in_u(demo_run, tmp_path) -> None:
    """``--rms V,U`` / ``--max V,U`` as printed (0.01 µm): the README's own pair goes on to the
    verdict; 0.01 µm off in the value or in U alone is another prediction, refused in one line
    (review 6, RC3: the U was not compared)."""
    demo = demo_run(1).out
    folder = demo / "compensation" / "sinumerik"
    model = stand_in(demo, tmp_path)
    p = stated((folder / "README.txt").read_text(encoding="utf-8"))
    for key in ("rms", "max"):
        value, big_u = p[key] * 1e3, 2 * p[f"u_{key}"] * 1e3  # as printed: µm, U = 2u
        code, said = recheck(model, "--export", folder, f"--{key}", f"{value:.2f},{big_u:.2f}")
        assert code == 1 and said.startswith("volmap recheck: re-check differs"), said
        for wrong in (f"{value + 0.01:.2f},{big_u:.2f}", f"{value:.2f},{big_u + 0.01:.2f}"):
            code, said = recheck(model, "--export", folder, f"--{key}", wrong)
            assert code == 2 and len(said.splitlines()) == 1, said
            assert f"--{key} {wrong}: not the prediction of --export" in said, said
