"""What a kind of hopper gives the optimal hop: its *plan*, a plug-in of the model (the kind's
``optimal_hop``, :class:`~leap_opt.core.hopper.Hopper`).

The optimal hop's transcription (:mod:`leap_opt.optimal.transcription`) is the same for every
kind. It shoots the plan's **phases** interval by interval, one voltage each, with free
durations. A phase is a mode of the declaration (:class:`ShootingPhase`: the flags it sets),
whose flow the intervals integrate (:mod:`leap_opt.optimal.intervals`) with two energies: what
the supply delivered and what the coil's resistance took. What the plan adds is what the
declaration does not say about an optimal hop:

* where the hop **begins** (:meth:`HopPlan.begin`): the state at the first phase's start, from
  the apex height, with what comes before it in closed form (the LEAP leg's ballistic fall);
* what **holds** along each phase and what **ends** it (:meth:`HopPlan.constrain`): the mode's
  conditions, written smooth where the simulator's guards are not (the LEAP leg's stroke stays
  between its stops; the ground pushes until ``vmax + d' = 0``);
* how the hop **closes** (:meth:`HopPlan.finish`): from the last phase's end to the apex in
  closed form (the LEAP leg's plastic stop impact and locked ascent), and the apex reached;
* the first guess's phase times in a bang-bang hop (:meth:`HopPlan.phase_times`), the apex
  state the replay starts from, and the closed-form pieces of the trajectory.

Periodicity closes the hop: the apex the plan closes at is the height it began from. The
shot phases are named after :data:`leap_opt.control.controllers.HOP_PHASES` (the replay plays
each against the time since its hopper event; the transcription refuses other names); the last
holds 0 V to the apex. A kind without a
plan has no optimal hop (:func:`leap_opt.optimal.solve.require_transcription`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    import casadi as ca

    from .hopper import Shape
    from .hybrid import HybridRun


@dataclass(frozen=True)
class ShootingPhase:
    """A phase shot interval by interval.

    Attributes
    ----------
    name : str
        Its name in results; also the field of the problem's ``intervals`` that says how many
        intervals it has.
    mode : tuple of (str, float)
        The declared flags this phase sets, with their values (the others are zero).
    powered : bool or None
        Whether the voltage is free in it (else zero); None: only with flight actuation.
    graded : bool
        Intervals graded towards both ends rather than equal (for a phase with a fast
        transient at its start and a fast-changing optimal voltage at its end: stance).
    """

    name: str
    mode: tuple[tuple[str, float], ...] = ()
    powered: bool | None = True
    graded: bool = False


@dataclass(frozen=True)
class Opening:
    """Where the shooting begins: the state (the declaration's states, then the energy drawn
    and the copper loss [J], both counted from here), and the closed-form phase before it, if
    any: its name and duration [s] (CasADi expressions of the problem's variables)."""

    state: Any
    before: tuple[str, Any] | None = None


@dataclass(frozen=True)
class Closing:
    """How the hop closes after the last shot phase: the apex height it reaches [m], the
    closed-form phase to that apex (name and duration [s]), and the energy left in the coil's
    field, which goes to copper [J]."""

    apex_height: Any
    after: tuple[str, Any]
    copper_left_J: Any


class HopPlan(Protocol):
    """A kind of hopper's plan of an optimal hop (see the module docstring). ``nlp`` is the
    transcription: its ``opti`` (``casadi.Opti``), ``problem``, ``model``, ``height`` (the apex
    height variable [m]), ``field(path)`` (a model field's value or design variable) and
    ``own`` (a dict for the plan's variables)."""

    #: The scale of each state in the problem's variables (SI units), by the declaration's
    #: state names; the energies' scale is 1 J.
    state_scales: Mapping[str, float]
    #: The state error counted as one unit of cost at a node by the optimal hop's tracker
    #: (:func:`~leap_opt.control.tracking.design_profile_tracker`), by state name [SI units].
    tracking_scales: Mapping[str, float]
    #: The state a peak-current limit bounds [A].
    current: str
    #: The declared integrals of the energy the supply delivers and of the copper loss [J].
    supplied: str
    copper: str
    #: The declared stored energy of the coil's field [J], against which the copper loss is
    #: balanced.
    magnetic: str
    #: The model fields bounding the input (``|V| <= Vmax``) and giving the coil's resistance
    #: [ohm] (for the RMS-current limit).
    max_input: str
    resistance: str
    #: The model fields a joint co-design may make decision variables of the problem (each
    #: enters it through :meth:`parameters` or ``nlp.field``).
    designable: tuple[str, ...]

    def phases(self, flight_actuation: bool) -> tuple[ShootingPhase, ...]:
        """The phases shot, in order."""

    def parameters(self, model: Any, design: Mapping[str, Any]) -> Any:
        """The model's entries of the parameter vector, the designed fields' values being the
        variables ``design`` maps their paths to."""

    def converted_power(self, shape: Shape) -> ca.SX:
        """The power [W] the coil converts to work (its back-EMF times the current), in the
        symbols of ``shape.system(0)``'s states and parameters."""

    def begin(self, nlp: Any) -> Opening:
        """The state the first phase starts from (variables and constraints may be added)."""

    def constrain(self, nlp: Any, phase: ShootingPhase, x: Any) -> None:
        """What holds along ``phase`` and what ends it; ``x``: its nodes after its start (one
        column per interval's end; the states, then the energies; SI units)."""

    def finish(self, nlp: Any, end: Any) -> Closing:
        """The hop from the last phase's end state to its apex."""

    def phase_times(self, run: HybridRun) -> dict[str, tuple[float, float]]:
        """Each shot phase's start and end [s] in a bang-bang hop that starts at an apex."""

    def guess(self, nlp: Any, run: HybridRun) -> None:
        """Initial values of the apex height and of the variables :meth:`begin` added, from a
        bang-bang hop apex to apex."""

    def apex_state(self, model: Any, height_m: float) -> np.ndarray:
        """The integrated state at an apex of foot clearance ``height_m`` [m] (the replay's
        start)."""

    def height(self, states: np.ndarray) -> np.ndarray:
        """The foot clearance [m] of states (rows: the declaration's states)."""

    def closed_form(self, hop: Any, model: Any, points: int
                    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The closed-form phases of an optimal hop of ``model`` (designed), ``points`` times
        each: name -> (times [s from the apex], states, one column per time)."""

    def period_line(self, durations_s: Mapping[str, float]) -> str:
        """The report's account of a hop's phases and their durations [s]."""


__all__ = ["Closing", "HopPlan", "Opening", "ShootingPhase"]
