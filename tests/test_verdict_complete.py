"""No proof from an incomplete U (review 2, finding 1).

A check of a length (volumetric, EXX/EYY/EZZ) is proven only when the map's U holds the
machine temperature and the tracker's scale; else "undecided: U incomplete (…)". Truth: the
rule as docs/reports.md states it, the demo session with its temperature recorded (decided),
the same journal with the temperature events taken out (undecided), and the verdict's u with
and without the thermal term (variances add: C = C_A + C_scale + C_thermal).
"""

from __future__ import annotations

import json
import math
import shutil

import pytest

from app.cli import main
from app.journal import Journal, read_journal
from app.session import build_session, read_session
from reports.decision import decision_text, u_gaps

VALID = {"tracker_calibration": {"status": "valid", "gap": ""}}
"""A map's record of a certificate valid at the run (app/tracker_calibration.py)."""
COMPLETE = {"uncertainty_contents": {"included": [{"name": "machine temperature"},
                                                  {"name": "tracker scale"}]}, **VALID}


def volmap(*args) -> int:
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    return 0 if info.value.code is None else int(info.value.code)


@pytest.mark.parametrize("summary, gaps", [
    (COMPLETE, []),
    ({}, ["machine temperature not recorded", "tracker scale u not stated ([tracker] "
                                               "scale_u_ppm)", "tracker calibration not recorded"]),
    ({"uncertainty_contents": {"included": [{"name": "tracker scale"}]}, **VALID,
      "thermal": {"corrected": False, "note": "the run recorded the machine temperature but "
                  "the machine file gives no [thermal] expansion_ppm_per_k: not corrected"}},
     ["machine temperature recorded, the scales' expansion coefficient not stated (machine "
      "file [thermal])"]),
    ({"uncertainty_contents": {"included": [{"name": "machine temperature"}]}, **VALID},
     ["tracker scale u not stated ([tracker] scale_u_ppm)"]),
])
def test_the_gaps_name_what_u_lacks(summary, gaps) -> None:
    assert u_gaps(summary) == gaps


def test_a_length_is_not_proven_from_an_incomplete_u_an_angle_is(demo_run) -> None:
    """The rule on one map: the volumetric max and EXX, proven with a complete U, are
    "undecided: U incomplete (…)" without it; the squareness keeps its decision."""
    from app.errormap.io import read_model
    from reports.data import component_range_with_u, volumetric_with_u
    from reports.data import verdict as judge

    run = demo_run(1)
    m, data = read_model(run.out / "map" / "model.json")
    pitch = dict(data["kinematics"]["pitch"])
    vol = volumetric_with_u(m, pitch)
    exx, u_exx = component_range_with_u(m, "EXX")
    sq, u_sq = (abs(x) * 1e6 for x in m.scalar("EC0Y"))
    tolerances = {"volumetric_max_um": vol["max_um"] - 3 * vol["u_max_um"],  # proven FAIL
                  "EXX_um": exx + 3 * u_exx, "EC0Y_urad": sq + 3 * u_sq}  # proven passes
    decided = judge(m, COMPLETE, tolerances, pitch)
    assert [c["decision"] for c in decided["checks"]] == ["does not conform", "conforms",
                                                          "conforms"]
    assert decided["verdict"] == "fail" and decided["incomplete"] == []
    short = judge(m, {}, tolerances, pitch)
    by = {c["name"]: c for c in short["checks"]}
    assert short["verdict"] == "undecided"
    for name in ("volumetric max", "EXX"):
        assert by[name]["decision"] == "undecided"
        assert decision_text(by[name]) == ("undecided: U incomplete (machine temperature not "
                                           "recorded, tracker scale u not stated ([tracker] "
                                           "scale_u_ppm), tracker calibration not recorded)")
    assert by["EC0Y"]["decision"] == "conforms"
    assert decision_text(by["EC0Y"]) == "pass: conformance proven"


def test_the_demo_is_decided_with_the_thermal_term_and_without_it_undecided(demo_run,
                                                                           tmp_path) -> None:
    """The demo records the simulator's temperature and states the tracker's scale u: its
    verdict is decided, and the verdict's u² exceeds the u² of the same map without the
    temperature by the thermal share at the verdict's max (variances add). The same journal
    without its temperature events (an ordinary session with nothing recorded) gives a report,
    demo-like summary and summary.json that claim no proof for the volumetric check."""
    run = demo_run(1)
    demo = json.loads((run.out / "demo.json").read_text(encoding="utf-8"))
    v = demo["found"]["verdict"]
    assert v["incomplete"] == [] and v["checks"][0]["result"] == "FAIL: non-conformance proven"
    assert "no proof from this U" not in run.stderr
    with_t = json.loads((run.out / "map" / "summary.json").read_text(encoding="utf-8"))
    assert with_t["decision_rule"]["u_complete_for_lengths"] is True
    thermal = with_t["thermal"]
    assert thermal["temperature_source"]["kind"] == "recorded"
    assert thermal["temperature_source"]["source"] == "simulator (SIM:TEMP?)"

    session = tmp_path / "plain.h5"
    records = [r for r in read_journal(Journal.journal_path(run.out / "session.h5"))
               if "machine_temperature" not in str(r.get("kind"))]
    shutil.copy(run.out / "machine.toml", tmp_path / "machine.toml")
    stored = read_session(run.out / "session.h5")
    build_session(records, session, stored.machine_text, stored.plan_text)
    assert volmap("map", session, "--degree", "3", "--out", tmp_path / "map") == 0
    without = json.loads((tmp_path / "map" / "summary.json").read_text(encoding="utf-8"))
    assert without["decision_rule"]["u_complete_for_lengths"] is False
    assert without["decision_rule"]["missing"] == ["machine temperature not recorded"]
    assert volmap("report", session, "-o", tmp_path / "r.html") == 0
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert "undecided: U incomplete (machine temperature not recorded)" in page
    assert "non-conformance proven" not in page.split("<script")[0]
    assert "conformance proven" not in page.split("<script")[0]
    # the u with and without the thermal term, at the verdict's max: u_with² = u_without² +
    # u_thermal² to the second order of the 0.07 ppm correction (the same place, direction)
    u_with = thermal["verdict_max"]["u_mm"]
    u_thermal = thermal["verdict_max"]["u_thermal_mm"]
    u_without = v["checks"][0]["U"] / 2 * 1e-3  # the demo's own u (µm → mm) is u_with
    assert u_without == pytest.approx(u_with, rel=1e-6)
    from app.errormap.io import read_model
    from reports.data import measured_region, volumetric_with_u

    plain, data = read_model(tmp_path / "map" / "model.json")
    region = measured_region(plain, data)
    assert region is not None
    u_plain = volumetric_with_u(plain, dict(data["kinematics"]["pitch"]),
                                region)["u_max_um"] * 1e-3
    assert math.hypot(u_plain, u_thermal) == pytest.approx(u_with, rel=0.02)
