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
# # Controllers: a current servo, a sampled loop, and which law to choose
#
# The paper's Sec. V proposes a linear current controller for the coil, with the electrical
# and mechanical equations as the plant and stiction fed forward, run at 1 kHz on encoder and
# current-sensor measurements. This notebook
#
# 1. designs that current servo with python-control (zero-order-hold plant, `dlqr` with
#    integral action) and looks at its poles, frequency response and step responses;
# 2. runs the bang-bang law as a sampled loop through the paper's sensors, as voltages and as
#    force commands through the servo;
# 3. compares every controller leap-opt has on one hopper: the paper's law, its sampled and
#    servo-driven forms, the apex-height regulator (on the exact apex state, and on the board's
#    encoders at 1 kHz), and the optimal profile open loop and with time-varying LQR, on the
#    nominal model, with the model 20 % off, and after a drop.
#
# Set `LEAP_OPT_QUICK=1` to run a shortened comparison (shorter runs, two sample phases), as CI
# does.

# %%
import dataclasses
import os
import time

import control
# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np

import leap_opt
from leap_opt import load_model, simulate
from leap_opt.studies.comparison import compare_controllers, load_comparison_problem
from leap_opt.viz.plots import plot_comparison
from leap_opt.control.servo import SampledLoop, Sensors, design_current_servo

QUICK = os.environ.get("LEAP_OPT_QUICK", "") == "1"
NOTEBOOK_STARTED = time.perf_counter()
model = load_model()
print(f"leap-opt {leap_opt.__version__}; quick mode: {QUICK}; {model.name}, "
      f"k = {model.spring.stiffness_N_m:g} N/m")

# %% [markdown]
# ## 1. The current servo
#
# The coil is `L dI/dt = V - R I - Kb q2'`. Its time constant `L/R = 0.32 ms` is a third of
# the 1-ms sample, so the discretised plant's pole is `exp(-R T / L) = 0.044`: left alone, the
# current covers 96 % of a voltage step within one sample. A servo cannot be faster than one
# sample; what it adds is the integral action that removes the error a wrong resistance
# (the coil heats up) leaves in the feed-forward `V = R I_ref + Kb q2'`.

# %%
servo = design_current_servo(model, sample_rate_hz=1000.0)
report = servo.report()
print(f"gains K = {np.round(servo.gains, 3)} (on [current error, its sum])")
print(f"closed-loop poles |z| = {np.round(report['poles'], 4)}; coil pole "
      f"{report['coil_pole']:.4f}; bandwidth {report['bandwidth_hz']:.0f} Hz "
      f"(Nyquist {0.5 / servo.sample_time_s:.0f} Hz)")
print("samples to stay within 2 % of a 2.5-N step:", report["step_samples_within_2pct"])

# %%
fig, axes = plt.subplots(1, 3, figsize=(14, 4), layout="constrained")
theta = np.linspace(0, 2 * np.pi, 200)
axes[0].plot(np.cos(theta), np.sin(theta), color="0.6", lw=0.8)
poles = servo.closed_loop.poles()
axes[0].plot(poles.real, poles.imag, "x", ms=10, mew=2, label="closed loop")
axes[0].plot([servo.model_pole], [0], "o", mfc="none", label="coil (ZOH)")
axes[0].set_aspect("equal")
axes[0].set_title("poles (z-plane)")
axes[0].legend(loc="lower left")

omega = 2 * np.pi * np.logspace(0, np.log10(499), 300)
period, a = servo.sample_time_s, servo.model_pole
responses = {
    "plant, voltage to force": (control.ss(*servo.plant_matrices, period)[0, 0], "-"),
    "servo, force command to force": (control.ss([[a]], [[1 - a]], [[1.0]], [[0.0]], period),
                                      "--"),
}
for label, (system, style) in responses.items():
    gain = np.abs(system.frequency_response(omega).complex).ravel()
    axes[1].semilogx(omega / (2 * np.pi), 20 * np.log10(gain / gain[0]), style, label=label)
axes[1].axhline(-3, color="0.5", ls=":", label="-3 dB")
axes[1].set_ylim(-4, 0.5)
axes[1].set_xlabel("frequency [Hz] (up to Nyquist)")
axes[1].set_ylabel("gain relative to DC [dB]")
axes[1].set_title("frequency response (design resistance)")
axes[1].legend(fontsize=8, loc="lower left")

samples = np.arange(1, 31)
reference = 2.5 / servo.force_constant_N_A
for label, kwargs in [("design R", {}), ("R +20 %", {"resistance_ohm": 12.0}),
                      ("R -20 %", {"resistance_ohm": 8.0}),
                      ("unmeasured 1-V back-EMF", {"emf_error_V": 1.0})]:
    axes[2].step(samples, servo.step(reference, samples.size, **kwargs), where="post",
                 label=label)
axes[2].axhspan(2.5 * 0.98, 2.5 * 1.02, color="0.5", alpha=0.15, label="+-2 %")
axes[2].set_xlabel("sample (1 ms)")
axes[2].set_ylabel("coil force [N]")
axes[2].set_title("2.5-N force step")
axes[2].legend(fontsize=8)
plt.show()

# %% [markdown]
# The two frequency responses coincide: at the design resistance the loop follows a force
# command exactly as the coil follows a voltage (the feedback acts only on the difference from
# that reference model). Neither falls 3 dB below its DC gain before the Nyquist frequency, so
# the reported bandwidth is the Nyquist frequency, as fast as a 1-kHz loop can see.
#
# With the design resistance the step is within 2 % from the second sample and does not
# overshoot (the feedback acts on the difference from a reference model of the nominal coil);
# a 20 % resistance error or a back-EMF the loop does not know about is removed by the integral
# action within about 15 samples.
#
# ## 2. The bang-bang law as a sampled loop
#
# The sampled loop reads the stroke through the paper's encoder (4724 counts/m, four times
# that with quadrature; the rate is the difference of two readings) and the current through a
# noisy sensor, runs the law at every sample, and holds its output until the next. With
# perfect sensors at a high rate it is the continuous law.

# %%
duration = 2.0 if QUICK else 5.0
continuous = simulate(model, duration=duration)
runs = {
    "continuous": continuous,
    "10 kHz, perfect sensors": simulate(model, SampledLoop(model, 10_000.0, Sensors.perfect()),
                                        duration=duration),
    "1 kHz, encoder, voltages": simulate(model, SampledLoop(model), duration=duration),
    "1 kHz, encoder, no quadrature": simulate(
        model, SampledLoop(model, sensors=Sensors(quadrature=False)), duration=duration),
    "1 kHz, encoder + noisy current, servo": simulate(
        model, SampledLoop(model, sensors=Sensors(current_noise_A=0.01), servo=servo),
        duration=duration, output_interval_s=1e-4),
}
for name, result in runs.items():
    change = 100 * (result.steady_state_height_m / continuous.steady_state_height_m - 1)
    print(f"{name:40} steady height {1000 * result.steady_state_height_m:6.2f} mm "
          f"({change:+.2f} %)")

# %%
servo_run = runs["1 kHz, encoder + noisy current, servo"]
fig, ax = plt.subplots(figsize=(11, 3.5), layout="constrained")
t = servo_run.time_s
last = t >= t[-1] - 0.35
ax.plot(t[last], servo_run.signals["coil_force_N"][last], label="coil force")
sampled = SampledLoop(model, servo=servo)
commands = np.array([(time_s, sampled.force_command(branch))
                     for time_s, branch in servo_run.branches if time_s >= t[-1] - 0.35])
ax.step(commands[:, 0], commands[:, 1], where="post", lw=0.8, label="force command")
ax2 = ax.twinx()
ax2.plot(t[last], 1000 * servo_run.signals["foot_height_m"][last], color="C2", lw=0.8)
ax2.set_ylabel("foot height [mm]", color="C2")
ax.set_xlabel("time [s]")
ax.set_ylabel("force [N]")
ax.set_title("force-commanded bang-bang at 1 kHz: one hop")
ax.legend(loc="upper left", fontsize=8)
plt.show()

# %% [markdown]
# The law commands the coil's stall force, `Kf Vmax / R`, so the servo saturates for most of
# the stance: while the leg moves, the back-EMF needs more than the supply to keep the current.
# The force falls short of the command further where `Kf(q2)` falls off towards the stroke ends
# (the servo converts force to current with the nominal `Kf`). The servo-driven law still hops
# 1 to 2 % higher than the voltage law. Why? Where the law commands no force, the servo holds the
# current at zero by feeding the back-EMF forward, while the voltage law's 0 V lets the
# back-EMF drive a braking current through the coil. With perfect sensors, and with the
# stiction feed-forward switched off to see what it does:

# %%
flight_runs = {
    "voltages": SampledLoop(model, sensors=Sensors.perfect()),
    "servo": SampledLoop(model, sensors=Sensors.perfect(), servo=servo),
    "servo, no stiction feed-forward": SampledLoop(
        model, sensors=Sensors.perfect(),
        servo=design_current_servo(model, stiction_feedforward=False)),
}
for name, loop in flight_runs.items():
    result = simulate(model, loop, duration=duration, output_interval_s=1e-4)
    in_flight = result.signals["ground_contact"] < 0.5
    print(f"{name:32} steady height {1000 * result.steady_state_height_m:6.2f} mm, mean |I| in "
          f"flight {1000 * np.abs(result.states[in_flight, 4]).mean():5.1f} mA")

# %% [markdown]
# ## 3. Comparing the controllers
#
# `compare_controllers` (the `leap-opt compare-controllers` command) designs every controller
# on the nominal model and runs it on that model, on models with the torso mass `m1`, the
# damping `b` and the force constant `Kf` each 20 % lower and higher, and after a drop from
# twice its own steady height.

# %%
problem, problem_path = load_comparison_problem()
if QUICK:
    problem = dataclasses.replace(problem, duration_s=2.5, sample_phases=2)
started = time.perf_counter()
comparison = compare_controllers(problem, model, problem_path=problem_path, workers=2)
print(f"{len(comparison.rows)} controllers in {time.perf_counter() - started:.1f} s")
print(f"{'controller':24} {'height':>7} {'energy':>7} {'copper':>7} {'eff.':>6} {'rms I':>6} "
      f"{'recovery':>8}   height with the model mismatched [mm]")
print(f"{'':24} {'[mm]':>7} {'[J/hop]':>7} {'[J/hop]':>7} {'[%]':>6} {'[A]':>6} {'[hops]':>8}   "
      + " ".join(f"{case:>7}" for case in comparison.cases))
for row in comparison.rows:
    n = row.nominal
    if n is None:
        print(f"{row.name:24} {row.status}")
        continue
    print(f"{row.name:24} {1000 * n.height_m:7.2f} {n.energy_per_hop_J:7.2f} "
          f"{n.copper_loss_per_hop_J:7.2f} {100 * n.efficiency:6.1f} {n.rms_current_A:6.2f} "
          f"{str(row.recovery_hops):>8}   "
          + " ".join(f"{1000 * h:7.2f}" for h in row.robustness.values()))

# %%
rows = {row.name: row for row in comparison.rows}
for name in ("optimal-replay", "optimal-tracking"):
    row = rows[name]
    errors = [abs(h - row.nominal.height_m) for h in row.robustness.values()]
    print(f"{name:17} mean height error over the mismatches {1000 * np.mean(errors):.1f} mm "
          f"(largest {1000 * max(errors):.1f} mm)")

# %%
plot_comparison(comparison, "comparison.png")
image = plt.imread("comparison.png")
fig, ax = plt.subplots(figsize=(14, 9))
ax.imshow(image)
ax.axis("off")
plt.show()

# %% [markdown]
# What the comparison shows on this leg (771 N/m, 10 % damping; the README quotes the numbers):
#
# * **The optimal profile** hops highest, about 14 % above the bang-bang law, for about 4 %
#   more energy per hop. Open loop it is stable, but with the model mismatched it drifts far
#   from the nominal height (up with a stronger coil or less damping, down with a heavier
#   torso).
# * **Time-varying LQR tracking** of that profile, weighted on the apex height its lift-off
#   state predicts, keeps most mismatched heights closer to the nominal; where the supply
#   saturates (`Kf` -20 %) no feedback helps.
# * **The apex regulator** trades height for control: it holds its requested height (90 % of
#   the bang-bang orbit's) within 0.1 % against `m1`, `b` -20 % and `Kf` +20 %, and
#   saturates, like every law here, where the supply cannot reach it. After the drop it
#   undershoots: it is a linear design on the return map, made for small errors. On the
#   board's encoders at 1 kHz (`sampled-apex-regulator`: the apex found on the rail's counter)
#   it holds the same height, each hop within about a rail count (0.32 mm) of it.
# * **Sampling at 1 kHz** through the paper's encoder costs nothing measurable (1 % without
#   quadrature); driving the coil through the current servo raises the hop by 1 to 2 %.

# %%
print(f"notebook ran in {time.perf_counter() - NOTEBOOK_STARTED:.0f} s")
