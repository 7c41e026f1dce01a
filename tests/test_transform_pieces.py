"""The small pieces of app/adjustment/transform.py against values written by hand: the
elementary rotations and their generators (the analytic Jacobian of the z-x-z refinement is
built from them), the homogeneous matrix, the nearest rotation, the input refusals word for
word and the comparison statistics of seed 001's Table 4."""

from __future__ import annotations

import numpy as np
import pytest

from app.adjustment import transform
from app.adjustment.transform import (
    apply_transform,
    comparison_stats,
    euler_zxz_to_rotation,
    fit_transform,
    homogeneous,
    nearest_rotation,
    rotation_to_euler_zxz,
)


def test_elementary_rotations_by_hand_and_their_generators() -> None:
    """Rz(90°) turns x into y, Rx(90°) turns y into z; d/da R(a) = K R(a) = R(a) K (central
    differences, h = 1e-6)."""
    assert transform._rz(np.pi / 2) == pytest.approx(
        np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]), abs=1e-15)
    assert transform._rx(np.pi / 2) == pytest.approx(
        np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]), abs=1e-15)
    h = 1e-6
    for rot, k in ((transform._rz, transform._KZ), (transform._rx, transform._KX)):
        for a in (0.3, -2.1):
            d = (rot(a + h) - rot(a - h)) / (2 * h)
            assert k @ rot(a) == pytest.approx(d, abs=1e-9)
            assert rot(a) @ k == pytest.approx(d, abs=1e-9)


def test_homogeneous_matrix_and_its_application_by_hand() -> None:
    """R = Rz(90°), t = (10, 20, 30): (1, 2, 3) -> (-2, 1, 3) + t = (8, 21, 33)."""
    r = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    m = homogeneous(r, [10.0, 20.0, 30.0])
    assert m.tolist() == [[0, -1, 0, 10], [1, 0, 0, 20], [0, 0, 1, 30], [0, 0, 0, 1]]
    assert apply_transform(m, [[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]).tolist() == [
        [8.0, 21.0, 33.0], [10.0, 20.0, 30.0]]


def test_the_nearest_rotation_of_a_reflection_is_proper() -> None:
    """diag(3, 2, -1): trace(R^T M) over SO(3) is largest for R = I (3 + 2 - 1 = 4; the
    reflection diag(1, 1, -1) is not a rotation)."""
    assert nearest_rotation(np.diag([3.0, 2.0, -1.0])) == pytest.approx(np.eye(3), abs=1e-14)


def test_the_refusals_word_for_word() -> None:
    src = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100]])
    cases = [
        ((src[:, :2], src[:, :2]), r"^source must have shape \(n, 3\), got \(4, 2\)$"),
        ((src, src.ravel()), r"^target must have shape \(n, 3\), got \(12,\)$"),
        ((src, src[:3]), r"^source \(4, 3\) and target \(3, 3\) differ in shape$"),
        ((src, np.add(src, [0, 0, np.inf])), r"^target contains non-finite coordinates$"),
        ((src, src, [1, 1, 1]), r"^weights must have shape \(4,\) or \(4, 3\), got \(3,\)$"),
        ((src, src, [1, 1, np.nan, 1]), r"^weights must be finite and non-negative$"),
        ((src, src, [1, 1, 0, 0]), r"^a rigid transform needs at least 3 points, got 2$"),
        ((src[:2], src[:2]), r"^a rigid transform needs at least 3 points, got 2$"),
        ((src, src * [1, 0, 0]), r"^target points are collinear \(or coincident\): the "
         r"rotation about their line is undetermined; at least 3 non-collinear points needed$"),
        ((np.zeros((4, 3)), src), r"^source points are collinear \(or coincident\)"),
    ]
    for args, message in cases:
        with pytest.raises(ValueError, match=message):
            fit_transform(*args)


def test_comparison_stats_means_and_refusals_by_hand() -> None:
    """d = (1, -2, 4), (3, 6, -8): means (2, 2, -2); |d| = sqrt 21, sqrt 109."""
    s = comparison_stats([[1.0, -2.0, 4.0], [3.0, 6.0, -8.0]])
    assert (s["mean_x_mm"], s["mean_y_mm"], s["mean_z_mm"]) == (2.0, 2.0, -2.0)
    assert s["rms_y_mm"] == pytest.approx(np.sqrt(20.0))
    assert s["rms_mm"] == pytest.approx(np.sqrt(65.0))
    assert s["stdev_mm"] == pytest.approx(abs(np.sqrt(21) - np.sqrt(109)) / np.sqrt(2))
    for bad, message in (
        (np.zeros(3), r"^differences must have shape \(n, 3\), got \(3,\)$"),
        (np.zeros((2, 4)), r"^differences must have shape \(n, 3\), got \(2, 4\)$"),
        (np.zeros((0, 3)), r"^differences: no points$"),
        ([[0.0, np.nan, 0.0]], r"^differences contain non-finite values$"),
    ):
        with pytest.raises(ValueError, match=message):
            comparison_stats(bad)


def cloud(n: int = 12, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.add(rng.uniform([-900, -700, -500], [900, 700, 500], (n, 3)), [1000, 400, -1100])


def recorded_fit(monkeypatch, *args, **kwargs):
    """fit_transform with scipy's least_squares wrapped: returns the result, the start x0 and
    scipy's own answer."""
    import scipy.optimize
    real, seen = scipy.optimize.least_squares, {}

    def spy(fun, x0, **kw):
        seen["x0"], seen["fun"] = np.array(x0), fun
        seen["sol"] = real(fun, x0, **kw)
        return seen["sol"]

    monkeypatch.setattr(scipy.optimize, "least_squares", spy)
    return fit_transform(*args, **kwargs), seen


@pytest.mark.parametrize("angles", [(0.2, 1.1, 2.0), (0.6, 0.0, -0.25)])
def test_noise_free_weighted_starts_are_the_motion_itself(monkeypatch, angles) -> None:
    """Noise-free target = R source + t with per-point weights: the linear block is R, so both
    starts (paper's atan2, and at θ = 0 the SVD projection with the weighted centroids) are
    R and t, the refinement starts at its optimum (tau = 0, residuals 0) and the result carries
    scipy's counts and message."""
    src = cloud()
    r = euler_zxz_to_rotation(angles)
    t = np.array([5.0, 6.0, 7.0])
    w = np.random.default_rng(2).uniform(0.5, 2.0, len(src))
    res, seen = recorded_fit(monkeypatch, src, src @ r.T + t, w)
    assert res.start_method == ("paper-atan2" if angles[1] else "svd-projection")
    assert res.start_translation == pytest.approx(t, abs=1e-9)
    assert euler_zxz_to_rotation(res.start_euler_zxz) == pytest.approx(r, abs=1e-12)
    assert seen["x0"][3:] == pytest.approx(np.zeros(3), abs=1e-9)
    assert seen["fun"](seen["x0"]) == pytest.approx(np.zeros(3 * len(src)), abs=1e-9)
    sol = seen["sol"]
    assert (res.nfev, res.message, res.success) == (sol.nfev, sol.message, sol.success)
    assert res.njev == (sol.nfev if sol.njev is None else sol.njev)
    assert isinstance(res.nfev, int) and isinstance(res.njev, int)


def test_coplanar_within_the_tolerance_gives_the_minimum_norm_linear_block() -> None:
    """Source points in a tilted plane (normal n) up to 1e-10 mm, far below 1e-9 of their
    extent: coplanar, the linear block is the minimum-norm one (block @ n = 0; an untruncated
    solve returns R, R n = n's image), rank 3, the rigid fit still exact."""
    rng = np.random.default_rng(4)
    uv = rng.uniform(-500, 500, (10, 2))
    tilt = euler_zxz_to_rotation([0.4, 0.7, 0.1])
    n = tilt[:, 2]
    src = uv @ tilt[:, :2].T + 1e-10 * rng.normal(size=(10, 1)) * n + [300.0, -200.0, 900.0]
    r = euler_zxz_to_rotation([1.0, 0.5, -0.3])
    res = fit_transform(src, src @ r.T + [1.0, 2.0, 3.0])
    assert res.linear_rank == 3 and res.start_method == "svd-projection"
    assert res.linear_matrix[:3, :3] @ n == pytest.approx(np.zeros(3), abs=1e-6)
    assert res.rotation == pytest.approx(r, abs=1e-9)


def test_the_degeneracy_tolerances_are_relative_to_the_largest_extent() -> None:
    """Extents 1000, 1 and 1e-7 mm (s2 / s0 = 1e-10 < 1e-9 but s2 / s1 = 1e-7): coplanar;
    a line 1000 mm long with a point 1e-8 mm off it: collinear (s1 / s0 ~ 1e-11); a square
    whose two extents are exactly 1.0 mm is fitted (its s0 = 1.0 is no degeneracy)."""
    rng = np.random.default_rng(6)
    src = rng.uniform(-0.5, 0.5, (8, 3)) * [1000.0, 1.0, 1e-7] + [10.0, 20.0, 30.0]
    assert fit_transform(src, src + 1.0).linear_rank == 3
    line = np.outer(np.linspace(0, 1000, 5), [0.6, 0.8, 0.0])
    line[2] += [0.0, 0.0, 1e-8]
    with pytest.raises(ValueError, match=r"^source points are collinear"):
        fit_transform(line, line)
    square = np.array([[0.5, 0.5, 0.0], [0.5, -0.5, 0.0], [-0.5, 0.5, 0.0], [-0.5, -0.5, 0.0]])
    res = fit_transform(square, np.add(square, [1.0, 2.0, 3.0]))
    assert res.translation == pytest.approx([1.0, 2.0, 3.0], abs=1e-12)


def test_angles_take_any_shape_of_three_and_gimbal_lock_is_silent() -> None:
    """(1, 3) angles and a (3, 1) translation are the flat ones; the angles of a rotation about
    z only (φ = 0.3, θ = 0: gimbal lock) come back with ψ = 0 and no warning."""
    import warnings
    flat = euler_zxz_to_rotation([0.1, 0.2, 0.3])
    assert euler_zxz_to_rotation([[0.1, 0.2, 0.3]]) == pytest.approx(flat, abs=0)
    assert homogeneous(flat, [[1.0], [2.0], [3.0]])[:3, 3].tolist() == [1.0, 2.0, 3.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        angles = rotation_to_euler_zxz(euler_zxz_to_rotation([0.3, 0.0, 0.0]))
    assert angles == pytest.approx((0.3, 0.0, 0.0), abs=1e-12)
