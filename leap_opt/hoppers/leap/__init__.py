"""The LEAP vertical hopper: its model files' schema (:mod:`~leap_opt.hoppers.leap.model`), its
equations (:mod:`~leap_opt.hoppers.leap.dynamics`) and its plan of an optimal hop
(:mod:`~leap_opt.hoppers.leap.hop_plan`): together the kind a model file is by default,
:data:`LEAP`."""

from ...core.hopper import Hopper, register
from .dynamics import model_shape, start_state
from .hop_plan import PLAN
from .model import Model, load_model

#: The LEAP vertical hopper as a kind of hopper (:mod:`leap_opt.core.hopper`).
LEAP = register(Hopper("LEAP vertical hopper", Model, model_shape, start_state,
                       optimal_hop=PLAN))

__all__ = ["LEAP", "Model", "load_model"]
