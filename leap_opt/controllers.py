"""Controllers that decide the coil voltage.

A controller is used by the hybrid simulator (:mod:`leap_opt.simulate`) through four members:

* ``parameters_size`` -- how many values it adds to the integrator's parameter vector;
* ``guards(x, p)`` -- its zero-crossing functions (CasADi SX, >= 0 while its branch holds);
* ``initial_branch(model, x)`` and ``after_event(index, x, branch)`` -- its discrete state;
* ``voltage(model, branch)`` and ``parameters(model, branch)`` -- what the current branch means.

The voltage is held constant between events, so a continuous law with piecewise-constant output
(the paper's bang-bang law) is exact. A sampled controller (a 1 kHz loop with zero-order hold)
fits the same interface with time events at the sample instants instead of state guards.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .model import Model

OFF, COMPRESS, EXTEND = 0, -1, 1


@dataclass(frozen=True)
class BangBang:
    """The paper's bang-bang voltage law, eq (6).

    ``V = 0`` if ``q2 > q2_thresh`` (flight); else ``-Vmax`` while ``q2' < 0`` (compression);
    else ``+Vmax`` (extension). Its branch is -1, 0 or +1 and the voltage is ``branch * Vmax``.
    Both switches are located events: the threshold crossing and the sign change of ``q2'``.
    """

    name: str = "bang-bang"
    parameters_size: int = 2
    guard_names: tuple[str, ...] = ("flight_threshold", "stroke_reversal")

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
