"""Error maps with hand-set parameters, for tests that compute their figures by hand
(tests/test_volumetric_core.py, tests/test_datum_core.py).

A machine whose tool chain is X, Y, Z (base → X → Y → Z → tool; DESIGN.md's lever arms
r_X = (0, y, z) + t, r_Y = (0, 0, z) + t, r_Z = t), travel X 0..1500, Y 0..1200, Z −1000..0 mm,
reference (0, 0, 0), Legendre basis: a component's order-k parameter c contributes
c (P_k(u) − P_k(u_ref)), u = 2 (q − lo) / (hi − lo) − 1 (app/errormap/model.basis).
"""

from __future__ import annotations

import itertools

import numpy as np

from app.errormap.identify import ErrorMap
from app.errormap.model import Kinematics, parameters

TRAVEL = {"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
KIN = Kinematics(("X", "Y", "Z"), (), TRAVEL, (0.0, 0.0, 0.0))
PITCH = {"X": 100.0, "Y": 100.0, "Z": 100.0}


def map_of(values: dict[str, float], var: dict[str, float] | None = None,
           cov: dict[tuple[str, str], float] | None = None, degree: int = 2) -> ErrorMap:
    """A degree-``degree`` map of KIN whose parameters are 0 ± 0 but ``values`` (label -> mm or
    rad), with variances ``var`` and covariances ``cov`` between labels; its model fit
    passed."""
    params = parameters(degree, kin=KIN)
    at = {p.label: i for i, p in enumerate(params)}
    coef, C = np.zeros(len(params)), np.zeros((len(params), len(params)))
    for label, v in values.items():
        coef[at[label]] = v
    for label, v in (var or {}).items():
        C[at[label], at[label]] = v
    for (p, q), v in (cov or {}).items():
        C[at[p], at[q]] = C[at[q], at[p]] = v
    # a fit whose χ² test passed (χ² 10 for 20 dof): no lack-of-fit term in the volumetric u
    return ErrorMap(KIN, degree, params, coef, C, {}, np.zeros((0, 3)), 10.0, 20)


def composite_gauss(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Composite 2-point Gauss-Legendre over the intervals between the nodes ``q`` from
    ``numpy.polynomial.legendre.leggauss(2)``: on [a, b] its points mapped by
    x ↦ (a + b)/2 + (b − a)/2 · x and its weights × (b − a)/2, interval after interval."""
    x, w = np.polynomial.legendre.leggauss(2)
    pairs = list(itertools.pairwise(np.asarray(q, float)))
    return (np.concatenate([(a + b) / 2 + (b - a) / 2 * x for a, b in pairs]),
            np.concatenate([(b - a) / 2 * w for a, b in pairs]))
