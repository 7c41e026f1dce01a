"""``volmap run`` interrupted during a move: the machine is stopped, the session is built.

Review 2, findings 18 and 7: Ctrl-C during a move ended ``volmap run`` and left the simulated
machine driving on to its target for seconds after volmap had gone; and the session file was
not rebuilt, so ``report``/``export`` read an older state without a word.

The simulated world runs in this process at real time (time scale 1, 200 mm/s), so a move
between the plan's points takes ~3 s; the run is a separate ``python -m app.cli run`` process on
a real pseudo-terminal (Ctrl-C is the terminal's ^C, which the pty turns into SIGINT for the
run), or is sent SIGTERM. Truth: the World's machine state and position, read directly.
"""

from __future__ import annotations

import math
import re
import signal
from pathlib import Path

import numpy as np
import pytest
from helpers_pty import Terminal
from test_pty_run import POINTS, STOPS, events, run_args, setup

from app.journal import Journal, read_journal
from app.session import read_session
from drivers.base import MachineState
from drivers.sim.world import World


@pytest.fixture
def slow_world():
    """A World whose moves take seconds: real time, 200 mm/s."""
    w = World(time_scale=1.0, max_feed=200.0, seed=1)
    w.start()
    try:
        yield w
    finally:
        w.stop()


def readings(session: Path) -> list[dict]:
    path = Journal.journal_path(session)
    return [r for r in read_journal(path) if r["type"] == "reading"] if path.exists() else []


@pytest.mark.parametrize("how", ["Ctrl-C", "SIGTERM"])
def test_an_interrupt_during_a_move_stops_the_machine_and_builds_the_session(
        slow_world: World, tmp_path: Path, wait_until, how: str) -> None:
    plan = setup(tmp_path)
    session = tmp_path / "s.h5"
    machine = slow_world.machine
    term = Terminal(run_args(slow_world, plan, session, "--yes"))
    try:
        # the first reading taken, the machine on its way to the second point (~600 mm, ~3 s)
        wait_until(lambda: len(readings(session)) == 1 and machine.state == MachineState.MOVING,
                   "the move after the first reading", timeout=60)
        before = machine.position
        if how == "Ctrl-C":
            term.child.sendintr()  # the terminal's ^C
        else:
            term.child.kill(signal.SIGTERM)
        term.wait_for(r"volmap run: interrupted")
        status = term.exit_status()
    finally:
        term.close()
    assert status == 130, term.seen
    # stopped at once, short of the target: without the stop the machine drives on for ~3 s
    wait_until(lambda: machine.state != MachineState.MOVING, "the machine to stop", timeout=1.0)
    target = np.array(POINTS[1])
    stopped_at = machine.position
    assert math.dist(stopped_at, target) > 100.0, (before, stopped_at)
    assert machine.state == MachineState.IN_POSITION
    word = "Ctrl-C" if how == "Ctrl-C" else "SIGTERM"
    said = [e["message"] for e in events(session, "interruption")]
    # the interrupted exchange may have left the link mid-transaction: then the stop is sent
    # on a new connection (both say it was sent; the machine's state above is the proof)
    assert len(said) == 1 and re.fullmatch(
        rf"stopped by the operator \({word}\); machine stop sent( \(on a new connection\))?",
        said[0]), said
    records = read_journal(Journal.journal_path(session))
    assert records[-1]["type"] == "stop" and records[-1]["status"] == "interrupted"
    # the session is built from the journal: its one reading, the interruption among its events
    stored = read_session(session)
    assert len(stored.observations) == len(readings(session)) == 1
    assert "interruption" in set(stored.events["kind"])
    shown = " ".join(term.seen.split())
    assert re.search(r"interrupted: 1 reading \(0 stops skipped, " + str(STOPS - 1)
                     + r" left to measure\) in \S*s\.h5", shown), shown
    assert "--resume` continues" in shown, shown

    if how != "Ctrl-C":
        return
    # and --resume picks up where it stopped, to the end of the plan: at the machine file's
    # 250 mm/s, and 100 times real time (the rest of the plan ~0.1 s, not ~12 s: the
    # interruption above needed a slow move, the resume does not)
    machine.max_feed = 5000.0
    slow_world.clock.set_scale(100.0)
    term = Terminal(run_args(slow_world, plan, session, "--yes", "--resume"))
    try:
        term.wait_for(r"volmap run: finished")
        assert term.exit_status() == 0, term.seen
    finally:
        term.close()
    assert len(read_session(session).observations) == STOPS
