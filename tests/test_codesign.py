"""Co-design: the paper's optimum, agreement with a fine sweep, more variables, bad input."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import error_lines
from reference_scipy import simulate_reference

from leap_opt import load_model
from leap_opt.studies.codesign import (DesignVariable, design_for_ratio, load_codesign_problem,
                                       run_codesign)
from leap_opt.analysis.orbit import periodic_orbit
from leap_opt.status import Status
from leap_opt.studies.sweep import StiffnessGrid, SweepProblem, run_sweep

LEAP_OPT = Path(sys.executable).with_name("leap-opt")


@pytest.fixture(scope="module")
def default_codesign():
    problem, _ = load_codesign_problem()
    return run_codesign(problem, load_model())


@pytest.fixture(scope="module")
def default_results(default_codesign):
    return {r.damping_ratio: r for r in default_codesign}


@pytest.mark.slow
def test_a_codesign_as_tables_and_a_report(default_codesign):
    results = default_codesign.to_pandas()
    assert list(results["damping_ratio"]) == [0.0, 0.05, 0.1]
    assert list(results["status"]) == ["optimal"] * 3
    np.testing.assert_array_equal(results["spring.stiffness_N_m"],
                                  [r.design["spring.stiffness_N_m"] for r in default_codesign])
    # every column carries its unit: the height's derivatives in m per N/m (per (N/m)^2)
    assert {"dheight_d_spring.stiffness_m_per_N_m", "curvature_m_per_N_m_squared",
            "left_slope_m_per_N_m", "right_slope_m_per_N_m", "flat_min_spring.stiffness_N_m",
            "flat_max_spring.stiffness_N_m"} <= set(results.columns)
    assert np.all(results["flat_min_spring.stiffness_N_m"] < results["spring.stiffness_N_m"])
    points = default_codesign.to_pandas("points")
    assert len(points) == sum(len(r.points) for r in default_codesign)
    # no evaluated design beats an optimum (measured: the optimum is the best of them)
    assert np.all(points.groupby("damping_ratio")["height_m"].max().to_numpy()
                  <= results["height_m"].to_numpy())
    # to the 1-N/m tolerance, with the unit: "681 N/m", not "681.525547"
    row = default_codesign.report().splitlines()[-1]
    k = default_codesign[-1].design["spring.stiffness_N_m"]
    assert f"{k:.0f} N/m" in row and f"{k:.2f}" not in row
    assert len(repr(default_codesign[-1])) < 200 and len(repr(default_codesign)) < 120



@pytest.mark.slow
def test_default_codesign_finds_peaks_softer_with_damping_and_the_references_hop(
        default_codesign, default_results):
    """Softer springs for more damping (Fig. 4's shape), each optimum a peak inside its 5 %
    range, and the 10 % optimum's hop the independent scipy model's: its last apex over 3 s
    at that spring (rtol 1e-6) within 1e-5 of the orbit's on the compiled engine (measured
    1.9e-6, most of it the 3 s not quite settled), 3e-5 on the CasADi engine (measured 1.2e-5).
    The paper's number is a comparison, not a pass band: its 10 %
    damping curve peaks near 600 N/m, this model's at 681 N/m (+14 %; measured, with a
    41.2 mm hop): Table I's model, not the calibrated hardware one (``test_calibration``
    co-designs that). That the optimum is the best spring is
    ``test_codesign_optimum_is_the_best_point_of_a_fine_sweep``'s to check."""
    best = default_results
    assert all(r.status == "optimal" for r in best.values())
    optimum = best[0.10]
    reference = simulate_reference(load_model().with_spring(
        optimum.design["spring.stiffness_N_m"], 0.10), 3.0, rtol=1e-6, atol=1e-9)
    bound = {"compiled": 1e-5, "casadi": 3e-5}[default_codesign.integration.engine]
    assert reference.apex_heights_m[-1] == pytest.approx(optimum.height_m, rel=bound)
    k = {z: r.design["spring.stiffness_N_m"] for z, r in best.items()}
    assert k[0.0] > k[0.05] > k[0.10]
    for r in best.values():  # the 5 % range brackets the optimum; the optimum is a peak
        lo, hi = r.flat_range
        assert lo < r.design["spring.stiffness_N_m"] < hi
        assert r.slopes[0] > 0 > r.slopes[1]


@pytest.mark.slow
def test_codesign_optimum_is_the_best_point_of_a_fine_sweep(default_results):
    """A 10-s simulation sweep at 4 N/m spacing around the optimum peaks at the same spring."""
    k_star = default_results[0.10].design["spring.stiffness_N_m"]
    spacing = 4.0
    grid = StiffnessGrid(round(k_star) - 40, round(k_star) + 40, 21)
    sweep = run_sweep(SweepProblem("fine", stiffness_N_m=grid, damping_ratios=(0.10,)),
                      load_model())
    (best,) = sweep.best()
    assert abs(best["spring.stiffness_N_m"] - k_star) <= spacing


@pytest.mark.slow
def test_two_variables_do_better_than_the_stiffness_alone(default_results):
    """Adding the flight threshold as a design variable raises the steady hop (the optimiser
    moves it from the model's 58.5 mm; measured: to its 62 mm bound, +6 %). The stiffness
    alone is the default co-design's 10 % optimum over 200..3000 N/m; the two-variable search
    brackets the stiffness over 400..1200 N/m on 5 points (its optimum is near 700 N/m:
    measured the same 43.72 mm and 702 N/m as over 200..3000 N/m on 7 points, in 2/3 the time)."""
    problem, _ = load_codesign_problem()
    problem = dataclasses.replace(problem, bracket_points=5, damping_ratios=(0.10,))
    model = load_model()
    alone = default_results[0.10]
    assert alone.status == "optimal"
    both = design_for_ratio(dataclasses.replace(problem, design=(
        DesignVariable("spring.stiffness_N_m", 400.0, 1200.0, 1.0),
        DesignVariable("controller.flight_threshold_m", 0.050, 0.062, 1e-4))), model, 0.10)
    assert both.status == "optimal"
    assert both.height_m > alone.height_m + 1e-3
    assert abs(both.design["controller.flight_threshold_m"]
               - model.controller.flight_threshold_m) > 1e-3


def test_energy_objective_finds_the_cheapest_design_that_reaches_the_height():
    """Least electrical energy per hop with at least 30 mm of clearance: no evaluated design
    that reaches the height is cheaper, the height constraint is active, and an unreachable
    height is reported as infeasible with the highest one."""
    problem, _ = load_codesign_problem()
    problem = dataclasses.replace(problem, bracket_points=7, objective="energy",
                                  required_height_m=0.03)
    model = load_model()
    result = design_for_ratio(problem, model, 0.10)
    assert result.status == "optimal"
    assert result.height_m == pytest.approx(0.03, rel=1e-3)  # active: more height costs more
    k = result.design["spring.stiffness_N_m"]
    for other in (k - 30, k + 30, 600.0, 900.0):  # every feasible neighbour costs more
        orbit = periodic_orbit(model.with_spring(other, 0.10))
        if orbit.apex_height_m >= 0.03:
            assert orbit.electrical_energy_per_hop_J >= result.energy_per_hop_J - 1e-6
    too_high = design_for_ratio(dataclasses.replace(problem, required_height_m=0.2), model,
                                0.10)
    assert too_high.status == Status.INFEASIBLE
    # a regression guard, not an oracle: this model's highest hop at 10 % (measured 41.16 mm)
    assert too_high.message.startswith("the highest steady hop is 41.")
    # the oracle: the orbit at the spring it names hops as high as it says, and the springs
    # 10 N/m either side hop lower
    found = re.fullmatch(r"the highest steady hop is ([0-9.]+) mm, at spring\.stiffness_N_m = "
                         r"([0-9.]+)", too_high.message)
    assert found, too_high.message
    spring = float(found[2])
    orbit = periodic_orbit(model.with_spring(spring, 0.10))
    assert f"{1000 * orbit.apex_height_m:.2f}" == found[1]
    for other in (spring - 10, spring + 10):
        assert periodic_orbit(model.with_spring(other, 0.10)).apex_height_m < orbit.apex_height_m


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LEAP_OPT), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


def test_energy_objective_needs_a_required_height(tmp_path, write_yaml):
    path = write_yaml({"name": "e", "objective": "energy", "damping_ratios": [0.1],
                       "design": [{"path": "spring.stiffness_N_m", "min": 200, "max": 900,
                                   "tolerance": 1}]}, "e.yaml")
    proc = _run("codesign", "--problem", str(path), cwd=tmp_path)
    assert proc.returncode == 2
    assert error_lines(proc.stderr) == [f"{path}: required_height_m: the energy objective needs "
                                        "a required height"]


def test_an_infeasible_codesign_exits_1_after_writing_its_results(tmp_path, write_yaml):
    path = write_yaml({"name": "e", "objective": "energy", "required_height_m": 0.5,
                       "damping_ratios": [0.1], "bracket_points": 3,
                       "design": [{"path": "spring.stiffness_N_m", "min": 600, "max": 800,
                                   "tolerance": 5}]}, "e.yaml")
    proc = _run("codesign", "--problem", str(path), "--out", str(tmp_path / "run"),
                cwd=tmp_path)
    assert proc.returncode == 1
    (line,) = error_lines(proc.stderr)
    assert line.startswith("1 of 1 damping ratios have no design: 0.1: infeasible: the highest")
    assert (tmp_path / "run" / "codesign.csv").exists()


def test_codesign_command_writes_results_and_json(tmp_path, write_yaml):
    problem = write_yaml({"name": "small", "design": [{"path": "spring.stiffness_N_m",
                                                       "min": 600, "max": 800,
                                                       "tolerance": 5.0}],
                          "damping_ratios": [0.1], "bracket_points": 3}, "small.yaml")
    out = tmp_path / "run"
    proc = _run("codesign", "--problem", str(problem), "--out", str(out), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    (result,) = json.loads(proc.stdout)["results"]
    assert {"damping_ratio", "controller", "design", "height_m", "status", "evaluations",
            "wall_time_s"} <= set(result)
    assert result["controller"] == "bang-bang" and result["status"] == "optimal"
    # the command's optimum is the library's for the same problem, to the bit
    (same,) = run_codesign(load_codesign_problem(problem)[0], load_model())
    assert result["design"]["spring.stiffness_N_m"] == same.design["spring.stiffness_N_m"]
    assert result["height_m"] == same.height_m
    assert sorted(p.name for p in out.iterdir()) == ["codesign.csv", "codesign.png",
                                                    "codesign_points.csv", "manifest.json"]


@pytest.mark.parametrize("design, expected", [
    ([{"path": "spring.stifness_N_m", "min": 200, "max": 900, "tolerance": 1}],
     "design[0].path: spring.stifness_N_m: unknown field; did you mean 'stiffness_N_m'?"),
    ([{"path": "spring.stiffness_N_m", "min": 900, "max": 200, "tolerance": 1}],
     "design[0].max: must be > min (900), got 200"),
    ([{"path": "spring.stiffness_N_m", "min": -5, "max": 900, "tolerance": 1}],
     "design[0].min: outside the valid range (spring.stiffness_N_m: must be > 0, got -5)"),
    ([{"path": "controller.flight_threshold_m", "min": 0.03, "max": 0.07, "tolerance": 1e-4}],
     "design[0].max: outside the valid range (controller.flight_threshold_m: must lie inside"),
    ([], "design: must have at least 1 entries, got 0"),
    ([{"path": "spring.damping_ratio", "min": 0, "max": 0.2, "tolerance": 0.01}],
     "design[0].path: the damping is set by damping_ratios"),
    ([{"path": "name", "min": 0, "max": 1, "tolerance": 0.1}],
     "design[0].path: name is not a number field"),
    ([{"path": "spring.stiffness_N_m", "min": 200, "max": 900, "tolerance": 1}] * 2,
     "design: spring.stiffness_N_m appears twice"),
    ([{"path": "spring.stiffness_N_m", "min": 200, "max": "high", "tolerance": 1}],
     "design[0].max: must be a number, got 'high'"),
    ([{"path": "spring.stiffness_N_m", "min": 200, "max": 900, "tolerence": 1}],
     "design[0].tolerence: unknown field; did you mean 'tolerance'?"),
])
def test_bad_design_is_one_line_and_exit_2(tmp_path, write_yaml, design, expected):
    path = write_yaml({"name": "bad", "design": design, "damping_ratios": [0.1]}, "bad.yaml")
    proc = _run("codesign", "--problem", str(path), cwd=tmp_path)
    assert proc.returncode == 2, proc.stdout
    assert "Traceback" not in proc.stderr
    (line,) = error_lines(proc.stderr)
    assert line.startswith(f"{path}: {expected}")


@pytest.mark.slow
def test_codesign_with_the_optimal_controller_reports_both_laws(tmp_path, write_yaml):
    problem = write_yaml({"name": "joint", "design": [{"path": "spring.stiffness_N_m",
                                                       "min": 400, "max": 1200,
                                                       "tolerance": 2.0}],
                          "damping_ratios": [0.1], "bracket_points": 5}, "joint.yaml")
    proc = _run("codesign", "--problem", str(problem), "--controller", "optimal", "--out",
                str(tmp_path / "run"), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    bang_bang, optimal = json.loads(proc.stdout)["results"]
    assert (bang_bang["controller"], optimal["controller"]) == ("bang-bang", "optimal")
    assert optimal["status"] == "optimal" and optimal["message"].startswith("IPOPT converged; "
                                                                           "replay")
    # the bang-bang optimum is where the joint design starts: a solve that kept its start
    # would add nothing; measured +8.5 % (the spring moves from 682 to 713 N/m)
    assert optimal["height_m"] >= 1.05 * bang_bang["height_m"]
    assert 400 <= optimal["design"]["spring.stiffness_N_m"] <= 1200


def test_optimal_controller_refuses_fields_it_cannot_design(tmp_path, write_yaml):
    path = write_yaml({"name": "x", "controller": "optimal", "damping_ratios": [0.1],
                       "design": [{"path": "controller.flight_threshold_m", "min": 0.05,
                                   "max": 0.06, "tolerance": 1e-4}]}, "x.yaml")
    proc = _run("codesign", "--problem", str(path), cwd=tmp_path)
    assert proc.returncode == 2, proc.stdout
    (line,) = error_lines(proc.stderr)
    assert line.startswith(f"{path}: design[0].path: controller.flight_threshold_m does not "
                           "enter the optimal-control problem")
