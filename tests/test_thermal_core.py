"""The scales' thermal expansion (app/errormap/thermal.py) against eq. (1)–(3) worked by hand,
element by element (no outer products): k_a = α_a (T_a − 20 °C), and

    cov(k_a, k_b) = α_a α_b [T_a ≡ T_b] u(T_a) u(T_b) + [α_a ≡ α_b] u(α_a) u(α_b) ΔT_a ΔT_b
                    + [α_a ≡ α_b][T_a ≡ T_b] u(α_a) u(α_b) u(T_a) u(T_b)

([x ≡ y]: one input quantity). Fast, for mutation testing (docs/testing.md); the Monte Carlo
check of eq. (3) against drawn inputs is tests/test_budget.py's.
"""

from __future__ import annotations

import dataclasses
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


SCALE_ARM = {"EXX[P1]": ("X", 750.0), "EYY[P1]": ("Y", 600.0), "EZZ[P1]": ("Z", 500.0)}
"""A stretch k of an axis about the reference 0 (tests/helpers_hand_maps: X 0..1500, Y 0..1200,
Z −1000..0 mm) is the positioning error k q, which the axis' Legendre order 1 holds as
c (P1(u) − P1(u_ref)) = c · 2 q / (hi − lo): c = k (hi − lo) / 2, the arm (mm) here."""

TWO_THERMOMETERS = ScaleExpansion((21.5, 21.5, 23.0), (0.1, 0.1, 0.2), (0, 0, 1),
                                  (11.5, 11.5, 11.5), (1.0, 1.0, 1.0), (0, 0, 0))
"""The first test's inputs: X, Y on one thermometer, Z on another, one steel."""


def _solver(truth: dict[str, float], calls: list[np.ndarray] | None = None):
    """``solve_k`` of a machine whose error at 20 °C is ``truth``: the map of the measured
    errors less the expansion shift of k (eq. 2) has each P1 of ``SCALE_ARM`` less arm · k_a
    (linear in k, as the map fit is); records each k it is asked for."""
    from helpers_hand_maps import map_of

    axis = {"X": 0, "Y": 1, "Z": 2}

    def solve_k(k: np.ndarray):
        k = np.array(k, float)
        if calls is not None:
            calls.append(k)
        values = dict(truth)
        for label, (a, arm) in SCALE_ARM.items():
            values[label] = values.get(label, 0.0) - arm * k[axis[a]]
        return map_of(values)

    return solve_k


def test_with_expansion_u_adds_g_cov_k_gt_by_hand() -> None:
    """G = ∂θ/∂k by re-solving at k and at k + 1 ppm per axis (4 solves, in that order), here
    −arm on the axis' own P1 and 0 elsewhere; C_B = G cov(k) Gᵀ written out element by element
    (GUM 5.2.2, the law of propagation for correlated inputs) with cov(k) of eq. 3 by hand:
    X, Y one thermometer and one steel (fully correlated), Z only the steel. The map's own
    covariance is kept and the coefficients are those of the map passed in."""
    from helpers_hand_maps import map_of

    from app.errormap.thermal import with_expansion_u

    truth = {"EXX[P1]": 4e-3, "EYY[P1]": -2e-3, "EZZ[P1]": 1e-3, "EC0Y": 5e-6}
    calls: list[np.ndarray] = []
    m = map_of({**truth, "EXX[P1]": 3.9e-3}, {"EXX[P1]": 1e-8, "EC0Y": 1e-12},
               {("EXX[P1]", "EC0Y"): 2e-11})
    got, G = with_expansion_u(m, _solver(truth, calls), TWO_THERMOMETERS)
    k = np.array([A * 1.5, A * 1.5, A * 3.0])
    assert len(calls) == 4
    np.testing.assert_allclose(calls[0], k, rtol=0, atol=1e-18)
    for a in range(3):
        moved = k.copy()
        moved[a] += 1e-6
        np.testing.assert_allclose(calls[1 + a], moved, rtol=0, atol=1e-18)
    labels = [p.label for p in m.params]
    want_g = np.zeros((len(labels), 3))
    for label, (a, arm) in SCALE_ARM.items():
        want_g[labels.index(label), "XYZ".index(a)] = -arm
    assert G.shape == (len(labels), 3)
    np.testing.assert_allclose(G, want_g, rtol=0, atol=1e-6)  # 1e-9 of the arms
    xx = A * A * 0.1 * 0.1 + UA * UA * 1.5 * 1.5 + UA * UA * 0.1 * 0.1
    zz = A * A * 0.2 * 0.2 + UA * UA * 3.0 * 3.0 + UA * UA * 0.2 * 0.2
    xz = UA * UA * 1.5 * 3.0
    cov_k = {("X", "X"): xx, ("X", "Y"): xx, ("Y", "Y"): xx, ("X", "Z"): xz, ("Y", "Z"): xz,
             ("Z", "Z"): zz}
    want = np.array(m.cov, float)
    for li, (ai, arm_i) in SCALE_ARM.items():
        for lj, (aj, arm_j) in SCALE_ARM.items():
            want[labels.index(li), labels.index(lj)] += (
                (-arm_i) * cov_k[tuple(sorted((ai, aj)))] * (-arm_j))
    np.testing.assert_allclose(got.cov, want, rtol=1e-8, atol=1e-20)
    assert got.cov[labels.index("EXX[P1]"), labels.index("EZZ[P1]")] == pytest.approx(
        750.0 * 500.0 * xz, rel=1e-8)
    np.testing.assert_array_equal(got.coef, m.coef)
    assert [p.label for p in got.params] == labels


def test_with_expansion_u_without_a_sensitivity_leaves_the_map() -> None:
    """When a re-solved map has other parameters (its rank decisions differed) no G can be
    formed: the map passed in comes back unchanged, with None, whichever axis it was."""
    from app.errormap.thermal import with_expansion_u

    plain = _solver({"EXX[P1]": 4e-3})
    for axis in range(3):
        def solve_k(k: np.ndarray, axis: int = axis):
            m = plain(k)
            if k[axis] != TWO_THERMOMETERS.k()[axis]:  # this axis moved: one parameter less
                return dataclasses.replace(m, params=m.params[:-1], coef=m.coef[:-1],
                                           cov=m.cov[:-1, :-1])
            return m

        m = plain(TWO_THERMOMETERS.k())
        got, G = with_expansion_u(m, solve_k, TWO_THERMOMETERS)
        assert got is m and G is None, axis


def test_with_expansion_u_is_the_spread_of_drawn_temperatures_and_coefficients() -> None:
    """Monte Carlo (GUM Supplement 1 style): 20000 draws of the two thermometers' readings
    and the one steel's α (normal, the stated u; independent), k_a = α (T_a − 20), and the map
    solved for each k; the spread of the three scale parameters against the u
    ``with_expansion_u`` states. For n draws the sample variance s² has standard error
    √((m₄ − s⁴)/n) (m₄ the fourth central moment, estimated: k is a product, not normal), the
    sample covariance √(var((x − x̄)(y − ȳ))/n); each ratio z is then normal to well below
    the limit, and 4 checks at two-sided α = 0.001/4 (Bonferroni) fail a right u at most 0.1 %
    of the time (|z| < 3.66; over seeds 0–2399 the z of each check had sd 1.00–1.01 and none
    reached the limit)."""
    from scipy.special import ndtri

    from app.errormap.thermal import with_expansion_u

    truth = {"EXX[P1]": 4e-3, "EYY[P1]": -2e-3, "EZZ[P1]": 1e-3}
    solve_k = _solver(truth)
    m0 = solve_k(TWO_THERMOMETERS.k())
    got, _ = with_expansion_u(m0, solve_k, TWO_THERMOMETERS)
    labels = [p.label for p in m0.params]
    idx = [labels.index(lab) for lab in SCALE_ARM]
    rng = np.random.default_rng(16)
    n = 20000
    t1, t2 = rng.normal(21.5, 0.1, n), rng.normal(23.0, 0.2, n)
    alpha = rng.normal(11.5e-6, 1.0e-6, n)
    k = np.column_stack([alpha * (t1 - 20.0), alpha * (t1 - 20.0), alpha * (t2 - 20.0)])
    arms = np.array([arm for _, arm in SCALE_ARM.values()])
    theta = np.array([truth[lab] for lab in SCALE_ARM]) - k * arms  # the solver, vectorised
    np.testing.assert_allclose(solve_k(k[7]).coef[idx], theta[7], rtol=1e-12)
    d = theta - theta.mean(axis=0)
    limit = -float(ndtri(0.001 / 8))
    assert limit == pytest.approx(3.66, abs=0.005)
    checks = [(0, 0), (1, 1), (2, 2), (0, 2)]
    for i, j in checks:
        prod = d[:, i] * d[:, j]
        s = prod.sum() / (n - 1)
        se = prod.std() / math.sqrt(n) if i != j else math.sqrt(
            (np.mean(d[:, i] ** 4) - s * s) / n)
        z = (s - got.cov[idx[i], idx[j]]) / se
        assert abs(z) < limit, (i, j, z)


def test_axes_on_both_sides_of_20_c_are_anticorrelated_through_the_shared_alpha() -> None:
    """One steel, two thermometers: X at 21.5 °C, Z at 18.5 °C (below 20). An α drawn high
    makes k_X larger and k_Z more negative: cov(k_X, k_Z) = u²(α) (T_X − 20)(T_Z − 20) < 0
    (review 6, TH2: the sign of ΔT was dropped, which made it positive)."""
    s = ScaleExpansion((21.5, 21.5, 18.5), (0.1, 0.1, 0.2), (0, 0, 1),
                       (11.5, 11.5, 11.5), (1.0, 1.0, 1.0), (0, 0, 0))
    xz = UA * UA * 1.5 * -1.5
    assert s.cov_k()[0, 2] == pytest.approx(xz, rel=1e-12) and xz < 0
    assert s.cov_k()[2, 0] == s.cov_k()[0, 2]
    # the spread of k over drawn inputs says the same (correlation −0.9x, not +)
    rng = np.random.default_rng(5)
    n = 200_000
    alpha = A + UA * rng.standard_normal(n)
    t1, t2 = 21.5 + 0.1 * rng.standard_normal(n), 18.5 + 0.2 * rng.standard_normal(n)
    drawn = np.cov(alpha * (t1 - 20.0), alpha * (t2 - 20.0))[0, 1]
    # the sample covariance of n draws: its sd ~ sqrt((var_x var_z + cov²) / n), 5 sd at most
    vx, vz = s.cov_k()[0, 0], s.cov_k()[2, 2]
    assert abs(drawn - xz) < 5 * math.sqrt((vx * vz + xz * xz) / n)
