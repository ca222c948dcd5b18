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
# # Calibration: measure, fit the model, design on the fitted model
#
# The paper's model says the best spring at 10 % damping is near 680 N/m and hops 41 mm; the
# paper's hardware peaks near 600 N/m and hops 35 mm. The paper blames friction it did not
# model. This notebook
#
# 1. calibrates a model step by step on a recorded run (here a run simulated from a model with
#    known friction plus sensor noise, so that we can see the fit find it again);
# 2. looks at the shipped hardware model, `models/leap_hardware.yaml`, fitted by
#    `leap-opt calibrate` to the paper's two hardware numbers, against the default model;
# 3. measures what the fitted friction costs in hop height and energy.
#
# Set `LEAP_OPT_QUICK=1` to run a shortened version (fewer samples and springs), as CI does.

# %%
# %matplotlib inline
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import leap_opt
from leap_opt import Integration, calibrate, load_model, simulate
from leap_opt.studies.calibration import CalibrationProblem, Dataset, FittedField, Noise
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.analysis.orbit import periodic_orbit

QUICK = os.environ.get("LEAP_OPT_QUICK", "") == "1"
ROOT = Path(leap_opt.__file__).resolve().parent.parent
print(f"leap-opt {leap_opt.__version__}; quick mode: {QUICK}")

# %% [markdown]
# ## 1. A fit step by step
#
# A recorded second of hopping: torso height and stroke sampled every 10 ms, as the rig's
# encoders would give them, with 0.5 mm of noise. The "true" leg has 0.3 N of sliding friction
# in its bearings and 0.8 N on its rail.

# %%
truth = with_fields(load_model(), {"friction.stroke_sliding_N": 0.3,
                                   "friction.rail_sliding_N": 0.8})
# tight tolerances: the record must not carry the integrator's own error into the fit
run = simulate(truth, duration=1.0, integration=Integration(rtol=1e-8, atol=1e-10))
rng = np.random.default_rng(0)
t = np.arange(0.01, 1.0, 0.02 if QUICK else 0.01)
log = {"time_s": t,
       "torso_height_m": np.interp(t, run.time_s, run.states[:, 0]) + rng.normal(0, 5e-4, t.size),
       "stroke_m": np.interp(t, run.time_s, run.states[:, 1]) + rng.normal(0, 5e-4, t.size)}
folder = Path(tempfile.mkdtemp())
(folder / "log.csv").write_text(
    ",".join(log) + "\n" + "\n".join(",".join(f"{v:.6g}" for v in row)
                                     for row in zip(*log.values())) + "\n")
print((folder / "log.csv").read_text()[:200])

# %% [markdown]
# The problem: which fields, within which bounds, from which start; which data, with which
# noise. In a file it is the same, as YAML (`problems/calibrate_hardware.yaml` is one).

# %%
problem = CalibrationProblem(
    name="friction from a recorded run",
    fields=(FittedField("friction.stroke_sliding_N", 0.0, 2.0, start=0.5),
            FittedField("friction.rail_sliding_N", 0.0, 2.0, start=0.5)),
    data=(Dataset("trajectory", "log.csv", Noise(torso_height_m=5e-4, stroke_m=5e-4)),))
fit = calibrate(problem, load_model(), problem_path=folder / "problem.yaml")
print(fit.report())

# %% [markdown]
# Both values come back inside their 95 % intervals. The fitted model follows the record:

# %%
fit.to_pandas("estimates")

# %%
table = fit.to_pandas("residuals")
fig, axes = plt.subplots(1, 2, figsize=(11, 3.2), layout="constrained")
for ax, quantity in zip(axes, ("torso_height_m", "stroke_m")):
    rows = table[table.quantity == quantity]
    ax.plot(rows.x, 1000 * rows.measured, ".", ms=3, color="0.4", label="recorded")
    ax.plot(rows.x, 1000 * rows.fitted, lw=1, label="fitted model")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(quantity.replace("_m", " [mm]").replace("_", " "))
axes[0].legend()
plt.show()

# %% [markdown]
# ## 2. The hardware model against the default
#
# `models/leap_hardware.yaml` came from `leap-opt calibrate` with the shipped
# `problems/calibrate_hardware.yaml` (about a minute on the compiled engine). Its file says
# where it came from; what differs from Table I is the friction and the force-stroke curve:

# %%
hardware = load_model(ROOT / "models" / "leap_hardware.yaml")
print("\n".join(line for line in (ROOT / "models" / "leap_hardware.yaml").read_text()
                .splitlines() if line.startswith("#")))
default = load_model()
print("friction:", hardware.friction)
print("force-stroke curve:", np.round(hardware.coil.force_constant_profile, 3))
print("  default (assumed):", default.coil.force_constant_profile)

# %% [markdown]
# Steady heights over the spring at 10 % damping, from periodic orbits:

# %%
springs = np.linspace(450, 900, 10 if QUICK else 37)


def heights(model):
    found, start = [], None
    for k in springs:
        orbit = periodic_orbit(with_fields(model, {"spring.stiffness_N_m": float(k)}),
                               start=start)
        start = orbit.start if orbit.stable else None
        found.append(orbit.apex_height_m)
    return np.array(found)


curves = {"default (Table I)": heights(default), "hardware (fitted)": heights(hardware)}
fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
for label, h in curves.items():
    ax.plot(springs, 1000 * h, ".-", label=label)
ax.errorbar([600], [35], xerr=[25], yerr=[2], fmt="o", color="k", capsize=3,
            label="paper's hardware (Sec. IV-C, V)")
ax.set_xlabel("spring stiffness [N/m]")
ax.set_ylabel("steady hop height (foot clearance) [mm]")
ax.legend()
plt.show()
for label, h in curves.items():
    print(f"{label}: best of the grid {springs[h.argmax()]:.0f} N/m, {1000 * h.max():.1f} mm")

# %% [markdown]
# ## 3. What the fitted friction costs
#
# The hardware model with and without its friction, at the spring it hops best on:

# %%
spring = {"spring.stiffness_N_m": 624.0}
with_friction = with_fields(hardware, spring)
frictionless = with_fields(hardware, {**spring, "friction.stroke_breakaway_N": 0.0,
                                      "friction.stroke_sliding_N": 0.0,
                                      "friction.rail_sliding_N": 0.0})
for label, model in (("with friction", with_friction), ("without", frictionless)):
    r = simulate(model, duration=4.0 if QUICK else 10.0)
    e = r.energy
    print(f"{label:>13}: steady {1000 * r.steady_state_height_m:.1f} mm, "
          f"{r.steady_energy_per_hop_J:.2f} J per hop; friction takes "
          f"{e.friction_loss_J:.2f} J of {e.electrical_in_J:.1f} J drawn "
          f"({100 * e.friction_loss_J / e.electrical_in_J:.1f} %)")

# %% [markdown]
# The bearings' 0.35 N costs a millimetre or two of hop and about 1 % of the energy drawn:
# little against the coil's copper loss, which takes most of it. Design on the fitted
# model with `leap-opt codesign --model models/leap_hardware.yaml`.
