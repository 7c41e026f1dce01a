"""What ``volmap export`` states (reports/export/stated.py), from hand-built maps and tables
(fast).

The warnings word for word (a reference position outside the measured range; FANUC's and the
pinned SINUMERIK tables' zero outside it; tables not zero at the reference position, docs/
export-sinumerik.md "Loading": K3 recommends zero at the reference point), what the ISG error
list leaves as the kernel evaluates it (a map the list holds exactly: nothing; with the
opposite sign twice the error), and how :func:`stated` puts each format's plan together: the
one-node test's move (LinuxCNC: the trim less half the backlash the INI's BACKLASH applies
again when the COMP_FILE is removed; FANUC: the compensation the control adds), the sign
warning with what the opposite sign leaves. The fits and plans of the other modules are
replaced by hand-built ones where they are not the subject. Each test well under a CPU-second
(mutation testing: docs/testing.md).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from reports.export.base import CompensationInput, ExportError
from reports.export.stated import (
    ExportWarning,
    reference_value_warnings,
    reference_warnings,
    stated,
    stated_isg,
)
from reports.export.tables import TableFit, before_tables

TRAVEL = {"X": (0.0, 200.0), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)}
RANGE = {"X": (50.0, 150.0), "Y": (0.0, 100.0), "Z": (-80.0, -20.0)}


def make_input(volumetric=None, reference=None, measured_range=None, components=None,
               tool_chain=("Y", "X", "Z"), squareness=None, tool_offset=(0.0, 0.0, 0.0)
               ) -> CompensationInput:
    rows = [(n[2], q, n, v, 0.0) for n, pts in (components or {}).items() for q, v in pts]
    frame = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])
    work = tuple(a for a in "XYZ" if a not in tool_chain)
    return CompensationInput("m", dict(TRAVEL), {"X": 100.0, "Y": 50.0, "Z": 50.0}, tool_chain,
                             work, frame, dict(squareness or {}),
                             volumetric or (lambda p, t: np.zeros_like(p)), tool_offset,
                             measured_range=measured_range, reference=reference)


def test_export_warning_is_its_text() -> None:
    w = ExportWarning("warning: all", "gist")
    assert str(w) == "warning: all" and w.short == "gist"


def test_reference_warnings_word_for_word() -> None:
    """The map's reference outside the measured range on X and Z (Y inside, to 1e-9 mm);
    FANUC's reference outside on Y; the SINUMERIK pin outside on Z only (X not pinned)."""
    inp = make_input(reference={"X": 10.0, "Y": 100.0 + 5e-10, "Z": 0.0},
                     measured_range=RANGE)
    got = reference_warnings(inp, "sinumerik", fanuc_reference={"X": 60.0, "Y": 100.5,
                                                                "Z": -50.0},
                             pinned_at={"Y": 100.0, "Z": -81.0})
    assert [w.text for w in got] == [
        "warning: the map is zero at its reference position X = 10 mm (measured 50..150 mm), "
        "Z = 0 mm (measured -80..-20 mm), outside the measured range: the map extrapolates "
        "there, so the --format sinumerik tables are relative to an extrapolated zero on X, Z; "
        "measure a range that includes the reference position, or put the machine file's "
        "[kinematics] reference inside the measured range and map again",
        "warning: FANUC's compensation is zero at its reference position Y = 100.5 mm "
        "(measured 0..100 mm), outside the measured range: between the measured edge and "
        "there the tables go from their value at the edge to 0 ('to zero' nodes), on travel "
        "the map does not measure (or, fitted over a volume that reaches it, to the model's "
        "extrapolation); give the machine's reference position "
        "(--set reference_position=X=...,Y=...,Z=...) and measure a range that includes it",
        "warning: the SINUMERIK tables are pinned to zero at the reference points Z = -81 mm "
        "(measured -80..-20 mm), outside the measured range: between the measured edge and "
        "there the tables go from their value at the edge to 0 ('to zero' nodes), on travel "
        "the map does not measure; measure a range that includes the reference points"]
    assert [w.short for w in got] == [
        "the map's reference position lies outside the measured range: X 10 (measured "
        "50..150), Z 0 (measured -80..-20) mm",
        "FANUC's zero, its reference position, lies outside the measured range: Y 100.5 "
        "(measured 0..100) mm",
        "pinned to zero at reference points outside the measured range: Z -81 (measured "
        "-80..-20) mm"]


def test_reference_warnings_none_when_inside_or_unknown() -> None:
    inside = {"X": 50.0 - 5e-10, "Y": 0.0, "Z": -20.0 + 5e-10}
    inp = make_input(reference=inside, measured_range=RANGE)
    assert reference_warnings(inp, "heidenhain", fanuc_reference=inside,
                              pinned_at=inside) == []
    assert reference_warnings(make_input(reference={"X": 500.0}), "fanuc",
                              fanuc_reference={"X": 500.0, "Y": 0, "Z": 0}) == []
    # the map's reference on an axis the range does not give, and none at all
    part = make_input(reference={"X": 500.0}, measured_range={"Y": (0.0, 1.0)})
    assert reference_warnings(part, "linuxcnc") == []
    w = reference_warnings(make_input(reference={"Y": 2.0}, measured_range={"Y": (0.0, 1.0)}),
                           "linuxcnc", fanuc_reference={"X": 1e6, "Y": 0.5, "Z": 0.0})
    assert len(w) == 1 and "--format linuxcnc tables" in w[0].text and "on Y;" in w[0].text
    w = reference_warnings(make_input(reference={"Y": -2e-9}, measured_range={"Y": (0.0, 1.0)}),
                           "fanuc")
    assert w[0].short == ("the map's reference position lies outside the measured range: "
                          "Y -2e-09 (measured 0..1) mm")


def fit(tables, method="lsq", **kw) -> TableFit:
    positions = {"X": np.array([0.0, 100.0, 200.0]), "Y": np.array([0.0, 50.0, 100.0]),
                 "Z": np.array([-100.0, -50.0, 0.0])}
    return TableFit({k: np.asarray(v, float) for k, v in tables.items()}, positions,
                    {a: np.array(["measured"] * 3) for a in "XYZ"}, dict(TRAVEL),
                    (0.0, 0.0, 0.0), method, "cross", "hold", 0.004, 0.009,
                    kw.pop("rms_after", 0.001), kw.pop("max_after", 0.002), **kw)


OWN = {("X", "X"): [0.0015, 0.0, 0.0], ("Y", "Y"): [0.0, 0.0, -0.0004],
       ("Z", "Z"): [0.0, 0.0002, 0.0]}


def test_reference_value_warning_of_own_and_cross_tables() -> None:
    """At the map's reference (X 0; Y 500 clipped to 100; Z not given: 0): X's own table
    +1.50 µm, Y's −0.40, Z's 0; with a Y → X table (−0.5 µm at Y 100) the sum on X +1.00."""
    inp = make_input(reference={"X": 0.0, "Y": 500.0})
    tabs = {**OWN, ("Y", "X"): [0.0, 0.0, -0.0005]}
    (w,) = reference_value_warnings(inp, fit(tabs), "sinumerik")
    assert w.text == (
        "warning: the leadscrew (MSEC) tables are not zero at the map's reference position "
        "(X 0, Y 100, Z 0 mm): X +1.50, Y -0.40, Z +0.00 um (all tables acting on the axis, "
        "the cross tables at the reference too: X +1.00, Y -0.40, Z +0.00 um); a control "
        "that activates the compensation once an axis is referenced steps the axis by that "
        "much there (SINUMERIK K3 recommends zero at the reference point): with the map's "
        "reference at the axes' reference points, the least-squares tables hold the error "
        "over the measured range, not zero at the reference; --tables lines --extrapolation "
        "model writes the components, zero there; --set reference_point=X=...,Y=...,Z=... "
        "pins the SINUMERIK tables to zero there (docs/export-tables.md)")
    assert w.short == ("not zero at the reference position (X 0, Y 100, Z 0 mm): X +1.50, "
                       "Y -0.40, Z +0.00 um")


def test_reference_value_warning_of_the_other_formats_and_the_limit() -> None:
    """HEIDENHAIN's own columns, any other format's positioning tables; no cross table: no
    sum; the lines method: no hint; the reference clipped from below (X −5 → 0, Z −300 →
    −100); ``at`` checks at the pinned points instead; at or below the limit: nothing."""
    inp = make_input(reference={"X": -5.0, "Y": 50.0, "Z": -300.0})
    tabs = {("X", "X"): [0.0011, 0.0, 0.0], ("Y", "Y"): [0.0, 0.0, 0.0],
            ("Z", "Z"): [0.0, 0.0, 0.0]}
    (w,) = reference_value_warnings(inp, fit(tabs, "lines"), "heidenhain")
    assert w.text.startswith(
        "warning: the tables of each axis's own column are not zero at the map's reference "
        "position (X 0, Y 50, Z -100 mm): X +1.10, Y +0.00, Z +0.00 um; a control")
    assert "--tables lines" not in w.text and "(all tables" not in w.text
    (w,) = reference_value_warnings(inp, fit(tabs), "fanuc")
    assert w.text.startswith("warning: the positioning tables are not zero at the map's "
                             "reference position")
    assert "--tables lines --extrapolation model writes the components" in w.text
    assert reference_value_warnings(inp, fit(tabs), "fanuc", limit=0.0011) == []
    assert reference_value_warnings(inp, fit(tabs), "fanuc", limit=0.00109) != []
    assert reference_value_warnings(make_input(), fit(tabs), "fanuc") != []  # X 0: 1.1 µm
    # at the pinned points (X 100 given; Y, Z from the map's reference): nothing there
    assert reference_value_warnings(inp, fit(tabs), "sinumerik", at={"X": 100.0}) == []
    (w,) = reference_value_warnings(inp, fit(tabs), "sinumerik", at={"Y": 50.0})
    assert w.text.startswith("warning: the leadscrew (MSEC) tables are not zero at the "
                             "reference points (X 0, Y 50, Z -100 mm): X +1.10")
    # a cross table alone beyond the limit: the sum counts
    cross = {**{k: [0.0] * 3 for k in OWN}, ("Z", "Y"): [0.0, 0.0, 0.0012]}
    (w,) = reference_value_warnings(make_input(), fit(cross), "heidenhain")
    assert "X +0.00, Y +0.00, Z +0.00 um (all tables acting on the axis, the cross tables at " \
           "the reference too: X +0.00, Y +1.20, Z +0.00 um)" in w.text
    assert reference_value_warnings(make_input(), fit(cross), "heidenhain", limit=0.0012) == []


def test_stated_isg_of_a_list_that_holds_the_map_exactly() -> None:
    """EXX = 1e-5·x on a tool-chain X, the modelled error (1e-5·x, 0, 0): the kernel's GRID
    interpolation holds it exactly, so nothing is left; with the opposite sign 2e (max 2 ×
    2 µm at X 200 over the whole travel: no measured range)."""
    comps = {"EXX": [(0.0, 0.0), (100.0, 0.001), (200.0, 0.002)]}
    inp = make_input(lambda p, t: np.stack([1e-5 * p[:, 0], 0 * p[:, 0], 0 * p[:, 0]], axis=1),
                     components=comps, tool_offset=(1.0, 2.0, -3.0))
    got = stated_isg(inp)
    b = before_tables(inp, dict(TRAVEL), np.array([1.0, 2.0, -3.0]))
    assert got["before"] == (pytest.approx(b["rms"], rel=1e-12), b["max"])
    assert got["after"] == (0.0, 0.0)
    assert got["opposite"][1] == pytest.approx(0.004, rel=1e-12)
    assert got["lines"] == [
        "measured range: not recorded in the map (made by an older volmap): every node is the "
        "model's value, beyond the measured range its extrapolation",
        "error list over X 0..200, Y 0..100, Z -100..0 mm (tool offset 1, 2, -3 mm), as the "
        f"kernel evaluates it (GRID: linear between the records; DESIGN.md's kinematic model): "
        f"volumetric error RMS {b['rms'] * 1e3:.2f} um, max 2.00 um; left by the tables: RMS "
        "0.00 um, max 0.00 um"]
    (w,) = got["warnings"]
    assert w.text.startswith("warning: sign assumed (docs/export-grid-isg.md)")
    assert f"RMS {got['opposite'][0] * 1e3:.2f} µm, max 4.00 µm (instead of RMS 0.00 µm, " \
           "max 0.00 µm)" in w.text


def test_stated_isg_over_the_measured_range_with_the_model() -> None:
    """The residual over the measured range (the fit volume), the extent lines of the
    extrapolation asked; a constant (3, 4, 0) µm the list does not hold: 5 µm left either
    sign."""
    inp = make_input(lambda p, t: np.broadcast_to([0.003, 0.004, 0.0], p.shape).copy(),
                     components={"EXX": [(0.0, 0.0), (200.0, 0.0)]}, measured_range=RANGE)
    got = stated_isg(inp, "model")
    assert got["after"] == pytest.approx((0.005, 0.005), rel=1e-12)
    assert got["opposite"] == pytest.approx((0.005, 0.005), rel=1e-12)
    assert got["before"] == pytest.approx((0.005, 0.005), rel=1e-12)
    assert got["lines"][0].endswith("beyond it: the model's polynomial extrapolation "
                                    "(--extrapolation model)")
    assert got["lines"][-1].startswith("error list over X 50..150, Y 0..100, Z -80..-20 mm")
    assert stated_isg(inp)["lines"][0].endswith("(--extrapolation hold)")


# ------------------------------------------------------------------ stated(), per format


def test_stated_linuxcnc_move_is_the_trim_less_half_the_backlash(monkeypatch) -> None:
    """The one-node test compares the COMP_FILE in place with it removed, when the INI's
    BACKLASH b applies again: the move at the node of the largest |trim − b/2| is +(trim −
    b/2) (a LinuxCNC trim is a correction, added)."""
    from reports.export import linuxcnc

    nodes = np.array([0.0, 100.0, 200.0])
    plan = {"trims": {"X": (nodes, np.array([0.0, 0.003, -0.001]), None),
                      "Y": (nodes / 2, np.array([0.0, 0.0, 0.0]), None),
                      "Z": (nodes / 2 - 100.0, np.array([0.0, 0.0, 0.0]), None)},
            "backlash": {"X": 0.002, "Y": 0.0, "Z": 0.0}, "fit": "FIT", "notes": ["n1", "n2"],
            "warnings": [ExportWarning("warning: w", "w")]}
    seen = []
    monkeypatch.setattr(linuxcnc, "plan_linuxcnc",
                        lambda inp, **o: seen.append((inp, o)) or plan)
    inp = make_input()
    got = stated(inp, "linuxcnc", {"backlash": 0.002})
    assert seen == [(inp, {"backlash": 0.002})]
    assert got["fit"] == "FIT" and got["lines"] == ["n1", "n2"]
    assert got["warnings"] == plan["warnings"] and got["backlash"] == plan["backlash"]
    # trims less b/2: 0 - 0.001, 0.003 - 0.001, -0.001 - 0.001: the largest +2.00 at X 100
    assert got["check"][0].startswith(
        "One-node test (confirms the sign; docs/export-linuxcnc.md, \"Sign\"): move to X 100, "
        "Y 0, Z 0 mm (the node of axis X where the tables move X most)")
    assert got["check"][1] == ("  Expected: with the compensation on, X stands +2.00 um from "
                               "where it stands with it off (the position display unchanged).")
    assert "opposite" not in got
    plan["backlash"] = None
    got = stated(inp, "linuxcnc")
    assert [w.short for w in got["warnings"]] == [
        "w", "backlash not stated: volmap export refuses until it is"]
    assert got["warnings"][1].text == (
        "warning: the joints' backlash is not stated: LinuxCNC ignores [JOINT_n] BACKLASH "
        "while a COMP_FILE is loaded, and volmap export refuses to write these tables until "
        "it is (--set backlash=X=...,Y=...,Z=... or 0, or backlash in the machine file's "
        "[compensation.linuxcnc]; docs/export-linuxcnc.md)")
    assert got["backlash"] is None
    # without backlash the move is the trim itself: +3.00 at X 100
    assert "X stands +3.00 um" in got["check"][1]


def test_stated_fanuc_the_compensation_the_control_adds(monkeypatch) -> None:
    """FANUC's data are corrections the control adds (the machine stands at e + c): what the
    opposite sign leaves is |e − c| (eq. 1), the one-node move +c at the point of the largest
    |correction|."""
    from reports.export import fanuc

    axes = {a: SimpleNamespace(correction=np.array(c), boundaries=np.array(b))
            for a, c, b in (("X", [0.0, 0.004, -0.001], [0.0, 100.0, 200.0]),
                            ("Y", [0.0, 0.0, 0.0], [0.0, 50.0, 100.0]),
                            ("Z", [0.0, 0.0, 0.0], [-100.0, -50.0, 0.0]))}
    applied = fit(OWN, rms_after=0.0012, max_after=0.0034)
    plan = {"axes": axes, "detection_unit": 0.001, "applied": applied,
            "describe": ["first", "d1", "d2"], "between": "between", "warnings": []}
    seen = []
    monkeypatch.setattr(fanuc, "plan_fanuc", lambda inp, **o: seen.append((inp, o)) or plan)
    units = []

    def applied_compensation(pitch, unit, at):
        units.append(unit)
        return np.interp(at, pitch.boundaries, pitch.correction)

    monkeypatch.setattr(fanuc, "applied_compensation", applied_compensation)
    inp = make_input(lambda p, t: np.broadcast_to([0.003, 0.004, 0.0], p.shape).copy())
    got = stated(inp, "fanuc", {"detection_unit": 0.001})
    assert seen == [(inp, {"detection_unit": 0.001})]
    assert set(units) == {0.001}
    assert got["fit"] is applied
    assert got["lines"] == [applied.summary(), "d1", "d2", "between"]
    assert got["check"][1] == ("  Expected: with the compensation on, X stands +4.00 um from "
                               "where it stands with it off (the position display unchanged).")
    assert "move to X 100, Y 0, Z 0 mm" in got["check"][0]
    # opposite: |e − c| on the grid over the fit's volume, largest at X 200: (4, 4, 0) µm
    rms, peak = got["opposite"]
    assert peak == pytest.approx(np.hypot(0.004, 0.004), rel=1e-12)
    (w,) = got["warnings"]
    assert w.text.endswith(f"RMS {rms * 1e3:.2f} µm, max {peak * 1e3:.2f} µm (instead of RMS "
                           "1.20 µm, max 3.40 µm)")
    assert w.text.startswith("warning: sign assumed (docs/export-fanuc.md)")


@pytest.mark.parametrize("fmt", ["sinumerik", "heidenhain"])
def test_stated_sinumerik_and_heidenhain(monkeypatch, fmt) -> None:
    """The fit of the export's options (SINUMERIK: the reference points pinned, checked), the
    summary then the method's lines, the warnings (reference, not zero there, the sign), the
    one-node test of the tables whose sign is assumed, the opposite sign's residual."""
    from reports.export import tables

    tabs = {**OWN, ("Y", "Z"): [0.0, 0.0025, 0.0]}
    f = fit(tabs)
    asked = []
    inp = make_input(reference={"X": 0.0, "Y": 0.0, "Z": 0.0}, measured_range=RANGE)

    def export_fit(given, fmt, o):
        assert given is inp
        asked.append((fmt, o))
        return f

    def describe(given, m, e, v, pin):
        assert given is inp
        asked.append((m, e, v, pin))
        return ["x", "y"]

    monkeypatch.setattr(tables, "export_fit", export_fit)
    monkeypatch.setattr(tables, "describe", describe)
    opts = {"tables": "lines", "extrapolation": "model", "volume": "V"}
    if fmt == "sinumerik":
        opts["reference_point"] = {"z": -10.0}
    got = stated(inp, fmt, opts)
    pin = {"Z": -10.0} if fmt == "sinumerik" else None
    want = {**opts, **({"reference_point": pin} if pin else {})}
    assert asked == [(fmt, want), ("lines", "model", "V", pin)]
    assert got["fit"] is f and got["lines"] == [f.summary(), "y"]
    texts = [w.text for w in got["warnings"]]
    assert texts[0].startswith("warning: the map is zero at its reference position X = 0 mm")
    assert f"so the --format {fmt} tables are relative" in texts[0]
    if fmt == "sinumerik":
        assert texts[1].startswith("warning: the SINUMERIK tables are pinned to zero at the "
                                   "reference points Z = -10 mm (measured -80..-20 mm)")
        assert texts[2].startswith("warning: the leadscrew (MSEC) tables are not zero at the "
                                   "reference points (X 0, Y 0, Z -10 mm): X +1.50")
        # only the CEC table is tested: Y → Z at Y 50
        assert "(the node of axis Y where the tables move Z most)" in got["check"][0]
        assert "Z stands -2.50 um" in got["check"][1]
    else:
        assert texts[1].startswith("warning: the tables of each axis's own column are not "
                                   "zero at the map's reference position (X 0, Y 0, Z 0 mm)")
        assert "Z stands -2.50 um" in got["check"][1]
    assert texts[-1].startswith(f"warning: sign assumed (docs/export-{fmt}.md)")
    assert texts[-1].endswith("(instead of RMS 1.00 µm, max 2.00 µm)")
    assert len(texts) == (4 if fmt == "sinumerik" else 3)
    # the opposite sign: the flipped tables' sum against the zero error of the map
    rms, peak = got["opposite"]
    assert peak > 0.0025 and f"RMS {rms * 1e3:.2f} µm, max {peak * 1e3:.2f} µm" in texts[-1]


def test_stated_sinumerik_default_options_and_separate(monkeypatch) -> None:
    """No options: merge, lsq, hold, no pin; squareness=separate adds the squareness field to
    what the flipped CEC tables describe."""
    from reports.export import tables

    f = fit(OWN)
    monkeypatch.setattr(tables, "export_fit", lambda inp, fmt, o: f)
    seen = []
    monkeypatch.setattr(tables, "describe",
                        lambda inp, m, e, v, pin: seen.append((m, e, v, pin)) or ["x"])
    inp = make_input(squareness={"EC0Y": 1e-5})
    got = stated(inp, "sinumerik")
    assert seen == [("lsq", "hold", None, None)]
    base = got["opposite"]
    sep = stated(inp, "sinumerik", {"squareness": "separate"})["opposite"]
    assert sep[1] > base[1]
    with pytest.raises(ExportError, match=r"^reference_point with squareness=separate"):
        stated(inp, "sinumerik", {"squareness": "separate", "reference_point": 0.0})


def test_stated_sinumerik_one_node_test_of_the_cec_tables_alone(monkeypatch) -> None:
    """The one-node test switches the CEC tables only: Z's own table (+1 µm at Z 0) is not in
    the move at the Y → Z node (Y 50: −2.50 µm); with squareness=separate the squareness
    tables are CEC tables too: at Y → X's node Y 100 the move on X is −(0.1 − EC0Y·100 mm)
    = +9.90 µm, the largest (merged, the fit's table alone: −0.10)."""
    from reports.export import tables

    f = fit({**OWN, ("Z", "Z"): [0.0, 0.0, 0.001], ("Y", "Z"): [0.0, 0.0025, 0.0],
             ("Y", "X"): [0.0, 0.0, 0.0001]})
    monkeypatch.setattr(tables, "export_fit", lambda inp, fmt, o: f)
    monkeypatch.setattr(tables, "describe", lambda inp, m, e, v, pin: ["x"])
    inp = make_input(squareness={"EC0Y": 1e-4})
    check = stated(inp, "sinumerik")["check"]
    assert "move to X 0, Y 50, Z 0 mm" in check[0] and "Z stands -2.50 um" in check[1]
    check = stated(inp, "sinumerik", {"squareness": "separate"})["check"]
    assert "move to X 0, Y 100, Z 0 mm" in check[0] and "X stands +9.90 um" in check[1]


def test_a_table_zero_at_the_reference_is_written_plus_zero() -> None:
    """A work-chain table's value −1 · 0 at the reference is +0.00, not −0.00 (found by
    tests/test_export_sinumerik_text.py)."""
    tabs = {("X", "X"): [-0.0, 0.0, 0.0], ("Y", "Y"): [-0.0, 0.0, 0.0],
            ("Z", "Z"): [0.0, 0.0, 0.0015], ("Y", "X"): [-0.0, 0.0, 0.0]}
    (w,) = reference_value_warnings(make_input(), fit(tabs), "sinumerik")
    assert "(X 0, Y 0, Z 0 mm): X +0.00, Y +0.00, Z +1.50 um (all tables acting on the axis, " \
           "the cross tables at the reference too: X +0.00, Y +0.00, Z +1.50 um)" in w.text


def test_reference_value_warning_figures_and_the_lines_method() -> None:
    """An axis the map's reference does not give is at 0 (X here: 2.00 µm, not X 1's 1.98);
    12.5 µm figures are written 12.50 (a 0.1 % slip shows); with the lines method no hint
    follows "not zero at the reference"; FANUC's reference outside on two axes: both named."""
    inp = make_input(reference={"Y": 0.0, "Z": 0.0})
    tabs = {("X", "X"): [0.002, 0.0, 0.0], ("Y", "Y"): [0.0125, 0.0, 0.0],
            ("Z", "Z"): [0.0, 0.0, 0.0], ("Y", "X"): [0.0105, 0.0, 0.0]}
    (w,) = reference_value_warnings(inp, fit(tabs, "lines"), "sinumerik")
    assert "(X 0, Y 0, Z 0 mm): X +2.00, Y +12.50, Z +0.00 um (all tables acting on the axis, " \
           "the cross tables at the reference too: X +12.50, Y +12.50, Z +0.00 um)" in w.text
    assert "not zero at the reference; --set reference_point=X=...,Y=...,Z=... pins" in w.text
    two = reference_warnings(make_input(measured_range=RANGE), "sinumerik",
                             pinned_at={"X": 0.0, "Z": 0.0})
    assert two[0].text.startswith("warning: the SINUMERIK tables are pinned to zero at the "
                                  "reference points X = 0 mm (measured 50..150 mm), Z = 0 mm "
                                  "(measured -80..-20 mm), outside")
    got = reference_warnings(make_input(measured_range=RANGE), "fanuc",
                             fanuc_reference={"X": 0.0, "Y": 50.0, "Z": 0.0})
    assert got[0].text.startswith("warning: FANUC's compensation is zero at its reference "
                                  "position X = 0 mm (measured 50..150 mm), Z = 0 mm (measured "
                                  "-80..-20 mm), outside the measured range")
    assert got[0].short.endswith("X 0 (measured 50..150), Z 0 (measured -80..-20) mm")


def test_stated_isg_hold_against_model_over_the_measured_range() -> None:
    """EXX = 1e-3·x (0.1 mm at X 100), measured X 50..150. ``model``: the list holds e
    exactly. ``hold``: the nodes X 0 and 200 take e(50) and e(150), so between them and X 100
    the kernel's line misses e by up to 25 µm, at the range's edges X 50 and 150; the map's
    error over the range at most 150 µm (the tool offset passed to every evaluation)."""
    seen = []

    def vol(p, t):
        seen.append(np.asarray(t))
        return np.stack([1e-3 * p[:, 0], 0 * p[:, 0], 0 * p[:, 0]], axis=1)

    rng = {"X": (50.0, 150.0), "Y": (0.0, 100.0), "Z": (-100.0, 0.0)}
    inp = make_input(vol, components={"EXX": [(0.0, 0.0), (100.0, 0.1), (200.0, 0.2)]},
                     measured_range=rng, tool_offset=(4.0, 5.0, 6.0))
    model = stated_isg(inp, "model")
    assert model["after"] == pytest.approx((0.0, 0.0), abs=1e-12)
    got = stated_isg(inp)
    assert all(np.array_equal(t, [4.0, 5.0, 6.0]) for t in seen)
    rms, peak = got["after"]
    assert peak == pytest.approx(0.025, rel=1e-9) and 0.005 < rms < 0.025
    assert got["opposite"][1] == pytest.approx(0.3 - 0.025, rel=1e-9)  # |e + ê| at X 150
    assert got["before"][1] == pytest.approx(0.15, rel=1e-12)
    assert got["lines"][-1] == (
        "error list over X 50..150, Y 0..100, Z -100..0 mm (tool offset 4, 5, 6 mm), as the "
        "kernel evaluates it (GRID: linear between the records; DESIGN.md's kinematic model): "
        f"volumetric error RMS {got['before'][0] * 1e3:.2f} um, max 150.00 um; left by the "
        f"tables: RMS {rms * 1e3:.2f} um, max 25.00 um")
