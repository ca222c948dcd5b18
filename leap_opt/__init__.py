"""leap-opt: model, simulate and design voice-coil hopping legs (the LEAP hopper).

The public surface::

    from leap_opt import load_model, simulate, run_sweep
    model = load_model()                     # models/leap_table1.yaml
    result = simulate(model, duration=10.0)  # hybrid CVODES simulation, bang-bang law
    result.steady_state_height_m, result.energy.residual_J
"""

from importlib.metadata import PackageNotFoundError, version

from .controllers import BangBang
from .errors import InputError, LeapOptError, SolverError
from .model import Model, load_model, model_from_dict
from .simulate import EnergyAudit, Event, SimulationResult, simulate

try:
    __version__ = version("leap-opt")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = [
    "BangBang", "EnergyAudit", "Event", "InputError", "LeapOptError", "Model", "SimulationResult",
    "SolverError", "load_model", "model_from_dict", "simulate", "__version__",
]
