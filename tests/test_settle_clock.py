"""Settle times are waited on the machine's clock (procedures/clock.py).

Truth: against ``volmap sim --time-scale N`` a plan's ``settle_s`` is ``settle_s`` of simulated
time and ``settle_s / N`` of host time; against a real machine it is ``settle_s`` real seconds.
No test asserts a wall-clock time: the host sleeps are counted through a wrapper
(``procedures.clock._host_sleep``) or replaced by a fake clock advanced by hand.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from test_engine import FakeMachine, FakeTracker, MemoryJournal, plan
from test_run import run_args, volmap, write_plan

from app.journal import read_journal
from drivers.serial_tracker import TrackerError
from drivers.sim.clock import SimClock
from drivers.sim.tracker_sim import TrackerModel
from drivers.sim.world import World
from procedures import clock as run_clocks
from procedures.clock import HostClock, SimulatorClock, run_clock
from procedures.engine import RunEngine, State


class HandClock:
    """A host clock advanced only by its own sleep, s."""

    def __init__(self) -> None:
        self.t = 1000.0
        self.asked: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.asked.append(seconds)
        self.t += seconds


def sim_query(scale: float, host: HandClock):
    """``SIM:CLOCK?`` of a tracker simulator whose world clock runs on ``host``."""
    model = TrackerModel(lambda: None, clock=SimClock(scale, source=host))
    return lambda text: model._dispatch(text)


def test_simulator_clock_waits_simulated_seconds(monkeypatch) -> None:
    host = HandClock()
    monkeypatch.setattr(run_clocks, "_host_sleep", host.sleep)
    clock = SimulatorClock(sim_query(1e4, host))
    assert clock.scale == 1e4 and "10000 simulated seconds" in clock.describe()
    t0 = clock.now()
    clock.sleep(600.0)  # a 10 min settle: 60 ms of host time
    assert clock.now() - t0 == pytest.approx(600.0, rel=1e-9)
    assert host.asked == [pytest.approx(0.06, rel=1e-9)]
    clock.sleep(0.0)
    assert len(host.asked) == 1


def test_simulator_clock_sleeps_again_when_the_host_wakes_early(monkeypatch) -> None:
    host = HandClock()

    def early(seconds: float) -> None:  # the host wakes after half of what was asked
        host.asked.append(seconds)
        host.t += seconds / 2

    monkeypatch.setattr(run_clocks, "_host_sleep", early)
    clock = SimulatorClock(sim_query(100.0, host))
    t0 = clock.now()
    clock.sleep(2.0)
    assert clock.now() - t0 >= 2.0 - 1e-9  # never short of the settle
    assert host.asked[0] == pytest.approx(0.02) and len(host.asked) > 1
    # halving converges only in the limit: the floor ends it after a bounded number of sleeps
    assert len(host.asked) <= 1 + 0.02 / run_clocks.MIN_HOST_SLEEP_S


def test_real_machines_wait_real_seconds() -> None:
    # a real tracker answers ERR 30 to SIM:CLOCK?; LinuxCNC and manual machines are real
    class RealTracker:
        def query(self, text: str) -> str:
            raise TrackerError(30, f"unknown command {text.split()[0]}")

    assert run_clock(RealTracker(), "modbus://10.0.0.5:502").kind == "host"
    assert run_clock(object(), "modbus://10.0.0.5:502").kind == "host"  # no query at all
    host = HandClock()
    simulated = type("T", (), {"query": staticmethod(sim_query(1e4, host))})()
    assert run_clock(simulated, "modbus://127.0.0.1:1502").kind == "simulator"
    assert run_clock(simulated, "linuxcnc://").kind == "host"
    assert run_clock(simulated, "manual").kind == "host"


def test_engine_waits_settle_s_on_a_real_time_clock_and_journals_it() -> None:
    host = HandClock()
    clock = HostClock(now=host, sleep=host.sleep)
    m, j = FakeMachine(), MemoryJournal()
    e = RunEngine(m, FakeTracker(m), j, decide=lambda fault: None, prompt=lambda text: None,
                  sleep=clock.sleep, clock=clock.now)
    assert e.run(plan(points=3)) is State.FINISHED
    assert host.asked == [0.1] * 6  # the plan's settle_s, in real seconds, at every stop
    assert [r["settle_s"] for r in j.of("reading")] == [pytest.approx(0.1)] * 6


def test_a_zero_settle_reads_no_clock_and_journals_zero() -> None:
    # against volmap sim every clock read is a SIM:CLOCK? round trip to the tracker: a plan
    # that settles 0 s (the demo's) must not pay two of them per stop for a wait of nothing
    host = HandClock()
    reads: list[float] = []

    def now() -> float:
        reads.append(host.t)
        return host.t

    m, j = FakeMachine(), MemoryJournal()
    e = RunEngine(m, FakeTracker(m), j, decide=lambda fault: None, prompt=lambda text: None,
                  sleep=host.sleep, clock=now)
    msgs = [msg if msg.command != "settle" else type(msg)("settle", {**msg.args, "seconds": 0.0})
            for msg in plan(points=3)]
    assert e.run(msgs) is State.FINISHED
    assert reads == [] and host.asked == []
    assert [r["settle_s"] for r in j.of("reading")] == [0.0] * 6


SCALE = 1e5
SETTLE_S = 600.0  # 10 min per stop: 20 h of simulated settling for the 120 stops


def test_run_against_a_fast_simulator_settles_in_simulated_time(tmp_path: Path,
                                                                  monkeypatch) -> None:
    planned = write_plan(tmp_path)
    plan_path = tmp_path / "settle.toml"
    plan_path.write_text(planned.read_text(encoding="utf-8").replace(
        "settle_s = 0.0", f"settle_s = {SETTLE_S}"), encoding="utf-8")
    asked: list[float] = []
    real_sleep = run_clocks._host_sleep

    def counted(seconds: float) -> None:
        asked.append(seconds)
        real_sleep(seconds)

    monkeypatch.setattr(run_clocks, "_host_sleep", counted)
    session = tmp_path / "s.h5"
    with World(seed=1, time_scale=SCALE) as world:
        assert volmap(*run_args(world, plan_path, session)) == 0
        simulated = world.clock.now()
    records = read_journal(Path(f"{session}.journal"))
    readings = [r for r in records if r["type"] == "reading"]
    assert len(readings) == 120
    # every settle done in full on the simulator's clock (simulated seconds)
    assert min(r["settle_s"] for r in readings) >= SETTLE_S - 1e-6
    assert simulated >= 120 * SETTLE_S
    clocks = [r for r in records if r.get("kind") == "clock"]
    assert len(clocks) == 1 and "simulator" in clocks[0]["message"]
    # the host was asked for settle_s / N per stop (a few ms), not for settle_s: the run did
    # not wait 20 h; a second, shorter sleep per stop is allowed where the host woke early
    assert max(asked) <= SETTLE_S / SCALE * (1 + 1e-9)
    assert sum(asked) <= 2 * 120 * SETTLE_S / SCALE


POLL_SCALE = 100.0


def test_a_run_polls_a_fast_simulator_no_longer_than_its_moves_take(tmp_path: Path,
                                                                      monkeypatch) -> None:
    """Against ``volmap sim --time-scale N`` a move of L mm at the feed takes L / feed / N host
    seconds: the run gives the machine driver N (from ``SIM:CLOCK?``), so that its status polls
    wait the time still to go in host seconds (test_sim_clock.py holds poll_delay's
    arithmetic); before, the doubling waits, capped at the time to go in the machine's
    seconds, overshot arrivals by up to half a move (a 540-stop run at N = 100: 36.7 s, 8.4 s
    of it the moves). The polls' waits in all are at most Σ L / feed / N plus the floor
    (MIN_POLL) per poll."""
    from drivers.modbus_machine import MIN_POLL, ModbusMachine

    waits: list[float] = []
    moves: list[float] = []
    real_delay, real_move = ModbusMachine.poll_delay, ModbusMachine.move_to

    def poll_delay(self, polls, position, target):
        waits.append(real_delay(self, polls, position, target))
        return waits[-1]

    def move_to(self, x, y, z, timeout):
        start = self.status().position
        moves.append(math.dist(start, (x, y, z)) / self.feed / POLL_SCALE)
        assert self.time_scale == POLL_SCALE
        return real_move(self, x, y, z, timeout)

    monkeypatch.setattr(ModbusMachine, "poll_delay", poll_delay)
    monkeypatch.setattr(ModbusMachine, "move_to", move_to)
    plan_path = write_plan(tmp_path)
    with World(seed=1, time_scale=POLL_SCALE) as world:
        assert volmap(*run_args(world, plan_path, tmp_path / "s.h5")) == 0
    assert len(moves) == 120 and sum(moves) > 0.5  # host seconds of moving
    assert sum(waits) <= sum(moves) + len(waits) * MIN_POLL + 1e-9
