"""Physics oracles for the hybrid simulator (DESIGN-NOTES section 3).

Each test checks leap-opt against something it did not compute itself: closed-form physics
(static equilibrium, free fall), its own energy books, the other SUNDIALS integrator, and an
independent plain-scipy implementation of the same hybrid model (``reference_scipy.py``).
Tolerances are stated with what was measured when they were chosen.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from reference_scipy import simulate_reference

from leap_opt import Lift, SolverError, load_model, model_from_dict, simulate
from leap_opt.engines.integration import Integration
from leap_opt.analysis.orbit import periodic_orbit

MODELS = Path(__file__).resolve().parent.parent / "models"
MODEL_FILES = {"bell_kf": MODELS / "leap_table1.yaml",
               "constant_kf": MODELS / "leap_table1_constant_kf.yaml"}
TIGHT = dict(rtol=1e-7, atol=1e-9)  # the tightest CVODES setting that currently runs everywhere


def sim(model, engine: str, duration: float = 10.0, lift=None, **settings):
    """``simulate`` with the given engine and integration settings."""
    return simulate(model, duration=duration, lift=lift,
                    integration=Integration(engine=engine, **settings))


def _times(result, kind: str) -> np.ndarray:
    return np.array([e.time_s for e in result.events if e.kind == kind])


def _ground_sequence(kinds) -> list[str]:
    return [k for k in kinds if k in ("touchdown", "lift-off")]


def _alternates(sequence: list[str]) -> bool:
    """touchdown, lift-off, touchdown, ... (the model starts in the air)."""
    return all(kind == ("touchdown", "lift-off")[i % 2] for i, kind in enumerate(sequence))


@pytest.fixture(scope="module")
def reference():
    """Independent scipy runs (BDF, rtol 1e-8, atol 1e-10), computed once per model."""
    cache = {}

    def get(name: str, duration: float = 10.0):
        if (name, duration) not in cache:
            cache[name, duration] = simulate_reference(load_model(MODEL_FILES[name]), duration)
        return cache[name, duration]

    return get


# --- 1. static equilibrium ---------------------------------------------------------------------

def test_static_equilibrium(engine):
    """Coil off, standing on the ground at the spring's static compression: nothing moves.

    The model cannot start below the ground, so the foot starts at y = 0 and sinks into the
    compliant ground until kg d = (m1 + m2) g (d ~ 1 mm); the stroke must stay at the static
    compression l0 - m1 g / k, and the ground carries the full weight.
    """
    base = load_model()
    m1, m2, g = base.torso_mass_kg, base.foot_mass_kg, base.gravity_m_s2
    q2_eq = base.spring.rest_length_m - m1 * g / base.spring.stiffness_N_m
    y_eq = -(m1 + m2) * g / base.ground.stiffness_N_m  # ground penetration under the weight
    data = base.to_dict()
    data["coil"]["max_voltage_V"] = 0.0
    data["initial"] = {"torso_height_m": q2_eq, "stroke_m": q2_eq}  # foot at y = 0
    r = sim(model_from_dict(data), engine, duration=5.0)

    kinds = [e.kind for e in r.events]
    assert kinds.count("touchdown") == 1 and "lift-off" not in kinds and r.hops == 0
    late = r.time_s > 4.0  # measured: deviations ~1e-13 m here, 1e-14 m at the end
    assert np.abs(r.states[late, 1] - q2_eq).max() < 1e-9
    assert np.abs(r.signals["foot_height_m"][late] - y_eq).max() < 1e-9
    assert np.abs(r.states[late, 2:4]).max() < 1e-8
    assert np.abs(r.states[late, 4]).max() < 1e-8
    assert np.abs(r.signals["ground_force_N"][late] - (m1 + m2) * g).max() < 1e-6


# --- 2. free fall ------------------------------------------------------------------------------

def test_free_fall_touchdown_time(engine):
    """From rest with the leg at its rest length, both masses fall together: the first
    touchdown is at sqrt(2 h / g), h = 0.1 m, with the stroke and current exactly untouched."""
    m = load_model()
    h = m.initial.torso_height_m - m.initial.stroke_m
    g = m.gravity_m_s2
    exact = math.sqrt(2 * h / g)

    r = sim(m, engine, duration=0.16, rtol=1e-8, atol=1e-10)
    (t_td,) = _times(r, "touchdown")
    assert abs(t_td - exact) < 1e-6  # measured 1.3e-8 s (integration error; events to 1e-9 s)
    before = r.time_s < t_td
    q1_exact = m.initial.torso_height_m - 0.5 * g * r.time_s[before] ** 2
    assert np.abs(r.states[before, 0] - q1_exact).max() < 1e-7  # measured 1.7e-8 m
    assert np.abs(r.states[before, 1] - m.initial.stroke_m).max() < 1e-12  # measured: exactly 0
    assert np.abs(r.states[before, 4]).max() < 1e-12

    # At the default rtol 1e-4 the free-fall position error is ~4e-5 m (a few rtol x q1, with
    # CVODES restarting at order 1 in every scan window), i.e. ~3e-5 s on the touchdown time.
    r = sim(m, engine, duration=0.16)
    (t_td,) = _times(r, "touchdown")
    assert abs(t_td - exact) < 1e-4  # measured 3.9e-5 s

    # the oracle itself passes the same check
    ref = simulate_reference(m, 0.16)
    assert abs(ref.touchdown_times_s[0] - exact) < 1e-8


# --- 3. energy audit ---------------------------------------------------------------------------

def _kb_constant_model():
    """Bell-shaped Kf with a constant Kb: the (Kf - Kb) I q2' work must enter the books."""
    data = load_model().to_dict()
    data["coil"]["back_emf_V_s_m"] = 5.0
    return model_from_dict(data)


#: The energy audit's relative residual |residual| / electrical input over 10 s, measured per
#: engine at two tolerances a decade apart; the bounds are 3x these. The compiled engine's at
#: rtol 1e-7 (atol 1e-9) and 1e-8 (1e-10). The CasADi engine's at 1e-6 (1e-8) and 1e-7
#: (1e-9): below rtol 1e-7 its residual stays near 7e-9 (6.8e-9 at 1e-8), a floor its events'
#: location sets, not its tolerances (measured 4.2e-5, 7.7e-6, 4.5e-7, 7.3e-9, 6.8e-9 from
#: rtol 1e-4 to 1e-8).
AUDIT_MEASURED = {"compiled": {(1e-7, 1e-9): 6.4e-8, (1e-8, 1e-10): 5.9e-9},
                  "casadi": {(1e-6, 1e-8): 4.5e-7, (1e-7, 1e-9): 7.3e-9}}


def test_energy_audit_tight(engine):
    """Electrical energy in = copper + damper + contact losses + stored-energy change, to the
    integration error: within 3x the residual measured at each tolerance (``AUDIT_MEASURED``),
    and falling with the tolerance, as integration error does (a tenth of rtol takes off at
    least a factor 4; measured 11 on the compiled engine, 60 on the CasADi one)."""
    residuals = []
    for (rtol, atol), measured in AUDIT_MEASURED[engine].items():
        e = sim(load_model(), engine, rtol=rtol, atol=atol).energy
        assert e.electrical_in_J > 100  # ~177 J over 10 s
        residuals.append(abs(e.residual_J) / e.electrical_in_J)
        assert residuals[-1] <= 3 * measured, (rtol, e.to_dict())
    assert residuals[1] <= residuals[0] / 4, residuals


@pytest.mark.parametrize("variant", ["kb_follows_kf", "kb_constant"])
def test_energy_audit_default_tolerances(engine, variant):
    """At the default rtol 1e-4, atol 1e-5 the residual is integration error: measured 1.2e-4
    of the electrical input (0.02 J of 177 J). The bound 1e-3 is loose against that but still
    far below every term of the books (contact loss ~5 %, damper ~10 %, copper ~85 % of the
    input), so a missing or mis-signed term, or a wrong emf-mismatch account, would fail it."""
    model = load_model() if variant == "kb_follows_kf" else _kb_constant_model()
    e = sim(model, engine).energy
    terms = e.to_dict()
    assert abs(e.residual_J) <= 1e-3 * e.electrical_in_J, terms
    assert e.copper_loss_J > 0 and e.damper_loss_J > 0 and e.contact_loss_J > 0
    if variant == "kb_follows_kf":
        assert e.emf_mismatch_J == 0.0
    else:
        assert abs(e.emf_mismatch_J) > 10 * abs(e.residual_J)  # the term matters here


def test_a_lift_drops_the_hopper_and_the_audit_counts_its_work(engine):
    """A :class:`Lift` in the middle of a run: at an apex the foot is put at the lifted height
    and falls from there (its touchdown comes about sqrt(2 h / g) later: the leg is not quite
    rigid on its stop at an apex), and the audit closes with the lift's potential energy,
    (m1 + m2) g times the rise, as an input."""
    model = load_model()
    r = sim(model, engine, duration=3.0, rtol=1e-8, atol=1e-10, lift=Lift(1.5, 0.08))
    (lift,) = [e for e in r.events if e.kind == "lift"]
    apexes = [e for e in r.events if e.kind == "apex"]
    before = [e for e in apexes if e.time_s <= lift.time_s][-1]
    assert before.time_s == lift.time_s >= 1.5 and lift.value == 0.08
    at_lift = np.nonzero(r.time_s == lift.time_s)[0][-1]
    assert r.signals["foot_height_m"][at_lift] == pytest.approx(0.08, abs=1e-12)
    touchdown = next(e for e in r.events if e.kind == "touchdown" and e.time_s > lift.time_s)
    assert touchdown.time_s - lift.time_s == pytest.approx(math.sqrt(2 * 0.08 / 9.81), rel=1e-2)
    e = r.energy
    mass = model.torso_mass_kg + model.foot_mass_kg
    assert e.lift_work_J == pytest.approx(mass * 9.81 * (0.08 - before.value), rel=1e-12)
    assert abs(e.residual_J) <= 1e-6 * e.electrical_in_J, e.to_dict()
    with pytest.raises(ValueError, match="height_m"):
        Lift(1.0, 0.0)


# --- 4. two integrators ------------------------------------------------------------------------

def test_cvodes_and_idas_agree(engine):
    """Steady-state height from CVODES (ODE form) and IDAS (DAE form) within 1e-5 relative.

    At the default tolerances they differ by ~2e-3 (each ~1e-3 to 2e-3 from the scipy
    reference: integration error), so both run at rtol 1e-6, atol 1e-8, where they agree to
    3.9e-6 on the compiled engine and 1.8e-6 on the CasADi one (measured). IDAS needs the
    accelerations (algebraic, they jump at impacts) out of its error test
    (``suppress_algebraic``) to run at tight tolerances.
    """
    tol = dict(rtol=1e-6, atol=1e-8)
    cvodes = sim(load_model(), engine, method="cvodes", **tol)
    idas = sim(load_model(), engine, method="idas", **tol)
    h_c, h_i = cvodes.steady_state_height_m, idas.steady_state_height_m
    assert h_c > 0.02
    assert abs(h_i - h_c) <= 1e-5 * h_c  # measured 3.9e-6 (compiled), 1.8e-6 (CasADi)


# --- 5. independent scipy reference ------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", list(MODEL_FILES))
def test_reference_steady_state_height(engine, name, reference):
    """leap-opt at its defaults vs the scipy oracle over 10 s: within 1 %.

    Measured (bell Kf): 0.037091 vs 0.037134 m, 1.2e-3 relative; the oracle agrees with
    leap-opt at rtol 1e-7 to 5e-8.
    """
    ref = reference(name)
    r = sim(load_model(MODEL_FILES[name]), engine)
    assert ref.steady_state_height_m > 0.02
    assert abs(r.steady_state_height_m - ref.steady_state_height_m) <= 0.01 * \
        ref.steady_state_height_m


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MODEL_FILES))
def test_reference_event_times(engine, name, reference):
    """Touchdowns, lift-offs and apexes of the first five hops, located, not stepped over.

    At rtol 1e-7 leap-opt's touchdown times match the oracle to <= 5e-7 s (bell Kf); an event
    found only on the 2e-4 s scan grid would be off by up to 2e-4 s. At the default rtol 1e-4 the
    hop timing drifts by integration error (~1.5e-4 s per hop, 4e-4 s by the third touchdown).
    """
    ref = reference(name)
    model = load_model(MODEL_FILES[name])
    r = sim(model, engine, **TIGHT)
    assert _alternates(_ground_sequence(e.kind for e in r.events))
    assert _alternates(_ground_sequence(ref.kinds()))
    n = 5
    np.testing.assert_allclose(_times(r, "touchdown")[:n], ref.touchdown_times_s[:n], rtol=0,
                               atol=1e-5)
    np.testing.assert_allclose(_times(r, "lift-off")[:n], ref.lift_off_times_s[:n], rtol=0,
                               atol=1e-5)
    np.testing.assert_allclose(r.apex_times_s[:n], ref.apex_times_s[:n], rtol=0, atol=1e-5)
    np.testing.assert_allclose(r.apex_heights_m[:n], ref.apex_heights_m[:n], rtol=0, atol=1e-6)

    coarse = sim(model, engine)
    np.testing.assert_allclose(_times(coarse, "touchdown")[:3], ref.touchdown_times_s[:3],
                               rtol=0, atol=1e-3)


# --- 6. touchdowns never missed ----------------------------------------------------------------

@pytest.mark.parametrize("stiffness", [100.0, 10000.0])
def test_touchdowns_never_missed(engine, stiffness):
    """Very soft (bottoms out on the min stop every stance, small hops) and very stiff (the hops
    die out after three) springs, 3 s: ground events alternate and match the oracle one for one.

    Counts are compared at leap-opt's defaults (what a sweep uses) and at a 20x finer guard scan;
    times at rtol 1e-6 (measured <= 1.1e-5 s from the oracle; 2-4e-4 s at the default rtol).
    """
    model = load_model().with_spring(stiffness, 0.1)
    duration = 3.0
    ref = simulate_reference(model, duration)
    ref_ground = _ground_sequence(ref.kinds())
    assert _alternates(ref_ground) and len(ref_ground) >= 7

    default = sim(model, engine, duration=duration)
    runs = [default]
    if engine == "casadi":  # its guards are scanned on a grid: a finer one finds the same
        runs.append(sim(model, engine, duration=duration, max_scan_interval_s=1e-5))
    for r in runs:
        assert _ground_sequence(e.kind for e in r.events) == ref_ground

    accurate = sim(model, engine, duration=duration, rtol=1e-6, atol=1e-8)
    assert _ground_sequence(e.kind for e in accurate.events) == ref_ground
    np.testing.assert_allclose(_times(accurate, "touchdown"), ref.touchdown_times_s, rtol=0,
                               atol=5e-5)
    np.testing.assert_allclose(_times(accurate, "lift-off"), ref.lift_off_times_s, rtol=0,
                               atol=5e-5)


def test_a_foot_riding_out_at_the_relaxation_speed_does_not_chatter(engine):
    """At 2600 N/m the foot can leave the ground at just vmax with the leg's push balancing
    its weight, so that neither contact mode's flow leaves the switching surface. Without the
    release speed (a contact ends only once its surface is outrun by a little more than vmax)
    the compiled engine chattered between touchdown and lift-off every 1e-10 s at this
    tolerance: more than 5,000 events by t = 2.3 s. Measured with it: 617 events in 10 s."""
    model = load_model().with_spring(2600.0, 0.1)
    r = sim(model, engine, rtol=1.2e-4, atol=1.2e-5, max_events=5000)
    assert len(r.events) < 800
    assert _alternates(_ground_sequence(e.kind for e in r.events))
    orbit = periodic_orbit(model, integration=Integration(engine=engine))  # the steady hop
    assert r.steady_state_height_m == pytest.approx(orbit.apex_height_m, rel=0.01)


# --- 7. failures are reported, not hidden ----------------------------------------------------

def test_integrator_failure_raises_with_the_solver_reason(engine):
    with pytest.raises(SolverError, match="cvodes failed: .*CV_TOO_MUCH_WORK"):
        sim(load_model(), engine, duration=1.0, max_steps=10)


def test_chattering_is_stopped_with_a_clear_error(engine):
    with pytest.raises(SolverError, match="more than 10 events by t = "):
        sim(load_model(), engine, duration=1.0, max_events=10)
