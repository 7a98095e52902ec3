"""The package's shape: no import cycle, the import-linter contracts of pyproject.toml, and a root
that holds only the core modules and the folders (DESIGN.md's map)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = {
    "__init__.py", "__main__.py", "atomic.py", "batch.py", "engine.py", "fidelity.py", "handover.py",
    "kinematics.py", "log.py", "motion.py", "partner_fit.py", "plugins.py", "prepare.py", "run.py",
    "scaffold.py", "scenarios.py", "stats.py", "study.py", "study_run.py",
}  # fmt: skip
FOLDERS = {
    "bench", "cli", "features", "labeling", "learn", "metrics", "pipelines", "readers", "report",
    "studies", "testing", "viz",
}  # fmt: skip


def _cycles(graph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), over direct imports."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.find_modules_directly_imported_by(v)):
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
                found.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for m in sorted(graph.modules):
        if m not in index:
            visit(m)
    return found


def test_no_module_imports_itself_through_others():
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("replay", exclude_type_checking_imports=True)
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    class Graph:  # a -> b -> c -> a, and d alone
        modules = {"a", "b", "c", "d"}
        edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}

        def find_modules_directly_imported_by(self, m: str) -> set[str]:
            return self.edges[m]

    assert _cycles(Graph()) == [["a", "b", "c"]]


def test_the_import_linter_contracts_hold():
    lint = Path(sys.executable).with_name("lint-imports")
    if not lint.is_file():
        pytest.skip("import-linter is not installed (the dev extra installs it)")
    res = subprocess.run([str(lint)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:]
    assert res.stdout.count("KEPT") >= 6


def test_the_package_root_holds_the_core_and_the_folders():
    pkg = ROOT / "replay"
    files = {p.name for p in pkg.iterdir() if p.is_file() and p.suffix == ".py"}
    folders = {p.name for p in pkg.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert files == CORE
    assert folders == FOLDERS
