"""One hop of the return map, integrated and differentiated: sensitivities over every mode,
joined at each event by the saltation rule and projected onto the section at the final apex."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...core.controller import Controller
from ...core.hybrid import HybridRun, HybridSolver, HybridState, apex_segments
from ...hoppers.leap.model import Model
from ...core.hopper import start_state
from .section import SectionRows, saltation, section_rows

@dataclass
class _Hop:
    """One hop of the return map: its run, the integrated state at the next apex, and for a
    differentiated hop that state's derivatives with respect to ``[s, design fields]``: the
    section coordinates (of the period's first apex, in a period of hops) and the fields. The
    derivatives hold the hopper's state's rows, and the energy integrals' only with design
    fields; the properties read them (None for a hop integrated without them)."""

    run: HybridRun
    end: np.ndarray
    end_dx: np.ndarray | None
    section: SectionRows
    height_m: float
    height_x: np.ndarray  # d(height)/d(integrated state) at the end
    drawn_row: int  # the row of the energy drawn (the system's first energy source)

    @property
    def s_next(self) -> np.ndarray:
        """The section coordinates at the next apex."""
        return self.section.coordinates(self.end)

    @property
    def jac_s(self) -> np.ndarray | None:
        """dP/ds on the section (n_s x n_s)."""
        n_s = len(self.section.rows)
        return None if self.end_dx is None else self.section.coordinates(self.end_dx)[:, :n_s]

    @property
    def jac_p(self) -> np.ndarray | None:
        """dP/d(design fields) (n_s x n_fields)."""
        n_s = len(self.section.rows)
        return None if self.end_dx is None else self.section.coordinates(self.end_dx)[:, n_s:]

    @property
    def height_row(self) -> np.ndarray | None:
        """d(apex height)/d[s, design fields]."""
        if self.end_dx is None:
            return None
        return self.height_x[:self.end_dx.shape[0]] @ self.end_dx

    @property
    def energy_row(self) -> np.ndarray | None:
        """d(energy drawn)/d[s, design fields] (None without design fields)."""
        if self.end_dx is None or self.end_dx.shape[0] <= self.drawn_row:
            return None
        return self.end_dx[self.drawn_row]


def _hop(solver: HybridSolver, model: Model, controller: Controller, start: HybridState,
         max_hop_s: float, field_models: Sequence[tuple[Model, Model, float]] | None,
         run: HybridRun | None = None, start_dx: np.ndarray | None = None) -> _Hop:
    """Integrate one hop from an apex (unless its ``run`` is given: one integrated from
    ``start`` before) and, unless ``field_models`` is None, differentiate it (see the module
    docstring): with respect to the section coordinates at ``start``, or to those of an
    earlier apex when ``start_dx`` (``start.x``'s derivatives with respect to them and the
    fields) is given.

    ``field_models`` holds, per design field, the model with the field raised and lowered and
    the difference of the two values: the parameter vector of every mode is differentiated
    with respect to the field by central differences of its (algebraic) packing.
    """
    if run is None:  # the events and segments are what a hop is for: no output grid
        run = solver.run(model, controller, start, max_hop_s, output_interval_s=max_hop_s,
                         stop_at_apex=True)
    last = run.segments[-1]
    if not last.fired or last.fired[0] != solver.transitions.apex_guard:
        raise NoFlight(f"no foot apex within {max_hop_s:g} s of the last one")
    if field_models is None:
        return _make_hop(solver, run, last.x1.copy(), None)
    section = section_rows(solver.system)
    n_s, n_f = len(section.rows), len(field_models)
    # perturbation of the integrated state w.r.t. [s (section coordinates), design fields]; of
    # the energy integrals too only for the design fields' energy gradients (cheaper without)
    n_rows = solver.n_state if n_f else solver.system.n_state
    dx = start_dx if start_dx is not None else section.directions(n_rows, n_s + n_f)
    if any(not seg.fired for seg in run.segments):
        raise ValueError("orbit sensitivities need a controller without time events")
    mode = start
    for seg in run.segments:
        dp = np.zeros((seg.p.size, n_s + n_f))  # the section coordinates leave p alone
        for col, (plus, minus, width) in enumerate(field_models, start=n_s):
            dp[:, col] = (solver.mode_parameters(plus, controller, mode)
                          - solver.mode_parameters(minus, controller, mode)) / width
        _, dx = solver.propagate(seg.x0, seg.p, seg.t1 - seg.t0, dx, dp)
        rhs_minus, g_x, g_p = (a.copy() for a in solver.guard_derivatives(seg.x1, seg.p))
        rhs_minus, g_x = rhs_minus[:n_rows], g_x[:, :n_rows]
        guard = seg.fired[0]
        slope = g_x[guard] @ rhs_minus[:, 0]
        dt = -(g_x[guard] @ dx + g_p[guard] @ dp) / slope
        if seg is last:  # onto the section: the next apex comes earlier or later
            dx = dx + np.outer(rhs_minus[:, 0], dt)
        else:
            reset = solver.reset_derivatives(guard, seg.x1, seg.p)
            if reset is None:
                x_plus, reset_x, reset_p_dp = seg.x1, None, None
            else:
                x_plus, jx, jp = reset
                reset_x, reset_p_dp = jx[:n_rows, :n_rows], jp[:n_rows] @ dp
            rhs_plus = solver.guard_derivatives(x_plus, seg.p_next)[0][:n_rows, 0]
            dx = saltation(dx, dt, rhs_minus[:, 0], rhs_plus, reset_x, reset_p_dp)
        mode = seg.after
    return _make_hop(solver, run, last.x1.copy(), dx)


def _make_hop(solver: HybridSolver, run: HybridRun, end: np.ndarray,
              end_dx: np.ndarray | None) -> _Hop:
    height, height_x = solver.height_derivatives(end, run.segments[-1].p)
    system = solver.system
    return _Hop(run, end, end_dx, section_rows(system), float(height[0, 0]),
                height_x[0].copy(), system.integral_index(system.energy_sources[0]))


def _period(solver: HybridSolver, model: Model, controller: Controller, start: HybridState,
            max_hop_s: float, field_models: Sequence[tuple[Model, Model, float]] | None,
            hops: int, runs: Sequence[HybridRun] | None = None) -> list[_Hop]:
    """``hops`` hops in a row from an apex (the ``runs`` of an earlier call reused), each
    differentiated (unless ``field_models`` is None) with respect to the first apex's section
    coordinates: the last one's ``s_next`` and ``jac_s`` are those of ``P`` applied ``hops``
    times. The energy integrals run on through the period."""
    period: list[_Hop] = []
    dx = None
    for i in range(hops):
        hop = _hop(solver, model, controller, start, max_hop_s, field_models,
                   runs[i] if runs else None, dx)
        period.append(hop)
        start, dx = hop.run.final, hop.end_dx
    return period


class NoFlight(Exception):
    """The foot did not leave the ground (or no apex came) where a hop was expected."""


def last_apex_state(solver: HybridSolver, model: Model, controller: Controller,
                    duration: float) -> HybridState:
    """The hybrid state at the last foot apex of a short simulation from the initial state
    (``NoFlight`` if there is none)."""
    start = solver.initial_state(model, controller, start_state(model))
    run = solver.run(model, controller, start, duration, output_interval_s=duration)
    apexes = apex_segments(solver, run)
    if not apexes:
        raise NoFlight(f"the foot never left the ground in {duration:g} s")
    return apexes[-1].after
