"""A controller comparison's problem file: the controllers, runs, sensors, mismatch and
disturbance, and the mismatched models it names (see :mod:`leap_opt.studies.comparison`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from ...engines.integration import Integration
from ...io import shipped_file
from ...hoppers.leap.model import Model, field_value, with_fields
from ...control.registry import CONTROLLER_NAMES
from ...embedded.rows import COMPARABLE
from ...schema import Config, ProblemFile, check, read_config
from ...control.sensors import RAIL_COUNTS_PER_M, STROKE_COUNTS_PER_M, CurrentAdc, Sensors

#: The shipped default problem.
DEFAULT_PROBLEM = shipped_file("problems", "compare_controllers.yaml")
#: Mismatched parameters: short name -> model field.
MISMATCH_FIELDS = {"m1": "torso_mass_kg", "b": "spring.damping_N_s_m",
                   "Kf": "coil.force_constant_N_A"}


@dataclass(frozen=True)
class AdcSettings(Config):
    """The current sensor into its ADC, as the board reads it
    (:class:`~leap_opt.control.sensors.CurrentAdc`; by default an ACS712-05B into a 12-bit
    ADS1015 read over 0 to 4.096 V)."""

    sensitivity_V_A: float = field(default=0.185, metadata=check(gt=0))
    zero_current_V: float = field(default=2.5, metadata=check(ge=0))
    full_scale_V: float = field(default=4.096, metadata=check(gt=0))
    bits: int = field(default=12, metadata=check(ge=2, le=16))

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.zero_current_V >= self.full_scale_V:
            raise ValueError(f"zero_current_V: must be below full_scale_V "
                             f"({self.full_scale_V:g} V), got {self.zero_current_V:g}")


@dataclass(frozen=True)
class SensorSettings(Config):
    """The sampled loops' sensors: the stroke encoder with the paper's 4724 counts/m
    (``encoder`` false: exact stroke and rate), quadrature, and the current sensor's Gaussian
    noise (standard deviation) and bias [A], seeded; ``adc`` the current sensor's ADC (null:
    the current is read in amperes); the board's encoder counter's bits and its reading at zero
    stroke (for ``leap-opt export``); the rail's encoder, with the paper's 788 counts/m
    (``rail_encoder`` false: none; x4 with ``quadrature``), its counter's bits and its reading
    at zero height (read by the controllers whose registry entry says ``reads_rail``)."""

    encoder: bool = True
    quadrature: bool = True
    current_noise_A: float = field(default=0.0, metadata=check(ge=0))
    current_bias_A: float = 0.0
    seed: int = 0
    adc: AdcSettings | None = None
    encoder_bits: int = field(default=32, metadata=check(ge=8, le=32))
    encoder_zero_counts: int = field(default=0, metadata=check(ge=0))
    rail_encoder: bool = True
    rail_bits: int = field(default=32, metadata=check(ge=8, le=32))
    rail_zero_counts: int = field(default=0, metadata=check(ge=0))

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("encoder", "rail"):
            bits, zero = getattr(self, f"{name}_bits"), getattr(self, f"{name}_zero_counts")
            if zero >= 2**bits:
                raise ValueError(f"{name}_zero_counts: must be below 2**{name}_bits "
                                 f"({2**bits}), got {zero}")

    def sensors(self) -> Sensors:
        """The :class:`~leap_opt.control.sensors.Sensors` these settings describe."""
        adc = None if self.adc is None else CurrentAdc(
            self.adc.sensitivity_V_A, self.adc.zero_current_V, self.adc.full_scale_V,
            self.adc.bits)
        return Sensors(STROKE_COUNTS_PER_M if self.encoder else None, self.quadrature,
                       self.current_noise_A, self.current_bias_A, self.seed, adc,
                       self.encoder_bits, self.encoder_zero_counts,
                       RAIL_COUNTS_PER_M if self.rail_encoder else None, self.rail_bits,
                       self.rail_zero_counts)


@dataclass(frozen=True)
class ComparisonProblem(ProblemFile):
    """A controller comparison (``problems/compare_controllers.yaml``; see
    :mod:`leap_opt.studies.comparison`). ``requested_height_m`` is the apex regulator's height (by
    default :data:`REGULATOR_HEIGHT_SHARE` of the bang-bang orbit's); ``optimal_problem`` an
    optimal-hop problem file relative to this one (the shipped one when null); ``integrator``
    how the runs integrate (the designs' orbits use its engine with their own tolerances);
    ``sample_phases`` how many nominal runs a sampled loop gets, its samples shifted by equal
    fractions of a period (:func:`~leap_opt.studies.comparison.runs.sample_phases`); ``model`` a
    model file relative to this one (``--model`` overrides it)."""

    name: str
    controllers: tuple[str, ...] = field(default=CONTROLLER_NAMES,
                                         metadata=check(choices=tuple(COMPARABLE),
                                                        min_len=1))
    duration_s: float = field(default=5.0, metadata=check(gt=0))
    sample_rate_hz: float = field(default=1000.0, metadata=check(gt=0))
    sensors: SensorSettings = field(default_factory=SensorSettings)
    requested_height_m: float | None = field(default=None, metadata=check(gt=0))
    optimal_problem: str | None = None
    mismatch: float = field(default=0.2, metadata=check(gt=0, lt=1))
    drop_factor: float = field(default=2.0, metadata=check(gt=1))
    recovery_tolerance: float = field(default=0.05, metadata=check(gt=0, lt=1))
    sample_phases: int = field(default=8, metadata=check(ge=1))
    integrator: Integration = field(default_factory=Integration)
    model: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        reads_rail = [name for name in self.controllers if COMPARABLE[name].reads_rail]
        if reads_rail and not self.sensors.rail_encoder:
            raise ValueError("sensors.rail_encoder: is false, but the rail's encoder is read "
                             f"by {', '.join(reads_rail)} (set it true, or leave those "
                             "controllers out)")


def load_comparison_problem(path: str | Path | None = None) -> tuple[ComparisonProblem, Path]:
    """Read and validate a comparison problem (the shipped default when ``path`` is None)."""
    return read_config(ComparisonProblem, path, DEFAULT_PROBLEM)



def mismatch_changes(share: float) -> dict[str, tuple[str, float]]:
    """The mismatch cases by name (``m1-20%``, ...): the field of :data:`MISMATCH_FIELDS` each
    changes and its factor, ``1 -+ share``."""
    return {f"{short}{sign}{100 * share:g}%": (path, factor)
            for short, path in MISMATCH_FIELDS.items()
            for sign, factor in (("-", 1 - share), ("+", 1 + share))}


def mismatch_cases(model: Model, share: float) -> dict[str, Model]:
    """The mismatched models by case name (:func:`mismatch_changes`), the damping held at its
    nominal value in N s/m (a heavier torso does not change the spring's damper)."""
    base = dataclasses.replace(model, spring=dataclasses.replace(
        model.spring, damping_ratio=None, damping_N_s_m=model.damping_N_s_m))
    return {case: with_fields(base, {path: field_value(base, path) * factor})
            for case, (path, factor) in mismatch_changes(share).items()}

