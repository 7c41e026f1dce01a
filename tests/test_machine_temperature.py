"""The machine (scale) temperature of a run (review 2, finding 2): the simulated world's own
temperature and expansion, its sensor over SIM:TEMP? and over a Modbus register, the run's
journal events and session metadata, the attended prompt on a real pty, and the budget's
mean + drift term.

Truth: the simulated world (drivers/sim/thermal.py) — the temperature it simulates and the
expansion its machine actually applies to the reflector; the readings are held against that,
with limits from their sampling distribution.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from helpers_pty import Terminal
from rich.console import Console

from app.cli.demo import DEMO_TIME_SCALE, MACHINE_TOML
from app.journal import Journal, read_journal
from app.machine_state import recorded_of, temperature_metadata
from app.session import read_session
from drivers.modbus_machine import ModbusMachine, TemperatureSensor
from drivers.sim.machine_model import ErrorModel, MachineSim
from drivers.sim.modbus_sim import ModbusMachineServer
from drivers.sim.thermal import ScaleTemperature
from drivers.sim.world import World
from procedures.machine import load_machine
from procedures.temperature import parse_temperature

MACHINE = MACHINE_TOML.replace("timeout = 1.0\n", "timeout = 1.0\npoll_interval = 0.002\n")
PLAN = """
machine = "machine.toml"
[grid]
pattern = "list"
points = [[300.0, 300.0, -300.0], [900.0, 300.0, -300.0], [900.0, 800.0, -500.0]]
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
# 5 σ of a normal mean / of a chi-square-based sd: a false failure in < 1e-6 of runs
Z = 5.0


def setup(folder: Path, machine: str = MACHINE, plan: str = PLAN) -> Path:
    (folder / "machine.toml").write_text(machine, encoding="utf-8")
    (folder / "plan.toml").write_text(plan, encoding="utf-8")
    return folder / "plan.toml"


def temperature_events(session: Path) -> list[dict]:
    return [r for r in read_journal(Journal.journal_path(session))
            if r.get("type") == "event" and r.get("kind") == "machine_temperature"]


# ------------------------------------------------------------------ the simulated world


def test_the_world_expands_its_scales_by_the_temperature_it_simulates() -> None:
    """What the world does agrees with what it reports: the reflector moves out by
    α (T − 20) q, T the true temperature of eq. (1), after the machine has moved; α = 0 moves
    nothing (every earlier truth holds)."""
    thermal = ScaleTemperature(start_c=20.5, warm_k=0.3, tau_s=600.0, expansion_ppm_per_k=11.5)
    plain = MachineSim(model=ErrorModel.zero())
    warm = MachineSim(model=ErrorModel.zero(), temperature=thermal)
    q = np.array([[1200.0, 900.0, -600.0]])
    for sim in (plain, warm):
        sim.moving_s = 900.0
    t_true = 20.5 + 0.3 * (1 - math.exp(-1.5))
    assert warm.scale_temperature_c() == pytest.approx(t_true, abs=1e-12)
    shift = warm.reflector_at(q) - plain.reflector_at(q)
    np.testing.assert_allclose(shift, 11.5e-6 * (t_true - 20.0) * q, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(plain.reflector_at(q), q)
    # the mean over the motion is the integral of eq. (1): checked by quadrature
    m = np.linspace(0.0, 900.0, 90001)
    assert thermal.mean_c(900.0) == pytest.approx(
        np.trapezoid([thermal.true_c(v) for v in m], m) / 900.0, abs=1e-9)


def test_sim_temp_readings_scatter_about_the_true_temperature_as_stated(tmp_path) -> None:
    """SIM:TEMP? over the real line protocol: N readings have mean T_true ± 5σ/√N and a
    standard deviation within its 5σ sampling band; the stated u covers the noise."""
    from drivers.serial_tracker import SerialTracker

    with World(seed=3) as world:
        tracker = SerialTracker(world.addresses.tracker_url)
        tracker.connect()
        try:
            replies = [tracker.query("SIM:TEMP?").split() for _ in range(400)]
        finally:
            tracker.close()
        truth = world.machine.scale_temperature_c()
    values = np.array([float(r[1]) for r in replies])
    assert {r[0] for r in replies} == {"TEMP"} and {float(r[2]) for r in replies} == {0.02}
    sd = ScaleTemperature().sensor_sd_k
    assert abs(values.mean() - truth) < Z * sd / math.sqrt(len(values))
    assert abs(values.std(ddof=1) / sd - 1) < Z / math.sqrt(2 * (len(values) - 1))


@pytest.mark.parametrize("table", ["input", "holding"])
def test_a_machine_file_temperature_register_is_read_from_the_modbus_server(tmp_path, table):
    """The machine file's [controller.temperature] names register 36 (float64) of the real
    pymodbus server; the client reads the simulated sensor as input or holding registers."""
    text = (MACHINE + "\n[controller.temperature]\n"
            f'register = 36\ntable = "{table}"\ntype = "float64"\nu_c = 0.05\n')
    machine = load_machine(setup(tmp_path, text).with_name("machine.toml"))
    sensor = machine.controller.temperature
    assert sensor == TemperatureSensor(36, table, "float64", 1.0, 0.05)
    sim = MachineSim(temperature=ScaleTemperature(start_c=23.4, sensor_sd_k=0.01))
    server = ModbusMachineServer(sim)
    host, port = server.start()
    try:
        client = ModbusMachine(host, port, travel=machine.driver_travel(), temperature=sensor)
        client.connect()
        values = [client.read_temperature() for _ in range(20)]
        client.close()
    finally:
        server.stop()
    assert {u for _, u in values} == {0.05}
    t = np.array([v for v, _ in values])
    assert abs(t.mean() - 23.4) < Z * 0.01 / math.sqrt(len(t))


@pytest.mark.parametrize("key, value, says", [
    ("type", '"float16"', "type"), ("scale", "0.01", "applies to int16"),
    ("u_c", "0", "u_c"), ("register", "-1", "register")])
def test_a_bad_temperature_register_is_refused_naming_its_key(tmp_path, key, value, says):
    from app.errors import InputError

    entries = {"register": "36", "type": '"float32"', "u_c": "0.05"} | {key: value}
    text = MACHINE + "\n[controller.temperature]\n" + "".join(f"{k} = {v}\n"
                                                                for k, v in entries.items())
    with pytest.raises(InputError, match=says) as info:
        load_machine(setup(tmp_path, text).with_name("machine.toml"))
    assert f"controller.temperature.{key}" in str(info.value)


# ------------------------------------------------------------------ the run


def test_an_unattended_run_records_the_simulators_temperature(tmp_path) -> None:
    """--yes against the simulator: one reading at the start, at the station change and at
    the end, each journaled with its time and source; the session's metadata holds start,
    end, mean and span; each reading lies within 5 σ of the world's truth."""
    from app.cli.run import execute

    plan = setup(tmp_path)
    session = tmp_path / "s.h5"
    thermal = ScaleTemperature(start_c=21.0, warm_k=0.5, tau_s=60.0)
    with World(time_scale=DEMO_TIME_SCALE, seed=1, temperature=thermal) as world:
        a = world.addresses
        run = execute(plan, a.machine_url, a.tracker_url, session, resume=False, yes=True,
                      operator="t", force=False, console=Console(stderr=True, quiet=True))
        moved = world.machine.moving_s
    assert run["status"] == "finished"
    events = temperature_events(session)
    assert [e["when"] for e in events] == ["start", "station S2", "end"]
    assert all(e["source"] == "simulator (SIM:TEMP?)" and e["u_c"] == 0.02
               and isinstance(e["time"], float) for e in events)
    t = [e["temperature_c"] for e in events]
    # the world warms while it moves: the end reading is of the temperature after all motion
    assert abs(t[-1] - thermal.true_c(moved)) < Z * thermal.sensor_sd_k
    assert abs(t[0] - 21.0) < Z * thermal.sensor_sd_k
    meta = read_session(session).metadata
    recorded = recorded_of(meta)
    assert recorded is not None and recorded.readings == 3
    assert (recorded.start_c, recorded.end_c) == (t[0], t[-1])
    assert recorded.mean_c == pytest.approx(np.mean(t), abs=1e-12)
    assert recorded.span_k == pytest.approx(max(t) - min(t), abs=1e-12)
    assert recorded.source == "simulator (SIM:TEMP?)" and recorded.u_c == 0.02


def test_no_source_unattended_records_nothing_and_says_so(tmp_path) -> None:
    from app.cli.run import execute

    plan = setup(tmp_path)
    session = tmp_path / "s.h5"
    with World(time_scale=DEMO_TIME_SCALE, seed=1) as world:
        world.tracker.machine_temperature = None  # a world with no thermometer: ERR 30
        a = world.addresses
        console = Console(stderr=True, record=True, width=200)
        execute(plan, a.machine_url, a.tracker_url, session, resume=False, yes=True,
                operator="t", force=False, console=console)
    assert temperature_events(session) == []
    assert "machine temperature not recorded" in console.export_text()
    assert recorded_of(read_session(session).metadata) is None


def test_the_attended_prompt_asks_again_on_bad_input_and_journals_typed_values(tmp_path):
    """On a real pty: no sensor, a simulated world without a thermometer, so the technician is
    asked at the start, at the station change and at the end; a word and an absurd value are
    asked again with a reason (never a traceback); n records "not measured"."""
    plan = setup(tmp_path)
    session = tmp_path / "s.h5"
    with World(time_scale=DEMO_TIME_SCALE, seed=1) as world:
        world.tracker.machine_temperature = None
        a = world.addresses
        term = Terminal(["run", str(plan), "--machine", a.machine_url, "--tracker",
                         a.tracker_url, "--session", str(session)])
        try:
            term.wait_for(r"place the tracker at station S1")
            term.answer("")
            term.wait_for(r"machine \(scale\) temperature at the start, °C \(n = not measured,"
                          r" q = abort\):")
            term.answer("warm")
            term.wait_for(r"'warm' is not a temperature: type it in °C")
            term.answer("95")
            term.wait_for(r"95 °C is not a plausible machine temperature \(0 … 50 °C")
            term.answer("20,4")
            term.wait_for(r"mount the reflector")
            term.answer("")
            term.wait_for(r"place the tracker at station S2")
            term.answer("")
            term.wait_for(r"temperature at station S2, °C")
            term.answer("n")
            term.wait_for(r"mount the reflector")
            term.answer("")
            term.wait_for(r"temperature at the end, °C")
            term.answer("20.6 °C")
            term.wait_for(r"volmap run: finished")
            status = term.exit_status()
        finally:
            term.close()
    assert status == 0, term.seen
    assert "Traceback" not in term.seen
    events = temperature_events(session)
    assert [(e["when"], e["temperature_c"], e["u_c"]) for e in events] == [
        ("start", 20.4, None), ("station S2", None, None), ("end", 20.6, None)]
    assert {e["source"] for e in events} == {"typed by the technician"}
    meta = temperature_metadata(read_journal(Journal.journal_path(session)))
    assert meta["machine_temperature_mean_c"] == pytest.approx(20.5)
    assert meta["machine_temperature_u_c"] == ""  # typed: no u of its own


@pytest.mark.parametrize("text, value", [("20.3", 20.3), ("20,3", 20.3), (" 19.8 °C", 19.8),
                                         ("21C", 21.0), ("0", 0.0), ("50", 50.0)])
def test_plausible_temperatures_are_taken(text, value) -> None:
    assert parse_temperature(text) == (value, "")


@pytest.mark.parametrize("text, says", [("", "not a temperature"), ("abc", "not a temperature"),
                                        ("293.15", "plausible"), ("-5", "plausible"),
                                        ("nan", "not a temperature"),
                                        ("inf", "not a temperature"),
                                        ("68 F", "not a temperature"),
                                        # float() takes them (review 3, finding 18)
                                        ("2_0", "not a temperature"),
                                        ("2e1", "not a temperature"),
                                        ("\uff12\uff10", "not a temperature"),
                                        ("20.3.1", "not a temperature"),
                                        ("20,3,1", "not a temperature")])
def test_implausible_temperatures_get_a_reason(text, says) -> None:
    value, why = parse_temperature(text)
    assert value is None and re.search(says, why)


# ------------------------------------------------------------------ the budget


def test_the_drift_term_and_the_expansion_u_match_their_distributions() -> None:
    """Monte Carlo of the stated distributions against the analytic u of the correction k:
    the scales anywhere in the readings' span (rectangular) around the mean, the sensor's
    bias N(0, u_reading) shared by every reading, α ~ N(α, u_α): std of α (T − 20) over 200 000
    draws equals u(k) of eq. (3) with u(T)² = u_reading² + span²/12 within 5 σ of a sample
    standard deviation (1/√(2N)). The analytic drift term alone is checked too."""
    from app.cli.map_budget import _scale_temperature
    from app.errormap.thermal import ScaleExpansion

    meta = {"machine_temperature_start_c": "21.90", "machine_temperature_end_c": "22.30",
            "machine_temperature_mean_c": "22.10", "machine_temperature_span_k": "0.40",
            "machine_temperature_readings": "6", "machine_temperature_u_c": "0.05",
            "machine_temperature_source": "simulator (SIM:TEMP?)"}
    recorded = recorded_of(meta)
    temp, source, why = _scale_temperature(recorded, None, None)
    assert why == "" and source["kind"] == "recorded"
    assert source["drift_u_k"] == pytest.approx(0.40 / math.sqrt(12), rel=1e-12)
    e = ScaleExpansion(temp.value, temp.u, temp.inputs, (11.5,) * 3, (1.0,) * 3, (0, 0, 0))
    u_k = math.sqrt(e.cov_k()[0, 0])
    rng = np.random.default_rng(5)
    n = 200_000
    t = 22.10 + rng.uniform(-0.20, 0.20, n) + 0.05 * rng.standard_normal(n)
    alpha = (11.5 + 1.0 * rng.standard_normal(n)) * 1e-6
    k = alpha * (t - 20.0)
    assert abs(k.std(ddof=1) / u_k - 1) < Z / math.sqrt(2 * (n - 1))
    drift = rng.uniform(-0.20, 0.20, n)
    assert abs(drift.std(ddof=1) / source["drift_u_k"] - 1) < Z / math.sqrt(2 * (n - 1))


def test_typed_readings_need_the_plans_thermometer_u() -> None:
    from app.cli.map_budget import _scale_temperature

    meta = {"machine_temperature_start_c": "20.4", "machine_temperature_end_c": "20.6",
            "machine_temperature_mean_c": "20.5", "machine_temperature_span_k": "0.2",
            "machine_temperature_readings": "2", "machine_temperature_u_c": "",
            "machine_temperature_source": "typed by the technician"}
    recorded = recorded_of(meta)
    assert _scale_temperature(recorded, None, None)[0] is None
    assert "thermometer_u_c" in _scale_temperature(recorded, None, None)[2]
    temp = _scale_temperature(recorded, None, 0.1)[0]
    assert temp.u[0] == pytest.approx(math.hypot(0.1, 0.2 / math.sqrt(12)), rel=1e-12)


def test_conditions_may_state_only_the_thermometer(tmp_path) -> None:
    """[conditions] thermometer_u_c alone (the run records the temperature) loads; an empty
    table names the key it needs."""
    from app.errors import InputError
    from procedures.plan import load_plan

    plan = load_plan(setup(tmp_path, plan=PLAN + "[conditions]\nthermometer_u_c = 0.05\n"))
    assert plan.thermometer_u_c == 0.05 and plan.conditions is None
    with pytest.raises(InputError, match=r"conditions.machine_temperature_c: missing .*unless "
                       r"thermometer_u_c"):
        load_plan(setup(tmp_path, plan=PLAN + "[conditions]\n"))
    with pytest.raises(InputError, match="thermometer_u_c"):
        load_plan(setup(tmp_path, plan=PLAN + "[conditions]\nthermometer_u_c = 0\n"))


def test_a_named_sensor_register_is_the_runs_source(tmp_path) -> None:
    """A machine file naming the register: the run reads it over Modbus (not SIM:TEMP?), and
    journals the sensor's stated u_c with every value."""
    from app.cli.run import execute

    machine = MACHINE + ('\n[controller.temperature]\nregister = 36\ntable = "holding"\n'
                         'type = "float64"\nu_c = 0.07\n')
    plan = setup(tmp_path, machine)
    session = tmp_path / "s.h5"
    thermal = ScaleTemperature(start_c=24.0)
    with World(time_scale=DEMO_TIME_SCALE, seed=2, temperature=thermal) as world:
        a = world.addresses
        execute(plan, a.machine_url, a.tracker_url, session, resume=False, yes=True,
                operator="t", force=False, console=Console(stderr=True, quiet=True))
    events = temperature_events(session)
    assert [e["when"] for e in events] == ["start", "station S2", "end"]
    assert {e["source"] for e in events} == {"sensor: Modbus holding register 36 (float64)"}
    assert {e["u_c"] for e in events} == {0.07}
    assert all(abs(e["temperature_c"] - 24.0) < 0.1 + Z * 0.01 for e in events)
