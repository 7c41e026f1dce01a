"""A stop the technician skips can leave a point seen from too few stations (review 4,
finding 2): a beam that breaks at P1-01 at stations S1, S2 and S3 (an obstruction hiding one
point from three stations), skipped each time, left P1-01 seen from S4 and S5; the run said
"finished", exit 0, and volmap solve and volmap map refused every reading, naming "line 358" of
an HDF5 session. Now the skip warns at once, the run's end names the point left out, and
solve and map leave it out with a warning naming it and its readings.

An attended run on a real pseudo-terminal (pexpect, as tests/test_pty_run.py) against the
simulators (:class:`~drivers.sim.world.World`); truth: the World's error model.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from helpers_pty import Terminal

from app.cli import main
from app.journal import Journal, read_journal
from app.session import build_session, read_session
from drivers.sim.world import World
from procedures.plan import load_plan
from tests.test_run import (
    STATIONS,
    TIME_SCALE,
    attended_args,
    plan_text,
    remove_rigid_motion,
    write_plan,
)

POINTS = 16  # 2 planes × 8 points, one offset, 5 stations: 80 stops


@pytest.fixture(scope="module")
def skipped_run(tmp_path_factory):
    """The attended run with P1-01's stop skipped at S1, S2 and S3; (folder, session, screen,
    exit status, World model)."""
    folder = tmp_path_factory.mktemp("skips")
    plan = write_plan(folder)
    plan.write_text(plan_text(planes=2, points=8, stations=STATIONS), encoding="utf-8")
    session = folder / "skip.h5"
    with World(seed=3, time_scale=TIME_SCALE) as world:
        term = Terminal(attended_args(world, plan, session))
        try:
            for station in ("S1", "S2", "S3", "S4", "S5"):
                term.wait_for(rf"place the tracker at station {station}\b.*press Enter")
                term.answer("")
                term.wait_for(r"mount the reflector for offset T1.*then press Enter")
                if station in ("S1", "S2", "S3"):
                    world.tracker.set_fault("beam_break", 1.0, 1)  # its first MEAS? breaks
                    term.answer("")
                    term.wait_for(
                        rf"paused: BeamBroken.*\(stop {station}/P1-01:1\)"
                        r"(.*\n)*.*choice \["
                    )
                    term.answer("s")
                else:
                    term.answer("")
            term.wait_for(r"volmap run: (finished|incomplete)")
            status = term.exit_status()
        finally:
            term.close()
        model = world.model
    return folder, session, " ".join(term.seen.split()), status, model


def volmap(capsys, *args) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    return int(info.value.code or 0), out, err


def test_the_skip_warns_at_once_and_the_end_names_the_point(skipped_run) -> None:
    _, _, screen, status, _ = skipped_run
    assert status == 0, screen
    warning = (
        "warning: with this skip point P1-01 is seen from 2 of the plan's 5 stations "
        "(S4, S5); a point needs at least 3: volmap solve and volmap map will leave it "
        "out"
    )
    assert screen.count(warning) == 1, screen  # at the third skip only
    third = screen.index("(stop S3/P1-01:1)")
    assert third < screen.index(warning) < screen.index("place the tracker at station S4")
    assert re.search(
        r"finished: 77 readings \(3 stops skipped, 1 point seen from too few "
        r"stations, left out\) in \S*skip\.h5",
        screen,
    ), screen
    assert (
        "warning: left out: point P1-01 is seen from 2 stations (S4, S5), a point needs at "
        "least 3: its 2 readings are not used (S4/P1-01, S5/P1-01)" in screen
    ), screen


def test_solve_and_map_leave_the_point_out_and_name_it(skipped_run, capsys, tmp_path) -> None:
    folder, session, _, _, model = skipped_run
    copy = tmp_path / "skip.h5"
    copy.write_bytes(session.read_bytes())
    note = (
        "left out: point P1-01 is seen from 2 stations (S4, S5), a point needs at least 3: "
        "its 2 readings are not used (S4/P1-01, S5/P1-01)"
    )
    code, out, err = volmap(capsys, "solve", copy, "--out", tmp_path / "solve", "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert note in summary["warnings"], summary["warnings"]
    assert summary["observations"] == 77 - 2
    points = read_session(copy).results["solve"].arrays["points"]
    ids = list(points["point"])
    assert len(ids) == POINTS - 1 and "P1-01" not in ids
    # the 15 points solved are the World's error model (up to the datum's rigid motion)
    by_id = {p.id: p for p in load_plan(folder / "plan.toml").points()}
    found = np.column_stack([points[c] for c in ("dx", "dy", "dz")])
    truth = np.array([model.error(by_id[p].commanded, by_id[p].t)[0] for p in ids])
    nominal = np.array([by_id[p].commanded for p in ids], dtype=float)
    assert np.abs(truth).max() > 0.010
    residual = remove_rigid_motion(found - truth, nominal)
    assert np.sqrt(np.mean(residual**2)) < 0.25 * np.sqrt(np.mean(truth**2))
    code, out, err = volmap(capsys, "map", copy, "--degree", "2", "--out", tmp_path / "map")
    assert code == 0, err
    assert f"warning: {note}" in " ".join(out.split()), out
    stored = json.loads(read_session(copy).results["map"].attrs["summary_json"])
    assert stored["warnings"][0] == note


def test_a_session_too_thin_to_solve_is_refused_naming_the_reading(
    skipped_run, capsys, tmp_path
) -> None:
    """What is left after the points are left out is still checked: a station that sees 4
    points is refused, and for a session the message names the session and the reading's
    station, segment and point, not a line; for the same readings as a CSV, the line."""
    _, session, _, _, _ = skipped_run
    records = read_journal(Journal.journal_path(session))
    s5 = [r["point"] for r in records if r["type"] == "reading" and r["station"] == "S5"]
    keep = set(s5[1:5])  # not P1-01, which is left out (seen from S4 and S5 only)
    thin = [
        r for r in records if r["type"] != "reading" or r["station"] != "S5" or r["point"] in keep
    ]
    thin_session = tmp_path / "thin.h5"
    build_session(thin, thin_session, "", read_session(session).plan_text)
    code, out, err = volmap(capsys, "solve", thin_session, "--out", tmp_path / "s")
    assert code == 2 and out == "" and len(err.splitlines()) == 1, err
    assert f"{thin_session}: station S5 sees 4 point(s)" in err, err
    assert "line" not in err and "(first at the reading of station S5, segment S5" in err, err
    csv = tmp_path / "thin.csv"
    assert volmap(capsys, "export", thin_session, "-o", csv)[0] == 0
    code, out, err = volmap(capsys, "solve", csv, "--out", tmp_path / "c")
    assert code == 2 and len(err.splitlines()) == 1, err
    assert re.search(
        rf"{re.escape(str(csv))}, line \d+, column 'station': station S5 sees 4 "
        r"point\(s\)",
        err,
    ), err


def test_skips_that_leave_a_station_too_few_points_end_incomplete(tmp_path) -> None:
    """Four stops skipped at S5 (of a plan of 8 points a station): S5 sees 4 points, fewer than
    the 5 a station needs; the run ends incomplete (exit 3) and says what is unsolvable, which
    stops were skipped and what is left to do, as volmap solve then refuses."""
    plan = write_plan(tmp_path)
    plan.write_text(plan_text(planes=2, points=4, stations=STATIONS), encoding="utf-8")
    session = tmp_path / "s.h5"
    with World(seed=2, time_scale=TIME_SCALE) as world:
        term = Terminal(attended_args(world, plan, session))
        try:
            for station in ("S1", "S2", "S3", "S4", "S5"):
                term.wait_for(rf"place the tracker at station {station}\b.*press Enter")
                term.answer("")
                term.wait_for(r"mount the reflector for offset T1.*then press Enter")
                if station == "S5":
                    world.tracker.set_fault("beam_break", 1.0, 1)
                term.answer("")
            for k in range(4):  # the first four stops of S5 skipped
                term.wait_for(r"paused: BeamBroken.*(.*\n)*.*choice \[")
                if k < 3:
                    world.tracker.set_fault("beam_break", 1.0, 1)  # the next stop breaks too
                term.answer("s")
            term.wait_for(r"volmap run: (finished|incomplete)")
            status = term.exit_status()
        finally:
            term.close()
    shown = " ".join(term.seen.split())
    assert status == 3, shown
    assert "warning: with this skip" not in shown  # every point is still seen from 4 stations
    assert (
        "incomplete: every planned stop is measured, but the session cannot be solved: "
        "station S5 sees 4 point(s); a station with relative distances needs at least 5" in shown
    ), shown
    assert (
        "the 4 stops skipped or left out after faults (S5/P1-01:1, S5/P1-02:1, S5/P1-03:1, "
        f"S5/P1-04:1) are not measured by --resume; volmap map {session} --direct" in shown
    ), shown
    with pytest.raises(SystemExit) as info:
        main(["solve", str(session), "--out", str(tmp_path / "solve")])
    assert info.value.code == 2  # the run's verdict is the solve's
