"""Refuse networks that cannot be adjusted, and name the reason (counts, weak geometry)."""

from __future__ import annotations

import numpy as np

from .model import State
from .network import DATUM_DEFECT, DISTANCE, Network, NetworkError

RANK_TOLERANCE = 1e-10
"""Eigenvalues of the scaled station system below this times the largest count as zero."""
# Stations in one plane (session 10): why 4 or 5 are refused and 6 solved. No count is special
# in the code (the rank test, station_rank_defect, decides); the maths behind what it finds:
# with the stations in the plane Z = 0, |p - S|^2 = w - 2 (x X + y Y) + X^2 + Y^2, where
# w = x^2 + y^2 + z^2 is free per point (z = sqrt(w - x^2 - y^2)). An in-plane affine change
# of the stations, its inverse transpose on the points' (x, y) and a new w per point keep
# every distance when a quadric |B X + s|^2 - |X|^2 + (linear terms) vanishes at every
# station. Those are conics: 6 coefficients, one condition per station, so m coplanar
# stations in general position leave 6 - m first-order flexes (4: 2, 5: 1) and 6 or more none
# -- determined but weak (FLAT_LAYOUT_RATIO warns; the covariance says how weak: on the
# 16-point test network 6 stations at one height give max u 23 µm against 0.7 µm with the
# heights spread, a 150-draw Monte Carlo within 5 % of it) -- while stations on one conic (a
# circle or an ellipse) leave one whatever their number. Dead paths add none. Checked against
# the Jacobian's null space in tests/test_coplanar_rule.py.
FLAT_LAYOUT_RATIO = 0.1
"""A solved distance-only network warns when its stations' flatness (smallest / largest singular
value of the centred station positions) is below this: the point uncertainty then grows about
as 1 / flatness (seed 000 layout: flatness 0.19, max u 1.5 µm; 0.05: 3.2 µm; 0.0005, a 0.5 mm
height spread: 290 µm). The adjusted stations are known to µm, so the decision is deterministic:
no layout above the ratio warns (a 0 false-alarm rate, tests/test_cli_solve.py)."""


def min_points_per_station(relative: bool) -> int:
    """5 unknowns (X, Y, Z, d, a) in eq. 9-13 for relative distances, 4 for absolute."""
    return 5 if relative else 4


def check_counts(net: Network) -> None:
    """Observation counts: per point, per station, per segment, and for the whole network."""
    stations_per_point = _distinct_counts(net.obs_point, net.obs_station, net.n_points)
    angles_per_point = np.bincount(net.obs_point[net.obs_kind != DISTANCE],
                                   minlength=net.n_points)
    few = np.flatnonzero((stations_per_point < 3) & (angles_per_point == 0))
    if len(few):
        i = few[0]
        left = "" if stations_per_point[i] else (" (none left: its readings are on dead-path "
                                                  "segments of a single reading, left out)")
        raise NetworkError(
            f"point {net.point_ids[i]} is seen from {stations_per_point[i]} station(s){left}; "
            f"a point needs at least 3 ({len(few)} point(s) affected)",
            observation=_first(net.obs_point, i), column="point",
        )
    need = min_points_per_station(net.relative)
    points_per_station = _distinct_counts(net.obs_station, net.obs_point, net.n_stations)
    for k, count in enumerate(points_per_station):
        if count < need:
            kind = "relative" if net.relative else "absolute"
            left = "" if count else (" (none left: a dead-path segment of a single reading "
                                     "carries no information, a point seen from too few "
                                     "stations has no position: both are left out)")
            raise NetworkError(
                f"station {net.station_ids[k]} sees {count} point(s){left}; a station with "
                f"{kind} distances needs at least {need}",
                observation=_first(net.obs_station, k), column="station",
            )
    check_distances(net)
    if net.relative:
        per_segment = np.bincount(net.obs_segment, minlength=net.n_segments)
        for g in np.flatnonzero(per_segment < 2):
            raise NetworkError(
                f"segment {net.segment_ids[g]} has {per_segment[g]} observation; its dead path "
                "would absorb it (a segment needs at least 2)",
                observation=_first(net.obs_segment, g), column="segment",
            )
    unknowns = net.n_unknowns - DATUM_DEFECT
    if net.n_observations < unknowns:
        m, n, s = net.n_stations, net.n_points, net.n_segments
        if net.n_oriented:
            formula = (f"3n + 3m + 3·{net.n_oriented} oriented" + (f" + {s} dead paths"
                       if net.relative else "") + f" - 6 = {unknowns}")
            rule = "every observation counts: distances and angles"
        elif net.relative:
            formula = f"3n + 3m + s - 6 = 3·{n} + 3·{m} + {s} - 6 = {unknowns}"
            rule = "m·n >= 3n + 4m - 6 with one segment per station"
        else:
            formula = f"3n + 3m - 6 = 3·{n} + 3·{m} - 6 = {unknowns}"
            rule = "m·n >= 3n + 3m - 6"
        raise NetworkError(
            f"network cannot be solved: {net.n_observations} observations from {m} stations to "
            f"{n} points, but {formula} unknowns ({rule})"
        )


def check_distances(net: Network) -> None:
    """Every station, and with relative distances every dead-path segment, has a distance
    reading (the network solve and the direct map alike).

    Raises
    ------
    NetworkError
        A station of angles alone (eq. 9-13 start a station from its distances), or a segment
        of angles alone with relative distances: its dead path enters no observation, a rank
        defect beyond the datum that no geometry removes. With absolute distances a segment
        of angles alone is adjusted (no dead path).
    """
    distances = np.bincount(net.obs_station[net.obs_kind == DISTANCE], minlength=net.n_stations)
    for k in np.flatnonzero(distances == 0):
        raise NetworkError(
            f"station {net.station_ids[k]} has no distance reading, only angles: a station "
            "needs distances (its start values, eq. 9-13, are made of them)",
            observation=_first(net.obs_station, k), column="station")
    if not net.relative:
        return
    per_distance = np.bincount(net.obs_segment[net.obs_kind == DISTANCE],
                               minlength=net.n_segments)
    per_reading = np.bincount(net.obs_segment, minlength=net.n_segments)
    for g in np.flatnonzero((per_distance == 0) & (per_reading > 0)):  # none at all: below
        raise NetworkError(
            f"segment {net.segment_ids[g]} (station {net.station_ids[net.segment_station[g]]}) "
            "has angles but no distance reading: its dead path is determined by nothing; put "
            "its angles on a segment of the same station that has distances, or leave them "
            "out", observation=_first(net.obs_segment, g), column="segment")


def _first(key: np.ndarray, value: int) -> int | None:
    """Index of the first observation with ``key == value``; None if there is none (e.g. a
    station whose only segment was left out for having a single reading)."""
    found = np.flatnonzero(key == value)
    return int(found[0]) if len(found) else None


def _distinct_counts(key: np.ndarray, value: np.ndarray, size: int) -> np.ndarray:
    """How many distinct values are seen with every key (e.g. the stations of every point)."""
    width = int(value.max(initial=0)) + 1
    seen = np.bincount(key.astype(np.int64) * width + value, minlength=size * width)
    return np.count_nonzero(seen.reshape(size, width), axis=1)


def station_rank_defect(R_ss: np.ndarray, N_ss: np.ndarray, tolerance: float = RANK_TOLERANCE
                        ) -> tuple[int, np.ndarray, float]:
    """Rank defect of the (point-eliminated) station system and its null vectors.

    R_ss is scaled by the diagonal of the station normal matrix before elimination (N_ss), so
    its eigenvalues say which share of a station unknown's own information survives the
    elimination of the points: ~0 for the datum and for weak geometry, O(0.01-1) otherwise.
    This stays meaningful when everything is datum (one tracker with angles: R_ss ~ 0).

    Returns
    -------
    defect : int
        Number of zero eigenvalues (below ``tolerance`` times the largest, at least 1), at
        least the datum's 6 where q >= 6.
    null : ndarray, shape (q, defect)
        Their eigenvectors (scaled back).
    condition : float
        sqrt(max/min) over the non-zero eigenvalues: the condition number of the station part.
    """
    d = np.sqrt(np.maximum(np.diag(N_ss), 1e-300))
    eig, vec = np.linalg.eigh(R_ss / np.outer(d, d))
    zero = eig < tolerance * max(float(eig.max()), 1.0)
    zero[: min(DATUM_DEFECT, len(eig))] = True  # the datum is there whatever rounding says
    nonzero = eig[~zero]
    condition = float(np.sqrt(nonzero.max() / nonzero.min())) if len(nonzero) else float("inf")
    return int(zero.sum()), vec[:, zero] / d[:, None], condition


def flat_layout_warning(net: Network, state: State, u_max: float) -> list[str]:
    """A warning for nearly coplanar stations of a distance-only network (see
    :data:`FLAT_LAYOUT_RATIO`); none with 3 stations or fewer, or with oriented stations (their
    angles fix what the layout does not)."""
    if net.n_stations < 4 or net.n_oriented:
        return []
    centred = state.stations - state.stations.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    flatness = s[-1] / s[0] if s[0] > 0 else 0.0
    if flatness >= FLAT_LAYOUT_RATIO:
        return []
    # 4 or 5 stations: a rank defect in the plane itself (the comment on stations in one
    # plane, above), approached as 1 / flatness; 6 or more are determined in the plane, by
    # how far they are from one conic
    grows = ("grows as 1 / flatness" if net.n_stations < 6 else
             "grows as they near the plane (6 or more in one plane stay determined, weakly, "
             "while not on one circle or ellipse)")
    return [f"weak layout: the {net.n_stations} stations ({', '.join(net.station_ids)}) lie "
            f"nearly in one plane (flatness {flatness:.2g} < {FLAT_LAYOUT_RATIO:g}, out-of-plane "
            f"spread {s[-1] / np.sqrt(net.n_stations):.3g} mm): the point uncertainty {grows} "
            f"(max u = {u_max * 1e3:.1f} µm); move at least one station out of that plane"]


CONIC_RTOL = 1e-4
"""The stations' conic matrix (:func:`on_one_conic`) is singular below this times its largest
singular value (positions scaled to about the unit disc). Measured at the adjusted stations of
the refused test networks: 5e-7 … 2e-6 for 6, 8 and 10 stations on a circle (the iterate
leaves them a few µm off it); 1.3e-2 for the 6 stations at one height that are solved."""


def on_one_conic(stations: np.ndarray) -> bool:
    """True when 6 or more stations (nearly in one plane) lie on one conic of that plane: the
    matrix of [u^2, uv, v^2, u, v, 1] over their in-plane coordinates (u, v), scaled, is
    rank deficient (the comment on stations in one plane above)."""
    if len(stations) < 6:
        return False
    centred = stations - stations.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    uv = centred @ vt[:2].T / max(float(sv[0]), 1e-300) * np.sqrt(len(stations))
    u, v = uv[:, 0], uv[:, 1]
    s = np.linalg.svd(np.column_stack([u * u, u * v, v * v, u, v, np.ones_like(u)]),
                      compute_uv=False)
    return bool(s[-1] < CONIC_RTOL * s[0])


def failure_cause(net: Network, state: State, failure: str) -> str:
    """Explain a failed iteration: name nearly coplanar stations as the cause when they are."""
    if net.n_stations >= 3:
        centred = state.stations - state.stations.mean(axis=0)
        s = np.linalg.svd(centred, compute_uv=False)
        if s[-1] < 1e-2 * s[0]:
            names = ", ".join(net.station_ids)
            return (f"degenerate layout: the {net.n_stations} stations ({names})"
                    f" lie nearly in one plane (out-of-plane spread "
                    f"{s[-1] / np.sqrt(net.n_stations):.2f} mm), so {failure}; move at least one "
                    "station out of that plane")
    return failure


BALANCED_TOLERANCE = 1e-6
"""A rank defect is blamed on the weights only when the same system with balanced weights has
no eigenvalue beyond the datum's below this (10⁴ above :data:`RANK_TOLERANCE`): a layout near a
degenerate one is not called fine (4 stations in one plane: 3.2e-10 weighted, 3.7e-10
balanced; the seed 001 panel: 1.4e-2 balanced, 4e-12 weighted with 1e-7 arcsec angles)."""

WEIGHT_SPAN = 1.0 / np.sqrt(RANK_TOLERANCE)
"""Sigmas (mm across, for angles) that differ by more than about this factor give weights
(1/σ²) further apart than 1 / :data:`RANK_TOLERANCE`: what the smaller weight alone determines
is then lost in rounding (measured on the seed 001 panel, 4 trackers with angles, median range
4.6 m, distances 7.7e-4 mm: angles of 1e-6 arcsec, 2.2e-8 mm across, solved, a ratio of 3.6e4;
1e-7 arcsec refused, 3.6e5)."""


def describe_weighting(net: Network, state: State, sigma: np.ndarray) -> str:
    """Name the weights as the cause of a rank defect the layout does not have (the caller
    found the network determined with balanced weights). ``sigma``: every observation's
    1-sigma (mm, rad for angles)."""
    r = np.sqrt(np.sum((state.points[net.obs_point] - state.stations[net.obs_station]) ** 2,
                       axis=1))
    distance = net.obs_kind == DISTANCE
    head = ("the weights make the normal matrix ill-conditioned (the station layout is fine: it "
            "determines the network with balanced weights): ")
    tail = (f"bring them within a factor of about {_power(WEIGHT_SPAN)} of each other (their "
            f"weights 1/σ² within {_power(1 / RANK_TOLERANCE)})")
    sd = float(np.median(sigma[distance]))
    if not distance.all():
        sa = float(np.median(sigma[~distance] * r[~distance]))
        small, large = ("angles", "distances") if sa < sd else ("distances", "angles")
        lost = " (the network's scale)" if sa < sd else ""
        return (head + f"the angles' 1-sigma (--sigma-angle / --angle-weight: {sa:.2g} mm "
                f"across at the median range) is {max(sa, sd) / min(sa, sd):.2g} times "
                f"{'smaller' if sa < sd else 'larger'} than the distances' (--sigma-offset, "
                f"--sigma-ppm / --range-weight: {sd:.2g} mm, median), so the {small} outweigh "
                f"the {large} {(max(sa, sd) / min(sa, sd)) ** 2:.2g} times and what only the "
                f"{large} fix{lost} is lost in rounding; {tail}")
    per_station = np.array([np.median(sigma[distance & (net.obs_station == k)])
                            for k in range(net.n_stations)])
    lo, hi = int(np.argmin(per_station)), int(np.argmax(per_station))
    span = per_station[hi] / per_station[lo]
    return (head + f"the distance 1-sigmas span a factor of {span:.2g} "
            f"from station {net.station_ids[lo]} ({per_station[lo]:.2g} mm) to station "
            f"{net.station_ids[hi]} ({per_station[hi]:.2g} mm; --instruments, --sigma-offset, "
            f"--sigma-ppm); {tail}")


def _power(x: float) -> str:
    """A power of ten as ``1e5``."""
    return f"{x:.0e}".replace("e+0", "e").replace("e+", "e")


def describe_weak_geometry(net: Network, state: State, defect: int) -> str:
    """Name the weak geometry behind a rank defect beyond the datum."""
    extra = defect - DATUM_DEFECT
    stations = state.stations
    centred = stations - stations.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    names = ", ".join(net.station_ids)
    if len(stations) >= 3 and s[-1] < 1e-3 * s[0]:
        spread = s[-1] / np.sqrt(len(stations))
        heights = np.ptp(stations[:, 2])
        where = "all at one height" if heights < 1e-3 * s[0] else "in one plane"
        m = len(stations)
        why = (f"{m} stations in one plane leave {6 - m} direction(s) undetermined"
               if m < 6 else f"{m} stations in one plane on one conic (a circle or an ellipse "
               "through all of them) leave 1 undetermined" if on_one_conic(stations) else
               f"{m} stations in one plane")
        return (
            f"degenerate layout: the {m} stations ({names}) are {where} "
            f"(out-of-plane spread {spread:.3f} mm): {extra} rank defect(s) beyond the "
            f"{DATUM_DEFECT} of the datum ({why}); move at least one station out of that "
            "plane"
        )
    return (
        f"degenerate layout: {extra} rank defect(s) beyond the {DATUM_DEFECT} of the datum; the "
        f"station geometry ({names}) does not determine the network"
    )
