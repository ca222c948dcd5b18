"""The command line through its installed entry point: outputs, JSON, bad input, exit codes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from leap_opt import SolverError, cli
from leap_opt.cli import commands
from leap_opt.engines.integration import PRECISE_TOLERANCES, Integration, resolve_engine
from leap_opt.studies.sweep import run as sweep_run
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

    monkeypatch.setattr(commands, "simulate", must_not_run)
    monkeypatch.setattr(sweep_run, "run_sweep", must_not_run)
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

    monkeypatch.setattr(commands, "simulate", failing)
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


@pytest.mark.parametrize("args, expected", [
    (["sweep", "--workers", "0"], "leap-opt sweep: argument --workers: must be >= 1, got 0 "
                                  "(leap-opt sweep --help lists the options)"),
    (["simulate", "--duration", "-1"], "leap-opt simulate: argument --duration: must be a "
     "finite number > 0, got -1 (leap-opt simulate --help lists the options)"),
    (["simulate", "--duration", "inf"], "leap-opt simulate: argument --duration: must be a "
     "finite number > 0, got inf (leap-opt simulate --help lists the options)"),
    (["simulate", "--duration", "ten"], "leap-opt simulate: argument --duration: must be a "
     "number, got 'ten' (leap-opt simulate --help lists the options)"),
])
def test_bad_command_line_values_are_one_line_and_exit_2(tmp_path, args, expected):
    """The whole line: the command, the option, what is wrong with the value given."""
    assert _one_line_error(run(*args, cwd=tmp_path), 2) == expected


def test_an_unknown_option_is_the_commands_error(tmp_path):
    """An unknown option is the command's error, pointing to the command's --help."""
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
    # IPOPT starts from the bang-bang orbit: measured +2.8 % above it, replayed to 0.09 %
    # (the code's own open-loop acceptance is 2 %); tests/test_ocp.py has the same hop
    assert summary["height_m"] >= 1.02 * summary["bang_bang_height_m"]
    assert abs(summary["replay_height_m"] / summary["height_m"] - 1) < 5e-3
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "optimize.png",
                                                    "profile.csv"]
    header = (out / "profile.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["time_s", "phase", "voltage_V"] and "current_A" in header
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["solver"]["iterations"] == summary["solver"]["iterations"]
    assert manifest["results"]["height_m"] == summary["height_m"]
    # the hybrid simulator as it ran the bang-bang orbit and the replay, not the request
    assert manifest["inputs"]["problem"]["simulator"]["engine"] == "auto"
    assert summary["solver"] == json.loads(json.dumps(manifest["solver"]))
    assert summary["solver"]["engine"] == resolve_engine(Integration())
    assert (summary["solver"]["rtol"], summary["solver"]["atol"]) == PRECISE_TOLERANCES


def test_optimize_unreachable_height_exits_1_after_writing(tmp_path):
    """What an infeasible solve writes and prints (60 shooting intervals, not the problem's
    167: the path, not the profile, is checked; IPOPT's verdict is the same, in half the time)."""
    out = tmp_path / "run"
    proc = run("optimize", "--objective", "energy", "--target-height", "0.5", "--intervals",
               "60", "--out", str(out), cwd=tmp_path)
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


def test_a_reader_that_goes_away_ends_the_command_quietly(tmp_path):
    """``leap-opt simulate | head -1``: the pipe is closed before the command prints. No
    BrokenPipeError traceback: nothing on stderr but the engine's notice, the status a shell
    reports for a Unix tool that SIGPIPE ended, and the run folder written."""
    reader, writer = os.pipe()
    os.close(reader)  # the reader is gone: every write to the pipe fails with EPIPE
    try:
        proc = subprocess.run([str(LEAP_OPT), "simulate", "--duration", "0.1", "--no-plot",
                               "--out", str(tmp_path / "run")], cwd=tmp_path, stdout=writer,
                              stderr=subprocess.PIPE, text=True, timeout=600)
    finally:
        os.close(writer)
    assert proc.returncode == cli.BROKEN_PIPE_STATUS == 141
    assert error_lines(proc.stderr) == []
    assert (tmp_path / "run" / "manifest.json").exists()


def test_broken_pipe_in_process_returns_its_status(monkeypatch, capsys):
    """The same through :func:`cli.main` (as the entry point calls it), where stdout is not a
    file: no traceback, the status."""
    def closed_pipe(*args, **kwargs):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(commands, "simulate", closed_pipe)
    assert cli.main(["simulate"]) == 141
    assert capsys.readouterr().err == ""


#: The smallest run of every command: its problem file (None: none) and arguments.
SMALL_RUNS = {
    "simulate": (None, ["--duration", "0.2", "--no-plot"]),
    "sweep": ({"name": "s", "axes": [{"path": "spring.stiffness_N_m", "values": [600, 700]}],
               "duration_s": 0.5}, ["--workers", "1"]),
    "codesign": ({"name": "c", "damping_ratios": [0.1], "bracket_points": 3,
                  "design": [{"path": "spring.stiffness_N_m", "min": 650, "max": 750,
                              "tolerance": 20}]}, ["--workers", "1"]),
    "compare-controllers": ({"name": "k", "controllers": ["bang-bang"], "duration_s": 0.5},
                            ["--workers", "1"]),
    "calibrate": ({"name": "bench", "fields": [{"path": "coil.force_constant_N_A", "min": 1,
                                                "max": 9, "start": 2}],
                   "data": [{"kind": "force_sensor", "file": "f.csv", "sd": {"force_N": 0.05},
                             "sensor_gain_A_V": 5.4}]}, []),
    "export": ({"name": "e", "controllers": ["sampled-bang-bang"]},
               ["--controller", "sampled-bang-bang", "--check-duration", "0.5"]),
}


@pytest.mark.parametrize("command", list(SMALL_RUNS))
def test_every_command_names_the_engine_that_ran_and_its_tolerances(tmp_path, write_yaml,
                                                                   command):
    """``--json`` and the manifest both carry the same ``solver``: the engine that ran (never
    the request ``auto``), the method and the tolerances used (numbers, never the unset
    ``null``); the optimal hop is checked in its own test. Asked for the CasADi engine with
    a tolerance of its own, the command reports exactly that."""
    problem, extra = SMALL_RUNS[command]
    args = [*extra, "--engine", "casadi", "--rtol", "2e-6"]
    if problem is not None:
        (tmp_path / "f.csv").write_text("sensor_voltage_V,force_N\n0.1,2.9\n0.2,5.7\n0.3,8.6\n")
        args += ["--problem", str(write_yaml(problem, "p.yaml"))]
    out = tmp_path / "run"
    proc = run(command, *args, "--out", str(out), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    solver = json.loads(proc.stdout)["solver"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert solver == json.loads(json.dumps(manifest["solver"]))
    assert solver["engine"] == "casadi" and solver["method"] == "cvodes"
    assert solver["rtol"] == 2e-6 and isinstance(solver["atol"], float) and solver["atol"] > 0
    # the files as absolute paths, the problem's and the model's alike
    assert manifest["inputs"]["model_file"] == str(MODELS / "leap_table1.yaml")
    if problem is not None:
        assert manifest["inputs"]["problem_file"] == str(tmp_path / "p.yaml")


def test_auto_names_the_engine_it_chose(tmp_path):
    """``auto`` is a request: what ran is the compiled engine where it builds, else the
    CasADi one (as the library resolves it)."""
    out = tmp_path / "run"
    proc = run("simulate", "--duration", "0.2", "--no-plot", "--out", str(out), "--json",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    ran = resolve_engine(Integration())
    assert json.loads(proc.stdout)["solver"]["engine"] == ran
    assert json.loads((out / "manifest.json").read_text())["solver"]["engine"] == ran


def test_a_manifest_refuses_a_solver_that_does_not_say_what_ran():
    """The one place every command's solver passes: the request (``auto``, unset tolerances)
    is refused, the settings that ran are recorded with the statistics after them, and a
    statistic may not hide a setting."""
    from leap_opt.io import manifest, solver_record

    with pytest.raises(ValueError, match="names the engine that ran"):
        manifest("x", {}, solver_record(Integration()), [])
    ran = Integration(engine="casadi", rtol=1e-6, atol=1e-8)
    solver = manifest("x", {}, solver_record(ran, steps=3), [])["solver"]
    assert list(solver)[:4] == ["engine", "method", "rtol", "atol"]
    assert (solver["engine"], solver["rtol"], solver["atol"], solver["steps"]) == (
        "casadi", 1e-6, 1e-8, 3)
    with pytest.raises(ValueError, match="statistics method would hide the integration's"):
        solver_record(ran, method="least squares")


def test_resume_says_what_is_wrong_with_the_folder(capsys, tmp_path):
    """A file, a missing folder and a folder without a manifest: each its own one line."""
    (tmp_path / "README.md").write_text("not a run\n")
    (tmp_path / "empty").mkdir()
    for name, message in (("README.md", "not a folder"), ("missing", "no such folder"),
                          ("empty", "is not a run folder (no manifest.json)")):
        assert cli.main(["sweep", "--resume", str(tmp_path / name)]) == 2
        assert error_lines(capsys.readouterr().err) == [f"{tmp_path / name}: {message}"]
    # refused before the engine is chosen: not even the CasADi engine's notice
    proc = run("sweep", "--resume", "README.md", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr == "README.md: not a folder\n"


def test_a_resumed_sweep_says_how_many_points_it_kept_and_computed(tmp_path, write_yaml):
    """A study stopped after one of its three points (its table cut to that row, its manifest
    marked incomplete): the resumed run keeps that row and computes the other two, and says
    so, in --json and in the summary."""
    problem = write_yaml({"name": "s", "axes": [{"path": "spring.stiffness_N_m",
                                                 "values": [600, 700, 800]}],
                          "duration_s": 0.5}, "s.yaml")
    out = tmp_path / "run"
    first = run("sweep", "--problem", str(problem), "--workers", "1", "--out", str(out),
                cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    whole = (out / "sweep.csv").read_text()

    def stop_after_one_point() -> None:
        (out / "sweep.csv").write_text("".join(whole.splitlines(keepends=True)[:2]))
        record = json.loads((out / "manifest.json").read_text())
        (out / "manifest.json").write_text(json.dumps({**record, "status": "incomplete"}))

    stop_after_one_point()
    resumed = run("sweep", "--problem", str(problem), "--workers", "1", "--resume", str(out),
                  "--json", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads(resumed.stdout)["resumed"] == {"kept": 1, "computed": 2}
    stop_after_one_point()
    resumed = run("sweep", "--problem", str(problem), "--workers", "1", "--resume", str(out),
                  cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert f"  resumed {out}: 1 of 3 points kept, 2 computed\n" in resumed.stdout
