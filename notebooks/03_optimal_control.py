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
# # Optimal voltage profiles: what the bang-bang law leaves on the table
#
# The paper drives the coil with a bang-bang law (eq. 6): `0 V` while the stroke is above the
# flight threshold, `-Vmax` while the leg compresses, `+Vmax` while it extends. Is that the best
# a 22.2-V supply can do for this leg? `leap_opt.optimal.optimal_hop` answers it as an
# optimal-control problem: one steady hop, apex to apex, transcribed by multiple shooting
# (touchdown, stance on the compliant ground, the free leg after lift-off, a plastic impact on
# the extended stop, the locked ascent), with one voltage per shooting interval, periodicity as
# a constraint, and IPOPT as the solver. The bang-bang orbit is its initial guess. The answer
# is then judged by the full hybrid simulator: the profile is *replayed* open loop from the
# periodic apex and the simulated apexes are compared with the prediction.
#
# This notebook
#
# 1. solves the height-optimal profile at the spring of the bang-bang co-design (680 N/m, 10 %
#    critical damping) and compares it, and its replay, with the bang-bang orbit;
# 2. lets the coil act in flight too;
# 3. asks the opposite question: the least energy per hop at the bang-bang orbit's height;
# 4. designs the spring and the profile together, beside the bang-bang co-design;
# 5. (full mode only) solves again on a grid with twice the intervals.
#
# Set `LEAP_OPT_QUICK=1` to run a shortened version (2-hop replays, no refinement), as CI does.

# %%
import dataclasses
import os
import time

# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np

import leap_opt
from leap_opt import load_model
from leap_opt.studies.codesign import DesignVariable, design_for_ratio, load_codesign_problem
from leap_opt.hoppers.leap.dynamics import MODE_NAMES, PHYSICAL_NAMES
from leap_opt.optimal import load_optimal_hop_problem, optimal_hop

QUICK = os.environ.get("LEAP_OPT_QUICK", "") == "1"
REPLAY_HOPS = 2 if QUICK else None  # None: the problem's replay_hops
K_PATH = "spring.stiffness_N_m"
NOTEBOOK_STARTED = time.perf_counter()
print(f"leap-opt {leap_opt.__version__}; quick mode: {QUICK}")

# %% [markdown]
# ## The problem
#
# `load_optimal_hop_problem()` reads the shipped `problems/optimal_hop.yaml`: the objective
# (here the apex foot clearance), the shooting intervals per phase, whether the coil may act in
# flight, the integrator of each interval (a fixed-step Rosenbrock method, so that the whole
# transcription is one CasADi expression with exact derivatives) and the number of hops of the
# replay. The model is the shipped Table I model with the spring set to 680 N/m and 10 % of
# critical damping.

# %%
problem, problem_path = load_optimal_hop_problem()
model = load_model().with_spring(680, 0.1)
print(f"{problem.name!r} from {problem_path.name}")
print(f"  objective {problem.objective!r}, flight actuation {problem.flight_actuation}, "
      f"integrator {problem.integrator!r} ({problem.substeps} substeps per interval)")
intervals = problem.intervals
print(f"  intervals: stance {intervals.stance}, flight up {intervals.flight_up}, flight down "
      f"{intervals.flight_down} (used only with flight actuation)")
print(f"  replay: {problem.replay_hops if REPLAY_HOPS is None else REPLAY_HOPS} hops")
print(f"model {model.name!r}: k = {model.spring.stiffness_N_m:g} N/m, "
      f"damping ratio {model.spring.damping_ratio:g}, Vmax = {model.coil.max_voltage_V:g} V, "
      f"R = {model.coil.resistance_ohm:g} ohm")

# %% [markdown]
# ## 1. The height-optimal profile at the same spring
#
# `hop.bang_bang` is the bang-bang periodic orbit (an `Orbit`) the solve started from;
# `hop.replay` is the optimal profile played open loop in the hybrid simulator. Its `mode` is
# `open loop` when every replayed apex stays within 2 % of the prediction (its `height_m` is
# then the mean over the second half of the hops) and `one hop` otherwise.

# %%
started = time.perf_counter()
hop = optimal_hop(model, problem, replay_hops=REPLAY_HOPS)
elapsed = time.perf_counter() - started
bang = hop.bang_bang


def percent(a, b):
    return 100 * (a / b - 1)


print(f"optimal hop: {hop.status} ({hop.message}), {hop.solver['iterations']} IPOPT iterations, "
      f"{hop.solver['wall_time_s']:.1f} s solve, {elapsed:.1f} s in all (replay included)")
print(f"  {'':<28} {'optimal':>10} {'bang-bang':>10} {'change':>8}")
print(f"  {'apex foot clearance [mm]':<28} {1000 * hop.height_m:>10.2f} "
      f"{1000 * bang.apex_height_m:>10.2f} {percent(hop.height_m, bang.apex_height_m):>+7.2f}%")
print(f"  {'electrical energy/hop [J]':<28} {hop.energy_per_hop_J:>10.3f} "
      f"{bang.electrical_energy_per_hop_J:>10.3f} "
      f"{percent(hop.energy_per_hop_J, bang.electrical_energy_per_hop_J):>+7.2f}%")
print(f"  {'copper loss/hop [J]':<28} {hop.copper_loss_per_hop_J:>10.3f} "
      f"{bang.copper_loss_per_hop_J:>10.3f} "
      f"{percent(hop.copper_loss_per_hop_J, bang.copper_loss_per_hop_J):>+7.2f}%")
print(f"  {'period [s]':<28} {hop.period_s:>10.4f} {bang.period_s:>10.4f}")
print(f"  bang-bang orbit: {bang.status}")
replayed = hop.replay
print(f"replay ({len(replayed.apex_heights_m)} hops): mode {replayed.mode!r}, height "
      f"{1000 * replayed.height_m:.2f} mm ({percent(replayed.height_m, hop.height_m):+.2f} % "
      f"from the prediction), first hop's energy {replayed.energy_per_hop_J:.3f} J")
print("  replayed apexes [mm]: " + ", ".join(f"{1000 * h:.2f}" for h in replayed.apex_heights_m))

# %% [markdown]
# The phases of the hop: `hop.durations_s` has every phase's length, including the closed-form
# ones (without flight actuation the fall and the locked ascent are ballistic), and
# `hop.phases` the integrated ones, each with its intervals' lengths and voltages and its
# node states (rows `q1, q2, q1', q2', I`).

# %%
for name, duration in hop.durations_s.items():
    print(f"  {name:<14} {1000 * duration:8.2f} ms")
q_min, q_max = model.stroke.min_m, model.stroke.max_m
for phase in hop.phases:
    print(f"{phase.name}: starts {1000 * phase.start_s:.2f} ms after the apex, "
          f"{phase.durations_s.size} intervals, V in [{phase.voltages_V.min():.2f}, "
          f"{phase.voltages_V.max():.2f}] V, stroke in [{1000 * phase.nodes[1].min():.3f}, "
          f"{1000 * phase.nodes[1].max():.3f}] mm, |I| <= {np.abs(phase.nodes[4]).max():.2f} A")
stance = next(p for p in hop.phases if p.name == "stance")
starts = 1000 * (stance.node_times_s[:-1] - stance.start_s)
signs = np.sign(np.round(stance.voltages_V, 6))
changes = np.flatnonzero(np.diff(signs)) + 1
runs = np.split(np.arange(signs.size), changes)
print("stance voltage sign, ms after touchdown: " + ", ".join(
    f"{'+-0'[[1, -1, 0].index(int(signs[r[0]]))]} from {starts[r[0]]:.2f}" for r in runs))
negative = stance.voltages_V[stance.voltages_V < 0]
print(f"  while negative: V in [{negative.min():.2f}, {negative.max():.2f}] V")
at_stop = stance.nodes[1] <= q_min + 1e-6
print(f"  nodes at the lower stop (within 1 um): {at_stop.sum()}; stroke at lift-off "
      f"{1000 * stance.nodes[1, -1]:.3f} mm (stop at {1000 * q_max:g} mm); current at lift-off "
      f"{stance.nodes[4, -1]:.2f} A")
bb_run = hop.bang_bang_hop
bb_t, bb_x = bb_run.time_s, bb_run.states
bb_touchdown = next(e.time_s for e in bb_run.events if e.kind == "touchdown")
print("bang-bang hop, ms after its touchdown:")
for e in bb_run.events:
    if bb_touchdown <= e.time_s and e.kind != "apex":
        value = f" to {e.value:+.1f} V" if e.kind == "voltage_switch" else ""
        stroke = 1000 * np.interp(e.time_s, bb_t, bb_x[1])
        print(f"  {1000 * (e.time_s - bb_touchdown):7.2f}  {e.kind}{value} "
              f"(stroke {stroke:.2f} mm)")

# %% [markdown]
# The plot shows the hop three ways, time from the apex: the optimal profile as the NLP
# predicts it (`hop.trajectory(model)`: the phases at their nodes, the ballistic flights in
# closed form), its replay in the simulator (`hop.replay.run`, first hop)
# and one hop of the bang-bang orbit (`hop.bang_bang_hop`, the initial guess). The simulator's
# recorded parameters hold the applied voltage. Voltage, current and stroke are shown over
# the stance, where the coil acts.

# %%
V_ROW = len(PHYSICAL_NAMES) + len(model.coil.force_constant_profile) + MODE_NAMES.index("voltage_V")


def simulated(run, until_s):
    """Times, voltage, q1, q2, current of a simulator run up to ``until_s``."""
    t, x, p = run.time_s, run.states, run.params
    keep = t <= until_s
    return t[keep], p[V_ROW, keep], x[0, keep], x[1, keep], x[4, keep]


def predicted(one):
    tr = one.trajectory(model)
    return (tr["time_s"], tr["voltage_V"], tr["q1_m"], tr["q2_m"], tr["current_A"])


curves = [("optimal (prediction)", predicted(hop), "C0", 1.8, "steps-post"),
          ("optimal, replayed", simulated(hop.replay.run, hop.period_s + 1e-9), "C1", 1.0,
           "default"),
          ("bang-bang orbit", simulated(hop.bang_bang_hop, np.inf), "C2", 1.0, "default")]
fig, axes = plt.subplots(2, 2, figsize=(12, 7))
ax_v, ax_i, ax_q, ax_h = axes.ravel()
for label, (t, volts, q1, q2, current), color, lw, style in curves:
    ax_v.plot(1000 * t, volts, drawstyle=style, color=color, lw=lw, label=label)
    ax_i.plot(1000 * t, current, color=color, lw=lw, label=label)
    ax_q.plot(1000 * t, 1000 * q2, color=color, lw=lw, label=label)
    ax_h.plot(1000 * t, 1000 * (q1 - q2), color=color, lw=lw, label=label)
window = 1000 * np.array([stance.start_s - 0.01, stance.node_times_s[-1] + 0.01])
for ax in (ax_v, ax_i, ax_q):
    ax.set_xlim(*window)
ax_q.axhline(1000 * model.controller.flight_threshold_m, color="0.5", ls=":", lw=1,
             label="bang-bang flight threshold")
ax_v.set_ylabel("voltage [V]")
ax_i.set_ylabel("coil current [A]")
ax_q.set_ylabel("stroke $q_2$ [mm]")
ax_h.set_ylabel("foot height $q_1 - q_2$ [mm]")
ax_h.set_title("the whole hop")
ax_v.set_title("stance")
for ax in axes.ravel():
    ax.set_xlabel("time from the apex [ms]")
    ax.grid(alpha=0.3)
ax_v.legend(fontsize=8, loc="lower right")
ax_q.legend(fontsize=8, loc="upper center")
fig.suptitle(f"height-optimal profile at k = {model.spring.stiffness_N_m:g} N/m: "
             f"{1000 * hop.height_m:.1f} mm predicted, {1000 * hop.replay.height_m:.1f} mm "
             f"replayed; bang-bang {1000 * bang.apex_height_m:.1f} mm", fontsize=10)
fig.tight_layout()

# %% [markdown]
# The optimal profile is close to bang-bang itself. It applies `-Vmax` from touchdown (the paper's
# law waits about 6 ms, until the stroke passes the flight threshold), apart from a brief easing
# for a few intervals about 50 ms into the compression (the sign changes printed above), and
# switches to `+Vmax` when the stroke reaches the lower stop. It keeps `+Vmax` until lift-off, and
# the leg lifts off with the stroke already on its extended stop, so the free flight-up phase has
# zero length; the bang-bang leg switches off at the threshold and lifts off before its stroke
# reaches the stop. The gain in height is about 3 %, and the replay in the full simulator lands
# within a fraction of a percent of the prediction. The energy per hop comes out lower too, but
# the height objective does not price energy: among equally high hops it is whatever IPOPT stops
# at (section 3 asks for the least).
#
# ## 2. Letting the coil act in flight
#
# With `flight_actuation=True` the fall is integrated like the stance (the coil may move the
# leg before touchdown) and the flights get their own voltages.

# %%
started = time.perf_counter()
flying = optimal_hop(model, dataclasses.replace(problem, flight_actuation=True),
                     replay_hops=REPLAY_HOPS)
print(f"flight actuation: {flying.status}, {flying.solver['iterations']} iterations, "
      f"{time.perf_counter() - started:.1f} s")
print(f"  height {1000 * flying.height_m:.3f} mm vs {1000 * hop.height_m:.3f} mm on the ground "
      f"only: {1e6 * (flying.height_m - hop.height_m):+.1f} um "
      f"({percent(flying.height_m, hop.height_m):+.3f} %)")
print(f"  energy per hop {flying.energy_per_hop_J:.3f} J vs {hop.energy_per_hop_J:.3f} J: "
      f"{flying.energy_per_hop_J - hop.energy_per_hop_J:+.3f} J; copper loss "
      f"{flying.copper_loss_per_hop_J:.3f} J vs {hop.copper_loss_per_hop_J:.3f} J")
print(f"  replay ({len(flying.replay.apex_heights_m)} hops): {flying.replay.mode!r}, "
      f"{1000 * flying.replay.height_m:.2f} mm "
      f"({percent(flying.replay.height_m, flying.height_m):+.2f} % from the prediction); "
      "apexes [mm] " + ", ".join(f"{1000 * h:.2f}" for h in flying.replay.apex_heights_m))
down = next(p for p in flying.phases if p.name == "flight_down")
print(f"  fall: V in [{down.voltages_V.min():.2f}, {down.voltages_V.max():.2f}] V, "
      f"least stroke {1000 * down.nodes[1].min():.2f} mm, stroke at touchdown "
      f"{1000 * down.nodes[1, -1]:.2f} mm, current at touchdown {down.nodes[4, -1]:.2f} A")

# %% [markdown]
# Acting in flight buys no measurable height: the ground-only optimum is a feasible profile
# here (0 V in flight), and IPOPT returns an equally high hop. The height objective does not
# price energy, so the flight voltages it picks are one choice among equally high hops; this
# one retracts the leg during the fall, has it back on the stop at touchdown with the current
# already near `-Vmax / R`, and draws about a joule more per hop. Its replay settles a little
# further from the prediction than the ground-only profile's (the free leg in flight meets the
# extended stop as a rigid constraint in the problem, a compliant one in the simulator).
#
# ## 3. The least energy for the bang-bang height
#
# `objective="energy"` minimises the electrical energy drawn per hop subject to the apex
# height being at least `required_height_m`, which defaults to the bang-bang orbit's height.

# %%
started = time.perf_counter()
frugal = optimal_hop(model, dataclasses.replace(problem, objective="energy"),
                     replay_hops=REPLAY_HOPS)
print(f"energy-optimal hop: {frugal.status}, {frugal.solver['iterations']} iterations, "
      f"{time.perf_counter() - started:.1f} s")
print(f"  height {1000 * frugal.height_m:.3f} mm (required: the bang-bang orbit's "
      f"{1000 * bang.apex_height_m:.3f} mm)")
print(f"  {'':<28} {'optimal':>10} {'bang-bang':>10} {'change':>8}")
print(f"  {'electrical energy/hop [J]':<28} {frugal.energy_per_hop_J:>10.3f} "
      f"{bang.electrical_energy_per_hop_J:>10.3f} "
      f"{percent(frugal.energy_per_hop_J, bang.electrical_energy_per_hop_J):>+7.2f}%")
print(f"  {'copper loss/hop [J]':<28} {frugal.copper_loss_per_hop_J:>10.3f} "
      f"{bang.copper_loss_per_hop_J:>10.3f} "
      f"{percent(frugal.copper_loss_per_hop_J, bang.copper_loss_per_hop_J):>+7.2f}%")
print(f"  saved per hop: {bang.electrical_energy_per_hop_J - frugal.energy_per_hop_J:.3f} J "
      f"of energy drawn, {bang.copper_loss_per_hop_J - frugal.copper_loss_per_hop_J:.3f} J "
      "of copper loss")
print(f"  copper loss share of the energy: "
      f"{frugal.copper_loss_per_hop_J / frugal.energy_per_hop_J:.2f} (bang-bang "
      f"{bang.copper_loss_per_hop_J / bang.electrical_energy_per_hop_J:.2f})")
print(f"  replay ({len(frugal.replay.apex_heights_m)} hops): {frugal.replay.mode!r}, "
      f"{1000 * frugal.replay.height_m:.2f} mm, first hop's energy "
      f"{frugal.replay.energy_per_hop_J:.3f} J")

# %%
fig, (ax_v, ax_q) = plt.subplots(1, 2, figsize=(12, 4.6), layout="constrained")
for label, one, color in (("height-optimal", hop, "C0"), ("height-optimal, flight actuation",
                                                          flying, "C3"),
                          ("energy-optimal at the bang-bang height", frugal, "C4")):
    t, volts, q1, q2, current = predicted(one)
    ax_v.plot(1000 * t, volts, drawstyle="steps-post", color=color, label=label)
    ax_q.plot(1000 * t, 1000 * q2, color=color, label=label)
t, volts, q1, q2, current = curves[2][1]
ax_v.plot(1000 * t, volts, color="C2", lw=1, label="bang-bang orbit")
ax_q.plot(1000 * t, 1000 * q2, color="C2", lw=1, label="bang-bang orbit")
ax_v.set_ylabel("voltage [V]")
ax_q.set_ylabel("stroke $q_2$ [mm]")
fig.legend(*ax_v.get_legend_handles_labels(), loc="outside lower center", ncols=4,
           fontsize=8)  # one legend for both panels, under them: off the curves
for ax in (ax_v, ax_q):
    ax.set_xlabel("time from the apex [ms]")
    ax.grid(alpha=0.3)
fig.suptitle("optimal profiles (predictions) and the bang-bang hop", fontsize=10)

# %% [markdown]
# At the same height the energy-optimal profile draws about a fifth less energy than the
# bang-bang law, and the copper loss falls by about as much as the energy drawn: the saving is
# resistive heat. The right-hand plot shows how its stroke differs from the height-optimal one.
#
# ## 4. Designing the spring and the profile together
#
# A `DesignVariable` passed to `optimal_hop` becomes a decision variable of the same NLP (the
# damping ratio stays 10 % of critical). The bang-bang co-design beside it
# (`design_for_ratio` of the shipped co-design problem, 10 % damping) solves the bang-bang
# orbit over the stiffness instead.

# %%
started = time.perf_counter()
joint = optimal_hop(model, problem,
                    design=[DesignVariable(path=K_PATH, min=300, max=2000, tolerance=1.0)],
                    replay_hops=REPLAY_HOPS)
joint_time = time.perf_counter() - started
started = time.perf_counter()
problem_c, _ = load_codesign_problem()
bang_design = design_for_ratio(problem_c, load_model(), 0.1)
bang_time = time.perf_counter() - started
print(f"joint design (spring + optimal profile): {joint.status}, "
      f"{joint.solver['iterations']} iterations, {joint_time:.1f} s")
print(f"  k* = {joint.design[K_PATH]:.1f} N/m, height {1000 * joint.height_m:.2f} mm, "
      f"energy {joint.energy_per_hop_J:.3f} J per hop")
print(f"  replay ({len(joint.replay.apex_heights_m)} hops): {joint.replay.mode!r}, "
      f"{1000 * joint.replay.height_m:.2f} mm")
print(f"bang-bang co-design: {bang_design.status}, {bang_design.evaluations} orbits, "
      f"{bang_time:.1f} s")
print(f"  k* = {bang_design.design[K_PATH]:.1f} N/m, height {1000 * bang_design.height_m:.2f} mm, "
      f"energy {bang_design.energy_per_hop_J:.3f} J per hop")
print(f"the joint design is {percent(joint.height_m, bang_design.height_m):+.2f} % higher than "
      f"the bang-bang co-design, and {percent(joint.height_m, hop.height_m):+.2f} % higher "
      f"than the optimal profile at {model.spring.stiffness_N_m:g} N/m")

# %% [markdown]
# With the optimal profile the best spring is about 30 N/m stiffer than the bang-bang
# optimum, and spring and profile together raise the hop by about 8 % over the bang-bang
# co-design. IPOPT is a local method started here from the 680-N/m hop, so nothing above shows
# that this joint optimum is the global one; the bang-bang co-design brackets the whole
# stiffness range before refining.

# %% [markdown]
# ## 5. Refinement (full mode only)
#
# The same problem with twice the shooting intervals in every phase. The relative change of
# the height says how much the default grid's answer depends on the grid.

# %%
if QUICK:
    print("skipped in quick mode")
else:
    started = time.perf_counter()
    fine = optimal_hop(model, dataclasses.replace(problem, intervals=problem.intervals.scaled(2)),
                       replay_hops=REPLAY_HOPS)
    print(f"twice the intervals ({fine.solver['intervals']}): {fine.status}, "
          f"{fine.solver['iterations']} iterations, {time.perf_counter() - started:.1f} s")
    print(f"  height {1000 * fine.height_m:.3f} mm vs {1000 * hop.height_m:.3f} mm: "
          f"{percent(fine.height_m, hop.height_m):+.3f} %")
    print(f"  energy per hop {fine.energy_per_hop_J:.3f} J vs {hop.energy_per_hop_J:.3f} J: "
          f"{percent(fine.energy_per_hop_J, hop.energy_per_hop_J):+.2f} %")
    print(f"  replay: {fine.replay.mode!r}, {1000 * fine.replay.height_m:.3f} mm vs "
          f"{1000 * hop.replay.height_m:.3f} mm for the default grid")

# %% [markdown]
# In full mode the finer grid moves the predicted height by about 0.002 %: the default grid
# (graded towards touchdown and lift-off) has converged far below the gains of sections 1 and 4.
# The energy per hop moves by a few percent (2.5 % when measured): the height objective does not
# price energy, and the finer grid's equally high profile happens to draw less. Each energy is
# its own profile's (the replays draw the same); section 3 asks for the least.

# %%
print(f"notebook ran in {time.perf_counter() - NOTEBOOK_STARTED:.0f} s (quick mode: {QUICK})")
