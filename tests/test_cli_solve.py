"""End-to-end tests of ``volmap solve``: outputs, consistency with the simulated truth, refusals.

Most runs go through :func:`app.cli.main` in-process (fast); a few go through the real console
script (``python -m app.cli`` and ``.venv/bin/volmap``) to show that both behave the same and
that refusals never show a traceback.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm

from app.cli import main
from app.simulation import SEED000_STATIONS, SimulatedNetwork, seed000

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "app" / "examples" / "seed000.csv"
VOLMAP = Path(sys.executable).with_name("volmap")
BAARDA = 3.29

POINTS_COLUMNS = ["point", "x", "y", "z", "dx", "dy", "dz", "ux", "uy", "uz", "u"]
STATIONS_COLUMNS = ["station", "segment", "X", "Y", "Z", "dead_path", "uX", "uY", "uZ",
                    "u_dead_path", "rx", "ry", "rz", "urx", "ury", "urz"]
RESIDUALS_COLUMNS = ["station", "segment", "point", "line", "residual", "normalized_residual",
                     "redundancy", "flagged", "rejected", "kind", "unit"]
SUMMARY_KEYS = {"points", "stations", "segments", "observations", "unknowns", "datum_defect",
                "redundancy", "rank", "dropped_singular_values", "condition_number", "sigma0",
                "chi2_test", "rms_residual_mm", "max_abs_residual_mm", "iterations", "converged",
                "solver"}
OUTPUT_FILES = {"points.csv", "stations.csv", "residuals.csv", "summary.json"}
OPTIONAL_FILES = {"point_covariance.csv"}  # newer versions also write the point covariances


# --------------------------------------------------------------------------- helpers


def assert_outputs(out: Path) -> None:
    """``out`` holds the four result files (and maybe the optional ones), nothing else."""
    names = {p.name for p in out.iterdir()}
    assert OUTPUT_FILES <= names <= OUTPUT_FILES | OPTIONAL_FILES, names  # no temporary files


def run_main(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run ``volmap ARGS`` in-process; return (exit status, stdout, stderr)."""
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    code = info.value.code
    return (0 if code is None else int(code)), out, err


def solve_ok(args: list, capsys: pytest.CaptureFixture[str]) -> dict:
    """``volmap solve ARGS --json`` in-process, expected to succeed; return the parsed stdout."""
    code, out, err = run_main(["solve", *map(str, args), "--json"], capsys)
    assert code == 0, err
    return json.loads(out)


def assert_refusal(code: int, out: str, err: str, *, one_line: bool = False) -> str:
    """Exit 2, nothing on stdout, 1-3 lines on stderr starting 'volmap: error:', no traceback."""
    assert code == 2, (code, out, err)
    assert out == ""
    assert "Traceback" not in err
    lines = err.splitlines()
    assert 1 <= len(lines) <= (1 if one_line else 3), err
    assert lines[0].startswith("volmap: error:"), err
    assert lines[0].removeprefix("volmap: error:").strip()
    return err


def refuse_main(args: list, capsys: pytest.CaptureFixture[str], one_line: bool = False) -> str:
    code, out, err = run_main(["solve", *map(str, args)], capsys)
    return assert_refusal(code, out, err, one_line=one_line)


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` (hidden ones too) with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def data_lines(path: Path) -> dict[int, list[str]]:
    """The CSV's data rows by 1-based file line, as {line: fields} (header excluded)."""
    rows: dict[int, list[str]] = {}
    header_seen = False
    for number, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not text.strip() or text.startswith("#"):
            continue
        if not header_seen:
            header_seen = True
            rows[0] = next(csv.reader([text]))
            continue
        rows[number] = next(csv.reader([text]))
    return rows


def rewrite(src: Path, dst: Path, edit: Callable[[dict[str, str]], dict[str, str] | None]) -> Path:
    """Copy a measurement table, passing every data row (as a dict) through ``edit``.

    ``edit`` returns the (possibly changed) row, or None to drop it.
    """
    lines = src.read_text(encoding="utf-8").splitlines(keepends=True)
    out: list[str] = []
    header: list[str] | None = None
    for text in lines:
        if text.startswith("#") or not text.strip():
            out.append(text)
            continue
        fields = next(csv.reader([text]))
        if header is None:
            header = fields
            out.append(text)
            continue
        row = edit(dict(zip(header, fields, strict=True)))
        if row is not None:
            out.append(",".join(row[h] for h in header) + "\n")
    dst.write_text("".join(out), encoding="utf-8", newline="")
    return dst


def kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t with R a + t ~ b (least squares, rows are points)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return R, cb - R @ ca


def write_sim(sim: SimulatedNetwork, path: Path) -> Path:
    sim.to_csv(path)
    return path


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cli_solve")


@pytest.fixture(scope="module")
def noisy(work: Path) -> tuple[SimulatedNetwork, Path]:
    """A noisy seed-000 network (seed 0) as CSV."""
    sim = seed000(seed=0)
    return sim, write_sim(sim, work / "noisy.csv")


@pytest.fixture(scope="module")
def example_runs(work: Path) -> dict[str, Path]:
    """The bundled example solved with both solvers (in-process), by solver name."""
    dirs = {}
    for solver in ("sparse", "svd"):
        out = work / f"example-{solver}"
        with pytest.raises(SystemExit) as info:
            main(["solve", str(EXAMPLE), "--solver", solver, "--out", str(out), "--json"])
        assert info.value.code in (0, None)
        dirs[solver] = out
    return dirs


@pytest.fixture(scope="module")
def earlier_run(work: Path, noisy: tuple[SimulatedNetwork, Path]) -> Path:
    """The results of an earlier, successful run (to be left alone by later refusals)."""
    out = work / "earlier"
    with pytest.raises(SystemExit) as info:
        main(["solve", str(noisy[1]), "--out", str(out), "--json"])
    assert info.value.code in (0, None)
    assert_outputs(out)
    return out


# --------------------------------------------------------------------------- success


def test_outputs_columns_and_summary_keys(example_runs: dict[str, Path]) -> None:
    out = example_runs["sparse"]
    assert_outputs(out)
    points = pd.read_csv(out / "points.csv", comment="#")
    stations = pd.read_csv(out / "stations.csv", comment="#")
    residuals = pd.read_csv(out / "residuals.csv", comment="#")
    assert list(points.columns) == POINTS_COLUMNS
    assert list(stations.columns) == STATIONS_COLUMNS
    assert list(residuals.columns) == RESIDUALS_COLUMNS
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert SUMMARY_KEYS <= set(summary)
    assert (summary["points"], summary["stations"], summary["segments"]) == (36, 5, 5)
    assert summary["observations"] == 180 == len(residuals)
    assert summary["unknowns"] == 3 * 36 + 3 * 5 + 5
    assert summary["datum_defect"] == 6
    assert summary["rank"] == summary["unknowns"] - 6
    assert summary["redundancy"] == 180 - summary["rank"] == 58
    assert summary["converged"] is True
    assert summary["solver"] == "sparse"
    assert summary["dropped_singular_values"] is None
    assert summary["iterations"] >= 1
    assert np.isfinite(summary["condition_number"]) and summary["condition_number"] >= 1
    assert len(points) == 36 and len(stations) == 5
    assert points["point"].is_unique
    np.testing.assert_allclose(points["u"] ** 2, points.ux**2 + points.uy**2 + points.uz**2,
                               rtol=1e-6, atol=1e-12)
    # the 3x3 covariances (always written) agree with ux, uy, uz
    cov = pd.read_csv(out / "point_covariance.csv")
    assert list(cov.point) == list(points.point)
    np.testing.assert_allclose(np.sqrt(cov[["sxx", "syy", "szz"]].to_numpy()),
                               points[["ux", "uy", "uz"]].to_numpy(), rtol=1e-5, atol=2e-9)


def test_json_is_summary_json_and_default_out_dir(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "data" / "my run.csv"
    src.parent.mkdir()
    shutil.copyfile(EXAMPLE, src)
    code, out, err = run_main(["solve", str(src), "--json"], capsys)
    assert code == 0, err
    default = tmp_path / "data" / "my run.solve"
    assert_outputs(default)
    text = (default / "summary.json").read_text(encoding="utf-8")
    assert json.loads(out) == json.loads(text)
    assert out.strip() == text.strip()
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["my run.csv", "my run.solve"]


def test_without_json_prints_a_table_and_writes_the_same(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], example_runs: dict[str, Path]
) -> None:
    code, out, err = run_main(["solve", EXAMPLE, "--out", tmp_path / "o"], capsys)
    assert code == 0, err
    assert "volmap solve" in out
    for name in ("points.csv", "stations.csv", "residuals.csv"):
        assert (tmp_path / "o" / name).read_bytes() == (example_runs["sparse"] / name).read_bytes()


def test_statistics_are_consistent(example_runs: dict[str, Path]) -> None:
    for solver, out in example_runs.items():
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        res = pd.read_csv(out / "residuals.csv", comment="#")
        used = res[~res.rejected]
        # sum of the redundancy numbers is the redundancy (trace of the hat-complement)
        assert used.redundancy.sum() == pytest.approx(summary["redundancy"], abs=1e-5), solver
        assert ((used.redundancy > 0) & (used.redundancy < 1)).all()
        chi2 = summary["chi2_test"]
        assert chi2["dof"] == summary["redundancy"]
        assert summary["sigma0"] == pytest.approx(np.sqrt(chi2["statistic"] / chi2["dof"]))
        assert chi2["lower_95"] < chi2["dof"] < chi2["upper_95"]
        assert chi2["passed"] is True  # a correct noise model on simulated data
        assert 0.6 < summary["sigma0"] < 1.4
        assert summary["rms_residual_mm"] == pytest.approx(
            np.sqrt(np.mean(used.residual**2)), rel=1e-5)
        assert summary["max_abs_residual_mm"] == pytest.approx(used.residual.abs().max(),
                                                               abs=2e-9)
        assert not used.flagged.any()
        assert (used.flagged == (used.normalized_residual.abs() > BAARDA)).all()


def test_residual_lines_point_at_the_input_row_and_match_the_geometry(
    example_runs: dict[str, Path],
) -> None:
    rows = data_lines(EXAMPLE)
    header = rows.pop(0)
    col = {name: header.index(name) for name in ("station", "segment", "point", "distance")}
    out = example_runs["sparse"]
    res = pd.read_csv(out / "residuals.csv", comment="#", dtype={"line": int})
    points = pd.read_csv(out / "points.csv", comment="#").set_index("point")
    stations = pd.read_csv(out / "stations.csv", comment="#").set_index("segment")
    assert sorted(res.line) == sorted(rows)
    for r in res.itertuples():
        fields = rows[r.line]
        assert (fields[col["station"]], fields[col["segment"]], fields[col["point"]]) == (
            r.station, r.segment, r.point)
        # residual = computed - observed from the written adjusted coordinates (eq. 2)
        p = points.loc[r.point, ["x", "y", "z"]].to_numpy(float)
        s = stations.loc[r.segment]
        computed = np.linalg.norm(p - s[["X", "Y", "Z"]].to_numpy(float)) - s.dead_path
        assert computed - float(fields[col["distance"]]) == pytest.approx(r.residual, abs=2e-8)


def k_sigma(n: int) -> float:
    """The limit k of n checks |e_i| < k u_i, together wrong with probability ≤ 0.1 %
    (Bonferroni, two-sided Gaussian). It holds for a 3-D miss against u = √(trace C) too:
    P(|e|² > k² trace C) ≤ P(χ²₁ > k²) for any covariance C when k² ≥ 1.54 (Székely &
    Bakirov 2003, the extremal Gaussian quadratic form), so the 3-D checks count as one each."""
    return float(norm.isf(0.001 / (2 * n)))


def test_solution_agrees_with_the_simulated_truth(
    noisy: tuple[SimulatedNetwork, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sim, path = noisy
    summary = solve_ok([path, "--out", tmp_path / "o"], capsys)
    assert summary["distance"] == "relative"
    points = pd.read_csv(tmp_path / "o" / "points.csv", comment="#").set_index("point")
    points = points.loc[sim.point_ids]
    stations = pd.read_csv(tmp_path / "o" / "stations.csv", comment="#").set_index("segment")
    stations = stations.loc[sim.segment_ids]
    adjusted = points[["x", "y", "z"]].to_numpy(float)
    np.testing.assert_allclose(points[["dx", "dy", "dz"]].to_numpy(float),
                               adjusted - sim.nominal, atol=2e-9)
    # Free network: equal to the truth up to a rigid-body motion, within a few sigma.
    R, t = kabsch(sim.true_points, adjusted)
    assert np.degrees(np.arccos(min(1.0, (np.trace(R) - 1) / 2))) < 1e-3
    u = points["u"].to_numpy(float)
    miss = np.linalg.norm(sim.true_points @ R.T + t - adjusted, axis=1)
    k = k_sigma(len(u) + 2 * len(stations))  # points, station positions, dead paths: 4.25
    assert (miss < k * u).all() and miss.max() < 5e-3, (miss / u).max()
    # The datum: no net translation of the corrections against nominal.
    corr = adjusted - sim.nominal
    assert np.abs(corr.mean(axis=0)).max() < 1e-7
    # The square wave (±0.05 mm, opposite on plane 2) is what the corrections show.
    dz = points["dz"].to_numpy(float)
    assert np.median(dz[sim.plane == 1]) - np.median(dz[sim.plane == 2]) == pytest.approx(
        0.1, abs=0.01)
    # Stations move with the same rigid motion; dead paths are invariant.
    X = stations[["X", "Y", "Z"]].to_numpy(float)
    st_miss = np.linalg.norm(sim.stations[sim.segment_station] @ R.T + t - X, axis=1)
    st_u = np.sqrt(stations.uX**2 + stations.uY**2 + stations.uZ**2).to_numpy(float)
    assert (st_miss < k * st_u + 1e-3).all()
    dead = stations.dead_path.to_numpy(float)
    assert (np.abs(dead - sim.dead_path) < k * stations.u_dead_path.to_numpy(float)).all()


def test_svd_matches_sparse_and_drops_the_datum(example_runs: dict[str, Path]) -> None:
    a = pd.read_csv(example_runs["sparse"] / "points.csv", comment="#")
    b = pd.read_csv(example_runs["svd"] / "points.csv", comment="#")
    assert list(a.point) == list(b.point)
    diff = (a[["dx", "dy", "dz"]] - b[["dx", "dy", "dz"]]).abs().to_numpy().max()
    assert diff <= 1e-9 * (1 + 1e-6)  # the files hold 9 decimals
    np.testing.assert_allclose(a[["ux", "uy", "uz", "u"]], b[["ux", "uy", "uz", "u"]],
                               rtol=1e-5, atol=2e-9)
    sa = pd.read_csv(example_runs["sparse"] / "stations.csv", comment="#")
    sb = pd.read_csv(example_runs["svd"] / "stations.csv", comment="#")
    np.testing.assert_allclose(sa[["X", "Y", "Z", "dead_path"]], sb[["X", "Y", "Z", "dead_path"]],
                               atol=1e-8)
    svd = json.loads((example_runs["svd"] / "summary.json").read_text(encoding="utf-8"))
    sparse = json.loads((example_runs["sparse"] / "summary.json").read_text(encoding="utf-8"))
    assert svd["solver"] == "svd"
    assert svd["dropped_singular_values"] == 6
    assert svd["rank"] == sparse["rank"] == svd["unknowns"] - 6
    assert svd["redundancy"] == sparse["redundancy"]
    assert svd["sigma0"] == pytest.approx(sparse["sigma0"], rel=1e-6)
    assert not svd["warnings"]


def test_absolute_distances_by_flag_and_by_metadata(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sim = seed000(relative=False, seed=2)
    path = write_sim(sim, tmp_path / "abs.csv")
    assert "# distance: absolute" in path.read_text(encoding="utf-8")
    by_flag = solve_ok([path, "--distance", "absolute", "--out", tmp_path / "flag"], capsys)
    by_meta = solve_ok([path, "--out", tmp_path / "meta"], capsys)
    for summary, out in ((by_flag, tmp_path / "flag"), (by_meta, tmp_path / "meta")):
        assert summary["distance"] == "absolute"
        assert summary["unknowns"] == 3 * 36 + 3 * 5  # no dead paths
        assert summary["redundancy"] == 180 - (3 * 36 + 3 * 5 - 6)
        stations = pd.read_csv(out / "stations.csv", comment="#")
        assert stations.dead_path.isna().all() and stations.u_dead_path.isna().all()  # none
        assert not summary["warnings"]
    for name in ("points.csv", "stations.csv", "residuals.csv"):
        assert (tmp_path / "flag" / name).read_bytes() == (tmp_path / "meta" / name).read_bytes()
    # Absolute ranges determine the stations: they agree with the truth up to a rigid motion.
    points = pd.read_csv(tmp_path / "meta" / "points.csv", comment="#").set_index("point")
    points = points.loc[sim.point_ids]
    R, t = kabsch(sim.true_points, points[["x", "y", "z"]].to_numpy(float))
    miss = np.linalg.norm(sim.true_points @ R.T + t - points[["x", "y", "z"]].to_numpy(), axis=1)
    assert (miss < k_sigma(len(miss)) * points.u.to_numpy()).all()  # 4.2 u for 36 points

    # The flag overrides the metadata, with a warning.
    over = solve_ok([path, "--distance", "relative", "--out", tmp_path / "rel"], capsys)
    assert over["distance"] == "relative"
    assert over["unknowns"] == 3 * 36 + 3 * 5 + 5
    assert any("overrides" in w for w in over["warnings"])
    dead = pd.read_csv(tmp_path / "rel" / "stations.csv", comment="#").dead_path
    assert np.abs(dead).max() < 0.01  # the dead paths of absolute ranges are zero


def test_relative_metadata_is_honoured(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sim = seed000(seed=3)
    path = write_sim(sim, tmp_path / "rel.csv")
    summary = solve_ok([path, "--out", tmp_path / "o"], capsys)
    assert summary["distance"] == "relative"
    stations = pd.read_csv(tmp_path / "o" / "stations.csv", comment="#")
    # dead paths are datum-free: each within its own u, two-sided α = 0.001 / 5 (Bonferroni)
    miss = np.abs(stations.dead_path.to_numpy() - sim.dead_path)
    assert (miss < 3.72 * stations.u_dead_path.to_numpy()).all(), miss


# --------------------------------------------------------------------------- blunders


@pytest.fixture(scope="module")
def blunder(work: Path) -> tuple[Path, tuple[str, str, int]]:
    """Seed 000 (noisy) with +0.02 mm on the reading S3 -> P2-06; (file, (station, point, line))."""
    sim = seed000(seed=0)
    j = int(np.flatnonzero((sim.obs_station == 2) & (np.asarray(sim.point_ids)[sim.obs_point]
                                                      == "P2-06"))[0])
    sim.distance[j] += 0.02
    path = write_sim(sim, work / "blunder.csv")
    rows = data_lines(path)
    header = rows.pop(0)
    (line,) = [n for n, f in rows.items()
               if f[header.index("station")] == "S3" and f[header.index("point")] == "P2-06"]
    assert float(rows[line][header.index("distance")]) == pytest.approx(sim.distance[j], abs=1e-8)
    return path, ("S3", "P2-06", line)


def test_blunder_is_flagged_without_reject(
    blunder: tuple[Path, tuple[str, str, int]], tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path, (station, point, line) = blunder
    summary = solve_ok([path, "--out", tmp_path / "o"], capsys)
    assert summary["rejected"] == []
    res = pd.read_csv(tmp_path / "o" / "residuals.csv", comment="#")
    assert len(res) == 180 and not res.rejected.any()
    hit = res[(res.station == station) & (res.point == point)]
    assert len(hit) == 1 and int(hit.line.iat[0]) == line
    assert bool(hit.flagged.iat[0]) is True
    assert abs(hit.normalized_residual.iat[0]) > BAARDA
    # the blunder is the worst observation
    assert abs(hit.normalized_residual.iat[0]) == res.normalized_residual.abs().max()
    assert summary["flagged_observations"] == int(res.flagged.sum()) >= 1
    assert summary["chi2_test"]["passed"] is False


def test_reject_removes_exactly_the_blunder(
    blunder: tuple[Path, tuple[str, str, int]], tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path, (station, point, line) = blunder
    summary = solve_ok([path, "--reject", "--out", tmp_path / "o"], capsys)
    assert [(r["station"], r["point"], r["line"]) for r in summary["rejected"]] == [
        (station, point, line)]
    assert summary["rejected"][0]["segment"] == station
    assert summary["observations"] == 179
    assert summary["redundancy"] == 57
    res = pd.read_csv(tmp_path / "o" / "residuals.csv", comment="#")
    assert len(res) == 180
    rejected = res[res.rejected]
    assert len(rejected) == 1
    row = rejected.iloc[0]
    assert (row.station, row.point, int(row.line)) == (station, point, line)
    assert bool(row.flagged) is True and abs(row.normalized_residual) > BAARDA
    kept = res[~res.rejected]
    assert not kept.flagged.any()
    assert (kept.normalized_residual.abs() <= BAARDA).all()
    assert kept.redundancy.sum() == pytest.approx(57, abs=1e-5)
    assert summary["chi2_test"]["passed"] is True
    assert summary["flagged_observations"] == 0


# --------------------------------------------------------------------------- refusals


def _coplanar(n: int, tilted: bool) -> np.ndarray:
    st = SEED000_STATIONS[:n].copy() if n <= 5 else None
    assert st is not None
    if tilted:  # a tilted plane below the measured volume
        st[:, 2] = -1150.0 + 0.1 * st[:, 0] + 0.05 * st[:, 1]
    else:
        st[:, 2] = -1000.0
    return st


def _station_sees(k: int, station: str, relative: bool = True) -> Callable[[Path], Path]:
    def build(tmp: Path) -> Path:
        src = write_sim(seed000(relative=relative), tmp / "src.csv")
        seen: list[str] = []

        def edit(row: dict[str, str]) -> dict[str, str] | None:
            if row["station"] != station:
                return row
            seen.append(row["point"])
            return row if len(seen) <= k else None

        return rewrite(src, tmp / "in.csv", edit)

    return build


def _point_from_two(tmp: Path) -> Path:
    src = write_sim(seed000(), tmp / "src.csv")
    return rewrite(src, tmp / "in.csv", lambda r: None if r["point"] == "P2-05"
                   and r["station"] in ("S1", "S2", "S3") else r)


def test_a_point_seen_from_two_stations_is_left_out_and_named(tmp_path: Path, capsys) -> None:
    """Review 4, finding 2: one point seen from 2 stations refused the whole network; it is
    left out of the adjustment with a warning naming it and its readings, the rest solved."""
    src = _point_from_two(tmp_path)
    with pytest.raises(SystemExit) as info:
        main(["solve", str(src), "--json"])
    assert info.value.code in (0, None)
    summary = json.loads(capsys.readouterr().out)
    assert "left out: point P2-05 is seen from 2 stations (S4, S5), a point needs at least 3: " \
        "its 2 readings are not used (S4/P2-05, S5/P2-05)" in summary["warnings"]
    points = pd.read_csv(tmp_path / "in.solve" / "points.csv", comment="#")
    assert "P2-05" not in set(points["point"]) and len(points) == summary["points"]
    # import takes what solve takes: the session keeps the readings, its solve leaves them out
    session = tmp_path / "s.h5"
    with pytest.raises(SystemExit) as info:
        main(["import", str(src), "-o", str(session)])
    assert info.value.code in (0, None)
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main(["solve", str(session), "--out", str(tmp_path / "s.solve"), "--json"])
    assert info.value.code in (0, None)
    again = json.loads(capsys.readouterr().out)
    assert "left out: point P2-05 is seen from 2 stations (S4, S5), a point needs at least 3: " \
        "its 2 readings are not used (S4/P2-05, S5/P2-05)" in again["warnings"]
    assert again["points"] == summary["points"]


def _one_obs_segment(tmp: Path) -> Path:
    src = write_sim(seed000(), tmp / "src.csv")
    return rewrite(src, tmp / "in.csv", lambda r: r | {"segment": "S4b"}
                   if r["station"] == "S4" and r["point"] == "P3-07" else r)


def _sim(**kwargs) -> Callable[[Path], Path]:
    return lambda tmp: write_sim(seed000(**kwargs), tmp / "in.csv")


def _example(tmp: Path) -> Path:
    return Path(shutil.copyfile(EXAMPLE, tmp / "in.csv"))


def _small(tmp: Path) -> Path:
    """4 stations x 6 points: 24 distances for 3·6 + 3·4 + 4 - 6 = 28 unknowns."""
    sim = seed000(stations=SEED000_STATIONS[:4])
    keep = np.isin(sim.obs_point, [0, 3, 6, 13, 20, 29])
    idx = np.unique(sim.obs_point[keep])
    remap = np.full(len(sim.point_ids), -1)
    remap[idx] = np.arange(len(idx))
    small = SimulatedNetwork(
        point_ids=[sim.point_ids[i] for i in idx], plane=sim.plane[idx],
        commanded=sim.commanded[idx], nominal=sim.nominal[idx], true_points=sim.true_points[idx],
        station_ids=sim.station_ids, stations=sim.stations, segment_ids=sim.segment_ids,
        segment_station=sim.segment_station, dead_path=sim.dead_path,
        obs_point=remap[sim.obs_point[keep]], obs_segment=sim.obs_segment[keep],
        distance=sim.distance[keep], sigma=sim.sigma[keep],
    )
    return write_sim(small, tmp / "in.csv")


# (id, input builder, extra flags, phrases the message must contain, any-of phrases)
NETWORK_REFUSALS = [
    ("missing-file", lambda tmp: tmp / "in.csv", [], ["in.csv", "not found"], []),
    ("too-few-observations", _small, [], ["24", "28", "cannot be solved"], []),
    ("station-sees-4", _station_sees(4, "S5"), [], ["S5", "4 point", "at least 5"], []),
    # a run aborted right after a station's first reading: its one-reading segment is left
    # out, and the station has nothing left (was an IndexError)
    ("station-of-one-reading", _station_sees(1, "S5"), [],
     ["S5", "0 point", "single reading", "at least 5"], []),
    ("absolute-station-sees-3", _station_sees(3, "S2", relative=False), [],
     ["S2", "3 point", "at least 4"], []),
    ("4-stations-one-height", _sim(stations=_coplanar(4, False)), [],
     ["S1", "S2", "S3", "S4"], ["coplanar", "one height", "plane"]),
    ("5-stations-one-height", _sim(stations=_coplanar(5, False)), [],
     ["S1", "S2", "S3", "S4", "S5"], ["coplanar", "one height", "plane"]),
    ("5-stations-one-height-svd", _sim(stations=_coplanar(5, False)), ["--solver", "svd"],
     ["S1", "S2", "S3", "S4", "S5"], ["coplanar", "one height", "plane"]),
    ("4-stations-tilted-plane", _sim(stations=_coplanar(4, True)), [],
     ["S1", "S2", "S3", "S4"], ["coplanar", "plane"]),
    ("5-stations-tilted-plane", _sim(stations=_coplanar(5, True)), [],
     ["S1", "S2", "S3", "S4", "S5"], ["coplanar", "plane"]),
    ("svd-keeps-datum", _example, ["--solver", "svd", "--svd-threshold", "1e-30"],
     ["threshold"], []),
]

FLAG_REFUSALS = [
    ("solver-foo", ["--solver", "foo"], ["--solver", "foo"]),
    ("svd-threshold-0", ["--svd-threshold", "0"], ["--svd-threshold"]),
    ("svd-threshold-2", ["--svd-threshold", "2"], ["--svd-threshold"]),
    ("sigma-offset-negative", ["--sigma-offset", "-1"], ["--sigma-offset"]),
    ("sigmas-both-0", ["--sigma-offset", "0", "--sigma-ppm", "0"],
     ["--sigma-offset", "--sigma-ppm"]),
    ("distance-bogus", ["--distance", "bogus"], ["--distance", "bogus"]),
]


def _check_message(err: str, phrases: list[str], any_of: list[str]) -> None:
    for phrase in phrases:
        assert phrase in err, (phrase, err)
    if any_of:
        assert any(p in err.lower() for p in any_of), err


# refusals about one row's station or point name the line and column; the others (counts,
# geometry, options) concern the whole network and name no line
LOCATED = {"station-sees-4", "absolute-station-sees-3"}


def _check_location(err: str, src: Path, located: bool) -> None:
    """A message 'FILE, line N, column 'C': ... ID ...' points at a row whose column C is ID;
    ``located``: whether the message must name one."""
    match = re.search(r"line (\d+), column '(\w+)'", err)
    assert (match is not None) == located, err
    if match is None:
        return
    line, column = int(match.group(1)), match.group(2)
    rows = data_lines(src)
    header = rows.pop(0)
    assert line in rows, err
    value = rows[line][header.index(column)]
    assert re.search(rf"\b{re.escape(value)}\b", err[match.end():]), (value, err)


@pytest.mark.parametrize(("build", "flags", "phrases", "any_of"),
                         [c[1:] for c in NETWORK_REFUSALS], ids=[c[0] for c in NETWORK_REFUSALS])
def test_network_refusals_write_nothing(
    build: Callable[[Path], Path], flags: list[str], phrases: list[str], any_of: list[str],
    tmp_path: Path, capsys: pytest.CaptureFixture[str], earlier_run: Path, request,
) -> None:
    src = build(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    # default output folder: not created
    err = refuse_main([src, *flags], capsys)
    _check_message(err, phrases, any_of)
    assert src.exists() == (request.node.callspec.id != "missing-file")
    if src.exists():
        _check_location(err, src, located=request.node.callspec.id in LOCATED)
    assert not (tmp_path / "in.solve").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    # an explicit, not yet existing --out: not created
    err = refuse_main([src, *flags, "--out", tmp_path / "new" / "out"], capsys)
    assert not (tmp_path / "new").exists()
    # an --out holding an earlier run: unchanged byte for byte, no stray files
    out = tmp_path / "earlier"
    shutil.copytree(earlier_run, out)
    expected = snapshot(out)
    err_json = refuse_main([src, *flags, "--out", out, "--json"], capsys)
    assert err_json == err
    assert snapshot(out) == expected


@pytest.mark.parametrize(("flags", "phrases"), [c[1:] for c in FLAG_REFUSALS],
                         ids=[c[0] for c in FLAG_REFUSALS])
def test_flag_refusals_are_one_line_and_write_nothing(
    flags: list[str], phrases: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str],
    earlier_run: Path,
) -> None:
    src = _example(tmp_path)
    err = refuse_main([src, *flags], capsys, one_line=True)
    _check_message(err, phrases, [])
    assert not (tmp_path / "in.solve").exists()
    out = tmp_path / "earlier"
    shutil.copytree(earlier_run, out)
    expected = snapshot(out)
    refuse_main([src, *flags, "--out", out], capsys, one_line=True)
    assert snapshot(out) == expected


def test_out_is_an_existing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = _example(tmp_path)
    target = tmp_path / "results"
    target.write_bytes(b"not a folder\n")
    err = refuse_main([src, "--out", target], capsys)
    assert "--out" in err and "results" in err
    assert target.read_bytes() == b"not a folder\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "results"]


def test_missing_input_argument(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_main(["solve"], capsys)
    assert_refusal(code, out, err, one_line=True)
    assert "INPUT" in err


# --------------------------------------------------------------------------- console scripts


def _entry_points() -> list[list[str]]:
    commands = [[sys.executable, "-m", "app.cli"]]
    assert VOLMAP.exists(), f"{VOLMAP} missing: is volmap installed in this environment?"
    commands.append([str(VOLMAP)])
    return commands


def _run_all(jobs: list[list[str]], cwd: Path) -> list[subprocess.CompletedProcess[str]]:
    """Run the commands two at a time (they are mostly start-up time)."""
    results: list[subprocess.CompletedProcess[str]] = []
    for i in range(0, len(jobs), 2):
        procs = [subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True) for cmd in jobs[i:i + 2]]
        for cmd, proc in zip(jobs[i:i + 2], procs, strict=True):
            out, err = proc.communicate(timeout=120)
            results.append(subprocess.CompletedProcess(cmd, proc.returncode, out, err))
    return results


def test_console_scripts_solve_identically(tmp_path: Path,
                                           example_runs: dict[str, Path]) -> None:
    src = _example(tmp_path)
    commands = _entry_points()
    jobs = [[*cmd, "solve", str(src), "--json", "--out", str(tmp_path / f"out{i}")]
            for i, cmd in enumerate(commands)]
    results = _run_all(jobs, tmp_path)
    for r in results:
        assert r.returncode == 0, r.stderr
        assert r.stderr == ""
    assert results[0].stdout == results[1].stdout
    summary = json.loads(results[0].stdout)
    assert summary == json.loads((tmp_path / "out0" / "summary.json").read_text(encoding="utf-8"))
    assert_outputs(tmp_path / "out0")
    for name in sorted(p.name for p in (tmp_path / "out0").iterdir()):
        assert (tmp_path / "out0" / name).read_bytes() == (tmp_path / "out1" / name).read_bytes()
    for name in ("points.csv", "stations.csv", "residuals.csv"):  # and as in-process
        assert (tmp_path / "out0" / name).read_bytes() == (
            example_runs["sparse"] / name).read_bytes()


def test_console_scripts_refuse_identically(tmp_path: Path, earlier_run: Path) -> None:
    cases: list[tuple[Path, list[str]]] = []
    (tmp_path / "missing").mkdir()
    cases.append((tmp_path / "missing" / "in.csv", []))
    for name, build in (("small", _small), ("coplanar", _sim(stations=_coplanar(5, False)))):
        (tmp_path / name).mkdir()
        cases.append((build(tmp_path / name), []))
    (tmp_path / "flags").mkdir()
    example = _example(tmp_path / "flags")
    # flags refused by click, before the numerical imports (fast); the rest is in-process above
    cases += [(example, flags) for name, flags, _ in FLAG_REFUSALS if name != "sigmas-both-0"]
    out = tmp_path / "earlier"
    shutil.copytree(earlier_run, out)
    expected = snapshot(out)

    commands = _entry_points()
    jobs, labels = [], []
    for src, flags in cases:
        extra = flags if "--out" in flags else [*flags, "--out", str(out)]
        for cmd in commands:
            jobs.append([*cmd, "solve", str(src), *extra])
            labels.append((src, tuple(flags)))
    results = _run_all(jobs, tmp_path)
    for i in range(0, len(results), 2):
        a, b = results[i], results[i + 1]
        for r in (a, b):
            assert_refusal(r.returncode, r.stdout, r.stderr)
        assert (a.returncode, a.stdout, a.stderr) == (b.returncode, b.stdout, b.stderr), labels[i]
    assert snapshot(out) == expected
    assert not (tmp_path / "missing" / "in.solve").exists()
    assert "24" in results[2].stderr and "28" in results[2].stderr
    assert "one height" in results[4].stderr


def test_a_segment_of_one_reading_is_left_out_with_a_warning(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    path = _one_obs_segment(tmp_path)
    summary = solve_ok([path, "--out", tmp_path / "o"], capsys)
    assert summary["segments"] == 5 and summary["observations"] == 179
    assert any("S4b" in w and "one reading" in w and "left out" in w
               for w in summary["warnings"])


@pytest.mark.parametrize(("spread_mm", "warns"), [(None, False), (200.0, False), (0.5, True),
                                                  (50.0, True)])
def test_a_nearly_coplanar_layout_warns(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        spread_mm: float | None, warns: bool) -> None:
    """Station heights spread by 0.5 mm solve, with u inflated ~200 times, and say so; the
    seed-000 layout (flatness 0.19) does not warn (checks.FLAT_LAYOUT_RATIO)."""
    stations = SEED000_STATIONS.copy()
    if spread_mm is not None:
        stations[:, 2] = -1000.0 + spread_mm * np.array([0.0, 1.0, -1.0, 0.5, -0.5])
    path = write_sim(seed000(stations=stations), tmp_path / "in.csv")
    summary = solve_ok([path, "--out", tmp_path / "o"], capsys)
    weak = [w for w in summary["warnings"] if "nearly in one plane" in w]
    assert bool(weak) == warns, summary["warnings"]
    if warns:
        assert "flatness" in weak[0] and "S1, S2, S3, S4, S5" in weak[0]


@pytest.mark.parametrize(("edit", "words"), [
    (lambda r: r | {"distance": "0"}, "blunder"),  # 0/0 in the scaled eq. 9-13
    # beyond 1 km: refused at its cell (app/cells.py), before eq. 9-13 could overflow
    (lambda r: r | {"x": repr(float(r["x"]) * 1e200)}, "column 'x': x = 6.00548e+202 mm is "
     "beyond ±1 km"),
])
def test_absurd_tables_are_refused_without_numpy_warnings(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], edit, words: str) -> None:
    import warnings

    src = rewrite(EXAMPLE, tmp_path / "in.csv", edit)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning (printed on stderr) fails the test
        err = refuse_main([src, "--out", tmp_path / "o"], capsys, one_line=True)
    assert words in err
    assert not (tmp_path / "o").exists()
