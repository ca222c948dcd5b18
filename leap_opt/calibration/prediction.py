"""The model's predictions of a calibration's datasets: one block of residual rows per dataset,
with exact derivatives where the orbits give them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..controllers import BangBang
from ..integration import Integration
from ..model import Model, with_fields
from ..orbit import periodic_orbit
from ..simulation import simulate
from .measurements import TRAJECTORY_SIGNALS, Measurements
from .problem import PROFILE_PATH

#: How far from the reported stiffness the model's peak is searched for [N/m].
PEAK_WINDOW_N_M = 200.0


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
    """The residuals of one dataset (see :mod:`leap_opt.calibration` for each kind)."""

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
        traces = {"torso_height_m": run.state("q1_m")[keep], "stroke_m": run.state("q2_m")[keep],
                  "current_A": run.state("current_A")[keep],
                  "voltage_V": run.signals["voltage_V"][keep]}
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

