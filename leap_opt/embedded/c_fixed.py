"""The integer-only (fixed-point) C99 source of an :class:`~leap_opt.embedded.design.
ExportDesign`, for a core without a floating-point unit, and the bound it keeps.

Formats: voltages in Q(31-Fv).Fv and currents (the servo's integral among them) in
Q(31-Fi).Fi, ``int32_t``; each F is the most fractional bits that hold the signal class's
bound with a bit to spare, the bound taken from the ranges a simulation observed times
:data:`MARGIN` (the stroke's change a sample, the integral, the reference model's current) and
from the sensors' own ranges (every ADC code). Every product is an ``int64_t`` rounded half
away from zero to its format and saturated to ``int32_t`` (``mul_q``); every sum is
saturated; there is no division at run time (the constants are the designer's, divided
beforehand). A stroke change beyond the observed range times the margin saturates there.

The bound (:meth:`FixedFormat.command_error_bound_V`): against the float64 law on the same
readings, the command differs by at most ``c0 + c1 n`` volts ``n`` samples after reset, ``c0``
the roundings and the constants' quantisation of one sample carried through the law (the
reference model's error summed as its pole contracts it), ``c1`` the integral gain times one
sample's current error (the integral sums it), as long as both laws take the same decisions
(the direction, a saturation) and the stroke change stays in range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..control.servo import STICTION_N
from .c_float import _BOOKKEEPING, _COUNTS_BETWEEN, _lifecycle, _literal, _provenance
from .c_float import header as _header
from .design import ExportDesign

#: The margin on the observed ranges.
MARGIN = 4.0
#: The fewest fractional bits a signal class may be left with (about 0.4 % of a unit).
MIN_FRAC_BITS = 8


def _frac_bits(bound: float) -> int:
    """The fractional bits of an ``int32_t`` that holds +-2 ``bound`` (a bit to spare)."""
    return 30 - max(0, math.ceil(math.log2(bound)))


@dataclass(frozen=True)
class Scaled:
    """A constant ``value`` multiplying a ``x_frac``-bit signal into ``out_frac`` bits:
    ``mul_q(x, integer, shift)``; ``error`` the quantisation [the constant's unit]."""

    value: float
    integer: int
    shift: int

    @classmethod
    def of(cls, value: float, x_frac: int, out_frac: int) -> Scaled:
        """``integer / 2^shift`` nearest ``value`` from ``x_frac`` to ``out_frac``
        fractional bits, the shift between 1 and 30 and the integer below 2^30 where the value
        allows (a value under one unit of its output keeps fewer significant bits: the stated
        bound counts that quantisation); ``ValueError`` if it would not fit an ``int32_t``."""
        scale = 2.0 ** (out_frac - x_frac)
        shift = max(1, 30 - max(0, math.ceil(math.log2(abs(value) * scale))) if value else 1)
        integer = round(value * scale * 2**shift)
        if abs(integer) >= 2**31:
            raise ValueError(f"the constant {value!r} does not fit an int32_t from {x_frac} to "
                             f"{out_frac} fractional bits")
        return cls(value, integer, shift)

    def error(self, x_frac: int, out_frac: int) -> float:
        """``|integer / 2^shift / 2^(out - x) - value|``."""
        return abs(self.integer / 2**self.shift / 2.0 ** (out_frac - x_frac) - self.value)


@dataclass(frozen=True)
class FixedFormat:
    """The Q formats, the saturation of the stroke's change, and the constants of one
    export (see the module docstring). Build it with :meth:`choose`."""

    volts_frac: int
    amperes_frac: int
    moved_max: int
    bounds: dict[str, float]

    @classmethod
    def choose(cls, design: ExportDesign, moved_counts: int, integral_A: float,
               model_current_A: float) -> FixedFormat:
        """From the largest stroke change a sample [counts], integral and reference-model
        current [A] a simulation observed (each times :data:`MARGIN`)."""
        law, vmax = design.law, design.volts_max
        moved = max(1, math.ceil(MARGIN * moved_counts))
        servo, adc = law.servo, law.sensors.adc
        if servo is None or adc is None:
            return cls(_frac_bits(vmax), 0, moved, {"volts_V": vmax})
        emf = servo.force_constant_N_A * moved * law.sensors.stroke_resolution_m / law.period_s
        current = max(adc.zero_current_A, adc.max_code * adc.amperes_per_code
                      - adc.zero_current_A)
        reference = (vmax / servo.resistance_ohm
                     + max(map(abs, STICTION_N)) / servo.force_constant_N_A)
        model = max(MARGIN * model_current_A, (vmax + emf) / servo.resistance_ohm)
        integral = MARGIN * max(integral_A, current)
        feedforward = servo.resistance_ohm * reference + emf
        amperes = max(current + model, reference, integral)
        volts = float(feedforward + abs(servo.gains[0]) * (current + model)
                      + abs(servo.gains[1]) * integral)
        for what, bound, unit in (("currents", amperes, "A"), ("voltages", volts, "V")):
            if _frac_bits(bound) < MIN_FRAC_BITS:
                raise ValueError(f"sensors: the {what} reach {bound:.3g} {unit} (the ADC's "
                                 "range, the observed ones times the margin), which leaves "
                                 f"{_frac_bits(bound)} fractional bits in an int32_t (the fixed "
                                 f"variant needs {MIN_FRAC_BITS})")
        return cls(_frac_bits(volts), _frac_bits(amperes), moved,
                   {"volts_V": volts, "amperes_A": amperes, "emf_V": emf,
                    "current_A": current, "model_current_A": model, "integral_A": integral,
                    "feedforward_V": feedforward})

    def constants(self, design: ExportDesign) -> dict[str, tuple[Scaled, int, int]]:
        """The products' constants: ``(scaled, x_frac, out_frac)`` by name."""
        fv, fi, law = self.volts_frac, self.amperes_frac, design.law
        products = {"DUTY_PER_VOLT": (design.pwm_top / design.volts_max, fv, 0)}
        servo, adc = law.servo, law.sensors.adc
        if servo is not None and adc is not None:
            a = servo.model_pole
            products.update({
                "AMPS_PER_CODE": (adc.amperes_per_code, 0, fi),
                "EMF_PER_COUNT": (servo.force_constant_N_A * law.sensors.stroke_resolution_m
                                  / law.period_s, 0, fv),
                "RESISTANCE": (servo.resistance_ohm, fi, fv),
                "GAIN_ERROR": (float(servo.gains[0]), fi, fv),
                "GAIN_INTEGRAL": (float(servo.gains[1]), fi, fv),
                "MODEL_POLE": (a, fi, fi),
                "MODEL_GAIN": ((1 - a) / servo.resistance_ohm, fv, fi)})
        return {name: (Scaled.of(value, x, out), x, out)
                for name, (value, x, out) in products.items()}

    def levels(self, design: ExportDesign) -> dict[str, tuple[int, str]]:
        """The constants that are levels, ``value * 2^F`` rounded, and what each is."""
        fv, fi, law = self.volts_frac, self.amperes_frac, design.law
        values = {"VOLTS_MAX": (round(design.volts_max * 2**fv), f"the saturation [V, Q.{fv}]")}
        servo, adc = law.servo, law.sensors.adc
        if servo is not None and adc is not None:
            stiction = STICTION_N if servo.stiction_feedforward else (0.0, 0.0)
            kf = servo.force_constant_N_A
            values.update({
                "ZERO_AMPS": (round(adc.zero_current_A * 2**fi),
                              f"I = code * AMPS_PER_CODE - ZERO_AMPS [A, Q.{fi}]"),
                "REFERENCE_MAX": (round(design.volts_max / servo.resistance_ohm * 2**fi),
                                  f"the bang-bang current Vmax / R [A, Q.{fi}]"),
                "STICTION_COMPRESS": (round(stiction[0] / kf * 2**fi),
                                      f"stiction fed forward / Kf, q2' < 0 [A, Q.{fi}]"),
                "STICTION_EXTEND": (round(stiction[1] / kf * 2**fi),
                                    f"stiction fed forward / Kf, q2' > 0 [A, Q.{fi}]")})
        return values

    def command_error_bound_V(self, design: ExportDesign) -> tuple[float, float]:
        """``(c0, c1)``: the command's error is within ``c0 + c1 n`` volts at the ``n``-th
        sample after reset (see the module docstring)."""
        servo = design.law.servo
        lsb_v, lsb_i = 2.0**-self.volts_frac, 2.0**-self.amperes_frac
        if servo is None:
            return (0.5 * lsb_v + 1e-12, 0.0)
        c = self.constants(design)
        b = self.bounds

        def quantised(name: str, signal: float) -> float:
            scaled, x, out = c[name]
            return scaled.error(x, out) * signal

        level = 0.5 * lsb_i  # each level's rounding
        current = 0.5 * lsb_i + level + quantised("AMPS_PER_CODE", 2**16)
        emf = 0.5 * lsb_v + quantised("EMF_PER_COUNT", self.moved_max)
        reference = 2 * level
        feedforward = (0.5 * lsb_v + servo.resistance_ohm * reference
                       + quantised("RESISTANCE", b["amperes_A"]) + emf)
        a = servo.model_pole
        model = ((1 - a) / servo.resistance_ohm * (feedforward + emf) + 1.0 * lsb_i
                 + quantised("MODEL_POLE", b["model_current_A"])
                 + quantised("MODEL_GAIN", b["volts_V"])) / (1 - a)
        error = current + model
        c0 = (feedforward + abs(servo.gains[0]) * error + 1.0 * lsb_v + 0.5 * lsb_v
              + quantised("GAIN_ERROR", b["amperes_A"])
              + quantised("GAIN_INTEGRAL", b["integral_A"]) + 1e-12)
        return (float(c0), abs(float(servo.gains[1])) * error)


def header(design: ExportDesign, fmt: FixedFormat) -> str:
    """``<prefix>_controller.h`` of the fixed-point variant."""
    return _header(design, {"volts": fmt.volts_frac, "amperes": fmt.amperes_frac})


_SERVO = """\
    if (direction != 0) {
        reference = direction > 0 ? REFERENCE_MAX : -REFERENCE_MAX;
        if (moved < 0) {
            reference = sat32((int64_t)reference - STICTION_COMPRESS);
        } else if (moved > 0) {
            reference = sat32((int64_t)reference - STICTION_EXTEND);
        }
    }
    code = adc_code > ADC_MAX_CODE ? ADC_MAX_CODE : adc_code;
    current = sat32((int64_t)mul_q((int32_t)code, AMPS_PER_CODE, AMPS_PER_CODE_SHIFT)
                    - ZERO_AMPS);
    emf = mul_q(moved, EMF_PER_COUNT, EMF_PER_COUNT_SHIFT);
    error = sat32((int64_t)current - state->model_current);
    feedforward = sat32((int64_t)mul_q(reference, RESISTANCE, RESISTANCE_SHIFT) + emf);
    unsaturated = sat32((int64_t)feedforward
                        - mul_q(error, GAIN_ERROR, GAIN_ERROR_SHIFT)
                        - mul_q(state->integral, GAIN_INTEGRAL, GAIN_INTEGRAL_SHIFT));
    volts = clamp_volts(unsaturated);
    if (volts == unsaturated) {
        state->integral = sat32((int64_t)state->integral + error);
    } else {
        saturated = 1;
    }
    /* the nominal coil's response to the voltage applied, less its back-EMF */
    state->model_current = sat32((int64_t)mul_q(state->model_current, MODEL_POLE,
                                                MODEL_POLE_SHIFT)
        + mul_q(sat32((int64_t)clamp_volts(feedforward) - emf), MODEL_GAIN, MODEL_GAIN_SHIFT));
"""


def source(design: ExportDesign, fmt: FixedFormat) -> str:
    """``<prefix>_controller.c``, integer only."""
    pre, servo = design.prefix, design.law.servo is not None
    floats = design.constants()
    ints = {name: c for name, c in floats.items() if c[0] != "float"}
    lines = [f"static const {ctype} {name} = {_literal(ctype, value)};  /* {what} */"
             for name, (ctype, value, what) in ints.items()]
    lines.append(f"static const int32_t MOVED_MAX = {fmt.moved_max};  /* the stroke's change "
                 "a sample saturates here [counts] */")
    for name, (value, what) in fmt.levels(design).items():
        lines.append(f"static const int32_t {name} = {value};  /* {what} */")
    for name, (scaled, x, out) in fmt.constants(design).items():
        lines.append(f"static const int32_t {name} = {scaled.integer};  /* {scaled.value!r} "
                     f"from {x} to {out} fractional bits */")
        lines.append(f"static const unsigned {name}_SHIFT = {scaled.shift}u;")
    declarations = ("    int32_t reference = 0, current, emf, error, feedforward, unsaturated;\n"
                    "    uint16_t code;\n" if servo else "")
    body = _SERVO if servo else "    volts = direction * VOLTS_MAX;\n"
    reset = ("    state->integral = 0;\n    state->model_current = 0;\n" if servo else "")
    clamp = ("static int32_t clamp_volts(int32_t v)\n{\n    return v > VOLTS_MAX ? VOLTS_MAX : "
             "(v < -VOLTS_MAX ? -VOLTS_MAX : v);\n}\n\n" if servo else "")
    return f"""\
{_provenance(design)}
#include "{pre}_controller.h"

""" + "\n".join(lines) + f"""

{_COUNTS_BETWEEN}
static int32_t sat32(int64_t x)
{{
    return x > INT32_MAX ? INT32_MAX : (x < INT32_MIN ? INT32_MIN : (int32_t)x);
}}

/* round(a k / 2^shift), half away from zero, saturated; shift >= 1 */
static int32_t mul_q(int32_t a, int32_t k, unsigned shift)
{{
    int64_t p = (int64_t)a * k;
    uint64_t m = p < 0 ? (uint64_t)(-p) : (uint64_t)p;
    m = (m + ((uint64_t)1 << (shift - 1u))) >> shift;
    return sat32(p < 0 ? -(int64_t)m : (int64_t)m);
}}

{_lifecycle(pre, clamp, reset)}
{pre}_command {pre}_step({pre}_state *state, uint32_t encoder_counts, uint16_t adc_code)
{{
    {pre}_command out;
    int32_t stroke = counts_between(encoder_counts, ENCODER_ZERO);
    int32_t moved = state->primed ? counts_between(encoder_counts, state->previous_counts) : 0;
    int32_t direction = stroke > THRESHOLD_COUNTS ? 0 : (moved < 0 ? -1 : 1);
    int32_t volts, duty;
    int32_t saturated = 0;
{declarations}
    (void)adc_code;
    moved = moved > MOVED_MAX ? MOVED_MAX : (moved < -MOVED_MAX ? -MOVED_MAX : moved);
{body}
{_BOOKKEEPING}    duty = mul_q(volts, DUTY_PER_VOLT, DUTY_PER_VOLT_SHIFT);
    out.duty = duty > PWM_TOP ? PWM_TOP : (duty < -PWM_TOP ? -PWM_TOP : duty);
    out.volts = volts;
    return out;
}}
"""


__all__ = ["FixedFormat", "MARGIN", "MIN_FRAC_BITS", "Scaled", "header", "source"]
