"""The hybrid system's transition rules as data: what happens where a guard fires.

One table serves both engines: :meth:`leap_opt.core.hybrid.HybridSolver.apply_crossings` interprets
it in Python, and :mod:`leap_opt.engines.compiled` emits it into the generated C that the
driver reads (the driver knows no hopper: only these tables).

* A :class:`GuardRule` belongs to one guard of a hybrid system (:mod:`leap_opt.core.system`, whose
  ``rules`` they are): it toggles a mode flag (an entry of the
  parameter vector, such as a contact's), records an event (one kind when the flag becomes set,
  another when it becomes clear; a flagless rule, like the apex, records its ``on`` kind), sets
  other flags as a consequence (the ground arms the apex), records an output signal as the
  event's value, and may map the state through one of the system's resets ``x+ = R(x-, p)``.
* A :class:`SwitchingLaw` is a controller's law written as data (eq (6), the bang-bang law): its
  guards, where its branch sits among the controller's parameters, the next branch per guard
  and branch, and the mode entry it drives (``branch * amplitude``, the amplitude given at run
  time: the model's ``Vmax``). A controller that declares one (``law``) is applied in C.
* :attr:`Transitions.event_kinds` numbers the event kinds for the C driver: the rules' own,
  then those the engines record themselves (:data:`ENGINE_EVENTS`).

:class:`Transitions` resolves the names of a system's rules and a controller's law against the
system and the controller (guards, parameters, signals, resets) and fails at once, naming the
item, if one is unknown (:class:`RuleError`, a :class:`~leap_opt.core.system.DescriptionError`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .system import DescriptionError, HybridSystem

#: The event kinds every run may record besides its rules': a changed input, a lift.
ENGINE_EVENTS = ("voltage_switch", "lift")
#: The events a controller may hear
#: (:meth:`~leap_opt.core.controller.Controller.after_hopper_event`).
HOPPER_EVENTS = frozenset({"touchdown", "lift-off", "apex"})


class RuleError(DescriptionError, ValueError):
    """A rule or a law names a guard, flag, signal, state row or reset the system does not
    have, a guard has no rule or two, or no rule records the apex: ``system: item: what``."""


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
        The name of one of the system's resets, applied to the state (None: the identity).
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


#: :attr:`Transitions.guard_rule` of a guard with no rule: Python's (a controller's) or the law's.
PYTHON_GUARD, LAW_GUARD = -1, -2


class Transitions:
    """A hybrid system's rules and a controller's law resolved against the system and the
    controller: indices where the rules have names, and the CasADi functions of their values
    and resets.

    Parameters
    ----------
    system : HybridSystem
        Its guards (the controller's go between its mode guards and its observers), mode
        flags, parameters, outputs, resets and ``rules``.
    controller : Controller
        Its guards' names and its ``law``, if it declares one (None: a controller written in
        Python).

    Raises
    ------
    RuleError
        If a rule or the law names something unknown (the message names the item).
    """

    def __init__(self, system: HybridSystem, controller: Any) -> None:
        law = getattr(controller, "law", None)
        self.rules, self.law = tuple(system.rules), law
        self.guard_names = system.guard_names(controller.guard_names)
        self.state_names = system.state_names + system.integral_names

        def index(names: Sequence[str], name: str, what: str, item: str) -> int:
            if name not in names:
                raise RuleError(system.name, item,
                                f"no {what} {name!r} (known: {', '.join(names)})")
            return list(names).index(name)

        kinds = [k for rule in self.rules for k in (rule.on, rule.off) if k is not None]
        #: every event kind a run of the system may record, as the C driver numbers them
        self.event_kinds = tuple(dict.fromkeys(
            (*kinds, *ENGINE_EVENTS, *(() if law is None else (law.event,)))))

        def kind(name: str, item: str) -> int:
            return index(self.event_kinds, name, "event kind", item)

        #: the mode flags' rows in ``p``
        self.flag_rows = {name: system.parameter_index(name) for name in system.flags}

        def flag(name: str, item: str) -> int:
            index(system.flags, name, "mode flag", item)
            return self.flag_rows[name]
        signals, reset_names = system.outputs, tuple(system.resets)
        self.guard_rule = [PYTHON_GUARD] * len(self.guard_names)
        self.flags: list[int | None] = []
        self.on: list[int] = []
        self.off: list[int | None] = []
        self.links: list[tuple[tuple[int, float, float], ...]] = []
        self.resets: list[int | None] = []
        values = []
        for k, rule in enumerate(self.rules):
            item = f"rule {rule.guard!r}"
            g = index(self.guard_names, rule.guard, "guard", item)
            if self.guard_rule[g] != PYTHON_GUARD:
                raise RuleError(system.name, item, "is the guard's second rule (one a guard)")
            self.guard_rule[g] = k
            self.flags.append(None if rule.flag is None else flag(rule.flag, item))
            self.on.append(kind(rule.on, item))
            if (rule.flag is None) != (rule.off is None):
                raise RuleError(system.name, item,
                                "a rule has an off kind if and only if it has a flag")
            self.off.append(None if rule.off is None else kind(rule.off, item))
            self.links.append(tuple((flag(name, item), float(a), float(b))
                                    for name, a, b in rule.links))
            if rule.value is not None:
                index(tuple(signals), rule.value, "signal", item)
            values.append(None if rule.value is None else signals[rule.value])
            self.resets.append(None if rule.reset is None
                               else index(reset_names, rule.reset, "reset", item))
        for guard in system.guards:
            if self.guard_rule[self.guard_names.index(guard.name)] == PYTHON_GUARD:
                raise RuleError(system.name, f"guard {guard.name!r}",
                                "has no rule (what its crossing does: a GuardRule)")
        apex = [rule.guard for rule in self.rules if rule.on == "apex"]
        if len(apex) != 1:
            raise RuleError(system.name, "rules", f"{len(apex)} rules record an 'apex' (one "
                            f"must: a hop's top, by which runs count hops and orbits return)")
        #: the guard whose rule records a hop's apex
        self.apex_guard = self.guard_names.index(apex[0])
        #: whether each rule records a value
        self.has_value = [v is not None for v in values]
        xe, p = system.xe, system.p
        #: the rules' values (0 for a rule without one), one row per rule, of (xe, p)
        self.values_fn = ca.Function("leap_rule_values", [xe, p], [ca.vertcat(
            *[ca.SX(0) if v is None else v for v in values]) if values else ca.SX(0, 1)])
        #: the resets' new integrated states (the integrals carried), one column per reset
        self.resets_fn = ca.Function("leap_resets", [xe, p], [ca.horzcat(
            *[system.integrated_reset(name) for name in reset_names])
            if reset_names else ca.SX(xe.shape[0], 0)])
        self.law_guards: tuple[int, ...] = ()
        if law is not None:
            item = "the law"
            self.law_guards = tuple(index(controller.guard_names, g, "controller guard", item)
                                    for g in law.guards)
            for g in law.guards:
                self.guard_rule[self.guard_names.index(g)] = LAW_GUARD
            start, stop, _ = system.controller_slots.indices(len(system.parameter_names))
            if not 0 <= law.branch_parameter < stop - start:
                raise RuleError(system.name, item,
                                f"no controller parameter {law.branch_parameter}")
            self.law_branch = start + law.branch_parameter
            self.law_drives = index(system.parameter_names, law.drives, "parameter", item)
            self.law_event = kind(law.event, item)
            for switch in law.switches:
                if switch.guard not in law.guards:
                    raise RuleError(system.name, item, f"no law guard {switch.guard!r}")
                if switch.row is not None:
                    index(self.state_names, switch.row, "state row", item)

    def rule_reset(self, guard: int) -> int | None:
        """The column of :attr:`resets_fn` that guard ``guard``'s rule applies (None: none)."""
        k = self.guard_rule[guard]
        return None if k < 0 else self.resets[k]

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


    def heard_mask(self, kinds: Iterable[str]) -> int:
        """The bit mask over :attr:`event_kinds` of those among ``kinds`` (the system may not
        record them all)."""
        return sum(1 << self.event_kinds.index(kind) for kind in set(kinds)
                   if kind in self.event_kinds)


__all__ = ["BranchSwitch", "ENGINE_EVENTS", "GuardRule", "HOPPER_EVENTS", "LAW_GUARD",
           "PYTHON_GUARD", "RuleError", "SwitchingLaw", "Transitions"]
