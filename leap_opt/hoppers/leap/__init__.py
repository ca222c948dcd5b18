"""The LEAP vertical hopper: its model files' schema (:mod:`~leap_opt.hoppers.leap.model`) and its
equations, the kind a model file is by default (:mod:`~leap_opt.hoppers.leap.dynamics`)."""

from .dynamics import LEAP
from .model import Model, load_model

__all__ = ["LEAP", "Model", "load_model"]
