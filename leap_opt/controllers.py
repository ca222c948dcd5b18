"""Controllers that decide the coil voltage.

The hybrid simulator (:mod:`leap_opt.simulation`) uses a controller through the
:class:`Controller` protocol: its state guards (CasADi expressions, >= 0 while its current
*branch* holds), how a crossing changes the branch, and the voltage and guard parameters of a
branch. The voltage is held constant between events, so a continuous law with piecewise-constant
output (the paper's bang-bang law) is exact.

A sampled controller (a 1 kHz loop with zero-order hold) also holds its voltage between events;
what it needs in addition is *time* events at its sample instants, which the simulator's loop
does not have yet (it would end windows at the next sample time). That is the extension point
for discrete-time controllers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import casadi as ca
import numpy as np

from .model import Model

OFF, COMPRESS, EXTEND = 0, -1, 1


class Controller(Protocol):
    """What the simulator needs of a controller (see the module docstring)."""

    #: Name in results and manifests.
    name: ClassVar[str]
    #: How many values :meth:`parameters` returns (appended to the integrator's parameters).
    parameters_size: ClassVar[int]
    #: One name per guard returned by :meth:`guards`.
    guard_names: ClassVar[tuple[str, ...]]

    def guards(self, x: ca.SX, p: ca.SX) -> ca.SX:
        """Zero-crossing functions of the state ``x`` and the controller parameters ``p``."""

    def initial_branch(self, model: Model, x: np.ndarray) -> int:
        """The branch at the initial state."""

    def after_event(self, index: int, x: np.ndarray, branch: int) -> int:
        """The branch after guard ``index`` crossed at state ``x``."""

    def voltage(self, model: Model, branch: int) -> float:
        """The coil voltage [V] held while ``branch`` holds."""

    def parameters(self, model: Model, branch: int) -> tuple[float, ...]:
        """The values of ``p`` in :meth:`guards` while ``branch`` holds."""


@dataclass(frozen=True)
class BangBang:
    """The paper's bang-bang voltage law, eq (6).

    ``V = 0`` if ``q2 > q2_thresh`` (flight); else ``-Vmax`` while ``q2' < 0`` (compression);
    else ``+Vmax`` (extension). Its branch is -1, 0 or +1 and the voltage is ``branch * Vmax``.
    Both switches are located events: the threshold crossing and the sign change of ``q2'``.
    """

    name: ClassVar[str] = "bang-bang"
    parameters_size: ClassVar[int] = 2
    guard_names: ClassVar[tuple[str, ...]] = ("flight_threshold", "stroke_reversal")

    def guards(self, x: ca.SX, p: ca.SX) -> ca.SX:
        """[threshold guard, stroke-rate guard]; ``p = [q2_thresh, branch]``."""
        q2, v2 = x[1], x[3]
        threshold, branch = p[0], p[1]
        off = ca.fabs(branch) < 0.5
        return ca.vertcat(ca.if_else(off, q2 - threshold, threshold - q2),
                          ca.if_else(off, 1.0, branch * v2))

    def initial_branch(self, model: Model, x: np.ndarray) -> int:
        """Eq (6) evaluated at the state ``x``."""
        if x[1] > model.controller.flight_threshold_m:
            return OFF
        return COMPRESS if x[3] < 0 else EXTEND

    def after_event(self, index: int, x: np.ndarray, branch: int) -> int:
        """The branch after guard ``index`` (0 threshold, 1 stroke reversal) crossed at ``x``."""
        if index == 0:
            if branch == OFF:
                return COMPRESS if x[3] < 0 else EXTEND
            return OFF
        return -branch

    def voltage(self, model: Model, branch: int) -> float:
        """Coil voltage [V] of a branch."""
        return branch * model.coil.max_voltage_V

    def parameters(self, model: Model, branch: int) -> tuple[float, ...]:
        """The values of ``p`` in :meth:`guards`."""
        return (model.controller.flight_threshold_m, float(branch))
