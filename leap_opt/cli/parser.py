"""The argument parser of ``leap-opt``: its value types, the option groups the commands
share, and the parser built from the commands' declarations (:mod:`leap_opt.cli.commands`)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, NoReturn, Sequence

from .. import __version__
from ..engines.integration import ENGINES

if TYPE_CHECKING:
    from .runner import Command


def positive_float(text: str) -> float:
    """A finite number > 0 (argparse's ``type``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def positive_int(text: str) -> int:
    """A whole number >= 1 (argparse's ``type``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def model_options(parser: argparse.ArgumentParser,
                  default: str = "the shipped models/leap_table1.yaml") -> None:
    """``--model`` (``default`` says which file is read without it) and ``--set``."""
    parser.add_argument("--model", type=Path, metavar="FILE",
                        help=f"model YAML file (default: {default})")
    parser.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                        help="override a model field, e.g. spring.stiffness_N_m=600 (repeatable)")


def problem_options(parser: argparse.ArgumentParser, kind: str, default: str,
                    model_note: str = "") -> None:
    """``--problem`` and the model options of a command that reads a problem file."""
    parser.add_argument("--problem", type=Path, metavar="FILE",
                        help=f"{kind} problem YAML (default: problems/{default})")
    model_options(parser, "the model the problem file names, else models/leap_table1.yaml"
                  + model_note)


def integration_options(parser: argparse.ArgumentParser, problem: bool,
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
    parser.add_argument("--rtol", type=positive_float, default=None, metavar="R",
                        help="relative tolerance of the integrator (default: "
                        f"{given}{job.format('1e-4', '1e-6')})")
    parser.add_argument("--atol", type=positive_float, default=None, metavar="A",
                        help="absolute tolerance, in SI units of each state and J for the "
                        f"energies (default: {given}{job.format('1e-5', '1e-8')})")


def output_options(parser: argparse.ArgumentParser) -> None:
    """``--out`` and ``--json``, which every command has."""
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


def build_parser(commands: Iterable[Command]) -> argparse.ArgumentParser:
    """The argument parser of ``leap-opt``, with a subcommand for each of ``commands`` in their
    order; the parsed arguments name it (``command``)."""
    parser = _Parser(
        prog="leap-opt", description="Model, simulate and design voice-coil hopping legs (LEAP).")
    parser.add_argument("--version", action="version", version=f"leap-opt {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in commands:
        sub = subparsers.add_parser(command.name, help=command.help,
                                    description=command.description)
        command.add_arguments(sub)
        sub.set_defaults(command_parser=sub)  # (see _Parser.parse_args)
    return parser
