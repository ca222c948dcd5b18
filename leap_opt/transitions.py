"""The hybrid system's transition rules as data: what happens where a guard fires.

One table serves both engines: :meth:`leap_opt.hybrid.HybridSolver.apply_crossings` interprets
it in Python, and :mod:`leap_opt.engines.compiled` emits it into the generated C that the
driver reads (the driver knows no hopper: only these tables).

* A :class:`GuardRule` belongs to one guard: it toggles a mode flag (an entry of the
  parameter vector, such as a contact's), records an event (one kind when the flag becomes set,
  another when it becomes clear; a flagless rule, like the apex, records its ``on`` kind), sets
  other flags as a consequence (the ground arms the apex), records an output signal as the
  event's value, and may map the state through a declared reset ``x+ = R(x-, p)``.
* A :class:`SwitchingLaw` is a controller's law written as data (eq (6), the bang-bang law): its
  guards, where its branch sits among the controller's parameters, the next branch per guard
  and branch, and the mode entry it drives (``branch * amplitude``, the amplitude given at run
  time: the model's ``Vmax``). A controller that declares one (``law``) is applied in C.
* :data:`EVENT_KINDS` numbers the event kinds for the C driver.

:class:`Transitions` resolves the names of a rule table and a law against one solver (its
guards, parameters, signals and resets) and fails at once, naming the item, if one is unknown
(:class:`RuleError`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .dynamics import CONTACT_NAMES, QUAD_NAMES, STATE_NAMES

#: Every event kind, numbered in this order in the C driver's records (``lift`` is Python's).
EVENT_KINDS = ("touchdown", "lift-off", "max_stop_contact", "max_stop_release",
               "min_stop_contact", "min_stop_release", "voltage_switch", "apex", "lift")
#: The events a controller may hear (:meth:`~leap_opt.controllers.Controller.after_hopper_event`).
HOPPER_EVENTS = frozenset({"touchdown", "lift-off", "apex"})


class RuleError(ValueError):
    """A rule or a law names a guard, flag, signal, state row or reset the solver does not
    have, or an event kind that does not exist."""


@dataclass(frozen=True)
class GuardRule:
    """What happens when the guard ``guard`` fires.

    Attributes
    ----------
    guard : str
        The guard's name.
    on : str
        The event kind recorded when ``flag`` becomes set (the only one of a flagless rule).
    flag : str, optional
        The mode flag (a parameter's name) the guard toggles; None for none.
    off : str, optional
        The event kind recorded when ``flag`` becomes clear.
    links : tuple of (str, float, float)
        Other flags set as a consequence: ``(flag, value when the own flag is now set, value
        when it is now clear)``; a flagless rule sets the first value.
    value : str, optional
        The output signal recorded as the event's value (evaluated at the crossing, in the mode
        that ends); NaN without one.
    reset : str, optional
        The name of a declared reset map applied to the state (None: the identity).
    """

    guard: str
    on: str
    flag: str | None = None
    off: str | None = None
    links: tuple[tuple[str, float, float], ...] = ()
    value: str | None = None
    reset: str | None = None


@dataclass(frozen=True)
class BranchSwitch:
    """One entry of a :class:`SwitchingLaw`: guard ``guard`` fired in branch ``branch`` gives
    ``to``, or ``to_if_negative`` if the state row ``row`` (a name) is < 0 there."""

    guard: str
    branch: float
    to: float
    row: str | None = None
    to_if_negative: float = 0.0


@dataclass(frozen=True)
class SwitchingLaw:
    """A controller's switching law as data (the compiled engine applies it in C).

    Attributes
    ----------
    guards : tuple of str
        The law's guards (among the controller's guards).
    branch_parameter : int
        Where the branch is among the controller's parameters.
    switches : tuple of BranchSwitch
        The next branch per guard and branch (branches match within 0.5); a guard without an
        entry for the branch leaves it.
    drives : str
        The mode entry the law sets to ``branch * amplitude`` (the amplitude given per run).
    event : str
        The event kind recorded, with the new value, when the driven entry changes.
    """

    guards: tuple[str, ...]
    branch_parameter: int
    switches: tuple[BranchSwitch, ...]
    drives: str = "voltage_V"
    event: str = "voltage_switch"

    def next_branch(self, guard: str, x: np.ndarray, branch: Any,
                    rows: Sequence[str]) -> Any:
        """The branch after ``guard`` fired in ``branch`` at the state ``x`` (rows named by
        ``rows``)."""
        for switch in self.switches:
            if switch.guard == guard and abs(branch - switch.branch) < 0.5:
                if switch.row is not None and x[rows.index(switch.row)] < 0:
                    return switch.to_if_negative
                return switch.to
        return branch


@dataclass(frozen=True)
class Reset:
    """A declared reset map ``x+ = R(x-, p)``: ``name`` and ``map``, which builds the new
    integrated state from the dynamics (an SX of ``dyn.xe`` and ``dyn.p``, shaped like
    ``dyn.xe``)."""

    name: str
    map: Callable[[Any], ca.SX]


#: The LEAP hopper's rules: the three contacts (eq (5)) toggle their flags, the ground arms the
#: apex when it releases the foot, and the apex (the foot's top in flight) records the foot's
#: height and disarms itself.
LEAP_RULES = (
    GuardRule("ground", "touchdown", "ground_contact", "lift-off",
              links=(("apex_armed", 0.0, 1.0),)),
    GuardRule("max_stop", "max_stop_contact", "max_stop_contact", "max_stop_release"),
    GuardRule("min_stop", "min_stop_contact", "min_stop_contact", "min_stop_release"),
    GuardRule("apex", "apex", links=(("apex_armed", 0.0, 0.0),), value="foot_height_m"),
)
#: The LEAP hopper's reset maps (none: its impacts are compliant, eq (5)).
LEAP_RESETS: tuple[Reset, ...] = ()
#: The LEAP hopper's mode flags (parameters' names): its contacts', then the apex's.
LEAP_FLAGS = ("ground_contact", "max_stop_contact", "min_stop_contact", "apex_armed")

#: :attr:`Transitions.guard_rule` of a guard with no rule: Python's (a controller's) or the law's.
PYTHON_GUARD, LAW_GUARD = -1, -2


def _index(names: Sequence[str], name: str, what: str, item: str) -> int:
    if name not in names:
        raise RuleError(f"{item}: no {what} {name!r} (known: {', '.join(names)})")
    return list(names).index(name)


def _kind(kind: str, item: str) -> int:
    return _index(EVENT_KINDS, kind, "event kind", item)


class Transitions:
    """A rule table and a controller's law resolved against one solver: indices where the
    rules have names, and the CasADi functions of their values and resets.

    Parameters
    ----------
    rules : sequence of GuardRule
    resets : sequence of Reset
    law : SwitchingLaw or None
        The controller's law, or None for a controller written in Python.
    dynamics : HopperDynamics
        Its ``xe`` and ``p`` (with ``dynamics[name]`` the parameter ``name``), its
        ``controller_parameters`` and ``outputs()``.
    flag_names : sequence of str
        The parameters that are mode flags (what a rule may toggle or link).
    guard_names : sequence of str
        The solver's guards, in order.
    controller_guards : sequence of str
        Which of them are the controller's.
    state_names : sequence of str
        The rows of the integrated state.

    Raises
    ------
    RuleError
        If a rule or the law names something unknown (the message names the item).
    """

    def __init__(self, rules: Sequence[GuardRule], resets: Sequence[Reset],
                 law: SwitchingLaw | None, dynamics: Any, flag_names: Sequence[str],
                 guard_names: Sequence[str], controller_guards: Sequence[str],
                 state_names: Sequence[str]) -> None:
        self.rules, self.law = tuple(rules), law
        self.guard_names, self.state_names = tuple(guard_names), tuple(state_names)
        p = dynamics.p
        position = {p[i].name(): i for i in range(p.shape[0])}  # the parameters' rows in p

        def parameter(name: str, item: str) -> int:
            try:
                return position[dynamics[name].name()]
            except KeyError:
                raise RuleError(f"{item}: no parameter {name!r}") from None

        #: the mode flags' rows in ``p``
        self.flag_rows = {name: parameter(name, "the mode flags") for name in flag_names}

        def flag(name: str, item: str) -> int:
            return self.flag_rows[flag_names[_index(flag_names, name, "mode flag", item)]]
        signals = dynamics.outputs()
        reset_names = tuple(r.name for r in resets)
        self.guard_rule = [PYTHON_GUARD] * len(guard_names)
        self.flags, self.on, self.off, self.links, self.resets = [], [], [], [], []
        values = []
        for k, rule in enumerate(self.rules):
            item = f"rule {rule.guard!r}"
            g = _index(guard_names, rule.guard, "guard", item)
            self.guard_rule[g] = k
            self.flags.append(None if rule.flag is None else flag(rule.flag, item))
            self.on.append(_kind(rule.on, item))
            if (rule.flag is None) != (rule.off is None):
                raise RuleError(f"{item}: a rule has an off kind if and only if it has a flag")
            self.off.append(None if rule.off is None else _kind(rule.off, item))
            self.links.append(tuple((flag(name, item), float(a), float(b))
                                    for name, a, b in rule.links))
            if rule.value is not None and rule.value not in signals:
                raise RuleError(f"{item}: no signal {rule.value!r} (known: "
                                f"{', '.join(signals)})")
            values.append(None if rule.value is None else signals[rule.value])
            self.resets.append(None if rule.reset is None
                               else _index(reset_names, rule.reset, "reset", item))
        #: whether each rule records a value
        self.has_value = [v is not None for v in values]
        xe = dynamics.xe
        #: the rules' values (0 for a rule without one), one row per rule, of (xe, p)
        self.values_fn = ca.Function("leap_rule_values", [xe, p], [ca.vertcat(
            *[ca.SX(0) if v is None else v for v in values]) if values else ca.SX(0, 1)])
        #: the declared resets' new states, one column per reset, of (xe, p)
        self.resets_fn = ca.Function("leap_resets", [xe, p], [ca.horzcat(
            *[r.map(dynamics) for r in resets]) if resets else ca.SX(xe.shape[0], 0)])
        self.law_guards: tuple[int, ...] = ()
        if law is not None:
            item = "the law"
            self.law_guards = tuple(_index(controller_guards, g, "controller guard", item)
                                    for g in law.guards)
            for g in law.guards:
                self.guard_rule[list(guard_names).index(g)] = LAW_GUARD
            if not 0 <= law.branch_parameter < dynamics.controller_parameters.shape[0]:
                raise RuleError(f"{item}: no controller parameter {law.branch_parameter}")
            self.law_branch = position[dynamics.controller_parameters[
                law.branch_parameter].name()]
            self.law_drives = parameter(law.drives, item)
            self.law_event = _kind(law.event, item)
            for s in law.switches:
                if s.guard not in law.guards:
                    raise RuleError(f"{item}: no law guard {s.guard!r}")
                if s.row is not None:
                    _index(state_names, s.row, "state row", item)

    def value(self, k: int, x: np.ndarray, p: Callable[[], np.ndarray]) -> float:
        """The value rule ``k`` records at the state ``x`` (NaN without one); ``p()`` gives the
        mode's parameters."""
        if not self.has_value[k]:
            return float("nan")
        return float(self.values_fn(x, p())[k])

    def reset(self, k: int, x: np.ndarray, p: Callable[[], np.ndarray]) -> np.ndarray:
        """The state after rule ``k``'s reset (``x`` itself without one)."""
        j = self.resets[k]
        if j is None:
            return x
        return np.asarray(self.resets_fn(x, p()))[:, j].copy()


def hopper_transitions(dynamics: Any, controller: Any) -> Transitions:
    """The LEAP hopper's rules and resets (:data:`LEAP_RULES`, :data:`LEAP_RESETS`) with the
    guards of ``controller`` (between the contacts' and the apex's) and its ``law``, if it
    declares one, resolved against ``dynamics``."""
    guard_names = CONTACT_NAMES + controller.guard_names + ("apex",)
    return Transitions(LEAP_RULES, LEAP_RESETS, getattr(controller, "law", None), dynamics,
                       LEAP_FLAGS, guard_names, controller.guard_names,
                       STATE_NAMES + QUAD_NAMES)


def heard_mask(kinds: Iterable[str]) -> int:
    """The bit mask over :data:`EVENT_KINDS` of the event kinds ``kinds``."""
    return sum(1 << EVENT_KINDS.index(kind) for kind in set(kinds))


__all__ = ["BranchSwitch", "EVENT_KINDS", "GuardRule", "HOPPER_EVENTS", "LAW_GUARD",
           "LEAP_FLAGS", "LEAP_RESETS", "LEAP_RULES", "PYTHON_GUARD", "Reset", "RuleError",
           "SwitchingLaw", "Transitions", "heard_mask", "hopper_transitions"]
