"""Summary statistics of an adjustment for reports (seed 001, Sandwith & Predmore).

- :func:`residual_summary` — bundle residuals by observation type (the paper's Table 2): angles in
  degrees and arc seconds, distances in mm and in ppm of the range.
- :func:`station_distances` — the datum-free check of the paper's *Distances between Laser
  Trackers*: station-to-station distances, independent of the coordinate system, with their 1-sigma
  propagated from the full covariance, optionally compared with true positions.
- :func:`uncertainty_stats` — coordinate uncertainty magnitudes (the paper's Table 3) with a
  histogram and a cumulative distribution (its Figures 4 and 5).

Pure functions: arrays in, dicts of floats and arrays out. Units: mm, rad on input; the outputs name
their unit in the key (``_mm``, ``_deg``, ``_arcsec``, ``_ppm``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from .network import DISTANCE, HZ, KIND_NAMES, VT

ARCSEC_PER_RAD = 180.0 / np.pi * 3600.0
DEG_PER_RAD = 180.0 / np.pi


def _abs_stats(values: np.ndarray) -> tuple[float, float, float]:
    """(RMS, max |.|, mean |.|) of a non-empty array."""
    a = np.abs(values)
    return float(np.sqrt(np.mean(a**2))), float(a.max()), float(a.mean())


def _angle_section(res_rad: np.ndarray, ranges_mm: np.ndarray) -> dict[str, float | int] | None:
    if res_rad.size == 0:
        return None
    rms, mx, avg = _abs_stats(res_rad)
    t_rms, t_max, t_avg = _abs_stats(res_rad * ranges_mm)
    return {
        "n": int(res_rad.size),
        "rms_deg": rms * DEG_PER_RAD,
        "max_deg": mx * DEG_PER_RAD,
        "avg_deg": avg * DEG_PER_RAD,
        "rms_arcsec": rms * ARCSEC_PER_RAD,
        "max_arcsec": mx * ARCSEC_PER_RAD,
        "avg_arcsec": avg * ARCSEC_PER_RAD,
        "rms_transverse_mm": t_rms,
        "max_transverse_mm": t_max,
        "avg_transverse_mm": t_avg,
    }


def residual_summary(kind: ArrayLike, residual: ArrayLike, ranges: ArrayLike) -> dict:
    """Bundle residual summary by observation type (seed 001, Table 2).

    Parameters
    ----------
    kind : array_like of int, shape (N,)
        Observation kind: ``network.DISTANCE``, ``network.HZ`` or ``network.VT``. Each of the
        three arrays may come in any shape of N values (a column, a table): it is flattened.
    residual : array_like, shape (N,)
        Residuals (observed − adjusted, or the solver's sign; only magnitudes are summarised):
        distances in mm, angles in rad.
    ranges : array_like, shape (N,)
        Station-to-point range of every observation, mm, > 0 (for relative interferometer
        distances: the absolute range, i.e. reading + dead path). Gives the ppm of the distance
        residuals (``residual / range · 1e6``) and the transverse size of the angle residuals
        (``residual · range``, mm).

    Returns
    -------
    dict
        ``counts``: ``{"distance", "hz", "vt", "total"}`` (int).
        ``angles`` (hz and vt together), ``hz`` (horizontal), ``vt`` (vertical): each ``None`` when
        there is no such observation, else ``n``, ``rms_deg``, ``max_deg``, ``avg_deg``,
        ``rms_arcsec``, ``max_arcsec``, ``avg_arcsec`` and ``rms/max/avg_transverse_mm``.
        ``distance``: ``None`` or ``n``, ``rms_mm``, ``max_mm``, ``avg_mm`` (mean of |v|),
        ``mean_mm`` (signed mean), ``rms_ppm``, ``max_ppm``, ``avg_ppm``, ``mean_ppm``.
        ``max`` is the largest magnitude, ``avg`` the mean magnitude, ``rms`` the root mean square.

    Raises
    ------
    ValueError
        Mismatched lengths, unknown kinds, non-finite values, ranges not positive.
    """
    k = np.asarray(kind).reshape(-1)
    r = np.asarray(residual, dtype=float).reshape(-1)
    rng = np.asarray(ranges, dtype=float).reshape(-1)
    if not (k.size == r.size == rng.size):
        raise ValueError(f"kind ({k.size}), residual ({r.size}) and ranges ({rng.size}) "
                         "differ in length")
    if k.size and not np.issubdtype(k.dtype, np.integer):
        raise ValueError("kind must be integer (network.DISTANCE, HZ, VT)")
    bad = ~np.isin(k, (DISTANCE, HZ, VT))
    if np.any(bad):
        raise ValueError(f"unknown observation kind {int(k[bad][0])} at index "
                         f"{int(np.flatnonzero(bad)[0])}")
    if not np.all(np.isfinite(r)):
        raise ValueError("residual contains non-finite values")
    if not np.all(np.isfinite(rng)) or np.any(rng <= 0):
        raise ValueError("ranges must be finite and positive (mm)")

    is_d, is_h, is_v = k == DISTANCE, k == HZ, k == VT
    counts = {name: int(np.sum(k == code)) for code, name in enumerate(KIND_NAMES)}
    counts["total"] = int(k.size)
    is_a = is_h | is_v

    distance = None
    if np.any(is_d):
        rms, mx, avg = _abs_stats(r[is_d])
        p_rms, p_max, p_avg = _abs_stats(r[is_d] / rng[is_d] * 1e6)
        # avg: the mean of |v| (seed 001 Table 2's average of magnitudes); mean: the signed
        # mean, whose size against RMS/√n says whether the distances are biased
        distance = {"n": int(is_d.sum()), "rms_mm": rms, "max_mm": mx, "avg_mm": avg,
                    "mean_mm": float(np.mean(r[is_d])), "rms_ppm": p_rms, "max_ppm": p_max,
                    "avg_ppm": p_avg, "mean_ppm": float(np.mean(r[is_d] / rng[is_d] * 1e6))}
    return {
        "counts": counts,
        "angles": _angle_section(r[is_a], rng[is_a]),
        "hz": _angle_section(r[is_h], rng[is_h]),
        "vt": _angle_section(r[is_v], rng[is_v]),
        "distance": distance,
    }


def _full_covariance(covariance: ArrayLike, m: int) -> np.ndarray:
    c = np.asarray(covariance, dtype=float)
    if c.shape == (m, 3, m, 3):
        c = c.reshape(3 * m, 3 * m)
    elif c.shape != (3 * m, 3 * m):
        raise ValueError(f"covariance must have shape ({m}, 3, {m}, 3) or ({3 * m}, {3 * m}), "
                         f"got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("covariance contains non-finite values")
    return c


def station_distances(positions: ArrayLike, covariance: ArrayLike, ids: Sequence[str],
                      truth: ArrayLike | None = None) -> list[dict]:
    """Distances between every pair of stations with their propagated 1-sigma (seed 001).

    The distance between two trackers does not depend on the datum of the free network, which
    makes it "a quick check of the quality of the solution" (seed 001, *Distances between Laser
    Trackers*); so does its variance when propagated from the full covariance.

    Parameters
    ----------
    positions : array_like, shape (m, 3)
        Adjusted station positions S, mm.
    covariance : array_like, shape (m, 3, m, 3) or (3m, 3m)
        Their joint covariance, mm² (element ``[a, i, b, j]`` = cov(S_a,i, S_b,j); the flat form
        is indexed ``3a + i``). The cross-covariances between stations matter.
    ids : sequence of str, length m
        Station ids.
    truth : array_like, shape (m, 3), optional
        True station positions, mm, in any frame (only distances are compared).

    Returns
    -------
    list of dict
        One per pair a < b, in order: ``a``, ``b`` (ids), ``index_a``, ``index_b``,
        ``distance_mm`` = |S_a − S_b|, ``sigma_mm``: first-order propagation with the gradient
        u = (S_a − S_b)/d on S_a and −u on S_b,
        σ² = uᵀC_aa u + uᵀC_bb u − 2 uᵀC_ab u; and ``true_mm``, ``difference_mm`` (adjusted −
        true) and ``normalized`` (difference / σ) — ``None`` without ``truth`` (``normalized``
        also ``None`` when σ = 0).

    Raises
    ------
    ValueError
        Shapes that do not match, non-finite values, coincident stations (gradient undefined).
    """
    s = np.asarray(positions, dtype=float)
    if s.ndim != 2 or s.shape[1] != 3:
        raise ValueError(f"positions must have shape (m, 3), got {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError("positions contain non-finite values")
    m = len(s)
    names = [str(i) for i in ids]
    if len(names) != m:
        raise ValueError(f"{len(names)} ids for {m} stations")
    c = _full_covariance(covariance, m)
    t = None
    if truth is not None:
        t = np.asarray(truth, dtype=float)
        if t.shape != s.shape:
            raise ValueError(f"truth must have shape {s.shape}, got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError("truth contains non-finite values")

    rows: list[dict] = []
    for a in range(m):
        for b in range(a + 1, m):
            diff = s[a] - s[b]
            d = float(np.linalg.norm(diff))
            if d == 0.0:
                raise ValueError(f"stations {names[a]!r} and {names[b]!r} coincide: "
                                 "the distance has no gradient")
            u = diff / d
            caa = c[3 * a:3 * a + 3, 3 * a:3 * a + 3]
            cbb = c[3 * b:3 * b + 3, 3 * b:3 * b + 3]
            cab = c[3 * a:3 * a + 3, 3 * b:3 * b + 3]
            cba = c[3 * b:3 * b + 3, 3 * a:3 * a + 3]
            var = float(u @ caa @ u + u @ cbb @ u - u @ cab @ u - u @ cba @ u)
            sigma = float(np.sqrt(max(var, 0.0)))
            row: dict = {"a": names[a], "b": names[b], "index_a": a, "index_b": b,
                         "distance_mm": d, "sigma_mm": sigma,
                         "true_mm": None, "difference_mm": None, "normalized": None}
            if t is not None:
                d_true = float(np.linalg.norm(t[a] - t[b]))
                row["true_mm"] = d_true
                row["difference_mm"] = d - d_true
                row["normalized"] = (d - d_true) / sigma if sigma > 0 else None
            rows.append(row)
    return rows


def uncertainty_stats(u: ArrayLike, bins: int | str | ArrayLike = "auto") -> dict:
    """Summary of per-point uncertainty magnitudes (seed 001, Table 3, Figures 4 and 5).

    Parameters
    ----------
    u : array_like, shape (n,)
        Non-negative magnitudes, mm (e.g. the per-point 1-sigma uncertainties; the same summary
        serves for nominal-to-computed distances, Figures 6 and 7); any shape is flattened.
    bins : int, str or array_like
        Histogram bins as for ``numpy.histogram`` (default ``"auto"``).

    Returns
    -------
    dict
        ``n``; ``average_mm``, ``stdev_mm`` (sample, ddof = 1; 0 for one value), ``min_mm``,
        ``max_mm``, ``median_mm``, ``p95_mm`` (95th percentile, linear interpolation), ``rms_mm``;
        ``histogram``: ``{"edges_mm": ndarray (k+1,), "counts": ndarray of int (k,)}``;
        ``cumulative``: ``{"values_mm": sorted u, "percent": ndarray}`` — the empirical cumulative
        percentage, ``percent[i]`` = 100 · (i + 1) / n of the points have u ≤ ``values_mm[i]``.

    Raises
    ------
    ValueError
        Empty input, non-finite or negative values.
    """
    a = np.asarray(u, dtype=float).reshape(-1)
    if a.size == 0:
        raise ValueError("uncertainty_stats: no values")
    if not np.all(np.isfinite(a)):
        raise ValueError("uncertainty values must be finite")
    if np.any(a < 0):
        raise ValueError("uncertainty magnitudes must be non-negative (mm)")
    counts, edges = np.histogram(a, bins=bins)  # type: ignore[arg-type]
    values = np.sort(a)
    return {
        "n": int(a.size),
        "average_mm": float(a.mean()),
        "stdev_mm": float(a.std(ddof=1)) if a.size > 1 else 0.0,
        "min_mm": float(values[0]),
        "max_mm": float(values[-1]),
        "median_mm": float(np.median(a)),
        "p95_mm": float(np.percentile(a, 95.0)),
        "rms_mm": float(np.sqrt(np.mean(a**2))),
        "histogram": {"edges_mm": edges, "counts": counts.astype(int)},
        "cumulative": {"values_mm": values,
                       "percent": 100.0 * np.arange(1, a.size + 1) / a.size},
    }
