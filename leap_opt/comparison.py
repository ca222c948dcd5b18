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

Steady values are taken over the apexes in the second half of the run, like
:attr:`~leap_opt.simulation.SimulationResult.steady_state_height_m` (the bang-bang row *is*
``leap-opt simulate``'s height): per-hop energies are the energy integrals between the first
and last of those apexes divided by the hops between them; the mechanical work is what the
coil force did on the legs (electrical energy less copper loss and the change of the magnetic
energy, plus the work of any Kb != Kf mismatch), the efficiency its share of the electrical
energy; the RMS current is ``sqrt(copper loss / (R T))``; the force-tracking error is the RMS,
over the samples where a force is commanded, of the coil force one sample later less the
command.

The controllers (:data:`CONTROLLER_NAMES`):

``bang-bang``
    the paper's law, eq (6), continuous (:class:`~leap_opt.controllers.BangBang`);
``sampled-bang-bang``
    the same law sampled at ``sample_rate_hz`` on the sensors' measurements, voltages held
    (:class:`~leap_opt.servo.SampledLoop`);
``servo-bang-bang``
    the law as force commands through the current servo (:mod:`leap_opt.servo`);
``apex-regulator``
    the bang-bang switching with the voltage set per hop to hold ``requested_height_m``
    (:mod:`leap_opt.regulator`);
``optimal-replay``
    the height-optimal profile of ``optimal_problem`` played open loop (:mod:`leap_opt.ocp`);
``optimal-tracking``
    that profile with time-varying LQR along its stance (:mod:`leap_opt.tracking`).

The sampled loops read the stroke and the current through the sensor models; the apex regulator
and the profile tracker read the exact state (no observer is modelled).

A controller whose design fails is listed with that status and the others still run.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .controllers import BangBang, Controller
from .dynamics import STATE_NAMES
from .errors import InfeasibleError, SolverError
from .integration import SIMULATION_TOLERANCES, Integration, prepared
from .io import shipped_file
from .model import Model, with_fields
from .ocp import load_optimal_hop_problem, optimal_hop
from .orbit import periodic_orbit
from .regulator import design_apex_regulator
from .schema import Config, check, read_config
from .servo import STROKE_COUNTS_PER_M, SampledLoop, Sensors, design_current_servo
from .simulation import Lift, SimulationResult, simulate
from .pool import run_tasks
from .tracking import design_profile_tracker

CONTROLLER_NAMES = ("bang-bang", "sampled-bang-bang", "servo-bang-bang", "apex-regulator",
                    "optimal-replay", "optimal-tracking")
#: The shipped default problem.
DEFAULT_PROBLEM = shipped_file("problems", "compare_controllers.yaml")
#: Mismatched parameters: short name -> model field.
MISMATCH_FIELDS = {"m1": "torso_mass_kg", "b": "spring.damping_N_s_m",
                   "Kf": "coil.force_constant_N_A"}
#: What a run reports per controller (attributes of :class:`RunMetrics`, in table order).
METRICS = ("height_m", "period_s", "energy_per_hop_J", "copper_loss_per_hop_J",
           "mechanical_work_per_hop_J", "efficiency", "peak_current_A", "rms_current_A",
           "force_tracking_error_N")
#: The regulator's height when the problem names none, as a share of the bang-bang orbit's.
REGULATOR_HEIGHT_SHARE = 0.9
_CURRENT = STATE_NAMES.index("current_A")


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
class ComparisonProblem(Config):
    """A controller comparison (``problems/compare_controllers.yaml``; see the module
    docstring). ``requested_height_m`` is the apex regulator's height (by default
    :data:`REGULATOR_HEIGHT_SHARE` of the bang-bang orbit's); ``optimal_problem`` an
    optimal-hop problem file relative to this one (the shipped one when null); ``integrator``
    how the runs integrate (the designs' orbits use its engine with their own tolerances);
    ``model`` a model file relative to this one (``--model`` overrides it)."""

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
    integrator: Integration = field(default_factory=Integration)
    model: str | None = None


def load_comparison_problem(path: str | Path | None = None) -> tuple[ComparisonProblem, Path]:
    """Read and validate a comparison problem (the shipped default when ``path`` is None)."""
    return read_config(ComparisonProblem, path, DEFAULT_PROBLEM)


@dataclass(frozen=True)
class RunMetrics:
    """What one simulated run of a controller gave (see the module docstring for how each
    value is taken; NaN where the run has too few steady hops)."""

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
    late = np.nonzero(times > result.duration_s / 2)[0]
    nan = math.nan
    tracking = _force_tracking_error(result, controller, result.duration_s / 2)
    if late.size < 2:
        return RunMetrics(result.steady_state_height_m, nan, nan, nan, nan, nan, nan, tracking,
                          times, heights)
    t0, t1 = times[late[0]], times[late[-1]]
    i0, i1 = (int(np.searchsorted(result.time_s, t)) for t in (t0, t1))
    hops = late.size - 1
    signals, model = result.signals, result.model

    def per_hop(name: str) -> float:
        return float(signals[name][i1] - signals[name][i0]) / hops

    current = result.states[:, _CURRENT]
    magnetic = 0.5 * model.coil.inductance_H * (current[i1] ** 2 - current[i0] ** 2) / hops
    energy, copper = per_hop("electrical_in_J"), per_hop("copper_loss_J")
    work = energy + per_hop("emf_mismatch_J") - copper - magnetic
    rms = math.sqrt(max(copper * hops, 0.0) / (model.coil.resistance_ohm * (t1 - t0)))
    return RunMetrics(result.steady_state_height_m, (t1 - t0) / hops, energy, copper, work,
                      float(np.abs(current[i0:i1 + 1]).max()), rms, tracking, times, heights)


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
        One of :data:`CONTROLLER_NAMES`.
    status : str
        ``ok``, or why there are no (or only some) numbers: ``failed: <reason>`` for a design
        or a nominal run that failed, ``infeasible: <reason>`` for a requested height out of
        reach.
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
        Runs that failed, by case name, with their reason.
    wall_time_s : float
        Design and simulations, summed over processes [s].
    """

    name: str
    status: str
    nominal: RunMetrics | None = None
    robustness: dict[str, float] = field(default_factory=dict)
    recovery_hops: int | None = None
    recovery: DropRun | None = None
    design: dict[str, Any] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    wall_time_s: float = 0.0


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


def mismatch_cases(model: Model, share: float) -> dict[str, Model]:
    """The mismatched models by case name (``m1-20%``, ...): each field of
    :data:`MISMATCH_FIELDS` scaled by ``1 -+ share``, the damping held at its nominal value in
    N s/m (a heavier torso does not change the spring's damper)."""
    base = dataclasses.replace(model, spring=dataclasses.replace(
        model.spring, damping_ratio=None, damping_N_s_m=model.damping_N_s_m))
    values = {"torso_mass_kg": base.torso_mass_kg, "spring.damping_N_s_m": base.damping_N_s_m,
              "coil.force_constant_N_A": base.coil.force_constant_N_A}
    return {f"{short}{sign}{100 * share:g}%": with_fields(base, {path: values[path] * factor})
            for short, path in MISMATCH_FIELDS.items()
            for sign, factor in (("-", 1 - share), ("+", 1 + share))}


def recovery_hops(heights_m: np.ndarray, target_m: float, tolerance: float) -> int | None:
    """Hops until the apex is within ``tolerance`` (relative) of ``target_m`` and stays so;
    None if the last apex is outside."""
    outside = np.nonzero(np.abs(heights_m - target_m) > tolerance * target_m)[0]
    if heights_m.size == 0 or (outside.size and outside[-1] == heights_m.size - 1):
        return None
    return int(outside[-1]) + 2 if outside.size else 1


class _Designer:
    """Designs the controllers of a problem on the nominal model, sharing what several need
    (the optimal hop). The optimal-hop problem file is read at once, so that a bad one is an
    input error before any work."""

    def __init__(self, problem: ComparisonProblem, problem_path: Path | None,
                 model: Model) -> None:
        self.problem, self.model = problem, model
        #: the designs' orbits: the runs' engine, the orbits' own tolerances
        self.design_integration = Integration(engine=problem.integrator.engine)
        self._hop: Any = None
        self._ocp_problem = None
        if {"optimal-replay", "optimal-tracking"} & set(problem.controllers):
            path = problem.optimal_problem
            if path is not None and problem_path is not None:
                path = str(problem_path.parent / path)
            self._ocp_problem, _ = load_optimal_hop_problem(path)

    def design(self, name: str) -> tuple[Controller, dict[str, Any]]:
        """The controller ``name`` and what its design produced; raises
        :class:`~leap_opt.errors.InfeasibleError` for a request out of reach and ``ValueError``
        or :class:`~leap_opt.errors.SolverError` if it cannot be designed."""
        problem, model = self.problem, self.model
        sensors = problem.sensors.sensors()
        if name == "bang-bang":
            return BangBang(), {}
        if name == "sampled-bang-bang":
            return SampledLoop(model, problem.sample_rate_hz, sensors), {}
        if name == "servo-bang-bang":
            servo = design_current_servo(model, problem.sample_rate_hz)
            return SampledLoop(model, problem.sample_rate_hz, sensors, servo), servo_report(servo)
        if name == "apex-regulator":
            height = problem.requested_height_m
            if height is None:
                height = REGULATOR_HEIGHT_SHARE * periodic_orbit(
                    model, integration=self.design_integration).apex_height_m
            regulator = design_apex_regulator(model, height,
                                              integration=self.design_integration)
            return regulator, {"requested_height_m": height,
                               "nominal_voltage_V": regulator.nominal_voltage_V,
                               "gains": list(regulator.gains)}
        hop = self.optimal_hop()
        report = {"predicted_height_m": hop.height_m, "status": hop.status,
                  "iterations": hop.solver["iterations"]}
        if name == "optimal-replay":
            return hop.controller(), report
        tracker = design_profile_tracker(model, hop)
        return tracker, {**report, "largest_gains": np.abs(tracker.gains).max(axis=0).tolist()}

    def optimal_hop(self) -> Any:
        """The height-optimal hop (solved once); raises if IPOPT did not succeed."""
        if self._hop is None:
            simulator = dataclasses.replace(self._ocp_problem.simulator,
                                            engine=self.design_integration.engine)
            self._hop = optimal_hop(self.model, dataclasses.replace(
                self._ocp_problem, objective="height", simulator=simulator), replay_hops=0)
        hop = self._hop
        if hop.status == "infeasible":
            raise InfeasibleError(f"the optimal hop: {hop.message}")
        if not hop.success:
            raise SolverError(f"the optimal hop: {hop.status}: {hop.message}")
        return hop


def servo_report(servo: Any) -> dict[str, Any]:
    """The current servo's design figures: gains, closed-loop poles, bandwidth, and the samples
    a 2.5-N step takes to stay within 2 % at the design resistance, at +-20 % and with a
    1-V back-EMF the loop is not told of (the disturbance)."""
    reference = 2.5 / servo.force_constant_N_A

    def settle(**plant: float) -> int:
        forces = servo.step(reference, 300, **plant)
        outside = np.nonzero(np.abs(forces - 2.5) > 0.02 * 2.5)[0]
        return int(outside[-1]) + 2 if outside.size else 1

    return {"sample_rate_hz": 1.0 / servo.sample_time_s, "gains": servo.gains.tolist(),
            "poles": np.abs(servo.poles).tolist(), "coil_pole": servo.model_pole,
            "bandwidth_hz": servo.bandwidth_hz(),
            "step_samples_within_2pct": {
                "nominal": settle(), "R+20%": settle(resistance_ohm=1.2 * servo.resistance_ohm),
                "R-20%": settle(resistance_ohm=0.8 * servo.resistance_ohm),
                "emf_disturbance_1V": settle(emf_error_V=1.0)}}


def _simulate_case(model: Model, controller: Controller, problem: ComparisonProblem,
                   drop_from_m: float | None = None) -> RunMetrics | DropRun | str:
    """One run's metrics; with ``drop_from_m`` [m], a run twice as long with the drop after the
    first half and what followed it; ``failed: <reason>`` if the run failed."""
    lift = None if drop_from_m is None else Lift(problem.duration_s, drop_from_m)
    try:
        result = simulate(model, controller, duration=problem.duration_s * (1 if lift is None
                                                                             else 2),
                          integration=problem.integrator, output_interval_s=1e-4, lift=lift)
    except Exception as exc:  # a failed run is recorded, the comparison goes on
        return f"failed: {exc}"
    if lift is None:
        return run_metrics(result, controller)
    lifted = next((e.time_s for e in result.events if e.kind == "lift"), None)
    if lifted is None:
        return "failed: no apex after the steady part of the run to drop from"
    after = result.apex_times_s > lifted
    heights = result.apex_heights_m[after]
    nominal = drop_from_m / problem.drop_factor
    return DropRun(result.apex_times_s[after] - lifted, heights, drop_from_m,
                   recovery_hops(heights, nominal, problem.recovery_tolerance))


def _pool_map(tasks: Sequence[tuple[Any, ...]], problem: ComparisonProblem, workers: int,
              progress: Callable[[int], Any] | None) -> list[RunMetrics | DropRun | str]:
    """:func:`_simulate_case` of every task ``(model, controller[, drop_from_m])``, in order,
    on ``workers`` processes (:mod:`leap_opt.pool`: Ctrl-C raises
    :class:`~leap_opt.errors.Interrupted`)."""
    calls = [(task[0], task[1], problem, *task[2:]) for task in tasks]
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
        The problem's file, against which ``optimal_problem`` is resolved.
    workers : int
        Processes for the simulations (the designs run in this one).
    progress : callable, optional
        Called with the number of simulations just finished; there are ``8 *
        len(problem.controllers)`` (nominal, six mismatches, the drop), fewer if a design fails.

    Raises
    ------
    InputError
        If the optimal-hop problem file the problem names is missing or wrong.

    Returns
    -------
    Comparison
    """
    started = time.perf_counter()
    designer = _Designer(problem, problem_path, model)
    cases = mismatch_cases(model, problem.mismatch)
    designed: dict[str, tuple[Controller, dict[str, Any], float]] = {}
    failed: dict[str, str] = {}
    for name in problem.controllers:
        began = time.perf_counter()
        try:
            controller, report = designer.design(name)
        except InfeasibleError as exc:
            failed[name] = f"infeasible: {exc}"
            continue
        except (ValueError, SolverError) as exc:
            failed[name] = f"failed: {exc}"
            continue
        designed[name] = (controller, report, time.perf_counter() - began)

    n_profile = len(model.coil.force_constant_profile)
    integration = prepared(problem.integrator, SIMULATION_TOLERANCES, n_profile, BangBang)
    for controller, _, _ in designed.values():  # built here rather than in every worker
        prepared(problem.integrator, SIMULATION_TOLERANCES, n_profile, type(controller))
    runs = {"nominal": model, **cases}
    first = _pool_map([(m, designed[n][0]) for n in designed for m in runs.values()], problem,
                      workers, progress)
    results: dict[tuple[str, str], RunMetrics | DropRun | str] = {}
    for i, (name, case) in enumerate((n, c) for n in designed for c in runs):
        results[(name, case)] = first[i]
    drops = [(model, designed[name][0], problem.drop_factor * nominal.height_m, name)
             for name in designed
             if isinstance(nominal := results[(name, "nominal")], RunMetrics)
             and nominal.height_m > 0]
    second = _pool_map([task[:3] for task in drops], problem, workers, progress)
    results.update({(task[3], "drop"): r for task, r in zip(drops, second)})

    rows = []
    for name in problem.controllers:
        if name in failed:
            rows.append(ControllerComparison(name, failed[name]))
            continue
        _, report, design_time = designed[name]
        rows.append(_row(name, report, design_time, results, list(cases)))
    return Comparison(problem, model, rows, list(cases), time.perf_counter() - started, workers,
                      integration)


def _row(name: str, report: dict[str, Any], design_time: float,
         results: dict[tuple[str, str], RunMetrics | DropRun | str],
         cases: list[str]) -> ControllerComparison:
    """One controller's row from its runs."""
    notes = {case: r for (n, case), r in results.items() if n == name and isinstance(r, str)}
    nominal = results[(name, "nominal")]
    if not isinstance(nominal, RunMetrics):
        return ControllerComparison(name, f"failed: nominal run {nominal}", design=report,
                                    notes=notes, wall_time_s=design_time)
    robustness = {case: (r.height_m if isinstance(r := results[(name, case)], RunMetrics)
                         else math.nan) for case in cases}
    drop = results.get((name, "drop"))
    recovery = drop if isinstance(drop, DropRun) else None
    hops = recovery.recovery_hops if recovery is not None else None
    return ControllerComparison(name, "ok", nominal, robustness, hops, recovery, report, notes,
                                design_time)


def comparison_rows(comparison: Comparison) -> dict[str, list[Any]]:
    """Columns of ``comparison.csv``: one row per controller, the mismatch heights as
    ``height_m_<case>`` columns."""
    cases = comparison.cases
    columns: dict[str, list[Any]] = {"controller": [], "status": []}
    columns.update({m: [] for m in METRICS})
    columns["recovery_hops"] = []
    columns.update({f"height_m_{case}": [] for case in cases})
    for row in comparison.rows:
        columns["controller"].append(row.name)
        columns["status"].append(row.status)
        for m in METRICS:
            columns[m].append(getattr(row.nominal, m) if row.nominal else math.nan)
        columns["recovery_hops"].append(math.nan if row.recovery_hops is None
                                        else row.recovery_hops)
        for case in cases:
            columns[f"height_m_{case}"].append(row.robustness.get(case, math.nan))
    return columns


def apex_rows(comparison: Comparison) -> dict[str, list[Hashable]]:
    """Columns of ``apex_heights.csv``: every apex of the nominal runs (time from the start)
    and after the drops (time from the lift)."""
    columns: dict[str, list[Hashable]] = {"controller": [], "run": [], "time_s": [],
                                          "height_m": []}
    for row in comparison.rows:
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
