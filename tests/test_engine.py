"""The run engine: state machine, journaling, fault choices, resume; fakes and the simulators."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from drivers.base import BeamBroken, DeviceTimeout, DriverError, EStop, TrackerReading
from procedures.engine import Choice, RunEngine, State
from procedures.messages import Msg


class MemoryJournal:
    def __init__(self) -> None:
        self.records: list[dict] = []

    def append(self, record: dict) -> int:
        self.records.append(dict(record))
        return len(self.records)

    def of(self, kind: str) -> list[dict]:
        return [r for r in self.records if r["type"] == kind]


class FakeMachine:
    def __init__(self, faults: dict[int, Exception] | None = None) -> None:
        self.moves: list[tuple] = []
        self.faults = faults or {}
        self.stops = 0
        self.calls = 0

    def move_to(self, x, y, z, timeout):
        self.calls += 1
        if self.calls in self.faults:
            raise self.faults[self.calls]
        self.moves.append((x, y, z))

    def stop(self):
        self.stops += 1


class FakeTracker:
    def __init__(self, machine: FakeMachine, faults: dict[int, Exception] | None = None,
                 std: list[float] | None = None) -> None:
        self.machine, self.faults, self.std = machine, faults or {}, list(std or [])
        self.homes = 0
        self.calls = 0

    def home(self):
        self.homes += 1

    def measure(self, samples):
        self.calls += 1
        if self.calls in self.faults:
            raise self.faults[self.calls]
        x, y, z = self.machine.moves[-1]
        std = self.std.pop(0) if self.std else 1e-5
        return TrackerReading(math.hypot(x, y, z), math.nan, math.nan, std, samples, 20.0,
                              101325.0, 45.0, 0.0)


def plan(stations=("S1", "S2"), points=3) -> list[Msg]:
    msgs = []
    for s in stations:
        msgs += [Msg("open_station", {"station": s}), Msg("home", {})]
        for p in range(points):
            key = f"{s}/P{p}"
            xyz = {"x": 100.0 * p, "y": 10.0, "z": -5.0}
            msgs += [Msg("move", {"key": key, **xyz}), Msg("settle", {"key": key, "seconds": 0.1}),
                     Msg("measure", {"key": key, "point": f"P{p}", "samples": 3, **xyz}),
                     Msg("checkpoint", {"key": key})]
        msgs.append(Msg("close_station", {"station": s}))
    return msgs


def engine(machine, tracker, journal, choices=(), completed=None, **kw) -> RunEngine:
    answers = list(choices)
    return RunEngine(machine, tracker, journal, decide=lambda fault: answers.pop(0),
                     prompt=lambda text: None, sleep=lambda s: None, completed=completed, **kw)


def test_uninterrupted_run_journals_every_reading() -> None:
    m = FakeMachine()
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j)
    assert e.run(plan()) is State.FINISHED
    readings = j.of("reading")
    assert [r["key"] for r in readings] == [f"{s}/P{p}" for s in ("S1", "S2") for p in range(3)]
    assert {r["segment"] for r in readings} == {"S1", "S2"}
    assert len(j.of("station_begin")) == len(j.of("station_end")) == 2
    assert e.progress.stops_done == 6


def test_beam_break_retry_rehomes_and_starts_a_new_segment() -> None:
    m = FakeMachine()
    t = FakeTracker(m, faults={2: BeamBroken("beam broken")})
    j = MemoryJournal()
    e = engine(m, t, j, choices=[Choice.RETRY])
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    readings = j.of("reading")
    assert [r["key"] for r in readings] == ["S1/P0", "S1/P1", "S1/P2"]
    assert [r["segment"] for r in readings] == ["S1", "S1.2", "S1.2"]
    assert t.homes == 2 and m.stops == 1
    kinds = [r["kind"] for r in j.of("event")]
    assert "interruption" in kinds and kinds.count("home") == 2
    # the interrupted stop was moved to again before it was measured
    assert m.moves[1] == m.moves[2] == (100.0, 10.0, -5.0)


def test_skip_records_the_point_and_goes_on() -> None:
    m = FakeMachine(faults={2: DeviceTimeout("no answer")})
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.SKIP])
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [r["key"] for r in j.of("reading")] == ["S1/P0", "S1/P2"]
    skips = [r for r in j.of("event") if r["kind"] == "skip"]
    assert skips[0]["key"] == "S1/P1"


def test_a_technicians_skip_is_final_a_deferred_stop_is_tried_again_before_the_station_ends(
) -> None:
    """A deferred stop is measured again at the end of its reflector block, before the tracker
    leaves the station (its reading is journaled before ``station_end``); a skip is final."""
    m = FakeMachine(faults={1: DeviceTimeout("no answer"), 2: DeviceTimeout("no answer")})
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.SKIP, Choice.DEFER])
    assert e.run(plan(stations=("S1", "S2"))) is State.FINISHED
    assert [r["key"] for r in j.of("reading")] == ["S1/P2", "S1/P1"] + [f"S2/P{p}"
                                                                      for p in range(3)]
    assert e.skipped == ["S1/P0"] and e.deferred == []
    order = [(r["type"], r.get("kind"), r.get("key") or r.get("station")) for r in j.records
             if r["type"] in ("reading", "station_end") or r.get("kind") in ("defer", "skip",
                                                                            "retry_deferred")]
    assert order[:6] == [("event", "skip", "S1/P0"), ("event", "defer", "S1/P1"),
                         ("reading", None, "S1/P2"), ("event", "retry_deferred", "S1/P1"),
                         ("reading", None, "S1/P1"), ("station_end", None, "S1")]
    assert e.progress.stops_done == 6  # the retried stop counted once
    assert m.moves[-4] == (100.0, 10.0, -5.0)  # moved back to P1 for the retry


def test_a_stop_deferred_again_at_the_retry_stays_deferred_and_a_resume_measures_it() -> None:
    from app.journal import completed_keys

    # move 2 (P1) fails, move 3 (P2) passes, move 4 (P1 again, the retry) fails
    m = FakeMachine(faults={2: DeviceTimeout("no answer"), 4: DeviceTimeout("no answer")})
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.DEFER, Choice.DEFER])
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [r["key"] for r in j.of("reading")] == ["S1/P0", "S1/P2"]
    assert e.deferred == ["S1/P1"] and m.calls == 4  # tried once more, not again and again
    kinds = [r["kind"] for r in j.of("event") if r.get("key") == "S1/P1"]
    assert kinds == ["interruption", "choice", "defer", "retry_deferred", "interruption",
                     "choice", "defer"]
    assert j.records[-1]["type"] == "station_end" and e.progress.stops_done == 3
    done = completed_keys(j.records)
    assert done == {"S1/P0", "S1/P2"}  # the deferred stop is not done
    m2 = FakeMachine()  # a resume at the same station (the run never left it)
    j2 = MemoryJournal()
    assert engine(m2, FakeTracker(m2), j2, completed=done).run(plan(stations=("S1",))) \
        is State.FINISHED
    assert [r["key"] for r in j2.of("reading")] == ["S1/P1"]


def test_a_deferred_stop_is_tried_again_before_the_next_reflector_is_mounted() -> None:
    """With two reflector offsets at a station, a stop of the first is retried before the
    prompt to mount the second: the reflector of its retry is the one of its plan."""
    msgs = [Msg("open_station", {"station": "S1"})]
    for offset in ("T1", "T2"):
        msgs += [Msg("prompt", {"text": f"mount the reflector for offset {offset}"}),
                 Msg("home", {})]
        for p in range(2):
            key, xyz = f"S1/P{p}@{offset}", {"x": 100.0 * p, "y": 10.0, "z": -5.0}
            msgs += [Msg("move", {"key": key, **xyz}),
                     Msg("measure", {"key": key, "point": f"P{p}", **xyz}),
                     Msg("checkpoint", {"key": key})]
    msgs.append(Msg("close_station", {"station": "S1"}))
    m = FakeMachine(faults={1: DeviceTimeout("no answer")})
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.DEFER])
    assert e.run(msgs) is State.FINISHED
    order = [r.get("key") or r["message"] for r in j.records
             if r["type"] == "reading" or r.get("kind") == "prompt"]
    assert order == ["mount the reflector for offset T1", "S1/P1@T1", "S1/P0@T1",
                     "mount the reflector for offset T2", "S1/P0@T2", "S1/P1@T2"]


def test_defer_of_a_step_outside_any_stop_aborts_with_the_reason() -> None:
    m = FakeMachine()
    t = FakeTracker(m)
    t.home = lambda: (_ for _ in ()).throw(DeviceTimeout("tracker silent"))  # type: ignore
    j = MemoryJournal()
    e = engine(m, t, j, choices=[Choice.DEFER])
    assert e.run(plan(stations=("S1",))) is State.ABORTED
    assert "DeviceTimeout during home: tracker silent" in (e.abort_reason or "")
    assert [r["message"] for r in j.of("event") if r["kind"] == "choice"] == ["abort"]


def test_abort_stops_the_machine_and_ends_aborted() -> None:
    m = FakeMachine(faults={3: EStop("e-stop", code=0)})
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.ABORT])
    assert e.run(plan()) is State.ABORTED
    assert len(j.of("reading")) == 2 and m.stops >= 1


def test_resume_measures_nothing_twice() -> None:
    m = FakeMachine()
    j = MemoryJournal()
    done = {"S1/P0", "S1/P1", "S1/P2", "S2/P0"}
    e = engine(m, FakeTracker(m), j, completed=done)
    assert e.run(plan()) is State.FINISHED
    assert [r["key"] for r in j.of("reading")] == ["S2/P1", "S2/P2"]
    assert len(m.moves) == 2


def test_noisy_reading_is_measured_again() -> None:
    m = FakeMachine()
    t = FakeTracker(m, std=[0.01, 0.02, 1e-5])
    j = MemoryJournal()
    e = engine(m, t, j, std_limit_mm=0.001)
    e.run(plan(stations=("S1",), points=1))
    assert t.calls == 3
    assert j.of("reading")[0]["std"] == 1e-5
    assert sum(r["kind"] == "remeasure" for r in j.of("event")) == 2


def test_illegal_transition_is_refused() -> None:
    m = FakeMachine()
    e = engine(m, FakeTracker(m), MemoryJournal())
    e.run(plan(stations=("S1",), points=1))
    with pytest.raises(RuntimeError, match="finished"):
        e.run(plan(stations=("S1",), points=1))


def test_engine_against_the_simulators() -> None:
    from drivers.modbus_machine import ModbusMachine
    from drivers.serial_tracker import SerialTracker
    from drivers.sim.world import World

    with World(seed=3, faults={}, time_scale=100.0) as world:  # moves in simulated time
        addr = world.addresses
        machine = ModbusMachine(*addr.machine, travel=world.travel, feed=400.0)
        tracker = SerialTracker(addr.tracker_url)
        machine.connect()
        tracker.connect()
        try:
            j = MemoryJournal()
            points = [(200.0, 300.0, -200.0), (500.0, 300.0, -250.0), (500.0, 600.0, -400.0)]
            msgs = [Msg("open_station", {"station": "S1"}), Msg("home", {})]
            for k, (x, y, z) in enumerate(points):
                key = f"S1/P{k}"
                msgs += [Msg("move", {"key": key, "x": x, "y": y, "z": z}),
                         Msg("measure", {"key": key, "point": f"P{k}", "samples": 5,
                                         "x": x, "y": y, "z": z}),
                         Msg("checkpoint", {"key": key})]
            e = RunEngine(machine, tracker, j, decide=lambda f: Choice.ABORT,
                          prompt=lambda text: None)
            assert e.run(msgs) is State.FINISHED
            readings = j.of("reading")
            truth = np.array([world.true_range(p) for p in points])
            measured = np.array([r["distance"] for r in readings])
            # relative to HOME: differences between stops are what the interferometer knows
            np.testing.assert_allclose(np.diff(measured), np.diff(truth), atol=2e-3)
        finally:
            machine.close()
            tracker.close()


def test_the_plan_is_consumed_one_stop_at_a_time() -> None:
    """A generator plan with the totals given is never listed: when a stop's reading is
    journaled, the generator has yielded that stop and at most the first message of the next
    (groupby's look-ahead), so a plan of any length runs in constant memory."""
    machine = FakeMachine()
    journal = MemoryJournal()
    messages = plan(stations=("S1",), points=50)
    yielded = [0]

    def lazy():
        for m in messages:
            yielded[0] += 1
            yield m

    appended = journal.append
    seen_at_reading: list[int] = []

    def spy(record: dict) -> int:
        if record["type"] == "reading":
            seen_at_reading.append(yielded[0])
        return appended(record)

    journal.append = spy  # type: ignore[method-assign]
    e = engine(machine, FakeTracker(machine), journal)
    assert e.run(lazy(), stops_total=50, stations_total=1) is State.FINISHED
    assert len(journal.of("reading")) == 50
    # stop k (0-based) ends at message 2 + 4 (k + 1); one look-ahead message at most
    for k, seen in enumerate(seen_at_reading):
        assert seen <= 2 + 4 * (k + 1) + 1, (k, seen)


# ------------------------------------------------ review 6: the engine's survivors (EG6-EG11)


class ResettableMachine(FakeMachine):
    """A machine with the reset command; ``after_reset``: the state each reset leaves."""

    def __init__(self, faults, after_reset) -> None:
        super().__init__(faults)
        self.after_reset = list(after_reset)
        self.resets = 0

    def reset(self):
        self.resets += 1
        return self.after_reset.pop(0)


def test_a_reset_that_leaves_the_e_stop_pressed_asks_again_and_the_run_goes_on() -> None:
    """Retry after a machine fault sends the reset; the e-stop is still pressed, so the reset
    reports ESTOP: an EStop fault asks the technician again (it crashed the engine with 'cannot
    go from paused to paused'; review 6, EG9), and the second retry's reset clears it."""
    from drivers.base import MachineFault, MachineState

    m = ResettableMachine({2: MachineFault("fault 5", code=5)},
                          [MachineState.ESTOP, MachineState.IN_POSITION])
    j = MemoryJournal()
    asked = []
    e = RunEngine(m, FakeTracker(m), j, decide=lambda f: asked.append(f) or Choice.RETRY,
                  prompt=lambda text: None, sleep=lambda s: None)
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [type(f.error).__name__ for f in asked] == ["MachineFault", "EStop"]
    assert "still in emergency stop after the reset" in str(asked[1].error)
    assert m.resets == 2 and [r["key"] for r in j.of("reading")] == ["S1/P0", "S1/P1", "S1/P2"]
    kinds = [r["kind"] for r in j.of("event")]
    assert kinds.count("reset") == 2 and kinds.count("interruption") == 2


def test_a_reset_that_leaves_the_fault_asks_again_with_its_code() -> None:
    """The reset reports FAULT (not cleared at the machine): a MachineFault with the first
    fault's code asks again (review 7 EN12); a re-home after a machine fault sends the reset
    too, before it homes (EN11)."""
    from drivers.base import MachineFault, MachineState

    m = ResettableMachine({2: MachineFault("fault 5", code=5)},
                          [MachineState.FAULT, MachineState.IN_POSITION])
    j = MemoryJournal()
    asked = []
    e = RunEngine(m, FakeTracker(m), j, decide=lambda f: asked.append(f) or Choice.REHOME,
                  prompt=lambda text: None, sleep=lambda s: None)
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [type(f.error).__name__ for f in asked] == ["MachineFault", "MachineFault"]
    assert "still in fault after the reset" in str(asked[1].error)
    assert asked[1].error.code == 5
    assert m.resets == 2 and [r["key"] for r in j.of("reading")] == ["S1/P0", "S1/P1", "S1/P2"]


def test_progress_counts_stations_and_rates_only_this_runs_stops() -> None:
    """stations_done goes up at each station's end (review 7 EN9); the time left of a resumed
    run is at the rate of the stops this run made (EN1): 50 done before, 10 in 100 s, 40 left:
    400 s."""
    from procedures.engine import Progress

    m = FakeMachine()
    seen = []
    e = engine(m, FakeTracker(m), MemoryJournal(),
               on_progress=lambda p: seen.append((p.stops_done, p.stations_done)))
    assert e.run(plan(stations=("S1", "S2", "S3"), points=2)) is State.FINISHED
    assert e.progress.stations_done == 3
    assert seen == [(0, 0), (1, 0), (2, 0), (3, 1), (4, 1), (5, 2), (6, 2)]  # 0: the totals
    p = Progress(stops_total=100, stops_done=60, stops_at_start=50, started=1000.0)
    assert p.time_left_at(1100.0) == pytest.approx(400.0)
    assert math.isnan(Progress(stops_total=100, stops_done=50, stops_at_start=50,
                               started=1000.0).time_left_at(1100.0))


def test_the_manual_trackers_plausibility_target_is_the_reflectors_nominal() -> None:
    """A tracker with ``expect`` (the manual tracker) is told where the reflector should be:
    the stop's machine position plus its tool offset, each axis (review 7 EN7)."""
    m = FakeMachine()
    t = FakeTracker(m)
    targets = []
    t.expect = lambda station, segment, rough, target: targets.append(target)
    msgs = [Msg("open_station", {"station": "S1"}), Msg("home", {}),
            Msg("move", {"key": "S1/P0", "x": 100.0, "y": 200.0, "z": -50.0}),
            Msg("measure", {"key": "S1/P0", "point": "P0", "samples": 1, "x": 100.0,
                            "y": 200.0, "z": -50.0, "tx": 1.0, "ty": -2.0, "tz": 30.0}),
            Msg("checkpoint", {"key": "S1/P0"}), Msg("close_station", {"station": "S1"})]
    assert engine(m, t, MemoryJournal()).run(msgs) is State.FINISHED
    assert targets == [(101.0, 198.0, -20.0)]


def test_a_reading_records_the_samples_the_tracker_averaged() -> None:
    """The plan asks 3 samples; a tracker that averaged 2 (a sample dropped) says so in its
    reply, and the journal keeps the tracker's count, not the plan's (review 7 EN8)."""
    m = FakeMachine()
    t = FakeTracker(m)
    real = t.measure
    t.measure = lambda samples: dataclasses.replace(real(samples), samples=samples - 1)
    j = MemoryJournal()
    assert engine(m, t, j).run(plan(stations=("S1",), points=2)) is State.FINISHED
    assert [r["samples"] for r in j.of("reading")] == [2, 2]


def test_a_rehome_that_fails_asks_again() -> None:
    """Re-home chosen after a beam break, and the home itself times out: asked again (the
    same paused state), then aborted by the technician with the home's reason."""
    m = FakeMachine()
    t = FakeTracker(m, faults={2: BeamBroken("beam broken")})
    homes = iter([None, DeviceTimeout("tracker silent")])

    def home():
        t.homes += 1
        error = next(homes, None)
        if error is not None:
            raise error

    t.home = home  # type: ignore[method-assign]
    j = MemoryJournal()
    e = engine(m, t, j, choices=[Choice.REHOME, Choice.ABORT])
    assert e.run(plan(stations=("S1",))) is State.ABORTED
    assert "DeviceTimeout during measure: tracker silent" in (e.abort_reason or "")


def test_settle_s_is_the_wait_the_clock_saw() -> None:
    """settle_s in a reading is the clock's time across the wait (a slow host sleeps longer
    than asked), not the plan's figure (review 6, EG6)."""
    now = [0.0]

    def sleep(s: float) -> None:
        now[0] += 1.5 * s  # the host overslept by half

    m = FakeMachine()
    j = MemoryJournal()
    e = RunEngine(m, FakeTracker(m), j, decide=lambda f: Choice.ABORT, prompt=lambda t: None,
                  sleep=sleep, clock=lambda: now[0])
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [r["settle_s"] for r in j.of("reading")] == pytest.approx([0.15] * 3, abs=1e-12)


def test_a_redo_measures_the_last_stop_again_then_this_one() -> None:
    """A fault that asks to redo the last stop (the manual tracker's ``r``): the previous stop
    is measured again, without a second checkpoint, then this stop (review 6, EG8)."""
    from drivers.base import DriverError

    class Redo(DriverError):
        redo_last = True

    m = FakeMachine()
    t = FakeTracker(m, faults={3: Redo("redo the last reading")})
    j = MemoryJournal()
    e = engine(m, t, j)
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [r["key"] for r in j.of("reading")] == ["S1/P0", "S1/P1", "S1/P1", "S1/P2"]
    assert [r["key"] for r in j.of("event") if r["kind"] == "redo"] == ["S1/P1"]
    assert e.progress.stops_done == 3  # the redone stop counted once


def test_a_stop_deferred_at_the_very_end_of_a_plan_is_tried_once_more() -> None:
    """A plan whose last message is a stop (no close_station after it): its deferred stop is
    still tried again before the run finishes (review 6, EG10)."""
    msgs = [m for m in plan(stations=("S1",)) if m.command != "close_station"]
    m = FakeMachine(faults={3: DeviceTimeout("no answer")})  # move 3: S1/P2, the last stop
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.DEFER])
    assert e.run(msgs) is State.FINISHED
    assert [r["key"] for r in j.of("reading")] == ["S1/P0", "S1/P1", "S1/P2"]
    assert e.deferred == [] and [r["key"] for r in j.of("event")
                                 if r["kind"] == "retry_deferred"] == ["S1/P2"]


def test_the_streak_counts_deferrals_in_a_row_only() -> None:
    """Fault.streak is the number of stops deferred since the last reading: a reading between
    two deferrals starts it again (the unattended policy aborts at DEFER_LIMIT in a row;
    review 6, EG11)."""
    m = FakeMachine(faults={1: DeviceTimeout("a"), 3: DeviceTimeout("b"), 4: DeviceTimeout("c")})
    j = MemoryJournal()
    seen = []
    e = RunEngine(m, FakeTracker(m), j, decide=lambda f: seen.append(f.streak) or Choice.DEFER,
                  prompt=lambda t: None, sleep=lambda s: None)
    e.run(plan(stations=("S1",), points=5))
    # P0 deferred (0 before), P1 read, P2 deferred (0), P3 deferred (1 in a row), ...
    assert seen[:3] == [0, 0, 1], seen


def test_a_redo_never_reaches_back_across_a_new_dead_path() -> None:
    """After a re-home the dead path is new: a redo asked for at the first stop after it has no
    last stop to redo (measuring P0 again would put a reading of the old segment in the new
    one); it is an ordinary fault, asked about (review 6, EG12)."""
    from drivers.base import DriverError

    class Redo(DriverError):
        redo_last = True

    m = FakeMachine()
    t = FakeTracker(m, faults={2: BeamBroken("beam broken"), 3: Redo("redo the last reading")})
    j = MemoryJournal()
    asked = []
    e = RunEngine(m, t, j, decide=lambda f: asked.append(f) or Choice.RETRY,
                  prompt=lambda text: None, sleep=lambda s: None)
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [type(f.error).__name__ for f in asked] == ["BeamBroken", "Redo"]
    assert not [r for r in j.of("event") if r["kind"] == "redo"]
    rows = j.of("reading")
    assert [(r["key"], r["segment"]) for r in rows] == [("S1/P0", "S1"), ("S1/P1", "S1.2"),
                                                        ("S1/P2", "S1.2")]


# ------------------------------------ issue 16: the engine's mutation survivors (mutmut run)


class Tracker1(FakeTracker):
    """A FakeTracker whose readings differ in every field (each one checked to its place)."""

    def measure(self, samples):
        self.calls += 1
        if self.calls in self.faults:
            raise self.faults[self.calls]
        std = self.std.pop(0) if self.std else 1e-5
        n = self.calls
        return TrackerReading(1000.0 + n, 10.0 + n, 90.0 + n, std, samples, 20.0 + n,
                              101000.0 + n, 40.0 + n, 1.7e9 + n)


def test_a_reading_record_holds_the_stop_and_the_reading_field_by_field() -> None:
    """Every field of the reading record from where it belongs: the measure message (key,
    point, offset, nominal, tool offset defaulting to 0), the station and segment, and the
    tracker's reading; the default samples is 1; settle_s only after a settle (once)."""
    m = FakeMachine()
    t = Tracker1(m)
    got = []
    orig = t.measure
    t.measure = lambda samples: got.append(samples) or orig(samples)  # type: ignore
    msgs = [Msg("open_station", {"station": "S7", "position": [1.0, 2.0, 3.0]}),
            Msg("home", {}),
            Msg("move", {"key": "S7/A", "x": 1.0, "y": 2.0, "z": 3.0}),
            Msg("settle", {"key": "S7/A", "seconds": 2.0}),
            Msg("measure", {"key": "S7/A", "point": "A", "offset": "T2", "samples": 4,
                            "x": 1.0, "y": 2.0, "z": 3.0, "tx": 0.5, "ty": -0.5, "tz": 9.0}),
            Msg("checkpoint", {"key": "S7/A"}),
            Msg("move", {"key": "S7/B", "x": 4.0, "y": 5.0, "z": 6.0}),
            Msg("measure", {"key": "S7/B", "point": "B", "x": 4.0, "y": 5.0, "z": 6.0}),
            Msg("checkpoint", {"key": "S7/B"}),
            Msg("close_station", {"station": "S7"})]
    now = [100.0]
    j = MemoryJournal()

    def sleep(s):
        now[0] += s

    e = RunEngine(m, t, j, decide=lambda f: Choice.ABORT, prompt=lambda s: None,
                  sleep=sleep, clock=lambda: now[0])
    assert e.run(msgs) is State.FINISHED
    a, b = j.of("reading")
    assert a == {"type": "reading", "key": "S7/A", "station": "S7", "segment": "S7",
                 "point": "A", "offset": "T2", "x": 1.0, "y": 2.0, "z": 3.0,
                 "tx": 0.5, "ty": -0.5, "tz": 9.0, "distance": 1001.0, "hz": 11.0,
                 "vt": 91.0, "std": 1e-5, "samples": 4, "temperature": 21.0,
                 "pressure": 101001.0, "humidity": 41.0, "time": 1.7e9 + 1, "settle_s": 2.0}
    assert b == {"type": "reading", "key": "S7/B", "station": "S7", "segment": "S7",
                 "point": "B", "offset": None, "x": 4.0, "y": 5.0, "z": 6.0,
                 "tx": 0.0, "ty": 0.0, "tz": 0.0, "distance": 1002.0, "hz": 12.0,
                 "vt": 92.0, "std": 1e-5, "samples": 1, "temperature": 22.0,
                 "pressure": 101002.0, "humidity": 42.0, "time": 1.7e9 + 2}  # no settle_s
    assert got == [4, 1] and e.measured == 2
    assert j.of("station_begin") == [{"type": "station_begin", "station": "S7",
                                      "position": [1.0, 2.0, 3.0]}]
    assert j.of("station_end") == [{"type": "station_end", "station": "S7"}]
    assert [r for r in j.of("event") if r["kind"] == "home"] == [
        {"type": "event", "kind": "home", "station": "S7", "segment": "S7",
         "message": "interferometer homed"}]


def test_a_settle_of_zero_seconds_neither_sleeps_nor_reads_the_clock() -> None:
    """seconds 0: settle_s 0.0 without a wait or a clock read (against volmap sim each read is
    a round trip); a positive settle sleeps once, between two clock reads."""
    calls = []
    m = FakeMachine()
    j = MemoryJournal()
    msgs = [Msg("open_station", {"station": "S1"}), Msg("home", {})]
    for k, s in enumerate((0.0, 0.25)):
        key = f"S1/P{k}"
        msgs += [Msg("move", {"key": key, "x": 1.0 + k, "y": 0.0, "z": 0.0}),
                 Msg("settle", {"key": key, "seconds": s}),
                 Msg("measure", {"key": key, "point": f"P{k}", "x": 1.0, "y": 0.0, "z": 0.0}),
                 Msg("checkpoint", {"key": key})]
    e = RunEngine(m, FakeTracker(m), j, decide=lambda f: Choice.ABORT, prompt=lambda s: None,
                  sleep=lambda s: calls.append(("sleep", s)),
                  clock=lambda: calls.append("clock") or 10.0 * len(calls))
    assert e.run(msgs) is State.FINISHED
    assert calls == ["clock", ("sleep", 0.25), "clock"]
    assert [r["settle_s"] for r in j.of("reading")] == [0.0, 20.0]


def test_the_default_station_placement_asks_the_technician_with_the_rough_position() -> None:
    m = FakeMachine()
    asked = []
    msgs = plan(stations=("S1",), points=1)
    msgs[0] = Msg("open_station", {"station": "S1", "position": (1, 2, 3)})
    msgs += [Msg("open_station", {"station": "S2"}), Msg("close_station", {"station": "S2"})]
    e = RunEngine(m, FakeTracker(m), MemoryJournal(), decide=lambda f: Choice.ABORT,
                  prompt=asked.append, sleep=lambda s: None)
    assert e.run(msgs) is State.FINISHED
    assert asked == ["place the tracker at station S1 (about (1, 2, 3))",
                     "place the tracker at station S2"]
    placed = []
    e = RunEngine(m, FakeTracker(m), MemoryJournal(), decide=lambda f: Choice.ABORT,
                  prompt=asked.append, sleep=lambda s: None,
                  place_station=lambda sid, pos: placed.append((sid, pos)))
    assert e.run(msgs) is State.FINISHED
    assert placed == [("S1", (1, 2, 3)), ("S2", None)] and len(asked) == 2


def test_a_prompt_is_shown_then_the_offset_mounted_and_journaled() -> None:
    order = []
    m = FakeMachine()
    j = MemoryJournal()
    msgs = [Msg("open_station", {"station": "S1"}),
            Msg("prompt", {"text": "mount T1", "offset": "T1", "t": (0.0, 0.0, 50.0)}),
            Msg("prompt", {"text": "check the air sensor"}),
            Msg("close_station", {"station": "S1"})]
    e = RunEngine(m, FakeTracker(m), j, decide=lambda f: Choice.ABORT,
                  prompt=lambda s: order.append(("prompt", s)), sleep=lambda s: None,
                  place_station=lambda sid, pos: None,
                  mount_offset=lambda name, t: order.append(("mount", name, t)))
    assert e.run(msgs, stops_total=0, stations_total=1) is State.FINISHED
    assert order == [("prompt", "mount T1"), ("mount", "T1", (0.0, 0.0, 50.0)),
                     ("prompt", "check the air sensor")]
    assert [(r["kind"], r["message"], r["offset"]) for r in j.of("event")] == [
        ("prompt", "mount T1", "T1"), ("prompt", "check the air sensor", None)]
    # without a mount_offset the prompt is still shown and journaled
    e = engine(m, FakeTracker(m), MemoryJournal())
    assert e.run(msgs) is State.FINISHED


def test_an_unknown_plan_message_is_refused() -> None:
    m = FakeMachine()
    e = engine(m, FakeTracker(m), MemoryJournal())
    with pytest.raises(ValueError, match="unknown plan message 'jump'"):
        e.run([Msg("open_station", {"station": "S1"}), Msg("jump", {})])


def test_totals_are_counted_from_the_plan_unless_both_are_given() -> None:
    """Without both totals the plan is listed and counted (stops: measure messages; stations:
    open_station); a resumed run starts at the stops done; started is this run's
    ``time.monotonic``."""
    import time

    m = FakeMachine()
    before = time.monotonic()
    e = engine(m, FakeTracker(m), MemoryJournal(), completed={"S1/P0"})
    assert e.run(plan(stations=("S1", "S2"), points=3), stops_total=99) is State.FINISHED
    assert (e.progress.stops_total, e.progress.stations_total) == (6, 2)
    assert e.progress.stops_at_start == 1 and e.progress.stops_done == 6
    assert before <= e.progress.started <= time.monotonic()
    e = engine(m, FakeTracker(m), MemoryJournal())
    assert e.run(plan(stations=("S1", "S2"), points=3), stations_total=7) is State.FINISHED
    assert (e.progress.stops_total, e.progress.stations_total) == (6, 2)
    e = engine(m, FakeTracker(m), MemoryJournal())
    assert e.run(plan(stations=("S1",), points=3), stops_total=9,
                 stations_total=7) is State.FINISHED
    assert (e.progress.stops_total, e.progress.stations_total) == (9, 7)


def test_time_left_is_nan_before_this_runs_first_stop_then_finite() -> None:
    from procedures.engine import Progress

    p = Progress(stops_total=10)
    assert math.isnan(p.time_left_s)
    p.stops_done = 1
    assert 0.0 <= p.time_left_s < math.inf
    p.stops_done = 10
    assert p.time_left_s == 0.0


def test_a_resume_does_nothing_for_the_stops_done_not_even_a_settle() -> None:
    """A completed stop is passed over whole: no move, settle, measure or checkpoint (the
    count of stops done is the plan's, not more)."""
    m = FakeMachine()
    sleeps = []
    seen = []
    e = RunEngine(m, FakeTracker(m), MemoryJournal(), decide=lambda f: Choice.ABORT,
                  prompt=lambda s: None, sleep=sleeps.append,
                  completed={"S1/P0", "S1/P2"}, on_progress=lambda p: seen.append(p.stops_done))
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert sleeps == [0.1] and len(m.moves) == 1 and e.progress.stops_done == 3
    assert seen == [2, 3]


def test_the_fault_tells_the_decision_its_stop_streak_and_readings() -> None:
    """The Fault handed to decide: the message and error of the step, the stop's key, the
    readings this run made before it; abort_reason is its description and the stop."""
    m = FakeMachine(faults={3: DeviceTimeout("no answer")})
    asked = []
    e = RunEngine(m, FakeTracker(m), MemoryJournal(),
                  decide=lambda f: asked.append(f) or Choice.ABORT,
                  prompt=lambda s: None, sleep=lambda s: None)
    assert e.run(plan(stations=("S1",))) is State.ABORTED
    (f,) = asked
    assert (f.msg.command, f.key, f.streak, f.readings) == ("move", "S1/P2", 0, 2)
    assert f.describe() == "DeviceTimeout during move: no answer"
    assert e.abort_reason == "DeviceTimeout during move: no answer (stop S1/P2)"
    assert e.progress.faults == 1 and e.progress.stops_done == 2


def test_the_journal_says_what_the_fault_was_and_what_was_chosen() -> None:
    m = FakeMachine(faults={2: DeviceTimeout("no answer")})
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.RETRY])
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    ev = [r for r in j.of("event") if r["kind"] in ("interruption", "choice")]
    assert ev == [{"type": "event", "kind": "interruption",
                   "message": "DeviceTimeout during move: no answer", "key": "S1/P1",
                   "command": "move"},
                  {"type": "event", "kind": "choice", "message": "retry", "key": "S1/P1"}]
    assert t_homes(e) == 1 and m.stops == 1  # a retry of a move does not re-home


def t_homes(e: RunEngine) -> int:
    return e.tracker.homes  # type: ignore[attr-defined]


def test_an_operator_abort_ends_the_run_without_asking() -> None:
    from drivers.base import DriverError

    class Quit(DriverError):
        operator_abort = True

    m = FakeMachine()
    j = MemoryJournal()
    asked = []
    e = RunEngine(m, FakeTracker(m, faults={2: Quit("q typed")}), j,
                  decide=lambda f: asked.append(f) or Choice.RETRY, prompt=lambda s: None,
                  sleep=lambda s: None)
    assert e.run(plan(stations=("S1",))) is State.ABORTED
    assert asked == [] and e.progress.faults == 0
    assert e.abort_reason == "Quit during measure: q typed (stop S1/P1)"
    assert [r["message"] for r in j.of("event") if r["kind"] == "choice"] == ["abort"]


def test_skip_and_defer_journal_their_events_and_count_the_stop_once() -> None:
    m = FakeMachine(faults={1: DeviceTimeout("a"), 4: DeviceTimeout("b")})
    j = MemoryJournal()
    seen = []
    e = engine(m, FakeTracker(m), j, choices=[Choice.SKIP, Choice.DEFER],
               on_progress=lambda p: seen.append(p.stops_done))
    assert e.run(plan(stations=("S1",), points=4)) is State.FINISHED
    assert [r for r in j.of("event") if r["kind"] in ("skip", "defer")] == [
        {"type": "event", "kind": "skip", "message": "stop S1/P0 skipped", "key": "S1/P0",
         "by": "technician"},
        {"type": "event", "kind": "defer", "key": "S1/P3",
         "message": "stop S1/P3 left for a resumed run (DeviceTimeout during move: b)"}]
    # the deferred stop is tried again at the close_station (move 5): measured
    assert [r["key"] for r in j.of("reading")] == ["S1/P1", "S1/P2", "S1/P3"]
    assert [r for r in j.of("event") if r["kind"] == "retry_deferred"] == [
        {"type": "event", "kind": "retry_deferred", "key": "S1/P3",
         "message": "stop S1/P3 tried again before the run leaves its reflector block at "
                    "station S1"}]
    assert e.progress.stops_done == 4 and seen[-1] == 4 and e.skipped == ["S1/P0"]


@pytest.mark.parametrize("choice", [Choice.SKIP, Choice.DEFER])
def test_a_beam_break_passed_over_homes_before_the_next_reading(choice) -> None:
    """The interferometer count is lost with the beam: the next stop's reading starts a new
    segment (a home first), whether the broken stop is skipped or deferred."""
    m = FakeMachine()
    t = FakeTracker(m, faults={2: BeamBroken("beam broken")})
    j = MemoryJournal()
    e = engine(m, t, j, choices=[choice])
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    rows = [(r["key"], r["segment"]) for r in j.of("reading")]
    assert rows[:2] == [("S1/P0", "S1"), ("S1/P2", "S1.2")] and t.homes == 2


def test_a_timeout_passed_over_keeps_the_segment() -> None:
    m = FakeMachine()
    t = FakeTracker(m, faults={2: DeviceTimeout("silent")})
    j = MemoryJournal()
    e = engine(m, t, j, choices=[Choice.SKIP])
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [r["segment"] for r in j.of("reading")] == ["S1", "S1"] and t.homes == 1


def test_a_plan_without_a_home_homes_before_its_first_reading() -> None:
    m = FakeMachine()
    t = FakeTracker(m)
    j = MemoryJournal()
    msgs = [x for x in plan(stations=("S1",)) if x.command != "home"]
    assert engine(m, t, j).run(msgs) is State.FINISHED
    assert t.homes == 1 and {r["segment"] for r in j.of("reading")} == {"S1"}


def test_a_failed_home_retried_homes_again_without_placing_the_station_again() -> None:
    """A step outside any stop (the home) retried: that step again, not the station's
    placement before it."""
    m = FakeMachine()
    t = FakeTracker(m)
    fails = [DeviceTimeout("tracker silent")]

    def home():
        t.homes += 1
        if fails:
            raise fails.pop()

    t.home = home  # type: ignore[method-assign]
    placed = []
    j = MemoryJournal()
    e = RunEngine(m, t, j, decide=lambda f: Choice.RETRY, prompt=lambda s: None,
                  sleep=lambda s: None, place_station=lambda sid, pos: placed.append(sid))
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert placed == ["S1"] and len(j.of("station_begin")) == 1 and t.homes == 2
    assert {r["segment"] for r in j.of("reading")} == {"S1"}  # the failed home named none


def test_a_machine_without_a_reset_is_left_as_it_is_and_a_reset_is_journaled() -> None:
    from drivers.base import MachineFault, MachineState

    m = FakeMachine(faults={2: MachineFault("fault 5", code=5)})
    assert engine(m, FakeTracker(m), MemoryJournal(), choices=[Choice.RETRY]).run(
        plan(stations=("S1",))) is State.FINISHED
    m = ResettableMachine({2: MachineFault("fault 5", code=5)}, [MachineState.IN_POSITION])
    j = MemoryJournal()
    assert engine(m, FakeTracker(m), j, choices=[Choice.RETRY]).run(
        plan(stations=("S1",))) is State.FINISHED
    assert [r for r in j.of("event") if r["kind"] == "reset"] == [
        {"type": "event", "kind": "reset", "key": "S1/P1",
         "message": "machine reset sent after MachineFault: state IN_POSITION"}]
    # a fault that is not the machine's is not reset; a skip of a machine fault is not either
    m = ResettableMachine({2: DeviceTimeout("silent")}, [])
    assert engine(m, FakeTracker(m), MemoryJournal(), choices=[Choice.RETRY]).run(
        plan(stations=("S1",))) is State.FINISHED
    m2 = ResettableMachine({2: MachineFault("fault 5", code=5)}, [])
    assert engine(m2, FakeTracker(m2), MemoryJournal(), choices=[Choice.SKIP]).run(
        plan(stations=("S1",))) is State.FINISHED
    assert m.resets == m2.resets == 0


def test_a_machine_stop_that_fails_does_not_end_the_pause() -> None:
    from drivers.base import MachineFault

    class Stubborn(FakeMachine):
        def stop(self):
            self.stops += 1
            raise MachineFault("no answer to stop")

    m = Stubborn(faults={2: DeviceTimeout("silent")})
    e = engine(m, FakeTracker(m), MemoryJournal(), choices=[Choice.RETRY])
    assert e.run(plan(stations=("S1",))) is State.FINISHED and m.stops == 1


def test_std_above_the_limit_after_every_attempt_is_a_fault_and_nothing_is_kept() -> None:
    """remeasure 2: three readings above the limit, a std_limit event, then StdAboveLimit
    asked about; retried, the stop is read again (a fresh set of attempts)."""
    from procedures.engine import StdAboveLimit

    m = FakeMachine()
    t = FakeTracker(m, std=[0.01, 0.02, 0.03, 0.5e-3])
    j = MemoryJournal()
    asked = []
    e = RunEngine(m, t, j, decide=lambda f: asked.append(f) or Choice.RETRY,
                  prompt=lambda s: None, sleep=lambda s: None, std_limit_mm=0.001)
    assert e.run(plan(stations=("S1",), points=1)) is State.FINISHED
    assert t.calls == 4 and [r["std"] for r in j.of("reading")] == [0.5e-3]
    (f,) = asked
    assert isinstance(f.error, StdAboveLimit)
    assert str(f.error) == ("sample std 30 µm above the plan's std_limit_mm (1 µm) after 3 "
                            "readings (a vibrating stand, a reflector still settling?)")
    ev = [(r["kind"], r["message"]) for r in j.of("event")
          if r["kind"] in ("remeasure", "std_limit")]
    assert ev == [("remeasure", "std 0.010000 mm > 0.001 mm (attempt 1)"),
                  ("remeasure", "std 0.020000 mm > 0.001 mm (attempt 2)"),
                  ("std_limit", "std 0.030000 mm > 0.001 mm after 3 readings: not kept")]
    assert [r.get("std") for r in j.of("event") if r["kind"] == "std_limit"] == [0.03]
    assert all(r["key"] == "S1/P0" for r in j.of("event")
               if r["kind"] in ("remeasure", "std_limit"))


def test_a_std_at_the_limit_or_nan_is_kept() -> None:
    m = FakeMachine()
    t = FakeTracker(m, std=[0.001, math.nan])
    j = MemoryJournal()
    e = engine(m, t, j, std_limit_mm=0.001, remeasure=0)
    assert e.run(plan(stations=("S1",), points=2)) is State.FINISHED
    assert t.calls == 2 and len(j.of("reading")) == 2


def test_the_reading_check_sees_the_reading_the_stop_and_the_station_and_can_refuse() -> None:
    from drivers.base import ImplausibleReading

    m = FakeMachine()
    seen = []

    def check(reading, args, station):
        seen.append((reading.distance, args["key"], station))
        if len(seen) == 1:
            raise ImplausibleReading("distance beyond the range")

    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.RETRY], check=check)
    assert e.run(plan(stations=("S1",), points=1)) is State.FINISHED
    d = math.hypot(0.0, 10.0, -5.0)
    assert seen == [(d, "S1/P0", "S1"), (d, "S1/P0", "S1")] and len(j.of("reading")) == 1


def test_the_manual_tracker_is_told_the_station_segment_and_rough_position() -> None:
    m = FakeMachine()
    t = FakeTracker(m)
    told = []
    t.expect = lambda **kw: told.append(kw)
    msgs = plan(stations=("S1",), points=1)
    msgs[0] = Msg("open_station", {"station": "S1", "position": (5.0, 6.0, 7.0)})
    assert engine(m, t, MemoryJournal()).run(msgs) is State.FINISHED
    assert told == [{"station": "S1", "segment": "S1", "rough": (5.0, 6.0, 7.0),
                     "target": (0.0, 10.0, -5.0)}]


def test_a_redo_is_journaled_with_the_stop_redone() -> None:
    from drivers.base import DriverError

    class Redo(DriverError):
        redo_last = True

    m = FakeMachine()
    j = MemoryJournal()
    e = engine(m, FakeTracker(m, faults={3: Redo("r typed")}), j)
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [r for r in j.of("event") if r["kind"] == "redo"] == [
        {"type": "event", "kind": "redo", "key": "S1/P1",
         "message": "stop S1/P1 measured again (r typed)"}]
    assert m.moves[2:] == [(200.0, 10.0, -5.0), (100.0, 10.0, -5.0), (200.0, 10.0, -5.0)]


def test_an_abort_while_redoing_ends_the_run() -> None:
    from drivers.base import DriverError

    class Redo(DriverError):
        redo_last = True

    m = FakeMachine(faults={3: DeviceTimeout("silent")})  # the redo's move
    j = MemoryJournal()
    e = engine(m, FakeTracker(m, faults={2: Redo("r typed")}), j, choices=[Choice.ABORT])
    assert e.run(plan(stations=("S1",))) is State.ABORTED
    assert [r["key"] for r in j.of("reading")] == ["S1/P0"] and m.calls == 3


def test_a_redo_at_the_first_stop_of_a_station_is_an_ordinary_fault() -> None:
    """open_station forgets the last stop: a redo at the next station's first stop does not
    measure the previous station's last stop (its tracker is elsewhere)."""
    from drivers.base import DriverError

    class Redo(DriverError):
        redo_last = True

    m = FakeMachine()
    msgs = [x for x in plan(stations=("S1", "S2"), points=1) if x.command != "home"]
    asked = []
    j = MemoryJournal()
    e = RunEngine(m, FakeTracker(m, faults={2: Redo("r")}), j,
                  decide=lambda f: asked.append(f) or Choice.RETRY, prompt=lambda s: None,
                  sleep=lambda s: None)
    assert e.run(msgs) is State.FINISHED
    assert len(asked) == 1 and [r["key"] for r in j.of("reading")] == ["S1/P0", "S2/P0"]


def test_a_new_station_never_reads_on_the_last_stations_dead_path() -> None:
    """The tracker moved to another station: its interferometer count is gone. A plan that
    does not home after open_station (the engine homes before a reading with no segment) must
    not journal the new station's readings on the old station's segment."""
    m = FakeMachine()
    t = FakeTracker(m)
    j = MemoryJournal()
    msgs = [x for x in plan(stations=("S1", "S2"), points=2) if x.command != "home"]
    assert engine(m, t, j).run(msgs) is State.FINISHED
    assert [(r["station"], r["segment"]) for r in j.of("reading")] == [
        ("S1", "S1"), ("S1", "S1"), ("S2", "S2"), ("S2", "S2")]
    assert t.homes == 2


# --------------------------------------------- issue 16: the survivors of the first mutmut run


class Redo(DriverError):
    redo_last = True


class TimedMachine(FakeMachine):
    def __init__(self, faults=None) -> None:
        super().__init__(faults)
        self.timeouts: list[float] = []

    def move_to(self, x, y, z, timeout):
        self.timeouts.append(timeout)
        super().move_to(x, y, z, timeout)


def bare_stops(n: int = 2, settle: bool = False) -> list[Msg]:
    """Stops alone: no open_station, no home, no settle (unless asked)."""
    msgs = []
    for p in range(n):
        key, xyz = f"P{p}", {"x": 10.0 * (p + 1), "y": 0.0, "z": 0.0}
        msgs += [Msg("move", {"key": key, **xyz})]
        if settle:
            msgs += [Msg("settle", {"key": key, "seconds": 1.0})]
        msgs += [Msg("measure", {"key": key, "point": key, **xyz}),
                 Msg("checkpoint", {"key": key})]
    return msgs


def test_moves_are_given_the_move_timeout() -> None:
    m = TimedMachine()
    assert engine(m, FakeTracker(m), MemoryJournal()).run(bare_stops(2)) is State.FINISHED
    assert m.timeouts == [120.0, 120.0]
    m = TimedMachine()
    assert engine(m, FakeTracker(m), MemoryJournal(), move_timeout_s=7.5).run(bare_stops(1)) \
        is State.FINISHED
    assert m.timeouts == [7.5]


def test_a_plan_of_bare_stops_homes_at_station_unknown_and_journals_no_settle() -> None:
    """No open_station: the readings name no station, the home's station is "?" and its
    segment "?"; the tracker's expect gets no rough position; no settle, no settle_s; a
    finished run has no abort reason."""
    m = FakeMachine()
    t = FakeTracker(m)
    told = []
    t.expect = lambda **kw: told.append(kw)
    j = MemoryJournal()
    e = engine(m, t, j)
    assert e.run(bare_stops(2)) is State.FINISHED
    assert e.abort_reason is None and t.homes == 1
    rows = j.of("reading")
    assert [(r["station"], r["segment"]) for r in rows] == [(None, "?"), (None, "?")]
    assert all("settle_s" not in r for r in rows)
    assert [(r["station"], r["segment"]) for r in j.of("event") if r["kind"] == "home"] == [
        ("?", "?")]
    assert [(k["station"], k["segment"], k["rough"]) for k in told] == [(None, "?", None)] * 2


def test_a_redo_before_any_reading_is_an_ordinary_fault() -> None:
    """Redo asked for at the run's first move (nothing measured yet), and at the first move of
    a new station (its last stop is another station's): both asked about, nothing redone."""
    m = FakeMachine(faults={1: Redo("r")})
    asked = []
    j = MemoryJournal()
    e = RunEngine(m, FakeTracker(m), j, decide=lambda f: asked.append(f) or Choice.RETRY,
                  prompt=lambda s: None, sleep=lambda s: None)
    assert e.run(bare_stops(2)) is State.FINISHED
    assert len(asked) == 1 and not [r for r in j.of("event") if r["kind"] == "redo"]
    m = FakeMachine(faults={2: Redo("r")})  # S2/P0's move
    msgs = [x for x in plan(stations=("S1", "S2"), points=1) if x.command != "home"]
    asked.clear()
    e = RunEngine(m, FakeTracker(m), MemoryJournal(),
                  decide=lambda f: asked.append(f) or Choice.RETRY, prompt=lambda s: None,
                  sleep=lambda s: None)
    assert e.run(msgs) is State.FINISHED
    assert [f.key for f in asked] == ["S2/P0"]


def test_an_abort_at_the_retry_of_a_deferred_stop_ends_the_run_there() -> None:
    m = FakeMachine(faults={2: DeviceTimeout("a"), 4: DeviceTimeout("b")})
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.DEFER, Choice.ABORT])
    assert e.run(plan(stations=("S1", "S2"))) is State.ABORTED
    assert [r["key"] for r in j.of("reading")] == ["S1/P0", "S1/P2"]
    assert j.of("station_end") == [] and len(j.of("station_begin")) == 1
    assert e.abort_reason == "DeviceTimeout during move: b (stop S1/P1)"


def test_a_redo_after_a_retried_deferred_stop_redoes_that_stop() -> None:
    """The deferred stop measured at the end of its block is the last stop measured: a redo
    asked for at the next stop (after a prompt that does not change the reflector) measures
    it again."""
    msgs = [Msg("open_station", {"station": "S1"}), Msg("home", {})]
    msgs += [m for m in plan(stations=("S1",), points=2) if m.key is not None]
    msgs += [Msg("prompt", {"text": "check the air sensor"}),
             Msg("move", {"key": "S1/P9", "x": 900.0, "y": 0.0, "z": 0.0}),
             Msg("measure", {"key": "S1/P9", "point": "P9", "x": 900.0, "y": 0.0, "z": 0.0}),
             Msg("checkpoint", {"key": "S1/P9"}), Msg("close_station", {"station": "S1"})]
    m = FakeMachine(faults={1: DeviceTimeout("a")})  # S1/P0 deferred; P1 read; P0 again
    t = FakeTracker(m, faults={3: Redo("r")})  # at S1/P9's reading
    j = MemoryJournal()
    e = engine(m, t, j, choices=[Choice.DEFER])
    assert e.run(msgs) is State.FINISHED
    assert [r["key"] for r in j.of("reading")] == ["S1/P1", "S1/P0", "S1/P0", "S1/P9"]
    assert [r["key"] for r in j.of("event") if r["kind"] == "redo"] == ["S1/P0"]


def test_faults_and_deferrals_in_a_row_are_counted() -> None:
    """Three stops deferred one after the other: streaks 0, 1, 2; progress counts every fault
    (the three, then the retries' none)."""
    m = FakeMachine(faults={1: DeviceTimeout("a"), 2: DeviceTimeout("b"),
                            3: DeviceTimeout("c")})
    seen = []
    e = RunEngine(m, FakeTracker(m), MemoryJournal(),
                  decide=lambda f: seen.append(f.streak) or Choice.DEFER,
                  prompt=lambda s: None, sleep=lambda s: None)
    assert e.run(plan(stations=("S1",), points=4)) is State.FINISHED
    assert seen == [0, 1, 2] and e.progress.faults == 3


def test_an_abort_outside_a_stop_names_no_stop() -> None:
    m = FakeMachine()
    t = FakeTracker(m)
    t.home = lambda: (_ for _ in ()).throw(DeviceTimeout("tracker silent"))  # type: ignore
    e = engine(m, t, MemoryJournal(), choices=[Choice.ABORT])
    assert e.run(plan(stations=("S1",))) is State.ABORTED
    assert e.abort_reason == "DeviceTimeout during home: tracker silent"


def test_a_stop_listed_twice_is_measured_once_as_a_resume_would() -> None:
    """A key measured (or skipped) is done for the rest of the run, as for a resumed run
    (completed_keys): a plan that lists it again does not measure it again."""
    msgs = plan(stations=("S1",), points=3)
    again = [x for x in msgs if x.key in ("S1/P0", "S1/P1")]
    msgs = msgs[:-1] + again + msgs[-1:]
    m = FakeMachine(faults={2: DeviceTimeout("a")})  # S1/P1 skipped
    j = MemoryJournal()
    e = engine(m, FakeTracker(m), j, choices=[Choice.SKIP])
    assert e.run(msgs) is State.FINISHED
    assert [r["key"] for r in j.of("reading")] == ["S1/P0", "S1/P2"] and m.calls == 3


def test_a_skip_chosen_during_a_redo_skips_the_redo_only() -> None:
    """The redo's move fails and the technician skips: the redone stop is not read again
    (its first reading stands), and the stop that asked for the redo is measured."""
    m = FakeMachine(faults={3: DeviceTimeout("a")})  # the redo's move back to S1/P0
    t = FakeTracker(m, faults={2: Redo("r")})  # at S1/P1's reading
    j = MemoryJournal()
    e = engine(m, t, j, choices=[Choice.SKIP])
    assert e.run(plan(stations=("S1",))) is State.FINISHED
    assert [r["key"] for r in j.of("reading")] == ["S1/P0", "S1/P1", "S1/P2"]


def test_progress_names_the_station() -> None:
    m = FakeMachine()
    seen = []
    e = engine(m, FakeTracker(m), MemoryJournal(), on_progress=lambda p: seen.append(p.station))
    assert e.run(plan(stations=("S1", "S2"), points=1)) is State.FINISHED
    assert seen == [None, "S1", "S2"]


def test_a_retried_stop_with_a_pre_move_starts_again_at_its_first_move() -> None:
    """A stop with an approach move (calibration's ``pre``): a fault at its reading retried
    moves to the approach point first, then the target, and journals the reading."""
    key = "S1/P0"
    msgs = [Msg("open_station", {"station": "S1"}), Msg("home", {}),
            Msg("move", {"key": key, "x": 5.0, "y": 0.0, "z": 0.0}),
            Msg("move", {"key": key, "x": 10.0, "y": 0.0, "z": 0.0}),
            Msg("settle", {"key": key, "seconds": 0.1}),
            Msg("measure", {"key": key, "point": "P0", "x": 10.0, "y": 0.0, "z": 0.0}),
            Msg("checkpoint", {"key": key}), Msg("close_station", {"station": "S1"})]
    m = FakeMachine()
    j = MemoryJournal()
    e = engine(m, FakeTracker(m, faults={1: DeviceTimeout("a")}), j, choices=[Choice.RETRY])
    assert e.run(msgs) is State.FINISHED
    assert m.moves == [(5.0, 0.0, 0.0), (10.0, 0.0, 0.0)] * 2
    assert [r["key"] for r in j.of("reading")] == [key] and e.progress.stops_done == 1


def test_the_std_limit_fault_states_the_std_in_micrometres() -> None:
    m = FakeMachine()
    asked = []
    e = RunEngine(m, FakeTracker(m, std=[0.999]), MemoryJournal(),
                  decide=lambda f: asked.append(f) or Choice.ABORT, prompt=lambda s: None,
                  sleep=lambda s: None, std_limit_mm=0.5, remeasure=0)
    assert e.run(plan(stations=("S1",), points=1)) is State.ABORTED
    assert str(asked[0].error).startswith("sample std 999 µm above the plan's std_limit_mm "
                                          "(500 µm) after 1 readings")


def test_the_reset_messages_in_full() -> None:
    """A reset whose state is a bare number is journaled as that number; a reset leaving the
    e-stop or the fault raises with the whole instruction."""
    from drivers.base import MachineFault, MachineState

    m = ResettableMachine({2: MachineFault("fault 5", code=5)}, [0])
    j = MemoryJournal()
    assert engine(m, FakeTracker(m), j, choices=[Choice.RETRY]).run(
        plan(stations=("S1",), points=2)) is State.FINISHED
    assert [r["message"] for r in j.of("event") if r["kind"] == "reset"] == [
        "machine reset sent after MachineFault: state 0"]
    for state, text in ((MachineState.ESTOP, "the machine is still in emergency stop after "
                         "the reset: release the e-stop at the machine first"),
                        (MachineState.FAULT, "the machine is still in fault after the reset: "
                         "clear the fault at the machine first")):
        m = ResettableMachine({2: MachineFault("fault 5", code=5)}, [state])
        asked: list = []

        def decide(f, asked=asked):
            asked.append(f)
            return Choice.RETRY if len(asked) == 1 else Choice.ABORT

        e = RunEngine(m, FakeTracker(m), MemoryJournal(), decide=decide,
                      prompt=lambda s: None, sleep=lambda s: None)
        assert e.run(plan(stations=("S1",), points=2)) is State.ABORTED
        assert str(asked[1].error) == text
        assert asked[1].error.code == (5 if state == MachineState.FAULT else None)
