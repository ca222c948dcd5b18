"""A calibration's problem file: the fields to fit and to fix, the datasets it names, and the
model with fitted values set (see :mod:`leap_opt.studies.calibration`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...engines.integration import Integration
from ...io import shipped_file
from ...hoppers.leap.model import DAMPING_FIELDS, Model, check_number_field, with_fields
from ...schema import Config, ProblemFile, check, read_config

#: The shipped default problem: the hardware model fitted to the paper's reported numbers.
DEFAULT_PROBLEM = shipped_file("problems", "calibrate_hardware.yaml")
DATA_KINDS = ("heights", "peak", "trajectory", "force_sensor")
#: The path of the force-stroke curve, fitted as its end ratio (see
#: :mod:`leap_opt.studies.calibration`).
PROFILE_PATH = "coil.force_constant_profile"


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
