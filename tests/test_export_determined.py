"""``volmap export`` writes only what the error map determines (review finding 2, session 4).

A map with not-determined terms: the seed-000 experiment's 600 × 300 × 300 mm grid with three
reflector offsets and five stations (the example plan before finding 1) on the simulated bridge
CMM (``ErrorModel.default()``, the plan's instrument noise), through ``volmap map`` at its
default degree 4: EAX, EBX, ECX, EZY, ECZ and EB0Z are not determined. Every format that would
write one of them is refused in one line (exit status 2, nothing written); with
``--allow-undetermined`` the files are written and their headers say so; the simulator's truth
shows why the refusal is right (the loaded grid makes the machine worse where it was
measured). The demo's map (everything determined) still exports in every format, and the map's
own U printed beside "left by the tables" is the largest 2u of the modelled error over the
measured region, recomputed here on a dense grid from model.json's covariance.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import shutil
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from helpers_machines import paper_plan_text
from helpers_maps import write_table

from app.cli import main
from drivers.sim.machine_model import ErrorModel

ROOT = Path(__file__).resolve().parents[1]
FORMATS = ("grid", "isg", "linuxcnc", "sinumerik", "heidenhain", "fanuc")
NOT_DETERMINED = ["EAX", "EBX", "ECX", "EZY", "ECZ", "EB0Z"]

def volmap(*args) -> tuple[int, str, str]:
    """``volmap ARGS`` through the real entry point: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err), pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    code = info.value.code
    return (0 if code is None else int(code)), out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def thin(tmp_path_factory) -> Path:
    """model.json of the seed-000 grid's map (module docstring)."""
    from procedures.calibration import layout
    from procedures.plan import load_plan
    from procedures.predict import _noise_free

    folder = tmp_path_factory.mktemp("thin")
    shutil.copy(ROOT / "examples" / "machine-cmm.toml", folder / "machine-cmm.toml")
    text = (ROOT / "examples" / "plan-seed000.toml").read_text(encoding="utf-8")
    (folder / "plan.toml").write_text(paper_plan_text(text), encoding="utf-8")
    plan = load_plan(folder / "plan.toml")
    lay = layout(plan)
    truth = ErrorModel.default()
    actual = np.concatenate([truth.actual(lay.commanded[i:i + 1], lay.t[i])
                             for i in range(len(lay.t))])
    stations = np.array([s.position for s in plan.stations], float)
    r = np.linalg.norm(actual[lay.obs_point] - stations[lay.segment_station[lay.obs_segment]],
                       axis=1)
    sigma = plan.measure.sigma_offset_mm + plan.measure.sigma_ppm * 1e-6 * r
    rng = np.random.default_rng(5)
    net = dataclasses.replace(_noise_free(plan, lay),
                              observed=r - 300.0 + sigma * rng.standard_normal(len(r)))
    table = write_table(folder / "thin.csv", net, lay.commanded, lay.t)
    code, _, err = volmap("map", table, "--machine", folder / "machine-cmm.toml", "--out",
                          folder / "map")
    assert code == 0, err
    model = folder / "map" / "model.json"
    assert list(json.loads(model.read_text())["not_determined"]) == NOT_DETERMINED
    return model


@pytest.mark.parametrize("fmt, extra, named", [
    ("grid", [], NOT_DETERMINED),
    ("isg", [], NOT_DETERMINED),
    ("linuxcnc", [], NOT_DETERMINED[:5]),              # trivkins: no squareness written
    ("linuxcnc", ["--kinematics", "volmapkins"], NOT_DETERMINED),
    ("sinumerik", [], NOT_DETERMINED),                 # squareness merged into CEC
    ("sinumerik", ["--set", "squareness=none"], NOT_DETERMINED[:5]),
    ("heidenhain", [], NOT_DETERMINED),
    ("fanuc", [], NOT_DETERMINED[:5]),
    ("fanuc", ["--tables", "lines"], ["EZY"]),          # lines: positioning, straightness
])
def test_a_not_determined_term_is_refused_in_one_line(thin, tmp_path, fmt, extra, named) -> None:
    out = tmp_path / "out"
    code, stdout, err = volmap("export", thin, "--format", fmt, "-o", out, *extra)
    assert code == 2 and stdout == "" and err.count("\n") == 1, (code, err)
    assert err.startswith(f"volmap: error: {thin}: --format {fmt} would write "
                          f"{', '.join(named)}, which the error map does not determine ")
    assert "--allow-undetermined" in err and "Traceback" not in err
    assert not out.exists()


def _header_lines(path: Path) -> list[str]:
    """The comment lines of a written file, by its format's comment syntax."""
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".json":
        return [str(json.loads(text).get("override", ""))]
    marks = {".csv": ("#", "//"), ".lis": ("#",), ".INI": (";",), ".ini": ("#", ";"),
             ".hal": ("#",), ".TXT": ("volmap", "EXPORTED"),
             ".txt": ("",)}[path.suffix]  # README.txt: text for the engineer, every line
    return [ln for ln in text.splitlines() if ln.lstrip().startswith(marks)]


# files without a comment syntax the controller reads past: LinuxCNC's COMP_FILEs (reading
# stops at the first line that is not numbers), HEIDENHAIN .COM/.CMA, FANUC's PITCH.TXT program;
# and two that hold no table: the volmapkins module's source (its parameters are in the .hal,
# which states it) and ISG's startup-list lines naming volcomp.lis (which states it)
NO_COMMENTS = {"x-comp.txt", "y-comp.txt", "z-comp.txt", "volmapkins.comp", "CONFIG.CMA",
               "VOLMAP_X.COM", "VOLMAP_Y.COM", "VOLMAP_Z.COM", "PITCH.TXT",
               "hochlauf-snippet.lis"}


@pytest.mark.parametrize("fmt, extra", [("grid", []), ("isg", []), ("sinumerik", []),
                                        ("linuxcnc", ["--kinematics", "volmapkins",
                                                      "--set", "backlash=0"]),
                                        ("heidenhain", []), ("fanuc", [])])
def test_the_override_is_stated_in_every_header(thin, tmp_path, fmt, extra) -> None:
    out = tmp_path / "out"
    code, _, err = volmap("export", thin, "--format", fmt, "-o", out, *extra,
                          "--allow-undetermined")
    assert code == 0, err
    files = sorted(p for p in out.iterdir())
    assert files
    written = ", ".join(NOT_DETERMINED if fmt != "fanuc" else NOT_DETERMINED[:5])
    note = f"NOT DETERMINED BY THE ERROR MAP, WRITTEN ANYWAY: {written}"
    assert f"volmap export: WARNING: EXPORTED WITH --allow-undetermined: {note}\n" in err
    for path in files:
        if path.name in NO_COMMENTS:
            continue
        assert any(note in ln for ln in _header_lines(path)), path.name
    assert any(p.name not in NO_COMMENTS for p in files) or fmt == "heidenhain"


def test_the_refusal_is_what_the_simulated_machine_needs(thin, tmp_path) -> None:
    """Independent truth: the simulator's error (ErrorModel.default(), what the table was
    simulated with) plus the forced grid's correction at its nodes inside the measured region
    is larger than the error alone: loading the map would make the machine worse where it was
    measured (finding 2: 13 -> 39 µm max), by about the rigid part the map cannot observe,
    which its printed U covers."""
    out = tmp_path / "g"
    code, stdout, _ = volmap("export", thin, "--format", "grid", "-o", out,
                             "--allow-undetermined")
    assert code == 0
    doc = json.loads((out / "grid.json").read_text())
    axes = [np.asarray(doc["axes"][k]) for k in "xyz"]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    correction = np.asarray(doc["correction"]).reshape(-1, 3)
    rng = json.loads(thin.read_text())["measured_range_mm"]
    inside = np.all([(nodes[:, i] >= rng[a][0]) & (nodes[:, i] <= rng[a][1])
                     for i, a in enumerate("XYZ")], axis=0)
    error = ErrorModel.default().error(nodes[inside], np.zeros(3))
    before = np.linalg.norm(error, axis=1).max() * 1e3
    after = np.linalg.norm(error + correction[inside], axis=1).max() * 1e3
    print(f"\nthin map loaded as a grid: max {before:.2f} -> {after:.2f} µm in the region")
    assert after > 2 * before
    line = next(ln for ln in stdout.splitlines() if "the map itself" in ln)
    U = float(line.split("U = 2u up to ")[1].split(" um")[0])
    assert after - before < U  # what the loaded map adds is inside its own U (295 µm)


def _dense_U(model_json: Path) -> float:
    """2 · max over a dense grid of the measured region (11 per axis, the bounds included) of
    the largest 1σ of the modelled error vector (worst direction), from model.json's own
    parameters and covariance, µm."""
    from app.errormap.io import read_model
    from app.errormap.model import FRAME, design

    m, data = read_model(model_json)
    rng = data["measured_range_mm"]
    dense = np.stack(np.meshgrid(*[np.linspace(*rng[a], 11) for a in "XYZ"], indexing="ij"),
                     axis=-1).reshape(-1, 3)
    use = [j for j, q in enumerate(m.params) if q.name not in FRAME]
    A = design(m.kinematics, [m.params[j] for j in use], dense, np.zeros_like(dense))
    sigma = np.einsum("nij,jk,nlk->nil", A, m.cov[np.ix_(use, use)], A)
    return 2e3 * float(np.sqrt(np.linalg.eigvalsh(sigma)[:, -1].max()))


def test_the_demo_map_exports_everywhere_with_its_own_U(demo_run, tmp_path) -> None:
    model = demo_run(1).out / "map" / "model.json"
    assert json.loads(model.read_text())["not_determined"] == {}
    U = _dense_U(model)
    for fmt in FORMATS:
        code, stdout, err = volmap("export", model, "--format", fmt, "-o", tmp_path / fmt,
                                   *(["--set", "backlash=0"] if fmt == "linuxcnc" else []))
        assert code == 0 and "WARNING" not in err and "allow-undetermined" not in stdout, err
        line = next(ln for ln in stdout.splitlines() if "the map itself" in ln)
        printed = float(line.split("U = 2u up to ")[1].split(" um")[0])
        # the pitch nodes and bounds against the dense grid: within 2 % (printed to 3 digits)
        assert printed == pytest.approx(U, rel=0.02), (fmt, printed, U)
        if fmt in ("linuxcnc", "sinumerik", "heidenhain", "fanuc"):
            lines = stdout.splitlines()
            left = [i for i, ln in enumerate(lines) if "left by the tables" in ln
                    and "the map itself" not in ln]
            assert left and all(i < lines.index(line) for i in left)
    with open(tmp_path / "grid" / "grid.csv", encoding="utf-8") as f:
        assert not any("override" in row[0] for row in csv.reader(f) if row)
