"""The identification a calibration report states that volmap cannot know (ISO/IEC 17025:2017
7.8.2.1): who made it, for whom, under which number, authorised by whom.

A laboratory gives them in the plan's ``[report]`` table (checked by ``volmap plan check`` and
``volmap run``, kept with the plan's text in the session) or on ``volmap report --set
KEY=VALUE`` (which overrides the plan's). The report states each one given as it is — escaped
where it enters markup (reports/html.py) — and every one not given as "not stated"; it never
makes one up (docs/reports.md, "The report's identification").

Each value is one line of plain text: no control character or line break
(:mod:`app.textcheck`), not empty, at most :attr:`Field.limit` characters; ``issue_date`` is a
date, ``YYYY-MM-DD``.
"""

from __future__ import annotations

import datetime
import re
from collections.abc import Mapping
from dataclasses import dataclass

from app.textcheck import a_described, control_character, printable


@dataclass(frozen=True)
class Field:
    """One field of the identification.

    Attributes
    ----------
    label : str
        Its row label in the report.
    limit : int
        Longest value, characters.
    meaning : str
        What it holds (``volmap report --help``, the one-line errors).
    """

    label: str
    limit: int
    meaning: str


FIELDS: dict[str, Field] = {
    "report_id": Field("Report identification", 64,
                       "the laboratory's unique number of this report (on every printed page)"),
    "issue_date": Field("Date of issue", 10, "the date the report is issued, YYYY-MM-DD"),
    "laboratory": Field("Laboratory", 200, "the laboratory's name"),
    "laboratory_address": Field("Laboratory address", 300, "the laboratory's address"),
    "place": Field("Place of calibration", 300,
                   "where the calibration was done (the laboratory or the customer's site)"),
    "customer": Field("Customer", 200, "the customer's name"),
    "customer_address": Field("Customer address", 300, "the customer's address or contact"),
    "method": Field("Procedure", 200,
                    "the laboratory's procedure the calibration follows (name, revision)"),
    "approved_by": Field("Authorised by", 200,
                         "name and function of the person authorising the report"),
}
"""The fields, in the order the report shows them."""

NOT_STATED = "not stated"
"""What the report shows for a field that was not given."""

_ISO_DATE = re.compile(r"[0-9]{4}-[0-9]{2}-[0-9]{2}")


def check_value(key: str, value: object) -> str:
    """``value`` of field ``key`` as the report states it, or ValueError saying why not.

    Parameters
    ----------
    key : str
        A key of :data:`FIELDS`.
    value : object
        The given value: a string (``issue_date``: also a ``datetime.date``, as TOML reads
        one).

    Returns
    -------
    str
        The value (``issue_date`` as ``YYYY-MM-DD``).

    Raises
    ------
    ValueError
        An unknown key, not a string, empty, too long, a control character or line break; an
        ``issue_date`` that is not a date.
    """
    if key not in FIELDS:
        raise ValueError(f"unknown field (known: {', '.join(FIELDS)})")
    if key == "issue_date":
        return _date(value)
    if not isinstance(value, str):
        raise ValueError(f"must be text, not {type(value).__name__}")
    char = control_character(value)
    if char is not None:
        raise ValueError(f"contains {a_described(char)}; control characters and line breaks "
                         "are not allowed in text")
    if not value.strip():
        raise ValueError("must not be empty")
    limit = FIELDS[key].limit
    if len(value) > limit:
        raise ValueError(f"{len(value)} characters: at most {limit} ({FIELDS[key].meaning})")
    return value


def _date(value: object) -> str:
    if isinstance(value, datetime.datetime) or not isinstance(value, datetime.date | str):
        raise ValueError("must be a date, YYYY-MM-DD (e.g. 2026-12-22)")
    if isinstance(value, str):
        if not _ISO_DATE.fullmatch(value):
            raise ValueError(f"{printable(value, 40)!r} is not a date YYYY-MM-DD")
        try:
            value = datetime.date.fromisoformat(value)
        except ValueError:
            raise ValueError(f"{value!r} is not a date YYYY-MM-DD") from None
    return value.isoformat()


def check_fields(given: Mapping[str, object]) -> dict[str, str]:
    """Every field of ``given`` checked (:func:`check_value`); ValueError names the key."""
    out = {}
    for key, value in given.items():
        try:
            out[key] = check_value(key, value)
        except ValueError as exc:
            raise ValueError(f"{key}: {exc}") from None
    return out


def parse_set(items: tuple[str, ...] | list[str]) -> dict[str, str]:
    """``volmap report --set KEY=VALUE`` options as fields; ValueError naming the option.

    A key given twice is refused (which one was meant?)."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"--set {printable(item, 40)!r}: not KEY=VALUE (keys: "
                             f"{', '.join(FIELDS)})")
        if key in out:
            raise ValueError(f"--set {key}: given twice")
        try:
            out[key] = check_value(key, value)
        except ValueError as exc:
            raise ValueError(f"--set {printable(key, 40)}: {exc}") from None
    return out
