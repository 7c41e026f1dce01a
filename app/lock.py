"""One writer per session (issue 11, rule 2).

A command that writes a session (``run`` for the whole run, ``solve``, ``map``, ``import``,
:func:`app.session.write_results`) holds an exclusive OS lock (``fcntl.flock``) on the sidecar
file ``<session>.lock`` for as long as it writes. A second writer is refused at once, in one
line naming the holder (its pid and command, which the holder writes into the lock file); it
never waits for the holder to finish and never touches the session, ``--force`` included. (A
writer that finds the lock file empty, the holder being between its lock and its name, looks
again for up to 0.1 s: it names the holder, or goes ahead if the holder was finishing.)

The lock is on a sidecar, not on the session: the session is replaced by a rename on every
write, and a lock on the old inode would not exclude a writer of the new one. The holder
removes the sidecar when it is done, while it still holds the lock, so that no refused run,
demo or finished command leaves a ``.lock`` file behind (review 2, finding 17). That is safe
because a writer, once it has the lock, checks that the path still names the file it locked
(same device and inode); if not (the holder it raced removed it, or a new one was made), it
locks again whatever the path names now. Two writers therefore never hold locks on two inodes
of one path. The OS releases the lock when the holder exits, killed or not: a killed holder's
sidecar stays, but never blocks anyone (the next holder removes it).

Within one process the lock is re-entrant: ``run`` holds it and its own session build takes it
again. Threads of one process share it (the tests' concurrency uses processes).
"""

from __future__ import annotations

import fcntl
import os
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from app.errors import VolmapError


class SessionLocked(VolmapError):
    """Another process is writing the session (exit 2)."""


_held: dict[str, list] = {}  # real path of the lock file -> [fd, depth]
_guard = threading.Lock()


def lock_path(session: str | os.PathLike[str]) -> Path:
    """The sidecar lock file of ``session``: ``<session>.lock`` beside it."""
    p = Path(session)
    return p.with_name(p.name + ".lock")


def _command() -> str:
    args = " ".join(sys.argv[1:])[:200]
    return f"volmap {args}" if args else "volmap"


def holder(session: str | os.PathLike[str]) -> str:
    """What the lock file says about its holder ("pid N: command"), or ""."""
    try:
        text = lock_path(session).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""
    return text.split("\n", 1)[0].strip()  # the first line: a longer old name's tail may follow


def live_holder(session: str | os.PathLike[str]) -> str:
    """What the lock file of ``session`` says about its holder ("pid N: command") when that
    process is alive, else "" (no sidecar, or a killed holder's). Reads the pid only: taking
    even a shared lock here could refuse a writer starting at that moment."""
    text = holder(session)
    head = text.split(":", 1)[0].split()
    if len(head) != 2 or head[0] != "pid" or not (head[1].isascii() and head[1].isdigit()):
        return ""
    try:
        os.kill(int(head[1]), 0)
    except PermissionError:  # alive, another user's
        return text
    except (ProcessLookupError, OverflowError):
        return ""
    return text


@contextmanager
def session_lock(session: str | os.PathLike[str], command: str | None = None) -> Iterator[None]:
    """Hold the write lock of ``session`` for the ``with`` block.

    Parameters
    ----------
    session : path
        The session file (it need not exist yet).
    command : str, optional
        What the holder is doing, written into the lock file for a refused writer's message
        (default: this process' command line).

    Raises
    ------
    SessionLocked
        Another process holds the lock; the message names its pid and command.
    """
    path = lock_path(session)
    key = os.path.realpath(path)
    with _guard:
        entry = _held.get(key)
        if entry is not None:
            entry[1] += 1
    if entry is not None:
        try:
            yield
        finally:
            with _guard:
                entry[1] -= 1
        return
    if not path.parent.is_dir():  # the writer itself reports the missing folder
        yield
        return
    fd = _acquire(session, path)
    if fd is None:  # a read-only folder: no writer can write
        yield
        return
    try:
        name = f"pid {os.getpid()}: {command or _command()}\n".encode()
        os.pwrite(fd, name, 0)  # over a killed holder's name, never an empty file between
        os.ftruncate(fd, len(name))
        with _guard:
            _held[key] = entry = [fd, 1]
        try:
            yield
        finally:
            with _guard:
                del _held[key]
    finally:
        try:
            if _same_file(path, fd):  # never another writer's: only the holder removes it
                os.unlink(path)
        except OSError:
            try:  # it stays: a holder's name without a holder must not
                os.ftruncate(fd, 0)
            except OSError:
                pass
        os.close(fd)  # releases the lock, after the removal


LOCK_ATTEMPTS = 100
"""Times a writer locks again when the path no longer names the file it locked (each time a
holder removed it just then); more means something else keeps replacing the file."""


UNNAMED_RETRIES = 20
UNNAMED_WAIT_S = 0.005
"""A refused writer that finds the lock file empty (the holder has locked it but not yet
written its pid, or is removing it as it finishes) looks again this many times, this far apart
(s), before it names "another process": the holder is either named or gone by then."""


def _same_file(path: Path, fd: int) -> bool:
    """True if ``path`` names the open file ``fd`` (same device and inode)."""
    try:
        named, held = os.stat(path), os.fstat(fd)
    except OSError:
        return False
    return (named.st_dev, named.st_ino) == (held.st_dev, held.st_ino)


def _acquire(session, path: Path) -> int | None:
    """The open, locked sidecar (its fd); None in a read-only folder.

    Raises
    ------
    SessionLocked
        Another process holds it, or the sidecar cannot be made.
    """
    unnamed = 0
    for _ in range(LOCK_ATTEMPTS + UNNAMED_RETRIES):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            if not os.access(path.parent, os.W_OK):
                return None
            raise SessionLocked(f"{session}: cannot make the lock file {path} "
                                f"({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            who = holder(session)
            if not who and unnamed < UNNAMED_RETRIES:
                # the holder is between its lock and its pid, or is just releasing: look again
                unnamed += 1
                time.sleep(UNNAMED_WAIT_S)
                continue
            raise SessionLocked(f"{session}: in use by {who or 'another process'}; refused "
                                "(one writer per session: wait for it to finish)") from None
        if _same_file(path, fd):
            return fd
        os.close(fd)  # removed by the holder it raced: lock what the path names now
    raise SessionLocked(f"{session}: the lock file {path} keeps being replaced; refused")
