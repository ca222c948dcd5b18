"""What an orbit's status says, and the same words everywhere: a Newton stall is retried, not
taken for instability; a design without a stable orbit says whether its orbit was unstable or
did not converge, in the orbit, the sweep's table and console, and the co-design's points."""

from __future__ import annotations

import dataclasses
import functools
import re

import pytest

from leap_opt import load_model
from leap_opt.orbit import search as orbit_search
from leap_opt.codesign import DesignVariable, design_for_ratio, load_codesign_problem
from leap_opt.integration import compiled_engine_problem
from leap_opt.orbit import ORBIT_OUTCOMES, periodic_orbit
from leap_opt.status import Status
from leap_opt.sweep import Axis, SweepProblem, run_sweep
from leap_opt.sweep import run as sweep_run


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_a_stall_at_2800_n_m_is_a_stable_orbit(model):
    """2800 N/m, 5 % damping: a stable period-1 orbit (|multiplier| 0.66, as its neighbours).
    The compiled engine's first Newton search stalls there at a residual of 2.2e-6 (tolerance
    1e-6), and the retry from a settled simulation's apex solves it, which the message says;
    the CasADi engine's first search converges (measured)."""
    orbit = periodic_orbit(model.with_spring(2800.0, 0.05), gradient_fields=())
    assert orbit.stable and orbit.outcome == "stable orbit", orbit.message
    assert abs(orbit.floquet_multipliers).max() == pytest.approx(0.66, abs=0.01)
    if compiled_engine_problem() is None:  # the automatic engine is the compiled one
        assert re.search(r"\(first Newton stalled at a residual of \S+ after \d+ iterations; "
                         r"solved from the last apex of a settled simulation\)$",
                         orbit.message), orbit.message
    else:
        assert "stalled" not in orbit.message, orbit.message


def test_a_stall_near_the_orbit_is_retried_and_says_so(model, monkeypatch):
    """A first search that stalls close to the fixed point (residual within 100 times the
    tolerance) is retried from a settled simulation's apex; the orbit is the one solved
    directly, and the message names the stall and the retry."""
    design = model.with_spring(700.0, 0.10)
    direct = periodic_orbit(design, gradient_fields=())
    real, calls = orbit_search._newton, []

    def stalls_first(*args, **kwargs):
        calls.append(args[3])
        if len(calls) == 1:
            return None, 6, False, "Newton stalled at a residual of 2e-06 after 6 iterations", 2e-6
        return real(*args, **kwargs)

    monkeypatch.setattr(orbit_search, "_newton", stalls_first)
    retried = periodic_orbit(design, gradient_fields=())
    assert len(calls) == 2 and retried.stable
    assert retried.apex_height_m == pytest.approx(direct.apex_height_m, abs=1e-6)
    assert retried.message.endswith("(first Newton stalled at a residual of 2e-06 after 6 "
                                    "iterations; solved from the last apex of a settled "
                                    "simulation)")


def test_a_stall_far_from_any_orbit_is_not_retried(model, monkeypatch):
    """Period 1 at a soft spring that hops in period 2 stalls at a large residual: no retry,
    the period-2 orbit is found instead."""
    real, calls = orbit_search._newton, []

    def counted(*args, **kwargs):
        result = real(*args, **kwargs)
        calls.append((args[-1], result[2], result[4]))
        return result

    monkeypatch.setattr(orbit_search, "_newton", counted)
    orbit = periodic_orbit(model.with_spring(254.0, 0.0), periods=(1, 2), gradient_fields=())
    assert orbit.stable and orbit.hops == 2
    ones = [c for c in calls if c[0] == 1]
    assert len(ones) == 1 and not ones[0][1] and ones[0][2] > 1e-4


def test_a_sweeps_fallback_says_why_in_the_table_and_the_console(model, monkeypatch):
    """An orbit point that falls back to the simulation: ``method`` names the orbit's outcome
    in the shared words, ``message`` the solver's reason, and the console counts it by that
    outcome."""
    monkeypatch.setattr(sweep_run, "periodic_orbit", functools.partial(periodic_orbit, max_iter=1))
    axes = (Axis("spring.stiffness_N_m", values=(700.0,)),)
    result = run_sweep(SweepProblem("fallback", axes=axes, method="orbit", duration_s=3.0),
                       model, workers=1)
    (point,) = result.points
    outcome = ORBIT_OUTCOMES[Status.NOT_CONVERGED]
    assert point.status == Status.OK and point.method == f"simulate ({outcome})"
    assert "Newton did not converge in 1 iterations" in point.message
    assert f"1 points simulated (1 {outcome})" in result.report()


def test_codesign_finds_the_soft_springs_period_two_orbit(model):
    """200 N/m hops in period 2: the co-design's evaluation is a stable orbit there (as the
    orbit sweep finds), its height the orbit's, and the points table says so."""
    problem, _ = load_codesign_problem()
    problem = dataclasses.replace(problem, bracket_points=3, damping_ratios=(0.10,),
                                  design=(DesignVariable("spring.stiffness_N_m", 200, 400, 1.0),))
    result = design_for_ratio(problem, model, 0.10)
    statuses = {values[0]: status for values, _, status in result.points}
    assert statuses[200.0] == Status.STABLE
    orbit = periodic_orbit(model.with_spring(200.0, 0.10), periods=(1, 2), gradient_fields=())
    assert orbit.hops == 2
    height = {values[0]: h for values, h, _ in result.points}[200.0]
    assert height == pytest.approx(orbit.apex_height_m, rel=1e-6)
