"""The tables' header lines, their re-check figure and the options each format fits with
(reports/export/tables.py: ``describe``, ``recheck``, ``export_fit``), against values worked
by hand (fast).

- ``describe``: the node status of docs/export-tables.md ("Beyond the fit volume the tables
  hold the edge value"), worked out here node by node on a travel X 0..400, Y 0..200,
  Z −200..0 mm at a 100 mm pitch: a node inside the fit volume is "measured" (or
  "extrapolated" where the volume reaches beyond the measured range), one outside whose
  interval reaches into it "edge", the others "held", FANUC's held nodes on the reference's
  side "to zero"; the fit volume's edges on a node, 0.5 mm off one, and between nodes.
- ``recheck``: the datum-free figure of a shear (tests/test_datum_core.py's module docstring:
  the least-squares rigid motion of e_i = −s d_j over a box leaves max and RMS in closed
  form, and their u are σ/|θ| of them for a map of one parameter θ ± σ) — of a map (with u)
  and of a plain function (without), seen through the tool offset, with the tables'
  share and a baseline taken off.
- ``export_fit``: each format's options (docs/export-tables.md, docs/export-fanuc.md,
  docs/export-sinumerik.md) on a machine whose error is linear positioning plus squareness,
  which the tables describe exactly where they can, so the tables and what they leave are
  known: the squareness merged, left to a matrix or a table of its own (nothing left), or
  left out (all of it left); FANUC's tables zero at the reference position (0 by default,
  clipped into the travel), SINUMERIK's at the reference points given (axes not given not
  pinned).

Each test well under a CPU-second (mutation testing: docs/testing.md).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from helpers_hand_maps import PITCH as MAP_PITCH
from helpers_hand_maps import TRAVEL as MAP_TRAVEL
from helpers_hand_maps import map_of
from test_datum_core import REGION, shear

from app.compensation import MapError
from reports.export.base import CompensationInput, ExportError
from reports.export.tables import describe, export_fit, recheck

TRAVEL = {"X": (0.0, 400.0), "Y": (0.0, 200.0), "Z": (-200.0, 0.0)}
PITCH = {"X": 100.0, "Y": 100.0, "Z": 100.0}
#: Positioning errors a (mm per mm) and squareness (rad) of the hand machine.
SLOPE = {"X": 2e-5, "Y": -1e-5, "Z": 3e-5}
SQ = {"EC0Y": 5e-6, "EB0Z": -4e-6, "EA0Z": 3e-6}
NODES = {"X": np.array([0.0, 100.0, 200.0, 300.0, 400.0]), "Y": np.array([0.0, 100.0, 200.0]),
         "Z": np.array([-200.0, -100.0, 0.0])}
#: The evaluation grid's samples (nodes and mid-points; the volume's edges are nodes).
SAMPLES = {"X": np.arange(0.0, 401.0, 50.0), "Y": np.arange(0.0, 201.0, 50.0),
           "Z": np.arange(-200.0, 1.0, 50.0)}


def machine_error(zeros=None, squareness=None):
    """e = a_k (p_k − z_k) on each axis (zero at ``zeros``) plus the squareness field
    Δx = −EC0Y·y + EB0Z·z, Δy = −EA0Z·z (DESIGN.md), mm; the tool offset plays no part."""
    z = {"X": 0.0, "Y": 0.0, "Z": 0.0, **(zeros or {})}
    sq = SQ if squareness is None else squareness

    def error(p, t):
        p = np.asarray(p, float)
        e = np.stack([SLOPE[a] * (p[:, k] - z[a]) for k, a in enumerate("XYZ")], axis=1)
        e[:, 0] += -sq["EC0Y"] * p[:, 1] + sq["EB0Z"] * p[:, 2]
        e[:, 1] += -sq["EA0Z"] * p[:, 2]
        return e

    return error


def make_input(volumetric=None, measured_range=None, squareness=None, travel=None,
               pitch=None) -> CompensationInput:
    rows = [(name[2], q, name, SLOPE[name[1]] * q if name[1] == name[2] else 0.0, 0.0)
            for name in ("EXX", "EYY", "EZZ", "EYX", "EZX", "EXY", "EZY", "EXZ", "EYZ")
            for q in NODES[name[2]]]
    frame = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])
    return CompensationInput("m", dict(travel or TRAVEL), dict(pitch or PITCH), ("X", "Y", "Z"),
                             (), frame, dict(SQ if squareness is None else squareness),
                             volumetric or machine_error(squareness=squareness),
                             measured_range=measured_range)


# --- describe ----------------------------------------------------------------------------

#: Measured X 150..250 (between nodes), Y 0..199.5 (0.5 mm short of the node 200, on the
#: node 0), Z −99.5..0 (0.5 mm inside the node −100, on the node 0).
RANGE = {"X": (150.0, 250.0), "Y": (0.0, 199.5), "Z": (-99.5, 0.0)}
EDGE = "edge: fitted from the measured part of its interval"
HELD = "held: the table's value at that range's edge"


def extrapolated(rng: str) -> str:
    return (f"extrapolated: inside the fit volume but beyond the measured range {rng}, the "
            "tables fit the model's extrapolation there; --extrapolation hold holds only "
            "beyond the fit volume")


def to_zero(axis: str, at: str) -> str:
    return ("to zero: from the table's value at that range's edge linearly to 0 at the "
            f"reference position {axis} {at} mm, where the control's compensation is zero, "
            "then held")


def test_describe_the_measured_range_held_beyond() -> None:
    """X: 200 inside, 100 and 300 outside with an interval reaching in (edge), 0 and 400
    held; Y: 200 lies 0.5 mm beyond 199.5 (edge, its interval reaches in); Z: −100 lies
    0.5 mm beyond −99.5 (edge), −200 held (its interval ends at −100, outside)."""
    assert describe(make_input(measured_range=RANGE)) == [
        "tables: least squares: the values that leave the least volumetric error over "
        "X 150..250, Y 0..199.5, Z -99.5..0 mm",
        f"axis X nodes: measured 200; edge 100, 300; held 0, 400 mm ({EDGE}; {HELD})",
        f"axis Y nodes: measured 0..100; edge 200 mm ({EDGE})",
        f"axis Z nodes: measured 0; edge -100; held -200 mm ({EDGE}; {HELD})"]


def test_describe_the_lines_method_and_no_measured_range() -> None:
    """``lines`` names the component values; a map without a measured range is fitted over
    its travel, every node measured."""
    assert describe(make_input(), "lines") == [
        "tables: component values along the reference lines; fit volume X 0..400, Y 0..200, "
        "Z -200..0 mm",
        "axis X nodes: measured 0..400 mm", "axis Y nodes: measured 0..200 mm",
        "axis Z nodes: measured -200..0 mm"]


def test_describe_the_models_extrapolation_over_the_travel() -> None:
    """``model``: the fit volume is the travel; nodes beyond the measured range (by more than
    1e-9 mm: Y 200 is 0.5 mm beyond, Y 0 and Z 0 lie on its edges) are extrapolated."""
    assert describe(make_input(measured_range=RANGE), extrapolation="model") == [
        "tables: least squares: the values that leave the least volumetric error over "
        "X 0..400, Y 0..200, Z -200..0 mm (the model's extrapolation)",
        f"axis X nodes: measured 200; extrapolated 0..100, 300..400 mm "
        f"({extrapolated('150..250 mm')})",
        f"axis Y nodes: measured 0..100; extrapolated 200 mm ({extrapolated('0..199.5 mm')})",
        f"axis Z nodes: measured 0; extrapolated -200..-100 mm "
        f"({extrapolated('-99.5..0 mm')})"]


def test_describe_a_volume_beyond_the_measured_range_on_one_axis() -> None:
    """A fit volume X 100..300 beyond the measured X 150..250: 100 and 300 extrapolated
    (inside the volume), 0 and 400 held (their intervals touch the volume only at its edge);
    the axes not given keep the measured range."""
    got = describe(make_input(measured_range=RANGE), volume={"X": (100.0, 300.0)})
    assert got[0] == ("tables: least squares: the values that leave the least volumetric "
                      "error over X 100..300, Y 0..199.5, Z -99.5..0 mm")
    assert got[1] == (f"axis X nodes: measured 200; extrapolated 100, 300; held 0, 400 mm "
                      f"({extrapolated('150..250 mm')}; {HELD})")


def test_describe_the_held_nodes_that_go_to_zero() -> None:
    """FANUC's zero_at (lsq): X 0 lies on the held node 0 (to zero), Z −200 on the held node
    −200 (to zero), Y 100 inside the volume (the constrained fit: nothing goes to zero); X 400
    stays held (the other side). ``lines`` subtracts the value there: no node goes to zero."""
    inp = make_input(measured_range=RANGE)
    zero = {"X": 0.0, "Y": 100.0, "Z": -200.0}
    assert describe(inp, "lsq", "hold", None, zero)[1:] == [
        f"axis X nodes: measured 200; edge 100, 300; held 400; to zero 0 mm "
        f"({EDGE}; {HELD}; {to_zero('X', '0')})",
        f"axis Y nodes: measured 0..100; edge 200 mm ({EDGE})",
        f"axis Z nodes: measured 0; edge -100; to zero -200 mm ({EDGE}; {to_zero('Z', '-200')})"]
    lines = describe(inp, "lines", "hold", None, zero)
    assert lines[1:] == describe(inp, "lines")[1:]
    assert "to zero" not in " ".join(lines)


# --- recheck -----------------------------------------------------------------------------

def test_recheck_of_a_map_with_its_u_by_hand() -> None:
    """A map of EAZ[P1] = r ± σ seen through t = (0, 0, −250): e_y = −s z, s = 2 r t_z / 1000
    (tests/test_datum_core.py), less tables that describe β of that shear plus a rigid motion:
    (1 − β) × the shear's datum-free max and RMS over REGION, u σ/r of the shear's."""
    r, sr, beta, t = 8e-6, 1e-6, 0.25, (0.0, 0.0, -250.0)
    s = 2.0 * r * t[2] / 1000.0
    m = map_of({"EAZ[P1]": r}, {"EAZ[P1]": sr**2})
    inp = make_input(MapError(m), travel=MAP_TRAVEL, pitch=MAP_PITCH)

    def described(p):
        p = np.asarray(p, float)
        out = np.zeros_like(p)
        out[:, 1] = -beta * s * p[:, 2]
        return out + np.array([3e-3, -2e-3, 1e-3]) + np.cross([4e-6, -6e-6, 5e-6],
                                                               p - [300.0, 2000.0, -70.0])

    got = recheck(inp, REGION, t, described)
    mx, rms, _ = shear(s, "Y", "Z")
    assert got["max_recheck"] == pytest.approx((1 - beta) * mx, rel=1e-9)
    assert got["rms_recheck"] == pytest.approx((1 - beta) * rms, rel=1e-9)
    assert got["u_max_recheck"] == pytest.approx(mx * sr / r, rel=1e-9)
    assert got["u_rms_recheck"] == pytest.approx(rms * sr / r, rel=1e-9)
    assert sorted(got) == ["max_recheck", "rms_recheck", "u_max_recheck", "u_rms_recheck"]
    # at t = 0 the roll shows nothing: only what the tables describe is left (rigid: none)
    zero = recheck(inp, REGION, [0.0, 0.0, 0.0], lambda p: np.zeros_like(np.asarray(p, float)))
    assert [zero[k] for k in ("max_recheck", "rms_recheck")] == [0.0, 0.0]


def test_recheck_of_a_plain_function_with_a_baseline() -> None:
    """The same shear as a function of (p, t) with no map behind it (u None), with a baseline
    the error includes and the fit does not (``--baseline``): both taken off, (1 − β) × the
    shear's figures; without taking off the baseline (a shear of x by y) they differ."""
    beta, t = 0.25, np.array([0.0, 0.0, -250.0])
    s = 2.0 * 8e-6 * t[2] / 1000.0
    b = 7e-6

    def base(p):
        p = np.asarray(p, float)
        return np.stack([-b * p[:, 1], np.zeros(len(p)), np.zeros(len(p))], axis=1)

    def volumetric(p, tt):
        p = np.asarray(p, float)
        e = np.zeros_like(p)
        e[:, 1] = -2.0 * 8e-6 * tt[2] / 1000.0 * p[:, 2]
        return e + base(p) + np.array([1e-3, 2e-3, -4e-3])

    def described(p):
        out = np.zeros_like(np.asarray(p, float))
        out[:, 1] = -beta * s * np.asarray(p, float)[:, 2]
        return out

    inp = make_input(volumetric, travel=MAP_TRAVEL, pitch=MAP_PITCH)
    got = recheck(inp, REGION, tuple(t), described, base)
    mx, rms, _ = shear(s, "Y", "Z")
    assert got == {"rms_recheck": pytest.approx((1 - beta) * rms, rel=1e-9),
                   "max_recheck": pytest.approx((1 - beta) * mx, rel=1e-9),
                   "u_rms_recheck": None, "u_max_recheck": None}
    without = recheck(inp, REGION, tuple(t), described)
    assert without["rms_recheck"] > got["rms_recheck"] * 1.5


def test_recheck_takes_the_rms_on_the_maps_own_nodes() -> None:
    """e_x = c (x − 750)² over REGION (X 100..1400, centred on 750): its rigid motion is the
    translation c L²/12 (every node set here is symmetric about the centre, so no rotation),
    leaving c (d² − L²/12); |e'|² is of degree 4, which composite 2-point Gauss-Legendre does
    not integrate exactly, so the RMS is that quadrature's on the nodes of the map's pitch
    (100 mm: X 100, 200, …, 1400; helpers_hand_maps.composite_gauss), not on another node
    set (150 mm steps differ in the 5th digit); the max c (650² − L²/12) at X's ends."""
    from helpers_hand_maps import composite_gauss

    c, lx = 1e-8, 1300.0

    def volumetric(p, t):
        p = np.asarray(p, float)
        return np.stack([c * (p[:, 0] - 750.0) ** 2, 0 * p[:, 0], 0 * p[:, 0]], axis=1)

    def rms_on(nodes):
        x, w = composite_gauss(nodes)
        return float(np.sqrt(np.sum(w * (c * ((x - 750.0) ** 2 - lx**2 / 12)) ** 2)
                             / np.sum(w)))

    inp = make_input(volumetric, travel=MAP_TRAVEL, pitch=MAP_PITCH)
    got = recheck(inp, REGION, (0.0, 0.0, 0.0), lambda p: np.zeros_like(np.asarray(p, float)))
    assert got["rms_recheck"] == pytest.approx(rms_on(np.arange(100.0, 1401.0, 100.0)),
                                               rel=1e-9)
    other = rms_on(np.r_[100.0, np.arange(150.0, 1351.0, 150.0), 1400.0])
    assert abs(got["rms_recheck"] / other - 1) > 1e-6  # premise: the nodes show
    assert got["max_recheck"] == pytest.approx(c * (650.0**2 - lx**2 / 12), rel=1e-9)


def test_recheck_of_a_function_whose_model_has_no_covariance() -> None:
    """A volumetric error with a ``model`` that is not a map (here the simulator's truth,
    drivers/sim/machine_model.ErrorModel, which carries no covariance): the figure of the
    function, u None — as for the plain function of the same shear."""
    from drivers.sim.machine_model import ErrorModel

    s = 4e-6

    class Truth:
        model = ErrorModel(("X", "Y", "Z"), (), {}, {"EC0Y": s})

        def __call__(self, p, t):
            return self.model.error(p, t)

    inp = make_input(Truth(), travel=MAP_TRAVEL, pitch=MAP_PITCH)
    got = recheck(inp, REGION, (0.0, 0.0, 0.0), lambda p: np.zeros_like(np.asarray(p, float)))
    mx, rms, _ = shear(s, "X", "Y")
    assert got == {"rms_recheck": pytest.approx(rms, rel=1e-9),
                   "max_recheck": pytest.approx(mx, rel=1e-9),
                   "u_rms_recheck": None, "u_max_recheck": None}


# --- export_fit --------------------------------------------------------------------------

def _field_stats(sq: dict, centred: bool) -> tuple[float, float]:
    """(RMS, max) of |Δ| over the evaluation grid (SAMPLES, every combination) of the
    squareness field Δx = −EC0Y·y + EB0Z·z, Δy = −EA0Z·z, its mean over the grid taken off
    when ``centred`` (what positioning tables leave of it), mm."""
    y, z = np.meshgrid(SAMPLES["Y"], SAMPLES["Z"], indexing="ij")
    if centred:
        y, z = y - SAMPLES["Y"].mean(), z - SAMPLES["Z"].mean()
    dx, dy = -sq["EC0Y"] * y + sq["EB0Z"] * z, -sq["EA0Z"] * z
    n = np.hypot(dx, dy)
    return float(np.sqrt(np.mean(n**2))), float(n.max())


def test_the_centred_squareness_field_by_hand() -> None:
    """The helper against a closed form: over Y 0..200 and Z −200..0 sampled every 50 mm
    (variance 5000 mm² each, independent) the centred field's mean square is
    5000 (EC0Y² + EB0Z² + EA0Z²), its max at a corner 100 √((|EC0Y| + |EB0Z|)² + EA0Z²)."""
    rms, mx = _field_stats(SQ, True)
    assert rms == pytest.approx(math.sqrt(5000.0 * sum(v**2 for v in SQ.values())), rel=1e-12)
    assert mx == pytest.approx(100.0 * math.hypot(9e-6, 3e-6), rel=1e-12)


def own(q, a, zero=0.0):
    return SLOPE[a] * (np.asarray(q, float) - zero)


def test_a_format_without_1d_tables_is_refused() -> None:
    for fmt in ("grid", "isg", "LINUXCNC"):
        with pytest.raises(ExportError) as err:
            export_fit(make_input(), fmt)
        assert str(err.value) == f"--format {fmt} writes no 1-D tables"


@pytest.mark.parametrize("kins", [None, "trivkins", "volmapkins", "matrixkins"])
def test_linuxcnc_positioning_tables_and_the_squareness(kins) -> None:
    """LinuxCNC writes positioning tables: a_k (q − 0) plus, with trivkins (the default), the
    squareness field's mean over the fit volume in X's and Y's (it cannot hold the rest, which
    is left: the centred field); a matrix kinematics carries the squareness: tables a_k q,
    nothing left. ``squareness`` is not a LinuxCNC option (ignored: ``none`` left the
    squareness a matrix carries in the residual before)."""
    options = {"squareness": "none"} | ({} if kins is None else {"kinematics": kins})
    fit = export_fit(make_input(), "linuxcnc", options)
    assert fit.structure == "positioning" and sorted(fit.tables) == [
        ("X", "X"), ("Y", "Y"), ("Z", "Z")]
    matrix = kins in ("volmapkins", "matrixkins")
    mean_x = 0.0 if matrix else -SQ["EC0Y"] * 100.0 + SQ["EB0Z"] * -100.0
    mean_y = 0.0 if matrix else -SQ["EA0Z"] * -100.0
    assert fit.table("X", "X") == pytest.approx(own(NODES["X"], "X") + mean_x, abs=1e-12)
    assert fit.table("Y", "Y") == pytest.approx(own(NODES["Y"], "Y") + mean_y, abs=1e-12)
    assert fit.table("Z", "Z") == pytest.approx(own(NODES["Z"], "Z"), abs=1e-12)
    rms, mx = (0.0, 0.0) if matrix else _field_stats(SQ, True)
    assert (fit.rms_after, fit.max_after) == (pytest.approx(rms, abs=1e-12),
                                             pytest.approx(mx, abs=1e-12))


@pytest.mark.parametrize("fmt, square", [("sinumerik", None), ("sinumerik", "merge"),
                                         ("sinumerik", "separate"), ("sinumerik", "none"),
                                         ("heidenhain", None), ("heidenhain", "none")])
def test_cross_tables_and_the_squareness(fmt, square) -> None:
    """SINUMERIK and HEIDENHAIN write cross tables. Merged (the default) the squareness is in
    Y→X, Z→X, Z→Y: −EC0Y (y − 100), EB0Z (z + 100), −EA0Z (z + 100) (zero mean over the
    nodes), its mean in X's and Y's own tables, nothing left; separate (tables of its own):
    the cross tables 0, nothing left; none: the cross tables 0 and all of the field left,
    its mean included."""
    fit = export_fit(make_input(), fmt, {} if square is None else {"squareness": square})
    assert fit.structure == "cross" and len(fit.tables) == 9
    merged = square in (None, "merge")
    k = 1.0 if merged else 0.0
    assert fit.table("Y", "X") == pytest.approx(-k * SQ["EC0Y"] * (NODES["Y"] - 100.0),
                                                abs=1e-12)
    assert fit.table("Z", "X") == pytest.approx(k * SQ["EB0Z"] * (NODES["Z"] + 100.0),
                                                abs=1e-12)
    assert fit.table("Z", "Y") == pytest.approx(-k * SQ["EA0Z"] * (NODES["Z"] + 100.0),
                                                abs=1e-12)
    for pair in (("X", "Y"), ("X", "Z"), ("Y", "Z")):
        assert fit.table(*pair) == pytest.approx(np.zeros(len(NODES[pair[0]])), abs=1e-12)
    mean_x = k * (-SQ["EC0Y"] * 100.0 + SQ["EB0Z"] * -100.0)
    assert fit.table("X", "X") == pytest.approx(own(NODES["X"], "X") + mean_x, abs=1e-12)
    assert fit.table("Y", "Y") == pytest.approx(own(NODES["Y"], "Y") + k * SQ["EA0Z"] * 100.0,
                                                abs=1e-12)
    rms, mx = _field_stats(SQ, False) if square == "none" else (0.0, 0.0)
    assert (fit.rms_after, fit.max_after) == (pytest.approx(rms, abs=1e-12),
                                             pytest.approx(mx, abs=1e-12))
    assert (fit.method, fit.extrapolation) == ("lsq", "hold")


@pytest.mark.parametrize("reference, zero", [
    (None, {"X": 0.0, "Y": 0.0, "Z": 0.0}),  # the default: 0
    (100.0, {"X": 100.0, "Y": 100.0, "Z": 0.0}),  # one number for all axes, clipped (Z)
    (-5000.0, {"X": 0.0, "Y": 0.0, "Z": -200.0}),  # clipped to the lower ends
    ({"X": 300.0, "Y": 50.0}, {"X": 300.0, "Y": 50.0, "Z": 0.0}),  # Z not given: 0
])
def test_fanuc_tables_are_zero_at_the_reference_position(reference, zero) -> None:
    """FANUC (docs/export-fanuc.md): the compensation is zero at the reference position, 0
    when not given, clipped into the travel. On e = a_k (p_k − zero_k), no squareness, the
    positioning tables that are zero there are a_k (q − zero_k) exactly, nothing left; a
    table pinned elsewhere could not be (it would leave a constant)."""
    fit = export_fit(make_input(machine_error(zero, {k: 0.0 for k in SQ}),
                                squareness={k: 0.0 for k in SQ}), "fanuc",
                     {"squareness": "none"} | ({} if reference is None
                                              else {"reference_position": reference}))
    assert fit.structure == "positioning"
    for a in "XYZ":
        assert fit.table(a, a) == pytest.approx(own(NODES[a], a, zero[a]), abs=1e-12), a
    assert fit.rms_after == pytest.approx(0.0, abs=1e-12)


def test_fanuc_pins_at_zero_by_default_where_the_error_is_not_zero() -> None:
    """With no reference position given FANUC's tables are still zero at 0 (the default),
    on a machine whose error is zero at (300, 50, −100) instead: they cannot then describe it
    exactly (something is left), and the unpinned LinuxCNC tables of the same machine are not
    zero there."""
    flat = {k: 0.0 for k in SQ}
    inp = make_input(machine_error({"X": 300.0, "Y": 50.0, "Z": -100.0}, flat), squareness=flat)
    fit = export_fit(inp, "fanuc")
    free = export_fit(inp, "linuxcnc")
    for a in "XYZ":
        assert np.interp(0.0, NODES[a], fit.table(a, a)) == pytest.approx(0.0, abs=1e-12), a
        assert abs(np.interp(0.0, NODES[a], free.table(a, a))) > 1e-4, a
    assert fit.rms_after > 1e-4 and free.rms_after == pytest.approx(0.0, abs=1e-12)


def test_fanuc_carries_the_squareness_whatever_squareness_says() -> None:
    """``squareness`` is SINUMERIK's and HEIDENHAIN's option: FANUC's positioning tables fit
    the error with its squareness, so what they leave is the same with ``none``."""
    inp = make_input()
    a, b = export_fit(inp, "fanuc"), export_fit(inp, "fanuc", {"squareness": "none"})
    assert a.rms_after > 1e-4 and b.rms_after == a.rms_after
    for key, v in a.tables.items():
        assert b.tables[key] == pytest.approx(v, abs=1e-15)


def test_sinumerik_reference_points_pin_only_the_axes_given() -> None:
    """SINUMERIK ``reference_point={"X": 300}``: every table of input X is zero at X 300;
    Y and Z are not pinned, so Y's constant −a_Y · 50 stays in Y's own table (pinned at Y 0 it
    would have to go into the Z→Y table). e = a_k (p_k − (300, 50, 0)_k)."""
    zero = {"X": 300.0, "Y": 50.0, "Z": 0.0}
    flat = {k: 0.0 for k in SQ}
    inp = make_input(machine_error(zero, flat), squareness=flat)
    fit = export_fit(inp, "sinumerik", {"reference_point": {"X": 300.0}})
    for a in "XYZ":
        assert fit.table(a, a) == pytest.approx(own(NODES[a], a, zero[a]), abs=1e-12), a
    for i, o in (("X", "Y"), ("X", "Z"), ("Y", "X"), ("Y", "Z"), ("Z", "X"), ("Z", "Y")):
        assert fit.table(i, o) == pytest.approx(np.zeros(len(NODES[i])), abs=1e-12), (i, o)
    assert fit.rms_after == pytest.approx(0.0, abs=1e-12)
    # without a reference point nothing is pinned: the same tables; FANUC's option is not
    # SINUMERIK's (ignored)
    for options in ({}, {"reference_position": 0.0}):
        free = export_fit(inp, "sinumerik", options)
        for key, v in fit.tables.items():
            assert free.tables[key] == pytest.approx(v, abs=1e-12), key
    # one number pins every axis there, clipped into the travel (X 300, Y 200, Z 0): on the
    # squareness machine every table of each input is zero there; unpinned, Y→X is not
    sq = make_input()
    every = export_fit(sq, "sinumerik", {"reference_point": 300.0})
    for a, at in (("X", 300.0), ("Y", 200.0), ("Z", 0.0)):
        for o in "XYZ":
            assert np.interp(at, NODES[a], every.table(a, o)) == pytest.approx(0.0, abs=1e-12)
    assert np.interp(200.0, NODES["Y"], export_fit(sq, "sinumerik").table("Y", "X")) == (
        pytest.approx(-SQ["EC0Y"] * 100.0, abs=1e-12))
    # a measured range smaller than the travel (nodes no sample sees, held): pinned at X 200
    # inside it, every X table is zero there, every value finite
    part = make_input(measured_range=RANGE)
    held = export_fit(part, "sinumerik", {"reference_point": {"X": 200.0}})
    assert all(np.all(np.isfinite(v)) for v in held.tables.values())
    for o in "XYZ":
        assert np.interp(200.0, NODES["X"], held.table("X", o)) == pytest.approx(0.0,
                                                                                 abs=1e-12)
    # a pin on Y alone (X, before it, not pinned): Y's tables zero at Y 200, X's not at X 300
    y_only = export_fit(sq, "sinumerik", {"reference_point": {"Y": 200.0}})
    for o in "XYZ":
        assert np.interp(200.0, NODES["Y"], y_only.table("Y", o)) == pytest.approx(0.0,
                                                                                   abs=1e-12)
    assert abs(np.interp(300.0, NODES["X"], y_only.table("X", "X"))) > 1e-4
    # reference_point is SINUMERIK's: the other formats' tables are not pinned by it
    for fmt in ("heidenhain", "linuxcnc"):
        ignored = export_fit(sq, fmt, {"reference_point": 300.0})
        plain = export_fit(sq, fmt)
        for key, v in plain.tables.items():
            assert ignored.tables[key] == pytest.approx(v, abs=1e-15), (fmt, key)


def test_the_method_extrapolation_and_volume_reach_the_fit() -> None:
    """``tables``, ``extrapolation``, ``volume`` are the fit's; the lines tables of this
    machine are its component values (a_k q, tool chain: sign +1) and the squareness."""
    inp = make_input(measured_range=RANGE)
    default = export_fit(inp, "heidenhain")
    assert (default.method, default.extrapolation) == ("lsq", "hold")
    assert default.volume == RANGE
    fit = export_fit(inp, "heidenhain", {"tables": "lines", "extrapolation": "model",
                                         "volume": {"X": (100.0, 300.0)}})
    assert (fit.method, fit.extrapolation) == ("lines", "model")
    assert fit.volume == {"X": (100.0, 300.0), "Y": TRAVEL["Y"], "Z": TRAVEL["Z"]}
    assert fit.table("Z", "Z") == pytest.approx(own(NODES["Z"], "Z"), abs=1e-12)
    assert fit.table("Y", "X") == pytest.approx(-SQ["EC0Y"] * NODES["Y"], abs=1e-12)


# --- the reference beyond the fit volume (3), the fit volume, the summary line -------------

@pytest.mark.parametrize("measured, at, table, zeroed", [
    # measured X 250..350: 0, 100 held, 200 and 400 edge; the reference 50 between the held
    # nodes: the line from f(250) = 250 a to 0 at 50, a·250 (q − 50)/200: 62.5 a at 100, and
    # −62.5 a at 0, the node beyond the reference holding the line's value there
    ((250.0, 350.0), 50.0, [-62.5, 62.5, 200.0, 300.0, 400.0], "0..100"),
    # measured X 50..150: 300, 400 held; the reference 350: from f(150) = 150 a to 0 at 350,
    # −0.75 a (q − 350): 37.5 a at 300, 400 beyond it holding −37.5 a
    ((50.0, 150.0), 350.0, [0.0, 100.0, 200.0, 37.5, -37.5], "300..400"),
    # the reference on the held node 0 (measured 150..250): the line a q there, 0 at 0
    ((150.0, 250.0), 0.0, [0.0, 100.0, 200.0, 300.0, 250.0], "0"),
    # two nodes beyond the reference hold the line's value at the first of them: measured
    # 350..400, reference 150: 1.75 a (q − 150): 87.5 a at 200, −87.5 a at 100 and at 0
    ((350.0, 400.0), 150.0, [-87.5, -87.5, 87.5, 300.0, 400.0], "0..200"),
    # measured 0..50, reference 250: −0.25 a (q − 250): 12.5 a at 200, −12.5 a at 300, 400
    ((0.0, 50.0), 250.0, [0.0, 100.0, 12.5, -12.5, -12.5], "200..400"),
    # the reference 0.5 mm beyond the node 100 (measured 350..400): 100 and 0 lie beyond it,
    # both at the line's value at 100, 350 a (100 − 100.5) / 249.5
    ((350.0, 400.0), 100.5, [-0.5 * 350 / 249.5, -0.5 * 350 / 249.5, 99.5 * 350 / 249.5,
                             300.0, 400.0], "0..200"),
    # the reference on the node 100 (measured 350..400): 1.4 a (q − 100), 140 a at 200, 0 at
    # 100, and 0 held beyond it (the module's "0 when the reference is a node"), not the
    # line's −140 a one pitch on
    ((350.0, 400.0), 100.0, [0.0, 0.0, 140.0, 300.0, 400.0], "0..200"),
    # likewise on the node 300 (measured 0..50): −0.2 a (q − 300), 20 a at 200, 0 at 300, 400
    ((0.0, 50.0), 300.0, [0.0, 100.0, 20.0, 0.0, 0.0], "200..400"),
    # on the held node next to the volume (200, measured 0..50): 0 there and beyond
    ((0.0, 50.0), 200.0, [0.0, 100.0, 0.0, 0.0, 0.0], "200..400"),
    # 0.5 mm beyond the node 100 towards the volume (reference 99.5, measured 350..400): 100
    # lies between it and the volume, on the line; only 0 is beyond, at its own line value
    ((350.0, 400.0), 99.5, [-99.5 * 350 / 250.5, 0.5 * 350 / 250.5, 100.5 * 350 / 250.5,
                            300.0, 400.0], "0..200"),
    # likewise on the hi side (reference 300.5, measured 0..50): 300 on the line, 400 beyond
    ((0.0, 50.0), 300.5, [0.0, 100.0, 100.5 * 50 / 250.5, 0.5 * 50 / 250.5,
                          -99.5 * 50 / 250.5], "200..400"),
    # 0.5 mm short of the node 300 (measured 0..50): 300 and 400 beyond it, both at the line's
    # value at 300, 50 a (300 − 299.5) / (50 − 299.5)
    ((0.0, 50.0), 299.5, [0.0, 100.0, 50 * 99.5 / 249.5, -25 / 249.5, -25 / 249.5],
     "200..400"),
])
def test_fanuc_reference_beyond_the_fit_volume_goes_to_zero(measured, at, table,
                                                             zeroed) -> None:
    """docs/export-tables.md, eq. (3): the fitted nodes (measured, edge) keep the
    unconstrained fit — a_X q exactly, e = a_X x being linear —, the held nodes on the
    reference's side go linearly from the fit's value at the volume's edge to 0 at the
    reference; the other side holds the edge value. Node values worked by hand (× a_X);
    the status and ``describe`` say "to zero" for them."""
    flat = {k: 0.0 for k in SQ}
    rng = {"X": measured, "Y": TRAVEL["Y"], "Z": TRAVEL["Z"]}
    inp = make_input(machine_error(None, flat), squareness=flat, measured_range=rng)
    fit = export_fit(inp, "fanuc", {"reference_position": {"X": at}})
    assert fit.table("X", "X") == pytest.approx(SLOPE["X"] * np.array(table), abs=1e-12)
    assert np.interp(at, NODES["X"], fit.table("X", "X")) == pytest.approx(0.0, abs=1e-12)
    assert fit.table("Y", "Y") == pytest.approx(own(NODES["Y"], "Y"), abs=1e-12)
    want = describe(inp, "lsq", "hold", None, {"X": at, "Y": 0.0, "Z": 0.0})[1]
    assert f"to zero {zeroed} mm" in want or f"to zero {zeroed};" in want
    assert fit.extent("X") == want.split(" (")[0]
    ends = [float(v) for v in zeroed.split("..")]
    assert list(NODES["X"][fit.status["X"] == "to zero"]) == [
        q for q in NODES["X"] if ends[0] <= q <= ends[-1]]


def test_fanuc_to_zero_with_held_nodes_on_both_sides() -> None:
    """Travel X 0..600, measured 250..350: 0, 100 and 500, 600 held, at 250 a and 350 a;
    the reference 50: the line from the fit's value at the edge 250 (among the fitted nodes
    200, 300, 400: 250 a, not an interpolation across held nodes) to 0 at 50: 62.5 a at 100,
    −62.5 a at 0 beyond it; the far side holds 350 a."""
    flat = {k: 0.0 for k in SQ}
    travel = {"X": (0.0, 600.0), "Y": TRAVEL["Y"], "Z": TRAVEL["Z"]}
    rng = {"X": (250.0, 350.0), "Y": TRAVEL["Y"], "Z": TRAVEL["Z"]}
    inp = make_input(machine_error(None, flat), squareness=flat, measured_range=rng,
                     travel=travel)
    fit = export_fit(inp, "fanuc", {"reference_position": {"X": 50.0}})
    assert fit.table("X", "X") == pytest.approx(
        SLOPE["X"] * np.array([-62.5, 62.5, 200.0, 300.0, 400.0, 350.0, 350.0]), abs=1e-12)
    assert list(fit.status["X"]) == ["to zero", "to zero", "edge", "measured", "edge", "held",
                                     "held"]


@pytest.mark.parametrize("measured, at", [
    ((150.0, 250.0), 50.0),  # between the edge node 100 and the held node 0
    ((150.0, 250.0), 0.5),  # 0.5 mm inside the held node 0
    ((150.0, 250.0), 350.0),  # between the edge node 300 and the held node 400
    ((0.0, 50.0), 199.5),  # 0.5 mm short of the held node 200
])
def test_fanuc_reference_within_the_fitted_nodes_keeps_the_constrained_fit(measured,
                                                                           at) -> None:
    """A reference beyond the fit volume but not at or beyond a held node (within the
    outermost fitted node's interval, docs/export-tables.md: "within one pitch of its edge")
    keeps the constrained fit (2): no node goes "to zero", and the table is 0 there all the
    same."""
    flat = {k: 0.0 for k in SQ}
    rng = {"X": measured, "Y": TRAVEL["Y"], "Z": TRAVEL["Z"]}
    inp = make_input(machine_error(None, flat), squareness=flat, measured_range=rng)
    fit = export_fit(inp, "fanuc", {"reference_position": {"X": at}})
    assert "to zero" not in list(fit.status["X"])
    assert "to zero" not in describe(inp, "lsq", "hold", None, {"X": at, "Y": 0.0, "Z": 0.0})[1]
    assert np.interp(at, NODES["X"], fit.table("X", "X")) == pytest.approx(0.0, abs=1e-12)


def test_describe_volume_edges_just_past_a_node() -> None:
    """A volume X 99.5..300.5: 0 and 400 are edge (their intervals reach 0.5 mm into it);
    a volume X 10..50 inside the first interval: 0 and 100 both edge."""
    inp = make_input()
    assert describe(inp, volume={"X": (99.5, 300.5)})[1] == (
        f"axis X nodes: measured 100..300; edge 0, 400 mm ({EDGE})")
    assert describe(inp, volume={"X": (10.0, 50.0)})[1] == (
        f"axis X nodes: edge 0..100; held 200..400 mm ({EDGE}; {HELD})")


def test_the_fit_volume_and_its_refusals() -> None:
    """fit_volume: the given volume clipped into the travel (axes not given: the measured
    range, itself clipped), the travel with ``model`` or without a measured range; each bad
    range refused naming the axis and the numbers."""
    from reports.export.tables import fit_volume

    inp = make_input(measured_range={"X": (-50.0, 250.0), "Y": (20.0, 180.0)})
    assert fit_volume(inp) == {"X": (0.0, 250.0), "Y": (20.0, 180.0), "Z": (-200.0, 0.0)}
    assert fit_volume(inp, extrapolation="model") == TRAVEL
    assert fit_volume(inp, {"X": (-10.0, 500.0), "Z": (-50.0, -50.0)}, "model") == {
        "X": (0.0, 400.0), "Y": (0.0, 200.0), "Z": (-50.0, -50.0)}
    assert fit_volume(inp, {"Y": (200.0, 300.0)}) == {"X": (0.0, 250.0), "Y": (200.0, 200.0),
                                                      "Z": (-200.0, 0.0)}
    assert fit_volume(make_input()) == TRAVEL
    # a volume that touches the travel at one end: that end (a point)
    assert fit_volume(inp, {"Z": (-300.0, -200.0), "X": (400.0, 700.0)})["Z"] == (-200.0,
                                                                               -200.0)
    assert fit_volume(inp, {"X": (400.0, 700.0)})["X"] == (400.0, 400.0)
    for volume, message in (
            ({"X": (5.0, 1.0)}, "volume.X: [5, 1] is not a range"),
            ({"Y": (0.0, float("nan"))}, "volume.Y: [0, nan] is not a range"),
            ({"Z": (-float("inf"), 0.0)}, "volume.Z: [-inf, 0] is not a range"),
            ({"X": (400.5, 600.0)}, "volume.X: 400.5..600 mm lies outside the travel 0..400 mm"),
            ({"Z": (-300.0, -200.5)},
             "volume.Z: -300..-200.5 mm lies outside the travel -200..0 mm")):
        with pytest.raises(ExportError) as err:
            fit_volume(inp, volume)
        assert str(err.value) == message
    with pytest.raises(ExportError) as err:
        fit_volume(inp, None, "linear")
    assert str(err.value) == "extrapolation must be 'hold' or 'model', not 'linear'"


def table_fit(**kw):
    from reports.export.tables import TableFit

    status = {"X": np.array(["held", "edge", "measured", "to zero", "measured"]),
              "Y": np.array(["measured"] * 3), "Z": np.array(["edge", "measured", "held"])}
    args = dict(tables={}, positions=NODES, status=status,
                volume={"X": (150.0, 250.0), "Y": (0.0, 199.5), "Z": (-99.5, 0.0)},
                tool_offset=(0.0, 12.5, -100.0), method="lsq", structure="cross",
                extrapolation="hold", rms_before=0.00908, max_before=0.030244,
                rms_after=0.006774, max_after=0.020475)
    return TableFit(**(args | kw))


HEAD = ("lsq cross tables over X 150..250, Y 0..199.5, Z -99.5..0 mm (tool offset 0, 12.5, "
        "-100 mm): volumetric error RMS 9.08 um, max 30.24 um; left by the tables: RMS 6.77 um, "
        "max 20.48 um")


def test_the_summary_line_by_hand() -> None:
    """TableFit.summary: figures in µm to 2 decimals, the volume and tool offset by ``:g``;
    the re-check figure only when both are known, its ± U = 2u only when both u are; how the
    residual was taken (``notes["left"]``) after it; extent: the node kinds in order measured,
    edge, held, to zero, runs of adjacent nodes joined."""
    assert table_fit().summary() == HEAD
    recheck_part = ("; as a re-check map shows it (best-fit rigid motion removed): RMS 5.74 "
                    "+- 0.11 um, max 17.95 +- 0.67 um (U = 2u)")
    full = table_fit(rms_recheck=0.005743, max_recheck=0.017951, u_rms_recheck=0.0000541,
                     u_max_recheck=0.0003368)
    assert full.summary() == HEAD + recheck_part
    assert full.recheck_text() == recheck_part
    for u in ({"u_rms_recheck": 0.0000541}, {"u_max_recheck": 0.0003368}, {}):
        one = table_fit(rms_recheck=0.005743, max_recheck=0.017951, **u)
        assert one.recheck_text() == ("; as a re-check map shows it (best-fit rigid motion "
                                      "removed): RMS 5.74 um, max 17.95 um")
    for half in ({"rms_recheck": 0.005743}, {"max_recheck": 0.017951}):
        assert table_fit(**half, u_rms_recheck=1e-4, u_max_recheck=1e-4).recheck_text() == ""
    said = table_fit(notes={"left": "as PITCH.TXT leaves it"}, rms_recheck=0.001,
                     max_recheck=0.002).summary()
    assert said == (HEAD + " (as PITCH.TXT leaves it); as a re-check map shows it (best-fit "
                    "rigid motion removed): RMS 1.00 um, max 2.00 um")
    assert table_fit(notes={"left": ""}).summary() == HEAD
    fit = table_fit()
    assert fit.extent("X") == "axis X nodes: measured 200, 400; edge 100; held 0; to zero 300 mm"
    assert fit.extent("Y") == "axis Y nodes: measured 0..200 mm"
    assert fit.extent("Z") == "axis Z nodes: measured -100; edge -200; held 0 mm"
    # U printed from 2u × 1000 to 2 decimals: 4.994 and 6.994 µm, where 0.1 % more rounds up
    near = table_fit(rms_recheck=0.001, max_recheck=0.002, u_rms_recheck=0.002497,
                     u_max_recheck=0.003497)
    assert near.recheck_text().endswith("RMS 1.00 +- 4.99 um, max 2.00 +- 6.99 um (U = 2u)")


def test_node_ranges_by_hand() -> None:
    from reports.export.tables import node_ranges

    q = NODES["X"]
    assert node_ranges(q, np.array([True, True, False, True, False])) == "0..100, 300"
    assert node_ranges(q, np.array([False, True, True, True, True])) == "100..400"
    assert node_ranges(q, np.zeros(5, bool)) == ""


# --- the pieces: interpolation weights, samples, grids, sums, the hold matrix -------------

def test_hat_weights_by_hand() -> None:
    """_hat: the controller's linear interpolation between nodes 0, 100, 200, the end value
    beyond them; one node: weight 1 everywhere."""
    from reports.export.tables import _hat

    got = _hat(np.array([0.0, 100.0, 200.0]),
               np.array([-10.0, 0.0, 50.0, 100.0, 175.0, 200.0, 250.0])).toarray()
    assert got == pytest.approx(np.array([[1, 0, 0], [1, 0, 0], [0.5, 0.5, 0], [0, 1, 0],
                                          [0, 0.25, 0.75], [0, 0, 1], [0, 0, 1]]), abs=1e-15)
    one = _hat(np.array([7.0]), np.array([-1.0, 7.0, 30.0])).toarray()
    assert one.shape == (3, 1) and np.all(one == 1.0)


def test_solve_by_hand() -> None:
    """_solve on nodes 0, 100, 200 sampled at 0, 50, 100 with targets 1, 2, 3: the exact
    values 1, 3 and 0 for the node no sample sees; under v(100) = 0 the least squares of
    (v0 − 1)² + (v0/2 − 2)² + 9: v0 = 1.6."""
    from reports.export.tables import _hat, _solve

    hat = _hat(np.array([0.0, 100.0, 200.0]), np.array([0.0, 50.0, 100.0]))
    y = np.array([1.0, 2.0, 3.0])
    assert _solve(hat, y) == pytest.approx([1.0, 3.0, 0.0], abs=1e-12)
    assert _solve(hat, y, np.array([0.0, 1.0, 0.0])) == pytest.approx([1.6, 0.0, 0.0],
                                                                       abs=1e-12)
    # the constraint a weighted sum: v0/2 + v1/2 = 0 (the value at 50) with targets 1, 2, 3
    # at 0, 50, 100: v1 = −v0, minimising (v0 − 1)² + 4 + (−v0 − 3)²: v0 = −1
    assert _solve(hat, y, np.array([0.5, 0.5, 0.0])) == pytest.approx([-1.0, 1.0, 0.0],
                                                                       abs=1e-12)


def test_samples_thinning_and_the_grid_by_hand() -> None:
    """_samples: the nodes, mid-points and the volume's edges within it (1e-9 mm slack);
    _thin: evenly spread indices, ends kept; evaluation_grid: their product, X slowest."""
    from reports.export.tables import _samples, _thin, evaluation_grid

    q = NODES["X"]
    assert list(_samples(q, 120.0, 330.0)) == [120.0, 150.0, 200.0, 250.0, 300.0, 330.0]
    assert list(_samples(q, 100.0 + 5e-10, 300.0 - 5e-10)) == pytest.approx(
        [100.0, 100.0 + 5e-10, 150.0, 200.0, 250.0, 300.0 - 5e-10, 300.0])
    assert list(_samples(q, 100.0 + 2e-9, 300.0)) == pytest.approx(
        [100.0 + 2e-9, 150.0, 200.0, 250.0, 300.0])
    assert list(_samples(q, 100.0, 300.0 - 2e-9)) == pytest.approx(
        [100.0, 150.0, 200.0, 250.0, 300.0 - 2e-9])
    assert list(_samples(np.array([5.0]), 0.0, 10.0)) == [0.0, 5.0, 10.0]
    s = np.arange(10.0)
    assert list(_thin(s, 10)) == list(s) and list(_thin(s, 11)) == list(s)
    assert list(_thin(s, 4)) == [0.0, 3.0, 6.0, 9.0]
    assert list(_thin(s, 3)) == [0.0, 4.0, 9.0]  # round(4.5) to even
    grid = evaluation_grid(make_input(), {"X": (150.0, 250.0), "Y": (0.0, 100.0),
                                          "Z": (-50.0, -50.0)})
    assert grid.tolist() == [[x, y, -50.0] for x in (150.0, 200.0, 250.0)
                             for y in (0.0, 50.0, 100.0)]
    many = make_input(pitch={"X": 10.0, "Y": 100.0, "Z": 100.0})  # X: 81 samples, thinned
    xs = np.unique(evaluation_grid(many, TRAVEL)[:, 0])
    assert len(xs) == 25 and xs[0] == 0.0 and xs[-1] == 400.0
    assert list(xs) == list(np.arange(0.0, 401.0, 5.0)[np.round(np.linspace(0, 80, 25))
                                                        .astype(int)])


def test_table_sum_and_residual_by_hand() -> None:
    """table_sum: each table interpolated at its input axis, added to its output, the end
    value beyond the nodes; residual: RMS and max of |e − described| on the evaluation grid."""
    from reports.export.tables import residual, table_sum

    tables = {("X", "X"): np.array([0.0, 1.0, 2.0, 3.0, 4.0]), ("Y", "X"): np.array(
        [1.0, 0.0, -1.0]), ("Z", "Y"): np.array([0.5, 0.0, 0.0])}
    p = np.array([[50.0, 150.0, -150.0], [450.0, -10.0, 0.0]])
    assert table_sum(tables, NODES, p) == pytest.approx(
        np.array([[0.5 - 0.5, 0.25, 0.0], [4.0 + 1.0, 0.0, 0.0]]), abs=1e-15)
    assert table_sum(tables, NODES, [50.0, 150.0, -150.0]).shape == (1, 3)

    def volumetric(pp, t):  # e_x = 1e-5 (x − 200) + t_z / 1e4
        pp = np.asarray(pp, float)
        return np.stack([1e-5 * (pp[:, 0] - 200.0) + t[2] * 1e-4, 0 * pp[:, 0],
                         0 * pp[:, 0]], axis=1)

    inp = make_input(volumetric)
    vol = {"X": (100.0, 300.0), "Y": (0.0, 0.0), "Z": (0.0, 0.0)}
    rms, mx = residual(inp, vol, (0.0, 0.0, 0.0), np.zeros_like)
    # x samples 100, 150, 200, 250, 300: |e| 1, .5, 0, .5, 1 mm × 1e-3
    assert rms == pytest.approx(1e-3 * math.sqrt(2.5 / 5), rel=1e-12)
    assert mx == pytest.approx(1e-3, rel=1e-12)
    rms, mx = residual(inp, vol, (0.0, 0.0, 10.0), lambda pp: volumetric(pp, [0, 0, 0]))
    assert (rms, mx) == (pytest.approx(1e-3), pytest.approx(1e-3))  # t_z / 1e4 left


def test_hold_matrix_by_hand() -> None:
    """_hold_matrix: the identity on the fitted nodes; a held node's row the interpolation
    weights, among the fitted nodes, at the volume's edge on its side; all fitted or none:
    the identity."""
    from reports.export.tables import _hold_matrix

    q = NODES["X"]
    status = np.array(["held", "edge", "measured", "edge", "held"])
    a = _hold_matrix(q, status, (150.0, 250.0))
    want = np.eye(5)
    want[0] = [0, 0.5, 0.5, 0, 0]
    want[4] = [0, 0, 0.5, 0.5, 0]
    assert a == pytest.approx(want, abs=1e-15)
    status = np.array(["held", "held", "edge", "measured", "edge"])
    want = np.eye(5)
    want[0] = want[1] = [0, 0, 0.5, 0.5, 0]  # both at the edge 250, between 200 and 300
    assert _hold_matrix(q, status, (250.0, 400.0)) == pytest.approx(want, abs=1e-15)
    for s in (["measured"] * 5, ["held"] * 5):
        assert np.array_equal(_hold_matrix(q, np.array(s), (0.0, 400.0)), np.eye(5))


def test_the_error_before_the_tables_by_hand() -> None:
    """The volumetric error before the tables over the fit volume: e_x = k (x − 200), |e| of
    RMS k L/√12 and max k L/2 over X 0..400 (the map's composite Gauss integrates the square
    of a linear field exactly), whatever Y and Z."""
    k = 1e-5

    def volumetric(p, t):
        p = np.asarray(p, float)
        return np.stack([k * (p[:, 0] - 200.0), 0 * p[:, 0], 0 * p[:, 0]], axis=1)

    fit = export_fit(make_input(volumetric), "linuxcnc")
    assert fit.rms_before == pytest.approx(k * 400.0 / math.sqrt(12.0), rel=1e-9)
    assert fit.max_before == pytest.approx(k * 200.0, rel=1e-9)
    assert fit.rms_after == pytest.approx(0.0, abs=1e-12)  # a positioning error: all taken


def test_pinned_cross_tables_are_the_constrained_least_squares() -> None:
    """SINUMERIK with every input pinned (``reference_point=300``: X 300, Y 200, Z 0) on the
    linear + squareness machine, which pinned tables cannot describe exactly: per output, the
    fit's objective — Σ |e_o − T_o|² over the product grid of the fit's samples (nodes and
    mid-points, every 50 mm), eq. (1) — equals the minimum found here independently, by a
    dense least squares over all 225 grid points with the three pins as equality constraints
    (numpy lstsq of the bordered system), and the pins hold. (Z's a_Z z is zero at Z 0: exact.)"""
    from reports.export.tables import _hat

    inp = make_input()
    fit = export_fit(inp, "sinumerik", {"reference_point": 300.0})
    pins = {"X": 300.0, "Y": 200.0, "Z": 0.0}
    grid = np.stack(np.meshgrid(*(SAMPLES[a] for a in "XYZ"), indexing="ij"),
                    axis=-1).reshape(-1, 3)
    e = machine_error()(grid, None)
    hats = [_hat(NODES[a], grid[:, k]).toarray() for k, a in enumerate("XYZ")]
    for k, o in enumerate("XYZ"):
        design = np.hstack(hats)  # unknowns: the X, Y, Z tables of output o, node by node
        c = np.zeros((3, design.shape[1]))
        start = np.cumsum([0] + [len(NODES[a]) for a in "XYZ"])
        for m, a in enumerate("XYZ"):
            c[m, start[m]:start[m + 1]] = _hat(NODES[a], np.array([pins[a]])).toarray()[0]
        n = design.shape[1]
        kkt = np.block([[design.T @ design, c.T], [c, np.zeros((3, 3))]])
        sol = np.linalg.lstsq(kkt, np.r_[design.T @ e[:, k], np.zeros(3)], rcond=None)[0][:n]
        best = float(np.sum((e[:, k] - design @ sol) ** 2))
        got = np.concatenate([fit.table(a, o) for a in "XYZ"])
        assert float(np.sum((e[:, k] - design @ got) ** 2)) == pytest.approx(best, rel=1e-9,
                                                                            abs=1e-18), o
        assert c @ got == pytest.approx(np.zeros(3), abs=1e-12), o
        assert (best > 1e-9) == (o != "Z"), o  # premise: X, Y not exact (Z: a_Z z, pinned at 0)


def test_before_tables_over_the_volume_at_the_tool_offset_on_the_maps_nodes() -> None:
    """before_tables: max and RMS of |e(p, t)| over the volume, the RMS by the map's
    composite 2-point Gauss on the nodes of its pitch. e_x = c (x − 750)² + k t_z is of
    degree 4 in |e|², so the nodes show (X 100, 200, …, 1400 over REGION, as
    helpers_hand_maps.composite_gauss integrates it); the tool offset t_z = −100 adds
    −100 k; the max is at X's ends, c 650² − 100 k."""
    from helpers_hand_maps import composite_gauss

    from reports.export.tables import before_tables

    c, k = 1e-8, -1e-6

    def volumetric(p, t):
        p = np.asarray(p, float)
        return np.stack([c * (p[:, 0] - 750.0) ** 2 + k * t[2], 0 * p[:, 0], 0 * p[:, 0]],
                        axis=1)

    x, w = composite_gauss(np.arange(100.0, 1401.0, 100.0))
    rms = float(np.sqrt(np.sum(w * (c * (x - 750.0) ** 2 - 100.0 * k) ** 2) / np.sum(w)))
    inp = make_input(volumetric, travel=MAP_TRAVEL, pitch=MAP_PITCH)
    got = before_tables(inp, REGION, (0.0, 0.0, -100.0))
    assert got["rms"] == pytest.approx(rms, rel=1e-9)
    assert got["max"] == pytest.approx(c * 650.0**2 - 100.0 * k, rel=1e-9)
    x2, w2 = composite_gauss(np.r_[100.0, np.arange(150.0, 1351.0, 150.0), 1400.0])
    other = float(np.sqrt(np.sum(w2 * (c * (x2 - 750.0) ** 2 - 100.0 * k) ** 2) / np.sum(w2)))
    assert abs(rms / other - 1) > 1e-6  # premise: another node set would show
