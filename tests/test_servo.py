"""The current servo and the sampled loop (``leap_opt.control.servo``): the plant against an
analytic zero-order hold and the closed loop's poles, settling and integral action, step tracking
with a wrong resistance, the encoder's counts, and the sampled bang-bang law against the continuous
one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leap_opt import Integration, load_model, simulate
from leap_opt.control.servo import SampledLoop, Sensors, design_current_servo


@pytest.fixture(scope="module")
def model():
    return load_model().with_spring(680, 0.1)


@pytest.fixture(scope="module")
def servo(model):
    return design_current_servo(model)


def test_design_is_a_stable_integrating_loop_on_the_zero_order_hold_plant(model, servo):
    """The plant against an analytic zero-order hold, and the closed loop by its properties
    (not by dlqr again with the design's own weights): poles inside the unit circle and the
    ones reported, a current error settled to 2 % within 15 samples (measured 13: the integral
    mode's pole is 0.808), and no steady error under a constant disturbance (integral
    action)."""
    coil, period = model.coil, 1e-3
    a = math.exp(-coil.resistance_ohm * period / coil.inductance_H)  # ZOH of L I' = V - R I
    b = (1 - a) / coil.resistance_ohm
    assert servo.plant.A[0, 0] == pytest.approx(a, rel=1e-12)
    assert servo.plant.B[0, 0] == pytest.approx(b, rel=1e-12)
    a_aug, b_aug = np.array([[a, 0.0], [1.0, 1.0]]), np.array([[b], [0.0]])
    closed = a_aug - b_aug @ servo.gains[None, :]
    poles = np.linalg.eigvals(closed)
    np.testing.assert_allclose(np.sort(np.abs(poles)), np.sort(np.abs(servo.poles)), atol=1e-12)
    np.testing.assert_allclose(np.sort(np.abs(servo.closed_loop.poles())),
                               np.sort(np.abs(poles)), atol=1e-12)
    assert np.abs(poles).max() <= 0.85  # measured 0.808
    x, errors = np.array([1.0, 0.0]), []  # a unit current error, no integral yet
    for _ in range(40):
        errors.append(abs(x[0]))
        x = closed @ x
    assert max(errors[15:]) <= 0.02  # measured: within 2 % from sample 13 on
    steady = np.linalg.solve(np.eye(2) - closed, [1.0, 0.0])  # a constant disturbance
    assert abs(steady[0]) < 1e-12
    # L/R = 0.32 ms against a 1-ms sample: the coil itself settles to 4 % in one sample
    assert servo.model_pole == pytest.approx(math.exp(-1 / 0.32), rel=1e-9)


@pytest.mark.parametrize("resistance_factor, samples", [(1.0, 2), (1.2, 15), (0.8, 15)])
def test_force_step_within_2_percent_and_no_steady_error(servo, resistance_factor, samples):
    reference = 0.5  # A, 2.5 N
    forces = servo.step(reference, 300, resistance_ohm=resistance_factor * servo.resistance_ohm)
    target = servo.force_constant_N_A * reference
    assert np.all(np.abs(forces[samples - 1:] - target) <= 0.02 * target)
    if resistance_factor == 1.0:  # the feedback follows the reference model: no overshoot
        assert forces.max() <= target * (1 + 1e-12)
    assert abs(forces[-1] - target) < 1e-9 * target


def test_saturation_holds_the_integral(servo):
    volts, (integral, _) = servo.voltage(5.0, 0.0, 0.0, (0.0, 0.0))  # 50 V wanted
    assert volts == servo.max_voltage_V and integral == 0.0
    volts, (integral, _) = servo.voltage(0.5, 0.4, 0.0, (0.0, 0.0))
    assert abs(volts) < servo.max_voltage_V and integral == pytest.approx(0.4)


def test_encoder_counts_are_exact():
    quadrature, single = Sensors(), Sensors(quadrature=False)
    assert quadrature.stroke_resolution_m == pytest.approx(1 / (4 * 4724))
    for q2 in (0.0, 1e-5, 0.0212, 0.0585, 0.0635):
        counts = math.floor(q2 * 4 * 4724)
        assert quadrature.stroke(q2) == pytest.approx(counts / (4 * 4724), abs=1e-15)
        assert single.stroke(q2) == pytest.approx(math.floor(q2 * 4724) / 4724, abs=1e-15)
        assert 0 <= q2 - quadrature.stroke(q2) < quadrature.stroke_resolution_m
    assert Sensors.perfect().stroke(0.0212345) == 0.0212345


def test_current_noise_is_seeded():
    noisy = Sensors(current_noise_A=0.01, current_bias_A=0.002, seed=3)
    first = [noisy.current(1.0, k) for k in range(200)]
    assert first == [noisy.current(1.0, k) for k in range(200)]
    assert first != [Sensors(current_noise_A=0.01, seed=4).current(1.0, k) for k in range(200)]
    assert np.mean(first) == pytest.approx(1.002, abs=0.003)
    assert np.std(first) == pytest.approx(0.01, rel=0.2)


def test_sampled_bang_bang_matches_the_continuous_law(model):
    """Perfect sensors at 2 kHz: the same hops as the located-event law within 1 % (measured
    0.52 % on the compiled engine, 0.55 % on the CasADi one: the switches wait up to half a
    sample)."""
    precise = Integration(rtol=1e-6, atol=1e-8)
    continuous = simulate(model, duration=2.0, integration=precise)
    sampled = simulate(model, SampledLoop(model, 2000.0, Sensors.perfect()), duration=2.0,
                       integration=precise)
    assert sampled.hops == continuous.hops
    np.testing.assert_allclose(sampled.apex_heights_m, continuous.apex_heights_m, rtol=0.01)
    switches = [e.time_s for e in sampled.events if e.kind == "voltage_switch"]
    assert np.allclose(np.array(switches) * 2000.0, np.round(np.array(switches) * 2000.0),
                       atol=1e-6)  # only at sample instants


def test_force_commanded_bang_bang_through_the_servo_hops(model, servo):
    loop = SampledLoop(model, 1000.0, Sensors(current_noise_A=0.005, seed=1), servo)
    result = simulate(model, loop, duration=2.0)
    assert result.hops >= 4
    plain = simulate(model, duration=2.0)
    # the servo commands the stall force the voltage law applies, plus stiction feed-forward:
    # 1.15 % higher at rtol 1e-9, atol 1e-11 on both engines (41.61 against 41.14 mm); at the
    # defaults 0.94 % on the compiled engine, 1.15 % on the CasADi one
    assert 1.005 <= result.apex_heights_m[-1] / plain.apex_heights_m[-1] <= 1.015
    assert abs(result.energy.residual_J) < 1e-3 * result.energy.electrical_in_J
