"""No confident wrong maps (issue 10, item 3), held against simulated truth through the real
network adjustment: the residual test's false-alarm rate and power, the seed-000 example,
a thin plan, extrapolation marks and refusals; and (item 1) no bias of the Z-axis rotations
and EB0Z through the adjustment.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers_maps import write_table
from scipy.stats import binom, norm
from threadpoolctl import threadpool_limits

from app.adjustment import SolveOptions, adjust
from app.adjustment.network import Network
from app.errormap.assess import assess
from app.errormap.identify import identify
from app.errormap.information import point_information
from app.errormap.model import AXES, COMPONENTS, SQUARENESS, Kinematics
from app.simulation import seed000
from drivers.sim.machine_model import ErrorModel

ROOT = Path(__file__).resolve().parents[1]
TRAVEL = {"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
CMM = Kinematics(("Y", "X", "Z"), (), TRAVEL, (0.0, 0.0, 0.0))
PITCH = {"X": 100.0, "Y": 100.0, "Z": 50.0}


def fit(res, degree: int, kin: Kinematics = CMM, offsets=None):
    p = res.network.nominal if offsets is None else res.network.nominal - offsets
    t = np.zeros_like(p) if offsets is None else offsets
    return identify(kin, p, t, res.correction, res.cov_points, degree, point_information(res))


def with_extra_error(sim, extra: np.ndarray):
    """The simulated readings of ``sim`` with the reflector displaced by ``extra`` (n, 3) mm
    at every point (the noise drawn by the simulation is kept)."""
    s = sim.stations[sim.obs_station]
    before = np.linalg.norm(sim.true_points[sim.obs_point] - s, axis=1)
    after = np.linalg.norm(sim.true_points[sim.obs_point] + extra[sim.obs_point] - s, axis=1)
    return replace(sim, distance=sim.distance + after - before,
                   true_points=sim.true_points + extra)


# --------------------------------------------------------------- the residual test


RUNS = 120
ALPHA = 0.05  # the residual test's level (ErrorMap.residuals_explained)


def test_residual_test_holds_its_false_alarm_rate_through_the_adjustment() -> None:
    """Rigid-body data (seed 000 without the square wave: the machine's smooth error only):
    the χ² of the fit with the adjusted points' full weight rejects at its 5 % level.

    The number of rejections in RUNS draws is binomial(RUNS, 0.05); the limits are its 0.05 %
    and 99.95 % quantiles (false-failure rate 0.1 %). With the block-diagonal point
    covariances of before, the median p-value was 0.998 (χ² about 0.6 of its dof): the
    test could not fail."""
    rejected, p_values = 0, []
    with threadpool_limits(limits=1, user_api="blas"):
        for seed in range(RUNS):
            res = adjust(seed000(square_wave_mm=0.0, seed=1000 + seed).network(), SolveOptions())
            m = fit(res, 2)
            p_values.append(m.p_value)
            rejected += not m.residuals_explained
    lo, hi = binom.ppf(0.0005, RUNS, ALPHA), binom.isf(0.0005, RUNS, ALPHA)
    print(f"\nresidual test: {rejected}/{RUNS} false alarms at alpha {ALPHA} (limits {lo:g}.."
          f"{hi:g}); median p {np.median(p_values):.2f}")
    assert lo <= rejected <= hi
    assert 0.3 < np.median(p_values) < 0.7  # p is uniform when the χ² is right


def test_a_small_non_rigid_error_fails_the_residual_test_through_the_adjustment() -> None:
    """A checkerboard of ±0.3 µm over each plane's points (no rigid-body model has it) fails the
    5 % test; p stays well above 1e-12, so a test at 1e-12 would pass it (mutation check)."""
    sim = seed000(square_wave_mm=0.0, seed=7)
    k = np.arange(len(sim.point_ids))
    extra = 0.3e-3 * np.where(k % 2 == 0, 1.0, -1.0)[:, None] * np.array([1.0, -1.0, 1.0])
    res = adjust(with_extra_error(sim, extra).network(), SolveOptions())
    m = fit(res, 2)
    assert not m.residuals_explained
    assert 1e-12 < m.p_value < 1e-3, m.p_value


# --------------------------------------------------------------- the seed-000 example


@pytest.mark.parametrize("degree", ["4", "3", "2"])
def test_seed000_example_is_refused(tmp_path, capsys, degree) -> None:
    """The seed-000 table (3 planes, one offset, a ±50 µm square wave in the coordinates):
    degree 4 (the default) would put EC0Y at about −0.03 rad (u 0.1 rad), degree 2 EB0Z at
    −1774 ± 5 µrad, moving the measured region by 3.6 mm against the reference. The map is
    refused in one line with what to change, exit 1, and nothing is written."""
    from app.cli import main

    out = tmp_path / "map"
    with pytest.raises(SystemExit) as info:
        main(["map", str(ROOT / "app/examples/seed000.csv"), "--machine",
              str(ROOT / "examples/machine-cmm.toml"), "--out", str(out), "--degree", degree])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 1
    assert len(err.splitlines()) == 1 and "map refused" in err and "lower --degree" in err
    assert not out.exists()


def test_a_refused_bspline_map_names_the_spans_not_the_degree(tmp_path, capsys) -> None:
    """The advice names the knob of the basis in use: a B-spline map has no --degree."""
    from app.cli import main

    out = tmp_path / "map"
    with pytest.raises(SystemExit) as info:
        main(["map", str(ROOT / "app/examples/seed000.csv"), "--machine",
              str(ROOT / "examples/machine-cmm.toml"), "--out", str(out), "--basis", "bspline",
              "--spans", "4"])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 1 and len(err.splitlines()) == 1 and "map refused" in err
    assert "fewer --spans" in err and "--degree" not in err
    assert not out.exists()


def test_seed000_square_wave_is_a_z_axis_error_to_a_rigid_body_model() -> None:
    """Why the residual test cannot fail the seed-000 square wave: it is constant on each of
    the three planes, so Z positioning and straightness (EZZ, EXZ, EYZ through three z
    positions) describe it exactly; the fit's χ² is the same with and without it."""
    chi2 = {}
    for wave in (0.0, 0.05):
        res = adjust(seed000(square_wave_mm=wave, seed=3).network(), SolveOptions())
        chi2[wave] = fit(res, 2).chi2
    assert chi2[0.05] == pytest.approx(chi2[0.0], rel=1e-3)


# --------------------------------------------------------------- a thin plan


def test_thin_plan_reports_as_determined_only_what_is_within_a_few_u_of_the_truth() -> None:
    """One offset, the seed-000 perimeter grid on 3 planes: the middle of the travel only.
    Truth: the simulator's bridge CMM. Every value reported as determined (component at a
    position inside the measured range, squareness) is within z u of the truth, z from
    Bonferroni over the values checked at a 0.1 % false-failure rate (about 4.9 for 400)."""
    truth = ErrorModel.default()
    zs = []
    for degree in (2, 3):
        worst, checked = 0.0, 0
        for seed in range(3):
            sim = seed000(square_wave_mm=0.0, cmm_error=False, seed=50 + seed)
            sim = with_extra_error(sim, truth.error(sim.commanded, np.zeros(3)))
            res = adjust(sim.network(), SolveOptions())
            m = fit(res, degree)
            sigma = float(np.sqrt(np.einsum("nii->ni", res.cov_points)).max())
            p = res.network.nominal
            claims = assess(m, p, np.zeros_like(p), res.correction, sigma, PITCH)
            assert claims.refusal is None
            for name in COMPONENTS:
                if not claims.determined(name):
                    continue
                lo, hi = claims.measured_range[name[2]]
                q = np.linspace(lo, hi, 7)
                value, u = m.component(name, q)
                z = np.abs(value - truth.component(name, q)) / u
                worst, checked = max(worst, float(z.max())), checked + len(q)
                zs += z.tolist()
            for s in SQUARENESS:
                if claims.determined(s):
                    value, u = m.scalar(s)
                    zs.append(abs(value - truth.squareness[s]) / u)
                    worst = max(worst, zs[-1])
                    checked += 1
        print(f"\nthin plan, degree {degree}: {checked} determined values, worst {worst:.2f} u")
        assert checked > 0
    limit = float(norm.isf(0.001 / 2 / len(zs)))  # Bonferroni over every value checked
    assert max(zs) < limit, (max(zs), limit)


# --------------------------------------------------------------- through the adjustment


STATIONS = np.array([[-400, -300, -1300], [1900, -350, -900], [1850, 1500, -1200],
                     [-350, 1550, -700], [750, -500, -1500.0]])
OFFSETS4 = np.array([(0.0, 0.0, -100.0), (120.0, 0.0, -100.0), (0.0, 120.0, -100.0),
                     (-80.0, -80.0, -40.0)])


def network_of(truth: ErrorModel, rng, sigma_offset=1e-4, sigma_ppm=0.15):
    """5 × 5 × 5 grid, 4 reflector offsets, 5 stations, relative distances (one dead path per
    station and offset): the readings straight from the truth plus instrument noise."""
    axes = [np.linspace(lo + 100, hi - 100, 5) for lo, hi in TRAVEL.values()]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    commanded = np.concatenate([grid] * len(OFFSETS4))
    offsets = np.repeat(OFFSETS4, len(grid), axis=0)
    actual = np.concatenate([truth.actual(grid, o) for o in OFFSETS4])
    n = len(commanded)
    segments = [(k, j) for k in range(len(STATIONS)) for j in range(len(OFFSETS4))]
    obs_point, obs_segment, observed = [], [], []
    for g, (k, j) in enumerate(segments):
        pts = np.arange(j * len(grid), (j + 1) * len(grid))
        rng_mm = np.linalg.norm(actual[pts] - STATIONS[k], axis=1)
        reading = rng_mm - (200.0 + 10 * g) + (sigma_offset + sigma_ppm * 1e-6 * rng_mm) * \
            rng.standard_normal(len(pts))
        obs_point.append(pts)
        obs_segment.append(np.full(len(pts), g))
        observed.append(reading)
    net = Network([f"P{i}" for i in range(n)], commanded + offsets,
                  [f"S{k + 1}" for k in range(len(STATIONS))],
                  [f"S{k + 1}-{j}" for k, j in segments], np.array([k for k, _ in segments]),
                  np.concatenate(obs_point), np.concatenate(obs_segment),
                  np.concatenate(observed), relative=True)
    return net, offsets


END_TO_END_DRAWS = 8


def test_no_bias_through_the_network_adjustment() -> None:
    """The issue's case: a bridge CMM, 5×5×5 grid, 4 offsets, 5 stations; before the frame fix
    EBZ, ECZ, EXZ and EB0Z were 75-135 standard errors off over noise draws. Over 8 draws the
    mean of every component is within 4.56 standard errors of the truth (Bonferroni over
    <= 200 samples, false-failure rate 0.1 %), and no map is refused or loses a component."""
    truth = ErrorModel.default()
    rng = np.random.default_rng(4)
    limit = float(norm.isf(0.001 / 2 / 200))
    values, us, margins = [], [], []
    with threadpool_limits(limits=1, user_api="blas"):
        for _ in range(END_TO_END_DRAWS):
            net, offsets = network_of(truth, rng)
            res = adjust(net, SolveOptions())
            m = fit(res, 3, offsets=offsets)
            p = net.nominal - offsets
            sigma = float(np.sqrt(np.einsum("nii->ni", res.cov_points)).max())
            claims = assess(m, p, offsets, res.correction, sigma, PITCH)
            assert claims.refusal is None
            assert all(claims.determined(n) for n in (*COMPONENTS, *SQUARENESS))
            margins.append((claims.bound_mm / claims.model_u_max_mm,
                            claims.rigid_max_mm / claims.bound_mm,
                            claims.model_max_mm / claims.bound_mm))
            row, urow = [], []
            for name in COMPONENTS:
                q = np.linspace(*TRAVEL[name[2]], 9)
                q = q[q != 0.0]  # the reference: zero there by construction
                v, u = m.component(name, q)
                row += list(v - truth.component(name, q))
                urow += list(u)
            for s in SQUARENESS:
                v, u = m.scalar(s)
                row.append(v - truth.squareness[s])
                urow.append(u)
            values.append(row)
            us.append(urow)
    diff, u = np.array(values), np.array(us).mean(axis=0)
    z = diff.mean(axis=0) / (u / np.sqrt(END_TO_END_DRAWS))
    labels = [f"{n}@{i}" for n in COMPONENTS for i in range(8)] + list(SQUARENESS)
    worst = int(np.argmax(np.abs(z)))
    focus = {n: float(np.max(np.abs(z[[i for i, lab in enumerate(labels)
                                       if lab.split("@")[0] == n]])))
             for n in ("EBZ", "ECZ", "EXZ", "EB0Z")}
    print(f"\nthrough the adjustment: max |bias| {abs(z[worst]):.2f} SE ({labels[worst]}); "
          + ", ".join(f"{k} {v:.2f}" for k, v in focus.items())
          + f"; B / model u >= {min(x[0] for x in margins):.1f} (refused below 3), rigid part "
          f"/ B <= {max(x[1] for x in margins):.2f} (refused above 5), model / B <= "
          f"{max(x[2] for x in margins):.2f} (refused above 2)")
    assert abs(z[worst]) < limit, labels[worst]


# --------------------------------------------------------------- extrapolation, the CLI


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
pitch = 50.0
[kinematics]
tool_chain = ["Y", "X", "Z"]
work_chain = []
reference = { X = 0.0, Y = 0.0, Z = 0.0 }
[controller]
kind = "manual"
"""


def test_extrapolation_is_marked_and_predict_refuses_it(tmp_path, capsys) -> None:
    from app.cli import main

    truth = ErrorModel.default()
    net, offsets = network_of(truth, np.random.default_rng(9))
    csv = write_table(tmp_path / "m.csv", net, net.nominal - offsets, offsets)
    machine = tmp_path / "machine.toml"
    machine.write_text(MACHINE)
    out = tmp_path / "map"
    with pytest.raises(SystemExit) as info:
        main(["map", str(csv), "--machine", str(machine), "--degree", "3", "--out", str(out)])
    text, err = capsys.readouterr()
    assert info.value.code == 0, err
    assert "warning: extrapolated" in text and "X 100..1400" in text
    comps = pd.read_csv(out / "components.csv", comment="#")
    x = comps[comps.component == "EXX"]
    outside = (x.position < 100) | (x.position > 1400)
    assert (x.extrapolated == outside.astype(int)).all() and outside.any()
    assert (x.determined == 1 - x.extrapolated).all()
    vol = pd.read_csv(out / "volumetric.csv", comment="#")
    assert vol.extrapolated.any() and not vol.extrapolated.all()
    model = json.loads((out / "model.json").read_text())
    assert model["measured_range_mm"]["X"] == [100.0, 1400.0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["measured_range_mm"]["Z"] == [-900.0, -100.0]
    assert all(summary["determined"].values())
    # the map's fit weighs the points with their full covariance (block-diagonal: ~0.6 of it)
    expected = fit(adjust(net, SolveOptions()), 3, offsets=offsets).chi2
    assert summary["fit"]["chi2"] == pytest.approx(expected, rel=1e-3)

    at = tmp_path / "at.csv"
    at.write_text("x,y,z\n700,600,-500\n50,600,-500\n")
    with pytest.raises(SystemExit) as info:
        main(["predict", str(out / "model.json"), "--at", str(at)])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 2 and len(err.splitlines()) == 1
    assert "line 3" in err and "outside the measured X range 100..1400" in err
    with pytest.raises(SystemExit) as info:
        main(["predict", str(out / "model.json"), "--at", str(at), "--extrapolate"])
    assert info.value.code == 0
    pred = pd.read_csv(__import__("io").StringIO(capsys.readouterr().out), comment="#")
    assert pred.extrapolated.tolist() == [0, 1]


@pytest.mark.parametrize("flag", ["--sigma-offset", "--sigma-ppm"])
@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_map_refuses_bad_sigmas_like_solve(tmp_path, capsys, flag, value) -> None:
    from app.cli import main

    with pytest.raises(SystemExit) as info:
        main(["map", str(ROOT / "app/examples/seed000.csv"), "--machine",
              str(ROOT / "examples/machine-cmm.toml"), "--out", str(tmp_path / "m"),
              f"{flag}={value}"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and flag in err and "geometry" not in err
    assert not (tmp_path / "m").exists()


def test_measured_range_and_axes_agree() -> None:
    assert tuple(TRAVEL) == AXES
