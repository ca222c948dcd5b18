"""The one way every command runs: load its inputs, run with a progress bar, write the result
into its run folder with the manifest, show the summary (or ``--json``), give the exit status.

A command is declared as a :class:`Command` (:mod:`leap_opt.cli.commands`): its arguments, how
it loads (:class:`Job`) and how it runs (:class:`Outcome`: what it writes and shows).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from dataclasses import dataclass
from typing import Any, Callable

from tqdm import tqdm

from ..io import RunFolder, StudyFolder, to_json
from ..hoppers.leap.model import Model


@dataclass(frozen=True)
class Job:
    """A command's inputs, read and checked (bad input raised ``InputError`` before): what its
    ``load`` gives its ``run``.

    Attributes
    ----------
    model : Model
        The model to run on.
    settings : Any
        What the command runs: its problem (a :class:`~leap_opt.schema.ProblemFile`), or the
        :class:`~leap_opt.engines.integration.Integration` of ``simulate``.
    inputs : dict
        The manifest's ``inputs``.
    total : int, optional
        The units of work the progress bar counts, where they are known before the run.
    """

    model: Model
    settings: Any
    inputs: dict[str, Any]
    total: int | None = None


@dataclass(frozen=True)
class Outcome:
    """What a command's ``run`` gives the runner to write and show.

    Attributes
    ----------
    summary : dict
        The ``--json`` object (the manifest's ``solver`` and ``output_dir`` are added).
    report : str
        The human summary.
    solver : dict, optional
        The manifest's ``solver`` (:func:`~leap_opt.io.solver_record`); None for a study,
        whose folder has its manifest.
    write : callable, optional
        Writes the result's files into the run folder (before the manifest); None for a study.
    results : bool
        Whether the manifest records ``summary`` as its ``results``.
    failure : str, optional
        Why the command failed (printed to stderr; exit status 1); None if it succeeded.
    folder : StudyFolder, optional
        The folder a study wrote itself (commands with ``study=True``).
    """

    summary: dict[str, Any]
    report: str
    solver: dict[str, Any] | None = None
    write: Callable[[RunFolder], None] | None = None
    results: bool = False
    failure: str | None = None
    folder: StudyFolder | None = None


#: A progress bar (``tqdm``), or None for a command without one.
Bar = Any


@dataclass(frozen=True)
class Command:
    """One ``leap-opt`` command, declared.

    Attributes
    ----------
    name, help, description : str
        The command's name, its line in ``leap-opt --help`` and the text of its own ``--help``.
    add_arguments : callable
        Adds its options to its parser (``--out`` and ``--json`` among them).
    load : callable
        ``load(args) -> Job``: reads and checks the inputs (``InputError`` for bad input).
    run : callable
        ``run(job, args, bar) -> Outcome``: does the work, reporting to ``bar`` (a ``tqdm``
        bar, None without ``progress``).
    progress : (str, str), optional
        The progress bar's label and unit; None: no bar.
    study : bool
        The command's run creates and fills its own folder (a
        :class:`~leap_opt.io.StudyFolder`), rather than one the runner writes at the end.
    """

    name: str
    help: str
    description: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    load: Callable[[argparse.Namespace], Job]
    run: Callable[[Job, argparse.Namespace, Bar], Outcome]
    progress: tuple[str, str] | None = None
    study: bool = False


def execute(command: Command, args: argparse.Namespace) -> int:
    """Run ``command`` with the parsed ``args``; its exit status (0, or 1 when it failed).

    An existing ``--out`` is refused after the inputs are loaded and before any work; the run
    folder is written under a temporary name and renamed when whole (:class:`RunFolder`).
    """
    job = command.load(args)
    run = None if command.study else RunFolder(command.name, args.out)  # refuses an existing --out
    with _progress_bar(command.progress, job.total) as bar:
        outcome = command.run(job, args, bar)
    folder: RunFolder | StudyFolder
    if run is None:
        assert outcome.folder is not None, "a study's run gives its folder"
        folder = outcome.folder
    else:
        assert outcome.write is not None and outcome.solver is not None
        with run:
            outcome.write(run)
            run.write_manifest(command.name, job.inputs, outcome.solver,
                               results=outcome.summary if outcome.results else None)
        folder = run
    _show(args, outcome.summary, outcome.report, folder)
    if outcome.failure is not None:
        print(outcome.failure, file=sys.stderr)
        return 1
    return 0


def _progress_bar(progress: tuple[str, str] | None,
                  total: int | None) -> contextlib.AbstractContextManager[Bar]:
    """A ``tqdm`` bar on stderr labelled and counted as ``progress`` says (shown only on a
    terminal, removed when done), or a context of None for no ``progress``."""
    if progress is None:
        return contextlib.nullcontext()
    label, unit = progress
    return tqdm(total=total, desc=label, unit=unit, file=sys.stderr, disable=None, leave=False)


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
