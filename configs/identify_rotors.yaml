# Identification experiment 3 of 3 (issue 16, hil identify): fast steps on both axes.
# What it identifies: the rotors' lags and speed maps (tail/main.time_constant_s,
# tail/main.speed_full_scale_rad_s: the tachos against the applied input, which changes
# every 5 s by different amounts, up to the input limits both ways), the tail map over its
# whole range (tail.a, tail.b_pos, tail.b_neg: yaw steps both ways of 15 to 40 deg drive the
# tail voltage to either limit), and the step responses of both axes (f_h, f_v,
# yaw_inertia_scale, pitch_inertia_scale).
# Rig time: 60 s (eleven set-points, 5-6 s each).
# Safety: starts from the beam hanging at rest; the reference stays within ±25 deg of yaw
# (one step to -35) and [-35, -12] deg of pitch, far inside the soft limits (limits.yaw_deg
# [-170, 170], limits.pitch_deg [-70, 70]); the yaw steps are at most 40 deg, because the
# yaw rate of larger ones pulls the pitch down through the centrifugal coupling (an 80 deg
# step dipped it 30 deg). Simulated (hil simulate) on the nominal plant, on the mismatched
# tail map and on the first 30 plants of configs/robustness/plants_30.yaml, |yaw| stayed
# under 48 deg and the pitch within [-41, -11] deg, and no run aborted.
plant:
  preset: feedback-33-220
scenario:
  name: identify_rotors
  description: "Identification: yaw steps both ways and pitch steps every 5 s (rotor lags)"
  duration_s: 60
  rate_hz: 1000
  seed: 18
  initial: {yaw_deg: 0, pitch_deg: -37.5}
  reference:
    kind: steps
    points:   # [t_s, yaw_deg, pitch_deg]
      - [0, 0, -25]
      - [6, 25, -25]
      - [11, -15, -25]
      - [16, 0, -12]
      - [21, 20, -30]
      - [26, -15, -15]
      - [31, 25, -28]
      - [36, -10, -18]
      - [41, -35, -35]
      - [46, 0, -20]
      - [51, 0, -25]
