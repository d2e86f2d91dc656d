"""The package layout's rules, checked from the source (ast; nothing is imported):

* no import cycle between modules (lazy imports inside functions count: they are cycles all the same);
* data flows one way: the trainer never imports the readers or front ends, explain never imports viz;
* no private name (`_x`) is imported from another module;
* every package's `__init__.py` says what lives there;
* comments and docstrings speak of the code, not of issue numbers or paths outside the repository.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]

# (importer prefix, imported prefix) pairs that go against the data flow.
FORBIDDEN = [("jetx.trainer", p) for p in ("jetx.label", "jetx.viz", "jetx.explain", "jetx.sweep", "jetx.cli")]
FORBIDDEN += [("jetx.explain", p) for p in ("jetx.viz", "jetx.label", "jetx.sweep", "jetx.cli")]
FORBIDDEN += [("jetx.viz", "jetx.cli"), ("jetx.web", "jetx.cli")]


def module_files(root: Path = ROOT) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the jetx package under `root`."""
    out = {}
    for path in sorted((root / "jetx").rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _owner(name: str, modules: dict[str, Path]) -> str | None:
    """The longest module name that `name` (a module or a module's attribute) lies in."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def imports(modules: dict[str, Path]) -> tuple[nx.DiGraph, list[str]]:
    """The module import graph and the private names imported across modules."""
    graph = nx.DiGraph()
    graph.add_nodes_from(modules)
    private = []
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            wanted: list[tuple[str, str | None]] = []
            if isinstance(node, ast.Import):
                wanted = [(alias.name, None) for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    wanted.append((full, None) if full in modules else (base, alias.name))
            for target, attr in wanted:
                owner = _owner(target, modules)
                if owner is None or owner == name:
                    continue
                graph.add_edge(name, owner)
                if attr and attr.startswith("_") and not attr.startswith("__"):
                    private.append(f"{name} imports {owner}.{attr}")
    return graph, private


@pytest.fixture(scope="module")
def layout():
    modules = module_files()
    graph, private = imports(modules)
    return modules, graph, private


def test_module_files_are_found(layout):
    modules, graph, _ = layout
    assert {"jetx.cli", "jetx.trainer.loop.online", "jetx.trainer.reward.tree", "jetx.viz.scene.viewer"} <= set(modules)
    assert graph.has_edge("jetx.trainer.loop.online", "jetx.trainer.loop.config")  # the graph sees real imports


def test_no_import_cycles(layout):
    _, graph, _ = layout
    cycles = [sorted(c) for c in nx.strongly_connected_components(graph) if len(c) > 1]
    assert cycles == []


def test_imports_follow_the_data_flow(layout):
    _, graph, _ = layout
    against = [f"{a} -> {b}" for a, b in graph.edges
               for src, dst in FORBIDDEN if (a == src or a.startswith(src + ".")) and (b == dst or b.startswith(dst + "."))]
    assert against == []


def test_no_private_names_across_modules(layout):
    _, _, private = layout
    assert private == []


def test_every_package_says_what_lives_there(layout):
    modules, _, _ = layout
    silent = [name for name, path in modules.items()
              if path.name == "__init__.py" and len((ast.get_docstring(ast.parse(path.read_text())) or "").split()) < 8]
    assert silent == []


def test_comments_speak_of_the_code(layout):
    modules, _, _ = layout
    pattern = re.compile(r"\.\./shared|\(issue \d+\)|\bissue #?\d+\b", re.IGNORECASE)
    hits = [f"{path.relative_to(ROOT)}:{i}" for path in modules.values()
            for i, line in enumerate(path.read_text().splitlines(), 1) if pattern.search(line)]
    assert hits == []


def test_the_checker_finds_a_cycle_and_a_private_import(tmp_path):
    """The rules above can fail: a two-module cycle with a private import is reported."""
    pkg = tmp_path / "jetx"
    pkg.mkdir()
    (pkg / "__init__.py").write_text('"""x"""\n')
    (pkg / "a.py").write_text("from jetx.b import _hidden\n")
    (pkg / "b.py").write_text("import jetx.a\n_hidden = 1\n")
    graph, private = imports(module_files(tmp_path))
    assert [sorted(c) for c in nx.strongly_connected_components(graph) if len(c) > 1] == [["jetx.a", "jetx.b"]]
    assert private == ["jetx.a imports jetx.b._hidden"]
