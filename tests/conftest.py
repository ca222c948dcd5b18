"""Shared fixtures: paths of the shipped files, a helper to write small YAML files, the
engines to test, and the comparison's height-optimal profile.

The CasADi engine runs everywhere. The compiled engine runs where SUNDIALS and a C compiler are
found; elsewhere its tests are skipped, except under ``CI=true`` on Python >= 3.12, where pip
installs SUNDIALS with leap-opt (``sundials4py``), or with ``$SUNDIALS_DIR`` set (CI's run on a
system SUNDIALS 6): there a missing compiled engine is a failure.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest
import yaml

from leap_opt.engines.integration import compiled_engine_problem

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "models"
PROBLEMS = ROOT / "problems"
#: The compiled engine must be there (see the module docstring).
COMPILED_REQUIRED = os.environ.get("CI") == "true" and (sys.version_info >= (3, 12)
                                                      or bool(os.environ.get("SUNDIALS_DIR")))

# Ctrl-C as a terminal delivers it, whatever the caller left: a shell without job control
# starts its background jobs with SIGINT ignored, and the commands these tests interrupt would
# inherit that.
signal.signal(signal.SIGINT, signal.default_int_handler)



#: How the line begins that the automatic engine prints once per process where it falls back to
#: the CasADi engine.
ENGINE_NOTICE = "leap-opt: using the CasADi engine"


def error_lines(stderr: str) -> list[str]:
    """The lines a command printed on stderr, less the automatic engine's notice (printed
    before any work, so before any error)."""
    return [line for line in stderr.strip().splitlines() if not line.startswith(ENGINE_NOTICE)]


def require_compiled_engine() -> None:
    """Skip the calling test where the compiled engine cannot run (fail where it must)."""
    problem = compiled_engine_problem()
    if problem is None:
        return
    if COMPILED_REQUIRED:
        pytest.fail(f"the compiled engine must run here (CI on Python >= 3.12, or with "
                    f"$SUNDIALS_DIR): {problem}")
    pytest.skip(f"the compiled engine is not available: {problem}")


@pytest.fixture(params=["compiled", "casadi"])
def engine(request) -> str:
    """Each engine by name (the compiled one only where it runs)."""
    if request.param == "compiled":
        require_compiled_engine()
    return request.param


@pytest.fixture(scope="module")
def comparison_hop():
    """The height-optimal hop the shipped comparison designs its optimal controllers from, on
    the default model: an :class:`~leap_opt.optimal.OptimalHop`."""
    from leap_opt import load_model
    from leap_opt.control.registry import DesignContext
    from leap_opt.studies.comparison import load_comparison_problem
    problem, path = load_comparison_problem()
    return DesignContext(problem, path, load_model()).optimal_hop()


@pytest.fixture(scope="module")
def optimal_replay(comparison_hop):
    """The comparison's ``optimal-replay``: the profile of :func:`comparison_hop`, a
    :class:`~leap_opt.control.controllers.VoltageProfile`."""
    return comparison_hop.controller()


@pytest.fixture
def write_yaml(tmp_path: Path):
    """Write a mapping (or raw text) to a YAML file in tmp_path and return its path."""

    def write(data, name: str = "input.yaml") -> Path:
        path = tmp_path / name
        path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
        return path

    return write


@pytest.fixture
def table1() -> dict:
    """The default model file as a dictionary."""
    return yaml.safe_load((MODELS / "leap_table1.yaml").read_text())
