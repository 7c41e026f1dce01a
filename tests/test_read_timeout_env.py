"""VOLMAP_READ_TIMEOUT (app/cli/group.read_timeout): a bad value is one line naming the
variable, its value and the allowed range, exit 2 (issue 16: ``-1`` was taken, and every
session read was then given up as damaged, "did not finish in -0 s"; ``abc`` was 60 s
silently)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from app import paths
from app.cli import main

ROOT = Path(__file__).resolve().parents[1]
SEED000 = ROOT / "app" / "examples" / "seed000.csv"


def run(args: list[str], capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


@pytest.mark.parametrize("value", ["-1", "0", "0.05", "abc", "", "1e9", "nan", "inf", "1_0",
                                   "٣"])
def test_a_bad_value_is_one_line_naming_the_variable_and_the_range(value, tmp_path, capsys,
                                                                   monkeypatch) -> None:
    monkeypatch.setenv("VOLMAP_READ_TIMEOUT", value)
    monkeypatch.setattr(paths, "READ_TIMEOUT_S", None)
    code, out, err = run(["solve", str(SEED000), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and out == ""
    assert err == (f"volmap: error: environment variable VOLMAP_READ_TIMEOUT='{value}': must be "
                   "a number of seconds from 0.1 to 86400 (unset: 60)\n")
    assert not (tmp_path / "out").exists()  # refused before the command ran


@pytest.mark.parametrize(("value", "seconds"), [(None, 60.0), ("0.1", 0.1), (" 2.5 ", 2.5),
                                                ("86400", 86400.0)])
def test_a_good_value_sets_the_limit(value, seconds, capsys, monkeypatch) -> None:
    if value is None:
        monkeypatch.delenv("VOLMAP_READ_TIMEOUT", raising=False)
    else:
        monkeypatch.setenv("VOLMAP_READ_TIMEOUT", value)
    monkeypatch.setattr(paths, "READ_TIMEOUT_S", None)
    code, _, err = run(["--version"], capsys)
    assert code == 0, err
    assert paths.READ_TIMEOUT_S == seconds


def test_a_bad_value_through_the_entry_point_subprocess(tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-m", "app.cli", "export", str(tmp_path / "s.h5")],
                          capture_output=True, text=True, cwd=ROOT,
                          env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"),
                               "PYTHONPATH": str(ROOT), "VOLMAP_READ_TIMEOUT": "-1"})
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and "VOLMAP_READ_TIMEOUT='-1'" in proc.stderr
    assert "0.1 to 86400" in proc.stderr and "-0 s" not in proc.stderr
