"""Identification of the error map by weighted least squares from adjusted points.

The adjusted corrections d_i (adjusted − nominal, mm) and their 3×3 covariance C_i are the
observations; the model of :mod:`app.errormap.model` is linear in its parameters, so one weighted
least-squares solve gives the parameters and their covariance. A rank analysis finds what the
data cannot separate — with one reflector offset on a bridge CMM ECX, EAZ, EBZ, ECZ have no
effect of their own and merge into straightness and positioning — and fixes those parameters to
zero by a stated convention (rotations of the axes furthest from the base first) instead of
returning noise. The fit's residuals are what a rigid-body model cannot explain; the χ² test
says whether they exceed the measurement uncertainty. Adjusted points are correlated through
the common stations and dead paths: with their full weight (:mod:`.information`) the fit and
its χ² are those of the network adjustment constrained to the model; without it (independent
simulated points) their 3×3 covariances are used.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.special import chdtrc

from .information import PointInformation
from .model import (
    AXES,
    COMPONENTS,
    FRAME,
    ROTATION,
    SQUARENESS,
    Kinematics,
    Parameter,
    basis,
    design,
    evaluate,
    parameters,
)
from .products import point_variances, row_variances

FIT_TEST_ALPHA = 0.05
"""False-alarm rate of the model fit's χ² test (one-sided, upper tail): a correct model's
residuals are called unexplained, and u Birge-scaled, in 5 % of maps."""

_NAMED = re.compile(r"\b(E[XYZABC][XYZ]|E[ABC]0[XYZ]|[TR][XYZ]0)\b")
"""A component, squareness or frame-term name in a reason text."""


def partners(why: str, own: str) -> list[str]:
    """The other components, squareness and frame terms a "fixed" reason names (never
    ``own``), in the order named."""
    return [n for n in dict.fromkeys(_NAMED.findall(why)) if n != own]


def _shown(name: str) -> str:
    return f"the measurement frame's {name}" if name in FRAME else name


def inseparable(own: str, names: set[str], axis: str) -> str:
    """Why a parameter of ``own`` is fixed, given the parameters' names it is a combination
    of: the other components it is confounded with, never ``own`` itself; "not determined by
    these data" when it is a combination of its own other orders only (too few distinct
    positions along ``axis``) or of nothing named."""
    others = sorted(names - {own})
    if others:
        return ("not separable from " + ", ".join(_shown(n) for n in others)
                + (" or this component's other orders" if own in names else "")
                + ": fixed to 0")
    if own in names:
        return ("not determined by these data: on the measured positions it equals a "
                f"combination of this component's other orders (too few distinct positions "
                f"along {axis}): fixed to 0")
    return "not determined by these data: fixed to 0"


RANK_RTOL = 1e-9
"""Singular values of the column-normalized whitened design below this times the largest are
structural zeros (parameters without an effect of their own)."""


@dataclass
class ErrorMap:
    """An identified error map (cf. scipy's OptimizeResult: numbers plus diagnostics).

    Attributes
    ----------
    kinematics : Kinematics
    degree : int
        Highest Legendre order of the components.
    params : list of Parameter
        The identified parameters (fixed ones excluded).
    coef : ndarray, shape (P,)
        mm, rad, mm/mm (frame rotations rad).
    cov : ndarray, shape (P, P)
    fixed : dict of str to str
        Parameter label -> why it was fixed to zero (what it merges into).
    residual : ndarray, shape (n, 3)
        d − model at the measured points, mm.
    chi2, dof : float, int
        Of the whitened residuals; ``p_value`` the probability of a larger chi2 if the
        rigid-body model were complete.
    """

    kinematics: Kinematics
    degree: int
    params: list[Parameter]
    coef: np.ndarray
    cov: np.ndarray
    fixed: dict[str, str]
    residual: np.ndarray
    chi2: float
    dof: int
    measured_error: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]
    cov_scale: float = 1.0
    """The factor ``cov`` already holds: χ²/dof (the Birge ratio squared) when the fit's χ²
    test rejected (:attr:`residuals_explained` false), else 1."""
    residual_max_mm: float | None = None
    """Largest |d − model| over the measured points (3-D norm), mm; None when not known (a
    model.json of an older volmap). The lack-of-fit term of :meth:`lack_of_fit_u`."""
    residual_rms_mm: float | None = None
    """RMS of |d − model| over the measured points, mm (None: not known)."""
    cov_type_b: np.ndarray | None = field(default=None, repr=False)
    """A factor F (P, K) of the Type B covariance F Fᵀ that ``cov`` holds beside the fit's
    own (the tracker scale, the scales' expansion: :func:`app.errormap.scale.with_type_b`),
    not Birge-scaled; None when none was added. :func:`app.errormap.volumetric.figure_model`
    takes the Birge factor out of the rest of ``cov`` for the volumetric figures."""

    def __post_init__(self) -> None:
        if self.residual_max_mm is None and self.residual is not None and len(self.residual):
            size = np.linalg.norm(np.asarray(self.residual, float).reshape(-1, 3), axis=1)
            self.residual_max_mm = float(size.max())
            self.residual_rms_mm = float(np.sqrt(np.mean(size**2)))

    def lack_of_fit_u(self) -> tuple[float, float] | None:
        """Type B standard uncertainties (mm) the model's lack of fit adds to the volumetric
        max and RMS when its χ² test rejected: (0, 0) when the residuals are explained, None
        when rejected but the residuals are not known.

        The Birge factor (``cov_scale``) covers an under-stated noise, not an error field the
        model cannot represent (a bias, the same in every repetition). Such a field b is
        bounded at the measured points by the residual there, so it is taken as rectangular
        within ±max|r| for the max and ±RMS|r| for the RMS (GUM 4.3.7: u = a/√3). The
        residuals contain the noise too, so this is conservative. Where this term is added
        (the volumetric figures), their covariance part is the fit's covariance *without*
        the Birge factor (:func:`app.errormap.volumetric.figure_model`): the factor exists
        because of the same residuals, and counting them twice is what review 3 (finding 15)
        found; the components' and squareness' u keep the Birge-scaled covariance (no
        lack-of-fit term there)."""
        if self.residuals_explained:
            return 0.0, 0.0
        if self.residual_max_mm is None or self.residual_rms_mm is None:
            return None
        return self.residual_max_mm / np.sqrt(3.0), self.residual_rms_mm / np.sqrt(3.0)

    @property
    def u_statement(self) -> str:
        """What was done to u, for the verdict and the summaries ("" when nothing)."""
        if self.cov_scale == 1.0:
            return ""
        said = (f"u scaled by sqrt(chi2/dof) = {np.sqrt(self.cov_scale):.3f} (the model fit's "
                f"chi2 test rejected: chi2 {self.chi2:.1f} / dof {self.dof})")
        lof = self.lack_of_fit_u()
        if lof is None:
            return said + "; the model's lack of fit is not in u (residuals not recorded)"
        return ("the components' and squareness' " + said + "; the volumetric u instead: "
                f"the covariance without that factor and the lack of fit (max residual "
                f"{self.residual_max_mm * 1e3:.2f} µm / sqrt(3), RMS residual "
                f"{self.residual_rms_mm * 1e3:.2f} µm / sqrt(3)) in quadrature, the residuals "
                "counted once")

    @property
    def p_value(self) -> float:
        return float(chdtrc(self.dof, self.chi2)) if self.dof > 0 else float("nan")

    @property
    def residuals_explained(self) -> bool:
        """True when the residuals are within the measurement uncertainty (5 % test)."""
        return bool(self.dof > 0 and self.p_value > FIT_TEST_ALPHA)

    def _index(self, name: str) -> list[int]:
        return [j for j, p in enumerate(self.params) if p.name == name]

    def component(self, name: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Value and 1-sigma of one component at its own axis positions q (mm): mm or rad."""
        q = np.atleast_1d(np.asarray(q, float))
        idx = self._index(name)
        if not idx:
            return np.zeros_like(q), np.zeros_like(q)
        B = np.column_stack([basis(self.kinematics, name, self.params[j].order, q)
                             for j in idx])
        value = B @ self.coef[idx]
        u = np.sqrt(row_variances(B, self.cov[np.ix_(idx, idx)]))
        return value, u

    def scalar(self, name: str) -> tuple[float, float]:
        """Value and 1-sigma of a squareness or frame parameter (rad or mm)."""
        idx = self._index(name)
        if not idx:
            return 0.0, 0.0
        return float(self.coef[idx[0]]), float(np.sqrt(self.cov[idx[0], idx[0]]))

    def error(self, p: np.ndarray, t: np.ndarray | tuple = (0.0, 0.0, 0.0),
              frame: bool = False) -> np.ndarray:
        """Modelled machine error Δp = actual − nominal at commanded p (n, 3), tool offset t.

        ``frame`` adds the measurement-frame rigid motion (to compare with measured points).
        """
        p = np.atleast_2d(np.asarray(p, float))
        t = np.broadcast_to(np.asarray(t, float), p.shape)
        use = [j for j, q in enumerate(self.params) if frame or q.name not in FRAME]
        return evaluate(self.kinematics, [self.params[j] for j in use], self.coef[use], p, t)

    def error_u(self, p: np.ndarray, t: np.ndarray | tuple = (0.0, 0.0, 0.0)) -> np.ndarray:
        """1-sigma of the modelled error per axis at p (n, 3), mm."""
        p = np.atleast_2d(np.asarray(p, float))
        t = np.broadcast_to(np.asarray(t, float), p.shape)
        use = [j for j, q in enumerate(self.params) if q.name not in FRAME]
        A = design(self.kinematics, [self.params[j] for j in use], p, t)
        return np.sqrt(point_variances(A, self.cov[np.ix_(use, use)]))

    def unidentified(self) -> dict[str, str]:
        """Components with every parameter fixed, with the reason."""
        out = {}
        for name in COMPONENTS:
            labels = [k for k in self.fixed if k.split("[")[0] == name]
            if labels and not self._index(name):
                # every order is fixed: the others it is confounded with, over all its orders
                whys = [self.fixed[k] for k in labels]
                named = {n for why in whys for n in partners(why, name)}
                if named:
                    out[name] = inseparable(name, named, name[2])
                elif any(why.startswith("no effect") for why in whys):
                    out[name] = next(why for why in whys if why.startswith("no effect"))
                else:
                    out[name] = "not determined by these data: fixed to 0"
        return out


def _priority(kin: Kinematics) -> list[str]:
    """Components to fix first when the data cannot separate them: rotations of the axes
    furthest from the base (their lever arms are shortest), then the other rotations."""
    order = list(reversed(kin.tool_chain)) + list(reversed(kin.work_chain))
    return [f"{r}{axis}" for axis in order for r in reversed(ROTATION)]


def resolve_rank(kin: Kinematics, params: list[Parameter], Aw: np.ndarray,
                 absorbed: Mapping[int, str] | None = None) -> tuple[list[int], dict[str, str]]:
    """The rank analysis: which parameters the whitened design ``Aw`` (rows × P) cannot
    separate, fixed to zero by the convention of :func:`_priority`.

    ``absorbed``: parameters the caller found to have no effect of their own, index -> why
    (fixed first). :mod:`.direct` passes the columns the station unknowns take entirely: their
    projection is zero but for rounding, which the column normalization below would blow up
    into a full-rank column of noise (review 2, finding 16).

    Returns the indices of the parameters kept and {label: why} of those fixed. Used by
    :func:`identify` (the point design) and by :mod:`.direct` (the distance Jacobian with the
    station unknowns projected out).
    """
    absorbed = absorbed or {}
    norms = np.linalg.norm(Aw, axis=0)
    active = [int(j) for j in np.flatnonzero(norms > 0) if j not in absorbed]
    fixed: dict[str, str] = {params[j].label: "no effect on the measured points (e.g. a "
                             "rotation with no lever arm to the reflector)"
                             for j in np.flatnonzero(norms == 0)}
    fixed |= {params[j].label: why for j, why in absorbed.items()}
    # rank of any subset of columns of the scaled design = rank of the same columns of R
    # (scaled = Q R, Q orthonormal): every test below works on the small P × P factor
    scaled = np.linalg.qr(Aw / np.where(norms > 0, norms, 1.0), mode="r")

    def rank(cols: list[int]) -> int:
        s = np.linalg.svd(scaled[:, cols], compute_uv=False)
        return int(np.sum(s > RANK_RTOL * s[0]))

    r = rank(active)
    if r < len(active):
        # highest Legendre orders first (too few distinct positions along an axis), and within
        # an order the rotations of the axes furthest from the base, then the rest
        rank_of = {name: i for i, name in enumerate(_priority(kin))}
        candidates = sorted(active, key=lambda j: (-params[j].order,
                                                   rank_of.get(params[j].name, len(rank_of))))
        for j in candidates:
            if r == len(active):
                break
            rest = [k for k in active if k != j]
            if rank(rest) == r:
                x, *_ = np.linalg.lstsq(scaled[:, rest], scaled[:, j], rcond=None)
                big = sorted(zip(np.abs(x), rest, strict=True), reverse=True)[:3]
                own = params[j].name
                axis = own[3] if own in SQUARENESS else own[2]
                fixed[params[j].label] = inseparable(
                    own, {params[k].name for w, k in big if w > 1e-6}, axis)
                active = rest
    return active, fixed


def identify(kin: Kinematics, commanded: np.ndarray, offset: np.ndarray, correction: np.ndarray,
             cov: np.ndarray, degree: int = 4, information: PointInformation | None = None
             ) -> ErrorMap:
    """Identify the error map from adjusted points.

    Parameters
    ----------
    kin : Kinematics
    commanded : (n, 3)
        Commanded machine coordinates of every point, mm.
    offset : (n, 3)
        Its reflector offset t, mm.
    correction : (n, 3)
        Adjusted − nominal (the measured error, in the adjustment's datum), mm.
    cov : (n, 3, 3)
        Covariance of the adjusted points, mm².
    degree : int
        Highest Legendre order (>= 2).
    information : PointInformation, optional
        The weight of the correlated adjusted points (:mod:`app.errormap.information`); without
        it the points are taken as independent with covariance ``cov`` (simulated points).
        ``cov`` is used for the rank analysis in either case (structural rank does not depend
        on the weights).
    """
    if degree < 2:
        raise ValueError("degree must be at least 2 (straightness starts at P2)")
    params = parameters(degree, kin=kin)
    A = design(kin, params, commanded, offset)  # (n, 3, P)
    L = np.linalg.cholesky(cov)  # C = L L^T; whiten with L^-1
    Aw = np.linalg.solve(L, A).reshape(-1, len(params))
    dw = np.linalg.solve(L, correction[:, :, None])[:, :, 0].ravel()
    active, fixed = resolve_rank(kin, params, Aw)
    kept = [params[j] for j in active]
    if information is None:
        sub = Aw[:, active]
        N = sub.T @ sub
        coef = np.linalg.solve(N, sub.T @ dw)
        rw = dw - sub @ coef
        chi2 = float(rw @ rw)
    else:
        coef, N, chi2 = _fit_correlated(A[:, :, active], correction, information,
                                        [p.name in FRAME for p in kept])
    cov_coef = np.linalg.inv(N)
    cov_coef = (cov_coef + cov_coef.T) / 2
    model = (A[:, :, active] @ coef)
    residual = correction - model
    dof = int(3 * len(correction) - len(active))
    # a rejected fit (5 % test): the residuals exceed the stated uncertainty, so the
    # covariance is scaled by the Birge ratio squared χ²/dof, as solve does for σ0²
    # (the estimate of the variance factor from the fit itself)
    scale = chi2 / dof if dof > 0 and chdtrc(dof, chi2) <= FIT_TEST_ALPHA and chi2 > dof else 1.0
    return ErrorMap(kin, degree, kept, coef, cov_coef * scale, fixed, residual, chi2, dof,
                    measured_error=correction, cov_scale=float(scale))


def identify_adjusted(kin: Kinematics, result, commanded: np.ndarray, offset: np.ndarray,
                      degree: int = 4, shift: np.ndarray | None = None,
                      centring: np.ndarray | None = None) -> ErrorMap:
    """The two-step map of a network adjustment ``result`` (``volmap map``, and the map
    ``volmap plan check`` predicts): its point corrections less ``shift`` (n, 3) mm (the
    scales' expansion, app/errormap/thermal.py eq. 2), fitted with the points' full weight
    (:func:`app.errormap.information.point_information`); ``centring`` (n,) mm, a 1σ position
    error of each point's reflector, is added to the points' covariance and weight
    (docs/errormap.md, "Reflector centring").

    Raises
    ------
    numpy.linalg.LinAlgError
        When the map cannot be identified.
    """
    from .information import point_information, with_point_variance

    correction = result.correction if shift is None else result.correction - shift
    cov, info = result.cov_points, point_information(result)
    if centring is not None:
        cov = cov + (np.asarray(centring, float) ** 2)[:, None, None] * np.eye(3)
        info = with_point_variance(info, np.asarray(centring, float) ** 2)
    return identify(kin, commanded, offset, correction, cov, degree, info)


def _fit_correlated(A: np.ndarray, d: np.ndarray, W: PointInformation, frame: list[bool]
                    ) -> tuple[np.ndarray, np.ndarray, float]:
    """Generalized least squares with the points' full weight W (singular on the datum).

    W's null space, the rigid motions of the points, is spanned by the frame columns F of the
    model, so W + k F Fᵀ (any k > 0) gives the same estimates of every non-frame parameter and
    the same χ² = rᵀ W r (the frame then takes the inner-constraint datum of the adjustment).
    Returns (coef, normal matrix, χ²).
    """
    F = A[:, :, np.flatnonzero(frame)]
    F = F / np.linalg.norm(F.reshape(-1, F.shape[2]), axis=0)
    k = float(np.trace(W.D.sum(axis=0))) / (3 * len(d))
    FA = np.einsum("nik,nij->kj", F, A)
    Fd = np.einsum("nik,ni->k", F, d)
    N = W.quad(A) + k * FA.T @ FA
    rhs = W.quad(A, d[:, :, None])[:, 0] + k * FA.T @ Fd
    scale = np.sqrt(np.diag(N))
    coef = np.linalg.solve(N / np.outer(scale, scale), rhs / scale) / scale
    r = d - A @ coef
    return coef, N, float(W.quad(r))


def grid(kin: Kinematics, pitch: dict[str, float]) -> np.ndarray:
    """Regular grid of commanded positions over the travel at the pitch, (n, 3) mm."""
    axes = []
    for a in AXES:
        lo, hi = kin.travel[a]
        axes.append(np.linspace(lo, hi, round((hi - lo) / pitch[a]) + 1))
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


__all__ = ["SQUARENESS", "ErrorMap", "grid", "identify"]
