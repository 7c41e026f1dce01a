"""The Type B terms of the map's budget against simulations of the effects themselves.

- The scales' thermal expansion (app/errormap/thermal.py): a machine tool (table on Y on X)
  whose scales are really at T_a ≠ 20 °C with a true α, both drawn from their stated u; the
  carriage at graduation q sits at q_ref + (1 + α(T − 20))(q − q_ref), so the machine commanded
  q moves like the 20 °C machine commanded there (the simulator's truth). Tracker distances,
  the network adjustment, the map corrected to 20 °C as ``volmap map`` corrects it: over the
  draws, found − true (20 °C) of EXX, EYY, EZZ at the travel's ends follows the reported
  covariance.
- The reflector centring (app/errormap/information.py ``with_point_variance``): every point's
  reflector displaced by a centring error drawn per point, the same for every station.

Limits from the sampling distribution, false failure 0.1 % per test (Bonferroni over the
quantities of a test), fixed seeds.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2
from threadpoolctl import threadpool_limits

from app.adjustment import SolveOptions, adjust
from app.cli.map import _identify_two_step
from app.cli.map_budget import with_thermal
from app.errormap.information import PointInformation, with_point_variance
from app.errormap.model import AXES, Kinematics
from app.errormap.thermal import ScaleExpansion, expansion_shift
from app.simulation import _build
from drivers.sim.machine_model import ErrorModel
from tests.helpers_machines import VMC

#: pytest-xdist (``--dist loadgroup``): the module on one worker, so that its module fixture
#: (the mapped run)
#: is made once, not once per worker that runs one of its tests
pytestmark = pytest.mark.xdist_group("budget")

TRAVEL = {"X": (0.0, 800.0), "Y": (0.0, 500.0), "Z": (-500.0, 0.0)}  # the VMC of
REF = (0.0, 0.0, 0.0)  # tests/helpers_machines.py
TRUTH = ErrorModel(("Z",), ("Y", "X"), {"EXX": (4e-6, -1e-9), "EYY": (-3e-6,), "EZZ": (2e-6,),
                                        "EBX": (-6e-9,)}, {"EC0Y": 15e-6}, REF)
OFFSETS = [(0.0, 0.0, -100.0), (100.0, 0.0, -100.0), (0.0, 100.0, -100.0)]
STATIONS = np.array([[-300.0, -250.0, -600.0], [1100.0, -200.0, -350.0],
                     [1050.0, 800.0, -700.0], [-250.0, 750.0, -200.0]])
SIGMA = {"sigma_offset": 1e-4, "sigma_ppm": 0.15}
# the stated conditions: one thermometer per scale, one material for all three scales
STATED = ScaleExpansion((23.0, 23.4, 22.6), (0.2, 0.2, 0.2), (0, 1, 2),
                        (11.5, 11.5, 11.5), (1.0, 1.0, 1.0), (0, 0, 0))


def _geometry():
    axes = [np.linspace(lo + 50, hi - 50, k) for (lo, hi), k in zip(TRAVEL.values(), (3, 3, 2),
                                                                     strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    p = np.concatenate([grid] * len(OFFSETS))
    t = np.concatenate([np.tile(o, (len(grid), 1)) for o in OFFSETS])
    return p, t


def _kin() -> Kinematics:
    return Kinematics(TRUTH.tool_chain, TRUTH.work_chain, TRAVEL, REF)


def _measure(actual: np.ndarray, p: np.ndarray, t: np.ndarray, rng: np.random.Generator):
    """Relative distances of the four stations to the reflector positions ``actual`` (new
    noise, new dead paths), adjusted."""
    ids = [f"P{i:03d}" for i in range(len(p))]
    params = {**SIGMA, "relative": True, "noise": 1.0}
    sim = _build("budget-test", params, ids, np.zeros(len(p), int), p, p + t, actual,
                 STATIONS, rng.uniform(150.0, 450.0, len(STATIONS)), rng)
    return adjust(sim.network(), SolveOptions(**{k: v for k, v in SIGMA.items()}))


def _ends(m, scalars: tuple[str, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """EXX, EYY, EZZ at the far end of their travel from the reference (and the squareness
    ``scalars``): values and their covariance from the map's covariance."""
    import dataclasses

    values, rows = [], []
    for a in AXES:
        q = np.array([TRAVEL[a][1] if REF[AXES.index(a)] < sum(TRAVEL[a]) / 2
                      else TRAVEL[a][0]])
        name = f"E{a}{a}"
        values.append(m.component(name, q)[0][0])
        row = np.zeros(len(m.coef))
        for j in range(len(m.coef)):  # the component's gradient in the parameters
            unit = np.zeros(len(m.coef))
            unit[j] = 1.0
            row[j] = dataclasses.replace(m, coef=unit).component(name, q)[0][0]
        rows.append(row)
    for name in scalars:
        j = [q.name for q in m.params].index(name)
        values.append(m.coef[j])
        rows.append(np.eye(len(m.coef))[j])
    J = np.array(rows)
    return np.array(values), J @ m.cov @ J.T


def _true_ends() -> np.ndarray:
    out = []
    for a in AXES:
        i = AXES.index(a)
        q = TRAVEL[a][1] if REF[i] < sum(TRAVEL[a]) / 2 else TRAVEL[a][0]
        c = TRUTH.components[f"E{a}{a}"]
        out.append(sum(ck * (q - REF[i]) ** (k + 1) for k, ck in enumerate(c)))
    return np.array(out)


def corrected_map(result, p, t, stated: ScaleExpansion):
    """The two-step map corrected to 20 °C with its Type B covariance, as ``volmap map`` makes
    it (app/cli/map.py make_map: the shift of thermal.py eq. 2 off the corrections, then
    with_thermal re-solving each axis)."""
    kin = _kin()
    shift = expansion_shift(p, stated.k(), REF)
    m = _identify_two_step(kin, result, p, t, 2, "test", shift)[0]
    return with_thermal(m, lambda k, _o: _identify_two_step(
        kin, result, p, t, 2, "test", expansion_shift(p, k, REF))[0], stated, SolveOptions())


DRAWS = 60


def test_the_map_at_20c_follows_its_thermal_u_over_simulated_machines() -> None:
    """Over DRAWS machines at their true temperatures (T_a ~ N(23.0/23.4/22.6 °C, 0.2 K) per
    scale, α ~ N(11.5, 1.0) ppm/K common to the three), the 20 °C map's EXX, EYY, EZZ at the
    travel's end: found − true against the reported covariance C (Type A noise + Type B
    correction). Σ eᵀ C⁻¹ e ~ χ²(3·DRAWS); per axis Σ (e_a/u_a)² ~ χ²(DRAWS); and their sum
    Σ (Σ_a e_a)² / 1ᵀC1 ~ χ²(DRAWS) (the common α correlates the axes: 0.6 here); two-sided,
    α = 0.001/5 each (0.1 % for the test). The Type B part is ~300× the Type A variance here,
    so the test holds the correction and its u. Planted by hand: the α² u²(T) term omitted,
    the two terms added without squaring (u = |ΔT| u_α + α u_T), the correction's sign flipped,
    the common α taken as independent per axis — each fails."""
    with threadpool_limits(1):  # CPU time, not threads (2 cores shared)
        _thermal_draws()


def _thermal_draws() -> None:
    rng = np.random.default_rng(20261222)
    p, t = _geometry()
    true = _true_ends()
    maha, marg, total = 0.0, np.zeros(3), 0.0
    for _ in range(DRAWS):
        temp = np.array(STATED.temperature_c) + 0.2 * rng.standard_normal(3)
        alpha = 11.5 + 1.0 * rng.standard_normal()
        k = alpha * 1e-6 * (temp - 20.0)
        # the machine at temperature: commanded q moves like the 20 °C machine commanded at
        # q_ref + (1 + k)(q − q_ref)
        moved = np.asarray(REF) + (1.0 + k) * (p - np.asarray(REF))
        g = len(p) // len(OFFSETS)
        actual = np.concatenate([TRUTH.actual(moved[j * g:(j + 1) * g], o)
                                 for j, o in enumerate(OFFSETS)])
        m, G = corrected_map(_measure(actual, p, t, rng), p, t, STATED)
        assert G is not None
        value, cov = _ends(m)
        e = value - true
        maha += float(e @ np.linalg.solve(cov, e))
        marg += e**2 / np.diag(cov)
        total += e.sum() ** 2 / cov.sum()  # the three together: their correlation counts
    a = 0.001 / 5
    lo, hi = chi2.ppf([a / 2, 1 - a / 2], 3 * DRAWS)
    assert lo < maha < hi, (maha, lo, hi)
    lo, hi = chi2.ppf([a / 2, 1 - a / 2], DRAWS)
    assert np.all((lo < marg) & (marg < hi)), (marg, lo, hi)
    assert lo < total < hi, (total, lo, hi)


def test_expansion_covariance_is_that_of_the_products() -> None:
    """cov(k) of thermal.py eq. (3) against the products of 400 000 drawn inputs (α shared by
    X and Y, its own for Z; T shared by Y and Z, its own for X): every entry within 5 standard
    errors of the sample covariance (normal inputs; the entries' standard errors from the
    sample, 5σ two-sided ≈ 6e-7 per entry, 9 entries → < 1e-5), and u(k) by hand for X."""
    stated = ScaleExpansion((23.0, 25.0, 25.0), (0.3, 0.5, 0.5), (0, 1, 1),
                            (11.5, 11.5, 8.0), (1.0, 1.0, 2.0), (0, 0, 1))
    cov = stated.cov_k()
    # by hand, X: (T − 20)² u²(α) + α² u²(T) + u²(α) u²(T), in ppm²
    assert cov[0, 0] * 1e12 == pytest.approx(9 * 1.0 + 11.5**2 * 0.09 + 0.09, rel=1e-12)
    rng = np.random.default_rng(7)
    n = 400_000
    alpha = np.column_stack([11.5 + rng.standard_normal(n), 8.0 + 2.0 * rng.standard_normal(n)])
    temp = np.column_stack([23.0 + 0.3 * rng.standard_normal(n),
                            25.0 + 0.5 * rng.standard_normal(n)])
    k = np.column_stack([alpha[:, 0] * (temp[:, 0] - 20), alpha[:, 0] * (temp[:, 1] - 20),
                         alpha[:, 1] * (temp[:, 1] - 20)]) * 1e-6
    np.testing.assert_allclose(stated.k(), k.mean(axis=0), atol=5 * k.std(axis=0).max()
                               / np.sqrt(n))
    sample = np.cov(k.T)
    kc = k - k.mean(axis=0)
    se = np.sqrt(np.einsum("ni,nj->ij", kc**2, kc**2) / n - sample**2) / np.sqrt(n)
    assert np.all(np.abs(cov - sample) < 5 * se), ((cov - sample) / se)


def test_point_variance_weight_is_the_inverse_of_the_summed_covariance() -> None:
    """with_point_variance keeps W' = D' − B'B'ᵀ factored; against the dense W (I + U W)⁻¹,
    which equals (W⁻¹ + U)⁻¹ for a regular W (hand algebra, Woodbury), including a point
    with no centring (var 0: unchanged)."""
    rng = np.random.default_rng(3)
    n, q = 6, 4
    A = rng.standard_normal((3 * n, 3 * n))
    full = A @ A.T + 30 * np.eye(3 * n)
    D = np.array([full[3 * i:3 * i + 3, 3 * i:3 * i + 3] for i in range(n)])
    B = 0.5 * rng.standard_normal((3 * n, q))
    W = -B @ B.T
    for i in range(n):
        W[3 * i:3 * i + 3, 3 * i:3 * i + 3] += D[i]
    var = rng.uniform(0.0, 0.1, n)
    var[2] = 0.0
    U = np.diag(np.repeat(var, 3))
    expected = np.linalg.inv(np.linalg.inv(W) + U)
    new = with_point_variance(PointInformation(D, B), var)
    dense = -new.B @ new.B.T
    for i in range(n):
        dense[3 * i:3 * i + 3, 3 * i:3 * i + 3] += new.D[i]
    np.testing.assert_allclose(dense, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


CENTRING_MM = 2e-3  # 2 µm per coordinate: an SMR's centring in its nest, ~5× a point's Type A u


def test_the_map_with_reflector_centring_follows_its_u_over_simulated_centring_errors() -> None:
    """Over DRAWS measurements of the 20 °C machine whose reflector sits off its nominal
    position by a centring error drawn per point (N(0, (2 µm)² I), the same for every station
    that measures the point), the map with the centring term (volmap map's
    ``_identify_two_step`` with ``centring``): the fit's χ² summed over the draws ~ χ²(Σ dof),
    and EXX, EYY, EZZ at the travel's end and EC0Y, found − true, against the reported
    covariance: Σ eᵀ C⁻¹ e ~ χ²(4·DRAWS) and per quantity Σ (e/u)² ~ χ²(DRAWS). Two-sided,
    α = 0.001/6 each. Planted by hand: the term left out of the points' weight (kept in the
    3×3 blocks), and u instead of u² added — each fails."""
    with threadpool_limits(1):
        _centring_draws()


def _centring_draws() -> None:
    rng = np.random.default_rng(20261223)
    p, t = _geometry()
    g = len(p) // len(OFFSETS)
    exact = np.concatenate([TRUTH.actual(p[j * g:(j + 1) * g], o) for j, o in enumerate(OFFSETS)])
    true = np.append(_true_ends(), TRUTH.squareness["EC0Y"])
    centring = np.full(len(p), CENTRING_MM)
    fit, dof, maha, marg = 0.0, 0, 0.0, np.zeros(4)
    for _ in range(DRAWS):
        actual = exact + CENTRING_MM * rng.standard_normal(exact.shape)
        m = _identify_two_step(_kin(), _measure(actual, p, t, rng), p, t, 2, "test",
                               None, centring)[0]
        fit += m.chi2
        dof += m.dof
        value, cov = _ends(m, ("EC0Y",))
        e = value - true
        maha += float(e @ np.linalg.solve(cov, e))
        marg += e**2 / np.diag(cov)
    a = 0.001 / 6
    lo, hi = chi2.ppf([a / 2, 1 - a / 2], dof)
    assert lo < fit < hi, (fit, dof, lo, hi)
    lo, hi = chi2.ppf([a / 2, 1 - a / 2], 4 * DRAWS)
    assert lo < maha < hi, (maha, lo, hi)
    lo, hi = chi2.ppf([a / 2, 1 - a / 2], DRAWS)
    assert np.all((lo < marg) & (marg < hi)), (marg, lo, hi)


# --------------------------------------------------------------------------- through volmap

THERMAL = "\n[thermal]\nexpansion_ppm_per_k = 11.5\nexpansion_u_ppm_per_k = 1.0\n"
MACHINE_TOML = VMC + THERMAL
CONDITIONS = """
[conditions]
machine_temperature_c = { X = 23.0, Y = 23.4, Z = 22.6 }
machine_temperature_u_c = 0.2
"""
TRACKER = """
[tracker]
mpe_um = 1.0
mpe_ppm = 1.5
"""
SAMPLES, JITTER_MM = 10, 0.5e-4


def _plan(p: np.ndarray) -> str:
    grid = ", ".join(f"[{x:g}, {y:g}, {z:g}]" for x, y, z in p[: len(p) // len(OFFSETS)])
    offsets = "".join(f'\n[[offsets]]\nname = "T{j + 1}"\nt = [{o[0]}, {o[1]}, {o[2]}]\n'
                      + ("centring_u_um = 0.5\n" if j == 0 else "")
                      for j, o in enumerate(OFFSETS))
    return (f'machine = "machine.toml"\n\n[grid]\npattern = "list"\npoints = [{grid}]\n'
            f"{offsets}\n[measure]\nsamples = {SAMPLES}\nsigma_offset_mm = 0.0001\n"
            f"sigma_ppm = 0.15\n{TRACKER}{CONDITIONS}")


@pytest.fixture(scope="module")
def mapped(tmp_path_factory) -> dict:
    """A session of the machine tool at 23.0/23.4/22.6 °C (true α 11.5 ppm/K: the stated
    values are the truth here), built from journal records of simulated readings (10 samples
    with a 0.05 µm jitter each), solved, mapped, reported; and its readings as a CSV mapped
    without the plan (no correction)."""
    import json

    from app.session import build_session
    from procedures.plan import load_plan
    from tests.test_run import volmap

    folder = tmp_path_factory.mktemp("budget")
    rng = np.random.default_rng(11)
    p, t = _geometry()
    (folder / "machine.toml").write_text(MACHINE_TOML, encoding="utf-8")
    (folder / "plan.toml").write_text(_plan(p), encoding="utf-8")
    plan = load_plan(folder / "plan.toml")  # the plan is valid as written
    k = STATED.k()
    moved = np.asarray(REF) + (1.0 + k) * (p - np.asarray(REF))
    g = len(p) // len(OFFSETS)
    actual = np.concatenate([TRUTH.actual(moved[j * g:(j + 1) * g], o)
                             for j, o in enumerate(OFFSETS)])
    ids = [f"P{i:03d}@T{i // g + 1}" for i in range(len(p))]
    sim = _build("budget-e2e", {**SIGMA, "relative": True, "noise": 1.0}, ids,
                 np.zeros(len(p), int), p, p + t, actual, STATIONS,
                 rng.uniform(150.0, 450.0, len(STATIONS)), rng)
    std = JITTER_MM * np.sqrt(chi2.rvs(SAMPLES - 1, size=len(sim.distance), random_state=rng)
                              / (SAMPLES - 1))
    records = [{"type": "start", "distance": "relative"}]
    for j, (i, s) in enumerate(zip(sim.obs_point, sim.obs_segment, strict=True)):
        station = sim.station_ids[sim.segment_station[s]]
        records.append({"type": "reading", "key": f"{station}:{ids[i]}", "station": station,
                        "segment": sim.segment_ids[s], "point": ids[i],
                        **dict(zip("xyz", p[i].tolist(), strict=True)),
                        **dict(zip(("tx", "ty", "tz"), t[i].tolist(), strict=True)),
                        "distance": float(sim.distance[j]), "std": float(std[j]),
                        "samples": SAMPLES})
    session = folder / "session.h5"
    build_session(records, session, MACHINE_TOML, (folder / "plan.toml").read_text())
    assert volmap("solve", session) == 0
    assert volmap("map", session, "--degree", "2", "--out", folder / "map") == 0
    assert volmap("report", session, "-o", folder / "report.html") == 0
    assert volmap("export", session, "--format", "csv", "-o", folder / "readings.csv") == 0
    assert volmap("map", folder / "readings.csv", "--machine", folder / "machine.toml",
                  "--degree", "2", "--out", folder / "plain") == 0
    return {"folder": folder, "plan": plan, "std": std,
            "summary": json.loads((folder / "map" / "summary.json").read_text()),
            "plain": json.loads((folder / "plain" / "summary.json").read_text()),
            "report": (folder / "report.html").read_text(encoding="utf-8")}


def _component_at_end(folder, name: str) -> tuple[float, float]:
    """value and u of component ``name`` at the end of its axis' travel far from the
    reference, from components.csv."""
    import csv

    a = name[2]
    q = TRAVEL[a][1] if REF[AXES.index(a)] < sum(TRAVEL[a]) / 2 else TRAVEL[a][0]
    with open(folder / "components.csv", encoding="utf-8") as f:
        for row in csv.DictReader(line for line in f if not line.startswith("#")):
            if row["component"] == name and row["position"] and \
                    abs(float(row["position"]) - q) < 1e-6:
                return float(row["value"]), float(row["u"])
    raise AssertionError(f"{name} at {q} not in {folder}")


def test_volmap_map_corrects_to_20c_and_states_it(mapped) -> None:
    """summary.json's ``thermal``: the correction −α(T − 20) per axis and u(k) by hand; the
    corrected EXX, EYY, EZZ at the travel's end equal the 20 °C truth within their u (|z| <
    3.48, two-sided 0.1 %/3), while the map of the same readings without the plan (no
    correction) is off by the expansion (> 5 u)."""
    thermal = mapped["summary"]["thermal"]
    assert thermal["corrected"] and thermal["propagated"]
    for i, a in enumerate(AXES):
        dt = STATED.temperature_c[i] - 20.0
        assert thermal["correction_ppm"][a] == pytest.approx(-11.5 * dt, rel=1e-12)
        assert thermal["u_ppm"][a] == pytest.approx(
            np.sqrt(dt**2 * 1.0 + 11.5**2 * 0.04 + 0.04), rel=1e-9)
    assert thermal["volumetric_u_max_mm"] > 1e-3  # several µm: the term matters here
    for name, true in zip(("EXX", "EYY", "EZZ"), _true_ends(), strict=True):
        v, u = _component_at_end(mapped["folder"] / "map", name)
        assert abs(v - true) < 3.48 * u, (name, v, true, u)
        v0, u0 = _component_at_end(mapped["folder"] / "plain", name)
        assert abs(v0 - true) > 5 * u0, (name, v0, true, u0)
    assert "thermal" not in mapped["plain"]


def test_the_thermal_share_is_stated_at_the_verdicts_max_too(mapped) -> None:
    """Review 2, finding 29: the thermal row's regional maximum (norm of the per-axis u,
    anywhere) may exceed the verdict's u (one place, one direction); the row also gives the
    share in the verdict's own figure, which cannot exceed it (variances add: nᵀC_thermal n ≤
    nᵀC n) nor the regional maximum (nᵀC n ≤ trace C), and whose total is the verdict's u."""
    from app.errormap.io import read_model
    from reports.data import measured_region, verdict
    from tests.test_traceability import visible

    thermal = mapped["summary"]["thermal"]
    at = thermal["verdict_max"]
    assert 0 < at["u_thermal_mm"] <= at["u_mm"] and at["u_thermal_mm"] <= \
        thermal["volumetric_u_max_mm"] * (1 + 1e-9)
    model, data = read_model(mapped["folder"] / "map" / "model.json")
    check = verdict(model, mapped["summary"], {"volumetric_max_um": 1000.0},
                    (data.get("kinematics") or {}).get("pitch"), measured_region(model, data))
    # the map's u there is the verdict's, lack of fit included (finding 11)
    assert check["checks"][0]["u"] == pytest.approx(at["u_mm"] * 1e3, rel=1e-6)
    said = (f"at the verdict's volumetric max ({', '.join(f'{v:g}' for v in at['at_mm'])} mm, in "
            f"the error's direction) {at['u_thermal_mm'] * 1e3:.2f} µm of the map's u there, "
            f"{at['u_mm'] * 1e3:.2f} µm")
    assert said in visible(mapped["report"])


def test_summary_and_report_list_every_term(mapped) -> None:
    from tests.test_traceability import visible

    c = mapped["summary"]["uncertainty_contents"]
    names = [i["name"] for i in c["included"]]
    assert names[-2:] == ["machine temperature", "reflector centring"], names
    out = [i["name"] for i in c["not_included"]]
    assert "machine temperature" not in out and "reflector" not in out
    assert {"thermal drift and gradients", "reflector offset"} <= set(out), out
    assert [i["name"] for i in c["compared"]] == ["tracker MPE", "sample jitter"]
    assert mapped["summary"]["centring"]["propagated"] is True
    mpe = mapped["summary"]["tracker_mpe"]
    # rectangular over ±MPE: u = MPE/√3 (GUM 4.3.7), at the longest reading
    longest = mpe["longest_range_mm"]
    assert mpe["u_um_at_longest"] == pytest.approx((1.0 + 1.5 * longest * 1e-3) / np.sqrt(3))
    assert mpe["included"] is False
    text = visible(mapped["report"])
    scope = text[text.index("What the uncertainty contains"):]
    assert "included machine temperature Type B (GUM 4.3): the map is corrected to 20 °C" in scope
    assert "included reflector centring" in scope
    assert "compared, not in u tracker MPE compared, not added" in scope
    assert "NOT included tracker MPE" not in scope
    temperature = text[text.index("Temperature Reference"):text.index("What the uncertainty")]
    assert ("Machine scale temperatures (the plan's [conditions]): X 23.00, Y 23.40, Z 22.60 °C"
            in temperature), temperature
    assert "(u 0.20 K)" in temperature
    assert "The error map is corrected to 20 °C" in temperature
    assert "no thermal expansion correction" not in temperature
    plain = [i["name"] for i in mapped["plain"]["uncertainty_contents"]["not_included"]]
    assert "machine temperature" in plain and "reflector" in plain


def test_the_pooled_sample_spread_is_the_simulated_jitter(mapped) -> None:
    """The readings' std (10 samples, jitter 0.05 µm): pooled s_p² · dof / s² ~ χ²(dof),
    two-sided 0.1 %."""
    spread = mapped["summary"]["sample_spread"]
    dof = spread["dof"]
    assert dof == len(mapped["std"]) * (SAMPLES - 1)
    lo, hi = chi2.ppf([0.0005, 0.9995], dof)
    assert lo < spread["pooled_std_mm"] ** 2 * dof / JITTER_MM**2 < hi




@pytest.mark.parametrize("machine_extra, plan_extra, phrase", [
    ("", CONDITIONS, "conditions.machine_temperature_c: the correction to 20 °C also needs the "
     "scales' expansion coefficient: the machine file machine.toml has no [thermal]"),
    (THERMAL, "\n[conditions]\nmachine_temperature_c = 23.0\n",
     "conditions.machine_temperature_u_c: missing: conditions.machine_temperature_c needs its "
     "standard uncertainty"),
    (THERMAL, "\n[conditions]\nmachine_temperature_c = 296.15\nmachine_temperature_u_c = 0.2\n",
     "conditions.machine_temperature_c: must be at most 60 (not a plausible machine temperature "
     "in °C)"),
    (THERMAL, "\n[conditions]\nmachine_temperature_c = 23.0\nmachine_temperature_u_c = "
     "{ X = 0.1, Y = 0.1, Z = 0.1 }\n", "machine_temperature_u_c: is per axis but"),
    (THERMAL, "\n[conditions]\nmachine_temperature_c = { X = 23.0, Y = 23.1 }\n"
     "machine_temperature_u_c = 0.2\n", "conditions.machine_temperature_c.Z: missing"),
    (THERMAL, "\n[conditions]\nmachine_temperature_u_c = 0.2\n",
     "conditions.machine_temperature_u_c: given without conditions.machine_temperature_c"),
    ("\n[thermal]\nexpansion_ppm_per_k = 1.15e-5\n", "",
     "thermal.expansion_u_ppm_per_k: missing"),
    ("\n[thermal]\nexpansion_ppm_per_k = 11.5\nexpansion_u_ppm_per_k = -1\n", "",
     "thermal.expansion_u_ppm_per_k: must be at least 0"),
    ("", '\n[tracker]\nmpe_um = "2"\n', "tracker.mpe_um: must be a number"),
])
def test_bad_budget_inputs_are_refused_in_one_line(tmp_path, capsys, machine_extra: str,
                                                   plan_extra: str, phrase: str) -> None:
    from tests.test_run import plan_text, volmap, write_plan

    plan = write_plan(tmp_path)
    machine = tmp_path / "machine.toml"
    machine.write_text(machine.read_text() + machine_extra, encoding="utf-8")
    plan.write_text(plan_text() + plan_extra, encoding="utf-8")
    assert volmap("plan", "check", plan) == 2
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("volmap: error:") and phrase in lines[0], err
    assert ", line " in lines[0] and "Traceback" not in out + err


def test_centring_is_read_per_offset(tmp_path) -> None:
    from procedures.plan import load_plan
    from tests.test_run import plan_text, write_plan

    plan = write_plan(tmp_path)
    plan.write_text(plan_text().replace("t = [0.0, 0.0, -100.0]\n",
                                        "t = [0.0, 0.0, -100.0]\ncentring_u_um = 2.5\n"))
    assert load_plan(plan).offsets[0].centring_u_um == 2.5


def test_the_direct_map_is_corrected_too(mapped) -> None:
    """``volmap map --direct`` of the same session: the expansion shift goes onto the nominal
    positions (app/cli/map.py ``_identify_direct``), so EXX, EYY, EZZ at the travel's end match
    the 20 °C truth within their u (|z| < 3.48, 0.1 %/3); the centring is stated, not
    propagated, and says why."""
    import json

    from tests.test_run import volmap

    folder = mapped["folder"]
    assert volmap("map", folder / "session.h5", "--direct", "--degree", "2", "--force",
                  "--out", folder / "direct") == 0
    summary = json.loads((folder / "direct" / "summary.json").read_text())
    assert summary["thermal"]["propagated"] is True
    assert "--direct" in summary["centring"]["method"]
    assert summary["centring"]["propagated"] is False
    for name, true in zip(("EXX", "EYY", "EZZ"), _true_ends(), strict=True):
        v, u = _component_at_end(folder / "direct", name)
        assert abs(v - true) < 3.48 * u, (name, v, true, u)
