"""An apex-height regulator: LQR on the linearised apex-to-apex return map.

The paper's bang-bang law hops as high as its spring and voltage allow; a designer often wants
a *requested* height instead, held against disturbances and model error. The regulator keeps
the bang-bang switching (threshold and stroke reversal) but chooses, at every foot apex, the
voltage magnitude for the next hop:

``V_k = V0 - K [s_k - s*, z_k]``, clipped to ``[0, Vmax]``,

where ``V0`` is the voltage whose bang-bang orbit has the requested height (root finding on
periodic orbits), ``s`` the apex section ``(q1, q2, q1', I)`` (:mod:`leap_opt.analysis.orbit`),
``s*`` that orbit's apex, and ``z`` the running sum of the height error (integral action, so that a
wrong model leaves no steady error). ``K`` comes from ``control.dlqr`` on the return map
linearised at that orbit: ``A = dP/ds`` and ``B = dP/dV`` from the orbit's exact
sensitivities.

On the board (:class:`SampledApexLaw`, :func:`sampled_apex_regulator`) the regulator runs on
what the encoders read, at the sample instants. The switching is the sampled bang-bang law's
(the stroke's counts and their change a sample) times the hop's voltage. The apex is found on
the rail's counter: while the stroke is above the flight threshold, the torso's highest count
and the stroke's counts at the first and last sample of that count; the first sample a count
below it ends the plateau, and the hop's voltage is set then, from the section's heights read
at the plateau (each at the middle of its count, the stroke at the plateau's middle), once a
flight and only after the torso rose (not on the drop the run starts with). The torso's apex
follows the foot's by about a millisecond and the update by about the time the torso takes to
fall a count (8 ms for 0.32 mm), well before the touchdown. The section's rates and currents
are not read: they are taken at the orbit's values (the nominal orbit's apex rate q1' and
current give the design's gains next to nothing to act on; ``tests/test_regulator.py``
measures it).
"""

from __future__ import annotations

import functools
from collections.abc import Hashable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, TypeAlias

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from .controllers import OFF, STROKE, BangBang, StateEventController, bang_bang_branch
from .sensors import RAIL_READS, Sensors
from .servo import BoardLoop, SampledLaw
from ..errors import InfeasibleError
from ..core.hopper import shape_of
from ..hoppers.leap.model import Model, with_fields
from ..engines.integration import Integration
from ..analysis.orbit import Orbit, periodic_orbit

if TYPE_CHECKING:
    from ..core.system import HybridSystem

    #: The board regulator's state (a name for annotations): the previous sample's stroke
    #: counter (None before the first), the hop's voltage [V], the summed height error [m], the
    #: apex plateau so far (the torso's highest count, the stroke's counts at its first and
    #: last sample, whether the torso rose to it) or None outside a flight, and whether this
    #: flight's voltage is set.
    ApexLawState: TypeAlias = tuple[int | None, float, float,
                                    tuple[int, int, int, bool] | None, bool]

_VOLTAGE_FIELD = "coil.max_voltage_V"


@dataclass(frozen=True)
class ApexRegulator(StateEventController):
    """The bang-bang law with its voltage magnitude set at every foot apex (see the module
    docstring). The branch is ``(bang-bang branch, voltage magnitude [V], height-error sum
    [m])``."""

    name: ClassVar[str] = "apex-regulator"
    parameters_size: ClassVar[int] = BangBang.parameters_size
    guard_names: ClassVar[tuple[str, ...]] = BangBang.guard_names
    hopper_events: ClassVar[frozenset[str]] = frozenset({"apex"})
    requested_height_m: float
    nominal_voltage_V: float
    max_voltage_V: float
    apex_section: tuple[float, ...]
    gains: tuple[float, ...]
    #: the section coordinates' rows in the state, and the apex height's gradient in them
    section_rows: tuple[int, ...]
    height_row: tuple[float, ...]
    #: the rows of what the bang-bang law reads (:data:`~leap_opt.control.controllers.STROKE`)
    law_rows: tuple[int, ...]

    def guards(self, system: HybridSystem, p: ca.SX) -> ca.SX:
        """The bang-bang law's guards."""
        return BangBang().guards(system, p)

    def initial_branch(self, model: Model, x: np.ndarray) -> Hashable:
        """Eq (6) at ``x``, the nominal voltage, no error summed yet."""
        return (BangBang().initial_branch(model, x[list(self.law_rows)]),
                self.nominal_voltage_V, 0.0)

    def after_event(self, index: int, x: np.ndarray, branch: Hashable) -> Hashable:
        """The bang-bang law's switch; the hop's voltage is kept."""
        law, volts, integral = branch
        return (BangBang().after_event(index, x[list(self.law_rows)], law), volts, integral)

    def after_hopper_event(self, kind: str, time_s: float, x: np.ndarray,
                           branch: Hashable) -> Hashable:
        """At a foot apex: the next hop's voltage from the measured apex state."""
        if kind != "apex":
            return branch
        law, _, integral = branch
        deviation = x[list(self.section_rows)] - np.array(self.apex_section)
        gains, n_s = np.array(self.gains), len(self.section_rows)
        volts = self.nominal_voltage_V - gains[:n_s] @ deviation - gains[n_s] * integral
        integral += float(np.array(self.height_row) @ deviation)
        return (law, float(np.clip(volts, 0.0, self.max_voltage_V)), integral)

    def voltage(self, model: Model, branch: Hashable) -> float:
        """The bang-bang branch times this hop's voltage magnitude [V]."""
        law, volts, _ = branch
        return law * volts

    def parameters(self, model: Model, branch: Hashable) -> tuple[float, ...]:
        """The bang-bang guards' parameters."""
        return BangBang().parameters(model, branch[0])


def design_apex_regulator(model: Model, requested_height_m: float,
                          height_weight: float = 1e6, integral_weight: float = 1e6,
                          voltage_weight: float = 1.0,
                          integration: Integration | None = None) -> ApexRegulator:
    """Design the regulator for ``model`` to hold ``requested_height_m`` [m].

    Parameters
    ----------
    model : Model
        The design model; its ``coil.max_voltage_V`` is the supply the regulator may use.
    requested_height_m : float
        The apex foot clearance to hold [m].
    height_weight, integral_weight, voltage_weight : float
        LQR weights per hop on the height error [1/m^2], its running sum [1/m^2] and the
        voltage change [1/V^2].
    integration : Integration, optional
        How the design's periodic orbits integrate.

    Raises
    ------
    InfeasibleError
        If the bang-bang law cannot reach the height within the supply voltage (nor hop as low
        as it from 30 % of it).
    ValueError
        If it has no stable orbit there.
    """
    supply = model.coil.max_voltage_V

    @functools.cache
    def orbit_at(volts: float) -> Orbit:
        # each voltage's orbit once: the checks' ends are brentq's too, its last point the
        # root, whose orbit (with the gradient in the voltage) the gains come from
        return periodic_orbit(with_fields(model, {_VOLTAGE_FIELD: volts}),
                              gradient_fields=(_VOLTAGE_FIELD,), integration=integration)

    def height(volts: float) -> float:
        return orbit_at(volts).apex_height_m

    highest = height(supply)
    if not requested_height_m < highest:
        raise InfeasibleError(f"requested height {1000 * requested_height_m:.4g} mm is out of "
                              f"reach: the bang-bang law at {supply:g} V hops "
                              f"{1000 * highest:.2f} mm")
    lowest = 0.3 * supply
    if height(lowest) > requested_height_m:
        raise InfeasibleError(f"requested height {1000 * requested_height_m:.4g} mm is below "
                              f"what {lowest:g} V gives ({1000 * height(lowest):.2f} mm)")
    nominal = brentq(lambda v: height(v) - requested_height_m, lowest, supply, xtol=1e-6)
    orbit = orbit_at(nominal)
    if not orbit.stable:
        raise ValueError(f"no stable bang-bang orbit at {nominal:.4g} V: {orbit.message}")
    a, b, height_row = orbit.return_map_jacobian, orbit.field_jacobian, orbit.height_on_section
    n_s = a.shape[0]
    a_aug = np.block([[a, np.zeros((n_s, 1))], [height_row[None, :], np.ones((1, 1))]])
    b_aug = np.vstack([b, np.zeros((1, 1))])
    q = np.zeros((n_s + 1, n_s + 1))
    q[:n_s, :n_s] = height_weight * np.outer(height_row, height_row)
    q[n_s, n_s] = integral_weight
    import control  # here, not at start-up: see leap_opt.control.servo
    gains, _, _ = control.dlqr(a_aug, b_aug, q, [[voltage_weight]])
    rows = orbit.section.rows
    section = tuple(float(orbit.apex_state[i]) for i in rows)
    system = shape_of(model).system(BangBang.parameters_size)
    law_rows = tuple(system.state_index(name) for name in BangBang.reads)
    return ApexRegulator(requested_height_m, float(nominal), supply, section,
                         tuple(map(float, np.ravel(gains))), rows, tuple(map(float, height_row)),
                         law_rows)


@dataclass(frozen=True)
class SampledApexLaw(SampledLaw):
    """The apex regulator on the board's readings (see the module docstring): the sampled
    bang-bang law (its :class:`~leap_opt.control.servo.SampledLaw` fields, no servo) times the
    hop's voltage, set once a flight from the apex the rail's and the stroke's counters read.

    ``section_reads`` are the positions in the regulator's section of the torso's height (read
    by the rail's encoder) and of the stroke (by the stroke's); the other coordinates are taken
    at the orbit's apex. Build it with :func:`sampled_apex_regulator`.
    """

    regulator: ApexRegulator | None = None
    section_reads: tuple[int, int] = (0, 1)

    def __post_init__(self) -> None:
        if self.regulator is None or self.servo is not None:
            raise ValueError("the sampled apex regulator needs a regulator and no servo")
        self.require_rail("the sampled apex regulator")

    def reset(self) -> ApexLawState:
        """At power-up: no sample yet, the nominal voltage, no error summed, no flight."""
        assert self.regulator is not None
        return (None, self.regulator.nominal_voltage_V, 0.0, None, False)

    def section_heights(self, top: int, first: int, last: int) -> tuple[float, float]:
        """The torso's height and the stroke [m] an apex plateau reads: the rail's top count
        and the mean of the stroke's counts at its first and last sample, each at the middle
        of its count (an encoder's count stands for the heights up to the next)."""
        s = self.sensors
        return ((top + 0.5) * s.rail_resolution_m,
                (0.5 * (first + last) + 0.5) * s.stroke_resolution_m)

    def hop_voltage(self, top: int, first: int, last: int,
                    integral_m: float) -> tuple[float, float]:
        """The next hop's voltage [V] (within ``[0, Vmax]``) and the next summed height
        error [m], from an apex plateau (:meth:`section_heights`)."""
        regulator = self.regulator
        assert regulator is not None
        deviation = np.zeros(len(regulator.section_rows))
        heights = self.section_heights(top, first, last)
        for position, height in zip(self.section_reads, heights):
            deviation[position] = height - regulator.apex_section[position]
        gains, n_s = np.array(regulator.gains), len(regulator.section_rows)
        volts = (regulator.nominal_voltage_V - float(gains[:n_s] @ deviation)
                 - gains[n_s] * integral_m)
        integral_m += float(np.array(regulator.height_row) @ deviation)
        return float(min(max(volts, 0.0), regulator.max_voltage_V)), integral_m

    def step(self, state: ApexLawState, encoder_counts: int, adc_code: int,
             rail_counts: int = 0) -> tuple[float, ApexLawState]:
        """One sample on the board's readings (``adc_code`` is not read): the voltage [V] and
        the next state."""
        previous, volts, integral, apex, done = state
        step = self.sensors.stroke_resolution_m
        stroke, moved = self.stroke_reading(previous, encoder_counts)
        direction = bang_bang_branch(self.model, stroke * step, moved * step / self.period_s)
        if direction != OFF:
            apex, done = None, False
        else:
            top = self.rail_reading(rail_counts)
            if apex is None or top > apex[0]:
                apex = (top, stroke, stroke, apex is not None)
            elif top == apex[0]:
                apex = (top, apex[1], stroke, apex[3])
            elif apex[3] and not done:
                volts, integral = self.hop_voltage(*apex[:3], integral)
                done = True
        return direction * volts, (self.kept_counter(encoder_counts), volts, integral, apex,
                                   done)


def sampled_apex_regulator(regulator: ApexRegulator, model: Model, sample_rate_hz: float,
                           sensors: Sensors) -> BoardLoop:
    """The regulator as the board runs it, at ``sample_rate_hz`` [Hz] on ``sensors`` (an
    encoder on the stroke and one on the rail): the board's loop of its
    :class:`SampledApexLaw`.

    Raises
    ------
    ValueError
        If the sensors lack an encoder, or the regulator's section has no torso height or no
        stroke.
    """
    system = shape_of(model).system(BangBang.parameters_size)
    rows = list(regulator.section_rows)
    try:
        reads = tuple(rows.index(system.state_index(name)) for name in (RAIL_READS, STROKE[0]))
    except ValueError:
        raise ValueError(f"the regulator's section has no {RAIL_READS} or {STROKE[0]}, "
                         "which the board's encoders read") from None
    law = SampledApexLaw(model, sample_rate_hz, sensors, None, regulator, reads)
    return BoardLoop(model, sample_rate_hz, sensors, board_law=law)
