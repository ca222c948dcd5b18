"""Comparing controllers on one hopper (``leap-opt compare-controllers``).

Every controller is designed on the nominal model and then simulated, from the model's
initial state, on

* the nominal model: steady height, period, energy drawn, copper loss and mechanical work per
  hop, efficiency, peak and RMS current, and (servo-based) the force-tracking error;
* the model with the torso mass ``m1``, the spring damping ``b`` and the force constant ``Kf``
  each ``mismatch`` lower and higher (the controller keeps its nominal design): the steady
  height;
* a drop in the middle of steady hopping: after a nominal run's length, at the next apex, the
  hopper is lifted to ``drop_factor`` times the controller's own nominal steady height
  (:class:`~leap_opt.simulation.Lift`; the controller keeps its state and hears that apex)
  and falls from there: the hops until the apex height is, and stays, within
  ``recovery_tolerance`` of the nominal steady height.

Steady values are taken over the hops in the second half of the run, in whole periods, like
:attr:`~leap_opt.simulation.SimulationResult.steady_state_height_m` (the bang-bang row *is*
``leap-opt simulate``'s height; ground bounces left out: :mod:`leap_opt.steady`): per-hop
energies are the energy integrals between the first and last of those hops' apexes divided by
the hops between them; the mechanical work is what the
coil force did on the legs (electrical energy less copper loss and the change of the magnetic
energy, plus the work of any Kb != Kf mismatch), the efficiency its share of the electrical
energy; the RMS current is ``sqrt(copper loss / (R T))``; the force-tracking error is the RMS,
over the samples where a force is commanded, of the coil force one sample later less the
command.

The controllers are those of the registry (:mod:`leap_opt.registry`), designed there.

The sampled loops read the stroke and the current through the sensor models; the apex regulator
and the profile tracker read the exact state (no observer is modelled). A sampled loop's
steady height depends on where its samples fall (a quantised, sampled decision moves by a
whole sample when the state moves by micrometres), so its nominal run is repeated at
``sample_phases`` sample phases and its nominal figures are their means, with the heights'
range (:func:`phase_mean`); its mismatch and drop runs are one run each, at phase 0. Each
controller's runs take the tolerances of its registry entry where the problem leaves them
unset (:attr:`~leap_opt.registry.ControllerEntry.tolerances`).

A controller whose design fails is listed with that status and the others still run.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .controllers import BangBang, Controller
from .dynamics import State, model_shape
from .errors import InfeasibleError, SolverError
from .integration import SIMULATION_TOLERANCES, Integration, prepared
from .io import RunFolder, chosen_frame, shipped_file
from .model import Model, field_value, with_fields
from .pool import run_tasks
from .registry import CONTROLLER_NAMES, CONTROLLERS, DesignContext
from .schema import Config, ProblemFile, check, read_config
from .servo import STROKE_COUNTS_PER_M, SampledLoop, Sensors
from .simulation import Lift, SimulationResult, simulate
from .status import Status, status_text
from .steady import is_hop

if TYPE_CHECKING:  # pandas is imported where it is used
    import pandas as pd

#: The shipped default problem.
DEFAULT_PROBLEM = shipped_file("problems", "compare_controllers.yaml")
#: Mismatched parameters: short name -> model field.
MISMATCH_FIELDS = {"m1": "torso_mass_kg", "b": "spring.damping_N_s_m",
                   "Kf": "coil.force_constant_N_A"}
#: What a run reports per controller (attributes of :class:`RunMetrics`, in table order).
METRICS = ("height_m", "height_min_m", "height_max_m", "period_s", "energy_per_hop_J",
           "copper_loss_per_hop_J", "mechanical_work_per_hop_J", "efficiency", "peak_current_A",
           "rms_current_A", "force_tracking_error_N")


@dataclass(frozen=True)
class SensorSettings(Config):
    """The sampled loops' sensors: the stroke encoder with the paper's 4724 counts/m
    (``encoder`` false: exact stroke and rate), quadrature, and the current sensor's Gaussian
    noise (standard deviation) and bias [A], seeded."""

    encoder: bool = True
    quadrature: bool = True
    current_noise_A: float = field(default=0.0, metadata=check(ge=0))
    current_bias_A: float = 0.0
    seed: int = 0

    def sensors(self) -> Sensors:
        """The :class:`~leap_opt.servo.Sensors` these settings describe."""
        return Sensors(STROKE_COUNTS_PER_M if self.encoder else None, self.quadrature,
                       self.current_noise_A, self.current_bias_A, self.seed)


@dataclass(frozen=True)
class ComparisonProblem(ProblemFile):
    """A controller comparison (``problems/compare_controllers.yaml``; see the module
    docstring). ``requested_height_m`` is the apex regulator's height (by default
    :data:`REGULATOR_HEIGHT_SHARE` of the bang-bang orbit's); ``optimal_problem`` an
    optimal-hop problem file relative to this one (the shipped one when null); ``integrator``
    how the runs integrate (the designs' orbits use its engine with their own tolerances);
    ``sample_phases`` how many nominal runs a sampled loop gets, its samples shifted by equal
    fractions of a period (:func:`sample_phases`); ``model`` a model file relative to this one
    (``--model`` overrides it)."""

    name: str
    controllers: tuple[str, ...] = field(default=CONTROLLER_NAMES,
                                         metadata=check(choices=CONTROLLER_NAMES, min_len=1))
    duration_s: float = field(default=5.0, metadata=check(gt=0))
    sample_rate_hz: float = field(default=1000.0, metadata=check(gt=0))
    sensors: SensorSettings = field(default_factory=SensorSettings)
    requested_height_m: float | None = field(default=None, metadata=check(gt=0))
    optimal_problem: str | None = None
    mismatch: float = field(default=0.2, metadata=check(gt=0, lt=1))
    drop_factor: float = field(default=2.0, metadata=check(gt=1))
    recovery_tolerance: float = field(default=0.05, metadata=check(gt=0, lt=1))
    sample_phases: int = field(default=8, metadata=check(ge=1))
    integrator: Integration = field(default_factory=Integration)
    model: str | None = None


def load_comparison_problem(path: str | Path | None = None) -> tuple[ComparisonProblem, Path]:
    """Read and validate a comparison problem (the shipped default when ``path`` is None)."""
    return read_config(ComparisonProblem, path, DEFAULT_PROBLEM)


@dataclass(frozen=True)
class RunMetrics:
    """What one simulated run of a controller gave (see the module docstring for how each
    value is taken; NaN where the run has too few steady hops), or the mean of a sampled
    loop's runs over its sample phases (:func:`phase_mean`): then ``phase_heights_m`` are
    their steady heights [m] and the apexes are those of the first phase's run."""

    height_m: float
    period_s: float
    energy_per_hop_J: float
    copper_loss_per_hop_J: float
    mechanical_work_per_hop_J: float
    peak_current_A: float
    rms_current_A: float
    force_tracking_error_N: float
    apex_times_s: np.ndarray
    apex_heights_m: np.ndarray
    phase_heights_m: tuple[float, ...] = ()

    @property
    def phases(self) -> int:
        """The runs averaged (1 for one run)."""
        return max(len(self.phase_heights_m), 1)

    @property
    def height_min_m(self) -> float:
        """The lowest steady height of the runs averaged [m]."""
        return min(self.phase_heights_m, default=self.height_m)

    @property
    def height_max_m(self) -> float:
        """The highest steady height of the runs averaged [m]."""
        return max(self.phase_heights_m, default=self.height_m)

    @property
    def efficiency(self) -> float:
        """Mechanical work over electrical energy per hop [-]."""
        if not self.energy_per_hop_J > 0:
            return math.nan
        return self.mechanical_work_per_hop_J / self.energy_per_hop_J


@dataclass(frozen=True)
class DropRun:
    """The apexes after a drop: ``times_s`` since the lift [s], ``heights_m`` [m], the height it
    was dropped from and the hops it took to recover (None: not within the run)."""

    times_s: np.ndarray
    heights_m: np.ndarray
    lift_height_m: float
    recovery_hops: int | None


def run_metrics(result: SimulationResult, controller: Controller) -> RunMetrics:
    """The metrics of a run (see the module docstring)."""
    times, heights = result.apex_times_s, result.apex_heights_m
    late = result.steady_hop_indices(intervals=True)  # as the steady height counts them
    nan = math.nan
    tracking = _force_tracking_error(result, controller, result.duration_s / 2)
    if late.size < 2:
        return RunMetrics(height_m=result.steady_state_height_m, period_s=nan,
                          energy_per_hop_J=nan, copper_loss_per_hop_J=nan,
                          mechanical_work_per_hop_J=nan, peak_current_A=nan, rms_current_A=nan,
                          force_tracking_error_N=tracking, apex_times_s=times,
                          apex_heights_m=heights)
    t0, t1 = times[late[0]], times[late[-1]]
    i0, i1 = (int(np.searchsorted(result.time_s, t)) for t in (t0, t1))
    hops = late.size - 1
    signals, model = result.signals, result.model

    def per_hop(name: str) -> float:
        return float(signals[name][i1] - signals[name][i0]) / hops

    current = result.states[:, State.CURRENT]
    magnetic = 0.5 * model.coil.inductance_H * (current[i1] ** 2 - current[i0] ** 2) / hops
    energy, copper = per_hop("electrical_in_J"), per_hop("copper_loss_J")
    work = energy + per_hop("emf_mismatch_J") - copper - magnetic
    rms = math.sqrt(max(copper * hops, 0.0) / (model.coil.resistance_ohm * (t1 - t0)))
    return RunMetrics(height_m=result.steady_state_height_m, period_s=(t1 - t0) / hops,
                      energy_per_hop_J=energy, copper_loss_per_hop_J=copper,
                      mechanical_work_per_hop_J=work,
                      peak_current_A=float(np.abs(current[i0:i1 + 1]).max()), rms_current_A=rms,
                      force_tracking_error_N=tracking, apex_times_s=times, apex_heights_m=heights)


#: The figures :func:`phase_mean` averages.
_AVERAGED = ("height_m", "period_s", "energy_per_hop_J", "copper_loss_per_hop_J",
             "mechanical_work_per_hop_J", "peak_current_A", "rms_current_A",
             "force_tracking_error_N")


def phase_mean(runs: Sequence[RunMetrics]) -> RunMetrics:
    """The mean of a sampled loop's runs at several sample phases: every figure averaged,
    the range of the steady heights kept, the first run's apexes.

    A loop that decides on quantised samples is not a smooth function of the state: an error
    of a few micrometres flips an encoder count and moves a switch by a sample, and the steady
    height of one run then depends on where the samples fall (at 1 kHz on the paper's encoder
    its range over eight phases is about 0.3 % of the height at any tolerance, 0.8 % at rtol
    1e-4). The mean over the phases is what a person can compare; the range says how far one
    run may be off it.
    """
    figures = {name: float(np.mean([getattr(run, name) for run in runs])) for name in _AVERAGED}
    return RunMetrics(**figures, apex_times_s=runs[0].apex_times_s,
                      apex_heights_m=runs[0].apex_heights_m,
                      phase_heights_m=tuple(run.height_m for run in runs))


def sample_phases(controller: Controller, phases: int) -> list[Controller]:
    """``controller`` at ``phases`` sample phases, its first sample at equal fractions of
    a sample period (the first at 0: the controller itself); the controller alone if it is not
    sampled (has no ``phase_s``)."""
    if not hasattr(controller, "phase_s") or phases == 1:
        return [controller]
    period = controller.period_s
    return [controller] + [dataclasses.replace(controller, phase_s=k * period / phases)
                           for k in range(1, phases)]


def simulation_count(problem: ComparisonProblem) -> int:
    """The simulations :func:`compare_controllers` runs when every design succeeds: per
    controller the nominal run, one per mismatch and the drop, and ``sample_phases - 1`` more
    nominal runs for each sampled loop (a controller reading ``sample_rate_hz``)."""
    sampled = sum("sample_rate_hz" in CONTROLLERS[name].options for name in problem.controllers)
    runs = 2 + 2 * len(MISMATCH_FIELDS)  # nominal, each field low and high, the drop
    return runs * len(problem.controllers) + (problem.sample_phases - 1) * sampled


def _force_tracking_error(result: SimulationResult, controller: Controller,
                          after_s: float) -> float:
    """RMS [N] of the coil force one sample after each nonzero force command less the command,
    over the samples after ``after_s``; NaN for a controller without a servo."""
    if not isinstance(controller, SampledLoop) or controller.servo is None:
        return math.nan
    period = controller.period_s
    commands = [(t, controller.force_command(b)) for t, b in result.branches if t > after_s]
    commands = [(t, f) for t, f in commands if f != 0.0 and t + period <= result.duration_s]
    if not commands:
        return math.nan
    at, force = (np.array(v) for v in zip(*commands))
    reached = np.interp(at + period, result.time_s, result.signals["coil_force_N"])
    return float(np.sqrt(np.mean((reached - force) ** 2)))


@dataclass(frozen=True)
class ControllerComparison:
    """One controller's row of the comparison.

    Attributes
    ----------
    name : str
        A controller of the registry (:data:`~leap_opt.registry.CONTROLLERS`).
    status : Status
        ``ok``; ``failed`` for a design or a nominal run that failed, ``infeasible`` for a
        requested height out of reach (then there are no numbers).
    message : str
        Why, for a status other than ``ok``.
    nominal : RunMetrics or None
        The nominal run.
    robustness : dict of str to float
        Steady height [m] per mismatch (``m1-20%``, ``m1+20%``, ``b-20%``, ...), NaN for a run
        that failed.
    recovery_hops : int or None
        Hops after the drop until the apex is, and stays, within the tolerance of the nominal
        steady height; None if it does not within the run.
    recovery : DropRun or None
        The apexes after the drop.
    design : dict
        What the design produced that a person would check (gains, poles, voltages).
    notes : dict of str to str
        Runs that failed, by case name, with the reason.
    wall_time_s : float
        Design and simulations, summed over processes [s].
    tolerances : tuple of float or None
        The (rtol, atol) its runs integrated to (the registry's ``tolerances`` where the
        problem leaves them unset).
    """

    name: str
    status: Status
    message: str = ""
    nominal: RunMetrics | None = None
    robustness: dict[str, float] = field(default_factory=dict)
    recovery_hops: int | None = None
    recovery: DropRun | None = None
    design: dict[str, Any] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    wall_time_s: float = 0.0
    tolerances: tuple[float, float] | None = None


@dataclass(frozen=True)
class Comparison:
    """The comparison of :func:`compare_controllers`: the rows in the problem's order, the
    names of the mismatch cases (:func:`mismatch_cases`) in the order of every row's
    ``robustness``, and how the runs integrated (engine and tolerances resolved)."""

    problem: ComparisonProblem
    model: Model
    rows: list[ControllerComparison]
    cases: list[str]
    wall_time_s: float
    workers: int
    integration: Integration

    @property
    def failures(self) -> list[ControllerComparison]:
        """The controllers without a result (``infeasible`` or ``failed``)."""
        return [row for row in self.rows if not row.status.has_result]

    def controller_columns(self) -> dict[str, list[Any]]:
        """Columns of ``comparison.csv``: one row per controller, its status and message, the
        nominal run's :data:`METRICS`, the hops to recover after the drop, and the steady
        height with each mismatch as ``height_m_<case>`` columns."""
        columns: dict[str, list[Any]] = {"controller": [], "status": [], "message": []}
        columns.update({m: [] for m in METRICS})
        columns["recovery_hops"] = []
        columns.update({f"height_m_{case}": [] for case in self.cases})
        for row in self.rows:
            columns["controller"].append(row.name)
            columns["status"].append(row.status)
            columns["message"].append(row.message)
            for m in METRICS:
                columns[m].append(getattr(row.nominal, m) if row.nominal else math.nan)
            columns["recovery_hops"].append(math.nan if row.recovery_hops is None
                                            else row.recovery_hops)
            for case in self.cases:
                columns[f"height_m_{case}"].append(row.robustness.get(case, math.nan))
        return columns

    def robustness_columns(self) -> dict[str, list[Any]]:
        """The mismatch runs in long form: ``controller``, ``case`` (``nominal`` and
        :attr:`cases`), the changed field and its factor, and the steady ``height_m``."""
        columns: dict[str, list[Any]] = {"controller": [], "case": [], "field": [],
                                         "factor": [], "height_m": []}
        changes = {"nominal": ("", 1.0), **mismatch_changes(self.problem.mismatch)}
        for row in self.rows:
            heights = {"nominal": row.nominal.height_m if row.nominal else math.nan,
                       **row.robustness}
            for case in ("nominal", *self.cases):
                path, factor = changes[case]
                columns["controller"].append(row.name)
                columns["case"].append(case)
                columns["field"].append(path)
                columns["factor"].append(factor)
                columns["height_m"].append(heights.get(case, math.nan))
        return columns

    def apex_columns(self) -> dict[str, list[Hashable]]:
        """Columns of ``apex_heights.csv``: every apex of the nominal runs (time from the
        start) and after the drops (time from the lift), one row each."""
        columns: dict[str, list[Hashable]] = {"controller": [], "run": [], "time_s": [],
                                              "height_m": []}
        for row in self.rows:
            runs = []
            if row.nominal is not None:
                runs.append(("nominal", row.nominal.apex_times_s, row.nominal.apex_heights_m))
            if row.recovery is not None:
                runs.append(("after drop", row.recovery.times_s, row.recovery.heights_m))
            for run, times, heights in runs:
                columns["controller"] += [row.name] * times.size
                columns["run"] += [run] * times.size
                columns["time_s"] += times.tolist()
                columns["height_m"] += heights.tolist()
        return columns

    def to_pandas(self, table: str = "controllers") -> pd.DataFrame:
        """A table as a DataFrame: ``controllers`` (:meth:`controller_columns`),
        ``robustness`` (:meth:`robustness_columns`, long) or ``apexes``
        (:meth:`apex_columns`)."""
        tables = {"controllers": self.controller_columns,
                  "robustness": self.robustness_columns, "apexes": self.apex_columns}
        return chosen_frame(tables, table)

    def summary(self) -> dict[str, Any]:
        """What ``compare-controllers --json`` prints (and the manifest records)."""
        controllers = []
        for row in self.rows:
            n = row.nominal
            entry: dict[str, Any] = {"name": row.name, "status": row.status,
                                     "message": row.message}
            for key in METRICS:
                entry[key] = getattr(n, key) if n is not None else math.nan
            entry["robustness"] = {
                "heights_m": {case: row.robustness.get(case, math.nan) for case in self.cases},
                "recovery_hops": row.recovery_hops}
            entry["design"], entry["notes"] = row.design, row.notes
            entry["tolerances"] = list(row.tolerances) if row.tolerances else None
            controllers.append(entry)
        return {"controllers": controllers, "wall_time_s": self.wall_time_s,
                "workers": self.workers}

    def report(self) -> str:
        """The human summary ``compare-controllers`` prints: the nominal table, the heights
        with the model mismatched, and the apex regulator's and servo's design figures."""
        problem, model = self.problem, self.model
        lines = [f"{problem.name}: {model.label}; k = {model.spring.stiffness_N_m:g} N/m, b = "
                 f"{model.damping_N_s_m:.3g} N s/m; {problem.duration_s:g}-s runs, sampled "
                 f"loops at {problem.sample_rate_hz:g} Hz; {self.wall_time_s:.1f} s on "
                 f"{self.workers} workers",
                 "  controller         height  period  energy  copper  work   eff.   peak    "
                 "rms  force err  recovery",
                 "                       [mm]     [s]  [J/hop] [J/hop] [J/hop] [%]    [A]    "
                 "[A]  [N]        [hops]"]
        for row in self.rows:
            n = row.nominal
            if n is None:
                lines.append(f"  {row.name:17}  {status_text(row.status, row.message)}")
                continue
            hops = "never" if row.recovery_hops is None else str(row.recovery_hops)
            error = (f"{n.force_tracking_error_N:9.2f}" if math.isfinite(
                n.force_tracking_error_N) else f"{'-':>9}")
            lines.append(f"  {row.name:17} {1000 * n.height_m:7.2f} {n.period_s:7.3f} "
                         f"{n.energy_per_hop_J:7.2f} {n.copper_loss_per_hop_J:7.2f} "
                         f"{n.mechanical_work_per_hop_J:6.2f} {100 * n.efficiency:5.1f} "
                         f"{n.peak_current_A:6.2f} {n.rms_current_A:6.2f}  {error}  {hops:>8}")
        own = self.integration.rtol, self.integration.atol
        lines += [f"  {row.name} runs at rtol {row.tolerances[0]:g}, atol {row.tolerances[1]:g}"
                  for row in self.rows if row.tolerances and row.tolerances != own]
        phased = [row for row in self.rows if row.nominal is not None and row.nominal.phases > 1]
        if phased:
            lines.append(f"  sampled loops: the means over {problem.sample_phases} sample phases; "
                         "one run (as with the model mismatched) may be anywhere in their range:")
            lines.append("    " + ", ".join(f"{row.name} {1000 * row.nominal.height_min_m:.2f} "
                                            f"to {1000 * row.nominal.height_max_m:.2f} mm"
                                            for row in phased))
        if any(row.robustness for row in self.rows):
            lines.append("  steady height [mm] with the model mismatched (each controller keeps "
                         "its nominal design):")
            lines.append("  controller        " + "".join(f"{case:>9}" for case in self.cases))
            lines += [f"  {row.name:17} " + "".join(f"{1000 * row.robustness[case]:9.2f}"
                                                    for case in self.cases)
                      for row in self.rows if row.robustness]
        for row in self.rows:
            d = row.design
            if row.name == "apex-regulator" and d:
                lines.append(f"  apex regulator: asked for {1000 * d['requested_height_m']:.2f} "
                             f"mm, nominal voltage {d['nominal_voltage_V']:.2f} V")
            elif row.name == "servo-bang-bang" and d:
                period_ms = 1000 / d["sample_rate_hz"]
                steps = {k: f"{v * period_ms:g} ms"
                         for k, v in d["step_samples_within_2pct"].items()}
                lines.append(
                    f"  current servo at {d['sample_rate_hz']:g} Hz: closed-loop poles "
                    f"{', '.join(f'{p:.3f}' for p in d['poles'])} (coil {d['coil_pole']:.3f}); "
                    f"a 2.5-N force step within 2 % after {steps['nominal']} ({steps['R+20%']} "
                    f"with R +20 %, {steps['emf_disturbance_1V']} with an unmeasured 1-V "
                    "back-EMF)")
        return "\n".join(lines)

    def write(self, folder: RunFolder) -> None:
        """``comparison.csv``, ``robustness.csv``, ``apex_heights.csv`` and ``comparison.png``
        into a run folder."""
        from .plots import plot_comparison
        folder.write_csv("comparison.csv", self.controller_columns())
        folder.write_csv("robustness.csv", self.robustness_columns())
        folder.write_csv("apex_heights.csv", self.apex_columns())
        plot_comparison(self, folder.file("comparison.png"))

    def __repr__(self) -> str:
        return (f"Comparison({self.problem.name!r}, {len(self.rows)} controllers, "
                f"{len(self.failures)} without a result, {self.wall_time_s:.1f} s)")


def mismatch_changes(share: float) -> dict[str, tuple[str, float]]:
    """The mismatch cases by name (``m1-20%``, ...): the field of :data:`MISMATCH_FIELDS` each
    changes and its factor, ``1 -+ share``."""
    return {f"{short}{sign}{100 * share:g}%": (path, factor)
            for short, path in MISMATCH_FIELDS.items()
            for sign, factor in (("-", 1 - share), ("+", 1 + share))}


def mismatch_cases(model: Model, share: float) -> dict[str, Model]:
    """The mismatched models by case name (:func:`mismatch_changes`), the damping held at its
    nominal value in N s/m (a heavier torso does not change the spring's damper)."""
    base = dataclasses.replace(model, spring=dataclasses.replace(
        model.spring, damping_ratio=None, damping_N_s_m=model.damping_N_s_m))
    return {case: with_fields(base, {path: field_value(base, path) * factor})
            for case, (path, factor) in mismatch_changes(share).items()}


def recovery_hops(heights_m: np.ndarray, target_m: float, tolerance: float) -> int | None:
    """Hops until the apex is within ``tolerance`` (relative) of ``target_m`` and stays so;
    None if the last apex is outside."""
    outside = np.nonzero(np.abs(heights_m - target_m) > tolerance * target_m)[0]
    if heights_m.size == 0 or (outside.size and outside[-1] == heights_m.size - 1):
        return None
    return int(outside[-1]) + 2 if outside.size else 1


def _simulate_case(model: Model, controller: Controller, integration: Integration,
                   problem: ComparisonProblem,
                   drop_from_m: float | None = None) -> RunMetrics | DropRun | str:
    """One run's metrics; with ``drop_from_m`` [m], a run twice as long with the drop after the
    first half and what followed it; the reason (a string) if the run failed."""
    lift = None if drop_from_m is None else Lift(problem.duration_s, drop_from_m)
    try:
        result = simulate(model, controller, duration=problem.duration_s * (1 if lift is None
                                                                             else 2),
                          integration=integration, output_interval_s=1e-4, lift=lift)
    except Exception as exc:  # a failed run is recorded, the comparison goes on
        return str(exc)
    if lift is None:
        return run_metrics(result, controller)
    lifted = next((e.time_s for e in result.events if e.kind == "lift"), None)
    if lifted is None:
        return "no apex after the steady part of the run to drop from"
    # the hops after the drop: ground bounces count as no hop (leap_opt.steady)
    after = (result.apex_times_s > lifted) & is_hop(result.apex_heights_m,
                                                     model.min_hop_clearance_m)
    heights = result.apex_heights_m[after]
    nominal = drop_from_m / problem.drop_factor
    recovered = recovery_hops(heights, nominal, problem.recovery_tolerance)
    return DropRun(times_s=result.apex_times_s[after] - lifted, heights_m=heights,
                   lift_height_m=drop_from_m, recovery_hops=recovered)


def _pool_map(tasks: Sequence[tuple[Any, ...]], problem: ComparisonProblem, workers: int,
              progress: Callable[[int], Any] | None) -> list[RunMetrics | DropRun | str]:
    """:func:`_simulate_case` of every task ``(model, controller, integration[,
    drop_from_m])``, in order, on ``workers`` processes (:mod:`leap_opt.pool`: Ctrl-C raises
    :class:`~leap_opt.errors.Interrupted`)."""
    calls = [(*task[:3], problem, *task[3:]) for task in tasks]
    return run_tasks(_simulate_case, calls, workers=workers,
                     on_result=(lambda _, __: progress(1)) if progress else None)


def compare_controllers(problem: ComparisonProblem, model: Model, *,
                        problem_path: Path | None = None, workers: int = 1,
                        progress: Callable[[int], Any] | None = None) -> Comparison:
    """Design every controller of ``problem`` on ``model`` and run the comparison.

    Parameters
    ----------
    problem : ComparisonProblem
        Controllers, run length, sampling, sensors, mismatch and disturbance.
    model : Model
        The nominal hopper.
    problem_path : Path, optional
        The problem's file, against which ``optimal_problem`` is resolved (by default the
        file the problem was read from).
    workers : int
        Processes for the simulations (the designs run in this one).
    progress : callable, optional
        Called with the number of simulations just finished; there are
        :func:`simulation_count`, fewer if a design fails.

    Raises
    ------
    InputError
        If the optimal-hop problem file the problem names is missing or wrong.

    Returns
    -------
    Comparison
    """
    started = time.perf_counter()
    context = DesignContext(problem, problem_path, model)
    cases = mismatch_cases(model, problem.mismatch)
    designed: dict[str, tuple[Controller, dict[str, Any], float]] = {}
    failed: dict[str, tuple[Status, str]] = {}
    for name in problem.controllers:
        began = time.perf_counter()
        try:
            controller, report = CONTROLLERS[name].design(context)
        except InfeasibleError as exc:
            failed[name] = (Status.INFEASIBLE, str(exc))
            continue
        except (ValueError, SolverError) as exc:
            failed[name] = (Status.FAILED, str(exc))
            continue
        designed[name] = (controller, report, time.perf_counter() - began)

    shape = model_shape(model)
    integration = prepared(problem.integrator, SIMULATION_TOLERANCES, shape, BangBang)
    # each controller's runs: its own default tolerances where the problem leaves them unset
    # (the solvers are built here rather than in every worker)
    settings = {name: prepared(problem.integrator, CONTROLLERS[name].tolerances, shape,
                               type(controller)) for name, (controller, _, _) in designed.items()}
    runs = {"nominal": model, **cases}
    tasks = [(name, case, runs[case], designed[name][0]) for name in designed for case in runs]
    tasks += [(name, f"phase {k}", model, shifted) for name in designed
              for k, shifted in enumerate(sample_phases(designed[name][0],
                                                        problem.sample_phases)[1:], 1)]
    first = _pool_map([(*task[2:], settings[task[0]]) for task in tasks], problem, workers,
                      progress)
    results: dict[tuple[str, str], RunMetrics | DropRun | str] = {
        task[:2]: result for task, result in zip(tasks, first)}
    for name in designed:  # a sampled loop's nominal figures: the mean over its phases
        results[(name, "nominal")] = _nominal(name, results)
    drops = [(model, designed[name][0], settings[name], problem.drop_factor * nominal.height_m,
              name) for name in designed
             if isinstance(nominal := results[(name, "nominal")], RunMetrics)
             and nominal.height_m > 0]
    second = _pool_map([task[:4] for task in drops], problem, workers, progress)
    results.update({(task[4], "drop"): r for task, r in zip(drops, second)})

    rows = []
    for name in problem.controllers:
        if name in failed:
            status, message = failed[name]
            rows.append(ControllerComparison(name=name, status=status, message=message))
            continue
        _, report, design_time = designed[name]
        rows.append(dataclasses.replace(_row(name, report, design_time, results, list(cases)),
                                        tolerances=(settings[name].rtol, settings[name].atol)))
    return Comparison(problem=problem, model=model, rows=rows, cases=list(cases),
                      wall_time_s=time.perf_counter() - started, workers=workers,
                      integration=integration)


def _nominal(name: str, results: dict[tuple[str, str], RunMetrics | DropRun | str]
             ) -> RunMetrics | str:
    """A controller's nominal run, or the mean over its sample phases' runs
    (:func:`phase_mean`, of those that succeeded); the reason if the first failed."""
    nominal = results[(name, "nominal")]
    shifted = [r for (n, case), r in results.items() if n == name and case.startswith("phase")
               and isinstance(r, RunMetrics)]
    if not isinstance(nominal, RunMetrics) or not shifted:
        return nominal
    return phase_mean([nominal, *shifted])


def _row(name: str, report: dict[str, Any], design_time: float,
         results: dict[tuple[str, str], RunMetrics | DropRun | str],
         cases: list[str]) -> ControllerComparison:
    """One controller's row from its runs."""
    notes = {case: r for (n, case), r in results.items() if n == name and isinstance(r, str)}
    nominal = results[(name, "nominal")]
    if not isinstance(nominal, RunMetrics):
        return ControllerComparison(name=name, status=Status.FAILED,
                                    message=f"the nominal run: {nominal}", design=report,
                                    notes=notes, wall_time_s=design_time)
    robustness = {case: (r.height_m if isinstance(r := results[(name, case)], RunMetrics)
                         else math.nan) for case in cases}
    drop = results.get((name, "drop"))
    recovery = drop if isinstance(drop, DropRun) else None
    hops = recovery.recovery_hops if recovery is not None else None
    return ControllerComparison(name=name, status=Status.OK, nominal=nominal,
                                robustness=robustness, recovery_hops=hops, recovery=recovery,
                                design=report, notes=notes, wall_time_s=design_time)
