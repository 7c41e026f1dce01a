"""The report's identification: what ISO/IEC 17025:2017 7.8.2.1 asks a calibration report to
state, and its statement of conformity (7.8.6).

From the session: the item calibrated (the machine's name and serial), the tracker and its
calibration certificate (app/tracker_calibration.py), the method (how the map was made, the plan
and its SHA-256), the dates of calibration (first and last reading), the
specification the verdict applies (the machine file's ``[tolerances]`` and its SHA-256). From
the laboratory (:mod:`app.report_fields`: the plan's ``[report]`` table, overridden by
``volmap report --set``): report number, laboratory, place, customer, procedure, who
authorised the report, date of issue. A field not given is "not stated"; two have defaults
that are facts, labelled as such: the date of issue is the day the file is made, and the
report's identification is derived from the content (:func:`derived_id`).

The identification is printed on every page with "page x of y" (:func:`print_css`: CSS
paged media, page-margin boxes); the user's text enters the CSS as a string whose every
character but letters, digits and a few marks is a CSS escape, so it can neither end the
string nor the ``<style>`` element.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from app import __version__
from app.errors import InputError
from app.report_fields import FIELDS, NOT_STATED, check_fields

TITLE = "Calibration report: volumetric error map (ISO 230-1)"
"""The report's title (7.8.2.1 a)."""

LAB_FIELDS = ("laboratory", "laboratory_address", "place", "customer", "method", "approved_by")
"""The fields only the laboratory can give (7.8.2.1 b, c, e, o, p); while any is not stated the
page is a draft, and says so in its title and on every printed page (review 3, finding 17)."""


def title_of(ident: Identification) -> str:
    """The page's title: :data:`TITLE`, or "Draft, not a complete calibration report (not
    stated: …)" while a laboratory field is missing."""
    if not ident.missing:
        return TITLE
    return ("Draft, not a complete calibration report (not stated: "
            + ", ".join(FIELDS[k].label.lower() for k in ident.missing) + "): " + TITLE)


RELATION = ("The results relate only to the item calibrated, as it was at the dates of "
            "calibration stated above.")
"""7.8.2.1 l), on the page as is."""

DERIVED = ("derived by volmap from the session file, the software version and the fields "
           "given (SHA-256); report_id gives the laboratory's own number")
"""How a report identification that the laboratory did not give was made."""


@dataclass(frozen=True)
class Identification:
    """What the header states, as text (escaped where it enters markup).

    Attributes
    ----------
    report_id : str
        The report's identification, given or derived.
    rows : list of (label, value)
        The identification table's rows, in order.
    specification : str
        What the verdict is checked against, and where it came from (7.8.6).
    """

    report_id: str
    rows: list[tuple[str, str]]
    specification: str
    missing: tuple[str, ...] = ()
    """The :data:`LAB_FIELDS` not stated (a draft while any is)."""


def plan_fields(plan_text: str, where: str) -> dict[str, str]:
    """The ``[report]`` table of the plan recorded in a session ({} without one).

    ``volmap run`` checked it when it read the plan; it is checked again here (a session
    may come from elsewhere). InputError names the session (``where``) and the key."""
    if not plan_text.strip():
        return {}
    try:
        table = tomllib.loads(plan_text).get("report")
    except tomllib.TOMLDecodeError:
        return {}  # a plan text volmap did not write: nothing to take from it
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise InputError("the plan recorded in the session: report: must be a table", where)
    try:
        return check_fields(table)
    except ValueError as exc:
        raise InputError(f"the plan recorded in the session: report.{exc}", where) from None


def derived_id(session_path: str | Path, fields: dict[str, str]) -> str:
    """``volmap-`` and 12 hex digits of the SHA-256 of the session file, volmap's version and
    the fields given: another session, version or field is another identification, the same
    ones give the same (the report is then the same)."""
    h = hashlib.sha256()
    with open(session_path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    h.update(json.dumps([__version__, sorted(fields.items())], ensure_ascii=False).encode())
    return "volmap-" + h.hexdigest()[:12]


def digest(text: str) -> str:
    """The first 16 hex digits of the SHA-256 of ``text`` (UTF-8): names a recorded file."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def reading_times(d) -> tuple[datetime.datetime, datetime.datetime] | None:
    """First and last reading of the session, UTC (None when the readings carry no time)."""
    obs = d.s.observations
    if "time" not in obs.columns:
        return None
    t = [float(v) for v in obs["time"] if isinstance(v, int | float) and math.isfinite(v)]
    if not t:
        return None
    return (datetime.datetime.fromtimestamp(min(t), datetime.UTC),
            datetime.datetime.fromtimestamp(max(t), datetime.UTC))


def calibration_dates(d) -> str:
    """7.8.2.1 i): the first and last reading, else the run's start, else not stated."""
    times = reading_times(d)
    if times is None:
        started = str(d.meta.get("started") or "")
        return f"{started} (the run's start; the readings carry no time)" if started \
            else NOT_STATED
    first, last = times
    end = "%H:%M:%S" if first.date() == last.date() else "%Y-%m-%d %H:%M:%S"
    return (f"{first:%Y-%m-%d %H:%M:%S} – {last.strftime(end)} UTC (first and last "
            "reading)")


def method_text(d) -> str:
    """7.8.2.1 f): how the map was made (volmap's method and its options) and the plan."""
    summary = d.map_summary
    if d.map is None:
        how = "laser-tracker multilateration (no error map in this session)"
    else:
        solve = ("the ISO 230-1 rigid-body error model fitted straight to the distances "
                 "(volmap map --direct)" if "direct" in summary else
                 "network adjustment of the distances (volmap solve), then the ISO 230-1 "
                 "rigid-body error model fitted to the adjusted points (volmap map)")
        basis = {"legendre": "Legendre", "bspline": "B-spline"}.get(
            str(summary.get("basis", "")), str(summary.get("basis", "") or "?"))
        how = (f"laser-tracker multilateration: {solve}, {basis} degree "
               f"{summary.get('degree', '?')}, {summary.get('parameters', '?')} parameters")
    plan = d.s.plan_text
    if plan.strip():
        name = d.s.plan_name or Path(str(d.meta.get("plan", "") or "?")).name
        how += f"; plan {name!r} (SHA-256 {digest(plan)} of the plan recorded in the session)"
    else:
        how += "; no plan recorded in the session"
    return how + f"; volmap {__version__} (docs/errormap.md)"


def specification_text(d) -> str:
    """7.8.6: the specification the verdict applies, and where it came from."""
    if not d.machine_text:
        return "none: the session holds no machine file (no tolerances)"
    from reports.data import machine_info

    name = machine_info(d.machine_text).get("name") or "?"
    where = ("recorded in the session" if d.s.machine_text else
             "the error map was made with (volmap map --machine)")
    return (f"the [tolerances] of the machine file {where} (machine {str(name)!r}, SHA-256 "
            f"{digest(d.machine_text)})")


def check_issue_date(issue: str, d) -> None:
    """Refuse a date of issue before the calibration's first reading or after tomorrow."""
    day = datetime.date.fromisoformat(issue)
    times = reading_times(d)
    if times is not None and day < times[0].date():
        raise InputError(f"issue_date {issue} is before the calibration "
                         f"({times[0].date().isoformat()}): a report is issued after it")
    tomorrow = datetime.datetime.now(datetime.UTC).date() + datetime.timedelta(days=1)
    if day > tomorrow:
        raise InputError(f"issue_date {issue} is in the future (the latest date taken is "
                         f"{tomorrow.isoformat()})")


def identification(d, given: dict[str, str]) -> Identification:
    """The header's identification of session data ``d`` (reports.html._Data) with the
    laboratory's fields: the plan's ``[report]`` overridden by ``given`` (``--set``)."""
    fields = plan_fields(d.s.plan_text, str(d.s.path)) | given
    today = datetime.datetime.now(datetime.UTC).date().isoformat()
    if "issue_date" in fields:
        check_issue_date(fields["issue_date"], d)
        issued = fields["issue_date"]
    else:
        issued = f"{today} (the date this file was made)"
    if "report_id" in fields:
        report_id, shown_id = fields["report_id"], fields["report_id"]
    else:
        report_id = derived_id(d.s.path, fields | {"issue_date": today})
        shown_id = f"{report_id} ({DERIVED})"
    from reports.data import machine_info

    serial = (str(d.meta.get("machine_serial") or "").strip()
              or str(machine_info(d.machine_text).get("serial") or ""))

    def given_or(key: str) -> str:
        return fields.get(key, NOT_STATED)

    rows = [(FIELDS["report_id"].label, shown_id), (FIELDS["issue_date"].label, issued)]
    rows += [(FIELDS[k].label, given_or(k)) for k in ("laboratory", "laboratory_address",
                                                       "place", "customer", "customer_address")]
    from app.tracker_calibration import calibration
    from reports.traceability import tracker_identity_text

    # the reference standard and its certificate (review 3, finding 8): the rule the verdict
    # applies (app/tracker_calibration.py) on the same session record
    tracker = (tracker_identity_text(d) + "; calibration: "
               + calibration(d.meta, d.s.plan_text or "").text())
    rows += [("Machine", d.machine_shown), ("Machine serial", serial or NOT_STATED),
             ("Measuring instrument (tracker)", tracker),
             ("Date(s) of calibration", calibration_dates(d)),
             ("Method", method_text(d)), (FIELDS["method"].label, given_or("method")),
             (FIELDS["approved_by"].label, given_or("approved_by"))]
    missing = tuple(k for k in LAB_FIELDS if k not in fields)
    return Identification(report_id, rows, specification_text(d), missing)


def css_string(text: str) -> str:
    """``text`` as a CSS string: every character but ASCII letters, digits, space and
    ``-_.:,`` written as a six-digit CSS escape and one space (``<`` is ``\\00003c ``), so that
    nothing in it can end the string, the rule or the ``<style>`` element. The space ends the
    escape and is taken with it (CSS Syntax 3, §4.3.7: one white space after the hex digits
    is consumed), so a space in the text after an escaped character stays."""
    safe = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 -_.:,")
    return '"' + "".join(c if c in safe else f"\\{ord(c):06x} " for c in text) + '"'


def print_css(report_id: str, draft: bool = False) -> str:
    """Paged-media CSS: the report's identification at the top left of every printed page,
    "page x of y" at the top right (CSS Paged Media page-margin boxes, Chromium ≥ 131), the
    navigation left out of print; the paper size is the printer's (A4, Letter)."""
    head = ("DRAFT, " if draft else "") + "Report " + report_id
    return ("@page { margin: 16mm 12mm 14mm;\n"
            f"  @top-left {{ content: {css_string(head)}; font: 9pt sans-serif; "
            "color: #444; }\n"
            '  @top-right { content: "page " counter(page) " of " counter(pages); '
            "font: 9pt sans-serif; color: #444; } }\n"
            "@media print { nav { display: none; } body { max-width: none; padding: 0; }\n"
            "  h2 { break-after: avoid; } table, .plotly-graph-div { break-inside: avoid; } }\n")
