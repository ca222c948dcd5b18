"""Controllers that decide the coil voltage.

The hybrid simulator (:mod:`leap_opt.analysis.simulation`) uses a controller through the
:class:`~leap_opt.core.controller.Controller` protocol (kept with the description: the engines
call it). A controller's discrete state is its *branch* (any hashable value); the voltage is
held constant while a branch holds, so a law with piecewise-constant output is integrated
exactly. A branch changes

* at a crossing of one of the controller's state guards (CasADi expressions, >= 0 while the
  branch holds): the paper's bang-bang law switches on the stroke and its rate;
* at a time the branch names (:meth:`~leap_opt.core.controller.Controller.next_time_event`):
  a voltage profile played against the clock, or a sampled loop with zero-order hold at its
  sample instants;
* at the hopper's own events (touchdown, lift-off, foot apex), which the simulator reports to
  :meth:`~leap_opt.core.controller.Controller.after_hopper_event`.

The guards may depend on the branch only through
:meth:`~leap_opt.core.controller.Controller.parameters`, never on the controller instance, so
one built integrator serves every instance of a controller class.

A controller reads the hopper's states by name: its guards take the hybrid system's
declaration (:class:`~leap_opt.core.system.HybridSystem`), and its callbacks receive the states it
names in ``reads``, in that order (the whole integrated state if it names none). The paper's
law reads the stroke ``q2_m`` and its rate ``q2_dot_m_s``: any hopper whose system names its
coil's stroke so can hop with it.

Two optional class attributes let the compiled engine (:mod:`leap_opt.engines.compiled`) stay
in C: ``hopper_events``, the hopper events a controller hears (a ``frozenset`` of
``touchdown``, ``lift-off`` and ``apex``; all of them when it does not say), and ``law``, a
:class:`~leap_opt.core.transitions.SwitchingLaw` that says that the controller *is* a law written as
data (eq (6): its guards, its branch switches and ``voltage = branch * Vmax``), so the driver
applies it itself.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import casadi as ca
import numpy as np

from ..hoppers.leap.model import Model
from ..core.controller import Controller, StateEventController
from ..core.transitions import BranchSwitch, SwitchingLaw

if TYPE_CHECKING:
    from ..core.system import HybridSystem

OFF, COMPRESS, EXTEND = 0, -1, 1
#: What the paper's law reads: the coil's stroke [m] and its rate [m/s], by their names.
STROKE = ("q2_m", "q2_dot_m_s")


@dataclass(frozen=True)
class Passive(StateEventController):
    """No control: the input held at zero (a passive hopper, or a system without an input)."""

    name: ClassVar[str] = "passive"
    parameters_size: ClassVar[int] = 0
    guard_names: ClassVar[tuple[str, ...]] = ()
    reads: ClassVar[tuple[str, ...]] = ()

    def guards(self, system: HybridSystem, p: ca.SX) -> ca.SX:
        """None."""
        return ca.SX(0, 1)

    def initial_branch(self, model: Model, x: np.ndarray) -> int:
        """The one branch."""
        return 0

    def after_event(self, index: int, x: np.ndarray, branch: int) -> int:
        """Unreachable (no guards)."""
        return branch

    def voltage(self, model: Model, branch: int) -> float:
        """Zero [V]."""
        return 0.0

    def parameters(self, model: Model, branch: int) -> tuple[float, ...]:
        """None."""
        return ()


def bang_bang_branch(model: Model, q2_m: float, rate_m_s: float) -> int:
    """Eq (6): the paper's law at a stroke ``q2_m`` [m] moving at ``rate_m_s`` [m/s]: off
    (``OFF``) above the flight threshold, else ``COMPRESS`` while the stroke shortens, else
    ``EXTEND``. The voltage is the branch times ``Vmax``."""
    if q2_m > model.controller.flight_threshold_m:
        return OFF
    return COMPRESS if rate_m_s < 0 else EXTEND


#: Eq (6) as data: above the flight threshold (branch OFF) the threshold guard switches to
#: COMPRESS while the stroke shortens, else to EXTEND; in COMPRESS or EXTEND it switches OFF,
#: and the stroke's reversal swaps the two. The voltage is the branch times Vmax.
BANG_BANG_LAW = SwitchingLaw(
    guards=("flight_threshold", "stroke_reversal"), branch_parameter=1, switches=(
        BranchSwitch("flight_threshold", OFF, EXTEND, row="q2_dot_m_s",
                     to_if_negative=COMPRESS),
        BranchSwitch("flight_threshold", COMPRESS, OFF),
        BranchSwitch("flight_threshold", EXTEND, OFF),
        BranchSwitch("stroke_reversal", COMPRESS, EXTEND),
        BranchSwitch("stroke_reversal", EXTEND, COMPRESS)))


@dataclass(frozen=True)
class BangBang(StateEventController):
    """The paper's bang-bang voltage law, eq (6).

    ``V = 0`` if ``q2 > q2_thresh`` (flight); else ``-Vmax`` while ``q2' < 0`` (compression);
    else ``+Vmax`` (extension). Its branch is -1, 0 or +1 and the voltage is ``branch * Vmax``.
    Both switches are located events: the threshold crossing and the sign change of ``q2'``.
    """

    name: ClassVar[str] = "bang-bang"
    parameters_size: ClassVar[int] = 2
    guard_names: ClassVar[tuple[str, ...]] = ("flight_threshold", "stroke_reversal")
    #: the law as data: the compiled engine applies it in C (see the module docstring)
    law: ClassVar[SwitchingLaw] = BANG_BANG_LAW
    #: deaf to the hopper's events (:class:`StateEventController`)
    hopper_events: ClassVar[frozenset[str]] = frozenset()
    #: the stroke [m] and its rate [m/s]
    reads: ClassVar[tuple[str, ...]] = STROKE

    def guards(self, system: HybridSystem, p: ca.SX) -> ca.SX:
        """[threshold guard, stroke-rate guard]; ``p = [q2_thresh, branch]``."""
        q2, v2 = (system.x[system.state_index(name)] for name in self.reads)
        threshold, branch = p[0], p[1]
        off = ca.fabs(branch) < 0.5
        return ca.vertcat(ca.if_else(off, q2 - threshold, threshold - q2),
                          ca.if_else(off, 1.0, branch * v2))

    def initial_branch(self, model: Model, x: np.ndarray) -> int:
        """Eq (6) evaluated at the stroke and its rate ``x``."""
        return bang_bang_branch(model, float(x[0]), float(x[1]))

    def after_event(self, index: int, x: np.ndarray, branch: int) -> int:
        """The branch after guard ``index`` (0 threshold, 1 stroke reversal) crossed at ``x``,
        by :data:`BANG_BANG_LAW`."""
        return self.law.next_branch(self.guard_names[index], x, branch, self.reads)

    def voltage(self, model: Model, branch: int) -> float:
        """Coil voltage [V] of a branch."""
        return branch * model.coil.max_voltage_V

    def parameters(self, model: Model, branch: int) -> tuple[float, ...]:
        """The values of ``p`` in :meth:`guards`."""
        return (model.controller.flight_threshold_m, float(branch))


#: Phases of a hop, in order, and the hopper event that starts each.
HOP_PHASES = ("flight_down", "stance", "flight_up")
_PHASE_STARTS = {"apex": 0, "touchdown": 1, "lift-off": 2}


@dataclass(frozen=True)
class VoltageProfile:
    """Open-loop, piecewise-constant voltage per hop phase, played against the phase's clock.

    Each phase of :data:`HOP_PHASES` starts at a hopper event (``apex``, ``touchdown``,
    ``lift-off``) and plays its voltages for the given durations, holding the last one until
    the phase ends. The branch is ``(phase, interval, phase start time [s])``.

    Parameters
    ----------
    durations_s : tuple of tuple of float
        Per phase, the length of each interval [s].
    voltages_V : tuple of tuple of float
        Per phase, the voltage of each interval [V], as many as its durations.
    """

    name: ClassVar[str] = "profile"
    parameters_size: ClassVar[int] = 0
    guard_names: ClassVar[tuple[str, ...]] = ()
    reads: ClassVar[tuple[str, ...]] = ()
    durations_s: tuple[tuple[float, ...], ...]
    voltages_V: tuple[tuple[float, ...], ...]

    def __repr__(self) -> str:
        intervals = [len(d) for d in self.durations_s]
        volts = [v for phase in self.voltages_V for v in phase]
        return (f"VoltageProfile({' + '.join(map(str, intervals))} intervals over "
                f"{', '.join(HOP_PHASES)}; {min(volts):.3g} .. {max(volts):.3g} V)")

    @classmethod
    def from_arrays(cls, durations_s: Sequence[Sequence[float]],

                    voltages_V: Sequence[Sequence[float]]) -> VoltageProfile:
        """A profile from per-phase arrays (any sequences of numbers; negative durations, the
        round-off of an optimiser's empty phase, count as zero)."""
        return cls(tuple(tuple(max(0.0, float(x)) for x in d) for d in durations_s),
                   tuple(tuple(map(float, v)) for v in voltages_V))

    def guards(self, system: HybridSystem, p: ca.SX) -> ca.SX:
        """None: the profile switches by the clock and on the hopper's events."""
        return ca.SX(0, 1)

    def initial_branch(self, model: Model, x: np.ndarray) -> Hashable:
        """Flight-down from time 0 (a run of a profile starts at an apex)."""
        return (0, 0, 0.0)

    def after_event(self, index: int, x: np.ndarray, branch: Hashable) -> Hashable:
        """Unreachable (no guards)."""
        return branch

    def next_time_event(self, branch: Hashable) -> float:
        """The end of the current interval; never during a phase's last interval."""
        phase, interval, start = branch
        durations = self.durations_s[phase]
        if interval >= len(durations) - 1:
            return math.inf
        return start + sum(durations[:interval + 1])

    def after_time_event(self, time_s: float, x: np.ndarray, branch: Hashable) -> Hashable:
        """The next interval of the same phase."""
        phase, interval, start = branch
        return (phase, interval + 1, start)

    def after_hopper_event(self, kind: str, time_s: float, x: np.ndarray,
                           branch: Hashable) -> Hashable:
        """A new phase at ``apex``, ``touchdown`` and ``lift-off`` (if not already in it)."""
        phase = _PHASE_STARTS.get(kind)
        if phase is None or phase == branch[0]:
            return branch
        return (phase, 0, time_s)

    def voltage(self, model: Model, branch: Hashable) -> float:
        """The voltage [V] of the current interval (:meth:`interval_voltage`)."""
        return self.interval_voltage(branch)

    def interval_voltage(self, branch: Hashable) -> float:
        """The voltage [V] of the interval ``branch`` is in."""
        phase, interval, _ = branch
        voltages = self.voltages_V[phase]
        return voltages[min(interval, len(voltages) - 1)]

    def parameters(self, model: Model, branch: Hashable) -> tuple[float, ...]:
        """None."""
        return ()


__all__ = ["OFF", "COMPRESS", "EXTEND", "STROKE", "BANG_BANG_LAW", "HOP_PHASES", "Controller",
           "StateEventController", "Passive", "BangBang", "VoltageProfile", "bang_bang_branch"]
