"""The observation model (app/adjustment/model.py) against its equations written out here per
observation: eq. 1 with the dead path (and the air index), hz = atan2(y, x) and
vt = atan2(√(x² + y²), z) of x_l = Rᵀ (p − S), the Jacobian rows by central differences, the
sigma model and the rigid motions as ω × r. Fast, for mutation testing (docs/testing.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from helpers_small_networks import build
from scipy.spatial.transform import Rotation

from app.adjustment.model import (
    ARCSEC,
    State,
    computed,
    linearize,
    ranges,
    residuals,
    rigid_motion_basis,
    sigma_model,
)
from app.adjustment.network import DISTANCE, HZ, VT

TURN = Rotation.from_rotvec([0.4, -0.3, 2.2]).as_matrix()


def turned_state(angles: bool = True):
    """The small network with S1's angles, at a state off the solution: S1 turned by TURN,
    dead paths 150..210 mm."""
    net, truth = build(angles)
    rng = np.random.default_rng(8)
    st = State(truth + rng.normal(0, 0.3, truth.shape), rng.normal(0, 900, (6, 3)),
               150.0 + 10.0 * np.arange(net.n_segments))
    st.orientation[0] = TURN
    return net, st


def by_hand(net, st: State) -> np.ndarray:
    """Computed value of every observation, one at a time."""
    out = []
    for j in range(net.n_observations):
        p, s = st.points[net.obs_point[j]], st.stations[net.obs_station[j]]
        if net.obs_kind[j] == DISTANCE:
            n = 1.0 if net.refraction is None else net.refraction[j]
            out.append(np.linalg.norm(p - s) - st.dead_path[net.obs_segment[j]] / n
                       if net.relative else np.linalg.norm(p - s))
        else:
            x, y, z = st.orientation[net.obs_station[j]].T @ (p - s)
            out.append(np.arctan2(y, x) if net.obs_kind[j] == HZ
                       else np.arctan2(np.hypot(x, y), z))
    return np.array(out)


def test_computed_values_and_gradients_are_the_equations() -> None:
    net, st = turned_state()
    value, grad, diff = computed(net, st)
    np.testing.assert_allclose(value, by_hand(net, st), rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(diff, st.points[net.obs_point] - st.stations[net.obs_station])
    np.testing.assert_allclose(ranges(net, st), np.linalg.norm(diff, axis=1), rtol=1e-14)
    h = 1e-4
    for c in range(3):
        plus, minus = st.copy(), st.copy()
        plus.points[:, c] += h
        minus.points[:, c] -= h
        numeric = (by_hand(net, plus) - by_hand(net, minus)) / (2 * h)
        np.testing.assert_allclose(grad[:, c], numeric, rtol=1e-6, atol=1e-10)
    assert {HZ, VT} <= set(net.obs_kind.tolist())


def test_dead_path_and_air_index_and_absolute_distances() -> None:
    net, st = turned_state(angles=False)
    n = 1.0 + 1e-4 * (1 + np.arange(net.n_observations) % 3)
    air = replace(net, refraction=n)
    np.testing.assert_allclose(computed(air, st)[0], by_hand(air, st), rtol=1e-13)
    np.testing.assert_allclose(residuals(air, st), by_hand(air, st) - net.observed / n,
                               rtol=1e-12, atol=1e-9)
    absolute = replace(net, relative=False)
    np.testing.assert_allclose(computed(absolute, st)[0], ranges(net, st), rtol=1e-14)


def test_hz_residuals_wrap_into_one_turn_and_vt_do_not() -> None:
    net, st = turned_state()
    value = by_hand(net, st)
    observed = value.copy()
    hz, vt = net.obs_kind == HZ, net.obs_kind == VT
    shift = np.where(hz, 2 * np.pi * np.resize([1, -1, 2], len(value)) + 1e-3, 0.0)
    shift[vt] = 2e-3
    wrapped = replace(net, observed=observed - shift)
    v = residuals(wrapped, st)
    np.testing.assert_allclose(v[hz], 1e-3, atol=1e-9)
    np.testing.assert_allclose(v[vt], 2e-3, atol=1e-12)
    np.testing.assert_allclose(v[~(hz | vt)], 0.0, atol=1e-9)


def test_linearize_whitens_and_gives_the_orientation_columns() -> None:
    net, st = turned_state()
    sigma = sigma_model(net, ranges(net, st), 1e-3, 2.0, 1.5)
    lin = linearize(net, st, sigma)
    v = by_hand(net, st) - net.observed
    hz = net.obs_kind == HZ
    v[hz] = np.angle(np.exp(1j * v[hz]))
    np.testing.assert_allclose(lin.v, v, atol=1e-9)
    np.testing.assert_allclose(lin.f, v / sigma, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(lin.w, 1 / sigma, rtol=1e-15)
    _, grad, _ = computed(net, st)
    np.testing.assert_allclose(lin.a, grad / sigma[:, None], rtol=1e-14)
    # d(v/σ)/dω of R ← exp([ω]×) R, by central differences; zero for distances
    e = 1e-7
    for c in range(3):
        omega = np.zeros(3)
        omega[c] = e
        plus, minus = st.copy(), st.copy()
        plus.rotate_stations(np.array([0]), omega[None])
        minus.rotate_stations(np.array([0]), -omega[None])
        numeric = (by_hand(net, plus) - by_hand(net, minus)) / (2 * e) / sigma
        at_s1 = net.obs_station == 0
        np.testing.assert_allclose(lin.rot[~hz & ~(net.obs_kind == VT), c], 0.0)
        np.testing.assert_allclose(lin.rot[at_s1, c], numeric[at_s1], rtol=1e-5,
                                   atol=1e-6 * np.abs(numeric).max())
    plain, _ = build(False)
    assert not linearize(plain, State(st.points, st.stations, st.dead_path),
                         np.ones(plain.n_observations)).rot.any()


def test_sigma_is_offset_plus_ppm_and_arc_seconds_divided_by_the_weight() -> None:
    net, st = turned_state()
    r = ranges(net, st)
    d = net.obs_kind == DISTANCE
    sigma = sigma_model(net, r, 2e-3, 3.0, 1.5, range_weight=0.5, angle_weight=0.25)
    np.testing.assert_allclose(sigma[d], (2e-3 + 3e-6 * r[d]) / 0.5, rtol=1e-14)
    np.testing.assert_allclose(sigma[~d], 1.5 * np.pi / 648000 / 0.25, rtol=1e-14)
    assert ARCSEC == pytest.approx(np.radians(1 / 3600), rel=1e-15)
    per = np.linspace(0.5, 2.0, net.n_observations)  # per-observation instruments
    sigma = sigma_model(net, r, per * 1e-3, per, per)
    np.testing.assert_allclose(sigma[d], per[d] * 1e-3 + per[d] * 1e-6 * r[d], rtol=1e-14)
    np.testing.assert_allclose(sigma[~d], per[~d] * ARCSEC, rtol=1e-14)
    np.testing.assert_allclose(sigma_model(net, r, 1e-4, 0.15)[~d], ARCSEC, rtol=1e-14)  # 1"
    plain, _ = build(False)
    np.testing.assert_allclose(sigma_model(plain, np.full(plain.n_observations, 1e3), 1e-4, 0.15),
                               1e-4 + 0.15e-3, rtol=1e-14)


def test_rigid_motion_basis_is_translation_plus_rotation_about_the_centre() -> None:
    rng = np.random.default_rng(4)
    x = rng.normal(0, 500, (7, 3))
    centre, scale = np.array([10.0, -20.0, 30.0]), 400.0
    B = rigid_motion_basis(x, centre, scale)
    assert B.shape == (7, 3, 6)
    t, omega = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.7, -0.2])
    np.testing.assert_allclose(B @ np.concatenate([t, omega]),
                               t + np.cross(omega, (x - centre) / scale), rtol=1e-14, atol=1e-14)


def test_state_copy_default_orientation_and_rotation() -> None:
    st = State(np.zeros((2, 3)), np.ones((3, 3)), np.zeros(3))
    np.testing.assert_array_equal(st.orientation, np.repeat(np.eye(3)[None], 3, axis=0))
    twin = st.copy()
    for name in ("points", "stations", "dead_path", "orientation"):
        getattr(twin, name)[...] += 1
        assert not np.shares_memory(getattr(twin, name), getattr(st, name))
    np.testing.assert_array_equal(st.stations, 1.0)
    omega = np.array([[0.1, 0.2, 0.3], [-0.3, 0.0, 0.5]])
    st.orientation[2] = TURN
    st.rotate_stations(np.array([0, 2]), omega)
    np.testing.assert_allclose(st.orientation[0], Rotation.from_rotvec(omega[0]).as_matrix())
    np.testing.assert_allclose(st.orientation[2], Rotation.from_rotvec(omega[1]).as_matrix() @ TURN)
    np.testing.assert_array_equal(st.orientation[1], np.eye(3))
