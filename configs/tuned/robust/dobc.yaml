# Tuned gains of controller.kind dobc: hil tune (hil/sweep/tune.py).
# Written by: hil tune dobc --budget 100 --seed 1 --plants configs/robustness/tuning_tail.yaml --plants-n 20
# Budget: the defaults and 100 points (seed 1; half global, half around the best of those), each on paper_sim1 and paper_sim2,
# nominal plant. Objective (lower is better; every target met scores <= 6):
#   sim1 max|e| [15,30)/1.0 deg + sim1 max|e| [50,60)/0.5 deg + sim2 RMSE [20,60)/(1.0 yaw, 1.5 pitch) deg,
#   summed over yaw and pitch; a failed run scores infinity, and so does a command over the actuator budget
#   (total variation <= 2x, saturation <= +5 points of the paper's law at its gains, per rotor and scenario).
# Robust: every point also ran on the first 20 plants of configs/robustness/tuning_tail.yaml feasible for each scenario; the score adds each metric's 95th percentile over them over its target.
# Score of the defaults: 6.758; of these gains: 1.588 (point 57).
controller:
  kind: dobc
  A1: [0.6817, 0.8819]
  A2: [4.399, 10.29]
  A3: [5.028, 10.36]
  Lambda2: [1.71, 0.8694]
  mu: [1.991, 1.642]
  gamma: 35
