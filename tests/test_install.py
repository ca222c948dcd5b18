"""A regular install (``pip install .``, not ``-e``): the wheel holds every file a shipped
problem names, and each shipped problem runs from it in a folder that is not the repository.

One wheel is built from a copy of the sources and installed without its dependencies into a
new virtual environment, which borrows them from this one (a ``.pth`` line): a real
non-editable install, without downloading anything.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from conftest import ROOT

#: What the build needs of the source tree.
SOURCES = ("pyproject.toml", "README.md", "leap_opt", "models", "problems")

#: Every shipped problem and the command that reads it (a new one must be added here).
SHIPPED_PROBLEMS = {
    "calibrate_hardware.yaml": "calibrate", "codesign.yaml": "codesign",
    "compare_controllers.yaml": "compare-controllers", "fig4_sweep.yaml": "sweep",
    "monte_carlo.yaml": "sweep", "optimal_hop.yaml": "optimize",
    "stiffness_voltage.yaml": "sweep",
}

#: Run in the installed environment: every shipped problem read as its command reads it
#: before any integration (its model, its datasets, the problem files it names), from
#: ``<prefix>/share/leap-opt/``. Prints one line per problem: name, command, the model file.
READ_EVERY_PROBLEM = """
import json, sys
from leap_opt import load_problem_model
from leap_opt.studies.calibration import load_calibration_problem, read_measurements
from leap_opt.studies.codesign import check_design, load_codesign_problem
from leap_opt.studies.comparison import load_comparison_problem
from leap_opt.io import shipped_file
from leap_opt.optimal import load_optimal_hop_problem
from leap_opt.control.registry import DesignContext
from leap_opt.studies.sweep import check_fields, load_sweep_problem

def calibrate(problem, model):
    for i, dataset in enumerate(problem.data):
        assert read_measurements(dataset, problem, f"data[{i}]").rows > 0

def codesign(problem, model):
    check_design(problem, model, problem.source)

def compare(problem, model):
    DesignContext(problem, None, model)  # reads the optimal-hop problem it names

def sweep(problem, model):
    check_fields(problem, problem.source)
    assert len(problem.points(model)) > 0

COMMANDS = {"calibrate": (load_calibration_problem, calibrate),
            "codesign": (load_codesign_problem, codesign),
            "compare-controllers": (load_comparison_problem, compare),
            "optimize": (load_optimal_hop_problem, lambda problem, model: None),
            "sweep": (load_sweep_problem, sweep)}
for name, command in json.loads(sys.argv[1]).items():
    load, check = COMMANDS[command]
    problem, path = load(shipped_file("problems", name))
    model = load_problem_model(problem)
    check(problem, model)
    print(name, command, model.source)
"""


def _run(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The prefix of a virtual environment with leap-opt installed from a wheel."""
    root = tmp_path_factory.mktemp("install")
    tree = root / "source"
    for name in SOURCES:
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, tree / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.so", "_build"))
        else:
            tree.mkdir(exist_ok=True)
            shutil.copy(source, tree / name)
    built = _run(sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", root / "wheel",
                 tree, cwd=root)
    assert built.returncode == 0, built.stderr
    (wheel,) = (root / "wheel").glob("leap_opt-*.whl")
    prefix = root / "venv"
    made = _run(sys.executable, "-m", "venv", "--without-pip", prefix, cwd=root)
    assert made.returncode == 0, made.stderr
    python = prefix / "bin" / "python"
    purelib = _run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])",
                   cwd=root).stdout.strip()
    Path(purelib, "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    done = _run(sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps",
                "--no-index", wheel, cwd=root)
    assert done.returncode == 0, done.stderr
    return prefix


@pytest.mark.slow
def test_every_shipped_problem_reads_its_files_from_a_regular_install(installed, tmp_path):
    """Every file a shipped problem names (its model, the calibration's measurements, the
    comparison's optimal-hop problem) is installed where the problem looks for it (without
    ``problems/data/``, ``leap-opt calibrate`` exits 2)."""
    assert sorted(SHIPPED_PROBLEMS) == sorted(p.name for p in (ROOT / "problems").glob("*.yaml"))
    share = installed / "share" / "leap-opt"
    python = installed / "bin" / "python"
    where = _run(python, "-c", "import leap_opt; print(leap_opt.__file__)", cwd=tmp_path)
    assert Path(where.stdout.strip()).is_relative_to(installed)  # not the source tree
    proc = _run(python, "-c", READ_EVERY_PROBLEM, json.dumps(SHIPPED_PROBLEMS), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = [line.split(" ") for line in proc.stdout.splitlines()]
    assert [(name, command) for name, command, _ in lines] == list(SHIPPED_PROBLEMS.items())
    assert all(Path(model).is_relative_to(share / "models") for _, _, model in lines)


@pytest.mark.slow
def test_a_command_runs_on_the_installed_files_from_another_folder(installed, tmp_path):
    """``leap-opt`` as installed, on the shipped model, from a folder that is not the
    repository: its manifest names the installed model file."""
    proc = _run(installed / "bin" / "leap-opt", "simulate", "--duration", "0.2", "--no-plot",
                "--out", "run", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert record["inputs"]["model_file"] == str(installed / "share" / "leap-opt" / "models" /
                                                 "leap_table1.yaml")
