"""The machine file (TOML): name, travel, kinematic chain, controller, tolerances.

The format is described in ``docs/plan-format.md``; ``examples/machine-cmm.toml`` is an
annotated example. Every refusal is an :class:`~app.errors.InputError` naming the file, the
TOML key and, where it can be found, the line. Unknown keys are refused: a typo must not pass
silently.

Lengths are millimetres, speeds mm/s, times seconds, as everywhere in volmap.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.cells import MAX_LENGTH_MM as LENGTH_LIMIT_MM
from app.errors import InputError
from app.paths import check_input
from app.textcheck import a_described, control_character, describe

if TYPE_CHECKING:
    from drivers.modbus_machine import TemperatureSensor

AXES = ("X", "Y", "Z")
MACHINE_KINDS = ("cmm", "machine-tool")
CONTROLLER_KINDS = ("modbus", "manual", "linuxcnc")
WORD_ORDERS = ("big", "little")
MAX_AXIS_NODES = 10001
"""Compensation nodes per axis at most (travel / pitch + 1): controller tables are far smaller,
and a pitch of 1e-9 mm must not allocate for ever."""
MAX_GRID_NODES = 2_000_000
"""Nodes of the volumetric grid at most (the product over the axes; 48 MB of errors)."""
REQUIRED: Any = object()
"""Sentinel default: the key must be given."""

# Optional ModbusMachine tuning parameters the controller table may set (name: integer?).
_MODBUS_TUNING = {"heartbeat_timeout": False, "reconnect_attempts": True, "backoff": False,
                  "poll_interval": False, "position_tolerance": False, "move_timeout": False}


# ---------------------------------------------------------------- TOML reading helpers


class TomlDoc:
    """A parsed TOML file that can locate a dotted key on a line for messages.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file is, for messages ("machine file", "plan").

    Raises
    ------
    InputError
        The file cannot be read or is not valid TOML (with its line; the column is in the text).
    """

    def __init__(self, path: str | Path, what: str) -> None:
        self.path = str(path)
        if Path(path).exists() and not Path(path).is_dir():
            check_input(path)  # a FIFO or device would block the read for ever
        try:
            self.text = Path(path).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise InputError(f"{what} does not exist", self.path) from None
        except IsADirectoryError:
            raise InputError(f"{what} is a directory, not a file", self.path) from None
        except UnicodeDecodeError as exc:
            raw = Path(path).read_bytes()
            kind = (": an HDF5 file (a volmap session?), not a TOML file"
                    if raw.startswith(b"\x89HDF") else "")
            raise InputError(f"not UTF-8 text (byte 0x{raw[exc.start]:02x}){kind}", self.path,
                             raw.count(b"\n", 0, exc.start) + 1) from None
        except OSError as exc:
            raise InputError(f"cannot read {what}: {exc.strerror or exc}", self.path) from None
        try:
            self.data = tomllib.loads(self.text)
        except tomllib.TOMLDecodeError as exc:
            text = str(exc)
            found = re.search(r"\(at line (\d+), column (\d+)\)", text)
            if found is None:
                raise InputError(f"not valid TOML: {text}", self.path) from None
            reason = text[: found.start()].strip()
            raise InputError(f"not valid TOML: {reason} (at column {found.group(2)})",
                             self.path, int(found.group(1))) from None
        self._lines = _key_lines(self.text)
        self._check_texts(self.data, "")

    def _check_texts(self, value: Any, key: str) -> None:
        """Refuse a control character or line break in any key or text of the file (a text
        ends up in controller files, where a line break starts a new statement)."""
        if isinstance(value, str):
            char = control_character(value)
            if char is not None:
                raise self.error(key, f"contains {a_described(char)}: control characters and "
                                 "line breaks are not allowed in text")
        elif isinstance(value, dict):
            for name, item in value.items():
                sub = f"{key}.{name}" if key else name
                if control_character(name) is not None:
                    raise self.error(key, f"key {name!r} contains a "
                                     f"{describe(control_character(name))}")
                self._check_texts(item, sub)
        elif isinstance(value, list):
            for i, item in enumerate(value):
                sub = f"{key}[{i + 1}]" if all(isinstance(v, dict) for v in value) else key
                self._check_texts(item, sub)

    def line_of(self, key: str) -> int | None:
        """1-based line where ``key`` (dotted; array entries ``name[i]``, 1-based) or its
        nearest enclosing key is defined, or None."""
        parts = key.split(".")
        while parts:
            line = self._lines.get(".".join(parts))
            if line is not None:
                return line
            parts.pop()
        return None

    def error(self, key: str, message: str) -> InputError:
        """An InputError for ``key``: ``file, line N: key: message``."""
        return InputError(f"{key}: {message}" if key else message, self.path, self.line_of(key))

    def root(self) -> Section:
        return Section(self, self.data, "")


_KEY = r"(?:[A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*')"
_HEADER = re.compile(rf"^\s*(\[\[?)\s*({_KEY}(?:\s*\.\s*{_KEY})*)\s*\]\]?\s*(#.*)?$")
_ASSIGN = re.compile(rf"^\s*({_KEY}(?:\s*\.\s*{_KEY})*)\s*=")
_STRINGS = re.compile(r"\"(?:[^\"\\]|\\.)*\"|'[^']*'")


def _split_key(key: str) -> list[str]:
    return [p.strip().strip("\"'") for p in re.findall(rf"{_KEY}", key)]


def _depth(line: str) -> int:
    """Brackets and braces opened minus closed on a line (strings and comments ignored)."""
    code = _STRINGS.sub("", line).split("#", 1)[0]
    return code.count("[") + code.count("{") - code.count("]") - code.count("}")


def _key_lines(text: str) -> dict[str, int]:
    """Best effort: the first line of every table header and ``key =`` assignment."""
    lines: dict[str, int] = {}
    table: list[str] = []
    arrays: dict[str, int] = {}
    in_string = False
    depth = 0  # inside a value that spans lines (arrays, inline tables)
    for number, raw in enumerate(text.splitlines(), start=1):
        if raw.count('"""') % 2 or raw.count("'''") % 2:
            in_string = not in_string
            if not in_string:
                continue
        if in_string:
            continue
        if depth > 0:
            depth = max(0, depth + _depth(raw))
            continue
        header = _HEADER.match(raw)
        if header:
            names = _split_key(header.group(2))
            if header.group(1) == "[[":
                plain = ".".join(names)
                arrays[plain] = arrays.get(plain, 0) + 1
                names[-1] = f"{names[-1]}[{arrays[plain]}]"
            table = _resolve(names, arrays)
            lines.setdefault(".".join([*table[:-1], table[-1].split("[")[0]]), number)
            lines.setdefault(".".join(table), number)
            continue
        assign = _ASSIGN.match(raw)
        if assign:
            lines.setdefault(".".join([*table, *_split_key(assign.group(1))]), number)
            depth = max(0, _depth(raw[assign.end():]))
    return lines


def _resolve(names: list[str], arrays: dict[str, int]) -> list[str]:
    """Header names with parents that are arrays of tables indexed by their current entry."""
    out: list[str] = []
    for name in names:
        plain = ".".join([*(n.split("[")[0] for n in out), name.split("[")[0]])
        if "[" not in name and plain in arrays:
            name = f"{name}[{arrays[plain]}]"
        out.append(name)
    return out


class Section:
    """One TOML table being read; records the keys used so that :meth:`finish` can refuse the
    others.

    Parameters
    ----------
    doc : TomlDoc
    data : dict
        The table.
    prefix : str
        Its dotted key ("" for the root).
    """

    def __init__(self, doc: TomlDoc, data: Mapping[str, Any], prefix: str) -> None:
        self.doc, self.data, self.prefix = doc, data, prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str, message: str) -> InputError:
        return self.doc.error(self.key(name) if name else self.prefix, message)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = REQUIRED) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is REQUIRED:
                raise self.error(name, "missing (required)" + self._typo(name))
            return default
        return self.data[name]

    def _typo(self, name: str) -> str:
        """``; 'pich' is not a key here: a typo of 'pitch'?`` for a close unknown key."""
        import difflib

        close = difflib.get_close_matches(name, [k for k in self.data if k not in self.used],
                                          n=1, cutoff=0.6)
        return f"; {close[0]!r} is not a key here: a typo of {name!r}?" if close else ""

    def number(self, name: str, default: Any = REQUIRED, *, minimum: float | None = None,
               positive: bool = False, integer: bool = False,
               maximum: tuple[float, str] | None = None) -> Any:
        """A finite number (int or float; never a boolean), optionally bounded.

        ``maximum``: (largest value, what it is in words), e.g. ``(86400, "a day")``.
        """
        value = self.raw(name, default)
        if value is default and name not in self.data:
            return value
        return self.check_number(name, value, minimum=minimum, positive=positive,
                                 integer=integer, maximum=maximum)

    def check_number(self, name: str, value: Any, *, minimum: float | None = None,
                     positive: bool = False, integer: bool = False,
                     maximum: tuple[float, str] | None = None) -> Any:
        kind = "an integer" if integer else "a number"
        if isinstance(value, bool) or not isinstance(value, int | float) or (
                integer and not isinstance(value, int)):
            raise self.error(name, f"must be {kind}, not {_show(value)}")
        if not math.isfinite(value):
            raise self.error(name, f"must be a finite number, not {value}")
        if positive and value <= 0:
            raise self.error(name, f"must be positive, not {value:g}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"must be at least {minimum:g}, not {value:g}")
        if maximum is not None and value > maximum[0]:
            raise self.error(name, f"must be at most {maximum[0]:g} ({maximum[1]}), not "
                             f"{value:g}")
        return int(value) if integer else float(value)

    def string(self, name: str, default: Any = REQUIRED,
               choices: tuple[str, ...] | None = None) -> Any:
        value = self.raw(name, default)
        if value is default and name not in self.data:
            return value
        if not isinstance(value, str):
            raise self.error(name, f"must be a string, not {_show(value)}")
        if choices is not None and value not in choices:
            allowed = ", ".join(repr(c) for c in choices)
            raise self.error(name, f"must be one of {allowed}, not {value!r}")
        if choices is None and not value.strip():
            raise self.error(name, "must not be empty")
        return value

    def numbers(self, name: str, size: int | None = None, default: Any = REQUIRED,
                value: Any = None, limit: float | None = LENGTH_LIMIT_MM) -> Any:
        """A list of numbers (exactly ``size`` of them when given), each of magnitude at most
        ``limit`` (default: a length within ±1 km; None: any finite number)."""
        if value is None:
            value = self.raw(name, default)
            if value is default and name not in self.data:
                return value
        if not isinstance(value, list):
            what = f"a list of {size} numbers" if size else "a list of numbers"
            raise self.error(name, f"must be {what}, not {_show(value)}")
        if size is not None and len(value) != size:
            raise self.error(name, f"must hold {size} numbers, not {len(value)}")
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise self.error(name, f"entry {i + 1} must be a finite number, not {_show(v)}")
            if limit is not None and abs(v) > limit:
                raise self.error(name, f"entry {i + 1} = {v:g} mm is beyond ±1 km: not a "
                                 "plausible length (a unit or exponent slip?)")
        return [float(v) for v in value]

    def table(self, name: str, required: bool = True) -> Section | None:
        value = self.raw(name, REQUIRED if required else None)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(name, f"must be a table, not {_show(value)}")
        return Section(self.doc, value, self.key(name))

    def tables(self, name: str) -> list[Section]:
        """An array of tables (``[[name]]``); entries named ``name[i]``, 1-based."""
        value = self.raw(name, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(name, f"must be an array of tables ([[{self.key(name)}]])")
        return [Section(self.doc, v, f"{self.key(name)}[{i + 1}]") for i, v in enumerate(value)]

    def finish(self, allowed: tuple[str, ...] | None = None) -> None:
        """Refuse every key that was not read (or is not in ``allowed``)."""
        known = set(allowed) if allowed is not None else self.used
        for name in self.data:
            if name not in known:
                hint = ", ".join(sorted(known)) or "none"
                raise self.error(name, f"unknown key (known here: {hint})")


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "a list"
    return str(value)


# ---------------------------------------------------------------- the machine


@dataclass(frozen=True)
class ControllerConfig:
    """How volmap talks to the machine.

    Attributes
    ----------
    kind : {"modbus", "manual", "linuxcnc"}
        Modbus TCP register map (docs/machine-modbus.md), the technician jogs the machine, or
        the LinuxCNC on this computer (drivers/linuxcnc_machine.py, docs/linuxcnc.md).
    host : str or None
        Modbus TCP server (modbus only).
    port : int or None
        Modbus TCP port (modbus only; default 502).
    device_id : int
        Modbus unit / device id.
    base : int
        Address of register 0 of the map.
    word_order : {"big", "little"}
        Word order of the float64 registers.
    feed : float
        Path speed of moves, mm/s (for manual machines: the estimate of a jog, used for the
        duration only).
    timeout : float
        Timeout of one Modbus request, s.
    tuning : dict
        Further :class:`~drivers.modbus_machine.ModbusMachine` keyword arguments
        (heartbeat_timeout, reconnect_attempts, backoff, poll_interval, position_tolerance,
        move_timeout).
    temperature : TemperatureSensor or None
        ``[controller.temperature]``: the register of the machine's scale temperature sensor
        (``volmap run`` records it; docs/machine-modbus.md "Temperature sensor").
    """

    kind: str = "manual"
    host: str | None = None
    port: int | None = None
    device_id: int = 1
    base: int = 0
    word_order: str = "big"
    feed: float = 50.0
    timeout: float = 1.0
    tuning: dict[str, float] = field(default_factory=dict)
    temperature: TemperatureSensor | None = None


@dataclass(frozen=True)
class CompensationConfig:
    """The ``[compensation]`` table: the options of ``volmap export`` for this machine.

    Attributes
    ----------
    tool_offset : (float, float, float) or None
        The tool offset the tables are for, mm.
    volume : dict of axis to (float, float), or None
        The working volume the 1-D tables are fitted over, mm (axes not given: the measured
        range).
    tables, extrapolation : str or None
        ``lsq``/``lines`` and ``hold``/``model``.
    temperature : str or None
        ``20``/``as-measured``: the thermal state the tables correct to (``--temperature``,
        app/export_thermal.py).
    formats : dict of format to dict
        Per format (``[compensation.sinumerik]`` …), the writer keywords as ``--set`` (and
        ``--kinematics``, ``--scale``) would give them.
    lines : dict of str to int or None
        The line of each option in the file (keys ``tool_offset``, ``sinumerik.cec_holds`` …).
    """

    tool_offset: tuple[float, float, float] | None = None
    volume: dict[str, tuple[float, float]] | None = None
    tables: str | None = None
    extrapolation: str | None = None
    formats: dict[str, dict[str, Any]] = field(default_factory=dict)
    lines: dict[str, int | None] = field(default_factory=dict)
    temperature: str | None = None


@dataclass(frozen=True)
class PerAxis:
    """A quantity given once for all axes or once per axis, with its standard uncertainty.

    Attributes
    ----------
    value, u : (float, float, float)
        X, Y, Z.
    inputs : (int, int, int)
        Which input quantity each axis' value is: (0, 0, 0) when one number was given for all
        axes (one measured value, fully correlated), (0, 1, 2) for a table ``{X = …, Y = …,
        Z = …}`` (independent values).
    """

    value: tuple[float, float, float]
    u: tuple[float, float, float]
    inputs: tuple[int, int, int]


@dataclass(frozen=True)
class MachineConfig:
    """A machine file, validated.

    Attributes
    ----------
    path : Path
        The file read.
    name, kind : str
        Machine name; ``"cmm"`` or ``"machine-tool"``.
    serial : str or None
    travel : dict of {"X", "Y", "Z"} to (float, float)
        Axis travel (min, max), mm, in the machine's commanded coordinates.
    pitch : dict of {"X", "Y", "Z"} to float
        Compensation table pitch per axis, mm.
    tool_chain, work_chain : tuple of str
        Axes from the base to the tool and from the base to the workpiece (each axis once).
    reference : dict of {"X", "Y", "Z"} to float
        Axis positions at which every error component is zero, mm (inside the travel).
    controller : ControllerConfig
    tolerances : dict
        The ``[tolerances]`` table as read (e.g. ``volumetric_max_um``), for later stages.
    compensation : CompensationConfig or None
        The ``[compensation]`` table: what ``volmap export`` makes the tables for.
    expansion : PerAxis or None
        ``[thermal]``: the linear expansion coefficient of the axes' scales and its standard
        uncertainty, 1e-6/K (ppm/K), for the correction of the map to 20 °C
        (app/errormap/thermal.py); None when not given.
    """

    path: Path
    name: str
    kind: str
    serial: str | None
    travel: dict[str, tuple[float, float]]
    pitch: dict[str, float]
    tool_chain: tuple[str, ...]
    work_chain: tuple[str, ...]
    reference: dict[str, float]
    controller: ControllerConfig
    tolerances: dict[str, Any] = field(default_factory=dict)
    compensation: CompensationConfig | None = None
    expansion: PerAxis | None = None

    def outside_travel(self, xyz: tuple[float, float, float] | list[float]) -> str | None:
        """The first axis on which the commanded ``xyz`` (mm) is outside the travel, or None."""
        for axis, value in zip(AXES, xyz, strict=True):
            lo, hi = self.travel[axis]
            if not lo <= value <= hi:
                return axis
        return None

    def driver_travel(self) -> dict[str, tuple[float, float]]:
        """The travel keyed by lower-case axis, as the drivers and simulators take it, mm."""
        return {a.lower(): lim for a, lim in self.travel.items()}

    def modbus_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :class:`drivers.modbus_machine.ModbusMachine`.

        Raises
        ------
        InputError
            The controller is not ``modbus``.
        """
        c = self.controller
        if c.kind != "modbus":
            raise InputError(f"controller.kind: is {c.kind!r}, not 'modbus'", str(self.path))
        return {"host": c.host, "port": c.port, "travel": self.driver_travel(),
                "device_id": c.device_id, "base": c.base, "word_order": c.word_order,
                "timeout": c.timeout, "feed": c.feed, **c.tuning,
                **({"temperature": c.temperature} if c.temperature is not None else {})}


def load_machine(path: str | Path) -> MachineConfig:
    """Read and validate a machine file.

    Parameters
    ----------
    path : str or Path
        The TOML file (format: docs/plan-format.md).

    Returns
    -------
    MachineConfig

    Raises
    ------
    InputError
        Anything wrong, naming the file, the TOML key and (where found) the line.
    """
    doc = TomlDoc(path, "machine file")
    root = doc.root()
    info = root.table("machine")
    name = info.string("name")
    kind = info.string("kind", choices=MACHINE_KINDS)
    serial = info.string("serial", None)
    info.finish()

    travel, pitch = _read_axes(root)
    tool, work, reference = _read_kinematics(root, travel)
    controller = _read_controller(root)
    tolerances = _read_tolerances(root)
    compensation = _read_compensation(root, travel)
    expansion = _read_thermal(root)
    root.finish()
    return MachineConfig(Path(path), name, kind, serial, travel, pitch, tool, work, reference,
                         controller, tolerances, compensation, expansion)


EXPANSION_PPM_PER_K = (-20.0, 100.0)
"""Plausible linear expansion coefficients, ppm/K (Zerodur and Invar near 0, glass scales 8,
steel 11.5, aluminium 23): beyond them a unit slip (1/K for ppm/K) is likely."""


def read_per_axis(section: Section, name: str, u_name: str, limits: tuple[float, float],
                  u_limit: tuple[float, str], unit: str) -> PerAxis | None:
    """``name`` as one number or a table ``{X = …, Y = …, Z = …}`` and its standard
    uncertainty ``u_name`` (required with it: a value without its u cannot be in a budget),
    one number or, when the value is a table, a table too; None when ``name`` is absent."""
    raw = section.raw(name, None)
    if raw is None:
        if section.has(u_name):
            raise section.error(u_name, f"given without {section.key(name)}")
        return None

    def numbers(key: str, value: Any, lo: float | None, hi: tuple[float, str] | None
                ) -> tuple[list[float], bool]:
        if isinstance(value, dict):
            t = section.table(key)
            names = _axis_names(t, "axes")
            missing = [a for a in AXES if a not in names]
            if missing:
                raise t.error(missing[0], "missing (a table gives every axis X, Y, Z)")
            return [t.check_number(names[a], t.data[names[a]], minimum=lo, maximum=hi)
                    for a in AXES], True
        v = section.check_number(key, value, minimum=lo, maximum=hi)
        return [v, v, v], False

    lo, hi = limits
    value, per_axis = numbers(name, raw, lo, (hi, f"not a plausible {unit}"))
    u_raw = section.raw(u_name, None)
    if u_raw is None:
        raise section.error(u_name, f"missing: {section.key(name)} needs its standard "
                            "uncertainty (1σ)")
    u, u_per_axis = numbers(u_name, u_raw, 0.0, u_limit)
    if u_per_axis and not per_axis:
        raise section.error(u_name, f"is per axis but {section.key(name)} is one number for "
                            "all axes: give both per axis or both as one number")
    inputs = (0, 1, 2) if per_axis else (0, 0, 0)
    return PerAxis((value[0], value[1], value[2]), (u[0], u[1], u[2]), inputs)


def read_per_axis_table(root: Section, table: str, name: str, u_name: str,
                        limits: tuple[float, float], u_limit: tuple[float, str],
                        unit: str) -> PerAxis | None:
    """The optional table ``[table]`` holding exactly ``name`` (required in it) and its u
    (:func:`read_per_axis`); None without the table."""
    t = root.table(table, required=False)
    if t is None:
        return None
    out = read_per_axis(t, name, u_name, limits, u_limit, unit)
    if out is None:
        raise t.error(name, f"missing (required in [{table}])")
    t.finish()
    return out


def _read_thermal(root: Section) -> PerAxis | None:
    """``[thermal]``: the scales' expansion coefficient (ppm/K) and its u."""
    return read_per_axis_table(root, "thermal", "expansion_ppm_per_k",
                               "expansion_u_ppm_per_k", EXPANSION_PPM_PER_K,
                               (50.0, "a u larger than any coefficient"),
                               "expansion coefficient in ppm/K")


def _axis_names(section: Section, what: str) -> dict[str, str]:
    """Upper-case axis name → key as written, refusing unknown and repeated axes."""
    names: dict[str, str] = {}
    for key in section.data:
        axis = key.upper()
        if axis not in AXES:
            raise section.error(key, f"unknown axis (the {what} are X, Y and Z)")
        if axis in names:
            raise section.error(key, f"axis {axis} given twice ('{names[axis]}' and '{key}')")
        names[axis] = key
    return names


def _read_axes(root: Section) -> tuple[dict[str, tuple[float, float]], dict[str, float]]:
    axes = root.table("axes")
    names = _axis_names(axes, "axes")
    travel: dict[str, tuple[float, float]] = {}
    pitch: dict[str, float] = {}
    for axis in AXES:
        if axis not in names:
            raise axes.error(axis, f"missing: [axes.{axis}] with min, max and pitch (mm)")
        t = axes.table(names[axis])
        lo, hi = t.number("min"), t.number("max")
        for key, value in (("min", lo), ("max", hi)):
            if abs(value) > LENGTH_LIMIT_MM:
                raise t.error(key, f"{value:g} mm is beyond ±1 km: not a plausible travel (a "
                              "unit or exponent slip?)")
        if lo >= hi:
            raise t.error("min", f"min {lo:g} mm must be less than max {hi:g} mm")
        p = t.number("pitch", positive=True)
        if p > hi - lo:
            raise t.error("pitch", f"pitch {p:g} mm is longer than the travel {hi - lo:g} mm")
        ratio = (hi - lo) / p  # inf for a pitch of 1e-320: floor() of it raised OverflowError
        if not ratio < MAX_AXIS_NODES - 0.5:  # floor(ratio + 0.5) + 1 > MAX_AXIS_NODES
            nodes = math.floor(ratio + 0.5) + 1 if math.isfinite(ratio) else "more than 1e308"
            raise t.error("pitch", f"pitch {p:g} mm gives {nodes} compensation nodes over the "
                          f"{hi - lo:g} mm travel; at most {MAX_AXIS_NODES} per axis (pitch "
                          f">= {(hi - lo) / (MAX_AXIS_NODES - 1):g} mm)")
        t.finish()
        travel[axis], pitch[axis] = (lo, hi), p
    total = math.prod(math.floor((hi - lo) / pitch[a] + 0.5) + 1
                      for a, (lo, hi) in travel.items())
    if total > MAX_GRID_NODES:
        raise axes.error("", f"the pitches give a volumetric grid of {total} nodes; at most "
                         f"{MAX_GRID_NODES} (use a coarser pitch)")
    return travel, pitch


def _read_chain(section: Section, name: str, default: Any) -> tuple[str, ...]:
    value = section.raw(name, default)
    if not isinstance(value, list) or not all(isinstance(a, str) for a in value):
        raise section.error(name, f"must be a list of axis names, e.g. ['Y', 'X'], not "
                            f"{_show(value)}")
    chain = tuple(a.upper() for a in value)
    for a in chain:
        if a not in AXES:
            raise section.error(name, f"axis {a!r} is not one of the machine's axes X, Y, Z")
    return chain


def _read_kinematics(root: Section, travel: dict[str, tuple[float, float]]
                     ) -> tuple[tuple[str, ...], tuple[str, ...], dict[str, float]]:
    kin = root.table("kinematics")
    tool = _read_chain(kin, "tool_chain", REQUIRED)
    work = _read_chain(kin, "work_chain", [])
    both = tool + work
    for axis in AXES:
        if both.count(axis) != 1:
            raise kin.error("tool_chain", f"tool_chain {list(tool)} + work_chain {list(work)} "
                            f"must hold each of X, Y, Z exactly once ({axis}: {both.count(axis)})")
    ref_table = kin.table("reference")
    names = _axis_names(ref_table, "reference axes")
    reference: dict[str, float] = {}
    for axis in AXES:
        if axis not in names:
            raise ref_table.error(axis, "missing: the reference needs X, Y and Z (mm)")
        value = ref_table.number(names[axis])
        lo, hi = travel[axis]
        if not lo <= value <= hi:
            raise ref_table.error(names[axis], f"{value:g} mm is outside the travel "
                                  f"[{lo:g}, {hi:g}] mm of axis {axis}")
        reference[axis] = value
    kin.finish()
    return tool, work, reference


def _read_controller(root: Section) -> ControllerConfig:
    c = root.table("controller", required=False)
    if c is None:
        return ControllerConfig()
    kind = c.string("kind", choices=CONTROLLER_KINDS)
    # 1 µm/s … 100 m/s: a feed of 1e-320 mm/s made the plan's time estimate inf (round()
    # of it an OverflowError traceback in `plan check`; session 10)
    feed = c.number("feed", 50.0, positive=True, minimum=1e-3,
                    maximum=(1e5, "100 m/s"))
    if kind in ("manual", "linuxcnc"):
        c.finish()
        return ControllerConfig(kind=kind, feed=feed)
    host = c.string("host")
    port = c.number("port", 502, integer=True, minimum=1)
    if port > 65535:
        raise c.error("port", f"must be at most 65535, not {port}")
    device_id = c.number("device_id", 1, integer=True, minimum=0)
    if device_id > 255:
        raise c.error("device_id", f"must be at most 255, not {device_id}")
    base = c.number("base", 0, integer=True, minimum=0)
    if base > 65535 - 36:
        raise c.error("base", f"must leave room for the 36-register map, not {base}")
    word_order = c.string("word_order", "big", choices=WORD_ORDERS)
    timeout = c.number("timeout", 1.0, positive=True, maximum=(3600.0, "an hour"))
    tuning: dict[str, float] = {}
    for name, integer in _MODBUS_TUNING.items():
        if c.has(name):
            tuning[name] = c.number(name, integer=integer, minimum=0 if integer else None,
                                    positive=not integer)
    temperature = _read_temperature_sensor(c)
    c.finish()
    return ControllerConfig("modbus", host, port, device_id, base, word_order, feed, timeout,
                            tuning, temperature)


def _read_temperature_sensor(c: Section) -> TemperatureSensor | None:
    """``[controller.temperature]``: register, table, type, scale (integers only), u_c."""
    from drivers.modbus_machine import TEMPERATURE_TYPES, TemperatureSensor

    t = c.table("temperature", required=False)
    if t is None:
        return None
    register = t.number("register", integer=True, minimum=0)
    kind = t.string("type", "float32", choices=tuple(TEMPERATURE_TYPES))
    if register > 65536 - TEMPERATURE_TYPES[kind]:
        raise t.error("register", f"{register} leaves no room for a {kind} (0 … "
                      f"{65536 - TEMPERATURE_TYPES[kind]})")
    table = t.string("table", "input", choices=("input", "holding"))
    integer = kind in ("int16", "uint16")
    if t.has("scale") and not integer:
        raise t.error("scale", f"applies to int16 and uint16 registers, not {kind}")
    scale = t.number("scale", positive=True) if integer else 1.0  # °C per count
    u_c = t.number("u_c", positive=True, maximum=(10.0, "10 K: not a temperature sensor"))
    t.finish()
    return TemperatureSensor(register, table, kind, scale, u_c)


def _read_tolerances(root: Section) -> dict[str, Any]:
    """Free-form for later stages; numbers and tables of numbers, positive where named
    ``*_um`` / ``*_urad``."""
    t = root.table("tolerances", required=False)
    if t is None:
        return {}
    out: dict[str, Any] = {}
    for name, value in t.data.items():
        if isinstance(value, dict):
            sub = t.table(name)
            out[name] = {k: sub.number(k, minimum=0.0) for k in value}
        else:
            out[name] = t.number(name, minimum=0.0)
    return out


def _read_compensation(root: Section, travel: dict[str, tuple[float, float]]
                       ) -> CompensationConfig | None:
    """``[compensation]``: tool_offset, volume, tables, extrapolation and one table per format
    with its writer settings (app/export_settings.py, the allow-lists of ``--set``)."""
    from app.export_settings import FORMATS, machine_keys, toml_setting

    c = root.table("compensation", required=False)
    if c is None:
        return None
    lines: dict[str, int | None] = {}

    def seen(name: str) -> None:
        lines[name] = c.doc.line_of(f"compensation.{name}")

    tool = c.numbers("tool_offset", 3, None)
    if tool is not None:
        seen("tool_offset")
    volume = None
    v = c.table("volume", required=False)
    if v is not None:
        seen("volume")
        volume = {}
        for axis, key in _axis_names(v, "volume's axes").items():
            lo, hi = v.numbers(key, 2)
            t_lo, t_hi = travel[axis]
            if lo > hi:
                raise v.error(key, f"min {lo:g} mm is greater than max {hi:g} mm")
            if hi < t_lo or lo > t_hi:
                raise v.error(key, f"{lo:g}..{hi:g} mm lies outside the travel {t_lo:g}..{t_hi:g}"
                              f" mm of axis {axis}")
            volume[axis] = (lo, hi)
        v.finish()
    tables = c.string("tables", None, choices=("lsq", "lines"))
    extrapolation = c.string("extrapolation", None, choices=("hold", "model"))
    if c.data.get("temperature") == 20 and type(c.data.get("temperature")) is int:
        c.data["temperature"] = "20"  # temperature = 20, the number, means "20"
    temperature = c.string("temperature", None, choices=("as-measured", "20"))
    for name, value in (("tables", tables), ("extrapolation", extrapolation),
                        ("temperature", temperature)):
        if value is not None:
            seen(name)
    formats: dict[str, dict[str, Any]] = {}
    common = ("tool_offset", "volume", "tables", "extrapolation", "temperature")
    for name in c.data:
        if name in common:
            continue
        if name not in FORMATS:
            raise c.error(name, f"unknown key: not an option nor a format (options: "
                          f"{', '.join(common)}; formats: {', '.join(FORMATS)})")
        f = c.table(name)
        allowed = machine_keys(name)
        out: dict[str, Any] = {}
        for key, value in f.data.items():
            if key not in allowed:
                raise f.error(key, f"unknown key: --format {name} takes no setting {key!r} "
                              f"(it takes: {', '.join(sorted(allowed)) or 'none'})")
            try:
                out[key] = toml_setting(allowed[key], value)
            except ValueError as exc:
                raise f.error(key, str(exc)) from None
            lines[f"{name}.{key}"] = c.doc.line_of(f"compensation.{name}.{key}")
        formats[name] = out
    return CompensationConfig(None if tool is None else (tool[0], tool[1], tool[2]), volume,
                              tables, extrapolation, formats, lines, temperature)
