"""``volmap run``'s station flags, the resume's same-plan check and the resume question, rule
by rule (review 7 RN3, RN4, RN6, RN10): refused before any device is opened, in one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.cli import main
from app.cli.run import RunError, check_same_plan, settle_unconfirmed_skips
from procedures.calibration import calibration
from procedures.plan import load_plan
from tests.test_run import write_plan

NOWHERE = ["--machine", "modbus://127.0.0.1:1", "--tracker", "socket://127.0.0.1:1"]


def volmap(capsys, *args) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    return int(info.value.code or 0), capsys.readouterr().err


@pytest.mark.parametrize(("stations", "flag", "message"), [
    (None, "S9", "--stations: the plan names its stations already"),
    ((), "S1,S1", "--stations: a station id is given twice"),
    ((), "S1,S 2", "--stations: 'S 2' is not a station id"),
])
def test_station_flags_refused_before_any_device(tmp_path: Path, capsys, stations, flag,
                                                 message) -> None:
    kw = {} if stations is None else {"stations": stations}
    plan = write_plan(tmp_path, **kw)
    code, err = volmap(capsys, "run", plan, "--stations", flag, *NOWHERE, "--session",
                       tmp_path / "s.h5")
    assert code == 2 and err.startswith(f"volmap: error: {message}"), err
    assert err.count("\n") == 1 and "cannot connect" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["machine.toml", "plan.toml"]


@pytest.mark.parametrize("name", ["x", "y", "z", "tx", "ty", "tz"])
def test_resume_refuses_a_reading_at_another_position_or_reflector_offset(
        tmp_path: Path, name: str) -> None:
    """A reading whose commanded position or reflector offset t differs from the plan's stop
    (here by 0.5 mm) was taken with another plan: one point id at two positions."""
    plan = load_plan(write_plan(tmp_path))
    ids = [s.id for s in plan.stations]
    stop = next(m.args for m in calibration(plan, ids) if m.command == "measure")
    reading = {"type": "reading", "key": stop["key"],
               **{k: stop[k] for k in ("x", "y", "z", "tx", "ty", "tz")}}
    check_same_plan(plan, ids, [reading], tmp_path / "j")  # the same: accepted
    reading[name] += 0.5
    with pytest.raises(RunError, match=rf"stop {stop['key']} was measured with {name} = "):
        check_same_plan(plan, ids, [reading], tmp_path / "j")


class Screen:
    """What settle_unconfirmed_skips uses of the run's screen: the answers typed."""

    def __init__(self, answers: list[str]) -> None:
        self.answers, self.shown = list(answers), []

    def discard_typeahead(self) -> None:
        pass

    def ask(self, text: str) -> str:
        self.shown.append(text)
        return self.answers.pop(0)

    def echo(self, text: str) -> None:
        self.shown.append(text)


class Journal:
    def __init__(self) -> None:
        self.records: list[dict] = []

    def append(self, record: dict) -> None:
        self.records.append(record)


@pytest.mark.parametrize(("answers", "kind"), [(["yes"], "reopen"), (["Y"], "reopen"),
                                               (["maybe", "no"], "skip"), (["n"], "skip")])
def test_the_resume_question_about_old_skips_takes_y_yes_n_no(answers, kind) -> None:
    records = [{"type": "event", "kind": "skip", "key": "S1/P1:1"},
               {"type": "event", "kind": "skip", "key": "S1/P2:1"}]
    journal, screen = Journal(), Screen(answers)
    settle_unconfirmed_skips(journal, records, screen, yes=False)
    assert [(r["kind"], r["key"]) for r in journal.records] == [(kind, "S1/P1:1"),
                                                                (kind, "S1/P2:1")]
    assert not screen.answers  # every answer read: "maybe" asked again


def test_a_run_whose_every_stop_was_skipped_is_not_finished(tmp_path: Path) -> None:
    """Every planned stop skipped by the technician: nothing is left to measure, but a session
    without a reading is not a finished calibration (review 7 RN8)."""
    from app.cli.run import _completion

    plan = load_plan(write_plan(tmp_path))
    ids = [s.id for s in plan.stations]
    keys = [m.key for m in calibration(plan, ids) if m.command == "measure"]
    skips = [{"type": "event", "kind": "skip", "key": k, "by": "technician"} for k in keys]
    assert _completion(plan, ids, skips) == ("incomplete", "no reading was taken")
    done = [*skips[1:], {"type": "reading", "key": keys[0]}]
    assert _completion(plan, ids, done) == ("finished", "")
    assert _completion(plan, ids, done[1:])[0] == "incomplete"  # one stop left
