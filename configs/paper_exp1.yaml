# Paper experiment 1 (Fig. 6), for the rig: from the rest position (beam hanging at about
# -37.5 deg), regulate to 0/0; at t = 30 s a constant load on the pitch axis (the paper hangs
# a weight on the beam; here a torque of -0.015 N m, which takes 0.06 N more main thrust).
plant:
  preset: feedback-33-220
scenario:
  name: paper_exp1
  description: "Paper exp. 1: regulation from rest, constant pitch load at 30 s"
  duration_s: 60
  rate_hz: 1000
  seed: 3
  initial: {yaw_deg: 0, pitch_deg: -37.5}
  reference: {kind: constant, yaw_deg: 0, pitch_deg: 0}
  disturbances:
    - {kind: external_torque, axis: pitch, from_s: 30, torque_nm: -0.015}
