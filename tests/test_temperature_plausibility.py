"""Run-side temperature plausibility (review 3): an air or machine temperature outside
0 … 50 °C, or jumping more than 1 K (air, between readings) / 2 K (machine, between records)
without the next reading confirming it, is a fault of the stop: an attended run pauses, the
unattended policy retries and defers (procedures/temperature_check.py).

Truth: the rules as procedures/temperature_check.py states them, by hand values; through the
real ``volmap run`` the simulator's injected faults (docs/simulator.md: ``air_spike`` adds 5 K
to one ``ENV?`` reply, ``temp_spike`` reads one ``SIM:TEMP?`` in °F) against the simulated
world's air (20 ± 0.1 °C) and machine temperature (20.0 °C + at most 0.1 K): no journaled value
is a spike's, every spike fired is a refusal the journal records.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from helpers_pty import Terminal

from app.cli import main
from app.cli.demo import DEMO_TIME_SCALE, MACHINE_TOML
from app.journal import Journal, read_journal
from drivers.base import ImplausibleReading, TrackerReading
from drivers.sim.world import World
from procedures.reading_check import ReadingCheck
from procedures.temperature import TemperatureLog
from procedures.temperature_check import AIR_JUMP_K, MACHINE_JUMP_K, Plausibility

MACHINE = MACHINE_TOML.replace("timeout = 1.0\n", "timeout = 1.0\npoll_interval = 0.002\n")
PLAN = """
machine = "machine.toml"
[grid]
pattern = "list"
points = [[300.0, 300.0, -300.0], [900.0, 300.0, -300.0], [900.0, 800.0, -500.0],
          [300.0, 800.0, -500.0], [600.0, 550.0, -700.0], [1200.0, 900.0, -200.0]]
[[offsets]]
name = "T1"
t = [0.0, 0.0, -100.0]
[[stations]]
id = "S1"
position = [-300.0, -300.0, -800.0]
[[stations]]
id = "S2"
position = [1800.0, -300.0, -800.0]
[measure]
samples = 1
sample_s = 0.001
settle_s = 0.0
"""
STOPS = 12


# ------------------------------------------------------------------------------ the rules


def test_the_rules_by_hand() -> None:
    air = Plausibility("air temperature", AIR_JUMP_K, "readings")
    assert air.refusal(20.0, "stop A") == ""  # the first: only the range to go by
    assert air.refusal(20.0 + AIR_JUMP_K - 1e-9, "stop B") == ""  # at the limit: accepted
    last = 20.0 + AIR_JUMP_K - 1e-9
    why = air.refusal(last + AIR_JUMP_K + 0.01, "stop C")  # just beyond: refused
    assert why == ("air temperature 22.01 °C at stop C jumped +1.01 K from 21.00 °C (more than "
                   "1 K between readings); refused (1 of the 3 readings in a row that confirm a "
                   "real change)")
    assert air.last == last  # the refused value is not the reference
    assert air.refusal(last + 0.05, "stop C") == ""  # a spike: the next reading is back
    assert air.pending is None
    assert air.refusal(last + 3.0, "stop D")  # a real step ...
    assert "(2 of the 3 readings" in air.refusal(last + 3.2, "stop D")
    assert air.refusal(last + 3.1, "stop D") == ""  # ... confirmed by the third reading
    assert air.last == pytest.approx(last + 3.1)
    assert "(1 of the 3" in air.refusal(last + 6.0, "stop E")
    assert "(1 of the 3" in air.refusal(last + 9.0, "stop E")  # not that level: counted anew
    assert air.refusal(last + 3.15, "stop E") == ""  # back near the reference
    assert air.pending is None and air.seen == 0
    for bad, shown in ((68.0, "68.00"), (293.15, "293.15"), (-0.5, "-0.50"),
                       (math.inf, "inf")):  # °F, K, below freezing, not finite
        why = air.refusal(bad, "stop E")
        assert why == (f"air temperature {shown} °C at stop E is outside 0 … 50 °C (a reading "
                       "in K or °F, a wrongly decoded sensor?); refused"), why
    machine = Plausibility("machine temperature", MACHINE_JUMP_K, "records")
    assert machine.refusal(20.0, "the start") == ""
    assert machine.refusal(21.9, "station S2") == ""  # 1.9 K: the scales can
    assert "jumped +2.10 K" in machine.refusal(24.0, "station S3")


def reading(t: float) -> TrackerReading:
    return TrackerReading(distance=500.0, hz=math.nan, vt=math.nan, std=math.nan, samples=1,
                          temperature=t, pressure=101325.0, humidity=45.0, timestamp=0.0)


def test_the_reading_check_refuses_the_air() -> None:
    check = ReadingCheck({"x": (0, 1500), "y": (0, 1200), "z": (-1000, 0)}, [(0, 0, -100)],
                         {"S1": None})
    check(reading(math.nan), {"key": "S1/P1"}, "S1")  # no air sensor: nothing to hold
    check(reading(20.0), {"key": "S1/P1"}, "S1")
    with pytest.raises(ImplausibleReading, match=r"^air temperature 25\.00 °C at stop S1/P2 "
                       r"jumped \+5\.00 K"):
        check(reading(25.0), {"key": "S1/P2"}, "S1")
    with pytest.raises(ImplausibleReading, match=r"^air temperature 68\.00 °C at stop S1/P2 is "
                       r"outside 0 … 50 °C"):
        check(reading(68.0), {"key": "S1/P2"}, "S1")
    check(reading(20.02), {"key": "S1/P2"}, "S1")


class Log(list):
    def append(self, record: dict) -> int:
        super().append(record)
        return len(self)


def test_a_refused_machine_temperature_holds_the_next_stop_until_it_is_plausible() -> None:
    values = iter([20.0, 68.0, 68.0, 20.1])  # the start, station S2, then read again twice
    journal, notes = Log(), []
    log = TemperatureLog(lambda when: (next(values), 0.02), "sensor", journal, notes.append)
    assert log.record("start") == 20.0
    assert log.record("station S2") is None  # °F: not journaled, noted
    assert notes == ["machine temperature 68.00 °C at station S2 is outside 0 … 50 °C (a "
                     "reading in K or °F, a wrongly decoded sensor?); refused (sensor): not "
                     "recorded"]
    with pytest.raises(ImplausibleReading, match=r"station S2 is outside .*\(sensor\); the stop "
                       "waits for a plausible machine temperature$"):
        log.hold_stop()  # the refusal itself: no new read
    with pytest.raises(ImplausibleReading):
        log.hold_stop()  # read again: 68 still
    log.hold_stop()  # read again: 20.1 journaled, the stop goes on
    log.hold_stop()  # nothing held
    assert [(r["when"], r["temperature_c"]) for r in journal] == [("start", 20.0),
                                                                   ("station S2", 20.1)]
    assert log.values == [20.0, 20.1]


# --------------------------------------------------------------------- through volmap run


def volmap(*args) -> int:
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    return 0 if info.value.code is None else int(info.value.code)


def setup(folder: Path) -> Path:
    (folder / "machine.toml").write_text(MACHINE, encoding="utf-8")
    (folder / "plan.toml").write_text(PLAN, encoding="utf-8")
    return folder / "plan.toml"


def run_args(world: World, plan: Path, session: Path, *extra: str) -> list[str]:
    a = world.addresses
    return ["run", str(plan), "--machine", a.machine_url, "--tracker", a.tracker_url,
            "--session", str(session), *extra]


def records(session: Path) -> list[dict]:
    return read_journal(Journal.journal_path(session))


def events(session: Path, kind: str) -> list[dict]:
    return [r for r in records(session) if r["type"] == "event" and r.get("kind") == kind]


@pytest.fixture
def world():
    w = World(time_scale=DEMO_TIME_SCALE, seed=3)
    w.start()
    try:
        yield w
    finally:
        w.stop()


def test_air_spikes_are_refused_and_measured_again_unattended(world, tmp_path: Path,
                                                              capsys) -> None:
    """One ENV? in five 5 K high (after the run's first reading, which has no reference):
    every spike is a refusal the journal records, the stop is measured again, the run finishes
    with every stop and no journaled air temperature is a spike's."""
    plan, session = setup(tmp_path), tmp_path / "s.h5"
    world.tracker.set_fault("air_spike", 0.0)
    original = world.tracker._env

    def env(args, calls=[0]):  # noqa: B006 - the count of this test's ENV? replies
        calls[0] += 1
        world.tracker.set_fault("air_spike", 0.2 if calls[0] > 1 else 0.0)
        return original(args)

    world.tracker._env = env
    assert volmap(*run_args(world, plan, session, "--yes")) == 0, capsys.readouterr()
    fired = world.tracker.faults["air_spike"].fired
    refused = [e for e in events(session, "interruption") if "air temperature" in e["message"]]
    got = [r["temperature"] for r in records(session) if r["type"] == "reading"]
    assert fired >= 2 and len(refused) == fired, (fired, refused)
    assert len(got) == STOPS and all(abs(t - 20.0) < 1.0 for t in got), got
    assert all(re.search(r"ImplausibleReading during measure: air temperature 2\d\.\d\d °C at "
                         r"stop \S+ jumped \+[45]\.\d\d K", e["message"]) for e in refused)


def test_a_fahrenheit_machine_temperature_defers_the_stops_then_aborts_unattended(
        world, tmp_path: Path, capsys) -> None:
    """Every SIM:TEMP? in °F: the start's record is refused, every stop waits for a plausible
    one (retried 3 times, deferred), ten stops deferred in a row abort the run; nothing of the
    68 °C is journaled as the machine's temperature."""
    plan, session = setup(tmp_path), tmp_path / "s.h5"
    world.set_faults({"temp_spike": 1.0})
    assert volmap(*run_args(world, plan, session, "--yes")) == 1
    out, err = capsys.readouterr()
    assert [e["temperature_c"] for e in events(session, "machine_temperature")] == []
    assert [r for r in records(session) if r["type"] == "reading"] == []
    # S1's 6 stops deferred, tried again at the end of their reflector block (retry_deferred),
    # the 4th of those the 10th in a row (DEFER_LIMIT): the run never leaves S1
    assert len(events(session, "defer")) == 9
    assert len(events(session, "retry_deferred")) >= 1
    assert not [r for r in records(session) if r["type"] == "station_begin"
                and r["station"] == "S2"]
    stop = [r for r in records(session) if r["type"] == "stop"][-1]
    assert stop["status"] == "aborted"
    assert re.match(r"10 stops in a row could not be measured: ImplausibleReading during "
                    r"measure: machine temperature 6[78]\.\d\d °C at the start", stop["message"]
                    ), stop["message"]
    assert "is outside 0 … 50 °C" in stop["message"] and "\n" not in stop["message"]
    assert "Traceback" not in out + err


def test_one_fahrenheit_reading_is_retried_and_the_next_one_recorded(world, tmp_path: Path,
                                                                      capsys) -> None:
    """One SIM:TEMP? in °F at the start: the first stop is retried once, the start's record is
    the next (plausible) reading, the run finishes with every stop."""
    plan, session = setup(tmp_path), tmp_path / "s.h5"
    world.tracker.set_fault("temp_spike", 1.0, 2)  # the run's probe of SIM:TEMP? and the start
    assert volmap(*run_args(world, plan, session, "--yes")) == 0, capsys.readouterr()
    recorded = [(e["when"], e["temperature_c"]) for e in events(session, "machine_temperature")]
    assert [w for w, _ in recorded] == ["start", "station S2", "end"]
    assert all(abs(t - 20.05) < 0.1 for _, t in recorded), recorded
    faults = events(session, "interruption")
    assert len(faults) == 1 and re.search(r"machine temperature 6[78]\.\d\d °C at the start is "
                                          "outside", faults[0]["message"]), faults
    assert len([r for r in records(session) if r["type"] == "reading"]) == STOPS


def test_an_attended_run_pauses_on_a_fahrenheit_machine_temperature(world, tmp_path: Path
                                                                     ) -> None:
    """At a terminal: the pause names the fault in one line, r reads it again, the run
    finishes."""
    plan, session = setup(tmp_path), tmp_path / "s.h5"
    term = Terminal(run_args(world, plan, session))
    try:
        term.wait_for(r"place the tracker at station S1.*press Enter")
        world.tracker.set_fault("temp_spike", 1.0, 1)  # the start's reading
        term.answer("")
        term.wait_for(r"mount the reflector for offset T1.*then press Enter")
        term.answer("")
        screen = term.wait_for(r"choice \[r/h/s/q, \? = list\]:")
        flat = " ".join(screen.split())
        assert re.search(r"paused: ImplausibleReading during measure: machine temperature "
                         r"6[78]\.\d\d °C at the start is outside 0 … 50 °C", flat), flat
        term.answer("r")
        term.wait_for(r"place the tracker at station S2.*press Enter")
        term.answer("")
        term.wait_for(r"mount the reflector for offset T1.*then press Enter")
        term.answer("")
        term.wait_for(r"volmap run: finished")
        status = term.exit_status()
    finally:
        term.close()
    assert status == 0, term.seen
    assert [e["message"] for e in events(session, "choice")] == ["retry"]
    assert [e["when"] for e in events(session, "machine_temperature")] == ["start",
                                                                          "station S2", "end"]


def test_the_simulators_spikes_are_what_docs_simulator_md_says() -> None:
    """``air_spike``: that ENV? reply 5 K above the same seed's unfaulted air (the walk goes
    on unchanged); ``temp_spike``: that SIM:TEMP? in °F (1.8 t + 32)."""
    import numpy as np

    from drivers.sim.tracker_sim import TrackerModel

    def model() -> TrackerModel:
        return TrackerModel(lambda: np.zeros(3), (1000.0, 0.0, 0.0), seed=7,
                            machine_temperature=lambda: (20.25, 0.02))

    plain, spiky = model(), model()
    spiky.set_fault("air_spike", 1.0, 1)
    spiky.set_fault("temp_spike", 1.0, 1)
    air = [[float(m._dispatch("ENV?").split()[1]) for _ in range(3)] for m in (plain, spiky)]
    assert air[1][0] - air[0][0] == pytest.approx(5.0, abs=1.5e-3)  # ENV? has 3 decimals
    assert air[1][1:] == air[0][1:]  # one reply; the air itself unchanged
    assert spiky._dispatch("SIM:TEMP?") == "TEMP 68.45 0.02"
    assert spiky._dispatch("SIM:TEMP?") == plain._dispatch("SIM:TEMP?") == "TEMP 20.25 0.02"
