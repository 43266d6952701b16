# Paper simulation 1 as printed: 50 % loss of effectiveness of the main rotor at t = 30 s.
# Only recoverable on the paper-authority preset (main thrust x2), which is NOT the real rig.
plant:
  preset: paper-authority
scenario:
  name: paper_sim1_loe50
  description: "Paper sim. 1 as printed: 50 % main-rotor LoE at 30 s, on paper-authority (not the real rig)"
  duration_s: 60
  rate_hz: 1000
  seed: 1
  initial: {yaw_deg: 60, pitch_deg: -30}
  reference: {kind: constant, yaw_deg: 0, pitch_deg: 0}
  disturbances:
    - {kind: loss_of_effectiveness, rotor: main, from_s: 30, fraction: 0.5}
