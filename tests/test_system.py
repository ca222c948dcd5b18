"""The hybrid-system declaration (leap_opt.core.system): what it checks when built, what the LEAP
hopper declares, and the saltation rule through a reset against the exact flow of a bouncing
mass (closed form, so the oracle shares nothing with the code under test)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from leap_opt.control.controllers import BangBang
from leap_opt.hoppers.leap.dynamics import CONTACT_NAMES, STATE_NAMES, ModelShape, model_shape
from leap_opt.hoppers.leap.model import load_model
from leap_opt.analysis.orbit import SectionRows, saltation
from leap_opt.core.system import DescriptionError, Guard, HybridSystem, Section
from leap_opt.core.transitions import GuardRule

G = 9.81


def bouncing_mass(**changes: object) -> HybridSystem:
    """A mass in free fall over a rigid floor, restitution ``e`` (a parameter): state (height,
    speed); the impact reverses and scales the speed, the apex is an observer."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    height, speed = x[0], x[1]
    g, e = p[0], p[1]
    energy = ca.SX.sym("energy", 1)
    pieces: dict[str, object] = dict(
        name="bouncing mass", state_names=("height_m", "speed_m_s"), x=x,
        integral_names=("work_J",), integrals=energy, parameter_names=("g", "e"), p=p,
        flow=ca.vertcat(speed, -g), integrands=ca.SX(1, 1),
        guards=(Guard("impact", height), Guard("apex", speed, observer=True)),
        controller_slots=slice(2, 2), model_slots=slice(0, 2),
        stored_energies={"kinetic": 0.5 * speed**2, "gravity": g * height},
        energy_sources=("work_J",), outputs={"height_m": height}, height="height_m",
        rules=(GuardRule("impact", "touchdown", reset="bounce"),
               GuardRule("apex", "apex", value="height_m")),
        resets={"bounce": ca.vertcat(height, -e * speed)},
        sections={"apex": Section("apex", ("height_m",))})
    pieces.update(changes)
    return HybridSystem(**pieces)  # type: ignore[arg-type]


# --- what the declaration checks ---------------------------------------------------------

def test_a_consistent_declaration_builds():
    system = bouncing_mass()
    assert system.n_state == 2 and system.xe.numel() == 3
    assert system.guard_names(("law",)) == ("impact", "law", "apex")
    assert system.state_index("speed_m_s") == 1
    assert system.integral_index("work_J") == 2


@pytest.mark.parametrize("changes, message", [
    ({"flow": ca.vertcat(ca.SX.sym("v"))}, "flow: has shape (1, 1), expected (2, 1)"),
    ({"guards": (Guard("", ca.SX.sym("x", 2)[0]),)}, "a guard: has no name"),
    ({"resets": {"bounce": ca.SX.zeros(4, 1)}},
     "reset 'bounce': has shape (4, 1), expected (2, 1), or (3, 1) with the integrals"),
    ({"flags": ("in_contact",)}, "mode flags: 'in_contact' is not a parameter"),
    ({"sections": {"apex": Section("apex", ("altitude_m",))}},
     "section 'apex': names the unknown state 'altitude_m'"),
    ({"sections": {"apex": Section("top", ("height_m",))}},
     "section 'apex': names the unknown guard 'top'"),
    ({"height": "altitude_m"}, "height: 'altitude_m' is not an output"),
    ({"energy_sources": ("supply_J",)}, "energy source: 'supply_J' is not an integral"),
    ({"state_names": ("height_m", "height_m")}, "states: repeat a name"),
    ({"outputs": {"height_m": ca.SX.sym("stray")}},
     "output 'height_m': uses symbols that are neither states nor parameters: stray"),
    ({"model_slots": slice(0, 1)},
     "parameters: e are neither model values, flags, the input, controller slots nor the "
     "release speed"),
    ({"flags": ("g",)}, "mode flags: parameter 'g' is already model slots"),
    ({"input": "voltage_V"}, "input: 'voltage_V' is not a parameter"),
    ({"lifted": ("altitude_m",)}, "lifted states: 'altitude_m' is not a state"),
    ({"energy_sources": ()}, "energy sources: none named"),
])
def test_an_inconsistent_declaration_names_the_system_and_the_item(changes, message):
    with pytest.raises(DescriptionError) as raised:
        bouncing_mass(**changes)
    assert str(raised.value).startswith("bouncing mass: " + message)


def test_an_unknown_name_is_one_line_naming_the_kind():
    with pytest.raises(DescriptionError, match="^bouncing mass: state: none named 'foot_m'"):
        bouncing_mass().state_index("foot_m")


# --- the LEAP hopper's declaration --------------------------------------------------------

def test_the_leap_hopper_declares_its_states_guards_and_section():
    system = model_shape(load_model()).system(BangBang.parameters_size)
    assert system.state_names == STATE_NAMES
    assert system.guard_names(BangBang.guard_names) == (
        *CONTACT_NAMES, *BangBang.guard_names, "apex")
    section = SectionRows.of(system)
    assert section.names == ("q1_m", "q2_m", "q1_dot_m_s", "current_A")
    # on the apex section the foot is at rest: the stroke's rate is the torso's
    x = section.state(np.array([0.2, 0.05, 0.3, 1.5]), np.zeros(system.xe.numel()))
    assert x[system.state_index("q2_dot_m_s")] == 0.3
    # the height is the foot's clearance, q1 - q2
    height = ca.Function("h", [system.x, system.p], [system.outputs[system.height]])
    assert float(height([0.2, 0.05, 0, 0, 0], np.zeros(system.p.numel()))) == \
        pytest.approx(0.15, abs=1e-15)
    # one build per shape and controller size
    assert ModelShape(10, False).system(2) is ModelShape(10, False).system(2)


# --- the saltation rule through a reset ---------------------------------------------------

def exact_flow(x0: np.ndarray, t: float, e: float) -> np.ndarray:
    """The bouncing mass's state after ``t`` seconds from ``x0`` (height > 0), through at
    most one impact, in closed form."""
    h, v = x0
    impact = (v + math.sqrt(v * v + 2 * G * h)) / G
    if t < impact:
        return np.array([h + v * t - G * t * t / 2, v - G * t])
    v_plus = -e * (v - G * impact)
    s = t - impact
    return np.array([v_plus * s - G * s * s / 2, v_plus - G * s])


def derivatives(system: HybridSystem, x: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
    """The flow, the impact guard's gradient and the reset's Jacobians, from the declaration."""
    reset = system.resets["bounce"]
    fn = ca.Function("d", [system.x, system.p],
                     [system.flow, ca.jacobian(system.guards[0].expression, system.x), reset,
                      ca.jacobian(reset, system.x), ca.jacobian(reset, system.p)])
    f, g_x, x_plus, r_x, r_p = (np.array(ca.DM(v)) for v in fn(x, p))
    return {"f": f[:, 0], "g_x": g_x, "x_plus": x_plus[:, 0], "r_x": r_x, "r_p": r_p}


@pytest.mark.parametrize("e", [0.8, 0.5])
def test_saltation_through_a_reset_matches_finite_differences(e):
    system = bouncing_mass()
    p = np.array([G, e])
    x0, t_end = np.array([0.3, 0.4]), 0.6  # rises, falls, hits the floor, rises again
    h, v = x0
    impact = (v + math.sqrt(v * v + 2 * G * h)) / G
    assert impact < t_end
    flight = lambda s: np.array([[1.0, s], [0.0, 1.0]])  # the ballistic flow's Jacobian
    x_minus = exact_flow(x0, impact * (1 - 1e-15), e)
    before = derivatives(system, x_minus, p)
    after = derivatives(system, before["x_plus"], p)
    # d/d[x0, e]: the state directions, then the restitution (moving only the reset)
    dx = np.hstack([flight(impact), np.zeros((2, 1))])
    dp = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    dt = -(before["g_x"] @ dx)[0] / (before["g_x"] @ before["f"])[0]
    carried = saltation(dx, dt, before["f"], after["f"], before["r_x"], before["r_p"] @ dp)
    analytic = flight(t_end - impact) @ carried

    step = 1e-6
    numeric = np.empty((2, 3))
    for col in range(2):
        d = np.zeros(2)
        d[col] = step
        numeric[:, col] = (exact_flow(x0 + d, t_end, e) - exact_flow(x0 - d, t_end, e)) / (2 * step)
    numeric[:, 2] = (exact_flow(x0, t_end, e + step) - exact_flow(x0, t_end, e - step)) / (2 * step)
    # central differences of a smooth map: error ~ step^2 times its curvature (~1e-11 here)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-7, atol=1e-8)
    # the identity-reset rule is not what holds here: the test can fail
    plain = flight(t_end - impact) @ saltation(dx, dt, before["f"], after["f"])
    assert np.max(np.abs(plain[:, :2] - numeric[:, :2])) > 0.1


def test_apex_to_apex_multiplier_of_the_bouncing_mass_is_e_squared():
    """The return map's derivative built from the declaration and the saltation rule: e^2
    (exact), the analytic multiplier of the height's apex-to-apex map."""
    e, height = 0.7, 0.25
    system = bouncing_mass()
    p = np.array([G, e])
    fall = math.sqrt(2 * height / G)
    rise = e * fall  # to the next apex
    section = SectionRows.of(system)
    dx = section.directions(2, 1)  # d x / d(apex height), the speed zero on the section
    dx = np.array([[1.0, fall], [0.0, 1.0]]) @ dx
    before = derivatives(system, np.array([0.0, -G * fall]), p)
    after = derivatives(system, before["x_plus"], p)
    dt = -(before["g_x"] @ dx)[0] / (before["g_x"] @ before["f"])[0]
    dx = np.array([[1.0, rise], [0.0, 1.0]]) @ saltation(dx, dt, before["f"], after["f"],
                                                         before["r_x"])
    # onto the apex section: the apex guard is the speed
    f_apex = np.array([0.0, -G])
    dx = dx + np.outer(f_apex, -dx[1] / f_apex[1])
    assert section.coordinates(dx)[0, 0] == pytest.approx(e**2, rel=1e-12)
