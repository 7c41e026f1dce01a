"""Direct identification (app/errormap/direct.py) against independent truth: the two-step map
with the points' full weight, the Cramér-Rao bound from a finite-difference Jacobian, and a
simulated machine of known errors measured from layouts the two-step map cannot solve."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers_maps import OFFSETS4, STATIONS, TRAVEL, _geometry, _kin, bound, write_table
from scipy.stats import chi2

from app.adjustment import NetworkError, SolveOptions, adjust
from app.errormap.direct import identify_direct
from app.errormap.identify import identify
from app.errormap.information import point_information
from app.errormap.model import COMPONENTS, FRAME, SQUARENESS, design
from app.simulation import _build
from drivers.sim.machine_model import ErrorModel

OPTIONS = SolveOptions(sigma_offset=1e-4, sigma_ppm=0.15)
SIM = {"sigma_offset": 1e-4, "sigma_ppm": 0.15, "relative": True, "noise": 1.0}
FOUR = STATIONS[:4]


def quadratic_machine() -> ErrorModel:
    """ErrorModel.default() without its cubic EYY term (2 nm at most): a machine that a
    degree-2 model holds exactly, so that the truth is known in the model's parameters."""
    truth = ErrorModel.default()
    return ErrorModel(truth.tool_chain, truth.work_chain,
                      {**truth.components, "EYY": truth.components["EYY"][:2]},
                      truth.squareness, truth.reference)


def inside(axis: str) -> float:
    """A position 30 % into the travel (the reference is at an end, where a straightness of
    degree 2 is zero at both ends)."""
    lo, hi = TRAVEL[axis]
    return lo + 0.3 * (hi - lo)


def small_geometry(k: int = 3, offsets=OFFSETS4[:3]):
    axes = [np.linspace(lo + 50, hi - 50, k) for lo, hi in TRAVEL.values()]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    p = np.concatenate([grid] * len(offsets))
    t = np.concatenate([np.tile(o, (len(grid), 1)) for o in offsets])
    return p, t


def simulate(truth: ErrorModel, p, t, stations, rng, noise: float = 1.0):
    """Relative distances of every station to the true reflector positions (one segment per
    station, new dead paths per call)."""
    ids = [f"P{i:03d}" for i in range(len(p))]
    sim = _build("direct-test", SIM | {"noise": noise}, ids, np.zeros(len(p), int), p, p + t,
                 true_positions(truth, p, t), stations, rng.uniform(150.0, 450.0,
                                                                   len(stations)), rng)
    return sim.network()


_TRUE_POSITIONS: dict[tuple, np.ndarray] = {}


def true_positions(truth: ErrorModel, p, t) -> np.ndarray:
    """The machine's actual reflector positions at commanded p with offsets t (n, 3) mm, point
    by point (``truth.actual``), kept for the next draw of the same machine and geometry: a
    Monte Carlo study draws new noise, never a new machine (100 draws of test_direct_reject's
    rate: 9 of its 12.8 s of CPU were these 81 positions again). A copy each call."""
    p, t = np.asarray(p, float), np.asarray(t, float)
    key = (repr(truth), p.shape, p.tobytes(), t.shape, t.tobytes())
    if key not in _TRUE_POSITIONS:
        _TRUE_POSITIONS[key] = np.concatenate([truth.actual(p[i:i + 1], t[i])
                                               for i in range(len(p))])
    return _TRUE_POSITIONS[key].copy()


def occluded(net):
    """Every point seen from 3 of the 4 stations (point i hidden from station i mod 4)."""
    return net.subset(net.obs_station != net.obs_point % net.n_stations)


def scaled_machine(factor: float) -> ErrorModel:
    """ErrorModel.default() with every error times ``factor``."""
    truth = ErrorModel.default()
    return ErrorModel(truth.tool_chain, truth.work_chain,
                      {k: tuple(factor * c for c in v) for k, v in truth.components.items()},
                      {k: factor * v for k, v in truth.squareness.items()}, truth.reference)


@pytest.mark.parametrize(("factor", "within_u", "chi2_rel"), [(1.0, 0.01, 1e-5),
                                                               (0.0, 2e-4, 1e-7)])
def test_direct_agrees_with_two_step_full_weight(factor, within_u, chi2_rel) -> None:
    """Where every point is well determined (5 stations, 5×5×5 grid, 4 offsets) the direct map
    and the two-step map with the points' full weight are the same estimator to first order:
    the same parameters fixed, the same u (1e-3; measured 1.2e-5 relative), and
    χ²_direct = χ²_adjustment + χ²_fit with the same degrees of freedom. They differ at second
    order in the machine's errors (the two-step weight is taken at the free network's points):
    measured 1.0e-3 u for the default machine (≈ 30 µm errors), 2e-5 u for a perfect one."""
    truth = scaled_machine(factor)
    _, p, t = _geometry()
    rng = np.random.default_rng(1)
    net = simulate(truth, p, t, STATIONS, rng)
    res = adjust(net, OPTIONS)
    two = identify(_kin(truth), p, t, res.correction, res.cov_points, 3, point_information(res))
    d = identify_direct(_kin(truth), net, p, t, 3, OPTIONS)
    m = d.map
    assert d.covariance_scale == 1.0 == res.covariance_scale
    assert [q.label for q in two.params if q.name not in FRAME] == [q.label for q in m.params]
    assert set(two.fixed) == set(m.fixed)
    index = [j for j, q in enumerate(two.params) if q.name not in FRAME]
    u_two = np.sqrt(np.diag(two.cov))[index]
    u_direct = np.sqrt(np.diag(m.cov))
    assert np.max(np.abs(m.coef - two.coef[index]) / u_two) < within_u
    assert np.max(np.abs(u_direct / u_two - 1.0)) < 1e-3
    assert d.test.dof == res.test.dof + two.dof
    assert d.test.chi2 == pytest.approx(res.test.chi2 + two.chi2, rel=chi2_rel)
    assert d.iterations <= 6


def test_direct_with_angles_agrees_with_two_step() -> None:
    """Stations that observe hz and vt too (orientation unknowns): the same agreement."""
    from app.adjustment.model import ARCSEC

    truth = ErrorModel.default()
    p, t = small_geometry()
    ids = [f"P{i:03d}" for i in range(len(p))]
    actual = np.concatenate([truth.actual(p[i:i + 1], t[i]) for i in range(len(p))])
    rng = np.random.default_rng(4)
    sim = _build("direct-angles", SIM, ids, np.zeros(len(p), int), p, p + t, actual, STATIONS,
                 rng.uniform(150, 450, len(STATIONS)), rng,
                 orientations=rng.normal(0, 0.3, (len(STATIONS), 3)),
                 angle_stations=np.ones(len(STATIONS), bool), sigma_angle=ARCSEC)
    net = sim.network()
    options = SolveOptions(sigma_offset=1e-4, sigma_ppm=0.15, sigma_angle=1.0)
    res = adjust(net, options)
    two = identify(_kin(truth), p, t, res.correction, res.cov_points, 2, point_information(res))
    d = identify_direct(_kin(truth), net, p, t, 2, options)
    index = [j for j, q in enumerate(two.params) if q.name not in FRAME]
    u_two = np.sqrt(np.diag(two.cov))[index]
    assert np.max(np.abs(d.map.coef - two.coef[index]) / u_two) < 0.01  # measured 6e-4
    assert np.max(np.abs(np.sqrt(np.diag(d.map.cov)) / u_two - 1.0)) < 1e-3  # measured 1e-5
    assert d.test.dof == res.test.dof + two.dof
    assert d.test.chi2 == pytest.approx(res.test.chi2 + two.chi2, rel=1e-4)


@pytest.mark.parametrize("variant", ["absolute", "bspline"])
def test_direct_agrees_absolute_and_bspline(variant) -> None:
    """Absolute distances (no dead paths), and cubic B-splines on 2 spans with a 3×3×3 grid
    (the rank analysis fixes 33 functions the grid cannot resolve): the same parameters fixed
    as the two-step map's and the same estimates (measured 7e-4 and 1.3e-3 u)."""
    import dataclasses

    truth = ErrorModel.default()
    p, t = small_geometry()
    kin = _kin(truth)
    rng = np.random.default_rng(4)
    if variant == "absolute":
        ids = [f"P{i:03d}" for i in range(len(p))]
        actual = np.concatenate([truth.actual(p[i:i + 1], t[i]) for i in range(len(p))])
        net = _build("direct-absolute", SIM | {"relative": False}, ids, np.zeros(len(p), int),
                     p, p + t, actual, STATIONS, np.zeros(len(STATIONS)), rng).network()
    else:
        kin = dataclasses.replace(kin, basis="bspline", spans=2)
        net = simulate(truth, p, t, STATIONS, rng)
    res = adjust(net, OPTIONS)
    two = identify(kin, p, t, res.correction, res.cov_points, 2, point_information(res))
    d = identify_direct(kin, net, p, t, 2, OPTIONS)
    assert sorted(two.fixed) == sorted(d.map.fixed)
    index = {q.label: j for j, q in enumerate(two.params) if q.name not in FRAME}
    j = [index[q.label] for q in d.map.params]
    assert len(j) == len(index)
    u_two = np.sqrt(np.diag(two.cov))[j]
    assert np.max(np.abs(d.map.coef - two.coef[j]) / u_two) < 0.01
    assert d.test.dof == res.test.dof + two.dof


def fd_jacobian(kin, params, p, t, net, state, sigma) -> np.ndarray:
    """Whitened distance Jacobian by central differences of eq. 1 (|x_i(θ) − S_k| − d_g) / σ,
    independently of app.adjustment's linearization, in the unknowns [θ, stations, dead paths].
    Steps move the points or stations by 1 µm (truncation ~ (1e-3 / 1000)² relative)."""
    A = design(kin, params, p, t)
    m, s = net.n_stations, net.n_segments
    nominal = p + t
    theta0 = np.linalg.lstsq(A.reshape(-1, len(params)),
                             (state.points - nominal).ravel(), rcond=None)[0]
    x0 = np.concatenate([theta0, state.stations.ravel(), state.dead_path])

    def f(x):
        theta, S, d = x[:len(params)], x[len(params):len(params) + 3 * m].reshape(m, 3), x[-s:]
        pts = nominal + A @ theta
        k = net.segment_station[net.obs_segment]
        return (np.linalg.norm(pts[net.obs_point] - S[k], axis=1) - d[net.obs_segment]) / sigma

    effect = np.concatenate([np.abs(A).max(axis=(0, 1)), np.ones(3 * m + s)])
    steps = 1e-3 / effect
    J = np.empty((net.n_observations, len(x0)))
    for j, h in enumerate(steps):
        e = np.zeros_like(x0)
        e[j] = h
        J[:, j] = (f(x0 + e) - f(x0 - e)) / (2 * h)
    return J


def test_direct_covariance_is_the_cramer_rao_bound() -> None:
    """The reported covariance of all unknowns (model, stations, dead paths) equals
    (JᵀJ)⁻¹ of an independent finite-difference Jacobian, dense inverse: 1e-6 relative."""
    truth = ErrorModel.default()
    p, t = small_geometry()
    net = simulate(truth, p, t, STATIONS, np.random.default_rng(2))
    d = identify_direct(_kin(truth), net, p, t, 2, OPTIONS)
    J = fd_jacobian(_kin(truth), d.map.params, p, t, d.network, d.state, d.sigma)
    crb = np.linalg.inv(J.T @ J)
    cov = d.cov_full / d.covariance_scale
    sd = np.sqrt(np.diag(crb))
    assert np.max(np.abs(np.sqrt(np.diag(cov)) / sd - 1.0)) < 1e-6
    assert np.max(np.abs(cov - crb) / np.outer(sd, sd)) < 1e-6


def test_redundancy_and_baarda() -> None:
    """Σ r_j equals the degrees of freedom; clean data flags no more than the 0.1 % rate allows
    (binomial bound, false failure ≤ 0.1 %); a 25 σ blunder on one distance is flagged and has
    the largest |w|."""
    truth = ErrorModel.default()
    p, t = small_geometry()
    net = simulate(truth, p, t, STATIONS, np.random.default_rng(3))
    d = identify_direct(_kin(truth), net, p, t, 2, OPTIONS)
    assert d.redundancy.sum() == pytest.approx(d.test.dof, rel=1e-8)
    assert d.flagged.sum() <= bound(net.n_observations, 1e-3)
    j = 17
    observed = net.observed.copy()
    observed[j] += 25 * d.sigma[j]
    from dataclasses import replace

    bad = identify_direct(_kin(truth), replace(net, observed=observed), p, t, 2, OPTIONS)
    assert bad.flagged[j]
    assert int(np.argmax(np.abs(bad.normalized_residual))) == j


def seen_by_all(net):
    """Every point seen from every station."""
    return net


@pytest.mark.parametrize(("layout", "stations", "grid", "visible"),
                         [("4 stations, each point from 3", FOUR, 3, occluded),
                          ("3 stations", STATIONS[:3], 4, seen_by_all)])
def test_fewer_stations_monte_carlo(layout, stations, grid, visible) -> None:
    """Layouts where the two-step map is impossible (more unknowns than distances): 4 stations
    with every point hidden from one of them (beam occlusion), or 3 stations. The direct map
    recovers the known errors with the u it reports. Over R = 40 noise draws (new noise, new
    dead paths) the estimation errors whitened by the reported covariance,
    e = L⁻¹ (θ̂ − θ_true) with L Lᵀ = Cov, are standard normal: Σ e² ~ χ²(R·P) if u is right
    and there is no bias; the ratio spread / u = sqrt(Σ e² / (R P)) must lie within the
    two-sided 0.05 % limits of that distribution (with the per-component test below, false
    failure ≤ 0.1 %; for R P = 1320 that is 0.93–1.07, inside the 0.8–1.25 asked).
    Measured: 1.03 (occluded), 0.99 (3 stations)."""
    truth = quadratic_machine()
    p, t = small_geometry(grid)
    kin = _kin(truth)
    rng = np.random.default_rng(20261215)
    with pytest.raises(NetworkError, match="cannot be solved"):
        adjust(visible(simulate(truth, p, t, stations, rng)), OPTIONS)
    # the truth in the model's parameters: the direct map of noise-free distances
    exact = identify_direct(kin, visible(simulate(truth, p, t, stations, rng, noise=0.0)), p, t,
                            2, OPTIONS).map
    assert exact.fixed == {}
    q = {a: np.linspace(*TRAVEL[a], 7) for a in "XYZ"}
    for name in COMPONENTS:  # the degree-2 model holds the simulated machine
        assert np.allclose(exact.component(name, q[name[2]])[0],
                           truth.component(name, q[name[2]]), atol=1e-9, rtol=1e-6)
    for name in SQUARENESS:
        assert exact.scalar(name)[0] == pytest.approx(truth.squareness[name], abs=1e-10)
    draws, e2, z = 40, 0.0, []
    for _ in range(draws):
        m = identify_direct(kin, visible(simulate(truth, p, t, stations, rng)), p, t, 2,
                            OPTIONS).map
        L = np.linalg.cholesky(m.cov)
        e = np.linalg.solve(L, m.coef - exact.coef)
        e2 += float(e @ e)
        # per component: its error 30 % into the travel over its reported u
        at = {c: np.array([inside(c[2])]) for c in COMPONENTS}
        z.append([(m.component(c, at[c])[0][0] - truth.component(c, at[c])[0]) /
                  m.component(c, at[c])[1][0] for c in COMPONENTS])
    n = draws * len(exact.params)
    # two tests share the 0.1 %: 0.05 % for the pooled ratio, 0.05 % for the 18 components
    lo, hi = np.sqrt(chi2.ppf([0.00025, 0.99975], n) / n)
    ratio = np.sqrt(e2 / n)
    assert lo < ratio < hi, f"{layout}: spread / u = {ratio:.3f} outside {lo:.3f}..{hi:.3f}"
    # per component (18 ratios over 40 draws each; Bonferroni: 0.05 % / 18 two-sided)
    per = np.sqrt(np.mean(np.square(z), axis=0))
    lo1, hi1 = np.sqrt(chi2.ppf([0.00025 / 18, 1 - 0.00025 / 18], draws) / draws)
    assert np.all((per > lo1) & (per < hi1)), dict(zip(COMPONENTS, per.round(2), strict=True))


def test_flat_stations_direct_map_where_the_network_is_degenerate() -> None:
    """5 stations all at one height (table height): the network adjustment is degenerate and
    refuses; the direct map is determined and its components are within 4.5 u of the truth
    (21 quantities, each |z| > 4.5 has probability 7e-6: false failure < 0.1 %)."""
    truth = quadratic_machine()
    p, t = small_geometry()
    flat = STATIONS.copy()
    flat[:, 2] = -1100.0
    net = simulate(truth, p, t, flat, np.random.default_rng(5))
    with pytest.raises(NetworkError, match="degenerate"):
        adjust(net, OPTIONS)
    m = identify_direct(_kin(truth), net, p, t, 2, OPTIONS).map
    assert m.fixed == {}
    for c in COMPONENTS:
        q = np.array([inside(c[2])])
        v, u = m.component(c, q)
        assert abs(v[0] - truth.component(c, q)[0]) < 4.5 * u[0], c
    for s in SQUARENESS:
        v, u = m.scalar(s)
        assert abs(v - truth.squareness[s]) < 4.5 * u, s


def test_volmap_map_direct_end_to_end(tmp_path, capsys) -> None:
    """``volmap map --direct`` writes the map files of ``volmap map`` (predict reads them) plus
    stations.csv and residuals.csv, and its squareness agrees with the two-step map's."""
    import pandas as pd

    from app.cli import main
    from tests.test_errormap import MACHINE, OFFSETS3, simulated_csv

    truth = ErrorModel.default()
    csv = simulated_csv(tmp_path, truth, OFFSETS3)
    machine = tmp_path / "machine.toml"
    machine.write_text(MACHINE)
    summaries = {}
    for flag in ("", "--direct"):
        out = tmp_path / f"map{flag}"
        with pytest.raises(SystemExit) as info:
            main(["map", str(csv), "--machine", str(machine), "--degree", "3", "--out", str(out),
                  "--json", *([flag] if flag else [])])
        assert info.value.code == 0
        summaries[flag] = json.loads(capsys.readouterr().out)
    out = tmp_path / "map--direct"
    s, two = summaries["--direct"], summaries[""]
    for name in ("components.csv", "model.json", "volumetric.csv", "summary.json",
                 "stations.csv", "residuals.csv"):
        assert (out / name).exists(), name
    for sq, value in s["squareness"].items():
        assert abs(value - two["squareness"][sq]) < 0.05 * two["squareness_u"][sq]
        assert s["squareness_u"][sq] == pytest.approx(two["squareness_u"][sq], rel=1e-3)
    assert s["direct"]["chi2_test"]["dof"] == s["fit"]["dof"]
    assert s["direct"]["points_without_own_position"] == 0
    residuals = pd.read_csv(out / "residuals.csv", comment="#")
    assert len(residuals) == s["direct"]["observations"]
    assert residuals.redundancy.sum() == pytest.approx(s["fit"]["dof"], rel=1e-6)
    assert len(pd.read_csv(out / "stations.csv", comment="#")) == 15
    at = tmp_path / "at.csv"
    at.write_text("x,y,z,tx,ty,tz\n200,200,-300,0,0,-100\n1300,1000,-800,100,0,-100\n")
    with pytest.raises(SystemExit) as info:
        main(["predict", str(out / "model.json"), "--at", str(at)])
    assert info.value.code in (0, None)


def occluded_csv(tmp_path, truth: ErrorModel):
    """A measurement table of 4 stations, every point seen from 3 of them, 3 offsets."""
    p, t = small_geometry(4)
    net = occluded(simulate(truth, p, t, FOUR, np.random.default_rng(11)))
    return write_table(tmp_path / "occluded.csv", net, p, t)


def test_volmap_map_direct_where_the_two_step_map_cannot(tmp_path, capsys) -> None:
    """Every point seen from 3 of 4 stations: ``volmap map`` refuses (exit 2, one line, nothing
    written), ``volmap map --direct`` maps it, with the squareness of the simulated machine
    within 4.5 u (3 quantities: false failure < 0.1 %)."""
    from app.cli import main
    from tests.test_errormap import MACHINE

    truth = quadratic_machine()
    csv = occluded_csv(tmp_path, truth)
    machine = tmp_path / "machine.toml"
    machine.write_text(MACHINE)
    with pytest.raises(SystemExit) as info:
        main(["map", str(csv), "--machine", str(machine), "--degree", "2", "--out",
              str(tmp_path / "two")])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "cannot be solved" in err and "\n" not in err
    assert not (tmp_path / "two").exists()
    with pytest.raises(SystemExit) as info:
        main(["map", str(csv), "--machine", str(machine), "--degree", "2", "--out",
              str(tmp_path / "direct"), "--direct", "--json"])
    assert info.value.code == 0
    s = json.loads(capsys.readouterr().out)
    for sq, value in s["squareness"].items():
        assert abs(value - truth.squareness[sq]) < 4.5 * s["squareness_u"][sq]
    assert s["direct"]["chi2_test"]["passed"] or s["direct"]["sigma0"] < 1.3
    assert s["not_determined"] == {}


def test_volmap_map_direct_points_seen_from_two_stations(tmp_path, capsys) -> None:
    """Points seen from 2 stations only still inform the direct map; they have no position of
    their own and are counted, not used, in the measured figures."""
    import pandas as pd

    from app.cli import main
    from tests.test_errormap import MACHINE

    csv = occluded_csv(tmp_path, quadratic_machine())
    frame = pd.read_csv(csv, comment="#")
    two = frame.point.isin([f"P{j:03d}" for j in range(0, 40, 4)])  # hidden from S1 already
    frame = frame[~(two & (frame.station == "S2"))]
    with open(csv, "w") as f:
        f.write("# distance: relative\n")
        frame.to_csv(f, index=False, float_format="%.9f")
    machine = tmp_path / "machine.toml"
    machine.write_text(MACHINE)
    with pytest.raises(SystemExit) as info:
        main(["map", str(csv), "--machine", str(machine), "--degree", "2", "--out",
              str(tmp_path / "direct"), "--direct", "--json"])
    assert info.value.code == 0
    s = json.loads(capsys.readouterr().out)
    assert s["direct"]["points_without_own_position"] == 10
    assert s["direct"]["observations"] == len(frame)


def test_direct_refuses_fewer_distances_than_station_unknowns() -> None:
    """A station unknown per distance or more leaves nothing for the model: a NetworkError that
    names the counts (the CLI turns it into one line and exit 2)."""
    truth = ErrorModel.default()
    p, t = small_geometry(2, OFFSETS4[:1])
    net = simulate(truth, p, t, STATIONS, np.random.default_rng(6))
    few = net.subset(np.isin(net.obs_point, [0, 1, 2]))  # 15 distances, 20 station unknowns
    with pytest.raises(NetworkError, match="15 observations for 20 station unknowns"):
        identify_direct(_kin(truth), few, p, t, 2, OPTIONS)


def test_plan_check_predicts_the_map_both_ways(tmp_path, capsys) -> None:
    """``volmap plan check`` predicts the map's u both ways: the same where the two-step map is
    solvable (5 stations), and only the direct one with 3 stations (with a warning saying
    ``volmap map --direct`` can make it); the plan check's exit status is unchanged."""
    import shutil
    from pathlib import Path

    from app.cli import main

    examples = Path(__file__).resolve().parents[1] / "examples"
    shutil.copy(examples / "machine-cmm.toml", tmp_path / "machine-cmm.toml")
    text = (examples / "plan-seed000.toml").read_text()
    five = tmp_path / "five.toml"
    five.write_text(text)
    three = tmp_path / "three.toml"
    start, end = text.index('[[stations]]\nid = "S4"'), text.index("# How every stop")
    three.write_text(text[:start] + text[end:])
    reports = {}
    for path in (five, three):
        with pytest.raises(SystemExit) as info:
            main(["plan", "check", str(path), "--json"])
        reports[path.stem] = (info.value.code, json.loads(capsys.readouterr().out))
    code, r = reports["five"]
    assert code == 0
    two, direct = r["predicted_map"]["methods"]
    assert two["solvable"] and direct["solvable"] and two["fixed"] == direct["fixed"]
    assert direct["volumetric_u_max_mm"] == pytest.approx(two["volumetric_u_max_mm"], rel=1e-4)
    for q, u in two["squareness_u_rad"].items():
        assert direct["squareness_u_rad"][q] == pytest.approx(u, rel=1e-4)
    code, r = reports["three"]
    assert code == 1 and not r["solvable"]
    two, direct = r["predicted_map"]["methods"]
    assert not two["solvable"] and direct["solvable"] and direct["volumetric_u_max_mm"] > 0
    assert any("volmap map --direct can" in w for w in r["warnings"])


def two_planes_two_offsets():
    """The lean layout of review 2, finding 16: a grid on 2 planes (z = -100 and -900 mm), the
    reflector at 2 offsets (0, 0, -100) and (100, 0, -100), 4 stations."""
    axes = [np.linspace(150.0, 1350.0, 3), np.linspace(120.0, 1080.0, 3), [-900.0, -100.0]]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    offsets = OFFSETS4[:2]
    p = np.concatenate([grid] * len(offsets))
    t = np.concatenate([np.tile(o, (len(grid), 1)) for o in offsets])
    return p, t


def test_direct_map_on_two_planes_two_offsets_as_the_two_step_map() -> None:
    """On 2 planes the even Legendre orders of Z are the same at both: a translation of every
    reflector, which a move of the free stations takes entirely (projected column ~1e-15 of its
    norm). The direct map was refused as singular (review 2, finding 16); now it fixes the same
    parameters as the two-step map, with the two-step map's words for those the stations take,
    and gives the same estimate (0.01 u) and u (1e-3) on noisy distances, as the 5-station
    case above (the same estimator to first order)."""
    truth = ErrorModel.default()
    p, t = two_planes_two_offsets()
    net = simulate(truth, p, t, FOUR, np.random.default_rng(16))
    res = adjust(net, OPTIONS)
    two = identify(_kin(truth), p, t, res.correction, res.cov_points, 4, point_information(res))
    m = identify_direct(_kin(truth), net, p, t, 4, OPTIONS).map
    assert set(m.fixed) == set(two.fixed)
    for label in ("EXZ[P2]", "EYZ[P2]", "EZZ[P2]"):  # a translation, named as two-step does
        assert m.fixed[label] == two.fixed[label], label
        assert f"measurement frame's T{label[1]}0" in m.fixed[label]
    index = [j for j, q in enumerate(two.params) if q.name not in FRAME]
    assert [two.params[j].label for j in index] == [q.label for q in m.params]
    u_two = np.sqrt(np.diag(two.cov))[index]
    assert np.max(np.abs(m.coef - two.coef[index]) / u_two) < 0.01
    assert np.max(np.abs(np.sqrt(np.diag(m.cov)) / u_two - 1.0)) < 1e-3


def test_plan_check_direct_map_of_a_two_offset_plan(tmp_path, capsys) -> None:
    """The plan of review 2, finding 16 (perimeter grid on 2 planes, offsets T1, T2, 4
    stations): ``volmap plan check`` predicted "direct not solvable"; both ways now give the
    same u (1e-4) with the same number of parameters fixed."""
    import shutil
    from pathlib import Path

    from app.cli import main

    examples = Path(__file__).resolve().parents[1] / "examples"
    shutil.copy(examples / "machine-cmm.toml", tmp_path / "machine.toml")
    stations = "".join(f'[[stations]]\nid = "S{i + 1}"\nposition = [{x}, {y}, {z}]\n'
                       for i, (x, y, z) in enumerate([(-150, -180, -1300), (1650, -30, -800),
                                                      (1650, 1380, -1100), (-150, 1230, -500)]))
    plan = tmp_path / "plan.toml"
    plan.write_text(
        'machine = "machine.toml"\n[grid]\npattern = "perimeter"\n'
        "planes = { count = 2, from = -100.0, to = -900.0 }\n"
        "x = [150.0, 1350.0]\ny = [120.0, 1080.0]\npoints = 8\n"
        '[[offsets]]\nname = "T1"\nt = [0.0, 0.0, -100.0]\n'
        '[[offsets]]\nname = "T2"\nt = [100.0, 0.0, -100.0]\n' + stations
        + '[measure]\nsigma_offset_mm = 0.0001\nsigma_ppm = 0.15\ndistance = "relative"\n')
    with pytest.raises(SystemExit) as info:
        main(["plan", "check", str(plan), "--json"])
    r = json.loads(capsys.readouterr().out)
    two, direct = r["predicted_map"]["methods"]
    assert two["solvable"] and direct["solvable"], direct
    assert two["fixed"] == direct["fixed"]
    # 2 offsets on 2 planes: both maps leave the same terms undetermined, so plan check says
    # the volumetric verdict will be undecided (exit 1; review 3, finding 7)
    assert two["undetermined"] == direct["undetermined"] and "EA0Z" in two["undetermined"]
    assert info.value.code == 1 and any("will not determine" in p for p in r["problems"]), r
    assert direct["volumetric_u_max_mm"] == pytest.approx(two["volumetric_u_max_mm"], rel=1e-4)
