"""The session journal's pieces one by one (app/journal.py; issue 16, its mutation run).

Truth: the line format of docs/session-format.md written out by hand (``{"crc":"%08x",
"record":BODY}`` with the CRC-32 of BODY's UTF-8 bytes, ``zlib.crc32``), real files in
``tmp_path``, and the rules of the readers' docstrings (what a resume must not measure again,
which skips nobody confirmed, which dead-path segments are used)."""

from __future__ import annotations

import hashlib
import json
import math
import os
import zlib
from pathlib import Path

import numpy as np
import pytest

from app import journal as jm
from app.errors import InputError
from app.journal import (
    Journal,
    completed_keys,
    damaged_keys,
    read_journal,
    unconfirmed_skips,
    used_segments,
)


def line(record: dict) -> bytes:
    """One journal line by the format's rule (independent of ``_encode``)."""
    body = json.dumps(record, ensure_ascii=False, separators=(",", ":")).encode("utf-8")
    return b'{"crc":"' + format(zlib.crc32(body), "08x").encode() + b'","record":' + body + \
        b"}\n"


HEADER = {"seq": 0, "type": "journal", "format": "volmap.journal", "version": 1}


def write(path: Path, *records: dict, tail: bytes = b"") -> Path:
    path.write_bytes(b"".join(line(r) for r in records) + tail)
    return path


# -- the line format -----------------------------------------------------------------------------
def test_a_line_is_the_records_json_with_its_crc_byte_for_byte() -> None:
    """Compact separators, UTF-8 (not \\u escapes), 8 lower-case hex digits, a newline."""
    rec = {"seq": 3, "type": "event", "kind": "prompt", "message": "Messschraube, 5 µm"}
    assert jm._encode(rec) == line(rec)
    assert "µ".encode() in jm._encode(rec) and b"\\u" not in jm._encode(rec)
    small = {"seq": 1, "type": "x"}  # a body whose CRC has leading zeros is still 8 digits
    enc = jm._encode(small)
    assert enc[8:16] == b"%08x" % zlib.crc32(enc[27:-2]) and enc.endswith(b"}\n")
    with pytest.raises(ValueError):
        jm._encode({"seq": 1, "type": "event", "v": math.nan})  # NaN is never written


def test_decode_takes_only_an_intact_line() -> None:
    rec = {"seq": 2, "type": "event", "kind": "k"}
    good = line(rec)[:-1]
    assert jm._decode(good) == rec
    crc = good[8:16]
    bad = [b"", b"{", good[1:], good[:-1], good.replace(b'","record":', b'","rekord":'),
           good.replace(b'"kind":"k"', b'"kind":"j"'),  # the body changed: CRC mismatch
           good[:8] + crc.upper() + good[16:] if crc != crc.upper() else b"x",
           b' ' + good, good[:-1] + b"]"]  # the closing brace changed: the body is intact
    for b in bad:
        assert jm._decode(b) is None, b
    # intact CRC over a body that is not a JSON object, or not UTF-8 JSON at all
    for body in (b"[1,2]", b"12", b"\xff\xfe", b"{]", b"{}"[:1]):
        wrapped = b'{"crc":"%08x","record":%s}' % (zlib.crc32(body), body)
        assert jm._decode(wrapped) is None, body
    # the shortest record there is: "{}" with the format around it
    empty = b'{"crc":"%08x","record":{}}' % zlib.crc32(b"{}")
    assert jm._decode(empty) == {}
    assert jm._decode(b'{"crc":"%08x","record":1}' % zlib.crc32(b"1")) is None


def test_plain_values_are_json_numpy_unwrapped_non_finite_as_null() -> None:
    got = jm._plain({1: np.float64(2.5), "a": (np.int64(3), [np.nan, math.inf, -math.inf]),
                     "b": np.array([[1, 2]]), "c": None, "d": True, "e": "s", "f": 7,
                     "g": {"h": np.float32(0.5)}})
    assert got == {"1": 2.5, "a": [3, [None, None, None]], "b": [[1, 2]], "c": None,
                   "d": True, "e": "s", "f": 7, "g": {"h": 0.5}}
    assert type(got["a"][0]) is int and type(got["1"]) is float
    with pytest.raises(TypeError, match="journal records hold JSON values, not object"):
        jm._plain({"x": object()})
    with pytest.raises(TypeError, match="not set"):
        jm._plain([{1}])
    import array

    with pytest.raises(TypeError, match="not array"):  # a tolist() alone is not numpy's
        jm._plain({"a": array.array("d", [1.0])})


# -- reading -------------------------------------------------------------------------------------
def test_read_gives_every_record_and_where_the_good_bytes_end(tmp_path: Path) -> None:
    recs = [HEADER, {"seq": 1, "type": "start"}, {"seq": 2, "type": "event", "kind": "a"}]
    path = write(tmp_path / "j", *recs)
    got = read_journal(path)
    assert list(got) == recs and not got.torn and got.torn_line is None
    assert got.good_bytes == len(path.read_bytes()) and got.damaged == [] and got.next_seq == 3
    assert jm.Records().next_seq == 0


@pytest.mark.parametrize("tail", [b'{"crc":"0', b"\0" * 50, line({"seq": 3, "type": "x"})[:-1],
                                  line({"seq": 3, "type": "x"}).replace(b'"x"', b'"y"')])
def test_a_torn_last_line_is_dropped_with_its_number(tmp_path: Path, tail: bytes) -> None:
    recs = [HEADER, {"seq": 1, "type": "start"}, {"seq": 2, "type": "event"}]
    path = write(tmp_path / "j", *recs, tail=tail)
    got = read_journal(path)
    assert list(got) == recs and got.torn and got.torn_line == 4
    assert got.good_bytes == len(b"".join(line(r) for r in recs))


def test_a_bad_line_followed_only_by_nul_bytes_is_torn_not_damaged(tmp_path: Path) -> None:
    """A crash leaves NUL bytes after the torn line on some file systems: still the last line."""
    recs = [HEADER, {"seq": 1, "type": "start"}]
    path = write(tmp_path / "j", *recs, tail=b'{"crc":"junk\n' + b"\0" * 20)
    got = read_journal(path)
    assert list(got) == recs and got.torn and got.torn_line == 3
    path = write(tmp_path / "k", *recs, tail=b'{"crc":"junk\n' + b"\0" * 20 + b"x")
    with pytest.raises(InputError, match="damaged journal line") as info:
        read_journal(path)
    assert info.value.line == 3
    for after in (b"x", b"X"):  # one byte after the newline, even a letter of the NUL strip
        path = write(tmp_path / "k", *recs, tail=b'{"crc":"junk\n' + after)
        with pytest.raises(InputError, match="damaged journal line") as info:
            read_journal(path)
        assert info.value.line == 3


def test_a_folder_is_not_a_journal(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"cannot read the journal \(Is a directory\)") as e:
        read_journal(tmp_path)
    assert e.value.path == str(tmp_path)
    with pytest.raises(InputError) as e:
        read_journal(tmp_path / "none")
    assert e.value.message == "journal not found"
    assert e.value.path == str(tmp_path / "none")


def test_a_damaged_header_is_refused_as_unrecoverable(tmp_path: Path) -> None:
    path = write(tmp_path / "j", HEADER, {"seq": 1, "type": "start"})
    for data in (b"x" + path.read_bytes(), b"\n" + path.read_bytes()):  # an empty first line
        path.write_bytes(data)
        with pytest.raises(InputError) as e:
            read_journal(path, damaged_ok=True)
        assert (e.value.path, e.value.line) == (str(path), 1)
        assert e.value.message == (
            "the journal's header line is damaged (bad checksum or format): it cannot be "
            "recovered (nothing says which journal format and version the rest is)")


def test_damaged_lines_are_listed_with_their_place_and_the_seq_they_held(tmp_path: Path
                                                                         ) -> None:
    recs = [HEADER, {"seq": 1, "type": "start"}, {"seq": 2, "type": "event"},
            {"seq": 3, "type": "event"}, {"seq": 4, "type": "event"}, {"seq": 5, "type": "x"}]
    lines = [line(r) for r in recs]
    data = lines[0] + lines[1] + b"garbage A\n" + b"garbage B\n" + lines[4] + b"C\n" + lines[5]
    path = tmp_path / "j"
    path.write_bytes(data)
    with pytest.raises(InputError, match=r"\(and 2 more damaged line\(s\)\)") as e:
        read_journal(path)
    assert e.value.line == 3
    got = read_journal(path, damaged_ok=True)
    assert list(got) == [recs[0], recs[1], recs[4], recs[5]]
    assert [(d.line, d.offset, d.data, d.index, d.after_seq, d.before_seq, d.acknowledged)
            for d in got.damaged] == [
        (3, len(lines[0] + lines[1]), b"garbage A", 2, 1, 4, False),
        (4, len(lines[0] + lines[1]) + 10, b"garbage B", 2, 1, 4, False),
        (6, len(data) - len(lines[5]) - 2, b"C", 3, 4, 5, False)]
    assert got.damaged[0].lost_seq == [2, 3] and got.damaged[2].lost_seq == []
    assert got.damaged[0].sha256 == hashlib.sha256(b"garbage A").hexdigest()
    # one damaged line only: no "more" in the message
    path.write_bytes(lines[0] + lines[1] + b"bad\n" + b"".join(lines[3:]))
    with pytest.raises(InputError) as e:
        read_journal(path)
    assert e.value.message == f"damaged journal line (bad checksum or format): {jm.DROP_HINT}"
    assert e.value.line == 3
    path.write_bytes(lines[0] + lines[1] + b"bad\n" + b"bad too\n" + b"".join(lines[4:]))
    with pytest.raises(InputError) as e:
        read_journal(path)
    assert e.value.message == ("damaged journal line (bad checksum or format) (and 1 more "
                               f"damaged line(s)): {jm.DROP_HINT}")


def test_a_damaged_line_before_the_end_with_nothing_intact_after_it(tmp_path: Path) -> None:
    """Two bad last lines: the last is torn, the one before is damaged (before_seq None, the
    record after it lost)."""
    path = write(tmp_path / "j", HEADER, {"seq": 1, "type": "start"},
                 tail=b"bad\n" + b'{"crc":')
    got = read_journal(path, damaged_ok=True)
    assert got.torn and got.torn_line == 4
    (d,) = got.damaged
    assert (d.line, d.index, d.after_seq, d.before_seq) == (3, 2, 1, None)
    assert d.offset == len(line(HEADER) + line({"seq": 1, "type": "start"})) and d.data == b"bad"
    assert d.lost_seq == [2]


def test_an_acknowledged_damaged_line_is_read_past(tmp_path: Path) -> None:
    recs = [HEADER, {"seq": 1, "type": "start"}]
    sha = hashlib.sha256(b"bad").hexdigest()
    ack = {"seq": 3, "type": "event", "kind": "damaged", "line": 3, "sha256": sha}
    path = tmp_path / "j"
    path.write_bytes(line(recs[0]) + line(recs[1]) + b"bad\n" + line(ack))
    got = read_journal(path)
    assert list(got) == [*recs, ack] and got.damaged[0].acknowledged
    for wrong in ({**ack, "line": 4}, {**ack, "sha256": "0" * 64}, {**ack, "kind": "note"},
                  {**ack, "type": "reading"}):
        path.write_bytes(line(recs[0]) + line(recs[1]) + b"bad\n" + line(wrong))
        with pytest.raises(InputError, match="damaged journal line"):
            read_journal(path)


@pytest.mark.parametrize("seq, where", [(True, "bool"), ("2", "str"), (None, "none"),
                                        (1, "back"), (3, "jump")])
def test_seq_must_be_the_next_integer(tmp_path: Path, seq, where) -> None:
    path = write(tmp_path / "j", HEADER, {"seq": 1, "type": "start"}, {"seq": seq, "type": "e"})
    with pytest.raises(InputError, match="out of sequence") as e:
        read_journal(path)
    assert (e.value.path, e.value.line) == (str(path), 3)
    assert e.value.message == f"journal line has seq {seq!r}, expected 2 (out of sequence)"


def test_after_damage_seq_may_jump_but_not_stay(tmp_path: Path) -> None:
    path = tmp_path / "j"
    head = line(HEADER) + line({"seq": 1, "type": "start"}) + b"bad\n"
    path.write_bytes(head + line({"seq": 5, "type": "e"}))
    assert read_journal(path, damaged_ok=True)[-1]["seq"] == 5
    path.write_bytes(head + line({"seq": 1, "type": "e"}))
    with pytest.raises(InputError, match="has seq 1, expected 2"):
        read_journal(path, damaged_ok=True)
    path.write_bytes(head + line({"seq": 2, "type": "e"}))
    assert read_journal(path, damaged_ok=True)[-1]["seq"] == 2


@pytest.mark.parametrize("header, match", [
    ({"seq": 0, "type": "event", "format": "volmap.journal", "version": 1}, "no header line"),
    ({"seq": 0, "type": "journal", "format": "other", "version": 1}, "no header line"),
    ({"seq": 0, "type": "journal", "format": "volmap.journal", "version": 2},
     r"version 2 is newer than this volmap reads \(1\)"),
    ({"seq": 0, "type": "journal", "format": "volmap.journal", "version": "1"},
     r"version '1' is newer"),
    ({"seq": 0, "type": "journal", "format": "volmap.journal"}, "version None is newer"),
])
def test_the_header_says_which_format_and_version(tmp_path: Path, header, match) -> None:
    path = write(tmp_path / "j", header, {"seq": 1, "type": "start"})
    with pytest.raises(InputError, match=match) as e:
        read_journal(path)
    assert (e.value.path, e.value.line) == (str(path), 1)
    if match == "no header line":
        assert e.value.message == "not a volmap journal (no header line)"
    ok = write(tmp_path / "k", {**HEADER, "version": 0}, {"seq": 1, "type": "start"})
    assert len(read_journal(ok)) == 2


@pytest.mark.parametrize("kind", [None, 5, "journal"])
def test_a_record_after_the_header_needs_a_type(tmp_path: Path, kind) -> None:
    path = write(tmp_path / "j", HEADER, {"seq": 1, "type": kind})
    with pytest.raises(InputError, match="journal record has no valid type") as e:
        read_journal(path)
    assert (e.value.path, e.value.line) == (str(path), 2)
    assert e.value.message == f"journal record has no valid type ({kind!r})"


# -- what a resume reads from the records ------------------------------------------------------
def test_completed_keys_readings_final_skips_and_not_remeasured() -> None:
    recs = [{"type": "reading", "key": "A"},
            {"type": "event", "kind": "skip", "key": "B"},
            {"type": "event", "kind": "skip", "key": "C"},
            {"type": "event", "kind": "reopen", "key": "C"},  # C taken back: measured again
            {"type": "event", "kind": "not_remeasured", "key": "D"},
            {"type": "event", "kind": "defer", "key": "E"},  # deferred: not done
            {"type": "event", "kind": "interruption", "key": "F"},
            {"type": "reading", "key": 7}, {"type": "reading"},
            {"type": "station_end", "key": "G"}, {"type": "event", "kind": "skip", "key": None},
            {"type": "event", "kind": "reopen", "key": "H"},
            {"type": "event", "kind": "skip", "key": "H"}]  # skipped after the reopen
    assert completed_keys(recs) == {"A", "B", "D", "H"}
    assert completed_keys(recs, include_skipped=False) == {"A", "D"}


def test_unconfirmed_skips_are_the_skips_nobody_is_said_to_have_chosen() -> None:
    recs = [{"type": "event", "kind": "skip", "key": "A"},  # no by: unconfirmed
            {"type": "event", "kind": "skip", "key": "B", "by": "technician"},
            {"type": "event", "kind": "skip", "key": "C"},
            {"type": "reading", "key": "C"},  # measured after all
            {"type": "event", "kind": "skip", "key": "D"},
            {"type": "event", "kind": "reopen", "key": "D"},
            {"type": "event", "kind": "skip", "key": "E"},
            {"type": "event", "kind": "skip", "key": "E", "by": "station_finished"},
            {"type": "event", "kind": "skip", "key": "F", "by": "someone"},
            {"type": "event", "kind": "skip", "key": "A"},  # once, in file order
            {"type": "reading", "key": 3}, {"type": "event", "kind": "skip", "key": 4},
            {"type": "event", "kind": "skip", "key": "G"}]
    assert unconfirmed_skips(recs) == ["A", "F", "G"]
    assert unconfirmed_skips([{"type": "event", "kind": "skip", "key": "X"},
                              {"type": "station_end", "key": "X"}]) == ["X"]


def test_used_segments_counts_homes_or_the_highest_segment_a_reading_names() -> None:
    recs = [{"type": "event", "kind": "home", "station": "S1"},
            {"type": "event", "kind": "home", "station": "S1"},
            {"type": "event", "kind": "home", "station": "S1"},
            {"type": "reading", "station": "S1", "segment": "S1.2"},
            {"type": "reading", "station": "S2", "segment": "S2.4"},
            {"type": "reading", "station": "S2", "segment": "S2"},
            {"type": "reading", "station": "S3", "segment": "S3"},
            {"type": "reading", "station": "S4", "segment": "S4.x"},  # not a home number
            {"type": "reading", "station": "S5", "segment": "S6.3"},  # another station's
            {"type": "reading", "station": "S7", "segment": 7},
            {"type": "event", "kind": "prompt", "station": "S8"},
            {"type": "event", "kind": "home", "station": 9},
            {"type": "station_begin", "station": "S9", "segment": "S9.5"}]
    assert used_segments(recs) == {"S1": 3, "S2": 4, "S3": 1, "S4": 0, "S5": 0}
    assert jm._home_number("S1", "S1.12") == 12 and jm._home_number("S1", "S10.2") == 0
    assert jm._home_number("S1.2", "S1.2.3") == 3


def test_damaged_keys_legible_keyless_or_the_neighbours() -> None:
    recs = [{"type": "reading", "key": "S1/P1"}, {"type": "event", "kind": "home"},
            {"type": "reading", "key": "S1/P2"}, {"type": "reading", "key": "S1/P3"}]

    def at(data: bytes, index: int = 2):
        return damaged_keys(recs, jm.DamagedLine(5, 0, data, index, 3, 5, False))

    assert at(b'xx"key":"S1/P9"yy"key":"S1/P9","key":"S1/P8"') == (["S1/P9", "S1/P8"],
                                                                    "legible")
    assert at(b'"type":"station_begin","station":"S1"') == ([], "keyless")
    assert at(b'"type":"event","kind":"home"') == ([], "keyless")
    for data in (b'"type":"event","kind":"skip"', b'"type":"reading"', b'"type":"event"',
                 b'"type":"event","kind":"home","kind":"prompt"', b'"type":"bogus"',
                 b'"type":"stop","type":"start"', b"garbled"):
        assert at(data) == (["S1/P1", "S1/P2"], "neighbours"), data
    assert at(b"garbled", 0) == (["S1/P1"], "neighbours")
    assert at(b"garbled", 4) == (["S1/P3"], "neighbours")
    assert at(b"garbled", 3) == (["S1/P2", "S1/P3"], "neighbours")
    same = [{"type": "reading", "key": "K"}, {"type": "reading", "key": "K"}]
    assert damaged_keys(same, jm.DamagedLine(2, 0, b"?", 1, 1, 3, False)) == (["K"],
                                                                             "neighbours")
    assert damaged_keys([], jm.DamagedLine(2, 0, b"?", 0, 1, 3, False)) == ([], "neighbours")


# -- writing -------------------------------------------------------------------------------------
def test_create_writes_the_header_and_refuses_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "j"
    with Journal.create(path, {"plan": "p.toml"}) as j:
        assert j.path == path and j.next_seq == 1 and list(j.recovered) == []
        assert not j.torn and j.dropped == []
    (head,) = read_journal(path)
    assert {k: head[k] for k in ("seq", "type", "format", "version", "header")} == {
        "seq": 0, "type": "journal", "format": "volmap.journal", "version": 1,
        "header": {"plan": "p.toml"}}
    assert head["software"].startswith("volmap ") and head["time"] == head["created"]
    assert os.stat(path).st_mode & 0o777 == 0o644
    with Journal.create(tmp_path / "k") as j:
        pass
    assert read_journal(tmp_path / "k")[0]["header"] == {}
    with pytest.raises(InputError) as e:
        Journal.create(path)
    assert e.value.message == "journal exists already (resume the run, or remove it)"
    assert e.value.path == str(path)
    with pytest.raises(InputError, match="cannot create the journal") as e:
        Journal.create(tmp_path / "no" / "j")
    assert e.value.path == str(tmp_path / "no" / "j")


def test_a_header_that_cannot_be_written_closes_the_file(tmp_path: Path) -> None:
    closed = []
    real = os.close
    try:
        os.close = lambda fd: closed.append(fd) or real(fd)  # type: ignore[assignment]
        with pytest.raises(TypeError):
            Journal.create(tmp_path / "j", {"x": object()})
    finally:
        os.close = real  # type: ignore[assignment]
    assert len(closed) == 1


def test_append_numbers_the_records_and_stamps_the_time(tmp_path: Path) -> None:
    path = tmp_path / "j"
    with Journal.create(path) as j:
        assert j.append({"type": "start", "seq": 42, "time": 5.0}) == 1
        assert j.append({"type": "event", "kind": "k"}) == 2
        assert j.next_seq == 3
        for bad in ({}, {"type": ""}, {"type": "journal"}, {"type": 3}):
            with pytest.raises(ValueError, match=r"journal record needs a 'type' \(one of "
                               r"\('start', "):
                j.append(bad)
        assert j.next_seq == 3
    recs = read_journal(path)
    assert recs[1] == {"seq": 1, "type": "start", "time": 5.0}
    assert set(recs[2]) == {"seq", "type", "kind", "time"} and recs[2]["time"] > 1.7e9
    assert list(recs[1]) == ["seq", "type", "time"]  # seq and type first, as the format says


def test_a_failed_write_leaves_no_torn_line_and_the_next_append_goes_on(tmp_path: Path,
                                                                       monkeypatch) -> None:
    path = tmp_path / "j"
    j = Journal.create(path)
    j.append({"type": "start"})
    before = path.read_bytes()
    real = os.write
    calls = [0]

    def partial(fd, data):  # half the line, then the disk fills
        calls[0] += 1
        if calls[0] == 1:
            return real(fd, data[: len(data) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "write", partial)
    with pytest.raises(OSError, match="No space"):
        j.append({"type": "event", "kind": "k"})
    assert path.read_bytes() == before and j.next_seq == 2
    monkeypatch.setattr(os, "write", real)
    assert j.append({"type": "event", "kind": "k2"}) == 2
    j.close()
    j.close()  # twice: harmless
    with pytest.raises(ValueError) as closed:
        j.append({"type": "event"})
    assert str(closed.value) == "the journal is closed"
    assert [r["seq"] for r in read_journal(path)] == [0, 1, 2] and not read_journal(path).torn


def test_a_short_write_is_completed(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "j"
    j = Journal.create(path)
    real = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: real(fd, data[:7]))
    j.append({"type": "event", "kind": "a" * 50})
    monkeypatch.undo()
    j.append({"type": "event", "kind": "b"})
    j.close()
    assert [r.get("kind") for r in read_journal(path)] == [None, "a" * 50, "b"]


def test_open_goes_on_after_the_last_record_cutting_a_torn_line(tmp_path: Path) -> None:
    path = tmp_path / "j"
    with Journal.create(path) as j:
        j.append({"type": "start"})
    good = path.read_bytes()
    path.write_bytes(good + b'{"crc":"12')
    with Journal.open(path) as j:
        assert j.torn and j.next_seq == 2 and [r["seq"] for r in j.recovered] == [0, 1]
        assert path.read_bytes() == good
        assert j.append({"type": "event"}) == 2
    with Journal.open(path) as j:
        assert not j.torn and j.next_seq == 3 and j.dropped == []
    assert Journal.journal_path("a/run.h5") == Path("a/run.h5.journal")


def test_open_refuses_what_it_cannot_append_to(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "j"
    path.write_bytes(b"")
    with pytest.raises(InputError) as e:
        Journal.open(path)
    assert e.value.message == "journal has no intact header (the run never started)"
    assert e.value.path == str(path)
    with Journal.create(tmp_path / "k"):
        pass
    real = os.open

    def refuse(path, flags, *args, **kw):  # the file read-only for this user
        if flags & os.O_WRONLY:
            raise PermissionError(13, "Permission denied")
        return real(path, flags, *args, **kw)

    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(InputError, match=r"cannot open the journal \(Permission denied\)") as e:
        Journal.open(tmp_path / "k")
    assert e.value.path == str(tmp_path / "k")


# -- dropping damaged lines ----------------------------------------------------------------------
def damaged_journal(path: Path, *, start: bool = True) -> bytes:
    """header, start, a reading, a damaged reading line, a reading, an event."""
    recs = [HEADER] + ([{"seq": 1, "type": "start"}] if start else [])
    n = len(recs)
    recs += [{"seq": n, "type": "reading", "key": "S1/P1"}]
    data = b"".join(line(r) for r in recs)
    data += line({"seq": n + 1, "type": "reading", "key": "S1/P2"}).replace(b"P2", b"Q2")
    data += line({"seq": n + 2, "type": "reading", "key": "S1/P3"})
    data += line({"seq": n + 3, "type": "event", "kind": "prompt"})
    path.write_bytes(data)
    return data


def test_drop_copies_the_line_aside_and_journals_its_event(tmp_path: Path) -> None:
    path = tmp_path / "run.journal"
    data = damaged_journal(path)
    bad = data.splitlines()[3]
    with Journal.open(path, drop_damaged=True) as j:
        (ev,) = j.dropped
        assert j.next_seq == 7
    copy = tmp_path / "run.journal.line4.damaged"
    assert copy.read_bytes() == bad and os.stat(copy).st_mode & 0o777 == 0o444
    sha = hashlib.sha256(bad).hexdigest()
    assert {k: v for k, v in ev.items() if k != "time"} == {
        "type": "event", "kind": "damaged", "line": 4, "offset": data.index(bad),
        "bytes": len(bad), "sha256": sha, "copy": copy.name, "lost_seq": [3],
        "keys": ["S1/Q2"], "keys_from": "legible",
        "message": f"line 4 damaged, dropped ({len(bad)} bytes, sha256 {sha}; its bytes stay in "
                   f"the journal, a copy in {copy.name}; record seq 3 lost; the stop(s) named in "
                   "it: S1/Q2)"}
    recs = read_journal(path)
    assert recs[-1]["seq"] == 6 and recs[-1]["kind"] == "damaged"
    assert path.read_bytes().startswith(data)
    with Journal.open(path, drop_damaged=True) as j:  # acknowledged now: nothing to drop
        assert j.dropped == [] and j.next_seq == 7


def test_the_drop_message_says_how_many_records_were_lost(tmp_path: Path) -> None:
    path = tmp_path / "j"
    lines = [line(r) for r in (HEADER, {"seq": 1, "type": "start"}, {"seq": 2, "type": "e"},
                               {"seq": 5, "type": "e"})]
    path.write_bytes(lines[0] + lines[1] + lines[2] + b"junk\n" + lines[3])
    with Journal.open(path, drop_damaged=True) as j:
        (ev,) = j.dropped
    assert ev["lost_seq"] == [3, 4] and "; records seq 3..4 lost; " in ev["message"]
    assert ev["keys"] == [] and ev["keys_from"] == "neighbours"
    assert ev["message"].endswith("; its stop not legible: the stops of the records around it)")
    path.write_bytes(lines[0] + lines[1] + lines[2] + b"junk\n"
                     + line({"seq": 3, "type": "station_end"}))
    with Journal.open(path, drop_damaged=True) as j:
        (ev,) = j.dropped
    assert ev["lost_seq"] == [] and "; no record lost (a line added); " in ev["message"]
    path.write_bytes(lines[0] + lines[1] + b'"type":"station_begin"\n'
                     + line({"seq": 3, "type": "e"}))
    with Journal.open(path, drop_damaged=True) as j:
        (ev,) = j.dropped
    assert ev["keys_from"] == "keyless" and ev["message"].endswith("; a record of no stop)")


def test_a_copy_already_holding_the_bytes_is_kept_another_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "j"
    data = damaged_journal(path)
    copy = tmp_path / "j.line4.damaged"
    copy.write_bytes(data.splitlines()[3])  # an earlier drop stopped before its event
    with Journal.open(path, drop_damaged=True) as j:
        assert len(j.dropped) == 1
    damaged_journal(path)
    copy.chmod(0o644)
    copy.write_bytes(b"other bytes")
    with pytest.raises(InputError, match="exists and does not hold the damaged line's bytes") \
            as e:
        Journal.open(path, drop_damaged=True)
    assert e.value.path == str(copy) and path.read_bytes() == data
    copy.unlink()
    copy.mkdir()  # a folder in the way: cannot be read as the copy
    with pytest.raises(InputError, match="exists and does not hold"):
        Journal.open(path, drop_damaged=True)


def test_a_lost_start_record_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    path = tmp_path / "j"
    lines = [line(r) for r in (HEADER, {"seq": 1, "type": "start"}, {"seq": 2, "type": "e"})]
    data = lines[0] + b"junk\n" + lines[2]
    path.write_bytes(data)
    with pytest.raises(InputError, match="held the run's start record") as e:
        Journal.open(path, drop_damaged=True)
    assert e.value.line == 2 and path.read_bytes() == data
    assert not list(tmp_path.glob("*.damaged"))
    # the start record intact, a later line lost: recoverable
    path.write_bytes(lines[0] + lines[1] + b"junk\n" + line({"seq": 3, "type": "e"}))
    with Journal.open(path, drop_damaged=True) as j:
        assert len(j.dropped) == 1
    # a journal with no start record whose damaged line did not hold seq 1
    path.write_bytes(lines[0] + line({"seq": 1, "type": "e"}) + b"junk\n"
                     + line({"seq": 3, "type": "e"}))
    with Journal.open(path, drop_damaged=True) as j:
        assert j.dropped[0]["lost_seq"] == [2]


def test_a_skip_chosen_whose_skip_event_was_lost_is_kept_skipped(tmp_path: Path) -> None:
    """Only a ``choice`` of skip with no later reading, skip or reopen of its key."""
    path = tmp_path / "j"
    recs = [HEADER, {"seq": 1, "type": "start"},
            {"seq": 2, "type": "event", "kind": "choice", "message": "skip", "key": "A"},
            {"seq": 3, "type": "event", "kind": "choice", "message": "skip", "key": "B"},
            {"seq": 4, "type": "reading", "key": "B"},
            {"seq": 5, "type": "event", "kind": "choice", "message": "skip", "key": "C"},
            {"seq": 6, "type": "event", "kind": "skip", "key": "C", "by": "technician"},
            {"seq": 7, "type": "event", "kind": "choice", "message": "retry", "key": "D"},
            {"seq": 8, "type": "event", "kind": "choice", "message": "skip", "key": "E"},
            {"seq": 9, "type": "event", "kind": "reopen", "key": "E"},
            {"seq": 10, "type": "event", "kind": "choice", "message": "skip", "key": 11},
            {"seq": 11, "type": "event", "kind": "choice", "message": "skip", "key": "F"}]
    path.write_bytes(b"".join(line(r) for r in recs) + b"junk\n"
                     + line({"seq": 13, "type": "e"}))
    with Journal.open(path, drop_damaged=True):
        pass
    added = [r for r in read_journal(path) if r["seq"] > 13]
    assert [r["kind"] for r in added] == ["damaged", "skip", "skip"]
    assert [r["key"] for r in added[1:]] == ["A", "F"]
    assert added[1]["message"] == ("stop A: skip chosen (seq 2) but its skip record is in a "
                                   "damaged line: kept skipped until confirmed")
    assert "by" not in added[1]
    # without a damaged line nothing is added
    path.write_bytes(b"".join(line(r) for r in recs))
    with Journal.open(path) as j:
        assert j.next_seq == 12
    assert len(read_journal(path)) == 12


# -- the survivors of the first mutmut run -------------------------------------------------------
def test_only_a_reopen_takes_a_skip_back() -> None:
    """Later events of a skipped stop's key (a choice, an interruption) leave it skipped; a
    reopen of a key never skipped, or a skip confirmed by the technician with nothing pending,
    changes nothing."""
    recs = [{"type": "event", "kind": "skip", "key": "B"},
            {"type": "event", "kind": "choice", "message": "retry", "key": "B"},
            {"type": "event", "kind": "interruption", "key": "B"},
            {"type": "station_end", "kind": "reopen", "key": "B"}]  # not an event
    assert completed_keys(recs) == {"B"}
    assert unconfirmed_skips(recs) == ["B"]
    assert unconfirmed_skips([{"type": "event", "kind": "reopen", "key": "Z"},
                              {"type": "event", "kind": "skip", "key": "Y", "by": "technician"},
                              {"type": "reading", "key": "X"}]) == []


def test_used_segments_after_a_record_of_no_station_and_a_station_with_homes_only() -> None:
    recs = [{"seq": 0, "type": "journal"}, {"type": "start"},
            {"type": "event", "kind": "home", "station": "S1"},
            {"type": "event", "kind": "home", "station": "S1"},
            {"type": "reading", "station": "S2", "segment": "S2.3"}]
    assert used_segments(recs) == {"S1": 2, "S2": 3}


def test_a_copy_that_cannot_be_made_is_refused_naming_it(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "j"
    data = damaged_journal(path)
    copy = tmp_path / "j.line4.damaged"
    copy.write_bytes(b"other bytes")
    with pytest.raises(InputError) as e:
        Journal.open(path, drop_damaged=True)
    assert e.value.message == ("exists and does not hold the damaged line's bytes: move it "
                               "away, then resume again")
    assert e.value.path == str(copy)
    copy.unlink()
    real = os.open

    def refuse(p, flags, *args, **kw):
        if str(p).endswith(".damaged"):
            raise PermissionError(13, "Permission denied")
        return real(p, flags, *args, **kw)

    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(InputError) as e:
        Journal.open(path, drop_damaged=True)
    assert e.value.message == "cannot write the copy of a damaged line (Permission denied)"
    assert e.value.path == str(copy) and path.read_bytes() == data


def test_the_copy_of_a_damaged_line_survives_short_writes(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "j"
    data = damaged_journal(path)
    real = os.write
    calls = [0]

    def short(fd, chunk):  # at most 5 bytes a call (a signal, a pipe), and never for ever
        calls[0] += 1
        assert calls[0] < 10_000
        return real(fd, chunk[:5])

    monkeypatch.setattr(os, "write", short)
    with Journal.open(path, drop_damaged=True):
        pass
    assert (tmp_path / "j.line4.damaged").read_bytes() == data.splitlines()[3]


def test_a_lost_skip_is_kept_whatever_other_events_of_its_stop_follow(tmp_path: Path) -> None:
    """Only a reading, a skip or a reopen of the key settles a chosen skip."""
    path = tmp_path / "j"
    recs = [HEADER, {"seq": 1, "type": "start"},
            {"seq": 2, "type": "event", "kind": "choice", "message": "skip", "key": "A"},
            {"seq": 3, "type": "event", "kind": "interruption", "key": "A"},
            {"seq": 4, "type": "station_end", "kind": "skip", "key": "A"}]
    path.write_bytes(b"".join(line(r) for r in recs) + b"junk\n"
                     + line({"seq": 6, "type": "e"}))
    with Journal.open(path, drop_damaged=True):
        pass
    added = [r for r in read_journal(path) if r["seq"] > 6]
    assert [r["kind"] for r in added] == ["damaged", "skip"] and added[1]["key"] == "A"


def test_a_key_with_bytes_that_are_not_utf8_is_still_legible() -> None:
    d = jm.DamagedLine(3, 0, b'"type":"reading","key":"S1/P\xff1"', 1, 1, 3, False)
    assert damaged_keys([], d) == (["S1/P\ufffd1"], "legible")


def test_the_start_record_kept_anywhere_makes_a_lost_seq_1_recoverable(tmp_path: Path
                                                                       ) -> None:
    """The refusal is for a lost start record: a journal whose start record is intact (not at
    seq 1) drops a damaged line that held seq 1; the refusal names the file, line and why."""
    path = tmp_path / "j"
    path.write_bytes(line(HEADER) + b"junk\n" + line({"seq": 2, "type": "start"}))
    with Journal.open(path, drop_damaged=True) as j:
        assert j.dropped[0]["lost_seq"] == [1]
    path.write_bytes(line(HEADER) + b"junk\n" + line({"seq": 2, "type": "e"}))
    with pytest.raises(InputError) as e:
        Journal.open(path, drop_damaged=True)
    assert (e.value.path, e.value.line) == (str(path), 2)
    assert e.value.message == (
        "this damaged line held the run's start record (plan, operator, tracker identity and "
        "calibration, software): without it the readings cannot be traced, so the run cannot "
        "be recovered; keep the journal as evidence and start a new session")


def test_the_drop_message_lists_every_key(tmp_path: Path) -> None:
    path = tmp_path / "j"
    recs = [HEADER, {"seq": 1, "type": "start"}, {"seq": 2, "type": "reading", "key": "S1/P1"}]
    path.write_bytes(b"".join(line(r) for r in recs) + b"junk\n"
                     + line({"seq": 4, "type": "reading", "key": "S1/P3"}))
    with Journal.open(path, drop_damaged=True) as j:
        (ev,) = j.dropped
    assert ev["keys"] == ["S1/P1", "S1/P3"]
    assert ev["message"].endswith("; its stop not legible: the stops of the records around it: "
                                  "S1/P1, S1/P3)")
