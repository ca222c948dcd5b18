"""A whole co-design: every damping ratio in parallel processes, and with the optimal law the
joint design of the model fields and the voltage profile."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ...control.controllers import BangBang
from ...core.hopper import shape_of
from ...errors import LeapOptError
from ...engines.integration import PRECISE_TOLERANCES, prepared
from ...hoppers.leap.model import Model, with_fields
from ...optimal import OptimalHopProblem, optimal_hop
from ..pool import default_workers, run_tasks
from ...status import Status
from .problem import CodesignProblem
from .result import Codesign, CodesignResult
from .search import design_for_ratio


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



def run_codesign(problem: CodesignProblem, model: Model, *,
                 workers: int | None = None) -> Codesign:
    """Solve the co-design for every damping ratio of ``problem`` (in parallel processes,
    :mod:`leap_opt.studies.pool`: Ctrl-C raises :class:`~leap_opt.errors.Interrupted`).

    With the ``optimal`` controller every damping ratio gives two results: the bang-bang
    design and the joint design with the optimal voltage profile, for comparison.

    Returns
    -------
    Codesign
        The results, a sequence of :class:`~leap_opt.studies.codesign.result.CodesignResult` in the
        problem's order.
    """
    started = time.perf_counter()
    solve = optimal_design_for_ratio if problem.controller == "optimal" else design_for_ratio
    workers = min(workers or default_workers(), len(problem.damping_ratios))
    # built here, once, rather than in every worker
    integration = prepared(problem.integrator, PRECISE_TOLERANCES,
                           shape_of(model, [v.path for v in problem.design]), BangBang)
    results = run_tasks(solve, [(problem, model, z) for z in problem.damping_ratios],
                        workers=workers)
    if problem.controller == "optimal":
        results = [r for pair in results for r in pair]
    return Codesign(problem=problem, model=model, results=results, integration=integration,
                    wall_time_s=time.perf_counter() - started)
