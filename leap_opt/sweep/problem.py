"""The sweep problem file: its schema (axes, samples, the Fig. 4 form), loading it, and the
checks of its fields against the model before any work."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..errors import InputError
from ..integration import Integration
from ..io import shipped_file
from ..model import Model, check_number_field, field_value, model_from_dict
from ..schema import Config, ProblemFile, check, check_field_value, read_config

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
    """A study of the steady hop over model fields (see :mod:`leap_opt.sweep`).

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
