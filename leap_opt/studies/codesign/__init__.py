"""Co-design: the model parameters (the spring first of all) that give the best steady hop.

A co-design problem file (``problems/codesign.yaml``) names design variables by their model path
(``spring.stiffness_N_m``, ``controller.flight_threshold_m``, ``coil.max_voltage_V``, ...) with
bounds, the damping ratios to design for, and the objective:

* ``height``: maximise the steady apex height (ground clearance). One variable: a coarse bracket
  over its bounds (guarding against local optima), then Brent's bounded method to
  ``tolerance``. Several: that, for the first variable, then L-BFGS-B on all of them with the
  exact gradient of the periodic orbit (implicit function theorem on its fixed point), polished
  by Brent along each variable in turn (the heights have kinks that stop gradient methods).
* ``energy``: minimise the electrical energy per hop while the apex height stays at least
  ``required_height_m``: along the first variable, the feasible intervals of the bracket (their
  ends by root finding) and the least energy on each; with several variables, SLSQP with exact
  gradients from there. "infeasible", with the highest reachable height, if no design reaches
  it.

With ``controller: optimal`` the bang-bang design of each damping ratio is followed by a joint
design: the design variables become decision variables of the optimal-control problem of
:mod:`leap_opt.optimal`, solved from the bang-bang optimum, and both results are reported.

Every bang-bang evaluation is a periodic orbit (:func:`leap_opt.analysis.orbit.periodic_orbit`) of
one hop or, where soft springs alternate a high and a low hop, of two, warm-started from the
nearest design already solved. A design with no stable orbit of either (an unstable one, or
none converged) is scored with its long-simulation average, as the orbit solver reports it.
"""

from __future__ import annotations

from .problem import (CONTROLLERS, DEFAULT_PROBLEM, OBJECTIVES, CodesignProblem, DesignVariable,
                      check_design, load_codesign_problem)
from .result import Codesign, CodesignResult
from .run import optimal_design_for_ratio, run_codesign
from .search import design_for_ratio

__all__ = ["OBJECTIVES", "CONTROLLERS", "DEFAULT_PROBLEM", "DesignVariable", "CodesignProblem",
           "load_codesign_problem", "check_design", "CodesignResult", "design_for_ratio",
           "optimal_design_for_ratio", "Codesign", "run_codesign"]
