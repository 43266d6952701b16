# Paper simulation 1 (Fig. 2): regulate yaw and pitch to 0 from 60 deg / -30 deg; at t = 30 s
# the main rotor loses part of its thrust.
# The paper's 50 % loss cannot be compensated by any controller on the real rig (holding the
# beam level takes 78 % of the main rotor's thrust; trms_model.md §4): on the realistic
# default plant this scenario uses 15 %. paper_sim1_loe50.yaml reproduces the 50 % case on the
# explicitly unrealistic paper-authority preset.
plant:
  preset: feedback-33-220
scenario:
  name: paper_sim1
  description: "Paper sim. 1: regulation from 60/-30 deg, 15 % main-rotor LoE at 30 s"
  duration_s: 60
  rate_hz: 1000
  seed: 1
  initial: {yaw_deg: 60, pitch_deg: -30}
  reference: {kind: constant, yaw_deg: 0, pitch_deg: 0}
  disturbances:
    - {kind: loss_of_effectiveness, rotor: main, from_s: 30, fraction: 0.15}
