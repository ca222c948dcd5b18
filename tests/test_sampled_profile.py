"""The optimal profile on the board's readings (``leap_opt.control.sampled_profile``): its table
against a plain average of the profile, the foot's integer decision against exact arithmetic,
and the board's replay in the simulator against the continuous replay."""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest

from leap_opt import Integration, load_model, simulate
from leap_opt.control.controllers import VoltageProfile
from leap_opt.control.sampled_profile import sampled_profile, stance_table
from leap_opt.control.sensors import Sensors

PRECISE = Integration(rtol=1e-6, atol=1e-8)  # the replays' own tolerances


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_the_table_is_the_profile_averaged_over_each_sample_half_a_period_late(optimal_replay):
    """Entry j against the profile sampled every 0.1 us over [j + 1/2, j + 3/2] ms after the
    touchdown (its last voltage held past the stance): within that sampling's own error (a
    voltage step placed to 0.1 us: its size times 1e-4 a step); its last entry is the
    first that lies wholly past the stance, and its entries sum to the profile's integral."""
    period = 1e-3
    table = stance_table(optimal_replay, period, 22.2)
    durations = np.array(optimal_replay.durations_s[1])
    volts = np.array(optimal_replay.voltages_V[1])
    ends = np.cumsum(durations)
    assert (len(table) - 1.5) * period < ends[-1] <= (len(table) - 0.5) * period
    step = 1e-7
    fine = (np.arange(len(table) * round(period / step)) + 0.5) * step + 0.5 * period
    plain = volts[np.minimum(np.searchsorted(ends, fine), volts.size - 1)]
    # the plain average's own error: each voltage step inside an entry, placed to a sample
    starts = (np.arange(len(table)) + 0.5) * period
    jumps = np.abs(np.diff(volts))
    inside = (ends[None, :-1] > starts[:, None]) & (ends[None, :-1] < starts[:, None] + period)
    own = inside @ jumps * step / period
    assert np.all(np.abs(table - plain.reshape(len(table), -1).mean(axis=1)) <= own + 1e-9)
    # the integral from half a period after the touchdown, the last voltage held beyond
    head = np.clip(0.5 * period - (ends - durations), 0.0, durations) @ volts
    beyond = (len(table) + 0.5) * period - ends[-1]
    assert table.sum() * period == pytest.approx(
        float(durations @ volts - head + beyond * volts[-1]), abs=1e-9)


def test_the_foot_is_decided_in_integers_as_in_exact_metres(model, optimal_replay):
    """``foot_above`` on the two counters is the sign of the foot's height they stand for
    (each count at its middle, less the lift-off's counts), by exact rational arithmetic,
    over a grid of counts around the ground."""
    law = sampled_profile(optimal_replay, model, 1000.0, Sensors()).board_law
    rail, leg = law.counts_per_m
    for top in range(-40, 400, 7):
        for stroke in range(6 * top - 30, 6 * top + 30):
            for counts in (0, law.lift_counts):
                exact = (Fraction(2 * top + 1, 2 * rail) - Fraction(counts, rail)
                         - Fraction(2 * stroke + 1, 2 * leg))
                assert np.sign(law.foot_above(top, stroke, counts)) == np.sign(exact)


def test_the_board_replay_hops_as_the_continuous_one_and_sees_every_touchdown(model,
                                                                             optimal_replay):
    """On the paper's encoders at 1 kHz: the steady height within 2 % of the continuous
    replay's (measured 41.86 against 42.28 mm, 1.0 % lower: the voltage held a sample, the
    touchdown read up to a sample late); the stance starts within two samples after each
    touchdown (measured 0.10 to 1.01 ms) and ends within five of each lift-off (measured 3.1
    to 4.1 ms: the foot climbs the hysteresis's 2 rail counts; with 1 count or 4 the height
    is the same within 0.01 %)."""
    loop = sampled_profile(optimal_replay, model, 1000.0, Sensors())
    states = []

    @dataclasses.dataclass
    class Watch:  # the law, its stance flag recorded a sample at a time
        def reset(self):
            return loop.board_law.reset()

        def step(self, state, counts, code, rail):
            volts, state = loop.board_law.step(state, counts, code, rail)
            states.append(state[1] is not None)
            return volts, state

    board = simulate(model, dataclasses.replace(loop, board_law=Watch()), duration=5.0,
                     integration=PRECISE)
    continuous = simulate(model, optimal_replay, duration=5.0, integration=PRECISE)
    assert board.steady_state_height_m == pytest.approx(continuous.steady_state_height_m,
                                                        rel=0.02)
    stance = np.array(states)
    starts = np.flatnonzero(stance[1:] & ~stance[:-1]) + 1  # the samples (1 ms apart)
    ends = np.flatnonzero(~stance[1:] & stance[:-1]) + 1
    touchdowns = np.array([e.time_s for e in board.events if e.kind == "touchdown"])
    lift_offs = np.array([e.time_s for e in board.events if e.kind == "lift-off"])
    assert len(starts) == len(touchdowns) >= 10 and len(ends) == len(lift_offs)
    period = loop.period_s
    read, lifted = starts * period - touchdowns, ends * period - lift_offs
    assert np.all((read > 0) & (read <= 2 * period))
    assert np.all((lifted > 0) & (lifted <= 5 * period))


def test_a_profile_whose_flights_differ_is_refused(model):
    profile = VoltageProfile(((1.0,), (0.1,), (1.0,)), ((0.0,), (10.0,), (-1.0,)))
    with pytest.raises(ValueError, match="flights play 2 voltages; the board form plays one"):
        sampled_profile(profile, model, 1000.0, Sensors())
