"""Check that every command's headline numbers are as accurate as they are printed.

Usage::

    python benchmarks/bench_accuracy.py [--quick] [--full] [--json FILE] [--markdown FILE]
                                        [--only COMMAND[,COMMAND]]

Per command and engine, each headline number is computed at the defaults (the tolerances the
command uses when none are given; for the optimal hop also its transcription) and against a
tight reference (rtol 1e-9, atol 1e-11; for the optimal hop twice the intervals and substeps
as well). The script prints the default value, the tight one, their relative difference and
the bound it is held to, and exits with status 1 when a number exceeds its bound:

* ``simulate``: the steady height and the energy per hop of the default model, and the heights
  of two more models (650 N/m; constant Kf at 300 N/m): 0.1 %.
* ``sweep``: the heights of a stiffness row at 10 % damping (0.1 %) and the grid's best point
  (the same point).
* ``orbit`` (``sweep --method orbit``, the co-design's evaluations): the height (0.1 %) and the
  leading Floquet multiplier (0.001, the digits printed).
* ``codesign``: the optimum at 10 % damping (its tolerance, 1 N/m) and its height (0.1 %).
* ``optimize``: the highest hop's height and its replay, its energy per hop against the tight
  simulator's for the same profile (the height objective does not price energy: equally high
  profiles differ), and the least energy per hop at the bang-bang orbit's height (0.1 %).
* ``compare-controllers``: every row's height, energy per hop, RMS and peak current (0.1 %),
  recovery (the same hops) and the mismatch columns (0.1 %). A sampled loop's numbers are the
  mean over its sample phases: they are held to the spread of the difference of two such
  means (twice its standard error), and its mismatch columns (one run each) to the phases'
  whole range.
* ``calibrate``: the hardware fit's estimates, relative to their standard errors (0.1).

The co-design, the optimal hop, the comparison and the calibration run on the CasADi engine
only with ``--full`` (minutes each); ``--markdown FILE`` writes the comparison's table as the
README has it (``benchmarks/readme_tables.py`` puts it there).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import bench_common  # benchmarks/ is the script's folder, first on sys.path
import leap_opt
from leap_opt import Integration

ROOT = Path(__file__).resolve().parent.parent

#: The reference run's tolerances.
TIGHT = {"rtol": 1e-9, "atol": 1e-11}
#: The relative bound of heights and energies.
RELATIVE = 1e-3
COMMANDS = ("simulate", "sweep", "orbit", "codesign", "optimize", "compare-controllers",
            "calibrate")
#: What runs on the CasADi engine only with --full.
SLOW_ON_CASADI = ("codesign", "optimize", "compare-controllers", "calibrate")


@dataclass
class Check:
    """One headline number at the defaults and at the tight reference, and its bound.

    ``kind`` is ``relative`` (``|default / tight - 1| <= bound``), ``absolute``
    (``|default - tight| <= bound``, in the number's unit) or ``equal``."""

    command: str
    quantity: str
    engine: str
    default: float
    tight: float
    bound: float
    kind: str = "relative"
    seconds: tuple[float, float] = (math.nan, math.nan)

    @property
    def difference(self) -> float:
        """The relative difference (``relative``) or the difference (otherwise)."""
        if self.kind == "relative":
            return self.default / self.tight - 1 if self.tight else math.inf
        return self.default - self.tight

    @property
    def ok(self) -> bool:
        """Within the bound."""
        if self.kind == "equal":
            return self.default == self.tight
        return abs(self.difference) <= self.bound

    def line(self) -> str:
        """One line of the printed table."""
        bound = "equal" if self.kind == "equal" else (
            f"{self.bound:.1e}" + (" rel" if self.kind == "relative" else " abs"))
        return (f"  {self.command:19} {self.quantity:40} {self.engine:8} {self.default:12.6g} "
                f"{self.tight:12.6g} {self.difference:+10.2e} {bound:>12}  "
                f"{'ok' if self.ok else 'EXCEEDS'}")


def tight(settings: Integration) -> Integration:
    """``settings`` with the reference tolerances."""
    return dataclasses.replace(settings, **TIGHT)


def both(fn: Callable[[Integration], Any], engine: str) -> tuple[Any, Any, float, float]:
    """``fn`` at the defaults and at the tight tolerances, with their wall times [s]."""
    settings = Integration(engine=engine)
    t_default, at_default = bench_common.timed(fn, settings)
    t_tight, at_tight = bench_common.timed(fn, tight(settings))
    return at_default, at_tight, t_default, t_tight


def check_simulate(engine: str, quick: bool) -> list[Check]:
    """The steady height and energy per hop of ``leap-opt simulate``."""
    models = {"default model": leap_opt.load_model()}
    if not quick:
        models["650 N/m"] = leap_opt.load_model(overrides=["spring.stiffness_N_m=650"])
        models["constant Kf, 300 N/m"] = leap_opt.load_model(
            str(ROOT / "models/leap_table1_constant_kf.yaml"),
            overrides=["spring.stiffness_N_m=300"])
    checks = []
    for name, model in models.items():
        d, t, td, tt = both(lambda s: leap_opt.simulate(model, integration=s), engine)
        checks.append(Check("simulate", f"height [m], {name}", engine,
                            d.steady_state_height_m, t.steady_state_height_m, RELATIVE,
                            seconds=(td, tt)))
        checks.append(Check("simulate", f"energy per hop [J], {name}", engine,
                            d.steady_energy_per_hop_J, t.steady_energy_per_hop_J, RELATIVE,
                            seconds=(td, tt)))
    return checks


def check_sweep(engine: str, quick: bool) -> list[Check]:
    """A stiffness row of the Fig. 4 sweep at 10 % damping: each point and the best one."""
    from leap_opt.studies.sweep import Axis, SweepProblem, run_sweep
    stiffness = (500, 690, 900) if quick else (300, 500, 600, 690, 771, 900, 1200)
    problem = SweepProblem("accuracy row", axes=(
        Axis("spring.stiffness_N_m", values=stiffness),
        Axis("spring.damping_ratio", values=(0.1,))))
    model = leap_opt.load_model()

    def run(settings: Integration) -> Any:
        return run_sweep(dataclasses.replace(problem, integrator=settings), model, workers=2)

    d, t, td, tt = both(run, engine)
    checks = [Check("sweep", f"height [m], {k:g} N/m", engine, hd, ht, RELATIVE,
                    seconds=(td, tt))
              for k, hd, ht in zip(stiffness, d.column("height_m"), t.column("height_m"))]
    best = [r["spring.stiffness_N_m"] for r in (d.best()[0], t.best()[0])]
    checks.append(Check("sweep", "best stiffness [N/m]", engine, *best, 0.0, "equal"))
    return checks


def check_orbit(engine: str, quick: bool) -> list[Check]:
    """The periodic orbit's height and leading Floquet multiplier (default model, and a
    period-2 spring)."""
    from leap_opt.analysis.orbit import periodic_orbit
    models = {"default model": (leap_opt.load_model(), (1,))}
    if not quick:
        models["250 N/m, period 2"] = (
            leap_opt.load_model(overrides=["spring.stiffness_N_m=250"]), (1, 2))
    checks = []
    for name, (model, periods) in models.items():
        d, t, td, tt = both(lambda s: periodic_orbit(model, integration=s, periods=periods),
                            engine)
        checks.append(Check("orbit", f"height [m], {name}", engine, d.apex_height_m,
                            t.apex_height_m, RELATIVE, seconds=(td, tt)))
        checks.append(Check("orbit", f"leading multiplier (modulus), {name}", engine,
                            float(np.abs(d.floquet_multipliers).max()),
                            float(np.abs(t.floquet_multipliers).max()), 1e-3, "absolute",
                            seconds=(td, tt)))
    return checks


def check_codesign(engine: str, quick: bool) -> list[Check]:
    """The spring co-design's optimum at 10 % damping and its height."""
    from leap_opt.studies.codesign import load_codesign_problem, run_codesign
    problem, _ = load_codesign_problem()
    problem = dataclasses.replace(problem, damping_ratios=(0.1,))
    model = leap_opt.load_model()

    def run(settings: Integration) -> Any:
        return run_codesign(dataclasses.replace(problem, integrator=settings), model,
                            workers=1)[0]

    d, t, td, tt = both(run, engine)
    path = problem.design[0].path
    return [Check("codesign", "best stiffness [N/m], 10 %", engine, d.design[path],
                  t.design[path], problem.design[0].tolerance, "absolute", seconds=(td, tt)),
            Check("codesign", "its height [m], 10 %", engine, d.height_m, t.height_m, RELATIVE,
                  seconds=(td, tt))]


def check_optimize(engine: str, quick: bool) -> list[Check]:
    """The optimal hop's height, its replay and its energy per hop, and the least energy per
    hop at the bang-bang orbit's height: the shipped transcription and simulator tolerances
    against twice the intervals and substeps with tight ones. The height objective does not
    price energy (equally high profiles draw different energies), so the highest hop's energy
    is held to the tight simulator's for the same profile."""
    from leap_opt.optimal import load_optimal_hop_problem, optimal_hop, replay
    problem, _ = load_optimal_hop_problem()
    model = leap_opt.load_model()

    def run(settings: Integration, objective: str = "height") -> Any:
        changed = dataclasses.replace(problem, simulator=settings, objective=objective)
        if settings.rtol is not None:  # the reference: a finer transcription too
            changed = dataclasses.replace(changed, intervals=problem.intervals.scaled(2),
                                          substeps=2 * problem.substeps)
        return optimal_hop(model, changed)

    d, t, td, tt = both(run, engine)
    played = replay(model, d, 1, tight(Integration(engine=engine)))
    checks = [Check("optimize", "height [m] (objective)", engine, d.height_m, t.height_m,
                    RELATIVE, seconds=(td, tt)),
              Check("optimize", "replay height [m]", engine, d.replay.height_m,
                    t.replay.height_m, RELATIVE, seconds=(td, tt)),
              Check("optimize", "energy per hop [J], the profile's", engine,
                    d.energy_per_hop_J, played.energy_per_hop_J, RELATIVE, seconds=(td, tt))]
    if not quick:
        d, t, td, tt = both(lambda settings: run(settings, "energy"), engine)
        checks.append(Check("optimize", "least energy per hop [J] (objective)", engine,
                            d.energy_per_hop_J, t.energy_per_hop_J, RELATIVE,
                            seconds=(td, tt)))
    return checks


def _mean_spread(default: Any, reference: Any) -> tuple[float, float]:
    """Relative to a sampled row's height: twice the standard error of the difference of two
    phase means (the default run's and the reference's), and the phases' whole range."""
    errors = [np.std(run.phase_heights_m, ddof=1) ** 2 / run.phases
              for run in (default, reference)]
    heights = default.phase_heights_m + reference.phase_heights_m
    return (2 * math.sqrt(sum(errors)) / default.height_m,
            (max(heights) - min(heights)) / default.height_m)


def check_comparison(engine: str, quick: bool, markdown: list[str] | None = None
                     ) -> list[Check]:
    """Every row of the controller comparison."""
    from leap_opt.studies.comparison import compare_controllers, load_comparison_problem
    problem, path = load_comparison_problem()
    if quick:
        problem = dataclasses.replace(problem, controllers=("bang-bang", "sampled-bang-bang"))
    model = leap_opt.load_model()

    def run(settings: Integration) -> Any:
        changed = dataclasses.replace(problem, integrator=dataclasses.replace(
            problem.integrator, engine=settings.engine, rtol=settings.rtol, atol=settings.atol))
        return compare_controllers(changed, model, problem_path=path, workers=2)

    d, t, td, tt = both(run, engine)
    if markdown is not None:
        markdown += comparison_table(d)
    checks = []
    for a, b in zip(d.rows, t.rows):
        if a.nominal is None or b.nominal is None:
            checks.append(Check("compare-controllers", f"{a.name}: status", engine, 0.0,
                                0.0 if a.status == b.status else 1.0, 0.0, "equal"))
            continue
        sampled = a.nominal.phases > 1
        spread, whole = (_mean_spread(a.nominal, b.nominal) if sampled
                         else (RELATIVE, RELATIVE))
        bound = max(RELATIVE, spread)
        for key, unit in (("height_m", "m"), ("energy_per_hop_J", "J"),
                          ("rms_current_A", "A"), ("peak_current_A", "A")):
            checks.append(Check("compare-controllers", f"{a.name}: {key} [{unit}]", engine,
                                getattr(a.nominal, key), getattr(b.nominal, key), bound,
                                seconds=(td, tt)))
        checks.append(Check("compare-controllers", f"{a.name}: recovery [hops]", engine,
                            float(a.recovery_hops or -1), float(b.recovery_hops or -1), 0.0,
                            "equal"))
        for case in d.cases:
            checks.append(Check("compare-controllers", f"{a.name}: height {case} [m]",
                                engine, a.robustness[case], b.robustness[case],
                                max(RELATIVE, whole)))
    return checks


def comparison_table(comparison: Any) -> list[str]:
    """The comparison's rows as the README's Markdown table."""
    lines = ["| controller | height [mm] | energy [J/hop] | copper [J/hop] | efficiency | "
             "RMS current [A] | recovery [hops] | m1 -/+20 % [mm] | b -/+20 % [mm] | "
             "Kf -/+20 % [mm] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in comparison.rows:
        n = row.nominal
        if n is None:
            lines.append(f"| {row.name} | {row.status} | | | | | | | | |")
            continue
        name = row.name
        if row.design.get("requested_height_m"):
            name += f" ({1000 * row.design['requested_height_m']:.1f} mm)"
        height = f"{1000 * n.height_m:.2f}"
        if n.phases > 1:
            height += f" ({1000 * n.height_min_m:.2f}-{1000 * n.height_max_m:.2f})"
        pairs = " | ".join(f"{1000 * row.robustness[f'{f}-20%']:.1f} / "
                           f"{1000 * row.robustness[f'{f}+20%']:.1f}" for f in ("m1", "b", "Kf"))
        lines.append(f"| {name} | {height} | {n.energy_per_hop_J:.2f} | "
                     f"{n.copper_loss_per_hop_J:.2f} | {100 * n.efficiency:.1f} % | "
                     f"{n.rms_current_A:.2f} | {row.recovery_hops} | {pairs} |")
    lines.append("")
    own = (comparison.integration.rtol, comparison.integration.atol)
    others = [f"{row.name} at rtol {row.tolerances[0]:g}, atol {row.tolerances[1]:g}"
              for row in comparison.rows if row.tolerances and row.tolerances != own]
    lines.append(f"(work {comparison.wall_time_s:.1f} s on {comparison.workers} workers, "
                 f"engine {comparison.integration.engine}, rtol {own[0]:g}, atol {own[1]:g}"
                 + "".join(f"; {text}" for text in others) + ")")
    return lines


def check_calibrate(engine: str, quick: bool) -> list[Check]:
    """The hardware fit's estimates, each against its standard error."""
    from leap_opt.studies.calibration import calibrate, load_calibration_problem
    problem, path = load_calibration_problem(ROOT / "problems/calibrate_hardware.yaml")
    problem = dataclasses.replace(problem, profile=None)
    model = leap_opt.load_model()

    def run(settings: Integration) -> Any:
        return calibrate(dataclasses.replace(problem, integrator=settings), model,
                         problem_path=path, curves=False)

    d, t, td, tt = both(run, engine)
    return [Check("calibrate", f"{a.path} (in standard errors)", engine,
                  a.value / a.std_error, b.value / a.std_error, 0.1, "absolute",
                  seconds=(td, tt))
            for a, b in zip(d.estimates, t.estimates)]


CHECKS = {"simulate": check_simulate, "sweep": check_sweep, "orbit": check_orbit,
          "codesign": check_codesign, "optimize": check_optimize,
          "compare-controllers": check_comparison, "calibrate": check_calibrate}


def main(argv: list[str] | None = None) -> int:
    parser = bench_common.parser(__doc__.splitlines()[0], None)
    parser.add_argument("--full", action="store_true",
                        help="also the slow commands on the CasADi engine")
    parser.add_argument("--only", help="commands to check, comma-separated "
                        f"({', '.join(COMMANDS)})")
    parser.add_argument("--markdown", type=Path, metavar="FILE",
                        help="write the comparison's Markdown table (at the defaults) here")
    args = parser.parse_args(argv)
    commands = args.only.split(",") if args.only else list(COMMANDS)
    unknown = sorted(set(commands) - set(COMMANDS))
    if unknown:
        parser.error(f"unknown command {', '.join(unknown)} (choose from {', '.join(COMMANDS)})")
    engines = bench_common.engines_here()
    print(bench_common.header(engines))
    print(f"  default against tight (rtol {TIGHT['rtol']:g}, atol {TIGHT['atol']:g}):")
    print(f"  {'command':19} {'quantity':40} {'engine':8} {'default':>12} {'tight':>12} "
          f"{'diff':>10} {'bound':>12}")
    checks: list[Check] = []
    markdown: list[str] = []
    times: dict[str, float] = {}
    for command in commands:
        for engine in engines:
            if engine == "casadi" and command in SLOW_ON_CASADI and not args.full:
                continue
            started = time.perf_counter()
            if command == "compare-controllers":
                found = check_comparison(engine, args.quick,
                                         markdown if engine == engines[0] else None)
            else:
                found = CHECKS[command](engine, args.quick)
            times[f"{command} {engine}"] = time.perf_counter() - started
            for check in found:
                print(check.line(), flush=True)
            checks += found
    failed = [c for c in checks if not c.ok]
    print(f"  {len(checks) - len(failed)} of {len(checks)} within their bounds; "
          + ", ".join(f"{k} {v:.0f} s" for k, v in times.items()))
    if args.markdown and markdown:
        args.markdown.write_text("\n".join(markdown) + "\n")
    if args.json:
        args.json.write_text(json.dumps({"checks": [dataclasses.asdict(c) | {
            "difference": c.difference, "ok": bool(c.ok)} for c in checks], "times_s": times},
            indent=2) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
