"""Benchmark design studies: points per second on the local pool and through Dask, in one run.

Usage::

    python benchmarks/bench_studies.py [--quick] [--json FILE] [--repeats N] [--sample N]

For each shipped study (``problems/stiffness_voltage.yaml``: 779 10-s simulations;
``problems/monte_carlo.yaml``: 400 periodic orbits) the ``leap-opt sweep`` command runs whole,
``--repeats`` times (medians):

* on the local pool (``--workers`` = this machine's cores),
* with ``--scheduler local`` (the command starts a ``LocalCluster`` of as many single-threaded
  worker processes, and ends it),
* on a Dask cluster that is already running (a scheduler and as many worker processes on
  localhost, started by this script before the runs: what a user's cluster looks like).

It prints the points per second of each (from the work time the command reports, and whole),
and, for the simulated study, the plain scipy baseline's rate (``scipy_baseline``: solve_ivp
LSODA, one core, on ``--sample`` points of the map) with the ratio. This is a benchmark, not a
test.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import scipy_baseline as baseline  # benchmarks/ is the script's folder, first on sys.path

import bench_common  # benchmarks/ is the script's folder, first on sys.path
import leap_opt
from leap_opt.engines.integration import SIMULATION_TOLERANCES
from leap_opt.io import shipped_file
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.studies.pool import default_workers
from leap_opt.studies.sweep import load_sweep_problem, study_model

LEAP_OPT = Path(sys.executable).with_name("leap-opt")
STUDIES = ("stiffness_voltage.yaml", "monte_carlo.yaml")


def run_study(problem: Path, where: list[str], folder: Path) -> tuple[float, dict[str, Any]]:
    """Wall time of one whole ``leap-opt sweep`` with ``--json``, and its JSON."""
    out = folder / f"run-{time.monotonic_ns()}"
    started = time.perf_counter()
    done = subprocess.run([str(LEAP_OPT), "sweep", "--problem", str(problem), *where, "--json",
                           "--out", str(out)], capture_output=True, text=True, cwd=folder)
    elapsed = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"sweep {problem.name} {' '.join(where)}: {done.stderr.strip()}")
    return elapsed, json.loads(done.stdout)


def bench_places(studies: list[Path], repeats: int, address: str) -> dict[str, Any]:
    """Each study at each place, whole and as its work time; points per second."""
    places = {"local pool": ["--workers", str(default_workers())],
              "--scheduler local": ["--scheduler", "local"],
              "running Dask cluster": ["--scheduler", address]}
    found: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as scratch:
        for study in studies:
            for place, where in places.items():
                walls, works, points = [], [], 0
                for _ in range(repeats):
                    wall, summary = run_study(study, where, Path(scratch))
                    walls.append(wall)
                    works.append(summary["wall_time_s"])
                    points = len(summary["points"])
                wall, work = statistics.median(walls), statistics.median(works)
                found[f"{study.stem} on {place}"] = {
                    "points": points, "whole_s": wall, "work_s": work,
                    "points_per_s": points / work, "points_per_s_whole": points / wall,
                    "whole_all_s": walls, "work_all_s": works}
    return found


def bench_baseline(sample: int) -> dict[str, Any]:
    """The scipy trial's rate, serially, on ``sample`` points spread over the simulated map."""
    problem, path = load_sweep_problem(shipped_file("problems", STUDIES[0]))
    model = study_model(problem, leap_opt.load_model())
    grid = problem.points(model)
    picks = grid[[int((i + 0.5) * len(grid) / sample) for i in range(sample)]]
    rtol, atol = SIMULATION_TOLERANCES
    elapsed = [bench_common.timed(baseline.steady_state_height,
                                  with_fields(model, dict(zip(problem.fields, values))),
                                  problem.duration_s, rtol, atol)[0] for values in picks]
    return {"sampled_points": sample, "mean_point_s": statistics.mean(elapsed),
            "points_per_s": 1.0 / statistics.mean(elapsed)}


def main(argv: list[str] | None = None) -> int:
    parser = bench_common.parser(__doc__.splitlines()[0], "runs of each study (3; quick 1)")
    parser.add_argument("--sample", type=int, help="baseline points (12; quick 3)")
    args = parser.parse_args(argv)
    try:
        from distributed import LocalCluster
    except ImportError:
        print("Dask is not installed: pip install 'leap-opt[dask]'", file=sys.stderr)
        return 1
    repeats = args.repeats or (1 if args.quick else 3)
    workers = default_workers()
    print(f"leap-opt {leap_opt.__version__}, Python {platform.python_version()}, "
          f"{os.cpu_count()} CPUs ({workers} workers), load average "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}; measured tree "
          f"{bench_common.source_state()}{'; QUICK smoke run' if args.quick else ''}\n")
    studies = [shipped_file("problems", name) for name in STUDIES]
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster:
        places = bench_places(studies, repeats, cluster.scheduler_address)
    scipy = bench_baseline(args.sample or (3 if args.quick else 12))

    print(f"studies, whole commands, medians of {repeats}; points per second of the work "
          f"(and of the whole command):")
    for key, row in places.items():
        print(f"    {key:48} {row['points']:4} points: work {row['work_s']:6.2f} s, whole "
              f"{row['whole_s']:6.2f} s: {row['points_per_s']:6.1f} points/s "
              f"({row['points_per_s_whole']:.1f} whole)")
    local = places[f"{Path(STUDIES[0]).stem} on local pool"]
    print(f"    baseline (scipy LSODA, one core) on {scipy['sampled_points']} points of "
          f"{Path(STUDIES[0]).stem}: {scipy['points_per_s']:.2f} points/s; the local pool "
          f"{local['points_per_s'] / scipy['points_per_s']:.0f}x that")
    if args.json:
        payload = {"quick": args.quick, "python": platform.python_version(),
                   "cpus": os.cpu_count(), "tree": bench_common.source_state(),
                   "places": places, "baseline": scipy}
        args.json.write_text(json.dumps(payload, indent=2, default=float) + "\n")
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
