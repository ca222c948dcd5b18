"""Compare this tree's speed with an earlier commit's: ``bench_engine.py`` run in alternating
processes, each tree with its own script, medians per tree and their ratios.

Usage::

    python benchmarks/bench_versions.py REV [--rounds N] [--repeats N] [--json FILE]

``REV`` is checked out into a temporary git worktree (removed at the end); each round runs
``REV``'s ``benchmarks/bench_engine.py`` on ``REV``'s package, then this tree's on this tree's
(``PYTHONPATH`` first, the same interpreter and SUNDIALS), so that the machine's noise hits both
alike. Printed per measurement (the 10-s trial on the compiled engine, and the work of the
Fig. 4 sweep, the orbit sweep and the co-design as the commands report it): the median of each
tree over the rounds, this tree's against ``REV``'s, and whether it is within 5 % (a redesign's
guard: "speed on the compiled engine within 5 % of today's"). This is a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from bench_common import checked_out  # benchmarks/ is the script's folder, first on sys.path

HERE = Path(__file__).resolve().parent.parent
#: What is compared: a name, and how to read it from bench_engine.py's JSON [s].
MEASURES = {
    "10-s trial (compiled)": lambda r: r["trial"]["medians_s"]["compiled"],
    "Fig. 4 sweep, work": lambda r: r["commands"]["sweep [compiled]"]["work_s"],
    "orbit sweep, work": lambda r: r["commands"]["sweep --method orbit [compiled]"]["work_s"],
    "co-design, work": lambda r: r["commands"]["codesign [compiled]"]["work_s"],
}
#: How much slower this tree may be and still count as the same speed.
WITHIN = 0.05


def run_bench(tree: Path, repeats: int, out: Path) -> dict[str, Any]:
    """``tree``'s bench_engine.py on ``tree``'s package, its JSON."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run([sys.executable, str(tree / "benchmarks" / "bench_engine.py"), "--repeats",
                    str(repeats), "--json", str(out)], env=env, check=True,
                   stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rev", help="the earlier commit to compare with")
    parser.add_argument("--rounds", type=int, default=3, help="alternations (default 3)")
    parser.add_argument("--repeats", type=int, default=2,
                        help="bench_engine.py's --repeats in each run (default 2)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the numbers here")
    args = parser.parse_args()
    values: dict[str, dict[str, list[float]]] = {"before": {}, "now": {}}
    with tempfile.TemporaryDirectory() as scratch, \
            checked_out(HERE, args.rev, Path(scratch) / "before") as before:
        for round_ in range(args.rounds):
            for label, tree in (("before", before), ("now", HERE)):
                result = run_bench(tree, args.repeats, Path(scratch) / f"{label}.json")
                for name, read in MEASURES.items():
                    values[label].setdefault(name, []).append(read(result))
                print(f"round {round_ + 1}/{args.rounds}: {label} ({result['tree']}) done",
                      flush=True)
    print(f"\nmedians over {args.rounds} alternating rounds; now/before (<= {1 + WITHIN:g}: "
          f"within {100 * WITHIN:g} %):")
    report = {}
    for name in MEASURES:
        old, new = (statistics.median(values[label][name]) for label in ("before", "now"))
        report[name] = {"before_s": old, "now_s": new, "ratio": new / old,
                        "runs": {label: values[label][name] for label in values}}
        verdict = "within" if new / old <= 1 + WITHIN else "SLOWER"
        print(f"  {name:24} before {old * 1000:8.1f} ms, now {new * 1000:8.1f} ms: "
              f"x{new / old:.3f} ({verdict})")
    if args.json:
        args.json.write_text(json.dumps({"rev": args.rev, "measures": report}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
