"""What an adjustment reports (app/adjustment/solve.py: ``AdjustmentResult.summary``,
``checks``, ``network_frame``, ``point_uncertainty``), held against figures written out here
from the adjusted state: counts of the small networks of tests/helpers_small_networks.py by
hand, residuals recomputed from the geometry, the best-fit transform by Kabsch's SVD, the
tracker-to-tracker distance and its 1σ propagated from the station covariance. Fast (a few
CPU-seconds, no subprocess), for mutation testing (docs/testing.md)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from helpers_small_networks import STATIONS, build, seen_by_all
from scipy.spatial.transform import Rotation

from app.adjustment.model import State
from app.adjustment.network import DISTANCE, HZ, VT, Network
from app.adjustment.solve import SolveOptions, adjust

TURNS = Rotation.from_rotvec([[0.3, -0.2, 1.1], [-0.4, 0.25, -2.0]]).as_matrix()
"""Tracker-to-network rotations of the two-tracker network (both with angles)."""
CHECK_KEYS = {"residuals_by_type", "point_uncertainty", "transform", "nominal_to_computed",
              "station_distances"}


def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R, t, residuals target − (R source + t)) of the least-squares rigid fit (SVD)."""
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - cs).T @ (target - ct))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = ct - rotation @ cs
    return rotation, t, target - (source @ rotation.T + t)


def distance_residuals(net: Network, state: State) -> np.ndarray:
    """Computed − observed of the distances, from the geometry (eq. 1)."""
    d = net.obs_kind == DISTANCE
    length = np.linalg.norm(state.points[net.obs_point[d]] - state.stations[net.obs_station[d]],
                            axis=1)
    return length - state.dead_path[net.obs_segment[d]] - net.observed[d]


def absolute(net: Network, truth: np.ndarray) -> Network:
    """The distance-only network of helpers_small_networks.build with absolute readings."""
    diff = truth[net.obs_point] - STATIONS[net.obs_station]
    return Network(net.point_ids, net.nominal, net.station_ids, net.segment_ids,
                   net.segment_station, net.obs_point, net.obs_segment,
                   np.linalg.norm(diff, axis=1) + 1e-4 * np.sin(np.arange(len(diff))), False)


@pytest.mark.parametrize("solver", ["sparse", "svd"])
def test_summary_counts_and_figures_by_hand(solver: str) -> None:
    """6 stations, 16 points seen by 78 distances and S1's 16 hz + 16 vt; S2 re-homed (7
    segments); 3·16 + 3·6 + 3 (S1's orientation) + 7 dead paths = 76 unknowns, rank 70."""
    net, _ = build(True)
    result = adjust(net, SolveOptions(solver=solver, svd_threshold=1e-6))
    s = result.summary()
    json.dumps(s)  # summary.json: plain numbers, text, lists and dicts
    v = distance_residuals(net, result.state)
    chi2 = float(np.sum((result.residual / result.sigma) ** 2))
    u = np.sqrt([np.trace(c) for c in result.cov_points])
    expected = {
        "points": 16, "stations": 6, "segments": 7, "observations": 110,
        "rejected_observations": 0, "distance": "relative", "unknowns": 76, "datum_defect": 6,
        "datum": "inner constraints on the point deviations, adjusted − nominal (no net "
                 "translation or rotation against nominal)",
        "redundancy": 40, "rank": 70,
        "dropped_singular_values": 6 if solver == "svd" else None,
        "condition_number": result.condition_number,
        "condition_number_of": "whitened Jacobian (non-datum singular values)" if solver == "svd"
        else "station system after eliminating the points",
        "sigma0": pytest.approx(np.sqrt(chi2 / 40), rel=1e-9),
        "chi2_test": result.test.as_dict(),
        "covariance_scale": 1.0,
        "rms_residual_mm": pytest.approx(np.sqrt(np.mean(v**2)), rel=1e-9),
        "max_abs_residual_mm": pytest.approx(np.abs(v).max(), rel=1e-9),
        "flagged_observations": 0, "flag_test": "baarda |w| > 3.29",
        "max_point_uncertainty_mm": pytest.approx(u.max(), rel=1e-12),
        "iterations": result.iterations, "converged": True, "solver": solver,
        "message": f"converged in {result.iterations} iterations (largest last correction < "
                   "1e-09 mm)",
        "warnings": result.warnings, "rejected": [],
    }
    assert 0.3 < s["sigma0"] < 1  # pessimistic σ: the covariance is kept a priori (scale 1)
    assert 5 < s["condition_number"] < 1e6 and result.iterations >= 2
    assert {k: s[k] for k in expected} == expected
    assert set(s) == set(expected) | CHECK_KEYS
    assert json.dumps({k: s[k] for k in CHECK_KEYS}, sort_keys=True) == json.dumps(
        result.checks(), sort_keys=True)
    s["warnings"].append("changed")  # a copy: the result keeps its own list
    assert "changed" not in result.warnings


def test_summary_of_an_absolute_network() -> None:
    net, truth = build(False)
    s = adjust(absolute(net, truth)).summary()
    assert (s["distance"], s["segments"], s["unknowns"]) == ("absolute", 7, 3 * 16 + 3 * 6)
    assert s["redundancy"] == 78 - (3 * 16 + 3 * 6 - 6)


def test_summary_of_a_blunder_under_a_rejected_sigma_and_of_its_rejection() -> None:
    """A 0.05 mm blunder with a σ ten times too optimistic: the covariance is scaled by σ0²,
    observations flagged by Pope's |w| / σ0 > 3.29 (counted here); --reject removes it."""
    net, _ = build(False)
    j = int(np.flatnonzero((net.obs_point == 0) & (net.obs_station == 2))[0])
    observed = net.observed.copy()
    observed[j] += 0.05
    blunder = replace(net, observed=observed)
    bad = adjust(blunder, SolveOptions(sigma_offset=1e-5, sigma_ppm=0.0))
    s = bad.summary()
    s0 = bad.test.sigma0
    flagged = int(np.sum(np.abs(bad.normalized_residual) / s0 > 3.29))
    assert s0 > 5 and flagged >= 1
    assert s["covariance_scale"] == pytest.approx(s0**2, rel=1e-12)
    assert s["flagged_observations"] == flagged
    assert s["flag_test"] == ("pope |w| / sigma0 > 3.29 (the global test rejected the a-priori "
                              "sigma)")
    u = np.sqrt([np.trace(c) for c in bad.cov_points])
    assert s["max_point_uncertainty_mm"] == pytest.approx(u.max(), rel=1e-12)
    cleaned = adjust(blunder, SolveOptions(reject=True))
    s = cleaned.summary()
    assert s["rejected_observations"] == 1 and s["observations"] == 77
    assert s["rejected"] == cleaned.rejected and s["rejected"][0]["point"] == "P0"
    assert s["redundancy"] == 77 - (3 * 16 + 3 * 6 + 7 - 6)


def test_checks_of_two_turned_trackers_with_angles() -> None:
    """Two trackers with distances and angles, their frames turned by TURNS: the frame is S1's
    tracker frame, the transform the rigid fit of R₁ᵀ (p − S₁) to nominal, the one
    tracker-to-tracker distance |S₁ − S₂| with σ² = uᵀ (C₁₁ + C₂₂ − C₁₂ − C₂₁) u."""
    net, _, _ = seen_by_all(STATIONS[:2], n=8, turns=TURNS)
    result = adjust(net)
    st = result.state
    c = result.checks()
    assert set(c) == CHECK_KEYS
    # residuals by type, from the geometry
    r = c["residuals_by_type"]
    assert r["counts"] == {"distance": 16, "hz": 16, "vt": 16, "total": 48}
    rng = np.linalg.norm(st.points[net.obs_point] - st.stations[net.obs_station], axis=1)
    d = net.obs_kind == DISTANCE
    v = distance_residuals(net, st)
    assert r["distance"]["rms_mm"] == pytest.approx(np.sqrt(np.mean(v**2)), rel=1e-9)
    assert r["distance"]["rms_ppm"] == pytest.approx(np.sqrt(np.mean((v / rng[d] * 1e6) ** 2)),
                                                     rel=1e-9)
    for kind, name in ((HZ, "hz"), (VT, "vt")):
        t = result.residual[net.obs_kind == kind] * rng[net.obs_kind == kind]
        assert r[name]["rms_transverse_mm"] == pytest.approx(np.sqrt(np.mean(t**2)), rel=1e-9)
    # the point uncertainty (ux, uy, uz, u) and its summary without the histogram
    var = np.array([np.diag(cov) for cov in result.cov_points])
    np.testing.assert_allclose(result.point_uncertainty,
                               np.sqrt(np.column_stack([var, var.sum(axis=1)])), rtol=1e-12)
    u = np.sqrt(var.sum(axis=1))
    assert c["point_uncertainty"] == {
        "n": 8, "average_mm": pytest.approx(u.mean()), "stdev_mm": pytest.approx(u.std(ddof=1)),
        "min_mm": pytest.approx(u.min()), "max_mm": pytest.approx(u.max()),
        "median_mm": pytest.approx(np.median(u)), "p95_mm": pytest.approx(np.percentile(u, 95)),
        "rms_mm": pytest.approx(np.sqrt(np.mean(u**2)))}
    # the transform from S1's tracker frame to nominal
    local = (st.points - st.stations[0]) @ st.orientation[0]
    rotation, t, res = kabsch(local, net.nominal)
    tr = c["transform"]
    assert tr["frame"] == "tracker frame of S1"
    np.testing.assert_allclose(np.array(tr["matrix"])[:3, :3], rotation, atol=1e-9)
    np.testing.assert_allclose(np.array(tr["matrix"])[:3, 3], t, atol=1e-6)
    assert np.array(tr["matrix"])[3].tolist() == [0, 0, 0, 1]
    np.testing.assert_allclose(tr["translation_mm"], t, atol=1e-6)
    np.testing.assert_allclose(rotation, TURNS[0], atol=1e-3)  # the true frame, to the datum
    np.testing.assert_allclose(Rotation.from_euler("ZXZ", tr["euler_zxz_rad"]).as_matrix().T,
                               rotation, atol=1e-9)
    rms = np.sqrt(np.mean(np.sum(res**2, axis=1)))
    assert tr["rms_mm"] == pytest.approx(rms, rel=1e-6) and 0.02 < rms < 0.2
    assert tr["convention"] == ("p_nominal = R p_frame + t (column vectors); Euler angles "
                                "Goldstein z-x-z (seed 001)")
    n2c = c["nominal_to_computed"]
    assert (n2c["n"], n2c["rms_mm"]) == (8, pytest.approx(rms, rel=1e-6))
    assert n2c["max_mm"] == pytest.approx(np.linalg.norm(res, axis=1).max(), rel=1e-6)
    # the tracker-to-tracker distance, datum-free
    gap = st.stations[0] - st.stations[1]
    e = gap / np.linalg.norm(gap)
    C = result.cov_stations
    sigma = np.sqrt(e @ (C[:3, :3] + C[3:6, 3:6] - C[:3, 3:6] - C[3:6, :3]) @ e)
    (pair,) = c["station_distances"]
    assert (pair["a"], pair["b"]) == ("S1", "S2")
    assert pair["distance_mm"] == pytest.approx(np.linalg.norm(gap), rel=1e-12)
    assert pair["sigma_mm"] == pytest.approx(sigma, rel=1e-9) and 1e-3 < sigma < 0.1
    true_gap = np.linalg.norm(STATIONS[0] - STATIONS[1])
    assert abs(pair["distance_mm"] - true_gap) < 5 * sigma


def test_the_frame_of_distance_only_stations() -> None:
    """No angles: origin S1, x towards S2, the xy plane through S3 (S3 at local z = 0, y > 0),
    a right-handed orthonormal frame; the transform is the rigid fit in that frame."""
    net, _ = build(False)
    result = adjust(net)
    rotation, origin, name = result.network_frame()
    st = result.state.stations
    assert name == "origin S1, x towards S2, xy plane through S3"
    np.testing.assert_array_equal(origin, st[0])
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
    local = (st - origin) @ rotation
    np.testing.assert_allclose(local[1], [np.linalg.norm(st[1] - st[0]), 0, 0], atol=1e-9)
    assert abs(local[2, 2]) < 1e-9 and local[2, 1] > 100
    tr = result.checks()["transform"]
    assert tr["frame"] == name
    fit, t, _ = kabsch((result.state.points - origin) @ rotation, net.nominal)
    np.testing.assert_allclose(np.array(tr["matrix"])[:3, :3], fit, atol=1e-9)
    np.testing.assert_allclose(tr["translation_mm"], t, atol=1e-6)
    assert len(result.checks()["station_distances"]) == 15  # 6 stations, every pair once


def test_a_frame_from_the_stations_needs_three() -> None:
    net, _ = build(False)
    result = adjust(net)
    for m in (2, 3):
        few = replace(result, network=replace(net, station_ids=net.station_ids[:m],
                                              station_angles=np.zeros(m, dtype=bool)),
                      state=replace(result.state, stations=result.state.stations[:m],
                                    orientation=None))
        if m == 2:
            with pytest.raises(ValueError, match=r"^a frame from the stations needs 3 of them$"):
                few.network_frame()
        else:
            assert few.network_frame()[2] == "origin S1, x towards S2, xy plane through S3"


def test_checks_name_a_transform_the_fit_cannot_make() -> None:
    """Adjusted points on one line (a state made by hand): the fit's refusal replaces the
    transform, and there is no nominal-to-computed comparison."""
    net, _ = build(False)
    result = adjust(net)
    line = np.outer(np.arange(net.n_points), [1.0, 2.0, 3.0])
    c = replace(result, state=replace(result.state, points=line)).checks()
    assert set(c["transform"]) == {"error"} and "collinear" in c["transform"]["error"]
    assert "nominal_to_computed" not in c
    assert len(c["station_distances"]) == 15
