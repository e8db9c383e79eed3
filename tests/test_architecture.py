"""The orchestrator's shape: no import circle among the modules of ``lic`` and of the cores,
each layer of ``lic`` imports only the layers below it (docs/architecture.md), every module
says what it holds, and no module of the cores or the orchestrator grows past 700 lines."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"lic": ROOT / "orchestrator" / "lic",
            "lic_controller": ROOT / "fmu_src" / "lic_controller",
            "scara_plant": ROOT / "plant" / "scara_plant",
            "robot_plant": ROOT / "plant" / "robot_plant"}
MAX_LINES = 700

LAYERS = {
    # the layers of docs/architecture.md, lowest first; a module may import its own package
    # and the layers below its own, never one beside or above
    "lic.sensors": -1,   # the [sensors] section read into the sensor models (lic.scenario uses it)
    "lic.lazy": 0, "lic.host_path": 0, "lic.scenario": 0, "lic.trial": 0,
    "lic.metrics": 1, "lic.build": 1, "lic.robots": 1, "lic.fmi3": 1,
    "lic.master": 2, "lic.reference_run": 2, "lic.analysis": 2,
    "lic.engines": 3, "lic.results": 3,
    "lic.plots": 4, "lic.ssp": 4,  # files for other tools, written whole by lic.results.atomic
    "lic.experiment": 5,
    "lic.sweep": 6,
    "lic.cli": 7, "lic.commands": 7,
}


def _modules(package: str) -> dict[str, Path]:
    """``{dotted name: file}`` of a package's modules (``__init__`` as the package)."""
    root = PACKAGES[package]
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = (package,) + path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imported(name: str, path: Path, known: set) -> set:
    """The ``lic`` modules that module ``name`` imports anywhere in its code (in functions
    too; not under ``if TYPE_CHECKING``), with the packages whose ``__init__`` that runs."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets = set()

    def visit(node):
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            targets.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            for alias in node.names:
                full = f"{base}.{alias.name}"
                targets.add(full if full in known else base)
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant)):
            targets.add(node.args[0].value)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    edges = set()
    for target in targets:
        if target not in known:
            continue
        parts = target.split(".")
        for i in range(1, len(parts) + 1):   # the target and its packages' __init__
            ancestor = ".".join(parts[:i])
            if ancestor in known and ancestor != name and not name.startswith(ancestor + "."):
                edges.add(ancestor)
    return edges


def _graph(package: str = "lic") -> dict[str, set]:
    modules = _modules(package)
    known = set(modules)
    return {name: _imported(name, path, known) for name, path in modules.items()}


def _cycle(graph: dict) -> list | None:
    """One import circle of ``graph`` as a path ``[a, b, ..., a]``, or None."""
    state, stack = {}, []

    def dfs(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = dfs(nxt)
                if found:
                    return found
        state[node] = "done"
        stack.pop()
        return None

    for node in sorted(graph):
        if node not in state:
            found = dfs(node)
            if found:
                return found
    return None


def test_the_cycle_finder_finds_a_circle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_import_walk_sees_relative_function_level_and_package_imports(tmp_path):
    path = tmp_path / "mod.py"
    path.write_text("from ..results import ResultsWriter\nfrom . import plan\n"
                    "def f():\n    from ..plots import plot_results\n"
                    "    import importlib; importlib.import_module('lic.analysis')\n"
                    "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import lic.master\n")
    known = {"lic", "lic.results", "lic.results.writer", "lic.plots", "lic.analysis",
             "lic.master", "lic.sweep", "lic.sweep.mod", "lic.sweep.plan"}
    assert _imported("lic.sweep.mod", path, known) == {"lic.results", "lic.plots",
                                                        "lic.analysis", "lic.sweep.plan"}


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_no_import_circle(package):
    graph = _graph(package)
    assert len(graph) > 3
    cycle = _cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def _layer(name: str) -> tuple[str, int]:
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        key = ".".join(parts[:i])
        if key in LAYERS:
            return key, LAYERS[key]
    raise KeyError(f"{name} is in no layer of LAYERS (add it, and to docs/architecture.md)")


def test_each_layer_imports_only_the_layers_below():
    wrong = []
    for name, targets in _graph().items():
        if name == "lic":
            continue
        own, rank = _layer(name)
        for target in targets:
            if target == "lic":
                continue
            other, other_rank = _layer(target)
            if other != own and other_rank >= rank:
                wrong.append(f"{name} (layer {rank}) imports {target} (layer {other_rank})")
    assert not wrong, "\n".join(wrong)


def test_the_results_writer_does_not_draw_and_the_plots_only_read():
    graph = _graph()
    assert "lic.plots" not in graph["lic.results.writer"]
    assert {t for t in graph["lic.plots"] if t.startswith("lic.results")} <= \
        {"lic.results", "lic.results.reader"}


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_every_module_opens_with_a_docstring(package):
    missing = [name for name, path in _modules(package).items()
               if not ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))]
    assert not missing, f"modules without a docstring: {missing}"


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_no_module_over_700_lines(package):
    sizes = {name: len(path.read_text(encoding="utf-8").splitlines())
             for name, path in _modules(package).items()}
    assert not {n: s for n, s in sizes.items() if s > MAX_LINES}
