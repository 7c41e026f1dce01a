"""``volmap run --machine manual --tracker manual`` at a terminal (pexpect on a real pty).

The technician jogs the machine and types the interferometer's display. The readings are the
range changes from a tracker standing 40 mm from the plan's rough position (exact geometry), so
the plausibility check must accept them; a typo (15012.34 after a 0.3 m move) must be asked
again, ``r`` redoes the previous stop (the later reading of a key replaces the earlier one), and
``q`` at a jog prompt aborts at once.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from helpers_pty import Terminal

from app.cli.demo import MACHINE_TOML
from app.journal import Journal, read_journal
from app.session import read_session

POINTS = [(300.0, 300.0, -300.0), (600.0, 300.0, -300.0), (900.0, 500.0, -400.0),
          (900.0, 800.0, -500.0), (300.0, 800.0, -500.0)]
ROUGH = (-400.0, -300.0, -1300.0)
TRACKER = (-360.0, -300.0, -1300.0)  # where it really stands: 40 mm off
PLAN = f"""
machine = "machine.toml"
[grid]
pattern = "list"
points = {[list(p) for p in POINTS]}
[[stations]]
id = "S1"
position = {list(ROUGH)}
[measure]
samples = 1
settle_s = 0.0
"""
READING = [f"{math.dist(p, TRACKER) - math.dist(POINTS[0], TRACKER) + 10.0:.4f}"
           for p in POINTS]


def jog(term: Terminal, k: int) -> None:
    x, y, z = POINTS[k]
    term.wait_for(rf"Jog to  X {x:.3f}  Y {y:.3f}  Z {z:.3f}  mm\s+Enter = in position, "
                  r"q = abort, \? = help:")
    term.answer("")


def start_run(tmp_path: Path) -> tuple[Terminal, Path]:
    """``volmap run`` of PLAN with a manual machine and tracker on a pty; (terminal, session)."""
    (tmp_path / "machine.toml").write_text(MACHINE_TOML, encoding="utf-8")
    (tmp_path / "plan.toml").write_text(PLAN, encoding="utf-8")
    session = tmp_path / "s.h5"
    return Terminal(["run", str(tmp_path / "plan.toml"), "--machine", "manual", "--tracker",
                     "manual", "--session", str(session)]), session


def test_typed_readings_checked_redone_and_q_aborts(tmp_path: Path) -> None:
    term, session = start_run(tmp_path)
    try:
        term.wait_for(r"place the tracker at station S1")
        term.answer("")
        term.wait_for(r"machine \(scale\) temperature at the start")  # finding 2
        term.answer("20.2")
        term.wait_for(r"mount the reflector")
        term.answer("")
        term.wait_for(r"interferometer zeroed\? \[Enter/y = yes, q = abort\]")
        term.answer("")
        term.wait_for(r"Jog to")
        term.answer("?")
        term.wait_for(r"Enter: the machine is at the position shown; q: abort the run")
        term.answer("")
        term.wait_for(r"Distance reading in mm \(q = abort, \? = help\):")
        term.answer(READING[0])
        jog(term, 1)
        term.wait_for(r"Distance reading in mm \(r = redo the last reading, q = abort")
        term.answer("15012.34")  # a slip of the finger: the range cannot change by 15 m
        screen = term.wait_for(r"Distance reading in mm")
        assert re.search(r"Check the entry: 15012.3400 mm changes the distance by \+15002.\d+ mm,"
                         r"\s+but the reflector\s+moved only 300.0 mm", screen), screen
        term.answer(f"{float(READING[0]) - 100:.4f}")  # possible, but not what the move predicts
        screen = term.wait_for(r"Distance reading in mm")
        assert re.search(r"predicts \+[\d.]+ ± [\d.]+ mm", screen), screen
        term.answer(READING[1])
        jog(term, 2)
        term.wait_for(r"Distance reading in mm")
        term.answer("?")
        term.wait_for(r"r: measure the previous stop again")
        term.answer("r")  # the technician doubts the last reading: stop 2 again
        jog(term, 1)
        term.wait_for(r"Distance reading in mm")
        term.answer(f"{float(READING[1]) + 0.0001:.4f}")
        jog(term, 2)
        term.wait_for(r"Distance reading in mm")
        term.answer(READING[2])
        jog(term, 3)
        term.wait_for(r"Distance reading in mm")
        term.answer(READING[3])
        term.wait_for(r"Jog to")
        term.answer("q")  # at the jog prompt: abort at once
        term.wait_for(r"volmap run: aborted")
        status = term.exit_status()
    finally:
        term.close()
    assert status == 1, term.seen
    assert "choice [" not in term.seen  # q needs no fault menu
    records = read_journal(Journal.journal_path(session))
    assert [(r["kind"], r["message"] if r["kind"] == "choice" else r["key"]) for r in records
            if r["type"] == "event" and r.get("kind") in ("redo", "choice")] == \
        [("redo", "S1/P1-02:1"), ("choice", "abort")]
    obs = read_session(session).observations.sort_values("key")
    typed = [READING[0], f"{float(READING[1]) + 0.0001:.4f}", READING[2], READING[3]]
    assert [f"{v:.4f}" for v in obs["distance"]] == typed  # the redone reading replaced it


def test_an_empty_line_at_the_reading_asks_again_and_only_q_aborts(tmp_path: Path) -> None:
    """Finding 12: Enter means "go on" at every other prompt; at the reading prompt an Enter
    too many (two of them here) asks again with a hint, the typed reading is kept, and only
    the shown key, q, aborts."""
    term, session = start_run(tmp_path)
    try:
        for prompt, answer in ((r"place the tracker at station S1", ""),
                               (r"temperature at the start", "n"),
                               (r"mount the reflector", ""), (r"interferometer zeroed\?", "")):
            term.wait_for(prompt)
            term.answer(answer)
        jog(term, 0)
        term.wait_for(r"Distance reading in mm \(q = abort, \? = help\):")
        for _ in range(2):
            term.answer("")
            screen = term.wait_for(r"Distance reading in mm \(q = abort, \? = help\):")
            assert re.search(r"No reading typed: type the distance on the display in mm,\s+"
                             r"q = abort\.", screen), screen
        term.answer(READING[0])
        jog(term, 1)
        term.wait_for(r"Distance reading in mm \(r = redo the last reading, q = abort")
        term.answer("")
        screen = term.wait_for(r"Distance reading in mm")
        assert re.search(r"No reading typed: .* r = redo the last reading, q = abort\.",
                         " ".join(screen.split())), screen
        status = term.abort_run()
    finally:
        term.close()
    assert status == 1, term.seen
    assert "aborted: 1 reading (0 stops skipped" in " ".join(term.seen.split()), term.seen
    obs = read_session(session).observations
    assert [f"{v:.4f}" for v in obs["distance"]] == [READING[0]]
