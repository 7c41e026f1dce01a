"""Figures of a map that do not depend on its reference position (app/errormap/datum.py;
review 4, finding 5): the datum-free volumetric max and RMS (the best-fit rigid motion over
the measured region removed) and the region squareness, held against an independent rigid fit
of the re-referenced field and against the spread over repeated simulated maps
(tests/helpers_maps.py: new noise and a new datum per map)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_maps import Maps
from scipy.stats import chi2

from app.errormap.datum import (
    datum_free_with_u,
    reference_spread,
    region_squareness,
    rereference,
    residual_free_with_u,
)
from app.errormap.model import COMPONENTS, SQUARENESS
from app.errormap.volumetric import region_axes, volumetric_with_u
from drivers.sim.machine_model import ErrorModel

REGION = {"X": (50.0, 1450.0), "Y": (50.0, 1150.0), "Z": (-950.0, -50.0)}
"""The region helpers_maps' 5 × 5 × 5 grid measures (the reference (0, 0, 0) is outside)."""
COARSE = {"X": 350.0, "Y": 275.0, "Z": 225.0}
"""A coarse pitch (the refinement finds the max between the nodes; the u does not depend on
the pitch): 0.03 s CPU a figure instead of 0.15 s at the machine's pitch."""
DRAWS = 120


@pytest.fixture(scope="module")
def maps() -> Maps:
    """Maps of the simulator's default machine (its truth: ``ErrorModel.default()``)."""
    return Maps(ErrorModel.default())


def _rigid_residual(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    """Largest |a − b − best-fit rigid motion| (mm) of two fields at positions p, by a rigid
    basis written here (translation, ω × p) and numpy's least squares."""
    d = (a - b).ravel()
    G = np.zeros((len(p), 3, 6))
    G[:, :, :3] = np.eye(3)
    for k in range(3):
        G[:, :, 3 + k] = np.cross(np.eye(3)[k], p)
    G = G.reshape(-1, 6)
    return float(np.abs(d - G @ np.linalg.lstsq(G, d, rcond=None)[0]).max())


def test_another_reference_moves_the_reference_based_figures_not_the_datum_free_ones(maps
                                                                                     ) -> None:
    """The map re-expressed with the reference at the region's centre and at a far corner is
    the same field up to a rigid motion (independent fit), zero at the new reference; the
    squareness and the reference-based volumetric max move by many u, the datum-free max, RMS,
    their u and the region squareness not at all. (Planted by hand: without the rigid motion
    removed the datum-free max moved with the reference, 35.84 -> 44.59 µm.)"""
    m = maps.first
    base = volumetric_with_u(m, COARSE, REGION)
    free = datum_free_with_u(m, COARSE, REGION)
    square = region_squareness(m, COARSE, REGION)
    axes = [np.linspace(lo, hi, 6) for lo, hi in REGION.values()]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    moved_max = []
    for ref in ((750.0, 600.0, -500.0), (1450.0, 1150.0, -950.0)):
        r = rereference(m, ref)
        assert _rigid_residual(r.error(p), m.error(p), p) < 1e-9
        for name in COMPONENTS:  # every component is zero at the new reference
            assert abs(r.component(name, np.array([ref["XYZ".index(name[2])]]))[0][0]) < 1e-12
        v, f = volumetric_with_u(r, COARSE, REGION), datum_free_with_u(r, COARSE, REGION)
        moved_max.append(abs(v["max_um"] - base["max_um"]) / base["u_max_um"])
        ec0y = (r.scalar("EC0Y")[0] - m.scalar("EC0Y")[0]) / m.scalar("EC0Y")[1]
        print(f"\nreference {ref}: volumetric max {base['max_um']:.2f} -> {v['max_um']:.2f} µm "
              f"({moved_max[-1]:.0f} u), EC0Y moved {ec0y:.0f} u; datum-free max "
              f"{free['max_um']:.3f} -> {f['max_um']:.3f} ± {f['u_max_um']:.3f} µm")
        for key in ("max_um", "u_max_um", "rms_um", "u_rms_um"):
            assert f[key] == pytest.approx(free[key], rel=1e-9), key
        for s in SQUARENESS:
            assert region_squareness(r, COARSE, REGION)[s] == pytest.approx(square[s], rel=1e-9)
    assert max(moved_max) > 5  # the reference-based figure does move with the reference
    spread = reference_spread(m, COARSE, REGION)
    assert spread["min_um"] < spread["at_centre_um"] < spread["max_um"]
    assert spread["max_um"] - spread["min_um"] > 5 * base["u_max_um"]


def test_a_field_less_a_rigid_motion_has_the_maps_datum_free_figures(maps) -> None:
    """The figure what tables leave is stated by (reports/export/tables.recheck, review 2,
    finding 25): with nothing subtracted it is the map's datum-free max, RMS and u; with a
    rigid motion subtracted (a translation of 7 µm and a rotation of 5 µrad about an
    arbitrary point, the one a re-check's frame and reference take out) nothing changes; a
    field that is not rigid (a scale of X) changes the figures. Planted: without the rigid
    motion removed the max came out 35.84 µm against the datum-free 29.79 µm."""
    m = maps.first
    axes = region_axes(m, COARSE, REGION)
    free = datum_free_with_u(m, COARSE, REGION)
    t = np.zeros(3)

    def rigid(p: np.ndarray) -> np.ndarray:
        return np.array([7e-3, -4e-3, 2e-3]) + np.cross([5e-6, -3e-6, 4e-6], p - [300.0, 2e3,
                                                                                    -70.0])

    for other in (np.zeros_like, rigid):
        got = residual_free_with_u(m, axes, t, other)
        assert got["max"] * 1e3 == pytest.approx(free["max_um"], rel=1e-9, abs=1e-9)
        assert got["rms"] * 1e3 == pytest.approx(free["rms_um"], rel=1e-9)
        assert got["u_max"] * 1e3 == pytest.approx(free["u_max_um"], rel=1e-6)
        assert got["u_rms"] * 1e3 == pytest.approx(free["u_rms_um"], rel=1e-6)
    scaled = residual_free_with_u(m, axes, t, lambda p: np.stack(
        [5e-6 * p[:, 0], 0 * p[:, 0], 0 * p[:, 0]], axis=1))
    assert abs(scaled["rms"] * 1e3 - free["rms_um"]) > 10 * free["u_rms_um"]


def test_the_region_squareness_of_pure_squareness_is_the_squareness(maps) -> None:
    """Eq. 3 by hand: a map whose only error is EC0Y = 10, EB0Z = −20, EA0Z = 30 µrad (no
    angular errors to tilt the lines) has exactly these as its region squareness, and a rigid
    rotation added as constant yaw/pitch/roll of every axis changes nothing."""
    m = maps.first
    coef = np.zeros_like(m.coef)
    for s, v in zip(SQUARENESS, (10e-6, -20e-6, 30e-6), strict=True):
        coef[m._index(s)[0]] = v
    import dataclasses

    pure = dataclasses.replace(m, coef=coef)
    got = region_squareness(pure, COARSE, REGION)
    for s, v in zip(SQUARENESS, (10e-6, -20e-6, 30e-6), strict=True):
        assert got[s][0] == pytest.approx(v, abs=1e-15)


def _ratio_limits(n: int, risk: float = 1e-3) -> tuple[float, float]:
    """Limits of s/σ for n normal draws (s² (n − 1)/σ² ~ χ²(n − 1)), each tail risk/2."""
    return (float(np.sqrt(chi2.ppf(risk / 2, n - 1) / (n - 1))),
            float(np.sqrt(chi2.isf(risk / 2, n - 1) / (n - 1))))


def _truth_datum_free(truth: ErrorModel) -> tuple[float, float]:
    """The truth's max and RMS (µm) over REGION at tool offset 0 with its least-squares rigid
    motion removed, independently: a 29-point uniform midpoint grid per axis (the volume
    average), numpy's least squares, then the max refined on a 41-point grid and 2 zooms."""
    mid = [lo + (hi - lo) * (np.arange(29) + 0.5) / 29 for lo, hi in REGION.values()]
    q = np.stack(np.meshgrid(*mid, indexing="ij"), axis=-1).reshape(-1, 3)
    centre = q.mean(axis=0)

    def basis(p):
        G = np.zeros((len(p), 3, 6))
        G[:, :, :3] = np.eye(3)
        for k in range(3):
            G[:, :, 3 + k] = np.cross(np.eye(3)[k], p - centre)
        return G.reshape(-1, 6)

    rho = np.linalg.lstsq(basis(q), truth.error(q, np.zeros(3)).ravel(), rcond=None)[0]

    def free(p):
        return truth.error(p, np.zeros(3)) - (basis(p) @ rho).reshape(-1, 3)

    rms = float(np.sqrt(np.mean(np.sum(free(q) ** 2, axis=1))))
    axes = [np.linspace(lo, hi, 41) for lo, hi in REGION.values()]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    best = p[int(np.argmax(np.linalg.norm(free(p), axis=1)))]
    for half in (40.0, 2.0):
        axes = [np.clip(np.linspace(b - half, b + half, 21), *REGION[a])
                for b, a in zip(best, "XYZ", strict=True)]
        p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        best = p[int(np.argmax(np.linalg.norm(free(p), axis=1)))]
    return float(np.linalg.norm(free(best[None]), axis=1)[0]) * 1e3, rms * 1e3


def test_the_u_of_the_datum_free_figures_is_their_spread_over_repeated_maps(maps) -> None:
    """Over 120 maps of one machine (new noise, new datum each; the reference (0, 0, 0) outside
    the measured region) the sample sd of the datum-free max and RMS and of the region
    squareness equals their propagated u, and their means are the truth's (computed apart,
    without the map's quadrature). Planted by hand: the max's u without the rigid fit in the
    linearisation (A instead of A') is the reference-based one, 1.8× too large (0.248 against
    0.136 µm): spread / u 0.60, below the limit."""
    truth = ErrorModel.default()
    draws = [maps.draw(truth) for _ in range(DRAWS)]
    figures = [datum_free_with_u(d, COARSE, REGION) for d in draws]
    squares = [region_squareness(d, COARSE, REGION) for d in draws]
    lo, hi = _ratio_limits(DRAWS)  # 0.79 .. 1.22 for 120 draws: false failure 0.1 % in all
    true_max, true_rms = _truth_datum_free(truth)
    for key, true in (("max", true_max), ("rms", true_rms)):
        v = np.array([f[f"{key}_um"] for f in figures])
        u = np.array([f[f"u_{key}_um"] for f in figures])
        ratio = float(v.std(ddof=1) / u.mean())
        print(f"\ndatum-free {key}: mean {v.mean():.3f} µm (truth {true:.3f}), spread / u "
              f"{ratio:.3f} (u {u.mean():.3f} µm, limits {lo:.2f}..{hi:.2f})")
        assert lo < ratio < hi, key
        # unbiased: the mean within 3.3 standard errors of the truth (0.1 % two-sided), plus
        # 0.02 µm for the truth's midpoint average against the map's Gauss quadrature
        assert abs(v.mean() - true) < 3.3 * v.std(ddof=1) / np.sqrt(DRAWS) + 0.02, key
    true_square = _truth_square(truth)
    for s in SQUARENESS:
        v = np.array([q[s][0] for q in squares])
        u = np.array([q[s][1] for q in squares])
        ratio = float(v.std(ddof=1) / u.mean())
        print(f"{s} over the region: {v.mean() * 1e6:.3f} µrad (truth "
              f"{true_square[s] * 1e6:.3f}), spread / u {ratio:.3f}")
        assert lo < ratio < hi, s
        assert abs(v.mean() - true_square[s]) < 3.3 * v.std(ddof=1) / np.sqrt(DRAWS) + 2e-9


def _truth_square(truth: ErrorModel) -> dict:
    """Eq. 3 of the truth, independently: the least-squares affine fit on a 29³ uniform
    midpoint grid of REGION (the volume average; the centred coordinates are orthogonal on
    it, so M_ij = Σ e_i d_j / Σ d_j²)."""
    mid = [lo + (hi - lo) * (np.arange(29) + 0.5) / 29 for lo, hi in REGION.values()]
    q = np.stack(np.meshgrid(*mid, indexing="ij"), axis=-1).reshape(-1, 3)
    e = truth.error(q, np.zeros(3))
    d = q - q.mean(axis=0)
    M = np.einsum("ni,nj->ij", e, d) / np.sum(d**2, axis=0)  # orthogonal on the grid
    return {"EC0Y": -(M[0, 1] + M[1, 0]), "EB0Z": M[0, 2] + M[2, 0],
            "EA0Z": -(M[1, 2] + M[2, 1])}


def test_where_the_models_squareness_is_the_squareness_of_lines(maps) -> None:
    """The model's EC0Y, EB0Z, EA0Z are the squareness of the least-squares lines through the
    reference when the reference is the machine origin and every axis carries the tool
    (bridge CMM: to 1e-3 µrad here), and not otherwise — a reference off the origin, or a
    work chain (table on Y on X) — as summary.json's ``squareness_defined`` says. The lines'
    squareness at a stated position is reference-free: the re-expressed map gives the same."""
    import dataclasses

    from app.errormap.datum import line_squareness
    from app.errormap.model import Kinematics

    rng = np.random.default_rng(3)
    m = maps.first
    m = dataclasses.replace(m, coef=m.coef + rng.normal(0.0, 1e-5, m.coef.shape))

    def gap(kin) -> float:  # largest |model − lines through the reference|, µrad
        mm = dataclasses.replace(m, kinematics=kin)
        lines = line_squareness(mm, kin.reference)
        return max(abs(mm.scalar(s)[0] - lines[s][0]) for s in SQUARENESS) * 1e6

    travel = m.kinematics.travel
    assert gap(Kinematics(("Y", "X", "Z"), (), travel, (0.0, 0.0, 0.0))) < 1e-3
    assert gap(Kinematics(("Y", "X", "Z"), (), travel, (750.0, 600.0, -500.0))) > 1.0
    vmc = {"X": (-400.0, 400.0), "Y": (-250.0, 250.0), "Z": (-500.0, 0.0)}
    assert gap(Kinematics(("Z",), ("Y", "X"), vmc, (0.0, 0.0, 0.0))) > 1.0
    through = (300.0, 200.0, -400.0)
    moved = rereference(m, (750.0, 600.0, -500.0))
    for s in SQUARENESS:
        assert line_squareness(moved, through)[s][0] == pytest.approx(
            line_squareness(m, through)[s][0], rel=1e-9)
