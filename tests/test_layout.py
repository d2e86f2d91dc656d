"""The package layout's rules, checked from the source (ast; nothing is imported):

* no import cycle between modules (lazy imports inside functions count: they are cycles all the same);
* data flows one way: the trainer never imports the readers or front ends, explain never imports viz;
* no private name (`_x`) is imported from another module;
* every package's `__init__.py` says what lives there;
* comments and docstrings speak of the code, not of issue numbers or paths outside the repository;
* the library packages (`jetx.trainer`, `jetx.explain`) never print nor import rich, typer or click: they
  return data and report progress through callbacks, and the commands do the output;
* every `*_command` function lives in `jetx.commands`, and only `jetx.cli` imports that package;
* no function outside the numba-compiled kernels is over 80 lines, and no module over 700 lines.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]

# (importer prefix, imported prefix) pairs that go against the data flow.
FORBIDDEN = [("jetx.trainer", p) for p in ("jetx.label", "jetx.viz", "jetx.explain", "jetx.sweep", "jetx.sorties",
                                               "jetx.cli")]
FORBIDDEN += [("jetx.explain", p) for p in ("jetx.viz", "jetx.label", "jetx.sweep", "jetx.cli")]
FORBIDDEN += [("jetx.viz", "jetx.cli"), ("jetx.viz", "jetx.label"), ("jetx.web", "jetx.cli")]

LIBRARY_PACKAGES = ("jetx.trainer", "jetx.explain")  # no output: no print, no rich / typer / click
UI_LIBRARIES = ("rich", "typer", "click")
COMMANDS = "jetx.commands"  # the one home of `*_command` functions, imported by jetx.cli alone
MAX_FUNCTION_LINES = 80  # numba-compiled kernels excepted
MAX_MODULE_LINES = 700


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


def _in(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def _functions(tree: ast.AST) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def _numba_compiled(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """Decorated with numba's ``njit`` / ``jit`` or jetx's ``cached_njit`` (bare, called, or as ``numba.njit``)."""
    for dec in fn.decorator_list:
        target = dec.func if isinstance(dec, ast.Call) else dec
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name in ("njit", "jit", "cached_njit"):
            return True
    return False


def output_in_library(modules: dict[str, Path], root: Path = ROOT) -> list[str]:
    """`print` calls and rich / typer / click imports in the library packages, as ``path:line what``."""
    hits = []
    for name, path in modules.items():
        if not any(_in(name, p) for p in LIBRARY_PACKAGES):
            continue
        rel = path.relative_to(root)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                hits.append(f"{rel}:{node.lineno} print")
            elif isinstance(node, ast.Import):
                hits += [f"{rel}:{node.lineno} import {a.name}" for a in node.names
                         if a.name.split(".")[0] in UI_LIBRARIES]
            elif isinstance(node, ast.ImportFrom) and not node.level \
                    and (node.module or "").split(".")[0] in UI_LIBRARIES:
                hits.append(f"{rel}:{node.lineno} from {node.module} import")
    return hits


def commands_elsewhere(modules: dict[str, Path], root: Path = ROOT) -> list[str]:
    """Functions named ``*_command`` defined outside `jetx.commands`, as ``path:line name``."""
    return [f"{path.relative_to(root)}:{fn.lineno} {fn.name}" for name, path in modules.items()
            if not _in(name, COMMANDS)
            for fn in _functions(ast.parse(path.read_text(), str(path))) if fn.name.endswith("_command")]


def importers_of_commands(graph: nx.DiGraph) -> list[str]:
    """Modules other than jetx.cli (and the commands themselves) that import `jetx.commands`."""
    return sorted(f"{a} -> {b}" for a, b in graph.edges
                  if _in(b, COMMANDS) and a != "jetx.cli" and not _in(a, COMMANDS))


def long_functions(modules: dict[str, Path], root: Path = ROOT) -> list[str]:
    """Functions (methods and nested ones too) over MAX_FUNCTION_LINES lines, numba kernels excepted."""
    return [f"{path.relative_to(root)}:{fn.lineno} {fn.name} ({fn.end_lineno - fn.lineno + 1} lines)"
            for path in modules.values() for fn in _functions(ast.parse(path.read_text(), str(path)))
            if fn.end_lineno - fn.lineno + 1 > MAX_FUNCTION_LINES and not _numba_compiled(fn)]


def long_modules(modules: dict[str, Path], root: Path = ROOT) -> list[str]:
    """Modules over MAX_MODULE_LINES lines."""
    out = []
    for path in modules.values():
        n = len(path.read_text().splitlines())
        if n > MAX_MODULE_LINES:
            out.append(f"{path.relative_to(root)} ({n} lines)")
    return out


def _listed(what: str, offenders: list[str]) -> str:
    return f"{len(offenders)} {what}:\n  " + "\n  ".join(offenders)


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
    assert not against, _listed("imports against the data flow", against)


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


def test_library_packages_neither_print_nor_import_ui_libraries(layout):
    modules, _, _ = layout
    hits = output_in_library(modules)
    assert not hits, _listed("outputs in jetx.trainer / jetx.explain (return data, report by callback)", hits)


def test_every_command_lives_in_jetx_commands(layout):
    modules, _, _ = layout
    hits = commands_elsewhere(modules)
    assert not hits, _listed("*_command functions outside jetx/commands", hits)


def test_only_the_cli_imports_the_commands(layout):
    _, graph, _ = layout
    hits = importers_of_commands(graph)
    assert not hits, _listed("imports of jetx.commands from outside jetx.cli", hits)


def test_no_function_is_over_80_lines(layout):
    modules, _, _ = layout
    hits = long_functions(modules)
    assert not hits, _listed(f"functions over {MAX_FUNCTION_LINES} lines (numba kernels excepted)", hits)


def test_no_module_is_over_700_lines(layout):
    modules, _, _ = layout
    hits = long_modules(modules)
    assert not hits, _listed(f"modules over {MAX_MODULE_LINES} lines", hits)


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


def test_the_output_command_and_size_checkers_find_their_offenders(tmp_path):
    """Each rule above can fail: a package breaking every one of them is reported line by line."""
    pkg = tmp_path / "jetx"
    for sub in ("trainer", "explain", "commands", "viz", "label"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text('"""x"""\n')
    (pkg / "__init__.py").write_text('"""x"""\n')
    (pkg / "cli.py").write_text("from jetx.commands.run import run_command\n")
    (pkg / "commands" / "run.py").write_text("def run_command():\n    print('ok')\n")
    body = "".join(f"    x{i} = {i}\n" for i in range(80))
    (pkg / "trainer" / "loop.py").write_text(
        "import rich.progress\nfrom typer import echo\n\n\ndef fit_command():\n    print('fitting')\n\n\n"
        f"def long():\n{body}\n\n@njit(cache=True)\ndef kernel():\n{body}")
    (pkg / "explain" / "tell.py").write_text("import click\n" + "\n" * 700)
    (pkg / "viz" / "plot.py").write_text("from jetx.commands import run\nfrom jetx.label import session\n")
    modules = module_files(tmp_path)
    graph, _ = imports(modules)
    assert output_in_library(modules, tmp_path) == [
        "jetx/explain/tell.py:1 import click", "jetx/trainer/loop.py:1 import rich.progress",
        "jetx/trainer/loop.py:2 from typer import", "jetx/trainer/loop.py:6 print"]
    assert commands_elsewhere(modules, tmp_path) == ["jetx/trainer/loop.py:5 fit_command"]
    assert importers_of_commands(graph) == ["jetx.viz.plot -> jetx.commands.run"]
    assert graph.has_edge("jetx.viz.plot", "jetx.label") and ("jetx.viz", "jetx.label") in FORBIDDEN
    assert long_functions(modules, tmp_path) == ["jetx/trainer/loop.py:9 long (81 lines)"]
    assert long_modules(modules, tmp_path) == ["jetx/explain/tell.py (701 lines)"]
