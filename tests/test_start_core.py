"""Start values (app/adjustment/start.py): with noise-free readings and the nominal points at
the truth, the linear self-calibration of eq. 9-13 is exact, so the stations, dead paths and
orientations it returns are the simulated ones; its refusals word for word with the numbers
worked out here. Fast, for mutation testing (docs/testing.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from helpers_small_networks import STATIONS, build, seen_by_all
from scipy.spatial.transform import Rotation

from app.adjustment.network import DISTANCE, HZ, VT, Network, NetworkError
from app.adjustment.start import START_MISFIT_MM, self_calibrate

TURNS = Rotation.from_rotvec([[0.3, -0.2, 1.1], [-0.4, 0.25, -2.0], [1.0, 0.5, 0.2],
                              [0.0, 0.0, 3.0]]).as_matrix()


def exact(turns: np.ndarray | None = None, n: int = 12) -> tuple[Network, np.ndarray]:
    """4 stations see every point, noise-free, nominal = truth; returns it and the dead paths."""
    net, truth, dead = seen_by_all(STATIONS[:4], n=n, noise=0.0, turns=turns)
    return replace(net, nominal=truth), dead


def test_noise_free_readings_give_the_true_stations_and_dead_paths() -> None:
    net, dead = exact()
    st = self_calibrate(net)
    np.testing.assert_array_equal(st.points, net.nominal)
    assert st.points is not net.nominal
    np.testing.assert_allclose(st.stations, STATIONS[:4], atol=1e-6)
    np.testing.assert_allclose(st.dead_path, dead, atol=1e-6)
    np.testing.assert_array_equal(st.orientation, np.repeat(np.eye(3)[None], 4, axis=0))


def test_a_re_homed_station_shares_its_position_and_has_two_dead_paths() -> None:
    net, truth = build(False)
    diff = truth[net.obs_point] - STATIONS[net.obs_station]
    dead = 100.0 + 25.0 * np.arange(net.n_segments)
    observed = np.linalg.norm(diff, axis=1) - dead[net.obs_segment]
    st = self_calibrate(replace(net, nominal=truth, observed=observed))
    np.testing.assert_allclose(st.stations, STATIONS, atol=1e-6)
    np.testing.assert_allclose(st.dead_path, dead, atol=1e-6)  # S2 and S2b apart
    absolute = replace(net, nominal=truth, observed=np.linalg.norm(diff, axis=1), relative=False)
    st = self_calibrate(absolute)
    np.testing.assert_allclose(st.stations, STATIONS, atol=1e-6)
    np.testing.assert_array_equal(st.dead_path, 0.0)


def test_the_orientation_of_trackers_with_angles() -> None:
    net, dead = exact(TURNS)
    st = self_calibrate(net)
    np.testing.assert_allclose(st.orientation, TURNS, atol=1e-9)
    np.testing.assert_allclose(st.stations, STATIONS[:4], atol=1e-6)
    # absolute distances: the range is the reading itself
    absolute = replace(net, relative=False,
                       observed=np.where(net.obs_kind == DISTANCE,
                                         net.observed + dead[net.obs_segment], net.observed))
    np.testing.assert_allclose(self_calibrate(absolute).orientation, TURNS, atol=1e-9)


def test_angles_at_fewer_than_3_points_cannot_start_an_orientation() -> None:
    net, _ = exact(TURNS[:4])
    # S3 keeps its angles at P1 and P2 only (and its distances everywhere)
    keep = ~((net.obs_station == 2) & (net.obs_kind != DISTANCE) & (net.obs_point >= 2))
    with pytest.raises(NetworkError, match=(
            r"^station S3 observes angles but has fewer than 3 points with a distance and both "
            r"angles: its orientation cannot be started$")):
        self_calibrate(net.subset(keep))
    # three points with both angles are enough; a point with hz only does not count
    keep = ~((net.obs_station == 2) & (net.obs_kind != DISTANCE) & (net.obs_point >= 3))
    keep |= (net.obs_station == 2) & (net.obs_kind == HZ) & (net.obs_point == 5)
    st = self_calibrate(net.subset(keep))
    np.testing.assert_allclose(st.orientation[2], TURNS[2], atol=1e-9)
    keep = ~((net.obs_station == 2) & (net.obs_kind == VT) & (net.obs_point >= 2))
    with pytest.raises(NetworkError, match=r"^station S3 observes angles but has fewer than 3"):
        self_calibrate(net.subset(keep))


def test_a_blunder_beyond_the_points_extent_is_named() -> None:
    """extent = |ptp of the nominal points| + 50 mm; a reading further than that from its
    segment's median is refused by name (before the fit), one just within it is left to the
    fit."""
    net, _ = exact()
    extent = float(np.linalg.norm(np.ptp(net.nominal, axis=0))) + 50.0
    rows = np.flatnonzero(net.obs_station == 1)
    j = int(rows[3])
    for factor in (1.05, 0.95):
        observed = net.observed.copy()
        observed[j] = np.median(net.observed[rows]) + factor * extent
        off = abs(observed[j] - np.median(observed[rows]))
        blunder = replace(net, observed=observed)
        with pytest.raises(NetworkError) as exc:
            self_calibrate(blunder)
        if factor > 1:
            assert off > extent
            assert str(exc.value) == (
                f"station S2: the reading {observed[j]:.6g} mm of point "
                f"{net.point_ids[net.obs_point[j]]} differs from the segment's median reading by "
                f"{off:.4g} mm, more than the points' extent ({extent:.0f} mm): a blunder")
            assert (exc.value.observation, exc.value.column) == (j, "distance")
        else:
            assert off < extent
            assert "off the sphere" in str(exc.value)  # caught by the fit instead


def test_a_reading_off_the_sphere_is_named_with_its_misfit() -> None:
    """A 30 mm slip in one of S2's 12 readings: below the extent test, above START_MISFIT_MM;
    its misfit is that of the station's linear fit, recomputed here with numpy's lstsq."""
    net, _ = exact()
    j = int(np.flatnonzero(net.obs_station == 1)[3])
    observed = net.observed.copy()
    observed[j] += 30.0
    rows = np.flatnonzero(net.obs_station == 1)
    c = net.nominal.mean(axis=0)
    p = net.nominal[net.obs_point[rows]] - c
    ell = observed[rows]
    design = np.column_stack([2 * p, 2 * ell, -np.ones(len(rows))])
    x = np.linalg.lstsq(design, np.sum(p * p, axis=1) - ell**2, rcond=None)[0]
    misfit = np.abs(np.linalg.norm(p - x[:3], axis=1) - x[3] - ell)
    worst = int(np.argmax(misfit))
    assert misfit[worst] > START_MISFIT_MM == 10.0
    with pytest.raises(NetworkError) as exc:
        self_calibrate(replace(net, observed=observed))
    assert str(exc.value) == (
        f"station S2: the reading {observed[rows[worst]]:.6g} mm of point "
        f"{net.point_ids[net.obs_point[rows[worst]]]} is {misfit[worst]:.4g} mm off the sphere "
        "the station's readings fit (eq. 9-13): a blunder, or a wrong station or point id")
    assert (exc.value.observation, exc.value.column) == (int(rows[worst]), "distance")
    observed[j] -= 30.0 - 5.0  # 5 mm: within START_MISFIT_MM, left to the adjustment
    self_calibrate(replace(net, observed=observed))


def test_readings_that_overflow_are_refused() -> None:
    net, _ = exact()
    rows = np.flatnonzero(net.obs_station == 2)
    observed = net.observed.copy()
    observed[rows] = 1e200  # all alike: no blunder by the median, but ell² overflows
    with pytest.raises(NetworkError) as exc:
        self_calibrate(replace(net, observed=observed))
    assert str(exc.value) == ("station S3: the readings cannot be fitted (eq. 9-13 overflow); "
                              "implausible reading 1e+200 mm")
    assert (exc.value.observation, exc.value.column) == (int(rows[0]), "distance")


def test_points_in_one_plane_leave_the_linear_start_rank_deficient() -> None:
    """Absolute distances to points in one plane: refused; relative distances re-homed at a
    plane change (each segment's points in one plane): the nonlinear start finds the station."""
    rng = np.random.default_rng(3)
    xy = rng.uniform(-400, 400, (10, 2))
    flat = np.column_stack([xy, np.zeros(10)])
    m = 4
    point, segment = np.repeat(np.arange(10), m), np.tile(np.arange(m), 10)
    length = np.linalg.norm(flat[point] - STATIONS[segment], axis=1)
    names = [f"S{k + 1}" for k in range(m)]
    net = Network([f"P{i}" for i in range(10)], flat, names, names, np.arange(m), point,
                  segment, length, False)
    with pytest.raises(NetworkError, match=(
            r"^station S1: the linear self-calibration \(eq\. 9-13\) is rank deficient \(rank 3 "
            r"of 4\); the points it sees do not span 3D space$")):
        self_calibrate(net)
    # relative, one segment per station, points in one plane: refused too
    rel = replace(net, relative=True, observed=length - 50.0)
    with pytest.raises(NetworkError, match=r"rank deficient \(rank 4 of 5\)"):
        self_calibrate(rel)
    # two planes z = 0 and z = 300, S1 re-homed between them: segments S1, S1b
    pts = np.vstack([flat, flat[:6] + np.array([0, 0, 300.0])])
    point = np.concatenate([np.arange(10), np.arange(10, 16)])
    seg = np.array([0] * 10 + [1] * 6)
    dead = np.array([50.0, 80.0])
    ell = np.linalg.norm(pts[point] - STATIONS[0], axis=1) - dead[seg]
    one = Network([f"P{i}" for i in range(16)], pts, ["S1"], ["S1", "S1b"], np.array([0, 0]),
                  point, seg, ell, True)
    st = self_calibrate(one)
    np.testing.assert_allclose(st.stations[0], STATIONS[0], atol=1e-6)
    np.testing.assert_allclose(st.dead_path, dead, atol=1e-6)


def test_the_start_is_the_linear_least_squares_solution_of_eq_9_13() -> None:
    """With the nominal points 0.05 mm off the truth the readings fit no sphere exactly: the
    start is then the least-squares solution of x² + y² + z² − l² = 2xX + 2yY + 2zZ + 2l d_g − a_g
    (points centred on the network's centroid; a station's segments share X, Y, Z), written out
    here with numpy's lstsq, not a nonlinear fit of the distances."""
    net, _ = build(False)
    st = self_calibrate(net)
    centre = net.nominal.mean(axis=0)
    for k in range(net.n_stations):
        rows = np.flatnonzero(net.obs_station == k)
        segments = np.flatnonzero(net.segment_station == k)
        p = net.nominal[net.obs_point[rows]] - centre
        ell = net.observed[rows]
        design = np.zeros((len(rows), 3 + 2 * len(segments)))
        design[:, :3] = 2 * p
        for c, g in enumerate(segments):
            mine = net.obs_segment[rows] == g
            design[mine, 3 + 2 * c] = 2 * ell[mine]
            design[mine, 4 + 2 * c] = -1.0
        x = np.linalg.lstsq(design, np.sum(p * p, axis=1) - ell**2, rcond=None)[0]
        np.testing.assert_allclose(st.stations[k], x[:3] + centre, rtol=0, atol=1e-7)
        np.testing.assert_allclose(st.dead_path[segments], x[3::2], rtol=0, atol=1e-7)
    assert len(np.flatnonzero(net.segment_station == 1)) == 2  # S2 re-homed: two d_g


def test_a_reading_that_is_not_a_number_is_named_without_numpy_warnings() -> None:
    import warnings

    net, _ = exact()
    rows = np.flatnonzero(net.obs_station == 2)
    observed = net.observed.copy()
    observed[rows[5]] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the overflow is refused, not warned about
        with pytest.raises(NetworkError) as exc:
            self_calibrate(replace(net, observed=observed))
        observed[rows] = 1e200
        with pytest.raises(NetworkError, match=r"eq\. 9-13 overflow"):
            self_calibrate(replace(net, observed=observed))
    assert str(exc.value) == ("station S3: the readings cannot be fitted (eq. 9-13 overflow); "
                              "implausible reading nan mm")
    assert exc.value.observation == int(rows[5])


def test_a_station_whose_points_lie_in_a_plane_off_the_centre_is_refused() -> None:
    """S1 sees only the points of the plane z = 0 while the others see points at z = 300 mm
    too: S1's points are centred on their own mean before their spread is judged."""
    rng = np.random.default_rng(6)
    low = np.column_stack([rng.uniform(-400, 400, (8, 2)), np.zeros(8)])
    high = np.column_stack([rng.uniform(-400, 400, (6, 2)), np.full(6, 300.0)])
    pts = np.vstack([low, high])
    point, segment = [], []
    for k in range(4):
        for i in range(8 if k == 0 else 14):
            point.append(i)
            segment.append(k)
    point, segment = np.array(point), np.array(segment)
    ell = np.linalg.norm(pts[point] - STATIONS[segment], axis=1) - 100.0
    names = [f"S{k + 1}" for k in range(4)]
    net = Network([f"P{i}" for i in range(14)], pts, names, names, np.arange(4), point, segment,
                  ell, True)
    with pytest.raises(NetworkError, match=(
            r"^station S1: the linear self-calibration \(eq\. 9-13\) is rank deficient \(rank 4 "
            r"of 5\); the points it sees do not span 3D space$")):
        self_calibrate(net)


@pytest.mark.parametrize("gap", [2.0, 5.0])
@pytest.mark.parametrize("k", [0, 5], ids=["above", "below"])
def test_the_nonlinear_start_of_two_close_planes_tries_both_sides(k: int, gap: float) -> None:
    """A station re-homed between two planes only ``gap`` mm apart: eq. 9-13 lose its height,
    and its mirror image through the planes nearly fits; the nonlinear start, tried on both
    sides along the planes' normal, keeps the true side (S1 above the planes, S6 below)."""
    rng = np.random.default_rng(3)
    flat = np.column_stack([rng.uniform(-400, 400, (10, 2)), np.zeros(10)])
    pts = np.vstack([flat, flat[:6] + np.array([0, 0, gap])])
    seg = np.array([0] * 10 + [1] * 6)
    dead = np.array([50.0, 80.0])
    ell = np.linalg.norm(pts - STATIONS[k], axis=1) - dead[seg]
    one = Network([f"P{i}" for i in range(16)], pts, ["S"], ["S", "Sb"], np.array([0, 0]),
                  np.arange(16), seg, ell, True)
    st = self_calibrate(one)
    np.testing.assert_allclose(st.stations[0], STATIONS[k], atol=1e-6)
    np.testing.assert_allclose(st.dead_path, dead, atol=1e-6)


def planes_and_a_block(station: np.ndarray, gap: float, lift: float, width: float = 800.0
                       ) -> tuple[Network, np.ndarray]:
    """Station S re-homed between two planes z = 0 (10 points) and z = ``gap`` (6), ``width``
    mm wide, which it alone sees; stations S2-S4 see those and a block of 12 points around z =
    ``lift``, which moves the network's centre off the planes. Noise-free relative distances,
    nominal = truth. Returns it and the dead paths."""
    rng = np.random.default_rng(3)
    flat = np.column_stack([rng.uniform(-width / 2, width / 2, (10, 2)), np.zeros(10)])
    block = rng.uniform(-400, 400, (12, 3)) * [1, 1, lift / 900.0] + [0, 0, lift]
    pts = np.vstack([flat, flat[:6] + np.array([0.0, 0.0, gap]), block])
    point, seg = list(range(16)), [0] * 10 + [1] * 6
    for k in range(3):
        point += list(range(28))
        seg += [2 + k] * 28
    point, seg = np.array(point), np.array(seg)
    segment_station = np.array([0, 0, 1, 2, 3])
    stations = np.vstack([station, STATIONS[1:4]])
    dead = np.array([50.0, 80.0, 100.0, 120.0, 140.0])
    ell = np.linalg.norm(pts[point] - stations[segment_station[seg]], axis=1) - dead[seg]
    net = Network([f"P{i}" for i in range(28)], pts, ["S", "S2", "S3", "S4"],
                  ["S", "Sb", "S2", "S3", "S4"], segment_station, point, seg, ell, True)
    return net, dead


@pytest.mark.parametrize(("station", "gap", "lift", "width"), [
    ([0.0, 0.0, -1500.0], 2.0, 300.0, 800.0), ([100.0, 1200.0, -300.0], 20.0, 300.0, 800.0),
    ([0.0, 0.0, 1500.0], 2.0, 0.0, 800.0), ([-900.0, -700.0, 300.0], 20.0, 0.0, 800.0),
    ([0.0, 0.0, -3000.0], 2.0, 2000.0, 800.0), ([0.0, 0.0, 3000.0], 600.0, 0.0, 800.0),
    ([0.0, 0.0, -1500.0], 600.0, 2000.0, 800.0), ([0.0, 0.0, -300.0], 20.0, 2000.0, 200.0),
    ([0.0, 0.0, 300.0], 600.0, 0.0, 800.0), ([0.0, 0.0, 800.0], 600.0, 0.0, 800.0),
    ([300.0, -200.0, 3000.0], 600.0, 0.0, 800.0)])
def test_the_nonlinear_start_finds_the_station_not_its_mirror_image(station, gap: float,
                                                                   lift: float,
                                                                   width: float) -> None:
    """A station re-homed between two parallel planes: eq. 9-13 lose its height along their
    normal, and its mirror image through the planes nearly fits. Exact readings give the
    simulated station and dead paths to 1e-6 mm wherever the planes lie from the network's
    centre (the block), however far apart and wide they are, and from either side or between
    them. Measured with the start of session 9 (trial starts at ±0.5, 1, 2 extents along the
    cloud's least-spread direction from the minimum-norm linear solution): the first four 3001,
    606, 2999 and 587 mm off (that solution up to several extents off the planes, on one side;
    the mirror images fit these exact readings to 0.02 … 0.9 mm rms, within START_MISFIT_MM);
    with the starts moved to the planes' mean plane, planes 600 mm apart and 800 mm wide (the
    6th and 7th) still 5731 and 3519 mm off (the cloud spreads least across the planes, not
    along their normal), the 8th 613 mm off from the mean plane of the points' mean coordinate
    (one number; 844 mm below the network's centre, extent 222 mm), and the 9th, midway
    between the planes, refused as a 61 mm blunder (every start outside them). The last two
    hold the roots: with c_g taken from the other segment's plane the 10th, with + a_g in
    their constant or from the feet on the planes alone the 11th end at the mirror image."""
    net, dead = planes_and_a_block(np.array(station), gap, lift, width)
    st = self_calibrate(net)
    np.testing.assert_allclose(st.stations[0], station, rtol=0, atol=1e-6)
    np.testing.assert_allclose(st.stations[1:], STATIONS[1:4], rtol=0, atol=1e-6)
    np.testing.assert_allclose(st.dead_path, dead, rtol=0, atol=1e-6)


def random_two_planes(rng: np.random.Generator) -> tuple[Network, np.ndarray, np.ndarray]:
    """Station S re-homed between two parallel planes of 4-11 points each, which it alone sees:
    gap 2-600 mm, 200-1600 mm wide, turned at random half the time, S 30-3000 mm above or
    below them or between them, off their middle by up to 1.5 widths; with 0-29 more points
    seen by three other stations (with the planes' points) moving the network's centre by up
    to 3 m. Exact relative distances, nominal = truth. Returns the network, S and S's two
    dead paths, mm."""
    turn = Rotation.random(random_state=rng).as_matrix() if rng.random() < 0.5 else np.eye(3)
    gap = float(rng.choice([2.0, 5.0, 20.0, 100.0, 300.0, 600.0]))
    size = rng.uniform(100, 800)
    height = rng.choice([-1, 1]) * rng.choice([30.0, 100.0, 300.0, 800.0, 1500.0, 3000.0])
    if rng.random() < 0.25:
        height = rng.uniform(0.1, 0.9) * gap
    na, nb = rng.integers(4, 12, 2)
    planes = np.vstack([np.column_stack([rng.uniform(-size, size, (na, 2)), np.zeros(na)]),
                        np.column_stack([rng.uniform(-size, size, (nb, 2)), np.full(nb, gap)])])
    shift = rng.uniform(-1000, 1000, 3)
    station = np.array([*rng.uniform(-1.5, 1.5, 2) * size, height]) @ turn.T + shift
    block = rng.uniform(-600, 600, (rng.integers(0, 30), 3)) + rng.uniform(-3000, 3000, 3)
    pts = np.vstack([planes @ turn.T + shift, block])
    point, seg = list(range(na + nb)), [0] * na + [1] * nb
    for k in range(3):
        point += list(range(len(pts)))
        seg += [2 + k] * len(pts)
    point, seg = np.array(point), np.array(seg)
    others = np.array([[-2500, -2000, 1500.0], [2500, -1800, 1200.0], [2000, 2500, -1400.0]])
    stations = np.vstack([station, others])
    segment_station = np.array([0, 0, 1, 2, 3])
    dead = rng.uniform(50, 400, 5)
    ell = np.linalg.norm(pts[point] - stations[segment_station[seg]], axis=1) - dead[seg]
    net = Network([f"P{i}" for i in range(len(pts))], pts, ["S", "S2", "S3", "S4"],
                  ["S", "Sb", "S2", "S3", "S4"], segment_station, point, seg, ell, True)
    return net, station, dead[:2]


def test_random_two_plane_networks_give_the_true_station() -> None:
    """42 networks of :func:`random_two_planes`: exact readings give S and its two dead paths
    to 1e-6 mm, the other stations too. Among them every term of the roots matters (measured:
    b / b for b², + a_g, + d_g² or 2 d_g for − d_g² leave 1-3 of the 42 at the mirror image,
    184 to 2531 mm off; d_g³ one refused as a blunder), and the roots themselves: from the feet
    on the two planes alone 4 end at the mirror image (up to 2531 mm off) and 2 are refused."""
    for seed in range(42):
        net, station, dead = random_two_planes(np.random.default_rng(seed))
        st = self_calibrate(net)
        np.testing.assert_allclose(st.stations[0], station, rtol=0, atol=1e-6, err_msg=seed)
        np.testing.assert_allclose(st.dead_path[:2], dead, rtol=0, atol=1e-6, err_msg=seed)
        np.testing.assert_allclose(st.stations[1:], [[-2500, -2000, 1500.0],
                                                     [2500, -1800, 1200.0],
                                                     [2000, 2500, -1400.0]], rtol=0, atol=1e-6)


@pytest.mark.parametrize("k", [0, 5], ids=["above", "below"])
def test_a_station_re_homed_across_three_planes(k: int) -> None:
    """Three parallel planes z = 0, 20 and 50 mm (10, 6, 6 points), a segment each: eq. 9-13
    lose the height as for two; the start, from every segment's roots, is the station and
    its three dead paths."""
    rng = np.random.default_rng(4)
    flat = np.column_stack([rng.uniform(-400, 400, (10, 2)), np.zeros(10)])
    pts = np.vstack([flat, flat[:6] + np.array([0, 0, 20.0]), flat[4:] + np.array([0, 0, 50.0])])
    seg = np.array([0] * 10 + [1] * 6 + [2] * 6)
    dead = np.array([50.0, 80.0, 120.0])
    ell = np.linalg.norm(pts - STATIONS[k], axis=1) - dead[seg]
    net = Network([f"P{i}" for i in range(22)], pts, ["S"], ["S", "Sb", "Sc"],
                  np.array([0, 0, 0]), np.arange(22), seg, ell, True)
    st = self_calibrate(net)
    np.testing.assert_allclose(st.stations[0], STATIONS[k], rtol=0, atol=1e-6)
    np.testing.assert_allclose(st.dead_path, dead, rtol=0, atol=1e-6)
