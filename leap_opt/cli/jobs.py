"""What the commands share between loading their inputs and running: the command line's
changes to a problem, validated as its file is, and the job of a command that reads a problem
file."""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any, Sequence

from ..embedded.rows import COMPARABLE
from ..engines.integration import SIMULATION_TOLERANCES, Integration
from ..errors import InputError
from ..hoppers.leap.model import load_problem_model
from ..io import run_inputs
from .runner import Job


def integration_from(settings: Integration, args: argparse.Namespace) -> Integration:
    """``settings`` with the command line's ``--engine``, ``--rtol``, ``--atol`` (and
    ``--integrator`` where the command has it) applied."""
    return settings.with_options(engine=args.engine, rtol=args.rtol, atol=args.atol,
                                 method=getattr(args, "integrator", None))


def replaced(problem: Any, **changes: Any) -> Any:
    """``problem`` with the command line's changes, validated like the file (``InputError``
    naming the field)."""
    try:
        return dataclasses.replace(problem, **changes)
    except ValueError as exc:
        field, _, message = str(exc).partition(": ")
        raise InputError("command line", field, message) from None


def refuse_overrides(overrides: Sequence[str], fields: Sequence[str], why: str) -> None:
    """``InputError`` for a ``--set`` of a field the command sets itself (it would be lost)."""
    for item in overrides:
        path = item.partition("=")[0].strip()
        if path in fields:
            raise InputError("--set", path, why)


def problem_job(problem: Any, args: argparse.Namespace, total: int | None = None) -> Job:
    """The job of a command that reads a problem file: its model (the problem's, or
    ``--model``, with ``--set``) and the manifest's inputs."""
    model = load_problem_model(problem, path=args.model, overrides=args.set)
    return Job(model, problem, run_inputs(problem, model, args.set), total)


def own_tolerances(names: Sequence[str]) -> str:
    """The tolerances' help note: the controllers of ``names`` whose runs take their own."""
    own = [f"{e.name} at {e.tolerances[0]:g} / {e.tolerances[1]:g}"
           for e in (COMPARABLE[n] for n in names) if e.tolerances != SIMULATION_TOLERANCES]
    return f" ({', '.join(own)} unless given)" if own else ""
