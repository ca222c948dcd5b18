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
"""

from __future__ import annotations

import functools
from collections.abc import Hashable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from .controllers import BangBang, StateEventController
from ..errors import InfeasibleError
from ..core.hopper import shape_of
from ..hoppers.leap.model import Model, with_fields
from ..engines.integration import Integration
from ..analysis.orbit import Orbit, periodic_orbit

if TYPE_CHECKING:
    from ..core.system import HybridSystem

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
