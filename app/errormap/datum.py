"""Figures of an error map that do not depend on its reference position (review 4, finding 5).

Every component of a map is zero at the machine file's ``kinematics.reference`` (model.py). A
tracker sees no rigid motion of the whole machine (it is the measurement frame, estimated with
the map), so which rigid motion the map's error field carries over the measured region comes
from that convention alone: moving the reference changes every component by a constant, and
the constants of the angular errors trade (through their lever arms) with the squareness, so
the whole error field changes by a rigid motion and the squareness values change. Re-mapping
the demo session with the reference at the centre instead of a corner moved EC0Y by 25 u and
the volumetric max by 16 u; the two maps differed by a rigid motion (0.26 µm non-rigid left).

ISO 230-1 defines the machine's axes by the least-squares *reference straight lines* of their
trajectories. Taking that definition over the measured region gives figures of the error field
that no rigid motion changes, and so no choice of reference:

- **Datum-free volumetric error** (:func:`datum_free_with_u`): e'(p) = e(p) − (τ + ω × (p −
  c)), the rigid motion (τ, ω) the least-squares one over the measured region at tool offset t
  (volume average with the quadrature of the RMS, :func:`app.errormap.volumetric.max_and_rms`),
  c its centroid; its max (refined between the nodes as the verdict's) and RMS. The rigid fit
  is linear in θ, e' = A' θ with A'(p) = A(p) − G(p) (Gᵀ W G)⁻¹ Gᵀ W A (eq. 1), so the max's
  u is that of (e'*/|e'*|)ᵀ A'(p*) θ and the RMS's of Σ w_i e'_iᵀ A'_i θ / RMS (eq. 2):
  the rigid fit is in the linearisation.
- **Region squareness** (:func:`region_squareness`): the least-squares affine fit e(p) ≈ a +
  M (p − c) over the measured region (tool offset 0; same quadrature). With tensor-product
  weights the columns of M are the mean, over every trajectory line along an axis in the
  region, of the slope vector of its least-squares line, so the deviation from 90° of the
  angle between the mean reference straight lines of X and Y is −(M_xy + M_yx), and likewise

      EC0Y* = −(M_xy + M_yx),  EB0Z* = M_xz + M_zx,  EA0Z* = −(M_yz + M_zy)          (3)

  with the signs of the model's squareness (Δx = −EC0Y·y + EB0Z·z, Δy = −EA0Z·z: a map of pure
  squareness gives EC0Y* = EC0Y). A rigid rotation adds an antisymmetric M, so (3) does not
  depend on the reference. The model's own EC0Y, EB0Z, EA0Z are coefficients of a model whose
  angular errors are zero at the reference and whose straightness has no slope over the whole
  travel: they belong to that reference.
  :func:`line_squareness` gives the same for the lines through one stated position (the
  reference, in the report and summary.json), and says where the model's values are that.
- **The reference's share** (:func:`rereference`, :func:`reference_spread`): the same map
  expressed with another reference position (exactly, at one tool offset: the same error
  field up to a rigid motion), and the reference-based volumetric max with the reference at
  the measured region's centre and corners, so a report can say how far the choice moves that
  figure. Re-*mapping* with another reference is not exactly re-expressing: the model's tool
  orientation is zero at the reference, so at the measured offsets t ≠ 0 the two models
  differ by a constant ε × t (docs/errormap.md, "The reference position": 0.9 u of the
  datum-free max on the demo, against 16 u of the reference-based one).

Pure arithmetic on an :class:`~.identify.ErrorMap`; mm and rad in; the figures in µm and µrad,
:func:`datum_summary` (summary.json) in mm and rad.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from app.adjustment.model import rigid_motion_basis

from .memo import Memo, fingerprint, items
from .model import AXES, FRAME, SQUARENESS, design, evaluate
from .volumetric import (
    _gauss_legendre,
    _machine_design,
    figure_model,
    max_and_rms,
    region_axes,
    weighted_gradient,
    with_lack_of_fit,
)

ROTATION_SCALE_MM = 1000.0
"""Lever (mm) of the rotation columns of the rigid basis: rad per 1000 mm, so that the six
columns have comparable size (the fit itself does not depend on it)."""


def _quadrature(axes: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The RMS quadrature of :func:`max_and_rms` over the box the node axes span: points (n, 3)
    mm and weights (n,), Σ w = 1."""
    q1, w1 = zip(*[_gauss_legendre(q) for q in axes], strict=True)
    points = np.stack(np.meshgrid(*q1, indexing="ij"), axis=-1).reshape(-1, 3)
    w = np.einsum("i,j,k->ijk", *w1).ravel()
    return points, w / w.sum()


class RigidFree:
    """The design of the error less its least-squares rigid motion over a region (eq. 1).

    Parameters
    ----------
    model : ErrorMap
    axes : list of ndarray
        The node axes of the region (:func:`app.errormap.volumetric.region_axes`), mm.
    t : (3,)
        Tool offset, mm; the rigid motion acts on the reflector at p + t.
    """

    def __init__(self, model, axes: list[np.ndarray], t=(0.0, 0.0, 0.0)) -> None:
        self.model, self.t = model, np.broadcast_to(np.asarray(t, float), 3)
        self.points, w = _quadrature(axes)
        points = self.points
        self.A_quad, self.use = _machine_design(model, points, self.t, shared=True)
        A = self.A_quad
        self.centre = w @ (points + self.t)
        G = self._rigid(points)
        # (Gᵀ W G)⁻¹ Gᵀ W A: the rigid motion (6 × P) of any parameter vector's error field;
        # the sums over the points as BLAS products of (w G as 3n × 6)ᵀ, equal to rounding to
        # einsum("n,nia,nij->aj", w, G, A), whose three-operand loop took 10 of this
        # constructor's 15 ms on 8000 quadrature points (docs/testing.md, session 10)
        wG = (w[:, None, None] * G).reshape(-1, G.shape[2])
        N = wG.T @ G.reshape(-1, G.shape[2])
        self.rigid_of = np.linalg.solve(N, wG.T @ A.reshape(-1, A.shape[2]))

    def _rigid(self, p: np.ndarray) -> np.ndarray:
        return rigid_motion_basis(p + self.t, self.centre, ROTATION_SCALE_MM)

    def design(self, p: np.ndarray) -> np.ndarray:
        """d e'(p) / d θ at commanded p (n, 3): (n, 3, P') over the parameters ``use``."""
        A = _machine_design(self.model, p, self.t)[0]
        return A - np.einsum("nia,aj->nij", self._rigid(p), self.rigid_of)


def _machine_error(model, use: list[int], coef: np.ndarray, p: np.ndarray, t,
                   shared: bool) -> np.ndarray:
    """The map's error A(p) θ at commanded p (n, 3) with tool offset t (3,), over the
    parameters ``use`` (frame terms excluded), mm (n, 3). ``shared``: from the kept design of
    the positions (the region's nodes and quadrature points, :func:`.volumetric.
    _machine_design`); else by :func:`.model.evaluate` without the design matrix (the
    refinement's positions, new at every level and map: the same sum to rounding, ~1e-16 of
    |e|, at a fraction of the time, as :func:`.volumetric.volumetric_with_u`'s refinement)."""
    if shared:
        return _machine_design(model, p, t, shared=True)[0] @ coef
    tt = np.broadcast_to(np.asarray(t, float), p.shape)
    return evaluate(model.kinematics, [model.params[j] for j in use], coef, p, tt)


def datum_free_with_u(model, pitch: dict | None = None, region: dict | None = None,
                      t=(0.0, 0.0, 0.0)) -> dict:
    """Max and RMS of the modelled |error| at tool offset ``t`` (mm) over ``region`` (axis ->
    (lo, hi) mm; None: the travel) after the least-squares rigid motion over that region is
    removed, with their 1σ (µm; eq. 1–2 of the module docstring), and that rigid motion.

    Same nodes, refinement and quadrature as :func:`app.errormap.volumetric.volumetric_with_u`
    (the reference-based figure), so the two differ by the rigid motion only. Computed once per
    map, pitch, region and t in a process.

    Returns
    -------
    dict
        ``max_um``, ``u_max_um``, ``at_mm``, ``rms_um``, ``u_rms_um``, ``region_mm``,
        ``tool_offset_mm``, ``rigid``: {``centre_mm``, ``translation_um`` (3,), ``rotation_urad``
        (3,), their ``u_translation_um``, ``u_rotation_urad``} — the rigid part of the
        reference-based map over the region (what the reference decides).
    """
    t3 = tuple(float(v) for v in np.broadcast_to(np.asarray(t, float), 3))
    key = ("datum_free", fingerprint(model), items(pitch), items(region), t3)
    return _FIGURES.get(key, lambda: _datum_free(model, pitch, region, t3))


_FIGURES = Memo()
"""The datum-free figures computed in this process."""


def _datum_free(model, pitch, region, t) -> dict:
    axes = region_axes(model, pitch, region)
    rf = RigidFree(model, axes, t)
    coef, C = model.coef[rf.use], model.cov[np.ix_(rf.use, rf.use)]
    rho = rf.rigid_of @ coef

    def error(p: np.ndarray, shared: bool = False) -> np.ndarray:  # e'(p) = A θ − G(p + t) ρ
        return _machine_error(model, rf.use, coef, p, t, shared) - rf._rigid(p) @ rho  # (eq. 1)

    # the nodes and quadrature points: the region's shared design (the refinement's own)
    found = max_and_rms(lambda p: error(p, shared=True), axes, error)
    e, w, rms = found["e"], found["weights"], found["rms"]
    # the RMS's gradient Σ w e'ᵀ A' / RMS (eq. 2) = Σ w e'ᵀ A / RMS: Σ w e'ᵀ G = 0 (LS)
    assert np.array_equal(found["points"], rf.points)  # the same quadrature: A kept
    A = rf.A_quad
    g_rms = (weighted_gradient(w, e, A) - weighted_gradient(w, e, rf._rigid(found["points"]))
             @ rf.rigid_of) / rms if rms > 0 else np.zeros(len(coef))
    best, best_mag = found["at"], found["max"]
    Ak = rf.design(best[None, :])[0]
    g_max = ((Ak @ coef) / best_mag) @ Ak if best_mag > 0 else np.zeros(len(coef))
    u_rho = np.sqrt(np.clip(np.einsum("aj,jk,ak->a", rf.rigid_of, C, rf.rigid_of), 0, None))
    box = found["box"]
    return {"max_um": best_mag * 1e3, "u_max_um": float(np.sqrt(g_max @ C @ g_max)) * 1e3,
            "at_mm": [float(v) for v in best], "rms_um": rms * 1e3,
            "u_rms_um": float(np.sqrt(g_rms @ C @ g_rms)) * 1e3,
            "region_mm": {a: [float(box[i][0]), float(box[i][1])] for i, a in enumerate(AXES)},
            "tool_offset_mm": list(t),
            "rigid": {"centre_mm": [float(v) for v in rf.centre],
                      "translation_um": [float(v) * 1e3 for v in rho[:3]],
                      "u_translation_um": [float(v) * 1e3 for v in u_rho[:3]],
                      "rotation_urad": [float(v) / ROTATION_SCALE_MM * 1e6 for v in rho[3:]],
                      "u_rotation_urad": [float(v) / ROTATION_SCALE_MM * 1e6
                                          for v in u_rho[3:]]}}


def rigid_free_figures(error, axes: list[np.ndarray], t=(0.0, 0.0, 0.0), between=None
                       ) -> dict:
    """Max and RMS of |error| over the box the node ``axes`` span (mm) after its least-squares
    rigid motion there is removed, for any error function ``error``: commanded (n, 3) mm ->
    (n, 3) mm, with the rigid motion acting on the reflector at p + ``t``.

    The same quadrature, weights, rigid basis and refined max as :func:`datum_free_with_u`
    (which this equals for a map's own error, without its u): what a map of the field
    ``error`` states as its datum-free figure, whatever reference and frame it was taken in
    (reports/export/tables.py: what tables leave, as a re-check map shows it; review 2,
    finding 25). ``between``: the same field for the positions of the refinement between the
    nodes (default ``error``), as :func:`app.errormap.volumetric.max_and_rms` takes it.

    Returns
    -------
    dict
        ``max``, ``rms`` (mm), ``at`` (3,) mm, ``rigid`` (6,): the translation (mm) and the
        rotation (rad per ROTATION_SCALE_MM mm) removed, about ``centre`` (3,) mm.
    """
    t3 = np.broadcast_to(np.asarray(t, float), 3)
    points, w = _quadrature(axes)
    centre = w @ (points + t3)

    def rigid(p: np.ndarray) -> np.ndarray:
        return rigid_motion_basis(p + t3, centre, ROTATION_SCALE_MM)

    G = rigid(points)
    N = (w[:, None, None] * G).reshape(-1, G.shape[2]).T @ G.reshape(-1, G.shape[2])  # GᵀWG
    rho = np.linalg.solve(N, np.einsum("n,nia,ni->a", w, G, np.asarray(error(points), float)))

    def free(p: np.ndarray, field=error) -> np.ndarray:
        return np.asarray(field(p), float) - rigid(p) @ rho

    found = max_and_rms(free, axes, None if between is None else
                        lambda p: free(p, between))
    return {"max": found["max"], "rms": found["rms"], "at": found["at"], "rigid": rho,
            "centre": centre}


def residual_free_with_u(model, axes: list[np.ndarray], t, other) -> dict:
    """:func:`rigid_free_figures` of the field e(p) − other(p), e the map's error at tool
    offset ``t`` and ``other`` a fixed field ((n, 3) mm -> (n, 3) mm: what tables describe),
    with the 1σ of its max and RMS from the map's covariance (eq. 1–2 with the residual field
    in place of e: ``other`` carries no uncertainty, so the gradients are those of
    :func:`datum_free_with_u` taken at r' instead of e'; ``other`` ≡ 0 gives that function's
    figures and u) and a rejected fit's lack of fit in quadrature, as summary.json's
    datum-free u (:func:`app.errormap.volumetric.with_lack_of_fit`).

    Returns
    -------
    dict
        ``max``, ``u_max``, ``rms``, ``u_rms`` (mm), ``at`` (3,) mm.
    """
    t3 = np.broadcast_to(np.asarray(t, float), 3)
    rf = RigidFree(model, axes, t3)
    # the Birge factor out where the lack of fit goes in (figure_model; finding 15)
    coef, C = model.coef[rf.use], figure_model(model).cov[np.ix_(rf.use, rf.use)]

    def field(p: np.ndarray, shared: bool = False) -> np.ndarray:
        return _machine_error(model, rf.use, coef, p, t3, shared) - np.asarray(other(p), float)

    # the nodes and quadrature points: the region's shared design (the refinement's own)
    found = rigid_free_figures(lambda p: field(p, shared=True), axes, t3, field)
    assert np.allclose(found["centre"], rf.centre)  # the same quadrature and rigid basis
    points, w = _quadrature(axes)
    r = field(points, shared=True) - rf._rigid(points) @ found["rigid"]  # r' at the points
    rms, best, peak = found["rms"], np.asarray(found["at"], float), found["max"]
    g_rms = (weighted_gradient(w, r, rf.A_quad) / rms if rms > 0
             else np.zeros(len(coef)))  # Σ w r'ᵀ G = 0 (LS), so Σ w r'ᵀ A' = Σ w r'ᵀ A
    r_best = field(best[None, :])[0] - rf._rigid(best[None, :])[0] @ found["rigid"]
    g_max = (r_best / peak) @ rf.design(best[None, :])[0] if peak > 0 else np.zeros(len(coef))
    # a rejected fit's lack of fit in quadrature, as the map's own datum-free u (finding 11)
    u = with_lack_of_fit({"u_max_um": float(np.sqrt(max(g_max @ C @ g_max, 0.0))) * 1e3,
                          "u_rms_um": float(np.sqrt(max(g_rms @ C @ g_rms, 0.0))) * 1e3}, model)
    return {"max": peak, "u_max": u["u_max_um"] * 1e-3, "rms": rms,
            "u_rms": u["u_rms_um"] * 1e-3, "at": best}


def region_squareness(model, pitch: dict | None = None, region: dict | None = None) -> dict:
    """The squareness of the mean least-squares reference straight lines of the axes'
    trajectories over ``region`` (tool offset 0), eq. 3 of the module docstring: independent
    of the reference position. Returns {name: (value rad, 1σ rad)} for EC0Y, EB0Z, EA0Z."""
    points, w = _quadrature(region_axes(model, pitch, region))
    A, use = _machine_design(model, points, (0.0, 0.0, 0.0), shared=True)
    c = w @ points
    H = np.column_stack([np.ones(len(points)), points - c])  # 1, x − cx, y − cy, z − cz
    L = np.linalg.solve(H.T @ (H * w[:, None]), (H * w[:, None]).T)  # (4, n) LS operator
    M = np.einsum("jn,nip->ijp", L[1:], A)  # M[i, j] as a row over the parameters
    rows = {"EC0Y": -(M[0, 1] + M[1, 0]), "EB0Z": M[0, 2] + M[2, 0],
            "EA0Z": -(M[1, 2] + M[2, 1])}
    coef, C = model.coef[use], model.cov[np.ix_(use, use)]
    return {s: (float(rows[s] @ coef), float(np.sqrt(max(rows[s] @ C @ rows[s], 0.0))))
            for s in SQUARENESS}


LINE_NODES = 16
"""Gauss-Legendre points along a trajectory line for its least-squares slope (exact for a
component of degree ≤ 30 times a linear lever arm)."""


def line_squareness(model, through) -> dict:
    """The squareness of the least-squares reference straight lines, over each axis' travel, of
    the trajectories through the position ``through`` (3,) mm (tool offset 0): eq. 3 with M's
    column j the slope vector of the line along axis j through that position. A rigid motion
    drops out, so for a stated position it does not depend on the reference. The model's own
    EC0Y, EB0Z, EA0Z are these values for the lines through the machine origin when the
    reference is there and every axis carries the tool (the lever arms r_k vanish at the
    origin, the angular errors at the reference); a work-chain axis' lever arm holds its own
    position, so for a machine tool they are not. Returns {name: (value rad, 1σ rad)}."""
    through = np.asarray(through, float)
    x, w = np.polynomial.legendre.leggauss(LINE_NODES)
    use = None
    M = []
    for j, a in enumerate(AXES):
        lo, hi = model.kinematics.travel[a]
        q = (lo + hi) / 2 + (hi - lo) / 2 * x
        p = np.tile(through, (LINE_NODES, 1))
        p[:, j] = q
        A, use = _machine_design(model, p, (0.0, 0.0, 0.0))
        d = q - w @ q / w.sum()
        M.append(np.einsum("n,nip->ip", w * d, A) / (w @ d**2))  # column j: (3, P')
    M = np.stack(M, axis=1)  # (3, 3, P')
    rows = {"EC0Y": -(M[0, 1] + M[1, 0]), "EB0Z": M[0, 2] + M[2, 0],
            "EA0Z": -(M[1, 2] + M[2, 1])}
    coef, C = model.coef[use], model.cov[np.ix_(use, use)]
    return {s: (float(rows[s] @ coef), float(np.sqrt(max(rows[s] @ C @ rows[s], 0.0))))
            for s in SQUARENESS}


def _rereference(model, reference, t, operator: bool = True) -> tuple:
    """(kinematics with the new reference, the non-frame parameters, θ' or T, ρ or K): θ' =
    T θ and the rigid motion ρ = K θ (translation mm, rotation per :data:`ROTATION_SCALE_MM`,
    about the origin, acting on p + t) with A_ref'(p) θ' + G ρ = A(p) θ (:func:`rereference`);
    ``operator`` False: θ' and ρ of this map only (one right-hand side, not P')."""
    kin = dataclasses.replace(model.kinematics,
                              reference=tuple(float(v) for v in reference))
    use = [j for j, q in enumerate(model.params) if q.name not in FRAME]
    params = [model.params[j] for j in use]
    n = max(7, model.degree + 3, kin.spans + 4)  # more nodes per axis than functions
    axes = [np.linspace(lo, hi, n) for lo, hi in (kin.travel[a] for a in AXES)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    tt = np.broadcast_to(np.asarray(t, float), nodes.shape)
    A_old = design(model.kinematics, params, nodes, tt).reshape(-1, len(params))
    J = np.hstack([design(kin, params, nodes, tt).reshape(-1, len(params)),
                   rigid_motion_basis(nodes + tt, np.zeros(3), ROTATION_SCALE_MM
                                      ).reshape(-1, 6)])
    field = A_old @ model.coef[use]
    # QR with column pivoting (gelsy): the parameters acting on nothing at t (ECX of a bridge
    # CMM at t = 0) are rank-deficient columns, set to 0
    X = scipy.linalg.lstsq(J, A_old if operator else field, lapack_driver="gelsy")[0]
    left = float(np.abs(field - J @ (X @ model.coef[use] if operator else X)).max())
    if left > 1e-9 * max(float(np.abs(field).max()), 1e-9):
        raise ValueError(f"the reference {tuple(reference)} changes the model's span "
                         f"({left:.3g} mm left)")
    return kin, use, X[: len(params)], X[len(params):]


def rereference(model, reference, t=(0.0, 0.0, 0.0)):
    """The map with its components zero at ``reference`` (3,) mm instead, for the error at
    tool offset ``t`` (mm): there the same error field up to a rigid motion (which goes into
    the measurement frame, absent from the result).

    At a fixed tool offset every component's span changes by its constant only: the constants
    of the translations are a translation, those of the rotations a rotation plus linear terms
    that the squareness and the rotation take up, so θ' and a rigid motion ρ with
    A_ref'(p) θ' + G(p + t) ρ = A(p) θ exist exactly. They are found by least squares on a
    grid over the travel (7 nodes per axis, more than the functions); θ' = T θ, cov' =
    T C Tᵀ. At another tool offset the two differ by Δε × Δt (the tool's orientation is zero
    at the reference in the model: the constant of the angular errors acts on the offset
    too, and the rigid motion is already spent), so the result is for ``t`` only. Raises
    ValueError when the fit leaves more than 1e-9 of the field."""
    kin, use, T, _ = _rereference(model, reference, t)
    factor = getattr(model, "cov_type_b", None)
    return dataclasses.replace(model, kinematics=kin, params=[model.params[j] for j in use],
                               coef=T @ model.coef[use],
                               cov=T @ model.cov[np.ix_(use, use)] @ T.T,
                               **({} if factor is None else
                                  {"cov_type_b": T @ np.asarray(factor, float)[use]}))


def reference_spread(model, pitch: dict | None = None, region: dict | None = None,
                     t=(0.0, 0.0, 0.0)) -> dict:
    """The reference-based volumetric max with the reference at the centre and at each of the
    8 corners of ``region`` (None: the travel), on the nodes of
    :func:`app.errormap.volumetric.region_axes` (not refined between them: up to ~1 % low):
    {"min_um", "max_um", "at_centre_um", "references": 9}. How far the choice of a reference
    inside the measured region moves that figure (sampled there, not bounded: a reference
    outside the region can move it further). The re-referenced field is e(p) − G(p + t) ρ
    (:func:`rereference`), so the map's design is evaluated once. Computed once per map
    (:func:`app.errormap.memo.fingerprint`), pitch, region and t in a process (``volmap map``,
    the report's verdict and the demo's state it for one map)."""
    t3 = tuple(float(v) for v in np.broadcast_to(np.asarray(t, float), 3))
    key = ("reference_spread", fingerprint(model), items(pitch), items(region), t3)
    return _FIGURES.get(key, lambda: _reference_spread(model, pitch, region, t3))


def _reference_spread(model, pitch, region, t) -> dict:
    box = region or model.kinematics.travel
    lo, hi = (np.array([box[a][k] for a in AXES], float) for k in (0, 1))
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij")).reshape(3, -1).T
    nodes = np.stack(np.meshgrid(*region_axes(model, pitch, region), indexing="ij"),
                     axis=-1).reshape(-1, 3)
    A, use = _machine_design(model, nodes, t, shared=True)
    e = A @ model.coef[use]
    G = rigid_motion_basis(nodes + np.asarray(t, float), np.zeros(3), ROTATION_SCALE_MM)
    values = []
    for r in np.vstack([(lo + hi) / 2, corners]):
        rho = _rereference(model, r, t, operator=False)[3]
        values.append(float(np.linalg.norm(e - G @ rho, axis=1).max()) * 1e3)
    return {"min_um": min(values), "max_um": max(values), "at_centre_um": values[0],
            "references": len(values)}


SQUARENESS_DEFINED = {
    "squareness": "the model's coefficients EC0Y, EB0Z, EA0Z (dx = -EC0Y*y + EB0Z*z, dy = "
    "-EA0Z*z) with every component zero at the reference position and the straightness "
    "without slope over the travel; another reference trades the angular errors there with "
    "them, so they belong to this reference (and to the lever arms' origin, the machine "
    "origin): they are the squareness of the axis lines through the reference only when the "
    "reference is the machine origin and every axis carries the tool (a bridge CMM); with a "
    "work chain or another reference they are the model's coefficients, not any lines' "
    "squareness",
    "squareness_through_reference": "the deviation from 90 degrees of the angle between the "
    "least-squares reference straight lines (ISO 230-1), over each axis' travel, of the "
    "trajectories through the reference position, tool offset 0, same signs",
    "squareness_region": "the same for the mean least-squares reference straight lines of "
    "the trajectories over the measured region, tool offset 0: no rigid motion changes it, "
    "so it does not depend on the reference"}
"""summary.json's ``datum.squareness_defined``: where the two squareness figures are defined."""


def datum_summary(model, pitch: dict | None, region: dict | None, t=(0.0, 0.0, 0.0)) -> dict:
    """summary.json's ``datum`` and the verdict's: the reference the map's figures belong to,
    the datum-free volumetric figures (mm), the rigid part the reference decides, the
    reference-based max with the reference at the region's centre and corners, and the region
    squareness (rad)."""
    ref = [float(v) for v in model.kinematics.reference]
    box = region or model.kinematics.travel
    inside = all(box[a][0] - 1e-6 <= r <= box[a][1] + 1e-6 for a, r in zip(AXES, ref,
                                                                           strict=True))
    # a rejected fit's lack of fit bounds the datum-free figures too (its residuals are free
    # of the frame's rigid motion): one u with the reference-based figures (finding 11)
    free = with_lack_of_fit(datum_free_with_u(figure_model(model), pitch, region, t), model)
    try:
        spread = reference_spread(model, pitch, region, t)
        moved = {"min": spread["min_um"] * 1e-3, "max": spread["max_um"] * 1e-3,
                 "at_centre": spread["at_centre_um"] * 1e-3,
                 "references": "the region's centre and its 8 corners, on the nodes"}
    except ValueError as exc:  # a model whose span the reference changes: not re-expressed
        moved = {"min": None, "max": None, "at_centre": None, "references": str(exc)}
    square = region_squareness(model, pitch, region)
    through = line_squareness(model, ref)
    return {
        "reference_mm": dict(zip(AXES, ref, strict=True)),
        "reference_inside_measured_region": inside,
        "datum_free_max_mm": free["max_um"] * 1e-3, "datum_free_u_max_mm":
        free["u_max_um"] * 1e-3, "datum_free_rms_mm": free["rms_um"] * 1e-3,
        "datum_free_u_rms_mm": free["u_rms_um"] * 1e-3, "datum_free_max_at_mm": free["at_mm"],
        "rigid_part": {"centre_mm": free["rigid"]["centre_mm"], **{
            f"{k}_{unit}": [v * 1e-3 if unit == "mm" else v * 1e-6 for v in free["rigid"][
                f"{k}_{'um' if unit == 'mm' else 'urad'}"]]
            for k, unit in (("translation", "mm"), ("u_translation", "mm"),
                            ("rotation", "rad"), ("u_rotation", "rad"))},
            "what": "the least-squares rigid motion of the reference-based map over the "
            "region (translation at centre_mm, rotation about it): what the reference decides"},
        "reference_based_max_mm_with_reference_in_region": moved,
        "squareness_through_reference": {s: v for s, (v, _) in through.items()},
        "squareness_through_reference_u": {s: u for s, (_, u) in through.items()},
        "squareness_region": {s: v for s, (v, _) in square.items()},
        "squareness_region_u": {s: u for s, (_, u) in square.items()},
        "squareness_defined": dict(SQUARENESS_DEFINED),
        "tool_offset_mm": [float(v) for v in np.broadcast_to(np.asarray(t, float), 3)],
        "pass_fail": "the reference-based figure (volumetric_mm.grid_max_measured_region, "
        "grid_rms_measured_region): the error the compensation tables remove, relative to the "
        "reference position; the datum-free figure is stated beside it, not judged "
        "(docs/errormap.md, 'The reference position')"}


__all__ = [
    "SQUARENESS_DEFINED",
    "RigidFree",
    "datum_free_with_u",
    "datum_summary",
    "line_squareness",
    "reference_spread",
    "region_squareness",
    "rereference",
    "residual_free_with_u",
    "rigid_free_figures",
]
