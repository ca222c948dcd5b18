"""An optimal hop: its phases, its open-loop replay, the trajectory apex to apex, the profile
as a controller, and its report."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..control.controllers import HOP_PHASES, VoltageProfile
from ..core.hopper import hopper_of, shape_of
from ..core.hybrid import HybridRun
from ..engines.integration import Integration
from ..io import RunFolder, data_frame
from ..hoppers.leap.model import Model, with_fields
from ..analysis.orbit import Orbit
from ..status import Status
from .problem import OptimalHopProblem

if TYPE_CHECKING:  # pandas is imported where it is used
    import pandas as pd


@dataclass(frozen=True)
class Phase:
    """One phase of an optimal hop: its intervals' start times [s, from the apex], lengths [s]
    and voltages [V], and the states at its nodes (``nodes``: one row per state of the
    hopper's declaration, one column per interval boundary, first and last included)."""

    name: str
    start_s: float
    durations_s: np.ndarray
    voltages_V: np.ndarray
    nodes: np.ndarray

    @property
    def node_times_s(self) -> np.ndarray:
        """Times of the nodes [s from the apex]."""
        return self.start_s + np.concatenate([[0.0], np.cumsum(self.durations_s)])


@dataclass(frozen=True)
class Replay:
    """The optimal profile played open loop in the full hybrid simulator.

    ``mode`` is ``open loop`` (the apex heights of ``hops`` hops from the periodic state all
    stay within 2 % of the prediction; ``height_m`` is their mean over the second half) or
    ``one hop`` (the open-loop orbit drifts off, as an unstable one would; ``height_m`` is the
    apex after one hop from the periodic state, which is what the prediction is about).
    """

    mode: str
    height_m: float
    energy_per_hop_J: float
    apex_heights_m: np.ndarray
    run: HybridRun


@dataclass(frozen=True)
class OptimalHop:
    """The solution of an :class:`~leap_opt.optimal.problem.OptimalHopProblem`.

    Attributes
    ----------
    status : Status
        ``optimal``, ``acceptable`` (IPOPT's reduced tolerances), ``infeasible`` or
        ``not converged`` (the message gives IPOPT's status).
    objective : str
        The objective solved.
    height_m : float
        Apex foot clearance of the periodic hop [m].
    energy_per_hop_J, copper_loss_per_hop_J : float
        Electrical energy drawn and lost in the coil's resistance per hop [J].
    period_s : float
        Apex to apex [s].
    phases : list of Phase
        The shot phases (for the LEAP hopper ``flight_down`` only with flight actuation).
    durations_s : dict of str to float
        Every phase's length in the order of the hop, closed-form ones included (the LEAP
        hopper's ``flight_down``, ``stance``, ``flight_up``, ``locked_ascent``).
    design : dict of str to float
        Values of the designed model fields (empty without a design).
    solver : dict
        IPOPT's ``return_status``, ``iterations``, ``wall_time_s`` (solve), ``build_time_s``.
    message : str
        For people.
    simulator : Integration
        How the hybrid simulator ran the bang-bang orbit and the replay: the engine that ran
        and the tolerances used.
    """

    status: Status
    objective: str
    height_m: float
    energy_per_hop_J: float
    copper_loss_per_hop_J: float
    period_s: float
    phases: list[Phase]
    durations_s: dict[str, float]
    design: dict[str, float]
    solver: dict[str, Any]
    message: str
    simulator: Integration
    bang_bang: Orbit | None = None
    bang_bang_hop: HybridRun | None = None
    replay: Replay | None = None
    #: IPOPT's primal and dual values at the end, to warm-start a problem of the same shape
    #: (``optimal_hop(..., start=hop)``)
    warm_start: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    #: What was solved: the problem and the model (before the design)
    problem: OptimalHopProblem | None = field(default=None, repr=False)
    model: Model | None = field(default=None, repr=False)

    def trajectory(self, model: Model | None = None, points: int = 40) -> dict[str, np.ndarray]:
        """The hop apex to apex [s from the apex]: the shot phases at their nodes, the
        closed-form ones (:meth:`~leap_opt.core.hop_plan.HopPlan.closed_form`) at ``points``
        times each. Columns ``time_s``, ``phase``, ``voltage_V`` (the voltage from that time
        on), the declaration's states and ``foot_height_m``. ``model`` is the one solved (by
        default :attr:`model`).
        """
        design_model = with_design(model or self.model, self.design)
        plan = hopper_of(design_model).optimal_hop
        closed = plan.closed_form(self, design_model, points)
        shot = {p.name: p for p in self.phases}
        rows: list[tuple[np.ndarray, str, np.ndarray, np.ndarray]] = []
        for name in self.durations_s:
            if name in shot:
                phase = shot[name]
                rows.append((phase.node_times_s, name, np.append(phase.voltages_V, 0.0),
                             phase.nodes))
            else:
                times, states = closed[name]
                rows.append((times, name, np.zeros(times.size), states))
        columns: dict[str, Any] = {
            "time_s": np.concatenate([r[0] for r in rows]),
            "phase": np.concatenate([np.full(r[0].size, r[1], dtype=object) for r in rows]),
            "voltage_V": np.concatenate([r[2] for r in rows])}
        states = np.column_stack([r[3] for r in rows])
        names = shape_of(design_model).system(0).state_names
        columns.update({name: states[i] for i, name in enumerate(names)})
        columns["foot_height_m"] = plan.height(states)
        return columns

    @property
    def success(self) -> bool:
        """True for ``optimal`` and ``acceptable``."""
        return self.status in (Status.OPTIMAL, Status.ACCEPTABLE)

    def controller(self) -> VoltageProfile:
        """The profile as a controller for the simulator: per phase, against the time since
        the phase began (after the last shot phase, and in the phases not shot, 0 V: for the
        LEAP hopper the locked ascent and, without flight actuation, the fall).
        """
        by_name = {p.name: p for p in self.phases}
        durations, voltages = [], []
        for name in HOP_PHASES:
            phase = by_name.get(name)
            if phase is None:
                durations.append((math.inf,))
                voltages.append((0.0,))
            elif phase is self.phases[-1]:  # then on to the apex, unpowered
                durations.append((*phase.durations_s, math.inf))
                voltages.append((*phase.voltages_V, 0.0))
            else:
                durations.append(tuple(phase.durations_s))
                voltages.append(tuple(phase.voltages_V))
        return VoltageProfile.from_arrays(durations, voltages)

    def to_pandas(self) -> pd.DataFrame:
        """:meth:`trajectory` as a DataFrame (the table of ``profile.csv``)."""
        return data_frame(self.trajectory())

    def summary(self) -> dict[str, Any]:
        """What ``optimize --json`` prints (and its manifest records)."""
        orbit, played = self.bang_bang, self.replay
        return {
            "status": self.status, "objective": self.objective, "message": self.message,
            "height_m": self.height_m, "energy_per_hop_J": self.energy_per_hop_J,
            "copper_loss_per_hop_J": self.copper_loss_per_hop_J, "period_s": self.period_s,
            "durations_s": self.durations_s, "design": self.design,
            "bang_bang_height_m": orbit.apex_height_m if orbit else math.nan,
            "bang_bang_energy_per_hop_J": orbit.electrical_energy_per_hop_J if orbit
            else math.nan,
            "replay_height_m": played.height_m if played else math.nan,
            "replay_mode": played.mode if played else "not replayed",
            "replay_apex_heights_m": played.apex_heights_m if played else [],
            "replay_energy_per_hop_J": played.energy_per_hop_J if played else math.nan,
            "solver": self.solver}

    def report(self) -> str:
        """The human summary ``optimize`` prints: the hopper, IPOPT's work, the apex and
        energies against the bang-bang orbit's, the replay and the phases (heights in mm).
        A failure's reason is not repeated here: ``message`` has it."""
        problem, model = self.problem, with_design(self.model, self.design)
        where = "in flight too" if problem.flight_actuation else "in stance only"
        s = self.solver
        lines = [f"{problem.name}: {model.label}; k = {model.spring.stiffness_N_m:g} N/m, "
                 f"{100 * model.spring.damping_ratio:g} % critical damping (b = "
                 f"{model.damping_N_s_m:.3g} N s/m); objective {self.objective}, voltage "
                 f"{where}",
                 f"  {self.status if self.success else 'IPOPT'}: {s['iterations']} iterations "
                 f"(limit {problem.max_iterations}), {s['wall_time_s']:.2f} s (set-up "
                 f"{s['build_time_s']:.2f} s), {s['integrator']} intervals"]
        if not self.success:
            lines.append("  (the numbers below are IPOPT's last iterate, not a solution)")
        orbit = self.bang_bang
        if self.objective != "height":
            required = problem.required_height_m or (orbit.apex_height_m if orbit
                                                     else math.nan)
            lines.append(f"  required apex height {1000 * required:.2f} mm"
                         + ("" if problem.required_height_m else " (the bang-bang orbit's)"))
        if orbit is not None:
            gain = 100 * (self.height_m / orbit.apex_height_m - 1)
            lines.append(f"  apex {1000 * self.height_m:.2f} mm (bang-bang orbit "
                         f"{1000 * orbit.apex_height_m:.2f} mm, {gain:+.1f} %); energy per hop "
                         f"{self.energy_per_hop_J:.2f} J (bang-bang "
                         f"{orbit.electrical_energy_per_hop_J:.2f} J), copper loss "
                         f"{self.copper_loss_per_hop_J:.2f} J")
        if self.objective == "height":
            lines.append("  (the energies are this profile's: the height objective does not "
                         "price them, and equally high profiles differ)")
        if self.replay is not None:
            r = self.replay
            error = 100 * (r.height_m / self.height_m - 1)
            lines.append(f"  replayed in the simulator: {1000 * r.height_m:.2f} mm "
                         f"({error:+.2f} %, {r.mode}, {r.apex_heights_m.size} hops)")
            if abs(error) > 2:
                lines.append("  the replay disagrees with the prediction by more than 2 %: too "
                             "few intervals, or an open-loop orbit that drifts off")
        plan = hopper_of(model).optimal_hop
        lines.append(f"  period {self.period_s:.4f} s: {plan.period_line(self.durations_s)}")
        return "\n".join(lines)

    def write(self, folder: RunFolder) -> None:
        """``profile.csv`` (:meth:`trajectory`) and ``optimize.png`` into a run folder."""
        from ..viz.plots import plot_optimal_hop
        folder.write_csv("profile.csv", self.trajectory())
        plot_optimal_hop(self, self.model, folder.file("optimize.png"))

    def __repr__(self) -> str:
        return (f"OptimalHop({self.status}, objective {self.objective}, height "
                f"{1000 * self.height_m:.2f} mm, {self.energy_per_hop_J:.2f} J per hop, "
                f"{sum(p.durations_s.size for p in self.phases)} intervals)")


def with_design(model: Model, design: dict[str, float]) -> Model:
    """``model`` with designed field values (unchanged if there are none)."""
    return with_fields(model, design) if design else model
