"""``volmap run --resume --drop-damaged`` on real journals of simulated runs (review 2, finding
23): a journal damaged in the middle is refused with the way out named; the resume that drops
the damaged lines keeps every byte, measures the stops they belonged to again, and its session
solves to the simulator's truth.

Truth: the World's error model (tests/test_run.py); the journal is a real run's, cut at a line
boundary inside station S3 (what a SIGKILL there leaves), then damaged by bit flips.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

import numpy as np

from app.journal import Journal, read_journal
from app.session import read_session
from procedures.plan import load_plan
from tests.test_run import (
    SMALL,
    found_is_truth_within_the_full_covariance,
    planned_keys,
    run_args,
    solve,
    volmap,
    write_plan,
)
from tests.test_run import make_world as make_world  # the fixture

__all__ = ["make_world"]


def line_of(lines: list[bytes], test) -> int:
    """Index of the first line whose record passes ``test`` (records read from the line)."""
    for i, line in enumerate(lines):
        if test(json.loads(line)["record"]):
            return i
    raise AssertionError("no such line")


def flip(lines: list[bytes], i: int, at: bytes | int, bit: int = 0) -> None:
    """Flip one bit of line ``i``, at the first occurrence of ``at`` or at byte ``at``."""
    pos = at if isinstance(at, int) else lines[i].index(at)
    line = bytearray(lines[i])
    line[pos] ^= 1 << bit
    lines[i] = bytes(line)


def a_run(folder: Path, world) -> tuple[Path, Path, object, Path, list[bytes]]:
    """A finished run of the 5-station plan (24 stops each) on ``world``: plan, session,
    world, journal and the journal's lines."""
    plan = write_plan(folder)
    session = folder / "session.h5"
    assert volmap(*run_args(world, plan, session)) == 0
    journal = Journal.journal_path(session)
    return plan, session, world, journal, journal.read_bytes().splitlines(keepends=True)


def solves_to_the_truth(plan: Path, session: Path, world, capsys) -> None:
    """``volmap solve`` of the session finds the World's errors within the full covariance."""
    found = solve(session, capsys)
    by_id = {p.id: p for p in load_plan(plan).points()}
    commanded = np.array([by_id[p].commanded for p in found["point"]])
    t = np.array([by_id[p].t for p in found["point"]])
    truth = np.array([world.model.error(c, tt)[0] for c, tt in zip(commanded, t, strict=True)])
    found_is_truth_within_the_full_covariance(load_plan(plan), session, found, truth)


def test_a_damaged_journal_resumes_with_drop_damaged_to_the_truth(tmp_path: Path, capsys,
                                                                  make_world) -> None:
    plan, session, world, journal, lines = a_run(tmp_path, make_world(seed=4))

    def reading(station: str, n: int):
        return lambda r: r["type"] == "reading" and r["key"] == f"{station}/P1-{n + 1:02d}:1"

    cut = line_of(lines, reading("S3", 9))  # killed inside S3: its stops from P1-10 on left
    lines = lines[:cut]
    session.unlink()
    s1 = line_of(lines, reading("S1", 5))
    s2_home = line_of(lines, lambda r: r.get("kind") == "home" and r["station"] == "S2")
    s2 = line_of(lines, reading("S2", 3))
    s3_begin = line_of(lines, lambda r: r["type"] == "station_begin" and r["station"] == "S3")
    s3 = line_of(lines, reading("S3", 2))
    lost_keys = {n: json.loads(lines[n])["record"]["key"] for n in (s1, s2, s2 + 1, s3)}
    flip(lines, s1, b'"distance":', 1)  # a digit of S1's reading: its key still legible
    flip(lines, s2_home, 10, 2)  # the checksum of S2's first home
    flip(lines, s2, len(lines[s2]) - 1, 2)  # S2's newline: two readings in one damaged line
    flip(lines, s3_begin, b'"position"', 0)  # the station change to S3
    flip(lines, s3, b'"key":"S3/', 3)  # the key of a reading in S3: no longer legible as S3's
    damaged = b"".join(lines)
    journal.write_bytes(damaged)

    capsys.readouterr()
    assert volmap(*run_args(world, plan, session, "--resume")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"line {s1 + 1}:" in err and "--drop-damaged" in err, err
    assert journal.read_bytes() == damaged and not session.exists()

    assert volmap(*run_args(world, plan, session, "--resume", "--drop-damaged")) == 0
    out = " ".join(capsys.readouterr().err.split())
    final = journal.read_bytes()
    assert final.startswith(damaged)  # not a byte of the damaged journal changed
    records = read_journal(journal)  # readable: every damaged line acknowledged
    dropped = [r for r in records if r.get("kind") == "damaged"]
    # numbered in the damaged file: after S2's merged lines one less
    assert [d["line"] for d in dropped] == [s1 + 1, s2_home + 1, s2 + 1, s3_begin, s3]
    in_file = damaged.split(b"\n")
    for d in dropped:
        data = in_file[d["line"] - 1]
        assert d["sha256"] == hashlib.sha256(data).hexdigest() and d["bytes"] == len(data)
        assert (tmp_path / d["copy"]).read_bytes() == data
        assert f"dropped damaged journal line {d['line']}" in out
    assert [len(d["lost_seq"]) for d in dropped] == [1, 1, 2, 1, 1]

    stored = read_session(session)
    obs = stored.observations
    keys = planned_keys(plan)
    # S1 and S2 are finished (the run was at S3): their lost stops are dropped, not measured
    # again from a new placement journaled as the old station (review 3, finding 1)
    gone = {lost_keys[n] for n in (s1, s2, s2 + 1)}
    assert sorted(obs["key"]) == sorted(set(keys) - gone)  # every other stop once
    assert [d["keys_from"] for d in dropped] == ["legible", "keyless", "legible", "keyless",
                                                 "neighbours"]
    said = {e["key"]: e["message"] for e in records if e.get("kind") == "not_remeasured"}
    assert set(said) == gone, said
    assert "station S1 is finished (its station_end is journaled; 23 of its readings kept)" \
        in said[lost_keys[s1]], said
    assert "station S2 is finished" in said[lost_keys[s2]] and "22 of its readings" \
        in said[lost_keys[s2]], said
    for message in said.values():
        assert message in out
    resumed = [r for r in records if r["seq"] > dropped[0]["seq"]]
    assert [r["station"] for r in resumed if r["type"] == "station_begin"] == ["S3", "S4", "S5"]
    again = {e["key"]: e["message"] for e in records if e.get("kind") == "remeasure"}
    p = lost_keys[s3].split("-")[0]  # S3's illegible stop: both its neighbours again
    assert set(again) == {f"{p}-02:1", f"{p}-04:1"}, again
    new = [r for r in resumed if r.get("type") == "reading"]
    assert lost_keys[s3] in {r["key"] for r in new}  # the station the run was at: measured
    sizes = obs.groupby(["station", "segment"]).size()
    assert sizes.min() >= 2, sizes[sizes < 2]
    # the resumed segment is a new one: no segment of S1 or S2 was opened again
    segments = Counter(obs["segment"])
    assert "S3.2" in segments and not {"S1.2", "S2.2"} & set(segments), segments
    by_segment = obs.groupby("segment")["station"].nunique()
    assert by_segment.max() == 1

    solves_to_the_truth(plan, session, world, capsys)


def test_a_lost_start_record_is_refused_and_nothing_written(tmp_path: Path, capsys,
                                                            make_world) -> None:
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    world = make_world(seed=5)
    assert volmap(*run_args(world, plan, session)) == 0
    journal = Journal.journal_path(session)
    lines = journal.read_bytes().splitlines(keepends=True)
    session.unlink()
    for line, why in ((1, "start record"), (0, "header line is damaged")):
        damaged = list(lines)
        flip(damaged, line, b'"seq"', 1)
        journal.write_bytes(b"".join(damaged))
        capsys.readouterr()
        assert volmap(*run_args(world, plan, session, "--resume", "--drop-damaged")) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"line {line + 1}:" in err and why in err, err
        assert journal.read_bytes() == b"".join(damaged) and not session.exists()
        assert not list(tmp_path.glob("*.damaged"))


def test_which_stops_are_measured_again(tmp_path: Path) -> None:
    """measure_damaged on hand-made records of the SMALL plan (2 stations × 8 stops, relative
    distances): a stop named by a dropped line, a redo whose new reading was lost, and nothing
    once a reading was taken after the drop (a resume killed before it got there is made good
    by the next); one stop left alone at a station gets a partner."""
    from app.cli.damaged import measure_damaged
    from app.journal import completed_keys

    plan = load_plan(write_plan(tmp_path, **SMALL))
    keys = planned_keys(plan.path)
    s1 = [k for k in keys if k.startswith("S1/")]
    records: list[dict] = [{"seq": 0, "type": "journal"}, {"seq": 1, "type": "start"}]

    def add(**r) -> None:
        records.append({"seq": len(records), **r})

    for k in keys:
        add(type="reading", key=k, station=k.split("/")[0], segment=k.split("/")[0])
    add(type="event", kind="redo", key=s1[2])  # its second reading: in the damaged line
    add(type="event", kind="damaged", line=40, keys=[s1[5]], keys_from="legible")
    done = completed_keys(records)
    again = measure_damaged(plan, None, records, done)
    assert list(again) == [s1[2], s1[5]], again
    assert "redone" in again[s1[2]] and "line 40" in again[s1[5]]
    # the resume that measured s1[2] was killed: s1[5] is measured by the next, with a partner
    add(type="reading", key=s1[2], station="S1", segment="S1.2")
    again = measure_damaged(plan, None, records, done)
    assert list(again) == [s1[5], s1[6]] and "the only stop left" in again[s1[6]], again
    # S1 finished (the run went on): neither the stop nor a partner is measured again there
    assert measure_damaged(plan, None, records, done, {"S1": "its station_end is journaled"}) \
        == {}
    add(type="reading", key=s1[5], station="S1", segment="S1.2")
    assert measure_damaged(plan, None, records, done) == {}


def test_a_damaged_line_of_a_finished_run_is_dropped_not_measured_again(tmp_path: Path, capsys,
                                                                      make_world) -> None:
    """Review 3, finding 1: a finished run, one reading of station S1 damaged (one bit of its
    distance). The resume does not send the tracker back to S1 (a new placement the network
    would take for the original station): the stop is dropped and the event says why, S1's
    other readings stay in the session as they were (none re-measured as a partner), the run
    finishes, and the session solves to the simulator's truth. A second resume changes
    nothing."""
    plan, session, world, journal, lines = a_run(tmp_path, make_world(seed=6))
    session.unlink()
    hit = line_of(lines, lambda r: r["type"] == "reading" and r["key"] == "S1/P1-05:1")
    flip(lines, hit, b'"distance":', 1)
    journal.write_bytes(b"".join(lines))
    intact = [json.loads(x)["record"] for i, x in enumerate(lines) if i != hit]
    before = {r["key"]: (r["time"], r["distance"]) for r in intact if r["type"] == "reading"}

    capsys.readouterr()
    assert volmap(*run_args(world, plan, session, "--resume", "--drop-damaged")) == 0
    shown = capsys.readouterr()
    out = " ".join((shown.err + shown.out).split())
    assert "all 120 stops are done already" in out, out
    assert "finished: 119 readings (0 stops skipped, 1 damaged stop of finished stations " \
        "dropped)" in out, out
    records = read_journal(journal)
    damaged = next(r for r in records if r.get("kind") == "damaged")
    resumed = [r for r in records if r["seq"] > damaged["seq"]]
    assert not [r for r in resumed if r["type"] in ("station_begin", "reading")], resumed
    assert not [r for r in records if r.get("kind") == "remeasure"]
    said = [r for r in records if r.get("kind") == "not_remeasured"]
    assert [r["key"] for r in said] == ["S1/P1-05:1"]
    assert said[0]["message"].startswith("S1/P1-05:1 not measured again: station S1 is "
                                         "finished (its station_end is journaled; 23 of its "
                                         "readings kept)"), said
    assert said[0]["message"] in out
    assert records[-1]["type"] == "stop" and records[-1]["status"] == "finished"

    obs = read_session(session).observations
    assert sorted(obs["key"]) == sorted(set(planned_keys(plan)) - {"S1/P1-05:1"})
    taken = zip(obs["key"], zip(obs["time"], obs["distance"], strict=True), strict=True)
    assert dict(taken) == before  # the intact readings, as taken (none re-measured)
    solves_to_the_truth(plan, session, world, capsys)

    n = len(read_journal(journal))
    assert volmap(*run_args(world, plan, session, "--resume", "--drop-damaged")) == 0
    again = read_journal(journal)[n:]
    assert not [r for r in again if r.get("kind") in ("not_remeasured", "remeasure")
                or r["type"] in ("station_begin", "reading")], again
