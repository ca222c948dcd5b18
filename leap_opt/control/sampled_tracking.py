"""The optimal profile's tracker on the board's readings: :class:`SampledTrackingLaw`.

The board form of :class:`~leap_opt.control.tracking.ProfileTracker`. It plays the stance as
the board's replay does (:mod:`leap_opt.control.sampled_profile`: the touchdown and the
lift-off from the rail's and the stroke's counters, one table entry a sample) and corrects
each entry from the stroke's encoder:

``V_j = V*_j - G_j (s_j + 1/2 - s*_j) - H_j (c_j - c*_j)``, clipped to ``[-Vmax, Vmax]``,

with ``s_j`` the stroke's counts read at sample ``j`` of the stance (``+ 1/2``: the count's
middle), ``c_j = s_j - s_(j-w)`` its change over the last ``w`` samples (``rate_samples``),
and ``s*_j``, ``c*_j`` the same readings of the nominal stance: the table played from the
optimal touchdown, sample ``j`` taken ``j + 1/2`` periods after it (as the replay's table
assumes), before the touchdown the leg on its stop (read at its count's middle). The nominal
is integrated with :data:`NOMINAL_SUBSTEPS` steps a sample.

The gains are the tracker's time-varying LQR designed anew on the board's samples: the
stance's sample-and-hold maps along the nominal (:class:`~leap_opt.control.tracking.StanceMaps`,
its last interval ending at the optimal lift-off), the tracker's costs
(:func:`~leap_opt.control.tracking.tracking_gains`). They act on the state the board
estimates from the stroke alone: the stroke and its rate read, the foot held at its nominal
penetration of the ground (so the torso moves with the stroke: ``dq1 = dq2``,
``dq1' = dq2'``), the coil's current at its nominal. So ``G_j = (K_j[q1] + K_j[q2]) e`` and
``H_j = (K_j[q1'] + K_j[q2']) e / (w T)``, with ``e`` a count [m] and ``T`` the period.

Why the stroke alone: the rail's encoder reads the foot's penetration (its counts less the
stroke's) to 0.32 mm, against a penetration of 1.8 mm at most and gains on it of up to
``2e4`` V/m at the end of the stance (6 V a count), and the torso's rate by differences to
0.32 m/s a sample, against gains of 28 V per m/s (the median); the current's gains (0.04
V/A, the median) make its deviations worth millivolts. The stroke's encoder is six times
finer, and in stance the foot barely moves.

Why a window of four samples: the rate's quantisation, one count a sample (0.053 m/s), is
noise that the gains (1 to 2 V a count through most of the stance) turn into voltage, and
most of the stance sits at the supply's limits, where the clip keeps only the half that
lowers the hop. On the default model, over one sample the nominal hop is 1.3 mm below the
same law on encoders a thousand times finer (40.54 against 41.87 mm), over four 0.1 mm
(41.75); the mismatched runs hardly change (docs/design.md has the table). The window delays
the rate by 1.5 samples more, which the gains do not model.

What it keeps of the tracker (the comparison's six mismatched models, the steady height's
mean distance from the optimum, 42.28 mm): the board replay 10.0 mm, this law 7.0 mm, the
continuous tracker on the exact state 6.3 mm. A full-state observer (a Kalman filter on the
stance's maps, 25 + 15 numbers a sample in its tables) could gain at most that last 0.7 mm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeAlias

import numpy as np

from .sampled_profile import SampledProfileLaw, sampled_profile
from .sensors import Sensors
from .servo import BoardLoop
from .tracking import DEFAULT_HEIGHT_SCALE_M, DEFAULT_VOLTAGE_SCALE_V, StanceMaps, \
    tracking_gains
from ..core.hopper import shape_of
from ..hoppers.leap.model import Model
from ..optimal import OptimalHop, with_design

if TYPE_CHECKING:
    #: The board tracker's state (a name for annotations): the replay's (the previous
    #: sample's stroke counter, the samples since the stance began), then the stroke's last
    #: ``rate_samples`` readings, oldest first [counts] (empty before the first sample).
    TrackingLawState: TypeAlias = tuple[int | None, int | None, tuple[int, ...]]


#: ROS2 steps a sample of the nominal stance and its maps: its strokes within 0.003 counts of
#: a tight solution (the optimiser's 4: 0.58 counts, at the first samples after the
#: touchdown), for about a second of design.
NOMINAL_SUBSTEPS = 64
#: The stroke's samples its rate is read over, by default (see the module docstring: over
#: one, the quantisation's noise costs 1.3 mm of the nominal hop; over four 0.1 mm).
RATE_SAMPLES = 4


@dataclass(frozen=True)
class SampledTrackingLaw(SampledProfileLaw):
    """The sampled profile with the stroke's feedback in stance (see the module docstring):
    the :class:`~leap_opt.control.sampled_profile.SampledProfileLaw` fields, then per stance
    sample the nominal stroke reading [counts, fractional: the reading's count at its
    middle] and its change over the last ``rate_samples`` samples [counts], and the gains on
    the stroke's counts and on that change [V per count] (0 past the nominal stance). Build
    it with :func:`sampled_tracker`."""

    nominal_counts: tuple[float, ...] = ()
    nominal_change: tuple[float, ...] = ()
    stroke_gains_V: tuple[float, ...] = ()
    change_gains_V: tuple[float, ...] = ()
    rate_samples: int = RATE_SAMPLES

    def __post_init__(self) -> None:
        super().__post_init__()
        sizes = {len(self.stance_volts_V), len(self.nominal_counts), len(self.nominal_change),
                 len(self.stroke_gains_V), len(self.change_gains_V)}
        if len(sizes) != 1:
            raise ValueError("the sampled tracker needs one nominal reading and one gain of "
                             "each kind per stance sample")
        if self.rate_samples < 1:
            raise ValueError(f"rate_samples must be >= 1, got {self.rate_samples}")

    def reset(self) -> TrackingLawState:
        """At power-up: no sample yet, in flight, no strokes read."""
        return (None, None, ())

    def step(self, state: TrackingLawState, encoder_counts: int, adc_code: int,
             rail_counts: int = 0) -> tuple[float, TrackingLawState]:
        """One sample on the board's readings (``adc_code`` is not read): the voltage [V] and
        the next state."""
        previous, sample, strokes = state
        stroke, _ = self.stroke_reading(previous, encoder_counts)
        sample = self.stance_sample(sample, self.rail_reading(rail_counts), stroke)
        if not strokes:  # the first sample: the stroke has not moved
            strokes = (stroke,) * self.rate_samples
        volts = (self.flight_volts_V if sample is None
                 else self.stance_voltage(sample, stroke, stroke - strokes[0]))
        return volts, (self.kept_counter(encoder_counts), sample, (*strokes[1:], stroke))

    def folded_tables(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """The correction folded into one affine map of the integer readings a sample, as the
        C export computes it: ``(offsets, stroke gains, change gains)`` with the stance's
        voltage before clipping ``offsets[j] - stroke_gains[j] stroke - change_gains[j]
        change`` [V, V per count]."""
        offsets = tuple(float(v + g * (n - 0.5) + h * m) for v, g, n, h, m in zip(
            self.stance_volts_V, self.stroke_gains_V, self.nominal_counts,
            self.change_gains_V, self.nominal_change))
        return offsets, self.stroke_gains_V, self.change_gains_V

    def stance_voltage(self, sample: int, stroke: int, change: int) -> float:
        """The voltage [V] at ``sample`` of the stance, the stroke read at ``stroke`` counts,
        ``change`` counts more than ``rate_samples`` samples before: the table's, corrected
        and clipped."""
        volts = (self.stance_volts_V[sample]
                 - self.stroke_gains_V[sample] * (stroke + 0.5 - self.nominal_counts[sample])
                 - self.change_gains_V[sample] * (change - self.nominal_change[sample]))
        vmax = self.model.coil.max_voltage_V
        return min(max(volts, -vmax), vmax)


def sampled_tracker(model: Model, hop: OptimalHop, sample_rate_hz: float, sensors: Sensors,
                    rate_samples: int = RATE_SAMPLES,
                    voltage_scale: float = DEFAULT_VOLTAGE_SCALE_V,
                    height_scale_m: float = DEFAULT_HEIGHT_SCALE_M,
                    nominal_substeps: int = NOMINAL_SUBSTEPS) -> BoardLoop:
    """The optimal ``hop``'s tracker as the board runs it at ``sample_rate_hz`` [Hz] on
    ``sensors`` (the stroke's and the rail's encoders), the stroke's rate read over
    ``rate_samples`` samples: the board's loop of its :class:`SampledTrackingLaw`, with the
    tracker's costs (see :func:`~leap_opt.control.tracking.design_profile_tracker`), its
    nominal stance integrated with ``nominal_substeps`` ROS2 steps a sample.

    Raises
    ------
    ValueError
        If ``hop`` did not succeed, the sensors lack an encoder, or the profile's flights play
        more than one voltage.
    """
    if not hop.success:
        raise ValueError(f"the optimal hop did not succeed ({hop.status}): nothing to track")
    replay = sampled_profile(hop.controller(), model, sample_rate_hz, sensors).board_law
    assert isinstance(replay, SampledProfileLaw)
    period = 1.0 / sample_rate_hz
    table = np.asarray(replay.stance_volts_V)
    stance = next(p for p in hop.phases if p.name == "stance")
    lift_off = float(stance.durations_s.sum())
    # the samples' times from the touchdown; the horizon's last interval ends at the lift-off
    times = (np.arange(table.size) + 0.5) * period
    steps = max(1, int(np.searchsorted(times, lift_off)))  # samples within the stance
    starts, ends = times[:steps], np.minimum(times[:steps] + period, lift_off)
    # the nominal stance: the flights' voltage until the first sample, then the table
    maps = StanceMaps.of(model, hop, nominal_substeps)
    first = maps.states(stance.nodes[:, 0], [replay.flight_volts_V], [0.5 * period])[:, -1]
    nominal = maps.states(first, table[:steps], ends - starts)
    a, b = maps.jacobians(nominal[:, :-1], table[:steps], ends - starts)
    design_model = with_design(model, hop.design)
    gains = tracking_gains(design_model, a, b, nominal[:, -1], voltage_scale=voltage_scale,
                           height_scale_m=height_scale_m)
    names = shape_of(design_model).system(0).state_names
    q1, q2, q1_dot, q2_dot = (names.index(n) for n in ("q1_m", "q2_m", "q1_dot_m_s",
                                                         "q2_dot_m_s"))
    step_m = sensors.stroke_resolution_m
    per_count = np.zeros((2, table.size))
    per_count[0, :steps] = (gains[:, q1] + gains[:, q2]) * step_m
    per_count[1, :steps] = (gains[:, q1_dot] + gains[:, q2_dot]) * step_m / (rate_samples
                                                                              * period)
    # the nominal's readings: the stroke [counts] at each sample and its change over the
    # window; before the touchdown the leg rests on its stop, read at one count whatever the
    # sample (its middle is what a moving stroke's readings average to); past the stance,
    # gains 0
    counts = np.full(table.size, nominal[q2, steps - 1] / step_m)
    counts[:steps] = nominal[q2, :steps] / step_m
    resting = sensors.stroke_counts(float(stance.nodes[q2, 0])) + 0.5
    before = np.concatenate([np.full(rate_samples, resting), counts[:steps]])
    change = np.zeros(table.size)
    change[:steps] = before[rate_samples:] - before[:steps]
    law = SampledTrackingLaw(model, sample_rate_hz, sensors, None, replay.stance_volts_V,
                             replay.flight_volts_V, replay.lift_counts,
                             *(tuple(map(float, row)) for row in (counts, change, *per_count)),
                             rate_samples)
    return BoardLoop(model, sample_rate_hz, sensors, board_law=law)


__all__ = ["NOMINAL_SUBSTEPS", "RATE_SAMPLES", "SampledTrackingLaw", "sampled_tracker"]
