"""One u for the volumetric figure of a map whose model fit is rejected (review 2, finding 11).

Two sessions of a machine tool whose X axis carries a 300 mm wave (3 µm) beside its
polynomial errors, built from journal records of simulated readings (new noise and dead paths
each), mapped at degree 2: the wave is an error field the model cannot represent, so the map's
χ² test rejects and the volumetric u holds the lack-of-fit term (max residual / √3,
app/errormap/identify.py ``lack_of_fit_u``) besides the Birge-scaled covariance. The verdict
(HTML report), the demo's verdict lines, summary.json, ``volmap compare``, ``volmap history``
and the ``volmap export`` console must all state that one u of the one figure
(app/errormap/volumetric.py ``volumetric_with_u``); before, summary.json, compare, history and
export stated the covariance part only (0.60 against 1.72 µm in the finding).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from app.simulation import _build
from drivers.sim.machine_model import ErrorModel
from tests.helpers_machines import VMC

TOLERANCES = "\n[tolerances]\nvolumetric_max_um = 60.0\nvolumetric_rms_um = 40.0\n"
MACHINE_TOML = VMC + TOLERANCES
REF = (0.0, 0.0, 0.0)
TRUTH = ErrorModel(("Z",), ("Y", "X"), {"EXX": (25e-6, -2e-9), "EYY": (-20e-6,),
                                        "EZZ": (15e-6,), "EBX": (-6e-9,)}, {"EC0Y": 30e-6}, REF)
WAVE_MM, WAVELENGTH_MM = 2e-3, 300.0
OFFSETS = [(0.0, 0.0, -100.0), (100.0, 0.0, -100.0), (0.0, 100.0, -100.0)]
STATIONS = np.array([[-300.0, -250.0, -600.0], [1100.0, -200.0, -350.0],
                     [1050.0, 800.0, -700.0], [-250.0, 750.0, -200.0]])
SIGMA = {"sigma_offset": 1e-4, "sigma_ppm": 0.15}


def _geometry() -> tuple[np.ndarray, np.ndarray]:
    """9 × 3 × 2 commanded positions (9 along X, so the wave shows between them) at every
    reflector offset: (commanded, offset), mm."""
    axes = [np.linspace(50.0, 750.0, 9), np.linspace(50.0, 450.0, 3),
            np.linspace(-450.0, -50.0, 2)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    p = np.concatenate([grid] * len(OFFSETS))
    t = np.concatenate([np.tile(o, (len(grid), 1)) for o in OFFSETS])
    return p, t


def _plan(p: np.ndarray) -> str:
    grid = ", ".join(f"[{x:g}, {y:g}, {z:g}]" for x, y, z in p[: len(p) // len(OFFSETS)])
    offsets = "".join(f'\n[[offsets]]\nname = "T{j + 1}"\nt = [{o[0]}, {o[1]}, {o[2]}]\n'
                      for j, o in enumerate(OFFSETS))
    return (f'machine = "machine.toml"\n\n[grid]\npattern = "list"\npoints = [{grid}]\n'
            f"{offsets}\n[measure]\nsigma_offset_mm = 0.0001\nsigma_ppm = 0.15\n")


def records(seed: int, started: float, wave: bool = True) -> list[dict]:
    """Journal records (a start record, then one per reading) of simulated readings of the
    machine :data:`TRUTH`, with the X wave or without it."""
    rng = np.random.default_rng(seed)
    p, t = _geometry()
    g = len(p) // len(OFFSETS)
    actual = np.concatenate([TRUTH.actual(p[j * g:(j + 1) * g], o)
                             for j, o in enumerate(OFFSETS)])
    if wave:
        actual[:, 0] += WAVE_MM * np.sin(2 * np.pi * p[:, 0] / WAVELENGTH_MM)
    ids = [f"P{i:03d}@T{i // g + 1}" for i in range(len(p))]
    sim = _build("lack-of-fit", {**SIGMA, "relative": True, "noise": 1.0}, ids,
                 np.zeros(len(p), int), p, p + t, actual, STATIONS,
                 rng.uniform(150.0, 450.0, len(STATIONS)), rng)
    out = [{"type": "start", "distance": "relative", "machine": "VMC 850", "time": started}]
    for j, (i, s) in enumerate(zip(sim.obs_point, sim.obs_segment, strict=True)):
        station = sim.station_ids[sim.segment_station[s]]
        out.append({"type": "reading", "key": f"{station}:{ids[i]}", "station": station,
                    "segment": sim.segment_ids[s], "point": ids[i],
                    **dict(zip("xyz", p[i].tolist(), strict=True)),
                    **dict(zip(("tx", "ty", "tz"), t[i].tolist(), strict=True)),
                    "distance": float(sim.distance[j])})
    return out


def solved_and_mapped(session: Path, readings: list[dict]) -> Path:
    """``session`` built from the journal records ``readings``, solved and mapped at degree
    2 (into ``session``'s folder, STEM.map)."""
    from app.session import build_session
    from tests.test_run import volmap

    build_session(readings, session, MACHINE_TOML, _plan(_geometry()[0]))
    assert volmap("solve", session) == 0
    assert volmap("map", session, "--degree", "2", "--out",
                  session.with_suffix(".map")) == 0
    return session


def _session(folder: Path, seed: int, started: float) -> Path:
    """A session of the waved machine (journal records of simulated readings), solved and
    mapped at degree 2."""
    return solved_and_mapped(folder / f"s{seed}.h5", records(seed, started))


@pytest.fixture(scope="module")
def rejected(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("lack_of_fit")
    (folder / "machine.toml").write_text(MACHINE_TOML, encoding="utf-8")
    a = _session(folder, 1, 1796112000.0)  # 2026-12-01T08:00:00Z (epoch s)
    b = _session(folder, 2, 1796716800.0)  # a week later
    return {"folder": folder, "a": a, "b": b}


def _figure(session: Path) -> dict:
    """The one function's figure of the session's stored map (model.json's own numbers)."""
    from app.errormap.volumetric import volumetric_with_u
    from reports.data import load_map, measured_region

    s = load_map(session)
    return volumetric_with_u(s.model, (s.data.get("kinematics") or {}).get("pitch"),
                             measured_region(s.model, s.data))


def test_every_output_states_the_one_u_of_a_rejected_fit(rejected, capsys) -> None:
    """The verdict (report), the demo's verdict lines, summary.json, compare, history and the
    export console give the volumetric max of the measured region with u = sqrt(u_cov² +
    (max residual / √3)²), recomputed here from summary.json's own fit record; u_cov alone is
    15 % smaller or more (2.07 against 2.50 µm), so an output that drops the term fails
    (planted: compare and history with the covariance part only, as before the fix — each
    fails)."""
    from app.cli import main
    from app.cli.demo import _verdict
    from tests.test_run import volmap
    from tests.test_traceability import visible

    folder, a, b = rejected["folder"], rejected["a"], rejected["b"]
    fig_a, fig_b = _figure(a), _figure(b)
    summary = json.loads((folder / "s2.map" / "summary.json").read_text())
    fit, vol = summary["fit"], summary["volumetric_mm"]
    assert not fit["residuals_explained"] and fit["covariance_scale"] > 1.0, fit
    lof = fit["residual_max_mm"] / np.sqrt(3.0) * 1e3
    assert fig_b["lack_of_fit"] == "included" and fig_b["u_lof_max_um"] == pytest.approx(lof)
    u = float(np.hypot(fig_b["u_max_cov_um"], lof))
    print(f"\nB: max {fig_b['max_um']:.2f} µm, u {u:.3f} µm of which covariance "
          f"{fig_b['u_max_cov_um']:.3f}, lack of fit {lof:.3f}")
    assert fig_b["u_max_um"] == pytest.approx(u, rel=1e-12)
    assert u > 1.15 * fig_b["u_max_cov_um"]  # the term shows at the printed 2 decimals
    # summary.json
    assert vol["grid_u_max_measured_region"] * 1e3 == pytest.approx(u, rel=1e-9)
    assert vol["grid_u_lack_of_fit_max"] * 1e3 == pytest.approx(lof, rel=1e-9)
    assert summary["datum"]["datum_free_u_max_mm"] * 1e3 > lof  # the term is in it too
    # the report's verdict and the demo's verdict lines
    assert volmap("report", b, "-o", folder / "b.html") == 0
    text = visible((folder / "b.html").read_text(encoding="utf-8"))
    row = f"{fig_b['max_um']:.2f} {u:.2f} {2 * u:.2f} 60.00 µm volumetric_max_um"
    assert row in text, text[text.index("volumetric max"):][:400]
    demo = {c["name"]: c for c in _verdict(b)["checks"]}
    assert demo["volumetric max"]["U"] == pytest.approx(2 * u, rel=1e-9)
    # compare (A earlier, B later) and history
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["compare", str(a), str(b), "--json"])
    result = json.loads(capsys.readouterr().out)
    cv = result["volumetric"]
    assert cv["u_grid_max_b"] == pytest.approx(u, rel=1e-9)
    assert cv["u_grid_max_a"] == pytest.approx(fig_a["u_max_um"], rel=1e-9)
    assert fig_a["u_max_um"] > 1.15 * fig_a["u_max_cov_um"]
    assert cv["u_comb_of_max"] == pytest.approx(np.hypot(fig_a["u_max_um"], u), rel=1e-9)
    assert cv["lack_of_fit_b"] == "included"
    with pytest.raises(SystemExit):
        main(["compare", str(a), str(b)])
    assert "B's model fit was rejected: its volumetric u includes the model's lack of fit" in \
        capsys.readouterr().out
    assert volmap("history", a, b, "-o", folder / "h.html", "--json") == 0
    rows = json.loads(capsys.readouterr().out)["maps"]
    assert [r["volumetric_u_max_um"] for r in rows] == pytest.approx(
        [fig_a["u_max_um"], u], rel=1e-9)
    # the export console: the volumetric max there with its U, and the largest U holds the term
    assert volmap("export", b, "--format", "grid", "-o", folder / "grid",
                  "--allow-undetermined") == 0  # the tool axis Z: one offset height
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "the map itself" in ln)
    assert f"its volumetric max there {fig_b['max_um']:.2f} ± {2 * u:.2f} um (U)" in line, line
    assert "with the model's lack of fit: its fit was rejected" in line
    largest = float(line.split("U = 2u up to ")[1].split(" um")[0])
    assert largest >= 2 * lof


def test_the_thermal_share_and_the_passed_fit_leave_u_alone(rejected) -> None:
    """``lack_of_fit=False`` gives the covariance part of the covariance given (a Type B
    share is stated without the term); with the term, the covariance part is the one without
    the Birge factor (review 3, finding 15: this session holds no Type B term, so it is the
    Birge-scaled part / sqrt(chi2/dof)); and a map whose fit passes has no term: u is the
    covariance's."""
    from app.errormap.volumetric import figure_model, volumetric_with_u
    from reports.data import load_map, measured_region

    s = load_map(rejected["b"])
    pitch, region = s.data["kinematics"]["pitch"], measured_region(s.model, s.data)
    alone = volumetric_with_u(figure_model(s.model), pitch, region, lack_of_fit=False)
    whole = volumetric_with_u(s.model, pitch, region)
    assert alone["u_max_um"] == pytest.approx(whole["u_max_cov_um"])
    scaled = volumetric_with_u(s.model, pitch, region, lack_of_fit=False)
    assert s.model.cov_type_b is None and s.model.cov_scale > 1.0
    assert scaled["u_max_um"] == pytest.approx(whole["u_max_cov_um"] * np.sqrt(
        s.model.cov_scale), rel=1e-9)
    assert alone["u_max_um"] < whole["u_max_um"] and "lack_of_fit" not in alone
    import dataclasses

    passed = dataclasses.replace(s.model, chi2=float(s.model.dof))  # p ≈ 0.5
    explained = volumetric_with_u(passed, pitch, region)
    assert explained["lack_of_fit"] == "explained" and explained["u_lof_max_um"] == 0.0
    assert explained["u_max_um"] == explained["u_max_cov_um"]


def test_what_u_contains_says_the_data_scaled_it_and_the_lack_of_fit(rejected) -> None:
    """Review 2, finding 12: for the rejected fit, the scope of u never says "from the stated σ:
    the random part only": the type names the Birge scaling (Type A, from these data) and the
    lack of fit (systematic), the instrument-noise row says u was scaled, the lack-of-fit row
    says where the term is; the CSV files' comments say their per-position u was scaled and do
    not hold the term. A fit and a network that pass give no such note."""
    from app.uncertainty_scope import csv_note

    folder = rejected["folder"]
    summary = json.loads((folder / "s2.map" / "summary.json").read_text())
    birge = f"{np.sqrt(summary['fit']['covariance_scale']):.3f}"
    scope = summary["uncertainty_contents"]
    rows = {r["name"]: r["what"] for r in scope["included"]}
    assert "the random part only" not in scope["type"]
    assert f"scaled by the model fit's Birge ratio {birge} (from these data's residuals, " \
        "Type A)" in scope["type"] and "the model's lack of fit (systematic, in the " \
        "volumetric max and RMS)" in scope["type"], scope["type"]
    assert f"in u scaled by the model fit's Birge ratio {birge}" in rows["instrument noise"]
    assert "in the volumetric max and RMS (the verdict's checks, summary.json's grid_u_*, " \
        "compare, history, export) only" in rows["model lack of fit"]
    r_max = summary["fit"]["residual_max_mm"] * 1e3
    for name in ("components.csv", "volumetric.csv"):
        with open(folder / "s2.map" / name, encoding="utf-8") as f:
            notes = [line for line in f if line.startswith("#")]
        said = [n for n in notes if "u here:" in n]
        assert len(said) == 1, notes
        assert f"scaled by the model fit's Birge ratio {birge}" in said[0]
        assert f"the model's lack of fit (max residual {r_max:.2f} um / sqrt 3) is not in " \
            "these u" in said[0]
    assert csv_note({"covariance_scale": 1.0, "residuals_explained": True},
                    {"sigma0": 0.97, "covariance_scale": 1.0, "dof": 192}) == ""
    assert csv_note({"covariance_scale": 1.0, "residuals_explained": True},
                    {"sigma0": 2.5, "covariance_scale": 6.25, "dof": 192}).startswith(
        "u here: scaled by the network's sigma0 = 2.500")


#: Repeated measurements of the Monte Carlo below: the sample sd of 60 normal draws has
#: sd/σ in [0.71, 1.31] (χ²(59), two-sided 0.1 %), which a Birge factor of 3 is far outside.
DRAWS = 60


def test_the_volumetric_u_of_a_rejected_fit_is_the_spread_and_the_bias(capsys) -> None:
    """Review 3, finding 15: a rejected fit's volumetric u holds its residuals once — the
    covariance without the Birge factor for the noise, the lack of fit (max residual / √3)
    for the error field the model cannot represent — against repeated simulated measurements
    of a bridge CMM (tests/helpers_maps.py: 500 points, σ 0.46 µm per coordinate) whose Y
    carries a wave along X (3 µm, 600 mm) that the degree-3 model cannot represent: every fit
    is rejected, Birge ratio ≈ 3.

    Truth: the machine's own volumetric max over the measured region (the same nodes and
    refinement, of the true field). Held: (1) the covariance part of u is the spread of the
    found max over the draws (sd / u within the χ²(DRAWS − 1) limits of 0.1 % two-sided) —
    the Birge-scaled covariance (before the fix: both counted) gives sd / u ≈ 0.3;
    (2) u covers the error: mean((found − true)²) / mean(u²) ≤ χ²_{0.999}(DRAWS) / DRAWS
    (one-sided 0.1 %; for a given mean square the central case is the widest) — the Birge
    factor alone, without the lack of fit, gives ≈ 3 (the bias, 1.1 µm, is no noise).
    Planted both ways by hand: with_lack_of_fit on the Birge-scaled figure fails (1); the
    Birge-scaled covariance without the term fails (2)."""
    import dataclasses

    from scipy.special import chdtrc
    from scipy.stats import chi2

    from app.errormap.identify import FIT_TEST_ALPHA, identify
    from app.errormap.model import design
    from app.errormap.volumetric import max_and_rms, region_axes, volumetric_with_u
    from drivers.sim.machine_model import ErrorModel as Truth
    from tests.helpers_maps import OFFSETS4, SIGMA, _geometry, _kin

    truth = Truth.default()
    grid, p, t = _geometry()
    kin = _kin(truth)

    def wave(q: np.ndarray) -> np.ndarray:  # mm: Y's error along X, not a polynomial
        out = np.zeros((len(q), 3))
        out[:, 1] = 3e-3 * np.sin(2 * np.pi * q[:, 0] / 600.0)
        return out

    error = np.concatenate([truth.error(grid, np.array(o)) for o in OFFSETS4]) + wave(p)
    rng = np.random.default_rng(20261222)
    cov = np.tile(np.eye(3) * SIGMA**2, (len(p), 1, 1))
    region = {"X": (50.0, 1450.0), "Y": (50.0, 1150.0), "Z": (-950.0, -50.0)}
    pitch = {"X": 100.0, "Y": 100.0, "Z": 50.0}
    d0 = error + SIGMA * rng.standard_normal(error.shape)
    first = identify(kin, p, t, d0, cov, 3)
    # the later draws by the first's linear estimator (the design does not depend on the
    # noise) with identify's own Birge rule; the first draw made so equals identify's map
    A = design(kin, first.params, p, t).reshape(-1, len(first.params))
    estimator, cov0 = np.linalg.solve(A.T @ A, A.T), first.cov / first.cov_scale

    def drawn(d: np.ndarray):
        coef = estimator @ d.ravel()
        r = d - (A @ coef).reshape(-1, 3)
        chi = float(np.sum(r**2) / SIGMA**2)
        s = chi / first.dof if (chdtrc(first.dof, chi) <= FIT_TEST_ALPHA
                                and chi > first.dof) else 1.0
        return dataclasses.replace(first, coef=coef, cov=cov0 * s, residual=r, chi2=chi,
                                   cov_scale=s, residual_max_mm=None, residual_rms_mm=None)

    again = drawn(d0)
    assert np.allclose(again.coef, first.coef, rtol=0, atol=1e-12)
    assert again.cov_scale == pytest.approx(first.cov_scale, rel=1e-9)
    assert again.residual_max_mm == pytest.approx(first.residual_max_mm, rel=1e-9)
    true_max = max_and_rms(lambda q: truth.error(q, np.zeros(3)) + wave(q),
                           region_axes(first, pitch, region))["max"] * 1e3
    found, u, u_cov, birge = [], [], [], []
    for j in range(DRAWS):
        m = again if j == 0 else drawn(error + SIGMA * rng.standard_normal(error.shape))
        f = volumetric_with_u(m, pitch, region)
        assert f["lack_of_fit"] == "included"  # every fit rejected
        found.append(f["max_um"])
        u.append(f["u_max_um"])
        u_cov.append(f["u_max_cov_um"])
        birge.append(np.sqrt(m.cov_scale))
    found, u, u_cov = np.array(found), np.array(u), np.array(u_cov)
    err = found - true_max
    ratio = float(np.std(found, ddof=1) / np.sqrt(np.mean(u_cov**2)))
    lo, hi = (float(np.sqrt(chi2.ppf(q, DRAWS - 1) / (DRAWS - 1))) for q in (5e-4, 1 - 5e-4))
    covered = float(np.mean(err**2) / np.mean(u**2))
    limit = float(chi2.isf(1e-3, DRAWS) / DRAWS)
    with capsys.disabled():
        print(f"\n{DRAWS} draws: true max {true_max:.2f} µm, found − true {err.mean():+.2f} "
              f"± {err.std(ddof=1):.3f} µm (mean ± sd); u_cov {np.mean(u_cov):.3f} µm "
              f"(sd / u_cov {ratio:.3f} in [{lo:.2f}, {hi:.2f}]), u {np.mean(u):.2f} µm "
              f"(mean square error / u² {covered:.3f} ≤ {limit:.2f}); Birge ratio "
              f"{np.mean(birge):.2f}")
    assert lo < ratio < hi
    assert covered <= limit


def test_the_birge_factor_comes_out_of_the_fit_not_out_of_a_type_b_term(rejected,
                                                                        tmp_path) -> None:
    """figure_model takes the Birge factor out of the fit's own covariance only: a Type B
    term added after the fit (app/errormap/scale.py with_type_b: the tracker scale, the
    scales' expansion) stays whole, also after model.json is written and read again."""
    from app.errormap.io import read_model, write_model
    from app.errormap.scale import with_type_b
    from app.errormap.volumetric import figure_model
    from reports.data import load_map

    m = load_map(rejected["b"]).model
    rng = np.random.default_rng(3)
    G = rng.normal(0.0, 1e-3, (len(m.coef), 2))
    cx = np.array([[2.0, 0.5], [0.5, 1.0]]) * 1e-2
    with_b = with_type_b(m, G, cx)
    expected = m.cov / m.cov_scale + G @ cx @ G.T
    assert np.allclose(figure_model(with_b).cov, expected, rtol=1e-10, atol=1e-24)
    write_model(with_b, "VMC 850", tmp_path / "model.json")
    back, _ = read_model(tmp_path / "model.json")
    assert np.allclose(figure_model(back).cov, expected, rtol=1e-10, atol=1e-24)
    # re-referenced (app/errormap/datum.rereference) the factor goes along: the datum-free u,
    # which no reference changes, stays (planted: the factor dropped there: u 0.26 -> 0.15 µm)
    from app.errormap.datum import datum_free_with_u, rereference

    big = with_type_b(m, G * 3e-3, cx)  # a Type B term of about the fit's own u (0.15 µm)
    before = datum_free_with_u(figure_model(big))["u_max_um"]
    moved = datum_free_with_u(figure_model(rereference(big, (750.0, 600.0, -500.0))))
    assert moved["u_max_um"] == pytest.approx(before, rel=1e-6)
    # a fit that passed: no factor taken out
    passed = dataclasses.replace(with_b, chi2=float(m.dof), cov_scale=1.0)
    assert figure_model(passed) is passed


def test_the_datum_free_and_the_recheck_u_count_the_residuals_once(rejected) -> None:
    """The datum-free figures (summary.json ``datum``, a re-check's verdict figure) and the
    export's "as a re-check map shows it" (app/errormap/datum.residual_free_with_u) take the
    covariance without the Birge factor (figure_model, held against the spread above) and the
    lack of fit once: u = sqrt(u_cov'² + (max residual / √3)²). With the Birge-scaled
    covariance u_cov is 3 times larger here, so either output with it fails (planted: each
    without figure_model, as before the fix: fails)."""
    from app.errormap.datum import datum_free_with_u, residual_free_with_u
    from app.errormap.volumetric import figure_model, region_axes
    from reports.data import load_map, measured_region

    folder, b = rejected["folder"], rejected["b"]
    summary = json.loads((folder / "s2.map" / "summary.json").read_text())
    s = load_map(b)
    pitch = (s.data.get("kinematics") or {}).get("pitch")
    region = measured_region(s.model, s.data)
    fit, z = summary["fit"], summary["datum"]
    lof = fit["residual_max_mm"] / np.sqrt(3.0) * 1e3
    once = datum_free_with_u(figure_model(s.model), pitch, region)
    twice = datum_free_with_u(s.model, pitch, region)
    assert twice["u_max_um"] > 2.5 * once["u_max_um"]  # the Birge ratio, ≈ 3
    u = float(np.hypot(once["u_max_um"], lof))
    assert np.hypot(twice["u_max_um"], lof) > 1.05 * u  # the outputs can tell
    assert z["datum_free_max_mm"] * 1e3 == pytest.approx(once["max_um"], rel=1e-9)
    assert z["datum_free_u_max_mm"] * 1e3 == pytest.approx(u, rel=1e-9)
    zero = residual_free_with_u(s.model, region_axes(s.model, pitch, region), np.zeros(3),
                                lambda p: np.zeros((len(p), 3)))
    assert zero["max"] * 1e3 == pytest.approx(once["max_um"], rel=1e-9)
    assert zero["u_max"] * 1e3 == pytest.approx(u, rel=1e-9)
