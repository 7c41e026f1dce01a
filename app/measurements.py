"""Read the measurement table (CSV, one row per reading) and build a Network.

A row holds a distance and, optionally, the two tracker angles hz and vt of the same reading:
the Network gets one observation per value (a distance, or a distance, an hz and a vt).

The format is described in DESIGN.md, "The measurement table". Every refusal is an
:class:`~app.errors.InputError` that names the file, the 1-based file line and the column.

A file is read twice at most: first the fast way (pandas' C parser, checks on whole columns),
which only says yes or "not sure"; if not sure, the careful way (every cell as text), which is
the reference for what is accepted and the source of every message.
"""

from __future__ import annotations

import csv
import io
import re
import unicodedata
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.adjustment.network import DISTANCE, HZ, VT, Network
from app.cells import MAX_LENGTH_MM, not_a_number, too_long
from app.errors import InputError
from app.paths import check_input
from app.textcheck import check_bytes

if TYPE_CHECKING:  # pandas is imported where used: `volmap --help` and flag refusals stay fast
    import pandas as pd

REQUIRED = ("station", "point", "x", "y", "z", "distance")
OFFSETS = ("tx", "ty", "tz")
MAY_BE_EMPTY = ("hz", "vt", "temperature", "pressure", "humidity")
NOMINAL_TOL = 1e-9  # mm
DISTANCE_MODES = ("relative", "absolute")
NUMBERS = ("x", "y", "z", "distance", *OFFSETS, *MAY_BE_EMPTY)
LENGTHS = ("x", "y", "z", *OFFSETS, "distance")
"""Columns in mm, refused beyond ±MAX_LENGTH_MM (app/cells.py)."""
ANGLE_RANGES = {"hz": (-360.0, 360.0), "vt": (0.0, 180.0)}
"""Accepted angle readings, degrees (closed intervals)."""
_META = re.compile(r"#\s*([A-Za-z_][\w .-]*?)\s*:\s*(.*?)\s*$")


@dataclass
class MeasurementTable:
    """A parsed measurement table.

    Attributes
    ----------
    path : str
        The file read.
    metadata : dict of str to str
        The leading ``# key: value`` lines in file order (keys stripped and lower-cased).
    frame : pandas.DataFrame
        One row per reading: ``station``, ``segment``, ``point`` (str); ``x``, ``y``, ``z``,
        ``tx``, ``ty``, ``tz``, ``distance`` (float, mm); if present ``hz``, ``vt`` (float, degrees,
        NaN = not observed), ``temperature`` (°C), ``pressure`` (Pa), ``humidity`` (%RH); unknown
        columns as str; and ``line`` (int), the 1-based file line of the row.
    has_angles : bool
        True if the ``hz`` and ``vt`` columns exist and hold at least one value.
    distance_mode : {"relative", "absolute"} or None
        The metadata key ``distance``, if given.
    """

    path: str
    metadata: dict[str, str]
    frame: pd.DataFrame
    has_angles: bool
    distance_mode: str | None = None

    def to_network(self, relative: bool) -> Network:
        """The observations as a :class:`~app.adjustment.network.Network`.

        Parameters
        ----------
        relative : bool
            True for interferometer distances (a dead path per segment), False for absolute ones.

        Returns
        -------
        Network
            Points and stations in order of first appearance; one segment per (station, segment)
            pair, named by the segment text if no other station uses it, else ``"station/segment"``.
            Observations in file order: a row with angles gives three in a row (DISTANCE in mm,
            HZ and VT in radians, as read: not wrapped), all with the row's point, segment and
            file line; a row without angles gives its distance only. ``station_angles`` is True
            for the stations with at least one angle row.

        Raises
        ------
        InputError
            An absolute distance that is not positive.
        """
        import pandas as pd
        f = self.frame
        distance = f["distance"].to_numpy(float)
        if not relative and (distance <= 0).any():
            i = int(np.flatnonzero(distance <= 0)[0])
            msg = f"absolute distance {float(distance[i])} mm is not positive"
            raise _fail(f, i, msg, self.path, "distance")
        obs_point, point_ids = pd.factorize(f["point"].to_numpy(object))
        obs_station, station_ids = pd.factorize(f["station"].to_numpy(object))
        obs_text, texts = pd.factorize(f["segment"].to_numpy(object))
        obs_segment, pairs = pd.factorize(obs_station * len(texts) + obs_text)
        segment_station, segment_text = np.divmod(pairs, len(texts))
        first = _first_rows(obs_point)
        nominal = f[["x", "y", "z"]].to_numpy(float)[first] + f[[*OFFSETS]].to_numpy(float)[first]
        obs_point, obs_segment = obs_point.astype(int), obs_segment.astype(int)
        rows = f["line"].to_numpy(int)
        station_angles = np.zeros(len(station_ids), dtype=bool)
        if self.has_angles:
            hz, vt = f["hz"].to_numpy(float), f["vt"].to_numpy(float)
            angles = ~(np.isnan(hz) | np.isnan(vt))  # the reader has both or neither
            station_angles[obs_station[angles]] = True
            row, offset = _expand(angles)
            values = np.column_stack([distance, np.radians(hz), np.radians(vt)])
            observed = values[row, offset]
            kind = np.array([DISTANCE, HZ, VT], dtype=np.int8)[offset]
            obs_point, obs_segment, rows = obs_point[row], obs_segment[row], rows[row]
        else:
            observed, kind = distance, np.full(len(distance), DISTANCE, dtype=np.int8)
        return Network(
            point_ids=list(point_ids),
            nominal=nominal,
            station_ids=list(station_ids),
            segment_ids=_segment_names(station_ids[segment_station], texts[segment_text]),
            segment_station=segment_station.astype(int),
            obs_point=obs_point,
            obs_segment=obs_segment,
            observed=observed,
            relative=relative,
            obs_rows=rows,
            obs_kind=kind,
            station_angles=station_angles,
        )


def solvable_network(table: MeasurementTable, distance: str | None = None) -> Network:
    """The table's network after the checks ``volmap solve`` makes before it adjusts.

    Shared by ``solve`` and ``import``, so that a session is made only of what ``solve``
    accepts (docs/session-format.md): absolute distances positive, and the observation counts
    of :func:`app.adjustment.checks.check_counts` (points per station, stations per point,
    readings per segment, m·n against the unknowns).

    Parameters
    ----------
    table : MeasurementTable
    distance : {"relative", "absolute"}, optional
        Overrides the table's ``# distance:`` metadata (default relative).

    Raises
    ------
    InputError
        Located by the file, line and column of the first offending observation.
    """
    from app.adjustment.checks import check_counts
    from app.adjustment.network import NetworkError
    from app.adjustment.prune import leave_out_thin_points
    from app.network_refusal import network_input_error

    mode = distance or table.distance_mode or "relative"
    net = table.to_network(relative=mode == "relative")
    # as solve and map: points seen from too few stations are left out, the rest checked
    checked, thin = leave_out_thin_points(net)
    try:
        check_counts(checked)
    except NetworkError as exc:
        raise network_input_error(exc, checked, table.path, False, thin) from None
    return net


def _expand(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row and offset within the row of every observation, in row order.

    A row with ``angles`` gives three observations (offsets 0, 1, 2: distance, hz, vt), any
    other row one (offset 0: its distance).
    """
    counts = np.where(angles, 3, 1)
    row = np.repeat(np.arange(len(angles)), counts)
    start = np.cumsum(counts) - counts
    return row, np.arange(len(row)) - start[row]


def _segment_names(stations: np.ndarray, segments: np.ndarray) -> list[str]:
    """One name per (station, segment) pair: the segment text, or ``"station/segment"``.

    The text alone is used if no other pair has it and it is not another pair's
    ``"station/segment"``; otherwise every pair is named ``"station/segment"``.
    """
    import pandas as pd
    pairs = list(zip(stations, segments, strict=True))
    texts = pd.Series(segments)
    shared = set(texts[texts.duplicated()])
    names = [f"{st}/{seg}" if seg in shared else seg for st, seg in pairs]
    if len(set(names)) < len(names):
        names = [f"{st}/{seg}" for st, seg in pairs]
    return names


def _first_rows(codes: np.ndarray) -> np.ndarray:
    """The first row of every code, for codes numbered in order of first appearance."""
    new = np.ones(len(codes), dtype=bool)
    new[1:] = codes[1:] > np.maximum.accumulate(codes)[:-1]
    return np.flatnonzero(new)


def read_measurements(path: str | Path) -> MeasurementTable:
    """Read a measurement table CSV.

    Parameters
    ----------
    path : str or Path
        The CSV file (UTF-8, comma separated): optional ``# key: value`` metadata lines, a header
        row, one row per observation. Lengths in mm, angles in degrees.

    Returns
    -------
    MeasurementTable

    Raises
    ------
    InputError
        Anything wrong with the file, located by file line (counting metadata and header) and
        column.
    """
    where = str(path)
    raw = _read_bytes(Path(path), where)
    metadata, meta_lines, header_line, header, body = _split_head(raw, where)
    mode = distance_metadata(metadata, meta_lines, where)
    names = column_names(header, REQUIRED, where, header_line)
    frame = _read_fast(body, names, header_line)
    if frame is None:
        frame = _read_careful(body, names, header_line, where)

    has_angles = "hz" in frame and bool(frame["hz"].notna().any())
    return MeasurementTable(where, metadata, frame, has_angles, mode)


def _read_fast(body: bytes, names: list[str], header_line: int) -> pd.DataFrame | None:
    """The observations parsed in one pass and checked in bulk, or None to read them carefully.

    pandas' C parser reads the numbers; the checks of :func:`_read_careful` run on whole columns
    and on integer codes of the ids. Anything not plainly valid (a bad cell, a duplicate, a
    quote, ...) gives None rather than an error: :func:`_read_careful` then refuses the file
    with a located message, or reads it if it is valid after all. A file read here would be
    read by :func:`_read_careful` too, into an equal frame.
    """
    import pandas as pd
    buf = np.frombuffer(body, dtype=np.uint8)
    if not _plain(body, buf):
        return None
    optional = [n for n in names if n in MAY_BE_EMPTY]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", pd.errors.ParserWarning)  # a long first row
            frame = pd.read_csv(
                io.BytesIO(body),
                header=None,
                names=names,
                dtype={n: float if n in NUMBERS else str for n in names},
                index_col=False,
                keep_default_na=False,
                na_filter=bool(optional),
                na_values={n: [""] for n in optional},  # only these numbers may be empty
                encoding="utf-8",
            )
    except (ValueError, pd.errors.ParserWarning):  # not a number, a long row, no rows
        return None
    # Without quotes a row is a line; pandas refuses longer rows but pads shorter ones, so all
    # rows have the header's field count if the commas add up.
    n_rows = len(frame)
    if n_rows == 0 or np.count_nonzero(buf == ord(",")) != (len(names) - 1) * n_rows:
        return None
    lines = _row_lines(body, buf, n_rows)
    if lines is None:
        return None
    frame["line"] = lines + header_line + 1  # replaces a user column "line"
    codes = _fast_ids(frame, names)
    if codes is None:
        return None
    for name in OFFSETS:
        if name not in names:
            frame[name] = 0.0
    return frame if _fast_checks(frame, names, *codes) else None


def _plain(body: bytes, buf: np.ndarray) -> bool:
    """True if the C parser splits ``body`` (and ``buf``, its bytes) into the careful path's cells.

    False for quotes, NUL bytes, a carriage return outside CR LF, and a cell that reads true or
    false in any case (the C parser takes it for the number 1 or 0).
    """
    if b'"' in body or b"\0" in body or _comment_line(body) is not None:
        return False
    if b"\r" in body and body.count(b"\r") != body.count(b"\r\n"):
        return False
    lower = None
    for word in (b"true", b"false"):
        letter = word[1:2]
        if letter not in body and letter.upper() not in body:
            continue  # a quick no
        lower = buf | 0x20 if lower is None else lower  # ASCII letters in lower case
        at = np.flatnonzero(lower[: len(buf) - len(word) + 1] == word[0])
        for k in range(1, len(word)):
            at = at[lower[at + k] == word[k]]
        end = at + len(word)
        before = np.where(at > 0, buf[at - 1], ord(","))
        after = np.where(end < len(buf), buf[np.minimum(end, len(buf) - 1)], ord(","))
        if (np.isin(before, list(b",\n")) & np.isin(after, list(b",\r\n"))).any():
            return False
    return True


def _row_lines(body: bytes, buf: np.ndarray, n_rows: int) -> np.ndarray | None:
    """The 0-based body line of each of ``n_rows`` rows read by the C parser.

    The C parser skips blank lines. None if the rows are not the lines that
    :func:`_check_field_counts` finds not blank.
    """
    n_lines = np.count_nonzero(buf == ord("\n")) + (len(buf) > 0 and buf[-1] != ord("\n"))
    if n_lines == n_rows:
        return np.arange(n_rows)
    bounds = _line_bounds(buf)
    maybe_blank = np.flatnonzero(np.isin(buf[bounds[:-1]], list(b" \t\r\n")))
    filled = np.ones(len(bounds) - 1, dtype=bool)
    filled[[i for i in maybe_blank if not body[bounds[i] : bounds[i + 1]].strip()]] = False
    rows = np.flatnonzero(filled)
    return rows if len(rows) == n_rows else None  # a safeguard


def _fast_ids(
    frame: pd.DataFrame, names: list[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Strip the ids and fill in the segments like :func:`_convert`, in place.

    Returns the station, segment and point codes, or None for an empty station or point id.
    """
    import pandas as pd
    codes, ids = {}, {}
    for name in ("station", "point", "segment"):
        if name in names:
            codes[name], ids[name], stripped = _id_codes(frame[name])
            if not stripped:
                frame[name] = ids[name][codes[name]]
    if "" in ids["station"] or "" in ids["point"]:
        return None
    if "segment" not in names:
        frame["segment"] = frame["station"]
        codes["segment"] = codes["station"]
    elif "" in ids["segment"]:  # an empty segment is the station's
        empty = (ids["segment"] == "")[codes["segment"]]
        text = np.where(empty, ids["station"][codes["station"]], frame["segment"].to_numpy(object))
        codes["segment"] = pd.factorize(text)[0]
        frame["segment"] = text
    return codes["station"], codes["segment"], codes["point"]


def _id_codes(column: pd.Series) -> tuple[np.ndarray, np.ndarray, bool]:
    """Codes and distinct stripped values of an id column, in order of first appearance.

    The flag is True if the values were stripped already.
    """
    import pandas as pd
    codes, uniques = pd.factorize(column.to_numpy(object))
    stripped = [u.strip() for u in uniques]
    if stripped == list(uniques):
        return codes, np.asarray(uniques, dtype=object), True
    stripped_codes, ids = pd.factorize(np.array(stripped, dtype=object))
    return stripped_codes[codes], np.asarray(ids, dtype=object), False


def _fast_checks(
    frame: pd.DataFrame,
    names: list[str],
    station: np.ndarray,
    segment: np.ndarray,
    point: np.ndarray,
) -> bool:
    """True if the typed frame passes the checks of :func:`_convert` (ids given by codes)."""
    import pandas as pd
    for name in (n for n in names if n in NUMBERS):
        values = frame[name].to_numpy()
        if (np.isinf(values) if name in MAY_BE_EMPTY else ~np.isfinite(values)).any():
            return False
        if name in LENGTHS and (np.abs(values) > MAX_LENGTH_MM).any():
            return False
    if "hz" in names and (frame["hz"].isna() != frame["vt"].isna()).any():
        return False
    for name, (low, high) in ANGLE_RANGES.items():
        if name in names:
            values = frame[name].to_numpy()
            if ((values < low) | (values > high)).any():  # NaN (not observed) compares False
                return False
    pair = pd.factorize(station * (segment.max() + 1) + segment)[0]
    if pd.Series(pair * (point.max() + 1) + point).duplicated().any():
        return False
    first = _first_rows(point)[point]
    for name in ("x", "y", "z", *OFFSETS):
        values = frame[name].to_numpy()
        if (np.abs(values - values[first]) > NOMINAL_TOL).any():
            return False
    return True


def _read_careful(body: bytes, names: list[str], header_line: int, where: str) -> pd.DataFrame:
    """The observations, checked cell by cell; the source of every message about the body."""
    return _convert(read_text_cells(body, names, header_line, where), names, where)


def read_text_cells(body: bytes, names: list[str], header_line: int,
                    where: str) -> pd.DataFrame:
    """Every cell as text, rows checked for their field count, blank lines dropped; column
    ``line`` (the file line, replacing a user column of that name) added."""
    import pandas as pd
    blank = _check_field_counts(body, len(names), header_line, where)
    if blank.all():
        raise InputError("no data rows after the header", where, header_line)
    text = pd.read_csv(
        io.BytesIO(body),
        header=None,
        names=names,
        dtype=str,
        na_filter=False,
        skip_blank_lines=False,
        index_col=False,
        encoding="utf-8",
    )
    if len(text) != len(blank):  # pandas also breaks lines at a lone carriage return
        raise InputError("a line contains a stray carriage return", where)
    text["line"] = np.arange(len(text)) + header_line + 1
    text = text[~blank].reset_index(drop=True)
    again = (text[names[0]].str.strip().str.lower() == names[0]).to_numpy()
    for i in np.flatnonzero(again):  # few: a row whose first cell is the first column's name
        if [str(text[n].iat[i]).strip().lower() for n in names] == names:
            raise InputError(f"the header row again (the header is line {header_line}): files "
                             "joined together?", where, int(text["line"].iat[i]))
    return text


def distance_metadata(metadata: dict[str, str], meta_lines: dict[str, int],
                      where: str) -> str | None:
    """The ``# distance: relative|absolute`` metadata (lower-cased), or None."""
    mode = metadata.get("distance")
    if mode is not None:
        mode = mode.lower()
        if mode not in DISTANCE_MODES:
            msg = f"metadata 'distance' must be 'relative' or 'absolute', not '{mode}'"
            raise InputError(msg, where, meta_lines["distance"])
    return mode


def column_names(header: list[str], required: tuple[str, ...], where: str,
                 header_line: int) -> list[str]:
    """Stripped, lower-cased header names; refuse duplicates, missing required columns and an
    hz column without vt (or the reverse)."""
    if len(header) == 1 and len(required) > 1:
        raise InputError(_single_column(header[0]), where, header_line)
    line = ",".join(header).strip()
    if line.startswith(("[", "{")) or re.match(r"[\w.\"-]+\s*=", line):
        raise InputError(_single_column(line), where, header_line)
    names = [n.strip().lower() or f"unnamed{i + 1}" for i, n in enumerate(header)]
    for i, name in enumerate(names):
        if name in names[:i]:
            raise InputError(f"column '{name}' appears twice", where, header_line, name)
    for name in required:
        if name not in names:
            raise InputError(f"missing required column '{name}'", where, header_line, name)
    for a, b in (("hz", "vt"), ("vt", "hz")):
        if a in names and b not in names:
            raise InputError(f"column '{a}' needs a '{b}' column too", where, header_line, a)
    return names


def _single_column(text: str) -> str:
    """Why a header row without a comma is not a table's header: another separator, or another
    kind of file (TOML, JSON)."""
    for sep, what in ((";", "semicolons"), ("\t", "tabs")):
        if sep in text:
            return (f"the header row is separated by {what}, not commas: volmap reads "
                    "comma-separated files with '.' as the decimal mark")
    start = text.strip()
    kind = ""
    toml = " (it looks like TOML: a plan or machine file?)"
    if start.startswith("{") or (start.startswith("[") and not re.match(r"\[\[?\s*[A-Za-z_]",
                                                                       start)):
        kind = " (it looks like JSON: a model.json?)"
    elif start.startswith("[") or "=" in start:
        kind = toml
    shown = start if len(start) <= 40 else start[:37] + "..."
    return f"'{shown}' is not the header row of a comma-separated table{kind}"


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _read_bytes(path: Path, where: str) -> bytes:
    """The file's bytes without a UTF-8 byte order mark, checked to be UTF-8."""
    if not path.exists():
        check_input(path)  # "file not found", or the live run writing it
    if not path.is_file():
        check_input(path)  # names a folder, FIFO or device
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read the file ({exc.strerror})", where) from None
    raw = raw.removeprefix(b"\xef\xbb\xbf")
    if raw.startswith(HDF5_SIGNATURE):
        raise InputError("an HDF5 file (a volmap session?), not a CSV table", where)
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(f"not UTF-8 text (byte 0x{raw[exc.start]:02x})", where, line) from None
    _check_invisible(raw, where)  # first: it names a bidirectional control as what it is
    check_bytes(raw, where)  # a NUL or control character in an id would reach the exports
    return raw


_INVISIBLE = re.compile("[\u061c\u200b-\u200f\u202a-\u202e\u2060-\u2064\u2066-\u2069\ufeff]")
"""Zero-width and bidirectional format characters, and U+FEFF past the file's start: invisible,
they make ids that print alike but differ ("S1" and "\ufeffS1" would be two stations)."""


def _check_invisible(raw: bytes, where: str) -> None:
    """Refuse an invisible format character anywhere in the table, naming line and field."""
    if not any(b in raw for b in (b"\xe2\x80", b"\xe2\x81", b"\xef\xbb\xbf", b"\xd8\x9c")):
        return  # a quick no: every character above starts with one of these byte pairs
    text = raw.decode("utf-8")
    found = _INVISIBLE.search(text)
    if found is None:
        return
    line = text.count("\n", 0, found.start()) + 1
    start = text.rfind("\n", 0, found.start()) + 1
    field = text.count(",", start, found.start()) + 1
    char = found.group(0)
    name = unicodedata.name(char, "format character")
    why = " (files joined together?)" if char == "\ufeff" else ""
    raise InputError(f"field {field} contains an invisible U+{ord(char):04X} {name}{why}: ids "
                     "that look alike would differ", where, line)


def _split_head(
    raw: bytes, where: str
) -> tuple[dict[str, str], dict[str, int], int, list[str], bytes]:
    """Metadata, metadata line numbers, header line number, header fields and the body bytes."""
    metadata: dict[str, str] = {}
    meta_lines: dict[str, int] = {}
    pos, lineno = 0, 0
    while pos < len(raw):
        end = raw.find(b"\n", pos)
        end = len(raw) if end < 0 else end
        line = raw[pos:end].decode("utf-8").strip()
        pos, lineno = end + 1, lineno + 1
        if not line:
            continue
        if not line.startswith("#"):
            return metadata, meta_lines, lineno, next(csv.reader([line])), raw[pos:]
        if match := _META.fullmatch(line):
            key = match.group(1).strip().lower()
            metadata[key], meta_lines[key] = match.group(2), lineno
    raise InputError("the file is empty" if lineno == 0 else "no header row", where)


def _comment_line(body: bytes) -> int | None:
    """The 0-based line of ``body`` of the first line whose first non-blank character is ``#``."""
    at = body.find(b"#")
    while at >= 0:
        start = body.rfind(b"\n", 0, at) + 1
        if not body[start:at].strip():
            return body.count(b"\n", 0, start)
        at = body.find(b"#", body.find(b"\n", at) + 1) if b"\n" in body[at:] else -1
    return None


def _check_field_counts(body: bytes, n_fields: int, header_line: int, where: str) -> np.ndarray:
    """Refuse rows whose field count differs from the header's, and ``#`` lines after the
    header; return the blank-line mask."""
    comment = _comment_line(body)
    if comment is not None:
        msg = ("a '#' line after the header row: comments and '# key: value' metadata belong "
               "before the header row")
        raise InputError(msg, where, header_line + 1 + comment)
    buf = np.frombuffer(body, dtype=np.uint8)
    bounds = _line_bounds(buf)
    starts = bounds[:-1]

    def per_line(char: str) -> np.ndarray:
        return np.diff(np.searchsorted(np.flatnonzero(buf == ord(char)), bounds))

    fields = per_line(",") + 1
    blank = np.zeros(len(starts), dtype=bool)
    for i in np.flatnonzero(fields == 1):  # few: no row of a valid table lacks a comma
        blank[i] = not body[bounds[i] : bounds[i + 1]].strip()
    quotes = per_line('"')
    for i in np.flatnonzero(quotes):
        if quotes[i] % 2:
            msg = "unbalanced quote (a quoted field may not span lines)"
            raise InputError(msg, where, header_line + 1 + int(i))
        fields[i] = len(next(csv.reader([body[bounds[i] : bounds[i + 1]].decode("utf-8")])))
    bad = np.flatnonzero(~blank & (fields != n_fields))
    if len(bad):
        i = int(bad[0])
        msg = f"{fields[i]} fields, but the header has {n_fields} columns"
        raise InputError(msg, where, header_line + 1 + i)
    return blank


def _line_bounds(buf: np.ndarray) -> np.ndarray:
    """Where each line of ``buf`` starts, and its length: line i is ``buf[b[i]:b[i + 1]]``."""
    newline = np.flatnonzero(buf == ord("\n"))
    starts = np.concatenate([[0], newline[newline < len(buf) - 1] + 1]) if len(buf) else newline
    return np.append(starts, len(buf))


def _fail(frame: pd.DataFrame, i: int, message: str, where: str, column: str) -> InputError:
    """An InputError located at row ``i`` of ``frame``."""
    return InputError(message, where, int(frame["line"].iat[i]), column)


def _convert(text: pd.DataFrame, names: list[str], where: str) -> pd.DataFrame:
    """Strip and type the columns; check ids, numbers, angle pairs, duplicates and nominals."""
    import pandas as pd
    frame = text
    for name in ("station", "point", "segment"):
        if name in names:  # strip each distinct id once
            codes, ids = pd.factorize(frame[name])
            frame[name] = np.asarray(ids.str.strip(), dtype=object)[codes]
    if "segment" not in names:
        frame["segment"] = frame["station"]
    frame["segment"] = frame["segment"].where(frame["segment"] != "", frame["station"])
    for name in ("station", "point"):
        empty = (frame[name] == "").to_numpy()
        if empty.any():
            raise _fail(frame, int(np.flatnonzero(empty)[0]), f"empty {name} id", where, name)
    for name in ("x", "y", "z", "distance", *OFFSETS, *MAY_BE_EMPTY):
        if name not in names:
            if name in OFFSETS:
                frame[name] = 0.0
            continue
        frame[name] = to_numbers(frame, name, name in MAY_BE_EMPTY, where)
        if name in LENGTHS:
            check_lengths(frame, name, where)
    if "hz" in names:
        for a, b in (("hz", "vt"), ("vt", "hz")):
            odd = (frame[a].notna() & frame[b].isna()).to_numpy()
            if odd.any():
                i = int(np.flatnonzero(odd)[0])
                raise _fail(frame, i, f"'{a}' is given but '{b}' is empty", where, b)
        for name, (low, high) in ANGLE_RANGES.items():
            values = frame[name].to_numpy(float)
            out = np.flatnonzero((values < low) | (values > high))
            if len(out):
                i = int(out[0])
                msg = f"{name} = {float(values[i])} degrees is outside [{low:g}, {high:g}]"
                raise _fail(frame, i, msg, where, name)

    key = ["station", "segment", "point"]
    dup = frame.duplicated(key).to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        st, seg, pt = (frame[k].iat[i] for k in key)
        same = (frame["station"] == st) & (frame["segment"] == seg) & (frame["point"] == pt)
        j = int(np.flatnonzero(same.to_numpy())[0])
        msg = (
            f"point '{pt}' is observed twice from station '{st}' segment '{seg}'"
            f" (lines {frame['line'].iat[j]} and {frame['line'].iat[i]})"
        )
        raise _fail(frame, i, msg, where, "point")

    cols = ["x", "y", "z", *OFFSETS]
    codes = pd.factorize(frame["point"])[0]
    first = np.unique(codes, return_index=True)[1][codes]
    values = frame[cols].to_numpy(float)
    differs = np.abs(values - values[first]) > NOMINAL_TOL
    if differs.any():
        i = int(np.flatnonzero(differs.any(axis=1))[0])
        c = int(np.flatnonzero(differs[i])[0])
        j = int(first[i])
        msg = (
            f"point '{frame['point'].iat[i]}' has {cols[c]} = {float(values[i, c])} here but"
            f" {float(values[j, c])} on line {frame['line'].iat[j]}"
        )
        raise _fail(frame, i, msg, where, cols[c])
    return frame


def to_numbers(frame: pd.DataFrame, name: str, may_be_empty: bool, where: str) -> np.ndarray:
    """Column ``name`` of a text frame as floats (NaN for an empty cell if ``may_be_empty``).

    Raises
    ------
    InputError
        At the first cell that is not a finite ASCII decimal number (app/cells.py says why).
    """
    import pandas as pd

    values = pd.to_numeric(frame[name], errors="coerce").to_numpy(float)
    bad = np.flatnonzero(~np.isfinite(values))
    if may_be_empty:
        blank = frame[name].iloc[bad].str.strip().to_numpy(object) == ""
        bad = bad[~blank]
    if len(bad):
        i = int(bad[0])
        raise _fail(frame, i, not_a_number(frame[name].iat[i]), where, name)
    return values


def check_lengths(frame: pd.DataFrame, name: str, where: str) -> None:
    """Refuse a length (mm) of column ``name`` beyond ±MAX_LENGTH_MM, at its line."""
    values = frame[name].to_numpy(float)
    far = np.flatnonzero(np.abs(values) > MAX_LENGTH_MM)
    if len(far):
        i = int(far[0])
        raise _fail(frame, i, too_long(name, float(values[i])), where, name)
