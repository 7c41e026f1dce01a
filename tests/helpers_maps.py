"""Simulated error maps of one bridge CMM for the compare and verdict tests.

Maps are identified from adjusted points with a known covariance (as tests/test_errormap.py
``measured()``) on a 5×5×5 grid with 4 reflector offsets: every draw has new noise and a new
datum (rigid motion of the adjusted points: the analogue of new dead paths and station
positions). Many maps are drawn fast by identifying the first one with :func:`identify` and
applying its linear estimator to the later draws (the design, and so the estimator, does not
depend on the noise); tests/test_compare_rate.py checks the first draws against ``identify``.
:func:`real_chain_map` goes through the whole chain instead (tracker distances → adjust →
identify with the points' full weight, app/errormap/information.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.stats import binom

from app.errormap.identify import identify
from app.errormap.model import design
from drivers.sim.machine_model import ErrorModel
from reports.data import MapSource

TRAVEL = {"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
OFFSETS4 = [(0.0, 0.0, -100.0), (100.0, 0.0, -100.0), (0.0, 100.0, -100.0),
            (100.0, 100.0, -50.0)]
SIGMA = 0.46e-3  # mm per coordinate: u(EC0Y) ≈ 0.18 µrad, so 2 µrad ≈ 8 combined u
EC0Y_CHANGE = 2e-6  # rad
STATIONS = np.array([[-400, -300, -1300], [1900, -350, -900], [1850, 1500, -1200],
                     [-350, 1550, -700], [750, -500, -1500.0]])


def bound(n: int, rate: float, risk: float = 1e-3) -> int:
    """The largest count k with P(X > k) ≤ risk for X ~ Binomial(n, rate): a test that allows
    k events fails wrongly with probability ≤ risk (0.1 %)."""
    return int(binom.isf(risk, n, rate))


def _kin(truth: ErrorModel):
    from app.errormap.model import Kinematics

    return Kinematics(truth.tool_chain, truth.work_chain, TRAVEL, truth.reference)


def _geometry(n=(5, 5, 5)):
    axes = [np.linspace(lo + 50, hi - 50, k) for (lo, hi), k in zip(TRAVEL.values(), n,
                                                                    strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    p = np.concatenate([grid] * len(OFFSETS4))
    t = np.concatenate([np.tile(o, (len(grid), 1)) for o in OFFSETS4])
    return grid, p, t


class Maps:
    """Error maps of a machine from adjusted points with covariance SIGMA² I (mm²)."""

    def __init__(self, truth: ErrorModel) -> None:
        self.grid, self.p, self.t = _geometry()
        self.kin = _kin(truth)
        self.cov = np.tile(np.eye(3) * SIGMA**2, (len(self.p), 1, 1))
        self.rng = np.random.default_rng(20261215)
        self._true_error: dict[str, np.ndarray] = {}
        self.first = identify(self.kin, self.p, self.t, self.corrections(truth), self.cov, 3)
        A = design(self.kin, self.first.params, self.p, self.t).reshape(-1,
                                                                         len(self.first.params))
        # weighted least squares with W = I / SIGMA²: coef = (AᵀA)⁻¹ Aᵀ d
        self.estimator = np.linalg.solve(A.T @ A, A.T)

    def true_error(self, truth: ErrorModel) -> np.ndarray:
        """The machine's error at the points, mm (n, 3): the same for every draw of one
        machine, so computed once per machine (by its repr) and kept; a copy each call."""
        key = repr(truth)
        kept = self._true_error.get(key)
        if kept is None:
            kept = self._true_error[key] = np.concatenate(
                [truth.error(self.grid, np.array(o)) for o in OFFSETS4])
        return kept.copy()

    def corrections(self, truth: ErrorModel) -> np.ndarray:
        """The adjusted − nominal corrections of one measurement, mm (n, 3)."""
        error = self.true_error(truth)
        datum = (self.rng.normal(0.0, 2e-3, 3)
                 + np.cross(self.rng.normal(0.0, 3e-6, 3), self.p + self.t))
        return error + datum + SIGMA * self.rng.standard_normal(error.shape)

    def draw(self, truth: ErrorModel):
        """A new map: new noise, new datum."""
        d = self.corrections(truth)
        return dataclasses.replace(self.first, coef=self.estimator @ d.ravel())


def hand_direction(r: dict, alpha: float) -> str:
    """The verdict of a compare result by the rule of docs/reports.md, from its volumetric
    figures and scipy's normal quantile: worse when the max or the RMS grew by more than
    z_{1−α/4} u_comb, improved when one shrank (and neither grew), else by the χ² tests."""
    from scipy.stats import norm

    v, k = r["volumetric"], norm.isf(alpha / 4)
    z = [(v["grid_max_b"] - v["grid_max_a"]) / np.hypot(v["u_grid_max_a"], v["u_grid_max_b"]),
         (v["grid_rms_b"] - v["grid_rms_a"]) / np.hypot(v["u_grid_rms_a"], v["u_grid_rms_b"])]
    if max(z) > k:
        return "changed: worse"
    if min(z) < -k:
        return "changed: improved"
    if r["changed"] or r["global_test"]["rejected"]:
        return "changed (size not significantly different)"
    return "unchanged"


def source(model, name: str) -> MapSource:
    return MapSource(name, model, {}, "simulated CMM")



def changed_machine(truth: ErrorModel, ec0y: float = 2e-6) -> ErrorModel:
    """The machine with EC0Y larger by ``ec0y`` rad."""
    sq = dict(truth.squareness)
    sq["EC0Y"] = sq.get("EC0Y", 0.0) + ec0y
    return dataclasses.replace(truth, squareness=sq)


def real_chain_map(truth: ErrorModel, seed: int):
    """One error map from simulated relative distances of 5 stations (new noise and new dead
    paths per seed), adjusted, then identified."""
    from app.adjustment import SolveOptions, adjust
    from app.errormap.information import point_information
    from app.simulation import _build

    rng = np.random.default_rng(seed)
    grid, p, t = _geometry()
    actual = np.concatenate([truth.actual(grid, np.array(o)) for o in OFFSETS4])
    ids = [f"P{i:03d}" for i in range(len(p))]
    params = {"sigma_offset": 1e-4, "sigma_ppm": 0.15, "relative": True, "noise": 1.0}
    sim = _build("compare-test", params, ids, np.zeros(len(p), int), p, p + t, actual,
                 STATIONS, rng.uniform(150.0, 450.0, len(STATIONS)), rng)
    result = adjust(sim.network(), SolveOptions(sigma_offset=1e-4, sigma_ppm=0.15))
    return identify(_kin(truth), p, t, result.correction, result.cov_points, 3,
                    point_information(result))


def write_table(path, net, commanded: np.ndarray, offsets: np.ndarray):
    """``net`` as a measurement table (relative distances) at ``path``: station, segment and
    point ids of ``net``, the commanded x, y, z and reflector offset (n, 3) mm of every point."""
    import pandas as pd

    i = net.obs_point
    frame = pd.DataFrame({
        "station": [net.station_ids[net.segment_station[g]] for g in net.obs_segment],
        "segment": [net.segment_ids[g] for g in net.obs_segment],
        "point": [net.point_ids[j] for j in i],
        **{c: commanded[i, k] for k, c in enumerate("xyz")},
        **{c: offsets[i, k] for k, c in enumerate(("tx", "ty", "tz"))},
        "distance": net.observed})
    with open(path, "w") as f:
        f.write("# distance: relative\n")
        frame.to_csv(f, index=False, float_format="%.9f")
    return path


def second_map(model_json, dst):
    """A copy of the model.json file ``model_json`` at ``dst`` with one estimated parameter
    moved by 1e-6 of its value: another map of the same machine, for tests whose subject is
    not the comparison itself (compare and history refuse one map given twice)."""
    import json
    from pathlib import Path

    data = json.loads(Path(model_json).read_text(encoding="utf-8"))
    fixed = set(data.get("fixed") or ())
    p = next(p for p in data["parameters"] if p["value"] != 0.0
             and f"{p['name']}[P{p['order']}]" not in fixed)
    p["value"] *= 1.0 + 1e-6
    Path(dst).write_text(json.dumps(data), encoding="utf-8")
    return Path(dst)
