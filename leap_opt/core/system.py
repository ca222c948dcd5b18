"""A hopper's hybrid dynamics as a declaration: what every engine, the energy audit, the orbit
solver and the studies derive from.

A :class:`HybridSystem` holds CasADi (SX) expressions in a state vector ``x`` and a parameter
vector ``p``, each entry named:

* the **states** and their smooth **flow** ``x' = f(x, p)``; the **integrals** (the energy
  audit's path integrals, integrated as extra states after ``x``) and their integrands;
  optionally an index-1 **algebraic form** of the same flow for IDAS;
* the **parameters**: the model's values (``model_slots``), the mode's entries (its flags and
  the **input**, the coil voltage), the controller's slots and the integration's own entry (the
  contacts' ``release_speed``), in one vector, so that one built integrator serves every model
  of a shape and every mode: the engines fill each part by these names
  (:meth:`leap_opt.core.hybrid.HybridSolver.mode_parameters`);
* the **guards**: ``g(x, p) >= 0`` while the mode holds, crossing to ``< 0`` where it must
  change (one root direction for all). *Mode* guards (contacts) come first, then the
  controller's guards (:meth:`HybridSystem.guard_vector` puts them there), then *observer*
  guards (an apex), which record an event and change no flow;
* the **mode flags** (entries of ``p``: a contact's, the apex's) and the **rules** that say
  what happens where each of the system's guards fires (:mod:`leap_opt.core.transitions`: a flag
  toggled, an event recorded, linked flags set, a reset applied);
* the **resets** ``x+ = R(x-, p)`` by name (a rule names the one it applies);
* the **stored energies** and which integrals bring energy in, from which the audit's books
  are kept; named **outputs** (signals) and the output that is a hop's **height**;
* **Poincaré sections** for periodic orbits (:class:`Section`).

The system is built once per shape of the equations and number of controller slots
(:meth:`~leap_opt.hoppers.leap.dynamics.ModelShape.system` for the LEAP hopper) and checked when it
is built: an inconsistent dimension, an unknown name or a reset of the wrong size raises
:class:`DescriptionError` naming the system and the item.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from types import MappingProxyType
from typing import TYPE_CHECKING

import casadi as ca

from ..errors import InputError

if TYPE_CHECKING:
    from .transitions import GuardRule


class DescriptionError(InputError):
    """A hybrid system's declaration is inconsistent: ``system: item: what is wrong``.

    Parameters
    ----------
    system : str
        The system's name.
    item : str
        What is at fault (``flow``, ``guard 'apex'``, ``reset 'impact'``).
    problem : str
        What is wrong with it.
    """

    def __init__(self, system: str, item: str, problem: str) -> None:
        super().__init__(system, item, problem)


@dataclass(frozen=True, eq=False)
class Guard:
    """A zero-crossing function: ``>= 0`` while the mode holds, the mode ends where it crosses
    to ``< 0``.

    Attributes
    ----------
    name : str
        The guard's name (event rules and results refer to it).
    expression : casadi.SX
        A scalar in the system's ``x`` and ``p``.
    observer : bool
        True for a guard that records an event and changes no flow (a foot apex): observers
        follow the controller's guards.
    """

    name: str
    expression: ca.SX
    observer: bool = False


@dataclass(frozen=True)
class Section:
    """A Poincaré section: where a periodic orbit's return map is taken.

    Attributes
    ----------
    guard : str
        The guard that ends a return (an apex).
    coordinates : tuple of str
        The states kept as the section's coordinates.
    equal : mapping of str to str
        States fixed by the section, each equal to a coordinate there (at a foot apex the
        stroke's rate equals the torso's).
    cyclic : tuple of str
        States carried along and not solved for (a forward position). Every state in none
        of these is zero on the section (a bouncing mass's speed at its apex).
    """

    guard: str
    coordinates: tuple[str, ...]
    equal: Mapping[str, str] = field(default_factory=dict)
    cyclic: tuple[str, ...] = ()


@dataclass(frozen=True)
class AlgebraicForm:
    """The flow as a semi-explicit index-1 DAE (for IDAS): ``x' = f_d(x, z, p)``,
    ``0 = f_a(x, z, p)``, and the explicit values of ``z`` that make it consistent.

    Attributes
    ----------
    z : casadi.SX
        The algebraic variables (for a mechanism, its accelerations).
    flow : casadi.SX
        ``x'`` of the state *and* its integrals in ``x``, ``z`` and ``p``.
    residual : casadi.SX
        ``f_a``, as many rows as ``z``.
    explicit : casadi.SX
        ``z`` in ``x`` and ``p`` alone (a consistent start after every mode change).
    """

    z: ca.SX
    flow: ca.SX
    residual: ca.SX
    explicit: ca.SX


@dataclass(frozen=True, eq=False)
class HybridSystem:
    """A hybrid system's declaration (see the module docstring).

    Attributes
    ----------
    name : str
        What messages call it.
    state_names : tuple of str
        One name (with its unit) per row of ``x``.
    x : casadi.SX
        The state's symbols.
    integral_names : tuple of str
        One name per integral (energy integrals, [J]).
    integrals : casadi.SX
        Their symbols, integrated after the state.
    parameter_names : tuple of str
        One name per entry of ``p``.
    p : casadi.SX
        The parameters' symbols.
    flow : casadi.SX
        ``x'`` in ``x`` and ``p``.
    integrands : casadi.SX
        The integrals' rates [W].
    guards : tuple of Guard
        Mode guards, then observers (the controller's guards go between them).
    controller_slots : slice
        Where in ``p`` the controller's parameters are.
    model_slots : slice
        Where in ``p`` the model's values are (the hopper's ``parameters(model)``).
    stored_energies : mapping of str to casadi.SX
        Energies [J] whose changes the audit books.
    energy_sources : tuple of str
        The integrals that bring energy in; every other integral is a loss. The first is the
        energy a hop draws, which studies report per hop (the LEAP hopper's electrical
        input).
    outputs : mapping of str to casadi.SX
        Named signals (SI units) in ``x`` and ``p``.
    height : str
        The output that is a hop's height [m].
    flags : tuple of str
        The parameters that are mode flags (0 or 1).
    rules : tuple of GuardRule
        What firing each of the system's guards does (:mod:`leap_opt.core.transitions`).
    resets : mapping of str to casadi.SX
        ``x+ = R(x-, p)`` by name, each as many rows as ``x`` (the integrals carry on), or as
        ``xe`` (the integrals too: an impact books the work it does); a rule without one
        keeps ``x``.
    sections : mapping of str to Section
        Poincaré sections by name.
    algebraic : AlgebraicForm or None
        The flow's DAE form for IDAS, if the system has one (without one IDAS integrates the
        flow itself: :attr:`algebraic_form`).
    labels : mapping of str to str
        People's words for names (of integrals and stored energies) in reports, where the
        name less its unit is not the word (``contact_loss_J``: "contacts").
    input : str or None
        The parameter a controller sets (its ``voltage``: the coil voltage [V]); None for a
        system without one.
    release_speed : str or None
        The parameter the engines set to their contact release speed [m/s]
        (:attr:`leap_opt.core.hybrid.HybridSolver.release_speed`), if the guards use one.
    lifted : tuple of str
        The states a :class:`~leap_opt.core.hybrid.Lift` raises (the absolute heights: a lift moves
        the whole hopper up).

    Every entry of ``p`` is a model value, a flag, the input, a controller slot or the
    release speed, and only one of them.
    """

    name: str
    state_names: tuple[str, ...]
    x: ca.SX
    integral_names: tuple[str, ...]
    integrals: ca.SX
    parameter_names: tuple[str, ...]
    p: ca.SX
    flow: ca.SX
    integrands: ca.SX
    guards: tuple[Guard, ...]
    controller_slots: slice
    model_slots: slice
    stored_energies: Mapping[str, ca.SX]
    energy_sources: tuple[str, ...]
    outputs: Mapping[str, ca.SX]
    height: str
    flags: tuple[str, ...] = ()
    rules: tuple[GuardRule, ...] = ()
    resets: Mapping[str, ca.SX] = field(default_factory=dict)
    sections: Mapping[str, Section] = field(default_factory=dict)
    algebraic: AlgebraicForm | None = None
    labels: Mapping[str, str] = field(default_factory=dict)
    input: str | None = None
    release_speed: str | None = None
    lifted: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        # every expression dense (a structural zero, such as an integrand declared SX(1, 1),
        # would leave a hole in the engines' dense buffers and the generated C's outputs)
        dense = {name: ca.densify(getattr(self, name)) for name in ("flow", "integrands")}
        dense["guards"] = tuple(replace(g, expression=ca.densify(g.expression))
                                for g in self.guards)
        for name in ("stored_energies", "outputs", "resets"):
            dense[name] = {k: ca.densify(v) for k, v in getattr(self, name).items()}
        for name, value in dense.items():
            object.__setattr__(self, name, value)
        for name in ("stored_energies", "outputs", "resets", "sections", "labels"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))
        self._check()

    # --- the derived forms engines use -----------------------------------------------------

    @cached_property
    def xe(self) -> ca.SX:
        """The integrated vector: the state, then its integrals."""
        return ca.vertcat(self.x, self.integrals)

    @cached_property
    def flow_with_integrals(self) -> ca.SX:
        """``xe' = [f; integrands]``."""
        return ca.vertcat(self.flow, self.integrands)

    @property
    def controller_parameters(self) -> ca.SX:
        """The controller's slots of ``p``."""
        return self.p[self.controller_slots]

    def ode_form(self) -> dict[str, ca.SX]:
        """The ODE form of ``xe`` (for CVODES)."""
        return {"x": self.xe, "p": self.p, "ode": self.flow_with_integrals}

    @cached_property
    def algebraic_form(self) -> AlgebraicForm:
        """:attr:`algebraic`, or without one the flow itself as a DAE with no algebraic
        variables (IDAS integrates either)."""
        if self.algebraic is not None:
            return self.algebraic
        empty = ca.SX(0, 1)
        return AlgebraicForm(empty, self.flow_with_integrals, empty, empty)

    def dae_form(self) -> dict[str, ca.SX]:
        """The DAE form of ``xe`` (for IDAS: :attr:`algebraic_form`)."""
        a = self.algebraic_form
        return {"x": self.xe, "z": a.z, "p": self.p, "ode": a.flow, "alg": a.residual}

    def integrated_reset(self, name: str) -> ca.SX:
        """The reset ``name`` of the integrated state ``xe`` (the integrals carried where the
        reset does not map them)."""
        reset = self.resets[name]
        return reset if reset.shape[0] == self.xe.shape[0] else ca.vertcat(reset,
                                                                           self.integrals)

    def guard_vector(self, controller_guards: ca.SX) -> ca.SX:
        """Every guard in the order the engines index them: the mode guards, the controller's
        ``controller_guards``, the observers."""
        modes = [g.expression for g in self.guards if not g.observer]
        observers = [g.expression for g in self.guards if g.observer]
        return ca.densify(ca.vertcat(*modes, controller_guards, *observers))

    def guard_names(self, controller_guard_names: tuple[str, ...]) -> tuple[str, ...]:
        """The names of :meth:`guard_vector`'s rows."""
        return (tuple(g.name for g in self.guards if not g.observer) + controller_guard_names
                + tuple(g.name for g in self.guards if g.observer))

    # --- names ---------------------------------------------------------------------------

    @cached_property
    def n_state(self) -> int:
        """Rows of ``x``."""
        return len(self.state_names)

    def state_index(self, name: str) -> int:
        """The row of the state ``name`` in ``x`` (and ``xe``)."""
        return self._index(self.state_names, name, "state")

    def integral_index(self, name: str) -> int:
        """The row of the integral ``name`` in ``xe``."""
        return self.n_state + self._index(self.integral_names, name, "integral")

    def parameter_index(self, name: str) -> int:
        """The entry of the parameter ``name`` in ``p``."""
        return self._index(self.parameter_names, name, "parameter")

    def _index(self, names: tuple[str, ...], name: str, kind: str) -> int:
        try:
            return names.index(name)
        except ValueError:
            raise DescriptionError(self.name, kind, f"none named {name!r} (its {kind}s: "
                                   f"{', '.join(names)})") from None

    # --- checks when built ------------------------------------------------------------------

    def _check(self) -> None:
        def fail(item: str, problem: str) -> None:
            raise DescriptionError(self.name, item, problem)

        def column(item: str, expr: ca.SX, rows: int) -> None:
            if expr.shape != (rows, 1):
                fail(item, f"has shape {expr.shape}, expected ({rows}, 1)")

        def named(item: str, names: tuple[str, ...], symbols: ca.SX) -> None:
            if len(set(names)) != len(names):
                fail(item, f"repeat a name: {', '.join(names)}")
            column(f"{item} symbols", symbols, len(names))
            if not symbols.is_symbolic():
                fail(f"{item} symbols", "must be plain symbols")

        named("states", self.state_names, self.x)
        named("integrals", self.integral_names, self.integrals)
        named("parameters", self.parameter_names, self.p)
        column("flow", self.flow, self.n_state)
        column("integrands", self.integrands, len(self.integral_names))
        inputs = ca.vertcat(self.x, self.integrals, self.p)

        def closed(item: str, expr: ca.SX) -> None:
            free = [str(s) for s in ca.symvar(expr) if not ca.depends_on(s, inputs)]
            if free:
                fail(item, f"uses symbols that are neither states nor parameters: "
                           f"{', '.join(free)}")

        closed("flow", ca.vertcat(self.flow, self.integrands))
        guard_names = [g.name for g in self.guards]
        for guard in self.guards:
            if not guard.name:
                fail("a guard", "has no name")
            column(f"guard {guard.name!r}", guard.expression, 1)
            closed(f"guard {guard.name!r}", guard.expression)
        if len(set(guard_names)) != len(guard_names):
            fail("guards", f"repeat a name: {', '.join(guard_names)}")
        n_p = len(self.parameter_names)
        owner: dict[int, str] = {}

        def own(item: str, rows: range) -> None:
            for row in rows:
                if row in owner:
                    fail(item, f"parameter {self.parameter_names[row]!r} is already "
                               f"{owner[row]}")
                owner[row] = item

        for item, part in (("controller slots", self.controller_slots),
                           ("model slots", self.model_slots)):
            start, stop, step = part.start or 0, part.stop, part.step or 1
            if stop is None or step != 1 or not 0 <= start <= stop <= n_p:
                fail(item, f"{part} is not a range of p's {n_p} entries")
            own(item, range(start, stop))
        for item, names in (("mode flags", self.flags),
                            ("input", () if self.input is None else (self.input,)),
                            ("release speed",
                             () if self.release_speed is None else (self.release_speed,))):
            for name in names:
                if name not in self.parameter_names:
                    fail(item, f"{name!r} is not a parameter")
                row = self.parameter_names.index(name)
                own(item, range(row, row + 1))
        loose = [name for row, name in enumerate(self.parameter_names) if row not in owner]
        if loose:
            fail("parameters", f"{', '.join(loose)} are neither model values, flags, the "
                               f"input, controller slots nor the release speed")
        for state in self.lifted:
            if state not in self.state_names:
                fail("lifted states", f"{state!r} is not a state")
        for name, reset in self.resets.items():
            if reset.shape not in ((self.n_state, 1), (self.xe.shape[0], 1)):
                fail(f"reset {name!r}", f"has shape {reset.shape}, expected "
                                        f"({self.n_state}, 1), or ({self.xe.shape[0]}, 1) "
                                        f"with the integrals")
            closed(f"reset {name!r}", reset)
        for name, energy in self.stored_energies.items():
            column(f"stored energy {name!r}", energy, 1)
        for name, signal in self.outputs.items():
            column(f"output {name!r}", signal, 1)
            closed(f"output {name!r}", signal)
        if not self.energy_sources:
            fail("energy sources", "none named (the first is the energy a hop draws)")
        for source in self.energy_sources:
            if source not in self.integral_names:
                fail("energy source", f"{source!r} is not an integral")
        if self.height not in self.outputs:
            fail("height", f"{self.height!r} is not an output")
        for name, section in self.sections.items():
            if section.guard not in guard_names:
                fail(f"section {name!r}", f"names the unknown guard {section.guard!r}")
            named_states = (*section.coordinates, *section.equal, *section.equal.values(),
                            *section.cyclic)
            for state in named_states:
                if state not in self.state_names:
                    fail(f"section {name!r}", f"names the unknown state {state!r}")
        if self.algebraic is not None:
            a = self.algebraic
            column("algebraic flow", a.flow, self.n_state + len(self.integral_names))
            column("algebraic residual", a.residual, a.z.numel())
            column("algebraic explicit values", a.explicit, a.z.numel())


__all__ = ["AlgebraicForm", "DescriptionError", "Guard", "HybridSystem", "Section"]
