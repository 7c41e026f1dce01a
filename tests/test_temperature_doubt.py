"""A recorded machine temperature the session's other thermometers contradict (review 3,
findings 2 and 4).

Truth: the simulator's own journal (the demo), whose machine temperature agrees with the air
the simulated tracker reports (both ≈ 20 °C); the same journal with every machine temperature
replaced by what a float32 decode of the simulator's float64 register gives (the bug of finding
2, made with ``struct`` here, not typed in); the plan's ``[conditions]`` as stated; the
two-sided normal rate 2 Φ(−3.29) for the plan limit, measured over simulated pairs.
"""

from __future__ import annotations

import json
import math
import shutil
import struct

import numpy as np
import pytest
from scipy.special import ndtr

from app.cli import main
from app.cli.map_budget import Budget
from app.journal import Journal, read_journal
from app.session import build_session, read_session, session_to_table
from app.temperature_doubt import AIR_LIMIT_K, PLAN_LIMIT_Z, plan_z
from procedures.machine import load_machine
from reports.decision import decision_text, u_gaps

ONE = ("one machine temperature reading: the drift over the run is not observed (u(T) holds "
       "the sensor's u only, no drift term)")


def volmap(*args) -> int:
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    return 0 if info.value.code is None else int(info.value.code)


def float32_of_float64(t: float) -> float:
    """The value a float32 decode of the high word pair of a big-endian float64 register
    gives (a machine file naming ``type = "float32"`` for the simulator's float64)."""
    return struct.unpack(">f", struct.pack(">d", t)[:4])[0]


def demo_records(demo_run) -> list[dict]:
    return list(read_journal(Journal.journal_path(demo_run(1).out / "session.h5")))


def budget_of(demo_run, metadata: dict, plan_extra: str = "") -> Budget:
    """The map's budget of the demo session with its machine temperature record replaced by
    ``metadata`` and ``plan_extra`` appended to its plan."""
    run = demo_run(1)
    stored = read_session(run.out / "session.h5")
    table = session_to_table(run.out / "session.h5")
    meta = {**table.metadata, **metadata}
    return Budget.of(stored.plan_text + plan_extra, load_machine(run.out / "machine.toml"),
                     "s.h5", meta, table.frame)


def recorded(mean: float, readings: int = 6, span: float = 0.02) -> dict:
    return {"machine_temperature_start_c": mean, "machine_temperature_end_c": mean,
            "machine_temperature_mean_c": mean, "machine_temperature_span_k": span,
            "machine_temperature_readings": readings, "machine_temperature_u_c": 0.02,
            "machine_temperature_source": "simulator (SIM:TEMP?)"}


def test_a_wrongly_decoded_sensor_is_doubtful_and_no_length_is_proven(demo_run,
                                                                      tmp_path) -> None:
    """The demo's journal with its machine temperatures read as float32 (2.81 °C beside an
    air of 20 °C): the map warns naming both values and their sources, keeps the correction it
    states (+198 ppm, said), and every length check is undecided with the doubt as its gap;
    the squareness keeps its decision."""
    run = demo_run(1)
    records = []
    for r in demo_records(demo_run):
        if r.get("kind") == "machine_temperature":
            r = {**r, "temperature_c": float32_of_float64(r["temperature_c"])}
        records.append(r)
    sensor = [r["temperature_c"] for r in records if r.get("kind") == "machine_temperature"]
    assert len(sensor) > 1 and all(2.7 < t < 2.9 for t in sensor)  # the bug of finding 2
    stored = read_session(run.out / "session.h5")
    session = tmp_path / "wrong.h5"
    build_session(records, session, stored.machine_text, stored.plan_text)
    shutil.copy(run.out / "machine.toml", tmp_path / "machine.toml")
    assert volmap("map", session, "--degree", "3", "--out", tmp_path / "map") == 0
    summary = json.loads((tmp_path / "map" / "summary.json").read_text(encoding="utf-8"))
    air = session_to_table(session).frame["temperature"].to_numpy(float).mean()
    mean = sum(sensor) / len(sensor)
    gap = f"machine temperature doubtful: sensor {mean:.2f} °C, air {air:.2f} °C"
    assert summary["thermal"]["doubtful"] == [gap]
    assert summary["decision_rule"]["missing"] == [gap]
    assert summary["decision_rule"]["u_complete_for_lengths"] is False
    said = [w for w in summary["warnings"] if w.startswith("machine temperature doubtful")]
    assert len(said) == 1 and "\n" not in said[0]
    ppm = summary["thermal"]["correction_ppm"]["X"]
    assert ppm == pytest.approx(-11.5 * (mean - 20.0), rel=1e-9)  # the machine file's α
    for part in (f"{mean:.2f} °C", f"{air:.2f} °C", "simulator (SIM:TEMP?)",
                 "temperature column", f"corrected with it as recorded ({ppm:+.1f} ppm)",
                 "no length check is proven"):
        assert part in said[0]
    assert summary["thermal"]["corrected"] is True  # not dropped silently: kept and said

    from app.errormap.io import read_model
    from reports.data import measured_region
    from reports.data import verdict as judge

    m, data = read_model(tmp_path / "map" / "model.json")
    tolerances = {"volumetric_max_um": 15.0, "EXX_um": 1000.0, "EC0Y_urad": 1000.0}
    by = {c["name"]: c for c in judge(m, summary, tolerances, dict(data["kinematics"]["pitch"]),
                                      measured_region(m, data))["checks"]}
    for name in ("volumetric max", "EXX"):
        assert by[name]["decision"] == "undecided"
        assert decision_text(by[name]) == f"undecided: U incomplete ({gap})"
    assert decision_text(by["EC0Y"]) == "pass: conformance proven"


def test_the_demos_consistent_temperatures_raise_no_doubt(demo_run) -> None:
    """The simulator's machine temperature agrees with its air: no warning, lengths
    decidable, six readings (no single-reading warning)."""
    summary = json.loads((demo_run(1).out / "map" / "summary.json").read_text(encoding="utf-8"))
    assert not [w for w in summary["warnings"] if "machine temperature" in w]
    assert "doubtful" not in summary["thermal"]
    assert summary["decision_rule"]["lengths"] == "decidable"
    assert summary["thermal"]["temperature_source"]["readings"] > 1


def test_one_reading_says_the_drift_is_not_observed(demo_run) -> None:
    """Finding 4: one recorded reading (the later ones failed or were typed n) is not a span
    of 0 K observed: the map warns and the source says so; two readings do not warn."""
    one = budget_of(demo_run, recorded(20.0, readings=1, span=0.0))
    assert one.warnings == (ONE,) and one.doubtful == ()
    assert one.temperature_source["drift"].startswith("not observed: one reading")
    two = budget_of(demo_run, recorded(20.0, readings=2, span=0.0))
    assert two.warnings == () and two.temperature_source["drift"].startswith("rectangular")


@pytest.mark.parametrize("mean, doubtful", [(20.0 + AIR_LIMIT_K - 0.2, False),
                                            (20.0 + AIR_LIMIT_K + 0.5, True),
                                            (68.0, True)])  # °F read as °C
def test_the_air_limit(demo_run, mean, doubtful) -> None:
    """3 K from the demo's air (19.98 °C mean) is the limit, on either side of it."""
    b = budget_of(demo_run, recorded(mean))
    assert bool(b.doubtful) is doubtful
    assert u_gaps({"thermal": {"doubtful": list(b.doubtful)},
                   "uncertainty_contents": {"included": [{"name": "machine temperature"},
                                                         {"name": "tracker scale"}]},
                   "tracker_calibration": {"status": "valid", "gap": ""}}) \
        == list(b.doubtful)


PLAN_23 = """
[conditions]
machine_temperature_c = { X = 23.0, Y = 23.4, Z = 22.6 }
machine_temperature_u_c = 0.2
"""


def test_the_plans_conditions_are_compared_with_the_recorded_value(demo_run) -> None:
    """Finding 2's second case: the plan states 23 °C ± 0.2 K per axis, the run recorded
    20.06 °C: 3.3 K is 16.7 combined u on Y (the worst axis), doubtful, named; a plan
    stating 20.0 ± 0.2 K agrees."""
    b = budget_of(demo_run, recorded(20.06), PLAN_23)
    assert b.doubtful == ("machine temperature doubtful: sensor 20.06 °C, plan 23.40 °C for Y",)
    z = (23.4 - 20.06) / math.hypot(0.2, math.hypot(0.02, 0.02 / math.sqrt(12)))
    assert f"lies {z:.1f} combined u from the 23.40 ± 0.20 °C the plan's [conditions] " \
           "state for Y" in b.warnings[0]
    same = budget_of(demo_run, recorded(20.06), PLAN_23.replace("{ X = 23.0, Y = 23.4, Z = "
                                                                "22.6 }", "20.0"))
    assert same.doubtful == () and same.warnings == ()


def test_the_plan_limits_false_alarm_rate_is_measured() -> None:
    """PLAN_LIMIT_Z's 0.1 % over 400 000 simulated pairs (honest u, the machine at the
    plan's temperature): the count lies within 5 σ of the binomial n p (a false failure in
    < 1e-6 of runs); and the air limit's noise share the docstring states (7 σ)."""
    rng = np.random.default_rng(7)
    n, u_m, u_p = 400_000, 0.05, 0.2
    z = plan_z(23.0 + rng.normal(0, u_m, n), u_m, 23.0 + rng.normal(0, u_p, n), u_p)
    p = float(2 * ndtr(-PLAN_LIMIT_Z))
    assert p == pytest.approx(1e-3, rel=0.01)
    hits = int(np.sum(np.abs(z) > PLAN_LIMIT_Z))
    assert abs(hits - n * p) < 5 * math.sqrt(n * p * (1 - p))
    assert AIR_LIMIT_K / math.hypot(0.3, 0.3) > 7.0
    assert 2 * ndtr(-AIR_LIMIT_K / math.hypot(0.3, 0.3)) < 1e-11
