# Fitted by leap-opt calibrate (hardware calibration) on 2026-12-16, from models/leap_table1.yaml
# with leap_paper_hardware.csv: friction.rail_sliding_N = 0.0026585 +- 1,
#   coil.force_constant_profile = 0.514018 +- 0.69
# status: ok: converged (step below xtol) after 19 evaluations
# fixed before the fit: friction.stroke_breakaway_N = 0.349 (Table II: mean breakaway force of the
#   20 trials, both directions), friction.stroke_sliding_N = 0.349 (Table II measures no sliding
#   force: taken equal to the breakaway (Coulomb))
name: LEAP hopper, hardware (fitted)
torso_mass_kg: 1.145
foot_mass_kg: 0.313
gravity_m_s2: 9.81
spring:
  stiffness_N_m: 771.0
  rest_length_m: 0.0635
  damping_ratio: 0.1
  damping_N_s_m: null
coil:
  resistance_ohm: 10.0
  inductance_H: 0.0032
  force_constant_N_A: 5.0
  force_constant_profile:
  - 0.5140178266698572
  - 0.7060107840348518
  - 0.8500055020585979
  - 0.9460019807410952
  - 0.9940002200823439
  - 0.9940002200823439
  - 0.9460019807410953
  - 0.850005502058598
  - 0.706010784034852
  - 0.5140178266698572
  max_voltage_V: 22.2
  back_emf_V_s_m: null
stroke:
  min_m: 0.0
  max_m: 0.0635
ground:
  stiffness_N_m: 14300.0
  max_relaxation_speed_m_s: 0.01
controller:
  flight_threshold_m: 0.0585
initial:
  torso_height_m: 0.1635
  stroke_m: 0.0635
friction:
  stroke_breakaway_N: 0.349
  stroke_sliding_N: 0.349
  rail_sliding_N: 0.002658501189711206
  rail_viscous_N_s_m: 0.0
  stribeck_speed_m_s: 0.001
  slip_speed_m_s: 1.0e-05
