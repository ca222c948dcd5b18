"""The apex-height regulator (``leap_opt.control.regulator``): LQR on the exact linearised return
map, judged in the hybrid simulator from a disturbed start and on a mismatched model."""

from __future__ import annotations

import numpy as np
import pytest

from leap_opt import load_model, simulate
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.analysis.orbit import periodic_orbit
from leap_opt.control.regulator import design_apex_regulator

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
