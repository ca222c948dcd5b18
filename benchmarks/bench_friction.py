"""Benchmark what friction costs the simulator, and check the regularisation's limit, in one run.

Usage::

    python benchmarks/bench_friction.py [--quick] [--json FILE] [--repeats N]

(a) One 10-s trial of the default model, warm, at the default tolerances (rtol 1e-4, atol
    1e-5), without friction and with Table II's 0.349 N on the stroke plus 1 N on the rail;
    medians of ``--repeats`` alternating runs per engine, with steps and the ratio of the two.
    The scipy baseline's trial without friction (``scipy_baseline``, LSODA) is timed beside them.
(b) The stick-slip events a hybrid friction model would add: the zero crossings of the stroke
    rate q2' and the torso rate q1' over the friction trial (each would be a located event and
    a solver restart), against the trial's own events.
(c) The regularisation's limit: steady heights at slip speeds 1e-4 to 1e-7 m/s at rtol 1e-8,
    relative to the 1e-7 run.

This is a benchmark, not a test: it prints a table and optionally writes JSON.
"""

from __future__ import annotations

import json
import statistics
from typing import Any

import numpy as np
import scipy_baseline as baseline  # benchmarks/ is the script's folder, first on sys.path

import bench_common
from bench_common import timed
import leap_opt
from leap_opt import Integration
from leap_opt.engines.integration import SIMULATION_TOLERANCES
from leap_opt.hoppers.leap.model import with_fields

RTOL, ATOL = SIMULATION_TOLERANCES
FRICTION = {"friction.stroke_breakaway_N": 0.349, "friction.stroke_sliding_N": 0.349,
            "friction.rail_sliding_N": 1.0}


def bench_trials(repeats: int, engines: list[str]) -> dict[str, Any]:
    """(a) and (b)."""
    models = {"none": leap_opt.load_model(),
              "friction": with_fields(leap_opt.load_model(), FRICTION)}
    runs = {(e, m): leap_opt.simulate(models[m], integration=Integration(engine=e))
            for e in engines for m in models}  # warm
    times: dict[str, list[float]] = {f"{e} {m}": [] for e, m in runs} | {"baseline": []}
    for _ in range(repeats):
        for (e, m) in runs:
            elapsed, runs[e, m] = timed(leap_opt.simulate, models[m],
                                        integration=Integration(engine=e))
            times[f"{e} {m}"].append(elapsed)
        elapsed, _ = timed(baseline.steady_state_height, models["none"], 10.0, RTOL, ATOL)
        times["baseline"].append(elapsed)
    run = runs[engines[0], "friction"]
    crossings = {name: int((np.diff(np.sign(run.states[:, row])) != 0).sum())
                 for name, row in (("q2_dot", 3), ("q1_dot", 2))}
    return {"medians_s": {k: statistics.median(v) for k, v in times.items()},
            "steps": {f"{e} {m}": r.solver.steps for (e, m), r in runs.items()},
            "heights_m": {f"{e} {m}": r.steady_state_height_m for (e, m), r in runs.items()},
            "events": run.solver.events, "rate_zero_crossings": crossings}


def bench_limit(quick: bool) -> dict[str, float]:
    """(c)."""
    speeds = (1e-4, 1e-5, 1e-7) if quick else (1e-4, 1e-5, 1e-6, 1e-7)
    heights = {}
    for eps in speeds:
        model = with_fields(leap_opt.load_model(), {**FRICTION, "friction.slip_speed_m_s": eps})
        heights[eps] = leap_opt.simulate(model, duration=3.0 if quick else 10.0,
                                         integration=Integration(rtol=1e-8, atol=1e-10)
                                         ).apex_heights_m
    return {f"{eps:g}": float(np.abs(heights[eps] / heights[1e-7] - 1).max())
            for eps in speeds[:-1]}


def main(argv: list[str] | None = None) -> int:
    parser = bench_common.parser(__doc__.splitlines()[0], "alternating trials (5; quick 2)")
    args = parser.parse_args(argv)
    repeats = args.repeats or (2 if args.quick else 5)
    engines = bench_common.engines_here()
    print(bench_common.header(engines))
    trials = bench_trials(repeats, engines)
    m = trials["medians_s"]
    print(f"(a) one 10-s trial, warm, medians of {repeats} (rtol {RTOL:g}, atol {ATOL:g}); "
          f"scipy baseline without friction {m['baseline']:.3f} s:")
    for e in engines:
        none, friction = m[f"{e} none"], m[f"{e} friction"]
        print(f"    {e:>8}: no friction {1000 * none:7.1f} ms ({trials['steps'][e + ' none']} "
              f"steps), friction {1000 * friction:7.1f} ms "
              f"({trials['steps'][e + ' friction']} steps): x{friction / none:.2f}; "
              f"{m['baseline'] / friction:.0f}x the baseline's frictionless trial")
    c = trials["rate_zero_crossings"]
    print(f"(b) stick-slip modes would add {c['q2_dot']} + {c['q1_dot']} located events (zeros "
          f"of q2' and q1') to the trial's {trials['events']}")
    limit = bench_limit(args.quick)
    print("(c) apex heights against slip speed 1e-7 m/s (rtol 1e-8): "
          + ", ".join(f"{eps} m/s {err:.1e}" for eps, err in limit.items()))
    if args.json:
        args.json.write_text(json.dumps({"trials": trials, "limit": limit}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
