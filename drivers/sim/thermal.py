"""The simulated machine's scale temperature, and what its scales do with it.

The simulated machine (:class:`~drivers.sim.machine_model.MachineSim`) stands in a controlled
room at 20.0 °C and warms slowly from its drives' heat while it moves (a bridge CMM's scales
take hours to settle: a first-order lag)::

    T(m) = start_c + warm_k · (1 − exp(−m / tau_s))                                  (1)

with m the simulated seconds the machine has spent moving so far (deterministic for a plan:
the run's host timing does not enter). By default 20.0 °C rising by at most 0.1 K with a 2 h
time constant: over a 40 min demo run about 0.03 K, a realistic drift for a soaked machine
in a ±0.2 K room. Its temperature sensor (the one ``SIM:TEMP?`` and the Modbus registers
36–39 read: docs/simulator.md) adds white noise of ``sensor_sd_k`` per reading and states the
standard uncertainty ``sensor_u_k`` (≥ the noise: the simulated sensor has no bias).

The scales expand with the temperature they actually have (not the reading): an axis position
q is reached at (1 + k) q from the scales' zero at the machine origin, with
k = α (T − 20 °C) (app/errormap/thermal.py eq. 1, ISO 1: the graduation is true at 20 °C), so
the reflector sits k·q further out. With ``expansion_ppm_per_k`` = 0 (the default of
:class:`~drivers.sim.world.World`) nothing moves and every earlier truth holds exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

REFERENCE_C = 20.0
"""ISO 1: the temperature at which the simulated scales are true, °C."""


@dataclass(frozen=True)
class ScaleTemperature:
    """Eq. (1) and the sensor that reads it.

    Attributes
    ----------
    start_c : float
        The scales' temperature before the machine has moved, °C.
    warm_k : float
        Warming the drives' heat would bring after a long run, K.
    tau_s : float
        Its time constant, simulated seconds of motion.
    sensor_sd_k : float
        White noise of one sensor reading, K (1σ).
    sensor_u_k : float
        The standard uncertainty the sensor states for one reading, K.
    expansion_ppm_per_k : float
        The scales' linear expansion coefficient α, 1e-6/K (0: they do not expand).
    """

    start_c: float = REFERENCE_C
    warm_k: float = 0.1
    tau_s: float = 7200.0
    sensor_sd_k: float = 0.01
    sensor_u_k: float = 0.02
    expansion_ppm_per_k: float = 0.0

    def __post_init__(self) -> None:
        for name in ("start_c", "warm_k", "tau_s", "sensor_sd_k", "sensor_u_k",
                     "expansion_ppm_per_k"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")
        if self.tau_s <= 0 or self.sensor_sd_k < 0 or self.sensor_u_k < self.sensor_sd_k:
            raise ValueError("tau_s must be > 0 and 0 <= sensor_sd_k <= sensor_u_k")

    def true_c(self, moving_s: float) -> float:
        """The scales' temperature after ``moving_s`` simulated seconds of motion, °C (eq. 1)."""
        return self.start_c + self.warm_k * -math.expm1(-max(moving_s, 0.0) / self.tau_s)

    def mean_c(self, moving_s: float) -> float:
        """The mean of eq. (1) over the motion time 0 … ``moving_s``, °C (its integral / m)."""
        m = max(moving_s, 0.0)
        if m == 0.0:
            return self.start_c
        return self.start_c + self.warm_k * (1.0 + self.tau_s / m * math.expm1(-m / self.tau_s))

    def k(self, moving_s: float) -> float:
        """The scales' relative expansion α (T − 20 °C), dimensionless."""
        return self.expansion_ppm_per_k * 1e-6 * (self.true_c(moving_s) - REFERENCE_C)

    def k_mean(self, moving_s: float) -> float:
        """α (T̄ − 20 °C) with T̄ the mean of eq. (1) over the motion 0 … ``moving_s``."""
        return self.expansion_ppm_per_k * 1e-6 * (self.mean_c(moving_s) - REFERENCE_C)

    def read(self, moving_s: float, rng: np.random.Generator) -> float:
        """One sensor reading, °C: the true temperature plus the sensor's noise."""
        return self.true_c(moving_s) + self.sensor_sd_k * float(rng.standard_normal())


__all__ = ["REFERENCE_C", "ScaleTemperature"]
