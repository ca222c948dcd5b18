# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Spring co-design: from long simulations to periodic orbits
#
# The paper picks LEAP's spring the brute-force way: simulate 10-s trials over a grid of
# stiffnesses and damping ratios and read the best stiffness off the curve (Fig. 4). A steady
# hop is, however, a *periodic orbit*: a fixed point `P(s) = s` of the apex-to-apex return map
# `P`. leap-opt solves for it with Newton's method, using CVODES forward sensitivities through
# every located event of the hop. One hop replaces a 10-s trial, and the same machinery gives
#
# * the **Floquet multipliers** (eigenvalues of `dP/ds`): the orbit is a stable steady state only
#   if all of them lie inside the unit circle;
# * the **exact gradient** of the apex height with respect to any model field (implicit function
#   theorem on the fixed point), which a co-design optimiser can use.
#
# This notebook
#
# 1. runs a small Fig. 4-style sweep with long simulations (the paper's way);
# 2. solves the periodic orbit along the stiffness for 0, 5 and 10 % critical damping and
#    compares its apex height and stability with the simulations;
# 3. finds the co-design optimum (the stiffness of greatest steady hop height) for each damping
#    ratio with the shipped problem `problems/codesign.yaml`, looks at how flat it is and why it
#    is a kink, and checks the exact gradient against finite differences;
# 4. designs two variables at once: the stiffness and the controller's flight threshold.
#
# Set `LEAP_OPT_QUICK=1` to run a shortened version (one damping ratio, coarse grids, 3-s
# trials), as CI does.

# %%
import dataclasses
import os
import time

# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np

import leap_opt
from leap_opt.studies.codesign import (DesignVariable, check_design, design_for_ratio,
                                       load_codesign_problem)
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.analysis.orbit import ORBIT_OUTCOMES, periodic_orbit
from leap_opt.studies.sweep import StiffnessGrid, SweepProblem, run_sweep

QUICK = os.environ.get("LEAP_OPT_QUICK", "") == "1"
DURATION_S = 3.0 if QUICK else 10.0  # the paper's trials last 10 s
RATIOS = (0.10,) if QUICK else (0.0, 0.05, 0.10)
GRID = StiffnessGrid(start=200.0, stop=3000.0, points=5 if QUICK else 15)
K_PATH, THRESHOLD_PATH = "spring.stiffness_N_m", "controller.flight_threshold_m"
NOTEBOOK_STARTED = time.perf_counter()
print(f"leap-opt {leap_opt.__version__}; quick mode: {QUICK}; trial length {DURATION_S:g} s; "
      f"damping ratios {RATIOS}")

# %% [markdown]
# ## The model and the co-design problem
#
# `load_codesign_problem()` reads the shipped problem: one design variable (the spring
# stiffness, 200..3000 N/m, located to 1 N/m), the three damping ratios of Fig. 4 and the
# objective (the steady apex height of the foot, i.e. its ground clearance). The problem names
# its model file relative to itself.

# %%
problem, problem_path = load_codesign_problem()
model = leap_opt.load_problem_model(problem, problem_path)
if QUICK:
    problem = dataclasses.replace(problem, bracket_points=5, damping_ratios=RATIOS)
print(f"{problem.name!r} from {problem_path.name}, model {model.name!r}")
for variable in problem.design:
    print(f"  design {variable.path}: {variable.min:g} .. {variable.max:g}, "
          f"tolerance {variable.tolerance:g}")
print(f"  damping ratios {problem.damping_ratios}, objective {problem.objective!r}, "
      f"controller {problem.controller!r}, bracket of {problem.bracket_points} points")
print(f"  model default: k = {model.spring.stiffness_N_m:g} N/m, "
      f"flight threshold {1000 * model.controller.flight_threshold_m:g} mm")

# %% [markdown]
# ## 1. The paper's way: a sweep of long simulations
#
# Each point is a whole trial from the initial state; its height is the mean foot apex over the
# second half of the trial.

# %%
sweep_problem = SweepProblem(name="Fig. 4-style sweep", stiffness_N_m=GRID,
                             damping_ratios=RATIOS, duration_s=DURATION_S)
sweep = run_sweep(sweep_problem, model, workers=1 if QUICK else None)
print(f"{len(sweep.points)} points in {sweep.wall_time_s:.1f} s on {sweep.workers} worker(s), "
      f"{sweep.failures} failed")
print(f"  {'damping ratio':>13}  {'best grid k [N/m]':>17}  {'height [mm]':>11}")
for row in sweep.best():
    print(f"  {row['spring.damping_ratio']:>13g}  {row['spring.stiffness_N_m']:>17.0f}  "
          f"{1000 * row['height_m']:>11.1f}")
simulated = {(z, k): h for k, z, h in zip(sweep.column("spring.stiffness_N_m"),
                                          sweep.column("spring.damping_ratio"),
                                          sweep.column("height_m"))}

# %% [markdown]
# ## 2. Periodic orbits along the stiffness
#
# For each damping ratio, walk up the stiffness grid and solve the orbit of each design
# starting Newton from the previous design's orbit (`start=orbit.start`). Only the first design
# of a walk, and any design after one without a stable orbit, starts from a short simulation.
# Where there is no stable period-1 orbit the solver says so in `status` and reports the
# long-simulation average height instead.

# %%
orbits = {}
started = time.perf_counter()
for ratio in RATIOS:
    start = None
    for k in GRID.values():
        orbit = periodic_orbit(model.with_spring(float(k), ratio), start=start,
                               fallback_duration_s=DURATION_S)
        orbits[ratio, float(k)] = orbit
        start = orbit.start  # None after a design without a stable orbit
orbit_time = time.perf_counter() - started
print(f"{len(orbits)} orbits in {orbit_time:.1f} s "
      f"({orbit_time / len(orbits):.2f} s each, fallback simulations included)")

print(f"\n  {'ratio':>5} {'k [N/m]':>8} {'status':>13} {'orbit [mm]':>10} {'sim [mm]':>9} "
      f"{'diff [mm]':>9} {'max|mu|':>8} {'Newton':>6} {'period [s]':>10}")
for (ratio, k), orbit in orbits.items():
    sim = simulated[ratio, k]
    mu = np.abs(orbit.floquet_multipliers).max() if orbit.stable else np.nan
    print(f"  {ratio:>5g} {k:>8.0f} {orbit.status:>13} {1000 * orbit.apex_height_m:>10.2f} "
          f"{1000 * sim:>9.2f} {1000 * (orbit.apex_height_m - sim):>9.3f} {mu:>8.3f} "
          f"{orbit.iterations:>6d} {orbit.period_s:>10.3f}")

unstable = [(ratio, k, o) for (ratio, k), o in orbits.items() if not o.stable]
print(f"\n{len(unstable)} design(s) without a stable period-1 orbit:")
for ratio, k, orbit in unstable:
    print(f"  ratio {ratio:g}, k = {k:.0f} N/m: {orbit.outcome} ({orbit.message})")

# %% [markdown]
# Stable orbits agree with the simulations to a fraction of a millimetre (a simulation
# averages apexes that are still settling, the orbit is the settled hop). Below some
# stiffness the orbit solve does not converge. The apexes of a simulation there show why:
# they alternate between two heights. The hopper has settled on a **period-2** orbit, and a
# period-1 fixed point, if one exists at all, is not what it settles on.

# %%
for ratio, k, _ in unstable:
    trial = leap_opt.simulate(model.with_spring(k, ratio), duration=DURATION_S)
    last = ", ".join(f"{1000 * h:.1f}" for h in trial.apex_heights_m[-6:])
    print(f"  ratio {ratio:g}, k = {k:.0f} N/m: last apexes [mm] {last}")

# %%
# how a design without a stable orbit is marked, by its orbit's status (leap_opt's wording)
FALLBACK_MARKERS = {"unstable": "x", "not converged": "s"}
fig, (ax_h, ax_mu) = plt.subplots(1, 2, figsize=(12, 4.2))
for i, ratio in enumerate(RATIOS):
    ks = GRID.values()
    rows = [orbits[ratio, float(k)] for k in ks]
    stable = np.array([o.stable for o in rows])
    heights = np.array([o.apex_height_m for o in rows])
    sims = np.array([simulated[ratio, float(k)] for k in ks])
    label = f"{100 * ratio:g} % critical damping"
    ax_h.plot(ks[stable], 1000 * heights[stable], "-", color=f"C{i}", label=f"orbit, {label}")
    ax_h.plot(ks, 1000 * sims, "o", ms=5, mfc="none", color=f"C{i}",
              label=f"{DURATION_S:g}-s simulation, {label}")
    # multipliers of orbits only: a stable or an unstable one (a search that did not converge
    # says nothing of stability, and has none)
    mu = np.array([np.abs(o.floquet_multipliers).max() if o.floquet_multipliers.size
                   else np.nan for o in rows])
    ax_mu.plot(ks[stable], mu[stable], "o-", ms=4, color=f"C{i}", label=label)
    for status, marker in FALLBACK_MARKERS.items():
        at = np.array([o.status == status for o in rows])
        ax_h.plot(ks[at], 1000 * sims[at], marker, ms=8, mfc="none", color=f"C{i}")
        ax_mu.plot(ks[at], np.minimum(mu[at], 1.08), marker, ms=8, mfc="none", color=f"C{i}")
for status, marker in FALLBACK_MARKERS.items():
    ax_h.plot([], [], marker, mfc="none", color="0.3", label=ORBIT_OUTCOMES[status])
ax_mu.plot([], [], FALLBACK_MARKERS["unstable"], mfc="none", color="0.3",
           label=f"{ORBIT_OUTCOMES['unstable']} (above 1.08: at 1.08)")
ax_mu.axhline(1.0, color="C3", ls="--", lw=1, label="unit circle")
ax_h.set_xlabel("spring stiffness k [N/m]")
ax_h.set_ylabel("steady hop height (foot clearance) [mm]")
ax_h.set_title("apex height: periodic orbit vs simulation")
ax_mu.set_xlabel("spring stiffness k [N/m]")
ax_mu.set_ylabel("largest |Floquet multiplier| [-]")
ax_mu.set_title("stability of the period-1 orbit")
ax_mu.set_ylim(0, 1.1)
for ax in (ax_h, ax_mu):
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# Just above the period-doubling region the largest multiplier is tiny: the hop forgets a
# perturbation within one bounce. At some stiffness it jumps to about 0.4-0.7 and then grows
# slowly; in the full run, with three damping ratios, more damping keeps it smaller, so the hop
# settles faster (quick mode has 10 % damping and five stiffnesses only). As section 3 shows, the
# jump lies at the co-design optimum. With softer springs the leg bottoms out every hop on its
# nearly plastic lower stop, which wipes out most of a perturbation. Every multiplier stays well
# inside the unit circle over the rest of the range.
#
# ## 3. The co-design optimum
#
# `design_for_ratio` brackets the stiffness on a coarse grid of orbits, refines the best
# bracket with Brent's bounded method to the variable's tolerance, and then describes the
# optimum: its flatness (`flat_range`, the stiffness range within 5 % of the best height), the
# difference quotients left and right of it (`slopes`, over 5 tolerances) and the second
# difference (`curvature`).

# %%
designs = {}
for ratio in problem.damping_ratios:
    designs[ratio] = design_for_ratio(problem, model, ratio)

print(f"  {'ratio':>5} {'k* [N/m]':>8} {'h* [mm]':>7} {'status':>8} {'flat range [N/m]':>17} "
      f"{'width':>6} {'slope L':>8} {'slope R':>8} {'dh/dk':>7} {'curv.':>6} {'orbits':>6} "
      f"{'time [s]':>8}")
for ratio, r in designs.items():
    lo, hi = r.flat_range
    left, right = r.slopes
    print(f"  {ratio:>5g} {r.design[K_PATH]:>8.1f} {1000 * r.height_m:>7.2f} {r.status:>8} "
          f"{lo:>8.1f}..{hi:<8.1f} {hi - lo:>6.1f} {1e6 * left:>8.1f} {1e6 * right:>8.1f} "
          f"{1e6 * r.gradient[K_PATH]:>7.2f} {1e6 * r.curvature:>6.1f} {r.evaluations:>6d} "
          f"{r.wall_time_s:>8.1f}")
print("  slopes and dh/dk in um of height per N/m of stiffness (the slopes are difference "
      "quotients over 5 N/m),\n  curvature in um per (N/m)^2")
if len(designs) > 1:
    by_damping = sorted(designs.items())  # least damping first
    stiffer = all(a.design[K_PATH] > b.design[K_PATH] for (_, a), (_, b)
                  in zip(by_damping, by_damping[1:]))
    higher = all(a.height_m > b.height_m for (_, a), (_, b) in zip(by_damping, by_damping[1:]))
    print(f"  less damping, stiffer optimum: {stiffer}; less damping, higher hop: {higher}")
for row in sweep.best():
    r = designs.get(row["spring.damping_ratio"])

    if r is not None:
        print(f"  ratio {row['spring.damping_ratio']:g}: the sweep's best grid point "
              f"{row['spring.stiffness_N_m']:.0f} N/m, {1000 * row['height_m']:.1f} mm; the "
              f"optimum {r.design[K_PATH]:.1f} N/m, {1000 * r.height_m:.2f} mm")

# %% [markdown]
# The 10 % curve peaks close to the ~600 N/m the paper reports for simulation and hardware
# (the grid sweep cannot tell 600 from 800 N/m here; the optimum lies between them). In the
# full run, less damping moves the optimum to stiffer springs and raises it (the cell above
# prints the comparison when it has more than one damping ratio). A spring within roughly
# ±5 % of the optimal stiffness loses less than 5 % of the height.
#
# The difference quotients either side of the optimum are large and of opposite sign, tens of
# micrometres of height per N/m, while the exact gradient at the optimum is small. Together
# with the width of the flat range this is the signature of a *kink*, not a smooth peak: a
# parabola with that second difference would lose 5 % of its height within about 15-25 N/m of
# the top, yet the flat range reaches 35-80 N/m to either side, because away from the top the
# curve is nearly straight. The plot shows every orbit the optimiser solved.

# %%
fig, (ax_all, ax_zoom) = plt.subplots(1, 2, figsize=(12, 4.2))
for ratio, r in designs.items():
    color = f"C{RATIOS.index(ratio)}"
    ks = np.array([values[0] for values, _, _ in r.points])
    hs = np.array([h for _, h, _ in r.points])
    k_best = r.design[K_PATH]
    ax_all.plot(ks, 1000 * hs, ".-", ms=5, lw=0.8, color=color,
                label=f"{100 * ratio:g} % damping: orbits evaluated")
    ax_all.plot(k_best, 1000 * r.height_m, "*", ms=13, color=color,
                label=f"optimum {k_best:.0f} N/m, {1000 * r.height_m:.1f} mm")
    ax_all.axvspan(*r.flat_range, color=color, alpha=0.12, lw=0)
    near = np.abs(ks - k_best) <= 120
    ax_zoom.plot(ks[near] - k_best, hs[near] / r.height_m, ".-", ms=6, lw=0.8, color=color,
                 label=f"{100 * ratio:g} % damping")
    ax_zoom.plot([r.flat_range[0] - k_best, r.flat_range[1] - k_best], [0.95, 0.95], "|",
                 ms=12, mew=2, color=color)
ax_zoom.axhline(0.95, color="0.4", ls="--", lw=1, label="95 % of the optimum (flat range: |)")
ax_all.set_title("height along the stiffness (shaded: within 5 % of the optimum)")
ax_all.set_xlabel("spring stiffness k [N/m]")
ax_all.set_ylabel("steady hop height (foot clearance) [mm]")
ax_zoom.set_title("near the optima: kinks")
ax_zoom.set_xlabel("k - k* [N/m]")
ax_zoom.set_ylabel("height / optimal height [-]")
ax_zoom.set_xlim(-120, 120)
ax_zoom.set_ylim(0.85, 1.005)
for ax in (ax_all, ax_zoom):
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# ### Why a kink: grazing the bottom stop
#
# Look at the orbits and hops around the optimum of the most damped design. The exact gradient
# jumps from one nearly constant value to another of opposite sign within a few N/m of the
# optimum: a corner rounded over a few N/m. In a simulated hop, the leg bottoms out on its
# lower stroke stop (`min_stop_contact`) with springs softer than the optimum and clears it
# with stiffer ones. The optimum is the spring that just grazes the stop. Softer springs hit
# the nearly plastic stop and lose energy there, and stiffer ones store less per stroke.

# %%
ratio = problem.damping_ratios[-1]
best = designs[ratio]
k_best = best.design[K_PATH]
at_best = periodic_orbit(model.with_spring(k_best, ratio))
offsets = (-20.0, -5.0, 5.0, 20.0) if QUICK else (-40.0, -20.0, -5.0, -2.0, 2.0, 5.0, 20.0, 40.0)
print(f"damping ratio {ratio:g}, optimum k* = {k_best:.1f} N/m")
print(f"  {'k - k* [N/m]':>12} {'h [mm]':>8} {'dh/dk [um per N/m]':>18} {'bottoms out':>11} "
      f"{'least stroke [mm]':>17}")
for offset in (*[o for o in offsets if o < 0], 0.0, *[o for o in offsets if o > 0]):
    k = k_best + offset
    orbit = at_best if offset == 0 else periodic_orbit(model.with_spring(k, ratio),
                                                        start=at_best.start)
    trial = leap_opt.simulate(model.with_spring(k, ratio), duration=3.0)
    apexes = [e.time_s for e in trial.events if e.kind == "apex"]
    last_hop = [e for e in trial.events if apexes[-2] < e.time_s <= apexes[-1]]
    bottoms = any(e.kind == "min_stop_contact" for e in last_hop)
    in_hop = (trial.time_s > apexes[-2]) & (trial.time_s <= apexes[-1])
    least = trial.states[in_hop, 1].min()
    print(f"  {offset:>+12.1f} {1000 * orbit.apex_height_m:>8.2f} "
          f"{1e6 * orbit.height_gradient[K_PATH]:>18.2f} {'yes' if bottoms else 'no':>11} "
          f"{1000 * least:>17.3f}")

# %% [markdown]
# ### The exact gradient against finite differences
#
# At a design away from the kink (k = 1000 N/m, 10 % damping), compare `orbit.height_gradient`
# for the stiffness and the flight threshold with central differences of orbit heights. The
# orbit tolerances make heights good to about a micrometre, so the steps must not be too small.

# %%
fd_model = model.with_spring(1000.0, 0.10)
fd_orbit = periodic_orbit(fd_model, gradient_fields=(K_PATH, THRESHOLD_PATH))
print(f"k = 1000 N/m, 10 % damping: {fd_orbit.message}; h = "
      f"{1000 * fd_orbit.apex_height_m:.3f} mm")
print(f"  {'field':<30} {'step':>9} {'exact':>12} {'central FD':>12} {'rel. diff':>9}")
for path, value, steps, unit in (
        (K_PATH, fd_model.spring.stiffness_N_m, (1.0, 5.0), "m per N/m"),
        (THRESHOLD_PATH, fd_model.controller.flight_threshold_m, (5e-5, 2e-4), "m per m")):
    exact = fd_orbit.height_gradient[path]
    for step in steps:
        up, down = (periodic_orbit(with_fields(fd_model, {path: value + sign * step}),
                                   start=fd_orbit.start).apex_height_m for sign in (1, -1))
        fd = (up - down) / (2 * step)
        print(f"  {path:<30} {step:>9.2g} {exact:>12.4e} {fd:>12.4e} "
              f"{abs(fd - exact) / abs(exact):>9.1e}   [{unit}]")

# %% [markdown]
# ## 4. Two design variables: stiffness and flight threshold
#
# The controller switches the coil off once the stroke passes the flight threshold
# (58.5 mm by default, on a 63.5-mm stroke). A later switch-off pushes for longer. Add the
# threshold as a second design variable by its model path (bounds 50..62 mm, located to
# 0.1 mm) with `dataclasses.replace`.
#
# With several variables `design_for_ratio` brackets and refines the first variable with the
# others at the model's values, then runs L-BFGS-B on all of them with the orbit's exact
# gradient. Its flatness and slopes are then taken along the first variable at the optimum.
# This part is for 10 % damping only. In full mode a profile checks the result: the
# stiffness-only optimum at a few fixed thresholds. In quick mode the stiffness bounds are
# narrower and the profile is skipped.

# %%
ratio = 0.10
threshold = DesignVariable(path=THRESHOLD_PATH, min=0.050, max=0.062, tolerance=1e-4)
stiffness = problem.design[0]
two = dataclasses.replace(problem, design=(stiffness, threshold))
if QUICK:  # narrower stiffness bounds: fewer, cheaper orbits in the bracket
    stiffness = dataclasses.replace(stiffness, min=400.0, max=1200.0)
    two = dataclasses.replace(problem, design=(stiffness, threshold), bracket_points=3)
check_design(two, model, "notebook")  # both paths name number fields; bounds give valid models

joint = design_for_ratio(two, model, ratio)
baseline = designs.get(ratio) or design_for_ratio(problem, model, ratio)
default_threshold = model.controller.flight_threshold_m
print(f"two-variable design, {100 * ratio:g} % damping: {joint.status}, "
      f"{joint.evaluations} orbits, {joint.wall_time_s:.1f} s")
print(f"  k* = {joint.design[K_PATH]:.1f} N/m, threshold* = "
      f"{1000 * joint.design[THRESHOLD_PATH]:.2f} mm, h* = {1000 * joint.height_m:.2f} mm")
print(f"  exact gradient there: dh/dk = {1e6 * joint.gradient[K_PATH]:.3g} um per N/m, "
      f"dh/dthreshold = {joint.gradient[THRESHOLD_PATH]:.3g} m per m")
print(f"  flat range in k at the optimal threshold: {joint.flat_range[0]:.1f} .. "
      f"{joint.flat_range[1]:.1f} N/m")
print(f"  stiffness only (threshold {1000 * default_threshold:g} mm): "
      f"k* = {baseline.design[K_PATH]:.1f} N/m, h* = {1000 * baseline.height_m:.2f} mm")
gain = joint.height_m / baseline.height_m - 1
print(f"  the second variable gains {100 * gain:+.1f} % of height")
assert joint.height_m >= baseline.height_m - 1e-6, "a larger design space cannot do worse"

# %%
# the check: the stiffness-only optimum at fixed thresholds (plain floats: with_fields writes
# the values into a model file's text, and a numpy float's repr would not read back)
thresholds = [] if QUICK else np.linspace(threshold.min, threshold.max, 5).tolist()
profile = {default_threshold: baseline}
for t in thresholds:
    profile[t] = design_for_ratio(problem, with_fields(model, {THRESHOLD_PATH: t}), ratio)
profile = dict(sorted(profile.items()))
print(f"stiffness-only optimum per flight threshold, {100 * ratio:g} % damping:")
print(f"  {'threshold [mm]':>14} {'k* [N/m]':>8} {'h* [mm]':>8} {'status':>8}")
for t, r in profile.items():
    print(f"  {1000 * t:>14.2f} {r.design[K_PATH]:>8.1f} {1000 * r.height_m:>8.2f} {r.status:>8}")
top = max(profile.values(), key=lambda r: r.height_m)
print(f"best profile point {1000 * top.height_m:.2f} mm; two-variable optimum "
      f"{1000 * joint.height_m:.2f} mm")

ts = np.array(list(profile))
fig, (ax_h, ax_k) = plt.subplots(1, 2, figsize=(12, 4))
ax_h.plot(1000 * ts, [1000 * r.height_m for r in profile.values()], "o-",
          label="best over stiffness at a fixed threshold")
ax_h.plot(1000 * joint.design[THRESHOLD_PATH], 1000 * joint.height_m, "*", ms=14, color="C3",
          label="two-variable optimum")
ax_h.axhline(1000 * baseline.height_m, color="0.4", ls="--", lw=1,
             label=f"stiffness only, threshold {1000 * default_threshold:g} mm")
ax_h.set_ylabel("steady hop height (foot clearance) [mm]")
ax_k.plot(1000 * ts, [r.design[K_PATH] for r in profile.values()], "o-",
          label="optimal stiffness at a fixed threshold")
ax_k.plot(1000 * joint.design[THRESHOLD_PATH], joint.design[K_PATH], "*", ms=14, color="C3",
          label="two-variable optimum")
ax_k.set_ylabel("optimal stiffness k* [N/m]")
for ax in (ax_h, ax_k):
    ax.axvspan(1000 * threshold.max, 1000 * model.stroke.max_m, color="0.85", lw=0,
               label="beyond the bound (to full stroke)")
    ax.set_xlabel("flight threshold [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
fig.suptitle(f"stiffness and flight threshold, {100 * ratio:g} % critical damping")
fig.tight_layout()

# %% [markdown]
# The later the coil switches off, the higher the hop, and the optimum sits on the upper
# bound of the threshold. The gradient with respect to the threshold is still positive there,
# while the one with respect to the stiffness is about zero. In the full run the profile shows
# the best stiffness moving up a little with the threshold, by about 80 N/m over the 12 mm of
# thresholds (quick mode skips the profile). Here the bound, not
# the model, ends the search. A threshold at the full 63.5-mm stroke would never switch the
# coil off.

# %%
print(f"notebook ran in {time.perf_counter() - NOTEBOOK_STARTED:.0f} s (quick mode: {QUICK})")
