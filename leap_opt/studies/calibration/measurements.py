"""A calibration's datasets: their CSV files read and checked, and the line fit of force-sensor
data (Fig. 5)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import InputError
from .problem import CalibrationProblem, Dataset

TRAJECTORY_SIGNALS = ("torso_height_m", "stroke_m", "voltage_V", "current_A")
#: Columns of each kind: (required, optional).
COLUMNS = {
    "heights": (("stiffness_N_m", "height_m"), ("damping_ratio", "weight")),
    "peak": (("stiffness_N_m", "height_m"), ("damping_ratio",)),
    "trajectory": (("time_s",), TRAJECTORY_SIGNALS),
    "force_sensor": (("sensor_voltage_V", "force_N"), ()),
}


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

