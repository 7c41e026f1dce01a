"""The re-check verdict: does a re-check map show what the export predicted? (pure arithmetic)

A 1-D export predicts what its tables leave "as a re-check map shows it": the datum-free RMS
and max over the fit volume (reports/export/tables.recheck), each with the prediction's 1σ
u_p from the first map's covariance. A re-check — the machine measured again with the tables
loaded and mapped — states its own datum-free RMS and max with its own 1σ u_r (summary.json
``datum.datum_free_*_mm`` and ``datum.datum_free_u_*_mm``, from the re-check map's
covariance and, when its fit was rejected, its lack of fit). The two maps are independent
measurements, so for each figure f

    z_f = (found_f − predicted_f) / u_c,f,   u_c,f² = u_p,f² + u_r,f²                    (1)

and z_f ~ N(0, 1) when the tables leave what was predicted. u_r is the re-check's own: its
noise is that of its own run (tracker, air, plan, stations), which need not be the first
calibration's (review 3, finding 13: a band from the first calibration's u alone, or with the
re-check's noise taken to be the first map's, gives a false-alarm rate other than the one
stated whenever the re-check is noisier).

The verdict "agrees" when |z_f| ≤ k for both figures, "differs" otherwise, with

    k = z_{1 − α_f / 2},   α_f = 1 − (1 − α)^(1/2)  (Šidák over the two figures)          (2)

The acceptance regions {|z_f| ≤ k} are symmetric and convex, so by the Gaussian correlation
inequality (Royen 2014) P(agrees | prediction right) ≥ (1 − α_f)² = 1 − α however the RMS and
the max are correlated: the false-alarm rate is at most α, each figure's exactly α_f.
tests/test_recheck_rate.py holds it by Monte Carlo; tests/test_closed_loop.py through the
real chain and ``volmap recheck`` (app/cli/recheck.py).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from reports.decision import normal_isf, sidak

RECHECK_ALPHA = 0.001
"""The re-check verdict's false-alarm rate ("differs" when the tables leave what was
predicted), eq. (2)."""

FIGURES = ("rms", "max")
"""The figures judged: the datum-free RMS and max of |e − T| over the region."""


def limit(alpha: float = RECHECK_ALPHA) -> float:
    """k of eq. (2): the largest |z_f| of a figure that agrees (3.48 at α = 0.1 %)."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"the re-check verdict's false-alarm rate {alpha!r} is not in (0, 1)")
    return normal_isf(sidak(alpha, len(FIGURES)) / 2.0)


def _number(source: Mapping, key: str, what: str, *, u: bool) -> float:
    value = source.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            value) or (u and value <= 0.0):
        raise ValueError(f"{what} {key} is {value!r}: not a finite "
                         + ("positive 1σ" if u else "number") + " (mm)")
    return float(value)


def recheck_verdict(predicted: Mapping[str, float], datum: Mapping[str, float],
                    alpha: float = RECHECK_ALPHA) -> dict:
    """Judge a re-check map against the export's prediction (eq. 1–2).

    Parameters
    ----------
    predicted : mapping
        The prediction, mm: ``rms``, ``u_rms``, ``max``, ``u_max`` (1σ; a TableFit's
        ``rms_recheck``, ``u_rms_recheck``, … or the export's printed figures, U / 2).
    datum : mapping
        The re-check map's summary.json ``datum``, mm: ``datum_free_rms_mm``,
        ``datum_free_u_rms_mm``, ``datum_free_max_mm``, ``datum_free_u_max_mm`` — its own
        figures and its own 1σ.
    alpha : float
        The false-alarm rate, (0, 1).

    Returns
    -------
    dict
        ``verdict`` ("agrees" or "differs"), ``alpha``, ``limit`` (k), and per figure
        (``rms``, ``max``): ``predicted``, ``found``, ``u_predicted``, ``u_found``, ``u_c``,
        ``band`` (k u_c) mm, ``z``, ``agrees``; ``text``: one line.

    Raises
    ------
    ValueError
        A figure missing, not finite, or a 1σ not positive (the message names it).
    """
    k = limit(alpha)
    out: dict = {"alpha": float(alpha), "limit": k}
    for f in FIGURES:
        p = _number(predicted, f, "the prediction's", u=False)
        u_p = _number(predicted, f"u_{f}", "the prediction's", u=True)
        found = _number(datum, f"datum_free_{f}_mm", "the re-check map's datum", u=False)
        u_r = _number(datum, f"datum_free_u_{f}_mm", "the re-check map's datum", u=True)
        u_c = math.hypot(u_p, u_r)  # eq. (1): independent maps, the re-check's own u_r
        z = (found - p) / u_c
        out[f] = {"predicted": p, "found": found, "u_predicted": u_p, "u_found": u_r,
                  "u_c": u_c, "band": k * u_c, "z": z, "agrees": abs(z) <= k}
    out["verdict"] = "agrees" if all(out[f]["agrees"] for f in FIGURES) else "differs"
    out["text"] = (f"re-check {out['verdict']} with the prediction: " + ", ".join(
        f"{f.upper() if f == 'rms' else f} {out[f]['found'] * 1e3:.2f} µm against "
        f"{out[f]['predicted'] * 1e3:.2f} ± {out[f]['band'] * 1e3:.2f} µm (z {out[f]['z']:+.2f})"
        for f in FIGURES) + f" (band ± {k:.2f} √(u_p² + u_r²), u_r the re-check map's own; "
        f"false-alarm rate ≤ {100 * alpha:.2g} %)")
    return out


def rule_text(fit, alpha: float = RECHECK_ALPHA) -> str:
    """How a re-check is judged against the prediction of ``fit`` (a TableFit with
    ``rms_recheck``, ``u_rms_recheck``, …, mm), one ASCII line for ``volmap export``; "" when
    the prediction has no u (a model without covariance)."""
    if fit.u_rms_recheck is None or fit.u_max_recheck is None or fit.rms_recheck is None:
        return ""
    k = limit(alpha)
    return (f"re-check: a map of the machine measured again with these tables loaded (the same "
            f"region, this tool offset) agrees with the prediction when its datum-free RMS and "
            f"max each lie within {k:.2f} sqrt(u^2 + u_re^2) of it, u = U/2 above and u_re "
            f"that map's own 1-sigma (summary.json datum.datum_free_u_rms_mm, _max_mm: its "
            f"noise, not this map's); at least +- {k * fit.u_rms_recheck * 1e3:.2f} um (RMS) "
            f"and +- {k * fit.u_max_recheck * 1e3:.2f} um (max); false-alarm rate "
            f"{100 * alpha:g} % (volmap recheck RECHECK --export FOLDER)")


__all__ = ["FIGURES", "RECHECK_ALPHA", "limit", "recheck_verdict", "rule_text"]
