"""The steady hop read from apexes (leap_opt.analysis.steady): ground bounces are no hops, and
steady values average whole periods; one definition for simulations, sweeps and orbits."""

from __future__ import annotations

import numpy as np
import pytest

from leap_opt import Integration, load_model, simulate
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.analysis.orbit import periodic_orbit
from leap_opt.analysis.steady import hop_period, steady_hops, whole_periods
from leap_opt.core.hopper import MIN_HOP_CLEARANCE_M
from leap_opt.studies.sweep import Axis, SweepProblem, run_sweep
from conftest import MODELS


def _alternating(count: int, high: float, low: float, noise: float = 0.0):
    """``count`` apexes one every 0.2 s from t = 0.1 s, alternating ``high`` and ``low`` [m],
    with seeded noise."""
    heights = np.where(np.arange(count) % 2 == 0, high, low)
    heights = heights + noise * np.random.default_rng(0).standard_normal(count)
    return 0.1 + 0.2 * np.arange(count), heights


def test_an_odd_count_of_alternating_hops_is_averaged_over_whole_periods():
    """Constructed apexes alternating 20 and 2 mm (0.1 mm noise), 25 in the second half of a
    10-s run (an odd count): the steady mean is that of an even number of them, 11 mm to the
    noise, where all 25 would weigh the low hop more (10.64 mm)."""
    times, heights = _alternating(50, 0.020, 0.002, noise=1e-4)
    late, period = steady_hops(times, heights, 10.0, MIN_HOP_CLEARANCE_M)
    assert late.size == 25 and period == 2
    taken = whole_periods(late, period)
    assert taken.size == 24 and taken[-1] == late[-1]
    assert heights[taken].mean() == pytest.approx(0.011, abs=1e-4)
    assert heights[late].mean() == pytest.approx(0.011 - 0.009 / 25, abs=1e-4)  # 13 low
    # intervals: an even number of them (an odd count of apexes), ending at the last hop
    spans = whole_periods(late, period, intervals=True)
    assert spans.size == 25 and (spans.size - 1) % 2 == 0


def test_hops_that_do_not_alternate_are_of_period_one():
    """A monotone settling is of period 1; settled hops with noise may come out either way,
    and then no more than one apex is dropped (the mean is the settled hop's either way)."""
    assert hop_period(0.015 - 0.005 * 0.8 ** np.arange(30)) == 1
    noisy = 0.015 + 1e-6 * np.random.default_rng(1).standard_normal(30)
    taken = whole_periods(np.arange(30), hop_period(noisy))
    assert taken.size >= 29 and taken[-1] == 29
    assert hop_period(noisy[:2]) == 1  # too few to see an alternation


def test_bounces_are_not_hops_and_not_averaged():
    """Apexes alternating 14.8 mm and 0.005 mm: the low ones are ground bounces (below the
    0.25-mm default); the steady hops are the high ones alone, of period 1."""
    times, heights = _alternating(50, 0.0148, 5e-6)
    late, period = steady_hops(times, heights, 10.0, MIN_HOP_CLEARANCE_M)
    assert period == 1 and np.all(heights[late] == 0.0148) and late.size == 12
    late0, period0 = steady_hops(times, heights, 10.0, 0.0)  # every lift-off a hop
    assert period0 == 2 and late0.size == 25


@pytest.fixture(scope="module")
def constant_kf_300():
    """Constant-Kf model, 300 N/m, 10 % damping: its apexes alternate a hop and a bounce."""
    return load_model(MODELS / "leap_table1_constant_kf.yaml").with_spring(300.0, 0.10)


def test_a_ground_bounce_is_counted_as_such_not_as_a_hop(constant_kf_300):
    """The constant-Kf 300 N/m, 10 % point alternates a 14.8-mm hop and a 0.005-mm bounce:
    with the default clearance the steady height is the hop's (the mean of the apexes that
    clear 0.25 mm), the bounces are counted apart and the report says so; with a clearance of
    0 every lift-off counts again, and the mean halves."""
    run = simulate(constant_kf_300)
    late = run.apex_heights_m[run.apex_times_s > 5.0]
    high, low = late[late > MIN_HOP_CLEARANCE_M], late[late <= MIN_HOP_CLEARANCE_M]
    assert high.size and low.size and low.max() < 1e-5 and high.min() > 0.014
    assert abs(high.size - low.size) <= 1
    assert run.steady_state_height_m == pytest.approx(high.mean(), rel=1e-12)
    assert run.hops == int((run.apex_heights_m >= MIN_HOP_CLEARANCE_M).sum())
    assert run.bounces == run.apex_heights_m.size - run.hops > 0
    assert f"hops {run.hops} and {run.bounces} ground bounces (apex < 0.25 mm)" in run.report()
    assert run.summary()["bounces"] == run.bounces
    every = simulate(with_fields(constant_kf_300, {"min_hop_clearance_m": 0.0}))
    assert every.hops == run.apex_heights_m.size and every.bounces == 0
    assert every.steady_state_height_m == pytest.approx(run.steady_state_height_m / 2, rel=0.01)
    # the period is hop to hop, over the bounce between them
    assert run.steady_period_s == pytest.approx(2 * every.steady_period_s, rel=1e-3)


@pytest.mark.parametrize("k", [254.0, 362.0])
def test_a_period_two_points_simulated_height_is_its_orbits(k):
    """Default model, no damping: the hopper alternates two hops (period 2). The 10-s sweep's
    height averages whole periods, so it is the period-2 orbit's mean (measured 0.01 and
    0.02 % apart on the compiled engine; an odd count of alternating hops is off by up to 3.3 %),
    and so is a tight 40-s simulation's."""
    model = load_model()
    axes = (Axis("spring.stiffness_N_m", values=(k,)),)
    (simulated,) = run_sweep(SweepProblem("p2", axes=axes), model.with_spring(k, 0.0),
                             workers=1).points
    (solved,) = run_sweep(SweepProblem("p2", axes=axes, method="orbit"),
                          model.with_spring(k, 0.0), workers=1).points
    assert solved.method == "orbit (period 2)"
    # measured: heights 1.1e-4 and 1.6e-4 apart on the compiled engine, 9.0e-4 and 5.2e-4 on
    # the CasADi one; periods within 4.8e-5 on both
    assert simulated.height_m == pytest.approx(solved.height_m, rel=2e-3)
    assert simulated.period_s == pytest.approx(solved.period_s, rel=2e-4)
    tight = simulate(model.with_spring(k, 0.0), duration=40.0,
                     integration=Integration(rtol=1e-8, atol=1e-10))
    assert tight.steady_state_height_m == pytest.approx(solved.height_m, abs=1e-6)


def test_fig4_where_the_low_hop_is_a_ground_bounce():
    """What the 0.25-mm default changes in Fig. 4: at 380 N/m without damping the hopper
    alternates a 30.6-mm hop and a 0.12-mm bounce, so the point's height is the hop's, twice
    the mean of both (15.4 mm; 15.9 mm over an odd count of them), and
    the period-2 orbit, whose low apex is that bounce, says the same. (So do 308 N/m at 5 %
    and 272 N/m at 10 %; the best springs and heights are unchanged.)"""
    design = load_model().with_spring(380.0, 0.0)
    run = simulate(design)
    late = run.apex_heights_m[run.apex_times_s > 5.0]
    assert late.min() < MIN_HOP_CLEARANCE_M < 0.025 < late.max()
    assert run.steady_state_height_m == pytest.approx(late[late > 0.025].mean(), rel=1e-12)
    assert abs(run.hops - run.bounces) <= 1
    every = simulate(with_fields(design, {"min_hop_clearance_m": 0.0}))
    assert every.steady_state_height_m == pytest.approx((late.max() + late.min()) / 2,
                                                        rel=1e-4)
    orbit = periodic_orbit(design, periods=(1, 2), gradient_fields=())
    assert orbit.stable and orbit.hops == 2 and orbit.bounces == 1
    # measured: heights 1.3e-4 apart (compiled engine) and 5.5e-4 (CasADi), periods 3.5e-5
    assert orbit.apex_height_m == pytest.approx(run.steady_state_height_m, rel=2e-3)
    assert orbit.period_s == pytest.approx(run.steady_period_s, rel=2e-4)  # hop to hop
