"""Symbolic (CasADi SX) equations of the LEAP hopper, eqs (1)-(5) of the paper.

State ``x = [q1, q2, q1', q2', I]``: torso height [m], stroke [m], their rates [m/s] and the coil
current [A]. Foot height ``y = q1 - q2``. All model values enter as *parameters* ``p`` (nothing is
baked into the expressions), so one built integrator serves any stiffness, damping or mass.

The hybrid system's mode is which of the three contacts (ground, the extended stop
``q2 = max``, the bottom stop ``q2 = min``) is active, whether the next foot apex is still to be
recorded (the mode flags), the voltage applied and the controller's own parameters, all
entries of ``p``. Within one mode the right-hand side is smooth; the mode changes at located
zero crossings of :attr:`HopperDynamics.guards`.

Sign conventions and the paper's erratum
-----------------------------------------
The spring, damper, coil and stroke-stop forces act between torso and foot; positive pushes the
torso up and the foot down. The ground force ``F_y`` of eq (5) is >= 0 and pushes the foot *up*:
the foot equation is ``m2 (q1'' - q2'') = k (q2 - l0) + b q2' - Kf I - m2 g + F_y``. The paper
prints ``- F_y`` in eq (4); with eq (5) making ``F_y >= 0`` under penetration that sign would pull
the foot into the ground, so it is a misprint.

Contact law
-----------
Ground and both stroke stops use eq (5) in terms of a penetration ``d`` and its rate ``d'``:
``F = kg d (1 + d'/vmax)`` while ``d > 0`` and ``d' > -vmax``, else 0 (for the ground
``d = -y``). In a contact mode the force is written ``kg max(d, 0) max(1 + d'/vmax, 0)``; inside the
mode the ``max`` are inactive, and past a guard (the part of a step that the event loop throws
away) they keep the force physical so the integrator never sees an explosive wrong-sign law.

Friction
--------
The stroke's bearings add ``F_s(q2')`` to the leg force and the rail adds ``F_r(q1')`` on the
torso alone (model section ``friction``, all zero by default):
``F_s = -(Fc + (Fs - Fc) exp(-(q2'/vs)^2)) tanh(q2'/eps)`` with breakaway ``Fs``, sliding ``Fc``
and Stribeck speed ``vs``; ``F_r = -Fr tanh(q1'/eps) - cr q1'``. Dry friction is regularised
over the slip speed ``eps`` rather than given stick and slip modes: the right-hand side stays
smooth, no guard is added, and the heights converge as ``eps`` falls (docs/design.md gives the
measurements). A stroke held by less than its breakaway force creeps at about
``eps atanh(F/Fs)``. The power ``-F_s q2' - F_r q1' >= 0`` is the audit's ``friction_loss_J``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property, lru_cache
from typing import Any

import casadi as ca
import numpy as np

from .model import Model, field_value
from ...core.system import AlgebraicForm, Guard, HybridSystem, Section
from ...core.transitions import GuardRule



class State(IntEnum):
    """Rows of the continuous state: torso height ``q1`` [m], stroke ``q2`` [m], their rates
    [m/s] and the coil current ``I`` [A] (index arrays with them: ``x[State.Q2]``)."""

    Q1 = 0
    Q2 = 1
    Q1_DOT = 2
    Q2_DOT = 3
    CURRENT = 4


#: Names of the continuous state's rows, in :class:`State` order (with units).
STATE_NAMES = ("q1_m", "q2_m", "q1_dot_m_s", "q2_dot_m_s", "current_A")

#: Physical parameters in the order of the parameter vector (the Kf profile follows them).
PHYSICAL_NAMES = (
    "m1", "m2", "g", "k", "b", "l0", "R", "L", "Kf0", "kb_follows_kf", "Kb",
    "q2_min", "q2_max", "kg", "vmax",
    "stroke_breakaway", "stroke_sliding", "rail_sliding", "rail_viscous", "stribeck_speed",
    "slip_speed",
)

#: Mode entries of the parameter vector, after the profile.
MODE_NAMES = ("ground_contact", "max_stop_contact", "min_stop_contact", "voltage_V", "apex_armed")

#: Quadratures integrated with the state [J]: the energy audit's path integrals.
QUAD_NAMES = ("electrical_in_J", "copper_loss_J", "damper_loss_J", "contact_loss_J",
              "emf_mismatch_J", "friction_loss_J")

#: The row of each energy integral in the integrated state (the state, then the integrals).
ENERGY_ROW = {name: len(STATE_NAMES) + i for i, name in enumerate(QUAD_NAMES)}

#: Stored energies in the order of :attr:`HopperDynamics.stored_energy`.
STORED_ENERGY_NAMES = ("kinetic", "gravity", "spring", "magnetic")

#: Contact guards, in the order of :attr:`HopperDynamics.guards` (controller guards follow).
CONTACT_NAMES = ("ground", "max_stop", "min_stop")

#: The hopper's rules (:mod:`leap_opt.core.transitions`): the three contacts (eq (5)) toggle their
#: flags, the ground arms the apex when it releases the foot, and the apex (the foot's top in
#: flight) records the foot's height and disarms itself.
LEAP_RULES = (
    GuardRule("ground", "touchdown", "ground_contact", "lift-off",
              links=(("apex_armed", 0.0, 1.0),)),
    GuardRule("max_stop", "max_stop_contact", "max_stop_contact", "max_stop_release"),
    GuardRule("min_stop", "min_stop_contact", "min_stop_contact", "min_stop_release"),
    GuardRule("apex", "apex", links=(("apex_armed", 0.0, 0.0),), value="foot_height_m"),
)
#: The hopper's mode flags (parameters' names): its contacts', then the apex's.
LEAP_FLAGS = ("ground_contact", "max_stop_contact", "min_stop_contact", "apex_armed")
#: The hopper's resets by name, each built from its equations (none: its impacts are
#: compliant, eq (5)).
LEAP_RESETS: dict[str, Callable[[HopperDynamics], ca.SX]] = {}




#: The model field behind each entry of ``PHYSICAL_NAMES`` (``b`` is derived from the spring,
#: ``kb_follows_kf`` from whether ``coil.back_emf_V_s_m`` is given).
PHYSICAL_FIELDS = {
    "m1": "torso_mass_kg", "m2": "foot_mass_kg", "g": "gravity_m_s2",
    "k": "spring.stiffness_N_m", "l0": "spring.rest_length_m", "R": "coil.resistance_ohm",
    "L": "coil.inductance_H", "Kf0": "coil.force_constant_N_A", "Kb": "coil.back_emf_V_s_m",
    "q2_min": "stroke.min_m", "q2_max": "stroke.max_m", "kg": "ground.stiffness_N_m",
    "vmax": "ground.max_relaxation_speed_m_s",
    "stroke_breakaway": "friction.stroke_breakaway_N",
    "stroke_sliding": "friction.stroke_sliding_N",
    "rail_sliding": "friction.rail_sliding_N", "rail_viscous": "friction.rail_viscous_N_s_m",
    "stribeck_speed": "friction.stribeck_speed_m_s", "slip_speed": "friction.slip_speed_m_s",
}
#: Model fields that :func:`physical_parameters` reads (and that a design may replace).
PARAMETER_FIELDS = (*PHYSICAL_FIELDS.values(), "spring.damping_ratio", "spring.damping_N_s_m")


def physical_parameters(model: Model, values: Mapping[str, Any] | None = None) -> Any:
    """The physical part of the parameter vector (``PHYSICAL_NAMES`` then the Kf profile).

    Parameters
    ----------
    model : Model
        The hopper.
    values : mapping of str to number or CasADi expression, optional
        Replacements for fields of :data:`PARAMETER_FIELDS`, by dotted path: symbols make the
        result a CasADi column (the decision variables of a design), numbers a NumPy array.
    """
    values = dict(values or {})
    symbolic = any(isinstance(v, (ca.SX, ca.MX)) for v in values.values())

    def get(path: str) -> Any:
        return values[path] if path in values else field_value(model, path)

    c = model.coil
    kb_follows = c.back_emf_V_s_m is None
    if model.spring.damping_N_s_m is not None:
        damping = get("spring.damping_N_s_m")
    else:
        k_m1 = get("spring.stiffness_N_m") * get("torso_mass_kg")
        damping = get("spring.damping_ratio") * 2.0 * (ca.sqrt(k_m1) if symbolic
                                                      else math.sqrt(k_m1))
    entries = {name: get(path) for name, path in PHYSICAL_FIELDS.items() if name != "Kb"}
    entries.update(b=damping, kb_follows_kf=1.0 if kb_follows else 0.0,
                   Kb=0.0 if kb_follows else get("coil.back_emf_V_s_m"))
    items = [entries[name] for name in PHYSICAL_NAMES] + list(c.force_constant_profile)
    return ca.vertcat(*items) if symbolic else np.array(items, dtype=float)


@dataclass(frozen=True)
class ModelShape:
    """What the symbolic equations are built for (one build serves every model of a shape):
    the number of Kf profile nodes, and whether the friction terms are present (a model without
    friction integrates some 10 % faster without them: 12.2-12.9 ms a trial against
    13.8-14.1 ms, measured when friction was added)."""

    profile_nodes: int
    friction: bool

    def system(self, n_controller: int) -> HybridSystem:
        """The hopper's :class:`~leap_opt.core.system.HybridSystem` of this shape, with
        ``n_controller`` controller slots (built once per process)."""
        return _system(self, n_controller)

    def parameters(self, model: Model) -> np.ndarray:
        """``model``'s entries of the parameter vector (:func:`physical_parameters`)."""
        return physical_parameters(model)


@lru_cache(maxsize=32)
def dynamics(shape: ModelShape, n_controller: int) -> HopperDynamics:
    """The equations of ``shape`` with ``n_controller`` controller slots, built once per
    process: their symbols are those of :meth:`ModelShape.system`'s system."""
    return HopperDynamics(shape, n_controller)


@lru_cache(maxsize=32)
def _system(shape: ModelShape, n_controller: int) -> HybridSystem:
    return dynamics(shape, n_controller).system()


#: The model fields of the friction forces (any nonzero one needs the friction terms).
FRICTION_FORCE_FIELDS = ("friction.stroke_breakaway_N", "friction.stroke_sliding_N",
                         "friction.rail_sliding_N", "friction.rail_viscous_N_s_m")


def model_shape(model: Model, gradient_fields: tuple[str, ...] | list[str] = ()) -> ModelShape:
    """The shape of ``model``'s equations; with friction terms if it has friction or if a
    derivative with respect to a friction field is wanted (it is not zero at zero friction)."""
    friction = (any(field_value(model, path) for path in FRICTION_FORCE_FIELDS)
                or any(path.startswith("friction.") for path in gradient_fields))
    return ModelShape(len(model.coil.force_constant_profile), friction)


def start_state(model: Model) -> np.ndarray:
    """The integrated state at the model's initial conditions: torso height and stroke, all
    rates, the current and the energy integrals zero."""
    x = np.zeros(len(STATE_NAMES) + len(QUAD_NAMES))
    x[:2] = model.initial.torso_height_m, model.initial.stroke_m
    return x


def contact_force(kg: ca.SX, vmax: ca.SX, d: ca.SX, d_rate: ca.SX) -> ca.SX:
    """Eq (5) in penetration form [N]: ``kg d (1 + d'/vmax)`` for ``d > 0``, ``d' > -vmax``,
    else 0."""
    return kg * ca.fmax(d, 0) * ca.fmax(1 + d_rate / vmax, 0)


def dry_friction(breakaway: ca.SX, sliding: ca.SX, stribeck_speed: ca.SX, slip_speed: ca.SX,
                 speed: ca.SX) -> ca.SX:
    """Regularised dry friction [N] opposing a sliding ``speed`` [m/s]: the breakaway force
    near rest, falling to the sliding force beyond the Stribeck speed, times
    ``tanh(speed / slip_speed)``. A breakaway below the sliding force counts as equal to it."""
    peak = ca.fmax(breakaway, sliding)
    magnitude = sliding + (peak - sliding) * ca.exp(-(speed / stribeck_speed) ** 2)
    return -magnitude * ca.tanh(speed / slip_speed)


def contact_margin(vmax: ca.SX, d: ca.SX, d_rate: ca.SX) -> ca.SX:
    """Positive exactly where the contact law pushes: ``min(d, vmax + d')``."""
    return ca.fmin(d, vmax + d_rate)


class HopperDynamics:
    """The hopper's symbolic equations for a model shape.

    Parameters
    ----------
    shape : ModelShape
        The number of nodes of the force-constant profile, and whether there is friction (the
        friction parameters stay in ``p`` either way).
    n_controller : int
        Number of controller parameters appended to the parameter vector.

    Notes
    -----
    ``p = [PHYSICAL_NAMES, profile (n_profile), MODE_NAMES, controller (n_controller),
    release_speed]``: the last entry is a property of the integration, not of the model (see
    :meth:`guards`).
    """

    def __init__(self, shape: ModelShape, n_controller: int) -> None:
        self.shape = shape
        self.n_profile = n_profile = shape.profile_nodes
        self.n_controller = n_controller
        self.x = ca.SX.sym("x", len(STATE_NAMES))
        #: the energy integrals of ``QUAD_NAMES``, integrated as extra states [J]
        self.energy = ca.SX.sym("energy", len(QUAD_NAMES))
        #: the integrated state: ``x`` then ``energy`` (CVODES integrates states much faster
        #: than quadratures)
        self.xe = ca.vertcat(self.x, self.energy)
        names = PHYSICAL_NAMES + tuple(f"kf{i}" for i in range(n_profile)) + MODE_NAMES
        self.p = ca.SX.sym("p", len(names) + n_controller + 1)
        self._sym = {name: self.p[i] for i, name in enumerate(names)}
        self._sym["release_speed"] = self.p[-1]
        self.controller_slots = slice(len(names), len(names) + n_controller)
        self.controller_parameters = self.p[self.controller_slots]
        #: the name of every entry of ``p``
        self.parameter_names = (names + tuple(f"controller{i}" for i in range(n_controller))
                                + ("release_speed",))

    def __getitem__(self, name: str) -> ca.SX:
        return self._sym[name]

    @cached_property
    def force_constant(self) -> ca.SX:
        """Kf(q2) [N/A]: piecewise linear over equally spaced nodes, clamped outside the stroke."""
        s = self
        q2 = self.x[State.Q2]
        span = s["q2_max"] - s["q2_min"]
        pos = ca.fmin(ca.fmax((q2 - s["q2_min"]) / span, 0), 1) * (self.n_profile - 1)
        shape = sum(s[f"kf{i}"] * ca.fmax(0, 1 - ca.fabs(pos - i)) for i in range(self.n_profile))
        return s["Kf0"] * shape

    @cached_property
    def back_emf_constant(self) -> ca.SX:
        """Kb(q2) [V s/m]: equal to Kf(q2) unless the model gives a constant."""
        w = self["kb_follows_kf"]
        return w * self.force_constant + (1 - w) * self["Kb"]

    @cached_property
    def forces(self) -> dict[str, ca.SX]:
        """Forces [N]: ground (up on the foot), stops, coil, and the internal leg force."""
        s = self
        q1, q2, v1, v2, current = (self.x[i] for i in State)
        y, y_rate = q1 - q2, v1 - v2
        ground = s["ground_contact"] * contact_force(s["kg"], s["vmax"], -y, -y_rate)
        max_stop = s["max_stop_contact"] * contact_force(s["kg"], s["vmax"], q2 - s["q2_max"], v2)
        min_stop = s["min_stop_contact"] * contact_force(s["kg"], s["vmax"], s["q2_min"] - q2, -v2)
        coil = self.force_constant * current
        stroke_friction = rail_friction = ca.SX(0)
        if self.shape.friction:
            stroke_friction = dry_friction(s["stroke_breakaway"], s["stroke_sliding"],
                                           s["stribeck_speed"], s["slip_speed"], v2)
            rail_friction = (dry_friction(s["rail_sliding"], s["rail_sliding"],
                                          s["stribeck_speed"], s["slip_speed"], v1)
                             - s["rail_viscous"] * v1)
        leg = (s["k"] * (s["l0"] - q2) - s["b"] * v2 + coil + min_stop - max_stop
               + stroke_friction)
        return {"ground": ground, "max_stop": max_stop, "min_stop": min_stop, "coil": coil,
                "stroke_friction": stroke_friction, "rail_friction": rail_friction, "leg": leg}

    @cached_property
    def accelerations(self) -> tuple[ca.SX, ca.SX]:
        """(q1'', q2'') [m/s^2] from eqs (3) and (4) (with the corrected ground-force sign)."""
        s, f = self, self.forces
        torso = (f["leg"] - s["m1"] * s["g"] + f["rail_friction"]) / s["m1"]
        foot = (-f["leg"] - s["m2"] * s["g"] + f["ground"]) / s["m2"]
        return torso, torso - foot

    @cached_property
    def current_rate(self) -> ca.SX:
        """dI/dt [A/s] from the coil circuit, eq (2): ``V - I R - L I' - Kb q2' = 0``."""
        s = self
        x = self.x
        return (s["voltage_V"] - s["R"] * x[State.CURRENT]
                - self.back_emf_constant * x[State.Q2_DOT]) / s["L"]

    @cached_property
    def ode(self) -> ca.SX:
        """The explicit right-hand side x' = f(x, p)."""
        a1, a2 = self.accelerations
        x = self.x
        return ca.vertcat(x[State.Q1_DOT], x[State.Q2_DOT], a1, a2, self.current_rate)

    @cached_property
    def ode_with_energy(self) -> ca.SX:
        """``xe' = [f; quad]``: the right-hand side of the state with its energy integrals."""
        return ca.vertcat(self.ode, self.quad)

    def ode_form(self) -> dict[str, ca.SX]:
        """ODE form (for CVODES) of the state with its energy integrals."""
        return {"x": self.xe, "p": self.p, "ode": self.ode_with_energy}

    def dae_form(self) -> dict[str, ca.SX]:
        """Semi-explicit index-1 DAE form (for IDAS) of the state with its energy integrals.

        Algebraic variables ``z = [q1'', q2'']``. The kinematics (q' = v, v' = z), the coil
        circuit (2) and the energy integrals are differential; Newton's laws for torso (3) and
        foot (4) are algebraic: ``0 = m1 z1 - (F_leg - m1 g + F_rail)`` and
        ``0 = m2 (z1 - z2) - (-F_leg - m2 g + F_y)``.
        """
        s, f = self, self.forces
        z = ca.SX.sym("z", 2)
        alg = ca.vertcat(s["m1"] * z[0] - (f["leg"] - s["m1"] * s["g"] + f["rail_friction"]),
                         s["m2"] * (z[0] - z[1]) - (-f["leg"] - s["m2"] * s["g"] + f["ground"]))
        ode = ca.vertcat(self.x[State.Q1_DOT], self.x[State.Q2_DOT], z[0], z[1], self.current_rate,
                        self.quad)
        return {"x": self.xe, "z": z, "p": self.p, "ode": ode, "alg": alg}

    @cached_property
    def quad(self) -> ca.SX:
        """Integrands of ``QUAD_NAMES`` [W]."""
        s, f = self, self.forces
        v1, v2, current = (self.x[i] for i in (State.Q1_DOT, State.Q2_DOT, State.CURRENT))
        contact_power = f["ground"] * (v1 - v2) + (f["min_stop"] - f["max_stop"]) * v2
        return ca.vertcat(
            s["voltage_V"] * current,
            s["R"] * current**2,
            s["b"] * v2**2,
            -contact_power,
            (self.force_constant - self.back_emf_constant) * current * v2,
            -f["stroke_friction"] * v2 - f["rail_friction"] * v1,
        )

    @cached_property
    def stored_energy(self) -> ca.SX:
        """[kinetic, gravity, spring, magnetic] energy [J] (gravity zero at q1 = y = 0)."""
        s = self
        q1, q2, v1, v2, current = (self.x[i] for i in State)
        kinetic = 0.5 * s["m1"] * v1**2 + 0.5 * s["m2"] * (v1 - v2) ** 2
        gravity = s["g"] * (s["m1"] * q1 + s["m2"] * (q1 - q2))
        spring = 0.5 * s["k"] * (s["l0"] - q2) ** 2
        magnetic = 0.5 * s["L"] * current**2
        return ca.vertcat(kinetic, gravity, spring, magnetic)

    def contact_margins(self, release: bool = False) -> ca.SX:
        """Margins of the three contact laws, positive where each law pushes (``release``:
        also where it pushes nothing because the surface is outrun by less than the release
        speed, see :meth:`guards`)."""
        s = self
        q1, q2, v1, v2 = (self.x[i] for i in (State.Q1, State.Q2, State.Q1_DOT, State.Q2_DOT))
        vmax = s["vmax"] + s["release_speed"] if release else s["vmax"]
        return ca.vertcat(contact_margin(vmax, q2 - q1, v2 - v1),
                          contact_margin(vmax, q2 - s["q2_max"], v2),
                          contact_margin(vmax, s["q2_min"] - q2, -v2))

    def guards(self) -> tuple[Guard, ...]:
        """The hopper's zero-crossing functions: >= 0 while the mode holds, crossing to < 0
        ends it.

        The three contacts (``CONTACT_NAMES``; mode guards), then the apex guard (an observer:
        the foot's rate, while the apex is armed and the foot is off the ground).

        A contact begins where its law starts to push and ends a little past where it stops:
        the surface must be outrun by the parameter ``release_speed`` [m/s] (the force is zero
        over that margin either way). Without it a foot that rides out of the ground at just
        ``vmax`` (the leg's push balancing its weight, so that neither mode's flow leaves the
        switching surface) chattered between contact and flight every 1e-10 s on integration
        noise; the engines set it from the tolerances
        (:meth:`leap_opt.core.hybrid.HybridSolver.mode_parameters`).
        """
        s = self
        flags = [s["ground_contact"], s["max_stop_contact"], s["min_stop_contact"]]
        margins, releases = self.contact_margins(), self.contact_margins(release=True)
        contact = [ca.if_else(flag > 0.5, releases[i], -margins[i])
                   for i, flag in enumerate(flags)]
        armed = ca.logic_and(s["apex_armed"] > 0.5, s["ground_contact"] < 0.5)
        apex = ca.if_else(armed, self.x[State.Q1_DOT] - self.x[State.Q2_DOT], 1.0)
        return (*(Guard(name, g) for name, g in zip(CONTACT_NAMES, contact)),
                Guard("apex", apex, observer=True))

    def outputs(self) -> dict[str, ca.SX]:
        """Derived signals recorded along a trajectory (SI units)."""
        f = self.forces
        return {
            "foot_height_m": self.x[State.Q1] - self.x[State.Q2],
            "ground_force_N": f["ground"],
            "stop_force_N": f["min_stop"] - f["max_stop"],
            "coil_force_N": f["coil"],
            "stroke_friction_N": f["stroke_friction"],
            "rail_friction_N": f["rail_friction"],
            "commanded_force_N": self.force_constant * self["voltage_V"] / self["R"],
            "voltage_V": self["voltage_V"] + 0 * self.x[State.Q1],
            "ground_contact": self["ground_contact"] + 0 * self.x[State.Q1],
            "max_stop_contact": self["max_stop_contact"] + 0 * self.x[State.Q1],
            "min_stop_contact": self["min_stop_contact"] + 0 * self.x[State.Q1],
        }

    def system(self) -> HybridSystem:
        """The hopper as a :class:`~leap_opt.core.system.HybridSystem`."""
        stored = dict(zip(STORED_ENERGY_NAMES, ca.vertsplit(self.stored_energy)))
        dae = self.dae_form()
        return HybridSystem(
            name="LEAP hopper", state_names=STATE_NAMES, x=self.x, integral_names=QUAD_NAMES,
            integrals=self.energy, parameter_names=self.parameter_names, p=self.p,
            flow=self.ode, integrands=self.quad, guards=self.guards(),
            controller_slots=self.controller_slots,
            model_slots=slice(0, len(PHYSICAL_NAMES) + self.n_profile), stored_energies=stored,
            energy_sources=("electrical_in_J", "emf_mismatch_J"), outputs=self.outputs(),
            height="foot_height_m", flags=LEAP_FLAGS, rules=LEAP_RULES,
            resets={name: make(self) for name, make in LEAP_RESETS.items()},
            sections={"apex": Section("apex", ("q1_m", "q2_m", "q1_dot_m_s", "current_A"),
                                      {"q2_dot_m_s": "q1_dot_m_s"})},
            algebraic=AlgebraicForm(dae["z"], dae["ode"], dae["alg"],
                                    ca.vertcat(*self.accelerations)),
            labels={"emf_mismatch_J": "Kf - Kb mismatch", "contact_loss_J": "contacts"},
            input="voltage_V", release_speed="release_speed", lifted=("q1_m",))
