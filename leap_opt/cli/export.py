"""``leap-opt export``: a sampled controller of the registry as a C99 library for the board,
checked in the simulator's loop (:mod:`leap_opt.embedded`)."""

from __future__ import annotations

import argparse
import dataclasses

from ..control.registry import CONTROLLERS, EXPORTABLE, controller_entry
from ..embedded.sil import C_FLAGS
from ..errors import InputError
from ..io import recorded_path
from ..studies.comparison import load_comparison_problem
from .jobs import integration_from, own_tolerances, problem_job, replaced
from .parser import (integration_options, output_options, positive_float, positive_int,
                     problem_options)
from .runner import Bar, Command, Job, Outcome


def _export_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``export``: the problem (the design's sample rate and sensors), the
    controller, the board's rate, the variant, the C names and output scaling, the check."""
    problem_options(parser, "comparison", "compare_controllers.yaml",
                    "; the problem's sample_rate_hz and sensors are the design's")
    parser.add_argument("--controller", default="servo-bang-bang", metavar="NAME",
                        help=f"the design to export: {' or '.join(EXPORTABLE)} (the others "
                        "say why not; default: servo-bang-bang)")
    parser.add_argument("--sample-rate", type=positive_float, default=None, metavar="HZ",
                        help="the rate the board will run the law at: it must be the rate "
                        "the design is made for, the problem's sample_rate_hz (default: that)")
    parser.add_argument("--variant", default="float32", metavar="NAME",
                        help="the numbers of the C code: float32, or fixed (integer only, Q "
                        "formats from the ranges the check's Python run observed, times 4; "
                        "for a core without a floating-point unit) (default: float32)")
    parser.add_argument("--prefix", default="leap", metavar="NAME",
                        help="the C names' prefix: NAME_controller.h/.c, NAME_step (default: "
                        "leap)")
    parser.add_argument("--pwm-top", type=positive_int, default=1000, metavar="N",
                        help="PWM counts of a full-scale duty: duty = round(V / Vmax * N) "
                        "(default: 1000)")
    parser.add_argument("--check-duration", type=positive_float, default=2.0, metavar="S",
                        help="the check: seconds simulated with the C law in the loop, the "
                        "Python law beside it (default: 2)")
    integration_options(parser, problem=True, note=own_tolerances(EXPORTABLE))
    output_options(parser)


def _load_export(args: argparse.Namespace) -> Job:
    """The comparison problem (its sample rate and sensors), the controller checked
    exportable; the manifest's inputs."""
    problem, _ = load_comparison_problem(args.problem)
    entry = controller_entry(args.controller, "--controller")
    if entry.not_exportable is not None:
        raise InputError("--controller", "", f"{entry.name} is not exportable: "
                         f"{entry.not_exportable}")
    problem = replaced(problem, controllers=(entry.name,),
                        integrator=integration_from(problem.integrator, args))
    job = problem_job(problem, args)
    return dataclasses.replace(job, inputs={**job.inputs, "controller": entry.name,
                                            "sample_rate_hz": args.sample_rate,
                                            "variant": args.variant, "prefix": args.prefix,
                                            "pwm_top": args.pwm_top,
                                            "check_duration_s": args.check_duration})


def _run_export(job: Job, args: argparse.Namespace, bar: Bar) -> Outcome:
    """The design, its C library and its check in the loop."""
    from ..control.registry import DesignContext
    from ..control.servo import SampledLoop
    from ..embedded.export import board_sensors, export_controller

    problem, entry = job.settings, CONTROLLERS[args.controller]
    loop, figures = entry.design(DesignContext(problem, None, job.model))
    assert isinstance(loop, SampledLoop), f"{entry.name} is marked exportable"
    loop = board_sensors(loop)
    sensors = loop.sensors
    rate = problem.sample_rate_hz if args.sample_rate is None else args.sample_rate
    export = export_controller(
        loop, entry.name, sample_rate_hz=rate, variant=args.variant, prefix=args.prefix,
        pwm_top=args.pwm_top, check_duration_s=args.check_duration,
        integration=problem.integrator.with_tolerances(entry.tolerances),
        design_inputs={"problem_file": recorded_path(problem.source),
                       "sample_rate_hz": loop.sample_rate_hz,
                       "sensors": dataclasses.asdict(sensors), "design": figures})
    solver = {**export.check.solver.to_dict(), "compiler_flags": list(C_FLAGS)}
    return Outcome(export.summary(), export.report(), solver, export.write, results=True)


EXPORT = Command(
    "export", help="a sampled controller as a C99 library for the board, checked in the loop",
    description=f"Design a sampled controller ({', '.join(EXPORTABLE)}) on the model with "
    "the problem's sample rate and sensors, write it as a self-contained C99 library (float32 "
    "or integer-only fixed point; init, reset and step on the stroke encoder's counts, the "
    "ADC's code and the rail encoder's counts, returning volts and a PWM duty) with its "
    "provenance, count its operations and bytes, and check it: compiled with the system "
    "compiler and run in the simulator's sampled loop in place of the Python law, which runs "
    "beside it on the same readings.",
    add_arguments=_export_arguments, load=_load_export, run=_run_export)
