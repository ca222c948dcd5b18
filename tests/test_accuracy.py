"""The defaults' accuracy, the cheap part of ``benchmarks/bench_accuracy.py``: headline numbers
at the default tolerances against a tight reference run (rtol 1e-9, atol 1e-11), on both
engines, and the sampled loops' mean over sample phases."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import require_compiled_engine

from leap_opt import Integration, load_model, simulate
from leap_opt.studies.comparison import (RunMetrics, compare_controllers, load_comparison_problem,
                                         phase_mean, sample_phases, simulation_count)
from leap_opt.engines.integration import PRECISE_TOLERANCES, SIMULATION_TOLERANCES
from leap_opt.control.servo import SampledLoop, Sensors

TIGHT = {"rtol": 1e-9, "atol": 1e-11}


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.mark.slow
def test_steady_height_and_energy_within_0_1_percent_at_the_defaults(model, engine):
    """The default model's steady height and energy per hop within 0.1 % of a tight run on each
    engine (the CasADi engine at its asked tolerances alone: 0.09-0.15 % off)."""
    default = simulate(model, integration=Integration(engine=engine))
    tight = simulate(model, integration=Integration(engine=engine, **TIGHT))
    assert default.steady_state_height_m == pytest.approx(tight.steady_state_height_m, rel=1e-3)
    assert default.steady_energy_per_hop_J == pytest.approx(tight.steady_energy_per_hop_J,
                                                            rel=1e-3)


def test_a_sampled_loop_holding_its_voltage_keeps_the_defaults_accuracy(model):
    """At 1 kHz with exact sensors the compiled engine restarted CVODES every sample: 1.8 %
    low at the defaults. A sample that changes nothing now continues the integrator. (One
    apex may still differ by 1 %: a sampled decision moves by a whole sample when the state
    moves by little; the steady mean does not.)"""
    require_compiled_engine()
    loop = SampledLoop(model, 1000.0, Sensors.perfect())
    default = simulate(model, loop, duration=5.0, integration=Integration(engine="compiled"))
    tight = simulate(model, loop, duration=5.0,
                     integration=Integration(engine="compiled", **TIGHT))
    assert default.steady_state_height_m == pytest.approx(tight.steady_state_height_m, rel=1e-3)
    continuous = simulate(model, duration=5.0, integration=Integration(engine="compiled"))
    # a step ends at every sample, but no sample starts the integrator again (measured 10,304
    # steps against 7,013 for the continuous law, 1.47 times; 3.6 times when every sample did)
    assert default.solver.steps < 2 * continuous.solver.steps


def test_the_casadi_engine_goes_on_through_the_samples_that_hold_the_mode(model):
    """The CasADi engine integrates a window through the sample instants (they are its points)
    and starts its integrator again only where a sample changed the voltage, as the compiled
    engine's driver does: 1 s of the 1-kHz loop with exact sensors in 217 calls (1,071 when
    every sample ended a call), every sample instant taken (the run's end, 5 ms after a
    window's, cuts its last window short of whole periods), its first two apexes 0.045 % and
    0.10 % below the tight run's (0.07 % and 0.17 % when every sample restarted the
    integrator)."""
    loop = SampledLoop(model, 1000.0, Sensors.perfect())
    default = simulate(model, loop, duration=1.005, integration=Integration(engine="casadi"))
    tight = simulate(model, loop, duration=1.005,
                     integration=Integration(engine="casadi", **TIGHT))
    assert default.solver.integrator_calls < 1000 / 3
    # every sample instant taken, at its time, the last at the run's end
    branches = default.branches
    assert [branch[0] for _, branch in branches] == list(range(-1, 1006))
    np.testing.assert_allclose([t for t, _ in branches[1:]], np.arange(1006) * 1e-3,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(default.apex_heights_m[:2], tight.apex_heights_m[:2],
                               rtol=1.5e-3)


def test_a_phase_shifts_every_sample_and_is_checked(model):
    loop = SampledLoop(model, 1000.0, Sensors.perfect(), phase_s=4e-4)
    result = simulate(model, loop, duration=0.5)
    switches = np.array([e.time_s for e in result.events if e.kind == "voltage_switch"])
    assert switches.size and np.allclose((switches - 4e-4) * 1000,
                                         np.round((switches - 4e-4) * 1000), atol=1e-6)
    with pytest.raises(ValueError, match="phase_s"):
        SampledLoop(model, 1000.0, phase_s=1e-3)
    shifted = sample_phases(loop, 4)
    assert [c.phase_s for c in shifted[1:]] == pytest.approx([2.5e-4, 5e-4, 7.5e-4])
    assert sample_phases(loop, 1) == [loop]


def test_phase_mean_averages_and_keeps_the_range():
    apexes = np.array([0.1, 0.2])
    runs = [RunMetrics(h, 0.3, e, 5.0, 0.9, 2.2, 1.2, np.nan, apexes, apexes)
            for h, e in ((0.037, 6.0), (0.038, 5.8), (0.036, 5.9))]
    mean = phase_mean(runs)
    assert mean.height_m == pytest.approx(0.037) and mean.energy_per_hop_J == pytest.approx(5.9)
    assert (mean.height_min_m, mean.height_max_m, mean.phases) == (0.036, 0.038, 3)
    assert (runs[0].height_min_m, runs[0].height_max_m, runs[0].phases) == (0.037, 0.037, 1)


def test_the_comparison_reports_a_sampled_loop_over_its_phases(model):
    require_compiled_engine()
    problem, path = load_comparison_problem()
    problem = dataclasses.replace(problem, controllers=("bang-bang", "sampled-bang-bang"),
                                  duration_s=2.0, sample_phases=3)
    finished: list[int] = []
    comparison = compare_controllers(problem, model, problem_path=path, workers=2,
                                     progress=finished.append)
    assert sum(finished) == simulation_count(problem) == 2 * 8 + 2  # the progress bar's total
    continuous, sampled = (row.nominal for row in comparison.rows)
    assert continuous.phases == 1 and sampled.phases == 3
    assert sampled.height_min_m <= sampled.height_m <= sampled.height_max_m
    assert sampled.height_m == pytest.approx(np.mean(sampled.phase_heights_m))
    columns = comparison.controller_columns()
    assert columns["height_min_m"][1] == sampled.height_min_m
    assert "sample phases" in comparison.report()
    # the shipped problem leaves the tolerances to each controller: the registry's
    assert [row.tolerances for row in comparison.rows] == [SIMULATION_TOLERANCES,
                                                           PRECISE_TOLERANCES]
    assert comparison.summary()["controllers"][1]["tolerances"] == list(PRECISE_TOLERANCES)
