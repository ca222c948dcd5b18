"""Benchmark how fast a study stops on Ctrl-C: the time from SIGINT to the command's exit.

Usage::

    python benchmarks/bench_interrupt.py [--quick] [--json FILE] [--repeats N]

A ``leap-opt sweep`` of 10-s trials (more points than it can finish here) runs on the local pool
(``--workers 2``) and on a local Dask cluster (``--scheduler local``, where ``distributed`` is
installed); once its folder holds 8 rows, SIGINT goes to its process group (as a terminal sends
it) and, 50 ms later, a second one. The script prints, per way of running, the median and the
largest time from the first SIGINT to the exit over ``--repeats`` runs, and checks each run
ended with exit status 130. ``tests/test_sweep.py`` tests the promise (exit 130, one line, no
worker left) with margins a loaded machine meets; this measures the time. This is a benchmark,
not a test.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

import bench_common  # benchmarks/ is the script's folder, first on sys.path
from leap_opt.engines.integration import compiled_engine_problem

LEAP_OPT = Path(sys.executable).with_name("leap-opt")
MODEL = Path(__file__).resolve().parent.parent / "models" / "leap_table1.yaml"


def stop_once(folder: Path, where: list[str]) -> float:
    """One run: the seconds from the first SIGINT to the command's exit."""
    points = 4000 if compiled_engine_problem() is None else 600  # more than it does by then
    study = folder / "study.yaml"
    study.write_text(yaml.safe_dump({
        "name": "stop me", "model": str(MODEL), "duration_s": 10.0,
        "axes": [{"path": "spring.stiffness_N_m", "start": 400, "stop": 1200,
                  "points": points}]}))
    out = folder / "out"
    proc = subprocess.Popen([str(LEAP_OPT), "sweep", "--problem", str(study), *where, "--out",
                             str(out)], cwd=folder, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    table = out / "sweep.csv"
    while not (table.exists() and len(table.read_text().splitlines()) > 8):
        if proc.poll() is not None:
            raise RuntimeError("the study ended before it could be stopped")
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)
    stopped = time.monotonic()
    time.sleep(0.05)
    try:
        os.killpg(proc.pid, signal.SIGINT)
    except ProcessLookupError:
        pass
    status = proc.wait(timeout=120)
    took = time.monotonic() - stopped
    if status != 130:
        raise RuntimeError(f"exit status {status}, not 130")
    return took


def main(argv: list[str] | None = None) -> int:
    parser = bench_common.parser(__doc__.splitlines()[0], "runs per way of running (5; quick 2)")
    args = parser.parse_args(argv)
    repeats = args.repeats or (2 if args.quick else 5)
    ways = {"local pool": ["--workers", "2"]}
    if importlib.util.find_spec("distributed") is not None:
        ways["local Dask cluster"] = ["--scheduler", "local"]
    print(bench_common.header(bench_common.engines_here()[:1]))
    results = {}
    for name, where in ways.items():
        times = []
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as scratch:
                times.append(stop_once(Path(scratch), where))
        results[name] = {"median_s": statistics.median(times), "max_s": max(times),
                         "times_s": times}
        print(f"{name:>18}: Ctrl-C to exit, median {results[name]['median_s']:.2f} s, largest "
              f"{results[name]['max_s']:.2f} s ({repeats} runs)")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
