"""reports/data.py's verdict rules one by one on hand-set maps (review 7 VD1, VD3, VD4, VD5).

- A positioning component (EXX, EYY, EZZ) is a length: with a U that lacks the length-scale
  terms its check is "undecided" (``incomplete``); a straightness or an angle keeps its
  decision (docs/reports.md, "Verdict").
- An angular tolerance may be given as ``angular_urad`` or ``rotation_urad`` (the first wins).
- A measured region narrower than the travel on one axis only is a region.
- A map whose fit was rejected and whose residuals are not recorded has no known lack-of-fit
  term: its volumetric checks are undecided whatever the value.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from helpers_hand_maps import KIN, map_of

from app.errormap.model import parameters
from reports.data import measured_region, tolerance_for, verdict

COMPLETE = {"uncertainty_contents": {"included": [{"name": "machine temperature"},
                                                  {"name": "tracker scale"}]},
            "tracker_calibration": {"status": "valid", "gap": ""}}


def hand(values: dict[str, float]):
    labels = [p.label for p in parameters(2, kin=KIN)]
    return map_of(values, {lab: 1e-12 for lab in labels})


def test_every_positioning_component_is_a_length_and_an_angle_is_not() -> None:
    m = hand({"EXX[P1]": 2e-3, "EYY[P1]": 2e-3, "EZZ[P1]": 2e-3, "EYX[P2]": 1e-3,
              "EAX[P1]": 1e-6})
    tolerances = {"EXX_um": 100.0, "EYY_um": 100.0, "EZZ_um": 100.0, "EYX_um": 100.0,
                  "EAX_urad": 100.0}
    decided = {c["name"]: c["decision"] for c in verdict(m, COMPLETE, tolerances)["checks"]}
    assert decided == {k.split("_")[0]: "conforms" for k in tolerances}
    short = {c["name"]: c for c in verdict(m, {}, tolerances)["checks"]}
    for name in ("EXX", "EYY", "EZZ"):
        assert short[name]["decision"] == "undecided" and short[name]["incomplete"], name
    for name in ("EYX", "EAX"):
        assert short[name]["decision"] == "conforms" and "incomplete" not in short[name], name


def test_an_angular_tolerance_by_either_group_name() -> None:
    assert tolerance_for("EAX", {"rotation_urad": 5.0}) == (5.0, "rotation_urad")
    assert tolerance_for("EBY", {"angular_urad": 4.0, "rotation_urad": 5.0}) == (
        4.0, "angular_urad")
    assert tolerance_for("EAX", {"rotation_urad": {"EAX": 3.0}}) == (3.0, "rotation_urad.EAX")
    assert tolerance_for("EXX", {"rotation_urad": 5.0}) == (None, "")


def test_a_region_narrower_on_one_axis_only() -> None:
    m = hand({})
    one = {"X": [0.0, 1500.0], "Y": [0.0, 1200.0], "Z": [-800.0, 0.0]}
    assert measured_region(m, {"measured_range_mm": one}) == {
        "X": (0.0, 1500.0), "Y": (0.0, 1200.0), "Z": (-800.0, 0.0)}
    whole = {"X": [0.0, 1500.0], "Y": [0.0, 1200.0], "Z": [-1000.0, 0.0]}
    assert measured_region(m, {"measured_range_mm": whole}) is None


def test_a_rejected_fit_without_its_residuals_decides_no_volumetric_check() -> None:
    """χ² 100 for 20 dof (rejected), no residuals recorded (an older model.json): the lack of
    fit is unknown, so even a value far beyond the tolerance is not a proven fail; with the
    residual known the decision is made."""
    m = dataclasses.replace(hand({"EXX[P1]": 2e-2}), chi2=100.0, dof=20)
    assert m.lack_of_fit_u() is None
    tolerances = {"volumetric_max_um": 0.1}  # the map's max: 2 · 20 µm at X 1500, u ≈ 2.2 µm
    (check,) = verdict(m, COMPLETE, tolerances)["checks"]
    assert check["value"] - check["U"] > 100 * tolerances["volumetric_max_um"]
    assert check["decision"] == "undecided"
    known = dataclasses.replace(m, residual_max_mm=1e-4, residual_rms_mm=5e-5)
    (check,) = verdict(known, COMPLETE, tolerances)["checks"]
    assert check["decision"] == "does not conform"
    assert np.isfinite(check["u"])
