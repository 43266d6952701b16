# Identification experiment 2 of 3 (issue 16, hil identify): the yaw and pitch chirps.
# What it identifies: the yaw dynamics (f_h, yaw_inertia_scale) and the tail rotor's thrust
# map (tail.a, tail.b_pos, tail.b_neg: the yaw chirp drives the tail voltage positive and
# negative, from slow sweeps to the yaw loop's bandwidth), with the tail's lag and speed map
# (tail.time_constant_s, tail.speed_full_scale_rad_s: the tail tacho against the applied
# voltage, changing continuously at every frequency of the sweep); then the pitch dynamics
# (f_v, pitch_inertia_scale) and the main rotor's lag (main.time_constant_s) from a pitch
# chirp around a held -20 deg. Chirps: the frequency runs linearly f0 -> f1 over the window;
# each window ends back at its offset (duration_s (f0_hz + f1_hz) is a whole number).
# Rig time: 100 s (yaw chirp 5-55 s, ±30 deg, 0.02 -> 0.18 Hz, pitch held at -20 deg; pitch
# chirp 58-98 s, -20 ± 8 deg, 0.025 -> 0.225 Hz, yaw held at 0).
# Safety: starts from the beam hanging at rest; the reference stays within ±30 deg of yaw and
# [-28, -12] deg of pitch, far inside the soft limits (limits.yaw_deg [-170, 170],
# limits.pitch_deg [-70, 70]). Simulated (hil simulate) on the nominal plant, on the
# mismatched tail map and on the first 30 plants of configs/robustness/plants_30.yaml, |yaw|
# stayed under 57 deg and the pitch within [-37.5, -11] deg, and no run aborted.
plant:
  preset: feedback-33-220
scenario:
  name: identify_yaw
  description: "Identification: yaw chirp ±30 deg 0.02-0.18 Hz at pitch -20, then pitch chirp"
  duration_s: 100
  rate_hz: 1000
  seed: 17
  initial: {yaw_deg: 0, pitch_deg: -37.5}
  reference:
    kind: chirp
    yaw: {amplitude_deg: 30, offset_deg: 0, f0_hz: 0.02, f1_hz: 0.18, start_s: 5,
          duration_s: 50}
    pitch: {amplitude_deg: 8, offset_deg: -20, f0_hz: 0.025, f1_hz: 0.225, start_s: 58,
            duration_s: 40}
