"""model.json (app/errormap/io.py): what is written, what reads back, and every refusal's one
line written out by hand (docs/errormap.md "model.json"; issue 11: a bad key is named with
what is wrong, one line, no traceback).

A hand-set degree-2 map (tests/helpers_hand_maps.py), written by ``to_json`` and read by
``read_model``; each case changes one key of it. Fast (well under a second a test, no
identification, no fuzzing: tests/test_errormap_model_json.py fuzzes) so that mutation testing
runs it for every mutant of the module (docs/testing.md).
"""

from __future__ import annotations

import copy
import dataclasses
import errno
import io
import json
import os

import numpy as np
import pytest
from helpers_hand_maps import map_of
from test_errormap_model_json import set_key

from app.errormap.assess import Assessment
from app.errormap.io import (
    CONVENTIONS,
    MAX_AXIS_NODES,
    MAX_GRID_NODES,
    MAX_TRAVEL_MM,
    MAX_TYPE_B_COLUMNS,
    MAX_VALUE,
    SCHEMA,
    VERSION,
    _Bad,
    _first_bad,
    _kind_of_text,
    read_model,
    to_json,
    validate,
    write_model,
)
from app.errors import InputError

PITCH = {"X": 100.0, "Y": 100.0, "Z": 50.0}


def the_map():
    m = map_of({"EXX[P1]": 2e-3, "EC0Y": 5e-6, "EYZ[P2]": -1e-3},
               var={"EXX[P1]": 4e-8, "EC0Y": 1e-12, "EYZ[P2]": 1e-8},
               cov={("EXX[P1]", "EC0Y"): 1e-11})
    return dataclasses.replace(m, fixed={"EXZ[P2]": "not separable from EB0Z: fixed to 0"},
                               chi2=12.5, dof=20, cov_scale=1.0, residual_max_mm=0.002,
                               residual_rms_mm=0.001)


M = the_map()
N = len(M.params)
GOOD = json.loads(json.dumps(to_json(M, "VMC 850", PITCH)))


def changed(path: str, value) -> dict:
    """GOOD with the key ``path`` (dots; list indices as numbers) set, or deleted (KeyError)."""
    return set_key(GOOD, path, value)


def refusal(tmp_path, data=None, raw: str | bytes | None = None) -> str:
    path = tmp_path / "model.json"
    if isinstance(raw, bytes):
        path.write_bytes(raw)
    else:
        path.write_text(raw if raw is not None else json.dumps(data), encoding="utf-8")
    with pytest.raises(InputError) as info:
        read_model(path)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: ") or text.startswith(f"{path}, line ")
    return text.removeprefix(f"{path}").removeprefix(": ").removeprefix(", ")


def reads(tmp_path, data):
    path = tmp_path / "model.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    return read_model(path)


# ------------------------------------------------------------------ written


def test_to_json_by_hand():
    out = to_json(M, "VMC 850", PITCH)
    assert out["schema"] == SCHEMA == "volmap.errormap" and out["version"] == VERSION == 1
    assert out["machine"] == "VMC 850"
    assert out["units"] == {"translation": "mm", "rotation": "rad", "positions": "mm"}
    assert out["conventions"] == CONVENTIONS and "error = actual - nominal" in CONVENTIONS
    assert out["kinematics"] == {"tool_chain": ["X", "Y", "Z"], "work_chain": [],
                                 "travel": {"X": [0.0, 1500.0], "Y": [0.0, 1200.0],
                                            "Z": [-1000.0, 0.0]},
                                 "reference": [0.0, 0.0, 0.0], "basis": "legendre",
                                 "spans": 4, "pitch": PITCH}
    assert out["kinematics"]["pitch"] is not PITCH
    assert out["basis"] == "legendre" and out["degree"] == 2
    assert out["parameters"][0] == {"name": "EXX", "order": 1, "value": 2e-3}
    assert [(p["name"], p["order"]) for p in out["parameters"]] == [
        (p.name, p.order) for p in M.params]
    assert type(out["parameters"][0]["value"]) is float
    assert out["covariance"] == M.cov.tolist()
    assert out["fixed"] == M.fixed
    assert out["fit"] == {"chi2": 12.5, "dof": 20, "p_value": pytest.approx(M.p_value),
                          "residuals_explained": M.residuals_explained,
                          "covariance_scale": 1.0, "residual_max_mm": 0.002,
                          "residual_rms_mm": 0.001}
    assert 0 < out["fit"]["p_value"] < 1
    assert "measured_range_mm" not in out and "determined" not in out
    assert to_json(M, "m")["kinematics"]["pitch"] is None
    # no p-value (no degrees of freedom): null; a Type B factor: kept
    m = dataclasses.replace(M, dof=0, cov_type_b=np.ones((N, 2)) * 1e-4)
    fit = to_json(m, "m")["fit"]
    assert fit["p_value"] is None or np.isfinite(fit["p_value"])
    assert fit["type_b_factor"] == (np.ones((N, 2)) * 1e-4).tolist()


def test_to_json_with_claims():
    claims = Assessment({"X": (100.0, 900.0), "Y": (0.0, 1200.0), "Z": (-900.0, -100.0)}, 3e-3,
                        {"EXX": {"determined": True, "reason": "", "u_effect_mm": 1e-4},
                         "EYY": {"determined": 0, "reason": "not identified: no parameter",
                                 "u_effect_mm": None}})
    out = to_json(M, "m", claims=claims)
    assert out["measured_range_mm"] == {"X": [100.0, 900.0], "Y": [0.0, 1200.0],
                                        "Z": [-900.0, -100.0]}
    assert out["determined"] == {"EXX": True, "EYY": False}
    assert type(out["determined"]["EYY"]) is bool
    assert out["not_determined"] == {"EYY": "not identified: no parameter"}


def test_write_and_read_back(tmp_path):
    m = dataclasses.replace(M, cov_type_b=np.full((N, 1), 2e-4), cov_scale=2.5)
    path = tmp_path / "model.json"
    write_model(m, "VMC 850", path)
    text = path.read_text(encoding="utf-8")
    assert text == json.dumps(to_json(m, "VMC 850"), indent=1) + "\n"
    back, data = read_model(path)
    assert data == json.loads(text)
    assert back.kinematics == m.kinematics and back.degree == 2
    assert back.params == m.params
    assert np.array_equal(back.coef, m.coef) and np.array_equal(back.cov, m.cov)
    assert back.fixed == m.fixed and back.chi2 == 12.5 and back.dof == 20
    assert type(back.chi2) is float and type(back.dof) is int
    assert back.cov_scale == 2.5
    assert back.residual_max_mm == 0.002 and back.residual_rms_mm == 0.001
    assert np.array_equal(back.cov_type_b, m.cov_type_b)
    assert back.residual.shape == (0, 3)
    assert back.error(np.array([[750.0, 600.0, -500.0]]), (0.0, 0.0, 0.0)) == pytest.approx(
        M.error(np.array([[750.0, 600.0, -500.0]]), (0.0, 0.0, 0.0)))


def test_what_an_older_file_may_leave_out(tmp_path):
    data = copy.deepcopy(GOOD)
    for key in ("basis",):
        del data[key]
    del data["kinematics"]["basis"], data["kinematics"]["spans"], data["kinematics"]["pitch"]
    del data["fixed"]
    for key in ("covariance_scale", "residual_max_mm", "residual_rms_mm", "p_value"):
        del data["fit"][key]
    m, _ = reads(tmp_path, data)
    assert m.kinematics.basis == "legendre" and m.kinematics.spans == 4
    assert m.fixed == {} and m.cov_scale == 1.0
    assert m.residual_max_mm is None and m.residual_rms_mm is None and m.cov_type_b is None
    # the basis only at the top level (as an older volmap wrote it)
    data["basis"] = "bspline"
    m, _ = reads(tmp_path, data)
    assert m.kinematics.basis == "bspline"
    assert reads(tmp_path, changed("kinematics.pitch", None))[0].kinematics.travel["X"] == (
        0.0, 1500.0)


@pytest.mark.parametrize(("value", "read"), [(2.5, 2.5), (3, 3.0), ("2", 1.0), (True, 1.0),
                                             (-1.0, 1.0), (0.0, 1.0), (None, 1.0)])
def test_covariance_scale_read_or_taken_as_one(tmp_path, value, read):
    assert reads(tmp_path, changed("fit.covariance_scale", value))[0].cov_scale == read


def test_covariance_symmetrized_within_its_tolerance(tmp_path):
    data = copy.deepcopy(GOOD)
    labels = [p.label for p in M.params]
    i, j = labels.index("EXX[P1]"), labels.index("EC0Y")  # covariance 1e-11, σ 2e-4, 1e-6
    assert data["covariance"][i][j] == 1e-11
    data["covariance"][i][j] = 1e-11 + 1e-16  # 0.5e-6 of σ_i σ_j = 2e-10: kept, averaged
    m, _ = reads(tmp_path, data)
    assert m.cov[i, j] == m.cov[j, i] == pytest.approx(1e-11 + 0.5e-16, rel=1e-12)
    data["covariance"][i][j] = 1e-11 + 3e-16  # 1.5e-6: refused
    assert refusal(tmp_path, data) == ("covariance: must be symmetric with non-negative "
                                       "variances")
    data = copy.deepcopy(GOOD)
    data["covariance"][2][2] = -1e-30
    assert refusal(tmp_path, data) == ("covariance: must be symmetric with non-negative "
                                       "variances")
    # the tolerance itself reads: variances 1 and 1, 1e-6 apart (exactly 1e-6 · 1 · 1)
    data = copy.deepcopy(GOOD)
    data["covariance"][i][i] = data["covariance"][j][j] = 1.0
    data["covariance"][i][j], data["covariance"][j][i] = 1e-6, 0.0
    m, _ = reads(tmp_path, data)
    assert m.cov[i, j] == m.cov[j, i] == 5e-7
    data["covariance"][i][j] = np.nextafter(1e-6, 1.0)
    assert refusal(tmp_path, data) == ("covariance: must be symmetric with non-negative "
                                       "variances")
    # zero variances: the tolerance is 1e-300
    data = copy.deepcopy(GOOD)
    data["covariance"][1][2] = 1e-299  # beyond 1e-300: refused
    assert refusal(tmp_path, data) == ("covariance: must be symmetric with non-negative "
                                       "variances")


# ------------------------------------------------------------------ refused


CASES = [
    # schema, version, machine
    ("schema", "other", "not a volmap error map (schema must be 'volmap.errormap')"),
    ("schema", KeyError, "not a volmap error map (schema must be 'volmap.errormap')"),
    ("version", 2, "error map version 2: this volmap reads version 1"),
    ("version", KeyError, "error map version None: this volmap reads version 1"),
    ("version", "v" * 60, "error map version '" + "v" * 39 + ": this volmap reads version 1"),
    ("machine", 5, "machine: must be a text (the machine's name), not int"),
    ("machine", "VMC\x1b850", "machine: contains an escape (U+001B); control characters and "
                              "line breaks are not allowed in text"),
    # kinematics
    ("kinematics", KeyError, "kinematics: missing"),
    ("kinematics", 5, "kinematics: must be an object"),
    ("kinematics.tool_chain", KeyError, "kinematics.tool_chain: missing"),
    ("kinematics.tool_chain", "XYZ", "kinematics.tool_chain: must be a list of axis names X, "
                                     "Y, Z"),
    ("kinematics.tool_chain", ["X", "W"], "kinematics.tool_chain: must be a list of axis "
                                          "names X, Y, Z"),
    ("kinematics.work_chain", ["Q"], "kinematics.work_chain: must be a list of axis names X, "
                                     "Y, Z"),
    ("kinematics.work_chain", KeyError, "kinematics.work_chain: missing"),
    ("kinematics.tool_chain", ["X", "Y"], "kinematics: tool_chain + work_chain must hold X, "
                                          "Y, Z exactly once"),
    ("kinematics.work_chain", ["X"], "kinematics: tool_chain + work_chain must hold X, Y, Z "
                                     "exactly once"),
    ("kinematics.travel", KeyError, "kinematics.travel: missing"),
    ("kinematics.travel", [], "kinematics.travel: must map exactly X, Y, Z to [min, max] mm"),
    ("kinematics.travel.W", [0.0, 1.0], "kinematics.travel: must map exactly X, Y, Z to "
                                        "[min, max] mm"),
    ("kinematics.travel.Y", [0.0], "kinematics.travel.Y: must be [min, max] mm"),
    ("kinematics.travel.Y", "0..1", "kinematics.travel.Y: must be [min, max] mm"),
    ("kinematics.travel.Y", [0.0, "a"], "kinematics.travel.Y: must be a number (got 'a')"),
    ("kinematics.travel.Y", [False, 1.0], "kinematics.travel.Y: must be a number (got False)"),
    ("kinematics.travel.Y", [0.0, 1e12], "kinematics.travel.Y: 1e+12 is above 100000"),
    ("kinematics.travel.Y", [-2e5, 10.0], "kinematics.travel.Y: -200000 is below -100000"),
    ("kinematics.travel.Y", [5.0, 5.0], "kinematics.travel.Y: min 5 must be below max 5"),
    ("kinematics.travel.Y", [6.0, 5.0], "kinematics.travel.Y: min 6 must be below max 5"),
    ("kinematics.reference", KeyError, "kinematics.reference: missing"),
    ("kinematics.reference", [0.0, 0.0], "kinematics.reference: must be three numbers x, y, z "
                                         "mm"),
    ("kinematics.reference", "0", "kinematics.reference: must be three numbers x, y, z mm"),
    ("kinematics.reference", [0.0, 1200.5, 0.0], "kinematics.reference.Y: 1200.5 is above "
                                                 "1200"),
    ("kinematics.reference", [0.0, 0.0, -1001.0], "kinematics.reference.Z: -1001 is below "
                                                  "-1000"),
    ("kinematics.basis", "fourier", "kinematics.basis: 'fourier' is not one of legendre, "
                                    "bspline"),
    ("basis", "fourier", "basis: 'fourier' is not one of legendre, bspline"),
    ("basis", "bspline", "basis: 'bspline' differs from kinematics.basis 'legendre'"),
    ("kinematics.spans", 0, "kinematics.spans: must be an integer in 1..50 (got 0)"),
    ("kinematics.spans", 51, "kinematics.spans: must be an integer in 1..50 (got 51)"),
    ("kinematics.spans", 4.0, "kinematics.spans: must be an integer in 1..50 (got 4.0)"),
    ("kinematics.spans", True, "kinematics.spans: must be an integer in 1..50 (got True)"),
    ("kinematics.pitch", 5.0, "kinematics.pitch: must map X, Y, Z to a pitch in mm (or be "
                              "null)"),
    ("kinematics.pitch", {"X": 1.0, "Y": 1.0}, "kinematics.pitch: must map X, Y, Z to a pitch "
                                               "in mm (or be null)"),
    ("kinematics.pitch.Y", "a", "kinematics.pitch.Y: must be a number (got 'a')"),
    ("kinematics.pitch.Y", -1.0, "kinematics.pitch.Y: -1 is below 0"),
    ("kinematics.pitch.Y", 1200.5, "kinematics.pitch.Y: 1200.5 is above 1200"),
    ("kinematics.pitch.Y", 0.0, "kinematics.pitch.Y: 0 mm gives more than 10001 nodes over "
                                "the travel 0..1200 mm"),
    ("kinematics.pitch.Z", 0.0999, "kinematics.pitch.Z: 0.0999 mm gives more than 10001 nodes "
                                   "over the travel -1000..0 mm"),
    ("kinematics.pitch", {"X": 1.0, "Y": 1.0, "Z": 50.0}, "kinematics.pitch: the grid would "
                                                          "have 37856721 nodes (at most "
                                                          "2000000)"),
    # degree, parameters
    ("degree", KeyError, "degree: missing"),
    ("degree", 1, "degree: must be an integer in 2..12 (got 1)"),
    ("degree", 13, "degree: must be an integer in 2..12 (got 13)"),
    ("degree", 2.0, "degree: must be an integer in 2..12 (got 2.0)"),
    ("parameters", KeyError, "parameters: missing"),
    ("parameters", {"EXX": 1}, "parameters: must be a list"),
    ("parameters.0", 5, "parameters[0]: must be an object"),
    ("parameters.0.name", KeyError, "parameters[0].name: missing"),
    ("parameters.0.order", KeyError, "parameters[0].order: missing"),
    ("parameters.0.value", KeyError, "parameters[0].value: missing"),
    ("parameters.0.name", "EQQ", "parameters[0].name: unknown parameter 'EQQ'"),
    ("parameters.0.name", "E" * 50, "parameters[0].name: unknown parameter '" + "E" * 39),
    ("parameters.0.order", 0, "parameters[0].order: must be an integer in 1..2 (got 0)"),
    ("parameters.0.order", 3, "parameters[0].order: must be an integer in 1..2 (got 3)"),
    ("parameters.2.order", 1, "parameters[2].order: must be an integer in 2..2 (got 1)"),
    ("parameters.33.order", 1, "parameters[33].order: must be an integer in 0..0 (got 1)"),
    ("parameters.36.order", 1, "parameters[36].order: must be an integer in 0..0 (got 1)"),
    ("parameters.1.order", 1, "parameters[1]: EXX order 1 given twice"),
    ("parameters.0.value", 10.5, "parameters[0].value: 10.5 is above 10"),
    ("parameters.0.value", -10.5, "parameters[0].value: -10.5 is below -10"),
    ("parameters.0.value", "1", "parameters[0].value: must be a number (got '1')"),
    ("parameters.0.value", None, "parameters[0].value: must be a number (got None)"),
    ("covariance", KeyError, "covariance: missing"),
    ("covariance", [[1.0]], f"covariance: must be a {N} x {N} matrix (one row per parameter)"),
    ("covariance", "I", f"covariance: must be a {N} x {N} matrix (one row per parameter)"),
    ("covariance.3", [0.0] * (N - 1), f"covariance: must be a {N} x {N} matrix (one row per "
                                      "parameter)"),
    ("covariance.3", 0.0, f"covariance: must be a {N} x {N} matrix (one row per parameter)"),
    ("covariance.3", ["a"] * N, "covariance[3]: must be a number (got 'a')"),
    ("covariance", [[0.0] * N] * (N + 1), f"covariance: must be a {N} x {N} matrix (one row "
                                          "per parameter)"),
    ("covariance", [[0.0] * N] * (N - 1), f"covariance: must be a {N} x {N} matrix (one row "
                                          "per parameter)"),
    ("fixed", [], "fixed: must map parameter labels to reasons (text)"),
    ("fixed", {"EXZ[P2]": 1}, "fixed: must map parameter labels to reasons (text)"),
    ("fit", KeyError, "fit: missing"),
    ("fit", [1], "fit: must be an object"),
    ("fit.chi2", KeyError, "fit.chi2: missing"),
    ("fit.chi2", -1.0, "fit.chi2: -1 is below 0"),
    ("fit.dof", KeyError, "fit.dof: missing"),
    ("fit.dof", -1, "fit.dof: must be an integer in 0..1000000000 (got -1)"),
    ("fit.dof", 10**9 + 1, "fit.dof: must be an integer in 0..1000000000 (got 1000000001)"),
    ("fit.residual_max_mm", 10.5, "fit.residual_max_mm: 10.5 is above 10"),
    ("fit.residual_rms_mm", -1.0, "fit.residual_rms_mm: -1 is below 0"),
    ("fit.residual_rms_mm", "0", "fit.residual_rms_mm: must be a number (got '0')"),
    ("fit.type_b_factor", [[1e-4]], f"fit.type_b_factor: must be a list of {N} rows (one per "
                                    "parameter)"),
    ("fit.type_b_factor", 1e-4, f"fit.type_b_factor: must be a list of {N} rows (one per "
                                "parameter)"),
    ("fit.type_b_factor", [[1e-4]] * (N - 1) + [[1e-4, 0.0]],
     "fit.type_b_factor: every row must be a list of the same 1 to 16 numbers"),
    ("fit.type_b_factor", [[]] * N, "fit.type_b_factor: every row must be a list of the same "
                                    "1 to 16 numbers"),
    ("fit.type_b_factor", [[0.0] * 17] * N, "fit.type_b_factor: every row must be a list of "
                                            "the same 1 to 16 numbers"),
    ("fit.type_b_factor", [1.0] * N, "fit.type_b_factor: every row must be a list of the same "
                                     "1 to 16 numbers"),
    ("fit.type_b_factor", [[11.0]] * N, "fit.type_b_factor: 11 is above 10"),
    ("fit.type_b_factor", [[-11.0]] * N, "fit.type_b_factor: -11 is below -10"),
    # the measured range
    ("measured_range_mm", [1], "measured_range_mm: must map X, Y, Z to [min, max] mm"),
    ("measured_range_mm", {"X": [0.0, 1.0]}, "measured_range_mm: must map X, Y, Z to [min, "
                                             "max] mm"),
    ("measured_range_mm", {"X": [0.0, 1.0], "Y": [0.0, 1.0], "Z": [-1.0, 0.0], "W": [0, 1]},
     "measured_range_mm: must map X, Y, Z to [min, max] mm"),
    ("measured_range_mm", {"X": [0.0], "Y": [0.0, 1.0], "Z": [-1.0, 0.0]},
     "measured_range_mm.X: must be [min, max] mm"),
    ("measured_range_mm", {"X": [0.0, 1.0], "Y": 5, "Z": [-1.0, 0.0]},
     "measured_range_mm.Y: must be [min, max] mm"),
    ("measured_range_mm", {"X": [0.0, 1.0], "Y": [0.0, 1.0], "Z": [-1001.0, 0.0]},
     "measured_range_mm.Z: -1001 is below -1000"),
    ("measured_range_mm", {"X": [0.0, 1501.0], "Y": [0.0, 1.0], "Z": [-1.0, 0.0]},
     "measured_range_mm.X: 1501 is above 1500"),
    ("measured_range_mm", {"X": [9.0, 8.0], "Y": [0.0, 1.0], "Z": [-1.0, 0.0]},
     "measured_range_mm.X: min 9 above max 8"),
]


@pytest.mark.parametrize(("key", "value", "message"), CASES)
def test_each_refusal_in_one_line(tmp_path, key, value, message):
    assert refusal(tmp_path, changed(key, value)) == message


def test_what_is_accepted_at_the_limits(tmp_path):
    """The limits themselves read: 10 mm / rad, a travel of ±100 m, 10001 nodes on an axis,
    2 000 000 on the grid, spans 1 and 50, degree 12, 16 Type B columns, a measured range of
    one position, the reference at either end."""
    assert MAX_VALUE == 10.0 and MAX_TRAVEL_MM == 1e5 and MAX_AXIS_NODES == 10_001
    assert MAX_GRID_NODES == 2_000_000 and MAX_TYPE_B_COLUMNS == 16
    ok = [("parameters.0.value", 10.0), ("parameters.0.value", -10.0),
          ("kinematics.spans", 1), ("kinematics.spans", 50), ("degree", 12),
          # 1000 / 0.1 + 1 = 10001 nodes along Z (2 along X, 2 along Y)
          ("kinematics.pitch", {"X": 1500.0, "Y": 1200.0, "Z": 0.1}),
          ("kinematics.pitch", {"X": 1500 / 999, "Y": 1200 / 999, "Z": 1000.0}),  # 2e6 nodes
          ("kinematics.pitch.Y", 1200.0), ("kinematics.pitch.Y", 0.5),
          ("kinematics.reference", [1500.0, 1200.0, -1000.0]),
          ("fit.type_b_factor", [[0.0] * 16] * N), ("fit.type_b_factor", [[10.0]] * N),
          ("fit.chi2", 0), ("fit.dof", 0), ("fit.dof", 10**9), ("fit.residual_max_mm", 10.0),
          ("measured_range_mm", {"X": [5.0, 5.0], "Y": [0.0, 1200.0], "Z": [-1000.0, 0.0]}),
          ("fixed", {}), ("machine", "tab\tseparated")]
    for key, value in ok:
        _, data = reads(tmp_path, changed(key, value))
        assert data == changed(key, value), key
    big = changed("kinematics.travel", {"X": [-1e5, 1e5], "Y": [0.0, 1200.0],
                                        "Z": [-1000.0, 0.0]})
    big["kinematics"]["pitch"] = None
    assert reads(tmp_path, big)[0].kinematics.travel["X"] == (-1e5, 1e5)
    too_many = changed("kinematics.pitch", {"X": 1500 / 999, "Y": 1200 / 999, "Z": 500.0})
    assert refusal(tmp_path, too_many) == ("kinematics.pitch: the grid would have 3000000 "
                                           "nodes (at most 2000000)")
    # B-splines: orders up to spans + 2
    bs = changed("kinematics.basis", "bspline")
    bs["basis"] = "bspline"
    bs["kinematics"]["spans"] = 1
    bs["parameters"][1]["order"] = 3  # EXX[P3] with 1 + 2
    assert reads(tmp_path, bs)[0].params[1].order == 3
    bs["parameters"][1]["order"] = 4
    assert refusal(tmp_path, bs) == "parameters[1].order: must be an integer in 1..3 (got 4)"
    bs["parameters"][1]["order"] = 3
    for spans in (1, 3, 50):  # the file's spans are the kinematics' (the default is 4)
        bs["kinematics"]["spans"] = spans
        assert reads(tmp_path, bs)[0].kinematics.spans == spans


def test_text_that_is_no_model(tmp_path):
    assert refusal(tmp_path, raw="") == "the file is empty: not a model.json"
    assert refusal(tmp_path, raw="  \n ") == "the file is empty: not a model.json"
    assert refusal(tmp_path, raw="x,y,z\n1,2,3\n") == (
        "line 1: not JSON (Expecting value; column 1): not a model.json (a CSV table?)")
    assert refusal(tmp_path, raw="# a plan\n\n[machine]\nname = 'm'\n") == (
        "line 1: not JSON (Expecting value; column 1): not a model.json (a TOML plan or "
        "machine file?)")
    assert refusal(tmp_path, raw='{"a": 1,\n "b": }') == (
        "line 2: not JSON (Expecting value; column 7): not a model.json")
    assert refusal(tmp_path, raw=b"\x89HDF\r\n\x1a\n\x00") == (
        "line 1: not UTF-8 text (byte 0x89): not a model.json (an HDF5 file: a volmap "
        "session?)")
    assert refusal(tmp_path, raw=b'{"a":\n\n "\xff"}') == (
        "line 3: not UTF-8 text (byte 0xff): not a model.json")
    assert refusal(tmp_path, raw="[1, 2]") == (
        "not a volmap error map (schema must be 'volmap.errormap')")
    assert refusal(tmp_path, raw="[NaN]") == "0: not a finite number (NaN or Infinity)"
    assert refusal(tmp_path, raw="Infinity") == "(top level): not a finite number (NaN or " \
                                               "Infinity)"
    assert refusal(tmp_path, raw="[" * 100_000 + "]" * 100_000).startswith(
        "not a readable model.json: ")
    with pytest.raises(InputError, match=r"^[^\n]*nope\.json: model file not found$"):
        read_model(tmp_path / "nope.json")
    with pytest.raises(InputError, match=r": cannot read the file \([^\n]+\)$"):
        read_model(tmp_path)


@pytest.mark.parametrize(("text", "kind"), [
    ('{"a": 1', ""), ("  [1, 2", ""), ("a = 1\n", " (a TOML plan or machine file?)"),
    ("# x\n[axes.X]\n", " (a TOML plan or machine file?)"), ('"k" = 2', " (a TOML plan or "
                                                              "machine file?)"),
    ("x,y,z\n", " (a CSV table?)"), ("# c\n\n  x,y,z", " (a CSV table?)"), ("x,y\n", ""),
    ("hello", ""), ("", ""), ("#\n" * 200 + "a = 1", ""), ("#\n" * 199 + "a = 1",
                                                           " (a TOML plan or machine file?)"),
    ("  [machine]\nname = 1", ""), ('{"a": 1, "b": 2, "c"', ""), ("[1, 2, 3", ""),
    ("  # a, b, c\nx = 1", " (a TOML plan or machine file?)")])
def test_kind_of_text(text, kind):
    assert _kind_of_text(text) == kind


def test_first_bad_names_the_key():
    assert _first_bad({"a": [1.0, {"b": float("nan")}]}) == (
        "a[1].b", "not a finite number (NaN or Infinity)")
    assert _first_bad([[0.0, float("inf")]]) == ("0[1]", "not a finite number (NaN or "
                                                         "Infinity)")
    assert _first_bad({"a": "ok", "b": "x\u2028y"}) == (
        "b", "contains a line separator (U+2028); control characters and line breaks are not "
             "allowed in text")
    assert _first_bad({"a": {"k\x00": 1}}) == (
        "a.k\\x00", "key contains a NUL (U+0000); control characters and line breaks are not "
                    "allowed in text")
    assert _first_bad({"\n": 1}) == ("\\x0a", "key contains a line feed (U+000A); control "
                                              "characters and line breaks are not allowed in "
                                              "text")
    assert _first_bad({"a": 1, "b": [True, None, "t\tab"]}) is None
    with pytest.raises(_Bad) as info:
        validate([1])
    assert info.value.args == ("(top level)", "must be an object")


def test_a_key_with_a_line_break_is_named_in_one_line(tmp_path):
    """A key of model.json holding a line feed was named as it is: the refusal took two lines
    (issue 11: one line). It is now named with the character escaped."""
    data = changed("fixed", {"EXZ[P2]\nEYY": "x"})
    assert refusal(tmp_path, data) == (
        "fixed.EXZ[P2]\\x0aEYY: key contains a line feed (U+000A); control characters and "
        "line breaks are not allowed in text")


@pytest.mark.parametrize("key", ["fit.chi2", "parameters.0.value", "kinematics.travel.Y",
                                 "fit.residual_max_mm", "covariance.0"])
def test_an_integer_too_large_for_a_float_is_refused_in_one_line(tmp_path, key):
    """JSON allows integer literals of any length; Python reads one of 401 digits as an int
    that float() cannot take (OverflowError: it was a traceback)."""
    huge = "1" + "0" * 400
    marker = 123456789.25
    if key == "kinematics.travel.Y":
        data, where = changed(key, [0.0, marker]), "kinematics.travel.Y"
    elif key == "covariance.0":
        row = [0.0] * N
        row[0] = marker
        data, where = changed(key, row), "covariance[0]"
    else:
        data, where = changed(key, marker), key.replace(".0.", "[0].")
    raw = json.dumps(data).replace(repr(marker), huge)
    assert huge in raw
    assert refusal(tmp_path, raw=raw) == (
        f"{where}: must be a finite number (got an integer too large for a float)")


def test_a_covariance_scale_too_large_for_a_float_is_taken_as_one(tmp_path):
    raw = json.dumps(changed("fit.covariance_scale", 123456789.25)).replace(
        "123456789.25", "1" + "0" * 400)
    path = tmp_path / "model.json"
    path.write_text(raw, encoding="utf-8")
    assert read_model(path)[0].cov_scale == 1.0


# ------------------------------------------------------------------ read_model's edges


def test_where_the_first_bad_byte_is_counted_from(tmp_path):
    """The line of a byte that is not UTF-8 is 1 + the line feeds before it, counted from the
    file's first byte (a file that starts with a line feed has the byte on line 2)."""
    assert refusal(tmp_path, raw=b"\n\xfe") == (
        "line 2: not UTF-8 text (byte 0xfe): not a model.json")
    assert refusal(tmp_path, raw=b"\n\n{\n\xc3(") == (
        "line 4: not UTF-8 text (byte 0xc3): not a model.json")


def test_a_folder_is_named_with_the_system_reason(tmp_path):
    """The reason is the system's own words for the error (errno's text), not the exception's
    whole repr."""
    with pytest.raises(InputError) as info:
        read_model(tmp_path)
    assert str(info.value) == f"{tmp_path}: cannot read the file ({os.strerror(errno.EISDIR)})"


def test_an_integer_literal_python_cannot_read_is_refused_in_one_line(tmp_path):
    """Python reads at most 4300 digits of an integer literal (ValueError from json.loads)."""
    text = refusal(tmp_path, raw=json.dumps(GOOD).replace('"dof": 20', '"dof": ' + "1" * 5000))
    assert text.startswith("not a readable model.json: Exceeds the limit (4300 digits)")


def test_a_value_nested_too_deeply_to_check_is_refused_in_one_line(tmp_path, monkeypatch):
    """A parser that takes deeper nesting than the checks' recursion (Python 3.12's json has
    its own C stack limit): the parsed value, built here without recursion, 5000 lists deep."""
    deep: list = []
    for _ in range(5000):
        deep = [deep]
    monkeypatch.setattr(json, "loads", lambda text: deep)
    assert refusal(tmp_path, raw="[]") == "not a readable model.json: nested too deeply"


def test_the_machine_name_may_be_left_out(tmp_path):
    m, data = reads(tmp_path, changed("machine", KeyError))
    assert "machine" not in data and m.params == M.params


def test_a_covariance_scale_below_one_is_kept(tmp_path):
    """Any finite positive scale is the file's (a Birge ratio below one is possible); only
    0, negative, non-numbers and the absurd are taken as 1."""
    for value in (0.5, 1e-300):
        assert reads(tmp_path, changed("fit.covariance_scale", value))[0].cov_scale == value


def test_model_json_is_read_as_utf8_whatever_the_locale(tmp_path, monkeypatch):
    """model.json is UTF-8 (docs/errormap.md) on a machine whose locale is not (Windows'
    cp1252, a POSIX C locale): a file written by hand or by another tool with "ä" and "µ" as
    UTF-8 bytes reads. The locale's encoding is ASCII here: pathlib asks io.text_encoding for
    it when no encoding is given (checked first, so that the test cannot pass by not
    simulating). volmap itself writes the name escaped (json's \\u00e4): pure ASCII."""
    real = io.text_encoding
    monkeypatch.setattr(io, "text_encoding",
                        lambda encoding, stacklevel=2: real(encoding) if encoding else "ascii")
    with pytest.raises(UnicodeEncodeError):
        (tmp_path / "probe.txt").write_text("\u00e4")
    name = "Fr\u00e4se 3 (\u00b15 \u00b5m)"
    path = tmp_path / "model.json"
    path.write_bytes(json.dumps(changed("machine", name), ensure_ascii=False).encode("utf-8"))
    assert b'"machine": "Fr\xc3\xa4se 3 (\xc2\xb15 \xc2\xb5m)"' in path.read_bytes()
    assert read_model(path)[1]["machine"] == name
    write_model(M, name, path)
    assert path.read_bytes().isascii() and b'"machine": "Fr\\u00e4se 3' in path.read_bytes()
    assert read_model(path)[1]["machine"] == name


def test_validate_refuses_a_value_that_is_not_finite():
    """read_model refuses NaN and Infinity before validate (_first_bad); validate refuses them
    on its own too, naming the key."""
    for key, where in (("fit.chi2", "fit.chi2"), ("parameters.0.value", "parameters[0].value"),
                       ("kinematics.travel.Y", "kinematics.travel.Y")):
        for bad in (float("nan"), float("inf")):
            data = changed(key, [0.0, bad] if key == "kinematics.travel.Y" else bad)
            with pytest.raises(_Bad) as info:
                validate(data)
            assert info.value.args == (where, f"must be a finite number (got {bad})")


def test_a_key_with_a_control_character_is_shown_cut_at_40_characters():
    why = ("key contains a NUL (U+0000); control characters and line breaks are not allowed "
           "in text")
    # 36 characters and the 4 of the escape: shown whole; one more: cut to 39 and "…"
    assert _first_bad({"a": {"k" * 36 + "\x00": 1}}) == ("a." + "k" * 36 + "\\x00", why)
    assert _first_bad({"a": {"k" * 37 + "\x00": 1}}) == ("a." + "k" * 37 + "\\x…", why)
    assert _first_bad({"k" * 60 + "\x00": 1}) == ("k" * 39 + "…", why)


def test_first_bad_passes_over_the_leaves(monkeypatch):
    """The walk calls itself for the containers and the texts only, not for each number, None
    or bool (a covariance of 39 x 39 numbers: 41 calls, not 1562), and still finds a bad text
    among them."""
    from app.errormap import io as model_io

    calls = []
    real = model_io._first_bad

    def counted(node, key=""):
        calls.append(key)
        return real(node, key)

    monkeypatch.setattr(model_io, "_first_bad", counted)
    assert counted({"a": [1, 2.5, None, True, -0.0, [3, 4.0]], "b": {"c": 7}}) is None
    assert calls == ["", "a", "a[5]", "b"]
    calls.clear()
    assert counted({"cov": [[0.0] * N] * N}) is None
    assert len(calls) == 2 + N
    calls.clear()
    assert counted({"a": [1, 2.0, None, "x\ty", "z\x07"]}) == (
        "a[4]", "contains a control character (U+0007); control characters and line breaks are "
                "not allowed in text")
