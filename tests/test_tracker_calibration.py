"""No proven decision on a length without the tracker's calibration (review 3, finding 8).

The rule (app/tracker_calibration.py, ISO/IEC 17025 6.5, 6.4.13 e, 7.8.6): a check of a length
is proven only when the session records the certificate's number, its issuing laboratory, the
calibration date and the due date, and the run started within that period. It is a rule on
the record, not a statistical test (no false-alarm rate of its own; the decisions it lets
through keep theirs). Truth: the rule as its docstring and docs/reports.md state it, by hand
dates; through the real command line the demo (a simulated certificate: decided), the demo's
table round-tripped without the certificate lines (undecided) and with a due date before the
run (expired: warned and undecided).
"""

from __future__ import annotations

import html
import io
import json
import re
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

from app.cli import main
from app.tracker_calibration import NOT_RECORDED_GAP, calibration
from reports.decision import u_gaps

CERT = {"tracker_certificate": "C-7", "tracker_calibrated_by": "Lab A",
        "tracker_calibrated": "2026-03-01", "tracker_calibration_due": "2027-03-01"}
RUN = {"started": "2026-12-22T09:00:00Z"}


def volmap(*args) -> tuple[int, str]:
    """``volmap ARGS`` through the real entry point; (exit status, stdout and stderr)."""
    buf = io.StringIO()
    with redirect_stdout(buf), redirect_stderr(buf), pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    code = info.value.code
    return (0 if code is None else int(code)), buf.getvalue()


@pytest.mark.parametrize("meta, status, gap", [
    ({**CERT, **RUN}, "valid", ""),
    (RUN, "not recorded", NOT_RECORDED_GAP),
    ({**CERT, **RUN, "tracker_calibrated_by": ""}, "incomplete",
     "tracker calibration incomplete (not recorded: issuing laboratory)"),
    ({"tracker_certificate": "C-7", **RUN}, "incomplete",
     "tracker calibration incomplete (not recorded: issuing laboratory, calibration date, next "
     "calibration due)"),
    ({**CERT, "started": "2027-03-02T00:00:00Z"}, "expired",
     "tracker calibration expired (due 2027-03-01, run 2027-03-02)"),
    ({**CERT, "started": "2027-03-01T23:00:00Z"}, "valid", ""),  # the due day is in the period
    # the calibration day itself is in the period, at any hour (review 6, TC2)
    ({**CERT, "started": "2026-03-01T00:00:00Z"}, "valid", ""),
    ({**CERT, "started": "2026-02-28T23:00:00Z"}, "after the run",
     "tracker calibrated 2026-03-01, after the run (2026-02-28)"),
    (CERT, "run date unknown", "tracker calibration's validity at the measurement unknown (the "
     "session records no start date)"),
    ({**CERT, **RUN, "tracker_calibration_due": "soon"}, "malformed",
     "tracker_calibration_due: 'soon' is not a date YYYY-MM-DD"),
    ({**CERT, **RUN, "tracker_calibrated": "2026-03-01T10:00"}, "malformed",
     "tracker_calibrated: '2026-03-01T10:00' is not a date YYYY-MM-DD"),
])
def test_the_rule_by_hand(meta, status, gap) -> None:
    c = calibration(meta, "")
    assert (c.status, c.gap) == (status, gap)
    assert bool(c.warning) == (status == "expired")
    # the verdict takes the map's record as it is
    assert u_gaps({"uncertainty_contents": {"included": [{"name": "machine temperature"},
                                                         {"name": "tracker scale"}]},
                   "tracker_calibration": c.as_dict()}) == ([gap] if gap else [])


def test_the_plan_is_the_fallback_and_an_older_map_has_none() -> None:
    plan = ('[tracker]\ncertificate = "C-9"\ncalibrated_by = "Lab B"\ncalibrated = 2026-01-05'
            '\ncalibration_due = 2027-01-05\n')
    c = calibration(RUN, plan)
    assert c.status == "valid" and c.source == "the plan's [tracker] table"
    assert c.fields["calibrated"] == "2026-01-05"
    assert calibration({**CERT, **RUN}, plan).fields["certificate"] == "C-7"  # record first
    assert NOT_RECORDED_GAP in u_gaps({"uncertainty_contents": {"included": [
        {"name": "machine temperature"}, {"name": "tracker scale"}]}})


def page_text(page: Path) -> str:
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", page.read_text(encoding="utf-8")))
                    .split())


def test_the_demos_simulated_certificate_decides_and_is_stated(demo_run) -> None:
    """The demo states a simulated certificate: its map's record is valid, the verdict is
    proven, the report's identification block and the exports' README.txt name it."""
    out = demo_run(1).out
    s = json.loads((out / "map" / "summary.json").read_text(encoding="utf-8"))
    assert s["tracker_calibration"]["status"] == "valid"
    assert s["tracker_calibration"]["certificate"].startswith("SIMULATED-0001")
    assert s["decision_rule"]["missing"] == []
    text = page_text(out / "report.html")
    assert re.search(r"Measuring instrument \(tracker\) volmap SimTracker, serial SIM-0001, "
                     r"firmware 1\.0; calibration: certificate SIMULATED-0001 \(simulated "
                     r"tracker, no real certificate\), issued by volmap simulator \(simulated, "
                     r"not a calibration laboratory\), calibrated [0-9-]{10}, next due "
                     r"[0-9-]{10}: within its period at the run", text), text[:3000]
    readme = (out / "compensation" / "grid" / "README.txt").read_text(encoding="utf-8")
    assert "tracker_calibration certificate SIMULATED-0001" in readme


@pytest.fixture(scope="module")
def table(demo_run, tmp_path_factory) -> tuple[list[str], Path, Path]:
    """(the demo's table's lines, the demo's machine file, a folder)."""
    demo = demo_run(1).out
    root = tmp_path_factory.mktemp("cal")
    assert volmap("export", demo / "session.h5", "--format", "csv", "-o", root / "t.csv")[0] \
        == 0
    return (root / "t.csv").read_text(encoding="utf-8").splitlines(), demo / "machine.toml", root


def mapped(table, name: str, edit) -> tuple[dict, str, Path]:
    """The demo's table with ``edit(lines)``, imported, mapped and reported: (summary.json,
    the map's console, the report page)."""
    lines, machine, root = table
    csv = root / f"{name}.csv"
    csv.write_text("\n".join(edit(list(lines))) + "\n", encoding="utf-8")
    session = root / f"{name}.h5"
    assert volmap("import", csv, "-o", session, "--machine", machine)[0] == 0
    code, out = volmap("map", session, "--degree", 3)
    assert code == 0, out
    page = root / f"{name}.html"
    assert volmap("report", session, "-o", page)[0] == 0
    return json.loads((root / f"{name}.map" / "summary.json").read_text(encoding="utf-8")), \
        out, page


def test_without_the_certificate_no_length_is_proven(table) -> None:
    """The demo's readings without their '# tracker_certificate …' lines: the same 30 µm the
    demo proves beyond 15 µm is "undecided: U incomplete (tracker calibration not recorded)"."""
    s, _, page = mapped(table, "none", lambda ls: [
        ln for ln in ls if not ln.startswith(("# tracker_certificate", "# tracker_calibrat"))])
    assert s["decision_rule"]["missing"] == [NOT_RECORDED_GAP]
    assert s["decision_rule"]["lengths"] == "undecided: U incomplete (tracker calibration not " \
        "recorded)"
    text = page_text(page)
    assert "U incomplete (tracker calibration not recorded)" in text
    assert "FAIL: non-conformance proven" not in text and "(proven): volumetric" not in text


def test_an_expired_certificate_is_warned_of_and_proves_nothing(table) -> None:
    """Due the day before the run started: `volmap map` warns, the lengths are undecided."""
    started = next(ln for ln in table[0] if ln.startswith("# started:")).split(":", 1)[1]
    run = started.strip()[:10]
    import datetime

    due = (datetime.date.fromisoformat(run) - datetime.timedelta(days=1)).isoformat()
    done = (datetime.date.fromisoformat(run) - datetime.timedelta(days=400)).isoformat()

    def edit(ls):
        ls = [ln for ln in ls
              if not ln.startswith(("# tracker_calibrated:", "# tracker_calibration_due:"))]
        return [f"# tracker_calibrated: {done}", f"# tracker_calibration_due: {due}", *ls]

    s, out, _ = mapped(table, "expired", edit)
    gap = f"tracker calibration expired (due {due}, run {run})"
    assert s["decision_rule"]["missing"] == [gap]
    said = [ln for ln in out.splitlines() if "tracker calibration expired" in ln]
    assert len(said) == 1 and said[0].strip().startswith("warning: tracker calibration "
                                                          "expired: certificate SIMULATED-0001")
    assert f"was due for recalibration on {due}, the run started {run}" in said[0]


def test_a_malformed_recorded_date_is_refused_in_one_line(table) -> None:
    """An imported '# tracker_calibration_due:' line that is not a date: `volmap map` exits 2
    with one line naming the session and the key (no map written)."""
    lines, machine, root = table
    csv = root / "bad.csv"
    csv.write_text("\n".join(["# tracker_calibration_due: 2027-02-30"] + [
        ln for ln in lines if not ln.startswith("# tracker_calibration_due:")]) + "\n",
        encoding="utf-8")
    session = root / "bad.h5"
    assert volmap("import", csv, "-o", session, "--machine", machine)[0] == 0
    code, out = volmap("map", session, "--degree", 3)
    said = [ln for ln in out.splitlines() if ln.strip()]
    assert code == 2 and len(said) == 1, out
    assert said[0].startswith("volmap: error:") and "bad.h5" in said[0]
    assert "tracker_calibration_due: '2027-02-30' is not a date YYYY-MM-DD" in said[0]
    assert "Traceback" not in out and not (root / "bad.map").exists()


@pytest.mark.parametrize("table, status, said", [
    ("", "not recorded", "the tracker's calibration: not stated ([tracker] certificate, "
     "calibrated_by, calibrated, calibration_due) (a run today proves no length: 'undecided: "
     "U incomplete (tracker calibration not recorded)', docs/reports.md)"),
    ('[tracker]\ncertificate = "C-1"\ncalibrated_by = "Lab"\ncalibrated = 2020-01-01\n'
     'calibration_due = 2021-01-01\n', "expired", "the tracker's calibration: certificate C-1, "
     "issued by Lab, calibrated 2020-01-01, next due 2021-01-01: tracker calibration expired (due "
     "2021-01-01, run {today}) (a run today proves no length: 'undecided: U incomplete (tracker "
     "calibration expired (due 2021-01-01, run {today}))', docs/reports.md)"),
    ('[tracker]\ncertificate = "C-1"\ncalibrated_by = "Lab"\ncalibrated = 2020-01-01\n'
     'calibration_due = 2999-01-01\n', "valid", "the tracker's calibration: certificate C-1, "
     "issued by Lab, calibrated 2020-01-01, next due 2999-01-01: within its period at the run "
     "({today})"),
])
def test_plan_check_says_what_a_run_today_can_prove(tmp_path: Path, table: str, status: str,
                                                    said: str) -> None:
    """`volmap plan check` holds the plan's certificate against a run today (the same rule)."""
    import datetime
    import shutil

    root = Path(__file__).resolve().parents[1] / "examples"
    shutil.copy(root / "machine-cmm.toml", tmp_path / "machine-cmm.toml")
    plan = tmp_path / "plan.toml"
    plan.write_text((root / "plan-seed000.toml").read_text(encoding="utf-8") + "\n" + table,
                    encoding="utf-8")
    code, out = volmap("plan", "check", plan)
    today = datetime.date.today().isoformat()
    assert code == 0 and said.format(today=today) in [ln.strip() for ln in out.splitlines()], out
    code, out = volmap("plan", "check", plan, "--json")
    assert json.loads(out)["tracker_calibration"]["status"] == status
