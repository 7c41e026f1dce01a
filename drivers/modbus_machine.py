"""Machine over Modbus TCP (register map: docs/machine-modbus.md).

One move is one write request of registers 0–17 (target x, y, z, feed, command, sequence
number), then polling of registers 20–35 (actual position and status) until the machine is in
position. The machine executes a command once per new sequence number, so after a dropped
connection the client reconnects (exponential backoff) and simply repeats the failed request
with the *same* sequence number: a move that already arrived is not executed twice.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from pymodbus.client import ModbusTcpClient
from pymodbus.constants import ExcCodes
from pymodbus.exceptions import ModbusException

from drivers.base import (
    ConnectionLost,
    DeviceTimeout,
    DriverError,
    EStop,
    MachineFault,
    MachineState,
    OutOfTravel,
    ProtocolError,
)

WordOrder = Literal["big", "little"]

# pymodbus logs every dropped connection at ERROR with a frame dump; without a handler Python
# prints that on stderr. This driver raises typed exceptions with a clear message instead;
# an application that configures logging still receives pymodbus' records.
logging.getLogger("pymodbus").addHandler(logging.NullHandler())

# ---------------------------------------------------------------- register map (offsets)

TARGET = 0  # x, y, z: float64 each (4 registers), mm
FEED = 12  # float64, mm/s
COMMAND = 16  # 1 move, 2 stop, 3 reset fault
SEQ = 17  # command sequence number, written with COMMAND in one request
ACTUAL = 20  # x, y, z: float64 each, the machine's scales, mm
STATE = 32  # MachineState
LAST_SEQ = 33  # last accepted sequence number
FAULT_CODE = 34
HEARTBEAT = 35  # incremented at least every 100 ms
WRITE_BLOCK = 18  # registers 0–17: target, feed, command, sequence
STATUS_BLOCK = 16  # registers 20–35: actual position and status
SIZE = 36

CMD_MOVE, CMD_STOP, CMD_RESET = 1, 2, 3

#: Shortest wait between status polls of a move, s (:meth:`ModbusMachine.poll_delay`).
MIN_POLL = 0.001

FAULT_TEXT = {
    1: "servo / following error",
    2: "target outside the machine's travel",
    3: "target or feed not valid",
}

_F64 = ModbusTcpClient.DATATYPE.FLOAT64
_FUNCTION_NAMES = {
    0x03: "read holding registers (0x03)",
    0x04: "read input registers (0x04)",
    0x06: "write single register (0x06)",
    0x10: "write multiple registers (0x10)",
}


def encode_f64(values: Sequence[float], word_order: WordOrder = "big") -> list[int]:
    """IEEE-754 float64 values to 16-bit registers, 4 per value.

    ``word_order="big"``: the most significant word first (bytes within a word are always
    big-endian, as Modbus transmits them).
    """
    regs: list[int] = []
    for v in values:
        regs += ModbusTcpClient.convert_to_registers(float(v), _F64, word_order=word_order)
    return regs


def decode_f64(registers: Sequence[int], word_order: WordOrder = "big") -> list[float]:
    """16-bit registers (4 per value) to float64 values (inverse of :func:`encode_f64`)."""
    regs = list(registers)
    if len(regs) % 4:
        raise ValueError(f"{len(regs)} registers are not a whole number of float64 values")
    return [
        float(ModbusTcpClient.convert_from_registers(regs[i : i + 4], _F64, word_order=word_order))
        for i in range(0, len(regs), 4)
    ]


def exception_text(code: int) -> str:
    """Name of a Modbus exception code, e.g. ``2 (ILLEGAL_ADDRESS)``."""
    try:
        return f"{code} ({ExcCodes(code).name})"
    except ValueError:
        return str(code)


TEMPERATURE_TYPES = {"float64": 4, "float32": 2, "int16": 1, "uint16": 1}
"""Encodings of a temperature sensor register and the registers each takes."""


@dataclass(frozen=True)
class TemperatureSensor:
    """A machine (scale) temperature sensor behind a Modbus register (the machine file's
    ``[controller.temperature]``, docs/machine-modbus.md "Temperature sensor").

    Attributes
    ----------
    register : int
        Its first register's address (absolute: the map's ``base`` does not apply).
    table : {"input", "holding"}
        Input registers (function 0x04) or holding registers (0x03).
    type : {"float64", "float32", "int16", "uint16"}
        IEEE-754 values in the controller's word order, or an integer count × ``scale``.
    scale : float
        °C per count of an integer register (1 for the floats).
    u_c : float
        The sensor's standard uncertainty, K (its calibration and resolution).
    """

    register: int
    table: str = "input"
    type: str = "float32"
    scale: float = 1.0
    u_c: float = 0.1

    def decode(self, registers: Sequence[int], word_order: WordOrder) -> float:
        """The temperature the registers hold, °C."""
        regs = list(registers)
        if self.type in ("int16", "uint16"):
            raw = regs[0] - 65536 if self.type == "int16" and regs[0] >= 32768 else regs[0]
            return float(raw) * self.scale
        kind = _F64 if self.type == "float64" else ModbusTcpClient.DATATYPE.FLOAT32
        return float(ModbusTcpClient.convert_from_registers(regs, kind, word_order=word_order))


@dataclass(frozen=True)
class Status:
    """Registers 20–35 decoded.

    Attributes
    ----------
    position : (float, float, float)
        The machine's scales, mm.
    state : MachineState
    last_seq : int
    fault_code : int
    heartbeat : int
    """

    position: tuple[float, float, float]
    state: MachineState
    last_seq: int
    fault_code: int
    heartbeat: int


class ModbusMachine:
    """A machine behind the Modbus TCP register map of docs/machine-modbus.md.

    Parameters
    ----------
    host, port : str, int
        The machine's Modbus TCP server.
    travel : dict of {"x", "y", "z"} to (float, float)
        Configured travel, mm: a target outside it is refused (OutOfTravel) before any traffic.
    device_id : int
        Modbus unit / device id.
    base : int
        Address of register 0 of the map.
    word_order : {"big", "little"}
        Word order of the float64 values ("big": most significant word first).
    timeout : float
        Timeout of one request (connect or reply), s.
    feed : float
        Path speed of moves, mm/s.
    heartbeat_timeout : float
        A heartbeat unchanged for this long while polling means a dead controller, s.
    reconnect_attempts : int
        Reconnection attempts after a dropped connection before giving up (DeviceTimeout).
    backoff : float
        First reconnection delay, s; doubled after every failed attempt (at most 2 s).
    poll_interval : float
        Longest delay between status polls while moving, s (:meth:`poll_delay`).
    position_tolerance : float
        In position means within this distance of the target on every axis, mm.
    move_timeout : float
        The longest a move may take before it is stopped, s: what the run engine passes to
        :meth:`move_to` (the machine file's ``[controller] move_timeout``).
    client_factory : callable, optional
        ``client_factory(host, port, timeout)`` returning a pymodbus-style sync client (tests).
    temperature : TemperatureSensor, optional
        The machine's scale temperature sensor (:meth:`read_temperature`); None: it has none.
    time_scale : float
        The machine's seconds per host second: 1 for a real machine; a simulator's N
        (``volmap sim --time-scale N``: ``volmap run`` sets it from the simulator's
        ``SIM:CLOCK?``), so that :meth:`poll_delay` waits the time still to go at the feed in
        host seconds.
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        travel: Mapping[str, tuple[float, float]],
        device_id: int = 1,
        base: int = 0,
        word_order: WordOrder = "big",
        timeout: float = 1.0,
        feed: float = 50.0,
        heartbeat_timeout: float = 0.5,
        reconnect_attempts: int = 5,
        backoff: float = 0.05,
        poll_interval: float = 0.02,
        position_tolerance: float = 0.001,
        move_timeout: float = 120.0,
        client_factory: Callable[[str, int, float], Any] | None = None,
        temperature: TemperatureSensor | None = None,
        time_scale: float = 1.0,
    ) -> None:
        self.host, self.port = host, int(port)
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ValueError(f"time_scale must be a positive number, not {time_scale!r}")
        self.time_scale = float(time_scale)
        self.temperature = temperature
        self.travel = _check_travel(travel)
        if word_order not in ("big", "little"):
            raise ValueError(f"word_order must be 'big' or 'little', not {word_order!r}")
        if not (math.isfinite(feed) and feed > 0):
            raise ValueError(f"feed must be a positive number of mm/s, not {feed!r}")
        self.device_id = int(device_id)
        self.base = int(base)
        self.word_order: WordOrder = word_order
        self.timeout = float(timeout)
        self.feed = float(feed)
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.reconnect_attempts = int(reconnect_attempts)
        self.backoff = float(backoff)
        self.poll_interval = float(poll_interval)
        self.position_tolerance = float(position_tolerance)
        if not (math.isfinite(move_timeout) and move_timeout > 0):
            raise ValueError(f"move_timeout must be a positive number of s, not {move_timeout!r}")
        self.move_timeout = float(move_timeout)
        self._factory = client_factory or _default_client
        self._client: Any = None
        self._seq = 0
        self._hb_value: int | None = None
        self._hb_since = 0.0
        self._hb_read = 0.0
        self.reconnects = 0  #: reconnections made so far (diagnostics)

    # ------------------------------------------------------------------ connection

    def connect(self) -> None:
        """Open the connection and read the last accepted sequence number."""
        if self._client is None:
            self._client = self._factory(self.host, self.port, self.timeout)
        if not self._client.connect():
            self._reconnect(f"cannot connect to {self.host}:{self.port}", made=False)
        status = self.status()
        self._seq = status.last_seq

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> ModbusMachine:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ Machine protocol

    def state(self) -> MachineState:
        return self.status().state

    def position(self) -> tuple[float, float, float]:
        return self.status().position

    def status(self) -> Status:
        """Read registers 20–35 (one request) and check the heartbeat."""
        regs = self._read(ACTUAL, STATUS_BLOCK)
        x, y, z = decode_f64(regs[:12], self.word_order)
        try:
            state = MachineState(regs[STATE - ACTUAL])
        except ValueError:
            raise ProtocolError(
                f"machine state register {self.base + STATE} holds {regs[STATE - ACTUAL]}, "
                f"not one of {[int(s) for s in MachineState]}"
            ) from None
        status = Status(
            (x, y, z),
            state,
            regs[LAST_SEQ - ACTUAL],
            regs[FAULT_CODE - ACTUAL],
            regs[HEARTBEAT - ACTUAL],
        )
        self._check_heartbeat(status.heartbeat)
        return status

    def read_temperature(self) -> tuple[float, float]:
        """One reading of the machine's temperature sensor: (°C, its standard uncertainty K).

        Raises
        ------
        ProtocolError
            No sensor is configured, the register cannot be read, or it holds no finite number.
        """
        sensor = self.temperature
        if sensor is None:
            raise ProtocolError("no temperature sensor register is configured")
        count = TEMPERATURE_TYPES[sensor.type]
        function = 0x04 if sensor.table == "input" else 0x03
        name = "read_input_registers" if function == 0x04 else "read_holding_registers"

        def request() -> Any:  # the client looked up now: a reconnect may have made a new one
            return getattr(self._client, name)(sensor.register, count=count,
                                               device_id=self.device_id)

        reply = self._request(request, function, sensor.register - self.base, count)
        regs = list(getattr(reply, "registers", []))
        if len(regs) != count:
            raise ProtocolError(f"read of {count} registers at {sensor.register} returned "
                                f"{len(regs)}")
        value = sensor.decode(regs, self.word_order)
        if not math.isfinite(value):
            raise ProtocolError(f"temperature register {sensor.register} holds {value!r}")
        return value, sensor.u_c

    def move_to(self, x: float, y: float, z: float, timeout: float) -> None:
        """Move to (x, y, z), mm, and return when in position.

        Raises
        ------
        OutOfTravel
            Target outside the configured travel (nothing sent).
        MachineFault, EStop
            The machine faults or is in emergency stop (before or during the move).
        DeviceTimeout
            Not in position within ``timeout`` s (a stop command is sent), a dead heartbeat, a
            command never accepted, or a connection that could not be re-made.
        ProtocolError
            A Modbus exception response or a malformed reply.
        """
        target = (float(x), float(y), float(z))
        self.check_travel(target)
        deadline = time.monotonic() + float(timeout)
        if self._client is None:
            self.connect()
        before = self.status()
        self._raise_for_state(before, "before the move")
        seq = self._next_seq(before.last_seq)
        regs = [*encode_f64([*target, self.feed], self.word_order), CMD_MOVE, seq]
        self._write(TARGET, regs)
        self._seq = seq
        accept_by = time.monotonic() + max(self.timeout, 2 * self.poll_interval)
        resent = False
        polls = 0
        while True:
            try:
                status = self.status()
            except DeviceTimeout:  # dead heartbeat: the move may still be running
                self._stop_quietly()
                raise
            if status.last_seq != seq:
                if status.last_seq != before.last_seq:  # repeating ours could now move twice
                    raise ProtocolError(
                        f"another client sent command seq {status.last_seq} during the move to "
                        f"{target} (ours: {seq}); one master at a time"
                    )
                if time.monotonic() > accept_by:
                    if resent:
                        raise DeviceTimeout(f"the machine did not accept move command seq {seq}")
                    self._write(TARGET, regs)  # same sequence number: executed at most once
                    resent = True
                    accept_by = time.monotonic() + self.timeout
            else:
                self._raise_for_state(status, f"during the move to {target}")
                if status.state == MachineState.IN_POSITION:
                    off = max(abs(a - b) for a, b in zip(status.position, target, strict=True))
                    if off <= self.position_tolerance:
                        return
                    raise MachineFault(
                        f"the machine stopped {off:.4f} mm short of the target {target} "
                        f"(at {status.position})"
                    )
            if time.monotonic() > deadline:
                self._stop_quietly()
                raise DeviceTimeout(
                    f"move to {target} not in position after {timeout:g} s "
                    f"(state {status.state.name}, at {status.position}); stop sent"
                )
            time.sleep(self.poll_delay(polls, status.position, target))
            polls += 1

    def poll_delay(
        self, polls: int, position: Sequence[float], target: Sequence[float]
    ) -> float:
        """Wait before status poll ``polls + 1`` of a move, s.

        Doubling from :data:`MIN_POLL` (a fast or simulated machine is seen in position soon
        after it arrives), never longer than the time still to go at the feed
        (|target − position| / feed / :attr:`time_scale`, host seconds: a slow machine is seen
        soon after it arrives too, and a simulated one on a fast clock) nor
        :attr:`poll_interval`, and never shorter than :data:`MIN_POLL`.
        """
        to_go = math.dist(position, target) / self.feed / self.time_scale
        return max(MIN_POLL, min(self.poll_interval, MIN_POLL * 2.0 ** min(polls, 30), to_go))

    def stop(self) -> None:
        """Stop the current move (command 2)."""
        self._command(CMD_STOP)

    def reset(self) -> MachineState:
        """Reset a fault or a released emergency stop (command 3); returns the new state."""
        self._command(CMD_RESET)
        return self.status().state

    # ------------------------------------------------------------------ helpers

    def check_travel(self, target: Sequence[float]) -> None:
        """OutOfTravel unless every coordinate is finite and within the configured travel."""
        for axis, value in zip(("x", "y", "z"), target, strict=True):
            lo, hi = self.travel[axis]
            if not (math.isfinite(value) and lo <= value <= hi):
                raise OutOfTravel(
                    f"target {axis} = {value} mm is outside the travel [{lo}, {hi}] mm; "
                    "nothing was sent"
                )

    def _command(self, code: int) -> None:
        if self._client is None:
            self.connect()
        before = self.status()
        seq = self._next_seq(before.last_seq)
        self._write(COMMAND, [code, seq])
        self._seq = seq
        accept_by = time.monotonic() + self.timeout
        while self.status().last_seq != seq:
            if time.monotonic() > accept_by:
                raise DeviceTimeout(f"the machine did not accept command {code} seq {seq}")
            time.sleep(self.poll_interval)

    def _stop_quietly(self) -> None:
        """Best effort stop (command 2, no status read, no wait), e.g. after a timeout."""
        try:
            seq = self._next_seq(-1)
            self._write(COMMAND, [CMD_STOP, seq])
            self._seq = seq
        except DriverError:
            pass

    def _next_seq(self, last_accepted: int) -> int:
        seq = self._seq % 0xFFFF + 1  # 1 … 65535, never 0
        if seq == last_accepted:  # someone else used it: it would be ignored
            seq = seq % 0xFFFF + 1
        return seq

    @staticmethod
    def _raise_for_state(status: Status, when: str) -> None:
        if status.state == MachineState.ESTOP:
            raise EStop(f"the machine is in emergency stop ({when})", status.fault_code or None)
        if status.state == MachineState.FAULT:
            text = FAULT_TEXT.get(status.fault_code, "unknown fault")
            raise MachineFault(
                f"machine fault {status.fault_code}: {text} ({when})", status.fault_code
            )
        if status.state == MachineState.NOT_HOMED:
            raise MachineFault(f"the machine is not homed ({when})")

    def _check_heartbeat(self, value: int) -> None:
        now = time.monotonic()
        stale_read = now - self._hb_read > self.heartbeat_timeout
        self._hb_read = now
        if value != self._hb_value or stale_read:
            # a change, or the first read after a pause: a new observation to compare against
            self._hb_value, self._hb_since = value, now
            return
        if now - self._hb_since > self.heartbeat_timeout:
            self._hb_value = None  # the next call watches afresh
            raise DeviceTimeout(
                f"heartbeat stopped: register {self.base + HEARTBEAT} stuck at {value} for "
                f"{now - self._hb_since:.2f} s (limit {self.heartbeat_timeout:g} s)"
            )

    def _read(self, offset: int, count: int) -> list[int]:
        def request() -> Any:
            return self._client.read_holding_registers(
                self.base + offset, count=count, device_id=self.device_id
            )

        reply = self._request(request, 0x03, offset, count)
        regs = list(getattr(reply, "registers", []))
        if len(regs) != count:
            raise ProtocolError(
                f"read of {count} registers at {self.base + offset} returned {len(regs)}"
            )
        return regs

    def _write(self, offset: int, values: list[int]) -> None:
        def request() -> Any:
            return self._client.write_registers(
                self.base + offset, values, device_id=self.device_id
            )

        self._request(request, 0x10, offset, len(values))

    def _request(self, request: Callable[[], Any], function: int, offset: int, count: int) -> Any:
        """Run one request; after a link failure reconnect and repeat it (same payload)."""
        if self._client is None:
            self.connect()
        what = f"{_FUNCTION_NAMES.get(function, hex(function))} at {self.base + offset}"
        failures = 0
        while True:
            try:
                reply = request()
                break
            except (ModbusException, OSError) as exc:
                failures += 1
                if failures > self.reconnect_attempts:
                    raise DeviceTimeout(f"{what} failed {failures} times, last: {exc}") from exc
                self._reconnect(f"{what} failed: {exc}")
        if reply is None:
            raise ProtocolError(f"no reply to {what}")
        if reply.isError():
            code = getattr(reply, "exception_code", None)
            raise ProtocolError(
                f"Modbus exception response to {what}, count {count}: exception code "
                f"{exception_text(code) if code is not None else '?'}"
            )
        return reply

    def _reconnect(self, reason: str, made: bool = True) -> None:
        """Close and re-open the connection with exponential backoff, or ConnectionLost (a
        DeviceTimeout) after ``reconnect_attempts`` attempts. ``made``: False while the first
        connection is being opened (the message then says so, not "lost")."""
        delay = self.backoff
        last = reason
        for _ in range(self.reconnect_attempts):
            if self._client is not None:
                self._client.close()
            time.sleep(delay)
            delay = min(2.0 * delay, 2.0)
            if self._client is None:
                self._client = self._factory(self.host, self.port, self.timeout)
            try:
                if self._client.connect():
                    self.reconnects += 1
                    self._hb_value = None  # a new connection: restart the heartbeat watch
                    return
            except OSError as exc:
                last = f"{reason}; reconnect: {exc}"
        if not made:
            raise ConnectionLost(
                f"cannot open the machine at modbus://{self.host}:{self.port}: no Modbus TCP "
                f"server answers there ({1 + self.reconnect_attempts} attempts)"
            )
        raise ConnectionLost(
            f"connection to {self.host}:{self.port} lost and not re-made after "
            f"{self.reconnect_attempts} attempts ({last})"
        )


def _default_client(host: str, port: int, timeout: float) -> ModbusTcpClient:
    # retries=0: this driver decides about repeating (after reconnecting), not pymodbus
    return ModbusTcpClient(host, port=port, timeout=timeout, retries=0)


def _check_travel(travel: Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    out: dict[str, tuple[float, float]] = {}
    for axis in ("x", "y", "z"):
        if axis not in travel:
            raise ValueError(f"travel: missing axis {axis!r} (need x, y, z)")
        lo, hi = (float(v) for v in travel[axis])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"travel.{axis}: need finite lower < upper, got ({lo}, {hi})")
        out[axis] = (lo, hi)
    return out
