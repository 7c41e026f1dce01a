"""reports/decision.py against hand-computed values and textbook formulas (no volmap code in the
expectations): the χ² of a difference with its rank, Šidák's level, ISO 14253-1 with U = 2u.
Fast and exact, so mutation testing can run it for every mutant (docs/testing.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2, norm

from reports.decision import RANK_RTOL, ChiSquare, chi_square, iso14253, normal_isf, sidak


def test_full_rank_chi_square_is_d_c_inverse_d() -> None:
    """T = dᵀ C⁻¹ d (np.linalg.solve), dof = n, p = P(χ²(n) > T) (scipy.stats)."""
    rng = np.random.default_rng(7)
    a = rng.normal(size=(4, 4)) * [1e-3, 2.0, 30.0, 1e-6]  # mixed units: mm, µrad, ...
    cov = a @ a.T + np.diag([1e-7, 1.0, 4.0, 1e-13])
    d = rng.normal(size=4) * np.sqrt(np.diag(cov))
    got = chi_square(d, cov)
    t = float(d @ np.linalg.solve(cov, d))
    assert got.statistic == pytest.approx(t, rel=1e-9)
    assert got.dof == 4
    assert got.p_value == pytest.approx(chi2.sf(t, 4), rel=1e-9)


def test_hand_computed_two_by_two() -> None:
    """C = [[4, 2], [2, 9]], d = (2, 3): C⁻¹ = [[9, −2], [−2, 4]] / 32, T = (36 − 24 + 36) / 32."""
    got = chi_square([2.0, 3.0], [[4.0, 2.0], [2.0, 9.0]])
    assert got.statistic == pytest.approx(48.0 / 32.0, rel=1e-12)
    assert got.dof == 2
    assert got.p_value == pytest.approx(np.exp(-48.0 / 64.0), rel=1e-12)  # χ²(2): e^(−T/2)


def test_a_parameter_shared_only_through_a_constraint_drops_one_dof() -> None:
    """Two copies of one quantity (correlation 1): rank 1, T = (d/σ)² of the common value; a
    third parameter of zero variance is left out."""
    cov = np.array([[4.0, 4.0, 0.0], [4.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    got = chi_square([3.0, 3.0, 5.0], cov)
    assert got.dof == 1
    assert got.statistic == pytest.approx(9.0 / 4.0, rel=1e-9)
    assert got.p_value == pytest.approx(chi2.sf(9.0 / 4.0, 1), rel=1e-9)


def test_small_but_real_eigenvalues_are_kept() -> None:
    """Correlation 1 − 1e-6 (eigenvalue 1e-6 ≫ RANK_RTOL): two dof, T = dᵀ C⁻¹ d exactly."""
    assert RANK_RTOL < 1e-6
    rho = 1.0 - 1e-6
    cov = np.array([[1.0, rho], [rho, 1.0]])
    d = np.array([1.0, -1.0]) * 1e-3
    got = chi_square(d, cov)
    assert got.dof == 2
    assert got.statistic == pytest.approx(float(d @ np.linalg.solve(cov, d)), rel=1e-6)


def test_asymmetric_rounding_of_the_covariance_is_symmetrised() -> None:
    """C and C + skew give the same T (only the symmetric part is a covariance)."""
    cov = np.array([[2.0, 0.5], [0.5, 1.0]])
    skew = np.array([[0.0, 0.3], [-0.3, 0.0]])
    d = np.array([1.0, 2.0])
    assert chi_square(d, cov + skew).statistic == pytest.approx(chi_square(d, cov).statistic,
                                                                rel=1e-12)


@pytest.mark.parametrize("d, cov", [(np.zeros(0), np.zeros((0, 0))),
                                    (np.array([1.0, 2.0]), np.zeros((2, 2)))])
def test_an_empty_test_never_rejects(d, cov) -> None:
    assert chi_square(d, cov) == ChiSquare(0.0, 0, 1.0)


def test_normal_isf_is_scipys_to_the_bit() -> None:
    """normal_isf(q) is scipy.stats.norm.isf(q), bit for bit (0.0 at ½, ±inf at 0 and 1),
    and the textbook quantiles: z_{0.975} = 1.959964, z_{0.99875} = 2.807034 (α = 1 %
    over four sides, compare's direction tests)."""
    qs = [0.0, 1e-300, 1e-12, 2.5e-3, 0.025, 0.3, 0.5, 0.7, 0.975, 1.0,
          *np.random.default_rng(3).uniform(0.0, 1.0, 200)]
    for q in qs:
        want = float(norm.isf(q))
        assert np.array_equal(normal_isf(q), want) and np.signbit(normal_isf(q)) == \
            np.signbit(want), q
    assert normal_isf(0.025) == pytest.approx(1.959964, abs=1e-6)
    assert normal_isf(0.01 / 4) == pytest.approx(2.807034, abs=1e-6)


def test_sidak_level_by_hand() -> None:
    """1 − (1 − α)^(1/m): α = 0.01, m = 21 → 4.78473e-4; m = 1 (and m = 0) → α."""
    assert sidak(0.01, 21) == pytest.approx(1.0 - 0.99 ** (1.0 / 21.0), rel=1e-12)
    assert sidak(0.01, 21) == pytest.approx(4.78473e-4, rel=1e-5)
    assert sidak(0.05, 1) == pytest.approx(0.05, rel=1e-12)
    assert sidak(0.05, 0) == pytest.approx(0.05, rel=1e-12)
    assert (1.0 - sidak(0.2, 3)) ** 3 == pytest.approx(0.8, rel=1e-12)


@pytest.mark.parametrize("value, u, tolerance, verdict", [
    (10.0, 1.0, 12.0, "conforms"),           # value + 2u = tolerance: proven, ISO 14253-1
    (10.0, 1.0, 11.99, "undecided"),         # just inside the upper uncertainty zone
    (10.0, 1.0, 8.0, "undecided"),           # value − 2u = tolerance: not proven outside
    (10.0, 1.0, 7.99, "does not conform"),   # just outside
    (10.0, 0.0, 10.0, "conforms"),
    (10.0, 0.5, 10.5, "undecided"),          # U = 2u, not u
    (10.0, 0.5, 9.5, "undecided"),
])
def test_iso14253_both_sides_of_both_boundaries(value, u, tolerance, verdict) -> None:
    assert iso14253(value, u, tolerance) == verdict


def test_one_parameter_is_a_one_dof_test() -> None:
    """d = 3, C = 4: T = 9/4, dof 1 (a single common parameter is still a test)."""
    got = chi_square([3.0], [[4.0]])
    assert got == ChiSquare(pytest.approx(2.25, rel=1e-12), 1,
                            pytest.approx(chi2.sf(2.25, 1), rel=1e-12))


def test_a_variance_rounded_below_zero_is_left_out_without_a_warning() -> None:
    """A combined variance of −1e-30 (rounding of a structural zero) is a zero, not a NaN: the
    parameter is left out and numpy is not asked for √ of a negative number."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = chi_square([1.0, 2.0], [[-1e-30, 0.0], [0.0, 4.0]])
    assert got.dof == 1 and got.statistic == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("rtol, dof", [(0.06, 1), (0.04, 2)])
def test_eigenvalues_below_rtol_times_the_largest_are_dropped(rtol, dof) -> None:
    """Correlation 0.9: eigenvalues 1.9 ((1, 1)/√2) and 0.1 ((1, −1)/√2). 0.1 < 0.06 · 1.9
    = 0.114 is dropped, and with it the whole of z = d / σ = (1, −1): T = 0; 0.1 > 0.04 · 1.9
    is kept: y = z · (1, −1)/√2 = √2, T = y² / 0.1 = 20."""
    cov = 4.0 * np.array([[1.0, 0.9], [0.9, 1.0]])  # σ = 2
    got = chi_square([2.0, -2.0], cov, rtol=rtol)
    assert got.dof == dof
    assert got.statistic == pytest.approx(0.0 if dof == 1 else 20.0, abs=1e-9)


def test_the_stated_error_rates_are_the_measured_ones() -> None:
    """Review 2, finding 5: the rates the report states, measured by simulation. A check whose
    true value lies on its tolerance, measured with an honest u: iso14253 calls it FAIL in
    PROVEN_WRONG_MAX of draws; 12 such checks: at least one FAIL in 1 − (1 − p)^12; good
    readings (w ~ N(0, 1)): flagged (|w| > 3.29) in 0.1 %. Each measured fraction within 4.4
    binomial sd of the stated one (two-sided false failure < 1e-5 per comparison)."""
    from app.adjustment.statistics import flagged
    from reports.decision import PROVEN_WRONG_MAX, flag_error_rate, verdict_error_rate

    rng = np.random.default_rng(2026)
    u, tol = 0.5, 10.0
    values = tol + rng.normal(0.0, u, (5_000, 12))
    fail = np.array([[iso14253(v, u, tol) == "does not conform" for v in row]
                     for row in values])

    def within(measured: float, p: float, draws: int) -> bool:
        return abs(measured - p) < 4.4 * np.sqrt(p * (1 - p) / draws)

    assert within(fail.mean(), PROVEN_WRONG_MAX, fail.size), fail.mean()
    family = 1 - (1 - PROVEN_WRONG_MAX) ** 12
    assert within(fail.any(axis=1).mean(), family, len(fail))
    said = verdict_error_rate(12)
    assert f"at most {100 * PROVEN_WRONG_MAX:.2g} % per check" in said and "2.3 %" in said
    assert f"up to {100 * family:.2g} %" in said and "24 %" in said
    w = rng.normal(0.0, 1.0, 2_000_000)
    a0 = flagged(w, 1.0).mean()
    assert within(a0, 0.001, w.size), a0
    # 540 good readings: 0.54 flagged on average, at least one in 42 % of runs
    any_flag = (rng.binomial(540, 0.001, 100_000) > 0).mean()
    assert within(any_flag, 1 - 0.999**540, 100_000)
    assert flag_error_rate(540) == ("flag at |w| > 3.29: 0.1 % of good readings: 0.54 "
                                    "expected in 540, at least one in 42 % of fault-free runs")
