"""The tracker's calibration certificate behind a decision on a length (review 3, finding 8).

A decision on a length (ISO 14253-1 with U = 2u, reports/decision.py ``u_gaps``) needs a U
whose tracker scale term rests on a calibration: ISO/IEC 17025 6.5 (metrological
traceability: an unbroken chain of calibrations) and 7.8.6 (a statement of conformity from
such results). The plan's ``[tracker]`` table states the certificate — its number, the
laboratory that issued it, the date of the calibration and the date the next one is due (the
user's own calibration programme, 17025 6.4.7 / 6.4.13 e) — the run records it in its start
record (app/cli/run.py ``traceability_fields``), and an export / import round trip carries it
as ``# tracker_…:`` lines. The session's record comes first, the plan the session holds is the
fallback (app/tracker_record.py).

A proven decision on a length needs all four fields and the measurement (the run's start date)
within the calibration's period. Anything else is a gap of U's traceability with its reason:
not recorded, incomplete, expired (also a warning), measured before the calibration, or no
date of the measurement. This is a rule, not a statistical test: it has no false-alarm rate of
its own (the decisions it lets through keep theirs, reports/decision.py).

Pure: metadata and plan text in, words out (no I/O).
"""

from __future__ import annotations

import datetime
from collections.abc import Mapping
from dataclasses import dataclass

from app.tracker_record import RECORDED, plan_tracker

CALIBRATION_FIELDS = (("certificate", "certificate number"),
                      ("calibrated_by", "issuing laboratory"),
                      ("calibrated", "calibration date"),
                      ("calibration_due", "next calibration due"))
"""The ``[tracker]`` keys of the certificate (session metadata ``tracker_<key>``) and their
words; every one is needed for a proven decision on a length."""

NOT_RECORDED_GAP = "tracker calibration not recorded"
"""The verdict's words when the session names no certificate (nor an older map's summary)."""


def _day(text: str) -> datetime.date | None:
    """The day of an ISO 8601 date or date-time text (the run's ``started``), or None."""
    try:
        return datetime.date.fromisoformat(str(text).strip()[:10])
    except ValueError:
        return None


def _date(text: str) -> datetime.date | None:
    """A calibration date: exactly ``YYYY-MM-DD`` (as the plan allows it), or None."""
    text = str(text).strip()
    if len(text) != 10 or not text.isascii():
        return None
    try:
        return datetime.date.fromisoformat(text)
    except ValueError:
        return None


@dataclass(frozen=True)
class Calibration:
    """The tracker's calibration as the session records it, and what a decision may claim.

    Attributes
    ----------
    fields : dict of str to str
        The recorded :data:`CALIBRATION_FIELDS` (key -> text; absent: not recorded).
    source : str
        Where they came from, in words ("" when none is recorded).
    run_date : str or None
        The day the run started (session metadata ``started``), ISO 8601.
    status : str
        ``valid``, ``not recorded``, ``incomplete``, ``malformed`` (a date that is not
        ``YYYY-MM-DD``: ``volmap map`` refuses it in one line), ``expired``, ``after the run``
        or ``run date unknown``.
    gap : str
        The verdict's words for a length check's gap ("" when valid).
    warning : str
        The map's warning ("" when valid or when the gap says it all).
    """

    fields: dict
    source: str
    run_date: str | None
    status: str
    gap: str
    warning: str

    def text(self) -> str:
        """``certificate C-1, issued by Lab X, calibrated 2026-03-01, next due 2027-03-01: within
        its period at the run (2026-12-22)`` — or why it cannot be relied on (``not recorded …``
        when nothing is)."""
        f = self.fields
        if not f:
            return "not recorded (no certificate in the session's record nor its plan)"
        said = (f"certificate {f.get('certificate', 'number not recorded')}, issued by "
                f"{f.get('calibrated_by', 'a laboratory not recorded')}, calibrated "
                f"{f.get('calibrated', 'date not recorded')}, next due "
                f"{f.get('calibration_due', 'not recorded')}")
        if self.status == "valid":
            return said + f": within its period at the run ({self.run_date})"
        return said + f": {self.gap}"

    def as_dict(self) -> dict:
        """summary.json's ``tracker_calibration``."""
        return {**self.fields, "source": self.source, "run_date": self.run_date,
                "status": self.status, "gap": self.gap, "text": self.text()}


def calibration(metadata: Mapping[str, object], plan_text: str) -> Calibration:
    """The tracker's calibration of a session: the ``tracker_<key>`` metadata of
    :data:`CALIBRATION_FIELDS` (the run's start record, an imported table's lines), else the
    plan's ``[tracker]`` table; held against the run's start date (module docstring)."""
    def text(value) -> str:
        return str(value).strip() if value is not None else ""

    fields = {k: text(metadata.get(f"tracker_{k}")) for k, _ in CALIBRATION_FIELDS}
    fields = {k: v for k, v in fields.items() if v}
    source = RECORDED.format("tracker_certificate") if fields else ""
    if not fields:
        plan = plan_tracker(plan_text)
        fields = {k: text(plan.get(k)) for k, _ in CALIBRATION_FIELDS if text(plan.get(k))}
        source = "the plan's [tracker] table" if fields else ""
    run = _day(text(metadata.get("started")))
    run_date = run.isoformat() if run else None
    missing = [words for k, words in CALIBRATION_FIELDS if k not in fields]
    if not fields:
        return Calibration({}, "", run_date, "not recorded", NOT_RECORDED_GAP, "")
    if missing:
        gap = "tracker calibration incomplete (not recorded: " + ", ".join(missing) + ")"
        return Calibration(fields, source, run_date, "incomplete", gap, "")
    done, due = _date(fields["calibrated"]), _date(fields["calibration_due"])
    for key, day in (("calibrated", done), ("calibration_due", due)):
        if day is None:  # `volmap map` refuses it (app/cli/map_budget.py)
            gap = f"tracker_{key}: {fields[key]!r} is not a date YYYY-MM-DD"
            return Calibration(fields, source, run_date, "malformed", gap, "")
    if run is None:
        gap = ("tracker calibration's validity at the measurement unknown (the session "
               "records no start date)")
        return Calibration(fields, source, None, "run date unknown", gap, "")
    if run < done:
        gap = f"tracker calibrated {done.isoformat()}, after the run ({run_date})"
        return Calibration(fields, source, run_date, "after the run", gap, "")
    if run > due:
        gap = f"tracker calibration expired (due {due.isoformat()}, run {run_date})"
        warning = (f"tracker calibration expired: certificate {fields['certificate']} was due "
                   f"for recalibration on {due.isoformat()}, the run started {run_date}; no "
                   "length check is proven")
        return Calibration(fields, source, run_date, "expired", gap, warning)
    return Calibration(fields, source, run_date, "valid", "", "")


__all__ = ["CALIBRATION_FIELDS", "NOT_RECORDED_GAP", "Calibration", "calibration"]
