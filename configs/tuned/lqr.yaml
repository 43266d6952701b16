# Tuned gains of controller.kind lqr: hil tune (hil/sweep/tune.py).
# Written by: hil tune lqr --budget 200 --seed 1
# Budget: the defaults and 200 points (seed 1; half global, half around the best of those), each on paper_sim1 and paper_sim2,
# nominal plant. Objective (lower is better; every target met scores <= 6):
#   sim1 max|e| [15,30)/1.0 deg + sim1 max|e| [50,60)/0.5 deg + sim2 RMSE [20,60)/(1.0 yaw, 1.5 pitch) deg,
#   summed over yaw and pitch; a failed run scores infinity, and so does a command over the actuator budget
#   (total variation <= 2x, saturation <= +5 points of the paper's law at its gains, per rotor and scenario).
# Score of the defaults: 3.774; of these gains: 0.393 (point 142).
controller:
  kind: lqr
  lqr:
    q_angle: [9.113, 7.396]
    q_rate: [0.3016, 27]
    q_rotor: [0.000155, 2.277]
    q_integral: [1317, 72.62]
    r: [0.8934, 0.045]
