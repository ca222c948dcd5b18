"""What a periodic-orbit search returns: :class:`Orbit`, and its outcomes in words."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...core.hybrid import HybridState
from ...status import ORBIT_OUTCOMES, Status
from .section import SectionRows

@dataclass(frozen=True)
class Orbit:
    """A steady hop (or the honest reason there is none).

    Attributes
    ----------
    status : Status
        ``stable`` (a periodic orbit with all Floquet multipliers inside the unit circle),
        ``unstable`` (an orbit that a hopper would not settle on), ``not converged`` (Newton
        found no orbit of the periods asked for: typically a period doubling when period 2
        was not asked for, the simulation's apexes then alternating) or ``no flight``. Only
        ``stable`` orbits describe the steady state.
    apex_height_m : float
        Foot apex height (ground clearance) on the orbit [m], the mean over its hops (ground
        bounces left out); for any other status, the long-simulation average (``simulate``'s
        steady-state height) instead.
    period_s : float
        Time of one period of the orbit, all its ``hops`` [s] (NaN without an orbit); the hop
        period is ``period_s / (hops - bounces)``.
    stance_time_s : float
        Time on the ground per hop over the orbit's period [s] (NaN without an orbit).
    integrals_per_hop : dict of str to float
        Every integral of the hybrid system (the energy audit's terms) per hop over the
        orbit's period [J] (NaN without an orbit); the first energy source is the energy
        drawn (:attr:`energy_per_hop_J`; for the LEAP hopper ``electrical_in_J``).
    floquet_multipliers : ndarray of complex
        Eigenvalues of the Jacobian of the orbit's whole period's return map on the section
        (empty without an orbit).
    height_gradient, energy_gradient : dict of str to float
        d(apex height)/d(field) [m per unit of the field] and d(energy drawn per
        hop)/d(field) [J per unit] for each requested model field (of the means over the
        orbit's hops), by the implicit function theorem on the fixed point.
    apex_state : ndarray
        The system's states at the apex the orbit starts from.
    iterations : int
        Newton iterations.
    wall_time_s : float
        Time to solve [s].
    message : str
        What happened, for people.
    start : HybridState or None
        The hybrid state at the orbit's apex: pass it as ``start`` to solve a neighbouring
        design from here.
    return_map_jacobian : ndarray or None
        ``dP/ds`` at the orbit, of its whole period (pass it as ``start_jacobian`` with
        ``start``).
    field_jacobian : ndarray or None
        ``dP/d(field)`` at the orbit, one column per gradient field (the input matrix of the
        linearised return map, for an apex-to-apex regulator).
    hops : int
        Hops in one period: 1, or 2 for a period-2 orbit (a high and a low hop).
    section : SectionRows or None
        The Poincaré section of the return map (None without an orbit).
    height_on_section : ndarray or None
        d(apex height)/ds: the height's gradient in the section coordinates at the orbit's
        apex (None without an orbit).
    bounces : int
        Of those, the ground bounces: apexes below the model's ``min_hop_clearance_m``
        (:mod:`leap_opt.analysis.steady`). The per-hop values (height, stance, energies, gradients)
        are per hop that clears the ground, ``hops - bounces`` of them a period.
    """

    status: Status
    apex_height_m: float
    period_s: float
    stance_time_s: float
    integrals_per_hop: dict[str, float]
    floquet_multipliers: np.ndarray
    height_gradient: dict[str, float]
    energy_gradient: dict[str, float]
    apex_state: np.ndarray
    iterations: int
    wall_time_s: float
    message: str
    start: HybridState | None
    return_map_jacobian: np.ndarray | None
    field_jacobian: np.ndarray | None = None
    hops: int = 1
    bounces: int = 0
    section: SectionRows | None = None
    height_on_section: np.ndarray | None = None

    @property
    def energy_per_hop_J(self) -> float:
        """The energy drawn per hop [J]: the system's first energy source's."""
        return next(iter(self.integrals_per_hop.values()))

    @property
    def electrical_energy_per_hop_J(self) -> float:
        """The LEAP hopper's energy drawn from the supply per hop [J]."""
        return self.integrals_per_hop["electrical_in_J"]

    @property
    def copper_loss_per_hop_J(self) -> float:
        """The LEAP hopper's energy lost in the coil's resistance per hop [J]."""
        return self.integrals_per_hop["copper_loss_J"]

    @property
    def stable(self) -> bool:
        """True for a stable orbit (of one hop or of two)."""
        return self.status == Status.STABLE

    @property
    def hop_period_s(self) -> float:
        """Time from one hop that clears the ground to the next [s]: ``period_s`` over the
        period's ``hops - bounces`` (NaN without a hop)."""
        flights = self.hops - self.bounces
        return self.period_s / flights if flights else math.nan

    @property
    def outcome(self) -> str:
        """What the steady hop is, in words (:data:`ORBIT_OUTCOMES`): ``stable orbit``,
        ``unstable orbit``, ``orbit not converged`` or ``no flight``."""
        return ORBIT_OUTCOMES[self.status]
