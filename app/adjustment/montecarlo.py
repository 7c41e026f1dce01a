"""Monte Carlo check of the reported uncertainty: re-solve perturbed copies of the network.

Like SpatialAnalyzer's uncertainty field: observations are simulated from the adjusted network
(its computed values) plus noise drawn from each observation's sigma, re-adjusted, and the
scatter of the re-adjusted points is compared with the covariance the adjustment reported.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .model import computed
from .solve import AdjustmentResult, SolveOptions, adjust


@dataclass(frozen=True)
class MonteCarloResult:
    """Empirical 1-sigma per point and its ratio to the reported one.

    Attributes
    ----------
    runs : int
    u : ndarray, shape (n, 4)
        Empirical (ux, uy, uz, u) of the re-adjusted points, mm.
    ratio : ndarray, shape (n, 4)
        Empirical / reported.
    """

    runs: int
    u: np.ndarray
    ratio: np.ndarray

    def summary(self) -> dict:
        r = self.ratio[:, 3]
        return {"runs": self.runs, "ratio_median": float(np.median(r)),
                "ratio_min": float(r.min()), "ratio_max": float(r.max()),
                "empirical_u_median_mm": float(np.median(self.u[:, 3]))}


def monte_carlo(result: AdjustmentResult, options: SolveOptions, runs: int,
                seed: int = 0) -> MonteCarloResult:
    """Re-adjust ``runs`` copies of ``result.network`` with simulated noise.

    The noise of each observation is sigma_j * sqrt(covariance_scale), so that it matches the
    covariance that was reported; the copies are adjusted without blunder rejection. The model
    computes geometric lengths, which distance readings not compensated for the air are after
    division by the refractive index (``Network.refraction``): such a copy's readings are the
    computed values plus noise, times the index.
    """
    net = result.network
    clean, _, _ = computed(net, result.state)
    index = 1.0 if net.refraction is None else net.refraction
    sd = result.sigma * np.sqrt(result.covariance_scale)
    rng = np.random.default_rng(seed)
    options = replace(options, reject=False)
    sq = np.zeros((net.n_points, 3))
    for _ in range(runs):
        geometric = clean + sd * rng.standard_normal(len(sd))
        copy = replace(net, observed=geometric * index)
        dev = adjust(copy, options).state.points - result.state.points
        sq += dev**2
    var = sq / runs
    u = np.sqrt(np.column_stack([var, var.sum(axis=1)]))
    return MonteCarloResult(runs=runs, u=u, ratio=u / result.point_uncertainty)
