"""volmap solve on tracker data with angles: flags, instrument file, Monte Carlo, outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from app.cli import main
from app.simulation import seed001

BASE = ["--distance", "absolute", "--sigma-offset", "0.001", "--sigma-ppm", "1",
        "--sigma-angle", "1"]


@pytest.fixture(scope="module")
def panel(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("panel") / "panel.csv"
    seed001(seed=5, grid_mm=250.0).to_csv(path, metadata={"operator": "test"})
    return path


def run(args: list[str], capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


def test_angles_are_used_and_reported(panel: Path, tmp_path: Path, capsys) -> None:
    code, out, _ = run(["solve", str(panel), *BASE, "--out", str(tmp_path), "--json"], capsys)
    assert code == 0
    summary = json.loads(out)
    counts = summary["residuals_by_type"]["counts"]
    assert counts["hz"] == counts["vt"] == counts["distance"] == summary["observations"] / 3
    assert summary["unknowns"] == 3 * summary["points"] + 4 * 6
    assert summary["chi2_test"]["passed"]
    hz = summary["residuals_by_type"]["hz"]
    assert 0.7 < hz["rms_arcsec"] < 1.3  # 1 arcsec noise
    assert len(summary["station_distances"]) == 6
    stations = pd.read_csv(tmp_path / "stations.csv", comment="#")
    assert stations[["rx", "ry", "rz", "urx"]].notna().all().all()
    residuals = pd.read_csv(tmp_path / "residuals.csv", comment="#")
    assert set(residuals.kind) == {"distance", "hz", "vt"}
    assert set(residuals.loc[residuals.kind != "distance", "unit"]) == {"arcsec"}


def test_angle_weight_zero_weighs_the_angles_out(panel: Path, tmp_path: Path, capsys) -> None:
    code, out, _ = run(["solve", str(panel), *BASE, "--angle-weight", "0", "--out",
                        str(tmp_path), "--json"], capsys)
    assert code == 0
    summary = json.loads(out)
    assert summary["residuals_by_type"]["counts"]["hz"] == 0
    assert summary["unknowns"] == 3 * summary["points"] + 4 * 3
    assert pd.read_csv(tmp_path / "stations.csv", comment="#")["rx"].isna().all()


def test_angle_weight_changes_the_uncertainty(panel: Path, tmp_path: Path, capsys) -> None:
    u = {}
    for w in ("1", "0.2"):
        code, out, _ = run(["solve", str(panel), *BASE, "--angle-weight", w, "--out",
                            str(tmp_path / w), "--json"], capsys)
        assert code == 0
        u[w] = json.loads(out)["point_uncertainty"]["average_mm"]
    assert u["0.2"] > u["1"]  # angles taken as 5x less precise


def test_monte_carlo_checks_the_reported_uncertainty(panel: Path, tmp_path: Path,
                                                      capsys) -> None:
    code, out, _ = run(["solve", str(panel), *BASE, "--monte-carlo", "40", "--seed", "3",
                        "--out", str(tmp_path), "--json"], capsys)
    assert code == 0
    mc = json.loads(out)["monte_carlo"]
    assert mc["runs"] == 40
    assert 0.85 < mc["ratio_median"] < 1.15
    table = pd.read_csv(tmp_path / "monte_carlo.csv")
    assert list(table.columns) == ["point", "ux", "uy", "uz", "u", "ratio"]
    assert len(table) == json.loads(out)["points"]


def test_instrument_file_sets_per_station_sigmas(panel: Path, tmp_path: Path, capsys) -> None:
    inst = tmp_path / "instruments.toml"
    inst.write_text("[default]\nsigma_offset = 0.001\nsigma_ppm = 1.0\nsigma_angle = 1.0\n"
                    "[station.T3]\nsigma_angle = 50.0\nuse_angles = false\n")
    code, out, _ = run(["solve", str(panel), *BASE, "--instruments", str(inst), "--out",
                        str(tmp_path / "o"), "--json"], capsys)
    assert code == 0
    summary = json.loads(out)
    per_station = summary["observations"]
    assert per_station == summary["points"] * (3 * 3 + 1)  # T3 keeps its distances only
    stations = pd.read_csv(tmp_path / "o" / "stations.csv", comment="#").set_index("station")
    assert np.isnan(stations.loc["T3", "rx"]) and np.isfinite(stations.loc["T1", "rx"])


@pytest.mark.parametrize("text, phrase", [
    ("[station.T9]\nsigma_angle = 1.0\n", "no such station"),
    ("[default]\nsigma_offset = -1\n", "sigma_offset = -1: must be a number, 0 or >= 1e-09 and "
     "< 1e+06 mm"),
    ("[default]\nsigma_angle = 1e-320\n", "sigma_angle = 1e-320: must be a number, 0 or >= "
     "1e-06 and < 1.296e+06 arc seconds"),  # was a ZeroDivisionError... of the weights
    ("[station.T1]\nsigma_ppm = 1e308\n", "[station.T1] sigma_ppm = 1e+308: must be a number"),
    ("[default]\nsigma_angel = 1\n", "unknown key 'sigma_angel'"),
    ("[default\n", "not valid TOML"),
    ("[station.T1]\nuse_angles = 1\n", "use_angles must be true or false"),
])
def test_bad_instrument_files_are_refused(panel: Path, tmp_path: Path, capsys, text: str,
                                          phrase: str) -> None:
    inst = tmp_path / "instruments.toml"
    inst.write_text(text)
    out_dir = tmp_path / "never"
    code, out, err = run(["solve", str(panel), *BASE, "--instruments", str(inst), "--out",
                          str(out_dir)], capsys)
    assert code == 2 and out == ""
    assert err.startswith("volmap: error:") and phrase in err and str(inst) in err
    assert len(err.strip().splitlines()) == 1
    assert not out_dir.exists()


@pytest.mark.parametrize("flag, value", [("--sigma-angle", "0"), ("--angle-weight", "-1"),
                                         ("--range-weight", "0"), ("--monte-carlo", "-3")])
def test_bad_angle_flags_are_refused(panel: Path, capsys, flag: str, value: str) -> None:
    code, out, err = run(["solve", str(panel), flag, value], capsys)
    assert code == 2 and out == "" and err.startswith("volmap: error:") and flag in err
