"""Compare this tree's work with an earlier commit's in instructions, not seconds: each workload
run once per tree under valgrind's callgrind, which counts the instructions executed, the same
on a busy machine as on an idle one (the wall-clock comparison, ``bench_versions.py``, is only
as good as the machine is quiet).

Usage::

    python benchmarks/bench_instructions.py REV [--workloads trial,sweep,...] [--json FILE]

``REV`` is checked out into a temporary git worktree (removed at the end); each workload runs
``python`` with ``PYTHONPATH`` set to either tree (the same interpreter, packages and SUNDIALS)
under ``valgrind --tool=callgrind``. Printed per workload and tree, in millions of
instructions: the whole process, its imports (``PyImport_ImportModuleLevelObject``, inclusive:
the modules' code as they load), the rest (the work), and inside the rest what ran in C through
ctypes (``ffi_call``, inclusive: the compiled engine); then this tree's against ``REV``'s.

The workloads (all on the compiled engine, all in one process): ``trial``, the 10-s trial of
``bench_engine.py``; ``sweep``, ``leap-opt sweep``; ``orbit``, ``leap-opt sweep --method
orbit``; ``codesign``, ``leap-opt codesign``; the commands
with ``--workers 1``, so that every point runs in the measured process. Under callgrind a
workload runs some 50 times slower than natively: the sweeps take every tenth stiffness of
the Fig. 4 grid (33 trials; :data:`SMALL_SWEEP`), the co-design the default one's search for
10 % damping alone (:data:`SMALL_CODESIGN`).

What instruction counts do not see: cache misses, branch mispredictions and memory traffic, and
the worker processes' start-up in a pool. Needs valgrind (Debian: ``apt install valgrind``).
This is a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from bench_common import checked_out  # benchmarks/ is the script's folder, first on sys.path

HERE = Path(__file__).resolve().parent.parent
#: The 10-s trial, through the public API both trees share.
TRIAL = ("from leap_opt import Integration, load_model, simulate\n"
         "simulate(load_model(), duration=10.0, integration=Integration(engine='compiled'))\n")
#: The Fig. 4 sweep on every tenth stiffness of its grid (33 points, not 303): the same
#: trials, sampled across the grid (``{model}``: the tree's Table I model file).
SMALL_SWEEP = """name: Fig. 4 stiffness sweep, every tenth stiffness
model: {model}
stiffness_N_m: {{start: 200, stop: 2000, points: 11}}
damping_ratios: [0.0, 0.05, 0.10]
duration_s: 10.0
integrator: cvodes
"""
#: The default co-design for 10 % damping alone (of its three ratios): the same searches.
SMALL_CODESIGN = """name: spring co-design, 10 % damping
model: {model}
controller: bang-bang
objective: height
design:
  - {{path: spring.stiffness_N_m, min: 200, max: 3000, tolerance: 1.0}}
damping_ratios: [0.10]
bracket_points: 15
"""
#: Each workload's arguments to ``python`` (``{out}``: a new folder for a command's results,
#: ``{sweep}`` and ``{codesign}``: the small sweep's and co-design's problem files).
WORKLOADS = {
    "trial": ["-c", TRIAL],
    "sweep": ["-m", "leap_opt", "sweep", "--problem", "{sweep}"],
    "orbit": ["-m", "leap_opt", "sweep", "--problem", "{sweep}", "--method", "orbit"],
    "codesign": ["-m", "leap_opt", "codesign", "--problem", "{codesign}"],
}
#: What every command workload adds: one process, the compiled engine, a new results folder.
COMMAND_OPTIONS = ["--workers", "1", "--engine", "compiled", "--out", "{out}"]
#: The functions whose inclusive counts are reported, by a pattern of callgrind_annotate's
#: lines (the outermost entry: its recursive entries carry a ``'2`` suffix).
PARTS = {"imports": r":PyImport_ImportModuleLevelObject \[", "ctypes C": r":ffi_call \["}
#: How much more work this tree may do and still count as the same speed.
WITHIN = 0.05


def count(tree: Path, args: list[str], scratch: Path, label: str) -> dict[str, float]:
    """Instructions [millions] of one workload on ``tree``: the whole process and each of
    :data:`PARTS`, and the work (the whole less the imports)."""
    out = scratch / f"{label}.callgrind"
    folder = scratch / f"{label}-results"
    shutil.rmtree(folder, ignore_errors=True)
    fill: dict[str, Path] = {"{out}": folder}
    for key, text in (("sweep", SMALL_SWEEP), ("codesign", SMALL_CODESIGN)):
        fill[f"{{{key}}}"] = scratch / f"{label}-{key}.yaml"
        fill[f"{{{key}}}"].write_text(text.format(model=tree / "models" / "leap_table1.yaml"))
    if args[0] == "-m":
        args = [*args, *COMMAND_OPTIONS]
    for key, value in fill.items():
        args = [a.replace(key, str(value)) for a in args]
    command = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable,
               *args]
    env = dict(os.environ, PYTHONPATH=str(tree))
    run = subprocess.run(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True, cwd=scratch)
    if run.returncode != 0:
        raise RuntimeError(f"{label} failed (exit {run.returncode}):\n{run.stderr[-2000:]}")
    annotated = subprocess.run(["callgrind_annotate", "--inclusive=yes", str(out)],
                               check=True, capture_output=True, text=True).stdout
    total = re.search(r"([\d,]+) \(100\.0+%\)\s+PROGRAM TOTALS", annotated)
    if total is None:
        raise RuntimeError(f"no program total in callgrind_annotate's output for {label}")
    counts = {"whole": _millions(total.group(1))}
    for name, pattern in PARTS.items():
        line = next((entry for entry in annotated.splitlines() if re.search(pattern, entry)),
                    None)
        counts[name] = 0.0 if line is None else _millions(line.split()[0])
    counts["work"] = counts["whole"] - counts["imports"]
    return counts


def _millions(text: str) -> float:
    return int(text.replace(",", "")) / 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rev", help="the earlier commit to compare with")
    parser.add_argument("--workloads", default="trial,sweep,orbit,codesign",
                        help=f"comma-separated, of {', '.join(WORKLOADS)} (default: all)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the numbers here")
    args = parser.parse_args()
    chosen = args.workloads.split(",")
    unknown = [w for w in chosen if w not in WORKLOADS]
    if unknown or shutil.which("valgrind") is None:
        parser.error(f"unknown workload {unknown[0]!r}" if unknown else "valgrind not found")
    report: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as scratch_name, \
            checked_out(HERE, args.rev, Path(scratch_name) / "before") as before:
        for workload in chosen:
            report[workload] = {label: count(tree, WORKLOADS[workload], Path(scratch_name),
                                             f"{workload}-{label}")
                                for label, tree in (("before", before), ("now", HERE))}
            print(f"{workload} done", flush=True)
    print(f"\nmillions of instructions, {args.rev} (before) and this tree (now); the work "
          f"within {100 * WITHIN:g} % or not:")
    print(f"  {'workload':9} {'part':9} {'before':>9} {'now':>9} {'now/before':>10}")
    for workload, trees in report.items():
        old, new = trees["before"], trees["now"]
        for part in ("whole", "imports", "work", "ctypes C"):
            ratio = f"x{new[part] / old[part]:.3f}" if old[part] else "-"
            verdict = ""
            if part == "work":
                verdict = "within" if new[part] / old[part] <= 1 + WITHIN else "MORE WORK"
            print(f"  {workload if part == 'whole' else '':9} {part:9} {old[part]:9,.0f} "
                  f"{new[part]:9,.0f} {ratio:>10} {verdict}")
    if args.json:
        args.json.write_text(json.dumps({"rev": args.rev, "millions": report}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
