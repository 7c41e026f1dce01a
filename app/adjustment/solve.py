"""Gauss-Newton adjustment of a multilateration network, with a result that reports its health."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits

from . import checks, sparse, svd
from .layout import Layout
from .model import State, linearize, ranges, rigid_motion_basis, sigma_model
from .network import DATUM_DEFECT, DISTANCE, Network, NetworkError
from .rejection import reject_blunders
from .start import self_calibrate
from .statistics import (
    GlobalTest,
    adjustment_statistics,
    flag_test,
    flagged,
    redundancy_numbers,
)
from .summaries import residual_summary, station_distances, uncertainty_stats
from .svd import datum_transform, redundancy_from_svd
from .transform import comparison_stats, fit_transform

DIVERGED_MM = 1e3
"""A Gauss-Newton correction larger than this means the iteration has left the linear region."""


@dataclass(frozen=True)
class Instrument:
    """One tracker's uncertainty model: sigma_range = offset + ppm * R (mm), sigma_angle (arc
    seconds); ``use_angles`` False weighs that station's angles out."""

    sigma_offset: float = 1e-4
    sigma_ppm: float = 0.15
    sigma_angle: float = 1.0
    use_angles: bool = True


@dataclass(frozen=True)
class SolveOptions:
    """How to adjust.

    Attributes
    ----------
    solver : {"sparse", "svd"}
    svd_threshold : float
        K in eps = K max(s) (eq. 18).
    sigma_offset : float
        Distance 1-sigma offset, mm.
    sigma_ppm : float
        Distance 1-sigma proportional part, ppm of the range.
    sigma_angle : float
        Angle (hz, vt) 1-sigma, arc seconds.
    range_weight, angle_weight : float
        Relative weights per observation type: the type's sigma is divided by W (seed 001,
        Table 1: angles 1.0, 0.2, 0.0); angle_weight 0 weighs the angles out.
    tolerance : float
        Convergence when every correction is below this, mm.
    max_iterations : int
    reject : bool
        Remove the worst flagged observation one at a time and re-solve.
    instruments : dict, optional
        Per-station Instrument (mixed trackers); stations not in it use the sigmas above.
    """

    solver: str = "sparse"
    svd_threshold: float = 1e-3
    sigma_offset: float = 1e-4
    sigma_ppm: float = 0.15
    sigma_angle: float = 1.0
    range_weight: float = 1.0
    angle_weight: float = 1.0
    tolerance: float = 1e-9
    max_iterations: int = 30
    reject: bool = False
    instruments: dict[str, Instrument] | None = None

    def instrument_arrays(self, net: Network) -> tuple[np.ndarray, ...]:
        """Per-station (offset mm, ppm, angle arcsec, use_angles) from the instrument file or
        the global options."""
        default = Instrument(self.sigma_offset, self.sigma_ppm, self.sigma_angle)
        inst = [(self.instruments or {}).get(k, default) for k in net.station_ids]
        return (np.array([i.sigma_offset for i in inst]), np.array([i.sigma_ppm for i in inst]),
                np.array([i.sigma_angle for i in inst]), np.array([i.use_angles for i in inst]))


class StationSigmas:
    """1σ of the station unknowns from ``cov_stations`` (for results with ``network``,
    ``layout`` and ``cov_stations``: the network adjustment and the direct map)."""

    network: Network
    layout: Layout
    cov_stations: np.ndarray

    @property
    def station_uncertainty(self) -> tuple[np.ndarray, np.ndarray]:
        """1σ of the station positions (m, 3) and dead paths (s,), mm."""
        sd = np.sqrt(np.diag(self.cov_stations))
        m, layout = self.network.n_stations, self.layout
        dead = (sd[layout.dead_path] if self.network.relative
                else np.full(self.network.n_segments, np.nan))
        return sd[: 3 * m].reshape(m, 3), dead

    @property
    def orientation_uncertainty(self) -> np.ndarray:
        """1σ of the orientation angles (m, 3), rad (NaN for stations without angles)."""
        sd = np.sqrt(np.diag(self.cov_stations))
        out = np.full((self.network.n_stations, 3), np.nan)
        rot = self.layout.rotation
        for k in np.flatnonzero(rot >= 0):
            out[k] = sd[rot[k]: rot[k] + 3]
        return out


@dataclass(kw_only=True)
class Adjusted(StationSigmas):
    """What every adjustment of the observations reports (the network adjustment and the
    direct map): per observation a-priori 1σ, v = computed − observed, Baarda's w and r_j; the
    station covariance and the global test. Lengths in mm; covariances in mm², already
    multiplied by ``covariance_scale``. ``rejected`` lists what --reject removed
    (app/adjustment/rejection.py)."""

    network: Network
    state: State
    sigma: np.ndarray
    residual: np.ndarray
    normalized_residual: np.ndarray
    redundancy: np.ndarray
    cov_stations: np.ndarray
    test: GlobalTest
    covariance_scale: float
    iterations: int
    warnings: list[str] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)

    @property
    def flagged(self) -> np.ndarray:
        """|w| > 3.29 (Baarda); when the global test rejected the a-priori sigma (covariance
        scaled by sigma0^2), w / sigma0 is tested instead (Pope's tau, large redundancy), so
        that a too optimistic sigma does not flag every observation."""
        return flagged(self.normalized_residual, self.covariance_scale)

    @property
    def layout(self) -> Layout:
        return Layout.of(self.network)


@dataclass(kw_only=True)
class AdjustmentResult(Adjusted):
    """Adjusted network, its covariance and statistics (cf. scipy's OptimizeResult)."""

    cov_points: np.ndarray
    converged: bool
    solver: str
    rank: int
    dropped_singular_values: int | None
    condition_number: float
    message: str

    @property
    def correction(self) -> np.ndarray:
        """Adjusted - nominal per point (dx, dy, dz), mm."""
        return self.state.points - self.network.nominal

    @property
    def point_uncertainty(self) -> np.ndarray:
        """(ux, uy, uz, u) per point, 1-sigma, mm; u = sqrt(trace)."""
        var = np.einsum("nii->ni", self.cov_points)
        return np.sqrt(np.column_stack([var, var.sum(axis=1)]))

    def summary(self) -> dict:
        net = self.network
        return {
            "points": net.n_points,
            "stations": net.n_stations,
            "segments": net.n_segments,
            "observations": net.n_observations,
            "rejected_observations": len(self.rejected),
            "distance": "relative" if net.relative else "absolute",
            "unknowns": net.n_unknowns,
            "datum_defect": DATUM_DEFECT,
            "datum": "inner constraints on the point deviations, adjusted − nominal (no net "
            "translation or rotation against nominal)",
            "redundancy": self.test.dof,
            "rank": self.rank,
            "dropped_singular_values": self.dropped_singular_values,
            "condition_number": self.condition_number,
            "condition_number_of": "whitened Jacobian (non-datum singular values)"
            if self.solver == "svd" else "station system after eliminating the points",
            "sigma0": self.test.sigma0,
            "chi2_test": self.test.as_dict(),
            "covariance_scale": self.covariance_scale,
            "rms_residual_mm": _rms(self.residual[net.obs_kind == DISTANCE]),
            "max_abs_residual_mm": float(np.max(np.abs(self.residual[net.obs_kind == DISTANCE]),
                                                initial=0.0)),
            "flagged_observations": int(self.flagged.sum()),
            "flag_test": flag_test(self.covariance_scale),
            "max_point_uncertainty_mm": float(self.point_uncertainty[:, 3].max()),
            "iterations": self.iterations,
            "converged": self.converged,
            "solver": self.solver,
            "message": self.message,
            "warnings": list(self.warnings),
            "rejected": list(self.rejected),
            **self.checks(),
        }

    def network_frame(self) -> tuple[np.ndarray, np.ndarray, str]:
        """A frame defined by the instruments alone, as in seed 001 ("one of the laser trackers
        as the origin"): the tracker frame of the first station with angles, else origin at the
        first station, x towards the second, xy plane through the third.

        Returns
        -------
        rotation : (3, 3) frame axes in the network frame (columns), origin : (3,) mm, name.
        """
        net, st = self.network, self.state
        oriented = np.flatnonzero(net.station_angles)
        if len(oriented):
            k = int(oriented[0])
            return st.orientation[k], st.stations[k], f"tracker frame of {net.station_ids[k]}"
        if net.n_stations < 3:
            raise ValueError("a frame from the stations needs 3 of them")
        a, b, c = st.stations[:3]
        x = (b - a) / np.linalg.norm(b - a)
        z = np.cross(x, c - a)
        z /= np.linalg.norm(z)
        names = net.station_ids[:3]
        return (np.column_stack([x, np.cross(z, x), z]), a,
                f"origin {names[0]}, x towards {names[1]}, xy plane through {names[2]}")

    def checks(self) -> dict:
        """Seed-001 style checks: residuals per observation type (Table 2), point uncertainty
        (Table 3), the best-fit transform to nominal and the nominal-to-computed comparison
        (Table 4), and the datum-free tracker-to-tracker distances."""
        net = self.network
        u = uncertainty_stats(self.point_uncertainty[:, 3])
        u.pop("histogram"), u.pop("cumulative")
        out = {
            "residuals_by_type": residual_summary(net.obs_kind, self.residual,
                                                  ranges(net, self.state)),
            "point_uncertainty": u,
        }
        try:
            rotation, origin, frame = self.network_frame()
            local = (self.state.points - origin) @ rotation  # R^T (p - origin)
            fit = fit_transform(local, net.nominal)
            out["transform"] = {
                "frame": frame,
                "matrix": fit.matrix.tolist(),
                "euler_zxz_rad": list(fit.euler_zxz),
                "translation_mm": fit.translation.tolist(),
                "rms_mm": fit.rms_mm,
                "convention": "p_nominal = R p_frame + t (column vectors); Euler angles "
                "Goldstein z-x-z (seed 001)",
            }
            out["nominal_to_computed"] = comparison_stats(fit.residuals)
        except ValueError as exc:  # e.g. collinear points
            out["transform"] = {"error": str(exc)}
        m = net.n_stations
        if m >= 2:
            out["station_distances"] = station_distances(
                self.state.stations, self.cov_stations[: 3 * m, : 3 * m], net.station_ids)
        return out


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2))) if len(values) else float("nan")


def adjust(net: Network, options: SolveOptions | None = None) -> AdjustmentResult:
    """Adjust ``net``; with ``options.reject`` remove flagged blunders one at a time.

    Raises
    ------
    NetworkError
        If the network is under-determined, degenerate or the iteration diverges.
    """
    options = options or SolveOptions()
    net = weigh_out_angles(net, options)
    net, notes = drop_single_reading_segments(net)
    if options.solver == "sparse":
        # The sparse solver's BLAS work is tall-skinny products of ~40 columns: one thread is
        # as fast, and immune to OpenBLAS's collapse when the cores are shared with other work.
        with threadpool_limits(limits=1, user_api="blas"):
            result = _adjust_with_rejection(net, options)
    else:
        result = _adjust_with_rejection(net, options)
    result.warnings[:0] = notes
    return result


def drop_single_reading_segments(net: Network) -> tuple[Network, list[str]]:
    """Leave out dead-path segments of one distance reading (a re-home or resume right after a
    station's first stop): its own dead path absorbs that reading, so it carries no
    information. Returns the network and one note per segment left out."""
    if not net.relative:
        return net, []
    counts = np.bincount(net.obs_segment[net.obs_kind == DISTANCE], minlength=net.n_segments)
    drop = counts == 1
    if not drop.any():
        return net, []
    notes = []
    for g in np.flatnonzero(drop):
        j = int(np.flatnonzero(net.obs_segment == g)[0])
        notes.append(f"segment {net.segment_ids[g]} has one reading (line {net.obs_rows[j]}, "
                     f"point {net.point_ids[net.obs_point[j]]}): its dead path absorbs it, so it "
                     "is left out")
    return net.without_segments(drop), notes


def weigh_out_angles(net: Network, options: SolveOptions) -> Network:
    """Drop the angle observations of stations whose angles are weighed out (weight 0 or
    use_angles false): they lose their orientation unknowns."""
    _, _, _, use = options.instrument_arrays(net)
    if options.angle_weight == 0:
        use[:] = False
    drop = (net.obs_kind != DISTANCE) & ~use[net.obs_station]
    if not drop.any():
        return net
    reduced = net.subset(~drop)
    angles = net.station_angles & use
    return replace(reduced, station_angles=angles)


def _adjust_with_rejection(net: Network, options: SolveOptions) -> AdjustmentResult:
    result = _adjust_once(net, options)
    if not options.reject:
        return result
    return reject_blunders(result, lambda reduced: _adjust_once(reduced, options))


def _adjust_once(net: Network, options: SolveOptions) -> AdjustmentResult:
    if options.solver not in ("sparse", "svd"):
        raise ValueError(f"unknown solver {options.solver!r}")
    checks.check_counts(net)
    state = self_calibrate(net)
    offset, ppm, arcsec, _ = options.instrument_arrays(net)
    k = net.obs_station
    sigma = sigma_model(net, ranges(net, state), offset[k], ppm[k], arcsec[k],
                        options.range_weight, options.angle_weight)
    cols = Layout.of(net)
    nominal = net.nominal
    centre = nominal.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((nominal - centre) ** 2, axis=1)))) or 1.0
    G = rigid_motion_basis(nominal, centre, scale)
    G_soa = np.ascontiguousarray(G.transpose(2, 1, 0))  # (6, 3, n) for the sparse solver
    warnings: list[str] = []

    converged, iterations, step = False, 0, None
    for iterations in range(1, options.max_iterations + 1):
        lin = linearize(net, state, sigma)
        h = -np.einsum("nij,ni->j", G, state.points - nominal)
        try:
            red = sparse.reduce(net, lin, cols, G_soa, h)
        except NetworkError as exc:  # a point block without rank: the layout's or the weights'
            raise _point_defect_cause(net, state, sigma, cols, G_soa, h, exc) from None
        # every iteration: start values may sit just off a degenerate geometry (e.g. coplanar
        # stations) that the iteration then converges onto
        defect, _, condition = checks.station_rank_defect(red.R_ss, red.N_ss)
        if defect > DATUM_DEFECT:
            raise NetworkError(_rank_defect_cause(net, state, sigma, cols, G_soa, h, defect))
        if options.solver == "sparse":
            delta_p, delta_s = sparse.solve_step(red)
        else:
            D = _svd_column_scale(net, cols, scale)
            J = svd.dense_jacobian(net, lin, cols) * D
            step = svd.truncated_solve(J, lin.f, options.svd_threshold)
            E, C = _datum_bases(net, state, cols, G, centre, scale)
            delta = step.delta * D
            delta = delta + E @ np.linalg.solve(C.T @ E, h - C.T @ delta)
            delta_p, delta_s = delta[: 3 * net.n_points].reshape(-1, 3), delta[3 * net.n_points:]
        largest = _largest_correction(delta_p, delta_s, cols, scale)
        if not np.isfinite(largest) or largest > DIVERGED_MM:
            raise NetworkError(checks.failure_cause(
                net, state, f"the adjustment diverged at iteration {iterations} (correction of "
                f"{largest:.3g} mm)"))
        _apply(state, delta_p, delta_s, net, cols)
        if largest < options.tolerance:
            converged = True
            break
    if not converged:
        raise NetworkError(checks.failure_cause(
            net, state, f"the adjustment did not converge in {options.max_iterations} iterations "
            f"(last correction {largest:.3g} mm > {options.tolerance:g} mm)"))

    # Statistics at the solution; the last iteration's factorization is reused (it was formed
    # less than the tolerance away, so its Jacobian agrees to ~1e-12 relative), and so are its
    # rank defect, checked in the loop, and the station system's condition number.
    lin = linearize(net, state, sigma)
    if options.solver == "sparse":
        Qpp, Qss = sparse.covariance(red)
        redundancy = redundancy_numbers(net, lin, cols, red, Qss)
        rank, dropped = net.n_unknowns - defect, None
    else:
        D = _svd_column_scale(net, cols, scale)
        J = svd.dense_jacobian(net, lin, cols) * D
        step = svd.truncated_solve(J, lin.f, options.svd_threshold, full=True)
        E, C = _datum_bases(net, state, cols, G, centre, scale)
        V = step.V[:, : step.kept] / step.singular_values[: step.kept] * D[:, None]
        T = datum_transform(E, C)
        TV = T @ V
        Q = TV @ TV.T
        n3 = 3 * net.n_points
        Qpp = np.stack([Q[3 * i: 3 * i + 3, 3 * i: 3 * i + 3] for i in range(net.n_points)])
        Qss = Q[n3:, n3:]
        redundancy = redundancy_from_svd(step)
        rank, dropped = step.kept, J.shape[1] - step.kept  # below eps: biased, not a defect
        condition = float(step.singular_values[0] / step.singular_values[step.kept - 1])
        if dropped > DATUM_DEFECT:
            warnings.append(
                f"truncated SVD dropped {dropped} singular values, {dropped - DATUM_DEFECT} "
                f"beyond the {DATUM_DEFECT} of the datum (eps = {options.svd_threshold:g} max(s)): "
                "the solution and its covariance are biased"
            )
    stats = adjustment_statistics(lin.f, redundancy, net.n_observations - rank)
    test, cov_scale, w = stats.test, stats.covariance_scale, stats.normalized_residual
    warnings += stats.warnings
    u_max = float(np.sqrt(np.trace(Qpp, axis1=1, axis2=2).max(initial=0.0) * cov_scale))
    warnings += checks.flat_layout_warning(net, state, u_max)
    message = f"converged in {iterations} iterations (largest last correction < "
    message += f"{options.tolerance:g} mm)"
    return AdjustmentResult(
        network=net, state=state, sigma=sigma, residual=lin.v, normalized_residual=w,
        redundancy=redundancy, cov_points=Qpp * cov_scale, cov_stations=Qss * cov_scale,
        test=test, iterations=iterations, converged=True, solver=options.solver, rank=rank,
        dropped_singular_values=dropped, condition_number=condition,
        covariance_scale=cov_scale, message=message, warnings=warnings,
    )


def _rank_defect_cause(net: Network, state: State, sigma: np.ndarray, cols: Layout,
                       G_soa: np.ndarray, h: np.ndarray, defect: int) -> str:
    """Why the station system has a rank defect beyond the datum: the layout, or the weights.

    The same system is formed again with balanced weights (every distance 1 mm, every angle
    1 mm across at its range: sigma = 1 / L_ik rad). If the layout determines the network
    there with a margin (:data:`checks.BALANCED_TOLERANCE`), the defect came from the sigmas
    alone (e.g. ``--sigma-angle 1e-6 --angle-weight 999999``: the angles weigh ~1e21 times the
    distances, whose information, the network's scale, falls below
    :data:`checks.RANK_TOLERANCE`).
    """
    balanced = np.where(net.obs_kind == DISTANCE, 1.0,
                        1.0 / np.maximum(ranges(net, state), 1e-9))
    red = sparse.reduce(net, linearize(net, state, balanced), cols, G_soa, h)
    if checks.station_rank_defect(red.R_ss, red.N_ss, checks.BALANCED_TOLERANCE)[0] == DATUM_DEFECT:
        return checks.describe_weighting(net, state, sigma)
    return checks.describe_weak_geometry(net, state, defect)


def _point_defect_cause(net: Network, state: State, sigma: np.ndarray, cols: Layout,
                        G_soa: np.ndarray, h: np.ndarray, exc: NetworkError) -> NetworkError:
    """Why points' 3x3 blocks lost rank (``exc``, from :func:`sparse.cholesky_point_blocks`):
    their station directions, or the sigmas alone. With balanced weights (as
    :func:`_rank_defect_cause`) the blocks of a layout that sees every point from 3 directions
    have full rank; then one station's sigma far below the others' (``sigma_offset = 1e-9``
    in an instruments file) outweighs them and the others' directions are lost in rounding."""
    balanced = np.where(net.obs_kind == DISTANCE, 1.0,
                        1.0 / np.maximum(ranges(net, state), 1e-9))
    try:
        sparse.reduce(net, linearize(net, state, balanced), cols, G_soa, h)
    except NetworkError:
        return exc  # the layout
    points = str(exc).split(": the station directions", 1)[0]
    return NetworkError(f"{points}: {checks.describe_weighting(net, state, sigma)}",
                        observation=exc.observation, column=exc.column)


def _largest_correction(delta_p: np.ndarray, delta_s: np.ndarray, cols: Layout,
                        scale: float) -> float:
    """Largest correction in mm; orientation corrections (rad) count at the network's size."""
    rot = np.zeros(cols.q, dtype=bool)
    for first in cols.rotation[cols.rotation >= 0]:
        rot[first: first + 3] = True
    largest = max(np.abs(delta_p).max(), np.abs(delta_s[~rot]).max(initial=0.0))
    return float(max(largest, scale * np.abs(delta_s[rot]).max(initial=0.0)))


def _svd_column_scale(net: Network, cols: Layout, scale: float) -> np.ndarray:
    """Column scale D of the dense Jacobian: orientation unknowns (rad) in mm at the network's
    size, so that the singular values of eq. 17 compare like with like (delta = D delta')."""
    D = np.ones(3 * net.n_points + cols.q)
    for first in cols.rotation[cols.rotation >= 0]:
        D[3 * net.n_points + first: 3 * net.n_points + first + 3] = 1.0 / scale
    return D


def _apply(state: State, delta_p: np.ndarray, delta_s: np.ndarray, net: Network,
           cols: Layout) -> None:
    m = net.n_stations
    state.points += delta_p
    state.stations += delta_s[: 3 * m].reshape(m, 3)
    oriented = np.flatnonzero(cols.rotation >= 0)
    if len(oriented):
        omega = delta_s[cols.rotation[oriented][:, None] + np.arange(3)]
        state.rotate_stations(oriented, omega)
    if net.relative:
        state.dead_path += delta_s[cols.dead_path]


def _datum_bases(net: Network, state: State, cols: Layout, G: np.ndarray,
                 centre: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """E: rigid motions of all unknowns at ``state``; C: the point inner constraints (G, 0)."""
    n3 = 3 * net.n_points
    E = np.zeros((n3 + cols.q, 6))
    E[:n3] = rigid_motion_basis(state.points, centre, scale).reshape(n3, 6)
    E[n3: n3 + 3 * net.n_stations] = rigid_motion_basis(state.stations, centre,
                                                         scale).reshape(-1, 6)
    for first in cols.rotation[cols.rotation >= 0]:  # orientations turn with the network
        E[n3 + first: n3 + first + 3, 3:] = np.eye(3) / scale
    C = np.zeros_like(E)
    C[:n3] = G.reshape(n3, 6)
    return E, C
