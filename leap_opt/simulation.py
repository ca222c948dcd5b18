"""Hybrid simulation of the LEAP hopper with located mode switches.

:func:`simulate` integrates the symbolic model (:mod:`leap_opt.dynamics`) with SUNDIALS CVODES
(ODE form) or IDAS (DAE form) through CasADi, one smooth mode at a time:

1. From the current state, integrate a *window* in the current mode and evaluate every guard and
   its time derivative at the window's ``window_points`` equally spaced points. A window ends a
   little after the earliest crossing that the guards' rates predict, and is never longer than
   ``window_points * max_scan_interval_s``, so guards are checked at least that often.
2. If a guard turns negative between two points, find the crossing: a cubic Hermite estimate from
   the guard values and rates, then probes that integrate from the last point before the crossing
   to just before and just after the estimate, until the crossing is bracketed within
   ``2 * event_time_tol_s``. The state just *after* the crossing starts the next mode, so the new
   mode's guards start non-negative and cannot fire again at once.
3. Apply the transition (toggle a contact, switch the controller's branch, record an apex) and
   continue from the event.

Why not CasADi's built-in integrator events (casadi 3.8)? They are detected only at output-grid
points and located by interpolating within the last internal step, which fails ("tout too far back")
whenever an output interval spans more than one step, and IDAS ignores them. The loop above checks
the guards on a fine grid inside C++-integrated windows and locates each crossing exactly.

Every model value is an integrator parameter, so the integrators are built once per process and
configuration (:func:`solver_for`) and then serve any stiffness, damping or model variant.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from .controllers import BangBang
from .dynamics import (CONTACT_NAMES, QUAD_NAMES, STATE_NAMES, HopperDynamics, Mode,
                       physical_parameters)
from .errors import SolverError
from .model import Model

INTEGRATORS = ("cvodes", "idas")

_CONTACT_EVENTS = {  # (contact, now active) -> event kind
    ("ground", True): "touchdown", ("ground", False): "lift-off",
    ("max_stop", True): "max_stop_contact", ("max_stop", False): "max_stop_release",
    ("min_stop", True): "min_stop_contact", ("min_stop", False): "min_stop_release",
}
_FIRE_TOL = 1e-12  # a guard fires below -_FIRE_TOL: round-off on an idle guard is not a crossing


@dataclass(frozen=True)
class Event:
    """One located event.

    Attributes
    ----------
    time_s : float
        When it happened [s] (within ``event_time_tol_s``).
    kind : str
        ``touchdown``, ``lift-off``, ``max_stop_contact``/``_release``, ``min_stop_contact``/
        ``_release``, ``voltage_switch`` or ``apex``.
    value : float
        The new voltage [V] for ``voltage_switch``, the foot height [m] for ``apex``, else NaN.
    """

    time_s: float
    kind: str
    value: float = math.nan


@dataclass(frozen=True)
class EnergyAudit:
    """Energy books over a run [J]: what came in, where it went, and what is left unexplained.

    ``residual_J = electrical_in_J + emf_mismatch_J - (copper_loss_J + damper_loss_J +
    contact_loss_J + magnetic_change_J + kinetic_change_J + gravity_change_J + spring_change_J)``.
    It is zero for the exact solution, so it measures integration error. ``emf_mismatch_J`` is
    the work of ``(Kf - Kb) I q2'``, zero when Kb = Kf. ``contact_loss_J`` is the net work done on
    the ground and the stroke stops.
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

    @property
    def residual_J(self) -> float:
        """Unexplained energy [J] (see the class docstring)."""
        return (self.electrical_in_J + self.emf_mismatch_J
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
        Times of the recorded points (the scan grid of each mode plus every event) [s].
    states : ndarray, shape (N, 5)
        ``STATE_NAMES`` at those times (SI units).
    signals : dict of str to ndarray
        Derived signals (foot height, ground force, coil force, voltage, ...), SI units.
    events : list of Event
        Located events in time order.
    energy : EnergyAudit
        Energy books over the run.
    solver : SolverStats
        Integrator statistics.
    """

    model: Model
    duration_s: float
    time_s: np.ndarray
    states: np.ndarray
    signals: dict[str, np.ndarray]
    events: list[Event]
    energy: EnergyAudit
    solver: SolverStats
    success: bool = True
    message: str = "ok"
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

        Zero when the foot never leaves the ground in the second half of the run.
        """
        late = self.apex_heights_m[self.apex_times_s > self.duration_s / 2]
        return float(late.mean()) if late.size else 0.0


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
            target[...] = np.reshape(value, target.shape)
        self._evaluate()
        return self.results


class _Solver:
    """The integrators and helper functions for one :class:`SolverConfig` and controller."""

    def __init__(self, config: SolverConfig, controller: BangBang) -> None:
        self.config = config
        dyn = HopperDynamics(config.n_profile, controller.parameters_size)
        self.guard_names = CONTACT_NAMES + controller.guard_names + ("apex",)
        guards = dyn.guards(controller.guards(dyn.x, dyn.controller_parameters))
        rate = ca.jtimes(guards, dyn.x, dyn.ode)
        guard_fn = ca.Function("guards", [dyn.x, dyn.p], [guards, rate], ["x", "p"],
                               ["g", "rate"])
        values_fn = ca.Function("guard_values", [dyn.x, dyn.p], [guards], ["x", "p"], ["g"])
        n = config.window_points
        self.guards = _Buffered(guard_fn.map("pair_guards", "serial", 2, [1], []), ("x", "p"),
                                ("g", "rate"))
        self.window_guards = _Buffered(values_fn.map("window_guards", "serial", n, [1], []),
                                       ("x", "p"), ("g",))
        self.probe_guards = _Buffered(values_fn.map("probe_guards", "serial", 2, [1], []),
                                      ("x", "p"), ("g",))
        self.energy_fn = ca.Function("stored_energy", [dyn.x, dyn.p], [dyn.stored_energy])
        signals = dyn.outputs()
        self.signal_names = tuple(signals)
        self.signal_fn = ca.Function("signals", [dyn.x, dyn.p], [ca.vertcat(*signals.values())])
        opts: dict[str, Any] = {"abstol": config.atol, "reltol": config.rtol,
                                "max_num_steps": config.max_steps,
                                "disable_internal_warnings": True}
        if config.integrator == "cvodes":
            dae = {"x": dyn.x, "p": dyn.p, "ode": dyn.ode, "quad": dyn.quad}
            inputs: tuple[str, ...] = ("x0", "p")
        elif config.integrator == "idas":
            dae = dyn.dae()
            inputs = ("x0", "p", "z0")
            accelerations = ca.vertcat(*dyn.accelerations)
            self.accelerations = _Buffered(ca.Function("a", [dyn.x, dyn.p], [accelerations],
                                                       ["x", "p"], ["a"]), ("x", "p"), ("a",))
        else:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}")
        # time is scaled so that one built integrator serves windows and probes of any length:
        # the window spans p[-1] seconds (points at equal fractions of it), the probe two
        # intervals of lengths u[0] and u[1]
        span = ca.SX.sym("span")
        window_dae = dict(dae, p=ca.vertcat(dyn.p, span), ode=span * dae["ode"],
                          quad=span * dae["quad"])
        fractions = np.arange(1, n + 1) / n
        window = ca.integrator("window", config.integrator, window_dae, 0.0, fractions, opts)
        self.window = _Buffered(window, inputs, ("xf", "qf"))
        u = ca.SX.sym("u")
        probe_dae = dict(dae, u=u, ode=u * dae["ode"], quad=u * dae["quad"])
        probe = ca.integrator("probe", config.integrator, probe_dae, 0.0, [1.0, 2.0], opts)
        self.probe = _Buffered(probe, inputs + ("u",), ("xf", "qf"))
        self.steps = 0
        self.calls = 0

    def _integrate(self, which: str, x: np.ndarray, p: np.ndarray,
                   extra: tuple[Any, ...] = ()) -> list[np.ndarray]:
        fn = self.window if which == "window" else self.probe
        args: tuple[Any, ...] = (x, p)
        if self.config.integrator == "idas":
            args += (self.accelerations(x, p[:self.accelerations.args[1].shape[0]])[0],)
        try:
            out = fn(*args, *extra)
        except RuntimeError as exc:
            raise SolverError(_solver_reason(self.config.integrator, str(exc))) from None
        self.calls += 1
        self.steps += int(fn.buffer.stats()["nsteps"])
        return out

    def guard_values(self, xs: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Guards and their time derivatives at two states (columns of ``xs``; copies)."""
        g, rate = self.guards(xs, p)
        return g.copy(), rate.copy()

    def run_window(self, x: np.ndarray, p: np.ndarray, span_s: float) -> tuple[np.ndarray, ...]:
        """States, quadratures and guards at ``window_points`` equally spaced points of a window
        of ``span_s`` seconds (copies)."""
        xs, qs = self._integrate("window", x, np.append(p, span_s))
        (g,) = self.window_guards(xs, p)
        return xs.copy(), qs.copy(), g.copy()

    def run_probe(self, x: np.ndarray, p: np.ndarray, first_s: float,
                  second_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States, quadratures and guards after ``first_s`` and ``first_s + second_s`` (copies)."""
        xs, qs = self._integrate("probe", x, p, ((first_s, second_s),))
        (g,) = self.probe_guards(xs, p)
        return xs.copy(), qs.copy(), g.copy()


def _columns(fn: ca.Function, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Evaluate ``fn(x, p)`` column by column (a mapped, buffered call: no DM conversions)."""
    (out,) = _Buffered(fn.map(x.shape[1]), ("i0", "i1"), ("o0",))(x, p)
    return out.copy()


def _solver_reason(integrator: str, text: str) -> str:
    for line in text.splitlines():
        if "returned" in line:
            return f"{integrator} failed: {line.split('returned', 1)[1].strip()}"
    return f"{integrator} failed: {text.strip().splitlines()[-1]}"


@lru_cache(maxsize=8)
def solver_for(config: SolverConfig, controller: BangBang) -> _Solver:
    """The integrators for ``config`` (built once per process, reused by every call)."""
    return _Solver(config, controller)


def _hermite_root(g_a: float, r_a: float, g_b: float, r_b: float, h: float) -> float:
    """First zero in (0, h) of the cubic Hermite interpolant of a guard (values g, rates r)."""
    coeffs = [2 * g_a + h * r_a - 2 * g_b + h * r_b, -3 * g_a - 2 * h * r_a + 3 * g_b - h * r_b,
              h * r_a, g_a]
    roots = np.roots(coeffs) if abs(coeffs[0]) + abs(coeffs[1]) > 0 else np.array([])
    real = sorted(r.real for r in roots if abs(r.imag) < 1e-9 and 0.0 < r.real < 1.0)
    if real:
        return real[0] * h
    return h * g_a / (g_a - g_b)  # regula falsi


def _locate(solver: _Solver, x_a: np.ndarray, p: np.ndarray, hi: float, g_lo: np.ndarray,
            g_hi: np.ndarray, guess: float, tol_s: float,
            max_iter: int = 60) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Find the first guard crossing after the state ``x_a``, bracketed within ``2 tol_s``.

    The window said a guard crossed between 0 and ``hi`` seconds after ``x_a`` (guards ``g_lo``
    at 0, ``g_hi`` at ``hi``). Probes integrate from ``x_a`` itself, so the crossing is located
    on that trajectory; if it has not crossed by ``hi`` (the window's trajectory differs within
    the tolerances), the search moves on past ``hi``.

    Returns the time after ``x_a`` of the state just past the crossing, that state, its
    quadratures since ``x_a`` and its guard values.
    """
    lo, width = 0.0, hi
    known_hi: np.ndarray | None = g_hi
    for iteration in range(max_iter):
        s = min(max(guess, lo + tol_s), hi - tol_s)
        states, quads, g = solver.run_probe(x_a, p, s - tol_s, 2 * tol_s)
        before, after = g[:, 0], g[:, 1]
        if (before < -_FIRE_TOL).any():
            hi, known_hi = s - tol_s, before
        elif (after < -_FIRE_TOL).any():
            return s + tol_s, states[:, 1], quads[:, 1], after
        else:
            lo, g_lo = s + tol_s, after
            if hi - lo < 2 * tol_s:  # not crossed on this trajectory yet: look further on
                hi, known_hi = lo + width, None
        if known_hi is None:
            guess = hi
        elif iteration >= 3 or hi - lo <= 4 * tol_s:
            guess = 0.5 * (lo + hi)
        else:  # regula falsi on the earliest-crossing guard
            crossing = known_hi < -_FIRE_TOL
            frac = np.min(g_lo[crossing] / (g_lo[crossing] - known_hi[crossing]))
            guess = lo + frac * (hi - lo)
    raise SolverError(f"could not locate an event within {max_iter} probes")


def _window_span(g: np.ndarray, rate: np.ndarray, longest: float, shortest: float) -> float:
    """Window length [s]: 1.5 x the earliest linearly predicted crossing, within limits."""
    approaching = rate < 0
    if not approaching.any():
        return longest
    predicted = float(np.min(np.maximum(g[approaching], 0.0) / -rate[approaching]))
    return min(longest, max(shortest, 1.5 * predicted))


class _Trajectory:
    """Recorded points: times, states, cumulative quadratures and the parameters in force.

    Of the integrated points, the first in each ``output_interval_s`` bin is kept; events are
    always kept.
    """

    def __init__(self, x: np.ndarray, quad: np.ndarray, p: np.ndarray,
                 output_interval_s: float) -> None:
        self.interval = output_interval_s
        self.last_bin = 0.0
        self.times = [np.zeros(1)]
        self.states = [x[:, None]]
        self.quads = [quad[:, None]]
        self.params = [p[:, None]]

    def add(self, times: np.ndarray, states: np.ndarray, quads: np.ndarray, p: np.ndarray,
            always: bool = False) -> None:
        bins = np.floor(times / self.interval)
        keep = np.ones(times.size, bool) if always else \
            np.diff(np.concatenate([[self.last_bin], bins])) > 0
        if not keep.any():
            return
        self.last_bin = max(self.last_bin, bins[keep][-1])
        self.times.append(times[keep])
        self.states.append(states[:, keep])
        self.quads.append(quads[:, keep])
        self.params.append(np.repeat(p[:, None], np.count_nonzero(keep), axis=1))

    def arrays(self) -> tuple[np.ndarray, ...]:
        return (np.concatenate(self.times), np.column_stack(self.states),
                np.column_stack(self.quads), np.column_stack(self.params))


def simulate(
    model: Model,
    controller: BangBang | None = None,
    *,
    duration: float = 10.0,
    integrator: str = "cvodes",
    rtol: float = 1e-4,
    atol: float = 1e-5,
    max_scan_interval_s: float = 2e-4,
    window_points: int = 100,
    event_time_tol_s: float = 1e-9,
    output_interval_s: float = 1e-3,
    max_events: int = 100_000,
    max_steps: int = 50_000,
) -> SimulationResult:
    """Simulate the hopper from the model's initial state.

    Parameters
    ----------
    model : Model
        Parameters and initial state (torso height and stroke; velocities and current zero).
    controller : BangBang, optional
        Voltage law; the paper's bang-bang law, eq (6), by default.
    duration : float
        Simulated time [s]; the paper's trials last 10 s.
    integrator : {"cvodes", "idas"}
        SUNDIALS CVODES on the ODE form or IDAS on the DAE form (see
        :meth:`leap_opt.dynamics.HopperDynamics.dae` for which equations are algebraic).
    rtol, atol : float
        Integrator tolerances; the paper's ode15s settings by default.
    max_scan_interval_s : float
        Largest spacing of the points at which guards are checked [s]. Two crossings of one
        guard closer than the spacing in force would be missed; the modes of this model last
        milliseconds or longer.
    window_points : int
        Points per integrated window.
    event_time_tol_s : float
        Half-width of the final bracket around each event time [s].
    output_interval_s : float
        Spacing of the recorded trajectory [s]: the first integrated point in each interval is
        kept, plus every event and the final state.
    max_events : int
        Stop with a :class:`SolverError` after this many events (chattering guard).
    max_steps : int
        Maximum internal steps of one integrator call.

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
    config = SolverConfig(integrator, rtol, atol, len(model.coil.force_constant_profile),
                          window_points, max_steps)
    solver = solver_for(config, controller)
    steps0, calls0 = solver.steps, solver.calls
    started = time.perf_counter()
    physical = physical_parameters(model)
    longest, shortest = window_points * max_scan_interval_s, window_points * 1e-6

    x = np.array([model.initial.torso_height_m, model.initial.stroke_m, 0.0, 0.0, 0.0])
    branch = controller.initial_branch(model, x)

    def pack(contacts: tuple[bool, ...], armed: bool) -> np.ndarray:
        mode = Mode(*contacts, controller.voltage(model, branch), armed,
                    controller.parameters(model, branch))
        return np.concatenate([physical, mode.values()])

    # a contact is active at the start where its law pushes
    margins = -solver.guard_values(np.column_stack([x, x]), pack((False,) * 3, False))[0][:3, 0]
    contacts = [bool(m > _FIRE_TOL) for m in margins]
    armed = False
    p = pack(tuple(contacts), armed)
    t, quad = 0.0, np.zeros(len(QUAD_NAMES))
    record = _Trajectory(x, quad, p, output_interval_s)
    events: list[Event] = []

    span = shortest
    while t < duration * (1 - 1e-15):
        g_a, r_a = solver.guard_values(np.column_stack([x, x]), p)
        span = min(max(_window_span(g_a[:, 0], r_a[:, 0], longest, shortest), 2 * span),
                   duration - t)
        xs, qs, g = solver.run_window(x, p, span)
        dt = span / window_points
        grid = t + dt * np.arange(1, window_points + 1)
        fired = np.nonzero((g < -_FIRE_TOL).any(axis=0))[0]
        if fired.size == 0:
            record.add(grid, xs, quad[:, None] + qs, p, always=grid[-1] >= duration)
            x, quad, t = xs[:, -1], quad + qs[:, -1], grid[-1]
            continue

        j = int(fired[0])
        if j > 0:
            x, t = xs[:, j - 1], grid[j - 1]
            record.add(grid[:j], xs[:, :j], quad[:, None] + qs[:, :j], p)
            quad = quad + qs[:, j - 1]
        (g_a, g_b), (r_a, r_b) = (v.T for v in solver.guard_values(
            np.column_stack([x, xs[:, j]]), p))
        crossing = np.nonzero(g_b < -_FIRE_TOL)[0]
        guess = min(_hermite_root(g_a[i], r_a[i], g_b[i], r_b[i], dt) for i in crossing)
        offset, x, q_e, g_e = _locate(solver, x, p, dt, g_a, g_b, guess, event_time_tol_s)
        span = shortest
        t, quad = t + offset, quad + q_e

        # apply every transition that fired at this instant
        for i in np.nonzero(g_e < -_FIRE_TOL)[0]:
            name = solver.guard_names[i]
            if i < len(CONTACT_NAMES):
                contacts[i] = not contacts[i]
                events.append(Event(float(t), _CONTACT_EVENTS[(name, contacts[i])]))
                if name == "ground":
                    armed = not contacts[i]
            elif name == "apex":
                armed = False
                events.append(Event(float(t), "apex", float(x[0] - x[1])))
            else:
                branch = controller.after_event(int(i) - len(CONTACT_NAMES), x, branch)
                events.append(Event(float(t), "voltage_switch",
                                    controller.voltage(model, branch)))
        if len(events) > max_events:
            raise SolverError(f"more than {max_events} events by t = {t:.6g} s "
                              f"(chattering between modes?)")
        p = pack(tuple(contacts), armed)
        record.add(np.array([t]), x[:, None], quad[:, None], p, always=True)

    time_s, x_all, q_all, p_all = record.arrays()
    signal_values = _columns(solver.signal_fn, x_all, p_all)
    stored = _columns(solver.energy_fn, x_all[:, [0, -1]], p_all[:, [0, -1]])
    change = stored[:, 1] - stored[:, 0]
    energy = EnergyAudit(*(float(v) for v in q_all[:, -1]),
                         *(float(v) for v in change[[3, 0, 1, 2]]))
    stats = SolverStats(integrator, rtol, atol, solver.steps - steps0, solver.calls - calls0,
                        len(events), time.perf_counter() - started)
    signals = {name: signal_values[i] for i, name in enumerate(solver.signal_names)}
    return SimulationResult(model, duration, time_s, x_all.T, signals, events, energy, stats)


__all__ = ["Event", "EnergyAudit", "SimulationResult", "SolverStats", "simulate", "INTEGRATORS",
           "STATE_NAMES"]
