"""The float32 C99 library of an :class:`~leap_opt.embedded.design.ExportDesign`: a header
(the API, the sample rate, the sensor scalings, the limits) and a source (the constants with
their provenance, the law of :class:`~leap_opt.control.servo.SampledLaw`, line for line).

The code needs only ``<stdint.h>``: no libm, no allocation, no globals (the constants are
``static const``), one caller-owned state struct. Every binary operator of the step is written
with spaces around it, so that :func:`leap_opt.embedded.count.operations` can count them.
"""

from __future__ import annotations

import json
import textwrap
from typing import Any

from .design import ExportDesign


#: A counter's difference, the same in both variants (C text).
_COUNTS_BETWEEN = """\
/* (a - b) modulo a counter's bits (its mask and sign bit), as a two's-complement number
   (no signed overflow) */
static int32_t counts_between(uint32_t a, uint32_t b, uint32_t mask, uint32_t sign)
{
    uint32_t d = (a - b) & mask;
    if (d & sign) {
        return (int32_t)(d - sign) - (int32_t)(sign - 1u) - 1;
    }
    return (int32_t)d;
}
"""

#: The sampled apex regulator's search for the apex on the rail's counter, the same in both
#: variants but for its update (C text, ``{update}`` the hop voltage's and the sum's).
_APEX_SEARCH = """\
    if (direction != 0) {{
        state->in_flight = 0u;
        state->done = 0u;
    }} else {{
        int32_t top = counts_between(rail_counts, RAIL_ZERO, RAIL_MASK, RAIL_SIGN);
        if (!state->in_flight || top > state->top) {{
            state->rose = state->in_flight;
            state->in_flight = 1u;
            state->top = top;
            state->first = stroke;
            state->last = stroke;
        }} else if (top == state->top) {{
            state->last = stroke;
        }} else if (state->rose && !state->done) {{
            /* the torso has left its highest count: the apex was on that plateau */
{update}            state->done = 1u;
            if (state->apexes < 0xFFFFFFFFu) {{
                state->apexes = state->apexes + 1u;
            }}
        }}
    }}
"""

#: The step's last words in both variants, after its law: the sample's counter kept for the
#: next rate, and the counts of steps and of saturated ones (C text).
_BOOKKEEPING = """\
    state->previous_counts = encoder_counts & ENCODER_MASK;
    state->primed = 1u;
    if (state->samples < 0xFFFFFFFFu) {
        state->samples = state->samples + 1u;
    }
    if (saturated && state->saturated < 0xFFFFFFFFu) {
        state->saturated = state->saturated + 1u;
    }
"""


def _lifecycle(pre: str, clamp: str, reset: str, regulator: bool) -> str:
    """The C of ``<pre>_reset`` (forgetting the previous sample, then ``reset``: the law's own
    state) and ``<pre>_init`` (the counts too: the regulator's apexes among them), after
    ``clamp`` (a helper, or nothing)."""
    apexes = "    state->apexes = 0u;\n" if regulator else ""
    return f"""\
{clamp}void {pre}_reset({pre}_state *state)
{{
    state->primed = 0u;
    state->previous_counts = 0u;
{reset}}}

void {pre}_init({pre}_state *state)
{{
    state->samples = 0u;
    state->saturated = 0u;
{apexes}    {pre}_reset(state);
}}
"""


def _apex_reset(nominal: str, zero: str) -> str:
    """The regulator's part of ``reset`` (C text): the nominal voltage ``nominal``, the sum
    ``zero``, no flight."""
    return (f"    state->hop_volts = {nominal};\n    state->integral = {zero};\n"
            "    state->in_flight = 0u;\n    state->rose = 0u;\n    state->done = 0u;\n"
            "    state->top = 0;\n    state->first = 0;\n    state->last = 0;\n")


#: The regulator's update in float32 (C text): the section's heights read at the plateau, each
#: at the middle of its count, the stroke at the plateau's middle.
_APEX_UPDATE = """\
            float height = ((float)state->top + 0.5f) * RAIL_STEP - APEX_HEIGHT;
            float lowered = (0.5f * ((float)state->first + (float)state->last) + 0.5f)
                * STROKE_STEP - APEX_STROKE;
            float hop = NOMINAL_VOLTS - GAIN_HEIGHT * height - GAIN_STROKE * lowered
                - GAIN_SUM * state->integral;
            state->hop_volts = hop < 0.0f ? 0.0f : (hop > VOLTS_MAX ? VOLTS_MAX : hop);
            saturated = state->hop_volts != hop;
            state->integral = state->integral + ROW_HEIGHT * height + ROW_STROKE * lowered;
"""


def _signature(pre: str) -> str:
    """The step's signature, the same for every law (each reads the readings it needs)."""
    start = f"{pre}_command {pre}_step("
    return (f"{start}{pre}_state *state, uint32_t encoder_counts, uint16_t adc_code,\n"
            f"{' ' * len(start)}uint32_t rail_counts)")


def _unread(design: ExportDesign) -> str:
    """The step's ``(void)`` of the readings ``design``'s law does not read (C text)."""
    unread = [name for name, read in (("adc_code", design.law.servo is not None),
                                      ("rail_counts", design.reads_rail)) if not read]
    return "".join(f"    (void){name};\n" for name in unread)


#: A board profile's stance, the same in both variants (C text): the foot's height read as the
#: rail's counts less the stroke's, each at its count's middle, compared in integers (both
#: sides times 2 and times the other encoder's counts a metre); the stance from the touchdown
#: read to the lift-off read, its samples counted up to the table's last.
_STANCE_READ = """\
    top = counts_between(rail_counts, RAIL_ZERO, RAIL_MASK, RAIL_SIGN);
    rail_side = (2 * (int64_t)top + 1) * STROKE_PER_M;
    leg_side = (2 * (int64_t)stroke + 1) * RAIL_PER_M;
    if (!state->in_stance) {
        if (rail_side <= leg_side) {
            state->in_stance = 1u;
            state->stance_sample = 0u;
        }
    } else if (rail_side - 2 * (int64_t)LIFT_COUNTS * STROKE_PER_M > leg_side) {
        state->in_stance = 0u;
    } else if (state->stance_sample + 1u < TABLE_SIZE) {
        state->stance_sample = state->stance_sample + 1u;
    }
    (void)direction;
"""

#: The board replay's voltage (C text): the table entry in stance, else the flights'.
_REPLAY_VOLTS = ("    volts = state->in_stance ? VOLTS_TABLE[state->stance_sample] : "
                 "FLIGHT_VOLTS;\n")

#: The board tracker's voltage in float32 (C text): the stance's entry corrected by the
#: stroke and its change, clamped.
_TRACKING_VOLTS = """\
    if (state->in_stance) {
        unclamped = OFFSET_TABLE[state->stance_sample]
            - STROKE_GAINS[state->stance_sample] * (float)stroke
            - CHANGE_GAINS[state->stance_sample] * (float)change;
        volts = clamp_volts(unclamped);
        saturated = volts != unclamped;
    } else {
        volts = FLIGHT_VOLTS;
    }
"""


def _stroke_window(samples: int) -> str:
    """The board tracker's window of the stroke's last ``samples`` readings, the same in both
    variants (C text): filled with the stroke at the first sample after reset, the change
    over it taken, then shifted by one."""
    fields = [f"state->stroke_{k}" for k in range(1, samples + 1)]
    fill = "".join(f"        {name} = stroke;\n" for name in fields)
    shift = "".join(f"    {new} = {old};\n" for new, old in zip(fields[::-1], fields[-2::-1]))
    return (f"    if (!state->primed) {{\n{fill}    }}\n"
            f"    change = (int64_t)stroke - {fields[-1]};\n{shift}    {fields[0]} = stroke;\n")


def _law_parts(design: ExportDesign, number: str, servo_step: str, apex_update: str,
               tracking_volts: str) -> tuple[str, str, str, str]:
    """The C text of ``design``'s law in one variant, whose numbers are the C type ``number``
    (``float``, or ``int32_t`` in fixed point): the step's declarations, the clamp helper (or
    nothing), the law's body (``servo_step`` for the servo, the apex search with
    ``apex_update`` for the regulator, the table for a profile, corrected by
    ``tracking_volts`` for the tracker) and its part of ``reset``."""
    zero = "0.0f" if number == "float" else "0"
    direction = "(float)direction" if number == "float" else "direction"
    clamp = (f"static {number} clamp_volts({number} v)\n{{\n    return v > VOLTS_MAX ? "
             "VOLTS_MAX : (v < -VOLTS_MAX ? -VOLTS_MAX : v);\n}\n\n")
    if design.law.servo is not None:
        return (f"    {number} current_ref = {zero}, current, emf, error, feedforward, "
                "unsaturated;\n    uint16_t code;\n", clamp, servo_step,
                f"    state->integral = {zero};\n    state->model_current = {zero};\n")
    if design.regulator is not None:
        return ("", "", _APEX_SEARCH.format(update=apex_update)
                + f"    volts = {direction} * state->hop_volts;\n",
                _apex_reset("NOMINAL_VOLTS", zero))
    if design.profile is not None:
        stance = "    int32_t top;\n    int64_t rail_side, leg_side"
        reset = "    state->in_stance = 0u;\n    state->stance_sample = 0u;\n"
        tracking = design.tracking
        if tracking is None:
            return f"{stance};\n", "", _STANCE_READ + _REPLAY_VOLTS, reset
        return (f"{stance}, change;\n    {number} unclamped;\n", clamp,
                _stroke_window(tracking.rate_samples) + _STANCE_READ + tracking_volts, reset)
    return "", "", f"    volts = {direction} * VOLTS_MAX;\n", ""


def _float(value: float) -> str:
    """A float32 literal that rounds from the float64 ``value`` (17 digits, ``f`` suffix)."""
    text = repr(float(value))
    if "e" not in text and "." not in text:
        text += ".0"
    return text + "f"


def _literal(ctype: str, value: float | int) -> str:
    if ctype == "float":
        return _float(float(value))
    return f"{int(value)}u" if ctype.startswith("uint") else str(int(value))


def declaration(ctype: str, name: str, value: Any, what: str) -> str:
    """The C declaration of a constant (a line), or of a table (``value`` a tuple: its
    entries wrapped at 92 columns under its comment)."""
    if not isinstance(value, tuple):
        return f"static const {ctype} {name} = {_literal(ctype, value)};  /* {what} */\n"
    entries = textwrap.fill(", ".join(_literal(ctype, v) for v in value), 88,
                            initial_indent="    ", subsequent_indent="    ")
    return (f"/* {what} */\nstatic const {ctype} {name}[{len(value)}] = {{\n{entries}\n}};\n")


def _provenance(design: ExportDesign) -> str:
    """The comment block: model file and hash, design inputs, version, date."""
    p = design.provenance
    inputs = json.dumps(p.design_inputs, sort_keys=True, indent=1).replace("*/", "* /")
    lines = [f"controller:   {p.controller} ({design.variant})",
             f"model file:   {p.model_file}",
             f"model sha256: {p.model_sha256 or '(no file)'}",
             f"leap-opt:     {p.version}",
             f"exported:     {p.date}",
             "design inputs:", *inputs.splitlines()]
    return "/*\n" + "".join(f" * {line}".rstrip() + "\n" for line in lines) + " */\n"


def header(design: ExportDesign, fixed: dict[str, int] | None = None) -> str:
    """``<prefix>_controller.h``; ``fixed`` (the fixed-point variant's fractional bits of
    the voltages and the currents, ``{"volts": Fv, "amperes": Fi}``) makes the command's
    voltage and the state's numbers ``int32_t`` in those Q formats."""
    pre, up = design.prefix, design.prefix.upper()
    law, sensors = design.law, design.law.sensors
    guard = f"{up}_CONTROLLER_H"
    fields = "".join(f"    {ctype} {name};  /* {what} */\n"
                     for ctype, name, what in design.state_fields(fixed))
    if fixed is None:
        volts = f"    float volts;    /* the command [V], within +-{up}_VOLTS_MAX_V */"
        formats = ""
    else:
        volts = (f"    int32_t volts;  /* the command [V] times 2^{up}_VOLTS_FRAC_BITS, within "
                 f"+-{up}_VOLTS_MAX_V */")
        formats = (f"\n/* Fixed point: voltages have {fixed['volts']} fractional bits"
                   + (f", currents {fixed['amperes']}" if law.servo is not None else "")
                   + f". */\n#define {up}_VOLTS_FRAC_BITS {fixed['volts']}\n"
                   + (f"#define {up}_AMPERES_FRAC_BITS {fixed['amperes']}\n"
                      if law.servo is not None else ""))
    reads = [f"the encoder's counter (its low {up}_ENCODER_BITS bits are read)"]
    adc = sensors.adc
    if law.servo is None or adc is None:
        current = "/* No current sensor: adc_code is not read. */"
    else:
        reads.append("the ADC's code")
        current = (f"/* Current sensor into a {adc.bits}-bit ADC, unipolar 0 to "
                   f"{adc.full_scale_V:g} V: {adc.sensitivity_V_A:g} V/A,\n   "
                   f"{adc.zero_current_V:g} V at zero current (codes above {adc.max_code} are "
                   f"read as {adc.max_code}). */\n"
                   f"#define {up}_ADC_BITS {adc.bits}\n"
                   f"#define {up}_ADC_SENSITIVITY_V_A {_float(adc.sensitivity_V_A)}\n"
                   f"#define {up}_ADC_ZERO_CURRENT_V {_float(adc.zero_current_V)}\n"
                   f"#define {up}_ADC_FULL_SCALE_V {_float(adc.full_scale_V)}")
    if not design.reads_rail:
        rail = "/* No rail encoder: rail_counts is not read. */"
    else:
        reads.append(f"the rail's counter (its low {up}_RAIL_BITS bits)")
        rail = (f"/* Rail encoder on the torso's height: {sensors.rail_counts_per_m:g} counts/m"
                f"{' x4 quadrature' if sensors.quadrature else ''} "
                f"({1e3 * sensors.rail_resolution_m:.6g} mm a count), a\n   "
                f"{sensors.rail_bits}-bit counter that wraps, reading "
                f"{sensors.rail_zero_counts} at zero height. */\n"
                f"#define {up}_RAIL_BITS {sensors.rail_bits}\n"
                f"#define {up}_RAIL_COUNTS_PER_M {_float(1.0 / sensors.rail_resolution_m)}")
    read = ", ".join(reads[:-1]) + f" and {reads[-1]}" if len(reads) > 1 else reads[0]
    step_comment = textwrap.fill(f"/* One sample: {read}; returns the command to hold until "
                                 "the next sample. */", 92, subsequent_indent="   ")
    forgets = ("the previous sample, the apex search and the summed height\n   error, and "
               "sets the hop's voltage back to the nominal" if design.regulator is not None
               else "the previous sample and the stance (a run starts in flight)"
               if design.profile is not None else "the previous sample and the integral")
    return f"""\
{_provenance(design)}
#ifndef {guard}
#define {guard}

#include <stdint.h>

/* The law of leap-opt's {design.provenance.controller}, designed for this sample rate: call
   {pre}_step once per sample, at this rate, from a timer interrupt. */
#define {up}_SAMPLE_RATE_HZ {_float(law.sample_rate_hz)}

/* Stroke encoder: {sensors.stroke_counts_per_m:g} counts/m{' x4 quadrature' if sensors.quadrature
    else ''} ({1e3 * sensors.stroke_resolution_m:.6g} mm a count), a
   {sensors.encoder_bits}-bit counter that wraps, reading {sensors.encoder_zero_counts} at zero \
stroke. */
#define {up}_ENCODER_BITS {sensors.encoder_bits}
#define {up}_ENCODER_COUNTS_PER_M {_float(1.0 / sensors.stroke_resolution_m)}

{current}

{rail}

/* Output: +-{up}_VOLTS_MAX_V at the driver, duty = round(V / VOLTS_MAX * PWM_TOP). */
#define {up}_VOLTS_MAX_V {_float(design.volts_max)}
#define {up}_PWM_TOP {design.pwm_top}
{formats}
/* The caller owns the state: no globals, no allocation. */
typedef struct {{
{fields}}} {pre}_state;

typedef struct {{
{volts}
    int32_t duty;   /* the same as a PWM duty [counts], within +-{up}_PWM_TOP */
}} {pre}_command;

/* Once at power-up: every field, the counters too. */
void {pre}_init({pre}_state *state);
/* Before a new run: forgets {forgets} (keeps the counters). */
void {pre}_reset({pre}_state *state);
{step_comment}
{_signature(pre)};

#endif /* {guard} */
"""


_SERVO_STEP = """\
    if (direction != 0) {
        float force = (float)direction * FORCE_MAX;
        if (moved < 0) {
            force = force - STICTION_COMPRESS;
        } else if (moved > 0) {
            force = force - STICTION_EXTEND;
        }
        current_ref = force * INV_FORCE_CONSTANT;
    }
    code = adc_code > ADC_MAX_CODE ? ADC_MAX_CODE : adc_code;
    current = (float)code * AMPS_PER_CODE - ZERO_AMPS;
    emf = FORCE_CONSTANT * rate;
    error = current - state->model_current;
    feedforward = RESISTANCE * current_ref + emf;
    unsaturated = feedforward - GAIN_ERROR * error - GAIN_INTEGRAL * state->integral;
    volts = clamp_volts(unsaturated);
    if (volts == unsaturated) {
        state->integral = state->integral + error;
    } else {
        saturated = 1;
    }
    /* the nominal coil's response to the voltage applied, less its back-EMF */
    state->model_current = MODEL_POLE * state->model_current
        + MODEL_GAIN * (clamp_volts(feedforward) - emf);
"""


def source(design: ExportDesign) -> str:
    """``<prefix>_controller.c``."""
    pre = design.prefix
    constants = "".join(declaration(ctype, name, value, what)
                        for name, (ctype, value, what) in design.constants().items())
    declarations, clamp, body, reset = _law_parts(design, "float", _SERVO_STEP, _APEX_UPDATE,
                                                  _TRACKING_VOLTS)
    return f"""\
{_provenance(design)}
#include "{pre}_controller.h"

{constants}
{_COUNTS_BETWEEN}
{_lifecycle(pre, clamp, reset, design.regulator is not None)}
{_signature(pre)}
{{
    {pre}_command out;
    int32_t stroke = counts_between(encoder_counts, ENCODER_ZERO, ENCODER_MASK, ENCODER_SIGN);
    int32_t moved = state->primed ? counts_between(encoder_counts, state->previous_counts,
                                                   ENCODER_MASK, ENCODER_SIGN) : 0;
    float rate = (float)moved * RATE_PER_COUNT;
    int32_t direction = stroke > THRESHOLD_COUNTS ? 0 : (moved < 0 ? -1 : 1);
    float volts, scaled;
    int32_t saturated = 0;
{declarations}
    (void)rate;
{_unread(design)}{body}
{_BOOKKEEPING}    scaled = (volts < 0.0f ? -volts : volts) * DUTY_PER_VOLT + 0.5f;
    out.duty = scaled > (float)PWM_TOP ? PWM_TOP : (int32_t)scaled;
    if (volts < 0.0f) {{
        out.duty = -out.duty;
    }}
    out.volts = volts;
    return out;
}}
"""


__all__ = ["header", "source"]
