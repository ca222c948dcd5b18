# A 2-D design map: the steady hop over spring stiffness and supply voltage at 10 % damping
# (leap-opt sweep --problem problems/stiffness_voltage.yaml). The best spring for each supply
# voltage is the ridge of the map.
name: stiffness x supply voltage
model: ../models/leap_table1.yaml
axes:
  - {path: spring.stiffness_N_m, start: 300, stop: 1500, points: 41}
  - {path: coil.max_voltage_V, start: 12, stop: 30, points: 19}
duration_s: 10.0
method: simulate           # or orbit
integrator: {method: cvodes}
