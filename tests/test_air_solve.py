"""--air edlen: uncompensated interferometer readings corrected per reading (modified Edlén)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.air import refractive_index
from app.cli import main
from app.simulation import seed000


def with_air_columns(sim, path, t, p, h):
    """``sim``'s measurement table at ``path`` with a temperature, pressure and humidity column
    (°C, Pa, %) per reading."""
    sim.to_csv(path)
    lines = path.read_text().splitlines()
    head = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    lines[head] += ",temperature,pressure,humidity"
    for k, i in enumerate(range(head + 1, len(lines))):
        lines[i] += f",{t[k]:.6f},{p[k]:.1f},{h[k]:.1f}"
    path.write_text("\n".join(lines) + "\n")
    return path


def uncompensated(tmp_path, drift_c: float):
    """Seed-000 readings as an uncompensated interferometer counts them, with the air's
    temperature drifting by ``drift_c`` over the run: l_opt = n (L - d) (dead path alike)."""
    sim = seed000(noise=0.0)
    n_obs = len(sim.distance)
    t = 20.0 + drift_c * np.linspace(0.0, 1.0, n_obs)
    p, h = np.full(n_obs, 101325.0), np.full(n_obs, 50.0)
    n = refractive_index(t, p, h)
    rng = np.linalg.norm(sim.true_points[sim.obs_point] - sim.stations[sim.obs_segment], axis=1)
    dead_opt = sim.dead_path * refractive_index(20.0, 101325.0, 50.0)
    sim.distance[:] = n * rng - dead_opt[sim.obs_segment]  # |p - S| = (d + l) / n
    path = with_air_columns(sim, tmp_path / "uncompensated.csv", t, p, h)
    return sim, path


def solve(path, out, *flags):
    with pytest.raises(SystemExit) as info:
        main(["solve", str(path), "--out", str(out), "--json", *flags])
    return info.value.code


def test_edlen_removes_the_air_from_uncompensated_readings(tmp_path, capsys) -> None:
    sim, path = uncompensated(tmp_path, drift_c=2.0)
    assert solve(path, tmp_path / "raw") == 0
    raw = json.loads(capsys.readouterr().out)
    assert solve(path, tmp_path / "edlen", "--air", "edlen") == 0
    fixed = json.loads(capsys.readouterr().out)
    assert fixed["air"].startswith("edlen")
    assert fixed["rms_residual_mm"] < 1e-7 < raw["rms_residual_mm"]  # the 2 ppm drift
    # 270 ppm of air scale the whole network: without Edlén the points come out wrong by
    # ~0.1 mm (a homothety the interferometer cannot tell from the machine); with it they are
    # exact again (noise-free), up to the datum's rigid motion
    import pandas as pd
    from test_adjustment import rigid_residual  # tests/ is on sys.path (rootdir-relative)

    for name, limit in (("raw", None), ("edlen", 1e-6)):
        pts = pd.read_csv(tmp_path / name / "points.csv", comment="#")
        found = pts[["dx", "dy", "dz"]].to_numpy()
        err = np.abs(rigid_residual(found - sim.true_correction, sim.nominal)).max()
        if limit is None:
            assert err > 0.01
        else:
            assert err < limit


def test_edlen_needs_air_data(tmp_path, capsys) -> None:
    sim = seed000(seed=1)
    path = tmp_path / "no_air.csv"
    sim.to_csv(path)
    assert solve(path, tmp_path / "o", "--air", "edlen") == 2
    err = capsys.readouterr().err
    assert "temperature" in err and len(err.strip().splitlines()) == 1


def test_monte_carlo_of_uncompensated_readings_follows_the_reported_u(tmp_path,
                                                                      capsys) -> None:
    """``--air edlen --monte-carlo``: the copies must be the adjusted readings plus noise,
    times each reading's air index (app/adjustment/montecarlo.py). Copies given the geometric
    lengths instead are 270 ppm short, a network ~0.1 mm smaller: ratios of 50 … 160
    (tests/test_montecarlo_core.py), far over the bound here.

    Seed 000 with its noise (seed 4), the readings an uncompensated interferometer counts
    under a 2 °C drift. Every coordinate's empirical / reported 1-sigma (monte_carlo.csv
    against points.csv) inside the two-sided interval of sqrt(χ²_R/R), R = 20, Bonferroni over
    the 108 coordinates at α = 0.001 (each coordinate of the linearised adjustment is normal:
    its mean square over R independent copies is exactly χ²_R/R times its variance), so a
    false-alarm rate ≤ 0.1 % (fixed seed 7: it either passes or fails, always). Every u ratio
    of the summary is then inside the same interval (u² is a weighted mean of the coordinates'
    squares)."""
    import pandas as pd
    from scipy.stats import chi2

    sim = seed000(seed=4)
    n_obs = len(sim.distance)
    t = 20.0 + 2.0 * np.linspace(0.0, 1.0, n_obs)
    p, h = np.full(n_obs, 101325.0), np.full(n_obs, 50.0)
    sim.distance[:] = refractive_index(t, p, h) * sim.distance  # optical path, noise included
    path = with_air_columns(sim, tmp_path / "uncompensated.csv", t, p, h)

    runs = 20
    out = tmp_path / "mc"
    assert solve(path, out, "--air", "edlen", "--monte-carlo", str(runs), "--seed", "7") == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["air"].startswith("edlen") and summary["monte_carlo"]["runs"] == runs
    reported = pd.read_csv(out / "points.csv", comment="#").set_index("point")
    empirical = pd.read_csv(out / "monte_carlo.csv").set_index("point")
    assert len(reported) == len(empirical) == 36
    ratio = (empirical[["ux", "uy", "uz"]] / reported.loc[empirical.index, ["ux", "uy", "uz"]]
             ).to_numpy()
    a = 0.001 / ratio.size
    lo, hi = (float(np.sqrt(chi2.ppf(q, runs) / runs)) for q in (a / 2, 1 - a / 2))
    assert lo < ratio.min() and ratio.max() < hi, (ratio.min(), ratio.max(), lo, hi)
    mc = summary["monte_carlo"]
    assert lo < mc["ratio_min"] <= mc["ratio_median"] <= mc["ratio_max"] < hi, mc
