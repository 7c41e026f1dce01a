"""The machine's (scales') temperature during a run: read, checked and journaled.

``volmap run`` records the temperature of the machine's scales at the start, at every station
change and at the end (review 2, finding 2), from the first source there is:

1. the machine's own sensor, a Modbus register the machine file names
   (``[controller.temperature]``, :meth:`drivers.modbus_machine.ModbusMachine.read_temperature`);
2. the simulator (``SIM:TEMP?``: the simulated world's scale temperature sensor);
3. the technician, asked at the terminal in an attended run (a thermometer on the scales);

an unattended run with none records nothing and says so. A value out of range or jumping
from the last one (procedures/temperature_check.py) is not recorded: it holds the next stop
until a plausible one is read (:meth:`TemperatureLog.hold_stop`, a fault of that stop). Every
value is a journal event
(docs/session-format.md)::

    {"type": "event", "kind": "machine_temperature", "when": "start" | "station S2" |
     "resume" | "end", "temperature_c": 20.03, "u_c": 0.02 | null, "source": "...",
     "time": <unix s>, "message": "..."}

``u_c`` is the standard uncertainty of the one reading as its source states it (the sensor's
``u_c``, the simulator's); a typed value has none of its own (the plan's ``[conditions]
thermometer_u_c`` states the thermometer's). The session's metadata holds start, end, mean and
span (app/journal.py :func:`~app.journal.machine_temperature_summary`), and ``volmap map``
takes the mean as the scales' temperature with the span as a rectangular drift term
(app/cli/map_budget.py).
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable

from drivers.base import DriverError, ImplausibleReading
from drivers.manual_tracker import OperatorAbort

PLAUSIBLE_C = (0.0, 50.0)
"""A machine temperature outside this, °C, is refused (a unit slip: K, °F; a typo): a shop
floor or a measuring room is never outside it while a machine is calibrated."""

EVENT = "machine_temperature"
"""The journal event's ``kind``."""


def at(when: str) -> str:
    """``the start``, ``station S2``, ``the end``: ``when`` in a sentence."""
    return when if when.startswith("station") else f"the {when}"


_TYPED = re.compile(r"[+-]?(?:[0-9]+(?:[.,][0-9]*)?|[.,][0-9]+)")
"""A typed temperature: ASCII digits with one ``.`` or ``,`` (review 3, finding 18)."""


def parse_temperature(text: str) -> tuple[float | None, str]:
    """A typed machine temperature: (°C, "") when good, else (None, why) for the re-ask.

    Accepts a decimal number of ASCII digits with ``.`` or ``,`` (:data:`_TYPED`: not
    ``2_0``, ``2e1``, ``inf``) and an optional ``°C``/``C`` unit.
    """
    raw = text.strip()
    body = raw.removesuffix("°C").removesuffix("C").removesuffix("c").strip()
    if not _TYPED.fullmatch(body):  # float() takes 2_0, 2e1, inf, full-width digits: not here
        return None, f"{raw!r} is not a temperature: type it in °C, e.g. 20.3"
    value = float(body.replace(",", "."))
    lo, hi = PLAUSIBLE_C
    if not math.isfinite(value) or not lo <= value <= hi:
        return None, (f"{raw} °C is not a plausible machine temperature ({lo:g} … {hi:g} °C; "
                      "a reading in K or °F?)")
    return value, ""


def prompt_source(ask: Callable[[str], str], echo: Callable[[str], None]
                  ) -> Callable[[str], tuple[float, float | None] | None]:
    """The technician as the source: ``read(when)`` asks until a plausible number is typed
    (None for ``n``: not measured; :class:`~drivers.manual_tracker.OperatorAbort` for ``q``,
    which the engine takes as the technician's abort)."""

    def read(when: str) -> tuple[float, float | None] | None:
        while True:
            answer = ask(f"machine (scale) temperature at {at(when)}, °C "
                         "(n = not measured, q = abort):").strip()
            if answer.lower() == "q":
                raise OperatorAbort("the technician aborted at the temperature prompt")
            if answer.lower() == "n":
                return None
            if not answer:
                echo("type the scales' temperature in °C (n = not measured, q = abort)")
                continue
            value, why = parse_temperature(answer)
            if value is not None:
                return value, None
            echo(why)

    return read


def simulator_source(query: Callable[[str], str]
                     ) -> Callable[[str], tuple[float, float | None] | None]:
    """The simulated world's sensor: ``SIM:TEMP?`` -> ``TEMP t u`` (docs/tracker-protocol.md)."""

    def read(when: str) -> tuple[float, float | None]:
        head, t, u = query("SIM:TEMP?").split()
        if head != "TEMP":
            raise ValueError(f"SIM:TEMP? answered {head}")
        return float(t), float(u)

    return read


def simulator_answers(query: Callable[[str], str] | None) -> bool:
    """True if the tracker is a simulator whose world has a machine temperature."""
    if query is None:
        return False
    try:
        simulator_source(query)("start")
    except (DriverError, ValueError):
        return False
    return True


class TemperatureLog:
    """Read the machine temperature from one source and journal each value.

    Parameters
    ----------
    read : callable or None
        ``read(when)`` -> (°C, u K or None), or None when not measured; None: no source.
    source : str
        What the source is, for the journal and the report ("sensor: Modbus input register
        36", "simulator (SIM:TEMP?)", "typed by the technician").
    journal : object with ``append(dict)``
    warn : callable
        Shows a one-line note (a failed reading is noted, never fatal: the run goes on, the
        value is missing; an implausible one is noted too and holds the next stop,
        :meth:`hold_stop`).
    clock : callable
        Unix seconds for the event's ``time``.
    show : callable, optional
        Shows each value read from a sensor or the simulator (a typed one is on the screen).
    """

    def __init__(self, read: Callable[[str], tuple[float, float | None] | None] | None,
                 source: str, journal, warn: Callable[[str], None],
                 clock: Callable[[], float] = time.time,
                 show: Callable[[str], None] | None = None) -> None:
        self.read, self.source, self.journal = read, source, journal
        self.warn, self.clock, self.show = warn, clock, show
        self.values: list[float] = []
        from procedures.temperature_check import MACHINE_JUMP_K, Plausibility

        self.plausible = Plausibility("machine temperature", MACHINE_JUMP_K, "records")
        self.held: tuple[str, str, bool] | None = None
        """(when, why, raised): the last value read was refused; the next stop waits
        (:meth:`hold_stop`)."""

    def record(self, when: str) -> float | None:
        """Read and journal the temperature ``when`` ("start", "station S2", "end"); the value
        journaled (°C) or None."""
        if self.read is None:
            return None
        self.held = None
        try:
            got = self.read(when)
        except (DriverError, ValueError, OSError) as exc:
            if getattr(exc, "operator_abort", False):
                raise  # q (or the input ended): the technician's abort, not a failed reading
            self.warn(f"machine temperature at {at(when)} not read ({self.source}): {exc}")
            return None
        if got is None:
            self.journal.append({"type": "event", "kind": EVENT, "when": when,
                                 "temperature_c": None, "u_c": None, "source": self.source,
                                 "time": self.clock(), "message": f"machine temperature at "
                                 f"{at(when)}: not measured"})
            return None
        value, u = got
        why = self.plausible.refusal(value, at(when))  # range, jump (procedures/temperature_check)
        if why:
            self.held = (when, f"{why} ({self.source})", False)
            self.warn(f"{why} ({self.source}): not recorded")
            return None
        self.journal.append({"type": "event", "kind": EVENT, "when": when,
                             "temperature_c": float(value),
                             "u_c": None if u is None else float(u), "source": self.source,
                             "time": self.clock(),
                             "message": f"machine temperature at {at(when)}: {value:.3f} °C "
                             f"({self.source})"})
        self.values.append(float(value))
        if self.show is not None and u is not None:
            self.show(f"machine temperature at {at(when)}: {value:.3f} °C ({self.source})")
        return float(value)

    def hold_stop(self) -> None:
        """Hold the stop being measured while the machine temperature last read was refused
        (out of range, or a jump :meth:`record` did not accept): the first call raises that
        refusal, every later one reads the temperature again (at the same ``when``) and raises
        until a plausible value is journaled. The engine takes the
        :class:`~drivers.base.ImplausibleReading` as any refused reading: an attended run
        pauses, the unattended policy retries, then defers the stop (procedures/engine.py).

        Raises
        ------
        drivers.base.ImplausibleReading
            The machine temperature is not (yet) plausible.
        """
        if self.held is None:
            return
        when, why, raised = self.held
        if raised:
            self.record(when)  # journals a plausible value; held again if not
            if self.held is None:
                return
            when, why, _ = self.held
        self.held = (when, why, True)
        raise ImplausibleReading(f"{why}; the stop waits for a plausible machine temperature")


__all__ = ["EVENT", "PLAUSIBLE_C", "TemperatureLog", "parse_temperature",
           "prompt_source", "simulator_answers", "simulator_source"]
