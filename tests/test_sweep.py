"""Studies: the paper's Fig. 4 shape, grids over any fields, Monte Carlo samples, failures,
and runs that are stopped, killed and resumed."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import PROBLEMS, error_lines

from leap_opt import InputError, SolverError, load_model
from leap_opt.engines.integration import compiled_engine_problem
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.analysis.orbit import periodic_orbit
from leap_opt.errors import Interrupted
from leap_opt.schema import build
from leap_opt.status import Status
from leap_opt.studies.sweep import (Axis, Samples, StiffnessGrid, SweepProblem, Uncertain,
                                    load_sweep_problem, run_sweep)
from leap_opt.studies.sweep import run as sweep_run

LEAP_OPT = Path(sys.executable).with_name("leap-opt")


def fig4(grid: StiffnessGrid, ratios: tuple[float, ...], **options) -> SweepProblem:
    return SweepProblem("fig4", stiffness_N_m=grid, damping_ratios=ratios, **options)


def test_the_fig4_file_is_two_axes_in_the_papers_order():
    problem, _ = load_sweep_problem()
    assert problem.fields == ["spring.stiffness_N_m", "spring.damping_ratio"]
    points = problem.points(load_model())
    assert points.shape == (303, 2)
    ks = np.linspace(200, 2000, 101)
    expected = [(k, z) for z in (0.0, 0.05, 0.10) for k in ks]  # damping ratio major
    np.testing.assert_array_equal(points, np.array(expected))


def test_axes_take_values_ranges_and_log_spacing():
    axes = (Axis("coil.max_voltage_V", values=(12.0, 22.2)),
            Axis("ground.stiffness_N_m", start=1e3, stop=1e5, points=3, spacing="log"))
    problem = SweepProblem("grid", axes=axes)
    points = problem.points(load_model())
    np.testing.assert_allclose(points, [[12, 1e3], [22.2, 1e3], [12, 1e4], [22.2, 1e4],
                                        [12, 1e5], [22.2, 1e5]])


@pytest.mark.parametrize("data, field, message", [
    ({"axes": [{"path": "coil.max_voltage_V"}]}, "axes[0].values", "give values, or start"),
    ({"axes": [{"path": "coil.max_voltage_V", "values": [1], "start": 1}]}, "axes[0].values",
     "not both"),
    ({"axes": [{"path": "coil.max_voltage_V", "start": 0, "stop": 3, "points": 3,
                "spacing": "log"}]}, "axes[0].start", "log spacing"),
    ({"axes": [{"path": "torso_mass_kg", "values": [1]}, {"path": "torso_mass_kg",
                                                          "values": [2]}]},
     "axes", "appears twice"),
    ({}, "axes", "give axes"),
    ({"samples": {"count": 3, "fields": [{"path": "torso_mass_kg",
                                          "distribution": "normal"}]}},
     "samples.fields[0].std", "exactly one of std and relative_std"),
    ({"samples": {"count": 3, "fields": [{"path": "torso_mass_kg", "distribution": "uniform",
                                          "low": 1, "high": 2, "sigma": 1}]}},
     "samples.fields[0].sigma", "not a parameter of a uniform"),
])
def test_bad_studies_name_the_field(data, field, message):
    with pytest.raises(InputError) as caught:
        build(SweepProblem, {"name": "bad", **data}, "study.yaml")
    assert caught.value.field == field and message in caught.value.message


def test_samples_are_seeded_and_a_latin_hypercube_fills_every_stratum():
    """The same seed gives the same samples; in a Latin hypercube each field's n samples fall
    one in each of its n equal-probability strata (here uniform fields: equal widths)."""
    fields = (Uncertain("torso_mass_kg", "uniform", low=1.0, high=2.0),
              Uncertain("coil.force_constant_N_A", "uniform", low=4.0, high=6.0))
    model = load_model()
    lhs = Samples(50, fields, seed=3, design="latin-hypercube")
    table = lhs.table(model)
    np.testing.assert_array_equal(table, lhs.table(model))
    assert not np.array_equal(table, Samples(50, fields, seed=4, design="latin-hypercube")
                              .table(model))
    for column, (low, high) in zip(table.T, ((1.0, 2.0), (4.0, 6.0))):
        strata = np.floor((column - low) / (high - low) * 50).astype(int)
        assert sorted(strata) == list(range(50))


def test_sampled_distributions_have_their_moments():
    """Normal draws (relative_std about the model's value) and lognormal ones (median the
    model's value) against their analytic mean, spread and median, 20,000 draws."""
    model = load_model()
    fields = (Uncertain("torso_mass_kg", "normal", relative_std=0.1),
              Uncertain("ground.stiffness_N_m", "lognormal", sigma=0.3))
    table = Samples(20_000, fields, seed=1).table(model)
    m1, kg = model.torso_mass_kg, model.ground.stiffness_N_m
    assert table[:, 0].mean() == pytest.approx(m1, rel=3e-3)
    assert table[:, 0].std() == pytest.approx(0.1 * m1, rel=3e-2)
    assert np.median(table[:, 1]) == pytest.approx(kg, rel=1e-2)
    assert np.log(table[:, 1]).std() == pytest.approx(0.3, rel=3e-2)


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(monkeypatch):
    real = sweep_run.simulate

    def flaky(model, **kwargs):
        if model.spring.stiffness_N_m == 700:
            raise SolverError('cvodes failed: "CV_CONV_FAILURE"')
        return real(model, **kwargs)

    monkeypatch.setattr(sweep_run, "simulate", flaky)
    problem = fig4(StiffnessGrid(600, 800, 3), (0.1,), duration_s=1.0)
    result = run_sweep(problem, load_model(), workers=1)
    assert result.column("spring.stiffness_N_m").tolist() == [600, 700, 800]
    assert result.column("status").tolist() == ["ok", "failed", "ok"]
    assert result.points[1].message == 'cvodes failed: "CV_CONV_FAILURE"'
    assert np.isnan(result.points[1].height_m) and result.failures == 1
    assert result.best()[0]["spring.stiffness_N_m"] in (600, 800)


def test_an_invalid_sample_is_a_failed_point():
    """A normal draw of a mass can be negative: that point fails, the others run."""
    fields = (Uncertain("torso_mass_kg", "normal", mean=0.05, std=0.1),)
    problem = SweepProblem("negative masses", samples=Samples(6, fields, seed=0),
                           duration_s=1.0)
    result = run_sweep(problem, load_model(), workers=1)
    masses = result.column("torso_mass_kg")
    for mass, point in zip(masses, result.points):
        if mass <= 0:
            assert point.status == Status.FAILED
            assert point.message.startswith("invalid point: torso_mass_kg: must be > 0")
        else:
            assert point.status == Status.OK
    assert (masses <= 0).any() and (masses > 0).any()


@pytest.mark.parametrize("axis, entry", [
    ({"start": -300, "stop": 900, "points": 5}, "axes[0].start"),
    ({"start": 300, "stop": -900, "points": 5}, "axes[0].stop"),
    ({"values": [300, 0.0]}, "axes[0].values[1]"),
])
def test_a_grid_axis_outside_its_fields_domain_is_bad_input(tmp_path, write_yaml, axis, entry):
    """A grid value the model schema refuses (a stiffness <= 0) exits 2 with one line naming
    the file and the entry, before any work (no results folder), as ``--set`` of it does."""
    problem = write_yaml({"name": "negative spring",
                          "axes": [{"path": "spring.stiffness_N_m", **axis}]}, "study.yaml")
    out = tmp_path / "out"
    run = subprocess.run([str(LEAP_OPT), "sweep", "--problem", str(problem), "--out", str(out)],
                         cwd=tmp_path, capture_output=True, text=True)
    assert run.returncode == 2, run.stderr
    (line,) = error_lines(run.stderr)
    bad = axis["values"][1] if "values" in axis else axis[entry.rpartition(".")[2]]
    assert line == f"{problem}: {entry}: spring.stiffness_N_m: must be > 0, got {bad:g}"
    assert not out.exists()


def test_parallel_and_serial_sweeps_agree():
    problem = fig4(StiffnessGrid(500, 900, 3), (0.0, 0.1), duration_s=2.0)
    serial = run_sweep(problem, load_model(), workers=1)
    parallel = run_sweep(problem, load_model(), workers=2)
    assert [p.values for p in parallel.points] == \
        [(k, z) for z in (0.0, 0.1) for k in (500, 700, 900)]
    assert [p.height_m for p in serial.points] == [p.height_m for p in parallel.points]


def test_the_best_of_each_slice_and_a_samples_distribution():
    """best() is the highest point along the first axis of every combination of the others;
    distribution() counts, quantiles and the probability of the required height."""
    axes = (Axis("spring.stiffness_N_m", values=(500.0, 700.0, 900.0)),
            Axis("coil.max_voltage_V", values=(18.0, 22.2)))
    result = run_sweep(SweepProblem("map", axes=axes, duration_s=2.0), load_model(), workers=1)
    for volts in (18.0, 22.2):
        mine = [p for p in result.points if p.values[1] == volts]
        top = max(mine, key=lambda p: p.height_m)
        assert {"coil.max_voltage_V": volts, "spring.stiffness_N_m": top.values[0],
                "height_m": top.height_m} in result.best()
    fields = (Uncertain("coil.max_voltage_V", "uniform", low=15.0, high=22.2),)
    problem = SweepProblem("mc", samples=Samples(8, fields, seed=5), duration_s=2.0,
                           required_height_m=0.02)
    sampled = run_sweep(problem, load_model(), workers=1)
    d = sampled.distribution()
    heights = sampled.column("height_m")
    assert d["ok"] == 8 and d["mean_m"] == pytest.approx(heights.mean())
    assert d["quantiles_m"]["0.5"] == pytest.approx(np.median(heights))
    k = int((heights >= 0.02).sum())
    assert d["probability"] == k / 8
    low, high = d["probability_95"]
    assert low <= k / 8 <= high and 0 <= low and high <= 1
    assert sampled.best() == []


def test_a_stopped_study_resumes_to_the_same_table():
    """Ctrl-C after the second of five batches: the finished points are kept (handed out as
    they finished), and resuming with them ends with the uninterrupted run's points."""
    problem = fig4(StiffnessGrid(500, 900, 5), (0.05, 0.1), duration_s=2.0)
    model = load_model()
    whole = run_sweep(problem, model, workers=1)
    kept = []

    def stop_after_two(points):
        kept.extend(points)
        if len(kept) >= 8:
            raise KeyboardInterrupt

    with pytest.raises(Interrupted):
        run_sweep(problem, model, workers=1, on_points=stop_after_two)
    assert len(kept) == 8
    resumed = run_sweep(problem, model, workers=1, done=kept)
    assert [(p.index, p.values, p.height_m, p.status) for p in resumed.points] == \
        [(p.index, p.values, p.height_m, p.status) for p in whole.points]


@pytest.mark.slow
def test_fig4_optima_are_the_orbits_and_move_softer_with_damping():
    """Fig. 4's shape: interior optima, softer springs and lower hops for more damping, on a
    40 N/m grid over the interesting range. What is known exactly is checked against an
    independent route, the periodic orbit (no simulation): at each grid optimum and its two
    neighbours the orbit's heights peak at the same spring (the neighbours are 2 to 4 % lower),
    and the simulated height is the orbit's (at the default tolerances; measured on the compiled
    engine 4.0e-4 undamped, where 10 s have not quite settled, 3.7e-5 at 5 %, 5.9e-6 at 10 %:
    bound 1e-3; on the CasADi engine 2.3e-3, 1.3e-3 and 9.8e-4: bound 5e-3). The paper's
    number is a comparison, not a pass band: its 10 % damping curve peaks near 600 N/m; this
    model's grid optimum is 680 N/m (the co-design's, to 1 N/m: 681 N/m; Table I's model, not
    the calibrated hardware one, which ``test_calibration`` checks against its targets)."""
    grid = StiffnessGrid(400, 1400, 26)
    result = run_sweep(fig4(grid, (0.0, 0.05, 0.10)), load_model())
    assert result.failures == 0
    agreement = 1e-3 if compiled_engine_problem() is None else 5e-3
    best = {row["spring.damping_ratio"]: row for row in result.best()}
    spacing = (grid.stop - grid.start) / (grid.points - 1)
    for ratio, row in best.items():  # interior optima, not the edge of the grid
        k = row["spring.stiffness_N_m"]
        assert 400 < k < 1400
        orbits = [periodic_orbit(load_model().with_spring(k + d, ratio), gradient_fields=())
                  for d in (-spacing, 0.0, spacing)]
        heights = [o.apex_height_m for o in orbits]
        assert heights[1] > max(heights[0], heights[2]), (ratio, heights)
        assert row["height_m"] == pytest.approx(heights[1], rel=agreement), ratio
    k = {z: row["spring.stiffness_N_m"] for z, row in best.items()}
    assert k[0.0] > k[0.05] > k[0.10]
    assert best[0.0]["height_m"] > best[0.05]["height_m"] > best[0.10]["height_m"] > 0.03


# --- the command line: files, resume, kill, Ctrl-C -------------------------------------------

def _study_file(write_yaml, points: int, duration: float = 10.0) -> Path:
    return write_yaml({"name": "kill me", "model": str(PROBLEMS.parent / "models" /
                                                       "leap_table1.yaml"),
                       "axes": [{"path": "spring.stiffness_N_m", "start": 400, "stop": 1200,
                                 "points": points}], "duration_s": duration}, "study.yaml")


def _rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "sweep.csv").open() as f:
        return list(csv.DictReader(f))


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    """A process that exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _all_gone(pids: list[int], within_s: float) -> bool:
    """Whether every process of ``pids`` has ended within ``within_s`` seconds from now."""
    deadline = time.monotonic() + within_s
    while any(_alive(pid) for pid in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([str(LEAP_OPT), *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_rows(folder: Path, proc: subprocess.Popen, at_least: int) -> int:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        rows = len(_rows(folder)) if (folder / "sweep.csv").exists() else 0
        if rows >= at_least:
            return rows
        assert proc.poll() is None, "the study finished before it could be stopped"
        time.sleep(0.02)
    raise AssertionError("no rows appeared")


@pytest.fixture(scope="module")
def slow_enough() -> int:
    """Points for a study of a few seconds on this machine's engine (the compiled one does a
    10-s trial in ~15 ms, the CasADi one in 0.3 to 0.8 s: on two workers 600 points last ~5 s,
    20 points 3 to 8 s; stopped after 8 rows, either is in the middle of its work)."""
    return 600 if compiled_engine_problem() is None else 20


@pytest.mark.slow
def test_a_killed_study_leaves_no_workers_and_resumes(tmp_path, write_yaml, slow_enough):
    """kill -9 of the command in the middle: its workers exit within a few seconds, the
    folder keeps the finished rows (no partial line), and the same command with --resume ends
    with the table of an uninterrupted run (an --out elsewhere is refused)."""
    problem = _study_file(write_yaml, slow_enough)
    out = tmp_path / "killed"
    proc = _start(["sweep", "--problem", str(problem), "--workers", "2", "--out", str(out)],
                  tmp_path)
    _wait_for_rows(out, proc, 8)
    workers = _children(proc.pid)
    assert len(workers) >= 2
    proc.kill()
    proc.communicate()
    assert _all_gone(workers, within_s=5.0), "a worker outlived its parent"
    kept = _rows(out)
    assert 8 <= len(kept) < slow_enough
    assert json.loads((out / "manifest.json").read_text())["status"] == "running"

    elsewhere = subprocess.run([str(LEAP_OPT), "sweep", "--problem", str(problem), "--out",
                                str(tmp_path / "other"), "--resume", str(out)], cwd=tmp_path,
                               capture_output=True, text=True)
    assert elsewhere.returncode == 2
    assert error_lines(elsewhere.stderr) == [f"--out: {tmp_path / 'other'}: --resume continues "
                                             f"{out}: give one folder"]
    # the same command with --resume added, as Ctrl-C's line advises
    done = subprocess.run([str(LEAP_OPT), "sweep", "--problem", str(problem), "--out",
                           str(out), "--resume", str(out), "--json"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    whole = subprocess.run([str(LEAP_OPT), "sweep", "--problem", str(problem), "--out",
                            str(tmp_path / "whole")], cwd=tmp_path, capture_output=True,
                           text=True)
    assert whole.returncode == 0, whole.stderr

    def table(folder):
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in _rows(folder)]

    assert table(out) == table(tmp_path / "whole")
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"


@pytest.mark.slow
@pytest.mark.parametrize("where", [["--workers", "2"], ["--scheduler", "local"]],
                         ids=["local pool", "local Dask cluster"])
def test_ctrl_c_stops_the_study_with_one_line(tmp_path, write_yaml, slow_enough, where):
    """SIGINT to the process group, as a terminal sends it, twice: the command ends with exit
    status 130 and one line, no traceback, no worker left, the folder marked incomplete with
    the rows it finished. The margins are what a loaded 2-core machine meets (15 s to exit,
    10 s for the workers); how fast it stops is ``benchmarks/bench_interrupt.py``'s to measure
    (within a second or two on an idle machine). The study has ten times the points it needs
    to outlast the few rows it is stopped after."""
    if where[0] == "--scheduler" and os.environ.get("CI") != "true":
        pytest.importorskip("distributed")
    problem = _study_file(write_yaml, 10 * slow_enough)
    out = tmp_path / "stopped"
    proc = _start(["sweep", "--problem", str(problem), *where, "--out", str(out)], tmp_path)
    _wait_for_rows(out, proc, 8)
    workers = _children(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)
    stopped = time.monotonic()
    time.sleep(0.05)
    try:
        os.killpg(proc.pid, signal.SIGINT)  # a second Ctrl-C must not hang it
    except ProcessLookupError:
        pass
    _, stderr = proc.communicate(timeout=30)
    took = time.monotonic() - stopped
    assert proc.returncode == 130 and took < 15.0, (took, stderr)
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    (line,) = error_lines(stderr)
    assert line.startswith("interrupted: kept ") and "--resume" in line
    record = json.loads((out / "manifest.json").read_text())
    assert record["status"] == "incomplete"
    assert _all_gone(workers, within_s=10.0)  # the workers, and helpers that watch the parent
    assert all(row["status"] == "ok" for row in _rows(out))  # no interrupt recorded as failure


def test_resume_refuses_another_problem_or_a_complete_folder(tmp_path, write_yaml):
    problem = _study_file(write_yaml, 2, duration=1.0)
    out = tmp_path / "done"
    first = subprocess.run([str(LEAP_OPT), "sweep", "--problem", str(problem), "--out",
                            str(out)], cwd=tmp_path, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    record = json.loads((out / "manifest.json").read_text())
    record["status"] = "incomplete"
    (out / "manifest.json").write_text(json.dumps(record))
    other = subprocess.run([str(LEAP_OPT), "sweep", "--problem", str(problem), "--set",
                            "torso_mass_kg=1.2", "--resume", str(out)], cwd=tmp_path,
                           capture_output=True, text=True)
    assert other.returncode == 2
    (line,) = error_lines(other.stderr)
    assert line.startswith(f"--resume: {out}: ran another model (torso_mass_kg differs)")
    record["status"] = "complete"
    (out / "manifest.json").write_text(json.dumps(record))
    again = subprocess.run([str(LEAP_OPT), "sweep", "--problem", str(problem), "--resume",
                            str(out)], cwd=tmp_path, capture_output=True, text=True)
    assert again.returncode == 2
    assert error_lines(again.stderr) == [f"{out}: is complete: there is nothing to resume"]


def test_the_shipped_studies_are_valid():
    model = load_model()
    for name, fields in (("stiffness_voltage.yaml", 2), ("monte_carlo.yaml", 4)):
        problem, _ = load_sweep_problem(PROBLEMS / name)
        assert len(problem.fields) == fields
        assert len(problem.points(model)) > 100
    mc, _ = load_sweep_problem(PROBLEMS / "monte_carlo.yaml")
    assert mc.required_height_m and not math.isnan(mc.required_height_m)


def test_a_simulated_points_period_and_energy_are_the_periodic_orbits():
    """Oracle for the columns beside the height: at a spring with a stable period-1 orbit, the
    simulated steady period and energy per hop are the orbit's, and the orbit method reports
    the orbit itself."""
    axes = (Axis("spring.stiffness_N_m", values=(681.0,)),)
    model = load_model()
    orbit = periodic_orbit(with_fields(model, {"spring.stiffness_N_m": 681.0}),
                           gradient_fields=())
    assert orbit.stable
    (simulated,) = run_sweep(SweepProblem("one", axes=axes, duration_s=10.0), model).points
    # the simulation's tolerances (rtol 1e-4) bound the agreement
    assert simulated.period_s == pytest.approx(orbit.period_s, rel=5e-4)
    assert simulated.energy_per_hop_J == pytest.approx(orbit.electrical_energy_per_hop_J,
                                                       rel=2e-3)
    (solved,) = run_sweep(SweepProblem("one", axes=axes, method="orbit"), model).points
    assert solved.height_m == pytest.approx(orbit.apex_height_m, rel=1e-9)
    assert solved.energy_per_hop_J == pytest.approx(orbit.electrical_energy_per_hop_J, rel=1e-9)
    assert solved.floquet_multiplier == pytest.approx(np.abs(orbit.floquet_multipliers).max())
