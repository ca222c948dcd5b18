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
# # Your own hopper: a series-elastic voice-coil leg
#
# Nothing in leap-opt's engines, orbit solver or studies knows the LEAP leg: they read a
# *description* of a hybrid system (`leap_opt.core.system.HybridSystem`) and a *kind of hopper*
# (`leap_opt.core.hopper.Hopper`) that turns a model file into it. This notebook writes another
# leg outside the library, `models/series_elastic.py`, and runs the whole toolkit on it:
#
# 1. what a description holds;
# 2. a simulation on both engines, and its energy books;
# 3. its periodic orbit and Floquet multipliers;
# 4. a stiffness sweep and a co-design of its spring;
# 5. which leg hops higher on the same coil and supply, LEAP's parallel spring or the series
#    one, each at its best spring, and why.
#
# Set `LEAP_OPT_QUICK=1` to run a shortened version (coarser grids), as CI does.

# %%
# %matplotlib inline
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import leap_opt
from leap_opt import Integration, load_model, simulate
from leap_opt.studies.codesign import CodesignProblem, DesignVariable, design_for_ratio
from leap_opt.core.hopper import hopper_of
from leap_opt.engines.integration import compiled_engine_problem
from leap_opt.analysis.orbit import periodic_orbit
from leap_opt.studies.sweep import StiffnessGrid, SweepProblem, run_sweep

QUICK = os.environ.get("LEAP_OPT_QUICK", "") == "1"
ROOT = Path(leap_opt.__file__).resolve().parent.parent
MODEL_FILE = ROOT / "models" / "series_elastic.yaml"
RATIO = 0.10  # the series spring's damping ratio, as the LEAP spring's in Table I
K = "spring.stiffness_N_m"
print(f"leap-opt {leap_opt.__version__}; quick mode: {QUICK}")

# %% [markdown]
# ## 1. What a description holds
#
# The leg: the coil drives a *slider* (its moving part, 0.1 kg) over LEAP's 63.5 mm stroke
# between the same two hard stops, and the foot hangs from the slider on a *series* spring. No
# spring sits beside the coil. Here is the whole kind of hopper:

# %%
print((ROOT / "models" / "series_elastic.py").read_text())

# %% [markdown]
# Its parts, top to bottom:
#
# * **the model class**, `SeriesElastic`: LEAP's `Model` (so every study, the bang-bang law
#   and the sweeps over `spring.stiffness_N_m` take it) with one field added, the slider's
#   mass; `spring` *is* the series spring. Checks across fields go in `__post_init__`, as
#   `"field: message"` (a model file's error names the file and the field).
# * **the shape** (`SeriesShape`): what one build of the equations serves (here every model
#   with the same number of Kf profile nodes), with `system(n_controller)` and
#   `parameters(model)`, the model's entries of the parameter vector.
# * **the declaration** (`_system`): the states (`q1_m`, `q2_m`, `current_A`, ... by the
#   names the controllers read), the parameters (model values, the mode flags and the input,
#   the controller's slots, the release speed, each named), the flow, the energy integrals
#   (the first source is the energy a hop draws), the guards (mode guards, then the apex
#   observer), the rules (LEAP's: a contact toggles its flag, the ground arms the apex), the
#   stored energies, the outputs (the plots and mode labels read `foot_height_m`,
#   `ground_contact`, ...), the height, and the Poincaré section (at the foot's apex, where
#   `q3' = q1'`: a state fixed equal to another, not solved for).
# * **the start** and `register(Hopper(...))`: the kind is found from the model's class.
#
# Its model file is LEAP's Table I with the series spring and the slider; its first line
# names the kind (`hopper: series_elastic:SERIES_ELASTIC`: the module beside the file and the
# kind in it), so `load_model` and every command (`--model models/series_elastic.yaml`) read
# it as that kind:

# %%
print(MODEL_FILE.read_text())
model = load_model(MODEL_FILE)
kind = hopper_of(model)
print(f"{kind.name}: {type(model).__name__}, slider {1000 * model.slider_mass_kg:g} g, "
      f"series spring {model.spring.stiffness_N_m:g} N/m")

# %% [markdown]
# ## 2. A simulation on both engines, and its energy books
#
# The paper's bang-bang law drives it unchanged (it reads the coil's stroke `q2_m` and its
# rate by name). The compiled engine runs where SUNDIALS is found (Python >= 3.12 installs
# it with leap-opt); the CasADi engine runs everywhere. At tight tolerances both record the
# same events and apexes.

# %%
TIGHT = dict(rtol=1e-10, atol=1e-12)
engines = ["casadi"] + (["compiled"] if compiled_engine_problem() is None else [])
runs = {engine: simulate(model, duration=3.0, integration=Integration(engine=engine, **TIGHT))
        for engine in engines}
run = runs["casadi"]
for engine, result in runs.items():
    print(f"{engine:>8}: {len(result.events)} events, apexes "
          f"{np.array2string(1000 * result.apex_heights_m, precision=2)} mm")
if len(runs) == 2:
    engines_apart_m = np.max(np.abs(runs["compiled"].apex_heights_m - run.apex_heights_m))
    print(f"the engines' apexes differ by at most {engines_apart_m:.1e} m")

audit = run.energy.to_dict()
for key, value in audit.items():
    print(f"  {key:<20} {value:>12.5f} J")
print(f"books close to {abs(audit['residual_J']):.1e} J of {audit['electrical_in_J']:.1f} J "
      f"drawn")

# %%
names = run.state_names
fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
q1, q2 = (run.states[:, names.index(n)] for n in ("q1_m", "q2_m"))
top.plot(run.time_s, 1000 * q1, label="torso $q_1$")
top.plot(run.time_s, 1000 * run.signals["slider_height_m"], label="slider $q_1 - q_2$")
top.plot(run.time_s, 1000 * run.signals["foot_height_m"], label="foot $q_1 - q_3$")
top.plot(run.apex_times_s, 1000 * run.apex_heights_m, "v", color="C3", label="foot apexes")
top.set_ylabel("height [mm]")
bottom.plot(run.time_s, run.signals["voltage_V"], label="coil voltage [V]")
bottom.plot(run.time_s, run.signals["spring_force_N"], label="series spring force [N]")
bottom.set_xlabel("time [s]")
for ax in (top, bottom):
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
top.set_title(f"{model.name}: k = {model.spring.stiffness_N_m:g} N/m, bang-bang")
plt.show()

# %% [markdown]
# ## 3. The periodic orbit
#
# Newton on the apex-to-apex map over the section's six coordinates. The multipliers are
# those of the return map: all inside the unit circle, the hop is stable, and its height is
# the one the simulation settles to.

# %%
orbit = periodic_orbit(model, gradient_fields=())
print(orbit.message)
print(f"apex {1000 * orbit.apex_height_m:.2f} mm (the simulation's last apex "
      f"{1000 * run.apex_heights_m[-1]:.2f} mm), period {orbit.period_s:.3f} s")
print("Floquet multipliers:", np.array2string(orbit.floquet_multipliers, precision=3))

# %% [markdown]
# ## 4. A stiffness sweep and a co-design of the series spring
#
# `run_sweep` over `spring.stiffness_N_m` (each point a whole trial from the drop), then the
# co-design's bracket and golden-section search of the steady orbit's height, as for LEAP
# (`notebooks/02_codesign.py`). Above about 2000 N/m two stable hops coexist: the drop
# settles on a low one (some 19 mm), while orbits continued from softer springs keep a high
# one (about 32 mm at 2000 N/m); the sweep reports the first, the co-design's best is the
# higher branch near 1000 N/m, where the two are one.

# %%
grid = StiffnessGrid(start=300.0, stop=3000.0, points=4 if QUICK else 10)
sweep = run_sweep(SweepProblem("series spring", stiffness_N_m=grid, damping_ratios=(RATIO,),
                               duration_s=3.0 if QUICK else 6.0), model, workers=1)
print(f"{len(sweep.points)} points, {sweep.failures} failed")
for k, height in zip(sweep.column(K), sweep.column("height_m")):
    print(f"  k = {k:6.0f} N/m: {1000 * height:5.1f} mm")


def codesign(hopper, top_N_m: float):
    """The best spring (300 N/m .. ``top_N_m``, to 10 N/m) at the damping ratio ``RATIO``."""
    variable = DesignVariable(path=K, min=300.0, max=top_N_m,
                              tolerance=10.0)
    problem = CodesignProblem(name="best spring", design=(variable,), damping_ratios=(RATIO,),
                              bracket_points=5 if QUICK else 9)
    return design_for_ratio(problem, hopper, RATIO)


series_best = codesign(model, 5000.0)
print(series_best)

# %%
fig, ax = plt.subplots(figsize=(8, 4))
ax.plot(sweep.column(K), 1000 * sweep.column("height_m"), "o-", label="sweep: trials from the drop")
orbits = sorted((x[0], height) for x, height, stable in series_best.points if stable)
ax.plot(*zip(*[(k, 1000 * h) for k, h in orbits]), ".", color="C1",
        label="co-design: stable orbits")
ax.plot(series_best.design[K], 1000 * series_best.height_m, "*", ms=14, color="C3",
        label=f"best {series_best.design[K]:.0f} N/m, {1000 * series_best.height_m:.1f} mm")
ax.set_xlabel("series spring stiffness [N/m]")
ax.set_ylabel("steady hop height (foot clearance) [mm]")
ax.grid(alpha=0.3)
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## 5. Which leg hops higher on the same coil and supply?
#
# LEAP's parallel spring at its co-designed best against the series leg at its best, both
# under the paper's bang-bang law at 10 % damping, on the same coil, supply, stroke, masses
# and ground (the series leg carries its 0.1 kg slider besides). For one steady hop of each
# (apex to apex of a long run) we book what the supply drew, what the copper burnt (and how
# much of it in flight), the coil's mechanical work `Kf I q2'`, the time the coil was off,
# and the flight: the centre of mass rises `g t_f^2 / 8` in a flight of `t_f`, whatever the
# leg does meanwhile.

# %%
leap_best = codesign(load_model(), 3000.0)
print(leap_best)
best = {"LEAP (parallel)": (load_model(), leap_best),
        "series-elastic": (model, series_best)}


def one_hop(hopper, design) -> dict:
    """The last whole hop (apex to apex, and its touchdown) of a 4-s run of ``hopper`` with
    ``design``'s spring."""
    result = simulate(hopper.with_spring(design.design[K], RATIO),
                      duration=4.0)
    start, stop = result.apex_times_s[-3:-1]
    hop = (result.time_s >= start) & (result.time_s <= stop)
    t, signals, names = result.time_s[hop], result.signals, result.state_names
    current = result.states[hop, names.index("current_A")]
    stroke_rate = result.states[hop, names.index("q2_dot_m_s")]
    voltage, flying = signals["voltage_V"][hop], 1 - signals["ground_contact"][hop]
    copper = hopper.coil.resistance_ohm * current**2
    lift_off = next(e.time_s for e in result.events if e.kind == "lift-off" and e.time_s > start)
    touchdown = next(e.time_s for e in result.events if e.kind == "touchdown" and e.time_s > stop)
    flight = touchdown - lift_off
    return {"result": result, "time": t - start, "hop": hop,
            "height_mm": 1000 * result.apex_heights_m[-2], "period_s": stop - start,
            "drawn_J": np.trapezoid(voltage * current, t), "copper_J": np.trapezoid(copper, t),
            "copper_flight_J": np.trapezoid(copper * flying, t),
            "coil_work_J": np.trapezoid(signals["coil_force_N"][hop] * stroke_rate, t),
            "coil_off_s": np.trapezoid((voltage == 0).astype(float), t),
            "stance_s": np.trapezoid(signals["ground_contact"][hop], t),
            "flight_s": flight, "rise_mm": 1000 * hopper.gravity_m_s2 * flight**2 / 8}


hops = {name: one_hop(*pair) for name, pair in best.items()}
print(f"{'':>16} {'k [N/m]':>8} {'foot [mm]':>9} {'CoM rise [mm]':>13} {'flight [s]':>10} "
      f"{'drawn [J]':>9} {'copper [J]':>10} {'in flight':>9} {'coil work [J]':>13} "
      f"{'coil off [s]':>12} {'stance [s]':>10} {'hop [s]':>7}")
for name, h in hops.items():
    k = best[name][1].design[K]
    print(f"{name:>16} {k:8.0f} {h['height_mm']:9.1f} {h['rise_mm']:13.1f} "
          f"{h['flight_s']:10.3f} {h['drawn_J']:9.2f} {h['copper_J']:10.2f} "
          f"{h['copper_flight_J']:9.2f} {h['coil_work_J']:13.2f} {h['coil_off_s']:12.3f} "
          f"{h['stance_s']:10.3f} {h['period_s']:7.3f}")
parallel, series = hops["LEAP (parallel)"], hops["series-elastic"]

# %%
fig, axes = plt.subplots(2, 2, figsize=(12, 5.5), sharex="col", sharey="row")
for col, (name, h) in enumerate(hops.items()):
    result, hop = h["result"], h["hop"]
    q1 = result.states[hop, result.state_names.index("q1_m")]
    axes[0, col].plot(h["time"], 1000 * q1, label="torso $q_1$")
    axes[0, col].plot(h["time"], 1000 * result.signals["foot_height_m"][hop], label="foot")
    axes[0, col].fill_between(h["time"], 0, 1000 * result.signals["ground_contact"][hop]
                              * q1.max(), color="0.85", label="stance")
    axes[1, col].plot(h["time"], result.signals["voltage_V"][hop], label="voltage [V]")
    axes[1, col].plot(h["time"], result.signals["coil_force_N"][hop], label="coil force [N]")
    axes[0, col].set_title(f"{name}: k = {best[name][1].design[K]:.0f} "
                           f"N/m, foot apex {h['height_mm']:.1f} mm")
    axes[1, col].set_xlabel("time from apex [s]")
    for ax in axes[:, col]:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
axes[0, 0].set_ylabel("height [mm]")
axes[1, 0].set_ylabel("voltage [V], force [N]")
plt.show()

# %% [markdown]
# **The parallel leg hops higher, on a third of the energy.** At their best springs (LEAP
# near 680 N/m, the series leg near 1000 N/m) LEAP's foot clears the ground by about 41 mm,
# the series leg's by about 33 mm, and LEAP draws some 6 J a hop against some 19 J. The foot
# clearance even flatters the series leg: its centre of mass rises only about 13 mm in a
# flight of 0.10 s (LEAP's: about 44 mm in 0.19 s); the rest of its clearance is the leg
# tucking in flight, the coil pulling the slider and the foot up against the torso (in the
# figure its torso tops out at lift-off and falls through the flight).
#
# Why:
#
# * **Where the energy is stored, and when.** In LEAP the coil and the spring act on the same
#   stroke between torso and foot: in compression the coil pulls with the body's weight and
#   momentum into the spring, in extension it pushes with the spring, so its work goes
#   straight into the stroke that throws the torso up. In the series leg the coil acts
#   between the torso and the slider, and the foot feels only the series spring: the coil's
#   work (about as much as LEAP's, some 1 J a hop) first moves the slider and strains the
#   spring, which gives it back on its own clock; and while the slider sits on a stop the
#   coil does no work at all (`q2' = 0`), its current only heats the copper.
# * **The coil's work against the slider and the stops.** The bang-bang law tells flight
#   from stance by the coil's stroke. In LEAP the parallel spring extends the stroke in flight
#   and the coil rests; in the series leg the stroke is the slider's, held against the bottom
#   stop by the coil's own pull, so the law seldom sees "flight": the coil is off only a few
#   milliseconds a hop, and in flight it holds the slider stalled, burning copper (about 4 J
#   a hop in flight alone) for no work.
# * **Timing.** The series leg's stance is long (about 0.31 s of its 0.41 s hop, against
#   0.16 s of LEAP's 0.35 s): its push comes late and slowly through the soft chain of slider
#   and spring, and the foot leaves the ground with little vertical speed of the whole body.
#
# A series spring is not hopeless, but it wants another law (one that reads the ground, not
# the stroke) and a stiffer coupling in its timing; with the paper's law on the paper's coil,
# the parallel spring wins.
