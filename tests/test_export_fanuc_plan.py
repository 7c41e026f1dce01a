"""The FANUC writer's plan and files read by FANUC's rules written out here (fast).

reports/export/fanuc.py: ``plan_fanuc``, ``parameters_text``, ``write_fanuc`` and
``applied_fit`` on small hand-built maps (no simulator run, no demo). The maps hold positioning
errors only, given at the nodes (mm) and linear between them (DESIGN.md: the x error is s·EXX,
s = +1 for a tool-chain axis, −1 for a work-chain one), so the least-squares positioning tables
(linear between the nodes) fit them exactly and the correction at any position is the error
read off the nodes here, negated, relative to the reference position.

The files are read by the rules of FANUC's parameter manuals as docs/export-fanuc.md writes
them down ([F1] table (a), [F2] example 1, [F4], [F5]), not by the project's reader:

- ``PITCH.TXT``: ``%``, one block ``N<10000 + point number>P<value>`` per point, LF, ``%``.
- per axis 3620 = R (the point at the reference position), 3621 / 3622 the smallest / largest
  point, 3623 the magnification m, 3624 the interval I; point n covers
  ``[ref + (n − R − 1)·I, ref + (n − R)·I]`` and holds the increment over it, so the
  compensation at ``ref + k·I`` is ``Σ_{n=R+1}^{R+k} v_n`` (k > 0) or ``−Σ_{n=R+k+1}^{R} v_n``
  (k ≤ 0), times m detection units;
- bidirectional (3605#0 = 1): the negative-direction table from point 3626, same sections;
  3627 the negative-direction compensation at the reference position, units; its increments
  are relative to it.

Each test takes well under a CPU-second (mutation testing: docs/testing.md).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from reports.export.base import CompensationInput, ExportError
from reports.export.fanuc import parameters_text, pitch_text, plan_fanuc, write_fanuc

TRAVEL = {"X": (0.0, 400.0), "Y": (0.0, 300.0), "Z": (-200.0, 0.0)}
PITCH = {"X": 100.0, "Y": 100.0, "Z": 100.0}
#: Positioning errors at the nodes, mm (zero at the reference position X 0, Y 0, Z 0).
NODES = {"X": [0.0, 100.0, 200.0, 300.0, 400.0], "Y": [0.0, 100.0, 200.0, 300.0],
         "Z": [-200.0, -100.0, 0.0]}
VALUES = {"X": [0.0, 0.002, 0.003, 0.001, -0.002], "Y": [0.0, -0.001, 0.0016, 0.004],
          "Z": [0.003, 0.001, 0.0]}
UNIT = 0.001


def line_map(*, travel=None, nodes=None, values=None, pitch=None, work=(), name="hand map",
             tilt=0.0, **fields) -> CompensationInput:
    """A map of positioning errors ``values`` at ``nodes`` (linear between, the end values
    beyond), sampled at ``pitch``; the axes in ``work`` on the work chain; ``tilt`` (rad) adds
    ``tilt · t_z · x / 400`` to the y error (a roll seen through the tool offset t)."""
    travel = {**TRAVEL, **(travel or {})}
    nodes = {**NODES, **(nodes or {})}
    values = {**VALUES, **(values or {})}
    pitch = {**PITCH, **(pitch or {})}
    sign = {a: -1.0 if a in work else 1.0 for a in "XYZ"}
    rows = []
    for a in "XYZ":
        lo, hi = travel[a]
        q = np.linspace(lo, hi, round((hi - lo) / pitch[a]) + 1)
        rows += [(a, qi, f"E{a}{a}", vi, 0.0)
                 for qi, vi in zip(q, np.interp(q, nodes[a], values[a]), strict=True)]
    comps = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])

    def volumetric(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        e = np.stack([sign[a] * np.interp(p[:, i], nodes[a], values[a])
                      for i, a in enumerate("XYZ")], axis=1)
        e[:, 1] += tilt * t[2] * p[:, 0] / 400.0
        return e

    tool = tuple(a for a in "XYZ" if a not in work)
    return CompensationInput(name, travel, pitch, tool, tuple(work), comps, {}, volumetric,
                             **fields)


def read_pitch(text: str) -> dict[int, int]:
    """PITCH.TXT by [F4]/[F5]: ``%``, blocks ``N<10000 + point>P<value>`` (LF), ``%``."""
    lines = text.split("\n")
    assert lines[0] == "%" and lines[-2:] == ["%", ""], text
    data: dict[int, int] = {}
    for line in lines[1:-2]:
        m = re.fullmatch(r"N(1\d{4})P(0|-?[1-9]\d*)", line)
        assert m, line
        assert int(m[1]) - 10000 not in data
        data[int(m[1]) - 10000] = int(m[2])
    assert list(data) == sorted(data)
    return data


def read_parameters(text: str) -> dict[str, dict[str, str]]:
    """The parameter table of PARAMETERS.TXT: {axis: {parameter: value}} (column 8, then 22
    characters per axis)."""
    lines = text.split("\n")
    head = next(i for i, line in enumerate(lines) if line.startswith("param "))
    axes = re.findall(r"axis \d+ \(([XYZ])\)", lines[head])
    out: dict[str, dict[str, str]] = {a: {} for a in axes}
    for line in lines[head + 1:]:
        if not line:
            break
        for i, a in enumerate(axes):
            out[a][line[:8].strip()] = line[8 + 22 * i:8 + 22 * (i + 1)].strip()
    return out


def compensation(data: dict[int, int], p: dict[str, str], k: int, unit: float,
                 negative: bool = False) -> float:
    """The compensation at ref + k·I by the manual's sums, mm (``negative``: the
    negative-direction table from 3626, from 3627 at the reference)."""
    r, lo, hi, m = (int(p[n]) for n in ("3620", "3621", "3622", "3623"))
    assert lo <= r + k + (k <= 0) and r + max(k, 0) <= hi  # within the axis's points
    shift = int(p["3626"]) - lo if negative else 0
    if k > 0:
        units = sum(data[n + shift] for n in range(r + 1, r + k + 1))
    else:
        units = -sum(data[n + shift] for n in range(r + k + 1, r + 1))
    return (units + (int(p["3627"]) if negative else 0)) * m * unit


def error(axis: str, at, values=None, nodes=None) -> np.ndarray:
    """The hand map's positioning error at ``at``, mm (the end values beyond the nodes)."""
    return np.interp(at, {**NODES, **(nodes or {})}[axis], {**VALUES, **(values or {})}[axis])


def test_the_hand_map_by_the_manual(tmp_path: Path) -> None:
    """Defaults: reference position 0 on every axis (X, Y at the negative end of the travel, Z
    at the positive end), points X 0 … 4, Y 5 … 8, Z 9 … 10 (3621 = R − s⁻/I + 1, 3622 =
    R + s⁺/I), m = 1, I = the map's pitch; every point's sum is −error to half a unit."""
    files = write_fanuc(line_map(), tmp_path / "out")
    assert files == [tmp_path / "out" / "PITCH.TXT", tmp_path / "out" / "PARAMETERS.TXT"]
    pitch = files[0].read_bytes().decode("ascii")
    # X corrections (−EXX) at −100 (held), 0, 100 … 400 mm: 0, 0, −2, −3, −1, +2 um;
    # Y: 0, 0, +1, −1.6 (-> −2), −4; Z at −200, −100, 0: −3, −1, 0 (no exact half units:
    # the fit's last bit would decide them)
    assert pitch == ("%\nN10000P0\nN10001P-2\nN10002P-1\nN10003P2\nN10004P3\n"
                     "N10005P0\nN10006P1\nN10007P-3\nN10008P-2\nN10009P2\nN10010P1\n%\n")
    params = read_parameters(files[1].read_bytes().decode("utf-8"))
    assert params == {
        "X": {"3605#0": "0", "3620": "0", "3621": "0", "3622": "4", "3623": "1",
              "3624": "100 mm (100000 u)", "3626": "-", "3627": "-"},
        "Y": {"3605#0": "0", "3620": "5", "3621": "5", "3622": "8", "3623": "1",
              "3624": "100 mm (100000 u)", "3626": "-", "3627": "-"},
        "Z": {"3605#0": "0", "3620": "10", "3621": "9", "3622": "10", "3623": "1",
              "3624": "100 mm (100000 u)", "3626": "-", "3627": "-"}}
    plan = plan_fanuc(line_map(), reverse={"Z": VALUES["Z"]})
    for a in "XYZ":  # whole units (AxisPitch: int)
        assert plan["axes"][a].values.dtype == np.int64
    assert plan["axes"]["Z"].reverse_values.dtype == np.int64
    assert type(plan["axes"]["Z"].reverse_at_reference) is int
    data = read_pitch(pitch)
    for a, ks in (("X", range(0, 5)), ("Y", range(0, 4)), ("Z", range(-2, 1))):
        for k in ks:
            truth = -(error(a, 100.0 * k) - error(a, 0.0))
            assert compensation(data, params[a], k, UNIT) == pytest.approx(
                truth, abs=UNIT / 2 + 1e-12), (a, k)
    # only Y at 200 mm needed rounding
    assert compensation(data, params["Y"], 2, UNIT) == pytest.approx(-0.002, abs=1e-15)


def test_the_parameter_manuals_example_1() -> None:
    """[F2] example 1: R = 40, I = 50 mm, stroke −400 … +800 mm about the reference position:
    3621 = 33, 3622 = 56; the defaulted Y and Z follow after point 56."""
    inp = line_map(travel={"X": (-400.0, 800.0)}, pitch={"X": 50.0},
                   nodes={"X": [-400.0, 0.0, 800.0]}, values={"X": [0.004, 0.0, -0.004]})
    plan = plan_fanuc(inp, reference_point={"X": 40})
    x, y, z = (plan["axes"][a] for a in "XYZ")
    assert (x.reference_point, x.smallest, x.largest) == (40, 33, 56)
    assert (y.reference_point, y.smallest, y.largest) == (57, 57, 60)
    assert (z.reference_point, z.smallest, z.largest) == (62, 61, 62)
    params = read_parameters(parameters_text(inp, plan))
    data = read_pitch(pitch_text(plan))
    assert sorted(data) == list(range(33, 63))
    for k in range(-8, 17):  # −400 … 800 mm: EXX linear from 4 um at −400 to −4 um at 800
        truth = -error("X", 50.0 * k, {"X": [0.004, 0.0, -0.004]}, {"X": [-400.0, 0.0, 800.0]})
        assert compensation(data, params["X"], k, UNIT) == pytest.approx(truth,
                                                                        abs=UNIT / 2 + 1e-12)


def test_reference_positions_on_and_off_the_interval() -> None:
    """A reference position on an interior point (X 200: points 1 below R, 2 above), off the
    interval (Y 130 on 0 … 300: sections from −70 to 330 mm, −70 and 330 beyond the travel
    hold the edge value), a travel not a multiple of the interval (Z −200 … 0 at I 75). The
    least-squares tables are constrained to 0 at the reference position (docs/export-tables.md),
    so the errors here are 0 there too: X 0 at 200 mm, Y 0 at 130 mm (−0.3 um at 100, +0.7 at
    200)."""
    values = {"X": [0.002, 0.001, 0.0, -0.001, 0.003], "Y": [0.001, -0.0003, 0.0007, 0.004]}
    inp = line_map(values=values)
    plan = plan_fanuc(inp, reference_position={"X": 200.0, "Y": 130.0}, interval={"Z": 75.0})
    x, y, z = (plan["axes"][a] for a in "XYZ")
    assert (x.reference_point, x.smallest, x.largest) == (1, 0, 3)
    assert x.boundaries.tolist() == [-0.0, 100.0, 200.0, 300.0, 400.0]
    assert (y.reference_point, y.smallest, y.largest) == (5, 4, 7)
    assert y.boundaries.tolist() == [-70.0, 30.0, 130.0, 230.0, 330.0]
    assert y.held.tolist() == [True, False, False, False, True]
    # Z: reference 0 at the positive end; −200 is 2.67 intervals below: 3 sections
    assert (z.reference_point, z.smallest, z.largest) == (10, 8, 10)
    assert z.boundaries.tolist() == [-225.0, -150.0, -75.0, 0.0]
    assert z.held.tolist() == [True, False, False, False]
    data = read_pitch(pitch_text(plan))
    params = read_parameters(parameters_text(inp, plan))
    for a, ref, step, ks in (("X", 200.0, 100.0, range(-2, 3)), ("Y", 130.0, 100.0, range(-2, 3)),
                             ("Z", 0.0, 75.0, range(-3, 1))):
        lo, hi = TRAVEL[a]
        for k in ks:
            at = min(max(ref + step * k, lo), hi)  # beyond the travel: the edge value
            truth = -(error(a, at, values) - error(a, ref, values))
            assert compensation(data, params[a], k, UNIT) == pytest.approx(
                truth, abs=UNIT / 2 + 1e-12), (a, k)
    assert params["Z"]["3624"] == "75 mm (75000 u)"
    text = parameters_text(inp, plan)
    assert ("axis Y: reference position 130 mm = point 5; points 4 … 7: sections of 100 mm "
            "from -70 to 330 mm; correction -4.00 … +0.00 um; rounding leaves at most 0.39 um "
            "at the points\n") in text  # −1 (held), −0.61, 0, −1.69, −4 (held) um: 0.39 at 30
    assert ("axis Z: reference position 0 mm = point 10; points 8 … 10: sections of 75 mm from "
            "-225 to 0 mm; correction -3.00 … +0.00 um; rounding leaves at most 0.25 um at the "
            "points\n") in text  # −3 (held), −2, −0.75 (-> −1), 0 um
    assert "  positions beyond the travel 0 … 300 mm hold the edge value: -70, 330 mm\n" in text
    assert "  positions beyond the travel -200 … 0 mm hold the edge value: -225 mm\n" in text
    assert "beyond the travel 0 … 400" not in text


def test_the_default_reference_position_is_0_clipped_into_the_travel() -> None:
    """X 100 … 500: the reference position is 100 (point R the section below, 0); Y −300 …
    −100: −100 (the top end)."""
    inp = line_map(travel={"X": (100.0, 500.0), "Y": (-300.0, -100.0)},
                   nodes={"X": [100.0, 500.0], "Y": [-300.0, -100.0]},
                   values={"X": [0.0, 0.004], "Y": [0.002, 0.0]})
    plan = plan_fanuc(inp)
    x, y = plan["axes"]["X"], plan["axes"]["Y"]
    assert (x.reference_position, x.reference_point, x.smallest, x.largest) == (100.0, 0, 0, 4)
    assert x.values.tolist() == [0, -1, -1, -1, -1]
    assert (y.reference_position, y.reference_point, y.smallest, y.largest) == (-100.0, 6, 5, 6)
    assert y.values.tolist() == [1, 1]  # −(v5 + v6) = −2 um at −300 = −EYY


def test_work_chain_axes_take_the_opposite_sign() -> None:
    """A work-chain axis moves the workpiece: its effective error is −EYY, the correction
    +EYY (DESIGN.md); the tool-chain axes keep theirs."""
    plan = plan_fanuc(line_map(work=("Y",)))
    assert plan["axes"]["Y"].values.tolist() == [0, -1, 3, 2]  # +EYY: 0, −1, +1.6 -> 2, 4
    assert plan["axes"]["X"].values.tolist() == [0, -2, -1, 2, 3]
    assert plan["axes"]["Y"].correction == pytest.approx([0.0, 0.0, -0.001, 0.0016, 0.004])


def test_given_parameters_are_written_as_given() -> None:
    """Reference points, magnification, axis numbers, the interval and the detection unit as
    given; an axis left to the default takes the points after every table so far."""
    inp = line_map()
    plan = plan_fanuc(inp, reference_point={"X": 500, "Y": 20}, magnification={"X": 3, "Y": 5},
                      axis_numbers={"X": 4, "Z": 7}, interval={"X": 50.0},
                      detection_unit=0.0001)
    x, y, z = (plan["axes"][a] for a in "XYZ")
    assert (x.reference_point, x.smallest, x.largest, x.magnification) == (500, 500, 508, 3)
    assert (y.reference_point, y.smallest, y.largest, y.magnification) == (20, 20, 23, 5)
    assert (z.reference_point, z.smallest, z.largest, z.magnification) == (510, 509, 510, 3)
    assert (x.number, y.number, z.number) == (4, 2, 7)
    assert plan["detection_unit"] == 0.0001
    # X at 50 mm, 0.1 um units: −EXX at −50 (held), 0, 50 … 400 mm is 0, 0, −10, −20, −25,
    # −30, −20, −10, 5, 20 units; at m = 3: 0, 0, −3, −7, −8, −10, −7, −3, 2, 7
    assert x.values.tolist() == [0, -3, -4, -1, -2, 3, 4, 5, 5]
    # Y at m = 5 (0.5 um): 0, +1, −1.6, −4 um are 0, 2, −3 (−3.2), −8
    assert y.values.tolist() == [0, 2, -5, -5]
    # Z: −3, −1, 0 um: increments 20 and 10 units; m = 3: −10, −3.33 -> −3, 0
    assert z.values.tolist() == [7, 3]
    text = parameters_text(inp, plan)
    params = read_parameters(text)
    assert list(params) == ["X", "Y", "Z"]
    assert "param   axis 4 (X)            axis 2 (Y)            axis 7 (Z)            \n" in text
    assert [params[a]["3623"] for a in "XYZ"] == ["3", "5", "3"]
    assert [params[a]["3624"] for a in "XYZ"] == ["50 mm (500000 u)", "100 mm (1000000 u)",
                                                 "100 mm (1000000 u)"]
    assert "Series: FANUC Series 0i; detection unit 0.0001 mm;" in text
    data = read_pitch(pitch_text(plan))
    for a, step, ks, half in (("X", 50.0, range(0, 9), 0.00015), ("Y", 100.0, range(0, 4),
                                                                   0.00025)):
        for k in ks:  # by the sums, to half a unit of 0.3 and 0.5 um
            assert compensation(data, params[a], k, 0.0001) == pytest.approx(
                -error(a, step * k), abs=half + 1e-12)
    plan = plan_fanuc(inp, series="30i", max_point=1535)
    assert plan["series"].name == "FANUC Series 30i"


def test_the_limits_can_be_overridden() -> None:
    """max_increment: 0.0149 mm over one section is 15 units, allowed at m = 1 with 15;
    max_point: Z's points 9 … 10 are refused below 10 and allowed at 10."""
    inp = line_map(values={"X": [0.0, 0.0149, 0.0149, 0.0149, 0.0149]})
    assert plan_fanuc(inp)["axes"]["X"].magnification == 2
    plan = plan_fanuc(inp, max_increment=15)
    assert plan["axes"]["X"].magnification == 1
    assert plan["series"].max_increment == 15 and plan["series"].max_point == 1023
    assert plan_fanuc(inp, max_point=10)["series"].max_point == 10
    with pytest.raises(ExportError) as err:
        plan_fanuc(inp, max_point=9)
    assert str(err.value).startswith("axis Z: compensation points 9 … 10 are beyond FANUC "
                                     "Series 0i's 0 … 9 (assumed;")


def bidirectional() -> tuple[CompensationInput, dict]:
    """X and Z with negative-direction errors: X's 1 um more than forward at 100 … 400 mm,
    Z's −2 um less at −200, −100, 0 mm."""
    inp = line_map()
    rev = {"X": np.array(VALUES["X"]) + np.array([0.0, 0.001, 0.001, 0.001, 0.001]),
           "Z": np.array(VALUES["Z"]) - 0.002}
    return inp, rev


def test_bidirectional_tables_by_the_manual() -> None:
    """3605#0 = 1 on X and Z; 3626 after every positive-direction table (X 11 … 15, Z 16 …
    17); 3627 the negative-direction compensation at the reference, relative to the positive
    direction's 0 there (X −0 … Z +2 units); every point of the negative-direction tables
    summed from 3627 is −(negative-direction error) to half a unit."""
    inp, rev = bidirectional()
    plan = plan_fanuc(inp, reverse=rev)
    text = parameters_text(inp, plan)
    params = read_parameters(text)
    assert [params[a]["3605#0"] for a in "XYZ"] == ["1", "0", "1"]
    assert [params[a]["3626"] for a in "XYZ"] == ["11", "-", "16"]
    assert [params[a]["3627"] for a in "XYZ"] == ["0", "-", "2"]
    data = read_pitch(pitch_text(plan))
    assert sorted(data) == list(range(0, 18))
    for a, ks in (("X", range(0, 5)), ("Z", range(-2, 1))):
        for k in ks:
            at = 100.0 * k
            assert compensation(data, params[a], k, UNIT) == pytest.approx(
                -error(a, at), abs=UNIT / 2 + 1e-12)
            back = -np.interp(at, NODES[a], rev[a])
            assert compensation(data, params[a], k, UNIT, negative=True) == pytest.approx(
                back, abs=UNIT / 2 + 1e-12), (a, k)
    assert plan["axes"]["X"].reverse_values.tolist() == [0, -3, -1, 2, 3]
    assert plan["axes"]["Z"].reverse_values.tolist() == [2, 1]
    # given first points; the second defaulted table after the first
    plan = plan_fanuc(inp, reverse=rev, reverse_first={"X": 40})
    assert (plan["axes"]["X"].reverse_first, plan["axes"]["Z"].reverse_first) == (40, 45)
    plan = plan_fanuc(inp, reverse=rev, reverse_first={"Z": 40})
    assert (plan["axes"]["X"].reverse_first, plan["axes"]["Z"].reverse_first) == (11, 40)


def test_bidirectional_table_of_a_work_chain_axis() -> None:
    """On the work chain both directions take the opposite sign: the negative-direction
    correction is +(negative-direction error)."""
    inp = line_map(work=("X",))
    rev = {"X": np.array(VALUES["X"]) + 0.001}
    plan = plan_fanuc(inp, reverse=rev)
    x = plan["axes"]["X"]
    params = read_parameters(parameters_text(inp, plan))
    data = read_pitch(pitch_text(plan))
    assert params["X"]["3627"] == "1"
    for k in range(0, 5):
        assert compensation(data, params["X"], k, UNIT, negative=True) == pytest.approx(
            np.interp(100.0 * k, NODES["X"], rev["X"]), abs=UNIT / 2 + 1e-12)
    assert x.values.tolist() == [0, 2, 1, -2, -3]


def test_the_residual_stated_is_what_the_written_units_leave() -> None:
    """Only Y's −1.6 um at 200 mm needed rounding (−2): what PITCH.TXT leaves as the control
    applies it is 0.4 um there, linear to 0 at 100 and 300 mm, 0 on X and Z; on the grid of
    nodes and mid-points (Y 0, 50 … 300) the RMS is √(0.24 / 7) um, the max 0.4 um."""
    inp = line_map()
    plan = plan_fanuc(inp)
    fit = plan["applied"]
    assert fit.max_after == pytest.approx(0.0004, abs=1e-12)
    assert fit.rms_after == pytest.approx(np.sqrt(0.24 / 7) * 1e-3, abs=1e-12)
    assert plan["fit"].max_after == pytest.approx(0.0, abs=1e-12)  # the fit itself: exact
    assert fit.rms_recheck > 1e-5 and fit.max_recheck > 1e-5  # the rounding, rigid-free
    assert fit.rms_recheck < fit.rms_after and fit.max_recheck <= fit.max_after + 1e-12
    assert fit.notes["left"] == ("PITCH.TXT as the control applies it: its whole units at the "
                                 "compensation points every X 100, Y 100, Z 100 mm, linear "
                                 "between them")
    assert fit.rms_before == plan["fit"].rms_before and fit.tables is plan["fit"].tables
    text = parameters_text(inp, plan)
    assert ("left by the tables: RMS 0.19 um, max 0.40 um (PITCH.TXT as the control applies "
            "it: its whole units at the compensation points every X 100, Y 100, Z 100 mm, "
            "linear between them); as a re-check map shows it") in text
    assert plan["between"] == (
        "between the compensation points the residual assumes the control interpolates "
        "linearly; one that applies each section's value stepwise leaves up to one point's "
        "value more on the axis: at most X 3.00 um, Y 3.00 um, Z 2.00 um (docs/export-fanuc.md)")
    # m = 4 on Y: 0, 1, −1.6, −4 um are 0, 0, 0, −4 um (units 0, 0.25 -> 0, −0.4 -> 0, −1)
    plan = plan_fanuc(inp, magnification={"Y": 4})
    assert plan["axes"]["Y"].values.tolist() == [0, 0, 0, -1]
    assert plan["applied"].max_after == pytest.approx(0.0016, abs=1e-12)  # at 200 mm
    assert "at most X 3.00 um, Y 4.00 um, Z 2.00 um" in plan["between"]


def test_the_parameters_text(tmp_path: Path) -> None:
    """The engineer's text: the machine name, the notes, the series and its limits, the tool
    offset, the parameter table, the per-axis summary, the residual, the warnings."""
    inp = line_map(name="Fräse 1", tool_offset=(1.0, -2.5, 30.0),
                   notes={"override": "exported with --allow-undetermined",
                          "thermal": "thermal basis: 20 C", "compensation": "increments"},
                   measured_range={"X": (100.0, 400.0), "Y": (0.0, 300.0), "Z": (-200.0, 0.0)})
    files = write_fanuc(inp, tmp_path, rapid_mm_min={"Y": 30000.0})
    text = files[1].read_bytes().decode("utf-8")
    plan = plan_fanuc(inp, rapid_mm_min={"Y": 30000.0})
    assert text == parameters_text(inp, plan)
    lines = text.split("\n")
    assert lines[:18] == [
        "volmap: FANUC pitch error compensation for Fräse 1",
        "exported with --allow-undetermined",
        "increments",
        "thermal basis: 20 C",
        "Series: FANUC Series 0i; detection unit 0.001 mm; limits assumed: points 0 … 1023, at "
        "most 7 units per point, 3623 at most 100, 3624 at least the rapid traverse / 7500 "
        "(docs/export-fanuc.md).",
        "Tool offset of the map: 1, -2.5, 30 mm.",
        "PITCH.TXT holds the CORRECTION (-error) increments: N<10000 + point>P<value>, the",
        "value in units of detection unit x magnification. The sign is to be confirmed on",
        "the control (docs/export-fanuc.md): move to a point, compare with the laser.",
        "Enter these parameters (power off and on, then reference return), then load",
        "PITCH.TXT as pitch error compensation data.",
        "",
        "param   axis 1 (X)            axis 2 (Y)            axis 3 (Z)            ",
        "3605#0  0                     0                     0                     "
        "bidirectional pitch error compensation (1: on)",
        "3620    0                     5                     10                    "
        "point number of the reference position",
        "3621    0                     5                     9                     "
        "smallest point number (positive direction)",
        "3622    4                     8                     10                    "
        "largest point number (positive direction)",
        "3623    1                     1                     1                     "
        "magnification"]
    assert lines[18:22] == [
        "3624    100 mm (100000 u)     100 mm (100000 u)     100 mm (100000 u)     "
        "compensation interval, mm (u: in detection units, for series that take them)",
        "3626    -                     -                     -                     "
        "first point of the negative-direction table (bidirectional)",
        "3627    -                     -                     -                     "
        "compensation at the reference position, negative direction (units)",
        ""]
    assert lines[25:28] == [
        "axis Y: reference position 0 mm = point 5; points 5 … 8: sections of 100 mm from -100 "
        "to 300 mm; correction -4.00 … +1.00 um; rounding leaves at most 0.40 um at the points",
        "  interval 100 mm: allows a rapid traverse up to 750000 mm/min; checked against 30000 "
        "mm/min",
        "  positions beyond the travel 0 … 300 mm hold the edge value: -100 mm"]
    assert lines[28] == (
        "axis Z: reference position 0 mm = point 10; points 9 … 10: sections of 100 mm from "
        "-200 to 0 mm; correction -3.00 … +0.00 um; rounding leaves at most 0.00 um at the "
        "points")
    assert lines[29] == (
        "  interval 100 mm: the rapid traverse of axis Z must not exceed 750000 mm/min "
        "(interval x 7500); not checked (rapid_mm_min not given)")
    tail = [plan["applied"].summary(), plan["between"], *plan["describe"],
            *(str(w) for w in plan["warnings"]),
            "Not in these tables: straightness, angular errors and squareness (pitch error "
            "compensation acts on each axis's own position only).", ""]
    assert lines[30:] == tail
    assert plan["describe"][0] == ("tables: least squares: the values that leave the least "
                                   "volumetric error over X 100..400, Y 0..300, Z -200..0 mm")
    assert [w.text.split(" mm (")[0] for w in plan["warnings"]] == [
        "warning: FANUC's compensation is zero at its reference position X = 0"]
    assert "tool offset 1, -2.5, 30 mm" in plan["applied"].summary()
    # PITCH.TXT: ASCII, no user text
    assert b"Fr" not in files[0].read_bytes()


def test_rounding_left_at_the_points_is_relative_to_the_reference() -> None:
    """With the reference position at X 200 the rounding left at the points is taken relative
    to the reference's point: corrections +3.4, +1.6, 0, 0, 0 um at 0 … 400 mm are 3, 2, 0,
    0, 0 units, increments −1, −2, 0, 0 from point 0: 0.4 and 0.4 um left at 0 and 100 mm (the
    sum from the first boundary, not from the reference, would be 3 um off; taken relative to
    the first boundary 0.8 um)."""
    inp = line_map(values={"X": [-0.0034, -0.0016, 0.0, 0.0, 0.0]})
    plan = plan_fanuc(inp, reference_position={"X": 200.0})
    assert plan["axes"]["X"].values.tolist() == [-1, -2, 0, 0]
    assert ("axis X: reference position 200 mm = point 1; points 0 … 3: sections of 100 mm "
            "from 0 to 400 mm; correction +0.00 … +3.40 um; rounding leaves at most 0.40 um at "
            "the points\n") in parameters_text(inp, plan)


def test_a_large_error_at_a_large_magnification() -> None:
    """Corrections 0, +64, −36, −36, −36 um at X 0 … 400 mm: at m = 14 (14 um) 64 / 14 = 4.57
    and −36 / 14 = −2.57 round to 5 and −3, an increment of −8; at m = 15: 4 and −2 (−2.4),
    increments 4, −6, leaving 4 and 6 um at 100 and 200 mm."""
    inp = line_map(values={"X": [0.0, -0.064, 0.036, 0.036, 0.036]})
    plan = plan_fanuc(inp)
    x = plan["axes"]["X"]
    assert (x.magnification, x.values.tolist()) == (15, [0, 4, -6, 0, 0])
    text = parameters_text(inp, plan)
    assert ("axis X: reference position 0 mm = point 0; points 0 … 4: sections of 100 mm from "
            "-100 to 400 mm; correction -36.00 … +64.00 um; rounding leaves at most 6.00 um at "
            "the points\n") in text
    assert "at most X 90.00 um, Y 3.00 um, Z 2.00 um" in plan["between"]  # 6 x 15 um
    params = read_parameters(text)
    data = read_pitch(pitch_text(plan))
    assert [compensation(data, params["X"], k, UNIT) for k in range(5)] == pytest.approx(
        [0.0, 0.06, -0.03, -0.03, -0.03], abs=1e-15)


def test_a_parameter_that_does_not_fit_its_column_is_refused(tmp_path: Path) -> None:
    """3624 at 0.1 um: '100.05 mm (1000500 u)' (21 characters) fits the 22 of a column,
    '1000.5 mm (10005000 u)' (22) does not: refused, nothing written."""
    inp = line_map(travel={"X": (0.0, 2001.0)}, nodes={"X": [0.0, 2001.0]},
                   values={"X": [0.0, 0.0]}, pitch={"X": 2001.0})
    params = read_parameters(parameters_text(inp, plan_fanuc(inp, interval={"X": 100.05},
                                                            detection_unit=0.0001)))
    assert params["X"]["3624"] == "100.05 mm (1000500 u)"
    with pytest.raises(ExportError) as err:
        write_fanuc(inp, tmp_path / "out", interval={"X": 1000.5}, detection_unit=0.0001)
    assert str(err.value) == ("parameter 3624: a value ['1000.5 mm (10005000 u)', "
                              "'100 mm (1000000 u)', '100 mm (1000000 u)'] does not fit its "
                              "column")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("options, message", [
    ({"series": "31i"}, "series must be one of 0i, 30i, not '31i'"),
    ({"detection_unit": 0}, "detection_unit: must be a positive finite number, not 0"),
    ({"max_increment": 0}, "max_increment: must be a positive finite number, not 0"),
    ({"max_increment": 7.5}, "max_increment: must be an integer, not 7.5"),
    ({"max_point": -1}, "max_point: must be a positive finite number, not -1"),
    ({"max_point": 10.5}, "max_point: must be an integer, not 10.5"),
    ({"interval": {"Q": 1.0}}, "interval: unknown axis 'Q' (X, Y, Z)"),
    ({"reference_position": {"x": 1.0}}, "reference_position: unknown axis 'x' (X, Y, Z)"),
    ({"reference_point": {"A": 1}}, "reference_point: unknown axis 'A' (X, Y, Z)"),
    ({"magnification": {"B": 1}}, "magnification: unknown axis 'B' (X, Y, Z)"),
    ({"rapid_mm_min": {"C": 1.0}}, "rapid_mm_min: unknown axis 'C' (X, Y, Z)"),
    ({"axis_numbers": {"U": 4}}, "axis_numbers: unknown axis 'U' (X, Y, Z)"),
    ({"interval": {"Y": 0.0}}, "interval.Y: must be a positive finite number, not 0.0"),
    ({"interval": {"X": 100.0005}},
     "interval.X: 100.001 mm is not a whole number of detection units (0.001 mm)"),
    ({"reference_position": {"Y": 300.001}},
     "reference_position.Y: 300.001 mm is outside the travel 0 … 300 mm"),
    ({"reference_position": {"Z": -200.001}},
     "reference_position.Z: -200.001 mm is outside the travel -200 … 0 mm"),
    ({"reference_position": {"X": "0"}}, "reference_position.X: must be a number, not '0'"),
    ({"reference_point": {"Y": 2.5}}, "reference_point.Y: must be an integer, not 2.5"),
    ({"reference_point": {"Y": 1}},
     "compensation points of X (positive direction) and Y (positive direction) overlap "
     "(point 1)"),
    ({"reference_point": {"X": 1020}},
     "axis X: compensation points 1020 … 1024 are beyond FANUC Series 0i's 0 … 1023 (assumed; "
     "max_point overrides it); use a coarser interval or other reference_point"),
    ({"magnification": {"Z": 0}}, "magnification.Z: must be a positive finite number, not 0"),
    ({"magnification": {"Z": 101}}, "magnification.Z: 101 is beyond parameter 3623's 100"),
    ({"axis_numbers": {"X": 0}}, "axis_numbers.X: must be a positive finite number, not 0"),
    ({"axis_numbers": {"Z": 1.5}}, "axis_numbers.Z: must be an integer, not 1.5"),
    ({"axis_numbers": {"Z": 1}}, "axis_numbers: {'X': 1, 'Y': 2, 'Z': 1} are not distinct"),
    ({"rapid_mm_min": {"Z": -1.0}}, "rapid_mm_min.Z: must be a positive finite number, not -1.0"),
    ({"rapid_mm_min": 750001.0},
     "axis X: compensation interval 100 mm is below the minimum 100.0001 mm for a rapid "
     "traverse of 750001 mm/min (maximum feedrate / 7500, FANUC parameter manual, parameter "
     "3624; unverified, docs/export-fanuc.md); use an interval of at least 100.001 mm"),
    ({"reverse": {"W": [0.0]}}, "reverse: unknown axis 'W' (X, Y, Z)"),
    ({"reverse": {"X": [0.0] * 5}, "reverse_first": {"V": 3}},
     "reverse: unknown axis 'V' (X, Y, Z)"),
    ({"reverse": {"X": [0.0] * 4}},
     "reverse.X: needs 5 finite values (one per position of 0 … 400 mm at the pitch)"),
    ({"reverse": {"X": [0.0, 0.0, np.nan, 0.0, 0.0]}},
     "reverse.X: needs 5 finite values (one per position of 0 … 400 mm at the pitch)"),
    ({"reverse": {"X": [0.0, None, 0.0, 0.0, 0.0]}},
     "reverse.X: needs 5 finite values (one per position of 0 … 400 mm at the pitch)"),
    ({"reverse": {"X": [0.0] * 5}, "reverse_first": {"X": 2.5}},
     "reverse_first.X: must be an integer, not 2.5"),
    ({"reverse": {"X": [0.0] * 5}, "reverse_first": {"X": 1020}},
     "axis X negative-direction table: compensation points 1020 … 1024 are beyond FANUC "
     "Series 0i's 0 … 1023 (assumed; max_point overrides it); use a coarser interval or other "
     "reference_point"),
    ({"reverse": {"X": [0.0] * 5}, "reverse_first": {"X": 7}},
     "compensation points of Y (positive direction) and X (negative direction) overlap with "
     "the negative-direction tables (point 7)"),
])
def test_refusals_name_what_and_write_nothing(tmp_path: Path, options, message) -> None:
    with pytest.raises(ExportError) as err:
        write_fanuc(line_map(), tmp_path / "out", **options)
    assert str(err.value) == message
    assert not (tmp_path / "out").exists()


def test_a_component_sampled_short_of_the_travel_is_refused() -> None:
    """EYY sampled over 0 … 200 mm of the 0 … 300 mm travel (or from 0.01 mm): refused."""
    inp = line_map()
    for keep, message in (
            (lambda q: q <= 200.0, "EYY is sampled over 0 … 200 mm, short of the Y travel 0 … "
                                   "300 mm"),
            (lambda q: q >= 100.0, "EYY is sampled over 100 … 300 mm, short of the Y travel 0 "
                                   "… 300 mm")):
        c = inp.components
        short = c[(c["component"] != "EYY") | keep(c["position"])]
        bad = CompensationInput(inp.machine_name, inp.travel, inp.pitch, inp.tool_chain,
                                inp.work_chain, short, {}, inp.volumetric)
        with pytest.raises(ExportError) as err:
            plan_fanuc(bad, tables="lines")
        assert str(err.value) == message


def test_write_fanuc_makes_the_folder_and_returns_both_files(tmp_path: Path) -> None:
    """The folder (and its parents) is made; PITCH.TXT ASCII with LF only, PARAMETERS.TXT
    UTF-8; the files returned in that order hold what the plan says."""
    inp = line_map(name="Fräse µ")
    out = tmp_path / "a" / "b"
    files = write_fanuc(inp, out, interval={"Z": 50.0})
    assert files == [out / "PITCH.TXT", out / "PARAMETERS.TXT"]
    plan = plan_fanuc(inp, interval={"Z": 50.0})
    raw = files[0].read_bytes()
    assert raw == pitch_text(plan).encode("ascii") and b"\r" not in raw
    assert files[1].read_bytes() == parameters_text(inp, plan).encode("utf-8")
    assert "Fräse µ".encode() in files[1].read_bytes()
    assert sorted(p.name for p in out.iterdir()) == ["PARAMETERS.TXT", "PITCH.TXT"]


def test_the_machine_name_is_checked_by_the_plan_and_by_the_text() -> None:
    """A format character (U+200B, which the input itself lets pass) is refused by the plan and
    by parameters_text given a plan of another input; an empty name is "machine"."""
    with pytest.raises(ExportError) as err:
        plan_fanuc(line_map(name="Mill\u200b7"))
    assert str(err.value) == ("machine name: character '\\u200b' at position 4 is a control or "
                              "separator character; remove it")
    plan = plan_fanuc(line_map())
    with pytest.raises(ExportError) as err:
        parameters_text(line_map(name="M\u200b"), plan)
    assert str(err.value) == ("machine name: character '\\u200b' at position 1 is a control or "
                              "separator character; remove it")
    # no override or state note: the series follows the title
    assert parameters_text(line_map(name=""), plan).startswith(
        "volmap: FANUC pitch error compensation for machine\nSeries: FANUC Series 0i; ")


def test_the_stated_residual_is_the_files_read_by_the_manual_over_the_fit_volume() -> None:
    """What the files leave, read here: each axis's compensation by the sums at its points
    ref + k·I, linear between them, the end value beyond; of the map's error at the tool offset
    (0, 0, 30) mm (a roll 1e-4 rad seen through it), on the nodes, mid-points and edges of the
    fit volume X 100 … 300, Y 0 … 200, Z −200 … 0 mm (reports/export/tables.evaluation_grid):
    its RMS and max; and a re-check map's figure of the same files over that volume."""
    from reports.export.tables import recheck

    inp = line_map(tilt=1e-4, tool_offset=(0.0, 0.0, 30.0))
    volume = {"X": (100.0, 300.0), "Y": (0.0, 200.0), "Z": (-200.0, 0.0)}
    plan = plan_fanuc(inp, volume=volume, interval={"Y": 50.0})
    params = read_parameters(parameters_text(inp, plan))
    data = read_pitch(pitch_text(plan))

    def read_back(p: np.ndarray) -> np.ndarray:
        """The error the files remove at commanded positions (n, 3): −compensation."""
        out = []
        for i, a in enumerate("XYZ"):
            r, lo, hi = (int(params[a][n]) for n in ("3620", "3621", "3622"))
            step = float(params[a]["3624"].split(" mm")[0])
            ks = range(lo - 1 - r, hi - r + 1)
            at = [0.0 + step * k for k in ks]  # the reference positions are 0
            out.append(-np.interp(p[:, i], at, [compensation(data, params[a], k, UNIT)
                                                for k in ks]))
        return np.stack(out, axis=1)

    axes = [np.array([100.0, 150.0, 200.0, 250.0, 300.0]), np.arange(0.0, 201.0, 50.0),
            np.arange(-200.0, 1.0, 50.0)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    left = np.linalg.norm(inp.volumetric(grid, np.array([0.0, 0.0, 30.0])) - read_back(grid),
                          axis=1)
    fit = plan["applied"]
    assert left.max() > 1e-3  # the roll: 3 um · x / 400, which the tables cannot take
    assert fit.max_after == pytest.approx(left.max(), abs=1e-12)
    assert fit.rms_after == pytest.approx(np.sqrt(np.mean(left**2)), abs=1e-12)
    again = recheck(inp, volume, (0.0, 0.0, 30.0), read_back)
    assert fit.rms_recheck == pytest.approx(again["rms_recheck"], abs=1e-12)
    assert fit.max_recheck == pytest.approx(again["max_recheck"], abs=1e-12)
    assert fit.notes["left"].endswith("every X 100, Y 50, Z 100 mm, linear between them")


def test_the_stepwise_bound_counts_the_negative_direction_table() -> None:
    """A control that applies each section's value stepwise leaves up to one point's value more
    in either direction of travel: the bound is the largest |value| of both tables. X's
    negative-direction error 5 um more than forward from 100 mm on: its table's 100 mm section
    holds −7 (−2 − 5) units against the positive direction's largest 3."""
    inp = line_map()
    rev = {"X": np.array(VALUES["X"]) + np.array([0.0, 0.005, 0.005, 0.005, 0.005])}
    plan = plan_fanuc(inp, reverse=rev)
    assert plan["axes"]["X"].reverse_values.tolist() == [0, -7, -1, 2, 3]
    assert plan["axes"]["X"].values.tolist() == [0, -2, -1, 2, 3]
    assert "at most X 7.00 um, Y 3.00 um, Z 2.00 um (docs/export-fanuc.md)" in plan["between"]
    # 15.2 um more: corrections −17.2, −18.2, −16.2, −13.2 um from 100 mm, −17.2 / 2 -> −9
    # units at m = 2: the negative-direction table sets m = 3 for both
    rev = {"X": np.array(VALUES["X"]) + np.array([0.0, 0.0152, 0.0152, 0.0152, 0.0152])}
    x = plan_fanuc(inp, reverse=rev)["axes"]["X"]
    assert x.magnification == 3
    # forward: 0, 0, −2/3, −1, −1/3, +2/3 units -> 0, 0, −1, −1, 0, 1
    assert x.values.tolist() == [0, -1, 0, 1, 1]
    # negative direction: 0, 0, −5.73, −6.07, −5.4, −4.4 -> 0, 0, −6, −6, −5, −4
    assert x.reverse_values.tolist() == [0, -6, 0, 1, 1]
    assert x.reverse_at_reference == 0


def test_the_fit_is_constrained_to_zero_at_the_reference_position() -> None:
    """FANUC's compensation is 0 at the reference position (X 200 here, where EXX is 3 um): the
    least-squares tables under that constraint (docs/export-tables.md) leave at most what the
    map's own tables with 0 put at 200 mm leave — a hat of 3 um over 100 … 300 mm, RMS
    √(1.5) um over X 0, 50 … 400 — plus half a unit of rounding; the map's tables shifted by
    −3 um to pass through 0 there would leave 3 um everywhere."""
    inp = line_map()
    plan = plan_fanuc(inp, reference_position={"X": 200.0})
    assert plan["axes"]["X"].correction[2] == 0.0  # boundaries 0, 100, 200 …
    assert plan["applied"].rms_after < np.sqrt(1.5) * 1e-3 + 0.0005
    assert plan["fit"].rms_after < np.sqrt(1.5) * 1e-3


def test_the_table_method_and_extrapolation_reach_the_fit() -> None:
    """tables="lines": EXX, EYY, EZZ themselves; extrapolation="model": the fit volume is the
    travel (X 0 … 400), not the measured range (100 … 400)."""
    inp = line_map(measured_range={"X": (100.0, 400.0), "Y": (0.0, 300.0), "Z": (-200.0, 0.0)})
    plan = plan_fanuc(inp, tables="lines")
    assert plan["fit"].method == "lines" and plan["applied"].method == "lines"
    assert plan["applied"].summary().startswith("lines positioning tables over X 100..400, ")
    assert plan["describe"][0].startswith("tables: component values along the reference lines")
    plan = plan_fanuc(inp, extrapolation="model")
    assert plan["fit"].extrapolation == "model"
    assert plan["fit"].volume["X"] == (0.0, 400.0) == plan["applied"].volume["X"]
    assert plan_fanuc(inp)["fit"].volume["X"] == (100.0, 400.0)
    assert plan_fanuc(inp, volume={"X": (200.0, 300.0)})["fit"].volume["X"] == (200.0, 300.0)


def test_a_section_boundary_just_beyond_the_travel_holds_the_edge_value() -> None:
    """Reference position 99.5 mm on Y 0 … 300 (I 100): boundaries −0.5 … 399.5 mm, −0.5 and
    399.5 beyond the travel; at 100.5: 0.5 … 300.5, only 300.5 beyond."""
    inp = line_map()
    y = plan_fanuc(inp, reference_position={"Y": 99.5})["axes"]["Y"]
    assert y.boundaries.tolist() == [-0.5, 99.5, 199.5, 299.5, 399.5]
    assert y.held.tolist() == [True, False, False, False, True]
    plan = plan_fanuc(inp, reference_position={"Y": 100.5})
    y = plan["axes"]["Y"]
    assert y.boundaries.tolist() == [-99.5, 0.5, 100.5, 200.5, 300.5]
    assert y.held.tolist() == [True, False, False, False, True]
    assert ("  positions beyond the travel 0 … 300 mm hold the edge value: -99.5, 300.5 mm\n"
            in parameters_text(inp, plan))


def test_a_component_half_a_millimetre_short_is_refused() -> None:
    """EYY's first sample at 0.5 mm (or its last at 299.5) of the 0 … 300 mm travel: refused
    (1e-6 mm is the slack)."""
    inp = line_map()
    for where, shifted, message in (
            (0.0, 0.5, "EYY is sampled over 0.5 … 300 mm, short of the Y travel 0 … 300 mm"),
            (300.0, 299.5, "EYY is sampled over 0 … 299.5 mm, short of the Y travel 0 … 300 "
                           "mm")):
        c = inp.components.copy()
        c.loc[(c["component"] == "EYY") & (c["position"] == where), "position"] = shifted
        bad = CompensationInput(inp.machine_name, inp.travel, inp.pitch, inp.tool_chain,
                                inp.work_chain, c, {}, inp.volumetric)
        with pytest.raises(ExportError) as err:
            plan_fanuc(bad, tables="lines")
        assert str(err.value) == message


def test_negative_direction_tables_of_axes_whose_points_do_not_start_at_0() -> None:
    """Y (points 5 … 8) and Z (9 … 10) bidirectional: Y's negative-direction table 11 … 14,
    Z's after it, 15 … 16; with max_point 16 both fit, with 15 Z's does not."""
    inp = line_map()
    rev = {"Y": np.array(VALUES["Y"]) + 0.001, "Z": np.array(VALUES["Z"]) - 0.001}
    plan = plan_fanuc(inp, reverse=rev, max_point=16)
    assert (plan["axes"]["Y"].reverse_first, plan["axes"]["Z"].reverse_first) == (11, 15)
    assert sorted(read_pitch(pitch_text(plan))) == list(range(0, 17))
    with pytest.raises(ExportError) as err:
        plan_fanuc(inp, reverse=rev, max_point=15)
    assert str(err.value).startswith("axis Z negative-direction table: compensation points 15 "
                                     "… 16 are beyond FANUC Series 0i's 0 … 15 (assumed;")
    plan = plan_fanuc(inp, reverse={"Y": rev["Y"]}, max_point=14)
    assert plan["axes"]["Y"].reverse_first == 11


def test_an_axis_without_error_has_no_stepwise_bound() -> None:
    """Z without error: its table holds only 0, the stepwise bound 0.00 um."""
    inp = line_map(values={"Z": [0.0, 0.0, 0.0]})
    plan = plan_fanuc(inp)
    assert plan["axes"]["Z"].values.tolist() == [0, 0]
    assert plan["between"].endswith("at most X 3.00 um, Y 3.00 um, Z 0.00 um "
                                    "(docs/export-fanuc.md)")


def test_the_warnings_and_the_description_of_the_fit() -> None:
    """The map's own reference (X 0) outside its measured range X 100 … 400: the warning names
    --format fanuc; FANUC's zero (X 0) there too: its warning; the description names the fit
    volume given and the nodes that go to 0 at the reference position."""
    inp = line_map(measured_range={"X": (100.0, 400.0), "Y": (0.0, 300.0), "Z": (-200.0, 0.0)},
                   reference={"X": 0.0, "Y": 0.0, "Z": 0.0})
    plan = plan_fanuc(inp)
    texts = [w.text for w in plan["warnings"]]
    assert len(texts) == 2
    assert texts[0].startswith("warning: the map is zero at its reference position X = 0 mm "
                               "(measured 100..400 mm), outside the measured range: the map "
                               "extrapolates there, so the --format fanuc tables are relative "
                               "to an extrapolated zero on X;")
    assert texts[1].startswith("warning: FANUC's compensation is zero at its reference "
                               "position X = 0 mm (measured 100..400 mm)")
    assert plan["describe"][1].startswith("axis X nodes: measured 100..400; to zero 0 mm (to "
                                          "zero: ")
    plan = plan_fanuc(line_map(), volume={"X": (100.0, 300.0)})
    assert plan["describe"][0] == ("tables: least squares: the values that leave the least "
                                   "volumetric error over X 100..300, Y 0..300, Z -200..0 mm")
