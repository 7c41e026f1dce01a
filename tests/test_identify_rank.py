"""The map fit's rank resolution and its covariance (app/errormap/identify.py) against facts
that do not come from the code: the kinematics' lever arms (a rotation of the last axis of the
tool chain moves no reflector at tool offset 0, DESIGN.md), the invariance of structural rank
under the units and σ of the whitened design, and the fit's estimates and covariance written out
as weighted least squares with numpy. Fast, so that mutation testing runs it for every mutant of
``resolve_rank`` and ``identify`` (docs/testing.md)."""

from __future__ import annotations

import numpy as np
import pytest

from app.errormap.identify import resolve_rank
from app.errormap.model import Kinematics, design, parameters

TRAVEL = {"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
BRIDGE = Kinematics(("Y", "X", "Z"), (), TRAVEL, (0.0, 0.0, 0.0))


def grid(n=(5, 4, 4)) -> np.ndarray:
    axes = [np.linspace(lo + 50, hi - 50, k) for (lo, hi), k in zip(TRAVEL.values(), n,
                                                                    strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def whitened(kin: Kinematics, params, p: np.ndarray, t: np.ndarray, sigma: float) -> np.ndarray:
    """The design whitened by an isotropic σ (mm), rows × P."""
    return (design(kin, params, p, t) / sigma).reshape(-1, len(params))


SEPARABLE = "not separable from {}: fixed to 0"
MERGED_Z = {"EAZ[P1]": SEPARABLE.format("EA0Z"), "EBZ[P1]": SEPARABLE.format("EB0Z"),
            **{f"EAZ[P{k}]": SEPARABLE.format("EYZ") for k in (2, 3)},
            **{f"EBZ[P{k}]": SEPARABLE.format("EXZ") for k in (2, 3)}}
"""t = (0, 0, −100): Z's roll EAZ turns the arm into Δy = 100 · EAZ(z), Y's straightness along
Z (orders ≥ 2) and, for P1 (linear in z), the squareness EA0Z (Δy = −EA0Z · z); EBZ likewise
into EXZ and EB0Z. The rotation of the axis furthest from the base is the one fixed."""


@pytest.mark.parametrize("offset, no_effect, merged", [
    ((0.0, 0.0, 0.0), ("EAZ", "EBZ", "ECZ", "ECX"), {}),
    ((0.0, 0.0, -100.0), ("ECZ", "ECX"), MERGED_Z),
], ids=["offset-0", "offset-z"])
def test_rotations_without_lever_arm_have_no_effect_at_any_scale(offset, no_effect,
                                                                 merged) -> None:
    """One reflector on a bridge CMM (tool chain Y, X, Z). Z is the last axis: its lever arm is
    the tool offset t, and X's is t + (0, 0, z). At t = 0 the rotations EAZ, EBZ, ECZ and X's
    yaw ECX (a turn about z of a vector along z) move nothing: these 12 parameters (orders
    1..3) are fixed as having no effect, and nothing else is fixed. At t = (0, 0, −100) only
    ECZ and ECX move nothing; EAZ, EBZ then act like straightness of Z and squareness and are
    merged (MERGED_Z). Structural rank does not depend on the unit or the σ of the whitened
    design: the same parameters are kept, for the same reasons, whether its columns are 1e-3
    or 1e15 long."""
    params = parameters(3, kin=BRIDGE)
    p = grid()
    t = np.tile(offset, (len(p), 1))
    results = [resolve_rank(BRIDGE, params, whitened(BRIDGE, params, p, t, sigma))
               for sigma in (0.5e-3, 1e7, 1e-12)]
    kept, fixed = results[0]
    norms = np.linalg.norm(whitened(BRIDGE, params, p, t, 1e7), axis=0)
    assert norms.max() < 1e-2  # the σ = 1e7 mm design: every column shorter than 1
    no_lever = {p.label for p in params if p.name in no_effect}
    assert len(no_lever) == 3 * len(no_effect)
    assert {lab for lab, why in fixed.items() if why.startswith("no effect")} == no_lever
    assert all(why == "no effect on the measured points (e.g. a rotation with no lever arm to "
               "the reflector)" for lab, why in fixed.items() if lab in no_lever)
    assert {lab: why for lab, why in fixed.items() if lab not in no_lever} == merged
    for k, f in results[1:]:
        assert k == kept and f == fixed
    assert len(kept) + len(fixed) == len(params)
    assert not {params[j].label for j in kept} & set(fixed)
    # nor on the unit of each parameter (mm, rad, µrad, mm/m …): columns scaled by 1e-6 … 1e6,
    # with column lengths around 1e3 and around 1e-3
    units = 10.0 ** np.random.default_rng(7).uniform(-6.0, 6.0, len(params))
    for sigma in (0.5e-3, 1e7):
        assert resolve_rank(BRIDGE, params, whitened(BRIDGE, params, p, t, sigma) * units) == (
            kept, fixed)
    # what is kept has full column rank, and every fixed column is a combination of the kept
    A = whitened(BRIDGE, params, p, t, 0.5e-3)
    A = A / np.where(np.linalg.norm(A, axis=0) > 0, np.linalg.norm(A, axis=0), 1.0)
    assert np.linalg.matrix_rank(A[:, kept]) == len(kept) == np.linalg.matrix_rank(A)


def _spd(rng: np.random.Generator, n: int, sigma: float) -> np.ndarray:
    """n random 3×3 covariances, eigenvalues (0.5…2)·σ², random axes (mm²)."""
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    lam = sigma**2 * rng.uniform(0.5, 2.0, (n, 3))
    return np.einsum("nij,nj,nkj->nik", q, lam, q)


def planted_fit(p: np.ndarray, t: np.ndarray, chi2_of_dof, seed: int):
    """identify (degree 2, no full weight) on corrections = a known map θ + a residual pattern
    r made W-orthogonal to the kept columns (W = blockdiag(C_i⁻¹), each point its own random
    anisotropic covariance) and scaled to χ² = rᵀ W r = ``chi2_of_dof(dof)``, so that the
    weighted least-squares estimate is θ exactly. Returns (map, θ of the kept, r, N = AᵀWA of
    the kept, dof, χ²), all but the map written out with numpy."""
    from app.errormap.identify import identify

    rng = np.random.default_rng(seed)
    cov = _spd(rng, len(p), 0.5e-3)
    params = parameters(2, kin=BRIDGE)
    A = design(BRIDGE, params, p, t)
    # whitening with any square root of C⁻¹ gives the same fit: use the eigen-decomposition
    lam, V = np.linalg.eigh(cov)
    S = np.einsum("nij,nj,nkj->nik", V, 1.0 / np.sqrt(lam), V)  # C^(-1/2), symmetric
    Aw = np.einsum("nij,njk->nik", S, A).reshape(-1, len(params))
    kept, _ = resolve_rank(BRIDGE, params, Aw)
    theta = np.zeros(len(params))
    theta[kept] = rng.normal(0.0, 1e-6, len(kept))  # µm / µrad-sized parameters (mm, rad)
    dof = 3 * len(p) - len(kept)
    target = chi2_of_dof(dof)
    z = rng.normal(size=3 * len(p))
    Q, _ = np.linalg.qr(Aw[:, kept])
    rw = z - Q @ (Q.T @ z)
    rw *= np.sqrt(target / (rw @ rw)) if target > 0 else 0.0
    r = np.linalg.solve(S, rw.reshape(-1, 3, 1))[:, :, 0]  # back from whitened: C^(1/2) r_w
    d = A @ theta + r
    m = identify(BRIDGE, p, t, d, cov, degree=2)
    assert [q.label for q in m.params] == [params[j].label for j in kept]
    np.testing.assert_array_equal(m.measured_error, d)  # what the map was fitted to
    return m, theta[kept], r, Aw[:, kept].T @ Aw[:, kept], dof, target


def check_fit(m, theta, r, N, dof, target, scale, tol: float = 1e-9) -> None:
    """The map is the weighted least-squares fit with covariance N⁻¹ · scale (``tol``: relative
    to the largest value, for the rounding of the design's conditioning)."""
    np.testing.assert_allclose(m.coef, theta, rtol=0, atol=tol * np.abs(theta).max())
    assert m.chi2 == pytest.approx(target, rel=1e-9, abs=1e-12) and m.dof == dof
    np.testing.assert_allclose(m.residual, r, rtol=0, atol=tol * (np.abs(r).max() + 1e-9))
    assert m.cov_scale == pytest.approx(scale, rel=1e-12)
    C = np.linalg.inv(N) * scale
    np.testing.assert_allclose(m.cov, C, rtol=100 * tol, atol=tol * np.abs(C).max())
    assert np.array_equal(m.cov, m.cov.T)


@pytest.mark.parametrize("side", [-1, 1], ids=["just-inside-5%", "just-outside-5%"])
def test_the_fit_is_weighted_least_squares_scaled_only_beyond_5_percent(side) -> None:
    """coef = (AᵀWA)⁻¹ AᵀW d, its covariance (AᵀWA)⁻¹, the residual d − A coef; χ² at the 5 %
    critical value of χ²(dof) (scipy.stats.chi2.isf) times 1 ∓ 1e-6: just inside the
    covariance is the plain one, just outside it is scaled by χ²/dof (the Birge ratio
    squared)."""
    from scipy.stats import chi2 as chi2_dist

    p0 = grid((4, 4, 3))
    offsets = [(0.0, 0.0, -100.0), (100.0, 0.0, -100.0), (0.0, 100.0, -50.0)]
    p = np.concatenate([p0] * len(offsets))
    t = np.concatenate([np.tile(o, (len(p0), 1)) for o in offsets])
    m, theta, r, N, dof, target = planted_fit(
        p, t, lambda dof: float(chi2_dist.isf(0.05, dof)) * (1.0 + side * 1e-6), 16)
    check_fit(m, theta, r, N, dof, target, 1.0 if side < 0 else target / dof)
    assert m.residuals_explained == (side < 0)


def test_the_scale_rule_at_one_and_at_zero_degrees_of_freedom() -> None:
    """12 points at four reflector offsets in a pattern that leaves 35 of the 39 degree-2
    parameters estimable (ECX and ECZ have no lever arm at the offsets used): 36 coordinates,
    dof = 1; χ² = 20 (p = 8e-6) is rejected and scales the covariance by 20. Four points:
    every coordinate is fitted (dof = 0), there is nothing to scale by (and no division by
    0)."""
    offs = np.array([(0.0, 0.0, 0.0), (0.0, 0.0, -100.0), (100.0, 0.0, -100.0),
                     (0.0, 100.0, -100.0)])
    pattern = [0, 1, 1, 1, 1, 0, 0, 3, 0, 0, 3, 1]
    rng = np.random.default_rng(93)
    p = rng.uniform([0.0, 0.0, -1000.0], [1500.0, 1200.0, 0.0], (len(pattern), 3))
    m, theta, r, N, dof, target = planted_fit(p, offs[pattern], lambda dof: 20.0, 17)
    assert dof == 1
    # 12 random positions: an ill-conditioned design, rounding of 6e-8 relative measured
    check_fit(m, theta, r, N, dof, target, 20.0, tol=1e-6)
    assert not m.residuals_explained
    p4 = rng.uniform([0.0, 0.0, -1000.0], [1500.0, 1200.0, 0.0], (4, 3))
    m, theta, r, N, dof, target = planted_fit(p4, offs[[2, 3, 2, 3]], lambda dof: 0.0, 18)
    assert dof == 0 and m.chi2 > 0.0  # rounding leaves a χ² > 0 (the rule must not divide)
    check_fit(m, theta, r, N, dof, target, 1.0, tol=1e-6)


def test_degree_below_2_is_refused_and_2_is_the_lowest() -> None:
    from app.errormap.identify import identify

    p = grid((4, 4, 3))
    t = np.tile((0.0, 0.0, -100.0), (len(p), 1))
    cov = np.tile(np.eye(3) * 1e-6, (len(p), 1, 1))
    with pytest.raises(ValueError, match=r"^degree must be at least 2 \(straightness starts at "
                                         r"P2\)$"):
        identify(BRIDGE, p, t, np.zeros_like(p), cov, degree=1)
    m = identify(BRIDGE, p, t, np.zeros_like(p), cov, degree=2)
    assert m.degree == 2 and max(q.order for q in m.params) == 2


def test_a_bspline_map_has_spans_plus_2_functions_and_recovers_a_spline_exactly() -> None:
    """Cubic B-splines on N uniform spans: N + 3 functions, one fewer after the value at the
    reference is removed (N + 2: orders 1..N + 2), two fewer for straightness (its slope;
    orders 2..N + 2) (docs/errormap.md, ``parameters``). With N = 3 over X = 0..1500 mm the
    knots are 0, 500, 1000, 1500, so EXX(x) = c · max(0, x − 500)³ is in the spline space (not
    a polynomial: a degree-4 Legendre map cannot hold it), zero at the reference x = 0; noise-free
    corrections (EXX(x), 0, 0) (X is on the tool chain: sign +1) are recovered exactly."""
    from dataclasses import replace

    from app.errormap.identify import identify

    kin = replace(BRIDGE, basis="bspline", spans=3)
    p0 = grid((8, 4, 4))
    offsets = [(0.0, 0.0, -100.0), (100.0, 0.0, -100.0), (0.0, 100.0, -50.0)]
    p = np.concatenate([p0] * len(offsets))
    t = np.concatenate([np.tile(o, (len(p0), 1)) for o in offsets])
    c = 5e-12  # mm / mm³: 5 µm at x = 1500
    d = np.zeros_like(p)
    d[:, 0] = c * np.maximum(0.0, p[:, 0] - 500.0) ** 3
    cov = np.tile(np.eye(3) * (0.5e-3) ** 2, (len(p), 1, 1))
    m = identify(kin, p, t, d, cov, degree=4)
    orders = {n: sorted(q.order for q in m.params if q.name == n) for n in ("EXX", "EYX")}
    assert orders == {"EXX": [1, 2, 3, 4, 5], "EYX": [2, 3, 4, 5]}
    q = np.linspace(0.0, 1500.0, 31)
    value, _ = m.component("EXX", q)
    np.testing.assert_allclose(value, c * np.maximum(0.0, q - 500.0) ** 3, rtol=0, atol=1e-9)
    assert m.chi2 < 1e-12


@pytest.mark.parametrize("ratio, determined", [(1.6, True), (0.85, False)],
                         ids=["just-above", "just-below"])
def test_rank_tolerance_from_both_sides(ratio, determined) -> None:
    """RANK_RTOL's rule: a singular value of the column-normalized whitened design below
    RANK_RTOL times the largest is a structural zero. Three columns by hand: EXX[P1] = e₁,
    EYY[P1] = e₂, EXX[P2] = (e₁ + δ e₃) / |…|; its normalized singular values are
    √(1 + cos φ), 1, √(1 − cos φ) with tan φ = δ, so the smallest over the largest is
    tan(φ/2) (set to ``ratio`` · RANK_RTOL: δ = tan(2 atan(ratio · RANK_RTOL))). Just above
    EXX[P2] is kept; just below it is fixed as a combination of EXX's other order."""
    from app.errormap.identify import RANK_RTOL
    from app.errormap.model import Parameter

    target = ratio * RANK_RTOL
    delta = np.tan(2.0 * np.arctan(target))
    Aw = np.zeros((5, 3))
    Aw[0, 0] = 3.0  # any lengths: the rule normalizes the columns
    Aw[1, 1] = 0.2
    Aw[0, 2], Aw[2, 2] = 7.0, 7.0 * delta
    s = np.linalg.svd(Aw / np.linalg.norm(Aw, axis=0), compute_uv=False)
    assert s[-1] / s[0] == pytest.approx(target, rel=1e-6)
    params = [Parameter("EXX", 1), Parameter("EYY", 1), Parameter("EXX", 2)]
    kept, fixed = resolve_rank(BRIDGE, params, Aw)
    if determined:
        assert kept == [0, 1, 2] and fixed == {}
    else:
        assert kept == [0, 1]
        assert fixed == {"EXX[P2]": "not determined by these data: on the measured positions "
                         "it equals a combination of this component's other orders (too few "
                         "distinct positions along X): fixed to 0"}


def test_one_y_plane_determines_nothing_along_y() -> None:
    """Points in the plane y = 600 mm only (6 × 5 positions in X, Z, three reflector offsets):
    every component of Y is one constant there, a rigid motion the frame terms already hold,
    so all of them (every order) are fixed; so is EC0Y, whose Δx = −EC0Y · 600 mm is a shift
    along x: the frame's TX0. Nothing of X or Z is fixed."""
    xs, zs = np.linspace(50.0, 1450.0, 6), np.linspace(-950.0, -50.0, 5)
    plane = np.array([(x, 600.0, z) for x in xs for z in zs])
    offsets = [(0.0, 0.0, -100.0), (100.0, 0.0, -100.0), (0.0, 100.0, -100.0)]
    p = np.concatenate([plane] * len(offsets))
    t = np.concatenate([np.tile(o, (len(plane), 1)) for o in offsets])
    params = parameters(2, kin=BRIDGE)
    kept, fixed = resolve_rank(BRIDGE, params, whitened(BRIDGE, params, p, t, 0.5e-3))
    along_y = {q.label for q in params if q.name[2:] == "Y" and len(q.name) == 3}
    assert len(along_y) == 10  # EXY, EZY: P2; EYY, EAY, EBY, ECY: P1, P2
    assert set(fixed) == along_y | {"EC0Y"}
    assert len(kept) == len(params) - len(fixed)
    assert fixed["EC0Y"] == "not separable from the measurement frame's TX0: fixed to 0"


def test_a_fixed_parameter_names_its_three_largest_partners() -> None:
    """EXY[P3]'s column by hand = 1.0 EXX + 0.9 EYY + 0.8 EZZ + 0.7 EAX (unit columns, any
    lengths): it is the highest order, so the one fixed, and its reason names the three
    largest contributions, alphabetically, not the fourth."""
    from app.errormap.model import Parameter

    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.normal(size=(12, 4)))
    Aw = np.column_stack([Q * [2.0, 0.5, 3.0, 1.5], Q @ [1.0, 0.9, 0.8, 0.7] * 4.0])
    params = [Parameter("EXX", 1), Parameter("EYY", 1), Parameter("EZZ", 1),
              Parameter("EAX", 1), Parameter("EXY", 3)]
    kept, fixed = resolve_rank(BRIDGE, params, Aw)
    assert kept == [0, 1, 2, 3]
    assert fixed == {"EXY[P3]": "not separable from EXX, EYY, EZZ: fixed to 0"}


MACHINE_TOOL = Kinematics(("Z",), ("Y", "X"), TRAVEL, (0.0, 0.0, 0.0))
"""Z on the column (tool chain); the table X rides on the saddle Y (work chain base → work)."""


@pytest.mark.parametrize("kin, pair, fixed_one", [
    (BRIDGE, ("EAY", "EAX"), "EAX"),  # the bridge's X rides on Y: X is further from the base
    (BRIDGE, ("EBX", "EBZ"), "EBZ"),  # the ram Z, last of the tool chain
    (MACHINE_TOOL, ("EAY", "EAX"), "EAX"),  # the table X on the saddle Y
    (MACHINE_TOOL, ("ECY", "ECZ"), "ECZ"),  # the tool chain's rotations before the work chain's
    (BRIDGE, ("EYY", "EAY"), "EAY"),  # a rotation before a translation of the same order
], ids=["bridge-X-over-Y", "bridge-Z-over-X", "table-X-over-saddle-Y", "tool-before-work",
        "rotation-before-translation"])
def test_a_tie_between_two_axes_fixes_the_rotation_furthest_from_the_base(kin, pair,
                                                                          fixed_one) -> None:
    """docs/errormap.md's convention where it decides (review 5, E7): two parameters of the same
    order whose columns are one (any lengths), among independent others; the one fixed is the
    rotation of the axis furthest from the base (the tool chain's last axis first, then the
    work chain's last), a rotation before any other component. Columns by hand, so the tie is
    exact whatever the kinematics would make of real points."""
    from app.errormap.model import Parameter

    rng = np.random.default_rng(7)
    Q, _ = np.linalg.qr(rng.normal(size=(10, 3)))
    params = [Parameter("EXX", 1), Parameter(pair[0], 1), Parameter("EZZ", 1),
              Parameter(pair[1], 1)]
    Aw = np.column_stack([Q[:, 0] * 2.0, Q[:, 1] * 0.7, Q[:, 2], Q[:, 1] * 5.0])
    kept, fixed = resolve_rank(kin, params, Aw)
    assert list(fixed) == [f"{fixed_one}[P1]"], fixed
    other = pair[0] if fixed_one == pair[1] else pair[1]
    assert fixed[f"{fixed_one}[P1]"] == f"not separable from {other}: fixed to 0"
    assert sorted(kept) == [j for j, q in enumerate(params) if q.name != fixed_one]
