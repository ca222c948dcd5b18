"""Controllers exported as C (issue 22): the board's readings (the encoders' wrapping counters,
the current sensor's ADC codes), the laws on them (the sampled bang-bang law, the current
servo, the apex regulator, the optimal profile), the exported libraries against the Python
laws in the simulator's loop (software in the loop), their edges under the
undefined-behaviour sanitizer, and ``leap-opt export``."""

from __future__ import annotations

import dataclasses
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from leap_opt import Integration, load_model, simulate
from leap_opt.engines.integration import PRECISE_TOLERANCES
from leap_opt.errors import SolverError
from leap_opt.control.regulator import design_apex_regulator, sampled_apex_regulator
from leap_opt.control.servo import (BoardLoop, CurrentAdc, SampledLaw, SampledLoop, Sensors,
                                    design_current_servo, signed_counts)
from leap_opt.embedded.c_fixed import FixedFormat
from leap_opt.embedded.design import ExportDesign, Provenance
from leap_opt.embedded.export import export_controller
from leap_opt.embedded.sil import C_FLAGS, CLaw, compile_c, compiler, write_library

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc) on this machine")
#: float32's unit roundoff
ROUNDOFF = 2.0**-24

#: The board's sensors in these tests: the paper's encoder on a 16-bit counter that powered up
#: 536 counts below its wrap (the stroke's 1200 counts cross it), the ADC, the current noise.
BOARD = Sensors(adc=CurrentAdc(), current_noise_A=0.01, encoder_bits=16,
                encoder_zero_counts=65000)
#: The regulator's: the same stroke encoder, and the rail's on a 16-bit counter that powered up
#: 300 counts below its wrap (the torso's 190 to 410 counts in flight cross it).
RAIL_BOARD = Sensors(encoder_bits=16, encoder_zero_counts=65000, rail_bits=16,
                     rail_zero_counts=2**16 - 300)
CASADI = Integration(engine="casadi")
#: The regulator's requested height [m] (the bang-bang law hops 37.1 mm on the default model).
REQUESTED = 0.035


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def servo(model):
    return design_current_servo(model)


@pytest.fixture(scope="module")
def profile_loop(model, optimal_replay):
    """The height-optimal profile's board loop on :data:`RAIL_BOARD` (the comparison's)."""
    from leap_opt.control.sampled_profile import sampled_profile
    return sampled_profile(optimal_replay, model, 1000.0, RAIL_BOARD)


@pytest.fixture(scope="module")
def tracking_loop(model, comparison_hop):
    """The optimal hop's board tracker on :data:`RAIL_BOARD` (the comparison's)."""
    from leap_opt.control.sampled_tracking import sampled_tracker
    return sampled_tracker(model, comparison_hop, 1000.0, RAIL_BOARD)


@pytest.fixture(scope="module")
def regulator_loop(model):
    """The apex regulator's board loop on :data:`RAIL_BOARD`."""
    return sampled_apex_regulator(design_apex_regulator(model, REQUESTED), model, 1000.0,
                                  RAIL_BOARD)


def test_adc_codes_round_trip_and_clip_at_the_rails():
    """Every code decodes to a current that codes back to it; a current codes within half a
    code of its own value; beyond the rails the code is the rail. The default's scaling from
    the data sheets: 185 mV/A over 1-mV codes."""
    adc = CurrentAdc()
    assert adc.amperes_per_code == pytest.approx(1e-3 / 0.185, rel=1e-12)
    assert all(adc.code(adc.current(code)) == code for code in range(adc.max_code + 1))
    for current in np.linspace(-13.0, 8.0, 2001):  # the rails: -13.5 A and +8.6 A
        assert abs(adc.current(adc.code(current)) - current) <= 0.5 * adc.amperes_per_code + 1e-12
    assert adc.code(-20.0) == 0 and adc.code(20.0) == adc.max_code == 4095
    assert adc.code(0.0) == 2500  # 2.5 V on 1-mV codes


def test_the_counter_wraps_and_the_law_reads_through_the_wrap(model):
    """The counter is the stroke's counts from its power-up zero modulo 2**bits; read as
    two's-complement differences it gives back the stroke and its change across the wrap."""
    bits, zero = BOARD.encoder_bits, BOARD.encoder_zero_counts
    step = BOARD.stroke_resolution_m
    for counts in range(-600, 1300, 7):
        q2 = (counts + 0.5) * step
        raw = BOARD.encoder_counts(q2)
        assert 0 <= raw < 2**bits
        assert signed_counts(raw - zero, bits) == counts == BOARD.stroke_counts(q2)
    assert BOARD.encoder_counts(600 * step) < BOARD.encoder_counts(0.0)  # it wrapped
    assert signed_counts(5 - 65530, 16) == 11 and signed_counts(65530 - 5, 16) == -11


def test_the_flight_threshold_in_counts_is_the_threshold_in_metres(model):
    """Eq (6)'s decision on the counts is the decision on the stroke they stand for, at every
    count of the stroke."""
    law = SampledLaw(model, 1000.0, BOARD)
    step, threshold = BOARD.stroke_resolution_m, model.controller.flight_threshold_m
    assert [c > law.threshold_counts for c in range(0, 1300)] == [
        c * step > threshold for c in range(0, 1300)]


def test_the_board_law_is_the_sampled_law_where_the_readings_agree(model, servo):
    """:meth:`SampledLaw.step` on integers is :meth:`SampledLaw.command` on what they stand
    for (one law): the same voltages and states over a random walk of the counter across its
    wrap and of the ADC's codes."""
    law = SampledLaw(model, 1000.0, BOARD, servo)
    rng = np.random.default_rng(3)
    step, period = BOARD.stroke_resolution_m, law.period_s
    counts, state, servo_state = 1100, law.reset(), (0.0, 0.0)
    previous = None
    for _ in range(2000):
        counts += int(rng.integers(-25, 26))
        code = int(rng.integers(2089, 2912))
        raw = (BOARD.encoder_zero_counts + counts) % 2**16
        volts, state = law.step(state, raw, code)
        rate = 0.0 if previous is None else (counts - previous) * step / period
        expected, _, servo_state = law.command(counts * step, rate,
                                               BOARD.adc.current(code), servo_state)
        assert volts == expected and state[1] == servo_state
        previous = counts


def test_without_an_adc_the_loop_reads_as_before_and_with_one_through_its_codes(model, servo):
    """The ADC is optional (the default reads amperes, as before: the invariants' numbers);
    with one the loop's current is the decoded code."""
    assert Sensors().adc is None
    sensors = Sensors(current_bias_A=0.003, adc=CurrentAdc())
    assert sensors.current(1.0, 0) == CurrentAdc().current(CurrentAdc().code(1.003))
    assert Sensors(current_bias_A=0.003).current(1.0, 0) == 1.003


@pytest.mark.parametrize("with_servo", [False, pytest.param(True, marks=pytest.mark.slow)],
                         ids=["sampled", "servo"])
def test_the_board_loop_hops_as_the_sampled_loop(model, servo, with_servo):
    """The loop on the board's integers (the counter wrapping within the stroke) hops as the
    simulator's sampled loop on the same sensors: they differ only at the first sample (the
    board knows no rate yet), which the steady hop forgets. And the wrap is invisible: a
    counter that powered up at 0 gives the very same run."""
    loop_servo = servo if with_servo else None
    sampled = simulate(model, SampledLoop(model, 1000.0, BOARD, loop_servo), duration=3.0,
                       integration=CASADI)
    board = simulate(model, BoardLoop(model, 1000.0, BOARD, loop_servo), duration=3.0,
                     integration=CASADI)
    unwrapped = Sensors(adc=CurrentAdc(), current_noise_A=0.01)
    plain = simulate(model, BoardLoop(model, 1000.0, unwrapped, loop_servo), duration=3.0,
                     integration=CASADI)
    height = sampled.steady_state_height_m
    assert board.steady_state_height_m == pytest.approx(height, rel=1e-4)
    np.testing.assert_array_equal(plain.apex_heights_m, board.apex_heights_m)
    assert math.isfinite(height) and height > 0.02


def _law_design(law, prefix="leap", variant="float32"):
    """``law``'s export design, with a test's provenance."""
    return ExportDesign(law, Provenance("test", "", "test", "0", "2026-01-01", {}), prefix,
                        variant=variant)


def _design(model, servo, sensors=BOARD, prefix="leap", variant="float32"):
    return _law_design(SampledLaw(model, 1000.0, sensors, servo), prefix, variant)


@needs_cc
@pytest.mark.parametrize("with_servo", [False, pytest.param(True, marks=pytest.mark.slow)],
                         ids=["sampled", "servo"])
def test_float32_c_law_commands_as_the_python_law_and_hops_as_high(model, servo, with_servo):
    """5 s with the C law in the simulator's loop and the Python law beside it on the very same
    integers: every command within what float32 rounding explains, and the steady height
    within 0.1 % of the Python law's own loop.

    The bound: a few roundings of the largest voltage at each step, plus the integral's
    rounding carried forward (the C sum rounds at every sample, relative to its size and to
    the current error's and the reference model's, times its gain); computed from the Python
    law's own states on the trace. One different decision (a saturation, a direction) would
    be a volt or more; the measured differences are 7.6e-7 V (22.2 V in float32) and 3.3e-4 V
    after 5 s (the integral's drift; the bound there 2e-3 V)."""
    loop = SampledLoop(model, 1000.0, BOARD, servo if with_servo else None)
    export = export_controller(loop, "test", sample_rate_hz=1000.0, integration=CASADI,
                               check_duration_s=5.0)
    law, trace = export.design.law, export.trace
    assert sorted(trace) == list(range(5001))
    state, carried, vmax = law.reset(), 0.0, model.coil.max_voltage_V
    for sample in sorted(trace):
        counts, code, _, c_volts, duty, python_volts, _ = trace[sample]
        integral, model_current = state[1]
        error = law.sensors.adc.current(code) - model_current
        volts, state = law.step(state, counts, code)
        assert volts == python_volts  # the shadow is the Python law
        if with_servo:
            carried += ROUNDOFF * (abs(integral) + 4 * abs(error) + 4 * abs(model_current))
        bound = 64 * ROUNDOFF * vmax + servo.gains[1] * carried
        assert abs(c_volts - python_volts) <= bound, sample
        assert duty == export.design.duty(c_volts)
    assert export.check.steady_state_height_m == pytest.approx(
        export.reference.steady_state_height_m, rel=1e-3)


def _driver(design) -> str:
    """A C program that drives ``step`` over every input's range (the counters around and
    across their wraps, in steps and in jumps; every ADC code of the uint16 input; flights in
    which the rail's counter rises and falls at every part of its range, the apex regulator's
    update with them) and fails if a command leaves its limits or disagrees in sign with its
    duty."""
    p, up = design.prefix, design.prefix.upper()
    sensors = design.law.sensors
    # the stroke's counter in flight (above the threshold) and in stance
    flight = (sensors.encoder_zero_counts + design.law.threshold_counts + 50) % 2**32
    stance = (sensors.encoder_zero_counts + 10) % 2**32
    limit = (f"{up}_VOLTS_MAX_V" if design.variant == "float32" else
             f"(int32_t)({up}_VOLTS_MAX_V * (1L << {up}_VOLTS_FRAC_BITS) + 1)")
    return f"""
#include <stdio.h>
#include "{p}_controller.h"
static int check({p}_command c)
{{
    if (!(c.volts <= {limit} && c.volts >= -{limit})) return 1;
    if (c.duty > {up}_PWM_TOP || c.duty < -{up}_PWM_TOP) return 1;
    if ((c.volts > 0.0f && c.duty < 0) || (c.volts < 0.0f && c.duty > 0)) return 1;
    return 0;
}}
int main(void)
{{
    {p}_state s;
    uint32_t counts = 0u, stride;
    unsigned long bad = 0, steps = 0;
    uint32_t code;
    {p}_init(&s);
    for (stride = 1u; stride != 0u && stride < 0x80000000u; stride *= 3u) {{
        for (code = 0u; code <= 0xFFFFu; code += 257u) {{
            counts += stride;
            bad += check({p}_step(&s, counts, (uint16_t)code, counts * 7u));
            bad += check({p}_step(&s, counts - 2u * stride, (uint16_t)(0xFFFFu - code),
                                  0u - counts));
            steps += 2;
        }}
    }}
    for (counts = 0xFFFFFFFFu - 5000u; counts != 5000u; counts++) {{
        bad += check({p}_step(&s, counts, (uint16_t)(counts & 0xFFFFu), counts));
        steps++;
    }}
    for (stride = 1u; stride != 0u && stride < 0x80000000u; stride *= 5u) {{
        uint32_t base = stride * 0x9E3779B9u, k;
        for (k = 0u; k < 8u; k++) {{
            bad += check({p}_step(&s, {stance}u + k, 2048u, base));
        }}
        for (k = 0u; k < 400u; k++) {{
            uint32_t rail = base + (k < 200u ? k : 400u - k) * stride;
            bad += check({p}_step(&s, {flight}u + (k & 1u), 2048u, rail));
        }}
        steps += 408;
    }}
    printf("%lu %lu %lu\\n", steps, bad, (unsigned long)s.saturated);
    return bad != 0;
}}
"""


def _regulator_design(model, regulator, sensors=RAIL_BOARD, prefix="leap", variant="float32"):
    return _law_design(sampled_apex_regulator(regulator, model, 1000.0, sensors).board_law,
                       prefix, variant)


def _fixed(design):
    """Fixed-point formats from a typical run's ranges (27 counts a sample; an integral of
    1 A, the reference model's 2.2 A: a 5-s run's; the regulator's 515 rail counts at an apex,
    2422 stroke counts summed over a plateau's ends, 22 V summed; the tracker's 1200 stroke
    counts, 100 counts of change over its window), as the export takes them from its own."""
    if design.regulator is not None:
        return FixedFormat.choose_apex(design, 27, 515, 2422, 22.0)
    if design.tracking is not None:
        return FixedFormat.choose_tracking(design, 1200, 100)
    return FixedFormat.choose(design, 27, 1.0, 2.2)


@needs_cc
@pytest.mark.parametrize("variant", ["float32", "fixed"])
@pytest.mark.parametrize("bits", [16, 32])
def test_every_input_across_its_range_under_the_undefined_behaviour_sanitizer(
        model, servo, regulator_loop, profile_loop, tracking_loop, tmp_path, bits, variant):
    """The five laws in both variants, compiled with the project's flags and
    -fsanitize=undefined (a fault stops the program), driven across the counters' wraps (16-
    and 32-bit counters), every ADC code and the rail's whole range: no undefined behaviour,
    every command within +-Vmax and +-PWM_TOP."""
    sensors = Sensors(adc=CurrentAdc(), encoder_bits=bits, encoder_zero_counts=2**bits - 100,
                      rail_bits=bits, rail_zero_counts=2**bits - 300)
    regulator = regulator_loop.board_law.regulator
    profile = dataclasses.replace(profile_loop.board_law, sensors=sensors)
    tracking = dataclasses.replace(tracking_loop.board_law, sensors=sensors)
    designs = {"bb": _design(model, None, sensors, "bb", variant),
               "sv": _design(model, servo, sensors, "sv", variant),
               "ar": _regulator_design(model, regulator, sensors, "ar", variant),
               "pr": _law_design(profile, "pr", variant),
               "tr": _law_design(tracking, "tr", variant)}
    for prefix, design in designs.items():
        fixed = _fixed(design) if variant == "fixed" else None
        _, c = write_library(design, tmp_path, fixed)
        driver = tmp_path / f"{prefix}_driver.c"
        driver.write_text(_driver(design))
        try:
            program = compile_c([c, driver], tmp_path / f"{prefix}_driver", shared=False,
                                sanitize=True)
        except SolverError as exc:
            if "sanitize" in str(exc):
                pytest.skip(f"the compiler has no undefined-behaviour sanitizer: {exc}")
            raise
        done = subprocess.run([str(program)], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0 and "runtime error" not in done.stderr, done.stderr
        steps, bad, _ = map(int, done.stdout.split())
        assert steps > 10000 and bad == 0


@needs_cc
@pytest.mark.parametrize("variant", ["float32", "fixed"])
def test_at_the_counter_wrap_and_the_adc_rails_the_output_saturates_never_wraps(
        model, servo, tmp_path, variant):
    """Through ctypes, against the Python law on the same integers: a stroke moving down
    through the 16-bit counter's wrap reads as moving down (compression: a negative command);
    the ADC stuck at either rail (and a code beyond the 12 bits) drives the servo's output to
    the opposite limit and holds it there, the duty at its full scale, never wrapping to the
    other sign; the saturated samples are counted."""
    design = _design(model, servo, variant=variant)
    c_law = CLaw(design, tmp_path, _fixed(design) if variant == "fixed" else None)
    law = design.law
    vmax, adc = model.coil.max_voltage_V, CurrentAdc()
    zero = BOARD.encoder_zero_counts

    def run(readings):
        c_state, state = c_law.reset(), law.reset()
        for counts, code in readings:
            volts, duty, c_state = c_law.command(c_state, counts % 2**16, code)
            python_volts, state = law.step(state, counts % 2**16, code)
            assert abs(volts - python_volts) <= 1e-4 * vmax
            assert abs(volts) <= vmax * (1 + ROUNDOFF) and abs(duty) <= 1000
            assert duty == 0 or (duty > 0) == (volts > 0)
        return volts, duty, c_law.counters(c_state)

    coil_current = adc.code(-vmax / servo.resistance_ohm)
    descent = [(zero + stroke, coil_current) for stroke in range(600, 500, -3)]
    assert any((zero + stroke) % 2**16 > 60000 for stroke in range(600, 500, -3))  # wrapped
    assert run(descent)[0] < 0
    for code, limit in ((0, vmax), (adc.max_code, -vmax), (0xFFFF, -vmax)):
        volts, duty, counters = run([(zero + 400, adc.code(0.0))] + [(zero + 400, code)] * 50)
        assert volts == pytest.approx(limit, rel=1e-6) and duty == math.copysign(1000, limit)
        assert counters == {"samples": 51, "saturated": pytest.approx(48, abs=3)}


@needs_cc
@pytest.mark.parametrize("variant", ["float32", "fixed"])
def test_a_rail_reading_at_either_end_of_its_counter_saturates_the_hop_never_wraps(
        model, regulator_loop, tmp_path, variant):
    """Through ctypes, against the Python law on the same integers: a flight whose apex the
    rail's 32-bit counter reads at the top of its signed range (the torso 680 km up) sets the
    hop's voltage to 0 V, one at the bottom (680 km down) to the full supply, never the other
    way round by a wrap in the products or the sums; the saturations are counted, one apex
    each."""
    sensors = Sensors(encoder_bits=16, encoder_zero_counts=65000)
    design = _regulator_design(model, regulator_loop.board_law.regulator, sensors,
                               variant=variant)
    c_law = CLaw(design, tmp_path, _fixed(design) if variant == "fixed" else None)
    law, vmax, zero = design.law, model.coil.max_voltage_V, sensors.encoder_zero_counts
    stance, flight = zero + 400, zero + law.threshold_counts + 100
    for apex, magnitude in ((2**31 - 1, 0.0), (2**31 + 2, vmax)):
        rails = [apex - 2, apex - 1, apex, apex, apex - 1]
        readings = ([(stance, 0)] * 3 + [(flight + k, rail) for k, rail in enumerate(rails)]
                    + [(stance, 0)] * 3)
        c_state, state = c_law.reset(), law.reset()
        for counts, rail in readings:
            volts, duty, c_state = c_law.command(c_state, counts % 2**16, 0, rail % 2**32)
            python_volts, state = law.step(state, counts % 2**16, 0, rail % 2**32)
            assert abs(volts - python_volts) <= 1e-6 * vmax
        assert abs(volts) == pytest.approx(magnitude, abs=1e-6 * vmax)
        assert abs(duty) == round(1000 * magnitude / vmax)
        assert c_law.counters(c_state) == {"samples": 11, "saturated": 1, "apexes": 1}


@needs_cc
def test_the_header_alone_compiles_as_strict_c99(model, servo, tmp_path):
    """The header is self-contained: a file that includes only it compiles with the flags
    (-std=c99 -Wall -Wextra -Werror -pedantic)."""
    assert {"-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"} <= set(C_FLAGS)
    write_library(_design(model, servo), tmp_path)
    user = tmp_path / "user.c"
    user.write_text('#include "leap_controller.h"\nint use(void);\nint use(void) '
                    '{ leap_state s; leap_init(&s); return (int)leap_step(&s, 0u, 0u, 0u).duty; }'
                    '\n')
    done = subprocess.run([compiler(), *C_FLAGS, "-c", str(user), "-o",
                           str(tmp_path / "user.o")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_operations_are_counted_from_the_code_with_helpers_per_call():
    """On a hand-counted function: the step's own operators and its helper's twice (two
    calls); comments do not count; the pointer's star and arrow are no operators."""
    from leap_opt.embedded.count import operations
    code = """
    static float helper(float v) { return v * 2.0f + 1.0f; }  /* a * b + c */
    float p_step(p_state *state, uint32_t c, uint16_t a)
    {
        float x = (float)c * K - state->x;  /* not: 3 * 4 / 5 */
        if (x < 0.0f) { x = -x; }
        return helper(x) / helper(x + 1.0f);
    }
    """
    counted = operations(code, "p", helpers=("helper",))
    assert counted == {"multiplies": 1 + 2, "divides": 1, "adds": 1 + 1 + 1 + 2,
                       "compares": 1, "bitwise": 0, "conversions": 1, "table_reads": 0}


def _export(*args):
    from leap_opt import cli
    return cli.main(["export", "--engine", "casadi", "--check-duration", "1", *args])


@needs_cc
def test_export_command_writes_the_library_its_check_and_a_manifest(capsys, tmp_path):
    """``leap-opt export --json``: the .h/.c, the constants, the check's samples, the figure
    and the manifest in a new folder; the counts it prints are the code's (recounted from the
    file written), the state's bytes the compiler's own sizeof; the provenance names the
    model file by its hash; an existing folder is refused."""
    import hashlib
    import json

    from leap_opt.embedded.count import operations
    out = tmp_path / "run"
    assert _export("--controller", "sampled-bang-bang", "--prefix", "hop", "--json",
                   "--out", str(out)) == 0
    summary = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["hop_controller.h", "hop_controller.c", "constants.csv", "check.csv", "export.png",
         "manifest.json"])
    source = (out / "hop_controller.c").read_text()
    assert summary["operations_per_step"] == operations(source, "hop")
    assert summary["operations_per_step"]["divides"] == 0
    assert summary["check_samples"] == 1001
    assert abs(summary["steady_height_difference"]) < 1e-3
    model_file = Path(load_model().source)
    assert hashlib.sha256(model_file.read_bytes()).hexdigest() in source
    assert "#define HOP_SAMPLE_RATE_HZ 1000.0f" in (out / "hop_controller.h").read_text()
    sizes = tmp_path / "sizes.c"
    sizes.write_text('#include <stdio.h>\n#include "hop_controller.h"\nint main(void)\n'
                     '{ printf("%u", (unsigned)sizeof(hop_state)); return 0; }\n')
    program = compile_c([sizes], tmp_path / "sizes", shared=False, include=out)
    program_out = subprocess.run([str(program)], capture_output=True, text=True)
    assert int(program_out.stdout) == summary["state_bytes"] == 16
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["results"]["controller"] == "sampled-bang-bang"
    assert manifest["inputs"]["prefix"] == "hop"
    assert _export("--controller", "sampled-bang-bang", "--out", str(out)) == 2
    assert "refusing to overwrite" in capsys.readouterr().err


@pytest.mark.parametrize("args, line", [
    (["--controller", "apex-regulator"], "--controller: apex-regulator is not exportable: a "
     "continuous-time law on the exact apex state; export sampled-apex-regulator"),
    (["--controller", "optimal-tracking"], "--controller: optimal-tracking is not exportable"),
    (["--controller", "bang-bang"], "--controller: bang-bang is not exportable: a "
     "continuous-time law"),
    (["--controller", "pid"], "--controller: unknown controller 'pid'"),
    (["--sample-rate", "500"], "--sample-rate: 500 Hz is not the rate the design was made for "
     "(1000 Hz"),
    (["--variant", "q15"], "--variant: unknown variant 'q15' (choose from float32, fixed)"),
    (["--prefix", "2fast"], "export: prefix: '2fast' is not a C identifier"),
])
def test_export_refuses_bad_input_in_one_line(capsys, tmp_path, args, line):
    from conftest import error_lines
    out = tmp_path / "run"
    assert _export(*args, "--out", str(out)) == 2
    lines = error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and lines[0].startswith(line), lines
    assert not out.exists()


@needs_cc
@pytest.mark.parametrize("with_servo", [False, pytest.param(True, marks=pytest.mark.slow)],
                         ids=["sampled", "servo"])
def test_fixed_point_law_within_its_stated_bound_and_hops_within_half_a_percent(
        model, servo, with_servo):
    """5 s with the integer-only law in the loop, the Python law beside it on the same
    readings: every command within the bound the export states from its Q formats
    (``c0 + c1 n`` volts at sample n), the steady height within 0.5 % of the Python law's own
    loop. Measured: 1.2e-8 V (bang-bang; bound 1.5e-8 V), 2.4e-5 V (servo; bound at 5 s 2.4e-3
    V), heights 0.000 % and -0.18 % off (a sampled loop's spread over sample phases is some
    0.3 %)."""
    loop = SampledLoop(model, 1000.0, BOARD, servo if with_servo else None)
    export = export_controller(loop, "test", sample_rate_hz=1000.0, variant="fixed",
                               integration=CASADI, check_duration_s=5.0)
    c0, c1 = export.fixed.command_error_bound_V(export.design)
    assert c0 < 1e-4 and c1 < 1e-5  # the bound says something
    assert sorted(export.trace) == list(range(5001))
    for sample, (_, _, _, c_volts, duty, python_volts, n) in export.trace.items():
        assert n == sample + 1
        assert abs(c_volts - python_volts) <= c0 + c1 * n, sample
        assert abs(duty - export.design.duty(c_volts)) <= 1
    assert export.check.steady_state_height_m == pytest.approx(
        export.reference.steady_state_height_m, rel=5e-3)


@needs_cc
@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"),
                    reason="-mgeneral-regs-only is the x86-64 compiler's")
def test_the_fixed_point_source_uses_no_floating_point(model, servo, tmp_path):
    """The fixed-point source compiles with -mgeneral-regs-only (any float or double in it
    would be a compile error: no floating-point register may be used), and says no float."""
    design = _design(model, servo, variant="fixed")
    _, c = write_library(design, tmp_path, _fixed(design))
    assert "float" not in c.read_text().split('#include "leap_controller.h"')[1]
    done = subprocess.run([compiler(), *C_FLAGS, "-mgeneral-regs-only", "-c", str(c), "-o",
                           str(tmp_path / "fixed.o")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


@needs_cc
def test_export_command_fixed_variant_states_its_formats_and_bound(capsys, tmp_path):
    """``--variant fixed``: the summary gives the Q formats, the margin, the ranges and the
    command-error bound, and the check stayed within it."""
    import json
    assert _export("--variant", "fixed", "--json", "--out", str(tmp_path / "run")) == 0
    summary = json.loads(capsys.readouterr().out)
    fixed = summary["fixed_point"]
    assert summary["variant"] == "fixed" and fixed["margin"] == 4.0
    assert 16 <= fixed["volts_frac_bits"] <= 30 and 16 <= fixed["amperes_frac_bits"] <= 30
    bound = fixed["command_error_bound_V"]
    assert summary["largest_command_difference_V"] <= bound["per_run"] + bound["per_sample"] * (
        summary["check_samples"] - 1)
    assert abs(summary["steady_height_difference"]) < 5e-3


@pytest.mark.parametrize("sensors, line", [
    ({"adc": {"zero_current_V": 5.0}}, "sensors.adc.zero_current_V: must be below "
     "full_scale_V (4.096 V), got 5"),
    ({"encoder_bits": 16, "encoder_zero_counts": 70000}, "sensors.encoder_zero_counts: must be "
     "below 2**encoder_bits (65536), got 70000"),
    ({"adc": {"bits": 20}}, "sensors.adc.bits: must be <= 16, got 20"),
])
def test_the_board_sensors_are_checked_when_the_problem_is_read(capsys, tmp_path, write_yaml,
                                                                sensors, line):
    """An ADC whose zero-current voltage is off its scale, a counter's zero beyond its bits:
    the problem file and the field, one line, exit 2, before any work."""
    problem = write_yaml({"name": "e", "sensors": sensors})
    assert _export("--problem", str(problem), "--out", str(tmp_path / "run")) == 2
    err = capsys.readouterr().err
    assert err == f"{problem}: {line}\n"


@needs_cc
@pytest.mark.parametrize("law", ["sampled", pytest.param("servo", marks=pytest.mark.slow),
                                 pytest.param("regulator", marks=pytest.mark.slow),
                                 pytest.param("tracker", marks=pytest.mark.slow)])
def test_fixed_point_law_recovers_from_the_drop_within_a_hop_of_the_python_law(
        model, servo, regulator_loop, tracking_loop, tmp_path, law):
    """The comparison's disturbance: after 3 s of hopping the leg is lifted to 80 mm (about
    twice its steady height) and falls; the integer-only law in the loop recovers (every later
    apex within 5 % of its steady height) within one hop of the Python law. Measured: 3 hops
    each for the bang-bang law and the servo, 5 for the regulator, 2 for the optimal
    profile's tracker, both laws."""
    from leap_opt import Lift
    from leap_opt.studies.comparison.metrics import recovery_hops
    loop_servo = servo if law == "servo" else None
    sensors = RAIL_BOARD if law in ("regulator", "tracker") else BOARD
    design = (_regulator_design(model, regulator_loop.board_law.regulator, variant="fixed")
              if law == "regulator" else
              _law_design(tracking_loop.board_law, variant="fixed") if law == "tracker" else
              _design(model, loop_servo, variant="fixed"))
    c_law = CLaw(design, tmp_path, _fixed(design))
    recovered = []
    for board_law in (design.law, c_law):
        result = simulate(model, BoardLoop(model, 1000.0, sensors, loop_servo,
                                           board_law=board_law),
                          duration=6.0, integration=CASADI, lift=Lift(3.0, 0.08))
        lifted = next(e.time_s for e in result.events if e.kind == "lift")
        before = result.apex_heights_m[(result.apex_times_s > 1.5)
                                       & (result.apex_times_s < lifted)]
        after = result.apex_heights_m[result.apex_times_s > lifted]
        recovered.append(recovery_hops(after, float(before.mean()), 0.05))
    assert None not in recovered and abs(recovered[0] - recovered[1]) <= 1, recovered


def _agrees_with_python(export, bounds, duty_counts=1):
    """Every command of ``export``'s check within its bound (``bounds``, a sample each) of the
    Python law's on the same readings, its duty the command's within ``duty_counts``, and the
    steady height within 0.1 % (float32) or 0.5 % (fixed) of the Python law's own loop."""
    for sample, bound in zip(sorted(export.trace), bounds):
        _, _, _, c_volts, duty, python_volts, _ = export.trace[sample]
        assert abs(c_volts - python_volts) <= bound, sample
        assert abs(duty - export.design.duty(c_volts)) <= duty_counts
    assert export.check.steady_state_height_m == pytest.approx(
        export.reference.steady_state_height_m,
        rel=1e-3 if export.variant == "float32" else 5e-3)


def _float32_apex_bound(law, trace):
    """What float32 rounding explains of the regulator's commands at each sample of ``trace``
    (:attr:`ShadowLaw.trace`) [V], from the Python law's own states: the hop's voltage is
    computed once an apex, in some ten operations on the section's heights (each a count times
    its step, less the orbit's) and the summed error, each rounding relative to the largest
    term; 8 roundings of each term bound it. The summed error's rounding is carried forward
    (8 roundings of its terms an apex) times its gain."""
    regulator = law.regulator
    height, stroke = law.section_reads
    gains, rows = np.abs(regulator.gains), np.abs(regulator.height_row)
    apex = np.abs(regulator.apex_section)
    state, carried = law.reset(), 0.0
    bound = 8 * ROUNDOFF * regulator.nominal_voltage_V
    bounds = []
    for sample in sorted(trace):
        counts, code, rail, *_ = trace[sample]
        before = state
        _, state = law.step(state, counts, code, rail)
        if state[4] and not before[4]:  # the hop's voltage set at this sample
            heights = np.maximum(np.abs(law.section_heights(*state[3][:3])),
                                 (apex[height], apex[stroke]))
            integral = abs(before[2])
            bound = 8 * ROUNDOFF * (regulator.nominal_voltage_V + gains[height] * heights[0]
                                    + gains[stroke] * heights[1] + gains[-1] * integral)
            bound += gains[-1] * carried
            carried += 8 * ROUNDOFF * (rows[height] * heights[0] + rows[stroke] * heights[1]
                                       + integral)
        bounds.append(bound)
    return bounds


@needs_cc
@pytest.mark.parametrize("variant", ["float32", "fixed"])
def test_the_apex_regulator_exported_commands_as_the_python_law_and_holds_the_height(
        regulator_loop, variant):
    """The board's apex regulator (its rail's and stroke's counters both wrapping in flight)
    exported, 5 s in the simulator's loop with the Python law beside it on the same readings:
    every command within what float32 rounding explains (float32; measured 2.2e-5 V, the
    roundings of terms up to 69 V and of the sum carried) or within the bound the export states
    (fixed, ``c0 + c1 m`` at ``m`` apexes; measured 1.2e-6 V against 1.3e-5 V at the end), the
    steady height within 0.1 % (float32) or 0.5 % (fixed) of the Python law's own loop
    (measured +0.0005 % and -0.00004 %) and within 1 % of the requested one, and the hop's
    voltage set at the same samples in C as in Python."""
    export = export_controller(regulator_loop, "test", sample_rate_hz=1000.0, variant=variant,
                               integration=CASADI, check_duration_s=5.0)
    law, trace = export.design.law, export.trace
    assert sorted(trace) == list(range(5001))
    rails = [row[2] for row in trace.values()]
    assert min(rails) < 100 and max(rails) > 2**16 - 100  # the rail's counter wrapped
    if variant == "float32":
        bounds = _float32_apex_bound(law, trace)
    else:
        c0, c1 = export.fixed.command_error_bound_V(export.design)
        assert c0 < 1e-4 and c1 < 1e-5  # the bound says something
        bounds = export.bounds()
    _agrees_with_python(export, bounds, 0 if variant == "float32" else 1)
    updates, state = 0, law.reset()
    for sample in sorted(trace):  # the C state's count of apexes is the Python law's
        counts, code, rail, *_, c_apexes = trace[sample]
        done = state[4]
        _, state = law.step(state, counts, code, rail)
        updates += state[4] and not done
        assert c_apexes == updates, sample
    assert updates >= 12
    assert export.check.steady_state_height_m == pytest.approx(REQUESTED, rel=0.01)


@needs_cc
@pytest.mark.parametrize("variant", ["float32", "fixed"])
def test_the_board_replay_exported_commands_as_the_python_law_and_hops_as_high(
        profile_loop, variant):
    """The optimal profile on the board (its counters wrapping in flight) exported, 5 s in
    the loop with the Python law beside it on the same readings: every command within its
    table entry's float32 rounding (float32) or the bound the export states (fixed: the
    levels' half unit), the same stance decisions (the integer comparison of the two
    counters), one table read a step, the steady height within 0.1 % (float32) or 0.5 %
    (fixed) of the Python law's own loop. At the registry's tolerances for the replays (rtol
    1e-6, atol 1e-8): at the simulations' (1e-4, 1e-5) the two runs' integration errors part
    their strokes by a count within the first stance and the heights by 0.3 %, whichever law
    runs (measured at these: -0.007 % and +0.000 %; commands within 9.5e-7 V and 1.5e-8 V)."""
    export = export_controller(profile_loop, "test", sample_rate_hz=1000.0, variant=variant,
                               integration=CASADI.with_tolerances(PRECISE_TOLERANCES),
                               check_duration_s=5.0)
    vmax = profile_loop.model.coil.max_voltage_V
    bounds = (export.bounds() if variant == "fixed" else
              [ROUNDOFF * vmax] * len(export.trace))
    _agrees_with_python(export, bounds)
    assert export.operations["table_reads"] == 1 and export.operations["divides"] == 0


def _float32_tracking_bound(law, trace):
    """What float32 rounding explains of the board tracker's commands at each sample of
    ``trace`` (:attr:`ShadowLaw.trace`) [V], from the Python law's own states: in stance the
    folded form's three terms (the table's offset, the gains times the stroke and its change:
    each a float32 constant, a product and a difference, so 8 roundings of each bound it),
    and the clamp's limit rounded."""
    offsets, stroke_gains, change_gains = law.folded_tables()
    vmax, state, bounds = law.model.coil.max_voltage_V, law.reset(), []
    for sample in sorted(trace):
        counts, code, rail, *_ = trace[sample]
        window = state[2]
        _, state = law.step(state, counts, code, rail)
        stroke, j = state[2][-1], state[1]
        bound = ROUNDOFF * vmax
        if j is not None:
            change = stroke - window[0] if window else 0
            bound += 8 * ROUNDOFF * (abs(offsets[j]) + abs(stroke_gains[j] * stroke)
                                     + abs(change_gains[j] * change))
        bounds.append(bound)
    return bounds


@needs_cc
@pytest.mark.parametrize("variant", ["float32", "fixed"])
def test_the_board_tracker_exported_commands_as_the_python_law_and_hops_as_high(
        tracking_loop, variant):
    """The optimal profile's board tracker (its counters wrapping in flight) exported, 5 s in
    the loop with the Python law beside it on the same readings: every command within what
    float32 rounding explains of its folded form (float32: terms up to 2e3 V near the
    lift-off, where the gains on the stroke's change reach 23 V a count) or within the bound
    the export states (fixed), three table reads a step, the steady height within 0.1 %
    (float32) or 0.5 % (fixed) of the Python law's own loop."""
    export = export_controller(tracking_loop, "test", sample_rate_hz=1000.0, variant=variant,
                               integration=CASADI.with_tolerances(PRECISE_TOLERANCES),
                               check_duration_s=5.0)
    law, trace = export.design.law, export.trace
    if variant == "float32":
        bounds = _float32_tracking_bound(law, trace)
    else:
        c0, c1 = export.fixed.command_error_bound_V(export.design)
        assert c0 < 1e-3 and c1 == 0  # the bound says something, and does not grow
        bounds = export.bounds()
    _agrees_with_python(export, bounds)
    corrected, state = 0, law.reset()
    for sample in sorted(trace):  # the correction acted: stance commands off the table
        counts, code, rail, *_ = trace[sample]
        volts, state = law.step(state, counts, code, rail)
        corrected += state[1] is not None and abs(volts - law.stance_volts_V[state[1]]) > 0.1
    assert corrected > 100
    assert export.operations["table_reads"] == 3 and export.operations["divides"] == 0


@needs_cc
@pytest.mark.parametrize("variant", ["float32", "fixed"])
def test_a_stroke_at_either_end_of_its_counter_saturates_the_tracker_never_wraps(
        tracking_loop, tmp_path, variant):
    """Through ctypes, against the Python law on the same integers: at every sample of the
    stance (the gains of either sign), a 32-bit stroke reading that jumps from 500 counts to
    the top of its signed range (its change over the window near 2^31, both products beyond
    int32 in the fixed form) or to the bottom (the rail read low enough to keep the foot down)
    drives the command to the limit the Python law gives, never to the other by a wrap or by
    two saturated products cancelling."""
    sensors = Sensors(encoder_bits=32, rail_bits=32)
    law = dataclasses.replace(tracking_loop.board_law, sensors=sensors)
    design = _law_design(law, variant=variant)
    c_law = CLaw(design, tmp_path, _fixed(design) if variant == "fixed" else None)
    vmax = law.model.coil.max_voltage_V
    stance = [j for j in range(len(law.stance_volts_V)) if law.stroke_gains_V[j]]
    assert any(law.stroke_gains_V[j] * law.change_gains_V[j] < 0 for j in stance)
    for sample in stance:
        for stroke, rail in ((2**31 - 500, 0), (-(2**31) + 500, -(2**29))):
            c_state, state = c_law.reset(), law.reset()
            for counts, rails in [(500, 0)] * sample + [(stroke, rail)]:
                volts, duty, c_state = c_law.command(c_state, counts % 2**32, 0, rails % 2**32)
                python_volts, state = law.step(state, counts % 2**32, 0, rails % 2**32)
            assert state[1] == sample  # (the foot on the ground all along)
            assert abs(python_volts) == vmax, sample
            assert volts == pytest.approx(python_volts, rel=1e-6), (sample, stroke)
            assert duty == math.copysign(1000, python_volts)


@needs_cc
def test_a_sensor_scaling_that_overflows_the_fixed_formats_is_refused(capsys, tmp_path,
                                                                      write_yaml):
    """An ADC whose codes span a million amperes (1 uV/A) leaves the fixed variant's currents
    no fractional bits worth having: one line naming it, exit 2, no folder."""
    problem = write_yaml({"name": "e", "sensors": {"adc": {"sensitivity_V_A": 1e-6}}})
    out = tmp_path / "run"
    assert _export("--problem", str(problem), "--variant", "fixed", "--out", str(out)) == 2
    from conftest import error_lines
    lines = error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and lines[0].startswith(
        "export: sensors: the currents reach 1e+07 A (the ADC's range"), lines
    assert "fractional bits in an int32_t (the fixed variant needs 8)" in lines[0]
    assert not out.exists()


def _steps(law, readings):
    """The law's volts over ``readings`` from its reset (in whatever process runs it)."""
    state, volts = law.reset(), []
    for counts, code in readings:
        v, state = law.step(state, counts, code)
        volts.append(v)
    return volts


@needs_cc
@pytest.mark.parametrize("variant", ["float32", "fixed"])
def test_the_c_law_pickles_and_compiles_in_a_fresh_worker_into_the_cache(
        model, servo, tmp_path, monkeypatch, variant):
    """The comparison runs the C law on worker processes: it pickles without its library,
    and two fresh (spawned) workers given it together compile it into an empty cache (the same
    entry; whether their builds overlap is the scheduler's, so this does not prove the
    atomic rename, which each build's own scratch folder does) and command exactly as this
    process's copy does; the cache then holds one library and no scratch."""
    import multiprocessing
    import pickle
    from concurrent.futures import ProcessPoolExecutor

    monkeypatch.setenv("LEAP_OPT_CACHE", str(tmp_path / "cache"))
    design = _design(model, servo, variant=variant)
    c_law = CLaw(design, fixed=_fixed(design) if variant == "fixed" else None)
    copy = pickle.loads(pickle.dumps(c_law))
    assert copy.source == c_law.source and copy.flags == C_FLAGS
    zero = BOARD.encoder_zero_counts
    readings = [(zero + 600 - 3 * k, 2500 + 40 * k) for k in range(60)]
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        runs = list(pool.map(_steps, [c_law, c_law], [readings, readings]))
    here = _steps(c_law, readings)
    assert runs == [here, here] and len(set(here)) > 2
    assert here == pytest.approx(_steps(design.law, readings), abs=1e-4 * model.coil.max_voltage_V)
    built = list((tmp_path / "cache" / "c-law").iterdir())
    assert len(built) == 1 and [f.name for f in built[0].iterdir()] == ["libleap_controller.so"]


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_the_cache_keys_the_code_not_its_provenance(tmp_path):
    """An export's provenance comment (its date changes at every export) does not make a new
    library: the same code is the same cached file, other code another file (a process that
    loaded one path would be given that library again for it)."""
    from leap_opt.embedded.sil import cached_library

    def library(comment: str, value: int) -> Path:
        source = f"/* {comment} */\nint leap_value(void) {{ return {value}; }}\n"
        return cached_library({"value.c": source}, "libvalue.so", root=tmp_path)

    first = library("exported: 2026-12-22T01:00:00", 1)
    assert library("exported: 2026-12-22T02:00:00", 1) == first
    assert library("exported: 2026-12-22T01:00:00", 2) != first
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        {first.parent.name, library("", 2).parent.name})
