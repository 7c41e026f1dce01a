"""The session file's durable operations, in order (app/session.py ``atomic_write``).

As in tests/test_journal_durability.py, a SIGKILL test cannot see a missing fsync (the page cache
survives the process), so the system calls are recorded: ``os.open``/``fsync``/``close`` with the
path the descriptor was opened on, and the rename (``os.link``/``os.replace``) of the temporary
file. The rule (POSIX; ext4 and XFS after a power cut): a rename is durable only for data already
on disk, so the temporary ``<name>.tmp-XXXXXXXX`` is fsynced BEFORE it is renamed to the session
path (else a power cut can leave the session name on an empty or partial file), and the folder is
fsynced AFTER the rename (the new directory entry).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from app.journal import read_journal
from app.session import build_session, read_session, write_results
from tests.test_session import MACHINE, PLAN, run_journal


@pytest.fixture
def trace(monkeypatch) -> list[tuple[str, ...]]:
    """Record (operation, path[, target]) of the os calls a session write makes."""
    calls: list[tuple[str, ...]] = []
    paths: dict[int, str] = {}
    real = {name: getattr(os, name) for name in ("open", "fsync", "close", "link", "replace")}

    def opened(path, flags, mode=0o777, *, dir_fd=None):
        fd = real["open"](path, flags, mode, dir_fd=dir_fd)
        paths[fd] = str(Path(path).resolve())
        calls.append(("open", paths[fd]))
        return fd

    def on_fd(name):
        def call(fd, *args):
            calls.append((name, paths.get(fd, f"fd {fd}")))
            return real[name](fd, *args)
        return call

    def renamed(name):
        def call(src, dst, *args, **kw):
            calls.append((name, str(Path(src).resolve()), str(Path(dst).resolve())))
            return real[name](src, dst, *args, **kw)
        return call

    monkeypatch.setattr(os, "open", opened)
    for name in ("fsync", "close"):
        monkeypatch.setattr(os, name, on_fd(name))
    for name in ("link", "replace"):
        monkeypatch.setattr(os, name, renamed(name))
    return calls


def _check_order(calls: list[tuple[str, ...]], path: Path) -> None:
    target, folder = str(path.resolve()), str(path.parent.resolve())
    renames = [i for i, c in enumerate(calls) if c[0] in ("link", "replace") and c[2] == target]
    assert len(renames) == 1, calls
    rename = renames[0]
    tmp = calls[rename][1]
    assert Path(tmp).name.startswith(f"{path.name}.tmp-"), tmp
    # the temporary file's bytes are on disk before its name becomes the session's
    assert ("fsync", tmp) in calls[:rename], "the temporary session file is not fsynced " \
                                             "before its rename"
    sync = max(i for i, c in enumerate(calls[:rename]) if c == ("fsync", tmp))
    assert ("close", tmp) in calls[sync:rename]  # its descriptor is not leaked
    # the new directory entry is on disk before the write returns
    assert ("fsync", folder) in calls[rename:], "the folder is not fsynced after the rename"


def test_a_new_session_is_fsynced_before_its_rename_and_the_folder_after(
        tmp_path: Path, trace) -> None:  # fmt: skip
    jpath = tmp_path / "run.h5.journal"
    run_journal(jpath).close()
    records = read_journal(jpath)
    trace.clear()
    path = build_session(records, tmp_path / "run.h5", MACHINE, PLAN, source=jpath)
    _check_order(trace, path)
    assert len(read_session(path).observations) == 18


def test_results_replacing_a_session_are_fsynced_before_the_rename(tmp_path: Path,
                                                                   trace) -> None:
    jpath = tmp_path / "run.h5.journal"
    run_journal(jpath).close()
    path = build_session(read_journal(jpath), tmp_path / "run.h5", MACHINE, PLAN, source=jpath)
    trace.clear()
    write_results(path, "solve", {"x": [1.0, 2.0]})
    _check_order(trace, path)
    assert read_session(path).results["solve"].arrays["x"].tolist() == [1.0, 2.0]
