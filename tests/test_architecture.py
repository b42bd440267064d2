"""The import graph: no cycle between the packages of ``server``, lazy imports included.

import-linter's layers contract (pyproject.toml) states the diagram; this checks the
property it rests on over the whole graph, also for modules no layer names. grimp (which
import-linter runs on) reads every import statement, those inside functions too.
"""

from __future__ import annotations

import itertools
from collections import defaultdict

import grimp
import pytest

TOP = "server"


def package(module: str) -> str:
    return ".".join(module.split(".")[:2])


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph(TOP, cache_dir=None)


def package_edges(graph: grimp.ImportGraph) -> dict[str, set[str]]:
    edges: dict[str, set[str]] = defaultdict(set)
    for module in graph.modules:
        for imported in graph.find_modules_directly_imported_by(module):
            a, b = package(module), package(imported)
            if a != b:
                edges[a].add(b)
    return edges


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """A cycle as a path that returns to its start, or None (depth-first, three colours)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)) is not None:
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state and (found := visit(node)) is not None:
            return found
    return None


def test_lazy_imports_are_in_the_graph(graph: grimp.ImportGraph) -> None:
    # server.cli imports its subcommands inside functions only, to start fast.
    assert "server.simserve.cli" in graph.find_modules_directly_imported_by("server.cli")


def test_no_import_cycle_between_packages(graph: grimp.ImportGraph) -> None:
    edges = package_edges(graph)
    cycle = find_cycle(edges)
    if cycle is not None:
        why = []
        for a, b in itertools.pairwise(cycle):
            pairs = [
                f"{m} -> {i}"
                for m in sorted(graph.find_descendants(a) | {a})
                if m in graph.modules
                for i in graph.find_modules_directly_imported_by(m)
                if package(i) == b
            ]
            why.append(pairs[0] if pairs else f"{a} -> {b}")
        pytest.fail(f"import cycle {' -> '.join(cycle)}: " + "; ".join(why))


def test_the_cycle_finder_finds_one() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}}) is None
