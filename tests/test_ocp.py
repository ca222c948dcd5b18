"""The optimal hop (``leap_opt.optimal``), judged by oracles that do not share its formulation:
the full hybrid simulator (replay), the bang-bang orbit (a feasible input), CVODES against the
Rosenbrock intervals, and refinement."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import reference_scipy
from scipy.integrate import solve_ivp

from leap_opt.studies.codesign import DesignVariable
from leap_opt.control.controllers import VoltageProfile
from leap_opt.hoppers.leap.dynamics import physical_parameters
from leap_opt.hoppers.leap.hop_plan import PLAN
from leap_opt.hoppers.leap.model import load_model
from leap_opt.errors import InputError
from leap_opt.optimal import (Intervals, OptimalHopProblem, phase_interval,
                              load_optimal_hop_problem, optimal_hop)
from leap_opt.engines.integration import Integration
from leap_opt.analysis.simulation import solver_for_model, start_state

STIFFNESS, RATIO = 680.0, 0.1
#: A coarser grid than the default, for the tests that do not test the transcription itself
#: (limits, infeasibility): they stay fast on it
COARSE = Intervals(stance=95, flight_up=5)


@pytest.fixture(scope="module")
def model():
    return load_model().with_spring(STIFFNESS, RATIO)


@pytest.fixture(scope="module")
def problem():
    return load_optimal_hop_problem()[0]


@pytest.fixture(scope="module")
def highest(model, problem):
    return optimal_hop(model, problem)


def test_optimal_height_replays_in_the_simulator(highest):
    assert highest.status == "optimal", highest.message
    assert highest.replay.mode == "open loop"
    assert highest.replay.apex_heights_m.size == 10
    # "open loop" already means within the code's own 2 % acceptance; the replay is closer:
    # measured 0.09 % on the height and 1.1e-5 on the energy per hop (the same profile's energy)
    assert abs(highest.replay.height_m / highest.height_m - 1) < 2e-3
    assert highest.replay.energy_per_hop_J == pytest.approx(highest.energy_per_hop_J, rel=1e-4)


def test_the_hop_as_a_table_runs_apex_to_apex(highest):
    table = highest.to_pandas()
    # (a phase starts where the previous one's intervals end, to round-off)
    assert table["time_s"].iloc[0] == 0 and np.diff(table["time_s"]).min() > -1e-12

    assert table["time_s"].iloc[-1] == pytest.approx(highest.period_s)
    # a periodic hop: it starts and ends at the apex height, at rest
    assert table["foot_height_m"].iloc[[0, -1]].to_numpy() == pytest.approx(
        [highest.height_m] * 2, rel=1e-6)
    assert list(dict.fromkeys(table["phase"])) == ["flight_down", "stance", "flight_up",
                                                   "locked_ascent"]
    assert "OptimalHop(optimal, objective height" in repr(highest)
    assert len(repr(highest)) < 150 and len(repr(highest.controller())) < 150


def test_optimal_beats_the_bang_bang_orbit(highest, model):
    """IPOPT starts from the bang-bang orbit (a feasible input), so a solve that returned its
    start would reach its height exactly: the optimum must be 2 % higher (measured +2.8 %,
    replayed +2.9 %), after iterations, with a profile the bang-bang law (+-Vmax or 0) is
    not (measured: 78 of the 140 stance intervals inside +-0.95 Vmax)."""
    assert highest.bang_bang.stable
    assert highest.height_m >= 1.02 * highest.bang_bang.apex_height_m
    assert highest.replay.height_m >= 1.02 * highest.bang_bang.apex_height_m
    assert highest.solver["iterations"] > 0
    stance = next(p for p in highest.phases if p.name == "stance")
    inside = np.abs(stance.voltages_V) < 0.95 * model.coil.max_voltage_V
    assert np.count_nonzero(inside) >= 20


def test_profile_respects_the_voltage_bound_and_the_stroke(highest, model):
    vmax = model.coil.max_voltage_V
    for phase in highest.phases:
        assert np.all(np.abs(phase.voltages_V) <= vmax * (1 + 1e-6))
        assert np.all(phase.nodes[1] >= model.stroke.min_m - 1e-7)
        assert np.all(phase.nodes[1] <= model.stroke.max_m + 1e-7)
    stance = next(p for p in highest.phases if p.name == "stance")
    assert np.all(stance.nodes[1] - stance.nodes[0] >= -1e-7)  # the foot is in the ground
    durations = highest.durations_s
    assert highest.period_s == pytest.approx(sum(durations.values()), rel=1e-9)


def test_energy_optimal_hop_at_the_bang_bang_height(model, problem, highest):
    hop = optimal_hop(model, dataclasses.replace(problem, objective="energy"), replay_hops=3)
    orbit = hop.bang_bang
    assert hop.status == "optimal", hop.message
    assert hop.height_m >= orbit.apex_height_m * (1 - 1e-6)
    # the bang-bang input is feasible; the optimum saves 23 % of its energy (measured), 18 %
    # of the highest hop's: a solve that stayed at its start would save nothing
    assert hop.energy_per_hop_J <= 0.85 * orbit.electrical_energy_per_hop_J
    assert hop.energy_per_hop_J <= 0.9 * highest.energy_per_hop_J
    assert abs(hop.replay.height_m / hop.height_m - 1) < 5e-3  # measured 0.09 %


@pytest.mark.parametrize("flight_actuation", [False, True], ids=["stance only", "in flight too"])
def test_limits_hold(model, problem, flight_actuation):
    """Every limit holds; the RMS current over the whole period, whether the fall is in closed
    form or shot (a shot fall was once counted twice in the limit's period)."""
    limited = dataclasses.replace(problem, intervals=COARSE, flight_actuation=flight_actuation,
                                  limits=dataclasses.replace(problem.limits, peak_current_A=1.5,
                                                             rms_current_A=1.0,
                                                             slew_rate_V_s=20000.0))
    hop = optimal_hop(model, limited, replay_hops=0)
    assert hop.success, hop.message
    rms = math.sqrt(hop.copper_loss_per_hop_J / (model.coil.resistance_ohm * hop.period_s))
    assert rms <= 1.0 + 1e-6
    for phase in hop.phases:
        assert np.all(np.abs(phase.nodes[4]) <= 1.5 + 1e-6)
        if phase.name == "stance":
            slew = np.abs(np.diff(phase.voltages_V)) / phase.durations_s[1:]
            assert slew.max() <= 20000.0 * (1 + 1e-6)


def test_unreachable_height_is_infeasible(model, problem):
    hop = optimal_hop(model, dataclasses.replace(problem, objective="energy", intervals=COARSE,
                                                 required_height_m=0.5), replay_hops=0)
    assert hop.status == "infeasible"
    assert not hop.success
    assert hop.message == "no hop reaches 500.00 mm"


@pytest.mark.parametrize("x0", [[0.0635, 0.0635, -0.9, 0.0, 0.0, 0.0, 0.0],  # landing
                                [0.02, 0.0215, -0.5, -0.49, -1.8, 1.0, 1.0]])  # mid-stance
def test_rosenbrock_interval_converges_to_cvodes(model, x0):
    """One 5-ms stance interval at -Vmax: the Rosenbrock end state approaches CVODES's (tight
    tolerances) at least at first order in the step, down to sub-micrometre stroke errors."""
    p = physical_parameters(model)
    reference = np.array(phase_interval(model, "stance", "cvodes", 1)(x0, -22.2, 5e-3,
                                                                       p)).ravel()
    scale = np.array([1e-3, 1e-3, 1.0, 1.0, 1.0, 1.0, 1.0])  # mm, m/s, A, J
    errors = [np.abs((np.array(phase_interval(model, "stance", "rosenbrock", substeps)(
        x0, -22.2, 5e-3, p)).ravel() - reference) / scale).max() for substeps in (4, 16, 64)]
    assert errors[0] < 0.5
    assert errors[1] < errors[0] / 4 and errors[2] < errors[1] / 4
    assert errors[2] < 1e-2


@pytest.mark.parametrize("x0, bound", [
    ([0.0635, 0.0635, -0.9, 0.0, 0.0, 0.0, 0.0], 4e-3),  # landing
    ([0.02, 0.0215, -0.5, -0.49, -1.8, 1.0, 1.0], 4e-5)])  # mid-stance
def test_interval_energies_agree_with_their_integrands(model, x0, bound):
    """One 5-ms stance interval at -Vmax: the electrical energy and the copper loss (which the
    interval takes from the circuit's balance) against ``V I`` and ``R I^2`` integrated directly
    beside the independent right-hand side of tests/reference_scipy.py (Radau, tight). Measured
    at 4 substeps: 2.7e-3 and 1.1e-3 J landing, 1.7e-5 and 2.8e-5 J mid-stance (the trapezoidal
    rule beside the steps: 2.7e-2 and 3.7e-3 J)."""
    volts = -model.coil.max_voltage_V
    parameters = reference_scipy._parameters(model)
    rhs = reference_scipy._rhs(parameters, {"ground": True, "max_stop": False,
                                            "min_stop": False}, volts)

    def with_energies(t, y):
        return [*rhs(t, y[:5]), volts * y[4], parameters["R"] * y[4] ** 2]

    exact = solve_ivp(with_energies, (0.0, 5e-3), x0, method="Radau", rtol=1e-11,
                      atol=1e-13).y[5:, -1]
    p = physical_parameters(model)
    errors = {(integrator, substeps): np.abs(np.array(phase_interval(
        model, "stance", integrator, substeps)(x0, volts, 5e-3, p)).ravel()[5:] - exact).max()
        for integrator, substeps in (("rosenbrock", 4), ("rosenbrock", 16), ("cvodes", 1))}
    assert errors["rosenbrock", 4] < bound
    assert errors["rosenbrock", 16] < errors["rosenbrock", 4] / 2
    assert errors["cvodes", 1] < 1e-6


def test_voltage_profile_switches_on_the_clock(model):
    """A profile's switches land exactly at touchdown + the interval lengths."""
    profile = VoltageProfile.from_arrays([[math.inf], [0.03, 0.05, math.inf], [math.inf]],
                                         [[0.0], [-10.0, 10.0, 0.0], [0.0]])
    solver = solver_for_model(model, profile, Integration(rtol=1e-6, atol=1e-8))
    x = start_state(model)
    x[:2] = model.stroke.max_m + 0.03, model.stroke.max_m
    run = solver.run(model, profile, solver.initial_state(model, profile, x), 0.4)
    touchdown = next(e.time_s for e in run.events if e.kind == "touchdown")
    switches = [(e.time_s, e.value) for e in run.events if e.kind == "voltage_switch"]
    assert switches[:3] == [(touchdown, -10.0), (pytest.approx(touchdown + 0.03, abs=1e-12), 10.0),
                            (pytest.approx(touchdown + 0.08, abs=1e-12), 0.0)]


@pytest.mark.slow
def test_refinement_changes_the_height_little(model, problem, highest):
    """Twice the intervals: the height within the issue's 0.1 % (measured 2e-5; the energy of
    that equally high profile is 2.5 % lower, which the height objective does not price)."""
    finer = optimal_hop(model, dataclasses.replace(problem, intervals=problem.intervals.scaled(2)),
                        replay_hops=0)
    assert finer.success, finer.message
    assert abs(finer.height_m / highest.height_m - 1) < 1e-3


@pytest.mark.slow
def test_flight_actuation_adds_at_least_nothing(model, problem, highest):
    # the stance-only optimum is feasible with flight actuation (0 V in flight)
    hop = optimal_hop(model, dataclasses.replace(problem, flight_actuation=True), replay_hops=3)
    assert hop.success, hop.message
    assert hop.height_m >= highest.height_m * (1 - 1e-6)  # measured +0.012 %
    assert abs(hop.replay.height_m / hop.height_m - 1) < 1.5e-2  # measured 0.45 %


@pytest.mark.slow
def test_joint_design_is_at_least_the_fixed_design(model, problem, highest):
    # the fixed stiffness is inside the bounds, so the joint optimum is at least as high; it
    # moves the spring (measured: 680 to 713 N/m) and gains (measured +5.6 %), which a solve
    # that kept the spring could not
    design = [DesignVariable(path="spring.stiffness_N_m", min=300.0, max=2000.0, tolerance=1.0)]
    hop = optimal_hop(model, problem, design=design, replay_hops=3)
    assert hop.success, hop.message
    k = hop.design["spring.stiffness_N_m"]
    assert 300.0 <= k <= 2000.0 and abs(k - STIFFNESS) > 10.0
    assert hop.height_m >= 1.04 * highest.height_m
    assert abs(hop.replay.height_m / hop.height_m - 1) < 1e-3  # measured 0.004 %


def test_design_of_a_field_without_effect_is_refused(model, problem):
    design = [DesignVariable(path="controller.flight_threshold_m", min=0.05, max=0.06,
                             tolerance=1e-4)]
    with pytest.raises(InputError) as error:
        optimal_hop(model, problem, design=design)
    assert (error.value.source, error.value.field) == ("<design>", "design[0].path")
    assert error.value.message == (
        "controller.flight_threshold_m cannot be designed with the optimal controller (choose "
        f"from {', '.join(PLAN.designable)})")


def test_problem_defaults_are_the_shipped_file():
    shipped, _ = load_optimal_hop_problem()
    defaults = OptimalHopProblem(name=shipped.name, model=shipped.model)
    assert shipped == defaults


def test_warm_start_from_a_neighbouring_solution(model, problem, highest):
    stiffer = model.with_spring(STIFFNESS + 10.0, RATIO)
    warm = optimal_hop(stiffer, problem, replay_hops=0, start=highest)
    cold = optimal_hop(stiffer, problem, replay_hops=0)
    assert warm.status == cold.status == "optimal"
    assert warm.height_m == pytest.approx(cold.height_m, rel=1e-5)
    assert warm.solver["iterations"] < cold.solver["iterations"]
    other_shape = dataclasses.replace(problem, intervals=problem.intervals.scaled(2))
    with pytest.raises(ValueError, match="another shape"):
        optimal_hop(model, other_shape, replay_hops=0, start=highest)


def test_coarse_grid_with_one_free_leg_interval(model, problem):
    coarse = dataclasses.replace(problem, intervals=Intervals(stance=30, flight_up=1))
    hop = optimal_hop(model, coarse, replay_hops=0)
    assert hop.success, hop.message
    assert [p.durations_s.size for p in hop.phases] == [30, 1]
