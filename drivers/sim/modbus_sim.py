"""A Modbus TCP server in front of a :class:`~drivers.sim.machine_model.MachineSim`.

The register map is docs/machine-modbus.md (the same constants as the client,
:mod:`drivers.modbus_machine`). The server runs pymodbus in a background thread with its own
asyncio loop:

- pymodbus 3.16 serves a ``SimDevice`` (the ``ModbusDeviceContext`` / data-block classes are
  deprecated and converted to it, so overriding a data block's ``setValues`` no longer sees the
  writes). Its ``action`` coroutine is called before every read and write; here it copies the
  machine's state into the registers on a read, and on a write that covers registers 16–17 it
  executes the command once per new sequence number.
- The machine moves in *simulated* time (:class:`~drivers.sim.clock.SimClock`, possibly faster
  than the host's): before every request is answered, and on every tick, the machine is advanced
  to the clock's present, so a poll sees exactly where a machine moving at its feed would be.
- A ticker task runs every ``tick`` host seconds: it advances the machine too, increments the
  heartbeat (register 35; a link-liveness signal, host time) and performs due connection drops
  (so does every request: a drop is due once the move passes its drop point, at any clock);
  :meth:`ModbusMachineServer.pause` freezes motion and heartbeat.
- ``port=0`` binds an ephemeral port; the bound port is read back from the listening socket
  (``server.transport.sockets[0]``), so there is no window in which another process could take
  it (unlike "bind a socket, close it, pass the number on").
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from typing import Literal

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusTcpServer
from pymodbus.server.base import ModbusBaseServer
from pymodbus.simulator import DataType, SimData, SimDevice

from drivers.modbus_machine import (
    ACTUAL,
    COMMAND,
    FAULT_CODE,
    FEED,
    HEARTBEAT,
    LAST_SEQ,
    SEQ,
    SIZE,
    STATE,
    TARGET,
    decode_f64,
    encode_f64,
)
from drivers.sim.clock import SimClock
from drivers.sim.machine_model import CMD_MOVE, COMMANDS, MachineSim

TEMPERATURE = SIZE
"""Registers 36–39 (after the map of docs/machine-modbus.md): the scales' temperature sensor,
float64 °C in the map's word order, read only, served as holding and as input registers (one
shared block): what a machine file's ``[controller.temperature]`` names to read it
(drivers/sim/thermal.py)."""

_WRITE_FUNCTIONS = (6, 16, 23)


class ModbusMachineServer:
    """Serve a simulated machine over Modbus TCP on a background thread.

    Parameters
    ----------
    sim : MachineSim
        The simulated machine (may be shared with a tracker simulator).
    host : str
        Interface to listen on (default loopback).
    port : int
        TCP port; 0 picks a free ephemeral port (see :meth:`start`).
    base : int
        Address of register 0 of the map.
    word_order : {"big", "little"}
        Word order of the float64 registers ("big": most significant word first).
    device_id : int
        Modbus unit id served (requests to other ids get exception 4, device failure).
    tick : float
        Ticker period, host s: heartbeat increment and drop check (≤ 0.1 s).
    clock : SimClock, optional
        The simulated time the machine moves in (default: real time, scale 1).

    Examples
    --------
    >>> with ModbusMachineServer(MachineSim()) as server:   # doctest: +SKIP
    ...     host, port = server.address
    """

    def __init__(
        self,
        sim: MachineSim,
        host: str = "127.0.0.1",
        port: int = 0,
        base: int = 0,
        word_order: Literal["big", "little"] = "big",
        device_id: int = 1,
        tick: float = 0.02,
        clock: SimClock | None = None,
    ) -> None:
        if not 0 < tick <= 0.1:
            raise ValueError(f"tick must be in (0, 0.1] s (heartbeat every 100 ms), not {tick}")
        if word_order not in ("big", "little"):
            raise ValueError(f"word_order must be 'big' or 'little', not {word_order!r}")
        if not 0 <= base <= 65535 - SIZE - 4:
            raise ValueError(f"base {base} leaves no room for the {SIZE} registers")
        self.sim = sim
        self.host, self.port = host, int(port)
        self.base = int(base)
        self.word_order: Literal["big", "little"] = word_order
        self.device_id = int(device_id)
        self.tick = float(tick)
        self.clock = SimClock() if clock is None else clock
        self._sim_time = self.clock.now()  # simulated time the machine has been advanced to
        self.requests = 0  #: requests served (reads and writes), for tests and diagnostics
        self.drops = 0  #: connection drops performed
        self.heartbeat = 0
        self._paused = False
        self._regs = [0] * SIZE
        snap = sim.snapshot()
        self._regs[TARGET : TARGET + 12] = encode_f64(snap.position, word_order)
        self._regs[FEED : FEED + 4] = encode_f64([0.0], word_order)
        self._regs[SEQ] = snap.last_seq
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._server: ModbusTcpServer | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._bound: tuple[str, int] | None = None

    # ------------------------------------------------------------------ life cycle

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually listened on (after :meth:`start`)."""
        if self._bound is None:
            raise RuntimeError("server not started")
        return self._bound

    def start(self, timeout: float = 5.0) -> tuple[str, int]:
        """Start listening; returns (host, port), the port as bound (ephemeral if 0)."""
        if self._thread is not None:
            raise RuntimeError("server already started")
        self._thread = threading.Thread(target=self._run, name="modbus-machine-sim", daemon=True)
        self._thread.start()
        if not self._started.wait(timeout):
            raise RuntimeError("Modbus simulator did not start in time")
        if self._error is not None:
            self._thread.join(timeout)
            self._thread = None
            raise RuntimeError(
                f"Modbus simulator could not listen on {self.host}:{self.port}: {self._error}"
            ) from self._error
        return self.address

    def stop(self, timeout: float = 5.0) -> None:
        """Close every connection and the listening socket, stop the thread (idempotent)."""
        thread, loop, stopping = self._thread, self._loop, self._stopping
        if thread is None:
            return
        if loop is not None and stopping is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # loop already finished
                loop.call_soon_threadsafe(stopping.set)
        thread.join(timeout)
        if thread.is_alive():
            raise RuntimeError("Modbus simulator thread did not stop")
        self._thread = None

    def __enter__(self) -> ModbusMachineServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ faults on demand

    def pause(self) -> None:
        """Freeze the ticker: no motion, no heartbeat (a hung controller that still answers)."""
        self._paused = True

    def resume(self) -> None:
        self._paused = False

    def drop_connections(self) -> None:
        """Drop every client connection now (thread-safe)."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._abort_connections)

    # ------------------------------------------------------------------ the loop

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported through start()
            if not self._started.is_set():
                self._error = exc
                self._started.set()

    async def _main(self) -> None:
        try:
            device = SimDevice(
                self.device_id,
                simdata=[
                    SimData(self.base + TARGET, count=SEQ + 1, datatype=DataType.REGISTERS),
                    SimData(
                        self.base + ACTUAL,
                        count=SIZE - ACTUAL,
                        datatype=DataType.REGISTERS,
                        readonly=True,
                    ),
                    SimData(  # the scales' temperature sensor (holding and input registers)
                        self.base + TEMPERATURE,
                        count=4,
                        datatype=DataType.REGISTERS,
                        readonly=True,
                    ),
                ],
                action=self._action,
            )
            self._server = ModbusTcpServer(device, address=(self.host, self.port))
            await self._server.serve_forever(background=True)
            listener = self._server.transport
            sockname = listener.sockets[0].getsockname()  # type: ignore[attr-defined]
            self._bound = (sockname[0], int(sockname[1]))
            self._stopping = asyncio.Event()
            self._loop = asyncio.get_running_loop()
            ticker = asyncio.create_task(self._ticker())
        except BaseException as exc:
            self._error = exc
            self._started.set()
            if self._server is not None:
                await self._server.shutdown()
            return
        self._started.set()
        try:
            await self._stopping.wait()
        finally:
            ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await ticker
            await self._server.shutdown()  # closes the listener and every connection
            with contextlib.suppress(Exception):
                await listener.wait_closed()  # type: ignore[attr-defined]
            if ModbusBaseServer.active_server is self._server:
                ModbusBaseServer.active_server = None

    def _advance(self) -> None:
        """Move the machine on to the clock's present (not while paused: a hung controller)."""
        now = self.clock.now()
        if not self._paused:
            self.sim.tick(now - self._sim_time)
        self._sim_time = now

    async def _ticker(self) -> None:
        while True:
            await asyncio.sleep(self.tick)
            self._advance()
            if not self._paused:
                self.heartbeat = (self.heartbeat + 1) & 0xFFFF
                if self.sim.take_drop():
                    self._abort_connections()

    def _abort_connections(self) -> None:
        if self._server is None:
            return
        for conn in list(self._server.active_connections.values()):
            transport = conn.transport
            if transport is not None:
                transport.abort()  # like a cable pulled: no FIN handshake, pending data lost
                self.drops += 1

    # ------------------------------------------------------------------ registers

    async def _action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        """pymodbus SimDevice hook, called before every request touches ``registers``."""
        self.requests += 1
        self._advance()  # a previous move ends (or a fault happens) before this request
        if self.sim.take_drop():  # the move passed its drop point: this request's reply is lost
            self._abort_connections()
        if set_values and function_code in _WRITE_FUNCTIONS:
            refused = self._write(address - self.base, [int(v) for v in set_values])
            if refused is not None:
                return refused
        self._refresh()
        offset = self.base - start_address
        registers[offset : offset + SIZE] = self._regs
        first = address - self.base
        if first < TEMPERATURE + 4 and first + count > TEMPERATURE:  # read only when asked:
            # the sensor's noise is drawn per reading of it, not per status poll
            registers[offset + TEMPERATURE : offset + TEMPERATURE + 4] = encode_f64(
                [self.sim.read_temperature("modbus")], self.word_order)
        return None

    def _write(self, first: int, values: list[int]) -> ExcCodes | None:
        stop = first + len(values)
        has_command = first <= COMMAND < stop
        has_seq = first <= SEQ < stop
        if has_command != has_seq:
            return ExcCodes.ILLEGAL_VALUE  # command and sequence number go together
        image = list(self._regs)
        image[first:stop] = values
        if has_command and image[COMMAND] not in COMMANDS:
            return ExcCodes.ILLEGAL_VALUE
        self._regs = image
        if has_command:
            target = decode_f64(image[TARGET : TARGET + 12], self.word_order)
            (feed,) = decode_f64(image[FEED : FEED + 4], self.word_order)
            executed = self.sim.command(image[COMMAND], image[SEQ], target, feed)
            if executed and image[COMMAND] == CMD_MOVE and self.sim.take_drop_reply():
                self._abort_connections()  # the command is taken, its reply is lost
        return None

    def _refresh(self) -> None:
        snap = self.sim.snapshot()
        self._regs[ACTUAL : ACTUAL + 12] = encode_f64(snap.position, self.word_order)
        self._regs[STATE] = int(snap.state)
        self._regs[LAST_SEQ] = snap.last_seq
        self._regs[FAULT_CODE] = snap.fault_code
        self._regs[HEARTBEAT] = self.heartbeat
