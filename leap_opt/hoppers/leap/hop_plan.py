"""The LEAP hopper's plan of an optimal hop (:mod:`leap_opt.core.hop_plan`).

The hop runs apex to apex through a fixed sequence of phases with free durations:

1. **flight down**, from the apex (foot clearance ``H``) to touchdown. Without flight actuation
   the leg hangs on its extended stop, so the fall is ballistic and exact in closed form:
   touchdown at ``q1 = q2 = max`` with ``q1' = -sqrt(2 g H)``. With flight actuation it is shot
   like the other phases, in the mode without contacts (the coil may retract the leg).
2. **stance**, from touchdown to lift-off, in the ground's mode: the compliant ground of eq (5)
   exactly as the simulator has it (``F = kg d (1 + d'/vmax)``, positive throughout:
   penetration ``d >= 0`` and ``vmax + d' >= 0`` at every node), ending when the ground stops
   pushing (``vmax + d' = 0``, how the simulator's lift-offs happen).
3. **flight up, free leg**, from lift-off until the stroke reaches its extended stop.
4. the **stop impact**, taken as plastic (the foot takes the torso's velocity, momentum is
   kept), then the **locked ascent**, ballistic and closed form, to the next apex.

Why this plan: the stroke stops and the ground are stiff, nearly plastic contacts
(``kg d / vmax`` ~ 1400 N s/m at 1 mm). Integrating them inside a shooting interval made
IPOPT crawl or stall (their force law is only continuous, and the leg *rests* on the extended
stop in flight, right at the kink). So the stops are state constraints (the stroke stays within
``[min, max]`` at every node) with a plastic impact where the leg must hit the extended stop,
and the ground is the exact compliant law in stance, where it is smooth; no phase is shot in a
stop's mode. The answer is judged by the full hybrid simulator
(:func:`~leap_opt.optimal.solve.replay`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from ...core.hop_plan import Closing, Opening, ShootingPhase
from ...core.hopper import hopper_of
from ...core.hybrid import HybridRun
from .dynamics import (PARAMETER_FIELDS, STATE_NAMES, ModelShape, State, dynamics,
                       physical_parameters)
from .model import Model

#: The stroke's scale in the problem's constraints [m].
_STROKE_SCALE = 0.01


def locked_ascent_speed(m1: Any, m2: Any, v1: Any, v2: Any) -> Any:
    """The torso's and foot's common velocity [m/s] after the plastic impact on the extended
    stop (momentum kept), from the torso's rate ``v1`` and the stroke's ``v2`` before it (masses
    [kg]; numbers or CasADi expressions)."""
    return (m1 * v1 + m2 * (v1 - v2)) / (m1 + m2)


def _event_time(run: HybridRun, kind: str, after: float = -1.0, last: bool = False) -> float:
    times = [e.time_s for e in run.events if e.kind == kind and e.time_s > after]
    if not times:
        return math.nan
    return times[-1] if last else times[0]


class LeapHopPlan:
    """The plan of the module docstring (one instance, :data:`PLAN`)."""

    state_scales: Mapping[str, float] = {"q1_m": 0.01, "q2_m": 0.01, "q1_dot_m_s": 1.0,
                                         "q2_dot_m_s": 1.0, "current_A": 1.0}
    #: the states' scales, but the current error counts one unit of cost at 10 A
    tracking_scales: Mapping[str, float] = {**state_scales, "current_A": 10.0}
    current, supplied, copper, magnetic = "current_A", "electrical_in_J", "copper_loss_J", \
        "magnetic"
    max_input, resistance = "coil.max_voltage_V", "coil.resistance_ohm"
    designable = (*PARAMETER_FIELDS, "coil.max_voltage_V")

    def phases(self, flight_actuation: bool) -> tuple[ShootingPhase, ...]:
        """Stance in the ground's mode (graded), the free leg's flight up (powered with flight
        actuation), and with flight actuation the flight down first."""
        stance = ShootingPhase("stance", (("ground_contact", 1.0),), powered=True, graded=True)
        flight_up = ShootingPhase("flight_up", powered=None)
        if flight_actuation:
            return ShootingPhase("flight_down", powered=True), stance, flight_up
        return stance, flight_up

    def parameters(self, model: Model, design: Mapping[str, Any]) -> Any:
        """:func:`~leap_opt.hoppers.leap.dynamics.physical_parameters` with the design's
        variables."""
        return physical_parameters(model, design)

    def converted_power(self, shape: ModelShape) -> ca.SX:
        """``Kb(q2) q2' I`` [W] in the symbols of ``shape``'s system."""
        dyn = dynamics(shape, 0)
        return dyn.back_emf_constant * dyn.x[State.CURRENT] * dyn.x[State.Q2_DOT]

    def begin(self, nlp: Any) -> Opening:
        """The apex state (flight actuation), or the touchdown after the ballistic fall."""
        q_max = nlp.field("stroke.max_m")
        if nlp.problem.flight_actuation:
            return Opening(ca.vertcat(nlp.height + q_max, q_max, 0, 0, 0, 0, 0))
        opti, g = nlp.opti, nlp.field("gravity_m_s2")
        speed = nlp.own["touchdown_speed"] = opti.variable()
        opti.subject_to(speed >= 0)
        opti.subject_to(speed ** 2 == 2 * g * nlp.height)
        return Opening(ca.vertcat(q_max, q_max, -speed, 0, 0, 0, 0),
                       before=("flight_down", speed / g))

    def constrain(self, nlp: Any, phase: ShootingPhase, x: Any) -> None:
        """The stroke between its stops at every node; in stance the ground pushing, until it
        stops; the flight up ending on the extended stop, the flight down at touchdown above
        the ground."""
        opti, s = nlp.opti, _STROKE_SCALE
        q_min, q_max = nlp.field("stroke.min_m"), nlp.field("stroke.max_m")
        q1, q2, v1, v2 = x[State.Q1, :], x[State.Q2, :], x[State.Q1_DOT, :], x[State.Q2_DOT, :]
        n = x.shape[1]
        if phase.name == "stance":
            v_ground = nlp.field("ground.max_relaxation_speed_m_s")
            opti.subject_to(opti.bounded(q_min / s, q2 / s, q_max / s))
            opti.subject_to(ca.vec(q2 - q1) / s >= 0)  # the ground pushes: d >= 0 ...
            rate = (v_ground + v2 - v1) / v_ground  # ... and vmax + d' >= 0
            opti.subject_to(ca.vec(rate[:-1]) >= 0)
            opti.subject_to(rate[-1] == 0)  # lift-off
        elif phase.name == "flight_up":
            if n > 1:  # (the last node is on the stop by the phase's end condition)
                opti.subject_to(opti.bounded(q_min / s, ca.vec(q2[:-1]) / s,
                                             q_max / s))
            opti.subject_to((q2[-1] - q_max) / s == 0)  # the stroke reaches its stop
        else:
            opti.subject_to(opti.bounded(q_min / s, ca.vec(q2) / s, q_max / s))
            if n > 1:
                opti.subject_to(ca.vec(q1[:-1] - q2[:-1]) / s >= 0)  # above the ground
            opti.subject_to((q1[-1] - q2[-1]) / s == 0)  # touchdown

    def finish(self, nlp: Any, end: Any) -> Closing:
        """The plastic stop impact (the foot takes the common velocity, momentum is kept), the
        locked ascent; the current left at the lock decays unpowered, its field's energy to
        copper."""
        q1, q2, v1, v2, current = (end[i] for i in State)
        m1, m2, g = (nlp.field(f) for f in ("torso_mass_kg", "foot_mass_kg", "gravity_m_s2"))
        ascent = locked_ascent_speed(m1, m2, v1, v2)
        nlp.opti.subject_to(ascent >= 0)
        return Closing(apex_height=q1 - q2 + ascent ** 2 / (2 * g),
                       after=("locked_ascent", ascent / g),
                       copper_left_J=0.5 * nlp.field("coil.inductance_H") * current ** 2)

    def phase_times(self, run: HybridRun) -> dict[str, tuple[float, float]]:
        """Apex to touchdown, touchdown to the last lift-off, then to the extended stop."""
        touchdown = _event_time(run, "touchdown")
        liftoff = _event_time(run, "lift-off", last=True)
        lock = _event_time(run, "max_stop_contact", after=liftoff)
        lock = liftoff if math.isnan(lock) else lock
        return {"flight_down": (0.0, touchdown), "stance": (touchdown, liftoff),
                "flight_up": (liftoff, lock)}

    def guess(self, nlp: Any, run: HybridRun) -> None:
        """The hop's apex height, and the touchdown speed of a fall from it."""
        apex_height = float(self.height(run.final.x[:len(STATE_NAMES)]))
        nlp.opti.set_initial(nlp.height, apex_height)
        if not nlp.problem.flight_actuation:
            nlp.opti.set_initial(nlp.own["touchdown_speed"],
                                 math.sqrt(2 * nlp.model.gravity_m_s2 * apex_height))

    def apex_state(self, model: Model, height_m: float) -> np.ndarray:
        """At rest on the extended stop, ``height_m`` above the ground (the rest of the state
        as its kind starts it)."""
        x = hopper_of(model).start(model)
        x[:2] = height_m + model.stroke.max_m, model.stroke.max_m
        return x

    def height(self, states: np.ndarray) -> np.ndarray:
        """``q1 - q2`` [m]."""
        return states[State.Q1] - states[State.Q2]

    def closed_form(self, hop: Any, model: Model, points: int
                    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The ballistic fall (without flight actuation) and the locked ascent: the leg on its
        extended stop, no current."""
        g, q_max, d = model.gravity_m_s2, model.stroke.max_m, hop.durations_s

        def ballistic(t0: float, duration: float, y0: float, v0: float
                      ) -> tuple[np.ndarray, np.ndarray]:
            tau = np.linspace(0.0, duration, points)
            states = np.zeros((len(STATE_NAMES), points))
            states[State.Q2] = q_max
            states[State.Q1] = q_max + y0 + v0 * tau - 0.5 * g * tau ** 2
            states[State.Q1_DOT] = v0 - g * tau
            return t0 + tau, states

        pieces = {}
        if all(p.name != "flight_down" for p in hop.phases):
            pieces["flight_down"] = ballistic(0.0, d["flight_down"], hop.height_m, 0.0)
        lock = hop.phases[-1]
        q1, q2, v1, v2, _ = lock.nodes[:, -1]
        ascent = locked_ascent_speed(model.torso_mass_kg, model.foot_mass_kg, v1, v2)
        pieces["locked_ascent"] = ballistic(lock.node_times_s[-1], d["locked_ascent"], q1 - q2,
                                            ascent)
        return pieces

    def period_line(self, durations_s: Mapping[str, float]) -> str:
        """``period ...: fall ..., stance ..., free leg ... (or none), locked ascent ... s``."""
        d = durations_s
        free_leg = (f"free leg {d['flight_up']:.4f}" if d["flight_up"] > 1e-6
                    else "no free leg (lift-off on the extended stop)")
        return (f"fall {d['flight_down']:.4f}, stance {d['stance']:.4f}, {free_leg}, locked "
                f"ascent {d['locked_ascent']:.4f} s")


#: The LEAP hopper's plan.
PLAN = LeapHopPlan()
