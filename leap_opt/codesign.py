"""Co-design: the model parameters (the spring first of all) that give the best steady hop.

A co-design problem file (``problems/codesign.yaml``) names design variables by their model path
(``spring.stiffness_N_m``, ``controller.flight_threshold_m``, ``coil.max_voltage_V``, ...) with
bounds, the damping ratios to design for, and the objective:

* ``height``: maximise the steady apex height (ground clearance). One variable: a coarse bracket
  over its bounds (guarding against local optima), then Brent's bounded method to
  ``tolerance``. Several: that, for the first variable, then L-BFGS-B on all of them with the
  exact gradient of the periodic orbit (implicit function theorem on its fixed point), polished
  by Brent along each variable in turn (the heights have kinks that stop gradient methods).
* ``energy``: minimise the electrical energy per hop while the apex height stays at least
  ``required_height_m``: along the first variable, the feasible intervals of the bracket (their
  ends by root finding) and the least energy on each; with several variables, SLSQP with exact
  gradients from there. "infeasible", with the highest reachable height, if no design reaches
  it.

With ``controller: optimal`` the bang-bang design of each damping ratio is followed by a joint
design: the design variables become decision variables of the optimal-control problem of
:mod:`leap_opt.ocp`, solved from the bang-bang optimum, and both results are reported.

Every bang-bang evaluation is a periodic orbit (:func:`leap_opt.orbit.periodic_orbit`),
warm-started from the nearest design already solved. A design whose hop is not a stable
period-1 orbit is scored with its long-simulation average, as the orbit solver reports it.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import brentq, minimize, minimize_scalar

from .controllers import BangBang, Controller
from .errors import InputError, LeapOptError
from .integration import PRECISE_TOLERANCES, Integration, prepared
from .io import shipped_file
from .model import DAMPING_FIELDS, Model, field_value, with_fields
from .ocp import DESIGNABLE_FIELDS, OptimalHopProblem, optimal_hop
from .orbit import Orbit, periodic_orbit
from .schema import Config, check, field_type, read_config
from .pool import default_workers, run_tasks

OBJECTIVES = ("height", "energy")
#: Voltage laws a co-design can use: the paper's bang-bang law, or the optimal voltage profile
#: (the design variables then join the optimal-control problem, :mod:`leap_opt.ocp`).
CONTROLLERS = ("bang-bang", "optimal")

#: The shipped default problem: the spring stiffness for 0, 5 and 10 % damping.
DEFAULT_PROBLEM = shipped_file("problems", "codesign.yaml")


@dataclass(frozen=True)
class DesignVariable(Config):
    """A model field to design, by its dotted path, within ``[min, max]``; the optimum is
    located to ``tolerance`` (same unit as the field)."""

    path: str
    min: float
    max: float
    tolerance: float = field(metadata=check(gt=0))

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.max > self.min:
            raise ValueError(f"max: must be > min ({self.min:g}), got {self.max:g}")


@dataclass(frozen=True)
class CodesignProblem(Config):
    """Design variables, damping ratios and objective of a co-design (see the module docstring).

    ``integrator`` says how the orbits integrate (unset tolerances:
    :data:`~leap_opt.integration.PRECISE_TOLERANCES`). ``model`` is a model file path relative
    to the problem file; ``--model`` overrides it.
    """

    name: str
    design: tuple[DesignVariable, ...] = field(metadata=check(min_len=1))
    damping_ratios: tuple[float, ...] = field(metadata=check(ge=0, min_len=1))
    objective: str = field(default="height", metadata=check(choices=OBJECTIVES))
    required_height_m: float | None = field(default=None, metadata=check(gt=0))
    controller: str = field(default="bang-bang", metadata=check(choices=CONTROLLERS))
    bracket_points: int = field(default=15, metadata=check(ge=3))
    integrator: Integration = field(default_factory=Integration)
    model: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.objective == "energy" and self.required_height_m is None:
            raise ValueError("required_height_m: the energy objective needs a required height")
        if self.integrator.method != "cvodes":
            raise ValueError("integrator.method: periodic orbits integrate with cvodes (forward "
                             f"sensitivities), not {self.integrator.method}")
        paths = [v.path for v in self.design]
        twice = sorted({p for p in paths if paths.count(p) > 1})
        if twice:
            raise ValueError(f"design: {', '.join(twice)} appears twice")


def load_codesign_problem(path: str | Path | None = None) -> tuple[CodesignProblem, Path]:
    """Read and validate a co-design problem file (the shipped one by default)."""
    return read_config(CodesignProblem, path, DEFAULT_PROBLEM)


def check_design(problem: CodesignProblem, model: Model, source: str) -> None:
    """Every design path names a number field of the model, and both bounds give a valid
    model; ``InputError`` naming ``source`` and the design entry otherwise."""
    for i, variable in enumerate(problem.design):
        where = f"design[{i}]"
        if variable.path in DAMPING_FIELDS:
            raise InputError(source, f"{where}.path", "the damping is set by damping_ratios")
        try:
            kind = field_type(Model, variable.path, source)
        except InputError as exc:
            raise InputError(source, f"{where}.path", f"{variable.path}: {exc.message}") from None
        if kind is not float:
            raise InputError(source, f"{where}.path", f"{variable.path} is not a number field")
        if problem.controller == "optimal" and variable.path not in DESIGNABLE_FIELDS:
            raise InputError(source, f"{where}.path", f"{variable.path} does not enter the "
                             f"optimal-control problem (it designs {', '.join(DESIGNABLE_FIELDS)})")
        for bound in ("min", "max"):
            try:
                with_fields(model, {variable.path: getattr(variable, bound)})
            except InputError as exc:
                raise InputError(source, f"{where}.{bound}",
                                 f"outside the valid range ({exc.field}: {exc.message})") from None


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
                start_jacobian=orbit.return_map_jacobian if orbit else None)
        return self.seen[key]

    def height(self, values: np.ndarray) -> float:
        return self(values).apex_height_m


@dataclass(frozen=True)
class CodesignResult:
    """The best design for one damping ratio, with how it was found and how flat it is.

    Attributes
    ----------
    design : dict of str to float
        The optimum, by model path.
    height_m, energy_per_hop_J : float
        Steady apex height [m] and electrical energy per hop [J] there.
    status : str
        ``optimal``; ``infeasible: ...`` (energy objective: the height cannot be reached; says
        the highest one); ``not converged: ...`` (the optimiser's own message); ``not a stable
        orbit`` (the optimum's hop is not period-1: its height is the simulation average); or
        ``failed: ...``.
    gradient : dict of str to float
        d(height)/d(variable) at the optimum [m per unit].
    curvature : float
        Second difference of the height in the first variable at the optimum [m per unit^2],
        over five tolerances; with ``slopes`` (left and right difference quotients) it tells a
        smooth peak from a kink. NaN at a bound.
    flat_range : tuple of float
        The range of the first variable, others held, where the height is within 5 % of the
        optimum's.
    evaluations : int
        Orbits solved.
    points : list of (values, height, stable)
        Every evaluated design: its values, height, and whether it is a stable orbit (else the
        height is a simulation average).
    """

    damping_ratio: float
    controller: str
    design: dict[str, float]
    height_m: float
    energy_per_hop_J: float
    status: str
    gradient: dict[str, float]
    curvature: float
    slopes: tuple[float, float]
    flat_range: tuple[float, float]
    evaluations: int
    wall_time_s: float
    points: list[tuple[tuple[float, ...], float, bool]]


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
    """Solve the co-design for one damping ratio with the bang-bang law (see the module
    docstring)."""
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
            x, status = _highest(evaluate, problem, first, fixed, grid, heights)
        else:
            x, status = _least_energy(evaluate, problem, first, fixed, grid, heights)
        best = evaluate(x)
        if status == "optimal" and not best.stable:
            status = "not a stable orbit"
        fixed = dict(zip(fixed, map(float, x[1:])))  # along the first variable, at the optimum
        if not status.startswith("infeasible"):
            curvature, slopes = _local_shape(height_1d, float(x[0]), best.apex_height_m, first)
            flat = _flat_range(height_1d, float(x[0]), best.apex_height_m, grid, first)
    except (LeapOptError, np.linalg.LinAlgError, ValueError) as exc:
        status = f"failed: {exc}"
    points = sorted((k, o.apex_height_m, o.stable) for k, o in evaluate.seen.items())
    return CodesignResult(
        ratio, problem.controller, dict(zip(paths, map(float, x))),
        best.apex_height_m if best else np.nan,
        best.electrical_energy_per_hop_J if best else np.nan, status,
        best.height_gradient if best else {}, curvature, slopes, flat, len(evaluate.seen),
        time.perf_counter() - started, points)


def _highest(evaluate: _Evaluator, problem: CodesignProblem, first: DesignVariable,
             fixed: dict[str, float], grid: np.ndarray,
             heights: list[float]) -> tuple[np.ndarray, str]:
    """Brent on the bracket around the best grid point, then (several variables) L-BFGS-B."""
    i = int(np.argmax(heights))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    found = minimize_scalar(lambda x: -evaluate.height(np.array([x, *fixed.values()])),
                            bounds=(lo, hi), method="bounded", options={"xatol": first.tolerance})
    x = np.array([found.x, *fixed.values()])
    status = "optimal" if found.success else f"not converged: {found.message}"
    if problem.design[1:] and found.success:  # all variables at once, from there
        paths = [v.path for v in problem.design]
        x, _ = _descend(evaluate, problem, x, lambda o: -o.apex_height_m,
                        lambda o: [-o.height_gradient.get(p, 0.0) for p in paths])
        x, status = _polish(evaluate, problem, x)
    return x, status


def _polish(evaluate: _Evaluator, problem: CodesignProblem, x: np.ndarray,
            sweeps: int = 3) -> tuple[np.ndarray, str]:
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
            return x, "optimal"
    return x, f"not converged: still moving after {sweeps} coordinate sweeps"


def _least_energy(evaluate: _Evaluator, problem: CodesignProblem, first: DesignVariable,
                  fixed: dict[str, float], grid: np.ndarray,
                  heights: list[float]) -> tuple[np.ndarray, str]:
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
        x, _ = _highest(evaluate, dataclasses.replace(problem, design=(first,)), first, fixed,
                        grid, heights)
        return x, (f"infeasible: the highest steady hop is {evaluate.height(x):.4g} m, at "
                   f"{first.path} = {x[0]:.6g}")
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
    return x, "optimal"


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
    status = "optimal" if found.success else f"not converged: {found.message}"
    # L-BFGS-B only accepts descent steps, but keep the start if the orbit disagrees
    return (candidate, status) if cost(evaluate(candidate)) <= cost(evaluate(x0)) else \
        (x0, status)


def _constrained(evaluate: _Evaluator, problem: CodesignProblem,
                 x0: np.ndarray) -> tuple[np.ndarray, str]:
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
    status = "optimal" if found.success else f"not converged: {found.message}"
    better = (evaluate(candidate).apex_height_m >= required * (1 - 1e-6)
              and energy((candidate - lo) / span) <= energy((x0 - lo) / span))
    return (candidate, status) if better else (x0, status)


def optimal_design_for_ratio(problem: CodesignProblem, model: Model,
                             ratio: float) -> list[CodesignResult]:
    """The bang-bang co-design of one damping ratio, then the joint design of the model fields
    and the optimal voltage profile (one optimal-control problem with the design variables as
    decision variables, started from the bang-bang optimum). Returns both results."""
    bang_bang = design_for_ratio(dataclasses.replace(problem, controller="bang-bang"), model,
                                 ratio)
    started = time.perf_counter()
    base = with_fields(model.with_spring(model.spring.stiffness_N_m, ratio), bang_bang.design)
    ocp_problem = OptimalHopProblem(name=problem.name, objective=problem.objective,
                                    required_height_m=problem.required_height_m,
                                    simulator=problem.integrator)
    try:
        hop = optimal_hop(base, ocp_problem, design=problem.design, replay_hops=3)
        status = hop.status
        if hop.replay is not None:
            status += f"; replay {1000 * hop.replay.height_m:.2f} mm ({hop.replay.mode})"
        design, height, energy = hop.design, hop.height_m, hop.energy_per_hop_J
        iterations = hop.solver["iterations"]
    except LeapOptError as exc:
        status, design, height, energy, iterations = f"failed: {exc}", bang_bang.design, \
            np.nan, np.nan, 0
    if status.startswith("infeasible"):
        status = f"infeasible: {hop.message}"
    optimal = CodesignResult(ratio, "optimal", design, height, energy, status, {}, np.nan,
                             (np.nan, np.nan), (np.nan, np.nan), iterations,
                             time.perf_counter() - started, [])
    return [bang_bang, optimal]


def run_codesign(problem: CodesignProblem, model: Model, *,
                 workers: int | None = None) -> list[CodesignResult]:
    """Solve the co-design for every damping ratio of ``problem`` (in parallel processes,
    :mod:`leap_opt.pool`: Ctrl-C raises :class:`~leap_opt.errors.Interrupted`).

    With the ``optimal`` controller every damping ratio gives two results: the bang-bang
    design and the joint design with the optimal voltage profile, for comparison.
    """
    solve = optimal_design_for_ratio if problem.controller == "optimal" else design_for_ratio
    workers = min(workers or default_workers(), len(problem.damping_ratios))
    # built here, once, rather than in every worker
    prepared(problem.integrator, PRECISE_TOLERANCES, len(model.coil.force_constant_profile),
             BangBang)
    results = run_tasks(solve, [(problem, model, z) for z in problem.damping_ratios],
                        workers=workers)
    if problem.controller == "optimal":
        return [r for pair in results for r in pair]
    return results
