"""Calibration: model fields fitted to measurements by weighted least squares
(``leap-opt calibrate``).

A calibration problem (``problems/calibrate_*.yaml``) names the model fields to fit (bounds, a
start, optionally a prior), fields fixed beforehand (values measured elsewhere) and datasets,
each a CSV file with unit-suffixed columns of one of the
:data:`~leap_opt.studies.calibration.problem.DATA_KINDS`:

``heights``
    steady hop heights against the spring: ``stiffness_N_m, height_m`` (optional
    ``damping_ratio``, ``weight``; repeated trials per spring allowed), the paper's Fig. 8.
    The model's height is its periodic orbit's apex, with exact gradients from the orbit's
    sensitivities.
``peak``
    where the height peaks over the stiffness and how high: ``stiffness_N_m, height_m``
    (optional ``damping_ratio``). The model's peak is the highest steady hop within
    :data:`~leap_opt.studies.calibration.prediction.PEAK_WINDOW_N_M` of the reported stiffness,
    found by a bounded scalar search on periodic orbits (the height has a corner at its peak, where
    the hop changes regime, so a quadratic model of it would not do).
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

from .fit import FD_STEP, calibrate
from .measurements import (COLUMNS, TRAJECTORY_SIGNALS, LineFit, Measurements, line_fit,
                           read_measurements)
from .prediction import PEAK_WINDOW_N_M, Block, Prediction
from .problem import (DATA_KINDS, DEFAULT_PROBLEM, PROFILE_PATH, CalibrationProblem, Dataset,
                      FittedField, FixedField, Noise, ProfileSpec, load_calibration_problem,
                      parabolic_profile, with_values)
from .result import Calibration, Estimate

__all__ = ["DEFAULT_PROBLEM", "DATA_KINDS", "PROFILE_PATH", "TRAJECTORY_SIGNALS", "COLUMNS",
           "PEAK_WINDOW_N_M", "FD_STEP", "FittedField", "Noise", "Dataset", "FixedField",
           "ProfileSpec", "CalibrationProblem", "load_calibration_problem", "parabolic_profile",
           "with_values", "Measurements", "read_measurements", "Prediction", "Block", "LineFit",
           "line_fit", "Estimate", "Calibration", "calibrate"]
