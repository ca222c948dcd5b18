"""What one run of a controller gave: its steady height, period, energy books, currents and
force-tracking error, the mean over a sampled loop's phases, and the hops to recover after a
drop."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..controllers import Controller
from ..servo import SampledLoop
from ..simulation import SimulationResult

#: What a run reports per controller (attributes of :class:`RunMetrics`, in table order).
METRICS = ("height_m", "height_min_m", "height_max_m", "period_s", "energy_per_hop_J",
           "copper_loss_per_hop_J", "mechanical_work_per_hop_J", "efficiency", "peak_current_A",
           "rms_current_A", "force_tracking_error_N")



@dataclass(frozen=True)
class RunMetrics:
    """What one simulated run of a controller gave (see :mod:`leap_opt.comparison` for how
    each value is taken; NaN where the run has too few steady hops), or the mean of a sampled
    loop's runs over its sample phases (:func:`phase_mean`): then ``phase_heights_m`` are
    their steady heights [m] and the apexes are those of the first phase's run."""

    height_m: float
    period_s: float
    energy_per_hop_J: float
    copper_loss_per_hop_J: float
    mechanical_work_per_hop_J: float
    peak_current_A: float
    rms_current_A: float
    force_tracking_error_N: float
    apex_times_s: np.ndarray
    apex_heights_m: np.ndarray
    phase_heights_m: tuple[float, ...] = ()

    @property
    def phases(self) -> int:
        """The runs averaged (1 for one run)."""
        return max(len(self.phase_heights_m), 1)

    @property
    def height_min_m(self) -> float:
        """The lowest steady height of the runs averaged [m]."""
        return min(self.phase_heights_m, default=self.height_m)

    @property
    def height_max_m(self) -> float:
        """The highest steady height of the runs averaged [m]."""
        return max(self.phase_heights_m, default=self.height_m)

    @property
    def efficiency(self) -> float:
        """Mechanical work over electrical energy per hop [-]."""
        if not self.energy_per_hop_J > 0:
            return math.nan
        return self.mechanical_work_per_hop_J / self.energy_per_hop_J


@dataclass(frozen=True)
class DropRun:
    """The apexes after a drop: ``times_s`` since the lift [s], ``heights_m`` [m], the height it
    was dropped from and the hops it took to recover (None: not within the run)."""

    times_s: np.ndarray
    heights_m: np.ndarray
    lift_height_m: float
    recovery_hops: int | None


def run_metrics(result: SimulationResult, controller: Controller) -> RunMetrics:
    """The metrics of a run (see :mod:`leap_opt.comparison`)."""
    times, heights = result.apex_times_s, result.apex_heights_m
    late = result.steady_hop_indices(intervals=True)  # as the steady height counts them
    nan = math.nan
    tracking = _force_tracking_error(result, controller, result.duration_s / 2)
    if late.size < 2:
        return RunMetrics(height_m=result.steady_state_height_m, period_s=nan,
                          energy_per_hop_J=nan, copper_loss_per_hop_J=nan,
                          mechanical_work_per_hop_J=nan, peak_current_A=nan, rms_current_A=nan,
                          force_tracking_error_N=tracking, apex_times_s=times,
                          apex_heights_m=heights)
    t0, t1 = times[late[0]], times[late[-1]]
    i0, i1 = (int(np.searchsorted(result.time_s, t)) for t in (t0, t1))
    hops = late.size - 1
    signals, model = result.signals, result.model

    def per_hop(name: str) -> float:
        return float(signals[name][i1] - signals[name][i0]) / hops

    current = result.state("current_A")
    magnetic = 0.5 * model.coil.inductance_H * (current[i1] ** 2 - current[i0] ** 2) / hops
    energy, copper = per_hop("electrical_in_J"), per_hop("copper_loss_J")
    work = energy + per_hop("emf_mismatch_J") - copper - magnetic
    rms = math.sqrt(max(copper * hops, 0.0) / (model.coil.resistance_ohm * (t1 - t0)))
    return RunMetrics(height_m=result.steady_state_height_m, period_s=(t1 - t0) / hops,
                      energy_per_hop_J=energy, copper_loss_per_hop_J=copper,
                      mechanical_work_per_hop_J=work,
                      peak_current_A=float(np.abs(current[i0:i1 + 1]).max()), rms_current_A=rms,
                      force_tracking_error_N=tracking, apex_times_s=times, apex_heights_m=heights)


#: The figures :func:`phase_mean` averages.
_AVERAGED = ("height_m", "period_s", "energy_per_hop_J", "copper_loss_per_hop_J",
             "mechanical_work_per_hop_J", "peak_current_A", "rms_current_A",
             "force_tracking_error_N")


def phase_mean(runs: Sequence[RunMetrics]) -> RunMetrics:
    """The mean of a sampled loop's runs at several sample phases: every figure averaged,
    the range of the steady heights kept, the first run's apexes.

    A loop that decides on quantised samples is not a smooth function of the state: an error
    of a few micrometres flips an encoder count and moves a switch by a sample, and the steady
    height of one run then depends on where the samples fall (at 1 kHz on the paper's encoder
    its range over eight phases is about 0.3 % of the height at any tolerance, 0.8 % at rtol
    1e-4). The mean over the phases is what a person can compare; the range says how far one
    run may be off it.
    """
    figures = {name: float(np.mean([getattr(run, name) for run in runs])) for name in _AVERAGED}
    return RunMetrics(**figures, apex_times_s=runs[0].apex_times_s,
                      apex_heights_m=runs[0].apex_heights_m,
                      phase_heights_m=tuple(run.height_m for run in runs))



def _force_tracking_error(result: SimulationResult, controller: Controller,
                          after_s: float) -> float:
    """RMS [N] of the coil force one sample after each nonzero force command less the command,
    over the samples after ``after_s``; NaN for a controller without a servo."""
    if not isinstance(controller, SampledLoop) or controller.servo is None:
        return math.nan
    period = controller.period_s
    commands = [(t, controller.force_command(b)) for t, b in result.branches if t > after_s]
    commands = [(t, f) for t, f in commands if f != 0.0 and t + period <= result.duration_s]
    if not commands:
        return math.nan
    at, force = (np.array(v) for v in zip(*commands))
    reached = np.interp(at + period, result.time_s, result.signals["coil_force_N"])
    return float(np.sqrt(np.mean((reached - force) ** 2)))



def recovery_hops(heights_m: np.ndarray, target_m: float, tolerance: float) -> int | None:
    """Hops until the apex is within ``tolerance`` (relative) of ``target_m`` and stays so;
    None if the last apex is outside."""
    outside = np.nonzero(np.abs(heights_m - target_m) > tolerance * target_m)[0]
    if heights_m.size == 0 or (outside.size and outside[-1] == heights_m.size - 1):
        return None
    return int(outside[-1]) + 2 if outside.size else 1

