"""The optimal profile's tracker on the board's readings (``leap_opt.control.sampled_tracking``):
its nominal readings against the stance integrated in plain scipy, its stroke window against
the readings it saw, and the board's tracker in the simulator against the board's replay, on
the nominal model and on two it was not designed for."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from leap_opt import Integration, load_model, simulate
from leap_opt.control.sampled_tracking import sampled_tracker
from leap_opt.control.sensors import Sensors
from leap_opt.studies.comparison.problem import mismatch_cases
from reference_scipy import _parameters, _rhs

PRECISE = Integration(rtol=1e-6, atol=1e-8)  # the replays' own tolerances


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def tracker(model, comparison_hop):
    """The comparison's board tracker on the paper's encoders."""
    return sampled_tracker(model, comparison_hop, 1000.0, Sensors())


def test_the_nominal_readings_are_the_stance_integrated_in_plain_scipy(model, comparison_hop,
                                                                        tracker):
    """The nominal stroke at each sample of the stance and its change over the window, against
    the reference model (plain ``solve_ivp``, Radau at rtol 1e-10) played the same voltages
    from the optimal touchdown (the flights' until the first sample, half a period in, then
    the table a sample each): within 0.02 counts (measured 0.003; with the optimiser's four
    steps a sample instead of 64, 0.58), the change's over the window from the stop's count
    before the touchdown (the leg rests there, read at one count). Past the stance the gains
    are zero."""
    law = tracker.board_law
    stance = next(p for p in comparison_hop.phases if p.name == "stance")
    p = _parameters(model)
    ground = {"ground": True, "max_stop": False, "min_stop": False}
    period, step = law.period_s, law.sensors.stroke_resolution_m
    steps = int(np.count_nonzero(law.change_gains_V))
    assert (steps - 0.5) * period < stance.durations_s.sum() <= (steps + 0.5) * period

    def played(x, volts, duration):
        return solve_ivp(_rhs(p, ground, volts), (0.0, duration), x, method="Radau",
                         rtol=1e-10, atol=1e-13).y[:, -1]

    x = played(stance.nodes[:, 0], law.flight_volts_V, 0.5 * period)
    strokes = [x[1]]
    for volts in law.stance_volts_V[:steps - 1]:
        x = played(x, volts, period)
        strokes.append(x[1])
    counts = np.array(strokes) / step
    np.testing.assert_allclose(law.nominal_counts[:steps], counts, rtol=0, atol=0.02)
    window = law.rate_samples
    resting = np.floor(stance.nodes[1, 0] / step) + 0.5  # the stop's count, at its middle
    before = np.concatenate([np.full(window, resting), counts])
    np.testing.assert_allclose(law.nominal_change[:steps], before[window:] - before[:steps],
                               rtol=0, atol=0.04)
    assert not any(law.stroke_gains_V[steps:]) and not any(law.change_gains_V[steps:])


def test_the_window_takes_the_change_over_its_samples_from_the_first_reading(tracker):
    """Readings that grow quadratically: the stance's correction is the table's entry less
    the gains times the deviations of the stroke and of its change over the last
    ``rate_samples`` readings (0 at the first reading after reset, the window filled with
    it), the rail read on the ground all along."""
    law = tracker.board_law
    window = law.rate_samples
    strokes = [1000 + n * n for n in range(12)]
    rail = 100  # the foot 2.7 mm deep at the first reading (788 against 4724 counts a metre)
    state = law.reset()
    for n, stroke in enumerate(strokes):
        volts, state = law.step(state, stroke, 0, rail)
        change = stroke - strokes[max(n - window, 0)]
        expected = (law.stance_volts_V[n]
                    - law.stroke_gains_V[n] * (stroke + 0.5 - law.nominal_counts[n])
                    - law.change_gains_V[n] * (change - law.nominal_change[n]))
        vmax = law.model.coil.max_voltage_V
        assert state[1] == n
        assert volts == pytest.approx(min(max(expected, -vmax), vmax), abs=1e-12)


def test_the_folded_tables_are_the_law(tracker):
    """The affine form the C export computes gives the law's voltage on any readings."""
    law = tracker.board_law
    offsets, stroke_gains, change_gains = law.folded_tables()
    vmax = law.model.coil.max_voltage_V
    rng = np.random.default_rng(0)
    for sample, stroke, change in zip(rng.integers(0, len(offsets), 200),
                                      rng.integers(-100, 1400, 200), rng.integers(-200, 200, 200)):
        unclipped = offsets[sample] - stroke_gains[sample] * stroke - change_gains[sample] * change
        assert law.stance_voltage(sample, stroke, change) == pytest.approx(
            min(max(unclipped, -vmax), vmax), abs=1e-9)


def test_the_board_tracker_holds_the_hop_where_the_board_replay_does_not(model, comparison_hop,
                                                                         tracker):
    """On the paper's encoders at 1 kHz: the nominal steady height within 1 % of the board
    replay's (measured 41.75 against 41.85 mm; with the rate over one sample 40.54); with the
    damping 20 % low or Kf 20 % high (the comparison's cases), where the replay hops 10.6 and
    9.3 mm higher than on the nominal model, the tracker stays within a quarter of that
    (measured +1.1 and +0.4 mm)."""
    law = tracker.board_law
    zero = (0.0,) * len(law.stance_volts_V)
    replay = dataclasses.replace(tracker, board_law=dataclasses.replace(
        law, stroke_gains_V=zero, change_gains_V=zero))
    mismatched = mismatch_cases(model, 0.2)  # the comparison's
    models = {"nominal": model, **{case: mismatched[case] for case in ("b-20%", "Kf+20%")}}
    heights = {(name, which): simulate(case, loop, duration=5.0,
                                       integration=PRECISE).steady_state_height_m
               for name, case in models.items()
               for which, loop in (("tracker", tracker), ("replay", replay))}
    assert heights["nominal", "tracker"] == pytest.approx(heights["nominal", "replay"],
                                                          rel=0.01)
    for case in ("b-20%", "Kf+20%"):
        drift = {which: heights[case, which] - heights["nominal", which]
                 for which in ("tracker", "replay")}
        assert drift["replay"] > 0.005
        assert abs(drift["tracker"]) < 0.25 * drift["replay"], (case, drift)


def test_a_tracker_of_a_failed_hop_is_refused(model, comparison_hop):
    from leap_opt.status import Status
    failed = dataclasses.replace(comparison_hop, status=Status.INFEASIBLE)
    with pytest.raises(ValueError, match="did not succeed"):
        sampled_tracker(model, failed, 1000.0, Sensors())
