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
# # The LEAP hopper: model and hybrid simulation
#
# LEAP is a one-legged hopper driven by a voice coil with a compression spring in parallel
# (a *linear elastic actuator in parallel*). Two masses, the torso `m1` at height `q1` and the
# foot `m2`, are joined by a prismatic joint of stroke `q2`; the foot height is `y = q1 - q2`.
# The coil is a series R-L circuit with back-EMF, its force is `Kf(q2) I`, and the paper's
# bang-bang law (eq. 6) applies `0 V` in flight, `-Vmax` while the leg compresses and `+Vmax`
# while it extends. The ground and both stroke stops are a stiff, strongly damped contact law
# (eq. 5).
#
# This notebook loads the default model (Table I of the paper, with an *assumed* bell-shaped
# force-stroke curve), looks at the scales that govern it, simulates one trial with located
# mode switches, audits the energy books, and runs a small stiffness sweep (a miniature of the
# paper's Fig. 4).
#
# Set `LEAP_OPT_QUICK=1` to run a shortened version (3-s trial, 6-point sweep), as CI does.

# %%
import math
import os

# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np

import leap_opt
from leap_opt.hoppers.leap.dynamics import STATE_NAMES
from leap_opt.studies.sweep import StiffnessGrid, SweepProblem, run_sweep

QUICK = os.environ.get("LEAP_OPT_QUICK", "") == "1"
DURATION_S = 3.0 if QUICK else 10.0  # the paper's trials last 10 s
print(f"leap-opt {leap_opt.__version__}; quick mode: {QUICK}; trial length {DURATION_S:g} s")

# %% [markdown]
# ## The model
#
# `load_model()` reads `models/leap_table1.yaml` (SI units, every name carries its unit) and
# returns a frozen, validated `Model`.

# %%
model = leap_opt.load_model()
coil, spring = model.coil, model.spring

rows = [
    ("torso mass m1", model.torso_mass_kg, "kg"),
    ("foot mass m2", model.foot_mass_kg, "kg"),
    ("spring stiffness k", spring.stiffness_N_m, "N/m"),
    ("damping ratio (of 2 sqrt(k m1))", spring.damping_ratio, "-"),
    ("damping b", model.damping_N_s_m, "N s/m"),
    ("spring rest length l0", spring.rest_length_m, "m"),
    ("coil resistance R", coil.resistance_ohm, "ohm"),
    ("coil inductance L", coil.inductance_H, "H"),
    ("force constant Kf (mid-stroke)", coil.force_constant_N_A, "N/A"),
    ("supply voltage Vmax", coil.max_voltage_V, "V"),
    ("stroke range", f"{model.stroke.min_m:g} .. {model.stroke.max_m:g}", "m"),
    ("flight threshold q2_thresh", model.controller.flight_threshold_m, "m"),
    ("ground stiffness kg", model.ground.stiffness_N_m, "N/m"),
    ("ground relaxation speed vmax", model.ground.max_relaxation_speed_m_s, "m/s"),
    ("initial torso height q1(0)", model.initial.torso_height_m, "m"),
    ("initial stroke q2(0)", model.initial.stroke_m, "m"),
]
print(model.name)
for name, value, unit in rows:
    text = f"{value:.4g}" if isinstance(value, float) else str(value)
    print(f"  {name:<34} {text:>16}  {unit}")
print("  Kf profile (relative, 10 nodes): ", coil.force_constant_profile)

# %% [markdown]
# The force-stroke curve `Kf(q2)` of the paper's Fig. 2-B is not tabulated; the default model
# assumes a bell (flat in the middle, 15 % lower at both ends). Here it is, with the flight
# threshold above which the controller switches the coil off.

# %%
nodes = np.linspace(model.stroke.min_m, model.stroke.max_m, len(coil.force_constant_profile))
kf_nodes = coil.force_constant_N_A * np.asarray(coil.force_constant_profile)
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(1000 * nodes, kf_nodes, "o-")
ax.axvline(1000 * model.controller.flight_threshold_m, color="C3", ls="--", lw=1,
           label="flight threshold")
ax.set_xlabel("stroke q2 [mm]")
ax.set_ylabel("Kf [N/A]")
ax.set_title("assumed force-stroke curve (piecewise linear)")
ax.grid(alpha=0.3)
ax.legend()
fig.tight_layout()

# %% [markdown]
# ## Scales worth keeping in mind
#
# A few back-of-the-envelope numbers explain most of the behaviour:
#
# * the electrical time constant `L/R` is a fraction of a millisecond, so the current follows
#   the voltage almost at once, and the coil is essentially a force source `Kf V/R` minus
#   back-EMF damping `Kf Kb/R`;
# * the stall force `Kf Vmax/R` is *less than the robot's weight*: the coil alone cannot hold
#   the hopper up, the spring carries the weight and the coil pumps energy into the bounce;
# * the static compression under the torso, `m1 g/k`, and the spring-mass half period
#   `pi sqrt(m1/k)` set how deep and how long a stance is.

# %%
g = model.gravity_m_s2
m1, m2 = model.torso_mass_kg, model.foot_mass_kg
k = spring.stiffness_N_m
kf, R = coil.force_constant_N_A, coil.resistance_ohm
stall = kf * coil.max_voltage_V / R
kb = kf if coil.back_emf_V_s_m is None else coil.back_emf_V_s_m
stroke_len = model.stroke.max_m - model.stroke.min_m
drop = model.initial.torso_height_m - model.initial.stroke_m
scales = [
    ("electrical time constant L/R", 1000 * coil.inductance_H / R, "ms"),
    ("stall force Kf Vmax/R (mid-stroke)", stall, "N"),
    ("stall force at the stroke ends", stall * min(coil.force_constant_profile), "N"),
    ("torso weight m1 g", m1 * g, "N"),
    ("total weight (m1 + m2) g", (m1 + m2) * g, "N"),
    ("stall force / total weight", stall / ((m1 + m2) * g), "-"),
    ("back-EMF damping Kf Kb/R", kf * kb / R, "N s/m"),
    ("spring damping b", model.damping_N_s_m, "N s/m"),
    (f"static compression m1 g/k at k = {k:g} N/m", 1000 * m1 * g / k, "mm"),
    ("  ... as a fraction of the stroke", m1 * g / k / stroke_len, "-"),
    ("spring-mass half period pi sqrt(m1/k)", math.pi * math.sqrt(m1 / k), "s"),
    ("free fall from the initial state sqrt(2 h/g)", math.sqrt(2 * drop / g), "s"),
    ("ground damping kg |y|/vmax at 1 mm", model.ground.stiffness_N_m * 1e-3
     / model.ground.max_relaxation_speed_m_s, "N s/m"),
]
for name, value, unit in scales:
    print(f"  {name:<46} {value:>9.4g}  {unit}")

# %% [markdown]
# The ground damping at a millimetre of penetration is hundreds of times the spring damping:
# a nearly plastic landing. Together with the sub-millisecond `L/R` this makes the system
# stiff, so leap-opt integrates it with SUNDIALS CVODES (BDF) one smooth mode at a time and
# locates every mode switch (touchdown, lift-off, stroke stops, voltage switches, foot apex)
# as an event.
#
# ## One trial

# %%
result = leap_opt.simulate(model, duration=DURATION_S)
stats = result.solver
print(f"{result.hops} hops in {result.duration_s:g} s; steady-state foot clearance "
      f"{1000 * result.steady_state_height_m:.1f} mm (mean apex of the hops over the second half)")
print(f"{stats.method} on the {stats.engine} engine: rtol {stats.rtol:g}, atol {stats.atol:g}, "
      f"{stats.steps} steps, "
      f"{stats.integrator_calls} integrator calls, {stats.events} events, "
      f"{stats.wall_time_s:.2f} s wall time")
print(f"{result.time_s.size} recorded points; states: {', '.join(STATE_NAMES)}")

# %% [markdown]
# ### A Fig. 7-like view
#
# Torso and foot height (top) and the coil force (bottom): the commanded force `Kf V/R` is a
# square wave, the actual force `Kf I` falls short of it by the back-EMF while the leg moves.
# The right-hand column zooms in on one hop, with the stance phases shaded.

# %%
t = result.time_s
foot = result.signals["foot_height_m"]
stance = result.signals["ground_contact"] > 0.5

# the zoom window: from the lift-off before the last apex to the next lift-off (or the end)
apex_t = result.apex_times_s[-1] if result.hops else 0.5 * result.duration_s
lift_offs = np.array([e.time_s for e in result.events if e.kind == "lift-off"])
before = lift_offs[lift_offs < apex_t]
after = lift_offs[lift_offs > apex_t]
zoom = (before[-1] - 0.02 if before.size else max(0.0, apex_t - 0.2),
        after[0] + 0.02 if after.size else result.duration_s)

fig, axes = plt.subplots(2, 2, figsize=(13.5, 6), sharex="col", layout="constrained",
                         gridspec_kw={"width_ratios": [2.2, 1]})
for col, (lo, hi) in enumerate([(0.0, result.duration_s), zoom]):
    top, bottom = axes[0, col], axes[1, col]
    top.plot(t, 1000 * result.states[:, 0], label="torso $q_1$")
    top.plot(t, 1000 * foot, label="foot $q_1 - q_2$")
    if result.hops:
        top.plot(result.apex_times_s, 1000 * result.apex_heights_m, "v", ms=4, color="C3",
                 label="foot apexes")
    top.axhline(1000 * result.steady_state_height_m, color="C3", lw=0.8, ls="--",
                label=f"steady state {1000 * result.steady_state_height_m:.1f} mm")
    bottom.plot(t, result.signals["commanded_force_N"], lw=0.9, label="commanded $K_f V/R$")
    bottom.plot(t, result.signals["coil_force_N"], lw=0.9, label="actual $K_f I$")
    for ax in (top, bottom):
        ax.fill_between(t, 0, 1, where=stance, transform=ax.get_xaxis_transform(),
                        color="0.85", lw=0, label="stance" if ax is top else None)
        ax.set_xlim(lo, hi)
        ax.grid(alpha=0.3)
    bottom.set_xlabel("time [s]")
axes[0, 0].set_ylabel("height [mm]")
axes[1, 0].set_ylabel("coil force [N]")
for row in axes:  # right of the zoom, off the curves
    row[1].legend(*row[0].get_legend_handles_labels(), loc="upper left",
                  bbox_to_anchor=(1.02, 1), fontsize=8)
axes[0, 0].set_title(f"k = {k:g} N/m, b = {model.damping_N_s_m:.3g} N s/m")
axes[0, 1].set_title("one hop")

# %% [markdown]
# The hop height settles within a few hops; each apex is a located event, so the steady-state
# height is an average of exact apexes rather than of samples on an output grid.

# %%
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(np.arange(1, result.apex_heights_m.size + 1), 1000 * result.apex_heights_m, "o-", ms=4)
ax.axhline(1000 * result.steady_state_height_m, color="C3", lw=0.8, ls="--")
ax.set_xlabel("apex (hops and any ground bounces)")
ax.set_ylabel("apex foot clearance [mm]")
ax.grid(alpha=0.3)
fig.tight_layout()

# %% [markdown]
# ## Energy audit
#
# Path integrals of the electrical power in, the copper, damper and contact losses, plus the
# change of stored (magnetic, kinetic, gravitational, spring) energy between the first and the
# last state. For the exact solution the books balance; the residual measures the integration
# error at the chosen tolerances.

# %%
audit = result.energy.to_dict()
labels = {
    "electrical_in_J": "electrical energy in  (+)",
    "emf_mismatch_J": "(Kf - Kb) I q2' work  (+)",
    "copper_loss_J": "copper loss R I^2  (-)",
    "damper_loss_J": "spring damper loss  (-)",
    "contact_loss_J": "ground and stop contacts  (-)",
    "magnetic_change_J": "change of magnetic energy  (-)",
    "kinetic_change_J": "change of kinetic energy  (-)",
    "gravity_change_J": "change of gravitational energy  (-)",
    "spring_change_J": "change of spring energy  (-)",
}
print(f"  {'term':<36} {'energy [J]':>12}")
for key, label in labels.items():
    print(f"  {label:<36} {audit[key]:>12.5f}")
print(f"  {'residual':<36} {audit['residual_J']:>12.2e}   "
      f"({audit['residual_J'] / audit['electrical_in_J']:.1e} of the energy in)")
mechanical = audit["electrical_in_J"] - audit["copper_loss_J"] - audit["magnetic_change_J"]
print(f"\n  coil efficiency (mechanical work / electrical energy): "
      f"{mechanical / audit['electrical_in_J']:.0%}")

# %% [markdown]
# Most of the electrical energy heats the coil. The coil's efficiency is the back-EMF over the
# applied voltage, `Kb q2' / V`: at stroke speeds of a few tenths of a metre per second the
# back-EMF is a few volts against the 22.2-V supply.
#
# ## Events
#
# Every mode switch is an event located to within a nanosecond. The first few: the free fall
# from the initial state ends in a touchdown, the controller switches to `-Vmax` as the leg
# compresses, the leg may bottom out on the lower stop, then `+Vmax` drives the extension, the
# coil is switched off above the flight threshold, the foot lifts off and the spring re-extends
# to its stop.

# %%
print(f"  {'time [ms]':>10}  {'event':<18} value")
for event in result.events[:16]:
    if event.kind == "voltage_switch":
        value = f"{event.value:+.1f} V"
    elif event.kind == "apex":
        value = f"foot at {1000 * event.value:.1f} mm"
    else:
        value = ""
    print(f"  {1000 * event.time_s:>10.3f}  {event.kind:<18} {value}")
kinds = sorted({e.kind for e in result.events})
print("\nevent counts:", ", ".join(f"{kind} {sum(e.kind == kind for e in result.events)}"
                                   for kind in kinds))

# %% [markdown]
# ### An oracle: the first touchdown
#
# Until the first touchdown the robot falls freely with the spring at rest and no current, so
# the touchdown time must be `sqrt(2 h/g)`. The difference is the integration error, and it
# shrinks with the tolerances as it should.

# %%
exact = math.sqrt(2 * drop / g)
print(f"  exact touchdown time {1000 * exact:.6f} ms")
print(f"  {'rtol':>8} {'atol':>8} {'error [s]':>11}")
for rtol, atol in [(1e-4, 1e-5), (1e-6, 1e-8), (1e-9, 1e-11)]:
    fall = leap_opt.simulate(model, duration=1.05 * exact,
                             integration=leap_opt.Integration(rtol=rtol, atol=atol))
    first = next(e for e in fall.events if e.kind == "touchdown")
    print(f"  {rtol:>8g} {atol:>8g} {first.time_s - exact:>11.2e}")

# %% [markdown]
# ## A small stiffness sweep
#
# The paper's Fig. 4 plots the steady-state hop height against spring stiffness for 0, 5 and
# 10 % of critical damping; its 10 % curve (and the hardware) peak near 600 N/m. Here is a
# coarse version (the full 101 x 3 grid is `problems/fig4_sweep.yaml`, run by
# `leap-opt sweep`). Each point is a whole trial; the integrators are built once and serve
# every stiffness and damping.

# %%
problem = SweepProblem(
    name="small stiffness sweep",
    stiffness_N_m=StiffnessGrid(start=200.0, stop=2000.0, points=6 if QUICK else 19),
    damping_ratios=(0.10,) if QUICK else (0.0, 0.05, 0.10),
    duration_s=DURATION_S,
)
sweep = run_sweep(problem, model, workers=1 if QUICK else None)
print(f"{len(sweep.points)} points in {sweep.wall_time_s:.1f} s on {sweep.workers} worker(s), "
      f"{sweep.failures} failed")
print(f"  {'damping ratio':>13}  {'best k [N/m]':>12}  {'height [mm]':>11}")
for row in sweep.best():
    print(f"  {row['spring.damping_ratio']:>13g}  {row['spring.stiffness_N_m']:>12.0f}  "
          f"{1000 * row['height_m']:>11.1f}")

# %%
fig, ax = plt.subplots(figsize=(7, 4))
for i, ratio in enumerate(problem.damping_ratios):
    on_curve = sweep.column("spring.damping_ratio") == ratio
    ks = sweep.column("spring.stiffness_N_m")[on_curve]
    heights = sweep.column("height_m")[on_curve]
    ax.plot(ks, 1000 * heights, "o-", ms=4, color=f"C{i}",
            label=f"{100 * ratio:g} % critical damping")
for i, row in enumerate(sweep.best()):
    ax.plot(row["spring.stiffness_N_m"], 1000 * row["height_m"], "*", ms=12, color=f"C{i}")
ax.axvline(600, color="0.5", ls=":", lw=1, label="paper's optimum (10 %), ~600 N/m")
ax.set_xlabel("spring stiffness k [N/m]")
ax.set_ylabel("steady hop height (foot clearance) [mm]")
ax.set_title(f"{problem.name}, {problem.duration_s:g}-s trials")
ax.grid(alpha=0.3)
ax.legend(fontsize=8)
fig.tight_layout()

# %% [markdown]
# Simulation is expected to overestimate the hardware (the model has no rail friction on the
# torso); the paper's best hardware steady state is 35 mm of ground clearance. In quick mode
# the trials are only 3 s long and the grid is coarse, so read the curve's shape, not its
# numbers.
