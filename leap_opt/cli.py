"""The ``leap-opt`` command line: ``simulate``, ``sweep``, ``codesign``, ``optimize``,
``compare-controllers`` and ``calibrate``.

Every command prints a short human summary (or one JSON object with ``--json``) and writes a run
folder under ``results/`` (CSV, ``manifest.json``, a plot). Bad input prints one line naming the
file and field and exits with status 2; a solver failure prints its reason and exits with 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from pathlib import Path
from typing import Any, NoReturn, Sequence

from tqdm import tqdm

from . import __version__
from .comparison import compare_controllers, load_comparison_problem, simulation_count
from .errors import InputError, Interrupted, LeapOptError
from .integration import ENGINES, METHODS, SIMULATION_TOLERANCES, Integration
from .io import RunFolder, StudyFolder, recorded_path, run_inputs, solver_record, to_json
from .model import DAMPING_FIELDS, load_model, load_problem_model
from .ocp import INTEGRATORS as OCP_INTEGRATORS
from .ocp import OBJECTIVES as OCP_OBJECTIVES
from .ocp import load_optimal_hop_problem, optimal_hop
from .pool import default_workers, require_dask
from .registry import (CODESIGN_LAWS, CONTROLLER_NAMES, CONTROLLERS, controller_entry,
                       controllers_help)
from .simulation import simulate
from .status import status_text
from .sweep import METHODS as SWEEP_METHODS
from .sweep import check_fields, load_sweep_problem, run_study


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def _model_options(parser: argparse.ArgumentParser,
                   default: str = "the shipped models/leap_table1.yaml") -> None:
    parser.add_argument("--model", type=Path, metavar="FILE",
                        help=f"model YAML file (default: {default})")
    parser.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                        help="override a model field, e.g. spring.stiffness_N_m=600 (repeatable)")


def _problem_options(parser: argparse.ArgumentParser, kind: str, default: str,
                     model_note: str = "") -> None:
    """``--problem`` and the model options of a command that reads a problem file."""
    parser.add_argument("--problem", type=Path, metavar="FILE",
                        help=f"{kind} problem YAML (default: problems/{default})")
    _model_options(parser, "the model the problem file names, else models/leap_table1.yaml"
                   + model_note)


def _integration_options(parser: argparse.ArgumentParser, problem: bool,
                         note: str = "") -> None:
    """``--engine``, ``--rtol`` and ``--atol``: how the command integrates (over the problem
    file's ``integrator`` block, where it has one; ``note`` adds to the tolerances' default)."""
    given = "the problem's integrator block, else " if problem else ""
    job = ("the job's own: {} for simulations, {} for orbits, co-designs and replays" + note
           if problem else "{}")
    parser.add_argument("--engine", choices=ENGINES, default=None,
                        help="compiled: CVODES/IDAS root finding in C, built at first use; "
                        "casadi: CasADi's integrators, events located in Python; auto: compiled "
                        f"where it can be built (default: {given}auto)")
    parser.add_argument("--rtol", type=_positive_float, default=None, metavar="R",
                        help="relative tolerance of the integrator (default: "
                        f"{given}{job.format('1e-4', '1e-6')})")
    parser.add_argument("--atol", type=_positive_float, default=None, metavar="A",
                        help="absolute tolerance, in SI units of each state and J for the "
                        f"energies (default: {given}{job.format('1e-5', '1e-8')})")


def _integration(settings: Integration, args: argparse.Namespace) -> Integration:
    """``settings`` with the command line's ``--engine``, ``--rtol``, ``--atol`` (and
    ``--integrator`` where the command has it) applied."""
    return settings.with_options(engine=args.engine, rtol=args.rtol, atol=args.atol,
                                 method=getattr(args, "integrator", None))


def _replaced(problem: Any, **changes: Any) -> Any:
    """``problem`` with the command line's changes, validated like the file (``InputError``
    naming the field)."""
    try:
        return dataclasses.replace(problem, **changes)
    except ValueError as exc:
        field, _, message = str(exc).partition(": ")
        raise InputError("command line", field, message) from None


def _output_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="run folder to create (default: a new folder under results/)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object instead of the summary")


class _Parser(argparse.ArgumentParser):
    """argparse held to the rule for bad input: one line (no usage block), exit status 2.
    The commands' parsers are of this class too (``add_subparsers`` makes them so)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} ({self.prog} --help lists the options)\n")

    def parse_args(self, args: Sequence[str] | None = None,  # type: ignore[override]
                   namespace: argparse.Namespace | None = None) -> argparse.Namespace:
        """As argparse's, but an unknown option is the command's error (``leap-opt sweep:
        unrecognized arguments: ...``), whose ``--help`` lists the options, not the top
        level's."""
        parsed, unknown = self.parse_known_args(args, namespace)
        if unknown:
            getattr(parsed, "command_parser", self).error(
                f"unrecognized arguments: {' '.join(unknown)}")
        return parsed


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``leap-opt``."""
    parser = _Parser(
        prog="leap-opt", description="Model, simulate and design voice-coil hopping legs (LEAP).")
    parser.add_argument("--version", action="version", version=f"leap-opt {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = commands.add_parser("simulate", help="simulate one trial with the bang-bang law",
                              description="Simulate the hopper from the model's initial state "
                              "with the paper's bang-bang voltage law (eq 6).")
    _model_options(sim)
    sim.add_argument("--duration", type=_positive_float, default=10.0, metavar="S",
                     help="simulated time in s (default: 10, as in the paper)")
    sim.add_argument("--integrator", choices=METHODS, default=None,
                     help="SUNDIALS integrator: cvodes (ODE form, the default) or idas (DAE "
                     "form)")
    _integration_options(sim, problem=False)
    _output_options(sim)
    sim.add_argument("--no-plot", action="store_true", help="do not write simulate.png")
    sim.add_argument("--animate", action="store_true",
                     help="also write hop.gif: the leg hopping over the last second of the "
                     "run at a quarter of real speed, the coil coloured by its current (takes "
                     "a few seconds)")
    sim.set_defaults(handler=_simulate)

    sweep = commands.add_parser(
        "sweep", help="steady hop height over a grid of model fields (Fig. 4) or random samples",
        description="Find the steady hop at every point of a sweep problem: a grid over any "
        "model fields (the paper's Fig. 4: stiffness x damping ratio) or Monte Carlo samples of "
        "uncertain ones. The table grows as points finish; a stopped run is continued with "
        "--resume.")
    _problem_options(sweep, "sweep", "fig4_sweep.yaml",
                     "; the sweep sets the fields it varies itself")
    sweep.add_argument("--method", choices=SWEEP_METHODS, default=None,
                       help="simulate: the mean apex height of a long trial, as in the paper "
                       "(what the shipped problem does); orbit: the height of the periodic "
                       "orbit, more accurate (cheaper than simulating to the same accuracy), "
                       "of one hop or of two (a soft spring's high and low hop), falling back "
                       "to simulation where there is no stable orbit of either")
    sweep.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                       help=f"worker processes (default: all cores, here {default_workers()})")
    sweep.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the points on the Dask cluster whose scheduler is at ADDRESS "
                       "(tcp://host:8786), or on a local one for this run (local); needs "
                       "pip install 'leap-opt[dask]' (default: the problem's, else this "
                       "machine's cores)")
    sweep.add_argument("--resume", type=Path, metavar="DIR",
                       help="continue the stopped or killed run in DIR (the same problem and "
                       "model) instead of starting a new one")
    _integration_options(sweep, problem=True)
    _output_options(sweep)
    sweep.set_defaults(handler=_sweep)

    codesign = commands.add_parser(
        "codesign", help="the spring (or any model fields) that maximises the steady hop",
        description="Optimise design variables (model fields with bounds, from a co-design "
        "problem file) for the steady hop: periodic orbits with exact gradients, a coarse "
        "bracket then a bounded local method, per damping ratio.")
    _problem_options(codesign, "co-design", "codesign.yaml",
                     "; the damping ratio comes from the problem")
    codesign.add_argument("--controller", choices=tuple(CODESIGN_LAWS), default=None,
                          help="voltage law (default: the problem's, bang-bang); optimal: the "
                          "design variables join the optimal-control problem, reported beside "
                          "the bang-bang design")
    codesign.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                          help="worker processes, one damping ratio each (default: all cores)")
    _integration_options(codesign, problem=True)
    _output_options(codesign)
    codesign.set_defaults(handler=_codesign)

    optimize = commands.add_parser(
        "optimize", help="the optimal voltage profile of a steady hop (multiple shooting, IPOPT)",
        description="Solve for the voltage profile that maximises the steady apex height (or "
        "minimises the energy per hop at a required height), warm-started from the bang-bang "
        "orbit, and replay it open loop in the hybrid simulator.")
    _problem_options(optimize, "optimal-hop", "optimal_hop.yaml")
    optimize.add_argument("--objective", choices=OCP_OBJECTIVES, default=None,
                          help="height: highest apex; energy / copper_loss: least per hop at "
                          "the target height (default: the problem's)")
    optimize.add_argument("--target-height", type=_positive_float, default=None, metavar="M",
                          help="required apex height in m for energy objectives (default: the "
                          "bang-bang orbit's)")
    optimize.add_argument("--intervals", type=_positive_int, default=None, metavar="N",
                          help="shooting intervals in total, shared among the phases as in the "
                          "problem (default: the problem's, 100)")
    optimize.add_argument("--flight-actuation", action="store_true",
                          help="let the voltage act in flight too (default: stance only)")
    optimize.add_argument("--integrator", choices=OCP_INTEGRATORS, default=None,
                          help="interval integrator (default: the problem's, rosenbrock)")
    optimize.add_argument("--max-iterations", type=_positive_int, default=None, metavar="N",
                          help="IPOPT's iteration limit (default: the problem's, 500)")
    optimize.add_argument("--engine", choices=ENGINES, default=None,
                          help="the hybrid simulator's engine for the bang-bang orbit and the "
                          "replay (default: the problem's simulator block, else auto)")
    optimize.add_argument("--rtol", type=_positive_float, default=None, metavar="R",
                          help="the hybrid simulator's relative tolerance (default 1e-6)")
    optimize.add_argument("--atol", type=_positive_float, default=None, metavar="A",
                          help="the hybrid simulator's absolute tolerance (default 1e-8)")
    _output_options(optimize)
    optimize.set_defaults(handler=_optimize)

    compare = commands.add_parser(
        "compare-controllers", help="every controller on one hopper: height, energy, current, "
        "robustness, recovery",
        description="Design every controller of a comparison problem on the nominal model "
        "(bang-bang, sampled, servo-driven, apex regulator, optimal profile open loop and with "
        "time-varying LQR), run each on the nominal model, with m1, b and Kf mismatched, and "
        "after a drop, and tabulate the results.")
    _problem_options(compare, "comparison", "compare_controllers.yaml")
    compare.add_argument("--controllers", metavar="NAME[,NAME]",
                         help="controllers to compare, comma-separated (default: the "
                         f"problem's), from: {controllers_help()}")
    compare.add_argument("--sample-rate", type=_positive_float, default=None, metavar="HZ",
                         help="rate of the sampled loops in Hz (default: the problem's, 1000)")
    compare.add_argument("--target-height", type=_positive_float, default=None, metavar="M",
                         help="the apex regulator's height in m (default: the problem's, else "
                         "90 %% of the bang-bang orbit's)")
    compare.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                         help="worker processes for the simulations (default: all cores)")
    own = [f"{e.name} at {e.tolerances[0]:g} / {e.tolerances[1]:g}" for e in CONTROLLERS.values()
           if e.tolerances != SIMULATION_TOLERANCES]
    _integration_options(compare, problem=True, note=f" ({', '.join(own)} unless given)")
    _output_options(compare)
    compare.set_defaults(handler=_compare)

    fit = commands.add_parser(
        "calibrate", help="fit model fields to measurements (hop heights, a trajectory, the "
        "force sensor)",
        description="Fit chosen model fields (bounds, a start, optionally a prior) to the "
        "datasets of a calibration problem by weighted least squares, with exact orbit "
        "gradients where they exist; report estimates, standard errors, 95 % intervals and "
        "correlations, and write the fitted model as a model file.")
    _problem_options(fit, "calibration", "calibrate_hardware.yaml",
                     "; the problem's fixed fields are applied to it")
    _integration_options(fit, problem=True)
    _output_options(fit)
    fit.set_defaults(handler=_calibrate)
    for command in commands.choices.values():  # (see _Parser.parse_args)
        command.set_defaults(command_parser=command)
    return parser


def _simulate(args: argparse.Namespace) -> int:
    model = load_model(args.model, args.set)
    integration = _integration(Integration(), args)
    run = RunFolder("simulate", args.out)  # refuses an existing --out before any work
    result = simulate(model, duration=args.duration, integration=integration)
    with run:
        result.write(run, plot=not args.no_plot, animate=args.animate)
        inputs = {"model_file": recorded_path(model.source), "overrides": args.set,
                  "model": model.to_dict(), "duration_s": args.duration}
        run.write_manifest("simulate", inputs, result.solver.to_dict())
    _show(args, result.summary(), result.report(), run)
    return 0


def _show(args: argparse.Namespace, summary: dict[str, Any], report: str,
          folder: RunFolder | StudyFolder) -> None:
    """Print the result: one JSON object with ``--json`` (``summary``, the manifest's
    ``solver``: the engine that ran and its tolerances, and the folder), else the human
    ``report`` and what was written where."""
    where = folder.final if isinstance(folder, RunFolder) else folder.path
    if args.json:
        assert folder.record is not None, "write the manifest first"
        print(to_json({**summary, "solver": folder.record["solver"], "output_dir": str(where)}))
    else:
        print(report)
        print(f"  wrote {where}/ ({', '.join(folder.files)})")


def _refuse_overrides(overrides: Sequence[str], fields: Sequence[str], why: str) -> None:
    """``InputError`` for a ``--set`` of a field the command sets itself (it would be lost)."""
    for item in overrides:
        path = item.partition("=")[0].strip()
        if path in fields:
            raise InputError("--set", path, why)


def _sweep(args: argparse.Namespace) -> int:
    problem, _ = load_sweep_problem(args.problem)
    problem = _replaced(problem, method=args.method or problem.method,
                        integrator=_integration(problem.integrator, args),
                        scheduler=args.scheduler or problem.scheduler)
    check_fields(problem, problem.source)
    varied = set(problem.fields)
    if varied & set(DAMPING_FIELDS):
        varied |= set(DAMPING_FIELDS)
    _refuse_overrides(args.set, sorted(varied), "is what the sweep varies; change the problem "
                      "file's axes or samples instead")
    # before the engine is chosen (and says so): a missing Dask, a folder that is no study's
    if problem.scheduler:
        require_dask()
    if args.resume is not None:
        StudyFolder.reopen(args.resume)
    model = load_problem_model(problem, path=args.model, overrides=args.set)
    inputs = run_inputs(problem, model, args.set)
    reports: list[int] = []  # the points finished by each report; the first, those kept
    with tqdm(desc="sweep", unit="point", file=sys.stderr, disable=None, leave=False) as bar:
        def progress(points: int, total: int) -> None:
            reports.append(points)
            bar.total = total
            bar.update(points)

        result, folder = run_study(problem, model, inputs, out=args.out, resume=args.resume,
                                   workers=args.workers, progress=progress)

    summary, report = result.to_dict(), result.report()
    if args.resume is not None:
        kept = reports[0]
        summary["resumed"] = {"kept": kept, "computed": len(result.points) - kept}
        report += (f"\n  resumed {args.resume}: {kept} of {len(result.points)} points kept, "
                   f"{len(result.points) - kept} computed")
    _show(args, summary, report, folder)
    if result.failures == len(result.points):
        first = result.points[0]
        print(f"every sweep point failed; the first: {status_text(first.status, first.message)}",
              file=sys.stderr)
        return 1
    return 0


def _codesign(args: argparse.Namespace) -> int:
    # here, not at the top: scipy.optimize takes 0.2 s to import, which no other command needs
    from .codesign import check_design, load_codesign_problem, run_codesign

    problem, _ = load_codesign_problem(args.problem)
    if args.controller is not None:
        problem = dataclasses.replace(problem, controller=args.controller)
    problem = _replaced(problem, integrator=_integration(problem.integrator, args))
    _refuse_overrides(args.set, DAMPING_FIELDS,
                      "the damping is set by the problem's damping_ratios")
    _refuse_overrides(args.set, [v.path for v in problem.design], "is a design variable: the "
                      "co-design chooses it within the problem's bounds (change them there)")
    model = load_problem_model(problem, path=args.model, overrides=args.set)
    check_design(problem, model, problem.source)
    run = RunFolder("codesign", args.out)  # refuses an existing --out before any work
    codesign = run_codesign(problem, model, workers=args.workers)
    with run:
        codesign.write(run)
        solver = solver_record(codesign.integration, algorithm="periodic orbits (Newton, "
                               "CVODES forward sensitivities)",
                               evaluations=sum(r.evaluations for r in codesign),
                               wall_time_s=codesign.wall_time_s)
        run.write_manifest("codesign", run_inputs(problem, model, args.set), solver)
    _show(args, codesign.summary(), codesign.report(), run)
    if codesign.failures:
        first = codesign.failures[0]
        print(f"{len(codesign.failures)} of {len(codesign)} damping ratios have no design: "
              f"{first.damping_ratio:g}: {status_text(first.status, first.message)}",
              file=sys.stderr)
        return 1
    return 0


def _optimize(args: argparse.Namespace) -> int:
    problem, _ = load_optimal_hop_problem(args.problem)
    changes: dict[str, Any] = {}
    for name, value in (("objective", args.objective), ("required_height_m", args.target_height),
                        ("integrator", args.integrator), ("max_iterations", args.max_iterations)):
        if value is not None:
            changes[name] = value
    if args.flight_actuation:
        changes["flight_actuation"] = True
    changes["simulator"] = _integration(problem.simulator, args)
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
    model = load_problem_model(problem, path=args.model, overrides=args.set)
    run = RunFolder("optimize", args.out)  # refuses an existing --out before any work
    hop = optimal_hop(model, problem)
    summary = hop.summary()
    with run:
        hop.write(run)
        run.write_manifest("optimize", run_inputs(problem, model, args.set),
                           solver_record(hop.simulator, **hop.solver), results=summary)
    _show(args, summary, hop.report(), run)
    if not hop.success:
        print(status_text(hop.status, hop.message), file=sys.stderr)
        return 1
    return 0


def _compare(args: argparse.Namespace) -> int:
    problem, _ = load_comparison_problem(args.problem)
    changes: dict[str, Any] = {}
    if args.controllers is not None:
        names = tuple(n.strip() for n in args.controllers.split(",") if n.strip())
        for name in names:
            controller_entry(name)
            if names.count(name) > 1:
                raise InputError("--controllers", "", f"names {name!r} twice")
        if not names:
            raise InputError("--controllers", "", "names no controller")
        changes["controllers"] = names
    if args.sample_rate is not None:
        changes["sample_rate_hz"] = args.sample_rate
    if args.target_height is not None:
        changes["requested_height_m"] = args.target_height
    changes["integrator"] = _integration(problem.integrator, args)
    problem = _replaced(problem, **changes)
    for option, value, field in (("--sample-rate", args.sample_rate, "sample_rate_hz"),
                                 ("--target-height", args.target_height, "requested_height_m")):
        needs = [name for name in CONTROLLER_NAMES if field in CONTROLLERS[name].options]
        if value is not None and not set(needs) & set(problem.controllers):
            raise InputError(option, "", f"no controller compared uses it (it is for "
                             f"{' and '.join(needs)})")
    model = load_problem_model(problem, path=args.model, overrides=args.set)
    run = RunFolder("compare-controllers", args.out)  # refuses an existing --out before any work
    with tqdm(total=simulation_count(problem), desc="compare", unit="run", file=sys.stderr,
              disable=None, leave=False) as bar:
        comparison = compare_controllers(problem, model, workers=args.workers or
                                         default_workers(), progress=bar.update)
    summary = comparison.summary()
    with run:
        comparison.write(run)
        solver = solver_record(comparison.integration, workers=comparison.workers,
                               wall_time_s=comparison.wall_time_s,
                               designs={r.name: r.design for r in comparison.rows})
        run.write_manifest("compare-controllers", run_inputs(problem, model, args.set), solver,
                           results=summary)
    _show(args, summary, comparison.report(), run)
    if comparison.failures:
        print(f"{len(comparison.failures)} of {len(comparison.rows)} controllers have no "
              "result: " + "; ".join(f"{r.name}: {status_text(r.status, r.message)}"
                                     for r in comparison.failures), file=sys.stderr)
        return 1
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from .calibration import calibrate, load_calibration_problem  # (see _codesign)

    problem, _ = load_calibration_problem(args.problem)
    problem = _replaced(problem, integrator=_integration(problem.integrator, args))
    _refuse_overrides(args.set, [f.path for f in problem.fields], "is fitted: the calibration "
                      "chooses it within the problem's bounds (change them there)")
    model = load_problem_model(problem, path=args.model, overrides=args.set)
    run = RunFolder("calibrate", args.out)  # refuses an existing --out before any work
    with tqdm(desc="calibrate", unit="evaluation", file=sys.stderr, disable=None,
              leave=False) as bar:
        result = calibrate(problem, model, progress=bar.update)
    summary = result.summary()
    with run:
        result.write(run)
        solver = solver_record(result.integration, algorithm="least squares (trust region "
                               "reflective), orbit gradients", evaluations=result.evaluations,
                               wall_time_s=result.wall_time_s)
        run.write_manifest("calibrate", run_inputs(problem, model, args.set), solver,
                           results=summary)
    _show(args, summary, result.report(), run)
    if result.status != "ok":
        print(status_text(result.status, result.message), file=sys.stderr)
        return 1
    return 0


#: The exit status of a command whose reader went away (``leap-opt codesign | head -1``): as a
#: shell reports a Unix tool that SIGPIPE ended (128 + 13).
BROKEN_PIPE_STATUS = 141


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``leap-opt``; returns the exit status (130 after Ctrl-C, 141 when the reader of its
    output went away, without a word, as Unix tools do)."""
    try:
        try:
            return _run(build_parser().parse_args(argv))
        finally:
            sys.stdout.flush()  # a closed pipe fails here, not as Python exits
    except BrokenPipeError:
        _silence_stdout()
        return BROKEN_PIPE_STATUS


def _run(args: argparse.Namespace) -> int:
    """The command's handler; its errors as one line on stderr and an exit status."""
    try:
        return args.handler(args)
    except LeapOptError as exc:
        print(str(exc), file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:  # outside the pools, which say what they kept
        print("interrupted", file=sys.stderr)
        return Interrupted.exit_status


def _silence_stdout() -> None:
    """Point standard output at ``os.devnull``, so that what is still buffered for a closed
    pipe is dropped rather than failing again as Python exits."""
    try:
        descriptor = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # not a file (a test's capture)
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, descriptor)
    os.close(devnull)


if __name__ == "__main__":
    sys.exit(main())
