"""Friction oracles: stiction, sliding, the rail's work, two integrators and the scipy reference.

Each test checks the friction law of :mod:`leap_opt.hoppers.leap.dynamics` against something it did
not compute itself: closed-form mechanics of a stroke held or pushed on a fixed body, the drop time
of a hopper braked by its rail, the rail's work counted from the trajectory, IDAS, the
independent scipy implementation (``reference_scipy.py``) and the limit of the regularisation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from reference_scipy import simulate_reference

from leap_opt import load_model, simulate
from leap_opt.control.controllers import VoltageProfile
from leap_opt.engines.integration import Integration
from leap_opt.hoppers.leap.model import with_fields

CONSTANT_KF = Path(__file__).resolve().parent.parent / "models" / "leap_table1_constant_kf.yaml"
TIGHT = {"rtol": 1e-7, "atol": 1e-9}  # integration settings of the closed-form checks
BREAKAWAY_N, SLIDING_N = 0.35, 0.30


def constant_voltage(volts: float) -> VoltageProfile:
    """The same voltage in every hop phase."""
    return VoltageProfile(((1.0,),) * 3, ((volts,),) * 3)


def bench_rig() -> tuple:
    """Table II's rig: the body held (a torso of 10 t, no gravity), the springs removed, the
    foot free in the air at mid-stroke, the back-EMF negligible; and the mid-stroke Kf [N/A]."""
    model = with_fields(load_model(CONSTANT_KF), {
        "torso_mass_kg": 1e4, "gravity_m_s2": 0.0, "spring.stiffness_N_m": 1e-6,
        "spring.damping_ratio": 0.0, "coil.back_emf_V_s_m": 1e-6,
        "initial.stroke_m": 0.03, "initial.torso_height_m": 0.2,
        "friction.stroke_breakaway_N": BREAKAWAY_N, "friction.stroke_sliding_N": SLIDING_N})
    return model, model.coil.force_constant_N_A


def coil_force_run(engine: str, force_N: float, duration: float):
    model, kf = bench_rig()
    volts = force_N * model.coil.resistance_ohm / kf
    return model, simulate(model, constant_voltage(volts), duration=duration,
                           integration=Integration(engine=engine, **TIGHT))


def test_stroke_held_below_breakaway_stays_stuck(engine):
    """Half the breakaway force: the stroke creeps at the regularisation's
    ``eps atanh(F / Fs)`` (5.5 um/s here), far below what Table II's test calls motion
    (0.6 mm); 1.2 times the breakaway force moves it by millimetres in the same second."""
    model, held = coil_force_run(engine, 0.5 * BREAKAWAY_N, 1.0)
    creep = model.friction.slip_speed_m_s * math.atanh(0.5)
    moved = held.states[-1, 1] - held.states[0, 1]
    assert moved == pytest.approx(creep * 1.0, rel=0.02)
    assert moved < 0.6e-3 / 50
    _, pushed = coil_force_run(engine, 1.2 * BREAKAWAY_N, 1.0)
    assert pushed.states[-1, 1] - pushed.states[0, 1] > 5e-3


def test_sliding_acceleration_is_analytic(engine):
    """Sliding well above the Stribeck speed, the foot (on a held body) accelerates at
    ``(F - Fc) / m2`` exactly: the breakaway peak has gone and ``tanh`` is 1."""
    model, run = coil_force_run(engine, 1.2 * BREAKAWAY_N, 0.2)
    t, rate = run.time_s, run.states[:, 3]
    window = (t >= 0.1) & (t <= 0.2)
    assert rate[window].min() > 30 * model.friction.stribeck_speed_m_s
    slope = np.polyfit(t[window], rate[window], 1)[0]
    m1, m2 = model.torso_mass_kg, model.foot_mass_kg
    expected = (1.2 * BREAKAWAY_N - SLIDING_N) * (1 / m2 + 1 / m1)  # the relative coordinate
    assert slope == pytest.approx(expected, rel=1e-3)


def rail_model(**fields):
    return with_fields(load_model(), {"friction.rail_sliding_N": 2.0, **fields})


def test_rail_friction_slows_the_drop(engine):
    """The first fall (stroke on its stop, coil off) accelerates at ``g - Fr / (m1 + m2)``: the
    touchdown comes at ``sqrt(2 h / a)`` (0.1540 s instead of 0.1428 s without the rail)."""
    model = rail_model()
    run = simulate(model, duration=0.2, integration=Integration(engine=engine, **TIGHT))
    touchdown = next(e.time_s for e in run.events if e.kind == "touchdown")
    total = model.torso_mass_kg + model.foot_mass_kg
    drop = model.initial.torso_height_m - model.initial.stroke_m
    expected = math.sqrt(2 * drop / (model.gravity_m_s2 - 2.0 / total))
    # measured 1.1e-4 early: the stop stretches by ~30 um under the rail's pull on the torso
    assert touchdown == pytest.approx(expected, rel=5e-4)


def test_rail_friction_work_is_the_audit_term(engine):
    """With Coulomb friction on the rail only, the audit's friction loss is ``Fr`` times the
    torso's travelled path (summed from the 1-ms trajectory; measured within 1.5e-5), and the
    books still close."""
    model = rail_model()
    run = simulate(model, duration=3.0, integration=Integration(engine=engine))
    path = np.abs(np.diff(run.states[:, 0])).sum()
    assert run.energy.friction_loss_J == pytest.approx(2.0 * path, rel=1e-3)
    assert abs(run.energy.residual_J) < 1e-3 * run.energy.electrical_in_J


ALL_FRICTION = {"friction.stroke_breakaway_N": 0.5, "friction.stroke_sliding_N": 0.3,
                "friction.rail_sliding_N": 1.0, "friction.rail_viscous_N_s_m": 0.5}


@pytest.mark.parametrize("stiffness", [500.0, 771.0, 1100.0])
def test_energy_books_close_with_all_friction(engine, stiffness):
    """Every friction term on: the residual stays within 1e-3 of the input at the default
    tolerances (measured 1.6e-4 to 6.3e-4) and friction takes a visible share."""
    model = with_fields(load_model(), {**ALL_FRICTION, "spring.stiffness_N_m": stiffness})
    run = simulate(model, integration=Integration(engine=engine))
    e = run.energy
    assert abs(e.residual_J) < 1e-3 * e.electrical_in_J
    assert 0.01 * e.electrical_in_J < e.friction_loss_J < 0.2 * e.electrical_in_J


def test_cvodes_and_idas_agree_with_friction(engine):
    """Apexes within 5e-5 (measured 3e-6 compiled, 1e-5 CasADi) over 4 s at rtol 1e-7."""
    model = with_fields(load_model(), ALL_FRICTION)
    runs = [simulate(model, duration=4.0, integration=Integration(engine=engine, method=m,
                                                                  **TIGHT))
            for m in ("cvodes", "idas")]
    heights = [r.apex_heights_m for r in runs]
    assert heights[0].size == heights[1].size
    np.testing.assert_allclose(heights[0], heights[1], rtol=5e-5)


@pytest.mark.slow
def test_reference_agrees_with_friction(engine):
    """The scipy reference with the same friction law: the same events, apex heights within
    2e-5 relative over 3 s (measured 2e-6 compiled, 4e-6 CasADi)."""
    model = with_fields(load_model(), ALL_FRICTION)
    ref = simulate_reference(model, 3.0)
    run = simulate(model, duration=3.0, integration=Integration(engine=engine, **TIGHT))
    kinds = [e.kind for e in run.events if e.kind in ("touchdown", "lift-off", "apex")]
    assert kinds == [k for _, k, _ in ref.events if k in ("touchdown", "lift-off", "apex")]
    np.testing.assert_allclose(run.apex_heights_m, ref.apex_heights_m, rtol=2e-5)


def test_regularisation_converges():
    """The apexes converge to exact stick-slip as the slip speed falls (first order: measured
    7.7e-5, 6.3e-6 and 2.8e-7 from the 1e-7 run at slip speeds 1e-4, 1e-5 and 1e-6 m/s, at
    rtol 1e-8): at the default 1e-5 the regularisation moves heights by < 5e-5, far inside
    the 0.1 % asked of it and below the default tolerances' own error."""
    heights = {}
    for eps in (1e-4, 1e-5, 1e-7):
        model = with_fields(load_model(), {**ALL_FRICTION, "friction.slip_speed_m_s": eps})
        heights[eps] = simulate(model, duration=3.0, integration=Integration(
            rtol=1e-8, atol=1e-10)).apex_heights_m
    assert load_model().friction.slip_speed_m_s == 1e-5  # the default measured here
    error = {eps: np.abs(heights[eps] / heights[1e-7] - 1).max() for eps in (1e-4, 1e-5)}
    assert error[1e-5] < 5e-5
    assert error[1e-4] > 3 * error[1e-5]  # it is the regularisation that converges
