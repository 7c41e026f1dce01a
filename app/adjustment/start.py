"""Start values for the stations: linear self-calibration of seed 000 (eq. 7-13).

With the points held at their nominal coordinates, eq. 7 squared is linear in the station position
(X, Y, Z), the dead path d and a = X^2 + Y^2 + Z^2 - d^2:

    x^2 + y^2 + z^2 - l^2 = 2 x X + 2 y Y + 2 z Z + 2 l d - a

and eq. 9-13 are the normal equations of this linear least-squares problem. A station with several
dead-path segments shares (X, Y, Z) and has its own (d, a) per segment.
"""

from __future__ import annotations

import numpy as np

from .model import State
from .network import DISTANCE, HZ, VT, Network, NetworkError


def self_calibrate(net: Network) -> State:
    """Station positions and dead paths from the linear model of eq. 9-13.

    Returns
    -------
    State
        Points at nominal, stations and dead paths from the linear solution, mm.

    Raises
    ------
    NetworkError
        If a station's linear system is rank deficient (e.g. all its points in one plane).
    """
    stations = np.zeros((net.n_stations, 3))
    dead_path = np.zeros(net.n_segments)
    centre = net.nominal.mean(axis=0)
    distance = np.flatnonzero(net.obs_kind == DISTANCE)
    by_station = distance[np.argsort(net.obs_station[distance], kind="stable")]
    bounds = np.searchsorted(net.obs_station[by_station], np.arange(net.n_stations + 1))
    with np.errstate(all="ignore"):  # overflow and 0/0 are caught as non-finite values below
        for k in range(net.n_stations):
            _start_station(net, k, by_station[bounds[k]: bounds[k + 1]], centre, stations,
                           dead_path)
    state = State(points=net.nominal.copy(), stations=stations, dead_path=dead_path)
    for k in np.flatnonzero(net.station_angles):
        state.orientation[k] = _orientation(net, state, k)
    return state


def _start_station(net: Network, k: int, rows: np.ndarray, centre: np.ndarray,
                   stations: np.ndarray, dead_path: np.ndarray) -> None:
    """Eq. 9-13 for station k (its distance rows): fills ``stations[k]`` and its segments'
    ``dead_path``."""
    station_id = net.station_ids[k]
    # the segments of its distance readings: a segment of angles alone has no dead path to
    # start (absolute distances; with relative ones checks.check_counts refuses it)
    segments = np.unique(net.obs_segment[rows])
    p = net.nominal[net.obs_point[rows]] - centre  # centred for conditioning
    ell = net.observed_geometric[rows]
    column = np.searchsorted(segments, net.obs_segment[rows])
    n_seg = len(segments)
    design = np.zeros((len(rows), 3 + 2 * n_seg if net.relative else 3 + n_seg))
    design[:, :3] = 2.0 * p
    if net.relative:
        design[np.arange(len(rows)), 3 + 2 * column] = 2.0 * ell  # d_g
        design[np.arange(len(rows)), 4 + 2 * column] = -1.0  # a_g
    else:
        design[np.arange(len(rows)), 3 + column] = -1.0  # a_g = X^2 + Y^2 + Z^2
    _check_plausible(net, k, rows, column)
    rhs = np.einsum("ij,ij->i", p, p) - ell**2
    scale = np.linalg.norm(design, axis=0)
    scale[scale == 0] = 1.0  # an all-zero column (every reading 0): rank deficient below
    try:
        if not (np.all(np.isfinite(design)) and np.all(np.isfinite(rhs))):
            raise np.linalg.LinAlgError("overflow")
        solution, _, rank, _ = np.linalg.lstsq(design / scale, rhs, rcond=1e-10)
    except np.linalg.LinAlgError:
        worst = rows[int(np.argmax(np.abs(ell)))]
        raise NetworkError(
            f"station {station_id}: the readings cannot be fitted (eq. 9-13 overflow); "
            f"implausible reading {net.observed[worst]:.6g} mm", observation=int(worst),
            column="distance") from None
    solution = solution / scale
    if rank < design.shape[1]:
        spread = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
        if spread[-1] < 1e-3 * spread[0] or not net.relative:
            raise NetworkError(
                f"station {station_id}: the linear self-calibration (eq. 9-13) is rank "
                f"deficient (rank {rank} of {design.shape[1]}); the points it sees do not "
                "span 3D space")
        # every segment in one plane (re-homed at a plane change): eq. 9-13 lose the
        # height of the station in each segment's a_g; the distances still fix it
        solution = _nonlinear_start(p, ell, column, n_seg, solution)
    stations[k] = solution[:3] + centre
    if net.relative:
        dead_path[segments] = solution[3::2]
    _check_fit(net, k, rows, stations[k], dead_path)


def _check_plausible(net: Network, k: int, rows: np.ndarray, column: np.ndarray) -> None:
    """Two readings of one segment differ by at most the distance of their points (triangle
    inequality), so a reading further than the points' extent from the segment's median is a
    gross blunder (a typo, a unit slip) that would wreck the linear start values."""
    extent = float(np.linalg.norm(np.ptp(net.nominal, axis=0))) + 50.0
    ell = net.observed[rows]
    for c in np.unique(column):
        mine = column == c
        off = np.abs(ell[mine] - np.median(ell[mine]))
        worst = int(np.argmax(off))
        if off[worst] > extent:
            j = int(rows[mine][worst])
            raise NetworkError(
                f"station {net.station_ids[k]}: the reading {net.observed[j]:.6g} mm of point "
                f"{net.point_ids[net.obs_point[j]]} differs from the segment's median reading by "
                f"{off[worst]:.4g} mm, more than the points' extent ({extent:.0f} mm): a blunder",
                observation=j, column="distance")


def _nonlinear_start(p: np.ndarray, ell: np.ndarray, column: np.ndarray, n_seg: int,
                     linear: np.ndarray) -> np.ndarray:
    """Station start by nonlinear least squares on eq. 8 (points fixed at nominal), from the
    positions on the line of linear solutions where a_g = X² + Y² + Z² − d_g² holds. Returns
    [X, Y, Z, d_1, a_1, ...].

    Eq. 9-13 are rank deficient here because every segment's points lie in a plane and the
    planes are parallel: with n their common normal (the least-spread direction of the points
    centred per segment, spread 0 along it) and c_g = p·n on segment g's plane, the move
    X → X + τ n, a_g → a_g + 2 c_g τ leaves every row of the linear system unchanged. The
    minimum-norm solution ``linear`` is one point of that line, at a height along n that has
    nothing to do with the station (measured: 888 to 17165 mm off the planes). The station is
    where the definition of a_g holds again: for each segment

        τ² + 2 τ (X·n − c_g) + X·X − d_g² − a_g = 0,

    whose roots are the station and its mirror image through plane g (a segment's readings fix
    the station's distance to its plane, not the side). Every root of every segment (the foot
    on plane g where noise leaves none) starts a Levenberg-Marquardt fit of eq. 8, with the
    linear dead paths, which do not move along the line; the best fit is kept."""
    from scipy.optimize import least_squares

    in_planes = p.copy()
    for g in range(n_seg):
        in_planes[column == g] -= p[column == g].mean(axis=0)
    _, _, vt = np.linalg.svd(in_planes)
    normal = vt[-1]
    station, dead, a = linear[:3], linear[3::2], linear[4::2]

    def residual(x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p - x[:3], axis=1) - x[3 + column] - ell

    best = None
    for g in range(n_seg):
        b = float(station @ normal) - float(np.mean(p[column == g] @ normal))
        disc = b * b - (float(station @ station) - dead[g] ** 2 - a[g])
        for tau in ([-b - np.sqrt(disc), -b + np.sqrt(disc)] if disc > 0 else [-b]):
            fit = least_squares(residual, np.concatenate([station + tau * normal, dead]),
                                method="lm")
            if best is None or fit.cost < best.cost:
                best = fit
    out = np.zeros(3 + 2 * n_seg)
    out[:3] = best.x[:3]
    out[3::2] = best.x[3:]
    return out


START_MISFIT_MM = 10.0
"""A reading further than this from the sphere the station's readings fit is refused (machine
errors are well below a millimetre; Baarda's test handles the blunders below this)."""


def _check_fit(net: Network, k: int, rows: np.ndarray, station: np.ndarray,
               dead_path: np.ndarray) -> None:
    """Refuse a station whose readings do not fit one position: a blunder too large for the
    adjustment (a typo, a wrong station or point id), named by its observation."""
    computed = np.linalg.norm(net.nominal[net.obs_point[rows]] - station, axis=1)
    if net.relative:
        computed = computed - dead_path[net.obs_segment[rows]]
    misfit = np.abs(computed - net.observed_geometric[rows])
    worst = int(np.argmax(misfit))
    if not np.isfinite(misfit[worst]) or misfit[worst] > START_MISFIT_MM:
        j = int(rows[worst])
        raise NetworkError(
            f"station {net.station_ids[k]}: the reading {net.observed[j]:.6g} mm of point "
            f"{net.point_ids[net.obs_point[j]]} is {misfit[worst]:.4g} mm off the sphere the "
            "station's readings fit (eq. 9-13): a blunder, or a wrong station or point id",
            observation=j, column="distance")


def _orientation(net: Network, state: State, k: int) -> np.ndarray:
    """Rotation tracker frame -> network frame of station k from its polar coordinates.

    The best-fit rigid transform (Kabsch, via scipy's align_vectors) of the points' tracker-frame
    coordinates x = r (sin vt cos hz, sin vt sin hz, cos vt) onto their nominal positions, with
    r = l + d from the linear self-calibration for relative distances.
    """
    from scipy.spatial.transform import Rotation
    rows = np.flatnonzero(net.obs_station == k)
    key = net.obs_segment[rows].astype(np.int64) * net.n_points + net.obs_point[rows]
    by_kind = {}
    for kind in (DISTANCE, HZ, VT):
        sel = rows[net.obs_kind[rows] == kind]
        by_kind[kind] = dict(zip(key[net.obs_kind[rows] == kind].tolist(), sel.tolist(),
                                 strict=True))
    common = sorted(set(by_kind[DISTANCE]) & set(by_kind[HZ]) & set(by_kind[VT]))
    if len(common) < 3:
        raise NetworkError(
            f"station {net.station_ids[k]} observes angles but has fewer than 3 points with a "
            "distance and both angles: its orientation cannot be started"
        )
    d, hz, vt = (np.array([by_kind[kind][c] for c in common]) for kind in (DISTANCE, HZ, VT))
    r = net.observed_geometric[d] + (state.dead_path[net.obs_segment[d]] if net.relative else 0.0)
    local = r[:, None] * np.column_stack([
        np.sin(net.observed[vt]) * np.cos(net.observed[hz]),
        np.sin(net.observed[vt]) * np.sin(net.observed[hz]),
        np.cos(net.observed[vt]),
    ])
    target = net.nominal[net.obs_point[d]]
    rotation, _ = Rotation.align_vectors(target - target.mean(axis=0),
                                         local - local.mean(axis=0))
    return rotation.as_matrix()
