# Paper simulation 2 (Figs. 3-4): track yaw 0.5 sin(2 pi t / 20) rad and
# pitch 0.15 sin(2 pi t / 20) rad, from the beam level and at rest.
plant:
  preset: feedback-33-220
scenario:
  name: paper_sim2
  description: "Paper sim. 2: sinusoid tracking, yaw 0.5 rad and pitch 0.15 rad, period 20 s"
  duration_s: 60
  rate_hz: 1000
  seed: 2
  initial: {yaw_deg: 0, pitch_deg: 0}
  reference:
    kind: sinusoid
    yaw: {amplitude_rad: 0.5, period_s: 20}
    pitch: {amplitude_rad: 0.15, period_s: 20}
