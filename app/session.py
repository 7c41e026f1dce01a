"""The HDF5 session file: machine, plan, observations, events, metadata and results.

Schema ``volmap.session`` version 1, documented in docs/session-format.md. A session is made
once, from a run's journal (:func:`build_session`) or from a measurement table
(:func:`session_from_table`, ``volmap import``); later stages add their results with
:func:`write_results`, which replaces only its own ``/results/<name>`` group. Every write is
atomic: a temporary file in the same folder, fsynced, then renamed over the target, so a crash
leaves either the old file or the new one, never a mixture. Raw observations are never changed
after the session is made.

:func:`session_to_table` turns a session into a :class:`~app.measurements.MeasurementTable`, so
the solver reads a session the way it reads a CSV; :func:`export_csv` writes that table as a CSV
that :func:`~app.measurements.read_measurements` reads back into the same frame and metadata.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import re
import secrets
import time
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from app import __version__
from app.errormap.memo import Memo
from app.errors import InputError
from app.lock import session_lock
from app.measurements import (
    ANGLE_RANGES,
    DISTANCE_MODES,
    NOMINAL_TOL,
    MeasurementTable,
)
from app.paths import check_input, file_signature, probe_read, written_here
from app.textcheck import control_character, describe

JOURNALED_TEXTS = ("plan_toml", "machine_toml")
"""Fields of a run's start record that hold the plan and machine file verbatim (they become
``/plan/toml`` and ``/machine/toml``, not metadata or an event's payload)."""
SCHEMA = "volmap.session"
SCHEMA_VERSION = 1
"""The session schema this software writes and the newest it reads."""

TABLE = ("station", "segment", "point", "x", "y", "z", "tx", "ty", "tz", "distance")
"""Measurement-table columns every session table has."""
ANGLES = ("hz", "vt")
AIR = ("temperature", "pressure", "humidity")
ACQUISITION = ("offset", "std", "samples", "time", "key")
"""Observation columns a run records beyond the measurement table."""
OBSERVATION_COLUMNS = (
    "station", "segment", "point", "offset", "x", "y", "z", "tx", "ty", "tz", "distance",
    "hz", "vt", "std", "samples", "temperature", "pressure", "humidity", "time", "key",
)  # fmt: skip
"""The datasets of ``/observations``, in the order of :attr:`Session.observations`."""
STRINGS = ("station", "segment", "point", "offset", "key")
INTEGERS = ("samples",)
UNITS = {"x": "mm", "y": "mm", "z": "mm", "tx": "mm", "ty": "mm", "tz": "mm",
         "distance": "mm", "hz": "deg", "vt": "deg", "std": "mm", "temperature": "degC",
         "pressure": "Pa", "humidity": "%RH", "time": "s since 1970-01-01 UTC"}  # fmt: skip
EVENT_COLUMNS = ("seq", "time", "type", "kind", "message", "payload")

_STR = h5py.string_dtype("utf-8")
_META_KEY = re.compile(r"[A-Za-z_][\w .-]*")  # what read_measurements takes as a metadata key
_NUMBER_FIELDS = ("x", "y", "z", "distance")
_OPTIONAL_FIELDS = ("hz", "vt", "std", "temperature", "pressure", "humidity", "time")


# -- the in-memory session ----------------------------------------------------------------------
@dataclass
class Results:
    """One ``/results/<name>`` group.

    Attributes
    ----------
    name : str
    arrays : dict
        Dataset name to ndarray (text as an object array of str, a scalar text as str); a
        subgroup as a nested dict.
    attrs : dict
        The group's attributes (str, int, float, bool or ndarray).
    """

    name: str
    arrays: dict
    attrs: dict


@dataclass
class Session:
    """A session file read by :func:`read_session`.

    Attributes
    ----------
    path : str
    schema_version : int
    created : str
        ISO 8601 UTC time the session was made.
    software : str
        The software that made it, e.g. ``"volmap 0.1.0"``.
    source : str
        What it was made from: ``"journal <path>"``, ``"csv <path>"`` or ``""``.
    observations : pandas.DataFrame
        One row per reading, columns :data:`OBSERVATION_COLUMNS`: text ``station``, ``segment``,
        ``point``, ``offset``, ``key``; float ``x`` … ``distance`` (mm), ``hz``, ``vt`` (deg),
        ``std`` (mm), ``temperature`` (°C), ``pressure`` (Pa), ``humidity`` (%RH), ``time``
        (s since the epoch), NaN where not recorded; int ``samples`` (−1: not recorded).
    extra : pandas.DataFrame
        Other columns of an imported CSV, as text, one row per observation.
    table_columns : list of str
        Column order of the measurement table (:func:`session_to_table`).
    metadata : dict of str to str
        In order (operator, machine, notes, distance, …).
    events : pandas.DataFrame
        Columns :data:`EVENT_COLUMNS`; ``payload`` is JSON text (see :meth:`event_records`).
    machine_text, machine_name, plan_text, plan_name : str
        The machine and plan TOML files verbatim ("" if none) and their names.
    results : dict of str to Results
    """

    path: str
    schema_version: int
    created: str
    software: str
    source: str
    observations: pd.DataFrame
    extra: pd.DataFrame
    table_columns: list[str]
    metadata: dict[str, str]
    events: pd.DataFrame
    machine_text: str = ""
    machine_name: str = ""
    plan_text: str = ""
    plan_name: str = ""
    results: dict[str, Results] = field(default_factory=dict)

    def event_records(self) -> list[dict]:
        """The events as dicts: seq, time, type, kind, message and the payload's fields."""
        out = []
        for row in self.events.itertuples(index=False):
            record = {"seq": int(row.seq), "time": float(row.time), "type": row.type,
                      "kind": row.kind, "message": row.message}  # fmt: skip
            record |= json.loads(row.payload or "{}")
            out.append(record)
        return out

    def table(self) -> MeasurementTable:
        """The observations as a measurement table (:func:`session_to_table`)."""
        return session_to_table(self)


# -- writing ------------------------------------------------------------------------------------
def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def _iso(epoch: float | None) -> str:
    if epoch is None or not math.isfinite(epoch):
        return ""
    return datetime.fromtimestamp(epoch, UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def _exists(path: Path) -> InputError:
    return InputError("exists already; not overwritten (--force replaces it)", str(path))


def _fsync_path(path: Path, directory: bool = False) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        if directory:
            return  # some platforms cannot open a directory
        raise
    try:
        os.fsync(fd)
    except OSError:
        if not directory:
            raise
    finally:
        os.close(fd)


def _publish(tmp: Path, path: Path, overwrite: bool) -> None:
    """Rename ``tmp`` to ``path``; without ``overwrite`` never replace an existing file."""
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # fails if path exists: no window between check and rename
    except FileExistsError:
        raise _exists(path) from None
    except OSError:  # no hard links here
        if path.exists():
            raise _exists(path) from None
        os.replace(tmp, path)
        return
    tmp.unlink()


def _reason(exc: BaseException) -> str:
    """The short reason of an OSError, also of h5py's long ones."""
    text = str(exc)
    found = re.search(r"error message = '([^']*)'", text)
    if found:
        return found.group(1)
    if getattr(exc, "strerror", None):
        return exc.strerror
    return text.splitlines()[0] if text else type(exc).__name__


def _discard(tmp: Path) -> None:
    """Remove a temporary file if it is there; never raise (a read-only folder refuses even
    the removal of a file that was never made)."""
    try:
        tmp.unlink(missing_ok=True)
    except OSError:
        pass


def atomic_write(path: str | Path, fill: Callable[[Path], None], *, overwrite: bool) -> Path:
    """Make ``path`` atomically: ``fill(tmp)`` writes a temporary file next to it, then rename.

    The temporary file ``<name>.tmp-XXXXXXXX`` is fsynced before the rename and the folder
    after it; on any error it is removed and ``path`` is left as it was. Temporary files of
    ``path`` left by a writer that was killed are removed after a successful write.

    Raises
    ------
    InputError
        ``path`` exists and not ``overwrite``, or the file cannot be written.
    """
    path = Path(path)
    folder = path.parent
    if not overwrite and path.exists():
        raise _exists(path)
    if not folder.is_dir():
        raise InputError(f"cannot write the file (no folder {folder})", str(path))
    if path.is_dir():
        raise InputError("cannot write the file (it is a folder)", str(path))
    tmp = folder / f"{path.name}.tmp-{secrets.token_hex(4)}"
    try:
        fill(tmp)
        _fsync_path(tmp)
        _publish(tmp, path, overwrite)
    except OSError as exc:
        _discard(tmp)
        raise InputError(f"cannot write the file ({_reason(exc)})", str(path)) from None
    except RuntimeError as exc:
        _discard(tmp)
        if "errno = " in str(exc):  # HDF5 reports a failed write (ENOSPC, EIO) this way
            raise InputError(f"cannot write the file ({_reason(exc)})", str(path)) from None
        raise
    except BaseException:
        _discard(tmp)
        raise
    _fsync_path(folder if str(folder) else Path("."), directory=True)
    for stale in folder.glob(f"{path.name}.tmp-*"):  # left by a writer killed mid-write
        stale.unlink(missing_ok=True)
    return path


def _toml_name(text: str, table: str) -> str:
    """``[table] name`` of a TOML text, or "" (absent or not valid TOML)."""
    if not text:
        return ""
    try:
        name = tomllib.loads(text).get(table, {}).get("name", "")
    except (tomllib.TOMLDecodeError, AttributeError):
        return ""
    return name if isinstance(name, str) else ""


def _meta_key(key: object) -> str:
    """A metadata key as :func:`~app.measurements.read_measurements` would read it back."""
    k = re.sub(r"[^\w .-]", "_", str(key).strip().lower())
    k = re.sub(r"\s+", " ", k).strip()
    return k if _META_KEY.fullmatch(k) else "_" + k


def _meta_value(value: object) -> str:
    text = value if isinstance(value, str) else json.dumps(value, ensure_ascii=False)
    return " ".join(text.split())


def _column(group: h5py.Group, name: str, values: np.ndarray) -> None:
    n = len(values)
    opts = {"compression": "gzip", "compression_opts": 4, "chunks": True} if n else {}
    if values.dtype.kind in "OUT":
        group.create_dataset(name, data=np.asarray(values, dtype=object), dtype=_STR, **opts)
    else:
        group.create_dataset(name, data=values, shuffle=bool(n), **opts)
    if name in UNITS:
        group[name].attrs["unit"] = UNITS[name]


def _write_observations(group: h5py.Group, obs: pd.DataFrame, extra: pd.DataFrame,
                        table_columns: list[str]) -> None:  # fmt: skip
    group.attrs["count"] = len(obs)
    group.attrs["table_columns"] = json.dumps(list(table_columns))
    for name in OBSERVATION_COLUMNS:
        _column(group, name, obs[name].to_numpy())
    sub = group.create_group("extra", track_order=True)
    for name in extra.columns:
        _column(sub, name, extra[name].to_numpy(object))


def _write_events(group: h5py.Group, events: list[dict]) -> None:
    group.attrs["count"] = len(events)
    cols = {c: [e[c] for e in events] for c in EVENT_COLUMNS}
    _column(group, "seq", np.asarray(cols["seq"], dtype=np.int64))
    _column(group, "time", np.asarray(cols["time"], dtype=float))
    for name in ("type", "kind", "message", "payload"):
        _column(group, name, np.asarray(cols[name], dtype=object))
    group["time"].attrs["unit"] = UNITS["time"]


def _write_session(path: Path, *, observations: pd.DataFrame, extra: pd.DataFrame,
                   table_columns: list[str], metadata: Mapping[str, str], events: list[dict],
                   machine_text: str, plan_text: str, source: str,
                   overwrite: bool) -> Path:  # fmt: skip
    def fill(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = SCHEMA
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["created"] = _now_iso()
            f.attrs["software"] = f"volmap {__version__}"
            f.attrs["software_version"] = __version__
            f.attrs["source"] = source
            for group, text, table in (("machine", machine_text, "machine"),
                                       ("plan", plan_text, "plan")):  # fmt: skip
                g = f.create_group(group)
                g.create_dataset("toml", data=text or "", dtype=_STR)
                g.attrs["name"] = _toml_name(text or "", table)
            _write_observations(f.create_group("observations"), observations, extra,
                                table_columns)  # fmt: skip
            _write_events(f.create_group("events"), events)
            meta = f.create_group("metadata", track_order=True)
            for key, value in metadata.items():
                meta.attrs[key] = value
            f.create_group("results", track_order=True)

    with session_lock(path):
        written = atomic_write(path, fill, overwrite=overwrite)
        written_here(written)
        return written


def _event(seq: int, when: float, kind_type: str, kind: str, message: str, payload: dict) -> dict:
    return {"seq": int(seq), "time": float(when), "type": kind_type, "kind": kind,
            "message": message, "payload": json.dumps(payload, ensure_ascii=False)}  # fmt: skip


def _number(record: dict, name: str, where: str, *, required: bool, default: float) -> float:
    value = record.get(name)
    if value is None:
        if required:
            raise InputError(f"reading seq {record.get('seq')} has no '{name}'", where)
        return default
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"reading seq {record.get('seq')}: '{name}' is not a number", where)
    value = float(value)
    if required and not math.isfinite(value):
        raise InputError(f"reading seq {record.get('seq')}: '{name}' is not finite", where)
    return value


def _text(record: dict, name: str, where: str, *, required: bool, default: str = "") -> str:
    value = record.get(name)
    if value is None or value == "":
        if required:
            raise InputError(f"reading seq {record.get('seq')} has no '{name}'", where)
        return default
    if not isinstance(value, str):
        value = str(value)
    char = control_character(value)
    if char is not None:
        what = "a line break" if char in "\r\n" else f"a {describe(char)}"
        raise InputError(f"reading seq {record.get('seq')}: '{name}' has {what}", where)
    return value.strip()


def _observations_from_records(records: Iterable[dict], where: str) -> pd.DataFrame:
    """One row per reading key; a later reading of a key replaces the earlier one."""
    latest: dict[str, dict] = {}
    for r in records:
        if r.get("type") == "reading":
            key = _text(r, "key", where, required=True)
            latest.pop(key, None)
            latest[key] = r
    rows = []
    for r in latest.values():
        station = _text(r, "station", where, required=True)
        row = {"station": station, "segment": _text(r, "segment", where, required=False,
                                                    default=station),
               "point": _text(r, "point", where, required=True),
               "offset": _text(r, "offset", where, required=False),
               "key": _text(r, "key", where, required=True)}  # fmt: skip
        for name in _NUMBER_FIELDS:
            row[name] = _number(r, name, where, required=True, default=math.nan)
        for name in ("tx", "ty", "tz"):
            row[name] = _number(r, name, where, required=False, default=0.0)
        for name in _OPTIONAL_FIELDS:
            row[name] = _number(r, name, where, required=False, default=math.nan)
        samples = r.get("samples")
        row["samples"] = int(samples) if isinstance(samples, (int, float)) and samples >= 0 else -1
        rows.append(row)
    return _typed_observations(pd.DataFrame(rows, columns=list(OBSERVATION_COLUMNS)))


def _typed_observations(obs: pd.DataFrame) -> pd.DataFrame:
    out = {}
    for name in OBSERVATION_COLUMNS:
        values = obs[name].to_numpy()
        if name in STRINGS:
            out[name] = np.asarray([str(v) for v in values], dtype=object)
        elif name in INTEGERS:
            out[name] = np.asarray(values, dtype=np.int64)
        else:
            out[name] = np.asarray(values, dtype=float)
    return pd.DataFrame(out, columns=list(OBSERVATION_COLUMNS))


def _has_values(obs: pd.DataFrame, name: str) -> bool:
    values = obs[name]
    if name in STRINGS:
        return bool((values != "").any())
    if name in INTEGERS:
        return bool((values >= 0).any())
    return bool(values.notna().any())


def _default_table_columns(obs: pd.DataFrame) -> list[str]:
    cols = list(TABLE)
    if any(_has_values(obs, c) for c in ANGLES):
        cols += ANGLES
    if any(_has_values(obs, c) for c in AIR):
        cols += AIR
    cols += [c for c in ACQUISITION if c == "key" or _has_values(obs, c)]
    return cols


def _metadata(*sources: Mapping | None) -> dict[str, str]:
    meta: dict[str, str] = {}
    for source in sources:
        for key, value in (source or {}).items():
            if value is None or key in ("seq", "type", "time"):
                continue
            meta[_meta_key(key)] = _meta_value(value)
    return meta


def build_session(journal_records: Iterable[dict], out_path: str | Path, machine_text: str = "",
                  plan_text: str = "", *, metadata: Mapping | None = None,
                  overwrite: bool = False, source: str | Path | None = None) -> Path:  # fmt: skip
    """Write the session of a run from its journal records (:func:`app.journal.read_journal`).

    Observations: one row per ``reading`` key, in journal order; a later reading of a key
    replaces an earlier one (a deliberate re-measurement). Events: every other record (header,
    start, station_begin/end, event, stop) with its seq and time; ``kind`` is the record's
    ``kind`` (or a stop's ``status``), the rest of its fields go to the JSON ``payload``.
    Metadata: the journal header's ``header`` fields, then the ``start`` record's fields
    (operator, machine, plan, software, ``distance`` …; ``started`` = its time), the machine
    temperatures the run recorded (``machine_temperature_*``:
    :func:`app.machine_state.temperature_metadata`), then ``metadata``; keys lower-cased.

    Parameters
    ----------
    journal_records : iterable of dict
    out_path : str or Path
    machine_text, plan_text : str
        The machine and plan TOML files verbatim.
    metadata : mapping, optional
        Extra or overriding metadata.
    overwrite : bool
        Replace an existing ``out_path`` (resume rebuilding its own session); without it an
        existing file is refused.
    source : str or Path, optional
        The journal's path, for messages and the ``source`` attribute.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        A reading lacks its key, station, point, x, y, z or distance, or has a non-number;
        ``out_path`` exists (without ``overwrite``) or cannot be written.
    """
    records = list(journal_records)
    where = str(source) if source is not None else "journal"
    obs = _observations_from_records(records, where)
    header = records[0].get("header") if records and records[0].get("type") == "journal" else {}
    start = next((r for r in records if r.get("type") == "start"), None)
    started = {"started": _iso(start.get("time"))} if start and start.get("time") else {}
    # the plan and machine texts a run journals are the session's /plan and /machine groups
    start_fields = {k: v for k, v in (start or {}).items()
                    if k not in ("seq", "type", "time", *JOURNALED_TEXTS)}
    from app.machine_state import temperature_metadata

    meta = _metadata(header if isinstance(header, dict) else {}, start_fields, started,
                     temperature_metadata(records), metadata)  # finding 2: start, end, mean
    events = []
    for r in records:
        if r.get("type") == "reading":
            continue
        kind = r.get("kind") or r.get("status") or ""
        skip = ("seq", "time", "type", "kind", "message", *JOURNALED_TEXTS)
        payload = {k: v for k, v in r.items() if k not in skip}
        when = r.get("time")
        when = float(when) if isinstance(when, (int, float)) else math.nan
        events.append(_event(r.get("seq", -1), when, str(r.get("type")), str(kind),
                             str(r.get("message") or ""), payload))  # fmt: skip
    return _write_session(Path(out_path), observations=obs, extra=pd.DataFrame(index=obs.index),
                          table_columns=_default_table_columns(obs), metadata=meta,
                          events=events, machine_text=machine_text, plan_text=plan_text,
                          source=f"journal {source}" if source else "journal",
                          overwrite=overwrite)  # fmt: skip


def session_from_table(table: MeasurementTable, out_path: str | Path, *,
                       overwrite: bool = False, machine_text: str = "") -> Path:  # fmt: skip
    """Write a session holding a measurement table (``volmap import``).

    Observations from the table's frame (``offset`` empty, ``std``/``time`` NaN, ``samples``
    −1, ``key`` = ``station/segment/point``); other columns as text in ``/observations/extra``;
    the frame's column order in ``table_columns``; the table's metadata; one ``import`` event;
    the machine file ``machine_text`` (verbatim; "" for none, ``volmap import --machine``);
    no plan.

    Raises
    ------
    InputError
        ``out_path`` exists (without ``overwrite``) or cannot be written.
    """
    f = table.frame
    n = len(f)
    # only the measurement columns: a CSV column such as "time" or "std" is kept as text
    obs = {name: f[name] if name in f else np.full(n, math.nan)
           for name in (*TABLE, *ANGLES, *AIR)}  # fmt: skip
    obs["std"] = obs["time"] = np.full(n, math.nan)
    obs["offset"] = [""] * n
    obs["samples"] = np.full(n, -1, dtype=np.int64)
    keys = [f"{a}/{b}/{c}" for a, b, c in zip(f["station"], f["segment"], f["point"], strict=True)]
    seen: set[str] = set()
    for i, k in enumerate(keys):  # ids may hold "/": keep keys unique anyway
        while keys[i] in seen:
            keys[i] = f"{k}#{i + 1}"
        seen.add(keys[i])
    obs["key"] = keys
    observations = _typed_observations(
        pd.DataFrame({k: np.asarray(v) for k, v in obs.items()}, columns=list(OBSERVATION_COLUMNS))
    )
    known = {*TABLE, *ANGLES, *AIR, "line"}
    extra = pd.DataFrame({c: f[c].to_numpy(object) for c in f.columns if c not in known},
                         index=range(n))  # fmt: skip
    try:
        digest = hashlib.sha256(Path(table.path).read_bytes()).hexdigest()
    except OSError:
        digest = ""
    events = [_event(0, time.time(), "import", "csv",
                     f"imported {n} observations from {table.path}",
                     {"path": str(Path(table.path).resolve()), "sha256": digest})]  # fmt: skip
    meta = {_meta_key(k): _meta_value(v) for k, v in table.metadata.items()}
    return _write_session(Path(out_path), observations=observations, extra=extra,
                          table_columns=list(f.columns), metadata=meta, events=events,
                          machine_text=machine_text, plan_text="", source=f"csv {table.path}",
                          overwrite=overwrite)  # fmt: skip


# -- reading ------------------------------------------------------------------------------------
def _text_value(value) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def _open_checked(path: str | Path) -> h5py.File:
    """The session opened read-only after the schema checks."""
    where = str(path)
    p = Path(path)
    if not p.exists():
        check_input(p)  # "file not found", or the live run writing it
    if not p.is_file():
        check_input(p)  # a folder, FIFO or device, named
    try:
        is_hdf5 = h5py.is_hdf5(p)
    except OSError as exc:
        raise InputError(f"cannot read the file ({exc.strerror or exc})", where) from None
    if not is_hdf5:
        raise InputError("not an HDF5 file (a volmap session is HDF5)", where)
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise InputError(f"cannot open the HDF5 file ({_reason(exc)})", where) from None
    try:
        return _checked_schema(f, where)
    except InputError:
        f.close()
        raise
    except Exception as exc:  # a damaged root object or attribute
        f.close()
        raise _corrupt(path, exc) from None


def _checked_schema(f: h5py.File, where: str) -> h5py.File:
    schema = f.attrs.get("schema")
    if schema is None or _text_value(schema) != SCHEMA:
        f.close()
        found = "no schema attribute" if schema is None else f"schema '{_text_value(schema)}'"
        raise InputError(f"not a volmap session ({found}; expected '{SCHEMA}')", where)
    version = f.attrs.get("schema_version")
    if not isinstance(version, (int, np.integer)) or isinstance(version, (bool, np.bool_)):
        f.close()
        raise InputError(f"unknown session schema version {version!r}", where)
    if version > SCHEMA_VERSION:
        f.close()
        msg = (f"session schema version {int(version)} is newer than this volmap supports "
               f"({SCHEMA_VERSION}): upgrade volmap")  # fmt: skip
        raise InputError(msg, where)
    if version < 1:
        f.close()
        raise InputError(f"unknown session schema version {int(version)}", where)
    return f


def _dataset(group: h5py.Group, name: str, where: str) -> np.ndarray:
    if name not in group or not isinstance(group[name], h5py.Dataset):
        raise InputError(f"session is incomplete: no dataset {group.name}/{name}", where)
    ds = group[name]
    if ds.dtype.kind in "OS":
        return np.asarray(ds.asstr()[()], dtype=object)
    return ds[()]


def _scalar_text(group: h5py.Group, name: str) -> str:
    item = group.get(name)
    if not isinstance(item, h5py.Dataset) or item.shape != () or item.dtype.kind not in "OS":
        return ""
    return item.asstr()[()]


def _group(f: h5py.File, name: str, where: str) -> h5py.Group:
    if name not in f or not isinstance(f[name], h5py.Group):
        raise InputError(f"session is incomplete: no group /{name}", where)
    return f[name]


def _attr_value(value):
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "OS":
            return np.asarray([_text_value(v) for v in value.ravel()], dtype=object).reshape(
                value.shape
            )
        return value
    if isinstance(value, np.generic):
        return value.item()
    return value


def _read_tree(group: h5py.Group) -> dict:
    out = {}
    for name, item in group.items():
        if isinstance(item, h5py.Group):
            out[name] = _read_tree(item)
        elif item.shape == ():
            value = item.asstr()[()] if item.dtype.kind in "OS" else item[()]
            out[name] = _attr_value(value)
        elif item.dtype.kind in "OS":
            out[name] = np.asarray(item.asstr()[()], dtype=object)
        else:
            out[name] = item[()]
    return out


def read_session(path: str | Path) -> Session:
    """Read a session file.

    Raises
    ------
    InputError
        Not a file, not HDF5, not a volmap session (schema name), a schema version newer than
        this software supports or unknown, or a missing part; the message names the file.
    """
    sig = file_signature(path)

    def read() -> Session:
        try:
            probe_read(path, lambda: _read_session(path))  # a read that never ends: refused
            return _read_session(path)
        except InputError:
            raise
        except Exception as exc:  # h5py, numpy and KeyError alike: a damaged file
            raise _corrupt(path, exc) from None

    if sig is None:  # not a regular file: read (and refused) as it is
        return read()
    return _SESSIONS.get((str(path), sig), read)


_SESSIONS = Memo(size=2)
"""Sessions this process read, by the path as given and the file's signature (resolved path,
device, inode, size, modification time and a digest of its bytes, :func:`app.paths.
file_signature`): a file read again unchanged (the demo reads its session 17 times: the map,
the five exports' provenance, the report, the verdict) is handed out as a deep copy of the
first read instead of HDF5 reading it again; a changed byte, size or time is a new key, a
read that raised is not kept. ``VOLMAP_NO_MEMO=1`` keeps nothing (app/errormap/memo.py)."""


def _corrupt(path: str | Path, exc: BaseException) -> InputError:
    """The one-line refusal of a session file that HDF5 cannot read back."""
    text = str(exc).strip()
    reason = _reason(exc) if isinstance(exc, OSError) else text.splitlines()[0] if text else ""
    detail = f"{type(exc).__name__}: {reason}" if reason else type(exc).__name__
    return InputError(f"session file is damaged and cannot be read ({detail[:160]})", str(path))


def _read_session(path: str | Path) -> Session:
    where = str(path)
    with _open_checked(path) as f:
        machine, plan = _group(f, "machine", where), _group(f, "plan", where)
        og = _group(f, "observations", where)
        columns = {name: _dataset(og, name, where) for name in OBSERVATION_COLUMNS}
        lengths = {len(v) for v in columns.values()}
        extra_group = og.get("extra")
        extra = {}
        if isinstance(extra_group, h5py.Group):
            extra = {name: _dataset(extra_group, name, where) for name in extra_group}
        lengths |= {len(v) for v in extra.values()}
        if len(lengths) > 1:
            raise InputError("session is corrupt: observation columns differ in length", where)
        n = lengths.pop() if lengths else 0
        observations = _typed_observations(pd.DataFrame(columns))
        eg = _group(f, "events", where)
        events = pd.DataFrame({name: _dataset(eg, name, where) for name in EVENT_COLUMNS})
        events["seq"] = events["seq"].astype(np.int64)
        events["time"] = events["time"].astype(float)
        meta = {str(k): _text_value(v) for k, v in _group(f, "metadata", where).attrs.items()}
        try:
            table_columns = json.loads(_text_value(og.attrs.get("table_columns", "null")))
        except json.JSONDecodeError:
            table_columns = None
        results = {}
        if "results" in f:
            for name, g in f["results"].items():
                if isinstance(g, h5py.Group):
                    attrs = {k: _attr_value(v) for k, v in g.attrs.items()}
                    results[name] = Results(name, _read_tree(g), attrs)
        a = f.attrs
        return Session(
            path=where,
            schema_version=int(a["schema_version"]),
            created=_text_value(a.get("created", "")),
            software=_text_value(a.get("software", "")),
            source=_text_value(a.get("source", "")),
            observations=observations,
            extra=pd.DataFrame(extra, index=range(n)),
            table_columns=list(table_columns) if table_columns else
            _default_table_columns(observations),
            metadata=meta,
            events=events,
            machine_text=_scalar_text(machine, "toml"),
            machine_name=_text_value(machine.attrs.get("name", "")),
            plan_text=_scalar_text(plan, "toml"),
            plan_name=_text_value(plan.attrs.get("name", "")),
            results=results,
        )  # fmt: skip


# -- results ------------------------------------------------------------------------------------
def _check_name(name: str, what: str) -> None:
    if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
        raise ValueError(f"{what} name must be a non-empty text without '/', not {name!r}")


def _write_tree(group: h5py.Group, arrays: Mapping) -> None:
    for name, value in arrays.items():
        _check_name(name, "result")
        if isinstance(value, Mapping):
            _write_tree(group.create_group(name, track_order=True), value)
            continue
        if isinstance(value, str):
            group.create_dataset(name, data=value, dtype=_STR)
            continue
        arr = np.asarray(value)
        opts = {"compression": "gzip", "compression_opts": 4} if arr.size >= 1024 else {}
        if arr.dtype.kind in "OUS":
            group.create_dataset(name, data=arr.astype(object), dtype=_STR, **opts)
        elif arr.dtype.kind in "biuf":
            group.create_dataset(name, data=arr, **opts)
        else:
            raise ValueError(f"result '{name}': cannot store values of type {arr.dtype}")


def _attr(value):
    if value is None or isinstance(value, Mapping):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        arr = np.asarray(value)
        return arr.astype(object) if arr.dtype.kind in "OUS" else arr
    return value


def write_results(session: Session | str | Path, name: str, arrays: Mapping,
                  attrs: Mapping | None = None) -> Path:  # fmt: skip
    """Store a stage's results in ``/results/<name>``, replacing only that group.

    The file is rewritten atomically: every other group (``/observations`` included) is copied
    unchanged, byte for byte in its data, into the new file.

    Parameters
    ----------
    session : Session, str or Path
    name : str
        The results group, e.g. ``"solve"``.
    arrays : mapping
        Dataset name to array-like (numbers, bools, text) or str; a mapping makes a subgroup.
    attrs : mapping, optional
        Group attributes: str, numbers, bools, lists; a dict or None is stored as JSON text.
        ``written`` (ISO time) and ``software`` are added.

    Raises
    ------
    InputError
        As :func:`read_session` for the file; or it cannot be written.
    ValueError
        A bad group or dataset name, or a value that cannot be stored.
    """
    _check_name(name, "results")
    path = Path(session.path if isinstance(session, Session) else session)
    with session_lock(path):
        return _write_results(path, name, arrays, attrs)


def _write_results(path: Path, name: str, arrays: Mapping, attrs: Mapping | None) -> Path:
    """:func:`write_results` with the session's write lock held."""
    read_session(path)  # the whole file readable: a damaged one is refused in one line

    def fill(tmp: Path) -> None:
        with h5py.File(path, "r") as src, h5py.File(tmp, "w") as dst:
            for key, value in src.attrs.items():
                dst.attrs[key] = value
            dst.attrs["modified"] = _now_iso()
            for key in src:
                if key != "results":
                    src.copy(src[key], dst, name=key)
            results = dst.create_group("results", track_order=True)
            for key in src.get("results", {}):
                if key != name:
                    src.copy(src["results"][key], results, name=key)
            group = results.create_group(name, track_order=True)
            _write_tree(group, arrays)
            for key, value in (attrs or {}).items():
                group.attrs[str(key)] = _attr(value)
            group.attrs["written"] = _now_iso()
            group.attrs["software"] = f"volmap {__version__}"

    written = atomic_write(path, fill, overwrite=True)
    written_here(written)
    return written


# -- the measurement table ----------------------------------------------------------------------
def _cells(values: np.ndarray, name: str) -> np.ndarray:
    """A native acquisition column as the text a CSV would hold ("" where not recorded)."""
    if name in STRINGS:
        return np.asarray(values, dtype=object)
    if name in INTEGERS:
        return np.asarray([str(v) if v >= 0 else "" for v in values.tolist()], dtype=object)
    return np.asarray([repr(v) if v == v else "" for v in values.tolist()], dtype=object)


def _fail(message: str, where: str, row: int, column: str) -> InputError:
    return InputError(message, where, row + 1, column)


def _check_frame(frame: pd.DataFrame, where: str) -> None:
    """The checks read_measurements makes on a table, for a session's rows (line = row)."""
    for name in ("station", "point"):
        empty = (frame[name] == "").to_numpy()
        if empty.any():
            raise _fail(f"empty {name} id", where, int(np.flatnonzero(empty)[0]), name)
    for name in ("x", "y", "z", "tx", "ty", "tz", "distance"):
        bad = ~np.isfinite(frame[name].to_numpy(float))
        if bad.any():
            raise _fail(f"'{name}' is not a finite number", where, int(np.flatnonzero(bad)[0]),
                        name)  # fmt: skip
    if "hz" in frame and "vt" in frame:
        hz, vt = frame["hz"].to_numpy(float), frame["vt"].to_numpy(float)
        odd = np.isnan(hz) != np.isnan(vt)
        if odd.any():
            i = int(np.flatnonzero(odd)[0])
            col = "vt" if np.isnan(vt[i]) else "hz"
            raise _fail("'hz' and 'vt' must be given together", where, i, col)
        for name, (low, high) in ANGLE_RANGES.items():
            values = frame[name].to_numpy(float)
            out = np.flatnonzero((values < low) | (values > high))
            if len(out):
                i = int(out[0])
                msg = f"{name} = {float(values[i])} degrees is outside [{low:g}, {high:g}]"
                raise _fail(msg, where, i, name)
    key = ["station", "segment", "point"]
    dup = frame.duplicated(key).to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        st, seg, pt = (frame[k].iat[i] for k in key)
        msg = (f"point '{pt}' is observed twice from station '{st}' segment '{seg}' (a point id "
               "names one nominal reflector position: include the offset or repeat in it)")
        raise _fail(msg, where, i, "point")
    cols = ["x", "y", "z", "tx", "ty", "tz"]
    codes = pd.factorize(frame["point"])[0]
    first = np.unique(codes, return_index=True)[1][codes]
    values = frame[cols].to_numpy(float)
    differs = np.abs(values - values[first]) > NOMINAL_TOL
    if differs.any():
        i = int(np.flatnonzero(differs.any(axis=1))[0])
        c = int(np.flatnonzero(differs[i])[0])
        msg = (f"point '{frame['point'].iat[i]}' has {cols[c]} = {float(values[i, c])} here but "
               f"{float(values[first[i], c])} in row {int(first[i]) + 1}")
        raise _fail(msg, where, i, cols[c])


def session_to_table(session: Session | str | Path) -> MeasurementTable:
    """The session's observations as a measurement table, for the solver and the CSV export.

    The frame has the columns of ``table_columns`` in that order (``line`` last if it is not
    among them), typed as :func:`~app.measurements.read_measurements` types them: ids and other
    columns (``/observations/extra``, and ``offset``, ``std``, ``samples``, ``time``, ``key`` of
    a run) as text, measurement columns as float. ``line`` is the 1-based row of
    ``/observations``, so messages about a row name it as "line". The same checks as for a CSV
    are made (ids, finite numbers, angle pairs and ranges, no (station, segment, point) twice,
    one nominal per point).

    Raises
    ------
    InputError
        A check fails (naming the session file, the row and the column), or the metadata
        ``distance`` is neither relative nor absolute.
    """
    s = session if isinstance(session, Session) else read_session(session)
    obs, where = s.observations, s.path
    n = len(obs)
    columns = list(s.table_columns)
    columns += [c for c in TABLE if c not in columns]
    data = {}
    for name in columns:
        if name == "line":
            data[name] = np.arange(1, n + 1, dtype=np.int64)
        elif name in s.extra.columns:
            data[name] = s.extra[name].to_numpy(object)
        elif name in (*TABLE, *ANGLES, *AIR):
            data[name] = obs[name].to_numpy(object if name in STRINGS else float)
        elif name in ACQUISITION:
            data[name] = _cells(obs[name].to_numpy(), name)
        else:
            raise InputError(f"session lists table column '{name}' but has no such data", where)
    if "line" not in data:
        data["line"] = np.arange(1, n + 1, dtype=np.int64)
    frame = pd.DataFrame(data, index=range(n))
    if n == 0:
        raise InputError("the session holds no observations", where)
    _check_frame(frame, where)
    mode = s.metadata.get("distance")
    if mode is not None:
        mode = mode.lower()
        if mode not in DISTANCE_MODES:
            msg = f"metadata 'distance' must be 'relative' or 'absolute', not '{mode}'"
            raise InputError(msg, where)
    has_angles = "hz" in frame and bool(frame["hz"].notna().any())
    return MeasurementTable(where, dict(s.metadata), frame, has_angles, mode)


def table_csv_text(table: MeasurementTable) -> str:
    """The measurement table as CSV text: ``# key: value`` lines, header, one row per reading.

    Floats are written in their shortest exact form (``repr``), so reading the text back gives
    the same numbers; NaN (an angle or air value not observed) as an empty cell.
    """
    f = table.frame
    columns = [c for c in f.columns if c != "line"]
    cells = []
    for name in columns:
        values = f[name].to_numpy()
        if values.dtype.kind == "f":
            cells.append([repr(v) if v == v else "" for v in values.tolist()])
        else:
            cells.append([str(v) for v in values.tolist()])
    buf = io.StringIO()
    for key, value in table.metadata.items():
        buf.write(f"# {_meta_key(key)}: {_meta_value(value)}\n")
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(zip(*cells, strict=True))
    return buf.getvalue()


def export_csv(session: Session | str | Path, out_path: str | Path, *,
               overwrite: bool = False) -> Path:  # fmt: skip
    """Write the session's measurement table (:func:`session_to_table`) as CSV, atomically.

    :func:`~app.measurements.read_measurements` reads the file back into the same frame (up to
    ``line``, which then counts the file's lines) and the same metadata.

    Raises
    ------
    InputError
        As :func:`session_to_table`; ``out_path`` exists (without ``overwrite``) or cannot be
        written.
    """
    text = table_csv_text(session_to_table(session))
    out = Path(out_path)
    if not overwrite and out.exists():
        raise _exists(out)

    def fill(tmp: Path) -> None:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)

    return atomic_write(out, fill, overwrite=overwrite)
