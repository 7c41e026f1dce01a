"""The unattended policy (app/cli/run.py ``UnattendedPolicy``) fault by fault, against its
documented rules: a lost connection is retried CONNECTION_RETRIES times with no reading in
between, then the run aborts; readings in between start the count again (review 6, RP2); a
transient fault is retried UNATTENDED_RETRIES times per stop, then deferred; DEFER_LIMIT
deferrals in a row abort."""

from __future__ import annotations

from app.cli.run import CONNECTION_RETRIES, DEFER_LIMIT, UNATTENDED_RETRIES, UnattendedPolicy
from drivers.base import ConnectionLost, DeviceTimeout
from procedures.engine import Choice, Fault
from procedures.messages import Msg

MEASURE = Msg("measure", {"key": "S1/P1"})


def fault(error, readings: int, key: str | None = "S1/P1", streak: int = 0) -> Fault:
    return Fault(MEASURE, error, key, streak, readings)


def test_a_lost_connection_is_retried_then_aborts_with_no_reading_in_between() -> None:
    policy = UnattendedPolicy()
    choices = [policy(fault(ConnectionLost("gone"), 7)) for _ in range(CONNECTION_RETRIES + 1)]
    assert choices == [Choice.RETRY] * CONNECTION_RETRIES + [Choice.ABORT]
    assert policy.note == f"the connection could not be re-made ({CONNECTION_RETRIES + 1} " \
                          "attempts)"


def test_readings_in_between_start_the_connection_count_again() -> None:
    """A connection lost now and then over a long run (readings 7, 50, 93, ...) is retried
    every time: only losses with no reading in between count toward the abort."""
    policy = UnattendedPolicy()
    for readings in range(7, 7 + 43 * 10, 43):
        assert policy(fault(ConnectionLost("gone"), readings)) is Choice.RETRY
    assert policy.note == ""


def test_a_transient_fault_is_retried_per_stop_then_deferred() -> None:
    policy = UnattendedPolicy()
    choices = [policy(fault(DeviceTimeout("silent"), 3)) for _ in range(UNATTENDED_RETRIES + 1)]
    assert choices == [Choice.RETRY] * UNATTENDED_RETRIES + [Choice.DEFER]
    # another stop has its own count
    assert policy(fault(DeviceTimeout("silent"), 3, key="S1/P2")) is Choice.RETRY


def test_deferrals_in_a_row_abort_at_the_limit() -> None:
    policy = UnattendedPolicy()
    policy.counts["S1/P1"] = UNATTENDED_RETRIES  # its retries used up
    assert policy(fault(DeviceTimeout("silent"), 3, streak=DEFER_LIMIT - 2)) is Choice.DEFER
    policy.counts["S1/P1"] = UNATTENDED_RETRIES
    assert policy(fault(DeviceTimeout("silent"), 3, streak=DEFER_LIMIT - 1)) is Choice.ABORT
    assert policy.note == f"{DEFER_LIMIT} stops in a row could not be measured"
