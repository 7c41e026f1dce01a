"""Command-line checks shared by the commands: the number types, range checks, --reject.

Every numeric option of ``volmap`` is read by :data:`DECIMAL` (a float) or :func:`integer` (an
int), which follow the number rule of the CSV cells (app/cells.py): an ASCII decimal, nothing
Python's ``float()`` / ``int()`` accept beyond it (``1_0``, full-width or Arabic-Indic digits,
U+2009 around the number). A refusal says why, as the readers do.
"""

from __future__ import annotations

import math

import click

from app.cells import decimal, not_a_number, whole
from app.errors import InputError
from app.sigma_limits import SIGMA_LIMITS


def number_text(text: str, *, integral: bool = False) -> float | int | None:
    """``text`` as a number if it is an ASCII decimal (``integral``: ASCII digits), else None."""
    return whole(text) if integral else decimal(text)


def _why_not(text: str, integral: bool) -> str:
    why = not_a_number(text)
    if integral and why.startswith("not a decimal number") and decimal(text) is not None:
        return f"not a whole number: '{text.strip()}'"
    return why.replace("not a decimal number", "not a whole number") if integral else why


class Decimal(click.types.FloatParamType):
    """A float option written as an ASCII decimal (app/cells.py's rule)."""

    name = "float"

    def convert(self, value, param, ctx):
        if isinstance(value, float | int) and not isinstance(value, bool):
            return float(value)  # a default
        number = number_text(str(value))
        if number is None:
            self.fail(_why_not(str(value), False), param, ctx)
        return number


class Integer(click.IntRange):
    """An int option (optionally in ``[min, max]``) written as ASCII digits."""

    name = "integer"

    def convert(self, value, param, ctx):
        if isinstance(value, str) and number_text(value, integral=True) is None:
            self.fail(_why_not(value, True), param, ctx)
        return super().convert(value, param, ctx)

    def _describe_range(self) -> str:
        """The range for --help, none when unbounded (click would print "x<=None")."""
        if self.min is None and self.max is None:
            return ""
        return super()._describe_range()


DECIMAL = Decimal()
"""The type of every float option (``type=DECIMAL``)."""


def integer(min: int | None = None, max: int | None = None) -> Integer:
    """The type of an int option, ``min`` <= value <= ``max`` where given."""
    return Integer(min=min, max=max)


def in_range(lo: float, hi: float | None = None, *, open_lo: bool = False):
    """A click callback refusing a number that is not finite, below ``lo`` (or at it, with
    ``open_lo``) or at/above ``hi``, in one line naming the bound."""
    def check(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
        if value is None:
            return value
        if not math.isfinite(value):
            raise click.BadParameter(f"must be a finite number (got {value:g})")
        if (value <= lo if open_lo else value < lo) or (hi is not None and value >= hi):
            bound = f"> {lo:g}" if open_lo else f">= {lo:g}"
            bound += f" and < {hi:g}" if hi is not None else ""
            raise click.BadParameter(f"must be {bound} (got {value:g})")
        return value

    return check


def sigma_in_range(kind: str, *, zero: bool = True):
    """A click callback: 0 (with ``zero``) or SIGMA_LIMITS[kind]'s [lo, hi), finite, else one
    line naming the range."""
    lo, hi, unit = SIGMA_LIMITS[kind]

    def check(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
        if value is None or (zero and value == 0):
            return value
        if not (math.isfinite(value) and lo <= value < hi):
            u = f" {unit}" if unit else ""
            range_text = f"{'0 or ' if zero else ''}>= {lo:g} and < {hi:g}{u}"
            raise click.BadParameter(f"must be {range_text} (got {value:g})")
        return value

    return check


def refuse_untestable(result, reject: bool, where: str, command: str = "map") -> None:
    """--reject needs redundancy: with none, every w is undefined and no reading can be tested
    (one line, exit 2, nothing written). ``command``: what to run instead, without --reject."""
    if reject and result.test.dof <= 0:
        raise InputError(f"--reject cannot test any reading: {result.network.n_observations} "
                         f"observations and no redundancy ({result.test.dof}); "
                         f"measure more, or {command} without --reject", path=where)


STORED = {"map": ("an error map", "map"), "solve": ("adjustment results", "solve")}
"""Per ``/results`` group: what it holds, and the command that writes it."""


def refuse_stored(path, stored, group: str, force: bool, detail: str = "") -> str | None:
    """Refuse replacing the ``/results/<group>`` a session holds without ``--force``
    (docs/session-format.md: nothing written is replaced without --force); with it, what is
    replaced (None when the session holds no such group). ``detail``: what the stored group
    is (e.g. its degree and basis); its time of writing is added."""
    if stored is None or group not in stored.results:
        return None
    written = stored.results[group].attrs.get("written")
    what = ", ".join(str(v) for v in (detail, written) if v)
    if force:
        return what or f"the earlier {group}"
    noun, command = STORED[group]
    raise InputError(f"already holds {noun} (/results/{group}{': ' + what if what else ''}); "
                     f"--force replaces it, or {command} a copy of the session to keep both",
                     str(path))


def refuse_other_machine(recorded: str, what: str, machine, machine_path, where: str) -> None:
    """Refuse a ``--machine`` file naming another machine than the data record (``what``: how
    they record it, e.g. its '# machine:' line): which machine was measured is recorded once,
    and compare / history hold the maps to it (whitespace runs compare as one space)."""
    named = " ".join(str(recorded or "").split())
    if machine is not None and named and named != " ".join(machine.name.split()):
        raise InputError(f"{what} names {named!r}, another machine than --machine "
                         f"{machine_path} ({machine.name!r}): give the machine file of the "
                         "measured machine", where)
