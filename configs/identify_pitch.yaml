# Identification experiment 1 of 3 (issue 16, hil identify): the pitch staircase.
# What it identifies: the main rotor's thrust map (main.a and main.b_pos from the holds above
# the rest pitch, where the main voltage is positive; main.b_neg from the three holds below it,
# -43/-49/-55 deg, where holding the beam takes NEGATIVE main voltage), the counterweight
# m_cb (the rest/hover balance: the voltage that holds each pitch against gravity crosses 0 at
# the rest pitch, about -37.5 deg on the preset), and from the ten step responses the pitch
# dynamics (f_v, pitch_inertia_scale) and the main rotor's lag and speed map
# (main.time_constant_s, main.speed_full_scale_rad_s: the main tacho against the applied
# voltage at ten different levels). The yaw is held at 0 throughout.
# Rig time: 110 s (ten holds of 11 s: each settles in about 5 s and then holds still).
# Safety: starts from the beam hanging at rest; every hold lies between -55 and -6 deg,
# inside the soft limits (limits.pitch_deg [-70, 70], limits.yaw_deg [-170, 170]) by 15 deg.
# Simulated (hil simulate) on the nominal plant, on the mismatched tail map and on the first
# 30 plants of configs/robustness/plants_30.yaml (all feasible for it), the pitch stayed
# within [-55.2, -5.8] deg and |yaw| under 1.2 deg, and no run aborted.
plant:
  preset: feedback-33-220
scenario:
  name: identify_pitch
  description: "Identification: pitch staircase -30 .. -6 .. -55 deg (below rest), yaw held"
  duration_s: 110
  rate_hz: 1000
  seed: 16
  initial: {yaw_deg: 0, pitch_deg: -37.5}
  reference:
    kind: steps
    points:   # [t_s, yaw_deg, pitch_deg]
      - [0, 0, -30]
      - [11, 0, -20]
      - [22, 0, -12]
      - [33, 0, -6]
      - [44, 0, -16]
      - [55, 0, -25]
      - [66, 0, -35]
      - [77, 0, -43]
      - [88, 0, -49]
      - [99, 0, -55]
