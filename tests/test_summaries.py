"""Report summaries of seed 001 (Tables 2 and 3, tracker-to-tracker distances)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.adjustment.network import DISTANCE, HZ, VT
from app.adjustment.summaries import residual_summary, station_distances, uncertainty_stats

ARCSEC = np.pi / 180 / 3600  # rad


def exactly(text: str) -> str:
    """A ``pytest.raises`` pattern that matches the whole message and nothing more."""
    return "^" + re.escape(text) + "$"


def test_residual_summary_hand_computed() -> None:
    kind = np.array([DISTANCE, DISTANCE, HZ, HZ, VT, DISTANCE])
    res = np.array([0.003, -0.004, 2 * ARCSEC, -4 * ARCSEC, 3 * ARCSEC, 0.0])
    ranges = np.array([1000.0, 2000.0, 5000.0, 5000.0, 1000.0, 500.0])
    s = residual_summary(kind, res, ranges)
    assert s["counts"] == {"distance": 3, "hz": 2, "vt": 1, "total": 6}
    d = s["distance"]
    assert d["n"] == 3
    assert d["rms_mm"] == pytest.approx(np.sqrt((9e-6 + 16e-6) / 3))
    assert d["max_mm"] == pytest.approx(0.004)
    assert d["avg_mm"] == pytest.approx(0.007 / 3)
    # ppm: 3 ppm, 2 ppm, 0 ppm
    assert d["rms_ppm"] == pytest.approx(np.sqrt(13 / 3))
    assert d["max_ppm"] == pytest.approx(3.0)
    assert d["avg_ppm"] == pytest.approx(5 / 3)
    # the signed means: (0.003 − 0.004 + 0) / 3 mm; (3 − 2 + 0) / 3 ppm
    assert d["mean_mm"] == pytest.approx(-0.001 / 3)
    assert d["mean_ppm"] == pytest.approx(1 / 3)
    a = s["angles"]
    assert a["n"] == 3
    assert a["rms_arcsec"] == pytest.approx(np.sqrt(29 / 3))
    assert a["max_arcsec"] == pytest.approx(4.0)
    assert a["avg_arcsec"] == pytest.approx(3.0)
    assert a["rms_deg"] == pytest.approx(np.sqrt(29 / 3) / 3600)
    assert a["max_deg"] == pytest.approx(4 / 3600)
    # transverse = residual × range: 2″ and 4″ at 5000 mm, 3″ at 1000 mm → 10000, 20000,
    # 3000 arcsec·mm
    assert a["rms_transverse_mm"] == pytest.approx(ARCSEC * np.sqrt((1e8 + 4e8 + 9e6) / 3))
    assert a["max_transverse_mm"] == pytest.approx(ARCSEC * 20000)
    assert a["avg_transverse_mm"] == pytest.approx(ARCSEC * 33000 / 3)
    h = s["hz"]
    assert h["rms_arcsec"] == pytest.approx(np.sqrt(10))
    assert h["avg_arcsec"] == pytest.approx(3.0)
    assert h["max_transverse_mm"] == pytest.approx(4 * ARCSEC * 5000)
    assert h["rms_transverse_mm"] == pytest.approx(np.sqrt(10) * ARCSEC * 5000)
    assert h["avg_transverse_mm"] == pytest.approx(3 * ARCSEC * 5000)
    assert set(a) == set(h) == {"n", "rms_deg", "max_deg", "avg_deg", "rms_arcsec",
                                "max_arcsec", "avg_arcsec", "rms_transverse_mm",
                                "max_transverse_mm", "avg_transverse_mm"}
    v = s["vt"]
    assert v["n"] == 1 and v["rms_arcsec"] == pytest.approx(3.0)
    assert v["avg_deg"] == pytest.approx(3 / 3600)


def test_residual_summary_missing_kinds_are_none() -> None:
    s = residual_summary([DISTANCE, DISTANCE], [0.001, 0.002], [100.0, 100.0])
    assert s["angles"] is None and s["hz"] is None and s["vt"] is None
    assert s["counts"] == {"distance": 2, "hz": 0, "vt": 0, "total": 2}
    s = residual_summary(np.array([HZ]), [ARCSEC], [10.0])
    assert s["distance"] is None and s["vt"] is None
    assert s["angles"]["rms_arcsec"] == pytest.approx(1.0)
    empty = residual_summary(np.array([], dtype=int), [], [])
    assert empty["counts"]["total"] == 0 and empty["distance"] is None


def test_residual_summary_refusals() -> None:
    bad = {
        "kind (2), residual (1) and ranges (2) differ in length": ([0, 1], [0.1], [1.0, 1.0]),
        "kind (1), residual (1) and ranges (2) differ in length": ([0], [0.1], [1.0, 1.0]),
        "kind must be integer (network.DISTANCE, HZ, VT)": ([0.0, 1.0], [0.1, 0.1], [1, 1]),
        "unknown observation kind 7 at index 1": ([0, 7, 9], [0.1] * 3, [1.0] * 3),
        "unknown observation kind -1 at index 0": ([-1], [0.1], [1.0]),
        "residual contains non-finite values": ([0, 1], [0.1, np.inf], [1.0, 1.0]),
    }
    for text, args in bad.items():
        with pytest.raises(ValueError, match=exactly(text)):
            residual_summary(*args)
    for rng in (0.0, -2.0, np.inf, np.nan):
        with pytest.raises(ValueError, match=exactly("ranges must be finite and positive (mm)")):
            residual_summary([0, 1], [0.1, 0.1], [1.0, rng])


def test_residual_summary_takes_any_positive_range_and_any_shape() -> None:
    # positive is the only limit on a range: 0.5 mm (and 1 mm) are ranges like any other
    s = residual_summary([DISTANCE, HZ], [1e-4, ARCSEC], [0.5, 1.0])
    assert s["distance"]["max_ppm"] == pytest.approx(200.0)
    assert s["hz"]["max_transverse_mm"] == pytest.approx(ARCSEC)
    # N values in any shape are N observations (a column from a table, a row)
    kind = np.array([DISTANCE, HZ, DISTANCE, VT])
    res = np.array([0.002, 3 * ARCSEC, -0.001, ARCSEC])
    ranges = np.array([1000.0, 2000.0, 4000.0, 3000.0])
    flat = residual_summary(kind, res, ranges)
    assert flat["distance"]["rms_ppm"] == pytest.approx(np.sqrt((4 + 0.0625) / 2))
    for shaped in (residual_summary(kind[:, None], res, ranges),
                   residual_summary(kind, res[:, None], ranges[None, :]),
                   residual_summary(kind.reshape(2, 2), res.reshape(2, 2),
                                    ranges.reshape(2, 2))):
        assert shaped == flat


def random_network(m: int = 4, seed: int = 11) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-3000, 3000, (m, 3))
    a = rng.normal(size=(3 * m, 3 * m))
    common = rng.normal(size=(3 * m, 3))  # a strong shared (datum-like) component
    cov = 1e-5 * (a @ a.T / (3 * m)) + 4e-4 * (common @ common.T)
    return pos, cov


def test_station_distances_hand_computed() -> None:
    pos = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    cov = np.zeros((2, 3, 2, 3))
    cov[0, :, 0, :] = np.diag([1.0, 2.0, 3.0])
    cov[1, :, 1, :] = np.diag([4.0, 5.0, 6.0])
    cov[0, 0, 1, 0] = cov[1, 0, 0, 0] = 0.5
    truth = pos + np.array([[0, 0, 0], [0.3, 0.4, 0.0]])
    rows = station_distances(pos, cov, ["A", "B"], truth=truth)
    assert len(rows) == 1
    r = rows[0]
    assert (r["a"], r["b"]) == ("A", "B")
    assert r["distance_mm"] == pytest.approx(5.0)
    u = np.array([-0.6, -0.8, 0.0])
    var = u @ np.diag([1, 2, 3.0]) @ u + u @ np.diag([4, 5, 6.0]) @ u - 2 * 0.36 * 0.5
    assert r["sigma_mm"] == pytest.approx(np.sqrt(var))
    assert r["true_mm"] == pytest.approx(5.5)
    assert r["difference_mm"] == pytest.approx(-0.5)
    assert r["normalized"] == pytest.approx(-0.5 / np.sqrt(var))
    # the flat (3m, 3m) form gives the same; no truth → None
    r2 = station_distances(pos, cov.reshape(6, 6), ["A", "B"])[0]
    assert r2["sigma_mm"] == pytest.approx(r["sigma_mm"])
    assert r2["difference_mm"] is None and r2["normalized"] is None and r2["true_mm"] is None


def test_station_distances_invariant_to_rigid_motion() -> None:
    pos, cov = random_network(5)
    ids = [f"S{i}" for i in range(5)]
    rot = Rotation.from_euler("ZXZ", [0.7, 1.1, -2.0]).as_matrix()
    big = np.kron(np.eye(5), rot)
    pos2 = pos @ rot.T + [1234.0, -55.0, 700.0]
    cov2 = big @ cov @ big.T
    a = station_distances(pos, cov, ids, truth=pos)
    b = station_distances(pos2, cov2.reshape(5, 3, 5, 3), ids, truth=pos)
    assert len(a) == 10
    for ra, rb in zip(a, b, strict=True):
        assert (ra["a"], ra["b"]) == (rb["a"], rb["b"])
        assert rb["distance_mm"] == pytest.approx(ra["distance_mm"], rel=1e-12)
        assert rb["sigma_mm"] == pytest.approx(ra["sigma_mm"], rel=1e-9)
        assert rb["difference_mm"] == pytest.approx(0.0, abs=1e-9)


def test_station_distance_sigma_matches_monte_carlo() -> None:
    pos, cov = random_network(4)
    rows = station_distances(pos, cov, list("ABCD"))
    rng = np.random.default_rng(2024)
    draws = rng.multivariate_normal(pos.ravel(), cov, size=20_000).reshape(-1, 4, 3)
    for r in rows:
        d = np.linalg.norm(draws[:, r["index_a"]] - draws[:, r["index_b"]], axis=1)
        ratio = d.std(ddof=1) / r["sigma_mm"]
        assert 0.9 < ratio < 1.1, (r["a"], r["b"], ratio)
    # ignoring the cross-covariance would be wrong here (the check is meaningful)
    blocks = np.zeros_like(cov)
    for k in range(4):
        blocks[3 * k:3 * k + 3, 3 * k:3 * k + 3] = cov[3 * k:3 * k + 3, 3 * k:3 * k + 3]
    naive = station_distances(pos, blocks, list("ABCD"))
    assert any(abs(n["sigma_mm"] / r["sigma_mm"] - 1) > 0.1 for n, r in zip(naive, rows,
                                                                            strict=True))


def test_station_distances_refusals() -> None:
    pos, cov = random_network(3)
    ids = "ABC"
    bad = {
        "covariance must have shape (3, 3, 3, 3) or (9, 9), got (6, 6)": (pos, cov[:6, :6], ids),
        "covariance must have shape (3, 3, 3, 3) or (9, 9), got (3, 9, 3)": (
            pos, cov.reshape(3, 9, 3)[:, :, :3], ids),
        "3 ids for 2 stations": (pos[:2], cov[:6, :6], ids),
        "2 ids for 3 stations": (pos, cov, ["A", "B"]),
        "positions must have shape (m, 3), got (3, 2)": (pos[:, :2], cov, ids),
        "positions must have shape (m, 3), got (9,)": (pos.ravel(), cov, ids),
        "positions must have shape (m, 3), got (1, 3, 3)": (pos[None], cov, ids),
        "positions contain non-finite values": (np.where(pos == pos[1, 2], np.nan, pos), cov,
                                                ids),
        "covariance contains non-finite values": (pos, np.where(cov == cov[4, 5], np.inf, cov),
                                                  ids),
        "stations 'A' and 'B' coincide: the distance has no gradient": (
            np.array([pos[0], pos[0], pos[2]]), cov, ids),
    }
    for text, args in bad.items():
        with pytest.raises(ValueError, match=exactly(text)):
            station_distances(*args)
    with pytest.raises(ValueError, match=exactly("truth must have shape (3, 3), got (2, 3)")):
        station_distances(pos, cov, ids, truth=pos[:2])
    with pytest.raises(ValueError, match=exactly("truth contains non-finite values")):
        station_distances(pos, cov, ids, truth=np.where(pos == pos[2, 0], -np.inf, pos))


def test_station_distances_normalized_below_one_mm_and_at_zero_sigma() -> None:
    # two stations 10 mm apart along x, each with cov 1e-4 I mm², uncorrelated:
    # σ² = uᵀC_aa u + uᵀC_bb u = 2e-4 mm² (σ = 0.0141 mm < 1 mm); truth 10.003 mm
    pos = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    truth = np.array([[5.0, 5.0, 5.0], [5.0, 5.0, 15.003]])  # another frame: only d counts
    r = station_distances(pos, 1e-4 * np.eye(6), ["A", "B"], truth=truth)[0]
    assert r["sigma_mm"] == pytest.approx(np.sqrt(2e-4))
    assert r["difference_mm"] == pytest.approx(-0.003)
    assert r["normalized"] == pytest.approx(-0.003 / np.sqrt(2e-4))
    # fully correlated (the same shift of both): σ = 0, no normalized value, no division
    same = np.kron(np.ones((2, 2)), 1e-4 * np.eye(3))
    r0 = station_distances(pos, same, ["A", "B"], truth=truth)[0]
    assert r0["sigma_mm"] == 0.0
    assert r0["difference_mm"] == pytest.approx(-0.003) and r0["normalized"] is None


def test_uncertainty_stats_hand_computed() -> None:
    u = np.array([0.004, 0.001, 0.003, 0.002, 0.010])
    s = uncertainty_stats(u, bins=[0.0, 0.0025, 0.005, 0.0125])
    assert s["n"] == 5
    assert s["average_mm"] == pytest.approx(0.004)
    assert s["stdev_mm"] == pytest.approx(np.std(u, ddof=1))
    assert s["max_mm"] == pytest.approx(0.010)
    assert s["min_mm"] == pytest.approx(0.001)
    assert s["median_mm"] == pytest.approx(0.003)
    assert s["p95_mm"] == pytest.approx(0.004 + 0.8 * 0.006)  # linear between 4th and 5th
    assert s["rms_mm"] == pytest.approx(np.sqrt(np.mean(u**2)))
    np.testing.assert_array_equal(s["histogram"]["counts"], [2, 2, 1])
    np.testing.assert_allclose(s["histogram"]["edges_mm"], [0.0, 0.0025, 0.005, 0.0125])
    np.testing.assert_allclose(s["cumulative"]["values_mm"], np.sort(u))
    np.testing.assert_allclose(s["cumulative"]["percent"], [20, 40, 60, 80, 100])
    auto = uncertainty_stats(u)
    assert auto["histogram"]["counts"].sum() == 5
    assert uncertainty_stats([0.005])["stdev_mm"] == 0.0


def test_uncertainty_stats_edges() -> None:
    # zero is a magnitude like any other (a point fixed by the datum); two values have a stdev
    s = uncertainty_stats([0.0, 0.002], bins=2)
    assert s["min_mm"] == 0.0 and s["stdev_mm"] == pytest.approx(0.002 / np.sqrt(2))
    assert s["histogram"]["counts"].dtype.kind == "i"
    np.testing.assert_array_equal(s["histogram"]["counts"], [1, 1])
    # any shape is a list of magnitudes (a (2, 3) table: the same as its 6 values)
    table = np.array([[0.006, 0.001, 0.004], [0.002, 0.005, 0.003]])
    t, flat = uncertainty_stats(table, bins=3), uncertainty_stats(table.ravel(), bins=3)
    assert t["max_mm"] == 0.006 and t["min_mm"] == 0.001 and t["n"] == 6
    np.testing.assert_array_equal(t["cumulative"]["values_mm"], [0.001, 0.002, 0.003, 0.004,
                                                                 0.005, 0.006])
    np.testing.assert_array_equal(t["histogram"]["counts"], flat["histogram"]["counts"])


def test_uncertainty_stats_refusals() -> None:
    bad = {
        "uncertainty_stats: no values": [],
        "uncertainty magnitudes must be non-negative (mm)": [0.1, -0.1],
        "uncertainty values must be finite": [0.1, np.inf],
    }
    for text, u in bad.items():
        with pytest.raises(ValueError, match=exactly(text)):
            uncertainty_stats(u)
    with pytest.raises(ValueError, match=exactly("uncertainty values must be finite")):
        uncertainty_stats([np.nan])
