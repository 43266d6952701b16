/* The device's work per tick, timed: benchmarks/bench_firmware.py's firmware_tick_us.
 *
 *   bench_tick [TICKS]      (default 100000) prints one JSON object on stdout
 *
 * A free-running device (1 kHz, armed, the host build's configuration and the core built as
 * the host build builds it) on an injected clock. Each tick: the wire bytes of the COMMAND
 * answering the last SAMPLE are received (deframed, CRC-checked, decoded, the checks of
 * §8.3, the watchdog fed), then the tick boundary is polled (the watchdog checked, the
 * output clamped, the readings taken, the SAMPLE built, framed and queued). The COMMAND's
 * bytes are made before the clock starts (that is the host's work); the HAL copies what is
 * sent into a buffer and reads fixed sensors, so the figure is the core's own.
 *
 * Each tick is timed on its own with CLOCK_MONOTONIC: "median_us" and "p99_us" of those,
 * which include one clock read ("clock_us", measured apart, the median of back-to-back
 * reads); "mean_us" is a whole run over the tick count, without per-tick clock reads.
 */
#define _POSIX_C_SOURCE 199309L

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "hal.h"
#include "trms_device.h"
#include "trms_msg.h"

#define PERIOD_US 1000
#define SESSION 0x1234abcdu

static uint8_t sent[4096];
static size_t sent_len;
static int16_t outputs[2];
static uint64_t samples;

int64_t hal_now_us(void) { return 0; }
void hal_deadline_set(int64_t due_us) { (void)due_us; }
void hal_deadline_clear(void) {}
void hal_watchdog_kick(void) {}
uint8_t hal_reset_cause(void) { return TRMS_RESET_POWER_ON; }
size_t hal_serial_read(uint8_t *buf, size_t cap)
{
    (void)buf;
    (void)cap;
    return 0;
}
void hal_outputs_off(void) { outputs[0] = outputs[1] = 0; }
void hal_outputs_start(void) {}

void hal_outputs_tick(int16_t tail_mv, int16_t main_mv)
{
    outputs[0] = tail_mv;
    outputs[1] = main_mv;
}

void hal_sensors_read(trms_reading *r)
{
    r->enc_yaw = 40321 + (int64_t)(samples & 63);
    r->enc_pitch = -421;
    r->tacho_tail = 1234;
    r->tacho_main = -567;
}

void hal_serial_write(const uint8_t *data, size_t n)
{
    if (sent_len + n > sizeof sent)
        sent_len = 0;
    memcpy(sent + sent_len, data, n);
    sent_len += n;
    if (n > 1 && data[1] == TRMS_MSG_SAMPLE) {  /* COBS keeps a non-zero type byte */
        samples++;
    }
}

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static int cmp_i64(const void *a, const void *b)
{
    int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return (x > y) - (x < y);
}

static void send(trms_dev *d, const uint8_t *wire, size_t n, int64_t t)
{
    trms_dev_receive(d, wire, n, t);
}

int main(int argc, char **argv)
{
    long ticks = argc > 1 ? strtol(argv[1], NULL, 10) : 100000;
    if (ticks < 100) {
        fprintf(stderr, "bench_tick: at least 100 ticks\n");
        return 2;
    }
    static trms_dev dev;
    trms_dev_config cfg;
    trms_dev_config_default(&cfg);
    cfg.late = TRMS_LATE_SLIP;
    cfg.min_tick_period_us = cfg.max_tick_period_us = PERIOD_US;
    cfg.counts_per_rev = 4096;
    cfg.tacho_nrad_s_per_count = 1000000;
    cfg.max_mv = 24000;
    if (trms_dev_init(&dev, &cfg) != TRMS_CONFIG_OK)
        return 1;
    uint8_t wire[TRMS_MAX_WIRE];
    int64_t t = 1000000;
    trms_dev_boot(&dev, t, TRMS_RESET_POWER_ON);
    trms_msg_hello hello = {0, TRMS_PROTOCOL_MAJOR, TRMS_PROTOCOL_MINOR, SESSION, TRMS_SCHEMA_HASH};
    send(&dev, wire, trms_encode_hello(&hello, wire), t);
    trms_msg_configure conf = {1, SESSION, PERIOD_US, 0, 0};
    send(&dev, wire, trms_encode_configure(&conf, wire), t);
    trms_msg_arm arm = {2, SESSION, TRMS_ARM_CLEAR_FAULTS};
    send(&dev, wire, trms_encode_arm(&arm, wire), t);
    if (!dev.armed) {
        fprintf(stderr, "bench_tick: the device did not arm\n");
        return 1;
    }

    int64_t *took = malloc((size_t)ticks * sizeof *took);
    uint8_t (*cmds)[TRMS_MAX_WIRE] = malloc((size_t)ticks * TRMS_MAX_WIRE);
    size_t *cmd_len = malloc((size_t)ticks * sizeof *cmd_len);
    if (!took || !cmds || !cmd_len)
        return 1;
    /* Two passes: per-tick times, then the whole run without per-tick clock reads. */
    double mean_us = 0;
    for (int pass = 0; pass < 2; pass++) {
        uint64_t before = samples;
        uint16_t seq = (uint16_t)(dev.cmd_seq + 1u);
        for (long k = 0; k < ticks; k++) {
            /* the COMMAND answering SAMPLE k - 1 (the device's tick counter is known) */
            trms_msg_command c = {(uint16_t)(seq + k), SESSION, (uint16_t)(dev.tick - 1u + k),
                                  (int16_t)(1200 + (k & 255)), (int16_t)(-850 - (k & 127))};
            cmd_len[k] = trms_encode_command(&c, cmds[k]);
        }
        int64_t run0 = now_ns();
        for (long k = 0; k < ticks; k++) {
            int64_t t0 = pass == 0 ? now_ns() : 0;
            t = dev.t_next_us + dev.boot_us;  /* the next tick boundary */
            trms_dev_receive(&dev, cmds[k], cmd_len[k], t - PERIOD_US / 2);
            trms_dev_poll(&dev, t);
            if (pass == 0)
                took[k] = now_ns() - t0;
        }
        int64_t run = now_ns() - run0;
        if (samples - before != (uint64_t)ticks || !dev.armed || dev.stale_ticks != 0 ||
            dev.nacks != 0 || dev.faults != 0) {
            fprintf(stderr, "bench_tick: the device did not tick as commanded (samples %llu, "
                    "stale %u, nacks %u, faults %u)\n", (unsigned long long)(samples - before),
                    dev.stale_ticks, dev.nacks, dev.faults);
            return 1;
        }
        if (pass == 1)
            mean_us = run / 1000.0 / ticks;
    }
    qsort(took, (size_t)ticks, sizeof *took, cmp_i64);
    int64_t clock[1001];
    for (int i = 0; i < 1001; i++) {
        int64_t a = now_ns();
        clock[i] = now_ns() - a;
    }
    qsort(clock, 1001, sizeof clock[0], cmp_i64);
    printf("{\"ticks\": %ld, \"median_us\": %.3f, \"p99_us\": %.3f, \"max_us\": %.3f, "
           "\"mean_us\": %.3f, \"clock_us\": %.3f}\n",
           ticks, took[ticks / 2] / 1000.0, took[(ticks * 99) / 100] / 1000.0,
           took[ticks - 1] / 1000.0, mean_us, clock[500] / 1000.0);
    free(took);
    free(cmds);
    free(cmd_len);
    return 0;
}
