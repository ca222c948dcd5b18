"""The controller comparison (``leap_opt.studies.comparison``, ``leap-opt compare-controllers``):
the bang-bang row against ``simulate`` and the periodic orbit, the optimal rows against it, the
current figures against the trajectory, failures listed while the rest run, and bad input."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re

import numpy as np
import pytest
from conftest import error_lines

from leap_opt import load_model, simulate
from leap_opt.studies.comparison import (compare_controllers, load_comparison_problem,
                                         mismatch_cases, recovery_hops)
from leap_opt.control.registry import CONTROLLER_NAMES
from leap_opt.embedded.rows import COMPARABLE, EXPORTED_ROWS
from leap_opt.status import Status
from leap_opt.analysis.orbit import periodic_orbit
from test_cli import run

DURATION = 3.0


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def comparison(model):
    problem, path = load_comparison_problem()
    # two sample phases, not the file's eight: the sampled rows are still means over phases
    # (that the mean and range are the phases' is test_accuracy's to check, on three)
    problem = dataclasses.replace(problem, duration_s=DURATION, sample_phases=2)
    return compare_controllers(problem, model, problem_path=path, workers=2)


@pytest.fixture(scope="module")
def rows(comparison):
    return {row.name: row for row in comparison.rows}


@pytest.mark.slow
def test_every_controller_runs_and_is_reported(comparison, rows):
    assert list(rows) == list(CONTROLLER_NAMES)
    assert all(row.status == "ok" for row in comparison.rows), [r.status for r in rows.values()]
    cases = ["m1-20%", "m1+20%", "b-20%", "b+20%", "Kf-20%", "Kf+20%"]
    for row in comparison.rows:
        assert list(row.robustness) == cases and all(h > 0 for h in row.robustness.values())
        assert row.recovery_hops is not None and row.recovery_hops >= 1
        assert row.recovery.lift_height_m == pytest.approx(2 * row.nominal.height_m)
        # the drop is a disturbance: the first apex after it is out of the tolerance band
        assert abs(row.recovery.heights_m[0] / row.nominal.height_m - 1) > 0.05
        assert row.recovery_hops > 1
        assert 0 < row.nominal.efficiency < 1
    columns = comparison.controller_columns()
    assert columns["controller"] == list(CONTROLLER_NAMES)
    assert {f"height_m_{case}" for case in cases} <= set(columns)
    table = comparison.to_pandas("robustness")  # long: a row per controller and case
    assert len(table) == len(CONTROLLER_NAMES) * (1 + len(cases))
    m1 = table[(table.controller == "bang-bang") & (table.case == "m1+20%")]
    assert m1.field.item() == "torso_mass_kg" and m1.factor.item() == pytest.approx(1.2)
    assert m1.height_m.item() == rows["bang-bang"].robustness["m1+20%"]


@pytest.mark.slow
def test_bang_bang_row_is_simulate_and_the_orbit(model, rows):
    row = rows["bang-bang"].nominal
    assert row.height_m == simulate(model, duration=DURATION).steady_state_height_m
    orbit = periodic_orbit(model)  # an independent route to the steady hop
    # at the simulation's default tolerances; measured 2.8e-3, 3.6e-4 and 4.6e-4
    assert row.height_m == pytest.approx(orbit.apex_height_m, rel=5e-3)
    assert row.energy_per_hop_J == pytest.approx(orbit.electrical_energy_per_hop_J, rel=2e-3)
    assert row.period_s == pytest.approx(orbit.period_s, rel=2e-3)


@pytest.mark.slow
def test_optimal_rows_hop_higher_than_bang_bang(rows):
    """The optimal profile starts from the bang-bang orbit: both of its rows must hop 10 %
    higher than bang-bang (measured +13.3 % and +13.2 %), which its start would not."""
    bang_bang = rows["bang-bang"].nominal.height_m
    for name in ("optimal-replay", "optimal-tracking"):
        assert rows[name].nominal.height_m >= 1.10 * bang_bang
    assert rows["optimal-replay"].nominal.height_m == pytest.approx(
        rows["optimal-replay"].design["predicted_height_m"], rel=5e-3)


@pytest.mark.slow
def test_current_figures_agree_with_the_trajectory(model):
    result = simulate(model, duration=DURATION, output_interval_s=1e-5)
    from leap_opt.studies.comparison import run_metrics
    from leap_opt.control.controllers import BangBang
    metrics = run_metrics(result, BangBang())
    late = result.apex_times_s[result.apex_times_s > DURATION / 2]
    shown = (result.time_s >= late[0]) & (result.time_s <= late[-1])
    t, current = result.time_s[shown], result.states[shown, 4]
    rms = math.sqrt(np.trapezoid(current ** 2, t) / (t[-1] - t[0]))
    assert metrics.rms_current_A == pytest.approx(rms, rel=1e-3)
    assert metrics.peak_current_A == pytest.approx(np.abs(current).max(), rel=1e-9)
    power = result.signals["voltage_V"][shown] * current
    hops = late.size - 1
    assert metrics.energy_per_hop_J == pytest.approx(np.trapezoid(power, t) / hops, rel=2e-3)


@pytest.mark.slow
def test_only_the_servo_row_has_a_force_tracking_error(rows):
    for name, row in rows.items():
        error = row.nominal.force_tracking_error_N
        assert math.isfinite(error) == (name == "servo-bang-bang")
    # a bang-bang command reverses within a sample: the error is a fraction of the stall force
    # (22.2 V / 10 ohm x 5 N/A = 11.1 N): measured 2.2 N RMS (20 %); the bound is 30 %
    assert 0 < rows["servo-bang-bang"].nominal.force_tracking_error_N < 0.3 * 22.2 * 5 / 10
    assert rows["servo-bang-bang"].design["poles"][1] < 1


def test_a_failed_design_is_listed_and_the_others_run(model):
    problem, path = load_comparison_problem()
    problem = dataclasses.replace(problem, controllers=("bang-bang", "apex-regulator"),
                                  requested_height_m=1.0, duration_s=1.0)
    rows = compare_controllers(problem, model, problem_path=path).rows
    assert rows[0].status == "ok" and rows[0].nominal.height_m > 0
    assert rows[1].status == Status.INFEASIBLE
    assert rows[1].message.startswith("requested height 1000 mm is out of reach")
    assert rows[1].nominal is None


def test_mismatch_cases_scale_one_field_each_and_keep_the_damper(model):
    cases = mismatch_cases(model, 0.2)
    heavy = cases["m1+20%"]
    assert heavy.torso_mass_kg == pytest.approx(1.2 * model.torso_mass_kg)
    assert heavy.damping_N_s_m == pytest.approx(model.damping_N_s_m)
    assert cases["b-20%"].damping_N_s_m == pytest.approx(0.8 * model.damping_N_s_m)
    assert cases["Kf+20%"].coil.force_constant_N_A == pytest.approx(6.0)
    assert cases["Kf+20%"].torso_mass_kg == model.torso_mass_kg


@pytest.mark.parametrize("heights, hops", [([50, 40, 37, 36.5], 3), ([36, 36], 1),
                                           ([50, 36, 50, 36], 4), ([36, 50], None), ([], None)])
def test_recovery_counts_the_hops_until_the_apex_stays_within_tolerance(heights, hops):
    assert recovery_hops(np.array(heights), 36.0, 0.05) == hops


def test_cli_writes_the_comparison(tmp_path, write_yaml):
    problem = write_yaml({"name": "short", "model": str(load_comparison_problem()[1].parent
                                                        / "../models/leap_table1.yaml"),
                          "controllers": ["bang-bang", "servo-bang-bang"], "duration_s": 1.5,
                          "sample_phases": 1})  # the files and fields, not the phases' means
    out = tmp_path / "cmp"
    proc = run("compare-controllers", "--problem", str(problem), "--out", str(out), "--json",
               "--workers", "1", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    names = [c["name"] for c in summary["controllers"]]
    assert names == ["bang-bang", "servo-bang-bang"]
    for entry in summary["controllers"]:
        assert {"height_m", "energy_per_hop_J", "copper_loss_per_hop_J", "peak_current_A",
                "rms_current_A", "status", "robustness"} <= set(entry)
        assert entry["status"] == "ok" and "recovery_hops" in entry["robustness"]
        assert set(entry["robustness"]["heights_m"]) == {"m1-20%", "m1+20%", "b-20%", "b+20%",
                                                         "Kf-20%", "Kf+20%"}
    assert sorted(p.name for p in out.iterdir()) == ["apex_heights.csv", "comparison.csv",
                                                    "comparison.png", "manifest.json",
                                                    "robustness.csv"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["solver"]["designs"]["servo-bang-bang"]["bandwidth_hz"] > 0
    assert manifest["results"]["controllers"][0]["name"] == "bang-bang"


@pytest.mark.parametrize("args, status, message", [
    (["--controllers", "bang-bang,pid"], 2, "--controllers: unknown controller 'pid'"),
    (["--controllers", "bang-bang,bang-bang"], 2, "--controllers: names 'bang-bang' twice"),
    (["--controllers", "bang-bang", "--target-height", "0.03"], 2,
     "--target-height: no controller compared uses it"),
    (["--sample-rate", "0"], 2, "argument --sample-rate: must be a finite number > 0"),
    (["--controllers", "apex-regulator", "--target-height", "1"], 1,
     "apex-regulator: infeasible: requested height 1000 mm is out of reach"),
])
def test_cli_bad_input(tmp_path, args, status, message):
    proc = run("compare-controllers", *args, "--out", str(tmp_path / "x"), cwd=tmp_path)
    assert proc.returncode == status
    (line,) = error_lines(proc.stderr)
    assert message in line and "Traceback" not in proc.stderr


def test_a_missing_optimal_problem_file_is_bad_input(tmp_path, write_yaml):
    problem = write_yaml({"name": "x", "optimal_problem": "nothere.yaml",
                          "controllers": ["bang-bang", "optimal-replay"]})
    proc = run("compare-controllers", "--problem", str(problem), "--out", str(tmp_path / "x"),
               cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert error_lines(proc.stderr) == [f"{tmp_path / 'nothere.yaml'}: no such file"]
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("controllers", [["sampled-apex-regulator"],
                                         ["bang-bang", "sampled-apex-regulator:c-fixed"]])
def test_a_rail_reader_without_the_rail_encoder_is_bad_input(tmp_path, write_yaml,
                                                             controllers):
    """The sampled apex regulator (or its export's row) with ``sensors.rail_encoder: false``:
    the file and the field, one line, exit 2, before any work."""
    problem = write_yaml({"name": "x", "controllers": controllers,
                          "sensors": {"rail_encoder": False}})
    proc = run("compare-controllers", "--problem", str(problem), "--out", str(tmp_path / "x"),
               cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert error_lines(proc.stderr) == [
        f"{problem}: sensors.rail_encoder: is false, but the rail's encoder is read by "
        f"{controllers[-1]} (set it true, or leave those controllers out)"]
    assert not (tmp_path / "x").exists()


def test_cli_names_the_problem_file_and_field(tmp_path, write_yaml):
    problem = write_yaml({"name": "x", "controllers": ["bang-bang", "lqr"]})
    proc = run("compare-controllers", "--problem", str(problem), cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert error_lines(proc.stderr) == [
        f"{problem}: controllers[1]: must be one of {', '.join(COMPARABLE)}, got 'lqr'"]
    problem = write_yaml({"name": "x", "sample_rate_hz": -5}, "rate.yaml")
    proc = run("compare-controllers", "--problem", str(problem), cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert error_lines(proc.stderr) == [f"{problem}: sample_rate_hz: must be > 0, got -5"]


@pytest.mark.parametrize("height_m, status", [(0.03, Status.OK), (0.0, Status.NO_FLIGHT),
                                              (math.nan, Status.NO_FLIGHT)])
def test_a_controller_that_stops_the_hopper_is_no_flight_not_ok(height_m, status):
    """A nominal run without a steady hop (the apex regulator on the series-elastic leg: one
    apex, then none) is reported as such, with what the run gave, not as ``ok``."""
    from leap_opt.studies.comparison.metrics import RunMetrics
    from leap_opt.studies.comparison.runs import _row
    nominal = RunMetrics(height_m, *[math.nan] * 7, np.array([0.5]), np.array([0.022]))
    row = _row("apex-regulator", {}, 0.1, {("apex-regulator", "nominal"): nominal}, [])
    assert row.status == status and row.nominal is nominal and row.status.has_result
    assert row.message == ("" if status == Status.OK else "the nominal run has no steady hop")


@pytest.mark.slow
def test_exported_c_variants_compare_as_rows_beside_the_python_law(tmp_path, write_yaml):
    """``servo-bang-bang:c-fixed`` and ``:c-float32``: the servo's board loop with the exported
    C law in it, beside the Python law on the same sensors (the ADC here, which the exported
    rows read anyway), printed by their readable names with their cost, hopping as the Python
    row does: their nominal heights within 1 % of its (the rows of other controllers differ by
    some 10 %). Each row is its own closed-loop run: once a float32 rounding or a fixed-point
    level turns one encoder count, its trajectory parts from the Python row's, and a one-phase
    run's height is one draw of a spread over sample phases (this problem's Python row over four
    phases on the compiled engine: 37.69 to 37.95 mm, 0.7 %; the means of the three rows within
    0.08 %). Measured on a 3-s run: +0.000001 % and +0.003 % on the CasADi engine, +0.41 % and
    +0.32 % on the compiled one. The precision oracles are ``tests/test_export.py``'s: the
    commands on the same readings within their bounds, the heights over 5 s within 0.1 %
    (float32) and 0.5 % (fixed)."""
    problem = write_yaml({"name": "rows", "duration_s": DURATION, "sample_phases": 1,
                          "sensors": {"adc": {}}})
    out = tmp_path / "out"
    proc = run("compare-controllers", "--problem", str(problem), "--controllers",
               "servo-bang-bang,servo-bang-bang:c-fixed,servo-bang-bang:c-float32",
               "--workers", "2", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = proc.stdout.splitlines()
    for label in ("servo-bang-bang (C, fixed-point)", "servo-bang-bang (C, float32)"):
        assert sum(line.startswith(f"  {label} ") for line in table) == 2, proc.stdout  # +robust
        assert any(line.startswith(f"  {label}: ") and " multiplies" in line
                   and " bytes" in line for line in table), proc.stdout
    assert "the command within" in next(line for line in table if "(C, fixed-point):" in line)
    with open(out / "comparison.csv", newline="") as handle:
        heights = {row["controller"]: float(row["height_m"]) for row in csv.DictReader(handle)}
    python = heights["servo-bang-bang"]
    assert python > 0.03
    for variant in ("fixed", "float32"):
        assert abs(heights[f"servo-bang-bang:c-{variant}"] / python - 1) < 1e-2, heights
    manifest = json.loads((out / "manifest.json").read_text())
    design = {c["name"]: c["design"] for c in manifest["results"]["controllers"]}
    assert design["servo-bang-bang:c-fixed"]["variant"] == "fixed"
    assert set(design["servo-bang-bang:c-fixed"]["command_error_bound_V"]) == {"per_run",
                                                                                "per_sample"}


@pytest.mark.parametrize("name", ["servo-bang-bang:c-double", "bang-bang:c-fixed"])
def test_an_unknown_exported_row_is_refused_in_one_line(tmp_path, name):
    """A variant the export has not, a controller it cannot export: one line listing the
    names a comparison takes, the exports' rows among them; exit 2 before any work."""
    proc = run("compare-controllers", "--controllers", f"servo-bang-bang,{name}", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert error_lines(proc.stderr) == [
        f"--controllers: unknown controller {name!r} (choose from {', '.join(COMPARABLE)})"]
    assert {"servo-bang-bang:c-fixed", "sampled-bang-bang:c-float32"} <= set(EXPORTED_ROWS)


def test_help_lists_the_exported_rows(tmp_path):
    proc = run("compare-controllers", "--help", cwd=tmp_path)
    shown = re.sub(r"-\s+", "-", " ".join(proc.stdout.split()))  # (wrapped at hyphens)
    for row in EXPORTED_ROWS.values():
        assert f"{row.name} ({row.label})" in shown
