"""The board tracker's design choices measured (``sampled-optimal-tracking``,
``leap_opt/control/sampled_tracking.py``; docs/design.md has the table): a benchmark, not a test.

Usage::

    python benchmarks/bench_board_tracker.py

On the default model and the shipped comparison's optimal hop, it prints:

* the nominal stance's strokes against the reference model (``tests/reference_scipy.py``,
  plain ``solve_ivp``, Radau at rtol 1e-10) played the same voltages, for 4, 16 and 64 ROS2
  steps a sample (the largest difference, in counts);
* the steady height [mm] of 5-s runs on the paper's encoders (one sample phase, rtol 1e-6,
  atol 1e-8) on the nominal model and on the comparison's six mismatched ones, and the six's
  mean distance from the optimal hop's height, for the stroke's rate read over 1, 2, 3, 4
  and 8 samples, for 4 and 1 on encoders a thousand times finer, for the board replay (no
  correction), for a steady-state Kalman filter of the stroke's deviation (alpha-beta, the
  alternative considered, at three tracking indices) and for the continuous tracker on the
  exact state.

About a minute with the compiled engine (one process).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from leap_opt import Integration, load_model, simulate
from leap_opt.control.registry import DesignContext
from leap_opt.control.sampled_tracking import SampledTrackingLaw, sampled_tracker
from leap_opt.control.servo import BoardLoop
from leap_opt.control.tracking import design_profile_tracker
from leap_opt.engines.integration import PRECISE_TOLERANCES
from leap_opt.studies.comparison import load_comparison_problem
from leap_opt.studies.comparison.metrics import run_metrics
from leap_opt.studies.comparison.problem import mismatch_cases

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from reference_scipy import _parameters, _rhs  # noqa: E402  (the tests' independent model)


@dataclasses.dataclass(frozen=True)
class AlphaBetaLaw(SampledTrackingLaw):
    """The alternative to the window: the stroke's deviation from the nominal and its rate
    estimated by a steady-state Kalman filter of a constant-rate motion (gains ``alpha``,
    ``beta``), the one-sample law's gains on them. Not shipped: recursive, so its fixed-point
    error would accumulate."""

    alpha: float = 0.5
    beta: float = 0.1

    def reset(self):
        return (None, None, 0.0, 0.0)

    def step(self, state, encoder_counts, adc_code, rail_counts=0):
        previous, sample, deviation, rate = state
        stroke, moved = self.stroke_reading(previous, encoder_counts)
        before = sample
        sample = self.stance_sample(sample, self.rail_reading(rail_counts), stroke)
        if sample is None:
            return self.flight_volts_V, (self.kept_counter(encoder_counts), None, 0.0, 0.0)
        measured = stroke + 0.5 - self.nominal_counts[sample]
        if before is None:  # the touchdown: the filter starts from this sample's readings
            deviation, rate = measured, moved - self.nominal_change[sample]
        else:
            predicted = deviation + rate
            deviation = predicted + self.alpha * (measured - predicted)
            rate = rate + self.beta * (measured - predicted)
        vmax = self.model.coil.max_voltage_V
        volts = (self.stance_volts_V[sample] - self.stroke_gains_V[sample] * deviation
                 - self.change_gains_V[sample] * rate)
        return (min(max(volts, -vmax), vmax),
                (self.kept_counter(encoder_counts), sample, deviation, rate))


def alpha_beta(index: float) -> tuple[float, float]:
    """The steady-state alpha-beta gains of the tracking index ``index`` (process noise over
    measurement noise, times the period squared)."""
    r = (4 + index - math.sqrt(8 * index + index**2)) / 4
    alpha = 1 - r * r
    return alpha, 2 * (2 - alpha) - 4 * math.sqrt(1 - alpha)


def nominal_error(model, hop, sensors, substeps: int) -> float:
    """The largest difference of the nominal's strokes from the reference model's [counts]."""
    law = sampled_tracker(model, hop, 1000.0, sensors, nominal_substeps=substeps).board_law
    stance = next(p for p in hop.phases if p.name == "stance")
    p, ground = _parameters(model), {"ground": True, "max_stop": False, "min_stop": False}
    steps = int(np.count_nonzero(law.change_gains_V))

    def played(x, volts, duration):
        return solve_ivp(_rhs(p, ground, volts), (0.0, duration), x, method="Radau",
                         rtol=1e-10, atol=1e-13).y[:, -1]

    x = played(stance.nodes[:, 0], law.flight_volts_V, 0.5 * law.period_s)
    strokes = [x[1]]
    for volts in law.stance_volts_V[:steps - 1]:
        x = played(x, volts, law.period_s)
        strokes.append(x[1])
    counts = np.array(strokes) / sensors.stroke_resolution_m
    return float(np.abs(counts - np.array(law.nominal_counts[:steps])).max())


def main() -> None:
    model = load_model()
    problem, path = load_comparison_problem()
    hop = DesignContext(problem, path, model).optimal_hop()
    sensors = problem.sensors.sensors()
    for substeps in (4, 16, 64):
        print(f"nominal strokes with {substeps} ROS2 steps a sample: within "
              f"{nominal_error(model, hop, sensors, substeps):.3g} counts of the reference")
    cases = {"nominal": model, **mismatch_cases(model, problem.mismatch)}
    integration = Integration(rtol=PRECISE_TOLERANCES[0], atol=PRECISE_TOLERANCES[1])

    def row(name, controller):
        heights = [1e3 * run_metrics(simulate(case, controller, duration=problem.duration_s,
                                              integration=integration, output_interval_s=1e-4),
                                     controller).height_m for case in cases.values()]
        distance = np.mean(np.abs(np.array(heights[1:]) - 1e3 * hop.height_m))
        print(f"{name:36s} " + " ".join(f"{h:7.2f}" for h in heights) + f"  {distance:6.2f}",
              flush=True)

    print(f"\n{'steady height [mm]':36s} " + " ".join(f"{c[:7]:>7s}" for c in cases)
          + f"  mean distance of the mismatched from {1e3 * hop.height_m:.2f}")
    for window in (1, 2, 3, 4, 8):
        row(f"rate over {window} sample(s)", sampled_tracker(model, hop, 1000.0, sensors,
                                                           rate_samples=window))
    fine = dataclasses.replace(sensors, stroke_counts_per_m=1000 * sensors.stroke_counts_per_m,
                               rail_counts_per_m=1000 * sensors.rail_counts_per_m)
    for window in (4, 1):
        row(f"rate over {window}, encoders 1000x finer",
            sampled_tracker(model, hop, 1000.0, fine, rate_samples=window))
    one = sampled_tracker(model, hop, 1000.0, sensors, rate_samples=1)
    zero = (0.0,) * len(one.board_law.stance_volts_V)
    row("board replay (no correction)", dataclasses.replace(one, board_law=dataclasses.replace(
        one.board_law, stroke_gains_V=zero, change_gains_V=zero)))
    fields = {f.name: getattr(one.board_law, f.name)
              for f in dataclasses.fields(SampledTrackingLaw)}
    for index in (0.1, 0.3, 1.0):
        alpha, beta = alpha_beta(index)
        row(f"alpha-beta, tracking index {index:g}",
            BoardLoop(model, 1000.0, sensors,
                      board_law=AlphaBetaLaw(**fields, alpha=alpha, beta=beta)))
    row("continuous tracker (exact state)", design_profile_tracker(model, hop))


if __name__ == "__main__":
    main()
