# Paper experiment 2 (Figs. 7-8), for the rig: the sinusoid of simulation 2, from the rest
# position (beam hanging at about -37.5 deg).
plant:
  preset: feedback-33-220
scenario:
  name: paper_exp2
  description: "Paper exp. 2: sinusoid tracking of sim. 2, from rest"
  duration_s: 60
  rate_hz: 1000
  seed: 4
  initial: {yaw_deg: 0, pitch_deg: -37.5}
  reference:
    kind: sinusoid
    yaw: {amplitude_rad: 0.5, period_s: 20}
    pitch: {amplitude_rad: 0.15, period_s: 20}
