"""The run engine: executes a plan's messages against a machine and a tracker.

An explicit state machine (idle -> running <-> paused -> finished | aborted), every step
journaled, a checkpoint after every stop. A driver fault pauses the run and asks for a choice:
retry the step, re-home the tracker and continue (a new dead-path segment), skip the point
(recorded, final: the technician's decision), defer it (the unattended policy's "skip for now":
recorded, and tried once more before the run leaves the stop's reflector block: before the next
reflector is mounted or the tracker leaves the station, while the tracker still stands where the
stop's other readings were taken; a resumed run measures it only at a station the run had not
left), or abort. Stops whose key is already in the journal are not measured again, so a run
killed at any moment resumes where it was.

Two driver errors are the technician's own answers, not faults: one with ``operator_abort``
(``q`` at a prompt: :class:`drivers.manual_tracker.OperatorAbort`,
:class:`drivers.manual_machine.ManualAbort`) aborts at once, without asking; one with
``redo_last`` (``r`` at the manual reading prompt: :class:`drivers.manual_tracker.RedoLast`)
measures the previous stop of the same dead-path segment again (a new reading of its key, which
replaces the earlier one in the session), then the current stop. Before a reading the engine
tells a tracker with an ``expect`` method where the reflector is to be (the manual tracker's
plausibility check). After a beam break, a skipped or deferred stop leaves the tracker to be
re-homed before the next reading (its count is lost).

Every reading is checked before it is journaled (:mod:`procedures.reading_check`): one that is
not finite or outside the instrument's range is refused as an
:class:`~drivers.base.ImplausibleReading`, a transient fault that pauses the run like any other.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import StrEnum

from drivers.base import (
    BeamBroken,
    DriverError,
    EStop,
    ImplausibleReading,
    Machine,
    MachineFault,
    MachineState,
    Tracker,
    TrackerReading,
)

from .messages import Msg, segment_id


class State(StrEnum):
    IDLE = "idle"
    RUNNING = "running"
    PAUSED = "paused"
    ABORTED = "aborted"
    FINISHED = "finished"


class Choice(StrEnum):
    """What to do after a fault."""

    RETRY = "retry"
    REHOME = "rehome"
    SKIP = "skip"  # final: a resumed run does not measure the stop
    ABORT = "abort"
    DEFER = "defer"  # the unattended policy's skip: tried again at the end of the reflector block


class StdAboveLimit(ImplausibleReading):
    """Every reading of a stop had a sample std above the plan's ``std_limit_mm``: none is
    kept (retry measures the stop again; the unattended policy retries, then defers)."""


TECHNICIAN_CHOICES = (Choice.RETRY, Choice.REHOME, Choice.SKIP, Choice.ABORT)
"""What an interactive pause offers (DEFER is the unattended policy's)."""


@dataclass(frozen=True)
class Fault:
    """A paused step: the message, the driver's exception and the stop it belongs to."""

    msg: Msg
    error: DriverError
    key: str | None
    streak: int = 0
    """Stops deferred in a row (no reading since) before this fault."""
    readings: int = 0
    """Readings journaled by this run before this fault."""

    def describe(self) -> str:
        return f"{type(self.error).__name__} during {self.msg.command}: {self.error}"


class Journal:
    """What the engine needs of the session journal: durable append (fsync before return)."""

    def append(self, record: dict) -> int:  # pragma: no cover - protocol
        raise NotImplementedError


@dataclass
class Progress:
    """Where the run is, for the progress display."""

    stops_total: int = 0
    stops_done: int = 0
    station: str | None = None
    stations_total: int = 0
    stations_done: int = 0
    started: float = field(default_factory=time.monotonic)
    stops_at_start: int = 0
    """Stops already done when this run started (resume): not part of its rate."""
    faults: int = 0
    """Faults this run paused on."""

    @property
    def time_left_s(self) -> float:
        """Seconds left at this run's rate so far (NaN before its first stop)."""
        return self.time_left_at(time.monotonic())

    def time_left_at(self, now: float) -> float:
        """:attr:`time_left_s` at ``now`` (``time.monotonic`` seconds)."""
        done = self.stops_done - self.stops_at_start
        if done <= 0:
            return math.nan
        rate = (now - self.started) / done
        return rate * (self.stops_total - self.stops_done)


class RunEngine:
    """Executes plan messages; see the module docstring.

    Parameters
    ----------
    machine, tracker : drivers.base.Machine, drivers.base.Tracker
    journal : Journal
        Receives every record before the engine goes on.
    decide : callable
        Called with a :class:`Fault` while paused; returns a :class:`Choice`.
    prompt : callable
        Shows a message to the technician and returns when confirmed (raise to abort).
    place_station : callable, optional
        Called with (station id, rough position or None) at ``open_station``: the simulator's
        a prompt when attended, then the simulator's SIM:STATION where there is one.
    sleep : callable
        Waits a settle time, s of the machine's clock: ``time.sleep`` for a real machine,
        :meth:`procedures.clock.SimulatorClock.sleep` against ``volmap sim``; injectable.
    clock : callable
        Seconds on the same clock as ``sleep`` (``time.monotonic``, or the simulator's): the
        settle actually waited goes into the reading record as ``settle_s``.
    completed : set of str
        Keys of stops already in the journal (resume): they are not measured again.
    std_limit_mm : float
        A reading whose std exceeds this is measured again (up to ``remeasure`` times); still
        above it after the last, nothing is journaled but a ``std_limit`` event, and
        :class:`StdAboveLimit` is the stop's fault (the menu or the unattended policy decides;
        review 4, finding 4).
    move_timeout_s : float
    on_progress : callable, optional
        Called with the :class:`Progress` after every checkpoint.
    mount_offset : callable, optional
        Called with (offset name, t) after the prompt (confirmed, in an attended run) when the
        reflector is to be changed (the simulator sets its tool offset).
    segments : dict of str to int, optional
        Homes already made per station (resume: :func:`app.journal.used_segments`), so that a
        home of the resumed run starts a new dead-path segment instead of reusing the name of
        one whose dead path is gone.
    check : callable, optional
        ``check(reading, measure message args, station)`` raises
        :class:`~drivers.base.ImplausibleReading` for a reading that must not be journaled
        (:func:`procedures.reading_check.ReadingCheck.__call__`); the stop is then measured
        again like after any transient fault.

    Attributes
    ----------
    abort_reason : str or None
        Why the run aborted (the fault and the choice), for the technician's screen.
    deferred, skipped : list of str
        Keys of the stops deferred (tried once more at the end of their reflector block; those
        still here failed that too) and skipped (final) in this run.
    measured : int
        Readings journaled in this run.
    """

    def __init__(self, machine: Machine, tracker: Tracker, journal: Journal,
                 decide: Callable[[Fault], Choice], prompt: Callable[[str], None],
                 place_station: Callable[[str, tuple | None], None] | None = None,
                 sleep: Callable[[float], None] = time.sleep, completed: set[str] | None = None,
                 std_limit_mm: float = math.inf, remeasure: int = 2,
                 move_timeout_s: float = 120.0,
                 on_progress: Callable[[Progress], None] | None = None,
                 mount_offset: Callable[[str, tuple], None] | None = None,
                 segments: dict[str, int] | None = None,
                 check: Callable[[TrackerReading, dict, str | None], None] | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 ) -> None:
        self.machine, self.tracker, self.journal = machine, tracker, journal
        self.decide, self.prompt, self.sleep, self.clock = decide, prompt, sleep, clock
        self._settled: float | None = None  # the stop's settle as waited (s, self.clock)
        self.place_station = place_station or (lambda sid, pos: prompt(
            f"place the tracker at station {sid}" + (f" (about {pos})" if pos else "")))
        self.completed = set(completed or ())
        self.std_limit_mm, self.remeasure = std_limit_mm, remeasure
        self.move_timeout_s = move_timeout_s
        self.on_progress = on_progress or (lambda p: None)
        self.mount_offset = mount_offset
        self.state = State.IDLE
        self.progress = Progress()
        self.segment: str | None = None
        self._segments: dict[str, int] = dict(segments or {})
        self._station: str | None = None
        self.check = check
        self.abort_reason: str | None = None
        self.deferred: list[str] = []
        self.skipped: list[str] = []
        self.measured = 0
        self._streak = 0
        self._position: tuple | None = None  # the open station's rough position
        self._last_stop: list[Msg] | None = None  # the messages of the last stop measured
        self._deferred_here: list[list[Msg]] = []  # stops deferred in this reflector block

    # -- the loop -------------------------------------------------------------------------
    def run(self, plan: Iterable[Msg], *, stops_total: int | None = None,
            stations_total: int | None = None) -> State:
        """Execute ``plan``; returns FINISHED or ABORTED. The caller journals start/stop.

        ``plan`` is consumed one stop at a time (the messages of a stop share its key), so a
        generator of any length runs in constant memory when ``stops_total`` and
        ``stations_total`` (for the progress display) are given; without them the plan is
        listed once to count.
        """
        if stops_total is None or stations_total is None:
            plan = list(plan)
            stops_total = sum(m.command == "measure" for m in plan)
            stations_total = sum(m.command == "open_station" for m in plan)
        self.progress.stops_total, self.progress.stations_total = stops_total, stations_total
        self.progress.stops_done = self.progress.stops_at_start = len(self.completed)
        self.progress.started = time.monotonic()
        self._transition(State.RUNNING)
        self.on_progress(self.progress)  # the display knows the totals before the first stop
        for _, group in itertools.groupby(plan, key=lambda m: m.key):
            messages = list(group)  # one stop (or consecutive station-level messages)
            is_stop = any(m.command == "measure" for m in messages)
            # the reflector block ends (a new reflector, a new station): its deferred stops
            # once more while the tracker and the reflector are still those of their readings
            if (not is_stop and not self._retry_deferred()) or not self._run_stop(messages):
                self._safe_stop()
                return self.state
            if is_stop:
                self._last_stop = messages
        if not self._retry_deferred():
            self._safe_stop()
            return self.state
        self._transition(State.FINISHED)
        return self.state

    def _retry_deferred(self) -> bool:
        """Measure the stops deferred in the reflector block that ends, once each (a
        ``retry_deferred`` event first); one the policy defers again stays deferred. False when
        the run aborted."""
        pending, self._deferred_here = self._deferred_here, []
        for messages in pending:
            key = next(m.key for m in messages if m.command == "measure")
            self._event("retry_deferred", f"stop {key} tried again before the run leaves its "
                        f"reflector block at station {self._station}", key=key)
            self.completed.discard(key)
            self.deferred.remove(key)
            self.progress.stops_done -= 1
            if not self._run_stop(messages):
                return False
            if key not in self.deferred:
                self._last_stop = messages
        self._deferred_here = []  # deferred again: left to the end of the run
        return True

    def _run_stop(self, messages: list[Msg], again: bool = False) -> bool:
        """Execute one group of messages (``again``: a stop already measured, redone, without
        its checkpoint); False when the run aborted."""
        i = 0
        while i < len(messages):
            msg = messages[i]
            if (msg.command == "checkpoint" and again) or (
                    not again and msg.key in self.completed
                    and msg.command in ("move", "settle", "measure", "checkpoint")):
                i += 1
                continue
            try:
                self._execute(msg)
                i += 1
            except DriverError as exc:
                i = self._fault(messages, i, exc)
                if self.state is State.ABORTED:
                    return False
        return True

    def _fault(self, messages: list[Msg], i: int, exc: DriverError) -> int:
        """Pause, ask, and return the index to continue at (or abort)."""
        msg = messages[i]
        key = msg.key or self._stop_key(messages, i)
        fault = Fault(msg, exc, key, self._streak, self.measured)
        if getattr(exc, "redo_last", False) and self._last_stop is not None:
            return self._redo(messages, i, exc)
        if self.state is not State.PAUSED:  # paused already: the reset or re-home of a choice
            self._transition(State.PAUSED)  # failed, and this fault asks again
        self._event("interruption", fault.describe(), key=key, command=msg.command)
        self._safe_stop()
        if getattr(exc, "operator_abort", False):  # typed q at a prompt: no menu to answer
            choice = Choice.ABORT
        else:
            self.progress.faults += 1
            choice = self.decide(fault)
        if choice is Choice.DEFER and key is None:
            choice = Choice.ABORT  # nothing to pass over: the step belongs to no stop
        self._event("choice", choice.value, key=key)
        if choice is Choice.ABORT:
            self.abort_reason = fault.describe() + (f" (stop {key})" if key else "")
            self._transition(State.ABORTED)
            return i
        if choice in (Choice.RETRY, Choice.REHOME) and isinstance(exc, MachineFault):
            try:  # a fault or e-stop latches until the reset command (docs/machine-modbus.md)
                self._reset_machine(exc, key)
            except DriverError as again:
                return self._fault(messages, i, again)
        if choice is Choice.REHOME or (isinstance(exc, BeamBroken) and choice is Choice.RETRY):
            try:
                self._home()
            except DriverError as again:
                return self._fault(messages, i, again)
        self._transition(State.RUNNING)
        start = self._stop_start(messages, i)
        if choice is Choice.SKIP and key is not None:
            self._event("skip", f"stop {key} skipped", key=key, by="technician")
            self.skipped.append(key)
        if choice is Choice.DEFER and key is not None:
            self._event("defer", f"stop {key} left for a resumed run ({fault.describe()})",
                        key=key)
            self.deferred.append(key)
            self._deferred_here.append(messages[start:self._stop_end(messages, i) + 1])
            self._streak += 1
        if choice in (Choice.SKIP, Choice.DEFER) and key is not None:
            if isinstance(exc, BeamBroken):
                self.segment = None  # the count is lost: the next reading homes first
            self.completed.add(key)  # not again in this run
            self.progress.stops_done += 1
            return self._stop_end(messages, i) + 1
        # retry / re-home: the whole stop again (move, settle, measure): the reflector must be
        # where the reading says it is
        return start if key is not None else i

    def _redo(self, messages: list[Msg], i: int, exc: DriverError) -> int:
        """Measure the last measured stop again (a new reading of its key, which replaces the
        earlier one in the session), then this stop from its start."""
        last = self._last_stop or []
        key = next((m.key for m in last if m.command == "measure"), None)
        self._event("redo", f"stop {key} measured again ({exc})", key=key)
        if not self._run_stop(last, again=True):
            return i  # aborted while redoing
        return self._stop_start(messages, i)

    # -- commands -------------------------------------------------------------------------
    def _execute(self, msg: Msg) -> None:
        a = msg.args
        match msg.command:
            case "open_station":
                self._station = a["station"]
                self._position = a.get("position")
                self._last_stop = None  # a redo does not reach back to another station
                self.segment = None  # the tracker moved: the next reading homes first
                self.progress.station = a["station"]
                self.place_station(a["station"], a.get("position"))
                self.journal.append({"type": "station_begin", "station": a["station"],
                                     "position": a.get("position")})
            case "home":
                self._home()
            case "prompt":
                self.prompt(a["text"])  # unattended: returns at once
                if "offset" in a and self.mount_offset is not None:  # the simulator
                    self.mount_offset(a["offset"], a["t"])
                self.journal.append({"type": "event", "kind": "prompt", "message": a["text"],
                                     "offset": a.get("offset")})
            case "move":
                self.machine.move_to(a["x"], a["y"], a["z"], timeout=self.move_timeout_s)
            case "settle":
                if not a["seconds"] > 0:  # nothing to wait: no clock to read (against volmap
                    self._settled = 0.0  # sim each read is a round trip to the tracker)
                else:
                    t0 = self.clock()
                    self.sleep(a["seconds"])
                    self._settled = self.clock() - t0
            case "measure":
                self._measure(a)
            case "checkpoint":
                self.completed.add(a["key"])
                self.progress.stops_done += 1
                self.on_progress(self.progress)
            case "close_station":
                self.journal.append({"type": "station_end", "station": a["station"]})
                self.progress.stations_done += 1
            case _:
                raise ValueError(f"unknown plan message {msg.command!r}")

    def _home(self) -> None:
        self.tracker.home()
        self._last_stop = None  # a new dead path: a redo does not reach back across it
        station = self._station or "?"
        n = self._segments.get(station, 0) + 1
        self._segments[station] = n
        self.segment = segment_id(station, n)
        self.journal.append({"type": "event", "kind": "home", "station": station,
                             "segment": self.segment, "message": "interferometer homed"})

    def _measure(self, a: dict) -> None:
        if self.segment is None:
            self._home()
        expect = getattr(self.tracker, "expect", None)  # the manual tracker's plausibility
        if expect is not None:
            expect(station=self._station, segment=self.segment, rough=self._position,
                   target=(a["x"] + a.get("tx", 0.0), a["y"] + a.get("ty", 0.0),
                           a["z"] + a.get("tz", 0.0)))
        for attempt in range(self.remeasure + 1):
            reading = self.tracker.measure(a.get("samples", 1))
            if self.check is not None:
                self.check(reading, a, self._station)  # ImplausibleReading: not journaled
            if not reading.std > self.std_limit_mm:  # NaN std (one sample) passes
                break
            if attempt == self.remeasure:  # the last attempt: a fault, nothing journaled
                tries = self.remeasure + 1
                self._event("std_limit", f"std {reading.std:.6f} mm > {self.std_limit_mm} mm "
                            f"after {tries} readings: not kept", key=a["key"], std=reading.std)
                raise StdAboveLimit(
                    f"sample std {reading.std * 1e3:.3g} µm above the plan's std_limit_mm "
                    f"({self.std_limit_mm * 1e3:g} µm) after {tries} readings (a vibrating "
                    "stand, a reflector still settling?)")
            self._event("remeasure", f"std {reading.std:.6f} mm > {self.std_limit_mm} mm "
                        f"(attempt {attempt + 1})", key=a["key"])
        record = {"type": "reading", "key": a["key"], "station": self._station,
                  "segment": self.segment, "point": a["point"], "offset": a.get("offset"),
                  "x": a["x"], "y": a["y"], "z": a["z"],
                  "tx": a.get("tx", 0.0), "ty": a.get("ty", 0.0), "tz": a.get("tz", 0.0),
                  "distance": reading.distance, "hz": reading.hz, "vt": reading.vt,
                  "std": reading.std, "samples": reading.samples,
                  "temperature": reading.temperature, "pressure": reading.pressure,
                  "humidity": reading.humidity, "time": reading.timestamp}
        if self._settled is not None:  # seconds of the machine's clock (simulated or real)
            record["settle_s"] = self._settled
            self._settled = None
        self.journal.append(record)  # durable before the engine goes on
        self.measured += 1
        self._streak = 0

    # -- helpers --------------------------------------------------------------------------
    def _transition(self, state: State) -> None:
        allowed = {State.IDLE: {State.RUNNING}, State.RUNNING: {State.PAUSED, State.FINISHED},
                   State.PAUSED: {State.RUNNING, State.ABORTED}}
        if state not in allowed.get(self.state, set()):
            raise RuntimeError(f"engine cannot go from {self.state.value} to {state.value}")
        self.state = state

    def _event(self, kind: str, message: str, **extra) -> None:
        self.journal.append({"type": "event", "kind": kind, "message": message, **extra})

    def _reset_machine(self, exc: MachineFault, key: str | None) -> None:
        """Send the machine's reset (it leaves fault or e-stop only so) after the technician
        chose to go on from a :class:`MachineFault` (the unattended policy never does: it
        aborts); journaled. A machine without a reset command is left as it is.

        Raises
        ------
        MachineFault, EStop
            The machine is still in fault or e-stop after the reset (the e-stop not released,
            the fault not cleared at the machine).
        """
        reset = getattr(self.machine, "reset", None)
        if reset is None:
            return
        state = reset()
        self._event("reset", f"machine reset sent after {type(exc).__name__}: state "
                    f"{getattr(state, 'name', state)}", key=key)
        if state == MachineState.ESTOP:
            raise EStop("the machine is still in emergency stop after the reset: release "
                        "the e-stop at the machine first")
        if state == MachineState.FAULT:
            raise MachineFault("the machine is still in fault after the reset: clear the "
                               "fault at the machine first", code=getattr(exc, "code", None))

    def _safe_stop(self) -> None:
        try:
            self.machine.stop()
        except DriverError:
            pass  # the machine may be the thing that failed; the pause still holds

    @staticmethod
    def _stop_start(messages: list[Msg], i: int) -> int:
        """Index of the first message (the move) of the stop that contains message i."""
        key = messages[i].key or RunEngine._stop_key(messages, i)
        j = i
        while j > 0 and messages[j - 1].key == key:
            j -= 1
        return j

    @staticmethod
    def _stop_end(messages: list[Msg], i: int) -> int:
        key = messages[i].key or RunEngine._stop_key(messages, i)
        j = i
        while j + 1 < len(messages) and messages[j + 1].key == key:
            j += 1
        return j

    @staticmethod
    def _stop_key(messages: list[Msg], i: int) -> str | None:
        return messages[i].key
