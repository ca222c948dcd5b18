"""Optimal voltage profiles for a steady hop: multiple shooting, solved by IPOPT.

The hop runs apex to apex through a fixed sequence of phases with free durations:

1. **flight down**, from the apex (foot clearance ``H``) to touchdown. Without flight actuation
   the leg hangs on its extended stop, so the fall is ballistic and exact in closed form:
   touchdown at ``q1 = q2 = max`` with ``q1' = -sqrt(2 g H)``. With flight actuation it is
   integrated like the other phases (the coil may retract the leg).
2. **stance**, from touchdown to lift-off: the compliant ground of eq (5) exactly as the
   simulator has it (``F = kg d (1 + d'/vmax)``, positive throughout: penetration ``d >= 0`` and
   ``vmax + d' >= 0`` at every node), ending when the ground stops pushing
   (``vmax + d' = 0``, how the simulator's lift-offs happen).
3. **flight up, free leg**, from lift-off until the stroke reaches its extended stop.
4. the **stop impact**, taken as plastic (the foot takes the torso's velocity, momentum is
   kept), then the **locked ascent**, ballistic and closed form, to the next apex.

Periodicity closes the hop: the apex height at the end equals ``H``.

Why this formulation: the stroke stops and the ground are stiff, nearly plastic contacts
(``kg d / vmax`` ~ 1400 N s/m at 1 mm). Integrating them inside a shooting interval made
IPOPT crawl or stall (their force law is only continuous, and the leg *rests* on the extended
stop in flight, right at the kink). So the stops are state constraints (the stroke stays within
``[min, max]`` at every node) with a plastic impact where the leg must hit the extended stop,
and the ground is the exact compliant law in stance, where it is smooth. The answer is judged
by the full hybrid simulator (:func:`~leap_opt.optimal.solve.replay`).

Each phase is split into intervals with one voltage each (``|V| <= Vmax``); the stance grid is
graded towards touchdown, where the landing transient lasts about a millisecond, and towards
lift-off, where the optimal voltage changes fastest. Each interval
is integrated either by a fixed-step Rosenbrock method (``rosenbrock``: ROS2, a linearly
implicit, L-stable Runge-Kutta method, ``substeps`` steps per interval, so the whole transcription
is one CasADi expression with exact derivatives) or by SUNDIALS CVODES (``cvodes``: adaptive,
slower). Without flight actuation the voltage is zero off the ground, like the bang-bang law.

The package's modules, one concern each (this package exports their public names):
:mod:`~leap_opt.optimal.problem` the problem file (objectives, intervals, limits) and loading it;
:mod:`~leap_opt.optimal.intervals` one shooting interval's map (Rosenbrock or CVODES);
:mod:`~leap_opt.optimal.transcription` the multiple-shooting NLP, its initial guess and the IPOPT
solve; :mod:`~leap_opt.optimal.result` the optimal hop, its phases and replay;
:mod:`~leap_opt.optimal.solve` :func:`~leap_opt.optimal.solve.optimal_hop` (from the bang-bang
orbit's hop) and :func:`~leap_opt.optimal.solve.replay`.
"""

from __future__ import annotations

from .intervals import interval_function
from .problem import (DEFAULT_PROBLEM, DESIGNABLE_FIELDS, HESSIANS, INTEGRATORS, OBJECTIVES,
                      Intervals, Limits, OptimalHopProblem, load_optimal_hop_problem)
from .result import OptimalHop, Phase, Replay, with_design
from .solve import optimal_hop, replay, require_transcription

__all__ = ["OBJECTIVES", "INTEGRATORS", "HESSIANS", "DEFAULT_PROBLEM", "DESIGNABLE_FIELDS",
           "Intervals", "Limits", "OptimalHopProblem", "load_optimal_hop_problem", "Phase",
           "Replay", "OptimalHop", "interval_function", "optimal_hop", "require_transcription", "with_design",
           "replay"]
