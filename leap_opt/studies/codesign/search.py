"""The bang-bang co-design of one damping ratio: its orbit evaluations, warm-started and
remembered, and the searches for the highest hop or the least energy."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import brentq, minimize, minimize_scalar

from ...control.controllers import BangBang, Controller
from ...errors import LeapOptError
from ...engines.integration import Integration
from ...hoppers.leap.model import Model, field_value, with_fields
from ...analysis.orbit import Orbit, periodic_orbit
from ...status import Status
from .problem import CodesignProblem, DesignVariable
from .result import CodesignResult


@dataclass
class _Evaluator:
    """Orbit evaluations of one damping ratio's designs, warm-started and remembered."""

    controller: Controller
    model: Model
    paths: tuple[str, ...]
    design: tuple[DesignVariable, ...]
    integration: Integration
    seen: dict[tuple[float, ...], Orbit] = field(default_factory=dict)

    def __call__(self, values: np.ndarray) -> Orbit:
        key = tuple(float(v) for v in values)
        if key not in self.seen:
            stable = [k for k, o in self.seen.items() if o.stable]  # warm starts from these
            spans = np.array([v.max - v.min for v in self.design])
            near = min(stable, key=lambda k: np.abs(np.subtract(k, key) / spans).sum(),
                       default=None)
            orbit = self.seen.get(near)
            self.seen[key] = periodic_orbit(
                with_fields(self.model, dict(zip(self.paths, key))), self.controller,
                gradient_fields=self.paths, integration=self.integration,
                start=orbit.start if orbit else None,
                start_jacobian=orbit.return_map_jacobian if orbit else None,
                # soft springs hop in period 2: the neighbour's period first, as the sweep
                periods=(2, 1) if orbit and orbit.hops == 2 else (1, 2))
        return self.seen[key]

    def height(self, values: np.ndarray) -> float:
        return self(values).apex_height_m


def _bracket(evaluate: _Evaluator, variable: DesignVariable, fixed: dict[str, float],
             points: int) -> tuple[np.ndarray, list[float]]:
    """Heights on a coarse grid of the first variable (the others at ``fixed``)."""
    grid = np.linspace(variable.min, variable.max, points)
    heights = [evaluate.height(np.array([x, *fixed.values()])) for x in grid]
    return grid, heights


def _flat_range(f, x_best: float, h_best: float, grid: np.ndarray,
                variable: DesignVariable) -> tuple[float, float]:
    """Where ``f`` (the height along the first variable) falls to 95 % of ``h_best`` on each
    side of ``x_best``: the first bracket-grid point below that level, then Brent's root."""
    level = 0.95 * h_best
    ends = []
    for side in (-1.0, 1.0):
        near, end = x_best, variable.min if side < 0 else variable.max
        outward = sorted((g for g in grid if side * (g - x_best) > 0),
                         key=lambda g: abs(g - x_best))
        for x in outward:
            if f(x) < level:
                end = brentq(lambda y: f(y) - level, min(near, x), max(near, x),
                             xtol=variable.tolerance)
                break
            near = x
        ends.append(float(end))
    return ends[0], ends[1]


def _local_shape(f, x: float, h: float, variable: DesignVariable) -> tuple[float, tuple]:
    """Second difference and left/right difference quotients of ``f`` at ``x`` over five
    tolerances; NaN on a side that would leave the bounds."""
    delta = 5 * variable.tolerance
    left = (h - f(x - delta)) / delta if x - delta >= variable.min else np.nan
    right = (f(x + delta) - h) / delta if x + delta <= variable.max else np.nan
    return float((right - left) / delta), (float(left), float(right))


def design_for_ratio(problem: CodesignProblem, model: Model, ratio: float) -> CodesignResult:
    """Solve the co-design for one damping ratio with the bang-bang law (see
    :mod:`leap_opt.studies.codesign`)."""
    started = time.perf_counter()
    base = model.with_spring(model.spring.stiffness_N_m, ratio)
    paths = tuple(v.path for v in problem.design)
    evaluate = _Evaluator(BangBang(), base, paths, problem.design, problem.integrator)
    first, rest = problem.design[0], problem.design[1:]
    fixed = {v.path: float(np.clip(field_value(base, v.path), v.min, v.max)) for v in rest}

    def height_1d(x: float) -> float:
        return evaluate.height(np.array([x, *fixed.values()]))

    x = np.array([first.min, *fixed.values()])
    best, curvature, slopes, flat = None, np.nan, (np.nan, np.nan), (np.nan, np.nan)
    try:
        grid, heights = _bracket(evaluate, first, fixed, problem.bracket_points)
        if problem.objective == "height":
            x, status, message = _highest(evaluate, problem, first, fixed, grid, heights)
        else:
            x, status, message = _least_energy(evaluate, problem, first, fixed, grid, heights)
        best = evaluate(x)
        if status == Status.OPTIMAL and not best.stable:
            status, message = Status.NOT_STABLE, f"{best.outcome}: {best.message}"
        fixed = dict(zip(fixed, map(float, x[1:])))  # along the first variable, at the optimum
        if status != Status.INFEASIBLE:
            curvature, slopes = _local_shape(height_1d, float(x[0]), best.apex_height_m, first)
            flat = _flat_range(height_1d, float(x[0]), best.apex_height_m, grid, first)
    except (LeapOptError, np.linalg.LinAlgError, ValueError) as exc:
        status, message = Status.FAILED, str(exc)
    points = sorted((k, o.apex_height_m, o.status) for k, o in evaluate.seen.items())
    return CodesignResult(
        damping_ratio=ratio, controller=problem.controller,
        design=dict(zip(paths, map(float, x))),
        height_m=best.apex_height_m if best else np.nan,
        energy_per_hop_J=best.electrical_energy_per_hop_J if best else np.nan,
        status=status, message=message, gradient=best.height_gradient if best else {},
        curvature=curvature, slopes=slopes, flat_range=flat, evaluations=len(evaluate.seen),
        wall_time_s=time.perf_counter() - started, points=points)


def _highest(evaluate: _Evaluator, problem: CodesignProblem, first: DesignVariable,
             fixed: dict[str, float], grid: np.ndarray,
             heights: list[float]) -> tuple[np.ndarray, Status, str]:
    """Brent on the bracket around the best grid point, then (several variables) L-BFGS-B."""
    i = int(np.argmax(heights))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    found = minimize_scalar(lambda x: -evaluate.height(np.array([x, *fixed.values()])),
                            bounds=(lo, hi), method="bounded", options={"xatol": first.tolerance})
    x = np.array([found.x, *fixed.values()])
    status, message = _outcome(found)
    if problem.design[1:] and found.success:  # all variables at once, from there
        paths = [v.path for v in problem.design]
        x, _, _ = _descend(evaluate, problem, x, lambda o: -o.apex_height_m,
                           lambda o: [-o.height_gradient.get(p, 0.0) for p in paths])
        x, status, message = _polish(evaluate, problem, x)
    return x, status, message


def _outcome(found: Any) -> tuple[Status, str]:
    """The status and message of a scipy optimiser's result."""
    if found.success:
        return Status.OPTIMAL, ""
    return Status.NOT_CONVERGED, str(found.message)


def _polish(evaluate: _Evaluator, problem: CodesignProblem, x: np.ndarray,
            sweeps: int = 3) -> tuple[np.ndarray, Status, str]:
    """Brent along each variable in turn near ``x`` until no variable moves by more than its
    tolerance. The heights have kinks where the hop's event sequence changes, which stop a
    gradient method short of them; a bounded scalar search per variable does not mind."""
    x = np.array(x, dtype=float)
    for _ in range(sweeps):
        moved = False
        for i, v in enumerate(problem.design):
            window = 20 * v.tolerance
            lo, hi = max(v.min, x[i] - window), min(v.max, x[i] + window)

            def cost(value: float, i: int = i) -> float:
                return -evaluate.height(np.concatenate([x[:i], [value], x[i + 1:]]))

            found = minimize_scalar(cost, bounds=(lo, hi), method="bounded",
                                    options={"xatol": v.tolerance})
            if found.fun < cost(x[i]) and abs(found.x - x[i]) > v.tolerance:
                x[i], moved = found.x, True
        if not moved:
            return x, Status.OPTIMAL, ""
    return x, Status.NOT_CONVERGED, f"still moving after {sweeps} coordinate sweeps"


def _least_energy(evaluate: _Evaluator, problem: CodesignProblem, first: DesignVariable,
                  fixed: dict[str, float], grid: np.ndarray,
                  heights: list[float]) -> tuple[np.ndarray, Status, str]:
    """Least energy per hop with the height at least the required one.

    Along the first variable: the feasible intervals from the bracket (their ends located by
    Brent's root finder), the least energy on each (ends and interior minimum by Brent), the
    best of all; then, with several variables, SLSQP from there.
    """
    required = problem.required_height_m
    rest = list(fixed.values())

    def height(x: float) -> float:
        return evaluate.height(np.array([x, *rest]))

    def energy(x: float) -> float:
        return evaluate(np.array([x, *rest])).electrical_energy_per_hop_J

    intervals, begin = [], None
    for j, (x, h) in enumerate(zip(grid, heights)):
        inside = h >= required
        if inside and begin is None:
            begin = grid[0] if j == 0 else brentq(lambda y: height(y) - required, grid[j - 1], x,
                                                 xtol=first.tolerance)
        if not inside and begin is not None:
            intervals.append((begin, brentq(lambda y: height(y) - required, grid[j - 1], x,
                                            xtol=first.tolerance)))
            begin = None
    if begin is not None:
        intervals.append((begin, grid[-1]))
    if not intervals:
        x, _, _ = _highest(evaluate, dataclasses.replace(problem, design=(first,)), first,
                           fixed, grid, heights)
        return x, Status.INFEASIBLE, (f"the highest steady hop is "
                                      f"{1000 * evaluate.height(x):.2f} mm, "
                                      f"at {first.path} = {x[0]:.6g}")
    candidates = []
    for a, b in intervals:
        candidates += [a, b]
        if b - a > first.tolerance:
            found = minimize_scalar(energy, bounds=(a, b), method="bounded",
                                    options={"xatol": first.tolerance})
            candidates.append(float(found.x))
    feasible = [c for c in candidates if height(c) >= required * (1 - 1e-6)]
    x = np.array([min(feasible, key=energy), *rest])
    if problem.design[1:]:
        return _constrained(evaluate, problem, x)
    return x, Status.OPTIMAL, ""


def _scaled(problem: CodesignProblem):
    lo = np.array([v.min for v in problem.design])
    span = np.array([v.max - v.min for v in problem.design])
    return lo, span


def _descend(evaluate: _Evaluator, problem: CodesignProblem, x0: np.ndarray, cost, grad):
    """L-BFGS-B on variables scaled to [0, 1], with the orbit's exact gradient (zero where a
    design has no stable orbit, so the search stops there rather than trusting it)."""
    lo, span = _scaled(problem)

    def fun(u: np.ndarray) -> tuple[float, np.ndarray]:
        orbit = evaluate(lo + u * span)
        return cost(orbit), np.asarray(grad(orbit)) * span

    found = minimize(fun, (x0 - lo) / span, jac=True, method="L-BFGS-B",
                     bounds=[(0.0, 1.0)] * len(span),
                     options={"ftol": 1e-12, "gtol": 1e-10, "maxiter": 50})
    candidate = lo + found.x * span
    # L-BFGS-B only accepts descent steps, but keep the start if the orbit disagrees
    better = cost(evaluate(candidate)) <= cost(evaluate(x0))
    return (candidate if better else x0, *_outcome(found))


def _constrained(evaluate: _Evaluator, problem: CodesignProblem,
                 x0: np.ndarray) -> tuple[np.ndarray, Status, str]:
    """SLSQP: least energy per hop with the apex height at least the required one."""
    lo, span = _scaled(problem)
    paths = [v.path for v in problem.design]
    required = problem.required_height_m

    def energy(u):
        return evaluate(lo + u * span).electrical_energy_per_hop_J

    def energy_grad(u):
        orbit = evaluate(lo + u * span)
        return np.array([orbit.energy_gradient.get(p, 0.0) for p in paths]) * span

    def margin(u):
        return (evaluate(lo + u * span).apex_height_m - required) / required

    def margin_grad(u):
        orbit = evaluate(lo + u * span)
        return np.array([orbit.height_gradient.get(p, 0.0) for p in paths]) * span / required

    found = minimize(energy, (x0 - lo) / span, jac=energy_grad, method="SLSQP",
                     bounds=[(0.0, 1.0)] * len(span),
                     constraints=[{"type": "ineq", "fun": margin, "jac": margin_grad}],
                     options={"ftol": 1e-10, "maxiter": 50})
    candidate = lo + found.x * span
    better = (evaluate(candidate).apex_height_m >= required * (1 - 1e-6)
              and energy((candidate - lo) / span) <= energy((x0 - lo) / span))
    return (candidate if better else x0, *_outcome(found))

