"""The volumetric grid writer's files character by character, from a hand-built map (fast).

reports/export/grid.py against the rules of docs/export-grid-isg.md written out here by hand:
nodes at the nearest whole number of equal steps of the spacing over each travel, ends included;
``correction = −error`` (mm) of the reflector with the map's tool offset; CSV ``# key: value``
lines (format, machine, units, sign, tool_offset, nodes, order, tool_chain, work_chain, written,
then the override and state notes), the header ``x,y,z,dx,dy,dz``, one row per node with x
slowest and z fastest, numbers in ``.12g``, LF line ends; JSON the same keys, ``axes``,
``shape`` [nx, ny, nz, 3] and ``correction[ix][iy][iz]``, compact, one line. The map's
volumetric error is a hand-written linear function whose every axis shows, so that a swapped
axis, order or sign changes the file. No subprocess, no simulator: each test well under a
CPU-second (mutation testing: docs/testing.md).
"""

from __future__ import annotations

import json
from datetime import UTC, datetime

import numpy as np
import pandas as pd
import pytest

from reports.export import grid
from reports.export.base import CompensationInput, ExportError
from reports.export.grid import build_grid, grid_axes, read_grid, write_grid

TRAVEL = {"X": (0.0, 2.0), "Y": (0.0, 1.0), "Z": (-1.0, 0.0)}
PITCH = {"X": 1.0, "Y": 1.0, "Z": 0.5}
T = (0.0, 0.0, -150.0)


def error(p, t):
    """The hand map's error (actual − nominal) at commanded p with tool offset t, mm."""
    x, y, z = p
    return (0.001 * x + 0.00001 * t[2], -0.002 * y, 0.004 * z + 0.003)


class Map:
    """``volumetric`` of the hand map, recording the positions and offsets asked for."""

    def __init__(self, value=None, shape=None):
        self.calls: list = []
        self.value, self.shape = value, shape

    def __call__(self, at, t):
        self.calls.append((np.array(at), np.array(t)))
        out = np.array([error(p, t) for p in at])
        if self.value is not None:
            out[self.value[0]] = self.value[1]
        return out if self.shape is None else np.zeros(self.shape)


def hand_input(vol=None, *, t=T, notes=None, measured=None, pitch=PITCH) -> CompensationInput:
    frame = pd.DataFrame(columns=["axis", "position", "component", "value", "u"])
    return CompensationInput("Hand  CMM 2-1-1", dict(TRAVEL), dict(pitch), ("Y", "X", "Z"), (),
                             frame, {}, vol or Map(), t, dict(notes or {}), measured)


@pytest.fixture
def clock(monkeypatch):
    """datetime.now(UTC) of the writer fixed at 2026-01-02T03:04:05Z (the 'written' key)."""
    asked = []

    class Fixed:
        @staticmethod
        def now(tz=None):
            asked.append(tz)
            return datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)

    monkeypatch.setattr(grid, "datetime", Fixed)
    return asked


def rows_by_hand(t=T) -> list[str]:
    """One CSV row per node, x slowest, z fastest, correction = −error."""
    out = []
    for x in (0.0, 1.0, 2.0):
        for y in (0.0, 1.0):
            for z in (-1.0, -0.5, 0.0):
                c = [-v for v in error((x, y, z), t)]
                out.append(",".join(format(v, ".12g") for v in (x, y, z, *c)))
    return out


HEAD = ("# format: volmap-grid 1\n"
        "# machine: Hand CMM 2-1-1\n"
        "# units: mm\n"
        "# sign: correction = -(actual - nominal); command nominal + correction\n"
        "# tool_offset: 0.0,0.0,-150.0\n"
        "# nodes: 3,2,3\n"
        "# order: x slowest, z fastest (correction[ix, iy, iz])\n"
        "# tool_chain: YXZ\n"
        "# work_chain: \n"
        "# written: 2026-01-02T03:04:05Z\n")


def test_the_csv_line_by_line(clock, tmp_path) -> None:
    """The metadata lines (the machine name's spaces collapsed), the header, 18 rows; the first
    rows written out by hand: at (0, 0, −1) the error is (−0.0015, 0, −0.001) mm."""
    vol = Map()
    files = write_grid(hand_input(vol), tmp_path / "a" / "b")
    assert files == [tmp_path / "a" / "b" / "grid.csv", tmp_path / "a" / "b" / "grid.json"]
    text = files[0].read_bytes().decode("utf-8")
    assert text == HEAD + "x,y,z,dx,dy,dz\n" + "".join(r + "\n" for r in rows_by_hand())
    lines = text.split("\n")
    assert lines[11:14] == ["0,0,-1,0.0015,0,0.001", "0,0,-0.5,0.0015,0,-0.001",
                            "0,0,0,0.0015,0,-0.003"]
    assert lines[-2] == "2,1,0,-0.0005,0.002,-0.003"
    assert clock == [UTC]
    # one call, every node, the map's tool offset; no measured range: nothing held
    (at, t), = vol.calls
    assert at.shape == (18, 3) and np.array_equal(t, T)
    assert np.array_equal(at, np.array([[float(v) for v in r.split(",")[:3]]
                                        for r in rows_by_hand()]))


def test_the_json_key_by_key(clock, tmp_path) -> None:
    """The same keys as the CSV, in this order, compact on one line; correction[ix][iy][iz]."""
    inp = hand_input(notes={"thermal": "at 20.0 C", "override": "undetermined  EBX written",
                            "compensation": "increment of table 3"})
    write_grid(inp, tmp_path)
    text = (tmp_path / "grid.json").read_bytes().decode("utf-8")
    assert text.endswith("}\n") and text.count("\n") == 1 and ", " not in text
    doc = json.loads(text)
    corr = [[[[-v for v in error((x, y, z), T)] for z in (-1.0, -0.5, 0.0)] for y in (0.0, 1.0)]
            for x in (0.0, 1.0, 2.0)]
    assert list(doc) == ["format", "version", "machine", "units", "sign", "tool_offset",
                         "tool_chain", "work_chain", "written", "override", "compensation",
                         "thermal", "axes", "shape", "correction"]
    assert doc == {
        "format": "volmap-grid", "version": 1, "machine": "Hand  CMM 2-1-1", "units": "mm",
        "sign": "correction = -(actual - nominal); command nominal + correction",
        "tool_offset": [0.0, 0.0, -150.0], "tool_chain": "YXZ", "work_chain": "",
        "written": "2026-01-02T03:04:05Z", "override": "undetermined  EBX written",
        "compensation": "increment of table 3", "thermal": "at 20.0 C",
        "axes": {"x": [0.0, 1.0, 2.0], "y": [0.0, 1.0], "z": [-1.0, -0.5, 0.0]},
        "shape": [3, 2, 3, 3], "correction": corr}
    csv_text = (tmp_path / "grid.csv").read_text(encoding="utf-8")
    assert csv_text.startswith(HEAD + "# override: undetermined EBX written\n"
                               "# compensation: increment of table 3\n"
                               "# thermal: at 20.0 C\nx,y,z,dx,dy,dz\n")


def test_beyond_the_measured_range_the_edge_value_is_held(clock, tmp_path) -> None:
    """hold: the map is asked at the node clipped to the measured box (an axis the range does
    not name keeps its travel); model: at the node itself; both state it in the files."""
    measured = {"X": (0.5, 1.5), "Z": (-0.75, -0.25)}
    vol = Map()
    write_grid(hand_input(vol, measured=measured), tmp_path / "h")
    (at, _), = vol.calls
    nodes = np.array([[float(v) for v in r.split(",")[:3]] for r in rows_by_hand()])
    assert np.array_equal(at, np.clip(nodes, [0.5, 0.0, -0.75], [1.5, 1.0, -0.25]))
    text = (tmp_path / "h" / "grid.csv").read_text(encoding="utf-8")
    assert text.split("\n")[10:12] == [
        "# measured_range: X 0.5..1.5; Z -0.75..-0.25",
        "# beyond_measured: edge value held (nearest point of the measured range)"]
    # node (0, 0, -1) holds the value at (0.5, 0, -0.75): error (0.0005 - 0.0015, 0, 0) mm
    assert [float(v) for v in text.split("\n")[13].split(",")] == pytest.approx(
        [0.0, 0.0, -1.0, 0.001, 0.0, 0.0], abs=1e-15)
    doc = json.loads((tmp_path / "h" / "grid.json").read_text(encoding="utf-8"))
    assert doc["measured_range"] == "X 0.5..1.5; Z -0.75..-0.25"
    assert list(doc)[9:11] == ["measured_range", "beyond_measured"]
    vol = Map()
    write_grid(hand_input(vol, measured=measured), tmp_path / "m", extrapolation="model")
    assert np.array_equal(vol.calls[0][0], nodes)
    assert (tmp_path / "m" / "grid.csv").read_text(encoding="utf-8").split("\n")[11] == (
        "# beyond_measured: the model's extrapolation")
    assert json.loads((tmp_path / "m" / "grid.json").read_text(encoding="utf-8"))[
        "beyond_measured"] == "the model's extrapolation"


def test_node_spacing(clock) -> None:
    """The nearest whole number of equal steps (at least one), ends included: one number for
    every axis or one per axis; numpy numbers and ints are numbers."""
    inp = hand_input()
    got = grid_axes(inp)
    assert [a.tolist() for a in got.values()] == [[0.0, 1.0, 2.0], [0.0, 1.0],
                                                   [-1.0, -0.5, 0.0]]
    assert list(got) == ["X", "Y", "Z"]
    got = grid_axes(inp, 0.8)   # 2.5 -> 2 steps (half to even), 1.25 -> 1
    assert [a.tolist() for a in got.values()] == [[0.0, 1.0, 2.0], [0.0, 1.0], [-1.0, 0.0]]
    got = grid_axes(inp, {"X": np.float32(0.5), "Y": 5, "Z": np.int64(1)})
    assert [a.tolist() for a in got.values()] == [[0.0, 0.5, 1.0, 1.5, 2.0], [0.0, 1.0],
                                                   [-1.0, 0.0]]
    got = grid_axes(inp, 0.7)   # 2.857 -> 3 steps
    assert got["X"].tolist() == pytest.approx([0.0, 2 / 3, 4 / 3, 2.0], abs=0)


@pytest.mark.parametrize("spacing, message", [
    ({"X": 1.0, "Z": 1.0}, "spacing: missing axis Y"),
    (True, "spacing X: must be a number of mm, not True"),
    ("1", "spacing X: must be a number of mm, not '1'"),
    ({"X": 1.0, "Y": None, "Z": 1.0}, "spacing Y: must be a number of mm, not None"),
    (0.0, "spacing X: must be a positive number of mm, not 0.0"),
    ({"X": 1.0, "Y": 1.0, "Z": -0.5}, "spacing Z: must be a positive number of mm, not -0.5"),
    (float("nan"), "spacing X: must be a positive number of mm, not nan"),
    (float("inf"), "spacing X: must be a positive number of mm, not inf"),
])
def test_bad_spacing_is_refused(clock, tmp_path, spacing, message) -> None:
    with pytest.raises(ExportError) as err:
        write_grid(hand_input(), tmp_path / "out", spacing)
    assert str(err.value) == message
    assert not (tmp_path / "out").exists()


def test_limits_nodes_and_correction_inclusive(clock, tmp_path) -> None:
    """18 nodes pass max_nodes=18, not 17; a component of exactly max_correction passes, one
    beyond it is refused naming the largest and its node."""
    write_grid(hand_input(), tmp_path / "ok", max_nodes=18, max_correction=0.003)
    with pytest.raises(ExportError) as err:
        write_grid(hand_input(), tmp_path / "a", max_nodes=17)
    assert str(err.value) == "grid of 3 x 2 x 3 = 18 nodes is more than 17: pass a coarser spacing"
    with pytest.raises(ExportError) as err:
        write_grid(hand_input(Map(value=(7, [0.0, -0.25, 0.0]))), tmp_path / "b",
                   max_correction=0.2)
    assert str(err.value) == ("volumetric error 0.25 mm at (1, 0, -0.5) mm is beyond volmap's "
                              "sanity limit of 0.2 mm (units? a bad fit?)")
    with pytest.raises(ExportError) as err:
        write_grid(hand_input(), tmp_path / "c", max_correction=0.0029999)
    assert str(err.value).startswith("volumetric error 0.003 mm at (0, 0, 0) mm is beyond")
    with pytest.raises(ExportError) as err:
        write_grid(hand_input(Map(value=(5, [0.0, np.nan, 0.0]))), tmp_path / "d")
    assert str(err.value) == "volumetric error at (0, 1, 0) mm is not finite"
    with pytest.raises(ExportError) as err:
        write_grid(hand_input(Map(value=(17, [np.inf, 0.0, 0.0]))), tmp_path / "e")
    assert str(err.value) == "volumetric error at (2, 1, 0) mm is not finite"
    with pytest.raises(ExportError) as err:
        write_grid(hand_input(Map(shape=(18, 2))), tmp_path / "f")
    assert str(err.value) == "volumetric() returned shape (18, 2), expected (18, 3)"
    with pytest.raises(ExportError) as err:
        write_grid(hand_input(t=(0.0, np.nan, 1.0)), tmp_path / "g")
    assert str(err.value) == "tool offset (0.0, nan, 1.0) is not finite"
    with pytest.raises(ExportError) as err:
        write_grid(hand_input(), tmp_path / "h", extrapolation="edge")
    assert str(err.value) == "extrapolation must be 'hold' or 'model', not 'edge'"
    assert not any((tmp_path / d).exists() for d in "abcdefgh")


def test_the_default_limits() -> None:
    """2 000 000 nodes and 1 mm (docs/export-grid-isg.md; the other writers' 1 mm)."""
    assert grid.MAX_NODES == 2_000_000 and grid.MAX_CORRECTION_MM == 1.0
    inp = hand_input(Map(value=(0, [1.0, -1.0, 0.0])))
    assert build_grid(inp).correction[0, 0, 0].tolist() == [-1.0, 1.0, -0.0]
    with pytest.raises(ExportError, match=r"^volumetric error 1\.00001 mm at \(0, 0, -1\) mm "):
        build_grid(hand_input(Map(value=(0, [0.0, -1.00001, 0.0]))))
    # a 0.001 mm grid of 2 x 1 x 1 mm would be 2001 x 1001 x 1001 nodes
    with pytest.raises(ExportError, match=r"^grid of 2001 x 1001 x 1001 = 2005004001 nodes is "
                                          r"more than 2000000: "):
        build_grid(hand_input(), 0.001)


def test_read_back_both_files(clock, tmp_path) -> None:
    """read_grid gives back the axes, corrections, tool offset, machine and metadata."""
    write_grid(hand_input(notes={"thermal": "at 20.0 C"}), tmp_path)
    for name in ("grid.csv", "grid.json"):
        g = read_grid(tmp_path / name)
        assert g.shape == (3, 2, 3) and g.x.tolist() == [0.0, 1.0, 2.0]
        assert g.z.tolist() == [-1.0, -0.5, 0.0] and g.y.tolist() == [0.0, 1.0]
        assert g.correction[2, 1, 0].tolist() == pytest.approx([-0.0005, 0.002, 0.001],
                                                                rel=1e-11)
        assert g.tool_offset == T and g.meta["thermal"] == "at 20.0 C"
        assert g.meta["units"] == "mm"
        assert g.nodes()[1].tolist() == [0.0, 0.0, -0.5]
    assert read_grid(tmp_path / "grid.csv").machine == "Hand CMM 2-1-1"
    assert read_grid(tmp_path / "grid.json").machine == "Hand  CMM 2-1-1"


GOOD_CSV = (HEAD + "x,y,z,dx,dy,dz\n" + "".join(r + "\n" for r in rows_by_hand()))


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace("volmap-grid 1", "other-grid 1"),
     "not a volmap-grid file (no '# format: volmap-grid …' line)"),
    (lambda s: s.replace("volmap-grid 1", "volmap-grid 2"),
     "'volmap-grid 2' (expected 'volmap-grid 1')"),
    (lambda s: s.replace("volmap-grid 1", "volmap-grid"),
     "'volmap-grid' (expected 'volmap-grid 1')"),
    (lambda s: s.replace("# units: mm", "# units: in"), "units 'in', expected 'mm'"),
    (lambda s: s.replace("# units: mm\n", ""), "units None, expected 'mm'"),
    (lambda s: s.replace("# sign: correction", "# sign: error"),
     "sign 'error = -(actual - nominal); command nominal + correction': expected corrections"),
    (lambda s: s.split("x,y,z")[0], "no header row"),
    (lambda s: s.replace("x,y,z,dx,dy,dz", "x,y,z,dx,dz"), "line 11: header lacks dy"),
    (lambda s: s.replace("x,y,z,dx,dy,dz", "x,z,dx"), "line 11: header lacks y, dy, dz"),
    (lambda s: s.replace("0,0,-0.5,0.0015,0,-0.001", "0,0,-0.5,0.0015,0"),
     "line 13: expected numbers in x, y, z, dx, dy, dz"),
    (lambda s: s.replace("0,0,-0.5,0.0015,0,-0.001", "0,0,-0.5,0.0015,a,-0.001"),
     "line 13: expected numbers in x, y, z, dx, dy, dz"),
    (lambda s: s.replace("0,0,-0.5,0.0015,0,-0.001", "0,0,-0.5,0.0015,nan,-0.001"),
     "line 13: value not finite"),
    (lambda s: s.replace("0,0,-0.5,0.0015,0,-0.001", "0,0,-0.5,inf,0,-0.001"),
     "line 13: value not finite"),
    (lambda s: s.split("x,y,z,dx,dy,dz\n")[0] + "x,y,z,dx,dy,dz\n\n", "no data rows"),
    (lambda s: s.replace("0,0,-0.5,0.0015,0,-0.001\n", ""),
     "17 rows do not form a complete 3 x 2 x 3 grid"),
    (lambda s: s.replace("0,0,-0.5,0.0015,0,-0.001", "5,0,-0.5,0.0015,0,-0.001"),
     "18 rows do not form a complete 4 x 2 x 3 grid"),
    (lambda s: s.replace("# tool_offset: 0.0,0.0,-150.0", "# tool_offset: 0,0"),
     "tool_offset '0,0' is not x,y,z"),
    (lambda s: s.replace("# tool_offset: 0.0,0.0,-150.0", "# tool_offset: 0,a,0"),
     "tool_offset '0,a,0' is not x,y,z"),
    (lambda s: s.replace("# tool_offset: 0.0,0.0,-150.0", "# tool_offset: 0,nan,0"),
     "tool_offset '0,nan,0' is not x,y,z"),
])
def test_reading_a_bad_csv(tmp_path, edit, message) -> None:
    """Each fault is one line naming the file (and, in the rows, the line number)."""
    path = tmp_path / "g.csv"
    path.write_text(edit(GOOD_CSV), encoding="utf-8")
    with pytest.raises(grid.GridFormatError) as err:
        read_grid(path)
    assert str(err.value) == f"{path}: {message}" or str(err.value) == f"{path}, {message}"


def test_reading_a_csv_leniently(tmp_path) -> None:
    """Blank lines among the metadata and the rows, columns in another order, a missing
    tool_offset (0, 0, 0) are read; a node twice (with another one missing) is refused."""
    lines = GOOD_CSV.split("\n")
    rows = [r.split(",") for r in lines[11:-1]]
    text = "\n".join([*lines[:4], "", "#", "# no colon here", *lines[5:10], "dz,dy,dx,z,y,x",
                      *(",".join(r[::-1]) for r in rows[:5]), "", " , ",
                      *(",".join(r[::-1]) for r in rows[5:])]) + "\n"
    path = tmp_path / "g.csv"
    path.write_text(text, encoding="utf-8")
    g = read_grid(path)
    assert g.tool_offset == (0.0, 0.0, 0.0) and g.meta["machine"] == "Hand CMM 2-1-1"
    assert "no colon here" not in g.meta and "" not in g.meta
    expected = np.array([[[[float(v) for v in r[3:]] for r in rows[6 * ix + 3 * iy:][:3]]
                          for iy in range(2)] for ix in range(3)])
    assert np.array_equal(g.correction, expected)
    twice = GOOD_CSV.replace("0,0,-0.5,0.0015,0,-0.001", "0,1,-0.5,0.0015,0,-0.001")
    path.write_text(twice, encoding="utf-8")
    with pytest.raises(grid.GridFormatError, match=r"g\.csv: a node appears twice$"):
        read_grid(path)


def _json(tmp_path, clock_doc=None, **change) -> str:
    doc = {"format": "volmap-grid", "version": 1, "machine": "m", "units": "mm",
           "sign": grid.SIGN, "tool_offset": [0.0, 0.0, 1.0],
           "axes": {"x": [0.0, 1.0], "y": [0.0], "z": [-1.0, 0.0]},
           "correction": [[[[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]], [[[0.7, 0.8, 0.9], [1, 2, 3]]]]}
    doc.update(change)
    return json.dumps({k: v for k, v in doc.items() if v is not None})


@pytest.mark.parametrize("change, message", [
    ({"format": "grid"}, "not a volmap-grid file (format key)"),
    ({"version": 2}, "volmap-grid version 2 (expected 1)"),
    ({"version": None}, "volmap-grid version None (expected 1)"),
    ({"units": "in"}, "units 'in', expected 'mm'"),
    ({"sign": None}, "sign None: expected corrections"),
    ({"axes": {"x": [0.0, 1.0], "y": [0.0]}}, "missing or malformed axes/correction ('z')"),
    ({"axes": {"x": [0.0, 0.0], "y": [0.0], "z": [-1.0, 0.0]}},
     "axis x must be finite and strictly increasing"),
    ({"axes": {"x": [0.0, 1.0], "y": [], "z": [-1.0, 0.0]}},
     "axis y must be finite and strictly increasing"),
    ({"axes": {"x": [0.0, 1.0], "y": [[0.0]], "z": [-1.0, 0.0]}},
     "axis y must be finite and strictly increasing"),
    ({"axes": {"x": [0.0, 1.0], "y": [0.0], "z": [0.0, -1.0]}},
     "axis z must be finite and strictly increasing"),
    ({"correction": [[[[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]]]},
     "correction has shape (1, 1, 2, 3), axes need (2, 1, 2, 3)"),
    ({"tool_offset": [0.0, 1.0]}, "correction or tool_offset not finite"),
    ({"tool_offset": [0.0, 1.0, float("inf")]}, "correction or tool_offset not finite"),
    ({"correction": [[[[0.1, 0.2, 0.3], [0.4, 0.5, float("nan")]]],
                     [[[0.7, 0.8, 0.9], [1, 2, 3]]]]}, "correction or tool_offset not finite"),
])
def test_reading_a_bad_json(tmp_path, change, message) -> None:
    path = tmp_path / "g.json"
    path.write_text(_json(tmp_path, **change), encoding="utf-8")
    with pytest.raises(grid.GridFormatError) as err:
        read_grid(path)
    assert str(err.value) == f"{path}: {message}"


def test_reading_json_and_what_is_not(tmp_path) -> None:
    """A JSON grid by its suffix or its first character; no tool_offset is (0, 0, 0); text
    that is not JSON names its line; an unreadable file is one line too."""
    path = tmp_path / "g.txt"
    path.write_text("\n  " + _json(tmp_path, tool_offset=None), encoding="utf-8")
    g = read_grid(path)
    assert g.tool_offset == (0.0, 0.0, 0.0) and g.machine == "m" and g.shape == (2, 1, 2)
    assert g.correction[1, 0, 1].tolist() == [1.0, 2.0, 3.0]
    assert g.meta == {"format": "volmap-grid", "version": "1", "machine": "m", "units": "mm",
                      "sign": grid.SIGN}
    path = tmp_path / "g.JSON"
    path.write_text("\n\n[1,", encoding="utf-8")
    with pytest.raises(grid.GridFormatError) as err:
        read_grid(path)
    assert str(err.value) == f"{path}, line 3: not valid JSON: Expecting value"
    path.write_text("[1]", encoding="utf-8")
    with pytest.raises(grid.GridFormatError, match=r"not a volmap-grid file \(format key\)$"):
        read_grid(path)
    with pytest.raises(grid.GridFormatError, match=r"^\S+nothing\.csv: cannot read: "):
        read_grid(tmp_path / "nothing.csv")
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(grid.GridFormatError, match=r"g\.JSON: cannot read: 'utf-8' codec"):
        read_grid(path)


def test_tool_offset_chains_and_small_numbers(clock, tmp_path) -> None:
    """The tool offset in its order, a work chain written as given, a correction below 1e-4
    in .12g's lower-case exponent form; build_grid's Grid carries the machine name; a map
    that answers with Python ints still gives float corrections (-0.0 for a zero error)."""
    frame = pd.DataFrame(columns=["axis", "position", "component", "value", "u"])
    ints = lambda at, t: [[0, 0, 0] for _ in at]  # noqa: E731
    inp = CompensationInput("m", dict(TRAVEL), dict(PITCH), ("Z",), ("Y", "X"), frame, {},
                            Map(value=(0, [-1.5e-13, 0.0, 0.0])), (1.5, -2, 3.25))
    write_grid(inp, tmp_path)
    lines = (tmp_path / "grid.csv").read_text(encoding="utf-8").split("\n")
    assert lines[4] == "# tool_offset: 1.5,-2.0,3.25" and lines[7:9] == [
        "# tool_chain: Z", "# work_chain: YX"]
    assert lines[11].startswith("0,0,-1,1.5e-13,")
    doc = json.loads((tmp_path / "grid.json").read_text(encoding="utf-8"))
    assert doc["tool_offset"] == [1.5, -2.0, 3.25] and doc["work_chain"] == "YX"
    assert build_grid(inp).machine == "m" and build_grid(inp).tool_offset == (1.5, -2.0, 3.25)
    inp = CompensationInput("m", dict(TRAVEL), dict(PITCH), ("Z",), ("Y", "X"), frame, {},
                            ints, (0, 0, 0))
    g = build_grid(inp)
    assert g.correction.dtype == np.float64 and str(g.correction[0, 0, 0, 0]) == "-0.0"


def test_read_back_what_a_writer_may_leave_out(tmp_path) -> None:
    """The written time (colons in the value) read whole; a key glued to '#'; no machine key
    reads ''; no format line is refused; JSON axes and corrections in ints read as floats."""
    text = GOOD_CSV.replace("# machine: Hand CMM 2-1-1\n", "#Xtra: 1\n")
    path = tmp_path / "g.csv"
    path.write_text(text, encoding="utf-8")
    g = read_grid(path)
    assert g.meta["written"] == "2026-01-02T03:04:05Z" and g.meta["Xtra"] == "1"
    assert g.machine == ""
    path.write_text(text.replace("# format: volmap-grid 1\n", ""), encoding="utf-8")
    with pytest.raises(grid.GridFormatError, match=r"not a volmap-grid file \(no "):
        read_grid(path)
    path = tmp_path / "g.json"
    path.write_text(_json(tmp_path, machine=None, axes={"x": [0, 1], "y": [0], "z": [-1, 0]},
                          correction=[[[[0, 0, 0], [1, 2, 3]]], [[[0, 0, 0], [4, 5, 6]]]]),
                    encoding="utf-8")
    g = read_grid(path)
    assert g.machine == "" and g.x.dtype == np.float64 and g.correction.dtype == np.float64
    assert g.z.dtype == np.float64 and g.correction[1, 0, 1].tolist() == [4.0, 5.0, 6.0]
