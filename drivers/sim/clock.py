"""The simulated world's clock: simulated seconds that may run faster than the host's.

Everything physical in the simulators (the machine's feed, a slow move, where a fault happens on
the path) advances by *simulated* time; :class:`SimClock` maps the host's monotonic clock to it::

    t_sim = scale · (t_host − t_host_at_start)

so with ``scale = 1000`` a 2 s move at 200 mm/s takes 2 ms of host time and still covers
exactly 400 mm of path in 2 s of simulated time. Link-level timing (the Modbus heartbeat, request
timeouts, reconnect back-off) stays in host time: it is about the network, not the machine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class SimClock:
    """Simulated seconds, ``scale`` times faster than ``source`` (host seconds).

    Parameters
    ----------
    scale : float
        Simulated seconds per host second (1: real time; 1000: a 15 min run in about 1 s). Must be
        finite and positive.
    source : callable
        Host clock, s (default :func:`time.monotonic`); tests pass a hand-advanced one.
    sleeper : callable
        Host sleep, s (default :func:`time.sleep`).
    """

    def __init__(
        self,
        scale: float = 1.0,
        *,
        source: Callable[[], float] = time.monotonic,
        sleeper: Callable[[float], None] = time.sleep,
    ) -> None:
        self._source = source
        self._sleeper = sleeper
        # (scale, t_sim at t_host0, t_host0): one attribute, so that a reader in another thread
        # sees one rate or the other, never half of a change (set_scale)
        self._rate = (check_scale(scale), 0.0, source())

    @property
    def scale(self) -> float:
        """Simulated seconds per host second, now."""
        return self._rate[0]

    def now(self) -> float:
        """Simulated seconds since the clock was made."""
        scale, sim0, host0 = self._rate
        return sim0 + scale * (self._source() - host0)

    def set_scale(self, scale: float) -> None:
        """Run at ``scale`` from now on: simulated time goes on from where it is, at the new rate
        (a clock that never jumps; e.g. a test that needs real time up to one moment, then the
        rest fast). ValueError as for the constructor."""
        scale = check_scale(scale)
        host = self._source()
        old, sim0, host0 = self._rate
        self._rate = (scale, sim0 + old * (host - host0), host)

    def host_seconds(self, seconds: float) -> float:
        """How long ``seconds`` of simulated time last on the host, s."""
        return float(seconds) / self.scale

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of simulated time (e.g. a plan's settle time)."""
        if seconds > 0:
            self._sleeper(self.host_seconds(seconds))


def check_scale(scale: object) -> float:
    """``scale`` as a float, or ValueError naming it (a finite number > 0)."""
    if isinstance(scale, bool):
        raise ValueError(f"time scale must be a number > 0, not {scale!r}")
    try:
        value = float(scale)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"time scale must be a number > 0, not {scale!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"time scale must be a finite number > 0, not {scale!r}")
    return value
