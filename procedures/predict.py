"""What ``volmap plan check`` reports: stops, duration, solvability, predicted uncertainty.

Duration model (machine time of one run; docs/plan-format.md):

    duration = Σ_moves L / feed + stops · (settle_s + samples · sample_s)

with L the straight path length of every move (via the pre-position of a one-directional
approach), the machine starting at the kinematic reference position and staying where it is
between offsets and stations. Acceleration, controller overhead, re-measures, placing the
tracker, homing and changing the reflector are not included (they are counted instead).

Predicted uncertainty: noise-free distances from the rough station positions to the nominal
points, read as the run reads them (:func:`procedures.calibration.layout`: every station sees
every point once per repeat pass, a new dead-path segment at every home, i.e. one per station
and reflector offset), are adjusted with the plan's instrument σ; the adjustment then converges
at the nominal coordinates, and its a-priori point covariance is the uncertainty a run with that
layout would have (samples are not counted as independent geometry).

Predicted map uncertainty with the stated Type B terms (review 2, finding 6): the noise-free
map is re-solved exactly as ``volmap map`` re-solves the measured one — the tracker's scale
(``[tracker] scale_u_ppm``: distances × (1 + 1 ppm), app/errormap/scale.py), the scales'
expansion (``[conditions]`` with the machine file's ``[thermal]``: each axis' commanded
coordinates × (1 + 1 ppm), app/errormap/thermal.py) — and the reflector centring
(``[[offsets]] centring_u_um``) is added to the points' covariance before the fit, so the
predicted map's covariance is C_A + Σ C_B as the map's is (:func:`predict_map`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from app.adjustment import DATUM_DEFECT, Network, NetworkError, SolveOptions, adjust
from app.adjustment.checks import FLAT_LAYOUT_RATIO, check_counts
from procedures.calibration import Layout, layout
from procedures.plan import Plan
from procedures.predict_type_b import map_with_type_b, stated_type_b

COPLANAR_RATIO = FLAT_LAYOUT_RATIO
"""Warn when the stations' smallest centred singular value is below this times the largest (the
same ratio as the solver's weak-layout warning)."""
HEIGHT_RATIO = 0.1
"""Warn when the station height spread is below this times their horizontal extent."""
TUR = 4.0
"""Test uncertainty ratio: the expanded U (k = 2) should be at most the tolerance / TUR."""
MAX_STATIONS = 50


@dataclass(frozen=True)
class Duration:
    """Estimated machine time of one run, s (and the path length, mm)."""

    move_s: float
    settle_s: float
    measure_s: float
    path_mm: float

    @property
    def total_s(self) -> float:
        return self.move_s + self.settle_s + self.measure_s


@dataclass(frozen=True)
class Solvability:
    """The observation count against the unknowns (app.adjustment.checks)."""

    solvable: bool
    observations: int
    unknowns: int
    stations: int
    min_stations: int | None
    message: str
    segments: int = 0
    redundancy: int = 0


@dataclass(frozen=True)
class Prediction:
    """Predicted 1σ point uncertainty at nominal.

    Attributes
    ----------
    point_ids : list of str
    u : ndarray, shape (n, 4)
        (ux, uy, uz, u = sqrt(trace)) per point, mm.
    condition_number : float
        Of the station part of the adjustment.
    """

    point_ids: list[str]
    u: np.ndarray
    condition_number: float

    @property
    def u_max(self) -> float:
        return float(self.u[:, 3].max())

    @property
    def u_median(self) -> float:
        return float(np.median(self.u[:, 3]))

    def to_dict(self) -> dict[str, Any]:
        i = int(np.argmax(self.u[:, 3]))
        return {"u_max_mm": self.u_max, "u_median_mm": self.u_median,
                "u_max_point": self.point_ids[i],
                "condition_number": self.condition_number,
                "points": [{"point": p, "ux_mm": float(a), "uy_mm": float(b), "uz_mm": float(c),
                            "u_mm": float(d)}
                           for p, (a, b, c, d) in zip(self.point_ids, self.u.tolist(),
                                                      strict=True)]}


MAP_DEGREE = 4
"""The --degree of ``volmap map`` assumed for the predicted map uncertainty (its default)."""


@dataclass(frozen=True)
class MapPrediction:
    """Predicted uncertainty of the error map identified one way (docs/errormap.md).

    Attributes
    ----------
    method : {"two-step", "direct"}
        ``volmap map`` or ``volmap map --direct``.
    solvable : bool
    message : str
        Why not, when not solvable.
    volumetric_u_max_mm : float or None
        Largest 1σ of the modelled volumetric error vector over the planned points, mm.
    squareness_u_rad : dict or None
        1σ of EC0Y, EB0Z, EA0Z, rad.
    fixed : int
        Parameters the rank analysis fixes to zero.
    verdict_u_mm : float or None
        The verdict's u (docs/reports.md "The verdict"): the largest 1σ of the volumetric error
        at tool offset 0 over the measured region (the plan's commanded positions' box, on the
        nodes of :func:`app.errormap.volumetric.region_axes`), in the worst direction,
        sqrt(λ_max(A C Aᵀ)), mm. The verdict's u of the volumetric max, u = sqrt(n̂ᵀ A C Aᵀ n̂)
        at the max with n̂ its direction, is at most this wherever the max falls.
    verdict_u_at_mm : list of float or None
        Where that largest u is, mm (commanded, tool offset 0).
    verdict_u_noise_mm : float or None
        The same from the instrument noise alone (the stated σ), mm; ``verdict_u_mm`` and the
        other u hold the stated Type B terms too
        (:class:`procedures.predict_type_b.TypeB`).
    undetermined : tuple of str
        Components and squareness terms the map of this plan will not determine (a truncation
        bias no u covers: :func:`app.errormap.assess.not_determined_terms`); the verdict on
        every figure resting on them is undecided (reports.data.undetermined_of).
    """

    method: str
    solvable: bool
    message: str = ""
    volumetric_u_max_mm: float | None = None
    squareness_u_rad: dict | None = None
    fixed: int = 0
    verdict_u_mm: float | None = None
    verdict_u_at_mm: list | None = None
    verdict_u_noise_mm: float | None = None
    undetermined: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"method": self.method, "solvable": self.solvable, "message": self.message,
                "volumetric_u_max_mm": self.volumetric_u_max_mm,
                "verdict_u_mm": self.verdict_u_mm, "verdict_u_at_mm": self.verdict_u_at_mm,
                "verdict_u_noise_mm": self.verdict_u_noise_mm,
                "squareness_u_rad": self.squareness_u_rad, "fixed": self.fixed,
                "undetermined": list(self.undetermined)}


@dataclass
class PlanCheck:
    """Everything ``volmap plan check`` reports; usable when there are no problems."""

    plan: Plan
    stops_per_station: int
    stations: int
    duration: Duration
    solvability: Solvability
    prediction: Prediction | None = None
    map_prediction: list[MapPrediction] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def usable(self) -> bool:
        return not self.problems

    @property
    def stops(self) -> int:
        return self.stops_per_station * self.stations

    def to_dict(self) -> dict[str, Any]:
        p, d, s = self.plan, self.duration, self.solvability
        return {
            "plan": str(p.path), "machine": str(p.machine_path), "usable": self.usable,
            "grid_points": len(p.grid.points), "offsets": [o.name for o in p.offsets],
            "points": len(p.grid.points) * len(p.offsets),
            "stations": self.stations, "station_ids": [st.id for st in p.stations],
            "repeats": p.measure.repeats, "stops_per_station": self.stops_per_station,
            "stops": self.stops, "duration_s": d.total_s,
            "duration": {"move_s": d.move_s, "settle_s": d.settle_s, "measure_s": d.measure_s,
                         "path_mm": d.path_mm, "feed_mm_s": p.machine.controller.feed},
            "solvable": s.solvable,
            "solvability": {"observations": s.observations, "unknowns": s.unknowns,
                            "datum_defect": DATUM_DEFECT, "redundancy": s.redundancy,
                            "segments": s.segments, "min_stations": s.min_stations,
                            "message": s.message},
            "predicted": None if self.prediction is None else self.prediction.to_dict(),
            "predicted_map": {"degree": MAP_DEGREE,
                              "methods": [m.to_dict() for m in self.map_prediction],
                              "type_b": stated_type_b(p).as_dict(p.machine)}
            if self.map_prediction else None,
            "warnings": list(self.warnings), "problems": list(self.problems),
        }


def estimate_duration(plan: Plan, stations: int) -> Duration:
    """Machine time of ``stations`` passes over :meth:`Plan.stops` (model: module docstring).

    Parameters
    ----------
    plan : Plan
    stations : int
        Number of stations (at least 1 is assumed).

    Returns
    -------
    Duration
        Seconds; the path in mm.
    """
    m = max(1, stations)
    stops = plan.stops()
    path: list[tuple[float, float, float]] = []
    for s in stops:
        if s.pre is not None:
            path.append(s.pre)
        path.append(s.target)
    xyz = np.array(path, dtype=float)
    within = float(np.linalg.norm(np.diff(xyz, axis=0), axis=1).sum())
    ref = np.array([plan.machine.reference[a] for a in ("X", "Y", "Z")])
    length = float(np.linalg.norm(xyz[0] - ref)) + m * within
    length += (m - 1) * float(np.linalg.norm(xyz[0] - xyz[-1]))
    n = m * len(stops)
    ms = plan.measure
    return Duration(length / plan.machine.controller.feed, n * ms.settle_s,
                    n * ms.samples * ms.sample_s, length)


def _network(lay: Layout, relative: bool, observed: np.ndarray | None = None) -> Network:
    """The run's readings (:func:`procedures.calibration.layout`) as a network."""
    return Network(lay.point_ids, lay.nominal, lay.station_ids, lay.segment_ids,
                   lay.segment_station, lay.obs_point, lay.obs_segment,
                   np.zeros(len(lay.obs_point)) if observed is None else observed,
                   relative=relative)


def _tiled(one: Layout, m: int) -> Layout:
    """The layout of ``m`` stations ``S1`` … from the one-station layout: every station of a
    run repeats the same messages (:func:`procedures.calibration.calibration`)."""
    ids = [f"S{k + 1}" for k in range(m)]
    s, n_obs = len(one.segment_ids), len(one.obs_point)
    base = one.station_ids[0]
    return Layout(one.point_ids, one.commanded, one.t, ids,
                  [sid + g[len(base):] for sid in ids for g in one.segment_ids],
                  np.repeat(np.arange(m), s), np.tile(one.obs_point, m),
                  (np.arange(m)[:, None] * s + one.obs_segment[None, :]).reshape(-1)
                  if n_obs else np.zeros(0, dtype=int))


def _one_station(plan: Plan) -> Layout:
    """The layout of one station ``S1`` (the plan's own stations set aside)."""
    return layout(replace(plan, stations=()), ["S1"])


def run_layout(plan: Plan) -> Layout:
    """The readings of a fault-free run of ``plan``: its stations, or the minimum number of
    stations ``S1`` … when it names none (3 if none would do)."""
    if plan.stations:
        return layout(plan)
    one = _one_station(plan)
    relative = plan.measure.distance == "relative"
    for m in range(3, MAX_STATIONS + 1):
        try:
            check_counts(_network(_tiled(one, m), relative))
        except NetworkError:
            continue
        return _tiled(one, m)
    return _tiled(one, 3)


def solvability(plan: Plan, lay: Layout | None = None) -> Solvability:
    """Count check of app.adjustment.checks on the readings the run makes: every station sees
    every point once per repeat, a new dead-path segment at every home (one per station and
    reflector offset; :func:`procedures.calibration.layout`).

    Counts as ``volmap solve`` does: unknowns 3n + 3m + s (relative distances; absolute
    3n + 3m), of which 6 are the datum defect; redundancy = observations − (unknowns − 6).

    Parameters
    ----------
    plan : Plan
        With no stations planned, the smallest number that would do is assumed and reported.
    lay : Layout, optional
        :func:`run_layout` of ``plan`` (computed when not given).
    """
    relative = plan.measure.distance == "relative"
    lay = lay if lay is not None else run_layout(plan)
    net = _network(lay, relative)
    m, n, s = net.n_stations, net.n_points, net.n_segments
    one = _one_station(plan)
    minimum = None
    for k in range(3, MAX_STATIONS + 1):
        try:
            check_counts(_network(_tiled(one, k), relative))
        except NetworkError:
            continue
        minimum = k
        break
    unknowns, observations = net.n_unknowns, net.n_observations
    redundancy = observations - (unknowns - DATUM_DEFECT)
    rule = "m·n >= 3n + 3m + s - 6" if relative else "m·n >= 3n + 3m - 6"
    counted = (f"{n} points, {m} stations" + (f", {s} dead-path segments" if relative else "")
               + f"; datum defect {DATUM_DEFECT}, redundancy {redundancy}")
    if not plan.stations and minimum is None:
        return Solvability(False, observations, unknowns, 0, None,
                           f"{n} points cannot be solved with up to {MAX_STATIONS} stations "
                           f"({rule})", s, redundancy)
    try:
        check_counts(net)
    except NetworkError as exc:
        return Solvability(False, observations, unknowns, m, minimum, str(exc), s, redundancy)
    assumed = "" if plan.stations else f" (no stations planned: {m} is the minimum)"
    return Solvability(True, observations, unknowns, m, minimum,
                       f"{observations} observations for {unknowns} unknowns ({counted}; "
                       f"{rule}){assumed}", s, redundancy)


def _noise_free(plan: Plan, lay: Layout) -> Network:
    """Distances from the rough stations to the nominal points, as the run reads them."""
    stations = np.array([s.position for s in plan.stations], dtype=float)
    where = stations[lay.segment_station[lay.obs_segment]]
    ranges = np.linalg.norm(lay.nominal[lay.obs_point] - where, axis=1)
    return _network(lay, plan.measure.distance == "relative", ranges)


def predict_uncertainty(plan: Plan, lay: Layout | None = None) -> Prediction:
    """Predicted 1σ uncertainty of every point at nominal (model: module docstring).

    Raises
    ------
    ValueError
        A station without a rough position.
    NetworkError
        The layout cannot be adjusted (count, degenerate geometry), as the adjustment says.
    """
    if not plan.stations_with_positions:
        raise ValueError("every station needs a rough position to predict the uncertainty")
    lay = lay if lay is not None else layout(plan)
    net = _noise_free(plan, lay)
    options = SolveOptions(sigma_offset=plan.measure.sigma_offset_mm,
                           sigma_ppm=plan.measure.sigma_ppm)
    try:
        result = adjust(net, options)
    except np.linalg.LinAlgError as exc:
        names = ", ".join(s.id for s in plan.stations)
        raise NetworkError(f"degenerate layout: the stations ({names}) do not determine the "
                           f"network ({exc})") from None
    return Prediction(list(lay.point_ids), result.point_uncertainty,
                      float(result.condition_number))


def predict_map(plan: Plan, degree: int = MAP_DEGREE,
                lay: Layout | None = None) -> list[MapPrediction]:
    """The error map's uncertainty both ways, two-step (``volmap map``) and direct
    (``volmap map --direct``), from the noise-free network of :func:`predict_uncertainty`,
    with the Type B terms the plan states (:func:`stated_type_b`) propagated as ``volmap map``
    propagates them (module docstring; the direct map has no point stage for the centring, as
    in ``volmap map --direct``).

    Where the two-step map is solvable both give the same u (to ~1e-5, tests); the direct map
    also solves plans the two-step map cannot (3 stations, for instance).
    """
    from app.errormap.model import AXES, SQUARENESS, Kinematics

    if not plan.stations_with_positions:
        raise ValueError("every station needs a rough position to predict the uncertainty")
    lay = lay if lay is not None else layout(plan)
    commanded, offset = lay.commanded, lay.t
    net = _noise_free(plan, lay)
    options = SolveOptions(sigma_offset=plan.measure.sigma_offset_mm,
                           sigma_ppm=plan.measure.sigma_ppm)
    machine = plan.machine
    kin = Kinematics(tuple(machine.tool_chain), tuple(machine.work_chain),
                     {a: tuple(machine.travel[a]) for a in AXES},
                     tuple(machine.reference[a] for a in AXES))
    type_b = stated_type_b(plan, offset)

    def described(method: str, noise, m) -> MapPrediction:
        u = float(np.linalg.norm(m.error_u(commanded, offset), axis=1).max())
        worst, at = verdict_u(m, commanded, dict(machine.pitch))
        alone = verdict_u(noise, commanded, dict(machine.pitch))[0]
        from app.errormap.assess import not_determined_terms

        return MapPrediction(method, True, "", u, {q: m.scalar(q)[1] for q in SQUARENESS},
                             len(m.fixed), worst, at, alone,
                             tuple(not_determined_terms(m, commanded)))

    out = []
    for method in ("two-step", "direct"):
        try:
            noise, m = map_with_type_b(method, kin, net, commanded, offset, degree, options,
                                        type_b)
            out.append(described(method, noise, m))
        except (NetworkError, np.linalg.LinAlgError) as exc:
            out.append(MapPrediction(method, False, str(exc)))
    return out


def verdict_u(m, commanded: np.ndarray, pitch: dict) -> tuple[float, list[float]]:
    """The largest 1σ of the modelled volumetric error at tool offset 0 in the measured region
    of ``commanded`` (n, 3) mm, in its worst direction, and where: (mm, [x, y, z] mm)
    (:func:`app.errormap.volumetric.largest_u`; the verdict's u of the volumetric max is at
    most this)."""
    from app.errormap.assess import measured_range
    from app.errormap.volumetric import largest_u

    return largest_u(m, pitch, measured_range(np.asarray(commanded, float)))


def station_warnings(plan: Plan) -> list[str]:
    """Weak station layouts the adjustment may still solve: nearly coplanar, all at about one
    height."""
    out: list[str] = []
    located = [s for s in plan.stations if s.position is not None]
    if len(located) >= 3:
        xyz = np.array([s.position for s in located], dtype=float)
        names = ", ".join(s.id for s in located)
        sv = np.linalg.svd(xyz - xyz.mean(axis=0), compute_uv=False)
        horizontal = float(np.ptp(xyz[:, :2], axis=0).max())
        height = float(np.ptp(xyz[:, 2]))
        if sv[0] > 0 and sv[-1] < COPLANAR_RATIO * sv[0]:
            out.append(f"stations {names} lie nearly in one plane (out-of-plane spread "
                       f"{sv[-1] / np.sqrt(len(located)):.1f} mm): the layout is weak; move at "
                       "least one station out of that plane")
        if height < HEIGHT_RATIO * horizontal:
            out.append(f"stations {names} are all at about one height (spread {height:.1f} mm): "
                       "place them at different heights")
    return out


TRACKER_CLEARANCE_MM = 50.0
"""Least horizontal distance of a station on a moving table from the planned tool and
reflector positions above it (``plan check`` warns closer)."""


def _under_the_tool(plan: Plan) -> list[str]:
    """Stations on a moving table (in its frame) that the spindle or a reflector comes over:
    within :data:`TRACKER_CLEARANCE_MM` of the X/Y footprint of the planned tool and reflector
    positions, and not below all of them."""
    points = plan.points()
    where = np.array([p.commanded for p in points] + [p.nominal for p in points], dtype=float)
    lo, hi = where.min(axis=0), where.max(axis=0)
    out = []
    for s in (s for s in plan.stations if s.position is not None):
        x, y, z = s.position  # type: ignore[misc]
        gap = max(lo[0] - x, x - hi[0], lo[1] - y, y - hi[1])
        if gap < TRACKER_CLEARANCE_MM and z > lo[2] - TRACKER_CLEARANCE_MM:
            out.append(f"station {s.id} [{x:g}, {y:g}, {z:g}] mm (on the table) is "
                       f"{max(gap, 0.0):.0f} mm from the X/Y footprint of the planned tool and "
                       f"reflector positions, less than {TRACKER_CLEARANCE_MM:g} mm: the "
                       "spindle or the reflector may hit the tracker")
    return out


def layout_warnings(plan: Plan) -> list[str]:
    """A station inside the travel; offsets that cannot separate the angular errors."""
    out: list[str] = []
    if plan.machine.work_chain:  # a moving table: the tracker rides on it, inside the travel
        out += _under_the_tool(plan)
    for s in (s for s in plan.stations if s.position is not None and
              not plan.machine.work_chain):
        if plan.machine.outside_travel(s.position) is None:  # type: ignore[arg-type]
            where = ", ".join(f"{v:g}" for v in s.position)  # type: ignore[union-attr]
            out.append(f"station {s.id} [{where}] mm lies inside the machine's travel: "
                       "check that the machine cannot hit the tracker")
    t = np.array([o.t for o in plan.offsets], dtype=float)
    separate = ": the error map cannot separate every angular error from straightness (use 3 " \
        "non-collinear reflector offsets)"
    if len(t) < 3:
        out.append(f"only {len(t)} reflector offset(s){separate}")
    elif np.linalg.matrix_rank(t[1:] - t[0], tol=1e-6) < 2:
        out.append(f"the reflector offsets ({', '.join(o.name for o in plan.offsets)}) are "
                   f"collinear{separate}")
    return out


def uncertainty_limit_mm(plan: Plan) -> tuple[float, str] | None:
    """The 1σ uncertainty the machine tolerances ask for, mm, and where it comes from.

    ``tolerances.uncertainty_max_um`` if given, else ``volumetric_max_um / (2 · TUR)`` (expanded
    U = 2u at most a quarter of the tolerance).
    """
    tol = plan.machine.tolerances
    if isinstance(tol.get("uncertainty_max_um"), float):
        return tol["uncertainty_max_um"] * 1e-3, "tolerances.uncertainty_max_um"
    if isinstance(tol.get("volumetric_max_um"), float):
        return (tol["volumetric_max_um"] * 1e-3 / (2.0 * TUR),
                f"tolerances.volumetric_max_um / {2 * TUR:g} (U = 2u <= tolerance / {TUR:g})")
    return None


def check_plan(plan: Plan) -> PlanCheck:
    """Counts, duration, solvability, predicted uncertainty, warnings and problems of a plan."""
    lay = run_layout(plan)
    solv = solvability(plan, lay)
    m = solv.stations or len(plan.stations)
    check = PlanCheck(plan, len(plan.stops()), m, estimate_duration(plan, m), solv)
    if not solv.solvable:
        check.problems.append(f"not solvable: {solv.message}")
    if not plan.stations:
        check.warnings.append(f"no stations planned: counts assume the minimum of {m} stations; "
                              "the uncertainty is not predicted")
    elif not plan.stations_with_positions:
        missing = ", ".join(s.id for s in plan.stations if s.position is None)
        check.warnings.append(f"stations without a rough position ({missing}): the uncertainty "
                              "is not predicted")
    check.warnings += layout_warnings(plan)
    weak = station_warnings(plan)
    if solv.solvable and plan.stations_with_positions:
        try:
            check.prediction = predict_uncertainty(plan, lay)
        except NetworkError as exc:
            check.problems.append(f"the planned stations cannot be adjusted: {exc}")
            weak = []  # the problem names the geometry
    check.warnings += weak
    if plan.stations_with_positions:
        check.map_prediction = predict_map(plan, lay=lay)
        two, direct = check.map_prediction
        if not two.solvable and direct.solvable:
            check.warnings.append(
                f"the two-step map cannot be made from this plan; volmap map --direct can "
                f"(predicted volumetric u max {direct.volumetric_u_max_mm * 1e3:.2f} µm at "
                f"degree {MAP_DEGREE})")
    used = next((m for m in check.map_prediction if m.solvable), None)
    if used is not None:
        warnings, problems = decidable(plan, used, stated_type_b(plan).included())
        check.warnings += warnings
        check.problems += problems
    return check


def _squareness_tolerance(name: str, tol: dict) -> tuple[float | None, str]:
    """A squareness tolerance, µrad, and its key, looked up as the verdict looks it up
    (reports.data.tolerance_for): ``<NAME>_urad``, a table ``squareness_urad = {NAME = …}``,
    then ``squareness_urad``."""
    def number(v):
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None
    if number(tol.get(f"{name}_urad")) is not None:
        return number(tol[f"{name}_urad"]), f"{name}_urad"
    group = tol.get("squareness_urad")
    if isinstance(group, dict) and number(group.get(name)) is not None:
        return number(group[name]), f"squareness_urad.{name}"
    return number(group), "squareness_urad" if number(group) is not None else ""


def decidable(plan: Plan, m: MapPrediction, type_b: list[str] | tuple = ()
              ) -> tuple[list[str], list[str]]:
    """Warnings and problems of the predicted map's u against the machine's tolerances.

    The u is the whole predicted u: the noise and the Type B terms the plan states (named in
    ``type_b``, words of :meth:`TypeB.included`), as the map will carry them (finding 6).

    The verdict decides by ISO 14253-1 with U = 2u (:func:`reports.decision.iso14253`):
    conformance is proven when value + U ≤ tolerance. The value (a volumetric max, a
    |squareness|) is ≥ 0, so when the predicted U exceeds the tolerance no map made from the
    plan can prove conformance, whatever the machine: a *problem* (exit status 1). The
    *uncertainty warning*: the predicted u exceeds ``tolerances.uncertainty_max_um`` (volumetric,
    if given), else the tolerance / (2 · TUR) (U at most a quarter of the tolerance).

    Quantities (the verdict's): the volumetric u at tool offset 0 in the measured region, in its
    worst direction (:attr:`MapPrediction.verdict_u_mm`), against ``volumetric_max_um``; each
    squareness u against its tolerance (``squareness_urad`` or ``<NAME>_urad``).

    Error rates: these are rules on the predicted u, not statistical tests of data. The map's
    u is never below the prediction (beyond its ~1 % linearization): its covariance is only
    ever scaled up (σ0², Birge) or added to (a rejected fit's lack of fit), so a *problem*
    ("cannot prove conformance") is not a false alarm; a plan passed as usable may still give
    a larger u when the data scatter more than the stated σ or the model does not fit.
    """
    tol = plan.machine.tolerances
    warnings: list[str] = []
    problems: list[str] = []
    deg = f"map at degree {MAP_DEGREE}"
    checks = []
    vol = tol.get("volumetric_max_um")
    limit = uncertainty_limit_mm(plan)
    if m.verdict_u_mm is not None and (limit is not None or isinstance(vol, float)):
        at = ", ".join(f"{v:g}" for v in m.verdict_u_at_mm or [])
        stated = f"; with the stated Type B terms: {', '.join(type_b)}" if type_b else ""
        checks.append(("volumetric u (tool offset 0, measured region, at " + at + " mm"
                       + stated + ")",
                       m.verdict_u_mm * 1e3, "µm", vol if isinstance(vol, float) else None,
                       "volumetric_max_um", limit[0] * 1e3 if limit else None,
                       limit[1] if limit else ""))
    for name, u in (m.squareness_u_rad or {}).items():
        t, key = _squareness_tolerance(name, tol)
        if t is not None:
            checks.append((f"{name} u", u * 1e6, "µrad", t, key, t / (2.0 * TUR),
                           f"{key} / {2 * TUR:g} (U = 2u <= tolerance / {TUR:g})"))
    if m.undetermined:  # review 3, finding 7: the verdict on what rests on them is undecided
        judged = ([k for k in ("volumetric_max_um", "volumetric_rms_um")
                   if isinstance(tol.get(k), int | float)]
                  + [n for n in m.undetermined if _squareness_tolerance(n, tol)[0] is not None])
        if judged:
            problems.append(
                f"the {deg} will not determine {', '.join(m.undetermined)} (orders the data "
                "cannot separate, fixed to 0: a truncation bias no U covers), so its verdict on "
                f"{', '.join(judged)} will be undecided whatever the machine; add a reflector "
                "offset not in line with the others, or more positions along the axes named")
    for what, u, unit, t, key, warn, why in checks:
        if t is not None and 2.0 * u > t:
            problems.append(f"predicted {what} = {u:.3g} {unit}: U = 2u = {2 * u:.3g} {unit} "
                            f"exceeds the tolerance {key} = {t:g} {unit}, so the {deg} cannot "
                            "prove conformance (undecided at best); measure a grid over more "
                            "of the travel, nearer the reference position")
        elif warn is not None and u > warn:
            warnings.append(f"predicted {what} = {u:.2f} {unit} exceeds {warn:.2f} {unit} from "
                            f"{why}")
    return warnings, problems
