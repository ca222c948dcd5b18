"""The calibration's fit: weighted least squares over every dataset's residuals, the
covariance of the estimates, the profile along one field and the fitted height curves."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ...control.controllers import BangBang
from ...core.hopper import shape_of
from ...errors import InputError
from ...engines.integration import PRECISE_TOLERANCES, prepared
from ...hoppers.leap.model import Model, field_value, split_unit
from ...status import Status
from .measurements import TRAJECTORY_SIGNALS, line_fit, read_measurements
from .prediction import PEAK_WINDOW_N_M, Block, Prediction
from .problem import PROFILE_PATH, CalibrationProblem, FixedField, _check_path, with_values
from .result import Calibration, Estimate, _at_bound

#: Finite-difference step of a Jacobian column without exact derivatives, relative to the
#: field's bounds (large enough to see through the peak search's and the event times' noise).
FD_STEP = 1e-2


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
    """Fit the problem's fields to its datasets (see :mod:`leap_opt.studies.calibration`).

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
                           shape_of(start_model, paths), BangBang)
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
