"""Parameter sweeps: the paper's Fig. 4 (steady hop height vs spring stiffness and damping).

A sweep problem file (``problems/*.yaml``) names the stiffness grid, the damping ratios and the
trial length. Points run in parallel worker processes; each worker builds its integrators once
and reuses them for all its points. A point that fails is recorded with its status and the sweep
carries on.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Protocol

import numpy as np

from .errors import LeapOptError
from .controllers import BangBang
from .hybrid import HybridState
from .integration import PRECISE_TOLERANCES, SIMULATION_TOLERANCES, Integration, prepared
from .io import shipped_file
from .model import Model
from .orbit import periodic_orbit
from .schema import Config, check, read_config
from .simulation import simulate


#: How a point's height is found: the paper's long simulation, or the periodic orbit (faster
#: and more accurate; where no stable period-1 orbit exists it falls back to the simulation).
METHODS = ("simulate", "orbit")


@dataclass(frozen=True)
class StiffnessGrid(Config):
    """Equally spaced spring stiffnesses [N/m]."""

    start: float = field(metadata=check(gt=0))
    stop: float = field(metadata=check(gt=0))
    points: int = field(metadata=check(ge=1))

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.stop < self.start:
            raise ValueError(f"stop: must be >= start ({self.start:g}), got {self.stop:g}")

    def values(self) -> np.ndarray:
        """The stiffnesses [N/m]."""
        return np.linspace(self.start, self.stop, self.points)


@dataclass(frozen=True)
class SweepProblem(Config):
    """A stiffness x damping-ratio sweep of the steady-state hop height.

    ``method`` is ``simulate`` (the mean apex height over the second half of a
    ``duration_s`` trial, as the paper) or ``orbit`` (the periodic orbit's apex height).
    ``integrator`` says how every point integrates (unset tolerances: the simulation's, or the
    orbit's for ``method: orbit``). ``model`` is a model file path relative to the problem
    file; ``--model`` overrides it.
    """

    name: str
    stiffness_N_m: StiffnessGrid
    damping_ratios: tuple[float, ...] = field(metadata=check(ge=0, min_len=1))
    duration_s: float = field(default=10.0, metadata=check(gt=0))
    integrator: Integration = field(default_factory=Integration)
    method: str = field(default="simulate", metadata=check(choices=METHODS))
    model: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.method == "orbit" and self.integrator.method != "cvodes":
            raise ValueError("integrator.method: periodic orbits integrate with cvodes (forward "
                             f"sensitivities), not {self.integrator.method}")


#: Model fields a sweep sets at every point (an override of them would be ignored).
SWEPT_FIELDS = ("spring.stiffness_N_m", "spring.damping_ratio", "spring.damping_N_s_m")

#: The shipped default problem: the paper's Fig. 4.
DEFAULT_PROBLEM = shipped_file("problems", "fig4_sweep.yaml")


def load_sweep_problem(path: str | Path | None = None) -> tuple[SweepProblem, Path]:
    """Read and validate a sweep problem file (the shipped Fig. 4 sweep by default).

    Returns the problem and the path it was read from.
    """
    return read_config(SweepProblem, path, DEFAULT_PROBLEM)


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep: its height, how it was found (``method``) and its status."""

    stiffness_N_m: float
    damping_ratio: float
    height_m: float
    status: str
    method: str
    wall_time_s: float


@dataclass(frozen=True)
class SweepResult:
    """All points of a sweep, in grid order, and the best stiffness per damping ratio;
    ``integration`` is how they were integrated (engine and tolerances resolved)."""

    problem: SweepProblem
    model: Model
    points: list[SweepPoint]
    wall_time_s: float
    workers: int
    integration: Integration

    def best(self) -> list[dict[str, float]]:
        """Per damping ratio, the grid point of greatest height among those that succeeded."""
        rows = []
        for ratio in self.problem.damping_ratios:
            ok = [p for p in self.points if p.damping_ratio == ratio and p.status == "ok"]
            if ok:
                top = max(ok, key=lambda p: p.height_m)
                rows.append({"damping_ratio": ratio, "stiffness_N_m": top.stiffness_N_m,
                             "height_m": top.height_m})
        return rows

    @property
    def failures(self) -> int:
        """Number of points that did not succeed."""
        return sum(p.status != "ok" for p in self.points)


def _run_batch(model: Model, batch: list[tuple[float, float]], problem: SweepProblem,
               progress: Callable[[int], Any] | None = None) -> list[SweepPoint]:
    """Points in order; orbits are continued along the stiffness: each starts from the
    previous stable orbit's apex, or the line through the two before it (secant predictor)."""
    points, solved = [], []  # the stable orbits so far, with (stiffness, damping ratio)
    for stiffness, ratio in batch:
        started = time.perf_counter()
        design = model.with_spring(stiffness, ratio)
        try:
            if problem.method == "orbit":
                previous = solved[-1][1] if solved else None
                orbit = periodic_orbit(
                    design, fallback_duration_s=problem.duration_s,
                    integration=problem.integrator, gradient_fields=(),
                    start=_predicted_start(solved, (stiffness, ratio)),
                    start_jacobian=previous.return_map_jacobian if previous else None)
                if orbit.stable:  # warm starts from stable ones only
                    solved.append(((stiffness, ratio), orbit))
                height = orbit.apex_height_m
                method = "orbit" if orbit.stable else f"simulate ({orbit.status} orbit)"
            else:
                # the apexes are events: no output grid is needed for the height
                height = simulate(design, duration=problem.duration_s,
                                  integration=problem.integrator,
                                  output_interval_s=problem.duration_s).steady_state_height_m
                method = "simulate"
            status = "ok"
        except (LeapOptError, RuntimeError, ValueError) as exc:  # recorded; the sweep goes on
            height, status, method = float("nan"), f"failed: {exc}", problem.method
        points.append(SweepPoint(stiffness, ratio, height, status, method,
                                 time.perf_counter() - started))
        if progress:
            progress(1)
    return points


def _predicted_start(solved: list[tuple[tuple[float, float], Any]],
                     point: tuple[float, float]) -> HybridState | None:
    """An apex state to start ``point``'s orbit from: the last stable orbit's apex, moved
    along the line through the two before (same damping ratio and discrete state)."""
    if not solved:
        return None
    (key_b, b) = solved[-1]
    if len(solved) < 2 or solved[-2][0][1] != point[1] or key_b[1] != point[1]:
        return b.start
    (key_a, a) = solved[-2]
    same = (a.start.contacts, a.start.branch) == (b.start.contacts, b.start.branch)
    if not same or key_b[0] == key_a[0]:
        return b.start
    step = (point[0] - key_b[0]) / (key_b[0] - key_a[0])
    x = b.start.x + step * (b.start.x - a.start.x)
    return HybridState(x, b.start.contacts, b.start.armed, b.start.branch)


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes, forked where the platform can (the built integrators
    and the imported modules come along), else spawned."""
    context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
    return ProcessPoolExecutor(max_workers=workers, mp_context=context)


def run_sweep(problem: SweepProblem, model: Model, *, workers: int | None = None,
              progress: Callable[[int], Any] | None = None) -> SweepResult:
    """Simulate every (stiffness, damping ratio) point of ``problem``.

    Parameters
    ----------
    problem : SweepProblem
        Grid, damping ratios, trial length and integrator.
    model : Model
        The model whose spring is varied.
    workers : int, optional
        Worker processes; all available cores by default. 1 runs in this process.
    progress : callable, optional
        Called with the number of points just finished (for a progress bar).

    Returns
    -------
    SweepResult
        Points in grid order (damping ratio major), failures included with their status.
    """
    workers = workers or default_workers()
    grid = [(float(k), float(z)) for z in problem.damping_ratios
            for k in problem.stiffness_N_m.values()]
    started = time.perf_counter()
    tolerances = PRECISE_TOLERANCES if problem.method == "orbit" else SIMULATION_TOLERANCES
    integration = prepared(problem.integrator, tolerances,
                           len(model.coil.force_constant_profile), BangBang)
    if workers == 1:
        points = _run_batch(model, grid, problem, progress)
    else:
        # small batches: few messages between processes, yet a smooth progress bar; longer
        # ones for orbits, which are continued along the stiffness within a batch (each batch
        # begins with a simulation to find its first orbit)
        size = 25 if problem.method == "orbit" else 4
        batches = [grid[i:i + size] for i in range(0, len(grid), size)]
        done: dict[tuple[float, float], SweepPoint] = {}
        with worker_pool(workers) as pool:
            futures = [pool.submit(_run_batch, model, b, problem) for b in batches]
            for future in as_completed(futures):
                for point in future.result():
                    done[(point.stiffness_N_m, point.damping_ratio)] = point
                if progress:
                    progress(len(future.result()))
        points = [done[key] for key in grid]
    return SweepResult(problem, model, points, time.perf_counter() - started, workers,
                       integration)


class NamesModelFile(Protocol):
    """A problem (sweep, co-design) that may name a model file relative to itself."""

    model: str | None


def resolve_model_path(problem: NamesModelFile, problem_path: Path) -> Path | None:
    """The model file a problem names, relative to the problem file (``None`` if none)."""
    if problem.model is None:
        return None
    return (problem_path.parent / problem.model).resolve()


def sweep_rows(points: Iterable[SweepPoint]) -> dict[str, list[Any]]:
    """Columns of ``sweep.csv``."""
    points = list(points)
    return {
        "stiffness_N_m": [p.stiffness_N_m for p in points],
        "damping_ratio": [p.damping_ratio for p in points],
        "height_m": [p.height_m for p in points],
        "status": [p.status for p in points],
        "method": [p.method for p in points],
        "wall_time_s": [p.wall_time_s for p in points],
    }
