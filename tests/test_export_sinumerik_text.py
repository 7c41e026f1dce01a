"""The SINUMERIK writer's files line by line, from a hand-built map (fast).

reports/export/sinumerik.py against the K3 rules as docs/export-sinumerik.md gives them, written
out here by hand:

- both files: ``%_N_<name>_INI``, ``CHANDATA(1)``, ``;`` comment lines, one assignment per
  line, ``M17``; ASCII, LF;
- ``AX_EEC.INI`` (MSEC, MD38000): per axis ``$AA_ENC_COMP[e,N,AXi]`` N = 0 … k, then
  ``_STEP``, ``_MIN``, ``_MAX`` (= MIN + k·STEP) and ``_IS_MODULO=0``; the value is the ERROR
  of the axis (actual − nominal, mm: K3, a positive value moves the axis in the negative
  direction), a work-chain axis's with a minus sign (DESIGN.md);
- ``NC_CEC.INI`` (CEC, MD18342): per straightness component ``$AN_CEC[t,N]``, then
  ``_INPUT_AXIS=(AXi)``, ``_OUTPUT_AXIS``, ``_STEP``, ``_MIN``, ``_MAX``, ``_DIRECTION=0``,
  ``_MULT_BY_TABLE=0``, ``_IS_MODULO=0``, in the order EYX, EZX, EXY, EZY, EXZ, EYZ; the
  squareness Δx = −EC0Y·y + EB0Z·z, Δy = −EA0Z·z merged into EXY, EXZ, EYZ (or three tables
  of its own after them, or left out); ``cec_holds="correction"`` negates the CEC values only;
- values as REAL literals with at most ``decimals`` decimals, no trailing zeros, no ``-0``;
- the refusals word for word, nothing written.

The map: travel X 0..200 (pitch 100), Y 0..100 (50), Z -100..0 (50); tool chain Z, work chain
Y, X (s_X = s_Y = −1); components linear between the nodes, EZY sampled on a grid of its own;
``tables="lines"`` (the components themselves, so every value is worked by hand here), and the
modelled error the tables' sum plus a constant (3, 4, 0) µm, so that they leave 5.00 µm
everywhere. Each test well under a CPU-second (mutation testing: docs/testing.md).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from reports.export import sinumerik
from reports.export.base import CompensationInput, ExportError
from reports.export.sinumerik import AxisTable, write_sinumerik
from reports.export.tables import before_tables, fit_volume

TRAVEL = {"X": (0.0, 200.0), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)}
NODES = {"X": [0.0, 100.0, 200.0], "Y": [0.0, 50.0, 100.0], "Z": [-100.0, -50.0, 0.0]}
COMPONENTS = {
    "EXX": [0.0, 0.001, 0.004], "EYY": [0.0, -0.002, 0.0005], "EZZ": [0.003, 0.0015, 0.0],
    "EYX": [0.0, 0.0002, -0.0001], "EZX": [0.0, 0.00001, 0.000012345],
    "EXY": [0.0, 0.0003, 0.0006], "EXZ": [-0.0002, -0.0001, 0.0], "EYZ": [0.0005, 0.0, 0.0],
}
#: EZY on samples of its own (Y 0, 25, 100): 0.0002 at the node Y 50.
EZY = [(0.0, 0.0), (25.0, 0.0001), (100.0, 0.0004)]
SQUARENESS = {"EC0Y": 2e-6, "EB0Z": -1e-6, "EA0Z": 3e-6}

#: (input, output) -> the table's values worked by hand: s_input · component, + squareness.
MSEC = {"X": [0.0, -0.001, -0.004],  # −EXX (X in the work chain)
        "Y": [0.0, 0.002, -0.0005],  # −EYY
        "Z": [0.003, 0.0015, 0.0]}  # +EZZ (tool chain)
CEC = {("X", "Y"): [0.0, -0.0002, 0.0001],  # −EYX
       ("X", "Z"): [0.0, -0.00001, -0.000012345],  # −EZX
       ("Y", "X"): [0.0, -0.0004, -0.0008],  # −EXY − EC0Y·y
       ("Y", "Z"): [0.0, -0.0002, -0.0004],  # −EZY
       ("Z", "X"): [-0.0001, -0.00005, 0.0],  # +EXZ + EB0Z·z
       ("Z", "Y"): [0.0008, 0.00015, 0.0]}  # +EYZ − EA0Z·z
OFFSET = np.array([0.003, 0.004, 0.0])


def hand_sum(p: np.ndarray, cec=None) -> np.ndarray:
    """The tables' sum as the control interpolates them (linear, ends held), mm."""
    p = np.atleast_2d(p)
    out = np.zeros_like(p, dtype=float)
    for k, a in enumerate("XYZ"):
        out[:, k] += np.interp(p[:, k], NODES[a], MSEC[a])
    for (i, o), v in (CEC if cec is None else cec).items():
        out[:, "XYZ".index(o)] += np.interp(p[:, "XYZ".index(i)], NODES[i], v)
    return out


def make_input(components=None, ezy=None, volumetric=None, **kw) -> CompensationInput:
    rows = [(n[2], q, n, v, 0.0) for n, vals in (components or COMPONENTS).items()
            for q, v in zip(NODES[n[2]], vals, strict=True)]
    rows += [("Y", q, "EZY", v, 0.0) for q, v in (EZY if ezy is None else ezy)]
    frame = pd.DataFrame(rows[::-1], columns=["axis", "position", "component", "value", "u"])
    return CompensationInput(
        kw.pop("machine_name", "Mill\u00b5  7\tB"), dict(TRAVEL),
        {"X": 100.0, "Y": 50.0, "Z": 50.0}, kw.pop("tool_chain", ("Z",)),
        kw.pop("work_chain", ("Y", "X")), frame, kw.pop("squareness", dict(SQUARENESS)),
        volumetric or (lambda p, t: hand_sum(p) + OFFSET), kw.pop("tool_offset",
                                                                 (1.0, -2.5, -50.0)),
        kw.pop("notes", {"override": "made with --allow-undetermined",
                         "thermal": "THERMAL BASIS: as measured"}), **kw)


def coverage_line(inp: CompensationInput, after: str = "RMS 5.00 um, max 5.00 um") -> str:
    b = before_tables(inp, fit_volume(inp), inp.tool_offset)
    return (f"; modelled volumetric error (tool offset 1, -2.5, -50 mm) RMS {b['rms'] * 1e3:.2f}"
            f" um, max {b['max'] * 1e3:.2f} um; left by all tables: {after}")


def header(inp: CompensationInput, squareness="added to the straightness table with the same "
           "input/output axes") -> list[str]:
    return [
        "; volmap error map of machine Mill? 7 B",
        "; made with --allow-undetermined",
        "; THERMAL BASIS: as measured",
        "; units mm; positions are machine axis positions",
        "; work-chain axes: component errors enter with a minus sign (they move the workpiece)",
        f"; squareness EC0Y, EB0Z, EA0Z: {squareness}",
        "; not in these tables: angular errors EA*, EB*, EC* and their lever-arm effects",
        coverage_line(inp),
        "; as a re-check map shows it (best-fit rigid motion removed): RMS 0.00 um, max "
        "0.00 um",
        "; tables not pinned to the reference points (reference_point not given)",
        "; tables: component values along the reference lines; fit volume X 0..200, Y 0..100, "
        "Z -100..0 mm",
        "; axis X nodes: measured 0..200 mm",
        "; axis Y nodes: measured 0..100 mm",
        "; axis Z nodes: measured -100..0 mm"]


EEC_BODY = [
    "; axis X: EXX",
    "$AA_ENC_COMP[0,0,X1]=0", "$AA_ENC_COMP[0,1,X1]=-0.001", "$AA_ENC_COMP[0,2,X1]=-0.004",
    "$AA_ENC_COMP_STEP[0,X1]=100", "$AA_ENC_COMP_MIN[0,X1]=0", "$AA_ENC_COMP_MAX[0,X1]=200",
    "$AA_ENC_COMP_IS_MODULO[0,X1]=0",
    "; axis Y: EYY",
    "$AA_ENC_COMP[0,0,Y1]=0", "$AA_ENC_COMP[0,1,Y1]=0.002", "$AA_ENC_COMP[0,2,Y1]=-0.0005",
    "$AA_ENC_COMP_STEP[0,Y1]=50", "$AA_ENC_COMP_MIN[0,Y1]=0", "$AA_ENC_COMP_MAX[0,Y1]=100",
    "$AA_ENC_COMP_IS_MODULO[0,Y1]=0",
    "; axis Z: EZZ",
    "$AA_ENC_COMP[0,0,Z1]=0.003", "$AA_ENC_COMP[0,1,Z1]=0.0015", "$AA_ENC_COMP[0,2,Z1]=0",
    "$AA_ENC_COMP_STEP[0,Z1]=50", "$AA_ENC_COMP_MIN[0,Z1]=-100", "$AA_ENC_COMP_MAX[0,Z1]=0",
    "$AA_ENC_COMP_IS_MODULO[0,Z1]=0"]
EEC_NOTE = [
    "; $AA_ENC_COMP holds the error (actual - nominal, mm): a positive value moves the axis in "
    "the negative direction (SINUMERIK K3, MSEC)",
    "; configure MD38000 $MA_MM_ENC_COMP_MAX_POINTS[0] of X1 >= 3, Y1 >= 3, Z1 >= 3",
    "; load with MD32700 $MA_ENC_COMP_ENABLE[0] = 0, then set it to 1 and reference the axis"]


def cec_block(t: int, title: str, i: str, o: str, values: list[str], step: str, lo: str,
              hi: str, names=None) -> list[str]:
    names = names or {"X": "X1", "Y": "Y1", "Z": "Z1"}
    return [f"; table {t}: {title}, error of {o} as a function of {i}",
            *(f"$AN_CEC[{t},{n}]={v}" for n, v in enumerate(values)),
            f"$AN_CEC_INPUT_AXIS[{t}]=({names[i]})", f"$AN_CEC_OUTPUT_AXIS[{t}]=({names[o]})",
            f"$AN_CEC_STEP[{t}]={step}", f"$AN_CEC_MIN[{t}]={lo}", f"$AN_CEC_MAX[{t}]={hi}",
            f"$AN_CEC_DIRECTION[{t}]=0", f"$AN_CEC_MULT_BY_TABLE[{t}]=0",
            f"$AN_CEC_IS_MODULO[{t}]=0"]


CEC_BODY = [
    *cec_block(0, "EYX", "X", "Y", ["0", "-0.0002", "0.0001"], "100", "0", "200"),
    *cec_block(1, "EZX", "X", "Z", ["0", "-0.00001", "-0.000012"], "100", "0", "200"),
    *cec_block(2, "EXY+EC0Y", "Y", "X", ["0", "-0.0004", "-0.0008"], "50", "0", "100"),
    *cec_block(3, "EZY", "Y", "Z", ["0", "-0.0002", "-0.0004"], "50", "0", "100"),
    *cec_block(4, "EXZ+EB0Z", "Z", "X", ["-0.0001", "-0.00005", "0"], "50", "-100", "0"),
    *cec_block(5, "EYZ+EA0Z", "Z", "Y", ["0.0008", "0.00015", "0"], "50", "-100", "0")]
CEC_NOTE = [
    "; $AN_CEC holds the error (actual - nominal, mm), as MSEC; to be confirmed on the "
    "control (docs/export-sinumerik.md)",
    "; configure MD18342 $MN_MM_CEC_MAX_POINTS[t] >= [0] 3, [1] 3, [2] 3, [3] 3, [4] 3, [5] 3",
    "; load with MD32710 $MA_CEC_ENABLE = 0, then enable MD32710 and SD41300 "
    "$SN_CEC_TABLE_ENABLE[t]"]


def framed(name: str, lines: list[str]) -> bytes:
    return ("\n".join([f"%_N_{name}_INI", "CHANDATA(1)", *lines, "M17"]) + "\n").encode("ascii")


def test_the_two_files_line_by_line(tmp_path) -> None:
    """The defaults but ``tables="lines"``: both files byte for byte, in the order returned;
    nothing else in the folder (made if missing)."""
    inp = make_input()
    out = tmp_path / "new" / "dir"
    files = write_sinumerik(inp, out, tables="lines")
    assert files == [out / "AX_EEC.INI", out / "NC_CEC.INI"]
    assert sorted(p.name for p in out.iterdir()) == ["AX_EEC.INI", "NC_CEC.INI"]
    head = header(inp)
    assert files[0].read_bytes() == framed("AX_EEC", head + EEC_NOTE + EEC_BODY)
    assert files[1].read_bytes() == framed("NC_CEC", head + CEC_NOTE + CEC_BODY)


def test_names_encoder_first_table_decimals_correction_and_per_axis(tmp_path) -> None:
    """Machine axis names (a lower-case key), the encoder index, the first CEC table, 4
    decimals, CEC values negated with ``cec_holds="correction"`` (MSEC unchanged), one
    AX_EEC file per axis, in the axes' order."""
    inp = make_input()
    names = {"x": "AX1", "Y": "_Y2", "Z": "Z_3"}
    files = write_sinumerik(inp, tmp_path, tables="lines", axis_names=names, encoder=1,
                            first_cec_table=7, decimals=4, cec_holds="correction",
                            per_axis=True)
    assert [p.name for p in files] == ["AX_EEC_AX1.INI", "AX_EEC__Y2.INI", "AX_EEC_Z_3.INI",
                                       "NC_CEC.INI"]
    want = {"X": "AX1", "Y": "_Y2", "Z": "Z_3"}
    note = ["; $AA_ENC_COMP holds the error (actual - nominal, mm): a positive value moves the "
            "axis in the negative direction (SINUMERIK K3, MSEC)",
            "; configure MD38000 $MA_MM_ENC_COMP_MAX_POINTS[1] of AX1 >= 3, _Y2 >= 3, Z_3 >= 3",
            "; load with MD32700 $MA_ENC_COMP_ENABLE[1] = 0, then set it to 1 and reference the "
            "axis"]
    z = files[2].read_text(encoding="ascii").split("\n")
    assert z[:2] == ["%_N_AX_EEC_INI", "CHANDATA(1)"] and z[-2:] == ["M17", ""]
    assert z[2:-2] == header(inp) + note + [
        "; axis Z: EZZ", "$AA_ENC_COMP[1,0,Z_3]=0.003", "$AA_ENC_COMP[1,1,Z_3]=0.0015",
        "$AA_ENC_COMP[1,2,Z_3]=0", "$AA_ENC_COMP_STEP[1,Z_3]=50",
        "$AA_ENC_COMP_MIN[1,Z_3]=-100", "$AA_ENC_COMP_MAX[1,Z_3]=0",
        "$AA_ENC_COMP_IS_MODULO[1,Z_3]=0"]
    x = files[0].read_text(encoding="ascii").split("\n")
    assert x[-10:-1] == ["; axis X: EXX", "$AA_ENC_COMP[1,0,AX1]=0",
                         "$AA_ENC_COMP[1,1,AX1]=-0.001", "$AA_ENC_COMP[1,2,AX1]=-0.004",
                         "$AA_ENC_COMP_STEP[1,AX1]=100", "$AA_ENC_COMP_MIN[1,AX1]=0",
                         "$AA_ENC_COMP_MAX[1,AX1]=200", "$AA_ENC_COMP_IS_MODULO[1,AX1]=0",
                         "M17"]
    assert "; axis X: EXX" not in files[1].read_text(encoding="ascii")
    cec = files[3].read_text(encoding="ascii").split("\n")
    assert cec[2 + len(header(inp)):-2] == [
        "; $AN_CEC holds the correction (nominal - actual, mm); to be confirmed on the "
        "control (docs/export-sinumerik.md)",
        "; configure MD18342 $MN_MM_CEC_MAX_POINTS[t] >= [7] 3, [8] 3, [9] 3, [10] 3, [11] 3, "
        "[12] 3",
        "; load with MD32710 $MA_CEC_ENABLE = 0, then enable MD32710 and SD41300 "
        "$SN_CEC_TABLE_ENABLE[t]",
        *cec_block(7, "EYX", "X", "Y", ["0", "0.0002", "-0.0001"], "100", "0", "200", want),
        *cec_block(8, "EZX", "X", "Z", ["0", "0", "0"], "100", "0", "200", want),
        *cec_block(9, "EXY+EC0Y", "Y", "X", ["0", "0.0004", "0.0008"], "50", "0", "100", want),
        *cec_block(10, "EZY", "Y", "Z", ["0", "0.0002", "0.0004"], "50", "0", "100", want),
        *cec_block(11, "EXZ+EB0Z", "Z", "X", ["0.0001", "0.0001", "0"], "50", "-100", "0",
                   want),
        *cec_block(12, "EYZ+EA0Z", "Z", "Y", ["-0.0008", "-0.0002", "0"], "50", "-100", "0",
                   want)]


def test_squareness_separate_and_none(tmp_path) -> None:
    """``separate``: the straightness tables without it, then EC0Y (Y → X: −EC0Y·y), EB0Z
    (Z → X: +EB0Z·z), EA0Z (Z → Y: −EA0Z·z) as tables 6, 7, 8; ``none``: six tables, none of
    it; the header says which."""
    inp = make_input(volumetric=lambda p, t: np.zeros_like(p))
    write_sinumerik(inp, tmp_path / "s", tables="lines", squareness="separate")
    text = (tmp_path / "s" / "NC_CEC.INI").read_text(encoding="ascii").split("\n")
    assert "; squareness EC0Y, EB0Z, EA0Z: in CEC tables of their own" in text
    body = text[text.index("; table 0: EYX, error of Y as a function of X"):-2]
    assert body == [
        *CEC_BODY[:24],
        *cec_block(2, "EXY", "Y", "X", ["0", "-0.0003", "-0.0006"], "50", "0", "100"),
        *CEC_BODY[36:48],
        *cec_block(4, "EXZ", "Z", "X", ["-0.0002", "-0.0001", "0"], "50", "-100", "0"),
        *cec_block(5, "EYZ", "Z", "Y", ["0.0005", "0", "0"], "50", "-100", "0"),
        *cec_block(6, "EC0Y", "Y", "X", ["0", "-0.0001", "-0.0002"], "50", "0", "100"),
        *cec_block(7, "EB0Z", "Z", "X", ["0.0001", "0.00005", "0"], "50", "-100", "0"),
        *cec_block(8, "EA0Z", "Z", "Y", ["0.0003", "0.00015", "0"], "50", "-100", "0")]
    assert ("; configure MD18342 $MN_MM_CEC_MAX_POINTS[t] >= [0] 3, [1] 3, [2] 3, [3] 3, "
            "[4] 3, [5] 3, [6] 3, [7] 3, [8] 3") in text
    write_sinumerik(inp, tmp_path / "n", tables="lines", squareness="none")
    text = (tmp_path / "n" / "NC_CEC.INI").read_text(encoding="ascii").split("\n")
    assert "; squareness EC0Y, EB0Z, EA0Z: not included" in text
    body = text[text.index("; table 0: EYX, error of Y as a function of X"):-2]
    assert body == [
        *CEC_BODY[:24],
        *cec_block(2, "EXY", "Y", "X", ["0", "-0.0003", "-0.0006"], "50", "0", "100"),
        *CEC_BODY[36:48],
        *cec_block(4, "EXZ", "Z", "X", ["-0.0002", "-0.0001", "0"], "50", "-100", "0"),
        *cec_block(5, "EYZ", "Z", "Y", ["0.0005", "0", "0"], "50", "-100", "0")]


def test_a_bridge_machine_has_no_minus_signs(tmp_path) -> None:
    """All axes in the tool chain: every table is the component itself (+ squareness)."""
    inp = make_input(tool_chain=("Y", "X", "Z"), work_chain=(), squareness={},
                     volumetric=lambda p, t: np.zeros_like(p))
    write_sinumerik(inp, tmp_path, tables="lines")
    eec = (tmp_path / "AX_EEC.INI").read_text(encoding="ascii").split("\n")
    assert [v for v in eec if v.startswith("$AA_ENC_COMP[0,")] == [
        "$AA_ENC_COMP[0,0,X1]=0", "$AA_ENC_COMP[0,1,X1]=0.001", "$AA_ENC_COMP[0,2,X1]=0.004",
        "$AA_ENC_COMP[0,0,Y1]=0", "$AA_ENC_COMP[0,1,Y1]=-0.002", "$AA_ENC_COMP[0,2,Y1]=0.0005",
        "$AA_ENC_COMP[0,0,Z1]=0.003", "$AA_ENC_COMP[0,1,Z1]=0.0015", "$AA_ENC_COMP[0,2,Z1]=0"]
    cec = (tmp_path / "NC_CEC.INI").read_text(encoding="ascii").split("\n")
    assert [v.split("=")[1] for v in cec if v.startswith("$AN_CEC[")] == [
        "0", "0.0002", "-0.0001", "0", "0.00001", "0.000012", "0", "0.0003", "0.0006",
        "0", "0.0002", "0.0004", "-0.0002", "-0.0001", "0", "0.0005", "0", "0"]


def test_the_coverage_line_and_the_sum_of_the_tables() -> None:
    """:func:`table_sum` is the control's sum of linear interpolations (ends held beyond the
    tables); :func:`coverage` what they leave of the modelled error, on the stated grid
    (here 5 µm everywhere) or on an n × n × n grid (the corners for n = 2)."""
    inp = make_input()
    tables = sinumerik.effective_tables(inp, tables="lines")
    p = np.array([[37.0, 81.0, -12.0], [-50.0, 150.0, -130.0], [200.0, 0.0, 0.0]])
    np.testing.assert_allclose(sinumerik.table_sum(tables, p), hand_sum(p), rtol=0, atol=1e-15)
    np.testing.assert_allclose(sinumerik.table_sum(tables, p[1]), hand_sum(p[1:2]), atol=1e-15)
    cov = sinumerik.coverage(inp, tables)
    b = before_tables(inp, fit_volume(inp), inp.tool_offset)
    assert cov == pytest.approx({"rms_before": b["rms"], "max_before": b["max"],
                                 "rms_after": 0.005, "max_after": 0.005}, rel=1e-12)
    tilt = make_input(volumetric=lambda p, t: hand_sum(p) + OFFSET
                      + np.outer(np.asarray(p)[:, 0] / 200.0, [0.001, 0.0, 0.0]))
    cov = sinumerik.coverage(tilt, tables, 2)
    # the corners: x = 0: |(3, 4, 0)| = 5 µm; x = 200: |(4, 4, 0)| = 5.657 µm
    assert cov["rms_after"] == pytest.approx(math.sqrt((25e-6 + 32e-6) / 2), rel=1e-12)
    assert cov["max_after"] == pytest.approx(math.sqrt(32e-6), rel=1e-12)
    assert cov["rms_before"] == before_tables(tilt, fit_volume(tilt), tilt.tool_offset)["rms"]
    cov = sinumerik.coverage(tilt, tables, 3)  # x 0, 100, 200 over 9 points each
    assert cov["rms_after"] == pytest.approx(math.sqrt((25e-6 + 3.5**2 * 1e-6 + 4**2 * 1e-6
                                                        + 32e-6) / 3), rel=1e-12)


def test_line_tables_signs_sources_and_order() -> None:
    """The tables before the fit: EXX, EYY, EZZ, then EYX, EZX, EXY, EZY, EXZ, EYZ, each with
    its axes, nodes, sources and the hand-worked values."""
    tables, extra = sinumerik._line_tables(make_input(), "merge")
    assert extra == []
    assert [(t.input_axis, t.output_axis, t.sources) for t in tables] == [
        ("X", "X", ("EXX",)), ("Y", "Y", ("EYY",)), ("Z", "Z", ("EZZ",)),
        ("X", "Y", ("EYX",)), ("X", "Z", ("EZX",)), ("Y", "X", ("EXY", "EC0Y")),
        ("Y", "Z", ("EZY",)), ("Z", "X", ("EXZ", "EB0Z")), ("Z", "Y", ("EYZ", "EA0Z"))]
    want = [MSEC["X"], MSEC["Y"], MSEC["Z"], *CEC.values()]
    for t, v in zip(tables, want, strict=True):
        np.testing.assert_array_equal(t.positions, NODES[t.input_axis])
        np.testing.assert_allclose(t.values, v, rtol=0, atol=1e-16)
    assert [t.kind for t in tables] == ["positioning"] * 3 + ["cross"] * 6
    tables, extra = sinumerik._line_tables(make_input(squareness={"EB0Z": 1e-6}), "separate")
    assert [(t.input_axis, t.output_axis, t.sources) for t in extra] == [
        ("Y", "X", ("EC0Y",)), ("Z", "X", ("EB0Z",)), ("Z", "Y", ("EA0Z",))]
    np.testing.assert_allclose(extra[0].values, [0.0, 0.0, 0.0], atol=0)
    np.testing.assert_allclose(extra[1].values, [-1e-4, -5e-5, 0.0], rtol=1e-12)
    assert tables[5].sources == ("EXY",)
    np.testing.assert_allclose(tables[5].values, [0.0, -0.0003, -0.0006], rtol=1e-12)
    tables, extra = sinumerik._line_tables(make_input(), "none")
    assert extra == [] and tables[7].sources == ("EXZ",)
    np.testing.assert_allclose(tables[7].values, [-0.0002, -0.0001, 0.0], rtol=1e-12)
    with pytest.raises(ExportError) as err:
        sinumerik._line_tables(make_input(squareness={"EA0Z": math.nan}), "merge")
    assert str(err.value) == "squareness EA0Z is not a finite number"
    sinumerik._line_tables(make_input(squareness={"EA0Z": math.nan}), "none")
    with pytest.raises(ExportError) as err:
        sinumerik._line_tables(make_input(), "both")
    assert str(err.value) == "squareness must be one of merge, separate, none, not 'both'"


def test_sampled_on_the_nodes_on_another_grid_and_refused() -> None:
    """A component on the nodes is taken as it is; on another grid covering the travel, linear
    between its samples; refused when missing, not finite, or not covering the travel (1e-9 of
    the travel tolerated)."""
    inp = make_input()
    q, v = sinumerik.sampled(inp, "EZY", "Y")
    np.testing.assert_array_equal(q, NODES["Y"])
    np.testing.assert_allclose(v, [0.0, 0.0002, 0.0004], rtol=1e-12)
    q, v = sinumerik.sampled(inp, "EXX", "X")
    np.testing.assert_array_equal(v, COMPONENTS["EXX"])
    near = make_input(ezy=[(1e-7, 0.0), (50.0, 0.0002), (100.0 - 1e-7, 0.0004)])
    np.testing.assert_array_equal(sinumerik.sampled(near, "EZY", "Y")[1], [0.0, 0.0002, 0.0004])
    off = make_input(ezy=[(0.0, 0.0), (50.0 + 2e-7, 0.0002), (100.0, 0.0004)])
    np.testing.assert_allclose(sinumerik.sampled(off, "EZY", "Y")[1], [0.0, 0.0002 * 50 / (
        50 + 2e-7), 0.0004], rtol=1e-12)
    edge = make_input(ezy=[(-1e-7 + 1e-7, 0.0), (20.0, 0.0), (100.0 - 0.9e-7, 0.0004)])
    np.testing.assert_allclose(sinumerik.sampled(edge, "EZY", "Y")[1][2], 0.0004, rtol=1e-6)
    for ezy in ([(0.0, 0.0), (100.0 - 1.1e-7, 0.0)], [(1.1e-7, 0.0), (100.0, 0.0)],
                [(0.0, 0.0)]):
        with pytest.raises(ExportError) as err:
            sinumerik.sampled(make_input(ezy=ezy), "EZY", "Y")
        lo, hi = ezy[0][0], ezy[-1][0]
        assert str(err.value) == (f"component EZY is sampled over {lo:g}..{hi:g} mm, which "
                                  "does not cover the Y travel 0..100 mm")
    for ezy in ([(0.0, 0.0), (50.0, math.inf), (100.0, 0.0)],
                [(0.0, 0.0), (math.nan, 0.0), (100.0, 0.0)]):
        with pytest.raises(ExportError) as err:
            sinumerik.sampled(make_input(ezy=ezy), "EZY", "Y")
        assert str(err.value) == "component EZY holds a value that is not a finite number"
    with pytest.raises(ExportError, match="the error map has no component EZY"):
        sinumerik.sampled(make_input(ezy=[]), "EZY", "Y")


def test_chain_sign() -> None:
    inp = make_input()
    assert [sinumerik.chain_sign(inp, a) for a in "XYZ"] == [-1.0, -1.0, 1.0]
    odd = dataclasses.replace(inp, tool_chain=("Z",), work_chain=("X",))
    with pytest.raises(ExportError) as err:
        sinumerik.chain_sign(odd, "Y")
    assert str(err.value) == ("axis Y is in neither the tool chain ['Z'] nor the work chain "
                              "['X']")


def test_axis_table_interpolates_as_the_control() -> None:
    t = AxisTable("Y", "X", np.array([0.0, 50.0, 100.0]), np.array([1.0, 3.0, -1.0]), ("EXY",))
    np.testing.assert_allclose(t.at([-10.0, 0.0, 25.0, 75.0, 100.0, 130.0]),
                               [1.0, 1.0, 2.0, 1.0, -1.0, -1.0])
    assert t.kind == "cross"
    assert dataclasses.replace(t, output_axis="Y").kind == "positioning"


def test_numbers_as_written() -> None:
    """REAL literals: at most ``decimals`` decimals, trailing zeros cut, no ``-0``, and whole
    numbers kept whole (0 decimals: 10 stays 10)."""
    num = sinumerik._num
    assert [num(v, 6) for v in (0.0, -0.0, -4e-7, 4e-7, 6e-7, 0.0015, -0.5, 100.0, -200.25,
                                1.23456789)] == [
        "0", "0", "0", "0", "0.000001", "0.0015", "-0.5", "100", "-200.25", "1.234568"]
    assert [num(v, 0) for v in (0.0, -0.4, 0.6, 1.0, 10.0, -20.0, 100.0)] == [
        "0", "0", "1", "1", "10", "-20", "100"]
    assert num(12.5, 9) == "12.5" and num(-1e-10, 9) == "0" and num(1e-9, 9) == "0.000000001"


def test_whole_millimetres_at_zero_decimals(tmp_path) -> None:
    """Found by this file: with ``decimals=0`` the trailing zeros of 10 and 20 were cut as a
    fraction's, and a 10 mm error was written 1."""
    comps = {**COMPONENTS, "EXX": [0.0, -10.0, -20.0]}
    write_sinumerik(make_input(comps, volumetric=lambda p, t: np.zeros_like(p)), tmp_path,
                    tables="lines", decimals=0, max_abs_value=20.0)
    lines = (tmp_path / "AX_EEC.INI").read_text(encoding="ascii").split("\n")
    assert [v for v in lines if v.startswith("$AA_ENC_COMP[0,") and ",X1]" in v] == [
        "$AA_ENC_COMP[0,0,X1]=0", "$AA_ENC_COMP[0,1,X1]=10", "$AA_ENC_COMP[0,2,X1]=20"]


def test_grid_min_step_max() -> None:
    """MIN, STEP (to 1e-9 mm) and MAX = MIN + k·STEP as written, k."""
    assert sinumerik._grid(np.array([0.0, 100.0, 200.0])) == (0.0, 100.0, 200.0, 2)
    lo, step, hi, k = sinumerik._grid(np.linspace(-1000.0 / 3, 1000.0 / 3, 4))
    assert (lo, step, hi, k) == (-333.333333333, 222.222222222, 333.333333333, 3)
    assert sinumerik._grid(np.array([5.0, 7.5])) == (5.0, 2.5, 7.5, 1)
    assert sinumerik._grid(np.array([-1.0, -0.5, 0.0])) == (-1.0, 0.5, 0.0, 2)  # under 1 mm
    for bad in ([0.0, 0.0], [1.0, 0.0, -1.0]):
        with pytest.raises(ExportError) as err:
            sinumerik._grid(np.array(bad))
        assert str(err.value) == "the compensation positions are not increasing"


def test_axis_names_refused() -> None:
    """Machine axis names: letters (upper case), digits, underscore, not starting with a
    digit, the whole name (a line break after it refused), distinct."""
    assert sinumerik._axis_names(None) == {"X": "X1", "Y": "Y1", "Z": "Z1"}
    assert sinumerik._axis_names({"z": "AX3"}) == {"X": "X1", "Y": "Y1", "Z": "AX3"}
    cases = [({"Q": "AX1"}, "axis_names: 'Q' is not one of X, Y, Z"),
             ({"X": "x1"}, "axis_names: 'x1' for X is not a SINUMERIK machine axis name "
              "(letters, digits, underscore; e.g. X1 or AX1)"),
             ({"y": "1AX"}, "axis_names: '1AX' for Y is not a SINUMERIK machine axis name "
              "(letters, digits, underscore; e.g. X1 or AX1)"),
             ({"X": "X1\n"}, "axis_names: 'X1\\n' for X is not a SINUMERIK machine axis name "
              "(letters, digits, underscore; e.g. X1 or AX1)"),
             ({"X": "A-1"}, "axis_names: 'A-1' for X is not a SINUMERIK machine axis name "
              "(letters, digits, underscore; e.g. X1 or AX1)"),
             ({"X": 1}, "axis_names: 1 for X is not a SINUMERIK machine axis name "
              "(letters, digits, underscore; e.g. X1 or AX1)"),
             ({"X": "Y1"}, "axis_names: the machine axis names {'X': 'Y1', 'Y': 'Y1', 'Z': "
              "'Z1'} are not distinct")]
    for names, message in cases:
        with pytest.raises(ExportError) as err:
            sinumerik._axis_names(names)
        assert str(err.value) == message


def test_refusals_write_nothing(tmp_path) -> None:
    """Every argument checked before anything is written; the message names it."""
    inp = make_input()
    out = tmp_path / "out"
    cases = [
        ({"cec_holds": "errors"}, "cec_holds must be 'error' or 'correction', not 'errors'"),
        ({"max_points": 1}, "max_points must be an integer of at least 2, not 1"),
        ({"max_points": 2.0}, "max_points must be an integer of at least 2, not 2.0"),
        ({"cec_max_points": True}, "cec_max_points must be an integer of at least 2, not True"),
        ({"encoder": -1}, "encoder must be an integer of at least 0, not -1"),
        ({"first_cec_table": -1}, "first_cec_table must be an integer of at least 0, not -1"),
        ({"decimals": -1}, "decimals must be an integer of at least 0, not -1"),
        ({"max_abs_value": 0.0}, "max_abs_value must be a positive number (mm), not 0.0"),
        ({"max_abs_value": math.inf}, "max_abs_value must be a positive number (mm), not inf"),
        ({"cec_max_sum": "1"}, "cec_max_sum must be a positive number (mm), not '1'"),
        ({"cec_max_sum": -1}, "cec_max_sum must be a positive number (mm), not -1"),
        ({"squareness": "merged"},
         "squareness must be one of merge, separate, none, not 'merged'"),
        ({"reference_point": {"W": 0.0}}, "reference_point: 'W' is not one of X, Y, Z"),
        ({"max_points": 2},
         "leadscrew table $AA_ENC_COMP[0,N,X1] (axis X): 3 interpolation points (travel "
         "0..200 mm at pitch 100 mm) exceed MD38000 $MA_MM_ENC_COMP_MAX_POINTS = 2; use a "
         "pitch of at least 200 mm or configure more points"),
        ({"cec_max_points": 2, "first_cec_table": 4, "axis_names": {"Y": "AX2"}},
         "CEC table $AN_CEC[4,N] (EYX: input X1, output AX2): 3 interpolation points (travel "
         "0..200 mm at pitch 100 mm) exceed MD18342 $MN_MM_CEC_MAX_POINTS[4] = 2; use a pitch "
         "of at least 200 mm or configure more points"),
        ({"max_abs_value": 0.0039},
         "leadscrew table $AA_ENC_COMP[0,N,X1] (axis X): value -0.004000 mm at point N=2 "
         "(X = 200 mm) is beyond ±0.0039 mm (volmap's plausibility limit)"),
        ({"max_abs_value": 0.0035, "encoder": 2},
         "leadscrew table $AA_ENC_COMP[2,N,X1] (axis X): value -0.004000 mm at point N=2 "
         "(X = 200 mm) is beyond ±0.0035 mm (volmap's plausibility limit)"),
        ({"cec_max_sum": 0.00095},
         "the CEC tables acting on Y1 (axis Y) can add up to 0.001000 mm, beyond MD32720 "
         "$MA_CEC_MAX_SUM = 0.00095 mm"),
        ({"cec_max_sum": 0.0009 + 1e-9, "axis_names": {"X": "AX1"}},  # Y's checked first
         "the CEC tables acting on Y1 (axis Y) can add up to 0.001000 mm, beyond MD32720 "
         "$MA_CEC_MAX_SUM = 0.000900001 mm"),
    ]
    for kw, message in cases:
        with pytest.raises(ExportError) as err:
            write_sinumerik(inp, out, tables="lines", **kw)
        assert str(err.value) == message, kw
        assert not out.exists()
    # Y's 0.0002 + 0.0008 = 0.001 mm is the limit itself (X 0.0009, Z 0.000412345)
    assert 0.0002 + 0.0008 == 0.001
    write_sinumerik(inp, out, tables="lines", cec_max_sum=0.001, max_abs_value=0.004,
                    max_points=3, cec_max_points=3)
    assert sorted(p.name for p in out.iterdir()) == ["AX_EEC.INI", "NC_CEC.INI"]


def test_a_cec_value_beyond_the_limit_names_its_table(tmp_path) -> None:
    """The CEC check names the table's index, sources and axes; the largest |value| counts."""
    comps = {**COMPONENTS, "EYZ": [0.0025, 0.0, 0.0], "EXX": [0.0, 0.001, 0.002],
             "EZZ": [0.002, 0.001, 0.0]}
    inp = make_input(comps)
    with pytest.raises(ExportError) as err:
        write_sinumerik(inp, tmp_path / "o", tables="lines", max_abs_value=0.0027,
                        first_cec_table=2)
    assert str(err.value) == (
        "CEC table $AN_CEC[7,N] (EYZ+EA0Z: input Z1, output Y1): value +0.002800 mm at point "
        "N=0 (Z = -100 mm) is beyond ±0.0027 mm (volmap's plausibility limit)")
    t = AxisTable("Z", "Y", np.array([-100.0, -50.0, 0.0]), np.array([0.0, -0.003, 0.0029]),
                  ("EYZ",))
    with pytest.raises(ExportError) as err:
        sinumerik.check_values("T", t, t.values, 0.0029, "why")
    assert str(err.value) == ("T: value -0.003000 mm at point N=1 (Z = -50 mm) is beyond "
                              "±0.0029 mm (why)")
    sinumerik.check_values("T", t, t.values, 0.003, "why")
    with pytest.raises(ExportError) as err:
        sinumerik.check_values("T", t, np.array([0.0, 1.0, math.nan]), 1.0, "why")
    assert str(err.value) == "T: point N=2 (Z = 0 mm) is not a finite number"


def test_reference_point_pins_and_is_refused(tmp_path) -> None:
    """``reference_point``: one number or per axis (keys of either case), inside the travel
    (to 1e-9 mm), finite, not with ``squareness="separate"``; the header states it."""
    inp = make_input()
    pin = sinumerik.pinned_reference
    assert pin(inp, None) is None
    assert pin(inp, 0) == {"X": 0.0, "Y": 0.0, "Z": 0.0}
    assert pin(inp, {"x": 200.0 + 1e-10, "Z": -100.0 - 1e-10}) == {"X": 200.0 + 1e-10,
                                                                   "Z": -100.0 - 1e-10}
    cases = [
        (5.0, "reference_point.Z: 5 mm is outside the travel -100..0 mm"),
        ({"X": 200.0 + 2e-9}, "reference_point.X: 200 mm is outside the travel 0..200 mm"),
        ({"Y": -2e-9}, "reference_point.Y: -2e-09 mm is outside the travel 0..100 mm"),
        ({"Y": math.nan}, "reference_point.Y must be a finite number of mm, not nan"),
        ({"Y": True}, "reference_point.Y must be a finite number of mm, not True"),
        ({"y": "0"}, "reference_point.Y must be a finite number of mm, not '0'"),
        ({"q": 0.0}, "reference_point: 'q' is not one of X, Y, Z"),
    ]
    for given, message in cases:
        with pytest.raises(ExportError) as err:
            pin(inp, given)
        assert str(err.value) == message
    with pytest.raises(ExportError) as err:
        pin(inp, {"X": 0.0}, "separate")
    assert str(err.value) == (
        "reference_point with squareness=separate: the squareness tables are linear terms zero "
        "at axis position 0, not at the reference points; use squareness=merge (pinned with "
        "the straightness) or none")
    assert pin(inp, {"X": 0.0}, "none") == {"X": 0.0}
    assert sinumerik.pinned_note({"X": 0.0, "Z": -12.5}, {"X": "AX1", "Z": "AX3"}) == (
        "pinned: every table is zero at its input axis's reference point (AX1 0, AX3 -12.5 mm, "
        "reference_point = MD34100 $MA_REFP_SET_POS), so with the axes there the tables add "
        "nothing: no step when the compensation becomes active after referencing")
    write_sinumerik(inp, tmp_path, reference_point={"X": 0.0, "Y": 0.0, "Z": 0.0},
                    tables="lines")
    text = (tmp_path / "NC_CEC.INI").read_text(encoding="ascii").split("\n")
    assert "; " + sinumerik.pinned_note({"X": 0.0, "Y": 0.0, "Z": 0.0},
                                        {"X": "X1", "Y": "Y1", "Z": "Z1"}) in text
    assert "; tables not pinned to the reference points (reference_point not given)" not in text


def test_warnings_of_the_header(tmp_path) -> None:
    """A table not zero at the map's reference position and a pin outside the measured range
    are warned of in both headers, after the method's lines."""
    from reports.export.stated import reference_value_warnings, reference_warnings
    from reports.export.tables import export_fit

    inp = make_input(reference={"X": 0.0, "Y": 0.0, "Z": -100.0},
                     measured_range={"X": (0.0, 200.0), "Y": (0.0, 100.0), "Z": (-100.0, -50.0)})
    write_sinumerik(inp, tmp_path / "a", tables="lines", extrapolation="model")
    fit = export_fit(inp, "sinumerik", {"tables": "lines", "extrapolation": "model"})
    warned = reference_value_warnings(inp, fit, "sinumerik")
    assert len(warned) == 1
    for name in ("AX_EEC.INI", "NC_CEC.INI"):
        text = (tmp_path / "a" / name).read_text(encoding="ascii").split("\n")
        i = text.index("; axis Z nodes: measured -100..-50; extrapolated 0 mm (extrapolated: "
                       "inside the fit volume but beyond the measured range -100..-50 mm, the "
                       "tables fit the model's extrapolation there; --extrapolation hold "
                       "holds only beyond the fit volume)")
        assert text[i + 1] == f"; {warned[0]}"
    pinned = {"X": 0.0, "Y": 0.0, "Z": 0.0}
    write_sinumerik(inp, tmp_path / "b", tables="lines", extrapolation="model",
                    reference_point=pinned)
    fit = export_fit(inp, "sinumerik", {"tables": "lines", "extrapolation": "model",
                                        "reference_point": pinned})
    far = reference_warnings(inp, "sinumerik", pinned_at=pinned)
    near = reference_value_warnings(inp, fit, "sinumerik", at=pinned)
    assert len(far) == 1 and not near  # the pin outside on Z; the tables zero there
    text = (tmp_path / "b" / "AX_EEC.INI").read_text(encoding="ascii").split("\n")
    i = text.index("; $AA_ENC_COMP holds the error (actual - nominal, mm): a positive value "
                   "moves the axis in the negative direction (SINUMERIK K3, MSEC)")
    assert text[i - len(far) - len(near):i] == [f"; {w}" for w in [*far, *near]]
    write_sinumerik(inp, tmp_path / "c", tables="lines", extrapolation="model")
    text = (tmp_path / "c" / "AX_EEC.INI").read_text(encoding="ascii")
    assert "SINUMERIK tables are pinned" not in text  # no pin: no pin warning


def test_effective_tables_pass_the_options_to_the_fit() -> None:
    """Measured Z -100..-50 only: held beyond it (the Z 0 node takes the value at -50) unless
    ``extrapolation="model"``; a fit volume X 0..100 holds X 200; a pin at X 100 shifts the
    X-input tables to zero there; ``none`` leaves the squareness out (worked by hand from
    the components)."""
    inp = make_input(measured_range={"X": (0.0, 200.0), "Y": (0.0, 100.0),
                                     "Z": (-100.0, -50.0)})

    def values(**kw):
        return [list(t.values) for t in sinumerik.effective_tables(inp, tables="lines", **kw)]

    held = [MSEC["X"], MSEC["Y"], [0.003, 0.0015, 0.0015], *list(CEC.values())[:4],
            [-0.0001, -0.00005, -0.00005], [0.0008, 0.00015, 0.00015]]
    np.testing.assert_allclose(values(), held, rtol=0, atol=1e-15)
    model = [MSEC["X"], MSEC["Y"], MSEC["Z"], *CEC.values()]
    np.testing.assert_allclose(values(extrapolation="model"), model, rtol=0, atol=1e-15)
    short = values(extrapolation="model", volume={"X": (0.0, 100.0)})
    np.testing.assert_allclose([short[0], short[3], short[4]], [
        [0.0, -0.001, -0.001], [0.0, -0.0002, -0.0002], [0.0, -0.00001, -0.00001]], atol=1e-15)
    pinned = values(reference_point={"X": 100.0})
    np.testing.assert_allclose([pinned[0], pinned[3], pinned[4], pinned[2]], [
        [0.001, 0.0, -0.003], [0.0002, 0.0, 0.0003], [0.00001, 0.0, -0.000002345],
        [0.003, 0.0015, 0.0015]], rtol=0, atol=1e-15)
    none = values(squareness="none")
    np.testing.assert_allclose([none[5], none[7], none[8]], [
        [0.0, -0.0003, -0.0006], [-0.0002, -0.0001, -0.0001], [0.0005, 0.0, 0.0]], atol=1e-15)
    lsq = sinumerik.effective_tables(inp)  # the default: least squares, not the lines
    assert not np.allclose(lsq[0].values, MSEC["X"], rtol=0, atol=1e-7)


def test_the_default_limits(tmp_path) -> None:
    """By default 2000 points per MSEC and per CEC table (MD38000, MD18342 as configured:
    pass them), 1 mm per value and 1 mm summed per output axis (MD32720): 2001 points are
    refused before any fit; 1 mm is written, 1.0005 mm refused; two CEC tables of 0.6 mm on X
    refused."""
    rows = {"X": (0.0, 2000.0), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)}
    comps = [(n[2], q, n, 0.0, 0.0) for n in ("EXX", "EYX", "EZX") for q in rows["X"]]
    comps += [(n[2], q, n, 0.0, 0.0) for n in ("EYY", "EXY", "EZY") for q in (0.0, 100.0)]
    comps += [(n[2], q, n, 0.0, 0.0) for n in ("EZZ", "EXZ", "EYZ") for q in (-100.0, 0.0)]
    fine = CompensationInput("m", rows, {"X": 1.0, "Y": 50.0, "Z": 50.0}, ("Z",), ("Y", "X"),
                             pd.DataFrame(comps, columns=["axis", "position", "component",
                                                          "value", "u"]), {},
                             lambda p, t: np.zeros_like(p))
    with pytest.raises(ExportError) as err:
        write_sinumerik(fine, tmp_path / "a")
    assert str(err.value).startswith("leadscrew table $AA_ENC_COMP[0,N,X1] (axis X): 2001 "
                                     "interpolation points (travel 0..2000 mm at pitch 1 mm) "
                                     "exceed MD38000 $MA_MM_ENC_COMP_MAX_POINTS = 2000; use a "
                                     "pitch of at least 1.0005 mm")
    with pytest.raises(ExportError) as err:
        write_sinumerik(fine, tmp_path / "a", max_points=2001)
    assert str(err.value).startswith("CEC table $AN_CEC[0,N] (EYX: input X1, output Y1): 2001 "
                                     "interpolation points")
    assert "MD18342 $MN_MM_CEC_MAX_POINTS[0] = 2000;" in str(err.value)
    assert not (tmp_path / "a").exists()
    zero = lambda p, t: np.zeros_like(p)  # noqa: E731
    write_sinumerik(make_input({**COMPONENTS, "EXX": [0.0, 0.0, 1.0]}, volumetric=zero),
                    tmp_path / "b", tables="lines")
    with pytest.raises(ExportError) as err:
        write_sinumerik(make_input({**COMPONENTS, "EXX": [0.0, 0.0, 1.0005]}, volumetric=zero),
                        tmp_path / "c", tables="lines")
    assert str(err.value) == ("leadscrew table $AA_ENC_COMP[0,N,X1] (axis X): value "
                              "-1.000500 mm at point N=2 (X = 200 mm) is beyond ±1 mm "
                              "(volmap's plausibility limit)")
    big = {**COMPONENTS, "EXY": [0.0, 0.0, 0.6], "EXZ": [-0.6, 0.0, 0.0]}
    with pytest.raises(ExportError) as err:
        write_sinumerik(make_input(big, squareness={}, volumetric=zero), tmp_path / "d",
                        tables="lines")
    assert str(err.value) == ("the CEC tables acting on X1 (axis X) can add up to 1.200000 mm, "
                              "beyond MD32720 $MA_CEC_MAX_SUM = 1 mm")


def test_the_writer_writes_what_the_options_fit(tmp_path) -> None:
    """The default method is least squares (the header says so, the values are not the
    components'); ``volume`` and ``reference_point`` reach the values written; a pin with
    ``squareness="separate"`` is refused."""
    inp = make_input()
    write_sinumerik(inp, tmp_path / "lsq")
    text = (tmp_path / "lsq" / "AX_EEC.INI").read_text(encoding="ascii").split("\n")
    assert "; tables: least squares: the values that leave the least volumetric error over X "\
           "0..200, Y 0..100, Z -100..0 mm" in text
    assert "$AA_ENC_COMP[0,1,X1]=-0.001" not in text

    def msec_x(**kw):
        write_sinumerik(inp, tmp_path / "o", tables="lines", **kw)
        lines = (tmp_path / "o" / "AX_EEC.INI").read_text(encoding="ascii").split("\n")
        return [v.split("=")[1] for v in lines if v.startswith("$AA_ENC_COMP[0,")
                and ",X1]" in v]

    assert msec_x(extrapolation="model", volume={"X": (0.0, 100.0)}) == ["0", "-0.001",
                                                                         "-0.001"]
    assert msec_x(reference_point={"X": 100.0}) == ["0.001", "0", "-0.003"]
    with pytest.raises(ExportError, match=r"^reference_point with squareness=separate: "):
        write_sinumerik(inp, tmp_path / "s", reference_point=0.0, squareness="separate")
    assert not (tmp_path / "s").exists()


def test_too_many_points_names_the_pitch_needed() -> None:
    """STEP = (MAX − MIN)/(n − 1), the pitch that fits the limit (MAX − MIN)/(limit − 1)."""
    t = AxisTable("Z", "Z", np.linspace(-100.0, 0.0, 5), np.zeros(5), ("EZZ",))
    assert sinumerik._too_many("L", t, 5, 3, "MD") == (
        "L: 5 interpolation points (travel -100..0 mm at pitch 25 mm) exceed MD = 3; use a "
        "pitch of at least 50 mm or configure more points")


def header_block(path) -> list[str]:
    """The header lines after the coverage and re-check lines, up to the MSEC note."""
    lines = path.read_text(encoding="ascii").split("\n")
    start = next(i for i, v in enumerate(lines) if v.startswith("; as a re-check map"))
    end = lines.index("; $AA_ENC_COMP holds the error (actual - nominal, mm): a positive "
                      "value moves the axis in the negative direction (SINUMERIK K3, MSEC)")
    return lines[start + 1:end]


def test_the_header_states_the_options_it_was_written_with(tmp_path) -> None:
    """The header's method lines, its warnings and its coverage line are those of the
    options written with (extrapolation, volume, squareness, pin), and the values too: the
    expected lines from reports/export/tables.py and stated.py with the same options."""
    from reports.export.stated import reference_value_warnings, reference_warnings
    from reports.export.tables import describe, export_fit

    rng = {"X": (0.0, 200.0), "Y": (0.0, 100.0), "Z": (-100.0, -50.0)}

    def write(name, ref, **o):
        inp = make_input(reference=ref, measured_range=rng)
        write_sinumerik(inp, tmp_path / name, **o)
        path = tmp_path / name / "AX_EEC.INI"
        o.setdefault("tables", "lsq")
        pin = o.get("reference_point")
        fit = export_fit(inp, "sinumerik", o)
        want = (["; " + sinumerik.pinned_note(pin, {"X": "X1", "Y": "Y1", "Z": "Z1"})] if pin
                else ["; tables not pinned to the reference points (reference_point not "
                      "given)"])
        want += ["; " + v for v in describe(inp, o["tables"], o.get("extrapolation", "hold"),
                                             o.get("volume"), pin)]
        want += [f"; {w}" for w in [*(reference_warnings(inp, "sinumerik", pinned_at=pin)
                                      if pin else []),
                                    *reference_value_warnings(inp, fit, "sinumerik", at=pin)]]
        assert header_block(path) == want, name
        values = [v.split("=")[1] for v in path.read_text(encoding="ascii").split("\n")
                  if v.startswith("$AA_ENC_COMP[0,")]
        return inp, path, values

    zero = {"X": 0.0, "Y": 0.0, "Z": 0.0}
    # the model beyond Z -50: every table zero at the reference, no warning; held: Z +1.50
    _, path, values = write("model", zero, tables="lines", extrapolation="model")
    assert values[6:] == ["0.003", "0.0015", "0"]
    assert not any("not zero" in v for v in header_block(path))
    _, path, values = write("hold", zero, tables="lines")
    assert values[6:] == ["0.003", "0.0015", "0.0015"]
    assert any(v.startswith("; warning: the leadscrew (MSEC) tables are not zero at the map's "
                            "reference position (X 0, Y 0, Z 0 mm): X +0.00, Y +0.00, Z +1.50 "
                            "um") for v in header_block(path))
    # a fit volume X 0..100: X 200 held at X 100's value; the coverage over that volume
    volume = {"X": (0.0, 100.0)}
    inp, path, values = write("volume", {"X": 200.0}, tables="lines", extrapolation="model",
                              volume=volume)
    assert values[:3] == ["0", "-0.001", "-0.001"]
    cov = sinumerik.coverage(inp, sinumerik.effective_tables(
        inp, tables="lines", extrapolation="model", volume=volume), extrapolation="model",
        volume=volume)
    assert (f"; modelled volumetric error (tool offset 1, -2.5, -50 mm) RMS "
            f"{cov['rms_before'] * 1e3:.2f} um, max {cov['max_before'] * 1e3:.2f} um; left by "
            f"all tables: RMS {cov['rms_after'] * 1e3:.2f} um, max {cov['max_after'] * 1e3:.2f}"
            " um") in path.read_text(encoding="ascii").split("\n")
    b = before_tables(inp, fit_volume(inp), inp.tool_offset)
    assert f"RMS {b['rms'] * 1e3:.2f} um, max {b['max'] * 1e3:.2f} um; left" not in \
        path.read_text(encoding="ascii")
    # squareness left out: the sum on X at Y 100 without -EC0Y·y
    write("none", {"Y": 100.0}, tables="lines", squareness="none")
    # least squares pinned at Z 0, beyond the measured range: 'to zero' nodes, the pin's and
    # the map's reference warnings (the map's reference Z 0 outside too)
    _, path, _ = write("pin", zero, reference_point={"Z": 0.0})
    assert any("to zero" in v for v in header_block(path))
    assert any("--format sinumerik tables" in v for v in header_block(path))
    _, path, _ = write("pins", {"X": 100.0, "Y": 50.0, "Z": -50.0}, tables="lines",
                       reference_point={"X": 100.0, "Y": 50.0, "Z": -50.0})
    assert not any("warning" in v for v in header_block(path))
    # not pinned: the map's reference outside the range is not the header's to warn of
    _, path, _ = write("nopin", zero)
    assert not any("the map is zero at its reference" in v for v in header_block(path))


def test_too_many_points_in_a_later_cec_table_names_its_index(tmp_path) -> None:
    """Y at a 25 mm pitch (5 nodes), the CEC tables limited to 4: the first refused is Y → X,
    the third CEC table, index first_cec_table + 2."""
    inp = dataclasses.replace(make_input(), pitch={"X": 100.0, "Y": 25.0, "Z": 50.0})
    with pytest.raises(ExportError) as err:
        write_sinumerik(inp, tmp_path, tables="lines", cec_max_points=4, first_cec_table=5)
    assert str(err.value) == (
        "CEC table $AN_CEC[7,N] (EXY+EC0Y: input Y1, output X1): 5 interpolation points "
        "(travel 0..100 mm at pitch 25 mm) exceed MD18342 $MN_MM_CEC_MAX_POINTS[7] = 4; use a "
        "pitch of at least 33.3333 mm or configure more points")


def test_a_header_without_notes_and_a_large_residual(tmp_path) -> None:
    """No override or state note: no line for them; 50 µm left (a constant (30, 40, 0) µm
    the tables do not hold) is written 50.00."""
    inp = make_input(notes={}, volumetric=lambda p, t: hand_sum(p) + 10.0 * OFFSET)
    write_sinumerik(inp, tmp_path, tables="lines")
    lines = (tmp_path / "NC_CEC.INI").read_text(encoding="ascii").split("\n")
    assert lines[2:5] == ["; volmap error map of machine Mill? 7 B",
                          "; units mm; positions are machine axis positions",
                          "; work-chain axes: component errors enter with a minus sign (they "
                          "move the workpiece)"]
    assert lines[7] == coverage_line(inp, "RMS 50.00 um, max 50.00 um")


@pytest.mark.parametrize("key", ["override", "compensation", "thermal"])
def test_a_note_beyond_ascii_is_written_with_question_marks(tmp_path, key) -> None:
    """A note naming a user's file (``--temperature 20``'s machine file) may hold any
    character: the files are ASCII, each such character a '?' as in the machine name (was a
    UnicodeEncodeError from ``write_text``; session 10)."""
    note = "from maschine-gr\u00f6\u00dfe.toml's [thermal] \u00b1 1 K"
    written = write_sinumerik(make_input(notes={key: note}), tmp_path, tables="lines")
    assert sorted(p.name for p in written) == ["AX_EEC.INI", "NC_CEC.INI"]
    for path in written:
        lines = path.read_bytes().decode("ascii").split("\n")
        assert lines[3] == "; from maschine-gr??e.toml's [thermal] ? 1 K", lines[:5]


def test_coverage_over_the_fit_volume_at_the_tool_offset() -> None:
    """The figures over the export's fit volume (``volume``; the measured range with
    ``hold``, the travel with ``model``) at the map's tool offset; integer positions are
    positions (not truncated sums)."""
    seen = []

    def vol(p, t):
        seen.append(np.asarray(t))
        return hand_sum(p) + OFFSET + np.outer(np.asarray(p)[:, 0] / 200.0, [0.001, 0, 0])

    rng = {"X": (0.0, 100.0), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)}
    inp = make_input(volumetric=vol, measured_range=rng)
    tables = sinumerik.effective_tables(inp, tables="lines", extrapolation="model")
    for kw, region in (({}, rng), ({"extrapolation": "model"}, TRAVEL),
                       ({"extrapolation": "model", "volume": {"Y": (0.0, 50.0)}},
                        {**TRAVEL, "Y": (0.0, 50.0)})):
        cov = sinumerik.coverage(inp, tables, **kw)
        b = before_tables(inp, region, inp.tool_offset)
        assert (cov["rms_before"], cov["max_before"]) == (b["rms"], b["max"]), kw
        assert cov["max_after"] == pytest.approx(
            math.hypot(0.003 + 0.001 * region["X"][1] / 200.0, 0.004), rel=1e-12), kw
    sinumerik.coverage(inp, tables, 2)  # the n × n × n grid: at the tool offset too
    assert all(np.array_equal(t, [1.0, -2.5, -50.0]) for t in seen)
    p = np.array([[37, 81, -12], [150, 20, -130]])
    np.testing.assert_allclose(sinumerik.table_sum(tables, p), hand_sum(p.astype(float)),
                               rtol=0, atol=1e-15)
