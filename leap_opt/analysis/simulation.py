"""Simulating the hopper: :func:`simulate`, its result, and the energy audit of every run.

:func:`simulate` starts the hybrid system (:mod:`leap_opt.core.hybrid`) at the model's initial state
and hands it to the engine its :class:`~leap_opt.engines.integration.Integration` names (the
compiled engine where it can be built, else the CasADi engine; :mod:`leap_opt.engines`). The
integrated state is the hopper's state followed by the energy integrals of the audit, so the books
close on the integrator's own solution.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..control.controllers import BangBang, Controller
from ..core.hopper import shape_of, start_state
from ..core.hybrid import Event, HybridSolver, Lift
from ..engines.integration import SIMULATION_TOLERANCES, Integration, solver_for
from ..io import RunFolder, chosen_frame
from ..hoppers.leap.model import Model
from .steady import contact_phase, is_hop, steady_hops, whole_periods

if TYPE_CHECKING:  # matplotlib and pandas are imported where they are used
    import pandas as pd

    from ..viz.animation import HopAnimation


@dataclass(frozen=True)
class EnergyAudit:
    """Energy books over a run [J]: what came in, where it went, and what is left unexplained.

    The terms are the hybrid system's (:mod:`leap_opt.core.system`): its integrals, of which the
    declared energy sources bring energy in and every other is a loss, and the change of each
    stored energy (``<name>_change_J``). ``residual_J = sources + lift_work_J - losses -
    changes`` is zero for the exact solution, so it measures integration error. Every term
    reads as an attribute (``audit.copper_loss_J``).

    For the LEAP hopper the sources are ``electrical_in_J`` and ``emf_mismatch_J`` (the work of
    ``(Kf - Kb) I q2'``, zero when Kb = Kf); the losses ``copper_loss_J``, ``damper_loss_J``,
    ``contact_loss_J`` (the net work done on the ground and the stroke stops) and
    ``friction_loss_J`` (the stroke's and the rail's friction); the changes kinetic, gravity,
    spring and magnetic. ``lift_work_J`` is the potential energy a :class:`Lift` disturbance
    added (zero without one).

    Attributes
    ----------
    integrals : mapping of str to float
        Every integral's value over the run, in the system's order [J].
    sources : tuple of str
        Which of them bring energy in.
    changes : mapping of str to float
        The stored energies' changes, ``<name>_change_J`` [J].
    lift_work_J : float
    labels : mapping of str to str
        People's words for the terms in :meth:`report` (a term without one is named by its
        name less the unit and suffix).
    """

    integrals: Mapping[str, float]
    sources: tuple[str, ...]
    changes: Mapping[str, float]
    lift_work_J: float = 0.0
    labels: Mapping[str, str] = field(default_factory=dict, repr=False)

    def __getattr__(self, name: str) -> float:
        terms = self.__dict__  # (during unpickling the fields are not set yet)
        for part in ("integrals", "changes"):
            if name in terms.get(part, ()):
                return terms[part][name]
        raise AttributeError(f"{type(self).__name__} has no term {name!r}")

    @property
    def losses(self) -> dict[str, float]:
        """The integrals that are not sources [J]."""
        return {k: v for k, v in self.integrals.items() if k not in self.sources}

    @property
    def residual_J(self) -> float:
        """Unexplained energy [J] (see the class docstring)."""
        residual = 0.0
        for name in self.sources:
            residual += self.integrals[name]
        residual += self.lift_work_J
        for value in (*self.losses.values(), *self.changes.values()):
            residual -= value
        return residual

    def to_dict(self) -> dict[str, float]:
        """All terms and the residual, in J."""
        return {**self.integrals, **self.changes, "lift_work_J": self.lift_work_J,
                "residual_J": self.residual_J}

    def _label(self, name: str) -> str:
        if name in self.labels:
            return self.labels[name]
        for suffix in ("_change_J", "_loss_J", "_in_J", "_J"):
            if name.endswith(suffix):
                return name[:-len(suffix)].replace("_", " ")
        return name.replace("_", " ")

    def report(self) -> str:
        """The books as one equation [J], every term shown so that it adds up: the energy
        that came in (the first source always, the others and any lift where not zero)
        equals the losses (where not zero) plus the change of the stored energies plus the
        residual."""
        def terms(values: Mapping[str, float], keep_first: bool = False) -> list[str]:
            return [f"{self._label(k)} {v:.3f}" for i, (k, v) in enumerate(values.items())
                    if v or (keep_first and i == 0)]

        sources = terms({k: self.integrals[k] for k in self.sources}, keep_first=True)
        if self.lift_work_J:
            sources.append(f"lift {self.lift_work_J:.3f}")
        drawn = sum(self.integrals[k] for k in self.sources)
        share = f"{abs(self.residual_J) / drawn:.1e} of the input" if drawn > 1e-9 else "no input"
        changes = ", ".join(f"{self._label(k)} {v:.3f}" for k, v in self.changes.items())
        return (f"energy [J]: {' + '.join(sources)} = {' + '.join(terms(self.losses))} + stored "
                f"change {sum(self.changes.values()):.3f} ({changes}) + residual "
                f"{self.residual_J:.1e} ({share})")


@dataclass(frozen=True)
class SolverStats:
    """How the integration went: engine, method, tolerances, work and wall time."""

    engine: str
    method: str
    rtol: float
    atol: float
    steps: int
    integrator_calls: int
    events: int
    wall_time_s: float

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form for JSON and manifests."""
        return dict(self.__dict__)


class Signals(Mapping[str, np.ndarray]):
    """A run's signals, read like a dict: the energy integrals as integrated, and the derived
    signals (forces, voltage, contact flags, ...) evaluated at every recorded point the first
    time any of them is read. A trial read for its heights and energies does not pay for them
    (0.8 ms of a 12.7-ms 10-s trial on the compiled engine). Pickles as a plain dict.

    Parameters
    ----------
    derived_names : sequence of str
        The derived signals, in the order ``evaluate`` returns them.
    evaluate : callable
        Returns the derived signals, shape (len(derived_names), N).
    integrals : dict of str to ndarray
        The energy integrals at the recorded points [J].
    """

    def __init__(self, derived_names: Sequence[str], evaluate: Callable[[], np.ndarray],
                 integrals: dict[str, np.ndarray]) -> None:
        self._derived_names = tuple(derived_names)
        self._evaluate: Callable[[], np.ndarray] | None = evaluate
        self._values: dict[str, np.ndarray] = {}
        self._integrals = integrals

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self._integrals:
            return self._integrals[name]
        if self._evaluate is not None and name in self._derived_names:
            self._values = dict(zip(self._derived_names, self._evaluate()))
            self._evaluate = None  # and what it held (the solver, the run) is let go
        return self._values[name]

    def __contains__(self, name: object) -> bool:
        return name in self._integrals or name in self._derived_names

    def __iter__(self) -> Iterator[str]:
        return iter((*self._derived_names, *self._integrals))

    def __len__(self) -> int:
        return len(self._derived_names) + len(self._integrals)

    def __reduce__(self) -> tuple[Any, ...]:
        return dict, (dict(self),)

    def __repr__(self) -> str:
        return f"Signals({', '.join(self)})"


@dataclass(frozen=True)
class SimulationResult:
    """A simulated run of the hopper.

    Attributes
    ----------
    model : Model
        The model simulated.
    duration_s : float
        Simulated time [s].
    time_s : ndarray, shape (N,)
        Times of the recorded points [s]: at least one in every ``output_interval_s``, every
        event, and the end.
    states : ndarray, shape (N, n_state)
        The system's states at those times (SI units), named by ``state_names``.
    signals : mapping of str to ndarray
        Derived signals (foot height, ground force, coil force, voltage, ...) and the energy
        integrals from the start (``electrical_in_J``, ``copper_loss_J``, ...), SI units; the
        derived ones are evaluated when first read (:class:`Signals`).
    events : list of Event
        Located events in time order.
    energy : EnergyAudit
        Energy books over the run.
    solver : SolverStats
        Integrator statistics.
    branches : list of (float, Hashable)
        The controller's branches, each with the time [s] from which it held.
    state_names : tuple of str
        The names of the columns of ``states``.
    height : str
        The signal that is a hop's height (the foot's clearance) [m].
    """

    model: Model
    duration_s: float
    time_s: np.ndarray
    states: np.ndarray
    signals: Mapping[str, np.ndarray]
    events: list[Event]
    energy: EnergyAudit
    solver: SolverStats
    branches: list[tuple[float, Hashable]] = field(default_factory=list)
    state_names: tuple[str, ...] = ()
    height: str = "foot_height_m"
    apex_times_s: np.ndarray = field(init=False)
    apex_heights_m: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        apexes = [(e.time_s, e.value) for e in self.events if e.kind == "apex"]
        times, heights = (np.array(v, dtype=float) for v in zip(*apexes)) if apexes else \
            (np.zeros(0), np.zeros(0))
        object.__setattr__(self, "apex_times_s", times)
        object.__setattr__(self, "apex_heights_m", heights)

    def state(self, name: str) -> np.ndarray:
        """The state ``name`` (one of :attr:`state_names`) at every recorded time (SI units).

        Raises
        ------
        KeyError
            If the run's system has no state of that name (the message lists its states).
        """
        if name not in self.state_names:
            raise KeyError(f"no state {name!r} (the run's: {', '.join(self.state_names)})")
        return self.states[:, self.state_names.index(name)]

    def phase_at(self, times_s: np.ndarray) -> np.ndarray:
        """The :func:`~leap_opt.analysis.steady.contact_phase` at each of ``times_s`` [s]: by
        the ground contact at the last recorded point at or before it, and the height
        interpolated there."""
        t = self.time_s
        held = np.clip(np.searchsorted(t, times_s, "right") - 1, 0, len(t) - 1)
        return contact_phase(self.signals["ground_contact"][held],
                             np.interp(times_s, t, self.signals[self.height]))

    def mode_labels(self) -> list[str]:
        """Per recorded point: :func:`~leap_opt.analysis.steady.contact_phase` (``stance``,
        ``release`` or ``flight``, by the ``ground_contact`` signal and the height), plus ``+name``
        for every other contact signal ``name_contact`` that is set (the LEAP hopper's
        ``+max_stop``/``+min_stop``)."""
        signals = self.signals
        base = contact_phase(signals["ground_contact"], signals[self.height])
        for name in signals:
            if name.endswith("_contact") and name != "ground_contact":
                label = "+" + name.removesuffix("_contact")
                base = base + np.where(signals[name] > 0.5, label, "")
        return list(base)

    @property
    def hops(self) -> int:
        """Number of hops: flights whose foot apex clears the ground by at least the model's
        ``min_hop_clearance_m`` (:mod:`leap_opt.analysis.steady`)."""
        return int(is_hop(self.apex_heights_m, self.model.min_hop_clearance_m).sum())

    @property
    def bounces(self) -> int:
        """Number of ground bounces: lift-offs whose foot apex stays below the model's
        ``min_hop_clearance_m``."""
        return int(self.apex_heights_m.size) - self.hops

    def steady_hop_indices(self, *, intervals: bool) -> np.ndarray:
        """Indices (into :attr:`apex_times_s`) of the hops of the second half that a steady
        value takes, in whole periods of heights or (``intervals``) of hop intervals
        (:mod:`leap_opt.analysis.steady`)."""
        late, period = steady_hops(self.apex_times_s, self.apex_heights_m, self.duration_s,
                                   self.model.min_hop_clearance_m)
        return whole_periods(late, period, intervals=intervals)

    @property
    def steady_period_s(self) -> float:
        """Mean time between hops in the second half, over whole periods [s] (NaN with fewer
        than two hops)."""
        late = self.apex_times_s[self.steady_hop_indices(intervals=True)]
        return float((late[-1] - late[0]) / (late.size - 1)) if late.size > 1 else math.nan

    @property
    def steady_energy_per_hop_J(self) -> float:
        """Electrical energy drawn per hop between hops of the second half, over whole periods
        [J] (NaN with fewer than two hops)."""
        late = self.apex_times_s[self.steady_hop_indices(intervals=True)]
        if late.size < 2:
            return math.nan
        at = np.searchsorted(self.time_s, late[[0, -1]])  # every apex is a recorded point
        energy = self.signals["electrical_in_J"][at]
        return float((energy[1] - energy[0]) / (late.size - 1))

    @property
    def steady_state_height_m(self) -> float:
        """Mean foot apex height (ground clearance) of the hops in the second half, over whole
        periods [m]: ground bounces (apexes below the model's ``min_hop_clearance_m``) are
        left out, and where the hops alternate high and low an even number of them is
        averaged (:mod:`leap_opt.analysis.steady`). Zero when no hop clears the ground in the second
        half."""
        late = self.apex_heights_m[self.steady_hop_indices(intervals=False)]
        return float(late.mean()) if late.size else 0.0

    def trajectory_columns(self) -> dict[str, Any]:
        """Columns of ``trajectory.csv``, one row per recorded time: ``time_s``, the states,
        the signals (forces, voltage, contact flags, the energy integrals from the start) and
        ``mode`` (:meth:`mode_labels`)."""
        columns: dict[str, Any] = {"time_s": self.time_s}
        columns.update({name: self.states[:, i] for i, name in enumerate(self.state_names)})
        columns.update(self.signals)
        columns["mode"] = self.mode_labels()
        return columns

    def event_columns(self) -> dict[str, Any]:
        """Columns of ``events.csv``, one row per located event: ``time_s``, ``kind``, the
        voltage switched to [V] and the apex's foot height [m] (NaN for other kinds)."""
        events = self.events
        return {"time_s": [e.time_s for e in events], "kind": [e.kind for e in events],
                "voltage_V": [e.value if e.kind == "voltage_switch" else math.nan
                              for e in events],
                "foot_height_m": [e.value if e.kind == "apex" else math.nan for e in events]}

    def to_pandas(self, table: str = "trajectory") -> pd.DataFrame:
        """The run as a DataFrame: ``trajectory`` (:meth:`trajectory_columns`) or ``events``
        (:meth:`event_columns`); unit-suffixed column names."""
        tables = {"trajectory": self.trajectory_columns, "events": self.event_columns}
        return chosen_frame(tables, table)

    def summary(self) -> dict[str, Any]:
        """What ``simulate --json`` prints: the steady height, the apexes, the energy books,
        the solver's work and the model."""
        return {"steady_state_height_m": self.steady_state_height_m,
                "apex_heights_m": self.apex_heights_m, "apex_times_s": self.apex_times_s,
                "hops": self.hops, "bounces": self.bounces, "duration_s": self.duration_s,
                "energy": self.energy.to_dict(), "solver": self.solver.to_dict(),
                "model": self.model.to_dict()}

    def report(self) -> str:
        """The human summary ``simulate`` prints (heights in mm)."""
        m, e, s = self.model, self.energy, self.solver
        return "\n".join([
            f"{m.label}: k = {m.spring.stiffness_N_m:g} N/m, b = {m.damping_N_s_m:.3g} N s/m, "
            f"{self.duration_s:g} s, {s.method} ({s.engine} engine)",
            f"  hops {self.hops}{self._bounce_text()}, steady-state height "
            f"{1000 * self.steady_state_height_m:.2f} mm (mean foot apex of the hops over the "
            "second half)",
            f"  {e.report()}",
            f"  solver: {s.steps} steps, {s.events} events, {s.wall_time_s:.2f} s wall"])

    def _bounce_text(self) -> str:
        """`` and N ground bounces (apex < X mm)`` where there are any, else nothing."""
        if not self.bounces:
            return ""
        return (f" and {self.bounces} ground bounce{'s' if self.bounces > 1 else ''} (apex < "
                f"{1000 * self.model.min_hop_clearance_m:g} mm)")

    def write(self, folder: RunFolder, *, plot: bool = True, animate: bool = False) -> None:
        """``trajectory.csv``, ``events.csv`` and (``plot``) ``simulate.png`` (Fig. 7-like)
        and (``animate``) ``hop.gif`` into a run folder."""
        folder.write_csv("trajectory.csv", self.trajectory_columns())
        folder.write_csv("events.csv", self.event_columns())
        if plot:
            from ..viz.plots import plot_simulation
            plot_simulation(self, folder.file("simulate.png"))
        if animate:
            self.animate(folder.file("hop.gif"))

    def __repr__(self) -> str:
        return (f"SimulationResult({self.model.name!r}, {self.duration_s:g} s, {self.hops} "
                f"hops, steady height {1000 * self.steady_state_height_m:.2f} mm, "
                f"{self.time_s.size} points, {len(self.events)} events)")

    def animate(self, path: str | Path | None = None, **options: Any) -> HopAnimation:
        """The hopper's side view as an animated GIF (by default the run's last second at a
        quarter of real speed), written to ``path`` if given; shows inline in Jupyter.
        Options: :func:`leap_opt.viz.animation.animate`'s."""
        from ..viz.animation import animate

        return animate(self, path, **options)


def solver_for_model(model: Model, controller: Controller, integration: Integration,
                     gradient_fields: Sequence[str] = ()) -> HybridSolver:
    """The solver of ``integration`` (tolerances resolved) for ``model``'s shape (with
    friction terms wherever derivatives by friction fields are wanted) and the controller's
    class (:func:`~leap_opt.engines.integration.solver_for`)."""
    return solver_for(integration, shape_of(model, gradient_fields), type(controller))


def simulate(
    model: Model,
    controller: Controller | None = None,
    *,
    duration: float = 10.0,
    integration: Integration | None = None,
    output_interval_s: float = 1e-3,
    lift: Lift | None = None,
) -> SimulationResult:
    """Simulate the hopper from the model's initial state.

    Parameters
    ----------
    model : Model
        Parameters and initial state (torso height and stroke; velocities and current zero).
    controller : Controller, optional
        Voltage law; the paper's bang-bang law, eq (6) (:class:`BangBang`), by default.
    duration : float
        Simulated time [s]; the paper's trials last 10 s.
    integration : Integration, optional
        Engine, method (CVODES on the ODE form, IDAS on the DAE form: see
        :meth:`leap_opt.hoppers.leap.dynamics.HopperDynamics.dae_form`) and tolerances; unset
        tolerances are :data:`~leap_opt.engines.integration.SIMULATION_TOLERANCES` (rtol 1e-4, atol
        1e-5).
    output_interval_s : float
        Spacing of the recorded trajectory [s]; every event and the final state are recorded
        too.
    lift : Lift, optional
        A drop from a height in the middle of the run (its potential energy is the audit's
        ``lift_work_J``).

    Returns
    -------
    SimulationResult

    Raises
    ------
    SolverError
        If the integrator fails or the run chatters; the message says why.
    InputError
        If ``integration`` asks for the compiled engine where it cannot be built.
    """
    controller = controller or BangBang()
    settings = (integration or Integration()).with_tolerances(SIMULATION_TOLERANCES)
    solver = solver_for_model(model, controller, settings)
    steps0, calls0 = solver.steps, solver.calls
    started = time.perf_counter()
    start = solver.initial_state(model, controller, start_state(model))
    run = solver.run(model, controller, start, duration, output_interval_s=output_interval_s,
                     lift=lift)

    x_all = run.states
    ends = run.param_table[:, run.param_index[[0, -1]]]
    (stored,) = solver.stored_energy(x_all[:, [0, -1]], ends)
    change = stored[:, 1] - stored[:, 0]
    system = solver.system
    energy = EnergyAudit(
        {name: float(v) for name, v in zip(system.integral_names, x_all[system.n_state:, -1])},
        system.energy_sources,
        {f"{name}_change_J": float(v) for name, v in zip(system.stored_energies, change)},
        float(run.lift_work_J), dict(system.labels))
    stats = SolverStats(solver.engine, settings.method, settings.rtol, settings.atol,
                        solver.steps - steps0, solver.calls - calls0, len(run.events),
                        time.perf_counter() - started)
    signals = Signals(solver.signal_names, lambda: solver.signals(run),
                      {name: x_all[system.integral_index(name)]
                       for name in system.integral_names})
    return SimulationResult(model, duration, run.time_s, x_all[:system.n_state].T, signals,
                            run.events, energy, stats, run.branches, system.state_names,
                            system.height)


__all__ = ["Event", "EnergyAudit", "Lift", "Signals", "SimulationResult", "SolverStats",
           "simulate", "solver_for_model", "start_state"]
