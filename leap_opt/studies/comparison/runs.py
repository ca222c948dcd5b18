"""The comparison's runs: every controller designed, then simulated on the nominal and the
mismatched models, at its sample phases and after a drop, on worker processes; and its rows."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ...control.controllers import BangBang, Controller
from ...core.hopper import shape_of
from ...errors import InfeasibleError, SolverError
from ...engines.integration import SIMULATION_TOLERANCES, Integration, prepared
from ...hoppers.leap.model import Model
from ..pool import run_tasks
from ...control.registry import DesignContext
from ...embedded.rows import COMPARABLE
from ...analysis.simulation import Lift, simulate
from ...status import Status
from ...analysis.steady import is_hop
from .metrics import DropRun, RunMetrics, phase_mean, recovery_hops, run_metrics
from .problem import MISMATCH_FIELDS, ComparisonProblem, mismatch_cases
from .result import Comparison, ControllerComparison


def sample_phases(controller: Controller, phases: int) -> list[Controller]:
    """``controller`` at ``phases`` sample phases, its first sample at equal fractions of
    a sample period (the first at 0: the controller itself); the controller alone if it is not
    sampled (has no ``phase_s``)."""
    if not hasattr(controller, "phase_s") or phases == 1:
        return [controller]
    period = controller.period_s
    return [controller] + [dataclasses.replace(controller, phase_s=k * period / phases)
                           for k in range(1, phases)]


def simulation_count(problem: ComparisonProblem) -> int:
    """The simulations :func:`compare_controllers` runs when every design succeeds: per
    controller the nominal run, one per mismatch and the drop, and ``sample_phases - 1`` more
    nominal runs for each sampled loop (a controller reading ``sample_rate_hz``)."""
    sampled = sum("sample_rate_hz" in COMPARABLE[name].options for name in problem.controllers)
    runs = 2 + 2 * len(MISMATCH_FIELDS)  # nominal, each field low and high, the drop
    return runs * len(problem.controllers) + (problem.sample_phases - 1) * sampled



def _simulate_case(model: Model, controller: Controller, integration: Integration,
                   problem: ComparisonProblem,
                   drop_from_m: float | None = None) -> RunMetrics | DropRun | str:
    """One run's metrics; with ``drop_from_m`` [m], a run twice as long with the drop after the
    first half and what followed it; the reason (a string) if the run failed."""
    lift = None if drop_from_m is None else Lift(problem.duration_s, drop_from_m)
    try:
        result = simulate(model, controller, duration=problem.duration_s * (1 if lift is None
                                                                             else 2),
                          integration=integration, output_interval_s=1e-4, lift=lift)
    except Exception as exc:  # a failed run is recorded, the comparison goes on
        return str(exc)
    if lift is None:
        return run_metrics(result, controller)
    lifted = next((e.time_s for e in result.events if e.kind == "lift"), None)
    if lifted is None:
        return "no apex after the steady part of the run to drop from"
    # the hops after the drop: ground bounces count as no hop (leap_opt.analysis.steady)
    after = (result.apex_times_s > lifted) & is_hop(result.apex_heights_m,
                                                     model.min_hop_clearance_m)
    heights = result.apex_heights_m[after]
    nominal = drop_from_m / problem.drop_factor
    recovered = recovery_hops(heights, nominal, problem.recovery_tolerance)
    return DropRun(times_s=result.apex_times_s[after] - lifted, heights_m=heights,
                   lift_height_m=drop_from_m, recovery_hops=recovered)


def _pool_map(tasks: Sequence[tuple[Any, ...]], problem: ComparisonProblem, workers: int,
              progress: Callable[[int], Any] | None) -> list[RunMetrics | DropRun | str]:
    """:func:`_simulate_case` of every task ``(model, controller, integration[,
    drop_from_m])``, in order, on ``workers`` processes (:mod:`leap_opt.studies.pool`: Ctrl-C raises
    :class:`~leap_opt.errors.Interrupted`)."""
    calls = [(*task[:3], problem, *task[3:]) for task in tasks]
    return run_tasks(_simulate_case, calls, workers=workers,
                     on_result=(lambda _, __: progress(1)) if progress else None)


def compare_controllers(problem: ComparisonProblem, model: Model, *,
                        problem_path: Path | None = None, workers: int = 1,
                        progress: Callable[[int], Any] | None = None) -> Comparison:
    """Design every controller of ``problem`` on ``model`` and run the comparison.

    Parameters
    ----------
    problem : ComparisonProblem
        Controllers, run length, sampling, sensors, mismatch and disturbance.
    model : Model
        The nominal hopper.
    problem_path : Path, optional
        The problem's file, against which ``optimal_problem`` is resolved (by default the
        file the problem was read from).
    workers : int
        Processes for the simulations (the designs run in this one).
    progress : callable, optional
        Called with the number of simulations just finished; there are
        :func:`simulation_count`, fewer if a design fails.

    Raises
    ------
    InputError
        If the optimal-hop problem file the problem names is missing or wrong.

    Returns
    -------
    Comparison
    """
    started = time.perf_counter()
    context = DesignContext(problem, problem_path, model, COMPARABLE)
    cases = mismatch_cases(model, problem.mismatch)
    designed: dict[str, tuple[Controller, dict[str, Any], float]] = {}
    failed: dict[str, tuple[Status, str]] = {}
    for name in problem.controllers:
        began = time.perf_counter()
        try:
            controller, report = COMPARABLE[name].design(context)
        except InfeasibleError as exc:
            failed[name] = (Status.INFEASIBLE, str(exc))
            continue
        except (ValueError, SolverError) as exc:
            failed[name] = (Status.FAILED, str(exc))
            continue
        designed[name] = (controller, report, time.perf_counter() - began)

    shape = shape_of(model)
    integration = prepared(problem.integrator, SIMULATION_TOLERANCES, shape, BangBang)
    # each controller's runs: its own default tolerances where the problem leaves them unset
    # (the solvers are built here rather than in every worker)
    settings = {name: prepared(problem.integrator, COMPARABLE[name].tolerances, shape,
                               type(controller)) for name, (controller, _, _) in designed.items()}
    runs = {"nominal": model, **cases}
    tasks = [(name, case, runs[case], designed[name][0]) for name in designed for case in runs]
    tasks += [(name, f"phase {k}", model, shifted) for name in designed
              for k, shifted in enumerate(sample_phases(designed[name][0],
                                                        problem.sample_phases)[1:], 1)]
    first = _pool_map([(*task[2:], settings[task[0]]) for task in tasks], problem, workers,
                      progress)
    results: dict[tuple[str, str], RunMetrics | DropRun | str] = {
        task[:2]: result for task, result in zip(tasks, first)}
    for name in designed:  # a sampled loop's nominal figures: the mean over its phases
        results[(name, "nominal")] = _nominal(name, results)
    drops = [(model, designed[name][0], settings[name], problem.drop_factor * nominal.height_m,
              name) for name in designed
             if isinstance(nominal := results[(name, "nominal")], RunMetrics)
             and nominal.height_m > 0]
    second = _pool_map([task[:4] for task in drops], problem, workers, progress)
    results.update({(task[4], "drop"): r for task, r in zip(drops, second)})

    rows = []
    for name in problem.controllers:
        if name in failed:
            status, message = failed[name]
            rows.append(ControllerComparison(name=name, status=status, message=message))
            continue
        _, report, design_time = designed[name]
        rows.append(dataclasses.replace(_row(name, report, design_time, results, list(cases)),
                                        tolerances=(settings[name].rtol, settings[name].atol)))
    return Comparison(problem=problem, model=model, rows=rows, cases=list(cases),
                      wall_time_s=time.perf_counter() - started, workers=workers,
                      integration=integration)


def _nominal(name: str, results: dict[tuple[str, str], RunMetrics | DropRun | str]
             ) -> RunMetrics | str:
    """A controller's nominal run, or the mean over its sample phases' runs
    (:func:`~leap_opt.studies.comparison.metrics.phase_mean`, of those that succeeded); the reason
    if the first failed."""
    nominal = results[(name, "nominal")]
    shifted = [r for (n, case), r in results.items() if n == name and case.startswith("phase")
               and isinstance(r, RunMetrics)]
    if not isinstance(nominal, RunMetrics) or not shifted:
        return nominal
    return phase_mean([nominal, *shifted])


def _row(name: str, report: dict[str, Any], design_time: float,
         results: dict[tuple[str, str], RunMetrics | DropRun | str],
         cases: list[str]) -> ControllerComparison:
    """One controller's row from its runs."""
    notes = {case: r for (n, case), r in results.items() if n == name and isinstance(r, str)}
    nominal = results[(name, "nominal")]
    if not isinstance(nominal, RunMetrics):
        return ControllerComparison(name=name, status=Status.FAILED,
                                    message=f"the nominal run: {nominal}", design=report,
                                    notes=notes, wall_time_s=design_time)
    robustness = {case: (r.height_m if isinstance(r := results[(name, case)], RunMetrics)
                         else math.nan) for case in cases}
    drop = results.get((name, "drop"))
    recovery = drop if isinstance(drop, DropRun) else None
    hops = recovery.recovery_hops if recovery is not None else None
    hopping = nominal.height_m > 0  # (NaN or 0 without steady hops)
    return ControllerComparison(
        name=name, status=Status.OK if hopping else Status.NO_FLIGHT,
        message="" if hopping else "the nominal run has no steady hop", nominal=nominal,
        robustness=robustness, recovery_hops=hops, recovery=recovery, design=report,
        notes=notes, wall_time_s=design_time)
