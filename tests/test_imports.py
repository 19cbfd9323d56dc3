"""The import graph of the two packages: no cycles, and ``scate_gym`` never imports torch.

Modules are found with :mod:`pkgutil` and read with :mod:`ast` (nothing is imported to build
the graph). Every import counts, at module level and inside functions alike: an import moved
into a function hides a cycle from Python's import machinery but not from the reader. Imports
under ``if TYPE_CHECKING:`` are left out (they never run).
"""

from __future__ import annotations

import ast
import functools
import pkgutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("scate_gym", "scate_model")
FORBIDDEN_IN_SCATE_GYM = ("torch", "scate_model")


@dataclass(frozen=True)
class Import:
    """One import statement's target as written (``a.b`` or ``a.b`` + name ``c``)."""

    module: str
    names: tuple[str, ...]
    line: int
    module_level: bool


def project_modules() -> dict[str, Path]:
    """``{dotted name: source file}`` of every module and package of :data:`PACKAGES`."""
    found: dict[str, Path] = {}

    def walk(folder: Path, prefix: str) -> None:
        for info in pkgutil.iter_modules([str(folder)]):
            name = f"{prefix}.{info.name}"
            if info.ispkg:
                found[name] = folder / info.name / "__init__.py"
                walk(folder / info.name, name)
            elif info.name != "__main__":
                found[name] = folder / f"{info.name}.py"

    for package in PACKAGES:
        found[package] = ROOT / package / "__init__.py"
        walk(ROOT / package, package)
    return found


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(name: str, path: Path) -> list[Import]:
    """Every import in the module ``name`` at ``path``, relative ones resolved, those under
    ``if TYPE_CHECKING:`` left out."""
    is_package = path.name == "__init__.py"
    found: list[Import] = []

    def visit(node: ast.AST, module_level: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child, module_level)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append(Import(alias.name, (), node.lineno, module_level))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = name.split(".")
                anchor = parts if is_package else parts[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            names = tuple(a.name for a in node.names)
            found.append(Import(base, names, node.lineno, module_level))
        inner = module_level and not isinstance(
            node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda
        )
        for child in ast.iter_child_nodes(node):
            visit(child, inner)

    visit(ast.parse(path.read_text(), filename=str(path)), True)
    return found


def targets(imp: Import, modules: dict[str, Path]) -> list[str]:
    """The project modules an import loads: ``from a.b import c`` is module ``a.b.c`` where
    that is one, else ``a.b``; modules outside the project give nothing."""
    out = [f"{imp.module}.{n}" for n in imp.names if f"{imp.module}.{n}" in modules]
    if len(out) < len(imp.names) or not imp.names:
        if imp.module in modules:
            out.append(imp.module)
    return out


@dataclass(frozen=True)
class Edge:
    source: str
    target: str
    line: int
    module_level: bool

    def __str__(self) -> str:
        where = "" if self.module_level else ", inside a function"
        return f"{self.source} -> {self.target} (line {self.line}{where})"


@functools.cache
def import_graph() -> dict[str, dict[str, Edge]]:
    """``{module: {imported project module: first such import}}``."""
    modules = project_modules()
    graph: dict[str, dict[str, Edge]] = {m: {} for m in modules}
    for name, path in modules.items():
        for imp in imports_of(name, path):
            for target in targets(imp, modules):
                if target != name and target not in graph[name]:
                    graph[name][target] = Edge(name, target, imp.line, imp.module_level)
    return graph


def strongly_connected(graph: dict[str, dict[str, Edge]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(sorted(component))
    return sorted(components)


def one_cycle(graph: dict[str, dict[str, Edge]], component: list[str]) -> list[Edge]:
    """A shortest cycle through the first module of ``component`` (breadth first)."""
    members, start = set(component), component[0]
    parent: dict[str, Edge] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for target, edge in sorted(graph[node].items()):
                if target == start:
                    path = [edge]
                    while path[0].source != start:
                        path.insert(0, parent[path[0].source])
                    return path
                if target in members and target not in parent:
                    parent[target] = edge
                    following.append(target)
        frontier = following
    raise AssertionError(f"{component} is not strongly connected")


def test_the_walker_sees_relative_function_level_and_type_checking_imports(tmp_path) -> None:
    source = textwrap.dedent(
        """
        from typing import TYPE_CHECKING
        from . import sibling
        from .sub import thing
        import scate_gym.world

        if TYPE_CHECKING:
            from scate_gym import env
        else:
            import scate_gym.lidar

        def later():
            from ..other import name
        """
    )
    path = tmp_path / "mod.py"
    path.write_text(source)
    found = {(i.module, i.names, i.module_level) for i in imports_of("pkg.inner.mod", path)}
    assert found == {
        ("typing", ("TYPE_CHECKING",), True),
        ("pkg.inner", ("sibling",), True),
        ("pkg.inner.sub", ("thing",), True),
        ("scate_gym.world", (), True),
        ("scate_gym.lidar", (), True),
        ("pkg.other", ("name",), False),
    }
    modules = {m: Path() for m in ("pkg.inner", "pkg.inner.sibling", "pkg.inner.sub")}
    assert targets(Import("pkg.inner", ("sibling",), 1, True), modules) == ["pkg.inner.sibling"]
    assert targets(Import("pkg.inner.sub", ("thing",), 1, True), modules) == ["pkg.inner.sub"]
    assert targets(Import("numpy", (), 1, True), modules) == []


def test_cycle_finder_reports_each_cycle_and_ignores_a_chain() -> None:
    def edges(pairs: list[tuple[str, str]]) -> dict[str, dict[str, Edge]]:
        graph: dict[str, dict[str, Edge]] = {n: {} for pair in pairs for n in pair}
        for a, b in pairs:
            graph[a][b] = Edge(a, b, 1, True)
        return graph

    graph = edges([("a", "b"), ("b", "c"), ("c", "a"), ("c", "d"), ("e", "f"), ("f", "e")])
    assert strongly_connected(graph) == [["a", "b", "c"], ["e", "f"]]
    assert [(e.source, e.target) for e in one_cycle(graph, ["a", "b", "c"])] == [
        ("a", "b"),
        ("b", "c"),
        ("c", "a"),
    ]
    assert strongly_connected(edges([("a", "b"), ("b", "c"), ("a", "c")])) == []


def test_the_walker_finds_both_packages_and_their_imports() -> None:
    graph = import_graph()
    assert {"scate_gym", "scate_gym.world", "scate_model.learn.train"} <= graph.keys()
    assert "scate_gym.rotation" in graph["scate_gym.world"]
    assert "scate_gym.io" in graph["scate_model.learn.checkpoint"]


def test_no_import_cycle_between_project_modules() -> None:
    graph = import_graph()
    cycles = strongly_connected(graph)
    lines = []
    for component in cycles:
        lines.append(f"cycle among {', '.join(component)}:")
        lines.extend(f"    {edge}" for edge in one_cycle(graph, component))
    assert not cycles, "import cycles (every import counts, inside functions too):\n" + "\n".join(
        lines
    )


def test_scate_gym_does_not_import_torch_or_scate_model_at_module_level() -> None:
    modules = project_modules()
    offenders = []
    for name, path in modules.items():
        if not name.startswith("scate_gym"):
            continue
        for imp in imports_of(name, path):
            root = imp.module.split(".")[0]
            if imp.module_level and root in FORBIDDEN_IN_SCATE_GYM:
                offenders.append(f"{path.relative_to(ROOT)}:{imp.line} imports {imp.module}")
    assert not offenders, "scate_gym must not import torch nor scate_model at module level:\n" + (
        "\n".join(offenders)
    )


def test_importing_every_scate_gym_module_leaves_torch_out() -> None:
    names = sorted(m for m in project_modules() if m.startswith("scate_gym"))
    script = textwrap.dedent(
        f"""
        import importlib, sys
        for name in {names!r}:
            importlib.import_module(name)
        print(sorted(m for m in sys.modules if m.split(".")[0] in {FORBIDDEN_IN_SCATE_GYM!r}))
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=240
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]", f"importing scate_gym loaded {done.stdout.strip()}"
