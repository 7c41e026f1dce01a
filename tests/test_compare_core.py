"""``compare_maps`` (reports/compare.py) against its rules written out by hand on two maps of
known parameters and covariance: d = θ_B − θ_A over the common machine parameters, C = C_A +
C_B, the global χ² at α/2, each component's χ² at the Šidák level 1 − (1 − α/2)^(1/m), the words,
the exit status, u_comb = √(u_A² + u_B²) and the volumetric numbers. The expectations use
numpy/scipy only (no reports.decision), and a change is planted where the answer is known. Fast,
so that mutation testing runs it for every mutant of compare.py (docs/testing.md); the rates are
measured in test_compare_rate.py."""

from __future__ import annotations

import dataclasses

import helpers_maps
import numpy as np
import pytest
from helpers_maps import Maps, source
from scipy.stats import chi2

from app.errormap.model import FRAME
from drivers.sim.machine_model import ErrorModel
from reports.compare import compare_maps, exit_status

ALPHA = 0.01


@pytest.fixture(scope="module")
def maps() -> Maps:
    return Maps(ErrorModel.default())


def common(m) -> list[int]:
    return [j for j, p in enumerate(m.params) if p.name not in FRAME]


def hand_global(a, b) -> tuple[float, int]:
    """T = dᵀ (C_A + C_B)⁻¹ d over the machine parameters (full rank here), dof."""
    j = common(a)
    d = b.coef[j] - a.coef[j]
    C = a.cov[np.ix_(j, j)] + b.cov[np.ix_(j, j)]
    return float(d @ np.linalg.solve(C, d)), len(j)


def hand_component(a, b, name) -> float:
    j = [i for i, p in enumerate(a.params) if p.name == name]
    d = b.coef[j] - a.coef[j]
    return float(chi2.sf(d @ np.linalg.solve(a.cov[np.ix_(j, j)] + b.cov[np.ix_(j, j)], d),
                         len(j)))


def with_change(m, name: str, delta: float):
    """m with every parameter of ``name`` moved by delta (rad or mm)."""
    coef = m.coef.copy()
    coef[[i for i, p in enumerate(m.params) if p.name == name]] += delta
    return dataclasses.replace(m, coef=coef)


def test_unchanged_pair_by_hand(maps) -> None:
    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    r = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)
    t, dof = hand_global(a, b)
    g = r["global_test"]
    assert g["statistic"] == pytest.approx(t, rel=1e-6) and g["dof"] == dof
    assert g["p_value"] == pytest.approx(chi2.sf(t, dof), rel=1e-6)
    assert g["level"] == ALPHA / 2 and g["parameters"] == dof
    assert g["rejected"] == (chi2.sf(t, dof) < ALPHA / 2)
    names = list(dict.fromkeys(a.params[j].name for j in common(a)))
    m = len(names)
    assert r["attribution"]["components_tested"] == m == 21  # 18 components + 3 squareness
    level = 1 - (1 - ALPHA / 2) ** (1 / m)
    assert r["attribution"]["level_each"] == pytest.approx(level, rel=1e-12)
    entries = r["components"] | r["squareness"]
    for name in names:
        p = hand_component(a, b, name)
        assert entries[name]["p_value"] == pytest.approx(p, rel=1e-6), name
        assert entries[name]["changed"] == (p < level)
        assert entries[name]["comparable"] is True
    assert r["changed"] == [n for n in names if hand_component(a, b, n) < level]
    # this draw: nothing named, global p not below α/2 (so the words are "unchanged")
    assert r["changed"] == [] and not g["rejected"]
    assert r["verdict"] == "unchanged" and r["exit_status"] == 0


def test_u_comb_is_the_root_sum_of_squares(maps) -> None:
    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    r = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)
    for s in ("EC0Y", "EB0Z", "EA0Z"):
        ia = next(i for i, p in enumerate(a.params) if p.name == s)
        ua, ub = np.sqrt(a.cov[ia, ia]), np.sqrt(b.cov[ia, ia])
        e = r["squareness"][s]
        assert e["u_comb"] == pytest.approx(np.hypot(ua, ub) * 1e6, rel=1e-9)
        assert e["change"] == pytest.approx((b.coef[ia] - a.coef[ia]) * 1e6, rel=1e-9)
        assert e["a"] == pytest.approx(a.coef[ia] * 1e6, rel=1e-9)
        assert e["ratio"] == pytest.approx(abs(e["change"]) / e["u_comb"], rel=1e-9)
    # a component: at its largest change, u_comb = √(u_A² + u_B²) of the two curves there
    e = r["components"]["EXX"]
    q = np.array([e["at_mm"]])
    (va, ua), (vb, ub) = a.component("EXX", q), b.component("EXX", q)
    assert e["u_comb_at_max"] == pytest.approx(float(np.hypot(ua, ub)[0]) * 1e3, rel=1e-9)
    assert e["max_abs_change"] == pytest.approx(abs(float(vb[0] - va[0])) * 1e3, rel=1e-9)
    travel = np.linspace(*maps.kin.travel["X"], 51)
    assert e["max_abs_change"] == pytest.approx(
        np.abs(b.component("EXX", travel)[0] - a.component("EXX", travel)[0]).max() * 1e3,
        rel=1e-9)


def hand_direction(r) -> str:
    """helpers_maps.hand_direction at this file's α."""
    return helpers_maps.hand_direction(r, ALPHA)


@pytest.mark.parametrize("sign", [+1, -1])
def test_a_planted_squareness_change_is_named_with_its_direction(maps, sign) -> None:
    """EC0Y moved by 10 combined u away from zero or towards it: named, its size larger /
    smaller by its own test; the verdict by the volumetric figures (here: the RMS grew by
    4.7 u_comb with EC0Y, and fell by 1.3 u_comb without it, while the max — where EC0Y has no
    lever arm — stayed)."""
    a = maps.draw(ErrorModel.default())
    b0 = maps.draw(ErrorModel.default())
    i = next(k for k, p in enumerate(a.params) if p.name == "EC0Y")
    u = np.sqrt(a.cov[i, i] + b0.cov[i, i])
    size = abs(a.coef[i])
    assert size > 20 * u  # the default machine's EC0Y is far from zero
    b = dataclasses.replace(b0, coef=b0.coef.copy())
    b.coef[i] = a.coef[i] + sign * np.sign(a.coef[i]) * 10 * u
    r = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)
    assert r["changed"] == ["EC0Y"]
    e = r["squareness"]["EC0Y"]
    assert e["size_z"] == pytest.approx(10.0 * sign, rel=1e-6)  # |a|, |b| far from 0: linear
    assert e["size_direction"] == ("larger" if sign > 0 else "smaller")
    assert r["worse"] == (["EC0Y"] if sign > 0 else [])
    assert r["improved"] == ([] if sign > 0 else ["EC0Y"])
    assert r["verdict"] == hand_direction(r)
    assert r["verdict"] == ("changed: worse" if sign > 0 else
                            "changed (size not significantly different)")
    assert r["exit_status"] == (1 if sign > 0 else 0)
    assert r["squareness"]["EC0Y"]["p_value"] == pytest.approx(chi2.sf(100.0 * (
        (b.coef[i] - a.coef[i]) / (10 * u)) ** 2, 1), rel=1e-6)


def test_a_global_change_without_a_named_component_goes_by_the_volumetric_tests(maps) -> None:
    """Many small changes, none beyond the Šidák level alone, the global test rejecting (both
    decided here by hand): the words follow the tests of the volumetric max and RMS (by hand),
    and either order gives the opposite call when one is significant."""
    a = maps.draw(ErrorModel.default())
    b0 = maps.draw(ErrorModel.default())
    j = common(a)
    C = a.cov[np.ix_(j, j)] + b0.cov[np.ix_(j, j)]
    w, V = np.linalg.eigh(C)
    names = list(dict.fromkeys(a.params[k].name for k in j))
    level = 1 - (1 - ALPHA / 2) ** (1 / len(names))
    seen = set()
    for seed in range(200):  # d = C^½ z, z = ±1.5 along C's axes: T = 2.25 · dof
        z = 1.5 * np.sign(np.random.default_rng(seed).standard_normal(len(w)))
        b = dataclasses.replace(b0, coef=b0.coef.copy())
        b.coef[j] = a.coef[j] + V @ (np.sqrt(w) * z)
        t, dof = hand_global(a, b)
        if chi2.sf(t, dof) >= ALPHA / 2 or min(hand_component(a, b, n) for n in names) < level:
            continue
        for first, second in ((a, b), (b, a)):  # the same test statistics, either order
            r = compare_maps(source(first, "A"), source(second, "B"), alpha=ALPHA)
            assert r["global_test"]["rejected"] and r["changed"] == []
            expect = hand_direction(r)
            assert r["verdict"] == expect
            assert r["exit_status"] == (1 if expect == "changed: worse" else 0)
            seen.add(expect)
        if len(seen) == 3:
            break
    assert seen == {"changed: improved", "changed: worse",
                    "changed (size not significantly different)"}, seen


def test_the_size_u_of_a_component_is_its_spread(maps) -> None:
    """The u of a component's size (RMS over the travel) against its spread over 400 maps of
    the same machine: (n − 1) s² / u² ~ χ²(n − 1), two-sided at 0.1 % / 3 (3 components,
    Bonferroni); and the size test's z of two such maps is N(0, 1)."""
    from scipy.stats import chi2 as chi2_dist

    draws = [maps.draw(ErrorModel.default()) for _ in range(400)]
    ref = compare_maps(source(draws[0], "A"), source(draws[1], "B"), alpha=ALPHA)
    n = len(draws)
    lo, hi = chi2_dist.ppf(0.001 / 6, n - 1) / (n - 1), chi2_dist.isf(0.001 / 6, n - 1) / (n - 1)
    q = {a: np.linspace(*maps.kin.travel[a], 51) for a in "XYZ"}
    for name in ("EXX", "EYZ", "EBX"):
        f = 1e3 if name[1] in "XYZ" else 1e6
        sizes = [np.sqrt(np.mean(m.component(name, q[name[2]])[0] ** 2)) * f for m in draws]
        u = ref["components"][name]["u_size_a"]
        ratio = np.var(sizes, ddof=1) / u**2
        print(f"\n{name}: size {np.mean(sizes):.3f}, s/u = {np.sqrt(ratio):.3f}")
        assert lo < ratio < hi, (name, ratio, lo, hi)


def test_volumetric_numbers_by_hand(maps) -> None:
    """The verdict's figures (max and RMS at tool offset 0 over the region both maps measured,
    edges included) against an independent dense evaluation of the model, the whole grid's
    max and the change at the grid nodes exactly."""
    a = maps.draw(ErrorModel.default())
    b = with_change(a, "EXX", 5e-3)  # 5 µm more positioning error of X
    r = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)
    from reports.data import grid_nodes

    v = r["volumetric"]
    region = v["region_mm"]
    axes = [region[x] for x in ("X", "Y", "Z")]
    # dense evaluation, independent of app.errormap.volumetric: 41 samples per axis with the
    # bounds for the max, 40 cell centres per axis (midpoint rule) for the volume RMS
    edges = np.meshgrid(*[np.linspace(lo, hi, 41) for lo, hi in axes], indexing="ij")
    cells = np.meshgrid(*[lo + (np.arange(40) + 0.5) * (hi - lo) / 40 for lo, hi in axes],
                        indexing="ij")
    dense = np.column_stack([g.ravel() for g in edges])
    mid = np.column_stack([g.ravel() for g in cells])
    for m, key in ((a, "a"), (b, "b")):
        mag = np.linalg.norm(m.error(dense), axis=1) * 1e3
        # a refined maximum is never below a sample and, for a smooth map sampled at 1/40 of
        # the span, within 1 % above the best sample
        assert mag.max() - 1e-9 <= v[f"grid_max_{key}"] <= mag.max() * 1.01
        rms = np.sqrt(np.mean(np.linalg.norm(m.error(mid), axis=1) ** 2)) * 1e3
        # the 40-cell midpoint rule here is good to ~1e-4 on this cubic map, the code's
        # 2-point Gauss-Legendre between the nodes to better (the trapezoid rule on the nodes
        # it replaced was 1.0 % and 2.1 % off here)
        assert v[f"grid_rms_{key}"] == pytest.approx(rms, rel=1e-3)
    nodes = grid_nodes(a, {})
    ea, eb = a.error(nodes), b.error(nodes)
    ga, gb = np.linalg.norm(ea, axis=1) * 1e3, np.linalg.norm(eb, axis=1) * 1e3
    assert v["whole_grid_max_a"] == pytest.approx(ga.max(), rel=1e-12)
    assert v["whole_grid_max_b"] == pytest.approx(gb.max(), rel=1e-12)
    inner = np.all([(nodes[:, i] >= lo - 1e-6) & (nodes[:, i] <= hi + 1e-6)
                    for i, (lo, hi) in enumerate(axes)], axis=0)
    assert v["change_max"] == pytest.approx(np.linalg.norm(eb - ea, axis=1)[inner].max() * 1e3,
                                            rel=1e-12)
    assert v["change_of_max"] == pytest.approx(v["grid_max_b"] - v["grid_max_a"], abs=1e-12)
    assert len(nodes) > 8 and v["unit"] == "µm"


@pytest.mark.parametrize("verdict, beyond, size, status", [
    ("changed: worse", [], "smaller", 1),
    ("changed: improved", ["EXX"], "larger", 1),    # grew beyond its tolerance
    ("changed: improved", ["EXX"], "smaller", 0),   # shrank beyond its tolerance
    # beyond its tolerance, its size not significantly different (a shape change): a failure
    ("changed (size not significantly different)", ["EXX"], "not significant", 1),
    ("changed (size not significantly different)", [], "larger", 0),
    ("unchanged", [], "smaller", 0),
])
def test_exit_status_rule(verdict, beyond, size, status) -> None:
    entries = {"EXX": {"size_a": 1.0, "size_b": 0.5, "size_direction": size}}
    result = {"verdict": verdict, "beyond_tolerance": beyond, "components": entries,
              "squareness": {}}
    assert exit_status(result) == status


def test_a_component_not_determined_in_one_map_is_left_out(maps) -> None:
    """EXX not determined in B (model.json's not_determined): its parameters leave d and the
    dof, it is reported not comparable with the reason, and a change planted in it is not
    seen; the other components are tested as before."""
    a = maps.draw(ErrorModel.default())
    b = with_change(maps.draw(ErrorModel.default()), "EXX", 1e-3)  # far beyond its u
    sb = dataclasses.replace(source(b, "B"), not_determined={"EXX": "below the noise"})
    r = compare_maps(source(a, "A"), sb, alpha=ALPHA)
    j = [k for k in common(a) if a.params[k].name != "EXX"]
    d = b.coef[j] - a.coef[j]
    t = float(d @ np.linalg.solve(a.cov[np.ix_(j, j)] + b.cov[np.ix_(j, j)], d))
    assert r["global_test"]["dof"] == len(j) == len(common(a)) - 3  # EXX: P1..P3
    assert r["global_test"]["statistic"] == pytest.approx(t, rel=1e-6)
    assert r["attribution"]["components_tested"] == 20
    assert "EXX" not in r["changed"] and "EXX" in r["not_comparable"]
    e = r["components"]["EXX"]
    assert e["comparable"] is False and e["note"] == "not determined in B"
    assert r["left_out"]["EXX"] == "not determined in B"


def test_nothing_in_common_is_refused_naming_both_maps(maps) -> None:
    from app.errormap.model import COMPONENTS, SQUARENESS
    from reports.data import ReportError

    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    gone = {n: "test" for n in (*COMPONENTS, *SQUARENESS)}
    sb = dataclasses.replace(source(b, "later.json"), not_determined=gone)
    with pytest.raises(ReportError) as info:
        compare_maps(source(a, "earlier.json"), sb)
    assert str(info.value) == ("nothing to compare: earlier.json and later.json share no "
                               "parameter both determine")


def test_tolerances_given_are_applied_by_iso14253(maps) -> None:
    """An explicit tolerance table (a machine file's) replaces the maps' own: the EXX decision
    is ISO 14253-1 with U = 2 u_comb at the largest change, by hand."""
    a = maps.draw(ErrorModel.default())
    b = with_change(maps.draw(ErrorModel.default()), "EXX", 2e-6)
    sa = dataclasses.replace(source(a, "A"), tolerances={"EXX_um": 1000.0})
    r = compare_maps(sa, source(b, "B"), alpha=ALPHA, tolerances={"EXX_um": 0.5})
    assert r["tolerances"] == {"EXX_um": 0.5}
    e = r["components"]["EXX"]
    assert e["tolerance"] == 0.5 and e["tolerance_key"] == "EXX_um"
    change, U = e["max_abs_change"], 2 * e["u_comb_at_max"]
    expect = ("within tolerance" if change + U <= 0.5 else
              "beyond tolerance" if change - U > 0.5 else "undecided")
    assert e["tolerance_decision"] == expect
    assert r["beyond_tolerance"] == (["EXX"] if expect == "beyond tolerance" else [])
    # without the explicit table, A's own applies
    assert compare_maps(sa, source(b, "B"))["components"]["EXX"]["tolerance"] == 1000.0


@pytest.mark.parametrize("p, rejected", [(0.0045, True), (0.0055, False)])
def test_global_test_at_alpha_over_2_from_both_sides(maps, p, rejected) -> None:
    """d placed so that the global p is just below / just above α/2 = 0.005 (α = 1 %)."""
    a = maps.draw(ErrorModel.default())
    b = maps.draw(ErrorModel.default())
    j = common(a)
    C = a.cov[np.ix_(j, j)] + b.cov[np.ix_(j, j)]
    w, V = np.linalg.eigh(C)
    z = np.ones(len(w)) / np.sqrt(len(w)) * np.sqrt(chi2.isf(p, len(w)))  # |z|² = T
    b = dataclasses.replace(b, coef=b.coef.copy())
    b.coef[j] = a.coef[j] + V @ (np.sqrt(w) * z)
    g = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)["global_test"]
    assert g["p_value"] == pytest.approx(p, rel=1e-6)
    assert g["rejected"] is rejected


@pytest.mark.parametrize("factor, named", [(0.9, True), (1.1, False)])
def test_a_component_is_named_at_the_sidak_level_from_both_sides(maps, factor, named) -> None:
    """EC0Y alone changed so that its own p is 0.9 / 1.1 × 1 − (1 − α/2)^(1/21)."""
    a = maps.draw(ErrorModel.default())
    b = dataclasses.replace(a, coef=a.coef.copy(), cov=maps.draw(ErrorModel.default()).cov)
    i = next(k for k, p in enumerate(a.params) if p.name == "EC0Y")
    level = 1 - (1 - ALPHA / 2) ** (1 / 21)
    b.coef[i] += np.sqrt(a.cov[i, i] + b.cov[i, i]) * np.sqrt(chi2.isf(factor * level, 1))
    r = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)
    assert r["squareness"]["EC0Y"]["p_value"] == pytest.approx(factor * level, rel=1e-6)
    assert (r["changed"] == ["EC0Y"]) is named
    assert r["changed"] in ([], ["EC0Y"])


@pytest.mark.parametrize("name, unit, f", [("EXX", "µm", 1e3), ("EBX", "µrad", 1e6)])
def test_curves_and_sizes_by_hand(maps, name, unit, f) -> None:
    """The plotted change curve (the report draws it with ±2 u_comb) and the sizes of A and B:
    over the travel (no measured range stated) at 51 positions, in display units."""
    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    r = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)
    q = np.linspace(*maps.kin.travel[name[2]], 51)
    (va, ua), (vb, ub) = a.component(name, q), b.component(name, q)
    c = r["_curves"][name]
    assert c["unit"] == unit
    np.testing.assert_allclose(c["q"], q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c["d"], (vb - va) * f, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c["u"], np.hypot(ua, ub) * f, rtol=1e-12, atol=1e-15)
    e = r["components"][name]
    assert e["unit"] == unit
    assert e["range_a"] == pytest.approx((va.max() - va.min()) * f, rel=1e-12)
    assert e["range_b"] == pytest.approx((vb.max() - vb.min()) * f, rel=1e-12)
    assert e["size_a"] == pytest.approx(np.sqrt(np.mean(va**2)) * f, rel=1e-12)
    assert e["size_b"] == pytest.approx(np.sqrt(np.mean(vb**2)) * f, rel=1e-12)
    assert e["at_mm"] == q[np.argmax(np.abs(vb - va))]


def test_squareness_entries_by_hand(maps) -> None:
    """Squareness: µrad, the values of A and B, their sizes, the ratio |change| / u_comb; its
    tolerance decided by ISO 14253-1 on |change| with U = 2 u_comb; one not determined in B is
    left out with the reason."""
    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    b = dataclasses.replace(b, coef=b.coef.copy())
    i = next(k for k, p in enumerate(a.params) if p.name == "EB0Z")
    u = np.hypot(np.sqrt(a.cov[i, i]), np.sqrt(b.cov[i, i])) * 1e6
    b.coef[i] = a.coef[i] + 3 * u * 1e-6  # 3 u_comb: U = 2 u_comb, so |change| − U = u_comb
    tol = {"EB0Z_urad": 0.5 * u, "EC0Y_urad": 1000.0}
    sb = dataclasses.replace(source(b, "B"), not_determined={"EA0Z": "no offset along Z"})
    r = compare_maps(source(a, "A"), sb, alpha=ALPHA, tolerances=tol)
    e = r["squareness"]["EB0Z"]
    assert e["unit"] == "µrad"
    assert e["a"] == pytest.approx(a.coef[i] * 1e6, rel=1e-12)
    assert e["b"] == pytest.approx(b.coef[i] * 1e6, rel=1e-12)
    assert e["size_a"] == pytest.approx(abs(a.coef[i]) * 1e6, rel=1e-12)
    assert e["size_b"] == pytest.approx(abs(b.coef[i]) * 1e6, rel=1e-12)
    assert e["ratio"] == pytest.approx(3.0, rel=1e-9)
    assert e["tolerance"] == 0.5 * u and e["tolerance_decision"] == "beyond tolerance"
    assert r["squareness"]["EC0Y"]["tolerance_decision"] == "within tolerance"
    gone = r["squareness"]["EA0Z"]
    assert gone["comparable"] is False and gone["note"] == "not determined in B"
    assert gone["ratio"] == pytest.approx(abs(gone["change"]) / gone["u_comb"], rel=1e-12)


def test_a_squareness_neither_map_has_has_no_ratio(maps) -> None:
    """A squareness without a parameter in either map (u_comb = 0): no ratio, not comparable."""
    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    keep = [k for k, p in enumerate(a.params) if p.name != "EA0Z"]
    a, b = (dataclasses.replace(m, params=[m.params[k] for k in keep], coef=m.coef[keep],
                                cov=m.cov[np.ix_(keep, keep)]) for m in (a, b))
    r = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)  # two maps (one is refused)
    e = r["squareness"]["EA0Z"]
    assert e["u_comb"] == 0.0 and e["change"] == 0.0 and e["ratio"] is None
    assert e["comparable"] is False and "EA0Z" in r["not_comparable"]


@pytest.mark.parametrize("factor, call", [(0.99, "not significant"), (1.01, "larger"),
                                          (-0.99, "not significant"), (-1.01, "smaller")])
def test_the_direction_test_at_z_alpha_over_4_from_both_sides(maps, factor, call) -> None:
    """A change placed at 0.99 / 1.01 × z_{1−α/4} u (scipy's quantile, α = 1 %: 2.807) either
    way; and compare states that critical value and applies it (the hand rule above)."""
    from scipy.stats import norm

    from reports.compare import direction

    k = norm.isf(ALPHA / 4)
    got, z, crit = direction(factor * k * 0.37, 0.37, ALPHA)
    assert (got, crit) == (call, pytest.approx(k, rel=1e-12))
    assert z == pytest.approx(factor * k, rel=1e-12)
    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    r = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)
    assert r["direction"]["critical_z"] == pytest.approx(k, rel=1e-12)
    assert r["direction"]["level_each_side"] == ALPHA / 4
    assert r["direction"]["rates"] == {"worse": ALPHA / 2, "improved": ALPHA / 2,
                                       "changed_at_most": 2 * ALPHA}
    assert r["verdict"] == hand_direction(r)


@pytest.mark.parametrize("max_z, rms_z, verdict, status", [
    (+10.0, -10.0, "changed: worse", 1),  # a local fault grew the max, a service shrank the RMS
    (-10.0, +10.0, "changed: worse", 1),  # the mirror: the RMS grew
    (-10.0, 0.0, "changed: improved", 0),  # one shrank, neither grew
    (0.0, -10.0, "changed: improved", 0)])
def test_a_pair_whose_max_and_rms_moved_apart_is_worse(maps, monkeypatch, max_z, rms_z,
                                                      verdict, status) -> None:
    """Review 5 C10: "improved" only when one figure shrank and NEITHER grew (README, docs/
    reports.md); a pair whose volumetric max grew while its RMS shrank is "changed: worse",
    exit 1. The figures of B are moved by ± 10 u_comb (far beyond z_{1−α/4} = 2.81) on an
    unchanged pair; the verdict is the hand rule's and the exit status the README's."""
    import reports.compare as compare

    real = compare._volumetric

    def moved(a, b) -> dict:
        v = real(a, b)
        v["grid_max_b"] += max_z * v["u_comb_of_max"]
        v["grid_rms_b"] += rms_z * v["u_comb_of_rms"]
        v["change_of_max"] = v["grid_max_b"] - v["grid_max_a"]
        v["change_of_rms"] = v["grid_rms_b"] - v["grid_rms_a"]
        return v

    monkeypatch.setattr(compare, "_volumetric", moved)
    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    r = compare_maps(source(a, "A"), source(b, "B"), alpha=ALPHA)
    assert hand_direction(r) == verdict
    assert r["verdict"] == verdict
    assert exit_status(r) == status


def test_the_headline_states_a_then_b_with_the_direction_z_by_hand(maps) -> None:
    """Review 5 C11: QA reads the headline; its figures must be A's then B's. B is A with EC0Y
    larger by 40 µrad (a pair made worse); the max and RMS of each map over the common region
    computed here with the verdict's own function on each map alone, z = (B − A) / √(u_A² + u_B²)
    by hand, and the line holds them in that order."""
    from reports.compare import _common_span, headline
    from reports.data import volumetric_with_u

    a = maps.draw(ErrorModel.default())
    b = with_change(a, "EC0Y", 40e-6)
    sa, sb = source(a, "A"), source(b, "B")
    r = compare_maps(sa, sb, alpha=ALPHA)
    assert r["verdict"] == "changed: worse"
    region = _common_span(sa, sb)
    va, vb = (volumetric_with_u(m, {}, region) for m in (a, b))
    assert vb["max_um"] > va["max_um"] + 1.0
    z_max = (vb["max_um"] - va["max_um"]) / np.hypot(va["u_max_um"], vb["u_max_um"])
    z_rms = (vb["rms_um"] - va["rms_um"]) / np.hypot(va["u_rms_um"], vb["u_rms_um"])
    line = headline(r)
    assert (f"volumetric max {va['max_um']:.2f} -> {vb['max_um']:.2f} µm (z = {z_max:.1f}), "
            f"RMS {va['rms_um']:.2f} -> {vb['rms_um']:.2f} µm (z = {z_rms:.1f})") in line, line
