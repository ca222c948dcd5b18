"""The command line through its installed entry point: outputs, JSON, bad input, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from leap_opt import SolverError, cli, sweep
from conftest import MODELS, error_lines

LEAP_OPT = Path(sys.executable).with_name("leap-opt")


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LEAP_OPT), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


def test_simulate_writes_a_run_folder_and_json(tmp_path):
    out = tmp_path / "run"
    proc = run("simulate", "--duration", "2", "--set", "spring.stiffness_N_m=600",
               "--out", str(out), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    for key in ("steady_state_height_m", "apex_heights_m", "apex_times_s", "hops", "energy",
                "solver", "model"):
        assert key in summary
    assert summary["model"]["spring"]["stiffness_N_m"] == 600
    assert {"residual_J", "electrical_in_J"} <= set(summary["energy"])
    assert {"engine", "method", "rtol", "atol", "steps", "wall_time_s"} <= set(summary["solver"])
    assert summary["hops"] == len(summary["apex_heights_m"]) > 0
    assert sorted(p.name for p in out.iterdir()) == ["events.csv", "manifest.json",
                                                    "simulate.png", "trajectory.csv"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["inputs"]["model"]["spring"]["stiffness_N_m"] == 600
    assert manifest["versions"]["casadi"] and manifest["solver"]["steps"] > 0
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[:6] == ["time_s", "q1_m", "q2_m", "q1_dot_m_s", "q2_dot_m_s", "current_A"]
    assert {"voltage_V", "ground_force_N", "mode"} <= set(header)
    events = (out / "events.csv").read_text().splitlines()
    assert events[0] == "time_s,kind,voltage_V,foot_height_m"
    kinds = {line.split(",")[1] for line in events[1:]}
    assert {"touchdown", "lift-off", "voltage_switch", "apex"} <= kinds


def test_simulate_summary_and_default_folders_are_never_overwritten(tmp_path):
    first = run("simulate", "--duration", "0.5", "--no-plot", cwd=tmp_path)
    second = run("simulate", "--duration", "0.5", "--no-plot", cwd=tmp_path)
    assert first.returncode == second.returncode == 0
    assert "steady-state height" in first.stdout and "wrote results/simulate-" in first.stdout
    folders = sorted((tmp_path / "results").iterdir())
    assert len(folders) == 2 and all((f / "manifest.json").exists() for f in folders)
    assert not any(f.name.startswith(".") for f in folders)  # no temporary leftovers


def _one_line_error(proc: subprocess.CompletedProcess, status: int) -> str:
    assert proc.returncode == status, (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = error_lines(proc.stderr)
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.mark.parametrize("args, expected", [
    (["--model", "missing.yaml"], "missing.yaml: no such file"),
    (["--set", "spring.stiffness_N_m=-3"], "--set: spring.stiffness_N_m: must be > 0, got -3"),
    (["--set", "spring.stifness_N_m=600"], "did you mean 'stiffness_N_m'?"),
    (["--set", "controller.flight_threshold_m=1"], "--set: controller.flight_threshold_m: must"),
    (["--set", "nothing.here=1"], "--set: nothing: unknown field"),
])
def test_simulate_bad_input_is_one_line_and_exit_2(tmp_path, args, expected):
    line = _one_line_error(run("simulate", "--duration", "0.1", *args, cwd=tmp_path), 2)
    assert expected in line


def test_bad_model_file_names_file_and_field(tmp_path, write_yaml, table1):
    table1["torso_mass_kg"] = -1
    path = write_yaml(table1, "x.yaml")
    line = _one_line_error(run("simulate", "--model", str(path), cwd=tmp_path), 2)
    assert line == f"{path}: torso_mass_kg: must be > 0, got -1"


def test_existing_out_folder_is_refused(tmp_path):
    out = tmp_path / "taken"
    out.mkdir()
    line = _one_line_error(run("simulate", "--duration", "0.1", "--out", str(out),
                               cwd=tmp_path), 2)
    assert "already exists; refusing to overwrite" in line


@pytest.mark.parametrize("command", ["simulate", "sweep"])
def test_existing_out_is_refused_before_any_work(monkeypatch, capsys, tmp_path, command):
    def must_not_run(*args, **kwargs):
        raise AssertionError("the work started although --out exists")

    monkeypatch.setattr(cli, "simulate", must_not_run)
    monkeypatch.setattr(sweep, "run_sweep", must_not_run)
    (tmp_path / "taken").mkdir()
    assert cli.main([command, "--out", str(tmp_path / "taken")]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err


def test_sweep_refuses_to_override_what_it_varies(capsys):
    assert cli.main(["sweep", "--set", "spring.damping_N_s_m=50"]) == 2
    assert capsys.readouterr().err.startswith("--set: spring.damping_N_s_m: is what the sweep "
                                              "varies")


def test_codesign_refuses_to_override_a_design_variable(capsys, tmp_path):
    """The design variable would win silently: refused before any work, one line."""
    out = tmp_path / "run"
    assert cli.main(["codesign", "--set", "spring.stiffness_N_m=600", "--out", str(out)]) == 2
    assert capsys.readouterr().err == ("--set: spring.stiffness_N_m: is a design variable: the "
                                       "co-design chooses it within the problem's bounds "
                                       "(change them there)\n")
    assert not out.exists()


def test_exponent_numbers_are_numbers(tmp_path):

    proc = run("simulate", "--duration", "5e-2", "--set", "coil.inductance_H=3.2e-3",
               "--no-plot", "--json", "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["model"]["coil"]["inductance_H"] == 3.2e-3


def test_an_error_caused_by_an_override_names_the_override(tmp_path):
    line = _one_line_error(run("simulate", "--set", "stroke.max_m=0.05", cwd=tmp_path), 2)
    assert "with --set stroke.max_m=0.05: controller.flight_threshold_m: must lie inside" in line


def test_integrator_failure_exits_1_with_its_reason(monkeypatch, capsys, tmp_path):
    def failing(*args, **kwargs):
        raise SolverError('cvodes failed: "CV_TOO_MUCH_WORK". Consult CVODES documentation.')

    monkeypatch.setattr(cli, "simulate", failing)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["simulate"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ['cvodes failed: "CV_TOO_MUCH_WORK". Consult CVODES documentation.']
    assert not (tmp_path / "results").exists()


def test_sweep_command_json_and_files(tmp_path, write_yaml):
    problem = write_yaml({"name": "tiny", "model": str(MODELS / "leap_table1.yaml"),
                          "stiffness_N_m": {"start": 500, "stop": 900, "points": 3},
                          "damping_ratios": [0.1], "duration_s": 2.0}, "tiny.yaml")
    out = tmp_path / "sweep"
    proc = run("sweep", "--problem", str(problem), "--workers", "2", "--out", str(out),
               "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert [p["spring.stiffness_N_m"] for p in result["points"]] == [500, 700, 900]
    assert all(p["status"] == "ok" and p["height_m"] > 0 for p in result["points"])
    best = result["best"][0]
    assert best["spring.damping_ratio"] == 0.1
    assert best["height_m"] == max(p["height_m"] for p in result["points"])
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "sweep.csv", "sweep.png"]


@pytest.mark.parametrize("edit, expected", [
    ({"damping_ratios": []}, "damping_ratios: must have at least 1 entries, got 0"),
    ({"stiffness_N_m": {"start": 900, "stop": 500, "points": 3}},
     "stiffness_N_m.stop: must be >= start (900), got 500"),
    ({"integrator": "lsoda"}, "integrator.method: must be one of cvodes, idas, got 'lsoda'"),
    ({"duraton_s": 1}, "duraton_s: unknown field; did you mean 'duration_s'?"),
])
def test_sweep_bad_problem_is_one_line_and_exit_2(tmp_path, write_yaml, edit, expected):
    data = {"name": "bad", "stiffness_N_m": {"start": 500, "stop": 900, "points": 3},
            "damping_ratios": [0.1], **edit}
    path = write_yaml(data, "bad.yaml")
    line = _one_line_error(run("sweep", "--problem", str(path), cwd=tmp_path), 2)
    assert line == f"{path}: {expected}"


def test_bad_command_line_values_exit_2(tmp_path):
    proc = run("sweep", "--workers", "0", cwd=tmp_path)
    assert proc.returncode == 2 and "must be >= 1" in proc.stderr
    proc = run("simulate", "--duration", "-1", cwd=tmp_path)
    assert proc.returncode == 2 and "must be a finite number > 0" in proc.stderr
    proc = run("simulate", "--duration", "inf", cwd=tmp_path)
    assert proc.returncode == 2 and "must be a finite number > 0" in proc.stderr
    # an unknown option is the command's error, pointing to the command's --help
    assert _one_line_error(run("sweep", "--bogus", cwd=tmp_path), 2) == (
        "leap-opt sweep: unrecognized arguments: --bogus (leap-opt sweep --help lists the "
        "options)")


def test_optimize_writes_profile_manifest_plot_and_json(tmp_path):
    out = tmp_path / "run"
    proc = run("optimize", "--set", "spring.stiffness_N_m=680", "--out", str(out), "--json",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    for key in ("status", "objective", "height_m", "energy_per_hop_J", "period_s",
                "bang_bang_height_m", "replay_height_m", "replay_mode", "solver"):
        assert key in summary
    assert summary["status"] == "optimal" and summary["objective"] == "height"
    assert {"iterations", "wall_time_s", "return_status"} <= set(summary["solver"])
    assert summary["height_m"] >= summary["bang_bang_height_m"]
    assert abs(summary["replay_height_m"] / summary["height_m"] - 1) < 0.02
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "optimize.png",
                                                    "profile.csv"]
    header = (out / "profile.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["time_s", "phase", "voltage_V"] and "current_A" in header
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["solver"]["iterations"] == summary["solver"]["iterations"]
    assert manifest["results"]["height_m"] == summary["height_m"]


def test_optimize_unreachable_height_exits_1_after_writing(tmp_path):
    out = tmp_path / "run"
    proc = run("optimize", "--objective", "energy", "--target-height", "0.5", "--out", str(out),
               cwd=tmp_path)
    line = _one_line_error(proc, 1)
    assert line == "infeasible: no hop reaches 500.00 mm"  # in the summary's unit
    assert "required apex height 500.00 mm" in proc.stdout
    assert (out / "manifest.json").exists()


@pytest.mark.parametrize("args, expected", [
    (["--target-height", "0.03"], "--target-height: objective: a target height needs an energy "
                                  "objective"),
    (["--set", "coil.inductance_H=0"], "--set: coil.inductance_H: must be > 0, got 0"),
    (["--intervals", "15"], "--intervals: intervals: 15 leaves too few for the stance"),
])
def test_optimize_bad_input_is_one_line_and_exit_2(tmp_path, args, expected):
    line = _one_line_error(run("optimize", *args, cwd=tmp_path), 2)
    assert line.startswith(expected)


def test_optimize_bad_problem_file_names_file_and_field(tmp_path, write_yaml):
    path = write_yaml({"name": "x", "intervals": {"stance": 90, "flight_upp": 5}}, "p.yaml")
    line = _one_line_error(run("optimize", "--problem", str(path), cwd=tmp_path), 2)
    assert line == (f"{path}: intervals.flight_upp: unknown field; did you mean 'flight_up'?")
