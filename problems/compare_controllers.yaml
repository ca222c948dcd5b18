# Every controller on the same hopper (leap-opt compare-controllers): designed on the nominal
# model, then run on it, on models with m1, b and Kf each off by `mismatch`, and after a drop.
name: controller comparison
model: ../models/leap_table1.yaml
controllers: [bang-bang, sampled-bang-bang, servo-bang-bang, apex-regulator,
              sampled-apex-regulator, optimal-replay, sampled-optimal-replay, optimal-tracking,
              sampled-optimal-tracking]
duration_s: 5.0            # every run; steady values over its second half
sample_rate_hz: 1000       # the sampled loops (the paper's hardware ran at 1 kHz)
# the sampled loops' sensors: the paper's stroke encoder (4724 counts/m, x4 with quadrature),
# its rail encoder on the torso's height (788 counts/m, x4; read by the sampled apex regulator,
# the sampled optimal replay and the sampled optimal tracker)
# and a current sensor with Gaussian noise (standard deviation) and bias
sensors: {encoder: true, quadrature: true, rail_encoder: true, current_noise_A: 0.01,
          current_bias_A: 0.0, seed: 0}
sample_phases: 8           # the sampled loops' nominal run at 8 sample phases: means and range
requested_height_m: null   # the apex regulator's height; null: 90 % of the bang-bang orbit's
optimal_problem: optimal_hop.yaml   # relative to this file; its objective is set to height
mismatch: 0.2              # m1, b and Kf each -20 % and +20 %
drop_factor: 2.0           # the disturbance: a drop from twice the steady height
recovery_tolerance: 0.05   # recovered: every later apex within 5 % of the steady height
# how every run integrates (the designs' orbits take its engine, with their own tolerances);
# rtol and atol left out: each controller's own, 1e-4 and 1e-5 (sampled-bang-bang and the
# open-loop optimal-replay: 1e-6 and 1e-8, see benchmarks/bench_accuracy.py)
integrator: {engine: auto, method: cvodes}
