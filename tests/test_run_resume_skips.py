"""Skips in old journals (session 3 hardening): before the ``defer`` event the unattended policy
journaled a ``skip``, final on resume, that nobody decided. An attended ``volmap run --resume``
asks about such skips; an unattended one keeps them and says so (app/cli/run.py,
:func:`~app.cli.run.settle_unconfirmed_skips`). On the simulators through the real CLI.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.test_run import make_world  # noqa: F401  (the fixture)
from tests.test_run_truth import volmap


def _legacy_journal(journal: Path, cut_after_readings: int | None = None) -> str:
    """Rewrite ``journal`` as volmap wrote it before the ``defer`` event: the unattended policy's
    deferral as a ``skip`` without ``by``. With ``cut_after_readings``, the journal ends that many
    readings after the skip, while the run is still at the skip's station (a run killed there).
    Returns the stop's key."""
    from app.journal import Journal, read_journal

    records = read_journal(journal)
    journal.unlink()
    new = Journal.create(journal, header=records[0].get("header"))
    key = None
    after = 0
    for r in records[1:]:
        if r.get("kind") in ("retry_deferred", "not_remeasured") or (
                r.get("kind") == "defer" and key is not None):
            continue  # the old volmap neither tried a deferred stop again nor left it out
        if r["type"] == "event" and r.get("kind") == "defer":
            key = r["key"]
            r = {**r, "kind": "skip", "message": f"stop {key} skipped"}
        new.append({k: v for k, v in r.items() if k != "seq"})
        if key is not None and r["type"] == "reading":
            after += 1
            if after == cut_after_readings:
                assert r["station"] == key.split("/", 1)[0]  # still at the skip's station
                break
    new.close()
    assert key is not None
    return key


def _legacy(tmp_path, capsys, world, cut_after_readings: int | None):
    from app.journal import Journal
    from tests.test_run import SMALL, run_args, write_plan
    from tests.test_run_truth import hide_first_stop_from_s1

    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    # hidden from S1: deferred, deferred again at the end of S1's block, left out
    hide_first_stop_from_s1(world, plan)
    code, _, err = volmap(capsys, *run_args(world, plan, session))
    assert code == 0, err
    world.tracker.obstacles.clear()  # the column is taken away
    journal = Journal.journal_path(session)
    key = _legacy_journal(journal, cut_after_readings)
    return world, plan, session, journal, key


@pytest.fixture
def legacy_run(tmp_path, capsys, make_world):  # noqa: F811
    """A 16-stop run whose first stop an old volmap's unattended policy skipped, killed two
    readings later at that stop's station S1."""
    return _legacy(tmp_path, capsys, make_world(), 2)


@pytest.fixture
def legacy_finished_run(tmp_path, capsys, make_world):  # noqa: F811
    """The same skip in a run that went on to its end: S1 is finished."""
    return _legacy(tmp_path, capsys, make_world(), None)


def _attended(world, plan, session) -> list[str]:
    a = world.addresses
    return ["run", plan, "--machine", a.machine_url, "--tracker", a.tracker_url, "--session",
            session, "--resume"]


def test_an_attended_resume_offers_an_old_unattended_skip_again(legacy_run, capsys,
                                                                monkeypatch) -> None:
    import io

    from app.journal import completed_keys, read_journal, unconfirmed_skips
    from tests.test_run import events, planned_keys, readings

    world, plan, session, journal, key = legacy_run
    assert unconfirmed_skips(read_journal(journal)) == [key]
    assert key in completed_keys(read_journal(journal))  # final, as the old volmap meant it
    monkeypatch.setattr("sys.stdin", io.StringIO("maybe\ny\n" + "\n" * 40))
    code, out, err = volmap(capsys, *_attended(world, plan, session))
    assert code == 0, err
    err = " ".join(err.split())  # the console wraps at 80 columns
    assert f"1 stop ({key}) skipped in an earlier run" in err
    assert "Measure them in this run? [y/n]" in err and "type y to measure" in err
    rows = readings(journal)
    assert sorted(r["key"] for r in rows) == sorted(planned_keys(plan))
    # measured at S1, where the run still was: before any reading of another station
    at = next(i for i, r in enumerate(rows) if r["key"] == key)
    assert rows[at]["station"] == "S1"
    assert all(r["station"] == "S1" for r in rows[:at])
    assert [e["key"] for e in events(journal, "reopen")] == [key]
    assert "finished: 16 readings (0 stops skipped" in out
    assert not unconfirmed_skips(read_journal(journal))


def test_no_keeps_the_old_skip_for_good_and_is_not_asked_again(legacy_run, capsys,
                                                               monkeypatch) -> None:
    import io

    from app.journal import read_journal, unconfirmed_skips
    from tests.test_run import events

    world, plan, session, journal, _key = legacy_run
    monkeypatch.setattr("sys.stdin", io.StringIO("n\n" + "\n" * 40))
    code, out, err = volmap(capsys, *_attended(world, plan, session))
    assert code == 0, err
    assert "finished: 15 readings (1 stop skipped" in out
    assert [e.get("by") for e in events(journal, "skip")] == [None, "technician"]
    assert not unconfirmed_skips(read_journal(journal))
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # a question now would end the input
    code, out, err = volmap(capsys, *_attended(world, plan, session))
    assert code == 0, err
    assert "earlier run" not in err


def test_an_unattended_resume_keeps_an_old_skip_and_says_so(legacy_run, capsys) -> None:
    from app.journal import read_journal, unconfirmed_skips
    from tests.test_run import run_args

    world, plan, session, journal, key = legacy_run
    code, out, err = volmap(capsys, *run_args(world, plan, session, "--resume"))
    assert code == 0, err
    err = " ".join(err.split())
    assert f"note: 1 stop ({key}) skipped in an earlier run" in err + out
    assert "they stay skipped (resume without --yes to be asked)" in err + out
    assert unconfirmed_skips(read_journal(journal)) == [key]  # still open for an attended run


def test_end_of_input_at_the_question_is_one_line_and_changes_nothing(legacy_run, capsys,
                                                                      monkeypatch) -> None:
    import io

    world, plan, session, journal, _key = legacy_run
    before = journal.read_bytes()
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    code, _, err = volmap(capsys, *_attended(world, plan, session))
    assert code == 2 and "no answer about the skipped stops" in err, err
    assert "Traceback" not in err
    assert journal.read_bytes() == before


def test_a_technician_skip_is_recorded_as_theirs() -> None:
    from app.journal import completed_keys, unconfirmed_skips

    records = [{"type": "event", "kind": "skip", "key": "S1/P1:1", "by": "technician"},
               {"type": "event", "kind": "skip", "key": "S1/P2:1"},
               {"type": "event", "kind": "reopen", "key": "S1/P2:1"},
               {"type": "event", "kind": "skip", "key": "S1/P3:1"},
               {"type": "reading", "key": "S1/P3:1"}]
    assert unconfirmed_skips(records) == []
    assert completed_keys(records) == {"S1/P1:1", "S1/P3:1"}
    assert completed_keys(records, include_skipped=False) == {"S1/P3:1"}


def test_resume_with_an_edited_grid_is_refused(tmp_path, capsys, make_world) -> None:  # noqa: F811
    """A resumed run of another plan measured one point id at two positions (the session held
    P1-01 at x = 150 and x = 250; only solve noticed): refused, nothing measured or written."""
    from app.journal import Journal
    from tests.test_run import SMALL, run_args, write_plan
    from tests.test_run_truth import hide_first_stop_from_s1

    plan = write_plan(tmp_path, **SMALL)
    session = tmp_path / "session.h5"
    world = make_world()
    # hidden from S1: deferred, deferred again at the end of S1's block, left out
    hide_first_stop_from_s1(world, plan)
    code, _, err = volmap(capsys, *run_args(world, plan, session))
    assert code == 0, err
    world.tracker.obstacles.clear()  # the column is taken away
    journal = Journal.journal_path(session)
    before = journal.read_bytes(), session.read_bytes()
    edited = tmp_path / "plan2.toml"
    edited.write_text(plan.read_text(encoding="utf-8").replace("x = [150.0, 1350.0]",
                                                                "x = [250.0, 1250.0]"),
                      encoding="utf-8")
    code, _, err = volmap(capsys, *run_args(world, edited, session, "--resume"))
    assert code == 2 and err.count("\n") == 1, err
    assert "was written with another plan: stop S1/P1-02:1 was measured with x = " in err
    assert "plan2.toml has" in err and "resume with the plan that started the run" in err
    assert (journal.read_bytes(), session.read_bytes()) == before
    code, _, err = volmap(capsys, *run_args(world, plan, session, "--resume"))  # the same plan
    assert code == 0, err


@pytest.mark.parametrize("attended", [True, False])
def test_an_old_skip_at_a_finished_station_is_not_offered_and_stays_skipped(
        legacy_finished_run, capsys, monkeypatch, attended) -> None:
    """Measuring it would send the tracker back to a station the run has left, and journal the
    new placement as that station (review 3, finding 1): it stays skipped, settled for good,
    and nothing is asked (the empty input would end the run at a question)."""
    import io

    from app.journal import completed_keys, read_journal, unconfirmed_skips
    from tests.test_run import events, readings, run_args

    world, plan, session, journal, key = legacy_finished_run
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    args = _attended(world, plan, session) if attended else run_args(world, plan, session,
                                                                     "--resume")
    code, out, err = volmap(capsys, *args)
    assert code == 0, err
    said = " ".join((err + out).split())
    assert (f"note: stop {key}, skipped in an earlier run, stays skipped: station S1 is "
            "finished (its station_end is journaled); a new placement of the tracker would "
            "be another station") in said
    assert "Measure them in this run?" not in said
    assert key not in {r["key"] for r in readings(journal)}
    assert len(readings(journal)) == 15 and "finished: 15 readings (1 stop skipped" in out
    assert [e.get("by") for e in events(journal, "skip")] == [None, "station_finished"]
    records = read_journal(journal)
    assert not unconfirmed_skips(records) and key in completed_keys(records)
