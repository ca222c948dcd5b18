# The series-elastic voice-coil hopper (models/series_elastic.py): LEAP's Table I coil, supply,
# stroke, masses and ground, with the spring in series below the coil's moving part (the
# slider) instead of in parallel with the coil. SI units, unit-suffixed names.
hopper: series_elastic:SERIES_ELASTIC
name: series-elastic hopper
torso_mass_kg: 1.145
foot_mass_kg: 0.313
# ASSUMPTION: the coil's moving part. A moving-coil voice coil of this size (about 5 N/A,
# 10 ohm, 64 mm stroke) winds some 50-100 g of copper on its bobbin; with the bobbin and the
# spring's seat, 0.1 kg, a third of the LEAP foot (which carried the coil).
slider_mass_kg: 0.1
gravity_m_s2: 9.81
spring:                       # the series spring, between slider and foot
  stiffness_N_m: 771
  damping_ratio: 0.10         # b = ratio * 2 sqrt(k m1), as LEAP's
  # the model's spring is linear with no solid length: 0.12 m leaves room for the 72 mm that
  # the first landing from 0.1 m compresses it (40 mm a steady hop; a spring below some
  # 400 N/m would close in that landing, which the model does not stop)
  rest_length_m: 0.12
coil:
  resistance_ohm: 10.0
  inductance_H: 0.0032
  force_constant_N_A: 5.0
  force_constant_profile: [0.85, 0.92, 0.97, 0.99, 1.0, 1.0, 0.99, 0.97, 0.92, 0.85]
  back_emf_V_s_m: null        # null: Kb = Kf at the current stroke
  max_voltage_V: 22.2
stroke: {min_m: 0.0, max_m: 0.0635}
ground: {stiffness_N_m: 14300.0, max_relaxation_speed_m_s: 0.01}
controller: {flight_threshold_m: 0.0585}
# the slider at the extended stop, the foot hanging at rest about 0.1 m above the ground
# (0.2875 - 0.0635 stroke - 0.12 rest length - 4 mm sag under the foot's weight)
initial: {torso_height_m: 0.2875, stroke_m: 0.0635}
min_hop_clearance_m: 0.00025
