"""The map at 20 °C: correction of the machine's scales' thermal expansion and its Type B u.

The lengths a calibration states are those at 20 °C (ISO 1). A machine measured at a scale
temperature T_a ≠ 20 °C has its axis-a scale longer by the factor 1 + k_a,

    k_a = α_a · (T_a − 20 °C)                                                    (1)

(α_a the scale's linear expansion coefficient, 1/K). The read head reads q where the graduation
q sits at q_ref + (1 + k_a)(q − q_ref), so the tracker (true lengths) sees the positioning
error of axis a grown by k_a·(q − q_ref): e_T = e_20 + k_a (q − q_ref) e_a. volmap **corrects**
for it (GUM 3.2.4: the result is corrected for recognized systematic effects): the measured
errors are taken as

    d_20 = d_T − Σ_a k_a (q_a − q_ref,a) e_a                                       (2)

before the map is fitted, so the map, the measured and after-compensation errors and every
export are those of the machine at 20 °C (the ISO 230-2 "nominal differential expansion"
correction, the laser's being zero). The fixed point q_ref (the machine file's reference, where
every component is zero) only changes a constant, which the zero at the reference removes.

The correction's uncertainty is Type B (GUM 4.3). Its input quantities are the temperatures
and the expansion coefficients, independent of each other; axes whose value is given once
(one number for all three axes) share one input quantity, so their k are correlated. For
independent x₁ = α, x₂ = T the covariance of the products (1) is exactly (GUM 5.1.2 with its
Note's higher-order term u²(α)u²(T) for a product)

    cov(k_a, k_b) = α_a α_b [T_a ≡ T_b] u²(T) + [α_a ≡ α_b] u²(α) (T_a − 20)(T_b − 20)
                    + [α_a ≡ α_b][T_a ≡ T_b] u²(α) u²(T)                              (3)

([x ≡ y]: 1 when the two are one input quantity), so for one axis
u²(k) = (T − 20)² u²(α) + α² u²(T) + u²(α) u²(T). It enters the map's covariance as
C_B = G cov(k) Gᵀ with G = ∂θ/∂k from re-solving the map with the commanded coordinates of
each axis scaled by 1 ppm about the reference (:func:`app.errormap.scale.sensitivity`, the
same re-solving as the tracker's scale).

Pure: arrays in, arrays out.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.errormap.model import AXES

REFERENCE_TEMPERATURE_C = 20.0
"""ISO 1:2016: the standard reference temperature for geometrical product specification."""


@dataclass(frozen=True)
class ScaleExpansion:
    """The machine's scale temperatures and expansion coefficients, per axis X, Y, Z.

    Attributes
    ----------
    temperature_c, temperature_u_c : (float, float, float)
        Scale temperature and its standard uncertainty, °C and K.
    temperature_input : (int, int, int)
        Which input quantity each axis' temperature is: equal numbers are one measured value
        (one thermometer for all axes: (0, 0, 0); one per scale: (0, 1, 2)).
    alpha_ppm_per_k, alpha_u_ppm_per_k : (float, float, float)
        Expansion coefficient and its standard uncertainty, 1e-6/K.
    alpha_input : (int, int, int)
        As ``temperature_input`` for the coefficients (one material: (0, 0, 0)).
    """

    temperature_c: tuple[float, float, float]
    temperature_u_c: tuple[float, float, float]
    temperature_input: tuple[int, int, int]
    alpha_ppm_per_k: tuple[float, float, float]
    alpha_u_ppm_per_k: tuple[float, float, float]
    alpha_input: tuple[int, int, int]

    def k(self) -> np.ndarray:
        """k_a of eq. (1), dimensionless, shape (3,)."""
        return (np.asarray(self.alpha_ppm_per_k) * 1e-6
                * (np.asarray(self.temperature_c) - REFERENCE_TEMPERATURE_C))

    def cov_k(self) -> np.ndarray:
        """cov(k_a, k_b) of eq. (3), shape (3, 3)."""
        a = np.asarray(self.alpha_ppm_per_k) * 1e-6
        ua = np.asarray(self.alpha_u_ppm_per_k) * 1e-6
        dt = np.asarray(self.temperature_c) - REFERENCE_TEMPERATURE_C
        ut = np.asarray(self.temperature_u_c, float)
        same_t = np.equal.outer(self.temperature_input, self.temperature_input)
        same_a = np.equal.outer(self.alpha_input, self.alpha_input)
        # one input quantity has one u: the axes sharing it carry the same value
        return (same_t * np.outer(a, a) * np.outer(ut, ut)
                + same_a * np.outer(ua, ua) * np.outer(dt, dt)
                + same_a * same_t * np.outer(ua * ut, ua * ut))

    def as_dict(self) -> dict:
        """summary.json's ``thermal``: inputs, k and u(k) per axis (ppm)."""
        k, cov = self.k(), self.cov_k()
        return {"reference_temperature_c": REFERENCE_TEMPERATURE_C,
                "corrected": True,
                "temperature_c": dict(zip(AXES, self.temperature_c, strict=True)),
                "temperature_u_c": dict(zip(AXES, self.temperature_u_c, strict=True)),
                "expansion_ppm_per_k": dict(zip(AXES, self.alpha_ppm_per_k, strict=True)),
                "expansion_u_ppm_per_k": dict(zip(AXES, self.alpha_u_ppm_per_k,
                                                  strict=True)),
                "shared_temperature": len(set(self.temperature_input)) == 1,
                "shared_expansion": len(set(self.alpha_input)) == 1,
                "correction_ppm": {a: float(-k[i] * 1e6) for i, a in enumerate(AXES)},
                "u_ppm": {a: float(np.sqrt(cov[i, i]) * 1e6) for i, a in enumerate(AXES)},
                "correlation": np.round(cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov))
                                                      + 1e-300), 6).tolist()}


def expansion_shift(commanded: np.ndarray, k: np.ndarray,
                    reference: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """Σ_a k_a (q_a − q_ref,a) e_a of eq. (2) at the commanded positions, (n, 3) mm: what the
    expansion adds to the measured error (actual − nominal) of every point."""
    commanded = np.atleast_2d(np.asarray(commanded, float))
    return (commanded - np.asarray(reference, float)) * np.asarray(k, float)


def with_expansion_u(m, solve_k: Callable[[np.ndarray], object], expansion: ScaleExpansion):
    """(map ``m`` with the expansion correction's Type B covariance C_B = G cov(k) Gᵀ added,
    G = ∂θ/∂k (P, 3)), or (m, None) when a re-solved map differs in its parameters.

    ``solve_k(k)``: the map corrected by the expansion shift of k (3,) (eq. 2); G by re-solving
    at k + 1 ppm per axis (:func:`app.errormap.scale.sensitivity`). ``volmap map`` and the
    prediction of ``volmap plan check`` both use it."""
    from app.errormap.scale import sensitivity, with_type_b

    k = expansion.k()
    base = solve_k(k)
    columns = [sensitivity(lambda x, a=a: solve_k(k + x * np.eye(3)[a]), base=base)
               for a in range(3)]
    if any(g is None for g in columns):
        return m, None
    G = np.column_stack(columns)
    return with_type_b(m, G, expansion.cov_k()), G


__all__ = ["REFERENCE_TEMPERATURE_C", "ScaleExpansion", "expansion_shift", "with_expansion_u"]
