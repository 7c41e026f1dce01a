"""Is the machine temperature a run recorded believable? (review 3, findings 2 and 4)

The map corrects the scales' expansion with the mean machine temperature the run recorded
(app/cli/map_budget.py). A sensor decoded wrongly — a float64 register's high word read as
float32 (20.0 °C → 2.81 °C), an int16 with a wrong scale, a word-order slip, °F read as °C —
passes the run's plausibility range and "corrects" hundreds of ppm. Two other thermometers of
the same session say whether the value can be right:

- the air temperature the tracker recorded with every reading (the readings' ``temperature``
  column): |T_machine − T_air| > :data:`AIR_LIMIT_K` is doubtful;
- the plan's ``[conditions] machine_temperature_c`` ± u, when it states one:
  |T_machine − T_plan| > :data:`PLAN_LIMIT_Z` · √(u_machine² + u_plan²) on any axis is
  doubtful.

A doubtful temperature is not dropped: the map is still corrected with the value as recorded
(the user's record, stated with both values in the warning), and no check of a length is
proven from it (reports/decision.py ``u_gaps``).

With a single reading the drift over the run is not observed (finding 4): its term in u(T)
(span/√12) is 0 by construction, not by measurement; the map says so.

Pure: numbers in, words out (no I/O).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AIR_LIMIT_K = 3.0
"""Largest believable |mean machine temperature − mean air temperature at the tracker|, K.

Not a statistical limit: the sensors' own u (0.02–0.3 K) is negligible beside it (for two
readings of u ≤ 0.3 K each, 3 K is 7 σ of their difference: a false alarm from noise has a
probability below 1e-11). What lies between the two is physics: a machine soaked in the room it
is calibrated in (the premise of one temperature for its scales) stands within about 1 K of
its air, a drive-warmed axis or a sensor in a warmer zone of the hall 2 K. The decoding slips
above miss by far more (17 K, 18 K, 48 K). A false alarm therefore needs a machine really 3 K
away from its air — and then one mean temperature for every scale is itself doubtful (the
machine is not in equilibrium with its room: gradients the correction does not model), so the
warning is due then too."""

PLAN_LIMIT_Z = 3.29
"""|T_machine − T_plan| / √(u_machine² + u_plan²) beyond which the two disagree: the
two-sided normal limit with a false-alarm rate of 2 Φ(−3.29) = 0.1 % when both u are honest and
the machine was at the temperature the plan stated (tests/test_temperature_doubt.py measures
the rate over simulated pairs)."""


@dataclass(frozen=True)
class Doubt:
    """One disagreement of the recorded machine temperature with another thermometer.

    Attributes
    ----------
    warning : str
        The map's one-line warning (both values, where they came from, what the map does).
    gap : str
        The words of the length checks' U gap (reports/decision.py ``u_gaps``).
    """

    warning: str
    gap: str


def air_mean_c(frame) -> float | None:
    """The mean air temperature at the tracker over the readings (their ``temperature``
    column, °C), or None when the table has none (an imported table without air data)."""
    if frame is None or "temperature" not in frame:
        return None
    t = np.asarray(frame["temperature"], dtype=float)
    t = t[np.isfinite(t)]
    return float(t.mean()) if len(t) else None


def plan_z(machine_c: float, machine_u_k: float | None, plan_c, plan_u_k) -> np.ndarray:
    """(T_machine − T_plan) / √(u_machine² + u_plan²) per axis (numpy broadcasting; a missing
    u_machine counts 0); the z :data:`PLAN_LIMIT_Z` is held against."""
    u = np.hypot(0.0 if machine_u_k is None else machine_u_k, np.asarray(plan_u_k, float))
    return (np.asarray(machine_c, float) - np.asarray(plan_c, float)) / u


def doubts(mean_c: float, where: str, air_c: float | None, u_k: float | None = None,
           plan=None, action: str = "") -> list[Doubt]:
    """The disagreements of the recorded mean machine temperature ``mean_c`` (°C; u ``u_k``,
    K, None: not known) with the air ``air_c`` (°C, None: not recorded) and the plan's
    ``[conditions]`` ``plan`` (a PerAxis, or None).

    ``where``: the recorded temperature's source in words; ``action``: what the map does with
    it, appended to each warning."""
    out = []
    tail = (f": {action}" if action else "") + "; no length check is proven from it"
    if air_c is not None and abs(mean_c - air_c) > AIR_LIMIT_K:
        out.append(Doubt(
            f"machine temperature doubtful: the sensor's mean {mean_c:.2f} °C ({where}) lies "
            f"{abs(mean_c - air_c):.1f} K from the mean air temperature {air_c:.2f} °C the "
            f"tracker recorded with the readings (their temperature column), beyond "
            f"{AIR_LIMIT_K:g} K" + tail,
            f"machine temperature doubtful: sensor {mean_c:.2f} °C, air {air_c:.2f} °C"))
    if plan is not None:
        z = plan_z(mean_c, u_k, plan.value, plan.u)
        i = int(np.argmax(np.abs(z)))
        if abs(z[i]) > PLAN_LIMIT_Z:
            axis = "" if len(set(plan.value)) == 1 else f" for {'XYZ'[i]}"
            out.append(Doubt(
                f"machine temperature doubtful: the sensor's mean {mean_c:.2f} °C ({where}) "
                f"lies {abs(z[i]):.1f} combined u from the {plan.value[i]:.2f} ± "
                f"{plan.u[i]:.2f} °C the plan's [conditions] state{axis}, beyond "
                f"{PLAN_LIMIT_Z:g} u (a 0.1 % false-alarm rate)" + tail,
                f"machine temperature doubtful: sensor {mean_c:.2f} °C, plan "
                f"{plan.value[i]:.2f} °C{axis}"))
    return out


def single_reading(readings: int) -> str | None:
    """The map's warning when the run recorded one machine temperature (finding 4), or None."""
    if readings != 1:
        return None
    return ("one machine temperature reading: the drift over the run is not observed (u(T) "
            "holds the sensor's u only, no drift term)")


__all__ = ["AIR_LIMIT_K", "PLAN_LIMIT_Z", "Doubt", "air_mean_c", "doubts", "plan_z",
           "single_reading"]
