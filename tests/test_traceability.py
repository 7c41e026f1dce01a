"""Traceability, temperature and the scope of u (review findings 3, 4, 5), through the real run.

``volmap run`` against the simulators (:class:`~drivers.sim.world.World`, the tracker given
an identity of its own), then ``volmap solve``, ``volmap map`` and ``volmap report``: the
session's metadata hold what the tracker answered to ``*IDN?``, the machine file's serial,
the software's version and commit and the plan's ``[tracker]`` calibration; the report and
summary.json say what the uncertainty contains and what not. Truth: the identity the test
gave the simulated tracker, ``git rev-parse HEAD`` of the source, the files the test wrote.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from app import provenance
from app.journal import Journal, read_journal
from app.session import read_session
from drivers.sim.world import World
from reports.traceability import NO_CALIBRATION
from tests.test_run import TIME_SCALE, plan_text, volmap, write_plan

#: pytest-xdist (``--dist loadgroup``): the module on one worker, so that its module fixture
#: (the traced run (run, solve, map, report))
#: is made once, not once per worker that runs one of its tests
pytestmark = pytest.mark.xdist_group("traceability")

ROOT = Path(__file__).resolve().parents[1]
IDENTITY = ("Acme Metrology", "AT-960", "SN4711", "2.3.1")
TRACKER_TABLE = """
[tracker]
certificate = "DAkkS D-K-12345 0042/26"
calibrated_by = "Kalibrierlabor Muster GmbH"
calibrated = 2026-03-01
calibration_due = "2027-03-01"
scale_u_ppm = 0.2
"""
OFFSETS = """
[[offsets]]
name = "T2"
t = [100.0, 0.0, -100.0]

[[offsets]]
name = "T3"
t = [0.0, 100.0, -100.0]
"""


def _run(folder: Path, extra: str = "", identity=IDENTITY) -> Path:
    """One unattended run of the small plan (three offsets) + ``extra``; its session."""
    plan = write_plan(folder)
    text = plan_text().replace("\n[[stations]]", OFFSETS + "\n[[stations]]", 1)
    plan.write_text(text + extra, encoding="utf-8")
    session = folder / "session.h5"
    with World(seed=3, time_scale=TIME_SCALE) as world:
        world.tracker.identity = identity
        a = world.addresses
        assert volmap("run", plan, "--machine", a.machine_url, "--tracker", a.tracker_url,
                      "--session", session, "--yes") == 0
    return session


def _git_head() -> str | None:
    if shutil.which("git") is None:
        return None
    done = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=False)
    return done.stdout.strip() if done.returncode == 0 else None


@pytest.fixture(scope="module")
def traced(tmp_path_factory) -> dict:
    """A run with [tracker] given, solved, mapped, reported."""
    folder = tmp_path_factory.mktemp("traced")
    session = _run(folder, TRACKER_TABLE)
    assert volmap("solve", session) == 0
    assert volmap("map", session, "--degree", "2", "--out", folder / "map") == 0
    assert volmap("report", session, "-o", folder / "report.html") == 0
    return {"session": session, "folder": folder,
            "report": (folder / "report.html").read_text(encoding="utf-8"),
            "summary": json.loads((folder / "map" / "summary.json").read_text())}


def visible(page: str) -> str:
    """The report's text outside scripts, unescaped, whitespace collapsed."""
    text = re.sub(r"<script.*?</script>", " ", page, flags=re.S)
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", text)).split())


def test_run_records_identity_serial_software_and_calibration(traced) -> None:
    meta = read_session(traced["session"]).metadata
    assert (meta["tracker_maker"], meta["tracker_model"], meta["tracker_serial"],
            meta["tracker_firmware"]) == IDENTITY
    assert meta["machine_serial"] == "SIM-DEMO"  # the demo machine file's [machine] serial
    assert meta["software"] == "volmap 0.1.0"
    head = _git_head()
    if head is not None and (ROOT / ".git").exists():
        assert meta["software_commit"].split("+")[0] == head
    else:
        assert "not available" in meta["software_commit"]
    assert meta["tracker_certificate"] == "DAkkS D-K-12345 0042/26"
    assert meta["tracker_calibrated_by"] == "Kalibrierlabor Muster GmbH"
    assert (meta["tracker_calibrated"], meta["tracker_calibration_due"]) == ("2026-03-01",
                                                                             "2027-03-01")
    start = next(r for r in read_journal(Journal.journal_path(traced["session"]))
                 if r["type"] == "start")
    assert start["tracker_serial"] == "SN4711" and start["tracker_scale_u_ppm"] == 0.2


def test_report_states_traceability_temperature_and_scope(traced) -> None:
    text = visible(traced["report"])
    section = text[text.index("Traceability and conditions Traceability"):]
    assert "Acme Metrology AT-960, serial SN4711, firmware 2.3.1" in section
    assert "SIM-DEMO" in section
    meta = read_session(traced["session"]).metadata
    assert meta["software_commit"] in section
    assert ("The tracker's calibration certificate: DAkkS D-K-12345 0042/26, issued by "
            "Kalibrierlabor Muster GmbH, calibrated 2026-03-01, next calibration due "
            "2027-03-01.") in section
    # the run's date decides overdue / within: the simulated run happens today
    assert ("OVERDUE" in section) == (meta["started"][:10] > "2027-03-01")
    assert "Reference temperature 20 °C (ISO 1)" in section
    assert "compensated for the air by the tracker itself" in section
    assert re.search(r"Air temperature at the tracker: \d+\.\d\d … \d+\.\d\d °C", section)
    # the run recorded the simulator's machine temperature (finding 2); the machine file has
    # no [thermal] coefficient, so the map is not corrected and says why
    assert re.search(r"Machine scale temperature recorded during the run \(simulator "
                     r"\(SIM:TEMP\?\)\): \d+ readings, (19|20)\.\d{3} °C at the start",
                     section), section
    assert ("The map is not corrected to 20 °C: the run recorded the machine temperature but "
            "the machine file gives no [thermal] expansion_ppm_per_k.") in section
    scope = section[section.index("What the uncertainty contains"):]
    assert "σ = 0.1 µm + 0.15 ppm" in scope  # the plan's sigma, as map used it
    for name in ("reflector", "machine temperature", "tracker MPE"):
        assert f"NOT included {name}" in scope
    # the plan states the scale's u: propagated (test_scale_uncertainty_... checks the numbers)
    assert "included tracker scale Type B (GUM 4.3)" in scope and "0.2 ppm" in scope
    assert "NOT included tracker scale" not in scope
    assert "evaluated from the stated instrument σ (Type B, GUM 4.3)" in scope
    assert "Type A" not in text


def test_summary_json_holds_the_scope_of_u(traced) -> None:
    c = traced["summary"]["uncertainty_contents"]
    assert [i["name"] for i in c["included"]] == ["instrument noise", "adjustment", "model fit",
                                                  "tracker scale"]
    assert [i["name"] for i in c["not_included"]] == ["reflector", "machine temperature",
                                                      "tracker MPE"]
    assert "0.1 µm + 0.15 ppm" in c["included"][0]["what"]
    assert "1σ, k = 1" in c["coverage"]
    # finding 8: propagated from the stated σ, so a Type B evaluation (GUM 4.3) of the random
    # component that the χ² tests check; never "Type A" (GUM 4.2: from these data's scatter)
    assert c["type"].startswith("the random component, evaluated from the stated instrument σ "
                                "(Type B, GUM 4.3) and checked against the data by the χ² "
                                "tests"), c["type"]
    assert "Type A" not in json.dumps(c, ensure_ascii=False) and "GUM 4.2" not in c["type"]


def test_without_tracker_table_the_report_says_not_recorded(tmp_path: Path) -> None:
    session = _run(tmp_path)
    assert volmap("report", session, "-o", tmp_path / "r.html") == 0
    text = visible((tmp_path / "r.html").read_text(encoding="utf-8"))
    assert NO_CALIBRATION[0].upper() + NO_CALIBRATION[1:] in text
    assert "No network solve" in text or "What the uncertainty contains" in text
    meta = read_session(session).metadata
    assert "tracker_certificate" not in meta and meta["tracker_serial"] == "SN4711"


@pytest.mark.parametrize("table, phrase", [
    ('[tracker]\ncertificate = "C1"\nserial = "x"\n', "tracker.serial: unknown key (known "
     "here: calibrated, calibrated_by, calibration_due, certificate, mpe_ppm, mpe_um, "
     "scale_u_ppm)"),
    # the issuing laboratory (review 3, finding 8)
    ('[tracker]\ncalibrated_by = ""\n', "tracker.calibrated_by: must not be empty"),
    ('[tracker]\ncalibrated_by = 5\n', "tracker.calibrated_by: must be a string"),
    (f'[tracker]\ncalibrated_by = "{"L" * 201}"\n', "tracker.calibrated_by: 201 characters: "
     "at most 200"),
    ('[tracker]\ncalibrated_by = "Lab\\u001b[2J"\n', "tracker.calibrated_by: contains a"),
    ('[tracker]\ncertificate = "C1\\u001b[2J"\n', "tracker.certificate: contains a"),
    ('[tracker]\ncalibration_due = "2027-02-30"\n', "tracker.calibration_due: '2027-02-30' is "
     "not a date YYYY-MM-DD"),
    ('[tracker]\ncalibration_due = 2027-03-01T10:00:00\n', "must be a date, YYYY-MM-DD"),
    ('[tracker]\ncalibrated = 2025-03-02\ncalibration_due = 2025-03-01\n', "is before the "
     "calibration date 2025-03-02"),
    ('[tracker]\nscale_u_ppm = -0.1\n', "tracker.scale_u_ppm: must be at least 0"),
])
def test_bad_tracker_table_is_refused_in_one_line(tmp_path: Path, capsys, table: str,
                                                  phrase: str) -> None:
    plan = write_plan(tmp_path)
    plan.write_text(plan_text() + table, encoding="utf-8")
    assert volmap("plan", "check", plan) == 2
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "plan.toml, line" in lines[0] and phrase in lines[0], err
    assert "Traceback" not in out + err


def test_software_commit_never_fails_offline(monkeypatch, tmp_path: Path) -> None:
    # no work tree: the package version only
    monkeypatch.setattr(provenance, "SOURCE", tmp_path)
    assert provenance.software_commit() == ""
    assert "package version 0.1.0" in provenance.software_identity()["software_commit"]
    # a work tree but no git program
    (tmp_path / ".git").mkdir()
    monkeypatch.setenv("PATH", str(tmp_path / "nothing"))
    assert provenance.software_commit() == ""


def test_identity_query_failure_and_change_are_recorded() -> None:
    from app.cli.run import identity_change, tracker_identity
    from drivers.base import ProtocolError, TrackerIdentity

    class Silent:
        def identify(self):
            raise ProtocolError("ERR 30 bad command")

    class Answering:
        def identify(self):
            return TrackerIdentity(*IDENTITY)

    assert tracker_identity(Silent()) == {"tracker_identity": "not answered (ERR 30 bad command)"}
    now = tracker_identity(Answering())
    start = [{"type": "start", "tracker_maker": "Acme Metrology", "tracker_model": "AT-960",
              "tracker_serial": "SN0001", "tracker_firmware": "2.3.1"}]
    assert identity_change(start, now) == ("the tracker answers with another identity than at "
                                           "the start of the run: tracker_serial 'SN0001' -> "
                                           "'SN4711'")
    start[0]["tracker_serial"] = "SN4711"
    assert identity_change(start, now) == ""
    assert identity_change([{"type": "start"}], now) == ""  # a journal from before: nothing


# --------------------------------------------------------------------------- the tracker's scale

S_TRUE = 10e-6  # a known scale error of the tracker, 10 ppm (far above the noise's effect)


def _components(path: Path) -> dict[str, tuple[list[float], list[float], list[float]]]:
    """components.csv: component -> (positions mm, values, u)."""
    import csv

    out: dict[str, tuple[list[float], list[float], list[float]]] = {}
    with open(path, encoding="utf-8") as f:
        for row in csv.DictReader(line for line in f if not line.startswith("#")):
            if not row["position"]:
                continue  # a squareness row (no position)
            q, v, u = out.setdefault(row["component"], ([], [], []))
            q.append(float(row["position"]))
            v.append(float(row["value"]))
            u.append(float(row["u"]))
    return out


def test_scale_uncertainty_is_the_effect_of_a_known_scale_error(traced) -> None:
    """Three maps of one run: A from the readings as they are (no scale uncertainty), B from the
    session whose plan states scale_u_ppm = 0.2 (the Type B added), C from the readings × (1 +
    10 ppm), a simulated tracker with a known scale error. The map is linear in the scale to
    first order, so C − A is the scale error's effect, and B's extra variance must be that
    effect scaled to 0.2 ppm: u_B² − u_A² = ((C − A) · 0.2 ppm / 10 ppm)² everywhere."""
    import numpy as np
    import pandas as pd

    folder, session = traced["folder"], traced["session"]
    table = folder / "readings.csv"
    assert volmap("export", session, "--format", "csv", "-o", table) == 0
    lines = table.read_text(encoding="utf-8").splitlines(keepends=True)
    # A and C without the scale u the table carries of the session (review 3, finding 10: an
    # imported '# tracker_scale_u_ppm:' line is the map's scale u)
    head = [x for x in lines if x.startswith("#") and not x.startswith("# tracker_scale_u")]
    assert len(head) == len([x for x in lines if x.startswith("#")]) - 1
    table.write_text("".join(head) + "".join(x for x in lines if not x.startswith("#")),
                     encoding="utf-8")
    frame = pd.read_csv(table, comment="#")
    frame["distance"] = frame["distance"] * (1.0 + S_TRUE)
    scaled = folder / "scaled.csv"
    scaled.write_text("".join(head) + frame.to_csv(index=False), encoding="utf-8")
    machine = folder / "machine.toml"
    for name, src in (("A", table), ("C", scaled)):
        assert volmap("map", src, "--machine", machine, "--degree", "2",
                      "--out", folder / f"map{name}") == 0
    a, b, c = (json.loads((folder / n / "model.json").read_text()) for n in ("mapA", "map",
                                                                              "mapC"))
    labels = [(p["name"], p["order"]) for p in a["parameters"]]
    assert labels == [(p["name"], p["order"]) for p in b["parameters"]] == \
        [(p["name"], p["order"]) for p in c["parameters"]]
    theta = {k: np.array([p["value"] for p in m["parameters"]]) for k, m in zip("abc", (a, b, c),
                                                                            strict=True)}
    np.testing.assert_allclose(theta["b"], theta["a"], rtol=0, atol=1e-12)  # same data
    u_s = 0.2e-6
    effect = (theta["c"] - theta["a"]) * u_s / S_TRUE  # the known scale error, brought to u_s
    expected = np.outer(effect, effect)
    added = np.array(b["covariance"]) - np.array(a["covariance"])
    # the same matrix two ways (re-solve at 1 ppm inside volmap map; a 10 ppm simulated tracker
    # here): deterministic, both first order in the scale, so they agree to the convergence of
    # the adjustment; 1 % of the largest entry
    assert np.abs(added - expected).max() < 0.01 * np.abs(expected).max()
    assert np.abs(expected).max() > 1e-3 * np.abs(np.diag(np.array(a["covariance"]))).max()
    comps = {n: _components(folder / d / "components.csv") for n, d in (("a", "mapA"),
                                                                         ("b", "map"))}
    q, _, ua = (np.array(x) for x in comps["a"]["EXX"])
    ub = np.array(comps["b"]["EXX"][2])
    # EXX at the end of the travel: u grows by the scale's effect u_s·(x − x_ref) (EXX is zero
    # at the reference position), 0.2 ppm · 1500 mm = 0.3 µm; 5 %: the offsets' lever arms
    x_ref = a["kinematics"]["reference"][0]
    assert np.sqrt(ub[-1] ** 2 - ua[-1] ** 2) == pytest.approx(u_s * (q[-1] - x_ref), rel=0.05)
    # a scale error shows as a slope s of the positioning components (EXX(x) = s·(x − x_ref))
    summary = traced["summary"]
    ca, cc = (_components(folder / d / "components.csv") for d in ("mapA", "mapC"))
    for name in ("EXX", "EYY", "EZZ"):
        q, va, _ = (np.array(x) for x in ca[name])
        slope = np.polyfit(q, (np.array(cc[name][1]) - va) / S_TRUE, 1)[0]
        assert abs(slope - 1.0) < 0.05, (name, slope)
        assert abs(summary["scale_type_b"]["slope_per_unit_scale"][name] - 1.0) < 0.05, name
    b_type = summary["scale_type_b"]
    assert b_type["u_ppm"] == 0.2 and b_type["propagated"] is True
    names = [i["name"] for i in summary["uncertainty_contents"]["included"]]
    assert "tracker scale" in names
    assert "tracker scale" not in [i["name"] for i in
                                   summary["uncertainty_contents"]["not_included"]]


def test_calibration_past_its_due_date_is_overdue() -> None:
    from types import SimpleNamespace

    from reports.traceability import calibration_text

    def d(**meta):
        return SimpleNamespace(meta=meta, s=SimpleNamespace(created=""))

    late = d(tracker_certificate="C-7", tracker_calibration_due="2026-12-14",
             started="2026-12-15T08:00:00Z")
    assert calibration_text(late).endswith("At the run (2026-12-15) the calibration was OVERDUE.")
    on_day = d(tracker_certificate="C-7", tracker_calibration_due="2026-12-15",
               started="2026-12-15T08:00:00Z")
    assert calibration_text(on_day).endswith("the calibration was within its period.")
    assert calibration_text(d(tracker_calibration_due="2027-01-01")).startswith(
        "The tracker's calibration certificate: number not given, issuing laboratory not given, "
        "next calibration due 2027-01-01.")
    assert calibration_text(d()).startswith("The tracker's calibration is not recorded in this "
                                            "session")


def test_a_rejected_global_test_says_u_was_scaled_by_sigma0(tmp_path: Path) -> None:
    """Review 2, finding 30: a plan stating σ 4× smaller than the World's tracker noise, so the
    network's global χ² test rejects (σ0 ≈ 4) and the covariance is scaled by σ0². The budget
    (summary.json and the report), its instrument-noise row and the verdict's statement say
    so, with the σ0 the adjustment used (truth: σ0² = the covariance scale it applied)."""
    from reports.data import verdict

    plan = write_plan(tmp_path)
    plan.write_text(plan_text().replace("sigma_offset_mm = 0.0001", "sigma_offset_mm = 0.000025")
                    .replace("sigma_ppm = 0.15", "sigma_ppm = 0.0375"), encoding="utf-8")
    session = tmp_path / "session.h5"
    with World(seed=5, time_scale=TIME_SCALE) as world:
        a = world.addresses
        assert volmap("run", plan, "--machine", a.machine_url, "--tracker", a.tracker_url,
                      "--session", session, "--yes") == 0
    assert volmap("map", session, "--degree", "2", "--out", tmp_path / "map") == 0
    assert volmap("report", session, "-o", tmp_path / "report.html") == 0
    summary = json.loads((tmp_path / "map" / "summary.json").read_text())
    adj = summary["adjustment"]
    assert not adj["chi2_passed"] and adj["covariance_scale"] == pytest.approx(adj["sigma0"] ** 2)
    s0 = f"σ0 = {adj['sigma0']:.3f}"
    assert 2.0 < adj["sigma0"] < 8.0, adj  # 4 expected; 2..8 holds whatever the seed
    c = summary["uncertainty_contents"]
    rows = {i["name"]: i["what"] for i in c["included"]}
    assert s0 in rows["instrument noise"] and s0 in rows["network σ0 scaling"]
    assert "global χ² test rejected at 5 %: the data scatter more than the stated σ" in \
        rows["network σ0 scaling"]
    assert s0 in c["type"] and "Type A" in c["type"]
    text = visible((tmp_path / "report.html").read_text(encoding="utf-8"))
    assert f"included network σ0 scaling scaled by {s0}" in text
    from app.errormap.io import read_model

    model, _ = read_model(tmp_path / "map" / "model.json")
    said = verdict(model, summary, {"volumetric_max_um": 100.0})["u_statement"]
    assert said.startswith(f"u scaled by {s0} (global χ² test rejected at 5 %"), said
    # the stated σ honest: nothing said
    adj_ok = {**adj, "covariance_scale": 1.0, "chi2_passed": True, "sigma0": 1.02}
    assert "σ0" not in verdict(model, {**summary, "adjustment": adj_ok},
                               {"volumetric_max_um": 100.0})["u_statement"]


def test_the_report_states_each_decisions_false_alarm_rate(traced) -> None:
    """Review 2, finding 5: the global χ² test (5 %), the model-fit test (5 %) and the blunder
    flags (0.1 % of good readings, the expected count for this session's n) say how often they
    are wrong, and the verdict its per-check rate (measured in tests/test_decision.py)."""
    text = visible(traced["report"])
    n = int(re.search(r"observations / rejected (\d+) / \d+", text).group(1))
    assert (f"flag at |w| > 3.29: 0.1 % of good readings: {n * 0.001:.2g} expected in {n}, at "
            f"least one in {100 * (1 - 0.999**n):.2g} % of fault-free runs") in text
    assert "(false-alarm rate 5 %: rejects correctly stated σ in 1 run in 20)" in text
    assert "(test at 5 %: a correct model is rejected in 5 % of maps)" in text
    assert "a proven pass or FAIL is wrong with probability at most 2.3 % per check" in text


def test_the_reports_tables_say_what_volmap_export_says_of_the_map_u(traced, capsys) -> None:
    """Review 2, finding 26: under the report's "left by the tables" columns, the same
    sentence (and U) ``volmap export`` prints: what the tables leave of the model, not of the
    machine, which keeps the model's own error ±U."""
    capsys.readouterr()
    out = traced["folder"] / "exp-linuxcnc"
    assert volmap("export", traced["session"], "--format", "linuxcnc",
                  "--set", "backlash=0", "-o", out,
                  "--allow-undetermined") == 0
    said = [line.removeprefix("volmap export: ") for line in capsys.readouterr().out.splitlines()
            if "the map itself: U = 2u up to" in line]
    assert len(said) == 1 and "not of the machine" in said[0]
    assert said[0] in visible(traced["report"])
