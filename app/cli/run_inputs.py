"""``volmap run``'s guards on its files: the session and its journal never replace an input of
the command (review 4, finding 1), ``--force`` replaces only a volmap session or journal, and
the plan and machine file the run used are journaled (text and SHA-256) so that the session is
built from them and a resume with edited files is refused (review 4, finding 3)."""

from __future__ import annotations

import json
from pathlib import Path

from app.errors import VolmapError


class RunInputError(VolmapError):
    """A session path that is an input, or ``--force`` on a file that is not a session."""


JOURNAL_PROBE_BYTES = 1 << 16
"""How much of an existing journal is read to see whether it is a volmap journal, bytes (its
header line is a few hundred bytes)."""


def is_volmap_journal(path: Path) -> bool:
    """True if ``path``'s first line is a volmap journal header (docs/session-format.md)."""
    from app.journal import FORMAT

    try:
        with open(path, "rb") as f:
            first = f.read(JOURNAL_PROBE_BYTES).split(b"\n", 1)[0]
        record = json.loads(first.decode("utf-8")).get("record", {})
    except (OSError, ValueError, AttributeError):
        return False
    return (
        isinstance(record, dict)
        and record.get("type") == "journal"
        and record.get("format") == FORMAT
    )


def is_volmap_session(path: Path) -> bool:
    """True if ``path`` is an HDF5 file with the volmap session schema attribute."""
    from app.session import SCHEMA

    try:
        with open(path, "rb") as f:
            if f.read(8) != b"\x89HDF\r\n\x1a\n":
                return False
        import h5py

        with h5py.File(path, "r") as h5:
            schema = h5.attrs.get("schema")
    except Exception:  # unreadable or not HDF5 at all: not a session
        return False
    if isinstance(schema, bytes):
        schema = schema.decode("utf-8", "replace")
    return schema == SCHEMA


def guard_session(session: Path, journal: Path, plan, *, resume: bool, force: bool) -> None:
    """Refuse a ``--session`` (or its journal) that is an input of the run, before anything is
    deleted, connected or measured.

    Parameters
    ----------
    session, journal : Path
        ``--session`` and ``SESSION.journal``.
    plan : procedures.plan.Plan
        The loaded plan: its own path and its machine file are the run's inputs.
    resume, force : bool
        ``--resume`` (the journal is read, the session rebuilt), ``--force`` (start over).

    Raises
    ------
    RunInputError
        One line: the session or journal is the plan or the machine file (never replaced, not
        even with --force); it is a folder; it exists (without --resume or --force; --force is
        suggested only for a volmap session or journal); ``--force`` on a file that is not a
        volmap session or journal.
    """
    from app.paths import same_file

    inputs = (("the plan", plan.path), ("the machine file", plan.machine_path))
    for what, path in (("--session", session), ("its journal", journal)):
        for in_what, src in inputs:
            if same_file(path, src):
                raise RunInputError(
                    f"{what} {path}: is {in_what} {src}, an input of this run, "
                    "which a run never replaces: give another --session"
                )
        if path.is_dir():
            raise RunInputError(f"{what} {path}: is a folder, not a file")
    if resume:
        return
    checks = (
        (session, is_volmap_session, "a volmap session (HDF5)"),
        (journal, is_volmap_journal, "a volmap journal"),
    )
    for path, is_ours, kind in checks:
        if not (path.exists() or path.is_symlink()):
            continue
        if not path.is_file() or (path.stat().st_size and not is_ours(path)):
            raise RunInputError(
                f"{path} exists and is not {kind}: not replaced (not even "
                "with --force); give another --session"
            )
        if not force:
            raise RunInputError(f"{path} exists: --resume continues it, --force starts over")
