"""The machine temperature's documented limits, by hand (fast, no run).

- procedures/temperature.py: a typed machine temperature is plausible in 0 … 50 °C (PLAUSIBLE_C);
- app/temperature_doubt.py: |T_machine − T_air| > 3 K is doubtful (AIR_LIMIT_K, its docstring);
- app/machine_state.py: the session's ``machine_temperature_u_c`` is the LARGEST u a reading's
  source stated (its docstring), so the budget is never given a smaller u than a reading had.
"""

from __future__ import annotations

import pytest

from app.machine_state import temperature_metadata
from app.temperature_doubt import doubts
from procedures.temperature import parse_temperature


@pytest.mark.parametrize(("typed", "value"), [("0", 0.0), ("20,3", 20.3), ("50", 50.0),
                                              ("49.99 °C", 49.99)])  # fmt: skip
def test_a_machine_temperature_from_0_to_50_c_is_taken(typed: str, value: float) -> None:
    assert parse_temperature(typed) == (value, "")


@pytest.mark.parametrize("typed", ["50.01", "55", "59.9", "60", "68", "-0.1", "293.15"])
def test_a_machine_temperature_outside_0_to_50_c_is_asked_again(typed: str) -> None:
    value, why = parse_temperature(typed)
    assert value is None
    assert why == (f"{typed} °C is not a plausible machine temperature (0 … 50 °C; a reading "
                   "in K or °F?)")


@pytest.mark.parametrize(("machine", "doubtful"), [(22.95, False), (23.0, False), (23.05, True),
                                                   (23.2, True), (17.05, False),
                                                   (16.95, True)])  # fmt: skip
def test_the_air_limit_is_3_k_on_both_sides(machine: float, doubtful: bool) -> None:
    found = doubts(machine, "the sensor", 20.0)
    assert len(found) == int(doubtful), found
    if doubtful:
        assert "beyond 3 K" in found[0].warning
        assert f"lies {abs(machine - 20.0):.1f} K from the mean air temperature 20.00" in \
            found[0].warning


def _event(t: float, u: float | None) -> dict:
    return {"type": "event", "kind": "machine_temperature", "temperature_c": t, "u_c": u,
            "source": "sensor T1"}


def test_the_sessions_machine_temperature_u_is_the_largest_a_reading_stated() -> None:
    meta = temperature_metadata([_event(20.1, 0.05), _event(20.4, 0.2), _event(20.3, 0.1)])
    assert meta["machine_temperature_u_c"] == 0.2
    assert meta["machine_temperature_mean_c"] == pytest.approx(60.8 / 3)
    assert meta["machine_temperature_span_k"] == pytest.approx(0.3)
    assert meta["machine_temperature_readings"] == 3
    # one typed value (no u of its own): no u is stated for the run
    assert temperature_metadata([_event(20.1, 0.05), _event(20.2, None)])[
        "machine_temperature_u_c"] == ""
