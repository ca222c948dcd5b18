"""Periodic orbits: against long simulations, finite differences and their own stability."""

from __future__ import annotations

import numpy as np
import pytest

from leap_opt import Integration, load_model, simulate
from leap_opt.analysis.orbit import periodic_orbit
from leap_opt.studies.sweep import StiffnessGrid, SweepProblem, run_sweep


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


@pytest.mark.parametrize("k, ratio, periods", [(600.0, 0.10, (1,)), (1500.0, 0.0, (1,)),
                                               (300.0, 0.0, (2,))])
def test_gradients_match_central_differences(model, k, ratio, periods):
    """Exact sensitivities through every event (and, for the period-2 orbit, from hop to hop)
    vs central differences of converged orbits, for the apex height and the energy per hop
    (tight tolerances so that the differences resolve; measured agreement 1e-6 to 2.5e-4)."""
    # (the two hops of the period-2 orbit resolve the fixed point to 6e-8 at these tolerances)
    tight = dict(integration=Integration(rtol=1e-8, atol=1e-10), periods=periods,
                 tol=1e-9 if periods == (1,) else 2e-8)
    fields = ("spring.stiffness_N_m", "controller.flight_threshold_m")
    orbit = periodic_orbit(model.with_spring(k, ratio), gradient_fields=fields, **tight)
    assert orbit.stable and orbit.hops == periods[0]
    for path, step in (("spring.stiffness_N_m", 1.0), ("controller.flight_threshold_m", 1e-5)):
        def solve(delta, path=path):
            overrides = [f"spring.stiffness_N_m={k}", f"spring.damping_ratio={ratio}"]
            if path != "spring.stiffness_N_m":
                overrides.append(f"{path}={model.controller.flight_threshold_m + delta}")
            else:
                overrides[0] = f"spring.stiffness_N_m={k + delta}"
            return periodic_orbit(load_model(None, overrides), start=orbit.start,
                                  gradient_fields=(), **tight)
        plus, minus = solve(step), solve(-step)
        height = (plus.apex_height_m - minus.apex_height_m) / (2 * step)
        energy = (plus.electrical_energy_per_hop_J - minus.electrical_energy_per_hop_J) / (
            2 * step)
        assert orbit.height_gradient[path] == pytest.approx(height, rel=1e-3), path
        assert orbit.energy_gradient[path] == pytest.approx(energy, rel=1e-3), path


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


def test_a_period_two_orbit_is_the_simulations_alternation(model):
    """Asked for, the orbit solver finds the soft spring's period-2 orbit: stable, its mean
    apex height, period, stance and energy per hop those of the last two hops of a long tight
    simulation (measured 5e-6 apart), its start one of the two apexes."""
    design = model.with_spring(300.0, 0.0)
    orbit = periodic_orbit(design, periods=(1, 2), gradient_fields=())
    assert orbit.stable and orbit.hops == 2, orbit.message
    assert "period-2 orbit" in orbit.message
    assert np.abs(orbit.floquet_multipliers).max() < 1
    sim = simulate(design, integration=Integration(rtol=1e-8, atol=1e-10))
    heights, times = sim.apex_heights_m[-2:], sim.apex_times_s[-3:]
    assert abs(heights[1] - heights[0]) > 0.01  # two hops, 1 and 22 mm
    assert orbit.apex_height_m == pytest.approx(heights.mean(), rel=1e-4)
    start_height = orbit.apex_state[0] - orbit.apex_state[1]
    assert np.abs(heights - start_height).min() <= 1e-4 * heights.max()
    assert orbit.period_s == pytest.approx(times[-1] - times[0], rel=1e-5)
    energy = sim.signals["electrical_in_J"][np.searchsorted(sim.time_s, times[[0, -1]])]
    assert orbit.electrical_energy_per_hop_J == pytest.approx((energy[1] - energy[0]) / 2,
                                                              rel=1e-4)
    assert 0 < orbit.stance_time_s < orbit.period_s / 2
    # asked for the period-1 orbit alone, the solver says there is none
    assert not periodic_orbit(design, gradient_fields=(), max_iter=6).stable


def test_orbit_sweep_agrees_with_simulation_sweep(model):
    grid = StiffnessGrid(600, 1000, 3)
    orbit = run_sweep(SweepProblem("o", stiffness_N_m=grid, damping_ratios=(0.1,),
                                   method="orbit"), model, workers=1)
    sim = run_sweep(SweepProblem("s", stiffness_N_m=grid, damping_ratios=(0.1,)), model,
                    workers=1)
    assert [p.method for p in orbit.points] == ["orbit"] * 3
    for a, b in zip(orbit.points, sim.points):
        assert a.height_m == pytest.approx(b.height_m, rel=5e-3)


def test_an_orbit_sweep_finds_and_continues_period_two_orbits(model):
    """Soft springs hop in period 2 (Fig. 4's left end): the orbit sweep finds the orbit at
    the first point and continues it, then finds the period-1 orbit past the period doubling.
    Its heights and hop periods are those of the last two hops of long tight simulations
    (where the 10-s simulation's average is off by up to 3 %: an odd count of alternating
    hops in its second half)."""
    grid = StiffnessGrid(200, 300, 3)
    orbit = run_sweep(SweepProblem("o", stiffness_N_m=grid, damping_ratios=(0.1,),
                                   method="orbit"), model, workers=1)
    assert [p.method for p in orbit.points] == ["orbit (period 2)"] * 2 + ["orbit"]
    assert "1 period-1 orbits, 2 period-2 orbits, 0 points simulated" in orbit.report()
    for point in orbit.points:
        sim = simulate(model.with_spring(point.values[0], 0.1),
                       integration=Integration(rtol=1e-8, atol=1e-10))
        hops = 2 if "period 2" in point.method else 1
        assert point.height_m == pytest.approx(sim.apex_heights_m[-hops:].mean(), rel=1e-4)
        assert point.period_s == pytest.approx(np.diff(sim.apex_times_s[-hops - 1:]).mean(),
                                               rel=1e-4)
