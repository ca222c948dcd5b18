# The hardware model: Table I with the bearings' friction of Table II, fitted to what the paper
# reports of its hardware's hops (problems/data/leap_paper_hardware.csv: the height peaks near
# 600 N/m at the paper's 10 % damping, and the best steady hop is 35 mm).
#
# Two reported numbers determine at most two fields. Fitted are the two the paper did not
# measure: the rail's sliding friction on the torso (the cause the paper names first, Sec. V)
# and the force-stroke curve (Fig. 2-B is not tabulated: fitted as its ratio at the stroke
# ends, a parabola from mid-stroke). Everything measured stays as Table I and Table II give it.
# The profile refits the curve with the rail's friction held at each value: the family of
# models the two numbers cannot tell apart.
name: hardware calibration
model: ../models/leap_table1.yaml
fitted_name: LEAP hopper, hardware (fitted)
fixed:
  - {path: friction.stroke_breakaway_N, value: 0.349,
     note: "Table II: mean breakaway force of the 20 trials, both directions"}
  - {path: friction.stroke_sliding_N, value: 0.349,
     note: "Table II measures no sliding force: taken equal to the breakaway (Coulomb)"}
fields:
  - {path: friction.rail_sliding_N, min: 0.0, max: 4.0, start: 1.0}
  - {path: coil.force_constant_profile, min: 0.2, max: 1.0, start: 0.85}
profile: {path: friction.rail_sliding_N, values: [0.0, 0.25, 0.5, 0.75, 1.0]}
data:
  - kind: peak
    file: data/leap_paper_hardware.csv
    # the paper's "approximately 600 N/m"; the height as read to the millimetre or two
    sd: {stiffness_N_m: 25.0, height_m: 0.002}
