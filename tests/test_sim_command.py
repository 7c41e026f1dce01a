"""``volmap sim`` and the shared simulated world, driven through the real clients.

The subprocess tests start the command as a separate process (as a user or a PLC test would),
parse the addresses it prints and talk to it with :class:`~drivers.modbus_machine.ModbusMachine`
and :class:`~drivers.serial_tracker.SerialTracker`. Truth: the reflector sits at
``ErrorModel.actual(commanded, tool offset)`` and the tracker reads
``|reflector − station| − |reflector at HOME − station|`` plus noise.

No test leaves a process, a thread or a listening port behind: every process is killed in a
``finally``, every World is stopped, and the ports are checked to refuse connections afterwards.
"""

from __future__ import annotations

import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

import app.cli.sim
from app.cli import cli, main
from app.cli.sim import sim_command
from drivers.base import BeamBroken, EStop, MachineState, ProtocolError
from drivers.modbus_machine import ModbusMachine
from drivers.serial_tracker import SerialTracker, TrackerError
from drivers.sim.machine_model import DEFAULT_TRAVEL, ErrorModel, FaultRates
from drivers.sim.world import FAULT_NAMES, MACHINE_FAULTS, TRACKER_FAULTS, World, WorldStartError

ROOT = Path(__file__).resolve().parents[1]

# `volmap sim` through the real entry point (app.cli:main, as the `volmap` script runs it).
SIM = [sys.executable, "-m", "app.cli", "sim"]

# Errors large enough that the nominal geometry misses the readings by far more than the noise.
ERRORS_TOML = """\
[chain]
tool = ["Y", "X", "Z"]

[components]
EXX = [1.0e-4]             # 100 µm/m
EYY = [-8.0e-5, 2.0e-8]
EZZ = 6.0e-5
EZX = [0.0, 1.0e-7]
EAX = [2.0e-7]             # with the tool offset below: tens of µm
ECY = [-1.5e-7]
EBZ = 1.0e-7

[squareness]
EC0Y = 5.0e-5
EB0Z = -4.0e-5
EA0Z = 3.0e-5
"""
TOOL = (15.0, -20.0, -150.0)
FEED = 500.0  # the simulator's maximum feed, mm/s
TOLERANCE = 0.002  # mm: ≫ the noise of a 10-sample mean (≈ 0.2 µm), ≪ the error model (≥ 20 µm)


# --------------------------------------------------------------------------- helpers


def refused(host: str, port: int) -> bool:
    """True if nothing listens on (host, port)."""
    try:
        with socket.create_connection((host, port), timeout=1.0):
            return False
    except ConnectionRefusedError:
        return True


def machine_client(host: str, port: int) -> ModbusMachine:
    return ModbusMachine(host, port, travel=DEFAULT_TRAVEL, feed=FEED, timeout=1.0)


class Sim:
    """A running ``volmap sim`` process and the addresses it printed."""

    def __init__(self, proc: subprocess.Popen[bytes], out: str) -> None:
        self.proc = proc
        self.out = out
        match = re.search(r"^machine: modbus://([\d.]+):(\d+)$", out, re.M)
        tracker = re.search(r"^tracker: (socket://([\d.]+):(\d+))$", out, re.M)
        assert match and tracker, out
        self.machine = (match.group(1), int(match.group(2)))
        self.tracker_url = tracker.group(1)
        self.tracker = (tracker.group(2), int(tracker.group(3)))


def read_lines(proc: subprocess.Popen[bytes], count: int, timeout: float) -> str:
    """The first ``count`` lines of the process' stdout, waiting at most ``timeout`` s."""
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout
    data = b""
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        while data.count(b"\n") < count:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"no addresses within {timeout} s; got {data!r}")
            if not sel.select(remaining):
                continue
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                err = proc.stderr.read().decode() if proc.stderr else ""
                raise AssertionError(f"volmap sim exited early: {data!r} {err}")
            data += chunk
    return data.decode()


@pytest.fixture
def start_sim() -> Iterator[Callable[..., Sim]]:
    """Start ``volmap sim ARGS`` (ephemeral ports); every process is ended afterwards."""
    procs: list[subprocess.Popen[bytes]] = []

    def start(*args: str) -> Sim:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        proc = subprocess.Popen(
            [*SIM, "--machine-port", "0", "--tracker-port", "0", *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        procs.append(proc)
        return Sim(proc, read_lines(proc, 2, timeout=15.0))

    try:
        yield start
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=5)
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    stream.close()


def run_main(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``volmap sim ARGS`` in-process; returns (exit status, stdout, stderr)."""
    with pytest.raises(SystemExit) as info:
        main(["sim", *args])
    out, err = capsys.readouterr()
    code = info.value.code
    return (0 if code is None else int(code)), out, err


@pytest.fixture
def registered(monkeypatch: pytest.MonkeyPatch) -> None:
    """``volmap sim`` as app/cli/group.py registers it; a run that starts stops at once."""
    assert cli.commands["sim"] is sim_command
    monkeypatch.setattr(app.cli.sim, "_wait_until", lambda stop_requested: None)


def truth(model: ErrorModel, station, commanded, home) -> float:
    """Relative reading at ``commanded`` after HOME at ``home`` (World's truth formula)."""
    s = np.asarray(station, dtype=float)
    r = model.actual(np.asarray(commanded, dtype=float), TOOL)[0]
    r0 = model.actual(np.asarray(home, dtype=float), TOOL)[0]
    return float(np.linalg.norm(r - s) - np.linalg.norm(r0 - s))


def nominal(station, commanded, home) -> float:
    """The same reading for a perfect machine."""
    s = np.asarray(station, dtype=float)
    r = np.asarray(commanded, dtype=float) + TOOL
    r0 = np.asarray(home, dtype=float) + TOOL
    return float(np.linalg.norm(r - s) - np.linalg.norm(r0 - s))


# --------------------------------------------------------------------------- the command


def test_sim_serves_one_world_and_stops_on_sigterm(start_sim, tmp_path: Path) -> None:
    errors = tmp_path / "machine.toml"
    errors.write_text(ERRORS_TOML)
    model = ErrorModel.from_file(errors)
    station = (-300.0, -300.0, -800.0)
    sim = start_sim(
        "--machine-errors", str(errors), "--tool-offset", ",".join(map(str, TOOL)),
        "--station", ",".join(map(str, station)), "--seed", "7", "--time-scale", "100",
    )
    assert sim.out.splitlines()[:2] == [
        f"machine: modbus://{sim.machine[0]}:{sim.machine[1]}",
        f"tracker: {sim.tracker_url}",
    ]
    assert sim.machine[0] == sim.tracker[0] == "127.0.0.1"
    assert 0 not in (sim.machine[1], sim.tracker[1])

    machine = machine_client(*sim.machine)
    tracker = SerialTracker(sim.tracker_url, timeout=2.0)
    try:
        machine.connect()
        tracker.connect()
        assert tracker.identify().model == "SimTracker"
        home = machine.position()
        tracker.home()
        points = [(300.0, 200.0, -100.0), (500.0, 100.0, -300.0), (200.0, 400.0, -250.0)]
        misses = []
        for p in points:
            machine.move_to(*p, timeout=5.0)
            assert machine.position() == p  # the scales read the commanded position
            reading = tracker.measure(10)
            assert reading.distance == pytest.approx(truth(model, station, p, home),
                                                     abs=TOLERANCE)
            misses.append(abs(reading.distance - nominal(station, p, home)))
            assert 19.0 < reading.temperature < 21.0
            assert 101000.0 < reading.pressure < 101650.0
            assert 40.0 < reading.humidity < 50.0
        assert max(misses) > 10 * TOLERANCE  # the error model is in effect

        # the sim-only command moves the tracker: not homed until HOME, then the new station
        new = (1700.0, 1400.0, -900.0)
        assert tracker.query("SIM:STATION " + " ".join(map(str, new))) == "OK"
        assert tracker.query("SIM:STATION?") == "STATION 1700.0 1400.0 -900.0"
        with pytest.raises(TrackerError) as info:
            tracker.measure(1)
        assert info.value.code == 20
        home = points[-1]
        tracker.home()
        machine.move_to(*points[0], timeout=5.0)
        reading = tracker.measure(10)
        assert reading.distance == pytest.approx(truth(model, new, points[0], home),
                                                 abs=TOLERANCE)
    finally:
        machine.close()
        tracker.close()

    sim.proc.send_signal(signal.SIGTERM)
    assert sim.proc.wait(timeout=5) == 0
    assert sim.proc.stderr is not None
    err = sim.proc.stderr.read().decode()
    assert "volmap sim: stopped" in err and "clock 100 x real time" in err
    assert refused(*sim.machine)
    assert refused(*sim.tracker)


def test_sim_fault_flags_reach_both_simulators(start_sim) -> None:
    sim = start_sim("--fault", "beam_break=1", "--fault", "estop=1", "--seed", "3")
    machine = machine_client(*sim.machine)
    tracker = SerialTracker(sim.tracker_url, timeout=2.0)
    try:
        tracker.home()
        with pytest.raises(BeamBroken):
            tracker.measure(1)
        assert not tracker.status().beam_ok
        with pytest.raises(EStop):
            machine.move_to(50.0, 0.0, 0.0, timeout=5.0)
        assert machine.reset() == MachineState.IN_POSITION
        sim.proc.send_signal(signal.SIGINT)  # Ctrl-C stops it as cleanly, clients connected
        assert sim.proc.wait(timeout=5) == 0
    finally:
        machine.close()
        tracker.close()
    assert refused(*sim.machine)
    assert refused(*sim.tracker)


def test_sim_bad_flag_is_one_line_exit_2() -> None:
    proc = subprocess.run(
        [*SIM, "--machine-port", "0", "--tracker-port", "0", "--fault", "lightning=0.5"],
        cwd=ROOT, capture_output=True, text=True, timeout=30,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("volmap: error:")
    assert "'lightning'" in lines[0] and all(name in lines[0] for name in FAULT_NAMES)


BAD_TOML = "[components]\nEXQ = [1.0e-6]\n"


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--fault", "beam_break=1.5"], "must be in [0, 1]"),
        (["--fault", "beam_break=-0.1"], "must be in [0, 1]"),
        (["--fault", "beam_break=often"], "rate not a decimal number"),
        (["--fault", "beam_break=nan"], "rate not a finite number"),
        (["--fault", "beam_break"], "NAME=RATE"),
        (["--fault", "warp=0.1"], "unknown fault 'warp'"),
        (["--machine-errors", "{tmp}/missing.toml"], "cannot read"),
        (["--machine-errors", "{tmp}/bad.toml"], "components.EXQ: unknown component"),
        (["--machine-errors", "{tmp}/broken.toml"], "not valid TOML"),
        (["--tool-offset", "1,2"], "X,Y,Z"),
        (["--station", "1,2,inf"], "X,Y,Z"),
        (["--machine-port", "70000"], "0..65535"),
        (["--seed", "abc"], "--seed"),
        (["--seed", "-1"], "--seed"),
        (["--time-scale", "0"], "time scale must be a finite number > 0"),
        (["--time-scale", "inf"], "--time-scale': not a finite number"),
        (["--time-scale", "fast"], "--time-scale"),
        (["--expansion-ppm-per-k", "1150"], "an expansion coefficient in -20 … 100 ppm/K"),
        (["--expansion-ppm-per-k", "nan"], "--expansion-ppm-per-k"),
        # session 10: served (a run's simulated seconds overflow or never pass)
        (["--time-scale", "1e308"], "must be 0.001 … 1e+06 (times real time), got 1e+308"),
        (["--time-scale", "1e-320"], "must be 0.001 … 1e+06 (times real time), got 9.99989e-321"),
        (["--max-feed", "1e308"], "'--max-feed': must be 0.001 … 100000 mm/s, got 1e+308"),
        (["--max-feed", "1e-320"], "'--max-feed': must be 0.001 … 100000 mm/s, got 9.99989e-321"),
        # session 10: an AttributeError traceback, or exception words naming no file
        (["--compensation", "{tmp}/list.json"], "list.json: not a volmap grid or LinuxCNC set "
         "('list' object has no attribute 'get')"),
        (["--compensation", "{tmp}/keys.json"], "keys.json: not a volmap grid or LinuxCNC set "
         "(no 'axes')"),
        (["--compensation", "{tmp}/binary.csv"], "binary.csv: not UTF-8 text (byte 0xff at "
         "offset 0): not a volmap grid or LinuxCNC set"),
        (["--compensation", "{tmp}/header.csv"], "header.csv, line 1: the header has no column "
         "y, z, dx, dy, dz (a grid.csv has x, y, z, dx, dy, dz)"),
        (["--compensation", "{tmp}/missing.csv"], "missing.csv: cannot read: no such file"),
    ],
)
def test_sim_bad_flags(registered, capsys, tmp_path: Path, args: list[str],
                       expected: str) -> None:
    (tmp_path / "bad.toml").write_text(BAD_TOML)
    (tmp_path / "broken.toml").write_text("[components\n")
    (tmp_path / "list.json").write_text("[1, 2]\n")
    (tmp_path / "keys.json").write_text('{"format": "volmap-grid", "units": "mm", '
                                        '"sign": "correction"}\n')
    (tmp_path / "binary.csv").write_bytes(b"\xff\xfe\x00grid\n")
    (tmp_path / "header.csv").write_text("x\n0\n")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    code, out, err = run_main(["--machine-port", "0", "--tracker-port", "0", *args], capsys)
    assert code == 2
    assert out == ""
    assert len(err.splitlines()) == 1, err
    assert err.startswith("volmap: error:") and expected in err


@pytest.mark.parametrize("which", ["machine", "tracker"])
def test_sim_port_in_use(registered, capsys, which: str) -> None:
    threads = set(threading.enumerate())
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        other = "tracker" if which == "machine" else "machine"
        code, out, err = run_main([f"--{which}-port", str(port), f"--{other}-port", "0"],
                                  capsys)
    assert code == 2
    assert out == ""
    assert len(err.splitlines()) == 1, err
    assert f"127.0.0.1:{port}" in err and "in use" in err
    _assert_no_new_threads(threads)


def test_sim_in_process_prints_addresses_and_stops(registered, capsys) -> None:
    threads = set(threading.enumerate())
    code, out, err = run_main(["--machine-port", "0", "--tracker-port", "0"], capsys)
    assert code == 0
    lines = out.splitlines()
    assert len(lines) == 2 and lines[0].startswith("machine: modbus://127.0.0.1:")
    assert lines[1].startswith("tracker: socket://127.0.0.1:")
    assert "volmap sim: stopped" in err
    for line in lines:
        host, port = line.split("//")[1].rsplit(":", 1)
        assert refused(host, int(port))
    _assert_no_new_threads(threads)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # handlers restored


def _assert_no_new_threads(before: set[threading.Thread], timeout: float = 2.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        extra = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        if not extra or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not extra, extra


# --------------------------------------------------------------------------- World in-process


@pytest.fixture
def world() -> Iterator[World]:
    threads = set(threading.enumerate())
    w = World(tool_offset=TOOL, seed=11)
    w.start()
    try:
        yield w
    finally:
        w.stop()
    _assert_no_new_threads(threads)


def test_world_tracker_sees_the_machine_reflector(world: World) -> None:
    addr = world.addresses
    assert addr.tracker_url == f"socket://127.0.0.1:{addr.tracker_port}"
    assert addr.machine_url == f"modbus://127.0.0.1:{addr.machine_port}"
    assert 0 not in (addr.machine_port, addr.tracker_port)
    with machine_client(*addr.machine) as machine, SerialTracker(addr.tracker_url) as tracker:
        home = machine.position()
        tracker.home()
        r_home = world.reflector()
        assert np.array_equal(r_home, world.reflector_at(home))
        assert world.tracker.dead_path == pytest.approx(world.true_range(home))
        for p in [(150.0, 250.0, -100.0), (400.0, 100.0, -50.0)]:
            machine.move_to(*p, timeout=5.0)
            r = world.reflector()
            assert np.array_equal(r, world.reflector_at(p))
            assert np.array_equal(r, world.model.actual(np.array(p), TOOL)[0])
            assert not np.allclose(r, np.add(p, TOOL), atol=1e-4, rtol=0)  # errors applied
            reading = tracker.measure(10)
            expected = world.true_range(p) - world.true_range(home)
            assert reading.distance == pytest.approx(expected, abs=TOLERANCE)
            assert world.tracker.true_distance() == pytest.approx(expected, abs=1e-9)
        # HOME starts a new segment: the dead path is the range at the new home
        tracker.home()
        assert world.tracker.dead_path == pytest.approx(world.true_range())
        assert abs(tracker.measure(10).distance) < TOLERANCE


def test_world_station_setter_unhomes(world: World) -> None:
    with SerialTracker(world.addresses.tracker_url) as tracker:
        tracker.home()
        world.station = (100.0, -500.0, -900.0)
        assert tracker.query("SIM:STATION?") == "STATION 100.0 -500.0 -900.0"
        with pytest.raises(TrackerError):
            tracker.measure(1)
    with pytest.raises(ValueError):
        world.station = (1.0, 2.0)


def test_world_faults_are_routed_by_name(world: World) -> None:
    assert set(world.faults) == set(FAULT_NAMES) == set(TRACKER_FAULTS) | set(MACHINE_FAULTS)
    assert set(MACHINE_FAULTS) == set(vars(FaultRates()))
    assert set(TRACKER_FAULTS) == {"beam_break", "garbled", "air_spike", "temp_spike"}
    assert all(rate == 0 for rate in world.faults.values())  # off by default
    world.set_faults({"garbled": 0.25, "Stuck": 0.5, "drop-reply": 1})
    assert world.tracker.faults["garbled"].rate == 0.25
    assert world.machine.faults.stuck == 0.5 and world.machine.faults.drop_reply == 1.0
    assert world.faults["beam_break"] == 0 and world.faults["slow"] == 0  # others unchanged
    with pytest.raises(ValueError) as info:
        world.set_faults({"slow": 0.1, "meteor": 0.1})
    assert all(name in str(info.value) for name in FAULT_NAMES)
    assert world.faults["slow"] == 0  # nothing set when one name is bad
    for bad in (1.01, -0.5, float("nan"), "x", True):
        with pytest.raises(ValueError):
            world.set_faults({"estop": bad})


def test_world_faults_over_the_wire(world: World) -> None:
    addr = world.addresses
    world.set_faults({"drop_reply": 1.0, "garbled": 1.0})
    with machine_client(*addr.machine) as machine:
        machine.move_to(100.0, 0.0, 0.0, timeout=5.0)  # reply lost; resent once, moved once
        assert machine.position() == (100.0, 0.0, 0.0)
    assert world.modbus_server.drops >= 1
    assert world.machine.snapshot().moves == 1
    with SerialTracker(addr.tracker_url, retries=2) as tracker, pytest.raises(ProtocolError):
        tracker.identify()
    world.set_faults({"garbled": 0.0})
    with SerialTracker(addr.tracker_url) as tracker:
        assert tracker.identify().serial == "SIM-0001"


def test_world_seed_reproduces_readings() -> None:
    def readings(seed: int) -> list[tuple[float, float]]:
        with World(seed=seed) as w, SerialTracker(w.addresses.tracker_url) as tracker:
            tracker.home()
            return [(r.distance, r.temperature) for r in (tracker.measure(5) for _ in range(3))]

    assert readings(5) == readings(5)
    assert readings(5) != readings(6)


def test_world_start_failure_leaves_nothing_running() -> None:
    threads = set(threading.enumerate())
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        for kwargs in ({"machine_port": port}, {"tracker_port": port}):
            w = World(**kwargs)
            with pytest.raises(WorldStartError, match=f"127.0.0.1:{port}: .*in use"):
                w.start()
            w.stop()  # harmless after a failed start
    _assert_no_new_threads(threads)
    with pytest.raises(ValueError, match="machine_port"):
        World(machine_port=70000)
    with pytest.raises(ValueError, match="seed"):
        World(seed=-1)
    with pytest.raises(ValueError, match="tool_offset"):
        World(tool_offset=(0.0, float("nan"), 0.0))


def test_world_stop_closes_both_ports() -> None:
    w = World()
    addr = w.start()
    with pytest.raises(RuntimeError):
        w.start()
    w.stop()
    w.stop()  # idempotent
    assert refused(*addr.machine)
    assert refused(addr.tracker_host, addr.tracker_port)
