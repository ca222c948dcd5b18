"""A sampled current (force) servo for the voice coil, designed with python-control, and the
sampled control loop that runs it in the hybrid simulator.

Plant (eq 2): ``L dI/dt = V - R I - e`` with the back-EMF ``e = Kb q2'`` a *measured*
disturbance; the force is ``F = Kf I``. The design discretises the plant with a zero-order hold
(``control.c2d``), appends the running sum of the current error (integral action) and takes the
gains from ``control.dlqr``. The law feeds forward the resistive drop and the back-EMF (and the
bearing stiction, Table II averages, -0.34 / +0.35 N, by the sign of the stroke rate), and
its feedback acts on the difference between the measured current and a *reference model*, the
nominal plant's own response to that feed-forward: with the design resistance the feedback
then has nothing to do and a step settles as the coil itself does, without the overshoot an
integrator winding up on the transient would add; with another resistance the integral action
removes the error. The law saturates at +-Vmax and stops integrating while saturated
(anti-windup).

What L/R = 0.32 ms against a 1-ms sample means: the plant's discrete pole is
``exp(-R T / L) = 0.044``, so the current all but settles within one sample by itself; the loop
cannot be faster than that sample, and its real work is the integral action, which removes the
error a wrong resistance leaves in the feed-forward (the coil heats up in use).

:class:`SampledLoop` runs an outer law (the paper's bang-bang voltage law, or the same law as
force commands through the servo) at the sample instants of the simulator's clock, on
measurements from :class:`Sensors` (encoder quantisation with the paper's counts, quadrature,
current-sensor noise and bias, seeded; :mod:`leap_opt.control.sensors`), and holds its voltage
until the next sample. Its law is :class:`SampledLaw`, which also runs on the board's integer
readings (:class:`BoardLoop`, and the C law :mod:`leap_opt.embedded` exports).
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, TypeAlias

import casadi as ca
import numpy as np

from .controllers import STROKE, bang_bang_branch
from .sensors import RAIL_READS, STROKE_COUNTS_PER_M, CurrentAdc, Sensors
from ..hoppers.leap.model import Model

if TYPE_CHECKING:
    import control

    from ..core.system import HybridSystem

    #: The board law's state (a name for annotations): the previous sample's counter reading
    #: (None before the first) and the servo's (the summed current error and the reference
    #: model's current [A]).
    LawState: TypeAlias = tuple[int | None, tuple[float, float]]

# python-control (and the scipy.signal it loads) takes about half a second to import: it is
# imported where a design or a frequency response needs it, not by every command at start-up.

#: Table II: average breakaway stiction of the bearing [N], compressing and extending.
STICTION_N = (-0.34, 0.35)


@dataclass(frozen=True)
class CurrentServo:
    """A discrete current servo with integral action (see the module docstring).

    Attributes
    ----------
    sample_time_s : float
        Sample period T [s].
    resistance_ohm, inductance_H, force_constant_N_A, max_voltage_V : float
        The design model's coil.
    plant_matrices : tuple of ndarray
        ``(A, B, C, D)`` of the zero-order-hold discretised plant (:attr:`plant`).
    gains : ndarray, shape (2,)
        ``K`` of ``V = V_ff - K [I - I_m, z]`` [V/A], ``I_m`` the reference model's current,
        ``z`` the summed error [A].
    poles : ndarray
        Closed-loop poles of the augmented loop (inside the unit circle).
    riccati : ndarray
        The solution of the discrete Riccati equation (from ``control.dlqr``).
    stiction_feedforward : bool
        Whether the stiction of Table II is fed forward.
    """

    sample_time_s: float
    resistance_ohm: float
    inductance_H: float
    force_constant_N_A: float
    max_voltage_V: float
    plant_matrices: tuple[np.ndarray, ...]
    gains: np.ndarray
    poles: np.ndarray
    riccati: np.ndarray
    stiction_feedforward: bool = True

    @property
    def plant(self) -> control.StateSpace:
        """The zero-order-hold discretised plant: state I [A], inputs (V, e) [V], output F
        [N]. (The servo keeps its matrices, so that it pickles for worker processes.)"""
        import control
        return control.ss(*self.plant_matrices, self.sample_time_s)

    @property
    def augmented(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` of the error dynamics ``[I - I_m, z]`` under the voltage input."""
        a, b = float(self.plant_matrices[0][0, 0]), float(self.plant_matrices[1][0, 0])
        return np.array([[a, 0.0], [1.0, 1.0]]), np.array([[b], [0.0]])

    @property
    def closed_loop(self) -> control.StateSpace:
        """The error dynamics under the feedback (its poles are :attr:`poles`)."""
        import control
        a_aug, b_aug = self.augmented
        return control.ss(a_aug - b_aug @ self.gains[None, :], b_aug, np.eye(2),
                          np.zeros((2, 1)), self.sample_time_s)

    @property
    def model_pole(self) -> float:
        """The reference model's pole, ``exp(-R T / L)``: how much of a current step is still
        missing after one sample."""
        return float(self.plant_matrices[0][0, 0])

    def voltage(self, current_ref_A: float, current_A: float, emf_V: float,
                state: tuple[float, float]) -> tuple[float, tuple[float, float]]:
        """The saturated voltage [V] for one sample, and the next ``state`` (the summed error
        and the reference model's current [A]; conditional integration: the sum is held while
        the voltage saturates)."""
        integral, model_current = state
        error = current_A - model_current
        feedforward = self.resistance_ohm * current_ref_A + emf_V
        unsaturated = feedforward - self.gains[0] * error - self.gains[1] * integral
        volts = min(max(unsaturated, -self.max_voltage_V), self.max_voltage_V)
        if volts == unsaturated:
            integral += error
        # the nominal coil's response to the voltage applied, less its back-EMF
        a = self.model_pole
        model_current = a * model_current + (1 - a) * (min(max(
            feedforward, -self.max_voltage_V), self.max_voltage_V) - emf_V) / self.resistance_ohm
        return volts, (integral, model_current)

    def current_reference(self, force_N: float, stroke_rate_m_s: float) -> float:
        """The current [A] for a force [N], with the stiction feed-forward by the stroke's
        direction of motion."""
        if self.stiction_feedforward and stroke_rate_m_s != 0.0:
            force_N -= STICTION_N[0] if stroke_rate_m_s < 0 else STICTION_N[1]
        return force_N / self.force_constant_N_A

    def step(self, current_ref_A: float, samples: int, resistance_ohm: float | None = None,
             emf_V: float = 0.0, emf_error_V: float = 0.0) -> np.ndarray:
        """Force [N] after each of ``samples`` samples from rest, tracking ``current_ref_A``
        on the exact zero-order-hold plant with coil resistance ``resistance_ohm`` (the design
        value by default: pass another for a mismatch) and a constant back-EMF ``emf_V`` as
        measured, the coil's own being ``emf_error_V`` more (an unmeasured disturbance, from a
        wrong Kb, say) [V]."""
        r = self.resistance_ohm if resistance_ohm is None else resistance_ohm
        a = math.exp(-r * self.sample_time_s / self.inductance_H)
        current, state, forces = 0.0, (0.0, 0.0), np.empty(samples)
        for k in range(samples):
            volts, state = self.voltage(current_ref_A, current, emf_V, state)
            current = a * current + (1 - a) / r * (volts - emf_V - emf_error_V)
            forces[k] = self.force_constant_N_A * current
        return forces

    def report(self) -> dict[str, Any]:
        """The design figures a person checks: gains, closed-loop poles (magnitudes), the
        reference model's pole, the bandwidth [Hz], and the samples a 2.5-N force step takes
        to stay within 2 % at the design resistance, at +-20 % and with a 1-V back-EMF the loop
        is not told of (a disturbance)."""
        reference = 2.5 / self.force_constant_N_A

        def settle(**plant: float) -> int:
            forces = self.step(reference, 300, **plant)
            outside = np.nonzero(np.abs(forces - 2.5) > 0.02 * 2.5)[0]
            return int(outside[-1]) + 2 if outside.size else 1

        return {"sample_rate_hz": 1.0 / self.sample_time_s, "gains": self.gains.tolist(),
                "poles": np.abs(self.poles).tolist(), "coil_pole": self.model_pole,
                "bandwidth_hz": self.bandwidth_hz(),
                "step_samples_within_2pct": {
                    "nominal": settle(), "R+20%": settle(resistance_ohm=1.2 * self.resistance_ohm),
                    "R-20%": settle(resistance_ohm=0.8 * self.resistance_ohm),
                    "emf_disturbance_1V": settle(emf_error_V=1.0)}}

    def bandwidth_hz(self, points: int = 2000) -> float:
        """-3 dB bandwidth [Hz] of the unsaturated response to the current reference (the
        reference model, as the loop follows it exactly at the design resistance): the first
        frequency up to Nyquist where the gain falls to 1/sqrt(2) of its DC value, else the
        Nyquist frequency. With L/R well under the sample period (the paper's coil at 1 kHz)
        it is the Nyquist frequency: the loop is as fast as its sampling; how fast it removes
        a resistance error is the integral action's, see :meth:`step`."""
        import control
        a = self.model_pole
        response = control.ss([[a]], [[1 - a]], [[1.0]], [[0.0]], self.sample_time_s)
        nyquist = 0.5 / self.sample_time_s
        omega = 2 * np.pi * np.linspace(nyquist / points, nyquist, points) * (1 - 1e-9)
        gain = np.abs(response.frequency_response(omega).complex).ravel()
        below = np.nonzero(gain < gain[0] / math.sqrt(2))[0]
        return float(omega[below[0]] / (2 * np.pi)) if below.size else nyquist


def design_current_servo(model: Model, sample_rate_hz: float = 1000.0,
                         current_weight: float = 1.0, integral_weight: float = 0.05,
                         voltage_weight: float = 1e-3,
                         stiction_feedforward: bool = True) -> CurrentServo:
    """Design the current servo for ``model``'s coil by LQR on the discretised plant.

    Parameters
    ----------
    model : Model
        The design model (its nominal force constant is used).
    sample_rate_hz : float
        Loop rate [Hz]; the paper's hardware ran at 1 kHz.
    current_weight, integral_weight, voltage_weight : float
        LQR weights on the current error [1/A^2], on its running sum [1/A^2] and on the
        voltage [1/V^2].
    stiction_feedforward : bool
        Feed the Table II stiction forward.
    """
    if not sample_rate_hz > 0:
        raise ValueError(f"sample_rate_hz must be > 0, got {sample_rate_hz}")
    import control
    coil = model.coil
    r, ell, kf = coil.resistance_ohm, coil.inductance_H, coil.force_constant_N_A
    plant = control.c2d(control.ss([[-r / ell]], [[1 / ell, -1 / ell]], [[kf]], [[0.0, 0.0]]),
                        1.0 / sample_rate_hz, method="zoh")
    a, b = float(plant.A[0, 0]), float(plant.B[0, 0])
    a_aug, b_aug = np.array([[a, 0.0], [1.0, 1.0]]), np.array([[b], [0.0]])
    gains, riccati, poles = control.dlqr(a_aug, b_aug, np.diag([current_weight, integral_weight]),
                                         [[voltage_weight]])
    matrices = tuple(np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
    return CurrentServo(1.0 / sample_rate_hz, r, ell, kf, coil.max_voltage_V, matrices,
                        np.asarray(gains, dtype=float).ravel(), np.asarray(poles),
                        np.asarray(riccati), stiction_feedforward)




def signed_counts(counts: int, bits: int) -> int:
    """``counts`` modulo ``2**bits`` as a two's-complement number of ``bits`` bits."""
    counts %= 2**bits
    return counts - 2**bits if counts >= 2 ** (bits - 1) else counts


@dataclass(frozen=True)
class SampledLaw:
    """The sampled loops' law, once: eq (6) on the sampled stroke and its rate, as a voltage
    (``servo`` None) or as a force command through the :class:`CurrentServo`.

    :meth:`command` takes the readings in SI units (the simulator's :class:`SampledLoop`);
    :meth:`step` takes the integers the board reads (the encoder's counter, the ADC's code)
    and decodes them as :attr:`sensors` declare, then calls :meth:`command`: the stroke and the
    rate (the difference of two samples' counts over the period, 0 at the first sample after
    :meth:`reset`) are read modulo the counter's wrap-around (as two's-complement numbers of
    its bits); an ADC code beyond the rails is read as the rail. The flight threshold is
    :attr:`threshold_counts`. An exported C law is called as :meth:`step` is.
    """

    model: Model
    sample_rate_hz: float
    sensors: Sensors
    servo: CurrentServo | None = None

    @property
    def period_s(self) -> float:
        """The sample period [s]."""
        return 1.0 / self.sample_rate_hz

    def command(self, q2_m: float, rate_m_s: float, current_A: float,
                servo_state: tuple[float, float]) -> tuple[float, float, tuple[float, float]]:
        """The voltage [V], the force command [N] (0 without a servo) and the servo's next
        state, at a stroke ``q2_m`` [m] moving at ``rate_m_s`` [m/s] with the coil current
        measured as ``current_A`` [A]."""
        direction = bang_bang_branch(self.model, q2_m, rate_m_s)
        vmax = self.model.coil.max_voltage_V
        if self.servo is None:
            return direction * vmax, 0.0, servo_state
        force = direction * self.servo.force_constant_N_A * vmax / self.servo.resistance_ohm
        current_ref = self.servo.current_reference(force, rate_m_s) if direction else 0.0
        emf = self.servo.force_constant_N_A * rate_m_s
        volts, servo_state = self.servo.voltage(current_ref, current_A, emf, servo_state)
        return volts, float(force), servo_state

    @property
    def threshold_counts(self) -> int:
        """The flight threshold in counts: the stroke is above it (eq (6): off) exactly when
        its counts exceed this number, the most counts whose stroke is not above it."""
        step = self.sensors.stroke_resolution_m
        threshold = self.model.controller.flight_threshold_m
        counts = math.floor(threshold / step)
        while counts * step > threshold:
            counts -= 1
        while (counts + 1) * step <= threshold:
            counts += 1
        return counts

    def reset(self) -> LawState:
        """The state at power-up: no sample yet, the servo at rest."""
        return (None, (0.0, 0.0))

    def stroke_reading(self, previous: int | None, encoder_counts: int) -> tuple[int, int]:
        """The stroke [counts from its zero] and its change since the ``previous`` sample's
        counter reading [counts] (0 without one), both through the counter's wrap-around."""
        sensors, bits = self.sensors, self.sensors.encoder_bits
        moved = 0 if previous is None else signed_counts(encoder_counts - previous, bits)
        return signed_counts(encoder_counts - sensors.encoder_zero_counts, bits), moved

    def kept_counter(self, encoder_counts: int) -> int:
        """The stroke's counter as the state keeps it for the next sample's change (its low
        ``encoder_bits`` bits)."""
        return encoder_counts % 2**self.sensors.encoder_bits

    def rail_reading(self, rail_counts: int) -> int:
        """The torso's height [counts from its zero] the rail's counter reads, through its
        wrap-around."""
        sensors = self.sensors
        return signed_counts(rail_counts - sensors.rail_zero_counts, sensors.rail_bits)

    def require_rail(self, law: str) -> None:
        """``ValueError`` (``sensors: ...``) unless the sensors have the stroke's and the
        rail's encoders, which ``law`` (its name) reads."""
        if self.sensors.stroke_resolution_m == 0.0 or self.sensors.rail_resolution_m == 0.0:
            raise ValueError(f"sensors: {law} reads the stroke's and the rail's encoders "
                             "(stroke_counts_per_m, rail_counts_per_m)")

    def step(self, state: LawState, encoder_counts: int, adc_code: int,
             rail_counts: int = 0) -> tuple[float, LawState]:
        """One sample on the board's readings: the voltage [V] and the next state.
        ``adc_code`` is read only by the servo (which needs :attr:`Sensors.adc`),
        ``rail_counts`` by none of them (the subclasses that read the height do)."""
        previous, servo_state = state
        sensors = self.sensors
        step = sensors.stroke_resolution_m
        stroke, moved = self.stroke_reading(previous, encoder_counts)
        q2, rate = stroke * step, moved * step / self.period_s
        current = 0.0
        if self.servo is not None:
            assert sensors.adc is not None, "the servo reads the current through an ADC"
            current = sensors.adc.current(min(max(adc_code, 0), sensors.adc.max_code))
        volts, _, servo_state = self.command(q2, rate, current, servo_state)
        return volts, (self.kept_counter(encoder_counts), servo_state)


class BoardLaw(Protocol):
    """A law on the board's readings: :class:`SampledLaw`, or an exported C law."""

    def reset(self) -> Hashable:
        """The state at power-up."""

    def step(self, state: Any, encoder_counts: int, adc_code: int,
             rail_counts: int = 0) -> tuple[float, Any]:
        """The voltage [V] for one sample, and the next state: the stroke's counter, the ADC's
        code and the rail's counter (each law reads the ones it needs)."""


@dataclass(frozen=True)
class SampledLoop:
    """A sampled controller for the simulator: the paper's bang-bang law at the sample instants,
    as voltages (``servo`` None) or as force commands through a :class:`CurrentServo`, with a
    zero-order hold.

    The branch is ``(sample, voltage [V], servo state, measured stroke [m], force command [N])``
    (the command is 0 without a servo). Sample ``k`` is taken at ``phase_s + k T`` [s]; the
    voltage is 0 before the first.
    """

    name: ClassVar[str] = "sampled"
    parameters_size: ClassVar[int] = 0
    guard_names: ClassVar[tuple[str, ...]] = ()
    hopper_events: ClassVar[frozenset[str]] = frozenset()
    #: what the sensors measure: the stroke [m], its rate [m/s] (the exact rate, for the first
    #: sample and without an encoder) and the coil current [A]
    reads: ClassVar[tuple[str, ...]] = (*STROKE, "current_A")
    model: Model
    sample_rate_hz: float = 1000.0
    sensors: Sensors = Sensors()
    servo: CurrentServo | None = None
    phase_s: float = 0.0
    #: the law it runs (made from the fields above)
    law: SampledLaw = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.phase_s < self.period_s:
            raise ValueError(f"phase_s must be in [0, {self.period_s:g}) s, got {self.phase_s}")
        object.__setattr__(self, "law", SampledLaw(self.model, self.sample_rate_hz,
                                                   self.sensors, self.servo))

    @property
    def period_s(self) -> float:
        """The sample period [s]."""
        return 1.0 / self.sample_rate_hz

    def guards(self, system: HybridSystem, p: ca.SX) -> ca.SX:
        """None: the loop acts on the clock."""
        return ca.SX(0, 1)

    def initial_branch(self, model: Model, x: np.ndarray) -> Hashable:
        """Sample 0 is taken at ``phase_s`` (by the first time event; at once for 0)."""
        return (-1, 0.0, (0.0, 0.0), self.sensors.stroke(float(x[0])), 0.0)

    def after_event(self, index: int, x: np.ndarray, branch: Hashable) -> Hashable:
        """Unreachable (no guards)."""
        return branch

    def next_time_event(self, branch: Hashable) -> float:
        """The next sample instant."""
        return self.phase_s + (branch[0] + 1) * self.period_s

    def after_time_event(self, time_s: float, x: np.ndarray, branch: Hashable) -> Hashable:
        """Sample, run the law, hold the new voltage."""
        sample, _, state, previous, _ = branch
        sample += 1
        q2 = self.sensors.stroke(float(x[0]))
        exact_rate = self.sensors.stroke_resolution_m == 0.0 or sample == 0
        rate = float(x[1]) if exact_rate else (q2 - previous) / self.period_s
        current = 0.0 if self.servo is None else self.sensors.current(float(x[2]), sample)
        volts, force, state = self.law.command(q2, rate, current, state)
        return (sample, volts, state, q2, force)

    def after_hopper_event(self, kind: str, time_s: float, x: np.ndarray,
                           branch: Hashable) -> Hashable:
        """The loop does not hear the hopper's events."""
        return branch

    def voltage(self, model: Model, branch: Hashable) -> float:
        """The held voltage [V]."""
        return branch[1]

    def force_command(self, branch: Hashable) -> float:
        """The force [N] the servo was asked for at the branch's sample (0 without a servo)."""
        return branch[4]

    def parameters(self, model: Model, branch: Hashable) -> tuple[float, ...]:
        """None."""
        return ()


@dataclass(frozen=True)
class BoardLoop(SampledLoop):
    """The sampled loop as the board runs it: at each sample the encoder's counter and the
    ADC's code (:meth:`Sensors.encoder_counts`, :meth:`Sensors.adc_code`; 0 without a servo)
    go to ``board_law``'s ``step`` (by default the Python :class:`SampledLaw`; an exported C
    law has the same ``reset`` and ``step``), with the rail's counter
    (:meth:`Sensors.rail_counts`; 0 without a rail encoder). The sensors need an encoder, and
    an ADC for the servo. The branch is ``(sample, voltage [V], law state, measured stroke [m],
    0)`` (the board's law gives no force command).
    """

    name: ClassVar[str] = "board"
    #: what the board's sensors read: the stroke, its rate, the current, the torso's height
    reads: ClassVar[tuple[str, ...]] = (*SampledLoop.reads, RAIL_READS)
    board_law: BoardLaw | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sensors.stroke_resolution_m == 0.0:
            raise ValueError("the board reads an encoder: sensors.stroke_counts_per_m is None")
        if self.servo is not None and self.sensors.adc is None:
            raise ValueError("the board's servo reads the current through an ADC: sensors.adc "
                             "is None")
        if self.board_law is None:
            object.__setattr__(self, "board_law", self.law)

    def initial_branch(self, model: Model, x: np.ndarray) -> Hashable:
        """Sample 0 is taken at ``phase_s``; the law's state is its :meth:`reset`."""
        assert self.board_law is not None
        return (-1, 0.0, self.board_law.reset(), self.sensors.stroke(float(x[0])), 0.0)

    def after_time_event(self, time_s: float, x: np.ndarray, branch: Hashable) -> Hashable:
        """Read the counter and the ADC, run the board's law, hold the new voltage."""
        assert self.board_law is not None
        sample, _, state, _, _ = branch
        sample += 1
        counts = self.sensors.encoder_counts(float(x[0]))
        code = 0 if self.servo is None else self.sensors.adc_code(float(x[2]), sample)
        rail = (self.sensors.rail_counts(float(x[3])) if self.sensors.rail_resolution_m
                else 0)
        volts, state = self.board_law.step(state, counts, code, rail)
        return (sample, float(volts), state, self.sensors.stroke(float(x[0])), 0.0)


__all__ = ["BoardLaw", "BoardLoop", "CurrentAdc", "CurrentServo", "STICTION_N",
           "STROKE_COUNTS_PER_M", "SampledLaw", "SampledLoop", "Sensors", "design_current_servo",
           "signed_counts"]
