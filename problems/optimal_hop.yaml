# The optimal voltage profile of one steady hop (leap-opt optimize).
# Model: the shipped Table I model (k = 771 N/m at 10 % damping); --set changes it.
name: optimal steady hop
model: ../models/leap_table1.yaml
# height: maximise the apex foot clearance; energy / copper_loss: least energy per hop at
# required_height_m or more (default: the bang-bang orbit's height)
objective: height
# shooting intervals per phase (one voltage each); flight_down counts only with flight actuation
intervals: {flight_down: 20, stance: 140, flight_up: 7}
# false: voltage only while the foot is on the ground, like the bang-bang law
flight_actuation: false
integrator: rosenbrock   # or cvodes (adaptive, slower)
substeps: 4              # Rosenbrock steps per interval
limits: {}               # peak_current_A, rms_current_A, slew_rate_V_s
replay_hops: 10
