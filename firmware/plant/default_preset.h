/* The built-in preset of the C plant: trms_plant_load(p, NULL) loads it.
 * Generated; do not edit. Regenerate it with (from the project's root)
 *     hil export-plant configs/paper_sim1.yaml --format c -o firmware/plant/default_preset.h --force
 * tests/test_firmware_plant.py fails when this file differs from that output. */
#ifndef TRMS_PLANT_DEFAULT_PRESET_H
#define TRMS_PLANT_DEFAULT_PRESET_H

#include "trms_plant.h"

static const trms_plant_params trms_plant_default_preset = {
    .sample_time_s = 0.001,
    .rk4_substeps = 1,
    .l_m = 0.24,
    .l_t = 0.25,
    .l_b = 0.26,
    .l_cb = 0.26,
    .r_ms = 0.155,
    .r_ts = 0.1,
    .m_mr = 0.228,
    .m_m = 0.0145,
    .m_tr = 0.206,
    .m_t = 0.0155,
    .m_cb = 0.068,
    .m_b = 0.022,
    .m_ms = 0.225,
    .m_ts = 0.165,
    .f_v = 0.00545371,
    .f_h = 0.0095,
    .g = 9.81,
    .input_limit_v = 2.5,
    .yaw_inertia_scale = 1.0,
    .pitch_inertia_scale = 1.0,
    .centrifugal_term = TRMS_CENTRIFUGAL_PAPER,
    .tail.kind = TRMS_ROTOR_SPLIT_QUADRATIC,
    .tail.full_scale_v = 2.5,
    .tail.a = 0.4,
    .tail.b_pos = -0.168,
    .tail.b_neg = 0.585,
    .tail.n_coeffs = 0,
    .tail.thrust_scale = 1.0,
    .tail.speed_full_scale_rad_s = 427.0,
    .tail.time_constant_s = 0.3842,
    .tail.inertia_kg_m2 = 1.6543e-05,
    .main.kind = TRMS_ROTOR_SPLIT_QUADRATIC,
    .main.full_scale_v = 2.5,
    .main.a = 0.73,
    .main.b_pos = 0.096,
    .main.b_neg = -0.204,
    .main.n_coeffs = 0,
    .main.thrust_scale = 1.0,
    .main.speed_full_scale_rad_s = 282.0,
    .main.time_constant_s = 1.432,
    .main.inertia_kg_m2 = 2.65e-05,
    .x0 = {1.0471975511965976, -0.5235987755982988, 0.0, 0.0, 0.0, 0.0},
    .counts_per_rev = {4096, 4096},
    .rad_s_per_count = {0.1, 0.1},
    .enc_sign = {1, 1},
    .tacho_sign = {1, 1},
    .out_sign = {1, 1},
    .zero_counts = {0, 0},
    .zero_angle_rad = {0.0, 0.0},
    .tacho_noise_rad_s = 2.0,
    .seed = UINT64_C(1),
    .n_events = 1,
    .events = {
        {.kind = TRMS_EVENT_LOSS_OF_EFFECTIVENESS, .channel = TRMS_MAIN, .from_s = 30.0, .value = 0.15}
    },
};

#endif /* TRMS_PLANT_DEFAULT_PRESET_H */
