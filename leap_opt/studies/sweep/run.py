"""Running a study: points in batches (orbits continued along the first axis), on worker
processes or a Dask cluster, into a study folder that a stopped run resumes."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ...control.controllers import BangBang
from ...core.hopper import shape_of
from ...errors import InputError, Interrupted, LeapOptError, first_interrupt_only
from ...core.hybrid import HybridState
from ...engines.integration import PRECISE_TOLERANCES, SIMULATION_TOLERANCES, Integration, prepared
from ...io import StudyFolder, to_json
from ...hoppers.leap.model import Model, with_fields
from ...analysis.orbit import Orbit, periodic_orbit
from ..pool import default_workers, run_tasks
from ...schema import to_dict
from ...analysis.simulation import simulate
from ...status import Status
from .problem import PERIOD_2_METHOD, SweepProblem, study_model
from .result import SweepPoint, SweepResult, points_from_rows, sweep_rows


def _predicted_start(solved: list[tuple[tuple[float, ...], Orbit]],
                     values: tuple[float, ...]) -> HybridState | None:
    """An apex state to start a point's orbit from: the last stable orbit's apex, moved along
    the line through the two before it when the three differ in the first field alone
    (orbits of one period, in the same discrete state)."""
    if not solved:
        return None
    key_b, b = solved[-1]
    if len(solved) < 2 or solved[-2][0][1:] != values[1:] or key_b[1:] != values[1:]:
        return b.start
    key_a, a = solved[-2]
    same = (a.hops, a.start.flags, a.start.branch) == (b.hops, b.start.flags, b.start.branch)
    if not same or key_b[0] == key_a[0]:
        return b.start
    step = (values[0] - key_b[0]) / (key_b[0] - key_a[0])
    x = b.start.x + step * (b.start.x - a.start.x)
    return replace(b.start, x=x)


def run_batch(model: Model, problem: SweepProblem,
              batch: Sequence[tuple[int, tuple[float, ...]]]) -> list[SweepPoint]:
    """The points of ``batch`` (``(index, values)`` each), in order: the unit of work a worker
    is given. Orbits are continued from the batch's earlier stable ones."""
    points, solved = [], []
    fields = problem.fields
    for index, values in batch:
        started = time.perf_counter()
        nan = math.nan
        energy = period = multiplier = nan
        fallback = ""  # why an orbit point's height is a simulation average
        try:
            design = with_fields(model, dict(zip(fields, values)))
            if problem.method == "orbit":
                previous = solved[-1][1] if solved else None
                # the neighbour's period first (a soft spring's hops alternate: period 2)
                orbit = periodic_orbit(
                    design, fallback_duration_s=problem.duration_s,
                    integration=problem.integrator, gradient_fields=(),
                    start=_predicted_start(solved, values),
                    start_jacobian=previous.return_map_jacobian if previous else None,
                    periods=(2, 1) if previous and previous.hops == 2 else (1, 2))
                if orbit.stable:  # warm starts from stable ones only
                    solved.append((values, orbit))
                    multiplier = float(np.abs(orbit.floquet_multipliers).max())
                    method = "orbit" if orbit.hops == 1 else PERIOD_2_METHOD
                else:  # the orbit's outcome says why, its message how (a stall, say)
                    method, fallback = f"simulate ({orbit.outcome})", orbit.message
                height = orbit.apex_height_m
                energy = orbit.electrical_energy_per_hop_J
                period = orbit.hop_period_s
            else:
                # the apexes are events: no output grid is needed for the steady values
                run = simulate(design, duration=problem.duration_s,
                               integration=problem.integrator,
                               output_interval_s=problem.duration_s)
                height, energy, period = (run.steady_state_height_m, run.steady_energy_per_hop_J,
                                          run.steady_period_s)
                method = "simulate"
            status, message = Status.OK, fallback
        except InputError as exc:  # an invalid point (a sample outside a field's range)
            height, method = nan, problem.method
            status, message = Status.FAILED, f"invalid point: {exc.field}: {exc.message}"
        except (LeapOptError, RuntimeError, ValueError) as exc:  # recorded; the study goes on
            height, method = nan, problem.method
            status, message = Status.FAILED, str(exc)
        points.append(SweepPoint(
            index=index, values=tuple(float(v) for v in values), height_m=height,
            energy_per_hop_J=energy, period_s=period, floquet_multiplier=multiplier,
            status=status, message=message, method=method,
            wall_time_s=time.perf_counter() - started))
    return points


def batches(problem: SweepProblem, values: np.ndarray,
            todo: Iterable[int]) -> list[list[tuple[int, tuple[float, ...]]]]:
    """The points ``todo`` (indices into ``values``) in batches: a few simulations each (few
    messages between processes, yet a smooth progress bar), or up to 34 orbits along the first
    axis (continued one from another; each batch begins with a simulation to find its first
    orbit, which costs about four continued ones), each run of consecutive points along it
    split into batches of equal size. The partition depends on the problem and ``todo``
    alone."""
    along = problem.method == "orbit" and problem.samples is None
    runs: list[list[tuple[int, tuple[float, ...]]]] = []  # of consecutive points
    for i in sorted(todo):
        point = (i, tuple(float(v) for v in values[i]))
        last = runs[-1] if runs else None
        if last is None or last[-1][0] != i - 1 or (along and last[-1][1][1:] != point[1][1:]):
            runs.append([point])
        else:
            last.append(point)
    out = []
    for run in runs:
        if along:  # equal batches of at most 34
            count = -(-len(run) // 34)
            edges = [len(run) * b // count for b in range(count + 1)]
        else:
            edges = [*range(0, len(run), 4), len(run)]
        out.extend(run[a:b] for a, b in zip(edges, edges[1:]))
    return out


def sweep_integration(problem: SweepProblem, model: Model) -> Integration:
    """How ``problem``'s points integrate, engine and tolerances resolved (the solver is
    built here, before any worker starts)."""
    tolerances = PRECISE_TOLERANCES if problem.method == "orbit" else SIMULATION_TOLERANCES
    return prepared(problem.integrator, tolerances, shape_of(model), BangBang)


def run_sweep(problem: SweepProblem, model: Model, *, workers: int | None = None,
              scheduler: str | None = None, done: Sequence[SweepPoint] = (),
              on_points: Callable[[list[SweepPoint]], Any] | None = None) -> SweepResult:
    """Every point of ``problem`` that is not ``done`` yet.

    Parameters
    ----------
    problem : SweepProblem
        Axes or samples, the trial length, the method and the integrator.
    model : Model
        The model whose fields are varied (the problem's ``model_overrides`` applied to it).
    workers : int, optional
        Worker processes; all available cores by default. 1 runs in this process.
    scheduler : str, optional
        A Dask scheduler's address, or ``local``, to run on instead (``problem.scheduler`` by
        default).
    done : sequence of SweepPoint
        Points of an earlier run of the same problem to keep (a resumed study).
    on_points : callable, optional
        Called with each batch of new points as it finishes (to record them, or for a progress
        bar).

    Returns
    -------
    SweepResult
        Every point in study order, failures included with their status.

    Raises
    ------
    Interrupted
        On Ctrl-C, once the workers are stopped; the points finished before reached
        ``on_points``.
    """
    workers = workers or default_workers()
    scheduler = scheduler or problem.scheduler
    started = time.perf_counter()
    model = study_model(problem, model)
    values = problem.points(model)
    kept = {p.index: p for p in done}
    integration = sweep_integration(problem, model)
    todo = batches(problem, values, (i for i in range(len(values)) if i not in kept))

    def finished(_: int, points: list[SweepPoint]) -> None:
        kept.update((p.index, p) for p in points)
        if on_points is not None:
            on_points(points)

    ran_on = [workers]
    resolved = replace(problem, integrator=integration)  # the same on every worker
    run_tasks(run_batch, [(model, resolved, batch) for batch in todo], workers=workers,
              scheduler=scheduler, on_result=finished, on_start=ran_on.append)
    points = [kept[i] for i in range(len(values))]
    return SweepResult(problem, model, points, time.perf_counter() - started, ran_on[-1],
                       integration)


def run_study(problem: SweepProblem, model: Model, inputs: dict[str, Any], *,
              out: str | Path | None = None, resume: str | Path | None = None,
              workers: int | None = None,
              progress: Callable[[int, int], Any] | None = None
              ) -> tuple[SweepResult, StudyFolder]:
    """:func:`run_sweep` into a study folder that survives being stopped: ``sweep.csv``
    grows batch by batch, the manifest says whether the study is complete, and a stopped
    or killed study is continued with ``resume``. At the end the folder holds the table in
    study order, ``sweep.png`` and the manifest with
    :meth:`~leap_opt.studies.sweep.result.SweepResult.summary`.

    Parameters
    ----------
    problem, model : SweepProblem, Model
        What to run (the model before :func:`~leap_opt.studies.sweep.problem.study_model`).
    inputs : dict
        The manifest's ``inputs`` (files, overrides, the resolved model and problem).
    out : str or Path, optional
        The folder to create (default: a new one under ``results/``).
    resume : str or Path, optional
        A stopped study's folder to continue instead; it must have run the same problem and
        model with the same integrator settings.
    workers : int, optional
        Worker processes (:func:`run_sweep`).
    progress : callable, optional
        ``progress(points, total)``: at the start with the points already done (a resumed
        study's, else 0), then with the number of points each finished batch adds; ``total``
        is the study's size.

    Returns
    -------
    SweepResult, StudyFolder
        The whole study and its folder.

    Raises
    ------
    InputError
        ``out`` naming another folder than ``resume``, or a ``resume`` folder of another
        study.
    Interrupted
        On Ctrl-C, after the manifest is marked incomplete; the message says how to resume.
    """
    model = study_model(problem, model)
    integration = to_dict(sweep_integration(problem, model))
    done: list[SweepPoint] = []
    if resume is not None:
        # the stopped command with --resume added (as Ctrl-C's line says) names the same folder
        if out is not None and Path(out).resolve() != Path(resume).resolve():
            raise InputError("--out", str(out), f"--resume continues {resume}: give one folder")
        folder, record = StudyFolder.reopen(resume)
        _same_study(record, inputs, integration, Path(resume))
        done = points_from_rows(problem, folder.read_csv("sweep.csv"))
    else:
        folder = StudyFolder.create("sweep", out)
    total = len(problem.points(model))
    if progress is not None:
        progress(len(done), total)
    solver = {"method": problem.method, **integration, "points": total,
              "scheduler": problem.scheduler}
    folder.write_manifest("sweep", inputs, solver, status="running")

    def keep(points: list[SweepPoint]) -> None:
        folder.append_csv("sweep.csv", sweep_rows(problem, points))
        if progress is not None:
            progress(len(points), total)


    with first_interrupt_only():  # a second Ctrl-C does not stop the folder's clean-up
        try:
            result = run_sweep(problem, model, workers=workers, done=done, on_points=keep)
        except Interrupted:
            kept = len(folder.read_csv("sweep.csv"))
            folder.write_manifest("sweep", inputs, solver, status="incomplete")
            raise Interrupted(f"interrupted: kept {kept} of {total} points in {folder.path}; "
                              f"the same command with --resume {folder.path} goes on") from None
        except BaseException:  # it could not start (no Dask, no scheduler): no empty folder
            folder.abandon()
            raise
    folder.write_csv("sweep.csv", sweep_rows(problem, result.points))  # in study order
    from ...viz.plots import plot_sweep
    plot_sweep(result, folder.file("sweep.png"))
    solver.update(failures=result.failures, workers=result.workers,
                  wall_time_s=result.wall_time_s)
    folder.write_manifest("sweep", inputs, solver, results=result.summary(), status="complete")
    return result, folder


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

