"""The package's import graph, read from the source (no module is imported).

    python -m tests.architecture        # print the package graph (docs/architecture.md shows it)

Every ``import`` of a ``bridgelang`` module counts, wherever it sits: at a module's top, or
inside a function. A module is *heavy* when importing it pulls in a third-party package beyond
the cheap core dependencies (numpy, tabulate, tqdm, PyYAML): torch, mujoco, scipy, ..., through its own top-level imports or those of
the project modules it imports at its top. An import inside a function is there to keep a
heavy package out of a light module, so it is allowed only where it brings in a heavy package
the importing module does not already have.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "bridgelang"
LIGHT_THIRD_PARTY = {"numpy", "tabulate", "tqdm", "yaml"}  # cheap core dependencies
# Bottom to top; a package may import only packages before it (the root-level modules are their own nodes).
LAYERS = ("options", "registry", "extras", "core", "text", "envs", "grounding", "policies", "planners", "runner",
          "analysis", "demos", "cot", "serve", "cli", "__main__")


@dataclass(frozen=True)
class Import:
    source: str  # importing module
    target: str  # imported project module
    line: int
    in_function: bool


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _resolve(name: str, known: dict) -> str | None:
    """The project module an import names: ``a.b.c`` may be module ``a.b`` and attribute ``c``."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def _walk(tree: ast.AST):
    """(node, inside a function) for every import node."""
    stack = [(tree, False)]
    while stack:
        node, inside = stack.pop()
        for child in ast.iter_child_nodes(node):
            nested = inside or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child, inside
            stack.append((child, nested))


def imports() -> tuple[list[Import], dict[str, set[str]]]:
    """Every project import, and each module's third-party top-level imports."""
    known = modules()
    found, third = [], defaultdict(set)
    for name, path in known.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node, inside in _walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                targets = [".".join(base + ([node.module] if node.module else []))]
            elif isinstance(node, ast.ImportFrom):  # ``from pkg import mod`` imports mod (pkg's __init__ is incidental)
                subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in known]
                targets = subs or [node.module]
            else:
                targets = [a.name for a in node.names]
            for t in targets:
                if t.split(".")[0] == "bridgelang":
                    resolved = _resolve(t, known)
                    if resolved and resolved != name:
                        found.append(Import(name, resolved, node.lineno, inside))
                elif not inside and t.split(".")[0] not in sys.stdlib_module_names:
                    third[name].add(t.split(".")[0])
    return sorted(set(found), key=lambda i: (i.source, i.target, i.line)), third


def package_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "bridgelang"


def package_graph(found: list[Import]) -> dict[str, set[str]]:
    graph = defaultdict(set)
    for i in found:
        a, b = package_of(i.source), package_of(i.target)
        if a != b and b != "bridgelang":
            graph[a].add(b)
    return graph


def module_graph(found: list[Import]) -> dict[str, set[str]]:
    graph = defaultdict(set)
    for i in found:
        graph[i.source].add(i.target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan's algorithm)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(set(graph) | {w for ws in graph.values() for w in ws}):
        if v not in index:
            visit(v)
    return out


def heavy(found: list[Import], third: dict[str, set[str]]) -> dict[str, set[str]]:
    """Each module's heavy third-party packages, through its top-level imports."""
    top = defaultdict(set)
    for i in found:
        if not i.in_function:
            top[i.source].add(i.target)
    memo: dict[str, set[str]] = {}

    def of(m, seen=()):
        if m in memo:
            return memo[m]
        own = set(third.get(m, set())) - LIGHT_THIRD_PARTY
        for t in top.get(m, ()):
            if t not in seen:
                own |= of(t, (*seen, m))
        memo[m] = own
        return own

    return {m: of(m) for m in modules()}


def needless_inner_imports(found: list[Import], third: dict[str, set[str]]) -> list[str]:
    """Imports inside functions that bring in no heavy package the module lacks."""
    weight = heavy(found, third)
    return [f"{i.source}:{i.line} imports {i.target} inside a function"
            for i in found if i.in_function and not (weight[i.target] - weight[i.source])]


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    rank = {name: n for n, name in enumerate(LAYERS)}
    return [f"{a} -> {b}" for a, bs in sorted(graph.items()) for b in sorted(bs) if rank[b] >= rank[a]]


def graph_text(graph: dict[str, set[str]]) -> str:
    order = [p for p in LAYERS if p in graph or any(p in bs for bs in graph.values())]
    return "\n".join(f"{p:>10} -> {', '.join(sorted(graph[p], key=LAYERS.index)) or '(nothing)'}" for p in reversed(order))


if __name__ == "__main__":
    print(graph_text(package_graph(imports()[0])))
