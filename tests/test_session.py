"""Tests for the session journal (app.journal), the HDF5 session (app.session) and
``volmap import`` / ``volmap export`` (app.cli.session)."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

import app.cli
from app import journal as journal_mod
from app import session as session_mod
from app.errors import InputError
from app.journal import Journal, completed_keys, read_journal
from app.measurements import read_measurements
from app.session import (
    OBSERVATION_COLUMNS,
    build_session,
    export_csv,
    read_session,
    session_from_table,
    session_to_table,
    write_results,
)
from app.simulation import seed000

ROOT = Path(__file__).resolve().parents[1]
MACHINE = '[machine]\nname = "Bridge CMM 1"\n\n[axes.X]\nmin = 0\nmax = 1000\npitch = 50\n'
PLAN = '[plan]\nname = "seed-000 grid"\nmachine = "cmm.toml"\n'


# -- helpers ------------------------------------------------------------------------------------
def reading(key: str, station: str, point: str, distance: float, **extra) -> dict:
    record = {"type": "reading", "key": key, "station": station, "segment": station,
              "point": point, "offset": "o1", "x": 10.0 * len(point), "y": 2.0, "z": -3.0,
              "tx": 0.0, "ty": 0.0, "tz": 25.0, "distance": distance, "hz": math.nan,
              "vt": math.nan, "std": 1.5e-4, "samples": 10, "temperature": 20.1,
              "pressure": 101325.0, "humidity": 45.0, "time": 1.7e9}  # fmt: skip
    return record | extra


def run_journal(path: Path, n_points: int = 6, stations: tuple[str, ...] = ("S1", "S2", "S3"),
                ) -> Journal:  # fmt: skip
    """A journal shaped like the run engine's: start, stations, homes, readings, stop."""
    j = Journal.create(path, {"plan": "plan.toml", "session": "run.h5"})
    j.append({"type": "start", "plan": "seed-000 grid", "machine": "Bridge CMM 1",
              "operator": "Ana", "software": "volmap 0.1.0", "distance": "relative"})
    rng = np.random.default_rng(0)
    for s in stations:
        j.append({"type": "station_begin", "station": s, "position": [1.0, 2.0, 3.0]})
        j.append({"type": "event", "kind": "home", "station": s, "segment": s,
                  "message": "interferometer homed"})
        for i in range(n_points):
            p = f"P{i + 1:02d}"
            extra = {"hz": float(rng.uniform(-170, 170)), "vt": float(rng.uniform(10, 170))}
            j.append(reading(f"{s}/o1/{p}/r0", s, p, float(rng.uniform(-300, 300)),
                             **(extra if s == "S2" else {})))  # fmt: skip
        j.append({"type": "station_end", "station": s})
    j.append({"type": "stop", "status": "finished", "message": "run finished"})
    return j


# -- journal ------------------------------------------------------------------------------------
def test_journal_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run.h5.journal"
    assert Journal.journal_path(tmp_path / "run.h5") == path
    with run_journal(path) as j:
        assert j.next_seq == 1 + 1 + 3 * (3 + 6) + 1
    records = read_journal(path)
    assert not records.torn
    assert [r["seq"] for r in records] == list(range(len(records)))
    assert records[0]["type"] == "journal" and records[0]["format"] == "volmap.journal"
    assert records[0]["header"] == {"plan": "plan.toml", "session": "run.h5"}
    assert records[1]["operator"] == "Ana"
    first = records[4]
    assert first["type"] == "reading" and first["key"] == "S1/o1/P01/r0"
    assert first["hz"] is None  # NaN is written as null
    assert all("time" in r for r in records)
    assert Journal.read(path) == records
    # every line is JSON with the CRC of its record
    for line in path.read_text(encoding="utf-8").splitlines():
        obj = json.loads(line)
        assert set(obj) == {"crc", "record"}


def test_append_fsyncs_before_it_returns(tmp_path: Path, monkeypatch) -> None:
    calls: list[str] = []
    real_write, real_fsync = os.write, os.fsync

    def write(fd, data):
        calls.append("write")
        return real_write(fd, data)

    def fsync(fd):
        calls.append("fsync")
        return real_fsync(fd)

    monkeypatch.setattr(os, "write", write)
    monkeypatch.setattr(os, "fsync", fsync)
    j = Journal.create(tmp_path / "j", {})
    assert "fsync" in calls  # the header is durable too (and the folder)
    for i in range(5):
        calls.clear()
        seq = j.append({"type": "event", "kind": "prompt", "message": f"m{i}"})
        assert seq == i + 1
        assert calls[-1] == "fsync" and calls.count("fsync") == 1
        assert "write" in calls[:-1]
    j.close()
    assert len(read_journal(tmp_path / "j")) == 6


def test_append_values(tmp_path: Path) -> None:
    j = Journal.create(tmp_path / "j")
    j.append({"type": "reading", "key": "k", "station": "S1", "point": "P1",
              "x": np.float64(1.5), "samples": np.int64(3), "v": np.array([1.0, np.nan]),
              "std": np.float64("nan"), "seq": 99, "time": 5.0})  # fmt: skip
    rec = read_journal(tmp_path / "j")[1]
    assert rec["seq"] == 1  # the journal numbers the records, not the caller
    assert rec["x"] == 1.5 and rec["samples"] == 3 and rec["v"] == [1.0, None]
    assert rec["std"] is None and rec["time"] == 5.0
    with pytest.raises(ValueError, match="type"):
        j.append({"key": "no type"})
    with pytest.raises(TypeError):
        j.append({"type": "event", "obj": object()})
    j.close()
    with pytest.raises(ValueError, match="closed"):
        j.append({"type": "event"})


def test_create_refuses_an_existing_journal(tmp_path: Path) -> None:
    path = tmp_path / "j"
    Journal.create(path, {"a": 1}).close()
    before = path.read_bytes()
    with pytest.raises(InputError, match="exists") as info:
        Journal.create(path, {"b": 2})
    assert info.value.path == str(path)
    assert path.read_bytes() == before


@pytest.mark.parametrize("tail", ["half", "no_newline", "bad_crc", "nul"])
def test_torn_last_line_is_dropped_and_cut_on_resume(tmp_path: Path, tail: str) -> None:
    path = tmp_path / "j"
    run_journal(path, n_points=2).close()
    good = read_journal(path)
    line = journal_mod._encode({"seq": len(good), "type": "event", "kind": "x", "time": 1.0})
    torn = {"half": line[: len(line) // 2], "no_newline": line[:-1],
            "bad_crc": line.replace(b'"kind":"x"', b'"kind":"y"'),
            "nul": b"\0" * 300}[tail]  # fmt: skip
    with open(path, "ab") as f:
        f.write(torn)
    records = read_journal(path)
    assert records.torn and records.torn_line == len(good) + 1
    assert list(records) == list(good)
    j = Journal.open(path)  # resume: the torn line is cut off, seq goes on
    assert j.torn and j.next_seq == len(good)
    assert completed_keys(j.recovered) == completed_keys(good)
    j.append({"type": "event", "kind": "resume", "message": "resumed"})
    j.close()
    again = read_journal(path)
    assert not again.torn and len(again) == len(good) + 1
    assert again[-1]["kind"] == "resume"


def test_mid_file_corruption_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "j"
    run_journal(path, n_points=2).close()
    lines = path.read_bytes().splitlines(keepends=True)
    bad = lines[4].replace(b"S1/o1/P01/r0", b"S1/o1/P01/r9")  # a flipped key: CRC mismatch
    path.write_bytes(b"".join([*lines[:4], bad, *lines[5:]]))
    with pytest.raises(InputError, match=r"damaged journal line.*--drop-damaged") as info:
        read_journal(path)
    assert info.value.line == 5 and info.value.path == str(path)
    with pytest.raises(InputError):
        Journal.open(path)
    # a line missing from the middle breaks the sequence
    path.write_bytes(b"".join([*lines[:4], *lines[5:]]))
    with pytest.raises(InputError, match="out of sequence") as info:
        read_journal(path)
    assert info.value.line == 5
    # a line written twice (a replayed or copied record) goes back in the sequence (review 6,
    # JN3): seq 3 where 4 is due, at line 5
    path.write_bytes(b"".join([*lines[:4], lines[3], *lines[4:]]))
    with pytest.raises(InputError, match=r"has seq 3, expected 4 \(out of sequence\)") as info:
        read_journal(path)
    assert info.value.line == 5
    # the checksum is 8 lower-case hex digits byte for byte: a letter's case changed is a
    # changed byte, a damaged line (review 6, JN2)
    at = next(i for i, ln in enumerate(lines[1:-1], 1)
              if any(c in b"abcdef" for c in ln[len(b'{"crc":"'):len(b'{"crc":"') + 8]))
    crc = slice(len(b'{"crc":"'), len(b'{"crc":"') + 8)
    upper = lines[at][:crc.start] + lines[at][crc].upper() + lines[at][crc.stop:]
    path.write_bytes(b"".join([*lines[:at], upper, *lines[at + 1:]]))
    with pytest.raises(InputError, match=r"damaged journal line") as info:
        read_journal(path)
    assert info.value.line == at + 1


def test_not_a_journal(tmp_path: Path) -> None:
    path = tmp_path / "j"
    path.write_bytes(journal_mod._encode({"seq": 0, "type": "event"}))
    with pytest.raises(InputError, match="not a volmap journal"):
        read_journal(path)
    path.write_bytes(journal_mod._encode({"seq": 0, "type": "journal", "format":
                                          "volmap.journal", "version": 2}))  # fmt: skip
    with pytest.raises(InputError, match="newer"):
        read_journal(path)
    with pytest.raises(InputError, match="not found"):
        read_journal(tmp_path / "missing")
    path.write_bytes(b'{"crc":"00')  # a crash during create: no intact header
    assert read_journal(path).torn
    with pytest.raises(InputError, match="no intact header"):
        Journal.open(path)


def test_completed_keys() -> None:
    records = [{"seq": 0, "type": "journal"},
               {"seq": 1, "type": "reading", "key": "S1/o1/P1/r0"},
               {"seq": 2, "type": "event", "kind": "interruption", "key": "S1/o1/P2/r0"},
               {"seq": 3, "type": "event", "kind": "skip", "key": "S1/o1/P2/r0"},
               {"seq": 4, "type": "reading", "key": "S1/o1/P3/r0"},
               {"seq": 5, "type": "event", "kind": "interruption", "key": "S1/o1/P4/r0"}]
    assert completed_keys(records) == {"S1/o1/P1/r0", "S1/o1/P2/r0", "S1/o1/P3/r0"}
    assert completed_keys(records, include_skipped=False) == {"S1/o1/P1/r0", "S1/o1/P3/r0"}
    assert completed_keys([]) == set()


WRITER = """
import sys
from app.journal import Journal
j = Journal.create(sys.argv[1], {})
i = 0
while True:
    seq = j.append({"type": "reading", "key": f"k{i}", "station": "S1", "point": f"P{i}",
                    "x": 0.0, "y": 0.0, "z": 0.0, "distance": float(i), "pad": "x" * (i % 997)})
    print(seq, flush=True)
    i += 1
"""


def test_sigkill_loses_nothing_acknowledged(tmp_path: Path) -> None:
    for attempt in range(3):
        path = tmp_path / f"j{attempt}"
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], cwd=ROOT,
                                stdout=subprocess.PIPE, text=True)  # fmt: skip
        acked = []
        deadline = time.monotonic() + 30
        while len(acked) < 50 + 37 * attempt and time.monotonic() < deadline:
            acked.append(int(proc.stdout.readline()))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        acked += [int(x) for x in proc.stdout.read().split()]
        records = read_journal(path)
        keys = completed_keys(records)
        assert {f"k{s - 1}" for s in acked} <= keys  # every acknowledged reading is there
        assert [r["seq"] for r in records] == list(range(len(records)))
        Journal.open(path).close()  # and the run can resume


# -- session ------------------------------------------------------------------------------------
def build(tmp_path: Path, name: str = "run.h5", **kw) -> Path:
    jpath = tmp_path / f"{name}.journal"
    if not jpath.exists():
        run_journal(jpath).close()
    return build_session(read_journal(jpath), tmp_path / name, MACHINE, PLAN, source=jpath, **kw)


def test_build_and_read_session(tmp_path: Path) -> None:
    path = build(tmp_path)
    records = read_journal(tmp_path / "run.h5.journal")
    s = read_session(path)
    readings = [r for r in records if r["type"] == "reading"]
    obs = s.observations
    assert list(obs.columns) == list(OBSERVATION_COLUMNS)
    assert len(obs) == len(readings) == 18
    for name in OBSERVATION_COLUMNS:
        expected = [math.nan if r[name] is None else r[name] for r in readings]
        if name in ("station", "segment", "point", "offset", "key", "samples"):
            assert obs[name].tolist() == expected, name
        else:  # exact floats, NaN where not recorded
            assert np.array_equal(obs[name].to_numpy(), expected, equal_nan=True), name
    assert obs["samples"].dtype == np.int64 and str(obs["station"].dtype) in ("str", "object")
    assert s.metadata == {"plan": "seed-000 grid", "session": "run.h5",
                          "machine": "Bridge CMM 1", "operator": "Ana",
                          "software": "volmap 0.1.0", "distance": "relative",
                          "started": s.metadata["started"]}  # fmt: skip
    assert s.metadata["started"].endswith("Z")
    assert s.machine_text == MACHINE and s.machine_name == "Bridge CMM 1"
    assert s.plan_text == PLAN and s.plan_name == "seed-000 grid"
    assert s.schema_version == 1 and s.software == "volmap 0.1.0"
    assert s.source.startswith("journal ")
    events = s.event_records()
    assert [e["type"] for e in events][:4] == ["journal", "start", "station_begin", "event"]
    assert events[-1]["type"] == "stop" and events[-1]["kind"] == "finished"
    assert events[3]["kind"] == "home" and events[3]["segment"] == "S1"
    assert events[2]["position"] == [1.0, 2.0, 3.0]
    assert [e["seq"] for e in events] == [r["seq"] for r in records if r["type"] != "reading"]
    assert s.results == {}
    with h5py.File(path) as f:
        assert f.attrs["schema"] == "volmap.session" and f.attrs["schema_version"] == 1
        assert f["observations/distance"].attrs["unit"] == "mm"
        assert set(f) == {"machine", "plan", "observations", "events", "metadata", "results"}


def test_later_reading_of_a_key_wins(tmp_path: Path) -> None:
    records = list(read_journal(_journal(tmp_path)))
    again = dict(records[4], seq=len(records), distance=-1.25)
    s = read_session(build_session([*records, again], tmp_path / "x.h5"))
    assert len(s.observations) == 18
    row = s.observations[s.observations["key"] == again["key"]]
    assert row["distance"].tolist() == [-1.25]


def _journal(tmp_path: Path) -> Path:
    path = tmp_path / "j.journal"
    if not path.exists():
        run_journal(path).close()
    return path


@pytest.mark.parametrize(("field", "value", "phrase"),
                         [("distance", None, "no 'distance'"), ("x", "1.0", "not a number"),
                          ("key", None, "no 'key'"), ("station", "", "no 'station'"),
                          ("y", math.inf, "not finite")])  # fmt: skip
def test_bad_reading_is_refused(tmp_path: Path, field: str, value, phrase: str) -> None:
    records = list(read_journal(_journal(tmp_path)))
    records[4] = dict(records[4], **{field: value})
    with pytest.raises(InputError, match=phrase) as info:
        build_session(records, tmp_path / "x.h5", source="J")
    assert info.value.path == "J"
    assert not (tmp_path / "x.h5").exists()


def test_never_overwritten_without_permission(tmp_path: Path) -> None:
    path = build(tmp_path)
    before = path.read_bytes()
    with pytest.raises(InputError, match="exists"):
        build(tmp_path)
    assert path.read_bytes() == before
    build(tmp_path, overwrite=True)  # the run's own resume
    assert read_session(path).observations.shape[0] == 18


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".tmp-" in p.name)


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path: Path, monkeypatch) -> None:
    path = build(tmp_path)
    before = path.read_bytes()
    real = session_mod._write_observations

    def half_then_fail(group, *args):
        real(group, *args)  # most of the file is written ...
        raise RuntimeError("disk on fire")  # ... then the writer dies

    monkeypatch.setattr(session_mod, "_write_observations", half_then_fail)
    with pytest.raises(RuntimeError, match="disk on fire"):
        build(tmp_path, overwrite=True)
    assert path.read_bytes() == before
    assert _leftovers(tmp_path) == []
    monkeypatch.undo()

    # the same for results
    def fail(*args):
        raise RuntimeError("solver crashed while storing")

    monkeypatch.setattr(session_mod, "_write_tree", fail)
    with pytest.raises(RuntimeError, match="storing"):
        write_results(path, "solve", {"a": [1.0]})
    assert path.read_bytes() == before
    assert _leftovers(tmp_path) == []

    # an OS error (here: the rename) becomes a one-line InputError, old file intact
    monkeypatch.undo()

    def no_rename(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(session_mod.os, "replace", no_rename)
    with pytest.raises(InputError, match="No space left") as info:
        build(tmp_path, overwrite=True)
    assert info.value.path == str(path)
    assert path.read_bytes() == before
    assert _leftovers(tmp_path) == []


def _observation_bytes(path: Path) -> dict:
    with h5py.File(path) as f:
        g = f["observations"]
        return {name: (g[name][()].tobytes() if g[name].dtype.kind not in "OS"
                       else list(g[name].asstr()[()])) for name in OBSERVATION_COLUMNS}


def test_write_results_replaces_only_its_group(tmp_path: Path) -> None:
    path = build(tmp_path)
    obs_before = _observation_bytes(path)
    s0 = read_session(path)
    write_results(path, "solve", {"points": np.arange(12.0).reshape(4, 3),
                                  "ids": ["P1", "P2", "P3", "P4"], "sigma0": "n/a",
                                  "stations": {"xyz": np.zeros((3, 3)), "flag": [True]}},
                  {"sigma0": 1.02, "options": {"solver": "sparse"}, "dropped": [1, 2]})
    write_results(read_session(path), "map", {"grid": np.ones(5)}, {"kind": "legendre"})
    s1 = read_session(path)
    assert set(s1.results) == {"solve", "map"}
    solve = s1.results["solve"]
    assert solve.arrays["points"].tolist() == np.arange(12.0).reshape(4, 3).tolist()
    assert solve.arrays["ids"].tolist() == ["P1", "P2", "P3", "P4"]
    assert solve.arrays["sigma0"] == "n/a"
    assert solve.arrays["stations"]["flag"].tolist() == [True]
    assert solve.attrs["sigma0"] == 1.02
    assert json.loads(solve.attrs["options"]) == {"solver": "sparse"}
    assert solve.attrs["dropped"].tolist() == [1, 2]
    # re-solving replaces the solve group (old datasets gone), leaves map and observations
    write_results(path, "solve", {"points": np.zeros((2, 3))}, {"sigma0": 0.98})
    s2 = read_session(path)
    assert set(s2.results["solve"].arrays) == {"points"}
    assert s2.results["solve"].attrs["sigma0"] == 0.98
    assert s2.results["map"].arrays["grid"].tolist() == [1.0] * 5
    assert _observation_bytes(path) == obs_before
    pd.testing.assert_frame_equal(s2.observations, s0.observations)
    assert s2.metadata == s0.metadata and list(s2.metadata) == list(s0.metadata)
    pd.testing.assert_frame_equal(s2.events, s0.events)
    assert s2.machine_text == MACHINE and s2.created == s0.created
    with h5py.File(path) as f:
        assert "modified" in f.attrs
    for bad in ("", "a/b", ".."):
        with pytest.raises(ValueError):
            write_results(path, bad, {})
    with pytest.raises(ValueError):
        write_results(path, "x", {"a/b": [1]})
    assert _leftovers(tmp_path) == []


def test_schema_refusals(tmp_path: Path) -> None:
    csv_file = tmp_path / "m.csv"
    csv_file.write_text("station,point,x,y,z,distance\n", encoding="utf-8")
    cases = {csv_file: "not an HDF5 file", tmp_path / "missing.h5": "file not found",
             tmp_path: "not a file"}  # fmt: skip
    for attrs, phrase in [({}, "no schema attribute"),
                          ({"schema": "other.format", "schema_version": 1}, "schema 'other"),
                          ({"schema": "volmap.session", "schema_version": 2},
                           "version 2 is newer than this volmap supports"),
                          ({"schema": "volmap.session", "schema_version": 0}, "unknown"),
                          ({"schema": "volmap.session", "schema_version": "1"}, "unknown")]:
        p = tmp_path / f"s{len(cases)}.h5"
        with h5py.File(p, "w") as f:
            f.attrs.update(attrs)
        cases[p] = phrase
    for p, phrase in cases.items():
        with pytest.raises(InputError, match=phrase) as info:
            read_session(p)
        assert info.value.path == str(p)
        assert "\n" not in str(info.value)
    # the right schema but a part missing
    p = build(tmp_path)
    with h5py.File(p, "a") as f:
        del f["observations/distance"]
    with pytest.raises(InputError, match="no dataset /observations/distance"):
        read_session(p)
    with pytest.raises(InputError, match="newer"):
        write_results(tmp_path / "s5.h5", "solve", {})
    # a truncated HDF5 file
    whole = build(tmp_path, name="whole.h5").read_bytes()
    (tmp_path / "cut.h5").write_bytes(whole[: len(whole) // 2])
    with pytest.raises(InputError, match="cannot open the HDF5 file") as info:
        read_session(tmp_path / "cut.h5")
    assert "\n" not in str(info.value)


def test_session_table_feeds_the_solver(tmp_path: Path) -> None:
    table = session_to_table(build(tmp_path))
    f = table.frame
    assert list(f.columns) == ["station", "segment", "point", "x", "y", "z", "tx", "ty", "tz",
                               "distance", "hz", "vt", "temperature", "pressure", "humidity",
                               "offset", "std", "samples", "time", "key", "line"]
    assert f["std"].iat[0] == "0.00015" and f["samples"].iat[0] == "10"
    assert f["line"].tolist() == list(range(1, 19))
    assert table.has_angles and table.distance_mode == "relative"
    net = table.to_network(relative=True)
    assert len(net.point_ids) == 6 and net.station_ids == ["S1", "S2", "S3"]
    assert net.station_angles.tolist() == [False, True, False]
    # the same as the CSV path: export, read_measurements, to_network
    out = export_csv(table.path, tmp_path / "run.csv")
    via_csv = read_measurements(out)
    pd.testing.assert_frame_equal(via_csv.frame.drop(columns="line"), f.drop(columns="line"))
    assert via_csv.metadata == table.metadata
    net2 = via_csv.to_network(relative=True)
    assert np.array_equal(net2.observed, net.observed)
    assert np.array_equal(net2.nominal, net.nominal)


def test_session_table_checks(tmp_path: Path) -> None:
    records = list(read_journal(_journal(tmp_path)))
    dup = dict(records[5], key="another key", point=records[4]["point"])
    s = build_session([*records, dup], tmp_path / "dup.h5")
    with pytest.raises(InputError, match="observed twice") as info:
        session_to_table(s)
    assert info.value.path == str(s) and info.value.column == "point"
    odd = dict(records[4], key="odd", hz=10.0, vt=None, point="Q")
    with pytest.raises(InputError, match="together"):
        session_to_table(build_session([*records, odd], tmp_path / "odd.h5"))
    moved = dict(records[13], key="moved", x=records[13]["x"] + 1.0)  # P01 from S2 elsewhere
    moved["station"] = moved["segment"] = "S9"
    with pytest.raises(InputError, match="has x ="):
        session_to_table(build_session([*records, moved], tmp_path / "moved.h5"))
    with pytest.raises(InputError, match="no observations"):
        session_to_table(build_session(records[:2], tmp_path / "empty.h5"))


def _row_of(records: list[dict], station: str, point: str) -> int:
    """Index in ``records`` of the reading of ``point`` from ``station``."""
    return next(i for i, r in enumerate(records)
                if r["type"] == "reading" and r["station"] == station and r["point"] == point)


@pytest.mark.parametrize("name", ["x", "y", "z", "tx", "ty", "tz"])
def test_one_nominal_per_point_holds_the_reflector_offset_too(tmp_path: Path, name: str) -> None:
    # A point id names one nominal reflector position: the nominal (x, y, z) AND the offset
    # (tx, ty, tz) of every row of a point must agree. run_journal: S1 rows 1-6, S2 rows 7-12;
    # P03 is row 3 from S1 and row 9 from S2. Move S2's P03 by 0.5 mm in one column only.
    records = list(read_journal(_journal(tmp_path)))
    i = _row_of(records, "S2", "P03")
    first = records[_row_of(records, "S1", "P03")][name]
    records[i] = dict(records[i], **{name: first + 0.5})
    with pytest.raises(InputError) as info:
        session_to_table(build_session(records, tmp_path / f"{name}.h5"))
    assert str(info.value.message) == (f"point 'P03' has {name} = {first + 0.5!r} here but "
                                       f"{first!r} in row 3")
    assert (info.value.line, info.value.column) == (9, name)


@pytest.mark.parametrize("name", ["x", "y", "z", "tx", "ty", "tz", "distance"])
def test_a_session_with_a_non_finite_coordinate_or_offset_is_refused(tmp_path: Path,
                                                                     name: str) -> None:
    # The journal refuses non-finite numbers, but a session file edited (or written by other
    # software) can hold NaN: session_to_table makes the CSV's finite-number check on all
    # seven measurement columns, the reflector offset among them, naming row 9.
    path = build(tmp_path)
    with h5py.File(path, "r+") as f:
        f[f"observations/{name}"][8] = math.nan
    with pytest.raises(InputError) as info:
        session_to_table(path)
    assert str(info.value.message) == f"'{name}' is not a finite number"
    assert (info.value.path, info.value.line, info.value.column) == (str(path), 9, name)


@pytest.mark.parametrize(("given", "stored"), [(0, 0), (1, 1), (2, 2), (10, 10), (-3, -1),
                                               (None, -1), ("10", -1)])  # fmt: skip
def test_samples_of_a_reading_are_kept_from_zero_up(tmp_path: Path, given, stored) -> None:
    # docs/session-format.md: samples is int64, -1 where not recorded; the manual tracker's
    # single-shot reading reports samples=1 (drivers/manual_tracker.py), which must be kept.
    records = list(read_journal(_journal(tmp_path)))
    i = _row_of(records, "S1", "P02")
    records[i] = dict(records[i], samples=given)
    s = read_session(build_session(records, tmp_path / "samples.h5"))
    assert s.observations["samples"].tolist() == [stored if k == 1 else 10 for k in range(18)]


# -- import / export ----------------------------------------------------------------------------
def rich_csv(tmp_path: Path) -> Path:
    """A table with segments, offsets, angles, air, an extra column and metadata lines."""
    sim = seed000(seed=3)
    base = tmp_path / "base.csv"
    sim.to_csv(base, {"operator": "J. Smith", "machine": "Bridge CMM 1",
                      "notes": "import/export round trip: commas, too"})
    t = read_measurements(base)
    f = t.frame.drop(columns="line").copy()
    rows = len(f)
    rng = np.random.default_rng(7)
    # a re-home in station S2 half way: a new segment
    s2 = np.flatnonzero(f["station"] == "S2")
    f.loc[s2[len(s2) // 2:], "segment"] = "S2.2"
    # the plane-3 points observed with a second reflector offset are other points
    p3 = f["point"].str.startswith("P3")
    f.loc[p3, "point"] = f.loc[p3, "point"] + "@o2"
    f.loc[p3, ["tx", "ty", "tz"]] = [12.5, -3.25, 80.0]
    # angles on S1 and S3, none on the others
    angles = f["station"].isin(["S1", "S3"]).to_numpy()
    f["hz"] = np.where(angles, rng.uniform(-179, 179, rows), np.nan)
    f["vt"] = np.where(angles, rng.uniform(5, 175, rows), np.nan)
    f["temperature"] = 20.0 + rng.normal(0, 0.1, rows)
    f["pressure"] = 101325.0 + rng.normal(0, 30, rows)
    f["humidity"] = np.where(np.arange(rows) % 7 == 0, np.nan, 45.0)
    f["note"] = [["", "ok", "beam, re-acquired", 'said "fine"'][i % 4] for i in range(rows)]
    f["time"] = [f"12:{i % 60:02d}" for i in range(rows)]  # text, not the session's own time
    f["std"] = ["1e-4"] * rows
    out = tmp_path / "rich.csv"
    with open(out, "w", encoding="utf-8", newline="") as fh:
        fh.write("# distance: relative\n# operator: J. Smith\n# Machine:  Bridge CMM 1\n")
        fh.write("# a comment line that is no metadata\n# notes: round trip\n\n")
        w = csv.writer(fh, lineterminator="\n")
        cols = ["station", "segment", "point", "x", "y", "z", "tx", "ty", "tz", "distance",
                "hz", "vt", "temperature", "pressure", "humidity", "note", "time", "std"]
        w.writerow(cols)
        for row in f[cols].itertuples(index=False):
            w.writerow(["" if isinstance(v, float) and v != v else
                        (f"{v:.9f}" if isinstance(v, float) else v) for v in row])
    return out


@pytest.fixture
def volmap():
    """``volmap ARGS`` through the real entry point (app.cli.main, the commands app/cli/group.py
    registers); the exit status."""

    def run(*args: str) -> int:
        with pytest.raises(SystemExit) as info:
            app.cli.main([str(a) for a in args])
        return info.value.code

    return run


def test_import_export_round_trip(tmp_path: Path, volmap, capsys) -> None:
    src = rich_csv(tmp_path)
    original = read_measurements(src)
    assert original.has_angles and original.frame["segment"].nunique() == 6
    session = tmp_path / "s.h5"
    assert volmap("import", src, "-o", session) == 0
    assert "observations" in capsys.readouterr().out
    s = read_session(session)
    assert s.metadata == original.metadata
    assert s.machine_text == "" and s.plan_text == ""
    assert [e["type"] for e in s.event_records()] == ["import"]
    # the session's table is the CSV's frame (line: the row instead of the file line)
    t = session_to_table(s)
    pd.testing.assert_frame_equal(t.frame.drop(columns="line"),
                                  original.frame.drop(columns="line"), check_exact=True)
    # "line N" in a message about an imported session names its row N of /observations, 1-based
    # (review 5, J5: the imported branch lists "line" among its table columns)
    assert "line" in s.table_columns
    assert t.frame["line"].tolist() == list(range(1, len(t.frame) + 1))
    assert t.distance_mode == original.distance_mode and t.has_angles
    out = tmp_path / "out.csv"
    assert volmap("export", session, "--format", "csv", "-o", out) == 0
    back = read_measurements(out)
    pd.testing.assert_frame_equal(back.frame.drop(columns="line"),
                                  original.frame.drop(columns="line"), check_exact=True,
                                  check_like=True)  # fmt: skip
    assert back.metadata == original.metadata
    assert list(back.metadata) == list(original.metadata)
    # and again: session → CSV → session → CSV is stable
    assert volmap("import", out, "-o", tmp_path / "s2.h5") == 0
    assert volmap("export", tmp_path / "s2.h5", "-o", tmp_path / "out2.csv") == 0
    assert (tmp_path / "out2.csv").read_bytes() == out.read_bytes()
    # the solver sees the same network either way
    a, b = original.to_network(relative=True), t.to_network(relative=True)
    assert a.segment_ids == b.segment_ids and np.array_equal(a.observed, b.observed)
    assert np.array_equal(a.obs_kind, b.obs_kind) and np.array_equal(a.nominal, b.nominal)


def _csv_rows(path: Path) -> tuple[dict[str, str], list[dict[str, str]]]:
    """A measurement table parsed with the csv module by docs/measurement-table.md's rules
    (not with read_measurements): ``# key: value`` lines (keys lower-cased, values stripped)
    before the header row, then one dict per row."""
    meta: dict[str, str] = {}
    lines = [line for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    body = [line for line in lines if not line.startswith("#")]
    for line in lines:
        if line.startswith("# ") and ": " in line:
            key, value = line[2:].split(":", 1)
            if " " not in key.strip():
                meta[key.strip().lower()] = value.strip()
    return meta, list(csv.DictReader(body))


def test_export_holds_the_original_rows_parsed_independently(tmp_path: Path, volmap,
                                                             capsys) -> None:
    """The exported CSV against the original file's own rows, both read with the csv module:
    the same rows in the same order, texts equal, numbers equal as floats (an empty cell stays
    empty), the metadata kept."""
    src = rich_csv(tmp_path)
    session, out = tmp_path / "s.h5", tmp_path / "out.csv"
    assert volmap("import", src, "-o", session) == 0
    assert volmap("export", session, "--format", "csv", "-o", out) == 0
    meta_in, rows_in = _csv_rows(src)
    meta_out, rows_out = _csv_rows(out)
    assert meta_in == {"distance": "relative", "operator": "J. Smith",
                       "machine": "Bridge CMM 1", "notes": "round trip"}
    assert meta_out == meta_in
    assert len(rows_out) == len(rows_in) == 180
    numeric = ["x", "y", "z", "tx", "ty", "tz", "distance", "hz", "vt", "temperature",
               "pressure", "humidity"]
    text = ["station", "segment", "point", "note", "time", "std"]
    assert set(rows_out[0]) == set(numeric + text)
    for i, (a, b) in enumerate(zip(rows_in, rows_out, strict=True)):
        for c in text:
            assert b[c] == a[c], (i, c)
        for c in numeric:
            assert (b[c] == "") == (a[c] == ""), (i, c)
            if a[c]:
                assert float(b[c]) == float(a[c]), (i, c, a[c], b[c])
    # the things rich_csv made are there: the re-home segment, the second offset, quoting
    assert {r["segment"] for r in rows_out} >= {"S2", "S2.2"}
    assert any(r["note"] == 'said "fine"' for r in rows_out)
    assert any(r["point"].endswith("@o2") and r["tz"] and float(r["tz"]) == 80.0
               for r in rows_out)


def test_no_overwrite_without_force(tmp_path: Path, volmap, capsys) -> None:
    src = rich_csv(tmp_path)
    session, out = tmp_path / "s.h5", tmp_path / "out.csv"
    session.write_bytes(b"precious")
    assert volmap("import", src, "-o", session) == 2
    err = capsys.readouterr().err
    assert err.startswith("volmap: error: ") and str(session) in err and "--force" in err
    assert err.count("\n") == 1
    assert session.read_bytes() == b"precious"
    assert volmap("import", src, "-o", session, "--force") == 0
    assert read_session(session).observations.shape[0] == 180
    out.write_bytes(b"keep me")
    assert volmap("export", session, "-o", out) == 2
    assert out.read_bytes() == b"keep me"
    assert volmap("export", session, "-o", out, "--force") == 0
    assert read_measurements(out).frame.shape[0] == 180
    assert volmap("import", src, "-o", src, "--force") == 2  # never over its own input
    assert "input file" in capsys.readouterr().err
    assert _leftovers(tmp_path) == []


def test_import_refusals_write_nothing(tmp_path: Path, volmap, capsys) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("station,point,x,y,z,distance\nS1,P1,0,0,0,abc\n", encoding="utf-8")
    session = tmp_path / "s.h5"
    assert volmap("import", bad, "-o", session) == 2
    err = capsys.readouterr().err
    assert "bad.csv, line 2, column 'distance'" in err and err.count("\n") == 1
    assert not session.exists() and _leftovers(tmp_path) == []
    assert volmap("import", tmp_path / "nope.csv", "-o", session) == 2
    assert "file not found" in capsys.readouterr().err
    good = rich_csv(tmp_path)
    assert volmap("import", good, "-o", tmp_path / "no" / "dir" / "s.h5") == 2
    err = capsys.readouterr().err
    assert "cannot write the file" in err and err.count("\n") == 1
    # export of something that is not a session
    assert volmap("export", bad, "-o", tmp_path / "x.csv") == 2
    assert "not an HDF5 file" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
    assert volmap("export", bad, "--format", "xlsx", "-o", tmp_path / "x.csv") == 2


def test_import_command_from_table(tmp_path: Path) -> None:
    src = rich_csv(tmp_path)
    table = read_measurements(src)
    path = session_from_table(table, tmp_path / "t.h5")
    s = read_session(path)
    assert s.observations["key"].is_unique
    assert s.observations["samples"].tolist() == [-1] * len(table.frame)
    assert list(s.extra.columns) == ["note", "time", "std"]
    assert s.extra["note"].tolist() == table.frame["note"].tolist()
    assert s.extra["std"].tolist() == ["1e-4"] * len(table.frame)  # verbatim text
    assert s.observations["std"].isna().all() and s.observations["time"].isna().all()
    import hashlib

    assert s.event_records()[0]["sha256"] == hashlib.sha256(src.read_bytes()).hexdigest()


def test_a_session_read_again_unchanged_is_the_one_read_afresh(tmp_path: Path, monkeypatch
                                                              ) -> None:
    """The kept copy of a session file (app.session._SESSIONS): equal, to the value, to a read
    of the file itself; never shared with a caller (a change to what one read returned does
    not reach the next); a changed file, or the same bytes under another path name, is read
    again."""
    path = build(tmp_path)
    write_results(path, "solve", {"points": np.arange(12.0).reshape(4, 3)}, {"sigma0": 1.02})
    session_mod._SESSIONS.clear()
    first = read_session(path)
    assert session_mod._SESSIONS.misses == 1
    fresh = session_mod._read_session(path)  # HDF5 itself, nothing kept
    for _ in range(2):  # what a caller does with its copy does not reach the next one
        first.observations.loc[0, "distance"] = -1.0
        first.results["solve"].arrays["points"][0, 0] = -1.0
        first.metadata["operator"] = "someone else"
        first = read_session(path)
    assert session_mod._SESSIONS.hits == 2
    for s in (first, read_session(path)):
        pd.testing.assert_frame_equal(s.observations, fresh.observations)
        pd.testing.assert_frame_equal(s.events, fresh.events)
        pd.testing.assert_frame_equal(s.extra, fresh.extra)
        assert s.metadata == fresh.metadata and s.path == fresh.path == str(path)
        assert (s.results["solve"].arrays["points"].tobytes()
                == fresh.results["solve"].arrays["points"].tobytes())
        assert s.results["solve"].attrs == fresh.results["solve"].attrs
    # a new result (the file replaced): read again, with it
    write_results(path, "map", {"grid": np.ones(5)}, {"kind": "legendre"})  # reads it (a hit)
    assert set(read_session(path).results) == {"solve", "map"}
    assert session_mod._SESSIONS.misses == 2
    # changed in place, same size (the digest of the bytes, not only size and time)
    st, data = path.stat(), path.read_bytes()
    assert b"Ana" in data  # the operator (the metadata attribute, the start event)
    path.write_bytes(data.replace(b"Ana", b"Bob"))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert (path.stat().st_size, path.stat().st_mtime_ns) == (st.st_size, st.st_mtime_ns)
    assert read_session(path).metadata["operator"] == "Bob"
    # the same file named otherwise: its Session names it as the caller did
    monkeypatch.chdir(tmp_path)
    assert read_session(Path("run.h5")).path == "run.h5"
    assert read_session(path).path == str(path)
