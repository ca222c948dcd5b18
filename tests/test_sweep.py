"""The stiffness sweep: the paper's Fig. 4 shape, failure handling, grid order."""

from __future__ import annotations

import numpy as np
import pytest

from leap_opt import SolverError, load_model, sweep
from leap_opt.sweep import StiffnessGrid, SweepProblem, run_sweep


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(monkeypatch):
    real = sweep.simulate

    def flaky(model, **kwargs):
        if model.spring.stiffness_N_m == 700:
            raise SolverError('cvodes failed: "CV_CONV_FAILURE"')
        return real(model, **kwargs)

    monkeypatch.setattr(sweep, "simulate", flaky)
    problem = SweepProblem("flaky", StiffnessGrid(600, 800, 3), (0.1,), duration_s=1.0)
    result = run_sweep(problem, load_model(), workers=1)
    assert [p.stiffness_N_m for p in result.points] == [600, 700, 800]
    assert [p.status for p in result.points] == ["ok", 'failed: cvodes failed: "CV_CONV_FAILURE"',
                                                 "ok"]
    assert np.isnan(result.points[1].height_m) and result.failures == 1
    assert result.best()[0]["stiffness_N_m"] in (600, 800)


def test_parallel_and_serial_sweeps_agree():
    problem = SweepProblem("tiny", StiffnessGrid(500, 900, 3), (0.0, 0.1), duration_s=2.0)
    serial = run_sweep(problem, load_model(), workers=1)
    parallel = run_sweep(problem, load_model(), workers=2)
    assert [(p.stiffness_N_m, p.damping_ratio) for p in parallel.points] == \
        [(k, z) for z in (0.0, 0.1) for k in (500, 700, 900)]
    assert [p.height_m for p in serial.points] == [p.height_m for p in parallel.points]


@pytest.mark.slow
def test_fig4_optima_match_the_paper():
    """Paper, Fig. 4: the 10 % damping curve peaks near 600 N/m, and more damping moves the
    optimum to softer springs. A 40 N/m grid over the interesting range keeps this affordable."""
    problem = SweepProblem("fig4", StiffnessGrid(400, 1400, 26), (0.0, 0.05, 0.10))
    result = run_sweep(problem, load_model())
    assert result.failures == 0
    best = {row["damping_ratio"]: row for row in result.best()}
    for row in best.values():  # interior optima, not the edge of the grid
        assert 400 < row["stiffness_N_m"] < 1400
    assert 500 <= best[0.10]["stiffness_N_m"] <= 750
    assert best[0.0]["stiffness_N_m"] > best[0.05]["stiffness_N_m"] > best[0.10]["stiffness_N_m"]
    assert best[0.0]["height_m"] > best[0.05]["height_m"] > best[0.10]["height_m"] > 0.03
