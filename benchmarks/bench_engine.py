"""Benchmark the integration engines against the plain scipy baseline, in one run.

Usage::

    python benchmarks/bench_engine.py [--quick] [--json FILE] [--repeats N] [--sample N]
                                      [--with-casadi]

(a) One 10-s trial of the default model, warm: ``leap_opt.simulate`` on the compiled engine
    (and the CasADi engine) against ``scipy_baseline.steady_state_height`` (solve_ivp LSODA, a
    Python right-hand side) at the same tolerances (rtol 1e-4, atol 1e-5), repeats alternating
    so that the machine's noise hits all alike; medians. Each height is compared with a tight
    reference (the compiled engine at rtol 1e-9).
(b) The first use: the compiled engine's library generated and built into an empty cache, in
    a fresh process (CasADi's code generation and the C compiler).
(c) The commands as a user runs them, whole (start-up, work, files, plot), medians of
    ``--repeats``: ``leap-opt sweep`` (the default Fig. 4 sweep, 303 trials), ``sweep --method
    orbit``, ``codesign`` and ``compare-controllers``, with the time of their work as they
    report it. The Fig. 4 sweep's baseline is the scipy trial on a stratified sample of the
    grid, serially, EXTRAPOLATED to the whole grid. ``sweep --rtol 1e-6 --atol 1e-8`` is the
    simulated sweep at the orbit sweep's tolerances, for the cost of equal accuracy.

``--with-casadi`` also runs (a) and (c) on the CasADi engine (about three minutes more).
``--quick`` is a smoke run. This is a benchmark, not a test: it prints a table (targets from
the compiled-engine issue) and optionally writes JSON.
"""

from __future__ import annotations

import json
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
from bench_common import timed
import leap_opt
from leap_opt import Integration
from leap_opt.engines.integration import SIMULATION_TOLERANCES, compiled_engine_problem
from leap_opt.studies.sweep import load_sweep_problem

RTOL, ATOL = SIMULATION_TOLERANCES
LEAP_OPT = Path(sys.executable).with_name("leap-opt")
#: The issue's targets: (what, comparison, value).
TARGETS = {
    "trial": ("ratio", 40.0),            # >= 40x the baseline (goal 50x)
    "sweep": ("seconds", 4.0),           # whole command, 2 workers (and >= 30x)
    "sweep --method orbit": ("seconds", 1.5),
    "codesign": ("work seconds", 2.0),
    "compare-controllers": ("work seconds", 8.0),
}


def bench_trial(repeats: int, engines: list[str]) -> dict[str, Any]:
    """(a): warm medians of one 10-s trial per engine and of the baseline, and height errors
    against a tight reference."""
    model = leap_opt.load_model()
    reference = leap_opt.simulate(model, integration=Integration(
        engine="compiled" if "compiled" in engines else "casadi", rtol=1e-9, atol=1e-11))
    settings = {e: Integration(engine=e, rtol=RTOL, atol=ATOL) for e in engines}
    results = {e: leap_opt.simulate(model, integration=settings[e]) for e in engines}  # warm
    times: dict[str, list[float]] = {name: [] for name in (*engines, "baseline")}
    baseline_height = baseline.steady_state_height(model, 10.0, RTOL, ATOL)
    for _ in range(repeats):  # alternate, so that noise hits all alike
        for e in engines:
            elapsed, results[e] = timed(leap_opt.simulate, model, integration=settings[e])
            times[e].append(elapsed)
        elapsed, baseline_height = timed(baseline.steady_state_height, model, 10.0, RTOL, ATOL)
        times["baseline"].append(elapsed)
    medians = {name: statistics.median(t) for name, t in times.items()}
    truth = reference.steady_state_height_m
    heights = {e: r.steady_state_height_m for e, r in results.items()}
    heights["baseline"] = baseline_height
    return {
        "medians_s": medians, "times_s": times,
        "ratios": {e: medians["baseline"] / medians[e] for e in engines},
        "heights_m": heights, "reference_height_m": truth,
        "height_errors": {name: h / truth - 1 for name, h in heights.items()},
        "steps": {e: r.solver.steps for e, r in results.items()},
        "events": {e: r.solver.events for e, r in results.items()},
    }


def bench_build() -> dict[str, Any]:
    """(b): generating and building the library into an empty cache, in a fresh process."""
    script = ("import time\nt = time.perf_counter()\n"
              "from leap_opt.control.controllers import BangBang\n"
              "from leap_opt.hoppers.leap.dynamics import ModelShape\n"
              "from leap_opt.engines.compiled import generate_model\n"
              "from leap_opt.engines.build import build_library\n"
              "source, header = generate_model(ModelShape(10, friction=False), BangBang)\n"
              "generated = time.perf_counter() - t\n"
              "built = build_library(source, header)\n"
              "print(generated, built.build_time_s, built.built)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, LEAP_OPT_CACHE=cache)
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                             env=env, check=True).stdout.split()
    return {"generate_s": float(out[0]), "compile_s": float(out[1]), "built": out[2] == "True"}


def command(args: list[str], folder: Path, engine: str) -> tuple[float, dict[str, Any]]:
    """Wall time of one whole ``leap-opt`` command with ``--json``, and its JSON."""
    out = folder / f"run-{time.monotonic_ns()}"
    started = time.perf_counter()
    done = subprocess.run([str(LEAP_OPT), *args, "--engine", engine, "--json", "--out",
                           str(out)], capture_output=True, text=True, cwd=folder)
    elapsed = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"leap-opt {' '.join(args)} failed: {done.stderr.strip()}")
    return elapsed, json.loads(done.stdout)


def bench_commands(repeats: int, engines: list[str], quick: bool) -> dict[str, Any]:
    """(c): the commands, whole, and the work each reports."""
    runs = {"sweep": ["sweep"], "sweep --method orbit": ["sweep", "--method", "orbit"],
            # the simulated sweep at the orbit's tolerances: the same accuracy
            "sweep --rtol 1e-6 --atol 1e-8": ["sweep", "--rtol", "1e-6", "--atol", "1e-8"],
            "codesign": ["codesign"], "compare-controllers": ["compare-controllers"]}
    if quick:
        runs = {"sweep": ["sweep"], "codesign": ["codesign"]}
    found: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        for engine in engines:
            for name, args in runs.items():
                walls, works = [], []
                for _ in range(repeats if engine == "compiled" else 1):
                    wall, summary = command(args, folder, engine)
                    walls.append(wall)
                    works.append(summary.get("wall_time_s", wall))
                found[f"{name} [{engine}]"] = {
                    "command": f"leap-opt {' '.join(args)} --engine {engine}",
                    "whole_s": statistics.median(walls), "work_s": statistics.median(works),
                    "whole_all_s": walls, "work_all_s": works}
    return found


def bench_sweep_baseline(sample: int) -> dict[str, Any]:
    """The baseline's Fig. 4 sweep: the scipy trial on a stratified sample of the grid,
    serially, extrapolated to all its points."""
    problem, _ = load_sweep_problem()
    model = leap_opt.load_model()
    ks = problem.stiffness_N_m.values()
    ratios = problem.damping_ratios
    picks = [(float(ks[min(int((i + (j + 1) / (len(ratios) + 1)) / sample * len(ks)),
                           len(ks) - 1)]), ratio)
             for j, ratio in enumerate(ratios) for i in range(max(1, sample // len(ratios)))]
    elapsed = [timed(baseline.steady_state_height, model.with_spring(k, z), problem.duration_s,
                     RTOL, ATOL)[0] for k, z in picks]
    points = len(ks) * len(ratios)
    return {"sampled_points": len(picks), "mean_point_s": statistics.mean(elapsed),
            "points": points, "extrapolated_s": statistics.mean(elapsed) * points}


def target_line(name: str, value: float, ratio: float | None = None) -> str:
    kind, bound = TARGETS[name]
    met = value >= bound if kind == "ratio" else value <= bound
    unit = "x" if kind == "ratio" else " s"
    goal = f">= {bound:g}x" if kind == "ratio" else f"<= {bound:g} s ({kind})"
    extra = f", {ratio:.0f}x the baseline" if ratio is not None else ""
    return f"{value:.2f}{unit}{extra}; target {goal}: {'met' if met else 'NOT met'}"


def main(argv: list[str] | None = None) -> int:
    parser = bench_common.parser(__doc__.splitlines()[0],
                                 "repeats of the trial (7; quick 2) and of each command (3)")
    parser.add_argument("--sample", type=int, help="baseline sweep points (12; quick 3)")
    parser.add_argument("--with-casadi", action="store_true",
                        help="also run everything on the CasADi engine")
    args = parser.parse_args(argv)
    problem = compiled_engine_problem()
    if problem is not None:
        print(f"the compiled engine is not available here: {problem}", file=sys.stderr)
        return 1
    engines = ["compiled", "casadi"] if args.with_casadi else ["compiled"]
    repeats = args.repeats or (2 if args.quick else 7)
    print(f"leap-opt {leap_opt.__version__}, Python {platform.python_version()}, "
          f"{os.cpu_count()} CPUs, load average "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}; measured tree "
          f"{bench_common.source_state()}{'; QUICK smoke run' if args.quick else ''}\n")

    trial = bench_trial(repeats, engines)
    build = bench_build()
    sweep_baseline = bench_sweep_baseline(args.sample or (3 if args.quick else 12))
    commands = bench_commands(1 if args.quick else min(repeats, 3), engines, args.quick)

    m = trial["medians_s"]
    print(f"(a) one 10-s trial, warm, medians of {repeats} (rtol {RTOL:g}, atol {ATOL:g}):")
    print(f"    baseline (scipy LSODA) {m['baseline']:.3f} s, height error "
          f"{trial['height_errors']['baseline']:+.1e}")
    for e in engines:
        print(f"    {e:8} {m[e] * 1000:7.1f} ms, {trial['steps'][e]} steps, "
              f"{trial['events'][e]} events, height error {trial['height_errors'][e]:+.1e}: "
              + target_line("trial", trial["ratios"][e]))
    print(f"    (reference: the compiled engine at rtol 1e-9, "
          f"{1000 * trial['reference_height_m']:.4f} mm)")
    print(f"(b) first use: code generation {build['generate_s']:.2f} s, C build "
          f"{build['compile_s']:.2f} s (once per machine and model shape, then cached)")
    print(f"(c) commands, whole (start-up, work, files, plot), medians; the baseline sweep "
          f"{sweep_baseline['extrapolated_s']:.0f} s EXTRAPOLATED "
          f"({sweep_baseline['mean_point_s']:.3f} s x {sweep_baseline['points']} points, "
          f"from {sweep_baseline['sampled_points']}):")
    for key, row in commands.items():
        name = key.split(" [")[0]
        kind, _ = TARGETS.get(name, ("", 0.0))
        value = row["work_s"] if kind == "work seconds" else row["whole_s"]
        ratio = sweep_baseline["extrapolated_s"] / row["whole_s"] if name == "sweep" else None
        judged = key.endswith("[compiled]") and name in TARGETS
        print(f"    {key:44} whole {row['whole_s']:6.2f} s, work {row['work_s']:6.2f} s"
              + (": " + target_line(name, value, ratio) if judged else ""))
    if args.json:
        payload = {"quick": args.quick, "python": platform.python_version(),
                   "cpus": os.cpu_count(), "tree": bench_common.source_state(),
                   "trial": trial, "build": build, "sweep_baseline": sweep_baseline,
                   "commands": commands}
        args.json.write_text(json.dumps(payload, indent=2, default=float) + "\n")
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
