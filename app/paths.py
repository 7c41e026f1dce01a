"""Guards on the files a command reads and writes (issue 11, rules 1 and 7).

* :func:`guard_outputs`: no output replaces an input of the same invocation (even with
  ``--force``; compared by real file identity, so symbolic and hard links count), no two
  outputs are one file, and no existing file is replaced without ``--force``.
* :func:`check_input`: an input is a regular file (a FIFO, a device or a socket would block
  or never end), named in a one-line error otherwise.

Light on purpose (no numpy): every command calls these before its heavy imports.
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

from app.durable import fsync_dir, fsync_file
from app.errors import InputError

READ_TIMEOUT_S: float | None = None
"""Set by the ``volmap`` entry point: a session read that takes longer than this (plus 2 s per
MB of file) is given up with a one-line error and exit status 2 (:func:`probe_read`). For a
library caller (None) no read is probed."""

Named = tuple[str, "str | os.PathLike[str] | None"]
"""(what, path): the flag or role of a file, for messages (e.g. ``("--out", path)``)."""


def _stat(path: Path) -> os.stat_result | None:
    try:
        return path.stat()
    except (OSError, ValueError):  # missing, a dangling link, a NUL in the name, ...
        return None


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """True if ``a`` and ``b`` are one file: the same device and inode (hard and symbolic
    links included), or, when one does not exist yet, the same resolved path."""
    pa, pb = Path(a), Path(b)
    sa, sb = _stat(pa), _stat(pb)
    if sa is not None and sb is not None:
        return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)
    try:
        return pa.resolve() == pb.resolve()
    except (OSError, RuntimeError, ValueError):
        return False


def _label(what: str, path: Path) -> str:
    return f"{what} {path}" if what else str(path)


def guard_outputs(outputs: Iterable[Named], inputs: Iterable[Named] = (), *,
                  force: bool = False, replace: bool = False) -> None:
    """Refuse outputs that would replace an input, each other, or an existing file.

    Parameters
    ----------
    outputs : iterable of (str, path or None)
        The files the command will write, each with its flag (``None`` paths are skipped).
    inputs : iterable of (str, path or None)
        The files it reads (``None`` skipped); an output that is one of them is refused even
        with ``force``.
    force : bool
        The user's ``--force``: an existing output (not an input) may be replaced.
    replace : bool
        The command replaces its own earlier output by design (documented); like ``force``.

    Raises
    ------
    InputError
        One line naming the output and the input (or the existing file).
    """
    ins = [(w, Path(p)) for w, p in inputs if p is not None]
    outs = [(w, Path(p)) for w, p in outputs if p is not None]
    for i, (what, out) in enumerate(outs):
        for in_what, src in ins:
            if same_file(out, src):
                raise InputError(f"is the input file {_label(in_what, src)}: an input is "
                                 "never overwritten (not even with --force)", _label(what, out))
        for other_what, other in outs[:i]:
            if same_file(out, other):
                raise InputError(f"is also {_label(other_what, other)}: two outputs cannot be "
                                 "one file", _label(what, out))
        if out.is_dir():
            raise InputError("is a folder, not a file", _label(what, out))
        if not (force or replace) and (out.exists() or out.is_symlink()):
            raise InputError("exists already; not overwritten (--force replaces it)",
                             _label(what, out))


def guard_folder(what: str, folder: str | os.PathLike[str], names: Iterable[str],
                 inputs: Iterable[Named] = ()) -> None:
    """Refuse writing the files ``names`` into ``folder`` if one of them is an input."""
    folder = Path(folder)
    ins = [(w, Path(p)) for w, p in inputs if p is not None]
    for in_what, src in ins:
        if same_file(folder, src):
            raise InputError(f"is the input file {_label(in_what, src)}", _label(what, folder))
        for name in names:
            if same_file(folder / name, src):
                raise InputError(f"would replace the input file {_label(in_what, src)} with its "
                                 f"{name}: an input is never overwritten", _label(what, folder))


def refuse_earlier_results(what: str, folder: str | os.PathLike[str], names: Iterable[str],
                           force: bool, keep_both: str) -> list[str]:
    """Refuse writing into ``folder`` when it holds any of ``names`` (an earlier run's results)
    unless ``force``; returns the names it holds (what ``--force`` replaces).

    ``keep_both`` ends the message: how to keep the earlier results, e.g. ``"give another
    --out"``.
    """
    folder = Path(folder)
    held = [n for n in names if (folder / n).exists() or (folder / n).is_symlink()]
    if held and not force:
        raise InputError(f"holds earlier results ({', '.join(held)}); --force replaces them, "
                         f"or {keep_both} to keep both", _label(what, folder))
    return held


def remove_stale(folder: str | os.PathLike[str], earlier: Iterable[str],
                 written: Iterable[str | os.PathLike[str]]) -> None:
    """After a ``--force`` rewrite of ``folder``: remove the earlier results the new run did
    not write (a monte_carlo.csv of an earlier ``--monte-carlo``, the stations.csv of an
    earlier ``--direct`` map), so that no file in it is of another run."""
    folder = Path(folder)
    kept = {Path(w).name for w in written}
    for name in earlier:
        if name not in kept:
            (folder / name).unlink(missing_ok=True)


def check_input(path: str | os.PathLike[str], what: str = "") -> Path:
    """``path`` as a Path if it is a regular file (or a link to one).

    Raises
    ------
    InputError
        Missing, a folder, or not a regular file (a FIFO, device or socket: reading one can
        block for ever).
    """
    p = Path(path)
    label = _label(what, p)
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        from app.lock import live_holder
        from app.textcheck import printable

        writer = printable(live_holder(p))  # a run writes it when it ends (review 3, #18)
        if writer:
            raise InputError(f"not written yet: a run is writing it ({writer}); the session "
                             "file is written when the run ends", label) from None
        raise InputError("file not found", label) from None
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise InputError(f"cannot read the file ({reason})", label) from None
    if stat.S_ISDIR(mode):
        raise InputError("is a folder, not a file", label)
    if not stat.S_ISREG(mode):
        kind = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a device"
                if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket"
                if stat.S_ISSOCK(mode) else "not a regular file")
        raise InputError(f"is {kind}, not a regular file: volmap reads regular files only",
                         label)
    return p


def publish_folder(out_dir: str | os.PathLike[str], write: Callable[[Path], list[Path]], *,
                   inputs: Iterable[Named] = (), force: bool = False,
                   refuse: tuple | None = None) -> list[Path]:
    """Write a set of files into ``out_dir`` all or nothing.

    ``write(staging)`` writes them into a hidden staging folder on ``out_dir``'s file system
    (inside it when it exists, beside it otherwise) and returns their paths; each is then
    checked (:func:`guard_folder` against ``inputs``; an existing file only with ``force``)
    and renamed into ``out_dir``, which is made only now; each file is fsynced before its
    rename and the folders after (app/durable.py). On any error nothing is left behind:
    no staging folder, no empty ``out_dir``. (Beside an existing ``out_dir`` that is a mount
    point, e.g. a USB stick's root, the rename crossed file systems: "Invalid cross-device
    link"; session 10.)

    Parameters
    ----------
    refuse : (exception class, prefix, path), optional
        Exceptions of that class from ``write`` become one-line InputErrors
        ``path: prefix: message``.
    """
    out = Path(out_dir)
    inside = out.is_dir()  # the folder's own file system (a mount point's is not its parent's)
    parent = out if inside else out.parent if str(out.parent) else Path(".")
    ins = list(inputs)
    try:
        staging = Path(tempfile.mkdtemp(prefix=".volmap-staging." if inside else f".{out.name}.",
                                        suffix=".tmp", dir=parent))
    except OSError as exc:
        raise InputError(f"cannot write the folder ({exc.strerror or exc})", str(out)) from None
    created = False
    try:
        try:
            staged = [Path(p) for p in write(staging)]
        except Exception as exc:
            if refuse is not None and isinstance(exc, refuse[0]):
                raise InputError(f"{refuse[1]}: {exc}", refuse[2]) from None
            raise
        names = [p.relative_to(staging) for p in staged]
        guard_folder("-o", out, [str(n) for n in names], ins)
        for n in names:
            if not force and (out / n).exists():
                raise InputError("exists already; not overwritten (--force replaces it)",
                                 str(out / n))
        created = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        for n in names:  # the data on the medium before any name points at them
            fsync_file(staging / n)
        written = []
        for n in names:
            (out / n).parent.mkdir(parents=True, exist_ok=True)
            os.replace(staging / n, out / n)
            written.append(out / n)
        for folder in dict.fromkeys([out, *(p.parent for p in written)]):
            fsync_dir(folder)  # the names too: a USB stick pulled after "written" holds them
        return written
    except OSError as exc:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        raise InputError(f"cannot write the folder ({exc.strerror or exc})", str(out)) from None
    except BaseException:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)



_WRITTEN_HERE: dict[str, tuple] = {}
"""Files this process wrote itself: resolved path -> (device, inode, size, mtime ns, digest of
the bytes) as they were just written (:func:`written_here`)."""


def _signature(path: str | os.PathLike[str]) -> tuple[str, tuple] | None:
    """(resolved path, (device, inode, size, mtime ns, blake2b digest of the bytes)) of a
    regular file, or None (not one, or unreadable)."""
    import hashlib

    try:  # O_NONBLOCK: a FIFO put in the file's place must not block the open
        with os.fdopen(os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)), "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode):
                return None
            digest = hashlib.file_digest(f, "blake2b").hexdigest()  # ~1 ms per MB
        return str(Path(path).resolve()), (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns,
                                           digest)
    except (OSError, ValueError, RuntimeError):
        return None


file_signature = _signature


_PROBED: dict[str, tuple] = {}
"""Files a probe of this process read to the end (:func:`probe_read`), with their signature
then: the same bytes read again the same way, so the next read of the unchanged file (the
export that reads its session for the machine file and then for the map) needs no probe."""


def written_here(path: str | os.PathLike[str]) -> None:
    """Note that this process has just written ``path`` (a session file, by HDF5, fsynced):
    :func:`probe_read` reads it without a probe for as long as it stays as it is now (the
    same file, size, modification time and bytes). A damaged file is one this process did
    not write; the demo and ``volmap run`` read back the session they wrote several times."""
    sig = _signature(path)
    if sig is not None:
        _WRITTEN_HERE[sig[0]] = sig[1]


def probe_read(path: str | os.PathLike[str], read: Callable[[], object],
               what: str = "session file") -> None:
    """Refuse a file that ``read()`` cannot finish: try it first in a forked child.

    HDF5 can loop for ever on some damaged files (a zeroed global heap), in C code that holds
    the interpreter lock, or crash; no exception or thread can stop that. The child reads with a
    time limit (:data:`READ_TIMEOUT_S` + 2 s per MB); if it does not finish or dies of a
    signal, the file is refused in one line and the caller never reads it itself. Errors the
    read raises normally are left to the caller's own read. Does nothing unless the ``volmap``
    entry point set :data:`READ_TIMEOUT_S`, where ``os.fork`` does not exist, or for a file
    this process wrote and nothing changed since (:func:`written_here`), or one a probe of
    this process read to the end and nothing changed since (:data:`_PROBED`).
    """
    import signal
    import time

    if READ_TIMEOUT_S is None or not hasattr(os, "fork"):
        return
    sig = _signature(path)
    if sig is not None and sig[1] in (_WRITTEN_HERE.get(sig[0]), _PROBED.get(sig[0])):
        return
    try:
        limit = READ_TIMEOUT_S + 2.0 * os.path.getsize(path) / 1e6
    except OSError:
        return
    pid = os.fork()
    if pid == 0:  # the child: read, report by exit status only, never return
        code = 1
        try:
            os.close(1), os.close(2)  # nothing of the child's reaches the user
            read()
            code = 0
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    deadline = time.monotonic() + limit
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            raise InputError(f"{what} is damaged: reading it did not finish in {limit:.3g} s "
                             "(HDF5 loops on a damaged heap)", str(path))
        time.sleep(0.005)
    if os.WIFSIGNALED(status):
        raise InputError(f"{what} is damaged: reading it crashes HDF5 (signal "
                         f"{os.WTERMSIG(status)})", str(path))
    if sig is not None:
        _PROBED[sig[0]] = sig[1]
