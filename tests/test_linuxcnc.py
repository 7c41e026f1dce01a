"""The real LinuxCNC 2.9 (Debian's linuxcnc-uspace), headless: our exported COMP_FILE tables,
merged into its INI as docs/export-linuxcnc.md tells a user, are loaded by LinuxCNC's own loader
and applied by its motion module; HAL shows the trims, which must equal −error of our map.

Locally the tests skip, with the reason, when LinuxCNC is missing; with ``CI=true`` a missing
LinuxCNC is a failure. Each test starts one LinuxCNC for a few seconds and always shuts it down.

Tolerances: trims are stored as C ``float`` (``emcmot_comp_entry_t``): a trim of ≤ 0.1 mm is
kept to ≤ 0.1 mm · 2⁻²⁴ ≈ 6e-9 mm, its slope likewise relative; HAL pins are doubles. The comp
filter's blind window (0.25·A·T² < step ≤ 0.5·A·T², issue 12) is moved far above every trim step
by the configuration's joint acceleration (drivers/linuxcnc_headless.HeadlessConfig).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import fcntl
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from drivers.linuxcnc_headless import (
    SERVO_CLOCK_PIN,
    HeadlessConfig,
    LinuxCNC,
    merge_ini,
    missing_reason,
)
from drivers.sim.compensation import read_comp_file
from drivers.sim.machine_model import ErrorModel

#: |trim| ≤ 0.1 mm: float32 rounding of trim and slope ≤ 6e-9 mm each; HAL doubles ≪ that.
TRIM_TOL_MM = 2e-8
#: The table tests' axes (:func:`table_config`), mm/s and mm/s², and their moves between the
#: stops, mm/min: as fast as the driver test's. LinuxCNC holds a joint's trim from the last servo
#: cycle in which it moved (``compute_screw_comp``), short of the target by more the harder the
#: axis brakes (tried, 2026-12-22: at 1e6 mm/s² the least-squares test read X's trim 2.5e-7 mm
#: off the table at 150 mm, above TRIM_TOL_MM; at 2e4 the worst of every test is ~4e-9 mm), so
#: each move ends :data:`APPROACH_MM` short of its stop, along each joint's way to it, and the
#: last APPROACH_MM are one more move at :data:`APPROACH_FEED`: its last moving cycle covers
#: ≤ 2 mm/s · 1 ms = 2 µm, not the ~0.5 mm of a stop braked at 1e6 mm/s² (at 2 m/s and
#: 2e4 mm/s², as before session 9: moves of up to 0.3 s, ~3 s of a test's 17 stops).
TABLE_VELOCITY, TABLE_ACCELERATION = 20000.0, 1.0e6
FEED = 60.0 * TABLE_VELOCITY  # mm/min
APPROACH_MM = 0.02
APPROACH_FEED = 120.0  # mm/min
#: Between two reads of the pins at a stop (:func:`settled_pins`), s: two servo periods.
SETTLE_S = 2 * HeadlessConfig.servo_period_ns * 1e-9
#: The driver test's and the closed loop's axes, mm/s and mm/s²: their stops read no trims
#: against float32 tolerances (the closed loop's budget: ``loop_config``).
AXIS_VELOCITY, AXIS_ACCELERATION = 20000.0, 1.0e6
PINS = ("pos-cmd", "pos-fb", "motor-pos-cmd", "motor-pos-fb", "motor-offset", "backlash-filt")

#: pytest-xdist (``--dist loadgroup``): all of this module on one worker, one LinuxCNC at a time
pytestmark = pytest.mark.xdist_group("linuxcnc")


@pytest.fixture(scope="module")
def helper() -> Iterator[concurrent.futures.ProcessPoolExecutor]:
    """The module's one :func:`background` worker: the tables' map, and the closed loop's maps
    and table fits, made while LinuxCNC runs (spawned and its imports done once)."""
    with background() as pool:
        yield pool


@pytest.fixture(scope="module")
def linuxcnc_here(helper, tmp_path_factory) -> Iterator[concurrent.futures.Future]:
    """LinuxCNC is here (else a skip, or with ``CI=true`` a failure). The tables' map
    (:func:`mapped`, ~3 s of CPU) is started here, in the background, while the first tests
    drive LinuxCNC (the loader's rules need no map); the value is its future."""
    reason = missing_reason()
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true and {reason}")
        pytest.skip(reason)
    yield helper.submit(make_mapped, tmp_path_factory.mktemp("lcmap"))


def make_mapped(tmp: Path) -> tuple[Path, Path, dict]:
    """A model.json made by ``volmap map`` from a simulated measurement table, and its
    LinuxCNC export by ``volmap export`` (trivkins, the scale in the tables): ``comp`` the
    reference-line tables over the whole travel, ``comp-lsq`` beside it the default
    least-squares tables, edge values held beyond the measured range."""
    from app.cli import main
    from tests.test_errormap import MACHINE, OFFSETS3, simulated_csv

    csv = simulated_csv(tmp, ErrorModel.default(), OFFSETS3)
    machine = tmp / "machine.toml"
    machine.write_text(MACHINE)
    for args in (["map", str(csv), "--machine", str(machine), "--degree", "3", "--out",
                  str(tmp / "map")],
                 ["export", str(tmp / "map" / "model.json"), "--format", "linuxcnc",
                  "--set", "backlash=0", "-o",
                  str(tmp / "comp"), "--tables", "lines", "--extrapolation", "model"],
                 ["export", str(tmp / "map" / "model.json"), "--format", "linuxcnc",
                  "--set", "backlash=0", "-o",
                  str(tmp / "comp-lsq")]):  # the defaults: --tables lsq, edge values held
        with pytest.raises(SystemExit) as info:
            main(args)
        assert info.value.code == 0, args
    travel = {"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}  # MACHINE's
    return tmp / "map" / "model.json", tmp / "comp", travel


@pytest.fixture(scope="module")
def mapped(linuxcnc_here: concurrent.futures.Future) -> tuple[Path, Path, dict]:
    """:func:`make_mapped`'s map and tables (made in the background by ``linuxcnc_here``)."""
    return linuxcnc_here.result()


def table_config(travel: dict) -> HeadlessConfig:
    """The table tests' LinuxCNC: HeadlessConfig's, its axes at TABLE_VELOCITY and
    TABLE_ACCELERATION (the moves of :func:`measure`)."""
    return HeadlessConfig(travel, axis_velocity=TABLE_VELOCITY,
                          axis_acceleration=TABLE_ACCELERATION)


def install(comp: Path, folder: Path, travel: dict, config: HeadlessConfig | None = None
            ) -> Path:
    """docs/export-linuxcnc.md, "Installing on the machine": the files next to the machine's
    INI, ini-snippet.ini merged into it (the table tests' :func:`table_config` by default)."""
    ini = (config or table_config(travel)).write(folder)
    for f in comp.iterdir():
        if f.name != "ini-snippet.ini":
            shutil.copy(f, folder / f.name)
    ini.write_text(merge_ini(ini.read_text(), (comp / "ini-snippet.ini").read_text()))
    return ini


def stops(travel: dict) -> tuple[np.ndarray, np.ndarray]:
    """Targets: a sweep up (every joint moving +: forward trims) and one down (reverse trims),
    at table nodes, between nodes and at both ends of the travel."""
    f_up = np.array([0.0, 0.04, 0.1, 0.2, 0.37, 0.5, 0.61, 0.8, 0.93, 1.0])
    f_down = np.array([0.97, 0.7, 0.55, 0.3, 0.15, 0.05, 0.0])
    span = [(lo, hi) for lo, hi in (travel[a] for a in "XYZ")]

    def at(f: np.ndarray) -> np.ndarray:
        return np.array([[lo + fi * (hi - lo) for lo, hi in span] for fi in f])

    return at(f_up), at(f_down)


def approach(bridge, at: np.ndarray, target: np.ndarray) -> None:
    """From ``at`` to ``target``: at FEED to APPROACH_MM short of it along each axis's way
    (an axis that moves no more than that, and one that stays, go with the last move alone),
    then the rest at APPROACH_FEED: every axis ends its way at 2 mm/s at most."""
    way = target - at
    far = np.abs(way) > APPROACH_MM
    if far.any():
        bridge.move(target - np.where(far, APPROACH_MM * np.sign(way), way), FEED)
    bridge.move(target, APPROACH_FEED)


def settled_pins(bridge, names: list[str], cycles: int = 2, reads: int = 1000
                 ) -> dict[str, float]:
    """The HAL pins ``names`` once they stand still: read again until two reads at least
    ``cycles`` servo cycles apart agree, counted on the machine's servo clock
    (:data:`~drivers.linuxcnc_headless.SERVO_CLOCK_PIN`), not on the wall clock: on a busy host
    the uspace servo thread may not run for several periods, and two reads :data:`SETTLE_S`
    apart with no cycle between them agree while a joint still moves. Arrived (the bridge's
    in-position), a joint's trim filter (``backlash-filt``) may still take the last trim step
    of the approach, up to 2 µm · slope ≈ 1e-7 mm, one servo cycle later; a read in that cycle
    shows ``pos-fb`` off ``pos-cmd`` by it."""
    import time

    period = HeadlessConfig.servo_period_ns * 1e-9
    last, last_at = bridge.pins(names), bridge.pins([SERVO_CLOCK_PIN])[SERVO_CLOCK_PIN]
    for _ in range(reads):
        time.sleep(SETTLE_S)
        at = bridge.pins([SERVO_CLOCK_PIN])[SERVO_CLOCK_PIN]
        if at - last_at < (cycles - 0.5) * period:
            continue  # the servo thread has not run enough cycles since the last read
        now = bridge.pins(names)
        if now == last:
            return now
        last, last_at = now, bridge.pins([SERVO_CLOCK_PIN])[SERVO_CLOCK_PIN]
    raise AssertionError(f"LinuxCNC's pins did not settle in {reads} reads (servo clock "
                         f"{last_at} s): {last}")


def measure(ini: Path, travel: dict, messages: list[str] | None = None) -> list[dict]:
    """Start LinuxCNC, enable and home (at 0), visit the stops (:func:`approach`); per stop and
    joint the HAL pins. LinuxCNC's start-up messages are appended to ``messages``."""
    up, down = stops(travel)
    rows = []
    with LinuxCNC(ini, stop_in_background=True) as lc, lc.bridge() as b:
        started = b.enable()
        if messages is not None:
            messages += started["messages"]
        at = np.zeros(3)  # homed where it stands (HOME_SEARCH_VEL = 0), at HOME = 0
        for direction, targets in ((1.0, up), (-1.0, down)):
            for target in targets:
                approach(b, at, target)
                at = target
                pins = settled_pins(b, [f"joint.{j}.{p}" for j in range(3) for p in PINS])
                for j in range(3):
                    row = {p: pins[f"joint.{j}.{p}"] for p in PINS}
                    rows.append({"joint": j, "direction": direction, "target": target[j],
                                 **row})
    return rows


def test_linuxcnc_loader_rules_as_volmap_reads_them(linuxcnc_here, tmp_path: Path) -> None:
    """LinuxCNC's own loader on bad tables, against drivers/sim/compensation.read_comp_file:
    X stops silently at a comment line, Y skips a nominal that does not increase and reads on
    (and has a reverse trim 3 µm from the forward one: used while moving down), Z uses only the
    first 256 of 300 entries."""
    travel = {"X": (0.0, 1000.0), "Y": (0.0, 1000.0), "Z": (0.0, 1000.0)}
    folder = tmp_path / "machine"
    ini = table_config(travel).write(folder)

    def line(q: float, trim: float, reverse: float | None = None) -> str:
        return f"{q:.6f} {trim:.9f} {trim if reverse is None else reverse:.9f}\n"

    ramp = lambda q: 1e-5 * q  # noqa: E731 - 10 µm per m, so a cut table shows
    x = [line(q, ramp(q)) for q in np.arange(0.0, 1001.0, 100.0)]
    x.insert(5, "# a comment line: LinuxCNC stops reading here\n")
    y = [line(q, ramp(q), ramp(q) - 0.003) for q in np.arange(0.0, 1001.0, 100.0)]
    y.insert(4, line(300.0, 0.05))  # 300 again: refused, the rest read
    z = [line(q, ramp(q)) for q in np.linspace(0.0, 1000.0, 300)]
    for name, lines in (("x", x), ("y", y), ("z", z)):
        (folder / f"{name}-comp.txt").write_text("".join(lines))
    snippet = "".join(f"[JOINT_{j}]\nCOMP_FILE = {a}-comp.txt\nCOMP_FILE_TYPE = 1\n"
                      for j, a in enumerate("xyz"))
    ini.write_text(merge_ini(ini.read_text(), snippet))
    messages: list[str] = []
    rows = measure(ini, travel, messages)
    # the motion module's refusals, as LinuxCNC reports them
    assert any("compensation values must increase" in t for t in messages), messages
    assert any("too many compensation entries" in t for t in messages), messages
    tables = [read_comp_file(folder / f"{a}-comp.txt", 1) for a in "xyz"]
    assert tables[0].nominal.size == 5 and tables[1].errors and tables[2].nominal.size == 256
    assert np.allclose(tables[1].forward - tables[1].reverse, 0.003)
    for r in rows:
        table = tables[r["joint"]]
        q = r["pos-cmd"]
        applied = r["motor-pos-fb"] - r["pos-cmd"] - r["motor-offset"]
        assert applied == pytest.approx(float(table.trim(np.array([q]), r["direction"])[0]),
                                        abs=TRIM_TOL_MM), (r["joint"], q)
    # Y moving down used the reverse trims
    y_down = [r for r in rows if r["joint"] == 1 and r["direction"] < 0]
    assert y_down and all(r["backlash-filt"] == pytest.approx(ramp(r["pos-cmd"]) - 0.003,
                                                              abs=TRIM_TOL_MM) for r in y_down)
    # the stops reach beyond each cut: LinuxCNC held the last loaded trim there
    top = [r for r in rows if r["target"] == 1000.0]
    x_top = next(r for r in top if r["joint"] == 0)
    assert x_top["backlash-filt"] == pytest.approx(ramp(400.0), abs=TRIM_TOL_MM)
    z_top = next(r for r in top if r["joint"] == 2)
    assert z_top["backlash-filt"] == pytest.approx(ramp(np.linspace(0, 1000, 300)[255]),
                                                   abs=TRIM_TOL_MM)


# ------------------------------------------------------------------ the machine driver
# (before the table tests that need ``mapped``: its map is made in the background meanwhile)


def estop_from_outside(lc: LinuxCNC) -> None:
    """Press e-stop as an operator would (another program's command to task)."""
    import subprocess

    from drivers.linuxcnc_headless import SYSTEM_PYTHON

    code = ("import linuxcnc; c = linuxcnc.command(); c.state(linuxcnc.STATE_ESTOP); "
            "c.wait_complete()")
    done = subprocess.run([SYSTEM_PYTHON, "-c", code], env=lc._bridge_env(),
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr


def following_error_from_outside(lc: LinuxCNC) -> None:
    """A motor that no longer follows: joint 0's feedback cut from the (simulated) motor and
    held 150 mm away (FERROR = 10 mm)."""
    import subprocess

    from drivers.linuxcnc_headless import SYSTEM_PYTHON

    code = ("import hal; c = hal.component('volmap-test-ferror'); c.ready(); "
            "hal.disconnect('joint.0.motor-pos-fb'); hal.set_p('joint.0.motor-pos-fb', '150')")
    done = subprocess.run([SYSTEM_PYTHON, "-c", code], env=lc._bridge_env(),
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr


def test_driver_moves_refuses_and_reports_typed_faults(linuxcnc_here, tmp_path: Path) -> None:
    """``linuxcnc://``: home, MDI moves in position; outside the machine file's travel nothing is
    sent; not homed, LinuxCNC's own limit refusal, e-stop, a following error and a lost bridge
    arrive as typed faults. The simulated tracker reads the carriages from HAL and applies the
    machine's errors."""
    from drivers.base import DeviceTimeout, EStop, MachineFault, MachineState, OutOfTravel
    from drivers.linuxcnc_machine import LinuxCNCMachine
    from drivers.linuxcnc_tracker import LinuxCNCTracker
    from drivers.serial_tracker import SerialTracker

    travel = {"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
    machine_travel = {a.lower(): v for a, v in travel.items()}
    ini = HeadlessConfig(travel, axis_velocity=AXIS_VELOCITY,
                         axis_acceleration=AXIS_ACCELERATION).write(tmp_path / "machine")
    model = ErrorModel.default()
    station = np.array([-300.0, -300.0, -800.0])
    with LinuxCNC(ini) as lc, lc.bridge() as pins:
        with LinuxCNCMachine(travel=machine_travel, bridge_factory=lc.bridge, home=False) as cold:
            assert cold.state() == MachineState.NOT_HOMED  # e-stop reset and on, not homed
            with pytest.raises(MachineFault) as fault:
                cold.move_to(10.0, 10.0, -10.0, timeout=30.0)
            assert fault.value.code == 4
        machine = LinuxCNCMachine(travel=machine_travel, feed=AXIS_VELOCITY,
                                  bridge_factory=lc.bridge)
        wide = LinuxCNCMachine(travel={**machine_travel, "x": (0.0, 1600.0)}, feed=AXIS_VELOCITY,
                               bridge_factory=lc.bridge, home=False)
        with machine, wide, LinuxCNCTracker(pins, model, station, sigma_offset=0.0,
                                            sigma_ppm=0.0) as sim, \
                SerialTracker(sim.url) as tracker:
            assert machine.state() == MachineState.IN_POSITION
            tracker.home()  # at the home position (0, 0, 0)
            home = model.actual(np.zeros(3))[0]
            for target in ([100.0, 200.0, -300.0], [1400.0, 50.0, -900.0]):
                machine.move_to(*target, timeout=30.0)
                assert machine.position() == pytest.approx(target, abs=1e-6)
                reading = tracker.measure(1).distance
                truth = (np.linalg.norm(model.actual(np.array(target))[0] - station)
                         - np.linalg.norm(home - station))
                assert reading == pytest.approx(truth, abs=1e-9)  # the errors of the model
            before = machine.position()
            with pytest.raises(OutOfTravel):
                machine.move_to(1500.5, 0.0, 0.0, timeout=30.0)
            assert machine.position() == before  # nothing sent
            with pytest.raises(MachineFault) as fault:  # LinuxCNC's limit, not volmap's
                wide.move_to(1550.0, 0.0, 0.0, timeout=30.0)
            assert fault.value.code == 2 and "limit" in str(fault.value)
            estop_from_outside(lc)
            assert machine.state() == MachineState.ESTOP
            with pytest.raises(EStop):
                machine.move_to(10.0, 10.0, -10.0, timeout=30.0)
            machine.connect()  # e-stop reset, on (still homed)
            machine.move_to(10.0, 10.0, -10.0, timeout=30.0)
            following_error_from_outside(lc)
            with pytest.raises(MachineFault) as fault:
                machine.move_to(20.0, 20.0, -20.0, timeout=30.0)
            assert fault.value.code == 1 and "following error" in str(fault.value)
            assert machine.state() == MachineState.FAULT  # LinuxCNC switched the machine off
            machine._bridge.proc.kill()  # the bridge dies
            machine._bridge.proc.wait()
            with pytest.raises(DeviceTimeout):
                machine.move_to(20.0, 20.0, -20.0, timeout=30.0)


# ------------------------------------------------------------------ the tables


def test_exported_tables_load_whole_and_linuxcnc_applies_minus_the_map_error(
        linuxcnc_here, mapped, tmp_path: Path) -> None:
    from app.compensation import load_map

    model_json, comp, travel = mapped
    messages: list[str] = []
    rows = measure(install(comp, tmp_path / "machine", travel), travel, messages)
    assert not [t for t in messages if "compensation" in t], messages  # every entry taken
    m, _ = load_map(model_json)
    worst_node = worst_between = worst_smooth = 0.0
    for axis, j in (("X", 0), ("Y", 1), ("Z", 2)):
        table = read_comp_file(comp / f"{axis.lower()}-comp.txt", 1)
        nodes = table.nominal
        minus_e_nodes = -m.component(f"E{axis}{axis}", nodes)[0]
        # a table cut short would hold its last loaded trim up to the top of the travel: the
        # top must differ from the node below it for this test to see that
        assert abs(minus_e_nodes[-1] - minus_e_nodes[-2]) > 100 * TRIM_TOL_MM
        for r in (r for r in rows if r["joint"] == j):
            q = r["pos-cmd"]
            assert q == pytest.approx(r["target"], abs=1e-6)
            applied = r["motor-pos-fb"] - r["pos-cmd"] - r["motor-offset"]
            assert applied == pytest.approx(r["backlash-filt"], abs=1e-12)
            # the position LinuxCNC shows is the nominal one (the trim subtracted from feedback)
            assert r["pos-fb"] == pytest.approx(q, abs=1e-9)
            # LinuxCNC's rule, independently: linear between the nodes of −E, ends held
            expected = float(np.interp(q, nodes, minus_e_nodes))
            assert applied == pytest.approx(expected, abs=TRIM_TOL_MM), (axis, q)
            # and as volmap's simulated controller predicts (drivers/sim/compensation.py)
            assert applied == pytest.approx(float(table.trim(np.array([q]), r["direction"])[0]),
                                            abs=TRIM_TOL_MM)
            smooth = float(-m.component(f"E{axis}{axis}", np.array([q]))[0][0])
            if np.min(np.abs(nodes - q)) < 1e-6:
                worst_node = max(worst_node, abs(applied - smooth))
            else:
                worst_between = max(worst_between, abs(applied - expected))
                worst_smooth = max(worst_smooth, abs(applied - smooth))
    assert worst_node <= TRIM_TOL_MM  # at the nodes: exactly −E of the map (float32)
    print(f"\nLinuxCNC trims vs −E of the map: nodes {worst_node * 1e6:.4f} nm, between nodes "
          f"vs linear interpolation {worst_between * 1e6:.4f} nm, vs the smooth map "
          f"{worst_smooth * 1e6:.1f} nm (interpolation error of the pitch)")


def without_comp_file(ini_text: str, section: str) -> str:
    """``ini_text`` with the COMP_FILE lines of ``[section]`` removed."""
    out, current = [], None
    for line in ini_text.splitlines():
        if line.strip().startswith("["):
            current = line.strip()[1:-1]
        elif current == section and line.split("=")[0].strip() in ("COMP_FILE",
                                                                    "COMP_FILE_TYPE"):
            continue
        out.append(line)
    return "\n".join(out) + "\n"


def test_backlash_in_the_tables_replaces_joint_backlash(linuxcnc_here, mapped,
                                                        tmp_path: Path) -> None:
    """Review 2, finding 37, in the real LinuxCNC 2.9: with a COMP_FILE, ``[JOINT_n]
    BACKLASH`` is ignored (``compute_screw_comp``), and the tables of ``--set backlash=``
    carry it by LinuxCNC's own ±b/2 rule.

    X: BACKLASH = 0.012 in the INI and the table exported with X b = 0.012: a reversal steps
    the trim by 0.012 (not 0.024: the INI's value is not added on top). Y: BACKLASH = 0.008 and
    no COMP_FILE: LinuxCNC's own ±b/2, the rule X's table reproduces. Z: BACKLASH = 0.005 and
    the table exported with Z b = 0: no reversal step at all — what a volmap table did to a
    machine's backlash compensation before (the finding)."""
    from app.cli import main
    from app.compensation import load_map

    model_json, _, travel = mapped
    comp = tmp_path / "comp"
    with pytest.raises(SystemExit) as info:
        main(["export", str(model_json), "--format", "linuxcnc", "-o", str(comp),
              "--set", "backlash=X=0.012,Y=0.008,Z=0", "--tables", "lines",
              "--extrapolation", "model"])
    assert info.value.code == 0
    ini = install(comp, tmp_path / "machine", travel)
    text = merge_ini(ini.read_text(), "[JOINT_0]\nBACKLASH = 0.012\n[JOINT_1]\n"
                     "BACKLASH = 0.008\n[JOINT_2]\nBACKLASH = 0.005\n")
    ini.write_text(without_comp_file(text, "JOINT_1"))
    messages: list[str] = []
    rows = measure(ini, travel, messages)
    assert not [t for t in messages if "compensation" in t], messages
    m, _ = load_map(model_json)
    half = {0: 0.006, 1: 0.004, 2: 0.0}  # X: the table's b/2; Y: BACKLASH/2; Z: none applied
    steps = {0: [], 1: [], 2: []}
    for j, axis in enumerate("XYZ"):
        previous = 0.0  # homed at 0
        for r in (r for r in rows if r["joint"] == j):
            moved = np.sign(r["target"] - previous)
            previous = r["target"]
            if moved == 0:
                continue  # not moved since start-up: no trim applied yet
            q = r["pos-cmd"]
            applied = r["motor-pos-fb"] - r["pos-cmd"] - r["motor-offset"]
            minus_e = 0.0
            if j != 1:  # the table's trim without backlash: −E, linear between its nodes
                nodes = read_comp_file(comp / f"{axis.lower()}-comp.txt", 1).nominal
                minus_e = float(np.interp(q, nodes, -m.component(f"E{axis}{axis}", nodes)[0]))
            assert applied == pytest.approx(minus_e + moved * half[j], abs=TRIM_TOL_MM), \
                (axis, q, moved)
            steps[j].append(moved * (applied - minus_e))
    assert all(len(s) >= 10 for s in steps.values())
    print("\nLinuxCNC reversal offset (forward - reverse trim beyond the table's −E): "
          + ", ".join(f"{a} {2e3 * np.mean(steps[j]):.3f} µm" for j, a in enumerate("XYZ"))
          + " (X: table with b = 12 µm and BACKLASH = 0.012; Y: BACKLASH = 0.008 alone; Z: "
          "table with b = 0 and BACKLASH = 0.005)")


@pytest.fixture(scope="module")
def volmapkins_installed(linuxcnc_here, tmp_path_factory) -> str:
    """volmap's kinematics module built from the exported source and installed, as
    docs/export-linuxcnc.md tells a user: ``sudo halcompile --install volmapkins.comp``."""
    import subprocess

    from reports.export.linuxcnc_kins import COMP_NAME, VOLMAPKINS_COMP

    reason = None
    if shutil.which("halcompile") is None:
        reason = "halcompile is missing (apt-get install -y linuxcnc-uspace-dev)"
    elif not os.access("/usr/lib/linuxcnc/modules", os.W_OK):
        reason = "cannot install a LinuxCNC module here (/usr/lib/linuxcnc/modules: not root)"
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true and {reason}")
        pytest.skip(reason)
    folder = tmp_path_factory.mktemp("kins")
    (folder / COMP_NAME).write_text(VOLMAPKINS_COMP)
    built = subprocess.run(["halcompile", "--install", COMP_NAME], cwd=folder,
                           capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stdout + built.stderr
    return "volmapkins"


def test_volmapkins_compensates_squareness_and_scale_in_linuxcnc_29(
        volmapkins_installed, mapped, tmp_path: Path) -> None:
    """``--kinematics volmapkins --scale matrix``: LinuxCNC 2.9 runs joint = C·p (squareness
    and scale) plus the tables' trims; the motors end at p − (the map's positioning and
    squareness error at p) to second order, as volmap's simulated controller predicts."""
    from app.cli import main
    from app.compensation import load_map
    from drivers.sim.compensation import load_compensation, read_matrixkins

    model_json, _, travel = mapped
    comp = tmp_path / "comp"
    with pytest.raises(SystemExit) as info:
        main(["export", str(model_json), "--format", "linuxcnc",
              "--set", "backlash=0", "-o", str(comp),
              "--kinematics", "volmapkins", "--scale", "matrix", "--tables", "lines",
              "--extrapolation", "model"])
    assert info.value.code == 0
    ini = install(comp, tmp_path / "machine", travel)
    assert "HALFILE = LIB:basic_sim.tcl" in ini.read_text()  # HALFILE added, not replaced
    messages: list[str] = []
    rows = measure(ini, travel, messages)
    assert not [t for t in messages if "compensation" in t], messages
    c = read_matrixkins(comp / "volmapkins.hal", "volmapkins")
    assert abs(c[0, 1]) > 1e-6 and abs(c[0, 0] - 1.0) > 1e-7  # squareness and scale in C
    predicted = load_compensation(comp)
    m, _ = load_map(model_json)
    sq = {k: m.scalar(k)[0] for k in ("EC0Y", "EB0Z", "EA0Z")}
    worst_sim = worst_map = 0.0
    n_stops = len(rows) // 3
    for k in range(n_stops):
        stop = sorted(rows[3 * k: 3 * k + 3], key=lambda r: r["joint"])
        p = np.array([r["target"] for r in stop])
        direction = np.full(3, stop[0]["direction"])
        joint = np.array([r["pos-cmd"] for r in stop])
        np.testing.assert_allclose(joint, c @ p, atol=1e-9)  # volmapkins: joint = C·p
        motor = np.array([r["motor-pos-fb"] - r["motor-offset"] for r in stop])
        sim = p + predicted.correction(p, direction)[0]
        worst_sim = max(worst_sim, float(np.max(np.abs(motor - sim))))
        e = [m.component(f"E{a}{a}", np.array([p[i]]))[0][0] for i, a in enumerate("XYZ")]
        linear_error = np.array([e[0] - sq["EC0Y"] * p[1] + sq["EB0Z"] * p[2],
                                 e[1] - sq["EA0Z"] * p[2], e[2]])
        worst_map = max(worst_map, float(np.max(np.abs(motor - (p - linear_error)))))
    assert worst_sim <= TRIM_TOL_MM
    print(f"\nvolmapkins in LinuxCNC 2.9: motors vs volmap's simulated controller "
          f"{worst_sim * 1e6:.3f} nm, vs p − (positioning + squareness error of the map) "
          f"{worst_map * 1e6:.1f} nm")
    assert worst_map < 2e-5  # interpolation between table nodes (≈10 nm) + second order


# ------------------------------------------------------------------ the closed loop


LOOP_MACHINE = """
[machine]
name = "LinuxCNC 2.9 headless, simulated bridge CMM errors"
kind = "cmm"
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
pitch = 100.0
[kinematics]
tool_chain = ["Y", "X", "Z"]
work_chain = []
reference = { X = 0.0, Y = 0.0, Z = 0.0 }
[controller]
kind = "linuxcnc"
feed = 40000.0
"""


@pytest.fixture
def sessions(tmp_path: Path) -> Iterator[Path]:
    """Where the closed loop's sessions go: a folder in /dev/shm (tmpfs: the journal's fsync
    after every reading costs nothing there, 3–8 ms a reading on this disk) when there is one,
    else ``tmp_path``. That the journal is durable is tested where it is written, as the
    sequence of its system calls (tests/test_journal_durability.py); here it is the same
    journal on a faster file system."""
    import tempfile

    shm = Path("/dev/shm")
    if not (shm.is_dir() and os.access(shm, os.W_OK)):
        yield tmp_path
        return
    folder = Path(tempfile.mkdtemp(prefix="volmap-loop-", dir=shm))
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def run_loop(ini: Path, plan_path: Path, session: Path, model: ErrorModel, seed: int) -> None:
    """``volmap run PLAN --machine linuxcnc:// --yes`` against the headless LinuxCNC, the
    simulated tracker reading the carriages from HAL."""
    from rich.console import Console

    from app.cli.run import execute
    from drivers.linuxcnc_tracker import LinuxCNCTracker

    quiet = Console(stderr=True, quiet=True)
    with LinuxCNC(ini, stop_in_background=True) as lc, lc.bridge() as pins, \
            LinuxCNCTracker(pins, model, seed=seed) as sim:
        run = execute(plan_path, "linuxcnc://", sim.url, session, resume=False, yes=True,
                      operator="test", force=False, console=quiet)
    assert run["status"] == "finished", run


def map_session(session: Path, plan_path: Path) -> Path:
    """The adjustment and the error map of a session (degree 3); the map's model.json."""
    from app.adjustment import SolveOptions, adjust
    from app.cli.map import make_map
    from app.session import session_to_table
    from procedures.plan import load_plan

    plan = load_plan(plan_path)
    table = session_to_table(session)
    net = table.to_network(relative=True)
    result = adjust(net, SolveOptions(sigma_offset=plan.measure.sigma_offset_mm,
                                      sigma_ppm=plan.measure.sigma_ppm))
    out = session.with_suffix(".map")
    make_map(table, net, result, plan.machine, 3, (0.0, 0.0, 0.0), out, "loop")
    return out / "model.json"


def calibrate(ini: Path, plan_path: Path, session: Path, model: ErrorModel, seed: int) -> Path:
    """A calibration through LinuxCNC (:func:`run_loop`) and its map; the map's model.json."""
    run_loop(ini, plan_path, session, model, seed)
    return map_session(session, plan_path)


def background() -> concurrent.futures.ProcessPoolExecutor:
    """One worker process at nice 10 for CPU work that does not need LinuxCNC (a map, table
    fits), done while LinuxCNC runs; nice, so that the loop's moves and readings keep their
    priority. Spawned, not forked: a pytest-xdist worker has threads, whose locks a fork could
    copy held (its ~1 s of imports are off the critical path)."""
    import multiprocessing

    return concurrent.futures.ProcessPoolExecutor(
        1, mp_context=multiprocessing.get_context("spawn"), initializer=os.nice,
        initargs=(10,))


def loop_setup(folder: Path) -> tuple[Path, ErrorModel, HeadlessConfig, dict]:
    """The closed loop's plan (written into ``folder`` with its machine file), the simulated
    machine's errors, the LinuxCNC configuration and the travel (also bench/linuxcnc_stop.py)."""
    import re

    from app.cli.demo import QUICK_MEASURE
    from procedures.machine import load_machine
    from procedures.plan import starter_plan

    travel = {"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
    machine_path, plan_path = folder / "machine.toml", folder / "plan.toml"
    machine_path.write_text(LOOP_MACHINE)
    text = starter_plan(load_machine(machine_path), machine_path.name)
    for key, value in QUICK_MEASURE.items():  # the demo plan: 3 × 12 points, 3 offsets
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    # without its fifth station (front middle): 4 stations, 432 stops, not 540 (a stop is
    # ~40 ms of LinuxCNC, three calibrations). Four stations at four heights still measure
    # every point with redundancy (4 ranges, 3 coordinates; the network's redundancy 96); on
    # the simulated world (bench/loop_stations.py, seeds 1-5) the map's u of EXX, EYY, EZZ at
    # the table nodes grows by 3-12 % and the smallest max |z| before compensation is
    # 92 (104 with 5 stations), against the 13.5 the closed loop asks for
    text, dropped = re.subn(r'(?m)^\[\[stations\]\]\nid = "S5"\n.*\n\n?', "", text)
    assert dropped == 1
    plan_path.write_text(text)
    # the default bridge CMM with ten times its positioning errors (a machine with
    # uncompensated screws: 20–50 µm over the travel), so that the map sees them clearly
    base = ErrorModel.default()
    comps = {k: tuple(10 * c for c in v) if k in ("EXX", "EYY", "EZZ") else v
             for k, v in base.components.items()}
    model = ErrorModel(base.tool_chain, base.work_chain, comps, dict(base.squareness))
    return plan_path, model, loop_config(travel), travel


def loop_config(travel: dict) -> HeadlessConfig:
    """The closed loop's LinuxCNC: axes (and joints) at 40 m/s and 4e6 mm/s², LOOP_MACHINE's
    feed; a stop's move ~20–60 ms (at 20 m/s and 1e6 mm/s²: 45–115 ms, most of a stop).

    The trims LinuxCNC holds at a stop are those of its last moving servo cycle, short of the
    target by more the harder the axes brake (FEED): measured by bench/linuxcnc_trim_hold.py
    on the tables of this loop's errors (slopes ≤ 5e-5), |held trim − table at the target| over
    200 stops: max 7.0 nm, RMS 1.9 nm at 4e6 mm/s² (1.9 / 0.45 nm at 1e6, 17 / 4.4 nm at 1e7).
    The u of the test's z-scores is ≥ 0.09 µm (printed): ≤ 0.08 u, against the z limit of 4.5.
    The comp filter's blind window (issue 12) moves to 1–2 mm, still far above any trim
    step."""
    return HeadlessConfig(travel, axis_velocity=40000.0, axis_acceleration=4.0e6,
                          joint_acceleration=4.0e6)


def test_closed_loop_through_linuxcnc(linuxcnc_here, helper, tmp_path: Path, sessions: Path
                                      ) -> None:
    """Calibrate a headless LinuxCNC with a demo-like plan, map, export (defaults: trivkins),
    restart LinuxCNC with the export merged as the docs say, calibrate again: the positioning
    errors are gone to within the maps' accuracy, as volmap's simulated controller predicts."""
    from app.cli import main
    from app.compensation import load_map

    plan_path, model, fast, travel = loop_setup(tmp_path)
    first = calibrate(fast.write(tmp_path / "before"), plan_path, sessions / "before.h5", model,
                      seed=1)
    comp, comp_lsq = tmp_path / "comp", tmp_path / "comp-lsq"
    for args in (
            # the tables of the components on the reference lines (not the least-squares tables
            # for the volume, which trade the error on those lines for the rest): gone on the
            # axes
            ["--tables", "lines", "--extrapolation", "model", "-o", str(comp)],
            ["-o", str(comp_lsq)]):  # the defaults: --tables lsq, edge values held
        with pytest.raises(SystemExit) as info:
            main(["export", str(first), "--format", "linuxcnc", "--set", "backlash=0", *args])
        assert info.value.code == 0
    # the least-squares tables' columns (map 1's alone) while LinuxCNC runs the second and
    # third calibrations, map 2 while it runs the third
    columns = helper.submit(table_columns, first)
    run_loop(install(comp, tmp_path / "after", travel, fast), plan_path, sessions / "after.h5",
             model, seed=2)
    second = helper.submit(map_session, sessions / "after.h5", plan_path)
    third = calibrate(install(comp_lsq, tmp_path / "after-lsq", travel, fast), plan_path,
                      sessions / "after-lsq.h5", model, seed=3)
    second, columns = second.result(), columns.result()

    m1, _ = load_map(first)
    m2, _ = load_map(second)
    from drivers.sim.compensation import load_compensation
    from drivers.sim.machine_model import MachineSim

    # what `volmap sim --compensation comp/` predicts: the simulated machine with the tables
    predictor = MachineSim(model=model, compensation=load_compensation(comp))
    # z-scores at the table nodes (≤ 16 per axis, 40 in all): |z| < 4.5 fails a correct
    # implementation with probability ≤ 40 · 6.8e-6 = 2.7e-4 (Bonferroni), below 0.1 %.
    limit = 4.5
    report = {}
    for axis in "XYZ":
        name = f"E{axis}{axis}"
        q = read_comp_file(comp / f"{axis.lower()}-comp.txt", 1).nominal
        e1, u1 = m1.component(name, q)
        e2, u2 = m2.component(name, q)
        i = "XYZ".index(axis)
        along = np.zeros((q.size, 3))
        along[:, i] = q  # on the axis through the reference: the error there is EXX alone
        predicted = (predictor.reflector_at(along) - along)[:, i]
        # = true error − map 1, up to the second order (EXX looked up at x + trim: ≤ 3 nm)
        assert predicted == pytest.approx(model.component(name, q) - e1, abs=1e-5)
        u = np.sqrt(u1**2 + u2**2)
        ok = u > 0  # the reference node is zero by definition
        report[name] = {
            "before_um": float(np.sqrt(np.mean(e1**2))) * 1e3,
            "after_um": float(np.sqrt(np.mean(e2**2))) * 1e3,
            "predicted_um": float(np.sqrt(np.mean(predicted**2))) * 1e3,
            "u_um": float(np.sqrt(np.mean(u2**2))) * 1e3,
            "u_min_um": float(np.min(u[ok])) * 1e3,
            "z_before": float(np.max(np.abs(e1[ok]) / u1[ok])),
            "z_after": float(np.max(np.abs(e2[ok]) / u[ok])),
            "z_vs_prediction": float(np.max(np.abs(e2 - predicted)[ok] / u[ok]))}
        r = report[name]
        print(f"\n{name}: RMS {r['before_um']:.2f} µm before, {r['after_um']:.2f} µm after "
              f"(map u {r['u_um']:.2f} µm, u of the z-scores ≥ {r['u_min_um']:.2f} µm), "
              f"predicted after {r['predicted_um']:.2f} µm; max |z| "
              f"before {r['z_before']:.1f}, after {r['z_after']:.2f}, after vs predicted "
              f"{r['z_vs_prediction']:.2f}")
    for name, r in report.items():
        # the test has power: errors were there. With u_after ≈ u_before (u = √(u1² + u2²)
        # ≈ √2 u1), tables that leave a fraction f of the error at the worst node fail
        # z_after < 4.5 once f > 4.5 √2 / z_before: f > 7 % at the smallest z_before seen on
        # 432 stops, 92 (bench/loop_stations.py; 6 % at 104 with the 540 stops of 5 stations)
        assert r["z_before"] > 3 * limit, (name, r)
        assert r["z_after"] < limit, (name, r)  # gone to within the maps' accuracy
        assert r["z_vs_prediction"] < limit, (name, r)  # as the simulated controller predicts
    lsq_closed_loop(first, third, model, comp_lsq, columns)


@contextlib.contextmanager
def shared_design_matrices() -> Iterator[None]:
    """Within: ``app.errormap.model.design`` evaluated once per (kinematics, parameters,
    points, tool offsets), as seen by the modules of app/errormap that call it.

    The unit maps of one map (:func:`table_columns`) share its kinematics and parameters and
    differ only in the coefficients, and each table fit evaluates the same design matrices on
    the same points: 57 fits took 10.7 s of CPU, 95 % of it in ``design``. The matrices are
    read-only, so that a caller writing into one fails instead of changing the next result."""
    from app.errormap import assess, direct, identify, model, volumetric

    original = model.design
    memo: dict[tuple, tuple[np.ndarray, tuple]] = {}

    def design(kin, params, p, t):
        p, t = np.asarray(p, dtype=float), np.asarray(t, dtype=float)
        key = (id(kin), tuple(map(id, params)), p.shape, p.tobytes(), t.shape, t.tobytes())
        if key not in memo:  # the objects kept with the matrix: their ids stay theirs
            a = original(kin, params, p, t)
            a.flags.writeable = False
            memo[key] = (a, (kin, tuple(params)))
        return memo[key][0]

    with pytest.MonkeyPatch.context() as patch:
        for module in (assess, direct, identify, volumetric):
            if getattr(module, "design", None) is original:
                patch.setattr(module, "design", design)
        yield


def unit_maps(m) -> list:
    """The map with each coefficient set to 1 and the others to 0: the values of a map (and of
    the tables fitted to it) are linear in its coefficients, these are the columns."""
    import dataclasses

    out = []
    for k in range(m.coef.size):
        unit = np.zeros_like(m.coef)
        unit[k] = 1.0
        out.append(dataclasses.replace(m, coef=unit))
    return out


def table_columns(model_json: Path) -> dict[str, dict]:
    """The least-squares positioning tables of a map as ``volmap export`` fits them, per axis:
    ``table`` (T_X at the nodes, mm), ``status`` (of each node) and ``columns`` (T_X of each
    unit map, one column per coefficient: the tables' Jacobian)."""
    from app.compensation import compensation_input, load_map
    from reports.export.tables import fit_tables

    m1, data = load_map(model_json)
    pitch = data["kinematics"]["pitch"]

    def fit(m):
        return fit_tables(compensation_input(m, data, pitch), "positioning")

    f1 = fit(m1)
    with shared_design_matrices():
        t_cols = [fit(u) for u in unit_maps(m1)]
    return {axis: {"table": f1.table(axis, axis), "status": np.asarray(f1.status[axis]),
                   "columns": np.column_stack([c.table(axis, axis) for c in t_cols])}
            for axis in "XYZ"}


def lsq_closed_loop(model_json: Path, third: Path, model: ErrorModel, comp: Path,
                    columns: dict[str, dict]) -> None:
    """The default export (``--tables lsq``, edge values held) of the first map, ``comp``, in
    the same LinuxCNC, calibrated again (map 3, ``third``): the positioning residual the third
    map measures along each axis matches what ``volmap sim --compensation`` predicts for those
    tables.

    The least-squares tables T are not −EXX: they average the Abbe effects of the angular
    errors over the volume, so along the axes they leave a residual EXX − T_X, the prediction.
    Compared at the nodes inside the measured range, as differences to the measured node q0
    nearest the reference: map 3 is zero at the reference position, which lies outside the
    measured range here, where it extrapolates while the tables hold their edge value (and a
    constant goes into the frame terms). Uncertainty: map 3's EXX(q) − EXX(q0) and the tables'
    T_X(q) − T_X(q0) are linear in the maps' coefficients, u² = diag(J·cov·Jᵀ), J column k the
    value with coefficient k set to 1 and the others 0; map 1 and map 3 are independent draws,
    so u² = u3² + u_T² (the tables' columns: :func:`table_columns`). z-scores at ≤ 40 nodes,
    |z| < 4.5: false failure ≤ 40 · 6.8e-6 = 2.7e-4
    (Bonferroni), below 0.1 %."""
    from app.compensation import load_map
    from drivers.sim.compensation import load_compensation
    from drivers.sim.machine_model import MachineSim

    m1, _ = load_map(model_json)
    m3, _ = load_map(third)
    m3_cols = unit_maps(m3)
    predictor = MachineSim(model=model, compensation=load_compensation(comp))
    limit = 4.5
    nodes = 0
    for axis in "XYZ":
        name, i = f"E{axis}{axis}", "XYZ".index(axis)
        q = read_comp_file(comp / f"{axis.lower()}-comp.txt", 1).nominal
        t1 = columns[axis]  # the tables as the export fits them; the columns add up to them
        np.testing.assert_allclose(read_comp_file(comp / f"{axis.lower()}-comp.txt", 1).forward,
                                   -t1["table"], atol=5.1e-10)
        inside = t1["status"] == "measured"
        q_in = q[inside]
        k0 = int(np.argmin(np.abs(q_in)))  # the measured node nearest the reference

        def diff(v: np.ndarray, k0: int = k0) -> np.ndarray:
            """v at the measured nodes but q0, minus v at q0."""
            return np.delete(v - v[k0], k0)

        j_t = np.apply_along_axis(diff, 0, t1["columns"][inside])
        np.testing.assert_allclose(j_t @ m1.coef, diff(t1["table"][inside]), atol=1e-12)
        u_t = np.sqrt(np.einsum("ij,jk,ik->i", j_t, m1.cov, j_t))
        j_3 = np.column_stack([diff(c.component(name, q_in)[0]) for c in m3_cols])
        e3 = diff(m3.component(name, q_in)[0])
        np.testing.assert_allclose(j_3 @ m3.coef, e3, atol=1e-12)
        u3 = np.sqrt(np.einsum("ij,jk,ik->i", j_3, m3.cov, j_3))
        along = np.zeros((q_in.size, 3))
        along[:, i] = q_in
        predicted = diff((predictor.reflector_at(along) - along)[:, i])
        u = np.sqrt(u3**2 + u_t**2)
        z = np.abs(e3 - predicted) / u
        nodes += z.size
        print(f"\n{name} after the least-squares tables, {z.size} measured nodes vs "
              f"{q_in[k0]:g} mm: RMS {np.sqrt(np.mean(e3**2)) * 1e3:.2f} µm measured, "
              f"{np.sqrt(np.mean(predicted**2)) * 1e3:.2f} µm predicted (u: map "
              f"{np.sqrt(np.mean(u3**2)) * 1e3:.2f}, tables {np.sqrt(np.mean(u_t**2)) * 1e3:.2f}"
              f" µm); max |z| vs prediction {z.max():.2f}, max |z| vs 0 "
              f"{np.max(np.abs(e3) / u):.1f}")
        assert z.max() < limit, (name, z)
    assert nodes <= 40


def test_default_least_squares_tables_in_linuxcnc(linuxcnc_here, mapped, tmp_path: Path
                                                   ) -> None:
    """The default export (``--tables lsq``, hold): LinuxCNC's trims equal minus the fitted
    tables (reports/export/tables.fit_tables, recomputed here from the map) at the nodes,
    interpolate linearly between them (LinuxCNC's comp loader and motion module), and beyond
    the measured range hold the fitted value at the measured edge."""
    from app.compensation import compensation_input, load_map
    from reports.export.tables import fit_tables

    model_json, lines_comp, travel = mapped
    comp = lines_comp.parent / "comp-lsq"
    messages: list[str] = []
    rows = measure(install(comp, tmp_path / "machine", travel), travel, messages)
    assert not [t for t in messages if "compensation" in t], messages  # every entry taken
    m, data = load_map(model_json)
    inp = compensation_input(m, data, data["kinematics"]["pitch"])
    fit = fit_tables(inp, "positioning")
    snippet = (comp / "ini-snippet.ini").read_text(encoding="utf-8")
    assert fit.summary() in snippet
    worst_node = worst_between = worst_held = 0.0
    outside = still = 0
    for axis, j in (("X", 0), ("Y", 1), ("Z", 2)):
        table = read_comp_file(comp / f"{axis.lower()}-comp.txt", 1)
        nodes = table.nominal
        minus_t = -fit.table(axis, axis)
        np.testing.assert_array_equal(nodes, fit.positions[axis])
        # the file holds −T to its 9 decimals
        np.testing.assert_allclose(table.forward, minus_t, rtol=0, atol=5.1e-10)
        lo, hi = fit.volume[axis]
        assert fit.volume[axis] == tuple(data["measured_range_mm"][axis])
        assert f"axis {axis} nodes: {fit.extent(axis).split(': ', 1)[1]}" in snippet
        held_lo, held_hi = np.interp([lo, hi], nodes, minus_t)  # the fit at the measured edge
        moved = False
        for r in (r for r in rows if r["joint"] == j):
            q = r["pos-cmd"]
            assert q == pytest.approx(r["target"], abs=1e-6)
            applied = r["motor-pos-fb"] - r["pos-cmd"] - r["motor-offset"]
            moved = moved or abs(q) > 1e-6  # homed at 0 without a move (HOME_SEARCH_VEL = 0)
            if not moved:
                # compute_screw_comp keeps the previous correction while the joint stands
                # still: until its first move the trim is 0 (these tables are not 0 at home)
                assert applied == 0.0
                still += 1
                continue
            # LinuxCNC's rule, independently: linear between the nodes, ends held
            expected = float(np.interp(q, nodes, minus_t))
            assert applied == pytest.approx(expected, abs=TRIM_TOL_MM), (axis, q)
            if np.min(np.abs(nodes - q)) < 1e-6:
                worst_node = max(worst_node, abs(applied - expected))
            else:
                worst_between = max(worst_between, abs(applied - expected))
            # beyond the measured range, past the edge node: the value at the measured edge
            below = nodes[nodes < lo - 1e-9]
            above = nodes[nodes > hi + 1e-9]
            if (below.size and q <= below.max() + 1e-9) or (above.size
                                                            and q >= above.min() - 1e-9):
                outside += 1
                held = held_lo if q < lo else held_hi
                worst_held = max(worst_held, abs(applied - held))
                assert applied == pytest.approx(held, abs=TRIM_TOL_MM), (axis, q)
    assert outside >= 6  # the stops at both ends of every travel lie beyond the measured range
    assert max(worst_node, worst_between) <= TRIM_TOL_MM
    print(f"\nLinuxCNC trims vs −(least-squares tables): nodes {worst_node * 1e6:.4f} nm, "
          f"between nodes {worst_between * 1e6:.4f} nm, beyond the measured range vs the fit at "
          f"the measured edge {worst_held * 1e6:.4f} nm ({outside} stops); {still} stops at "
          "home before the first move: trim 0")


# ------------------------------------------------------------------ without LinuxCNC


def test_merge_ini_as_the_docs_say() -> None:
    """docs/export-linuxcnc.md step 3: keys into their sections, a key already there replaced,
    HALFILE added after the ones there, missing sections appended, snippet comments dropped."""
    from drivers.sim.compensation import read_ini

    base = ("[HAL]\nHALFILE = core.hal\n\n[JOINT_0]\nTYPE = LINEAR\nCOMP_FILE = old.txt\n"
            "# COMP_FILE = a comment stays\n\n[JOINT_1]\nTYPE = LINEAR\n")
    snippet = ("# volmap: a comment\n[KINS]\nKINEMATICS = volmapkins\n[HAL]\n"
               "HALFILE = volmapkins.hal\n[JOINT_0]\nCOMP_FILE = x-comp.txt\n"
               "COMP_FILE_TYPE = 1\n[JOINT_1]\nCOMP_FILE = y-comp.txt\n")
    merged = merge_ini(base, snippet)
    lines = merged.splitlines()
    assert lines.index("HALFILE = core.hal") < lines.index("HALFILE = volmapkins.hal")
    assert "COMP_FILE = old.txt" not in lines and "# COMP_FILE = a comment stays" in lines
    assert "# volmap: a comment" not in lines
    ini = read_ini_text(merged, read_ini)
    assert ini["JOINT_0"] == {"TYPE": "LINEAR", "COMP_FILE": "x-comp.txt", "COMP_FILE_TYPE": "1"}
    assert ini["JOINT_1"] == {"TYPE": "LINEAR", "COMP_FILE": "y-comp.txt"}
    assert ini["KINS"] == {"KINEMATICS": "volmapkins"}
    assert merge_ini(merged, snippet) == merged  # merging twice changes nothing


def read_ini_text(text: str, reader) -> dict:
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".ini", delete=False) as f:
        f.write(text)
    try:
        return reader(f.name)
    finally:
        os.unlink(f.name)


class FakeBridge:
    """Answers like drivers/linuxcnc_bridge.py; records the requests."""

    def __init__(self, replies: dict) -> None:
        self.replies, self.calls = replies, []

    def call(self, op: str, **args) -> dict:
        from drivers.linuxcnc_headless import LinuxCNCError

        self.calls.append((op, args))
        reply = self.replies.get(op, {"ok": True})
        if isinstance(reply, LinuxCNCError):
            raise reply
        return reply

    def close(self) -> None:
        pass


def test_driver_contract_without_linuxcnc() -> None:
    """Travel refused before anything is sent, F in mm/min, faults typed, a stop after a failed
    move (holds where LinuxCNC is not installed too)."""
    from drivers.base import DeviceTimeout, EStop, MachineFault, OutOfTravel
    from drivers.linuxcnc_headless import LinuxCNCError
    from drivers.linuxcnc_machine import LinuxCNCMachine

    travel = {"x": (0.0, 100.0), "y": (0.0, 100.0), "z": (-50.0, 0.0)}
    bridge = FakeBridge({})
    m = LinuxCNCMachine(travel=travel, feed=25.0, bridge_factory=lambda: bridge)
    m.connect()
    assert bridge.calls == [("enable", {"home": True})]
    for bad in ((100.001, 0.0, 0.0), (0.0, -1e-9, 0.0), (0.0, 0.0, float("nan"))):
        with pytest.raises(OutOfTravel):
            m.move_to(*bad, timeout=1.0)
    assert len(bridge.calls) == 1  # nothing sent
    m.move_to(50.0, 50.0, -25.0, timeout=7.0)
    assert bridge.calls[-1] == ("move", {"target": [50.0, 50.0, -25.0], "feed": 1500.0,
                                         "timeout": 7.0})
    for fault, kind in (("estop", EStop), ("following_error", MachineFault),
                        ("limit", MachineFault), ("not_homed", MachineFault),
                        ("timeout", DeviceTimeout), ("connection", DeviceTimeout)):
        bridge.replies["move"] = LinuxCNCError("x", fault)
        bridge.calls.clear()
        with pytest.raises(kind):
            m.move_to(1.0, 1.0, -1.0, timeout=1.0)
        assert [op for op, _ in bridge.calls] == ["move", "stop"], fault  # then a safe stop


def test_the_lock_of_an_enclosing_flock_counts_as_held(tmp_path: Path, wait_until) -> None:
    """``flock LOCK pytest ...`` (docs/testing.md): a LinuxCNC started inside uses the lock its
    ancestor holds (its own open of the file would wait on it for ever); a lock held by a
    process that is not an ancestor is not taken as ours."""
    import subprocess
    import sys

    lock = tmp_path / "lock"
    lock.touch()
    probe = [sys.executable, "-c", "import sys; from pathlib import Path; "
             "from drivers.linuxcnc_headless import held_by_ancestor; "
             "print(held_by_ancestor(Path(sys.argv[1])))", str(lock)]
    root = Path(__file__).resolve().parents[1]

    def run(cmd: list[str]) -> str:
        done = subprocess.run(cmd, capture_output=True, text=True, cwd=root, timeout=60)
        assert done.returncode == 0, done.stderr
        return done.stdout.strip()

    assert run(probe) == "False"
    assert run(["flock", str(lock), *probe]) == "True"
    assert run(["flock", str(lock), "sh", "-c", '"$@"', "sh", *probe]) == "True"  # grandchild
    def held() -> bool:
        with open(lock) as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
            return False

    holder = subprocess.Popen(["flock", str(lock), "cat"], stdin=subprocess.PIPE)
    try:
        wait_until(held, "flock to take the lock")
        assert run(probe) == "False"  # held, but not by an ancestor
    finally:
        holder.communicate(b"", timeout=30)


def test_a_start_waits_for_the_shutdowns_left_running(tmp_path: Path, monkeypatch) -> None:
    """``stop(wait=False)`` (``stop_in_background``) returns at once; the next start in this
    process waits for that shutdown before it takes the lock (which a ``flock LOCK_PATH
    pytest`` counts as held: one LinuxCNC at a time rests on this wait). A shutdown that takes
    0.3 s, without LinuxCNC (the script's process faked)."""
    import threading

    ini = HeadlessConfig({"X": (0.0, 1.0), "Y": (0.0, 1.0), "Z": (0.0, 1.0)}).write(tmp_path)
    ended = threading.Event()

    class SlowScript:
        pid = -1

        def wait(self, timeout=None) -> int:
            ended.wait(0.3)
            return 0

    old = LinuxCNC(ini, stop_in_background=True)
    old.proc, old._log_file = SlowScript(), open(tmp_path / "old.log", "wb")
    old.__exit__(None, None, None)
    assert old.proc is not None  # still shutting down: the call returned before the end
    seen = []

    class Refused(Exception):
        pass

    def acquire() -> None:
        seen.append(old.proc)
        raise Refused

    new = LinuxCNC(ini)
    monkeypatch.setattr(new, "_acquire", acquire)
    with pytest.raises(Refused):
        new.start()
    assert seen == [None] and old._log_file.closed  # the old one had ended first
