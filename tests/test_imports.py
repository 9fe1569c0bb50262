"""The import structure of sim/, blocks/ and reports/: no import circle at module level, every module importable,
and ``graspsim``'s start-up (``import sim.cli`` + ``build_parser()``: what ``graspsim --help`` and every command pay
before any work) importing none of the heavy libraries.

The circle check reads the sources (ast): an edge A -> B for every ``import``/``from ... import`` that runs when A is
imported (its body, inside ``if``/``try``/``with``/class bodies too; not inside functions, not under
``if TYPE_CHECKING``). ``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "blocks", "reports")
#: what no ``graspsim`` call may import before its handler runs
HEAVY = ("control", "scipy.signal", "matplotlib", "numba")


def project_modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = project_modules()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imported(name: str, path: Path, node: ast.Import | ast.ImportFrom) -> set[str]:
    """What one import statement of module ``name`` (file ``path``) imports: ``from pkg import x`` is ``pkg.x``
    when that is a module, else ``pkg``; relative imports resolved."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names}
    prefix = node.module or ""
    if node.level:
        base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        base = base[:len(base) - (node.level - 1)]
        prefix = ".".join(base + ([node.module] if node.module else []))
    return {f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in MODULES else prefix for a in node.names}


def module_level_imports(name: str, path: Path) -> set[str]:
    """The project modules ``name`` imports while it is being imported."""
    found: set[str] = set()

    def visit(body) -> None:
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue                           # runs when called, not when imported
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                found.update(imported(name, path, node))
            elif isinstance(node, ast.If):
                if not _is_type_checking(node.test):
                    visit(node.body)
                visit(node.orelse)
            elif isinstance(node, ast.ClassDef):
                visit(node.body)
            elif isinstance(node, (ast.Try, ast.With, ast.For, ast.While)):
                visit(node.body)
                visit(getattr(node, "orelse", []))
                visit(getattr(node, "finalbody", []))
                for handler in getattr(node, "handlers", []):
                    visit(handler.body)

    visit(ast.parse(path.read_text(encoding="utf-8"), str(path)).body)
    return {m for m in found if m in MODULES and m != name}


def import_graph() -> dict[str, set[str]]:
    return {name: module_level_imports(name, path) for name, path in MODULES.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each as one circle's path."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def connect(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(_path(graph, set(comp)))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def _path(graph, comp: set[str]) -> list[str]:
    """One circle through the component, as a -> b -> ... -> a."""
    start = min(comp)
    prev = {start: None}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph[v] & comp):
            if w == start:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return list(reversed(path)) + [start]
            if w not in prev:
                prev[w] = v
                queue.append(w)
    return sorted(comp)


def test_the_graph_check_finds_a_circle():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_the_graph_check_reads_module_level_imports_only(tmp_path):
    src = tmp_path / "x.py"
    src.write_text("from typing import TYPE_CHECKING\nimport sim.errors\nif TYPE_CHECKING:\n    import sim.engine\n"
                   "try:\n    from sim import results\nexcept ImportError:\n    pass\n"
                   "def f():\n    import sim.loader\nclass C:\n    from .block import Block\n")
    assert module_level_imports("sim.x", src) == {"sim.errors", "sim.results", "sim.block"}


def test_no_import_circle_at_module_level():
    found = circles(import_graph())
    assert not found, "import circles at module level: " + "; ".join(" -> ".join(c) for c in found)


def test_every_module_imports_in_a_fresh_interpreter():
    """Every module, in one fresh interpreter, leaves first (each module after the project modules it imports at
    module level): a module that only imports because another one happened to be imported first fails here."""
    graph = import_graph()
    order, seen = [], set()

    def visit(v):
        if v in seen:
            return
        seen.add(v)
        for w in sorted(graph[v]):
            visit(w)
        order.append(v)

    for v in sorted(graph):
        visit(v)
    code = ("import importlib, json, sys\nbad = []\nfor m in json.loads(sys.argv[1]):\n    try:\n"
            "        importlib.import_module(m)\n    except Exception as e:\n"
            "        bad.append(f'{m}: {type(e).__name__}: {e}')\nprint(json.dumps(bad))\n")
    out = _python(code, json.dumps(order))
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def _python(code: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    return out


@pytest.mark.parametrize("argv", [[], ["--help"]])
def test_cli_start_up_imports_no_heavy_library(argv):
    """``import sim.cli`` + ``build_parser()`` (every command's parser) imports none of python-control,
    scipy.signal, matplotlib, numba (nor numpy: the parsers are plain argparse)."""
    code = ("import sys\nimport sim.cli\nparser = sim.cli.build_parser()\n"
            f"if {argv!r}:\n    try:\n        parser.parse_args({argv!r})\n    except SystemExit:\n        pass\n"
            "print('LOADED', *sorted(m for m in sys.modules if m.split('.')[0] in "
            f"('control', 'scipy', 'matplotlib', 'numba', 'numpy') and m in {HEAVY + ('numpy',)!r}))\n")
    out = _python(code)
    loaded = next(line for line in out.stdout.splitlines() if line.startswith("LOADED")).split()[1:]
    assert loaded == []


def test_every_command_in_the_table():
    """The table is the CLI: every command and report kind graspsim had when it was introduced is a row of it."""
    from sim import cli
    names = [row[0] for row in cli.COMMANDS]
    assert names == ["run", "cache", "validate", "blocks", "schema", "report", "learn-contact", "detect",
                     "report contact", "export", "report bends", "check", "sweep", "tune", "report force",
                     "models", "report grasp", "graph"]
    parser = cli.build_parser()
    commands = parser._subparsers._group_actions[0].choices
    assert list(commands) == [n for n in names if " " not in n]
    kinds = commands["report"]._subparsers._group_actions[0].choices
    assert list(kinds) == [n.split()[1] for n in names if n.startswith("report ")]
    for name, module, add, handler in cli.COMMANDS:
        group, _, command = name.rpartition(" ")
        sub = (kinds if group else commands)[command]
        if handler is not None:
            assert sub.get_default("func").__name__ == handler and sub.get_default("func").__module__ == module


@pytest.mark.parametrize("row, says", [
    (("ghost", "reports.ghost_cli", "add_ghost", "cmd_ghost"), "command 'ghost': no module reports.ghost_cli"),
    (("ghost", "sim.commands", "add_ghost", "cmd_ghost"), "command 'ghost': module sim.commands has no add_ghost"),
    (("ghost", "fake_cli", "add_other", "cmd"), "fake_cli.add_other did not add the parser of 'ghost'"),
    (("report ghost", "fake_cli", "add_other", "cmd"), "did not add the parser of 'ghost'"),
    (("ghost run", "sim.commands", "add_run", "cmd_run"), "no command group 'ghost' before it"),
])
def test_a_broken_table_row_is_an_error_at_start_up(monkeypatch, row, says):
    import types
    from sim import cli
    fake = types.ModuleType("fake_cli")
    fake.add_other = lambda commands: commands.add_parser("other")
    fake.cmd = lambda args: 0
    monkeypatch.setitem(sys.modules, "fake_cli", fake)
    monkeypatch.setattr(cli, "COMMANDS", cli.COMMANDS + (row,))
    with pytest.raises(cli.CommandTableError, match=says.replace(".", r"\.").replace("(", r"\(")):
        cli.build_parser()
    with pytest.raises(cli.CommandTableError):
        cli.main(["--help"])


def test_a_missing_handler_is_an_error_at_start_up(monkeypatch):
    from sim import cli
    rows = tuple(r if r[0] != "tune" else (r[0], r[1], r[2], "cmd_tuen") for r in cli.COMMANDS)
    monkeypatch.setattr(cli, "COMMANDS", rows)
    with pytest.raises(cli.CommandTableError, match="command 'tune': module reports.tune_cli has no cmd_tuen"):
        cli.build_parser()


#: the CLI layer: the command table and the modules of its rows (argparse parsers and thin handlers)
CLI_MODULES = {"sim.cli", "sim.commands", "sim.check_cli", "sim.graph_cli"} | {
    m for m in MODULES if m.startswith("reports.") and m.endswith("_cli")}
#: library modules that still import a CLI module inside a function (a circle hidden by a function-local import:
#: the CLI module imports them back in its handlers); the list only shrinks
KNOWN_LIBRARY_TO_CLI = {
    ("sim.montecarlo", "sim.commands"),     # _domain() reads sim.commands.RUN_SUMMARIES
    ("sim.docgen", "sim.commands"),         # the block pages use sim.commands.describe_block
}


def all_imports(name: str, path: Path) -> set[str]:
    """The project modules ``name`` imports anywhere, inside functions too."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.update(imported(name, path, node))
    return {m for m in found if m in MODULES and m != name}


def test_library_modules_do_not_import_the_cli_layer():
    """Handlers import the libraries they drive; a library importing a CLI module (even inside a function, where
    no import-time check sees it) closes a circle. reports/bends.py -> reports/hand_cli.py was one."""
    edges = {(m, d) for m, path in MODULES.items() if m not in CLI_MODULES
             for d in all_imports(m, path) if d in CLI_MODULES}
    assert edges - KNOWN_LIBRARY_TO_CLI == set()
    assert KNOWN_LIBRARY_TO_CLI - edges == set(), "fixed: drop it from KNOWN_LIBRARY_TO_CLI"
