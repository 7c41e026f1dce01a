"""The plan file (TOML): which machine, the grid, reflector offsets, stations, how to measure.

The format is described in ``docs/plan-format.md``; ``examples/plan-seed000.toml`` is an
annotated example. :func:`load_plan` validates everything against the machine's travel and
refuses with an :class:`~app.errors.InputError` naming the file, the TOML key and (where found)
the line.

The run engine iterates ``stations × offsets × stops``: for every station, for every reflector
offset, :meth:`Plan.stops` of that offset. Millimetres, seconds.
"""

from __future__ import annotations

import datetime
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import InputError
from drivers.serial_tracker import MAX_SAMPLES
from procedures.grid import Grid, read_grid
from procedures.machine import (
    AXES,
    MachineConfig,
    PerAxis,
    Section,
    TomlDoc,
    load_machine,
    read_per_axis,
)

APPROACHES = ("direct", "positive", "negative")
DISTANCE_MODES = ("relative", "absolute")
_ID = re.compile(r"^[A-Za-z0-9_.+-]+$")
SAME_POSITION_MM = 1e-6
"""Two nominal positions closer than this are the same point."""
MAX_STOPS = 1_000_000
"""Most stops a plan may hold (stations × offsets × grid points × repeats): about 12 days of
measuring at 1 s a stop; ``plan check`` and ``run --dry-run`` stay within about 1 GB."""


@dataclass(frozen=True)
class Offset:
    """A reflector (tool) offset: the reflector sits at commanded + ``t``.

    Attributes
    ----------
    name : str
    t : (float, float, float)
        Offset from the machine's tool point, mm.
    """

    name: str
    t: tuple[float, float, float]
    centring_u_um: float | None = None
    """Standard uncertainty of the reflector's position in its mount (SMR centring in its
    nest), µm per coordinate; None: not stated (docs/errormap.md, "Reflector centring")."""


@dataclass(frozen=True)
class StationPlan:
    """A planned tracker station.

    Attributes
    ----------
    id : str
    position : (float, float, float) or None
        Rough position in machine coordinates, mm; None: the technician chooses.
    """

    id: str
    position: tuple[float, float, float] | None


@dataclass(frozen=True)
class MeasureSettings:
    """How every stop is measured (``[measure]``).

    Attributes
    ----------
    samples : int
        Tracker samples averaged per reading.
    sample_s : float
        Time per tracker sample, s (duration estimate only).
    settle_s : float
        Wait after the move before measuring, s.
    repeats : int
        Passes over the grid per station and offset.
    approach : {"direct", "positive", "negative"}
        Straight moves, or every target approached from below (``positive``: moving in +X, +Y,
        +Z from ``target − approach_mm``) or from above (``negative``).
    approach_mm : float
        Overtravel of a one-directional approach, mm.
    std_limit_mm : float
        A reading whose sample std exceeds this is re-measured, mm.
    sigma_offset_mm, sigma_ppm : float
        Instrument 1σ of a reading: sigma_offset_mm + sigma_ppm · 1e-6 · range (mm); used to
        predict the uncertainty.
    distance : {"relative", "absolute"}
        Interferometer distances (a dead path per station) or absolute ones (ADM).
    """

    samples: int = 10
    sample_s: float = 0.1
    settle_s: float = 2.0
    repeats: int = 1
    approach: str = "direct"
    approach_mm: float = 2.0
    std_limit_mm: float = 0.002
    sigma_offset_mm: float = 1e-4
    sigma_ppm: float = 0.15
    distance: str = "relative"


@dataclass(frozen=True)
class TrackerCalibration:
    """The tracker's calibration (``[tracker]``), for the report's traceability statement.

    Attributes
    ----------
    certificate : str or None
        Number of the tracker's calibration certificate.
    calibrated_by : str or None
        The laboratory that issued it (review 3, finding 8: a proven decision on a length
        needs the certificate, its laboratory, both dates and the run within them,
        app/tracker_calibration.py).
    calibrated, calibration_due : str or None
        Date of that calibration and when the next one is due, ISO 8601 (``YYYY-MM-DD``).
    scale_u_ppm : float or None
        Standard uncertainty (1σ) of the tracker's length scale, ppm: a systematic error
        shared by every distance (calibration, air index), propagated into the map's u
        (app/errormap/scale.py).
    mpe_um, mpe_ppm : float or None
        The tracker's maximum permissible error of a length (its specification), MPE = mpe_um
        + mpe_ppm · L; stated and compared in the report, not added (app/uncertainty_scope.py).
    """

    certificate: str | None = None
    calibrated_by: str | None = None
    calibrated: str | None = None
    calibration_due: str | None = None
    scale_u_ppm: float | None = None
    mpe_um: float | None = None
    mpe_ppm: float | None = None

    def fields(self) -> dict[str, str | float]:
        """The given fields as run metadata (``tracker_certificate``, …)."""
        return {f"tracker_{k}": v for k, v in (
            ("certificate", self.certificate), ("calibrated_by", self.calibrated_by),
            ("calibrated", self.calibrated),
            ("calibration_due", self.calibration_due), ("scale_u_ppm", self.scale_u_ppm),
            ("mpe_um", self.mpe_um), ("mpe_ppm", self.mpe_ppm))
            if v is not None}


@dataclass(frozen=True)
class PlannedPoint:
    """One nominal reflector position: a grid point with one reflector offset.

    Attributes
    ----------
    id : str
        The grid id (``P1-01``) with one offset; ``P1-01@T2`` with several.
    grid_id : str
    plane, index : int
        1-based plane and position in the plane.
    commanded : (float, float, float)
        Machine coordinates commanded, mm (checked against the travel).
    offset : str
        Offset name.
    t : (float, float, float)
        Reflector offset, mm.
    nominal : (float, float, float)
        commanded + t, mm: the point's coordinates in the measurement table.
    """

    id: str
    grid_id: str
    plane: int
    index: int
    commanded: tuple[float, float, float]
    offset: str
    t: tuple[float, float, float]
    nominal: tuple[float, float, float]


@dataclass(frozen=True)
class Stop:
    """One stop of the machine for one station.

    Attributes
    ----------
    index : int
        1-based position in the list it came from.
    point : PlannedPoint
    repeat : int
        1-based pass over the grid.
    pre : (float, float, float) or None
        Pre-position of a one-directional approach (the machine moves there, then to the
        target), mm; None for ``direct``.
    """

    index: int
    point: PlannedPoint
    repeat: int
    pre: tuple[float, float, float] | None

    @property
    def target(self) -> tuple[float, float, float]:
        """Commanded machine position of the stop, mm."""
        return self.point.commanded

    @property
    def key(self) -> str:
        """``<point id>:<repeat>``, unique per station (the engine prefixes the station)."""
        return f"{self.point.id}:{self.repeat}"


@dataclass(frozen=True)
class Plan:
    """A validated plan.

    Attributes
    ----------
    path : Path
        The plan file.
    machine_path : Path
        The machine file, resolved relative to the plan file.
    machine : MachineConfig
    name, notes : str or None
    grid : Grid
    offsets : tuple of Offset
        At least one (default ``T0`` = [0, 0, 0]).
    stations : tuple of StationPlan
        Possibly empty: the technician chooses.
    measure : MeasureSettings
    tracker : TrackerCalibration
        The tracker's calibration as the plan states it (``[tracker]``; all empty without).
    conditions : PerAxis or None
        ``[conditions]``: the machine's scale temperature(s), °C, and their standard
        uncertainty, K, for the correction of the map to 20 °C (app/errormap/thermal.py),
        when the run records none (the fallback).
    thermometer_u_c : float or None
        ``[conditions] thermometer_u_c``: the standard uncertainty of the thermometer whose
        readings the technician types at the run's temperature prompts, K.
    report : dict
        ``[report]``: the report's identification the laboratory gives (laboratory,
        customer, report_id, …: :data:`app.report_fields.FIELDS`), as the report states it.
    """

    path: Path
    machine_path: Path
    machine: MachineConfig
    name: str | None
    notes: str | None
    grid: Grid
    offsets: tuple[Offset, ...]
    stations: tuple[StationPlan, ...]
    measure: MeasureSettings
    tracker: TrackerCalibration = TrackerCalibration()
    conditions: PerAxis | None = None
    thermometer_u_c: float | None = None
    report: dict[str, str] = field(default_factory=dict)

    def points(self) -> list[PlannedPoint]:
        """Every nominal position: offset by offset, grid order within an offset."""
        many = len(self.offsets) > 1
        out = []
        for off in self.offsets:
            for g in self.grid.points:
                nominal = tuple(float(c + d) for c, d in zip(g.xyz, off.t, strict=True))
                pid = f"{g.id}@{off.name}" if many else g.id
                out.append(PlannedPoint(pid, g.id, g.plane, g.index, g.xyz, off.name, off.t,
                                        nominal))  # type: ignore[arg-type]
        return out

    def stops(self, offset: str | None = None) -> list[Stop]:
        """The ordered stops for one station.

        Parameters
        ----------
        offset : str, optional
            Only this offset's stops (every grid point × repeat, pass after pass); default:
            every offset in turn.

        Raises
        ------
        KeyError
            No such offset.
        """
        names = [o.name for o in self.offsets]
        if offset is not None and offset not in names:
            raise KeyError(f"no offset {offset!r} in the plan (offsets: {', '.join(names)})")
        points = self.points()
        out: list[Stop] = []
        for name in names if offset is None else [offset]:
            mine = [p for p in points if p.offset == name]
            for repeat in range(1, self.measure.repeats + 1):
                for p in mine:
                    out.append(Stop(len(out) + 1, p, repeat, _pre(p.commanded, self.measure)))
        return out

    @property
    def stations_with_positions(self) -> bool:
        return bool(self.stations) and all(s.position is not None for s in self.stations)


def _pre(target: tuple[float, float, float], m: MeasureSettings
         ) -> tuple[float, float, float] | None:
    if m.approach == "direct":
        return None
    sign = -1.0 if m.approach == "positive" else 1.0
    return tuple(float(v + sign * m.approach_mm) for v in target)  # type: ignore[return-value]


def load_plan(path: str | Path) -> Plan:
    """Read and validate a plan and the machine file it names.

    Parameters
    ----------
    path : str or Path
        The plan (TOML, format: docs/plan-format.md).

    Returns
    -------
    Plan

    Raises
    ------
    InputError
        Anything wrong with the plan (naming the plan file and key) or with its machine file
        (naming the machine file and key).
    """
    doc = TomlDoc(path, "plan")
    root = doc.root()
    machine_path = _machine_path(root, Path(path))
    machine = load_machine(machine_path)
    name = root.string("name", None)
    notes = root.string("notes", None)
    grid = read_grid(root.table("grid"))
    offsets = _offsets(root)
    stations = _stations(root)
    measure = _measure(root)
    tracker = _tracker(root)
    conditions, thermometer_u_c = read_conditions_table(root)
    report = read_report(root)
    root.finish()
    if conditions is not None and machine.expansion is None:
        raise root.error("conditions.machine_temperature_c", "the correction to 20 °C also "
                         f"needs the scales' expansion coefficient: the machine file "
                         f"{machine_path.name} has no [thermal] expansion_ppm_per_k")
    stops = len(grid.points) * len(offsets) * measure.repeats * max(1, len(stations))
    if stops > MAX_STOPS:  # refused before anything is enumerated
        raise InputError(f"{len(stations)} stations × {len(offsets)} offsets × "
                         f"{len(grid.points)} points × {measure.repeats} repeats = {stops} stops "
                         f"is more than the {MAX_STOPS} a plan may hold", str(path))
    plan = Plan(Path(path), machine_path, machine, name, notes, grid, offsets, stations, measure,
                tracker, conditions, thermometer_u_c, report)
    _check_travel(plan, doc)
    _check_distinct(plan, doc)
    return plan


def _machine_path(root: Section, plan_path: Path) -> Path:
    if isinstance(root.data.get("machine"), dict):
        raise root.error("machine", "this is a machine file ([machine] table), not a plan; a "
                         "plan names its machine file (machine = \"machine.toml\"): write one "
                         f"with volmap plan new {plan_path} -o plan.toml")
    text = root.string("machine")
    resolved = Path(os.path.normpath(plan_path.parent / text))
    if not resolved.is_file():
        what = "is not a file" if resolved.exists() else "does not exist"
        raise root.error("machine", f"machine file {text!r} {what} (resolved relative to the "
                         f"plan: {os.path.abspath(resolved)})")
    return resolved


def _check_id(section: Section, key: str, value: str) -> str:
    if not _ID.match(value):
        raise section.error(key, f"{value!r}: use letters, digits and _ . + - only")
    return value


def _offsets(root: Section) -> tuple[Offset, ...]:
    entries = root.tables("offsets")
    if not entries:
        return (Offset("T0", (0.0, 0.0, 0.0)),)
    out: list[Offset] = []
    for e in entries:
        name = _check_id(e, "name", e.string("name"))
        if any(o.name == name for o in out):
            raise e.error("name", f"offset {name!r} is defined twice")
        t = e.numbers("t", 3)
        centring = e.number("centring_u_um", None, minimum=0.0,
                            maximum=(1000.0, "1 mm: not a reflector's centring"))
        e.finish()
        out.append(Offset(name, (t[0], t[1], t[2]), centring))
    return tuple(out)


def _stations(root: Section) -> tuple[StationPlan, ...]:
    out: list[StationPlan] = []
    first: dict[str, str] = {}
    for e in root.tables("stations"):
        sid = _check_id(e, "id", e.string("id"))
        if sid in first:
            raise e.error("id", f"duplicate station id {sid!r} (also {first[sid]})")
        first[sid] = e.prefix
        pos = e.numbers("position", 3, None)
        e.finish()
        out.append(StationPlan(sid, None if pos is None else (pos[0], pos[1], pos[2])))
    return tuple(out)


DAY = (86400.0, "a day")
"""Largest settle and sample time, s: beyond it the duration estimate means nothing."""
KM = (1e6, "1 km")
"""Largest length setting of [measure], mm."""


def _measure(root: Section) -> MeasureSettings:
    m = root.table("measure", required=False)
    d = MeasureSettings()
    if m is None:
        return d
    s = MeasureSettings(
        samples=m.number("samples", d.samples, integer=True, minimum=1),
        sample_s=m.number("sample_s", d.sample_s, positive=True, maximum=DAY),
        settle_s=m.number("settle_s", d.settle_s, minimum=0.0, maximum=DAY),
        repeats=m.number("repeats", d.repeats, integer=True, minimum=1),
        approach=m.string("approach", d.approach, choices=APPROACHES),
        approach_mm=m.number("approach_mm", d.approach_mm, positive=True, maximum=KM),
        std_limit_mm=m.number("std_limit_mm", d.std_limit_mm, positive=True, maximum=KM),
        sigma_offset_mm=m.number("sigma_offset_mm", d.sigma_offset_mm, minimum=0.0,
                                 maximum=KM),
        sigma_ppm=m.number("sigma_ppm", d.sigma_ppm, minimum=0.0,
                           maximum=(1e6, "a 1-sigma as large as the range")),
        distance=m.string("distance", d.distance, choices=DISTANCE_MODES),
    )
    if s.samples > MAX_SAMPLES:  # the tracker protocol's limit (docs/tracker-protocol.md)
        raise m.error("samples", f"must be at most {MAX_SAMPLES} (the tracker protocol's "
                      f"limit), not {s.samples}")
    if s.sigma_offset_mm == 0 and s.sigma_ppm == 0:
        raise m.error("sigma_offset_mm", "sigma_offset_mm and sigma_ppm are both 0: readings "
                      "need a sigma")
    m.finish()
    return s


_ISO_DATE = re.compile(r"[0-9]{4}-[0-9]{2}-[0-9]{2}")
MAX_SCALE_U_PPM = 100.0
"""Largest ``[tracker] scale_u_ppm``: a laser tracker's length scale is known to about 1 ppm
(calibration and air index); 100 ppm (0.1 mm over 1 m) is a unit slip, not an uncertainty."""
MAX_CERTIFICATE = 200
"""Longest ``[tracker] certificate`` text, characters (a certificate number, not a document)."""


def _date(section: Section, key: str, *, not_after: datetime.date | None = None) -> str | None:
    """A calendar date: a TOML date (``2026-03-01``) or the same as text, exactly YYYY-MM-DD in
    ASCII digits; None if absent. ``not_after``: the latest date allowed (today, for a
    calibration that has happened)."""
    value = section.raw(key, None)
    if value is None:
        return None
    if isinstance(value, datetime.datetime) or not isinstance(value, datetime.date | str):
        raise section.error(key, "must be a date, YYYY-MM-DD (e.g. 2026-03-01)")
    if isinstance(value, str):
        try:
            if not _ISO_DATE.fullmatch(value.strip()):
                raise ValueError(value)
            value = datetime.date.fromisoformat(value.strip())
        except ValueError:
            raise section.error(key, f"{value!r} is not a date YYYY-MM-DD") from None
    if not_after is not None and value > not_after:
        raise section.error(key, f"{value.isoformat()} is in the future (the latest date taken "
                            f"is {not_after.isoformat()}): a calibration date is when it was "
                            "done")
    return value.isoformat()


def _tracker(root: Section) -> TrackerCalibration:
    t = root.table("tracker", required=False)
    if t is None:
        return TrackerCalibration()
    certificate = t.string("certificate", None)
    if certificate is not None and len(certificate) > MAX_CERTIFICATE:
        raise t.error("certificate", f"{len(certificate)} characters: at most "
                      f"{MAX_CERTIFICATE} (the certificate's number)")
    calibrated_by = t.string("calibrated_by", None)
    if calibrated_by is not None and len(calibrated_by) > MAX_CERTIFICATE:
        raise t.error("calibrated_by", f"{len(calibrated_by)} characters: at most "
                      f"{MAX_CERTIFICATE} (the issuing laboratory's name)")
    out = TrackerCalibration(
        certificate=certificate, calibrated_by=calibrated_by,
        # a day of slack: the certificate may be dated in a time zone ahead of this computer's
        calibrated=_date(t, "calibrated",
                         not_after=datetime.date.today() + datetime.timedelta(days=1)),
        calibration_due=_date(t, "calibration_due"),
        scale_u_ppm=t.number("scale_u_ppm", None, minimum=0.0,
                             maximum=(MAX_SCALE_U_PPM, "0.1 mm over 1 m: a unit slip?")),
        mpe_um=t.number("mpe_um", None, minimum=0.0, maximum=(1e6, "1 m")),
        mpe_ppm=t.number("mpe_ppm", None, minimum=0.0, maximum=(1e6, "the length itself")))
    t.finish()
    if out.calibrated and out.calibration_due and out.calibration_due < out.calibrated:
        raise t.error("calibration_due", f"{out.calibration_due} is before the calibration "
                      f"date {out.calibrated}")
    return out


def read_report(root: Section) -> dict[str, str]:
    """``[report]``: the report's identification (:mod:`app.report_fields`; {} without)."""
    from app.report_fields import FIELDS, check_value

    t = root.table("report", required=False)
    if t is None:
        return {}
    if t.has("issue_date"):
        raise t.error("issue_date", "the date of issue is known when the report is issued: "
                      "give it to volmap report --set issue_date=YYYY-MM-DD")
    out = {}
    for key in FIELDS:
        if key == "issue_date":
            continue
        value = t.raw(key, None)
        if value is not None:
            try:
                out[key] = check_value(key, value)
            except ValueError as exc:
                raise t.error(key, str(exc)) from None
    t.finish()
    return out


MACHINE_TEMPERATURE_C = (-20.0, 60.0)
"""Plausible machine temperatures, °C: beyond them a unit slip (K, °F) is likely."""


def read_conditions(root: Section) -> PerAxis | None:
    """``[conditions]``: the machine's scale temperature(s) and their u (None without)."""
    return read_conditions_table(root)[0]


THERMOMETER_U_C = (10.0, "10 K: not a thermometer's uncertainty")
"""Largest ``thermometer_u_c``, K."""


def read_conditions_table(root: Section) -> tuple[PerAxis | None, float | None]:
    """``[conditions]``: (the scales' temperature(s) and their u stated before the run, the
    standard uncertainty of the thermometer whose readings the technician types during the run,
    K); (None, None) without the table."""
    t = root.table("conditions", required=False)
    if t is None:
        return None, None
    thermometer = t.number("thermometer_u_c", None, positive=True, maximum=THERMOMETER_U_C)
    out = read_per_axis(t, "machine_temperature_c", "machine_temperature_u_c",
                        MACHINE_TEMPERATURE_C, (10.0, "10 K: not a measured temperature"),
                        "machine temperature in °C")
    if out is None and thermometer is None:
        raise t.error("machine_temperature_c", "missing (required in [conditions] unless "
                      "thermometer_u_c is given)")
    t.finish()
    return out, thermometer


def _grid_key(pattern: str, axis: str) -> str:
    if pattern in ("perimeter", "rectangular"):
        return {"X": "grid.x", "Y": "grid.y", "Z": "grid.planes"}[axis]
    return "grid.points" if pattern == "list" else "grid"


def _check_travel(plan: Plan, doc: TomlDoc) -> None:
    """Every commanded target, and every approach pre-position, inside the machine's travel."""
    travel = plan.machine.travel
    for g in plan.grid.points:
        axis = plan.machine.outside_travel(g.xyz)
        if axis is not None:
            v, (lo, hi) = g.xyz[AXES.index(axis)], travel[axis]
            raise doc.error(_grid_key(plan.grid.pattern, axis),
                            f"point {g.id} {axis} = {v:g} mm is outside the travel "
                            f"[{lo:g}, {hi:g}] mm of axis {axis} ({plan.machine_path.name})")
        pre = _pre(g.xyz, plan.measure)
        axis = None if pre is None else plan.machine.outside_travel(pre)
        if pre is not None and axis is not None:
            v, (lo, hi) = pre[AXES.index(axis)], travel[axis]
            raise doc.error("measure.approach_mm",
                            f"the {plan.measure.approach} approach to point {g.id} starts at "
                            f"{axis} = {v:g} mm, outside the travel [{lo:g}, {hi:g}] mm of "
                            f"axis {axis}; move the point inward or shorten approach_mm")


def _check_distinct(plan: Plan, doc: TomlDoc) -> None:
    """No two nominal positions the same (they would be one point)."""
    points = plan.points()
    nominal = np.array([p.nominal for p in points])
    keys = np.round(nominal / SAME_POSITION_MM).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    for i, j in enumerate(first[inverse]):
        if j != i:
            a, b = points[j], points[i]
            k = [o.name for o in plan.offsets].index(b.offset)
            key = "grid" if a.offset == b.offset else f"offsets[{k + 1}].t"
            raise doc.error(key, f"points {a.id} and {b.id} have the same nominal position "
                            f"{tuple(round(c, 6) for c in a.nominal)} mm")



# ---------------------------------------------------------------- starter plan

STARTER_MARGIN = 0.1
"""Fraction of every axis' travel kept free at each end by the starter grid."""
STARTER_HEIGHTS = (-0.3, 0.2, -0.1, 0.5, 0.05)
"""Starter station heights as fractions of the Z travel from its minimum (all different)."""
TABLE_HEIGHTS = (0.0, 0.3, 0.1, 0.45, 0.2)
"""Heights of starter stations on the table (``tracker_on = "table"``): fractions of the Z
travel above its minimum, on stands or blocks of different heights (all different)."""
TABLE_MARGIN = 0.15
"""Fraction of the X and Y travel kept free at each end beyond the planned reflector positions
when the tracker stands on the table: room for it at the corners, where neither the spindle
nor the reflector ever comes over it."""
TRACKER_ON = ("table", "floor")
"""Where the tracker stands: on the table, moving with the workpiece, or beside the machine."""


def tracker_on_default(machine: MachineConfig) -> str:
    """"table" for a machine whose table carries axes (work chain not empty), else "floor"."""
    return "table" if machine.work_chain else "floor"


def starter_stations(machine: MachineConfig, tracker_on: str,
                     grid_xy: tuple[float, float, float, float]) -> list[list[float]]:
    """Five rough station positions, mm, in the frame the distances are measured in.

    ``floor`` (a fixed table: bridge CMM, or a machine whose table carries no axis): outside
    the grid's footprint (x0, x1, y0, y1) by max(300 mm, a quarter of its longer side), at its
    corners and in front, at :data:`STARTER_HEIGHTS`. ``table`` (the tracker clamped to a
    moving table, so that it moves with the workpiece): in the table's own frame — machine
    coordinates with the table at its reference position — at the corners of the X/Y travel
    and the front middle, outside the grid's footprint (the spindle never comes down over
    them) and inside the part of the table the tool reaches, at :data:`TABLE_HEIGHTS`.
    """
    (xa, xb), (ya, yb), (za, zb) = (machine.travel[a] for a in AXES)
    lz = zb - za
    x0, x1, y0, y1 = grid_xy
    if tracker_on == "table":
        ly = yb - ya
        xy = [(xa, ya), (xb, ya + 0.25 * ly), (xb, yb), (xa, yb - 0.25 * ly),
              ((xa + xb) / 2, ya)]
        heights = TABLE_HEIGHTS
    else:
        standoff = max(300.0, 0.25 * max(x1 - x0, y1 - y0))
        cx = (x0 + x1) / 2
        xy = [(x0 - standoff, y0 - standoff), (x1 + standoff, y0 - 0.5 * standoff),
              (x1 + standoff, y1 + standoff), (x0 - standoff, y1 + 0.5 * standoff),
              (cx, y0 - 1.5 * standoff)]
        heights = STARTER_HEIGHTS
    return [[round(x), round(y), round(za + f * lz)]
            for (x, y), f in zip(xy, heights, strict=True)]


def _toml_float(v: float) -> str:
    text = f"{round(float(v), 3):.3f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def _vec(values: tuple[float, ...] | list[float]) -> str:
    return "[" + ", ".join(_toml_float(v) for v in values) + "]"


def starter_plan(machine: MachineConfig, machine_ref: str, tracker_on: str | None = None) -> str:
    """The text of a starter plan for ``machine`` (what ``volmap plan new`` writes).

    Seed-000-like: 3 planes × 12 perimeter points inside the travel with a margin of
    :data:`STARTER_MARGIN` of every axis; three non-collinear reflector offsets
    (0, 0, −d), (d, 0, −d), (0, d, −d) with d = min(100, a tenth of the shortest axis) mm;
    five stations outside the grid's footprint at five different heights, where
    :func:`starter_stations` puts them for ``tracker_on``.

    Parameters
    ----------
    machine : MachineConfig
    machine_ref : str
        The machine file as the plan should name it (relative to the plan's folder).
    tracker_on : {"table", "floor"}, optional
        Where the tracker stands (default :func:`tracker_on_default`). "floor" for a machine
        whose table carries axes is refused: a tracker beside it does not see the table move.

    Raises
    ------
    ValueError
        ``tracker_on`` unknown, or "floor" for a moving table.

    Returns
    -------
    str
        TOML with comments.
    """
    (xa, xb), (ya, yb), (za, zb) = (machine.travel[a] for a in AXES)
    lx, ly, lz = xb - xa, yb - ya, zb - za
    x0, x1 = round(xa + STARTER_MARGIN * lx, 1), round(xb - STARTER_MARGIN * lx, 1)
    y0, y1 = round(ya + STARTER_MARGIN * ly, 1), round(yb - STARTER_MARGIN * ly, 1)
    z_top, z_low = round(zb - STARTER_MARGIN * lz, 1), round(za + STARTER_MARGIN * lz, 1)
    d = round(min(100.0, 0.1 * min(lx, ly, lz)), 1)
    tracker_on = tracker_on or tracker_on_default(machine)
    if tracker_on == "table":  # the reflectors (up to +d in x and y) clear of the corners
        x0, x1 = round(xa + TABLE_MARGIN * lx, 1), round(xb - TABLE_MARGIN * lx - d, 1)
        y0, y1 = round(ya + TABLE_MARGIN * ly, 1), round(yb - TABLE_MARGIN * ly - d, 1)
    if tracker_on not in TRACKER_ON:
        raise ValueError(f"tracker_on must be one of {', '.join(TRACKER_ON)}, not "
                         f"{tracker_on!r}")
    if tracker_on == "floor" and machine.work_chain:
        raise ValueError(f"the table carries {', '.join(machine.work_chain)} (work_chain): a "
                         "tracker on the floor beside the machine does not see the table move, "
                         "so their errors would not be measured; put it on the table "
                         "(--tracker-on table)")
    positions = starter_stations(machine, tracker_on, (x0, x1, y0, y1))
    if tracker_on == "table":
        where = ("# Rough tracker positions ON THE TABLE (clamped to it, moving with the "
                 "workpiece), in\n# the table's frame: machine coordinates with the table at "
                 "its reference position.\n# At the corners of the X/Y travel, outside the "
                 "grid's footprint, on stands or blocks\n# of different heights (Z above the "
                 "travel's lower end: the table surface is below it).\n# Never all at one "
                 "height, never four in one plane; move them where your table allows\n# and "
                 "run `volmap plan check` again (docs/operator-guide.md, section 2). The grid "
                 "keeps\n# clear of the corners (TABLE_MARGIN of the X/Y travel beyond the "
                 "reflectors); where\n# the table is larger than the travel, put the tracker "
                 "beyond it and widen the grid.")
    else:
        where = ("# Rough tracker positions in machine coordinates: where the technician puts "
                 "the tracker\n# (on the fixed table or a stand on the floor beside the "
                 "machine; keep it clear of the\n# machine). Never all at one height, never "
                 "in one plane.")
    stations = "\n".join(f'[[stations]]\nid = "S{k + 1}"\nposition = {_vec(p)}\n'
                         for k, p in enumerate(positions))
    offsets = "\n".join(f'[[offsets]]\nname = "T{k + 1}"\nt = {_vec(t)}\n' for k, t in
                        enumerate([(0.0, 0.0, -d), (d, 0.0, -d), (0.0, d, -d)]))
    m = MeasureSettings()
    return f"""\
# volmap plan for {" ".join(machine.name.split())!r}, written by `volmap plan new`
# (format: docs/plan-format.md). A starter: 3 planes × 12 points on a rectangle perimeter
# inside the travel, three reflector offsets, five rough tracker stations. Adapt it, then run
# `volmap plan check` on it.
# Lengths in mm (machine coordinates), times in s.

machine = {_quote(machine_ref)}     # relative to this plan

[grid]
pattern = "perimeter"    # or "rectangular" (x, y, nx, ny), "line", "list"
planes = {{ count = 3, from = {_toml_float(z_top)}, to = {_toml_float(z_low)} }}
x = {_vec([x0, x1])}
y = {_vec([y0, y1])}
points = 12              # per plane, counter-clockwise from (x[0], y[0]), corners included

# Reflector offsets (reflector = commanded + t): set them to the real mounts. Three
# non-collinear offsets let the error map separate all 21 components.
{offsets}
{where}
{stations}
[measure]
samples = {m.samples}
sample_s = {_toml_float(m.sample_s)}
settle_s = {_toml_float(m.settle_s)}
repeats = {m.repeats}
approach = "{m.approach}"       # or "positive" / "negative" from approach_mm away
approach_mm = {_toml_float(m.approach_mm)}
std_limit_mm = {_toml_float(m.std_limit_mm)}
# instrument 1σ = sigma_offset_mm + sigma_ppm · 1e-6 · range (mm)
sigma_offset_mm = {m.sigma_offset_mm!r}
sigma_ppm = {_toml_float(m.sigma_ppm)}
distance = "{m.distance}"
"""


def _quote(text: str) -> str:
    """A TOML basic string."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
