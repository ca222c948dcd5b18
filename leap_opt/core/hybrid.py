"""The hopper as a hybrid system, apart from any engine that integrates it.

The discrete state (:class:`HybridState`) is which contacts push, whether a foot apex is
awaited, and the controller's branch; with the model it gives the parameter vector of the
mode (:func:`mode_parameters`), in which the right-hand side is smooth. A mode ends where one of
its guards (:attr:`HybridSolver.guard_names`: the three contacts, the controller's guards, the
apex) crosses from >= 0 to < 0, or where the controller's clock says
(:meth:`~leap_opt.core.controller.Controller.next_time_event`). What happens there is data
(:mod:`leap_opt.core.transitions`: the guards' rules, a controller's declared law), which
:meth:`HybridSolver.apply_crossings` interprets in Python and the compiled engine in C (it
calls back here for everything else).

:class:`HybridSolver` is the interface of an engine (:mod:`leap_opt.engines`): ``run``
integrates from a hybrid state, ``propagate`` integrates one mode with the sensitivities the
periodic-orbit solver needs. The CasADi functions every engine shares (signals, stored
energies, the guards and their derivatives) are built here.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

import casadi as ca
import numpy as np

from .hopper import Shape
from .transitions import HOPPER_EVENTS, Transitions

if TYPE_CHECKING:
    from .controller import Controller
#: A guard fires below ``-FIRE_TOL``: round-off on an idle guard is not a crossing.
FIRE_TOL = 1e-12
_CHUNK = 512  # columns per call when evaluating signals along a trajectory


class Event(NamedTuple):
    """One located event (a named tuple: a 10-s trial makes hundreds, and building frozen
    dataclasses cost 0.4 ms of a 12-ms trial).

    Attributes
    ----------
    time_s : float
        When it happened [s].
    kind : str
        ``touchdown``, ``lift-off``, ``max_stop_contact``/``_release``, ``min_stop_contact``/
        ``_release``, ``voltage_switch``, ``apex`` or ``lift`` (a :class:`Lift`, at the time
        of the apex it follows). Contact events follow the contact law of
        eq (5): it stops pushing when the penetration ends *or* when the surface would have to
        relax faster than ``vmax``, so a ``lift-off`` can happen with the foot still slightly
        below the ground (it rises faster than ``vmax``), and may be followed by a touchdown
        without an apex in between.
    value : float
        The new voltage [V] for ``voltage_switch``, the foot height [m] for ``apex`` and
        ``lift`` (after the lift), else NaN.
    """

    time_s: float
    kind: str
    value: float = math.nan


@dataclass(frozen=True)
class Lift:
    """A disturbance: at the first foot apex at or after ``after_s`` [s] the hopper is lifted,
    its state otherwise unchanged, until the foot is ``height_m`` [m] above the ground; then it
    falls from there (a drop from that height in the middle of a run, with the controller's
    state as steady hopping left it). The controller hears that apex with the lifted state."""

    after_s: float
    height_m: float

    def __post_init__(self) -> None:
        if not self.height_m > 0:
            raise ValueError(f"height_m must be > 0, got {self.height_m}")


@dataclass(frozen=True)
class HybridState:
    """Continuous and discrete state of a hybrid system at one instant.

    Attributes
    ----------
    x : ndarray
        The integrated state (the system's states, then its integrals).
    flags : tuple of bool
        The mode flags, in the order of the system's ``flags`` (the LEAP hopper's: its three
        contacts, then whether a foot apex is awaited).
    branch : Hashable
        The controller's branch.
    """

    x: np.ndarray
    flags: tuple[bool, ...]
    branch: Hashable


@dataclass(frozen=True)
class Segment:
    """One mode of a run: from ``x0`` at ``t0`` under parameters ``p`` to the crossing of the
    guards ``fired`` (indices) at ``t1``, where the state is ``x1``; ``after`` is the hybrid state
    there and ``p_next`` the next mode's parameters. ``fired`` is empty for a segment ended by
    the controller's clock and for the last, time-limited one."""

    t0: float
    x0: np.ndarray
    p: np.ndarray
    t1: float
    x1: np.ndarray
    fired: tuple[int, ...]
    after: HybridState
    p_next: np.ndarray


@dataclass
class HybridRun:
    """What :meth:`HybridSolver.run` produced.

    Attributes
    ----------
    time_s : ndarray, shape (N,)
        Recorded times [s]: at least one point per output interval, every event, the end.
    states : ndarray, shape (n_state, N)
        The integrated state at those times.
    param_table : ndarray, shape (n_p, K)
        The parameter vectors of the run's modes.
    param_index : ndarray of int, shape (N,)
        Which of them was in force at each recorded time (:attr:`params` spells it out).
    events : list of Event
    final : HybridState
        Where the run ended.
    t_end : float
        When it ended [s].
    lift_work_J : float
        The potential energy a :class:`Lift` added [J].
    branches : list of (float, Hashable)
        The controller's branches, each with the time [s] from which it held.
    make_segments : callable
        Builds the run's segments on first use (:attr:`segments`).
    """

    time_s: np.ndarray
    states: np.ndarray
    param_table: np.ndarray
    param_index: np.ndarray
    events: list[Event]
    final: HybridState
    t_end: float
    lift_work_J: float
    branches: list[tuple[float, Hashable]]
    make_segments: Callable[[], list[Segment]] = field(repr=False)

    @cached_property
    def params(self) -> np.ndarray:
        """The parameter vector in force at every recorded time, shape (n_p, N)."""
        return self.param_table[:, self.param_index]

    @cached_property
    def segments(self) -> list[Segment]:
        """The run's modes in time order (built on first use: the orbit solver needs them)."""
        return self.make_segments()


def _unrolled(fn: ca.Function, name: str, points: int) -> ca.Function:
    """``fn`` (of a state and the parameter vector) at ``points`` states, the columns of its
    first input, under one parameter vector: the points unrolled into one SX function, which
    evaluates in about half the time of a serial map's calls (64 guard points: 21 against
    40 us) with the same operations at each point, so the same numbers."""
    return fn.map(name, "unroll", points, [1], []).expand()


class _Buffered:
    """Evaluate a CasADi Function in place on preallocated NumPy arrays.

    Converting between ``casadi.DM`` and NumPy costs more than integrating a short window, so
    every hot function is evaluated through ``Function.buffer()``. The returned arrays are views
    that the next call overwrites: copy what you keep. An argument can also be written in place,
    into :attr:`args`, and passed as itself (it is then not copied again).
    """

    def __init__(self, fn: ca.Function, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> None:
        # a buffer holds nonzeros only: every array must be dense to be read as a matrix
        assert all(fn.sparsity_in(fn.index_in(n)).is_dense() for n in inputs), fn
        assert all(fn.sparsity_out(fn.index_out(n)).is_dense() for n in outputs), fn
        self.buffer, self._evaluate = fn.buffer()
        self.args = [self._bind(fn.size_in(fn.index_in(n)), self.buffer.set_arg, fn.index_in(n))
                     for n in inputs]
        self.results = [self._bind(fn.size_out(fn.index_out(n)), self.buffer.set_res,
                                   fn.index_out(n)) for n in outputs]

    @staticmethod
    def _bind(shape: tuple[int, int], setter: Any, index: int) -> np.ndarray:
        storage = np.zeros(shape[::-1])  # CasADi is column-major: store the transpose
        setter(index, memoryview(storage))
        return storage.T

    def __call__(self, *values: Any) -> list[np.ndarray]:
        for target, value in zip(self.args, values):
            if value is not target:  # an argument written in place is there already
                target[...] = value if np.shape(value) == target.shape else \
                    np.reshape(value, target.shape)
        self._evaluate()
        return self.results


class _PendingLift:
    """A :class:`Lift` not yet applied, and the work it did once it was."""

    def __init__(self, solver: HybridSolver, lift: Lift | None) -> None:
        self.solver, self.lift = solver, lift
        self.work_J = 0.0

    def due(self, t: float) -> bool:
        """Whether an apex at ``t`` is the one to lift at."""
        return self.lift is not None and t >= self.lift.after_s

    def apply(self, t: float, x: np.ndarray, p: np.ndarray, events: list[Event]) -> np.ndarray:
        """The state lifted at the apex ``t`` (a copy; mode ``p``), with its event recorded:
        the system's lifted states rise until its height is the lift's; the work is the
        stored energy gained."""
        solver = self.solver
        raised = self.lift.height_m - float(solver.height_derivatives(x, p)[0][0, 0])
        lifted = x.copy()
        lifted[solver.lifted_rows] += raised
        before, after = solver.stored_energy(np.column_stack([x, lifted]),
                                              np.column_stack([p, p]))[0].sum(axis=0)
        self.work_J += after - before
        events.append(Event(float(t), "lift", self.lift.height_m))
        self.lift = None
        return lifted


class HybridSolver:
    """An engine's solver for one :class:`~leap_opt.engines.integration.Integration`, model shape
    (:class:`~leap_opt.core.hopper.Shape`: the LEAP hopper's is a
    :class:`~leap_opt.hoppers.leap.dynamics.ModelShape`) and controller class (the guards depend on
    the branch only through the controller's parameters, so one solver serves every instance of
    the class).

    Subclasses implement :meth:`run` and :meth:`propagate`, and count their work in
    :attr:`steps` (internal integrator steps) and :attr:`calls` (integrator calls).
    """

    #: The engine's name in results and manifests.
    engine: str = ""

    def __init__(self, settings: Any, shape: Shape, controller_class: type) -> None:
        self.settings, self.shape = settings, shape
        # object.__new__ skips the fields the guards do not use (see leap_opt.control.controllers)
        self.controller_class = controller_class
        controller = object.__new__(controller_class)
        #: the hybrid system's declaration (:mod:`leap_opt.core.system`) with the controller's slots
        self.system = system = shape.system(controller.parameters_size)
        self.n_state = system.xe.shape[0]
        #: the guards' rules and the controller's law, resolved (:mod:`leap_opt.core.transitions`)
        self.transitions = Transitions(system, controller)
        self.guard_names = self.transitions.guard_names
        #: the system's mode guards, before the controller's
        self.n_mode_guards = sum(not g.observer for g in system.guards)
        self.guards = system.guard_vector(controller.guards(system,
                                                            system.controller_parameters))
        #: the rows of the states the controller reads (None: it reads all of ``x``)
        reads = getattr(controller_class, "reads", None)
        self.controller_rows = (None if reads is None
                                else np.array([system.state_index(n) for n in reads], int))
        self.guard_rates = ca.jtimes(self.guards, system.x, system.flow)
        xe, p = system.xe, system.p
        point = ca.Function("point", [xe, p],
                            [system.flow_with_integrals, self.guards, self.guard_rates],
                            ["x", "p"], ["rhs", "g", "rate"])
        self.points = _Buffered(_unrolled(point, "pair", 2), ("x", "p"), ("rhs", "g", "rate"))
        energy = ca.Function("stored_energy", [xe, p],
                             [ca.vertcat(*system.stored_energies.values())], ["x", "p"], ["e"])
        self.stored_energy = _Buffered(energy.map(2), ("x", "p"), ("e",))
        self.signal_names = tuple(system.outputs)
        signal_fn = ca.Function("signals", [xe, p], [ca.vertcat(*system.outputs.values())],
                                ["x", "p"], ["s"])
        self.signal_chunk = _Buffered(signal_fn.map(_CHUNK), ("x", "p"), ("s",))
        #: how much faster than ``vmax`` a contact's surface must be outrun before the contact
        #: ends [m/s] (see :meth:`leap_opt.hoppers.leap.dynamics.HopperDynamics.guards`): twice the
        #: integrator's error bound on a speed of 1 m/s, above its noise and far below vmax
        self.release_speed = 2 * (settings.rtol * 1.0 + settings.atol)
        #: the parameter vector's parts: the model's values, the flags' rows, the input's row
        #: (None without one), the controller's slots; the release speed preset
        self._template = np.zeros(system.p.numel())
        if system.release_speed is not None:
            self._template[system.parameter_index(system.release_speed)] = self.release_speed
        self._flag_rows = np.array([system.parameter_index(f) for f in system.flags], int)
        self._input_row = None if system.input is None else system.parameter_index(system.input)
        #: the states a :class:`Lift` raises
        self.lifted_rows = np.array([system.state_index(n) for n in system.lifted], int)
        self.calls = 0

    # --- what every engine shares --------------------------------------------------------

    def mode_parameters(self, model: Any, controller: Controller, state: HybridState,
                        values: np.ndarray | None = None) -> np.ndarray:
        """The parameter vector of ``state``'s mode: the model's values (``values``, the
        shape's ``parameters(model)``, if at hand), the flags, the controller's voltage and
        parameters, the release speed (see :class:`~leap_opt.core.system.HybridSystem`)."""
        system = self.system
        p = self._template.copy()
        p[system.model_slots] = self.shape.parameters(model) if values is None else values
        p[self._flag_rows] = state.flags
        if self._input_row is not None:
            p[self._input_row] = controller.voltage(model, state.branch)
        p[system.controller_slots] = controller.parameters(model, state.branch)
        return p

    def sensed(self, x: np.ndarray) -> np.ndarray:
        """What the controller reads of the integrated state ``x`` (its ``reads``)."""
        return x if self.controller_rows is None else x[self.controller_rows]

    def at_points(self, a: np.ndarray, b: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, ...]:
        """Right-hand side, guards and guard rates at two states (columns; copies)."""
        pair = self.points.args[0]  # written in place (see _Buffered)
        pair[:, 0], pair[:, 1] = a, b
        rhs, g, rate = self.points(pair, p)
        return rhs.copy(), g.copy(), rate.copy()

    def initial_state(self, model: Any, controller: Controller,
                      x: np.ndarray) -> HybridState:
        """The discrete state at ``x``: the controller's initial branch; each mode guard's
        flag set where the guard is crossed with every flag clear (a contact whose law
        pushes), the other flags clear (no apex awaited)."""
        branch = controller.initial_branch(model, self.sensed(x))
        free = HybridState(x, (False,) * len(self.system.flags), branch)
        guards = self.at_points(x, x, self.mode_parameters(model, controller, free))[1]
        tr, flags = self.transitions, dict.fromkeys(self.system.flags, False)
        for g in range(self.n_mode_guards):  # every system guard has its rule
            flag = tr.rules[tr.guard_rule[g]].flag
            if flag is not None:
                flags[flag] = bool(-guards[g, 0] > FIRE_TOL)
        return HybridState(x, tuple(flags.values()), branch)

    @cached_property
    def guard_derivatives(self) -> _Buffered:
        """Right-hand side and the guards' Jacobians w.r.t. the state and the parameters."""
        system = self.system
        fn = ca.Function("guard_derivatives", [system.xe, system.p],
                         [system.flow_with_integrals,
                          ca.densify(ca.jacobian(self.guards, system.xe)),
                          ca.densify(ca.jacobian(self.guards, system.p))], ["x", "p"],
                         ["rhs", "gx", "gp"])
        return _Buffered(fn, ("x", "p"), ("rhs", "gx", "gp"))

    @cached_property
    def height_derivatives(self) -> _Buffered:
        """The system's height output and its gradient w.r.t. the integrated state."""
        system = self.system
        height = system.outputs[system.height]
        fn = ca.Function("height", [system.xe, system.p],
                         [height, ca.densify(ca.jacobian(height, system.xe))], ["x", "p"],
                         ["h", "hx"])
        return _Buffered(fn, ("x", "p"), ("h", "hx"))

    @cached_property
    def _resets(self) -> dict[int, _Buffered]:
        system, x_plus = self.system, {}
        names = tuple(system.resets)
        for i in range(len(self.guard_names)):
            j = self.transitions.rule_reset(i)
            if j is not None:
                reset = system.integrated_reset(names[j])
                fn = ca.Function(f"reset_{i}", [system.xe, system.p],
                                 [reset, ca.densify(ca.jacobian(reset, system.xe)),
                                  ca.densify(ca.jacobian(reset, system.p))], ["x", "p"],
                                 ["x_plus", "rx", "rp"])
                x_plus[i] = _Buffered(fn, ("x", "p"), ("x_plus", "rx", "rp"))
        return x_plus

    def reset_derivatives(self, guard: int, x: np.ndarray,
                          p: np.ndarray) -> tuple[np.ndarray, ...] | None:
        """The state after guard ``guard``'s reset at ``x`` (mode ``p``), and the reset's
        Jacobians w.r.t. the integrated state and the parameters (copies); None where the
        guard resets nothing."""
        fn = self._resets.get(guard)
        if fn is None:
            return None
        x_plus, rx, rp = fn(x, p)
        return x_plus[:, 0].copy(), rx.copy(), rp.copy()

    def signals(self, run: HybridRun) -> np.ndarray:
        """The derived signals at every recorded point of ``run``, shape (n_signals, N)."""
        x, p = run.states, run.params
        out = np.empty((len(self.signal_names), x.shape[1]))
        for start in range(0, x.shape[1], _CHUNK):
            stop = min(start + _CHUNK, x.shape[1])
            pad = _CHUNK - (stop - start)  # repeat the last column to fill the chunk
            cols = np.concatenate([np.arange(start, stop), np.full(pad, stop - 1)])
            (values,) = self.signal_chunk(x[:, cols], p[:, cols])
            out[:, start:stop] = values[:, :stop - start]
        return out

    def apply_crossings(self, model: Any, controller: Controller, t: float, x: np.ndarray,
                        crossed: tuple[int, ...], state: HybridState, events: list[Event],
                        lift: _PendingLift) -> tuple[HybridState, bool]:
        """The hybrid state after the guards ``crossed`` fired at ``t`` (state ``x``), in guard
        order, by the rules of :attr:`transitions`: a rule toggles its flag, records its event
        (with its value), sets its linked flags (the ground arms or disarms the apex) and
        applies its reset; the controller hears touchdown, lift-off and the apex (after a due
        lift is applied at the apex); a controller's guard switches its branch. Then a changed
        voltage is recorded. Returns the new state and whether an apex was among them."""
        tr = self.transitions
        flags = dict(zip(self.system.flags, state.flags))
        branch = state.branch
        before = controller.voltage(model, branch)
        apex = False

        def mode() -> np.ndarray:  # the mode so far, for a rule's value or reset
            return self.mode_parameters(model, controller,
                                        HybridState(x, tuple(flags.values()), branch))

        for i in crossed:
            k = tr.guard_rule[i]
            if k < 0:  # the controller's guard (a declared law's too: the controller applies it)
                branch = controller.after_event(i - self.n_mode_guards, self.sensed(x), branch)
                continue
            rule = tr.rules[k]
            value = tr.value(k, x, mode)
            now_set = rule.flag is None or not flags[rule.flag]
            if rule.flag is not None:
                flags[rule.flag] = now_set
            kind = rule.on if now_set else rule.off
            events.append(Event(float(t), kind, value))
            for flag, when_set, when_clear in rule.links:
                flags[flag] = (when_set if now_set else when_clear) > 0.5
            x = tr.reset(k, x, mode)
            if kind == "apex":
                apex = True
                if lift.due(t):
                    x = lift.apply(t, x, mode(), events)
            if kind in HOPPER_EVENTS:
                branch = controller.after_hopper_event(kind, float(t), self.sensed(x), branch)
        after = controller.voltage(model, branch)
        if after != before:
            events.append(Event(float(t), "voltage_switch", after))
        return HybridState(x, tuple(flags.values()), branch), apex

    def apply_clock(self, model: Any, controller: Controller, t: float, state: HybridState,
                    events: list[Event]) -> HybridState:
        """The hybrid state after the controller's time event at ``t``."""
        before = controller.voltage(model, state.branch)
        branch = controller.after_time_event(t, self.sensed(state.x), state.branch)
        after = controller.voltage(model, branch)
        if after != before:
            events.append(Event(float(t), "voltage_switch", after))
        return HybridState(state.x, state.flags, branch)

    # --- what each engine implements -----------------------------------------------------

    def run(self, model: Any, controller: Controller, start: HybridState, duration: float,
            *, output_interval_s: float = 1e-3, stop_at_apex: bool = False,
            lift: Lift | None = None) -> HybridRun:
        """Integrate from ``start`` (at time 0) for ``duration`` seconds, or to the first foot
        apex if ``stop_at_apex``, applying ``lift`` if given.

        Raises
        ------
        SolverError
            If the integrator fails or the run chatters; the message says why.
        """
        raise NotImplementedError

    def propagate(self, x0: np.ndarray, p: np.ndarray, span_s: float, dx: np.ndarray,
                  dp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Over one mode of ``span_s`` seconds from ``x0`` under ``p``: the end state, and how
        the perturbations ``dx`` (columns, of the start state) and ``dp`` (columns, of the
        parameters) move it: ``(dx(span)/dx0) dx + (dx(span)/dp) dp`` (CVODES forward
        sensitivities). ``dx`` has a row per integrated state (``n_state``), or one per
        state of the system alone (``system.n_state``): the energy integrals' derivatives are
        then not computed (cheaper; the end state's energy integrals may be NaN)."""
        raise NotImplementedError


def apex_segments(solver: HybridSolver, run: HybridRun) -> list[Segment]:
    """The segments of ``run`` that ended at a foot apex, in time order."""
    apex = solver.transitions.apex_guard
    return [s for s in run.segments if s.fired and s.fired[0] == apex]


__all__ = ["Event", "HybridRun", "HybridSolver", "HybridState", "Lift", "Segment",
           "apex_segments"]
