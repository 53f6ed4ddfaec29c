"""The house by role (docs/DESIGN.md §1): imports only go down the floors, and no module imports
itself through others. Read from the source, every import counted (inside functions and
``TYPE_CHECKING`` blocks too), so a loop hidden in a late import fails here as well."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

FLOORS = [
    ("world",),
    ("srmr_actors",),  # the shared modules at the top of srmr_actors/
    ("srmr_actors.learning", "srmr_actors.cluster"),
    ("srmr_actors.protocol", "srmr_actors.engine"),
    ("srmr_actors.transport",),
    ("srmr_actors.trace",),
    ("srmr_actors.view",),
    ("srmr_actors.actors",),
    ("srmr_actors.experiments",),
    ("tools",),
    ("srmr",),
]
"""Lowest first. A module may import its own package and the floors below it, never a floor above
nor another package of its own floor."""

SHARED_MODULES_AT_MOST = 6


def _modules() -> dict[str, Path]:
    found = {}
    for top in ("world", "srmr_actors", "tools", "srmr"):
        for path in (ROOT / top).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            found[name] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        out.update(t for t in targets if t in modules and t != name)
    return out


def _package(name: str) -> str:
    """The package a module belongs to for the floors: its longest prefix that names a floor."""
    floors = sorted((p for floor in FLOORS for p in floor), key=len, reverse=True)
    return next(p for p in floors if name == p or name.startswith(p + "."))


def _floor(package: str) -> int:
    return next(i for i, floor in enumerate(FLOORS) if package in floor)


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def test_every_import_goes_down_the_floors_or_stays_in_its_package() -> None:
    wrong = []
    for name, deps in _graph().items():
        here = _package(name)
        for dep in deps:
            there = _package(dep)
            if there != here and _floor(there) >= _floor(here):
                wrong.append(f"{name} imports {dep} ({there} is not below {here})")
    assert not wrong, "\n".join(sorted(wrong))


def test_no_module_imports_itself_through_others() -> None:
    graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    loops: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                loops.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not loops, f"import loops: {loops}"


def test_the_checks_see_a_loop_and_an_upward_import() -> None:
    # the two checks above would pass on a graph they cannot read; show they read this one
    graph = _graph()
    assert "srmr_actors.protocol.activation" in graph["srmr_actors.protocol.world_episode"]
    assert "srmr_actors.actors.launcher" in graph["srmr_actors.experiments.runner"]
    assert _floor(_package("srmr_actors.actors.launcher")) > _floor(_package("srmr_actors.protocol.inbox"))


def test_srmr_actors_keeps_only_shared_modules_at_its_top() -> None:
    top = sorted(p.stem for p in (ROOT / "srmr_actors").glob("*.py") if p.name != "__init__.py")
    assert len(top) <= SHARED_MODULES_AT_MOST, top
    packages = {p.name for p in (ROOT / "srmr_actors").iterdir() if (p / "__init__.py").exists()}
    assert {f"srmr_actors.{p}" for p in packages} == {p for floor in FLOORS[2:] for p in floor if "." in p}


def test_nothing_imports_the_cluster_engine_until_a_cluster_is_asked_for() -> None:
    # the cluster extra is optional: an experiment, a learn and the command line must not need it
    code = ("import sys, tools.cli, srmr, srmr_actors.experiments.runner, srmr_actors.engine.trials, "
            "srmr_actors.cluster; tools.cli.build_parser(); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('distributed', 'dask')))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "[]", done.stdout + done.stderr
