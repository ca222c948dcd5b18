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

Every bang-bang evaluation is a periodic orbit (:func:`leap_opt.orbit.periodic_orbit`) of
one hop or, where soft springs alternate a high and a low hop, of two, warm-started from the
nearest design already solved. A design with no stable orbit of either (an unstable one, or
none converged) is scored with its long-simulation average, as the orbit solver reports it.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, overload

import numpy as np
from scipy.optimize import brentq, minimize, minimize_scalar

from .controllers import BangBang, Controller
from .errors import InputError, LeapOptError
from .integration import PRECISE_TOLERANCES, Integration, prepared
from .io import RunFolder, chosen_frame, shipped_file
from .dynamics import model_shape
from .model import (DAMPING_FIELDS, Model, check_number_field, field_value, split_unit,
                    with_fields)
from .ocp import DESIGNABLE_FIELDS, OptimalHopProblem, optimal_hop
from .orbit import ORBIT_OUTCOMES, Orbit, periodic_orbit
from .schema import Config, ProblemFile, check, read_config
from .pool import default_workers, run_tasks
from .registry import CODESIGN_LAWS
from .status import Status, status_text

if TYPE_CHECKING:  # pandas is imported where it is used
    import pandas as pd

OBJECTIVES = ("height", "energy")
#: Voltage laws a co-design can use (:data:`~leap_opt.registry.CODESIGN_LAWS`): the paper's
#: bang-bang law, or the optimal voltage profile (the design variables then join the
#: optimal-control problem, :mod:`leap_opt.ocp`).
CONTROLLERS = tuple(CODESIGN_LAWS)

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
class CodesignProblem(ProblemFile):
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
        check_number_field(variable.path, source, f"{where}.path")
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
                start_jacobian=orbit.return_map_jacobian if orbit else None,
                # soft springs hop in period 2: the neighbour's period first, as the sweep
                periods=(2, 1) if orbit and orbit.hops == 2 else (1, 2))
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
    status : Status
        ``optimal``; ``infeasible`` (energy objective: the height cannot be reached; the
        message says the highest one); ``not converged`` (the message is the optimiser's);
        ``not a stable orbit`` (the optimum's hop is no stable orbit of one hop or two: its
        height is the simulation average; the message says whether the orbit was unstable or
        did not converge, :data:`~leap_opt.orbit.ORBIT_OUTCOMES`); or ``failed`` (the message
        says why).
    message : str
        For people: what the status means here (for the joint design also its replay).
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
    points : list of (values, height, status)
        Every evaluated design: its values, height, and its orbit's status (``stable``, else
        the height is a simulation average: ``unstable``, ``not converged`` or ``no
        flight``).
    """

    damping_ratio: float
    controller: str
    design: dict[str, float]
    height_m: float
    energy_per_hop_J: float
    status: Status
    message: str
    gradient: dict[str, float]
    curvature: float
    slopes: tuple[float, float]
    flat_range: tuple[float, float]
    evaluations: int
    wall_time_s: float
    points: list[tuple[tuple[float, ...], float, bool]]

    def __repr__(self) -> str:
        design = ", ".join(f"{path}={value:.6g}" for path, value in self.design.items())
        return (f"CodesignResult(damping_ratio={self.damping_ratio:g}, {self.controller}, "
                f"{design}, height {1000 * self.height_m:.2f} mm, {self.status}, "
                f"{self.evaluations} evaluations)")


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
        status, message = hop.status, hop.message
        if hop.replay is not None:
            message += f"; replay {1000 * hop.replay.height_m:.2f} mm ({hop.replay.mode})"
        design, height, energy = hop.design, hop.height_m, hop.energy_per_hop_J
        iterations = hop.solver["iterations"]
    except LeapOptError as exc:
        status, message = Status.FAILED, str(exc)
        design, height, energy, iterations = bang_bang.design, np.nan, np.nan, 0
    optimal = CodesignResult(
        damping_ratio=ratio, controller="optimal", design=design, height_m=height,
        energy_per_hop_J=energy, status=status, message=message, gradient={},
        curvature=np.nan, slopes=(np.nan, np.nan), flat_range=(np.nan, np.nan),
        evaluations=iterations, wall_time_s=time.perf_counter() - started, points=[])
    return [bang_bang, optimal]


@dataclass(frozen=True, repr=False)
class Codesign(Sequence[CodesignResult]):
    """A co-design's results, one :class:`CodesignResult` per damping ratio (two with the
    ``optimal`` controller: the bang-bang design, then the joint one); a sequence of them,
    with the tables, summaries and files of ``leap-opt codesign``.

    Attributes
    ----------
    problem : CodesignProblem
        What was designed.
    model : Model
        The model designed on (its damping set by each result's ratio).
    results : list of CodesignResult
        In the order of the problem's damping ratios.
    integration : Integration
        How the orbits integrated (engine and tolerances resolved).
    wall_time_s : float
        Wall time of the whole co-design [s].
    """

    problem: CodesignProblem
    model: Model
    results: list[CodesignResult]
    integration: Integration
    wall_time_s: float

    @overload
    def __getitem__(self, index: int) -> CodesignResult: ...
    @overload
    def __getitem__(self, index: slice) -> list[CodesignResult]: ...
    def __getitem__(self, index: int | slice) -> CodesignResult | list[CodesignResult]:
        return self.results[index]

    def __len__(self) -> int:
        return len(self.results)

    @property
    def paths(self) -> list[str]:
        """The design variables' model paths."""
        return [v.path for v in self.problem.design]

    @property
    def failures(self) -> list[CodesignResult]:
        """The results without a design (``infeasible`` or ``failed``)."""
        return [r for r in self.results if not r.status.has_result]

    def rows(self) -> dict[str, list[Any]]:
        """Columns of ``codesign.csv``, one row per result: damping ratio, law, the design by
        path, height [m], energy per hop [J], status and message, work, the height's gradient
        by path, curvature, one-sided slopes and the range within 5 % of the optimum.

        Every name carries its unit: for ``spring.stiffness_N_m`` the gradient is
        ``dheight_d_spring.stiffness_m_per_N_m``, the curvature (in the first variable)
        ``curvature_m_per_N_m_squared``, the slopes ``left_slope_m_per_N_m`` and
        ``right_slope_m_per_N_m``, the range ``flat_min_spring.stiffness_N_m`` and
        ``flat_max_spring.stiffness_N_m``; a variable without a unit leaves ``_per_...`` out.
        """
        results, paths = self.results, self.paths

        def per(path: str, power: str = "") -> str:  # height [m] per unit of the variable
            unit = split_unit(path)[1]
            return f"_m_per_{unit}{power}" if unit else "_m"

        first = paths[0]
        columns: dict[str, list[Any]] = {"damping_ratio": [r.damping_ratio for r in results],
                                         "controller": [r.controller for r in results]}
        columns.update({p: [r.design[p] for r in results] for p in paths})
        for name in ("height_m", "energy_per_hop_J", "status", "message", "evaluations",
                     "wall_time_s"):
            columns[name] = [getattr(r, name) for r in results]
        columns.update({f"dheight_d_{split_unit(p)[0]}{per(p)}":
                        [r.gradient.get(p, math.nan) for r in results] for p in paths})
        columns.update({
            f"curvature{per(first, '_squared')}": [r.curvature for r in results],
            f"left_slope{per(first)}": [r.slopes[0] for r in results],
            f"right_slope{per(first)}": [r.slopes[1] for r in results],
            f"flat_min_{first}": [r.flat_range[0] for r in results],
            f"flat_max_{first}": [r.flat_range[1] for r in results]})
        return columns

    def point_rows(self) -> dict[str, list[Any]]:
        """Columns of ``codesign_points.csv``, one row per evaluated design: damping ratio,
        the design by path, height [m] and its orbit's outcome (``stable orbit``, ``unstable
        orbit``, ``orbit not converged``, ``no flight``: :data:`~leap_opt.orbit.ORBIT_OUTCOMES`;
        all but the first a simulation average)."""
        points = [(r.damping_ratio, *point) for r in self.results for point in r.points]
        return {"damping_ratio": [z for z, _, _, _ in points],
                **{p: [v[i] for _, v, _, _ in points] for i, p in enumerate(self.paths)},
                "height_m": [h for _, _, h, _ in points],
                "orbit": [ORBIT_OUTCOMES[status] for _, _, _, status in points]}

    def to_pandas(self, table: str = "results") -> pd.DataFrame:
        """A table as a DataFrame: ``results`` (:meth:`rows`) or ``points``
        (:meth:`point_rows`, every design evaluated)."""
        tables = {"results": self.rows, "points": self.point_rows}
        return chosen_frame(tables, table)

    def summary(self) -> dict[str, Any]:
        """What ``codesign --json`` prints: every result and the wall time."""
        return {"results": [{
            "damping_ratio": r.damping_ratio, "controller": r.controller, "design": r.design,
            "height_m": r.height_m, "energy_per_hop_J": r.energy_per_hop_J, "status": r.status,
            "message": r.message, "evaluations": r.evaluations, "wall_time_s": r.wall_time_s,
            "gradient": r.gradient, "curvature": r.curvature, "slopes": r.slopes,
            "flat_range": r.flat_range} for r in self.results],
            "wall_time_s": self.wall_time_s}

    def report(self) -> str:
        """The human summary ``codesign`` prints: one line per result, each design variable
        to its tolerance, heights in mm."""
        from .plots import field_value_text
        problem, paths = self.problem, self.paths
        laws = ("bang-bang and optimal (joint) laws" if problem.controller == "optimal"
                else f"{problem.controller} law")
        tolerance = {v.path: v.tolerance for v in problem.design}

        def text(path: str, value: float) -> str:
            return field_value_text(path, value, tolerance=tolerance[path], plain=True)

        width = max(16, *(len(p) for p in paths))
        lines = [f"{problem.name}: {self.model.label}, objective {problem.objective}, {laws}, "
                 f"{len(problem.damping_ratios)} damping ratios in {self.wall_time_s:.1f} s",
                 "  damping  law        " + "  ".join(f"{p:>{width}}" for p in paths)
                 + "  height [mm]      within 5 % of best   evals  status"]
        for r in self.results:
            values = "  ".join(f"{text(p, r.design[p]):>{width}}" for p in paths)
            flat = (f"{text(paths[0], r.flat_range[0])} .. {text(paths[0], r.flat_range[1])}"
                    if all(map(math.isfinite, r.flat_range)) else "")
            lines.append(f"  {r.damping_ratio:7.2f}  {r.controller:9}  {values}  "
                         f"{1000 * r.height_m:11.2f}  {flat:>22}  {r.evaluations:6d}  "
                         f"{status_text(r.status, r.message)}")
        return "\n".join(lines)

    def write(self, folder: RunFolder) -> None:
        """``codesign.csv``, ``codesign_points.csv`` and ``codesign.png`` into a run
        folder."""
        from .plots import plot_codesign
        folder.write_csv("codesign.csv", self.rows())
        folder.write_csv("codesign_points.csv", self.point_rows())
        plot_codesign(self, folder.file("codesign.png"))

    def __repr__(self) -> str:
        return (f"Codesign({self.problem.name!r}, {len(self)} results, "
                f"{len(self.failures)} without a design, {self.wall_time_s:.1f} s)")


def run_codesign(problem: CodesignProblem, model: Model, *,
                 workers: int | None = None) -> Codesign:
    """Solve the co-design for every damping ratio of ``problem`` (in parallel processes,
    :mod:`leap_opt.pool`: Ctrl-C raises :class:`~leap_opt.errors.Interrupted`).

    With the ``optimal`` controller every damping ratio gives two results: the bang-bang
    design and the joint design with the optimal voltage profile, for comparison.

    Returns
    -------
    Codesign
        The results, a sequence of :class:`CodesignResult` in the problem's order.
    """
    started = time.perf_counter()
    solve = optimal_design_for_ratio if problem.controller == "optimal" else design_for_ratio
    workers = min(workers or default_workers(), len(problem.damping_ratios))
    # built here, once, rather than in every worker
    integration = prepared(problem.integrator, PRECISE_TOLERANCES,
                           model_shape(model, [v.path for v in problem.design]), BangBang)
    results = run_tasks(solve, [(problem, model, z) for z in problem.damping_ratios],
                        workers=workers)
    if problem.controller == "optimal":
        results = [r for pair in results for r in pair]
    return Codesign(problem=problem, model=model, results=results, integration=integration,
                    wall_time_s=time.perf_counter() - started)
