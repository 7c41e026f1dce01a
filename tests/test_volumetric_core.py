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
from helpers_hand_maps import PITCH, TRAVEL, map_of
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
