"""How a result ended: one vocabulary for the ``status`` of every result.

Every result (a sweep point, a periodic orbit, a co-design, an optimal hop, a controller's row
of a comparison) carries a :class:`Status` and a ``message`` for people. A status is a string
enum: it compares equal to its value (``Status.OK == "ok"``) and JSON and CSV write the value.
"""

from __future__ import annotations

from enum import StrEnum


class Status(StrEnum):
    """How a computation ended.

    ``ok`` a run or point that gave its numbers; ``optimal`` and ``acceptable`` an optimiser
    that converged (``acceptable``: to IPOPT's reduced tolerances); ``stable`` and
    ``unstable`` a periodic orbit (of one hop, or of two) and whether a hopper settles on it;
    ``not converged`` an iteration that stopped without a solution (a periodic orbit's Newton
    search that stalled or ran out of iterations: no verdict on its stability); ``not a stable
    orbit`` an optimum whose hop is no stable orbit of one hop or two (its height is a
    simulation average); ``no flight`` a design whose foot never leaves the ground;
    ``infeasible`` a request out of reach (a height the supply cannot give); ``failed`` an
    error (the message says which).
    """

    OK = "ok"
    OPTIMAL = "optimal"
    ACCEPTABLE = "acceptable"
    STABLE = "stable"
    UNSTABLE = "unstable"
    NOT_CONVERGED = "not converged"
    NOT_STABLE = "not a stable orbit"
    NO_FLIGHT = "no flight"
    INFEASIBLE = "infeasible"
    FAILED = "failed"

    @property
    def succeeded(self) -> bool:
        """True for ``ok``, ``optimal``, ``acceptable`` and ``stable``: the numbers are a
        solution."""
        return self in (Status.OK, Status.OPTIMAL, Status.ACCEPTABLE, Status.STABLE)

    @property
    def has_result(self) -> bool:
        """False for ``infeasible`` and ``failed``: no numbers a person could use (the
        commands then exit with status 1)."""
        return self not in (Status.INFEASIBLE, Status.FAILED)


#: What a design's steady hop is, by its orbit's status: one wording for every console, CSV,
#: plot and notebook. For any status but ``stable`` the height is a simulation average.
ORBIT_OUTCOMES = {Status.STABLE: "stable orbit", Status.UNSTABLE: "unstable orbit",
                  Status.NOT_CONVERGED: "orbit not converged", Status.NO_FLIGHT: "no flight"}


def status_text(status: Status, message: str) -> str:
    """``status: message`` (or the status alone), for one-line reports."""
    return f"{status}: {message}" if message else str(status)


__all__ = ["ORBIT_OUTCOMES", "Status", "status_text"]
