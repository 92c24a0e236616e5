"""The import layering of the project (docs/DESIGN.md, "Layers"), read from the sources.

Every project source file is parsed with :mod:`ast`; every ``import`` / ``from ... import``
counts, wherever it stands (module level, inside a function, under ``if TYPE_CHECKING:``),
because a lazy import is still a dependency. From those statements the module graph is built
and two rules are checked:

* **layers**: a package imports only from its own layer or the ones below it,
  ``puma_gym`` (core) < ``baselines`` < ``agents`` < ``leaderboard`` < ``benchmarks``;
* **no cycles**: no chain of project modules leads back to where it started (a package's
  ``__init__`` counts as the module ``pkg``; importing ``pkg.mod`` is an edge to ``pkg.mod``
  only, not to ``pkg``, since every package re-exporting its own modules would otherwise be
  a cycle).

A failure names the file, line and import statement to change.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LAYERS: tuple[str, ...] = ("puma_gym", "baselines", "agents", "leaderboard", "benchmarks")
"""Top-level project packages, lowest layer first: each may import only those before it."""


@dataclass(frozen=True)
class Edge:
    """One import statement from module ``source`` of module ``target`` (file:line)."""

    source: str
    target: str
    file: str
    line: int

    def where(self) -> str:
        return f"{self.file}:{self.line}: {self.source} imports {self.target}"


def module_name(path: Path, root: Path) -> str:
    """Dotted module name of a source file below ``root`` (``pkg/__init__.py`` -> ``pkg``)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(name: str, modules: set[str]) -> str | None:
    """The longest prefix of the dotted ``name`` that is a project module, else None."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in modules:
            return cand
    return None


def imports_of(source: str, module: str, is_package: bool) -> list[tuple[str, int]]:
    """Every imported dotted name in ``source`` with its line, anywhere in the tree.

    ``from a.b import c`` gives ``a.b.c`` (resolved by :func:`_resolve` to ``a.b.c`` if that
    is a module, else to ``a.b``); relative imports are made absolute against ``module``.
    """
    out: list[tuple[str, int]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.extend((alias.name, node.lineno) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = module.split(".") if is_package else module.split(".")[:-1]
                pkg = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join([*pkg, base] if base else pkg)
            out.extend((f"{base}.{alias.name}", node.lineno) for alias in node.names)
    return out


def build_graph(sources: dict[str, tuple[str, str, bool]]) -> list[Edge]:
    """Import edges between project modules.

    ``sources`` maps a module name to ``(file label, source text, is_package)``.
    """
    modules = set(sources)
    edges: dict[tuple[str, str], Edge] = {}
    for mod, (label, text, is_pkg) in sorted(sources.items()):
        for name, line in imports_of(text, mod, is_pkg):
            target = _resolve(name, modules)
            if target is None or target == mod or (mod, target) in edges:
                continue
            edges[(mod, target)] = Edge(mod, target, label, line)
    return sorted(edges.values(), key=lambda e: (e.file, e.line, e.target))


def _layer(module: str) -> int | None:
    top = module.split(".")[0]
    return LAYERS.index(top) if top in LAYERS else None


def upward_imports(edges: list[Edge]) -> list[str]:
    """Every edge that imports from a higher layer, described."""
    bad = []
    for e in edges:
        src, dst = _layer(e.source), _layer(e.target)
        if src is not None and dst is not None and dst > src:
            bad.append(
                f"{e.where()} (upward: {LAYERS[src]} may import only "
                f"{', '.join(LAYERS[: src + 1])})"
            )
    return bad


def import_cycles(edges: list[Edge]) -> list[str]:
    """One described cycle per strongly connected group of modules (Tarjan)."""
    graph: dict[str, list[Edge]] = {}
    for e in edges:
        graph.setdefault(e.source, []).append(e)
        graph.setdefault(e.target, [])
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(v: str) -> None:  # recursion depth: at most the number of modules (~150)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for e in graph[v]:
            w = e.target
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    described = []
    for group in groups:
        members = set(group)
        start = min(group)
        # shortest path back to start inside the group (BFS), as the edges to break
        prev: dict[str, Edge] = {}
        frontier = [start]
        found: Edge | None = None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for e in graph[v]:
                    if e.target == start:
                        found = e
                        break
                    if e.target in members and e.target not in prev and e.target != start:
                        prev[e.target] = e
                        nxt.append(e.target)
                if found is not None:
                    break
            frontier = nxt
        assert found is not None
        path = [found]
        while path[-1].source != start:
            path.append(prev[path[-1].source])
        path.reverse()
        described.append(
            f"cycle of {len(members)} modules ({', '.join(sorted(members))}):\n    "
            + "\n    ".join(e.where() for e in path)
        )
    return described


def project_sources(root: Path = ROOT) -> dict[str, tuple[str, str, bool]]:
    """Every ``.py`` file of the layered packages: module -> (path, text, is_package)."""
    out = {}
    for top in LAYERS:
        for path in sorted((root / top).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            out[module_name(path, root)] = (rel, path.read_text(), path.name == "__init__.py")
    return out


# ---------------------------------------------------------------------------- the tests
def test_the_project_imports_only_downward_and_without_cycles() -> None:
    sources = project_sources()
    assert "puma_gym.control.stack" in sources and "leaderboard.evaluate" in sources
    edges = build_graph(sources)
    assert len(edges) > 100  # the parser sees the project's imports
    problems = upward_imports(edges) + import_cycles(edges)
    assert not problems, "import layering violated:\n" + "\n".join(problems)


def _synthetic(files: dict[str, str]) -> list[Edge]:
    sources = {}
    for mod, text in files.items():
        is_pkg = mod.endswith(".__init__")
        name = mod.removesuffix(".__init__")
        sources[name] = (mod.replace(".", "/") + ".py", text, is_pkg)
    return build_graph(sources)


def test_an_upward_import_inside_a_function_is_reported() -> None:
    edges = _synthetic(
        {
            "puma_gym.__init__": "",
            "puma_gym.envs": "def f():\n    from baselines import make_stack\n",
            "baselines.__init__": "from puma_gym.envs import x\n",
        }
    )
    bad = upward_imports(edges)
    assert len(bad) == 1
    assert "puma_gym/envs.py:2: puma_gym.envs imports baselines (upward" in bad[0]
    assert import_cycles(edges)  # and the two import each other


def test_a_type_checking_import_is_an_edge() -> None:
    edges = _synthetic(
        {
            "agents.__init__": "",
            "agents.a": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
            "    import leaderboard.cells\n",
            "leaderboard.__init__": "",
            "leaderboard.cells": "",
        }
    )
    assert [e.target for e in edges] == ["leaderboard.cells"]
    assert "agents/a.py:3: agents.a imports leaderboard.cells" in upward_imports(edges)[0]


def test_a_cycle_of_three_is_reported_with_its_edges() -> None:
    edges = _synthetic(
        {
            "puma_gym.__init__": "",
            "puma_gym.a": "import puma_gym.b\n",
            "puma_gym.b": "from puma_gym import c\n",
            "puma_gym.c": "def g():\n    from . import a\n",
            "puma_gym.d": "import puma_gym.a\n",  # into the cycle, not part of it
        }
    )
    (cycle,) = import_cycles(edges)
    assert "cycle of 3 modules (puma_gym.a, puma_gym.b, puma_gym.c)" in cycle
    assert "puma_gym/c.py:2: puma_gym.c imports puma_gym.a" in cycle
    assert "puma_gym.d" not in cycle.split(":\n")[1]
    assert not upward_imports(edges)


def test_from_package_import_name_resolves_to_the_package_or_the_module() -> None:
    edges = _synthetic(
        {
            "puma_gym.__init__": "",
            "puma_gym.fast.__init__": "from puma_gym.fast.pieces import f\n",
            "puma_gym.fast.pieces": "",
            "puma_gym.fast.stack": "from puma_gym.fast import pieces, f\nfrom .pieces import g\n",
        }
    )
    got = {(e.source, e.target) for e in edges}
    assert got == {
        ("puma_gym.fast", "puma_gym.fast.pieces"),
        ("puma_gym.fast.stack", "puma_gym.fast.pieces"),
        ("puma_gym.fast.stack", "puma_gym.fast"),
    }
    assert not import_cycles(edges)
