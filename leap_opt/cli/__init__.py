"""The ``leap-opt`` command line: ``simulate``, ``sweep``, ``codesign``, ``optimize``,
``compare-controllers``, ``calibrate`` and ``export``.

Every command prints a short human summary (or one JSON object with ``--json``) and writes a run
folder under ``results/`` (CSV, ``manifest.json``, a plot). Bad input prints one line naming the
file and field and exits with status 2; a solver failure prints its reason and exits with 1.

The commands are declared in :mod:`~leap_opt.cli.commands` (``export`` in
:mod:`~leap_opt.cli.export`; what they share between loading and running in
:mod:`~leap_opt.cli.jobs`) and run by :mod:`~leap_opt.cli.runner`; :mod:`~leap_opt.cli.parser`
builds the argument parser from them.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

from ..errors import Interrupted, LeapOptError, first_interrupt_only
from .commands import COMMANDS
from .parser import build_parser
from .runner import execute

__all__ = ["BROKEN_PIPE_STATUS", "main"]

#: The exit status of a command whose reader went away (``leap-opt codesign | head -1``): as a
#: shell reports a Unix tool that SIGPIPE ended (128 + 13).
BROKEN_PIPE_STATUS = 141


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``leap-opt``; returns the exit status (130 after Ctrl-C, 141 when the reader of its
    output went away, without a word, as Unix tools do). Without ``argv`` it is this process's
    command (the ``leap-opt`` script, ``python -m leap_opt``): after a Ctrl-C it ignores
    further ones until the process has exited."""
    try:
        try:
            return _run(build_parser(COMMANDS.values()).parse_args(argv), exiting=argv is None)
        finally:
            sys.stdout.flush()  # a closed pipe fails here, not as Python exits
    except BrokenPipeError:
        _silence_stdout()
        return BROKEN_PIPE_STATUS


def _run(args: argparse.Namespace, exiting: bool = False) -> int:
    """The command; its errors as one line on stderr and an exit status. The first Ctrl-C
    stops it; a second one, while it stops (and, ``exiting``, until the process ends), changes
    nothing."""
    try:
        with first_interrupt_only(then_ignore=exiting):
            return execute(COMMANDS[args.command], args)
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
