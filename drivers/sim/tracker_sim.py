"""Simulated tracking interferometer speaking the tracker line protocol (docs/tracker-protocol.md).

:class:`TrackerModel` is the instrument (pure logic: one request line in, one reply line out);
:class:`TrackerServer` serves it over TCP on loopback, so the real
:class:`~drivers.serial_tracker.SerialTracker` reaches it through ``socket://127.0.0.1:PORT``.

Truth the simulator follows
---------------------------
- The tracker stands at ``station`` S (world frame, mm). Its own frame is the world frame
  translated to S, or rotated by ``orientation`` R (columns: tracker axes in world coordinates):
  p_tracker = Rᵀ (p_world − S).
- ``HOME`` zeroes the interferometer with the reflector wherever it is at that moment, r_home.
  Afterwards the distance reported is ``|r − S| − |r_home − S|``; the true dead path of that
  segment is ``|r_home − S|`` (:attr:`TrackerModel.dead_path`). With ``absolute=True`` (an ADM)
  the distance is ``|r − S|`` and HOME only re-acquires the beam.
- Each reading (``MEAS? n``) has a Gaussian error σ = ``sigma_offset + sigma_ppm·1e-6·|r − S|``
  (mm) that averaging does not reduce (air, scale, the reflector: a LaserTRACER-class
  tracker's U(k = 2) = 0.2 µm + 0.3 µm/m, so σ = 0.1 µm + 0.15 ppm by default, the starter
  plan's instrument sigma), and each of its n samples a white jitter ``sigma_sample`` (mm) that
  it does. ``MEAS? n`` reports the mean of the n samples and their standard deviation (``nan``
  for n = 1), so a reading's 1σ is √(σ² + sigma_sample²/n). Angles get ``sigma_angle`` arc
  seconds per sample.
- Air follows a slow mean-reverting random walk per ``ENV?``: 20 °C ± 0.1 °C, 101325 Pa ± 50 Pa,
  45 %RH ± 1 %RH (stationary standard deviations).
- The tracker starts not homed (``ERR 20`` for MEAS until HOME); ``SIM:STATION`` also un-homes it
  (the tracker was moved). A beam break (``ERR 10``, ``beam_ok`` 0) lasts until HOME.
- ``SIM:TEMP?`` answers ``TEMP t u``: the simulated machine's scale temperature sensor (°C) and
  its stated standard uncertainty (K), drivers/sim/thermal.py.
- Faults, off by default: ``beam_break`` (probability per MEAS) and ``garbled`` (probability per
  reply: one character of the text is changed, so its checksum fails). Replies to ``SIM:``
  commands are never garbled. ``air_spike`` (probability per ``ENV?``): that reply's air
  temperature is :data:`AIR_SPIKE_K` high; ``temp_spike`` (probability per ``SIM:TEMP?``):
  that reply reads the machine temperature in °F (1.8 t + 32: 68 for 20 °C), a sensor
  decoded in the wrong unit.
- Obstacles, none by default (:attr:`TrackerModel.obstacles`, spheres: centre, world frame, mm,
  and radius, mm): a MEAS whose line of sight from S to the reflector passes within an
  obstacle's radius of its centre breaks the beam, every time the reflector is there (a column
  hiding a point from one station), until the reflector is moved out of its shadow and HOME.
"""

from __future__ import annotations

import math
import socket
import socketserver
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.lineproto import MAX_LINE, ChecksumError, frame, parse_request
from drivers.serial_tracker import (
    ERR_BAD_CHECKSUM,
    ERR_BAD_COMMAND,
    ERR_BEAM,
    ERR_INTERNAL,
    ERR_NOT_READY,
    MAX_SAMPLES,
)
from drivers.sim.clock import SimClock

FAULTS = ("beam_break", "garbled", "air_spike", "temp_spike")
AIR_SPIKE_K = 5.0
"""What an ``air_spike`` adds to the air temperature of one ``ENV?`` reply, K (the walk itself
goes on unchanged: the next reply is back near 20 °C)."""
_ARCSEC = 1.0 / 3600.0  # degrees


@dataclass
class Fault:
    """A fault that fires with probability ``rate`` at each chance, at most ``remaining`` times
    (``None``: unlimited)."""

    rate: float = 0.0
    remaining: int | None = None
    fired: int = 0


def _num(x: float) -> str:
    """Shortest text that reads back as exactly the same float."""
    return repr(float(x))


class _Air:
    """AR(1) walk: x_{k+1} = mean + ρ (x_k − mean) + sqrt(1 − ρ²) · sd · N(0, 1)."""

    MEANS = np.array([20.0, 101325.0, 45.0])  # °C, Pa, %RH
    SDS = np.array([0.1, 50.0, 1.0])

    def __init__(self, rng: np.random.Generator, rho: float = 0.99) -> None:
        self._rng = rng
        self._rho = rho
        self.value = self.MEANS + self.SDS * rng.standard_normal(3)

    def step(self) -> np.ndarray:
        shock = math.sqrt(1.0 - self._rho**2) * self.SDS * self._rng.standard_normal(3)
        self.value = self.MEANS + self._rho * (self.value - self.MEANS) + shock
        return self.value


class TrackerModel:
    """The simulated instrument.

    Parameters
    ----------
    reflector_position : callable
        Returns the reflector's actual position, world frame, mm, shape (3,).
    station : array_like
        Tracker position S, world frame, mm, shape (3,).
    orientation : array_like, optional
        3×3 rotation, columns = tracker axes in the world frame; identity if omitted.
    sigma_offset : float
        mm, constant part of a reading's range error (1σ; not reduced by averaging).
    sigma_ppm : float
        µm/m (ppm) of the range |r − S|, proportional part of a reading's range error.
    sigma_sample : float, optional
        mm, white jitter of each sample (averaged over a reading's samples); default half of
        ``sigma_offset`` (0.05 µm; a noise-free tracker stays noise-free).
    angles : bool
        Whether the tracker measures hz, vt (else it reports ``nan``).
    sigma_angle : float
        arc seconds, noise per sample of each angle.
    absolute : bool
        Absolute distances (ADM) instead of relative to HOME.
    seed : int, optional
        Seed of the noise, air and fault generators (independent streams).
    identity : tuple of str
        maker, model, serial, firmware.
    set_tool_offset : callable, optional
        Mounts a reflector on the machine (``SIM:OFFSET``).
    clock : SimClock, optional
        The simulated world's clock (``SIM:CLOCK?``; default: real time).
    machine_temperature : callable, optional
        One reading of the machine's scale temperature sensor and its stated standard
        uncertainty, (°C, K) (``SIM:TEMP?``; without: ERR 30, no machine to read).
    """

    def __init__(
        self,
        reflector_position: Callable[[], np.ndarray],
        station: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
        *,
        orientation: np.ndarray | None = None,
        sigma_offset: float = 0.0001,
        sigma_ppm: float = 0.15,
        sigma_sample: float | None = None,
        angles: bool = False,
        sigma_angle: float = 1.0,
        absolute: bool = False,
        seed: int | None = None,
        identity: tuple[str, str, str, str] = ("volmap", "SimTracker", "SIM-0001", "1.0"),
        set_tool_offset: Callable[[np.ndarray], None] | None = None,
        clock: SimClock | None = None,
        machine_temperature: Callable[[], tuple[float, float]] | None = None,
    ) -> None:
        self.reflector_position = reflector_position
        self.machine_temperature = machine_temperature
        self.clock = SimClock() if clock is None else clock
        self.set_tool_offset = set_tool_offset
        self.station = np.asarray(station, dtype=float).reshape(3)
        self.orientation = (
            np.eye(3) if orientation is None else np.asarray(orientation, float).reshape(3, 3)
        )
        self.sigma_offset = float(sigma_offset)
        self.sigma_ppm = float(sigma_ppm)
        self.sigma_sample = 0.5 * self.sigma_offset if sigma_sample is None else \
            float(sigma_sample)
        self.angles = angles
        self.sigma_angle = float(sigma_angle)
        self.absolute = absolute
        self.identity = identity
        noise, air, faults = np.random.SeedSequence(seed).spawn(3)
        self._noise = np.random.default_rng(noise)
        self._faults_rng = np.random.default_rng(faults)
        self._air = _Air(np.random.default_rng(air))
        self.faults = {name: Fault() for name in FAULTS}
        self.obstacles: list[tuple[np.ndarray, float]] = []
        """Spheres (centre, world frame, mm; radius, mm) that break a line of sight."""
        self.beam_ok = True
        self.homed = False
        self.home_position: np.ndarray | None = None
        self.segment = 0
        self._lock = threading.Lock()

    # -- truth ------------------------------------------------------------------------------

    @property
    def dead_path(self) -> float:
        """True dead path of the current segment, |r_home − S|, mm (0 for an ADM, NaN unhomed)."""
        if self.absolute:
            return 0.0
        if self.home_position is None:
            return math.nan
        return float(np.linalg.norm(self.home_position - self.station))

    @property
    def ready(self) -> bool:
        """Homed (or an ADM, which needs no zero)."""
        return self.homed or self.absolute

    def true_distance(self) -> float:
        """Noise-free reading at the reflector's current position, mm."""
        rng = float(np.linalg.norm(self._reflector() - self.station))
        return rng - self.dead_path

    def true_angles(self) -> tuple[float, float]:
        """Noise-free (hz, vt) of the reflector in the tracker frame, degrees."""
        x, y, z = self.orientation.T @ (self._reflector() - self.station)
        hz = math.degrees(math.atan2(y, x)) % 360.0
        vt = math.degrees(math.atan2(math.hypot(x, y), z))
        return hz, vt

    def set_fault(self, name: str, rate: float, count: int | None = None) -> None:
        """Arm fault ``name``: probability ``rate`` per chance, at most ``count`` firings."""
        if name not in self.faults:
            raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
        if not 0.0 <= rate <= 1.0:
            raise ValueError("fault rate must be in [0, 1]")
        if count is not None and count < 0:
            raise ValueError("fault count must be >= 0")
        self.faults[name] = Fault(rate, count, self.faults[name].fired)

    def _obstructed(self) -> bool:
        """Whether the segment from S to the reflector passes within an obstacle's radius."""
        if not self.obstacles:
            return False
        r = self._reflector()
        seg = r - self.station
        for centre, radius in self.obstacles:
            c = np.asarray(centre, float) - self.station
            s = float(np.clip(c @ seg / (seg @ seg), 0.0, 1.0)) if seg @ seg > 0 else 0.0
            if float(np.linalg.norm(c - s * seg)) <= radius:
                return True
        return False

    def _reflector(self) -> np.ndarray:
        return np.asarray(self.reflector_position(), dtype=float).reshape(3)

    def _fires(self, name: str) -> bool:
        fault = self.faults[name]
        if fault.rate <= 0.0 or fault.remaining == 0:
            return False
        if self._faults_rng.random() >= fault.rate:
            return False
        fault.fired += 1
        if fault.remaining is not None:
            fault.remaining -= 1
        return True

    # -- protocol ---------------------------------------------------------------------------

    def handle(self, line: str) -> str:
        """Map one request line to one framed reply line (``""``: no reply, for a blank line)."""
        with self._lock:
            try:
                text = parse_request(line).strip()
            except ChecksumError:
                return frame(f"ERR {ERR_BAD_CHECKSUM} bad checksum")
            if not text:
                return ""
            if not text.isprintable():  # a NUL or another control character: not a command
                return frame(f"ERR {ERR_BAD_COMMAND} control character in request")
            try:
                reply = self._dispatch(text)
            except Exception as exc:  # a simulator bug must not kill the connection
                reply = f"ERR {ERR_INTERNAL} internal fault: {type(exc).__name__}"
            if not (reply.isascii() and reply.isprintable()):  # (every reply of a command)
                reply = "".join(c if c.isascii() and c.isprintable() else "?" for c in reply)
            if not text.upper().startswith("SIM:") and self._fires("garbled"):
                return self._garble(reply)
            return frame(reply)

    def _dispatch(self, text: str) -> str:
        command, *args = text.split()
        command = command.upper()
        handler = {
            "*IDN?": self._idn,
            "HOME": self._home,
            "MEAS?": self._meas,
            "STAT?": self._stat,
            "ENV?": self._env,
            "SIM:STATION": self._sim_station,
            "SIM:STATION?": self._sim_station_query,
            "SIM:FAULT": self._sim_fault,
            "SIM:OFFSET": self._sim_offset,
            "SIM:CLOCK?": self._sim_clock,
            "SIM:TEMP?": self._sim_temp,
        }.get(command)
        if handler is None:
            return f"ERR {ERR_BAD_COMMAND} unknown command {command}"
        try:
            return handler(args)
        except (ValueError, TypeError) as exc:
            return f"ERR {ERR_BAD_COMMAND} bad argument: {exc}"

    def _idn(self, args: list[str]) -> str:
        _no_args(args)
        return "IDN " + ",".join(self.identity)

    def _home(self, args: list[str]) -> str:
        _no_args(args)
        self.home_position = self._reflector().copy()
        self.homed = True
        self.beam_ok = True
        self.segment += 1
        return "OK"

    def _stat(self, args: list[str]) -> str:
        _no_args(args)
        return f"STAT {int(self.beam_ok)} {int(self.beam_ok and self.ready)}"

    def _env(self, args: list[str]) -> str:
        _no_args(args)
        t, p, h = self._air.step()
        if self._fires("air_spike"):
            t += AIR_SPIKE_K
        return f"ENV {t:.3f} {p:.1f} {h:.2f}"

    def _meas(self, args: list[str]) -> str:
        if len(args) > 1:
            raise ValueError("MEAS? takes one argument")
        n = int(args[0]) if args else 1
        if not 1 <= n <= MAX_SAMPLES:
            raise ValueError(f"samples must be 1..{MAX_SAMPLES}")
        if self.beam_ok and (self._obstructed() or self._fires("beam_break")):
            self.beam_ok = False
        if not self.beam_ok:
            return f"ERR {ERR_BEAM} beam broken"
        if not self.ready:
            return f"ERR {ERR_NOT_READY} not ready: home first"
        r = self._reflector()
        rng = float(np.linalg.norm(r - self.station))
        sigma = self.sigma_offset + self.sigma_ppm * 1e-6 * rng
        error = sigma * self._noise.standard_normal()  # the reading's: averaging keeps it
        d = rng - self.dead_path + error + self.sigma_sample * self._noise.standard_normal(n)
        hz = vt = math.nan
        if self.angles:
            hz0, vt0 = self.true_angles()
            noise = self.sigma_angle * _ARCSEC * self._noise.standard_normal((2, n))
            hz = float(np.mean(hz0 + noise[0])) % 360.0
            vt = float(np.mean(vt0 + noise[1]))
        std = float(np.std(d, ddof=1)) if n > 1 else math.nan
        return f"MEAS {_num(np.mean(d))} {_num(hz)} {_num(vt)} {_num(std)} {n}"

    def _sim_station(self, args: list[str]) -> str:
        if len(args) != 3:
            raise ValueError("SIM:STATION takes x y z (mm)")
        station = np.array([float(a) for a in args])
        if not np.all(np.isfinite(station)):
            raise ValueError("station must be finite")
        self.station = station
        self.homed = False
        self.home_position = None
        return "OK"

    def _sim_offset(self, args: list[str]) -> str:
        """SIM:OFFSET tx ty tz: the simulated technician mounts a reflector with this tool
        offset (mm); it breaks the beam like a real reflector change (HOME again)."""
        if len(args) != 3:
            raise ValueError("SIM:OFFSET takes tx ty tz (mm)")
        if self.set_tool_offset is None:
            raise ValueError("this simulator has no machine to mount a reflector on")
        offset = np.array([float(a) for a in args])
        if not np.all(np.isfinite(offset)):
            raise ValueError("offset must be finite")
        self.set_tool_offset(offset)
        self.homed = False
        self.home_position = None
        return "OK"

    def _sim_clock(self, args: list[str]) -> str:
        """SIM:CLOCK?: ``CLOCK t scale``, the simulated world's time (s since it started) and
        its simulated seconds per host second, so that a run waits settle times on it."""
        _no_args(args)
        return f"CLOCK {_num(self.clock.now())} {_num(self.clock.scale)}"

    def _sim_temp(self, args: list[str]) -> str:
        """SIM:TEMP?: ``TEMP t u``, one reading of the simulated machine's scale temperature
        sensor (°C) and the standard uncertainty it states (K): drivers/sim/thermal.py."""
        _no_args(args)
        if self.machine_temperature is None:
            return f"ERR {ERR_BAD_COMMAND} this simulator has no machine temperature to read"
        t, u = self.machine_temperature()
        if self._fires("temp_spike"):
            t = 1.8 * t + 32.0
        return f"TEMP {_num(t)} {_num(u)}"

    def _sim_station_query(self, args: list[str]) -> str:
        _no_args(args)
        return "STATION " + " ".join(_num(v) for v in self.station)

    def _sim_fault(self, args: list[str]) -> str:
        if len(args) not in (2, 3):
            raise ValueError("SIM:FAULT takes name rate [count]")
        rate = float(args[1])
        count = int(args[2]) if len(args) == 3 else None
        self.set_fault(args[0].lower(), rate, count)
        return "OK"

    def _garble(self, reply: str) -> str:
        """Frame ``reply``, then change one character of its text (the checksum then fails)."""
        framed = frame(reply)
        i = int(self._faults_rng.integers(len(reply)))
        choices = [c for c in "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ#" if c != reply[i]]
        c = choices[int(self._faults_rng.integers(len(choices)))]
        return framed[:i] + c + framed[i + 1 :]


def _no_args(args: list[str]) -> None:
    if args:
        raise ValueError("no arguments expected")


class _Handler(socketserver.StreamRequestHandler):
    server: _Server

    def handle(self) -> None:
        while True:
            try:
                line = self.rfile.readline(MAX_LINE)
            except OSError:
                return
            if not line:
                return
            try:
                text = line.decode("ascii")
            except UnicodeDecodeError:
                reply = frame(f"ERR {ERR_BAD_CHECKSUM} non-ASCII request")
            else:
                reply = self.server.model.handle(text)
            if reply:
                try:
                    self.wfile.write(reply.encode("ascii"))
                except OSError:
                    return

    def finish(self) -> None:
        try:
            super().finish()
        except OSError:
            pass


class _Server(socketserver.ThreadingTCPServer):
    allow_reuse_address = True
    daemon_threads = True  # handler threads are tracked and joined by TrackerServer.stop

    def __init__(self, address: tuple[str, int], model: TrackerModel) -> None:
        self.model = model
        self.clients: dict[socket.socket, threading.Thread] = {}
        self.clients_lock = threading.Lock()
        super().__init__(address, _Handler)

    def process_request(self, request: socket.socket, client_address: object) -> None:
        # Runs in the serve_forever thread: once shutdown() returns, every client is registered.
        thread = threading.Thread(
            target=self.process_request_thread, args=(request, client_address), daemon=True
        )
        with self.clients_lock:
            self.clients[request] = thread
        thread.start()

    def process_request_thread(self, request: socket.socket, client_address: object) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            with self.clients_lock:
                self.clients.pop(request, None)


class TrackerServer:
    """TCP line server for a :class:`TrackerModel` (one model shared by all clients).

    Parameters
    ----------
    model : TrackerModel
    host : str
        Address to listen on (loopback by default).
    port : int
        0 picks a free ephemeral port; :meth:`start` returns the one chosen.

    Examples
    --------
    >>> with TrackerServer(model) as server:                      # doctest: +SKIP
    ...     host, port = server.address
    ...     tracker = SerialTracker(f"socket://{host}:{port}")
    """

    def __init__(self, model: TrackerModel, host: str = "127.0.0.1", port: int = 0) -> None:
        self.model = model
        self._bind = (host, port)
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) listened on; only while started."""
        if self._server is None:
            raise RuntimeError("server not started")
        host, port = self._server.server_address[:2]
        return str(host), int(port)

    def start(self) -> tuple[str, int]:
        """Listen and serve in a background thread; returns (host, port)."""
        if self._server is None:
            self._server = _Server(self._bind, self.model)
            self._thread = threading.Thread(
                target=self._server.serve_forever,
                kwargs={"poll_interval": 0.05},
                name=f"tracker-sim:{self._server.server_address[1]}",
                daemon=True,
            )
            self._thread.start()
        return self.address

    def drop_clients(self) -> None:
        """Cut every client connection (a dropped-connection fault); keep listening."""
        if self._server is None:
            return
        with self._server.clients_lock:
            clients = list(self._server.clients.items())
        for conn, _ in clients:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        for _, thread in clients:
            thread.join(timeout=2.0)

    def stop(self) -> None:
        """Stop listening, close every client connection and join all threads."""
        server, self._server = self._server, None
        if server is None:
            return
        server.shutdown()
        server.server_close()
        with server.clients_lock:
            clients = list(server.clients.items())
        for conn, _ in clients:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        for _, thread in clients:
            thread.join(timeout=2.0)
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self) -> TrackerServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
