"""The simulated clock (drivers/sim/clock.py): simulated time may run faster than the host's, the
machine's physics does not change with it.

Truth: a move of straight length L at feed f takes L / f of *simulated* time and the machine is at
``start + f·t·(target − start)/L`` after t simulated seconds, whatever the time scale. The server
tests drive the clock by hand (a fake host clock), so they are exact and never depend on how busy
the host is; no test asserts a wall-clock time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient

from drivers.base import MachineState
from drivers.modbus_machine import MIN_POLL, ModbusMachine, decode_f64, encode_f64
from drivers.sim.clock import SimClock, check_scale
from drivers.sim.machine_model import DEFAULT_TRAVEL, MachineSim
from drivers.sim.modbus_sim import ModbusMachineServer
from drivers.sim.world import World


class HostClock:
    """A host clock advanced by hand, s."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_clock_scales_host_time_and_sleeps() -> None:
    host, slept = HostClock(), []
    clock = SimClock(250.0, source=host, sleeper=slept.append)
    assert clock.now() == 0.0
    host.t += 0.5
    assert clock.now() == pytest.approx(125.0, rel=1e-12)
    clock.sleep(2.0)  # a plan's 2 s settle: 8 ms of host time
    clock.sleep(0.0)
    assert slept == [pytest.approx(0.008, rel=1e-12)]
    assert clock.host_seconds(50.0) == pytest.approx(0.2, rel=1e-12)


def test_a_new_scale_goes_on_from_the_present_without_a_jump() -> None:
    """``set_scale``: simulated time before the change is the old rate's, after it the new
    rate's, and ``now`` is continuous at the change; a bad scale is refused and changes
    nothing."""
    host, slept = HostClock(), []
    clock = SimClock(1.0, source=host, sleeper=slept.append)
    host.t += 3.0
    clock.set_scale(100.0)
    assert clock.now() == pytest.approx(3.0, rel=1e-12) and clock.scale == 100.0
    host.t += 0.5
    assert clock.now() == pytest.approx(53.0, rel=1e-12)  # 3 s, then 0.5 s at 100
    clock.sleep(10.0)
    assert slept == [pytest.approx(0.1, rel=1e-12)]
    clock.set_scale(2.0)
    host.t += 1.0
    assert clock.now() == pytest.approx(55.0, rel=1e-12)
    with pytest.raises(ValueError, match="time scale"):
        clock.set_scale(0.0)
    assert clock.scale == 2.0 and clock.now() == pytest.approx(55.0, rel=1e-12)


@pytest.mark.parametrize("bad", [0, -1.0, math.nan, math.inf, True, "fast", None])
def test_clock_refuses_a_scale_that_is_not_a_positive_number(bad) -> None:
    with pytest.raises(ValueError, match="time scale"):
        check_scale(bad)
    with pytest.raises(ValueError, match="time scale"):
        World(time_scale=bad)


def status(client: ModbusTcpClient) -> tuple[MachineState, np.ndarray]:
    regs = client.read_holding_registers(20, count=16, device_id=1).registers
    return MachineState(regs[12]), np.array(decode_f64(regs[:12]))


def test_server_moves_the_machine_at_its_feed_in_simulated_time() -> None:
    """Position after t simulated seconds = start + f·t along the path (exact), pause freezes it,
    and the move ends after L / f simulated seconds, here at 50× real time."""
    host = HostClock()
    sim = MachineSim(max_feed=500.0)
    server = ModbusMachineServer(sim, clock=SimClock(50.0, source=host))
    with server, ModbusTcpClient(server.address[0], port=server.address[1]) as c:
        target, feed = np.array([300.0, 0.0, -400.0]), 400.0  # L = 500 mm: 1.25 s
        reply = c.write_registers(0, [*encode_f64([*target, feed]), 1, 5], device_id=1)
        assert not reply.isError()
        direction = target / 500.0
        state, at = status(c)
        assert state == MachineState.MOVING and np.allclose(at, 0.0)  # no time has passed
        host.t += 0.01  # 0.5 s simulated: 200 mm
        state, at = status(c)
        assert state == MachineState.MOVING
        np.testing.assert_allclose(at, 200.0 * direction, atol=1e-9)
        server.pause()  # a hung controller: simulated time passes, the machine does not move
        host.t += 0.01
        np.testing.assert_allclose(status(c)[1], 200.0 * direction, atol=1e-9)
        server.resume()
        np.testing.assert_allclose(status(c)[1], 200.0 * direction, atol=1e-9)  # no jump
        host.t += 0.005  # 0.25 s: 100 mm more
        np.testing.assert_allclose(status(c)[1], 300.0 * direction, atol=1e-9)
        host.t += 1.0
        state, at = status(c)
        assert state == MachineState.IN_POSITION and np.array_equal(at, target)
        assert sim.moving_s == pytest.approx(500.0 / feed, rel=1e-12)


@pytest.mark.parametrize("scale", [20.0, 2000.0])
def test_move_to_takes_path_over_feed_of_simulated_time_at_any_scale(scale: float) -> None:
    feed = 400.0
    targets = [(300.0, 0.0, -400.0), (300.0, 600.0, -400.0), (0.0, 0.0, 0.0)]  # 500, 600, 781 mm
    with World(seed=5, time_scale=scale) as world:
        m = ModbusMachine(*world.addresses.machine, travel=world.travel, feed=feed)
        with m:
            start = world.clock.now()
            for t in targets:
                m.move_to(*t, timeout=10.0)
                assert m.position() == t
            elapsed = world.clock.now() - start
    path = sum(math.dist(a, b) for a, b in zip([(0.0, 0.0, 0.0), *targets], targets,
                                                  strict=False))
    assert world.machine.moving_s == pytest.approx(path / feed, rel=1e-9)
    assert elapsed >= path / feed  # cannot arrive faster than the feed allows


def test_poll_delay_doubles_from_the_minimum_and_never_waits_past_the_arrival() -> None:
    m = ModbusMachine("127.0.0.1", 1, travel=DEFAULT_TRAVEL, feed=100.0, poll_interval=0.02)
    far, target = (0.0, 0.0, 0.0), (100.0, 0.0, 0.0)  # 1 s to go
    assert [m.poll_delay(k, far, target) for k in range(6)] == pytest.approx(
        [0.001, 0.002, 0.004, 0.008, 0.016, 0.02])
    assert m.poll_delay(10_000, far, target) == 0.02  # capped at poll_interval, no overflow
    assert m.poll_delay(8, (99.5, 0.0, 0.0), target) == pytest.approx(0.005)  # 5 ms to go
    assert m.poll_delay(8, target, target) == MIN_POLL  # arrived or stopped: the floor
    # a simulator at N = 100: the 1 s to go at the feed is 10 ms of host time
    fast = ModbusMachine("127.0.0.1", 1, travel=DEFAULT_TRAVEL, feed=100.0, poll_interval=0.02,
                         time_scale=100.0)
    assert [fast.poll_delay(k, far, target) for k in range(6)] == pytest.approx(
        [0.001, 0.002, 0.004, 0.008, 0.01, 0.01])
    assert fast.poll_delay(3, (99.5, 0.0, 0.0), target) == MIN_POLL  # 50 µs to go: the floor
    assert fast.poll_delay(3, (80.0, 0.0, 0.0), target) == pytest.approx(0.002)  # 2 ms to go
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="time_scale"):
            ModbusMachine("127.0.0.1", 1, travel=DEFAULT_TRAVEL, time_scale=bad)
