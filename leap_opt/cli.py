"""The ``leap-opt`` command line: ``simulate``, ``sweep``, ``codesign``, ``optimize`` and
``compare-controllers``.

Every command prints a short human summary (or one JSON object with ``--json``) and writes a run
folder under ``results/`` (CSV, ``manifest.json``, a plot). Bad input prints one line naming the
file and field and exits with status 2; a solver failure prints its reason and exits with 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from tqdm import tqdm

from . import __version__
from .errors import InputError, Interrupted, LeapOptError
from .io import RunFolder, StudyFolder, to_json
from .model import DAMPING_FIELDS, DEFAULT_MODEL, load_model
from .ocp import INTEGRATORS as OCP_INTEGRATORS
from .ocp import OBJECTIVES as OCP_OBJECTIVES
from .ocp import OptimalHop, load_optimal_hop_problem, optimal_hop
from .controllers import BangBang
from .integration import ENGINES, METHODS, PRECISE_TOLERANCES, Integration, prepared
from .plots import plot_codesign, plot_comparison, plot_optimal_hop, plot_simulation, plot_sweep
from .simulation import STATE_NAMES, SimulationResult, simulate
from .codesign import CONTROLLERS, check_design, load_codesign_problem, run_codesign
from .comparison import (CONTROLLER_NAMES, METRICS, Comparison, apex_rows, compare_controllers,
                         comparison_rows, load_comparison_problem)
from .schema import to_dict
from .pool import default_workers
from .sweep import (METHODS, RESULT_COLUMNS, check_fields, load_sweep_problem, points_from_rows,
                    resolve_model_path, run_sweep, study_model, sweep_integration,
                    sweep_rows)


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


def _integration_options(parser: argparse.ArgumentParser, default: str) -> None:
    """``--engine``, ``--rtol`` and ``--atol``: how the command integrates (over the problem
    file's ``integrator`` block, where it has one)."""
    parser.add_argument("--engine", choices=ENGINES, default=None,
                        help="compiled: CVODES/IDAS root finding in C, built at first use; "
                        "casadi: CasADi's integrators, events located in Python; auto: compiled "
                        f"where it can be built (default: {default})")
    parser.add_argument("--rtol", type=_positive_float, default=None, metavar="R",
                        help="relative tolerance of the integrator")
    parser.add_argument("--atol", type=_positive_float, default=None, metavar="A",
                        help="absolute tolerance (SI units of each state, J for the energies)")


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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``leap-opt``."""
    parser = argparse.ArgumentParser(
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
    _integration_options(sim, "auto; tolerances 1e-4 and 1e-5")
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
    sweep.add_argument("--method", choices=METHODS, default=None,
                       help="simulate: the mean apex height of a long trial, as the paper "
                       "(the default of the shipped problem); orbit: the periodic orbit's, "
                       "faster and more accurate, falling back to simulation where there is no "
                       "stable period-1 orbit")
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
    _integration_options(sweep, "the problem's integrator block, else auto")
    _output_options(sweep)
    sweep.set_defaults(handler=_sweep)

    codesign = commands.add_parser(
        "codesign", help="the spring (or any model fields) that maximises the steady hop",
        description="Optimise design variables (model fields with bounds, from a co-design "
        "problem file) for the steady hop: periodic orbits with exact gradients, a coarse "
        "bracket then a bounded local method, per damping ratio.")
    _problem_options(codesign, "co-design", "codesign.yaml",
                     "; the damping ratio comes from the problem")
    codesign.add_argument("--controller", choices=CONTROLLERS, default=None,
                          help="voltage law (default: the problem's, bang-bang); optimal: the "
                          "design variables join the optimal-control problem, reported beside "
                          "the bang-bang design")
    codesign.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                          help="worker processes, one damping ratio each (default: all cores)")
    _integration_options(codesign, "the problem's integrator block, else auto")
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
                         help=f"controllers to compare, from {', '.join(CONTROLLER_NAMES)} "
                         "(default: the problem's)")
    compare.add_argument("--sample-rate", type=_positive_float, default=None, metavar="HZ",
                         help="rate of the sampled loops in Hz (default: the problem's, 1000)")
    compare.add_argument("--target-height", type=_positive_float, default=None, metavar="M",
                         help="the apex regulator's height in m (default: the problem's, else "
                         "90 %% of the bang-bang orbit's)")
    compare.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                         help="worker processes for the simulations (default: all cores)")
    _integration_options(compare, "the problem's integrator block, else auto")
    _output_options(compare)
    compare.set_defaults(handler=_compare)
    return parser


def _simulation_summary(result: SimulationResult) -> dict[str, Any]:
    return {
        "steady_state_height_m": result.steady_state_height_m,
        "apex_heights_m": result.apex_heights_m,
        "apex_times_s": result.apex_times_s,
        "hops": result.hops,
        "duration_s": result.duration_s,
        "energy": result.energy.to_dict(),
        "solver": result.solver.to_dict(),
        "model": result.model.to_dict(),
    }


def _simulate(args: argparse.Namespace) -> int:
    model = load_model(args.model, args.set)
    integration = _integration(Integration(), args)
    run = RunFolder("simulate", args.out)  # refuses an existing --out before any work
    result = simulate(model, duration=args.duration, integration=integration)
    with run:
        columns: dict[str, Any] = {"time_s": result.time_s}
        columns.update({name: result.states[:, i] for i, name in enumerate(STATE_NAMES)})
        columns.update(result.signals)
        columns["mode"] = result.mode_labels()
        run.write_csv("trajectory.csv", columns)
        run.write_csv("events.csv", {
            "time_s": [e.time_s for e in result.events],
            "kind": [e.kind for e in result.events],
            "voltage_V": [e.value if e.kind == "voltage_switch" else math.nan
                          for e in result.events],
            "foot_height_m": [e.value if e.kind == "apex" else math.nan for e in result.events]})
        if not args.no_plot:
            plot_simulation(result, run.file("simulate.png"))
        if args.animate:
            result.animate(run.file("hop.gif"))
        inputs = {"model_file": str(args.model or DEFAULT_MODEL), "overrides": args.set,
                  "model": model.to_dict(), "duration_s": args.duration}
        run.write_manifest("simulate", inputs, result.solver.to_dict())
    summary = _simulation_summary(result)
    summary["output_dir"] = str(run.final)
    if args.json:
        print(to_json(summary))
        return 0
    e, s = result.energy, result.solver
    print(f"{model.name}: k = {model.spring.stiffness_N_m:g} N/m, b = {model.damping_N_s_m:.3g} "
          f"N s/m, {result.duration_s:g} s, {s.method} ({s.engine} engine)")
    print(f"  hops {result.hops}, steady-state height {1000 * result.steady_state_height_m:.2f} "
          "mm (mean foot apex over the second half)")
    share = (f"{abs(e.residual_J) / e.electrical_in_J:.1e} of in" if e.electrical_in_J > 1e-9
             else "no electrical input")
    print(f"  energy in {e.electrical_in_J:.2f} J: copper {e.copper_loss_J:.2f} J, damper "
          f"{e.damper_loss_J:.2f} J, contacts {e.contact_loss_J:.2f} J; residual "
          f"{e.residual_J:.2e} J ({share})")
    print(f"  solver: {s.steps} steps, {s.events} events, {s.wall_time_s:.2f} s wall")
    print(f"  wrote {run.final}/ ({', '.join(run.files)})")
    return 0


def _problem_inputs(problem_path: Path, model_path: Path | None, overrides: Sequence[str],
                    model: Any, problem: Any) -> dict[str, Any]:
    """The ``inputs`` of a problem command's manifest: files, overrides, the resolved model and
    problem."""
    return {"problem_file": str(problem_path), "model_file": str(model_path or DEFAULT_MODEL),
            "overrides": list(overrides), "model": model.to_dict(), "problem": to_dict(problem)}


def _refuse_overrides(overrides: Sequence[str], fields: Sequence[str], why: str) -> None:
    """``InputError`` for a ``--set`` of a field the command sets itself (it would be lost)."""
    for item in overrides:
        path = item.partition("=")[0].strip()
        if path in fields:
            raise InputError("--set", path, why)


def _sweep(args: argparse.Namespace) -> int:
    problem, problem_path = load_sweep_problem(args.problem)
    problem = _replaced(problem, method=args.method or problem.method,
                        integrator=_integration(problem.integrator, args),
                        scheduler=args.scheduler or problem.scheduler)
    check_fields(problem, str(problem_path))
    varied = set(problem.fields)
    if varied & set(DAMPING_FIELDS):
        varied |= set(DAMPING_FIELDS)
    _refuse_overrides(args.set, sorted(varied), "is what the sweep varies; change the problem "
                      "file's axes or samples instead")
    model_path = args.model or resolve_model_path(problem, problem_path)
    model = study_model(problem, load_model(model_path, args.set))
    inputs = _problem_inputs(problem_path, model_path, args.set, model, problem)
    integration = to_dict(sweep_integration(problem, model))
    done: list[Any] = []
    if args.resume is not None:
        if args.out is not None:
            raise InputError("--out", "", "--resume continues its folder: give one of them")
        folder, record = StudyFolder.reopen(args.resume)
        _same_study(record, inputs, integration, args.resume)
        done = points_from_rows(problem, folder.read_csv("sweep.csv"))
    else:
        folder = StudyFolder.create("sweep", args.out)
    total = len(problem.points(model))
    solver = {"method": problem.method, **integration, "points": total,
              "scheduler": problem.scheduler}
    folder.write_manifest("sweep", inputs, solver, status="running")
    with tqdm(total=total, initial=len(done), desc="sweep", unit="point", file=sys.stderr,
              disable=None, leave=False) as bar:
        def record(points: list[Any]) -> None:
            folder.append_csv("sweep.csv", sweep_rows(problem, points))
            bar.update(len(points))

        try:
            result = run_sweep(problem, model, workers=args.workers, done=done,
                               on_points=record)
        except Interrupted:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C changes nothing now
            kept = len(folder.read_csv("sweep.csv"))
            folder.write_manifest("sweep", inputs, solver, status="incomplete")
            raise Interrupted(f"interrupted: kept {kept} of {total} points in {folder.path}; "
                              f"the same command with --resume {folder.path} goes on") from None
        except BaseException:  # it could not start (no Dask, no scheduler): no empty folder
            folder.abandon()
            raise
    folder.write_csv("sweep.csv", sweep_rows(problem, result.points))  # in study order
    plot_sweep(result, folder.file("sweep.png"))
    summary = _sweep_summary(result)
    solver.update(failures=result.failures, workers=result.workers,
                  wall_time_s=result.wall_time_s)
    folder.write_manifest("sweep", inputs, solver, results=summary, status="complete")
    if args.json:
        print(to_json({**summary, "points": [
            {"point": p.index, **dict(zip(problem.fields, p.values)),
             **{name: getattr(p, name) for name in RESULT_COLUMNS}} for p in result.points],
            "output_dir": str(folder.path)}))
    else:
        _print_sweep(result, folder)
    if result.failures == len(result.points):
        print(f"every sweep point failed; the first: {result.points[0].status}", file=sys.stderr)
        return 1
    return 0


def _same_study(record: dict[str, Any], inputs: dict[str, Any], integration: dict[str, Any],
                folder: Path) -> None:
    """``InputError`` unless the run in ``folder`` was of the same problem and model,
    integrated the same way (where it runs may differ)."""
    before = record.get("inputs", {})
    now = json.loads(to_json(inputs))  # as the manifest has it
    for key in ("model", "problem"):
        old, new = dict(before.get(key) or {}), dict(now[key])
        if key == "problem":
            old.pop("scheduler", None)
            new.pop("scheduler", None)
        if old != new:
            changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise InputError("--resume", str(folder), f"ran another {key} ({', '.join(changed)} "
                             f"differ{'s' if len(changed) == 1 else ''}): resume it with "
                             f"the same problem, model and --set")
    solver = record.get("solver", {})
    for key in ("engine", "method", "rtol", "atol"):
        if solver.get(key) != integration.get(key):
            raise InputError("--resume", str(folder), f"ran with {key} {solver.get(key)}, not "
                             f"{integration.get(key)}: its points would not be comparable")


def _sweep_summary(result: Any) -> dict[str, Any]:
    """What the sweep's JSON and manifest report besides the points."""
    summary: dict[str, Any] = {"failures": result.failures, "workers": result.workers,
                               "wall_time_s": result.wall_time_s}
    if result.problem.samples is not None:
        summary["distribution"] = result.distribution()
    else:
        summary["best"] = result.best()
    return summary


def _print_sweep(result: Any, folder: StudyFolder) -> None:
    problem, model = result.problem, result.model
    print(f"{problem.name}: {model.name}, {len(result.points)} points on {result.workers} "
          f"workers in {result.wall_time_s:.1f} s ({result.failures} failed)")
    if problem.samples is not None:
        d = result.distribution()
        if d["ok"]:
            q = d["quantiles_m"]
            print(f"  steady hop over {d['ok']} samples: mean {1000 * d['mean_m']:.2f} mm, "
                  f"std {1000 * d['std_m']:.2f} mm; 5 / 50 / 95 %: {1000 * q['0.05']:.2f} / "
                  f"{1000 * q['0.5']:.2f} / {1000 * q['0.95']:.2f} mm")
        if "probability" in d:
            low, high = d["probability_95"]
            print(f"  P(height >= {1000 * d['required_height_m']:.2f} mm) = "
                  f"{d['probability']:.3f} (95 %: {low:.3f} .. {high:.3f})")
    else:
        fields = problem.fields
        print("  best along " + fields[0] + (" per " + ", ".join(fields[1:]) if fields[1:]
                                              else "") + ":")
        for row in result.best():
            where = ", ".join(f"{path} = {row[path]:g}" for path in fields[1:])
            print(f"    {where + ': ' if where else ''}{fields[0]} = {row[fields[0]]:g}, "
                  f"height {1000 * row['height_m']:.2f} mm")
    print(f"  wrote {folder.path}/ ({', '.join(folder.files)})")


def _codesign(args: argparse.Namespace) -> int:
    problem, problem_path = load_codesign_problem(args.problem)
    if args.controller is not None:
        problem = dataclasses.replace(problem, controller=args.controller)
    problem = _replaced(problem, integrator=_integration(problem.integrator, args))
    _refuse_overrides(args.set, DAMPING_FIELDS,
                      "the damping is set by the problem's damping_ratios")
    model_path = args.model or resolve_model_path(problem, problem_path)
    model = load_model(model_path, args.set)
    check_design(problem, model, str(problem_path))
    run = RunFolder("codesign", args.out)  # refuses an existing --out before any work
    started = time.perf_counter()
    results = run_codesign(problem, model, workers=args.workers)
    wall = time.perf_counter() - started
    paths = [v.path for v in problem.design]
    with run:
        columns: dict[str, Any] = {"damping_ratio": [r.damping_ratio for r in results],
                                   "controller": [r.controller for r in results]}
        columns.update({p: [r.design[p] for r in results] for p in paths})
        columns.update({
            "height_m": [r.height_m for r in results],
            "energy_per_hop_J": [r.energy_per_hop_J for r in results],
            "status": [r.status for r in results],
            "evaluations": [r.evaluations for r in results],
            "wall_time_s": [r.wall_time_s for r in results]})
        columns.update({f"dheight_d_{p}": [r.gradient.get(p, math.nan) for r in results]
                        for p in paths})
        columns.update({
            "curvature": [r.curvature for r in results],
            "left_slope": [r.slopes[0] for r in results],
            "right_slope": [r.slopes[1] for r in results],
            "flat_min": [r.flat_range[0] for r in results],
            "flat_max": [r.flat_range[1] for r in results]})
        run.write_csv("codesign.csv", columns)
        points = [(r.damping_ratio, *point) for r in results for point in r.points]
        run.write_csv("codesign_points.csv", {
            "damping_ratio": [z for z, _, _, _ in points],
            **{p: [v[i] for _, v, _, _ in points] for i, p in enumerate(paths)},
            "height_m": [h for _, _, h, _ in points],
            "stable_orbit": [stable for _, _, _, stable in points]})
        plot_codesign(results, paths[0], problem.name, run.file("codesign.png"))
        inputs = _problem_inputs(problem_path, model_path, args.set, model, problem)
        integration = prepared(problem.integrator, PRECISE_TOLERANCES,
                               len(model.coil.force_constant_profile), BangBang)
        solver = {"method": "periodic orbits (Newton, CVODES forward sensitivities)",
                  **to_dict(integration), "evaluations": sum(r.evaluations for r in results),
                  "wall_time_s": wall}
        run.write_manifest("codesign", inputs, solver)
    if args.json:
        print(to_json({"results": [{
            "damping_ratio": r.damping_ratio, "controller": r.controller, "design": r.design,
            "height_m": r.height_m, "energy_per_hop_J": r.energy_per_hop_J, "status": r.status,
            "evaluations": r.evaluations, "wall_time_s": r.wall_time_s, "gradient": r.gradient,
            "curvature": r.curvature, "slopes": r.slopes, "flat_range": r.flat_range}
            for r in results], "wall_time_s": wall, "output_dir": str(run.final)}))
        return _codesign_status(results)
    ratios = len({r.damping_ratio for r in results})
    laws = ("bang-bang and optimal (joint) laws" if problem.controller == "optimal"
            else f"{problem.controller} law")
    print(f"{problem.name}: {model.name}, objective {problem.objective}, {laws}, {ratios} "
          f"damping ratios in {wall:.1f} s")
    header = "  damping  law        " + "   ".join(f"{p:>22}" for p in paths)
    print(header + "   height [mm]   within 5 % of best        evals  status")
    for r in results:
        values = "   ".join(f"{r.design[p]:22.6g}" for p in paths)
        flat = (f"{r.flat_range[0]:8.4g} .. {r.flat_range[1]:<8.4g}"
                if all(map(math.isfinite, r.flat_range)) else "")
        print(f"  {r.damping_ratio:7.2f}  {r.controller:9}  {values}   {1000 * r.height_m:11.2f}"
              f"   {flat:>20}   {r.evaluations:6d}  {r.status}")
    print(f"  wrote {run.final}/ ({', '.join(run.files)})")
    return _codesign_status(results)


def _codesign_status(results: Sequence[Any]) -> int:
    """Exit status 1, with one line, when a damping ratio's design is infeasible or failed."""
    bad = [r for r in results if r.status.startswith(("infeasible", "failed"))]
    if bad:
        print(f"{len(bad)} of {len(results)} damping ratios have no design: "
              f"{bad[0].damping_ratio:g}: {bad[0].status}", file=sys.stderr)
    return 1 if bad else 0


def _optimize(args: argparse.Namespace) -> int:
    problem, problem_path = load_optimal_hop_problem(args.problem)
    changes: dict[str, Any] = {}
    for name, value in (("objective", args.objective), ("required_height_m", args.target_height),
                        ("integrator", args.integrator)):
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
    model_path = args.model or resolve_model_path(problem, problem_path)
    model = load_model(model_path, args.set)
    run = RunFolder("optimize", args.out)  # refuses an existing --out before any work
    hop = optimal_hop(model, problem)
    summary = _hop_summary(hop)
    with run:
        run.write_csv("profile.csv", hop.trajectory(model))
        plot_optimal_hop(hop, model, run.file("optimize.png"))
        inputs = _problem_inputs(problem_path, model_path, args.set, model, problem)
        run.write_manifest("optimize", inputs, hop.solver, results=summary)
    summary["output_dir"] = str(run.final)
    if args.json:
        print(to_json(summary))
    else:
        _print_hop(hop, problem, model, run)
    if not hop.success:
        print(f"{hop.status}: {hop.message}", file=sys.stderr)
        return 1
    return 0


def _hop_summary(hop: OptimalHop) -> dict[str, Any]:
    """What ``optimize --json`` prints (and the manifest records)."""
    return {
        "status": hop.status, "objective": hop.objective, "message": hop.message,
        "height_m": hop.height_m, "energy_per_hop_J": hop.energy_per_hop_J,
        "copper_loss_per_hop_J": hop.copper_loss_per_hop_J, "period_s": hop.period_s,
        "durations_s": hop.durations_s, "design": hop.design,
        "bang_bang_height_m": hop.bang_bang.apex_height_m if hop.bang_bang else math.nan,
        "bang_bang_energy_per_hop_J": (hop.bang_bang.electrical_energy_per_hop_J
                                       if hop.bang_bang else math.nan),
        "replay_height_m": hop.replay.height_m if hop.replay else math.nan,
        "replay_mode": hop.replay.mode if hop.replay else "not replayed",
        "replay_apex_heights_m": hop.replay.apex_heights_m if hop.replay else [],
        "replay_energy_per_hop_J": hop.replay.energy_per_hop_J if hop.replay else math.nan,
        "solver": hop.solver,
    }


def _print_hop(hop: OptimalHop, problem: Any, model: Any, run: RunFolder) -> None:
    where = "in flight too" if problem.flight_actuation else "in stance only"
    print(f"{problem.name}: {model.name}, k = {model.spring.stiffness_N_m:g} N/m, b = "
          f"{model.damping_N_s_m:.3g} N s/m; objective {hop.objective}, voltage {where}")
    s = hop.solver
    print(f"  {hop.status}: {hop.message}; {s['iterations']} IPOPT iterations, "
          f"{s['wall_time_s']:.2f} s (set-up {s['build_time_s']:.2f} s), {s['integrator']}")
    if not hop.success:
        print("  (the numbers below are IPOPT's last iterate, not a solution)")
    if hop.objective != "height":
        required = problem.required_height_m or (hop.bang_bang.apex_height_m if hop.bang_bang
                                                 else math.nan)
        print(f"  required apex height {1000 * required:.2f} mm"
              + ("" if problem.required_height_m else " (the bang-bang orbit's)"))
    bang_bang = hop.bang_bang
    if bang_bang is not None:
        gain = 100 * (hop.height_m / bang_bang.apex_height_m - 1)
        print(f"  apex {1000 * hop.height_m:.2f} mm (bang-bang orbit "
              f"{1000 * bang_bang.apex_height_m:.2f} mm, {gain:+.1f} %); energy per hop "
              f"{hop.energy_per_hop_J:.2f} J (bang-bang "
              f"{bang_bang.electrical_energy_per_hop_J:.2f} J), copper loss "
              f"{hop.copper_loss_per_hop_J:.2f} J")
    if hop.replay is not None:
        r = hop.replay
        error = 100 * (r.height_m / hop.height_m - 1)
        print(f"  replayed in the simulator: {1000 * r.height_m:.2f} mm ({error:+.2f} %, "
              f"{r.mode}, {r.apex_heights_m.size} hops)")
        if abs(error) > 2:
            print("  the replay disagrees with the prediction by more than 2 %: too few "
                  "intervals, or an open-loop orbit that drifts off")
    d = hop.durations_s
    free_leg = (f"free leg {d['flight_up']:.4f}" if d["flight_up"] > 1e-6
                else "no free leg (lift-off on the extended stop)")
    print(f"  period {hop.period_s:.4f} s: fall {d['flight_down']:.4f}, stance {d['stance']:.4f},"
          f" {free_leg}, locked ascent {d['locked_ascent']:.4f} s")
    print(f"  wrote {run.final}/ ({', '.join(run.files)})")


def _compare(args: argparse.Namespace) -> int:
    problem, problem_path = load_comparison_problem(args.problem)
    changes: dict[str, Any] = {}
    if args.controllers is not None:
        names = tuple(n.strip() for n in args.controllers.split(",") if n.strip())
        for name in names:
            if name not in CONTROLLER_NAMES:
                raise InputError("--controllers", "", f"unknown controller {name!r} (choose "
                                 f"from {', '.join(CONTROLLER_NAMES)})")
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
    for option, value, needs in (
            ("--sample-rate", args.sample_rate, ("sampled-bang-bang", "servo-bang-bang")),
            ("--target-height", args.target_height, ("apex-regulator",))):
        if value is not None and not set(needs) & set(problem.controllers):
            raise InputError(option, "", f"no controller compared uses it (it is for "
                             f"{' and '.join(needs)})")
    model_path = args.model or resolve_model_path(problem, problem_path)
    model = load_model(model_path, args.set)
    run = RunFolder("compare-controllers", args.out)  # refuses an existing --out before any work
    with tqdm(total=8 * len(problem.controllers), desc="compare", unit="run", file=sys.stderr,
              disable=None, leave=False) as bar:
        comparison = compare_controllers(problem, model, problem_path=problem_path,
                                         workers=args.workers or default_workers(),
                                         progress=bar.update)
    summary = _comparison_summary(comparison)
    with run:
        run.write_csv("comparison.csv", comparison_rows(comparison))
        run.write_csv("apex_heights.csv", apex_rows(comparison))
        plot_comparison(comparison, run.file("comparison.png"))
        inputs = _problem_inputs(problem_path, model_path, args.set, model, problem)
        solver = {**to_dict(comparison.integration), "workers": comparison.workers,
                  "wall_time_s": comparison.wall_time_s,
                  "designs": {r.name: r.design for r in comparison.rows}}
        run.write_manifest("compare-controllers", inputs, solver, results=summary)
    summary["output_dir"] = str(run.final)
    if args.json:
        print(to_json(summary))
    else:
        _print_comparison(comparison, run)
    bad = [r for r in comparison.rows if r.status != "ok"]
    if bad:
        print(f"{len(bad)} of {len(comparison.rows)} controllers have no result: "
              + "; ".join(f"{r.name}: {r.status}" for r in bad), file=sys.stderr)
        return 1
    return 0


def _comparison_summary(comparison: Comparison) -> dict[str, Any]:
    """What ``compare-controllers --json`` prints (and the manifest records)."""
    controllers = []
    for row in comparison.rows:
        n = row.nominal
        entry: dict[str, Any] = {"name": row.name, "status": row.status}
        for key in METRICS:
            entry[key] = getattr(n, key) if n is not None else math.nan
        entry["robustness"] = {
            "heights_m": {case: row.robustness.get(case, math.nan) for case in comparison.cases},
            "recovery_hops": row.recovery_hops}
        entry["design"], entry["notes"] = row.design, row.notes
        controllers.append(entry)
    return {"controllers": controllers, "wall_time_s": comparison.wall_time_s,
            "workers": comparison.workers}


def _print_comparison(comparison: Comparison, run: RunFolder) -> None:
    problem, model = comparison.problem, comparison.model
    print(f"{problem.name}: {model.name}, k = {model.spring.stiffness_N_m:g} N/m, b = "
          f"{model.damping_N_s_m:.3g} N s/m; {problem.duration_s:g}-s runs, sampled loops at "
          f"{problem.sample_rate_hz:g} Hz; {comparison.wall_time_s:.1f} s on "
          f"{comparison.workers} workers")
    print("  controller         height  period  energy  copper  work   eff.   peak    rms  "
          "force err  recovery")
    print("                       [mm]     [s]  [J/hop] [J/hop] [J/hop] [%]    [A]    [A]  "
          "[N]        [hops]")
    for row in comparison.rows:
        n = row.nominal
        if n is None:
            print(f"  {row.name:17}  {row.status}")
            continue
        hops = "never" if row.recovery_hops is None else str(row.recovery_hops)
        error = f"{n.force_tracking_error_N:9.2f}" if math.isfinite(
            n.force_tracking_error_N) else f"{'-':>9}"
        print(f"  {row.name:17} {1000 * n.height_m:7.2f} {n.period_s:7.3f} "
              f"{n.energy_per_hop_J:7.2f} {n.copper_loss_per_hop_J:7.2f} "
              f"{n.mechanical_work_per_hop_J:6.2f} {100 * n.efficiency:5.1f} "
              f"{n.peak_current_A:6.2f} {n.rms_current_A:6.2f}  {error}  {hops:>8}")
    cases = comparison.cases
    if any(row.robustness for row in comparison.rows):
        print("  steady height [mm] with the model mismatched (each controller keeps its "
              "nominal design):")
        print("  controller        " + "".join(f"{case:>9}" for case in cases))
        for row in comparison.rows:
            if row.robustness:
                print(f"  {row.name:17} " + "".join(
                    f"{1000 * row.robustness[case]:9.2f}" for case in cases))
    for row in comparison.rows:
        d = row.design
        if row.name == "apex-regulator" and d:
            print(f"  apex regulator: asked for {1000 * d['requested_height_m']:.2f} mm, nominal "
                  f"voltage {d['nominal_voltage_V']:.2f} V")
        elif row.name == "servo-bang-bang" and d:
            period_ms = 1000 / d["sample_rate_hz"]
            steps = {k: f"{v * period_ms:g} ms" for k, v in d["step_samples_within_2pct"].items()}
            print(f"  current servo at {d['sample_rate_hz']:g} Hz: closed-loop poles "
                  f"{', '.join(f'{p:.3f}' for p in d['poles'])} (coil {d['coil_pole']:.3f}); a "
                  f"2.5-N step within 2 % after {steps['nominal']} ({steps['R+20%']} with R "
                  f"+20 %, {steps['emf_disturbance_1V']} with an unmeasured 1-V back-EMF)")
    print(f"  wrote {run.final}/ ({', '.join(run.files)})")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``leap-opt``; returns the exit status (130 after Ctrl-C)."""
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except LeapOptError as exc:
        print(str(exc), file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:  # outside the pools, which say what they kept
        print("interrupted", file=sys.stderr)
        return Interrupted.exit_status


if __name__ == "__main__":
    sys.exit(main())
