# Spring co-design for the paper's bang-bang law: the stiffness that maximises the steady hop
# height, for 0, 5 and 10 % of critical damping (b = ratio * 2 sqrt(k m1)).
name: spring co-design
model: ../models/leap_table1.yaml
controller: bang-bang
objective: height            # or: energy (least electrical energy per hop) with required_height_m
design:
  - {path: spring.stiffness_N_m, min: 200, max: 3000, tolerance: 1.0}
damping_ratios: [0.0, 0.05, 0.10]
bracket_points: 15           # coarse bracket over the bounds before the local search
