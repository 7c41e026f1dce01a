"""Plausibility of the temperatures a run reads: the air at each reading, the machine's scales
at the start and at each station change (review 3: run-side temperature plausibility).

Two rules, for either temperature (°C):

- **range**: outside :data:`~procedures.temperature.PLAUSIBLE_C` (0 … 50 °C) is refused — a unit
  slip (293 K, 68 °F for 20 °C), a wrongly decoded register, a typo; a shop floor or a
  measuring room is never outside it while a machine is calibrated;
- **jump**: a value more than the limit away from the last accepted one of this run is refused
  — :data:`AIR_JUMP_K` = 1 K between two readings (consecutive stops, seconds to minutes apart;
  1 K of air is 0.93 ppm of the refractive index (Edlén), so a 1 K spike is a 1 ppm error of
  that one distance, more than the tracker's 0.15 ppm), :data:`MACHINE_JUMP_K` = 2 K between
  two records of the scales (stations, tens of minutes apart; the scales' thermal mass drifts
  a few tenths of a kelvin an hour). A real change is not refused for ever: when
  :data:`CONFIRMING` = 3 readings in a row agree on the new level (each within the limit of the
  first refused one) the third is accepted and becomes the reference; a spike is not confirmed
  (the reading after it is near the old level). The first value of a run has no reference:
  only the range holds it.

The limits are not noise limits (the sensors' noise is 0.01 K, the simulator's air walk moves
0.014 K per reading): they catch gross faults, not drift. A refused value is a
:class:`~drivers.base.ImplausibleReading` where a stop can be measured again (the engine pauses
an attended run; the unattended policy retries, then defers the stop), procedures/engine.py.

Pure: values in, a refusal's one-line reason out.
"""

from __future__ import annotations

import math

from procedures.temperature import PLAUSIBLE_C

AIR_JUMP_K = 1.0
"""Largest change of the air temperature between two readings of a run, K."""
MACHINE_JUMP_K = 2.0
"""Largest change of the machine (scale) temperature between two records of a run, K."""
CONFIRMING = 3
"""Readings in a row, each within the jump limit of the first refused one, that make a jump
a real change (accepted at the third): one spike, or two in a row, is refused."""


class Plausibility:
    """One temperature's range and jump rule over a run (module docstring).

    Parameters
    ----------
    what : str
        The temperature in words ("air temperature", "machine temperature").
    jump_k : float
        The jump limit, K.
    between : str
        What the jump is between, in words ("readings", "records").
    """

    def __init__(self, what: str, jump_k: float, between: str) -> None:
        self.what, self.jump_k, self.between = what, float(jump_k), between
        self.last: float | None = None
        self.pending: float | None = None  # the first refused value of a jump
        self.seen = 0  # readings in a row within jump_k of it

    def refusal(self, value: float, where: str) -> str:
        """Check ``value`` (°C) read at ``where``; "" when accepted (it becomes the last
        accepted value), else the one-line reason it is refused."""
        lo, hi = PLAUSIBLE_C
        if not (isinstance(value, float | int) and math.isfinite(value) and lo <= value <= hi):
            shown = f"{value:.2f}" if isinstance(value, float | int) else repr(value)
            return (f"{self.what} {shown} °C at {where} is outside {lo:g} … {hi:g} °C (a reading "
                    "in K or °F, a wrongly decoded sensor?); refused")
        value = float(value)
        if self.last is not None and abs(value - self.last) > self.jump_k:
            if self.pending is not None and abs(value - self.pending) <= self.jump_k:
                self.seen += 1
            else:
                self.pending, self.seen = value, 1
            if self.seen < CONFIRMING:
                return (f"{self.what} {value:.2f} °C at {where} jumped {value - self.last:+.2f} K "
                        f"from {self.last:.2f} °C (more than {self.jump_k:g} K between "
                        f"{self.between}); refused ({self.seen} of the {CONFIRMING} readings in a "
                        "row that confirm a real change)")
        self.last, self.pending, self.seen = value, None, 0
        return ""


__all__ = ["AIR_JUMP_K", "CONFIRMING", "MACHINE_JUMP_K", "Plausibility"]
