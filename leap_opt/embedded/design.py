"""What an exported controller bakes in: the constants of a :class:`~leap_opt.control.servo.
SampledLaw` in the board's units (counts, ADC codes, volts, PWM counts), the output scaling and
the provenance, gathered once so that the C source, the header, the manifest and the summary
all read the same numbers."""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..control.regulator import SampledApexLaw
from ..control.sampled_profile import SampledProfileLaw
from ..control.sampled_tracking import SampledTrackingLaw
from ..control.sensors import Sensors
from ..control.servo import STICTION_N, SampledLaw

#: The numeric variants an export can write: float32, and integer-only fixed point.
VARIANTS = ("float32", "fixed")
#: Each variant's readable name (in comparison tables).
VARIANT_LABELS = {"float32": "float32", "fixed": "fixed-point"}
#: The PWM counts of a full-scale duty by default (a 1000-count period).
DEFAULT_PWM_TOP = 1000
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@dataclass(frozen=True)
class Provenance:
    """Where an export's constants came from (its comment block and manifest).

    Attributes
    ----------
    model_file : str
        The model file, as recorded (a path, or ``built in``).
    model_sha256 : str
        The SHA-256 of its bytes ("" if there is no file).
    controller : str
        The registry's name of the design.
    version : str
        leap-opt's version.
    date : str
        When the export was made (ISO 8601, UTC).
    design_inputs : dict
        What the design read besides the model (sample rate, sensors, the servo's figures).
    """

    model_file: str
    model_sha256: str
    controller: str
    version: str
    date: str
    design_inputs: dict[str, Any]


def file_sha256(path: str | Path | None) -> str:
    """The SHA-256 of a file's bytes, "" for None."""
    return "" if path is None else hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass(frozen=True)
class ExportDesign:
    """An exportable law with its output scaling and provenance.

    Parameters
    ----------
    law : SampledLaw
        The law (an encoder is needed, and an ADC for the servo; the
        :class:`~leap_opt.control.regulator.SampledApexLaw` and the
        :class:`~leap_opt.control.sampled_profile.SampledProfileLaw` read the rail's encoder
        too).
    provenance : Provenance
        Its comment block.
    prefix : str
        The C identifiers' prefix (``leap`` gives ``leap_step``, ``LEAP_SAMPLE_RATE_HZ``).
    pwm_top : int
        The PWM counts of a full-scale duty: ``duty = round(V / Vmax * pwm_top)``.
    variant : str
        One of :data:`VARIANTS`.
    """

    law: SampledLaw
    provenance: Provenance
    prefix: str = "leap"
    pwm_top: int = DEFAULT_PWM_TOP
    variant: str = "float32"

    def __post_init__(self) -> None:
        if not _IDENTIFIER.fullmatch(self.prefix):
            raise ValueError(f"prefix: {self.prefix!r} is not a C identifier")
        if self.variant not in VARIANTS:
            raise ValueError(f"variant: unknown variant {self.variant!r} (choose from "
                             f"{', '.join(VARIANTS)})")
        if not 1 <= self.pwm_top <= 2**24:  # (float32 holds every count up to 2^24)
            raise ValueError(f"pwm_top must be in [1, 2**24], got {self.pwm_top}")
        sensors = self.law.sensors
        if sensors.stroke_resolution_m == 0.0:
            raise ValueError("sensors: the board reads an encoder (stroke_counts_per_m is None)")
        if self.law.servo is not None and sensors.adc is None:
            raise ValueError("sensors: the servo reads the current through an ADC (adc is None)")

    @property
    def regulator(self) -> SampledApexLaw | None:
        """The law, if it is the sampled apex regulator."""
        return self.law if isinstance(self.law, SampledApexLaw) else None

    @property
    def profile(self) -> SampledProfileLaw | None:
        """The law, if it is a voltage profile on the board's readings."""
        return self.law if isinstance(self.law, SampledProfileLaw) else None

    @property
    def tracking(self) -> SampledTrackingLaw | None:
        """The law, if it is the optimal profile's tracker on the board's readings."""
        return self.law if isinstance(self.law, SampledTrackingLaw) else None

    @property
    def reads_rail(self) -> bool:
        """Whether the law reads the rail's counter."""
        return self.regulator is not None or self.profile is not None

    @property
    def bound_counts(self) -> str:
        """What the fixed variant's error bound grows with (the state's counter): the
        ``samples`` since reset, or for the regulator the ``apexes`` (its hop voltages set)."""
        return "apexes" if self.regulator is not None else "samples"

    @property
    def volts_max(self) -> float:
        """The saturation [V]."""
        return self.law.model.coil.max_voltage_V

    def duty(self, volts: float) -> int:
        """The PWM duty of ``volts`` [V], rounded half away from zero, within +-pwm_top."""
        scaled = abs(volts) * (self.pwm_top / self.volts_max) + 0.5
        duty = min(int(scaled), self.pwm_top)
        return duty if volts >= 0 else -duty

    def constants(self) -> dict[str, tuple[str, Any, str]]:
        """The baked-in constants by C name (without the prefix): ``(C type, value, what it
        is, with units)``, a table's value a tuple. Integer ones are exact; the floats are the
        float64 values the float32 source rounds."""
        law, sensors = self.law, self.law.sensors
        bits = sensors.encoder_bits
        step = sensors.stroke_resolution_m
        values: dict[str, tuple[str, Any, str]] = {
            "ENCODER_MASK": ("uint32_t", 2**bits - 1, f"the {bits}-bit counter's mask"),
            "ENCODER_SIGN": ("uint32_t", 2 ** (bits - 1), "its sign bit"),
            "ENCODER_ZERO": ("uint32_t", sensors.encoder_zero_counts,
                             "the counter's reading at zero stroke [counts]"),
            "THRESHOLD_COUNTS": ("int32_t", law.threshold_counts,
                                 "eq (6): off above this stroke [counts]"),
            "RATE_PER_COUNT": ("float", step / law.period_s,
                               "one count a sample, as a stroke rate [m/s]"),
            "VOLTS_MAX": ("float", self.volts_max, "the saturation [V]"),
            "DUTY_PER_VOLT": ("float", self.pwm_top / self.volts_max,
                              "the output scaling [PWM counts/V]"),
            "PWM_TOP": ("int32_t", self.pwm_top, "a full-scale duty [PWM counts]"),
        }
        if self.reads_rail:
            values.update(_rail_constants(sensors))
        regulator, profile = self.regulator, self.profile
        if regulator is not None:
            values.update(_regulator_constants(regulator))
        if profile is not None:
            values.update(_profile_constants(profile))
        tracking = self.tracking
        if tracking is not None:  # the table's voltages corrected, then clamped
            values.update(_tracking_constants(tracking))
        elif profile is not None:  # (its table is within the saturation: no clamp reads it)
            del values["VOLTS_MAX"]
            values["VOLTS_TABLE"] = ("float", profile.stance_volts_V, "the stance's voltage "
                                     "at each sample from the touchdown read [V]")
        servo = law.servo
        if servo is None:
            return values
        adc = sensors.adc
        assert adc is not None
        stiction = STICTION_N if servo.stiction_feedforward else (0.0, 0.0)
        a = servo.model_pole
        values.update({
            "ADC_MAX_CODE": ("uint16_t", adc.max_code, "the ADC's top rail [code]"),
            "AMPS_PER_CODE": ("float", adc.amperes_per_code, "the ADC's scaling [A/code]"),
            "ZERO_AMPS": ("float", adc.zero_current_A,
                          "subtracted: I = code * AMPS_PER_CODE - ZERO_AMPS [A]"),
            "FORCE_MAX": ("float", servo.force_constant_N_A * self.volts_max
                          / servo.resistance_ohm, "the bang-bang force Kf Vmax / R [N]"),
            "STICTION_COMPRESS": ("float", stiction[0], "stiction fed forward, q2' < 0 [N]"),
            "STICTION_EXTEND": ("float", stiction[1], "stiction fed forward, q2' > 0 [N]"),
            "INV_FORCE_CONSTANT": ("float", 1.0 / servo.force_constant_N_A, "1 / Kf [A/N]"),
            "FORCE_CONSTANT": ("float", servo.force_constant_N_A,
                               "Kf, also the back-EMF's Kb [V s/m]"),
            "RESISTANCE": ("float", servo.resistance_ohm, "the design coil's R [ohm]"),
            "GAIN_ERROR": ("float", float(servo.gains[0]),
                           "LQR gain on the current error [V/A]"),
            "GAIN_INTEGRAL": ("float", float(servo.gains[1]),
                              "LQR gain on its running sum [V/A]"),
            "MODEL_POLE": ("float", a, "the reference model's pole exp(-R T / L)"),
            "MODEL_GAIN": ("float", (1 - a) / servo.resistance_ohm,
                           "the reference model's input gain (1 - pole) / R [A/V]"),
        })
        return values

    def state_fields(self, fixed: dict[str, int] | None = None) -> tuple[tuple[str, str, str],
                                                                         ...]:
        """The state struct's fields: ``(C type, name, what it is)``, 4 bytes each. With
        ``fixed`` (the fixed variant's fractional bits, ``{"volts": Fv, "amperes": Fi}``) the
        float ones are ``int32_t`` in their Q formats."""
        fields = (("uint32_t", "samples", "steps since init (saturates)"),
                  ("uint32_t", "saturated", "steps whose voltage saturated since init"),
                  ("uint32_t", "primed", "1 once a sample has been read since reset"),
                  ("uint32_t", "previous_counts", "the previous sample's counter"))
        volts = "" if fixed is None else f", Q{31 - fixed['volts']}.{fixed['volts']}"
        amperes = "" if fixed is None else f", Q{31 - fixed['amperes']}.{fixed['amperes']}"
        number = "float" if fixed is None else "int32_t"
        if self.regulator is not None:
            integral = ("the summed apex height error [m]" if fixed is None else
                        f"the summed apex height error times its gain [V{volts}]")
            return fields + (
                ("uint32_t", "apexes", "hop voltages set at an apex since init (saturates)"),
                (number, "hop_volts", f"this hop's voltage magnitude [V{volts}]"),
                (number, "integral", integral),
                ("uint32_t", "in_flight", "1 while the stroke is above the flight threshold"),
                ("uint32_t", "rose", "1 once the rail's count rose in this flight"),
                ("uint32_t", "done", "1 once this flight's voltage is set"),
                ("int32_t", "top", "the rail's highest count in this flight [counts]"),
                ("int32_t", "first", "the stroke at that count's first sample [counts]"),
                ("int32_t", "last", "the stroke at its last sample so far [counts]"))
        if self.profile is not None:
            tracking = self.tracking
            strokes = () if tracking is None else tuple(
                ("int32_t", f"stroke_{k}", f"the stroke {k} sample{'s' if k > 1 else ''} "
                 "before [counts]") for k in range(1, tracking.rate_samples + 1))
            return fields + (
                ("uint32_t", "in_stance", "1 from the touchdown read to the lift-off read"),
                ("uint32_t", "stance_sample", "the stance's samples since its touchdown "
                 "(stops at the table's last)")) + strokes
        if self.law.servo is None:
            return fields
        return fields + ((number, "integral", f"the summed current error [A{amperes}]"),
                         (number, "model_current", f"the reference model's current "
                          f"[A{amperes}]"))


def _rail_constants(sensors: Sensors) -> dict[str, tuple[str, Any, str]]:
    """The rail's counter."""
    bits = sensors.rail_bits
    return {
        "RAIL_MASK": ("uint32_t", 2**bits - 1, f"the {bits}-bit rail counter's mask"),
        "RAIL_SIGN": ("uint32_t", 2 ** (bits - 1), "its sign bit"),
        "RAIL_ZERO": ("uint32_t", sensors.rail_zero_counts,
                      "the rail counter's reading at zero height [counts]")}


def _profile_constants(law: SampledProfileLaw) -> dict[str, tuple[str, Any, str]]:
    """A board profile's constants (besides the bang-bang law's), its tables aside: both
    encoders' counts per metre, the lift-off's hysteresis, the tables' size and the flights'
    voltage."""
    rail, leg = law.counts_per_m
    return {
        "RAIL_PER_M": ("int32_t", rail, "the rail's counts a metre [1/m]"),
        "STROKE_PER_M": ("int32_t", leg, "the stroke's counts a metre [1/m]"),
        "LIFT_COUNTS": ("int32_t", law.lift_counts,
                        "the foot's height that ends a stance [rail counts]"),
        "TABLE_SIZE": ("uint32_t", len(law.stance_volts_V), "the stance table's entries"),
        "FLIGHT_VOLTS": ("float", law.flight_volts_V, "the flights' voltage [V]")}


def _tracking_constants(law: SampledTrackingLaw) -> dict[str, tuple[str, Any, str]]:
    """The board tracker's tables (besides the board profile's constants), its correction
    folded in (:meth:`~leap_opt.control.sampled_tracking.SampledTrackingLaw.folded_tables`)."""
    offsets, stroke_gains, change_gains = law.folded_tables()
    window = law.rate_samples
    return {
        "OFFSET_TABLE": ("float", offsets, "the stance's voltage at each sample from the "
                         "touchdown read, at zero stroke and change [V]"),
        "STROKE_GAINS": ("float", stroke_gains, "subtracted times the stroke [V/count]"),
        "CHANGE_GAINS": ("float", change_gains, f"subtracted times the stroke's change over "
                         f"{window} sample{'s' if window > 1 else ''} [V/count]")}


def _regulator_constants(law: SampledApexLaw) -> dict[str, tuple[str, Any, str]]:
    """The sampled apex regulator's constants (besides the bang-bang law's and the rail's
    counter): both encoders' counts, the section's apex heights, the gains."""
    regulator, sensors = law.regulator, law.sensors
    assert regulator is not None
    height, stroke = law.section_reads
    n_s = len(regulator.section_rows)
    return {
        "RAIL_STEP": ("float", sensors.rail_resolution_m, "one rail count [m]"),
        "STROKE_STEP": ("float", sensors.stroke_resolution_m, "one stroke count [m]"),
        "APEX_HEIGHT": ("float", regulator.apex_section[height],
                        "the orbit's torso height at the apex [m]"),
        "APEX_STROKE": ("float", regulator.apex_section[stroke],
                        "the orbit's stroke at the apex [m]"),
        "NOMINAL_VOLTS": ("float", regulator.nominal_voltage_V,
                          "the voltage of the requested orbit [V]"),
        "GAIN_HEIGHT": ("float", regulator.gains[height], "LQR gain on the torso height [V/m]"),
        "GAIN_STROKE": ("float", regulator.gains[stroke], "LQR gain on the stroke [V/m]"),
        "GAIN_SUM": ("float", regulator.gains[n_s],
                     "LQR gain on the summed apex height error [V/m]"),
        "ROW_HEIGHT": ("float", regulator.height_row[height],
                       "the apex height's change with the torso height"),
        "ROW_STROKE": ("float", regulator.height_row[stroke],
                       "the apex height's change with the stroke"),
    }


__all__ = ["DEFAULT_PWM_TOP", "ExportDesign", "Provenance", "VARIANTS", "VARIANT_LABELS",
           "file_sha256"]
