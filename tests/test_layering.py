"""The house: the command line (``app/cli/``) is a shell on top of the numerical core.

Read from the source with ``ast`` (no module is imported, so a lazy import inside a function
counts as much as one at the top): no module of the core (``app/`` outside ``app/cli/``,
``drivers/``, ``procedures/``, ``reports/``) imports ``app.cli``, and the modules of ``app/cli/``
do not import one another in a circle.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = ROOT / "app" / "cli"
CORE_DIRS = ("app", "drivers", "procedures", "reports")


def module_name(path: Path) -> str:
    """Dotted module name of a source file under ROOT (a package's ``__init__`` is the package)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported(path: Path) -> Iterator[tuple[int, str]]:
    """(line, dotted name) of everything ``path`` imports, anywhere in the file.

    ``from P import n`` yields ``P`` and ``P.n`` (n may be a submodule); relative imports are
    resolved against the file's package; ``importlib.import_module("...")`` and
    ``__import__("...")`` with a literal name count too.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module_name(path).split(".")
    if path.name != "__init__.py":
        package.pop()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            yield node.lineno, module
            for alias in node.names:
                yield node.lineno, f"{module}.{alias.name}"
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            first = node.args[0]
            if (name in ("import_module", "__import__") and isinstance(first, ast.Constant)
                    and isinstance(first.value, str)):
                yield node.lineno, first.value


def is_cli(name: str) -> bool:
    return name == "app.cli" or name.startswith("app.cli.")


def core_files() -> list[Path]:
    files = [p for d in CORE_DIRS for p in sorted((ROOT / d).rglob("*.py"))]
    return [p for p in files if CLI not in p.parents]


def cli_graph() -> dict[str, set[str]]:
    """module -> the app.cli modules it imports (the package's own ``__init__`` included when
    it is named; the implicit import of a module's parent package is not an edge)."""
    modules = {module_name(p): p for p in sorted(CLI.rglob("*.py"))}
    graph = {}
    for name, path in modules.items():
        graph[name] = {target for _, target in imported(path)
                       if target in modules and target != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle (first module repeated at the end), or None: depth-first search."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt):], nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)):
            return cycle
    return None


def test_the_core_never_imports_the_command_line() -> None:
    files = core_files()
    # the scan sees the core (not an empty or mistaken glob) and nothing of app/cli/
    names = {module_name(p) for p in files}
    assert {"app.adjustment", "app.errormap", "app.session", "drivers.sim.world",
            "procedures.plan", "reports.html"} <= names
    assert not any(is_cli(n) for n in names)
    offenders = [f"{p.relative_to(ROOT)}:{line}: imports {target}"
                 for p in files for line, target in imported(p) if is_cli(target)]
    assert not offenders, "the core imports the command line:\n" + "\n".join(offenders)


def test_the_command_line_modules_import_one_another_without_a_cycle() -> None:
    graph = cli_graph()
    # the graph is the real one: the group gathers the commands, demo drives run
    assert {"app.cli.solve", "app.cli.run", "app.cli.demo"} <= graph["app.cli.group"]
    assert "app.cli.run" in graph["app.cli.demo"]
    assert graph["app.cli"] == {"app.cli.group"}
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle in app/cli: " + " -> ".join(cycle or [])


def test_find_cycle_finds_a_planted_cycle() -> None:
    """The cycle search itself, on graphs with known answers."""
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None  # a diamond is fine
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"x": {"y"}, "y": {"y2"}, "y2": {"y"}}) == ["y", "y2", "y"]


def test_only_the_command_line_reaches_the_simulators() -> None:
    """The simulators (``drivers/sim/``) are a stand-in for hardware: ``volmap sim`` and
    ``volmap demo`` start them; nothing of the core, the procedures or the reports may depend on
    them (app/export_baseline.py once read LinuxCNC sets through the simulated controller; the
    reader is drivers/linuxcnc_files.py now)."""
    files = [p for p in core_files() if ROOT / "drivers" not in p.parents]
    names = {module_name(p) for p in files}
    assert {"app.export_baseline", "app.session", "procedures.plan", "reports.html"} <= names
    offenders = [f"{p.relative_to(ROOT)}:{line}: imports {target}"
                 for p in files for line, target in imported(p)
                 if target == "drivers.sim" or target.startswith("drivers.sim.")]
    assert not offenders, "the core reaches the simulators:\n" + "\n".join(offenders)
