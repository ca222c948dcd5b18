"""A kind of hopper that is not the LEAP leg, declared here with no edit to the library: a ball
over a rigid floor with restitution ``e``, kicked up by ``kick`` at every impact (a
non-identity reset, ``v+ = -e v- + kick``), so that its hops settle on a periodic orbit.

Its closed forms are the tests' oracles:

* from an apex at height ``h`` the ball lands at ``v = sqrt(2 g h)`` after ``v / g`` seconds
  and leaves at ``e v + kick``: the next apex is ``(e v + kick)^2 / (2 g)``;
* the steady hop leaves the floor at ``v* = kick / (1 - e)`` (apex ``v*^2 / (2 g)``, period
  ``2 v* / g``), and the apex-to-apex map of the height has the multiplier ``e`` there
  (``dh'/dh = (v+ / g) e dv/dh = e v+ / v- = e``); with no kick the map is ``h' = e^2 h``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from leap_opt.core.hopper import Hopper, register
from leap_opt.schema import Config, check
from leap_opt.core.system import Guard, HybridSystem, Section
from leap_opt.core.transitions import GuardRule


@dataclass(frozen=True)
class BouncingBall(Config):
    """The ball's values (a model file's schema, like the LEAP hopper's)."""

    name: str = "bouncing ball"
    mass_kg: float = field(default=0.5, metadata=check(gt=0))
    gravity_m_s2: float = field(default=9.81, metadata=check(gt=0))
    restitution: float = field(default=0.7, metadata=check(ge=0, le=1))
    kick_m_s: float = field(default=0.6, metadata=check(ge=0))
    drop_height_m: float = field(default=0.05, metadata=check(gt=0))
    min_hop_clearance_m: float = 0.0

    @property
    def label(self) -> str:
        return self.name

    # the closed forms (see the module docstring)

    def next_apex_m(self, height_m: float) -> float:
        g, e = self.gravity_m_s2, self.restitution
        return (e * math.sqrt(2 * g * height_m) + self.kick_m_s) ** 2 / (2 * g)

    @property
    def steady_speed_m_s(self) -> float:
        return self.kick_m_s / (1 - self.restitution)

    @property
    def steady_apex_m(self) -> float:
        return self.steady_speed_m_s ** 2 / (2 * self.gravity_m_s2)


@dataclass(frozen=True)
class BallShape:
    """One shape for every ball."""

    def system(self, n_controller: int) -> HybridSystem:
        return _system(n_controller)

    def parameters(self, model: BouncingBall) -> np.ndarray:
        return np.array([model.mass_kg, model.gravity_m_s2, model.restitution, model.kick_m_s])


MODEL_VALUES = ("m", "g", "e", "kick")


def declaration(n_controller: int, **changes: object) -> dict[str, object]:
    """The ball's declaration as keyword arguments of :class:`HybridSystem` (``changes``
    replace some, for the checks' tests)."""
    x, integral = ca.SX.sym("x", 2), ca.SX.sym("impact_work", 1)
    names = (*MODEL_VALUES, "apex_armed", *(f"controller{i}" for i in range(n_controller)))
    p = ca.SX.sym("p", len(names))
    height, speed = x[0], x[1]
    m, g, e, kick, armed = (p[i] for i in range(5))
    after = -e * speed + kick
    pieces: dict[str, object] = dict(
        name="bouncing ball", state_names=("height_m", "speed_m_s"), x=x,
        integral_names=("impact_work_J",), integrals=integral, parameter_names=names, p=p,
        flow=ca.vertcat(speed, -g), integrands=ca.SX(1, 1),
        # the floor is met falling (rising off it after a kick, nothing fires)
        guards=(Guard("floor", ca.if_else(speed < 0, height, 1.0)),
                Guard("apex", ca.if_else(armed > 0.5, speed, 1.0), observer=True)),
        controller_slots=slice(5, 5 + n_controller), model_slots=slice(0, 4),
        stored_energies={"kinetic": 0.5 * m * speed**2, "gravity": m * g * height},
        energy_sources=("impact_work_J",), outputs={"height_m": height}, height="height_m",
        flags=("apex_armed",),
        rules=(GuardRule("floor", "touchdown", reset="bounce", links=(("apex_armed", 1, 1),)),
               GuardRule("apex", "apex", links=(("apex_armed", 0, 0),), value="height_m")),
        # the impact's work is booked where it is done: the reset maps the integral too
        resets={"bounce": ca.vertcat(height, after,
                                     integral + 0.5 * m * (after**2 - speed**2))},
        sections={"apex": Section("apex", ("height_m",))}, lifted=("height_m",))
    pieces.update(changes)
    return pieces


@lru_cache(maxsize=4)
def _system(n_controller: int) -> HybridSystem:
    return HybridSystem(**declaration(n_controller))  # type: ignore[arg-type]


def _start(model: BouncingBall) -> np.ndarray:
    return np.array([model.drop_height_m, 0.0, 0.0])


BALL = register(Hopper("bouncing ball", BouncingBall, lambda model, fields: BallShape(),
                       _start))
