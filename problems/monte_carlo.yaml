# How sure is the co-designed spring? The 10 % damping optimum of problems/codesign.yaml
# (681 N/m) with the masses and the force constant known to 10 % and the ground's stiffness to
# a factor of about 1.35: the distribution of the steady hop, and the probability of hopping
# at least 35 mm (leap-opt sweep --problem problems/monte_carlo.yaml).
name: co-designed spring, uncertain hopper
model: ../models/leap_table1.yaml
model_overrides: [spring.stiffness_N_m=681]   # problems/codesign.yaml's 10 % damping optimum
samples:
  count: 400
  seed: 2026
  design: latin-hypercube    # or random
  fields:
    - {path: torso_mass_kg, distribution: normal, relative_std: 0.10}
    - {path: foot_mass_kg, distribution: normal, relative_std: 0.10}
    - {path: coil.force_constant_N_A, distribution: normal, relative_std: 0.10}
    - {path: ground.stiffness_N_m, distribution: lognormal, sigma: 0.3}
required_height_m: 0.035
method: orbit               # the steady hop as a periodic orbit (a simulation where none is stable)
duration_s: 10.0
