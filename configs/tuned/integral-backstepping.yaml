# Tuned gains of controller.kind integral-backstepping: hil tune (hil/sweep/tune.py).
# Written by: hil tune integral-backstepping --budget 200 --seed 1
# Budget: the defaults and 200 points (seed 1; half global, half around the best of those), each on paper_sim1 and paper_sim2,
# nominal plant. Objective (lower is better; every target met scores <= 6):
#   sim1 max|e| [15,30)/1.0 deg + sim1 max|e| [50,60)/0.5 deg + sim2 RMSE [20,60)/(1.0 yaw, 1.5 pitch) deg,
#   summed over yaw and pitch; a failed run scores infinity, and so does a command over the actuator budget
#   (total variation <= 2x, saturation <= +5 points of the paper's law at its gains, per rotor and scenario).
# Score of the defaults: 1.268; of these gains: 0.4124 (point 119).
controller:
  kind: integral-backstepping
  A1: [3.198, 3.275]
  A2: [3.077, 5.132]
  A3: [20.51, 3]
  Lambda2: [3.046, 2.401]
  gamma: 25.17
