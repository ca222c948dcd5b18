"""Hybrid simulation of the LEAP hopper with located mode switches.

:func:`simulate` integrates the symbolic model (:mod:`leap_opt.dynamics`) with SUNDIALS CVODES
(ODE form) or IDAS (DAE form) through CasADi, one smooth mode at a time:

1. From the current state, integrate a *window* in the current mode and evaluate every guard at
   the window's ``window_points`` equally spaced points. A window ends a little after the
   earliest crossing that the guards' rates predict, and is never longer than
   ``window_points * max_scan_interval_s``, so guards are checked at least that often.
2. If a guard turns negative between two points further apart than
   ``interpolation_interval_s``, integrate that interval again as a finer window.
3. Once the bracket is that fine, scan the cubic Hermite interpolant of the state for the first
   point where a guard is negative, down to ``event_time_tol_s``. The state just *after* the
   crossing starts the next mode, so the new mode's guards start non-negative and cannot fire
   again at once.
4. Apply the transition (toggle a contact, switch the controller's branch, record an apex) and
   continue from the event.

A controller may also end its branch by the clock (:meth:`Controller.next_time_event`): windows
then end exactly at that time, and the new branch starts there. The hopper's own events
(touchdown, lift-off, apex) are reported to the controller as they happen.

The integrated state is the hopper's state followed by the energy integrals of the audit.

Why not CasADi's built-in integrator events (casadi 3.8)? They are detected only at output-grid
points and located by interpolating within the last internal step, which fails ("tout too far back")
whenever an output interval spans more than one step, and IDAS ignores them. The loop above checks
the guards on a fine grid inside C++-integrated windows and locates each crossing exactly.

Every model value is an integrator parameter, so the integrator is built once per process and
configuration (:func:`solver_for`) and then serves any stiffness, damping or model variant.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Any

import casadi as ca
import numpy as np

from .controllers import BangBang, Controller
from .dynamics import (CONTACT_NAMES, QUAD_NAMES, STATE_NAMES, STORED_ENERGY_NAMES,
                       HopperDynamics, Mode, physical_parameters)
from .errors import SolverError
from .model import Model

INTEGRATORS = ("cvodes", "idas")

_CONTACT_EVENTS = {  # (contact, now active) -> event kind
    ("ground", True): "touchdown", ("ground", False): "lift-off",
    ("max_stop", True): "max_stop_contact", ("max_stop", False): "max_stop_release",
    ("min_stop", True): "min_stop_contact", ("min_stop", False): "min_stop_release",
}
_FIRE_TOL = 1e-12  # a guard fires below -_FIRE_TOL: round-off on an idle guard is not a crossing
_SCAN_POINTS = 64  # points per scan of the interpolant when locating a crossing
_CHUNK = 512  # columns per call when evaluating signals along a trajectory


@dataclass(frozen=True)
class Event:
    """One located event.

    Attributes
    ----------
    time_s : float
        When it happened [s] (within ``event_time_tol_s``).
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
class EnergyAudit:
    """Energy books over a run [J]: what came in, where it went, and what is left unexplained.

    ``residual_J = electrical_in_J + emf_mismatch_J + lift_work_J - (copper_loss_J +
    damper_loss_J + contact_loss_J + magnetic_change_J + kinetic_change_J + gravity_change_J +
    spring_change_J)``. It is zero for the exact solution, so it measures integration error.
    ``emf_mismatch_J`` is the work of ``(Kf - Kb) I q2'``, zero when Kb = Kf. ``contact_loss_J``
    is the net work done on the ground and the stroke stops. ``lift_work_J`` is the potential
    energy a :class:`Lift` disturbance added (zero without one).
    """

    electrical_in_J: float
    copper_loss_J: float
    damper_loss_J: float
    contact_loss_J: float
    emf_mismatch_J: float
    magnetic_change_J: float
    kinetic_change_J: float
    gravity_change_J: float
    spring_change_J: float
    lift_work_J: float = 0.0

    @property
    def residual_J(self) -> float:
        """Unexplained energy [J] (see the class docstring)."""
        return (self.electrical_in_J + self.emf_mismatch_J + self.lift_work_J
                - self.copper_loss_J - self.damper_loss_J - self.contact_loss_J
                - self.magnetic_change_J - self.kinetic_change_J - self.gravity_change_J
                - self.spring_change_J)

    def to_dict(self) -> dict[str, float]:
        """All terms and the residual, in J."""
        terms = {name: getattr(self, name) for name in self.__dataclass_fields__}
        return {**terms, "residual_J": self.residual_J}


@dataclass(frozen=True)
class SolverStats:
    """How the integration went: integrator, tolerances, work and wall time."""

    name: str
    rtol: float
    atol: float
    steps: int
    integrator_calls: int
    events: int
    wall_time_s: float

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form for JSON and manifests."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class SimulationResult:
    """A simulated run of the hopper.

    Attributes
    ----------
    model : Model
        The model simulated.
    duration_s : float
        Simulated time [s].
    time_s : ndarray, shape (N,)
        Times of the recorded points [s]: the first integrated point in every
        ``output_interval_s``, every event, and the end.
    states : ndarray, shape (N, 5)
        ``STATE_NAMES`` at those times (SI units).
    signals : dict of str to ndarray
        Derived signals (foot height, ground force, coil force, voltage, ...) and the energy
        integrals from the start (``electrical_in_J``, ``copper_loss_J``, ...), SI units.
    events : list of Event
        Located events in time order.
    energy : EnergyAudit
        Energy books over the run.
    solver : SolverStats
        Integrator statistics.
    branches : list of (float, Hashable)
        The controller's branches, each with the time [s] from which it held.
    """

    model: Model
    duration_s: float
    time_s: np.ndarray
    states: np.ndarray
    signals: dict[str, np.ndarray]
    events: list[Event]
    energy: EnergyAudit
    solver: SolverStats
    branches: list[tuple[float, Hashable]] = field(default_factory=list)
    apex_times_s: np.ndarray = field(init=False)
    apex_heights_m: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        apexes = [(e.time_s, e.value) for e in self.events if e.kind == "apex"]
        times, heights = (np.array(v, dtype=float) for v in zip(*apexes)) if apexes else \
            (np.zeros(0), np.zeros(0))
        object.__setattr__(self, "apex_times_s", times)
        object.__setattr__(self, "apex_heights_m", heights)

    def mode_labels(self) -> list[str]:
        """Per recorded point: ``flight`` or ``stance``, plus ``+max_stop``/``+min_stop``."""
        base = np.where(self.signals["ground_contact"] > 0.5, "stance", "flight").astype(object)
        base = base + np.where(self.signals["max_stop_contact"] > 0.5, "+max_stop", "")
        base = base + np.where(self.signals["min_stop_contact"] > 0.5, "+min_stop", "")
        return list(base)

    @property
    def hops(self) -> int:
        """Number of flight phases with a recorded foot apex."""
        return int(self.apex_heights_m.size)

    @property
    def steady_state_height_m(self) -> float:
        """Mean foot apex height (ground clearance) over the apexes in the second half [m].

        Every flight with an apex above the ground counts, however small: with very soft
        springs the hopper may alternate real hops with sub-millimetre ones, and the mean
        then averages both. Zero when the foot never leaves the ground in the second half.
        """
        late = self.apex_heights_m[self.apex_times_s > self.duration_s / 2]
        return float(late.mean()) if late.size else 0.0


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
class SolverConfig:
    """What a built set of integrators is specialised for (everything else is a parameter)."""

    integrator: str
    rtol: float
    atol: float
    n_profile: int
    window_points: int
    max_steps: int


class _Buffered:
    """Evaluate a CasADi Function in place on preallocated NumPy arrays.

    Converting between ``casadi.DM`` and NumPy costs more than integrating a short window, so
    every hot function is evaluated through ``Function.buffer()``. The returned arrays are views
    that the next call overwrites: copy what you keep.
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
            target[...] = value if np.shape(value) == target.shape else \
                np.reshape(value, target.shape)
        self._evaluate()
        return self.results


class _Solver:
    """The integrator and helper functions for one :class:`SolverConfig` and controller.

    The integrated state ``xe`` is the hopper's state followed by its energy integrals.
    """

    def __init__(self, config: SolverConfig, controller: Controller) -> None:
        self.config = config
        dyn = HopperDynamics(config.n_profile, controller.parameters_size)
        self.n_state = dyn.xe.shape[0]
        self.guard_names = CONTACT_NAMES + controller.guard_names + ("apex",)
        guards = dyn.guards(controller.guards(dyn.x, dyn.controller_parameters))
        rate = ca.jtimes(guards, dyn.x, dyn.ode)
        point = ca.Function("point", [dyn.xe, dyn.p], [dyn.ode_with_energy, guards, rate],
                            ["x", "p"],
                            ["rhs", "g", "rate"])
        values = ca.Function("guard_values", [dyn.xe, dyn.p], [guards], ["x", "p"], ["g"])
        n = config.window_points
        self.points = _Buffered(point.map("pair", "serial", 2, [1], []), ("x", "p"),
                                ("rhs", "g", "rate"))
        self.window_guards = _Buffered(values.map("window_guards", "serial", n, [1], []),
                                       ("x", "p"), ("g",))
        self.scan_guards = _Buffered(values.map("scan_guards", "serial", _SCAN_POINTS, [1], []),
                                     ("x", "p"), ("g",))
        energy = ca.Function("stored_energy", [dyn.xe, dyn.p], [dyn.stored_energy], ["x", "p"],
                             ["e"])
        self.stored_energy = _Buffered(energy.map(2), ("x", "p"), ("e",))
        signals = dyn.outputs()
        self.signal_names = tuple(signals)
        signal_fn = ca.Function("signals", [dyn.xe, dyn.p], [ca.vertcat(*signals.values())],
                                ["x", "p"], ["s"])
        self.signal_chunk = _Buffered(signal_fn.map(_CHUNK), ("x", "p"), ("s",))
        opts: dict[str, Any] = {"abstol": config.atol, "reltol": config.rtol,
                                "max_num_steps": config.max_steps,
                                "disable_internal_warnings": True}
        if config.integrator == "cvodes":
            dae = dyn.ode_form()
            inputs: tuple[str, ...] = ("x0", "p")
        elif config.integrator == "idas":
            dae = dyn.dae_form()
            inputs = ("x0", "p", "z0")
            # the accelerations jump at impacts: keep them out of the error test; z0 is given
            # consistent (from the explicit form), so IDACalcIC is not needed
            opts.update(suppress_algebraic=True, calc_ic=False)
            self.accelerations = _Buffered(
                ca.Function("a", [dyn.xe, dyn.p], [ca.vertcat(*dyn.accelerations)], ["x", "p"],
                            ["a"]), ("x", "p"), ("a",))
        else:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}")
        # time is scaled by the last parameter, so that one built integrator serves windows of
        # any length; its points sit at equal fractions of the window
        span = ca.SX.sym("span")
        scaled = dict(dae, p=ca.vertcat(dyn.p, span), ode=span * dae["ode"])
        fractions = np.arange(1, n + 1) / n
        self.window = _Buffered(ca.integrator("window", config.integrator, scaled, 0.0,
                                              fractions, opts), inputs, ("xf",))
        self._dynamics, self._guards, self._scaled, self._opts = dyn, guards, scaled, opts
        self.steps = 0
        self.calls = 0

    def run_window(self, x: np.ndarray, p: np.ndarray, span_s: float) -> tuple[np.ndarray, ...]:
        """States and guards at ``window_points`` equally spaced points of a window of
        ``span_s`` seconds (copies)."""
        args: tuple[Any, ...] = (x, np.append(p, span_s))
        if self.config.integrator == "idas":
            args += (self.accelerations(x, p)[0],)
        try:
            (xs,) = self.window(*args)
        except RuntimeError as exc:
            raise SolverError(_solver_reason(self.config.integrator, str(exc))) from None
        self.calls += 1
        self.steps += int(self.window.buffer.stats()["nsteps"])
        (g,) = self.window_guards(xs, p)
        return xs.copy(), g.copy()

    @cached_property
    def segment_sensitivity(self) -> _Buffered:
        """Over one mode: ``x(span)`` from ``x0`` under ``[p, span]`` and its Jacobians with
        respect to ``x0`` and ``[p, span]`` (CVODES forward sensitivities; the full Jacobians
        cost less here than directional derivatives). Built on first use: only the orbit solver
        needs it."""
        if self.config.integrator != "cvodes":
            raise ValueError("sensitivities are computed with cvodes")
        segment = ca.integrator("segment", "cvodes", self._scaled, 0.0, [1.0], self._opts)
        jac = segment.factory("segment_jac", ["x0", "p"], ["xf", "jac:xf:x0", "jac:xf:p"])
        x0, p = ca.MX.sym("x0", jac.sparsity_in(0)), ca.MX.sym("p", jac.sparsity_in(1))
        xf, jac_x, jac_p = jac(x0, p)
        dense = ca.Function("segment_sensitivity", [x0, p],
                            [xf, ca.densify(jac_x), ca.densify(jac_p)], ["x0", "p"],
                            ["xf", "jac_x", "jac_p"])
        return _Buffered(dense, ("x0", "p"), ("xf", "jac_x", "jac_p"))

    @cached_property
    def guard_derivatives(self) -> _Buffered:
        """Right-hand side and the guards' Jacobians w.r.t. the state and the parameters."""
        dyn = self._dynamics
        fn = ca.Function("guard_derivatives", [dyn.xe, dyn.p],
                         [dyn.ode_with_energy, ca.densify(ca.jacobian(self._guards, dyn.xe)),
                          ca.densify(ca.jacobian(self._guards, dyn.p))], ["x", "p"],
                         ["rhs", "gx", "gp"])
        return _Buffered(fn, ("x", "p"), ("rhs", "gx", "gp"))

    def signals(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The derived signals at every column of ``x`` (with ``p`` per column)."""
        out = np.empty((len(self.signal_names), x.shape[1]))
        for start in range(0, x.shape[1], _CHUNK):
            stop = min(start + _CHUNK, x.shape[1])
            pad = _CHUNK - (stop - start)  # repeat the last column to fill the chunk
            cols = np.concatenate([np.arange(start, stop), np.full(pad, stop - 1)])
            (values,) = self.signal_chunk(x[:, cols], p[:, cols])
            out[:, start:stop] = values[:, :stop - start]
        return out

    def at_points(self, a: np.ndarray, b: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, ...]:
        """Right-hand side, guards and guard rates at two states (columns; copies)."""
        rhs, g, rate = self.points(np.column_stack([a, b]), p)
        return rhs.copy(), g.copy(), rate.copy()


def _solver_reason(integrator: str, text: str) -> str:
    for line in text.splitlines():
        if "returned" in line:
            return f"{integrator} failed: {line.split('returned', 1)[1].strip()}"
    return f"{integrator} failed: {text.strip().splitlines()[-1]}"


def solver_for(config: SolverConfig, controller: Controller) -> _Solver:
    """The integrators for ``config`` and the controller's class (built once per process,
    reused by every call and every instance of the class)."""
    return _solver_for_class(config, type(controller))


def solver_for_model(model: Model, controller: Controller, rtol: float, atol: float,
                     integrator: str = "cvodes", window_points: int = 100,
                     max_steps: int = 50_000) -> _Solver:
    """:func:`solver_for` the configuration that ``model``'s Kf profile and these settings
    give."""
    return solver_for(SolverConfig(integrator, rtol, atol, len(model.coil.force_constant_profile),
                                   window_points, max_steps), controller)


def apex_segments(solver: _Solver, run: HybridRun) -> list[Segment]:
    """The segments of ``run`` that ended at a foot apex, in time order."""
    return [s for s in run.segments if s.fired and solver.guard_names[s.fired[0]] == "apex"]


def forget_solvers() -> None:
    """Forget every integrator :func:`solver_for` built in this process (the next call builds
    it again; for measuring cold starts)."""
    _solver_for_class.cache_clear()


@lru_cache(maxsize=8)
def _solver_for_class(config: SolverConfig, controller_class: type) -> _Solver:
    # the guards depend on p only (see leap_opt.controllers), so a bare instance of the class
    # stands for all of them; object.__new__ skips the fields the guards do not use
    return _Solver(config, object.__new__(controller_class))


def _hermite(t_a: float, x_a: np.ndarray, f_a: np.ndarray, t_b: float, x_b: np.ndarray,
             f_b: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of the states between two points (columns at ``times``)."""
    h = t_b - t_a
    s = (times - t_a) / h
    s2, s3 = s * s, s * s * s
    basis = np.stack([2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2])
    return np.column_stack([x_a, h * f_a, x_b, h * f_b]) @ basis


def _locate(solver: _Solver, p: np.ndarray, t_a: float, x_a: np.ndarray, t_b: float,
            x_b: np.ndarray, tol_s: float) -> tuple[float, np.ndarray, np.ndarray]:
    """The first guard crossing between two close points of one mode, within ``tol_s``.

    Scans the cubic Hermite interpolant of the states (exact at both points, with the
    right-hand side as slopes) on ``_SCAN_POINTS`` points, then on the first bracket, until the
    bracket is narrower than ``tol_s``. Returns the time, the (interpolated) state just past the
    crossing, and its guard values.
    """
    rhs, _, _ = solver.at_points(x_a, x_b, p)
    lo, hi = t_a, t_b
    state, g = x_b, None
    while g is None or hi - lo > tol_s:
        times = lo + (hi - lo) * np.arange(1, _SCAN_POINTS + 1) / _SCAN_POINTS
        states = _hermite(t_a, x_a, rhs[:, 0], t_b, x_b, rhs[:, 1], times)
        (values,) = solver.scan_guards(states, p)
        fired = np.nonzero((values < -_FIRE_TOL).any(axis=0))[0]
        if fired.size == 0:  # round-off at the end point itself: the crossing is at t_b
            return t_b, x_b, solver.at_points(x_b, x_b, p)[1][:, 0]
        k = int(fired[0])
        lo, hi = (times[k - 1] if k else lo), times[k]
        state, g = states[:, k].copy(), values[:, k].copy()
    return float(hi), state, g


def _window_span(g: np.ndarray, rate: np.ndarray, longest: float, shortest: float) -> float:
    """Window length [s]: 1.5 x the earliest linearly predicted crossing, within limits."""
    approaching = rate < 0
    if not approaching.any():
        return longest
    predicted = float(np.min(np.maximum(g[approaching], 0.0) / -rate[approaching]))
    return min(longest, max(shortest, 1.5 * predicted))


class _Trajectory:
    """Integrated points in time order, with the parameter vector in force at each.

    :meth:`arrays` keeps the first point in each ``output_interval_s`` bin and the last point
    of every batch added with ``always`` (events, clock switches, the end).
    """

    def __init__(self, x: np.ndarray, p: np.ndarray, output_interval_s: float) -> None:
        self.interval = output_interval_s
        self.times = [np.zeros(1)]
        self.states = [x[:, None]]
        self.params = [p]
        self.counts = [1]
        self.always = [np.ones(1, bool)]

    def add(self, times: np.ndarray, states: np.ndarray, p: np.ndarray,
            always: bool = False) -> None:
        self.times.append(times)
        self.states.append(states)
        self.params.append(p)
        self.counts.append(times.size)
        keep = np.zeros(times.size, bool)
        keep[-1] = always
        self.always.append(keep)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        times = np.concatenate(self.times)
        bins = np.floor(times / self.interval)
        keep = np.concatenate(self.always) | (np.diff(bins, prepend=-1.0) > 0)
        params = np.repeat(np.column_stack(self.params), self.counts, axis=1)
        return times[keep], np.column_stack(self.states)[:, keep], params[:, keep]


def simulate(
    model: Model,
    controller: Controller | None = None,
    *,
    duration: float = 10.0,
    integrator: str = "cvodes",
    rtol: float = 1e-4,
    atol: float = 1e-5,
    max_scan_interval_s: float = 2e-4,
    window_points: int = 100,
    event_time_tol_s: float = 1e-9,
    interpolation_interval_s: float = 5e-6,
    output_interval_s: float = 1e-3,
    max_events: int = 100_000,
    max_steps: int = 50_000,
    lift: Lift | None = None,
) -> SimulationResult:
    """Simulate the hopper from the model's initial state.

    Parameters
    ----------
    model : Model
        Parameters and initial state (torso height and stroke; velocities and current zero).
    controller : Controller, optional
        Voltage law; the paper's bang-bang law, eq (6) (:class:`BangBang`), by default.
    duration : float
        Simulated time [s]; the paper's trials last 10 s.
    integrator : {"cvodes", "idas"}
        SUNDIALS CVODES on the ODE form or IDAS on the DAE form (see
        :meth:`leap_opt.dynamics.HopperDynamics.dae_form`: Newton's laws (3) and (4) are the
        algebraic equations, the kinematics, the coil circuit and the energy integrals are
        differential).
    rtol, atol : float
        Integrator tolerances; the paper's ode15s settings by default.
    max_scan_interval_s : float
        Largest spacing of the points at which guards are checked [s]. Two crossings of one
        guard closer than the spacing in force would be missed; the modes of this model last
        milliseconds or longer.
    window_points : int
        Points per integrated window.
    event_time_tol_s : float
        Width of the final bracket around each event time [s].
    interpolation_interval_s : float
        A crossing is located on the interpolant once it is bracketed by integrated points at
        most this far apart [s]; a wider bracket is integrated again, more finely, first.
    output_interval_s : float
        Spacing of the recorded trajectory [s]: the first integrated point in each interval is
        kept, plus every event and the final state.
    max_events : int
        Stop with a :class:`SolverError` after this many events (chattering guard).
    max_steps : int
        Maximum internal steps of one integrator call.
    lift : Lift, optional
        A drop from a height in the middle of the run (its potential energy is the audit's
        ``lift_work_J``).

    Returns
    -------
    SimulationResult

    Raises
    ------
    SolverError
        If the integrator fails or an event cannot be located; the message says why.
    """
    controller = controller or BangBang()
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    solver = solver_for_model(model, controller, rtol, atol, integrator, window_points,
                              max_steps)
    steps0, calls0 = solver.steps, solver.calls
    started = time.perf_counter()
    settings = LoopSettings(max_scan_interval_s, interpolation_interval_s, event_time_tol_s,
                            max_events)
    x = np.zeros(solver.n_state)  # the state, then its energy integrals (zero at the start)
    x[:2] = model.initial.torso_height_m, model.initial.stroke_m
    start = initial_state(solver, model, controller, x)
    run = run_hybrid(solver, model, controller, start, duration, settings, output_interval_s,
                     lift=lift)

    time_s, x_all, p_all = run.trajectory.arrays()
    signal_values = solver.signals(x_all, p_all)
    (stored,) = solver.stored_energy(x_all[:, [0, -1]], p_all[:, [0, -1]])
    change = stored[:, 1] - stored[:, 0]
    energy = EnergyAudit(
        **{name: float(v) for name, v in zip(QUAD_NAMES, x_all[len(STATE_NAMES):, -1])},
        **{f"{name}_change_J": float(v) for name, v in zip(STORED_ENERGY_NAMES, change)},
        lift_work_J=float(run.lift_work_J))
    stats = SolverStats(integrator, rtol, atol, solver.steps - steps0, solver.calls - calls0,
                        len(run.events), time.perf_counter() - started)
    signals = {name: signal_values[i] for i, name in enumerate(solver.signal_names)}
    signals.update({name: x_all[len(STATE_NAMES) + i] for i, name in enumerate(QUAD_NAMES)})
    branches = [(0.0, start.branch)]
    for segment in run.segments:
        if segment.after.branch != branches[-1][1]:
            branches.append((segment.t1, segment.after.branch))
    return SimulationResult(model, duration, time_s, x_all[:len(STATE_NAMES)].T, signals,
                            run.events, energy, stats, branches)


@dataclass(frozen=True)
class LoopSettings:
    """How the hybrid loop scans and locates crossings (see :func:`simulate`)."""

    max_scan_interval_s: float = 2e-4
    interpolation_interval_s: float = 5e-6
    event_time_tol_s: float = 1e-9
    max_events: int = 100_000


@dataclass(frozen=True)
class HybridState:
    """Continuous and discrete state of the hopper at one instant.

    ``x`` is the integrated state (``STATE_NAMES`` then the energy integrals), ``contacts`` the
    active contacts (``CONTACT_NAMES``), ``armed`` whether a foot apex is awaited, ``branch``
    the controller's branch.
    """

    x: np.ndarray
    contacts: tuple[bool, bool, bool]
    armed: bool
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
    """What :func:`run_hybrid` produced: the trajectory, events, modes and the final state."""

    trajectory: _Trajectory
    events: list[Event]
    segments: list[Segment]
    final: HybridState
    t_end: float
    lift_work_J: float = 0.0


def mode_parameters(model: Model, controller: Controller, state: HybridState) -> np.ndarray:
    """The integrator's parameter vector for ``model`` in the mode of ``state``."""
    mode = Mode(*state.contacts, controller.voltage(model, state.branch), state.armed,
                controller.parameters(model, state.branch))
    return np.concatenate([physical_parameters(model), mode.values()])


def initial_state(solver: _Solver, model: Model, controller: Controller,
                  x: np.ndarray) -> HybridState:
    """The discrete state at ``x``: contacts active where their law pushes, eq (6) branch."""
    branch = controller.initial_branch(model, x)
    free = HybridState(x, (False, False, False), False, branch)
    margins = -solver.at_points(x, x, mode_parameters(model, controller, free))[1][:3, 0]
    return HybridState(x, tuple(bool(m > _FIRE_TOL) for m in margins), False, branch)


def run_hybrid(solver: _Solver, model: Model, controller: Controller, state: HybridState,
               duration: float, settings: LoopSettings, output_interval_s: float = 1e-3,
               stop_at_apex: bool = False, lift: Lift | None = None) -> HybridRun:
    """Integrate from ``state`` (at time 0) for ``duration`` seconds, or to the first foot
    apex if ``stop_at_apex``, applying ``lift`` if given. The loop of the module docstring."""
    n = solver.config.window_points
    longest, shortest = n * settings.max_scan_interval_s, n * 1e-6
    x, contacts, armed, branch = state.x, list(state.contacts), state.armed, state.branch
    p = mode_parameters(model, controller, state)
    t = 0.0
    record = _Trajectory(x, p, output_interval_s)
    events: list[Event] = []
    segments: list[Segment] = []
    t_start, x_start = t, x
    span, refine = shortest, None
    lift_work, lifted = 0.0, lift is None
    total_mass_kg = model.torso_mass_kg + model.foot_mass_kg

    switch_at = controller.next_time_event(branch)
    while t < duration * (1 - 1e-15):
        end = min(duration, switch_at)
        if refine is None:  # a window a little longer than the predicted next crossing
            _, g_now, rate_now = solver.at_points(x, x, p)
            span = min(max(_window_span(g_now[:, 0], rate_now[:, 0], longest, shortest),
                           2 * span), end - t)
        else:  # integrate a bracketed crossing again, more finely
            span, refine = min(refine, end - t), None
        xs, g = solver.run_window(x, p, span)
        grid = t + span * np.arange(1, n + 1) / n
        fired = np.nonzero((g < -_FIRE_TOL).any(axis=0))[0]
        if fired.size == 0:
            clock = grid[-1] >= switch_at * (1 - 1e-15)
            record.add(grid, xs, p, always=grid[-1] >= duration or clock)
            x, t = xs[:, -1], grid[-1]
            if not clock:
                continue
            t, crossed, apex = switch_at, (), False
            before = controller.voltage(model, branch)
            branch = controller.after_time_event(t, x, branch)
            switch_at = controller.next_time_event(branch)
            if controller.voltage(model, branch) != before:
                events.append(Event(float(t), "voltage_switch", controller.voltage(model, branch)))
        else:
            j = int(fired[0])
            if j > 0:
                record.add(grid[:j], xs[:, :j], p)
                x, t = xs[:, j - 1], grid[j - 1]
            if grid[j] - t > settings.interpolation_interval_s:
                refine = grid[j] - t
                continue
            t, x, g_e = _locate(solver, p, t, x, grid[j], xs[:, j], settings.event_time_tol_s)

            # apply every transition that fired at this instant
            crossed = tuple(int(i) for i in np.nonzero(g_e < -_FIRE_TOL)[0])
            before = controller.voltage(model, branch)
            apex = False
            for i in crossed:
                name = solver.guard_names[i]
                if i < len(CONTACT_NAMES):
                    contacts[i] = not contacts[i]
                    kind = _CONTACT_EVENTS[(name, contacts[i])]
                    events.append(Event(float(t), kind))
                    if name == "ground":
                        armed = not contacts[i]
                        branch = controller.after_hopper_event(kind, float(t), x, branch)
                elif name == "apex":
                    armed, apex = False, True
                    events.append(Event(float(t), "apex", float(x[0] - x[1])))
                    if not lifted and t >= lift.after_s:
                        raised = lift.height_m - (x[0] - x[1])
                        x = x.copy()
                        x[0] += raised
                        lift_work += total_mass_kg * model.gravity_m_s2 * raised
                        lifted = True
                        events.append(Event(float(t), "lift", lift.height_m))
                    branch = controller.after_hopper_event("apex", float(t), x, branch)
                else:
                    branch = controller.after_event(i - len(CONTACT_NAMES), x, branch)
            switch_at = controller.next_time_event(branch)
            if controller.voltage(model, branch) != before:
                events.append(Event(float(t), "voltage_switch", controller.voltage(model, branch)))
            if len(events) > settings.max_events:
                raise SolverError(f"more than {settings.max_events} events by t = {t:.6g} s "
                                  f"(chattering between modes?)")
        after = HybridState(x, tuple(contacts), armed, branch)
        p_next = mode_parameters(model, controller, after)
        segments.append(Segment(t_start, x_start, p, float(t), x, crossed, after, p_next))
        t_start, x_start, p = float(t), x, p_next
        record.add(np.array([t]), x[:, None], p, always=True)
        span = shortest
        if crossed and apex and stop_at_apex:
            break
    final = HybridState(x, tuple(contacts), armed, branch)
    if not segments or segments[-1].t1 < t:
        segments.append(Segment(t_start, x_start, p, float(t), x, (), final, p))
    return HybridRun(record, events, segments, final, float(t), lift_work)


__all__ = ["Event", "EnergyAudit", "Lift", "SimulationResult", "SolverStats", "simulate",
           "INTEGRATORS", "STATE_NAMES"]
