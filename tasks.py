#!/usr/bin/env python3
"""Set up volmap in ./.venv (if needed) and run a task. Needs only Python 3.11+.

    python3 tasks.py demo    # set up, then run the whole chain on the built-in simulators
    python3 tasks.py test    # set up, then run ruff and the test suite (in parallel)

Extra arguments of ``test`` go to pytest (``python3 tasks.py test tests/test_plan.py -q``);
``-n 0`` runs in one process.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if sys.platform == "win32" else "bin")
STAMP = VENV / ".volmap-installed"


def run(*args: str | Path, env: dict[str, str] | None = None) -> None:
    code = subprocess.call([str(a) for a in args], cwd=ROOT, env=env)
    if code:
        sys.exit(code)


def setup() -> None:
    """Create .venv and install volmap with its test extra, again whenever pyproject changes."""
    if sys.version_info < (3, 11):  # noqa: UP036 - tasks.py may be run by an older python3
        sys.exit(f"volmap needs Python 3.11 or newer (this is {sys.version.split()[0]})")
    wanted = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if STAMP.exists() and STAMP.read_text() == wanted:
        return
    if not (BIN / "python").exists():
        print("creating .venv ...", flush=True)
        venv.create(VENV, with_pip=True)
    print("installing volmap into .venv ...", flush=True)
    run(BIN / "python", "-m", "pip", "install", "--quiet", "--upgrade", "pip")
    run(BIN / "python", "-m", "pip", "install", "--quiet", "-e", ".[test]")
    STAMP.write_text(wanted)


def demo() -> None:
    run(BIN / "volmap", "demo", "--out", "out/demo", "--force")


def workers() -> int:
    """pytest-xdist workers: one more than the cores this process may use, since the LinuxCNC
    and Chromium tests mostly wait (tests/conftest.py starts them first)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return cores + 1


def bytecode_env() -> dict[str, str]:
    """The environment of the test run: bytecode cached, under .venv/pycache if the caller's
    PYTHONDONTWRITEBYTECODE asked for none beside the sources.

    Without cached bytecode every process compiles volmap's modules again (0.12 s of CPU for
    each ``python -m app.cli`` a test starts), and every pytest-xdist worker rewrites the
    asserts of all ~120 test modules when it collects them: ~9 of its ~12 s of collection CPU
    (docs/testing.md, "Suite time")."""
    env = dict(os.environ)
    if env.pop("PYTHONDONTWRITEBYTECODE", ""):
        env.setdefault("PYTHONPYCACHEPREFIX", str(VENV / "pycache"))
    return env


def test() -> None:
    run(BIN / "ruff", "check", ".")
    args = sys.argv[2:]
    env = bytecode_env()
    if not any(a.startswith(("-n", "--numprocesses")) for a in args):
        args = ["-n", str(workers()), *args]
    if not any(a.startswith(("--dist", "-d")) for a in args) and "-n0" not in args \
            and not ("-n" in args and args[args.index("-n") + 1:][:1] == ["0"]):
        # one worker runs all of tests/test_linuxcnc.py (its xdist_group): one LinuxCNC at a
        # time, also with -n given
        args = ["--dist", "loadgroup", *args]
    run(BIN / "python", "-m", "pytest", *args, env=env)


TASKS = {"demo": demo, "test": test}

if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in TASKS:
        sys.exit(f"usage: python3 tasks.py {{{'|'.join(TASKS)}}}")
    setup()
    TASKS[sys.argv[1]]()
