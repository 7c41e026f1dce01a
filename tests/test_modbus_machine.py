"""ModbusMachine against the live simulator on loopback (ephemeral ports) and against scripted
Modbus TCP frames built by hand; ManualMachine against scripted answers."""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient

from drivers.base import (
    DeviceTimeout,
    EStop,
    Machine,
    MachineFault,
    MachineState,
    OutOfTravel,
    ProtocolError,
)
from drivers.manual_machine import ManualAbort, ManualMachine
from drivers.modbus_machine import ModbusMachine, decode_f64, encode_f64
from drivers.sim.clock import SimClock
from drivers.sim.machine_model import DEFAULT_TRAVEL, ErrorModel, FaultRates, MachineSim
from drivers.sim.modbus_sim import ModbusMachineServer

TRAVEL = dict(DEFAULT_TRAVEL)


def port_is_closed(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        try:
            s.connect((host, port))
        except OSError:
            return True
    return False


@pytest.fixture
def serve() -> Iterator[Callable[..., ModbusMachineServer]]:
    """Start simulators; every one is stopped and its port checked closed afterwards."""
    servers: list[ModbusMachineServer] = []
    bound: list[tuple[str, int]] = []

    def start(sim: MachineSim | None = None, **kwargs) -> ModbusMachineServer:
        server = ModbusMachineServer(MachineSim() if sim is None else sim, **kwargs)
        servers.append(server)
        bound.append(server.start())
        return server

    try:
        yield start
    finally:
        for server in servers:
            server.stop()
        for host, port in bound:
            assert port_is_closed(host, port), f"port {port} still listening"
        assert not [t for t in threading.enumerate() if t.name == "modbus-machine-sim"]


@pytest.fixture
def machines() -> Iterator[Callable[..., ModbusMachine]]:
    made: list[ModbusMachine] = []

    def make(server: ModbusMachineServer, **kwargs) -> ModbusMachine:
        host, port = server.address
        kwargs.setdefault("travel", TRAVEL)
        kwargs.setdefault("feed", 500.0)
        kwargs.setdefault("backoff", 0.01)
        m = ModbusMachine(host, port, **kwargs)
        made.append(m)
        return m

    try:
        yield make
    finally:
        for m in made:
            m.close()


# ---------------------------------------------------------------------- codec


def test_float64_registers_of_600_498() -> None:
    assert encode_f64([600.498]) == [0x4082, 0xC3FB, 0xE76C, 0x8B44]
    assert encode_f64([600.498], "little") == [0x8B44, 0xE76C, 0xC3FB, 0x4082]
    assert struct.unpack(">d", struct.pack(">4H", 0x4082, 0xC3FB, 0xE76C, 0x8B44))[0] == 600.498
    assert decode_f64([0x4082, 0xC3FB, 0xE76C, 0x8B44, 0x4049, 0, 0, 0]) == [600.498, 50.0]


# ---------------------------------------------------------------------- live simulator


@pytest.mark.parametrize(("base", "word_order"), [(0, "big"), (1000, "little")])
def test_move_and_read_back(serve, machines, base: int, word_order: str) -> None:
    sim = MachineSim(tool_offset=(0.0, 0.0, -80.0), max_feed=5000.0)
    server = serve(sim, base=base, word_order=word_order)
    m = machines(server, base=base, word_order=word_order, feed=5000.0)
    assert isinstance(m, Machine)
    m.connect()
    assert m.state() == MachineState.IN_POSITION
    m.move_to(600.498, 550.831, -550.738, timeout=5.0)
    assert m.position() == (600.498, 550.831, -550.738)
    assert sim.snapshot().moves == 1
    expected = ErrorModel.default().actual([600.498, 550.831, -550.738], (0, 0, -80))[0]
    np.testing.assert_allclose(sim.reflector(), expected, atol=1e-12)
    m.move_to(10.0, 20.0, -30.0, timeout=5.0)
    assert m.position() == (10.0, 20.0, -30.0) and sim.snapshot().moves == 2


def test_move_takes_distance_over_feed(serve, machines) -> None:
    """A second client sees the machine midway; the move lasts L / feed of simulated time (the
    server's clock at 4x real time; tests/test_sim_clock.py holds the positions exactly)."""
    sim = MachineSim()
    server = serve(sim, clock=SimClock(4.0))
    m = machines(server, feed=400.0)
    m.connect()
    seen: list[tuple[MachineState, float]] = []
    done = threading.Event()

    def watch() -> None:  # a second client watching the move through the registers
        with ModbusTcpClient(server.address[0], port=server.address[1]) as c:
            while not done.is_set():
                regs = c.read_holding_registers(20, count=16, device_id=1).registers
                seen.append((MachineState(regs[12]), decode_f64(regs[:4])[0]))
                time.sleep(0.005)

    watcher = threading.Thread(target=watch)
    watcher.start()
    try:
        start = server.clock.now()
        m.move_to(300.0, 0.0, -400.0, timeout=5.0)  # 500 mm at 400 mm/s: 1.25 s simulated
        elapsed = server.clock.now() - start
    finally:
        done.set()
        watcher.join()
    assert elapsed >= 500.0 / 400.0  # cannot arrive faster than the feed allows
    assert sim.moving_s == pytest.approx(500.0 / 400.0, rel=1e-9)
    midway = [x for state, x in seen if state == MachineState.MOVING and 0.0 < x < 300.0]
    assert len(midway) >= 5


def test_repeated_command_write_does_not_move_twice(serve, wait_until) -> None:
    sim = MachineSim()
    server = serve(sim)
    with ModbusTcpClient(server.address[0], port=server.address[1]) as c:
        move_a = [*encode_f64([100.0, 0.0, 0.0, 500.0]), 1, 7]
        assert not c.write_registers(0, move_a, device_id=1).isError()
        assert not c.write_registers(0, move_a, device_id=1).isError()  # a retried write
        move_b = [*encode_f64([900.0, 0.0, 0.0, 500.0]), 1, 7]  # same sequence number
        assert not c.write_registers(0, move_b, device_id=1).isError()
        wait_until(lambda: sim.state == MachineState.IN_POSITION, "the 100 mm move to end")
        regs = c.read_holding_registers(20, count=16, device_id=1).registers
        assert decode_f64(regs[:4]) == [100.0]
        assert regs[12] == MachineState.IN_POSITION and regs[13] == 7
        # the target registers hold what was written last, the machine did not act on it
        assert decode_f64(c.read_holding_registers(0, count=4, device_id=1).registers) == [900.0]
        reply = c.read_holding_registers(16, count=4, device_id=1)  # 18, 19 are not mapped
        assert reply.isError() and reply.exception_code == 2
        assert sim.snapshot().moves == 1
        move_b[-1] = 8
        assert not c.write_registers(0, move_b, device_id=1).isError()
        assert sim.snapshot().moves == 2  # executed while the write was served
        # command and sequence number must come together; unknown commands are refused
        for address, values in ((16, [1]), (17, [9]), (16, [7, 9])):
            reply = c.write_registers(address, values, device_id=1)
            assert reply.isError() and reply.exception_code == 3
        reply = c.write_register(17, 9, device_id=1)
        assert reply.isError() and reply.exception_code == 3
        reply = c.write_registers(32, [0], device_id=1)  # status is read only
        assert reply.isError() and reply.exception_code == 2
        assert sim.snapshot().moves == 2 and sim.snapshot().last_seq == 8


def test_reply_lost_after_command_is_taken(serve, machines) -> None:
    """The connection drops after the move is accepted, before its reply: the client
    reconnects, repeats the write with the same sequence number, and the machine moves once."""
    sim = MachineSim(faults=FaultRates(drop_reply=1.0))
    server = serve(sim)
    m = machines(server)
    m.connect()
    m.move_to(200.0, 100.0, -50.0, timeout=5.0)
    assert m.position() == (200.0, 100.0, -50.0)
    assert sim.snapshot().moves == 1
    assert server.drops >= 1 and m.reconnects >= 1


def test_dropped_connection_mid_move(serve, machines, wait_until) -> None:
    sim = MachineSim(faults=FaultRates(drop=1.0))  # every move: dropped at 10–90 % of the path
    server = serve(sim)
    m = machines(server, feed=500.0)
    m.connect()
    m.move_to(240.0, 0.0, -180.0, timeout=5.0)  # 300 mm: 0.6 s
    assert m.position() == (240.0, 0.0, -180.0)
    assert sim.snapshot().moves == 1 and server.drops == 1 and m.reconnects == 1
    server.drop_connections()  # and one on demand, between moves
    wait_until(lambda: server.drops == 2, "the connection drop on demand")
    sim.faults = FaultRates()
    m.move_to(200.0, 0.0, -180.0, timeout=5.0)
    assert sim.snapshot().moves == 2 and server.drops == 2


def test_estop_and_reset(serve, machines) -> None:
    sim = MachineSim(faults=FaultRates(estop=1.0))
    server = serve(sim)
    m = machines(server)
    m.connect()
    with pytest.raises(EStop, match="emergency stop"):
        m.move_to(300.0, 0.0, 0.0, timeout=5.0)
    sim.faults = FaultRates()
    with pytest.raises(EStop):  # refused before anything moves
        m.move_to(100.0, 0.0, 0.0, timeout=5.0)
    assert sim.snapshot().moves == 1
    assert m.reset() == MachineState.IN_POSITION
    m.move_to(100.0, 0.0, 0.0, timeout=5.0)
    assert m.position() == (100.0, 0.0, 0.0)


def test_fault_with_code_and_reset(serve, machines) -> None:
    sim = MachineSim(faults=FaultRates(fault=1.0))
    server = serve(sim)
    m = machines(server)
    m.connect()
    with pytest.raises(MachineFault, match="fault 1") as info:
        m.move_to(300.0, 0.0, 0.0, timeout=5.0)
    assert info.value.code == 1 and not isinstance(info.value, EStop)
    assert m.state() == MachineState.FAULT
    assert m.reset() == MachineState.IN_POSITION
    # the machine's own travel is narrower than the configured one: fault 2
    sim.faults = FaultRates()
    wide = machines(server, travel={**TRAVEL, "x": (0.0, 5000.0)})
    wide.connect()
    with pytest.raises(MachineFault, match="outside the machine's travel") as info:
        wide.move_to(4000.0, 0.0, 0.0, timeout=5.0)
    assert info.value.code == 2
    wide.reset()


def test_stuck_move_times_out_and_stops(serve, machines) -> None:
    sim = MachineSim(faults=FaultRates(stuck=1.0))
    server = serve(sim)
    m = machines(server)
    m.connect()
    with pytest.raises(DeviceTimeout, match=r"not in position after 0\.6 s"):
        m.move_to(500.0, 0.0, 0.0, timeout=0.6)
    assert sim.state == MachineState.IN_POSITION  # the stop was sent
    assert 0.0 < sim.position[0] < 500.0


def test_out_of_travel_is_refused_without_traffic(serve, machines) -> None:
    server = serve()
    m = machines(server)  # not even connected
    for target in ((1500.001, 0.0, 0.0), (0.0, -0.1, 0.0), (0.0, 0.0, 1.0), (float("nan"), 0, 0)):
        with pytest.raises(OutOfTravel, match="nothing was sent"):
            m.move_to(*target, timeout=1.0)
    assert server.requests == 0
    m.connect()
    before = server.requests
    with pytest.raises(OutOfTravel, match="x = 2000"):
        m.move_to(2000.0, 0.0, 0.0, timeout=1.0)
    assert server.requests == before


def test_dead_heartbeat_is_detected(serve, machines, wait_until) -> None:
    sim = MachineSim()
    server = serve(sim)
    m = machines(server, heartbeat_timeout=0.3)
    m.connect()
    server.pause()  # the controller hangs but still answers Modbus
    try:
        with pytest.raises(DeviceTimeout, match="heartbeat stopped"):
            m.move_to(300.0, 0.0, 0.0, timeout=5.0)
        stuck = server.heartbeat
    finally:
        server.resume()
    wait_until(lambda: server.heartbeat != stuck, "the heartbeat to beat again")
    m.move_to(0.0, 0.0, 0.0, timeout=5.0)  # alive again


def test_modbus_exception_response_is_protocol_error(serve, machines) -> None:
    server = serve()
    wrong_base = machines(server, base=10)  # reads 30–45: beyond the map
    with pytest.raises(ProtocolError, match=r"read holding registers \(0x03\) at 30") as info:
        wrong_base.connect()
    assert "exception code 2 (ILLEGAL_ADDRESS)" in str(info.value)
    wrong_unit = machines(server, device_id=7)
    # the server's answer to an unknown device id depends on pymodbus: the release this test
    # was written with answered SLAVE_FAILURE (4), 3.16 answers GATEWAY_NO_RESPONSE (11);
    # either way the client names the code it got
    with pytest.raises(ProtocolError,
                       match=r"exception code (4 \(\w+\)|11 \(GATEWAY_NO_RESPONSE\))"):
        wrong_unit.connect()


def test_server_gone_gives_device_timeout(serve, machines) -> None:
    server = serve()
    m = machines(server, reconnect_attempts=3, timeout=0.3)
    m.connect()
    server.stop()
    with pytest.raises(DeviceTimeout, match="after 3 attempts"):
        m.move_to(10.0, 0.0, 0.0, timeout=2.0)


def test_ephemeral_ports_and_clean_stop() -> None:
    a, b = ModbusMachineServer(MachineSim()), ModbusMachineServer(MachineSim())
    try:
        ha, pa = a.start()
        hb, pb = b.start()
        assert pa != pb and pa > 0 and pb > 0
        with ModbusTcpClient(ha, port=pa) as c:  # a connected client does not keep it alive
            assert not c.read_holding_registers(32, count=4, device_id=1).isError()
            a.stop()
        assert port_is_closed(ha, pa)
        a.stop()  # idempotent
    finally:
        a.stop()
        b.stop()
    assert port_is_closed(hb, pb)
    assert not [t for t in threading.enumerate() if t.name == "modbus-machine-sim"]


# ---------------------------------------------------------------------- scripted frames


def status_pdu(pos, state, last_seq, fault, heartbeat) -> bytes:
    regs = [*encode_words(pos), state, last_seq, fault, heartbeat]
    return struct.pack(">BB16H", 0x03, 32, *regs)


def encode_words(values) -> list[int]:
    """float64 → registers, most significant word first, without pymodbus."""
    return list(struct.unpack(">12H", struct.pack(">3d", *values)))


READ_STATUS = struct.pack(">BHH", 0x03, 20, 16)
DROP = None


class ScriptedServer:
    """Answers Modbus TCP requests from a script of (expected request PDU, reply PDU) pairs.

    A reply of ``DROP`` closes the connection instead of answering and accepts the next one.
    """

    def __init__(self, script: list[tuple[bytes, bytes | None]], unit: int = 1) -> None:
        self.script = list(script)
        self.unit = unit
        self.errors: list[str] = []
        self.connections = 0
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.listener.settimeout(5.0)
        self.port = self.listener.getsockname()[1]
        self.thread = threading.Thread(target=self._serve)
        self.thread.start()

    def _serve(self) -> None:
        conn = None
        try:
            for expected, reply in self.script:
                if conn is None:
                    conn, _ = self.listener.accept()
                    conn.settimeout(5.0)
                    self.connections += 1
                tid, pid, length, unit = struct.unpack(">HHHB", _recv(conn, 7))
                pdu = _recv(conn, length - 1)
                if (pid, unit, pdu) != (0, self.unit, expected):
                    self.errors.append(f"expected {expected.hex()} got {pdu.hex()} unit {unit}")
                    return
                if reply is DROP:
                    conn.close()
                    conn = None
                    continue
                conn.sendall(struct.pack(">HHHB", tid, 0, len(reply) + 1, unit) + reply)
            self.script = []
        except OSError as exc:
            self.errors.append(f"{type(exc).__name__}: {exc}")
        finally:
            if conn is not None:
                # wait for the client to hang up, so the last reply is surely read
                with contextlib.suppress(OSError):
                    conn.recv(1)
                conn.close()

    def close(self) -> None:
        self.thread.join(10.0)
        self.listener.close()


def _recv(conn: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = conn.recv(n - len(data))
        if not chunk:
            raise ConnectionError("client closed")
        data += chunk
    return data


def test_scripted_move_with_drop_resends_same_sequence_number() -> None:
    write_move = struct.pack(
        ">BHHB18H",
        0x10, 0, 18, 36,
        0x4082, 0xC3FB, 0xE76C, 0x8B44,  # x = 600.498
        0, 0, 0, 0,  # y = 0
        0xC081, 0x3000, 0, 0,  # z = -550.0
        0x4049, 0, 0, 0,  # feed 50
        1, 42,  # move, sequence number 42 = last accepted + 1
    )  # fmt: skip
    target = (600.498, 0.0, -550.0)
    script = [
        (READ_STATUS, status_pdu((0, 0, 0), 0, 41, 0, 1)),  # connect
        (READ_STATUS, status_pdu((0, 0, 0), 0, 41, 0, 2)),  # before the move
        (write_move, DROP),  # the connection drops: did the command arrive?
        (write_move, struct.pack(">BHH", 0x10, 0, 18)),  # the same request again, new link
        (READ_STATUS, status_pdu((300.0, 0, -275.0), 1, 42, 0, 3)),
        (READ_STATUS, status_pdu(target, 0, 42, 0, 4)),
    ]
    server = ScriptedServer(script)
    try:
        m = ModbusMachine("127.0.0.1", server.port, travel=TRAVEL, feed=50.0, backoff=0.01)
        m.connect()
        m.move_to(*target, timeout=5.0)
        m.close()
    finally:
        server.close()
    assert server.errors == [] and server.script == []
    assert server.connections == 2


def test_scripted_stop_short_of_the_target_is_a_machine_fault() -> None:
    """The machine accepts the move and reports in position, but its scales are 0.05 mm from
    the target (more than position_tolerance): a MachineFault naming the distance, never a
    silent reading at the wrong place."""
    write_move = struct.pack(
        ">BHHB18H",
        0x10, 0, 18, 36,
        0x4082, 0xC3FB, 0xE76C, 0x8B44,  # x = 600.498
        0, 0, 0, 0,  # y = 0
        0xC081, 0x3000, 0, 0,  # z = -550.0
        0x4049, 0, 0, 0,  # feed 50
        1, 8,  # move, sequence number 8 = last accepted + 1
    )  # fmt: skip
    target = (600.498, 0.0, -550.0)
    short = (600.448, 0.0, -550.0)
    script = [
        (READ_STATUS, status_pdu((0, 0, 0), 0, 7, 0, 1)),  # connect
        (READ_STATUS, status_pdu((0, 0, 0), 0, 7, 0, 2)),  # before the move
        (write_move, struct.pack(">BHH", 0x10, 0, 18)),
        (READ_STATUS, status_pdu(short, 0, 8, 0, 3)),  # accepted, "in position", 50 µm short
    ]
    server = ScriptedServer(script)
    try:
        m = ModbusMachine("127.0.0.1", server.port, travel=TRAVEL, feed=50.0,
                          position_tolerance=0.001)
        m.connect()
        with pytest.raises(MachineFault, match=r"stopped 0\.0500 mm short of the target"):
            m.move_to(*target, timeout=5.0)
        m.close()
    finally:
        server.close()
    assert server.errors == [] and server.script == []


def test_scripted_replies_map_to_typed_errors() -> None:
    script = [
        (READ_STATUS, status_pdu((0, 0, 0), 0, 5, 0, 1)),
        (READ_STATUS, status_pdu((0, 0, 0), 3, 5, 0, 2)),  # e-stop: refused before writing
        (READ_STATUS, status_pdu((0, 0, 0), 2, 5, 17, 3)),  # fault 17
        (READ_STATUS, struct.pack(">BB", 0x83, 0x04)),  # exception response: device failure
        (READ_STATUS, status_pdu((0, 0, 0), 9, 5, 0, 4)),  # no such state
    ]
    server = ScriptedServer(script)
    try:
        m = ModbusMachine("127.0.0.1", server.port, travel=TRAVEL)
        m.connect()
        with pytest.raises(EStop):
            m.move_to(1.0, 2.0, -3.0, timeout=1.0)
        with pytest.raises(MachineFault, match="fault 17: unknown fault") as info:
            m.move_to(1.0, 2.0, -3.0, timeout=1.0)
        assert info.value.code == 17
        with pytest.raises(ProtocolError, match=r"\(0x03\) at 20.*exception code 4 \(DEVICE_FAIL"):
            m.state()
        with pytest.raises(ProtocolError, match="holds 9"):
            m.state()
        m.close()
    finally:
        server.close()
    assert server.errors == [] and server.script == []


def move_pdu(target, feed: float, seq: int) -> bytes:
    """The write of registers 0-17 a move sends: target and feed as float64 (most significant
    word first), command 1, sequence number ``seq``."""
    return struct.pack(">BHHB18H", 0x10, 0, 18, 36, *encode_words(target),
                       *struct.unpack(">4H", struct.pack(">d", feed)), 1, seq)


WRITE_OK = struct.pack(">BHH", 0x10, 0, 18)


@contextlib.contextmanager
def scripted_machine(script, **options) -> Iterator[ModbusMachine]:
    """A ModbusMachine connected to a :class:`ScriptedServer` of ``script``; after the block
    the machine is closed and the script must have been played whole, without a mismatch."""
    server = ScriptedServer(script)
    try:
        m = ModbusMachine("127.0.0.1", server.port, travel=TRAVEL, **options)
        m.connect()
        yield m
        m.close()
    finally:
        server.close()
    assert server.errors == [] and server.script == []


def test_scripted_move_skips_the_sequence_number_another_client_just_used() -> None:
    """Connected at last_seq 7; before our move the machine reports 8 (another master's
    command): 8 would be ignored as a repeat, so the move goes out as 9 (review 6, MB3)."""
    target = (100.0, 200.0, -300.0)
    script = [
        (READ_STATUS, status_pdu((0, 0, 0), 0, 7, 0, 1)),  # connect
        (READ_STATUS, status_pdu((0, 0, 0), 0, 8, 0, 2)),  # before the move: 8 taken
        (move_pdu(target, 50.0, 9), WRITE_OK),
        (READ_STATUS, status_pdu(target, 0, 9, 0, 3)),
    ]
    with scripted_machine(script, feed=50.0) as m:
        m.move_to(*target, timeout=5.0)


def test_scripted_command_of_another_master_during_the_move_is_refused() -> None:
    """Our move is seq 8; the machine then reports seq 12 accepted, neither ours nor the one
    before: another master commands the machine. A ProtocolError, never a resend that could
    move it twice (review 6, MB7)."""
    target = (100.0, 200.0, -300.0)
    script = [
        (READ_STATUS, status_pdu((0, 0, 0), 0, 7, 0, 1)),
        (READ_STATUS, status_pdu((0, 0, 0), 0, 7, 0, 2)),
        (move_pdu(target, 50.0, 8), WRITE_OK),
        (READ_STATUS, status_pdu((5.0, 0, 0), 1, 12, 0, 3)),
    ]
    with scripted_machine(script, feed=50.0) as m:
        with pytest.raises(ProtocolError, match=r"another client sent command seq 12 during the "
                                                r"move .* \(ours: 8\); one master at a time"):
            m.move_to(*target, timeout=5.0)


def test_scripted_not_homed_machine_is_refused_before_any_write() -> None:
    """State 4 (not homed, DESIGN.md register map): a MachineFault before the move is written
    (the script holds no write: a write would be a script error) (review 6, MB6)."""
    script = [
        (READ_STATUS, status_pdu((0, 0, 0), 0, 3, 0, 1)),
        (READ_STATUS, status_pdu((0, 0, 0), 4, 3, 0, 2)),
    ]
    with scripted_machine(script, feed=50.0) as m:
        with pytest.raises(MachineFault, match=r"the machine is not homed \(before the move\)"):
            m.move_to(1.0, 2.0, -3.0, timeout=5.0)


@pytest.mark.parametrize("kind, table, register, word, scale, expected", [
    ("int16", "input", 40, 2035, 0.01, 20.35),  # counts x scale (review 6, MB4)
    ("int16", "holding", 41, 0xFFCE, 0.1, -5.0),  # two's complement: -50 counts (MB5)
    ("uint16", "input", 40, 0xFFCE, 0.01, 654.86),  # unsigned: the same word is 65486 counts
], ids=["int16-scaled", "int16-negative", "uint16"])
def test_scripted_integer_temperature_register(kind, table, register, word, scale,
                                               expected) -> None:
    """An integer sensor register read over the wire (function 0x04 input, 0x03 holding) and
    decoded by hand: value = counts x scale, int16 as two's complement."""
    from drivers.modbus_machine import TemperatureSensor

    function = 0x04 if table == "input" else 0x03
    script = [
        (READ_STATUS, status_pdu((0, 0, 0), 0, 3, 0, 1)),
        (struct.pack(">BHH", function, register, 1), struct.pack(">BBH", function, 2, word)),
    ]
    with scripted_machine(script, temperature=TemperatureSensor(register, table, kind, scale,
                                                                0.05)) as m:
        value, u = m.read_temperature()
    assert value == pytest.approx(expected, abs=1e-9) and u == 0.05


# ---------------------------------------------------------------------- manual machine


def test_manual_machine_prompts_and_confirms() -> None:
    answers = iter(["what?", "", "q"])
    shown: list[str] = []
    m = ManualMachine(prompt=lambda _: next(answers), echo=shown.append, travel=TRAVEL)
    assert isinstance(m, Machine)
    m.connect()
    assert all(np.isnan(m.position()))
    m.move_to(600.498, 550.831, -550.738, timeout=1.0)
    assert m.position() == (600.498, 550.831, -550.738)
    assert "X 600.498" in shown[0] and "Z -550.738" in shown[0]
    assert "not understood" in shown[1]
    with pytest.raises(ManualAbort, match="aborted"):
        m.move_to(1.0, 2.0, -3.0, timeout=1.0)
    with pytest.raises(OutOfTravel):
        m.move_to(1.0, 2.0, 3.0, timeout=1.0)
    assert len(shown) == 3  # the out-of-travel target was never shown

    def eof(_: str) -> str:
        raise EOFError

    with pytest.raises(ManualAbort, match="input ended"):
        ManualMachine(prompt=eof, echo=lambda _: None).move_to(0, 0, 0)
