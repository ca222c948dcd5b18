# LEAP hopper, Table I of the paper, with a constant force constant (SI units).
#
# Kf(q2) is constant (all profile values 1); models/leap_table1.yaml has the bell-shaped
# profile assumed as the default.
name: LEAP hopper, Table I, constant Kf
torso_mass_kg: 1.145
foot_mass_kg: 0.313
gravity_m_s2: 9.81
spring:
  stiffness_N_m: 771          # a spring the paper hopped with (Fig. 7)
  damping_ratio: 0.10         # b = ratio * 2 sqrt(k m1); or damping_N_s_m (exactly one of the two)
  rest_length_m: 0.0635
coil:
  resistance_ohm: 10.0
  inductance_H: 0.0032
  force_constant_N_A: 5.0     # nominal (mid-stroke) value
  # relative to nominal, at 10 equally spaced strokes from stroke.min_m to stroke.max_m;
  # piecewise linear between the nodes, clamped outside the stroke
  force_constant_profile: [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]
  back_emf_V_s_m: null        # null: equal to the force constant at the current stroke (Kb = Kf)
  max_voltage_V: 22.2
stroke: {min_m: 0.0, max_m: 0.0635}
ground: {stiffness_N_m: 14300.0, max_relaxation_speed_m_s: 0.01}
controller: {flight_threshold_m: 0.0585}
initial: {torso_height_m: 0.1635, stroke_m: 0.0635}   # foot 0.1 m above the ground, at rest
# a lift-off whose foot apex clears the ground by less than this is a ground bounce, not a hop:
# counted apart, and no steady height averages it (under one count of the paper's rail encoder,
# 788 counts/m read in quadrature: 0.32 mm)
min_hop_clearance_m: 0.00025
