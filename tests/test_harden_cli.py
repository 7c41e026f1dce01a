"""Session 4 hardening of the command line (issue 11's rules, leftovers 1-4), through the real
entry point :func:`app.cli.main`: every refusal is exactly one ``volmap: error:`` line naming
the flag or file, exit status 2, and the folder unchanged.

1. Numeric options follow the cells' number rule (app/cells.py: ASCII decimals only), by one
   shared click type (app/cli/options.py) that every numeric option of every command uses.
2. ``solve --reject`` with no redundancy is refused, as ``map --reject`` is.
3. ``solve`` and ``map`` replace earlier results (their --out files, the session's
   ``/results/solve``) only with ``--force``, and say what they replaced.
4. stations.csv and residuals.csv carry the units / meaning / k lines, and volmap's readers of
   them (locate --stations, the session store) still read them.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import click
import numpy as np
import pytest

from app.cli.group import cli
from app.cli.options import Decimal, Integer
from tests.test_adversarial_io import SEED000, one_line_error, seed000_machine, volmap


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


# ---------------------------------------------------------------- 1. the number rule


def _commands(group: click.Group, prefix: str = ""):
    for name, command in group.commands.items():
        if isinstance(command, click.Group):
            yield from _commands(command, f"{prefix}{name} ")
        else:
            yield f"{prefix}{name}", command


def test_every_numeric_option_uses_the_shared_number_type() -> None:
    """No command reads a number with click's own float/int types (which take Python's
    float()/int() rule: ``1_0``, ``١``): each uses app.cli.options' DECIMAL or integer()."""
    numeric = []
    for name, command in _commands(cli):
        for param in command.params:
            kind = param.type
            if isinstance(kind, click.types.FloatParamType | click.types.IntParamType):
                numeric.append(f"{name} {param.name}")
                assert isinstance(kind, Decimal | Integer), (name, param.name, kind)
    assert len(numeric) >= 20, numeric  # the walk found the options (solve alone has 10)


# (command line up to the option, the option) — each option of a command that reads a number
NUMBER_OPTIONS = [
    (["solve", SEED000], "--sigma-ppm"),
    (["solve", SEED000], "--wavelength"),
    (["solve", SEED000], "--monte-carlo"),
    (["solve", SEED000], "--seed"),
    (["map", SEED000], "--degree"),
    (["map", SEED000], "--sigma-offset"),
    (["locate", "samples.csv", "--stations", "st.csv"], "--sync-window"),
    (["compare", "a.json", "b.json"], "--alpha"),
    (["run", "plan.toml", "--machine", "m", "--tracker", "t", "--session", "s.h5"],
     "--move-timeout"),
    (["sim"], "--time-scale"),
    (["sim"], "--machine-port"),
    (["demo", "--out", "demo"], "--seed"),
]


@pytest.mark.parametrize("value, why", [
    ("1_0", "underscores not allowed"),
    ("\u0661", "only the ASCII digits 0-9"),          # ARABIC-INDIC DIGIT ONE
    ("\uff11", "only the ASCII digits 0-9"),          # FULLWIDTH DIGIT ONE
    ("\u20091", "only ASCII spaces may surround"),    # THIN SPACE before the digit
    ("0x1", "hexadecimal not allowed"),
])
@pytest.mark.parametrize("head, option", NUMBER_OPTIONS,
                         ids=[f"{h[0]}{o}" for h, o in NUMBER_OPTIONS])
def test_numeric_options_take_ascii_decimals_only(tmp_path, capsys, monkeypatch, head, option,
                                                  value, why) -> None:
    """Python's float('1_0') is 10.0 and int('١') is 1: the options refuse both, saying why,
    like the CSV readers (app/cells.py), before anything is read or written."""
    monkeypatch.chdir(tmp_path)
    code, out, err = volmap(capsys, *head, option, value)
    one_line_error(code, err, f"'{option}'", why)
    assert out == "" and list(tmp_path.iterdir()) == []


def test_sim_triples_and_fault_rates_take_ascii_decimals_only(capsys) -> None:
    code, _, err = volmap(capsys, "sim", "--station", "1_0,0,0")
    one_line_error(code, err, "'--station'", "'1_0,0,0'")
    code, _, err = volmap(capsys, "sim", "--fault", "beam_break=0_1")
    one_line_error(code, err, "'--fault'", "underscores not allowed")


@pytest.mark.parametrize("fmt, setting", [
    ("sinumerik", "max_points=1_0"), ("sinumerik", "max_abs_value=0_5"),
    ("fanuc", "detection_unit=0.00\u0661"), ("fanuc", "interval=X=1_0"),
    ("grid", "spacing=\uff11\uff10"), ("linuxcnc", "max_trim=0x1"),
])
def test_export_set_numbers_take_ascii_decimals_only(tmp_path, capsys, fmt, setting) -> None:
    """``--set KEY=VALUE`` numbers (app/export_settings.py) follow the same rule: Python's
    int('1_0') and float('0_5') were taken."""
    code, out, err = volmap(capsys, "export", SEED000, "--format", fmt, "--set", setting,
                            "-o", tmp_path / "out")
    one_line_error(code, err, f"--set {setting}: ", "expected ")
    assert out == "" and not (tmp_path / "out").exists()


def test_plain_decimals_are_still_taken(tmp_path, capsys) -> None:
    """The rule refuses only what is not an ASCII decimal: ' 0.2', '+1e-4', '5.' are numbers."""
    code, _, err = volmap(capsys, "solve", SEED000, "--out", tmp_path / "a", "--sigma-ppm",
                          " 0.2", "--sigma-offset", "+1e-4", "--wavelength", "633.",
                          "--seed", "+3", "--json")
    assert code == 0, err
    import json

    summary = json.loads((tmp_path / "a" / "summary.json").read_text(encoding="utf-8"))
    assert (summary["sigma_ppm"], summary["sigma_offset_mm"]) == (0.2, 1e-4)


# ------------------------------------------------------ 2. --reject with nothing to test


def exact_table(path: Path) -> Path:
    """4 stations x 6 points, absolute distances: 24 observations for 3·6 + 3·4 - 6 = 24
    unknowns (redundancy 0: every residual is zero, no reading can be tested)."""
    stations = np.array([[-800., -600., -900.], [2200., -500., -300.], [2100., 1900., -1000.],
                         [-700., 1800., -200.]])
    points = np.array([[600., 550., -550.], [1200., 550., -850.], [1200., 850., -550.],
                       [600., 850., -850.], [900., 700., -700.], [750., 600., -600.]])
    rows = ["# distance: absolute", "station,point,x,y,z,distance"]
    rows += [f"S{i + 1},P{j + 1},{p[0]:.3f},{p[1]:.3f},{p[2]:.3f},{np.linalg.norm(p - s):.6f}"
             for i, s in enumerate(stations) for j, p in enumerate(points)]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_solve_reject_without_redundancy_is_refused(tmp_path, capsys) -> None:
    table = exact_table(tmp_path / "exact.csv")
    before = snapshot(tmp_path)
    code, _, err = volmap(capsys, "solve", table, "--reject")
    one_line_error(code, err, "exact.csv: --reject cannot test any reading", "24 observations",
                   "no redundancy (0)", "solve without --reject")
    assert snapshot(tmp_path) == before and not (tmp_path / "exact.solve").exists()
    code, out, err = volmap(capsys, "solve", table)  # without --reject: solved, nothing tested
    assert code == 0 and "nothing to test" in out, err


# ------------------------------------------------------ 3. nothing replaced without --force


def test_solve_refuses_to_replace_an_earlier_out_folder(tmp_path, capsys) -> None:
    out = tmp_path / "o"
    assert volmap(capsys, "solve", SEED000, "--out", out)[0] == 0
    before = snapshot(tmp_path)
    code, _, err = volmap(capsys, "solve", SEED000, "--out", out, "--sigma-ppm", "0.3")
    one_line_error(code, err, f"--out {out}: holds earlier results (points.csv",
                   "--force replaces them, or give another --out to keep both")
    assert snapshot(tmp_path) == before
    code, out_text, err = volmap(capsys, "solve", SEED000, "--out", out, "--sigma-ppm", "0.3",
                                 "--force")
    assert code == 0, err
    assert "replaced (--force): points.csv" in " ".join(out_text.split())
    assert snapshot(tmp_path) != before


def test_solve_refuses_to_replace_the_results_a_session_holds(tmp_path, capsys) -> None:
    session = tmp_path / "s.h5"
    assert volmap(capsys, "import", SEED000, "-o", session)[0] == 0
    assert volmap(capsys, "solve", session, "--out", tmp_path / "first")[0] == 0
    before = snapshot(tmp_path)
    # a new --out folder, but the session already holds /results/solve
    code, _, err = volmap(capsys, "solve", session, "--out", tmp_path / "second")
    one_line_error(code, err, f"{session}: already holds adjustment results (/results/solve: ",
                   "--force replaces it, or solve a copy of the session to keep both")
    assert snapshot(tmp_path) == before
    code, out, err = volmap(capsys, "solve", session, "--out", tmp_path / "second", "--force")
    assert code == 0 and "/results/solve" in " ".join(out.split()), err


def test_map_refuses_to_replace_an_earlier_out_folder(tmp_path, capsys) -> None:
    machine = seed000_machine(tmp_path)
    out = tmp_path / "m"
    args = ["map", SEED000, "--machine", machine, "--degree", "2", "--out", out]
    assert volmap(capsys, *args)[0] == 0
    before = snapshot(tmp_path)
    code, _, err = volmap(capsys, *args)
    one_line_error(code, err, f"--out {out}: holds earlier results (components.csv, model.json",
                   "--force replaces them")
    assert snapshot(tmp_path) == before
    code, stdout, err = volmap(capsys, *args, "--force")
    assert code == 0 and "replacing its components.csv" in stdout, err


# ---------------------------------------------------------------- 4. units lines


def test_stations_and_residuals_state_units_and_are_read_back(tmp_path, capsys) -> None:
    session = tmp_path / "s.h5"
    assert volmap(capsys, "import", SEED000, "-o", session)[0] == 0
    assert volmap(capsys, "solve", session, "--out", tmp_path / "o")[0] == 0
    for name, needles in (("stations.csv", ["# units: X, Y, Z, dead_path", "in mm", "in rad",
                                            "# u: standard uncertainty (1 sigma, k = 1)"]),
                          ("residuals.csv", ["# units: residual", "mm for a distance",
                                             "arcsec for hz and vt", "computed - observed",
                                             "k = 1"])):
        text = (tmp_path / "o" / name).read_text(encoding="utf-8")
        head = [line for line in text.splitlines() if line.startswith("#")]
        assert text.startswith("# ") and all(any(n in h for h in head) for n in needles), head
    # the readers: the session store (columns, not the '#' lines) and locate --stations
    from app.session import read_session

    stored = read_session(session).results["solve"].arrays
    assert {"station", "X", "dead_path", "u_dead_path"} <= set(stored["stations"])
    assert len(stored["residuals"]["residual"]) > 0
    from app.locate_io import read_stations

    stations, _ = read_stations(tmp_path / "o" / "stations.csv")
    assert len(stations.ids) == 5


def test_map_direct_files_state_units(tmp_path, capsys) -> None:
    machine = seed000_machine(tmp_path)
    assert volmap(capsys, "map", SEED000, "--machine", machine, "--degree", "2", "--direct",
                  "--out", tmp_path / "d")[0] == 0
    for name in ("stations.csv", "residuals.csv"):
        assert (tmp_path / "d" / name).read_text(encoding="utf-8").startswith("# units: ")


def test_a_copy_of_an_out_folder_is_refused_like_the_original(tmp_path, capsys) -> None:
    """The refusal looks at the files, not at a record of who wrote them."""
    assert volmap(capsys, "solve", SEED000, "--out", tmp_path / "o")[0] == 0
    shutil.copytree(tmp_path / "o", tmp_path / "copy")
    (tmp_path / "copy" / "points.csv").unlink()
    code, _, err = volmap(capsys, "solve", SEED000, "--out", tmp_path / "copy")
    one_line_error(code, err, "holds earlier results (point_covariance.csv")


def test_a_dangling_link_named_as_a_result_is_an_earlier_result(tmp_path, capsys) -> None:
    """A symbolic link named summary.json whose target is gone is still a file of the folder
    (exists() says no): refused like any earlier result, the link left as it is (review 6,
    PA2)."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").symlink_to(tmp_path / "gone.json")
    code, _, err = volmap(capsys, "solve", SEED000, "--out", out)
    one_line_error(code, err, "holds earlier results (summary.json); --force replaces them")
    assert (out / "summary.json").is_symlink() and not (tmp_path / "gone.json").exists()
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


def test_force_leaves_no_file_of_the_earlier_run(tmp_path, capsys) -> None:
    """--force replaces the earlier results as a whole: an earlier --monte-carlo's
    monte_carlo.csv, an earlier --direct map's stations.csv and residuals.csv do not stay
    beside results they do not belong to."""
    out = tmp_path / "o"
    assert volmap(capsys, "solve", SEED000, "--out", out, "--monte-carlo", "3")[0] == 0
    assert (out / "monte_carlo.csv").exists()
    assert volmap(capsys, "solve", SEED000, "--out", out, "--force")[0] == 0
    assert not (out / "monte_carlo.csv").exists() and (out / "points.csv").exists()
    machine = seed000_machine(tmp_path)
    args = ["map", SEED000, "--machine", machine, "--degree", "2", "--out", tmp_path / "m"]
    assert volmap(capsys, *args, "--direct")[0] == 0
    assert (tmp_path / "m" / "stations.csv").exists()
    assert volmap(capsys, *args, "--force")[0] == 0
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == sorted(
        ["components.csv", "model.json", "volumetric.csv", "summary.json"])


@pytest.mark.parametrize("value, refused", [("0", True), ("1e-12", False), ("0.5", False),
                                            ("1", True)])
def test_an_open_bound_refuses_the_bound_itself(tmp_path, capsys, value, refused) -> None:
    """--svd-threshold K is in (0, 1): 0 would truncate nothing and is refused like 1, the
    positive values are taken (review 6, CL1: the open lower bound read as closed)."""
    args = ["solve", SEED000, "--solver", "svd", "--svd-threshold", value, "--out",
            tmp_path / "o"]
    code, _, err = volmap(capsys, *args)
    if refused:
        one_line_error(code, err, "--svd-threshold", f"must be > 0 and < 1 (got {value})")
        assert not (tmp_path / "o").exists()
    else:
        assert code == 0, err


def test_a_range_callback_refuses_what_is_not_finite() -> None:
    """in_range's own check (a default or a caller's value that DECIMAL did not parse:
    DECIMAL refuses 'inf' and 'nan' text itself): not finite is refused in one line naming it
    (review 6, CL2)."""
    import click

    from app.cli.options import in_range

    check = in_range(0.0)
    for bad in (math.inf, -math.inf, math.nan):
        with pytest.raises(click.BadParameter, match=r"must be a finite number \(got "):
            check(None, None, bad)
    assert check(None, None, 0.0) == 0.0 and check(None, None, None) is None
