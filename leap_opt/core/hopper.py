"""Kinds of hopper: what turns a model (a model file's values) into its hybrid system and the
values of that system's parameters.

A kind of hopper is a :class:`Hopper`: the class of its models (the schema of its model files)
and two functions of a model, its **shape** and its **start**. The shape is whatever the
equations are built for (one build, and one compiled engine, serves every model of a shape):
a hashable object with

* ``system(n_controller)``: the :class:`~leap_opt.core.system.HybridSystem` with ``n_controller``
  controller slots (built once per process);
* ``parameters(model)``: the model's entries of the parameter vector (the system's
  ``model_slots``), a NumPy array.

The start is the integrated state (the states, then the integrals at zero) at the model's
initial conditions. The engines need nothing else of a model: the rest of the parameter
vector (the mode's flags, the input, the controller's slots) is the hybrid state's and the
controller's. Every kind is registered (:func:`register`) when its module is imported; the
LEAP vertical hopper is registered by :mod:`leap_opt.hoppers.leap`, which ``import
leap_opt`` brings in.

A model file of another kind names it by a top-level key ``hopper: module:NAME``: the kind
``NAME`` of the Python module ``module``, found beside the model file or on the path
(:func:`kind_from_file`); a file without the key is the LEAP hopper's. A model of such a kind
writes the key back (:func:`file_key`), so its manifests and copies load as it.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from .hop_plan import HopPlan
    from .system import HybridSystem

#: Default of a model's ``min_hop_clearance_m`` [m], whatever its kind: a lift-off whose apex
#: clears the ground by less is a ground bounce, not a hop (why 0.25 mm:
#: :mod:`leap_opt.analysis.steady`, which counts hops by it).
MIN_HOP_CLEARANCE_M = 2.5e-4


class Shape(Hashable, Protocol):
    """What a kind of hopper's equations are built for (see the module docstring)."""

    def system(self, n_controller: int) -> HybridSystem:
        """The hybrid system with ``n_controller`` controller slots."""

    def parameters(self, model: Any) -> np.ndarray:
        """``model``'s entries of the parameter vector (the system's ``model_slots``)."""


@dataclass(frozen=True)
class Hopper:
    """A kind of hopper.

    Attributes
    ----------
    name : str
        What people call it.
    model_class : type
        The class of its models (its subclasses' models are its too, unless registered
        themselves).
    shape : callable
        ``shape(model, gradient_fields)``: the :class:`Shape` of a model; ``gradient_fields``
        are the model fields that derivatives will be taken by (a shape may need terms that
        vanish at the model's values but not their derivatives).
    start : callable
        ``start(model)``: the integrated state at the model's initial conditions.
    optimal_hop : HopPlan, optional
        Its plan of an optimal hop (:class:`~leap_opt.core.hop_plan.HopPlan`: the phases shot
        and the closed-form pieces); None: the kind has no optimal hop.
    """

    name: str
    model_class: type
    shape: Callable[[Any, tuple[str, ...]], Shape]
    start: Callable[[Any], np.ndarray]
    optimal_hop: HopPlan | None = None


_HOPPERS: dict[type, Hopper] = {}
#: The ``hopper:`` key of each kind loaded from a model file, by its model class.
_FILE_KEYS: dict[type, str] = {}


def register(hopper: Hopper) -> Hopper:
    """Make ``hopper`` the kind of its model class's models (and return it)."""
    _HOPPERS[hopper.model_class] = hopper
    return hopper


def hopper_of(model: Any) -> Hopper:
    """The kind of hopper ``model`` is (of its class, or else of the nearest base class).

    Raises
    ------
    TypeError
        If no kind is registered for its class.
    """
    for cls in type(model).__mro__:
        if cls in _HOPPERS:
            return _HOPPERS[cls]
    raise TypeError(f"{type(model).__name__} is no kind of hopper: register one with "
                    f"leap_opt.core.hopper.register")


def kind_from_file(key: str, folder: Path) -> Hopper:
    """The kind a model file's ``hopper: module:NAME`` names: ``NAME`` in ``module``,
    imported from the file's ``folder`` (put on the path, for the worker processes too) or
    from the path.

    Raises
    ------
    ValueError
        If the key is not ``module:NAME``, the module cannot be imported, or ``NAME`` is no
        :class:`Hopper` (the message says which).
    """
    module_name, _, name = key.partition(":")
    if not module_name or not name:
        raise ValueError(f"{key!r} must be module:NAME (a kind of hopper NAME defined in the "
                         f"Python module beside the model file, or on the path)")
    if str(folder) not in sys.path:
        sys.path.append(str(folder))
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"cannot import {module_name!r} (from {folder} or the path): "
                         f"{exc}") from None
    if not hasattr(module, name):
        raise ValueError(f"the module {module_name!r} ({module.__file__}) has no {name!r}")
    kind = getattr(module, name)
    if not isinstance(kind, Hopper):
        raise ValueError(f"{key} is not a kind of hopper (a leap_opt.core.hopper.Hopper)")
    _FILE_KEYS[kind.model_class] = key
    return kind


def file_key(model: Any) -> str | None:
    """The ``hopper:`` key ``model``'s file gives its kind (None for the LEAP hopper's, and
    for a kind never read from a file)."""
    return _FILE_KEYS.get(type(model))


def shape_of(model: Any, gradient_fields: Sequence[str] = ()) -> Shape:
    """The shape of ``model``'s equations (with the terms derivatives by ``gradient_fields``
    need)."""
    return hopper_of(model).shape(model, tuple(gradient_fields))


def start_state(model: Any) -> np.ndarray:
    """The integrated state at ``model``'s initial conditions."""
    return hopper_of(model).start(model)


__all__ = ["MIN_HOP_CLEARANCE_M", "Hopper", "Shape", "file_key", "hopper_of", "kind_from_file",
           "register", "shape_of", "start_state"]
