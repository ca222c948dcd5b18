"""Benchmark leap-opt's spring co-design against the paper's approach (a grid of simulations).

Usage::

    python benchmarks/bench_codesign.py [--quick] [--json FILE] [--repeats N] [--sample N]
                                        [--workers N] [--coarse-spacing K] [--coarse-budget S]

(a) The default co-design (problems/codesign.yaml: the stiffness in [200, 3000] N/m to 1 N/m
    for three damping ratios) with ``run_codesign`` on all cores: wall time (median of
    ``--repeats`` cold runs: every run starts with no integrator built, as ``leap-opt
    codesign`` does), evaluations (periodic orbits solved) and the optimum per damping ratio.
(b) The paper's approach to the same answer: 10-s simulations (``leap_opt.simulate`` at its
    default tolerances, ``steady_state_height_m``) at 1 N/m spacing over the bracket the
    co-design would need, [k* - 100, k* + 100] N/m around leap-opt's optimum k* for each
    damping ratio (201 simulations a ratio). That grid is NOT run: a sample of it (``--sample``
    points a ratio, spread over the bracket) is timed in a fresh process, alternating with the
    co-design repeats, and the full grid's time is EXTRAPOLATED from the sample's mean time per
    simulation on the co-design's number of workers (ideal parallel split, plus one integrator
    build per worker).
(c) A check of the optimum: a coarse grid of simulations (10 N/m spacing over the same
    +-100 N/m, really run on the co-design's number of workers, split as ``run_sweep`` would;
    the range shrinks if the sample predicts more than ``--coarse-budget`` seconds) must put
    its best point within one grid spacing of leap-opt's k*. Its measured rate also gives a
    second extrapolation of (b), with the real parallel efficiency (marked ``**``).

``--quick`` is a smoke run: one damping ratio, ``bracket_points`` 5, one repeat, 3 samples, a
25 N/m coarse grid. This is a benchmark, not a test: it prints a table and optionally writes
JSON. It clears leap-opt's per-process integrator cache (``integration.forget_solvers``) between
measurements so that every co-design run and every sample pass starts cold.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

import bench_common  # benchmarks/ is the script's folder, first on sys.path
from bench_common import timed
import leap_opt
from leap_opt.codesign import (CodesignProblem, CodesignResult, check_design,
                               load_codesign_problem, run_codesign)
from leap_opt.orbit import periodic_orbit
from leap_opt.integration import forget_solvers
from leap_opt.pool import default_workers

DURATION_S = 10.0          # the paper's trial length
HALF_RANGE_N_M = 100.0     # the paper-approach bracket: k* +- this
FINE_SPACING_N_M = 1.0     # ... at this spacing (the co-design's tolerance)
CODESIGN_TARGET_S = 2.0    # the target: the whole default co-design on 2 cores
TARGET_CORES = 2
STIFFNESS = "spring.stiffness_N_m"




def cold() -> None:
    """Forget every integrator built in this process (the next use builds it again)."""
    forget_solvers()


def fork_pool(workers: int) -> ProcessPoolExecutor:
    context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
    return ProcessPoolExecutor(max_workers=workers, mp_context=context)


def bracket(k_star: float, half_range: float, spacing: float,
            bounds: tuple[float, float]) -> np.ndarray:
    """Stiffnesses k* + i * spacing within +-half_range of k* and within the design bounds."""
    n = math.floor(half_range / spacing + 1e-9)
    ks = k_star + spacing * np.arange(-n, n + 1)
    return ks[(ks >= bounds[0] - 1e-9) & (ks <= bounds[1] + 1e-9)]


def spread(ks: np.ndarray, n: int, j: int, of: int) -> list[float]:
    """``n`` of ``ks`` evenly spread, staggered by damping ratio ``j`` of ``of``."""
    picks = []
    for i in range(n):
        position = (i + (j + 1) / (of + 1)) / n  # in (0, 1)
        picks.append(float(ks[min(int(position * len(ks)), len(ks) - 1)]))
    return picks


def _simulation_pass(model: leap_opt.Model, points: list[tuple[float, float]],
                     duration: float) -> dict[str, Any]:
    """In a fresh process: one cold call (build + run), then every point timed once."""
    cold()
    first_s, _ = timed(_simulate_batch, model, points[:1], duration)
    return {"first_call_s": first_s, "rows": _simulate_batch(model, points, duration)}


def simulation_pass(model: leap_opt.Model, points: list[tuple[float, float]],
                    duration: float) -> dict[str, Any]:
    """The sample, timed in one fresh process."""
    with fork_pool(1) as pool:
        return pool.submit(_simulation_pass, model, points, duration).result()


def _simulate_batch(model: leap_opt.Model, points: list[tuple[float, float]],
                    duration: float) -> list[dict[str, Any]]:
    rows = []
    for k, z in points:
        started = time.perf_counter()
        try:
            result = leap_opt.simulate(model.with_spring(k, z), duration=duration)
            row = {"height_m": result.steady_state_height_m, "hops": result.hops,
                   "status": "ok"}
        except (leap_opt.LeapOptError, RuntimeError, ValueError) as exc:
            row = {"height_m": math.nan, "hops": 0, "status": f"failed: {exc}"}
        rows.append({"stiffness_N_m": k, "damping_ratio": z, **row,
                     "s": time.perf_counter() - started})
    return rows


def simulate_grid(model: leap_opt.Model, points: list[tuple[float, float]], duration: float,
                  workers: int) -> tuple[float, list[dict[str, Any]]]:
    """(wall time, rows) of simulating every point, split evenly over fresh worker processes
    (each builds its integrators once, as ``run_sweep``'s workers do)."""
    cold()
    started = time.perf_counter()
    if workers == 1:
        rows = _simulate_batch(model, points, duration)
    else:
        chunks = [points[i::workers] for i in range(workers)]
        with fork_pool(workers) as pool:
            futures = [pool.submit(_simulate_batch, model, c, duration) for c in chunks if c]
            done = {(r["stiffness_N_m"], r["damping_ratio"]): r
                    for f in futures for r in f.result()}
        rows = [done[p] for p in points]
    wall = time.perf_counter() - started
    cold()
    return wall, rows


def result_row(r: CodesignResult) -> dict[str, Any]:
    return {"damping_ratio": r.damping_ratio, "stiffness_N_m": r.design[STIFFNESS],
            "height_m": r.height_m, "status": r.status, "evaluations": r.evaluations,
            "wall_time_s": r.wall_time_s, "curvature": r.curvature,
            "flat_range": list(r.flat_range), "design": r.design}


def bench(problem: CodesignProblem, model: leap_opt.Model, workers: int, repeats: int,
          sample: int, coarse_spacing: float, coarse_budget_s: float,
          default: bool = True) -> dict[str, Any]:
    """Measure (a), (b) and (c) of the module docstring; ``default`` says whether ``problem``
    is the shipped one (the target applies to it alone)."""
    ratios = problem.damping_ratios
    variable = problem.design[0]
    bounds = (variable.min, variable.max)
    codesign_workers = min(workers, len(ratios))  # what run_codesign uses

    # (a) the co-design, cold, alternating with (b) passes over the simulation sample (the
    # sample's points come from the first co-design's optima)
    runs: list[dict[str, Any]] = []
    passes: list[dict[str, Any]] = []
    points: list[tuple[float, float]] = []
    for i in range(repeats):
        cold()
        elapsed, results = timed(run_codesign, problem, model, workers=workers)
        runs.append({"wall_s": elapsed, "results": [result_row(r) for r in results]})
        if i == 0:
            optima = {r.damping_ratio: r.design[STIFFNESS] for r in results}
            fine = {z: bracket(optima[z], HALF_RANGE_N_M, FINE_SPACING_N_M, bounds)
                    for z in ratios}
            points = [(k, z) for j, z in enumerate(ratios)
                      for k in spread(fine[z], sample, j, len(ratios))]
        passes.append(simulation_pass(model, points, DURATION_S))
    cold()

    walls = [run["wall_s"] for run in runs]
    codesign_s = statistics.median(walls)
    first = runs[0]["results"]
    per_ratio_wall = {z: statistics.median(run["results"][j]["wall_time_s"] for run in runs)
                      for j, z in enumerate(ratios)}
    k_spread = {z: max(run["results"][j]["stiffness_N_m"] for run in runs)
                - min(run["results"][j]["stiffness_N_m"] for run in runs)
                for j, z in enumerate(ratios)}

    # per sampled point, the median over passes
    samples = []
    for n in range(len(points)):
        times = [p["rows"][n]["s"] for p in passes]
        samples.append({**passes[0]["rows"][n], "s": statistics.median(times), "all_s": times})
    per_sim = statistics.mean(s["s"] for s in samples)
    per_sim_ratio = {z: statistics.mean(s["s"] for s in samples if s["damping_ratio"] == z)
                     for z in ratios}
    first_calls = [p["first_call_s"] for p in passes]
    build_s = max(statistics.median(first_calls) - per_sim, 0.0)
    fine_points = {z: len(fine[z]) for z in ratios}
    total_fine = sum(fine_points.values())
    paper_s = build_s + per_sim * math.ceil(total_fine / codesign_workers)
    paper_ratio_s = {z: build_s + per_sim_ratio[z] * fine_points[z] for z in ratios}
    whole_bounds = round((bounds[1] - bounds[0]) / FINE_SPACING_N_M) + 1

    # (c) the coarse grid, really run, within the time budget
    half = HALF_RANGE_N_M
    coarse_workers = codesign_workers  # the same footing as the co-design

    def coarse_estimate(h: float) -> float:
        n = sum(len(bracket(optima[z], h, coarse_spacing, bounds)) for z in ratios)
        return math.ceil(n / coarse_workers) * per_sim + build_s

    while coarse_estimate(half) > coarse_budget_s and half > coarse_spacing:
        half -= coarse_spacing
    grid = [(float(k), z) for z in ratios for k in bracket(optima[z], half, coarse_spacing,
                                                           bounds)]
    coarse_wall, coarse_rows = simulate_grid(model, grid, DURATION_S, coarse_workers)
    coarse = {z: [r for r in coarse_rows if r["damping_ratio"] == z] for z in ratios}
    coarse_n = len(grid)
    coarse_predicted = coarse_estimate(half)

    optimum_rows = []
    for j, z in enumerate(ratios):
        ours = first[j]
        ok = [p for p in coarse[z] if p["status"] == "ok"]
        best = max(ok, key=lambda p: p["height_m"]) if ok else None
        at_k = min(coarse[z], key=lambda p: abs(p["stiffness_N_m"] - ours["stiffness_N_m"]))
        dk = abs(best["stiffness_N_m"] - ours["stiffness_N_m"]) if best else math.nan
        optimum_rows.append({
            "damping_ratio": z, "leap_opt_k_N_m": ours["stiffness_N_m"],
            "leap_opt_height_m": ours["height_m"], "leap_opt_status": ours["status"],
            "leap_opt_evaluations": ours["evaluations"],
            "leap_opt_k_spread_over_repeats_N_m": k_spread[z],
            "grid_best_k_N_m": best["stiffness_N_m"] if best else math.nan,
            "grid_best_height_m": best["height_m"] if best else math.nan,
            "grid_height_at_k_star_m": at_k["height_m"],
            "grid_failures": sum(p["status"] != "ok" for p in coarse[z]),
            "delta_k_N_m": dk, "agrees": bool(dk <= coarse_spacing + 1e-6),
            "grid_best_over_k_star": ((best["height_m"] - at_k["height_m"]) / best["height_m"]
                                      if best and best["height_m"] > 0 else math.nan),
        })

    # what the integrator build costs one co-design worker: a cold and a warm orbit at k*
    z0, k0 = ratios[0], first[0]["stiffness_N_m"]
    orbit_model = model.with_spring(k0, z0)
    cold()
    orbit_cold_s, _ = timed(periodic_orbit, orbit_model, gradient_fields=(STIFFNESS,))
    orbit_warm_s, orbit = timed(periodic_orbit, orbit_model, gradient_fields=(STIFFNESS,))
    cold()

    evaluations = sum(r["evaluations"] for r in first)
    return {
        "problem": problem.name, "damping_ratios": list(ratios),
        "bracket_points": problem.bracket_points, "tolerance_N_m": variable.tolerance,
        "bounds_N_m": list(bounds), "workers": workers, "codesign_workers": codesign_workers,
        "repeats": repeats,
        "codesign_s": codesign_s, "codesign_all_s": walls, "codesign_runs": runs,
        "codesign_evaluations": evaluations,
        "codesign_s_per_evaluation_in_worker": sum(per_ratio_wall.values()) / evaluations,
        "codesign_ratio_wall_s": per_ratio_wall,
        "target_s": CODESIGN_TARGET_S, "target_cores": TARGET_CORES,
        "target_applies": default,
        "target_met": codesign_s <= CODESIGN_TARGET_S if default else None,
        "orbit_cold_s": orbit_cold_s, "orbit_warm_s": orbit_warm_s,
        "orbit_build_estimate_s": max(orbit_cold_s - orbit_warm_s, 0.0),
        "orbit_status_at_first_optimum": orbit.status,
        "orbit_iterations_at_first_optimum": orbit.iterations,
        "paper_duration_s": DURATION_S, "paper_half_range_N_m": HALF_RANGE_N_M,
        "paper_spacing_N_m": FINE_SPACING_N_M, "paper_points": fine_points,
        "paper_total_points": total_fine, "paper_sampled_points": len(samples),
        "paper_mean_simulation_s": per_sim, "paper_mean_simulation_s_by_ratio": per_sim_ratio,
        "paper_first_call_s": first_calls, "paper_build_estimate_s": build_s,
        "paper_extrapolated_s": paper_s, "paper_extrapolated_ratio_serial_s": paper_ratio_s,
        "paper_whole_bounds_points_per_ratio": whole_bounds,
        "paper_whole_bounds_extrapolated_s": (
            build_s + per_sim * math.ceil(whole_bounds * len(ratios) / codesign_workers)),
        "ratio": paper_s / codesign_s,
        "samples": samples,
        "coarse_spacing_N_m": coarse_spacing, "coarse_half_range_N_m": half,
        "coarse_points": coarse_n, "coarse_workers": coarse_workers,
        "coarse_wall_s": coarse_wall, "coarse_predicted_s": coarse_predicted,
        "coarse_mean_simulation_s": statistics.mean(r["s"] for r in coarse_rows),
        # the full fine grid at the coarse grid's measured rate (same workers, real contention)
        "paper_from_coarse_rate_s": coarse_wall * total_fine / coarse_n,
        "ratio_from_coarse_rate": coarse_wall * total_fine / coarse_n / codesign_s,
        "coarse_budget_s": coarse_budget_s, "coarse": coarse,
        "optima": optimum_rows,
    }


def print_table(rows: list[tuple[str, ...]]) -> None:
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for n, row in enumerate(rows):
        print("  ".join(cell.ljust(w) if i == 0 else cell.rjust(w)
                        for i, (cell, w) in enumerate(zip(row, widths))).rstrip())
        if n == 0:
            print("  ".join("-" * w for w in widths))


def print_report(b: dict[str, Any]) -> None:
    """The results tables and notes."""
    ratios = b["damping_ratios"]
    w = b["codesign_workers"]
    met = ("met" if b["target_met"] else "NOT met") if b["target_applies"] else \
        "full default run only"
    what = f"default co-design, {len(ratios)} ratio(s), {w} worker(s) (median of {b['repeats']})"
    rows = [("what", "leap-opt [s]", "paper approach [s]", "ratio", "target"),
            (what, f"{b['codesign_s']:.2f}",
             f"{b['paper_extrapolated_s']:.1f}*", f"{b['ratio']:.1f}x",
             f"<= {b['target_s']:g} s on {b['target_cores']} cores: {met}")]
    for z in ratios if len(ratios) > 1 else ():
        lo = b["codesign_ratio_wall_s"][z]
        paper = b["paper_extrapolated_ratio_serial_s"][z]
        rows.append((f"  ratio {z:g} alone, 1 worker ({b['paper_points'][z]} sims)",
                     f"{lo:.2f}", f"{paper:.1f}*", f"{paper / lo:.1f}x", ""))
    what = f"  same, paper grid at the coarse grid's measured rate ({b['coarse_workers']} workers)"
    rows.append((what, f"{b['codesign_s']:.2f}",
                 f"{b['paper_from_coarse_rate_s']:.1f}**",
                 f"{b['ratio_from_coarse_rate']:.1f}x", ""))
    print_table(rows)
    print()
    print(f"* paper approach EXTRAPOLATED, not run: {b['paper_total_points']} simulations of "
          f"{b['paper_duration_s']:g} s at {b['paper_spacing_N_m']:g} N/m over k* +- "
          f"{b['paper_half_range_N_m']:g} N/m, from {b['paper_sampled_points']} sampled ones "
          f"(mean {b['paper_mean_simulation_s']:.3f} s each, median of {b['repeats']} pass(es)) "
          f"x points / {w} worker(s) + one integrator build ({b['paper_build_estimate_s']:.3f} s)")
    print(f"  the bracket presumes k* is known; without it, "
          f"{b['paper_whole_bounds_points_per_ratio']} simulations per ratio cover the bounds "
          f"{b['bounds_N_m'][0]:g}-"
          f"{b['bounds_N_m'][1]:g} N/m: ~{b['paper_whole_bounds_extrapolated_s']:.0f} s on {w} "
          f"worker(s)")
    print(f"co-design: all runs {', '.join(f'{s:.2f}' for s in b['codesign_all_s'])} s; "
          f"{b['codesign_evaluations']} orbit evaluations (bracket_points "
          f"{b['bracket_points']}), {b['codesign_s_per_evaluation_in_worker']:.3f} s each in "
          f"their worker; one orbit at k* cold {b['orbit_cold_s']:.3f} s, warm "
          f"{b['orbit_warm_s']:.3f} s ({b['orbit_status_at_first_optimum']}, "
          f"{b['orbit_iterations_at_first_optimum']} Newton iterations; integrator build "
          f"~{b['orbit_build_estimate_s']:.3f} s per worker)")
    print(f"** EXTRAPOLATED from the coarse grid below: its measured wall time x "
          f"{b['paper_total_points']} / {b['coarse_points']} (includes the real parallel "
          f"efficiency and process start-up that * assumes away)")
    print(f"coarse grid, really run: {b['coarse_points']} simulations at "
          f"{b['coarse_spacing_N_m']:g} N/m over k* +- {b['coarse_half_range_N_m']:g} N/m on "
          f"{b['coarse_workers']} worker(s): {b['coarse_wall_s']:.1f} s measured vs "
          f"{b['coarse_predicted_s']:.1f} s predicted the way * is (budget "
          f"{b['coarse_budget_s']:g} s); mean {b['coarse_mean_simulation_s']:.3f} s per "
          f"simulation in its worker")
    print()
    rows = [("damping ratio", "leap-opt k* [N/m]", "height [cm]", "status", "evals",
             "grid best k [N/m]", "height [cm]", "grid at k* [cm]", "|dk| [N/m]", "agrees")]
    for o in b["optima"]:
        rows.append((f"{o['damping_ratio']:g}", f"{o['leap_opt_k_N_m']:.1f}",
                     f"{100 * o['leap_opt_height_m']:.3f}", o["leap_opt_status"],
                     str(o["leap_opt_evaluations"]), f"{o['grid_best_k_N_m']:.1f}",
                     f"{100 * o['grid_best_height_m']:.3f}",
                     f"{100 * o['grid_height_at_k_star_m']:.3f}", f"{o['delta_k_N_m']:.1f}",
                     "yes" if o["agrees"] else f"NO (> {b['coarse_spacing_N_m']:g})"))
    print_table(rows)
    print("(leap-opt heights: apex height of the periodic orbit; grid heights: mean apex height "
          f"over the second half of a {b['paper_duration_s']:g}-s simulation)")
    spreads = [o["leap_opt_k_spread_over_repeats_N_m"] for o in b["optima"]]
    if b["repeats"] > 1:
        print(f"k* spread over repeats: max {max(spreads):.2e} N/m")
    failures = sum(o["grid_failures"] for o in b["optima"])
    if failures:
        print(f"{failures} coarse-grid simulations FAILED")
    print("sampled simulations (k [N/m], ratio: s [median of passes], height [cm], hops):")
    for s in b["samples"]:
        print(f"  k {s['stiffness_N_m']:7.1f}, {s['damping_ratio']:4.2f}: {s['s']:.3f} s, "
              f"{100 * s['height_m']:.3f} cm, {s['hops']} hops"
              f"{'' if s['status'] == 'ok' else '   ' + s['status']}")


def quick_problem(problem: CodesignProblem) -> CodesignProblem:
    """A small version of ``problem`` for a smoke run."""
    return replace(problem, name=f"{problem.name} (quick)", bracket_points=5,
                   damping_ratios=problem.damping_ratios[:1])


def main(argv: list[str] | None = None) -> int:
    parser = bench_common.parser(__doc__.splitlines()[0], "co-design runs (3; quick 1)")
    parser.add_argument("--sample", type=int,
                        help="sampled simulations per damping ratio (6; quick 3)")
    parser.add_argument("--workers", type=int, help="workers (all cores by default)")
    parser.add_argument("--coarse-spacing", type=float,
                        help="spacing of the coarse check grid [N/m] (10; quick 25)")
    parser.add_argument("--coarse-budget", type=float, default=120.0,
                        help="longest predicted run of the coarse grid [s] (120)")
    parser.add_argument("--problem", type=Path, help="co-design problem (problems/codesign.yaml)")
    args = parser.parse_args(argv)
    repeats = args.repeats or (1 if args.quick else 3)
    sample = args.sample or (3 if args.quick else 6)
    spacing = args.coarse_spacing or (25.0 if args.quick else 10.0)
    workers = args.workers or default_workers()

    problem, problem_path = load_codesign_problem(args.problem)
    if len(problem.design) != 1 or problem.design[0].path != STIFFNESS \
            or problem.objective != "height":
        parser.error("this benchmark needs a height co-design of the spring stiffness alone")
    model = leap_opt.load_problem_model(problem, problem_path)
    check_design(problem, model, str(problem_path))
    if args.quick:
        problem = quick_problem(problem)

    print(f"leap-opt {leap_opt.__version__}, Python {platform.python_version()}, "
          f"{os.cpu_count()} CPUs ({workers} usable workers), load average "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}"
          f"{'; QUICK smoke run' if args.quick else ''}")
    source = bench_common.source_state()
    print(f"source: {source}")
    print(f"co-design {problem.name} ({problem_path.name}): damping ratios "
          f"{', '.join(f'{z:g}' for z in problem.damping_ratios)}, bracket_points "
          f"{problem.bracket_points}; model {model.name}; simulations at leap_opt.simulate's "
          f"default tolerances\n")

    default = args.problem is None and not args.quick
    b = bench(problem, model, workers, repeats, sample, spacing, args.coarse_budget, default)
    print_report(b)

    if args.json:
        payload = {"quick": args.quick, "leap_opt_version": leap_opt.__version__,
                   "python": platform.python_version(), "cpus": os.cpu_count(),
                   "load_average": list(os.getloadavg()), "source": source,
                   "codesign": b}
        args.json.write_text(json.dumps(payload, indent=2, default=float) + "\n")
        print(f"\nwrote {args.json}")

    disagree = [o for o in b["optima"] if not o["agrees"]]
    if disagree:
        print(f"\nFAILED: leap-opt's k* and the best simulated point differ by more than the "
              f"grid spacing ({spacing:g} N/m) for damping ratio(s) "
              f"{', '.join(format(o['damping_ratio'], 'g') for o in disagree)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
