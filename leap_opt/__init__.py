"""leap-opt: model, simulate and design voice-coil hopping legs (the LEAP hopper).

The public surface::

    from leap_opt import load_model, simulate, run_sweep
    model = load_model()                     # models/leap_table1.yaml
    result = simulate(model, duration=10.0)  # hybrid CVODES simulation, bang-bang law
    simulate(model, integration=Integration(engine="casadi", rtol=1e-6))  # how to integrate
    result.steady_state_height_m, result.energy.residual_J
    result.to_pandas()                       # the trajectory as a DataFrame
"""

from importlib import metadata as _metadata

from .calibration import Calibration, calibrate, load_calibration_problem
from .controllers import BangBang
from .dynamics import LEAP  # the LEAP vertical hopper: the kind a model file is by default
from .errors import InfeasibleError, InputError, LeapOptError, SolverError
from .integration import Integration
from .model import Model, load_model, load_problem_model, model_from_dict
from .simulation import EnergyAudit, Event, Lift, SimulationResult, simulate
from .status import Status
from .sweep import StiffnessGrid, SweepProblem, SweepResult, load_sweep_problem, run_sweep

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
