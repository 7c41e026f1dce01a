"""Shared fixtures: one ``volmap demo`` per seed for the whole test session, waits on conditions.

The demo (540 readings on the simulators, solve, map, exports, report) is the most expensive
thing the suite does; every test that needs a complete demo folder shares the one run of its
seed, made through the real entry point (:func:`app.cli.main`, as ``volmap demo --seed N``).
The folders are read-only for the tests: a test that changes a session works on a copy. At the
end of the session the fixture checks that nobody changed ``session.h5`` or ``demo.json``.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from browser import CHROMIUM, Chromium

# One BLAS thread per test process (and for the CLI processes the tests start): OpenBLAS's threads
# spin-wait, and on shared cores (the xdist workers, other jobs) its two-thread products cost
# 3-4x the CPU of one thread (tests/test_compare_rate.py on 2 busy cores: 27.6 s of CPU with 2
# threads, 7.7 s with 1). Results do not depend on it; set OPENBLAS_NUM_THREADS to override.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")


def pytest_configure(config: pytest.Config) -> None:
    """The same for a BLAS that a plugin loaded before this file (the variables act at load).

    And pytest-xdist's work units in the order :func:`pytest_collection_modifyitems` gives them:
    its ``--loadscope-reorder`` (the default) sorts them by their number of tests, so that
    ``--dist loadgroup`` started the test_budget, test_traceability and test_angles groups
    (19, 17, 14 tests) before the 9 of test_linuxcnc.py, the critical path."""
    from threadpoolctl import threadpool_limits

    config._volmap_blas_limit = threadpool_limits(  # kept: the limit holds for the session
        limits=int(os.environ["OPENBLAS_NUM_THREADS"]), user_api="blas")
    if hasattr(config.option, "loadscopereorder"):  # pytest-xdist is there
        config.option.loadscopereorder = False


@dataclass(frozen=True)
class DemoRun:
    """One ``volmap demo --seed N --out DIR`` run.

    Attributes
    ----------
    out : Path
        The demo folder.
    code : int
        Exit status of the command.
    stderr : str
        What the command printed on standard error (the console summary).
    """

    out: Path
    code: int
    stderr: str


_GUARDED = ("session.h5", "demo.json")


def _digest(folder: Path) -> dict[str, str]:
    return {name: hashlib.sha256((folder / name).read_bytes()).hexdigest()
            for name in _GUARDED if (folder / name).exists()}


def _shared_root(tmp_path_factory) -> Path:
    """The session's temporary root: shared by all pytest-xdist workers (each worker's own
    base folder ``popen-gwN`` lies in it), the base folder itself without xdist."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory) -> Iterator[Callable[[int], DemoRun]]:
    """``demo_run(seed)``: the session's one ``volmap demo --seed seed`` (made on first use).

    Under pytest-xdist the workers share it: the first worker that needs a seed makes it while
    holding a file lock (``flock``) and records the exit status, the console text and the
    guarded files' digests next to it; the others wait on the lock and read the record.
    """
    from app.cli import main

    root = _shared_root(tmp_path_factory)
    runs: dict[int, DemoRun] = {}
    digests: dict[int, dict[str, str]] = {}

    def get(seed: int) -> DemoRun:
        if seed not in runs:
            folder = root / f"demo-seed{seed}"
            record = root / f"demo-seed{seed}.json"
            with open(root / f"demo-seed{seed}.lock", "a") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file is closed
                if not record.exists():
                    out = folder / "demo"
                    folder.mkdir(exist_ok=True)
                    err = io.StringIO()
                    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as info:
                        main(["demo", "--out", str(out), "--seed", str(seed)])
                    code = info.value.code
                    done = {"code": 0 if code is None else int(code), "stderr": err.getvalue(),
                            "digests": _digest(out)}
                    record.write_text(json.dumps(done), encoding="utf-8")
                done = json.loads(record.read_text(encoding="utf-8"))
            runs[seed] = DemoRun(folder / "demo", done["code"], done["stderr"])
            digests[seed] = done["digests"]
        return runs[seed]

    yield get
    for seed, run in runs.items():
        assert _digest(run.out) == digests[seed], f"a test changed the shared demo {run.out}"


@pytest.fixture(scope="session")
def chromium(tmp_path_factory) -> Iterator[Callable[[], Chromium]]:
    """``chromium()``: this process's one headless Chromium (tests/browser.py), started on first
    use and restarted if it died; closed at the end of the session.

    Every browser test calls it after all its other assertions: with ``VOLMAP_NO_CHROMIUM`` set
    it skips the test there (so only the browser checks are dropped); without a Chromium
    installed it fails the test.
    """
    started: list[Chromium] = []

    def get() -> Chromium:
        if os.environ.get("VOLMAP_NO_CHROMIUM"):
            pytest.skip("VOLMAP_NO_CHROMIUM is set")
        if not Path(CHROMIUM).exists():
            pytest.fail("headless Chromium is needed: apt-get install -y "
                        "chromium-headless-shell (.ci/run does; or chromium)")
        if not started or not started[-1].alive:
            started.append(Chromium(CHROMIUM, tmp_path_factory.mktemp("chromium")))
        return started[-1]

    yield get
    for browser in started:
        browser.close()


#: Modules that mostly wait on another program, longest first: they start first, so that under
#: pytest-xdist (``python3 tasks.py test``: ``-n CORES+1 --dist loadgroup``) the CPU-bound tests
#: of the other workers run while they wait. test_linuxcnc.py is one xdist group (one worker,
#: one LinuxCNC at a time; the LinuxCNC lock of drivers/linuxcnc_headless.py serializes the
#: rest): the critical path, started at once.
FIRST = ("test_linuxcnc.py", "test_report.py", "test_report_layout.py")


def module_fixture_groups(items: list[pytest.Item]) -> dict[str, str]:
    """The modules (path → xdist group name) whose tests use a module-scoped fixture defined in
    the module itself, FIRST's and the modules with a group of their own apart.

    ``--dist loadgroup`` hands out every test without a group as a work unit of its own, so the
    tests of one module land on all the workers, and each worker made the module's fixture again
    (session 9: test_machine_state's ``maps`` three times, 2.7 s each; test_export_baseline's
    ``loop`` twice, 4.4 s). In one group per module the fixture is made once. FIRST's modules
    (the browser's) are spread on purpose: their tests wait on Chromium."""
    groups: dict[str, str] = {}
    for item in items:
        path = getattr(item, "path", None)
        info = getattr(item, "_fixtureinfo", None)
        if path is None or info is None or path.name in FIRST or path in groups:
            continue
        if item.get_closest_marker("xdist_group") is not None:
            continue
        module_id = item.nodeid.split("::", 1)[0]
        for defs in info.name2fixturedefs.values():
            if any(d.scope == "module" and getattr(d, "baseid", None) == module_id
                   for d in defs):
                groups[path] = f"module:{path.stem}"
                break
    return groups


def _group(item: pytest.Item | None) -> str | None:
    """The item's xdist group (``pytest.mark.xdist_group``), None without one."""
    mark = item.get_closest_marker("xdist_group") if item is not None else None
    return mark.args[0] if mark and mark.args else None


def pytest_collection_modifyitems(config, items: list[pytest.Item]) -> None:
    """FIRST's modules first; then the other xdist groups (each one work unit of many tests,
    its module fixture made once: the longest units start early); then the rest, as collected.
    A module with a module-scoped fixture of its own is one group (:func:`module_fixture_groups`).
    The sort is stable: modules stay whole (tests/test_schedule.py), but for a group whose
    tests lie in several modules (the demo report's renders, tests/test_report.py
    DEMO1_REPORT): its tests follow its first one, as pytest-xdist runs a group, also with
    ``-n 0`` (the page they share is open only while they run)."""
    groups = module_fixture_groups(items)
    for item in items:
        if getattr(item, "path", None) in groups:
            item.add_marker(pytest.mark.xdist_group(groups[item.path]))
    rank = {name: i for i, name in enumerate(FIRST)}

    def key(item: pytest.Item) -> int:
        if item.path.name in rank:
            return rank[item.path.name]
        return len(FIRST) + (_group(item) is None)

    items.sort(key=key)
    modules: dict[str, set] = {}
    for item in items:
        if _group(item):
            modules.setdefault(_group(item), set()).add(item.path)
    spread = {g for g, paths in modules.items() if len(paths) > 1}
    if spread:
        ordered, placed = [], set()
        for item in items:
            g = _group(item)
            if g in spread and g not in placed:
                placed.add(g)
                ordered += [i for i in items if _group(i) == g]
            elif g not in spread:
                ordered.append(item)
        items[:] = ordered


def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    """The report pages a group's tests share (tests/test_report.py ``SHARED``) closed after
    the group's last test: an open page's 3-D scenes cost the browser CPU while it waits."""
    report_tests = sys.modules.get("test_report")
    if report_tests is not None and report_tests.SHARED and _group(item) != _group(nextitem):
        report_tests.close_shared()


@pytest.fixture
def wait_until() -> Callable[..., None]:
    """``wait_until(condition, what, timeout=10.0)``: poll ``condition()`` until it is true.

    Instead of a fixed sleep: returns as soon as the condition holds (1 ms polls), fails the
    test naming ``what`` if it does not hold within ``timeout`` host seconds.
    """

    def wait(condition: Callable[[], object], what: str, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                pytest.fail(f"timed out after {timeout:g} s waiting for {what}")
            time.sleep(0.001)

    return wait
