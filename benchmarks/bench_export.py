"""The host's nanoseconds per step of the exported C laws (``leap-opt export``): a benchmark, not
a test.

Usage::

    python benchmarks/bench_export.py [--steps N] [--repeats R]

For ``sampled-bang-bang``, ``servo-bang-bang``, ``sampled-apex-regulator``,
``sampled-optimal-replay`` and ``sampled-optimal-tracking`` (the default model, the paper's
encoders, the default ADC; the regulator for 35 mm, the comparison's optimal hop), float32
and fixed point (the formats of a typical 5-s run's ranges), it writes the library, compiles
it with the export's flags (-O2) together with a C timing loop, and runs ``step`` N times
(default 10 million) on readings that sweep the stroke through stance and flight, the ADC
through its codes and the rail's counter up and down (an apex a flight), R times (default
5). It prints
the median nanoseconds per step and the range; what they mean on the board is the operation
counts' (``leap-opt export`` prints them), not these host numbers.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
from pathlib import Path

from leap_opt import load_model
from leap_opt.control.registry import CONTROLLERS, DesignContext
from leap_opt.control.regulator import design_apex_regulator, sampled_apex_regulator
from leap_opt.control.servo import CurrentAdc, SampledLaw, Sensors, design_current_servo
from leap_opt.embedded.count import operations
from leap_opt.embedded.c_fixed import FixedFormat
from leap_opt.embedded.design import VARIANTS, ExportDesign, Provenance
from leap_opt.embedded.sil import compile_c, library, write_library
from leap_opt.studies.comparison import load_comparison_problem

TIMER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "leap_controller.h"
int main(int argc, char **argv)
{
    long steps = atol(argv[1]), k;
    leap_state s;
    struct timespec t0, t1;
    volatile float sink = 0.0f;
    (void)argc;
    leap_init(&s);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < steps; k++) {
        long phase = k % 400;  /* down and up through 1200 counts, and the ADC across codes */
        long climb = k % 20;   /* the rail's counter up and down: an apex in every flight */
        uint32_t counts = (uint32_t)(phase < 200 ? 1200 - 6 * phase : 6 * phase - 1200);
        uint32_t rail = (uint32_t)(300 + (climb < 10 ? climb : 20 - climb));
        sink += (float)leap_step(&s, counts, (uint16_t)(2089 + (k * 7) % 823), rail).duty;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.3f\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / steps);
    return sink == 12345.0f;
}
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=10_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    model = load_model()
    sensors = Sensors(adc=CurrentAdc())
    regulator = sampled_apex_regulator(design_apex_regulator(model, 0.035), model, 1000.0,
                                       sensors).board_law
    problem, path = load_comparison_problem()
    context = DesignContext(problem, path, model)
    boards = {name: CONTROLLERS[name].design(context)[0].board_law
              for name in ("sampled-optimal-replay", "sampled-optimal-tracking")}
    laws = (("sampled-bang-bang", SampledLaw(model, 1000.0, sensors)),
            ("servo-bang-bang", SampledLaw(model, 1000.0, sensors, design_current_servo(model))),
            ("sampled-apex-regulator", regulator), *boards.items())
    for (name, law), variant in ((law, v) for law in laws for v in VARIANTS):
        design = ExportDesign(law, Provenance("benchmark", "", name, "", "", {}),
                              variant=variant)
        fixed = None
        if variant == "fixed":  # (the ranges of a 5-s run of each)
            fixed = (FixedFormat.choose_apex(design, 27, 515, 2422, 22.0)
                     if design.regulator is not None else
                     FixedFormat.choose_tracking(design, 1200, 100)
                     if design.tracking is not None else
                     FixedFormat.choose(design, 27, 1.0, 2.2))
        with tempfile.TemporaryDirectory() as folder:
            _, c = write_library(design, Path(folder), fixed)
            timer = Path(folder) / "timer.c"
            timer.write_text(TIMER)
            program = compile_c([c, timer], Path(folder) / "timer", shared=False)
            times = [float(subprocess.run([str(program), str(args.steps)], capture_output=True,
                                          text=True, check=True).stdout)
                     for _ in range(args.repeats)]
        ops = operations(library(design, fixed)[1], design.prefix)
        print(f"{name} ({variant}): {statistics.median(times):.1f} ns a step (median of "
              f"{args.repeats}; {min(times):.1f} to {max(times):.1f}); counted: "
              + ", ".join(f"{n} {kind.replace('_', ' ')}" for kind, n in ops.items() if n))


if __name__ == "__main__":
    main()
