"""A rank defect the weights make, not the layout (issue 16, session 10): ``volmap solve
--sigma-angle 1e-6 --angle-weight 999999`` was refused as a "degenerate layout" of stations
that determine the network. The refusal now says the weights are the cause and names their
flags (app/adjustment/solve._rank_defect_cause, checks.describe_weighting); a layout that
does not determine the network is still named as such (tests/test_coplanar_rule.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.adjustment.checks import describe_weighting
from app.adjustment.model import State
from app.cli import main
from app.simulation import seed000, seed001

ROOT = Path(__file__).resolve().parents[1]
BASE = ["--distance", "absolute", "--sigma-offset", "0.001", "--sigma-ppm", "1"]


@pytest.fixture(scope="module")
def panel(tmp_path_factory) -> Path:
    """4 trackers with angles (seed 001); solved with --sigma-angle 1e-6 and weight 1."""
    path = tmp_path_factory.mktemp("panel") / "panel.csv"
    seed001(seed=5, grid_mm=250.0).to_csv(path, metadata={"operator": "test"})
    return path


def refusal(args: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    out, err = capsys.readouterr()
    assert exit_info.value.code == 2, (out, err)
    assert err.count("\n") == 1 and err.startswith("volmap: error: "), err
    return err


@pytest.mark.parametrize("flags, ratio", [
    # the angles 1e-12 arcsec (4.8e-18 rad): ~1e10 times smaller across than the distances
    (["--sigma-angle", "1e-6", "--angle-weight", "999999"], (1e9, 1e12)),
    # the distances weighed out instead: 1e11 mm against ~0.02 mm across
    (["--sigma-offset", "1e5", "--sigma-ppm", "0", "--range-weight", "1e-6"], (1e11, 1e14)),
])
def test_extreme_weights_are_refused_as_weights_not_layout(panel: Path, tmp_path: Path,
                                                           capsys, flags, ratio) -> None:
    out = tmp_path / "out"
    err = refusal(["solve", str(panel), *BASE, *flags, "--out", str(out)], capsys)
    assert "degenerate layout" not in err
    assert "weights make the normal matrix ill-conditioned" in err
    assert "the station layout is fine" in err
    for flag in ("--sigma-angle", "--angle-weight", "--sigma-offset", "--sigma-ppm",
                 "--range-weight"):
        assert flag in err
    assert str(panel) in err
    # the factor it reports between the angles' sigma across and the distances'
    factor = float(err.split(" times smaller")[0].rsplit(" ", 1)[1])
    assert ratio[0] < factor < ratio[1], err
    assert not out.exists()  # refused before anything is written


def test_the_same_layout_with_sane_weights_solves(panel: Path, tmp_path: Path,
                                                  capsys) -> None:
    """The control: the stations that were refused determine the network (1e-5 arcsec with
    weight 1, 2.2e-7 mm across against 5.6e-3 mm, a ratio of 2.5e4, solves; 1e-6 is refused)."""
    with pytest.raises(SystemExit) as exit_info:
        main(["solve", str(panel), *BASE, "--sigma-angle", "1e-5", "--out", str(tmp_path)])
    assert exit_info.value.code == 0, capsys.readouterr()


def test_extreme_weights_through_the_entry_point_subprocess(panel: Path, tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "app.cli", "solve", str(panel), *BASE, "--sigma-angle", "1e-6",
         "--angle-weight", "999999", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, cwd=ROOT,
        env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert "--angle-weight" in proc.stderr and "degenerate layout" not in proc.stderr


def test_distance_sigmas_far_apart_name_both_stations() -> None:
    """Without angles the message names the stations whose distance sigmas are furthest
    apart and their factor (by hand: 1e-9 mm at S2, 1e-3 mm elsewhere)."""
    net = seed000(seed=0).network()
    sigma = np.where(net.obs_station == 1, 1e-9, 1e-3)
    state = State(points=net.nominal.copy(), stations=np.zeros((net.n_stations, 3)) + 5000.0,
                  dead_path=np.zeros(net.n_segments),
                  orientation=np.tile(np.eye(3), (net.n_stations, 1, 1)))
    text = describe_weighting(net, state, sigma)
    assert f"station {net.station_ids[1]} (1e-09 mm)" in text
    assert "a factor of 1e+06" in text and "--instruments" in text


def test_one_stations_tiny_sigma_is_named_not_the_points_directions(tmp_path: Path,
                                                                     capsys) -> None:
    """An instruments file giving S1 sigma_offset = 1e-9 mm (the others 0.1 µm + 0.15 ppm):
    S1 outweighs the other stations ~1e10 times, the points' 3x3 blocks lose the others'
    directions in rounding, and the refusal said "the station directions do not span 3D
    space" of points seen from 4 stations. It names the sigmas now (app/adjustment/solve.
    _point_defect_cause); the same file with S1 at 1e-6 mm solves."""
    seed = ROOT / "app" / "examples" / "seed000.csv"
    inst = tmp_path / "instruments.toml"
    inst.write_text("[default]\nsigma_offset = 0.0001\nsigma_ppm = 0.15\n"
                    "[station.S1]\nsigma_offset = 1e-9\nsigma_ppm = 0\n")
    err = refusal(["solve", str(seed), "--instruments", str(inst), "--out",
                   str(tmp_path / "never")], capsys)
    assert "point(s) P1-01" in err and "do not span 3D space" not in err, err
    assert "the weights make the normal matrix ill-conditioned" in err
    assert "from station S1 (1e-09 mm)" in err and "--instruments" in err
    assert not (tmp_path / "never").exists()
    inst.write_text("[default]\nsigma_offset = 0.0001\nsigma_ppm = 0.15\n"
                    "[station.S1]\nsigma_offset = 1e-6\nsigma_ppm = 0\n")
    with pytest.raises(SystemExit) as info:
        main(["solve", str(seed), "--instruments", str(inst), "--out", str(tmp_path / "ok")])
    assert info.value.code in (0, None)
