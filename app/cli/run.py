"""``volmap run``: the guided calibration (``volmap demo`` runs it unattended: app/cli/demo.py)."""

from __future__ import annotations

import json
import math
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import click

from app.cli.options import DECIMAL
from app.errors import InputError, VolmapError

DEFAULT_MOVE_TIMEOUT_S = 120.0
"""A move not in position after this long is stopped (machine file: ``move_timeout``)."""
UNATTENDED_RETRIES = 3
"""Transient faults (beam break, timeout, garbled or refused reading) retried per stop."""
CONNECTION_RETRIES = 1
"""A connection the driver could not re-make (its own bounded reconnects) is tried this many
more times, with no reading in between, before the unattended run aborts."""
DEFER_LIMIT = 10
"""Stops deferred in a row (no reading in between) after which an unattended run aborts."""

EXIT_FINISHED, EXIT_ABORTED, EXIT_INCOMPLETE = 0, 1, 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports Ctrl-C
MAX_OPERATOR = 200
"""Longest ``--operator`` text, characters (a name, kept in every header that shows it)."""
"""``volmap run`` exit status: every planned stop measured (or skipped by the technician);
aborted (or interrupted); the plan's end reached with stops left to measure (``--resume``
measures them) or no reading at all. 2 is bad input, as for every command."""


class RunError(VolmapError):
    """A run that cannot start (bad URL, existing session, unreachable hardware)."""


def connect_machine(url: str, plan):
    """``modbus://host:port`` (the machine file's register map), ``linuxcnc://`` (the LinuxCNC
    on this computer) or ``manual``."""
    from drivers.manual_machine import ManualMachine
    from drivers.modbus_machine import ModbusMachine

    if url == "manual":
        return ManualMachine(travel=plan.machine.driver_travel())
    if url.startswith("linuxcnc://"):
        return _linuxcnc_machine(url, plan)
    if not url.startswith("modbus://"):
        raise RunError(f"--machine {url}: expected modbus://HOST:PORT, linuxcnc:// or manual")
    host, _, port = url[len("modbus://"):].rpartition(":")
    # ASCII digits only: str.isdigit() took '²' (then int() raised ValueError, a traceback;
    # session 10), and a port beyond 65535 was tried 6 times as "no server answers"
    if not host or not (port.isascii() and port.isdigit()):
        raise RunError(f"--machine {url}: expected modbus://HOST:PORT")
    if not 1 <= int(port) <= 65535:
        raise RunError(f"--machine {url}: the port must be 1 … 65535, not {int(port)}")
    kwargs = plan.machine.modbus_kwargs()
    kwargs.pop("host", None), kwargs.pop("port", None)
    return ModbusMachine(host, int(port), **kwargs)


def _linuxcnc_machine(url: str, plan):
    from drivers.linuxcnc_machine import LinuxCNCMachine

    host = url[len("linuxcnc://"):].strip("/")
    if host not in ("", "localhost", "127.0.0.1"):
        raise RunError(f"--machine {url}: only the LinuxCNC on this computer is supported "
                       "(linuxcnc://)")
    if plan.machine.controller.kind != "linuxcnc":
        raise RunError(f"--machine {url}: the machine file's [controller] kind is "
                       f"{plan.machine.controller.kind!r}, not 'linuxcnc'")
    return LinuxCNCMachine(travel=plan.machine.driver_travel(), feed=plan.machine.controller.feed)


def connect_tracker(url: str):
    """A pyserial URL (``socket://host:port``, a device path, ``rfc2217://``) or ``manual``."""
    from drivers.manual_tracker import ManualTracker
    from drivers.serial_tracker import SerialTracker

    return ManualTracker() if url == "manual" else SerialTracker(url)


class UnattendedPolicy:
    """The unattended (``--yes``) answer to a fault: nobody is there to look.

    - machine fault, e-stop: abort;
    - a lost connection (:class:`~drivers.base.ConnectionLost`, after the driver's bounded
      reconnects): retry :data:`CONNECTION_RETRIES` times, then abort;
    - a transient fault (beam break: re-home; timeout, garbled or refused reading: retry)
      up to :data:`UNATTENDED_RETRIES` times per stop, then defer the stop (journaled; a
      resumed run measures it), or abort when the step belongs to no stop;
    - :data:`DEFER_LIMIT` stops deferred in a row: abort.

    Attributes
    ----------
    note : str
        Why the policy aborted, beyond the fault itself ("" if it did not).
    """

    def __init__(self) -> None:
        self.counts: dict[str | None, int] = {}
        self.note = ""
        self._lost = (-1, 0)  # (readings when counting started, connection faults since)

    def __call__(self, fault):
        from drivers.base import (
            BeamBroken,
            ConnectionLost,
            DeviceTimeout,
            MachineFault,
            ProtocolError,
        )
        from procedures.engine import Choice

        error = fault.error
        if isinstance(error, MachineFault):
            return Choice.ABORT
        if isinstance(error, ConnectionLost):
            since, n = self._lost if self._lost[0] == fault.readings else (fault.readings, 0)
            self._lost = (since, n + 1)
            if n + 1 <= CONNECTION_RETRIES:
                return Choice.RETRY
            self.note = f"the connection could not be re-made ({n + 1} attempts)"
            return Choice.ABORT
        self.counts[fault.key] = self.counts.get(fault.key, 0) + 1
        if isinstance(error, BeamBroken | DeviceTimeout | ProtocolError) and \
                self.counts[fault.key] <= UNATTENDED_RETRIES:
            return Choice.REHOME if isinstance(error, BeamBroken) else Choice.RETRY
        if fault.key is None:
            self.note = f"failed {self.counts[fault.key]} times"
            return Choice.ABORT
        if fault.streak + 1 >= DEFER_LIMIT:
            self.note = f"{fault.streak + 1} stops in a row could not be measured"
            return Choice.ABORT
        return Choice.DEFER


PLAIN_EVERY_S = 10.0
"""Without a terminal, a progress line at least this often (s of host time) ..."""
PLAIN_EVERY_FRACTION = 0.05
"""... or every this fraction of the stops, and at every new station."""

FAULT_MENU = (
    ("r", "retry", "measure this stop again (after a beam break the tracker is re-homed first; "
     "after a machine fault or e-stop volmap asks before it sends the machine's reset)"),
    ("h", "rehome", "re-home the tracker (a new dead-path segment), then measure this stop"),
    ("s", "skip", "skip this stop for good (a resumed run does not measure it)"),
    ("q", "abort", "abort the run (volmap run --resume continues it later)"),
)
"""The interactive fault menu: key, choice, what it does."""


class Screen:
    """The technician's terminal: the live progress display, paused while a question is asked.

    Parameters
    ----------
    console : rich.console.Console
        Where prompts and messages go (standard error).
    bar : rich.progress.Progress or None
        The live display (None without one).
    """

    def __init__(self, console, bar=None) -> None:
        self.console, self.bar = console, bar

    @contextmanager
    def paused(self):
        """Stop the live display while the body asks (it would hide the prompt), then resume."""
        live = self.bar is not None and self.bar.live.is_started
        if live:
            self.bar.stop()
        try:
            yield
        finally:
            if live:
                self.bar.start()

    def echo(self, text: str) -> None:
        self.console.print(text, markup=False, highlight=False)

    def ask(self, text: str) -> str:
        """One typed line (without its newline); end of input is an abort."""
        from drivers.manual_tracker import OperatorAbort

        with self.paused():
            self.console.print(text, end="", markup=False, highlight=False)
            self.console.file.flush()
            line = sys.stdin.readline()
        if not line:
            raise OperatorAbort("input ended")
        return line.rstrip("\r\n")

    def confirm(self, text: str) -> None:
        """Wait for Enter after ``text``; ``q`` aborts the run, ``?`` explains."""
        from drivers.manual_tracker import ABORT_WORDS, OperatorAbort

        while True:
            answer = self.ask(f"{text}, then press Enter (q = abort, ? = help): ").strip().lower()
            if answer == "":
                return
            if answer in ABORT_WORDS:
                raise OperatorAbort(f"aborted by the technician at: {text}")
            if answer != "?":
                self.echo(f"{answer!r} not understood.")
            self.echo("Enter: done, go on; q: abort the run (volmap run --resume continues it)")

    def discard_typeahead(self) -> None:
        """Forget what was typed before the question (an Enter pressed ahead must not answer
        it): termios.tcflush on a terminal, nothing otherwise."""
        try:
            if sys.stdin.isatty():
                import termios

                termios.tcflush(sys.stdin.fileno(), termios.TCIFLUSH)
        except (OSError, ValueError, ImportError):
            pass  # not a real terminal (or not POSIX): nothing was typed ahead on it


def reset_confirmed(screen: Screen) -> bool:
    """After a machine fault or e-stop: does the technician confirm the reset (y) that lets the
    machine move again? n (or anything else) goes back to the menu (review 2, finding 27)."""
    while True:
        answer = screen.ask("the machine is in fault or e-stop: is it safe to move, and shall "
                            "volmap send its reset now? [y/n]: ").strip().lower()
        if answer in ("y", "yes"):
            return True
        if answer in ("n", "no"):
            return False
        screen.echo("type y (send the reset, then go on) or n (back to the choices)")


def interactive_decide(screen: Screen):
    """The technician's answer to a fault: the menu of :data:`FAULT_MENU`, every choice with its
    key; the full word works too, ``?`` lists the choices again, there is no default."""
    from drivers.base import MachineFault
    from procedures.engine import Choice

    by_answer = {a: Choice(choice) for key, choice, _ in FAULT_MENU for a in (key, choice)}

    def menu() -> None:
        for key, choice, what in FAULT_MENU:
            screen.echo(f"  {key}  {choice:<7} {what}")
        screen.echo("  ?  list these choices")

    def decide(fault) -> Choice:
        with screen.paused():
            screen.discard_typeahead()
            screen.echo(f"paused: {fault.describe()}"
                        + (f" (stop {fault.key})" if fault.key else ""))
            menu()
            keys = "/".join(k for k, _, _ in FAULT_MENU)
            while True:
                answer = screen.ask(f"choice [{keys}, ? = list]: ").strip().lower()
                if answer in by_answer and by_answer[answer] in (Choice.RETRY, Choice.REHOME) \
                        and isinstance(fault.error, MachineFault) and not reset_confirmed(screen):
                    menu()
                    continue
                if answer in by_answer and by_answer[answer] is Choice.SKIP and not fault.key:
                    # a home or a station prompt is no stop: "skip" would only try it again
                    screen.echo("nothing to skip: this step belongs to no stop; retry, "
                                "re-home or abort")
                    continue
                if answer in by_answer:
                    return by_answer[answer]
                if answer != "?":
                    screen.echo(f"{answer!r} is not a choice" if answer else "no default: "
                                "type a key")
                menu()

    return decide


def warn_thin_skips(decide, screen: Screen, thin):
    """``decide`` that, after the technician's skip, warns at once when the skipped stop's
    point is now seen from too few stations (``thin(key)``: the warning or ""), while the
    tracker still stands at the station (review 4, finding 2)."""
    from procedures.engine import Choice

    def decided(fault):
        choice = decide(fault)
        if choice is Choice.SKIP and fault.key:
            warning = thin(fault.key)
            if warning:
                screen.echo(f"warning: {warning}")
        return choice

    return decided


class PlainProgress:
    """Progress lines for a log (no terminal): every :data:`PLAIN_EVERY_S` s, every
    :data:`PLAIN_EVERY_FRACTION` of the stops, at a new station and at the end."""

    def __init__(self, screen: Screen, clock=time.monotonic) -> None:
        self.screen, self.clock = screen, clock
        self._last: tuple[float, int, str | None] | None = None

    def __call__(self, p) -> None:
        if p.stops_done == p.stops_at_start:
            return  # nothing measured yet: the first line comes with the first stop
        now = self.clock()
        every = max(1, math.ceil(PLAIN_EVERY_FRACTION * p.stops_total))
        if self._last is not None:
            t, done, station = self._last
            if (now - t < PLAIN_EVERY_S and p.stops_done - done < every
                    and p.station == station and p.stops_done < p.stops_total):
                return
            if p.stops_done == done and p.station == station:
                return
        self._last = (now, p.stops_done, p.station)
        self.screen.echo(f"volmap run: {progress_text(p, now)}")


def progress_text(p, now: float | None = None) -> str:
    """``40/120 stops (33 %), station S2 (2/5), about 3 min left``."""
    pct = 100.0 * p.stops_done / p.stops_total if p.stops_total else 100.0
    where = f", station {p.station} ({p.stations_done + 1}/{p.stations_total})" \
        if p.station else ""
    left = p.time_left_s if now is None else p.time_left_at(now)
    eta = f", about {_minutes(left)} left" if math.isfinite(left) and \
        p.stops_done < p.stops_total else ""
    return f"{p.stops_done}/{p.stops_total} stops ({pct:.0f} %){where}{eta}"


def _minutes(seconds: float) -> str:
    if seconds < 90:
        return f"{max(1, round(seconds)):d} s"
    minutes = round(seconds / 60.0)
    return f"{minutes // 60} h {minutes % 60:02d} min" if minutes >= 60 else f"{minutes} min"


def parse_stations(text: str | None) -> list[str]:
    """``--stations S1,S2,...``: station ids for a plan that names none."""
    from procedures.plan import _ID

    if text is None:
        return []
    ids = [t.strip() for t in text.split(",")]
    for sid in ids:
        if not _ID.match(sid):
            raise RunError(f"--stations: {sid!r} is not a station id (letters, digits, _.+-)")
    if len(set(ids)) != len(ids):
        raise RunError("--stations: a station id is given twice")
    return ids


def run_stations(plan, given: list[str], recovered: list[dict] | None = None) -> list[str] | None:
    """The station ids of the run: the plan's, else ``--stations``, else (resume) those the
    journal's start record names; RunError if none (nothing is written before this)."""
    if plan.stations:
        if given:
            raise RunError("--stations: the plan names its stations already")
        return None
    if given:
        return given
    for r in recovered or ():
        if r.get("type") == "start" and r.get("stations"):
            return list(r["stations"])
    raise RunError(f"{plan.path}: the plan names no stations ([[stations]]): give their ids "
                   "with --stations S1,S2,...")


def execute(plan_path: Path, machine_url: str, tracker_url: str, session: Path, *,
            resume: bool, yes: bool, operator: str | None, force: bool, console,
            stations: list[str] | None = None, move_timeout: float | None = None,
            compensation: str | None = None, drop_damaged: bool = False) -> dict:
    """Run (or resume) the calibration of ``plan_path`` into ``session``; returns a summary.

    ``drop_damaged`` (with ``resume``): damaged journal lines are dropped, their bytes kept
    (:meth:`app.journal.Journal.open`), and the stops they belonged to measured again
    (:func:`app.cli.damaged.measure_damaged`; also by any later resume until they are).

    ``compensation``: "on" / "off", whether the controller's own compensation was active
    (``--compensation``; kept in the session's metadata, the report names the machine state it
    judges); None: not recorded.

    The summary's ``status``: "finished" (every planned stop measured or skipped by the
    technician), "incomplete" (the end of the plan reached with stops left to measure, or no
    reading at all), "aborted" or "interrupted" (Ctrl-C, SIGTERM or SIGHUP: the machine was
    told to stop, the session built from the journal); ``reason`` says why a run ended so."""
    from rich.markup import escape
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from app import __version__
    from app.cli.damaged import (
        deferred_keys,
        drop_finished,
        finished_stations,
        journal_damaged,
        measure_damaged,
    )
    from app.cli.run_check import judge_session, thin_after_skip
    from app.cli.run_inputs import (
        changed_inputs,
        check_unchanged,
        guard_session,
        input_fields,
        session_texts,
    )
    from app.journal import Journal, completed_keys, read_journal, used_segments
    from app.session import build_session
    from procedures.clock import SimulatorClock, run_clock
    from procedures.engine import RunEngine, State
    from procedures.plan import load_plan
    from procedures.reading_check import plan_check

    plan = load_plan(plan_path)
    journal_path = Journal.journal_path(session)
    # before anything is deleted or measured: never an input, --force only on a session
    guard_session(session, journal_path, plan, resume=resume, force=force)
    # the plan and machine file as this run uses them, for its start record (review 4, #3)
    inputs = input_fields(plan) if not resume else {}
    ids = run_stations(plan, list(stations or []),
                       read_journal(journal_path, damaged_ok=drop_damaged)
                       if resume and journal_path.exists()
                       and not plan.stations and not stations else None)
    # bad URLs are refused before the journal is made (the drivers do not connect yet)
    machine = connect_machine(machine_url, plan)
    tracker = connect_tracker(tracker_url)
    if resume and not journal_path.exists():
        raise RunError(f"--resume: no journal {journal_path} to resume")
    try:  # connect before anything is written: an unreachable device leaves no journal
        machine.connect()
        tracker.connect()
    except Exception as exc:  # driver errors and OS errors alike: nothing was measured
        _close(machine, tracker)
        raise RunError(f"cannot connect: {exc}") from None
    identity = tracker_identity(tracker)
    if resume:
        try:
            journal = Journal.open(journal_path, drop_damaged=drop_damaged)
        except BaseException:
            _close(machine, tracker)
            raise
        records = journal.recovered
        try:
            check_same_plan(plan, ids, records, journal_path)
            check_unchanged(records, plan, journal_path)
        except BaseException:
            _close(machine, tracker)
            journal.close()
            raise
        changed = identity_change(records, identity)
        if changed:
            journal.append({"type": "event", "kind": "tracker_identity", "message": changed,
                            **identity})
        segments = used_segments(records)
        try:
            settle_unconfirmed_skips(journal, records, Screen(console), yes)
        except BaseException:
            _close(machine, tracker)
            journal.close()
            raise
        records = read_journal(journal_path)
        completed = completed_keys(records)
        # never back to a station the run has left (review 3, finding 1)
        finished = finished_stations(records)
        dropped = drop_finished(plan, ids, records, completed, finished)
        completed |= set(dropped)
        again = measure_again(plan, ids, records, completed)
        completed -= set(again)
        lost = measure_damaged(plan, ids, records, completed, finished)
        completed -= set(lost)
        journal.append({"type": "event", "kind": "resume", "attended": not yes,
                        "message": f"resumed with {len(completed)} stops done"
                        + (" (a torn last line was dropped)" if journal.torn else "")
                        + (f" ({_plural(len(journal.dropped), 'damaged line')} dropped)"
                           if journal.dropped else "")})
        for key, segment in again.items():
            journal.append({"type": "event", "kind": "remeasure", "key": key, "message":
                            f"stop {key} is the only reading of dead-path segment {segment}, "
                            "which absorbs it: measured again in the resumed run's segment"})
        console.print(resume_text(plan, ids, completed), markup=False, highlight=False)
        if again:
            console.print(f"measuring again {_plural(len(again), 'stop')} alone in its "
                          "dead-path segment (a reading alone there carries nothing): "
                          + ", ".join(again), markup=False, highlight=False)
        journal_damaged(journal, lost, console, dropped, deferred_keys(records))
    else:
        if force:
            session.unlink(missing_ok=True)
            journal_path.unlink(missing_ok=True)
        journal = Journal.create(journal_path, header={"plan": str(plan_path)})
        completed, segments = set(), {}
        journal.append({"type": "start", "operator": operator or "",
                        **({"compensation": compensation} if compensation else {}), "machine":
                        plan.machine.name, "plan": str(plan_path), "software":
                        f"volmap {__version__}", "distance": plan.measure.distance,
                        **({"stations": ids} if ids else {}),
                        **traceability_fields(plan, identity), **inputs})

    clock = run_clock(tracker, machine_url)  # settle times in the machine's seconds
    if isinstance(clock, SimulatorClock) and hasattr(machine, "time_scale"):
        machine.time_scale = clock.scale  # its moves' time still to go, in host seconds
    journal.append({"type": "event", "kind": "clock",
                    "message": f"settle times waited on the {clock.describe()} clock"})
    policy = UnattendedPolicy()
    check = plan_check(plan)
    if move_timeout is None:
        move_timeout = getattr(machine, "move_timeout", DEFAULT_MOVE_TIMEOUT_S)
    reason = ""
    try:
        # against the simulator (volmap sim, or the simulated tracker on a LinuxCNC) the
        # tracker is moved to each station and the reflector to each offset by SIM:STATION /
        # SIM:OFFSET, after the technician confirms the prompt in an attended run; only a
        # tracker that answers SIM:CLOCK? is sent them (a real one answers ERR 30: review 2,
        # finding 33, `--yes` sent them to any tracker and the run aborted at its first station)
        simulated = isinstance(clock, SimulatorClock) or speaks_simulator(tracker)

        n_stations = len(ids or plan.stations)
        stops_total = n_stations * len(plan.grid.points) * len(plan.offsets) \
            * plan.measure.repeats
        manual = machine_url == "manual" or tracker_url == "manual"
        # a live bar on a terminal; plain lines in a log, and for manual runs (a prompt at
        # every stop would leave a trail of stopped bars)
        live = console.is_terminal and not manual
        with Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                      TextColumn("{task.completed}/{task.total} stops"), TimeRemainingColumn(),
                      console=console, disable=not live) as bar:
            task = bar.add_task("calibration", total=stops_total, completed=len(completed))
            screen = Screen(console, bar if live else None)
            _ask_through(screen, machine, tracker)
            plain = PlainProgress(screen)
            thermo = temperature_log(machine, tracker, simulated, yes, screen, journal)
            opened: list[str] = []

            def place(station: str, position) -> None:
                if not yes:
                    where = "" if not position else \
                        " (about " + ", ".join(f"{v:g}" for v in position) + " mm)"
                    screen.confirm(f"place the tracker at station {station}{where}")
                if simulated and position is not None:
                    tracker.query("SIM:STATION " + " ".join(f"{v:.6f}" for v in position))
                # the machine temperature at the start and at every station change (finding 2)
                thermo.record(("resume" if resume else "start") if not opened
                              else f"station {station}")
                opened.append(station)

            def mount(name: str, t) -> None:  # after the prompt (attended: confirmed)
                if simulated:
                    tracker.query("SIM:OFFSET " + " ".join(f"{v:.6f}" for v in t))

            def prompt(text: str) -> None:
                if not yes:
                    screen.confirm(text)

            def progress(p) -> None:
                if live:
                    bar.update(task, total=p.stops_total, completed=p.stops_done,
                               description=f"station {escape(str(p.station or '-'))} "
                               f"({min(p.stations_done + 1, p.stations_total)}"
                               f"/{p.stations_total})")
                else:
                    plain(p)

            def checked(reading, args, station) -> None:
                # the reading (its air temperature too), then the machine temperature the
                # station's start refused: the stop waits for a plausible one (a fault)
                check(reading, args, station)
                thermo.hold_stop()

            engine = RunEngine(
                machine, tracker, journal,
                decide=policy if yes else warn_thin_skips(
                    interactive_decide(screen), screen, lambda key: thin_after_skip(
                        plan, ids, read_journal(journal_path), key)),
                prompt=prompt, place_station=place, completed=completed,
                std_limit_mm=plan.measure.std_limit_mm, move_timeout_s=move_timeout,
                mount_offset=mount if simulated else None, on_progress=progress,
                segments=segments, check=checked, sleep=clock.sleep, clock=clock.now)
            state = engine.run(remaining(plan, ids, completed, engine.progress),
                               stations_total=n_stations, stops_total=stops_total)
            if state is State.FINISHED:
                record_end(thermo, screen)
        if state is State.FINISHED:
            status = "finished"
        else:
            status = "aborted"
            reason = (f"{policy.note}: " if yes and policy.note else "") + \
                (engine.abort_reason or "") + ("" if yes else " (the technician chose abort)")
    except KeyboardInterrupt as exc:
        # Ctrl-C (or SIGTERM/SIGHUP, see run_command) at any moment, also during a move: the
        # machine is told to stop before anything else (review 2, finding 18), the event is
        # journaled and the session is built from the journal as after "q" (finding 7)
        status = "interrupted"
        reason = f"stopped by the operator ({interrupt_name(exc)}); {stop_machine(machine)}"
        journal.append({"type": "event", "kind": "interruption", "message": reason})
    finally:
        _close(machine, tracker)
        if "status" in locals():
            if status == "finished":
                # stops deferred again at the end of their reflector block: their stations are
                # finished, a resume would measure them from another placement of the tracker
                done = read_journal(journal_path)
                journal_damaged(journal, {}, console, drop_finished(
                    plan, ids, done, completed_keys(done), finished_stations(done)),
                    deferred_keys(done))
                status, reason = _completion(plan, ids, read_journal(journal_path))
            done = read_journal(journal_path)
            journal.append({"type": "stop", "status": status,
                            **({"message": reason} if reason else {}),
                            "planned": _planned(plan, ids), "left": _left(plan, ids, done)})
        journal.close()
    records = read_journal(journal_path)
    measured = {r.get("key") for r in records if r.get("type") == "reading"}
    skips = sorted({r["key"] for r in records if r.get("type") == "event"
                    and r.get("kind") in ("skip", "defer") and isinstance(r.get("key"), str)
                    and r["key"] not in measured})  # skipped or deferred, not measured since
    metadata = {**({"operator": operator} if operator else {}),
                **({"compensation": compensation} if compensation else {})} or None
    # the plan and machine file as the run used them (its start record), not as on disk now
    machine_text, plan_text = session_texts(
        records, plan, lambda text: console.print(f"note: {text}", markup=False,
                                                  highlight=False))
    for changed in changed_inputs(records, plan):
        console.print(f"note: {changed} changed on disk during the run; the session holds the "
                      "text the run started with", markup=False, highlight=False)
    build_session(records, session, machine_text, plan_text, metadata=metadata,
                  overwrite=True, source=journal_path)
    readings = len({r.get("key") for r in records if r.get("type") == "reading"})
    # a run that ends early is judged when it is resumed (which measures a stop alone in its
    # segment again): only a finished run's session is judged here
    # (a run with stops deferred is judged too: what the session as measured so far lacks)
    judged = readings and (status == "finished" or (status == "incomplete" and skips))
    unusable, single, thin = judge_session(session, plan, skipped=bool(skips)) if judged \
        else ("", 0, [])
    if status == "incomplete" and unusable:
        thin = [*thin, f"as measured so far the session cannot be solved: {unusable} "
                "(--resume measures the deferred stops)"]
    if status == "finished":  # every stop measured: can the session be solved? (finding 14)
        if unusable:
            status, reason = "incomplete", (
                f"every planned stop is measured, but the session cannot be solved: {unusable}"
                + (f" ({_plural(single, 'dead-path segment')} of a single reading, left out: "
                   "each re-home after a fault starts a new segment)" if single else "")
                + (f" ({_plural(len(thin), 'point')} seen from too few stations after the "
                   "skips left out)" if thin else "")
                + "; volmap solve would refuse it: measure again (--force starts over; every "
                "fault's re-home adds a dead path to solve for)"
                + (f"; the {_plural(len(skips), 'stop')} skipped or left out after faults "
                   f"({_shown(skips)}) {'is' if len(skips) == 1 else 'are'} not measured by "
                   f"--resume; volmap map {session} --direct, "
                   "which positions no point on its own, may still identify the map"
                   if skips else ""))
            with Journal.open(journal_path) as again:  # the session says so too (the report)
                again.append({"type": "event", "kind": "unsolvable", "message": reason})
            records = read_journal(journal_path)
            build_session(records, session, machine_text, plan_text, metadata=metadata,
                          overwrite=True, source=journal_path)
    return {"status": status, "reason": reason, "readings": readings, "session": str(session),
            "lone_segments": single, "thin_points": thin,
            "not_remeasured": sum(r.get("kind") == "not_remeasured"
                                  and r.get("cause") != "deferred" for r in records),
            "left_out": sum(r.get("kind") == "not_remeasured" and r.get("cause") == "deferred"
                            for r in records),
            "over_std_limit": len({r.get("key") for r in records if r.get("type") == "event"
                                   and r.get("kind") == "std_limit"}),
            "journal": str(journal_path),
            "skipped": len(completed_keys(records) - completed_keys(records,
                                                                    include_skipped=False)),
            "left": _left(plan, ids, records), "recovered": _recovered(records)}


def temperature_log(machine, tracker, simulated: bool, yes: bool, screen: Screen, journal):
    """The run's machine temperature record (procedures/temperature.py) from the first source
    there is: the machine file's sensor register, the simulator, the technician (attended);
    the source is journaled (an ``machine_temperature_source`` event), and an unattended run
    with none says so."""
    from procedures.temperature import (
        TemperatureLog,
        prompt_source,
        simulator_answers,
        simulator_source,
    )

    sensor = getattr(machine, "temperature", None)
    query = getattr(tracker, "query", None) if simulated else None
    if sensor is not None:
        read, source = (lambda when: machine.read_temperature()), (
            f"sensor: Modbus {sensor.table} register {sensor.register} ({sensor.type})")
    elif simulated and simulator_answers(query):
        read, source = simulator_source(query), "simulator (SIM:TEMP?)"
    elif not yes:
        read, source = prompt_source(screen.ask, screen.echo), "typed by the technician"
    else:
        read, source = None, "none"
    message = (f"machine temperature recorded from: {source}" if read is not None else
               "machine temperature not recorded: no sensor register in the machine file "
               "([controller.temperature]), no simulator, and nobody to ask (--yes)")
    journal.append({"type": "event", "kind": "machine_temperature_source", "source": source,
                    "message": message})
    if read is None:
        screen.echo(f"note: {message}")
    return TemperatureLog(read, source, journal, lambda text: screen.echo(f"note: {text}"),
                          show=None if yes else screen.echo)  # --yes: the journal says it


def record_end(thermo, screen: Screen) -> None:
    """The machine temperature at the end of a finished run; a ``q`` there does not undo the
    run (the readings are all in): the value is then not recorded."""
    try:
        thermo.record("end")
    except Exception as exc:
        if not getattr(exc, "operator_abort", False):
            raise
        screen.echo("note: the machine temperature at the end is not recorded")


def tracker_identity(tracker) -> dict[str, str]:
    """The tracker's answer to the identity query (``*IDN?``: maker, model, serial,
    firmware) as run metadata; a tracker that does not answer is recorded as such (the run
    goes on: the readings are no less valid, the report says the identity is unknown)."""
    from app.textcheck import printable
    from drivers.base import DriverError

    try:
        idn = tracker.identify()
    except (DriverError, OSError) as exc:
        return {"tracker_identity": f"not answered ({printable(str(exc))})"}
    # what the device sent is recorded, never obeyed: control characters (the line protocol
    # passes any ASCII) escaped, each field at most 200 characters
    return {"tracker_maker": printable(idn.maker), "tracker_model": printable(idn.model),
            "tracker_serial": printable(idn.serial), "tracker_firmware": printable(idn.firmware)}


def traceability_fields(plan, identity: dict[str, str]) -> dict[str, str | float]:
    """What a calibration certificate names, for the run's start record: the tracker's
    identity, the machine's serial, the software's version and commit
    (:func:`app.provenance.software_identity`) and the tracker's calibration as the plan's
    ``[tracker]`` table states it."""
    from app.provenance import software_identity

    return {**identity,
            **({"machine_serial": plan.machine.serial} if plan.machine.serial else {}),
            "software_commit": software_identity()["software_commit"],
            **plan.tracker.fields()}


def identity_change(records: list[dict], identity: dict[str, str]) -> str:
    """A resumed run's tracker that is not the one the run started with: what changed ("" if
    it is the same or the start record names none)."""
    start = next((r for r in records if r.get("type") == "start"), {})
    before = {k: start[k] for k in identity if k in start}
    if not before or before == identity:
        return ""
    return ("the tracker answers with another identity than at the start of the run: "
            + ", ".join(f"{k} {before.get(k)!r} -> {v!r}" for k, v in identity.items()
                        if before.get(k) != v))


def _recovered(records: list[dict]) -> int:
    """Faults of the session (interruptions of a stop) whose stop has a reading now."""
    measured = {r.get("key") for r in records if r.get("type") == "reading"}
    return sum(r.get("type") == "event" and r.get("kind") == "interruption"
               and r.get("key") in measured for r in records)


def _shown(keys: list[str], most: int = 5) -> str:
    """``S1/P1:1, S2/P1:1 and 3 more``."""
    return ", ".join(keys[:most]) + (f" and {len(keys) - most} more" if len(keys) > most else "")


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def finished_text(summary: dict) -> str:
    """``finished: 120 readings (1 stop skipped, 3 faults recovered) in S``."""
    parts = [_plural(summary["skipped"], "stop") + " skipped"]
    if summary.get("recovered"):
        parts.append(_plural(summary["recovered"], "fault") + " recovered")
    if summary.get("left_out"):
        parts.append(_plural(summary["left_out"], "stop") + " left out after faults")
    if summary.get("not_remeasured"):  # review 3, finding 1
        parts.append(_plural(summary["not_remeasured"], "damaged stop") + " of finished "
                     "stations dropped")
    if summary.get("over_std_limit"):  # review 4, finding 4
        parts.append(_plural(summary["over_std_limit"], "stop") + " above std_limit_mm "
                     "(those readings not kept)")
    points = sum(n.startswith("left out: point") for n in summary.get("thin_points", ()))
    if points:
        parts.append(_plural(points, "point") + " seen from too few stations, left out")
    if summary.get("lone_segments"):
        parts.append(_plural(summary["lone_segments"], "segment") + " of a single reading, "
                     "not usable")
    if summary["left"]:
        parts.append(f"{summary['left']} left to measure")
    return (f"{summary['status']}: {_plural(summary['readings'], 'reading')} "
            f"({', '.join(parts)}) in {summary['session']}")


def _ask_through(screen: Screen, machine, tracker) -> None:
    """Manual drivers ask and tell through ``screen`` (the live display paused)."""
    from drivers.manual_machine import ManualMachine
    from drivers.manual_tracker import ManualTracker

    if isinstance(machine, ManualMachine):
        machine.prompt, machine.echo = screen.ask, screen.echo
    if isinstance(tracker, ManualTracker):
        tracker._prompt, tracker._echo = screen.ask, screen.echo


def remaining(plan, ids, completed: set[str], progress):
    """The calibration's messages without what a resumed run need not ask again: a station
    whose stops are all done is not placed (``progress.stations_done`` counts it), a reflector
    offset whose stops are all done at a station is neither mounted nor homed. The engine skips
    the stops already done within the rest."""
    from procedures.calibration import calibration

    keys = {o.name: [s.key for s in plan.stops(o.name)] for o in plan.offsets}

    def done(station: str, offsets) -> bool:
        return all(f"{station}/{k}" in completed for o in offsets for k in keys[o])

    skip_station = skip_block = False
    for m in calibration(plan, ids):
        if m.command == "open_station":
            station = m.args["station"]
            skip_station, skip_block = bool(completed) and done(station, keys), False
        elif m.command == "prompt" and "offset" in m.args:
            skip_block = bool(completed) and done(station, [m.args["offset"]])
        if m.command == "close_station" and skip_station:
            progress.stations_done += 1
            continue
        if skip_station or (skip_block and m.command != "close_station"):
            continue
        yield m


def measure_again(plan, ids, records: list[dict], completed: set[str]) -> dict[str, str]:
    """Stops a resumed run measures again: key -> segment, in plan order.

    A relative distance alone in its dead-path segment carries no information (its dead path
    absorbs it; ``volmap solve`` leaves it out): a run killed just after the first reading of a
    segment, or a fault's re-home right after it, leaves one (review 2, finding 34). Such a
    stop is measured again when its station still has other stops to measure, so that the new
    reading shares the resumed run's segment with them; the earlier reading stays in the
    journal and the new one replaces it in the session. It never sends the run back to a station
    by itself: "left" counts the stops the resume measures anyway, and the stops of damaged
    lines at stations the run has left are in ``completed`` (dropped,
    :func:`app.cli.damaged.drop_finished`; review 3, finding 1)."""
    from procedures.calibration import calibration

    if plan.measure.distance != "relative":
        return {}
    latest: dict[str, dict] = {}
    for r in records:
        if r.get("type") == "reading" and isinstance(r.get("key"), str):
            latest.pop(r["key"], None)
            latest[r["key"]] = r
    per_segment: dict[tuple, list[str]] = {}
    for key, r in latest.items():
        per_segment.setdefault((r.get("station"), r.get("segment")), []).append(key)
    alone = {keys[0]: seg for (_, seg), keys in per_segment.items() if len(keys) == 1}
    left: dict[str, int] = {}  # stops left to measure per station
    planned = [m.key for m in calibration(plan, ids) if m.command == "measure"]
    for key in planned:
        if key not in completed:
            station = key.split("/", 1)[0]
            left[station] = left.get(station, 0) + 1
    return {key: str(alone[key]) for key in planned
            if key in alone and left.get(str(latest[key].get("station")), 0) > 0}


def resume_text(plan, ids, completed: set[str]) -> str:
    """Where a resumed run picks up: stops done, the first stop left and its station."""
    from procedures.calibration import calibration

    total, first = 0, None
    for m in calibration(plan, ids):
        if m.command == "measure":
            total += 1
            if first is None and m.key not in completed:
                first = m.key
    if first is None:
        return f"resuming: all {total} stops are done already; nothing left to measure"
    station = first.split("/", 1)[0]
    return (f"resuming: {len(completed)} of {total} stops done; picking up at stop {first} "
            f"(station {station})")


SAME_STOP_MM = 1e-6
"""A journaled reading and the plan's stop of the same key agree to this, mm (commanded
position and reflector offset): the plan's coordinates are written with far more digits."""


def check_same_plan(plan, ids, records: list[dict], journal_path: Path) -> None:
    """Refuse to resume a journal whose readings were taken with another plan.

    A stop key names station, point, offset and repeat, not the position: a resumed run with an
    edited grid would journal the same point id at a second commanded position, and the session
    would hold one point at two nominal positions (found only by ``volmap solve``). Every reading
    of a key the plan has must agree with the plan's commanded x, y, z and offset t.
    """
    from procedures.calibration import calibration

    planned = {m.key: m.args for m in calibration(plan, ids) if m.command == "measure"}
    for r in records:
        if r.get("type") != "reading" or r.get("key") not in planned:
            continue
        stop = planned[r["key"]]
        for name in ("x", "y", "z", "tx", "ty", "tz"):
            value = r.get(name, 0.0 if name.startswith("t") else None)
            if not isinstance(value, int | float) or abs(value - stop[name]) > SAME_STOP_MM:
                raise RunError(
                    f"--resume: {journal_path} was written with another plan: stop {r['key']} "
                    f"was measured with {name} = {value} mm, {plan.path} has {stop[name]:g} mm "
                    f"(at ({_xyz(r)}) mm, the plan ({_xyz(stop)}) mm); resume with the plan "
                    "that started the run, or start a new session")


def _xyz(record: dict) -> str:
    """``150, 120, -150``: the commanded position of a reading or stop, for messages."""
    return ", ".join(f"{v:g}" if isinstance(v := record.get(k), int | float) else "?"
                     for k in ("x", "y", "z"))


UNCONFIRMED_SHOWN = 5
"""Stop keys listed in the question about skips of unknown origin (the rest are counted)."""


def settle_unconfirmed_skips(journal, records: list[dict], screen: Screen, yes: bool) -> None:
    """Ask the technician about skipped stops whose journal does not say who skipped them.

    Journals of volmap before the ``defer`` event recorded the unattended policy's "pass this
    stop over" as a ``skip``, final on resume like a technician's (app/journal.py,
    :func:`~app.journal.unconfirmed_skips`). An attended resume asks once: ``y`` measures them in
    this run (a ``reopen`` event per stop), ``n`` keeps them skipped, now as the technician's
    decision (a ``skip`` event with ``by``), so that no later resume asks again. A skip at a
    station the run has left is not offered: measuring it would journal a new placement of the
    tracker as that station; it stays skipped (``by`` "station_finished"). An unattended
    resume (``--yes``) keeps them skipped and says so: nobody is there to judge whether a stop
    was left out on purpose (a clamp in the way), and the machine must not go there unasked.
    """
    from app.cli.damaged import finished_stations
    from app.journal import unconfirmed_skips

    keys = unconfirmed_skips(records)
    finished = finished_stations(records)
    for key in [k for k in keys if k.split("/", 1)[0] in finished]:
        # never back to a station the run has left (review 3, finding 1): not offered
        station = key.split("/", 1)[0]
        message = (f"stop {key}, skipped in an earlier run, stays skipped: station {station} is "
                   f"finished ({finished[station]}); a new placement of the tracker would be "
                   "another station")
        journal.append({"type": "event", "kind": "skip", "key": key, "by": "station_finished",
                        "message": message})
        screen.echo(f"note: {message}")
    keys = [k for k in keys if k.split("/", 1)[0] not in finished]
    if not keys:
        return
    shown = ", ".join(keys[:UNCONFIRMED_SHOWN]) + (
        f" and {len(keys) - UNCONFIRMED_SHOWN} more" if len(keys) > UNCONFIRMED_SHOWN else "")
    what = (f"{_plural(len(keys), 'stop')} ({shown}) skipped in an earlier run; the journal does "
            "not say whether the technician or the unattended policy skipped them")
    if yes:
        screen.echo(f"note: {what}: they stay skipped (resume without --yes to be asked)")
        return
    from drivers.manual_tracker import OperatorAbort

    screen.discard_typeahead()
    while True:
        try:
            answer = screen.ask(f"{what}. Measure them in this run? [y/n]: ").strip().lower()
        except OperatorAbort:
            raise RunError("--resume: no answer about the skipped stops (input ended); "
                           "nothing was measured or changed") from None
        if answer in ("y", "yes", "n", "no"):
            break
        screen.echo("type y to measure them now, n to keep them skipped for good")
    for key in keys:
        if answer.startswith("y"):
            journal.append({"type": "event", "kind": "reopen", "key": key, "message":
                            f"stop {key}, skipped in an earlier run, measured again (the "
                            "technician's choice at resume)"})
        else:
            journal.append({"type": "event", "kind": "skip", "key": key, "by": "technician",
                            "message": f"stop {key} stays skipped (the technician's choice "
                            "at resume)"})


def _planned(plan, ids) -> int:
    """The stops the plan has for these stations."""
    from procedures.calibration import calibration

    return sum(m.command == "measure" for m in calibration(plan, ids))


def _left(plan, ids, records: list[dict]) -> int:
    """Planned stops with neither a reading nor a technician's skip in the journal."""
    from app.journal import completed_keys
    from procedures.calibration import calibration

    done = completed_keys(records)
    return sum(m.command == "measure" and m.key not in done for m in calibration(plan, ids))


def _completion(plan, ids, records: list[dict]) -> tuple[str, str]:
    """("finished", "") or ("incomplete", why) for a run that reached the plan's end."""
    left = _left(plan, ids, records)
    if left:
        return "incomplete", (f"{left} planned stop(s) not measured (deferred after faults); "
                              "--resume measures them")
    if not any(r.get("type") == "reading" for r in records):
        return "incomplete", "no reading was taken"
    return "finished", ""


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP during a run: handled as Ctrl-C is (the machine is stopped)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def interrupt_name(exc: BaseException) -> str:
    """"Ctrl-C", or the signal's name (SIGTERM, SIGHUP) that ended the run."""
    import signal

    if isinstance(exc, Terminated):
        return signal.Signals(exc.signum).name
    return "Ctrl-C"


def speaks_simulator(tracker) -> bool:
    """True if ``tracker`` is volmap's simulated tracker: it answers ``SIM:CLOCK?`` (a real
    tracker answers ERR 30, unknown command; docs/tracker-protocol.md)."""
    from drivers.base import DriverError

    query = getattr(tracker, "query", None)
    if query is None:
        return False
    try:
        query("SIM:CLOCK?")
    except (DriverError, ValueError):
        return False
    return True


def stop_machine(machine) -> str:
    """Stop the machine after an interruption, best effort; what happened, for the journal.

    The interrupted exchange may have left the link mid-transaction, so a failed stop is tried
    once more on a fresh connection. Stopping a machine that stands still is harmless."""
    try:
        machine.stop()
        return "machine stop sent"
    except Exception as first:  # the link or the driver: try once more on a new connection
        try:
            _close(machine)
            machine.connect()
            machine.stop()
            return "machine stop sent (on a new connection)"
        except Exception as exc:
            return (f"the machine stop could not be sent ({type(first).__name__}: {first}; "
                    f"then {type(exc).__name__}: {exc}): check the machine")


@contextmanager
def terminate_as_interrupt():
    """Within: SIGTERM and SIGHUP raise :class:`Terminated` in the main thread, so a run ended
    by a service manager or a closed terminal stops the machine as Ctrl-C does; the previous
    handlers are restored afterwards."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_terminated(signum, frame):
        raise Terminated(signum)

    previous = {sig: signal.signal(sig, raise_terminated)
                for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _close(*devices) -> None:
    for device in devices:
        try:
            device.close()
        except Exception:  # closing must not hide what happened
            pass


@click.command("run")
@click.argument("plan_path", metavar="PLAN", type=click.Path(path_type=Path))
@click.option("--machine", "machine_url", required=True,
              help="modbus://HOST:PORT, linuxcnc:// (the LinuxCNC on this computer) or manual.")
@click.option("--tracker", "tracker_url", required=True,
              help="socket://HOST:PORT, a serial device, rfc2217://… or manual.")
@click.option("--session", "session", required=True, type=click.Path(path_type=Path),
              help="Session file (HDF5); its journal is SESSION.journal.")
@click.option("--resume", is_flag=True, help="Continue an interrupted run of SESSION.")
@click.option("--drop-damaged", is_flag=True,
              help="With --resume: drop the journal's damaged lines (their bytes are kept: a "
              "copy beside the journal, an event naming them) and measure their stops again.")
@click.option("--yes", is_flag=True,
              help="Unattended: no prompts; against volmap sim the tracker is placed by the "
              "simulator.")
@click.option("--operator", default=None, help="Technician's name (kept in the session).")
@click.option("--force", is_flag=True, help="Start over, replacing an existing SESSION.")
@click.option("--compensation", type=click.Choice(["on", "off"]), default=None,
              help="Whether the controller's own compensation is active during the run (kept "
              "in the session: the report says which machine it judges; default: not "
              "recorded).")
@click.option("--dry-run", is_flag=True,
              help="Summarize the steps and check every move against the travel; no hardware.")
@click.option("--json", "as_json", is_flag=True, help="With --dry-run: the summary as JSON.")
@click.option("--stations", "stations_text", default=None, metavar="ID,ID,...",
              help="Station ids, for a plan that names no [[stations]].")
@click.option("--move-timeout", type=DECIMAL, default=None, metavar="S",
              help="Longest one move may take before it is stopped, s (default: the machine "
              f"file's move_timeout, else {DEFAULT_MOVE_TIMEOUT_S:g}).")
def run_command(plan_path: Path, machine_url: str, tracker_url: str, session: Path,
                resume: bool, yes: bool, operator: str | None, force: bool,
                dry_run: bool, stations_text: str | None, move_timeout: float | None,
                as_json: bool = False, compensation: str | None = None,
                drop_damaged: bool = False) -> None:
    """Run the guided calibration of PLAN, journaling every reading into SESSION.

    Exit status: 0 every planned stop measured (or skipped by the technician); 1 aborted
    (the reason on standard error); 3 the plan's end reached with stops left to measure
    (--resume measures them) or no reading at all; 130 interrupted (Ctrl-C, SIGTERM, SIGHUP:
    the machine is told to stop, the session holds every reading; --resume continues); 2 bad
    input.
    """
    from rich.console import Console

    console = Console(stderr=True)
    stations = parse_stations(stations_text)
    if move_timeout is not None and not (math.isfinite(move_timeout) and move_timeout > 0):
        raise RunError(f"--move-timeout: must be a positive number of seconds, not {move_timeout}")
    if as_json and not dry_run:
        raise RunError("--json: only with --dry-run")
    if operator is not None:  # it reaches the journal, the session, the report and CSV headers
        from app.textcheck import check_text

        check_text(operator, "--operator")
        if not operator.strip() or len(operator) > MAX_OPERATOR:
            raise RunError(f"--operator: a name of 1 to {MAX_OPERATOR} characters, not "
                           f"{len(operator)}")
    if dry_run:
        summary = dry_run_summary(plan_path, stations)
        click.echo(json.dumps(summary, indent=2) if as_json else dry_run_text(summary))
        return
    if resume and force:
        raise RunError("--resume and --force exclude each other")
    if drop_damaged and not resume:
        raise RunError("--drop-damaged: only with --resume (it drops damaged lines of the "
                       "journal of a run to continue)")
    from app.lock import session_lock

    with session_lock(session), terminate_as_interrupt():  # one writer per session
        summary = execute(plan_path, machine_url, tracker_url, session, resume=resume,
                          yes=yes, operator=operator, force=force, console=console,
                          stations=stations, move_timeout=move_timeout,
                          compensation=compensation, drop_damaged=drop_damaged)
    click.echo(f"volmap run: {finished_text(summary)}")
    for note in summary.get("thin_points", ()):  # points solve and map leave out (review 4, #2)
        click.echo(f"volmap run: warning: {note}", err=True)
    if summary["reason"]:
        click.echo(f"volmap run: {summary['status']}: {summary['reason']}", err=True)
    if summary["status"] == "interrupted":
        import shlex

        again = " ".join(shlex.quote(str(a)) for a in (
            plan_path, "--machine", machine_url, "--tracker", tracker_url, "--session",
            session, "--resume"))
        click.echo(f"volmap run: every reading is in {session}; `volmap run {again}` "
                   "continues", err=True)
        raise SystemExit(EXIT_INTERRUPTED)
    if summary["status"] == "incomplete":
        raise SystemExit(EXIT_INCOMPLETE)
    if summary["status"] != "finished":
        raise SystemExit(EXIT_ABORTED)


def dry_run_text(summary: dict) -> str:
    """The dry run for people: stops, stations, every command counted, the envelope."""
    lo, hi = summary["envelope_mm"]["min"], summary["envelope_mm"]["max"]
    counts = ", ".join(f"{n} {c}" for c, n in summary["counts"].items())
    env = "  ".join(f"{a} {a0:g}..{a1:g}" for a, a0, a1 in zip("XYZ", lo, hi, strict=True))
    return (f"dry run: {summary['stops']} stops at {summary['stations']} stations "
            f"({summary['messages']} steps: {counts})\n"
            f"  moves within X Y Z mm: {env}; all inside the travel\n"
            "  (--json for the summary as JSON)")


def dry_run_summary(plan_path: Path, stations: list[str] | None = None) -> dict:
    """Every message the run would execute, counted, with the envelope of the moves checked
    against the machine's travel (the plan loader already refuses targets outside it)."""
    from procedures.calibration import calibration, summarize
    from procedures.plan import load_plan

    plan = load_plan(plan_path)
    ids = run_stations(plan, list(stations or []))
    outside: list[dict] = []

    def checked(messages):  # one streaming pass: a plan of MAX_STOPS stops fits in memory
        for m in messages:
            if m.command == "move" and plan.machine.outside_travel(
                    (m.args["x"], m.args["y"], m.args["z"])):
                outside.append(m.args)
            yield m

    summary = summarize(checked(calibration(plan, ids)))
    summary["outside_travel"] = len(outside)
    summary["travel_mm"] = {a: list(v) for a, v in plan.machine.travel.items()}
    if outside:
        raise RunError(f"{plan_path}: {len(outside)} moves outside the travel, e.g. {outside[0]}")
    return summary


def _fmt_um(mm: float) -> str:
    return "n/a" if mm is None or not math.isfinite(mm) else f"{mm * 1e3:.2f} µm"


def _elapsed(t0: float) -> str:
    return f"{time.monotonic() - t0:.1f} s"


__all__ = ["InputError", "run_command"]
