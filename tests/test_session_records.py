"""One record of what a session holds, used by every stage (review 3, findings 9 and 10).

Through the real command line: the demo's readings exported to a measurement table
(``volmap export --format csv``), edited as a user's own table would be, imported, mapped
and exported again.

- Finding 9: an imported ``machine_temperature`` column is the session's machine temperature
  for the map's correction, its U and verdict, the machine state and the exports' THERMAL
  BASIS alike. Truth: the correction a map applies is a common scale −α (T − 20 °C) of the
  measured errors (app/errormap/thermal.py eq. 2), which the fit takes up exactly as a slope of
  EXX, EYY, EZZ; held against the demo's own map of the same readings (corrected with the
  20.004 °C the simulator recorded), the slopes differ by −α (T_column − T_demo).
- Finding 10: the tracker scale u the run recorded (``tracker_scale_u_ppm``, a
  ``# tracker_scale_u_ppm:`` line after the round trip) is the map's, with the plan as the
  fallback. Truth: the demo's own map of the same readings with the plan's 0.15 ppm — the same
  scale term in U to rounding.
"""

from __future__ import annotations

import io
import json
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.cli.map_budget import Budget
from app.errormap.io import read_model
from procedures.machine import load_machine


def volmap(*args) -> tuple[int, str]:
    """``volmap ARGS`` through the real entry point; (exit status, stdout and stderr)."""
    buf = io.StringIO()
    with redirect_stdout(buf), redirect_stderr(buf), pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    code = info.value.code
    return (0 if code is None else int(code)), buf.getvalue()


@pytest.fixture(scope="module")
def exported(demo_run, tmp_path_factory) -> tuple[list[str], list[str], Path]:
    """(the demo's table's metadata lines, its header and rows, the demo folder)."""
    demo = demo_run(1).out
    root = tmp_path_factory.mktemp("records")
    full = root / "full.csv"
    assert volmap("export", demo / "session.h5", "--format", "csv", "-o", full)[0] == 0
    lines = full.read_text(encoding="utf-8").splitlines()
    return [ln for ln in lines if ln.startswith("#")], \
        [ln for ln in lines if not ln.startswith("#")], demo


def table_with(exported, folder: Path, meta_out=(), meta_in=(), column: float | None = None,
               name: str = "t") -> Path:
    """The demo's table without the metadata lines starting with ``meta_out``, with the lines
    ``meta_in``, and a ``machine_temperature`` column of ``column`` °C; imported with the
    demo's machine file, mapped at degree 3 (the demo's). Returns the map folder."""
    meta, body, demo = exported
    meta = [ln for ln in meta if not ln.startswith(tuple(meta_out))] + list(meta_in)
    if column is not None:
        body = [body[0] + ",machine_temperature"] + [b + f",{column}" for b in body[1:]]
    csv = folder / f"{name}.csv"
    csv.write_text("\n".join(meta + body) + "\n", encoding="utf-8")
    code, out = volmap("import", csv, "-o", folder / f"{name}.h5", "--machine",
                       demo / "machine.toml")
    assert code == 0, out
    code, out = volmap("map", folder / f"{name}.h5", "--degree", 3)
    assert code == 0, out
    return folder / f"{name}.map"


def summary_of(map_dir: Path) -> dict:
    return json.loads((map_dir / "summary.json").read_text(encoding="utf-8"))


def scale_slope_ppm(map_dir: Path, name: str, travel) -> float:
    """Mean slope of component ``name`` over its axis' travel, ppm."""
    m, _ = read_model(map_dir / "model.json")
    lo, hi = travel
    v, _ = m.component(name, np.array([lo, hi], float))
    return float((v[1] - v[0]) / (hi - lo)) * 1e6


NO_LINES = ("# machine_temperature",)


def test_an_imported_temperature_column_corrects_the_map_and_completes_its_u(exported,
                                                                            tmp_path) -> None:
    """A column of 22.0 °C with a '# machine_temperature_u_c: 0.1' line (no other machine
    temperature line): the map is corrected with 22.0 °C, the correction is in U, the machine
    state and the THERMAL BASIS say the same, and no gap names the machine temperature."""
    map_dir = table_with(exported, tmp_path, NO_LINES, ["# machine_temperature_u_c: 0.1"],
                         22.0)
    s = summary_of(map_dir)
    demo = exported[2]
    alpha = load_machine(demo / "machine.toml").expansion.value[0]
    src = s["thermal"]["temperature_source"]
    assert s["thermal"]["corrected"] and s["thermal"]["propagated"]
    assert src["kind"] == "recorded" and src["readings"] == 540
    assert src["source"] == "the table's machine_temperature column"
    assert s["thermal"]["temperature_u_c"]["X"] == pytest.approx(0.1)  # span 0: no drift
    assert s["thermal"]["correction_ppm"]["X"] == pytest.approx(-alpha * 2.0)
    assert s["machine_state"]["thermal"]["corrected"] is True
    assert s["machine_state"]["thermal"]["temperature_c"] == {a: 22.0 for a in "XYZ"}
    assert not [g for g in s["decision_rule"]["missing"] if "temperature" in g]
    # truth: the correction is a scale the fit takes up as the positioning slopes
    demo_t = float(next(ln for ln in exported[0] if ln.startswith(
        "# machine_temperature_mean_c:")).split(":", 1)[1])
    travel = load_machine(demo / "machine.toml").travel
    for name, axis in (("EXX", "X"), ("EYY", "Y"), ("EZZ", "Z")):
        d = scale_slope_ppm(map_dir, name, travel[axis]) \
            - scale_slope_ppm(demo / "map", name, travel[axis])
        assert d == pytest.approx(-alpha * (22.0 - demo_t), abs=1e-3), name
    code, out = volmap("export", map_dir.with_suffix(".h5"), "--format", "grid", "-o",
                       tmp_path / "grid")
    assert code == 0, out
    readme = (tmp_path / "grid" / "README.txt").read_text(encoding="utf-8")
    basis = next(ln for ln in readme.splitlines() if ln.startswith("THERMAL BASIS"))
    assert "at 20 C (ISO 1): corrected from scales at 22.00 C" in basis, basis


def test_a_column_without_its_u_is_recorded_everywhere_and_says_why_not_corrected(
        exported, tmp_path) -> None:
    """Without a u of the column (no line, no plan): the map is not corrected, and every part
    of summary.json calls the temperature recorded — none says "not recorded"."""
    s = summary_of(table_with(exported, tmp_path, NO_LINES, (), 22.0))
    text = json.dumps(s)
    assert "machine temperature not recorded" not in text
    assert s["machine_state"]["thermal"] == {"corrected": False,
                                             "reference_temperature_c": 20.0,
                                             "temperature_c": {a: 22.0 for a in "XYZ"}}
    assert s["thermal"]["temperature_source"]["source"] == \
        "the table's machine_temperature column"
    assert ("machine temperature recorded, its thermometer's u not stated ([conditions] "
            "thermometer_u_c)") in s["decision_rule"]["missing"]


def test_the_runs_temperature_lines_come_before_a_disagreeing_column(exported,
                                                                      tmp_path) -> None:
    """A table with both the run's '# machine_temperature_*' lines (20.004 °C) and a column
    of 22.0 °C: the lines are the record, the map warns naming both."""
    s = summary_of(table_with(exported, tmp_path, (), (), 22.0))
    assert s["thermal"]["temperature_source"]["source"] == "simulator (SIM:TEMP?)"
    assert s["thermal"]["temperature_c"]["X"] == pytest.approx(20.004, abs=0.001)
    said = [w for w in s["warnings"] if "machine_temperature column" in w]
    assert len(said) == 1 and "22.00 °C" in said[0] and "the record is used" in said[0]


def test_the_recorded_tracker_scale_u_survives_an_export_import_round_trip(exported,
                                                                            tmp_path) -> None:
    """The demo's table as exported, imported without a plan: the map's U has the 0.15 ppm
    the run recorded, says where it came from, and its scale term is the demo map's."""
    map_dir = table_with(exported, tmp_path)
    s = summary_of(map_dir)
    demo = summary_of(exported[2] / "map")
    assert s["scale_type_b"]["u_ppm"] == demo["scale_type_b"]["u_ppm"] == 0.15
    assert s["scale_type_b"]["source"].startswith("the session's record")
    assert s["scale_type_b"]["volumetric_u_max_mm"] == pytest.approx(
        demo["scale_type_b"]["volumetric_u_max_mm"], rel=1e-6)
    assert not [g for g in s["decision_rule"]["missing"] if "scale" in g]
    row = next(r for r in s["uncertainty_contents"]["included"] if r["name"] == "tracker scale")
    assert "0.15 ppm (from the session's record" in row["what"]


def test_a_table_without_the_line_has_no_scale_u(exported, tmp_path) -> None:
    """Without the line (and no plan) nothing states it: the gap is named, no default."""
    s = summary_of(table_with(exported, tmp_path, ("# tracker_scale_u_ppm",)))
    assert "scale_type_b" not in s
    assert "tracker scale u not stated ([tracker] scale_u_ppm)" in s["decision_rule"]["missing"]


@pytest.mark.parametrize("value", ["abc", "-0.1", "150", "nan"])
def test_a_bad_recorded_scale_u_is_refused_in_one_line(exported, tmp_path, value) -> None:
    meta, body, demo = exported
    meta = [ln if not ln.startswith("# tracker_scale_u_ppm") else
            f"# tracker_scale_u_ppm: {value}" for ln in meta]
    (tmp_path / "bad.csv").write_text("\n".join(meta + body) + "\n", encoding="utf-8")
    assert volmap("import", tmp_path / "bad.csv", "-o", tmp_path / "bad.h5", "--machine",
                  demo / "machine.toml")[0] == 0
    code, out = volmap("map", tmp_path / "bad.h5", "--degree", 3)
    assert code == 2 and out.count("\n") == 1 and "Traceback" not in out, out
    assert out.startswith("volmap: error: ") and "tracker_scale_u_ppm" in out
    assert not (tmp_path / "bad.map" / "summary.json").exists()


def test_the_session_and_its_plan_disagreeing_uses_the_larger_and_warns(demo_run) -> None:
    """A session whose record (0.15 ppm) and plan (0.40 ppm) differ — the run copies the plan
    into its record, so only an edited session has this: the larger, 0.40 ppm, is in U, with
    a warning naming both; the plan alone is the fallback."""
    from app.session import read_session, session_to_table

    run = demo_run(1)
    stored = read_session(run.out / "session.h5")
    table = session_to_table(run.out / "session.h5")
    machine = load_machine(run.out / "machine.toml")
    plan = stored.plan_text.replace("scale_u_ppm = 0.15", "scale_u_ppm = 0.40")
    assert plan != stored.plan_text
    b = Budget.of(plan, machine, "s.h5", table.metadata, table.frame)
    assert b.scale.u_ppm == 0.40 and "0.15 ppm" in b.scale.source
    said = [w for w in b.warnings if w.startswith("tracker scale u")]
    assert said == ["tracker scale u: the session records 0.15 ppm, its plan's [tracker] "
                    "scale_u_ppm states 0.4 ppm: the larger, 0.4 ppm, is in U (give the "
                    "certificate's value in both)"]
    meta = {k: v for k, v in table.metadata.items() if k != "tracker_scale_u_ppm"}
    b = Budget.of(plan, machine, "s.h5", meta, table.frame)
    assert b.scale.u_ppm == 0.40 and b.scale.source == "the plan's [tracker] scale_u_ppm"
    assert not [w for w in b.warnings if w.startswith("tracker scale u")]
