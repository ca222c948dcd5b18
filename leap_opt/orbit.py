"""Steady hopping as a periodic orbit: the apex-to-apex return map and its fixed point.

A hop starts at a foot apex (the foot's vertical speed is zero) and ends at the next one. On
that Poincaré section the state is ``s = (q1, q2, q1', I)`` (``q2' = q1'`` there). The return
map ``P(s)`` integrates one hop with the hybrid simulator (the engine's
:meth:`~leap_opt.hybrid.HybridSolver.run`); its Jacobians come from CVODES forward
sensitivities over every mode of the hop, joined at each located event by the saltation rule
(the event time moves with the perturbation, ``dt = -(dg/dx dx + dg/dp dp) / (dg/dx f-)``, and
the state picks up ``(f- - f+) dt``), and projected onto the section at the final apex.
Newton's method on ``P(s) = s`` gives the orbit; the eigenvalues of ``dP/ds`` are its Floquet
multipliers, and the implicit function theorem on the fixed point gives the apex height's
gradient with respect to every model parameter.

A soft spring makes the hopper alternate a high and a low hop: past a period doubling the
period-1 orbit is unstable and the hopper settles on a period-2 orbit, a fixed point of
``P(P(s))``. Asked for (``periods``), the same Newton method solves for it, the two hops'
sensitivities chained, and its steady values are the means over its hops, as a long
simulation's average would be. Where no stable orbit of the periods asked for exists (chaos,
no flight), the result says so and carries the long-simulation average instead, so the caller
still gets a number.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from .controllers import BangBang, Controller
from .errors import InputError, SolverError
from .hybrid import HybridRun, HybridSolver, HybridState, apex_segments
from .integration import PRECISE_TOLERANCES, Integration
from .model import Model, field_value, with_fields
from .simulation import simulate, solver_for_model, start_state
from .system import HybridSystem
from .status import Status
from .steady import is_hop

#: What a design's steady hop is, by its orbit's status: one wording for every console, CSV,
#: plot and notebook. For any status but ``stable`` the height is a simulation average.
ORBIT_OUTCOMES = {Status.STABLE: "stable orbit", Status.UNSTABLE: "unstable orbit",
                  Status.NOT_CONVERGED: "orbit not converged", Status.NO_FLIGHT: "no flight"}
#: The section a hop starts and ends on (the hybrid system's declared sections).
SECTION_NAME = "apex"


@dataclass(frozen=True)
class SectionRows:
    """A hybrid system's Poincaré section (:class:`~leap_opt.system.Section`) as rows of its
    integrated state.

    Attributes
    ----------
    names : tuple of str
        The section's coordinates (states).
    rows : tuple of int
        Their rows in the integrated state.
    equal : tuple of (int, int)
        Rows the section fixes, each with the coordinate it equals there.
    """

    names: tuple[str, ...]
    rows: tuple[int, ...]
    equal: tuple[tuple[int, int], ...]
    cyclic: tuple[int, ...] = ()

    @classmethod
    def of(cls, system: HybridSystem, name: str = SECTION_NAME) -> SectionRows:
        """The section ``name`` of ``system``."""
        section = system.sections[name]
        equal = tuple((system.state_index(a), section.coordinates.index(b))
                      for a, b in section.equal.items())
        return cls(section.coordinates, tuple(map(system.state_index, section.coordinates)),
                   equal, tuple(map(system.state_index, section.cyclic)))

    def coordinates(self, x: np.ndarray) -> np.ndarray:
        """The section coordinates of an integrated state (rows of ``x``)."""
        return x[list(self.rows)]

    def directions(self, n_rows: int, n_columns: int) -> np.ndarray:
        """The first ``n_rows`` of the integrated state's perturbation on the section with
        respect to ``n_columns`` directions: the section coordinates, then (zeros) the design
        fields."""
        dx = np.zeros((n_rows, n_columns))
        for col, row in enumerate(self.rows):
            dx[row, col] = 1.0
        for row, col in self.equal:
            dx[row, col] = 1.0
        return dx

    def on_section(self, row: np.ndarray) -> np.ndarray:
        """A gradient over the integrated state's rows as one over the section coordinates
        (the rows the section fixes added to the coordinates they equal)."""
        out = np.asarray(row)[list(self.rows)].astype(float)
        for r, col in self.equal:
            out[col] += row[r]
        return out

    def state(self, s: np.ndarray, like: np.ndarray) -> np.ndarray:
        """The integrated state on the section with coordinates ``s``: the cyclic states as
        in ``like`` (an integrated state), the others zero."""
        x = np.zeros(like.size)
        x[list(self.cyclic)] = like[list(self.cyclic)]
        x[list(self.rows)] = s
        for row, col in self.equal:
            x[row] = s[col]
        return x


@dataclass(frozen=True)
class Orbit:
    """A steady hop (or the honest reason there is none).

    Attributes
    ----------
    status : Status
        ``stable`` (a periodic orbit with all Floquet multipliers inside the unit circle),
        ``unstable`` (an orbit that a hopper would not settle on), ``not converged`` (Newton
        found no orbit of the periods asked for: typically a period doubling when period 2
        was not asked for, the simulation's apexes then alternating) or ``no flight``. Only
        ``stable`` orbits describe the steady state.
    apex_height_m : float
        Foot apex height (ground clearance) on the orbit [m], the mean over its hops (ground
        bounces left out); for any other status, the long-simulation average (``simulate``'s
        steady-state height) instead.
    period_s : float
        Time of one period of the orbit, all its ``hops`` [s] (NaN without an orbit); the hop
        period is ``period_s / (hops - bounces)``.
    stance_time_s : float
        Time on the ground per hop over the orbit's period [s] (NaN without an orbit).
    electrical_energy_per_hop_J, copper_loss_per_hop_J : float
        Energy drawn from the supply and lost in the coil's resistance per hop over the
        orbit's period [J].
    floquet_multipliers : ndarray of complex
        Eigenvalues of the Jacobian of the orbit's whole period's return map on the section
        (empty without an orbit).
    height_gradient, energy_gradient : dict of str to float
        d(apex height)/d(field) [m per unit of the field] and d(electrical energy per
        hop)/d(field) [J per unit] for each requested model field (of the means over the
        orbit's hops), by the implicit function theorem on the fixed point.
    apex_state : ndarray
        The system's states at the apex the orbit starts from.
    iterations : int
        Newton iterations.
    wall_time_s : float
        Time to solve [s].
    message : str
        What happened, for people.
    start : HybridState or None
        The hybrid state at the orbit's apex: pass it as ``start`` to solve a neighbouring
        design from here.
    return_map_jacobian : ndarray or None
        ``dP/ds`` at the orbit, of its whole period (pass it as ``start_jacobian`` with
        ``start``).
    field_jacobian : ndarray or None
        ``dP/d(field)`` at the orbit, one column per gradient field (the input matrix of the
        linearised return map, for an apex-to-apex regulator).
    hops : int
        Hops in one period: 1, or 2 for a period-2 orbit (a high and a low hop).
    section : SectionRows or None
        The Poincaré section of the return map (None without an orbit).
    height_on_section : ndarray or None
        d(apex height)/ds: the height's gradient in the section coordinates at the orbit's
        apex (None without an orbit).
    bounces : int
        Of those, the ground bounces: apexes below the model's ``min_hop_clearance_m``
        (:mod:`leap_opt.steady`). The per-hop values (height, stance, energies, gradients)
        are per hop that clears the ground, ``hops - bounces`` of them a period.
    """

    status: Status
    apex_height_m: float
    period_s: float
    stance_time_s: float
    electrical_energy_per_hop_J: float
    copper_loss_per_hop_J: float
    floquet_multipliers: np.ndarray
    height_gradient: dict[str, float]
    energy_gradient: dict[str, float]
    apex_state: np.ndarray
    iterations: int
    wall_time_s: float
    message: str
    start: HybridState | None
    return_map_jacobian: np.ndarray | None
    field_jacobian: np.ndarray | None = None
    hops: int = 1
    bounces: int = 0
    section: SectionRows | None = None
    height_on_section: np.ndarray | None = None

    @property
    def stable(self) -> bool:
        """True for a stable orbit (of one hop or of two)."""
        return self.status == Status.STABLE

    @property
    def hop_period_s(self) -> float:
        """Time from one hop that clears the ground to the next [s]: ``period_s`` over the
        period's ``hops - bounces`` (NaN without a hop)."""
        flights = self.hops - self.bounces
        return self.period_s / flights if flights else math.nan

    @property
    def outcome(self) -> str:
        """What the steady hop is, in words (:data:`ORBIT_OUTCOMES`): ``stable orbit``,
        ``unstable orbit``, ``orbit not converged`` or ``no flight``."""
        return ORBIT_OUTCOMES[self.status]


@dataclass
class _Hop:
    """One hop of the return map: its run, the integrated state at the next apex, and for a
    differentiated hop that state's derivatives with respect to ``[s, design fields]``: the
    section coordinates (of the period's first apex, in a period of hops) and the fields. The
    derivatives hold the hopper's state's rows, and the energy integrals' only with design
    fields; the properties read them (None for a hop integrated without them)."""

    run: HybridRun
    end: np.ndarray
    end_dx: np.ndarray | None
    section: SectionRows
    height_m: float
    height_x: np.ndarray  # d(height)/d(integrated state) at the end
    electrical_row: int  # the electrical energy integral's row

    @property
    def s_next(self) -> np.ndarray:
        """The section coordinates at the next apex."""
        return self.section.coordinates(self.end)

    @property
    def jac_s(self) -> np.ndarray | None:
        """dP/ds on the section (n_s x n_s)."""
        n_s = len(self.section.rows)
        return None if self.end_dx is None else self.section.coordinates(self.end_dx)[:, :n_s]

    @property
    def jac_p(self) -> np.ndarray | None:
        """dP/d(design fields) (n_s x n_fields)."""
        n_s = len(self.section.rows)
        return None if self.end_dx is None else self.section.coordinates(self.end_dx)[:, n_s:]

    @property
    def height_row(self) -> np.ndarray | None:
        """d(apex height)/d[s, design fields]."""
        if self.end_dx is None:
            return None
        return self.height_x[:self.end_dx.shape[0]] @ self.end_dx

    @property
    def energy_row(self) -> np.ndarray | None:
        """d(electrical energy integral)/d[s, design fields] (None without design fields)."""
        if self.end_dx is None or self.end_dx.shape[0] <= self.electrical_row:
            return None
        return self.end_dx[self.electrical_row]


@functools.cache
def section_rows(system: HybridSystem) -> SectionRows:
    """``system``'s apex section (:data:`SECTION_NAME`) as rows."""
    return SectionRows.of(system)


def saltation(dx: np.ndarray, dt: np.ndarray, rhs_minus: np.ndarray, rhs_plus: np.ndarray,
              reset_x: np.ndarray | None = None,
              reset_p_dp: np.ndarray | None = None) -> np.ndarray:
    """A perturbation carried through an event: ``R_x (dx + f- dt) - f+ dt (+ R_p dp)``.

    Parameters
    ----------
    dx : ndarray, shape (n, k)
        The perturbation just before the event, ``k`` directions.
    dt : ndarray, shape (k,)
        How each direction moves the event time [s]: ``-(g_x dx + g_p dp) / (g_x f-)``.
    rhs_minus, rhs_plus : ndarray, shape (n,)
        The flow before the event and after it (at the reset state, in the new mode).
    reset_x : ndarray, shape (n, n), optional
        The reset's Jacobian ``R_x`` (identity if None).
    reset_p_dp : ndarray, shape (n, k), optional
        ``R_p dp``, the reset's dependence on the perturbed parameters.

    Notes
    -----
    In matrix form, for directions of the state alone, this is the saltation matrix
    ``S = R_x + (f+ - R_x f-) g_x / (g_x f-)``; with an identity reset,
    ``I + (f+ - f-) g_x / (g_x f-)``.
    """
    moved = dx + np.outer(rhs_minus, dt)
    if reset_x is not None:
        moved = reset_x @ moved
    if reset_p_dp is not None:
        moved = moved + reset_p_dp
    return moved - np.outer(rhs_plus, dt)


def _hop(solver: HybridSolver, model: Model, controller: Controller, start: HybridState,
         max_hop_s: float, field_models: Sequence[tuple[Model, Model, float]] | None,
         run: HybridRun | None = None, start_dx: np.ndarray | None = None) -> _Hop:
    """Integrate one hop from an apex (unless its ``run`` is given: one integrated from
    ``start`` before) and, unless ``field_models`` is None, differentiate it (see the module
    docstring): with respect to the section coordinates at ``start``, or to those of an
    earlier apex when ``start_dx`` (``start.x``'s derivatives with respect to them and the
    fields) is given.

    ``field_models`` holds, per design field, the model with the field raised and lowered and
    the difference of the two values: the parameter vector of every mode is differentiated
    with respect to the field by central differences of its (algebraic) packing.
    """
    if run is None:  # the events and segments are what a hop is for: no output grid
        run = solver.run(model, controller, start, max_hop_s, output_interval_s=max_hop_s,
                         stop_at_apex=True)
    last = run.segments[-1]
    if not last.fired or solver.guard_names[last.fired[0]] != "apex":
        raise NoFlight(f"no foot apex within {max_hop_s:g} s of the last one")
    if field_models is None:
        return _make_hop(solver, run, last.x1.copy(), None)
    section = section_rows(solver.system)
    n_s, n_f = len(section.rows), len(field_models)
    # perturbation of the integrated state w.r.t. [s (section coordinates), design fields]; of
    # the energy integrals too only for the design fields' energy gradients (cheaper without)
    n_rows = solver.n_state if n_f else solver.system.n_state
    dx = start_dx if start_dx is not None else section.directions(n_rows, n_s + n_f)
    if any(not seg.fired for seg in run.segments):
        raise ValueError("orbit sensitivities need a controller without time events")
    mode = start
    for seg in run.segments:
        dp = np.zeros((seg.p.size, n_s + n_f))  # the section coordinates leave p alone
        for col, (plus, minus, width) in enumerate(field_models, start=n_s):
            dp[:, col] = (solver.mode_parameters(plus, controller, mode)
                          - solver.mode_parameters(minus, controller, mode)) / width
        _, dx = solver.propagate(seg.x0, seg.p, seg.t1 - seg.t0, dx, dp)
        rhs_minus, g_x, g_p = (a.copy() for a in solver.guard_derivatives(seg.x1, seg.p))
        rhs_minus, g_x = rhs_minus[:n_rows], g_x[:, :n_rows]
        guard = seg.fired[0]
        slope = g_x[guard] @ rhs_minus[:, 0]
        dt = -(g_x[guard] @ dx + g_p[guard] @ dp) / slope
        if seg is last:  # onto the section: the next apex comes earlier or later
            dx = dx + np.outer(rhs_minus[:, 0], dt)
        else:
            reset = solver.reset_derivatives(guard, seg.x1, seg.p)
            if reset is None:
                x_plus, reset_x, reset_p_dp = seg.x1, None, None
            else:
                x_plus, jx, jp = reset
                reset_x, reset_p_dp = jx[:n_rows, :n_rows], jp[:n_rows] @ dp
            rhs_plus = solver.guard_derivatives(x_plus, seg.p_next)[0][:n_rows, 0]
            dx = saltation(dx, dt, rhs_minus[:, 0], rhs_plus, reset_x, reset_p_dp)
        mode = seg.after
    return _make_hop(solver, run, last.x1.copy(), dx)


def _make_hop(solver: HybridSolver, run: HybridRun, end: np.ndarray,
              end_dx: np.ndarray | None) -> _Hop:
    height, height_x = solver.height_derivatives(end, run.segments[-1].p)
    system = solver.system
    return _Hop(run, end, end_dx, section_rows(system), float(height[0, 0]),
                height_x[0].copy(), system.integral_index("electrical_in_J"))


def _period(solver: HybridSolver, model: Model, controller: Controller, start: HybridState,
            max_hop_s: float, field_models: Sequence[tuple[Model, Model, float]] | None,
            hops: int, runs: Sequence[HybridRun] | None = None) -> list[_Hop]:
    """``hops`` hops in a row from an apex (the ``runs`` of an earlier call reused), each
    differentiated (unless ``field_models`` is None) with respect to the first apex's section
    coordinates: the last one's ``s_next`` and ``jac_s`` are those of ``P`` applied ``hops``
    times. The energy integrals run on through the period."""
    period: list[_Hop] = []
    dx = None
    for i in range(hops):
        hop = _hop(solver, model, controller, start, max_hop_s, field_models,
                   runs[i] if runs else None, dx)
        period.append(hop)
        start, dx = hop.run.final, hop.end_dx
    return period


class NoFlight(Exception):
    """The foot did not leave the ground (or no apex came) where a hop was expected."""


def last_apex_state(solver: HybridSolver, model: Model, controller: Controller,
                    duration: float) -> HybridState:
    """The hybrid state at the last foot apex of a short simulation from the initial state
    (``NoFlight`` if there is none)."""
    start = solver.initial_state(model, controller, start_state(model))
    run = solver.run(model, controller, start, duration, output_interval_s=duration)
    apexes = apex_segments(solver, run)
    if not apexes:
        raise NoFlight(f"the foot never left the ground in {duration:g} s")
    return apexes[-1].after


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
        state = HybridState(section.state(s, state.x), state.contacts, False,
                            state.branch)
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
            # the next period starts in the discrete state this one ended in
            final = period[-1].run.final
            state = HybridState(state.x, final.contacts, False, final.branch)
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
        Voltage law; :class:`~leap_opt.controllers.BangBang` by default.
    start : HybridState, optional
        An apex state to start Newton from (e.g. a neighbouring design's orbit); by default
        the last apex of a ``warm_start_s`` simulation from the model's initial state.
    integration : Integration, optional
        Engine and tolerances, for the hops and the fallback simulation alike. Unset
        tolerances are :data:`~leap_opt.integration.PRECISE_TOLERANCES` for the hops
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
                     period_s=np.nan, stance_time_s=np.nan, electrical_energy_per_hop_J=np.nan,
                     copper_loss_per_hop_J=np.nan,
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
    # ground (a ground bounce is no hop: leap_opt.steady), heights averaged over those
    heights = np.array([hop.height_m for hop in period])
    cleared = is_hop(heights, model.min_hop_clearance_m)
    flights = int(cleared.sum()) or np.nan  # no hop at all: per-hop values NaN, height 0
    return Orbit(
        status=status, apex_height_m=float(heights[cleared].mean()) if cleared.any() else 0.0,
        period_s=float(sum(hop.run.t_end for hop in period)),
        stance_time_s=float(sum(_stance_time_s(hop.run) for hop in period) / flights),
        electrical_energy_per_hop_J=float(last.end[last.electrical_row] / flights),
        copper_loss_per_hop_J=float(
            last.end[solver.system.integral_index("copper_loss_J")] / flights),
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
