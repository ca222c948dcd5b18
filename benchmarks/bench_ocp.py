"""Benchmark the optimal hop (``leap_opt.optimal.optimal_hop``) against a plain scipy optimiser.

Usage::

    python benchmarks/bench_ocp.py [--quick] [--long] [--json FILE] [--repeats N]
                                   [--scipy-intervals N] [--scipy-budget S]

The model is the shipped Table I model at k = 680 N/m and 10 % damping
(``load_model().with_spring(680, 0.1)``), the problem the shipped one
(``problems/optimal_hop.yaml``: the highest steady hop, N = 147 shooting intervals over the
stance and the free leg's flight, Rosenbrock ROS2 with 4 substeps, exact Hessian). Every timed
solve runs with ``replay_hops=0`` and starts from the bang-bang orbit's hop (no ``start``).

(a) Cold: the first call in a fresh process (a subprocess), which builds the bang-bang orbit's
    integrators, the interval functions and the NLP (``solver['build_time_s']``, which also
    includes solving the bang-bang orbit the solve starts from), then runs IPOPT
    (``solver['wall_time_s']``, which includes CasADi's set-up of the solver's functions).
(b) Warm: ``--repeats`` calls in this process after one warm-up call; each starts again from
    the bang-bang orbit's hop. Medians of the IPOPT wall time, build time and iterations,
    against the issue's target: IPOPT within 1 s (set for the former N = 100). Then ``--repeats``
    solves at k + 10 N/m warm-started from the last solution (``start=``: its primal and dual
    values), as a sweep or a co-design would chain neighbouring designs.
(c) Integrators: Rosenbrock with 2, 4 and 8 substeps and CVODES, one call each with
    ``replay_hops=3``: height, iterations, times, and the replay (the optimal profile played
    open loop in the full hybrid simulator); the prediction error is
    ``|replay - height| / height``. Build times here include building that variant's interval
    functions.
(d) A straightforward scipy optimiser, direct single shooting, run in the same process:

    * the stance voltage as N piecewise-constant values (``--scipy-intervals``, 20 by default,
      not leap-opt's 147) on a uniform grid over the bang-bang orbit's stance time, the last one
      held until lift-off, 0 V in flight (as leap-opt without flight actuation); started from
      the bang-bang law's voltages at the interval midpoints (one hop of
      ``tests/reference_scipy.py``'s simulator);
    * the hop in the full hybrid model of ``tests/reference_scipy.py`` (its right-hand side and
      contact guards: compliant ground, both stroke stops, R-L coil), solved by
      ``scipy.integrate.solve_ivp`` (LSODA, the fastest of its stiff methods here; rtol 1e-8,
      atol 1e-10, steps <= 1 ms), a new solve at every contact change, apex and voltage step;
    * the objective: the foot clearance at the 3rd apex from the bang-bang orbit's apex state,
      an APPROXIMATION of the periodic hop's height (how far it is from the 6th apex is
      reported for the final profile);
    * ``scipy.optimize.minimize(method="SLSQP")`` with forward differences (step 1e-3 of the
      maximum voltage) until it converges or ``--scipy-budget`` seconds have passed.

    Its wall time is compared with leap-opt's warm IPOPT time, and so are the times it took
    to come within 1 % of leap-opt's height and within 0.1 % of its own final one. The
    shooting optimiser is smaller (N = 20) than leap-opt's problem, so its time is also
    EXTRAPOLATED to leap-opt's N: a hop timed at that N, times the evaluations per iteration at
    that N (N + 1 for the gradient plus the line-search evaluations measured at N = 20), times
    the iterations it took at N = 20. That is a LOWER BOUND: more variables take SLSQP more
    iterations. ``--long`` runs it at leap-opt's N instead (at N = 100: about half an hour on 2
    cores).

    It does not solve the same problem: it optimises the full hybrid model, where the stroke
    may hit its stops, while leap-opt's transcription keeps the stroke between them (a state
    constraint) and takes only the extended stop's impact, as plastic. Its heights are not
    bounded by leap-opt's. Two checks tell the simulators apart from the problems: leap-opt's
    profile played by the scipy hop from leap-opt's predicted apex (against leap-opt's
    replay), and the scipy optimiser's best profile played in leap-opt's simulator.

``--quick`` is a smoke run: one warm repeat, no integrator variants, 8 scipy intervals and a
20-s scipy budget. This is a benchmark, not a test: it prints tables (the scipy optimiser's
progress goes to stderr) and optionally writes JSON.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

import bench_common  # benchmarks/ is the script's folder, first on sys.path
from bench_common import timed
import leap_opt
from leap_opt.control.controllers import VoltageProfile
from leap_opt.hoppers.leap.model import Model, with_fields
from leap_opt.optimal import OptimalHop, OptimalHopProblem, load_optimal_hop_problem, optimal_hop
from leap_opt.analysis.orbit import Orbit

STIFFNESS_N_M, DAMPING_RATIO = 680.0, 0.1
WARM_TARGET_S = 1.0            # the target: IPOPT within 1 s (set for N = 100)
REPLAY_HOPS = 3                # the replay of each integrator variant
VARIANTS = (("rosenbrock", 2), ("rosenbrock", 4), ("rosenbrock", 8), ("cvodes", None))
REFERENCE = Path(__file__).resolve().parent.parent / "tests" / "reference_scipy.py"
SCIPY_RTOL, SCIPY_ATOL, SCIPY_MAX_STEP = 1e-8, 1e-10, 1e-3
SCIPY_HOPS = 3                 # the objective: the apex after this many hops
SCIPY_CHECK_HOPS = 6           # ... compared with this one for the final profile
FD_STEP = 1e-3                 # forward-difference step, in units of the maximum voltage
HEIGHT_SCALE = 0.01            # the objective in cm
NEAR_LEAP_OPT = 0.01           # "within 1 %" of leap-opt's height
NEAR_OWN = 0.001               # "within 0.1 %" of the scipy optimiser's own final height
LEAP_OPT_SIMULATOR = leap_opt.Integration(rtol=1e-7, atol=1e-9)

# the first call in a fresh interpreter: the parent reads the JSON line it prints
COLD_CALL = """
import json, time
started = time.perf_counter()
from leap_opt import load_model
from leap_opt.optimal import load_optimal_hop_problem, optimal_hop
imported = time.perf_counter()
model = load_model().with_spring({stiffness!r}, {ratio!r})
problem, _ = load_optimal_hop_problem()
called = time.perf_counter()
hop = optimal_hop(model, problem, replay_hops=0)
done = time.perf_counter()
print(json.dumps({{"import_s": imported - started, "call_s": done - called,
                  "status": hop.status, "height_m": hop.height_m,
                  "build_time_s": hop.solver["build_time_s"],
                  "wall_time_s": hop.solver["wall_time_s"],
                  "iterations": hop.solver["iterations"]}}))
"""




# --- leap-opt --------------------------------------------------------------------------------

def leap_opt_intervals(problem: OptimalHopProblem) -> int:
    """N: the problem's shooting intervals (each with its own voltage)."""
    intervals = problem.intervals
    return (intervals.stance + intervals.flight_up
            + (intervals.flight_down if problem.flight_actuation else 0))


def solver_row(hop: OptimalHop, call_s: float) -> dict[str, Any]:
    """What one ``optimal_hop`` call reports, with its wall time [s] seen from outside."""
    return {"status": hop.status, "height_m": hop.height_m, "call_s": call_s,
            "build_time_s": hop.solver["build_time_s"], "wall_time_s": hop.solver["wall_time_s"],
            "iterations": hop.solver["iterations"]}


def bench_cold() -> dict[str, Any]:
    """(a): the first call in a fresh interpreter."""
    code = COLD_CALL.format(stiffness=STIFFNESS_N_M, ratio=DAMPING_RATIO)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_warm(model: Model, problem: OptimalHopProblem, repeats: int) -> dict[str, Any]:
    """(b): the first call in this process, then ``repeats`` timed calls."""
    first_s, hop = timed(optimal_hop, model, problem, replay_hops=0)
    first = solver_row(hop, first_s)
    runs = []
    for _ in range(repeats):
        elapsed, hop = timed(optimal_hop, model, problem, replay_hops=0)
        runs.append(solver_row(hop, elapsed))
    median = {key: statistics.median(run[key] for run in runs)
              for key in ("call_s", "build_time_s", "wall_time_s", "iterations")}
    # a warm start from a solution: the neighbouring spring (+10 N/m), as a sweep or a
    # co-design would chain them
    neighbour = model.with_spring(model.spring.stiffness_N_m + 10.0,
                                  model.spring.damping_ratio)
    chained = []
    for _ in range(repeats):
        elapsed, next_hop = timed(optimal_hop, neighbour, problem, replay_hops=0, start=hop)
        chained.append(solver_row(next_hop, elapsed))
    chained_median = {key: statistics.median(run[key] for run in chained)
                      for key in ("call_s", "build_time_s", "wall_time_s", "iterations")}
    return {"intervals": leap_opt_intervals(problem), "first_in_process": first,
            "runs": runs, "median": median, "from_neighbour": chained,
            "from_neighbour_median": chained_median,
            "statuses": sorted({run["status"] for run in runs}),
            "height_m": runs[-1]["height_m"], "bang_bang_height_m": hop.bang_bang.apex_height_m,
            "target_s": WARM_TARGET_S, "target_met": median["wall_time_s"] <= WARM_TARGET_S}


def bench_variants(model: Model, problem: OptimalHopProblem,
                   variants: Sequence[tuple[str, int | None]]
                   ) -> tuple[list[dict[str, Any]], OptimalHop]:
    """(c): one call per integrator variant, with a replay; also the default variant's hop."""
    rows, default_hop = [], None
    for integrator, substeps in variants:
        variant = dataclasses.replace(problem, integrator=integrator,
                                      substeps=substeps or problem.substeps)
        elapsed, hop = timed(optimal_hop, model, variant, replay_hops=REPLAY_HOPS)
        row = {"integrator": integrator, "substeps": substeps, **solver_row(hop, elapsed)}
        if hop.replay is not None:
            row.update(replay_mode=hop.replay.mode, replay_height_m=hop.replay.height_m,
                       replay_apexes_m=hop.replay.apex_heights_m.tolist(),
                       prediction_error=abs(hop.replay.height_m - hop.height_m) / hop.height_m)
        rows.append(row)
        if (integrator, substeps) == (problem.integrator, problem.substeps):
            default_hop = hop
    if default_hop is None:  # the default variant is not in the list: solve it for (d)
        default_hop = optimal_hop(model, problem, replay_hops=REPLAY_HOPS)
    return rows, default_hop


# --- the scipy optimiser ---------------------------------------------------------------------

def load_reference() -> ModuleType:
    """``tests/reference_scipy.py``, the independent plain-scipy model the tests check against."""
    spec = importlib.util.spec_from_file_location("reference_scipy", REFERENCE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


class ScipyHop:
    """Hops of the full hybrid model in plain scipy under an open-loop stance voltage profile.

    The equations and contact guards are ``tests/reference_scipy.py``'s; the loop around them
    follows the profile: flight at 0 V, at every touchdown the stance intervals from the start
    (the last one held until lift-off), the apex located after lift-off.

    Parameters
    ----------
    reference : module
        ``tests/reference_scipy.py`` (:func:`load_reference`).
    model : Model
        The hopper.
    """

    def __init__(self, reference: ModuleType, model: Model) -> None:
        self.reference = reference
        self.params = reference._parameters(model)

    def _margin(self, contact: str) -> Callable[[float, np.ndarray], float]:
        """``min(d, vmax + d')`` of a contact: positive while it pushes."""
        vmax = self.params["vmax"]

        def margin(t: float, x: np.ndarray) -> float:
            d, rate = self.reference._penetrations(self.params, x)[contact]
            return min(d, vmax + rate)

        return margin

    def _guards(self, active: dict[str, bool], armed: bool) -> list[tuple[str, Callable]]:
        """(name, event function) pairs that end the current mode."""
        ref = self.reference
        guards = []
        for contact in ref.CONTACTS:
            margin = self._margin(contact)
            if active[contact]:
                guards.append((contact, ref._event(margin, -1.0)))
            else:
                guards.append((contact, ref._event(
                    lambda t, x, m=margin: m(t, x) - ref.ENGAGE_HYSTERESIS, 1.0)))
        if armed and not active["ground"]:
            guards.append(("apex", ref._event(lambda t, x: x[2] - x[3], -1.0)))
        return guards

    def apexes(self, x0: np.ndarray, durations_s: np.ndarray, voltages_V: np.ndarray,
               hops: int, time_limit_s: float) -> np.ndarray:
        """Foot apex heights [m] of up to ``hops`` hops from the apex state ``x0``.

        Parameters
        ----------
        x0 : ndarray
            ``q1, q2, q1', q2', I`` at an apex.
        durations_s, voltages_V : ndarray
            The stance intervals' lengths [s] and voltages [V].
        hops : int
            Stop at this apex.
        time_limit_s : float
            Or at this time [s] (fewer apexes: the hopper stayed on the ground).

        Returns
        -------
        ndarray
            The apex heights, in order.
        """
        ref, params = self.reference, self.params
        ends = np.cumsum(durations_s)
        x, t = np.asarray(x0, dtype=float), 0.0
        active = {c: self._margin(c)(t, x) > ref.ENGAGE_HYSTERESIS for c in ref.CONTACTS}
        phase, touchdown, interval = "flight_down", 0.0, 0
        heights: list[float] = []
        while len(heights) < hops and t < time_limit_s:
            stance = phase == "stance"
            volts = voltages_V[interval] if stance else 0.0
            timed_end = stance and interval < len(ends) - 1
            stop = touchdown + ends[interval] if timed_end else time_limit_s
            guards = self._guards(active, armed=phase == "flight_up")
            sol = solve_ivp(ref._rhs(params, active, volts), (t, stop), x, method="LSODA",
                            rtol=SCIPY_RTOL, atol=SCIPY_ATOL, max_step=SCIPY_MAX_STEP,
                            events=[fn for _, fn in guards])
            if sol.status < 0:
                raise RuntimeError(f"solve_ivp failed at t = {t:.9g} s: {sol.message}")
            if sol.status == 0:  # the interval's end (or the time limit)
                t, x = stop, sol.y[:, -1]
                if timed_end:
                    interval += 1
                continue
            t_event, i = min((te[0], i) for i, te in enumerate(sol.t_events) if te.size)
            name = guards[i][0]
            t, x = float(t_event), np.array(sol.y_events[i][0], dtype=float)
            if name == "apex":
                heights.append(float(x[0] - x[1]))
                phase = "flight_down"
            else:
                active[name] = not active[name]
                if name == "ground" and active[name]:  # touchdown: the profile from its start
                    phase, touchdown, interval = "stance", t, 0
                elif name == "ground":
                    phase = "flight_up"
        return np.array(heights)


def bang_bang_switches(reference: ModuleType, model: Model,
                       orbit: Orbit) -> list[tuple[float, float]]:
    """The bang-bang law's voltage switches in one stance, as (time after touchdown [s],
    voltage [V]), from the reference simulator started at the orbit's apex (its positions;
    velocities and current zero)."""
    start = with_fields(model, {"initial.torso_height_m": float(orbit.apex_state[0]),
                                "initial.stroke_m": float(orbit.apex_state[1])})
    run = reference.simulate_reference(start, duration=orbit.period_s)
    touchdown = float(run.touchdown_times_s[0])
    return [(t - touchdown, value) for t, kind, value in run.events
            if kind == "voltage_switch" and t > touchdown]


def sample_switches(switches: list[tuple[float, float]], stance_s: float, n: int) -> np.ndarray:
    """The voltage [V] at the midpoints of ``n`` uniform intervals over ``stance_s`` (0 V
    before the first switch)."""
    midpoints = (np.arange(n) + 0.5) * stance_s / n
    volts = np.zeros(n)
    for t_switch, value in switches:
        volts[midpoints >= t_switch] = value
    return volts


class ShootingProblem:
    """The single-shooting NLP: the apex height after :data:`SCIPY_HOPS` hops as a function of
    the stance voltages scaled to ``[-1, 1]``; records every evaluation and iteration.

    Parameters
    ----------
    hop : ScipyHop
        The simulator.
    x0 : ndarray
        The apex state every evaluation starts from.
    stance_s : float
        Length of the voltage grid [s] (uniform intervals).
    n : int
        Intervals.
    vmax : float
        Maximum voltage [V].
    time_limit_s : float
        Simulated time limit of one evaluation [s].
    """

    def __init__(self, hop: ScipyHop, x0: np.ndarray, stance_s: float, n: int, vmax: float,
                 time_limit_s: float) -> None:
        self.hop, self.x0, self.vmax, self.time_limit_s = hop, x0, vmax, time_limit_s
        self.durations_s = np.full(n, stance_s / n)
        self.started = time.perf_counter()
        self.evaluations: list[tuple[float, float]] = []  # (s since start, height [m])
        self.iterations: list[dict[str, float]] = []
        self.out_of_budget = False

    def apexes(self, v: np.ndarray, hops: int) -> np.ndarray:
        """Apex heights [m] of ``hops`` hops under the scaled voltages ``v``."""
        return self.hop.apexes(self.x0, self.durations_s, self.vmax * np.asarray(v), hops,
                               self.time_limit_s)

    def height(self, v: np.ndarray) -> float:
        """The objective's height [m]: the :data:`SCIPY_HOPS`-th apex (0 if never reached)."""
        heights = self.apexes(v, SCIPY_HOPS)
        value = float(heights[-1]) if heights.size == SCIPY_HOPS else 0.0
        self.evaluations.append((time.perf_counter() - self.started, value))
        return value

    def objective(self, v: np.ndarray) -> float:
        """Minus the height [cm]."""
        return -self.height(v) / HEIGHT_SCALE

    def make_callback(self, budget_s: float) -> Callable[..., None]:
        """An SLSQP callback recording each iteration and stopping after ``budget_s``."""
        def callback(intermediate_result: Any) -> None:
            elapsed = time.perf_counter() - self.started
            height = -intermediate_result.fun * HEIGHT_SCALE
            self.iterations.append({"s": elapsed, "evaluations": len(self.evaluations),
                                    "height_m": height})
            print(f"  scipy SLSQP iteration {len(self.iterations)}: {100 * height:.4f} cm, "
                  f"{len(self.evaluations)} evaluations, {elapsed:.1f} s", file=sys.stderr,
                  flush=True)
            if elapsed > budget_s:
                self.out_of_budget = True
                raise StopIteration
        return callback

    def first_within(self, height_m: float, tolerance: float) -> tuple[float, int] | None:
        """(s since start, evaluation number) of the first evaluation within ``tolerance``
        (relative) of ``height_m`` or above; None if there is none."""
        for number, (elapsed, value) in enumerate(self.evaluations, start=1):
            if value >= (1 - tolerance) * height_m:
                return elapsed, number
        return None


def leap_opt_play(model: Model, orbit: Orbit, durations_s: np.ndarray, voltages_V: np.ndarray,
                  hops: int) -> tuple[np.ndarray, tuple[float, float]]:
    """A stance profile in leap-opt's simulator, started like :func:`bang_bang_switches`
    (the orbit's apex positions, at rest): the apex heights [m] of ``hops`` hops and the
    stroke's range over them [m] (beyond ``stroke.min_m`` or ``max_m``: in a stop)."""
    profile = VoltageProfile.from_arrays([(math.inf,), tuple(durations_s), (math.inf,)],
                                         [(0.0,), tuple(voltages_V), (0.0,)])
    start = with_fields(model, {"initial.torso_height_m": float(orbit.apex_state[0]),
                                "initial.stroke_m": float(orbit.apex_state[1])})
    result = leap_opt.simulate(start, profile, duration=(hops + 1) * orbit.period_s,
                               output_interval_s=1e-4, integration=LEAP_OPT_SIMULATOR)
    stroke = result.states[:, 1]
    return result.apex_heights_m[:hops], (float(stroke.min()), float(stroke.max()))


def bench_scipy(model: Model, hop: OptimalHop, n: int, budget_s: float,
                extrapolate_to: int) -> dict[str, Any]:
    """(d): the single-shooting optimiser at ``n`` intervals, its extrapolation to
    ``extrapolate_to`` intervals and the checks."""
    orbit = hop.bang_bang
    vmax = model.coil.max_voltage_V
    time_limit_s = 2 * SCIPY_CHECK_HOPS * orbit.period_s
    setup_started = time.perf_counter()
    reference = load_reference()
    switches = bang_bang_switches(reference, model, orbit)
    setup_s = time.perf_counter() - setup_started
    simulator = ScipyHop(reference, model)
    v0 = sample_switches(switches, orbit.stance_time_s, n) / vmax
    problem = ShootingProblem(simulator, orbit.apex_state[:5], orbit.stance_time_s, n, vmax,
                              time_limit_s)
    result = minimize(problem.objective, v0, method="SLSQP", bounds=[(-1.0, 1.0)] * n,
                      callback=problem.make_callback(budget_s),
                      options={"maxiter": 1000, "eps": FD_STEP})
    wall_s = time.perf_counter() - problem.started
    evaluations = len(problem.evaluations)
    iterations = len(problem.iterations)
    height = -result.fun * HEIGHT_SCALE
    eval_s = wall_s / evaluations
    extra_per_iteration = evaluations / max(iterations, 1) - (n + 1)  # line searches

    # one evaluation at leap-opt's interval count, for the extrapolation
    wide_eval_s, _ = timed(simulator.apexes, problem.x0,
                           np.full(extrapolate_to, orbit.stance_time_s / extrapolate_to),
                           sample_switches(switches, orbit.stance_time_s, extrapolate_to),
                           SCIPY_HOPS, time_limit_s)
    wide_iteration_s = (extrapolate_to + 1 + max(extra_per_iteration, 0.0)) * wide_eval_s
    extrapolated_s = iterations * wide_iteration_s

    # the checks: the approximation, and the two simulators on each other's profiles
    check_apexes = problem.apexes(result.x, SCIPY_CHECK_HOPS)
    stance = next(p for p in hop.phases if p.name == "stance")
    apex = np.array([hop.height_m + model.stroke.max_m, model.stroke.max_m, 0.0, 0.0, 0.0])
    scipy_on_leap = simulator.apexes(apex, stance.durations_s, stance.voltages_V, REPLAY_HOPS,
                                     time_limit_s)
    leap_replay = hop.replay.apex_heights_m[:REPLAY_HOPS] if hop.replay else np.array([])
    agreement = (float(np.max(np.abs(scipy_on_leap - leap_replay) / leap_replay))
                 if scipy_on_leap.size == leap_replay.size > 0 else math.nan)
    leap_on_scipy, stroke_range = leap_opt_play(model, orbit, problem.durations_s,
                                                vmax * result.x, SCIPY_CHECK_HOPS)

    reach_leap = problem.first_within(hop.height_m, NEAR_LEAP_OPT)
    reach_own = problem.first_within(height, NEAR_OWN)
    return {
        "intervals": n, "hops": SCIPY_HOPS, "rtol": SCIPY_RTOL, "atol": SCIPY_ATOL,
        "fd_step": FD_STEP, "budget_s": budget_s, "setup_s": setup_s,
        "wall_s": wall_s, "evaluations": evaluations, "iterations": iterations,
        "converged": bool(result.success) and not problem.out_of_budget,
        "message": (f"stopped after the {budget_s:g}-s budget" if problem.out_of_budget
                    else str(result.message)),
        "start_height_m": problem.evaluations[0][1], "height_m": height,
        "voltages_V": (vmax * result.x).tolist(),
        "evaluation_s": eval_s, "evaluations_per_iteration": evaluations / max(iterations, 1),
        "iterations_trace": problem.iterations,
        "leap_opt_height_m": hop.height_m,
        "within_1pc_of_leap_opt": reach_leap,
        "within_0.1pc_of_own_final": reach_own,
        "extrapolated_intervals": extrapolate_to, "extrapolated_evaluation_s": wide_eval_s,
        "extrapolated_iteration_s": wide_iteration_s, "extrapolated_s": extrapolated_s,
        "check_apexes_m": check_apexes.tolist(),
        "approximation_error": (abs(check_apexes[-1] - check_apexes[SCIPY_HOPS - 1])
                                / check_apexes[-1] if check_apexes.size == SCIPY_CHECK_HOPS
                                else math.nan),
        "scipy_on_leap_opt_profile_m": scipy_on_leap.tolist(),
        "leap_opt_replay_m": leap_replay.tolist(),
        "simulators_agreement": agreement,
        "leap_opt_simulator_on_scipy_profile_m": leap_on_scipy.tolist(),
        "leap_opt_simulator_stroke_range_m": stroke_range,
        "stroke_limits_m": (model.stroke.min_m, model.stroke.max_m),
    }


# --- the report ------------------------------------------------------------------------------

def print_table(rows: list[tuple[str, ...]]) -> None:
    """Rows as aligned columns, the first one a header."""
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for n, row in enumerate(rows):
        print("  ".join(cell.ljust(w) if i == 0 else cell.rjust(w)
                        for i, (cell, w) in enumerate(zip(row, widths, strict=True))).rstrip())
        if n == 0:
            print("  ".join("-" * w for w in widths))


def ratio(theirs_s: float, ours_s: float) -> str:
    """``theirs / ours`` for the tables."""
    value = theirs_s / ours_s
    return f"{value:.1f}x" if value < 100 else f"{value:.0f}x"


def cm(height_m: float) -> str:
    """A height [m] in cm, for the tables."""
    return f"{100 * height_m:.3f}"


def print_report(cold: dict[str, Any], warm: dict[str, Any], variants: list[dict[str, Any]],
                 sp: dict[str, Any]) -> None:
    """The results tables and notes."""
    med, first = warm["median"], warm["first_in_process"]
    leap_s = med["wall_time_s"]
    met = "met" if warm["target_met"] else "NOT met"
    print(f"(a), (b) leap-opt, default problem (N = {warm['intervals']})")
    print_table([
        ("what", "call [s]", "build [s]", "IPOPT [s]", "iterations", "height [cm]", "status"),
        ("cold: first call, fresh process", f"{cold['call_s']:.3f}",
         f"{cold['build_time_s']:.3f}", f"{cold['wall_time_s']:.3f}", str(cold["iterations"]),
         cm(cold["height_m"]), cold["status"]),
        ("first call in this process", f"{first['call_s']:.3f}", f"{first['build_time_s']:.3f}",
         f"{first['wall_time_s']:.3f}", str(first["iterations"]), cm(first["height_m"]),
         first["status"]),
        (f"warm (median of {len(warm['runs'])})", f"{med['call_s']:.3f}",
         f"{med['build_time_s']:.3f}", f"{med['wall_time_s']:.3f}", f"{med['iterations']:g}",
         cm(warm["height_m"]), ", ".join(warm["statuses"])),
        ("at k + 10 N/m from the solution at k (median)",
         f"{warm['from_neighbour_median']['call_s']:.3f}",
         f"{warm['from_neighbour_median']['build_time_s']:.3f}",
         f"{warm['from_neighbour_median']['wall_time_s']:.3f}",
         f"{warm['from_neighbour_median']['iterations']:g}",
         cm(warm["from_neighbour"][-1]["height_m"]),
         ", ".join(sorted({run["status"] for run in warm["from_neighbour"]}))),
    ])
    walls = ", ".join(f"{run['wall_time_s']:.3f}" for run in warm["runs"])
    print(f"warm IPOPT runs: {walls} s; "
          f"target <= {warm['target_s']:g} s: {met}; cold interpreter start-up and imports "
          f"{cold['import_s']:.3f} s (not in the call); bang-bang orbit "
          f"{cm(warm['bang_bang_height_m'])} cm")
    print("build = the bang-bang orbit the solve starts from + the NLP (and, on a first call, "
          "integrators and interval functions); IPOPT includes CasADi's solver set-up")

    if variants:
        print(f"\n(c) integrators: one call each, replay of {REPLAY_HOPS} hops")
        rows = [("integrator", "height [cm]", "iterations", "IPOPT [s]", "build [s]",
                 "replay [cm]", "replay mode", "|replay-height|/height", "status")]
        for v in variants:
            name = v["integrator"] + (f", {v['substeps']} substeps" if v["substeps"] else "")
            has_replay = "replay_height_m" in v
            rows.append((name, cm(v["height_m"]), str(v["iterations"]),
                         f"{v['wall_time_s']:.3f}", f"{v['build_time_s']:.3f}",
                         cm(v["replay_height_m"]) if has_replay else "-",
                         v.get("replay_mode", "no replay"),
                         f"{100 * v['prediction_error']:.3f} %" if has_replay else "-",
                         v["status"]))
        print_table(rows)

    print(f"\n(d) scipy single shooting (SLSQP, forward differences), N = {sp['intervals']}")
    state = "converged" if sp["converged"] else f"NOT converged: {sp['message']}"
    print(f"{sp['iterations']} iterations, {sp['evaluations']} hop evaluations "
          f"({sp['evaluations_per_iteration']:.1f} per iteration, {sp['evaluation_s']:.3f} s "
          f"each: {SCIPY_HOPS} hops), {sp['wall_s']:.1f} s, {state}; set-up (initial guess) "
          f"{sp['setup_s']:.2f} s, not counted")
    print(f"height {cm(sp['start_height_m'])} cm at the initial guess -> "
          f"{cm(sp['height_m'])} cm (leap-opt: {cm(sp['leap_opt_height_m'])} cm); per "
          f"iteration: {', '.join(cm(i['height_m']) for i in sp['iterations_trace'])} cm")
    reach_leap, reach_own = sp["within_1pc_of_leap_opt"], sp["within_0.1pc_of_own_final"]
    if reach_leap is None:
        print("never within 1 % of leap-opt's height")
    else:
        print(f"first within 1 % of leap-opt's height: evaluation {reach_leap[1]} "
              f"({reach_leap[0]:.2f} s)" + (" = the initial guess, so that criterion measures "
                                            "nothing here" if reach_leap[1] == 1 else ""))
    if reach_own is not None:
        print(f"first within 0.1 % of its own final height: evaluation {reach_own[1]} "
              f"({reach_own[0]:.2f} s)")
    apexes = sp["check_apexes_m"]
    print(f"approximation (final profile): apexes {', '.join(cm(a) for a in apexes)} cm; "
          f"apex {SCIPY_HOPS} vs {SCIPY_CHECK_HOPS}: {sp['approximation_error']:.1e}")
    print(f"simulators: leap-opt's profile from its predicted apex, scipy hop "
          f"{', '.join(cm(a) for a in sp['scipy_on_leap_opt_profile_m'])} cm vs leap-opt's "
          f"replay {', '.join(cm(a) for a in sp['leap_opt_replay_m'])} cm (max relative "
          f"difference {sp['simulators_agreement']:.1e}); scipy's best profile in leap-opt's "
          f"simulator: {', '.join(cm(a) for a in sp['leap_opt_simulator_on_scipy_profile_m'])} "
          f"cm")
    (low, high), (q_min, q_max) = (sp["leap_opt_simulator_stroke_range_m"],
                                   sp["stroke_limits_m"])
    print(f"  its stroke ranges over {1e3 * low:.2f} .. {1e3 * high:.2f} mm (stops at "
          f"{1e3 * q_min:g} and {1e3 * q_max:g} mm; leap-opt's transcription keeps it between "
          f"them)")
    extrapolate = sp["intervals"] != sp["extrapolated_intervals"]
    if extrapolate:
        print(f"EXTRAPOLATED to N = {sp['extrapolated_intervals']}: one evaluation "
              f"{sp['extrapolated_evaluation_s']:.3f} s (measured) x "
              f"{sp['extrapolated_iteration_s'] / sp['extrapolated_evaluation_s']:.0f} per "
              f"iteration x {sp['iterations']} iterations (N = {sp['intervals']}'s count) = "
              f"{sp['extrapolated_s']:.0f} s, a LOWER BOUND: more variables take more "
              f"iterations")
    if sp["height_m"] > sp["leap_opt_height_m"]:
        gain = sp["height_m"] / sp["leap_opt_height_m"] - 1
        print(f"NOTE: the scipy optimiser's hop is {100 * gain:.1f} % higher than leap-opt's "
              f"optimum (see the check in leap-opt's simulator above): it optimises the full "
              f"hybrid model, stop contacts allowed, which leap-opt's transcription excludes")

    print("\nsummary")
    rows = [("what", "leap-opt [s]", "scipy [s]", "ratio", "target", "height [cm]")]
    rows.append(("cold first call (fresh process, build + IPOPT)", f"{cold['call_s']:.2f}", "",
                 "", "", cm(cold["height_m"])))
    rows.append((f"warm IPOPT, N = {warm['intervals']} (median of {len(warm['runs'])})",
                 f"{leap_s:.2f}", "", "", f"<= {WARM_TARGET_S:g} s: {met}",
                 cm(warm["height_m"])))
    what = (f"scipy SLSQP, N = {sp['intervals']}, {sp['iterations']} iterations "
            f"({'converged' if sp['converged'] else 'stopped'})")
    rows.append((what, f"{leap_s:.2f}", f"{sp['wall_s']:.1f}", ratio(sp["wall_s"], leap_s), "",
                 cm(sp["height_m"])))
    for label, reach in (("within 1 % of leap-opt's height", reach_leap),
                         ("within 0.1 % of its own final height", reach_own)):
        if reach is not None:
            which = "1: the initial guess" if reach[1] == 1 else str(reach[1])
            rows.append((f"  to {label} (evaluation {which})", f"{leap_s:.2f}",
                         f"{reach[0]:.1f}", ratio(reach[0], leap_s), "", ""))
    if extrapolate:
        rows.append((f"  EXTRAPOLATED to N = {sp['extrapolated_intervals']} (lower bound)",
                     f"{leap_s:.2f}", f"{sp['extrapolated_s']:.0f}*",
                     ratio(sp["extrapolated_s"], leap_s), "", ""))
    for v in variants:
        name = v["integrator"] + (f" ({v['substeps']} substeps)" if v["substeps"] else "")
        error = (f", replay error {100 * v['prediction_error']:.2f} %"
                 if "prediction_error" in v else "")
        rows.append((f"one solve, {name}{error}", f"{v['wall_time_s']:.2f}", "", "", "",
                     cm(v["height_m"])))
    print_table(rows)
    print("ratio = scipy time / leap-opt's warm IPOPT time; * extrapolated, not run; the two "
          "optimise different problems (see the module docstring)")


def main(argv: list[str] | None = None) -> int:
    parser = bench_common.parser(__doc__.splitlines()[0], "warm calls (3; quick 1)")
    parser.add_argument("--long", action="store_true",
                        help="run the scipy optimiser at leap-opt's N (147) with a 1-hour "
                             "budget")
    parser.add_argument("--scipy-intervals", type=int,
                        help="stance intervals of the scipy optimiser (20; quick 8; long "
                             "leap-opt's N)")
    parser.add_argument("--scipy-budget", type=float,
                        help="stop the scipy optimiser after this many seconds (150; quick 20; "
                             "long 3600)")
    args = parser.parse_args(argv)
    repeats = args.repeats or (1 if args.quick else 3)
    started = time.perf_counter()
    model = leap_opt.load_model().with_spring(STIFFNESS_N_M, DAMPING_RATIO)
    problem, problem_path = load_optimal_hop_problem()
    leap_n = leap_opt_intervals(problem)
    n = args.scipy_intervals or (8 if args.quick else leap_n if args.long else 20)
    budget = args.scipy_budget or (20.0 if args.quick else 3600.0 if args.long else 150.0)
    variants = () if args.quick else VARIANTS
    source = bench_common.source_state()
    print(f"leap-opt {leap_opt.__version__}, Python {platform.python_version()}, "
          f"{os.cpu_count()} CPUs, load average "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}"
          f"{'; QUICK smoke run' if args.quick else ''}")
    print(f"source: {source}")
    print(f"problem {problem.name} ({problem_path.name}): {problem.objective}, intervals "
          f"{problem.intervals.stance} stance + {problem.intervals.flight_up} flight up, "
          f"{problem.integrator} ({problem.substeps} substeps), {problem.hessian} Hessian; "
          f"model {model.name} at k = {STIFFNESS_N_M:g} N/m, damping ratio {DAMPING_RATIO:g}\n")

    cold = bench_cold()
    warm = bench_warm(model, problem, repeats)
    rows, default_hop = bench_variants(model, problem, variants)
    sp = bench_scipy(model, default_hop, n, budget, leap_n)
    print_report(cold, warm, rows, sp)
    total_s = time.perf_counter() - started
    print(f"\ntotal {total_s:.0f} s")

    if args.json:
        payload = {"quick": args.quick, "long": args.long,
                   "leap_opt_version": leap_opt.__version__,
                   "python": platform.python_version(), "cpus": os.cpu_count(),
                   "load_average": list(os.getloadavg()), "source": source,
                   "stiffness_N_m": STIFFNESS_N_M, "damping_ratio": DAMPING_RATIO,
                   "cold": cold, "warm": warm, "variants": rows, "scipy": sp,
                   "total_s": total_s}
        args.json.write_text(json.dumps(payload, indent=2, default=float) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
