"""Decisions on error maps with a stated false-alarm rate (pure arithmetic, no I/O).

``volmap compare`` asks "did the machine change?" of two independent maps A and B of one
machine. The parameter difference d = θ_B − θ_A has the combined covariance C = C_A + C_B
(independent measurements: variances add, so every combined 1σ is sqrt(u_A² + u_B²)). Under
"unchanged" d ~ N(0, C), so

    T = dᵀ C⁺ d ~ χ²(r),   r = rank C                                   (global test)

with C⁺ the pseudo-inverse on the correlation scale: z = d / σ, R = D^-½ C D^-½ (D = diag C),
eigenvalues of R below :data:`RANK_RTOL` times the largest are dropped (structural zeros: a
parameter the two maps share only through a constraint). The test rejects when P(χ²(r) > T)
is below its level.

Attribution (which components changed) tests every component's own sub-vector the same way,
T_c = d_cᵀ C_cc⁺ d_c ~ χ²(r_c), each at the Šidák level α_c = 1 − (1 − α)^(1/m) over the m
components compared (18 components + 3 squareness = 21 when all are common). The sets
{T_c ≤ χ²_{1−α_c}(r_c)} are symmetric and convex in d, so by the Gaussian correlation
inequality (Royen 2014) P(no component named | unchanged) ≥ Π (1 − α_c) = 1 − α however the
components are correlated: naming any component wrongly has a family-wise rate ≤ α.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import chdtrc, ndtr, ndtri

COVERAGE = "U = 2u (k = 2, coverage probability ≈ 95 %, normal distribution assumed)"
"""How every report, summary and doc states the expanded uncertainty the decisions use."""

COVERAGE_FACTOR = 2.0
"""k of :data:`COVERAGE`: U = k·u."""

PROVEN_WRONG_MAX = float(ndtr(-COVERAGE_FACTOR))
"""Largest probability that a proven ISO 14253-1 decision (pass or FAIL) of one check is wrong:
the value's error beyond U = 2u in the wrong direction, one-sided normal, u honest (2.28 %);
reached when the true value lies on the tolerance."""

RANK_RTOL = 1e-9
"""Eigenvalues of the combined correlation matrix below this times the largest are zero."""

ALPHA_DEFAULT = 0.01
"""Default false-alarm rate of ``volmap compare`` ("changed" for an unchanged machine)."""


@dataclass(frozen=True)
class ChiSquare:
    """One χ² test of a difference vector.

    Attributes
    ----------
    statistic : float
        T = dᵀ C⁺ d (unitless).
    dof : int
        The rank of C (degrees of freedom).
    p_value : float
        P(χ²(dof) > T); 1.0 for an empty test.
    """

    statistic: float
    dof: int
    p_value: float


def chi_square(d: np.ndarray, cov: np.ndarray, rtol: float = RANK_RTOL) -> ChiSquare:
    """T = dᵀ C⁺ d with the rank of C as degrees of freedom (module docstring).

    Parameters
    ----------
    d : (n,)
        Difference vector (any units, as long as ``cov`` is in their squares).
    cov : (n, n)
        Its covariance.
    rtol : float
        Relative eigenvalue tolerance of the correlation matrix.
    """
    d = np.asarray(d, float)
    cov = np.asarray(cov, float)
    if d.size == 0:
        return ChiSquare(0.0, 0, 1.0)
    sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    live = sigma > 0
    z = d[live] / sigma[live]
    if z.size == 0:
        return ChiSquare(0.0, 0, 1.0)
    R = cov[np.ix_(live, live)] / np.outer(sigma[live], sigma[live])
    w, V = np.linalg.eigh((R + R.T) / 2.0)
    keep = w > rtol * w.max()
    y = V[:, keep].T @ z
    t = float(np.sum(y**2 / w[keep]))
    dof = int(keep.sum())
    return ChiSquare(t, dof, float(chdtrc(dof, t)))


def normal_isf(q: float) -> float:
    """z with P(Z > z) = q for a standard normal Z: ``scipy.stats.norm.isf(q)`` for a number
    q, by the function it calls (−ndtri(q), + 0.0 as its location: the same bits, 0.0 at
    q = ½), without its argument handling (~0.1 ms a call; ``volmap compare``'s direction
    tests and the re-check's limit ask for it at every verdict)."""
    return 0.0 - float(ndtri(q))


def sidak(alpha: float, m: int) -> float:
    """Per-test level for a family of m tests at family-wise rate alpha: 1 − (1 − α)^(1/m)."""
    return 1.0 - (1.0 - alpha) ** (1.0 / max(m, 1))


def iso14253(value: float, u: float, tolerance: float) -> str:
    """ISO 14253-1 decision with U = 2u for an upper tolerance on ``value`` (same units).

    ``"conforms"`` when value + U ≤ tolerance (conformance proven), ``"does not conform"``
    when value − U > tolerance (non-conformance proven), otherwise ``"undecided"``.
    """
    U = COVERAGE_FACTOR * u
    if value + U <= tolerance:
        return "conforms"
    if value - U > tolerance:
        return "does not conform"
    return "undecided"


def _pct(p: float) -> str:
    return f"{100 * p:.2g} %"


def verdict_error_rate(n_checks: int) -> str:
    """The verdict's error rates in words: per check :data:`PROVEN_WRONG_MAX`; over the
    ``n_checks`` checks of one verdict (FAIL when any one proves non-conformance) a conforming
    machine whose every value lies on its tolerance is called FAIL with up to
    1 − (1 − p)^n (independent checks)."""
    p = PROVEN_WRONG_MAX
    each = (f"a proven pass or FAIL is wrong with probability at most {_pct(p)} per check "
            "(one-sided, normal distribution, if u is honest; less the farther the value lies "
            "from its tolerance)")
    if n_checks <= 1:
        return each
    return (each + f"; over these {n_checks} checks a conforming machine with every value at "
            f"its tolerance is called FAIL with up to {_pct(1 - (1 - p) ** n_checks)} "
            f"(1 − (1 − {_pct(p)})^{n_checks})")


def flag_error_rate(n_readings: int | None) -> str:
    """The blunder flags' false-alarm rate in words: |w| > BAARDA_CRITICAL flags a good
    reading with probability α0 = 2 Φ(−3.29) (two-sided normal); of ``n_readings`` good
    readings n α0 are flagged on average, at least one in 1 − (1 − α0)^n of fault-free runs."""
    from app.adjustment.statistics import BAARDA_CRITICAL

    a0 = float(2.0 * ndtr(-BAARDA_CRITICAL))
    said = f"flag at |w| > {BAARDA_CRITICAL:g}: {_pct(a0)} of good readings"
    if not n_readings:
        return said
    return (said + f": {n_readings * a0:.2g} expected in {n_readings}, at least one in "
            f"{_pct(1 - (1 - a0) ** n_readings)} of fault-free runs")


LENGTH_SCALE_TERMS = (
    ("machine temperature", "machine temperature not recorded"),
    ("tracker scale", "tracker scale u not stated ([tracker] scale_u_ppm)"),
)
"""The two length-scale terms a decision on a length needs in its U (review 2, finding 1):
(the ``uncertainty_contents`` row that is then included, what the verdict says without it).

Both act as a common scale of the measured lengths: the scales' expansion
α (T − 20 °C) (ppm per kelvin, 11.5 ppm/K for steel: 1 K is 15.5 µm over 1.35 m) and the
tracker's length scale. Neither averages out, neither is seen by the χ² tests, and either can
be larger than the whole random u. A U without them is not the measurement's uncertainty (GUM
3.4.2: all significant contributions), so no proof is claimed from it: a decision of a check
of a length is "undecided: U incomplete (…)" until both are in U. volmap invents no default
for them — the temperature must be recorded (``volmap run``, or the plan's ``[conditions]``)
with the machine file's ``[thermal]`` coefficient, and the tracker's scale u stated
(``[tracker] scale_u_ppm``, from its certificate)."""


def u_gaps(summary: dict | None) -> list[str]:
    """What the map's U lacks of :data:`LENGTH_SCALE_TERMS` and the traceability of its scale
    term (the tracker's calibration certificate, valid at the run: ``tracker_calibration``),
    in the verdict's words ([] when all are there). ``summary``: the map's summary.json
    (``uncertainty_contents``, ``thermal``, ``tracker_calibration``); a summary without them
    (an older volmap) lacks them all. A
    machine temperature the map found doubtful (``thermal.doubtful``: it disagrees with the air
    or the plan, app/temperature_doubt.py) is a gap even when its u is in U: that u does not
    cover a wrongly decoded sensor."""
    summary = summary or {}
    contents = summary.get("uncertainty_contents") or {}
    included = {str(r.get("name")) for r in contents.get("included") or ()
                if isinstance(r, dict)}
    thermal = summary.get("thermal")
    doubtful = [str(d) for d in (thermal.get("doubtful") or ())] \
        if isinstance(thermal, dict) else []
    gaps = []
    for name, missing in LENGTH_SCALE_TERMS:
        if name == "machine temperature" and doubtful:
            gaps.extend(doubtful)  # included or not: its value disagrees with the air / plan
            continue
        if name in included:
            continue
        if name == "machine temperature":
            missing = _temperature_gap(thermal)
        gaps.append(missing)
    return gaps + _calibration_gap(summary)


def _calibration_gap(summary: dict) -> list[str]:
    """The tracker calibration's gap (summary.json ``tracker_calibration.gap``,
    app/tracker_calibration.py; review 3, finding 8): a map without the record (an older
    volmap) has none recorded."""
    from app.tracker_calibration import NOT_RECORDED_GAP

    record = summary.get("tracker_calibration")
    if not isinstance(record, dict):
        return [NOT_RECORDED_GAP]
    return [str(record["gap"])] if record.get("gap") else []


def _temperature_gap(thermal) -> str:
    """Why the machine temperature is not in U, in a few words."""
    if not isinstance(thermal, dict) or not thermal:
        return "machine temperature not recorded"
    note = str(thermal.get("note", ""))
    if "thermometer_u_c" in note:
        return "machine temperature recorded, its thermometer's u not stated ([conditions] " \
               "thermometer_u_c)"
    if "[thermal]" in note:
        return ("machine temperature recorded, the scales' expansion coefficient not stated "
                "(machine file [thermal])")
    if thermal.get("corrected") and not thermal.get("propagated"):
        return "machine temperature's u not propagated into the map"
    return "machine temperature not recorded"


def gaps_text(gaps: list[str]) -> str:
    """``U incomplete (machine temperature not recorded, …)``."""
    return "U incomplete (" + ", ".join(gaps) + ")"


def incomplete_text(gaps: list[str]) -> str:
    """``undecided: U incomplete (…)``: the decision of a check whose U lacks ``gaps``."""
    return "undecided: " + gaps_text(gaps)


def undetermined_text(names: list[str]) -> str:
    """``EXX, EYX not determined by these data (their truncation bias is not in U)``."""
    return (", ".join(names) + (" is" if len(names) == 1 else " are") + " not determined by "
            "these data (a truncation bias no U covers)")


def decision_text(check: dict) -> str:
    """A check's decision in the report's and the demo's words: "pass: conformance proven",
    "FAIL: non-conformance proven", "undecided" (U straddles the tolerance), "undecided: U
    incomplete (…)" (:func:`u_gaps`) or "undecided: EXX … not determined by these data (…)"
    (``undetermined``: components whose orders the rank analysis fixed to 0)."""
    why = ([gaps_text(list(check["incomplete"]))] if check.get("incomplete") else []) + (
        [undetermined_text(list(check["undetermined"]))] if check.get("undetermined") else [])
    if why:
        return "undecided: " + "; ".join(why)
    return {"conforms": "pass: conformance proven",
            "does not conform": "FAIL: non-conformance proven",
            "undecided": "undecided"}.get(check.get("decision", ""), str(check.get("decision")))
