"""The ``leap-opt`` commands, each declared as a :class:`~leap_opt.cli.runner.Command`: its
options, how it loads its inputs and how it runs (what its result writes and shows).
:data:`COMMANDS` is the registry the parser and the runner read."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from ..studies.comparison import compare_controllers, load_comparison_problem, simulation_count
from ..errors import InputError
from ..engines.integration import ENGINES, METHODS, Integration
from ..io import StudyFolder, recorded_path, solver_record
from ..hoppers.leap.model import DAMPING_FIELDS, load_model
from ..optimal import INTEGRATORS as OCP_INTEGRATORS
from ..optimal import OBJECTIVES as OCP_OBJECTIVES
from ..optimal import Intervals, load_optimal_hop_problem, optimal_hop
from ..studies.pool import default_workers, require_dask
from ..control.registry import CODESIGN_LAWS, CONTROLLER_NAMES, CONTROLLERS, controller_entry
from ..embedded.rows import COMPARABLE, comparable_help
from ..analysis.simulation import simulate
from ..status import status_text
from ..studies.sweep import METHODS as SWEEP_METHODS
from ..studies.sweep import check_fields, load_sweep_problem, run_study
from .parser import (integration_options, model_options, output_options, positive_float,
                     positive_int, problem_options)
from .export import EXPORT
from .jobs import integration_from, own_tolerances, problem_job, refuse_overrides, replaced
from .runner import Bar, Command, Job, Outcome


def _simulate_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``simulate``: the model, the duration, the integrator."""
    model_options(parser)
    parser.add_argument("--duration", type=positive_float, default=10.0, metavar="S",
                        help="simulated time in s (default: 10, as in the paper)")
    parser.add_argument("--integrator", choices=METHODS, default=None,
                        help="SUNDIALS integrator: cvodes (ODE form, the default) or idas (DAE "
                        "form)")
    integration_options(parser, problem=False)
    output_options(parser)
    parser.add_argument("--no-plot", action="store_true", help="do not write simulate.png")
    parser.add_argument("--animate", action="store_true",
                        help="also write hop.gif: the leg hopping over the last second of the "
                        "run at a quarter of real speed, the coil coloured by its current "
                        "(takes a few seconds)")


def _load_simulate(args: argparse.Namespace) -> Job:
    """The model (with ``--set``) and the integration settings."""
    model = load_model(args.model, args.set)
    integration = integration_from(Integration(), args)
    inputs = {"model_file": recorded_path(model.source), "overrides": args.set,
              "model": model.to_dict(), "duration_s": args.duration}
    return Job(model, integration, inputs)


def _run_simulate(job: Job, args: argparse.Namespace, bar: Bar) -> Outcome:
    """One trial of ``--duration`` s; it writes its tables (and plot, and GIF)."""
    result = simulate(job.model, duration=args.duration, integration=job.settings)
    return Outcome(result.summary(), result.report(), result.solver.to_dict(),
                   write=lambda run: result.write(run, plot=not args.no_plot,
                                                  animate=args.animate))


SIMULATE = Command(
    "simulate", help="simulate one trial with the bang-bang law",
    description="Simulate the hopper from the model's initial state with the paper's bang-bang "
    "voltage law (eq 6).",
    add_arguments=_simulate_arguments, load=_load_simulate, run=_run_simulate)


def _sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``sweep``: the problem, the method, where it runs, ``--resume``."""
    problem_options(parser, "sweep", "fig4_sweep.yaml",
                    "; the sweep sets the fields it varies itself")
    parser.add_argument("--method", choices=SWEEP_METHODS, default=None,
                        help="simulate: the mean apex height of a long trial, as in the paper "
                        "(what the shipped problem does); orbit: the height of the periodic "
                        "orbit, more accurate (cheaper than simulating to the same accuracy), "
                        "of one hop or of two (a soft spring's high and low hop), falling back "
                        "to simulation where there is no stable orbit of either")
    parser.add_argument("--workers", type=positive_int, default=None, metavar="N",
                        help=f"worker processes (default: all cores, here {default_workers()})")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run the points on the Dask cluster whose scheduler is at ADDRESS "
                        "(tcp://host:8786), or on a local one for this run (local); needs "
                        "pip install 'leap-opt[dask]' (default: the problem's, else this "
                        "machine's cores)")
    parser.add_argument("--resume", type=Path, metavar="DIR",
                        help="continue the stopped or killed run in DIR (the same problem and "
                        "model) instead of starting a new one")
    integration_options(parser, problem=True)
    output_options(parser)


def _load_sweep(args: argparse.Namespace) -> Job:
    """The sweep problem with the command line's changes, its fields and ``--set``
    checked, a Dask and the ``--resume`` folder looked for before any work."""
    problem, _ = load_sweep_problem(args.problem)
    problem = replaced(problem, method=args.method or problem.method,
                        integrator=integration_from(problem.integrator, args),
                        scheduler=args.scheduler or problem.scheduler)
    job = problem_job(problem, args)
    check_fields(problem, problem.source, type(job.model))
    varied = set(problem.fields)
    if varied & set(DAMPING_FIELDS):
        varied |= set(DAMPING_FIELDS)
    refuse_overrides(args.set, sorted(varied), "is what the sweep varies; change the problem "
                      "file's axes or samples instead")
    # before the engine is chosen (and says so): a missing Dask, a folder that is no study's
    if problem.scheduler:
        require_dask()
    if args.resume is not None:
        StudyFolder.reopen(args.resume)
    return job


def _run_sweep(job: Job, args: argparse.Namespace, bar: Bar) -> Outcome:
    """The study, in its own folder (new or resumed), its progress in points; failed
    if every point failed."""
    reports: list[int] = []  # the points finished by each report; the first, those kept

    def progress(points: int, total: int) -> None:
        reports.append(points)
        bar.total = total
        bar.update(points)

    result, folder = run_study(job.settings, job.model, job.inputs, out=args.out,
                               resume=args.resume, workers=args.workers, progress=progress)
    summary, report = result.to_dict(), result.report()
    if args.resume is not None:
        kept = reports[0]
        summary["resumed"] = {"kept": kept, "computed": len(result.points) - kept}
        report += (f"\n  resumed {args.resume}: {kept} of {len(result.points)} points kept, "
                   f"{len(result.points) - kept} computed")
    failure = None
    if result.failures == len(result.points):
        first = result.points[0]
        failure = ("every sweep point failed; the first: "
                   + status_text(first.status, first.message))
    return Outcome(summary, report, failure=failure, folder=folder)


SWEEP = Command(
    "sweep", help="steady hop height over a grid of model fields (Fig. 4) or random samples",
    description="Find the steady hop at every point of a sweep problem: a grid over any model "
    "fields (the paper's Fig. 4: stiffness x damping ratio) or Monte Carlo samples of "
    "uncertain ones. The table grows as points finish; a stopped run is continued with "
    "--resume.",
    add_arguments=_sweep_arguments, load=_load_sweep, run=_run_sweep,
    progress=("sweep", "point"), study=True)


def _codesign_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``codesign``: the problem, the voltage law, the workers."""
    problem_options(parser, "co-design", "codesign.yaml",
                    "; the damping ratio comes from the problem")
    parser.add_argument("--controller", choices=tuple(CODESIGN_LAWS), default=None,
                        help="voltage law (default: the problem's, bang-bang); optimal: the "
                        "design variables join the optimal-control problem, reported beside "
                        "the bang-bang design")
    parser.add_argument("--workers", type=positive_int, default=None, metavar="N",
                        help="worker processes, one damping ratio each (default: all cores)")
    integration_options(parser, problem=True)
    output_options(parser)


def _load_codesign(args: argparse.Namespace) -> Job:
    """The co-design problem with the command line's changes; ``--set`` may not set
    the damping or a design variable."""
    # here, not at the top: scipy.optimize takes 0.2 s to import, which no other command needs
    from ..studies.codesign import check_design, load_codesign_problem

    problem, _ = load_codesign_problem(args.problem)
    if args.controller is not None:
        problem = dataclasses.replace(problem, controller=args.controller)
    problem = replaced(problem, integrator=integration_from(problem.integrator, args))
    refuse_overrides(args.set, DAMPING_FIELDS,
                      "the damping is set by the problem's damping_ratios")
    refuse_overrides(args.set, [v.path for v in problem.design], "is a design variable: the "
                      "co-design chooses it within the problem's bounds (change them there)")
    job = problem_job(problem, args)
    check_design(problem, job.model, problem.source)
    return job


def _run_codesign(job: Job, args: argparse.Namespace, bar: Bar) -> Outcome:
    """The co-design per damping ratio; failed if one has no design."""
    from ..studies.codesign import run_codesign  # (see _load_codesign)

    codesign = run_codesign(job.settings, job.model, workers=args.workers)
    solver = solver_record(codesign.integration, algorithm="periodic orbits (Newton, CVODES "
                           "forward sensitivities)",
                           evaluations=sum(r.evaluations for r in codesign),
                           wall_time_s=codesign.wall_time_s)
    failure = None
    if codesign.failures:
        first = codesign.failures[0]
        failure = (f"{len(codesign.failures)} of {len(codesign)} damping ratios have no "
                   f"design: {first.damping_ratio:g}: {status_text(first.status, first.message)}")
    return Outcome(codesign.summary(), codesign.report(), solver, codesign.write,
                   failure=failure)


CODESIGN = Command(
    "codesign", help="the spring (or any model fields) that maximises the steady hop",
    description="Optimise design variables (model fields with bounds, from a co-design problem "
    "file) for the steady hop: periodic orbits with exact gradients, a coarse bracket then a "
    "bounded local method, per damping ratio.",
    add_arguments=_codesign_arguments, load=_load_codesign, run=_run_codesign)


def _optimize_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``optimize``: the problem's optimal-control settings and the
    hybrid simulator's."""
    problem_options(parser, "optimal-hop", "optimal_hop.yaml")
    parser.add_argument("--objective", choices=OCP_OBJECTIVES, default=None,
                        help="height: highest apex; energy / copper_loss: least per hop at "
                        "the target height (default: the problem's)")
    parser.add_argument("--target-height", type=positive_float, default=None, metavar="M",
                        help="required apex height in m for energy objectives (default: the "
                        "bang-bang orbit's)")
    parser.add_argument("--intervals", type=positive_int, default=None, metavar="N",
                        help="shooting intervals in total, shared among the phases as in the "
                        "problem (default: the problem's, else "
                        f"{Intervals().stance + Intervals().flight_up})")
    parser.add_argument("--flight-actuation", action="store_true",
                        help="let the voltage act in flight too (default: stance only)")
    parser.add_argument("--integrator", choices=OCP_INTEGRATORS, default=None,
                        help="interval integrator (default: the problem's, rosenbrock)")
    parser.add_argument("--max-iterations", type=positive_int, default=None, metavar="N",
                        help="IPOPT's iteration limit (default: the problem's, 500)")
    parser.add_argument("--engine", choices=ENGINES, default=None,
                        help="the hybrid simulator's engine for the bang-bang orbit and the "
                        "replay (default: the problem's simulator block, else auto)")
    parser.add_argument("--rtol", type=positive_float, default=None, metavar="R",
                        help="the hybrid simulator's relative tolerance (default 1e-6)")
    parser.add_argument("--atol", type=positive_float, default=None, metavar="A",
                        help="the hybrid simulator's absolute tolerance (default 1e-8)")
    output_options(parser)


def _load_optimize(args: argparse.Namespace) -> Job:
    """The optimal-hop problem with the command line's changes, checked."""
    problem, _ = load_optimal_hop_problem(args.problem)
    changes: dict[str, Any] = {}
    for name, value in (("objective", args.objective), ("required_height_m", args.target_height),
                        ("integrator", args.integrator), ("max_iterations", args.max_iterations)):
        if value is not None:
            changes[name] = value
    if args.flight_actuation:
        changes["flight_actuation"] = True
    changes["simulator"] = integration_from(problem.simulator, args)
    problem = dataclasses.replace(problem, **changes)
    if args.intervals is not None:
        try:
            problem = dataclasses.replace(problem, intervals=problem.intervals.with_total(
                args.intervals, problem.flight_actuation))
        except ValueError as exc:
            raise InputError("--intervals", "intervals", f"{args.intervals} leaves too few for "
                             f"the stance ({exc})") from None
    if problem.objective == "height" and args.target_height is not None:
        raise InputError("--target-height", "objective", "a target height needs an energy "
                         "objective (--objective energy or copper_loss)")
    return problem_job(problem, args)


def _run_optimize(job: Job, args: argparse.Namespace, bar: Bar) -> Outcome:
    """The optimal hop and its replay; failed if IPOPT did not converge."""
    hop = optimal_hop(job.model, job.settings)
    return Outcome(hop.summary(), hop.report(), solver_record(hop.simulator, **hop.solver),
                   hop.write, results=True,
                   failure=None if hop.success else status_text(hop.status, hop.message))


OPTIMIZE = Command(
    "optimize", help="the optimal voltage profile of a steady hop (multiple shooting, IPOPT)",
    description="Solve for the voltage profile that maximises the steady apex height (or "
    "minimises the energy per hop at a required height), warm-started from the bang-bang "
    "orbit, and replay it open loop in the hybrid simulator.",
    add_arguments=_optimize_arguments, load=_load_optimize, run=_run_optimize)


def _compare_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``compare-controllers``: the problem, the controllers, their
    settings, the workers."""
    problem_options(parser, "comparison", "compare_controllers.yaml")
    parser.add_argument("--controllers", metavar="NAME[,NAME]",
                        help="controllers to compare, comma-separated (default: the "
                        f"problem's), from: {comparable_help()}")
    parser.add_argument("--sample-rate", type=positive_float, default=None, metavar="HZ",
                        help="rate of the sampled loops in Hz (default: the problem's, 1000)")
    parser.add_argument("--target-height", type=positive_float, default=None, metavar="M",
                        help="the apex regulator's height in m (default: the problem's, else "
                        "90 %% of the bang-bang orbit's)")
    parser.add_argument("--workers", type=positive_int, default=None, metavar="N",
                        help="worker processes for the simulations (default: all cores)")
    integration_options(parser, problem=True, note=own_tolerances(CONTROLLER_NAMES))
    output_options(parser)


def _load_compare(args: argparse.Namespace) -> Job:
    """The comparison problem with the command line's changes, checked; the progress
    counts its simulations."""
    problem, _ = load_comparison_problem(args.problem)
    changes: dict[str, Any] = {}
    if args.controllers is not None:
        names = tuple(n.strip() for n in args.controllers.split(",") if n.strip())
        for name in names:
            controller_entry(name, entries=COMPARABLE)
            if names.count(name) > 1:
                raise InputError("--controllers", "", f"names {name!r} twice")
        if not names:
            raise InputError("--controllers", "", "names no controller")
        changes["controllers"] = names
    if args.sample_rate is not None:
        changes["sample_rate_hz"] = args.sample_rate
    if args.target_height is not None:
        changes["requested_height_m"] = args.target_height
    changes["integrator"] = integration_from(problem.integrator, args)
    problem = replaced(problem, **changes)
    for option, value, field in (("--sample-rate", args.sample_rate, "sample_rate_hz"),
                                 ("--target-height", args.target_height, "requested_height_m")):
        needs = [name for name in CONTROLLER_NAMES if field in CONTROLLERS[name].options]
        if value is not None and not any(field in COMPARABLE[name].options
                                         for name in problem.controllers):
            raise InputError(option, "", f"no controller compared uses it (it is for "
                             f"{' and '.join(needs)})")
    return problem_job(problem, args, total=simulation_count(problem))


def _run_compare(job: Job, args: argparse.Namespace, bar: Bar) -> Outcome:
    """Every controller designed and run; failed if one has no result."""
    comparison = compare_controllers(job.settings, job.model,
                                     workers=args.workers or default_workers(),
                                     progress=bar.update)
    solver = solver_record(comparison.integration, workers=comparison.workers,
                           wall_time_s=comparison.wall_time_s,
                           designs={r.name: r.design for r in comparison.rows})
    failure = None
    if comparison.failures:
        failure = (f"{len(comparison.failures)} of {len(comparison.rows)} controllers have no "
                   "result: " + "; ".join(f"{r.name}: {status_text(r.status, r.message)}"
                                          for r in comparison.failures))
    return Outcome(comparison.summary(), comparison.report(), solver, comparison.write,
                   results=True, failure=failure)


COMPARE = Command(
    "compare-controllers", help="every controller on one hopper: height, energy, current, "
    "robustness, recovery",
    description="Design every controller of a comparison problem on the nominal model "
    "(bang-bang, sampled, servo-driven, apex regulator, optimal profile open loop and with "
    "time-varying LQR), run each on the nominal model, with m1, b and Kf mismatched, and after "
    "a drop, and tabulate the results.",
    add_arguments=_compare_arguments, load=_load_compare, run=_run_compare,
    progress=("compare", "run"))


def _calibrate_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``calibrate``: the problem and the integration settings."""
    problem_options(parser, "calibration", "calibrate_hardware.yaml",
                    "; the problem's fixed fields are applied to it")
    integration_options(parser, problem=True)
    output_options(parser)


def _load_calibrate(args: argparse.Namespace) -> Job:
    """The calibration problem with the command line's changes; ``--set`` may not
    set a fitted field."""
    from ..studies.calibration import load_calibration_problem  # (see _load_codesign)

    problem, _ = load_calibration_problem(args.problem)
    problem = replaced(problem, integrator=integration_from(problem.integrator, args))
    refuse_overrides(args.set, [f.path for f in problem.fields], "is fitted: the calibration "
                      "chooses it within the problem's bounds (change them there)")
    return problem_job(problem, args)


def _run_calibrate(job: Job, args: argparse.Namespace, bar: Bar) -> Outcome:
    """The fit, its progress in evaluations; failed unless it converged."""
    from ..studies.calibration import calibrate  # (see _load_codesign)

    result = calibrate(job.settings, job.model, progress=bar.update)
    solver = solver_record(result.integration, algorithm="least squares (trust region "
                           "reflective), orbit gradients", evaluations=result.evaluations,
                           wall_time_s=result.wall_time_s)
    return Outcome(result.summary(), result.report(), solver, result.write, results=True,
                   failure=None if result.status == "ok"
                   else status_text(result.status, result.message))


CALIBRATE = Command(
    "calibrate", help="fit model fields to measurements (hop heights, a trajectory, the force "
    "sensor)",
    description="Fit chosen model fields (bounds, a start, optionally a prior) to the datasets "
    "of a calibration problem by weighted least squares, with exact orbit gradients where they "
    "exist; report estimates, standard errors, 95 % intervals and correlations, and write the "
    "fitted model as a model file.",
    add_arguments=_calibrate_arguments, load=_load_calibrate, run=_run_calibrate,
    progress=("calibrate", "evaluation"))


#: Every command by name, in the order ``leap-opt --help`` lists them.
COMMANDS: dict[str, Command] = {command.name: command for command in (
    SIMULATE, SWEEP, CODESIGN, OPTIMIZE, COMPARE, CALIBRATE, EXPORT)}
