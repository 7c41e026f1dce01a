"""``volmap run`` end to end on the simulators: plan to solved session, refusals, injected faults,
and SIGKILL at several moments followed by ``--resume``.

The simulated machine and tracker (:class:`~drivers.sim.world.World`) run in this process on
ephemeral loopback ports; ``volmap run`` is called through :func:`app.cli.main` in-process, or as a
separate ``python -m app.cli run`` process when it is to be killed. Truth: the World's error model,
``world.model.error(commanded, t)``.

The plan is small (2 planes × 12 perimeter points, one reflector offset, five stations at
different heights: 120 stops, a few seconds per run); the simulated clock is fast (the demo's).
Every World is stopped and every process is killed and reaped in a ``finally``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.cli.demo import DEMO_TIME_SCALE, MACHINE_TOML
from app.journal import Journal, read_journal
from app.session import build_session, read_session, session_to_table
from drivers.sim.world import World
from procedures.calibration import calibration
from procedures.plan import load_plan

ROOT = Path(__file__).resolve().parents[1]
# the machine file's feed (250 mm/s) in simulated time running this many times real time
TIME_SCALE = DEMO_TIME_SCALE
MACHINE = MACHINE_TOML.replace("timeout = 1.0\n", "timeout = 1.0\npoll_interval = 0.002\n")
assert "poll_interval" in MACHINE

# rough positions around the 1500 × 1200 × 1000 mm volume, at five different heights
STATIONS = [(-150.0, -180.0, -1300.0), (1650.0, -30.0, -800.0), (1650.0, 1380.0, -1100.0),
            (-150.0, 1230.0, -500.0), (750.0, -330.0, -950.0)]


def plan_text(planes: int = 2, points: int = 12, stations=STATIONS) -> str:
    station_tables = "\n".join(
        f'[[stations]]\nid = "S{k + 1}"\nposition = [{x}, {y}, {z}]\n'
        for k, (x, y, z) in enumerate(stations))
    return f"""\
machine = "machine.toml"

[grid]
pattern = "perimeter"
planes = {{ count = {planes}, from = -150.0, to = -850.0 }}
x = [150.0, 1350.0]
y = [120.0, 1080.0]
points = {points}

[[offsets]]
name = "T1"
t = [0.0, 0.0, -100.0]

{station_tables}
[measure]
samples = 1
sample_s = 0.001
settle_s = 0.0
# the World's tracker noise of a reading (a LaserTRACER-class tracker's 1σ)
sigma_offset_mm = 0.0001
sigma_ppm = 0.15
"""


def write_plan(folder: Path, name: str = "plan.toml", **kw) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "machine.toml").write_text(MACHINE, encoding="utf-8")
    path = folder / name
    path.write_text(plan_text(**kw), encoding="utf-8")
    return path


def planned_keys(plan_path: Path) -> list[str]:
    return [m.key for m in calibration(load_plan(plan_path)) if m.command == "measure"]


def volmap(*args: str) -> int:
    """``volmap ARGS`` in-process; the exit status."""
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    code = info.value.code
    return 0 if code is None else int(code)


def attended_args(world: World, plan: Path, session: Path, *extra: str) -> list[str]:
    """``volmap run`` of ``plan`` against ``world``'s simulators, attended (no ``--yes``)."""
    a = world.addresses
    return ["run", str(plan), "--machine", a.machine_url, "--tracker", a.tracker_url,
            "--session", str(session), *extra]


def run_args(world: World, plan: Path, session: Path, *extra: str) -> list[str]:
    return attended_args(world, plan, session, "--yes", *extra)


def readings(journal: Path) -> list[dict]:
    return [r for r in read_journal(journal) if r["type"] == "reading"]


def events(journal: Path, kind: str) -> list[dict]:
    return [r for r in read_journal(journal) if r["type"] == "event" and r.get("kind") == kind]


@pytest.fixture
def make_world() -> Iterator[Callable[..., World]]:
    """Start Worlds (fast machine); every one is stopped afterwards."""
    worlds: list[World] = []

    def make(**kw) -> World:
        w = World(time_scale=TIME_SCALE, **{"seed": 1, **kw})
        worlds.append(w)
        w.start()
        return w

    try:
        yield make
    finally:
        for w in worlds:
            w.stop()


# --------------------------------------------------------------------------- solving


def solve(session: Path, capsys, *flags: str) -> dict:
    """``volmap solve SESSION`` (with ``--force`` if it holds results already: the module's
    reference session is solved by several tests); the stored /results/solve points table,
    by point id."""
    force = ("--force",) if "solve" in read_session(session).results else ()
    assert volmap("solve", session, *force, *flags) == 0
    capsys.readouterr()
    stored = read_session(session)
    assert "solve" in stored.results
    points = stored.results["solve"].arrays["points"]
    return {"point": list(points["point"]),
            "correction": np.column_stack([points[c] for c in ("dx", "dy", "dz")]),
            "u": np.column_stack([points[c] for c in ("ux", "uy", "uz")]),
            "nominal": np.column_stack([points[c] for c in "xyz"])
            - np.column_stack([points[c] for c in ("dx", "dy", "dz")])}


def remove_rigid_motion(diff: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    """``diff`` (n, 3) less its least-squares small rigid motion about the centroid."""
    r = nominal - nominal.mean(axis=0)
    rows = []
    for x, y, z in r:
        rows += [[1, 0, 0, 0, z, -y], [0, 1, 0, -z, 0, x], [0, 0, 1, y, -x, 0]]
    a = np.array(rows, dtype=float)
    theta, *_ = np.linalg.lstsq(a, diff.ravel(), rcond=None)
    return (diff.ravel() - a @ theta).reshape(-1, 3)


# --------------------------------------------------------------------------- the reference run


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    """One uninterrupted unattended run of the small plan, in-process; its session solved."""
    folder = tmp_path_factory.mktemp("reference")
    plan = write_plan(folder)
    session = folder / "session.h5"
    with World(seed=1, time_scale=TIME_SCALE) as world:
        a = world.addresses
        with pytest.raises(SystemExit) as info:
            main(["run", str(plan), "--machine", a.machine_url, "--tracker", a.tracker_url,
                  "--session", str(session), "--yes", "--operator", "pytest",
                  "--compensation", "on"])
        model = world.model
    return {"plan": plan, "session": session, "code": info.value.code, "model": model,
            "journal": Journal.journal_path(session)}


def test_unattended_run_to_a_solved_session(reference, capsys) -> None:
    assert reference["code"] in (0, None)
    plan, session = reference["plan"], reference["session"]
    keys = planned_keys(plan)
    assert len(keys) == 5 * 24 == len(set(keys))
    stored = read_session(session)
    obs = stored.observations
    assert sorted(obs["key"]) == sorted(keys)  # one reading per stop
    assert list(obs["segment"]) == list(obs["station"])  # no fault: one segment per station
    assert stored.metadata["operator"] == "pytest"
    assert stored.metadata["compensation"] == "on"  # finding 16: the machine state is recorded
    kinds = Counter(stored.events["kind"])
    assert kinds["home"] == 5 and kinds["interruption"] == 0 and kinds["finished"] == 1
    assert stored.event_records()[-1]["kind"] == "finished"
    assert "plan.toml" not in stored.plan_text and "[grid]" in stored.plan_text
    assert stored.machine_name.startswith("volmap demo CMM")

    found = solve(session, capsys)
    # re-solving replaces the results (only with --force), never the observations
    assert volmap("solve", session, "--out", session.parent / "again") == 2
    assert "already holds adjustment results" in capsys.readouterr().err
    again = solve(session, capsys)
    assert read_session(session).observations.equals(obs)
    np.testing.assert_array_equal(found["correction"], again["correction"])

    # the adjusted corrections are the World's error model up to a rigid motion (the datum)
    by_id = {p.id: p for p in load_plan(plan).points()}
    commanded = np.array([by_id[p].commanded for p in found["point"]])
    t = np.array([by_id[p].t for p in found["point"]])
    truth = np.array([reference["model"].error(c, tt)[0] for c, tt in zip(commanded, t,
                                                                              strict=True)])
    assert np.abs(truth).max() > 0.010  # the model's errors are far above the noise
    residual = remove_rigid_motion(found["correction"] - truth, found["nominal"])
    assert np.sqrt(np.mean(residual**2)) < 0.25 * np.sqrt(np.mean(truth**2))
    found_is_truth_within_the_full_covariance(load_plan(plan), session, found, truth)


def found_is_truth_within_the_full_covariance(plan, session: Path, found: dict,
                                              truth: np.ndarray) -> None:
    """The solve's points against the simulator's truth, with the points' correlations.

    The points are correlated through the common stations and dead paths, so u alone does not
    give the distribution of found − true (a normalized RMS < 2 accepted u underestimated 2×).
    Their full weight is W = N_pp − N_ps N_ss⁻¹ N_sp (app/errormap/information.py, the Schur
    complement of the station unknowns in the normal equations), computed here again from the
    session; its null space is the datum (6 rigid motions). Two independent claims:

    1. the u the solve reports is that of W: with inner constraints on the points the points'
       covariance is W⁺ (Moore–Penrose), so ux, uy, uz = √diag(W⁺) (to the solver's rounding);
    2. χ² = eᵀ W e, e = found − true, follows χ²(3n − 6): two-sided α = 0.001.
    """
    from scipy.stats import chi2

    from app.adjustment.solve import SolveOptions, adjust
    from app.errormap.information import point_information

    net = session_to_table(session).to_network(relative=plan.measure.distance == "relative")
    result = adjust(net, SolveOptions(sigma_offset=plan.measure.sigma_offset_mm,
                                      sigma_ppm=plan.measure.sigma_ppm))
    assert result.covariance_scale == 1.0  # σ0 passed: W and u at the a priori σ
    assert list(net.point_ids) == found["point"]
    np.testing.assert_allclose(result.correction, found["correction"], rtol=0, atol=1e-9)
    info = point_information(result)
    n = len(truth)
    W = -info.B @ info.B.T
    for i in range(n):
        W[3 * i:3 * i + 3, 3 * i:3 * i + 3] += info.D[i]
    s = np.linalg.eigvalsh(W)
    assert np.all(s[:6] < 1e-9 * s[-1]) and s[6] > 1e-6 * s[-1]  # rank 3n − 6
    u = np.sqrt(np.diag(np.linalg.pinv(W, rcond=1e-9, hermitian=True))).reshape(n, 3)
    np.testing.assert_allclose(found["u"], u, rtol=1e-4)
    e = (found["correction"] - truth).ravel()
    dof = 3 * n - 6
    lo, hi = chi2.ppf([0.0005, 0.9995], dof)  # 0.1 % false failure in all
    # seed 1 of this run: χ² 98.9 for 66 dof (p = 0.005); u halved in the solve's points
    # (cov_points × 0.25) fails the u check, W × 4 (information.py) fails both. Over World
    # seeds 1–60 (session 5, the same run and solve): mean χ² 67.1 (66 ± 1.5), variance 162
    # (132; ratio 1.23, its sampling sd ~0.19), Kolmogorov–Smirnov against χ²(66) p = 0.16;
    # one seed (2: 32.6) lies below the 0.05 % quantile 34.6 (expected 0.06 of 60)
    assert lo < e @ W @ e < hi, (e @ W @ e, dof, lo, hi)


def test_a_run_whose_faults_leave_it_unsolvable_says_so_and_exits_3(make_world, tmp_path: Path,
                                                                    capsys) -> None:
    """Review 2, finding 14: a lean plan (4 stations × 16 points, 64 stops, redundancy 6) with
    beam breaks: every re-home starts a dead-path segment, and a segment of a single reading
    is left out. The run said "finished", exit 0, for sessions volmap solve refuses. World
    seeds with deterministic fault draws: at 15 % of the readings seed 1 breaks 16 times (too
    few observations left), seed 2 7 times (a rank defect: the segments no longer determine
    the geometry); at 4 % seed 1 breaks 4 times and the session solves. The run's exit status
    must agree with volmap solve's in each case."""
    outcomes = {}
    for seed, rate in ((1, 0.15), (2, 0.15), (1, 0.04)):
        folder = tmp_path / f"seed{seed}-{rate}"
        plan = write_plan(folder)
        plan.write_text(plan_text(planes=2, points=8, stations=STATIONS[:4]), encoding="utf-8")
        session = folder / "s.h5"
        world = make_world(seed=seed, faults={"beam_break": rate})
        code = volmap(*run_args(world, plan, session))
        out, err = capsys.readouterr()
        solved = volmap("solve", session)
        capsys.readouterr()
        outcomes[seed, rate] = (code, solved, " ".join(out.split()), " ".join(err.split()))
    refused = "every planned stop is measured, but the session cannot be solved: "
    code, solved, out, err = outcomes[1, 0.15]
    assert (code, solved) == (3, 2), outcomes[1, 0.15]  # the run's verdict is the solve's
    assert "incomplete: 64 readings (0 stops skipped, 16 faults recovered, 4 segments of a " \
        "single reading, not usable)" in out, out
    assert refused + "network cannot be solved: 60 observations from 4 stations to 16 " \
        "points" in err, err
    code, solved, out, err = outcomes[2, 0.15]
    assert (code, solved) == (3, 2), outcomes[2, 0.15]
    assert refused + "degenerate layout: 1 rank defect(s) beyond the 6 of the datum" in err, err
    code, solved, out, err = outcomes[1, 0.04]
    assert (code, solved) == (0, 0), outcomes[1, 0.04]
    assert "finished: 64 readings (0 stops skipped, 4 faults recovered, 1 segment of a " \
        "single reading, not usable)" in out, out


# --------------------------------------------------------------------------- refusals


def one_line_error(capsys) -> str:
    out, err = capsys.readouterr()
    assert out == ""
    assert len(err.splitlines()) == 1, err
    assert err.startswith("volmap: error:")
    return err


def test_existing_session_or_journal_is_not_overwritten(tmp_path: Path, capsys) -> None:
    plan = write_plan(tmp_path)
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    args = ["run", plan, "--machine", "modbus://127.0.0.1:1", "--tracker", "socket://127.0.0.1:1",
            "--session", session, "--yes"]
    for existing in (session, journal):
        existing.write_bytes(b"an earlier run\n")
        assert volmap(*args) == 2
        assert "--force" in one_line_error(capsys)
        assert existing.read_bytes() == b"an earlier run\n"
        other = journal if existing == session else session
        assert not other.exists()
        existing.unlink()


def test_resume_without_a_journal(tmp_path: Path, capsys) -> None:
    plan = write_plan(tmp_path)
    session = tmp_path / "session.h5"
    assert volmap("run", plan, "--machine", "modbus://127.0.0.1:1", "--tracker",
                  "socket://127.0.0.1:1", "--session", session, "--yes", "--resume") == 2
    assert "no journal" in one_line_error(capsys)
    assert not session.exists() and not Journal.journal_path(session).exists()
    assert volmap("run", plan, "--machine", "manual", "--tracker", "manual", "--session",
                  session, "--resume", "--force") == 2
    assert "exclude" in one_line_error(capsys)


@pytest.mark.parametrize(("edit", "expected"), [
    (lambda t: t.replace('to = -850.0', 'to = -1850.0'), "outside the travel"),
    (lambda t: t.replace('machine = "machine.toml"', 'machine = "nowhere.toml"'),
     "does not exist"),
    (lambda t: t.replace("points = 12", "points = 12\ncolour = 3"), "unknown key"),
    (lambda t: t.replace("[grid]", "[grid"), "TOML"),
])
def test_bad_plan_is_one_line_exit_2(tmp_path: Path, capsys, edit, expected: str) -> None:
    plan = write_plan(tmp_path)
    plan.write_text(edit(plan.read_text()))
    session = tmp_path / "session.h5"
    assert volmap("run", plan, "--machine", "manual", "--tracker", "manual", "--session",
                  session, "--yes") == 2
    assert expected in one_line_error(capsys)
    assert not session.exists() and not Journal.journal_path(session).exists()


@pytest.mark.parametrize(("operator", "expected"), [
    ("J\x1b[31mS", "--operator: contains an escape (U+001B)"),
    ("Ann\nBob", "--operator: contains a line feed (U+000A)"),
    ("A" * 201, "--operator: a name of 1 to 200 characters, not 201"),
    ("  ", "--operator: a name of 1 to 200 characters, not 2")])
def test_an_operator_text_that_is_not_a_name_is_refused(tmp_path: Path, capsys, operator: str,
                                                        expected: str) -> None:
    """Review 2, finding 21: --operator reached the journal, the session, the report and the
    CSV export's header unchecked (an escape sequence, 100 000 characters)."""
    plan = write_plan(tmp_path)
    session = tmp_path / "session.h5"
    assert volmap("run", plan, "--machine", "manual", "--tracker", "manual", "--session",
                  session, "--operator", operator) == 2
    assert expected in one_line_error(capsys)
    assert not session.exists() and not Journal.journal_path(session).exists()


@pytest.mark.parametrize("url", ["tcp://127.0.0.1:502", "modbus://127.0.0.1", "modbus://:502",
                                 "modbus://host:port",
                                 # session 10: '²' passed str.isdigit (int() then raised a
                                 # traceback); 99999 and 0 were tried as unreachable servers
                                 "modbus://127.0.0.1:\u00b2", "modbus://127.0.0.1:\uff15\uff10\uff12",
                                 "modbus://127.0.0.1:99999", "modbus://127.0.0.1:0"])
def test_bad_machine_url_is_exit_2(tmp_path: Path, capsys, url: str) -> None:
    plan = write_plan(tmp_path)
    session = tmp_path / "session.h5"
    assert volmap("run", plan, "--machine", url, "--tracker", "manual", "--session", session,
                  "--yes") == 2
    assert f"--machine {url}" in one_line_error(capsys)
    assert not session.exists()
    # nothing was measured: a corrected URL starts the run without --force or --resume
    assert not Journal.journal_path(session).exists()


def test_unreachable_machine_is_exit_2(tmp_path: Path, capsys, make_world) -> None:
    plan = write_plan(tmp_path)
    session = tmp_path / "session.h5"
    world = make_world()
    free = world.addresses.machine_port
    world.stop()  # nothing listens there now
    assert volmap("run", plan, "--machine", f"modbus://127.0.0.1:{free}", "--tracker", "manual",
                  "--session", session, "--yes") == 2
    said = one_line_error(capsys)
    # review 2, finding 17: a link never made is not "lost"
    assert f"cannot connect: cannot open the machine at modbus://127.0.0.1:{free}: no Modbus " \
        "TCP server answers there (6 attempts)" in said, said
    assert "lost" not in said
    assert not session.exists() and not Journal.journal_path(session).exists()  # nothing written


# --------------------------------------------------------------------------- injected faults

SMALL = {"planes": 2, "points": 4, "stations": STATIONS[:2]}  # 16 stops, under a second


def test_beam_break_rehomes_into_a_new_segment(tmp_path: Path, capsys, make_world) -> None:
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    world = make_world(seed=5, faults={"beam_break": 0.2})
    assert volmap(*run_args(world, plan, session)) == 0
    assert world.tracker.faults["beam_break"].fired >= 1
    obs = read_session(session).observations
    assert sorted(obs["key"]) == sorted(planned_keys(plan))
    segments = set(obs["segment"])
    assert segments > {"S1", "S2"}  # a further segment (S1.2, ...) after a re-home
    assert all(s.split(".")[0] in ("S1", "S2") for s in segments)
    journal = Journal.journal_path(session)
    breaks = [e for e in events(journal, "interruption") if "BeamBroken" in e["message"]]
    assert len(breaks) == world.tracker.faults["beam_break"].fired
    assert [e["message"] for e in events(journal, "choice")] == ["rehome"] * len(breaks)
    assert not events(journal, "skip")
    # every reading after a break is in the segment of the re-home that followed it
    assert len(events(journal, "home")) == 2 + len(breaks)
    current: dict[str, str] = {}  # station → segment of its last home
    homes_after_break = 0
    broken = False
    for r in read_journal(journal):
        if r["type"] == "event" and r.get("kind") == "interruption" and \
                "BeamBroken" in r["message"]:
            broken = True
        elif r["type"] == "event" and r.get("kind") == "home":
            station = r["station"]
            previous = current.get(station)
            # the first home names the station, every further one S1.2, S1.3, ...
            if previous is None:
                assert r["segment"] == station
            else:
                k = 2 if previous == station else int(previous.split(".")[1]) + 1
                assert r["segment"] == f"{station}.{k}", (previous, r["segment"])
            homes_after_break += broken and previous is not None
            broken = False
            current[station] = r["segment"]
        elif r["type"] == "reading":
            assert r["segment"] == current[r["station"]], r
    assert homes_after_break == len(breaks)
    assert set(obs["segment"]) == set(current.values()) | {"S1", "S2"}


def test_garbled_replies_are_retried(tmp_path: Path, capsys, make_world) -> None:
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    world = make_world(seed=2, faults={"garbled": 0.2})
    assert volmap(*run_args(world, plan, session)) == 0
    assert world.tracker.faults["garbled"].fired >= 3
    obs = read_session(session).observations
    assert sorted(obs["key"]) == sorted(planned_keys(plan))
    assert not events(Journal.journal_path(session), "skip")


def test_dropped_modbus_connection_reconnects(tmp_path: Path, capsys, make_world) -> None:
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    world = make_world(seed=4, faults={"drop": 0.2, "drop_reply": 0.1})
    assert volmap(*run_args(world, plan, session)) == 0
    assert world.modbus_server.drops >= 2
    obs = read_session(session).observations
    assert sorted(obs["key"]) == sorted(planned_keys(plan))
    assert not events(Journal.journal_path(session), "skip")


def test_estop_aborts_an_unattended_run(tmp_path: Path, capsys, make_world) -> None:
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    world = make_world()

    def press_estop_after_five_readings() -> None:
        deadline = time.monotonic() + 30
        seen = None
        while time.monotonic() < deadline:
            now = file_signature(journal)  # the journal read again only when it changed
            if now is not None and now != seen:
                seen = now
                if journal.read_bytes().count(b'"type":"reading"') >= 5:
                    world.set_faults({"estop": 1.0})
                    return
            time.sleep(0.001)

    watcher = threading.Thread(target=press_estop_after_five_readings, daemon=True)
    watcher.start()
    assert volmap(*run_args(world, plan, session)) == 1
    watcher.join()
    out, _ = capsys.readouterr()
    assert "aborted" in out
    records = read_journal(journal)
    assert records[-1]["type"] == "stop" and records[-1]["status"] == "aborted"
    done = [r for r in records if r["type"] == "reading"]
    assert 5 <= len(done) < len(planned_keys(plan))
    stored = read_session(session)
    assert list(stored.observations["key"]) == [r["key"] for r in done]
    assert stored.event_records()[-1]["kind"] == "aborted"
    stops = [e for e in events(journal, "interruption") if "EStop" in e["message"]]
    assert len(stops) == 1
    assert [e["message"] for e in events(journal, "choice")] == ["abort"]
    # the stop record counts what is left, and the report's header says how the run ended
    # (review 2, finding 35: an aborted run's report gave no word of it)
    assert (records[-1]["planned"], records[-1]["left"]) == (16, 16 - len(done))
    page = tmp_path / "report.html"
    assert volmap("report", session, "-o", page) == 0
    import html as html_module
    text = " ".join(html_module.unescape(page.read_text(encoding="utf-8")).split())
    assert (f"<tr><th>Run</th><td>aborted: {len(done)} readings; {16 - len(done)} of 16 planned "
            "stops not measured (volmap run --resume measures them); EStop during move") in text


# --------------------------------------------------------------------------- SIGKILL and resume

# ``volmap run`` with a hook that stops inside a write, so that SIGKILL lands there:
#   VOLMAP_TEST_TEAR=N   the N-th journal append of this process writes half its line, then waits
#   VOLMAP_TEST_STALL=1  the session build waits with its temporary HDF5 file half written
HOOKED_RUN = """\
import os, sys, time
import app.journal, app.session
from app.cli import main

tear = int(os.environ.get("VOLMAP_TEST_TEAR", "0"))
if tear:
    write, calls = app.journal.Journal._write, []

    def torn(self, record):
        calls.append(1)
        if len(calls) == tear:
            line = app.journal._encode(record)
            os.write(self._fd, line[: len(line) // 2])
            os.fsync(self._fd)
            time.sleep(60)
        write(self, record)

    app.journal.Journal._write = torn
if os.environ.get("VOLMAP_TEST_STALL"):
    events = app.session._write_events

    def stall(group, records):
        events(group, records)
        group.file.flush()
        time.sleep(60)

    app.session._write_events = stall
main(sys.argv[1:])
"""


class Runner:
    """``volmap run`` as a separate process against the in-process World."""

    def __init__(self, world: World, plan: Path, session: Path) -> None:
        self.world, self.plan, self.session = world, plan, session
        self.journal = Journal.journal_path(session)
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self, *extra: str, env: dict | None = None) -> subprocess.Popen[bytes]:
        hooked = env is not None
        command = [sys.executable, *(("-c", HOOKED_RUN) if hooked else ("-m", "app.cli"))]
        proc = subprocess.Popen(
            [*command, *run_args(self.world, self.plan, self.session, *extra)], cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})},
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self.procs.append(proc)
        return proc

    def kill_when(self, proc: subprocess.Popen[bytes], ready: Callable[[bytes], bool],
                  timeout: float = 30.0, still: float = 0.0) -> None:
        """SIGKILL ``proc`` as soon as ``ready(journal bytes)``; with ``still`` (s), only once
        the journal has stayed the same for that long (a reader can see an ordinary append
        half done under load: the torn-write hook is the state that lasts)."""
        deadline = time.monotonic() + timeout
        seen, data = None, b""
        while True:
            now = file_signature(self.journal)  # read again only when the journal changed
            if now != seen:
                seen = now
                data = self.journal.read_bytes() if now is not None else b""
            if ready(data):
                if not still:
                    break
                time.sleep(still)
                if self.journal.read_bytes() == data:
                    break
                continue
            if proc.poll() is not None:
                raise AssertionError(f"volmap run ended ({proc.returncode}) before the kill: "
                                     f"{proc.stderr.read().decode() if proc.stderr else ''}")
            if time.monotonic() > deadline:
                proc.kill()
                proc.wait(timeout=10)
                err = proc.stderr.read().decode() if proc.stderr else ""
                tail = b"\n".join(data.splitlines()[-3:]).decode(errors="replace")
                raise AssertionError(f"the run did not get there in {timeout} s; journal ends "
                                     f"{tail}; stderr: {err}")
            time.sleep(0.001)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)
            if proc.stderr is not None:
                proc.stderr.close()


def file_signature(path: Path) -> tuple[int, int, int] | None:
    """(inode, size, mtime in ns) of ``path``, None when it is not there: a poll of a growing
    file that reads it only when this changed (the 1 ms polls read a journal of ~100 kB)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


def count(data: bytes, what: bytes) -> int:
    return data.count(what)


def test_a_reading_alone_in_its_segment_is_measured_again_on_resume(tmp_path: Path, capsys,
                                                                     make_world) -> None:
    """Review 2, finding 34: a run killed just after the first reading of a dead-path segment
    left that reading alone in its segment (absorbed by its dead path, left out by solve) and
    the resumed run counted the stop as done. The kill is made exact by cutting a finished
    run's journal at a line boundary right after the first reading of station S2 (what a
    SIGKILL at that moment leaves: every line before it acknowledged, nothing after)."""
    plan = write_plan(tmp_path)
    session = tmp_path / "session.h5"
    world = make_world(seed=3)
    assert volmap(*run_args(world, plan, session)) == 0
    journal = Journal.journal_path(session)
    data = journal.read_bytes()
    lines = data.splitlines(keepends=True)
    records = read_journal(journal)
    first_s2 = next(i for i, r in enumerate(records)
                    if r["type"] == "reading" and r["station"] == "S2")
    # read_journal's records are the file's lines after its header line
    cut = next(i for i, line in enumerate(lines) if f'"seq":{records[first_s2]["seq"]},'
               .encode() in line)
    journal.write_bytes(b"".join(lines[:cut + 1]))
    session.unlink()
    lone = records[first_s2]["key"]
    capsys.readouterr()
    assert volmap(*run_args(world, plan, session, "--resume")) == 0
    out, err = capsys.readouterr()
    shown = " ".join((out + err).split())
    assert f"measuring again 1 stop alone in its dead-path segment (a reading alone there " \
        f"carries nothing): {lone}" in shown, shown
    assert "segment of a single reading" not in shown, shown
    again = events(journal, "remeasure")
    assert [e["key"] for e in again] == [lone]
    stored = read_session(session)
    obs = stored.observations
    assert sorted(obs["key"]) == sorted(planned_keys(plan))  # each stop once in the session
    sizes = obs.groupby(["station", "segment"]).size()
    assert sizes.min() >= 2, sizes[sizes < 2]  # no reading alone in its segment
    row = obs[obs["key"] == lone].iloc[0]
    assert row["segment"] == "S2.2"  # the new reading, in the resumed run's segment
    assert volmap("solve", session) == 0


def test_sigkill_at_several_moments_then_resume(tmp_path: Path, capsys, reference,
                                                make_world) -> None:
    plan = write_plan(tmp_path)
    session = tmp_path / "session.h5"
    keys = planned_keys(plan)
    world = make_world(seed=2)
    runner = Runner(world, plan, session)
    journal = runner.journal
    snapshots: list[bytes] = []  # the acknowledged journal after every kill

    def killed() -> None:
        records = read_journal(journal)
        snapshots.append(journal.read_bytes()[: records.good_bytes])
        keyed = [r["key"] for r in records if r["type"] == "reading"]
        # nothing measured twice, even so far, but a stop alone in its dead-path segment (a
        # kill just after a segment's first reading) that a resume announced it measures
        # again (a ``remeasure`` event; review 2, finding 34): once more, no more
        again = {r["key"] for r in records if r.get("kind") == "remeasure"}
        twice = {k for k in keyed if keyed.count(k) > 1}
        assert twice <= again and all(keyed.count(k) == 2 for k in twice), (twice, again)
        assert not session.exists()  # the session is built when the run ends

    try:
        # 1. right after the first readings (two: a dead-path segment of one reading is
        # refused by the solver, see test_solve_one_reading_segment)
        proc = runner.start()
        runner.kill_when(proc, lambda d: count(d, b'"type":"reading"') >= 2)
        killed()
        # 2. in the middle (inside station S3, not at a plane boundary)
        proc = runner.start("--resume")
        runner.kill_when(proc, lambda d: count(d, b'"type":"reading"') >= 53)
        killed()
        # 3. right after a station change
        proc = runner.start("--resume")
        runner.kill_when(proc, lambda d: b'"type":"station_begin","station":"S4"' in d)
        killed()
        # 4. during a journal write: the 20th append of this process (a reading of S4: 1
        # resume event, then station_begin, prompt, home, station_end per finished station)
        # writes half its line
        proc = runner.start("--resume", env={"VOLMAP_TEST_TEAR": "20"})
        runner.kill_when(proc, lambda d: count(d, b'"kind":"resume"') == 3
                         and not d.endswith(b"\n"), still=0.5)
        torn = read_journal(journal)
        assert torn.torn
        assert b'"type":"reading"' in journal.read_bytes()[torn.good_bytes:]
        killed()
        # 5. during the session build: the temporary HDF5 file is half written
        proc = runner.start("--resume", env={"VOLMAP_TEST_STALL": "1"})
        runner.kill_when(proc, lambda d: count(d, b'"type":"stop"') == 1
                         and any(p.name.startswith("session.h5.tmp-") for p in tmp_path.iterdir()))
        killed()
        assert not session.exists()
        # 6. resumed in-process to completion; the half-written file is cleaned up
        assert volmap(*run_args(world, plan, session, "--resume")) == 0
        assert not any(p.name.startswith("session.h5.tmp-") for p in tmp_path.iterdir())
    finally:
        runner.close()

    final = journal.read_bytes()
    for snapshot in snapshots:  # every acknowledged record is in the final journal, unchanged
        assert final.startswith(snapshot)
    assert len(set(snapshots)) == len(snapshots)  # every run added to the journal
    records = read_journal(journal)
    assert not records.torn
    measured = [r["key"] for r in records if r["type"] == "reading"]
    assert sorted(measured) == sorted(keys)  # every stop exactly once, none measured twice

    resumes = events(journal, "resume")
    assert len(resumes) == 5
    assert sum("torn" in e["message"] for e in resumes) == 1
    stops = [r["status"] for r in records if r["type"] == "stop"]
    assert stops == ["finished", "finished"]  # the killed build's run, and the last one

    stored = read_session(session)
    ref = read_session(reference["session"])
    columns = ["key", "station", "point", "offset", "x", "y", "z", "tx", "ty", "tz"]

    def observation_set(s) -> list[tuple]:
        return sorted(map(tuple, s.observations[columns].itertuples(index=False)))

    assert observation_set(stored) == observation_set(ref)
    assert sum(stored.events["kind"] == "resume") == 5
    # a station that was interrupted continues in a new dead-path segment
    segments = Counter(stored.observations["segment"])
    assert {"S1.2", "S3.2"} <= set(segments)
    assert set(session_to_table(stored).frame["station"]) == {f"S{k}" for k in range(1, 6)}

    # both sessions solve to the same corrections within their uncertainty
    a, b = solve(session, capsys), solve(reference["session"], capsys)
    assert a["point"] == b["point"]
    diff = remove_rigid_motion(a["correction"] - b["correction"], a["nominal"])
    normalized = diff / np.hypot(a["u"], b["u"])
    assert np.abs(normalized).max() < 4.0, np.abs(normalized).max()


# --------------------------------------------------------------------------- re-segmented sessions


def resegmented(reference, folder: Path, segment_of: Callable[[dict], str | None]) -> Path:
    """The reference session again, with some readings moved into a further dead-path segment
    (what a re-home after a beam break, or a resume, makes); the distances stay consistent."""
    records = read_journal(reference["journal"])
    for r in records:
        if r["type"] == "reading":
            r["segment"] = segment_of(r) or r["segment"]
    out = folder / "session.h5"
    build_session(records, out, reference["plan"].with_name("machine.toml").read_text(),
                  reference["plan"].read_text())
    return out


def solved_stations(session: Path) -> tuple[dict, dict]:
    """The stored /results/solve summary and the stations table by segment id."""
    import json

    stored = read_session(session).results["solve"]
    st = stored.arrays["stations"]
    by_segment = {seg: {k: v[i] for k, v in st.items()} for i, seg in enumerate(st["segment"])}
    return json.loads(stored.attrs["summary_json"]), by_segment


# Two estimates a, b of one dead path differ by less than 3.29 (u_a + u_b) with probability
# ≥ 99.9 % whatever their correlation (sd(a − b) ≤ u_a + u_b; |N(0, 1)| > 3.29 has 0.1 %).
K_DEAD = 3.29


def test_solve_one_reading_segment(reference, tmp_path: Path, capsys) -> None:
    """Segment S1 keeps only its first reading (S1/P1-01), the rest of S1 is S1.2: the solver
    leaves S1 out with a warning naming it, the reading and the point, and S1.2 gets the dead
    path the reference solve finds for S1 (the same readings, one home)."""
    session = resegmented(reference, tmp_path, lambda r: "S1.2" if r["station"] == "S1" and
                          r["key"] != "S1/P1-01:1" else None)
    assert volmap("solve", session) == 0
    out, _ = capsys.readouterr()
    summary, stations = solved_stations(session)
    warning = ("segment S1 has one reading (line 1, point P1-01): its dead path absorbs it, "
               "so it is left out")
    assert warning in summary["warnings"]
    assert "warning: segment S1 has one reading" in out
    assert summary["segments"] == 5 and summary["observations"] == 5 * 24 - 1
    assert set(stations) == {"S1.2", "S2", "S3", "S4", "S5"}  # S1 left out
    assert stations["S1.2"]["station"] == "S1"
    assert volmap("solve", reference["session"], "--force") == 0
    capsys.readouterr()
    ref_summary, ref_stations = solved_stations(reference["session"])
    assert ref_summary["segments"] == 5 and not any("one reading" in w
                                                    for w in ref_summary["warnings"])
    a, b = stations["S1.2"], ref_stations["S1"]
    assert 0 < a["u_dead_path"] < 0.01 and 0 < b["u_dead_path"] < 0.01
    assert abs(a["dead_path"] - b["dead_path"]) < K_DEAD * (a["u_dead_path"] + b["u_dead_path"])


def test_solve_station_split_at_the_plane_change(reference, tmp_path: Path, capsys) -> None:
    """S3's second plane in a segment of its own: a new dead path S3.2 is estimated beside S3;
    both are one home's dead path (the readings are the same), so they agree within their u."""
    session = resegmented(reference, tmp_path, lambda r: "S3.2" if r["station"] == "S3" and
                          r["point"].startswith("P2-") else None)
    assert volmap("solve", session) == 0
    capsys.readouterr()
    summary, stations = solved_stations(session)
    assert summary["segments"] == 6 and summary["observations"] == 5 * 24
    assert not any("one reading" in w for w in summary["warnings"])
    assert set(stations) == {"S1", "S2", "S3", "S3.2", "S4", "S5"}
    a, b = stations["S3"], stations["S3.2"]
    assert a["station"] == b["station"] == "S3"
    assert [a[c] for c in "XYZ"] == [b[c] for c in "XYZ"]  # one station position
    assert 0 < a["u_dead_path"] < 0.01 and 0 < b["u_dead_path"] < 0.01
    assert abs(a["dead_path"] - b["dead_path"]) < K_DEAD * (a["u_dead_path"] + b["u_dead_path"])
