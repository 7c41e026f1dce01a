"""The information (inverse covariance) of the adjusted points, correlations included.

The adjustment reports every point's own 3×3 covariance; the points are correlated through the
common stations and dead paths, so a fit to the points that uses only those blocks weighs them
wrongly and its χ² does not follow the χ² distribution (on the seed-000 example χ²/dof = 0.6).
The correct weight of the adjusted point corrections is the Schur complement of the station
unknowns in the normal equations at the solution (Gauss-Markov: eliminating nuisance unknowns)::

    W = N_pp − N_ps N_ss⁻¹ N_sp                       (3n × 3n, a priori σ0 = 1)

whose null space is the datum (rigid motions of the points): fitting the points with a model
that contains the frame terms, W gives the same estimates and χ² as constraining the network
adjustment itself to the model (the χ² is the increase of the adjustment's Ω).
W is kept factored: W = D − B Bᵀ with D block diagonal (3×3 per point) and B = N_ps L⁻ᵀ
(N_ss = L Lᵀ), so products with it are O(n q).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PointInformation:
    """W = D − B Bᵀ (module docstring), already divided by the adjustment's covariance scale.

    Attributes
    ----------
    D : ndarray, shape (n, 3, 3)
        Every point's normal block, mm⁻².
    B : ndarray, shape (3 n, q)
        N_ps L⁻ᵀ, mm⁻¹ (per station unknown).
    """

    D: np.ndarray
    B: np.ndarray

    def quad(self, X: np.ndarray, Y: np.ndarray | None = None) -> np.ndarray:
        """Xᵀ W Y for X, Y of shape (n, 3, k) (or (n, 3)); Y defaults to X.

        The block-diagonal part Σ_n X_nᵀ D_n Y_n as one product (X as 3n × k)ᵀ (D Y as
        3n × k): the same sum as ``einsum("nia,nij,njb->ab", X, D, Y)`` in another order
        (equal to rounding), whose three-operand loop did n·9·k² products without BLAS:
        23 → 1.5 ms for a 500-point map's normal matrix (bench/einsum_products.py)."""
        X3 = X if X.ndim == 3 else X[:, :, None]
        Y3 = X3 if Y is None else (Y if Y.ndim == 3 else Y[:, :, None])
        n = len(X3)
        Xf, Yf = X3.reshape(3 * n, -1), Y3.reshape(3 * n, -1)
        DY = np.matmul(self.D, Y3).reshape(3 * n, -1)
        out = Xf.T @ DY - (self.B.T @ Xf).T @ (self.B.T @ Yf)
        return out if X.ndim == 3 else out[0, 0]


def with_point_variance(info: PointInformation, var: np.ndarray) -> PointInformation:
    """The weight of the points when every point i also has an independent isotropic position
    error of variance var_i (mm², e.g. the reflector's centring in its mount): the covariance
    W⁺ + U, U = diag(var_i I₃), has the weight W' = W (I + U W)⁻¹ (W⁺ the points' covariance
    from the adjustment; the datum, W's null space, stays W''s). Kept factored, W' = D' − B'B'ᵀ:
    with E = I + U D (block diagonal) and M = I − Bᵀ U E⁻¹ B (Woodbury),

        D' = E⁻¹ D,    B' = E⁻¹ B L⁻ᵀ,    M = L Lᵀ,

    so the cost stays O(n q²).

    Parameters
    ----------
    info : PointInformation
    var : ndarray, shape (n,)
        mm² per coordinate; 0 leaves the point's weight as it is.
    """
    var = np.asarray(var, float)
    E = np.eye(3) + var[:, None, None] * info.D
    Einv = np.linalg.inv(E)
    D = Einv @ info.D
    n, q = len(var), info.B.shape[1]
    EB = np.einsum("nij,njk->nik", Einv, info.B.reshape(n, 3, q)).reshape(3 * n, q)
    M = np.eye(q) - info.B.T @ (np.repeat(var, 3)[:, None] * EB)
    L = np.linalg.cholesky((M + M.T) / 2)
    B = np.linalg.solve(L, EB.T).T
    return PointInformation((D + D.transpose(0, 2, 1)) / 2, B)


def point_information(result) -> PointInformation:
    """W of the adjusted points of an :class:`app.adjustment.solve.AdjustmentResult`."""
    from app.adjustment.layout import Layout
    from app.adjustment.model import linearize
    from app.adjustment.sparse import point_blocks, station_normals

    net = result.network
    lin = linearize(net, result.state, result.sigma)
    layout = Layout.of(net)
    n, q = net.n_points, layout.q
    D = point_blocks(net, lin).transpose(2, 0, 1)  # (n, 3, 3)
    values = [layout.values(g, lin) for g in layout.groups]
    Nps = np.zeros((n, 3, q))
    for g, vals in zip(layout.groups, values, strict=True):
        # N_ps,i = Σ_j a_j c_jᵀ; a group (segment, kind) observes each point at most once
        Nps[np.ix_(g.points, [0, 1, 2], g.columns)] += lin.a[g.index][:, :, None] * \
            vals[:, None, :]
    Nss, _ = station_normals(lin, layout, values)
    # N_ss⁻¹ through its eigen-decomposition (symmetric PSD; a station unknown without any
    # information would be a zero eigenvalue and is left out, like a pseudo-inverse)
    s, V = np.linalg.eigh(Nss)
    keep = s > 1e-12 * s.max()
    B = Nps.reshape(3 * n, q) @ (V[:, keep] / np.sqrt(s[keep]))
    scale = float(result.covariance_scale)
    return PointInformation(D / scale, B / np.sqrt(scale))
