/* The TRMS plant in C (see trms_plant.h): the model of hil/plant.py, the sensors of
 * hil/sensors.py and hil/rig.py, the schedule of hil/disturbances.py, stepped as
 * hil/sim_device.py's TrmsPlantPort steps them.
 *
 * Every expression keeps the Python's order of operations: the same doubles come out only
 * if each sum and product is taken in the same order. The build (plant.mk) turns off FMA
 * contraction and GCC's rewriting of sin/cos pairs and pow(x, 2), which would change them.
 */
#include "trms_plant.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "default_preset.h"

#define PI 3.141592653589793 /* Python's math.pi */
#define TWO_PI (2.0 * PI)    /* hil.rig.TWO_PI and random.TWOPI */

/* --- Python's random.Random: MT19937 as CPython's _randommodule.c, and gauss ---------- */

#define MT_N 624
#define MT_M 397

static void mt_init_genrand(trms_rng *r, uint32_t s)
{
    int i;
    r->mt[0] = s;
    for (i = 1; i < MT_N; i++)
        r->mt[i] = 1812433253U * (r->mt[i - 1] ^ (r->mt[i - 1] >> 30)) + (uint32_t)i;
    r->index = MT_N;
}

static void mt_init_by_array(trms_rng *r, const uint32_t *key, int key_length)
{
    int i = 1, j = 0, k;
    uint32_t *mt = r->mt;
    mt_init_genrand(r, 19650218U);
    for (k = MT_N > key_length ? MT_N : key_length; k; k--) {
        mt[i] = (mt[i] ^ ((mt[i - 1] ^ (mt[i - 1] >> 30)) * 1664525U)) + key[j] + (uint32_t)j;
        i++;
        j++;
        if (i >= MT_N) {
            mt[0] = mt[MT_N - 1];
            i = 1;
        }
        if (j >= key_length)
            j = 0;
    }
    for (k = MT_N - 1; k; k--) {
        mt[i] = (mt[i] ^ ((mt[i - 1] ^ (mt[i - 1] >> 30)) * 1566083941U)) - (uint32_t)i;
        i++;
        if (i >= MT_N) {
            mt[0] = mt[MT_N - 1];
            i = 1;
        }
    }
    mt[0] = 0x80000000U;
}

/* random.Random(seed) for an int seed: its 32-bit words, least significant first. */
static void rng_seed(trms_rng *r, uint64_t seed)
{
    uint32_t key[2];
    key[0] = (uint32_t)(seed & 0xFFFFFFFFU);
    key[1] = (uint32_t)(seed >> 32);
    mt_init_by_array(r, key, key[1] != 0 ? 2 : 1);
    r->has_spare = 0;
    r->spare = 0.0;
}

static uint32_t mt_next(trms_rng *r)
{
    static const uint32_t mag01[2] = {0x0U, 0x9908b0dfU};
    uint32_t *mt = r->mt;
    uint32_t y;
    if (r->index >= MT_N) {
        int kk;
        for (kk = 0; kk < MT_N - MT_M; kk++) {
            y = (mt[kk] & 0x80000000U) | (mt[kk + 1] & 0x7fffffffU);
            mt[kk] = mt[kk + MT_M] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        for (; kk < MT_N - 1; kk++) {
            y = (mt[kk] & 0x80000000U) | (mt[kk + 1] & 0x7fffffffU);
            mt[kk] = mt[kk + (MT_M - MT_N)] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        y = (mt[MT_N - 1] & 0x80000000U) | (mt[0] & 0x7fffffffU);
        mt[MT_N - 1] = mt[MT_M - 1] ^ (y >> 1) ^ mag01[y & 0x1U];
        r->index = 0;
    }
    y = mt[r->index++];
    y ^= (y >> 11);
    y ^= (y << 7) & 0x9d2c5680U;
    y ^= (y << 15) & 0xefc60000U;
    y ^= (y >> 18);
    return y;
}

/* random.random(): 53 random bits in [0, 1). */
static double rng_random(trms_rng *r)
{
    uint32_t a = mt_next(r) >> 5;
    uint32_t b = mt_next(r) >> 6;
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0);
}

/* random.gauss(mu, sigma): Box-Muller, the pair's second value kept for the next call. */
static double rng_gauss(trms_rng *r, double mu, double sigma)
{
    double z;
    if (r->has_spare) {
        z = r->spare;
        r->has_spare = 0;
    } else {
        double x2pi = rng_random(r) * TWO_PI;
        double g2rad = sqrt(-2.0 * log(1.0 - rng_random(r)));
        z = cos(x2pi) * g2rad;
        r->spare = sin(x2pi) * g2rad;
        r->has_spare = 1;
    }
    return mu + z * sigma;
}

/* --- the model: hil.plant ------------------------------------------------------------- */

typedef struct {
    double eff_tail, eff_main, torque_yaw, torque_pitch;
} disturbance;

/* RotorMap.thrust (N) at lagged voltage u (V). */
static double thrust(const trms_rotor_params *r, double u)
{
    double s = u / r->full_scale_v;
    double f;
    if (r->kind == TRMS_ROTOR_SPLIT_QUADRATIC) {
        f = r->a * s + (s >= 0.0 ? r->b_pos * s * s : -r->b_neg * s * s);
    } else {
        int i;
        f = 0.0;
        for (i = 0; i < r->n_coeffs; i++)
            f = f * s + r->coeffs[i];
    }
    return r->thrust_scale * f;
}

/* The rhs that make_rhs binds: eq. 69 with the reaction torques. */
static void rhs(const trms_plant *p, const double x[6], double u_tail, double u_main,
                const disturbance *d, double out[6])
{
    const trms_plant_params *q = &p->prm;
    double av = x[1], wh = x[2], wv = x[3], uh = x[4], uv = x[5];
    double s = sin(av), c = cos(av);
    double dwh = (d->eff_tail * thrust(&q->tail, uh) * q->l_t * c
                  - q->f_h * wh
                  - p->Jmr_kv * uv * wv * s
                  - wh * wv * p->D_E2 * s * c
                  + p->rxn_h * (u_main - uv) * c
                  + d->torque_yaw) / (p->D * s * s + p->E * c * c + p->F);
    double dwv = (d->eff_main * thrust(&q->main, uv) * q->l_m
                  - q->f_v * wv
                  + q->g * (p->A_B * c - p->C * s)
                  - wh * wh * p->K_cent * c * s
                  + p->rxn_v * (u_tail - uh)
                  + d->torque_pitch) / p->J_v;
    out[0] = wh;
    out[1] = wv;
    out[2] = dwh;
    out[3] = dwv;
    out[4] = (u_tail - uh) / q->tail.time_constant_s;
    out[5] = (u_main - uv) / q->main.time_constant_s;
}

/* rk4_step: dt with the input held, in substeps RK4 steps. */
static void rk4_step(const trms_plant *p, double x[6], double u_tail, double u_main,
                     const disturbance *d)
{
    double h = p->prm.sample_time_s / p->prm.rk4_substeps;
    double h2 = 0.5 * h, h6 = h / 6.0;
    double a[6], b[6], c[6], e[6], t[6];
    int n, i;
    for (n = 0; n < p->prm.rk4_substeps; n++) {
        rhs(p, x, u_tail, u_main, d, a);
        for (i = 0; i < 6; i++)
            t[i] = x[i] + h2 * a[i];
        rhs(p, t, u_tail, u_main, d, b);
        for (i = 0; i < 6; i++)
            t[i] = x[i] + h2 * b[i];
        rhs(p, t, u_tail, u_main, d, c);
        for (i = 0; i < 6; i++)
            t[i] = x[i] + h * c[i];
        rhs(p, t, u_tail, u_main, d, e);
        for (i = 0; i < 6; i++)
            x[i] = x[i] + h6 * (a[i] + 2.0 * (b[i] + c[i]) + e[i]);
    }
}

/* Schedule.active(t): every event switched on by t, in the schedule's order. */
static disturbance active(const trms_plant_params *q, double t)
{
    disturbance d = {1.0, 1.0, 0.0, 0.0};
    int i;
    for (i = 0; i < q->n_events; i++) {
        const trms_event *e = &q->events[i];
        if (!(t >= e->from_s))
            continue;
        if (e->kind == TRMS_EVENT_LOSS_OF_EFFECTIVENESS) {
            double *eff = e->channel == TRMS_TAIL ? &d.eff_tail : &d.eff_main;
            *eff *= 1.0 - e->value;
        } else {
            double *tq = e->channel == TRMS_YAW ? &d.torque_yaw : &d.torque_pitch;
            *tq += e->value;
        }
    }
    return d;
}

/* --- the sensors: hil.sensors.SensorModel.read and hil.rig.RigMap.counts -------------- */

/* Python's round() of a float: half to even. */
static double py_round(double x)
{
    double r = round(x);
    if (fabs(x - r) == 0.5)
        r = 2.0 * round(x / 2.0);
    return r;
}

static int32_t encoder_count(double rounded, int32_t zero)
{
    double n;
    if (!isfinite(rounded))
        return INT32_MIN;
    n = rounded + (double)zero; /* exact: both are integers far below 2^53 when in range */
    if (!(n >= -2147483647.0 && n <= 2147483647.0))
        return INT32_MIN;
    return (int32_t)n;
}

static int32_t tacho_count(double rounded)
{
    if (!isfinite(rounded))
        return INT32_MIN;
    return rounded > 32767.0 ? 32767 : (rounded < -32767.0 ? -32767 : (int32_t)rounded);
}

static void sensors_read(trms_plant *p, int32_t counts[4])
{
    const trms_plant_params *q = &p->prm;
    double n = q->tacho_noise_rad_s;
    double wt = p->k_tail * p->x[4] + (n > 0.0 ? rng_gauss(&p->rng, 0.0, n) : 0.0);
    double wm = p->k_main * p->x[5] + (n > 0.0 ? rng_gauss(&p->rng, 0.0, n) : 0.0);
    counts[0] = encoder_count(py_round((double)q->enc_sign[0] * (p->x[0] - q->zero_angle_rad[0])
                                       * p->counts_per_rad[0]), q->zero_counts[0]);
    counts[1] = encoder_count(py_round((double)q->enc_sign[1] * (p->x[1] - q->zero_angle_rad[1])
                                       * p->counts_per_rad[1]), q->zero_counts[1]);
    counts[2] = tacho_count(py_round((double)q->tacho_sign[0] * wt * p->per_tacho[0]));
    counts[3] = tacho_count(py_round((double)q->tacho_sign[1] * wm * p->per_tacho[1]));
}

/* --- the port: TrmsPlantPort ---------------------------------------------------------- */

void trms_plant_reset(trms_plant *p)
{
    memcpy(p->x, p->prm.x0, sizeof p->x);
    p->tick = 0;
    p->has_reading = 0;
    rng_seed(&p->rng, p->prm.seed);
}

void trms_plant_read(trms_plant *p, int32_t counts[4])
{
    if (!p->has_reading) {
        sensors_read(p, counts);
        return;
    }
    p->has_reading = 0;
    memcpy(counts, p->reading, sizeof p->reading);
}

void trms_plant_advance(trms_plant *p, double u_tail_v, double u_main_v)
{
    double ut = (double)p->prm.out_sign[0] * u_tail_v;
    double um = (double)p->prm.out_sign[1] * u_main_v;
    disturbance d = active(&p->prm, (double)p->tick * p->prm.sample_time_s);
    rk4_step(p, p->x, ut, um, &d);
    p->tick++;
    sensors_read(p, p->reading);
    p->has_reading = 1;
}

/* TrmsParams' derived geometry (paper §5.1) and make_rhs's bound constants. */
static void bind_constants(trms_plant *p)
{
    const trms_plant_params *q = &p->prm;
    const trms_rotor_params *tr = &q->tail, *mr = &q->main;
    double A = (q->m_t / 2.0 + q->m_tr + q->m_ts) * q->l_t;
    double B = (q->m_m / 2.0 + q->m_mr + q->m_ms) * q->l_m;
    double C = q->m_b / 2.0 * q->l_b + q->m_cb * q->l_cb;
    /* The inertias times their scales (TrmsParams.D, E, F, J_v): the gravity's A, B, C not. */
    double D = q->yaw_inertia_scale
               * (q->m_b / 3.0 * pow(q->l_b, 2.0) + q->m_cb * pow(q->l_cb, 2.0));
    double E = q->yaw_inertia_scale
               * ((q->m_t / 3.0 + q->m_tr + q->m_ts) * pow(q->l_t, 2.0)
                  + (q->m_m / 3.0 + q->m_mr + q->m_ms) * pow(q->l_m, 2.0));
    double F = q->yaw_inertia_scale
               * (q->m_ms * pow(q->r_ms, 2.0) + q->m_ts / 2.0 * pow(q->r_ts, 2.0));
    double speed_gain_tail = tr->speed_full_scale_rad_s / tr->full_scale_v;
    double speed_gain_main = mr->speed_full_scale_rad_s / mr->full_scale_v;
    p->A_B = A - B;
    p->K_cent = q->centrifugal_term == TRMS_CENTRIFUGAL_PAPER ? A + B + C : E - D;
    p->C = C;
    p->D = D;
    p->E = E;
    p->F = F;
    p->D_E2 = 2.0 * (D - E);
    p->J_v = q->pitch_inertia_scale
             * (q->m_mr * pow(q->l_m, 2.0)
                + q->m_m * pow(q->l_m, 2.0) / 3.0
                + q->m_cb * pow(q->l_cb, 2.0)
                + q->m_b * pow(q->l_b, 2.0) / 3.0
                + q->m_tr * pow(q->l_t, 2.0)
                + q->m_t * pow(q->l_t, 2.0) / 3.0
                + q->m_ms * (pow(q->r_ms, 2.0) / 2.0 + pow(q->l_m, 2.0))
                + q->m_ts * (pow(q->r_ts, 2.0) + pow(q->l_t, 2.0)));
    p->rxn_h = mr->inertia_kg_m2 / mr->time_constant_s * speed_gain_main;
    p->rxn_v = tr->inertia_kg_m2 / tr->time_constant_s * speed_gain_tail;
    p->Jmr_kv = mr->inertia_kg_m2 * speed_gain_main;
    p->k_tail = speed_gain_tail;
    p->k_main = speed_gain_main;
    p->counts_per_rad[0] = q->counts_per_rev[0] / TWO_PI;
    p->counts_per_rad[1] = q->counts_per_rev[1] / TWO_PI;
    p->per_tacho[0] = 1.0 / q->rad_s_per_count[0];
    p->per_tacho[1] = 1.0 / q->rad_s_per_count[1];
    p->encoder_counts_per_rev = q->counts_per_rev[0];
    p->tacho_rad_s_per_count = q->rad_s_per_count[0];
    p->voltage_limit_v = q->input_limit_v;
}

/* --- the params file ------------------------------------------------------------------ */

typedef enum {
    FT_FORMAT, FT_DOUBLE, FT_INT, FT_I32, FT_SIGN, FT_U64, FT_ROTOR_KIND, FT_CENTRIFUGAL,
    FT_COEFFS, FT_EVENT
} field_type;

typedef struct {
    const char *key;
    field_type type;
    size_t offset;
    int count;
} field;

#define AT(member) offsetof(trms_plant_params, member)
#define ROTOR_FIELDS(r)                                                                     \
    {#r ".kind", FT_ROTOR_KIND, AT(r.kind), 1},                                             \
    {#r ".full_scale_v", FT_DOUBLE, AT(r.full_scale_v), 1},                                 \
    {#r ".a", FT_DOUBLE, AT(r.a), 1},                                                       \
    {#r ".b_pos", FT_DOUBLE, AT(r.b_pos), 1},                                               \
    {#r ".b_neg", FT_DOUBLE, AT(r.b_neg), 1},                                               \
    {#r ".coeffs", FT_COEFFS, AT(r), 0},                                                    \
    {#r ".thrust_scale", FT_DOUBLE, AT(r.thrust_scale), 1},                                 \
    {#r ".speed_full_scale_rad_s", FT_DOUBLE, AT(r.speed_full_scale_rad_s), 1},             \
    {#r ".time_constant_s", FT_DOUBLE, AT(r.time_constant_s), 1},                           \
    {#r ".inertia_kg_m2", FT_DOUBLE, AT(r.inertia_kg_m2), 1}

/* Every key of a params file; each appears once, except `event` (zero or more times). */
static const field FIELDS[] = {
    {"trms_plant", FT_FORMAT, 0, 1},
    {"sample_time_s", FT_DOUBLE, AT(sample_time_s), 1},
    {"rk4_substeps", FT_INT, AT(rk4_substeps), 1},
    {"l_m", FT_DOUBLE, AT(l_m), 1}, {"l_t", FT_DOUBLE, AT(l_t), 1},
    {"l_b", FT_DOUBLE, AT(l_b), 1}, {"l_cb", FT_DOUBLE, AT(l_cb), 1},
    {"r_ms", FT_DOUBLE, AT(r_ms), 1}, {"r_ts", FT_DOUBLE, AT(r_ts), 1},
    {"m_mr", FT_DOUBLE, AT(m_mr), 1}, {"m_m", FT_DOUBLE, AT(m_m), 1},
    {"m_tr", FT_DOUBLE, AT(m_tr), 1}, {"m_t", FT_DOUBLE, AT(m_t), 1},
    {"m_cb", FT_DOUBLE, AT(m_cb), 1}, {"m_b", FT_DOUBLE, AT(m_b), 1},
    {"m_ms", FT_DOUBLE, AT(m_ms), 1}, {"m_ts", FT_DOUBLE, AT(m_ts), 1},
    {"f_v", FT_DOUBLE, AT(f_v), 1}, {"f_h", FT_DOUBLE, AT(f_h), 1},
    {"g", FT_DOUBLE, AT(g), 1},
    {"input_limit_v", FT_DOUBLE, AT(input_limit_v), 1},
    {"yaw_inertia_scale", FT_DOUBLE, AT(yaw_inertia_scale), 1},
    {"pitch_inertia_scale", FT_DOUBLE, AT(pitch_inertia_scale), 1},
    {"centrifugal_term", FT_CENTRIFUGAL, AT(centrifugal_term), 1},
    ROTOR_FIELDS(tail),
    ROTOR_FIELDS(main),
    {"x0", FT_DOUBLE, AT(x0), 6},
    {"counts_per_rev", FT_I32, AT(counts_per_rev), 2},
    {"rad_s_per_count", FT_DOUBLE, AT(rad_s_per_count), 2},
    {"enc_sign", FT_SIGN, AT(enc_sign), 2},
    {"tacho_sign", FT_SIGN, AT(tacho_sign), 2},
    {"out_sign", FT_SIGN, AT(out_sign), 2},
    {"zero_counts", FT_I32, AT(zero_counts), 2},
    {"zero_angle_rad", FT_DOUBLE, AT(zero_angle_rad), 2},
    {"tacho_noise_rad_s", FT_DOUBLE, AT(tacho_noise_rad_s), 1},
    {"seed", FT_U64, AT(seed), 1},
    {"event", FT_EVENT, 0, 0},
};
#define N_FIELDS ((int)(sizeof FIELDS / sizeof FIELDS[0]))
#define STRINGIFY_(x) #x
#define STRINGIFY(x) STRINGIFY_(x)
#define VERSION_TEXT STRINGIFY(TRMS_PLANT_FORMAT_VERSION)
#define MAX_TOKENS (TRMS_PLANT_MAX_COEFFS + 2)
#define MAX_LINE 1024

typedef struct {
    char *error;
    int line;
} parser;

static int fail(parser *ps, const char *key, const char *what, const char *got)
{
    if (got != NULL)
        snprintf(ps->error, TRMS_PLANT_ERROR_LEN, "line %d: %s: expected %s, got '%.40s'",
                 ps->line, key, what, got);
    else
        snprintf(ps->error, TRMS_PLANT_ERROR_LEN, "line %d: %s: %s", ps->line, key, what);
    return -1;
}

static int parse_double(parser *ps, const char *key, const char *tok, double *out)
{
    char *end;
    errno = 0;
    *out = strtod(tok, &end);
    if (end == tok || *end != '\0' || !isfinite(*out))
        return fail(ps, key, "a finite number", tok);
    return 0;
}

static int parse_long(parser *ps, const char *key, const char *tok, long long lo, long long hi,
                      const char *what, long long *out)
{
    char *end;
    errno = 0;
    *out = strtoll(tok, &end, 10);
    if (end == tok || *end != '\0' || errno == ERANGE || *out < lo || *out > hi)
        return fail(ps, key, what, tok);
    return 0;
}

static int parse_u64(parser *ps, const char *key, const char *tok, uint64_t *out)
{
    char *end;
    unsigned long long v;
    errno = 0;
    v = strtoull(tok, &end, 10);
    if (tok[0] < '0' || tok[0] > '9' || *end != '\0' || errno == ERANGE)
        return fail(ps, key, "an integer 0 .. 18446744073709551615", tok);
    *out = (uint64_t)v;
    return 0;
}

static int parse_event(parser *ps, char **tok, int n, trms_plant_params *q)
{
    trms_event e;
    if (q->n_events >= TRMS_PLANT_MAX_EVENTS)
        return fail(ps, "event", "more events than the C plant holds (32)", NULL);
    if (n != 5)
        return fail(ps, "event", "'event loss_of_effectiveness tail|main FROM_S FRACTION' or "
                    "'event external_torque yaw|pitch FROM_S TORQUE_NM'", NULL);
    if (strcmp(tok[1], "loss_of_effectiveness") == 0) {
        e.kind = TRMS_EVENT_LOSS_OF_EFFECTIVENESS;
        if (strcmp(tok[2], "tail") == 0)
            e.channel = TRMS_TAIL;
        else if (strcmp(tok[2], "main") == 0)
            e.channel = TRMS_MAIN;
        else
            return fail(ps, "event", "a rotor, tail or main", tok[2]);
    } else if (strcmp(tok[1], "external_torque") == 0) {
        e.kind = TRMS_EVENT_EXTERNAL_TORQUE;
        if (strcmp(tok[2], "yaw") == 0)
            e.channel = TRMS_YAW;
        else if (strcmp(tok[2], "pitch") == 0)
            e.channel = TRMS_PITCH;
        else
            return fail(ps, "event", "an axis, yaw or pitch", tok[2]);
    } else {
        return fail(ps, "event", "loss_of_effectiveness or external_torque", tok[1]);
    }
    if (parse_double(ps, "event", tok[3], &e.from_s) || parse_double(ps, "event", tok[4], &e.value))
        return -1;
    q->events[q->n_events++] = e;
    return 0;
}

static int parse_values(parser *ps, const field *f, char **tok, int n, trms_plant_params *q)
{
    char *base = (char *)q + f->offset;
    int i;
    long long v;
    if (f->type == FT_EVENT)
        return parse_event(ps, tok, n, q);
    if (f->type == FT_COEFFS) {
        trms_rotor_params *r = (trms_rotor_params *)(void *)base;
        if (n - 1 > TRMS_PLANT_MAX_COEFFS)
            return fail(ps, f->key, "at most 16 coefficients", NULL);
        r->n_coeffs = n - 1;
        for (i = 0; i < r->n_coeffs; i++)
            if (parse_double(ps, f->key, tok[i + 1], &r->coeffs[i]))
                return -1;
        return 0;
    }
    if (n - 1 != f->count) {
        snprintf(ps->error, TRMS_PLANT_ERROR_LEN, "line %d: %s: expected %d value%s, got %d",
                 ps->line, f->key, f->count, f->count == 1 ? "" : "s", n - 1);
        return -1;
    }
    for (i = 0; i < f->count; i++) {
        const char *t = tok[i + 1];
        switch (f->type) {
        case FT_FORMAT:
            if (parse_long(ps, f->key, t, 1, TRMS_PLANT_FORMAT_VERSION, "format version "
                           VERSION_TEXT " (written by this version's hil export-plant)", &v))
                return -1;
            if (v < TRMS_PLANT_FORMAT_VERSION) {
                snprintf(ps->error, TRMS_PLANT_ERROR_LEN, "line %d: trms_plant: format version "
                         "%lld is an older hil export-plant's (without the inertia scales); "
                         "this plant reads version " VERSION_TEXT ": export the plant again",
                         ps->line, v);
                return -1;
            }
            break;
        case FT_DOUBLE:
            if (parse_double(ps, f->key, t, (double *)(void *)base + i))
                return -1;
            break;
        case FT_INT:
            if (parse_long(ps, f->key, t, 1, 1000000, "an integer 1 .. 1000000", &v))
                return -1;
            ((int *)(void *)base)[i] = (int)v;
            break;
        case FT_I32:
            if (parse_long(ps, f->key, t, -2147483647LL, 2147483647LL,
                           "an integer -2147483647 .. 2147483647", &v))
                return -1;
            ((int32_t *)(void *)base)[i] = (int32_t)v;
            break;
        case FT_SIGN:
            if (parse_long(ps, f->key, t, -1, 1, "1 or -1", &v))
                return -1;
            if (v == 0)
                return fail(ps, f->key, "1 or -1", t);
            ((int *)(void *)base)[i] = (int)v;
            break;
        case FT_U64:
            if (parse_u64(ps, f->key, t, (uint64_t *)(void *)base))
                return -1;
            break;
        case FT_ROTOR_KIND:
            if (strcmp(t, "split_quadratic") == 0)
                *(int *)(void *)base = TRMS_ROTOR_SPLIT_QUADRATIC;
            else if (strcmp(t, "polynomial") == 0)
                *(int *)(void *)base = TRMS_ROTOR_POLYNOMIAL;
            else
                return fail(ps, f->key, "split_quadratic or polynomial", t);
            break;
        case FT_CENTRIFUGAL:
            if (strcmp(t, "paper") == 0)
                *(int *)(void *)base = TRMS_CENTRIFUGAL_PAPER;
            else if (strcmp(t, "lagrangian") == 0)
                *(int *)(void *)base = TRMS_CENTRIFUGAL_LAGRANGIAN;
            else
                return fail(ps, f->key, "paper or lagrangian", t);
            break;
        default: /* FT_COEFFS and FT_EVENT: parsed above */
            break;
        }
    }
    return 0;
}

/* Splits line (in place) at blanks; returns the number of tokens, or -1 for too many. */
static int tokenize(char *line, char **tok)
{
    int n = 0;
    char *s = line;
    for (;;) {
        while (*s == ' ' || *s == '\t' || *s == '\r' || *s == '\n')
            s++;
        if (*s == '\0')
            return n;
        if (n == MAX_TOKENS)
            return -1;
        tok[n++] = s;
        while (*s != '\0' && *s != ' ' && *s != '\t' && *s != '\r' && *s != '\n')
            s++;
        if (*s != '\0')
            *s++ = '\0';
    }
}

static int parse_line(parser *ps, char *line, int seen[], trms_plant_params *q)
{
    char *tok[MAX_TOKENS];
    int n = tokenize(line, tok), i;
    if (n == 0 || tok[0][0] == '#')
        return 0;
    if (n < 0)
        return fail(ps, "line", "more values than any key takes", NULL);
    if (!seen[0] && strcmp(tok[0], "trms_plant") != 0)
        return fail(ps, "trms_plant", "the first line 'trms_plant " VERSION_TEXT "' (a file "
                    "written by hil export-plant)", tok[0]);
    for (i = 0; i < N_FIELDS; i++) {
        if (strcmp(tok[0], FIELDS[i].key) == 0) {
            if (seen[i] && FIELDS[i].type != FT_EVENT)
                return fail(ps, tok[0], "given twice", NULL);
            seen[i] = 1;
            return parse_values(ps, &FIELDS[i], tok, n, q);
        }
    }
    return fail(ps, "key", "a known key", tok[0]);
}

static int parse_file(const char *path, trms_plant_params *q, char *error)
{
    char line[MAX_LINE];
    int seen[N_FIELDS];
    parser ps;
    int i, rc = 0;
    FILE *fp = fopen(path, "r");
    ps.error = error;
    ps.line = 0;
    if (fp == NULL) {
        snprintf(error, TRMS_PLANT_ERROR_LEN, "%.100s: cannot open: %s", path, strerror(errno));
        return -1;
    }
    memset(q, 0, sizeof *q);
    memset(seen, 0, sizeof seen);
    while (rc == 0 && fgets(line, sizeof line, fp) != NULL) {
        ps.line++;
        if (strchr(line, '\n') == NULL && !feof(fp))
            rc = fail(&ps, "line", "longer than 1023 characters", NULL);
        else
            rc = parse_line(&ps, line, seen, q);
    }
    if (rc == 0 && ferror(fp)) {
        snprintf(error, TRMS_PLANT_ERROR_LEN, "%.100s: cannot read: %s", path, strerror(errno));
        rc = -1;
    }
    fclose(fp);
    for (i = 0; rc == 0 && i < N_FIELDS; i++) {
        if (!seen[i] && FIELDS[i].type != FT_EVENT) {
            snprintf(error, TRMS_PLANT_ERROR_LEN, "%.100s: missing key %s", path, FIELDS[i].key);
            rc = -1;
        }
    }
    return rc;
}

static int out_of_range(char *error, const char *key, double value, const char *what)
{
    snprintf(error, TRMS_PLANT_ERROR_LEN, "%s: expected %s, got %.17g", key, what, value);
    return -1;
}

/* Values the arithmetic cannot take: a division by zero, a negative deviation. */
static int check_params(const trms_plant_params *q, char *error)
{
    int i;
    if (!(q->sample_time_s > 0.0))
        return out_of_range(error, "sample_time_s", q->sample_time_s, "> 0");
    if (!(q->yaw_inertia_scale > 0.0))
        return out_of_range(error, "yaw_inertia_scale", q->yaw_inertia_scale, "> 0");
    if (!(q->pitch_inertia_scale > 0.0))
        return out_of_range(error, "pitch_inertia_scale", q->pitch_inertia_scale, "> 0");
    if (!(q->tail.full_scale_v > 0.0))
        return out_of_range(error, "tail.full_scale_v", q->tail.full_scale_v, "> 0");
    if (!(q->main.full_scale_v > 0.0))
        return out_of_range(error, "main.full_scale_v", q->main.full_scale_v, "> 0");
    if (!(q->tail.time_constant_s > 0.0))
        return out_of_range(error, "tail.time_constant_s", q->tail.time_constant_s, "> 0");
    if (!(q->main.time_constant_s > 0.0))
        return out_of_range(error, "main.time_constant_s", q->main.time_constant_s, "> 0");
    for (i = 0; i < 2; i++) {
        if (q->counts_per_rev[i] < 1)
            return out_of_range(error, "counts_per_rev", q->counts_per_rev[i], ">= 1");
        if (!(q->rad_s_per_count[i] > 0.0))
            return out_of_range(error, "rad_s_per_count", q->rad_s_per_count[i], "> 0");
    }
    if (!(q->tacho_noise_rad_s >= 0.0))
        return out_of_range(error, "tacho_noise_rad_s", q->tacho_noise_rad_s, ">= 0");
    /* The schedule's order, which the composition of two thrust losses depends on. */
    for (i = 1; i < q->n_events; i++) {
        if (q->events[i].from_s < q->events[i - 1].from_s) {
            snprintf(error, TRMS_PLANT_ERROR_LEN, "event %d: expected the events in the order "
                     "of from_s (as hil export-plant writes them)", i + 1);
            return -1;
        }
    }
    return 0;
}

int trms_plant_load(trms_plant *p, const char *params_path)
{
    trms_plant_params q;
    if (params_path == NULL)
        q = trms_plant_default_preset;
    else if (parse_file(params_path, &q, p->error) != 0)
        return -1;
    if (check_params(&q, p->error) != 0)
        return -1;
    p->prm = q;
    p->error[0] = '\0';
    bind_constants(p);
    trms_plant_reset(p);
    return 0;
}
