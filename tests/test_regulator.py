"""The apex-height regulator (``leap_opt.control.regulator``): LQR on the exact linearised return
map, judged in the hybrid simulator from a disturbed start and on a mismatched model; and its
board form on the stroke's and the rail's encoders at 1 kHz."""

from __future__ import annotations

import numpy as np
import pytest

from leap_opt import load_model, simulate
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.analysis.orbit import periodic_orbit
from leap_opt.core.hopper import shape_of
from leap_opt.control.controllers import BangBang
from leap_opt.control.regulator import design_apex_regulator, sampled_apex_regulator
from leap_opt.control.sensors import Sensors
from leap_opt.embedded.export import Recorder

REQUESTED = 0.035  # m; the bang-bang law hops 37.1 mm on the default model


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def regulator(model):
    return design_apex_regulator(model, REQUESTED)


def test_nominal_voltage_gives_the_requested_orbit(model, regulator):
    orbit = periodic_orbit(with_fields(model, {"coil.max_voltage_V": regulator.nominal_voltage_V}))
    assert orbit.stable
    assert orbit.apex_height_m == pytest.approx(REQUESTED, rel=1e-4)
    assert 0 < regulator.nominal_voltage_V < model.coil.max_voltage_V


def test_gains_stabilise_the_linearised_return_map(model, regulator):
    """The closed loop on the exact linearised return map, by its properties (not by dlqr again
    with the design's own weights): spectral radius at most 0.45 (measured 0.381; the open
    loop's 0.390), a 1-mm apex height disturbance within 2 % of itself after 6 hops (measured
    5), and no steady height error under a constant voltage error (integral action)."""
    orbit = periodic_orbit(with_fields(model, {"coil.max_voltage_V": regulator.nominal_voltage_V}),
                           gradient_fields=("coil.max_voltage_V",))
    row = np.array([1.0, -1.0, 0.0, 0.0])
    a = np.block([[orbit.return_map_jacobian, np.zeros((4, 1))], [row[None, :], np.ones((1, 1))]])
    b = np.vstack([orbit.field_jacobian, np.zeros((1, 1))])
    closed = a - b @ np.array(regulator.gains)[None, :]
    assert np.abs(np.linalg.eigvals(closed)).max() <= 0.45
    x, heights = np.array([1e-3, 0.0, 0.0, 0.0, 0.0]), []  # the torso 1 mm higher at an apex
    for _ in range(20):
        heights.append(abs(row @ x[:4]))
        x = closed @ x
    assert max(heights[6:]) <= 0.02 * 1e-3
    steady = np.linalg.solve(np.eye(5) - closed, b[:, 0])  # 1 V off, at every hop
    assert abs(row @ steady[:4]) < 1e-12


@pytest.mark.parametrize("mismatch", [{}, {"torso_mass_kg": 1.2 * 1.145},
                                      {"spring.damping_ratio": 0.08}])
def test_holds_the_height_from_a_drop_and_with_a_wrong_model(model, regulator, mismatch):
    # dropped from twice the requested height, run on a model it was not designed on
    start = with_fields(model, {"initial.torso_height_m": model.stroke.max_m + 2 * REQUESTED,
                                **mismatch})
    result = simulate(start, regulator, duration=5.0)
    late = result.apex_heights_m[8:]
    assert late.size >= 5
    assert np.all(np.abs(late - REQUESTED) <= 0.02 * REQUESTED)


def test_unreachable_height_is_refused(model):
    with pytest.raises(ValueError, match="out of reach"):
        design_apex_regulator(model, 0.06)


def _dropped(model):
    """``model`` dropped from twice the requested height."""
    return with_fields(model, {"initial.torso_height_m": model.stroke.max_m + 2 * REQUESTED})


def test_the_section_terms_the_board_does_not_read_are_next_to_nothing(model, regulator):
    """The board reads the torso's height and the stroke at the apex, not the torso's rate or
    the coil's current, and takes those at the orbit's: at every foot apex of the continuous
    regulator's run from a drop, their gains' terms are at most 1e-2 V at the first apex after
    the drop and 1e-3 V later (measured 7.5e-3 V, then 2e-4 V and less), against the read
    terms' 5.2 V, 2.8 V, ... (the correction they make)."""
    result = simulate(_dropped(model), regulator, duration=5.0)
    at_apex = np.searchsorted(result.time_s, result.apex_times_s)
    assert np.allclose(result.time_s[at_apex], result.apex_times_s)  # the apexes are samples
    names = ("q1_m", "q2_m", "q1_dot_m_s", "current_A")
    system = shape_of(model).system(BangBang.parameters_size)
    assert [system.state_index(name) for name in names] == list(regulator.section_rows)
    section = np.array([result.state(name)[at_apex] for name in names]).T
    terms = (section - np.array(regulator.apex_section)) * np.array(regulator.gains[:4])
    read, unread = np.abs(terms[:, :2].sum(axis=1)), np.abs(terms[:, 2:].sum(axis=1))
    assert unread.size >= 10 and read[0] > 1.0
    assert unread[0] <= 1e-2 and unread[1:].max() <= 1e-3


@pytest.mark.parametrize("dropped", [False, True], ids=["from-rest", "from-a-drop"])
def test_the_board_regulator_holds_the_requested_height_on_its_encoders(model, regulator,
                                                                        dropped):
    """On the paper's encoders (the stroke's 4724 and the rail's 788 counts/m, x4 quadrature:
    0.32 mm a rail count, 0.9 % of the height) at 1 kHz: every apex after the eighth within
    1.5 % of the requested height and their mean within 0.4 %, from the model's start and from
    a drop (measured: within 0.91 % and 0.89 %, means -0.10 % and +0.15 %; the continuous
    regulator's within 0.04 %); the hop voltage is set once a hop, after the torso has risen
    (not on the drop the run starts with: the first update follows the first lift-off)."""
    start = _dropped(model) if dropped else model
    loop = sampled_apex_regulator(regulator, model, 1000.0, Sensors())
    recorder = Recorder(loop.board_law)
    result = simulate(start, type(loop)(model, 1000.0, loop.sensors, board_law=recorder),
                      duration=5.0)
    late = result.apex_heights_m[8:]
    assert late.size >= 5
    assert np.all(np.abs(late - REQUESTED) <= 0.015 * REQUESTED), late
    assert abs(late.mean() - REQUESTED) <= 0.004 * REQUESTED
    states = [recorder.trace[k][4] for k in sorted(recorder.trace)]
    updates = [k for k, (a, b) in enumerate(zip(states, states[1:]), 1) if b[4] and not a[4]]
    lift_off = next(e.time_s for e in result.events if e.kind == "lift-off")
    assert updates[0] * loop.period_s > lift_off
    assert abs(len(updates) - result.apex_times_s.size) <= 1
