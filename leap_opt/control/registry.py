"""The controllers leap-opt knows, each declared once.

An entry of :data:`CONTROLLERS` gives a controller's name, a one-line description, the options
of a comparison problem it reads, whether (and under which name) the co-design can design the
hopper for it, and its factory: a function of a :class:`DesignContext` that designs the
controller on the context's nominal model and returns it with the design figures a person would
check. The controller comparison (``compare-controllers``), the command line (``--controllers``,
its help, the error for an unknown name) and the co-design (``controller:``) read this
registry; adding a controller is one entry here.

The designs:

``bang-bang``
    the paper's law, eq (6), continuous (:class:`~leap_opt.control.controllers.BangBang`);
``sampled-bang-bang``
    the same law sampled at ``sample_rate_hz`` on the sensors' measurements, voltages held
    (:class:`~leap_opt.control.servo.SampledLoop`);
``servo-bang-bang``
    the law as force commands through the current servo (:mod:`leap_opt.control.servo`);
``apex-regulator``
    the bang-bang switching with the voltage set per hop to hold ``requested_height_m``
    (:mod:`leap_opt.control.regulator`; by default :data:`REGULATOR_HEIGHT_SHARE` of the bang-bang
    orbit's height);
``sampled-apex-regulator``
    the same design on the board's readings at ``sample_rate_hz``: the stroke's and the rail's
    encoders of ``sensors`` (:class:`~leap_opt.control.regulator.SampledApexLaw`);
``optimal-replay``
    the height-optimal profile of ``optimal_problem`` played open loop (:mod:`leap_opt.optimal`);
``sampled-optimal-replay``
    that profile on the board's readings at ``sample_rate_hz``, its stance from the touchdown
    the encoders of ``sensors`` read (:mod:`leap_opt.control.sampled_profile`);
``optimal-tracking``
    that profile with time-varying LQR along its stance (:mod:`leap_opt.control.tracking`);
``sampled-optimal-tracking``
    that tracker on the board's readings at ``sample_rate_hz``: the board's replay corrected
    by time-varying LQR on the stroke and its rate the encoder of ``sensors`` reads
    (:mod:`leap_opt.control.sampled_tracking`).

Each exportable controller's C variants are comparison rows too, derived from
:data:`EXPORTABLE` in the layer that exports (:mod:`leap_opt.embedded.rows`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .controllers import BangBang, Controller
from ..errors import InfeasibleError, InputError, SolverError
from ..engines.integration import PRECISE_TOLERANCES, SIMULATION_TOLERANCES, Integration
from ..hoppers.leap.model import Model
from ..status import Status


if TYPE_CHECKING:
    from ..studies.comparison import ComparisonProblem
    from ..optimal import OptimalHop
    from .regulator import ApexRegulator

#: The regulator's height when the problem names none, as a share of the bang-bang orbit's.
REGULATOR_HEIGHT_SHARE = 0.9


class DesignContext:
    """What a controller's factory designs from: the nominal model, the comparison problem
    (sample rate, sensors, requested height, the optimal-hop problem) and what several designs
    share, computed once (the optimal hop). The optimal-hop problem file is read at once, so
    that a bad one is an input error before any work.

    Parameters
    ----------
    problem : ComparisonProblem
        The comparison's settings.
    problem_path : Path, optional
        The problem's file, against which ``optimal_problem`` is resolved (by default the
        file the problem was read from).
    model : Model
        The nominal hopper the controllers are designed for.
    entries : dict, optional
        The entries the problem's controllers name (by default :data:`CONTROLLERS`; a
        comparison's include the exports' rows).
    """

    def __init__(self, problem: ComparisonProblem, problem_path: Path | None,
                 model: Model, entries: dict[str, ControllerEntry] | None = None) -> None:
        self.problem, self.model = problem, model
        #: the designs' orbits: the runs' engine, the orbits' own tolerances
        self.integration = Integration(engine=problem.integrator.engine)
        self._hop: OptimalHop | None = None
        self._ocp_problem = None
        known = CONTROLLERS if entries is None else entries
        optimal = [n for n in problem.controllers if "optimal_problem" in known[n].options]
        if optimal:
            from ..optimal import load_optimal_hop_problem, require_transcription
            others = [n for n in problem.controllers if n not in optimal]
            need = "needs" if len(optimal) == 1 else "need"
            rest = f"; compare the others with --controllers {','.join(others)}" if others else ""
            names = (f"{', '.join(optimal[:-1])} and {optimal[-1]}" if len(optimal) > 1
                     else optimal[0])
            require_transcription(model, f", which {names} {need}{rest}")
            located = problem if problem_path is None else dataclasses.replace(
                problem, source=str(problem_path))
            path = problem.optimal_problem
            self._ocp_problem, _ = load_optimal_hop_problem(
                None if path is None else located.resolve(path))

    def optimal_hop(self) -> OptimalHop:
        """The height-optimal hop (solved once); raises
        :class:`~leap_opt.errors.InfeasibleError` or :class:`~leap_opt.errors.SolverError` if
        IPOPT did not succeed."""
        from ..optimal import optimal_hop
        if self._hop is None:
            simulator = dataclasses.replace(self._ocp_problem.simulator,
                                            engine=self.integration.engine)
            self._hop = optimal_hop(self.model, dataclasses.replace(
                self._ocp_problem, objective="height", simulator=simulator), replay_hops=0)
        hop = self._hop
        if hop.status == Status.INFEASIBLE:
            raise InfeasibleError(f"the optimal hop: {hop.message}")
        if not hop.success:
            raise SolverError(f"the optimal hop: {hop.status}: {hop.message}")
        return hop


#: A factory: the controller designed in a context, and its design figures.
Factory = Callable[[DesignContext], tuple[Controller, dict[str, Any]]]


@dataclass(frozen=True)
class ControllerEntry:
    """One controller of the registry.

    Attributes
    ----------
    name : str
        Its name in problem files, on the command line and in results.
    description : str
        One line for ``--help`` and the docs.
    options : tuple of str
        The fields of a comparison problem its design reads (``sample_rate_hz``,
        ``sensors``, ``requested_height_m``, ``optimal_problem``).
    design : callable
        ``design(context) -> (controller, figures)``; raises
        :class:`~leap_opt.errors.InfeasibleError` for a request out of reach and
        ``ValueError`` or :class:`~leap_opt.errors.SolverError` if it cannot be designed.
    codesign_as : str or None
        The name under which the co-design designs the hopper for this law (its
        ``controller:``), None if it cannot.
    tolerances : tuple of float
        The (rtol, atol) the comparison's runs of it take where its problem leaves them
        unset: those of simulations, unless its numbers need tighter ones to hold their
        digits (``benchmarks/bench_accuracy.py`` measures them).
    not_exportable : str or None
        Why ``leap-opt export`` cannot write it as C for the board (one line); None if it can
        (its design is a :class:`~leap_opt.control.servo.SampledLoop` whose law the export
        writes: a :class:`~leap_opt.control.servo.SampledLaw`, or the board's law of a
        :class:`~leap_opt.control.servo.BoardLoop`).
    label : str
        Its name in tables (by default ``name``).
    reads_rail : bool
        Whether it reads the rail's encoder (the problem's ``sensors.rail_encoder``).
    """

    name: str
    description: str
    options: tuple[str, ...]
    design: Factory
    codesign_as: str | None = None
    tolerances: tuple[float, float] = SIMULATION_TOLERANCES
    not_exportable: str | None = None
    label: str = ""
    reads_rail: bool = False

    def __post_init__(self) -> None:
        if not self.label:
            object.__setattr__(self, "label", self.name)


def _bang_bang(context: DesignContext) -> tuple[Controller, dict[str, Any]]:
    return BangBang(), {}


def _sampled(context: DesignContext) -> tuple[Controller, dict[str, Any]]:
    from .servo import SampledLoop
    problem = context.problem
    return SampledLoop(context.model, problem.sample_rate_hz, problem.sensors.sensors()), {}


def _servo(context: DesignContext) -> tuple[Controller, dict[str, Any]]:
    from .servo import SampledLoop, design_current_servo
    problem, model = context.problem, context.model
    servo = design_current_servo(model, problem.sample_rate_hz)
    loop = SampledLoop(model, problem.sample_rate_hz, problem.sensors.sensors(), servo)
    return loop, servo.report()


def _regulator(context: DesignContext) -> tuple[ApexRegulator, dict[str, Any]]:
    from ..analysis.orbit import periodic_orbit
    from .regulator import design_apex_regulator
    height = context.problem.requested_height_m
    if height is None:
        height = REGULATOR_HEIGHT_SHARE * periodic_orbit(
            context.model, integration=context.integration).apex_height_m
    regulator = design_apex_regulator(context.model, height, integration=context.integration)
    return regulator, {"requested_height_m": height,
                       "nominal_voltage_V": regulator.nominal_voltage_V,
                       "gains": list(regulator.gains)}


def _sampled_regulator(context: DesignContext) -> tuple[Controller, dict[str, Any]]:
    from .regulator import sampled_apex_regulator
    regulator, figures = _regulator(context)
    problem = context.problem
    return sampled_apex_regulator(regulator, context.model, problem.sample_rate_hz,
                                  problem.sensors.sensors()), figures


def _hop_figures(hop: OptimalHop) -> dict[str, Any]:
    return {"predicted_height_m": hop.height_m, "status": hop.status,
            "iterations": hop.solver["iterations"]}


def _replay(context: DesignContext) -> tuple[Controller, dict[str, Any]]:
    hop = context.optimal_hop()
    return hop.controller(), _hop_figures(hop)


def _sampled_replay(context: DesignContext) -> tuple[Controller, dict[str, Any]]:
    from .sampled_profile import sampled_profile
    hop, problem = context.optimal_hop(), context.problem
    loop = sampled_profile(hop.controller(), context.model, problem.sample_rate_hz,
                           problem.sensors.sensors())
    return loop, {**_hop_figures(hop), "stance_samples": len(loop.board_law.stance_volts_V)}


def _tracking(context: DesignContext) -> tuple[Controller, dict[str, Any]]:
    from .tracking import design_profile_tracker
    hop = context.optimal_hop()
    tracker = design_profile_tracker(context.model, hop)
    return tracker, {**_hop_figures(hop),
                     "largest_gains": np.abs(tracker.gains).max(axis=0).tolist()}


def _sampled_tracking(context: DesignContext) -> tuple[Controller, dict[str, Any]]:
    from .sampled_tracking import sampled_tracker
    hop, problem = context.optimal_hop(), context.problem
    loop = sampled_tracker(context.model, hop, problem.sample_rate_hz, problem.sensors.sensors())
    law = loop.board_law
    return loop, {**_hop_figures(hop), "stance_samples": len(law.stance_volts_V),
                  "largest_gains_V_per_count": [max(map(abs, law.stroke_gains_V)),
                                                max(map(abs, law.change_gains_V))]}


#: Every controller, by name, in the order comparisons list them.
CONTROLLERS: dict[str, ControllerEntry] = {entry.name: entry for entry in (
    ControllerEntry("bang-bang", "the paper's bang-bang voltage law, eq (6), in continuous time",
                    (), _bang_bang, codesign_as="bang-bang",
                    not_exportable="a continuous-time law (its switches are located events); "
                    "export sampled-bang-bang, its sampled form"),
    # a quantised decision: at the simulations' tolerances one run is another member of the
    # spread over sample phases than the tight run (the mean of eight 0.17 % low); at these
    # each phase's run is the tight one's but for a rare count (the mean 0.02 % off), at no
    # measurable cost on the compiled engine (the Python sample dominates: 0.19 against
    # 0.18 s a 5-s run)
    ControllerEntry("sampled-bang-bang", "eq (6) sampled through the encoder and current "
                    "sensor, voltages held between samples", ("sample_rate_hz", "sensors"),
                    _sampled, tolerances=PRECISE_TOLERANCES),
    ControllerEntry("servo-bang-bang", "eq (6) as force commands through an LQR current servo "
                    "(python-control)", ("sample_rate_hz", "sensors"), _servo),
    ControllerEntry("apex-regulator", "the bang-bang switches with the voltage set per hop by "
                    "LQR on the return map, to hold an apex height", ("requested_height_m",),
                    _regulator, not_exportable="a continuous-time law on the exact apex state; "
                    "export sampled-apex-regulator, its form on the board's encoders"),
    # a quantised decision too (the apex on the rail's counts): at the simulations'
    # tolerances its recovery after the drop counted 4 hops and its mean height 33.40 mm,
    # at these 5 and 33.42 mm, as at rtol 1e-9 (5, 33.43 mm), at no measurable cost
    ControllerEntry("sampled-apex-regulator", "the apex regulator sampled on the stroke's and "
                    "the rail's encoders, its apex found on the rail's counts",
                    ("requested_height_m", "sample_rate_hz", "sensors"), _sampled_regulator,
                    tolerances=PRECISE_TOLERANCES, reads_rail=True),
    # an open loop: its steady height drifts with the integration error of ~1500 intervals
    # in 5 s (each a new voltage, so a restart), 0.26 % low at the simulations' tolerances
    # against 0.001 % at these, for 2.4 times the steps (33,000 against 13,500 a 5-s run)
    ControllerEntry("optimal-replay", "the height-optimal voltage profile (IPOPT) played open "
                    "loop", ("optimal_problem",), _replay, codesign_as="optimal",
                    tolerances=PRECISE_TOLERANCES,
                    not_exportable="an open-loop profile on the optimiser's clock from the exact "
                    "touchdown and lift-off; export sampled-optimal-replay, its form on the "
                    "board's encoders"),
    # (its tolerances: the replay's and the sampled law's)
    ControllerEntry("sampled-optimal-replay", "the height-optimal profile on the board's "
                    "encoders, its stance played a sample at a time from the touchdown they "
                    "read", ("optimal_problem", "sample_rate_hz", "sensors"), _sampled_replay,
                    tolerances=PRECISE_TOLERANCES, reads_rail=True),
    ControllerEntry("optimal-tracking", "the optimal profile with time-varying LQR along its "
                    "stance", ("optimal_problem",), _tracking,
                    not_exportable="time-varying LQR on the exact state at the optimiser's nodes "
                    "(0.04 to 2 ms apart) from the exact touchdown; export "
                    "sampled-optimal-tracking, its form on the board's encoders"),
    # (its tolerances: the replay's and the sampled law's)
    ControllerEntry("sampled-optimal-tracking", "the optimal profile's tracker on the board's "
                    "encoders: the sampled replay corrected by time-varying LQR on the stroke "
                    "and its rate", ("optimal_problem", "sample_rate_hz", "sensors"),
                    _sampled_tracking, tolerances=PRECISE_TOLERANCES, reads_rail=True),
)}
#: The controllers' names, in the registry's order.
CONTROLLER_NAMES = tuple(CONTROLLERS)
#: The controllers ``leap-opt export`` can write as C, in the registry's order.
EXPORTABLE = tuple(name for name, entry in CONTROLLERS.items() if entry.not_exportable is None)
#: The co-design's voltage laws (its ``controller:`` values), from the registry.
CODESIGN_LAWS = {entry.codesign_as: entry for entry in CONTROLLERS.values()
                 if entry.codesign_as is not None}


def controller_entry(name: str, source: str = "--controllers",
                     entries: dict[str, ControllerEntry] | None = None) -> ControllerEntry:
    """The entry of ``name`` in ``entries`` (by default :data:`CONTROLLERS`); ``InputError``
    naming ``source`` and the known names otherwise."""
    known = CONTROLLERS if entries is None else entries
    try:
        return known[name]
    except KeyError:
        raise InputError(source, "", f"unknown controller {name!r} (choose from "
                         f"{', '.join(known)})") from None


def controllers_help() -> str:
    """One line per controller: name and description (for ``--help`` and the docs)."""
    return "; ".join(f"{entry.name}: {entry.description}" for entry in CONTROLLERS.values())


__all__ = ["CODESIGN_LAWS", "CONTROLLERS", "CONTROLLER_NAMES", "ControllerEntry", "EXPORTABLE",
           "DesignContext", "REGULATOR_HEIGHT_SHARE", "controller_entry", "controllers_help"]
