"""``volmap run``'s session and journal never replace an input of the run (review 4, finding 1):
``--session PLAN --force`` deleted the plan, measured every stop, then failed to build the
session; ``--force`` replaced any file at all. Through the real entry point against the
simulators (:class:`~drivers.sim.world.World`, as tests/test_run.py)."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.cli import main
from app.cli.demo import DEMO_TIME_SCALE, MACHINE_TOML
from drivers.sim.world import World

PLAN = """\
machine = "machine.toml"

[grid]
pattern = "perimeter"
planes = { count = 2, from = -150.0, to = -850.0 }
x = [150.0, 1350.0]
y = [120.0, 1080.0]
points = 8

[[offsets]]
name = "T1"
t = [0.0, 0.0, -100.0]

[[stations]]
id = "S1"
position = [-150.0, -180.0, -1300.0]
[[stations]]
id = "S2"
position = [1650.0, -30.0, -800.0]
[[stations]]
id = "S3"
position = [1650.0, 1380.0, -1100.0]
[[stations]]
id = "S4"
position = [-150.0, 1230.0, -500.0]
[[stations]]
id = "S5"
position = [750.0, -330.0, -950.0]

[measure]
samples = 1
sample_s = 0.001
settle_s = 0.0
sigma_offset_mm = 0.0001
sigma_ppm = 0.15
"""


@pytest.fixture
def world() -> Iterator[World]:
    w = World(time_scale=DEMO_TIME_SCALE, seed=1)
    w.start()
    try:
        yield w
    finally:
        w.stop()


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    (tmp_path / "machine.toml").write_text(MACHINE_TOML, encoding="utf-8")
    (tmp_path / "plan.toml").write_text(PLAN, encoding="utf-8")
    return tmp_path


def volmap(capsys, *args) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    return int(info.value.code or 0), out, err


def run(world: World, plan: Path, session: Path, *extra) -> list:
    a = world.addresses
    return [
        "run",
        plan,
        "--machine",
        a.machine_url,
        "--tracker",
        a.tracker_url,
        "--session",
        session,
        "--yes",
        *extra,
    ]


def digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir()}


def one_line(code: int, out: str, err: str) -> str:
    assert code == 2, (out, err)
    assert out == "" and len(err.splitlines()) == 1 and err.startswith("volmap: error:"), err
    return err


@pytest.mark.parametrize("name", ["plan.toml", "machine.toml"])
@pytest.mark.parametrize("force", [False, True])
def test_the_session_is_never_an_input(
    world: World, folder: Path, capsys, name: str, force: bool
) -> None:
    """--session PLAN (or the machine file), with or without --force: one line, exit 2, no
    file touched, nothing measured, and no advice to --force."""
    before = digests(folder)
    err = one_line(
        *volmap(
            capsys,
            *run(world, folder / "plan.toml", folder / name, *(["--force"] if force else [])),
        )
    )
    assert f"--session {folder / name}: is the " in err and "an input of this run" in err, err
    assert "--force" not in err, err
    assert digests(folder) == before  # unchanged, and no journal: nothing was measured


def test_the_journal_is_never_an_input(world: World, folder: Path, capsys) -> None:
    """A session whose journal (SESSION.journal) would be the plan."""
    plan = folder / "s.journal"
    plan.write_text(PLAN, encoding="utf-8")
    before = digests(folder)
    for extra in ([], ["--force"], ["--resume"]):
        err = one_line(*volmap(capsys, *run(world, plan, folder / "s", *extra)))
        assert f"its journal {plan}: is the plan" in err, err
        assert digests(folder) == before


def test_force_replaces_only_a_volmap_session(world: World, folder: Path, capsys) -> None:
    """--force on a file that is not a volmap session (or journal) is refused, the file kept;
    on a session of an earlier run it starts over."""
    plan, session = folder / "plan.toml", folder / "s.h5"
    session.write_bytes(b"the lab's notes, not a session\n")
    err = one_line(*volmap(capsys, *run(world, plan, session, "--force")))
    assert f"{session} exists and is not a volmap session (HDF5)" in err, err
    assert session.read_bytes() == b"the lab's notes, not a session\n"
    assert not (folder / "s.h5.journal").exists()
    session.unlink()
    journal = folder / "s.h5.journal"
    journal.write_bytes(b'{"not": "a journal"}\n')
    err = one_line(*volmap(capsys, *run(world, plan, session, "--force")))
    assert f"{journal} exists and is not a volmap journal" in err, err
    assert journal.read_bytes() == b'{"not": "a journal"}\n'
    journal.unlink()
    # a session and journal of volmap: without --force refused (the advice names --force),
    # with --force replaced by a new run
    code, out, err = volmap(capsys, *run(world, plan, session))
    assert code == 0 and "finished: 80 readings" in out, err
    err = one_line(*volmap(capsys, *run(world, plan, session)))
    assert "exists: --resume continues it, --force starts over" in err, err
    code, out, err = volmap(capsys, *run(world, plan, session, "--force"))
    assert code == 0 and "finished: 80 readings" in out, err
