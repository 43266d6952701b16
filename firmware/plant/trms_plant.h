/* The TRMS plant in C: a second, independent implementation of hil.plant (paper eq. 69),
 * with the rig's sensors (hil.sensors, hil.rig) and the scenario's disturbance schedule
 * (hil.disturbances), driven as hil.sim_device.TrmsPlantPort drives them: counts out, volts
 * in, one tick at a time.
 *
 * C99, double precision, no heap. The arithmetic follows the Python operation for operation
 * (same order of operations, the same libm functions), so on a host whose libm is the one
 * Python uses the trajectory and the counts are the same doubles and integers; the tacho
 * noise is Python's random.Random(seed).gauss (MT19937 and its Box-Muller pair), ported too.
 *
 * Parameters come from a config, never by hand: `hil export-plant CONFIG -o FILE` writes the
 * text file trms_plant_load reads; the built-in preset (default_preset.h) is the same export
 * of configs/paper_sim1.yaml as a C initializer.
 */
#ifndef TRMS_PLANT_H
#define TRMS_PLANT_H

#include <stddef.h>
#include <stdint.h>

#define TRMS_PLANT_FORMAT_VERSION 2  /* the `trms_plant N` line of a params file; 2: the
                                      * inertia scales (a version-1 file has none) */
#define TRMS_PLANT_MAX_COEFFS 16     /* polynomial thrust map coefficients per rotor */
#define TRMS_PLANT_MAX_EVENTS 32     /* disturbance events of a schedule */
#define TRMS_PLANT_ERROR_LEN 200

enum { TRMS_ROTOR_SPLIT_QUADRATIC = 0, TRMS_ROTOR_POLYNOMIAL = 1 };
enum { TRMS_CENTRIFUGAL_PAPER = 0, TRMS_CENTRIFUGAL_LAGRANGIAN = 1 };
enum { TRMS_EVENT_LOSS_OF_EFFECTIVENESS = 0, TRMS_EVENT_EXTERNAL_TORQUE = 1 };
enum { TRMS_TAIL = 0, TRMS_MAIN = 1 };  /* a rotor (loss of effectiveness) */
enum { TRMS_YAW = 0, TRMS_PITCH = 1 };  /* an axis (external torque) */

/* One rotor's maps (hil.plant.RotorMap): thrust F(s), s = u / full_scale_v, in N. */
typedef struct {
    int kind;                      /* TRMS_ROTOR_* */
    double full_scale_v;           /* V at s = 1 */
    double a, b_pos, b_neg;        /* split quadratic (N) */
    int n_coeffs;                  /* polynomial: coefficients, highest power first (N) */
    double coeffs[TRMS_PLANT_MAX_COEFFS];
    double thrust_scale;           /* multiplies the thrust map */
    double speed_full_scale_rad_s; /* rotor speed at s = 1 (rad/s) */
    double time_constant_s;        /* first-order lag of the motor voltage (s) */
    double inertia_kg_m2;          /* rotor inertia, for the reaction torque (kg m^2) */
} trms_rotor_params;

/* From from_s on: a rotor's thrust times (1 - value), or a torque of value N m on an axis. */
typedef struct {
    int kind;      /* TRMS_EVENT_* */
    int channel;   /* TRMS_TAIL / TRMS_MAIN, or TRMS_YAW / TRMS_PITCH */
    double from_s; /* switch-on time (s) */
    double value;  /* fraction of thrust lost, or torque (N m) */
} trms_event;

/* Everything one plant is made of; the keys of a params file are these member names. */
typedef struct {
    double sample_time_s;          /* one tick (s) */
    int rk4_substeps;              /* RK4 steps per tick */
    double l_m, l_t, l_b, l_cb, r_ms, r_ts;                  /* lengths (m) */
    double m_mr, m_m, m_tr, m_t, m_cb, m_b, m_ms, m_ts;     /* masses (kg) */
    double f_v, f_h;               /* friction (N m s/rad) */
    double g;                      /* gravity (m/s^2) */
    double input_limit_v;          /* the device clamps its outputs to +- this (V) */
    double yaw_inertia_scale;      /* multiplies D, E, F: the beam's yaw inertia relative to
                                    * what the masses and lengths give */
    double pitch_inertia_scale;    /* multiplies J_v, likewise; A, B, C stay the masses' */
    int centrifugal_term;          /* TRMS_CENTRIFUGAL_* */
    trms_rotor_params tail, main;
    double x0[6];                  /* initial state: yaw, pitch (rad), rates (rad/s), u (V) */
    int32_t counts_per_rev[2];     /* encoders (yaw, pitch) */
    double rad_s_per_count[2];     /* tachos (tail, main) */
    int enc_sign[2], tacho_sign[2], out_sign[2];  /* +1 or -1 */
    int32_t zero_counts[2];        /* what an encoder reads at zero_angle_rad */
    double zero_angle_rad[2];
    double tacho_noise_rad_s;      /* standard deviation; 0 draws nothing */
    uint64_t seed;                 /* of random.Random, the tacho noise */
    int n_events;                  /* the schedule, in the order of from_s */
    trms_event events[TRMS_PLANT_MAX_EVENTS];
} trms_plant_params;

/* Python's random.Random: MT19937 and gauss's spare normal. */
typedef struct {
    uint32_t mt[624];
    int index;
    int has_spare;
    double spare;
} trms_rng;

typedef struct trms_plant {
    trms_plant_params prm;
    /* What the device core reports and applies (PlantPort's attributes). */
    int32_t encoder_counts_per_rev; /* counts per revolution (yaw encoder's) */
    double tacho_rad_s_per_count;   /* rad/s per tacho count (tail tacho's) */
    double voltage_limit_v;         /* the device clamps its outputs to +- this (V) */
    /* Constants of eq. 69, bound once at load (hil.plant.make_rhs). */
    double A_B, K_cent, C, D, E, F, D_E2, J_v, rxn_h, rxn_v, Jmr_kv;
    double k_tail, k_main;             /* speed gains (rad/s per V) */
    double counts_per_rad[2], per_tacho[2];
    /* State. */
    double x[6];
    uint64_t tick;
    int has_reading;                /* the reading taken at the end of the last advance */
    int32_t reading[4];
    trms_rng rng;
    char error[TRMS_PLANT_ERROR_LEN]; /* why the last trms_plant_load failed */
} trms_plant;

/* Load a params file written by `hil export-plant` (NULL: the built-in default preset,
 * paper_sim1) and reset. Returns 0, or -1 with the reason (line, key, value, what was
 * expected) in p->error; p is then unusable until a load succeeds. */
int trms_plant_load(trms_plant *p, const char *params_path);

/* Power-on and ARM start: x = x0, tick 0, the noise sequence from its seed. */
void trms_plant_reset(trms_plant *p);

/* (enc_yaw, enc_pitch, tacho_tail, tacho_main) counts now: the reading taken at the end of
 * the last advance, once; otherwise a new reading (which draws noise). A count beyond what
 * int32 holds, or of a non-finite state, reads as INT32_MIN, which the device's range check
 * reports as SENSOR_RANGE (tachos are clamped to +-32767 first, as hil.sensors does). */
void trms_plant_read(trms_plant *p, int32_t counts[4]);

/* Integrate one tick with these voltages (V, as the device applies them; the rig's output
 * signs turn them into the rotors') held, then take the sensor reading at its end. */
void trms_plant_advance(trms_plant *p, double u_tail_v, double u_main_v);

#endif /* TRMS_PLANT_H */
