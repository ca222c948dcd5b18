"""An optimal voltage profile on the board's readings: :class:`SampledProfileLaw`.

The simulator plays a profile (:class:`~leap_opt.control.controllers.VoltageProfile`) on each
phase's clock from the exact hopper events. The board has no such events; it reads the torso's
height on the rail's encoder and the stroke on the leg's, and the foot's height is their
difference (``q1 - q2``). So the board form plays the stance's voltages from the first sample
at which that difference reads the foot on the ground (each count at its middle), one table
entry a sample, and the flights' one voltage from the first sample at which the foot reads
``lift_counts`` rail counts above the ground (a hysteresis: in stance the difference hovers
around zero within a count). Both decisions are exact integer comparisons of the two counters,
the encoders' counts per metre being whole numbers, so the C export takes them as the Python
law does.

The table: the foot touches down somewhere within the sample period before the sample that
sees it, half a period before on average, so entry ``j`` is the profile's mean voltage over
``[j + 1/2, j + 3/2]`` periods after the touchdown (the stance's last voltage held past its
end, as the profile holds it), and the table ends with the first entry that lies wholly past
the optimal stance. A stance longer than the table holds its last entry until the lift-off.
Profiles whose two flights play different voltages, or more than one each, would need the
apex on the board; they are refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeAlias

import numpy as np

from .controllers import HOP_PHASES, VoltageProfile
from .sensors import Sensors
from .servo import BoardLoop, SampledLaw
from ..hoppers.leap.model import Model

if TYPE_CHECKING:
    #: The board profile's state (a name for annotations): the previous sample's stroke
    #: counter (None before the first) and the samples since the stance began (None in
    #: flight).
    ProfileLawState: TypeAlias = tuple[int | None, int | None]

_STANCE = HOP_PHASES.index("stance")


@dataclass(frozen=True)
class SampledProfileLaw(SampledLaw):
    """A voltage profile on the board's readings (see the module docstring): its
    :class:`~leap_opt.control.servo.SampledLaw` fields (no servo), the stance's voltage a
    sample from the touchdown [V], the flights' voltage [V] and the hysteresis of the lift-off
    [rail counts]. Build it with :func:`sampled_profile`."""

    stance_volts_V: tuple[float, ...] = ()
    flight_volts_V: float = 0.0
    lift_counts: int = 2

    def __post_init__(self) -> None:
        sensors = self.sensors
        if self.servo is not None or not self.stance_volts_V:
            raise ValueError("the sampled profile needs its stance's voltages and no servo")
        self.require_rail("the sampled profile")
        for name in ("stroke", "rail"):
            if getattr(sensors, f"{name}_counts_per_m") % 1:
                raise ValueError(f"sensors: {name}_counts_per_m must be a whole number (the "
                                 "foot's height is compared in integers)")
        if self.lift_counts < 1:
            raise ValueError(f"lift_counts must be >= 1, got {self.lift_counts}")

    @property
    def counts_per_m(self) -> tuple[int, int]:
        """The rail's and the stroke's counts per metre (quadrature included)."""
        s = self.sensors
        return round(1.0 / s.rail_resolution_m), round(1.0 / s.stroke_resolution_m)

    def foot_above(self, top: int, stroke: int, counts: int) -> int:
        """The sign of the foot's height read by the rail's count ``top`` and the stroke's
        ``stroke`` (each at its middle), less ``counts`` rail counts: an integer of that sign
        (0 at equality), ``(2 top + 1 - 2 counts) S - (2 stroke + 1) R`` with ``R`` and ``S``
        the rail's and the stroke's counts per metre."""
        rail, leg = self.counts_per_m
        return (2 * top + 1 - 2 * counts) * leg - (2 * stroke + 1) * rail

    def reset(self) -> ProfileLawState:
        """At power-up: no sample yet, in flight."""
        return (None, None)

    def step(self, state: ProfileLawState, encoder_counts: int, adc_code: int,
             rail_counts: int = 0) -> tuple[float, ProfileLawState]:
        """One sample on the board's readings (``adc_code`` is not read): the voltage [V] and
        the next state."""
        previous, sample = state
        stroke, _ = self.stroke_reading(previous, encoder_counts)
        sample = self.stance_sample(sample, self.rail_reading(rail_counts), stroke)
        volts = self.flight_volts_V if sample is None else self.stance_volts_V[sample]
        return volts, (self.kept_counter(encoder_counts), sample)

    def stance_sample(self, sample: int | None, top: int, stroke: int) -> int | None:
        """The samples since the touchdown read (None in flight) after ``sample`` (the
        previous one's), the rail read at ``top`` counts and the stroke at ``stroke``: 0 at
        the touchdown, None from the lift-off, one more a sample in between (up to the
        table's last entry)."""
        if sample is None:
            return 0 if self.foot_above(top, stroke, 0) <= 0 else None
        if self.foot_above(top, stroke, self.lift_counts) > 0:
            return None
        return min(sample + 1, len(self.stance_volts_V) - 1)


def stance_table(profile: VoltageProfile, period_s: float, max_voltage_V: float) -> np.ndarray:
    """The stance's voltage a sample [V] (see the module docstring): entry ``j`` the mean of
    ``profile``'s stance over ``[j + 1/2, j + 3/2]`` periods after the touchdown, within
    ``+-max_voltage_V``."""
    durations = np.asarray(profile.durations_s[_STANCE], dtype=float)
    volts = np.asarray(profile.voltages_V[_STANCE], dtype=float)
    ends = np.cumsum(durations)
    entries = max(1, math.ceil(ends[-1] / period_s + 0.5))

    def integral(t: np.ndarray) -> np.ndarray:
        """The profile's voltage integrated from the touchdown to ``t`` [V s]."""
        starts = ends - durations
        inside = np.clip(t[:, None] - starts[None, :], 0.0, durations[None, :])
        return inside @ volts + np.maximum(t - ends[-1], 0.0) * volts[-1]

    edges = (np.arange(entries + 1) + 0.5) * period_s
    table = np.diff(integral(edges)) / period_s
    return np.clip(table, -max_voltage_V, max_voltage_V)


def sampled_profile(profile: VoltageProfile, model: Model, sample_rate_hz: float,
                    sensors: Sensors) -> BoardLoop:
    """``profile`` as the board plays it at ``sample_rate_hz`` [Hz] on ``sensors`` (the
    stroke's and the rail's encoders): the board's loop of its :class:`SampledProfileLaw`.

    Raises
    ------
    ValueError
        If the sensors lack an encoder, or the profile's flights play more than one voltage.
    """
    flights = {v for phase, voltages in enumerate(profile.voltages_V) if phase != _STANCE
               for v in voltages}
    if len(flights) != 1:
        raise ValueError(f"the profile's flights play {len(flights)} voltages; the board form "
                         "plays one (it finds no apex)")
    table = stance_table(profile, 1.0 / sample_rate_hz, model.coil.max_voltage_V)
    law = SampledProfileLaw(model, sample_rate_hz, sensors, None,
                            tuple(map(float, table)), float(flights.pop()))
    return BoardLoop(model, sample_rate_hz, sensors, board_law=law)


__all__ = ["SampledProfileLaw", "sampled_profile", "stance_table"]
