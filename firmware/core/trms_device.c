/* The device state machine (docs/protocol.md §7-§9), mirroring trms_link/device.py line for
 * line: the same checks in the same order, the same counters, the same times. */
#include "trms_device.h"

#include "hal.h"
#include "trms_msg.h"

#define INT32_LIMIT 0x7fffffffL  /* the wire's int32 range is +-(2^31 - 1): -2^31 is never sent */
#define INT16_LIMIT 0x7fff

void trms_dev_config_default(trms_dev_config *cfg)
{
    cfg->lockstep = false;
    cfg->late = TRMS_LATE_SKIP;
    cfg->proto_major = TRMS_PROTOCOL_MAJOR;
    cfg->proto_minor = TRMS_PROTOCOL_MINOR;
    cfg->schema_hash = TRMS_SCHEMA_HASH;
    cfg->firmware_version = 0;
    cfg->device_uid = 0;
    cfg->min_tick_period_us = 100;
    cfg->max_tick_period_us = TRMS_MAX_TICK_PERIOD_US;
    cfg->counts_per_rev = 0;
    cfg->tacho_nrad_s_per_count = 0;
    cfg->max_mv = 0;
}

trms_config_error trms_dev_init(trms_dev *d, const trms_dev_config *cfg)
{
    if (cfg->counts_per_rev == 0)
        return TRMS_CONFIG_BAD_ENCODER;
    if (cfg->tacho_nrad_s_per_count == 0)
        return TRMS_CONFIG_BAD_TACHO;
    if (!(0 < cfg->min_tick_period_us && cfg->min_tick_period_us <= cfg->max_tick_period_us &&
          cfg->max_tick_period_us <= TRMS_MAX_TICK_PERIOD_US))
        return TRMS_CONFIG_BAD_TICK_PERIODS;
    if (cfg->max_mv == 0 || cfg->max_mv > INT16_LIMIT)
        return TRMS_CONFIG_BAD_VOLTAGE;
    if (cfg->late > TRMS_LATE_BURST)
        return TRMS_CONFIG_BAD_LATE;
    d->cfg = *cfg;
    uint32_t period = TRMS_DEFAULT_TICK_PERIOD_US;
    if (period < cfg->min_tick_period_us)
        period = cfg->min_tick_period_us;
    if (period > cfg->max_tick_period_us)
        period = cfg->max_tick_period_us;
    d->default_period_us = period;
    d->booted = false;
    return TRMS_CONFIG_OK;
}

static uint32_t default_watchdog_us(uint32_t period_us)
{
    uint64_t ticks = (uint64_t)TRMS_DEFAULT_WATCHDOG_TICKS * period_us;
    return ticks > TRMS_DEFAULT_WATCHDOG_MIN_US ? (uint32_t)ticks : TRMS_DEFAULT_WATCHDOG_MIN_US;
}

static bool seq_newer(uint16_t a, uint16_t b)
{
    return a != b && (uint16_t)(a - b) < 0x8000u;
}

/* --- sending ---------------------------------------------------------------------------- */

static uint16_t next_seq(trms_dev *d)
{
    return d->tx_seq++;
}

static uint16_t status_bits(const trms_dev *d)
{
    uint16_t bits = d->streaming ? TRMS_STATUS_CONFIGURED : 0;
    if (d->armed)
        bits |= TRMS_STATUS_ARMED;
    if (d->faults) {
        bits |= TRMS_STATUS_FAULT;
        if (d->faults & TRMS_FAULT_WATCHDOG)
            bits |= TRMS_STATUS_WATCHDOG;
    }
    if (d->cfg.lockstep)
        bits |= TRMS_STATUS_LOCKSTEP;
    return bits;
}

static void send_identify(trms_dev *d, uint8_t result, uint32_t session)
{
    uint8_t wire[TRMS_MAX_WIRE];
    trms_msg_identify m;
    m.seq = next_seq(d);
    m.result = result;
    m.proto_major = d->cfg.proto_major;
    m.proto_minor = d->cfg.proto_minor;
    m.schema_hash = d->cfg.schema_hash;
    m.firmware_version = d->cfg.firmware_version;
    m.device_uid = d->cfg.device_uid;
    m.reset_cause = d->reset_cause;
    m.state = d->state;
    m.faults = d->faults;
    m.min_tick_period_us = d->cfg.min_tick_period_us;
    m.max_tick_period_us = d->cfg.max_tick_period_us;
    m.session = session;
    hal_serial_write(wire, trms_encode_identify(&m, wire));
}

static void send_status(trms_dev *d)
{
    uint8_t wire[TRMS_MAX_WIRE];
    const trms_counters *c = &d->rx.counters;
    trms_msg_status m;
    m.seq = next_seq(d);
    m.state = d->state;
    m.faults = d->faults;
    m.status = status_bits(d);
    m.session = d->session;
    m.ticks = d->tick;
    m.rx_frames = c->frames;
    m.err_cobs = c->cobs;
    m.err_length = c->length;
    m.err_crc = c->crc;
    m.err_unknown = c->unknown;
    m.err_overflow = c->overflow;
    m.nacks = d->nacks;
    m.stale_ticks = d->stale_ticks;
    hal_serial_write(wire, trms_encode_status(&m, wire));
}

static void send_ack(trms_dev *d, uint8_t ref_type, uint16_t ref_seq)
{
    uint8_t wire[TRMS_MAX_WIRE];
    trms_msg_ack m;
    m.seq = next_seq(d);
    m.ref_type = ref_type;
    m.ref_seq = ref_seq;
    hal_serial_write(wire, trms_encode_ack(&m, wire));
}

static void send_nack(trms_dev *d, uint8_t ref_type, uint16_t ref_seq, uint8_t code)
{
    uint8_t wire[TRMS_MAX_WIRE];
    trms_msg_nack m;
    d->nacks++;
    m.seq = next_seq(d);
    m.ref_type = ref_type;
    m.ref_seq = ref_seq;
    m.code = code;
    hal_serial_write(wire, trms_encode_nack(&m, wire));
}

/* --- session ---------------------------------------------------------------------------- */

static int64_t max64(int64_t a, int64_t b)
{
    return a > b ? a : b;
}

/* Open session (0: none), unconfigured and disarmed; streaming stops. */
static void close_session(trms_dev *d, uint32_t session)
{
    d->session = session;
    d->state = session ? TRMS_STATE_OPEN : TRMS_STATE_IDLE;
    d->armed = false;
    d->streaming = false;
    d->tick = 0;
    d->t_next_us = max64(d->t_next_us, d->now);
    d->wall_next_us = d->now;
    d->last_feed_us = d->now;
    d->last_sample_seq = -1;
    d->cmd_seq = 0;
    d->cmd_tail_mv = d->cmd_main_mv = 0;
    d->new_cmd = false;
    d->out_tail_mv = d->out_main_mv = 0;
    hal_outputs_off();
}

static void disarm(trms_dev *d, int64_t now)
{
    d->armed = false;
    d->cmd_tail_mv = d->cmd_main_mv = 0;
    if (d->state == TRMS_STATE_ARMED)
        d->state = TRMS_STATE_READY;
    d->wall_next_us = now + d->period_us;
    hal_outputs_off();
}

static bool session_ok(const trms_dev *d, uint32_t session)
{
    return d->session != 0 && session == d->session;
}

/* --- ticks ------------------------------------------------------------------------------ */

static int16_t clamp16(int16_t v, int16_t lim)
{
    return v > lim ? lim : (v < -lim ? (int16_t)-lim : v);
}

static int32_t saturate32(int64_t v, bool *range)
{
    if (v > INT32_LIMIT || v < -INT32_LIMIT) {
        *range = true;
        return v > 0 ? (int32_t)INT32_LIMIT : (int32_t)-INT32_LIMIT;
    }
    return (int32_t)v;
}

static int16_t saturate16(int32_t v, bool *range)
{
    if (v > INT16_LIMIT || v < -INT16_LIMIT) {
        *range = true;
        return v > 0 ? (int16_t)INT16_LIMIT : (int16_t)-INT16_LIMIT;
    }
    return (int16_t)v;
}

/* One tick (§7.1 steps 2-4; the watchdog, step 1, is the caller's). */
static void tick_once(trms_dev *d)
{
    uint8_t wire[TRMS_MAX_WIRE];
    trms_msg_sample s;
    trms_reading r;
    bool range = false;
    uint16_t status = status_bits(d);
    int16_t ut = 0, um = 0;
    if (d->armed) {
        int16_t lim = (int16_t)d->limit_mv;
        ut = d->cmd_tail_mv;
        um = d->cmd_main_mv;
        if (ut > lim || ut < -lim || um > lim || um < -lim) {
            status |= TRMS_STATUS_CLAMPED;
            ut = clamp16(ut, lim);
            um = clamp16(um, lim);
        }
        if (!d->new_cmd) {
            status |= TRMS_STATUS_STALE;
            d->stale_ticks++;
        }
    }
    d->new_cmd = false;
    d->out_tail_mv = ut;
    d->out_main_mv = um;
    hal_outputs_tick(ut, um);
    hal_sensors_read(&r);
    s.seq = (uint16_t)d->tick;
    s.t_us = (uint64_t)d->t_next_us;
    s.cmd_seq = d->cmd_seq;
    s.u_tail_mv = ut;
    s.u_main_mv = um;
    s.enc_yaw = saturate32(r.enc_yaw, &range);
    s.enc_pitch = saturate32(r.enc_pitch, &range);
    s.tacho_tail = saturate16(r.tacho_tail, &range);
    s.tacho_main = saturate16(r.tacho_main, &range);
    s.status = range ? (uint16_t)(status | TRMS_STATUS_SENSOR_RANGE) : status;
    hal_serial_write(wire, trms_encode_sample(&s, wire));
    d->last_sample_seq = s.seq;
    d->tick++;
    d->t_next_us += d->period_us;
}

/* Watchdog expiry: the fault latched, disarmed, reported once in a STATUS (§9). */
static void expire(trms_dev *d, int64_t now)
{
    d->faults |= TRMS_FAULT_WATCHDOG;
    disarm(d, now);
    send_status(d);
}

static void run_due(trms_dev *d, int64_t now)
{
    if (!d->streaming)
        return;
    if (!d->cfg.lockstep) {
        int64_t behind = now - d->t_next_us;
        if (d->cfg.late == TRMS_LATE_SLIP && behind >= (int64_t)(d->period_us / 2)) {
            d->slips++;
            d->slipped_us += behind;
            d->t_next_us = now;
        } else if (d->cfg.late == TRMS_LATE_SKIP && behind >= (int64_t)d->period_us) {
            int64_t skipped = behind / d->period_us;  /* boundaries before the latest */
            d->tick += (uint32_t)skipped;
            d->skipped_ticks += (uint32_t)skipped;
            d->t_next_us += skipped * d->period_us;
        }
        while (d->t_next_us <= now) {
            if (d->armed && d->t_next_us - d->last_feed_us >= d->watchdog_us)
                expire(d, d->t_next_us);
            tick_once(d);
        }
    } else if (d->armed) {
        if (now - d->last_feed_us >= d->watchdog_us) {
            expire(d, now);
            tick_once(d);
        }
    } else {
        while (d->wall_next_us <= now) {
            tick_once(d);
            d->wall_next_us += d->period_us;
        }
    }
}

/* --- messages --------------------------------------------------------------------------- */

static void on_command(trms_dev *d, const trms_msg_command *m, int64_t now)
{
    if (!session_ok(d, m->session)) {
        send_nack(d, TRMS_MSG_COMMAND, m->seq, TRMS_ERR_BAD_SESSION);
    } else if (!d->armed) {
        send_nack(d, TRMS_MSG_COMMAND, m->seq,
                  d->faults ? TRMS_ERR_FAULT_LATCHED : TRMS_ERR_BAD_STATE);
    } else if (!seq_newer(m->seq, d->cmd_seq)) {
        send_nack(d, TRMS_MSG_COMMAND, m->seq, TRMS_ERR_STALE_SEQ);
    } else {
        d->cmd_seq = m->seq;
        d->cmd_tail_mv = m->u_tail_mv;
        d->cmd_main_mv = m->u_main_mv;
        d->new_cmd = true;
        d->last_feed_us = now;
        if (d->cfg.lockstep && (int32_t)m->sample_ref == d->last_sample_seq) {
            tick_once(d);
            d->wall_next_us = now + d->period_us;
        }
    }
}

static void on_hello(trms_dev *d, const trms_msg_hello *m)
{
    uint8_t result;
    if (m->proto_major != d->cfg.proto_major)
        result = TRMS_ERR_VERSION_MISMATCH;
    else if (m->proto_minor == d->cfg.proto_minor && m->schema_hash != d->cfg.schema_hash)
        result = TRMS_ERR_SCHEMA_MISMATCH;
    else if (m->session == 0)
        result = TRMS_ERR_BAD_VALUE;
    else
        result = TRMS_ERR_OK;
    if (result == TRMS_ERR_OK)
        close_session(d, m->session);
    send_identify(d, result, result == TRMS_ERR_OK ? m->session : 0);
}

static void on_configure(trms_dev *d, const trms_msg_configure *m, int64_t now)
{
    uint8_t wire[TRMS_MAX_WIRE];
    trms_msg_config_report r;
    if (!session_ok(d, m->session)) {
        send_nack(d, TRMS_MSG_CONFIGURE, m->seq, TRMS_ERR_BAD_SESSION);
        return;
    }
    if (d->armed) {
        send_nack(d, TRMS_MSG_CONFIGURE, m->seq, TRMS_ERR_BAD_STATE);
        return;
    }
    uint32_t period = m->tick_period_us ? m->tick_period_us : d->default_period_us;
    uint32_t watchdog = m->watchdog_us ? m->watchdog_us : default_watchdog_us(period);
    if (period < d->cfg.min_tick_period_us || period > d->cfg.max_tick_period_us ||
        watchdog < (uint64_t)TRMS_MIN_WATCHDOG_TICKS * period || watchdog > TRMS_MAX_WATCHDOG_US) {
        send_nack(d, TRMS_MSG_CONFIGURE, m->seq, TRMS_ERR_BAD_VALUE);
        return;
    }
    d->period_us = period;
    d->watchdog_us = watchdog;
    uint16_t limit = m->voltage_limit_mv ? m->voltage_limit_mv : d->cfg.max_mv;
    d->limit_mv = limit < d->cfg.max_mv ? limit : d->cfg.max_mv;
    d->state = TRMS_STATE_READY;
    r.seq = next_seq(d);
    r.session = d->session;
    r.tick_period_us = period;
    r.watchdog_us = watchdog;
    r.voltage_limit_mv = d->limit_mv;
    r.mode = d->cfg.lockstep ? TRMS_MODE_LOCKSTEP : TRMS_MODE_FREE_RUN;
    r.delay_ticks = TRMS_DELAY_TICKS;
    r.enc_yaw_counts_per_rev = r.enc_pitch_counts_per_rev = d->cfg.counts_per_rev;
    r.tacho_tail_nrad_s_per_count = r.tacho_main_nrad_s_per_count =
        d->cfg.tacho_nrad_s_per_count;
    hal_serial_write(wire, trms_encode_config_report(&r, wire));
    /* The tick clock (re)starts now; a lockstep device's simulated time never goes back. */
    d->t_next_us = d->cfg.lockstep ? max64(now, d->t_next_us) : now;
    d->wall_next_us = now + period;
    d->streaming = true;
    tick_once(d);
}

static void on_arm(trms_dev *d, const trms_msg_arm *m, int64_t now)
{
    if (!session_ok(d, m->session)) {
        send_nack(d, TRMS_MSG_ARM, m->seq, TRMS_ERR_BAD_SESSION);
    } else if (d->state == TRMS_STATE_OPEN) {
        send_nack(d, TRMS_MSG_ARM, m->seq, TRMS_ERR_NOT_CONFIGURED);
    } else if (d->armed) {
        send_ack(d, TRMS_MSG_ARM, m->seq);
    } else if (d->faults && !(m->flags & TRMS_ARM_CLEAR_FAULTS)) {
        send_nack(d, TRMS_MSG_ARM, m->seq, TRMS_ERR_FAULT_LATCHED);
    } else {
        if (m->flags & TRMS_ARM_CLEAR_FAULTS)
            d->faults = 0;
        d->armed = true;
        d->state = TRMS_STATE_ARMED;
        hal_outputs_start();
        d->cmd_seq = m->seq;
        d->cmd_tail_mv = d->cmd_main_mv = 0;
        d->new_cmd = false;
        d->last_feed_us = now;
        send_ack(d, TRMS_MSG_ARM, m->seq);
    }
}

static void on_frame(trms_dev *d, const uint8_t *frame, int64_t now)
{
    uint8_t wire[TRMS_MAX_WIRE];
    switch (frame[TRMS_TYPE_OFF]) {
    case TRMS_MSG_COMMAND: {
        trms_msg_command m;
        trms_decode_command(frame, &m);
        on_command(d, &m, now);
        break;
    }
    case TRMS_MSG_HELLO: {
        trms_msg_hello m;
        trms_decode_hello(frame, &m);
        on_hello(d, &m);
        break;
    }
    case TRMS_MSG_CONFIGURE: {
        trms_msg_configure m;
        trms_decode_configure(frame, &m);
        on_configure(d, &m, now);
        break;
    }
    case TRMS_MSG_ARM: {
        trms_msg_arm m;
        trms_decode_arm(frame, &m);
        on_arm(d, &m, now);
        break;
    }
    case TRMS_MSG_DISARM: {
        trms_msg_disarm m;
        trms_decode_disarm(frame, &m);
        disarm(d, now);
        send_ack(d, TRMS_MSG_DISARM, m.seq);
        break;
    }
    case TRMS_MSG_PING: {
        trms_msg_ping m;
        trms_msg_pong p;
        trms_decode_ping(frame, &m);
        p.seq = next_seq(d);
        p.nonce = m.nonce;
        p.t_us = (uint64_t)now;
        hal_serial_write(wire, trms_encode_pong(&p, wire));
        break;
    }
    case TRMS_MSG_GET_STATUS:
        send_status(d);
        break;
    default:  /* the deframer delivers the host to device types only */
        break;
    }
}

/* --- entry points ----------------------------------------------------------------------- */

/* Device time of the caller's now_us: µs since boot, never going back. */
static int64_t clock_at(trms_dev *d, int64_t now_us)
{
    int64_t now = now_us - d->boot_us;
    if (now > d->now)
        d->now = now;
    return d->now;
}

void trms_dev_boot(trms_dev *d, int64_t now_us, uint8_t reset_cause)
{
    static const uint8_t delimiter = 0;
    d->booted = true;
    d->boot_us = now_us;
    d->now = 0;
    d->reset_cause = reset_cause;
    trms_deframer_init(&d->rx, TRMS_ACCEPT_TO_DEVICE);
    d->tx_seq = 0;
    d->session = 0;
    d->state = TRMS_STATE_IDLE;
    d->faults = 0;
    d->nacks = 0;
    d->stale_ticks = 0;
    d->period_us = d->default_period_us;
    d->watchdog_us = default_watchdog_us(d->period_us);
    d->limit_mv = d->cfg.max_mv;
    d->t_next_us = 0;
    d->slips = 0;
    d->slipped_us = 0;
    d->skipped_ticks = 0;
    close_session(d, 0);
    hal_serial_write(&delimiter, 1);
    send_identify(d, TRMS_ERR_OK, 0);
}

void trms_dev_receive(trms_dev *d, const uint8_t *data, size_t n, int64_t now_us)
{
    if (!d->booted)
        return;
    int64_t now = clock_at(d, now_us);
    run_due(d, now);
    for (size_t i = 0; i < n; i++) {
        size_t len = trms_deframer_push(&d->rx, data[i]);
        if (len)
            on_frame(d, d->rx.buf, now);
    }
}

void trms_dev_poll(trms_dev *d, int64_t now_us)
{
    if (!d->booted)
        return;
    run_due(d, clock_at(d, now_us));
}

bool trms_dev_next_deadline(const trms_dev *d, int64_t *due_us)
{
    int64_t due;
    if (!d->booted || !d->streaming)
        return false;
    if (!d->cfg.lockstep)
        due = d->t_next_us;
    else if (d->armed)
        due = d->last_feed_us + d->watchdog_us;
    else
        due = d->wall_next_us;
    *due_us = d->boot_us + due;
    return true;
}
