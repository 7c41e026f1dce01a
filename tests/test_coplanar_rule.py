"""Stations in one plane (the comment in app/adjustment/checks.py): 4 or 5 leave 6 − m
first-order flexes beyond the datum and are refused; 6 or more are determined unless they lie on
one conic (a circle or an ellipse), and are solved with the weak-layout warning; on one conic
they are refused whatever their number (session 10).

The truth is the null space of the Jacobian of the distances written out here from eq. 5 of
seed 000 (∂|p − S|/∂p = (p − S)/|p − S| = −∂/∂S, −1 for the dead path), at the true points and
stations: independent of the library's solver and rank test."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_small_networks import STATIONS, seen_by_all

from app.adjustment import NetworkError, adjust
from app.adjustment.checks import on_one_conic

POINTS = np.random.default_rng(1).uniform(-400, 400, (16, 3)) * [1, 1, 0.5]


def flexes(points: np.ndarray, stations: np.ndarray) -> int:
    """Null-space dimension beyond the 6 of the datum of the relative-distance Jacobian
    (points, stations, one dead path per station), every station seeing every point."""
    n, m = len(points), len(stations)
    rows = []
    for k in range(m):
        for i in range(n):
            e = (points[i] - stations[k]) / np.linalg.norm(points[i] - stations[k])
            row = np.zeros(3 * n + 4 * m)
            row[3 * i: 3 * i + 3] = e
            row[3 * n + 3 * k: 3 * n + 3 * k + 3] = -e
            row[3 * n + 3 * m + k] = -1.0
            rows.append(row)
    s = np.linalg.svd(np.array(rows), compute_uv=False)
    return int(np.sum(s < 1e-9 * s[0])) + (3 * n + 4 * m - len(s)) - 6


def circle(m: int, radius: float = 1200.0, height: float = 400.0) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, m + 1)[:m] + 0.3
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full(m, height)])


FLAT = STATIONS * [1, 1, 0] + [0, 0, 400.0]  # the six stations, all at 400 mm


@pytest.mark.parametrize(("stations", "expected"), [
    (STATIONS, 0), (FLAT[:4], 2), (FLAT[:5], 1), (FLAT, 0), (circle(6), 1), (circle(8), 1),
    (circle(6) * [1.2, 0.8, 1], 1)])  # an ellipse
def test_the_rule_is_the_jacobians_null_space(stations, expected) -> None:
    assert flexes(POINTS, stations) == expected
    assert on_one_conic(stations) == (len(stations) >= 6 and expected == 1)


@pytest.mark.parametrize(("stations", "why"), [
    (FLAT[:4], "(4 stations in one plane leave 2 direction(s) undetermined)"),
    (FLAT[:5], "(5 stations in one plane leave 1 direction(s) undetermined)"),
    (circle(6), "(6 stations in one plane on one conic (a circle or an ellipse through all of "
     "them) leave 1 undetermined)"),
    (circle(8), "(8 stations in one plane on one conic (a circle or an ellipse through all of "
     "them) leave 1 undetermined)")])
def test_a_flexible_plane_of_stations_is_refused_with_the_reason(stations, why) -> None:
    with pytest.raises(NetworkError) as exc:
        adjust(seen_by_all(stations, n=20)[0])
    assert "are all at one height (out-of-plane spread" in str(exc.value)
    assert why in str(exc.value), str(exc.value)


def test_six_stations_at_one_height_not_on_a_conic_are_solved_and_warned() -> None:
    """Determined (no flex): solved, within its own u of the truth after the datum, and the
    warning says so rather than 'grows as 1 / flatness'."""
    net, truth, _ = seen_by_all(FLAT, n=16)
    result = adjust(net)
    weak = [w for w in result.warnings if w.startswith("weak layout")]
    assert len(weak) == 1 and ("grows as they near the plane (6 or more in one plane stay "
                               "determined, weakly, while not on one circle or ellipse)"
                               ) in weak[0], result.warnings
    u = result.point_uncertainty[:, 3]
    assert 5e-3 < u.max() < 0.1  # µm-class networks give < 1e-3 mm: weak, not infinite
    # found − true, with the datum's rigid motion removed (inner constraints on nominal)
    d = result.state.points - truth
    centred = truth - truth.mean(axis=0)
    basis = np.concatenate([np.tile(np.eye(3), (len(truth), 1)),
                            np.stack([np.cross(np.eye(3)[j], centred) for j in range(3)],
                                     axis=2).reshape(-1, 3)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, d.ravel(), rcond=None)
    left = (d.ravel() - basis @ coef).reshape(-1, 3)
    # 5 u: P(|x| > 5 u) of a 3-D normal of total variance u² is below 1e-5 a point
    assert np.all(np.linalg.norm(left, axis=1) < 5 * u), (np.linalg.norm(left, axis=1) / u)
