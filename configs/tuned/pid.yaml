# Tuned gains of controller.kind pid: hil tune (hil/sweep/tune.py).
# Written by: hil tune pid --budget 200 --seed 1
# Budget: the defaults and 200 points (seed 1; half global, half around the best of those), each on paper_sim1 and paper_sim2,
# nominal plant. Objective (lower is better; every target met scores <= 6):
#   sim1 max|e| [15,30)/1.0 deg + sim1 max|e| [50,60)/0.5 deg + sim2 RMSE [20,60)/(1.0 yaw, 1.5 pitch) deg,
#   summed over yaw and pitch; a failed run scores infinity, and so does a command over the actuator budget
#   (total variation <= 2x, saturation <= +5 points of the paper's law at its gains, per rotor and scenario).
# Score of the defaults: 11.99; of these gains: 2.775 (point 175).
controller:
  kind: pid
  pid:
    kp: [12.3, 0.07535]
    ki: [2.922, 3.318]
    kd: [13.2, 4.171]
    derivative_filter_s: [0.01367, 0.00977]
    tracking_s: [7.47, 2.784]
