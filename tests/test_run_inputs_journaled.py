"""The session holds the plan and the machine file as the run used them (review 4, finding 3):
a tolerance edited in the machine file during the run turned the report's FAIL into "pass:
conformance proven", because the session was built from the files as they were on disk at the
end. Now the run's start record holds both texts and their SHA-256; the session is built from
them, a resume with edited files is refused, and the report shows the digests. Against the
simulators (:class:`~drivers.sim.world.World`), attended on a real pseudo-terminal where the
files are edited at a prompt, i.e. mid-run at a moment the test controls.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest
from helpers_pty import Terminal

from app.journal import Journal, read_journal
from app.session import read_session
from drivers.sim.world import World
from tests.test_run import SMALL, attended_args, run_args, volmap, write_plan
from tests.test_traceability import visible


def sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@pytest.fixture
def world():
    from tests.test_run import TIME_SCALE

    w = World(time_scale=TIME_SCALE, seed=1)
    w.start()
    try:
        yield w
    finally:
        w.stop()


def test_files_edited_during_the_run_are_not_the_sessions(
    world: World, tmp_path: Path, capsys
) -> None:
    plan = write_plan(tmp_path, **SMALL)  # 2 stations × 8 stops
    machine = tmp_path / "machine.toml"
    plan_before, machine_before = plan.read_text(), machine.read_text()
    assert "volumetric_max_um" in machine_before
    session = tmp_path / "s.h5"
    term = Terminal(attended_args(world, plan, session))
    try:
        term.wait_for(r"place the tracker at station S1.*press Enter")
        term.answer("")
        term.wait_for(r"mount the reflector for offset T1.*press Enter")
        term.answer("")
        term.wait_for(r"place the tracker at station S2.*press Enter")
        # half the readings journaled: the tolerance widened, a [conditions] table added
        machine.write_text(
            re.sub(r"volumetric_max_um = [0-9.]+", "volumetric_max_um = 400.0", machine_before),
            encoding="utf-8",
        )
        plan.write_text(
            plan_before + "\n[conditions]\nmachine_temperature_c = 20.0\n"
            "machine_temperature_u_c = 0.01\n",
            encoding="utf-8",
        )
        term.answer("")
        term.wait_for(r"mount the reflector for offset T1.*press Enter")
        term.answer("")
        term.wait_for(r"volmap run: finished")
        status = term.exit_status()
    finally:
        term.close()
    assert status == 0, term.seen
    shown = " ".join(term.seen.split())
    assert (
        f"note: {plan} (SHA-256 {sha(plan_before)[:12]} at the start, "
        f"{sha(plan.read_text())[:12]} now) changed on disk during the run; the session holds "
        "the text the run started with" in shown
    ), shown
    assert f"note: {machine} (SHA-256 {sha(machine_before)[:12]} at the start" in shown, shown
    stored = read_session(session)
    assert stored.plan_text == plan_before and stored.machine_text == machine_before
    assert stored.metadata["plan_sha256"] == sha(plan_before)
    assert stored.metadata["machine_sha256"] == sha(machine_before)
    assert "plan_toml" not in stored.metadata and "machine_toml" not in stored.metadata
    start = next(r for r in read_journal(Journal.journal_path(session)) if r["type"] == "start")
    assert start["plan_toml"] == plan_before and start["machine_toml"] == machine_before
    # the report names the digests of the texts the run used
    assert volmap("report", session, "-o", tmp_path / "r.html") == 0
    capsys.readouterr()
    text = visible((tmp_path / "r.html").read_text(encoding="utf-8"))
    assert f"plan (SHA-256 of the text the run used) {sha(plan_before)}" in text
    assert f"machine file (SHA-256 of the text the run used) {sha(machine_before)}" in text


def deferred_run(world: World, folder: Path, capsys) -> tuple[Path, Path]:
    """An unattended run that aborts before its first reading (the beam breaks at every
    reading: ten stops deferred in a row); ``--resume`` continues it."""
    plan = write_plan(folder, **SMALL)
    session = folder / "s.h5"
    world.tracker.set_fault("beam_break", 1.0)
    assert volmap(*run_args(world, plan, session)) == 1
    world.tracker.set_fault("beam_break", 0.0)  # the beam path cleared
    capsys.readouterr()
    return plan, session


@pytest.mark.parametrize("edited", ["plan.toml", "machine.toml"])
def test_a_resume_with_an_edited_file_is_refused(
    world: World, tmp_path: Path, capsys, edited: str
) -> None:
    plan, session = deferred_run(world, tmp_path, capsys)
    journal = Journal.journal_path(session)
    path = tmp_path / edited
    original = path.read_text(encoding="utf-8")
    before = journal.read_bytes(), session.read_bytes()
    # an edit that moves no stop (check_same_plan compares the positions only)
    path.write_text(
        original.replace("sigma_ppm = 0.15", "sigma_ppm = 1.5")
        if edited == "plan.toml"
        else original + "\n# edited\n",
        encoding="utf-8",
    )
    assert volmap(*run_args(world, plan, session, "--resume")) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1, err
    assert f"--resume: {path} (SHA-256 {sha(original)[:12]} at the start, " in err, err
    assert (
        f"changed since the run of {journal} started: resume with the files as they were" in err
    ), err
    assert (journal.read_bytes(), session.read_bytes()) == before  # nothing measured or built
    path.write_text(original, encoding="utf-8")
    assert volmap(*run_args(world, plan, session, "--resume")) == 0
    assert read_session(session).plan_text == plan.read_text(encoding="utf-8")


def test_an_old_journal_without_the_texts_resumes_with_a_note(
    world: World, tmp_path: Path, capsys
) -> None:
    """A journal of an older volmap (no texts, no digests in its start record): resumed, the
    session taken from the files on disk, and the run says so."""
    plan, session = deferred_run(world, tmp_path, capsys)
    journal = Journal.journal_path(session)
    records = read_journal(journal)
    journal.unlink()
    old = Journal.create(journal, header=records[0].get("header"))
    for r in records[1:]:
        if r["type"] == "start":
            r = {
                k: v
                for k, v in r.items()
                if k
                not in (
                    "plan_toml",
                    "plan_sha256",
                    "machine_toml",
                    "machine_sha256",
                    "machine_file",
                )
            }
        old.append(r)
    old.close()
    assert volmap(*run_args(world, plan, session, "--resume")) == 0
    _, err = capsys.readouterr()
    assert (
        "note: the journal holds no copy of the plan and machine file (written by an older "
        "volmap): the session takes" in " ".join(err.split())
    ), err
    stored = read_session(session)
    assert stored.plan_text == plan.read_text(encoding="utf-8")
    assert "plan_sha256" not in stored.metadata
