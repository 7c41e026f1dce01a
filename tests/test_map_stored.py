"""``volmap map SESSION`` never replaces the map a session holds without ``--force`` (review
item 18): refused in one line (exit 2, the session byte-identical, no --out folder made), and
with ``--force`` replaced, saying so. Through the real entry point (app.cli.main)."""

from __future__ import annotations

import hashlib
import io
import json
import shutil
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

from app.cli import main
from app.session import read_session


def volmap(*args: object) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``volmap ARGS``."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err), pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    return int(info.value.code or 0), out.getvalue(), err.getvalue()


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def stored_degree(session: Path) -> int:
    return json.loads(read_session(session).results["map"].attrs["summary_json"])["degree"]


def test_a_stored_map_is_replaced_only_with_force(demo_run, tmp_path: Path) -> None:
    session = tmp_path / "session.h5"
    shutil.copy(demo_run(1).out / "session.h5", session)  # the demo's map: degree 3
    before = digest(session)
    code, out, err = volmap("map", session, "--out", tmp_path / "m4", "--degree", 4)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert str(session) in err and "/results/map: degree 3" in err and "--force" in err
    assert digest(session) == before and not (tmp_path / "m4").exists()

    observations = read_session(session).observations.copy()
    code, out, err = volmap("map", session, "--out", tmp_path / "m4", "--degree", 4, "--force")
    assert code == 0, err
    assert "replacing the earlier map: degree 3" in out
    assert stored_degree(session) == 4
    assert read_session(session).observations.equals(observations)  # results only
    code, _, err = volmap("report", session, "-o", tmp_path / "r.html")  # the flow goes on
    assert code == 0, err


def test_the_first_map_of_a_session_is_stored_then_guarded(demo_run, tmp_path: Path) -> None:
    demo = demo_run(1).out
    table, session = tmp_path / "t.csv", tmp_path / "s.h5"
    assert volmap("export", demo / "session.h5", "--format", "csv", "-o", table)[0] == 0
    assert volmap("import", table, "-o", session, "--machine", demo / "machine.toml")[0] == 0
    assert "map" not in read_session(session).results
    code, out, err = volmap("map", session, "--out", tmp_path / "m")
    assert code == 0, err
    assert f"stored in {session} (/results/map)" in out and stored_degree(session) == 4
    before = digest(session)
    code, _, err = volmap("map", session, "--out", tmp_path / "m2", "--degree", 3)
    assert code == 2 and "/results/map: degree 4" in err and digest(session) == before


def test_tables_of_a_session_not_yet_mapped_are_refused_naming_it(demo_run,
                                                                  tmp_path: Path) -> None:
    """``volmap export --format linuxcnc`` of a solved session without ``volmap map``: one line
    naming the session and what to run, exit 2, no output folder (review 7 CM8)."""
    demo = demo_run(1).out
    table, session = tmp_path / "t.csv", tmp_path / "s.h5"
    assert volmap("export", demo / "session.h5", "--format", "csv", "-o", table)[0] == 0
    assert volmap("import", table, "-o", session, "--machine", demo / "machine.toml")[0] == 0
    before = digest(session)
    code, out, err = volmap("export", session, "--format", "linuxcnc", "-o", tmp_path / "comp")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert str(session) in err and "no error map yet: run volmap map" in err
    assert digest(session) == before and not (tmp_path / "comp").exists()
