"""Periodic orbits: against long simulations, finite differences and their own stability."""

from __future__ import annotations

import numpy as np
import pytest

from leap_opt import Integration, load_model, simulate
from leap_opt.orbit import periodic_orbit
from leap_opt.sweep import StiffnessGrid, SweepProblem, run_sweep


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.mark.slow
@pytest.mark.parametrize("ratio", [0.0, 0.05, 0.10])
def test_stable_orbits_match_long_simulations(model, ratio):
    """The orbit's apex height is the 10-s simulation's steady-state height (within 0.5 %;
    measured 0.07-0.2 %, the simulation's own error at rtol 1e-4) across the stiffness range;
    the orbit's period is the simulation's apex-to-apex time."""
    previous = None
    for k in (400.0, 700.0, 1100.0, 1700.0, 2600.0):
        design = model.with_spring(k, ratio)
        orbit = periodic_orbit(design, start=previous.start if previous else None,
                               start_jacobian=previous.return_map_jacobian if previous else None)
        previous = orbit
        assert orbit.stable, (k, orbit.message)
        assert np.abs(orbit.floquet_multipliers).max() < 1
        sim = simulate(design)
        assert orbit.apex_height_m == pytest.approx(sim.steady_state_height_m, rel=5e-3), k
        assert orbit.period_s == pytest.approx(np.diff(sim.apex_times_s)[-1], rel=2e-3), k
        assert 0 < orbit.stance_time_s < orbit.period_s
        assert orbit.electrical_energy_per_hop_J > orbit.copper_loss_per_hop_J > 0


@pytest.mark.parametrize("k, ratio", [(600.0, 0.10), (1500.0, 0.0)])
def test_height_gradient_matches_central_differences(model, k, ratio):
    """Exact sensitivities through every event vs central differences of converged orbits
    (tight tolerances so that the differences resolve; measured agreement 1e-5 to 3e-4)."""
    tight = dict(integration=Integration(rtol=1e-8, atol=1e-10), tol=1e-9)
    fields = ("spring.stiffness_N_m", "controller.flight_threshold_m")
    orbit = periodic_orbit(model.with_spring(k, ratio), gradient_fields=fields, **tight)
    for path, step in (("spring.stiffness_N_m", 1.0), ("controller.flight_threshold_m", 1e-5)):
        def height(delta, path=path):
            overrides = [f"spring.stiffness_N_m={k}", f"spring.damping_ratio={ratio}"]
            if path != "spring.stiffness_N_m":
                overrides.append(f"{path}={model.controller.flight_threshold_m + delta}")
            else:
                overrides[0] = f"spring.stiffness_N_m={k + delta}"
            return periodic_orbit(load_model(None, overrides), start=orbit.start,
                                  **tight).apex_height_m
        central = (height(step) - height(-step)) / (2 * step)
        assert orbit.height_gradient[path] == pytest.approx(central, rel=1e-3), path


def test_no_stable_period_one_orbit_is_reported_and_falls_back(model):
    """A soft undamped spring alternates two hop heights (period 2): the orbit solver says so
    and reports the long-simulation average."""
    design = model.with_spring(300.0, 0.0)
    sim = simulate(design)  # the orbit's tolerances were not set: the fallback's are its own
    assert np.abs(np.diff(sim.apex_heights_m[-4:])).min() > 1e-3  # period 2 in the simulation
    orbit = periodic_orbit(design, max_iter=6)
    assert orbit.status == "not converged" and "simulation average" in orbit.message
    assert orbit.apex_height_m == sim.steady_state_height_m
    assert np.isnan(orbit.period_s) and orbit.height_gradient == {}


def test_orbit_sweep_agrees_with_simulation_sweep(model):
    grid = StiffnessGrid(600, 1000, 3)
    orbit = run_sweep(SweepProblem("o", stiffness_N_m=grid, damping_ratios=(0.1,),
                                   method="orbit"), model, workers=1)
    sim = run_sweep(SweepProblem("s", stiffness_N_m=grid, damping_ratios=(0.1,)), model,
                    workers=1)
    assert [p.method for p in orbit.points] == ["orbit"] * 3
    for a, b in zip(orbit.points, sim.points):
        assert a.height_m == pytest.approx(b.height_m, rel=5e-3)
