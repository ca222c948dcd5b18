"""Studies on a Dask cluster: a real scheduler and worker processes on localhost give the local
pool's points bit for bit, survive a worker killed in the middle, and a missing Dask is a
one-line answer."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import signal
import subprocess
import sys

import pytest
from conftest import MODELS, error_lines

from leap_opt import load_model
from leap_opt.engines.integration import compiled_engine_problem
from leap_opt.studies.sweep import Axis, SweepProblem, run_sweep

if os.environ.get("CI") != "true":  # CI installs the test extra, Dask included: never skipped
    pytest.importorskip("distributed")
from distributed import Client, LocalCluster  # noqa: E402

#: Points of a study that keeps two workers busy for a few seconds on this machine's engine.
BUSY_POINTS = 300 if compiled_engine_problem() is None else 16


@pytest.fixture(scope="module")
def cluster():
    """A scheduler and two single-threaded worker processes (each with a nanny that restarts
    it if it dies) on localhost, for the module's tests."""
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as local:
        with Client(local) as client:
            yield local.scheduler_address, client


def table(points):
    """Every reported value of every point, bit for bit (the time each took apart; ``repr``
    writes a float's every bit, and a NaN equals itself)."""
    return [repr(dataclasses.replace(p, wall_time_s=0.0)) for p in points]


@pytest.mark.parametrize("method", ["simulate", "orbit"])
def test_a_cluster_gives_the_local_pools_points_bit_for_bit(cluster, method):
    address, _ = cluster
    problem = SweepProblem("grid", axes=(
        Axis("spring.stiffness_N_m", start=450.0, stop=1100.0, points=7),
        Axis("spring.damping_ratio", values=(0.05, 0.1))), duration_s=3.0, method=method)
    model = load_model()
    local = run_sweep(problem, model, workers=2)
    remote = run_sweep(problem, model, scheduler=address)
    assert remote.failures == 0 and remote.workers == 2
    assert table(remote.points) == table(local.points)


@pytest.mark.slow
def test_a_worker_killed_in_the_middle_loses_nothing(cluster):
    """kill -9 of a worker process once the first points are in: its tasks run again on the
    other worker (or on the one its nanny restarts), and every point arrives once."""
    address, client = cluster
    problem = SweepProblem("busy", axes=(
        Axis("spring.stiffness_N_m", start=400.0, stop=1200.0, points=BUSY_POINTS),),
        duration_s=10.0)
    model = load_model()
    pids = list(client.run(os.getpid).values())
    arrived: list[int] = []

    def kill_one(points):
        if not arrived:
            os.kill(pids[0], signal.SIGKILL)
        arrived.extend(p.index for p in points)

    remote = run_sweep(problem, model, scheduler=address, on_points=kill_one)
    assert sorted(arrived) == list(range(BUSY_POINTS))  # each point delivered once
    assert pids[0] not in client.run(os.getpid).values()  # it died (and was replaced)
    local = run_sweep(problem, model, workers=2)
    assert table(remote.points) == table(local.points)


def test_the_problem_files_local_scheduler_runs_a_cluster_for_the_command(tmp_path,
                                                                           write_yaml):
    study = {"name": "on dask", "model": str(MODELS / "leap_table1.yaml"),
             "axes": [{"path": "spring.stiffness_N_m", "start": 500, "stop": 900,
                       "points": 5}], "duration_s": 2.0}
    leap_opt = [sys.executable, "-m", "leap_opt"]
    pooled = subprocess.run([*leap_opt, "sweep", "--problem", str(write_yaml(study, "a.yaml")),
                             "--workers", "2", "--out", str(tmp_path / "pool"), "--json"],
                            capture_output=True, text=True)
    assert pooled.returncode == 0, pooled.stderr
    on_dask = subprocess.run([*leap_opt, "sweep", "--problem",
                              str(write_yaml({**study, "scheduler": "local"}, "b.yaml")),
                              "--out", str(tmp_path / "dask"), "--json"],
                             capture_output=True, text=True)
    assert on_dask.returncode == 0, on_dask.stderr
    assert error_lines(on_dask.stderr) == []  # no log lines from the cluster

    def heights(stdout):
        return [(p["spring.stiffness_N_m"], p["height_m"]) for p in json.loads(stdout)["points"]]

    assert heights(on_dask.stdout) == heights(pooled.stdout)
    record = json.loads((tmp_path / "dask" / "manifest.json").read_text())
    assert record["solver"]["scheduler"] == "local" and record["status"] == "complete"


def test_without_dask_a_scheduler_is_one_line_and_exit_2(tmp_path, write_yaml):
    """Dask hidden from the command (as where it is not installed): exit 2, how to install it,
    and no folder left behind."""
    study = write_yaml({"name": "s", "axes": [{"path": "spring.stiffness_N_m",
                                              "values": [600, 700]}], "duration_s": 1.0})
    hide = ("import sys; sys.modules['distributed'] = None; from leap_opt.cli import main; "
            "sys.exit(main())")
    out = tmp_path / "none"
    proc = subprocess.run([sys.executable, "-c", hide, "sweep", "--problem", str(study),
                           "--scheduler", "local", "--out", str(out)], capture_output=True,
                          text=True)
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()  # before the engine is chosen: not even its notice
    assert line.startswith("--scheduler: needs Dask's distributed scheduler: pip install")
    assert "leap-opt[dask]" in line
    assert not out.exists()


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path, write_yaml):
    study = write_yaml({"name": "s", "axes": [{"path": "spring.stiffness_N_m",
                                              "values": [600]}], "duration_s": 1.0})
    proc = subprocess.run([sys.executable, "-m", "leap_opt", "sweep", "--problem", str(study),
                           "--scheduler", "not an address", "--out", str(tmp_path / "x")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    (line,) = error_lines(proc.stderr)
    assert line.startswith("--scheduler: cannot reach the Dask scheduler at not an address")
