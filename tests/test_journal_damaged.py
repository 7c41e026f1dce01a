"""Damaged journal lines (review 2, finding 23): refused with the way out, dropped by a resume
with ``drop_damaged`` without changing a byte of the journal, their bytes kept in a side file
and named (line, SHA-256) by a ``damaged`` event that later readers check.

Truth: the records as written (tests/test_session.py::run_journal, a journal shaped like the
run engine's) and bit flips placed by hypothesis. CRC-32 detects every error of up to 3 bits
in lines this short (its Hamming distance is 4 up to 91 607 bits), so one flip per line is
always caught; a flipped newline merges two lines (both lost), a byte flipped into a newline
splits one (two damaged lines, one record lost). A flip of a checksum letter's case ("a" to
"A") leaves the record intact, but is a changed byte too and refused as such (hypothesis found
it: the reader had parsed the hex case-insensitively); 400 examples passed once."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.errors import InputError
from app.journal import Journal, read_journal, used_segments
from tests.test_session import run_journal


def lines_of(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True)


def flipped(data: bytes, at: list[tuple[int, int, int]]) -> tuple[bytes, set[int]]:
    """``data`` with one bit flipped per (line index, position in the line, bit): the bytes and
    the 0-based indices of the lines whose record is lost (the flipped line; the next one too
    when the flip hit the newline)."""
    lines = lines_of(data)
    out, lost = bytearray(data), set()
    starts = [sum(len(x) for x in lines[:i]) for i in range(len(lines))]
    for i, pos, bit in at:
        pos = pos % len(lines[i])
        out[starts[i] + pos] ^= 1 << bit
        lost.add(i)
        if lines[i][pos:pos + 1] == b"\n":
            lost.add(i + 1)
    return bytes(out), lost


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(2, 27), st.integers(0, 10_000), st.integers(0, 7)),
                min_size=1, max_size=4, unique_by=lambda f: f[0]))
def test_damaged_lines_are_refused_then_dropped_keeping_every_byte(tmp_path_factory, flips
                                                                   ) -> None:
    folder = tmp_path_factory.mktemp("j")
    path = folder / "run.h5.journal"
    run_journal(path).close()  # 30 lines: header, start, 3 × (begin, home, 6 readings, end), stop
    original = path.read_bytes()
    written = list(read_journal(path))
    assert len(lines_of(original)) == 30  # line 29's newline merges into 30, the last: torn
    damaged, lost = flipped(original, flips)
    path.write_bytes(damaged)
    with pytest.raises(InputError, match="--resume --drop-damaged") as info:
        read_journal(path)
    assert info.value.path == str(path)
    first = info.value.line  # the first damaged line, numbered in the damaged file
    assert lines_of(damaged)[first - 1] not in lines_of(original)
    with pytest.raises(InputError, match="--drop-damaged"):
        Journal.open(path)
    assert path.read_bytes() == damaged  # a refusal writes nothing

    with Journal.open(path, drop_damaged=True) as j:
        kept = [r for i, r in enumerate(written) if i not in lost]
        assert list(j.recovered) == kept  # every intact record, in order
        j.append({"type": "event", "kind": "resume", "message": "resumed"})
    after = path.read_bytes()
    assert after.startswith(damaged)  # never rewritten: only appended to
    events = [r for r in read_journal(path) if r.get("kind") == "damaged"]
    by_line = {i + 1: line.rstrip(b"\n") for i, line in enumerate(lines_of(damaged))}
    for e in events:
        data = by_line[e["line"]]
        assert e["sha256"] == hashlib.sha256(data).hexdigest() and e["bytes"] == len(data)
        assert (folder / e["copy"]).read_bytes() == data
        assert f"line {e['line']} damaged, dropped" in e["message"]
    lost_seq = sorted({s for e in events for s in e["lost_seq"]})
    assert lost_seq == sorted(written[i]["seq"] for i in lost)
    again = read_journal(path)  # the dropped lines are acknowledged: readable from now on
    assert [r for r in again if r.get("kind") not in ("damaged", "resume")] == kept
    assert again[-1]["seq"] == written[-1]["seq"] + len(events) + 1  # seq goes on, no reuse
    with Journal.open(path, drop_damaged=True) as j:  # nothing new to drop
        assert j.dropped == []


def test_an_acknowledged_line_damaged_again_is_refused(tmp_path: Path) -> None:
    """The ``damaged`` event names the bytes it dropped: the same line changed afterwards (or
    another line put in its place) is damage again."""
    path = tmp_path / "run.h5.journal"
    run_journal(path).close()
    data, _ = flipped(path.read_bytes(), [(10, 40, 3)])
    path.write_bytes(data)
    Journal.open(path, drop_damaged=True).close()
    assert read_journal(path).damaged[0].acknowledged
    again, _ = flipped(path.read_bytes(), [(10, 41, 2)])
    path.write_bytes(again)
    with pytest.raises(InputError, match="drop-damaged") as info:
        read_journal(path)
    assert info.value.line == 11


def test_header_or_start_record_damaged_is_not_recoverable(tmp_path: Path) -> None:
    """The header says what the file is; the start record holds the run's traceability (plan,
    operator, tracker identity and calibration): refused with why, nothing written."""
    path = tmp_path / "run.h5.journal"
    run_journal(path).close()
    original = path.read_bytes()
    for line, match in ((0, "header line is damaged"), (1, "held the run's start record")):
        data, _ = flipped(original, [(line, 30, 1)])
        path.write_bytes(data)
        with pytest.raises(InputError, match=match) as info:
            Journal.open(path, drop_damaged=True)
        assert info.value.line == line + 1
        assert path.read_bytes() == data
        assert not list(tmp_path.glob("*.damaged"))


def test_a_lost_home_does_not_let_its_segment_name_be_reused(tmp_path: Path) -> None:
    """A ``home`` event in a damaged line: the readings still name its segment, and the next
    home at that station must start another one (the same name would merge two dead paths)."""
    records = [{"type": "event", "kind": "home", "station": "S1", "segment": "S1"},
               {"type": "reading", "station": "S1", "segment": "S1"},
               {"type": "reading", "station": "S1", "segment": "S1.2"},  # its home lost
               {"type": "reading", "station": "S2", "segment": "S2"}]  # likewise
    assert used_segments(records) == {"S1": 2, "S2": 1}


def test_a_technicians_skip_in_a_damaged_line_stays_skipped_until_confirmed(tmp_path) -> None:
    """The engine journals ``choice`` skip, then the ``skip`` event. The skip event lost in a
    damaged line would send the machine to a stop the technician chose to leave (a clamp in the
    way): it is journaled again as a skip without ``by``, which an attended resume asks about
    and ``--yes`` keeps (app/cli/run.py::settle_unconfirmed_skips)."""
    from app.journal import completed_keys, unconfirmed_skips

    path = tmp_path / "run.h5.journal"
    with run_journal(path, n_points=3, stations=("S1",)) as j:
        j.append({"type": "event", "kind": "choice", "message": "skip", "key": "S1/o1/P09/r0"})
        j.append({"type": "event", "kind": "skip", "key": "S1/o1/P09/r0", "by": "technician",
                  "message": "stop S1/o1/P09/r0 skipped"})
        j.append({"type": "event", "kind": "prompt", "message": "next"})
    n = len(lines_of(path.read_bytes()))
    data, _ = flipped(path.read_bytes(), [(n - 2, 20, 5)])  # the skip event
    path.write_bytes(data)
    Journal.open(path, drop_damaged=True).close()
    records = read_journal(path)
    assert unconfirmed_skips(records) == ["S1/o1/P09/r0"]
    assert "S1/o1/P09/r0" in completed_keys(records)  # not measured unless confirmed
    kept = [r for r in records if r.get("kind") == "skip"]
    assert len(kept) == 1 and "damaged line" in kept[0]["message"] and "by" not in kept[0]
