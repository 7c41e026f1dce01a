"""A real LinuxCNC 2.9 (Debian's ``linuxcnc-uspace``), headless: its configuration, start, stop,
and the bridge to its Python modules.

What it takes to run LinuxCNC without a display, as measured on Debian 12 with
linuxcnc-uspace 2.9.0~pre1 (issue 12; docs/linuxcnc.md):

- As root, ``rtapi_app`` refuses to run without ``RTAPI_UID`` (a non-root uid: 65534), and
  ``RTAPI_FIFO_PATH`` is the path of its master socket (a file, not a folder) in a folder that
  uid can write, every parent folder traversable.
- ``[DISPLAY] DISPLAY`` is a small program that waits for SIGTERM: LinuxCNC shuts down when the
  display exits. ``HALFILE = LIB:basic_sim.tcl -no_use_hal_manualtoolchange -no_sim_spindle
  -no_simulated_home -no_make_ddts`` (the tool-change dialog needs X); homing where it stands
  with ``HOME_SEARCH_VEL = 0``, ``HOME_LATCH_VEL = 0``.
- ``import linuxcnc`` / ``import hal`` work only in Debian's ``/usr/bin/python3``:
  :class:`Bridge` runs ``drivers/linuxcnc_bridge.py`` there and speaks JSON lines with it.
- The ``linuxcnc`` script kills other instances by name and uses global SysV keys: one instance
  at a time per machine (IPC namespace).
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

SYSTEM_PYTHON = "/usr/bin/python3"
BRIDGE = Path(__file__).with_name("linuxcnc_bridge.py")
#: uid rtapi_app runs as when started by root (``nobody``).
RTAPI_UID = 65534
#: One LinuxCNC per computer: the ``linuxcnc`` script kills other instances by name and they
#: share SysV keys. Every :class:`LinuxCNC` holds this lock (``flock``) from start to stop, so
#: concurrent test runs (several worktrees, pytest-xdist) wait for each other instead of
#: killing each other's LinuxCNC.
LOCK_PATH = Path("/tmp/volmap-linuxcnc.lock")
#: ``[EMCIO] CYCLE_TIME``, s: iocontrol's loop. E-stop reset and machine on pass through it: at
#: LinuxCNC's sample value 0.100 they took 175 and 82 ms of an enable's 550 ms (measured).
IO_CYCLE_S = 0.01
#: Start-up (:meth:`LinuxCNC._wait_ready`): how long to wait for the display's pid file before
#: probing task anyway (an INI whose display writes none), s; the pause between probes, s.
DISPLAY_WAIT_S = 5.0
PROBE_EVERY_S = 0.02
DISPLAY_PROGRAM = """#!/bin/sh
# volmap headless display: LinuxCNC runs while this runs; SIGTERM ends it (and LinuxCNC).
# The shell waits on a background sleep: `wait` returns at once on a trapped signal (a
# foreground sleep would delay the trap until it ends).
sleep 2147483647 &
trap 'kill $! 2>/dev/null; exit 0' TERM INT
echo $$ > "$(dirname "$0")/display.pid"
wait
"""


class LinuxCNCError(RuntimeError):
    """LinuxCNC could not be started, did not answer, or reported a fault."""

    def __init__(self, message: str, fault: str = "error") -> None:
        super().__init__(message)
        self.fault = fault


def missing_reason() -> str | None:
    """Why a real LinuxCNC cannot be run here (None: it can): the ``linuxcnc`` script, or the
    Python modules in Debian's python3, are missing."""
    if shutil.which("linuxcnc") is None:
        return "LinuxCNC is not installed (apt-get install -y linuxcnc-uspace)"
    if not Path(SYSTEM_PYTHON).exists():
        return f"{SYSTEM_PYTHON} (Debian's python3, which LinuxCNC's modules need) is missing"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import linuxcnc, hal"], capture_output=True,
                           text=True, timeout=30)
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["?"])[-1]
        return f"LinuxCNC's Python modules do not import in {SYSTEM_PYTHON}: {last}"
    return None


#: The HAL ``integ`` instance of every :class:`HeadlessConfig` machine integrating 1 on the servo
#: thread: its output (:data:`SERVO_CLOCK_PIN`) is the servo time, s.
SERVO_CLOCK = "servo-clock"
SERVO_CLOCK_PIN = f"{SERVO_CLOCK}.out"


@dataclass(frozen=True)
class HeadlessConfig:
    """A 3-axis mm machine, trivkins, joints 0, 1, 2 = X, Y, Z, simulated motors
    (``motor-pos-fb = motor-pos-cmd``).

    Attributes
    ----------
    travel : mapping axis → (min, max), mm
    servo_period_ns : int
    axis_velocity, axis_acceleration : float
        Axis limits (mm/s, mm/s²): they limit the moves.
    joint_margin : float
        How far the joint limits lie beyond the axis limits, mm: a matrix kinematics
        (joint = C·p) puts a joint beyond its axis's travel near the corners.
    joint_acceleration : float
        Joint and [TRAJ] acceleration, mm/s². Large on purpose: LinuxCNC's comp filter
        (``compute_screw_comp``) never applies a trim step d with 0.25·A·T² < d ≤ 0.5·A·T²
        (A this acceleration, T the servo period); at 1e6 mm/s² and 1 ms that window is
        0.25 … 0.5 mm, far above any trim step.
    """

    travel: Mapping[str, tuple[float, float]]
    servo_period_ns: int = 1_000_000
    axis_velocity: float = 2000.0
    axis_acceleration: float = 20000.0
    joint_acceleration: float = 1.0e6
    joint_margin: float = 0.5

    def ini_text(self) -> str:
        v, a, ja = self.axis_velocity, self.axis_acceleration, self.joint_acceleration
        lines = [
            "# volmap: a headless LinuxCNC 2.9 test machine (drivers/linuxcnc_headless.py)",
            "[EMC]", "VERSION = 1.1", "MACHINE = volmap-headless", "",
            "[DISPLAY]", "DISPLAY = ./display.sh", "",
            "[TASK]", "TASK = milltask", "CYCLE_TIME = 0.001", "",
            "[RS274NGC]", "PARAMETER_FILE = sim.var", "",
            "[EMCMOT]", "EMCMOT = motmod", "COMM_TIMEOUT = 1.0",
            f"SERVO_PERIOD = {int(self.servo_period_ns)}", "",
            "[EMCIO]", "EMCIO = io", f"CYCLE_TIME = {IO_CYCLE_S:g}", "TOOL_TABLE = sim.tbl", "",
            "[HAL]",
            "HALFILE = LIB:basic_sim.tcl -no_use_hal_manualtoolchange -no_sim_spindle "
            "-no_simulated_home -no_make_ddts",
            # the servo thread's own clock (SERVO_CLOCK_PIN): the servo time, s, advanced by
            # one period per servo cycle, so a reader counts cycles, not wall-clock time (a
            # busy host may not run the uspace servo thread for several periods)
            f"HALCMD = loadrt integ names={SERVO_CLOCK}",
            f"HALCMD = addf {SERVO_CLOCK} servo-thread", f"HALCMD = setp {SERVO_CLOCK}.in 1", "",
            "[TRAJ]", "COORDINATES = X Y Z", "LINEAR_UNITS = mm", "ANGULAR_UNITS = degree",
            f"DEFAULT_LINEAR_VELOCITY = {v:g}", f"MAX_LINEAR_VELOCITY = {v:g}",
            f"DEFAULT_LINEAR_ACCELERATION = {ja:g}", f"MAX_LINEAR_ACCELERATION = {ja:g}", "",
            "[KINS]", "KINEMATICS = trivkins", "JOINTS = 3", "",
        ]
        for j, axis in enumerate("XYZ"):
            lo, hi = (float(b) for b in self.travel[axis])
            jlo, jhi = lo - self.joint_margin, hi + self.joint_margin
            lines += [f"[AXIS_{axis}]", f"MAX_VELOCITY = {v:g}", f"MAX_ACCELERATION = {a:g}",
                      f"MIN_LIMIT = {lo:g}", f"MAX_LIMIT = {hi:g}", "",
                      f"[JOINT_{j}]", "TYPE = LINEAR", "HOME = 0", f"MAX_VELOCITY = {v:g}",
                      f"MAX_ACCELERATION = {ja:g}", f"MIN_LIMIT = {jlo:g}",
                      f"MAX_LIMIT = {jhi:g}",
                      "FERROR = 10", "MIN_FERROR = 10", "HOME_OFFSET = 0",
                      "HOME_SEARCH_VEL = 0", "HOME_LATCH_VEL = 0", "HOME_SEQUENCE = 0", ""]
        return "\n".join(lines)

    def write(self, folder: str | Path) -> Path:
        """Write ``machine.ini``, the display program and empty tool/parameter files into
        ``folder``; the INI's path."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        ini = folder / "machine.ini"
        ini.write_text(self.ini_text(), encoding="ascii")
        display = folder / "display.sh"
        display.write_text(DISPLAY_PROGRAM, encoding="ascii")
        display.chmod(0o755)
        (folder / "sim.tbl").write_text("", encoding="ascii")
        return ini


_SECTION = re.compile(r"^\s*\[([^\]]+)\]")
#: Keys LinuxCNC reads every value of (in order): merged by appending, not replacing.
REPEATED_KEYS = frozenset({"HALFILE", "HALCMD", "POSTGUI_HALFILE", "REMAP", "PROGRAM_EXTENSION"})


def merge_ini(base: str, snippet: str) -> str:
    """Merge an INI snippet into an INI text the way docs/export-linuxcnc.md tells a user: each
    key of the snippet goes into its section (a key already there is replaced: LinuxCNC uses the
    first value of a repeated key — except the keys it reads every value of, such as
    ``HALFILE``, which are added after the ones there), a section the INI lacks is added at the
    end; the snippet's comment lines are not copied."""
    wanted: dict[str, list[tuple[str, str]]] = {}
    section = None
    for raw in snippet.splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        m = _SECTION.match(line)
        if m:
            section = m.group(1).strip()
            wanted.setdefault(section, [])
            continue
        key, sep, value = line.partition("=")
        if sep and section is not None:
            wanted[section].append((key.strip(), value.strip()))
    out: list[str] = []
    current = None
    done: set[str] = set()
    present: set[tuple[str | None, str, str]] = set()  # repeated keys already there

    def flush(name: str | None) -> None:
        if name in wanted and name not in done:
            while out and not out[-1].strip():  # before the section's trailing empty lines
                out.pop()
            out.extend(f"{k} = {v}" for k, v in wanted[name] if (name, k, v) not in present)
            out.append("")
            done.add(name)

    for raw in base.splitlines():
        m = _SECTION.match(raw)
        if m:
            flush(current)
            current = m.group(1).strip()
            out.append(raw)
            continue
        key, _, value = (part.strip() for part in raw.partition("="))
        if key in REPEATED_KEYS:
            present.add((current, key, value))
        if (current in wanted and "=" in raw and not raw.lstrip().startswith(("#", ";"))
                and key not in REPEATED_KEYS and any(key == k for k, _ in wanted[current])):
            continue  # replaced by the snippet's value
        out.append(raw)
    flush(current)
    for name, items in wanted.items():
        if name not in done:
            while out and not out[-1].strip():
                out.pop()
            out += ["", f"[{name}]", *(f"{k} = {v}" for k, v in items), ""]
    while out and not out[-1].strip():
        out.pop()
    return "\n".join(out) + "\n"


def held_by_ancestor(path: Path) -> bool:
    """Whether a process this one descends from holds the ``flock`` of ``path``.

    ``flock /tmp/volmap-linuxcnc.lock pytest ...`` (docs/testing.md) holds the lock for the
    whole run; this process's own open of the file is another open file description, whose
    ``flock`` would wait on it for ever. The holders are read from ``/proc/locks`` (``N: FLOCK
    ADVISORY WRITE pid major:minor:inode start end``; waiters are marked ``->``)."""
    try:
        st = os.stat(path)
        file_id = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        holders = set()
        for line in Path("/proc/locks").read_text().splitlines():
            f = line.split()
            if len(f) >= 6 and f[1] == "FLOCK" and f[5] == file_id:
                holders.add(int(f[4]))
        pid = os.getppid()
        while pid > 1:
            if pid in holders:
                return True
            stat = Path(f"/proc/{pid}/stat").read_text()
            pid = int(stat.rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return False


class LinuxCNC:
    """A headless LinuxCNC started from ``ini`` (in its own folder), stopped for sure.

    Use as a context manager::

        with LinuxCNC(ini) as lc, lc.bridge() as b:
            b.enable(); b.move((100, 200, -300), feed=60000)

    The ``linuxcnc`` script runs in its own process group; :meth:`stop` ends the display (the
    script then shuts LinuxCNC down, ~2 s), then the process group, then any process left that
    carries this instance's unique ``RTAPI_FIFO_PATH`` (rtapi_app and linuxcncsvr start their
    own sessions).
    """

    #: Shutdowns still running (:meth:`stop` with ``wait=False``): every :meth:`start` in this
    #: process waits for them first (the lock alone would not: under ``flock LOCK_PATH pytest``
    #: it counts as held, :func:`held_by_ancestor`).
    _stopping: ClassVar[list[threading.Thread]] = []
    _stopping_guard: ClassVar[threading.Lock] = threading.Lock()

    def __init__(self, ini: str | Path, ready_timeout: float = 30.0,
                 lock_timeout: float = 900.0, stop_in_background: bool = False) -> None:
        """``stop_in_background``: leaving the ``with`` block starts the shutdown and returns
        (the ``linuxcnc`` script's ~1 s of it overlaps what the caller does next); the next
        start waits for it."""
        self.ini = Path(ini).resolve()
        self.ready_timeout = ready_timeout
        self.lock_timeout = lock_timeout
        self.stop_in_background = stop_in_background
        self._lock_file = None
        self.proc: subprocess.Popen | None = None
        self._rt_dir: Path | None = None
        self.log = self.ini.parent / "linuxcnc.log"

    # ------------------------------------------------------------------ start / stop

    def _acquire(self) -> None:
        self._lock_file = open(LOCK_PATH, "a")  # held until stop()
        t0 = time.monotonic()
        while True:
            try:
                fcntl.flock(self._lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return
            except BlockingIOError:
                if held_by_ancestor(LOCK_PATH):  # `flock LOCK_PATH pytest ...`: ours already
                    return
                if time.monotonic() - t0 > self.lock_timeout:
                    self._lock_file.close()
                    self._lock_file = None
                    raise LinuxCNCError(f"another LinuxCNC holds {LOCK_PATH} for more than "
                                        f"{self.lock_timeout:g} s") from None
                time.sleep(0.2)

    def _release(self) -> None:
        if self._lock_file is not None:
            fcntl.flock(self._lock_file, fcntl.LOCK_UN)
            self._lock_file.close()
            self._lock_file = None

    @classmethod
    def wait_for_stops(cls) -> None:
        """Until every shutdown started with ``stop(wait=False)`` in this process has ended."""
        with cls._stopping_guard:
            pending, cls._stopping[:] = list(cls._stopping), []
        for thread in pending:
            thread.join()

    def start(self) -> LinuxCNC:
        self.wait_for_stops()
        self._acquire()
        # rtapi_app (uid 65534) creates its socket here: a folder of its own in /tmp (every
        # parent traversable), writable by that uid
        self._rt_dir = Path(tempfile.mkdtemp(prefix="volmap-rtapi-", dir="/tmp"))
        self._rt_dir.chmod(0o777)
        env = dict(os.environ)
        env["RTAPI_FIFO_PATH"] = str(self._rt_dir / "rtapi_fifo")
        if os.getuid() == 0:
            env["RTAPI_UID"] = str(RTAPI_UID)
        # LinuxCNC's helper programs are Debian's python3 scripts: keep volmap's venv and
        # pyenv out of their PATH and PYTHONPATH.
        env["PATH"] = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
        for key in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV"):
            env.pop(key, None)
        (self.ini.parent / "display.pid").unlink(missing_ok=True)
        self._log_file = open(self.log, "wb")  # closed in stop()
        try:
            self.proc = subprocess.Popen(["linuxcnc", str(self.ini)], cwd=self.ini.parent,
                                         env=env, stdin=subprocess.DEVNULL,
                                         stdout=self._log_file, stderr=subprocess.STDOUT,
                                         start_new_session=True)
        except OSError:
            self._log_file.close()
            shutil.rmtree(self._rt_dir, ignore_errors=True)
            self._release()
            raise
        try:
            self._wait_ready()
        except BaseException:
            self.stop()
            raise
        return self

    def _wait_ready(self) -> None:
        """Until task answers with our INI. The ``linuxcnc`` script starts the display last
        (after task, HAL and the realtime threads): until its ``display.pid`` appears (or
        :data:`DISPLAY_WAIT_S` passed) only that file is looked at, every 10 ms; then the
        status is probed (a fresh python3 each time, ~0.1–0.2 s) every :data:`PROBE_EVERY_S`."""
        t0 = time.monotonic()
        foreign = 0.0
        display = self.ini.parent / "display.pid"
        while time.monotonic() - t0 < self.ready_timeout:
            if self.proc is not None and self.proc.poll() is not None:
                raise LinuxCNCError(f"LinuxCNC exited during start-up (status "
                                    f"{self.proc.returncode}): {self.log_tail()}")
            if not display.exists() and time.monotonic() - t0 < DISPLAY_WAIT_S:
                time.sleep(0.01)
                continue
            try:
                probe = subprocess.run([SYSTEM_PYTHON, str(BRIDGE), "--ready", str(self.ini)],
                                       capture_output=True, text=True, timeout=10,
                                       cwd=self.ini.parent, env=self._bridge_env())
                code = probe.returncode
            except subprocess.TimeoutExpired:
                code = 1
            if code == 0:
                return
            if code == 3:  # NML and HAL are global: that LinuxCNC would get our commands
                foreign = foreign or time.monotonic()
                if time.monotonic() - foreign > 5.0:  # not merely one being replaced by ours
                    raise LinuxCNCError("another LinuxCNC is running on this computer (its "
                                        f"INI: {probe.stdout.strip()}); one at a time")
            time.sleep(PROBE_EVERY_S)
        raise LinuxCNCError(f"LinuxCNC not ready within {self.ready_timeout:g} s: "
                            f"{self.log_tail()}")

    def log_tail(self, lines: int = 8) -> str:
        try:
            text = self.log.read_text(errors="replace").strip().splitlines()
        except OSError:
            return "(no log)"
        return " | ".join(text[-lines:])

    def stop(self, timeout: float = 15.0, wait: bool = True) -> None:
        """Shut LinuxCNC down: SIGTERM to the display, then the script's process group
        (SIGTERM, then SIGKILL), then leftovers of this instance. Never raises. ``wait=False``:
        in a thread of its own (not a daemon: the interpreter's exit waits for it), which the
        next :meth:`start` in this process joins."""
        if not wait and self.proc is not None:
            thread = threading.Thread(target=self.stop, args=(timeout,),
                                      name=f"stop LinuxCNC {self.ini}")
            with self._stopping_guard:
                self._stopping.append(thread)
            thread.start()
            return
        if self.proc is None:
            self._release()
            return
        pid_file = self.ini.parent / "display.pid"
        try:
            os.kill(int(pid_file.read_text().strip()), signal.SIGTERM)
        except (OSError, ValueError):
            pass
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                try:
                    os.killpg(self.proc.pid, sig)
                except OSError:
                    break
                try:
                    self.proc.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self._kill_leftovers()
        self._log_file.close()
        if self._rt_dir is not None:
            shutil.rmtree(self._rt_dir, ignore_errors=True)
        self.proc = None
        self._release()

    def _kill_leftovers(self, grace: float = 5.0) -> None:
        """Wait for the processes of this instance that outlive the script (they start sessions
        of their own) to end: those whose environment holds this instance's RTAPI_FIFO_PATH;
        after ``grace`` seconds they are killed, by pid."""
        if self._rt_dir is None:
            return
        marker = f"RTAPI_FIFO_PATH={self._rt_dir / 'rtapi_fifo'}".encode()
        t0 = time.monotonic()
        while True:
            found = []
            for entry in Path("/proc").iterdir():
                if not entry.name.isdigit() or int(entry.name) == os.getpid():
                    continue
                try:
                    env = (entry / "environ").read_bytes()
                    state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
                except (OSError, IndexError):
                    continue
                if state != "Z" and marker in env.split(b"\0"):
                    found.append(int(entry.name))
            if not found:
                return
            if time.monotonic() - t0 > grace:
                for pid in found:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except OSError:
                        pass
                if time.monotonic() - t0 > grace + 5.0:
                    return
            time.sleep(0.1)

    def __enter__(self) -> LinuxCNC:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop(wait=not self.stop_in_background)

    # ------------------------------------------------------------------ bridge

    def _bridge_env(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items()
               if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
        if self._rt_dir is not None:
            env["RTAPI_FIFO_PATH"] = str(self._rt_dir / "rtapi_fifo")
        if os.getuid() == 0:
            env["RTAPI_UID"] = str(RTAPI_UID)
        env["INI_FILE_NAME"] = str(self.ini)
        return env

    def bridge(self) -> Bridge:
        return Bridge(self._bridge_env(), self.ini.parent)


class Bridge:
    """``drivers/linuxcnc_bridge.py`` in Debian's python3; one JSON request and reply a line."""

    def __init__(self, env: Mapping[str, str] | None = None, cwd: str | Path | None = None
                 ) -> None:
        if env is None:  # this process's environment, without what would steer python3 astray
            env = {k: v for k, v in os.environ.items()
                   if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
        self.proc = subprocess.Popen([SYSTEM_PYTHON, str(BRIDGE)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=dict(env), cwd=cwd, start_new_session=True)

    def call(self, op: str, **args) -> dict:
        """Send one request; the reply, or :class:`LinuxCNCError` (with its fault kind)."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.write(json.dumps({"op": op, **args}) + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:
            raise LinuxCNCError(f"bridge to LinuxCNC is gone: {exc}", "connection") from None
        line = self.proc.stdout.readline()
        if not line:
            err = (self.proc.stderr.read() if self.proc.stderr else "").strip().splitlines()
            raise LinuxCNCError(f"bridge to LinuxCNC ended: {(err or ['?'])[-1]}",
                                "connection")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise LinuxCNCError(reply.get("error", "?"), reply.get("fault", "error"))
        return reply

    def enable(self, timeout: float = 10.0) -> dict:
        return self.call("enable", timeout=timeout)

    def move(self, target: Sequence[float], feed: float, timeout: float = 60.0) -> dict:
        return self.call("move", target=[float(v) for v in target], feed=float(feed),
                         timeout=timeout)

    def pins(self, names: Sequence[str]) -> dict[str, float]:
        return self.call("pins", names=list(names))["pins"]

    def status(self) -> dict:
        return self.call("status")

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.call("quit")
            except LinuxCNCError:
                pass
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for stream in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if stream is not None:
                try:
                    stream.close()
                except OSError:  # a dead bridge: the unsent request cannot be flushed
                    pass

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
