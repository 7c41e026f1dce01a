"""The report's verdicts respect the uncertainty (ISO 14253-1, U = 2u), and the u they use is
the spread of the value over repeated simulated maps (tests/helpers_maps.py)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_maps import Maps, bound

from drivers.sim.machine_model import ErrorModel
from reports.data import COMPONENTS, component_range_with_u, verdict, volumetric_with_u
from reports.decision import iso14253

#: pytest-xdist (``--dist loadgroup``): the module on one worker, so that its module fixture
#: (the 200 draws and their volumetric figures)
#: is made once, not once per worker that runs one of its tests
pytestmark = pytest.mark.xdist_group("compare_verdicts")

PITCH = {"X": 100.0, "Y": 100.0, "Z": 50.0}
DRAWS = 200

COMPLETE = {"uncertainty_contents": {"included": [{"name": "machine temperature"},
                                                  {"name": "tracker scale"}]},
            "tracker_calibration": {"status": "valid", "gap": ""}}
"""A map summary whose U holds both length-scale terms (review 2, finding 1): the decision
rule alone is tested here (tests/test_verdict_complete.py holds the completeness rule)."""


@pytest.fixture(scope="module")
def truth() -> ErrorModel:
    return ErrorModel.default()


@pytest.fixture(scope="module")
def draws(truth):
    maps = Maps(truth)
    return [maps.draw(truth) for _ in range(DRAWS)]


def _spread_ratio(values: np.ndarray, u: np.ndarray) -> float:
    return float(np.std(values, ddof=1) / np.mean(u))


@pytest.fixture(scope="module")
def vols(draws) -> list[dict]:
    """The volumetric figures of every draw (the verdict's and compare's function)."""
    return [volumetric_with_u(m, PITCH) for m in draws]


def test_the_u_of_the_volumetric_max_and_rms_is_their_spread(draws, vols, truth) -> None:
    models = draws
    for key in ("max", "rms"):
        ratio = _spread_ratio(np.array([v[f"{key}_um"] for v in vols]),
                              np.array([v[f"u_{key}_um"] for v in vols]))
        print(f"\nvolumetric {key} over the grid: spread / u = {ratio:.3f} ({DRAWS} maps)")
        # the sample sd of 200 draws has relative sd 1/sqrt(398) = 0.05: 0.8..1.2 is 4 sd
        # (false failure < 0.1 %), and leaves no room for a u off by 25 %
        assert 0.8 < ratio < 1.2, key
    assert vols[0]["nodes"] == 16 * 13 * 21
    # and the max is unbiased: the mean over the draws within 3.3 standard errors of the
    # truth's max over the travel (dense, refined around its largest value; false failure 0.1 %)
    true_max = _dense_max(lambda p: truth.error(p, np.zeros(3)), models[0].kinematics.travel)[0]
    values = np.array([v["max_um"] for v in vols])
    print(f"volumetric max: mean {values.mean():.3f} µm, truth {true_max:.3f} µm, u "
          f"{np.mean([v['u_max_um'] for v in vols]):.3f} µm")
    assert abs(values.mean() - true_max) < 3.3 * values.std(ddof=1) / np.sqrt(DRAWS)


def _dense_max(error, region: dict, step: float = 40.0) -> tuple[float, np.ndarray]:
    """Independent max of |error(p)| (µm) over the box: every ``step`` mm incl. the bounds,
    then 3 zooms of 21 positions per axis around the largest (±step, ±2, ±0.2 mm)."""
    axes = [np.linspace(lo, hi, int(np.ceil((hi - lo) / step)) + 1) for lo, hi in
            (region[a] for a in "XYZ")]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    mag = np.linalg.norm(error(p), axis=1)
    best = p[int(np.argmax(mag))]
    for half, n in ((step, 21), (2.0, 21), (0.2, 21)):
        axes = [np.clip(np.linspace(b - half, b + half, n), *region[a])
                for b, a in zip(best, "XYZ", strict=True)]
        q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        m = np.linalg.norm(error(q), axis=1)
        if m.max() > mag.max():
            best, mag = q[int(np.argmax(m))], m
    return float(mag.max()) * 1e3, best


DEMO_REGION = {"X": (150.0, 1350.0), "Y": (120.0, 1080.0), "Z": (-900.0, -100.0)}
"""The demo's measured region (off the 100 / 100 / 50 mm pitch on X and Y)."""


@pytest.mark.parametrize("basis", ["legendre", "bspline"])
def test_the_volumetric_max_is_the_max_over_the_region_incl_its_edges(basis) -> None:
    """Finding 1: the max over the measured region, edges and corners included, equals an
    independent dense evaluation of the model (40 mm incl. the corners, refined to 0.02 mm),
    on random degree-4 maps whose maxima lie inside, on faces, edges and corners."""
    from app.errormap.identify import ErrorMap
    from app.errormap.model import Kinematics, parameters

    kin = Kinematics(("Y", "X", "Z"), (), {"X": (0.0, 1500.0), "Y": (0.0, 1200.0),
                                           "Z": (-1000.0, 0.0)}, (0.0, 0.0, 0.0), basis=basis)
    params = parameters(4, frame=False, kin=kin)
    rng = np.random.default_rng(5)
    where = set()
    for _ in range(4):
        coef = np.array([rng.normal(0.0, 5e-3 if p.name[1] in "XYZ" else 5e-6)
                         for p in params])
        m = ErrorMap(kin, 4, params, coef, np.eye(len(params)) * 1e-12, {}, np.zeros((0, 3)),
                     0.0, 1)
        vol = volumetric_with_u(m, PITCH, DEMO_REGION)
        dense, at = _dense_max(m.error, DEMO_REGION)
        # the dense search is a lower bound of the true max; the function's max is a value of
        # the model at a point of the region (so never above the true max): equal to 1 nm
        assert vol["max_um"] == pytest.approx(dense, abs=1e-3), (vol, dense, at)
        assert np.linalg.norm(m.error(np.array([vol["at_mm"]]))) * 1e3 == pytest.approx(
            vol["max_um"], rel=1e-12)
        assert all(lo - 1e-9 <= v <= hi + 1e-9 for v, (lo, hi) in
                   zip(vol["at_mm"], DEMO_REGION.values(), strict=True))
        where.add(sum(any(abs(v - b) < 1e-6 for b in r) for v, r in
                      zip(vol["at_mm"], DEMO_REGION.values(), strict=True)))
    assert len(where) > 1  # maxima on different kinds of places (corner, edge, face, inside)


def test_the_u_of_a_component_range_is_its_spread(draws) -> None:
    models = draws
    for name in ("EXX", "EYX", "EBY", "ECZ"):
        r = np.array([component_range_with_u(m, name) for m in models])
        ratio = _spread_ratio(r[:, 0], r[:, 1])
        print(f"\n{name} range: spread / u = {ratio:.3f}")
        assert 0.8 < ratio < 1.2, (name, ratio)  # as above


def test_the_decision_rule() -> None:
    assert iso14253(18.0, 2.0, 25.0) == "conforms"  # 18 + 4 <= 25
    assert iso14253(18.0, 5.4, 25.0) == "undecided"  # issue 10: 18.0 ± 5.4 µrad against 25
    assert iso14253(30.0, 2.0, 25.0) == "does not conform"  # 30 - 4 > 25
    assert iso14253(29.0, 2.0, 25.0) == "undecided"  # 29 - 4 = 25 is not > 25


def test_verdict_uses_u_and_the_modelled_grid(draws) -> None:
    models = draws
    m = models[0]
    vol = volumetric_with_u(m, PITCH)
    sq, u_sq = (abs(x) * 1e6 for x in m.scalar("EC0Y"))
    # a tolerance just above the squareness value: within U, so undecided, not "pass"
    v = verdict(m, {}, {"EC0Y_urad": sq + u_sq}, PITCH)
    assert v["verdict"] == "undecided" and v["checks"][0]["U"] == pytest.approx(2 * u_sq)
    assert verdict(m, {}, {"EC0Y_urad": sq + 2.01 * u_sq}, PITCH)["verdict"] == "pass"
    assert verdict(m, {}, {"EC0Y_urad": sq - 2.01 * u_sq}, PITCH)["verdict"] == "fail"
    # the volumetric tolerance is judged over the modelled grid, not at the measured points:
    # a summary that claims a small error at the measured points does not make it pass
    summary = {"volumetric_mm": {"measured_max": 1e-6, "measured_rms": 1e-6}} | COMPLETE
    v = verdict(m, summary, {"volumetric_max_um": vol["max_um"] - 3 * vol["u_max_um"]}, PITCH)
    assert v["verdict"] == "fail" and v["checks"][0]["value"] == pytest.approx(vol["max_um"])
    v = verdict(m, summary, {"volumetric_max_um": vol["max_um"] + vol["u_max_um"]}, PITCH)
    assert v["verdict"] == "undecided"
    # one proven failure decides; an undecided check keeps a pass from being claimed
    v = verdict(m, COMPLETE, {"EC0Y_urad": sq + 3 * u_sq, "volumetric_max_um": 1e-3}, PITCH)
    assert v["verdict"] == "fail"


def test_verdict_judges_only_the_measured_region_where_the_map_states_it(draws) -> None:
    from reports.data import measured_region

    m = draws[0]
    assert measured_region(m, {}) is None
    full = {"X": [0.0, 1500.0], "Y": [0.0, 1200.0], "Z": [-1000.0, 0.0]}
    assert measured_region(m, {"measured_range_mm": full}) is None
    part = full | {"X": [200.0, 1300.0]}
    region = measured_region(m, {"measured_range_mm": part})
    assert region["X"] == (200.0, 1300.0)
    inside = volumetric_with_u(m, PITCH, region)
    assert inside["nodes"] == 12 * 13 * 21 and 200 <= inside["at_mm"][0] <= 1300
    v = verdict(m, {}, {"volumetric_max_um": 1e3, "EXX_um": 1e3}, PITCH, region)
    assert v["checks"][0]["value"] == pytest.approx(inside["max_um"])
    assert "measured region" in v["checks"][0]["what"]
    assert "measured part" in v["checks"][1]["what"]


REGION_NAMES = ("EXX", "EAX", "EBY", "ECZ")
"""Components whose range does not depend on the map's datum conventions (no straightness:
its reference line is fitted over the travel), so the truth's range is directly comparable."""


def _dense_range(component, lo: float, hi: float) -> float:
    """max − min of a component at every 0.06 mm of [lo, hi] (20001 positions)."""
    v = component(np.linspace(lo, hi, 20001))
    return float(v.max() - v.min())


def test_component_ranges_are_judged_over_the_measured_region_only(draws, truth) -> None:
    """Finding 14: with a region the range is the one over the measured part of the travel
    (a dense evaluation of the same model there, not over the extrapolated travel), its u is
    the spread over 200 maps there, and range ± 2u covers the truth's range over the region
    as often as the verdict's 95 % says."""
    from reports.data import unit_of

    m = draws[0]
    differs = []
    for name in COMPONENTS:
        f = unit_of(name)[1]
        lo, hi = DEMO_REGION[name[2]]
        value, u = component_range_with_u(m, name, DEMO_REGION)
        dense = _dense_range(lambda q, n=name: m.component(n, q)[0], lo, hi) * f
        # 51 samples of a cubic: the sampled range is a lower bound within 0.2 % of the dense
        assert dense * (1 - 2e-3) - 1e-9 <= value <= dense + 1e-9, (name, value, dense)
        whole = component_range_with_u(m, name)[0]
        differs.append(abs(whole - value) / max(u, 1e-12))
    assert max(differs) > 10  # the region changes some range by more than 10 u
    misses = 0
    for name in REGION_NAMES:
        f = unit_of(name)[1]
        r = np.array([component_range_with_u(d, name, DEMO_REGION) for d in draws])
        ratio = _spread_ratio(r[:, 0], r[:, 1])
        true_range = _dense_range(lambda q, n=name: truth.component(n, q),
                                  *DEMO_REGION[name[2]]) * f
        miss = int(np.sum(np.abs(r[:, 0] - true_range) > 2 * r[:, 1]))
        misses += miss
        print(f"\n{name} over the region: spread / u = {ratio:.3f}, truth {true_range:.3f}, "
              f"mean {r[:, 0].mean():.3f}, |range - truth| > 2u in {miss} of {DRAWS}")
        assert 0.8 < ratio < 1.2, (name, ratio)  # as above
    # U = 2u is a 95.4 % interval for a normal estimate: misses ~ Binomial(800, 0.046) at
    # most; the bound fails wrongly with probability <= 0.1 % (tests/helpers_maps.py)
    assert misses <= bound(len(REGION_NAMES) * DRAWS, 0.0455), misses


def test_the_verdict_follows_the_region_not_the_extrapolated_travel(draws) -> None:
    """A tolerance between a component's range over the region and over the travel: the
    verdict is the region's (pass), where the travel's range would prove a failure."""
    m = draws[0]
    name, worst = None, 0.0
    for n in COMPONENTS:
        inside, u_in = component_range_with_u(m, n, DEMO_REGION)
        whole, u_whole = component_range_with_u(m, n)
        gap = (whole - 2 * u_whole) - (inside + 2 * u_in)
        if gap > worst:
            name, worst, tol = n, gap, (whole - 2 * u_whole + inside + 2 * u_in) / 2
    assert name is not None, "no component whose travel and region ranges are 4u apart"
    from reports.data import unit_of

    key = f"{name}_{'urad' if unit_of(name)[0] == 'µrad' else 'um'}"
    v = verdict(m, COMPLETE, {key: tol}, PITCH, DEMO_REGION)
    assert v["verdict"] == "pass", v["checks"]
    assert "measured part" in v["checks"][0]["what"] and "not judged" in v["checks"][0]["what"]
    assert verdict(m, COMPLETE, {key: tol}, PITCH)["verdict"] == "fail"  # over the travel


def test_the_worse_call_on_maps_of_one_machine_has_the_stated_rate(vols) -> None:
    """compare's direction tests (reports.compare.direction, the verdict's "worse" /
    "improved") on 100 independent pairs of maps of the same machine (draws 2i, 2i + 1):

    - at α = 0.4, each one-sided test (max grew, RMS grew, max shrank, RMS shrank) calls with
      rate α/4 = 10 %: the counts ~ Binomial(100, 0.1), two-sided limits at 0.1 % / 4
      (Bonferroni over the four); "worse" (either grew) at most α/2: ≤ the 0.1 % upper limit
      of Binomial(100, 0.2);
    - at the default α = 1 %: "worse" ≤ the 0.1 % upper limit of Binomial(100, 0.5 %);
    - z = Δ / u_comb of the max and the RMS is N(0, 1): KS p > 0.001 / 2 for each.

    (A threshold off by a factor of 2 in rate is caught by the verdict rule written out by hand
    in tests/test_compare_core.py, not reliably by 100 pairs.)"""
    from scipy.stats import binom, kstest

    from reports.compare import direction

    pairs = list(zip(vols[0::2], vols[1::2], strict=True))
    z = {key: np.array([(b[f"{key}_um"] - a[f"{key}_um"]) / np.hypot(a[f"u_{key}_um"],
                                                                       b[f"u_{key}_um"])
                        for a, b in pairs]) for key in ("max", "rms")}
    for key in z:
        assert kstest(z[key], "norm").pvalue > 0.001 / 2, key
    n = len(pairs)
    lo, hi = binom.ppf(0.001 / 8, n, 0.1), binom.isf(0.001 / 8, n, 0.1)
    for alpha in (0.4, 0.01):
        calls = {key: [direction(b[f"{key}_um"] - a[f"{key}_um"],
                                 float(np.hypot(a[f"u_{key}_um"], b[f"u_{key}_um"])), alpha)[0]
                       for a, b in pairs] for key in ("max", "rms")}
        worse = sum("larger" in (cm, cr) for cm, cr in zip(calls["max"], calls["rms"],
                                                             strict=True))
        counts = {(key, side): calls[key].count(side) for key in calls
                  for side in ("larger", "smaller")}
        print(f"\nalpha {alpha}: {counts}; worse {worse} of {n}")
        if alpha == 0.4:
            assert all(lo <= c <= hi for c in counts.values()), (counts, lo, hi)
            assert worse <= binom.isf(0.001, n, 0.2)
        else:
            assert worse <= binom.isf(0.001, n, 0.005)
