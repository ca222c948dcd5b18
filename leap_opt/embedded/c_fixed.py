"""The integer-only (fixed-point) C99 source of an :class:`~leap_opt.embedded.design.
ExportDesign`, for a core without a floating-point unit, and the bound it keeps.

Formats: voltages in Q(31-Fv).Fv and currents (the servo's integral among them) in
Q(31-Fi).Fi, ``int32_t``; each F is the most fractional bits that hold the signal class's
bound with a bit to spare, the bound taken from the ranges a simulation observed times
:data:`MARGIN` (the stroke's change a sample, the integral, the reference model's current) and
from the sensors' own ranges (every ADC code). Every product is an ``int64_t`` rounded half
away from zero to its format (``mul_wide``) and saturated to ``int32_t`` (``mul_q``), but
where a sum of products is saturated as a whole; every sum is saturated; there is no division
at run time (the constants are the designer's, divided beforehand). The servo's stroke change
a sample beyond the observed range times the margin saturates there.

The bound (:meth:`FixedFormat.command_error_bound_V`): against the float64 law on the same
readings, the command differs by at most ``c0 + c1 n`` volts ``n`` samples after reset, ``c0``
the roundings and the constants' quantisation of one sample carried through the law (the
reference model's error summed as its pole contracts it), ``c1`` the integral gain times one
sample's current error (the integral sums it), as long as both laws take the same decisions
(the direction, a saturation) and the stroke change stays in range.

The apex regulator's fixed form folds its section's heights into its constants: with ``top``
the rail's count at the apex and ``pair`` the sum of the stroke's counts at the plateau's first
and last sample, the hop's voltage is ``APEX_VOLTS - VOLTS_PER_TOP top - VOLTS_PER_PAIR pair -
W`` and the summed height error, kept in volts as ``W`` (the gain on it times the sum), grows
by ``SUM_PER_TOP top + SUM_PER_PAIR pair + SUM_AT_ZERO`` at each apex. The only decisions are
the integer ones (the direction, the apex), which both laws share, and the clamp, which is
1-Lipschitz; so the command's error is within ``c0 + c1 m`` volts ``m`` apexes after init,
``c0`` the roundings and quantisation of one hop's voltage and ``c1`` those of one update of
``W``, as long as ``top`` and ``pair`` stay in the observed ranges times the margin.

The board tracker's fixed form is its folded map (:meth:`~leap_opt.control.sampled_tracking.
SampledTrackingLaw.folded_tables`): ``OFFSET_TABLE[j] - STROKE_GAINS[j] stroke -
CHANGE_GAINS[j] change``, its two products taken in 64 bits and their sum saturated once, so
that a reading beyond every range gives the limit of the exact sum's sign. Nothing is carried
from sample to sample (the window holds integers), so its bound is one sample's: the offset's
rounding, the two products' and the gain tables' quantisation times the stroke's and the
change's observed ranges times the margin (``c1 = 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..control.servo import STICTION_N
from .c_float import (_BOOKKEEPING, _COUNTS_BETWEEN, _law_parts, _lifecycle, _provenance,
                      _signature, _unread, declaration)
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
        fractional bits: the integer just below 2^30 (30 significant bits), the shift between
        1 and 62 (a value under 2^-32 of its output's unit keeps fewer: the stated bound
        counts that quantisation); ``ValueError`` if it would not fit an ``int32_t``."""
        scale = 2.0 ** (out_frac - x_frac)
        shift = (min(62, max(1, 30 - math.ceil(math.log2(abs(value) * scale)))) if value
                 else 1)
        integer = round(value * scale * 2**shift)
        if abs(integer) >= 2**31:
            raise ValueError(f"the constant {value!r} does not fit an int32_t from {x_frac} to "
                             f"{out_frac} fractional bits")
        return cls(value, integer, shift)

    def error(self, x_frac: int, out_frac: int) -> float:
        """``|integer / 2^shift / 2^(out - x) - value|``."""
        return abs(self.integer / 2**self.shift / 2.0 ** (out_frac - x_frac) - self.value)


@dataclass(frozen=True)
class ScaledTable:
    """A table of constants multiplying a ``x_frac``-bit signal into ``out_frac`` bits with
    one shift: ``mul_wide(x, integers[j], shift)``, the shift :class:`Scaled`'s for the
    largest entry."""

    values: tuple[float, ...]
    integers: tuple[int, ...]
    shift: int

    @classmethod
    def of(cls, values: tuple[float, ...], x_frac: int, out_frac: int) -> ScaledTable:
        """The integers nearest ``values`` at the shift of the largest (see
        :meth:`Scaled.of`)."""
        shift = Scaled.of(max(values, key=abs), x_frac, out_frac).shift
        scale = 2.0 ** (out_frac - x_frac + shift)
        return cls(values, tuple(round(v * scale) for v in values), shift)

    def error(self, x_frac: int, out_frac: int) -> float:
        """The largest entry's quantisation (see :meth:`Scaled.error`)."""
        return max(Scaled(v, k, self.shift).error(x_frac, out_frac)
                   for v, k in zip(self.values, self.integers))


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

    @classmethod
    def choose_apex(cls, design: ExportDesign, moved_counts: int, top_counts: int,
                    pair_counts: int, sum_V: float) -> FixedFormat:
        """The apex regulator's, from the largest stroke change a sample [counts], rail count
        at an apex and sum of the stroke's counts at a plateau's ends [counts] and summed
        height error times its gain [V] a simulation observed (each times :data:`MARGIN`;
        the sum at least the saturation)."""
        vmax = design.volts_max
        top, pair = (max(1, math.ceil(MARGIN * c)) for c in (top_counts, pair_counts))
        terms = _apex_terms(design)
        total = max(MARGIN * sum_V, vmax)
        volts = max(vmax, abs(terms["APEX_VOLTS"]) + abs(terms["VOLTS_PER_TOP"]) * top
                    + abs(terms["VOLTS_PER_PAIR"]) * pair + total)
        if _frac_bits(volts) < MIN_FRAC_BITS:
            raise ValueError(f"sensors: the hop's voltage terms reach {volts:.3g} V (the "
                             "observed readings times the margin), which leaves "
                             f"{_frac_bits(volts)} fractional bits in an int32_t (the fixed "
                             f"variant needs {MIN_FRAC_BITS})")
        moved = max(1, math.ceil(MARGIN * moved_counts))
        return cls(_frac_bits(volts), 0, moved, {"volts_V": volts, "top_counts": top,
                                                 "pair_counts": pair, "sum_V": total})

    @classmethod
    def choose_tracking(cls, design: ExportDesign, stroke_counts: int,
                        change_counts: int) -> FixedFormat:
        """The board tracker's, from the largest stroke [counts] and change of the stroke over
        its window [counts] a simulation observed (each times :data:`MARGIN`)."""
        tracking = design.tracking
        assert tracking is not None
        stroke, change = (max(1, math.ceil(MARGIN * c)) for c in (stroke_counts, change_counts))
        offsets, stroke_gains, change_gains = tracking.folded_tables()
        volts = max(design.volts_max, abs(tracking.flight_volts_V), max(
            abs(v) + abs(g) * stroke + abs(h) * change
            for v, g, h in zip(offsets, stroke_gains, change_gains)))
        if _frac_bits(volts) < MIN_FRAC_BITS:
            raise ValueError(f"sensors: the stance's voltage terms reach {volts:.3g} V (the "
                             "observed readings times the margin), which leaves "
                             f"{_frac_bits(volts)} fractional bits in an int32_t (the fixed "
                             f"variant needs {MIN_FRAC_BITS})")
        return cls(_frac_bits(volts), 0, 1, {"volts_V": volts, "stroke_counts": stroke,
                                             "change_counts": change})

    @property
    def fractions(self) -> dict[str, int]:
        """The fractional bits by signal class, ``{"volts": Fv, "amperes": Fi}`` (what the
        header's and the state's formats read)."""
        return {"volts": self.volts_frac, "amperes": self.amperes_frac}

    def tables(self, design: ExportDesign) -> dict[str, tuple[ScaledTable, int, int]]:
        """The products' tables (the board tracker's gains): ``(scaled, x_frac, out_frac)``
        by name."""
        tracking = design.tracking
        if tracking is None:
            return {}
        _, stroke_gains, change_gains = tracking.folded_tables()
        fv = self.volts_frac
        return {"STROKE_GAINS": (ScaledTable.of(stroke_gains, 0, fv), 0, fv),
                "CHANGE_GAINS": (ScaledTable.of(change_gains, 0, fv), 0, fv)}

    def constants(self, design: ExportDesign) -> dict[str, tuple[Scaled, int, int]]:
        """The products' constants: ``(scaled, x_frac, out_frac)`` by name."""
        fv, fi, law = self.volts_frac, self.amperes_frac, design.law
        products = {"DUTY_PER_VOLT": (design.pwm_top / design.volts_max, fv, 0)}
        if design.regulator is not None:
            terms = _apex_terms(design)
            products.update({name: (terms[name], 0, fv) for name in _APEX_PRODUCTS})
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

    def levels(self, design: ExportDesign) -> dict[str, tuple[int | tuple[int, ...], str]]:
        """The constants that are levels, ``value * 2^F`` rounded (a table's a tuple), and
        what each is."""
        fv, fi, law = self.volts_frac, self.amperes_frac, design.law
        values = {"VOLTS_MAX": (round(design.volts_max * 2**fv), f"the saturation [V, Q.{fv}]")}
        if design.regulator is not None:
            terms = _apex_terms(design)
            values.update({name: (round(terms[name] * 2**fv), f"{what} [V, Q.{fv}]")
                           for name, what in _APEX_LEVELS.items()})
        profile, tracking = design.profile, design.tracking
        if profile is not None:
            values["FLIGHT_VOLTS"] = (round(profile.flight_volts_V * 2**fv),
                                      f"the flights' voltage [V, Q.{fv}]")
        if tracking is not None:  # the table's voltages corrected, then clamped
            values["OFFSET_TABLE"] = (
                tuple(round(v * 2**fv) for v in tracking.folded_tables()[0]),
                f"the stance's voltage at each sample from the touchdown read, at zero stroke "
                f"and change [V, Q.{fv}]")
        elif profile is not None:  # (its table is within the saturation: no clamp reads it)
            del values["VOLTS_MAX"]
            values["VOLTS_TABLE"] = (tuple(round(v * 2**fv) for v in profile.stance_volts_V),
                                     f"the stance's voltage at each sample from the touchdown "
                                     f"read [V, Q.{fv}]")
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

    def command_error_bound(self, design: ExportDesign) -> dict[str, float]:
        """:meth:`command_error_bound_V` by name: ``per_run`` (``c0``) and ``per_sample`` or,
        for the apex regulator, ``per_apex`` (``c1``) [V]."""
        c0, c1 = self.command_error_bound_V(design)
        return {"per_run": c0, "per_apex" if design.regulator is not None else "per_sample": c1}

    def command_error_bound_V(self, design: ExportDesign) -> tuple[float, float]:
        """``(c0, c1)``: the command's error is within ``c0 + c1 n`` volts ``n`` samples after
        reset, or for the apex regulator ``n`` apexes after init (see the module
        docstring)."""
        servo = design.law.servo
        lsb_v, lsb_i = 2.0**-self.volts_frac, 2.0**-self.amperes_frac
        c = self.constants(design)
        b = self.bounds

        def quantised(name: str, signal: float) -> float:
            scaled, x, out = c[name]
            return scaled.error(x, out) * signal

        if design.regulator is not None:
            # a hop's voltage: APEX_VOLTS's and VOLTS_MAX's roundings, two products'; an
            # update of W: SUM_AT_ZERO's rounding, two products'
            top, pair = b["top_counts"], b["pair_counts"]
            return (2.0 * lsb_v + quantised("VOLTS_PER_TOP", top)
                    + quantised("VOLTS_PER_PAIR", pair) + 1e-12,
                    1.5 * lsb_v + quantised("SUM_PER_TOP", top)
                    + quantised("SUM_PER_PAIR", pair) + 1e-12)
        if design.tracking is not None:
            # OFFSET_TABLE's rounding, two products' roundings and their tables'
            # quantisation; the clamp is 1-Lipschitz
            t = self.tables(design)
            return (1.5 * lsb_v + sum(t[name][0].error(0, self.volts_frac) * b[signal]
                                      for name, signal in (("STROKE_GAINS", "stroke_counts"),
                                                           ("CHANGE_GAINS", "change_counts")))
                    + 1e-12, 0.0)
        if servo is None:
            return (0.5 * lsb_v + 1e-12, 0.0)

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


#: The apex regulator's products, each a count times volts [V/count] (:func:`_apex_terms`).
_APEX_PRODUCTS = ("VOLTS_PER_TOP", "VOLTS_PER_PAIR", "SUM_PER_TOP", "SUM_PER_PAIR")
#: Its levels, and what each is.
_APEX_LEVELS = {"APEX_VOLTS": "the hop's voltage at top = pair = 0",
                "NOMINAL_VOLTS": "the voltage of the requested orbit",
                "SUM_AT_ZERO": "W's change at top = pair = 0"}


def _apex_terms(design: ExportDesign) -> dict[str, float]:
    """The apex regulator's heights folded into its gains (see the module docstring), in
    volts and volts a count."""
    regulator = design.regulator
    assert regulator is not None
    c = {name: float(value) for name, (_, value, _) in design.constants().items()}
    height = c["RAIL_STEP"], c["APEX_HEIGHT"], c["GAIN_HEIGHT"], c["ROW_HEIGHT"]
    stroke = c["STROKE_STEP"], c["APEX_STROKE"], c["GAIN_STROKE"], c["ROW_STROKE"]
    # a reading's height at zero counts less the orbit's: the count's middle, less the apex
    offset = [0.5 * step - apex for step, apex, _, _ in (height, stroke)]
    gain_sum = c["GAIN_SUM"]
    return {"APEX_VOLTS": c["NOMINAL_VOLTS"] - height[2] * offset[0] - stroke[2] * offset[1],
            "NOMINAL_VOLTS": c["NOMINAL_VOLTS"],
            "VOLTS_PER_TOP": height[2] * height[0], "VOLTS_PER_PAIR": 0.5 * stroke[2] * stroke[0],
            "SUM_PER_TOP": gain_sum * height[3] * height[0],
            "SUM_PER_PAIR": 0.5 * gain_sum * stroke[3] * stroke[0],
            "SUM_AT_ZERO": gain_sum * (height[3] * offset[0] + stroke[3] * offset[1])}


def header(design: ExportDesign, fmt: FixedFormat) -> str:
    """``<prefix>_controller.h`` of the fixed-point variant."""
    return _header(design, fmt.fractions)


_SERVO = """\
    if (direction != 0) {
        current_ref = direction > 0 ? REFERENCE_MAX : -REFERENCE_MAX;
        if (moved < 0) {
            current_ref = sat32((int64_t)current_ref - STICTION_COMPRESS);
        } else if (moved > 0) {
            current_ref = sat32((int64_t)current_ref - STICTION_EXTEND);
        }
    }
    code = adc_code > ADC_MAX_CODE ? ADC_MAX_CODE : adc_code;
    current = sat32((int64_t)mul_q((int32_t)code, AMPS_PER_CODE, AMPS_PER_CODE_SHIFT)
                    - ZERO_AMPS);
    emf = mul_q(moved, EMF_PER_COUNT, EMF_PER_COUNT_SHIFT);
    error = sat32((int64_t)current - state->model_current);
    feedforward = sat32((int64_t)mul_q(current_ref, RESISTANCE, RESISTANCE_SHIFT) + emf);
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


#: The servo's stroke change a sample, saturated where its formats hold (C text).
_SATURATE_MOVED = ("    moved = moved > MOVED_MAX ? MOVED_MAX : "
                   "(moved < -MOVED_MAX ? -MOVED_MAX : moved);\n")

#: The regulator's update in fixed point (C text; see the module docstring).
_APEX_UPDATE = """\
            int32_t pair = sat32((int64_t)state->first + state->last);
            int32_t hop = sat32((int64_t)APEX_VOLTS
                                - mul_q(state->top, VOLTS_PER_TOP, VOLTS_PER_TOP_SHIFT)
                                - mul_q(pair, VOLTS_PER_PAIR, VOLTS_PER_PAIR_SHIFT)
                                - state->integral);
            state->hop_volts = hop < 0 ? 0 : (hop > VOLTS_MAX ? VOLTS_MAX : hop);
            saturated = state->hop_volts != hop;
            state->integral = sat32((int64_t)state->integral
                                    + mul_q(state->top, SUM_PER_TOP, SUM_PER_TOP_SHIFT)
                                    + mul_q(pair, SUM_PER_PAIR, SUM_PER_PAIR_SHIFT)
                                    + SUM_AT_ZERO);
"""


#: The board tracker's voltage in fixed point (C text; see the module docstring).
_TRACKING_VOLTS = """\
    if (state->in_stance) {
        /* the products unsaturated (under 2^62 each: a change under 2^32 times a gain
           under 2^31), their sum saturated once, so that its sign is the exact one's */
        unclamped = sat32((int64_t)OFFSET_TABLE[state->stance_sample]
                          - mul_wide(stroke, STROKE_GAINS[state->stance_sample],
                                     STROKE_GAINS_SHIFT)
                          - mul_wide(change, CHANGE_GAINS[state->stance_sample],
                                     CHANGE_GAINS_SHIFT));
        volts = clamp_volts(unclamped);
        saturated = volts != unclamped;
    } else {
        volts = FLIGHT_VOLTS;
    }
"""


def source(design: ExportDesign, fmt: FixedFormat) -> str:
    """``<prefix>_controller.c``, integer only."""
    pre, servo = design.prefix, design.law.servo is not None
    regulator = design.regulator is not None
    floats = design.constants()
    ints = {name: c for name, c in floats.items() if c[0] != "float"}
    lines = [declaration(ctype, name, value, what).rstrip("\n")
             for name, (ctype, value, what) in ints.items()]
    if servo:  # (the others read the stroke's change only for its sign)
        lines.append(f"static const int32_t MOVED_MAX = {fmt.moved_max};  /* the stroke's "
                     "change a sample saturates here [counts] */")
    lines += [declaration("int32_t", name, value, what).rstrip("\n")
              for name, (value, what) in fmt.levels(design).items()]
    for name, (scaled, x, out) in fmt.constants(design).items():
        lines.append(f"static const int32_t {name} = {scaled.integer};  /* {scaled.value!r} "
                     f"from {x} to {out} fractional bits */")
        lines.append(f"static const unsigned {name}_SHIFT = {scaled.shift}u;")
    for name, (table, x, out) in fmt.tables(design).items():
        what = floats[name][2]
        lines.append(declaration("int32_t", name, table.integers, f"{what} from {x} to {out} "
                                 "fractional bits").rstrip("\n"))
        lines.append(f"static const unsigned {name}_SHIFT = {table.shift}u;")
    declarations, clamp, body, reset = _law_parts(design, "int32_t", _SERVO, _APEX_UPDATE,
                                                  _TRACKING_VOLTS)
    return f"""\
{_provenance(design)}
#include "{pre}_controller.h"

""" + "\n".join(lines) + f"""

{_COUNTS_BETWEEN}
static int32_t sat32(int64_t x)
{{
    return x > INT32_MAX ? INT32_MAX : (x < INT32_MIN ? INT32_MIN : (int32_t)x);
}}

/* round(a k / 2^shift), half away from zero; |a k| < 2^63, 1 <= shift <= 62 */
static int64_t mul_wide(int64_t a, int32_t k, unsigned shift)
{{
    int64_t p = a * k;
    uint64_t m = p < 0 ? (uint64_t)(-p) : (uint64_t)p;
    m = (m + ((uint64_t)1 << (shift - 1u))) >> shift;
    return p < 0 ? -(int64_t)m : (int64_t)m;
}}

/* the same of two int32_t, saturated to int32_t */
static int32_t mul_q(int32_t a, int32_t k, unsigned shift)
{{
    return sat32(mul_wide(a, k, shift));
}}

{_lifecycle(pre, clamp, reset, regulator)}
{_signature(pre)}
{{
    {pre}_command out;
    int32_t stroke = counts_between(encoder_counts, ENCODER_ZERO, ENCODER_MASK, ENCODER_SIGN);
    int32_t moved = state->primed ? counts_between(encoder_counts, state->previous_counts,
                                                   ENCODER_MASK, ENCODER_SIGN) : 0;
    int32_t direction = stroke > THRESHOLD_COUNTS ? 0 : (moved < 0 ? -1 : 1);
    int32_t volts, duty;
    int32_t saturated = 0;
{declarations}
{_unread(design)}{_SATURATE_MOVED if servo else ""}{body}
{_BOOKKEEPING}    duty = mul_q(volts, DUTY_PER_VOLT, DUTY_PER_VOLT_SHIFT);
    out.duty = duty > PWM_TOP ? PWM_TOP : (duty < -PWM_TOP ? -PWM_TOP : duty);
    out.volts = volts;
    return out;
}}
"""


__all__ = ["FixedFormat", "MARGIN", "MIN_FRAC_BITS", "Scaled", "header", "source"]
