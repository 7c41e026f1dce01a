"""Plausibility of a tracker reading, checked before the engine journals it.

A reading is refused (:class:`~drivers.base.ImplausibleReading`, a transient fault: the stop is
measured again, and the unattended policy defers it after its retries) when

- the distance is not finite, or its magnitude exceeds the largest the layout allows:
  ``R_max = 2·D + 1000 mm``, D the distance from the station's rough position to the farthest
  corner of the machine's travel box widened by the largest reflector offset; for a station
  without a rough position ``R_max = 2·D + 10 000 mm`` with D the diagonal of that box (the
  tracker stands somewhere within about 10 m);
- one angle is given and the other is not, ``hz`` is outside [-360, 360] degrees or ``vt`` outside
  [0, 180] degrees (seed 001's zenith angle), or a station that reported angles on its earlier
  readings of this run reports none (or the other way round);
- the std is negative or infinite (NaN: a single sample, allowed), or an air value is infinite
  (NaN: no sensor, allowed);
- the air temperature is outside 0 … 50 °C, or jumps more than 1 K from the last reading of
  this run without the next one confirming it (:mod:`procedures.temperature_check`; the first
  reading of a run has only the range to go by).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence

from drivers.base import ImplausibleReading, TrackerReading
from procedures.temperature_check import AIR_JUMP_K, Plausibility

MARGIN_MM = 1000.0
"""Added to 2·D for a station with a rough position, mm."""
UNPLACED_MARGIN_MM = 10_000.0
"""Added to 2·D for a station without one, mm."""
HZ_RANGE = (-360.0, 360.0)
VT_RANGE = (0.0, 180.0)


class ReadingCheck:
    """Callable ``check(reading, measure args, station)`` for :class:`~procedures.engine.
    RunEngine`; raises :class:`~drivers.base.ImplausibleReading`.

    Parameters
    ----------
    travel : mapping of "x", "y", "z" to (lower, upper)
        The machine's travel, mm.
    offsets : sequence of (tx, ty, tz)
        The plan's reflector offsets, mm.
    stations : mapping of station id to rough position (or None)
        mm, machine frame.
    """

    def __init__(self, travel: Mapping[str, Sequence[float]],
                 offsets: Sequence[Sequence[float]],
                 stations: Mapping[str, Sequence[float] | None]) -> None:
        reach = max((math.hypot(*t) for t in offsets), default=0.0)
        lo = [float(travel[a][0]) - reach for a in "xyz"]
        hi = [float(travel[a][1]) + reach for a in "xyz"]
        self.corners = list(itertools.product(*zip(lo, hi, strict=True)))
        self.unplaced = 2.0 * math.dist(lo, hi) + UNPLACED_MARGIN_MM
        self.limits = {sid: self._limit(pos) for sid, pos in stations.items()}
        self._angles: dict[str | None, bool] = {}
        self.air = Plausibility("air temperature", AIR_JUMP_K, "readings")

    def _limit(self, position: Sequence[float] | None) -> float:
        if position is None:
            return self.unplaced
        far = max(math.dist(position, c) for c in self.corners)
        return 2.0 * far + MARGIN_MM

    def limit(self, station: str | None) -> float:
        """R_max of ``station``, mm."""
        return self.limits.get(station) or self.unplaced

    def __call__(self, reading: TrackerReading, args: dict, station: str | None) -> None:
        where = f"reading of stop {args.get('key', '?')}"
        d = reading.distance
        r_max = self.limit(station)
        if not (isinstance(d, float | int) and math.isfinite(d)):
            raise ImplausibleReading(f"{where}: distance {d} is not finite; refused")
        if abs(d) > r_max:
            raise ImplausibleReading(f"{where}: distance {d:.6g} mm is beyond the "
                                     f"{r_max:.0f} mm this layout allows; refused")
        hz, vt = reading.hz, reading.vt
        has = [not math.isnan(v) for v in (hz, vt)]
        if has[0] != has[1]:
            raise ImplausibleReading(f"{where}: hz = {hz}, vt = {vt}: one angle without the "
                                     "other; refused")
        if has[0]:
            for name, value, (a, b) in (("hz", hz, HZ_RANGE), ("vt", vt, VT_RANGE)):
                if not (a <= value <= b):
                    raise ImplausibleReading(f"{where}: {name} = {value} degrees is outside "
                                             f"[{a:g}, {b:g}]; refused")
        before = self._angles.get(station)
        if before is not None and before != has[0]:
            said = "angles" if before else "no angles"
            raise ImplausibleReading(f"{where}: station {station} reported {said} so far, this "
                                     f"reading {'has' if has[0] else 'has none'}; refused")
        std = reading.std
        if not math.isnan(std) and not (math.isfinite(std) and std >= 0):
            raise ImplausibleReading(f"{where}: std {std} is not a non-negative number; refused")
        for name in ("temperature", "pressure", "humidity"):
            if math.isinf(getattr(reading, name)):
                raise ImplausibleReading(f"{where}: {name} {getattr(reading, name)}; refused")
        air = reading.temperature
        if not math.isnan(air):  # NaN: no air sensor
            why = self.air.refusal(air, f"stop {args.get('key', '?')}")
            if why:
                raise ImplausibleReading(why)
        self._angles[station] = has[0]


def plan_check(plan) -> ReadingCheck:
    """The :class:`ReadingCheck` of a :class:`~procedures.plan.Plan`."""
    return ReadingCheck(plan.machine.driver_travel(), [o.t for o in plan.offsets],
                        {s.id: s.position for s in plan.stations})
