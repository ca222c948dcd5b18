"""The CasADi engine: SUNDIALS CVODES or IDAS through CasADi, events located in Python.

It needs nothing beyond the Python packages, so it runs everywhere; the compiled engine
(:mod:`leap_opt.engines.compiled`) integrates the same equations tens of times faster. One
smooth mode at a time:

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
4. Apply the transition (:meth:`~leap_opt.core.hybrid.HybridSolver.apply_crossings`) and continue
   from the event.

A controller's clock (:meth:`~leap_opt.core.controller.Controller.next_time_event`) ends a
window exactly at its time, except after a clock instant that left the mode as it was, of a periodic
clock (a sampled loop holding its voltage): that window spans whole sample periods, its sample
instants among its points, and the integrator goes on through every instant that holds the mode
again; only one that changes it ends the window there, and the rest of the window is dropped.
(Each call of a CasADi integrator starts it again at first order; a restart at every 1-kHz
sample had biased the sampled bang-bang law's steady height by -0.2 %.) The integrator is built
once per process (time is scaled by a parameter, so one integrator serves windows of any
length).

Why not CasADi's built-in integrator events (casadi 3.8)? They are detected only at output-grid
points and located by interpolating within the last internal step, which fails ("tout too far
back") whenever an output interval spans more than one step, and IDAS ignores them.
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from ..core.controller import Controller
from ..errors import SolverError, interruptible
from ..core.hybrid import (FIRE_TOL, HybridRun, HybridSolver, HybridState, Lift, Segment, _Buffered,
                           _PendingLift, _unrolled)
from ..core.hopper import Shape


def tolerance_scale(n_state: int, n: int) -> float:
    """What the tolerances are multiplied by for an integrator of ``n`` components, so that
    they hold for the system's ``n_state`` states as the compiled engine's do (its driver's
    ``tolerance_scale``).

    SUNDIALS's error test is a root-mean-square norm over all ``n`` components; the energy
    integrals (their errors small against rtol times their size) and IDAS's masked
    accelerations would loosen the test on the state by ``sqrt(n / n_state)``. Scaling both
    tolerances by ``sqrt(n_state / n)`` keeps the state's share of the norm that of an
    integrator of the states alone (for the LEAP hopper: five).
    """
    return math.sqrt(n_state / n)


#: The share of the asked absolute tolerance this engine integrates to. At the same scaled
#: tolerances it is the less accurate engine (rtol 1e-4, atol 1e-5: the steady height of the
#: default model 0.10 % low against 0.02 % for the compiled engine); a tenth of the atol
#: brings it to 0.06 % (``benchmarks/bench_accuracy.py``).
ATOL_SHARE = 0.1
_SCAN_POINTS = 64  # points per scan of the interpolant when locating a crossing
_FIRST_STEP = 1e-4  # of a segment's span: the sensitivity integrator's first step


class CasadiSolver(HybridSolver):
    """The CasADi engine (see the module docstring)."""

    engine = "casadi"

    def __init__(self, settings: Any, shape: Shape, controller_class: type) -> None:
        super().__init__(settings, shape, controller_class)
        system, n = self.system, settings.window_points
        values = ca.Function("guard_values", [system.xe, system.p], [self.guards], ["x", "p"],
                             ["g"])
        self.window_guards = _Buffered(_unrolled(values, "window_guards", n), ("x", "p"), ("g",))
        self.scan_guards = _Buffered(_unrolled(values, "scan_guards", _SCAN_POINTS), ("x", "p"),
                                     ("g",))
        opts: dict[str, Any] = {"max_num_steps": settings.max_steps,
                                "disable_internal_warnings": True}
        if settings.method == "cvodes":
            dae = system.ode_form()
            inputs: tuple[str, ...] = ("x0", "p")
        else:
            dae = system.dae_form()
            inputs = ("x0", "p", "z0")
            # the accelerations jump at impacts: keep them out of the error test; z0 is given
            # consistent (from the explicit form), so IDACalcIC is not needed, but for a
            # system without algebraic variables it gives IDAS the consistent rates
            opts.update(suppress_algebraic=True, calc_ic=system.algebraic is None)
            self.accelerations = _Buffered(
                ca.Function("a", [system.xe, system.p], [system.algebraic_form.explicit],
                            ["x", "p"], ["a"]), ("x", "p"), ("a",))
        scale = tolerance_scale(system.n_state,
                                dae["x"].numel() + (dae["z"].numel() if "z" in dae else 0))
        opts.update(abstol=scale * ATOL_SHARE * settings.atol, reltol=scale * settings.rtol)
        # time is scaled by the last parameter, so that one built integrator serves windows of
        # any length; its points sit at equal fractions of the window
        span = ca.SX.sym("span")
        self._scaled = dict(dae, p=ca.vertcat(system.p, span), ode=span * dae["ode"])
        self._opts = opts
        fractions = np.arange(1, n + 1) / n
        self.window = _Buffered(ca.integrator("window", settings.method, self._scaled, 0.0,
                                              fractions, opts), inputs, ("xf",))
        self.steps = 0

    def run_window(self, x: np.ndarray, p: np.ndarray, span_s: float) -> tuple[np.ndarray, ...]:
        """States and guards at ``window_points`` equally spaced points of a window of
        ``span_s`` seconds (copies)."""
        p_span = self.window.args[1]  # written in place (see _Buffered)
        p_span[:-1, 0], p_span[-1, 0] = p, span_s
        args: tuple[Any, ...] = (x, p_span)
        if self.settings.method == "idas":
            args += (self.accelerations(x, p)[0],)
        try:
            (xs,) = self.window(*args)
        except RuntimeError as exc:
            raise SolverError(_solver_reason(self.settings.method, str(exc))) from None
        self.calls += 1
        self.steps += int(self.window.buffer.stats()["nsteps"])
        (g,) = self.window_guards(xs, p)
        return xs.copy(), g.copy()

    @cached_property
    def segment_sensitivity(self) -> _Buffered:
        """Over one mode: ``x(span)`` from ``x0`` under ``[p, span]`` and its Jacobians with
        respect to ``x0`` and ``[p, span]`` (CVODES forward sensitivities; the full Jacobians
        cost less here than directional derivatives). Built on first use."""
        if self.settings.method != "cvodes":
            raise ValueError("sensitivities are computed with cvodes")
        # a fixed first step: left to CVODES, it starts from the previous call's last step,
        # and a sensitivity then depends on what this process integrated before (at 1e-13,
        # enough to move a Floquet multiplier at 1e-3 through Newton's iterations)
        opts = dict(self._opts, step0=_FIRST_STEP)
        segment = ca.integrator("segment", "cvodes", self._scaled, 0.0, [1.0], opts)
        jac = segment.factory("segment_jac", ["x0", "p"], ["xf", "jac:xf:x0", "jac:xf:p"])
        x0, p = ca.MX.sym("x0", jac.sparsity_in(0)), ca.MX.sym("p", jac.sparsity_in(1))
        xf, jac_x, jac_p = jac(x0, p)
        dense = ca.Function("segment_sensitivity", [x0, p],
                            [xf, ca.densify(jac_x), ca.densify(jac_p)], ["x0", "p"],
                            ["xf", "jac_x", "jac_p"])
        return _Buffered(dense, ("x0", "p"), ("xf", "jac_x", "jac_p"))

    @interruptible("a CasADi integrator")
    def propagate(self, x0: np.ndarray, p: np.ndarray, span_s: float, dx: np.ndarray,
                  dp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """See :meth:`HybridSolver.propagate`."""
        try:
            xf, jac_x, jac_p = self.segment_sensitivity(x0, np.append(p, span_s))
        except RuntimeError as exc:
            raise SolverError(_solver_reason("cvodes", str(exc))) from None
        n = dx.shape[0]  # the state's rows depend on the state alone
        return xf.copy(), jac_x[:n, :n] @ dx + jac_p[:n, :p.size] @ dp

    @interruptible("a CasADi integrator")
    def run(self, model: Any, controller: Controller, start: HybridState, duration: float,
            *, output_interval_s: float = 1e-3, stop_at_apex: bool = False,
            lift: Lift | None = None) -> HybridRun:
        """See :meth:`HybridSolver.run` and the module docstring."""
        settings = self.settings
        n = settings.window_points
        longest, shortest = n * settings.max_scan_interval_s, n * 1e-6
        ks = np.arange(1, n + 1)  # the window's points, in steps of span / n
        state = start
        x = state.x
        physical = self.shape.parameters(model)  # the model's entries, the same all run long
        p = self.mode_parameters(model, controller, state, physical)
        t = 0.0
        record = _Trajectory(x, p, output_interval_s)
        events: list = []
        segments: list[Segment] = []
        t_start, x_start = t, x
        span, refine = shortest, None
        pending = _PendingLift(self, lift)

        switch_at = controller.next_time_event(state.branch)
        held = False  # whether the clock instant at t left the mode as it was
        # whether the next clock instant comes as long after the one at t as that after the one
        # before (a sample period), and the latest clock instant
        periodic, last_clock = False, -math.inf
        while t < duration * (1 - 1e-15):
            if refine is None:  # a window a little longer than the predicted next crossing
                _, g_now, rate_now = self.at_points(x, x, p)
                wanted = max(_window_span(g_now[:, 0], rate_now[:, 0], longest, shortest),
                             2 * span)
                span = _clocked_span(wanted, switch_at - t, duration - t, n, held and periodic,
                                     longest)
            else:  # integrate a bracketed crossing again, more finely
                span, refine = min(refine, min(duration, switch_at) - t), None
            xs, g = self.run_window(x, p, span)
            grid = t + span * ks / n
            fired = np.nonzero((g < -FIRE_TOL).any(axis=0))[0]
            first = int(fired[0]) if fired.size else n  # the points before it cross nothing
            taken = 0  # the window's points recorded so far
            on_point = min(settings.event_time_tol_s, 1e-3 * span / n)
            # the clock instants on the window's points, in time order, while the mode holds
            while held or taken == 0:
                j = _grid_index(grid[:first], switch_at, on_point)
                if j is None:
                    break
                record.add(grid[taken:j + 1], xs[:, taken:j + 1], p, always=True)
                taken, x, t = j + 1, xs[:, j], switch_at
                state = self.apply_clock(model, controller, t,
                                         HybridState(x, state.flags, state.branch), events)
                switch_at = controller.next_time_event(state.branch)
                periodic = math.isclose(switch_at - t, t - last_clock, rel_tol=1e-9)
                last_clock = t
                p_next = self.mode_parameters(model, controller, state, physical)
                held = bool((p_next == p).all())
                segments.append(Segment(t_start, x_start, p, float(t), x, (), state, p_next))
                t_start, x_start, p = float(t), x, p_next
                record.add(np.array([t]), x[:, None], p, always=True)
                span = shortest
            if taken and (not held or switch_at < grid[min(first, n - 1)]):
                continue  # a new mode, or a clock off the points: the rest was speculative
            apex = False
            if fired.size == 0:
                if taken < n:
                    record.add(grid[taken:], xs[:, taken:], p, always=grid[-1] >= duration)
                    x, t = xs[:, -1], grid[-1]
                    held = False
                continue
            j = first
            if j > taken:
                record.add(grid[taken:j], xs[:, taken:j], p)
                x, t = xs[:, j - 1], grid[j - 1]
                held = False
            if grid[j] - t > settings.interpolation_interval_s:
                refine = grid[j] - t
                continue
            t, x, g_e = _locate(self, p, t, x, grid[j], xs[:, j], settings.event_time_tol_s)
            crossed = tuple(int(i) for i in np.nonzero(g_e < -FIRE_TOL)[0])
            x1 = x  # the crossing's state (a reset or a lift changes the next mode's)
            state, apex = self.apply_crossings(model, controller, t, x, crossed, state,
                                               events, pending)
            x = state.x
            held = False
            if len(events) > settings.max_events:
                raise SolverError(f"more than {settings.max_events} events by t = {t:.6g} s "
                                  f"(chattering between modes?)")
            switch_at = controller.next_time_event(state.branch)
            p_next = self.mode_parameters(model, controller, state, physical)
            segments.append(Segment(t_start, x_start, p, float(t), x1, crossed, state, p_next))
            t_start, x_start, p = float(t), x, p_next
            record.add(np.array([t]), x[:, None], p, always=True)
            span = shortest
            if apex and stop_at_apex:
                break
        final = replace(state, x=x)
        if not segments or segments[-1].t1 < t:
            segments.append(Segment(t_start, x_start, p, float(t), x, (), final, p))
        times, states, table, index = record.arrays()
        branches = [(0.0, start.branch)]
        for segment in segments:
            if segment.after.branch != branches[-1][1]:
                branches.append((segment.t1, segment.after.branch))
        return HybridRun(times, states, table, index, events, final, float(t), pending.work_J,
                         branches, lambda: segments)


def _solver_reason(integrator: str, text: str) -> str:
    for line in text.splitlines():
        if "returned" in line:
            return f"{integrator} failed: {line.split('returned', 1)[1].strip()}"
    return f"{integrator} failed: {text.strip().splitlines()[-1]}"


def _hermite(t_a: float, x_a: np.ndarray, f_a: np.ndarray, t_b: float, x_b: np.ndarray,
             f_b: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of the states between two points (columns at ``times``)."""
    h = t_b - t_a
    s = (times - t_a) / h
    s2, s3 = s * s, s * s * s
    basis = np.stack([2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2])
    return np.column_stack([x_a, h * f_a, x_b, h * f_b]) @ basis


def _locate(solver: CasadiSolver, p: np.ndarray, t_a: float, x_a: np.ndarray, t_b: float,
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
        fired = np.nonzero((values < -FIRE_TOL).any(axis=0))[0]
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


def _clocked_span(wanted: float, to_clock: float, to_end: float, points: int, steady: bool,
                  longest: float) -> float:
    """Window length [s]: ``wanted``, but not past the controller's next clock instant,
    ``to_clock`` seconds away, so that the instant is the window's last point, nor past the
    run's end, ``to_end`` seconds away.

    If ``steady`` (the clock instant at the window's start left the mode as it was, and the
    clock is periodic: a sampled loop holding its voltage) and a period ``to_clock`` is no
    longer than ``longest``, the window instead spans whole periods, as many as fit in
    ``wanted`` (at least one) and the run and divide ``points``: every later sample instant is
    then one of its points, and the integrator goes on through those that hold the mode
    without a restart.
    """
    if not steady or to_clock > longest or to_clock >= to_end:
        return min(wanted, to_clock, to_end)
    fit = min(max(wanted, to_clock), to_end)
    periods = max(k for k in range(1, points + 1) if points % k == 0 and k * to_clock <= fit)
    return periods * to_clock


def _grid_index(grid: np.ndarray, time: float, tol: float) -> int | None:
    """The index of the point of ``grid`` (increasing) within ``tol`` (plus round-off) of
    ``time`` [s], or None."""
    i = int(np.searchsorted(grid, time))
    near = [k for k in (i - 1, i) if 0 <= k < grid.size]
    if not near:
        return None
    k = min(near, key=lambda k: abs(grid[k] - time))
    return k if abs(grid[k] - time) <= tol + 1e-15 * abs(grid[k]) else None


class _Trajectory:
    """Integrated points in time order, with the parameter vector in force at each.

    :meth:`arrays` keeps the first point in each ``output_interval_s`` bin and the last point
    of every batch added with ``always`` (events, clock switches, the end). Each batch has one
    parameter vector.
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

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Times, states (columns), the parameter vectors and which one each point has."""
        times = np.concatenate(self.times)
        bins = np.floor(times / self.interval)
        keep = np.concatenate(self.always) | (np.diff(bins, prepend=-1.0) > 0)
        index = np.repeat(np.arange(len(self.params)), self.counts)
        return (times[keep], np.column_stack(self.states)[:, keep], np.column_stack(self.params),
                index[keep])
