# The paper's Fig. 4: average steady hop height vs spring stiffness for 0, 5 and 10 % of
# critical damping (b = ratio * 2 sqrt(k m1)), 10-s trials from the paper's initial state.
name: Fig. 4 stiffness sweep
model: ../models/leap_table1.yaml
stiffness_N_m: {start: 200, stop: 2000, points: 101}   # 18 N/m spacing
damping_ratios: [0.0, 0.05, 0.10]
duration_s: 10.0
integrator: cvodes
