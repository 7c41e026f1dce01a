"""One writer per session (issue 11, rule 2), with real concurrent processes.

``volmap run`` holds the session's lock (``<session>.lock``, fcntl.flock) for the whole run;
``solve``, ``map``, ``import`` and every results write take it too. A second writer is refused
at once in one line naming the holder's pid and command, exit 2, and touches nothing (``--force``
included). Runs go against the in-process simulators (:class:`drivers.sim.world.World`), as in
tests/test_run.py; every child process is killed and reaped in a ``finally``.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_run import TIME_SCALE, planned_keys, readings, write_plan

from app.cli import main
from app.journal import read_journal
from app.lock import SessionLocked, holder, lock_path, session_lock
from app.session import read_session, write_results
from drivers.sim.world import World

ROOT = Path(__file__).resolve().parents[1]
SEED000 = ROOT / "app" / "examples" / "seed000.csv"
PY = [sys.executable, "-m", "app.cli"]


def volmap(capsys, *args) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    code = info.value.code
    return (0 if code is None else int(code)), capsys.readouterr().err


def start(*args: str | Path) -> subprocess.Popen:
    return subprocess.Popen([*PY, *map(str, args)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def reap(*procs: subprocess.Popen) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.communicate()


def wait_for(predicate, timeout: float = 60.0) -> None:
    t_end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > t_end:
            raise AssertionError("timed out waiting")
        time.sleep(0.05)


def test_a_held_lock_refuses_every_writer_and_names_the_holder(tmp_path, capsys) -> None:
    session = tmp_path / "s.h5"
    assert volmap(capsys, "import", SEED000, "-o", session)[0] == 0
    before = session.read_bytes()
    child = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom app.lock import session_lock\n"
         "with session_lock(sys.argv[1], 'volmap run plan.toml (test)'):\n"
         "    print('held', flush=True)\n    time.sleep(60)\n", str(session)],
        cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "held"
        assert holder(session) == f"pid {child.pid}: volmap run plan.toml (test)"
        for args in (["import", SEED000, "-o", session, "--force"], ["solve", session]):
            code, err = volmap(capsys, *args)
            assert code == 2, err
            assert err.count("\n") == 1 and f"in use by pid {child.pid}: volmap run" in err, err
        with pytest.raises(SessionLocked, match=f"in use by pid {child.pid}"):
            write_results(session, "map", {"model_json": "{}"})  # what map stores
        assert session.read_bytes() == before
    finally:
        reap(child)
    # the OS released the lock of the killed holder: the next writer goes ahead
    assert volmap(capsys, "solve", session)[0] == 0
    assert "solve" in read_session(session).results


def _bare_holder(sidecar: Path, name_after_s: float | None) -> subprocess.Popen:
    """A process that flocks ``sidecar`` as a writer does, then writes its name after
    ``name_after_s`` seconds (never if None): the window between a holder's lock and its name."""
    return subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys, time\n"
         "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o644)\n"
         "fcntl.flock(fd, fcntl.LOCK_EX)\nprint('held', flush=True)\n"
         "if sys.argv[2] != 'never':\n    time.sleep(float(sys.argv[2]))\n"
         "    os.pwrite(fd, f'pid {os.getpid()}: volmap solve (late)\\n'.encode(), 0)\n"
         "time.sleep(60)\n", str(sidecar), "never" if name_after_s is None else str(name_after_s)],
        cwd=ROOT, stdout=subprocess.PIPE, text=True)


def test_a_writer_refused_while_the_holder_is_not_yet_named_still_names_it(tmp_path) -> None:
    """The CI failure of session 8: a writer refused in the instant between the holder's flock
    and its name read an empty lock file and said "another process". It looks again (for up to
    UNNAMED_RETRIES x UNNAMED_WAIT_S = 0.1 s) and names the holder."""
    session = tmp_path / "s.h5"
    child = _bare_holder(lock_path(session), 0.03)
    try:
        assert child.stdout.readline().strip() == "held"
        with pytest.raises(SessionLocked, match=f"in use by pid {child.pid}: volmap solve "
                                                r"\(late\); refused"):
            with session_lock(session):
                pass
    finally:
        reap(child)


def test_a_holder_that_never_names_itself_is_another_process(tmp_path) -> None:
    session = tmp_path / "s.h5"
    child = _bare_holder(lock_path(session), None)
    try:
        assert child.stdout.readline().strip() == "held"
        t0 = time.monotonic()
        with pytest.raises(SessionLocked, match=f"^{re.escape(str(session))}: in use by another "
                                                "process; refused") as info:
            with session_lock(session):
                pass
        assert time.monotonic() - t0 < 5.0  # it never waits for the holder to finish
        assert "\n" not in str(info.value)
    finally:
        reap(child)


def test_a_killed_holders_longer_name_never_shows_through(tmp_path) -> None:
    """A new holder writes its name over a killed holder's longer one and then cuts the file
    to its own length; a reader in between sees only the first line, the new holder's."""
    session = tmp_path / "s.h5"
    lock_path(session).write_text("pid 1: volmap run a-very-long-plan-name.toml --session x\n")
    with session_lock(session, "solve"):
        assert holder(session) == f"pid {os.getpid()}: solve"
        assert lock_path(session).read_text() == f"pid {os.getpid()}: solve\n"
    lock_path(session).write_text(f"pid {os.getpid()}: solve\nun run a-very-long-plan\n")
    assert holder(session) == f"pid {os.getpid()}: solve"


def test_a_finishing_holder_leaves_a_sidecar_that_is_not_its_own(tmp_path) -> None:
    """If the path no longer names the file the holder locked (another writer made a new one
    after a race), the holder must not remove it: a third writer would then lock a fresh inode
    while the second still writes (review 7 LK4)."""
    session = tmp_path / "s.h5"
    with session_lock(session, "solve"):
        lock_path(session).unlink()
        lock_path(session).write_text("pid 99999: volmap map s.h5\n")  # the other writer's
    assert lock_path(session).read_text() == "pid 99999: volmap map s.h5\n"


def test_a_live_holder_of_another_user_is_named(tmp_path, monkeypatch) -> None:
    """os.kill(pid, 0) on another user's live process raises PermissionError: alive, named
    (review 7 LK1); a pid that is gone is not."""
    import app.lock as lock

    session = tmp_path / "s.h5"
    lock_path(session).write_text("pid 4242: volmap run plan.toml\n")

    def kill(pid, sig, error):
        assert (pid, sig) == (4242, 0)
        raise error

    monkeypatch.setattr(lock.os, "kill", lambda pid, sig: kill(pid, sig, PermissionError()))
    assert lock.live_holder(session) == "pid 4242: volmap run plan.toml"
    monkeypatch.setattr(lock.os, "kill", lambda pid, sig: kill(pid, sig, ProcessLookupError()))
    assert lock.live_holder(session) == ""


def test_a_lock_file_that_cannot_be_made(tmp_path, monkeypatch) -> None:
    """In a folder nobody may write (os.access false), no lock is needed: the writer itself
    reports the folder; a lock file that cannot be made for another reason is refused in one
    line naming it (review 7 LK3; as root every folder is writable, so os.open and os.access
    stand in for the file system)."""
    import app.lock as lock

    session = tmp_path / "s.h5"
    real_open = os.open

    def refuse(path, *args, **kw):
        if str(path) == str(lock_path(session)):
            raise PermissionError(13, "Permission denied")
        return real_open(path, *args, **kw)

    monkeypatch.setattr(lock.os, "open", refuse)
    monkeypatch.setattr(lock.os, "access", lambda path, mode: False)
    with session_lock(session):
        entered = True
    assert entered
    monkeypatch.setattr(lock.os, "access", lambda path, mode: True)
    with pytest.raises(SessionLocked, match=f"^{re.escape(str(session))}: cannot make the lock "
                                            rf"file {re.escape(str(lock_path(session)))} "
                                            r"\(Permission denied\)$"):
        with session_lock(session):
            pass


def test_the_lock_is_reentrant_in_one_process_and_released_after(tmp_path) -> None:
    session = tmp_path / "s.h5"
    with session_lock(session, "outer"):
        with session_lock(session, "inner"):
            assert holder(session) == f"pid {os.getpid()}: outer"
    assert holder(session) == ""
    assert not lock_path(session).exists()  # the holder removes it (review 2, finding 17)


def test_a_writer_that_locked_a_removed_sidecar_locks_again(tmp_path, monkeypatch) -> None:
    """The race that made the sidecar permanent: writer B opens ``s.h5.lock``, holder A removes
    it and releases, B's flock then succeeds on the removed inode while writer C makes and locks
    a new one. B must notice that the path no longer names the file it locked and lock again
    (the file C would lock), so at most one writer holds a lock on what the path names."""
    import fcntl

    import app.lock as lock

    session = tmp_path / "s.h5"
    path = lock_path(session)
    real = fcntl.flock
    raced: list[int] = []

    def flock(fd, op):
        if not raced:  # A's release lands between B's open and B's flock
            raced.append(os.fstat(fd).st_ino)
            os.unlink(path)
        return real(fd, op)

    monkeypatch.setattr(lock.fcntl, "flock", flock)
    with session_lock(session, "B"):
        assert raced and path.exists()  # B made the file anew (its inode number may be reused)
        assert holder(session) == f"pid {os.getpid()}: B"
        fd = os.open(path, os.O_RDWR)  # C: what the path names now is held by B
        try:
            with pytest.raises(BlockingIOError):
                real(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        finally:
            os.close(fd)
    assert not path.exists()


def test_refused_runs_leave_no_lock_file(tmp_path, capsys) -> None:
    """Review 2, finding 17: a run refused for a bad flag or an unreachable device left
    ``x.h5.lock`` beside a session that never existed."""
    plan = write_plan(tmp_path)
    for n, args in enumerate((["--machine", "manual", "--tracker", "manual", "--stations", "S9"],
                              ["--machine", "modbus://127.0.0.1:1", "--tracker", "manual"],
                              ["--machine", "manual", "--tracker", "socket://127.0.0.1:1"])):
        session = tmp_path / f"x{n}.h5"
        code, err = volmap(capsys, "run", plan, *args, "--session", session)
        assert code == 2 and err.startswith("volmap: error: "), err
        assert "lost" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["machine.toml", "plan.toml"]


@pytest.fixture
def world():
    w = World(seed=1, time_scale=TIME_SCALE)  # tests/test_run.py's fast machine
    w.start()
    try:
        yield w
    finally:
        w.stop()


def test_a_second_run_and_run_force_are_refused_while_a_run_is_active(tmp_path, world) -> None:
    """Two ``run --resume --yes`` at once and a ``run --force`` during an active run: the
    second and third are refused in one line naming the first; the first run finishes with
    every planned reading, its journal intact and in sequence.

    Active for sure: the first run is stopped (SIGSTOP) after its third reading, holding its
    lock, until both others have been refused, then continued (SIGCONT) to its end (before
    session 9 it was kept busy by 0.1 s of real-time settle per stop, ~12 s, in the hope that
    the others were refused meanwhile)."""
    plan = write_plan(tmp_path)
    session = tmp_path / "s.h5"
    journal = Path(str(session) + ".journal")
    a = world.addresses
    common = ["run", plan, "--machine", a.machine_url, "--tracker", a.tracker_url,
              "--session", session, "--yes"]
    first = start(*common)
    others: list[subprocess.Popen] = []
    try:
        wait_for(lambda: journal.exists() and len(readings(journal)) >= 3)
        os.kill(first.pid, signal.SIGSTOP)
        others = [start(*common, "--resume"), start(*common, "--force")]
        for proc in others:
            _, err = proc.communicate(timeout=120)
            assert proc.returncode == 2, err
            assert err.count("\n") == 1 and f"in use by pid {first.pid}" in err, err
        assert first.poll() is None, "the first run ended before the others were refused"
        os.kill(first.pid, signal.SIGCONT)
        _out, err = first.communicate(timeout=300)
        assert first.returncode == 0, err
    finally:
        if first.poll() is None:
            os.kill(first.pid, signal.SIGCONT)
        reap(first, *others)
    got = [r["key"] for r in readings(journal)]
    assert sorted(got) == sorted(planned_keys(plan))  # nothing lost, nothing twice
    seqs = [r["seq"] for r in read_journal(journal)]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert len(read_session(session).observations) == len(got)


def _mapped_session(folder: Path) -> tuple[Path, Path]:
    from test_adversarial_io import seed000_machine

    folder.mkdir(parents=True, exist_ok=True)
    session = folder / "s.h5"
    with pytest.raises(SystemExit):
        main(["import", str(SEED000), "-o", str(session)])
    return session, seed000_machine(folder)


def test_solve_and_map_at_once_never_lose_a_result(tmp_path) -> None:
    """``solve S`` and ``map S`` started together, 3 trials: each succeeds or is refused in one
    line (exit 2, naming the other); every one that succeeded has its results in S."""
    for trial in range(3):
        session, machine = _mapped_session(tmp_path / f"t{trial}")
        procs = {"solve": start("solve", session), "map": start("map", session, "--machine",
                                                                machine, "--degree", "2")}
        try:
            errs = {name: p.communicate(timeout=300)[1] for name, p in procs.items()}
        finally:
            reap(*procs.values())
        outcome = {name: p.returncode for name, p in procs.items()}
        results = read_session(session).results
        for name, code in outcome.items():
            assert code in (0, 2), (name, code, errs[name])
            if code == 0:
                assert name in results, (trial, name, outcome)
            else:
                assert errs[name].count("\n") == 1 and "in use by pid" in errs[name], errs
        assert 0 in outcome.values()
        shutil.rmtree(tmp_path / f"t{trial}")
