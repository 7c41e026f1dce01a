"""The ISG writer's files character by character, from a hand-built map (fast).

reports/export/isg.py against the ISG kernel's rules (Beckhoff TF5280 "ISG CSV format", "List
of parameters supported", "Units of measure"; TF5200 P-VOLC-00001 … 00014, P-STUP-00100/00101;
docs/export-grid-isg.md), written out here by hand:

- ``volcomp.csv``: ``//`` comment rows; the position errors C0Y, B0Z, A0Z (DESIGN.md's EC0Y,
  EB0Z, EA0Z) as one header row and one record; then per linear axis that has components a
  ``#`` file break, a comment, a header row (the axis as the argument, then the ISO 230-1
  component names present, translations EX·, EY·, EZ· before rotations EA·, EB·, EC·) and one
  record per compensation node; white-space separated columns (each 2 wider than the widest
  cell of its block, trailing spaces cut); ERRORS (actual − nominal), mm to 6 decimals, rad to
  9, arguments in mm to 4; no minus zero; ASCII, LF;
- ``volcomp.lis``: the logical axis numbers, ``chain`` (workpiece axes from the workpiece to
  the base, then the tool axes), ``workpiece_axes``, ``interpolation GRID``, ``file[0]``,
  ``file_format[0] ISG_CSV``;
- ``hochlauf-snippet.lis``: ``vol_comp[0].max_records`` = every record of the CSV (the
  position-error row and the table rows), ``vol_comp[0].file_name volcomp.lis``.

The map is a hand-built :class:`CompensationInput` (3 nodes on X, none of Y's components, 3 on
Z; one component with a single sample; a measured range on X only), so the writer alone is
under test; :func:`kernel_error` is held against DESIGN.md's kinematic model worked by hand on
a hand-written ISG text. Each test well under a CPU-second (mutation testing: docs/testing.md).
"""

from __future__ import annotations

import math
import re
from datetime import UTC, datetime

import numpy as np
import pandas as pd
import pytest

from reports.export import isg
from reports.export.base import CompensationInput, ExportError
from reports.export.isg import (
    held_positions,
    isg_csv_text,
    kernel_error,
    read_isg_csv,
    write_isg,
)

#: (component, [(position mm, error mm or rad), ...]), in no particular order.
COMPONENTS = {
    "EBX": [(200.0, 1e-5), (0.0, 0.0), (100.0, -3e-6)],
    "EXX": [(0.0, 0.0), (100.0, 0.002), (200.0, 0.006)],
    "EYX": [(0.0, -0.0005)],  # one sample: the same value at every node
    "ECZ": [(-100.0, -0.01), (-50.0, -1e-10), (0.0, 0.0)],  # -0.01 rad: the limit itself
    "EZZ": [(-100.0, -0.001), (-50.0, -4e-10), (0.0, 0.0)],
    "EAZ": [(-100.0, 2.5e-6), (0.0, 0.0)],  # the writer interpolates at Z -50
}


def make_input(components=None, squareness=None, measured_range=None, notes=None,
               **kw) -> CompensationInput:
    rows = [(name[2], q, name, v, 0.0) for name, pts in (components or COMPONENTS).items()
            for q, v in pts]
    return CompensationInput(
        kw.pop("machine_name", "Mill \u00b57"),
        {"X": (0.0, 200.0), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)},
        {"X": 100.0, "Y": 50.0, "Z": 50.0},
        kw.pop("tool_chain", ("Z",)), kw.pop("work_chain", ("Y", "X")),
        pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"]),
        {"EC0Y": 1.2e-5, "EB0Z": -8e-6} if squareness is None else squareness,
        lambda p, t: np.zeros_like(p), (10.0, -20.0, -150.0),
        {"override": "made with --allow-undetermined", "thermal": "thermal basis: 20 C"}
        if notes is None else notes,
        {"X": (50.0, 150.0)} if measured_range is None else measured_range, **kw)


class _Clock(datetime):
    @classmethod
    def now(cls, tz=None):
        assert tz is UTC
        return datetime(2026, 12, 22, 9, 5, 7, tzinfo=UTC)


@pytest.fixture(autouse=True)
def clock(monkeypatch):
    monkeypatch.setattr(isg, "datetime", _Clock)


STAMP = ("Mill ?7, written 2026-12-22 09:05:07 UTC; made with --allow-undetermined; "
         "thermal basis: 20 C")
EXTENT_HOLD = [
    "measured range: X 50..150 mm; beyond it: each component holds its value at the measured "
    "edge (--extrapolation hold)",
    "axis X nodes: measured 100; held 0, 200 mm (held: each component's value at X 50 or "
    "150 mm, the nearer)"]
EXTENT_MODEL = [
    "measured range: X 50..150 mm; beyond it: the model's polynomial extrapolation "
    "(--extrapolation model)",
    "axis X nodes: measured 100; extrapolated 0, 200 mm (extrapolated: the model beyond X "
    "50..150 mm)"]
HEAD = [
    "// volmap: Volumetric Compensation error parameters, ISG CSV, " + STAMP,
    "// Values are ERRORS (actual - nominal) after ISO 230-1: mm for translations, rad for",
    "// rotations; arguments X, Y, Z in mm (machine commanded coordinates).",
    "// Kinematic chain XYZ, 2 workpiece axes; map made for tool (reflector)",
    "// offset 10, -20, -150 mm.",
    "// Position errors: squareness EC0Y -> C0Y, EB0Z -> B0Z, EA0Z -> A0Z.",
    "// SIGN ASSUMED (errors with negate unset; docs/export-grid-isg.md): confirm with the",
    "// one-node test of README.txt before use (the opposite sign doubles the error)."]
#: 14-character columns: the widest cell (-0.000008000, 12) + 2.
POSITION = ["C0Y           B0Z           A0Z",
            "0.000012000   -0.000008000  0.000000000"]
#: X held beyond 50..150: the nodes 0 and 200 take the components at 50 and 150 (linear
#: between the map's samples: EXX 0.001 and 0.004, EBX -1.5 and +3.5 µrad).
X_HOLD = ["#",
          "// component errors of the X axis",
          "X             EXX           EYX           EBX",
          "0.0000        0.001000      -0.000500     -0.000001500",
          "100.0000      0.002000      -0.000500     -0.000003000",
          "200.0000      0.004000      -0.000500     0.000003500"]
X_MODEL = ["#",
           "// component errors of the X axis",
           "X             EXX           EYX           EBX",
           "0.0000        0.000000      -0.000500     0.000000000",
           "100.0000      0.002000      -0.000500     -0.000003000",
           "200.0000      0.006000      -0.000500     0.000010000"]
#: Z: no measured range on Z, the model at every node; -4e-10 mm and -1e-10 rad round to
#: zero and are written without a minus.
Z_BLOCK = ["#",
           "// component errors of the Z axis",
           "Z             EZZ           EAZ           ECZ",
           "-100.0000     -0.001000     0.000002500   -0.010000000",
           "-50.0000      0.000000      0.000001250   0.000000000",
           "0.0000        0.000000      0.000000000   0.000000000"]


def lis(extent: list[str], x=1, y=2, z=3, chain="XYZ", nwork=2, file="volcomp.csv") -> str:
    return "\n".join([
        "# volmap: Volumetric Compensation list for " + STAMP,
        "# Named by vol_comp[0].file_name in the startup list (see hochlauf-snippet.lis).",
        *("# " + line for line in extent),
        "# Logical axis numbers of the ISO 230 axes:",
        f"X                        {x}",
        f"Y                        {y}",
        f"Z                        {z}",
        "# Kinematic chain: workpiece axes (workpiece -> base), then tool axes (base -> tool);",
        "# check against [FCT-C26] for your kernel version.",
        f"chain                    {chain}",
        f"workpiece_axes           {nwork}",
        "interpolation            GRID",
        f"file[0]                  {file}",
        "file_format[0]           ISG_CSV", ""])


SNIPPET = ("# volmap: lines for the controller startup list (hochlauf.lis),\n"
           "# P-STUP-00100 and P-STUP-00101\n"
           "# (use the index i of this compensation if the controller has more than one)\n"
           "vol_comp[0].max_records  7\n"
           "vol_comp[0].file_name    volcomp.lis\n")


def csv(extent: list[str], x_block: list[str]) -> str:
    return "\n".join([*HEAD, *("// " + line for line in extent), *POSITION, *x_block,
                      *Z_BLOCK]) + "\n"


def test_the_three_files_character_by_character(tmp_path) -> None:
    """Held beyond the measured range (the default): the CSV, the list and the startup lines
    byte for byte (ASCII, LF), in the order returned; 7 records (1 + 3 + 3; Y has none)."""
    out = tmp_path / "new" / "dir"
    files = write_isg(make_input(), out)
    assert files == [out / "volcomp.csv", out / "volcomp.lis", out / "hochlauf-snippet.lis"]
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in files)
    for path, text in zip(files, (csv(EXTENT_HOLD, X_HOLD), lis(EXTENT_HOLD), SNIPPET),
                          strict=True):
        assert path.read_bytes() == text.encode("ascii"), path.name


def test_model_extrapolation_axis_numbers_and_file_path(tmp_path) -> None:
    """``extrapolation="model"``: the components at the nodes themselves, and both files say
    so; the axis numbers (0 and 65535 the ends of the range, a numpy integer accepted) and the
    controller's path of the CSV go to the list unchanged; max_records equal to the records
    written is accepted."""
    files = write_isg(make_input(), tmp_path, axis_numbers={"Z": 0, "X": np.int64(65535),
                                                            "Y": 7},
                      file_path="C:\\vc\\volcomp.csv", max_records=7, extrapolation="model")
    assert files[0].read_text(encoding="ascii") == csv(EXTENT_MODEL, X_MODEL)
    assert files[1].read_text(encoding="ascii") == lis(EXTENT_MODEL, 65535, 7, 0,
                                                       file="C:\\vc\\volcomp.csv")
    assert files[2].read_text(encoding="ascii") == SNIPPET


def test_chain_of_a_bridge_machine_and_of_an_older_map(tmp_path) -> None:
    """Bridge CMM (tool chain Y, X, Z, no workpiece axes): chain YXZ, workpiece_axes 0; a
    machine with the workpiece on X on Y (work chain Y, X from the base) and the tool on Z:
    XYZ, 2 (the workpiece axes from the workpiece to the base). A map without a measured range
    says so, and every node is the model's; an EA0Z of its own; no notes."""
    inp = make_input(tool_chain=("Y", "X", "Z"), work_chain=(), measured_range={}, notes={},
                     machine_name="Bridge", squareness={"EA0Z": -2e-7})
    text, records = isg_csv_text(inp)
    assert records == 7
    lines = text.split("\n")
    assert lines[0] == ("// volmap: Volumetric Compensation error parameters, ISG CSV, Bridge, "
                        "written 2026-12-22 09:05:07 UTC")
    assert lines[3] == "// Kinematic chain YXZ, 0 workpiece axes; map made for tool (reflector)"
    assert lines[8:13] == [
        "// measured range: not recorded in the map (made by an older volmap): every node is "
        "the model's value, beyond the measured range its extrapolation",
        "C0Y           B0Z           A0Z",
        "0.000000000   0.000000000   -0.000000200", *X_MODEL[:2]]
    assert lines[13:16] == X_MODEL[2:5]
    assert isg.chain_and_workpiece_axes(make_input(tool_chain=("X",), work_chain=("Z", "Y"))
                                        ) == ("YZX", 2)
    assert isg.chain_and_workpiece_axes(make_input(tool_chain=("Y", "Z"), work_chain=("X",))
                                        ) == ("XYZ", 1)


def test_a_measured_range_over_the_whole_travel_names_no_held_nodes() -> None:
    """A range that covers every node (to 1e-9 mm) holds none: the axis line names only the
    measured nodes, and the values are the components at the nodes."""
    inp = make_input(measured_range={"X": (5e-10, 200.0 - 5e-10)})
    lines = isg.extent_lines(inp)
    assert lines == ["measured range: X 5e-10..200 mm; beyond it: each component holds its "
                     "value at the measured edge (--extrapolation hold)",
                     "axis X nodes: measured 0..200 mm"]
    q, at = held_positions(inp, "X")
    np.testing.assert_array_equal(q, [0.0, 100.0, 200.0])
    np.testing.assert_allclose(at, [5e-10, 100.0, 200.0 - 5e-10], rtol=0, atol=0)
    assert isg.extent_lines(inp, "model")[1] == "axis X nodes: measured 0..200 mm"
    q, at = held_positions(make_input(), "X", "model")
    np.testing.assert_array_equal(at, q)
    q, at = held_positions(make_input(), "Z")  # no range on Z: the nodes themselves
    np.testing.assert_array_equal(at, [-100.0, -50.0, 0.0])


def test_a_node_half_a_millimetre_outside_is_held() -> None:
    """The range's tolerance is 1e-9 mm, not more: nodes 0.5 mm beyond it are held."""
    inp = make_input(measured_range={"X": (0.5, 199.5)})
    assert isg.extent_lines(inp)[1] == (
        "axis X nodes: measured 100; held 0, 200 mm (held: each component's value at X 0.5 or "
        "199.5 mm, the nearer)")


def test_the_stamp_of_a_nameless_machine_with_both_state_notes() -> None:
    """No machine name: "machine"; the override note, then the compensation and the thermal
    notes, each after "; "."""
    inp = make_input(machine_name="", notes={"thermal": "T", "compensation": "C",
                                             "override": "O"})
    assert isg._stamp(inp) == "machine, written 2026-12-22 09:05:07 UTC; O; C; T"
    assert isg._stamp(make_input(notes={"thermal": "T"})) == (
        "Mill ?7, written 2026-12-22 09:05:07 UTC; T")


@pytest.mark.parametrize("key", ["override", "compensation", "thermal"])
def test_a_note_beyond_ascii_is_written_with_question_marks(tmp_path, key) -> None:
    """A note naming a user's file (``--temperature 20``'s machine file, a ``--baseline``
    path) may hold any character: the three files are ASCII, each such character a '?' as in
    the machine name (was a UnicodeEncodeError from ``write_text``; session 10)."""
    note = "from maschine-gr\u00f6\u00dfe.toml's [thermal] \u00b1 1 K"
    write_isg(make_input(notes={key: note}), tmp_path)
    for name in ("volcomp.csv", "volcomp.lis"):
        first = (tmp_path / name).read_bytes().decode("ascii").split("\n")[0]
        assert first.endswith("; from maschine-gr??e.toml's [thermal] ? 1 K"), first


def test_held_nodes_on_both_sides_of_two_axes() -> None:
    """One line per axis of the range, in the axes' order X, Y, Z whatever the range's; runs
    of held nodes on both sides (``0..100, 400..500``)."""
    comps = {"EXX": [(0.0, 0.0), (500.0, 0.0)], "EZZ": [(-100.0, 0.0), (0.0, 0.0)]}
    inp = CompensationInput("m", {"X": (0.0, 500.0), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)},
                            {"X": 100.0, "Y": 100.0, "Z": 25.0}, ("X", "Y", "Z"), (),
                            make_input(comps).components, {}, lambda p, t: p,
                            measured_range={"Z": (-80.0, -20.0), "X": (150.0, 350.0)})
    assert isg.extent_lines(inp) == [
        "measured range: Z -80..-20, X 150..350 mm; beyond it: each component holds its value "
        "at the measured edge (--extrapolation hold)",
        "axis X nodes: measured 200..300; held 0..100, 400..500 mm (held: each component's "
        "value at X 150 or 350 mm, the nearer)",
        "axis Z nodes: measured -75..-25; held -100, 0 mm (held: each component's value at "
        "Z -80 or -20 mm, the nearer)"]


def test_the_sanity_limits_are_inclusive() -> None:
    """1 mm and 0.01 rad (volmap's limits; the ISG pages give none) are written; a hair
    beyond, refused with the value, the unit and the node."""
    ok = make_input({"EXX": [(0.0, -1.0), (200.0, 1.0)], "EBX": [(0.0, 0.01), (200.0, -0.01)]},
                    {"EC0Y": -0.01, "EB0Z": 0.01, "EA0Z": 0.01}, measured_range={})
    text, records = isg_csv_text(ok)
    assert records == 4
    assert "0.0000        -1.000000     0.010000000" in text.split("\n")
    assert "200.0000      1.000000      -0.010000000" in text.split("\n")
    cases = [
        ({"EXX": [(0.0, 0.0), (200.0, 1.000001)]}, {},
         "EXX: 1 mm at 200 mm is beyond 1 mm (units? a bad fit?)"),
        ({"EXX": [(0.0, -1.0000051)]}, {},
         "EXX: -1.00001 mm at 0 mm is beyond 1 mm (units? a bad fit?)"),
        ({"ECX": [(0.0, 0.0), (200.0, -0.0100002)]}, {},
         "ECX: -0.0100002 rad at 200 mm is beyond 0.01 rad (units? a bad fit?)"),
        ({"EZX": [(0.0, 0.5)]}, {"EB0Z": 0.0100003},
         "EB0Z: 0.0100003 rad is beyond 0.01 rad (units? a bad fit?)"),
        ({"EZX": [(0.0, 0.5)]}, {"EA0Z": -0.02},
         "EA0Z: -0.02 rad is beyond 0.01 rad (units? a bad fit?)"),
        ({"EZX": [(0.0, 0.5)]}, {"EC0Y": float("nan")}, "EC0Y: value nan is not finite"),
        ({"EZX": [(0.0, 0.5)]}, {"EB0Z": float("-inf")}, "EB0Z: value -inf is not finite"),
    ]
    for comps, square, message in cases:
        with pytest.raises(ExportError) as err:
            isg_csv_text(make_input(comps, square, measured_range={}))
        assert str(err.value) == message


def test_check_value_names_the_node_and_refuses_non_finite_values() -> None:
    """A component value that is not finite is named with its node (the sampled map, before
    any interpolation, or the interpolated value)."""
    with pytest.raises(ExportError) as err:
        isg_csv_text(make_input({"EXX": [(0.0, 0.0), (100.0, math.nan), (200.0, 0.0)]}))
    assert str(err.value) == "EXX: value nan at 100 mm is not finite"
    with pytest.raises(ExportError) as err:
        isg_csv_text(make_input({"EZZ": [(-100.0, 0.0), (0.0, -math.inf)]}))
    assert str(err.value) == "EZZ: value -inf at 0 mm is not finite"
    with pytest.raises(ExportError) as err:
        isg._check_value("EYZ", math.inf, -50.0)
    assert str(err.value) == "EYZ: value inf at -50 mm is not finite"
    isg._check_value("EAX", -0.01, None)
    isg._check_value("EB0Z", 0.01, 1.0)
    with pytest.raises(ExportError, match=r"^EC0Y: 0.011 rad at 3 mm is beyond 0.01 rad"):
        isg._check_value("EC0Y", 0.011, 3.0)


def test_a_component_sampled_over_less_than_the_nodes_is_refused() -> None:
    """The nodes (or the held positions) must lie within the component's samples (1e-9 of
    the largest |position| tolerated); a single sample is the value everywhere."""
    with pytest.raises(ExportError) as err:
        isg_csv_text(make_input({"EXX": [(0.0, 0.0), (50.0, 0.0), (100.0, 0.0)]},
                                measured_range={}))
    assert str(err.value) == "EXX: sampled over 0 … 100 mm, the table needs 0 … 200 mm"
    with pytest.raises(ExportError) as err:
        isg_csv_text(make_input({"EZZ": [(-90.0, 0.0), (0.0, 0.0)]}))
    assert str(err.value) == "EZZ: sampled over -90 … 0 mm, the table needs -100 … 0 mm"
    # held: X's nodes are taken at 50..150, inside samples over 40..160 (the only
    # component: 10-character columns)
    text, _ = isg_csv_text(make_input({"EXX": [(40.0, 0.0), (160.0, 0.0012)]}))
    assert text.split("\n")[-4:] == ["0.0000    0.000100", "100.0000  0.000600",
                                     "200.0000  0.001100", ""]
    # within 1e-9 × 200 mm of the last node
    at = np.array([0.0, 100.0, 200.0])
    inp = make_input({"EXX": [(1.9e-7, 0.1), (200.0 - 1.9e-7, 0.3)]})
    np.testing.assert_allclose(isg._sampled(inp, "EXX", at), [0.1, 0.2, 0.3], atol=1e-9)
    with pytest.raises(ExportError, match="sampled over"):
        isg._sampled(make_input({"EXX": [(0.0, 0.1), (200.0 - 2.1e-7, 0.3)]}), "EXX", at)
    with pytest.raises(ExportError, match="sampled over"):
        isg._sampled(make_input({"EXX": [(2.1e-7, 0.1), (200.0, 0.3)]}), "EXX", at)
    small = np.array([0.0, 0.5])  # below 1 mm the tolerance is 1e-9 mm
    np.testing.assert_allclose(isg._sampled(make_input({"EXX": [(9e-10, 0.0), (0.5, 1.0)]}),
                                            "EXX", small), [0.0, 1.0], atol=1e-8)
    with pytest.raises(ExportError, match="sampled over"):
        isg._sampled(make_input({"EXX": [(1.1e-9, 0.0), (0.5, 1.0)]}), "EXX", small)
    np.testing.assert_array_equal(isg._sampled(make_input(), "EYX", at), [-0.0005] * 3)


def test_refusals_write_nothing(tmp_path) -> None:
    """Every refusal names what is wrong; nothing is written (the folder not even made)."""
    out = tmp_path / "out"
    cases = [
        ({"axis_numbers": {"X": 1, "Y": 2}}, "axis_numbers: needs X, Y and Z, got ['X', 'Y']"),
        ({"axis_numbers": {"X": 1, "Y": 2, "Z": 3, "A": 4}},
         "axis_numbers: needs X, Y and Z, got ['A', 'X', 'Y', 'Z']"),
        ({"axis_numbers": {"X": 1, "Y": True, "Z": 3}},
         "axis_numbers.Y: a logical axis number 0 … 65535, not True"),
        ({"axis_numbers": {"X": 1, "Y": 2, "Z": 65536}},
         "axis_numbers.Z: a logical axis number 0 … 65535, not 65536"),
        ({"axis_numbers": {"X": -1, "Y": 2, "Z": 3}},
         "axis_numbers.X: a logical axis number 0 … 65535, not -1"),
        ({"axis_numbers": {"X": 1.0, "Y": 2, "Z": 3}},
         "axis_numbers.X: a logical axis number 0 … 65535, not 1.0"),
        ({"extrapolation": "linear"}, "extrapolation must be 'hold' or 'model', not 'linear'"),
        ({"max_records": 6}, "7 records, more than vol_comp[].max_records = 6"),
    ]
    for kw, message in cases:
        with pytest.raises(ExportError) as err:
            write_isg(make_input(), out, **kw)
        assert str(err.value) == message
        assert not out.exists()
    with pytest.raises(ExportError, match="EXX: value nan"):
        write_isg(make_input({"EXX": [(0.0, math.nan)]}), out)
    assert not out.exists()
    write_isg(make_input(), out, max_records=0 + 7)


# ------------------------------------------------------------------ reading, as the kernel does

#: A hand-written ISG CSV: comment rows, an empty row, position errors, two tables (X with
#: three records, Z with two), columns in an order of their own.
TEXT = """// a comment row
// another

Y0A  C0Y   A0Z      B0Z
0.5  1e-5  -2e-6    3e-6
#
// component errors of the X axis
X      EBX       EXX
0      0.0       0.0
100    1e-5      0.002
200    2e-5      0.002
   #
Z   EZZ    ECZ   EXZ
-100  0.001  4e-6  0.0
0     0.0    0.0   0.0
"""


def test_read_isg_csv_by_the_format_rules() -> None:
    """Comment and empty rows skipped, a ``#`` row (surrounding space allowed) breaks the file,
    the first row after it is the header; a block whose first column is an axis is a table
    with that axis as argument, otherwise position errors (every column kept)."""
    position, tables = read_isg_csv(TEXT)
    assert position == {"Y0A": 0.5, "C0Y": 1e-5, "A0Z": -2e-6, "B0Z": 3e-6}
    assert sorted(tables) == ["X", "Z"]
    q, cols = tables["X"]
    np.testing.assert_array_equal(q, [0.0, 100.0, 200.0])
    assert list(cols) == ["EBX", "EXX"]
    np.testing.assert_array_equal(cols["EBX"], [0.0, 1e-5, 2e-5])
    np.testing.assert_array_equal(cols["EXX"], [0.0, 0.002, 0.002])
    q, cols = tables["Z"]
    np.testing.assert_array_equal(q, [-100.0, 0.0])
    assert list(cols) == ["EZZ", "ECZ", "EXZ"]
    np.testing.assert_array_equal(cols["ECZ"], [4e-6, 0.0])


def test_what_is_written_reads_back_as_the_kernel_reads_it(tmp_path) -> None:
    """Round trip through the format's rules: the position errors and every column to the
    written decimals; one record per node."""
    write_isg(make_input(), tmp_path)
    position, tables = read_isg_csv((tmp_path / "volcomp.csv").read_text(encoding="ascii"))
    assert position == {"C0Y": 1.2e-5, "B0Z": -8e-6, "A0Z": 0.0}
    assert sorted(tables) == ["X", "Z"]
    np.testing.assert_array_equal(tables["X"][0], [0.0, 100.0, 200.0])
    np.testing.assert_allclose(tables["X"][1]["EBX"], [-1.5e-6, -3e-6, 3.5e-6], atol=1e-15)
    np.testing.assert_allclose(tables["Z"][1]["EAZ"], [2.5e-6, 1.25e-6, 0.0], atol=1e-15)


def test_kernel_error_is_the_kinematic_model_worked_by_hand() -> None:
    """DESIGN.md's model on :data:`TEXT` (tool chain Z, work chain Y, X; t = (10, -20, -150)):
    r_Z = t, r_Y = (0, y, z) + t, r_X = (x, y, z) + t; X a workpiece axis (its terms
    subtracted), Z a tool axis; the components linear between the records and the end record
    beyond the ends; Δx −= C0Y·y − B0Z·z, Δy −= A0Z·z (the Y0A column, an ISG parameter volmap
    does not write, ignored)."""
    inp = make_input()
    t = np.array([10.0, -20.0, -150.0])
    error = kernel_error(inp, TEXT)
    p = np.array([[50.0, 30.0, -25.0], [250.0, -40.0, -200.0], [200.0, 0.0, 0.0]])
    got = error(p, t)
    assert got.shape == (3, 3)
    for (x, y, z), e in zip(p, got, strict=True):
        exx = np.interp(x, [0, 100, 200], [0.0, 0.002, 0.002])
        ebx = np.interp(x, [0, 100, 200], [0.0, 1e-5, 2e-5])
        ezz = np.interp(z, [-100, 0], [0.001, 0.0])
        ecz = np.interp(z, [-100, 0], [4e-6, 0.0])
        rx = np.array([x, y, z]) + t
        # X (work): -(δ + ε × r) with δ = (EXX, 0, 0), ε = (0, EBX, 0)
        want = -np.array([exx + ebx * rx[2], 0.0, -ebx * rx[0]])
        # Z (tool): δ = (0, 0, EZZ), ε = (0, 0, ECZ), r = t
        want += np.array([-ecz * t[1], ecz * t[0], ezz])
        want += [-1e-5 * y + 3e-6 * z, 2e-6 * z, 0.0]
        np.testing.assert_allclose(e, want, rtol=1e-12, atol=1e-15)
    # one point as a flat (3,) array, a tool offset as a list
    np.testing.assert_allclose(error(p[0], list(t)), got[:1], rtol=1e-12, atol=1e-15)
    # positions given as integers are positions in mm all the same (not truncated errors)
    np.testing.assert_allclose(error(p.astype(int), t.astype(int)), got, rtol=1e-12,
                               atol=1e-15)


def test_kernel_error_of_a_bridge_machine_and_without_position_errors() -> None:
    """Bridge (base → Y → X → Z): all three tool axes added, r_Y = (x, 0, z) + t,
    r_X = (0, 0, z) + t; no position-error block: no squareness terms; a Y table."""
    text = ("X EYX EAX ECX\n0 0.001 1e-6 -2e-6\n100 0.001 1e-6 -2e-6\n#\n"
            "Y EXY EZY EAY EBY ECY\n0 0.002 -0.003 3e-6 -4e-6 5e-6\n100 0.002 -0.003 3e-6 "
            "-4e-6 5e-6\n")
    inp = make_input(tool_chain=("Y", "X", "Z"), work_chain=())
    t = np.array([1.0, 2.0, 3.0])
    x, y, z = 40.0, 70.0, -30.0
    got = kernel_error(inp, text)(np.array([[x, y, z]]), t)[0]
    ry, rx = np.array([x, 0.0, z]) + t, np.array([0.0, 0.0, z]) + t
    want = np.array([0.0, 0.001, 0.0]) + np.cross([1e-6, 0.0, -2e-6], rx)
    want += np.array([0.002, 0.0, -0.003]) + np.cross([3e-6, -4e-6, 5e-6], ry)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_the_record_format_is_the_documented_one(tmp_path) -> None:
    """Every record holds as many white-space separated plain decimals as its header names
    columns (no exponent, no minus zero); the header identifiers are ISG's names."""
    write_isg(make_input(), tmp_path)
    header = None
    for line in (tmp_path / "volcomp.csv").read_text(encoding="ascii").split("\n")[:-1]:
        if line.startswith("//"):
            continue
        if line == "#":
            header = None
            continue
        if header is None:
            header = line.split()
            assert all(re.fullmatch(r"[XYZ]|E[XYZABC][XYZ]|[ABC]0[XYZ]", h) for h in header)
            continue
        values = line.split()
        assert len(values) == len(header)
        assert all(re.fullmatch(r"-?\d+\.\d+", v) and not re.fullmatch(r"-0\.0+", v)
                   for v in values), line
