"""solve's CSV files hold what their column names say (review 7 OU1, OU6): point_covariance.csv's
sij is element (i, j) of each point's 3x3 covariance (mm²), whose diagonal gives points.csv's
ux, uy, uz; monte_carlo.csv's ratio is its empirical u over the reported total u."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from helpers_small_networks import build

from app.adjustment import SolveOptions, adjust
from app.adjustment.montecarlo import monte_carlo
from app.output import write_results


def test_covariance_and_monte_carlo_columns(tmp_path) -> None:
    net, _ = build(angles=True)
    options = SolveOptions(sigma_offset=2e-4, sigma_ppm=0.0)
    result = adjust(net, options)
    mc = monte_carlo(result, options, runs=4, seed=2)
    write_results(result, tmp_path, {}, monte_carlo=mc)
    cov = pd.read_csv(tmp_path / "point_covariance.csv", comment="#")
    points = pd.read_csv(tmp_path / "points.csv", comment="#")
    c = result.cov_points
    assert list(cov.point) == list(net.point_ids)
    for name, i, j in (("sxx", 0, 0), ("sxy", 0, 1), ("sxz", 0, 2), ("syy", 1, 1),
                       ("syz", 1, 2), ("szz", 2, 2)):
        assert cov[name].to_numpy() == pytest.approx(c[:, i, j], rel=1e-6), name
    assert np.abs(c[:, 1, 2] - c[:, 0, 2]).max() > 1e-3 * np.abs(c[:, 1, 2]).max()
    for name, s in (("ux", "sxx"), ("uy", "syy"), ("uz", "szz")):
        assert points[name].to_numpy() == pytest.approx(np.sqrt(cov[s].to_numpy()), rel=1e-4)
    m = pd.read_csv(tmp_path / "monte_carlo.csv", comment="#")
    assert m.ratio.to_numpy() == pytest.approx(m.u.to_numpy() / points.u.to_numpy(), rel=2e-3)
    assert np.abs(mc.ratio[:, 0] - mc.ratio[:, 3]).max() > 0.01  # ux's ratio is another
