"""``volmap run`` tells the truth (issue 11, rules 5 and 6), on the simulators through the real
drivers: the exit status says whether every stop was measured, the reason of an abort is on
standard error, stops the unattended policy passed over are measured by ``--resume`` (a
technician's skip is final), a dead connection ends the run after bounded retries, and a reading
that is not finite or outside the instrument's range never reaches the journal.

Helpers and the small plan come from tests/test_run.py.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pandas as pd
import pytest

from app.cli.run import CONNECTION_RETRIES, DEFER_LIMIT, EXIT_ABORTED
from app.journal import Journal, completed_keys, read_journal
from app.session import build_session, read_session
from drivers.lineproto import frame, parse_reply
from procedures.calibration import calibration
from procedures.reading_check import HZ_RANGE, VT_RANGE
from tests.test_run import (
    SMALL,
    STATIONS,
    events,
    file_signature,
    make_world,
    planned_keys,
    readings,
    reference,
    run_args,
    write_plan,
)
from tests.test_run import volmap as _volmap

__all__ = ["make_world", "reference"]  # the fixtures, imported for use here


def volmap(capsys, *args) -> tuple[int, str, str]:
    code = _volmap(*args)
    out, err = capsys.readouterr()
    return code, out, err


def test_every_reading_failing_is_not_a_finished_run(tmp_path: Path, capsys,
                                                     make_world) -> None:
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    world = make_world(faults={"beam_break": 1.0})
    code, out, err = volmap(capsys, *run_args(world, plan, session))
    assert code == EXIT_ABORTED
    assert "finished" not in out and "0 readings" in out
    assert f"{DEFER_LIMIT} stops in a row" in err and "BeamBroken" in err  # the reason
    deferred = [e["key"] for e in events(journal, "defer")]
    assert len(deferred) == DEFER_LIMIT - 1 and not events(journal, "skip")  # the 10th aborts
    records = read_journal(journal)
    assert records[-1]["status"] == "aborted" and "in a row" in records[-1]["message"]
    assert not completed_keys(records)  # deferred stops are not done
    # the beam is back: the resumed run measures every stop, the deferred ones included
    world.set_faults({"beam_break": 0.0})
    code, out, err = volmap(capsys, *run_args(world, plan, session, "--resume"))
    assert code == 0, err
    # S1's 8 stops × (3 retries + the deferral), then at the end of the block the first two
    # tried once more (the policy's retries of a stop are spent: one fault each, a second
    # deferral, then the abort): 34 faults, every stop measured now
    assert "finished: 16 readings (0 stops skipped, 34 faults recovered)" in out
    keys = [r["key"] for r in readings(journal)]
    assert sorted(keys) == sorted(planned_keys(plan))


def test_a_deferred_stop_is_measured_before_the_tracker_leaves_its_station(
        tmp_path: Path, capsys, make_world) -> None:
    """The first stop's beam breaks 1 + 3 retries times: deferred, then tried again at the end
    of its reflector block while the tracker still stands at S1, and measured there."""
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    world = make_world()
    world.tracker.set_fault("beam_break", 1.0, count=4)
    code, out, err = volmap(capsys, *run_args(world, plan, session))
    assert code == 0, err
    assert "finished: 16 readings (0 stops skipped, 4 faults recovered)" in out
    first = planned_keys(plan)[0]
    assert [e["key"] for e in events(journal, "defer")] == [first]
    assert [e["key"] for e in events(journal, "retry_deferred")] == [first]
    records = read_journal(journal)
    at = [i for i, r in enumerate(records) if r.get("key") == first and r["type"] == "reading"]
    end = next(i for i, r in enumerate(records) if r["type"] == "station_end")
    assert len(at) == 1 and at[0] < end  # at S1, before the tracker left it
    assert records[at[0]]["station"] == "S1"
    assert len(read_session(session).observations) == 16


def hide_first_stop_from_s1(world, plan: Path) -> str:
    """Put an obstacle (a column, radius 20 mm) half way along S1's line of sight to the plan's
    first stop; returns that stop's key. Checked here, independently of the simulator, to hide
    no other stop from any station."""
    import numpy as np

    from procedures.plan import load_plan

    stops = [m for m in calibration(load_plan(plan)) if m.command == "measure"]

    def target(m) -> np.ndarray:
        return np.array([m.args["x"] + m.args.get("tx", 0.0), m.args["y"] + m.args.get("ty", 0.0),
                         m.args["z"] + m.args.get("tz", 0.0)])

    s1 = np.array(STATIONS[0])
    centre = s1 + 0.5 * (target(stops[0]) - s1)
    for m in stops:
        st = np.array(STATIONS[int(m.key.split("/")[0][1:]) - 1])
        seg = target(m) - st
        along = np.clip((centre - st) @ seg / (seg @ seg), 0, 1)
        assert (np.linalg.norm(centre - st - along * seg) <= 20.0) == (m is stops[0])
    world.tracker.obstacles.append((centre, 20.0))
    return stops[0].key


def test_a_stop_hidden_from_its_station_is_left_out_not_measured_from_another_placement(
        tmp_path: Path, capsys, make_world) -> None:
    """An obstacle in the line of sight from S1 to the first stop (a column): the stop is
    deferred, deferred again at the end of its block, and left out when S1 is finished. The run
    finishes (exit 0) and says so; a resume does not send the tracker back to S1 (a new
    placement would be another station: one position unknown for two placements)."""
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    world = make_world()
    first = hide_first_stop_from_s1(world, plan)
    code, out, err = volmap(capsys, *run_args(world, plan, session))
    assert code == 0, err
    assert "finished: 15 readings (0 stops skipped, 1 stop left out after faults)" in out
    assert f"{first} not measured again: deferred after faults, and again when tried " \
        "before the run left its reflector block; station S1 is finished" in " ".join(err.split())
    said = events(journal, "not_remeasured")
    assert [(e["key"], e["cause"]) for e in said] == [(first, "deferred")]
    assert [e["key"] for e in events(journal, "defer")] == [first] * 2
    assert read_journal(journal)[-1]["status"] == "finished"
    keys = [r["key"] for r in readings(journal)]
    assert first not in keys and len(keys) == 15
    assert len(read_session(session).observations) == 15
    world.tracker.obstacles.clear()  # the column is gone: still nothing to measure at S1
    code, out, err = volmap(capsys, *run_args(world, plan, session, "--resume"))
    assert code == 0, err
    assert "all 16 stops are done already; nothing left to measure" in out + err
    assert first not in [r["key"] for r in readings(journal)]


def test_an_old_journals_deferred_stop_at_a_finished_station_is_not_measured_again(
        tmp_path: Path, capsys, make_world) -> None:
    """A journal of volmap before the retry at the end of the block (a deferred stop at S1, the
    run went on to S2 and was stopped there): the resume leaves the S1 stop out, says why, and
    measures the rest of S2."""
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    world = make_world()
    keys = planned_keys(plan)
    first = keys[0]
    world.tracker.set_fault("beam_break", 1.0, count=4)
    code, out, err = volmap(capsys, *run_args(world, plan, session))
    assert code == 0, err
    # as the old volmap journaled it: no retry; the reading of the first stop came from
    # nowhere else, and the run was cut at S2 (its last four readings and the end gone)
    records = read_journal(journal)
    journal.unlink()
    old = Journal.create(journal, header=records[0].get("header"))
    s2_readings = 0
    for r in records[1:]:
        if r.get("kind") == "retry_deferred" or (r.get("key") == first and r["type"] == "reading"):
            continue
        if r["type"] == "reading" and r["station"] == "S2":
            s2_readings += 1
            if s2_readings > 4:
                break
        old.append({k: v for k, v in r.items() if k != "seq"})
    old.close()
    session.unlink()
    code, out, err = volmap(capsys, *run_args(world, plan, session, "--resume"))
    assert code == 0, err
    said = events(journal, "not_remeasured")
    assert [(e["key"], e["cause"]) for e in said] == [(first, "deferred")]
    assert said[0]["message"].startswith(f"{first} not measured again: deferred after faults; "
                                         "station S1 is finished (")
    got = [r["key"] for r in readings(journal)]
    assert first not in got and sorted(got) == sorted(keys[1:])
    assert "1 stop left out after faults" in out


def test_a_killed_simulator_aborts_quickly_and_loses_no_stop(tmp_path: Path, capsys,
                                                             make_world) -> None:
    plan = write_plan(tmp_path, **SMALL)
    # the driver's reconnects 10 times faster than its default back-off (0.05 s doubling:
    # 1.55 s of sleeps for each of the 1 + CONNECTION_RETRIES lost connections, ~80 % of the
    # test); the same attempts, and the back-off itself is tests/test_modbus_machine.py's
    machine = tmp_path / "machine.toml"
    machine.write_text(machine.read_text().replace("timeout = 1.0\n",
                                                   "timeout = 1.0\nbackoff = 0.005\n", 1))
    assert "backoff = 0.005" in machine.read_text()
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    world = make_world()

    def kill_after_three_readings() -> None:
        deadline = time.monotonic() + 60
        seen = None
        while time.monotonic() < deadline:
            now = file_signature(journal)  # the journal read again only when it changed
            if now is not None and now != seen:
                seen = now
                if journal.read_bytes().count(b'"type":"reading"') >= 3:
                    world.stop()
                    return
            time.sleep(0.001)

    killer = threading.Thread(target=kill_after_three_readings, daemon=True)
    killer.start()
    code, _, err = volmap(capsys, *run_args(world, plan, session))
    killer.join(30)
    assert code == EXIT_ABORTED
    assert "ConnectionLost" in err and "could not be re-made" in err
    # bounded: the driver's reconnects, then CONNECTION_RETRIES more, no stop passed over
    lost = [e for e in events(journal, "interruption") if "ConnectionLost" in e["message"]]
    assert len(lost) == 1 + CONNECTION_RETRIES
    assert not events(journal, "defer") and not events(journal, "skip")
    records = read_journal(journal)
    done = completed_keys(records)
    assert len(done) >= 3
    assert all(k in done for k in planned_keys(plan)[:3])


@pytest.mark.parametrize(("fault", "words"), [
    ("estop", ["emergency stop", "stop S1/"]), ("fault", ["servo", "stop S1/"]),
    ("garbled", ["failed 4 times", "ProtocolError during home", "garbled"]),
    ("word_order", ["MachineFault", "stop S1/"])])
def test_unattended_aborts_say_why(tmp_path: Path, capsys, make_world, fault: str,
                                   words: list[str]) -> None:
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    if fault == "word_order":  # the machine file says little, the controller speaks big
        machine = tmp_path / "machine.toml"
        text = machine.read_text()
        assert 'word_order = "big"' in text
        machine.write_text(text.replace('word_order = "big"', 'word_order = "little"'))
        world = make_world()
    else:
        world = make_world(faults={fault: 1.0})
    code, out, err = volmap(capsys, *run_args(world, plan, session))
    assert code == EXIT_ABORTED
    assert "aborted: 0 readings" in out
    assert err.startswith("volmap run: aborted: ") and len(err.splitlines()) == 1
    for w in words:
        assert w in err, (w, err)
    assert read_journal(Journal.journal_path(session))[-1]["message"] == \
        err.removeprefix("volmap run: aborted: ").strip()


# --------------------------------------------------------------------------- rule 6

class RewritingProxy:
    """A TCP proxy in front of the tracker simulator that rewrites the ``which``-th MEAS reply
    with ``rewrite(fields)`` (a valid checksum: only the plausibility check can catch it)."""

    def __init__(self, upstream: tuple[str, int], which: int,
                 rewrite: Callable[[list[str]], list[str]]) -> None:
        self.upstream, self.which, self.rewrite = upstream, which, rewrite
        self.meas = 0
        self.rewritten: list[str] = []
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self.listener.getsockname()[1]}"
        self.threads: list[threading.Thread] = []
        self.sockets: list[socket.socket] = []
        self._closing = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._closing:
            try:
                client, _ = self.listener.accept()
            except OSError:
                return
            server = socket.create_connection(self.upstream)
            self.sockets += [client, server]
            for src, dst, edit in ((client, server, False), (server, client, True)):
                t = threading.Thread(target=self._pump, args=(src, dst, edit), daemon=True)
                t.start()
                self.threads.append(t)

    def _pump(self, src: socket.socket, dst: socket.socket, edit: bool) -> None:
        reader = src.makefile("rb")
        try:
            for line in reader:
                if edit:
                    text = parse_reply(line)
                    if text.startswith("MEAS "):
                        self.meas += 1
                        if self.meas == self.which:
                            text = " ".join(["MEAS", *self.rewrite(text.split()[1:])])
                            self.rewritten.append(text)
                    line = frame(text).encode("ascii")
                dst.sendall(line)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def close(self) -> None:
        self._closing = True
        self.listener.close()
        for s in self.sockets:
            s.close()
        for t in self.threads:
            t.join(5)


@pytest.fixture
def proxies() -> Iterator[list[RewritingProxy]]:
    made: list[RewritingProxy] = []
    try:
        yield made
    finally:
        for p in made:
            p.close()


REWRITES = {
    "hz 720": lambda f: [f[0], "720.0", *f[2:]],
    "vt -1": lambda f: [f[0], f[1], "-1.0", *f[3:]],
    "angle NaN": lambda f: [f[0], "nan", *f[2:]],
    "distance 1e300": lambda f: ["1e300", *f[1:]],
    "distance 1e6": lambda f: ["1000000.0", *f[1:]],
    "std -1": lambda f: [*f[:3], "-1.0", f[4]],
}


@pytest.mark.parametrize("name", list(REWRITES))
def test_an_implausible_reading_is_refused_and_measured_again(tmp_path: Path, capsys,
                                                              make_world, proxies,
                                                              name: str) -> None:
    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    world = make_world()
    world.tracker.angles = True
    proxy = RewritingProxy((world.addresses.tracker_host, world.addresses.tracker_port), 5,
                           REWRITES[name])
    proxies.append(proxy)
    a = world.addresses
    code, _, err = volmap(capsys, "run", plan, "--machine", a.machine_url, "--tracker",
                            proxy.url, "--session", session, "--yes")
    assert proxy.rewritten, "the proxy never rewrote a reply"
    assert code == 0, err
    refused = [e for e in events(journal, "interruption") if "ImplausibleReading" in e["message"]]
    assert len(refused) == 1 and "refused" in refused[0]["message"]
    obs = read_session(session).observations
    assert sorted(obs["key"]) == sorted(planned_keys(plan))  # the stop was measured again
    assert obs["distance"].abs().max() < 5000.0
    assert obs["hz"].between(*HZ_RANGE).all() and obs["vt"].between(*VT_RANGE).all()
    assert not (obs["std"] < 0).any()  # NaN: one sample


# --------------------------------------------------------------------------- rules 7 and 8


def test_a_plan_without_stations_runs_with_stations_given(tmp_path: Path, capsys,
                                                          make_world) -> None:
    plan = write_plan(tmp_path, planes=2, points=4, stations=[])
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    world = make_world()
    code, out, err = volmap(capsys, *run_args(world, plan, session))
    assert code == 2 and out == "" and len(err.splitlines()) == 1
    assert "names no stations" in err and "--stations" in err
    assert not session.exists() and not journal.exists()  # nothing written
    code, out, err = volmap(capsys, "run", plan, "--machine", "manual", "--tracker", "manual",
                            "--session", session, "--dry-run", "--json", "--stations", "A,B")
    assert code == 0 and '"stops": 16' in out
    # an aborted run (no beam), resumed without --stations: the ids come from the journal
    world.set_faults({"beam_break": 1.0})
    code, out, err = volmap(capsys, *run_args(world, plan, session, "--stations", "A,B"))
    assert code == EXIT_ABORTED
    world.set_faults({"beam_break": 0.0})
    code, out, err = volmap(capsys, *run_args(world, plan, session, "--resume"))
    assert code == 0, err
    stored = read_session(session)
    assert sorted(set(stored.observations["station"])) == ["A", "B"]
    assert len(stored.observations) == 16
    for bad in ("A,A", "A,b c"):
        code, out, err = volmap(capsys, *run_args(world, plan, tmp_path / "x.h5", "--stations",
                                                  bad))
        assert code == 2 and "--stations" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("where", ["machine file", "command line"])
def test_the_move_timeout_is_configurable(tmp_path: Path, capsys, make_world,
                                          where: str) -> None:
    plan = write_plan(tmp_path, **SMALL)
    extra: tuple[str, ...] = ()
    if where == "machine file":
        machine = tmp_path / "machine.toml"
        machine.write_text(machine.read_text().replace("poll_interval = 0.002\n",
                                                       "poll_interval = 0.002\n"
                                                       "move_timeout = 0.25\n"))
    else:
        extra = ("--move-timeout", "0.25")
    session = tmp_path / "session.h5"
    journal = Journal.journal_path(session)
    world = make_world(faults={"stuck": 1.0})

    def unstick_after_the_first_timeout() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if journal.exists() and b"not in position" in journal.read_bytes():
                world.set_faults({"stuck": 0.0})
                return
            time.sleep(0.001)

    watcher = threading.Thread(target=unstick_after_the_first_timeout, daemon=True)
    watcher.start()
    code, _, err = volmap(capsys, *run_args(world, plan, session, *extra))
    watcher.join(60)
    assert code == 0, err
    stuck = [e["message"] for e in events(journal, "interruption")]
    assert stuck and all("not in position after 0.25 s" in m for m in stuck), stuck
    assert sorted(r["key"] for r in readings(journal)) == sorted(planned_keys(plan))


def test_solve_and_map_exclude_named_readings(reference, tmp_path: Path, capsys) -> None:
    """A session holding a reading the solver refuses (hz = 720, journaled by an older volmap
    or a broken tracker) solves once that reading is excluded; the session keeps it."""
    records = read_journal(reference["journal"])
    bad = next(r for r in records if r["type"] == "reading" and r["station"] == "S2")
    bad["hz"], bad["vt"] = 720.0, 90.0
    session = tmp_path / "session.h5"
    build_session(records, session, reference["plan"].with_name("machine.toml").read_text(),
                  reference["plan"].read_text())
    code, _, err = volmap(capsys, "solve", session)
    assert code == 2 and "720" in err
    spec = f"S2/{bad['point']}"
    code, out, err = volmap(capsys, "solve", session, "--exclude", spec, "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert any(spec in w and "1 reading" in w for w in summary["warnings"])
    assert summary["observations"] == 120 - 1
    assert len(read_session(session).observations) == 120  # the raw reading stays
    # the stop key names the same reading; the line numbers stay the session's rows
    out_dir = tmp_path / "by-key"
    code, _, err = volmap(capsys, "solve", session, "--exclude", bad["key"], "--out", out_dir)
    assert code == 2 and "already holds adjustment results" in err  # not replaced unasked
    code, _, err = volmap(capsys, "solve", session, "--exclude", bad["key"], "--out", out_dir,
                          "--force")
    assert code == 0, err
    lines = pd.read_csv(out_dir / "residuals.csv", comment="#")["line"]
    row = [r["key"] for r in records if r["type"] == "reading"].index(bad["key"]) + 1
    assert row not in set(lines) and set(lines) == set(range(1, 121)) - {row}
    # map takes the same option
    machine = reference["plan"].with_name("machine.toml")
    code, _, err = volmap(capsys, "map", session, "--machine", machine, "--exclude", spec,
                          "--degree", "2", "--out", tmp_path / "map")
    assert code == 0, err
    # a spec that names nothing, or is malformed, is refused and nothing is written
    for wrong in ("S2/NOPE", "S9/" + bad["point"], "nonsense"):
        code, out, err = volmap(capsys, "solve", session, "--exclude", wrong, "--out",
                                tmp_path / "none")
        assert code == 2 and "--exclude" in err and len(err.splitlines()) == 1
        assert not (tmp_path / "none").exists()
