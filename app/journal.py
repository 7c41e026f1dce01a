"""The session journal: append-only JSON lines, each durable before it is acknowledged.

While a run acquires, every reading and event goes to ``SESSION.journal`` next to the session
file; the HDF5 session is built from it (:func:`app.session.build_session`). The format is in
docs/session-format.md. Each line is one JSON object::

    {"crc":"1a2b3c4d","record":{"seq":3,"type":"reading",...}}

where ``crc`` is the CRC-32 (zlib, 8 lower-case hex digits) of the exact UTF-8 bytes of the
``record`` value as written (everything between ``"record":`` and the final ``}``). Line 1 is
the journal header (``seq`` 0, ``type`` "journal"); ``seq`` then rises by one per line.

:meth:`Journal.append` writes, flushes and ``os.fsync``\\ s before it returns: a record whose
append returned survives a crash or SIGKILL. A crash *during* an append can leave a torn last
line (partial, no newline, or garbage such as NUL bytes): :func:`read_journal` drops it and says
so; :meth:`Journal.open` cuts it off before appending again. A bad line anywhere else is
damage (a flipped bit on the disk, an editor): refused with the line number, until a resume
with ``drop_damaged`` (``volmap run --resume --drop-damaged``) keeps every intact record, copies
the damaged line's bytes into a side file and journals an event ``damaged`` naming the line and
the SHA-256 of its bytes. The damaged bytes stay where they are (the journal is never
rewritten); a reader skips a damaged line that a later ``damaged`` event names with the same
bytes, and refuses any other (review 2, finding 23).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import time
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

from app import __version__
from app.durable import fsync_dir
from app.errors import InputError

FORMAT = "volmap.journal"
VERSION = 1
_PREFIX = b'{"crc":"'
_MIDDLE = b'","record":'
_HEAD = len(_PREFIX) + 8 + len(_MIDDLE)  # bytes before the record
RECORD_TYPES = ("journal", "start", "station_begin", "station_end", "reading", "event", "stop")
"""The record types (docs/session-format.md); ``journal`` is the header line."""


DROP_HINT = ("`volmap run ... --resume --drop-damaged` keeps every intact record, copies this "
             "line's bytes aside and measures its stop again if the run is still at its "
             "station (a station it has left keeps its other readings)")
"""The way out named by the error on a damaged line (docs/session-format.md, "Damage")."""


@dataclass(frozen=True)
class DamagedLine:
    """A line in the middle of a journal that is not an intact record.

    Attributes
    ----------
    line : int
        1-based line number.
    offset : int
        Byte offset of the line's first byte in the journal.
    data : bytes
        The line's bytes, without its newline.
    index : int
        How many intact records come before it (its place in :class:`Records`).
    after_seq : int
        ``seq`` of the intact record before it.
    before_seq : int or None
        ``seq`` of the intact record after it (None: no intact record follows).
    acknowledged : bool
        A later ``damaged`` event names this line with these bytes (dropped by a resume).
    """

    line: int
    offset: int
    data: bytes
    index: int
    after_seq: int
    before_seq: int | None
    acknowledged: bool

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()

    @property
    def lost_seq(self) -> list[int]:
        """The ``seq`` numbers missing around this line: the records it (and the damaged lines
        next to it) held; empty when a line was added rather than changed."""
        if self.before_seq is None:
            return [self.after_seq + 1]
        return list(range(self.after_seq + 1, self.before_seq))


class Records(list):
    """The records of a journal (a list of dicts), and what was dropped from it.

    Attributes
    ----------
    torn : bool
        True if the last line was torn (a crash during a write) and was dropped.
    torn_line : int or None
        1-based line number of the dropped line.
    good_bytes : int
        Length of the journal up to the end of the last line that is not torn.
    damaged : list of DamagedLine
        Lines in the middle that are not intact records (acknowledged or not).
    """

    torn: bool = False
    torn_line: int | None = None
    good_bytes: int = 0

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.damaged: list[DamagedLine] = []

    @property
    def next_seq(self) -> int:
        """The ``seq`` of the next record appended."""
        return int(self[-1]["seq"]) + 1 if self else 0


def _plain(value):
    """``value`` as JSON-able Python: numpy scalars unwrapped, NaN and ±inf as None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist") and hasattr(value, "ndim"):
        return _plain(value.tolist())  # numpy scalar or array
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    raise TypeError(f"journal records hold JSON values, not {type(value).__name__}")


def _encode(record: dict) -> bytes:
    payload = json.dumps(record, ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    body = payload.encode("utf-8")
    return b"%s%08x%s%s}\n" % (_PREFIX, zlib.crc32(body), _MIDDLE, body)


def _decode(line: bytes) -> dict | None:
    """The record of one line without its newline, or None if the line is not intact."""
    if not line.startswith(_PREFIX) or line[len(_PREFIX) + 8 : _HEAD] != _MIDDLE:
        return None
    if not line.endswith(b"}") or len(line) < _HEAD + 3:
        return None
    body = line[_HEAD:-1]
    # byte for byte as written (8 lower-case hex digits): a changed letter case in the checksum
    # is a changed byte too, which the damage check must see (the chain of custody)
    if line[len(_PREFIX) : _HEAD - len(_MIDDLE)] != b"%08x" % zlib.crc32(body):
        return None
    try:
        record = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None
    return record if isinstance(record, dict) else None


def read_journal(path: str | Path, *, damaged_ok: bool = False) -> Records:
    """All intact records of a journal, in order.

    A torn last line (no newline, or a bad checksum on the last line) is dropped and reported by
    ``Records.torn``; it was never acknowledged, since :meth:`Journal.append` returns only after
    the newline is on disk. A damaged line in the middle is skipped when a later ``damaged``
    event acknowledges it (its line number and the SHA-256 of its bytes), or with
    ``damaged_ok``; ``Records.damaged`` lists them. After damaged lines ``seq`` may jump (the
    records they held), never go back.

    Raises
    ------
    InputError
        The file is missing or unreadable; a line other than the last is damaged and not
        acknowledged (without ``damaged_ok``; the message names the line and the way out), out
        of sequence or not a record; the first line is not an intact volmap journal header; the
        header's version is newer than this software reads.
    """
    where = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError("journal not found", where) from None
    except OSError as exc:
        raise InputError(f"cannot read the journal ({exc.strerror})", where) from None
    records = Records()
    pending: list[tuple[int, int, bytes]] = []  # damaged lines since the last intact record
    pos, lineno = 0, 0
    while pos < len(raw):
        lineno += 1
        end = raw.find(b"\n", pos)
        last = end < 0 or raw[end + 1 :].strip(b"\0") == b""
        line = raw[pos:] if end < 0 else raw[pos:end]
        record = None if end < 0 else _decode(line)
        if record is None:
            if last:  # torn by a crash during the write: never acknowledged
                records.torn, records.torn_line = True, lineno
                break
            if lineno == 1:
                raise InputError("the journal's header line is damaged (bad checksum or "
                                 "format): it cannot be recovered (nothing says which journal "
                                 "format and version the rest is)", where, lineno)
            pending.append((lineno, pos, line))
        else:
            _check_record(record, records.next_seq, bool(pending), where, lineno)
            records.damaged += [DamagedLine(n, at, data, len(records), records.next_seq - 1,
                                            int(record["seq"]), False)
                                for n, at, data in pending]
            pending = []
            records.append(record)
        pos = end + 1
        records.good_bytes = pos
    records.damaged += [DamagedLine(n, at, data, len(records), records.next_seq - 1, None, False)
                        for n, at, data in pending]
    _acknowledge(records, where, damaged_ok)
    return records


def _acknowledge(records: Records, where: str, damaged_ok: bool) -> None:
    """Mark the damaged lines a later ``damaged`` event names; refuse the others unless
    ``damaged_ok``."""
    named = {(r.get("line"), r.get("sha256")) for r in records
             if r.get("type") == "event" and r.get("kind") == "damaged"}
    records.damaged = [replace(d, acknowledged=(d.line, d.sha256) in named)
                       for d in records.damaged]
    bad = [d for d in records.damaged if not d.acknowledged]
    if bad and not damaged_ok:
        more = f" (and {len(bad) - 1} more damaged line(s))" if len(bad) > 1 else ""
        raise InputError(f"damaged journal line (bad checksum or format){more}: {DROP_HINT}",
                         where, bad[0].line)


def _check_record(record: dict, index: int, gap: bool, where: str, lineno: int) -> None:
    """``index``: the expected seq (after damaged lines, ``gap``, any larger one)."""
    seq = record.get("seq")
    if not isinstance(seq, int) or isinstance(seq, bool) or seq < index or (seq > index
                                                                            and not gap):
        msg = f"journal line has seq {seq!r}, expected {index} (out of sequence)"
        raise InputError(msg, where, lineno)
    kind = record.get("type")
    if seq == 0:
        if kind != "journal" or record.get("format") != FORMAT:
            raise InputError("not a volmap journal (no header line)", where, lineno)
        version = record.get("version")
        if not isinstance(version, int) or version > VERSION:
            msg = f"journal format version {version!r} is newer than this volmap reads ({VERSION})"
            raise InputError(msg, where, lineno)
    elif not isinstance(kind, str) or kind == "journal":
        raise InputError(f"journal record has no valid type ({kind!r})", where, lineno)


def completed_keys(records: list[dict], *, include_skipped: bool = True) -> set[str]:
    """Keys of the stops that a resumed run must not measure again.

    The keys of all ``reading`` records and, with ``include_skipped``, of ``event`` records of
    kind ``skip`` (a technician's skip is final, as in an uninterrupted run) that no later
    ``reopen`` event took back (:func:`unconfirmed_skips`); always those of ``not_remeasured``
    events (a damaged line's stop at a station the run had left: dropped, not measured again;
    app/cli/damaged.py::drop_finished). ``defer`` events (the unattended
    policy passed a stop over after its retries) are not done: a resumed run measures those
    stops.
    """
    keys = set()
    skipped: set[str] = set()
    for r in records:
        t, key = r.get("type"), r.get("key")
        if not isinstance(key, str):
            continue
        if t == "reading" or (t == "event" and r.get("kind") == "not_remeasured"):
            keys.add(key)
        elif t == "event" and r.get("kind") == "skip":
            skipped.add(key)
        elif t == "event" and r.get("kind") == "reopen":
            skipped.discard(key)
    return keys | skipped if include_skipped else keys


SKIP_DECIDED_BY = ("technician", "station_finished")
"""Who a ``skip`` event's ``by`` may name as having settled it: the technician, or a resume that
found the stop's station finished (app/cli/run.py, ``settle_unconfirmed_skips``)."""


def unconfirmed_skips(records: list[dict]) -> list[str]:
    """Keys of skipped stops whose journal does not say a technician skipped them.

    Before the ``defer`` event (volmap 0.1 journals of session 2) the unattended policy wrote
    ``skip`` too, after its retries, and a skip event did not say who chose it; since then every
    ``skip`` carries ``"by": "technician"``. A ``skip`` without ``by``, not taken back by a later
    ``reopen`` and with no reading of its stop, may be a stop nobody decided to leave out. In file
    order, each key once. A ``skip`` whose ``by`` is in :data:`SKIP_DECIDED_BY` settles it.
    """
    pending: dict[str, None] = {}
    for r in records:
        key = r.get("key")
        if r.get("type") != "event" or not isinstance(key, str):
            if r.get("type") == "reading" and isinstance(key, str):
                pending.pop(key, None)
            continue
        kind = r.get("kind")
        if kind == "skip":
            if r.get("by") in SKIP_DECIDED_BY:
                pending.pop(key, None)
            else:
                pending[key] = None
        elif kind == "reopen":
            pending.pop(key, None)
    return list(pending)


def used_segments(records: list[dict]) -> dict[str, int]:
    """Homes (dead-path segments) already made per station: the count of ``home`` events, or
    the highest home a reading's segment names if that is more (a ``home`` event dropped as
    damaged).

    A resumed run passes this to the engine, whose next home at a station then names a new
    segment (``S3.2``, ...): the interferometer count of the killed run is gone.
    """
    used: dict[str, int] = {}
    named: dict[str, int] = {}  # the highest home each station's readings name (S3.2: 2)
    for r in records:
        station, segment = r.get("station"), r.get("segment")
        if not isinstance(station, str):
            continue
        if r.get("type") == "event" and r.get("kind") == "home":
            used[station] = used.get(station, 0) + 1
        if r.get("type") == "reading" and isinstance(segment, str):
            n = 1 if segment == station else _home_number(station, segment)
            named[station] = max(named.get(station, 0), n)
    # a home event lost in a damaged line must not let the next home reuse its segment's name
    return {s: max(used.get(s, 0), named.get(s, 0)) for s in used.keys() | named.keys()}


def _home_number(station: str, segment: str) -> int:
    """n of segment ``station.n`` (:func:`procedures.messages.segment_id`), else 0."""
    head, _, n = segment.rpartition(".")
    return int(n) if head == station and n.isascii() and n.isdigit() else 0


_KEY = re.compile(rb'"key":"([^"\\]{1,200})"')
_TYPE = re.compile(rb'"type":"([a-z_]{1,40})"')
_KIND = re.compile(rb'"kind":"([a-z_]{1,40})"')
KEYED_EVENTS = ("interruption", "choice", "skip", "defer", "reopen", "remeasure", "redo",
                "not_remeasured")
"""Event kinds the engine journals with a stop's ``key``; the other records never carry one."""


def damaged_keys(records: list[dict], damaged: DamagedLine) -> tuple[list[str], str]:
    """The stop(s) a damaged line's record belonged to, as far as can be told, and how.

    The ``key`` still legible in its bytes (a flip elsewhere in the line leaves it):
    "legible"; none when the legible type is one that never carries a key (``station_begin``,
    a ``home`` event, ...): "keyless"; else the keys of the intact records on either side (the
    engine journals a stop's events just before its reading, one stop after the other):
    "neighbours". A flip inside the key may make it name another stop: the stops with no
    reading left are measured by any resume anyway.
    """
    found = [m.decode("utf-8", "replace") for m in _KEY.findall(damaged.data)]
    if found:
        return list(dict.fromkeys(found)), "legible"
    types = [m.decode() for m in _TYPE.findall(damaged.data)]
    kinds = [m.decode() for m in _KIND.findall(damaged.data)]
    if len(types) == 1 and types[0] in RECORD_TYPES and types[0] != "reading" and (
            types[0] != "event" or (len(kinds) == 1 and kinds[0] not in KEYED_EVENTS)):
        return [], "keyless"
    before = next((r["key"] for r in reversed(records[:damaged.index])
                   if isinstance(r.get("key"), str)), None)
    after = next((r["key"] for r in records[damaged.index:] if isinstance(r.get("key"), str)),
                 None)
    return list(dict.fromkeys(k for k in (before, after) if k is not None)), "neighbours"


def _check_recoverable(records: Records, damaged: list[DamagedLine], where: str) -> None:
    """Refuse to drop damaged lines whose lost records cannot be made good by measuring again:
    the run's start record (seq 1: plan, machine, operator, tracker identity and calibration,
    the software; the session's traceability)."""
    if not damaged or any(r.get("type") == "start" for r in records):
        return
    held = next((d for d in damaged if 1 in d.lost_seq), None)
    if held is not None:
        raise InputError("this damaged line held the run's start record (plan, operator, "
                         "tracker identity and calibration, software): without it the readings "
                         "cannot be traced, so the run cannot be recovered; keep the journal as "
                         "evidence and start a new session", where, held.line)


def _keep_copy(copy: Path, data: bytes) -> None:
    """Write ``data`` to the new file ``copy`` durably; a copy that holds it already is kept
    (an earlier drop stopped before its event), one that holds other bytes is refused."""
    try:
        fd = os.open(copy, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o444)
    except FileExistsError:
        try:
            same = copy.read_bytes() == data
        except OSError:
            same = False
        if not same:
            raise InputError("exists and does not hold the damaged line's bytes: move it "
                             "away, then resume again", str(copy)) from None
        return
    except OSError as exc:
        raise InputError(f"cannot write the copy of a damaged line ({exc.strerror})",
                         str(copy)) from None
    try:
        written = 0
        while written < len(data):
            written += os.write(fd, data[written:])
        os.fsync(fd)
    finally:
        os.close(fd)
    fsync_dir(copy.parent.resolve())


class Journal:
    """An append-only journal open for writing.

    Use :meth:`create` for a new run, :meth:`open` to resume one; then :meth:`append`.
    """

    def __init__(self, path: Path, fd: int, next_seq: int, records: Records) -> None:
        self.path = path
        self._fd = fd
        self._size = os.fstat(fd).st_size
        self.next_seq = next_seq
        self.recovered = records
        """Records already in the journal when it was opened (empty after :meth:`create`)."""
        self.dropped: list[dict] = []
        """The ``damaged`` events :meth:`open` journaled (``drop_damaged``)."""

    @property
    def torn(self) -> bool:
        """True if :meth:`open` found (and cut off) a torn last line."""
        return self.recovered.torn

    @staticmethod
    def journal_path(session: str | Path) -> Path:
        """The journal of a session file: ``SESSION.journal`` next to it."""
        p = Path(session)
        return p.with_name(p.name + ".journal")

    @classmethod
    def create(cls, path: str | Path, header: dict | None = None) -> Journal:
        """A new journal whose header line (seq 0) holds ``header``; durable on return.

        Raises
        ------
        InputError
            The file exists already (a run's journal is never overwritten) or cannot be made.
        """
        path = Path(path)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        except FileExistsError:
            msg = "journal exists already (resume the run, or remove it)"
            raise InputError(msg, str(path)) from None
        except OSError as exc:
            raise InputError(f"cannot create the journal ({exc.strerror})", str(path)) from None
        journal = cls(path, fd, 0, Records())
        head = {"format": FORMAT, "version": VERSION, "software": f"volmap {__version__}",
                "created": time.time(), "header": dict(header or {})}  # fmt: skip
        head["time"] = head["created"]
        try:
            journal._write(_plain({"seq": 0, "type": "journal", **head}))
        except BaseException:
            journal.close()
            raise
        fsync_dir(path.parent.resolve())
        return journal

    @classmethod
    def open(cls, path: str | Path, *, drop_damaged: bool = False) -> Journal:
        """Reopen a journal to resume a run, after cutting off a torn last line.

        ``recovered`` holds the records found (see :func:`completed_keys`), ``torn`` tells
        whether a torn line was dropped; appending continues with the next ``seq``.

        ``drop_damaged``: damaged lines in the middle not yet acknowledged are dropped: each
        line's bytes are copied into the side file ``JOURNAL.lineN.damaged`` (kept if it holds
        them already) and a ``damaged`` event is appended (line, byte offset and count, SHA-256,
        the side file, the ``seq`` lost, the stops the record may have belonged to:
        :func:`damaged_keys`); ``dropped`` lists those events. The journal's bytes are never
        changed. Refused (nothing written) when the lost records include the run's ``start``
        record: without it the readings cannot be traced to the plan, tracker and operator.

        Raises
        ------
        InputError
            As :func:`read_journal` (damaged lines without ``drop_damaged``); also a journal
            without an intact header, a lost start record, a side file holding other bytes.
        """
        path = Path(path)
        records = read_journal(path, damaged_ok=drop_damaged)
        if not records:
            raise InputError("journal has no intact header (the run never started)", str(path))
        new = [d for d in records.damaged if not d.acknowledged]
        _check_recoverable(records, new, str(path))
        try:
            fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        except OSError as exc:
            raise InputError(f"cannot open the journal ({exc.strerror})", str(path)) from None
        if records.torn:
            os.ftruncate(fd, records.good_bytes)
            os.fsync(fd)
        journal = cls(path, fd, records.next_seq, records)
        try:
            for damaged in new:
                journal.dropped.append(journal._drop(damaged))
            if new:
                journal._keep_lost_skips()
        except BaseException:
            journal.close()
            raise
        return journal

    def _keep_lost_skips(self) -> None:
        """A technician's ``choice`` skip whose ``skip`` event is gone (damaged) stays skipped,
        as a skip without ``by``: an attended resume asks about it, an unattended one keeps it
        (the machine is not sent where the technician chose not to go;
        :func:`unconfirmed_skips`)."""
        chosen: dict[str, int] = {}
        for r in self.recovered:
            key = r.get("key")
            if not isinstance(key, str):
                continue
            if r.get("type") == "event" and r.get("kind") == "choice" and \
                    r.get("message") == "skip":
                chosen[key] = r["seq"]
            elif r.get("type") == "reading" or (r.get("type") == "event"
                                                 and r.get("kind") in ("skip", "reopen")):
                chosen.pop(key, None)
        for key, seq in chosen.items():
            self.append({"type": "event", "kind": "skip", "key": key, "message":
                         f"stop {key}: skip chosen (seq {seq}) but its skip record is in a "
                         "damaged line: kept skipped until confirmed"})

    def _drop(self, damaged: DamagedLine) -> dict:
        """Copy a damaged line's bytes aside (durable), then journal its ``damaged`` event."""
        copy = self.path.with_name(f"{self.path.name}.line{damaged.line}.damaged")
        _keep_copy(copy, damaged.data)
        lost = damaged.lost_seq
        said = ("no record lost (a line added)" if not lost else
                f"record seq {lost[0]} lost" if len(lost) == 1 else
                f"records seq {lost[0]}..{lost[-1]} lost")
        keys, how = damaged_keys(self.recovered, damaged)
        whose = {"legible": "the stop(s) named in it",
                 "keyless": "a record of no stop",
                 "neighbours": "its stop not legible: the stops of the records around it"}[how]
        event = {"type": "event", "kind": "damaged", "line": damaged.line,
                 "offset": damaged.offset, "bytes": len(damaged.data), "sha256": damaged.sha256,
                 "copy": copy.name, "lost_seq": lost, "keys": keys, "keys_from": how,
                 "message": f"line {damaged.line} damaged, dropped ({len(damaged.data)} bytes, "
                 f"sha256 {damaged.sha256}; its bytes stay in the journal, a copy in "
                 f"{copy.name}; {said}; {whose}"
                 + (f": {', '.join(keys)}" if keys else "") + ")"}
        self.append(event)
        return event

    read = staticmethod(read_journal)

    def append(self, record: dict) -> int:
        """Write ``record`` as the next line, durable (fsync) before returning its seq.

        ``seq`` is assigned here; ``time`` (s since the epoch) is added if absent. Values must be
        JSON: str, int, float, bool, None, lists and dicts (numpy scalars are unwrapped, NaN
        becomes null).

        Raises
        ------
        ValueError
            A record without a known ``type`` string, or the journal is closed.
        OSError
            The write or fsync failed; the journal is cut back to its previous end, and the
            record is not acknowledged.
        """
        if self._fd < 0:
            raise ValueError("the journal is closed")
        kind = record.get("type")
        if not isinstance(kind, str) or kind == "journal" or not kind:
            raise ValueError(f"journal record needs a 'type' (one of {RECORD_TYPES[1:]})")
        out = {"seq": self.next_seq, "type": kind}
        out |= _plain({k: v for k, v in record.items() if k not in ("seq", "type")})
        out.setdefault("time", time.time())
        seq = self.next_seq
        self._write(out)
        return seq

    def _write(self, record: dict) -> None:
        line = _encode(record)
        try:
            written = 0
            while written < len(line):
                written += os.write(self._fd, line[written:])
            os.fsync(self._fd)
        except BaseException:
            try:  # leave no torn line behind a failed append
                os.ftruncate(self._fd, self._size)
            except OSError:
                pass
            raise
        self._size += len(line)
        self.next_seq += 1

    def close(self) -> None:
        """Close the file (appends then fail); closing twice is harmless."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
