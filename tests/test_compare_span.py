"""What ``compare_maps`` (reports/compare.py) compares: the region both maps measured, the
components left out as a whole and the parameters left out one by one, against the rules
written out by hand (``_common_span``, ``_skipped``, ``_left_out``).

- The region: per axis the part of the travel both measured (model.json's
  ``measured_range_mm``, where it is narrower than the travel), else the travel; where the two
  ranges do not overlap, the travel. The volumetric figures and the component curves are over
  it: with EXX[P1] = a (e = (2 a x / 1500, 0, 0) on X 0..1500, zero at 0) the max is 2 a x₁ /
  1500 at the region's upper X bound x₁.
- A component not determined (model.json's ``not_determined``) or not identified (every order
  fixed) in A or B is left out as a whole, with "not determined in A", "… in B", "… in A and B".
- A parameter only one map has: "not in B (degree d)" (d the other map's degree), or the
  reasons it was fixed ("fixed in A: …", "fixed in A and B: …" when the two agree, both joined
  by "; " when not); the frame terms are never listed.

Maps with hand-set parameters (tests/helpers_hand_maps.py), every parameter 0 ± 1e-6 (mm or
rad) so that the χ² tests are defined. Fast, for mutation testing (docs/testing.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers_hand_maps import KIN, map_of

from app.errormap.model import parameters
from reports.compare import compare_maps
from reports.data import MapSource

TRAVEL = {a: list(v) for a, v in KIN.travel.items()}


def hand(values: dict[str, float], degree: int = 2):
    """Every parameter ± 1e-6 (mm or rad)."""
    labels = [p.label for p in parameters(degree, kin=KIN)]
    return map_of(values, {lab: 1e-12 for lab in labels}, degree=degree)


def without(m, fixed: dict[str, str]):
    """``m`` with the parameters ``fixed`` (label -> why) taken out, as identify leaves them."""
    keep = [j for j, p in enumerate(m.params) if p.label not in fixed]
    return dataclasses.replace(m, params=[m.params[j] for j in keep], coef=m.coef[keep],
                               cov=m.cov[np.ix_(keep, keep)], fixed=dict(fixed))


def src(m, name: str, measured: dict | None = None, **kw) -> MapSource:
    data = {"measured_range_mm": measured} if measured is not None else {}
    return MapSource(name, m, data, "bench", **kw)


@pytest.mark.parametrize("ra, rb, region", [
    # both measured part of X and Y: the intersection
    ({"X": [100, 1400], "Y": [0, 1200], "Z": [-1000, 0]},
     {"X": [300, 1500], "Y": [200, 1000], "Z": [-1000, 0]},
     {"X": [300, 1400], "Y": [200, 1000], "Z": [-1000, 0]}),
    # only B states a range: B's
    (None, {"X": [300, 1500], "Y": [0, 1200], "Z": [-800, -100]},
     {"X": [300, 1500], "Y": [0, 1200], "Z": [-800, -100]}),
    # only A: A's
    ({"X": [0, 900], "Y": [0, 1200], "Z": [-1000, 0]}, None,
     {"X": [0, 900], "Y": [0, 1200], "Z": [-1000, 0]}),
    # X ranges that do not overlap: the travel on X
    ({"X": [0, 600], "Y": [0, 1200], "Z": [-1000, 0]},
     {"X": [700, 1500], "Y": [100, 1200], "Z": [-1000, 0]},
     {"X": [0, 1500], "Y": [100, 1200], "Z": [-1000, 0]}),
    # X ranges that touch at one position only: no common range, the travel
    ({"X": [0, 700], "Y": [0, 1200], "Z": [-1000, 0]},
     {"X": [700, 1500], "Y": [0, 1200], "Z": [-1000, 0]},
     {"X": [0, 1500], "Y": [0, 1200], "Z": [-1000, 0]}),
    # ranges as wide as the travel (not narrower: not a measured region) or none: the travel
    ({"X": [0, 1500], "Y": [0, 1200], "Z": [-1000, 0]}, None, TRAVEL),
])
def test_the_region_both_maps_measured(ra, rb, region) -> None:
    a = 4e-3
    r = compare_maps(src(hand({"EXX[P1]": a}), "A", ra),
                     # B another map (compare refuses a map compared with itself): a roll of
                     # the last axis, which has no lever arm at tool offset 0
                     src(hand({"EXX[P1]": a, "EAZ[P1]": 1e-7}), "B", rb))
    vol = r["volumetric"]
    assert vol["region_mm"] == {k: [float(v) for v in region[k]] for k in "XYZ"}
    x1 = region["X"][1]
    for key in ("grid_max_a", "grid_max_b"):
        assert vol[key] == pytest.approx(2 * a * x1 / 1500 * 1e3, rel=1e-9), key
    assert vol["change_of_max"] == pytest.approx(0.0, abs=1e-9)
    for name, axis in (("EXX", "X"), ("EYY", "Y"), ("EZZ", "Z")):
        q = r["_curves"][name]["q"]
        assert [q[0], q[-1]] == pytest.approx(region[axis], abs=1e-12), name
    e = r["components"]["EXX"]
    assert e["range_a"] == pytest.approx(2 * a * (x1 - region["X"][0]) / 1500 * 1e3, rel=1e-9)
    # the size (RMS over the curve's positions q) and its u through EXX's two parameters
    # (P1 = 2x/1500, P2 = 1.5 (u² − 1); each ± 1e-6 mm): ∂size/∂θ = mean(b v) / size
    q = r["_curves"]["EXX"]["q"]
    b1, b2 = 2 * q / 1500, 1.5 * ((2 * q / 1500 - 1) ** 2 - 1)
    v = a * b1
    size = float(np.sqrt(np.mean(v**2)))
    u = float(np.hypot(np.mean(b1 * v), np.mean(b2 * v))) / size * 1e-6 * 1e3
    assert e["size_a"] == pytest.approx(size * 1e3, rel=1e-9)
    assert e["u_size_a"] == pytest.approx(u, rel=1e-9)
    assert e["u_size_b"] == pytest.approx(u, rel=1e-9)
    assert e["size_change"] == pytest.approx(0.0, abs=1e-9)
    assert e["u_size_change"] == pytest.approx(np.sqrt(2) * u, rel=1e-9)
    assert e["size_z"] == pytest.approx(0.0, abs=1e-6)
    assert e["size_direction"] == "not significant"


def test_components_not_determined_or_not_identified_are_left_out_as_a_whole() -> None:
    """EXX not determined in A, EYY in B, EZZ in both; EAZ identified in neither in B (both of
    its orders fixed, 'no effect': unidentified): each left out with where."""
    why = "no effect on the measured points (no lever arm at these tool offsets)"
    a = src(hand({"EXX[P1]": 1e-3}), "A", not_determined={"EXX": "x", "EZZ": "z"})
    b = src(without(hand({}), {"EAZ[P1]": why, "EAZ[P2]": why}), "B",
            not_determined={"EYY": "y", "EZZ": "z"})
    r = compare_maps(a, b)
    want = {"EXX": "not determined in A", "EYY": "not determined in B",
            "EZZ": "not determined in A and B", "EAZ": "not determined in B"}
    for name, note in want.items():
        assert r["components"][name]["comparable"] is False, name
        assert r["components"][name]["note"] == note, name
        assert r["left_out"][name] == note, name
    assert r["not_comparable"] == [n for n in r["components"] if n in want]
    assert r["attribution"]["components_tested"] == 21 - 4
    assert set(r["left_out"]) == set(want)  # EAZ's orders are not listed one by one


def test_parameters_only_one_map_has_are_left_out_with_the_reason() -> None:
    """A of degree 3, B of degree 2: A's P3 orders are 'not in B (degree 2)'; EXX[P2] fixed in
    A only, EYY[P2] fixed in both for one reason, EZZ[P2] for two; B has EXX[P2] (and A's
    reason is what is said: it is fixed in A, not missing from B); no frame term listed."""
    fixed_a = {"EXX[P2]": "merged into EYX[P2]", "EYY[P2]": "weak", "EZZ[P2]": "weak"}
    fixed_b = {"EYY[P2]": "weak", "EZZ[P2]": "below the noise"}
    a = src(without(hand({}, degree=3), fixed_a), "A")
    b = src(without(hand({"EAZ[P1]": 1e-7}), fixed_b), "B")  # another map than A
    out = compare_maps(a, b)["left_out"]
    p3 = [p.label for p in parameters(3, kin=KIN) if p.order == 3]
    want = {lab: "not in B (degree 2)" for lab in p3}
    want |= {"EXX[P2]": "fixed in A: merged into EYX[P2]", "EYY[P2]": "fixed in A and B: weak",
             "EZZ[P2]": "fixed in A: weak; fixed in B: below the noise"}
    assert out == want
    # the other way round: A the lower degree
    out = compare_maps(src(hand({}), "A"), src(hand({"EAZ[P1]": 1e-7}, degree=3), "B")
                       )["left_out"]
    assert out == {lab: "not in A (degree 2)" for lab in p3}


def test_the_same_temperature_caveat_only_where_neither_map_records_one() -> None:
    """The verdict's false-alarm rate assumes one scale temperature for both runs: the caveat
    is said when neither map is corrected to 20 °C nor records its temperature, and not when
    either one is or does."""
    from reports.compare import same_temperature_caveat

    def state(basis: str, temperature: dict | None = None) -> dict:
        thermal = {"basis": basis} | ({"temperature_c": temperature} if temperature else {})
        return {"thermal": thermal}

    caveat = " only if both runs were at the same scale temperature (not recorded)"
    bare = state("as measured")
    assert same_temperature_caveat(bare, bare) == caveat
    assert same_temperature_caveat(bare, state("as measured", {})) == caveat
    for other in (state("20 C"), state("as measured", {"X": 21.0, "Y": 21.0, "Z": 21.0})):
        assert same_temperature_caveat(bare, other) == ""
        assert same_temperature_caveat(other, bare) == ""


def test_the_largest_change_is_taken_over_the_region_not_the_extrapolated_nodes() -> None:
    """A measured X 0..900 of 0..1500; EXX[P1] a in A, 2 a in B: the change at a node is
    2 a x / 1500, largest at the region's last node, not at X 1500 where both maps extrapolate
    (review 7 CQ8)."""
    from reports.data import grid_nodes

    a = 4e-3
    measured = {"X": [0, 900], "Y": [0, 1200], "Z": [-1000, 0]}
    ma, mb = hand({"EXX[P1]": a}), hand({"EXX[P1]": 2 * a})
    vol = compare_maps(src(ma, "A", measured), src(mb, "B"))["volumetric"]
    x = grid_nodes(ma, {})[:, 0]
    last = x[x <= 900 + 1e-6].max()
    assert 800.0 <= last <= 900.0
    assert vol["change_max"] == pytest.approx(2 * a * last / 1500 * 1e3, rel=1e-9)
    assert vol["change_max"] < 0.61 * 2 * a * 1e3  # the change at X 1500: 2 a


def test_the_tolerances_are_the_explicit_files_else_as_else_bs() -> None:
    """(review 7 CQ3) A's machine file's tolerances judge the change unless a machine file is
    given; B's only when A has none."""
    a, b = hand({"EXX[P1]": 1e-3}), hand({"EXX[P1]": 1e-3, "EAZ[P1]": 1e-7})
    ta, tb, given = {"EXX_um": 1.0}, {"EXX_um": 100.0}, {"EXX_um": 7.0}
    for kw_a, kw_b, extra, want in (({"tolerances": ta}, {"tolerances": tb}, None, 1.0),
                                    ({}, {"tolerances": tb}, None, 100.0),
                                    ({"tolerances": ta}, {"tolerances": tb}, given, 7.0)):
        args = {"tolerances": extra} if extra else {}
        r = compare_maps(src(a, "A", **kw_a), src(b, "B", **kw_b), **args)
        assert r["components"]["EXX"]["tolerance"] == want, (kw_a, kw_b, extra)
