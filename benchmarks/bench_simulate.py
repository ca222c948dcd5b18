"""Benchmark leap-opt against the plain scipy baseline (benchmarks/scipy_baseline.py), in one run.

Usage::

    python benchmarks/bench_simulate.py [--quick] [--json FILE] [--repeats N] [--sample N]

(a) One trial of the default model (10 s): ``leap_opt.simulate`` vs ``steady_state_height`` of
    the baseline (solve_ivp LSODA with a Python right-hand side) at equal tolerances (rtol 1e-4,
    atol 1e-5). leap-opt builds its integrators once per process: the first call (build + run)
    is reported on its own, then the median of warm repeats. Repeats of the two alternate so
    that machine noise hits both alike. The steady-state heights must agree within 1 %.
(b) The default Fig. 4 sweep (problems/fig4_sweep.yaml) with ``run_sweep`` on all cores vs the
    baseline on the same grid. The baseline runs serially on a stratified sample of grid
    points (spread over stiffness and damping ratio); its total is extrapolated from the
    sample's mean time per point, and heights are compared at the sampled points.

``--quick`` shrinks everything for a smoke run (short trials, a small grid, few repeats).
This is a benchmark, not a test: it prints a table and optionally writes JSON.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import scipy_baseline as baseline  # benchmarks/ is the script's folder, first on sys.path

import bench_common  # benchmarks/ is the script's folder, first on sys.path
from bench_common import timed
import leap_opt
from leap_opt.sweep import (StiffnessGrid, SweepProblem, default_workers, load_sweep_problem,
                            resolve_model_path, run_sweep)

RTOL, ATOL = 1e-4, 1e-5
SIMULATION_TARGET = 50.0   # leap-opt vs baseline, one 10-s trial
SWEEP_TARGET = 100.0       # leap-opt on 2 cores vs the baseline, the Fig. 4 sweep
HEIGHT_TOLERANCE = 0.01    # relative agreement required of the single-trial heights


def relative_difference(a: float, b: float) -> float:
    """|a - b| relative to the larger magnitude (0 when both are 0)."""
    scale = max(abs(a), abs(b))
    return abs(a - b) / scale if scale > 0 else 0.0



def bench_simulation(model: leap_opt.Model, duration: float,
                     repeats: int) -> dict[str, Any]:
    """One trial, leap-opt vs baseline: first call, warm medians, heights."""
    first_s, result = timed(leap_opt.simulate, model, duration=duration, rtol=RTOL, atol=ATOL)
    baseline_first_s, baseline_height = timed(baseline.steady_state_height, model, duration,
                                              RTOL, ATOL)
    ours, theirs = [], []
    for _ in range(repeats):  # alternate, so that noise hits both alike
        elapsed, result = timed(leap_opt.simulate, model, duration=duration, rtol=RTOL,
                                atol=ATOL)
        ours.append(elapsed)
        elapsed, baseline_height = timed(baseline.steady_state_height, model, duration, RTOL,
                                         ATOL)
        theirs.append(elapsed)
    ours_median, theirs_median = statistics.median(ours), statistics.median(theirs)
    height = result.steady_state_height_m
    return {
        "duration_s": duration,
        "repeats": repeats,
        "leap_opt_first_call_s": first_s,
        "leap_opt_build_estimate_s": max(first_s - ours_median, 0.0),
        "leap_opt_warm_s": ours,
        "leap_opt_warm_median_s": ours_median,
        "leap_opt_steps": result.solver.steps,
        "leap_opt_events": result.solver.events,
        "leap_opt_hops": result.hops,
        "baseline_first_call_s": baseline_first_s,
        "baseline_s": theirs,
        "baseline_median_s": theirs_median,
        "ratio": theirs_median / ours_median,
        "ratio_first_call": theirs_median / first_s,
        "target": SIMULATION_TARGET,
        "leap_opt_height_m": height,
        "baseline_height_m": baseline_height,
        "height_relative_difference": relative_difference(height, baseline_height),
    }


def stratified_sample(ks: list[float], ratios: tuple[float, ...],
                      n: int) -> list[tuple[float, float]]:
    """About ``n`` grid points: for each damping ratio, stiffnesses evenly spread over the grid,
    staggered between ratios so that together they cover more distinct stiffnesses."""
    per_ratio = max(1, round(n / len(ratios)))
    picks = []
    for j, ratio in enumerate(ratios):
        for i in range(per_ratio):
            position = (i + (j + 1) / (len(ratios) + 1)) / per_ratio  # in (0, 1)
            picks.append((ks[min(int(position * len(ks)), len(ks) - 1)], ratio))
    return picks


def bench_sweep(problem: SweepProblem, model: leap_opt.Model,
                workers: int, sample_size: int) -> dict[str, Any]:
    """The sweep with run_sweep vs the baseline on a sample of its grid."""
    sweep = run_sweep(problem, model, workers=workers)
    ks = [float(k) for k in problem.stiffness_N_m.values()]
    total_points = len(ks) * len(problem.damping_ratios)
    by_point = {(p.stiffness_N_m, p.damping_ratio): p for p in sweep.points}
    samples = []
    for k, ratio in stratified_sample(ks, problem.damping_ratios, sample_size):
        elapsed, height = timed(baseline.steady_state_height, model.with_spring(k, ratio),
                                problem.duration_s, RTOL, ATOL)
        ours = by_point[(k, ratio)]
        samples.append({"stiffness_N_m": k, "damping_ratio": ratio, "baseline_s": elapsed,
                        "baseline_height_m": height, "leap_opt_height_m": ours.height_m,
                        "leap_opt_point_s": ours.wall_time_s, "leap_opt_status": ours.status,
                        "height_relative_difference": relative_difference(ours.height_m,
                                                                          height)})
    per_point = statistics.mean(s["baseline_s"] for s in samples)
    baseline_total = per_point * total_points
    differences = [s["height_relative_difference"] for s in samples]
    return {
        "problem": problem.name,
        "points": total_points,
        "duration_s": problem.duration_s,
        "workers": sweep.workers,
        "failures": sweep.failures,
        "leap_opt_s": sweep.wall_time_s,
        "leap_opt_mean_point_s": statistics.mean(p.wall_time_s for p in sweep.points),
        "baseline_sampled_points": len(samples),
        "baseline_mean_point_s": per_point,
        "baseline_extrapolated_s": baseline_total,
        "ratio": baseline_total / sweep.wall_time_s,
        "ratio_per_worker": baseline_total / (sweep.wall_time_s * sweep.workers),
        "target": SWEEP_TARGET,
        "height_max_relative_difference": max(differences),
        "height_median_relative_difference": statistics.median(differences),
        "height_points_within_1pc": sum(d <= HEIGHT_TOLERANCE for d in differences),
        "best": sweep.best(),
        "samples": samples,
    }


def quick_problem(problem: SweepProblem) -> SweepProblem:
    """A small version of ``problem`` for a smoke run."""
    grid = problem.stiffness_N_m
    return replace(problem, name=f"{problem.name} (quick)", duration_s=2.0,
                   stiffness_N_m=StiffnessGrid(grid.start, grid.stop, 6),
                   damping_ratios=problem.damping_ratios[:2])


def print_report(sim: dict[str, Any], sweep: dict[str, Any]) -> None:
    """The results table and notes."""
    rows = [
        ("what", "leap-opt [s]", "baseline [s]", "ratio", "target", "height agreement"),
        (f"one {sim['duration_s']:g}-s trial, first call (build + run)",
         f"{sim['leap_opt_first_call_s']:.3f}", f"{sim['baseline_median_s']:.3f}",
         f"{sim['ratio_first_call']:.1f}x", "", ""),
        (f"one {sim['duration_s']:g}-s trial, warm (median of {sim['repeats']})",
         f"{sim['leap_opt_warm_median_s']:.3f}", f"{sim['baseline_median_s']:.3f}",
         f"{sim['ratio']:.1f}x", f"{sim['target']:g}x",
         f"{100 * sim['height_relative_difference']:.2f} %"),
        (f"sweep, {sweep['points']} points x {sweep['duration_s']:g} s, "
         f"{sweep['workers']} workers", f"{sweep['leap_opt_s']:.2f}",
         f"{sweep['baseline_extrapolated_s']:.2f}*", f"{sweep['ratio']:.1f}x",
         f"{sweep['target']:g}x (2 cores)",
         f"max {100 * sweep['height_max_relative_difference']:.2f} %, "
         f"{sweep['height_points_within_1pc']}/{sweep['baseline_sampled_points']} within 1 %"),
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for n, row in enumerate(rows):
        print("  ".join(cell.ljust(w) if i == 0 else cell.rjust(w)
                        for i, (cell, w) in enumerate(zip(row, widths))))
        if n == 0:
            print("  ".join("-" * w for w in widths))
    print()
    print(f"heights, one trial: leap-opt {100 * sim['leap_opt_height_m']:.4f} cm, baseline "
          f"{100 * sim['baseline_height_m']:.4f} cm (relative difference "
          f"{sim['height_relative_difference']:.2e}); leap-opt {sim['leap_opt_steps']} steps, "
          f"{sim['leap_opt_events']} events, {sim['leap_opt_hops']} hops")
    print(f"leap-opt build (first call - warm median): ~{sim['leap_opt_build_estimate_s']:.3f} s; "
          f"baseline first call {sim['baseline_first_call_s']:.3f} s")
    print(f"* baseline sweep total EXTRAPOLATED: serial, {sweep['baseline_mean_point_s']:.3f} s "
          f"per point (mean of {sweep['baseline_sampled_points']} stratified sample points) x "
          f"{sweep['points']} points; per worker the ratio is {sweep['ratio_per_worker']:.1f}x")
    print(f"leap-opt sweep: mean {sweep['leap_opt_mean_point_s']:.3f} s per point in its "
          f"worker, {sweep['failures']} failed points")
    print("sampled points (k [N/m], damping ratio: leap-opt / baseline height [cm], "
          "relative difference):")
    for s in sweep["samples"]:
        flag = "" if s["height_relative_difference"] <= HEIGHT_TOLERANCE else "   > 1 %"
        print(f"  k {s['stiffness_N_m']:7.1f}, {s['damping_ratio']:4.2f}: "
              f"{100 * s['leap_opt_height_m']:7.3f} / {100 * s['baseline_height_m']:7.3f}  "
              f"{s['height_relative_difference']:.2e}{flag}")


def main(argv: list[str] | None = None) -> int:
    parser = bench_common.parser(__doc__.splitlines()[0],
                                 "warm repeats of one trial (5; quick 2)")
    parser.add_argument("--sample", type=int,
                        help="baseline sample points of the sweep (12; quick 4)")
    parser.add_argument("--workers", type=int, help="sweep workers (all cores by default)")
    parser.add_argument("--problem", type=Path, help="sweep problem file (the Fig. 4 sweep)")
    args = parser.parse_args(argv)
    repeats = args.repeats or (2 if args.quick else 5)
    sample = args.sample or (4 if args.quick else 12)
    workers = args.workers or default_workers()
    duration = 2.0 if args.quick else 10.0

    model = leap_opt.load_model()
    problem, problem_path = load_sweep_problem(args.problem)
    model_path = resolve_model_path(problem, problem_path)
    sweep_model = leap_opt.load_model(model_path) if model_path else model
    if args.quick:
        problem = quick_problem(problem)

    print(f"leap-opt {leap_opt.__version__}, Python {platform.python_version()}, "
          f"{os.cpu_count()} CPUs ({workers} usable workers), load average "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}"
          f"{'; QUICK smoke run' if args.quick else ''}")
    print(f"tolerances rtol {RTOL:g}, atol {ATOL:g}; model {model.name}; "
          f"sweep {problem.name} ({problem_path.name})\n")

    sim = bench_simulation(model, duration, repeats)
    sweep = bench_sweep(problem, sweep_model, workers, sample)
    print_report(sim, sweep)

    if args.json:
        payload = {"quick": args.quick, "rtol": RTOL, "atol": ATOL,
                   "leap_opt_version": leap_opt.__version__,
                   "python": platform.python_version(), "cpus": os.cpu_count(),
                   "simulation": sim, "sweep": sweep}
        args.json.write_text(json.dumps(payload, indent=2, default=float) + "\n")
        print(f"\nwrote {args.json}")

    if sim["height_relative_difference"] > HEIGHT_TOLERANCE:
        print(f"\nFAILED: single-trial heights differ by "
              f"{100 * sim['height_relative_difference']:.2f} % (> {100 * HEIGHT_TOLERANCE:g} %)",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
