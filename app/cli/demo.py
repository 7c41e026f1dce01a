"""``volmap demo``: the whole chain on the built-in simulators, unattended.

Writes a machine file and a seed-000 plan (3 planes × 12 points, 5 stations at different
heights, three reflector offsets), starts the simulated machine and tracker in a forked child
process on free loopback ports, runs the guided calibration as ``volmap run --yes`` would,
solves the network and compares what it found with the simulator's truth.
"""

from __future__ import annotations

import datetime
import json
import re
import shutil
import textwrap
import time
from pathlib import Path

import click
import numpy as np

from app.cli.options import integer
from app.errors import VolmapError

MACHINE_TOML = """\
# The simulated bridge CMM of `volmap sim` (drivers/sim/machine_model.py, DEFAULT_TRAVEL)
[machine]
name = "volmap demo CMM (simulated)"
kind = "cmm"
serial = "SIM-DEMO"

[axes.X]
min = 0.0
max = 1500.0
pitch = 100.0

[axes.Y]
min = 0.0
max = 1200.0
pitch = 100.0

[axes.Z]
min = -1000.0
max = 0.0
pitch = 50.0

[kinematics]
tool_chain = ["Y", "X", "Z"]
work_chain = []
reference = { X = 0.0, Y = 0.0, Z = 0.0 }

[controller]
kind = "modbus"
host = "127.0.0.1"
port = 5020        # the demo's simulator listens on a free port; volmap run gets the URL
device_id = 1
base = 0
word_order = "big"
feed = 250.0       # mm/s, a bridge CMM's positioning speed (the demo's clock runs fast instead)
timeout = 1.0

[tolerances]
volumetric_max_um = 15.0

[compensation.linuxcnc]
# LinuxCNC ignores [JOINT_n] BACKLASH while a COMP_FILE is loaded: the tables carry it
# (docs/export-linuxcnc.md). The simulated machine has no backlash.
backlash = 0.0
"""

DEMO_THERMAL = """
[thermal]
# the simulated machine's steel scales (drivers/sim/thermal.py: the world expands them with
# this coefficient at the temperature it simulates); u: the spread of steels' coefficients
expansion_ppm_per_k = 11.5
expansion_u_ppm_per_k = 1.0
"""
"""The demo machine file's expansion coefficient: the simulated world's own (DEMO_EXPANSION)."""

DEMO_EXPANSION_PPM_PER_K = 11.5
"""α of the demo world's scales, ppm/K (the machine file's [thermal] states it)."""

DEMO_TRACKER = """
# The simulated tracker's length scale (drivers/sim/tracker_sim.py): its distances carry no
# common scale error, only the per-reading 0.1 µm + 0.15 ppm; 0.15 ppm is stated as the scale's
# standard uncertainty (the size of its specification's length-proportional part, 1σ), so the
# verdict's U has a tracker scale term as a certificate's would be.
# SIMULATED certificate: no laboratory calibrated this tracker; the demo states one so that its
# verdict shows what a traceable one decides (a real plan gives the real certificate).
[tracker]
certificate = "SIMULATED-0001 (simulated tracker, no real certificate)"
calibrated_by = "volmap simulator (simulated, not a calibration laboratory)"
calibrated = {calibrated}
calibration_due = {due}
scale_u_ppm = 0.15
"""
"""What the demo plan states of the tracker's calibration (review 2, finding 1; review 3,
finding 8): a simulated certificate, dated 30 days before the demo's day and due 335 days after
it, so that the run always lies in its period."""


def demo_tracker(today: datetime.date) -> str:
    """:data:`DEMO_TRACKER` with its dates for a demo run on ``today``."""
    return DEMO_TRACKER.format(calibrated=(today - datetime.timedelta(days=30)).isoformat(),
                               due=(today + datetime.timedelta(days=335)).isoformat())

#: Simulated seconds per host second in the demo (drivers/sim/clock.py): the machine moves at
#: its real feed over its real path, 10000 times faster than the wall clock.
DEMO_TIME_SCALE = 10000.0

# A demo plan measures quickly: short samples, no settling (the simulated machine does not
# vibrate). Its instrument sigma is the starter plan's, 0.0001 mm + 0.15 ppm: a LaserTRACER-
# class tracker's 1σ, and the simulated tracker's (drivers/sim/tracker_sim.py). The tracker
# also has a 0.05 µm white jitter per sample that the instrument sigma does not hold; it
# averages as 1/√samples. With 1 sample it added 3.3 % to the readings' variance on average
# (11 % at the shortest range, 0.32 m) and raised E[σ0²] and the found − true χ² by as much
# (328.6 for 318 dof); with the starter plan's 10 samples it adds 0.33 % (1.1 % at most).
QUICK_MEASURE = {"samples": "10", "sample_s": "0.001", "settle_s": "0.0",
                 "sigma_offset_mm": "0.0001", "sigma_ppm": "0.15"}


DEMO_DEGREE = 3
"""Legendre degree of the demo's error map: the simulator's component errors are polynomials of
degree <= 3 (drivers/sim/machine_model.py), which degree 3 holds exactly. ``volmap map`` and
the prediction of ``volmap plan check`` use degree 4 (procedures.predict.MAP_DEGREE, a real
machine's errors are not known to be cubic); the demo's summary says which it used."""


class DemoError(VolmapError):
    pass


def run_demo(out_dir: Path, *, seed: int, force: bool, console) -> dict:
    """Write, run, solve and report the demo into ``out_dir``; returns the summary dict."""
    t0 = time.monotonic()
    if out_dir.exists() and not out_dir.is_dir():
        raise DemoError(f"--out {out_dir} is a file, not a folder")
    if out_dir.exists() and any(out_dir.iterdir()):
        if not force:
            raise DemoError(f"--out {out_dir} is not empty (--force replaces the earlier demo)")
        shutil.rmtree(out_dir)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        return _demo(out_dir, seed, console, t0)
    except BaseException:
        if created and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()  # no empty folder left behind
        raise


def _demo(out_dir: Path, seed: int, console, t0: float) -> dict:
    from app.cli.run import execute
    from app.journal import read_journal
    from app.machine_state import temperature_metadata
    from drivers.sim.thermal import ScaleTemperature
    from drivers.sim.world import World
    from drivers.sim.world_process import ForkedWorld
    from procedures.machine import load_machine
    from procedures.plan import load_plan, starter_plan

    machine_path, plan_path = out_dir / "machine.toml", out_dir / "plan.toml"
    machine_path.write_text(MACHINE_TOML + DEMO_THERMAL, encoding="utf-8")
    text = starter_plan(load_machine(machine_path), machine_path.name)
    for key, value in QUICK_MEASURE.items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    plan_path.write_text(text + demo_tracker(datetime.date.today()), encoding="utf-8")
    plan = load_plan(plan_path)

    session = out_dir / "session.h5"
    # the simulators serve from a child process (on the other core, not sharing this one's
    # interpreter lock with the client: drivers/sim/world_process.py)
    # the world's scales expand as the machine file says, at the temperature it simulates and
    # reports (SIM:TEMP?, which the run records at the start, every station and the end)
    thermal = ScaleTemperature(expansion_ppm_per_k=DEMO_EXPANSION_PPM_PER_K)
    with ForkedWorld(World(seed=seed, time_scale=DEMO_TIME_SCALE, temperature=thermal)) as world:
        addr = world.addresses
        console.print(f"simulators: machine {addr.machine_url}, tracker {addr.tracker_url}")
        run = execute(plan_path, addr.machine_url, addr.tracker_url, session, resume=False,
                      compensation="off",  # the simulator applies none (no --compensation)
                      yes=True, operator="volmap demo", force=False, console=console)
        truth_model, stations_truth = world.world.model, [s.position for s in plan.stations]
        run["moving_s"] = round(world.moving_s, 3)  # simulated seconds spent moving
        run["time_scale"] = DEMO_TIME_SCALE
    if run["status"] != "finished":
        raise DemoError(f"the simulated run ended {run['status']}"
                        + (f" ({run['reason']})" if run.get("reason") else "")
                        + f": see {run['journal']}")

    solve_dir = out_dir / "solve"
    found = _solve(session, solve_dir, plan)
    result = found.pop("_result")
    found |= _compare(result, truth_model, plan, stations_truth,
                      thermal.k_mean(run["moving_s"]))
    # the simulator's truth of the machine temperature beside what the run recorded
    found["machine_temperature"] = {
        "true_mean_c": thermal.mean_c(run["moving_s"]),
        "true_expansion_ppm": thermal.k_mean(run["moving_s"]) * 1e6,
        **{k: v for k, v in temperature_metadata(read_journal(Path(run["journal"]))).items()}}
    files_map = _map_and_export(session, result, plan, out_dir, truth_model)
    found |= files_map.pop("found")
    from reports.html import session_report, write_html

    report = out_dir / "report.html"
    write_html(report, session_report(session))
    files_map["report"] = str(report)
    found["verdict"] = _verdict(session)
    summary = {"run": run, "found": found, "elapsed_s": round(time.monotonic() - t0, 1),
               "files": {"machine": str(machine_path), "plan": str(plan_path),
                         "session": str(session), "journal": run["journal"],
                         "solve": str(solve_dir), **files_map}}
    (out_dir / "demo.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    _print(console, summary)
    return summary


def _solve(session: Path, solve_dir: Path, plan) -> dict:
    from app.adjustment import SolveOptions, adjust
    from app.output import write_results
    from app.session import session_to_table

    table = session_to_table(session)
    net = table.to_network(relative=plan.measure.distance == "relative")
    options = SolveOptions(sigma_offset=plan.measure.sigma_offset_mm,
                           sigma_ppm=plan.measure.sigma_ppm)
    result = adjust(net, options)
    summary = result.summary()
    written = write_results(result, solve_dir, summary)
    from app.cli.solve import store_in_session

    store_in_session(session, written)
    return {"_result": result, "points": summary["points"], "stations": summary["stations"],
            "segments": summary["segments"], "observations": summary["observations"],
            "sigma0": summary["sigma0"], "chi2_passed": summary["chi2_test"]["passed"],
            "u_max_mm": summary["max_point_uncertainty_mm"],
            "max_abs_correction_mm": float(np.abs(result.correction).max())}


def _map_and_export(session: Path, result, plan, out_dir: Path, truth) -> dict:
    """The error map of the solved network and the compensation tables, into out_dir."""
    from app.cli.map import make_map, model_text
    from app.cli.map_budget import Budget
    from app.compensation import compensation_input, provenance_of, write_export
    from app.errormap.io import read_model
    from app.session import session_to_table, write_results

    table = session_to_table(session)
    from app.adjustment import SolveOptions

    summary, model = make_map(table, result.network, result, plan.machine, DEMO_DEGREE,
                              (0.0, 0.0, 0.0),
                              out_dir / "map", str(session),
                              sigma=SolveOptions(sigma_offset=plan.measure.sigma_offset_mm,
                                                 sigma_ppm=plan.measure.sigma_ppm),
                              budget=Budget.of(plan.path.read_text(encoding="utf-8"),
                                               plan.machine, str(session), table.metadata,
                                               table.frame))
    write_results(session, "map", {"model_json": model_text(model)},
                  attrs={"summary_json": json.dumps(summary)})
    m, data = read_model(out_dir / "map" / "model.json")
    inp = compensation_input(m, data, dict(plan.machine.pitch))
    from app.export_claims import map_u_line
    from app.machine_state import compensation_statement, state_of, thermal_note
    from reports.export.stated import stated, stated_isg

    state = state_of(data)
    c = plan.machine.compensation
    tables, said = {}, {}
    for fmt in ("linuxcnc", "sinumerik", "heidenhain", "isg", "grid"):
        # the options of the demo's machine file (LinuxCNC: its backlash), as volmap export
        options = dict(c.formats.get(fmt, {})) if c is not None else {}
        inp.notes["thermal"] = thermal_note(state.thermal, fmt)  # as volmap export states it
        if fmt in ("linuxcnc", "sinumerik", "heidenhain"):
            said[fmt] = stated(inp, fmt, options)
        elif fmt == "isg":
            said[fmt] = stated_isg(inp, str(options.get("extrapolation", "hold")))
        target = out_dir / "compensation" / fmt
        target.mkdir(parents=True, exist_ok=True)
        write_export(fmt, inp, target, options,
                     provenance_of(session, [f"{k} {v} ({plan.machine.path} "
                                             f"[compensation.{fmt}])" for k, v in
                                             options.items()],
                                   [compensation_statement(state)], map_u_line(m, data)),
                     said.get(fmt))
        tables[fmt] = str(target)

    # what the default exported tables leave of the modelled error in the measured region
    # (the numbers in their own headers: LinuxCNC trivkins positioning tables, SINUMERIK CEC)
    lin, sin = said["linuxcnc"]["fit"], said["sinumerik"]["fit"]
    # every written format whose sign is assumed, with its opposite-sign figure (review 3, #12)
    signs = {k: {"sign": w.short, "opposite_rms": said[k]["opposite"][0],
                 "opposite_max": said[k]["opposite"][1]}
             for k in ("sinumerik", "heidenhain", "isg")
             for w in said[k]["warnings"] if "sign assumed" in w.text}
    sq = summary["squareness"]
    found = {"squareness_urad": {k: v * 1e6 for k, v in sq.items()},
             "squareness_u_urad": {k: v * 1e6 for k, v in summary["squareness_u"].items()},
             "squareness_true_urad": {k: truth.squareness.get(k, 0.0) * 1e6 for k in sq},
             "volumetric_measured_max_mm": summary["volumetric_mm"]["measured_max"],
             "volumetric_grid_max_mm": summary["volumetric_mm"]["grid_max_measured_region"],
             "max_offset_mm": max(float(np.linalg.norm(o.t)) for o in plan.offsets),
             "volumetric_after_compensation_rms_mm":
                 summary["volumetric_mm"]["after_compensation_rms"],
             "unidentified": list(summary["unidentified"]), "map_degree": DEMO_DEGREE,
             "tables_leave_mm": {"linuxcnc": {"rms": lin.rms_after, "max": lin.max_after},
                                 "sinumerik": {"rms": sin.rms_after, "max": sin.max_after}},
             "signs_assumed": signs,
             # as a re-check map shows it: its best-fit rigid motion removed (± U, k = 2)
             "tables_recheck_mm": {k: {"rms": f.rms_recheck, "max": f.max_recheck,
                                       "U_rms": 2 * (f.u_rms_recheck or 0.0),
                                       "U_max": 2 * (f.u_max_recheck or 0.0)}
                                   for k, f in (("linuxcnc", lin), ("sinumerik", sin))}}
    return {"found": found, "map": str(out_dir / "map"),
            **{f"compensation_{k}": v for k, v in tables.items()}}


FOUND_ALPHA = 0.001
"""False-alarm rate of the demo's "found − true" decision."""


def _compare(result, model, plan, stations_truth, k_mean: float = 0.0) -> dict:
    """The adjusted corrections against the simulator's truth (up to the datum): its error
    model, and its scales' expansion k·q at the mean of the temperature it simulated over the
    run (``k_mean``: drivers/sim/thermal.py; the drift about the mean, ±α·0.005 K, is left)."""
    from scipy.special import chdtrc

    from app.adjustment.network import DATUM_DEFECT
    from app.errormap.information import point_information

    by_id = {p.id: p for p in plan.points()}
    ids = result.network.point_ids
    base = [i.split("~")[0] for i in ids]
    commanded = np.array([by_id[b].commanded for b in base])
    t = np.array([by_id[b].t for b in base])
    true_error = np.array([model.error(c[None], tt)[0] for c, tt in zip(commanded, t,
                                                                         strict=True)])
    true_error = true_error + k_mean * commanded  # the scales' expansion from the origin
    diff = result.correction - true_error
    nominal = result.network.nominal
    r = nominal - nominal.mean(axis=0)
    rows = []
    for x, y, z in r:
        rows += [[1, 0, 0, 0, z, -y], [0, 1, 0, -z, 0, x], [0, 0, 1, y, -x, 0]]
    A = np.array(rows, dtype=float)
    theta, *_ = np.linalg.lstsq(A, diff.ravel(), rcond=None)
    residual = (diff.ravel() - A @ theta).reshape(-1, 3)

    def rigid_free(v: np.ndarray) -> np.ndarray:  # v less its least-squares rigid motion
        c, *_ = np.linalg.lstsq(A, v.ravel(), rcond=None)
        return (v.ravel() - A @ c).reshape(-1, 3)

    # whitened with the points' full weight W (app/errormap/information.py): the points are
    # correlated through the common stations and dead paths, so their own 3×3 covariances do
    # not give the distribution of found − true. χ² = eᵀ W e with e = found − true; W's null
    # space is the datum (the 6 rigid motions), so χ² ~ χ²(3n − 6) when u is right.
    # W at the a-priori σ (the instrument σ the plan states): when the global test rejects,
    # point_information divides W by σ0² (the reported, scaled covariance), which made this χ²
    # a function of the residuals too — 1/σ0² when σ0 passes the test's 95 % upper limit
    # (seeds 16, 31: σ0 1.13, 1.14 gave χ² 234, 232): over seeds the statistic was no longer
    # χ²(3n − 6) (variance 2.3× over seeds 1–32). Unscaled, it is independent of σ0.
    chi2 = float(point_information(result).quad(diff)) * float(result.covariance_scale)
    dof = 3 * len(diff) - DATUM_DEFECT
    # the decision: "differs" when P(χ² > T) < FOUND_ALPHA (false-alarm rate 0.1 %)
    p = float(chdtrc(dof, chi2))
    return {"true_max_error_mm": float(np.abs(true_error).max()),
            # like with like (finding 19): both with their own rigid motion removed
            "found_rigid_free_max_mm": float(np.abs(rigid_free(result.correction)).max()),
            "true_rigid_free_max_mm": float(np.abs(rigid_free(true_error)).max()),
            "found_vs_true_rms_mm": float(np.sqrt(np.mean(residual**2))),
            "found_vs_true_chi2": chi2, "found_vs_true_dof": dof, "found_vs_true_p": p,
            "found_vs_true_differs": bool(p < FOUND_ALPHA)}


def _print(console, s: dict) -> None:
    """The demo's summary: one phrase per line (no line longer than 79 characters, so an
    80-column terminal never wraps one mid-phrase), the χ² test and the verdict unmissable."""
    from rich.markup import escape

    from reports.data import volumetric_labels
    from reports.decision import COVERAGE, gaps_text, verdict_error_rate

    f = s["found"]
    say = _Say(console)
    say(f"[bold]volmap demo[/bold] finished in {s['elapsed_s']} s:")
    say(f"  {s['run']['readings']} readings, {f['points']} points, {f['stations']} stations, "
        f"{f['segments']} dead-path segments")
    say(f"  the machine moved for {s['run']['moving_s'] / 60:.1f} min of simulated time")
    say(f"  (the simulators' clock runs {s['run']['time_scale']:g} times real time)")
    say(f"  adjustment: sigma0 = {f['sigma0']:.3f}, largest point u = "
        f"{f['u_max_mm'] * 1e3:.2f} µm")
    if f["chi2_passed"]:
        say("  global chi2 test at 5 %: passed (residuals as the plan's sigma says)")
    else:
        say("  [bold red]chi2 test: REJECTED[/bold red]: the readings do not scatter as the "
            "plan's")
        say("  instrument sigma says; the uncertainties below are not to be trusted")
    say(f"  largest point deviation, adjusted - nominal (one axis): "
        f"{f['max_abs_correction_mm'] * 1e3:.1f} µm")
    say(f"  the simulator's truth, largest (one axis): {f['true_max_error_mm'] * 1e3:.1f} µm")
    if "found_rigid_free_max_mm" in f:
        say("  both with their rigid motion removed (datum-free), largest (one axis):")
        say(f"    found {f['found_rigid_free_max_mm'] * 1e3:.1f} µm, truth "
            f"{f['true_rigid_free_max_mm'] * 1e3:.1f} µm")
    say(f"  found - true (rigid motion removed): RMS {f['found_vs_true_rms_mm'] * 1e3:.2f} µm")
    verdict = ("DIFFERS beyond the noise" if f.get("found_vs_true_differs") else
               "within the noise")
    say(f"    chi2 {f['found_vs_true_chi2']:.1f} / {f['found_vs_true_dof']} "
        f"(full weight), p = {f['found_vs_true_p']:.2g}: {verdict}")
    say(f"    (false-alarm rate {FOUND_ALPHA:.1%})")
    t = f.get("machine_temperature") or {}
    if "machine_temperature_mean_c" in t:
        say(f"  machine temperature recorded (SIM:TEMP?, {t['machine_temperature_readings']} "
            f"readings): mean {t['machine_temperature_mean_c']:.3f} °C,")
        say(f"    span {t['machine_temperature_span_k']:.3f} K (the simulator's truth: mean "
            f"{t['true_mean_c']:.3f} °C, k {t['true_expansion_ppm']:+.3f} ppm)")
    from procedures.predict import MAP_DEGREE

    say(f"  error map: Legendre degree {f['map_degree']} (the simulator's errors are cubic;")
    say(f"  volmap map and the plan check's prediction use degree {MAP_DEGREE})")
    sq, tr = f["squareness_urad"], f["squareness_true_urad"]
    su = f.get("squareness_u_urad") or {}
    say("  squareness found ± u (1σ) (the simulator's truth), µrad:")
    say("    " + ", ".join(f"{k} {sq[k]:.1f} ± {su.get(k, float('nan')):.2f} ({tr[k]:.1f})"
                         for k in sq))
    where = volumetric_labels(f["max_offset_mm"])
    say("  volumetric error (vector length) before compensation, largest:")
    say(f"    {f['volumetric_measured_max_mm'] * 1e3:.2f} µm {where['measured']}")
    say(f"    {f['volumetric_grid_max_mm'] * 1e3:.2f} µm {where['grid']}")
    say(f"  model fit residual: RMS "
        f"{f['volumetric_after_compensation_rms_mm'] * 1e3:.2f} µm at the measured positions")
    left = f.get("tables_leave_mm")
    if left:
        say("  the exported tables leave (modelled, measured region, tool offset 0):")
        for name, key in (("LinuxCNC (trivkins)", "linuxcnc"), ("SINUMERIK", "sinumerik")):
            say(f"    {name}: RMS {left[key]['rms'] * 1e3:.2f} µm, max "
                f"{left[key]['max'] * 1e3:.2f} µm")
            r = (f.get("tables_recheck_mm") or {}).get(key)
            if r:  # the figure a re-check map gives, frame removed (review 2, finding 25)
                say(f"      as a re-check shows it: RMS {r['rms'] * 1e3:.2f} ± "
                    f"{r['U_rms'] * 1e3:.2f}, max {r['max'] * 1e3:.2f} ± "
                    f"{r['U_max'] * 1e3:.2f} µm (U)")
        # review 2 #8, review 3 #12: one line per written format whose sign is assumed
        for key, name in (("sinumerik", "SINUMERIK"), ("heidenhain", "HEIDENHAIN"),
                          ("isg", "ISG")):
            if (f.get("signs_assumed") or {}).get(key):
                said = f"{name} (compensation/{key}): {f['signs_assumed'][key]['sign']}"
                for i, line in enumerate(textwrap.wrap(said, width=72, break_on_hyphens=False)):
                    say(f"    {'  ' if i else ''}{line}")
    if f["unidentified"]:
        say(f"  not identified: {', '.join(f['unidentified'])}")
    v = f.get("verdict")
    if v:
        colour = {"pass": "green", "fail": "red"}.get(v["verdict"], "yellow")
        say(f"  [bold {colour}]verdict: {v['verdict'].upper()}[/bold {colour}] (machine "
            "before compensation, ISO 14253-1)")
        say(f"    {COVERAGE}")

        for line in textwrap.wrap(f"({verdict_error_rate(len(v['checks']))})", width=74):
            say(f"    {line}")  # an 80-column terminal
        if v.get("u_statement"):  # the model fit's χ² test rejected: u scaled (Birge ratio)
            head, _, why = v["u_statement"].partition(" (")
            say(f"    {head}")
            say(f"    ({why}")
        if v.get("incomplete"):  # review 2, finding 1: no proof from an incomplete U
            for line in textwrap.wrap(f"no proof from this U: {gaps_text(v['incomplete'])}",
                                      width=74):
                say(f"    {line}")
        for c in v["checks"]:
            say(f"    {c['name']}: {c['value']:.2f} ± {c['U']:.2f} {c['unit']} (U) against "
                f"{c['tolerance']:g} {c['unit']}:")
            for line in textwrap.wrap(c["result"], width=72):
                say(f"      {line}")
        z = v.get("datum")
        if z:  # which reference the figure belongs to, and the figure no reference moves
            ref = ", ".join(f"{a} {r:g}" for a, r in z["reference_mm"].items())
            say(f"    relative to the reference {ref} mm; with the best-fit")
            say(f"    rigid motion removed: max {z['datum_free_max_mm'] * 1e3:.2f} ± "
                f"{2 * z['datum_free_u_max_mm'] * 1e3:.2f} µm (U), not judged")
    for name, path in s["files"].items():
        say(f"  {name:8s} {escape(str(path))}")  # a user's path, literally (not markup)
    say(f"open {escape(str(s['files']['report']))} in a browser for the full report")


class _Say:
    """console.print without rich's wrapping (the lines are short; a long path stays whole)."""

    def __init__(self, console) -> None:
        self.console = console

    def __call__(self, text: str) -> None:
        self.console.print(text, soft_wrap=True, highlight=False)


def _verdict(session: Path) -> dict | None:
    """The report's verdict on the session's map (reports.data.verdict), or None."""
    from app.session import read_session
    from reports.html import _Data, _verdict

    v = _verdict(_Data(read_session(session)))
    if not v:
        return None
    from reports.decision import decision_text

    return {"verdict": v["verdict"], "u_statement": v.get("u_statement", ""),
            "incomplete": list(v.get("incomplete") or []),
            "checks": [{**{k: c[k] for k in ("name", "value", "U", "tolerance", "unit",
                                             "decision")},
                        "result": decision_text(c),
                        **({"incomplete": c["incomplete"]} if c.get("incomplete") else {}),
                        **({"undetermined": c["undetermined"]} if c.get("undetermined")
                           else {})}
                       for c in v["checks"]],
            "datum": {k: v["datum"][k] for k in ("reference_mm", "datum_free_max_mm",
                                                 "datum_free_u_max_mm", "datum_free_rms_mm",
                                                 "datum_free_u_rms_mm")}}


@click.command("demo")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("volmap-demo"),
              show_default=True, help="Folder for the machine file, plan, session and results.")
@click.option("--seed", type=integer(min=0), default=1, show_default=True,
              help="Simulator seed (a non-negative integer).")
@click.option("--force", is_flag=True, help="Replace an earlier demo in --out.")
def demo_command(out_dir: Path, seed: int, force: bool) -> None:
    """Run the whole chain on the built-in simulators: plan, unattended calibration, solve."""
    from rich.console import Console

    run_demo(out_dir, seed=seed, force=force, console=Console(stderr=True))
