# LEAP hopper, Table I of the paper (SI units, unit-suffixed names).
#
# ASSUMPTION: the force-stroke curve Kf(q2) of Fig. 2-B is not tabulated in the paper. Voice
# coil force-stroke curves are bell shaped (flat in the middle, lower at both ends), and the paper
# servoes to mid-stroke "where we assume the force constant is maximal". The profile below is
# such a bell: 1.0 at mid-stroke, falling to 0.85 at both ends. It is a stand-in, not a
# measurement; models/leap_table1_constant_kf.yaml keeps Kf constant for comparison.
name: LEAP hopper, Table I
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
  force_constant_profile: [0.85, 0.92, 0.97, 0.99, 1.0, 1.0, 0.99, 0.97, 0.92, 0.85]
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
