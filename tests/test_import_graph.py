"""No import cycles inside the package, counting imports inside functions too: a cycle
held apart by a function-level import is still two modules that cannot be understood,
tested or replaced one without the other.

Two kinds of edge are left out, both because neither can start a cycle at import time:
imports under ``if TYPE_CHECKING:`` (annotations only), and the package root's lazy
re-export of the library API (``hclt_cli.__getattr__``), which modules reach only for
``__version__``.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "hclt_cli"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p) for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = defaultdict(set)
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        source = module_name(path)
        skipped = {id(n) for node in ast.walk(tree)
                   if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
                   for n in ast.walk(node)}
        if source == "hclt_cli":
            skipped |= {id(n) for node in ast.walk(tree)
                        if isinstance(node, ast.FunctionDef) and node.name == "__getattr__" for n in ast.walk(node)}
        for node in ast.walk(tree):
            if id(node) in skipped:
                continue
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("hclt_cli"):
                for alias in node.names:
                    target = f"{node.module}.{alias.name}"
                    graph[source].add(target if target in modules else node.module)
            elif isinstance(node, ast.Import):
                graph[source].update(a.name for a in node.names if a.name.startswith("hclt_cli"))
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return found


def test_the_checker_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert "hclt_cli.loop.tracker" in graph and graph["hclt_cli.trackers"]  # the graph was read
    assert cycles(graph) == []
