"""The layout by concern (issue 21, item 5): every module path from before it still imports, as
the very module it moved to (one object under both names, so patching either patches both),
and the README's imports of the old paths work."""

from __future__ import annotations

import ast
import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

#: Every public module path before the move -> where it lives now (written out, not read from
#: leap_opt's own table, so that a module left out of the table fails here).
OLD_TO_NEW = {
    "system": "core.system", "transitions": "core.transitions", "hopper": "core.hopper",
    "hybrid": "core.hybrid", "model": "hoppers.leap.model", "dynamics": "hoppers.leap.dynamics",
    "integration": "engines.integration", "simulation": "analysis.simulation",
    "steady": "analysis.steady", "orbit": "analysis.orbit", "orbit.hops": "analysis.orbit.hops",
    "orbit.result": "analysis.orbit.result", "orbit.search": "analysis.orbit.search",
    "orbit.section": "analysis.orbit.section", "controllers": "control.controllers",
    "servo": "control.servo", "regulator": "control.regulator", "tracking": "control.tracking",
    "registry": "control.registry", "ocp": "optimal", "ocp.intervals": "optimal.intervals",
    "ocp.problem": "optimal.problem", "ocp.result": "optimal.result", "ocp.solve": "optimal.solve",
    "ocp.transcription": "optimal.transcription", "sweep": "studies.sweep",
    "sweep.problem": "studies.sweep.problem", "sweep.result": "studies.sweep.result",
    "sweep.run": "studies.sweep.run", "codesign": "studies.codesign",
    "codesign.problem": "studies.codesign.problem", "codesign.result": "studies.codesign.result",
    "codesign.run": "studies.codesign.run", "codesign.search": "studies.codesign.search",
    "calibration": "studies.calibration", "calibration.fit": "studies.calibration.fit",
    "calibration.measurements": "studies.calibration.measurements",
    "calibration.prediction": "studies.calibration.prediction",
    "calibration.problem": "studies.calibration.problem",
    "calibration.result": "studies.calibration.result", "comparison": "studies.comparison",
    "comparison.metrics": "studies.comparison.metrics",
    "comparison.problem": "studies.comparison.problem",
    "comparison.result": "studies.comparison.result", "comparison.runs": "studies.comparison.runs",
    "pool": "studies.pool", "plots": "viz.plots", "plots.calibration": "viz.plots.calibration",
    "plots.codesign": "viz.plots.codesign", "plots.common": "viz.plots.common",
    "plots.comparison": "viz.plots.comparison", "plots.optimal_hop": "viz.plots.optimal_hop",
    "plots.simulation": "viz.plots.simulation", "plots.sweep": "viz.plots.sweep",
    "animation": "viz.animation",
}


@pytest.mark.parametrize("old", sorted(OLD_TO_NEW))
def test_an_old_module_path_is_the_new_module(old):
    module = importlib.import_module(f"leap_opt.{old}")
    new = f"leap_opt.{OLD_TO_NEW[old]}"
    assert module is importlib.import_module(new) is sys.modules[f"leap_opt.{old}"]
    assert module.__name__ == module.__spec__.name == new  # its own name and spec, not the alias


def test_patching_an_old_path_patches_the_new_module(monkeypatch):
    import leap_opt.studies.sweep.run as run
    import leap_opt.sweep.run as old_run

    monkeypatch.setattr("leap_opt.sweep.run.simulate", "patched")
    assert run.simulate == "patched" and old_run is run


def test_the_readmes_imports_of_old_paths_work():
    from leap_opt.analysis.orbit import periodic_orbit as new_orbit
    from leap_opt.codesign import load_codesign_problem, run_codesign
    from leap_opt.comparison import compare_controllers, load_comparison_problem
    from leap_opt.ocp import load_optimal_hop_problem, optimal_hop
    from leap_opt.orbit import periodic_orbit
    from leap_opt.regulator import design_apex_regulator
    from leap_opt.servo import SampledLoop, Sensors, design_current_servo
    from leap_opt.studies.sweep import run_sweep as new_run_sweep
    from leap_opt.sweep import Axis, SweepProblem, run_sweep
    from leap_opt.tracking import design_profile_tracker

    assert periodic_orbit is new_orbit and run_sweep is new_run_sweep
    assert all(callable(f) for f in (load_codesign_problem, run_codesign, compare_controllers,
                                     load_comparison_problem, load_optimal_hop_problem,
                                     optimal_hop, design_apex_regulator, SampledLoop, Sensors,
                                     design_current_servo, design_profile_tracker, Axis,
                                     SweepProblem))


def test_old_paths_first_load_no_module_twice():
    """In a fresh interpreter, importing every old path before any new one loads each file
    once: every ``leap_opt`` name in ``sys.modules`` of one file is one module object."""
    names = [f"leap_opt.{old}" for old in sorted(OLD_TO_NEW)]
    code = ("import importlib, sys\n"
            f"for name in {names!r}:\n    importlib.import_module(name)\n"
            "files = {}\n"
            "for name, module in list(sys.modules.items()):\n"
            "    if name.startswith('leap_opt') and getattr(module, '__file__', None):\n"
            "        files.setdefault(module.__file__, set()).add(id(module))\n"
            "print(max(len(ids) for ids in files.values()), len(files))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    most, count = map(int, done.stdout.split())
    assert most == 1 and count > len(OLD_TO_NEW)


ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "leap_opt"
OLD_PATH = re.compile(r"leap_opt[./](%s)\b" % "|".join(
    sorted({old.partition(".")[0] for old in OLD_TO_NEW}, key=len, reverse=True)))


def test_the_package_imports_itself_by_its_new_paths():
    """A relative import inside ``leap_opt`` names a module or package that exists as a file
    (an old path would still import, through the table, and hide the stale name)."""
    stale = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        package = parts[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = [*package[:len(package) - node.level + 1], *(node.module or "").split(".")]
                target = ROOT.joinpath(*[part for part in base if part])
                if not (target.with_suffix(".py").is_file() or (target / "__init__.py").is_file()):
                    stale.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert stale == []


def test_the_repositorys_code_and_docs_use_the_new_paths():
    """No ``leap_opt.<old>`` or ``leap_opt/<old>`` in the package (its C driver too), tests,
    benchmarks, notebooks, models or docs (this file and the table aside: the old paths are for
    users' code only)."""
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "tests").rglob("*.py"),
             *(ROOT / "benchmarks").rglob("*.py"), *(ROOT / "notebooks").rglob("*.py"),
             *(ROOT / "models").rglob("*.py"), *(ROOT / "docs").rglob("*.md"),
             *(ROOT / "docs").rglob("*.rst"), *(ROOT / "docs").rglob("*.py"),
             *PACKAGE.rglob("*.[ch]")]
    found = [f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
             for path in files if path not in (Path(__file__).resolve(), PACKAGE / "__init__.py")
             for n, line in enumerate(path.read_text().splitlines(), 1) if OLD_PATH.search(line)]
    assert found == []


def test_the_leap_hopper_package_exports_its_kind_model_and_loader():
    import leap_opt
    from leap_opt.hoppers.leap import LEAP, Model, load_model

    assert (LEAP, Model, load_model) == (leap_opt.LEAP, leap_opt.Model, leap_opt.load_model)
    assert isinstance(load_model(), Model)


def test_every_module_has_its_page_in_the_api_reference():
    """Each public module of the package has a page in ``docs/api`` that renders it, listed in
    the reference's index; no page names a module that is gone."""
    root = Path(__file__).resolve().parent.parent
    package = root / "leap_opt"
    modules = set()
    for path in package.rglob("*.py"):
        parts = path.relative_to(root).with_suffix("").parts
        parts = parts[:-1] if parts[-1] == "__init__" else parts
        if not parts[-1].startswith("_"):
            modules.add(".".join(parts))
    api = root / "docs" / "api"
    pages = {page.stem: page.read_text() for page in api.glob("leap_opt*.rst")}
    assert sorted(modules - set(pages)) == [] and sorted(set(pages) - modules) == []
    assert all(f".. automodule:: {name}\n" in text for name, text in pages.items())
    listed = set(re.findall(r"^   (leap_opt[\w.]*)$", (api / "index.rst").read_text(), re.M))
    assert listed == modules
