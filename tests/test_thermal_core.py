"""The scales' thermal expansion (app/errormap/thermal.py) against eq. (1)–(3) worked by hand,
element by element (no outer products): k_a = α_a (T_a − 20 °C), and

    cov(k_a, k_b) = α_a α_b [T_a ≡ T_b] u(T_a) u(T_b) + [α_a ≡ α_b] u(α_a) u(α_b) ΔT_a ΔT_b
                    + [α_a ≡ α_b][T_a ≡ T_b] u(α_a) u(α_b) u(T_a) u(T_b)

([x ≡ y]: one input quantity). Fast, for mutation testing (docs/testing.md); the Monte Carlo
check of eq. (3) against drawn inputs is tests/test_budget.py's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.errormap.thermal import REFERENCE_TEMPERATURE_C, ScaleExpansion, expansion_shift

A, UA = 11.5e-6, 1.0e-6
"""Steel: α and u(α), 1/K."""


def test_one_material_two_thermometers_by_hand() -> None:
    """X and Y read one thermometer (21.5 ± 0.1 °C), Z another (23 ± 0.2 °C); one steel for
    all three (α = 11.5 ± 1 ppm/K): X, Y fully correlated, Z shares only α with them."""
    s = ScaleExpansion((21.5, 21.5, 23.0), (0.1, 0.1, 0.2), (0, 0, 1),
                       (11.5, 11.5, 11.5), (1.0, 1.0, 1.0), (0, 0, 0))
    assert REFERENCE_TEMPERATURE_C == 20.0
    np.testing.assert_allclose(s.k(), [A * 1.5, A * 1.5, A * 3.0], rtol=1e-12, atol=0)
    xx = A * A * 0.1 * 0.1 + UA * UA * 1.5 * 1.5 + UA * UA * 0.1 * 0.1
    zz = A * A * 0.2 * 0.2 + UA * UA * 3.0 * 3.0 + UA * UA * 0.2 * 0.2
    xz = UA * UA * 1.5 * 3.0  # another thermometer: only α is shared
    want = [[xx, xx, xz], [xx, xx, xz], [xz, xz, zz]]
    np.testing.assert_allclose(s.cov_k(), want, rtol=1e-12, atol=0)
    d = s.as_dict()
    assert d["reference_temperature_c"] == 20.0 and d["corrected"] is True
    assert d["temperature_c"] == {"X": 21.5, "Y": 21.5, "Z": 23.0}
    assert d["temperature_u_c"] == {"X": 0.1, "Y": 0.1, "Z": 0.2}
    assert d["expansion_ppm_per_k"] == {"X": 11.5, "Y": 11.5, "Z": 11.5}
    assert d["expansion_u_ppm_per_k"] == {"X": 1.0, "Y": 1.0, "Z": 1.0}
    assert d["shared_temperature"] is False and d["shared_expansion"] is True
    # the correction is −k (the expansion taken off), ppm
    assert d["correction_ppm"] == pytest.approx({"X": -17.25, "Y": -17.25, "Z": -34.5},
                                                rel=1e-12)
    assert d["u_ppm"] == pytest.approx({"X": math.sqrt(xx) * 1e6, "Y": math.sqrt(xx) * 1e6,
                                        "Z": math.sqrt(zz) * 1e6}, rel=1e-12)
    r = round(xz / math.sqrt(xx * zz), 6)
    assert d["correlation"] == [[1.0, 1.0, r], [1.0, 1.0, r], [r, r, 1.0]]


def test_three_materials_one_thermometer_by_hand() -> None:
    """One thermometer (19 ± 0.3 °C, below 20: k < 0) and three scale materials: only the
    temperature is shared, so cov(k_x, k_y) = α_x α_y u²(T); each axis' own u² has the
    product term u²(α) u²(T)."""
    s = ScaleExpansion((19.0, 19.0, 19.0), (0.3, 0.3, 0.3), (0, 0, 0),
                       (11.5, 8.0, 0.5), (1.0, 0.5, 0.1), (0, 1, 2))
    a, ua = [11.5e-6, 8e-6, 0.5e-6], [1e-6, 0.5e-6, 0.1e-6]
    np.testing.assert_allclose(s.k(), [-v for v in a], rtol=1e-12, atol=0)
    cov = s.cov_k()
    for i in range(3):
        for j in range(3):
            want = a[i] * a[j] * 0.09
            if i == j:
                want += ua[i] ** 2 * 1.0 + ua[i] ** 2 * 0.09
            assert cov[i, j] == pytest.approx(want, rel=1e-12, abs=0), (i, j)
    d = s.as_dict()
    assert d["shared_temperature"] is True and d["shared_expansion"] is False
    assert d["correction_ppm"] == pytest.approx({"X": 11.5, "Y": 8.0, "Z": 0.5}, rel=1e-12)
    # the correlation to 6 decimals (here the 7th is not 0, so 6 is what is stated)
    r = cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1])
    assert round(r, 6) != round(r, 7)
    assert d["correlation"][0][1] == round(r, 6) and d["correlation"][0][0] == 1.0


def test_an_axis_without_uncertainty_has_no_correlation() -> None:
    """X at exactly 20 °C with u(T) = 0: k_x = 0 ± 0 (every term of eq. 3 vanishes), so its
    correlation row is 0, not NaN (0/0), the other axes' as before."""
    s = ScaleExpansion((20.0, 21.0, 21.0), (0.0, 0.1, 0.1), (0, 1, 1),
                       (11.5, 11.5, 11.5), (1.0, 1.0, 1.0), (0, 0, 0))
    assert s.cov_k()[0].tolist() == [0.0, 0.0, 0.0]
    d = s.as_dict()
    assert d["u_ppm"]["X"] == 0.0
    assert d["correlation"][0] == [0.0, 0.0, 0.0]
    assert d["correlation"][1] == [0.0, 1.0, 1.0]


def test_the_expansion_shift_is_k_times_the_distance_from_the_reference() -> None:
    """Σ_a k_a (q_a − q_ref,a) e_a of eq. (2), mm: one position or several."""
    k = np.array([10e-6, -5e-6, 2e-6])
    ref = (100.0, -50.0, 0.0)
    got = expansion_shift([600.0, 350.0, -400.0], k, ref)
    np.testing.assert_allclose(got, [[500.0 * 10e-6, 400.0 * -5e-6, -400.0 * 2e-6]],
                               rtol=1e-12, atol=0)
    many = expansion_shift(np.array([[100.0, -50.0, 0.0], [1100.0, 950.0, 1000.0]]), k,
                           np.array(ref))
    np.testing.assert_allclose(many, [[0.0, 0.0, 0.0], [1e-2, -5e-3, 2e-3]], rtol=1e-12,
                               atol=1e-18)
