"""The tracker scale's Type B contribution (app/errormap/scale.py) against hand values.

Truth:

- ``scaled``: every distance × (1 + s), the angles as read (a 6-station network with angles,
  tests/helpers_small_networks.py);
- ``sensitivity``: a map linear and quadratic in the input, θ(x) = θ0 + g x + h x², whose
  forward difference is g + h·step exactly (GUM 5.1.3, the sensitivity coefficient);
- ``scale_sensitivity``: a "solver" that is a fixed linear map of the distances, θ = L d, so
  ∂θ/∂s = L d exactly;
- ``with_type_b`` / ``with_scale_uncertainty``: C_B = G C_x Gᵀ (GUM 5.1.2, 5.2.2) written out
  element by element, the factor F with F Fᵀ = C_B.

Fast (well under a second a test) so that mutation testing runs it for every mutant of the
module (docs/testing.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers_hand_maps import map_of
from helpers_small_networks import build

from app.adjustment.network import DISTANCE
from app.errormap.model import Parameter
from app.errormap.scale import (
    S_STEP,
    scale_sensitivity,
    scaled,
    sensitivity,
    with_scale_uncertainty,
    with_type_b,
)


@dataclasses.dataclass
class FakeMap:
    params: list
    coef: np.ndarray


def test_the_step_is_one_ppm():
    assert S_STEP == 1e-6


def test_scaled_multiplies_the_distances_only():
    net, _ = build(angles=True)
    dist = net.obs_kind == DISTANCE
    assert dist.any() and (~dist).any()
    s = 3e-5
    out = scaled(net, s)
    assert np.array_equal(out.observed[dist], net.observed[dist] * (1 + s))
    assert np.array_equal(out.observed[~dist], net.observed[~dist])
    assert np.array_equal(out.obs_kind, net.obs_kind) and out.point_ids == net.point_ids
    assert np.array_equal(scaled(net, 0.0).observed, net.observed)


def test_sensitivity_is_the_forward_difference():
    labels = [Parameter("EXX", 1), Parameter("EC0Y", 0)]
    theta0, g, h = np.array([1.0, -2.0]), np.array([3.0, 0.5]), np.array([1e3, -2e3])
    calls = []

    def solve_at(x):
        calls.append(x)
        return FakeMap(labels, list(theta0 + g * x + h * x**2))  # a list: taken as floats

    out = sensitivity(solve_at)
    assert calls == [0.0, S_STEP]
    assert out == pytest.approx(g + h * S_STEP, rel=1e-9)
    calls.clear()
    out = sensitivity(solve_at, step=0.01)
    assert calls == [0.0, 0.01]
    assert out == pytest.approx(g + h * 0.01, rel=1e-12)
    # the base given: not solved again
    calls.clear()
    base = FakeMap(labels, theta0 + 1.0)
    out = sensitivity(solve_at, step=0.5, base=base)
    assert calls == [0.5]
    assert out == pytest.approx((theta0 + g * 0.5 + h * 0.25 - theta0 - 1.0) / 0.5)


def test_sensitivity_needs_the_same_parameters():
    def solve_at(x):
        params = [Parameter("EXX", 1)] + ([Parameter("EXX", 2)] if x else [Parameter("EYY", 1)])
        return FakeMap(params, np.array([x, x]))

    assert sensitivity(solve_at) is None

    def renamed(x):  # the same count, another order
        return FakeMap([Parameter("EXX", 1 + (x > 0))], np.array([x]))

    assert sensitivity(renamed) is None


def test_scale_sensitivity_of_a_linear_solver():
    net, _ = build(angles=True)
    rng = np.random.default_rng(2)
    L = rng.normal(size=(3, net.n_observations))
    dist = net.obs_kind == DISTANCE
    params = [Parameter("EXX", 1), Parameter("EYY", 1), Parameter("EZZ", 1)]
    seen = []

    def solve(n):
        seen.append(n.observed)
        return FakeMap(params, L @ n.observed)

    g = scale_sensitivity(solve, net)
    # θ(s) = L (d (1 + s) on distances, a on angles): ∂θ/∂s = L (d on distances, 0 on angles)
    want = L @ np.where(dist, net.observed, 0.0)
    assert g == pytest.approx(want, rel=1e-7)
    assert np.array_equal(seen[0], net.observed)
    assert seen[1][dist] == pytest.approx(net.observed[dist] * (1 + S_STEP), rel=1e-15)
    seen.clear()
    g = scale_sensitivity(solve, net, s_step=1e-3)
    assert seen[1][dist] == pytest.approx(net.observed[dist] * 1.001, rel=1e-15)
    assert g == pytest.approx(want, rel=1e-9)


def small_map():
    """A degree-2 map of helpers_hand_maps.KIN with a diagonal covariance (P = 39)."""
    m = map_of({"EXX[P1]": 1e-3}, var={"EXX[P1]": 4e-8, "EYY[P1]": 1e-8})
    return m


def test_type_b_added_by_hand():
    m = small_map()
    P = len(m.coef)
    rng = np.random.default_rng(4)
    G = rng.normal(size=(P, 2))
    cx = np.array([[4.0, 1.0], [1.0, 9.0]])
    out = with_type_b(m, G, cx)
    want = np.array([[sum(G[i, a] * cx[a, b] * G[j, b] for a in range(2) for b in range(2))
                      for j in range(P)] for i in range(P)])
    assert out.cov == pytest.approx(m.cov + want, rel=1e-12, abs=1e-15)
    assert np.array_equal(out.cov, out.cov.T)
    F = out.cov_type_b
    assert F.shape == (P, 2)
    assert F @ F.T == pytest.approx(want, rel=1e-10, abs=1e-12)
    assert np.array_equal(out.coef, m.coef) and m.cov_type_b is None  # m itself unchanged
    assert np.array_equal(m.cov, small_map().cov)
    # a non-symmetric C_x counts as its symmetric part
    skew = np.array([[4.0, 3.0], [-1.0, 9.0]])
    assert with_type_b(m, G, skew).cov == pytest.approx(out.cov, rel=1e-12, abs=1e-15)
    assert with_type_b(m, G, skew).cov_type_b @ with_type_b(m, G, skew).cov_type_b.T == \
        pytest.approx(want, rel=1e-10, abs=1e-12)


def test_type_b_twice_keeps_both_factors():
    m = small_map()
    P = len(m.coef)
    g1, g2 = np.zeros(P), np.zeros(P)
    g1[0], g2[1] = 2.0, -3.0
    one = with_type_b(m, g1, 0.25)  # a vector and a number: one input quantity
    two = with_type_b(one, g2[:, None], np.array([[4.0]]))
    assert two.cov[0, 0] == pytest.approx(m.cov[0, 0] + 4.0 * 0.25)
    assert two.cov[1, 1] == pytest.approx(m.cov[1, 1] + 9.0 * 4.0)
    assert two.cov_type_b.shape == (P, 2)
    assert np.abs(two.cov_type_b[:, 0]) == pytest.approx(np.abs(g1) * 0.5)
    assert np.abs(two.cov_type_b[:, 1]) == pytest.approx(np.abs(g2) * 2.0)


def test_a_negative_input_variance_adds_nothing_to_the_factor():
    """Rounding may leave −1e-30 in C_x: no NaN in the factor (its square root clipped at 0)."""
    m = small_map()
    P = len(m.coef)
    G = np.zeros((P, 2))
    G[0, 0], G[2, 1] = 1.0, 1.0
    out = with_type_b(m, G, np.diag([1e-6, -1e-30]))
    assert np.isfinite(out.cov_type_b).all()
    assert out.cov_type_b @ out.cov_type_b.T == pytest.approx(
        np.diag([1e-6, *[0.0] * (P - 1)]), abs=1e-20)


def test_scale_uncertainty_is_u_squared_g_g():
    m = small_map()
    P = len(m.coef)
    g = np.linspace(-1.0, 1.0, P) * 1e3  # mm per unit scale
    u = 0.2e-6
    out = with_scale_uncertainty(m, list(g), u)
    assert out.cov == pytest.approx(m.cov + u**2 * np.outer(g, g), rel=1e-12, abs=1e-20)
    assert out.cov_type_b.shape == (P, 1)
    assert np.abs(out.cov_type_b[:, 0]) == pytest.approx(np.abs(g) * u, rel=1e-12)
