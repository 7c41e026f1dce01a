"""The closed loop (review 2, finding 25): what ``volmap export`` says a re-check will show is
what a re-check shows.

A small plan (tests/test_run.py's, 3 planes × 8 points, the demo's 3 reflector offsets, 4
stations: 288 readings) is run on the
simulated machine and mapped; its LinuxCNC tables (trivkins) are loaded into the simulator's
controller (drivers/sim/compensation.py reads them by LinuxCNC's rules), the same machine is
run again with a fresh tracker seed and mapped again. The re-check map is zero at its own
reference and has its own measurement frame removed, so its reference-based figure differs
from "left by the tables" by a rigid motion (the tables' constant at the reference among it);
its datum-free figure (summary.json ``datum.datum_free_*``: the least-squares rigid motion over
the measured region removed) is what the export states "as a re-check map shows it".

Truth: the re-check map, an independent measurement of the machine with the tables loaded.
Limit: the re-check verdict (reports/recheck.py, review 3 finding 13): |predicted −
re-checked| ≤ k u_c for the RMS and the max, u_c² = u(predicted)² + u(re-checked)², the two
maps' independent 1σ (the prediction's from the first map's covariance, the re-check's from
its own summary.json: its noise, not the first map's), k = 3.48 (Šidák over the two figures:
a correct prediction is called "differs" with probability ≤ 0.1 %). Its rate is held by
Monte Carlo in tests/test_recheck_rate.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import pytest

from app.cli import main
from drivers.sim.compensation import load_compensation
from drivers.sim.world import World
from reports.recheck import limit, recheck_verdict
from tests.test_run import MACHINE, STATIONS, TIME_SCALE, plan_text

RECHECK = re.compile(r"as a re-check map shows it \(best-fit rigid motion removed\): RMS "
                     r"([\d.]+) \+- ([\d.]+) um, max ([\d.]+) \+- ([\d.]+) um \(U = 2u\)")


#: 3 planes (Z to degree 2) of 8 points (3 positions per axis), the demo's three
#: non-collinear reflector offsets (every component determined, so the export writes): 72
#: points, 4 stations at 4 heights: 288 readings.
PLAN = plan_text(planes=3, points=8, stations=STATIONS[:4]).replace(
    '[[offsets]]\nname = "T1"\nt = [0.0, 0.0, -100.0]\n',
    '[[offsets]]\nname = "T1"\nt = [0.0, 0.0, -100.0]\n\n'
    '[[offsets]]\nname = "T2"\nt = [100.0, 0.0, -100.0]\n\n'
    '[[offsets]]\nname = "T3"\nt = [0.0, 100.0, -100.0]\n')
assert PLAN.count("[[offsets]]") == 3


def volmap(*args) -> str:
    """``volmap ARGS`` in-process, its standard output (and standard error) held back;
    raises on an exit status other than 0, with what it said on standard error."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main([str(a) for a in args])
        except SystemExit as exc:
            if exc.code not in (0, None):
                raise AssertionError(f"volmap {args[0]}: exit {exc.code}: "
                                     f"{err.getvalue()}") from None
    return out.getvalue()


def recheck(*args) -> tuple[int, str]:
    """``volmap recheck ARGS`` in-process: (exit status, standard output and error)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            main(["recheck", *(str(a) for a in args)])
        except SystemExit as exc:
            return int(exc.code or 0), out.getvalue()
    return 0, out.getvalue()


def run(folder: Path, seed: int, compensation: Path | None = None) -> Path:
    """:data:`PLAN` run on the simulated machine (its default errors) with the tables of
    ``compensation`` loaded, if any, and mapped at degree 2; the session."""
    folder.mkdir(parents=True)
    (folder / "machine.toml").write_text(MACHINE, encoding="utf-8")
    (folder / "plan.toml").write_text(PLAN, encoding="utf-8")
    session = folder / "s.h5"
    with World(seed=seed, time_scale=TIME_SCALE) as world:
        if compensation is not None:
            world.machine.compensation = load_compensation(compensation)
        a = world.addresses
        volmap("run", folder / "plan.toml", "--machine", a.machine_url, "--tracker",
               a.tracker_url, "--session", session, "--yes", "--compensation",
               "off" if compensation is None else "on")
    volmap("map", session, "--degree", "2")
    return session


@pytest.fixture(scope="module")
def loop(tmp_path_factory) -> tuple[Path, Path, str, Path]:
    """The loop both tests start from, made once (each test read it only): the first run
    (seed 3) and its map, its default LinuxCNC export (the folder, and what the export said),
    and the re-check: the same machine run again with those tables loaded (seed 4), mapped."""
    root = tmp_path_factory.mktemp("loop")
    first = run(root / "first", 3)
    out = volmap("export", first, "--format", "linuxcnc", "-o", root / "lc")
    again = run(root / "again", 4, root / "lc" / "ini-snippet.ini")
    return first, root / "lc", out, again


def test_recheck_shows_what_the_export_predicts(loop, tmp_path: Path) -> None:
    first, lc, out, again = loop
    stated = RECHECK.search(out)
    assert stated, out
    rms, u_rms, peak, u_peak = (float(v) * 1e-3 for v in stated.groups())
    u_rms, u_peak = u_rms / 2, u_peak / 2  # printed as U = 2u
    raw = re.search(r"left by the tables: RMS ([\d.]+) um, max ([\d.]+) um", out)
    assert raw, out
    summary = json.loads((again.parent / "s.map" / "summary.json").read_text())
    model = json.loads((first.parent / "s.map" / "model.json").read_text())
    assert summary["machine_state"]["compensation"] == "on"
    for m in (summary, json.loads((first.parent / "s.map" / "summary.json").read_text())):
        # seeds whose maps pass the 5 % fit test, so each u is its covariance's and the
        # limit is tight enough to tell the datums apart (seed 1's map is rejected, p = 1.5 %,
        # and its u carries the lack of fit: 0.47 µm RMS instead of 0.06)
        assert m["fit"]["residuals_explained"], m["fit"]
    # like with like: the re-check's figure over the region the tables were fitted over,
    # at the tool offset they were made for
    assert summary["measured_range_mm"] == model["measured_range_mm"]
    assert summary["datum"]["tool_offset_mm"] == [0.0, 0.0, 0.0]
    region = ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in
                       summary["measured_range_mm"].items())
    assert f"over {region} mm (tool offset 0, 0, 0 mm)" in out
    z = summary["datum"]
    # the export states how a re-check is judged: with the re-check's own u (finding 13)
    rule = re.search(r"volmap export: re-check: .* within ([\d.]+) sqrt\(u\^2 \+ u_re\^2\) .* "
                     r"that map's own 1-sigma .* at least \+- ([\d.]+) um \(RMS\) and \+- "
                     r"([\d.]+) um \(max\); false-alarm rate 0.1 %", out)
    assert rule and float(rule.group(1)) == round(limit(), 2), out
    assert float(rule.group(3)) == pytest.approx(limit() * u_peak * 1e3, abs=0.011)
    verdict = recheck_verdict({"rms": rms, "u_rms": u_rms, "max": peak, "u_max": u_peak}, z)
    assert verdict["verdict"] == "agrees", verdict["text"]
    for key in ("rms", "max"):  # the band is the re-check's own u widened, not the first's
        assert verdict[key]["u_found"] == z[f"datum_free_u_{key}_mm"]
    # the same verdict by volmap recheck, from the numbers the export printed
    printed = [f"{a},{b}" for a, b in zip(stated.groups()[::2], stated.groups()[1::2],
                                           strict=True)]
    for given in ((), ("--rms", printed[0], "--max", printed[1])):
        code, said = recheck(again, "--export", lc, *given)
        assert code == 0 and said.splitlines()[0] == f"volmap recheck: {verdict['text']}", said
        assert (f"summary.json's datum (the re-check's measured region {region} mm at tool "
                "offset 0, 0, 0 mm, as the export's)") in said
    # a bare model.json: the datum-free figures computed as volmap map does, the same z
    code, said = recheck(again.parent / "s.map" / "model.json", "--export", lc, "--json")
    assert code == 0 and all(json.loads(said)[k]["z"] == pytest.approx(
        verdict[k]["z"], abs=1e-6) for k in ("rms", "max")), said
    far = f"{float(stated.group(1)) + 3:.2f},{stated.group(2)}"  # 3 µm off the RMS
    readme = (lc / "README.txt").read_text()
    was = f"removed): RMS {printed[0].replace(',', ' +- ')}"
    assert readme.count(was) == 1, readme  # an export that predicted 3 µm more
    (tmp_path / "far").mkdir()
    (tmp_path / "far" / "README.txt").write_text(readme.replace(was, was.replace(
        printed[0].replace(",", " +- "), far.replace(",", " +- "))))
    code, said = recheck(again, "--export", tmp_path / "far")
    assert code == 1 and said.startswith("volmap recheck: re-check differs"), said
    for args, why in (((first,), "compensation off"),
                      ((again, "--rms", "5.39"), "--rms 5.39: expected"),
                      ((again, "--max", "17,0"), "--max 17,0: U must"),
                      ((again, "--max", "17,x"), "--max 17,x: U: "),
                      ((again, "--rms", far), f"--rms {far}: not the prediction of --export"),
                      ((again, "--export", tmp_path), "cannot read the export's README.txt")):
        code, said = recheck(*args, *(() if "--export" in args else ("--export", lc)))
        assert code == 2 and why in said and len(said.splitlines()) == 1, (args, said)
    # the raw figure is not in the re-check's datum: it lies off the re-check by more than
    # the limit (what finding 25 saw: 6.77 left, 11.95 in the verdict, 5.67 datum-free)
    raw_rms = float(raw.group(1)) * 1e-3
    assert abs(raw_rms - z["datum_free_rms_mm"]) > verdict["rms"]["band"]


def test_recheck_judges_the_exports_volume_and_tool_offset(loop, tmp_path: Path) -> None:
    """Review 5: the prediction is over the export's fit volume at its tool offset
    (README.txt), the re-check map's summary.json datum over its measured region at its
    ``volmap map --tool-offset``: a mismatch is recomputed over the export's volume at its
    offset, or refused when the re-check does not measure that volume."""
    first, lc, _, again = loop
    code, said = recheck(again, "--export", lc, "--json")
    assert code == 0, said
    at_zero = json.loads(said)
    assert "summary.json's datum (" in at_zero["where"], at_zero
    # the same re-check mapped at another tool offset: its summary.json datum is of that
    # offset (RMS 5.25 against 5.42 µm at 0), the export's prediction of 0, 0, 0
    (tmp_path / "moved").mkdir()
    moved = tmp_path / "moved" / "s.h5"
    moved.write_bytes(again.read_bytes())
    volmap("map", moved, "--degree", "2", "--tool-offset", "0,0,-100", "--force")
    datum = json.loads((moved.parent / "s.map" / "summary.json").read_text())["datum"]
    assert datum["tool_offset_mm"] == [0.0, 0.0, -100.0]
    assert abs(datum["datum_free_rms_mm"] - at_zero["rms"]["found"]) > 1e-4  # premise
    code, said = recheck(moved, "--export", lc, "--json")
    v = json.loads(said)
    assert code == 0 and all(v[f][k] == pytest.approx(at_zero[f][k], abs=1e-6) for f in (
        "rms", "max") for k in ("z", "found", "u_found")), said
    assert ("recomputed from the re-check's model over the export's fit volume X 150..1350, "
            "Y 120..1080, Z -850..-150 mm at its tool offset 0, 0, 0 mm; summary.json's datum "
            "is at tool offset 0, 0, -100 mm") in v["where"], v["where"]
    # tables fitted over part of the measured region, loaded and re-checked: judged over
    # that part (over the whole region its figures are not the prediction's)
    sub = tmp_path / "sub"
    out = volmap("export", first, "--format", "linuxcnc", "-o", sub, "--volume",
                 "X=450..1050,Y=120..1080,Z=-850..-150")
    stated = RECHECK.search(out)
    assert stated and "tables over X 450..1050, Y 120..1080, Z -850..-150 mm" in out, out
    part = run(tmp_path / "part", 5, sub / "ini-snippet.ini")
    code, said = recheck(part, "--export", sub, "--json")
    v = json.loads(said)
    assert code == 0 and "over the export's fit volume X 450..1050," in v["where"], said
    whole = json.loads((part.parent / "s.map" / "summary.json").read_text())["datum"]
    predicted = {k: v[f][("u_" if k.startswith("u_") else "") + "predicted"]
                 for f in ("rms", "max") for k in (f, f"u_{f}")}
    assert recheck_verdict(predicted, whole)["verdict"] == "differs"  # premise: not the whole
    # an export over more than the re-check measured: refused, naming both
    volmap("export", first, "--format", "linuxcnc", "-o", tmp_path / "wide",
           "--extrapolation", "model")
    code, said = recheck(again, "--export", tmp_path / "wide")
    assert code == 2 and len(said.splitlines()) == 1 and (
        "fit volume X 0..1500, Y 0..1200, Z -1000..0 mm is not inside the re-check's "
        "measured region X 150..1350, Y 120..1080, Z -850..-150 mm") in said, said
