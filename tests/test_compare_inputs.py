"""compare's and history's input checks on what they are given (review 2, finding 31).

compare treats A and B as two independent measurements (covariance C_A + C_B, u_comb =
√(u_A² + u_B²)) and A as the earlier one ("worse" = B worse than A; exit status 1). So one
measurement given twice — the same map (a session and its own model.json, a copy), a map
whose every estimated parameter is the same to the bit, or two sessions of the same readings —
is refused in one line, and so is A measured after B unless --order-as-given. history refuses
one map given twice (a duplicate point of its trend). The CLI-level refusals on the demo's
files are in tests/test_report.py (test_compare_refuses_one_map_twice_and_a_pair_out_of_time_order).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from helpers_maps import Maps, source

from drivers.sim.machine_model import ErrorModel
from reports import compare
from reports.compare import compare_maps, headline
from reports.data import ReportError, readings_digest


@pytest.fixture(scope="module")
def maps() -> Maps:
    return Maps(ErrorModel.default())


def test_one_map_given_twice_is_refused(maps) -> None:
    a = maps.draw(ErrorModel.default())
    with pytest.raises(ReportError) as info:
        compare_maps(source(a, "A"), source(a, "B"))
    assert str(info.value).startswith("A and B are the same error map (fingerprint ")
    assert str(info.value).endswith("): a map compared with itself is not two measurements; "
                                    "give maps of different runs")
    # the same estimates with another covariance (another fingerprint: a map written again,
    # or re-made with orders the data fix to zero) are one measurement too
    rescaled = dataclasses.replace(a, cov=a.cov * (1.0 + 1e-12))
    with pytest.raises(ReportError, match=r"^A and B are the same error map \(every parameter "
                                          r"both estimate identical, bit for bit\)"):
        compare_maps(source(a, "A"), source(rescaled, "B"))
    # one parameter one floating-point step away: another map (independent maps never agree
    # to the bit), compared: no change, and nothing refused
    moved = dataclasses.replace(a, coef=a.coef.copy())
    moved.coef[0] = np.nextafter(moved.coef[0], np.inf)
    r = compare_maps(source(a, "A"), source(moved, "B"))
    assert r["verdict"] == "unchanged" and r["order"] == ""


def test_two_sessions_of_the_same_readings_are_refused_by_compare_not_history(
        maps, monkeypatch) -> None:
    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    sa = dataclasses.replace(source(a, "s.h5"), readings="r1")
    sb = dataclasses.replace(source(b, "copy.h5"), readings="r1")
    with pytest.raises(ReportError) as info:
        compare_maps(sa, sb)
    assert str(info.value) == ("s.h5 and copy.h5 are maps of the same readings (one "
                               "measurement mapped twice), not independent measurements as "
                               "the comparison assumes; give maps of different runs")
    assert compare_maps(sa, dataclasses.replace(sb, readings="r2"))["verdict"]
    # history: two maps of one session's readings are two rows; one map twice is refused
    made = {"s.h5": sa, "copy.h5": sb, "again.h5": dataclasses.replace(sa, path="again.h5")}
    monkeypatch.setattr(compare, "load_map", lambda p: made[str(p)])
    assert len(compare.history(["s.h5", "copy.h5"])["maps"]) == 2
    with pytest.raises(ReportError, match=r"^s\.h5 and again\.h5 are the same error map"):
        compare.history(["s.h5", "copy.h5", "again.h5"])


def test_a_later_a_is_refused_unless_order_as_given(maps) -> None:
    a, b = maps.draw(ErrorModel.default()), maps.draw(ErrorModel.default())
    early = dataclasses.replace(source(a, "jan.h5"), measured_at="2026-01-10T08:00:00Z")
    late = dataclasses.replace(source(b, "jun.h5"), measured_at="2026-06-02T07:30:00Z")
    assert compare_maps(early, late)["order"] == ""
    said = ("A (jun.h5, started 2026-06-02T07:30:00Z) was measured after B (jan.h5, started "
            "2026-01-10T08:00:00Z)")
    with pytest.raises(ReportError) as info:
        compare_maps(late, early)
    assert str(info.value) == (f"{said}: compare takes A as the earlier map, so 'worse' and "
                               "'improved' would be swapped; give them in time order, or "
                               "--order-as-given to compare them as given")
    r = compare_maps(late, early, order_as_given=True)
    assert r["order"] == f"{said}: compared as given (--order-as-given), B against A"
    assert headline(r).endswith(r["order"])
    # the same instant in another zone is not later; a time not recorded is not judged
    same = dataclasses.replace(late, measured_at="2026-01-10T09:00:00+01:00")
    assert compare_maps(same, early)["order"] == ""
    for unknown in ("", "yesterday"):
        assert compare_maps(dataclasses.replace(late, measured_at=unknown), early)["order"] == ""


def test_the_readings_digest_is_of_the_readings() -> None:
    rows = pd.DataFrame({"station": ["S1", "S1", "S2"], "segment": ["S1", "S1", "S2.1"],
                         "point": ["P1", "P2", "P1"], "distance": [531.9, 612.25, 480.125],
                         "temperature": [20.1, 20.2, 20.1]})
    digest = readings_digest(rows)
    assert readings_digest(rows.copy()) == digest
    assert readings_digest(rows.assign(temperature=21.0)) == digest  # not a reading
    moved = rows.copy()
    moved.loc[1, "distance"] = np.nextafter(612.25, np.inf)
    assert readings_digest(moved) != digest
    renamed = rows.copy()
    renamed.loc[2, "station"] = "S3"
    assert readings_digest(renamed) != digest
