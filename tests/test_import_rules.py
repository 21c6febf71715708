"""The import rules of docs/architecture.md: every package's allowed imports, the daemon
standing alone without the simulator, and no import cycles among the project's modules."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("vision", "guidance", "wireformat", "sitl", "gcs", "flighttest")
# bench/ scripts may import every package; no package imports them (the sweeps' one Dask
# mapper is flighttest.task_map, which bench uses).
FORBIDDEN = {
    "vision": {"guidance", "wireformat", "sitl", "gcs", "flighttest", "bench"},
    "guidance": {"wireformat", "sitl", "gcs", "flighttest", "bench"},
    "wireformat": {"guidance", "sitl", "gcs", "flighttest", "bench"},
    "sitl": {"guidance", "gcs", "flighttest", "bench"},
    "gcs": {"sitl", "flighttest", "bench"},
    "flighttest": {"bench"},
}
# The command-line face may start a flight test, lazily, inside the subcommands that fly one.
LAZY_EXCEPTIONS = {("gcs/cli.py", "_fly"), ("gcs/cli.py", "_sweep")}


def _imports(tree: ast.AST) -> Iterator[tuple[ast.AST, str]]:
    """(node, full module name) of every import in `tree`, at any depth."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node, alias.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for alias in node.names:
                yield node, f"{node.module}.{alias.name}"


def _enclosing_functions(tree: ast.AST) -> dict[ast.AST, str]:
    """Each node inside a top-level function -> that function's name."""
    owner: dict[ast.AST, str] = {}
    for top in ast.iter_child_nodes(tree):
        if isinstance(top, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(top):
                owner[node] = top.name
    return owner


def offending_imports(package: str) -> dict[str, list[str]]:
    """File -> the forbidden packages it imports (allowed lazy exceptions left out)."""
    out: dict[str, list[str]] = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        owner = _enclosing_functions(tree)
        bad = sorted({name.split(".")[0] for node, name in _imports(tree)
                      if name.split(".")[0] in FORBIDDEN[package]
                      and (rel, owner.get(node, "")) not in LAZY_EXCEPTIONS})
        if bad:
            out[rel] = bad
    return out


@pytest.mark.parametrize("package", PACKAGES)
def test_package_imports_only_what_the_architecture_allows(package: str) -> None:
    assert offending_imports(package) == {}


def test_the_command_line_face_imports_the_flight_test_only_inside_fly_and_sweep() -> None:
    path = ROOT / "gcs/cli.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    owner = _enclosing_functions(tree)
    where = {owner.get(node, "<module>") for node, name in _imports(tree)
             if name.split(".")[0] in {"sitl", "flighttest"}}
    assert where == {"_fly", "_sweep"}


def test_a_forbidden_import_is_caught(tmp_path: Path) -> None:
    tree = ast.parse("def f():\n    import sitl.world\nfrom flighttest import fly\n")
    names = {name for _, name in _imports(tree)}
    assert names == {"sitl.world", "flighttest.fly"}


BLOCKED_RUN = textwrap.dedent("""
    import importlib, pkgutil, sys

    class Refuse:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("sitl", "flighttest"):
                raise ImportError(f"{name} is not installed in a daemon-only image")
            return None

    sys.meta_path.insert(0, Refuse())
    try:
        import sitl  # noqa: F401
    except ImportError:
        pass
    else:
        raise SystemExit("the blocker let sitl through")
    import gcs
    for module in pkgutil.walk_packages(gcs.__path__, "gcs."):
        if module.name != "gcs.__main__":
            importlib.import_module(module.name)
    from gcs.cli import main
    sys.exit(main(["run", "--help"]))
""")


def test_the_daemon_imports_and_runs_without_the_simulator() -> None:
    proc = subprocess.run([sys.executable, "-c", BLOCKED_RUN], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "usage: gcs run" in proc.stdout


# -- import cycles ---------------------------------------------------------------------------


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    """Project module -> the project modules it imports, at any depth (a function-level or
    TYPE_CHECKING import is still a dependency)."""
    paths = {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        targets: set[str] = set()
        for _, full in _imports(tree):
            if full in paths:
                targets.add(full)
            elif full.rsplit(".", 1)[0] in paths:
                targets.add(full.rsplit(".", 1)[0])
        targets.discard(name)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycle_finder_finds_a_cycle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles_among_the_projects_modules() -> None:
    assert cycles(import_graph()) == []
