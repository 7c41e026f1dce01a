"""The adjustment's global test, σ0 and Baarda's w (app/adjustment/statistics.py) against
textbook values (scipy.stats, hand arithmetic), the boundaries from both sides. Fast and exact, so
mutation testing can run it for every mutant (docs/testing.md); the sampling behaviour through
a real adjustment is in test_adjustment.py and test_flag_boundary.py."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2, norm

from app.adjustment.statistics import (
    BAARDA_CRITICAL,
    REJECTED_CAUSE,
    GlobalTest,
    adjustment_statistics,
    flag_test,
    flagged,
    global_test,
    normalized_residuals,
)


def test_baarda_critical_value_is_the_two_sided_normal_quantile_at_0_001() -> None:
    assert BAARDA_CRITICAL == pytest.approx(norm.isf(0.0005), abs=0.005)  # 3.2905


@pytest.mark.parametrize("dof", [1, 7, 192])
def test_global_test_bounds_and_sigma0(dof) -> None:
    """σ0² = vᵀPv / r (f whitened: Σ f²); the 95 % two-sided χ²(r) interval."""
    rng = np.random.default_rng(dof)
    f = rng.standard_normal(dof + 5)
    t = global_test(f, dof)
    assert t.chi2 == pytest.approx(float(np.sum(f**2)), rel=1e-12)
    assert t.dof == dof
    assert t.lower == pytest.approx(chi2.ppf(0.025, dof), rel=1e-9)
    assert t.upper == pytest.approx(chi2.ppf(0.975, dof), rel=1e-9)
    assert t.sigma0 == pytest.approx(np.sqrt(np.sum(f**2) / dof), rel=1e-12)


@pytest.mark.parametrize("where, passed", [("lower", True), ("upper", True),
                                           ("below", False), ("above", False)])
def test_global_test_passes_inside_its_interval_only(where, passed) -> None:
    dof = 20
    lo, hi = chi2.ppf(0.025, dof), chi2.ppf(0.975, dof)
    value = {"lower": lo * (1 + 1e-9), "upper": hi * (1 - 1e-9),
             "below": lo * (1 - 1e-6), "above": hi * (1 + 1e-6)}[where]
    f = np.zeros(30)
    f[0] = np.sqrt(value)
    t = global_test(f, dof)
    assert t.passed is passed
    d = t.as_dict()
    assert d == {"statistic": pytest.approx(value, rel=1e-12), "dof": dof,
                 "lower_95": pytest.approx(lo, rel=1e-9), "upper_95": pytest.approx(hi, rel=1e-9),
                 "passed": passed}


def test_no_redundancy_no_test() -> None:
    for dof in (0, -2):
        t = global_test(np.ones(3), dof)
        assert t.chi2 == 3.0 and t.dof == dof
        assert np.isnan(t.lower) and np.isnan(t.upper) and np.isnan(t.sigma0)
        assert t.passed is False
    # a test with its interval but dof 0 never passes
    assert GlobalTest(1.0, 0, 0.0, 2.0, 1.0).passed is False
    assert GlobalTest(1.0, 1, 0.0, 2.0, 1.0).passed is True


def test_normalized_residuals_are_f_over_root_r_and_nan_when_uncontrolled() -> None:
    """w = v / (σ √r) = f / √r; r ≤ 1e-8 is an uncontrolled observation: NaN, not a huge w."""
    f = np.array([1.0, -2.0, 3.0, 0.5, 4.0])
    r = np.array([0.25, 1.0, 1e-8, 2e-8, 0.0])
    w = normalized_residuals(f, r)
    np.testing.assert_allclose(w[:2], [2.0, -2.0], rtol=1e-12)
    assert np.isnan(w[2]) and np.isnan(w[4])
    assert w[3] == pytest.approx(0.5 / np.sqrt(2e-8), rel=1e-12)
    assert f.tolist() == [1.0, -2.0, 3.0, 0.5, 4.0]  # the input is not changed


@pytest.mark.parametrize("where", ["lower", "upper", "below", "above"])
def test_adjustment_statistics_scales_only_above_the_interval(where) -> None:
    """χ² placed 1e-9 inside or 1e-6 outside the 95 % interval of χ²(20) (scipy): above it the
    covariance scale is σ0² = χ²/20 and the warning names σ0 to 3 decimals and the cause;
    below it the a-priori covariance is kept (scale 1) with its own warning; inside no
    warning; w = f / √r in every case."""
    dof = 20
    lo, hi = chi2.ppf(0.025, dof), chi2.ppf(0.975, dof)
    value = {"lower": lo * (1 + 1e-9), "upper": hi * (1 - 1e-9),
             "below": lo * (1 - 1e-6), "above": hi * (1 + 1e-6)}[where]
    f = np.zeros(24)
    f[:2] = np.sqrt(value / 2)
    r = np.full(24, 0.25)
    st = adjustment_statistics(f, r, dof)
    s0 = np.sqrt(value / dof)
    assert st.test.chi2 == pytest.approx(value, rel=1e-12)
    np.testing.assert_allclose(st.normalized_residual, f / 0.5, rtol=1e-12)
    if where == "above":
        assert st.covariance_scale == pytest.approx(value / dof, rel=1e-12)
        assert st.warnings == [f"global test rejected: sigma0 = {s0:.3f} > 1; the covariance is "
                               f"scaled by sigma0^2 ({REJECTED_CAUSE})"]
        assert REJECTED_CAUSE == "the instrument sigma is too optimistic or there are blunders"
        other = adjustment_statistics(f, r, dof, cause="the model is incomplete")
        assert other.warnings[0].endswith("(the model is incomplete)")
    else:
        assert st.covariance_scale == 1.0
        assert st.warnings == ([] if where in ("lower", "upper") else [
            f"global test: sigma0 = {s0:.3f} < 1; the instrument sigma is pessimistic "
            "(covariance kept a priori)"])


def test_adjustment_statistics_without_redundancy_scales_nothing() -> None:
    """dof 0 (no test: NaN bounds): whatever χ², scale 1 and no warning; one degree of
    freedom is a test (χ²(1) 95 % interval 0.00098..5.02): χ² 10 scales by 10, χ² 1e-4 warns
    of a pessimistic sigma."""
    for f in (np.full(4, 10.0), np.zeros(4)):
        st = adjustment_statistics(f, np.full(4, 0.5), 0)
        assert st.covariance_scale == 1.0 and st.warnings == []
    st = adjustment_statistics(np.array([np.sqrt(10.0), 0.0]), np.full(2, 0.5), 1)
    assert st.covariance_scale == pytest.approx(10.0, rel=1e-12) and len(st.warnings) == 1
    st = adjustment_statistics(np.array([1e-2, 0.0]), np.full(2, 0.5), 1)
    assert st.covariance_scale == 1.0
    assert st.warnings == ["global test: sigma0 = 0.010 < 1; the instrument sigma is "
                           "pessimistic (covariance kept a priori)"]


def test_flags_are_w_over_the_root_of_the_scale_beyond_3_29() -> None:
    """Baarda at scale 1: |w| > 3.29 (3.2899 not, 3.2901 and −3.2901 flagged, exactly 3.29
    not), NaN (uncontrolled) never; Pope at scale σ0² = 4: |w| / 2 > 3.29, so 6.5 not and
    6.59 flagged; the test's name in words for each."""
    w = np.array([3.2899, 3.2901, -3.2901, 3.29, np.nan, 6.5, 6.59, -6.59])
    assert flagged(w, 1.0).tolist() == [False, True, True, False, False, True, True, True]
    assert flagged(w, 4.0).tolist() == [False] * 6 + [True, True]
    assert BAARDA_CRITICAL == 3.29
    assert flag_test(1.0) == "baarda |w| > 3.29"
    assert flag_test(4.0) == ("pope |w| / sigma0 > 3.29 (the global test rejected the "
                              "a-priori sigma)")
    assert np.isnan(w[4])  # the input is not changed
