"""Benchmark what one point of the orbit sweep costs, piece by piece, in one run.

Usage::

    python benchmarks/bench_orbit.py [--quick] [--json FILE] [--repeats N]

At the default model's 600 N/m and 10 % damping, at the orbit tolerances (rtol 1e-6, atol
1e-8), medians of ``--repeats`` alternating calls per engine:

(a) one hop, apex to apex, integrated without derivatives (what a chord Newton step costs);
(b) that hop's forward sensitivities in the four section directions, mode by mode, of the
    hopper's five states alone (what an orbit without design fields integrates) and with the
    six energy integrals (what energy gradients need), with their internal steps;
(c) a continued orbit (``periodic_orbit`` from the solved orbit's apex and Jacobian, as the
    sweep continues one point from the last), split into its hops, sensitivities, the guards'
    derivatives and the rest (Python), and a period-2 orbit at 300 N/m, undamped, likewise.

The orbit sweep has no scipy counterpart to measure against; its whole command is timed by
``bench_engine.py``. This is a benchmark, not a test: it prints a table and optionally writes
JSON.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import bench_common  # benchmarks/ is the script's folder, first on sys.path
import leap_opt
from leap_opt import Integration
from leap_opt.control.controllers import BangBang
from leap_opt.hoppers.leap.dynamics import STATE_NAMES
from leap_opt.engines.integration import PRECISE_TOLERANCES
from leap_opt.analysis.orbit import periodic_orbit, section_rows
from leap_opt.analysis.simulation import solver_for_model


class _Clock:
    """Wall time spent in a solver's ``run``, ``propagate`` and ``guard_derivatives``, and the
    internal steps of its sensitivities (compiled engine), while installed on it."""

    PARTS = ("run", "propagate", "guard_derivatives")

    def __init__(self, solver: Any) -> None:
        self.solver, self.spent = solver, dict.fromkeys(self.PARTS, 0.0)
        for name in self.PARTS:
            setattr(solver, name, self._timed(name, getattr(solver, name)))

    def _timed(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            started = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.spent[name] += time.perf_counter() - started
        return call

    def remove(self) -> None:
        for name in self.PARTS:
            delattr(self.solver, name)  # the class's methods again


def bench_point(engine: str, repeats: int) -> dict[str, Any]:
    """(a)-(c) on one engine: medians [s] and the sensitivities' steps."""
    model = leap_opt.load_model().with_spring(600.0, 0.10)
    integration = Integration(engine=engine).with_tolerances(PRECISE_TOLERANCES)
    controller = BangBang()
    solver = solver_for_model(model, controller, integration, ())
    orbit = periodic_orbit(model, integration=integration, gradient_fields=())
    start = orbit.start

    def hop() -> Any:
        return solver.run(model, controller, start, 3.0, output_interval_s=3.0,
                          stop_at_apex=True)

    run = hop()
    segments = run.segments
    section = section_rows(solver.system)

    def sensitivities(n_rows: int) -> int:
        steps = solver.steps
        for seg in segments:  # each mode from its own start: the cost, not the chained value
            solver.propagate(seg.x0, seg.p, seg.t1 - seg.t0,
                             section.directions(n_rows, len(section.rows)),
                             np.zeros((seg.p.size, len(section.rows))))
        return solver.steps - steps

    soft = leap_opt.load_model().with_spring(300.0, 0.0)
    period_2 = periodic_orbit(soft, integration=integration, gradient_fields=(),
                              periods=(2,))
    calls = {
        "hop": hop,
        "sensitivities, the state alone": lambda: sensitivities(len(STATE_NAMES)),
        "sensitivities, with the energy integrals": lambda: sensitivities(solver.n_state),
        "continued orbit": lambda: periodic_orbit(
            model, integration=integration, gradient_fields=(), start=start,
            start_jacobian=orbit.return_map_jacobian),
        "continued period-2 orbit": lambda: periodic_orbit(
            soft, integration=integration, gradient_fields=(), start=period_2.start,
            start_jacobian=period_2.return_map_jacobian, periods=(2, 1)),
    }
    times: dict[str, list[float]] = {name: [] for name in calls}
    parts = {name: dict.fromkeys(_Clock.PARTS, 0.0) for name in calls if "orbit" in name}
    steps = {name: fn() for name, fn in calls.items() if name.startswith("sensitivities")}
    for _ in range(repeats):  # alternate, so that noise hits all alike
        for name, fn in calls.items():
            clock = _Clock(solver) if name in parts else None
            elapsed, _ = bench_common.timed(fn)
            times[name].append(elapsed)
            if clock is not None:
                clock.remove()
                for part, spent in clock.spent.items():
                    parts[name][part] += spent / repeats
    return {"medians_s": {name: statistics.median(t) for name, t in times.items()},
            "parts_s": parts, "sensitivity_steps": steps, "hop_steps": _hop_steps(solver, hop),
            "segments": len(segments)}


def _hop_steps(solver: Any, hop: Callable[[], Any]) -> int:
    """The internal steps of one hop."""
    steps = solver.steps
    hop()
    return solver.steps - steps


def main(argv: list[str] | None = None) -> int:
    parser = bench_common.parser(__doc__.splitlines()[0], "alternating calls (15; quick 3)")
    args = parser.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 15)
    engines = bench_common.engines_here()
    print(bench_common.header(engines))
    print(f"one orbit-sweep point at 600 N/m and 10 % damping (rtol {PRECISE_TOLERANCES[0]:g}, "
          f"atol {PRECISE_TOLERANCES[1]:g}), medians of {repeats}:")
    results = {}
    for engine in engines:
        r = results[engine] = bench_point(engine, repeats)
        m, steps = r["medians_s"], r["sensitivity_steps"]
        print(f"  [{engine}] (a) a hop: {1000 * m['hop']:.2f} ms, {r['hop_steps']} steps, "
              f"{r['segments']} modes")
        for name in ("sensitivities, the state alone", "sensitivities, with the energy integrals"):
            counted = f", {steps[name]} steps" if steps[name] else ""  # (CasADi's: not counted)
            print(f"  [{engine}] (b) {name}: {1000 * m[name]:.2f} ms{counted}")
        for name in ("continued orbit", "continued period-2 orbit"):
            parts = r["parts_s"][name]
            rest = m[name] - sum(parts.values())
            print(f"  [{engine}] (c) {name}: {1000 * m[name]:.2f} ms: hops "
                  f"{1000 * parts['run']:.2f}, sensitivities {1000 * parts['propagate']:.2f}, "
                  f"guards' derivatives {1000 * parts['guard_derivatives']:.2f}, the rest "
                  f"{1000 * rest:.2f} (means)")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
