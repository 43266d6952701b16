# Tuned gains of controller.kind dobc: hil tune (hil/sweep/tune.py).
# Written by: hil tune dobc --budget 200 --seed 1
# Budget: the defaults and 200 points (seed 1; half global, half around the best of those), each on paper_sim1 and paper_sim2,
# nominal plant. Objective (lower is better; every target met scores <= 6):
#   sim1 max|e| [15,30)/1.0 deg + sim1 max|e| [50,60)/0.5 deg + sim2 RMSE [20,60)/(1.0 yaw, 1.5 pitch) deg,
#   summed over yaw and pitch; a failed run scores infinity, and so does a command over the actuator budget
#   (total variation <= 2x, saturation <= +5 points of the paper's law at its gains, per rotor and scenario).
# Score of the defaults: 0.8323; of these gains: 0.4664 (point 132).
controller:
  kind: dobc
  A1: [2.168, 1.914]
  A2: [1.756, 1.369]
  A3: [25.4, 8.501]
  Lambda2: [1.691, 0.7693]
  mu: [2.769, 23.66]
  gamma: 25.61
