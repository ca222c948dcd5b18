"""No import loop among leap_opt's modules at run time, and dependencies that run one way
(issue 21, item 5): from the command line down to the description (:data:`LAYERS`); the
description (``core``) imports nothing above it, the figures (``viz``) no algorithm.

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
    assert "leap_opt.viz.plots" in graph["leap_opt.studies.sweep.run"]
    # annotations only
    assert "leap_opt.analysis.simulation" not in graph["leap_opt.viz.plots.simulation"]
    assert {"leap_opt.studies", "leap_opt.studies.sweep"} <= graph["leap_opt.cli.commands"]
    assert "leap_opt.engines.build" in graph["leap_opt.engines.integration"]
    assert "leap_opt" not in graph["leap_opt.studies.pool"]  # its own package ran before it
    loop = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert cycles(loop) == [["a", "b", "c"]] and shortest_loop(loop, ["a", "b", "c"]) == [
        "a", "b", "c", "a"]
    assert cycles({"a": {"b"}, "b": set()}) == []


def subpackage(graph: dict[str, set[str]], name: str) -> set[str]:
    """The modules of ``leap_opt.<name>`` (it and everything under it)."""
    return {module for module in graph if f"{module}.".startswith(f"leap_opt.{name}.")}


def test_the_description_imports_nothing_above_it_at_run_time():
    """``core`` (the hybrid system, its rules, kinds of hopper, the engines' interface) imports
    no engine, analysis, controller, optimal control, study, figure or the command line: only
    itself and the shared infrastructure (``errors`` and the like)."""
    graph = import_graph()
    above = set().union(*(subpackage(graph, name) for name in (
        "engines", "analysis", "control", "optimal", "studies", "viz", "cli")))
    assert above and subpackage(graph, "core")
    assert {name: graph[name] & above for name in subpackage(graph, "core")
            if graph[name] & above} == {}


def test_the_figures_import_no_algorithm_at_run_time():
    """The figures draw the results they are given: at run time ``viz``'s modules import each
    other and the names of the model, its kind (``core.hopper``: its declaration and plan, by
    which a figure reads states by name), its equations and the statuses alone (the results'
    modules only for annotations; a frame's phase is the result's own
    :meth:`~leap_opt.analysis.simulation.SimulationResult.phase_at`)."""
    graph = import_graph()
    viz = subpackage(graph, "viz")
    assert {"leap_opt.viz.plots", "leap_opt.viz.plots.simulation", "leap_opt.viz.animation"} <= viz
    allowed = viz | {"leap_opt.core", "leap_opt.core.hopper", "leap_opt.hoppers",
                     "leap_opt.hoppers.leap", "leap_opt.hoppers.leap.model",
                     "leap_opt.hoppers.leap.dynamics", "leap_opt.status"}
    assert {name: graph[name] - allowed for name in viz if graph[name] - allowed} == {}


#: leap_opt's layers, from the bottom: a module imports at run time from its own layer and
#: those below it only. A module is in the layer of the longest name here that it is or is
#: under. ``control`` spans three: the laws the engines run (``controllers``, and the package,
#: whose ``__init__`` imports nothing) lie below the engines; the servo and the apex regulator
#: are designed on simulations and orbits, and the board's forms of the laws sit with them; the
#: tracker, its board form and the registry on the optimal hop.
LAYERS = (
    ("leap_opt.errors", "leap_opt.io", "leap_opt.schema", "leap_opt.status"),
    ("leap_opt.core",),
    ("leap_opt.hoppers",),
    ("leap_opt.viz",),
    ("leap_opt.control", "leap_opt.control.controllers", "leap_opt.control.sensors"),
    ("leap_opt.engines",),
    ("leap_opt.analysis",),
    ("leap_opt.control.servo", "leap_opt.control.regulator",
     "leap_opt.control.sampled_profile"),
    ("leap_opt.optimal",),
    ("leap_opt.control.tracking", "leap_opt.control.sampled_tracking",
     "leap_opt.control.registry"),
    ("leap_opt.embedded",),
    ("leap_opt.studies",),
    ("leap_opt.cli",),
)


def layer(module: str) -> int | None:
    """The index in :data:`LAYERS` of ``module``'s layer (None for the package's
    ``__init__``, which gathers the public names, and ``__main__``)."""
    found = [(len(name), i) for i, names in enumerate(LAYERS) for name in names
             if module == name or module.startswith(name + ".")]
    return max(found)[1] if found else None


def test_dependencies_run_one_way_from_the_command_line_down_to_the_description():
    graph = import_graph()
    assert {name for name in graph if layer(name) is None} == {"leap_opt", "leap_opt.__main__"}
    upward = {f"{name} -> {target}" for name, targets in graph.items() for target in targets
              if layer(name) is not None and layer(target) is not None
              and layer(target) > layer(name)}
    assert not upward, sorted(upward)
    assert layer("leap_opt.control.controllers") < layer("leap_opt.engines.compiled") < layer(
        "leap_opt.control.regulator") < layer("leap_opt.control.registry")


def test_every_module_imports_in_a_fresh_interpreter():
    """All of them, one after the other (``__main__`` aside: importing it runs the command
    line)."""
    names = sorted(set(module_names()) - {"leap_opt.__main__"})
    code = "import importlib\nfor name in %r:\n    importlib.import_module(name)\n" % names
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_the_optimal_hop_and_its_tracker_name_no_hopper():
    """``optimal`` shoots the phases of a kind's plan (:mod:`leap_opt.core.hop_plan`), and the
    tracker linearises them and closes the hop as the plan does: at run time neither imports a
    hopper's equations or plan, only the model files' generic helpers (``field_value``,
    ``with_fields``). (Their package's ``__init__``, which registers the LEAP kind with its
    plan, runs along: every LEAP model is of a registered kind.)"""
    graph = import_graph()
    optimal = subpackage(graph, "optimal") | {"leap_opt.control.tracking"}
    assert {"leap_opt.optimal.transcription", "leap_opt.optimal.intervals"} <= optimal
    hoppers = subpackage(graph, "hoppers") - {"leap_opt.hoppers", "leap_opt.hoppers.leap",
                                              "leap_opt.hoppers.leap.model"}
    assert {"leap_opt.hoppers.leap.dynamics", "leap_opt.hoppers.leap.hop_plan"} <= hoppers
    assert {name: graph[name] & hoppers for name in optimal if graph[name] & hoppers} == {}
