"""``volmap run``'s guards on its files: the session and its journal never replace an input of
the command (review 4, finding 1), ``--force`` replaces only a volmap session or journal, and
the plan and machine file the run used are journaled (text and SHA-256) so that the session is
built from them and a resume with edited files is refused (review 4, finding 3)."""

from __future__ import annotations

import hashlib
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


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _read(path: Path, what: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise RunInputError(f"{what} {path}: cannot be read ({reason})") from None


def input_fields(plan) -> dict[str, str]:
    """The start record's copy of the run's inputs: the plan and the machine file verbatim,
    with their SHA-256 (hex, of the UTF-8 text) and the machine file's path."""
    plan_text = _read(plan.path, "the plan")
    machine_text = _read(plan.machine_path, "the machine file")
    return {
        "plan_toml": plan_text,
        "plan_sha256": _sha256(plan_text),
        "machine_file": str(plan.machine_path),
        "machine_toml": machine_text,
        "machine_sha256": _sha256(machine_text),
    }


def _start(records: list[dict]) -> dict:
    return next((r for r in records if r.get("type") == "start"), {})


def journaled_texts(records: list[dict]) -> tuple[str, str] | None:
    """(machine text, plan text) as the run's start record holds them, checked against their
    SHA-256; None for a journal of a volmap that did not keep them."""
    start = _start(records)
    texts = [start.get("machine_toml"), start.get("plan_toml")]
    if not all(isinstance(t, str) for t in texts):
        return None
    for text, key in zip(texts, ("machine_sha256", "plan_sha256"), strict=True):
        if start.get(key) != _sha256(text):
            raise RunInputError(
                f"the journal's start record: its copy of the "
                f"{key.split('_')[0]} file does not match its {key}"
            )
    return texts[0], texts[1]


def changed_inputs(records: list[dict], plan) -> list[str]:
    """The run's input files whose text on disk is not the one the start record holds, each as
    ``plan.toml (SHA-256 1a2b3c4d5e6f at the start, 9f8e7d6c5b4a now)``; [] for a journal
    without digests."""
    start = _start(records)
    changed = []
    for key, path in (("plan_sha256", plan.path), ("machine_sha256", plan.machine_path)):
        then = start.get(key)
        if not isinstance(then, str):
            continue
        try:
            now = _sha256(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError):
            now = "unreadable"
        if now != then:
            changed.append(f"{path} (SHA-256 {then[:12]} at the start, {now[:12]} now)")
    return changed


def check_unchanged(records: list[dict], plan, journal: Path) -> None:
    """Refuse to resume when the plan or the machine file differs from the one the run
    started with (a tolerance, sigma or [conditions] edited in between would become the
    session's without a word: review 4, finding 3)."""
    changed = changed_inputs(records, plan)
    if changed:
        raise RunInputError(
            f"--resume: {' and '.join(changed)} changed since the run of {journal} started: "
            "resume with the files as they were (the journal's start record holds their text), "
            "or start a new session"
        )


def session_texts(records: list[dict], plan, note) -> tuple[str, str]:
    """(machine text, plan text) for the session: those the run journaled; for a journal
    without them (an older volmap) the files as they are on disk now, said by ``note``."""
    texts = journaled_texts(records)
    if texts is not None:
        return texts
    note(
        "the journal holds no copy of the plan and machine file (written by an older volmap): "
        f"the session takes {plan.path} and {plan.machine_path} as they are on disk now"
    )
    return _read(plan.machine_path, "the machine file"), _read(plan.path, "the plan")
