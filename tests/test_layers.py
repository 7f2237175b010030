"""The layers hold: ``lint-imports`` keeps pyproject's contracts, and rgbde has no new import cycle."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Cycles allowed to stand (none today). A new cycle fails the test; so does one of these once it is gone.
KNOWN_CYCLES: set[frozenset] = set()


def _lint_imports() -> str:
    found = Path(sys.executable).with_name("lint-imports")
    path = str(found) if found.is_file() else shutil.which("lint-imports")
    if path is None:
        pytest.fail("lint-imports is missing: the layer contracts cannot be checked. "
                    "Install the dev extras: pip install -e '.[dev]' (import-linter)")
    return path


def test_lint_imports_keeps_every_contract():
    run = subprocess.run([_lint_imports(), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert "0 broken" in run.stdout and "5 kept" in run.stdout, run.stdout[-2000:]


def _cycles(graph) -> set[frozenset]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    modules = sorted(graph.modules)
    adj = {m: sorted(graph.find_modules_directly_imported_by(m)) for m in modules}
    index, low, on_stack, stack, found = {}, {}, set(), [], set()
    counter = 0
    for root in modules:
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = counter
                counter += 1
                stack.append(v)
                on_stack.add(v)
            recurse = False
            for j in range(i, len(adj[v])):
                w = adj[v][j]
                if w not in index:
                    work.append((v, j + 1))
                    work.append((w, 0))
                    recurse = True
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            if recurse:
                continue
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.add(frozenset(comp))
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[v])
    return found


def test_cycle_finder_finds_a_cycle():
    class Graph:
        modules = {"a", "b", "c", "d"}
        edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}

        def find_modules_directly_imported_by(self, m):
            return self.edges.get(m, set())

    assert _cycles(Graph()) == {frozenset({"a", "b", "c"})}


def test_no_import_cycle_but_the_known_ones():
    try:
        import grimp
    except ImportError:
        pytest.fail("grimp is missing (it comes with import-linter): pip install -e '.[dev]'")
    cycles = _cycles(grimp.build_graph("rgbde"))
    assert cycles - KNOWN_CYCLES == set(), "new import cycles"
    assert KNOWN_CYCLES - cycles == set(), "a known cycle is gone: remove it from KNOWN_CYCLES"
    for gone in ({"rgbde.learn.train", "rgbde.cli.cmd_train"},
                 {"rgbde.io.sequence", "rgbde.io.h5_layout", "rgbde.io.paper_layout"}):
        assert not any(set(gone) & c for c in cycles)
