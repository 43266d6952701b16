/* The device state machine of docs/protocol.md §7-§9, as trms_link/device.py (DeviceCore):
 * HELLO/IDENTIFY and the session, CONFIGURE and its checks, ARM/DISARM, COMMAND with the one
 * tick delay of §7.1, PING, GET_STATUS, the latched watchdog, the voltage clamp, the
 * STATUS counters, the boot announcement, SENSOR_RANGE.
 *
 * Sans-I/O in time: every entry point takes the time (µs, any monotonic clock) at which it
 * runs, so a test can drive it on an injected clock. It sends through hal_serial_write and
 * drives the outputs and reads the sensors through hal.h; trms_bridge.c feeds it from the
 * HAL's clock and serial port.
 */
#ifndef TRMS_DEVICE_H
#define TRMS_DEVICE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "trms_frame.h"
#include "trms_proto.h"

/* The device's constants (protocol.md §8.2, trms_link/device.py). */
#define TRMS_DEFAULT_TICK_PERIOD_US 1000u  /* CONFIGURE asks for 0: 1 kHz, or the nearest */
#define TRMS_MAX_TICK_PERIOD_US 1000000u   /* longest tick period a device may accept */
#define TRMS_MIN_WATCHDOG_TICKS 2u
#define TRMS_MAX_WATCHDOG_US 10000000u
#define TRMS_DEFAULT_WATCHDOG_MIN_US 20000u /* watchdog 0: max(5 ticks, 20 ms) */
#define TRMS_DEFAULT_WATCHDOG_TICKS 5u
#define TRMS_DELAY_TICKS 1u                /* CONFIG_REPORT.delay_ticks */

/* What a free-running device does when it runs a tick handler late (protocol.md §7.2). */
typedef enum {
    /* Firmware: one tick for the latest boundary passed; the skipped ticks are never sent,
     * the tick counter and t_us stay on the grid. */
    TRMS_LATE_SKIP = 0,
    /* An emulator in its own process, whose plant steps once per tick: half a period or
     * more behind, tick once now and the next a whole period later (counted in slips). */
    TRMS_LATE_SLIP = 1,
    /* The in-process and fake devices of the Python side: every overdue tick back to
     * back. Only for running the Python conformance tests against this core. */
    TRMS_LATE_BURST = 2,
} trms_late_policy;

typedef struct {
    bool lockstep;                  /* lockstep (§7.3) rather than free-run */
    uint8_t late;                   /* trms_late_policy (free-run only) */
    uint8_t proto_major, proto_minor;
    uint32_t schema_hash;           /* claimed in IDENTIFY and checked in HELLO */
    uint32_t firmware_version;      /* major << 16 | minor << 8 | patch */
    uint64_t device_uid;
    uint32_t min_tick_period_us, max_tick_period_us;
    uint32_t counts_per_rev;        /* both encoders (CONFIG_REPORT) */
    uint32_t tacho_nrad_s_per_count; /* both tachos (CONFIG_REPORT) */
    uint16_t max_mv;                /* the outputs' limit: the device maximum (mV) */
} trms_dev_config;

/* Why trms_dev_init refused a configuration. */
typedef enum {
    TRMS_CONFIG_OK = 0,
    TRMS_CONFIG_BAD_ENCODER,        /* counts_per_rev is 0 */
    TRMS_CONFIG_BAD_TACHO,          /* tacho_nrad_s_per_count is 0 */
    TRMS_CONFIG_BAD_TICK_PERIODS,   /* not 0 < min <= max <= TRMS_MAX_TICK_PERIOD_US */
    TRMS_CONFIG_BAD_VOLTAGE,        /* max_mv is 0 or above 32767 */
    TRMS_CONFIG_BAD_LATE,           /* late is not a trms_late_policy */
} trms_config_error;

typedef struct {
    trms_dev_config cfg;
    uint32_t default_period_us;
    trms_deframer rx;
    bool booted;
    uint8_t reset_cause;
    int64_t boot_us;                /* the caller's clock at boot */
    int64_t now;                    /* device time (µs since boot), never going back */
    uint16_t tx_seq;                /* the second counter of §4 */
    uint32_t session;
    uint8_t state;                  /* TRMS_STATE_* */
    uint16_t faults;                /* TRMS_FAULT_* latched */
    uint32_t nacks, stale_ticks;
    uint32_t period_us, watchdog_us;
    uint16_t limit_mv;
    int64_t t_next_us;              /* the next tick's time (simulated time in lockstep) */
    int64_t wall_next_us;           /* lockstep, not armed: the next tick on the clock */
    int64_t last_feed_us;           /* the watchdog's last feed */
    bool armed, streaming, new_cmd;
    uint32_t tick;                  /* the next SAMPLE's number (mod 2^32) */
    int32_t last_sample_seq;        /* the last SAMPLE's seq, -1: none this session */
    uint16_t cmd_seq;               /* the latest ARM or COMMAND accepted */
    int16_t cmd_tail_mv, cmd_main_mv;  /* the command pending or in effect */
    int16_t out_tail_mv, out_main_mv;  /* the outputs of the current tick */
    uint32_t slips;                 /* TRMS_LATE_SLIP: times the clock slipped */
    int64_t slipped_us;             /* ... and by how much in all */
    uint32_t skipped_ticks;         /* TRMS_LATE_SKIP: ticks never run */
} trms_dev;

/* The defaults of a bridge: this protocol's version and hash, 100 µs .. 1 s ticks, late
 * ticks skipped, free-run. The port sets the scales, the limit and its identity. */
void trms_dev_config_default(trms_dev_config *cfg);

/* Take a configuration (checked first; the device is untouched when it is refused). */
trms_config_error trms_dev_init(trms_dev *d, const trms_dev_config *cfg);

/* Power on or reboot: everything back to its initial state, the session lost. Sends a 0x00
 * and the unsolicited IDENTIFY (session 0, result OK, reset_cause). */
void trms_dev_boot(trms_dev *d, int64_t now_us, uint8_t reset_cause);

/* Bytes received at now_us: the ticks due by then run first, then the frames completed. */
void trms_dev_receive(trms_dev *d, const uint8_t *data, size_t n, int64_t now_us);

/* Run the ticks (and the watchdog expiry) due by now_us. */
void trms_dev_poll(trms_dev *d, int64_t now_us);

/* The caller's time at which trms_dev_poll must next run; false: no tick is due. */
bool trms_dev_next_deadline(const trms_dev *d, int64_t *due_us);

#endif /* TRMS_DEVICE_H */
