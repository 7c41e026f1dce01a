"""The volumetric figures (app/errormap/volumetric.py) against values computed by hand.

The verdict's figure: max and RMS of the modelled |error| over the measured region at a tool
offset, and their 1σ. The maps here have hand-set parameters on a bridge CMM (tool chain X, Y,
Z; travel X 0..1500, Y 0..1200, Z −1000..0 mm; reference (0, 0, 0)), so the field is known in
closed form (model.basis: Legendre P_k(u) − P_k(u_ref), u = 2(q − lo)/(hi − lo) − 1):

- EXX[P2] = c: e = (f(x), 0, 0), f = c (P2(u) − P2(−1)) = 1.5 c (u² − 1), largest |f| = 1.5|c|
  at x = 750 mm, which is no node at a 100 mm pitch (the nodes alone give 1.5|c|(1 − 1/225),
  0.44 % low), ∂|f|/∂c = 1.5 there;
- EAZ[P1] = r (roll of Z, the last tool axis, lever arm r_Z = t): e = ε × t with
  ε = (r (P1(u_z) − P1(1)), 0, 0) = (2 r z / 1000, 0, 0), so at t = (0, 0, t_z)
  e = (0, −2 r z t_z / 1000, 0) and nothing at t = 0;
- EXX[P1] = a, EYY[P1] = b: e = (2 a x / 1500, 2 b y / 1200, 0), the u of the error vector at a
  node from the 2 × 2 covariance written out.

Fast (well under a second of CPU a test) so that mutation testing runs it for every mutant of
the module (docs/testing.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers_hand_maps import PITCH, TRAVEL, composite_gauss, map_of
from scipy.integrate import quad

from app.errormap.volumetric import (
    grid_nodes,
    largest_u,
    max_and_rms,
    neighbourhood_max,
    region_axes_of,
    travel_axes,
    volumetric_with_u,
)


def test_grid_lines_and_nodes_by_hand() -> None:
    """10 steps per axis by default, the pitch's steps otherwise (at least 2 nodes), the
    nodes in C order (X slowest, Z fastest)."""
    default = travel_axes(TRAVEL)
    assert [len(q) for q in default] == [11, 11, 11]
    np.testing.assert_allclose(default[0], np.arange(11) * 150.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(default[2], -1000.0 + np.arange(11) * 100.0, rtol=0, atol=1e-12)
    at = travel_axes(TRAVEL, {"X": 100.0, "Y": 300.0, "Z": 5000.0})
    np.testing.assert_allclose(at[0], np.arange(16) * 100.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(at[1], [0.0, 300.0, 600.0, 900.0, 1200.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(at[2], [-1000.0, 0.0], rtol=0, atol=1e-12)  # at least 2
    # an axis the pitch does not name takes the default 10 steps
    assert len(travel_axes(TRAVEL, {"X": 100.0})[1]) == 11
    nodes = grid_nodes(map_of({}), {"X": 750.0, "Y": 1200.0, "Z": 500.0})
    want = [(x, y, z) for x in (0.0, 750.0, 1500.0) for y in (0.0, 1200.0)
            for z in (-1000.0, -500.0, 0.0)]
    np.testing.assert_allclose(nodes, want, rtol=0, atol=1e-12)


def test_region_axes_are_the_grid_lines_inside_plus_the_bounds() -> None:
    """The pitch's lines strictly inside the region (1e-6 mm from a bound is on it), then the
    bounds; a region of zero width along an axis: that one position."""
    axes = region_axes_of(TRAVEL, PITCH, {"X": (150.0, 400.0), "Y": (200.0 - 1e-7, 1200.0),
                                          "Z": (-500.0, -500.0)})
    np.testing.assert_allclose(axes[0], [150.0, 200.0, 300.0, 400.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(axes[1], [200.0 - 1e-7, *np.arange(300.0, 1201.0, 100.0)],
                               rtol=0, atol=1e-9)
    assert axes[1][-1] == 1200.0 and len(axes[1]) == 11  # 1200 once: the line is the bound
    np.testing.assert_array_equal(axes[2], [-500.0])
    # a line 0.5 mm inside a bound is a node of its own
    axes = region_axes_of(TRAVEL, PITCH, {"X": (199.5, 400.5), "Y": (0.0, 1200.0),
                                          "Z": (-1000.0, 0.0)})
    np.testing.assert_allclose(axes[0], [199.5, 200.0, 300.0, 400.0, 400.5], rtol=0, atol=1e-12)
    whole = region_axes_of(TRAVEL, PITCH)
    np.testing.assert_allclose(whole[0], np.arange(16) * 100.0, rtol=0, atol=1e-12)


def _f(x: np.ndarray, c: float) -> np.ndarray:
    """EXX[P2] = c on X 0..1500 mm, zero at x = 0: 1.5 c (u² − 1), mm."""
    u = 2.0 * np.asarray(x) / 1500.0 - 1.0
    return 1.5 * c * (u * u - 1.0)


def _rms_by_quad(c: float, x0: float, x1: float, h: float | None = None) -> float:
    """The volume RMS of f over x0..x1 (f depends on x only), by adaptive quadrature, mm; with
    ``h``, what composite 2-point Gauss-Legendre over steps of h gives: f² is a quartic, so
    each step's rule misses exactly D h⁵ / 4320 of its integral, D = (f²)⁗ = (1.5 c)² · 24 ·
    (2/1500)⁴."""
    mean_square = quad(lambda x: float(_f(x, c)) ** 2, x0, x1, epsabs=0, epsrel=1e-13)[0] / (
        x1 - x0)
    if h is not None:
        mean_square -= (1.5 * c) ** 2 * 24.0 * (2.0 / 1500.0) ** 4 * h**4 / 4320.0
    return math.sqrt(mean_square)


def test_a_maximum_between_the_nodes_is_refined_to_the_peak() -> None:
    """EXX[P2] = 8 µm: the max 12 µm at x = 750 mm (between the 700 and 800 mm nodes) and its u
    1.5 σ_c; the RMS that of f by adaptive quadrature and its u = RMS · σ_c / |c| (the RMS is
    homogeneous of degree 1 in c). Composite 2-point Gauss over 15 steps of 100 mm misses
    (1.5c)² · 24 · 16 h⁴ / (4320 L⁴) of the mean square of the quartic f² (1.6e-6 relative in
    the RMS), held to 1e-9 with that term; the node-only max is 0.44 % low."""
    c, sc = -8e-3, 0.4e-3
    v = volumetric_with_u(map_of({"EXX[P2]": c}, {"EXX[P2]": sc**2}), PITCH)
    assert v["max_um"] == pytest.approx(1.5 * abs(c) * 1e3, rel=1e-9)
    assert v["at_mm"][0] == pytest.approx(750.0, abs=0.05)
    assert 0.0 <= v["at_mm"][1] <= 1200.0 and -1000.0 <= v["at_mm"][2] <= 0.0
    assert v["u_max_um"] == pytest.approx(1.5 * sc * 1e3, rel=1e-9)
    rms = _rms_by_quad(c, 0.0, 1500.0)
    assert rms == pytest.approx(1.5 * abs(c) * math.sqrt(8.0 / 15.0), rel=1e-12)
    assert v["rms_um"] == pytest.approx(_rms_by_quad(c, 0.0, 1500.0, h=100.0) * 1e3, rel=1e-9)
    assert v["u_rms_um"] == pytest.approx(v["rms_um"] * sc / abs(c), rel=1e-9)
    assert v["nodes"] == 16 * 13 * 11
    assert v["region_mm"] == {a: list(r) for a, r in TRAVEL.items()}
    assert v["measured_region"] is False
    assert v["tool_offset_mm"] == [0.0, 0.0, 0.0]
    # the fit passed: u is the covariance part alone
    assert v["lack_of_fit"] == "explained" and v["u_max_cov_um"] == v["u_max_um"]


def test_a_region_ending_before_the_peak_has_its_max_on_its_bound() -> None:
    """Over X 100..500 mm the largest |f| is at the bound x = 500 (u = −1/3: 1.5|c| · 8/9),
    not at 750; the RMS over that part only; the region stated, with its flag."""
    c, sc = 6e-3, 0.3e-3
    region = {"X": (100.0, 500.0), "Y": (250.0, 1150.0), "Z": (-900.0, -50.0)}
    v = volumetric_with_u(map_of({"EXX[P2]": c}, {"EXX[P2]": sc**2}), PITCH, region)
    assert v["max_um"] == pytest.approx(1.5 * c * 8.0 / 9.0 * 1e3, rel=1e-12)
    assert v["at_mm"][0] == pytest.approx(500.0, abs=1e-9)
    assert 250.0 <= v["at_mm"][1] <= 1150.0 and -900.0 <= v["at_mm"][2] <= -50.0
    assert v["u_max_um"] == pytest.approx(1.5 * sc * 8.0 / 9.0 * 1e3, rel=1e-9)
    # the X steps are 100 mm (nodes 100, 200, …, 500)
    assert v["rms_um"] == pytest.approx(_rms_by_quad(c, 100.0, 500.0, h=100.0) * 1e3, rel=1e-9)
    assert v["u_rms_um"] == pytest.approx(v["rms_um"] * sc / c, rel=1e-9)
    assert v["region_mm"] == {a: list(r) for a, r in region.items()}
    assert v["measured_region"] is True
    assert v["nodes"] == 5 * 11 * 10  # X 100, 200..400, 500; Y 250, 300..1100, 1150; Z


def test_the_lever_arm_of_the_tool_offset_and_the_frame_left_out() -> None:
    """EAZ[P1] = r with t = (0, 0, −200): |e| = |2 r z t_z / 1000|, largest at z = −1000 mm,
    u from σ_r likewise; at t = 0 the same map has no volumetric error (max, RMS and their u 0:
    no division by a zero max). The measurement frame's terms (TX0 = 50 µm, RZ0 = 20 µrad, with
    variances) move nothing: they are not the machine's error."""
    r, sr, tz = 5e-6, 0.5e-6, -200.0
    frame = {"TX0": 0.05, "RZ0": 20e-6}
    m = map_of({"EAZ[P1]": r, **frame}, {"EAZ[P1]": sr**2, "TX0": 1e-4, "RZ0": 1e-10})
    v = volumetric_with_u(m, PITCH, t=(0.0, 0.0, tz))
    assert v["max_um"] == pytest.approx(2.0 * r * 1000.0 * abs(tz) / 1000.0 * 1e3, rel=1e-12)
    assert v["at_mm"][2] == pytest.approx(-1000.0, abs=1e-9)
    assert v["u_max_um"] == pytest.approx(2.0 * sr * abs(tz) * 1e3, rel=1e-9)
    # |e| = 2 r |t_z| |z| / 1000 is linear in z: RMS = 2 r |t_z| √(E[z²]) / 1000, E[z²] = 1e6/3
    rms = 2.0 * r * abs(tz) * math.sqrt(1e6 / 3.0) / 1000.0
    assert v["rms_um"] == pytest.approx(rms * 1e3, rel=1e-9)
    assert v["u_rms_um"] == pytest.approx(rms * 1e3 * sr / r, rel=1e-9)
    assert v["tool_offset_mm"] == [0.0, 0.0, tz]
    zero = volumetric_with_u(m, PITCH)
    for key in ("max_um", "u_max_um", "rms_um", "u_rms_um"):
        assert zero[key] == 0.0, key


def test_largest_u_is_the_worst_direction_at_the_worst_node() -> None:
    """EXX[P1] = a, EYY[P1] = b with σ_a, σ_b and correlation ρ: at node (x, y) the error's
    covariance is [[σa² gx², ρ σa σb gx gy], [·, σb² gy²]] (gx = 2x/1500, gy = 2y/1200), largest
    at the corner x = 1500, y = 1200 (gx = gy = 2), whose largest eigenvalue is
    (A + B)/2 + √(((A − B)/2)² + D²) — more than either diagonal element, since ρ ≠ 0."""
    sa, sb, rho = 0.3e-3, 0.2e-3, 0.6
    m = map_of({"EXX[P1]": 1e-3, "EYY[P1]": -2e-3}, {"EXX[P1]": sa**2, "EYY[P1]": sb**2},
               {("EXX[P1]", "EYY[P1]"): rho * sa * sb})
    u, where = largest_u(m, PITCH)
    A, B, D = (2 * sa) ** 2, (2 * sb) ** 2, rho * sa * sb * 4
    assert u == pytest.approx(math.sqrt((A + B) / 2 + math.sqrt(((A - B) / 2) ** 2 + D * D)),
                              rel=1e-9)
    assert u > 2 * sa * 1.05  # the worst direction is not an axis
    assert where[:2] == pytest.approx([1500.0, 1200.0], abs=1e-9)
    # inside a region the worst node is the region's corner there: gx = 2·600/1500, gy = 1
    u, where = largest_u(m, PITCH, {"X": (0.0, 600.0), "Y": (0.0, 600.0), "Z": (-1000.0, 0.0)})
    A, B, D = (0.8 * sa) ** 2, sb**2, rho * sa * sb * 0.8
    assert u == pytest.approx(math.sqrt((A + B) / 2 + math.sqrt(((A - B) / 2) ** 2 + D * D)),
                              rel=1e-9)
    assert where[:2] == pytest.approx([600.0, 600.0], abs=1e-9)
    # the tool offset's lever arm: the roll EAZ[P1] seen at t = (0, 0, −200), worst at z = −1000
    m = map_of({}, {"EAZ[P1]": (0.5e-6) ** 2, "TY0": 1.0})
    u, where = largest_u(m, PITCH, t=(0.0, 0.0, -200.0))
    assert u == pytest.approx(2.0 * 0.5e-6 * 200.0, rel=1e-9)
    assert where[2] == pytest.approx(-1000.0, abs=1e-9)
    assert largest_u(m, PITCH) == (0.0, pytest.approx(where, abs=2000.0))  # nothing at t = 0


def test_max_and_rms_asks_the_error_at_nodes_and_quadrature_points_only() -> None:
    """``error`` is asked at the node grid and the 2-point Gauss points between its nodes
    (mid ± half/√3 of each interval, weights ∝ the interval), ``between`` at the refinement's
    positions; the figures of a known function: |e| = |(x, 2y, 0) − (1, 0, 0)| (quadratic |e|²:
    the quadrature is exact) over a box with one Y position."""
    axes = [np.array([0.0, 1.0, 3.0]), np.array([2.0]), np.array([-1.0, 1.0])]
    asked: list[np.ndarray] = []
    refine: list[np.ndarray] = []

    def field(p: np.ndarray) -> np.ndarray:
        return np.column_stack([p[:, 0] - 1.0, 2.0 * p[:, 1], np.zeros(len(p))])

    def error(p):
        asked.append(np.array(p))
        return field(p)

    def between(p):
        refine.append(np.array(p))
        return field(p)

    got = max_and_rms(error, axes, between)
    nodes = np.array([(x, 2.0, z) for x in (0.0, 1.0, 3.0) for z in (-1.0, 1.0)])
    g = 1.0 / math.sqrt(3.0)
    gx = [0.5 - 0.5 * g, 0.5 + 0.5 * g, 2.0 - g, 2.0 + g]
    points = np.array([(x, 2.0, z) for x in gx for z in (-g, g)])
    assert len(asked) == 2
    np.testing.assert_allclose(asked[0], nodes, rtol=0, atol=1e-12)
    np.testing.assert_allclose(asked[1], points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got["points"], points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got["weights"], np.repeat([0.5, 0.5, 1.0, 1.0], 2) / 6.0,
                               rtol=0, atol=1e-15)
    assert len(refine) == 8  # REFINE_LEVELS zooms, each asking ``between``
    # |e|² = (x − 1)² + 16 over x 0..3 (uniform): E[(x − 1)²] = 1, so RMS √17
    assert got["rms"] == pytest.approx(math.sqrt(17.0), rel=1e-12)
    assert got["max"] == pytest.approx(math.sqrt(4.0 + 16.0), rel=1e-12)  # at x = 3
    assert got["at"] == pytest.approx([3.0, 2.0, got["at"][2]], abs=1e-12)
    assert got["nodes"] == 6
    np.testing.assert_allclose(got["box"], [[0.0, 3.0], [2.0, 2.0], [-1.0, 1.0]], rtol=0)


def test_the_refinement_starts_from_every_local_maximum_of_the_nodes() -> None:
    """Two bumps along X on the nodes 0, 1, …, 10 mm: 1.0 exp(−((x − 3)/0.8)²) peaks on the
    node 3 (the largest node, 1.0), 1.05 exp(−((x − 7.5)/0.8)²) between the nodes 7 and 8
    (0.71 there): only a refinement started at the second local maximum of the nodes, not the
    largest node, finds the true max 1.05 at 7.5 (dense search here)."""

    def bumps(x: np.ndarray) -> np.ndarray:
        return 1.0 * np.exp(-(((x - 3.0) / 0.8) ** 2)) + 1.05 * np.exp(-(((x - 7.5) / 0.8) ** 2))

    def error(p: np.ndarray) -> np.ndarray:
        return np.column_stack([bumps(p[:, 0]), np.zeros(len(p)), np.zeros(len(p))])

    got = max_and_rms(error, [np.arange(11.0), np.array([0.0]), np.array([0.0])])
    xs = np.linspace(0.0, 10.0, 1_000_001)
    best = xs[int(np.argmax(bumps(xs)))]
    assert best == pytest.approx(7.5, abs=0.01)
    assert got["at"][0] == pytest.approx(best, abs=1e-3)
    assert got["max"] == pytest.approx(float(bumps(np.array([best]))[0]), rel=1e-7)
    assert got["max"] > 1.04


def test_largest_u_is_on_the_nodes_of_the_pitch() -> None:
    """EXX[P2] ± σ: the error's 1σ is 1.5 σ |u² − 1|, largest at x = 750 mm; largest_u takes the
    nodes only (not refined), so at a 100 mm pitch it is at the node 700 or 800 mm,
    1.5 σ (1 − 1/225), and at the default 10 steps (150 mm) on the node 750, 1.5 σ."""
    s = 0.2e-3
    m = map_of({}, {"EXX[P2]": s**2})
    u, where = largest_u(m, PITCH)
    assert u == pytest.approx(1.5 * s * (1.0 - 1.0 / 225.0), rel=1e-12)
    assert where[0] in (pytest.approx(700.0), pytest.approx(800.0))
    u, where = largest_u(m)
    assert u == pytest.approx(1.5 * s, rel=1e-12)
    assert where[0] == pytest.approx(750.0, abs=1e-9)


def test_kept_figures_are_those_of_their_own_tool_offset_pitch_and_region(monkeypatch) -> None:
    """With the figures kept in the process (app/errormap/memo; on here even where mutation
    testing switches it off), a second call with another tool offset, region or pitch gets its
    own figure, by hand as above: the roll EAZ[P1] = r is 0 at t = 0 and 2 r |t_z| at
    (0, 0, t_z); EXX[P2] = c is 1.5 |c| over the travel and 1.5 |c| 8/9 over X 100..500; its
    RMS carries the Gauss rule's error term of its own X step (100 or the default 150 mm)."""
    monkeypatch.delenv("VOLMAP_NO_MEMO", raising=False)
    r, c = 5e-6, 4e-3
    m = map_of({"EAZ[P1]": r, "EXX[P2]": c}, {"EAZ[P1]": 1e-12, "EXX[P2]": 1e-8})
    roll = map_of({"EAZ[P1]": r}, {"EAZ[P1]": 1e-12})
    for _ in range(2):  # the second round is served from what the first kept
        assert volumetric_with_u(roll, PITCH)["max_um"] == 0.0
        assert volumetric_with_u(roll, PITCH, t=(0.0, 0.0, -300.0))["max_um"] == pytest.approx(
            2 * r * 300.0 * 1e3, rel=1e-12)
        assert volumetric_with_u(m, PITCH)["max_um"] == pytest.approx(1.5 * c * 1e3, rel=1e-9)
        region = {"X": (100.0, 500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
        assert volumetric_with_u(m, PITCH, region)["max_um"] == pytest.approx(
            1.5 * c * 8.0 / 9.0 * 1e3, rel=1e-9)
        for pitch, h in ((PITCH, 100.0), (None, 150.0)):
            assert volumetric_with_u(m, pitch)["rms_um"] == pytest.approx(
                _rms_by_quad(c, 0.0, 1500.0, h=h) * 1e3, rel=1e-9)


def test_a_maximum_between_the_nodes_in_two_axes_at_once() -> None:
    """EXX[P2] = c₁ and EYY[P2] = c₂: |e| = 1.5 √(c₁² (1 − u²)² + c₂² (1 − v²)²), largest at
    u = v = 0, (750, 600) mm, 1.5 √(c₁² + c₂²); at a 100 mm X and a 400 mm Y pitch neither is
    a node line (700/800, 400/800): the refinement moves in x and y together."""
    c1, c2 = 6e-3, -8e-3
    m = map_of({"EXX[P2]": c1, "EYY[P2]": c2}, {"EXX[P2]": 1e-8, "EYY[P2]": 1e-8})
    v = volumetric_with_u(m, {"X": 100.0, "Y": 400.0, "Z": 250.0})
    assert v["max_um"] == pytest.approx(1.5 * math.hypot(c1, c2) * 1e3, rel=1e-8)  # < 1 nm
    assert v["at_mm"][:2] == pytest.approx([750.0, 600.0], abs=0.1)


def test_gauss_legendre_is_numpys_two_point_rule_on_every_interval() -> None:
    """Composite 2-point Gauss-Legendre over unequal intervals: on [a, b] the points and weights
    of ``numpy.polynomial.legendre.leggauss(2)`` mapped by x ↦ (a + b)/2 + (b − a)/2 · x (weights
    × (b − a)/2), interval after interval, the lower point first; integers taken as numbers;
    one node: itself with weight 1."""
    from app.errormap.volumetric import _gauss_legendre

    q = np.array([-3.0, -1.0, 0.5, 4.0, 4.25])
    want_p, want_w = composite_gauss(q)
    points, weights = _gauss_legendre(q)
    np.testing.assert_allclose(points, want_p, rtol=0, atol=1e-15)
    np.testing.assert_allclose(weights, want_w, rtol=0, atol=1e-15)
    points, weights = _gauss_legendre([0, 1, 3])  # integer nodes: 0.5 ∓ 0.5/√3, 2 ∓ 1/√3
    g = 1.0 / math.sqrt(3.0)
    np.testing.assert_allclose(points, [0.5 - 0.5 * g, 0.5 + 0.5 * g, 2.0 - g, 2.0 + g],
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(weights, [0.5, 0.5, 1.0, 1.0], rtol=0, atol=1e-15)
    points, weights = _gauss_legendre(np.array([-250.0]))
    assert points.tolist() == [-250.0] and weights.tolist() == [1.0]


def test_gauss_legendre_integrates_cubics_exactly_and_misses_the_quartic_by_h5() -> None:
    """Σ w pᵏ = ∫ pᵏ exactly for k ≤ 3 over the whole span of unequal intervals; for p⁴ each
    interval of width h misses f⁗ h⁵ / 4320 = 24 h⁵ / 4320 (the 2-point rule's error term), so
    the rule's point 1/√3 is pinned to ~1e-12."""
    from app.errormap.volumetric import _gauss_legendre

    q = np.array([-3.0, -1.0, 0.5, 4.0, 4.25, 7.0])
    points, weights = _gauss_legendre(q)
    a, b = q[0], q[-1]
    for k in range(4):
        exact = (b ** (k + 1) - a ** (k + 1)) / (k + 1)
        assert weights @ points**k == pytest.approx(exact, rel=1e-13, abs=1e-13), k
    h = np.diff(q)
    exact = (b**5 - a**5) / 5 - np.sum(24.0 * h**5 / 4320.0)
    assert weights @ points**4 == pytest.approx(exact, rel=1e-13)


def test_max_and_rms_refines_from_the_largest_local_maxima_in_order() -> None:
    """Six bumps along X on the nodes 0, 1, …, 20 mm; the nodes' local maxima in decreasing
    order are at 8, 14, 11, 5, 17, 2 mm (0.9, 0.8, 0.72, 0.58, 0.55, 0.50 by hand), so the
    refinement starts from the first REFINE_STARTS (4) of them, in that order: the centre of
    each start's 7 × 7 × 7 first-level positions. The true max, 1.0 at 11.4 mm (between the
    nodes, under the third start), is found; the figures' e are the error at the quadrature
    points."""
    from app.errormap.volumetric import REFINE_STARTS

    centres, amps = [2.0, 5.3, 8.0, 11.4, 14.0, 17.2], [0.5, 0.7, 0.9, 1.0, 0.8, 0.6]

    def bumps(x: np.ndarray) -> np.ndarray:
        return sum(a * np.exp(-(((x - c) / 0.7) ** 2)) for c, a in zip(centres, amps, strict=True))

    def field(p: np.ndarray) -> np.ndarray:
        return np.column_stack([np.zeros(len(p)), bumps(p[:, 0]), np.zeros(len(p))])

    asked: list[np.ndarray] = []

    def between(p: np.ndarray) -> np.ndarray:
        asked.append(np.array(p))
        return field(p)

    got = max_and_rms(field, [np.arange(21.0), np.array([5.0]), np.array([-2.0])], between)
    assert REFINE_STARTS == 4
    first = asked[0].reshape(REFINE_STARTS, 7**3, 3)[:, (7**3 - 1) // 2]  # offset (0, 0, 0)
    np.testing.assert_allclose(first, [(x, 5.0, -2.0) for x in (8.0, 14.0, 11.0, 5.0)],
                               rtol=0, atol=1e-12)
    xs = np.linspace(0.0, 20.0, 200_001)
    best = xs[int(np.argmax(bumps(xs)))]
    assert best == pytest.approx(11.4, abs=0.01)
    assert got["at"] == pytest.approx([best, 5.0, -2.0], abs=1e-3)
    assert got["max"] == pytest.approx(float(bumps(np.array([best]))[0]), rel=1e-7)
    np.testing.assert_allclose(got["e"], field(got["points"]), rtol=0, atol=0)


def test_max_and_rms_refines_along_an_axis_of_two_nodes() -> None:
    """|e| = 1 − ((x − 4)/10)² on the two nodes x = 0 and 10 mm (0.84, 0.64): the refinement
    spans the one interval (± its width) and ends at the peak x = 4, |e| = 1; the RMS of the
    quadratic |e| (its square a quartic) is the 2-point rule's, written out."""

    def field(p: np.ndarray) -> np.ndarray:
        return np.column_stack([1.0 - ((p[:, 0] - 4.0) / 10.0) ** 2, np.zeros((len(p), 2))])

    got = max_and_rms(field, [np.array([0.0, 10.0]), np.array([1.0]), np.array([2.0])])
    # the last level's positions are 10 mm / 3⁸ apart: within 7.6e-4 mm of the peak, so
    # |e| within (7.6e-4 / 10)² = 5.8e-9 of 1
    assert got["max"] == pytest.approx(1.0, abs=6e-9)
    assert got["at"] == pytest.approx([4.0, 1.0, 2.0], abs=8e-4)
    g = 5.0 / math.sqrt(3.0)
    e = field(np.array([[5.0 - g, 1.0, 2.0], [5.0 + g, 1.0, 2.0]]))[:, 0]
    assert got["rms"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-12)
    assert got["nodes"] == 2


def test_max_and_rms_over_three_axes_of_unequal_nodes() -> None:
    """Nodes asked in C order (X slowest, Z fastest) over axes of 3, 3 and 2 unequal nodes; the
    quadrature's points, weights and e aligned: |e|² = x² y² + z² + 1 for e = (x y, z, 1) is
    of degree 2 per axis, so the RMS is exact, √(E[x²] E[y²] + E[z²] + 1) = √(3 · 1 + 7 + 1)
    over X 0..3, Y −1..2, Z 1..4 (uniform), with X and Y intervals of unequal widths."""
    axes = [np.array([0.0, 1.0, 3.0]), np.array([-1.0, 1.5, 2.0]), np.array([1.0, 4.0])]
    asked: list[np.ndarray] = []

    def error(p: np.ndarray) -> np.ndarray:
        asked.append(np.array(p))
        return np.column_stack([p[:, 0] * p[:, 1], p[:, 2], np.ones(len(p))])

    got = max_and_rms(error, axes)
    want = [(x, y, z) for x in axes[0] for y in axes[1] for z in axes[2]]
    np.testing.assert_allclose(asked[0], want, rtol=0, atol=0)
    assert got["rms"] == pytest.approx(math.sqrt(11.0), rel=1e-12)
    np.testing.assert_allclose(got["e"], error(got["points"]), rtol=0, atol=0)
    # the max at the corner (3, 2, 4): |(6, 4, 1)| (|e| is convex in each coordinate)
    assert got["max"] == pytest.approx(math.sqrt(53.0), rel=1e-12)
    assert got["at"] == pytest.approx([3.0, 2.0, 4.0], abs=1e-12)


def _narrow(x: np.ndarray, centre: float, amp: float, width: float) -> np.ndarray:
    return amp * np.exp(-(((x - centre) / width) ** 2))


def test_a_local_maximum_of_the_nodes_is_one_against_its_adjacent_nodes_only() -> None:
    """Along X (nodes 0..10 mm) bumps of width 0.35 mm on the nodes 3 and 7 (1.0) and one of
    1.2 at 5.3 mm, between them: the node 5 (0.575) is a local maximum against its adjacent
    nodes 4 and 6 (~0), though the nodes two away are larger, so the refinement starts there
    too and finds the true max 1.2 (not 1.0 of the nodes 3 and 7)."""

    def line(x: np.ndarray) -> np.ndarray:
        return _narrow(x, 3.0, 1.0, 0.35) + _narrow(x, 5.3, 1.2, 0.35) + _narrow(x, 7.0, 1.0,
                                                                                  0.35)

    def error(p: np.ndarray) -> np.ndarray:
        return np.column_stack([np.zeros(len(p)), np.zeros(len(p)), line(p[:, 0])])

    nodes = line(np.arange(11.0))
    assert nodes[5] == pytest.approx(0.575, abs=0.001) and max(nodes[4], nodes[6]) < 0.03
    got = max_and_rms(error, [np.arange(11.0), np.array([0.0]), np.array([0.0])])
    assert got["max"] == pytest.approx(1.2, rel=1e-6)
    assert got["at"][0] == pytest.approx(5.3, abs=1e-3)


def test_local_maxima_of_the_nodes_are_taken_in_three_dimensions() -> None:
    """A ridge rising along Z to its top on the node (3, ·, 4) and a narrow bump 0.95 at
    (7.5, ·, 2) between the X nodes: in 3-D the nodes have two local maxima (3, 4) and (7, 2)
    and the refinement from the second finds the true max (~1.02 at x ≈ 7.5). Taken along the
    flattened node list instead, every X line's last node (z = 4) would be a "peak" (it exceeds
    its neighbours in the list, the line's z = 3 and the next line's z = 0), and the ridge's
    four largest would crowd the bump's node out of the REFINE_STARTS starts."""

    def field(p: np.ndarray) -> np.ndarray:
        x, z = p[:, 0], p[:, 2]
        ridge = np.exp(-(((x - 3.0) / 3.0) ** 2)) * (0.5 + 0.1 * z)
        bump = 0.95 * np.exp(-(((x - 7.5) / 0.5) ** 2) - ((z - 2.0) / 0.5) ** 2)
        return np.column_stack([ridge + bump, np.zeros(len(p)), np.zeros(len(p))])

    axes = [np.arange(11.0), np.array([0.0]), np.arange(5.0)]
    got = max_and_rms(field, axes)
    best = np.array([5.0, 2.0])  # a grid search, then finer ones around its best
    for span in (5.0, 0.05, 0.0005):
        xs, zs = (g.ravel() for g in np.meshgrid(
            np.clip(best[0] + np.linspace(-span, span, 201), 0.0, 10.0),
            np.clip(best[1] + np.linspace(-span, span, 201), 0.0, 4.0), indexing="ij"))
        dense = field(np.column_stack([xs, np.zeros(xs.size), zs]))[:, 0]
        best = np.array([xs[int(np.argmax(dense))], zs[int(np.argmax(dense))]])
    assert dense.max() > 1.0 > 0.9  # the ridge's top node is 0.9
    assert got["max"] == pytest.approx(dense.max(), rel=1e-7)
    assert got["at"][0] == pytest.approx(best[0], abs=1e-3)


def test_a_rejected_fit_adds_its_lack_of_fit_and_lack_of_fit_false_leaves_it_out() -> None:
    """EXX[P2] = c ± σ_c (u of the max 1.5 σ_c, of the RMS RMS · σ_c/|c|, as above) with the
    fit's χ² test rejected (χ² 100 for 20 dof) and residuals max 3 µm, RMS 1 µm: u² = g C gᵀ
    + (3 µm/√3)² for the max and + (1 µm/√3)² for the RMS, the covariance part kept beside;
    ``lack_of_fit=False`` gives the covariance part alone; a rejected fit whose residuals are
    not recorded: the covariance part, "unknown"."""
    import dataclasses

    c, sc = -8e-3, 0.4e-3
    m = map_of({"EXX[P2]": c}, {"EXX[P2]": sc**2})
    rejected = dataclasses.replace(m, chi2=100.0, residual_max_mm=3e-3, residual_rms_mm=1e-3)
    v = volumetric_with_u(rejected, PITCH)
    u_max, u_rms = 1.5 * sc * 1e3, _rms_by_quad(c, 0.0, 1500.0, h=100.0) * sc / abs(c) * 1e3
    assert v["max_um"] == pytest.approx(1.5 * abs(c) * 1e3, rel=1e-9)
    assert v["u_max_um"] == pytest.approx(math.hypot(u_max, 3.0 / math.sqrt(3)), rel=1e-9)
    assert v["u_rms_um"] == pytest.approx(math.hypot(u_rms, 1.0 / math.sqrt(3)), rel=1e-9)
    assert v["u_max_cov_um"] == pytest.approx(u_max, rel=1e-9)
    assert v["u_rms_cov_um"] == pytest.approx(u_rms, rel=1e-9)
    assert v["u_lof_max_um"] == pytest.approx(3.0 / math.sqrt(3), rel=1e-12)
    assert v["u_lof_rms_um"] == pytest.approx(1.0 / math.sqrt(3), rel=1e-12)
    assert v["lack_of_fit"] == "included"
    alone = volumetric_with_u(rejected, PITCH, lack_of_fit=False)
    assert alone["u_max_um"] == pytest.approx(u_max, rel=1e-9)
    assert alone["u_rms_um"] == pytest.approx(u_rms, rel=1e-9)
    assert alone["max_um"] == v["max_um"] and "lack_of_fit" not in alone
    unknown = volumetric_with_u(dataclasses.replace(
        m, chi2=100.0, residual_max_mm=None, residual_rms_mm=None), PITCH)
    assert unknown["lack_of_fit"] == "unknown" and unknown["u_lof_max_um"] is None
    assert unknown["u_max_um"] == pytest.approx(u_max, rel=1e-9)


def test_an_object_that_is_not_a_map_is_computed_with_its_own_pitch_region_and_offset() -> None:
    """An object with a map's kinematics, parameters, coefficients and covariance but no
    fingerprint (no degree, no ``lack_of_fit_u``) gets the figures computed, not kept: those
    of the map, by hand as above — the roll EAZ[P1] = r at t = (0, 0, −200) over Z −900..−50
    (largest at z = −900: 2 r · 900 · 200 / 1000, u from σ_r), 5 × 11 × 10 nodes of the
    region at the 100 mm pitch, no lack of fit."""
    from types import SimpleNamespace

    r, sr, tz = 5e-6, 0.5e-6, -200.0
    m = map_of({"EAZ[P1]": r}, {"EAZ[P1]": sr**2})
    duck = SimpleNamespace(kinematics=m.kinematics, params=m.params, coef=m.coef, cov=m.cov)
    region = {"X": (100.0, 500.0), "Y": (250.0, 1150.0), "Z": (-900.0, -50.0)}
    v = volumetric_with_u(duck, PITCH, region, t=(0.0, 0.0, tz))
    assert v["max_um"] == pytest.approx(2.0 * r * 900.0 * abs(tz) / 1000.0 * 1e3, rel=1e-12)
    assert v["u_max_um"] == pytest.approx(2.0 * sr * 900.0 * abs(tz) / 1000.0 * 1e3, rel=1e-9)
    assert v["at_mm"][2] == pytest.approx(-900.0, abs=1e-9)
    assert v["nodes"] == 5 * 11 * 10 and v["region_mm"] == {a: list(b) for a, b in
                                                             region.items()}
    assert v["tool_offset_mm"] == [0.0, 0.0, tz] and v["lack_of_fit"] == "explained"
    want = volumetric_with_u(m, PITCH, region, t=(0.0, 0.0, tz))
    for key in ("max_um", "u_max_um", "rms_um", "u_rms_um"):
        assert v[key] == pytest.approx(want[key], rel=1e-12), key


def _dome(p0: np.ndarray):
    """|e| = exp(−Q(p − p0)), Q = dᵀ H d with H = [[1, .3, .2], [.3, 2, −.4], [.2, −.4, 1.5]]
    (positive definite, every pair of axes coupled): one peak, 1 exactly at p0."""
    H = np.array([[1.0, 0.3, 0.2], [0.3, 2.0, -0.4], [0.2, -0.4, 1.5]])

    def field(p: np.ndarray) -> np.ndarray:
        d = np.asarray(p, float) - p0
        g = np.exp(-np.einsum("ni,ij,nj->n", d, H, d))
        return np.column_stack([0.6 * g, -0.8 * g, np.zeros(len(p))])

    return field


def test_the_refinement_moves_each_axis_by_its_own_amount() -> None:
    """A dome whose top p0 = (5.37, 2.61, 1.78) mm is off the nodes by unequal amounts along
    each axis (+0.37, −0.39, −0.22 from the node (5, 3, 2)): the refinement ends on it, max
    1 to 1e-7 (the last step 1/3⁸ mm) and at p0 to 1e-4 mm, which needs every combination of
    the three axes' 7 offsets (a set of offsets that moves two axes together cannot get
    there)."""
    p0 = np.array([5.37, 2.61, 1.78])
    got = max_and_rms(_dome(p0), [np.arange(11.0), np.arange(6.0), np.arange(4.0)])
    assert got["max"] == pytest.approx(1.0, rel=1e-7)  # measured 1 − 1.2e-8
    np.testing.assert_allclose(got["at"], p0, rtol=0, atol=1e-4)


def test_each_zoom_samples_seven_positions_over_one_step_of_the_level_before() -> None:
    """REFINE_LEVELS' rule: the first zoom samples 7 positions per axis over ± one node spacing
    (1 mm here) around the start, each later one 7 over ± one step (a third of the span) of
    the one before, around its best: at level k the positions are 3^−(k+1) mm apart over
    ±3^−k mm, so the last step is 1/3⁸ of the pitch. One peak (the dome along X at 5.37 mm,
    Y and Z single positions): one start, the node 5."""
    from app.errormap.volumetric import REFINE_LEVELS

    asked: list[np.ndarray] = []
    field = _dome(np.array([5.37, 0.0, 0.0]))

    def between(p: np.ndarray) -> np.ndarray:
        asked.append(np.array(p))
        return field(p)

    got = max_and_rms(field, [np.arange(11.0), np.array([0.0]), np.array([0.0])], between)
    assert len(asked) == REFINE_LEVELS == 8
    centre = 5.0
    for k, p in enumerate(asked):
        x = np.unique(p[:, 0])
        step = 3.0 ** -(k + 1)
        np.testing.assert_allclose(x, centre + step * np.arange(-3, 4), rtol=0, atol=1e-12)
        centre = x[np.argmax(np.linalg.norm(field(np.column_stack(
            [x, np.zeros(7), np.zeros(7)])), axis=1))]
    assert got["at"][0] == pytest.approx(5.37, abs=3.0**-8)


@pytest.mark.parametrize("shape", [(7, 6, 5), (1, 4, 3), (2, 1, 1), (1, 1, 1), (16, 13, 21)])
def test_the_neighbourhood_max_is_scipys_maximum_filter(shape) -> None:
    """The discrete local maxima of the volumetric max's nodes: the same array as
    scipy.ndimage.maximum_filter(size=3, mode="nearest") gives, bit for bit, ties and flat
    regions included (rounded values), on grids with single-node axes too."""
    from scipy.ndimage import maximum_filter

    rng = np.random.default_rng(sum(shape))
    for cube in (rng.normal(size=shape), np.round(rng.normal(size=shape), 1),
                 np.full(shape, 2.5)):
        got = neighbourhood_max(cube)
        want = maximum_filter(cube, size=3, mode="nearest")
        assert got.shape == want.shape and got.tobytes() == want.tobytes()
        peaks = cube >= got
        assert peaks.any() and np.array_equal(peaks, cube >= want)
