"""Calibration: model fields fitted to measurements by weighted least squares
(``leap-opt calibrate``).

A calibration problem (``problems/calibrate_*.yaml``) names the model fields to fit (bounds, a
start, optionally a prior), fields fixed beforehand (values measured elsewhere) and datasets,
each a CSV file with unit-suffixed columns of one of the :data:`DATA_KINDS`:

``heights``
    steady hop heights against the spring: ``stiffness_N_m, height_m`` (optional
    ``damping_ratio``, ``weight``; repeated trials per spring allowed), the paper's Fig. 8.
    The model's height is its periodic orbit's apex, with exact gradients from the orbit's
    sensitivities.
``peak``
    where the height peaks over the stiffness and how high: ``stiffness_N_m, height_m``
    (optional ``damping_ratio``). The model's peak is the highest steady hop within
    :data:`PEAK_WINDOW_N_M` of the reported stiffness, found by a bounded scalar search on
    periodic orbits (the height has a corner at its peak, where the hop changes regime, so a
    quadratic model of it would not do).
``trajectory``
    a recorded run from the model's initial state under the bang-bang law: ``time_s`` and any
    of ``torso_height_m, stroke_m, voltage_V, current_A`` (the log of Fig. 7).
``force_sensor``
    force against current-sensor voltage: ``sensor_voltage_V, force_N`` (Fig. 5). Its linear
    fit (slope, bias, R^2) is reported; with the sensor's gain it gives the force constant,
    and it joins the fit when ``coil.force_constant_N_A`` is fitted (the bias profiled out).

Residuals are ``(model - measured) / sd``. When every measured quantity has an ``sd`` the
covariance is absolute; with a single quantity and no ``sd`` the residuals are unscaled and the
covariance is scaled by the residual variance. A field with ``prior_sd`` adds the residual
``(value - start) / prior_sd``: with more fields than the data determine, the fit then picks
the member of the family that changes the start model least. ``coil.force_constant_profile``
may be fitted as one number: the ratio ``r`` at both stroke ends of the parabola
``1 - (1 - r) u^2`` over the stroke (``u`` from -1 to 1).
"""

from __future__ import annotations

import csv
import math
import textwrap
import time
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml

from .controllers import BangBang
from .errors import InputError
from .integration import PRECISE_TOLERANCES, Integration, prepared
from .io import RunFolder, chosen_frame, shipped_file
from .dynamics import model_shape
from .model import (DAMPING_FIELDS, Model, check_number_field, field_value, split_unit,
                    with_fields)
from .orbit import periodic_orbit
from .schema import Config, ProblemFile, check, read_config
from .simulation import simulate
from .status import Status, status_text

#: The shipped default problem: the hardware model fitted to the paper's reported numbers.
DEFAULT_PROBLEM = shipped_file("problems", "calibrate_hardware.yaml")
DATA_KINDS = ("heights", "peak", "trajectory", "force_sensor")
#: The path of the force-stroke curve, fitted as its end ratio (see the module docstring).
PROFILE_PATH = "coil.force_constant_profile"
TRAJECTORY_SIGNALS = ("torso_height_m", "stroke_m", "voltage_V", "current_A")
#: Columns of each kind: (required, optional).
COLUMNS = {
    "heights": (("stiffness_N_m", "height_m"), ("damping_ratio", "weight")),
    "peak": (("stiffness_N_m", "height_m"), ("damping_ratio",)),
    "trajectory": (("time_s",), TRAJECTORY_SIGNALS),
    "force_sensor": (("sensor_voltage_V", "force_N"), ()),
}
#: How far from the reported stiffness the model's peak is searched for [N/m].
PEAK_WINDOW_N_M = 200.0
#: Finite-difference step of a Jacobian column without exact derivatives, relative to the
#: field's bounds (large enough to see through the peak search's and the event times' noise).
FD_STEP = 1e-2


@dataclass(frozen=True)
class FittedField(Config):
    """A model field to fit, by its dotted path, within ``[min, max]`` from ``start`` (the
    model's value when omitted); ``prior_sd`` (same unit) keeps it near its start."""

    path: str
    min: float
    max: float
    start: float | None = None
    prior_sd: float | None = field(default=None, metadata=check(gt=0))

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.max > self.min:
            raise ValueError(f"max: must be > min ({self.min:g}), got {self.max:g}")
        if self.start is not None and not self.min <= self.start <= self.max:
            raise ValueError(f"start: must lie within [{self.min:g}, {self.max:g}], got "
                             f"{self.start:g}")


@dataclass(frozen=True)
class Noise(Config):
    """Standard deviations of the measured quantities (SI units), where they are known."""

    height_m: float | None = field(default=None, metadata=check(gt=0))
    stiffness_N_m: float | None = field(default=None, metadata=check(gt=0))
    torso_height_m: float | None = field(default=None, metadata=check(gt=0))
    stroke_m: float | None = field(default=None, metadata=check(gt=0))
    voltage_V: float | None = field(default=None, metadata=check(gt=0))
    current_A: float | None = field(default=None, metadata=check(gt=0))
    force_N: float | None = field(default=None, metadata=check(gt=0))


@dataclass(frozen=True)
class Dataset(Config):
    """One measurement file: its kind (:data:`DATA_KINDS`), path (relative to the problem
    file), the quantities' standard deviations and, for ``force_sensor``, the sensor's gain
    [A per sensor volt]."""

    kind: str = field(metadata=check(choices=DATA_KINDS))
    file: str = ""
    sd: Noise = field(default_factory=Noise)
    sensor_gain_A_V: float | None = field(default=None, metadata=check(gt=0))
    note: str = ""


@dataclass(frozen=True)
class FixedField(Config):
    """A model field set before the fit, to a value measured elsewhere (``note``: where)."""

    path: str
    value: float
    note: str = ""


@dataclass(frozen=True)
class ProfileSpec(Config):
    """A profile of the fit along one fitted field: the other fields refitted with it held at
    each of ``values`` (the family the data cannot tell apart, when the fit is flat)."""

    path: str
    values: tuple[float, ...] = field(metadata=check(min_len=2))


@dataclass(frozen=True)
class CalibrationProblem(ProblemFile):
    """Fields to fit, fields fixed beforehand, datasets and integration of a calibration.

    ``fixed`` sets model fields before the fit (values measured elsewhere, such as Table II's
    breakaway force). ``fitted_name`` names the fitted model. ``integrator``
    says how hops integrate (unset tolerances: orbits' precise ones).
    """

    name: str
    fields: tuple[FittedField, ...] = field(metadata=check(min_len=1))
    data: tuple[Dataset, ...] = field(metadata=check(min_len=1))
    fixed: tuple[FixedField, ...] = ()
    fitted_name: str | None = None
    max_evaluations: int = field(default=60, metadata=check(ge=1))
    profile: ProfileSpec | None = None
    integrator: Integration = field(default_factory=Integration)
    model: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        paths = [f.path for f in self.fields]
        twice = sorted({p for p in paths if paths.count(p) > 1})
        if twice:
            raise ValueError(f"fields: {', '.join(twice)} appears twice")
        both = sorted(set(paths) & {f.path for f in self.fixed})
        if both:
            raise ValueError(f"fixed: {', '.join(both)} is also fitted")
        if self.profile is not None:
            if self.profile.path not in paths:
                raise ValueError(f"profile.path: {self.profile.path} is not a fitted field")
            if len(paths) < 2:
                raise ValueError("profile: needs a second fitted field to refit")


def load_calibration_problem(path: str | Path | None = None
                             ) -> tuple[CalibrationProblem, Path]:
    """Read and validate a calibration problem file (the shipped one by default)."""
    return read_config(CalibrationProblem, path, DEFAULT_PROBLEM)


def parabolic_profile(end_ratio: float, nodes: int) -> tuple[float, ...]:
    """A force-stroke curve 1 at mid-stroke falling parabolically to ``end_ratio`` at both
    ends, at ``nodes`` equally spaced strokes."""
    u = np.linspace(-1.0, 1.0, nodes)
    return tuple(float(v) for v in 1.0 - (1.0 - end_ratio) * u**2)


def with_values(model: Model, values: dict[str, float]) -> Model:
    """``model`` with fitted or fixed values set (the profile by its end ratio)."""
    plain = {p: v for p, v in values.items() if p != PROFILE_PATH}
    changed = with_fields(model, plain) if plain else model
    if PROFILE_PATH in values:
        nodes = len(model.coil.force_constant_profile)
        changed = replace(changed, coil=replace(
            changed.coil, force_constant_profile=parabolic_profile(values[PROFILE_PATH], nodes)))
    return changed


def _check_path(path: str, source: str, where: str) -> None:
    if path == PROFILE_PATH:
        return
    if path in DAMPING_FIELDS and path != "spring.damping_ratio":
        raise InputError(source, where, f"{path}: fit spring.damping_ratio instead")
    check_number_field(path, source, where)


# --- measurements ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Measurements:
    """A dataset's file read and checked: its columns as float arrays by name."""

    dataset: Dataset
    path: Path
    columns: dict[str, np.ndarray]

    @property
    def rows(self) -> int:
        return len(next(iter(self.columns.values())))

    def sd(self, quantity: str) -> float | None:
        return getattr(self.dataset.sd, quantity)


def read_measurements(dataset: Dataset, problem: CalibrationProblem, where: str
                      ) -> Measurements:
    """Read the CSV of ``dataset``, the entry ``where`` (``data[0]``) of ``problem`` (its file
    relative to the problem's), with ``InputError`` naming the file, row and column of bad
    data."""
    if not dataset.file:
        raise InputError(problem.source or "<problem>", f"{where}.file", "missing required field")
    path = problem.resolve(dataset.file)
    shown = str(path)
    try:
        with open(path, newline="") as handle:
            rows = [row for row in csv.reader(line for line in handle
                                              if line.strip() and not line.startswith("#"))]
    except OSError:
        raise InputError(shown, "", "no such file") from None
    if not rows:
        raise InputError(shown, "", "no header row")
    header, body = [h.strip() for h in rows[0]], rows[1:]
    required, optional = COLUMNS[dataset.kind]
    for name in header:
        if name not in required + optional:
            raise InputError(shown, name, f"unknown column for {dataset.kind} data (expected "
                             f"{', '.join(required + optional)})")
    for name in required:
        if name not in header:
            raise InputError(shown, name, f"missing column ({dataset.kind} data needs "
                             f"{', '.join(required)})")
    if dataset.kind == "trajectory" and len(header) < 2:
        raise InputError(shown, "", f"trajectory data needs time_s and at least one of "
                         f"{', '.join(TRAJECTORY_SIGNALS)}")
    if not body:
        raise InputError(shown, "", "no data rows")
    columns = {name: np.empty(len(body)) for name in header}
    for r, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise InputError(shown, f"row {r}", f"has {len(row)} cells, the header {len(header)}")
        for name, cell in zip(header, row):
            try:
                value = float(cell)
            except ValueError:
                raise InputError(shown, f"row {r}: {name}", f"not a number: {cell!r}") from None
            if not math.isfinite(value):
                raise InputError(shown, f"row {r}: {name}", f"must be finite, got {cell.strip()}")
            columns[name][r - 2] = value
    _check_values(columns, shown)
    return Measurements(dataset, path, columns)


def _check_values(columns: dict[str, np.ndarray], shown: str) -> None:
    def first(bad: np.ndarray) -> int:
        return int(np.flatnonzero(bad)[0]) + 2

    for name, lower, word in (("height_m", 0.0, ">= 0"), ("stiffness_N_m", None, "> 0"),
                              ("weight", None, "> 0"), ("damping_ratio", 0.0, ">= 0")):
        if name in columns:
            values = columns[name]
            bad = values < lower if lower is not None else values <= 0
            if bad.any():
                raise InputError(shown, f"row {first(bad)}: {name}",
                                 f"must be {word}, got {values[first(bad) - 2]:g}")
    if "time_s" in columns:
        t = columns["time_s"]
        if (t < 0).any():
            raise InputError(shown, f"row {first(t < 0)}: time_s", "must be >= 0")
        steps = np.diff(t)
        if (steps == 0).any():
            raise InputError(shown, f"row {first(np.r_[False, steps == 0])}: time_s",
                             f"duplicate time {t[first(np.r_[False, steps == 0]) - 2]:g} s")
        if (steps < 0).any():
            raise InputError(shown, f"row {first(np.r_[False, steps < 0])}: time_s",
                             "times must increase")


# --- the model's predictions, block by block ---------------------------------------------------

@dataclass(frozen=True)
class Prediction:
    """A block's residual rows: the measured and modelled values, their sd, exact derivatives
    of the modelled values by fitted field where known (else NaN), and where each was
    measured (``x`` of ``x_quantity``: the stiffness, time or sensor voltage)."""

    quantity: list[str]
    row: list[int]
    measured: np.ndarray
    modelled: np.ndarray
    sd: np.ndarray
    derivative: np.ndarray  # (rows, fields)
    x: np.ndarray
    x_quantity: str


class Block:
    """The residuals of one dataset (see the module docstring for each kind)."""

    def __init__(self, data: Measurements, paths: Sequence[str], integration: Integration):
        self.data, self.paths, self.integration = data, tuple(paths), integration
        self.gradient_paths = tuple(p for p in self.paths if p != PROFILE_PATH)

    @property
    def kind(self) -> str:
        return self.data.dataset.kind

    def size(self, fitted: Sequence[str]) -> int:
        """Residual rows this block contributes."""
        c = self.data.columns
        if self.kind == "trajectory":
            return self.data.rows * (len(c) - 1)
        if self.kind == "peak":
            return 2 * self.data.rows
        if self.kind == "force_sensor":
            return self.data.rows if "coil.force_constant_N_A" in fitted else 0
        return self.data.rows

    def predict(self, model: Model) -> Prediction:
        return getattr(self, f"_{self.kind}")(model)

    def orbit(self, model: Model, stiffness: float, ratio: float | None,
              fields: Sequence[str] = (), start: Any = None) -> Any:
        """The steady hop of ``model`` with a spring of ``stiffness`` [N/m] (and damping
        ``ratio``, if given), with height gradients by ``fields``, from an apex ``start``."""
        values = {"spring.stiffness_N_m": float(stiffness)}
        if ratio is not None:
            values["spring.damping_ratio"] = float(ratio)
        return periodic_orbit(with_fields(model, values), BangBang(), start=start,
                              integration=self.integration, gradient_fields=fields)

    def damping_ratios(self) -> np.ndarray | list[None]:
        """Each row's damping ratio (None where the data give none: the model's)."""
        c = self.data.columns
        return c["damping_ratio"] if "damping_ratio" in c else [None] * self.data.rows

    def _heights(self, model: Model) -> Prediction:
        c, n = self.data.columns, self.data.rows
        modelled, derivative = np.empty(n), np.full((n, len(self.paths)), np.nan)
        seen: dict[tuple, Any] = {}
        for i, (k, ratio) in enumerate(zip(c["stiffness_N_m"], self.damping_ratios())):
            key = (float(k), None if ratio is None else float(ratio))
            if key not in seen:
                seen[key] = self.orbit(model, *key, fields=self.gradient_paths)
            orbit = seen[key]
            modelled[i] = orbit.apex_height_m
            if orbit.stable:
                for j, path in enumerate(self.paths):
                    derivative[i, j] = orbit.height_gradient.get(path, np.nan)
        sd = self.data.sd("height_m") or 1.0
        weight = c.get("weight", np.ones(n))
        return Prediction(["height_m"] * n, list(range(2, n + 2)), c["height_m"], modelled,
                          sd / np.sqrt(weight), derivative, c["stiffness_N_m"], "stiffness_N_m")

    def _peak(self, model: Model) -> Prediction:
        c, n = self.data.columns, self.data.rows
        modelled = np.empty(2 * n)
        for i, (k, ratio) in enumerate(zip(c["stiffness_N_m"], self.damping_ratios())):
            modelled[2 * i], modelled[2 * i + 1] = self.peak(
                model, float(k), None if ratio is None else float(ratio))
        measured = np.column_stack([c["stiffness_N_m"], c["height_m"]]).ravel()
        sd = np.tile([self.data.sd("stiffness_N_m") or 1.0, self.data.sd("height_m") or 1.0], n)
        rows = [r for i in range(n) for r in (i + 2, i + 2)]
        return Prediction(["stiffness_N_m", "height_m"] * n, rows, measured, modelled, sd,
                          np.full((2 * n, len(self.paths)), np.nan),
                          np.repeat(c["stiffness_N_m"], 2), "stiffness_N_m")

    def peak(self, model: Model, stiffness: float, ratio: float | None) -> tuple[float, float]:
        """The stiffness [N/m] and steady height [m] of the model's highest hop within
        :data:`PEAK_WINDOW_N_M` of ``stiffness`` (orbits warm-started from the last)."""
        from scipy import optimize  # slow to import: only when a calibration runs

        last: list[Any] = [None]

        def depth(k: float) -> float:
            orbit = self.orbit(model, k, ratio, start=last[0])
            last[0] = orbit.start if orbit.stable else None
            return -orbit.apex_height_m
        lo = max(stiffness - PEAK_WINDOW_N_M, 0.25 * stiffness)
        found = optimize.minimize_scalar(depth, bounds=(lo, stiffness + PEAK_WINDOW_N_M),
                                         method="bounded", options={"xatol": 0.05})
        return float(found.x), float(-found.fun)

    def _trajectory(self, model: Model) -> Prediction:
        c = self.data.columns
        t = c["time_s"]
        run = simulate(model, duration=float(t[-1]) + 1e-3, integration=self.integration)
        keep = np.r_[np.diff(run.time_s) > 0, True]
        time_s = run.time_s[keep]
        traces = {"torso_height_m": run.states[keep, 0], "stroke_m": run.states[keep, 1],
                  "current_A": run.states[keep, 4], "voltage_V": run.signals["voltage_V"][keep]}
        names = [q for q in TRAJECTORY_SIGNALS if q in c]
        measured = np.concatenate([c[q] for q in names])
        modelled = np.concatenate([np.interp(t, time_s, traces[q]) for q in names])
        sd = np.concatenate([np.full(t.size, self.data.sd(q) or 1.0) for q in names])
        rows = [r for _ in names for r in range(2, t.size + 2)]
        return Prediction([q for q in names for _ in t], rows, measured, modelled, sd,
                          np.full((measured.size, len(self.paths)), np.nan),
                          np.tile(t, len(names)), "time_s")

    def _force_sensor(self, model: Model) -> Prediction:
        c, n = self.data.columns, self.data.rows
        gain = self.data.dataset.sensor_gain_A_V
        volts, force = c["sensor_voltage_V"], c["force_N"]
        slope = model.coil.force_constant_N_A * gain
        bias = float(np.mean(force - slope * volts))  # profiled out
        derivative = np.full((n, len(self.paths)), np.nan)
        j = self.paths.index("coil.force_constant_N_A")
        derivative[:, j] = gain * (volts - volts.mean())
        return Prediction(["force_N"] * n, list(range(2, n + 2)), force, slope * volts + bias,
                          np.full(n, self.data.sd("force_N") or 1.0), derivative, volts,
                          "sensor_voltage_V")


@dataclass(frozen=True)
class LineFit:
    """Least-squares line ``force = slope * sensor_voltage + bias`` of a ``force_sensor``
    dataset, with the force constant it implies through the sensor's gain."""

    file: str
    slope_N_V: float
    slope_std_error_N_V: float
    bias_N: float
    bias_std_error_N: float
    r_squared: float
    force_constant_N_A: float | None
    force_constant_std_error_N_A: float | None
    sensor_voltage_V: np.ndarray = field(repr=False)
    force_N: np.ndarray = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """The fit's numbers (not the data)."""
        return {k: v for k, v in self.__dict__.items() if k not in ("sensor_voltage_V",
                                                                    "force_N")}


def line_fit(data: Measurements) -> LineFit:
    """The linear fit of Fig. 5 (slope, bias, R^2) of a ``force_sensor`` dataset."""
    from scipy import stats  # slow to import: only when a calibration runs
    x, y = data.columns["sensor_voltage_V"], data.columns["force_N"]
    if x.size < 3:
        raise InputError(str(data.path), "", f"a line fit needs at least 3 rows, got {x.size}")
    fit = stats.linregress(x, y)
    gain = data.dataset.sensor_gain_A_V
    kf = fit.slope / gain if gain else None
    kf_se = fit.stderr / gain if gain else None
    return LineFit(str(data.path), float(fit.slope), float(fit.stderr), float(fit.intercept),
                   float(fit.intercept_stderr), float(fit.rvalue**2), kf, kf_se, x, y)


# --- the fit -----------------------------------------------------------------------------------

def _at_bound(value: Any, low: Any, high: Any) -> Any:
    """Whether a fitted value (or each of an array's) lies within 1e-3 of its range from
    either end."""
    near = 1e-3 * (high - low)
    return (value <= low + near) | (value >= high - near)


@dataclass(frozen=True)
class Estimate:
    """A fitted field: its start, estimate, standard error and 95 % interval (same unit)."""

    path: str
    start: float
    value: float
    std_error: float
    low: float
    high: float
    at_bound: bool


@dataclass(frozen=True, repr=False)
class Calibration:
    """A fitted model and how well the data pin it down.

    Attributes
    ----------
    problem, model : CalibrationProblem, Model
        The problem and the start model (fixed values applied).
    fitted : Model
        The model with the estimates.
    status : Status
        ``ok``, ``not converged`` or ``failed`` (not identifiable: the Jacobian is singular).
    message : str
        What happened, for people.
    estimates : list of Estimate
    correlation : ndarray
        Correlations of the estimates.
    residuals : dict of str to list
        One row per residual: file, kind, row, where it was measured (``x`` of
        ``x_quantity``), quantity, measured, fitted, sd, normalised.
    line_fits : list of LineFit
        The ``force_sensor`` datasets' line fits.
    cost, evaluations, wall_time_s : float, int, float
        Half the sum of squared normalised residuals, model evaluations, wall time [s].
    absolute : bool
        True when every residual had its sd (an absolute covariance).
    flat_direction : dict of str to float
        The combination of fields the data determine least (unit vector in the fields'
        scaled coordinates, the last right singular vector of the Jacobian).
    integration : Integration
    profile : list of dict
        The fit along the problem's ``profile`` field: per value, the cost, the status and
        every field's estimate (empty without a profile).
    curves : list of dict
        For each ``heights`` and ``peak`` dataset: the fitted model's steady height over
        stiffness around the data (``file``, ``kind``, ``damping_ratio``, ``stiffness_N_m``,
        ``height_m``), for the plot.
    """

    problem: CalibrationProblem
    model: Model
    fitted: Model
    status: Status
    message: str
    estimates: list[Estimate]
    correlation: np.ndarray
    residuals: dict[str, list]
    line_fits: list[LineFit]
    cost: float
    evaluations: int
    wall_time_s: float
    absolute: bool
    flat_direction: dict[str, float]
    integration: Integration
    profile: list[dict[str, Any]] = field(default_factory=list)
    curves: list[dict[str, Any]] = field(default_factory=list)

    def rows(self) -> dict[str, list]:
        """``calibration.csv``: one row per fitted field, with its correlations."""
        e = self.estimates
        table = {"field": [x.path for x in e], "start": [x.start for x in e],
                 "estimate": [x.value for x in e], "std_error": [x.std_error for x in e],
                 "ci95_low": [x.low for x in e], "ci95_high": [x.high for x in e],
                 "at_bound": [x.at_bound for x in e]}
        for j, x in enumerate(e):
            table[f"correlation_{x.path}"] = list(self.correlation[:, j])
        return table

    def to_pandas(self, table: str = "estimates") -> Any:
        """``estimates`` (:meth:`rows`), ``residuals`` or ``profile`` as a DataFrame."""
        return chosen_frame({"estimates": self.rows, "residuals": lambda: self.residuals,
                             "profile": self.profile_rows}, table)

    def profile_rows(self) -> dict[str, list]:
        """``profile.csv``: the fit along the profiled field, one row per value."""
        keys = list(self.profile[0]) if self.profile else []
        return {k: [row[k] for row in self.profile] for k in keys}

    def refitted(self, row: dict[str, Any]) -> list[tuple[str, float]]:
        """The other fitted fields' values in a row of :attr:`profile`, refitted there."""
        held = self.problem.profile.path
        return [(p, v) for p, v in row.items() if p not in ("cost", "status", held, "fitted")]

    def summary(self) -> dict[str, Any]:
        """What ``calibrate --json`` prints."""
        return {"problem": self.problem.name, "status": self.status, "message": self.message,
                "estimates": [e.__dict__ for e in self.estimates],
                "correlation": self.correlation.tolist(), "cost": self.cost,
                "absolute_covariance": self.absolute, "flat_direction": self.flat_direction,
                "line_fits": [f.to_dict() for f in self.line_fits], "profile": self.profile,
                "evaluations": self.evaluations, "wall_time_s": self.wall_time_s}

    def report(self) -> str:
        """The human summary ``calibrate`` prints."""
        from .plots import field_value_text
        n = len(self.residuals["normalised"])
        lines = [f"{self.problem.name}: {len(self.estimates)} fields from {n} residuals, "
                 f"{self.evaluations} model evaluations in {self.wall_time_s:.1f} s: "
                 f"{status_text(self.status, self.message)}"]
        width = max(len(e.path) for e in self.estimates)
        for e in self.estimates:
            text = (lambda v: f"{v:.4g}") if e.path == PROFILE_PATH else (
                lambda v, p=e.path: field_value_text(p, v, plain=True))
            bound = "  (at a bound)" if e.at_bound else ""
            lines.append(f"  {e.path:<{width}}  {text(e.value):>12} +- {e.std_error:.2g}  "
                         f"95 % [{text(e.low)}, {text(e.high)}]  (start {text(e.start)}){bound}")
        bounds = {f.path: (f.min, f.max) for f in self.problem.fields}
        past = [e.path for e in self.estimates
                if e.low < bounds[e.path][0] or e.high > bounds[e.path][1]]
        if past:
            guide = (f"; the profile along {self.problem.profile.path} is the better guide"
                     if self.problem.profile else "")
            lines.append(textwrap.fill(
                f"the 95 % intervals of {', '.join(past)} reach past the fitted bounds: the "
                f"data leave them loosely determined, and the linearised intervals do not "
                f"hold that far{guide}", 96, initial_indent="  ", subsequent_indent="    "))
        if len(self.estimates) > 1:
            pairs = [(abs(self.correlation[i, j]), i, j) for i in range(len(self.estimates))
                     for j in range(i)]
            _, i, j = max(pairs)
            lines.append(f"  strongest correlation {self.correlation[i, j]:+.2f}: "
                         f"{self.estimates[i].path} with {self.estimates[j].path}")
        normalised = np.asarray(self.residuals["normalised"])
        kind = "in sd" if self.absolute else "unscaled"
        lines.append(f"  residuals ({kind}): rms {np.sqrt(np.mean(normalised**2)):.3g}, "
                     f"largest {np.abs(normalised).max():.3g}")
        if self.profile:
            held = self.problem.profile.path
            lines.append(f"  profile along {held} (the others refitted):")
            for row in self.profile:
                others = ", ".join(f"{p} {v:.4g}" + (" (at a bound)" if _at_bound(v, *bounds[p])
                                                     else "") for p, v in self.refitted(row))
                lines.append(f"    {row[held]:8.4g}: cost {row['cost']:8.3g}  {others}  "
                             f"[fitted {row['fitted']}]")
        for f in self.line_fits:
            kf = (f", Kf = {f.force_constant_N_A:.4g} +- {f.force_constant_std_error_N_A:.2g} "
                  "N/A" if f.force_constant_N_A is not None else "")
            lines.append(f"  line fit {Path(f.file).name}: slope {f.slope_N_V:.4g} N/V, bias "
                         f"{f.bias_N:.3g} N, R^2 {f.r_squared:.4f}{kf}")
        return "\n".join(lines)

    def model_yaml(self) -> str:
        """The fitted model as a model file, with a comment of where it came from."""
        when = datetime.now(timezone.utc).strftime("%Y-%m-%d")
        fitted = ", ".join(f"{e.path} = {e.value:.6g} +- {e.std_error:.2g}"
                           for e in self.estimates)
        files = ", ".join(sorted({Path(f).name for f in self.residuals["file"]}
                                 | {Path(f.file).name for f in self.line_fits}))
        header = [f"Fitted by leap-opt calibrate ({self.problem.name}) on {when}, from "
                  f"{self.model.source or self.model.name}",
                  f"with {files}: {fitted}",
                  f"status: {status_text(self.status, self.message)}"]
        if self.problem.fixed:
            header.append("fixed before the fit: " + ", ".join(
                f"{f.path} = {f.value:g}" + (f" ({f.note})" if f.note else "")
                for f in self.problem.fixed))
        body = yaml.safe_dump(self.fitted.to_dict(), sort_keys=False, width=100)
        wrapped = [line for text in header for line in textwrap.wrap(
            text, 99, initial_indent="# ", subsequent_indent="#   ")]
        return "\n".join(wrapped) + "\n" + body

    def write(self, folder: RunFolder) -> None:
        """``calibration.csv``, ``residuals.csv``, ``model.yaml`` and ``calibration.png`` (and
        ``profile.csv`` with a profile)."""
        from .plots import plot_calibration
        folder.write_csv("calibration.csv", self.rows())
        folder.write_csv("residuals.csv", self.residuals)
        if self.profile:
            folder.write_csv("profile.csv", self.profile_rows())
        folder.write_text("model.yaml", self.model_yaml())
        plot_calibration(self, folder.file("calibration.png"))

    def __repr__(self) -> str:
        values = ", ".join(f"{e.path}={e.value:.4g}" for e in self.estimates)
        return f"Calibration({self.problem.name!r}, {self.status}, {values})"


def _covariance(jac: np.ndarray, scale: np.ndarray, variance: float
                ) -> tuple[np.ndarray, np.ndarray, int]:
    """Covariance of the fields from the normalised residuals' Jacobian with respect to the
    scaled fields ``x / scale``, with the last right singular vector and the numerical
    rank."""
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    rank = int((sv > sv[0] * 1e-10).sum()) if sv.size and sv[0] > 0 else 0
    inverse_squares = np.full(sv.shape, np.inf)
    inverse_squares[:rank] = 1 / sv[:rank] ** 2
    with np.errstate(invalid="ignore"):  # a flat direction: infinite variance
        inverse = vt.T @ np.diag(inverse_squares) @ vt
    cov = variance * inverse * np.outer(scale, scale)  # back from x / scale to x
    return cov, vt[-1], rank


def calibrate(problem: CalibrationProblem, model: Model, *, problem_path: str | Path | None = None,
              progress: Callable[[int], None] | None = None, curves: bool = True
              ) -> Calibration:
    """Fit the problem's fields to its datasets (see the module docstring).

    Parameters
    ----------
    problem : CalibrationProblem
    model : Model
        The start model (the problem's ``fixed`` values are applied to it).
    problem_path : str or Path, optional
        Where the problem file is: dataset paths are relative to its folder (by default the
        file the problem was read from, its ``source``; the current folder for a problem made
        in Python).
    progress : callable, optional
        Called with 1 after each model evaluation.
    curves : bool
        Compute the fitted model's height curves around the heights and peak data (for the
        plot; False skips them).

    Raises
    ------
    InputError
        Bad data or fields (naming the file, row and column or the problem's field).
    """
    from scipy import optimize, stats  # slow to import: only when a calibration runs
    started = time.perf_counter()
    if problem_path is not None:
        problem = replace(problem, source=str(problem_path))
    source = problem.source or "<problem>"
    for i, f in enumerate(problem.fields):
        _check_path(f.path, source, f"fields[{i}].path")
    for i, f in enumerate(problem.fixed):
        _check_path(f.path, source, f"fixed[{i}].path")
    try:
        start_model = with_values(model, {f.path: f.value for f in problem.fixed})
    except InputError as exc:
        raise InputError(source, "fixed", f"{exc.field}: {exc.message}") from None
    paths = [f.path for f in problem.fields]
    start = np.array([f.start if f.start is not None else _current(start_model, f.path)
                      for f in problem.fields])
    lower, upper = np.array([f.min for f in problem.fields]), np.array([f.max for f in
                                                                          problem.fields])
    for i, f in enumerate(problem.fields):
        if not lower[i] <= start[i] <= upper[i]:
            raise InputError(source, f"fields[{i}].start", f"the model's {start[i]:g} lies "
                             f"outside [{f.min:g}, {f.max:g}]: give a start")
        for bound in (f.min, f.max):
            try:
                with_values(start_model, {f.path: bound})
            except InputError as exc:
                raise InputError(source, f"fields[{i}]", f"the bound {bound:g} is not a valid "
                                 f"model ({exc.field}: {exc.message})") from None
    integration = prepared(problem.integrator, PRECISE_TOLERANCES,
                           model_shape(start_model, paths), BangBang)
    data = [read_measurements(d, problem, f"data[{i}]") for i, d in enumerate(problem.data)]
    for i, m in enumerate(data):
        if m.dataset.kind == "force_sensor" and m.dataset.sensor_gain_A_V is None \
                and "coil.force_constant_N_A" in paths:
            raise InputError(source, f"data[{i}].sensor_gain_A_V", "fitting the force "
                             "constant to sensor data needs the sensor's gain")
    for i, m in enumerate(data):
        if "damping_ratio" in m.columns and "spring.damping_ratio" in paths:
            raise InputError(source, f"data[{i}]", f"{m.path.name} gives the damping ratio of "
                             "each row: spring.damping_ratio cannot be fitted to it")
    blocks = [Block(m, paths, integration) for m in data]
    line_fits = [line_fit(m) for m in data if m.dataset.kind == "force_sensor"]
    sizes = [b.size(paths) for b in blocks]
    quantities = {q for b in blocks for q in _quantities(b, paths)}
    missing_sd = sorted(q for b in blocks for q in _quantities(b, paths)
                        if b.data.sd(q) is None)
    if missing_sd and len(quantities) > 1:
        raise InputError(source, "data", f"the fit combines {', '.join(sorted(quantities))}: "
                         f"give each its sd (missing: {', '.join(dict.fromkeys(missing_sd))})")
    absolute = not missing_sd
    priors = [(j, f.prior_sd) for j, f in enumerate(problem.fields) if f.prior_sd is not None]
    if sum(sizes) + len(priors) < len(paths):
        raise InputError(source, "data", f"{sum(sizes)} data residuals and {len(priors)} priors "
                         f"cannot determine {len(paths)} fields")
    span = upper - lower
    evaluations = 0

    def evaluate(x: np.ndarray) -> list[Prediction]:
        nonlocal evaluations
        evaluations += 1
        if progress:
            progress(1)
        fitted = with_values(start_model, dict(zip(paths, map(float, x))))
        return [b.predict(fitted) for b, s in zip(blocks, sizes) if s]

    def residual(x: np.ndarray, predictions: list[Prediction]) -> np.ndarray:
        data_rows = [(p.modelled - p.measured) / p.sd for p in predictions]
        prior_rows = [(x[j] - start[j]) / sd for j, sd in priors]
        return np.concatenate(data_rows + [np.array(prior_rows)])

    cache: dict[bytes, tuple[np.ndarray, list[Prediction]]] = {}

    def predicted(x: np.ndarray) -> tuple[np.ndarray, list[Prediction]]:
        key = np.asarray(x, float).tobytes()
        if key not in cache:
            predictions = evaluate(x)
            cache[key] = (residual(x, predictions), predictions)
        return cache[key]

    def jacobian(x: np.ndarray) -> np.ndarray:
        r0, predictions = predicted(x)
        exact = np.vstack([p.derivative / p.sd[:, None] for p in predictions]
                          + [np.zeros((len(priors), len(paths)))])
        for row, (j, sd) in enumerate(priors):
            exact[len(r0) - len(priors) + row, j] = 1 / sd
        for j in range(len(paths)):
            if np.isnan(exact[:, j]).any():
                step = FD_STEP * span[j] * (1 if x[j] + FD_STEP * span[j] <= upper[j] else -1)
                shifted = x.copy()
                shifted[j] += step
                column = (predicted(shifted)[0] - r0) / step
                exact[:, j] = np.where(np.isnan(exact[:, j]), column, exact[:, j])
        return exact

    fit = optimize.least_squares(lambda x: predicted(x)[0], start, jac=jacobian,
                                 bounds=(lower, upper), x_scale=span, xtol=1e-8, ftol=1e-10,
                                 max_nfev=problem.max_evaluations)
    r, predictions = predicted(fit.x)
    jac = jacobian(fit.x)
    dof = len(r) - len(paths)
    variance = 1.0 if absolute else (float(r @ r) / dof if dof > 0 else math.nan)
    cov, flat, rank = _covariance(jac * span, span, variance)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    quantile = stats.norm.ppf(0.975) if absolute else (stats.t.ppf(0.975, dof) if dof > 0
                                                       else math.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = cov / np.outer(se, se)
    at_bound = _at_bound(fit.x, lower, upper)
    estimates = [Estimate(p, float(start[j]), float(fit.x[j]), float(se[j]),
                          float(fit.x[j] - quantile * se[j]), float(fit.x[j] + quantile * se[j]),
                          bool(at_bound[j])) for j, p in enumerate(paths)]
    if rank < len(paths):
        status, message = Status.FAILED, ("not identifiable: the data do not determine "
                                          + _combination(paths, flat))
    elif fit.status <= 0:
        status, message = Status.NOT_CONVERGED, (f"least squares stopped after {fit.nfev} "
                                                 f"evaluations: {fit.message}")
    else:
        status, message = Status.OK, f"converged ({_STOPS[fit.status]}) after {fit.nfev} " \
            "evaluations"
    fitted = replace(with_values(start_model, dict(zip(paths, map(float, fit.x)))),
                     name=problem.fitted_name or f"{model.name}, calibrated", source="")
    profile = [] if problem.profile is None else _profile(problem, model, progress)
    return Calibration(
        problem=problem, model=start_model, fitted=fitted,
        status=status, message=message, estimates=estimates, correlation=correlation,
        residuals=_residual_table(blocks, sizes, predictions), line_fits=line_fits,
        cost=float(0.5 * r @ r), evaluations=evaluations,
        wall_time_s=time.perf_counter() - started, absolute=absolute,
        flat_direction=dict(zip(paths, map(float, flat))), integration=integration,
        profile=profile,
        curves=[c for b in blocks for c in _height_curves(b, fitted)] if curves else [])


def _quantity_text(quantity: str, value: float) -> str:
    """A residual's quantity and value for people, with its unit (lengths in mm):
    ``height 33.78 mm``, ``stiffness 626.4 N/m``."""
    name, unit, symbol = split_unit(quantity)
    name = name.replace("_", " ")
    if unit == "m":
        return f"{name} {1000 * value:.4g} mm"
    return f"{name} {value:.4g}" + (f" {symbol}" if unit else "")


def _profile(problem: CalibrationProblem, model: Model,
             progress: Callable[[int], None] | None) -> list[dict[str, Any]]:
    """The fit refitted with the profile field held at each of its values."""
    held = problem.profile.path
    rows = []
    for value in problem.profile.values:
        sub = replace(problem, fields=tuple(f for f in problem.fields if f.path != held),
                      fixed=(*problem.fixed, FixedField(held, value, "profile")), profile=None)
        fit = calibrate(sub, model, progress=progress, curves=False)
        text = ", ".join(_quantity_text(q, v) for q, v in zip(fit.residuals["quantity"],
                                                             fit.residuals["fitted"]))
        rows.append({held: value, "cost": fit.cost, "status": str(fit.status),
                     **{e.path: e.value for e in fit.estimates}, "fitted": text})
    return rows


def _height_curves(block: Block, model: Model, points: int = 31) -> list[dict[str, Any]]:
    """The fitted model's steady heights over stiffness around a heights or peak dataset
    (warm-started orbits; NaN where there is no stable one)."""
    if block.kind not in ("heights", "peak"):
        return []
    k = block.data.columns["stiffness_N_m"]
    lo, hi = (0.85 * k.min(), 1.15 * k.max()) if block.kind == "heights" else (
        k.min() - 0.75 * PEAK_WINDOW_N_M, k.max() + 0.75 * PEAK_WINDOW_N_M)
    curves = []
    for ratio in dict.fromkeys(block.damping_ratios()):
        stiffness, heights, start = np.linspace(lo, hi, points), [], None
        for value in stiffness:
            orbit = block.orbit(model, value, ratio, start=start)
            start = orbit.start if orbit.stable else None
            heights.append(orbit.apex_height_m if orbit.stable else math.nan)
        curves.append({"file": str(block.data.path), "kind": block.kind,
                       "damping_ratio": model.spring.damping_ratio if ratio is None else ratio,
                       "stiffness_N_m": stiffness, "height_m": np.array(heights)})
    return curves


#: Why ``least_squares`` stopped, by its status.
_STOPS = {1: "gradient below gtol", 2: "cost change below ftol", 3: "step below xtol",
          4: "cost change and step below ftol and xtol"}


def _current(model: Model, path: str) -> float:
    if path == PROFILE_PATH:
        return float(model.coil.force_constant_profile[0])
    return float(field_value(model, path))


def _quantities(block: Block, paths: Sequence[str]) -> list[str]:
    if not block.size(paths):
        return []
    c = block.data.columns
    return {"heights": ["height_m"], "peak": ["stiffness_N_m", "height_m"],
            "trajectory": [q for q in TRAJECTORY_SIGNALS if q in c],
            "force_sensor": ["force_N"]}[block.kind]


def _combination(paths: Sequence[str], direction: np.ndarray) -> str:
    terms = [f"{v:+.2f} {p}" for p, v in zip(paths, direction) if abs(v) > 0.05]
    return " ".join(terms) + " (in units of each field's bounds)"


def _residual_table(blocks: Sequence[Block], sizes: Sequence[int],
                    predictions: Sequence[Prediction]) -> dict[str, list]:
    table: dict[str, list] = {k: [] for k in ("file", "kind", "row", "x", "x_quantity",
                                              "quantity", "measured", "fitted", "sd",
                                              "normalised")}
    for block, prediction in zip([b for b, s in zip(blocks, sizes) if s], predictions):
        p = prediction
        n = len(p.measured)
        table["file"] += [str(block.data.path)] * n
        table["kind"] += [block.kind] * n
        table["row"] += list(p.row)
        table["x"] += list(map(float, p.x))
        table["x_quantity"] += [p.x_quantity] * n
        table["quantity"] += list(p.quantity)
        table["measured"] += list(map(float, p.measured))
        table["fitted"] += list(map(float, p.modelled))
        table["sd"] += list(map(float, p.sd))
        table["normalised"] += list(map(float, (p.modelled - p.measured) / p.sd))
    return table
