"""The report's identification (ISO/IEC 17025:2017 7.8.2.1, 7.8.6; review 2, finding 15).

What the laboratory gives — the plan's ``[report]`` table, ``volmap report --set`` over it — is
stated exactly (escaped where it enters markup); what it does not give is "not stated". What
the session holds is held against independent truth: the SHA-256 of the plan and machine files
on disk (the session records them verbatim), the readings' own times, the map's summary. Bad
fields are refused in one line, exit 2, nothing written. The printed pages (identification and
"page x of y" on every page, in Chromium's print to PDF) are checked in
tests/test_report.py::test_report_escapes_user_text.
"""

from __future__ import annotations

import datetime
import hashlib
import html
import json
import re
import shutil
from pathlib import Path

import pytest
from test_report import volmap
from test_report_import import header_fields

from app.errors import InputError
from app.report_fields import FIELDS, NOT_STATED

LAB = {"laboratory": "Kalibrierlabor Nord <GmbH> & Co", "laboratory_address":
       "Hafenstraße 1, 20457 Hamburg", "place": "at the customer's site, hall 3",
       "customer": "Acme \"Precision\" Ltd", "method": "QP-17 rev. 3 (volumetric, tracker)",
       "approved_by": "Dr. A. Prüfer, head of laboratory", "report_id": "KLN-2026-0042"}
"""A laboratory's [report] table (markup characters included: shown as text)."""


@pytest.fixture(scope="module")
def demo1(demo_run) -> Path:
    """The session's shared ``volmap demo --seed 1`` (tests/conftest.py; read-only)."""
    return demo_run(1).out


def toml_table(fields: dict[str, str]) -> str:
    return "\n[report]\n" + "".join(f"{k} = {json.dumps(v, ensure_ascii=False)}\n"
                                    for k, v in fields.items())


def with_plan(demo1: Path, folder: Path, extra: str) -> Path:
    """A copy of the demo session whose recorded plan is the demo's plan file + ``extra``, as
    ``volmap run`` records the plan it ran (the file's text verbatim)."""
    import h5py

    session = folder / "session.h5"
    shutil.copyfile(demo1 / "session.h5", session)
    text = (demo1 / "plan.toml").read_text(encoding="utf-8") + extra
    with h5py.File(session, "r+") as f:
        del f["plan/toml"]
        f["plan"].create_dataset("toml", data=text, dtype=h5py.string_dtype())
    return session


def today() -> set[str]:
    """Today's UTC date, and tomorrow's (a test running over midnight)."""
    now = datetime.datetime.now(datetime.UTC).date()
    return {now.isoformat(), (now + datetime.timedelta(days=1)).isoformat()}


def test_plan_report_table_is_read_and_checked(tmp_path) -> None:
    from procedures.plan import load_plan

    examples = Path(__file__).resolve().parents[1] / "examples"
    shutil.copy(examples / "machine-cmm.toml", tmp_path)
    base = (examples / "plan-seed000.toml").read_text(encoding="utf-8")
    plan = tmp_path / "plan.toml"
    plan.write_text(base + toml_table(LAB), encoding="utf-8")
    assert load_plan(plan).report == LAB
    assert load_plan(examples / "plan-seed000.toml").report == {}
    assert base.endswith("\n")
    line = base.count("\n") + 3  # a blank line, the [report] header, then its key
    refused = [
        ('customer = "a\\u001b[31m"', "report.customer: contains an escape (U+001B)"),
        ('customer = "   "', "report.customer: must not be empty"),
        (f'customer = "{"x" * 201}"', "report.customer: 201 characters: at most 200"),
        ('report_id = 7', "report.report_id: must be text, not int"),
        ("issue_date = 2026-12-22", "report.issue_date: the date of issue is known when the "
         "report is issued: give it to volmap report --set issue_date=YYYY-MM-DD"),
        ('costumer = "Acme"', "report.costumer: unknown key (known here: approved_by, "),
    ]
    for body, message in refused:
        plan.write_text(base + "\n[report]\n" + body + "\n", encoding="utf-8")
        with pytest.raises(InputError) as info:
            load_plan(plan)
        assert str(info.value).startswith(f"{plan}, line {line}: {message}"), str(info.value)
    plan.write_text('report = "KLN-1"\n' + base, encoding="utf-8")  # a root key, not a table
    with pytest.raises(InputError, match="report: must be a table, not 'KLN-1'"):
        load_plan(plan)


def test_report_states_the_plans_fields_and_set_over_them(demo1, tmp_path) -> None:
    session = with_plan(demo1, tmp_path, toml_table(LAB))
    page = tmp_path / "r.html"
    issued = min(today())
    code, out = volmap("report", session, "-o", page, "--set", "customer=Other Customer",
                       "--set", f"issue_date={issued}")
    assert code == 0, out
    fields = header_fields(page)
    for key, value in LAB.items():
        expected = "Other Customer" if key == "customer" else value
        assert fields[FIELDS[key].label] == expected, (key, fields[FIELDS[key].label])
    assert fields["Customer address"] == NOT_STATED
    assert fields["Date of issue"] == issued
    text = page.read_text(encoding="utf-8")
    assert html.escape(LAB["laboratory"]) in text and LAB["laboratory"] not in text
    title = re.search(r"<title>(.*?)</title>", text).group(1)
    assert html.unescape(title).startswith("KLN-2026-0042: volmap report of ")
    assert '@top-left { content: "Report KLN-2026-0042";' in text
    # every laboratory field given: the full title, no draft mark (review 3, finding 17)
    assert "<h1>Calibration report: volumetric error map (ISO 230-1)</h1>" in text
    assert "Draft" not in text and "DRAFT" not in text
    assert text.rstrip().endswith("<p class=\"end\">End of report KLN-2026-0042.</p>\n"
                                  "</body></html>")


def test_report_without_fields_says_not_stated_and_what_the_session_holds(demo1,
                                                                          tmp_path) -> None:
    from app.session import read_session

    pages = [tmp_path / f"r{i}.html" for i in range(3)]
    for page in pages[:2]:
        code, out = volmap("report", demo1 / "session.h5", "-o", page)
        assert code == 0, out
    fields = header_fields(pages[0])
    for key in ("laboratory", "laboratory_address", "place", "customer", "customer_address",
                "method", "approved_by"):
        assert fields[FIELDS[key].label] == NOT_STATED, key
    issue, note = fields["Date of issue"].split(" ", 1)
    assert issue in today() and note == "(the date this file was made)"
    assert "The results relate only to the item calibrated" in pages[0].read_text("utf-8")
    # review 3, finding 17: without the laboratory's fields the page says it is a draft, in
    # its title and on every printed page
    head = re.search(r"<h1>(.*?)</h1>", pages[0].read_text("utf-8")).group(1)
    assert html.unescape(head) == (
        "Draft, not a complete calibration report (not stated: laboratory, laboratory "
        "address, place of calibration, customer, procedure, authorised by): Calibration "
        "report: volumetric error map (ISO 230-1)")
    assert '@top-left { content: "DRAFT, Report ' in pages[0].read_text("utf-8")
    # a derived identification: the same session and fields give the same, another field
    # another one; never presented as the laboratory's number
    derived = fields["Report identification"]
    assert re.fullmatch(r"volmap-[0-9a-f]{12} \(derived by volmap from the session file, .*"
                        r"report_id gives the laboratory's own number\)", derived), derived
    assert header_fields(pages[1])["Report identification"] == derived
    code, out = volmap("report", demo1 / "session.h5", "-o", pages[2], "--set", "place=hall 3")
    assert code == 0, out
    assert header_fields(pages[2])["Report identification"].split()[0] != derived.split()[0]
    # from the session: the item, the dates of its readings, the method and its plan, the
    # specification's machine file (the files on disk are what the run recorded, verbatim)
    assert fields["Machine"] == "volmap demo CMM (simulated)"
    assert fields["Machine serial"] == "SIM-DEMO"
    times = read_session(demo1 / "session.h5").observations["time"]
    first = datetime.datetime.fromtimestamp(times.min(), datetime.UTC)
    last = datetime.datetime.fromtimestamp(times.max(), datetime.UTC)
    assert first < last and first.date() == last.date()
    assert fields["Date(s) of calibration"] == (f"{first:%Y-%m-%d %H:%M:%S} – {last:%H:%M:%S} "
                                                "UTC (first and last reading)")
    plan_sha = hashlib.sha256((demo1 / "plan.toml").read_bytes()).hexdigest()[:16]
    summary = json.loads((demo1 / "map" / "summary.json").read_text(encoding="utf-8"))
    assert summary["degree"] == 3 and summary["basis"] == "legendre"
    assert (f"Legendre degree 3, {summary['parameters']} parameters; plan 'plan.toml' "
            f"(SHA-256 {plan_sha} of the plan recorded in the session)") in fields["Method"]
    machine_sha = hashlib.sha256((demo1 / "machine.toml").read_bytes()).hexdigest()[:16]
    head = html.unescape(re.sub(r"<[^>]+>", "", pages[0].read_text("utf-8").split(
        "</header>")[0]))
    assert ("Decision rule (ISO/IEC 17025 7.8.6): ISO 14253-1 with U = 2u (k = 2, coverage "
            "probability ≈ 95 %, normal distribution assumed), as the verdict section states "
            "it; specification: the [tolerances] of the machine file recorded in the session "
            f"(machine 'volmap demo CMM (simulated)', SHA-256 {machine_sha}).") in head


REFUSED_SET = [
    ("customer=Acme\x1b[31m", "--set customer: contains an escape (U+001B); control "
     "characters and line breaks are not allowed in text"),
    ("approved_by=A\nB", "--set approved_by: contains a line feed (U+000A)"),
    ("laboratory=Lab\u202e", "--set laboratory: contains a bidirectional control (U+202E)"),
    ("report_id=" + "9" * 65, "--set report_id: 65 characters: at most 64"),
    ("customer=", "--set customer: must not be empty"),
    ("costumer=Acme", "--set costumer: unknown field (known: report_id, issue_date, "),
    ("customer", "--set 'customer': not KEY=VALUE"),
    ("issue_date=2026-02-30", "--set issue_date: '2026-02-30' is not a date YYYY-MM-DD"),
    ("issue_date=22.12.2026", "--set issue_date: '22.12.2026' is not a date YYYY-MM-DD"),
    ("issue_date=2000-01-01", "issue_date 2000-01-01 is before the calibration ("),
    ("issue_date=2999-01-01", "issue_date 2999-01-01 is in the future"),
]


@pytest.mark.parametrize(("setting", "message"), REFUSED_SET,
                         ids=[s.split("=")[0] + str(i) for i, (s, _) in enumerate(REFUSED_SET)])
def test_report_refuses_a_bad_field_in_one_line(demo1, tmp_path, setting, message) -> None:
    page = tmp_path / "r.html"
    code, out = volmap("report", demo1 / "session.h5", "-o", page, "--set", setting)
    assert code == 2 and out.count("\n") == 1 and "Traceback" not in out, out
    assert out.startswith(f"volmap: error: {message}"), out
    assert not page.exists()


def test_report_refuses_a_field_given_twice_and_a_bad_stored_plan(demo1, tmp_path) -> None:
    page = tmp_path / "r.html"
    code, out = volmap("report", demo1 / "session.h5", "-o", page, "--set", "customer=A",
                       "--set", "customer=B")
    assert (code, out) == (2, "volmap: error: --set customer: given twice\n")
    # a session from elsewhere whose recorded plan states a field volmap run would refuse
    session = with_plan(demo1, tmp_path, toml_table({"customer": "x" * 300}))
    code, out = volmap("report", session, "-o", page)
    assert (code, out) == (2, f"volmap: error: {session}: the plan recorded in the session: "
                           "report.customer: 300 characters: at most 200 (the customer's "
                           "name)\n")
    assert not page.exists()
