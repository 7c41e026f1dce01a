"""A stop whose readings all exceed the plan's ``std_limit_mm`` (review 4, finding 4): it was
re-measured twice and then journaled like a good reading; a run in which every reading failed
the limit said "finished … (0 stops skipped)", exit 0. Now the last attempt raises a fault, so
the technician's menu (attended) or the unattended policy (retry, then defer) applies, nothing
above the limit is journaled as a reading, and the finished line counts such stops. Against
the simulators (:class:`~drivers.sim.world.World`): the "vibrating stand" is the simulated
tracker's per-sample noise (``sigma_sample``) raised to 10 µm, 5 samples a reading.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from helpers_pty import Terminal

from app.journal import Journal, read_journal
from drivers.sim.world import World
from tests.test_run import SMALL, TIME_SCALE, attended_args, run_args, volmap, write_plan
from tests.test_traceability import visible

SHAKING_MM = 0.010  # per-sample noise of the vibrating stand, mm (the limit is 2 µm)


def plan_of(folder: Path) -> Path:
    plan = write_plan(folder, **SMALL)  # 2 stations × 8 stops
    text = plan.read_text(encoding="utf-8").replace(
        "samples = 1\n", "samples = 5\nstd_limit_mm = 0.002\n"
    )
    assert "std_limit_mm = 0.002" in text
    plan.write_text(text, encoding="utf-8")
    return plan


@pytest.fixture
def world():
    w = World(time_scale=TIME_SCALE, seed=1)
    w.start()
    try:
        yield w
    finally:
        w.stop()


def test_attended_the_technician_chooses(world: World, tmp_path: Path) -> None:
    plan, session = plan_of(tmp_path), tmp_path / "s.h5"
    calm = world.tracker.sigma_sample
    assert calm * 10 < 0.002  # the simulator's own noise passes the limit
    term = Terminal(attended_args(world, plan, session))
    try:
        for station, answer in (("S1", "r"), ("S2", "s")):
            term.wait_for(rf"place the tracker at station {station}.*press Enter")
            term.answer("")
            term.wait_for(r"mount the reflector for offset T1.*press Enter")
            world.tracker.sigma_sample = SHAKING_MM
            term.answer("")
            screen = term.wait_for(r"choice \[r/h/s/q, \? = list\]:")
            world.tracker.sigma_sample = calm  # the stand steadied
            assert re.search(
                r"paused: StdAboveLimit during measure: sample std \d+(\.\d+)? µm "
                r"above the plan's std_limit_mm \(2 µm\) after 3 readings",
                " ".join(screen.split()),
            ), screen
            assert f"(stop {station}/P1-01:1)" in screen
            term.answer(answer)
        term.wait_for(r"volmap run: finished")
        status = term.exit_status()
    finally:
        term.close()
    assert status == 0, term.seen
    shown = " ".join(term.seen.split())
    assert re.search(
        r"finished: 15 readings \(1 stop skipped, 1 fault recovered, 2 stops above "
        r"std_limit_mm \(those readings not kept\)\)",
        shown,
    ), shown
    records = read_journal(Journal.journal_path(session))
    readings = [r for r in records if r["type"] == "reading"]
    assert len(readings) == 15 and all(r["std"] <= 0.002 for r in readings)
    assert "S2/P1-01:1" not in {r["key"] for r in readings}
    limits = [r for r in records if r.get("kind") == "std_limit"]
    assert [r["key"] for r in limits] == ["S1/P1-01:1", "S2/P1-01:1"]
    assert all(r["std"] > 0.002 for r in limits)
    # the report's setup states the limit and the count
    assert volmap("report", session, "-o", tmp_path / "r.html") == 0
    text = visible((tmp_path / "r.html").read_text(encoding="utf-8"))
    assert "sample std limit (std_limit_mm), µm 2.000" in text, text[:3000]
    assert "stops above it after the re-measures (readings not kept) 2" in text


def test_unattended_the_policy_retries_then_defers(world: World, tmp_path: Path, capsys) -> None:
    """Every reading above the limit (the review's case): nothing is journaled as a reading, the
    stops are deferred after the policy's retries (and tried once more at the end of their
    reflector block), and ten deferrals in a row abort the run."""
    plan, session = plan_of(tmp_path), tmp_path / "s.h5"
    world.tracker.sigma_sample = SHAKING_MM
    code = volmap(*run_args(world, plan, session))
    out, err = capsys.readouterr()
    assert code == 1, (out, err)
    records = read_journal(Journal.journal_path(session))
    assert not [r for r in records if r["type"] == "reading"]
    over = {r["key"] for r in records if r.get("kind") == "std_limit"}
    defers = [r["key"] for r in records if r.get("kind") == "defer"]
    assert len(defers) == 9 and set(defers) <= over  # the tenth aborts
    assert over == {f"S1/P{p}:1" for p in ("1-01", "1-02", "1-03", "1-04", "2-01", "2-02",
                                           "2-03", "2-04")}, over  # S1's 8 stops
    assert (
        f"aborted: 0 readings (0 stops skipped, {len(over)} stops above std_limit_mm (those "
        "readings not kept)" in out
    ), out
    assert "10 stops in a row could not be measured" in " ".join(err.split()), err
