/* The device's whole receive path under a fuzzer: bytes in, the deframer, the message
 * handlers and the device state machine on an injected clock, bytes out.
 *
 * LLVMFuzzerTestOneInput runs one input (the program of fuzz_device.h) against a fresh boot
 * of the core, through both of its entry points (trms_dev_receive and trms_dev_poll, and
 * trms_bridge_service over this file's HAL), and checks, besides what the sanitizers see:
 *   - the outputs are 0 V whenever the device is not armed, never beyond the voltage limit,
 *     and driven only between an ARM and the next stop (protocol.md §9);
 *   - every write is one whole frame (or a lone delimiter): no frame exceeds
 *     TRMS_MAX_ENCODED, and each is one a host accepts (a device-to-host type, its exact
 *     length, a good CRC);
 *   - a SAMPLE's ARMED bit is the device's state, its voltages are 0 V when not armed, its
 *     readings are saturated with SENSOR_RANGE exactly when out of range, its t_us never goes
 *     back within a boot (§7.4), and an armed free-run SAMPLE is within the watchdog time of
 *     the last feed (§9);
 *   - the receive counters, nacks, stale_ticks, slips and skipped ticks only grow (within a
 *     boot);
 *   - the next deadline the device asks for is after its present (no due work left undone).
 * A broken invariant prints the input in hex and aborts, as a sanitizer does.
 *
 * Built with clang -fsanitize=fuzzer this is a libFuzzer target; linked with fuzz_main.c it
 * is the own driver's target (see fuzz.mk).
 */
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_device.h"
#include "hal.h"
#include "trms_bridge.h"
#include "trms_device.h"
#include "trms_msg.h"

#define INT32_LIMIT 0x7fffffffLL
#define INT16_LIMIT 0x7fff
/* Ticks one input may run: past it the input ends (long silences at 100 µs ticks would
 * otherwise spend the run streaming SAMPLEs). */
#define FUZZ_TICK_BUDGET 20000u

fuzz_stats fuzz_totals;
int fuzz_sabotage;

/* --- the bench ---------------------------------------------------------------------------- */

static trms_dev dev;
static int64_t clock_us;                /* the injected clock */
static uint8_t boot_cause;
static const uint8_t *rx_data;          /* what hal_serial_read hands over */
static size_t rx_left, rx_chunk;
static trms_reading reading;            /* the sensors' next readings */
static int16_t out_tail, out_main;      /* what the outputs are driven to */
static bool outputs_live;               /* started by an ARM, not stopped since */
static trms_deframer host_rx;           /* a host's deframer on every byte the device sends */
static uint32_t frames_sent;
static uint64_t last_t_us;
static bool have_t;
static trms_counters seen;              /* the counters after the last operation */
static uint32_t seen_nacks, seen_stale, seen_slips, seen_skipped;
static uint16_t seen_faults;
static const uint8_t *input;
static size_t input_size;

static void finding(const char *what)
{
    fprintf(stderr, "fuzz_device: invariant broken: %s\ninput (%zu bytes): ", what, input_size);
    for (size_t i = 0; i < input_size; i++)
        fprintf(stderr, "%02x", input[i]);
    fprintf(stderr, "\n");
    abort();
}

#define CHECK(cond, what)                                                                   \
    do {                                                                                    \
        if (!(cond))                                                                        \
            finding(what);                                                                  \
    } while (0)

static int64_t lim64(int64_t v, int64_t lim)
{
    return v > lim ? lim : (v < -lim ? -lim : v);
}

static void check_sample(const trms_msg_sample *s)
{
    int lim = dev.limit_mv;
    bool armed = (s->status & TRMS_STATUS_ARMED) != 0;
    fuzz_totals.samples++;
    CHECK(armed == dev.armed, "a SAMPLE's ARMED bit is not the device's state");
    CHECK(armed || (s->u_tail_mv == 0 && s->u_main_mv == 0), "a disarmed SAMPLE not at 0 V");
    CHECK(s->u_tail_mv <= lim && s->u_tail_mv >= -lim && s->u_main_mv <= lim &&
              s->u_main_mv >= -lim,
          "a SAMPLE's voltage beyond the limit");
    CHECK(s->u_tail_mv == out_tail && s->u_main_mv == out_main,
          "a SAMPLE's voltages are not those on the outputs");
    CHECK(!have_t || s->t_us >= last_t_us, "SAMPLE.t_us went back within a boot");
    have_t = true;
    last_t_us = s->t_us;
    bool range = reading.enc_yaw != lim64(reading.enc_yaw, INT32_LIMIT) ||
                 reading.enc_pitch != lim64(reading.enc_pitch, INT32_LIMIT) ||
                 reading.tacho_tail != lim64(reading.tacho_tail, INT16_LIMIT) ||
                 reading.tacho_main != lim64(reading.tacho_main, INT16_LIMIT);
    CHECK(range == ((s->status & TRMS_STATUS_SENSOR_RANGE) != 0),
          "SENSOR_RANGE does not say whether a reading was out of range");
    CHECK(s->enc_yaw == lim64(reading.enc_yaw, INT32_LIMIT) &&
              s->enc_pitch == lim64(reading.enc_pitch, INT32_LIMIT) &&
              s->tacho_tail == lim64(reading.tacho_tail, INT16_LIMIT) &&
              s->tacho_main == lim64(reading.tacho_main, INT16_LIMIT),
          "a reading not saturated to the wire's range");
    if (armed) {
        fuzz_totals.armed_samples++;
        if (!dev.cfg.lockstep)
            CHECK((int64_t)s->t_us - dev.last_feed_us < (int64_t)dev.watchdog_us,
                  "an armed free-run tick at or past the watchdog's expiry");
    }
    if (s->status & TRMS_STATUS_CLAMPED)
        fuzz_totals.clamped++;
    if (s->status & TRMS_STATUS_STALE)
        fuzz_totals.stale++;
    if (range)
        fuzz_totals.sensor_range++;
}

/* A frame the device sent, as a host's deframer delivered it. */
static void check_sent(const uint8_t *frame, size_t len)
{
    uint8_t type = frame[TRMS_TYPE_OFF];
    int payload = trms_payload_len(type, TRMS_ACCEPT_TO_HOST);
    CHECK(payload >= 0 && len == TRMS_MIN_FRAME + (size_t)payload,
          "a frame sent with other than its type's length");
    fuzz_totals.frames_out++;
    if (type == TRMS_MSG_SAMPLE) {
        trms_msg_sample s;
        trms_decode_sample(frame, &s);
        check_sample(&s);
    } else if (type == TRMS_MSG_NACK) {
        trms_msg_nack m;
        trms_decode_nack(frame, &m);
        CHECK(m.code >= TRMS_ERR_BAD_SESSION && m.code <= TRMS_ERR_STALE_SEQ,
              "a NACK with a code that no check gives");
        CHECK(trms_payload_len(m.ref_type, TRMS_ACCEPT_TO_DEVICE) >= 0,
              "a NACK of a type the device does not take");
        fuzz_totals.nacks++;
        fuzz_totals.nack_codes[m.code]++;
    } else if (type == TRMS_MSG_IDENTIFY) {
        trms_msg_identify m;
        trms_decode_identify(frame, &m);
        CHECK(m.result == TRMS_ERR_OK || m.session == 0, "a refusing IDENTIFY with a session");
    }
}

/* --- the HAL ------------------------------------------------------------------------------ */

int64_t hal_now_us(void) { return clock_us; }
void hal_deadline_set(int64_t due_us) { (void)due_us; }
void hal_deadline_clear(void) {}
void hal_watchdog_kick(void) {}
uint8_t hal_reset_cause(void) { return boot_cause; }
void hal_sensors_read(trms_reading *r) { *r = reading; }

void hal_outputs_tick(int16_t tail_mv, int16_t main_mv)
{
    int lim = dev.limit_mv;
    CHECK(dev.armed || (tail_mv == 0 && main_mv == 0), "an output not at 0 V while disarmed");
    CHECK((tail_mv == 0 && main_mv == 0) || outputs_live,
          "an output driven without an ARM since the last stop");
    CHECK(tail_mv <= lim && tail_mv >= -lim && main_mv <= lim && main_mv >= -lim,
          "an output beyond the voltage limit");
    out_tail = tail_mv;
    out_main = main_mv;
    fuzz_totals.ticks_run++;
}

void hal_outputs_off(void)
{
    if (fuzz_sabotage == FUZZ_SABOTAGE_OUTPUT)
        return;
    out_tail = out_main = 0;
    outputs_live = false;
}

void hal_outputs_start(void)
{
    CHECK(dev.armed, "outputs started while disarmed");
    outputs_live = true;
}

size_t hal_serial_read(uint8_t *buf, size_t cap)
{
    size_t n = rx_left < cap ? rx_left : cap;
    if (n > rx_chunk)
        n = rx_chunk;
    if (n == 0)
        return 0;
    memcpy(buf, rx_data, n);
    rx_data += n;
    rx_left -= n;
    return n;
}

void hal_serial_write(const uint8_t *data, size_t n)
{
    CHECK(n >= 1 && n <= TRMS_MAX_WIRE && n - 1 <= TRMS_MAX_ENCODED,
          "a write longer than one frame (TRMS_MAX_ENCODED and its delimiter)");
    CHECK(data[n - 1] == 0, "a write that does not end with the delimiter");
    if (fuzz_sabotage == FUZZ_SABOTAGE_ASAN) {
        uint8_t *copy = malloc(n);
        memcpy(copy, data, n);
        volatile uint8_t past = copy[n];
        (void)past;
        free(copy);
    } else if (fuzz_sabotage == FUZZ_SABOTAGE_UBSAN) {
        volatile int32_t big = INT32_MAX;
        big = big + (int32_t)n;
    }
    for (size_t i = 0; i < n; i++) {
        CHECK(i == n - 1 || data[i] != 0, "a 0x00 inside a frame");
        size_t len = trms_deframer_push(&host_rx, data[i]);
        if (len)
            check_sent(host_rx.buf, len);
    }
    const trms_counters *c = &host_rx.counters;
    CHECK(c->cobs == 0 && c->length == 0 && c->crc == 0 && c->unknown == 0 && c->overflow == 0,
          "the device sent a frame that a host drops");
    if (n > 1)
        CHECK(c->frames == ++frames_sent, "a write that is not one frame");
}

/* --- the input ---------------------------------------------------------------------------- */

typedef struct {
    const uint8_t *p;
    size_t n, i;
} reader;

static uint8_t get8(reader *r) { return r->i < r->n ? r->p[r->i++] : 0; }
static uint16_t get16(reader *r)
{
    uint16_t lo = get8(r);
    return (uint16_t)(lo | (uint16_t)get8(r) << 8);
}
static uint32_t get32(reader *r)
{
    uint32_t lo = get16(r);
    return lo | (uint32_t)get16(r) << 16;
}

/* A reading chosen by a selector: small, at or past the wire's range, or the extremes. */
static int64_t pick_reading(reader *r, bool tacho)
{
    uint8_t s = get8(r);
    int64_t wire = tacho ? INT16_LIMIT : INT32_LIMIT;
    switch (s & 7u) {
    case 0:
        return (int64_t)(s >> 3) - 16;
    case 1:
        return wire;
    case 2:
        return -wire;
    case 3:
        return wire + 1;
    case 4:
        return -wire - 1;
    case 5:
        return tacho ? INT32_MAX : INT64_MAX;
    case 6:
        return tacho ? INT32_MIN : INT64_MIN;
    default: {
        int32_t v = (int32_t)get32(r);
        return tacho ? v : (int64_t)v * (1 + (s >> 3));
    }
    }
}

static void deliver(const uint8_t *p, size_t n, bool via_service, size_t chunk)
{
    fuzz_totals.bytes_in += n;
    if (!via_service) {
        trms_dev_receive(&dev, p, n, clock_us);
        return;
    }
    rx_data = p;
    rx_left = n;
    rx_chunk = chunk;
    trms_bridge_service(&dev);
    CHECK(rx_left == 0, "trms_bridge_service left received bytes unread");
}

/* What the bench knows, put into a frame body (only where the body has those bytes). */
static void fix_body(uint8_t *body, size_t len, uint8_t flags)
{
    uint8_t type = body[TRMS_TYPE_OFF];
    size_t session_off = 0;
    if (type == TRMS_MSG_CONFIGURE)
        session_off = TRMS_CONFIGURE_SESSION_OFF;
    else if (type == TRMS_MSG_ARM)
        session_off = TRMS_ARM_SESSION_OFF;
    else if (type == TRMS_MSG_COMMAND)
        session_off = TRMS_COMMAND_SESSION_OFF;
    if ((flags & FUZZ_FIX_SESSION) && session_off && session_off + 4 <= len)
        trms_put_u32(body + session_off, dev.session);
    if (type == TRMS_MSG_COMMAND) {
        if ((flags & FUZZ_FIX_REF) && TRMS_COMMAND_SAMPLE_REF_OFF + 2 <= len)
            trms_put_u16(body + TRMS_COMMAND_SAMPLE_REF_OFF, (uint16_t)dev.last_sample_seq);
        if ((flags & FUZZ_FIX_SEQ) && TRMS_SEQ_OFF + 2 <= len)
            trms_put_u16(body + TRMS_SEQ_OFF, (uint16_t)(dev.cmd_seq + 1u));
    }
    if (type == TRMS_MSG_HELLO && (flags & FUZZ_FIX_HELLO) && TRMS_HELLO_FRAME_LEN - 4 <= len) {
        body[TRMS_HELLO_PROTO_MAJOR_OFF] = TRMS_PROTOCOL_MAJOR;
        body[TRMS_HELLO_PROTO_MINOR_OFF] = TRMS_PROTOCOL_MINOR;
        trms_put_u32(body + TRMS_HELLO_SCHEMA_HASH_OFF, TRMS_SCHEMA_HASH);
    }
}

static void op_frame(reader *r, bool via_service)
{
    uint8_t body[FUZZ_BODY_MAX + TRMS_CRC_LEN];
    uint8_t wire[FUZZ_BODY_MAX + TRMS_CRC_LEN + 4];
    uint8_t flags = get8(r), n = get8(r);
    uint8_t type = get8(r);
    int payload = trms_payload_len(type, TRMS_ACCEPT_ALL);
    size_t len = (flags & FUZZ_FIX_LENGTH) && payload >= 0 ? TRMS_HEADER_LEN + (size_t)payload
                                                            : n % (FUZZ_BODY_MAX + 1u);
    if (len == 0) {
        deliver(wire, trms_frame_encode(body, 0, wire), via_service, TRMS_MAX_WIRE);
        return;
    }
    body[0] = type;
    for (size_t i = 1; i < len; i++)
        body[i] = get8(r);
    fix_body(body, len, flags);
    deliver(wire, trms_frame_encode(body, len, wire), via_service, TRMS_MAX_WIRE);
}

static void op_command(reader *r, bool via_service)
{
    uint8_t wire[TRMS_MAX_WIRE];
    uint8_t flags = get8(r);
    trms_msg_command m;
    uint16_t back = (uint16_t)((flags >> 1) & 3u);
    m.seq = flags & 0x08u ? (uint16_t)(dev.cmd_seq - back) : (uint16_t)(dev.cmd_seq + 1u + back);
    m.sample_ref = (uint16_t)dev.last_sample_seq;
    if (flags & 0x01u)
        m.sample_ref = (uint16_t)(m.sample_ref - 1u - ((flags >> 4) & 3u));
    m.session = flags & 0x40u ? dev.session + 1u : dev.session;
    m.u_tail_mv = (int16_t)get16(r);
    m.u_main_mv = (int16_t)get16(r);
    deliver(wire, trms_encode_command(&m, wire), via_service, TRMS_MAX_WIRE);
}

/* --- after every operation ------------------------------------------------------------------ */

static void forget_boot(void)
{
    const trms_counters *c = &dev.rx.counters;
    fuzz_totals.frames_ok += c->frames;
    fuzz_totals.err_cobs += c->cobs;
    fuzz_totals.err_length += c->length;
    fuzz_totals.err_crc += c->crc;
    fuzz_totals.err_unknown += c->unknown;
    fuzz_totals.err_overflow += c->overflow;
    fuzz_totals.slips += dev.slips;
    fuzz_totals.skipped += dev.skipped_ticks;
}

static void check_state(void)
{
    const trms_counters *c = &dev.rx.counters;
    int64_t due;
    if (fuzz_sabotage == FUZZ_SABOTAGE_COUNTER && seen.frames > 0)
        dev.rx.counters.frames = seen.frames - 1;
    CHECK(dev.armed || (out_tail == 0 && out_main == 0), "the outputs not at 0 V while disarmed");
    CHECK(c->frames >= seen.frames && c->cobs >= seen.cobs && c->length >= seen.length &&
              c->crc >= seen.crc && c->unknown >= seen.unknown && c->overflow >= seen.overflow,
          "a receive counter went back");
    CHECK(dev.nacks >= seen_nacks && dev.stale_ticks >= seen_stale && dev.slips >= seen_slips &&
              dev.skipped_ticks >= seen_skipped,
          "nacks, stale_ticks, slips or skipped ticks went back");
    if (trms_dev_next_deadline(&dev, &due))
        CHECK(due > dev.boot_us + dev.now, "a deadline not after the device's present");
    if ((dev.faults & TRMS_FAULT_WATCHDOG) && !(seen_faults & TRMS_FAULT_WATCHDOG))
        fuzz_totals.expiries++;
    seen = *c;
    seen_nacks = dev.nacks;
    seen_stale = dev.stale_ticks;
    seen_slips = dev.slips;
    seen_skipped = dev.skipped_ticks;
    seen_faults = dev.faults;
}

static void boot(uint8_t cause)
{
    boot_cause = cause % 5u;
    out_tail = 0x1234;  /* the outputs at power-on are anything: the boot must drive 0 V */
    out_main = -0x1234;
    outputs_live = false;
    have_t = false;
    seen = (trms_counters){0, 0, 0, 0, 0, 0};
    seen_nacks = seen_stale = seen_slips = seen_skipped = 0;
    seen_faults = 0;
    trms_bridge_boot(&dev);
    fuzz_totals.boots++;
    check_state();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const uint32_t periods[4][2] = {
        {1000, 1000}, {100, TRMS_MAX_TICK_PERIOD_US}, {2000, 20000}, {500, 500}};
    static const uint16_t max_mv[4] = {24000, 32767, 1, 10000};
    reader r = {data, size, 0};
    input = data;
    input_size = size;
    uint8_t h0 = get8(&r), h1 = get8(&r);
    bool via_service = (h0 & 0x80u) != 0;
    trms_dev_config cfg;
    trms_dev_config_default(&cfg);
    cfg.lockstep = (h0 & 1u) != 0;
    cfg.late = (uint8_t)(((h0 >> 1) & 3u) % 3u);
    cfg.min_tick_period_us = periods[(h0 >> 3) & 3u][0];
    cfg.max_tick_period_us = periods[(h0 >> 3) & 3u][1];
    cfg.max_mv = max_mv[(h0 >> 5) & 3u];
    cfg.firmware_version = 0x000100u;
    cfg.device_uid = 0x5a5a5a5a5a5a5a5aull;
    cfg.counts_per_rev = 4096;
    cfg.tacho_nrad_s_per_count = 1000000;
    memset(&dev, 0xa5, sizeof dev);  /* what init and boot leave unset shows as garbage */
    CHECK(trms_dev_init(&dev, &cfg) == TRMS_CONFIG_OK, "the bench's configuration refused");
    clock_us = (int64_t)h1 << 32;
    reading = (trms_reading){0, 0, 0, 0};
    trms_deframer_init(&host_rx, TRMS_ACCEPT_TO_HOST);
    frames_sent = 0;
    outputs_live = false;
    /* Not yet booted: the device takes nothing, sends nothing and asks for no deadline. */
    int64_t due;
    trms_dev_receive(&dev, data, size, clock_us);
    trms_dev_poll(&dev, clock_us);
    CHECK(!trms_dev_next_deadline(&dev, &due) && host_rx.counters.frames == 0 && !outputs_live,
          "a device that has not booted acted");
    boot(h1);
    fuzz_totals.inputs++;

    unsigned polls = 0;
    uint64_t ticks_before = fuzz_totals.ticks_run;
    while (r.i < r.n && fuzz_totals.ticks_run - ticks_before < FUZZ_TICK_BUDGET) {
        uint8_t op = (uint8_t)(get8(&r) % FUZZ_OP_COUNT);
        switch (op) {
        case FUZZ_OP_RAW:
        case FUZZ_OP_SERVICE: {
            size_t chunk = op == FUZZ_OP_SERVICE ? get8(&r) % TRMS_MAX_WIRE + 1u : 0;
            size_t n = get8(&r);
            if (n > r.n - r.i)
                n = r.n - r.i;
            r.i += n;
            deliver(r.p + r.i - n, n, op == FUZZ_OP_SERVICE, chunk);
            break;
        }
        case FUZZ_OP_FRAME:
            op_frame(&r, via_service);
            break;
        case FUZZ_OP_ADVANCE:
            clock_us += (int64_t)get8(&r) * 16;
            break;
        case FUZZ_OP_LEAP:
            clock_us += (int64_t)get16(&r) * 16;
            break;
        case FUZZ_OP_TO_DEADLINE: {
            int64_t due;
            int8_t jitter = (int8_t)get8(&r);
            if (trms_dev_next_deadline(&dev, &due) && due + jitter > clock_us)
                clock_us = due + jitter;
            trms_dev_poll(&dev, clock_us);
            break;
        }
        case FUZZ_OP_POLL:
            if (polls++ & 1u)
                deliver(NULL, 0, true, 0);
            else
                trms_dev_poll(&dev, clock_us);
            break;
        case FUZZ_OP_READINGS:
            reading.enc_yaw = pick_reading(&r, false);
            reading.enc_pitch = pick_reading(&r, false);
            reading.tacho_tail = (int32_t)pick_reading(&r, true);
            reading.tacho_main = (int32_t)pick_reading(&r, true);
            break;
        case FUZZ_OP_BOOT:
            forget_boot();
            boot(get8(&r));
            break;
        case FUZZ_OP_REWIND:
            clock_us -= get8(&r);
            break;
        default:
            op_command(&r, via_service);
            break;
        }
        check_state();
    }
    forget_boot();
    return 0;
}
