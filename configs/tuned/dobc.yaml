# Tuned gains of controller.kind dobc: hil tune (hil/sweep/tune.py).
# Written by: hil tune dobc --budget 200 --seed 1
# Budget: the defaults and 200 points (seed 1; half global, half around the best of those), each on paper_sim1 and paper_sim2,
# nominal plant. Objective (lower is better; every target met scores <= 6):
#   sim1 max|e| [15,30)/1.0 deg + sim1 max|e| [50,60)/0.5 deg + sim2 RMSE [20,60)/(1.0 yaw, 1.5 pitch) deg,
#   summed over yaw and pitch; a failed run scores infinity.
# Score of the defaults: 0.8323; of these gains: 0.3427 (point 132).
controller:
  kind: dobc
  A1: [1.445, 1.223]
  A2: [1.533, 15]
  A3: [6.624, 29.11]
  Lambda2: [3.694, 3.146]
  mu: [1, 3.371]
  gamma: 39.38
