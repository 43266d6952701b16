/* The device core as a shared library on an injected clock, for the Python conformance
 * tests (tests/firmware_support.py loads it with ctypes): the tests written for
 * trms_link.device.DeviceCore run against this core unchanged.
 *
 * The HAL here queues what the core sends for the caller to collect, and forwards the
 * sensors and outputs to a plant of the caller's (callbacks: read, advance, start), with the
 * Python core's order: a tick's input is integrated when the next tick starts, at an ARM
 * (before the start), or when the caller settles. Several devices may exist: each call names
 * its own, and the HAL serves the one being called.
 */
#include <stdlib.h>
#include <string.h>

#include "hal.h"
#include "trms_device.h"

#define TX_CAP 65536

typedef void (*read_fn)(int64_t counts[4]);
typedef void (*advance_fn)(double u_tail_v, double u_main_v);
typedef void (*start_fn)(void);

typedef struct {
    trms_dev dev;
    read_fn read;
    advance_fn advance;
    start_fn start;
    int pending;
    double pending_tail_v, pending_main_v;
    size_t tx_len;
    uint8_t tx[TX_CAP];
} harness;

static harness *current;

int64_t hal_now_us(void) { return 0; }  /* the core's entry points are given the time */
void hal_deadline_set(int64_t due_us) { (void)due_us; }
void hal_deadline_clear(void) {}
size_t hal_serial_read(uint8_t *buf, size_t cap)
{
    (void)buf;
    (void)cap;
    return 0;
}
void hal_watchdog_kick(void) {}
uint8_t hal_reset_cause(void) { return TRMS_RESET_POWER_ON; }

void hal_serial_write(const uint8_t *data, size_t n)
{
    if (n > TX_CAP - current->tx_len)
        abort();  /* a test that never collects: a bug of the test */
    memcpy(current->tx + current->tx_len, data, n);
    current->tx_len += n;
}

static void settle(harness *h)
{
    if (h->pending) {
        h->pending = 0;
        h->advance(h->pending_tail_v, h->pending_main_v);
    }
}

void hal_sensors_read(trms_reading *r)
{
    int64_t c[4];
    current->read(c);
    r->enc_yaw = c[0];
    r->enc_pitch = c[1];
    r->tacho_tail = (int32_t)c[2];  /* the caller limits tachos to int32 */
    r->tacho_main = (int32_t)c[3];
}

void hal_outputs_tick(int16_t tail_mv, int16_t main_mv)
{
    settle(current);
    current->pending = 1;
    current->pending_tail_v = tail_mv / 1000.0;
    current->pending_main_v = main_mv / 1000.0;
}

void hal_outputs_off(void) {}

void hal_outputs_start(void)
{
    settle(current);
    current->start();
}

/* --- the library's interface -------------------------------------------------------------- */

/* A device with this configuration (the fields of trms_dev_config, in order), or NULL with
 * *error set to the trms_config_error. */
harness *harness_new(int lockstep, int late, int proto_major, int proto_minor,
                     uint32_t schema_hash, uint32_t firmware_version, uint64_t device_uid,
                     uint32_t min_tick_period_us, uint32_t max_tick_period_us,
                     uint32_t counts_per_rev, uint32_t tacho_nrad_s_per_count, uint32_t max_mv,
                     read_fn read, advance_fn advance, start_fn start, int *error)
{
    trms_dev_config cfg;
    trms_dev_config_default(&cfg);
    cfg.lockstep = lockstep != 0;
    cfg.late = (uint8_t)late;
    cfg.proto_major = (uint8_t)proto_major;
    cfg.proto_minor = (uint8_t)proto_minor;
    cfg.schema_hash = schema_hash;
    cfg.firmware_version = firmware_version;
    cfg.device_uid = device_uid;
    cfg.min_tick_period_us = min_tick_period_us;
    cfg.max_tick_period_us = max_tick_period_us;
    cfg.counts_per_rev = counts_per_rev;
    cfg.tacho_nrad_s_per_count = tacho_nrad_s_per_count;
    cfg.max_mv = max_mv > 0xffffu ? 0xffffu : (uint16_t)max_mv;
    harness *h = calloc(1, sizeof *h);
    if (!h)
        abort();
    *error = trms_dev_init(&h->dev, &cfg);
    if (*error != TRMS_CONFIG_OK) {
        free(h);
        return NULL;
    }
    h->read = read;
    h->advance = advance;
    h->start = start;
    return h;
}

void harness_free(harness *h) { free(h); }

void harness_boot(harness *h, int64_t now_us, uint8_t reset_cause)
{
    current = h;
    h->pending = 0;  /* the caller has reset its plant: nothing left to integrate */
    trms_dev_boot(&h->dev, now_us, reset_cause);
}

void harness_receive(harness *h, const uint8_t *data, size_t n, int64_t now_us)
{
    current = h;
    trms_dev_receive(&h->dev, data, n, now_us);
}

void harness_poll(harness *h, int64_t now_us)
{
    current = h;
    trms_dev_poll(&h->dev, now_us);
}

void harness_settle(harness *h)
{
    current = h;
    settle(h);
}

/* The bytes sent since the last call: a pointer to them and their count, then forgotten. */
const uint8_t *harness_take(harness *h, size_t *n)
{
    *n = h->tx_len;
    h->tx_len = 0;
    return h->tx;
}

int harness_next_deadline(const harness *h, int64_t *due_us)
{
    return trms_dev_next_deadline(&h->dev, due_us);
}

/* What a test may look at, as DeviceCore's properties. */
int harness_state(const harness *h) { return h->dev.state; }
int harness_faults(const harness *h) { return h->dev.faults; }
uint32_t harness_session(const harness *h) { return h->dev.session; }
uint32_t harness_tick(const harness *h) { return h->dev.tick; }
int16_t harness_out_tail_mv(const harness *h) { return h->dev.out_tail_mv; }
int16_t harness_out_main_mv(const harness *h) { return h->dev.out_main_mv; }
uint32_t harness_slips(const harness *h) { return h->dev.slips; }
int64_t harness_slipped_us(const harness *h) { return h->dev.slipped_us; }
uint32_t harness_skipped_ticks(const harness *h) { return h->dev.skipped_ticks; }
trms_counters *harness_counters(harness *h) { return &h->dev.rx.counters; }
