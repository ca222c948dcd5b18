"""The engines that integrate the hopper, each a :class:`~leap_opt.core.hybrid.HybridSolver`:
:mod:`~leap_opt.engines.compiled` (CVODES / IDAS root finding in C) and
:mod:`~leap_opt.engines.casadi_engine` (CasADi's integrators, events located in Python).
How to integrate (:class:`~leap_opt.engines.integration.Integration`) and the choice between
them (:func:`~leap_opt.engines.integration.solver_for`) are :mod:`~leap_opt.engines.integration`'s;
a third engine is one more class here."""

from .casadi_engine import CasadiSolver
from .compiled import CompiledSolver

#: Engine name -> solver class.
ENGINE_CLASSES = {"compiled": CompiledSolver, "casadi": CasadiSolver}

__all__ = ["ENGINE_CLASSES", "CasadiSolver", "CompiledSolver"]
