"""The sampled loops' sensors, as the simulator reads them and as the board does.

:class:`Sensors` gives the stroke as the encoder reads it (whole counts of the paper's 4724
counts/m, x4 with quadrature) and the coil current with Gaussian noise and a bias, seeded. The
board sees integers: :meth:`Sensors.encoder_counts` is the hardware counter (it wraps at
``encoder_bits``, its zero wherever it was at power-up, ``encoder_zero_counts``) and, with a
:class:`CurrentAdc`, :meth:`Sensors.adc_code` is the ADC's code of the current sensor's voltage
(an Allegro ACS712 into a TI ADS1015 by default), clipped at its rails. The rail's encoder
(the torso's height on the paper's test rail, 788 counts/m) is a counter of the same kind,
:meth:`Sensors.rail_counts`, read by the laws that need the height (the sampled apex
regulator and the sampled optimal replay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

#: The paper's stroke encoder before quadrature [counts/m].
STROKE_COUNTS_PER_M = 4724.0
#: The paper's rail encoder before quadrature [counts/m]: the torso's height on the test rail.
RAIL_COUNTS_PER_M = 788.0
#: The state the rail encoder reads: the torso's height [m].
RAIL_READS = "q1_m"


@dataclass(frozen=True)
class CurrentAdc:
    """A Hall current sensor into an ADC: ``code = round(v / lsb)`` clipped to
    ``[0, 2**bits - 1]``, with ``v = zero_current_V + sensitivity_V_A * I`` and
    ``lsb = full_scale_V / 2**bits``.

    The defaults: an ACS712-05B (185 mV/A, 2.5 V at zero current on a 5-V supply) into a
    12-bit ADS1015 read unipolar over 0 to 4.096 V (1 mV a code, 5.4 mA): the coil's
    +-2.22 A (22.2 V over 10 ohm) are codes 2089 to 2911.
    """

    sensitivity_V_A: float = 0.185
    zero_current_V: float = 2.5
    full_scale_V: float = 4.096
    bits: int = 12

    def __post_init__(self) -> None:
        if not 2 <= self.bits <= 16:
            raise ValueError(f"bits must be in [2, 16], got {self.bits}")
        if not (self.sensitivity_V_A > 0 and self.full_scale_V > 0):
            raise ValueError("sensitivity_V_A and full_scale_V must be > 0")
        if not 0 <= self.zero_current_V < self.full_scale_V:
            raise ValueError(f"zero_current_V must be in [0, {self.full_scale_V:g}) V, got "
                             f"{self.zero_current_V}")

    @property
    def max_code(self) -> int:
        """The top rail's code."""
        return 2**self.bits - 1

    @property
    def amperes_per_code(self) -> float:
        """One code [A]."""
        return self.full_scale_V / 2**self.bits / self.sensitivity_V_A

    @property
    def zero_current_A(self) -> float:
        """What the decoding subtracts: the zero-current voltage in codes times
        :attr:`amperes_per_code` [A] (``I = code * amperes_per_code - zero_current_A``)."""
        return self.zero_current_V / self.sensitivity_V_A

    def code(self, current_A: float) -> int:
        """The code of ``current_A`` [A], at the rails beyond them."""
        volts = self.zero_current_V + self.sensitivity_V_A * current_A
        code = math.floor(volts * 2**self.bits / self.full_scale_V + 0.5)
        return min(max(code, 0), self.max_code)

    def current(self, code: int) -> float:
        """The current a code stands for [A]."""
        return code * self.amperes_per_code - self.zero_current_A


@dataclass(frozen=True)
class Sensors:
    """Measurements at a sample: quantised stroke, and current with noise and bias.

    ``stroke_counts_per_m`` None means an exact stroke; the stroke rate is then exact too, else
    the difference of two quantised samples over the period. The current noise is Gaussian,
    a function of ``seed`` and the sample index, so a run is repeatable. ``adc`` None reads
    the current in amperes; else through the ADC's codes. ``encoder_bits`` and
    ``encoder_zero_counts`` describe the board's counter (what :meth:`encoder_counts` reads);
    the simulated loop's stroke does not depend on them. ``rail_counts_per_m`` (None: no rail
    encoder), ``rail_bits`` and ``rail_zero_counts`` describe the rail's encoder and counter
    (:meth:`rail_counts`; x4 with ``quadrature`` too); only the laws that read the height read
    it.
    """

    stroke_counts_per_m: float | None = STROKE_COUNTS_PER_M
    quadrature: bool = True
    current_noise_A: float = 0.0
    current_bias_A: float = 0.0
    seed: int = 0
    adc: CurrentAdc | None = None
    encoder_bits: int = 32
    encoder_zero_counts: int = 0
    rail_counts_per_m: float | None = RAIL_COUNTS_PER_M
    rail_bits: int = 32
    rail_zero_counts: int = 0

    def __post_init__(self) -> None:
        for name in ("encoder", "rail"):
            bits, zero = getattr(self, f"{name}_bits"), getattr(self, f"{name}_zero_counts")
            if not 8 <= bits <= 32:
                raise ValueError(f"{name}_bits must be in [8, 32], got {bits}")
            if not 0 <= zero < 2**bits:
                raise ValueError(f"{name}_zero_counts must be in [0, 2**{bits}), got {zero}")
        if self.rail_counts_per_m is not None and not self.rail_counts_per_m > 0:
            raise ValueError(f"rail_counts_per_m must be > 0, got {self.rail_counts_per_m}")

    @classmethod
    def perfect(cls) -> Sensors:
        """Exact stroke, stroke rate and current."""
        return cls(stroke_counts_per_m=None)

    @property
    def stroke_resolution_m(self) -> float:
        """One count [m] (0 for an exact stroke)."""
        return _count_length(self.stroke_counts_per_m, self.quadrature)

    def stroke_counts(self, q2_m: float) -> int:
        """The stroke in whole counts from its zero, rounded down (an encoder is needed)."""
        step = self.stroke_resolution_m
        if step == 0.0:
            raise ValueError("an exact stroke has no counts (stroke_counts_per_m is None)")
        return math.floor(q2_m / step)

    def stroke(self, q2_m: float) -> float:
        """The stroke as the encoder reads it [m]: whole counts, rounded down."""
        step = self.stroke_resolution_m
        return q2_m if step == 0.0 else self.stroke_counts(q2_m) * step

    def encoder_counts(self, q2_m: float) -> int:
        """The board's counter at stroke ``q2_m`` [m]: :meth:`stroke_counts` from
        ``encoder_zero_counts``, modulo ``2**encoder_bits`` (it wraps)."""
        return (self.encoder_zero_counts + self.stroke_counts(q2_m)) % 2**self.encoder_bits

    @property
    def rail_resolution_m(self) -> float:
        """One count of the rail's encoder [m] (0 without one)."""
        return _count_length(self.rail_counts_per_m, self.quadrature)

    def rail_counts(self, q1_m: float) -> int:
        """The board's rail counter at the torso height ``q1_m`` [m]: whole counts from the
        height's zero, rounded down, from ``rail_zero_counts``, modulo ``2**rail_bits``
        (a rail encoder is needed)."""
        step = self.rail_resolution_m
        if step == 0.0:
            raise ValueError("these sensors have no rail encoder (rail_counts_per_m is None)")
        return (self.rail_zero_counts + math.floor(q1_m / step)) % 2**self.rail_bits

    def measured_current(self, current_A: float, sample: int) -> float:
        """The current sensor's output at sample ``sample`` [A]: with noise and bias, before
        any ADC."""
        noise = 0.0
        if self.current_noise_A > 0:
            block, index = divmod(sample, _NOISE_BLOCK)
            noise = self.current_noise_A * float(_unit_noise(self.seed, block)[index])
        return current_A + self.current_bias_A + noise

    def adc_code(self, current_A: float, sample: int) -> int:
        """The ADC's code at sample ``sample`` (an ``adc`` is needed)."""
        if self.adc is None:
            raise ValueError("these sensors read the current without an ADC (adc is None)")
        return self.adc.code(self.measured_current(current_A, sample))

    def current(self, current_A: float, sample: int) -> float:
        """The current as the loop reads it at sample ``sample`` [A] (through the ADC's code,
        if there is one)."""
        if self.adc is None:
            return self.measured_current(current_A, sample)
        return self.adc.current(self.adc_code(current_A, sample))


_NOISE_BLOCK = 1024


def _count_length(counts_per_m: float | None, quadrature: bool) -> float:
    """One count [m] of an encoder of ``counts_per_m`` [counts/m], x4 with ``quadrature``;
    0 for None (no encoder)."""
    return 0.0 if counts_per_m is None else 1.0 / (counts_per_m * (4 if quadrature else 1))


@lru_cache(maxsize=64)
def _unit_noise(seed: int, block: int) -> np.ndarray:
    """Standard normal draws for the samples ``block * _NOISE_BLOCK`` onwards: a function of
    the seed and the sample alone (a run is repeatable, whatever else was drawn before), drawn
    a block at a time (a generator per sample cost 30 us, more than a sample's integration)."""
    return np.random.default_rng([seed, block]).standard_normal(_NOISE_BLOCK)


__all__ = ["CurrentAdc", "RAIL_COUNTS_PER_M", "RAIL_READS", "STROKE_COUNTS_PER_M",
           "Sensors"]
