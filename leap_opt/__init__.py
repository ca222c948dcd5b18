"""leap-opt: model, simulate and design voice-coil hopping legs (the LEAP hopper).

The public surface::

    from leap_opt import load_model, simulate, run_sweep
    model = load_model()                     # models/leap_table1.yaml
    result = simulate(model, duration=10.0)  # hybrid CVODES simulation, bang-bang law
    simulate(model, integration=Integration(engine="casadi", rtol=1e-6))  # how to integrate
    result.steady_state_height_m, result.energy.residual_J
    result.to_pandas()                       # the trajectory as a DataFrame

The modules live in subpackages by concern (``core``, ``hoppers``, ``engines``, ``analysis``,
``control``, ``optimal``, ``studies``, ``viz``, ``cli``); the old paths (``leap_opt.simulation``,
``leap_opt.sweep``, ...) still import, as the same modules (transitional: :data:`_MOVED`).
"""

import importlib
import importlib.abc
import importlib.machinery
import sys
from importlib import metadata as _metadata

#: Transitional: modules moved in the redesign of issue 21; old paths resolve to the new modules.
_MOVED = {
    "system": "core.system", "transitions": "core.transitions", "hopper": "core.hopper",
    "hybrid": "core.hybrid", "model": "hoppers.leap.model", "dynamics": "hoppers.leap.dynamics",
    "integration": "engines.integration", "simulation": "analysis.simulation",
    "steady": "analysis.steady", "orbit": "analysis.orbit", "controllers": "control.controllers",
    "servo": "control.servo", "regulator": "control.regulator", "tracking": "control.tracking",
    "registry": "control.registry", "ocp": "optimal", "sweep": "studies.sweep",
    "codesign": "studies.codesign", "calibration": "studies.calibration",
    "comparison": "studies.comparison", "pool": "studies.pool", "plots": "viz.plots",
    "animation": "viz.animation"}


class _MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old path (``leap_opt.simulation``, ``leap_opt.sweep.run``) as the module it
    moved to (:data:`_MOVED`): one module object under both names, its own spec kept."""

    def find_spec(self, name, path=None, target=None):
        head, dot, rest = name.removeprefix(f"{__name__}.").partition(".")
        if not name.startswith(f"{__name__}.") or head not in _MOVED:
            return None
        new = f"{__name__}.{_MOVED[head]}{dot}{rest}"
        return importlib.machinery.ModuleSpec(name, self, loader_state=new)

    def create_module(self, spec):
        module = importlib.import_module(spec.loader_state)
        spec.loader_state = module.__spec__  # the import system sets __spec__ to the old path's
        return module

    def exec_module(self, module):
        module.__spec__ = module.__spec__.loader_state  # the new module's own spec, again


sys.meta_path.insert(0, _MovedFinder())

from .analysis.simulation import EnergyAudit, Event, Lift, SimulationResult, simulate
from .control.controllers import BangBang
from .engines.integration import Integration
from .errors import InfeasibleError, InputError, LeapOptError, SolverError
# the LEAP vertical hopper: the kind a model file is by default
from .hoppers.leap import LEAP
from .hoppers.leap.model import Model, load_model, load_problem_model, model_from_dict
from .status import Status

#: The studies' names, imported at first use (``leap_opt.run_sweep``, ``from leap_opt import
#: calibrate``), so that ``import leap_opt`` loads only the simulator: by their modules.
_STUDIES = {
    **dict.fromkeys(("Calibration", "calibrate", "load_calibration_problem"),
                    "studies.calibration"),
    **dict.fromkeys(("StiffnessGrid", "SweepProblem", "SweepResult", "load_sweep_problem",
                     "run_sweep"), "studies.sweep")}


def __getattr__(name: str):
    if name in _STUDIES:
        value = getattr(importlib.import_module(f"{__name__}.{_STUDIES[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_STUDIES})


try:
    __version__ = _metadata.version("leap-opt")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = [
    "BangBang", "Calibration", "EnergyAudit", "Event", "InfeasibleError", "InputError",
    "Integration", "LEAP", "LeapOptError", "Lift", "Model", "SimulationResult", "SolverError",
    "Status", "StiffnessGrid", "SweepProblem", "SweepResult", "calibrate",
    "load_calibration_problem", "load_model", "load_problem_model", "load_sweep_problem",
    "model_from_dict", "run_sweep", "simulate", "__version__",
]
