"""No import loop among leap_opt's modules at run time (issue 21, item 5).

The graph is read from the sources with :mod:`ast`: every ``import`` and ``from ... import``
of a leap_opt module, at the top of a module or inside a function (which runs when the function
does), but not under ``if TYPE_CHECKING:`` (for annotations alone). Every module (but
``__main__``, the command line) must also import in a fresh interpreter.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import leap_opt

PACKAGE = Path(leap_opt.__file__).resolve().parent


def module_names() -> dict[str, Path]:
    """Every module of the package by its dotted name (packages by their own name)."""
    names = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = ("leap_opt", *path.relative_to(PACKAGE).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """The import statements of a module, less those under ``if TYPE_CHECKING:``."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        for child in ast.iter_child_nodes(node):
            if isinstance(node, ast.If) and _is_type_checking(node) and child in node.body:
                continue
            visit(child)

    visit(tree)
    return found


def import_graph() -> dict[str, set[str]]:
    """leap_opt's modules, each with the leap_opt modules it imports at run time (a submodule
    brings its packages' ``__init__`` along; a module's own packages are left out, their
    ``__init__`` having run before it)."""
    modules = module_names()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in _imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            for target in targets:
                parts = target.split(".")
                graph[name].update(  # the packages on the way, and it
                    ".".join(parts[:end]) for end in range(1, len(parts) + 1)
                    if ".".join(parts[:end]) in modules)
        # its own packages' __init__ ran before it (``from . import __version__``)
        graph[name] = {t for t in graph[name] if not f"{name}.".startswith(f"{t}.")}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import loops of ``graph``: its strongly connected components of more than one
    module (Tarjan), each as its modules' names, sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components: list[list[str]] = []

    def connect(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for target in sorted(graph[node]):
            if target not in index:
                connect(target)
                low[node] = min(low[node], low[target])
            elif target in stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            connect(node)
    return components


def shortest_loop(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """A shortest loop from the component's first module back to it (breadth first)."""
    start, members = component[0], set(component)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for target in sorted(graph[node] & members):
                if target == start:
                    return paths[node] + [start]
                if target not in paths:
                    paths[target] = paths[node] + [target]
                    following.append(target)
        frontier = following
    raise ValueError(f"{start} is in no loop of {component}")


def test_no_module_imports_itself_through_others():
    graph = import_graph()
    found = cycles(graph)
    assert not found, "import loops: " + "; ".join(
        f"{{{', '.join(c)}}}, e.g. {' -> '.join(shortest_loop(graph, c))}" for c in found)


def test_the_graph_sees_imports_in_functions_but_not_for_type_checking():
    """The graph of the package as it is: an import inside a function is an edge (``sweep``'s
    ``run_study`` draws with ``plots``), one for annotations alone is not
    (``simulation`` names ``animation.HopAnimation`` in ``TYPE_CHECKING``, and imports
    ``animate`` in a method), the packages on the way are; and loops are found."""
    graph = import_graph()
    assert "leap_opt.plots" in graph["leap_opt.sweep.run"]
    assert "leap_opt.simulation" not in graph["leap_opt.plots.simulation"]  # annotations only
    assert {"leap_opt.engines", "leap_opt.engines.build"} <= graph["leap_opt.integration"]
    assert "leap_opt" not in graph["leap_opt.pool"]  # its own package ran before it
    loop = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert cycles(loop) == [["a", "b", "c"]] and shortest_loop(loop, ["a", "b", "c"]) == [
        "a", "b", "c", "a"]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_figures_import_no_algorithm_at_run_time():
    """The figures draw the results they are given: at run time ``plots``'s modules import each
    other and the names of the model, its equations and the statuses alone (the results'
    modules only for annotations)."""
    graph = import_graph()
    plots = {name for name in graph if name.split(".")[:2] == ["leap_opt", "plots"]}
    allowed = plots | {"leap_opt.model", "leap_opt.dynamics", "leap_opt.status"}
    assert {name: graph[name] - allowed for name in plots if graph[name] - allowed} == {}


def test_every_module_imports_in_a_fresh_interpreter():
    """All of them, one after the other (``__main__`` aside: importing it runs the command
    line)."""
    names = sorted(set(module_names()) - {"leap_opt.__main__"})
    code = "import importlib\nfor name in %r:\n    importlib.import_module(name)\n" % names
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
