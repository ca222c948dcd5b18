"""What an engine needs of a controller: the :class:`Controller` protocol, and the defaults of
one that switches on its state guards alone (:class:`StateEventController`).

A controller's discrete state is its *branch* (any hashable value), during which the voltage is
held. The laws themselves, and what they mean, are :mod:`leap_opt.control.controllers`; the
protocol sits here, with the description, because the engines (:mod:`leap_opt.engines`) call it
and import nothing above the description.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

if TYPE_CHECKING:
    import casadi as ca

    from .system import HybridSystem


class Controller(Protocol):
    """What the engines need of a controller (:mod:`leap_opt.control.controllers` says how the
    laws use it)."""

    #: Name in results and manifests.
    name: ClassVar[str]
    #: How many values :meth:`parameters` returns (appended to the integrator's parameters).
    parameters_size: ClassVar[int]
    #: One name per guard returned by :meth:`guards`.
    guard_names: ClassVar[tuple[str, ...]]
    #: The states (names) the callbacks receive as ``x``, in this order; None (or absent):
    #: the whole integrated state.
    reads: ClassVar[tuple[str, ...] | None]

    def guards(self, system: HybridSystem, p: ca.SX) -> ca.SX:
        """Zero-crossing functions of the system's state and the controller parameters
        ``p``."""

    def initial_branch(self, model: Any, x: np.ndarray) -> Hashable:
        """The branch at the initial state (``x``: what it reads of it)."""

    def after_event(self, index: int, x: np.ndarray, branch: Hashable) -> Hashable:
        """The branch after guard ``index`` crossed at state ``x`` (what it reads of it)."""

    def next_time_event(self, branch: Hashable) -> float:
        """Simulation time [s] at which ``branch`` ends by the clock (``math.inf`` if never)."""

    def after_time_event(self, time_s: float, x: np.ndarray, branch: Hashable) -> Hashable:
        """The branch after the time event of ``branch``, at state ``x``."""

    def after_hopper_event(self, kind: str, time_s: float, x: np.ndarray,
                           branch: Hashable) -> Hashable:
        """The branch after a ``touchdown``, ``lift-off`` or ``apex`` at ``time_s``, where the
        state is ``x``."""

    def voltage(self, model: Any, branch: Hashable) -> float:
        """The coil voltage [V] held while ``branch`` holds."""

    def parameters(self, model: Any, branch: Hashable) -> tuple[float, ...]:
        """The values of ``p`` in :meth:`guards` while ``branch`` holds."""


class StateEventController:
    """Defaults for a controller that switches on its state guards only (no clock, and deaf
    to the hopper's events)."""

    def next_time_event(self, branch: Hashable) -> float:
        """Never: the branch ends by a guard crossing."""
        return math.inf

    def after_time_event(self, time_s: float, x: np.ndarray, branch: Hashable) -> Hashable:
        """Unreachable (no time events); the branch is kept."""
        return branch

    def after_hopper_event(self, kind: str, time_s: float, x: np.ndarray,
                           branch: Hashable) -> Hashable:
        """The branch is kept."""
        return branch


__all__ = ["Controller", "StateEventController"]
