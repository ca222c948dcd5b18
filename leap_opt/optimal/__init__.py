"""Optimal voltage profiles for a steady hop: multiple shooting, solved by IPOPT.

The hop runs apex to apex through the phases of its kind of hopper's plan
(:mod:`leap_opt.core.hop_plan`; the LEAP hopper's: :mod:`leap_opt.hoppers.leap.hop_plan`), each
a mode of the hopper's declaration with free duration, between closed-form pieces the plan
gives; periodicity closes the hop (the apex height at the end equals the one at the start).
The answer is judged by the full hybrid simulator (:func:`~leap_opt.optimal.solve.replay`).

Each shot phase is split into intervals with one voltage each (``|V| <= Vmax``); a phase may
be graded towards both ends (the LEAP hopper's stance: the landing transient lasts about a
millisecond at touchdown, and the optimal voltage changes fastest towards lift-off). Each
interval is integrated either by a fixed-step Rosenbrock method (``rosenbrock``: ROS2, a
linearly implicit, L-stable Runge-Kutta method, ``substeps`` steps per interval, so the whole
transcription is one CasADi expression with exact derivatives) or by SUNDIALS CVODES
(``cvodes``: adaptive, slower). Without flight actuation the voltage is zero off the ground,
like the bang-bang law.

The package's modules, one concern each (this package exports their public names):
:mod:`~leap_opt.optimal.problem` the problem file (objectives, intervals, limits) and loading it;
:mod:`~leap_opt.optimal.intervals` one shooting interval's map (Rosenbrock or CVODES);
:mod:`~leap_opt.optimal.transcription` the multiple-shooting NLP, its initial guess and the IPOPT
solve; :mod:`~leap_opt.optimal.result` the optimal hop, its phases and replay;
:mod:`~leap_opt.optimal.solve` :func:`~leap_opt.optimal.solve.optimal_hop` (from the bang-bang
orbit's hop) and :func:`~leap_opt.optimal.solve.replay`.
"""

from __future__ import annotations

from .intervals import interval_function, phase_interval
from .problem import (DEFAULT_PROBLEM, HESSIANS, INTEGRATORS, OBJECTIVES,
                      Intervals, Limits, OptimalHopProblem, load_optimal_hop_problem)
from .result import OptimalHop, Phase, Replay, with_design
from .solve import optimal_hop, replay, require_transcription

__all__ = ["OBJECTIVES", "INTEGRATORS", "HESSIANS", "DEFAULT_PROBLEM",
           "Intervals", "Limits", "OptimalHopProblem", "load_optimal_hop_problem", "Phase",
           "Replay", "OptimalHop", "interval_function", "phase_interval", "optimal_hop",
           "require_transcription", "with_design", "replay"]
