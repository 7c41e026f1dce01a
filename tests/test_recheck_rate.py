"""The re-check verdict's false-alarm rate is the one it states (review 3, finding 13).

Simulated closed loops of known noise (tests/helpers_maps.py: the default bridge CMM,
``ErrorModel.default``, 5×5×5 points at 4 reflector offsets, a new datum every map):

1. the first calibration: points of 1σ SIGMA = 0.46 µm per coordinate, mapped at degree 3;
   its LinuxCNC positioning tables (lsq, hold: reports/export/tables.fit_tables, as the
   export fits them) and their prediction "as a re-check map shows it" with its u;
2. the re-check: the machine with the tables loaded (to first order the controller drives to
   p − T(p), so the error left is e − T), measured with TWICE the noise (2 SIGMA: another
   tracker, worse air), mapped with its own covariance (4 C), its datum-free RMS and max over
   the measured region with their u (app/errormap/datum.datum_free_with_u: summary.json's).

Truth: the prediction is right by construction (the re-check measures exactly e − T), so
every "differs" is a false alarm. LOOPS independent loops (new noise in both maps each);
the count of false alarms is Binomial(LOOPS, rate) for the stated rate, and the limits below
are its two-sided 99.9 % quantiles (a right verdict fails the test with probability ≤ 0.1 %).

Planted bug (the band with the first calibration's u in place of the re-check's own, as
before the fix): the re-check's z-scores then have sd √(5/2) = 1.58 and the counts fall far
above the limits — see the commit message for the numbers.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import binom

from reports.recheck import FIGURES, RECHECK_ALPHA, limit, recheck_verdict

#: Independent simulated closed loops (about 0.1 CPU-s each).
LOOPS = 300
#: A rate measurable in LOOPS draws: the verdict at α = 10 %, each figure's α_f = 5.13 %.
ALPHA_TEST = 0.10
#: The re-check's noise over the first calibration's.
NOISE_RATIO = 2.0


def binomial_limits(n: int, rate: float, risk: float = 1e-3) -> tuple[int, int]:
    """Counts [lo, hi] a Binomial(n, rate) variable leaves with probability ≤ risk."""
    return int(binom.ppf(risk / 2, n, rate)), int(binom.isf(risk / 2, n, rate))


@pytest.fixture(scope="module")
def loops() -> list[tuple[dict, dict]]:
    """LOOPS (prediction, re-check datum) pairs, mm."""
    from app.compensation import compensation_input
    from app.errormap.datum import datum_free_with_u
    from drivers.sim.machine_model import ErrorModel
    from reports.export.tables import fit_tables, table_sum
    from tests.helpers_maps import OFFSETS4, SIGMA, Maps

    truth = ErrorModel.default()
    maps = Maps(truth)
    maps.rng = np.random.default_rng(13)
    assert maps.first.residuals_explained  # the first map's u is its covariance's
    pitch = {"X": 200.0, "Y": 200.0, "Z": 200.0}
    region = {a: (float(maps.grid[:, i].min()), float(maps.grid[:, i].max()))
              for i, a in enumerate("XYZ")}
    data = {"machine": "simulated CMM",
            "measured_range_mm": {a: list(v) for a, v in region.items()}}
    out = []
    for _ in range(LOOPS):
        fit = fit_tables(compensation_input(maps.draw(truth), data, pitch), "positioning")
        predicted = {"rms": fit.rms_recheck, "u_rms": fit.u_rms_recheck,
                     "max": fit.max_recheck, "u_max": fit.u_max_recheck}
        # e − T at every offset (the tables are a function of the position only)
        left = maps.true_error(truth) - np.tile(table_sum(fit.tables, fit.positions, maps.grid),
                                                (len(OFFSETS4), 1))
        datum = (maps.rng.normal(0.0, 2e-3, 3)
                 + np.cross(maps.rng.normal(0.0, 3e-6, 3), maps.p + maps.t))
        d = left + datum + NOISE_RATIO * SIGMA * maps.rng.standard_normal(left.shape)
        again = dataclasses.replace(maps.first, coef=maps.estimator @ d.ravel(),
                                    cov=NOISE_RATIO**2 * maps.first.cov)
        f = datum_free_with_u(again, pitch, region)
        out.append((predicted, {f"datum_free_{k}_mm": f[f"{k}_um"] * 1e-3
                                for k in ("rms", "u_rms", "max", "u_max")}))
    return out


def test_the_recheck_verdict_has_its_stated_false_alarm_rate(loops, capsys) -> None:
    """Each figure's "differs" at α_f (eq. 2 of reports/recheck.py) and the verdict's at most
    α, counted over LOOPS loops of a right prediction, within Binomial limits: at the test's
    α = 10 % (a rate LOOPS draws can see) and at the stated α = 0.1 %."""
    from reports.decision import sidak

    for alpha in (ALPHA_TEST, RECHECK_ALPHA):
        v = [recheck_verdict(p, d, alpha) for p, d in loops]
        a_f = sidak(alpha, len(FIGURES))
        for f in FIGURES:
            n = sum(not r[f]["agrees"] for r in v)
            lo, hi = binomial_limits(LOOPS, a_f)
            with capsys.disabled():
                z = np.array([r[f]["z"] for r in v])
                print(f"\nre-check {f} at α {alpha:g} (k {limit(alpha):.2f}): {n} of {LOOPS} "
                      f"differ, limits {lo}..{hi} (α_f {a_f:.4f}); z mean {z.mean():+.2f}, "
                      f"sd {z.std(ddof=1):.3f}")
            assert lo <= n <= hi, (f, alpha, n, lo, hi)
        n = sum(r["verdict"] == "differs" for r in v)
        assert n <= binomial_limits(LOOPS, alpha)[1], (alpha, n)  # at most α


def test_the_recheck_z_scores_are_standard_normal(loops) -> None:
    """z of eq. (1) with the re-check's own u: sd within the χ²(LOOPS − 1) limits of a
    standard normal sample (two-sided 0.1 %), mean within 3.29 / √LOOPS of 0."""
    from scipy.stats import chi2

    lo, hi = (float(np.sqrt(chi2.ppf(q, LOOPS - 1) / (LOOPS - 1))) for q in (5e-4, 1 - 5e-4))
    for f in FIGURES:
        z = np.array([recheck_verdict(p, d)[f]["z"] for p, d in loops])
        assert lo < z.std(ddof=1) < hi, (f, z.std(ddof=1), lo, hi)
        assert abs(z.mean()) < 3.29 / np.sqrt(LOOPS), (f, z.mean())


def test_the_recheck_verdict_refuses_a_missing_u() -> None:
    p = {"rms": 5e-3, "u_rms": 1e-4, "max": 1.8e-2, "u_max": 3e-4}
    d = {"datum_free_rms_mm": 5e-3, "datum_free_u_rms_mm": 1e-4, "datum_free_max_mm": 1.8e-2}
    with pytest.raises(ValueError, match="datum_free_u_max_mm is None"):
        recheck_verdict(p, d)
    with pytest.raises(ValueError, match=r"u_rms is 0\.0"):
        recheck_verdict({**p, "u_rms": 0.0}, {**d, "datum_free_u_max_mm": 3e-4})
    ok = recheck_verdict(p, {**d, "datum_free_u_max_mm": 3e-4})
    assert ok["verdict"] == "agrees" and ok["limit"] == pytest.approx(3.4807, abs=1e-4)
