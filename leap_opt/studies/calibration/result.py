"""A calibration's result: the estimates, how well the data pin them down, its report, tables
and files."""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ...engines.integration import Integration
from ...io import RunFolder, chosen_frame
from ...hoppers.leap.model import Model
from ...status import Status, status_text
from .measurements import LineFit
from .problem import PROFILE_PATH, CalibrationProblem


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
        from ...viz.plots import field_value_text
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
        from ...viz.plots import plot_calibration
        folder.write_csv("calibration.csv", self.rows())
        folder.write_csv("residuals.csv", self.residuals)
        if self.profile:
            folder.write_csv("profile.csv", self.profile_rows())
        folder.write_text("model.yaml", self.model_yaml())
        plot_calibration(self, folder.file("calibration.png"))

    def __repr__(self) -> str:
        values = ", ".join(f"{e.path}={e.value:.4g}" for e in self.estimates)
        return f"Calibration({self.problem.name!r}, {self.status}, {values})"

