"""The series-elastic voice-coil hopper: LEAP's coil, supply, stroke and masses with the spring
moved from beside the coil to below it, declared outside the library as a kind of hopper.

The leg
-------
The coil's moving part, a *slider* of mass ``ms`` [kg], travels against the torso (mass ``m1``,
height ``q1`` [m]) over the stroke ``q2`` [m] (the slider's depth below the torso, between the
hard stops ``q2_min`` and ``q2_max``), and the foot (mass ``m2``) hangs from the slider on the
*series spring* (stiffness ``k`` [N/m], rest length ``l0`` [m], damping ``b`` [N s/m]; linear,
with no solid length: nothing stops it closing). There is no parallel spring. ``q3`` [m] is the
foot's depth below the torso, so the foot is at ``y = q1 - q3``, the slider at ``q1 - q2`` and
the spring's length is ``s = q3 - q2``.

Its equations (forces positive when they push the upper body up and the lower one down):

* coil and stops between torso and slider: ``F = Kf(q2) I + F_min - F_max``; series spring
  between slider and foot: ``S = k (l0 - s) - b s'``; ground ``F_y`` up on the foot;
* torso ``m1 q1'' = F - m1 g``; slider ``ms (q1'' - q2'') = S - F - ms g``; foot
  ``m2 (q1'' - q3'') = F_y - S - m2 g``;
* circuit ``L I' = V - R I - Kb(q2) q2'`` (eq (2)): ``Kb = Kf(q2)`` unless the model gives
  ``coil.back_emf_V_s_m``, as for LEAP (the difference is booked as ``emf_mismatch_J``);
* ground and both stops follow eq (5) (:func:`leap_opt.hoppers.leap.dynamics.contact_force`)
  with LEAP's guards, release speed, rules and flags
  (:data:`leap_opt.hoppers.leap.dynamics.LEAP_RULES`); the apex observer, armed at lift-off,
  records the foot's height where its rate ``q1' - q3'`` turns.

The model is a :class:`leap_opt.hoppers.leap.model.Model` whose ``spring`` is the series spring
(its damping ratio gives ``b = ratio 2 sqrt(k m1)``, as LEAP's) with the slider's mass added; it has
no friction terms and refuses a model with friction. The hop's return map is taken at the foot's
apex, where ``q3' = q1'``: the section keeps ``q1, q2, q3, q1', q2', I``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from leap_opt.hoppers.leap.dynamics import (FRICTION_FORCE_FIELDS, LEAP_FLAGS, LEAP_RULES,
                                            MODE_NAMES, PHYSICAL_NAMES, HopperDynamics, ModelShape,
                                            contact_force, contact_margin, physical_parameters)
from leap_opt.core.hopper import Hopper, register
from leap_opt.hoppers.leap.model import Model, field_value
from leap_opt.schema import check
from leap_opt.core.system import Guard, HybridSystem, Section

STATE_NAMES = ("q1_m", "q2_m", "q3_m", "q1_dot_m_s", "q2_dot_m_s", "q3_dot_m_s", "current_A")
INTEGRAL_NAMES = ("electrical_in_J", "emf_mismatch_J", "copper_loss_J", "damper_loss_J",
                  "contact_loss_J")


@dataclass(frozen=True)
class SeriesElastic(Model):
    """A series-elastic hopper's values: LEAP's (:class:`~leap_opt.hoppers.leap.model.Model`, its
    ``spring`` the series spring) and the slider's mass [kg] (the coil's moving part)."""

    slider_mass_kg: float = field(default=0.1, metadata=check(gt=0))

    def __post_init__(self) -> None:
        super().__post_init__()
        friction = [path for path in FRICTION_FORCE_FIELDS if field_value(self, path)]
        if friction:
            raise ValueError(f"{friction[0]}: the series-elastic hopper models no friction")
        if start_foot_height_m(self) < 0:
            raise ValueError(f"initial.torso_height_m: puts the foot "
                             f"{-start_foot_height_m(self):g} m below the ground (the foot "
                             f"hangs stroke + rest length + sag below the torso)")


def spring_sag_m(model: SeriesElastic) -> float:
    """The series spring's stretch [m] under the hanging foot's weight."""
    return model.foot_mass_kg * model.gravity_m_s2 / model.spring.stiffness_N_m


def start_foot_height_m(model: SeriesElastic) -> float:
    """The foot's height [m] at the start: hanging at rest from the slider at ``stroke_m``."""
    return (model.initial.torso_height_m - model.initial.stroke_m
            - model.spring.rest_length_m - spring_sag_m(model))


@dataclass(frozen=True)
class SeriesShape:
    """What the equations are built for: the number of Kf profile nodes."""

    profile_nodes: int

    def system(self, n_controller: int) -> HybridSystem:
        """The hopper's system with ``n_controller`` controller slots (built once)."""
        return _system(self.profile_nodes, n_controller)

    def parameters(self, model: SeriesElastic) -> np.ndarray:
        """LEAP's physical parameters and Kf profile, then the slider's mass."""
        return np.append(physical_parameters(model), model.slider_mass_kg)


@lru_cache(maxsize=8)
def _system(n_profile: int, n_controller: int) -> HybridSystem:
    x = ca.SX.sym("x", len(STATE_NAMES))
    energy = ca.SX.sym("energy", len(INTEGRAL_NAMES))
    model_names = (*PHYSICAL_NAMES, *(f"kf{i}" for i in range(n_profile)), "ms")
    names = (*model_names, *MODE_NAMES, *(f"controller{i}" for i in range(n_controller)),
             "release_speed")
    p = ca.SX.sym("p", len(names))
    s = dict(zip(names, ca.vertsplit(p)))
    q1, q2, q3, v1, v2, v3, current = ca.vertsplit(x)

    # Kf(q2) and Kb(q2): LEAP's, in this leg's symbols (the stroke is the coil's in both)
    leap = HopperDynamics(ModelShape(n_profile, False), 0)
    into_leap = ca.vertcat(q1, q2, v1, v2, current, *(s[n] for n in leap.parameter_names))
    kf, kb = (ca.substitute(e, ca.vertcat(leap.x, leap.p), into_leap)
              for e in (leap.force_constant, leap.back_emf_constant))

    # forces [N]: eq (5) at the ground and the stops, the coil, the series spring
    kg, vmax = s["kg"], s["vmax"]
    ground = s["ground_contact"] * contact_force(kg, vmax, q3 - q1, v3 - v1)
    max_stop = s["max_stop_contact"] * contact_force(kg, vmax, q2 - s["q2_max"], v2)
    min_stop = s["min_stop_contact"] * contact_force(kg, vmax, s["q2_min"] - q2, -v2)
    coil = kf * current
    torso_slider = coil + min_stop - max_stop
    length, length_rate = q3 - q2, v3 - v2
    spring = s["k"] * (s["l0"] - length) - s["b"] * length_rate

    # Newton's laws of torso, slider and foot; the circuit, eq (2)
    a1 = (torso_slider - s["m1"] * s["g"]) / s["m1"]
    a2 = a1 - (spring - torso_slider - s["ms"] * s["g"]) / s["ms"]
    a3 = a1 - (ground - spring - s["m2"] * s["g"]) / s["m2"]
    current_rate = (s["voltage_V"] - s["R"] * current - kb * v2) / s["L"]

    # the energy books [W] and the stored energies [J] (gravity zero at zero heights)
    contact_power = ground * (v1 - v3) + (min_stop - max_stop) * v2
    integrands = ca.vertcat(s["voltage_V"] * current, (kf - kb) * current * v2,
                            s["R"] * current**2, s["b"] * length_rate**2, -contact_power)
    m1, ms, m2 = s["m1"], s["ms"], s["m2"]
    stored = {"kinetic": 0.5 * (m1 * v1**2 + ms * (v1 - v2)**2 + m2 * (v1 - v3)**2),
              "gravity": s["g"] * (m1 * q1 + ms * (q1 - q2) + m2 * (q1 - q3)),
              "spring": 0.5 * s["k"] * (s["l0"] - length)**2,
              "magnetic": 0.5 * s["L"] * current**2}

    # guards: LEAP's contacts (with the release margin) on this leg's penetrations, the apex
    def margins(release: bool) -> list[ca.SX]:
        speed = vmax + s["release_speed"] if release else vmax
        return [contact_margin(speed, q3 - q1, v3 - v1),
                contact_margin(speed, q2 - s["q2_max"], v2),
                contact_margin(speed, s["q2_min"] - q2, -v2)]

    flags = ("ground_contact", "max_stop_contact", "min_stop_contact")
    guards = [Guard(name, ca.if_else(s[flag] > 0.5, out, -into))
              for name, flag, into, out in zip(("ground", "max_stop", "min_stop"), flags,
                                               margins(False), margins(True))]
    armed = ca.logic_and(s["apex_armed"] > 0.5, s["ground_contact"] < 0.5)
    guards.append(Guard("apex", ca.if_else(armed, v1 - v3, 1.0), observer=True))

    zero = 0 * q1  # a parameter as a signal of the state
    outputs = {"foot_height_m": q1 - q3, "slider_height_m": q1 - q2,
               "spring_length_m": length, "ground_force_N": ground,
               "stop_force_N": min_stop - max_stop, "coil_force_N": coil,
               "spring_force_N": spring, "commanded_force_N": kf * s["voltage_V"] / s["R"],
               **{name: s[name] + zero for name in ("voltage_V", *flags)}}
    first_mode = len(model_names)
    return HybridSystem(
        name="series-elastic hopper", state_names=STATE_NAMES, x=x,
        integral_names=INTEGRAL_NAMES, integrals=energy, parameter_names=names, p=p,
        flow=ca.vertcat(v1, v2, v3, a1, a2, a3, current_rate), integrands=integrands,
        guards=tuple(guards), model_slots=slice(0, first_mode),
        controller_slots=slice(first_mode + len(MODE_NAMES),
                               first_mode + len(MODE_NAMES) + n_controller),
        stored_energies=stored, energy_sources=("electrical_in_J", "emf_mismatch_J"),
        outputs=outputs, height="foot_height_m", flags=LEAP_FLAGS, rules=LEAP_RULES,
        sections={"apex": Section("apex", ("q1_m", "q2_m", "q3_m", "q1_dot_m_s",
                                           "q2_dot_m_s", "current_A"),
                                  {"q3_dot_m_s": "q1_dot_m_s"})},
        labels={"emf_mismatch_J": "Kf - Kb mismatch", "contact_loss_J": "contacts"},
        input="voltage_V", release_speed="release_speed", lifted=("q1_m",))


def start_state(model: SeriesElastic) -> np.ndarray:
    """The integrated state at the start: the slider at ``initial.stroke_m``, the foot hanging
    at rest below it on the spring stretched by the foot's weight, the integrals zero."""
    x = np.zeros(len(STATE_NAMES) + len(INTEGRAL_NAMES))
    stroke = model.initial.stroke_m
    x[:3] = (model.initial.torso_height_m, stroke,
             stroke + model.spring.rest_length_m + spring_sag_m(model))
    return x


SERIES_ELASTIC = register(Hopper(
    "series-elastic hopper", SeriesElastic,
    lambda model, fields: SeriesShape(len(model.coil.force_constant_profile)), start_state))

__all__ = ["SERIES_ELASTIC", "SeriesElastic", "SeriesShape", "start_foot_height_m"]
