"""The HEIDENHAIN writer's files character by character, from hand-built tables (fast).

reports/export/heidenhain.py against the rules of docs/export-heidenhain.md, written out here by
hand: one ``<prefix><axis key>.COM`` per argument axis X, Y, Z (``BEGIN <NAME>.COM MM``; a header
line of column names ``NR``, ``AXISPOS``, then one per axis, left-aligned in 6 and 16 character
columns, keeping its trailing spaces; one row per compensation point with NR 0, 1, …, the
position and the ERROR (actual − nominal, mm) with an explicit sign and ``decimals`` decimals, a
zero written ``+0.0000``, the row's trailing spaces cut; ``[END]``), then the ``*.CMA`` (``BEGIN
<NAME>.CMA`` without a unit; ``NR``, one column per axis key, ``ACTIVE``; line 0 enters each
table in the column of its argument axis and is marked active with ``*``), ASCII with LF line
ends. The table values are hand-built :class:`AxisTable` s put in place of ``effective_tables``
(the values' own truth is tests/test_export_heidenhain.py's, against the simulator), so the
writer alone is under test: each test well under a CPU-second (mutation testing:
docs/testing.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from reports.export import heidenhain
from reports.export.base import ExportError
from reports.export.heidenhain import TNC4XX_REFUSAL, write_heidenhain
from reports.export.sinumerik import AxisTable

#: Hand-built tables: X 4 points, Y 3, Z 2 (error, mm), so that a table written under the wrong
#: axis shows. -0.00004 rounds to zero at 4 decimals and is written +0.0000, 1.0 is the default
#: plausibility limit itself.
POS = {"X": [0.0, 500.0, 1000.0, 1500.0], "Y": [0.0, 600.0, 1200.0], "Z": [-1000.0, 0.0]}
VAL = {
    ("X", "X"): [0.0, 0.0012, -0.00004, 0.0053],
    ("X", "Y"): [0.0, 0.0005, -0.0104, 1.0],
    ("X", "Z"): [0.0, -0.0004, 0.0, 0.00016],
    ("Y", "X"): [0.0, -0.0025, 0.0071],
    ("Y", "Y"): [0.0, 0.0003, -0.0002],
    ("Y", "Z"): [0.0, 0.01234, -0.1],
    ("Z", "X"): [0.0123, 0.0],
    ("Z", "Y"): [-0.5, 0.0],
    ("Z", "Z"): [-0.00006, 0.0],
}


def hand_tables(pos=None, val=None) -> list[AxisTable]:
    pos, val = pos or POS, val or VAL
    # in an order other than the writer's, so that it must sort them by axis itself
    return [AxisTable(i, o, np.array(pos[i], dtype=float), np.array(val[i, o], dtype=float),
                      (f"E{o}{i}",)) for i in "ZXY" for o in "YZX"]


INP = object()


class _Calls(list):
    """The recorded calls, and ``fake.tables``: keyword arguments of :func:`hand_tables`."""

    fake: object


@pytest.fixture
def calls(monkeypatch):
    """The arguments of every ``effective_tables`` call; the tables are :func:`hand_tables`."""
    seen = _Calls()

    def fake(inp, **kw):
        seen.append((inp, kw))
        return hand_tables(**fake.tables)

    fake.tables = {}
    monkeypatch.setattr(heidenhain, "effective_tables", fake)
    # the count of points is refused before the fit, from the tables' positions (0c001cb):
    # the same hand tables, their positions being what the fit keeps
    monkeypatch.setattr(heidenhain, "_line_tables",
                        lambda inp, squareness: (hand_tables(**fake.tables), []))
    seen.fake = fake
    return seen


H = "NR    AXISPOS         X               Y               Z               \n"
COM_X = ("BEGIN VOLMAP_X.COM MM\n" + H +
         "0     +0.0000         +0.0000         +0.0000         +0.0000\n"
         "1     +500.0000       +0.0012         +0.0005         -0.0004\n"
         "2     +1000.0000      +0.0000         -0.0104         +0.0000\n"
         "3     +1500.0000      +0.0053         +1.0000         +0.0002\n"
         "[END]\n")
COM_Y = ("BEGIN VOLMAP_Y.COM MM\n" + H +
         "0     +0.0000         +0.0000         +0.0000         +0.0000\n"
         "1     +600.0000       -0.0025         +0.0003         +0.0123\n"
         "2     +1200.0000      +0.0071         -0.0002         -0.1000\n"
         "[END]\n")
COM_Z = ("BEGIN VOLMAP_Z.COM MM\n" + H +
         "0     -1000.0000      +0.0123         -0.5000         -0.0001\n"
         "1     +0.0000         +0.0000         +0.0000         +0.0000\n"
         "[END]\n")
CMA = ("BEGIN CONFIG.CMA\n"
       "NR    X               Y               Z               ACTIVE  \n"
       "0     VOLMAP_X.COM    VOLMAP_Y.COM    VOLMAP_Z.COM    *\n"
       "[END]\n")


def test_the_default_files_character_by_character(calls, tmp_path) -> None:
    """The four files of the defaults, byte for byte (ASCII, LF), in the order returned; the
    map, squareness merged, least-squares tables held beyond the range go to the tables."""
    out = tmp_path / "new" / "dir"
    files = write_heidenhain(INP, out)
    assert files == [out / "VOLMAP_X.COM", out / "VOLMAP_Y.COM", out / "VOLMAP_Z.COM",
                     out / "CONFIG.CMA"]
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in files)
    for path, text in zip(files, (COM_X, COM_Y, COM_Z, CMA), strict=True):
        assert path.read_bytes() == text.encode("ascii"), path.name
    assert calls == [(INP, {"squareness": "merge", "tables": "lsq", "extrapolation": "hold",
                            "volume": None})]


def test_axis_keys_prefix_decimals_and_a_wider_cma(calls, tmp_path) -> None:
    """Axis keys name the columns and the files; a lower-case .cma name is written upper-case;
    2 decimals; *.CMA columns 2 wider than the longest table name when it is over 14; the
    options reach the tables unchanged."""
    names = {"x": "X1", "Y": "Y_LONG_KEY_14C", "z": "W"}
    files = write_heidenhain(INP, tmp_path, axis_names=names, prefix="M7_", decimals=2,
                             cma_name="machine.cma", squareness="none", tables="lines",
                             extrapolation="linear", volume="V", max_points=4,
                             max_total_points=9)
    assert [p.name for p in files] == ["M7_X1.COM", "M7_Y_LONG_KEY_14C.COM", "M7_W.COM",
                                       "MACHINE.CMA"]
    assert calls == [(INP, {"squareness": "none", "tables": "lines", "extrapolation": "linear",
                            "volume": "V"})]
    assert files[2].read_text(encoding="ascii") == (
        "BEGIN M7_W.COM MM\n"
        "NR    AXISPOS         X1              Y_LONG_KEY_14C  W               \n"
        "0     -1000.00        +0.01           -0.50           +0.00\n"
        "1     +0.00           +0.00           +0.00           +0.00\n"
        "[END]\n")
    assert files[3].read_text(encoding="ascii") == (
        "BEGIN MACHINE.CMA\n"
        "NR    X1                     Y_LONG_KEY_14C         W                      ACTIVE  \n"
        "0     M7_X1.COM              M7_Y_LONG_KEY_14C.COM  M7_W.COM               *\n"
        "[END]\n")


def test_nine_and_zero_decimals(calls, tmp_path) -> None:
    """decimals 0 and 9 are the ends of the accepted range; a position of -1e-10 mm at 9
    decimals is written +0.000000000 (no minus zero)."""
    calls.fake.tables = {"pos": {**POS, "Z": [-1000.0, -1e-10]}}
    write_heidenhain(INP, tmp_path / "9", decimals=9)
    lines = (tmp_path / "9" / "VOLMAP_Z.COM").read_text(encoding="ascii").split("\n")
    assert lines[2] == "0     -1000.000000000 +0.012300000    -0.500000000    -0.000060000"
    assert lines[3] == "1     +0.000000000    +0.000000000    +0.000000000    +0.000000000"
    write_heidenhain(INP, tmp_path / "0", decimals=0)
    lines = (tmp_path / "0" / "VOLMAP_X.COM").read_text(encoding="ascii").split("\n")
    assert lines[2:7] == ["0     +0              +0              +0              +0",
                          "1     +500            +0              +0              +0",
                          "2     +1000           +0              +0              +0",
                          "3     +1500           +0              +1              +0",
                          "[END]"]


def test_the_nr_column_widens_past_9999_points(calls, tmp_path) -> None:
    """NR is 6 characters wide up to 9999 points (NR 9998) and len(str(n)) + 2 beyond."""
    for n, width in ((9999, 6), (10000, 7)):
        q = list(np.arange(n, dtype=float))
        calls.fake.tables = {"pos": {**POS, "X": q},
                             "val": {**VAL, **{("X", o): [0.0] * n for o in "XYZ"}}}
        write_heidenhain(INP, tmp_path / str(n), max_points=n)
        lines = (tmp_path / str(n) / "VOLMAP_X.COM").read_text(encoding="ascii").split("\n")
        assert lines[1] == "NR".ljust(width) + H[6:-1]
        assert lines[-3] == f"{n - 1}".ljust(width) + f"+{n - 1}.0000".ljust(16) + (
            "+0.0000         " * 3).rstrip()
        assert len(lines) == n + 4


def test_points_per_table_and_in_total(calls, tmp_path) -> None:
    """max_points and max_total_points (4 + 3 + 2 = 9 here) are inclusive; one more refused,
    naming the table, its travel and pitch, and the pitch that would fit."""
    write_heidenhain(INP, tmp_path / "ok", max_points=4, max_total_points=9)
    with pytest.raises(ExportError) as err:
        write_heidenhain(INP, tmp_path / "a", max_points=3)
    assert str(err.value) == (
        "VOLMAP_X.COM (X = F(X), Y = F(X), Z = F(X)): 4 compensation points (travel 0..1500 mm "
        "at pitch 500 mm) exceed the 3 allowed per table; use a pitch of at least 750 mm")
    calls.fake.tables = {"pos": {**POS, "X": [0.0, 1500.0]},
                         "val": {**VAL, **{("X", o): [0.0, 0.0] for o in "XYZ"}}}
    with pytest.raises(ExportError) as err:
        write_heidenhain(INP, tmp_path / "b", max_points=2, axis_names={"Y": "Q"})
    assert str(err.value) == (
        "VOLMAP_Q.COM (Q = F(Q), X = F(Q), Z = F(Q)): 3 compensation points (travel 0..1200 mm "
        "at pitch 600 mm) exceed the 2 allowed per table; use a pitch of at least 1200 mm")
    calls.fake.tables = {}
    with pytest.raises(ExportError) as err:
        write_heidenhain(INP, tmp_path / "c", max_total_points=8, cma_name="c.cma")
    assert str(err.value) == ("the tables of c.cma hold 9 compensation points, beyond the 8 "
                              "allowed in total")
    assert not any((tmp_path / d).exists() for d in "abc")


def test_values_at_and_beyond_the_limit(calls, tmp_path) -> None:
    """|value| = max_abs_value is written, beyond it or not finite is refused naming the file,
    the column (its axis key) and the point; nothing is written."""
    write_heidenhain(INP, tmp_path / "ok", max_abs_value=1)
    with pytest.raises(ExportError) as err:
        write_heidenhain(INP, tmp_path / "a", max_abs_value=0.5, axis_names={"Y": "V"})
    assert str(err.value) == ("VOLMAP_X.COM column V: value +1.000000 mm at point N=3 (X = 1500 "
                              "mm) is beyond ±0.5 mm (volmap's plausibility limit)")
    zero = {k: [0.0] * len(POS[k[0]]) for k in VAL}
    calls.fake.tables = {"val": {**zero, ("Y", "Z"): [0.0, 0.0, 0.10001]}}
    with pytest.raises(ExportError) as err:
        write_heidenhain(INP, tmp_path / "b", max_abs_value=0.1, axis_names={"Y": "V"})
    assert str(err.value) == ("VOLMAP_V.COM column Z: value +0.100010 mm at point N=2 (Y = 1200 "
                              "mm) is beyond ±0.1 mm (volmap's plausibility limit)")
    calls.fake.tables = {"val": {**VAL, ("Z", "X"): [0.0, np.nan]}}
    with pytest.raises(ExportError, match=r"^VOLMAP_Z.COM column X: point N=1 \(Z = 0 mm\) is "
                                          r"not a finite number$"):
        write_heidenhain(INP, tmp_path / "c")
    assert not any((tmp_path / d).exists() for d in "abc")


@pytest.mark.parametrize("positions, decimals", [
    ([0.0, 0.00004, 1000.0, 1500.0], 4),   # 0 and 0.00004 are both +0.0000
    ([0.0, 0.5, 1000.0, 1500.0], 0),       # +0 and +0 (0.5 rounds to even)
    ([0.0, 1000.0, 500.0, 1500.0], 4),     # distinct but not increasing
])
def test_positions_must_increase_as_written(calls, tmp_path, positions, decimals) -> None:
    calls.fake.tables = {"pos": {**POS, "X": positions}}
    with pytest.raises(ExportError) as err:
        write_heidenhain(INP, tmp_path / "a", decimals=decimals)
    assert str(err.value) == ("VOLMAP_X.COM (X = F(X), Y = F(X), Z = F(X)): the positions are "
                              f"not strictly increasing at {decimals} decimals")
    assert not (tmp_path / "a").exists()


def test_a_cell_wider_than_its_column(calls, tmp_path) -> None:
    """A 15-character value fits a 16-character column; a 16-character one is refused."""
    calls.fake.tables = {"pos": {**POS, "Z": [-99999.9, 0.0]}}
    write_heidenhain(INP, tmp_path / "ok", decimals=8)
    line = (tmp_path / "ok" / "VOLMAP_Z.COM").read_text(encoding="ascii").split("\n")[2]
    assert line.startswith("0     -99999.90000000 +0.01230000")
    with pytest.raises(ExportError) as err:
        write_heidenhain(INP, tmp_path / "a", decimals=9)
    assert str(err.value) == ("table cell '-99999.900000000' does not fit its column "
                              "(15 chars)")
    assert not (tmp_path / "a").exists()


def test_the_longest_axis_key_and_names_accepted(calls, tmp_path) -> None:
    """An axis key of 14 characters (the column less 2) is accepted, as are keys with digits and
    _ after the first capital, an empty prefix, and mapping an axis to itself."""
    write_heidenhain(INP, tmp_path, axis_names={"X": "ABCDEFGHIJKLM1", "Y": "Y", "Z": "Z_2"},
                     prefix="")
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "ABCDEFGHIJKLM1.COM", "CONFIG.CMA", "Y.COM", "Z_2.COM"]


TOO = "is not an axis key of CfgAxes/axisList (capital letter, then letters, digits, _)"


@pytest.mark.parametrize("kw, message", [
    ({"generation": "tnc4xx"}, TNC4XX_REFUSAL),
    ({"generation": "TNC640"}, "generation must be 'tnc640' or 'tnc4xx', not 'TNC640'"),
    ({"axis_names": {"A": "A"}}, "axis_names: 'A' is not one of X, Y, Z"),
    ({"axis_names": {"X": "ABCDEFGHIJKLMN1"}}, f"axis_names: 'ABCDEFGHIJKLMN1' for X {TOO}"),
    ({"axis_names": {"y": "y1"}}, f"axis_names: 'y1' for Y {TOO}"),
    ({"axis_names": {"Z": "1Z"}}, f"axis_names: '1Z' for Z {TOO}"),
    ({"axis_names": {"Z": "Z-1"}}, f"axis_names: 'Z-1' for Z {TOO}"),
    ({"axis_names": {"Z": "Z\n"}}, f"axis_names: 'Z\\n' for Z {TOO}"),
    ({"axis_names": {"Z": 5}}, f"axis_names: 5 for Z {TOO}"),
    ({"axis_names": {"Z": "X"}},
     "axis_names: the axis keys {'X': 'X', 'Y': 'Y', 'Z': 'X'} are not distinct"),
    ({"axis_names": {"Y": "NR"}}, "axis_names: NR, AXISPOS and ACTIVE are table columns, "
                                  "not axis keys"),
    ({"axis_names": {"Y": "AXISPOS"}}, "axis_names: NR, AXISPOS and ACTIVE are table columns, "
                                       "not axis keys"),
    ({"axis_names": {"Z": "ACTIVE"}}, "axis_names: NR, AXISPOS and ACTIVE are table columns, "
                                      "not axis keys"),
    ({"squareness": "separate"},
     "squareness must be 'merge' or 'none' for HEIDENHAIN, not 'separate'"),
    ({"max_points": 1}, "max_points must be an integer of at least 2, not 1"),
    ({"max_points": True}, "max_points must be an integer of at least 2, not True"),
    ({"max_points": 256.0}, "max_points must be an integer of at least 2, not 256.0"),
    ({"max_total_points": True}, "max_total_points must be an integer, not True"),
    ({"max_total_points": 9.0}, "max_total_points must be an integer, not 9.0"),
    ({"decimals": -1}, "decimals must be an integer 0..9, not -1"),
    ({"decimals": 10}, "decimals must be an integer 0..9, not 10"),
    ({"decimals": True}, "decimals must be an integer 0..9, not True"),
    ({"decimals": 4.0}, "decimals must be an integer 0..9, not 4.0"),
    ({"max_abs_value": 0}, "max_abs_value must be a positive number (mm), not 0"),
    ({"max_abs_value": -1.0}, "max_abs_value must be a positive number (mm), not -1.0"),
    ({"max_abs_value": float("inf")}, "max_abs_value must be a positive number (mm), not inf"),
    ({"max_abs_value": float("nan")}, "max_abs_value must be a positive number (mm), not nan"),
    ({"max_abs_value": "1"}, "max_abs_value must be a positive number (mm), not '1'"),
    ({"prefix": "volmap_"}, "prefix 'volmap_': use capital letters, digits and _ only"),
    ({"prefix": "A-"}, "prefix 'A-': use capital letters, digits and _ only"),
    ({"prefix": "A\n"}, "prefix 'A\\n': use capital letters, digits and _ only"),
    ({"cma_name": "CONFIG.COM"}, "cma_name 'CONFIG.COM' must be a file name ending in .cma"),
    ({"cma_name": ".cma"}, "cma_name '.cma' must be a file name ending in .cma"),
    ({"cma_name": "A B.CMA"}, "cma_name 'A B.CMA' must be a file name ending in .cma"),
    ({"cma_name": "CONFIG.CMA\n"}, "cma_name 'CONFIG.CMA\\n' must be a file name ending in .cma"),
    ({"cma_name": "CONFIG.CMA.X"}, "cma_name 'CONFIG.CMA.X' must be a file name ending in .cma"),
])
def test_refusals_name_the_option_and_write_nothing(calls, tmp_path, kw, message) -> None:
    """Each bad option is one line naming it and its value; nothing is written, and the tables
    are not asked for."""
    with pytest.raises(ExportError) as err:
        write_heidenhain(INP, tmp_path / "out", **kw)
    assert str(err.value) == message
    assert not (tmp_path / "out").exists() and calls == []


def test_the_default_limits(calls, tmp_path) -> None:
    """256 points per table and 1 mm by default (docs/export-heidenhain.md, "Limits"); the
    refusal of too many points states the pitch over a travel that does not start at 0, and the
    total names the *.CMA as written."""
    calls.fake.tables = {"pos": {**POS, "Z": list(np.linspace(-1000.0, 0.0, 256))},
                         "val": {**VAL, **{("Z", o): [0.0] * 256 for o in "XYZ"}}}
    write_heidenhain(INP, tmp_path / "ok")
    calls.fake.tables = {"pos": {**POS, "Z": list(np.linspace(-1000.0, 0.0, 257))},
                         "val": {**VAL, **{("Z", o): [0.0] * 257 for o in "XYZ"}}}
    with pytest.raises(ExportError) as err:
        write_heidenhain(INP, tmp_path / "a")
    assert str(err.value) == (
        "VOLMAP_Z.COM (Z = F(Z), X = F(Z), Y = F(Z)): 257 compensation points (travel "
        "-1000..0 mm at pitch 3.90625 mm) exceed the 256 allowed per table; use a pitch of at "
        "least 3.92157 mm")
    calls.fake.tables = {"val": {**VAL, ("Y", "Y"): [0.0, -1.00001, 0.0]}}
    with pytest.raises(ExportError, match=r"^VOLMAP_Y.COM column Y: value -1.000010 mm at point "
                                          r"N=1 \(Y = 600 mm\) is beyond ±1 mm "):
        write_heidenhain(INP, tmp_path / "b")
    calls.fake.tables = {}
    with pytest.raises(ExportError, match=r"^the tables of CONFIG.CMA hold 9 compensation "):
        write_heidenhain(INP, tmp_path / "c", max_total_points=8)
    assert not any((tmp_path / d).exists() for d in "abc")


def real_input(squareness=None):
    """A map of travel X 0..1500 at pitch 5 (301 points), Y 0..1200 and Z −1000..0 at 100
    (13, 11), every component given at the travel's two ends (interpolated onto the points)."""
    import pandas as pd

    from reports.export.base import CompensationInput

    travel = {"X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-1000.0, 0.0)}
    rows = [(n[2], q, n, 0.0, 0.0) for n in ("EXX", "EYY", "EZZ", "EYX", "EZX", "EXY", "EZY",
                                             "EXZ", "EYZ") for q in travel[n[2]]]
    frame = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])
    return CompensationInput("m", travel, {"X": 5.0, "Y": 100.0, "Z": 100.0}, ("X", "Y", "Z"),
                             (), frame, dict(squareness or {}), lambda p, t: np.zeros_like(p))


@pytest.mark.parametrize("squareness", ["merge", "none"])
def test_the_point_count_of_a_map_is_refused_before_the_fit(monkeypatch, tmp_path,
                                                            squareness) -> None:
    """The count comes from the map's own positions (travel at the pitch: 301, 13, 11), not
    from fitted tables: refused with the pitch that fits before any table is fitted, for
    either squareness; 325 in total against a limit of 324 likewise. A non-finite squareness
    angle is refused before the fit when it is merged, and unused (the count passes) when it
    is left out."""
    fitted = []
    monkeypatch.setattr(heidenhain, "effective_tables",
                        lambda inp, **kw: fitted.append(kw) or hand_tables())
    inp = real_input()
    with pytest.raises(ExportError) as err:
        write_heidenhain(inp, tmp_path / "a", max_points=300, squareness=squareness)
    assert str(err.value) == (
        "VOLMAP_X.COM (X = F(X), Y = F(X), Z = F(X)): 301 compensation points (travel 0..1500 mm "
        "at pitch 5 mm) exceed the 300 allowed per table; use a pitch of at least 5.01672 mm")
    with pytest.raises(ExportError) as err:
        write_heidenhain(inp, tmp_path / "b", max_points=301, max_total_points=324,
                         squareness=squareness)
    assert str(err.value) == ("the tables of CONFIG.CMA hold 325 compensation points, beyond "
                              "the 324 allowed in total")
    assert fitted == [] and not any((tmp_path / d).exists() for d in "ab")
    bad = real_input({"EC0Y": float("nan")})
    if squareness == "merge":
        with pytest.raises(ExportError) as err:
            write_heidenhain(bad, tmp_path / "c", max_points=301, squareness=squareness)
        assert str(err.value) == "squareness EC0Y is not a finite number"
        assert fitted == []
    else:
        write_heidenhain(bad, tmp_path / "c", max_points=301, max_total_points=325,
                         squareness=squareness)
        assert fitted == [{"squareness": "none", "tables": "lsq", "extrapolation": "hold",
                           "volume": None}]
