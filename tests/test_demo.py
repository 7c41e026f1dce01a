"""``volmap demo``: the whole chain on the built-in simulators, as the README's first command.

The full demo (3 planes × 12 points × 3 offsets at 5 stations) takes a few seconds: the
simulators' clock runs DEMO_TIME_SCALE times real time, the machine moving at its real feed. It is
not skipped or marked slow on purpose: it is the one test of the chain exactly as a user starts
it (``volmap demo`` through app.cli.main; the run is shared with the other tests that need a
demo, tests/conftest.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from app.cli.demo import DEMO_TIME_SCALE
from app.session import read_session
from procedures.plan import load_plan
from procedures.predict import estimate_duration


def volmap(*args: str) -> int:
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    code = info.value.code
    return 0 if code is None else int(code)


def test_demo_runs_the_whole_chain(demo_run) -> None:
    demo = demo_run(1)  # `volmap demo --seed 1`: the default seed
    out, err = demo.out, demo.stderr
    assert demo.code == 0, err
    summary = json.loads((out / "demo.json").read_text(encoding="utf-8"))
    printed = "".join(err.split())  # the console wraps long paths
    for name, path in summary["files"].items():
        assert Path(path).exists(), name
        assert "".join(str(path).split()) in printed  # printed, with where each file is
    assert {"machine", "plan", "session", "journal", "solve"} <= set(summary["files"])
    assert (Path(summary["files"]["solve"]) / "points.csv").exists()

    run, found = summary["run"], summary["found"]
    assert run["status"] == "finished" and run["skipped"] == 0
    assert run["readings"] == 3 * 12 * 3 * 5
    assert found["stations"] == 5 and found["points"] == 3 * 12 * 3
    assert found["segments"] >= 5 * 3  # a home per reflector offset at every station
    # σ0² ~ χ²_r / r with r = 540 − (3·108 + 3·5 + 15 − 6) = 192 redundant readings:
    # two-sided α = 0.001: 0.835 … 1.171 (the 95 % global test itself fails for 5 % of seeds)
    solved = json.loads((Path(summary["files"]["solve"]) / "summary.json").read_text())
    assert solved["redundancy"] == 192
    assert 0.835 < found["sigma0"] < 1.171
    # found − true, whitened with the points' full weight W (app/errormap/information.py; the
    # points are correlated through the common stations and dead paths): when the reported
    # covariance is right, χ² = eᵀ W e ~ χ²(3n − 6), the 6 being the datum (W's null space, the
    # rigid motions). 108 points: dof 318, two-sided α = 0.001: 241.5 … 407.6 (a u
    # underestimated 2× makes χ² 4× larger; the old normalized RMS < 2 accepted it).
    # W at the a-priori σ (not divided by σ0² when the global test rejects). Demo seeds
    # 1–5 measured: 297.2, 335.3, 299.5, 338.6, 341.1.
    assert found["found_vs_true_dof"] == 3 * 108 - 6
    assert 241.5 < found["found_vs_true_chi2"] < 407.6
    assert found["found_vs_true_rms_mm"] < 0.25 * found["true_max_error_mm"]

    # the simulated clock runs fast, the physics does not change: the machine moved for exactly
    # the plan's path over its feed (Σ L / feed, procedures/predict.py) of simulated time
    plan = load_plan(summary["files"]["plan"])
    assert run["time_scale"] == DEMO_TIME_SCALE > 1
    assert run["moving_s"] == pytest.approx(estimate_duration(plan, 5).move_s, abs=0.002)

    session = read_session(summary["files"]["session"])
    assert len(session.observations) == run["readings"]
    assert len(set(session.observations["key"])) == run["readings"]
    assert session.metadata["operator"] == "volmap demo"


def test_demo_refuses_a_non_empty_out(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    assert volmap("demo", "--out", out) == 2
    _, err = capsys.readouterr()
    assert len(err.splitlines()) == 1 and err.startswith("volmap: error:")
    assert "--force" in err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "mine\n"


def test_demo_summary_says_the_verdict_and_where_the_report_is(demo_run) -> None:
    """The verdict (the demo machine's 15 µm volumetric tolerance), the χ² test, the report to
    open, and no line of the summary (the file list aside) longer than an 80-column terminal."""
    demo = demo_run(1)
    summary = json.loads((demo.out / "demo.json").read_text(encoding="utf-8"))
    err = demo.stderr
    verdict = summary["found"]["verdict"]
    assert verdict["verdict"] in ("pass", "fail", "undecided")
    assert f"verdict: {verdict['verdict'].upper()}" in err
    assert "global chi2 test at 5 %: passed" in err or "chi2 test: REJECTED" in err
    assert "largest point deviation, adjusted - nominal (one axis)" in err
    assert "vector length" in err
    lines = err[err.index("volmap demo finished"):].splitlines()
    assert lines[-1] == f"open {summary['files']['report']} in a browser for the full report"
    paths = {str(p) for p in summary["files"].values()}
    assert all(len(line) < 80 for line in lines if not any(p in line for p in paths))


def test_demo_and_report_say_which_volumetric_maximum_is_which(demo_run) -> None:
    """Two maxima of the volumetric error sit side by side (31 µm and the verdict's 26 µm on
    the demo): the first at the measured reflector positions (offsets with lever arms up to
    141 mm), the second in the measured region at tool offset 0. The summary and the report's
    volumetric table label them with the same words, beside the same numbers."""
    import html
    import math
    import re

    demo = demo_run(1)
    err = demo.stderr
    summary = json.loads((demo.out / "map" / "summary.json").read_text(encoding="utf-8"))
    vol = summary["volumetric_mm"]
    plan = load_plan(demo.out / "plan.toml")
    longest = max(math.hypot(*o.t) for o in plan.offsets)
    assert round(longest) == 141  # (100, 0, -100) and (0, 100, -100) mm
    measured = f"at the measured reflector positions (offsets up to {longest:.0f} mm)"
    grid = "in the measured region at tool offset 0 (the verdict's)"
    assert f"    {vol['measured_max'] * 1e3:.2f} µm {measured}\n" in err, err
    assert f"    {vol['grid_max_measured_region'] * 1e3:.2f} µm {grid}\n" in err, err
    verdict = json.loads((demo.out / "demo.json").read_text(encoding="utf-8"))["found"][
        "verdict"]
    check = next(c for c in verdict["checks"] if c["name"] == "volumetric max")
    assert f"{check['value']:.2f}" == f"{vol['grid_max_measured_region'] * 1e3:.2f}"
    assert err.count("at the measured reflector positions") == 1  # said once, not repeated
    page = (demo.out / "report.html").read_text(encoding="utf-8")
    section = page[page.index('id="volumetric"'):]
    rows = {html.unescape(k): v for k, v in re.findall(
        r"<tr><td[^>]*>(.*?)</td><td[^>]*>(.*?)</td>", section[:section.index("</table>")])}
    assert rows[f"max {measured}"] == f"{vol['measured_max'] * 1e3:.2f}", rows
    assert rows[f"max {grid}"] == f"{vol['grid_max_measured_region'] * 1e3:.2f}", rows


def test_demo_found_vs_true_chi2_is_at_the_a_priori_sigma(demo_run) -> None:
    """The found − true χ² whitens with W at the plan's instrument σ, not with the covariance
    scaled by σ0² when the global test rejects: scaled, χ² was χ²_p / σ0² for the seeds whose
    σ0 passed the 95 % upper limit (demo seeds 16, 31: 234.4, 232.1, below the 0.1 % limit),
    and over seeds 1–32 its variance was 2.31× that of χ²(318) (p = 1e-4). Unscaled it is
    χ²_p itself, independent of the residuals (seeds 1–400 of the demo's noise: mean 319.4,
    variance ratio 0.93, none outside 241.5 … 407.6; docs/testing.md)."""
    import dataclasses

    from app.adjustment import SolveOptions, adjust
    from app.cli.demo import _compare
    from app.session import session_to_table
    from drivers.sim.machine_model import ErrorModel

    demo = demo_run(1)
    plan = load_plan(demo.out / "plan.toml")
    net = session_to_table(demo.out / "session.h5").to_network(relative=True)
    result = adjust(net, SolveOptions(sigma_offset=plan.measure.sigma_offset_mm,
                                      sigma_ppm=plan.measure.sigma_ppm))
    stations = [s.position for s in plan.stations]
    summary = json.loads((demo.out / "demo.json").read_text(encoding="utf-8"))
    # the truth includes the world's scale expansion at its mean temperature (finding 2)
    k = summary["found"]["machine_temperature"]["true_expansion_ppm"] * 1e-6
    a_priori = _compare(result, ErrorModel.default(), plan, stations, k)
    assert a_priori["found_vs_true_chi2"] == pytest.approx(
        summary["found"]["found_vs_true_chi2"], rel=1e-9)
    # as if the global test had rejected with σ0² = 1.3: W / 1.3, the χ² the same
    scaled = _compare(dataclasses.replace(result, covariance_scale=1.3), ErrorModel.default(),
                      plan, stations, k)
    assert scaled["found_vs_true_chi2"] == pytest.approx(a_priori["found_vs_true_chi2"],
                                                         rel=1e-12)


def test_the_demo_verdict_judges_the_corners_of_the_measured_region(demo_run) -> None:
    """Finding 1: the demo machine's largest volumetric error at tool offset 0 lies at a
    corner of the measured region (X 150..1350, Y 120..1080 are off the 100 mm pitch). The
    verdict's max is the model's own prediction there, no smaller than a dense evaluation, and
    a 27 µm tolerance (between the old node-only 25.57 µm and the corner's 29.08 µm) no longer
    passes."""
    import numpy as np

    from reports.data import load_map, measured_region, model_pitch, verdict

    demo = demo_run(1)
    src = load_map(demo.out / "session.h5")
    region = measured_region(src.model, src.data)
    assert region == {"X": (150.0, 1350.0), "Y": (120.0, 1080.0), "Z": (-900.0, -100.0)}
    corners = np.array(np.meshgrid(*region.values(), indexing="ij")).reshape(3, -1).T
    axes = [np.linspace(lo, hi, 49) for lo, hi in region.values()]
    dense = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    top = np.linalg.norm(src.model.error(np.vstack([corners, dense])), axis=1).max() * 1e3
    v = verdict(src.model, src.summary, {"volumetric_max_um": 27.0}, model_pitch(src.data),
                region)
    check = v["checks"][0]
    assert check["value"] >= top - 1e-6
    assert check["value"] == pytest.approx(
        np.linalg.norm(src.model.error(np.array([v["volumetric"]["at_mm"]])))
        * 1e3)
    assert v["verdict"] != "pass" and check["value"] - check["U"] > 27.0  # proven FAIL
    summary = json.loads((demo.out / "map" / "summary.json").read_text(encoding="utf-8"))
    assert summary["volumetric_mm"]["grid_max_measured_region"] * 1e3 == pytest.approx(
        check["value"], abs=1e-9)


def test_one_volumetric_figure_in_every_output(demo_run) -> None:
    """Finding 8: "max / RMS volumetric error at tool offset 0 in the measured region" is one
    number everywhere: the verdict (report and demo summary), map/summary.json, and the
    LinuxCNC and SINUMERIK headers (which said 29.08 and RMS 9.88 vs 9.45 before)."""
    import re

    from reports.data import load_map, measured_region, model_pitch, verdict

    demo = demo_run(1)
    src = load_map(demo.out / "session.h5")
    v = verdict(src.model, src.summary, {"volumetric_max_um": 15.0, "volumetric_rms_um": 15.0},
                model_pitch(src.data), measured_region(src.model, src.data))["volumetric"]
    mx, rms = f"{v['max_um']:.2f}", f"{v['rms_um']:.2f}"
    assert f"volumetric max: {mx} ±" in demo.stderr
    summary = json.loads((demo.out / "map" / "summary.json").read_text(encoding="utf-8"))
    assert f"{summary['volumetric_mm']['grid_max_measured_region'] * 1e3:.2f}" == mx
    assert f"{summary['volumetric_mm']['grid_rms_measured_region'] * 1e3:.2f}" == rms
    headers = []
    for path in sorted((demo.out / "compensation").rglob("*")):
        if path.is_file() and path.parent.name in ("linuxcnc", "sinumerik"):
            headers += re.findall(r"volumetric error[^\n]*?RMS ([0-9.]+) um, max ([0-9.]+) um",
                                  path.read_text(encoding="utf-8", errors="replace"))
    assert len(headers) >= 2 and set(headers) == {(rms, mx)}, headers
    # and what the exported tables leave, as their own headers say (finding 7)
    left = {m.group(1): (m.group(2), m.group(3)) for m in re.finditer(
        r"    (LinuxCNC \(trivkins\)|SINUMERIK): RMS ([0-9.]+) µm, max ([0-9.]+) µm", demo.stderr)}
    lin = (demo.out / "compensation" / "linuxcnc")
    said = re.findall(r"left by the tables: RMS ([0-9.]+) um, max ([0-9.]+) um",
                      "".join(p.read_text(encoding="utf-8") for p in lin.iterdir()))
    assert said and set(said) == {left["LinuxCNC (trivkins)"]}, (said, left)
    # and what a re-check map would show of them, as the INI says (review 2, finding 25)
    again = re.findall(r"as a re-check map shows it \(best-fit rigid motion removed\): RMS "
                       r"([0-9.]+) \+- ([0-9.]+) um, max ([0-9.]+) \+- ([0-9.]+) um",
                       (lin / "ini-snippet.ini").read_text(encoding="utf-8"))
    printed = re.findall(r"\n +as a re-check shows it: RMS ([0-9.]+) ± ([0-9.]+), max "
                         r"([0-9.]+) ± ([0-9.]+) µm \(U\)", demo.stderr)
    assert len(printed) == 2 and again and printed[0] == again[0], (printed, again)
    page = (demo.out / "report.html").read_text(encoding="utf-8")
    assert f">{mx}<" in page


def test_found_minus_true_is_judged_by_a_full_weight_chi2(demo_run) -> None:
    """Finding 10: found − true is decided, not only printed: T = dᵀ W d with the points'
    full weight (rigid motion in W's null space) on 3n − 6 dof, "DIFFERS" when
    P(χ² > T) < 0.1 % (the false-alarm rate, printed)."""
    from scipy.special import chdtrc

    demo = demo_run(1)
    found = json.loads((demo.out / "demo.json").read_text(encoding="utf-8"))["found"]
    assert found["found_vs_true_dof"] == 3 * found["points"] - 6
    p = float(chdtrc(found["found_vs_true_dof"], found["found_vs_true_chi2"]))
    assert found["found_vs_true_p"] == pytest.approx(p)
    assert found["found_vs_true_differs"] == (p < 0.001)
    word = "DIFFERS beyond the noise" if p < 0.001 else "within the noise"
    assert (f"    chi2 {found['found_vs_true_chi2']:.1f} / {found['found_vs_true_dof']} "
            f"(full weight), p = {p:.2g}: {word}\n") in demo.stderr
    assert "    (false-alarm rate 0.1%)\n" in demo.stderr
    # squareness with its u (finding 21)
    su = found["squareness_u_urad"]
    assert all(0 < su[k] < 5 for k in ("EC0Y", "EB0Z", "EA0Z"))
    assert f"EC0Y {found['squareness_urad']['EC0Y']:.1f} ± {su['EC0Y']:.2f}" in demo.stderr
    # like with like (finding 19): both datum-free, the largest deviations agree within 5 u
    assert abs(found["found_rigid_free_max_mm"] - found["true_rigid_free_max_mm"]) < \
        5 * found["u_max_mm"]
    assert "both with their rigid motion removed (datum-free)" in demo.stderr


def test_demo_says_which_degree_it_maps_at(demo_run) -> None:
    """The demo maps at degree 3 (the simulator's errors are cubic); volmap map and the plan
    check's prediction use degree 4: the summary says both (review item 25)."""
    from procedures.predict import MAP_DEGREE, check_plan

    run = demo_run(1)
    found = json.loads((run.out / "demo.json").read_text())["found"]
    stored = json.loads(read_session(run.out / "session.h5").results["map"]
                         .attrs["summary_json"])
    assert found["map_degree"] == stored["degree"] == 3
    assert "Legendre degree 3" in run.stderr
    assert f"prediction use degree {MAP_DEGREE})" in run.stderr
    assert check_plan(load_plan(run.out / "plan.toml")).to_dict()["predicted_map"]["degree"] \
        == MAP_DEGREE == 4


def test_the_docs_state_the_numbers_the_demo_gives(demo_run) -> None:
    """Finding 10: the demo's numbers quoted in docs/errormap.md (the map's claims: B / u,
    rigid part / B, modelled error / B) and docs/operator-guide.md (flagged readings) are the
    ones the current demo (seed 1) writes."""
    demo = demo_run(1).out
    docs = Path(__file__).resolve().parents[1] / "docs"
    c = json.loads((demo / "map" / "summary.json").read_text(encoding="utf-8"))["claims"]
    b = c["bound_mm"]
    quoted = (f"the demo, seed 1:\n  {b / c['model_u_max_mm']:.0f}, {c['rigid_max_mm'] / b:.2f}, "
              f"{c['model_max_mm'] / b:.2f} — its map/summary.json `claims`: bound "
              f"{b * 1e3:.2f} µm, model u {c['model_u_max_mm'] * 1e3:.3f} µm, rigid part\n  "
              f"{c['rigid_max_mm'] * 1e3:.2f} µm, modelled error {c['model_max_mm'] * 1e3:.2f} µm")
    assert quoted in (docs / "errormap.md").read_text(encoding="utf-8"), quoted
    flagged = json.loads((demo / "solve" / "summary.json").read_text(encoding="utf-8"))[
        "flagged_observations"]
    guide = " ".join((docs / "operator-guide.md").read_text(encoding="utf-8").split())
    assert f"the default demo (seed 1) flags {flagged} readings of one point" in guide


def test_demo_states_the_assumed_sign_and_every_folder_has_its_readme(demo_run, tmp_path,
                                                                      capsys) -> None:
    """Review 2, finding 8: the demo's SINUMERIK residual says that its CEC sign is assumed,
    with what the opposite sign would leave — the figure ``volmap export`` prints for the same
    session; every compensation folder holds its README.txt, the thermal basis and the
    compensation state the session records (finding 3: the demo's headers state it too)."""
    import re

    from tests.test_compensation_table import export

    demo = demo_run(1)
    said = re.search(r"\(with the CEC tables' opposite sign they would leave RMS ([0-9.]+), "
                     r"max ([0-9.]+) µm\)", " ".join(demo.stderr.split()))
    assert said and "sign assumed (docs/export-sinumerik.md): confirm with the one-node " \
                    "test" in " ".join(demo.stderr.split()), demo.stderr
    code, _out, err = export(demo.out / "session.h5", tmp_path / "s", "sinumerik",
                             capsys=capsys)
    assert code == 0, err
    assert (f"these tables would leave RMS {said.group(1)} µm, max {said.group(2)} µm"
            in err), err
    # docs/export-tables.md quotes the demo's figures for the three formats
    docs = (Path(__file__).resolve().parents[1] / "docs" / "export-tables.md").read_text(
        encoding="utf-8")
    console = " ".join(demo.stderr.split())
    for fmt, row in (("sinumerik", "SINUMERIK (CEC negated)"),
                     ("heidenhain", "HEIDENHAIN (all negated)"), ("fanuc", "FANUC (all negated)"),
                     ("isg", "ISG (all negated)")):
        code, _out, err = export(demo.out / "session.h5", tmp_path / fmt, fmt, capsys=capsys)
        assert code == 0, err
        opp_rms, opp_max, rms, peak = re.search(
            r"would leave RMS ([0-9.]+) µm, max ([0-9.]+) µm \(instead of RMS ([0-9.]+) µm, "
            r"max ([0-9.]+) µm\)", err).groups()
        assert f"| {row} | {rms} / {peak} µm | {opp_rms} / {opp_max} µm |" in docs, (fmt, err)
        if fmt != "fanuc":  # review 3, #12: the demo names every format it writes whose sign
            # is assumed, with the figure volmap export prints for it
            doc = "grid-isg" if fmt == "isg" else fmt
            which = "the CEC tables' " if fmt == "sinumerik" else "the "
            assert (f"{fmt.upper()} (compensation/{fmt}): sign assumed (docs/export-{doc}.md): "
                    f"confirm with the one-node test (with {which}opposite sign they would leave"
                    f" RMS {opp_rms}, max {opp_max} µm)") in console, (fmt, console)
    import hashlib

    map_sha = hashlib.sha256((demo.out / "map" / "model.json").read_bytes()).hexdigest()
    for folder in sorted((demo.out / "compensation").iterdir()):
        readme = (folder / "README.txt").read_text(encoding="utf-8")
        assert f"--format {folder.name}, machine volmap demo CMM (simulated)" in readme
        assert "\nTHERMAL BASIS: tables of the machine at " in readme
        assert "COMPENSATION STATE: the map was measured with the controller's compensation " \
               "off (recorded)" in readme
        assert "One-node test" in readme
        # review 3, finding 16: the SHA-256 of the session's map is sha256sum of the map
        # folder's model.json (the two are one text, byte for byte)
        assert f"its model.json SHA-256 {map_sha}" in readme, readme
    header = (demo.out / "compensation" / "sinumerik" / "AX_EEC.INI").read_text()
    (basis,) = re.findall(r"^; (THERMAL BASIS: .*)$", header, re.M)  # the header states it too
    assert f"\n{basis}\n" in (demo.out / "compensation" / "sinumerik" / "README.txt").read_text()
    assert "backlash stated 0 for every joint" in (
        demo.out / "compensation" / "linuxcnc" / "ini-snippet.ini").read_text()


def test_demo_states_u_of_the_machine_temperature_with_one_rounding(demo_run) -> None:
    """Review 3, finding 18: the machine temperature row printed the drift term alone after
    the formula of u(T) (``...: 0.007 K``, read as u(T)); it now names both, and u(T) has one
    rounding (2 significant digits) in the row, the report's conditions and every README."""
    import html
    import math

    demo = demo_run(1)
    summary = json.loads((demo.out / "map" / "summary.json").read_text(encoding="utf-8"))
    src, u = summary["thermal"]["temperature_source"], summary["thermal"]["temperature_u_c"]["X"]
    assert u == pytest.approx(math.hypot(src["reading_u_c"], src["span_k"] / math.sqrt(12)),
                              rel=1e-12)  # GUM 4.3.7, the sensor's u and the drift
    (row,) = [r["what"] for r in summary["uncertainty_contents"]["included"]
              if "u_reading" in r["what"]]
    assert f"(GUM 4.3.7): drift term {src['drift_u_k']:.3f} K; u(T) {u:.2g} K" in row, row
    report = html.unescape((demo.out / "report.html").read_text(encoding="utf-8"))
    assert f"°C (u {u:.2g} K)" in report
    for folder in (demo.out / "compensation").iterdir():
        assert f"C +- {u:.2g} K with expansion" in (folder / "README.txt").read_text()
