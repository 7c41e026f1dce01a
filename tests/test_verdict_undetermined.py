"""No proof from a figure the data do not determine (reports/data.py ``undetermined_of``).

When the rank analysis fixes orders of a component to zero (too few distinct positions along
an axis for the basis asked for, or a parameter merged into another), the component between
the measured positions is whatever the fixed orders make it, a truncation bias no u covers.
The map says so (summary.json ``not_determined``); the verdict must not then prove anything
from the volumetric figure, nor from that component's range. Held here against the
simulator's truth: a cubic B-spline map of 3 spans on a 5 × 5 × 5 grid (helpers_maps) puts the
datum-free volumetric max many u away from the simulated machine's, while its fit is good.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from helpers_maps import OFFSETS4, SIGMA, Maps

from app.errormap.assess import assess
from app.errormap.datum import datum_free_with_u
from app.errormap.identify import identify
from drivers.sim.machine_model import ErrorModel
from reports.data import undetermined_of, verdict
from reports.decision import decision_text

REGION = {"X": (50.0, 1450.0), "Y": (50.0, 1150.0), "Z": (-950.0, -50.0)}
PITCH = {"X": 175.0, "Y": 137.5, "Z": 112.5}
COMPLETE = {"uncertainty_contents": {"included": [{"name": "machine temperature"},
                                                  {"name": "tracker scale"}]},
            "tracker_calibration": {"status": "valid", "gap": ""}}
"""A summary whose U holds both length-scale terms (so only the rule under test can
undecide)."""


def _true_datum_free_max_um(truth: ErrorModel) -> float:
    """The simulated machine's volumetric max over REGION after its best-fit rigid motion
    (translation, ω × p by numpy's least squares on a 29³ grid), µm."""
    axes = [np.linspace(lo, hi, 29) for lo, hi in REGION.values()]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    e = truth.error(p, np.zeros(3)).ravel()
    G = np.zeros((len(p), 3, 6))
    G[:, :, :3] = np.eye(3)
    for k in range(3):
        G[:, :, 3 + k] = np.cross(np.eye(3)[k], p)
    G = G.reshape(-1, 6)
    r = (e - G @ np.linalg.lstsq(G, e, rcond=None)[0]).reshape(-1, 3)
    return float(np.linalg.norm(r, axis=1).max() * 1e3)


def test_a_volumetric_figure_the_data_do_not_determine_is_not_judged() -> None:
    truth = ErrorModel.default()
    maps = Maps(truth)
    exact = np.concatenate([truth.error(maps.grid, np.array(o)) for o in OFFSETS4])
    true_max = _true_datum_free_max_um(truth)
    found = {}
    for spans in (2, 3):  # noise-free points: what is left is the model's, not the noise's
        kin = dataclasses.replace(maps.kin, basis="bspline", spans=spans)
        m = identify(kin, maps.p, maps.t, exact, maps.cov, 3)
        claims = assess(m, maps.p, maps.t, exact, SIGMA, PITCH)
        summary = {**COMPLETE, "not_determined": {k: v["reason"] for k, v in
                                                  claims.components.items()
                                                  if not v["determined"]}}
        free = datum_free_with_u(m, PITCH, REGION)
        v = verdict(m, summary, {"volumetric_max_um": 100.0, "EXX_um": 100.0}, PITCH, REGION)
        found[spans] = (free, undetermined_of(summary), v)
    # 2 spans: every component determined, the datum-free max is the truth's within 3 u,
    # and the verdict proves conformance against 100 µm
    free, undetermined, v = found[2]
    assert not undetermined
    assert abs(free["max_um"] - true_max) < 3 * free["u_max_um"] + 0.5, (free, true_max)
    assert [c["decision"] for c in v["checks"]] == ["conforms", "conforms"]
    # 3 spans: orders fixed, the figure is > 5 u from the truth (the premise: it is wrong,
    # measured 42.3 ± 1.2 against 29.9 µm), and no check of it is proven
    free, undetermined, v = found[3]
    assert abs(free["max_um"] - true_max) > 5 * free["u_max_um"], (free, true_max)
    assert "EXX" in undetermined and all("truncation bias" in why or why.startswith("not")
                                         for why in undetermined.values())
    vol, exx = v["checks"]
    assert vol["decision"] == "undecided" and vol["decision_determined"] == "conforms"
    assert set(vol["undetermined"]) == set(undetermined)
    assert exx["decision"] == "undecided" and exx["undetermined"] == ["EXX"]
    assert decision_text(exx) == ("undecided: EXX is not determined by these data (a "
                                  "truncation bias no U covers)")
    assert v["verdict"] == "undecided" and v["undetermined"] == sorted(undetermined)


def test_only_a_truncation_bias_undecides() -> None:
    """A component not determined because its u is large keeps its decision: its U covers
    it (the decision then is mostly "undecided" by the rule itself). A list form (an older
    model.json) counts as not determined."""
    summary = {"not_determined": {
        "EXX": "order(s) P4 fixed to 0 (not separable): their truncation bias is not in u; …",
        "EYY": "u 12 µm exceeds the largest measured error 20 µm: more offsets, …",
        "EC0Y": "not identified: not determined by these data: fixed to 0",
        "EZZ": "a parameter fixed to 0 merges into it (its truncation bias is not in u): …"}}
    assert sorted(undetermined_of(summary)) == ["EC0Y", "EXX", "EZZ"]
    assert sorted(undetermined_of({"not_determined": ["EAX"]})) == ["EAX"]
    assert undetermined_of({}) == {} and undetermined_of(None) == {}


def test_an_order_the_positions_resolve_fixed_as_a_merge_marks_its_partner() -> None:
    """Review 3, finding 5: with 3 distinct Z positions the orders P1, P2 along Z are resolved
    (n − 1 of them); on a 2-offset plan the rank analysis fixes EAZ[P2] because it is not
    separable from EYZ. That is a merge, not a lower degree: EYZ carries EAZ's quadratic and
    is not determined (before: EAZ[P2] was counted as beyond the plan's resolution, k >= n − 1,
    and EYZ was 'determined')."""
    from helpers_maps import TRAVEL, _kin

    from app.errormap.assess import resolution

    truth = ErrorModel.default()
    axes = [np.linspace(lo + 50, hi - 50, k) for (lo, hi), k in zip(TRAVEL.values(), (5, 5, 3),
                                                                     strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    offsets = [(0.0, 0.0, -100.0), (100.0, 0.0, -100.0)]
    p = np.concatenate([grid] * 2)
    t = np.concatenate([np.tile(o, (len(grid), 1)) for o in offsets])
    d = np.concatenate([truth.error(grid, np.array(o)) for o in offsets])
    m = identify(_kin(truth), p, t, d, np.tile(np.eye(3) * SIGMA**2, (len(p), 1, 1)), 4)
    res = resolution(m, p)
    assert res["positions"]["Z"] == 3
    assert m.fixed["EAZ[P2]"].startswith("not separable from EYZ")
    assert "EAZ[P2]" not in res["fixed"]
    assert {"EZZ[P3]", "EZZ[P4]"} <= set(res["fixed"])  # beyond: k >= 3 with 3 positions
    claims = assess(m, p, t, d, SIGMA, PITCH)
    assert not claims.components["EYZ"]["determined"]
    assert "merges into it" in claims.components["EYZ"]["reason"]
