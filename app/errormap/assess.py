"""What an identified error map can claim: determined components, measured range, refusals.

A map must not present numbers its data cannot support (issue 10, item 3). Three questions:

- **Measured range.** Per axis, the commanded positions the plan visited, [min, max] mm. Values
  outside it are *extrapolated*: marked in components.csv and volumetric.csv, and refused by
  ``volmap predict`` unless ``--extrapolate``.
- **Determined.** A component is *determined* when the data fix it: none of its orders was
  fixed to zero by the rank analysis (a fixed order leaves a truncation bias that no u covers),
  no fixed parameter merges into it (it would carry that parameter's effect), and its
  uncertainty is below what the measurement can bound: the datum-free u of its effect at the
  measured points (rigid motion of the points removed: a rigid motion is the measurement frame,
  never observable) is at most the *bound* B = max(E, 3 σ_p), E the largest measured error
  after its best-fit rigid motion, σ_p the largest point 1σ. A component whose u exceeds B
  cannot be told from zero nor from anything as large as what was measured.
  The same holds for the squareness terms. Orders beyond the plan's resolution along an axis
  (n distinct positions: Legendre orders >= n − 1) are not a reason: fixing them is the same
  as a lower --degree along that axis, and every degree truncates (:func:`resolution`).
- **Refused** (the whole map, exit 1) when the modelled error over the measured region (grid
  nodes at the machine's pitch inside the measured range, at most 21 per axis, at every
  measured reflector offset),
  datum-free, exceeds what the measured corrections can explain, max (|Δ_model| − 3 u) > 2 B
  (a model oscillating between the measured points), or when its datum-free u there exceeds
  B / 3 (the map cannot tell the errors it maps from its own uncertainty), or when the rigid
  part of the modelled error there (a motion of the whole measured region against the
  reference position, which no tracker measurement can see) exceeds 5 B beyond 3 u: it comes
  from extrapolating the components to a reference outside the measured range.

The factors 2 and 3 are rules, not tests with a sampling distribution; on well-posed simulated
plans the margins are large (tests/test_errormap_claims.py measures them over noise draws).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .identify import ErrorMap, partners
from .model import AXES, COMPONENTS, FRAME, SQUARENESS, design
from .products import point_variances, row_variances

OVERSHOOT = 2.0
"""The modelled error inside the measured region may exceed the measured bound B by this
factor (a smooth function between samples) plus 3 u before the map is refused."""
MAX_NODES = 21
"""Grid nodes per axis over the measured region for the checks (the pitch, at most this)."""
RIGID_SHARE = 5.0
"""The map is refused when the rigid part of its modelled error over the measured region
(unobservable: a rigid motion is the measurement frame), less 3 u, exceeds this many B."""
U_SHARE = 1.0 / 3.0
"""The map is refused when its datum-free u over the measured region exceeds this share of B."""


@dataclass
class Assessment:
    """The claims an error map can make (module docstring).

    Attributes
    ----------
    measured_range : dict of str to (float, float)
        Per axis, the commanded positions visited, mm.
    bound_mm : float
        B, the largest measured error (rigid motion removed) or 3 σ_p if larger, mm.
    components : dict of str to dict
        Per component: ``determined`` (bool), ``reason`` (str, empty when determined),
        ``u_effect_mm`` (datum-free u of its effect at the measured points).
    model_max_mm, model_u_max_mm : float
        Datum-free modelled error and its 1σ over the measured region (grid nodes and points).
    refusal : str or None
        Why the map is refused, with what to measure or change; None when it is not.
    """

    measured_range: dict[str, tuple[float, float]]
    bound_mm: float
    components: dict[str, dict] = field(default_factory=dict)
    model_max_mm: float = 0.0
    model_u_max_mm: float = 0.0
    rigid_max_mm: float = 0.0
    refusal: str | None = None
    resolution: dict = field(default_factory=dict)

    def determined(self, name: str) -> bool:
        return bool(self.components.get(name, {}).get("determined", False))

    def to_json(self) -> dict:
        return {"measured_range_mm": {a: list(v) for a, v in self.measured_range.items()},
                "bound_mm": self.bound_mm, "components": self.components,
                "model_max_mm": self.model_max_mm, "model_u_max_mm": self.model_u_max_mm,
                "rigid_max_mm": self.rigid_max_mm,
                "resolution": self.resolution, "refusal": self.refusal}


def measured_range(commanded: np.ndarray) -> dict[str, tuple[float, float]]:
    return {a: (float(commanded[:, i].min()), float(commanded[:, i].max()))
            for i, a in enumerate(AXES)}


def inside(rng: dict[str, tuple[float, float]], p: np.ndarray, tol: float = 1e-6
           ) -> np.ndarray:
    """True for positions p (n, 3) inside the measured range on every axis."""
    ok = np.ones(len(p), bool)
    for i, a in enumerate(AXES):
        lo, hi = rng[a]
        ok &= (p[:, i] >= lo - tol) & (p[:, i] <= hi + tol)
    return ok


def resolution(m: ErrorMap, commanded: np.ndarray) -> dict:
    """Orders the plan cannot resolve: with n distinct positions along an axis a function of
    that axis has at most n − 1 orders besides its value at the reference (P1 … P(n−1)), so
    Legendre orders k >= n that the rank analysis fixed are a lower degree along that axis,
    not a merge into other components; an order k <= n − 1 it fixed is a merge (review 3,
    finding 5: EAZ[P2], not separable from EYZ on a 2-offset plan with 3 Z positions, was
    counted as beyond resolution, and EYZ was not marked).

    Returns {"positions": {axis: n}, "fixed": [labels], "gap_mm": {axis: largest distance
    between neighbouring measured positions, mm (0 for one)}}: between measured positions a
    component is the model's interpolation, and an error of a shorter wavelength than about
    twice that gap is not seen by the data (nor in u)."""
    distinct = [np.unique(np.round(commanded[:, i], 3)) for i in range(len(AXES))]
    positions = {a: len(v) for a, v in zip(AXES, distinct, strict=True)}
    gap_mm = {a: float(np.diff(v).max()) if v.size > 1 else 0.0
              for a, v in zip(AXES, distinct, strict=True)}
    fixed = []
    if m.kinematics.basis == "legendre":
        for label in m.fixed:
            name, _, order = label.partition("[P")
            if name in COMPONENTS and order and int(order.rstrip("]")) >= positions[name[2]]:
                fixed.append(label)
    return {"positions": positions, "fixed": fixed, "gap_mm": gap_mm}


def truncated(m: ErrorMap, res: dict) -> tuple[set[str], set[str]]:
    """The terms of map ``m`` that carry a truncation bias no u covers, given its
    :func:`resolution` ``res``: (those with an order fixed to 0 that the positions resolve,
    those such a fixed parameter merges into). Fixed orders beyond the resolution are a lower
    degree along that axis: no component carries them."""
    merged, fixed_own = set(), set()
    for label, why in m.fixed.items():
        name = label.split("[")[0]
        if label in res["fixed"]:
            continue  # like a lower --degree along that axis: no component carries it
        fixed_own.add(name)
        merged |= {n for n in partners(why, name) if n not in FRAME}
    return fixed_own, merged


def not_determined_terms(m: ErrorMap, commanded: np.ndarray) -> list[str]:
    """The components and squareness terms of ``m`` (identified from points at ``commanded``)
    that the data do not determine for a reason no u covers: not identified, an order fixed,
    or a fixed parameter merged into them (what reports.data.undetermined_of reads from a
    map's summary); in ISO 230-1 order. ``volmap plan check`` predicts them (review 3,
    finding 7)."""
    fixed_own, merged = truncated(m, resolution(m, commanded))
    return [n for n in (*COMPONENTS, *SQUARENESS)
            if not m._index(n) or n in fixed_own or n in merged]


def _rigid_basis(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """d(rigid motion)/d(translation, rotation) at points, (n, 3, 6)."""
    r = points - centre
    G = np.zeros((len(points), 3, 6))
    G[:, :, :3] = np.eye(3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        G[:, :, 3 + k] = np.cross(e, r)
    return G


def assess(m: ErrorMap, commanded: np.ndarray, offset: np.ndarray, correction: np.ndarray,
           point_sigma_mm: float, pitch: dict[str, float]) -> Assessment:
    """The claims of map ``m`` identified from the given points (module docstring).

    Parameters
    ----------
    commanded, offset, correction : (n, 3)
        The points the map was identified from, mm.
    point_sigma_mm : float
        The largest 1σ of one coordinate of a measured point, mm.
    pitch : dict
        Per axis, the grid pitch over which the modelled error is checked, mm.
    """
    rng = measured_range(commanded)
    reflector = commanded + offset
    centre = reflector.mean(axis=0)
    G = _rigid_basis(reflector, centre).reshape(-1, 6)
    Gp = np.linalg.pinv(G)  # (6, 3n): best-fit rigid motion of a set of errors at the points

    def datum_free(values: np.ndarray) -> np.ndarray:  # (n, 3, k) -> same, rigid part removed
        flat = values.reshape(-1, values.shape[-1])
        return (flat - G @ (Gp @ flat)).reshape(values.shape)

    E = float(np.linalg.norm(datum_free(correction[:, :, None])[:, :, 0], axis=1).max())
    bound = max(E, 3.0 * point_sigma_mm)
    out = Assessment(rng, bound)
    fewer = "fewer --spans" if m.kinematics.basis == "bspline" else "a lower --degree"

    use = [j for j, p in enumerate(m.params) if p.name not in FRAME]
    out.resolution = resolution(m, commanded)
    fixed_own, merged = truncated(m, out.resolution)
    unidentified = m.unidentified()
    for name in (*COMPONENTS, *SQUARENESS):
        idx = m._index(name)
        status = {"determined": False, "reason": "", "u_effect_mm": None}
        if not idx:
            status["reason"] = "not identified: " + unidentified.get(name, "no parameter")
            out.components[name] = status
            continue
        A = datum_free(design(m.kinematics, [m.params[j] for j in idx], commanded, offset))
        cov = m.cov[np.ix_(idx, idx)]
        u = float(np.sqrt(point_variances(A, cov).sum(axis=1)).max())
        status["u_effect_mm"] = u
        axis = name[3] if name in SQUARENESS else name[2]
        if name in fixed_own:
            orders = sorted(k.split("[P")[1].rstrip("]") for k in m.fixed
                            if k.split("[")[0] == name)
            status["reason"] = (f"order(s) P{', P'.join(orders)} fixed to 0 (not separable): "
                                "their truncation bias is not in u; a richer grid along "
                                f"{axis} or {fewer}")
        elif name in merged:
            status["reason"] = ("a parameter fixed to 0 merges into it (its truncation bias is "
                                "not in u): more reflector offsets or a richer grid")
        elif u > bound:
            status["reason"] = (f"u {u * 1e3:.3g} µm exceeds the largest measured error "
                                f"{bound * 1e3:.3g} µm: more offsets, a richer grid along "
                                f"{axis} or {fewer}")
        else:
            status["determined"] = True
        out.components[name] = status

    # the modelled error over the measured region: grid nodes at the pitch and the points
    axes = []
    for a in AXES:
        lo, hi = rng[a]
        count = int(min(max(2, np.ceil((hi - lo) / pitch[a]) + 1), MAX_NODES)) if hi > lo else 1
        axes.append(np.linspace(lo, hi, count))
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    kept = [m.params[j] for j in use]
    A_pts = design(m.kinematics, kept, commanded, offset).reshape(-1, len(use))
    worst_value, worst_u = 0.0, 0.0
    for t in np.unique(offset.round(9), axis=0):
        A_n = design(m.kinematics, kept, nodes, np.broadcast_to(t, nodes.shape))
        Gn = _rigid_basis(nodes + t, centre).reshape(-1, 6)
        R = Gn @ (Gp @ A_pts)  # the rigid part of the modelled error, at the nodes
        M = A_n.reshape(-1, len(use)) - R  # datum-free error at the nodes
        cov = m.cov[np.ix_(use, use)]
        value = (M @ m.coef[use]).reshape(-1, 3)
        u = np.sqrt(row_variances(M, cov)).reshape(-1, 3)
        mag, umag = np.linalg.norm(value, axis=1), np.linalg.norm(u, axis=1)
        worst_value = max(worst_value, float(np.max(mag - 3 * umag)))
        out.model_max_mm = max(out.model_max_mm, float(mag.max()))
        worst_u = max(worst_u, float(umag.max()))
        rigid = np.linalg.norm((R @ m.coef[use]).reshape(-1, 3), axis=1)
        urigid = np.linalg.norm(np.sqrt(row_variances(R, cov)).reshape(-1, 3),
                                axis=1)
        out.rigid_max_mm = max(out.rigid_max_mm, float(np.max(rigid - 3 * urigid)))
    out.model_u_max_mm = worst_u
    advice = f"measure more reflector offsets or a richer grid, or use {fewer}"
    if out.rigid_max_mm > RIGID_SHARE * bound:
        out.refusal = (f"the map moves the whole measured region by {out.rigid_max_mm * 1e3:.4g} "
                       f"µm against its reference position, {out.rigid_max_mm / bound:.0f} times "
                       "the largest measured error: that comes from extrapolating the components "
                       "to the reference, not from the data: measure over more of the travel, "
                       f"{advice}")
    elif worst_u > U_SHARE * bound:
        out.refusal = (f"the map's uncertainty over the measured region ({worst_u * 1e3:.3g} µm) "
                       f"is more than a third of the largest measured error "
                       f"({bound * 1e3:.3g} µm): {advice}")
    elif worst_value > OVERSHOOT * bound:
        out.refusal = (f"the modelled error over the measured region ({out.model_max_mm * 1e3:.4g}"
                       f" µm) exceeds what the measured corrections ({bound * 1e3:.3g} µm) can "
                       f"explain: {advice}")
    return out
