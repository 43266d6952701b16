# Tuned gains of controller.kind backstepping: hil tune (hil/sweep/tune.py).
# Written by: hil tune backstepping --budget 200 --seed 1
# Budget: the defaults and 200 points (seed 1; half global, half around the best of those), each on paper_sim1 and paper_sim2,
# nominal plant. Objective (lower is better; every target met scores <= 6):
#   sim1 max|e| [15,30)/1.0 deg + sim1 max|e| [50,60)/0.5 deg + sim2 RMSE [20,60)/(1.0 yaw, 1.5 pitch) deg,
#   summed over yaw and pitch; a failed run scores infinity.
# Score of the defaults: 6.023; of these gains: 1.302 (point 156).
controller:
  kind: backstepping
  A1: [2.33, 2.689]
  A2: [2.365, 15]
  A3: [12.19, 3]
  gamma: 29.59
