"""One simulated world: a machine over Modbus TCP and a tracker over the line protocol, sharing
one reflector (docs/simulator.md).

- :class:`~drivers.sim.machine_model.MachineSim` moves at finite speed (feed) and carries the
  geometric :class:`~drivers.sim.machine_model.ErrorModel` and the tool (reflector) offset;
  :class:`~drivers.sim.modbus_sim.ModbusMachineServer` serves it (docs/machine-modbus.md).
- :class:`~drivers.sim.tracker_sim.TrackerModel` reads the reflector position straight from the
  machine (``MachineSim.reflector``: ``ErrorModel.actual(position, tool offset)``), so the tracker
  sees the machine's *actual* position, errors included;
  :class:`~drivers.sim.tracker_sim.TrackerServer` serves it (docs/tracker-protocol.md).

Truth, in the machine frame (the world frame), mm::

    reflector = ErrorModel.actual(commanded, tool_offset)
    distance  = |reflector − station| − |reflector_at_HOME − station|   (+ noise)

Faults are configured by name; each name belongs to one of the two simulators
(:data:`MACHINE_FAULTS`: a probability per accepted move, :data:`TRACKER_FAULTS`: a probability
per ``MEAS?`` or per reply).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from drivers.sim.clock import SimClock, check_scale
from drivers.sim.machine_model import DEFAULT_TRAVEL, ErrorModel, FaultRates, MachineSim
from drivers.sim.modbus_sim import ModbusMachineServer
from drivers.sim.thermal import ScaleTemperature
from drivers.sim.tracker_sim import FAULTS as _TRACKER_FAULT_NAMES
from drivers.sim.tracker_sim import TrackerModel, TrackerServer

#: Faults of the machine simulator (probability per accepted move command).
MACHINE_FAULTS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(FaultRates))
#: Faults of the tracker simulator (``beam_break``: per MEAS?, ``garbled``: per reply).
TRACKER_FAULTS: tuple[str, ...] = tuple(_TRACKER_FAULT_NAMES)
#: Every fault name :meth:`World.set_faults` accepts.
FAULT_NAMES: tuple[str, ...] = TRACKER_FAULTS + MACHINE_FAULTS

#: Where the tracker stands unless told otherwise, mm (machine frame): off the default travel's
#: lower corner, below the ram, so the beam reaches the whole volume.
DEFAULT_STATION: tuple[float, float, float] = (-300.0, -300.0, -800.0)


class WorldStartError(RuntimeError):
    """A simulator could not listen (port in use, bad host); nothing is left running."""


@dataclass(frozen=True)
class Addresses:
    """Where the two simulators listen (the ports as bound: never 0).

    Attributes
    ----------
    machine_host, machine_port : str, int
        Modbus TCP server (unit id 1).
    tracker_host, tracker_port : str, int
        Tracker line-protocol server.
    """

    machine_host: str
    machine_port: int
    tracker_host: str
    tracker_port: int

    @property
    def machine(self) -> tuple[str, int]:
        """(host, port) of the Modbus server, as ``ModbusMachine(host, port, ...)`` takes them."""
        return self.machine_host, self.machine_port

    @property
    def machine_url(self) -> str:
        """``modbus://host:port`` (a label for people and logs; pymodbus takes host and port)."""
        return f"modbus://{self.machine_host}:{self.machine_port}"

    @property
    def tracker_url(self) -> str:
        """``socket://host:port``, as ``SerialTracker`` (pyserial) opens it."""
        return f"socket://{self.tracker_host}:{self.tracker_port}"


def check_faults(faults: Mapping[str, float]) -> dict[str, float]:
    """Validate a ``{name: rate}`` mapping; returns it with lower-case names and float rates.

    Raises
    ------
    ValueError
        An unknown name (the message lists the valid ones) or a rate that is not a number in
        [0, 1].
    """
    out: dict[str, float] = {}
    for name, rate in faults.items():
        key = str(name).strip().lower().replace("-", "_")
        if key not in FAULT_NAMES:
            raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULT_NAMES)}")
        if isinstance(rate, bool):
            raise ValueError(f"fault {key}: rate {rate!r} is not a number")
        try:
            value = float(rate)
        except (TypeError, ValueError):
            raise ValueError(f"fault {key}: rate {rate!r} is not a number") from None
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"fault {key}: rate {rate!r} must be in [0, 1]")
        out[key] = value
    return out


def _seeds(seed: int | None) -> tuple[int, int]:
    """Two independent integer seeds (machine, tracker) from one (None: fresh entropy)."""
    children = np.random.SeedSequence(seed).spawn(2)
    machine, tracker = (int(c.generate_state(1, np.uint64)[0]) for c in children)
    return machine, tracker


def _listen_error(host: str, port: int) -> str | None:
    """Why (host, port) cannot be bound, from a probe bind (diagnostics only), or None."""
    if port == 0:
        return None
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            probe.bind((host, port))
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


class World:
    """A simulated machine and tracker sharing one reflector, served on two TCP ports.

    Parameters
    ----------
    model : ErrorModel, optional
        The machine's geometric errors (default :meth:`ErrorModel.default`).
    tool_offset : (3,) float
        Reflector offset from the tool reference point, mm.
    station : (3,) float
        Where the tracker stands, machine frame, mm (``SIM:STATION`` moves it later).
    travel : dict of {"x", "y", "z"} to (float, float), optional
        The machine's travel, mm (default :data:`~drivers.sim.machine_model.DEFAULT_TRAVEL`).
    faults : mapping of str to float, optional
        ``{name: rate}``, names from :data:`FAULT_NAMES`; all off by default.
    seed : int, optional
        Seeds the machine's fault draws and the tracker's noise, air and fault draws
        (independent streams); None draws fresh entropy.
    host : str
        Interface both servers listen on (loopback by default; IPv4).
    machine_port, tracker_port : int
        TCP ports; 0 picks a free ephemeral port (:meth:`start` reports the real one).
    tick : float
        Heartbeat period of the Modbus server, host s (the machine moves on every request too).
    time_scale : float
        Simulated seconds per host second (:class:`~drivers.sim.clock.SimClock`): the machine
        moves at its feed in simulated time, so 100 makes a move 100 times shorter on the host,
        over the same path (1: real time).
    max_feed : float
        Feeds above this are clamped, mm/s.
    sigma_offset, sigma_ppm : float
        Tracker range error of a reading (1σ, not reduced by averaging): mm, and µm/m of the
        range; by default a LaserTRACER-class tracker's, 0.1 µm + 0.15 ppm (its U(k = 2) =
        0.2 µm + 0.3 µm/m), the starter plan's instrument sigma.
    sigma_sample : float, optional
        White jitter of each sample, mm (averaged over a reading's samples); default half of
        ``sigma_offset``.
    absolute : bool
        The tracker measures absolute distances (ADM) instead of relative to HOME.
    temperature : ScaleTemperature, optional
        The machine's scale temperature, its sensor and the scales' expansion
        (drivers/sim/thermal.py; default 20.0 °C warming by at most 0.1 K while moving, the
        sensor ±0.01 K, α = 0: the scales do not expand). ``SIM:TEMP?`` and the Modbus
        registers 36–39 read its sensor.

    Examples
    --------
    >>> with World(seed=1) as world:                                # doctest: +SKIP
    ...     addr = world.addresses
    ...     machine = ModbusMachine(*addr.machine, travel=world.travel)
    ...     tracker = SerialTracker(addr.tracker_url)
    """

    def __init__(
        self,
        *,
        model: ErrorModel | None = None,
        tool_offset: Sequence[float] = (0.0, 0.0, 0.0),
        station: Sequence[float] = DEFAULT_STATION,
        travel: Mapping[str, tuple[float, float]] | None = None,
        faults: Mapping[str, float] | None = None,
        seed: int | None = None,
        host: str = "127.0.0.1",
        machine_port: int = 0,
        tracker_port: int = 0,
        tick: float = 0.02,
        max_feed: float = 500.0,
        sigma_offset: float = 0.0001,
        sigma_ppm: float = 0.15,
        sigma_sample: float | None = None,
        absolute: bool = False,
        time_scale: float = 1.0,
        temperature: ScaleTemperature | None = None,
    ) -> None:
        for name, port in (("machine_port", machine_port), ("tracker_port", tracker_port)):
            if (
                isinstance(port, bool)
                or not isinstance(port, numbers.Integral)
                or not 0 <= port <= 65535
            ):
                raise ValueError(f"{name} must be an integer 0..65535, not {port!r}")
        offset = np.asarray(tool_offset, dtype=float)
        where = np.asarray(station, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"tool_offset must be 3 finite numbers (mm), not {tool_offset!r}")
        if where.shape != (3,) or not np.all(np.isfinite(where)):
            raise ValueError(f"station must be 3 finite numbers (mm), not {station!r}")
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0
        ):
            raise ValueError(f"seed must be a non-negative integer or None, not {seed!r}")
        rates = check_faults(faults or {})
        self.clock = SimClock(check_scale(time_scale))
        machine_seed, tracker_seed = _seeds(seed)
        self.seed = seed
        self.host = host
        self.travel: dict[str, tuple[float, float]] = {
            k: (float(v[0]), float(v[1])) for k, v in (travel or DEFAULT_TRAVEL).items()
        }
        self.machine = MachineSim(
            self.travel,
            model=model,
            tool_offset=offset,
            max_feed=max_feed,
            seed=machine_seed,
            temperature=temperature,
        )
        self.tracker = TrackerModel(
            self.machine.reflector,
            where,
            sigma_offset=sigma_offset,
            sigma_ppm=sigma_ppm,
            sigma_sample=sigma_sample,
            absolute=absolute,
            seed=tracker_seed,
            set_tool_offset=self._set_tool_offset,
            clock=self.clock,
            machine_temperature=self._machine_temperature,
        )
        self.modbus_server = ModbusMachineServer(
            self.machine, host=host, port=int(machine_port), tick=tick, clock=self.clock
        )
        self.tracker_server = TrackerServer(self.tracker, host=host, port=int(tracker_port))
        self._ports = (int(machine_port), int(tracker_port))
        self._addresses: Addresses | None = None
        self._used = False  # the servers are one-shot: a stopped World is not restarted
        self.set_faults(rates)

    def _set_tool_offset(self, offset: np.ndarray) -> None:
        """SIM:OFFSET: the reflector now sits at ``offset`` from the tool reference, mm."""
        self.machine.tool_offset = np.asarray(offset, dtype=float).reshape(3)

    def _machine_temperature(self) -> tuple[float, float]:
        """SIM:TEMP?: one sensor reading of the scales' temperature (°C) and its stated u (K)."""
        return self.machine.read_temperature("tracker"), self.machine.temperature.sensor_u_k

    # ------------------------------------------------------------------ truth

    @property
    def model(self) -> ErrorModel:
        """The machine's geometric error model."""
        return self.machine.model

    @property
    def tool_offset(self) -> np.ndarray:
        """Reflector offset, (3,) mm."""
        return self.machine.tool_offset.copy()

    @property
    def station(self) -> np.ndarray:
        """Where the tracker stands now, (3,) mm (``SIM:STATION`` changes it)."""
        return self.tracker.station.copy()

    @station.setter
    def station(self, value: Sequence[float]) -> None:
        """Move the tracker (as ``SIM:STATION`` does: it is then not homed)."""
        where = np.asarray(value, dtype=float)
        if where.shape != (3,) or not np.all(np.isfinite(where)):
            raise ValueError(f"station must be 3 finite numbers (mm), not {value!r}")
        with self.tracker._lock:
            self.tracker.station = where
            self.tracker.homed = False
            self.tracker.home_position = None

    def reflector(self) -> np.ndarray:
        """Where the reflector physically is now, (3,) mm."""
        return self.machine.reflector()

    def reflector_at(self, commanded: Sequence[float]) -> np.ndarray:
        """Where the reflector is with the machine at ``commanded`` (x, y, z), (3,) mm, a loaded
        compensation included."""
        return self.machine.reflector_at(np.asarray(commanded, dtype=float)[None])[0]

    def true_range(self, commanded: Sequence[float] | None = None) -> float:
        """|reflector − station|, mm, at ``commanded`` (default: where the machine is now)."""
        r = self.reflector() if commanded is None else self.reflector_at(commanded)
        return float(np.linalg.norm(r - self.tracker.station))

    # ------------------------------------------------------------------ faults

    @property
    def faults(self) -> dict[str, float]:
        """Current rate of every fault, ``{name: rate}`` (all of :data:`FAULT_NAMES`)."""
        out = {name: self.tracker.faults[name].rate for name in TRACKER_FAULTS}
        out.update(dataclasses.asdict(self.machine.faults))
        return out

    def set_faults(self, faults: Mapping[str, float]) -> None:
        """Set the rates of the named faults (others unchanged); all validated before any is set.

        Raises
        ------
        ValueError
            An unknown name (the message lists the valid ones) or a rate outside [0, 1].
        """
        rates = check_faults(faults)
        machine = {k: v for k, v in rates.items() if k in MACHINE_FAULTS}
        if machine:
            with self.machine.lock:
                self.machine.faults = dataclasses.replace(self.machine.faults, **machine)
        for name, rate in rates.items():
            if name in TRACKER_FAULTS:
                with self.tracker._lock:
                    self.tracker.set_fault(name, rate)

    # ------------------------------------------------------------------ life cycle

    @property
    def addresses(self) -> Addresses:
        """Where the servers listen (after :meth:`start`)."""
        if self._addresses is None:
            raise RuntimeError("world not started")
        return self._addresses

    def start(self) -> Addresses:
        """Start both servers; returns their addresses (ephemeral ports as bound).

        Raises
        ------
        WorldStartError
            Either server could not listen; the other one is stopped again.
        """
        if self._used:
            raise RuntimeError("world already started (a stopped World cannot be restarted)")
        self._used = True
        machine_port, tracker_port = self._ports
        try:
            t_host, t_port = self.tracker_server.start()
        except OSError as exc:
            raise WorldStartError(
                f"tracker server cannot listen on {self.host}:{tracker_port}: "
                f"{exc.strerror or exc}"
            ) from exc
        try:
            m_host, m_port = self.modbus_server.start()
        except RuntimeError as exc:
            self.tracker_server.stop()
            why = _listen_error(self.host, machine_port) or str(exc.__cause__ or exc)
            raise WorldStartError(
                f"Modbus server cannot listen on {self.host}:{machine_port}: {why}"
            ) from exc
        self._addresses = Addresses(m_host, m_port, t_host, t_port)
        return self._addresses

    def stop(self) -> None:
        """Close every connection and both listening sockets, join the threads (idempotent)."""
        try:
            self.tracker_server.stop()
        finally:
            self.modbus_server.stop()
            self._addresses = None

    def __enter__(self) -> World:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
