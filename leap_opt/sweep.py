"""Parameter studies: sweeps over any model fields (the paper's Fig. 4 among them) and Monte
Carlo samples of uncertain ones.

A sweep problem file (``problems/*.yaml``) names either **axes**, model fields each with its
values (a list, or ``start``/``stop``/``points`` spaced linearly or logarithmically), swept as
a grid, the first axis fastest; or **samples**: ``count`` draws of uncertain fields (uniform,
normal or lognormal, each seeded), at random or as a Latin hypercube. The paper's Fig. 4 form,
``stiffness_N_m: {start, stop, points}`` with ``damping_ratios: [...]``, is two axes.

Every point is a model with those fields set; its steady hop is found by a ``duration_s``
simulation (the mean apex of the hops over its second half, as the paper, in whole periods and
without ground bounces: :mod:`leap_opt.steady`) or as the periodic orbit (``method: orbit``: of
one hop, or of two where soft springs alternate a high and a low hop; the simulation where there
is neither, its ``method`` saying why: an unstable orbit, or none converged), with the energy
per hop and the period, and for orbits the largest Floquet multiplier. A point that fails (an
invalid sample, a solver failure) is recorded with its status and the study carries on.

Points run in batches on worker processes or a Dask cluster (:mod:`leap_opt.pool`); a batch is
the same whatever runs it, and so are its results, bit for bit. Orbits are continued along
the first axis within a batch. Results reach the caller batch by batch as they finish, so a
study that is stopped keeps them and can be resumed (``leap-opt sweep --resume``).
"""

from __future__ import annotations

import collections
import itertools
import json
import math
import signal
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .controllers import BangBang
from .errors import InputError, Interrupted, LeapOptError
from .hybrid import HybridState
from .integration import PRECISE_TOLERANCES, SIMULATION_TOLERANCES, Integration, prepared
from .io import StudyFolder, data_frame, shipped_file, to_json
from .hopper import shape_of
from .model import Model, check_number_field, field_value, model_from_dict, with_fields
from .orbit import Orbit, periodic_orbit
from .pool import default_workers, run_tasks
from .schema import Config, ProblemFile, check, check_field_value, read_config, to_dict
from .simulation import simulate
from .status import Status

if TYPE_CHECKING:  # pandas is imported where it is used
    import pandas as pd

#: How a point's height is found: the paper's long simulation, or the periodic orbit (more
#: accurate; of period 1 or 2; where neither is stable it falls back to the simulation).
METHODS = ("simulate", "orbit")
#: A point's ``method`` when its steady hop is a period-2 orbit (a high and a low hop).
PERIOD_2_METHOD = "orbit (period 2)"
SPACINGS = ("linear", "log")
DISTRIBUTIONS = ("uniform", "normal", "lognormal")
#: How samples fill the unit cube before each field's inverse distribution: independently
#: at random, or as a Latin hypercube (every field's range cut into ``count`` equal-probability
#: strata, one sample in each).
DESIGNS = ("random", "latin-hypercube")
#: Quantiles reported of a sampled study's heights.
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


@dataclass(frozen=True)
class StiffnessGrid(Config):
    """Equally spaced spring stiffnesses [N/m] (the Fig. 4 form of a stiffness axis)."""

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
class Axis(Config):
    """A model field swept over ``values``, or over ``points`` values from ``start`` to
    ``stop`` (both included), spaced ``linear``-ly or ``log``-arithmically."""

    path: str
    values: tuple[float, ...] | None = field(default=None, metadata=check(min_len=1))
    start: float | None = None
    stop: float | None = None
    points: int | None = field(default=None, metadata=check(ge=1))
    spacing: str = field(default="linear", metadata=check(choices=SPACINGS))

    def __post_init__(self) -> None:
        super().__post_init__()
        ranged = (self.start, self.stop, self.points)
        if self.values is None and None in ranged:
            raise ValueError("values: give values, or start, stop and points")
        if self.values is not None and any(v is not None for v in ranged):
            raise ValueError("values: give values or start, stop and points, not both")
        if self.spacing == "log" and self.values is None and min(self.start, self.stop) <= 0:
            raise ValueError("start: a log spacing needs start and stop > 0")

    def grid(self) -> np.ndarray:
        """The axis's values."""
        if self.values is not None:
            return np.array(self.values, dtype=float)
        if self.spacing == "log":
            return np.geomspace(self.start, self.stop, self.points)
        return np.linspace(self.start, self.stop, self.points)


@dataclass(frozen=True)
class Uncertain(Config):
    """A model field drawn at random: ``uniform`` on [``low``, ``high``]; ``normal`` with
    ``mean`` (the model's value if not given) and ``std``, or ``relative_std`` (a share of the
    mean); ``lognormal`` with ``median`` (the model's value if not given) and ``sigma``, the
    standard deviation of its logarithm."""

    path: str
    distribution: str = field(metadata=check(choices=DISTRIBUTIONS))
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = field(default=None, metadata=check(ge=0))
    relative_std: float | None = field(default=None, metadata=check(ge=0))
    median: float | None = field(default=None, metadata=check(gt=0))
    sigma: float | None = field(default=None, metadata=check(ge=0))

    #: the parameters each distribution takes: (required, optional)
    PARAMETERS: ClassVar[dict[str, tuple[tuple[str, ...], tuple[str, ...]]]] = {
                  "uniform": (("low", "high"), ()),
                  "normal": ((), ("mean", "std", "relative_std")),
                  "lognormal": (("sigma",), ("median",))}

    def __post_init__(self) -> None:
        super().__post_init__()
        required, optional = self.PARAMETERS[self.distribution]
        for name in required:
            if getattr(self, name) is None:
                raise ValueError(f"{name}: a {self.distribution} distribution needs it")
        for name in ("low", "high", "mean", "std", "relative_std", "median", "sigma"):
            if name not in required + optional and getattr(self, name) is not None:
                raise ValueError(f"{name}: not a parameter of a {self.distribution} "
                                 f"distribution ({', '.join(required + optional)})")
        if self.distribution == "uniform" and not self.high > self.low:
            raise ValueError(f"high: must be > low ({self.low:g}), got {self.high:g}")
        if self.distribution == "normal" and (self.std is None) == (self.relative_std is None):
            raise ValueError("std: give exactly one of std and relative_std")

    def draw(self, unit: np.ndarray, nominal: float) -> np.ndarray:
        """Values with this distribution at the probabilities ``unit`` (in (0, 1)), the
        model's value being ``nominal``."""
        from scipy.special import ndtri  # the standard normal's inverse CDF
        if self.distribution == "uniform":
            return self.low + unit * (self.high - self.low)
        if self.distribution == "normal":
            mean = nominal if self.mean is None else self.mean
            std = self.std if self.std is not None else self.relative_std * abs(mean)
            return mean + std * ndtri(unit)
        median = nominal if self.median is None else self.median
        return median * np.exp(self.sigma * ndtri(unit))


@dataclass(frozen=True)
class Samples(Config):
    """``count`` draws of the ``fields``, seeded by ``seed``, filling the unit cube by the
    ``design`` (:data:`DESIGNS`)."""

    count: int = field(metadata=check(ge=1))
    fields: tuple[Uncertain, ...] = field(metadata=check(min_len=1))
    seed: int = 0
    design: str = field(default="random", metadata=check(choices=DESIGNS))

    def table(self, model: Model) -> np.ndarray:
        """The samples, one row each, one column per field."""
        d = len(self.fields)
        if self.design == "latin-hypercube":
            from scipy.stats import qmc
            unit = qmc.LatinHypercube(d=d, seed=np.random.default_rng(self.seed)).random(
                self.count)
        else:
            unit = np.random.default_rng(self.seed).random((self.count, d))
        unit = np.clip(unit, 1e-12, 1 - 1e-12)  # the inverse CDFs are infinite at 0 and 1
        return np.column_stack([f.draw(unit[:, j], float(field_value(model, f.path)))
                                for j, f in enumerate(self.fields)])


@dataclass(frozen=True)
class SweepProblem(ProblemFile):
    """A study of the steady hop over model fields (see the module docstring).

    Attributes
    ----------
    axes : tuple of Axis
        The fields swept as a grid (the first varies fastest).
    samples : Samples, optional
        Instead of axes: random draws of uncertain fields.
    stiffness_N_m, damping_ratios
        The Fig. 4 form: axes ``spring.stiffness_N_m`` and ``spring.damping_ratio`` (before
        any other axes).
    duration_s : float
        Trial length [s] (``method: simulate``, and orbits' fallback simulations).
    integrator : Integration
        How every point integrates (unset tolerances: the simulation's, or the orbit's for
        ``method: orbit``).
    method : {"simulate", "orbit"}
        How a point's steady hop is found.
    required_height_m : float, optional
        A height to reach: a sampled study reports the probability of reaching it.
    scheduler : str, optional
        A Dask scheduler's address, or ``local``, to run the points on (``--scheduler``).
    model_overrides : tuple of str
        ``PATH=VALUE`` settings of the model for the whole study (like ``--set``; the
        co-designed spring of a Monte Carlo study, say).
    model : str, optional
        A model file relative to the problem file (``--model`` overrides it).
    """

    name: str
    axes: tuple[Axis, ...] = ()
    samples: Samples | None = None
    stiffness_N_m: StiffnessGrid | None = None
    damping_ratios: tuple[float, ...] | None = field(default=None,
                                                     metadata=check(ge=0, min_len=1))
    duration_s: float = field(default=10.0, metadata=check(gt=0))
    integrator: Integration = field(default_factory=Integration)
    method: str = field(default="simulate", metadata=check(choices=METHODS))
    required_height_m: float | None = field(default=None, metadata=check(gt=0))
    scheduler: str | None = None
    model_overrides: tuple[str, ...] = ()
    model: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if (self.stiffness_N_m is None) != (self.damping_ratios is None):
            raise ValueError("damping_ratios: the Fig. 4 form gives stiffness_N_m and "
                             "damping_ratios together")
        if self.samples is not None and self.all_axes:
            raise ValueError("samples: give samples or axes, not both")
        if self.samples is None and not self.all_axes:
            raise ValueError("axes: give axes (or stiffness_N_m with damping_ratios) or samples")
        paths = self.fields
        twice = sorted({p for p in paths if paths.count(p) > 1})
        if twice:
            raise ValueError(f"axes: {', '.join(twice)} appears twice")
        if self.method == "orbit" and self.integrator.method != "cvodes":
            raise ValueError("integrator.method: periodic orbits integrate with cvodes (forward "
                             f"sensitivities), not {self.integrator.method}")

    @property
    def all_axes(self) -> tuple[Axis, ...]:
        """The axes, the Fig. 4 form's first."""
        fig4: tuple[Axis, ...] = ()
        if self.stiffness_N_m is not None:
            grid = self.stiffness_N_m
            fig4 = (Axis("spring.stiffness_N_m", start=grid.start, stop=grid.stop,
                         points=grid.points),
                    Axis("spring.damping_ratio", values=self.damping_ratios))
        return fig4 + self.axes

    @property
    def fields(self) -> list[str]:
        """The model fields a point sets, in column order."""
        if self.samples is not None:
            return [f.path for f in self.samples.fields]
        return [axis.path for axis in self.all_axes]

    def points(self, model: Model) -> np.ndarray:
        """Every point's field values, one row each, in study order."""
        if self.samples is not None:
            return self.samples.table(model)
        grids = [axis.grid() for axis in self.all_axes]
        rows = itertools.product(*reversed(grids))  # the first axis fastest
        return np.array([row[::-1] for row in rows], dtype=float)


#: The shipped default problem: the paper's Fig. 4.
DEFAULT_PROBLEM = shipped_file("problems", "fig4_sweep.yaml")


def load_sweep_problem(path: str | Path | None = None) -> tuple[SweepProblem, Path]:
    """Read and validate a sweep problem file (the shipped Fig. 4 sweep by default).

    Returns the problem and the path it was read from.
    """
    return read_config(SweepProblem, path, DEFAULT_PROBLEM)


def study_model(problem: SweepProblem, model: Model) -> Model:
    """``model`` with the problem's ``model_overrides`` applied (what every point starts
    from)."""
    if not problem.model_overrides:
        return model
    overridden = model_from_dict(model.to_dict(), "<model>", problem.model_overrides,
                                 model_class=type(model))
    return replace(overridden, source=model.source)


def check_fields(problem: SweepProblem, source: str, model_class: type = Model) -> None:
    """Every field the problem sets is a number field of the model (of ``model_class``, the
    schema of the study's model), none is also among its
    ``model_overrides``, and every value of a grid axis lies in its field's domain (the bound
    the model schema gives it: a stiffness > 0, say); ``InputError`` naming ``source`` and the
    entry otherwise, before any work. Random samples that fall outside a domain are not
    refused here: they are recorded as failed points."""
    fixed = {item.partition("=")[0].strip() for item in problem.model_overrides}
    for path in problem.fields:
        if path in fixed:
            raise InputError(source, "model_overrides", f"{path} is what the study varies")
    where = "samples.fields" if problem.samples is not None else "axes"
    offset = 0 if problem.samples is not None or problem.stiffness_N_m is None else 2
    for i, path in enumerate(problem.fields):
        check_number_field(path, source, f"{where}[{i - offset}].path", model_class)
    for i, axis in enumerate(problem.axes):
        given = ({f"values[{j}]": v for j, v in enumerate(axis.values)}
                 if axis.values is not None else {"start": axis.start, "stop": axis.stop})
        for entry, value in given.items():  # a range's values lie between its ends
            try:
                check_field_value(model_class, axis.path, value)
            except ValueError as exc:
                raise InputError(source, f"axes[{i}].{entry}", str(exc)) from None


@dataclass(frozen=True)
class SweepPoint:
    """One point of a study: its field values (in the problem's ``fields`` order), steady hop
    and how it was found.

    Attributes
    ----------
    index : int
        Its place in the study.
    values : tuple of float
        The fields it sets.
    height_m : float
        Steady apex height (ground clearance) [m], the mean over a period-2 orbit's two hops;
        NaN if it failed.
    energy_per_hop_J, period_s : float
        Electrical energy per hop [J] and the hop period [s], means over the steady hops (NaN
        where unknown).
    floquet_multiplier : float
        The largest modulus of the orbit's Floquet multipliers, of its whole period (NaN for a
        simulation).
    status : Status
        ``ok`` or ``failed``.
    message : str
        Why it failed; for ``ok``, empty, or why an orbit point was simulated (the orbit
        solver's message: ``Newton stalled at ...``, say).
    method : str
        ``simulate``, ``orbit``, ``orbit (period 2)``, or for an orbit's fallback
        ``simulate (<outcome>)``: ``simulate (orbit not converged)``, ``simulate (unstable
        orbit)`` or ``simulate (no flight)`` (:data:`~leap_opt.orbit.ORBIT_OUTCOMES`).
    wall_time_s : float
        Time to compute it [s].
    """

    index: int
    values: tuple[float, ...]
    height_m: float
    energy_per_hop_J: float
    period_s: float
    floquet_multiplier: float
    status: Status
    message: str
    method: str
    wall_time_s: float

    @property
    def period_2(self) -> bool:
        """Whether its steady hop is a period-2 orbit (:data:`PERIOD_2_METHOD`): a high and a
        low hop."""
        return self.method == PERIOD_2_METHOD


@dataclass(frozen=True)
class SweepResult:
    """Every point of a study in study order, how they were integrated (engine and
    tolerances resolved), and the best of each slice (:meth:`best`) or the distribution
    (:meth:`distribution`)."""

    problem: SweepProblem
    model: Model
    points: list[SweepPoint]
    wall_time_s: float
    workers: int
    integration: Integration

    def best(self) -> list[dict[str, float]]:
        """Along the first axis, the highest successful point of every combination of the
        other axes' values (per damping ratio for Fig. 4); none for samples."""
        if self.problem.samples is not None:
            return []
        fields = self.problem.fields
        rows = []
        for key, group in itertools.groupby(self.points, key=lambda p: p.values[1:]):
            ok = [p for p in group if p.status == Status.OK]
            if ok:
                top = max(ok, key=lambda p: p.height_m)
                rows.append({**dict(zip(fields[1:], key)), fields[0]: top.values[0],
                             "height_m": top.height_m})
        return rows

    def distribution(self) -> dict[str, Any]:
        """A sampled study's heights: how many succeeded, their mean, standard deviation and
        :data:`QUANTILES`, and the probability of reaching ``required_height_m`` (with a 95 %
        Wilson interval) if the problem names one."""
        heights = np.array([p.height_m for p in self.points if p.status == Status.OK])
        summary: dict[str, Any] = {"points": len(self.points), "ok": int(heights.size)}
        if heights.size:
            summary.update(mean_m=float(heights.mean()), std_m=float(heights.std(ddof=1))
                           if heights.size > 1 else math.nan,
                           quantiles_m={f"{q:g}": float(np.quantile(heights, q))
                                        for q in QUANTILES})
        required = self.problem.required_height_m
        if required is not None and heights.size:
            n, k = heights.size, int((heights >= required).sum())
            summary["required_height_m"] = required
            summary["probability"] = k / n
            from scipy.stats import binomtest
            interval = binomtest(k, n).proportion_ci(0.95, method="wilson")
            summary["probability_95"] = (interval.low, interval.high)
        return summary

    @property
    def failures(self) -> int:
        """Number of points that did not succeed."""
        return sum(p.status != Status.OK for p in self.points)

    def summary(self) -> dict[str, Any]:
        """What the manifest reports besides the points: failures, workers, wall time, and
        :meth:`best` for a grid or :meth:`distribution` for samples."""
        summary: dict[str, Any] = {"failures": self.failures, "workers": self.workers,
                                   "wall_time_s": self.wall_time_s}
        if self.problem.samples is not None:
            summary["distribution"] = self.distribution()
        else:
            summary["best"] = self.best()
        return summary

    def to_dict(self) -> dict[str, Any]:
        """What ``sweep --json`` prints: :meth:`summary` and every point (``point``, the
        fields by path, :data:`RESULT_COLUMNS`)."""
        table = sweep_rows(self.problem, self.points)
        points = [dict(zip(table, row)) for row in zip(*table.values())]
        return {**self.summary(), "points": points}

    def to_pandas(self) -> pd.DataFrame:
        """The table of ``sweep.csv`` as a DataFrame: one row per point."""
        return data_frame(sweep_rows(self.problem, self.points))

    def report(self) -> str:
        """The human summary ``sweep`` prints: the best of each slice, or the distribution
        (heights in mm)."""
        problem = self.problem
        lines = [f"{problem.name}: {self.model.label}, {len(self.points)} points on "
                 f"{self.workers} workers in {self.wall_time_s:.1f} s ({self.failures} failed)"]
        if problem.method == "orbit":
            ok = [p.method for p in self.points if p.status == Status.OK]
            simulated = collections.Counter(m[len("simulate ("):-1] for m in ok
                                            if m.startswith("simulate ("))
            why = ", ".join(f"{n} {outcome}" for outcome, n in sorted(simulated.items()))
            lines.append(f"  {ok.count('orbit')} period-1 orbits, "
                         f"{ok.count(PERIOD_2_METHOD)} period-2 orbits, "
                         f"{sum(simulated.values())} points simulated"
                         + (f" ({why})" if why else ""))
        if problem.samples is not None:
            d = self.distribution()
            if d["ok"]:
                q = d["quantiles_m"]
                lines.append(f"  steady hop over {d['ok']} samples: mean {1000 * d['mean_m']:.2f}"
                             f" mm, std {1000 * d['std_m']:.2f} mm; 5 / 50 / 95 %: "
                             f"{1000 * q['0.05']:.2f} / {1000 * q['0.5']:.2f} / "
                             f"{1000 * q['0.95']:.2f} mm")
            if "probability" in d:
                low, high = d["probability_95"]
                lines.append(f"  P(height >= {1000 * d['required_height_m']:.2f} mm) = "
                             f"{d['probability']:.3f} (95 %: {low:.3f} .. {high:.3f})")
            return "\n".join(lines)
        first, rest = problem.fields[0], problem.fields[1:]
        lines.append(f"  best along {first}" + (f" per {', '.join(rest)}" if rest else "") + ":")
        for row in self.best():
            where = ", ".join(f"{path} = {row[path]:g}" for path in rest)
            lines.append(f"    {where + ': ' if where else ''}{first} = {row[first]:g}, "
                         f"height {1000 * row['height_m']:.2f} mm")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"SweepResult({self.problem.name!r}, {len(self.points)} points, "
                f"{self.failures} failed, {self.wall_time_s:.1f} s)")

    def column(self, name: str) -> np.ndarray:
        """One column of the table, in study order: a field by its path (``spring.damping_ratio``)
        or a result (``height_m``, ``status``, ... :data:`RESULT_COLUMNS`)."""
        if name in self.problem.fields:
            j = self.problem.fields.index(name)
            return np.array([p.values[j] for p in self.points])
        return np.array([getattr(p, name) for p in self.points])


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
    study order, ``sweep.png`` and the manifest with :meth:`SweepResult.summary`.

    Parameters
    ----------
    problem, model : SweepProblem, Model
        What to run (the model before :func:`study_model`).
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


    try:
        result = run_sweep(problem, model, workers=workers, done=done, on_points=keep)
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
    from .plots import plot_sweep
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


#: Columns of ``sweep.csv`` after the fields (attributes of :class:`SweepPoint`).
RESULT_COLUMNS = ("height_m", "energy_per_hop_J", "period_s", "floquet_multiplier", "status",
                  "message", "method", "wall_time_s")


def sweep_rows(problem: SweepProblem, points: Iterable[SweepPoint]) -> dict[str, list[Any]]:
    """Columns of ``sweep.csv``: ``point`` (the index), the fields by path, then
    :data:`RESULT_COLUMNS`."""
    points = list(points)
    columns: dict[str, list[Any]] = {"point": [p.index for p in points]}
    for j, path in enumerate(problem.fields):
        columns[path] = [p.values[j] for p in points]
    for name in RESULT_COLUMNS:
        columns[name] = [getattr(p, name) for p in points]
    return columns


def points_from_rows(problem: SweepProblem, rows: Iterable[dict[str, str]]) -> list[SweepPoint]:
    """The points a ``sweep.csv`` holds (the inverse of :func:`sweep_rows`, for resuming)."""

    def number(text: str) -> float:
        return float(text) if text != "" else math.nan

    points = []
    for row in rows:
        values = tuple(number(row[path]) for path in problem.fields)
        points.append(SweepPoint(
            index=int(row["point"]), values=values, height_m=number(row["height_m"]),
            energy_per_hop_J=number(row["energy_per_hop_J"]), period_s=number(row["period_s"]),
            floquet_multiplier=number(row["floquet_multiplier"]), status=Status(row["status"]),
            message=row["message"], method=row["method"],
            wall_time_s=number(row["wall_time_s"])))
    return points
