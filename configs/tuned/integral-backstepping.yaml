# Tuned gains of controller.kind integral-backstepping: hil tune (hil/sweep/tune.py).
# Written by: hil tune integral-backstepping --budget 200 --seed 1
# Budget: the defaults and 200 points (seed 1; half global, half around the best of those), each on paper_sim1 and paper_sim2,
# nominal plant. Objective (lower is better; every target met scores <= 6):
#   sim1 max|e| [15,30)/1.0 deg + sim1 max|e| [50,60)/0.5 deg + sim2 RMSE [20,60)/(1.0 yaw, 1.5 pitch) deg,
#   summed over yaw and pitch; a failed run scores infinity.
# Score of the defaults: 1.268; of these gains: 0.4052 (point 160).
controller:
  kind: integral-backstepping
  A1: [3.75, 3.379]
  A2: [2.041, 6.028]
  A3: [10.15, 4.709]
  Lambda2: [3.798, 2.504]
  gamma: 39.9
