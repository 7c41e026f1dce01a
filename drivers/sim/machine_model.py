"""The simulated machine: a first-order rigid-body error model and the motion/state logic.

Pure: numpy in, numpy out; no sockets, no threads of its own (:class:`MachineSim` carries a lock
so a Modbus server thread and a tracker simulator thread may share one machine).

The error model follows DESIGN.md, "Error model"::

    Δp = Σ_tool-chain [δ_k + ε_k × r_k] − Σ_work-chain [δ_k + ε_k × r_k] + squareness

with δ_k = (EXk, EYk, EZk) and ε_k = (EAk, EBk, ECk) evaluated at axis k's own position and r_k
the lever arm from carriage k's reference point to the reflector. Every carriage's reference
point is the point of the carriage that sits at the machine origin when all axes are at zero; the
lever arm is "where the reflector physically is" minus "where that point physically is":

- tool chain (base → … → tool), carriage k moves by +q_k e_k, so
  r_k = Σ_{j after k in the tool chain} q_j e_j + t.
  Bridge CMM (tool chain Y, X, Z): r_Y = (x, 0, z) + t, r_X = (0, 0, z) + t, r_Z = t.
- work chain (base → … → workpiece), the commanded coordinate is the tool relative to the
  workpiece, so carriage k physically moves by −q_k e_k and
  r_k = Σ_{tool chain} q_j e_j + t + Σ_{j up to and including k in the work chain} q_j e_j.
  Machine tool (work chain Y, X; tool chain Z): r_Z = t, r_Y = (0, y, z) + t, r_X = (x, y, z) + t.

Squareness (X primary, Y secondary): Δx = −EC0Y·y + EB0Z·z, Δy = −EA0Z·z.

The file format of :meth:`ErrorModel.from_file` is described in docs/machine-sim.md.
"""

from __future__ import annotations

import threading
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.base import MachineState
from drivers.sim.compensation import Compensation
from drivers.sim.compensation import apply as apply_compensation
from drivers.sim.thermal import ScaleTemperature

AXES = ("X", "Y", "Z")
TRANSLATIONS = ("EX", "EY", "EZ")  # δ_k = (EXk, EYk, EZk), mm
ROTATIONS = ("EA", "EB", "EC")  # ε_k = (EAk, EBk, ECk), rad
COMPONENTS = tuple(f"{e}{k}" for k in AXES for e in (*TRANSLATIONS, *ROTATIONS))
SQUARENESS = ("EC0Y", "EB0Z", "EA0Z")

#: Default travel of the simulated machine, mm (a mid-size bridge CMM; z points up, the ram
#: hangs below the origin).
DEFAULT_TRAVEL: dict[str, tuple[float, float]] = {
    "x": (0.0, 1500.0),
    "y": (0.0, 1200.0),
    "z": (-1000.0, 0.0),
}


def _zero_slope_bow(sagitta: float, lo: float, hi: float) -> tuple[float, float]:
    """Coefficients (c1, c2) of a bow ``c1·u + c2·u²`` over the travel [lo, hi].

    The bow ``a·(u² − (lo + hi)·u)`` is zero at u = 0, has no slope of its least-squares line
    over a uniform [lo, hi] (the slope of u² there is lo + hi) and the value at mid-travel minus
    the value at the ends is ``sagitta`` (mm or rad).
    """
    a = -4.0 * sagitta / (hi - lo) ** 2
    return (-a * (lo + hi), a)


@dataclass(frozen=True)
class ErrorModel:
    """First-order rigid-body geometric error model of a three-axis machine.

    Parameters
    ----------
    tool_chain : sequence of {"X", "Y", "Z"}
        Axes from the base to the tool (reflector), e.g. ``("Y", "X", "Z")`` for a bridge CMM.
    work_chain : sequence of {"X", "Y", "Z"}
        Axes from the base to the workpiece, e.g. ``("Y", "X")`` for a machine tool whose table
        rides on X on Y. Together the two chains hold each axis exactly once.
    components : mapping of str to sequence of float
        ISO 230-1 component name (``EXX``, ``EYX``, … ``ECZ``) to polynomial coefficients
        ``(c1, c2, …)`` of ``c1·u + c2·u² + …`` with u = axis position − reference, mm.
        Units: mm/mm^k for EX*, EY*, EZ*; rad/mm^k for EA*, EB*, EC*. Missing components are zero.
        Every component is zero at the reference position by construction.
    squareness : mapping of str to float
        ``EC0Y``, ``EB0Z``, ``EA0Z``, rad (missing ones are zero).
    reference : (3,) float
        Axis positions (x, y, z), mm, at which every component is zero.
    """

    tool_chain: tuple[str, ...] = ("Y", "X", "Z")
    work_chain: tuple[str, ...] = ()
    components: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    squareness: Mapping[str, float] = field(default_factory=dict)
    reference: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        tool = tuple(str(a).upper() for a in self.tool_chain)
        work = tuple(str(a).upper() for a in self.work_chain)
        if sorted(tool + work) != sorted(AXES):
            raise ValueError(
                f"chain: tool {list(tool)} + work {list(work)} must hold X, Y and Z exactly once"
            )
        comps: dict[str, tuple[float, ...]] = {}
        for name, coeffs in self.components.items():
            key = str(name).upper()
            if key not in COMPONENTS:
                raise ValueError(f"components.{name}: unknown component (one of {COMPONENTS})")
            values = _floats(coeffs, f"components.{name}")
            comps[key] = values
        square: dict[str, float] = {}
        for name, value in self.squareness.items():
            key = str(name).upper()
            if key not in SQUARENESS:
                raise ValueError(f"squareness.{name}: unknown term (one of {SQUARENESS})")
            (square[key],) = _floats([value], f"squareness.{name}")
        ref = _floats(self.reference, "reference")
        if len(ref) != 3:
            raise ValueError("reference: needs 3 values (x, y, z), mm")
        object.__setattr__(self, "tool_chain", tool)
        object.__setattr__(self, "work_chain", work)
        object.__setattr__(self, "components", comps)
        object.__setattr__(self, "squareness", square)
        object.__setattr__(self, "reference", ref)

    # ------------------------------------------------------------------ construction

    @classmethod
    def zero(cls, tool_chain: Sequence[str] = ("Y", "X", "Z"), work_chain: Sequence[str] = ()):
        """A perfect machine (every component zero)."""
        return cls(tuple(tool_chain), tuple(work_chain))

    @classmethod
    def default(cls) -> ErrorModel:
        """A deterministic bridge CMM of realistic quality over :data:`DEFAULT_TRAVEL`.

        Positioning errors up to ≈ 5 µm, straightness bows of 0.8–2.5 µm with no least-squares
        slope over the travel, angular errors of 2–21 µrad, squareness of 5–12 µrad. Reference:
        the origin.
        """
        (xl, xh), (yl, yh), (zl, zh) = DEFAULT_TRAVEL.values()
        comps = {
            # positioning: scale error + curvature, mm/mm^k
            "EXX": (2.0e-6, 1.0e-9),  # 5.25 µm at x = 1500
            "EYY": (-3.0e-6, 0.0, 1.2e-15),  # −3.6 µm at y = 1200
            "EZZ": (2.5e-6, 0.0),  # −2.5 µm at z = −1000
            # straightness: bows with no slope of the least-squares line
            "EYX": _zero_slope_bow(2.0e-3, xl, xh),
            "EZX": _zero_slope_bow(-1.5e-3, xl, xh),
            "EXY": _zero_slope_bow(-1.2e-3, yl, yh),
            "EZY": _zero_slope_bow(2.5e-3, yl, yh),
            "EXZ": _zero_slope_bow(1.0e-3, zl, zh),
            "EYZ": _zero_slope_bow(-0.8e-3, zl, zh),
            # angular: rad/mm^k
            "EAX": (8.0e-9, 4.0e-12),  # 21 µrad at x = 1500
            "EBX": (-1.2e-8, 0.0),  # −18 µrad
            "ECX": (6.0e-9, -2.0e-12),  # 4.5 µrad at x = 1500 (its peak)
            "EAY": (-1.0e-8, 3.0e-12),  # −7.7 µrad at y = 1200
            "EBY": (7.0e-9, 0.0),  # 8.4 µrad
            "ECY": (-1.5e-8, 5.0e-12),  # −10.8 µrad
            "EAZ": (5.0e-9, 0.0),  # −5 µrad at z = −1000
            "EBZ": (-6.0e-9, -4.0e-12),  # 2 µrad at z = −1000, 2.25 µrad at z = −750
            "ECZ": (9.0e-9, 0.0),  # −9 µrad at z = −1000
        }
        square = {"EC0Y": 12.0e-6, "EB0Z": -8.0e-6, "EA0Z": 5.0e-6}
        return cls(("Y", "X", "Z"), (), comps, square)

    @classmethod
    def from_file(cls, path: str | Path) -> ErrorModel:
        """Read a TOML error-model file (format: docs/machine-sim.md).

        Raises
        ------
        ValueError
            Unreadable TOML, an unknown table or key, or a value that is not a finite number
            (the message names the file and the key).
        """
        path = Path(path)
        try:
            with path.open("rb") as fh:
                data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML: {exc}") from None
        except UnicodeDecodeError as exc:
            raw = path.read_bytes()
            line = raw.count(b"\n", 0, exc.start) + 1
            raise ValueError(f"{path}, line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x}): "
                             "not a TOML error-model file") from None
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> ErrorModel:
        """Build from the parsed TOML structure (see :meth:`from_file`)."""
        known = {"chain", "reference", "components", "squareness"}
        for key in data:
            if key not in known:
                raise ValueError(f"{key}: unknown table (one of {sorted(known)})")
        chain = _table(data, "chain")
        for key in chain:
            if key not in ("tool", "work"):
                raise ValueError(f"chain.{key}: unknown key (tool, work)")
        tool = chain.get("tool", ["Y", "X", "Z"])
        work = chain.get("work", [])
        for key, axes in (("tool", tool), ("work", work)):
            if not isinstance(axes, list) or not all(isinstance(a, str) for a in axes):
                raise ValueError(f"chain.{key}: must be a list of axis names, e.g. ['Y', 'X']")
        ref_table = _table(data, "reference")
        for key in ref_table:
            if key not in ("x", "y", "z"):
                raise ValueError(f"reference.{key}: unknown key (x, y, z)")
        reference = tuple(
            _floats([ref_table.get(a, 0.0)], f"reference.{a}")[0] for a in ("x", "y", "z")
        )
        comps: dict[str, tuple[float, ...]] = {}
        for name, value in _table(data, "components").items():
            coeffs = value if isinstance(value, list) else [value]
            comps[name] = _floats(coeffs, f"components.{name}")
        square = dict(_table(data, "squareness"))
        return cls(tuple(tool), tuple(work), comps, square, reference)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ evaluation

    def component(self, name: str, q: np.ndarray | float) -> np.ndarray:
        """Value of one component at its own axis position(s) ``q`` (mm): mm or rad."""
        key = name.upper()
        if key not in COMPONENTS:
            raise ValueError(f"unknown component {name!r}")
        axis = AXES.index(key[2])
        u = np.asarray(q, dtype=float) - self.reference[axis]
        coeffs = self.components.get(key, ())
        return np.polynomial.polynomial.polyval(u, (0.0, *coeffs))

    def delta(self, axis: str, q: np.ndarray) -> np.ndarray:
        """Translation error δ_k = (EXk, EYk, EZk) of ``axis`` at positions ``q``, (n, 3) mm."""
        return self._three(axis, TRANSLATIONS, q)

    def epsilon(self, axis: str, q: np.ndarray) -> np.ndarray:
        """Rotation error ε_k = (EAk, EBk, ECk) of ``axis`` at positions ``q``, (n, 3) rad."""
        return self._three(axis, ROTATIONS, q)

    def _three(self, axis: str, kinds: tuple[str, ...], q: np.ndarray) -> np.ndarray:
        """The components ``kinds`` of ``axis`` at ``q``, (..., 3): :meth:`component`'s
        polynomials, by one Horner scheme over the three (a stop of the simulated tracker
        evaluates 18 components: one ``polyval`` each was most of its time)."""
        u = np.asarray(q, dtype=float) - self.reference[AXES.index(axis)]
        coeffs = [self.components.get(f"{e}{axis}", ()) for e in kinds]
        c = np.zeros((3, 1 + max(len(k) for k in coeffs)))  # c[:, j]: the u^j coefficients
        for i, k in enumerate(coeffs):
            c[i, 1:1 + len(k)] = k
        out = np.zeros((*u.shape, 3))
        for j in range(c.shape[1] - 1, -1, -1):
            out = out * u[..., None] + c[:, j]
        return out

    def lever_arms(self, commanded: np.ndarray, tool_offset: np.ndarray) -> dict[str, np.ndarray]:
        """Lever arm r_k of every axis (module docstring), ``{axis: (n, 3) mm}``."""
        p = np.atleast_2d(np.asarray(commanded, dtype=float))
        t = np.asarray(tool_offset, dtype=float).reshape(1, 3)
        along = {a: _along(p, a) for a in AXES}
        arms: dict[str, np.ndarray] = {}
        for i, axis in enumerate(self.tool_chain):
            arms[axis] = t + sum((along[a] for a in self.tool_chain[i + 1 :]), np.zeros_like(p))
        tool_point = t + sum((along[a] for a in self.tool_chain), np.zeros_like(p))
        for i, axis in enumerate(self.work_chain):
            arms[axis] = tool_point + sum(
                (along[a] for a in self.work_chain[: i + 1]), np.zeros_like(p)
            )
        return arms

    def error(self, commanded: np.ndarray, tool_offset: Sequence[float] = (0.0, 0.0, 0.0)):
        """Volumetric error Δp = actual − nominal of the reflector, (n, 3) mm.

        Parameters
        ----------
        commanded : (n, 3) or (3,) float
            Commanded axis positions (x, y, z), mm.
        tool_offset : (3,) float
            Reflector offset t from the tool reference point, mm.
        """
        p = np.atleast_2d(np.asarray(commanded, dtype=float))
        if p.shape[-1] != 3:
            raise ValueError(f"commanded must have shape (n, 3), got {p.shape}")
        t = np.asarray(tool_offset, dtype=float).reshape(3)
        arms = self.lever_arms(p, t)
        dp = np.zeros_like(p)
        for sign, chain in ((1.0, self.tool_chain), (-1.0, self.work_chain)):
            for axis in chain:
                q = p[:, AXES.index(axis)]
                dp += sign * (self.delta(axis, q) + _cross(self.epsilon(axis, q), arms[axis]))
        sq = self.squareness
        dp[:, 0] += -sq.get("EC0Y", 0.0) * p[:, 1] + sq.get("EB0Z", 0.0) * p[:, 2]
        dp[:, 1] += -sq.get("EA0Z", 0.0) * p[:, 2]
        return dp

    def actual(self, commanded: np.ndarray, tool_offset: Sequence[float] = (0.0, 0.0, 0.0)):
        """Actual reflector positions = commanded + t + Δp, (n, 3) mm (same frame as commanded)."""
        p = np.atleast_2d(np.asarray(commanded, dtype=float))
        t = np.asarray(tool_offset, dtype=float).reshape(1, 3)
        return p + t + self.error(p, t.ravel())


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b row by row, (n, 3) (``np.cross``'s general machinery costs more than this)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                     a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=-1)


def _along(p: np.ndarray, axis: str) -> np.ndarray:
    """The axis position as a vector along its own axis, (n, 3)."""
    out = np.zeros_like(p)
    i = AXES.index(axis)
    out[:, i] = p[:, i]
    return out


def _table(data: Mapping[str, object], key: str) -> Mapping[str, object]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ValueError(f"{key}: must be a table")
    return value


def _floats(values: object, key: str) -> tuple[float, ...]:
    if isinstance(values, str | bytes) or not isinstance(values, Sequence | np.ndarray):
        raise ValueError(f"{key}: must be a number or a list of numbers, got {values!r}")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
            raise ValueError(f"{key}: {v!r} is not a number")
        if not np.isfinite(v):
            raise ValueError(f"{key}: {v!r} is not finite")
        out.append(float(v))
    return tuple(out)


# ====================================================================== machine logic


@dataclass
class FaultRates:
    """Probability per accepted move command of each injected fault (all off by default).

    Attributes
    ----------
    drop : float
        The Modbus connection is dropped mid-move (at a random fraction of the path).
    drop_reply : float
        The connection is dropped right after the move command is accepted, before its reply:
        the client cannot know whether the command arrived.
    stuck : float
        The move stops at a random fraction of the path and never completes (state stays MOVING).
    slow : float
        The move runs at feed ÷ 10.
    fault : float
        The machine faults (state FAULT, fault code :data:`FAULT_SERVO`) at a random fraction of
        the path, until a reset command.
    estop : float
        Emergency stop at a random fraction of the path (state ESTOP), until a reset command.
    """

    drop: float = 0.0
    drop_reply: float = 0.0
    stuck: float = 0.0
    slow: float = 0.0
    fault: float = 0.0
    estop: float = 0.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"fault rate {name}={value!r} must be in [0, 1]")


#: Fault codes (register 34).
FAULT_NONE = 0
FAULT_SERVO = 1  # servo / following error (the injected "fault")
FAULT_TRAVEL = 2  # target outside the machine's own travel limits
FAULT_BAD_TARGET = 3  # target or feed not a finite positive number
FAULT_NAMES = {
    FAULT_NONE: "no fault",
    FAULT_SERVO: "servo / following error",
    FAULT_TRAVEL: "target outside travel",
    FAULT_BAD_TARGET: "target or feed not valid",
}

CMD_MOVE = 1
CMD_STOP = 2
CMD_RESET = 3
COMMANDS = (CMD_MOVE, CMD_STOP, CMD_RESET)


@dataclass(frozen=True)
class MachineSnapshot:
    """A consistent view of the simulated machine.

    Attributes
    ----------
    position : (3,) float
        The machine's own scales = the current nominal (commanded) position, mm.
    target : (3,) float
        The current move target, mm.
    state : MachineState
    fault_code : int
    last_seq : int
        Last accepted command sequence number.
    moves : int
        Number of move commands executed so far.
    """

    position: np.ndarray
    target: np.ndarray
    state: MachineState
    fault_code: int
    last_seq: int
    moves: int


class MachineSim:
    """A simulated three-axis machine: finite speed, sequence-numbered commands, faults.

    The nominal position moves along a straight line toward the target at the path speed
    ``feed`` (mm/s, no acceleration) as :meth:`tick` is called. The machine's scales read the
    nominal position; the reflector sits where :attr:`model` puts it.

    Parameters
    ----------
    travel : dict of {"x", "y", "z"} to (float, float), optional
        Travel limits, mm (default :data:`DEFAULT_TRAVEL`).
    model : ErrorModel, optional
        Geometric errors (default :meth:`ErrorModel.default`).
    tool_offset : (3,) float
        Reflector offset, mm.
    home : (3,) float, optional
        Start position, mm (default the travel's lower x, lower y, upper z corner).
    max_feed : float
        Feeds above this are clamped, mm/s.
    faults : FaultRates, optional
        Injected fault rates (default all zero).
    seed : int
        Seed of the fault generator (numpy ``default_rng``).
    homed : bool
        False: the machine starts NOT_HOMED and refuses moves until :meth:`home`.
    compensation : Compensation, optional
        A loaded controller compensation (:func:`drivers.sim.compensation.load_compensation`);
        also settable later as the attribute :attr:`compensation`. The axes then go to
        nominal + correction(nominal) while the scales keep reporting the nominal position.
    temperature : ScaleTemperature, optional
        The scales' temperature and expansion (drivers/sim/thermal.py; default 20.0 °C,
        warming by at most 0.1 K while moving, α = 0: the scales do not expand). With α ≠ 0 the
        axes reach (1 + k) q for a reading q, k = α (T − 20 °C) at the present temperature.
    """

    def __init__(
        self,
        travel: Mapping[str, tuple[float, float]] | None = None,
        *,
        model: ErrorModel | None = None,
        tool_offset: Sequence[float] = (0.0, 0.0, 0.0),
        home: Sequence[float] | None = None,
        max_feed: float = 500.0,
        faults: FaultRates | None = None,
        seed: int = 0,
        homed: bool = True,
        compensation: Compensation | None = None,
        temperature: ScaleTemperature | None = None,
    ) -> None:
        travel = dict(DEFAULT_TRAVEL if travel is None else travel)
        lo, hi = [], []
        for axis in ("x", "y", "z"):
            if axis not in travel:
                raise ValueError(f"travel: missing axis {axis!r}")
            a, b = (float(v) for v in travel[axis])
            if not a < b:
                raise ValueError(f"travel.{axis}: lower {a} must be below upper {b}")
            lo.append(a)
            hi.append(b)
        self.travel_lo = np.array(lo)
        self.travel_hi = np.array(hi)
        self.model = ErrorModel.default() if model is None else model
        self.tool_offset = np.asarray(tool_offset, dtype=float).reshape(3)
        start = np.array([lo[0], lo[1], hi[2]]) if home is None else np.asarray(home, float)
        if not self.within_travel(start):
            raise ValueError(f"home {start.tolist()} is outside the travel")
        self.home_position = start.copy()
        self.max_feed = float(max_feed)
        self.faults = FaultRates() if faults is None else faults
        self.rng = np.random.default_rng(seed)
        self.lock = threading.RLock()
        self._pos = start.copy()
        self._target = start.copy()
        self._feed = 0.0
        self._state = MachineState.IN_POSITION if homed else MachineState.NOT_HOMED
        self._fault_code = FAULT_NONE
        self._last_seq = 0
        self._moves = 0
        self.moving_s = 0.0  #: simulated seconds spent moving so far (at the feed, path / feed)
        self._start = start.copy()
        self._event_at: float | None = None  # path fraction at which the pending event happens
        self._event: str | None = None  # "stuck", "fault", "estop", "drop"
        self._drop_pending = False
        self._drop_reply_pending = False
        # compensation hook (drivers/sim/compensation.py): None = uncompensated
        self.compensation = compensation
        self._comp_direction = np.ones(3)  # sign of each axis's last motion (LinuxCNC tables)
        self.temperature = ScaleTemperature() if temperature is None else temperature
        # the sensor's noise: one stream per reader (SIM:TEMP?, the Modbus registers), apart
        # from the fault draws, so that reading it changes no fault sequence and the run's
        # SIM:TEMP? readings do not depend on how often a poll happened to read the registers
        sensor = np.random.SeedSequence([seed, 230]).spawn(2)
        self._sensor_rng = {"tracker": np.random.default_rng(sensor[0]),
                            "modbus": np.random.default_rng(sensor[1])}

    # ------------------------------------------------------------------ queries

    def within_travel(self, p: Sequence[float]) -> bool:
        """True if ``p`` (mm) is finite and inside the travel limits (inclusive)."""
        q = np.asarray(p, dtype=float)
        return bool(
            np.all(np.isfinite(q)) and np.all(q >= self.travel_lo) and np.all(q <= self.travel_hi)
        )

    def snapshot(self) -> MachineSnapshot:
        with self.lock:
            return MachineSnapshot(
                self._pos.copy(),
                self._target.copy(),
                self._state,
                self._fault_code,
                self._last_seq,
                self._moves,
            )

    @property
    def position(self) -> np.ndarray:
        """The machine's scales (= nominal position), (3,) mm."""
        with self.lock:
            return self._pos.copy()

    @property
    def state(self) -> MachineState:
        with self.lock:
            return self._state

    def reflector(self) -> np.ndarray:
        """Where the reflector physically is: ErrorModel.actual(axes, tool offset), (3,) mm, the
        axes at the nominal position plus the correction of :attr:`compensation` if loaded."""
        with self.lock:
            pos, t = self._pos.copy(), self.tool_offset.copy()
            comp, direction = self.compensation, self._comp_direction.copy()
            k = self.temperature.k(self.moving_s)
        axes = apply_compensation(comp, pos, direction)
        return self.model.actual(axes, t)[0] + k * np.atleast_2d(axes)[0]

    def scale_temperature_c(self) -> float:
        """The scales' true temperature now, °C (drivers/sim/thermal.py eq. 1)."""
        with self.lock:
            return self.temperature.true_c(self.moving_s)

    def read_temperature(self, reader: str = "tracker") -> float:
        """One reading of the scales' temperature sensor, °C (``reader``: "tracker" for
        ``SIM:TEMP?``, "modbus" for the registers; each has its own noise stream)."""
        with self.lock:
            return self.temperature.read(self.moving_s, self._sensor_rng[reader])

    # ------------------------------------------------------------------ compensation hook

    def reflector_at(self, commanded: np.ndarray, direction: Sequence[float] | None = None
                     ) -> np.ndarray:
        """Where the reflector is with the machine at ``commanded`` (n, 3) mm, compensation
        included (``direction``: sign of each axis's motion for LinuxCNC's forward/reverse
        tables; default forward), (n, 3) mm.

        A compensated controller drives its axes to commanded + correction(commanded); its
        scales as reported (:attr:`position`, the Modbus ACTUAL registers) stay the commanded,
        nominal position, as LinuxCNC and the ISG kernel report them.
        """
        with self.lock:
            t, comp = self.tool_offset.copy(), self.compensation
            k = self.temperature.k(self.moving_s)
        d = None if direction is None else np.asarray(direction, dtype=float)
        axes = apply_compensation(comp, commanded, d)
        return self.model.actual(axes, t) + k * np.atleast_2d(axes)

    # ------------------------------------------------------------------ commands

    def command(
        self, code: int, seq: int, target: Sequence[float] = (0, 0, 0), feed: float = 0.0
    ) -> bool:
        """Handle one command; executed only if ``seq`` differs from the last accepted one.

        Parameters
        ----------
        code : int
            1 move, 2 stop, 3 reset fault (others: ValueError, nothing changes).
        seq : int
            Command sequence number (0–65535).
        target : (3,) float
            Move target, mm (move only).
        feed : float
            Path speed, mm/s (move only).

        Returns
        -------
        bool
            True if the command was new and handled, False for a repeat of the last sequence
            number (ignored: a retried write never moves twice).
        """
        if code not in COMMANDS:
            raise ValueError(f"unknown command code {code}")
        with self.lock:
            if seq == self._last_seq:
                return False
            self._last_seq = seq
            if code == CMD_MOVE:
                self._move(np.asarray(target, dtype=float), float(feed))
            elif code == CMD_STOP:
                if self._state == MachineState.MOVING:
                    self._target = self._pos.copy()
                    self._state = MachineState.IN_POSITION
                    self._event = None
            elif self._state in (MachineState.FAULT, MachineState.ESTOP):
                self._target = self._pos.copy()
                self._state = MachineState.IN_POSITION
                self._fault_code = FAULT_NONE
                self._event = None
            return True

    def _move(self, target: np.ndarray, feed: float) -> None:
        if self._state in (MachineState.FAULT, MachineState.ESTOP, MachineState.NOT_HOMED):
            return  # refused: the state register tells why
        if not (np.all(np.isfinite(target)) and np.isfinite(feed) and feed > 0):
            self._set_fault(FAULT_BAD_TARGET)
            return
        if not self.within_travel(target):
            self._set_fault(FAULT_TRAVEL)
            return
        self._moves += 1
        f = self.faults
        draws = self.rng.random(7)  # always draw the same count: one stream, any outcome
        self._feed = min(feed, self.max_feed) / (10.0 if draws[0] < f.slow else 1.0)
        self._event, self._event_at = None, None
        for kind, rate, d in (
            ("stuck", f.stuck, draws[1]),
            ("fault", f.fault, draws[2]),
            ("estop", f.estop, draws[3]),
            ("drop", f.drop, draws[4]),
        ):
            if d < rate:
                self._event, self._event_at = kind, 0.1 + 0.8 * draws[5]
                break
        self._drop_reply_pending = bool(draws[6] < f.drop_reply)
        self._start = self._pos.copy()
        self._target = target.copy()
        step = np.sign(target - self._start)
        self._comp_direction = np.where(step != 0, step, self._comp_direction)
        self._state = MachineState.MOVING
        if np.array_equal(self._target, self._pos) and self._event is None:
            self._state = MachineState.IN_POSITION

    def _set_fault(self, code: int) -> None:
        self._state = MachineState.FAULT
        self._fault_code = code
        self._target = self._pos.copy()
        self._event = None

    def trigger_fault(self, code: int = FAULT_SERVO) -> None:
        """Fault now (state FAULT with ``code``) until a reset command."""
        with self.lock:
            self._set_fault(code)

    def trigger_estop(self) -> None:
        """Emergency stop now (state ESTOP) until a reset command."""
        with self.lock:
            self._state = MachineState.ESTOP
            self._fault_code = FAULT_NONE
            self._target = self._pos.copy()
            self._event = None

    def home(self) -> None:
        """The operator homes the machine at the panel: back at home, IN_POSITION."""
        with self.lock:
            self._pos = self.home_position.copy()
            self._target = self._pos.copy()
            self._state = MachineState.IN_POSITION
            self._fault_code = FAULT_NONE
            self._event = None

    def take_drop(self) -> bool:
        """True once if a mid-move connection drop is due (for the Modbus server)."""
        with self.lock:
            due, self._drop_pending = self._drop_pending, False
            return due

    def take_drop_reply(self) -> bool:
        """True once if the reply to the last move command is to be lost (for the server)."""
        with self.lock:
            due, self._drop_reply_pending = self._drop_reply_pending, False
            return due

    # ------------------------------------------------------------------ time

    def tick(self, dt: float) -> None:
        """Advance the simulation by ``dt`` seconds."""
        with self.lock:
            if self._state != MachineState.MOVING or dt <= 0:
                return
            path = self._target - self._start
            length = float(np.linalg.norm(path))
            if length == 0.0:
                self._state = MachineState.IN_POSITION
                return
            done = float(np.linalg.norm(self._pos - self._start)) / length
            new = min(1.0, done + self._feed * dt / length)
            if self._event is not None and self._event_at is not None and new >= self._event_at:
                if self._event == "drop":
                    self._drop_pending = True
                    self._event = None
                else:
                    self.moving_s += max(0.0, self._event_at - done) * length / self._feed
                    self._pos = self._start + self._event_at * path
                    if self._event == "fault":
                        self._set_fault(FAULT_SERVO)
                    elif self._event == "estop":
                        self._event = None
                        self._state = MachineState.ESTOP
                        self._target = self._pos.copy()
                    # "stuck": stays MOVING at this fraction until a stop command
                    return
            self.moving_s += (new - done) * length / self._feed  # path covered / feed
            if new >= 1.0:
                self._pos = self._target.copy()
                self._state = MachineState.IN_POSITION
            else:
                self._pos = self._start + new * path
