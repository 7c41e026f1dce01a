"""The error map held against known components injected in the simulated machine."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from app.errormap.identify import identify
from app.errormap.io import read_model, to_json
from app.errormap.model import COMPONENTS, SQUARENESS, Kinematics, basis
from drivers.sim.machine_model import DEFAULT_TRAVEL, ErrorModel

TRAVEL = {k.upper(): v for k, v in DEFAULT_TRAVEL.items()}
OFFSETS3 = [(0.0, 0.0, -100.0), (100.0, 0.0, -100.0), (0.0, 100.0, -100.0)]
SIGMA = 0.5e-3  # mm per coordinate


def measured(truth: ErrorModel, offsets, seed=0, n=(6, 5, 5)):
    """Points on a grid with every offset, their true error plus a datum rigid motion and
    noise, as the adjustment delivers them."""
    rng = np.random.default_rng(seed)
    axes = [np.linspace(lo + 50, hi - 50, k) for (lo, hi), k in zip(TRAVEL.values(), n,
                                                                    strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    p = np.concatenate([grid] * len(offsets))
    t = np.concatenate([np.tile(o, (len(grid), 1)) for o in offsets])
    error = np.concatenate([truth.error(grid, np.array(o)) for o in offsets])
    rigid = 2e-3 * np.array([1.0, -1.0, 0.5]) + np.cross([2e-6, -1e-6, 3e-6], p + t)
    d = error + rigid + SIGMA * rng.standard_normal(error.shape)
    cov = np.tile(np.eye(3) * SIGMA**2, (len(p), 1, 1))
    return p, t, d, cov


def kinematics(truth: ErrorModel) -> Kinematics:
    return Kinematics(truth.tool_chain, truth.work_chain, TRAVEL, truth.reference)


def machine_tool() -> ErrorModel:
    """Workpiece on X on Y, tool on Z, with errors of every kind (polynomials of degree <= 3)."""
    c = {"EXX": (4e-6, -1e-9), "EYY": (-3e-6, 2e-9), "EZZ": (2e-6,), "EYX": (1e-6, -6.7e-10),
         "EZX": (-2e-6, 1.3e-9), "EXY": (1.5e-6, -1.25e-9), "EZY": (1e-6, -8.3e-10),
         "EXZ": (-2e-6, -2e-9), "EYZ": (1e-6, 1e-9), "EAX": (8e-9, -3e-12), "EBX": (-6e-9,),
         "ECX": (5e-9,), "EAY": (-7e-9,), "EBY": (4e-9, 3e-12), "ECY": (6e-9,),
         "EAZ": (5e-9,), "EBZ": (-8e-9,), "ECZ": (1e-8,)}
    return ErrorModel(("Z",), ("Y", "X"), c, {"EC0Y": 15e-6, "EB0Z": -10e-6, "EA0Z": 6e-6},
                      (0.0, 0.0, 0.0))


@pytest.mark.parametrize("truth", [ErrorModel.default(), machine_tool()],
                         ids=["bridge-cmm", "machine-tool"])
def test_components_recovered_within_their_uncertainty(truth: ErrorModel) -> None:
    p, t, d, cov = measured(truth, OFFSETS3)
    m = identify(kinematics(truth), p, t, d, cov, degree=3)
    assert not m.unidentified()
    worst = []
    for name in COMPONENTS:
        q = np.linspace(*TRAVEL[name[2]], 9)
        value, u = m.component(name, q)
        ok = u > 0  # zero at the reference position by construction
        assert np.allclose(value[~ok], truth.component(name, q)[~ok], atol=1e-12)
        worst.append(np.max(np.abs(value - truth.component(name, q))[ok] / u[ok]))
    assert max(worst) < 4.0 and np.median(worst) < 2.0
    for s in ("EC0Y", "EB0Z", "EA0Z"):
        value, u = m.scalar(s)
        assert abs(value - truth.squareness[s]) < 4 * u
    assert m.residuals_explained  # so cov is not Birge-scaled
    # A lower bound on u (review 5, other finding 2: |v − truth| < 4u alone passes a u 2× too
    # large). Found − true of the parameters of every component that the map's basis holds
    # exactly, δ (its coefficients from its errors at 9 positions: the truth is of degree ≤ 3)
    # and of the squareness, whitened with the map's covariance Σ of those K parameters:
    # χ² = δᵀ Σ⁻¹ δ ~ χ²(K) when Σ is right (a linear least-squares fit with the noise's own
    # weights). A straightness has no linear term in the map (the squareness holds it): the
    # machine tool's EYX, EZX, EZY have one, so they are left out there, and the squareness
    # with them (a linear straightness and a squareness describe one error). One-sided at
    # 0.1 %: χ² > χ²_K(0.001) fails wrongly with probability 0.1 %; a u 2× too large makes χ²
    # 4× smaller. Measured: bridge CMM K = 51, χ² 59.9, limit 25.4; machine tool K = 42,
    # χ² 48.1, limit 19.2 (a u 2× too large fails with probability P(χ²_42 < 4 × 19.2) > 0.999).
    use, delta, linear = [], [], []
    for name in COMPONENTS:
        idx = [j for j, q in enumerate(m.params) if q.name == name]
        q = np.linspace(*TRAVEL[name[2]], 9)
        b = np.column_stack([basis(m.kinematics, name, m.params[j].order, q) for j in idx])
        e = m.component(name, q)[0] - truth.component(name, q)
        d = np.linalg.lstsq(b, e, rcond=None)[0]
        if np.abs(b @ d - e).max() > 1e-9 * np.abs(e).max():
            linear.append(name)  # the truth's linear straightness: not in this basis
            continue
        use, delta = use + idx, delta + list(d)
    assert linear == ([] if truth == ErrorModel.default() else ["EYX", "EZX", "EZY"]), linear
    if not linear:
        for name in SQUARENESS:
            use += [j for j, q in enumerate(m.params) if q.name == name]
            delta.append(m.scalar(name)[0] - truth.squareness[name])
    delta = np.array(delta)
    chi2_found = float(delta @ np.linalg.solve(m.cov[np.ix_(use, use)], delta))
    assert chi2_found > chi2.ppf(0.001, len(use)), (chi2_found, len(use))
    # the modelled compensation removes the error down to the noise
    assert np.sqrt(np.mean(m.residual**2)) < 1.2 * SIGMA


def test_single_offset_reports_what_cannot_be_separated() -> None:
    truth = ErrorModel.default()
    p, t, d, cov = measured(truth, [(0.0, 0.0, 0.0)])
    m = identify(kinematics(truth), p, t, d, cov, degree=3)
    assert set(m.unidentified()) == {"ECX", "EAZ", "EBZ", "ECZ"}
    # the rest is still identified (the default's ECX, EAZ.. act on nothing without an offset)
    for name in ("EXX", "EYX", "EAX", "EBY"):
        q = np.linspace(*TRAVEL[name[2]], 9)
        value, u = m.component(name, q)
        ok = u > 0
        assert np.max(np.abs(value - truth.component(name, q))[ok] / u[ok]) < 4.0


def test_a_non_rigid_error_is_detected_by_the_residual_test() -> None:
    truth = ErrorModel.default()
    p, t, d, cov = measured(truth, OFFSETS3)
    d = d + 5 * SIGMA * np.sin(p[:, [0]] / 50.0) * np.cos(p[:, [1]] / 70.0)  # thermal ripple
    m = identify(kinematics(truth), p, t, d, cov, degree=3)
    assert not m.residuals_explained


def test_model_json_round_trip_evaluates_the_same(tmp_path) -> None:
    truth = ErrorModel.default()
    p, t, d, cov = measured(truth, OFFSETS3)
    m = identify(kinematics(truth), p, t, d, cov, degree=3)
    path = tmp_path / "model.json"
    path.write_text(json.dumps(to_json(m, "test machine")))
    back, data = read_model(path)
    assert data["conventions"].startswith("error = actual - nominal")
    q = np.array([[100.0, 200.0, -300.0], [1400.0, 1100.0, -900.0]])
    np.testing.assert_allclose(back.error(q, (0, 0, -100)), m.error(q, (0, 0, -100)))
    np.testing.assert_allclose(back.component("EXX", q[:, 0])[1], m.component("EXX", q[:, 0])[1])


def test_bad_model_files_are_refused(tmp_path) -> None:
    from app.errors import InputError

    for text, phrase in (("{", "not JSON .* not a model.json"),
                         ('{"schema": "x"}', "not a volmap error map"),
                         ('{"schema": "volmap.errormap", "version": 9}', "version 9")):
        path = tmp_path / "m.json"
        path.write_text(text)
        with pytest.raises(InputError, match=phrase):
            read_model(path)


def simulated_csv(tmp_path, truth: ErrorModel, offsets, seed=0):
    """A measurement table of the error model measured from 5 stations (relative distances)."""
    rng = np.random.default_rng(seed)
    axes = [np.linspace(lo + 100, hi - 100, k) for (lo, hi), k in zip(TRAVEL.values(), (5, 4, 4),
                                                                      strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    stations = np.array([[-400, -300, -1300], [1900, -350, -900], [1850, 1500, -1200],
                         [-350, 1550, -700], [750, -500, -1500.0]])
    rows = []
    for k, s in enumerate(stations):
        for o in offsets:
            actual = truth.actual(grid, np.array(o))
            rng_mm = np.linalg.norm(actual - s, axis=1)
            seg = f"S{k + 1}-{o[0]:g}-{o[1]:g}"
            dead = 200.0 + 10 * k
            reading = rng_mm - dead + (1e-4 + 0.15e-6 * rng_mm) * rng.standard_normal(len(grid))
            for i, (c, r) in enumerate(zip(grid, reading, strict=True)):
                rows.append((f"S{k + 1}", seg, f"P{i:03d}@{o[0]:g},{o[1]:g}", *c, *o, r))
    frame = pd.DataFrame(rows, columns=["station", "segment", "point", "x", "y", "z", "tx", "ty",
                                        "tz", "distance"])
    path = tmp_path / "measured.csv"
    with open(path, "w") as f:
        f.write("# distance: relative\n")
        frame.to_csv(f, index=False, float_format="%.9f")
    return path


MACHINE = """
[machine]
name = "test CMM"
kind = "cmm"
[axes.X]
min = 0.0
max = 1500.0
pitch = 100.0
[axes.Y]
min = 0.0
max = 1200.0
pitch = 100.0
[axes.Z]
min = -1000.0
max = 0.0
pitch = 100.0
[kinematics]
tool_chain = ["Y", "X", "Z"]
work_chain = []
reference = { X = 0.0, Y = 0.0, Z = 0.0 }
[controller]
kind = "manual"
"""


def test_volmap_map_end_to_end(tmp_path, capsys) -> None:
    from app.cli import main

    truth = ErrorModel.default()
    csv = simulated_csv(tmp_path, truth, OFFSETS3)
    machine = tmp_path / "machine.toml"
    machine.write_text(MACHINE)
    out = tmp_path / "map"
    with pytest.raises(SystemExit) as info:
        main(["map", str(csv), "--machine", str(machine), "--degree", "3", "--out", str(out),
              "--json"])
    assert info.value.code == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["squareness"]) == {"EC0Y", "EB0Z", "EA0Z"}
    for s, value in summary["squareness"].items():
        assert abs(value - truth.squareness[s]) < 4 * summary["squareness_u"][s]
    v = summary["volumetric_mm"]
    assert v["after_compensation_rms"] < 0.2 * v["measured_rms"]
    text = (out / "components.csv").read_text()
    assert "# units: position mm; value and u in the row's unit" in text
    assert "# u: standard uncertainty (1 sigma, k = 1)" in text
    # what u contains, as the summary lists it (review 2, finding 36), in every CSV of the map
    assert "uncertainty_contents" in json.loads((out / "summary.json").read_text())
    for name in ("components.csv", "volumetric.csv"):
        assert "# u contains what the map's summary.json uncertainty_contents lists" in \
            (out / name).read_text(), name
    comps = pd.read_csv(out / "components.csv", comment="#")
    assert list(comps.columns) == ["axis", "position", "component", "value", "u", "determined",
                                   "extrapolated", "unit", "identifiable"]
    assert set(comps.component) == set(COMPONENTS) | set(SQUARENESS)
    assert np.allclose(comps[comps.component == "EXX"].position, np.arange(0, 1501, 100.0))
    rotation = comps.component.str[1].isin(list("ABC")) | comps.component.isin(SQUARENESS)
    assert (comps.unit == np.where(rotation, "rad", "mm")).all()
    # identifiable is summary.json's determined; determined also needs the position measured
    assert (comps.identifiable == comps.component.map(summary["determined"]).astype(int)).all()
    assert (comps.determined == comps.identifiable * (1 - comps.extrapolated)).all()
    sq = comps[comps.component.isin(SQUARENESS)].set_index("component")
    for name in SQUARENESS:  # printed to 1 nrad: the summary's value and u within the rounding
        assert sq.value[name] == pytest.approx(summary["squareness"][name], abs=5.1e-10)
        assert sq.u[name] == pytest.approx(summary["squareness_u"][name], abs=5.1e-10)
    vol = pd.read_csv(out / "volumetric.csv", comment="#")
    assert list(vol.columns) == ["x", "y", "z", "dx", "dy", "dz", "magnitude", "extrapolated",
                                 "ux", "uy", "uz"]
    assert "# units: x, y, z, dx, dy, dz, magnitude, ux, uy, uz in mm" in \
        (out / "volumetric.csv").read_text()
    m_vol, _ = read_model(out / "model.json")
    nodes = vol[["x", "y", "z"]].to_numpy()
    np.testing.assert_allclose(vol[["ux", "uy", "uz"]].to_numpy(), m_vol.error_u(nodes),
                               atol=5.1e-7)  # the u predict prints, to 1 nm
    # predict at a few positions equals the model
    at = tmp_path / "at.csv"
    at.write_text("x,y,z,tx,ty,tz\n100,200,-300,0,0,-100\n1400,1000,-800,100,0,-100\n")
    with pytest.raises(SystemExit) as info:
        main(["predict", str(out / "model.json"), "--at", str(at)])
    assert info.value.code == 0
    pred = pd.read_csv(__import__("io").StringIO(capsys.readouterr().out), comment="#")
    m, _ = read_model(out / "model.json")
    np.testing.assert_allclose(pred[["dx", "dy", "dz"]].to_numpy(),
                               m.error(pred[["x", "y", "z"]].to_numpy(),
                                       pred[["tx", "ty", "tz"]].to_numpy()),
                               atol=5.1e-7)  # printed to 1 nm
    truth_at = truth.error(np.array([[100, 200, -300]]), np.array([0, 0, -100.0]))
    assert np.abs(pred[["dx", "dy", "dz"]].to_numpy()[0] - truth_at[0]).max() < 3e-3


def test_predict_refuses_positions_outside_travel(tmp_path, capsys) -> None:
    from app.cli import main

    truth = ErrorModel.default()
    p, t, d, cov = measured(truth, OFFSETS3)
    model = tmp_path / "model.json"
    model.write_text(json.dumps(to_json(identify(kinematics(truth), p, t, d, cov, 3), "m")))
    at = tmp_path / "at.csv"
    at.write_text("x,y,z\n100,200,-300\n2000,0,-10\n")
    with pytest.raises(SystemExit) as info:
        main(["predict", str(model), "--at", str(at)])
    err = capsys.readouterr().err
    assert info.value.code == 2 and "line 3" in err and "outside the X travel" in err


def test_iso230_2_figures_from_the_map_data() -> None:
    from app.errormap.iso2302 import iso230_2

    truth = ErrorModel.default()
    p, _t, d, _cov = measured(truth, [(0.0, 0.0, 0.0)])
    ids = [f"P{i}" for i in range(len(p))]
    ids[1] = "P0~2"  # a repeat pass of P0 at the same position
    p[1] = p[0]
    figures = iso230_2(p, d, ids)
    x = figures["X"]
    assert x["available"] and len(x["targets_mm"]) == 6
    # the mean deviation at each X target follows EXX (plus the mean of the others there)
    expected = [d[np.isclose(p[:, 0], q), 0].mean() for q in x["targets_mm"]]
    np.testing.assert_allclose(x["mean_deviation_mm"], expected)
    assert x["systematic_E_mm"] == pytest.approx(max(expected) - min(expected))
    assert x["repeatability_R_mm"] is not None and x["bidirectional_M_mm"] is None
    assert figures["Y"]["repeatability_R_mm"] is not None


def test_bspline_components_recovered_and_straightness_has_no_slope() -> None:
    from dataclasses import replace

    truth = ErrorModel.default()
    p, t, d, cov = measured(truth, OFFSETS3, n=(8, 7, 6))
    kin = replace(kinematics(truth), basis="bspline", spans=2)
    m = identify(kin, p, t, d, cov)
    assert not m.unidentified()
    for name in ("EXX", "EYX", "EZY", "EAX", "ECY", "EBZ"):
        q = np.linspace(*TRAVEL[name[2]], 9)
        value, u = m.component(name, q)
        ok = u > 0
        assert np.max(np.abs(value - truth.component(name, q))[ok] / u[ok]) < 4.0, name
    q = np.linspace(*TRAVEL["X"], 401)
    value, _ = m.component("EYX", q)
    assert abs(np.polyfit(q, value, 1)[0]) < 1e-12  # no slope of its least-squares line
    path_json = to_json(m, "b")
    assert path_json["kinematics"]["basis"] == "bspline"


def test_volmap_export_writes_every_controller_format(tmp_path, capsys) -> None:
    from app.cli import main

    truth = ErrorModel.default()
    csv = simulated_csv(tmp_path, truth, OFFSETS3)
    machine = tmp_path / "machine.toml"
    machine.write_text(MACHINE)
    with pytest.raises(SystemExit):
        main(["map", str(csv), "--machine", str(machine), "--degree", "3", "--out",
              str(tmp_path / "map")])
    capsys.readouterr()
    model = tmp_path / "map" / "model.json"
    expected = {"linuxcnc": "x-comp.txt", "sinumerik": "AX_EEC.INI", "heidenhain": "CONFIG.CMA",
                "isg": "volcomp.csv", "grid": "grid.csv"}
    for fmt, name in expected.items():
        with pytest.raises(SystemExit) as info:
            main(["export", str(model), "--format", fmt, "-o", str(tmp_path / fmt),
                  *(["--set", "backlash=0"] if fmt == "linuxcnc" else [])])
        assert info.value.code == 0, capsys.readouterr().err
        assert (tmp_path / fmt / name).exists()
    # LinuxCNC's own reading rule: three numbers per line, nothing else, increasing
    lines = (tmp_path / "linuxcnc" / "x-comp.txt").read_text().splitlines()
    rows = [tuple(float(v) for v in line.split()) for line in lines]
    assert all(len(r) == 3 for r in rows) and len(rows) <= 256
    assert all(b[0] > a[0] for a, b in __import__("itertools").pairwise(rows))
    capsys.readouterr()
    # a non-empty output folder is not written into without --force
    with pytest.raises(SystemExit) as info:
        main(["export", str(model), "--format", "grid", "-o", str(tmp_path / "grid")])
    assert info.value.code == 2 and "not empty" in capsys.readouterr().err
    # a model.json from elsewhere is refused
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema": "other"}')
    with pytest.raises(SystemExit) as info:
        main(["export", str(bad), "--format", "grid", "-o", str(tmp_path / "g2")])
    assert info.value.code == 2 and "not a volmap error map" in capsys.readouterr().err


@pytest.mark.parametrize("offsets, n, degree, merged", [
    (OFFSETS3, (5, 5, 3), 4, True),            # 3 positions along Z: its P3, P4 undetermined
    ([(0.0, 0.0, -100.0)], (4, 4, 3), 4, True),  # one offset: rotations merge into straightness
    ([(0.0, 0.0, 0.0)], (6, 5, 5), 3, False),  # no lever arm at all
], ids=["few-z", "one-offset", "no-lever-arm"])
def test_a_fixed_parameter_never_names_its_own_component(offsets, n, degree, merged) -> None:
    """The reason a parameter (or a component) is fixed names the *other* components it is
    confounded with, or says "not determined by these data": "EBZ[P4]: not separable from
    EBZ" named a component inseparable from itself."""
    from app.errormap.assess import assess
    from app.errormap.identify import partners
    from app.errormap.model import FRAME, SQUARENESS

    truth = ErrorModel.default()
    p, t, d, cov = measured(truth, offsets, n=n)
    m = identify(kinematics(truth), p, t, d, cov, degree=degree)
    known = {*COMPONENTS, *SQUARENESS, *FRAME}
    reasons = [(label.split("[")[0], why) for label, why in m.fixed.items()]
    reasons += list(m.unidentified().items())
    a = assess(m, p, t, d, SIGMA, {"X": 50.0, "Y": 50.0, "Z": 50.0})
    reasons += [(name, s["reason"]) for name, s in a.components.items() if s["reason"]]
    assert reasons and any("not separable" in why for _, why in reasons) == merged
    for own, why in reasons:
        named = re.findall(r"\bE[XYZABC][XYZ]\b|\bE[ABC]0[XYZ]\b|\b[TR][XYZ]0\b", why)
        assert own not in named, (own, why)
        assert set(named) <= known, why
        assert partners(why, own) == list(dict.fromkeys(named)), why
        if "not separable from" in why:
            assert named, why  # says from what
    few_z = [why for label, why in m.fixed.items() if label in ("EAZ[P4]", "EBZ[P4]")]
    if n[2] == 3 and len(offsets) == 3:
        assert few_z and all(w.startswith("not determined by these data") and "along Z" in w
                             for w in few_z), few_z


def test_grid_is_the_travel_in_whole_pitch_steps() -> None:
    """The modelled grid (the volumetric max/RMS and the tables are evaluated on it): every node
    of the travel at the pitch, C order (X slowest), written out by hand for a small travel."""
    from app.errormap.identify import grid

    kin = Kinematics(("Y", "X"), ("Z",), {"X": (0.0, 100.0), "Y": (-50.0, 50.0),
                                          "Z": (10.0, 30.0)}, (0.0, 0.0, 10.0))
    nodes = grid(kin, {"X": 50.0, "Y": 25.0, "Z": 20.0})
    xs, ys, zs = [0.0, 50.0, 100.0], [-50.0, -25.0, 0.0, 25.0, 50.0], [10.0, 30.0]
    expected = [(x, y, z) for x in xs for y in ys for z in zs]
    np.testing.assert_array_equal(nodes, np.array(expected))


def test_a_component_is_unidentified_only_when_all_its_orders_are_fixed() -> None:
    """Two Z planes determine only the linear part along Z: every order of EXZ and EYZ
    (straightness: P2, P3; P1 is squareness) is fixed, so they are unidentified, each with the
    partners of its own orders; EZZ keeps P1 (its P2, P3 fixed), so it is still identified."""
    truth = ErrorModel.default()
    p, t, d, cov = measured(truth, OFFSETS3, n=(6, 5, 2))
    m = identify(kinematics(truth), p, t, d, cov, degree=3)
    assert {"EZZ[P2]", "EZZ[P3]"} <= set(m.fixed) and "EZZ[P1]" not in m.fixed
    from app.errormap.identify import partners

    gone = m.unidentified()
    assert set(gone) == {"EXZ", "EYZ"}
    for name, why in gone.items():  # what its own orders are confounded with, and only that
        own = {n for k in m.fixed if k.startswith(name + "[") for n in partners(m.fixed[k], name)}
        assert own and set(partners(why, name)) == own, (name, why, own)


def test_a_rejected_fit_scales_u_by_the_birge_ratio_and_says_so() -> None:
    """Finding 2: when the model fit's χ² test rejects (the points scatter twice as much as
    their stated covariance says), the map covariance is scaled by χ²/dof (as solve does with
    σ0²), the map says so, and the scaled u is the spread of the estimates over repeated
    draws (unscaled, it would be half of it)."""
    kin = Kinematics(("Y", "X", "Z"), (), {"X": (0.0, 1000.0), "Y": (0.0, 800.0),
                                           "Z": (-600.0, 0.0)}, (0.0, 0.0, 0.0))
    rng = np.random.default_rng(11)
    axes = [np.linspace(0, 1000, 6), np.linspace(0, 800, 5), np.linspace(-600, 0, 4)]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    t = np.zeros_like(p)
    sigma = 1e-3  # stated 1 µm per axis; the points scatter 2 µm
    cov = np.broadcast_to(np.eye(3) * sigma**2, (len(p), 3, 3)).copy()
    draws, u = [], []
    for _ in range(60):
        d = rng.normal(0.0, 2 * sigma, p.shape)
        m = identify(kin, p, t, d, cov, degree=3)
        assert not m.residuals_explained  # χ²/dof ≈ 4: rejected in every draw
        assert m.cov_scale == pytest.approx(m.chi2 / m.dof)
        assert m.u_statement.startswith(
            "the components' and squareness' u scaled by sqrt(chi2/dof) = "
            f"{np.sqrt(m.chi2 / m.dof):.3f}")
        j = [q.label for q in m.params].index("EXX[P1]")
        draws.append(m.coef[j])
        u.append(np.sqrt(m.cov[j, j]))
    ratio = np.std(draws, ddof=1) / np.mean(u)
    print(f"\nrejected fit: spread / scaled u = {ratio:.3f} (60 draws)")
    # the sample sd of 60 draws has relative sd 1/sqrt(118) = 0.092: 0.6..1.4 is 4.3 sd
    # (false failure < 0.1 %); unscaled the ratio would be 2
    assert 0.6 < ratio < 1.4
    # the scale travels with the map (model.json) and is shown by the verdict
    import tempfile

    from reports.data import verdict

    with tempfile.TemporaryDirectory() as folder:
        path = f"{folder}/model.json"
        with open(path, "w", encoding="utf-8") as f:
            json.dump(to_json(m, "M", {"X": 100.0, "Y": 100.0, "Z": 100.0}), f)
        back, _ = read_model(path)
    assert back.cov_scale == pytest.approx(m.cov_scale) and back.u_statement == m.u_statement
    assert verdict(back, {}, {"volumetric_max_um": 100.0})["u_statement"] == m.u_statement
    # an accepted fit: no scale, nothing said
    # pure noise of the stated σ (its own seed: the fit test rejects 5 % of such draws, and
    # the draw after the 60 above was one of them, which an `if` here hid; review 5)
    noise = np.random.default_rng(3).normal(0.0, sigma, p.shape)
    ok = identify(kin, p, t, noise, cov, degree=3)
    assert ok.residuals_explained, ok.chi2 / ok.dof
    assert ok.cov_scale == 1.0 and ok.u_statement == ""


def test_a_rejected_fit_adds_its_lack_of_fit_to_the_verdicts_u() -> None:
    """Review 4, finding 11: an error field the model cannot represent (a 400 mm wave in EXX
    beside a degree-3 fit) is a bias, the same in every repetition, which the Birge factor does
    not cover. Against the simulated truth, the verdict's volumetric max and RMS miss it by more
    than U with the Birge factor alone; with the lack-of-fit term (max and RMS residual at the
    measured points, rectangular: /√3) U covers the difference. Noise 0.2 µm: the bias
    dominates, so the test is deterministic up to the noise (≤ 0.1 µm on these figures)."""
    from reports.data import verdict

    kin = Kinematics(("Y", "X", "Z"), (), {"X": (0.0, 1000.0), "Y": (0.0, 800.0),
                                           "Z": (-600.0, 0.0)}, (0.0, 0.0, 0.0))
    axes = [np.linspace(0, 1000, 11), np.linspace(0, 800, 5), np.linspace(-600, 0, 4)]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    sigma, wave = 0.2e-3, 4e-3  # mm

    def exx(x: np.ndarray) -> np.ndarray:  # the truth: EXX only, zero at the reference x = 0
        return 10e-3 * (x / 1000.0) ** 2 + wave * np.sin(2 * np.pi * x / 400.0)

    d = np.zeros_like(p)
    d[:, 0] = exx(p[:, 0])
    d += np.random.default_rng(3).normal(0.0, sigma, p.shape)
    cov = np.broadcast_to(np.eye(3) * sigma**2, (len(p), 3, 3)).copy()
    m = identify(kin, p, np.zeros_like(p), d, cov, degree=3)
    assert not m.residuals_explained
    size = np.linalg.norm(m.residual, axis=1)
    assert m.lack_of_fit_u() == pytest.approx((size.max() / np.sqrt(3),
                                               np.sqrt(np.mean(size**2)) / np.sqrt(3)))
    region = {a: kin.travel[a] for a in "XYZ"}
    tol = {"volumetric_max_um": 100.0, "volumetric_rms_um": 100.0}
    x = np.linspace(0.0, 1000.0, 200001)
    truth = {"volumetric max": np.abs(exx(x)).max() * 1e3,
             "volumetric rms": np.sqrt(np.mean(exx(x) ** 2)) * 1e3}
    checks = verdict(m, {}, tol, {"X": 100.0, "Y": 100.0, "Z": 100.0}, region)["checks"]
    for c in checks:
        miss = abs(c["value"] - truth[c["name"]])
        # the covariance part of u is unscaled (review 3, finding 15): Birge-scaled, it is
        # the u of the Birge factor alone
        u_birge = np.sqrt((c["u"] ** 2 - c["u_lack_of_fit"] ** 2) * m.cov_scale)
        print(f"\n{c['name']}: map {c['value']:.2f}, truth {truth[c['name']]:.2f} µm; "
              f"U {c['U']:.2f} (Birge alone {2 * u_birge:.2f}) µm")
        assert miss > 2 * u_birge  # the Birge factor alone does not cover the bias
        assert miss < c["U"]  # the lack-of-fit term does
    assert ("the volumetric u instead: the covariance without that factor and the lack of "
            "fit") in m.u_statement
    # the term travels with model.json; an older model.json without the residuals: no decision
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        data = to_json(m, "M", {"X": 100.0, "Y": 100.0, "Z": 100.0})
        path = f"{folder}/model.json"
        with open(path, "w", encoding="utf-8") as f:
            json.dump(data, f)
        back, _ = read_model(path)
        assert back.lack_of_fit_u() == pytest.approx(m.lack_of_fit_u())
        from app.uncertainty_scope import uncertainty_contents

        scope = uncertainty_contents(1e-4, 0.15, data["fit"])
        rows = {r["name"]: r["what"] for r in scope["included"]}
        assert f"max {m.residual_max_mm * 1e3:.2f} µm" in rows["model lack of fit"]
        # review 2, finding 12: the type says what was applied, not "from the stated σ: the
        # random part only" (the Birge ratio from the fit's own χ², the lack of fit systematic)
        birge = f"{np.sqrt(m.chi2 / m.dof):.3f}"
        assert f"Birge ratio sqrt(χ²/dof) = {birge}" in rows["Birge scaling"]
        assert f"scaled by the model fit's Birge ratio {birge}" in scope["type"], scope["type"]
        assert "the model's lack of fit (systematic" in scope["type"]
        assert "the random part only" not in scope["type"]
        del data["fit"]["residual_max_mm"], data["fit"]["residual_rms_mm"]
        with open(path, "w", encoding="utf-8") as f:
            json.dump(data, f)
        old, _ = read_model(path)
    assert old.lack_of_fit_u() is None and "not in u" in old.u_statement
    assert {c["decision"] for c in verdict(old, {}, tol)["checks"]} == {"undecided"}
    # an accepted fit (chi2 = dof, p ≈ 0.5) adds nothing, whatever its residuals
    import dataclasses

    ok = dataclasses.replace(m, chi2=float(m.dof))
    assert ok.residuals_explained and ok.lack_of_fit_u() == (0.0, 0.0)
