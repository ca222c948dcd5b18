"""Parameter studies: sweeps over any model fields (the paper's Fig. 4 among them) and Monte
Carlo samples of uncertain ones.

A sweep problem file (``problems/*.yaml``) names either **axes**, model fields each with its
values (a list, or ``start``/``stop``/``points`` spaced linearly or logarithmically), swept as
a grid, the first axis fastest; or **samples**: ``count`` draws of uncertain fields (uniform,
normal or lognormal, each seeded), at random or as a Latin hypercube. The paper's Fig. 4 form,
``stiffness_N_m: {start, stop, points}`` with ``damping_ratios: [...]``, is two axes.

Every point is a model with those fields set; its steady hop is found by a ``duration_s``
simulation (the mean apex of the hops over its second half, as the paper, in whole periods and
without ground bounces: :mod:`leap_opt.steady`) or as the periodic orbit (``method: orbit``: of
one hop, or of two where soft springs alternate a high and a low hop; the simulation where there
is neither, its ``method`` saying why: an unstable orbit, or none converged), with the energy
per hop and the period, and for orbits the largest Floquet multiplier. A point that fails (an
invalid sample, a solver failure) is recorded with its status and the study carries on.

Points run in batches on worker processes or a Dask cluster (:mod:`leap_opt.pool`); a batch is
the same whatever runs it, and so are its results, bit for bit. Orbits are continued along
the first axis within a batch. Results reach the caller batch by batch as they finish, so a
study that is stopped keeps them and can be resumed (``leap-opt sweep --resume``).

The package's modules, one concern each (this package exports their public names):
:mod:`~leap_opt.sweep.problem` the problem file's schema, loading and checks;
:mod:`~leap_opt.sweep.result` a study's points, its result and the rows of ``sweep.csv``;
:mod:`~leap_opt.sweep.run` the batches, the points' work and the study folder (resuming).
"""

from __future__ import annotations

from .problem import (DEFAULT_PROBLEM, DESIGNS, DISTRIBUTIONS, METHODS, PERIOD_2_METHOD,
                      SPACINGS, Axis, Samples, StiffnessGrid, SweepProblem, Uncertain,
                      check_fields, load_sweep_problem, study_model)
from .result import (QUANTILES, RESULT_COLUMNS, SweepPoint, SweepResult, points_from_rows,
                     sweep_rows)
from .run import batches, run_batch, run_study, run_sweep, sweep_integration

__all__ = ["METHODS", "PERIOD_2_METHOD", "SPACINGS", "DISTRIBUTIONS", "DESIGNS", "QUANTILES",
           "StiffnessGrid", "Axis", "Uncertain", "Samples", "SweepProblem", "DEFAULT_PROBLEM",
           "load_sweep_problem", "study_model", "check_fields", "SweepPoint", "SweepResult",
           "run_batch", "batches", "sweep_integration", "run_sweep", "run_study",
           "RESULT_COLUMNS", "sweep_rows", "points_from_rows"]
