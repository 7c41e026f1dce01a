"""The tracker's scale uncertainty as a Type B contribution to the map's covariance.

A common scale error s of the tracker (its calibration, the air's refractive index) changes
every distance by s·d (relative distances too: (1 + s)(L − L0) = (1 + s)·d). It is shared by all
readings, so it does not average out and the adjustment cannot see it (a network scaled by
1 + s fits scaled distances exactly). Its effect on the map is found by re-solving: the map's
parameters from the distances × (1 + s_step) less those from the distances as read, divided by
s_step, is the sensitivity g = ∂θ/∂s (the problem is linear in s to first order, and both maps
are solved with identical settings, so everything else cancels). The Type B covariance of a
standard uncertainty u_s is then (GUM 5.1.2, one input quantity)

    C_B = u_s² · g gᵀ,

added to the map's covariance (C = C_A + C_B): every u that is propagated from the covariance —
components, volumetric error, verdict, exports — includes it. The effect is mostly a scale of the
positions: EXX, EYY, EZZ gain a slope of s (``test_traceability`` measures it).

Pure: arrays in, arrays out; the caller passes the solver as a function.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from app.adjustment.network import DISTANCE, Network

S_STEP = 1e-6
"""The scale step of the re-solve, 1 ppm: far above rounding (1e-16 of 2 m is 2e-13 mm) and
small enough that second-order terms (s² · d ≈ 2e-9 mm) are nothing."""


def scaled(net: Network, s: float) -> Network:
    """``net`` with every distance observation × (1 + s) (angles unchanged)."""
    observed = np.where(net.obs_kind == DISTANCE, net.observed * (1.0 + s), net.observed)
    return dataclasses.replace(net, observed=observed)


def sensitivity(solve_at: Callable[[float], object], step: float = S_STEP, base=None
                ) -> np.ndarray | None:
    """g = ∂θ/∂x of the map's parameters θ with respect to one input quantity x, by re-solving.

    ``solve_at(x)`` is the map with the input moved by x from its estimate (``solve_at(0)``
    the map as reported); g = (θ(step) − θ(0)) / step (GUM 5.1.3: the sensitivity
    coefficient, here evaluated numerically; the maps are linear in x to first order).

    Parameters
    ----------
    solve_at : callable
        float -> ErrorMap.
    step : float
        The step of x, in x's unit (dimensionless for a scale).
    base : ErrorMap, optional
        ``solve_at(0)`` when the caller has it (several inputs re-solved from one base).

    Returns
    -------
    ndarray of shape (P,), per unit of x, or None when the two maps do not have the same
    parameters (the rank decisions differed: no sensitivity can be formed).
    """
    base = solve_at(0.0) if base is None else base
    moved = solve_at(step)
    if [p.label for p in base.params] != [p.label for p in moved.params]:
        return None
    return (np.asarray(moved.coef, float) - np.asarray(base.coef, float)) / step


def scale_sensitivity(solve: Callable[[Network], object], net: Network,
                      s_step: float = S_STEP) -> np.ndarray | None:
    """g = ∂θ/∂s of the map's parameters θ (per unit scale, i.e. per 1 = 1e6 ppm): the map
    re-solved with the distances × (1 + s_step), :func:`sensitivity`.

    Parameters
    ----------
    solve : callable
        Network -> ErrorMap (the map as the caller makes it).
    net : Network
    s_step : float
        The scale step, dimensionless.
    """
    return sensitivity(lambda s: solve(scaled(net, s)), s_step)


def with_type_b(m, G: np.ndarray, cov_inputs: np.ndarray):
    """The map ``m`` with C_B = G C_x Gᵀ added to its covariance (GUM 5.1.2 for input
    quantities x with covariance C_x, GUM 5.2.2 when they are correlated).

    Parameters
    ----------
    m : ErrorMap
    G : ndarray, shape (P, K)
        Sensitivities ∂θ/∂x_k, one column per input quantity.
    cov_inputs : ndarray, shape (K, K)
        Covariance of the input quantities, in their units squared.
    """
    G = np.asarray(G, float).reshape(len(m.coef), -1)
    cx = np.asarray(cov_inputs, float).reshape(G.shape[1], G.shape[1])
    added = G @ cx @ G.T
    # a factor F of what is added (F Fᵀ = G C_x Gᵀ), kept beside it: the volumetric figures
    # take the Birge factor out of the fit's own covariance, never out of this
    lam, vec = np.linalg.eigh((cx + cx.T) / 2)
    factor = G @ (vec * np.sqrt(np.clip(lam, 0.0, None)))
    before = getattr(m, "cov_type_b", None)
    if before is not None:
        factor = np.hstack([np.asarray(before, float), factor])
    return dataclasses.replace(m, cov=np.asarray(m.cov, float) + (added + added.T) / 2,
                               cov_type_b=factor)


def with_scale_uncertainty(m, g: np.ndarray, u_scale: float):
    """The map ``m`` with C_B = u_scale² g gᵀ added to its covariance (u_scale dimensionless,
    e.g. 0.2e-6 for 0.2 ppm)."""
    return with_type_b(m, np.asarray(g, float)[:, None], np.array([[u_scale**2]]))


__all__ = ["S_STEP", "scale_sensitivity", "scaled", "sensitivity", "with_scale_uncertainty",
           "with_type_b"]
