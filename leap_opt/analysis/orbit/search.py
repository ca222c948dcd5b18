"""Newton's method on the return map: the periodic orbit, its retries, its gradients."""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from ...control.controllers import BangBang, Controller
from ...errors import InputError, SolverError
from ...core.hybrid import HybridRun, HybridSolver, HybridState
from ...engines.integration import PRECISE_TOLERANCES, Integration
from ...hoppers.leap.model import Model, field_value, with_fields
from ..simulation import simulate, solver_for_model
from ...status import Status
from ...core.system import HybridSystem
from ..steady import is_hop
from .hops import NoFlight, _Hop, _period, last_apex_state
from .result import Orbit
from .section import section_rows

def _newton(solver: HybridSolver, model: Model, controller: Controller, state: HybridState,
            max_hop_s: float, field_models: Sequence[tuple[Model, Model, float]], tol: float,
            max_iter: int, jacobian: np.ndarray | None,
            hops: int) -> tuple[list[_Hop] | None, int, bool, str, float]:
    """Chord Newton on ``P^hops(s) = s`` from ``state``: a Jacobian is computed only when the
    last one stops helping, and at the fixed point. Two steps in a row taken with a fresh
    Jacobian that do not shrink the residual end the search (a stall: far from a fixed point,
    the hops alternate between two event sequences and there is no orbit of this period near
    here; close to one, the integration's error hides it). Returns the last differentiated
    period's hops, the iterations, whether it converged, why not, and the last residual
    (``max |P(s) - s|``, inf if Newton left the hopping regime)."""
    section = section_rows(solver.system)
    s = section.coordinates(state.x).copy()
    jacobian = None if jacobian is None else np.array(jacobian)
    previous, period, fresh, stalls = np.inf, None, False, 0
    for iteration in range(1, max_iter + 1):
        state = replace(state, x=section.state(s, state.x))
        try:
            period = _period(solver, model, controller, state, max_hop_s,
                             field_models if jacobian is None else None, hops)
            last = period[-1]
            jacobian = last.jac_s if last.jac_s is not None else jacobian
            residual = np.abs(last.s_next - s).max()
            stalls = stalls + 1 if fresh and residual > 0.9 * previous else 0
            if residual <= tol or iteration == max_iter or stalls == 2:
                if last.jac_s is None:  # the exact derivatives at the last state
                    period = _period(solver, model, controller, state, max_hop_s,
                                     field_models, hops, [hop.run for hop in period])
                if residual <= tol:
                    return period, iteration, True, "", residual
                if stalls == 2:
                    return period, iteration, False, (f"Newton stalled at a residual of "
                                                      f"{residual:.3g} after {iteration} "
                                                      f"iterations"), residual
                break
            if residual > 0.5 * previous and last.jac_s is None:  # refresh the Jacobian here
                period = _period(solver, model, controller, state, max_hop_s, field_models,
                                 hops, [hop.run for hop in period])
                jacobian = period[-1].jac_s
            fresh = period[-1].jac_s is not None
            previous = residual
            s = s + np.linalg.solve(jacobian - np.eye(s.size), s - period[-1].s_next)
            # the next period starts in the discrete state this one ended in (at the section)
            state = replace(period[-1].run.final, x=state.x)
        except (NoFlight, SolverError, np.linalg.LinAlgError) as exc:
            return None, iteration, False, f"Newton left the hopping regime: {exc}", np.inf
    return (period, max_iter, False, f"Newton did not converge in {max_iter} iterations",
            residual)


def periodic_orbit(
    model: Model,
    controller: Controller | None = None,
    *,
    start: HybridState | None = None,
    warm_start_s: float = 3.0,
    integration: Integration | None = None,
    tol: float = 1e-6,
    max_iter: int = 15,
    max_hop_s: float = 3.0,
    fallback_duration_s: float = 10.0,
    gradient_fields: Sequence[str] = ("spring.stiffness_N_m",),
    field_step: float = 1e-6,
    start_jacobian: np.ndarray | None = None,
    periods: Sequence[int] = (1,),
) -> Orbit:
    """Solve for the steady hop of ``model`` under ``controller`` (bang-bang by default).

    Parameters
    ----------
    model : Model
        The hopper.
    controller : Controller, optional
        Voltage law; :class:`~leap_opt.control.controllers.BangBang` by default.
    start : HybridState, optional
        An apex state to start Newton from (e.g. a neighbouring design's orbit); by default
        the last apex of a ``warm_start_s`` simulation from the model's initial state.
    integration : Integration, optional
        Engine and tolerances, for the hops and the fallback simulation alike. Unset
        tolerances are :data:`~leap_opt.engines.integration.PRECISE_TOLERANCES` for the hops
        (tighter than a simulation's: Newton needs a smooth, accurate return map, and at rtol
        1e-6 apex heights are good to ~1e-6 m) and the simulation's own for the fallback.
        The method must be ``cvodes`` (forward sensitivities).
    tol : float
        Convergence: ``max |P(s) - s|`` in SI units.
    max_iter : int
        Newton iterations before giving up.
    max_hop_s : float
        Longest hop considered [s].
    fallback_duration_s : float
        Length of the simulation whose average height is reported when there is no stable
        orbit [s].
    gradient_fields : sequence of str
        Model fields (dotted paths, as in model files) to differentiate the apex height with
        respect to.
    field_step : float
        Relative step for differentiating the (algebraic) map from a field to the integrator
        parameters; the dynamics themselves are differentiated exactly.
    start_jacobian : ndarray, optional
        The return map's Jacobian near ``start`` (a neighbouring orbit's
        ``return_map_jacobian``): Newton then reuses it (chord steps) until it stops helping,
        and differentiates the hop only at the fixed point.
    periods : sequence of int
        The orbits to look for, in order, by their hops per period: ``(1,)`` the period-1
        orbit, ``(1, 2)`` then a period-2 orbit where there is no stable period-1 one. The
        first stable one is the result; ``start`` and ``start_jacobian`` are for the first.

    Returns
    -------
    Orbit
    """
    controller = controller or BangBang()
    started = time.perf_counter()
    settings = (integration or Integration()).with_tolerances(PRECISE_TOLERANCES)
    if settings.method != "cvodes":
        raise ValueError("periodic orbits integrate with cvodes (forward sensitivities), "
                         f"not {settings.method}")
    periods = tuple(periods)
    if not periods or not set(periods) <= {1, 2}:
        raise ValueError(f"periods: orbits of 1 or 2 hops, got {periods}")
    solver = solver_for_model(model, controller, settings, gradient_fields)
    field_models = [_perturbed(model, path, field_step) for path in gradient_fields]
    warm_up = functools.cache(lambda: last_apex_state(solver, model, controller, warm_start_s))
    settled = functools.cache(lambda: last_apex_state(solver, model, controller,
                                                      max(fallback_duration_s, warm_start_s)))
    tighter = functools.cache(lambda: solver_for_model(model, controller, replace(
        settings, rtol=settings.rtol / RETRY_TIGHTENING, atol=settings.atol / RETRY_TIGHTENING),
        gradient_fields))
    attempts: list[tuple[Status, str, list[_Hop] | None]] = []  # (status, message, hops)
    iterations = 0
    try:
        for n, hops in enumerate(periods):
            status, message, period, more = _attempt(
                solver, model, controller, start if n == 0 else None,
                start_jacobian if n == 0 else None, warm_up, settled, tighter, max_hop_s,
                field_models, tol, max_iter, hops)
            iterations += more
            attempts.append((status, message, period))
            if status == Status.STABLE:
                break
    except NoFlight as exc:
        attempts.append((Status.NO_FLIGHT, str(exc), None))
    status, _, period = attempts[-1]
    if status != Status.STABLE:
        # a simulation: the tolerances set are the orbit's, unset ones the simulation's own
        fallback = simulate(model, controller, duration=fallback_duration_s,
                            integration=integration, output_interval_s=fallback_duration_s)
        found = [attempt[0] for attempt in attempts]
        message = "; ".join(text if len(periods) == 1 else f"period {hops}: {text}"
                            for hops, (_, text, _) in zip(periods, attempts))
        if 2 not in periods and Status.NO_FLIGHT not in found:
            message += " (periods=(1, 2) also looks for a period-2 orbit)"
        message += f"; reporting the {fallback_duration_s:g}-s simulation average instead"
        status = next((s for s in (Status.NO_FLIGHT, Status.UNSTABLE) if s in found),
                      Status.NOT_CONVERGED)
        # multipliers only of an orbit (an unstable one), not of a Newton guess that failed
        unstable = attempts[found.index(Status.UNSTABLE)][2] if Status.UNSTABLE in found \
            else None
        return Orbit(status=status, apex_height_m=fallback.steady_state_height_m,
                     period_s=np.nan, stance_time_s=np.nan,
                     integrals_per_hop=dict.fromkeys(_integrals(solver.system), np.nan),
                     floquet_multipliers=np.linalg.eigvals(unstable[-1].jac_s) if unstable
                     else np.zeros(0), height_gradient={}, energy_gradient={},
                     apex_state=np.full(solver.system.n_state, np.nan), iterations=iterations,
                     wall_time_s=time.perf_counter() - started, message=message, start=None,
                     return_map_jacobian=None)
    last, hops = period[-1], len(period)
    n_s = len(last.section.rows)
    # the implicit function theorem on P(s*, p) = s*: ds*/dp = (I - dP/ds)^-1 dP/dp
    ds_dp = np.linalg.solve(np.eye(n_s) - last.jac_s, last.jac_p)

    def total(row: np.ndarray) -> dict[str, float]:
        return dict(zip(gradient_fields, map(float, row[:n_s] @ ds_dp + row[n_s:])))

    # the energy integrals ran on through the period; per hop is per apex that clears the
    # ground (a ground bounce is no hop: leap_opt.analysis.steady), heights averaged over those
    heights = np.array([hop.height_m for hop in period])
    cleared = is_hop(heights, model.min_hop_clearance_m)
    flights = int(cleared.sum()) or np.nan  # no hop at all: per-hop values NaN, height 0
    return Orbit(
        status=status, apex_height_m=float(heights[cleared].mean()) if cleared.any() else 0.0,
        period_s=float(sum(hop.run.t_end for hop in period)),
        stance_time_s=float(sum(_stance_time_s(hop.run) for hop in period) / flights),
        integrals_per_hop={name: float(last.end[solver.system.integral_index(name)] / flights)
                           for name in _integrals(solver.system)},
        floquet_multipliers=np.linalg.eigvals(last.jac_s),
        height_gradient=total(sum(hop.height_row for hop, up in zip(period, cleared) if up)
                              / flights),
        energy_gradient={} if last.energy_row is None else total(last.energy_row / flights),
        apex_state=last.end[:solver.system.n_state].copy(), iterations=iterations,
        wall_time_s=time.perf_counter() - started, message=attempts[-1][1],
        start=last.run.final, return_map_jacobian=last.jac_s, field_jacobian=last.jac_p,
        hops=hops, bounces=hops - int(cleared.sum()), section=last.section,
        height_on_section=last.section.on_section(last.height_x))


#: A Newton search that stalls within this many times its tolerance is retried (a stall is no
#: verdict on the orbit): from a settled simulation's apex, then at tighter tolerances.
STALL_RETRY_FACTOR = 100.0
#: How much tighter the integration tolerances of the last retry are.
RETRY_TIGHTENING = 100.0


def _attempt(solver: HybridSolver, model: Model, controller: Controller,
             start: HybridState | None, start_jacobian: np.ndarray | None,
             warm_up: Callable[[], HybridState], settled: Callable[[], HybridState],
             tighter: Callable[[], HybridSolver], max_hop_s: float,
             field_models: Sequence[tuple[Model, Model, float]], tol: float, max_iter: int,
             hops: int) -> tuple[Status, str, list[_Hop] | None, int]:
    """Newton for an orbit of ``hops`` hops, from ``start`` (with its Jacobian) and, failing
    that, from the warm-up's apex. A search that ends close to a fixed point without converging
    (it stalled, or reached ``max_iter``, with its residual within :data:`STALL_RETRY_FACTOR`
    times ``tol``) is retried from the ``settled`` apex (a
    fallback-length simulation's last one), then from there with the ``tighter`` solver
    (:data:`RETRY_TIGHTENING`); the message says which retry solved it. Returns the status,
    a message, the orbit's hops (None unless it converged) and the iterations."""
    period, iterations, converged, message, residual = _newton(
        solver, model, controller, start or warm_up(), max_hop_s, field_models, tol, max_iter,
        start_jacobian if start is not None else None, hops)
    if not converged and start is not None:  # a distant start can lead Newton astray
        period, more, converged, message, residual = _newton(
            solver, model, controller, warm_up(), max_hop_s, field_models, tol, max_iter, None,
            hops)
        iterations += more
    retries = (("from the last apex of a settled simulation", lambda: solver),
               (f"from there at {RETRY_TIGHTENING:g} times tighter tolerances", tighter))
    stall, tried = message, []
    for how, retry_solver in retries:
        if converged or not residual <= STALL_RETRY_FACTOR * tol:
            break
        period, more, converged, message, residual = _newton(
            retry_solver(), model, controller, settled(), max_hop_s, field_models, tol,
            max_iter, None, hops)
        iterations += more
        tried.append(how)
    if not converged:
        retried = f"; retried {' and '.join(tried)}: {message}" if tried else ""
        return Status.NOT_CONVERGED, (stall if tried else message) + retried, None, iterations
    retried = f" (first {stall}; solved {tried[-1]})" if tried else ""
    # a period-2 orbit whose two hops are one is the period-1 orbit
    split = max((np.abs(hop.s_next - period[-1].s_next).max() for hop in period[:-1]),
                default=np.inf)
    if split <= 100 * tol:
        return (Status.NOT_CONVERGED, f"the period-{hops} orbit found repeats one hop", None,
                iterations)
    largest = np.abs(np.linalg.eigvals(period[-1].jac_s)).max()
    status = Status.STABLE if largest < 1 else Status.UNSTABLE
    return (status, f"period-{hops} orbit, largest |Floquet multiplier| {largest:.3g}{retried}",
            period, iterations)


def _integrals(system: HybridSystem) -> tuple[str, ...]:
    """The system's integrals, the energy drawn (its first source) first."""
    drawn = system.energy_sources[0]
    return (drawn, *(name for name in system.integral_names if name != drawn))


def _stance_time_s(run: HybridRun) -> float:
    """Time on the ground in one hop: its first touchdown to its last lift-off [s]."""
    touchdown = next((e.time_s for e in run.events if e.kind == "touchdown"), np.nan)
    liftoff = max((e.time_s for e in run.events if e.kind == "lift-off"), default=np.nan)
    return float(liftoff - touchdown)


def _perturbed(model: Model, path: str, step: float) -> tuple[Model, Model, float]:
    """The model with the field at ``path`` raised and lowered by a relative ``step`` (and
    the difference between the two values); one-sided where lowering it leaves the field's
    valid range (a friction force of 0, say)."""
    value = float(field_value(model, path))
    h = step * max(1.0, abs(value))
    raised = with_fields(model, {path: value + h})
    try:
        return raised, with_fields(model, {path: value - h}), 2 * h
    except InputError:
        return raised, model, h
