"""Controllers exported as C (issue 22): the board's readings (the encoder's wrapping counter,
the current sensor's ADC codes), the law on them, the exported float32 library against the
Python law in the simulator's loop (software in the loop), its edges under the
undefined-behaviour sanitizer, and ``leap-opt export``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leap_opt import Integration, load_model, simulate
from leap_opt.control.servo import (BoardLoop, CurrentAdc, SampledLaw, SampledLoop, Sensors,
                                    design_current_servo, signed_counts)

#: The board's sensors in these tests: the paper's encoder on a 16-bit counter that powered up
#: 536 counts below its wrap (the stroke's 1200 counts cross it), the ADC, the current noise.
BOARD = Sensors(adc=CurrentAdc(), current_noise_A=0.01, encoder_bits=16,
                encoder_zero_counts=65000)
CASADI = Integration(engine="casadi")


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def servo(model):
    return design_current_servo(model)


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


@pytest.mark.parametrize("with_servo", [False, True], ids=["sampled", "servo"])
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
