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
  (:class:`~leap_opt.analysis.simulation.Lift`; the controller keeps its state and hears that apex)
  and falls from there: the hops until the apex height is, and stays, within
  ``recovery_tolerance`` of the nominal steady height.

Steady values are taken over the hops in the second half of the run, in whole periods, like
:attr:`~leap_opt.analysis.simulation.SimulationResult.steady_state_height_m` (the bang-bang row *is*
``leap-opt simulate``'s height; ground bounces left out: :mod:`leap_opt.analysis.steady`): per-hop
energies are the energy integrals between the first and last of those hops' apexes divided by
the hops between them; the mechanical work is what the
coil force did on the legs (electrical energy less copper loss and the change of the magnetic
energy, plus the work of any Kb != Kf mismatch), the efficiency its share of the electrical
energy; the RMS current is ``sqrt(copper loss / (R T))``; the force-tracking error is the RMS,
over the samples where a force is commanded, of the coil force one sample later less the
command.

The controllers are those of the registry (:mod:`leap_opt.control.registry`), designed there.

The sampled loops read the stroke, the current and the torso's height through the sensor models;
the apex regulator and the profile tracker read the exact state (their board forms, the sampled
ones, read the sensors). A sampled loop's
steady height depends on where its samples fall (a quantised, sampled decision moves by a
whole sample when the state moves by micrometres), so its nominal run is repeated at
``sample_phases`` sample phases and its nominal figures are their means, with the heights'
range (:func:`~leap_opt.studies.comparison.metrics.phase_mean`); its mismatch and drop runs are one
run each, at phase 0. Each controller's runs take the tolerances of its registry entry where the
problem leaves them unset (:attr:`~leap_opt.control.registry.ControllerEntry.tolerances`).

A controller whose design fails is listed with that status and the others still run.
"""

from __future__ import annotations

from .metrics import METRICS, DropRun, RunMetrics, phase_mean, recovery_hops, run_metrics
from .problem import (DEFAULT_PROBLEM, MISMATCH_FIELDS, ComparisonProblem, SensorSettings,
                      load_comparison_problem, mismatch_cases, mismatch_changes)
from .result import Comparison, ControllerComparison
from .runs import compare_controllers, sample_phases, simulation_count

__all__ = ["DEFAULT_PROBLEM", "MISMATCH_FIELDS", "METRICS", "SensorSettings",
           "ComparisonProblem", "load_comparison_problem", "RunMetrics", "DropRun",
           "run_metrics", "phase_mean", "sample_phases", "simulation_count",
           "ControllerComparison", "Comparison", "mismatch_changes", "mismatch_cases",
           "recovery_hops", "compare_controllers"]
