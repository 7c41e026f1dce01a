"""The controller settings each export writer takes: the allow-lists of ``volmap export --set
KEY=VALUE`` (app/cli/export_options.py) and of the machine file's ``[compensation.<format>]``
tables (procedures/machine.py).

Each format has an allow-list of writer keywords with a parser of the text form (per-axis values
written ``X=AX1,Y=AX2,Z=AX3``); anything else is refused with a one-line error naming the key.
In the machine file the values are TOML values: :func:`toml_setting` checks the TOML type each
parser stands for (an integer, a number, true/false, one of the choices, a table of axes) and
returns what the text parser would.
"""

from __future__ import annotations

import re
from collections.abc import Callable


def _limits(parse: Callable[[str], object], lo: float, hi: float, unit: str, why: str = ""
            ) -> Callable[[str], object]:
    """``parse`` with the range [lo, hi] (``unit`` for the message, ``why`` the reason of the
    range) attached; :func:`check_range` applies it to a parsed or a TOML value."""
    def ranged(text: str) -> object:
        return check_range(ranged, parse(text))
    ranged.kind = parse.kind  # type: ignore[attr-defined]
    ranged.limits = (lo, hi, unit, why)  # type: ignore[attr-defined]
    return ranged


def check_range(parse: Callable[[str], object], value):
    """``value`` if it lies in the range of ``parse`` (:func:`_limits`), else ValueError in
    words: ``must be 1 … 100 (…), not 1e+300``."""
    limits = getattr(parse, "limits", None)
    if limits is None:
        return value
    lo, hi, unit, why = limits
    if not lo <= value <= hi:
        u = f" {unit}" if unit else ""
        raise ValueError(f"must be {lo:g} … {hi:g}{u}{f' ({why})' if why else ''}, not "
                         f"{value:g}")
    return value


def _int_text(text: str) -> int:
    """ASCII digits with an optional sign (the number rule of app/cells.py: no ``1_0``)."""
    from app.cells import whole

    value = whole(text)
    if value is None:
        raise ValueError("expected an integer (ASCII digits)")
    return value


_int_text.kind = "integer"  # type: ignore[attr-defined]


def _int(lo: int, hi: int, why: str = "") -> Callable[[str], object]:
    """An integer setting in [lo, hi]."""
    return _limits(_int_text, lo, hi, "", why)


def _float_text(text: str) -> float:
    """An ASCII decimal (app/cells.py's rule: no ``1_0``, no non-ASCII digits), finite."""
    from app.cells import decimal, not_a_number

    value = decimal(text)
    if value is None:
        why = not_a_number(text)
        raise ValueError(f"expected a finite number, not {text.strip()!r}"
                         if why.startswith("not a finite") else f"expected a number: {why}")
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError("expected a finite number")
    return value


_float_text.kind = "number"  # type: ignore[attr-defined]


def _float(lo: float, hi: float, unit: str, why: str = "") -> Callable[[str], object]:
    """A number setting in [lo, hi] ``unit``."""
    return _limits(_float_text, lo, hi, unit, why)


def _bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise ValueError("expected true or false")


_bool.kind = "boolean"  # type: ignore[attr-defined]


_AXIS_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,31}")


def _axis_name(text: str) -> str:
    """A controller's axis name: ASCII letters, digits and underscore, not starting with a
    digit, at most 32 characters (what every writer's own rule is within; a name is written
    into part programs and INI files, so nothing else may reach them)."""
    if not _AXIS_NAME.fullmatch(text):
        raise ValueError(f"{text[:40]!r} is not an axis name (ASCII letters, digits and "
                         "underscore, not starting with a digit, at most 32 characters)")
    return text


_axis_name.kind = "axis_name"  # type: ignore[attr-defined]


def _choice(*options: str) -> Callable[[str], str]:
    def parse(text: str) -> str:
        if text not in options:
            raise ValueError(f"expected one of {', '.join(options)}")
        return text
    parse.kind = ("choice", options)  # type: ignore[attr-defined]
    return parse


def _per_axis(value: Callable[[str], object]) -> Callable[[str], dict]:
    def parse(text: str) -> dict:
        out = {}
        for part in text.split(","):
            axis, sep, v = part.partition("=")
            axis = axis.strip().upper()
            if not sep or axis not in ("X", "Y", "Z"):
                raise ValueError("expected X=…,Y=…,Z=… (any of the axes)")
            if axis in out:
                raise ValueError(f"axis {axis} given twice")
            try:
                out[axis] = value(v.strip())
            except ValueError as exc:
                raise ValueError(f"{axis}: {exc}") from None
        return out
    parse.kind = ("per_axis", value)  # type: ignore[attr-defined]
    return parse


def _axis_or_all(value: Callable[[str], object]) -> Callable[[str], object]:
    per_axis = _per_axis(value)

    def parse(text: str) -> object:
        return per_axis(text) if "=" in text else value(text)
    parse.kind = ("axis_or_all", value)  # type: ignore[attr-defined]
    return parse


#: The ranges: a sanity limit of volmap's (a plausibility guard against unit mix-ups), a
#: controller's documented range, or a plausibility range of a point count; the controller's
#: own limit inside it is the writer's check (docs/export-tables.md, "Ranges").
_GUARD = "volmap's plausibility limit"
_COUNT = "a plausible point count"
#: Lengths: within ±1 km, the rule of every length volmap reads (app/cells.py).
_KM = 1e6
SETTINGS: dict[str, dict[str, Callable[[str], object]]] = {
    "sinumerik": {
        "cec_holds": _choice("error", "correction"),
        "axis_names": _per_axis(_axis_name),
        "max_points": _int(2, 100_000, _COUNT), "cec_max_points": _int(2, 100_000, _COUNT),
        "encoder": _int(0, 1, "measuring system 1 or 2"),
        "first_cec_table": _int(0, 999, "a plausible table index"),
        "squareness": _choice("merge", "separate", "none"),
        "per_axis": _bool,
        "cec_max_sum": _float(0.001, 10.0, "mm", _GUARD),
        "max_abs_value": _float(0.001, 10.0, "mm", _GUARD),
        # MD34100 $MA_REFP_SET_POS: every table zero there (the travel is the writer's check)
        "reference_point": _axis_or_all(_float(-_KM, _KM, "mm", "within 1 km")),
    },
    "heidenhain": {
        "generation": _choice("tnc640", "tnc4xx"),
        "axis_names": _per_axis(_axis_name),
        "max_points": _int(2, 100_000, _COUNT), "max_total_points": _int(2, 1_000_000, _COUNT),
        "squareness": _choice("merge", "none"),
        "max_abs_value": _float(0.001, 10.0, "mm", _GUARD),
    },
    "fanuc": {
        "series": _choice("0i", "30i"),
        "detection_unit": _float(1e-6, 0.01, "mm", "IS-A 0.01 … IS-E 0.000001"),
        "interval": _axis_or_all(_float(0.001, 10_000.0, "mm", "a plausible interval")),
        "reference_position": _axis_or_all(_float(-_KM, _KM, "mm", "within 1 km")),
        "reference_point": _per_axis(_int(0, 65_535, "a plausible point number")),
        "magnification": _axis_or_all(_int(1, 100, "parameter 3623, assumed")),
        "axis_numbers": _per_axis(_int(1, 32, "a plausible controlled axis number")),
        "max_increment": _int(1, 32_767, "a 16-bit value"),
        "max_point": _int(1, 65_535, "a plausible point number"),
        "rapid_mm_min": _axis_or_all(_float(1.0, 1e6, "mm/min", "up to 1 km/min")),
    },
    "linuxcnc": {
        "max_trim": _float(0.001, 10.0, "mm", _GUARD),
        "home": _axis_or_all(_float(-_KM, _KM, "mm", "within 1 km")),
        "home_trim_limit": _float(0.0, 1.0, "mm", "0: warn of any trim at home"),
        # [JOINT_n] BACKLASH, which LinuxCNC ignores with a COMP_FILE: the tables carry it
        "backlash": _axis_or_all(_float(0.0, 1.0, "mm", _GUARD)),
    },
    "grid": {"spacing": _axis_or_all(_float(0.1, 10_000.0, "mm", "a plausible spacing"))},
}
#: The writer options that are flags of ``volmap export`` (``--kinematics``, ``--scale``); the
#: machine file gives them in the format's table beside the settings.
FLAG_SETTINGS: dict[str, dict[str, Callable[[str], object]]] = {
    "linuxcnc": {"kinematics": _choice("trivkins", "volmapkins", "matrixkins"),
                 "scale": _choice("table", "matrix")},
}
#: Every format ``volmap export`` writes compensation for.
FORMATS = ("linuxcnc", "sinumerik", "heidenhain", "isg", "grid", "fanuc")


def machine_keys(fmt: str) -> dict[str, Callable[[str], object]]:
    """The keys a ``[compensation.<fmt>]`` table takes: the settings and the flag options."""
    return {**SETTINGS.get(fmt, {}), **FLAG_SETTINGS.get(fmt, {})}


def toml_setting(parse: Callable[[str], object], value: object) -> object:
    """The setting ``parse`` stands for, from a TOML value (what ``--set`` would give).

    Raises
    ------
    ValueError
        The value is not of the setting's type (message: ``must be …, not …``).
    """
    from procedures.machine import _show  # how the machine-file reader shows a TOML value

    kind = getattr(parse, "kind", None)
    if kind == "axis_name":
        if not isinstance(value, str):
            raise ValueError(f"must be an axis name (text), not {_show(value)}")
        return parse(value)
    if kind == "integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"must be an integer, not {_show(value)}")
        return check_range(parse, value)
    if kind == "number":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"must be a number, not {_show(value)}")
        if value != value or value in (float("inf"), float("-inf")):
            raise ValueError(f"must be a finite number, not {value}")
        return check_range(parse, float(value))
    if kind == "boolean":
        if not isinstance(value, bool):
            raise ValueError(f"must be true or false, not {_show(value)}")
        return value
    if isinstance(kind, tuple) and kind[0] == "choice":
        if not isinstance(value, str) or value not in kind[1]:
            raise ValueError(f"must be one of {', '.join(repr(c) for c in kind[1])}, not "
                             f"{_show(value)}")
        return value
    if isinstance(kind, tuple) and kind[0] in ("per_axis", "axis_or_all"):
        if not isinstance(value, dict):
            if kind[0] == "axis_or_all":
                return toml_setting(kind[1], value)
            raise ValueError(f"must be a table of axes, e.g. {{X = …, Y = …, Z = …}}, not "
                             f"{_show(value)}")
        out = {}
        for axis, v in value.items():
            if axis.upper() not in ("X", "Y", "Z"):
                raise ValueError(f"{axis!r} is not an axis (X, Y or Z)")
            if axis.upper() in out:
                raise ValueError(f"axis {axis.upper()} given twice")
            try:
                out[axis.upper()] = toml_setting(kind[1], v)
            except ValueError as exc:
                raise ValueError(f"{axis}: {exc}") from None
        return out
    raise TypeError(f"setting parser {parse!r} has no TOML kind")  # a programming error
