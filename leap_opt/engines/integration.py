"""How to integrate: the one settings object every integrating function takes, and its defaults.

An :class:`Integration` names the engine, the SUNDIALS method and the tolerances. It is how
those settings travel everywhere: :func:`~leap_opt.analysis.simulation.simulate`,
:func:`~leap_opt.analysis.orbit.periodic_orbit`, the optimal hop's replay, the ``integrator:`` block
of sweep, co-design and comparison problem files, and the command line's ``--engine``,
``--rtol`` and ``--atol``.

Engines (each a class behind one interface, :class:`~leap_opt.core.hybrid.HybridSolver`):

``compiled``
    CVODES / IDAS with their own root finding, on C that CasADi generates from the model, in
    a library built at first use (:mod:`leap_opt.engines.compiled`): tens of times faster.
``casadi``
    the same integrators through CasADi, with events located by leap-opt's own loop in Python
    (:mod:`leap_opt.engines.casadi_engine`): needs nothing but the Python packages.
``auto`` (the default)
    the compiled engine where SUNDIALS and a C compiler are found, else the CasADi engine,
    with one line on stderr saying why and how to get the compiled one.

Tolerances left unset take the default of the job, and those defaults live here:
:data:`SIMULATION_TOLERANCES` for simulations (the paper's trials, sweeps, the controller
comparison), :data:`PRECISE_TOLERANCES` for what Newton's method solves or what is
differentiated (periodic orbits, including their fallback simulation, co-design, the replay of
an optimal hop).
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any, ClassVar

from ..errors import InputError
from ..schema import Config, check

if TYPE_CHECKING:
    from ..core.hopper import Shape
    from ..core.hybrid import HybridSolver

ENGINES = ("auto", "compiled", "casadi")
METHODS = ("cvodes", "idas")

#: (rtol, atol) of simulations: the paper's trials, sweeps, the controller comparison.
SIMULATION_TOLERANCES = (1e-4, 1e-5)
#: (rtol, atol) of periodic orbits, co-design and replays (heights to ~1e-6 m).
PRECISE_TOLERANCES = (1e-6, 1e-8)
#: (rtol, atol) of an optimal hop's shooting intervals when CVODES integrates them (inside the
#: transcription, through CasADi: the NLP's derivatives need them tighter still).
SHOOTING_TOLERANCES = (1e-7, 1e-9)


@dataclass(frozen=True)
class Integration(Config):
    """How to integrate the hopper (see the module docstring).

    Attributes
    ----------
    engine : {"auto", "compiled", "casadi"}
        Which engine integrates.
    method : {"cvodes", "idas"}
        SUNDIALS CVODES on the ODE form, or IDAS on the DAE form (Newton's laws algebraic).
        Periodic orbits need ``cvodes`` (forward sensitivities).
    rtol, atol : float or None
        Relative and absolute tolerances (absolute in SI units of each state, J for the
        energy integrals); None: the job's default (:data:`SIMULATION_TOLERANCES`,
        :data:`PRECISE_TOLERANCES`). Both engines scale them so that they hold for the
        hopper's five states; the CasADi engine integrates to a tenth of ``atol``
        (:data:`~leap_opt.engines.casadi_engine.ATOL_SHARE`), which brings it as close to a
        tight reference as the compiled engine (``benchmarks/bench_accuracy.py``).
    event_time_tol_s : float
        The CasADi engine's final bracket around each event [s]; the compiled engine's root
        finding locates events to about 1e-13 s relative to the time, always within it.
    max_steps : int
        Internal steps allowed between two recorded points before the integrator gives up.
    max_events : int
        Events allowed in one run before it is stopped as chattering.
    window_points, max_scan_interval_s, interpolation_interval_s
        The CasADi engine's event loop (:mod:`leap_opt.engines.casadi_engine`): points per
        integrated window, the largest spacing of the points where guards are checked [s],
        and the bracket below which a crossing is located on the interpolant [s].
    """

    engine: str = field(default="auto", metadata=check(choices=ENGINES))
    method: str = field(default="cvodes", metadata=check(choices=METHODS))
    rtol: float | None = field(default=None, metadata=check(gt=0, lt=1))
    atol: float | None = field(default=None, metadata=check(gt=0))
    event_time_tol_s: float = field(default=1e-9, metadata=check(gt=0))
    max_steps: int = field(default=50_000, metadata=check(ge=10))
    max_events: int = field(default=100_000, metadata=check(ge=10))
    window_points: int = field(default=100, metadata=check(ge=4))
    max_scan_interval_s: float = field(default=2e-4, metadata=check(gt=0))
    interpolation_interval_s: float = field(default=5e-6, metadata=check(gt=0))
    #: a problem file's ``integrator: idas`` stands for ``integrator: {method: idas}``
    shorthand: ClassVar[str] = "method"

    def with_tolerances(self, defaults: tuple[float, float]) -> Integration:
        """These settings with unset tolerances taken from ``defaults`` (rtol, atol)."""
        return dataclasses.replace(self, rtol=self.rtol if self.rtol is not None else defaults[0],
                                   atol=self.atol if self.atol is not None else defaults[1])

    def with_options(self, **options: Any) -> Integration:
        """A copy with the options that are not None replaced (``engine=``, ``rtol=``, ...),
        validated like a problem file's block (``InputError`` naming the option)."""
        changes = {k: v for k, v in options.items() if v is not None}
        if not changes:
            return self
        try:
            return dataclasses.replace(self, **changes)
        except ValueError as exc:
            name, _, message = str(exc).partition(": ")
            raise InputError(f"--{name.replace('_', '-')}", "", message) from None


#: The settings when none are given: the automatic engine, CVODES, the job's tolerances.
DEFAULT = Integration()


_NOTICE_GIVEN = False
_BUILD_FAILURES: dict[tuple[int, type], str] = {}  # a failed build is not tried again


def compiled_engine_problem() -> str | None:
    """Why the compiled engine cannot run here (None if SUNDIALS and a compiler are found)."""
    from .build import EngineUnavailable, find_compiler, find_sundials
    try:
        find_sundials()
        find_compiler()
    except EngineUnavailable as exc:
        return str(exc)
    return None


def _unavailable(settings: Integration, problem: str) -> str:
    """``casadi`` for ``auto`` (saying why, once per process); ``InputError`` for
    ``compiled``."""
    global _NOTICE_GIVEN
    from .build import HOW_TO_GET_IT
    if settings.engine == "compiled":
        raise InputError("--engine", "compiled", f"not available: {problem}; {HOW_TO_GET_IT}")
    if not _NOTICE_GIVEN:
        print(f"leap-opt: using the CasADi engine (the compiled one is not available: "
              f"{problem}; {HOW_TO_GET_IT})", file=sys.stderr)
        _NOTICE_GIVEN = True
    return "casadi"


def resolve_engine(settings: Integration) -> str:
    """The engine that runs for ``settings``: ``compiled`` or ``casadi``.

    ``auto`` takes the compiled engine where SUNDIALS and a C compiler are found, and
    otherwise says once per process, on stderr, why not and how to get it.

    Raises
    ------
    InputError
        For ``engine: compiled`` where it cannot be built (exit status 2 on the command line).
    """
    if settings.engine == "casadi":
        return "casadi"
    problem = compiled_engine_problem()
    return "compiled" if problem is None else _unavailable(settings, problem)


def solver_for(settings: Integration, shape: Shape, controller_class: type) -> HybridSolver:
    """The solver of ``settings`` (tolerances resolved) for a model shape
    (:func:`~leap_opt.core.hopper.shape_of`) and a controller class: built once per process
    and reused by every call. A compiled engine that fails to build falls back as one that is
    missing (:func:`resolve_engine`)."""
    from .build import EngineUnavailable
    if settings.rtol is None or settings.atol is None:
        raise ValueError("resolve the tolerances first (Integration.with_tolerances)")
    engine = resolve_engine(settings)
    if engine == "compiled":
        failure = _BUILD_FAILURES.get((shape, controller_class))
        if failure is None:
            try:
                return _solver(dataclasses.replace(settings, engine="compiled"), shape,
                               controller_class)
            except EngineUnavailable as exc:
                failure = _BUILD_FAILURES[(shape, controller_class)] = str(exc)
        engine = _unavailable(settings, failure)
    return _solver(dataclasses.replace(settings, engine=engine), shape, controller_class)


def prepared(settings: Integration, tolerances: tuple[float, float], shape: Shape,
             controller_class: type) -> Integration:
    """``settings`` as they will run a job: unset tolerances from the job's ``tolerances``
    and the engine that builds (the solver is built here, so that worker processes started
    afterwards inherit it rather than each building their own)."""
    resolved = settings.with_tolerances(tolerances)
    solver = solver_for(resolved, shape, controller_class)
    return dataclasses.replace(resolved, engine=solver.engine)


@lru_cache(maxsize=16)
def _solver(settings: Integration, shape: Shape, controller_class: type) -> HybridSolver:
    from . import ENGINE_CLASSES
    return ENGINE_CLASSES[settings.engine](settings, shape, controller_class)


def forget_solvers() -> None:
    """Forget every solver built in this process (the next call builds it again; for
    measuring cold starts). The compiled engine's libraries stay in the on-disk cache."""
    _solver.cache_clear()


__all__ = ["DEFAULT", "ENGINES", "Integration", "METHODS", "PRECISE_TOLERANCES",
           "SHOOTING_TOLERANCES", "SIMULATION_TOLERANCES", "compiled_engine_problem",
           "forget_solvers", "prepared", "resolve_engine", "solver_for"]
