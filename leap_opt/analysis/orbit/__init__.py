"""Steady hopping as a periodic orbit: the apex-to-apex return map and its fixed point.

A hop starts at a foot apex (the foot's vertical speed is zero) and ends at the next one. On
that Poincaré section the state is ``s = (q1, q2, q1', I)`` (``q2' = q1'`` there). The return
map ``P(s)`` integrates one hop with the hybrid simulator (the engine's
:meth:`~leap_opt.core.hybrid.HybridSolver.run`); its Jacobians come from CVODES forward
sensitivities over every mode of the hop, joined at each located event by the saltation rule
(the event time moves with the perturbation, ``dt = -(dg/dx dx + dg/dp dp) / (dg/dx f-)``, and
the state picks up ``(f- - f+) dt``), and projected onto the section at the final apex.
Newton's method on ``P(s) = s`` gives the orbit; the eigenvalues of ``dP/ds`` are its Floquet
multipliers, and the implicit function theorem on the fixed point gives the apex height's
gradient with respect to every model parameter.

A soft spring makes the hopper alternate a high and a low hop: past a period doubling the
period-1 orbit is unstable and the hopper settles on a period-2 orbit, a fixed point of
``P(P(s))``. Asked for (``periods``), the same Newton method solves for it, the two hops'
sensitivities chained, and its steady values are the means over its hops, as a long
simulation's average would be. Where no stable orbit of the periods asked for exists (chaos,
no flight), the result says so and carries the long-simulation average instead, so the caller
still gets a number.
"""

from .hops import NoFlight, last_apex_state
from ...status import ORBIT_OUTCOMES
from .result import Orbit
from .search import RETRY_TIGHTENING, STALL_RETRY_FACTOR, periodic_orbit
from .section import SECTION_NAME, SectionRows, saltation, section_rows

__all__ = ["NoFlight", "ORBIT_OUTCOMES", "Orbit", "RETRY_TIGHTENING", "SECTION_NAME",
           "STALL_RETRY_FACTOR", "SectionRows", "last_apex_state", "periodic_orbit", "saltation",
           "section_rows"]
