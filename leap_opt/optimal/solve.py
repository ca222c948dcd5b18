"""Solving an optimal hop from the bang-bang orbit's hop, and replaying the profile open loop
in the full hybrid simulator."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..analysis.orbit import NoFlight, Orbit, last_apex_state, periodic_orbit
from ..control.controllers import BangBang
from ..core.hopper import hopper_of, shape_of
from ..core.hybrid import HybridRun, apex_segments
from ..engines.integration import PRECISE_TOLERANCES, Integration, prepared
from ..errors import InputError
from ..hoppers.leap.model import Model
from ..schema import to_dict
from ..analysis.simulation import solver_for_model
from ..status import Status
from .problem import OptimalHopProblem
from .result import OptimalHop, Replay, with_design
from .transcription import Transcription


def _bang_bang_hop(model: Model, integration: Integration) -> tuple[Orbit, HybridRun]:
    """The bang-bang orbit and one hop of it from its apex (the initial guess)."""
    orbit = periodic_orbit(model, gradient_fields=(), integration=integration)
    solver = solver_for_model(model, BangBang(), integration.with_tolerances(PRECISE_TOLERANCES))
    start = orbit.start
    if start is None:  # no stable orbit: a hop from the last apex of a short simulation
        try:
            start = last_apex_state(solver, model, BangBang(), 3.0)
        except NoFlight as exc:
            raise InputError("<model>", "model", f"no hop to start the optimisation from: "
                             f"{exc}") from None
    run = solver.run(model, BangBang(), start, 3.0, output_interval_s=1e-4, stop_at_apex=True)
    return orbit, run


#: IPOPT's return statuses with a status of their own (any other: not converged).
_STATUS = {"Solve_Succeeded": Status.OPTIMAL, "Solved_To_Acceptable_Level": Status.ACCEPTABLE,
           "Infeasible_Problem_Detected": Status.INFEASIBLE}


def require_transcription(model: Model, hint: str = "") -> None:
    """Refuse a model of a kind of hopper without a plan of an optimal hop (its
    ``optimal_hop``, :mod:`leap_opt.core.hop_plan`: the phases to shoot and the closed-form
    pieces, which the declaration alone does not give).

    Raises
    ------
    InputError
        Naming the model's file and its ``hopper`` key, followed by ``hint``.
    """
    kind = hopper_of(model)
    if kind.optimal_hop is None:
        raise InputError(getattr(model, "source", "") or "the model", "hopper",
                         f"the {kind.name} has no plan of an optimal hop (its phases and their "
                         f"conditions, leap_opt.core.hop_plan){hint}")


def optimal_hop(model: Model, problem: OptimalHopProblem | None = None, *,
                design: Sequence[Any] = (), replay_hops: int | None = None,
                start: OptimalHop | None = None) -> OptimalHop:
    """Solve for the optimal voltage profile of a steady hop and replay it in the simulator.

    Parameters
    ----------
    model : Model
        The hopper.
    problem : OptimalHopProblem, optional
        Objective, intervals, integrator and limits; the shipped defaults when omitted.
    design : sequence of DesignVariable
        Model fields to optimise together with the profile (a joint co-design), each within its
        bounds; they must be among the plan's ``designable`` fields
        (:class:`~leap_opt.core.hop_plan.HopPlan`).
    replay_hops : int, optional
        Hops of the open-loop replay (:func:`replay`); ``problem.replay_hops`` by default, 0 for
        none.
    start : OptimalHop, optional
        A solution of a problem of the same shape (a neighbouring model, say) to start IPOPT
        from, multipliers included; by default IPOPT starts from the bang-bang orbit's hop.
        The bang-bang orbit is solved either way, for the comparison.

    Returns
    -------
    OptimalHop
        With the bang-bang orbit it started from and, if the solve succeeded, the replay.

    Raises
    ------
    InputError
        If ``model``'s kind has no plan of an optimal hop (:func:`require_transcription`), or
        a design field is none of the plan's ``designable`` ones.
    """
    require_transcription(model)
    problem = problem or OptimalHopProblem(name="optimal hop")
    designable = hopper_of(model).optimal_hop.designable
    for i, variable in enumerate(design):
        if variable.path not in designable:
            raise InputError("<design>", f"design[{i}].path",
                             f"{variable.path} cannot be designed with the optimal controller "
                             f"(choose from {', '.join(designable)})")
    started = time.perf_counter()
    simulator = prepared(problem.simulator, PRECISE_TOLERANCES, shape_of(model), BangBang)
    orbit, run = _bang_bang_hop(model, simulator)
    required = problem.required_height_m or orbit.apex_height_m
    nlp = Transcription(model, problem, required, design)
    nlp.guess(run)
    warm = start is not None and start.warm_start is not None
    if warm:
        nlp.start_from(start.warm_start)
    build_time = time.perf_counter() - started
    # from the bang-bang hop (95 stance intervals), mu = 1e-3 took 18 iterations (1e-4: 40); from
    # a solution, less
    values = nlp.solve(mu_init=1e-6 if warm else 1e-3)
    status = _STATUS.get(values["return_status"], Status.NOT_CONVERGED)
    limited = any(v is not None for v in to_dict(problem.limits).values())
    message = {Status.OPTIMAL: "IPOPT converged",
               Status.ACCEPTABLE: "IPOPT converged to its acceptable tolerances",
               Status.INFEASIBLE: f"no hop reaches {1000 * required:.2f} mm"
               + (" with these limits" if limited else "")
               }.get(status, f"IPOPT stopped: {values['return_status']}")
    if values["return_status"] == "Maximum_Iterations_Exceeded":
        message = (f"IPOPT stopped at its limit of {problem.max_iterations} iterations: raise it "
                   "(--max-iterations, or max_iterations in the problem file)")
    hop = OptimalHop(
        status=status, objective=problem.objective, height_m=values["height_m"],
        energy_per_hop_J=values["energy"], copper_loss_per_hop_J=values["copper"],
        period_s=values["period"], phases=values["phases"], durations_s=values["durations"],
        design=values["design"],
        solver={"return_status": values["return_status"], "iterations": values["iterations"],
                "wall_time_s": values["wall_time_s"], "build_time_s": build_time,
                "integrator": problem.integrator, "substeps": problem.substeps,
                "intervals": to_dict(problem.intervals)},
        message=message, simulator=simulator, bang_bang=orbit, bang_bang_hop=run,
        warm_start=values["warm_start"], problem=problem, model=model)
    hops = problem.replay_hops if replay_hops is None else replay_hops
    if hop.success and hops > 0:
        played = replay(with_design(model, hop.design), hop, hops, simulator)
        hop = dataclasses.replace(hop, replay=played)
    return hop


def replay(model: Model, hop: OptimalHop, hops: int = 10,
           integration: Integration | None = None) -> Replay:
    """Play ``hop``'s profile open loop in the full hybrid simulator from its periodic apex
    (``integration``'s unset tolerances: :data:`~leap_opt.engines.integration.PRECISE_TOLERANCES`).

    See :class:`~leap_opt.optimal.result.Replay` for how drift (an unstable open-loop orbit) is
    told and reported.
    """
    controller = hop.controller()
    settings = (integration or Integration()).with_tolerances(PRECISE_TOLERANCES)
    solver = solver_for_model(model, controller, settings)
    plan = hopper_of(model).optimal_hop
    start = solver.initial_state(model, controller, plan.apex_state(model, hop.height_m))
    run = solver.run(model, controller, start, hops * hop.period_s * 1.5 + 0.5,
                     output_interval_s=2e-4)
    apexes = np.array([e.value for e in run.events if e.kind == "apex"][:hops])
    first_apex = next(iter(apex_segments(solver, run)), None)
    supplied = solver.system.integral_index(plan.supplied)
    energy = float(first_apex.x1[supplied]) if first_apex else math.nan
    steady = apexes.size == hops and np.all(np.abs(apexes - hop.height_m) <= 0.02 * hop.height_m)
    if steady:
        return Replay(mode="open loop", height_m=float(apexes[hops // 2:].mean()),
                      energy_per_hop_J=energy, apex_heights_m=apexes, run=run)
    return Replay(mode="one hop", height_m=float(apexes[0]) if apexes.size else 0.0,
                  energy_per_hop_J=energy, apex_heights_m=apexes, run=run)
