"""Direct identification: the error model straight from the tracker distances (issue 15).

One Gauss-Newton adjustment whose unknowns are the parameters θ of the error model
(:mod:`.model`, the same basis, conventions and rank analysis as :func:`.identify.identify`),
the station positions S_k (and orientations when angles are observed) and one dead path d_g per
segment. The reflector of point i is where the model puts it::

    x_i(θ) = p_i + t_i + A_i θ                  (A_i = design(kin, params, p_i, t_i), 3 × P)
    |x_i(θ) − S_k| = d_g + l_ik                 (seed 000, eq. 1)

so the Jacobian of a distance is a_jᵀ A_i in the model columns (a_j the unit vector station →
point, whitened) and the network's own station / dead-path columns (app/adjustment/layout.py).
No point has to be solvable on its own: a point seen from 3 stations, or 4 stations in all,
still constrains θ.

Datum. The stations are free and the points move only through θ, so the 6 rigid-body freedoms
of stations + points are carried by the model's frame terms TX0..RZ0 (a rigid motion of all
reflectors is exactly what the frame columns are) and by nothing else. The frame terms are
therefore left out (fixed to zero): the machine frame is the network frame, and the station
positions come out in it. The non-frame parameters are datum-invariant, so they are the same
as the two-step map's (whose frame takes the adjustment's inner-constraint datum).

The normal matrix (model parameters + station unknowns, ~100-300 columns) is small and dense:
it is formed and inverted exactly. Statistics as the network solve's (app/adjustment):
σ0 and the global χ² test, redundancy numbers r_j = 1 − h_jj, Baarda's w_j = f_j / √r_j, and
with ``options.reject`` the same data snooping (app/adjustment/rejection.py): the worst flagged
distance removed and the whole adjustment repeated, at most 5 % of the distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from app.adjustment import SolveOptions
from app.adjustment.checks import check_distances
from app.adjustment.layout import Layout
from app.adjustment.model import State, linearize, ranges, sigma_model
from app.adjustment.network import DISTANCE, Network, NetworkError
from app.adjustment.rejection import reject_blunders
from app.adjustment.solve import (
    Adjusted,
    _apply,
    drop_single_reading_segments,
    weigh_out_angles,
)
from app.adjustment.start import self_calibrate
from app.adjustment.statistics import adjustment_statistics

from .identify import RANK_RTOL, ErrorMap, inseparable, resolve_rank
from .model import FRAME, SQUARENESS, Kinematics, design, parameters

DIVERGED_MM = 1e3
"""A Gauss-Newton correction larger than this means the iteration has left the linear region."""

DATUM = ("frame terms TX0..RZ0 fixed to 0: the free stations carry the datum (the machine frame "
         "is the network frame); the other parameters do not depend on it")


@dataclass(kw_only=True)
class DirectResult(Adjusted):
    """A directly identified error map and the network statistics of its adjustment.

    Lengths in mm; covariances in mm², already multiplied by ``covariance_scale``.

    Attributes
    ----------
    map : ErrorMap
        The map (frame terms absent, module docstring "Datum"); ``measured_error`` and
        ``residual`` are those of the points trilaterated from the adjusted stations
        (:func:`trilaterate`; NaN where a point has fewer than 3 distances).
    network : Network
        The network adjusted (after weighing out angles and single-reading segments, and
        without the observations ``rejected`` by --reject).
    state : State
        Modelled reflector positions, stations, dead paths and orientations at the solution.
    sigma, residual, normalized_residual, redundancy : ndarray, shape (N,)
        Per observation: a-priori 1σ, v = computed − observed, Baarda's w, r_j.
    cov_stations : ndarray, shape (q, q)
        Covariance of the station unknowns (app.adjustment.layout order).
    cov_full : ndarray, shape (P + q, P + q)
        Covariance of all unknowns, model parameters first.
    test : GlobalTest
    point_cov : ndarray, shape (n, 3, 3)
        Covariance of the trilaterated points with the stations held (NaN where not solvable).
    """

    map: ErrorMap
    cov_full: np.ndarray
    point_cov: np.ndarray


def station_jacobian(net: Network, lin, layout: Layout) -> np.ndarray:
    """Whitened Jacobian of every observation in the station unknowns, (N, q)."""
    J = np.zeros((net.n_observations, layout.q))
    rows = np.arange(net.n_observations)
    c_cols, c_vals = layout.rows(lin)
    for t in range(c_cols.shape[1]):
        J[rows, c_cols[:, t]] += c_vals[:, t]  # padding adds 0
    return J


def model_jacobian(net: Network, lin, A: np.ndarray) -> np.ndarray:
    """Whitened Jacobian in the model parameters, (N, P): a_jᵀ A_i (module docstring)."""
    return np.einsum("jk,jkp->jp", lin.a, A[net.obs_point])


NOMINAL_TOLERANCE_MM = 1e-6
"""How far ``net.nominal`` may be from ``commanded + offset`` (absolute, mm, any coordinate):
1 nm, a thousandth of the best interferometer's resolution and far above the rounding of the
sum (2e-13 mm at 1 m). The measured errors are taken from ``net.nominal`` (``measured -
net.nominal``), so a mismatch goes straight into them; np.allclose's default rtol (1e-5) let
10 µm through at 1 m (session 10)."""


def check_nominal(net: Network, commanded: np.ndarray, offset: np.ndarray) -> None:
    """Refuse a network whose nominal positions are not ``commanded + offset`` (mm) to
    :data:`NOMINAL_TOLERANCE_MM`, naming the first point off and by how much."""
    expected = np.asarray(commanded, dtype=float) + np.asarray(offset, dtype=float)
    if expected.shape != net.nominal.shape:
        raise ValueError(f"commanded + offset has shape {expected.shape}, net.nominal "
                         f"{net.nominal.shape}: one row per point of the network")
    off = np.abs(net.nominal - expected).max(axis=1, initial=0.0)
    bad = np.flatnonzero(~(off <= NOMINAL_TOLERANCE_MM))  # NaN is off too
    if len(bad):
        i = int(bad[0])
        raise ValueError(f"net.nominal must be commanded + offset: point {net.point_ids[i]} "
                         f"is {off[i]:.3g} mm off (tolerance {NOMINAL_TOLERANCE_MM:g} mm; "
                         f"{len(bad)} point(s))")


def identify_direct(kin: Kinematics, net: Network, commanded: np.ndarray, offset: np.ndarray,
                    degree: int = 4, options: SolveOptions | None = None) -> DirectResult:
    """Identify the error map of ``kin`` directly from the observations of ``net``.

    Parameters
    ----------
    kin : Kinematics
    net : Network
        Its ``nominal`` must be ``commanded + offset`` (the reflector's nominal positions).
    commanded, offset : (n, 3)
        Commanded machine coordinates and reflector offset of every point of ``net``, mm.
    degree : int
        Highest Legendre order (>= 2).
    options : SolveOptions
        Sigma model (offset + ppm, angles, per-station instruments), tolerance (mm),
        iteration limit and ``reject`` (remove flagged blunders one at a time), as ``adjust``.

    Raises
    ------
    NetworkError
        Too few observations for the unknowns, or the iteration diverges / does not converge.
    """
    if degree < 2:
        raise ValueError("degree must be at least 2 (straightness starts at P2)")
    # tall-skinny products of ~100 columns: one BLAS thread is as fast, and immune to
    # OpenBLAS's collapse when the cores are shared (as app.adjustment.adjust)
    options = options or SolveOptions()
    net = weigh_out_angles(net, options)
    net, notes = drop_single_reading_segments(net)
    if net.n_observations == 0:
        raise NetworkError("no dead-path segment has 2 readings: nothing to identify the map "
                           "from")
    check_distances(net)  # a segment of angles alone: its dead path determined by nothing
    check_nominal(net, commanded, offset)
    with threadpool_limits(limits=1, user_api="blas"):
        result = _identify_direct(kin, net, commanded, offset, degree, options)
        if options.reject:
            result = reject_blunders(result, lambda reduced: _identify_direct(
                kin, reduced, commanded, offset, degree, options))
    result.warnings[:0] = notes
    return result


def _identify_direct(kin: Kinematics, net: Network, commanded: np.ndarray, offset: np.ndarray,
                     degree: int, options: SolveOptions) -> DirectResult:
    """One direct adjustment of ``net`` (angles weighed out, single-reading segments left out)."""
    warnings: list[str] = []
    layout = Layout.of(net)
    if net.n_observations <= layout.q:
        raise NetworkError(f"{net.n_observations} observations for {layout.q} station unknowns "
                           "alone (positions, orientations, dead paths): nothing is left for the "
                           "error model")
    state = self_calibrate(net)
    offset_mm, ppm, arcsec, _ = options.instrument_arrays(net)
    k = net.obs_station
    sigma = sigma_model(net, ranges(net, state), offset_mm[k], ppm[k], arcsec[k],
                        options.range_weight, options.angle_weight)
    params = parameters(degree, frame=False, kin=kin)
    A_all = design(kin, params, commanded, offset)  # (n, 3, P)

    # rank analysis (identify.resolve_rank) on the model columns with the station unknowns
    # projected out: what the distances cannot tell from a station move or from each other
    # (the trailing block R_mm of the QR of [J_s | J_m] has R_mmᵀ R_mm = J_mᵀ (I − Π_s) J_m:
    # the projected columns, without forming them)
    lin = linearize(net, state, sigma)
    Js, Jm = station_jacobian(net, lin, layout), model_jacobian(net, lin, A_all)
    R = np.linalg.qr(np.hstack([Js, Jm]), mode="r")
    projected = R[layout.q:, layout.q:]
    taken = absorbed(kin, params, commanded, offset, np.linalg.norm(Jm, axis=0),
                     np.linalg.norm(projected, axis=0))
    active, fixed = resolve_rank(kin, params, projected, taken)
    kept = [params[j] for j in active]
    A = A_all[:, :, active]
    P, q = len(active), layout.q
    if net.n_observations < P + q:
        raise NetworkError(f"{net.n_observations} observations for {P + q} unknowns "
                           f"({P} model parameters, {q} station unknowns)")
    theta = np.zeros(P)
    scale = float(np.sqrt(np.mean(np.sum((net.nominal - net.nominal.mean(0)) ** 2, axis=1))))
    rot = np.zeros(q, bool)
    for first in layout.rotation[layout.rotation >= 0]:
        rot[first: first + 3] = True

    converged, largest = False, np.inf
    for iteration in range(1, options.max_iterations + 1):
        lin = linearize(net, state, sigma)
        J = np.hstack([model_jacobian(net, lin, A), station_jacobian(net, lin, layout)])
        delta = _solve(J, -lin.f)
        d_theta, d_s = delta[:P], delta[P:]
        d_points = A @ d_theta
        largest = float(max(np.abs(d_points).max(initial=0.0), np.abs(d_s[~rot]).max(initial=0.0),
                            scale * np.abs(d_s[rot]).max(initial=0.0)))
        if not np.isfinite(largest) or largest > DIVERGED_MM:
            raise NetworkError(f"the direct adjustment diverged at iteration {iteration} "
                               f"(correction of {largest:.3g} mm)")
        theta += d_theta
        _apply(state, d_points, d_s, net, layout)
        if largest < options.tolerance:
            converged = True
            break
    if not converged:
        raise NetworkError(f"the direct adjustment did not converge in {options.max_iterations} "
                           f"iterations (last correction {largest:.3g} mm > "
                           f"{options.tolerance:g} mm)")

    lin = linearize(net, state, sigma)
    J = np.hstack([model_jacobian(net, lin, A), station_jacobian(net, lin, layout)])
    cov, whitened_rows = _covariance(J)
    redundancy = np.clip(1.0 - np.sum(whitened_rows**2, axis=1), 0.0, 1.0)  # r = 1 − h_jj
    stats = adjustment_statistics(lin.f, redundancy, net.n_observations - P - q,
                                  "the instrument sigma is too optimistic, there are blunders, "
                                  "or the machine has errors the model does not describe")
    test, cov_scale, w = stats.test, stats.covariance_scale, stats.normalized_residual
    warnings += stats.warnings
    cov = cov * cov_scale
    measured, point_cov = trilaterate(net, state, sigma)
    point_cov = point_cov * cov_scale
    measured_error = measured - net.nominal
    modelled = A @ theta
    m = ErrorMap(kin, degree, kept, theta.copy(), cov[:P, :P].copy(), fixed,
                 measured_error - modelled, float(test.chi2), int(test.dof),
                 measured_error=measured_error, cov_scale=float(cov_scale))
    return DirectResult(map=m, network=net, state=state, sigma=sigma, residual=lin.v,
                        normalized_residual=w, redundancy=redundancy,
                        cov_stations=cov[P:, P:].copy(), cov_full=cov, test=test,
                        covariance_scale=cov_scale, iterations=iteration, point_cov=point_cov,
                        warnings=warnings)


def absorbed(kin: Kinematics, params: list, commanded: np.ndarray, offset: np.ndarray,
             norms: np.ndarray, projected: np.ndarray) -> dict[int, str]:
    """Model parameters the station unknowns take entirely, index -> why they are fixed.

    A parameter whose effect on the reflectors is a rigid motion of them all (on 2 planes the
    even Legendre orders of Z are the same at both: a translation) changes every distance as a
    move of the stations does; its column of the distance Jacobian with the stations projected
    out is zero but for rounding (``projected`` ≤ RANK_RTOL × ``norms``, the column norms with
    and without the projection; measured ~1e-15). The two-step map keeps the frame terms and
    fixes such a parameter as "not separable from the measurement frame's TX0"; here the frame
    terms are the stations' (module docstring, "Datum"), so the same words name the frame terms
    its effect on the reflectors equals (least squares on the frame's design, eq. of
    :func:`.model.design`).

    Parameters
    ----------
    norms, projected : ndarray, shape (P,)
        Column norms of the whitened model Jacobian, before and after projecting out the
        station unknowns (dimensionless).
    """
    taken = np.flatnonzero((norms > 0) & (projected <= RANK_RTOL * norms))
    if not len(taken):
        return {}
    frame = [q for q in parameters(2, frame=True, kin=kin) if q.name in FRAME]
    F = design(kin, frame, commanded, offset).reshape(-1, len(frame))
    F = F / np.linalg.norm(F, axis=0)
    A = design(kin, [params[j] for j in taken], commanded, offset).reshape(-1, len(taken))
    out = {}
    for i, j in enumerate(taken):
        column = A[:, i] / np.linalg.norm(A[:, i])
        x, *_ = np.linalg.lstsq(F, column, rcond=None)
        own = params[j].name
        if np.linalg.norm(F @ x - column) > 1e-6:  # not a rigid motion: dead paths take it
            out[int(j)] = ("not separable from the stations' positions and dead paths on these "
                           "observations: fixed to 0")
            continue
        names = {frame[k].name for k in np.flatnonzero(np.abs(x) > 1e-6)}
        out[int(j)] = inseparable(own, names, own[3] if own in SQUARENESS else own[2])
    return out


def _solve(J: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares J x = b through the column-scaled normal equations (Cholesky)."""
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    Js = J / scale
    N = Js.T @ Js
    try:
        c = np.linalg.cholesky(N)
    except np.linalg.LinAlgError:
        raise NetworkError("the direct adjustment's normal matrix is singular: the stations "
                           "and the model cannot be separated by these observations") from None
    y = np.linalg.solve(c, Js.T @ b)
    return np.linalg.solve(c.T, y) / scale


def _covariance(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(JᵀJ)⁻¹ exactly (column-scaled Cholesky), and the rows J L⁻ᵀ whose squared norms are
    the leverages h_jj."""
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    Js = J / scale
    c = np.linalg.cholesky(Js.T @ Js)
    c_inv = np.linalg.solve(c, np.eye(len(c)))
    cov = (c_inv.T @ c_inv) / np.outer(scale, scale)
    return (cov + cov.T) / 2, Js @ c_inv.T


def trilaterate(net: Network, state: State, sigma: np.ndarray, iterations: int = 5
                ) -> tuple[np.ndarray, np.ndarray]:
    """Every point from its own distances with the stations and dead paths held at ``state``.

    Starts at the modelled position; Gauss-Newton on 3 unknowns per point. A point with fewer
    than 3 distances (or a degenerate set of directions) is NaN. Returns the points (n, 3) mm
    and their covariance (n, 3, 3) mm² with the stations held (a-priori σ0 = 1).
    """
    dist = np.flatnonzero(net.obs_kind == DISTANCE)
    sub = net.subset(net.obs_kind == DISTANCE)
    s = state.copy()
    n = net.n_points
    count = np.bincount(sub.obs_point, minlength=n)
    ok = count >= 3
    N = np.zeros((n, 3, 3))
    for _ in range(iterations):
        lin = linearize(sub, s, sigma[dist])
        N = np.zeros((n, 3, 3))
        b = np.zeros((n, 3))
        np.add.at(N, sub.obs_point, lin.a[:, :, None] * lin.a[:, None, :])
        np.add.at(b, sub.obs_point, -lin.a * lin.f[:, None])
        det = np.linalg.det(N)
        ok &= np.abs(det) > 1e-12 * np.maximum(np.einsum("nii->n", N), 1e-300) ** 3
        step = np.zeros((n, 3))
        step[ok] = np.linalg.solve(N[ok], b[ok][:, :, None])[:, :, 0]
        s.points += step
        if np.abs(step).max(initial=0.0) < 1e-12:
            break
    points = np.where(ok[:, None], s.points, np.nan)
    cov = np.full((n, 3, 3), np.nan)
    cov[ok] = np.linalg.inv(N[ok])
    return points, cov


__all__ = ["DATUM", "DirectResult", "absorbed", "identify_direct", "trilaterate"]
