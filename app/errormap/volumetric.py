"""The volumetric error of a map at a tool offset over a region: its max and RMS with 1σ.

One function (:func:`volumetric_with_u`) for "max / RMS volumetric error at tool offset t in the
measured region", read by ``volmap map`` (summary.json), the report's verdict, the demo, the
export headers, compare and history. Pure arithmetic on an :class:`~.identify.ErrorMap`; mm in,
µm out.
"""

from __future__ import annotations

import numpy as np

from .memo import Memo, fingerprint, items
from .model import AXES, FRAME, design, evaluate, shared_design
from .products import point_covariances


def travel_axes(travel: dict, pitch: dict | None = None) -> list[np.ndarray]:
    """Per axis, the grid lines over the travel at the pitch (default: 10 steps), mm."""
    axes = []
    for a in AXES:
        lo, hi = travel[a]
        step = (pitch or {}).get(a) or (hi - lo) / 10.0
        axes.append(np.linspace(lo, hi, max(2, round((hi - lo) / step) + 1)))
    return axes


def grid_nodes(model, pitch: dict | None = None) -> np.ndarray:
    """Commanded positions of the grid over the travel at the pitch (default: 10 steps per
    axis), (n, 3) mm."""
    axes = travel_axes(model.kinematics.travel, pitch)
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _machine_params(model) -> list[int]:
    """Indices of the parameters of the machine's error: every one but the frame terms."""
    return [j for j, q in enumerate(model.params) if q.name not in FRAME]


def _machine_design(model, p: np.ndarray, t=(0.0, 0.0, 0.0), shared: bool = False
                    ) -> tuple[np.ndarray, list[int]]:
    """d error / d parameter at commanded p (n, 3) with tool offset t (3,), frame terms
    excluded: (n, 3, P') and the parameter indices. ``shared``: from :func:`.model.
    shared_design` (read-only, kept for the next call with the same positions: the node grid
    and quadrature points of a region, which do not depend on the map's coefficients)."""
    use = _machine_params(model)
    tt = np.broadcast_to(np.asarray(t, float), p.shape)
    return (shared_design if shared else design)(model.kinematics,
                                                 [model.params[j] for j in use], p, tt), use


def region_axes(model, pitch: dict | None = None, region: dict | None = None
                ) -> list[np.ndarray]:
    """Per axis, the node coordinates of the volumetric figures, mm: the compensation grid's
    lines (:func:`grid_nodes`) inside ``region`` (default: the travel) plus the region's two
    bounds, so every corner, edge and face of the region is sampled."""
    return region_axes_of(model.kinematics.travel, pitch, region)


def region_axes_of(travel: dict, pitch: dict | None = None, region: dict | None = None
                   ) -> list[np.ndarray]:
    """:func:`region_axes` from the travel (axis -> (lo, hi) mm) instead of a map."""
    out = []
    for q, a in zip(travel_axes(travel, pitch), AXES, strict=True):
        lo, hi = (region or travel)[a]
        q = q[(q > lo + 1e-6) & (q < hi - 1e-6)]
        out.append(np.concatenate([[lo], q, [hi]]) if hi > lo else np.array([lo]))
    return out


REFINE_STARTS = 4
"""Discrete local maxima of the node grid (the largest) from which the volumetric max is
refined."""
REFINE_LEVELS = 8
"""Zoom levels of the refinement: each samples 7 positions per axis over ±1 step of the level
before (the first: ± one node spacing), so the last step is 1/3⁸ of the pitch (0.02 mm at
100 mm)."""


def _refine_max(error, box: np.ndarray, starts: np.ndarray, spacing: np.ndarray
                ) -> tuple[np.ndarray, float]:
    """The largest |error(p)| near ``starts`` (k, 3) in the box (3, 2), by zooming in:
    (position mm, |error|). ``error``: (n, 3) mm -> (n, 3)."""
    offsets = np.stack(np.meshgrid(*[np.linspace(-1.0, 1.0, 7)] * 3, indexing="ij"),
                       axis=-1).reshape(-1, 3)
    centres, half = np.asarray(starts, float), np.asarray(spacing, float)
    for _ in range(REFINE_LEVELS):
        p = np.clip(centres[:, None, :] + offsets[None, :, :] * half,
                    box[:, 0], box[:, 1]).reshape(-1, 3)
        mag = np.linalg.norm(error(p), axis=1).reshape(len(centres), -1)
        centres = p.reshape(len(centres), -1, 3)[np.arange(len(centres)), mag.argmax(axis=1)]
        half = half / 3.0
    best = int(np.argmax(mag.max(axis=1)))
    return centres[best], float(mag.max())


def max_and_rms(error, axes: list[np.ndarray], between=None) -> dict:
    """Max (refined between the nodes) and volume RMS of |error(p)| over the box the node axes
    span, as :func:`volumetric_with_u` takes them (same nodes, same refinement, same weights),
    for any error function ``error``: (n, 3) mm -> (n, 3) (the export writers' callable).
    ``between``: the same function for the refinement's positions (default ``error``), which
    depend on the error, where ``error`` is asked only at the nodes and the quadrature points,
    which depend on the axes only.

    Returns {"max", "at" (3,), "rms", "nodes", "weights" (n,), "e" (n, 3), "points" (n, 3)}
    in the error's unit; "points", "weights" and "e" are the RMS quadrature's."""
    shape = tuple(len(q) for q in axes)
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    e = np.asarray(error(nodes), float)
    mag = np.linalg.norm(e, axis=1)
    # the volume RMS by composite 2-point Gauss-Legendre quadrature between the nodes of each
    # axis (exact for |e|² of degree ≤ 3 per axis; the trapezoid rule on the nodes was 1–2 %
    # off on cubic maps), tensor product, Σ w = 1; a single node: weight 1 there
    q1, w1 = zip(*[_gauss_legendre(q) for q in axes], strict=True)
    quad = np.stack(np.meshgrid(*q1, indexing="ij"), axis=-1).reshape(-1, 3)
    w = np.einsum("i,j,k->ijk", *w1).ravel()
    w = w / w.sum()
    e_quad = np.asarray(error(quad), float)
    # discrete local maxima of the nodes (≥ every neighbour), the largest first
    cube = mag.reshape(shape)
    peaks = np.flatnonzero((cube >= neighbourhood_max(cube)).ravel())
    peaks = peaks[np.argsort(-mag[peaks])][:REFINE_STARTS]
    box = np.array([(q[0], q[-1]) for q in axes], float)
    spacing = np.array([np.diff(q).max() if len(q) > 1 else 0.0 for q in axes])
    best, best_mag = nodes[int(np.argmax(mag))], float(mag.max())
    p, m_p = _refine_max(between or error, box, nodes[peaks], spacing)
    if m_p > best_mag:
        best, best_mag = p, m_p
    rms = float(np.sqrt(w @ np.einsum("ni,ni->n", e_quad, e_quad)))
    return {"max": best_mag, "at": best, "rms": rms,
            "nodes": len(nodes), "weights": w, "e": e_quad, "points": quad, "box": box}


def weighted_gradient(w: np.ndarray, e: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Σ_n w_n e_nᵀ A_n for weights w (n,), errors e (n, 3) and design matrices A (n, 3, P):
    the volume RMS's gradient times the RMS, (P,).

    One BLAS product (w e as 3n) · (A as 3n × P): the same sum as ``einsum("n,ni,nij->j", w,
    e, A)`` in another order (equal to rounding), whose three-operand loop without BLAS took
    2–3.6 times as long on the quadrature's 8000 and 28 800 points (one BLAS thread, as volmap
    runs: bench/einsum_products.py)."""
    n = len(w)
    return (np.asarray(w, float)[:, None] * e).reshape(3 * n) @ A.reshape(3 * n, -1)


def neighbourhood_max(cube: np.ndarray) -> np.ndarray:
    """The largest value of each node's 3 × 3 × 3 neighbourhood in ``cube`` (the node itself
    and every neighbour along and across the axes), the edges repeated beyond the grid: what
    ``scipy.ndimage.maximum_filter(cube, size=3, mode="nearest")`` gives, one axis at a time
    (a max is exact in any order), without importing scipy.ndimage for it (0.2 s)."""
    out = np.asarray(cube, float)
    for axis in range(out.ndim):
        pad = [(0, 0)] * out.ndim
        pad[axis] = (1, 1)
        padded = np.pad(out, pad, mode="edge")
        n = out.shape[axis]
        out = np.maximum(np.maximum(padded.take(range(0, n), axis=axis),
                                    padded.take(range(1, n + 1), axis=axis)),
                         padded.take(range(2, n + 2), axis=axis))
    return out


def _gauss_legendre(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and weights of composite 2-point Gauss-Legendre quadrature over the intervals
    between the sorted nodes ``q`` (mm); a single node: itself with weight 1."""
    q = np.asarray(q, float)
    if len(q) == 1:
        return q, np.ones(1)
    mid, half = (q[1:] + q[:-1]) / 2, np.diff(q) / 2
    r = 1.0 / np.sqrt(3.0)
    points = np.column_stack([mid - half * r, mid + half * r]).ravel()
    return points, np.repeat(half, 2)


def volumetric_with_u(model, pitch: dict | None = None, region: dict | None = None,
                      t=(0.0, 0.0, 0.0), lack_of_fit: bool = True) -> dict:
    """Max and RMS of the modelled |error| at tool offset ``t`` (mm, default 0; before
    compensation, frame terms removed) over the measured region (``region``, axis -> (lo, hi)
    mm; None: the whole travel), and their 1σ, µm. The one function for this quantity: the
    report's verdict, the demo, summary.json, the export console, compare and history all read
    it, so they all state one u for one figure (review 2, finding 11).

    ``u_max_um`` and ``u_rms_um`` are the whole u: the part propagated from the map's
    covariance (``u_max_cov_um``, ``u_rms_cov_um``) and, when the model fit's χ² test rejected,
    the model's lack of fit (``u_lof_max_um``, ``u_lof_rms_um``: max and RMS residual / √3,
    :meth:`app.errormap.identify.ErrorMap.lack_of_fit_u`) in quadrature:

        u² = g C' gᵀ + u_lof²

    with C' the covariance without the fit's Birge factor when the lack of fit is added
    (:func:`figure_model`: the residuals counted once, review 3 finding 15), else C.

    ``lack_of_fit`` is ``"explained"`` (the fit passed: no term), ``"included"``, or
    ``"unknown"`` (rejected, but the map does not record its residuals: u is the covariance
    part only and no decision may be made on it — the verdict says undecided). With
    ``lack_of_fit=False`` the part propagated from ``model.cov`` as it stands (a share of u,
    e.g. one Type B term's covariance alone; no Birge factor taken out).

    Where: every error component is a polynomial (or cubic spline) of degree ≤ d in its own
    axis and its lever arms are linear in the others, so along every axis line |error| is the
    norm of a smooth low-degree vector polynomial. Its maximum over the box lies at a corner or
    where it is stationary along the free directions of an edge, a face or the inside. The
    node set (:func:`region_axes`) holds every corner and samples every edge, face and the
    inside at most a pitch apart; around each of the :data:`REFINE_STARTS` largest discrete
    local maxima of the nodes the maximum is refined by zooming in (:data:`REFINE_LEVELS`
    levels to 1/3⁸ of the pitch, clipped to the box, so it ends on the edge or face where the
    maximum lies there). A maximum the nodes miss would need a peak narrower than a pitch, which
    a degree-d polynomial over the travel (d ≤ 4, travel ≥ 10 pitches) does not have; the
    nodes alone miss at most ~1 % of the max (0.2–0.3 µm on 20–60 µm maps), the refinement
    leaves < 1 nm. tests/test_compare_verdicts.py holds the result against a dense evaluation
    (40 mm incl. the corners, refined to 0.02 mm) of random degree-4 Legendre and B-spline maps.

    ``max_um`` is the refined maximum at ``at_mm``; ``rms_um`` the RMS over the region as a
    volume average (composite 2-point Gauss-Legendre quadrature between the nodes).

    u is propagated from the parameter covariance C by linearization: for the max at p* with
    error e*, g = (e*/|e*|)ᵀ A(p*), u = sqrt(g C gᵀ); for the RMS, g = Σ_i w_i e_iᵀ A_i / RMS
    (Σ w_i = 1). (The max is taken at the estimated argmax; its selection bias is below u where
    one place dominates — tests/test_compare_verdicts.py holds both against repeated simulated
    maps.)

    Computed once per map (:func:`app.errormap.memo.fingerprint`), pitch, region and t in a
    process: ``volmap map``, the report's verdict and the demo ask for the same figure.
    """
    own = model
    if lack_of_fit:
        model = figure_model(model)  # the Birge factor out where the lack of fit goes in
    try:
        t3 = tuple(float(v) for v in np.broadcast_to(np.asarray(t, float), 3))
        key = (fingerprint(model), items(pitch), items(region), t3, REFINE_STARTS,
               REFINE_LEVELS)
    except (AttributeError, TypeError, ValueError):  # not a map's numbers: nothing kept
        found = _volumetric_with_u(model, pitch, region, t)
    else:
        found = _FIGURES.get(key, lambda: _volumetric_with_u(model, pitch, region, t))
    return with_lack_of_fit(found, own) if lack_of_fit else dict(found)


def figure_model(model):
    """The map whose covariance the volumetric figures propagate (review 3, finding 15).

    When the model fit's χ² test rejected and its residuals are known, the figures add the
    lack of fit as its own Type B term (:meth:`app.errormap.identify.ErrorMap.lack_of_fit_u`),
    so their covariance part is the fit's covariance without the Birge factor s² =
    ``cov_scale`` (which the same residuals set): C' = (C − C_B) / s² + C_B, C_B = F Fᵀ the
    Type B covariance added after the fit (``cov_type_b``: tracker scale, scales'
    expansion), which no Birge factor touched. u² = g C' gᵀ + u_lof². Otherwise (the fit
    passed; or rejected without recorded residuals, where no lack-of-fit term is added) the
    map itself. tests/test_lack_of_fit_u.py holds the result against repeated simulated
    measurements of a machine with an error field the model cannot represent."""
    s = float(getattr(model, "cov_scale", 1.0))
    lof = model.lack_of_fit_u() if hasattr(model, "lack_of_fit_u") else None
    if s == 1.0 or lof is None or not any(lof):
        return model
    import dataclasses

    factor = getattr(model, "cov_type_b", None)
    added = 0.0 if factor is None else np.asarray(factor, float) @ np.asarray(factor, float).T
    return dataclasses.replace(model, cov=(np.asarray(model.cov, float) - added) / s + added)


def with_lack_of_fit(found: dict, model) -> dict:
    """``found`` (the covariance part of :func:`volumetric_with_u`, µm) with the model's lack
    of fit added in quadrature to ``u_max_um`` and ``u_rms_um`` (the keys of
    :func:`volumetric_with_u`'s docstring; a new dict)."""
    lof = model.lack_of_fit_u() if hasattr(model, "lack_of_fit_u") else (0.0, 0.0)
    out = {**found, "u_max_cov_um": found["u_max_um"], "u_rms_cov_um": found["u_rms_um"]}
    if lof is None:
        return {**out, "u_lof_max_um": None, "u_lof_rms_um": None, "lack_of_fit": "unknown"}
    lof_max, lof_rms = (float(v) * 1e3 for v in lof)
    return {**out, "u_max_um": float(np.hypot(found["u_max_um"], lof_max)),
            "u_rms_um": float(np.hypot(found["u_rms_um"], lof_rms)),
            "u_lof_max_um": lof_max, "u_lof_rms_um": lof_rms,
            "lack_of_fit": "included" if lof_max or lof_rms else "explained"}


_FIGURES = Memo()
"""The volumetric figures computed in this process (:func:`volumetric_with_u`)."""


def _volumetric_with_u(model, pitch: dict | None, region: dict | None, t) -> dict:
    use = _machine_params(model)
    coef, C = model.coef[use], model.cov[np.ix_(use, use)]
    kin, params, t3 = model.kinematics, [model.params[j] for j in use], np.asarray(t, float)

    def machine_design(p: np.ndarray, shared: bool = False) -> np.ndarray:
        return (shared_design if shared else design)(kin, params, p,
                                                     np.broadcast_to(t3, p.shape))

    found = max_and_rms(lambda p: machine_design(p, shared=True) @ coef,
                        region_axes(model, pitch, region),
                        lambda p: evaluate(kin, params, coef, p, np.broadcast_to(t3, p.shape)))
    A = machine_design(found["points"], shared=True)
    e, w, rms, box = found["e"], found["weights"], found["rms"], found["box"]
    g_rms = weighted_gradient(w, e, A) / rms if rms > 0 else np.zeros(len(use))
    best, best_mag = found["at"], found["max"]
    Ak = machine_design(best[None, :])[0]
    ek = Ak @ coef
    g_max = (ek / best_mag) @ Ak if best_mag > 0 else np.zeros(len(use))
    return {"max_um": best_mag * 1e3, "u_max_um": float(np.sqrt(g_max @ C @ g_max)) * 1e3,
            "at_mm": [float(v) for v in best], "rms_um": rms * 1e3,
            "u_rms_um": float(np.sqrt(g_rms @ C @ g_rms)) * 1e3, "nodes": found["nodes"],
            "region_mm": {a: [float(box[i][0]), float(box[i][1])] for i, a in enumerate(AXES)},
            "measured_region": region is not None,
            "tool_offset_mm": [float(v) for v in np.broadcast_to(np.asarray(t, float), 3)]}


def largest_u(model, pitch: dict | None = None, region: dict | None = None,
              t=(0.0, 0.0, 0.0)) -> tuple[float, list[float]]:
    """The largest 1σ of the modelled error vector at tool offset ``t`` (mm) over ``region``
    (axis -> (lo, hi) mm; None: the travel), in its worst direction, and where: (mm, [x, y, z]
    mm).

    At each node p of :func:`region_axes` (the pitch's lines inside the region and its bounds)
    the error e(p) = A(p) θ (frame terms excluded) has the 3×3 covariance Σ(p) = A C Aᵀ; the
    1σ of any component of e along a unit vector n̂ is sqrt(n̂ᵀ Σ n̂) ≤ sqrt(λ_max(Σ)) (Rayleigh
    quotient), so the u of the volumetric max (:func:`volumetric_with_u`) is at most this
    wherever the max falls, and after compensation by the map the error left at p is unknown
    by this much.

    Computed once per map (:func:`app.errormap.memo.fingerprint`), pitch, region and t in a
    process: the demo's five export folders and the report state it for one map.
    """
    try:
        t3 = tuple(float(v) for v in np.broadcast_to(np.asarray(t, float), 3))
        key = ("largest_u", fingerprint(model), items(pitch), items(region), t3)
    except (AttributeError, TypeError, ValueError):  # not a map's numbers: nothing kept
        return _largest_u(model, pitch, region, t)
    return _FIGURES.get(key, lambda: _largest_u(model, pitch, region, t))


def _largest_u(model, pitch, region, t) -> tuple[float, list[float]]:
    axes = region_axes(model, pitch, region)
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    A, use = _machine_design(model, nodes, t, shared=True)
    sigma = point_covariances(A, model.cov[np.ix_(use, use)])
    lam = np.linalg.eigvalsh(sigma)[:, -1]
    k = int(np.argmax(lam))
    return float(np.sqrt(max(lam[k], 0.0))), [float(v) for v in nodes[k]]


__all__ = ["figure_model", "grid_nodes", "largest_u", "max_and_rms", "region_axes",
           "region_axes_of", "volumetric_with_u", "weighted_gradient", "with_lack_of_fit"]
