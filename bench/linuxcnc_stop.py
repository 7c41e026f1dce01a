"""Where a stop's time goes in a 432-stop calibration (the closed loop) through LinuxCNC 2.9.

The closed loop of tests/test_linuxcnc.py (its plan, machine errors and LinuxCNC configuration:
``loop_setup``) run once with ``volmap run``'s :func:`app.cli.run.execute`, the simulated
tracker reading the carriages from HAL. Each operation is timed where it happens, by wrapping
the method (this script only; nothing of volmap is changed):

- ``stop``: one stop of the engine (move, settle, measure, checkpoint), ``RunEngine._run_stop``;
- ``move``: ``LinuxCNCMachine.move_to`` (the request to the bridge and its reply), and inside
  the bridge ``c.mdi`` and the wait for arrival (the bridge's ``mdi_s``, ``wait_s``);
- ``MEAS?``, ``ENV?``: the tracker requests of a reading (``SerialTracker.query``); inside
  ``MEAS?`` the simulated tracker's HAL read (``HalReflector.carriages``, in its server thread);
- ``journal``: ``Journal._write`` (the write and its ``os.fsync``), and ``fsync`` alone;
- ``start``, ``enable``, ``close``: LinuxCNC's start-up (until task answers), the driver's
  connect (e-stop reset, on, home, MDI), LinuxCNC's shutdown.

Per operation: count, total wall, median and 90th percentile wall, and the median CPU time of
the calling thread (``time.thread_time``: the test process's share; the bridges and LinuxCNC
are other processes). CPU per process: this process (``os.times``) and LinuxCNC's processes and
the bridges (``/proc/PID/stat`` utime + stime, read just before the shutdown: every process
whose environment carries this instance's ``RTAPI_FIFO_PATH``). The load average is printed:
on a shared machine the wall times grow with it, the CPU times much less.

Usage: ``flock /tmp/volmap-linuxcnc.lock .venv/bin/python bench/linuxcnc_stop.py [--sessions
DIR] [--json]``.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import app.journal as journal_module  # noqa: E402
from app.cli.run import execute  # noqa: E402
from drivers import (  # noqa: E402
    linuxcnc_headless,
    linuxcnc_machine,
    linuxcnc_tracker,
    serial_tracker,
)
from procedures import engine  # noqa: E402
from tests.test_linuxcnc import loop_setup  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


class Timings:
    """Wall and thread-CPU durations per operation name."""

    def __init__(self) -> None:
        self.wall: dict[str, list[float]] = defaultdict(list)
        self.cpu: dict[str, list[float]] = defaultdict(list)

    def add(self, name: str, wall: float, cpu: float | None = None) -> None:
        self.wall[name].append(wall)
        if cpu is not None:
            self.cpu[name].append(cpu)

    def wrap(self, owner: object, attr: str, name=None) -> None:
        """Time ``owner.attr`` under ``name`` (a string, or a function of the call's
        arguments returning one)."""
        original = getattr(owner, attr)

        @functools.wraps(original)
        def timed(*args, **kwargs):
            label = name(*args, **kwargs) if callable(name) else (name or attr)
            w0, c0 = time.perf_counter(), time.thread_time()
            try:
                return original(*args, **kwargs)
            finally:
                self.add(label, time.perf_counter() - w0, time.thread_time() - c0)

        setattr(owner, attr, timed)

    def rows(self) -> list[dict]:
        out = []
        for name, values in self.wall.items():
            values = sorted(values)
            cpu = self.cpu.get(name)
            out.append({"op": name, "n": len(values), "total_s": round(sum(values), 3),
                        "median_ms": round(1e3 * statistics.median(values), 2),
                        "p90_ms": round(1e3 * values[int(0.9 * (len(values) - 1))], 2),
                        "cpu_median_ms": round(1e3 * statistics.median(cpu), 2) if cpu
                        else None})
        return out


def linuxcnc_cpu(rt_dir: Path) -> dict[str, float]:
    """CPU seconds (user + system) so far of the processes of this LinuxCNC instance (those
    whose environment holds its RTAPI_FIFO_PATH), by command name."""
    marker = f"RTAPI_FIFO_PATH={rt_dir / 'rtapi_fifo'}".encode()
    out: dict[str, float] = defaultdict(float)
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if marker not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1: stat.rindex(")")]
        fields = stat.rsplit(")", 1)[1].split()
        out[comm] += (int(fields[11]) + int(fields[12])) / TICK
    return dict(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--sessions", type=Path, default=None,
                    help="folder for the session and its journal (default: a temporary folder "
                    "in /tmp; the closed-loop test uses /dev/shm)")
    args = ap.parse_args()
    t = Timings()
    setup = tempfile.TemporaryDirectory()
    plan_path, model, config, _ = loop_setup(Path(setup.name))
    cpu_lc: dict[str, float] = {}

    def stop_label(self, messages, again=False):
        return "stop" if any(m.command == "measure" for m in messages) else "station-level"

    t.wrap(engine.RunEngine, "_run_stop", stop_label)
    t.wrap(linuxcnc_machine.LinuxCNCMachine, "move_to", "move")
    original_move = linuxcnc_machine.LinuxCNCMachine.move_to
    last = [(0.0, 0.0, 0.0)]

    def move_to(self, x, y, z, timeout):
        """The move's length and its time at the axes' limits (trapezoid, v and a of the
        configuration): the motion LinuxCNC cannot do faster."""
        length = math.dist(last[0], (x, y, z))
        last[0] = (x, y, z)
        v, a = config.axis_velocity, config.axis_acceleration
        ideal = 2 * math.sqrt(length / a) if length < v * v / a else length / v + v / a
        t.add("  motion at v, a (computed)", ideal)
        return original_move(self, x, y, z, timeout)

    linuxcnc_machine.LinuxCNCMachine.move_to = move_to
    t.wrap(linuxcnc_machine.LinuxCNCMachine, "connect", "enable")
    t.wrap(serial_tracker.SerialTracker, "query", lambda self, command, **kw: command.split()[0])
    t.wrap(linuxcnc_tracker.HalReflector, "carriages", "  HAL read (tracker thread)")
    t.wrap(journal_module.Journal, "_write", "journal")
    t.wrap(linuxcnc_headless.LinuxCNC, "start", "start")
    original_call = linuxcnc_headless.Bridge.call

    def call(self, op, **kw):
        reply = original_call(self, op, **kw)
        if op == "move" and "mdi_s" in reply:
            t.add("  c.mdi (bridge)", reply["mdi_s"])
            t.add("  wait (bridge)", reply["wait_s"])
        return reply

    linuxcnc_headless.Bridge.call = call
    original_stop = linuxcnc_headless.LinuxCNC.stop

    def stop(self, *a, **kw):
        if self._rt_dir is not None:
            cpu_lc.update(linuxcnc_cpu(self._rt_dir))
        w0 = time.perf_counter()
        try:
            return original_stop(self, *a, **kw)
        finally:
            t.add("close", time.perf_counter() - w0)

    linuxcnc_headless.LinuxCNC.stop = stop
    original_fsync = os.fsync

    def fsync(fd):
        w0 = time.perf_counter()
        try:
            return original_fsync(fd)
        finally:
            t.add("  fsync", time.perf_counter() - w0)

    journal_module.os.fsync = fsync  # the os module: this process only, for this script

    from rich.console import Console

    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(dir=args.sessions) as tmp:
        folder = Path(tmp)
        ini = config.write(folder / "machine")
        c0, w0 = os.times(), time.perf_counter()
        with linuxcnc_headless.LinuxCNC(ini) as lc, lc.bridge() as pins, \
                linuxcnc_tracker.LinuxCNCTracker(pins, model, seed=1) as sim:
            run = execute(plan_path, "linuxcnc://", sim.url, folder / "s.h5", resume=False,
                          yes=True, operator="bench", force=False,
                          console=Console(stderr=True, quiet=True))
        wall = time.perf_counter() - w0
        c1 = os.times()
    os.fsync = original_fsync
    result = {"status": run["status"], "readings": run["readings"], "wall_s": round(wall, 2),
              "cpu_self_s": round(c1.user - c0.user + c1.system - c0.system, 2),
              "cpu_linuxcnc_s": {k: round(v, 2) for k, v in sorted(cpu_lc.items())},
              "load": [round(v, 1) for v in (*load0, *os.getloadavg())],
              "ops": t.rows()}
    if args.json:
        print(json.dumps(result))
        return
    print(f"{result['readings']} readings ({result['status']}) in {wall:.1f} s wall; CPU: this "
          f"process {result['cpu_self_s']} s, LinuxCNC and bridges "
          + ", ".join(f"{k} {v}" for k, v in result["cpu_linuxcnc_s"].items())
          + f" s; load {load0[0]:.1f} -> {os.getloadavg()[0]:.1f}")
    print(f"{'operation':32} {'n':>5} {'total s':>8} {'median ms':>10} {'p90 ms':>8} "
          f"{'CPU ms':>7}")
    for r in result["ops"]:
        cpu = "" if r["cpu_median_ms"] is None else f"{r['cpu_median_ms']:7.2f}"
        print(f"{r['op']:32} {r['n']:5d} {r['total_s']:8.2f} {r['median_ms']:10.2f} "
              f"{r['p90_ms']:8.2f} {cpu:>7}")


if __name__ == "__main__":
    main()
