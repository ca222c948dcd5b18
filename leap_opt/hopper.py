"""Kinds of hopper: what turns a model (a model file's values) into its hybrid system and the
values of that system's parameters.

A kind of hopper is a :class:`Hopper`: the class of its models (the schema of its model files)
and two functions of a model, its **shape** and its **start**. The shape is whatever the
equations are built for (one build, and one compiled engine, serves every model of a shape):
a hashable object with

* ``system(n_controller)``: the :class:`~leap_opt.system.HybridSystem` with ``n_controller``
  controller slots (built once per process);
* ``parameters(model)``: the model's entries of the parameter vector (the system's
  ``model_slots``), a NumPy array.

The start is the integrated state (the states, then the integrals at zero) at the model's
initial conditions. The engines need nothing else of a model: the rest of the parameter
vector (the mode's flags, the input, the controller's slots) is the hybrid state's and the
controller's. Every kind is registered (:func:`register`) when its module is imported; the
LEAP vertical hopper is registered by :mod:`leap_opt.dynamics`, which ``import leap_opt``
brings in.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from .system import HybridSystem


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
    """

    name: str
    model_class: type
    shape: Callable[[Any, tuple[str, ...]], Shape]
    start: Callable[[Any], np.ndarray]


_HOPPERS: dict[type, Hopper] = {}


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
                    f"leap_opt.hopper.register")


def shape_of(model: Any, gradient_fields: Sequence[str] = ()) -> Shape:
    """The shape of ``model``'s equations (with the terms derivatives by ``gradient_fields``
    need)."""
    return hopper_of(model).shape(model, tuple(gradient_fields))


def start_state(model: Any) -> np.ndarray:
    """The integrated state at ``model``'s initial conditions."""
    return hopper_of(model).start(model)


__all__ = ["Hopper", "Shape", "hopper_of", "register", "shape_of", "start_state"]
