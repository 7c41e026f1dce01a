"""The suite's order under pytest-xdist (tests/conftest.py): the critical path first.

tests/test_linuxcnc.py is one xdist group, run by one worker while it waits on LinuxCNC (~140 s
on a quiet machine, the longest unit of the suite): under ``--dist loadgroup`` it must be the
first unit handed out. pytest-xdist's default ``--loadscope-reorder`` sorts the units by their
number of tests instead (the budget group's 19 before the LinuxCNC group's 9), so conftest turns
it off and sorts the items itself. Held here with xdist's own scheduler fed a collection shaped
like the suite's and this session's configuration.
"""

from __future__ import annotations

from pathlib import Path

import conftest
import pytest

#: (module, xdist group or None, number of tests), in collection (alphabetical) order
SUITE = (("test_angles.py", "angles", 14), ("test_budget.py", "budget", 19),
         ("test_layering.py", None, 3), ("test_linuxcnc.py", "linuxcnc", 9),
         ("test_report.py", None, 4), ("test_report_layout.py", None, 2),
         ("test_traceability.py", "traceability", 17), ("test_zeta.py", None, 2))


class Item:
    """What conftest's sort reads of a pytest item: its path and its xdist_group mark."""

    def __init__(self, module: str, group: str | None, k: int | str) -> None:
        self.path = Path("tests") / module
        self.group = group
        self.nodeid = f"tests/{module}::test_{k}"

    def get_closest_marker(self, name: str):
        return pytest.mark.xdist_group(self.group).mark if name == "xdist_group" and \
            self.group else None


class Node:
    """A pytest-xdist worker as its scheduler sees it: the units it was sent, in order."""

    def __init__(self, name: str, sent: list) -> None:
        self.gateway = type("Gateway", (), {"id": name})()
        self.shutting_down = False
        self._sent = sent

    def send_runtest_some(self, indexes: list[int]) -> None:
        self._sent.append((self.gateway.id, indexes))

    def shutdown(self) -> None:
        self.shutting_down = True


def test_the_linuxcnc_group_is_the_first_unit_handed_out(pytestconfig, monkeypatch) -> None:
    from xdist.scheduler import LoadGroupScheduling, loadscope

    items = [Item(m, g, k) for m, g, n in SUITE for k in range(n)]
    conftest.pytest_collection_modifyitems(pytestconfig, items)
    assert [i.path.name for i in items[:9]] == ["test_linuxcnc.py"] * 9
    # then the browser modules, the other groups (whole), the rest in collection order
    modules = list(dict.fromkeys(i.path.name for i in items))
    assert modules == ["test_linuxcnc.py", "test_report.py", "test_report_layout.py",
                       "test_angles.py", "test_budget.py", "test_traceability.py",
                       "test_layering.py", "test_zeta.py"]

    # three workers (as python3 tasks.py test on 2 cores), whatever this session's -n
    monkeypatch.setattr(loadscope, "parse_tx_spec_config", lambda config: ["popen"] * 3)
    sched = LoadGroupScheduling(pytestconfig)  # with this session's options (conftest's)
    sent: list = []
    nodes = [Node(f"gw{k}", sent) for k in range(3)]
    collection = [f"{i.nodeid}@{i.group}" if i.group else i.nodeid for i in items]
    for node in nodes:
        sched.add_node(node)
        sched.add_node_collection(node, collection)
    sched.schedule()
    first_node, first = sent[0]
    assert first_node == "gw0"
    assert {collection[i].split("::")[0] for i in first} == {"tests/test_linuxcnc.py"}
    assert len(first) == 9  # the whole group, on one worker


def test_a_group_spread_over_modules_runs_together(pytestconfig) -> None:
    """A group whose tests lie in two modules (tests/test_report.py DEMO1_REPORT: the demo
    report's renders, which share one load of the page) follows its first test, with
    ``-n 0`` as under pytest-xdist; the other modules stay whole and in their order."""
    suite = (("test_linuxcnc.py", "linuxcnc", 2), ("test_report.py", None, 1),
             ("test_report.py", "page", 1), ("test_report.py", None, 2),
             ("test_report_layout.py", None, 1), ("test_report_layout.py", "page", 2),
             ("test_zeta.py", None, 1))
    items = [Item(m, g, f"{i}{k}") for i, (m, g, n) in enumerate(suite) for k in range(n)]
    conftest.pytest_collection_modifyitems(pytestconfig, items)
    assert [(i.path.name, i.group) for i in items] == [
        ("test_linuxcnc.py", "linuxcnc")] * 2 + [
        ("test_report.py", None), ("test_report.py", "page"), ("test_report_layout.py", "page"),
        ("test_report_layout.py", "page"), ("test_report.py", None), ("test_report.py", None),
        ("test_report_layout.py", None), ("test_zeta.py", None)]
