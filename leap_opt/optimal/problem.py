"""The optimal-hop problem file: objectives, shooting intervals per phase, limits on the
profile, and loading it."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..engines.integration import Integration
from ..io import shipped_file
from ..schema import Config, ProblemFile, check, read_config

OBJECTIVES = ("height", "energy", "copper_loss")
INTEGRATORS = ("rosenbrock", "cvodes")
HESSIANS = ("exact", "limited-memory")
#: The shipped default problem.
DEFAULT_PROBLEM = shipped_file("problems", "optimal_hop.yaml")


@dataclass(frozen=True)
class Intervals(Config):
    """Shooting intervals per phase (one voltage each). ``flight_down`` is used only with
    flight actuation (otherwise that phase is in closed form)."""

    flight_down: int = field(default=20, metadata=check(ge=1))
    stance: int = field(default=140, metadata=check(ge=20))
    flight_up: int = field(default=7, metadata=check(ge=1))

    def with_total(self, total: int, flight_actuation: bool) -> Intervals:
        """``total`` intervals over the integrated phases, shared as these are (at least one
        per phase; ``ValueError`` if that leaves stance fewer than 20)."""
        names = ("flight_down", "stance", "flight_up") if flight_actuation else \
            ("stance", "flight_up")
        counts = np.array([getattr(self, n) for n in names], dtype=float)
        shares = np.maximum(np.round(total * counts / counts.sum()), 1).astype(int)
        shares[names.index("stance")] = total - (shares.sum() - shares[names.index("stance")])
        return dataclasses.replace(self, **dict(zip(names, map(int, shares))))

    def scaled(self, factor: int) -> Intervals:
        """Every phase's intervals times ``factor`` (for refinement studies)."""
        return Intervals(self.flight_down * factor, self.stance * factor,
                         self.flight_up * factor)


@dataclass(frozen=True)
class Limits(Config):
    """Optional limits on the profile: peak current [A] (at every node), RMS current over a
    hop [A] (a thermal limit: copper loss / (R period)), voltage slew between neighbouring
    intervals [V/s]."""

    peak_current_A: float | None = field(default=None, metadata=check(gt=0))
    rms_current_A: float | None = field(default=None, metadata=check(gt=0))
    slew_rate_V_s: float | None = field(default=None, metadata=check(gt=0))


@dataclass(frozen=True)
class OptimalHopProblem(ProblemFile):
    """An optimal-control problem for one steady hop (``problems/optimal_hop.yaml``).

    ``objective``: ``height`` maximises the apex foot clearance; ``energy`` (electrical energy
    drawn per hop) and ``copper_loss`` minimise it at ``required_height_m`` or more (by default
    the bang-bang orbit's height: what could the same hop cost?). ``hessian`` is IPOPT's
    (``exact`` or ``limited-memory``), ``tolerance`` its ``tol`` and ``max_iterations`` its
    ``max_iter``; ``replay_hops`` the length of the open-loop replay; ``simulator`` the engine
    and tolerances of the hybrid simulator for the bang-bang orbit the solve starts from and for
    the replay (unset tolerances: :data:`~leap_opt.engines.integration.PRECISE_TOLERANCES`; the
    ``integrator`` above is the shooting intervals' own). ``model`` is a model file relative to
    the problem file; ``--model`` overrides it.
    """

    name: str
    objective: str = field(default="height", metadata=check(choices=OBJECTIVES))
    required_height_m: float | None = field(default=None, metadata=check(gt=0))
    intervals: Intervals = field(default_factory=Intervals)
    flight_actuation: bool = False
    integrator: str = field(default="rosenbrock", metadata=check(choices=INTEGRATORS))
    substeps: int = field(default=4, metadata=check(ge=1))
    limits: Limits = field(default_factory=Limits)
    hessian: str = field(default="exact", metadata=check(choices=HESSIANS))
    tolerance: float = field(default=1e-6, metadata=check(gt=0))
    max_iterations: int = field(default=500, metadata=check(ge=1))
    replay_hops: int = field(default=10, metadata=check(ge=1))
    simulator: Integration = field(default_factory=Integration)
    model: str | None = None


def load_optimal_hop_problem(path: str | Path | None = None) -> tuple[OptimalHopProblem, Path]:
    """Read and validate a problem file (the shipped one by default)."""
    return read_config(OptimalHopProblem, path, DEFAULT_PROBLEM)
