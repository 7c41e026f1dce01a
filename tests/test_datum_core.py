"""The datum-free figures, the squareness of reference lines and the reference's share
(app/errormap/datum.py) against values computed by hand.

Maps with hand-set parameters on a machine whose tool chain is X, Y, Z (base → X → Y → Z →
tool; by DESIGN.md's rule the lever arms are r_X = (0, y, z) + t, r_Y = (0, 0, z) + t,
r_Z = t), travel X 0..1500, Y 0..1200, Z −1000..0 mm, reference (0, 0, 0). Over a box with
centred coordinates d and variances V_x, V_y, V_z (L²/12: the map's composite Gauss quadrature
is exact for the moments of degree ≤ 3 used here) the least-squares rigid motion of a field
whose only term is e_i = −s d_j (a shear) is found by hand: minimising E|e − τ − ω × d|² gives
τ = mean e and ω_k = s V_j / (V_i + V_j) about the axis k normal to i, j, leaving

    e' = −s (V_i d_j e_i + V_j d_i e_j) / (V_i + V_j),
    max |e'| = |s| √(V_i² (L_j/2)² + V_j² (L_i/2)²) / (V_i + V_j)  (at a corner),
    RMS(e') = |s| √(V_i V_j / (V_i + V_j)).

- EC0Y = s: e = (−s y, 0, 0), so i = x, j = y, rotation about z of +s V_y/(V_x + V_y);
- EAZ[P1] = r at t = (0, 0, t_z): e = ε_Z × t = (0, −2 r z t_z / 1000, 0) (EAZ(z) = 2 r z /
  1000 on Z −1000..0 with the reference at 0): i = y, j = z, s = 2 r t_z / 1000, rotation about
  x of +s V_z/(V_y + V_z) (ω × d has Δy = −ω_x d_z, as Δx = −ω_z d_y);
- ECX[P1] = k: the yaw γ(x) = 2 k x / 1500 of X acting on r_X: e = (−γ y, 0, 0), so the
  least-squares line along Y through a position p has slope −2 k p_x / 1500 in x, along X
  −2 k p_y / 1500: EC0Y* = −(M_xy + M_yx) = 2 k p_x / 1500 through p (eq. 3), 2 k x̄ / 1500
  over a region (mean slope over the lines).

Fast, so that mutation testing runs it for every mutant of the module (docs/testing.md).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers_hand_maps import PITCH, TRAVEL, composite_gauss, map_of

from app.errormap.datum import (
    datum_free_with_u,
    datum_summary,
    line_squareness,
    reference_spread,
    region_squareness,
)

REGION = {"X": (100.0, 1400.0), "Y": (200.0, 1000.0), "Z": (-900.0, -100.0)}
L = {a: hi - lo for a, (lo, hi) in REGION.items()}
V = {a: v**2 / 12.0 for a, v in L.items()}
CENTRE = [(lo + hi) / 2 for lo, hi in REGION.values()]
COARSE = {"X": 325.0, "Y": 200.0, "Z": 200.0}


def shear(s: float, i: str, j: str, region: dict | None = None) -> tuple[float, float, float]:
    """(max |e'|, RMS e', ω_k / s) of e_i = −s d_j after its rigid motion over ``region``
    (default REGION; module docstring)."""
    ext = {a: hi - lo for a, (lo, hi) in (region or REGION).items()}
    vi, vj = ext[i] ** 2 / 12.0, ext[j] ** 2 / 12.0
    mx = abs(s) * math.sqrt(vi**2 * (ext[j] / 2) ** 2 + vj**2 * (ext[i] / 2) ** 2) / (vi + vj)
    return mx, abs(s) * math.sqrt(vi * vj / (vi + vj)), vj / (vi + vj)


def test_datum_free_figures_of_a_squareness_by_hand() -> None:
    """EC0Y = 20 µrad ± 0.5 µrad: the datum-free max at a corner, the RMS, both u (linear in
    s: figure · σ/|s|), the rigid part (translation −s ȳ in x, rotation about z
    s V_y/(V_x + V_y) through the region's centre) and their u."""
    s, ss = 20e-6, 0.5e-6
    m = map_of({"EC0Y": s}, {"EC0Y": ss**2})
    f = datum_free_with_u(m, PITCH, REGION)
    mx, rms, w = shear(s, "X", "Y")
    assert f["max_um"] == pytest.approx(mx * 1e3, rel=1e-9)
    assert f["u_max_um"] == pytest.approx(mx * 1e3 * ss / s, rel=1e-9)
    assert f["rms_um"] == pytest.approx(rms * 1e3, rel=1e-9)
    assert f["u_rms_um"] == pytest.approx(rms * 1e3 * ss / s, rel=1e-9)
    assert [abs(f["at_mm"][k] - CENTRE[k]) for k in range(2)] == pytest.approx(
        [L["X"] / 2, L["Y"] / 2], abs=1e-9)  # a corner in x and y
    rigid = f["rigid"]
    assert rigid["centre_mm"] == pytest.approx(CENTRE, abs=1e-9)
    assert rigid["translation_um"] == pytest.approx([-s * CENTRE[1] * 1e3, 0.0, 0.0], abs=1e-9)
    assert rigid["u_translation_um"] == pytest.approx([ss * CENTRE[1] * 1e3, 0.0, 0.0],
                                                      abs=1e-9)
    assert rigid["rotation_urad"] == pytest.approx([0.0, 0.0, s * w * 1e6], abs=1e-9)
    assert rigid["u_rotation_urad"] == pytest.approx([0.0, 0.0, ss * w * 1e6], abs=1e-9)
    assert f["region_mm"] == {a: list(r) for a, r in REGION.items()}
    assert f["tool_offset_mm"] == [0.0, 0.0, 0.0]
    # at a tool offset the squareness field is the same: the rigid fit about c + t
    ft = datum_free_with_u(m, PITCH, REGION, t=(10.0, -20.0, -200.0))
    for key in ("max_um", "u_max_um", "rms_um", "u_rms_um"):
        assert ft[key] == pytest.approx(f[key], rel=1e-9), key
    assert ft["rigid"]["centre_mm"] == pytest.approx(
        [CENTRE[0] + 10.0, CENTRE[1] - 20.0, CENTRE[2] - 200.0], abs=1e-9)
    assert ft["rigid"]["translation_um"] == pytest.approx(rigid["translation_um"], abs=1e-9)
    assert ft["tool_offset_mm"] == [10.0, -20.0, -200.0]


def test_datum_free_figures_of_a_roll_seen_through_the_tool_offset() -> None:
    """EAZ[P1] = r at t = (0, 0, −250): e = (0, −2 r z t_z / 1000, 0), the shear of y by z
    with s = 2 r t_z / 1000 (module docstring); its rotation about x through the region's
    centre; at t = 0 the same map has no error (figures and u 0)."""
    r, sr, tz = 8e-6, 1e-6, -250.0
    m = map_of({"EAZ[P1]": r}, {"EAZ[P1]": sr**2})
    f = datum_free_with_u(m, PITCH, REGION, t=(0.0, 0.0, tz))
    s = 2.0 * r * tz / 1000.0
    mx, rms, w = shear(s, "Y", "Z")
    assert f["max_um"] == pytest.approx(mx * 1e3, rel=1e-9)
    assert f["u_max_um"] == pytest.approx(mx * 1e3 * sr / r, rel=1e-9)
    assert f["rms_um"] == pytest.approx(rms * 1e3, rel=1e-9)
    assert f["u_rms_um"] == pytest.approx(rms * 1e3 * sr / r, rel=1e-9)
    # e_y = −s z = −s d_z − s z̄: translation −s z̄ in y, ω_x = s V_z / (V_y + V_z)
    assert f["rigid"]["translation_um"] == pytest.approx([0.0, -s * CENTRE[2] * 1e3, 0.0],
                                                         abs=1e-9)
    assert f["rigid"]["rotation_urad"] == pytest.approx([s * w * 1e6, 0.0, 0.0], abs=1e-9)
    zero = datum_free_with_u(m, PITCH, REGION)
    for key in ("max_um", "u_max_um", "rms_um", "u_rms_um"):
        assert zero[key] == 0.0, key


def test_squareness_of_lines_and_of_the_region_from_a_yaw_by_hand() -> None:
    """ECX[P1] = k: EC0Y* = 2 k p_x / 1500 for the lines through p and 2 k x̄ / 1500 over the
    region (module docstring), u likewise from σ_k; the other two 0. The model's EC0Y (0) is
    not that: a yaw with a lever arm tilts the lines."""
    k, sk = 30e-6, 2e-6
    m = map_of({"ECX[P1]": k}, {"ECX[P1]": sk**2})
    for p in ((600.0, 300.0, -400.0), (1500.0, 1200.0, 0.0)):
        got = line_squareness(m, p)
        assert got["EC0Y"][0] == pytest.approx(2 * k * p[0] / 1500.0, rel=1e-9)
        assert got["EC0Y"][1] == pytest.approx(2 * sk * p[0] / 1500.0, rel=1e-9)
        for s in ("EB0Z", "EA0Z"):
            assert got[s] == pytest.approx((0.0, 0.0), abs=1e-15)
    got = region_squareness(m, PITCH, REGION)
    assert got["EC0Y"][0] == pytest.approx(2 * k * CENTRE[0] / 1500.0, rel=1e-9)
    assert got["EC0Y"][1] == pytest.approx(2 * sk * CENTRE[0] / 1500.0, rel=1e-9)
    for s in ("EB0Z", "EA0Z"):
        assert got[s] == pytest.approx((0.0, 0.0), abs=1e-15)


def test_the_reference_moves_a_scale_error_by_hand() -> None:
    """EXX[P1] = a: e_x = a' (x − r_x) with the reference at r (a' = 2a/1500), so on the
    region's nodes the reference-based max is a' L_x / 2 with r at the centre and a' L_x with r
    at a corner (min, max of the 9 references); the datum-free max a' L_x / 2 whatever r."""
    a = 6e-3
    m = map_of({"EXX[P1]": a}, {"EXX[P1]": (0.1e-3) ** 2})
    slope = 2 * a / 1500.0
    spread = reference_spread(m, PITCH, REGION)
    assert spread["at_centre_um"] == pytest.approx(slope * L["X"] / 2 * 1e3, rel=1e-9)
    assert spread["min_um"] == pytest.approx(slope * L["X"] / 2 * 1e3, rel=1e-9)
    assert spread["max_um"] == pytest.approx(slope * L["X"] * 1e3, rel=1e-9)
    assert spread["references"] == 9
    free = datum_free_with_u(m, PITCH, REGION)
    assert free["max_um"] == pytest.approx(slope * L["X"] / 2 * 1e3, rel=1e-9)
    assert free["rms_um"] == pytest.approx(slope * math.sqrt(V["X"]) * 1e3, rel=1e-9)
    # over the travel (no region): the centre 750, the corners 0 and 1500
    spread = reference_spread(m, PITCH)
    assert spread["min_um"] == pytest.approx(slope * 750.0 * 1e3, rel=1e-9)
    assert spread["max_um"] == pytest.approx(slope * 1500.0 * 1e3, rel=1e-9)


def test_datum_summary_in_mm_and_rad_by_hand() -> None:
    """summary.json's ``datum`` of the EC0Y map: the figures of the first test in mm and rad,
    the reference (0, 0, 0) outside the region (inside the travel), the reference spread (a
    squareness does not depend on the reference: all 9 give |s| · y_max at y = 1000 mm), the
    region squareness s and the lines' squareness through the reference s."""
    s, ss = 20e-6, 0.5e-6
    m = map_of({"EC0Y": s}, {"EC0Y": ss**2})
    d = datum_summary(m, PITCH, REGION)
    mx, rms, w = shear(s, "X", "Y")
    assert d["reference_mm"] == {"X": 0.0, "Y": 0.0, "Z": 0.0}
    assert d["reference_inside_measured_region"] is False
    assert datum_summary(m, PITCH, None)["reference_inside_measured_region"] is True
    assert d["datum_free_max_mm"] == pytest.approx(mx, rel=1e-9)
    assert d["datum_free_u_max_mm"] == pytest.approx(mx * ss / s, rel=1e-9)
    assert d["datum_free_rms_mm"] == pytest.approx(rms, rel=1e-9)
    assert d["datum_free_u_rms_mm"] == pytest.approx(rms * ss / s, rel=1e-9)
    assert len(d["datum_free_max_at_mm"]) == 3
    rigid = d["rigid_part"]
    assert rigid["centre_mm"] == pytest.approx(CENTRE, abs=1e-9)
    assert rigid["translation_mm"] == pytest.approx([-s * CENTRE[1], 0.0, 0.0], abs=1e-12)
    assert rigid["u_translation_mm"] == pytest.approx([ss * CENTRE[1], 0.0, 0.0], abs=1e-12)
    assert rigid["rotation_rad"] == pytest.approx([0.0, 0.0, s * w], abs=1e-15)
    assert rigid["u_rotation_rad"] == pytest.approx([0.0, 0.0, ss * w], abs=1e-15)
    assert rigid["what"] == ("the least-squares rigid motion of the reference-based map over "
                             "the region (translation at centre_mm, rotation about it): what "
                             "the reference decides")
    moved = d["reference_based_max_mm_with_reference_in_region"]
    for key in ("min", "max", "at_centre"):
        assert moved[key] == pytest.approx(s * 1000.0, rel=1e-9), key
    assert moved["references"] == "the region's centre and its 8 corners, on the nodes"
    assert d["squareness_region"] == pytest.approx({"EC0Y": s, "EB0Z": 0.0, "EA0Z": 0.0},
                                                   abs=1e-15)
    assert d["squareness_region_u"] == pytest.approx({"EC0Y": ss, "EB0Z": 0.0, "EA0Z": 0.0},
                                                     abs=1e-15)
    assert d["squareness_through_reference"] == pytest.approx(
        {"EC0Y": s, "EB0Z": 0.0, "EA0Z": 0.0}, abs=1e-15)
    assert d["squareness_through_reference_u"] == pytest.approx(
        {"EC0Y": ss, "EB0Z": 0.0, "EA0Z": 0.0}, abs=1e-15)
    assert d["tool_offset_mm"] == [0.0, 0.0, 0.0]
    assert set(d["squareness_defined"]) == {"squareness", "squareness_through_reference",
                                            "squareness_region"}
    assert d["pass_fail"] == (
        "the reference-based figure (volumetric_mm.grid_max_measured_region, "
        "grid_rms_measured_region): the error the compensation tables remove, relative to the "
        "reference position; the datum-free figure is stated beside it, not judged "
        "(docs/errormap.md, 'The reference position')")


def test_rereference_trades_a_yaw_with_the_squareness_by_hand() -> None:
    """ECX[P1] = k and EC0Y = s, reference moved to r: the yaw zero at r_x is
    γ' = 2 k (x − r_x) / 1500, so the same field −γ y − s y needs EC0Y' = s + 2 k r_x / 1500
    (no rigid motion takes an x error growing with y alone); the other parameters keep their
    values, the frame terms are dropped, and cov' = T C Tᵀ with T's row for EC0Y
    (1, 2 r_x / 1500) over (EC0Y, ECX[P1])."""
    from app.errormap.datum import rereference

    k, s, vk, vs, cks = 30e-6, 5e-6, (2e-6) ** 2, (0.5e-6) ** 2, -0.3 * 2e-6 * 0.5e-6
    m = map_of({"ECX[P1]": k, "EC0Y": s, "EXX[P1]": 2e-3, "TX0": 0.1},
               {"ECX[P1]": vk, "EC0Y": vs, "EXX[P1]": 1e-8}, {("ECX[P1]", "EC0Y"): cks})
    ref = (450.0, 300.0, -200.0)
    r = rereference(m, ref)
    assert r.kinematics.reference == ref
    assert [p.name for p in r.params if p.name.startswith(("T", "R"))] == []
    g = 2 * ref[0] / 1500.0
    assert r.scalar("EC0Y")[0] == pytest.approx(s + g * k, rel=1e-9, abs=0)
    assert r.scalar("EC0Y")[1] == pytest.approx(math.sqrt(vs + g * g * vk + 2 * g * cks),
                                                rel=1e-9, abs=0)
    labels = [p.label for p in r.params]
    for label, v in (("ECX[P1]", k), ("EXX[P1]", 2e-3)):
        assert r.coef[labels.index(label)] == pytest.approx(v, rel=1e-9, abs=0), label
    others = [j for j, lab in enumerate(labels) if lab not in ("ECX[P1]", "EXX[P1]", "EC0Y")]
    assert np.abs(r.coef[others]).max() < 1e-12 * k


def test_the_reference_is_inside_the_region_up_to_1e_6_mm() -> None:
    """summary.json's ``reference_inside_measured_region`` for the reference (0, 0, 0): a bound
    1e-6 mm away still holds it, from either side; 0.5 mm away does not."""
    m = map_of({"EC0Y": 5e-6}, {"EC0Y": 1e-12})
    coarse = {"X": 500.0, "Y": 600.0, "Z": 500.0}
    for x, z, inside in (((1e-6, 1400.0), (-900.0, 0.0), True),
                         ((0.5, 1400.0), (-900.0, 0.0), False),
                         ((0.0, 1400.0), (-900.0, -1e-6), True),
                         ((0.0, 1400.0), (-900.0, -0.5), False)):
        region = {"X": x, "Y": (0.0, 1000.0), "Z": z}
        got = datum_summary(m, coarse, region)["reference_inside_measured_region"]
        assert got is inside, (x, z)


def test_datum_summary_is_of_its_own_pitch_and_tool_offset() -> None:
    """The pitch EBZ[P1] = b of Z seen at t = (t_x, 0, 0) (lever arm t): Δz = −EBZ(z) t_x =
    κ z, κ = −2 b t_x / 1000, a stretch of z over the travel, so the datum-free max is
    |κ| 500 mm (the mean taken off; no rotation fits a stretch) and, re-referenced to r_z (EBZ
    zero there: the field κ (z − r_z) plus a translation), the reference-based max is |κ| 500
    with r_z at the centre, |κ| 1000 at the corners; at t = 0 the map has no error. EXX[P2] =
    c over the travel: with the reference at a corner (x = 0 or 1500, where f = 0) the
    reference-based max on the nodes is |f| at the node nearest 750 mm, 1.5 |c| (1 − 1/225) at
    a 100 mm pitch and 1.5 |c| at the default 150 mm (750 a node), the least of the 9; at the
    centre f − f(750) = 1.5 c u², 1.5 |c| at the ends; the datum-free RMS is the sd of f,
    1.5 |c| √(4/45), less the Gauss rule's error term of the pitch's step.

    (Not the roll EAZ at t = (0, 0, t_z): its Δy = −EAZ(z) t_z is linear in z like the
    squareness EA0Z's −EA0Z z, so at one tool offset the two are one column, and how the
    re-referencing least squares splits them decides the re-referenced figure.)"""
    b, tx = 8e-6, 300.0
    m = map_of({"EBZ[P1]": b}, {"EBZ[P1]": 1e-12})
    d = datum_summary(m, PITCH, None, t=(tx, 0.0, 0.0))
    kappa = abs(2.0 * b * tx / 1000.0)
    assert d["datum_free_max_mm"] == pytest.approx(kappa * 500.0, rel=1e-9)
    assert d["datum_free_rms_mm"] == pytest.approx(kappa * 1000.0 / math.sqrt(12.0), rel=1e-9)
    assert d["tool_offset_mm"] == [tx, 0.0, 0.0]
    moved = d["reference_based_max_mm_with_reference_in_region"]
    assert moved["at_centre"] == pytest.approx(kappa * 500.0, rel=1e-9)
    assert moved["min"] == pytest.approx(kappa * 500.0, rel=1e-9)
    assert moved["max"] == pytest.approx(kappa * 1000.0, rel=1e-9)
    d0 = datum_summary(m, PITCH, None)
    assert d0["datum_free_max_mm"] == 0.0
    assert d0["reference_based_max_mm_with_reference_in_region"]["max"] == 0.0
    c = 4e-3
    m = map_of({"EXX[P2]": c}, {"EXX[P2]": 1e-8})
    quartic = (1.5 * c) ** 2 * 24.0 * (2.0 / 1500.0) ** 4 / 4320.0  # × h⁴: the Gauss error
    for pitch, h, node_max in ((PITCH, 100.0, 1.5 * c * (1 - 1 / 225)), (None, 150.0, 1.5 * c)):
        d = datum_summary(m, pitch, None)
        moved = d["reference_based_max_mm_with_reference_in_region"]
        assert moved["min"] == pytest.approx(node_max, rel=1e-9)  # the corners
        assert moved["at_centre"] == pytest.approx(1.5 * c, rel=1e-9)  # 1.5 c u², ends nodes
        assert d["datum_free_rms_mm"] == pytest.approx(
            math.sqrt((1.5 * c) ** 2 * 4.0 / 45.0 - quartic * h**4), rel=1e-9)


def test_a_map_the_reference_cannot_re_express_keeps_its_datum_free_figures(monkeypatch
                                                                            ) -> None:
    """Where re-expressing the map with another reference fails (``_rereference``'s
    ValueError: the reference would change the model's span), summary.json's spread is None
    with the reason, and the datum-free figures and squareness are still stated."""
    import app.errormap.datum as datum

    def refuse(*_args, **_kw):
        raise ValueError("the reference (750.0, 600.0, -500.0) changes the model's span")

    monkeypatch.setattr(datum, "_rereference", refuse)
    s = 20e-6
    d = datum_summary(map_of({"EC0Y": s}, {"EC0Y": 1e-12}), PITCH, REGION)
    assert d["reference_based_max_mm_with_reference_in_region"] == {
        "min": None, "max": None, "at_centre": None,
        "references": "the reference (750.0, 600.0, -500.0) changes the model's span"}
    assert d["datum_free_max_mm"] == pytest.approx(shear(s, "X", "Y")[0], rel=1e-9)
    assert d["squareness_region"]["EC0Y"] == pytest.approx(s, rel=1e-9)


def test_datum_summary_squareness_is_of_its_region_and_pitch() -> None:
    """summary.json's region squareness over its own region and pitch: the yaw ECX[P1] = k gives
    2 k x̄ / 1500 (x̄ the region's X centre, 900 mm over X 300..1500, 750 over the travel),
    and the straightness EYX[P3] = c (Δy = g(x) = c (P3(u) + 1)) adds −M_yx, M_yx its mean
    least-squares slope E[g d_x] / V_x, whose quartic integrand the composite 2-point Gauss
    rule misses by D h⁴ / 4320 (D = 24 · c · 5/2 · (2/1500)³; V_x is exact), so a 100 mm
    and the default 150 mm pitch differ (both leave uniform X steps over 300..1500)."""
    k, c = 30e-6, 5e-3
    m = map_of({"ECX[P1]": k, "EYX[P3]": c}, {"ECX[P1]": 1e-12, "EYX[P3]": 1e-10}, degree=3)

    def g(x: np.ndarray) -> np.ndarray:
        u = 2.0 * x / 1500.0 - 1.0
        return c * ((5 * u**3 - 3 * u) / 2 + 1.0)

    def ec0y(x0: float, x1: float, h: float) -> float:
        xm, vx = (x0 + x1) / 2, (x1 - x0) ** 2 / 12
        t, w = np.polynomial.legendre.leggauss(8)  # one 8-point rule: exact for degree 15
        x = xm + (x1 - x0) / 2 * t
        egd = float(w @ (g(x) * (x - xm))) / 2
        d4 = 24.0 * c * 2.5 * (2.0 / 1500.0) ** 3
        return 2 * k * xm / 1500.0 - (egd - d4 * h**4 / 4320.0) / vx

    region = {"X": (300.0, 1500.0), "Y": (200.0, 1000.0), "Z": (-900.0, -100.0)}
    for pitch, h in ((PITCH, 100.0), (None, 150.0)):
        got = datum_summary(m, pitch, region)["squareness_region"]["EC0Y"]
        assert got == pytest.approx(ec0y(300.0, 1500.0, h), rel=1e-9, abs=0), pitch
    got = datum_summary(m, PITCH, None)["squareness_region"]["EC0Y"]
    assert got == pytest.approx(ec0y(0.0, 1500.0, 100.0), rel=1e-9, abs=0)


def test_all_three_squareness_of_lines_and_region_from_angular_errors_by_hand() -> None:
    """Yaw ECX[P1] = k, pitch EBX[P1] = b, roll EAX[P1] = a of X (lever arm r_X = (0, y, z)),
    roll EAY[P1] = a₂ of Y (r_Y = (0, 0, z)) and straightness EYX[P2] = c (Δy = g(x) =
    1.5 c (u² − 1)): at tool offset 0

        e_x = (2/1500)(−k x y + b x z),  e_y = −(2a/1500) x z − (2a₂/1200) y z + g(x),
        e_z = (2a/1500) x y,

    so the slopes M_ij = ∂e_i/∂x_j at a position (the lines through it, and over a region its
    centroid: the fit of a bilinear term is its mean partial) give by eq. 3

        EC0Y = (2/1500)(k x + a z) − g'(x̄),  EB0Z = (2/1500)(b x + a y),  EA0Z = (2a₂/1200) y,

    with g'(x̄) = 6 c u(x̄) / 1500 the least-squares slope of g over X's extent in the region
    (x̄ its centre), 0 over the whole travel (the lines: Legendre P2 has no slope there). u
    from the independent σ of each parameter, the figures being linear in them."""
    vals = {"ECX[P1]": 30e-6, "EBX[P1]": -20e-6, "EAX[P1]": 10e-6, "EAY[P1]": 15e-6,
            "EYX[P2]": 4e-3}
    sig = {"ECX[P1]": 2e-6, "EBX[P1]": 1e-6, "EAX[P1]": 3e-6, "EAY[P1]": 0.5e-6,
           "EYX[P2]": 0.2e-3}
    k, b, a, a2, c = vals.values()
    m = map_of(vals, {lab: s**2 for lab, s in sig.items()})

    def hand(x: float, y: float, z: float, gslope: tuple[float, float]) -> dict:
        """{name: (value, u)} from the rows over (k, b, a, a₂, c) written above."""
        rows = {"EC0Y": (2 * x / 1500, 0.0, 2 * z / 1500, 0.0, -gslope[1]),
                "EB0Z": (0.0, 2 * x / 1500, 2 * y / 1500, 0.0, 0.0),
                "EA0Z": (0.0, 0.0, 0.0, 2 * y / 1200, 0.0)}
        theta, s = np.array([k, b, a, a2, c]), np.array(list(sig.values()))
        return {n: (float(np.dot(r, theta)), float(np.sqrt(np.sum((np.array(r) * s) ** 2))))
                for n, r in rows.items()}

    for p in ((600.0, 300.0, -400.0), (1500.0, 0.0, -1000.0)):
        got, want = line_squareness(m, p), hand(*p, (0.0, 0.0))
        for s in ("EC0Y", "EB0Z", "EA0Z"):
            assert got[s][0] == pytest.approx(want[s][0], rel=1e-9, abs=1e-15), (p, s)
            assert got[s][1] == pytest.approx(want[s][1], rel=1e-9, abs=1e-15), (p, s)
    region = {"X": (300.0, 1500.0), "Y": (200.0, 1000.0), "Z": (-900.0, -300.0)}
    centre = [(lo + hi) / 2 for lo, hi in region.values()]
    u = 2 * centre[0] / 1500 - 1
    got = region_squareness(m, PITCH, region)
    want = hand(*centre, (6 * c * u / 1500, 6 * u / 1500))
    for s in ("EC0Y", "EB0Z", "EA0Z"):
        assert got[s][0] == pytest.approx(want[s][0], rel=1e-9, abs=1e-15), s
        assert got[s][1] == pytest.approx(want[s][1], rel=1e-9, abs=1e-15), s


def test_a_straightness_has_no_slope_over_the_travel_whatever_the_line() -> None:
    """DESIGN.md: straightness has no slope of its least-squares line over the travel — with
    Legendre orders ≥ 2 it is orthogonal to every line there — so the squareness of the lines
    through any position is 0 for a map of straightness only, here EYX[P3] (odd, cubic: a
    line sampled over another span or stretched about its middle would see a slope) on a
    travel X 100..1500 mm that does not start at 0; the position may be given as integers."""
    from app.errormap.model import Kinematics

    m = map_of({"EYX[P3]": 5e-3}, {"EYX[P3]": 1e-8}, degree=3)
    travel = {"X": (100.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
    m = dataclasses.replace(m, kinematics=Kinematics(("X", "Y", "Z"), (), travel,
                                                     (100.0, 0.0, 0.0)))
    for p in ((600, 300, -400), (1500.0, 1200.0, 0.0)):
        got = line_squareness(m, p)
        for s in ("EC0Y", "EB0Z", "EA0Z"):
            assert got[s] == pytest.approx((0.0, 0.0), abs=1e-12 * 5e-3 / 1400), (p, s)
    # integers as floats: the same lines (no truncation of the sampled positions)
    m = map_of({"ECX[P1]": 30e-6, "EYX[P2]": 4e-3}, {"ECX[P1]": 1e-12})
    assert line_squareness(m, (601, 300, -400)) == line_squareness(m, (601.0, 300.0, -400.0))


def test_datum_free_u_is_the_law_of_propagation_by_finite_differences() -> None:
    """GUM 5.2.2 written out: u² = Σ_jk (∂F/∂θ_j) C_jk (∂F/∂θ_k) with ∂F/∂θ_j by central
    differences of the figure F itself (the map re-evaluated with θ_j ± h: max refined, rigid
    fit redone), for the datum-free max, RMS and the rigid part's translation and rotation, on
    a map of four correlated parameters at a tool offset (EXX[P2] peaks inside, EC0Y shears,
    the roll EAZ[P1] acts through t, EYX[P2] bends): independent of the module's gradients
    (eq. 2, A' θ with the rigid fit in the linearisation). The max is at one place (a unique
    peak), so its derivative is the partial there; the rigid part is linear in θ. A coarse
    pitch (325, 200, 200 mm over the region) keeps the nine evaluations fast."""
    labels = ["EXX[P2]", "EC0Y", "EAZ[P1]", "EYX[P2]"]
    theta = np.array([6e-3, 20e-6, 5e-6, -3e-3])
    sd = np.array([0.3e-3, 1e-6, 0.5e-6, 0.2e-3])
    corr = np.array([[1.0, 0.4, -0.2, 0.1], [0.4, 1.0, 0.3, -0.5], [-0.2, 0.3, 1.0, 0.2],
                     [0.1, -0.5, 0.2, 1.0]])
    C = corr * np.outer(sd, sd)
    t = (20.0, -30.0, -150.0)

    def figures(th: np.ndarray) -> dict:
        m = map_of(dict(zip(labels, th, strict=True)),
                   {lab: C[i, i] for i, lab in enumerate(labels)},
                   {(labels[i], labels[j]): C[i, j] for i in range(4) for j in range(i + 1, 4)})
        return datum_free_with_u(m, COARSE, REGION, t=t)

    f = figures(theta)

    def flat(d: dict) -> np.ndarray:
        r = d["rigid"]
        return np.array([d["max_um"], d["rms_um"], *r["translation_um"], *r["rotation_urad"]])

    grad = []
    for j in range(4):
        h = np.zeros(4)
        h[j] = 1e-3 * abs(theta[j])
        grad.append((flat(figures(theta + h)) - flat(figures(theta - h))) / (2 * h[j]))
    grad = np.array(grad)  # (4 parameters, 8 figures)
    u = np.sqrt(np.einsum("jf,jk,kf->f", grad, C, grad))
    r = f["rigid"]
    stated = np.array([f["u_max_um"], f["u_rms_um"], *r["u_translation_um"],
                       *r["u_rotation_urad"]])
    np.testing.assert_allclose(stated, u, rtol=1e-5, atol=1e-9)
    assert np.delete(u, 6).min() > 1e-3  # all have a u but the rotation about y (none)


def test_kept_datum_free_figures_are_those_of_their_own_map_pitch_region_and_tool_offset(
        monkeypatch) -> None:
    """With the figures kept in the process (app/errormap/memo; on here even where mutation
    testing switches it off), each call gets the figure of its own map, pitch, region and tool
    offset, by hand as above: the shear EC0Y over REGION and over another region; its rigid
    part's centre c + t; EXX[P2] = c, whose datum-free RMS (the sd of f, 1.5 |c| √(4/45)) less
    the Gauss rule's h⁴ term depends on the pitch (100 mm or the default 150 mm)."""
    monkeypatch.delenv("VOLMAP_NO_MEMO", raising=False)
    s, c = 20e-6, 4e-3
    sq = map_of({"EC0Y": s}, {"EC0Y": 1e-12})
    bend = map_of({"EXX[P2]": c}, {"EXX[P2]": 1e-8})
    other = {"X": (300.0, 900.0), "Y": (0.0, 1200.0), "Z": (-500.0, 0.0)}
    quartic = (1.5 * c) ** 2 * 24.0 * (2.0 / 1500.0) ** 4 / 4320.0  # × h⁴
    t = (10.0, -20.0, -200.0)
    for _ in range(2):  # the second round is served from what the first kept
        for region in (REGION, other):
            got = datum_free_with_u(sq, PITCH, region)
            assert got["max_um"] == pytest.approx(shear(s, "X", "Y", region)[0] * 1e3,
                                                  rel=1e-9)
        got = datum_free_with_u(sq, PITCH, REGION, t=t)
        assert got["rigid"]["centre_mm"] == pytest.approx(
            [CENTRE[0] + 10.0, CENTRE[1] - 20.0, CENTRE[2] - 200.0], abs=1e-9)
        assert datum_free_with_u(sq, PITCH, REGION)["rigid"]["centre_mm"] == pytest.approx(
            CENTRE, abs=1e-9)
        for pitch, h in ((PITCH, 100.0), (None, 150.0)):
            assert datum_free_with_u(bend, pitch)["rms_um"] == pytest.approx(
                math.sqrt((1.5 * c) ** 2 * 4.0 / 45.0 - quartic * h**4) * 1e3, rel=1e-9)


def test_the_reference_moves_a_roll_through_the_tool_offset_by_hand() -> None:
    """The roll EAX[P1] = a of X (lever arm r_X = (0, y, z) + t) with the reference moved to r:
    EAX'(x) = 2 a (x − r_x) / 1500 (zero at r_x) and the constant 2 a r_x / 1500 a rigid
    rotation about x of p + t, so the reference-based field is e = EAX'(x) (0, −(z + t_z),
    y + t_y), |e| = |EAX'(x)| · hypot(y + t_y, z + t_z), largest on the region's bounds: with
    X 300..1500 (centre 900) |x − r_x| ≤ 600 at the centre and 1200 at every corner. A rotation
    taken about p instead of p + t would leave a translation of ~16 % of that."""
    a = 10e-6
    m = map_of({"EAX[P1]": a}, {"EAX[P1]": 1e-12})
    region = {"X": (300.0, 1500.0), "Y": (200.0, 1000.0), "Z": (-900.0, -100.0)}
    t = (0.0, 50.0, -150.0)
    arm = max(math.hypot(y + t[1], z + t[2]) for y in (200.0, 1000.0) for z in (-900.0, -100.0))
    got = reference_spread(m, PITCH, region, t)
    assert got["at_centre_um"] == pytest.approx(2 * a * 600.0 / 1500.0 * arm * 1e3, rel=1e-9)
    assert got["min_um"] == pytest.approx(got["at_centre_um"], rel=1e-12)
    assert got["max_um"] == pytest.approx(2 * a * 1200.0 / 1500.0 * arm * 1e3, rel=1e-9)
    assert got["references"] == 9


def test_the_quadrature_is_the_tensor_product_of_the_gauss_rules() -> None:
    """The datum-free figures' quadrature over the box of the node axes: every combination of
    the axes' 2-point Gauss-Legendre points (numpy's leggauss(2) on each interval:
    helpers_hand_maps.composite_gauss, X slowest),
    weights the product of the intervals' half-widths, normalized to Σ w = 1; it averages
    x y² z³ exactly (degree ≤ 3 per axis: the product of the three 1-D means); an axis of one
    node is that position."""
    from app.errormap.datum import _quadrature

    axes = [np.array([0.0, 1.0, 3.0]), np.array([-2.0, 2.0]), np.array([1.0, 1.5, 4.0])]
    points, w = _quadrature(axes)
    one = [composite_gauss(q) for q in axes]
    want = [(px, py, pz) for px in one[0][0] for py in one[1][0] for pz in one[2][0]]
    want_w = [wx * wy * wz for wx in one[0][1] for wy in one[1][1] for wz in one[2][1]]
    np.testing.assert_allclose(points, want, rtol=0, atol=1e-14)
    np.testing.assert_allclose(w, np.array(want_w) / (3.0 * 4.0 * 3.0), rtol=1e-13, atol=0)
    mean = (3.0**2 / 2 / 3.0) * ((2.0**3 + 2.0**3) / 3 / 4.0) * ((4.0**4 - 1.0) / 4 / 3.0)
    assert w @ (points[:, 0] * points[:, 1] ** 2 * points[:, 2] ** 3) == pytest.approx(
        mean, rel=1e-13)
    points, w = _quadrature([axes[0], np.array([7.0]), axes[2]])
    assert points.shape == (4 * 4, 3) and np.all(points[:, 1] == 7.0)
    assert w.sum() == pytest.approx(1.0, rel=1e-15)


@pytest.mark.parametrize("basis, degree, spans", [("legendre", 2, 4), ("legendre", 8, 4),
                                                  ("bspline", 3, 5)])
def test_rereferencing_is_the_same_field_up_to_a_rigid_motion_off_its_grid(
        basis: str, degree: int, spans: int) -> None:
    """Every parameter of a map set at random (µm-sized errors, µrad-sized angles), the
    reference moved to r, at a tool offset t: θ' and ρ of ``_rereference`` (the one right-hand
    side of reference_spread) give at 300 random positions of the travel (none on its grid)
    the map's error, A_ref'(p) θ' + G(p + t) ρ = A(p) θ, to 1e-9 of the field (the
    function's own bound), in the kinematics with the reference r (where model.basis makes
    every component zero), frame terms dropped. Degree 8 has 9
    functions per axis and 5 B-spline spans 8: a grid of fewer nodes per axis would leave the
    fit exact on its nodes but not between them."""
    from app.adjustment.model import rigid_motion_basis
    from app.errormap.datum import _rereference
    from app.errormap.identify import ErrorMap
    from app.errormap.model import Kinematics, evaluate, parameters

    travel = {"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
    kin = Kinematics(("X", "Y", "Z"), (), travel, (0.0, 0.0, 0.0), basis, spans)
    params = parameters(degree, kin=kin)
    rng = np.random.default_rng(degree * 10 + spans)
    angular = np.array([p.name[1] in "ABC" or p.name.startswith("R") for p in params])
    coef = rng.normal(size=len(params)) * np.where(angular, 1e-6, 1e-3)
    m = ErrorMap(kin, degree, params, coef, np.eye(len(params)) * 1e-14, {},
                 np.zeros((0, 3)), 10.0, 20)
    r, t = (437.0, 911.0, -263.0), np.array([15.0, -25.0, -120.0])
    new_kin, use, theta, rho = _rereference(m, r, t, operator=False)
    assert new_kin.reference == r and new_kin.basis == basis and new_kin.spans == spans
    kept = [params[j] for j in use]
    assert [q.name for q in kept if q.name.startswith(("TX", "TY", "TZ", "RX", "RY", "RZ"))
            ] == []
    p = rng.uniform([0.0, 0.0, -1000.0], [1500.0, 1200.0, 0.0], size=(300, 3))
    tt = np.broadcast_to(t, p.shape)
    e = m.error(p, t)
    G = rigid_motion_basis(p + t, np.zeros(3), 1000.0)
    back = evaluate(new_kin, kept, theta, p, tt) + G @ rho
    assert np.abs(back - e).max() < 1e-9 * np.abs(e).max()
    assert np.abs(G @ rho).max() > 1e-3 * np.abs(e).max()  # the reference did move the field


def _rigid_field(tau: np.ndarray, omega: np.ndarray, q: np.ndarray, t: np.ndarray):
    """The rigid motion τ + ω × (p + t − q) of the reflector at p + t, as a field of the
    commanded p (n, 3) mm -> (n, 3) mm."""
    return lambda p: tau + np.cross(omega, np.asarray(p, float) + t - q)


def test_rigid_free_figures_of_any_field_by_hand() -> None:
    """``rigid_free_figures`` of the shear e = (−s y, 0, 0) plus a rigid motion τ₀ + ω₀ ×
    (p + t − q) of the reflector, at a tool offset t: the rigid motion goes (the figures are
    the shear's, module docstring: max at a corner, RMS |s| √(V_x V_y/(V_x + V_y))), and what
    is removed is, about the centroid c = centre + t of the reflector positions, the
    translation −s ȳ x̂ + τ₀ + ω₀ × (c − q) and the rotation (0, 0, s V_y/(V_x + V_y)) + ω₀,
    per ROTATION_SCALE_MM (1000 mm). Without the rigid motion, the same figures."""
    from app.errormap.datum import rigid_free_figures
    from app.errormap.volumetric import region_axes_of

    s, t = 20e-6, np.array([10.0, -20.0, -200.0])
    tau, omega, q = np.array([3e-3, -2e-3, 1e-3]), np.array([4e-6, -6e-6, 5e-6]), np.array(
        [300.0, 2000.0, -70.0])
    rigid = _rigid_field(tau, omega, q, t)

    def field(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, float)
        return np.stack([-s * p[:, 1], 0 * p[:, 1], 0 * p[:, 1]], axis=1) + rigid(p)

    axes = region_axes_of(TRAVEL, PITCH, REGION)
    mx, rms, w = shear(s, "X", "Y")
    c = np.array(CENTRE) + t
    for f, tr, rot in ((field, np.array([-s * CENTRE[1], 0, 0]) + rigid(c[None, :] - t)[0],
                        np.array([0, 0, s * w]) + omega),
                       (lambda p: field(p) - rigid(p), [-s * CENTRE[1], 0, 0], [0, 0, s * w])):
        got = rigid_free_figures(f, axes, t)
        assert got["max"] == pytest.approx(mx, rel=1e-9)
        assert got["rms"] == pytest.approx(rms, rel=1e-9)
        assert [abs(got["at"][k] - CENTRE[k]) for k in range(2)] == pytest.approx(
            [L["X"] / 2, L["Y"] / 2], abs=1e-9)
        np.testing.assert_allclose(got["centre"], c, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got["rigid"][:3], tr, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["rigid"][3:] / 1000.0, rot, rtol=0, atol=1e-15)


@pytest.mark.parametrize("label, i, j", [("EC0Y", "X", "Y"), ("EAZ[P1]", "Y", "Z")])
def test_residual_free_figures_of_a_map_less_a_field_by_hand(label: str, i: str, j: str
                                                             ) -> None:
    """``residual_free_with_u`` at t = (0, 0, −150) of a map of one parameter θ ± σ whose
    field is the shear e_i = −s p_j (EC0Y = s: x by y; the roll EAZ[P1] = r seen only
    through t: y by z with s = 2 r t_z / 1000, module docstring) less ``other`` = β × that
    shear plus a rigid motion: the residual field is (1 − β) × the shear, so the max and RMS
    are (1 − β) × the shear's, and their u, the gradient of |r'| in θ at the fixed
    ``other``, are σ/|θ| × the shear's whatever β; with the fit's χ² test rejected (χ² 100
    for 20 dof) the lack of fit, max 3 µm / √3 and RMS 1 µm / √3, in quadrature. A map and
    ``other`` of no error: figures and u 0 (no division by a zero max or RMS)."""
    from app.errormap.datum import residual_free_with_u
    from app.errormap.volumetric import region_axes

    theta, sigma, beta, t = 20e-6, 0.5e-6, 0.25, np.array([0.0, 0.0, -150.0])
    s = theta if label == "EC0Y" else 2.0 * theta * t[2] / 1000.0
    m = map_of({label: theta}, {label: sigma**2})
    rigid = _rigid_field(np.array([3e-3, -2e-3, 1e-3]), np.array([4e-6, -6e-6, 5e-6]),
                         np.array([300.0, 2000.0, -70.0]), t)
    ii, jj = "XYZ".index(i), "XYZ".index(j)

    def other(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, float)
        e = np.zeros_like(p)
        e[:, ii] = -beta * s * p[:, jj]
        return e + rigid(p)

    axes = region_axes(m, PITCH, REGION)
    mx, rms, _ = shear(s, i, j)
    got = residual_free_with_u(m, axes, t, other)
    assert got["max"] == pytest.approx((1 - beta) * mx, rel=1e-9)
    assert got["rms"] == pytest.approx((1 - beta) * rms, rel=1e-9)
    assert got["u_max"] == pytest.approx(mx * sigma / theta, rel=1e-9)
    assert got["u_rms"] == pytest.approx(rms * sigma / theta, rel=1e-9)
    assert [abs(got["at"][k] - CENTRE[k]) for k in (ii, jj)] == pytest.approx(
        [L[i] / 2, L[j] / 2], abs=1e-9)
    rejected = dataclasses.replace(m, chi2=100.0, residual_max_mm=3e-3, residual_rms_mm=1e-3)
    assert not rejected.residuals_explained
    got = residual_free_with_u(rejected, axes, t, other)
    assert got["u_max"] == pytest.approx(math.hypot(mx * sigma / theta, 3e-3 / math.sqrt(3)),
                                         rel=1e-9)
    assert got["u_rms"] == pytest.approx(math.hypot(rms * sigma / theta, 1e-3 / math.sqrt(3)),
                                         rel=1e-9)
    nothing = residual_free_with_u(map_of({}, {label: sigma**2}), axes, t, np.zeros_like)
    assert [nothing[k] for k in ("max", "u_max", "rms", "u_rms")] == [0.0, 0.0, 0.0, 0.0]


def test_a_yaw_without_its_squareness_is_refused_beyond_1e_9_of_the_field() -> None:
    """EXX[P1] = 0.05 mm (max |field| 2a = 0.1 mm over the travel) and the yaw ECX[P1] = k of
    a map whose EC0Y was fixed (not among its parameters): moving the reference to r_x = 750
    needs EC0Y' = 2 k r_x / 1500 = k (the first rereference test), so the shear −k y e_x is
    left for a rigid motion, which takes only its antisymmetric half: between 100 k and
    1000 k mm is left (¼ of k × the 1200 × 1500 mm travel; measured 466 k). ``_rereference``
    refuses above 1e-9 of the field, 1e-10 mm: k = 1e-12 (1e-10..1e-9 mm left; measured
    4.7e-10, below 1e-9 of a 1 mm field, the floor of the bound) is refused with the
    reference and what is left in the message, and datum_summary states the reason instead
    of the spread; k = 3e-14 (≤ 3e-11 mm) is re-expressed."""
    from app.errormap.datum import rereference

    def without_ec0y(k: float):
        m = map_of({"EXX[P1]": 0.05, "ECX[P1]": k}, {"EXX[P1]": 1e-8, "ECX[P1]": 1e-14})
        keep = [j for j, p in enumerate(m.params) if p.label != "EC0Y"]
        return dataclasses.replace(m, params=[m.params[j] for j in keep], coef=m.coef[keep],
                                   cov=m.cov[np.ix_(keep, keep)])

    ref = (750.0, 600.0, -500.0)
    with pytest.raises(ValueError, match=r"^the reference \(750\.0, 600\.0, -500\.0\) changes "
                       r"the model's span \((\d\.\d+e-(09|10)) mm left\)$") as err:
        rereference(without_ec0y(1e-12), ref)
    left = float(err.value.args[0].split("(")[-1].split()[0])
    assert 1e-10 <= left <= 1e-9
    moved = datum_summary(without_ec0y(1e-12), PITCH, None)[
        "reference_based_max_mm_with_reference_in_region"]
    assert moved["max"] is None and "changes the model's span" in moved["references"]
    r = rereference(without_ec0y(3e-14), ref)
    assert r.kinematics.reference == ref


@pytest.mark.parametrize("sigma", [3e-6, 1e-7])
def test_a_rigid_part_of_no_variance_has_u_0_not_nan(sigma: float) -> None:
    """EC0Y = s and the yaw ECX[P1] = k both rotate the field about z over REGION, by
    (s + g k) V_y/(V_x + V_y) with g = 2 x̄ / 1500 = 1 (module docstring; x̄ = 750 mm), and
    translate it in x by −ȳ (s + g k); with the covariance σ² [[1, −1], [−1, 1]] that
    combination has no variance, so the rigid part's u is 0 (to rounding), never NaN: the
    variances R C Rᵀ can round below 0 (at these σ they do, on this machine's BLAS) and are
    clipped before the square root. The datum-free max still has a u (the yaw's x y term is
    no rigid motion)."""
    m = map_of({"EC0Y": 20e-6, "ECX[P1]": 10e-6}, {"EC0Y": sigma**2, "ECX[P1]": sigma**2},
               {("EC0Y", "ECX[P1]"): -(sigma**2)})
    f = datum_free_with_u(m, PITCH, REGION)
    u = [*f["rigid"]["u_translation_um"], *f["rigid"]["u_rotation_urad"]]
    assert all(math.isfinite(v) and 0.0 <= v < 1e-12 for v in u), u
    assert f["u_max_um"] > 0.01
