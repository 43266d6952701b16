/* The own fuzz driver: generates random and mutated streams in the input format of
 * fuzz_device.h and runs each through LLVMFuzzerTestOneInput (fuzz_device.c), built with
 * -fsanitize=address,undefined -fno-sanitize-recover=all (fuzz.mk), so it needs no libFuzzer.
 * It also writes the libFuzzer seed corpus.
 *
 *   fuzz_device [--streams N] [--seed S]    N streams (default 20000) from seed S (default 1)
 *   fuzz_device --seeds DIR VECTORS_JSON    the seed corpus: every golden vector's wire
 *                                           bytes and frame, after a handshake, and generated
 *                                           scenarios
 *   fuzz_device --run FILE...               run these inputs (a corpus, a crash file)
 *   fuzz_device --sabotage WHAT ...         plant a defect (counter, output, asan, ubsan):
 *                                           the run must report it
 *
 * The streams, one kind drawn per stream:
 *   - random: random bytes, read as a program (8 %);
 *   - noise: a valid handshake, then random bytes on the wire with and without delimiters,
 *     in chunks, as time passes (8 %);
 *   - lengths: a handshake, configure and arm, then every message type (the 14 of the
 *     protocol and unknown ones) at wrong lengths (empty, header only, one short, one long,
 *     the longest frame, one past it), each with a valid CRC (4 %);
 *   - scenario: a host's session (HELLO, CONFIGURE, ARM, a COMMAND per tick, PING,
 *     GET_STATUS, DISARM, re-ARM, new sessions, reboots, long silences past the watchdog,
 *     readings out of range, the clock going back), in which a share of the frames is
 *     mutated: on the wire (flipped bits, cut, duplicated or inserted bytes, a delimiter lost
 *     or doubled, a frame cut short or run past the longest) or in the body with the CRC
 *     made valid again (a wrong length, another type, a field set to an extreme or
 *     out-of-range value) (80 %).
 * On success it prints what the streams reached (the device's answers, faults and counters)
 * and "no finding"; a finding aborts with the input in hex.
 */
#define _POSIX_C_SOURCE 199309L

#include <inttypes.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fuzz_device.h"
#include "trms_frame.h"
#include "trms_msg.h"

#define STREAM_CAP 8192u
#define SESSION_OF_VECTORS 0x1234abcdu

/* --- the message table, from the generated field lists ------------------------------------ */

typedef struct {
    uint8_t off, size;
} field;

typedef struct {
    uint8_t id;
    uint8_t body_len;   /* type, seq, payload */
    field f[16];        /* ended by size 0 */
} msg_info;

#define FIELD_SIZE_u8 1
#define FIELD_SIZE_u16 2
#define FIELD_SIZE_u32 4
#define FIELD_SIZE_u64 8
#define FIELD_SIZE_i16 2
#define FIELD_SIZE_i32 4
#define INFO_FIELD(name, type, off) {off, FIELD_SIZE_##type},
#define INFO(NAME, name, id, dir) \
    {id, TRMS_##NAME##_FRAME_LEN - TRMS_CRC_LEN, {TRMS_##NAME##_FIELDS(INFO_FIELD){0, 0}}},
static const msg_info messages[] = {TRMS_MESSAGES(INFO)};
#undef INFO
#define N_MESSAGES (sizeof messages / sizeof messages[0])

/* --- randomness --------------------------------------------------------------------------- */

static uint64_t rng;

static uint64_t rnd(void)  /* splitmix64 */
{
    uint64_t z = (rng += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

static uint32_t below(uint32_t n) { return (uint32_t)(rnd() % n); }
static bool chance(unsigned percent) { return below(100) < percent; }

/* --- streams ------------------------------------------------------------------------------ */

typedef struct {
    uint8_t b[STREAM_CAP];
    size_t n;
} stream;

static void put8(stream *s, uint32_t v)
{
    if (s->n < STREAM_CAP)
        s->b[s->n++] = (uint8_t)v;
}
static void put16(stream *s, uint32_t v)
{
    put8(s, v);
    put8(s, v >> 8);
}
static void put_bytes(stream *s, const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n; i++)
        put8(s, p[i]);
}

/* A host's session as the driver scripts it. */
typedef struct {
    stream *s;
    uint32_t session;
    uint16_t seq;
    unsigned mutate;    /* percent of frames mutated */
    bool lockstep;
    uint32_t min_period, max_period;  /* the device's, as the header chose them */
} host;

/* The header, and what the host knows of it. */
static void header(stream *s, host *h, bool lockstep)
{
    static const uint32_t periods[4][2] = {  /* as fuzz_device.c */
        {1000, 1000}, {100, 1000000}, {2000, 20000}, {500, 500}};
    uint32_t h0 = ((uint32_t)rnd() & 0xfeu) | (lockstep ? 1u : 0u);
    put8(s, h0);
    put8(s, below(256));
    h->s = s;
    h->lockstep = lockstep;
    h->min_period = periods[(h0 >> 3) & 3u][0];
    h->max_period = periods[(h0 >> 3) & 3u][1];
}

/* Bytes received, directly or through trms_bridge_service in chunks. */
static void put_wire(stream *s, const uint8_t *wire, size_t n)
{
    while (n > 0) {
        size_t part = n > 255 ? 255 : n;
        if (chance(50)) {
            put8(s, FUZZ_OP_RAW);
        } else {
            put8(s, FUZZ_OP_SERVICE);
            put8(s, below(256));
        }
        put8(s, part);
        put_bytes(s, wire, part);
        wire += part;
        n -= part;
    }
}

/* A frame body the bench encodes (a valid CRC whatever the body is). */
static void put_frame(stream *s, uint8_t flags, const uint8_t *body, size_t len)
{
    put8(s, FUZZ_OP_FRAME);
    put8(s, flags);
    put8(s, len);
    if (len == 0) {
        put8(s, 0);  /* the type byte the bench reads anyway */
        return;
    }
    put_bytes(s, body, len);
}

static void put_le(uint8_t *p, uint64_t v, size_t size)
{
    for (size_t i = 0; i < size; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

/* A value for a field of this size: an edge of its range, of the protocol's, or random. */
static uint64_t extreme(size_t size)
{
    static const uint64_t edges[] = {0,          1,          2,          99,         100,
                                     999,        1000,       1001,       19999,      20000,
                                     32767,      32768,      65535,      65536,      1000000,
                                     1000001,    9999999,    10000000,   10000001,   0x7fffffffu,
                                     0x80000000u, 0xffffffffu, 0xffffffffffffffffull};
    uint64_t v = chance(70) ? edges[below(sizeof edges / sizeof edges[0])] : rnd();
    if (chance(20))
        v = (uint64_t)0 - v;  /* the negative edges of a signed field */
    return size < 8 ? v & ((1ull << (8 * size)) - 1u) : v;
}

/* --- a host's session, mutated ------------------------------------------------------------ */


static const msg_info *info_of(uint8_t type)
{
    for (size_t i = 0; i < N_MESSAGES; i++)
        if (messages[i].id == type)
            return &messages[i];
    return NULL;
}

static void mutate_wire(uint8_t *w, size_t *n, size_t cap)
{
    unsigned k = 1 + below(3);
    while (k--) {
        size_t len = *n, at = len ? below((uint32_t)len) : 0;
        switch (below(8)) {
        case 0:  /* flipped bits */
            if (len)
                w[at] ^= (uint8_t)(1u << below(8));
            break;
        case 1: {  /* cut */
            size_t cut = 1 + below(6);
            if (at + cut > len)
                cut = len - at;
            memmove(w + at, w + at + cut, len - at - cut);
            *n = len - cut;
            break;
        }
        case 2: {  /* duplicated */
            size_t dup = 1 + below(8);
            if (at + dup > len)
                dup = len - at;
            if (len + dup <= cap) {
                memmove(w + at + 2 * dup, w + at + dup, len - at - dup);
                memcpy(w + at + dup, w + at, dup);
                *n = len + dup;
            }
            break;
        }
        case 3: {  /* inserted */
            size_t ins = 1 + below(8);
            if (len + ins <= cap) {
                memmove(w + at + ins, w + at, len - at);
                for (size_t i = 0; i < ins; i++)
                    w[at + i] = chance(20) ? 0 : (uint8_t)rnd();
                *n = len + ins;
            }
            break;
        }
        case 4:  /* the delimiter lost: runs into the next frame */
            if (len && w[len - 1] == 0)
                *n = len - 1;
            break;
        case 5:  /* a delimiter doubled, or one in the middle */
            if (len + 1 <= cap) {
                memmove(w + at + 1, w + at, len - at);
                w[at] = 0;
                *n = len + 1;
            }
            break;
        case 6:  /* cut short */
            if (len > 1) {
                *n = 1 + below((uint32_t)len - 1);
                w[*n - 1] = 0;
            }
            break;
        default: {  /* run past the longest frame */
            size_t run = TRMS_MAX_ENCODED - 2 + below(8);
            if (len + run <= cap) {
                memmove(w + at + run, w + at, len - at);
                for (size_t i = 0; i < run; i++)
                    w[at + i] = (uint8_t)(1 + below(255));
                *n = len + run;
            }
            break;
        }
        }
    }
}

/* Send one message body (valid as built), mutated or not. fix: the FUZZ_FIX_* the bench
 * applies when the frame is sent as a body. */
/* A body framed by the driver, then damaged on the wire. */
static void send_damaged(host *h, const uint8_t *body, size_t len)
{
    uint8_t tmp[FUZZ_BODY_MAX + TRMS_CRC_LEN];
    uint8_t wire[512];
    memcpy(tmp, body, len);
    size_t n = trms_frame_encode(tmp, len, wire);
    mutate_wire(wire, &n, sizeof wire);
    put_wire(h->s, wire, n);
}

static void send_body(host *h, uint8_t *body, size_t len, uint8_t fix)
{
    if (!chance(h->mutate)) {
        put_frame(h->s, fix, body, len);
        return;
    }
    if (chance(50)) {  /* on the wire */
        send_damaged(h, body, len);
        return;
    }
    /* in the body, with a valid CRC */
    switch (below(3)) {
    case 0: {  /* a wrong length */
        static const int deltas[] = {-1, 1, -2, 2, 5, -100, 100};
        int want = (int)len + deltas[below(sizeof deltas / sizeof deltas[0])];
        if (want < 0)
            want = (int)below(4);
        if (want > (int)FUZZ_BODY_MAX)
            want = (int)(TRMS_MAX_FRAME - TRMS_CRC_LEN + below(3));
        for (size_t i = len; i < (size_t)want; i++)
            body[i] = (uint8_t)rnd();
        len = (size_t)want;
        break;
    }
    case 1:  /* another type */
        body[TRMS_TYPE_OFF] = chance(70) ? messages[below(N_MESSAGES)].id : (uint8_t)rnd();
        break;
    default: {  /* a field at an extreme */
        const msg_info *m = info_of(body[TRMS_TYPE_OFF]);
        size_t nf = 0;
        while (m && m->f[nf].size)
            nf++;
        if (nf == 0 || chance(15)) {
            put_le(body + TRMS_SEQ_OFF, extreme(2), 2);
        } else {
            const field *f = &m->f[below((uint32_t)nf)];
            put_le(body + f->off, extreme(f->size), f->size);
            if (chance(50))
                fix &= (uint8_t) ~(FUZZ_FIX_SESSION | FUZZ_FIX_REF | FUZZ_FIX_SEQ |
                                   FUZZ_FIX_HELLO);
        }
        break;
    }
    }
    if (chance(10)) {
        send_damaged(h, body, len);  /* and damaged on the wire as well */
        return;
    }
    put_frame(h->s, fix, body, len);
}

static size_t begin(host *h, uint8_t *body, uint8_t type)
{
    const msg_info *m = info_of(type);
    memset(body, 0, FUZZ_BODY_MAX);
    body[TRMS_TYPE_OFF] = type;
    trms_put_u16(body + TRMS_SEQ_OFF, h->seq++);
    return m->body_len;
}

static void send_hello(host *h, bool fresh)
{
    uint8_t body[FUZZ_BODY_MAX + TRMS_CRC_LEN];
    size_t len = begin(h, body, TRMS_MSG_HELLO);
    if (fresh)
        h->session = (uint32_t)rnd() | 1u;
    body[TRMS_HELLO_PROTO_MAJOR_OFF] = TRMS_PROTOCOL_MAJOR;
    body[TRMS_HELLO_PROTO_MINOR_OFF] = chance(95) ? TRMS_PROTOCOL_MINOR : (uint8_t)below(3);
    trms_put_u32(body + TRMS_HELLO_SESSION_OFF, h->session);
    trms_put_u32(body + TRMS_HELLO_SCHEMA_HASH_OFF, TRMS_SCHEMA_HASH);
    send_body(h, body, len, 0);
}

static void send_configure(host *h)
{
    static const uint32_t periods[] = {0, 1000, 100, 250, 500, 20000, 99, 1000000, 1000001};
    uint8_t body[FUZZ_BODY_MAX + TRMS_CRC_LEN];
    size_t len = begin(h, body, TRMS_MSG_CONFIGURE);
    uint32_t period = periods[below(sizeof periods / sizeof periods[0])];
    if (chance(70))  /* mostly one the device takes, short enough to tick often */
        period = h->min_period + below((h->max_period < 2000 ? h->max_period : 2000) -
                                       h->min_period + 1);
    uint32_t base = period ? period : 1000;
    uint32_t watchdog = chance(40) ? 0 : base * (chance(90) ? 2 + below(40) : below(2));
    trms_put_u32(body + TRMS_CONFIGURE_SESSION_OFF, h->session);
    trms_put_u32(body + TRMS_CONFIGURE_TICK_PERIOD_US_OFF, period);
    trms_put_u32(body + TRMS_CONFIGURE_WATCHDOG_US_OFF, watchdog);
    trms_put_u16(body + TRMS_CONFIGURE_VOLTAGE_LIMIT_MV_OFF, chance(50) ? 0 : below(40000));
    send_body(h, body, len, 0);
}

static void send_arm(host *h)
{
    uint8_t body[FUZZ_BODY_MAX + TRMS_CRC_LEN];
    size_t len = begin(h, body, TRMS_MSG_ARM);
    trms_put_u32(body + TRMS_ARM_SESSION_OFF, h->session);
    body[TRMS_ARM_FLAGS_OFF] = chance(60) ? TRMS_ARM_CLEAR_FAULTS : (uint8_t)below(4);
    send_body(h, body, len, 0);
}

static void send_simple(host *h, uint8_t type)
{
    uint8_t body[FUZZ_BODY_MAX + TRMS_CRC_LEN];
    size_t len = begin(h, body, type);
    if (type == TRMS_MSG_PING)
        trms_put_u32(body + TRMS_PING_NONCE_OFF, (uint32_t)rnd());
    send_body(h, body, len, 0);
}

/* A COMMAND answering the last SAMPLE (the bench fills session, sample_ref and seq). */
static void send_command(host *h, int16_t limit)
{
    uint8_t body[FUZZ_BODY_MAX + TRMS_CRC_LEN];
    size_t len = begin(h, body, TRMS_MSG_COMMAND);
    int32_t span = chance(10) ? 32768 : limit + 1;
    trms_put_i16(body + TRMS_COMMAND_U_TAIL_MV_OFF, (int16_t)((int32_t)below(2u * span) - span));
    trms_put_i16(body + TRMS_COMMAND_U_MAIN_MV_OFF, (int16_t)((int32_t)below(2u * span) - span));
    if (chance(30)) {  /* the bench's own COMMAND, built by the core's encoder */
        put8(h->s, FUZZ_OP_COMMAND);
        put8(h->s, chance(85) ? 0 : below(256));
        put_bytes(h->s, body + TRMS_COMMAND_U_TAIL_MV_OFF, 4);
        return;
    }
    send_body(h, body, len, FUZZ_FIX_SESSION | FUZZ_FIX_REF | FUZZ_FIX_SEQ);
}

static void put_readings(stream *s)
{
    put8(s, FUZZ_OP_READINGS);
    for (int i = 0; i < 4; i++) {
        uint8_t sel = chance(80) ? (uint8_t)(below(32) << 3) : (uint8_t)rnd();
        put8(s, sel);
        if ((sel & 7u) == 7u)
            for (int k = 0; k < 4; k++)
                put8(s, below(256));
    }
}

/* The time to the next tick, a little off, or a silence. An armed lockstep device's next
 * deadline is its watchdog's expiry: a lockstep host mostly answers at once. */
static void put_time(stream *s, bool lockstep)
{
    unsigned r = below(100);
    if (lockstep && r < 60) {
        put8(s, FUZZ_OP_ADVANCE);
        put8(s, below(64));
    } else if (r < 60) {
        put8(s, FUZZ_OP_TO_DEADLINE);
        put8(s, chance(70) ? below(16) : below(256));
    } else if (r < 85) {
        put8(s, FUZZ_OP_ADVANCE);
        put8(s, below(256));
        put8(s, FUZZ_OP_POLL);
    } else if (r < 97) {
        put8(s, FUZZ_OP_ADVANCE);
        put8(s, below(8));
    } else {
        put8(s, FUZZ_OP_LEAP);  /* a silence: a watchdog's expiry, slips, skipped ticks */
        put16(s, below(chance(80) ? 1024 : 65536));
        put8(s, FUZZ_OP_POLL);
    }
}

static void scenario(stream *s)
{
    host h = {s, 0, (uint16_t)rnd(), chance(20) ? 0 : 2 + below(25), false, 0, 0};
    int16_t limit = (int16_t)(1 + below(32767));
    header(s, &h, chance(50));
    if (chance(30))
        put_readings(s);
    send_hello(&h, true);
    put_time(s, h.lockstep);
    send_configure(&h);
    if (chance(80))
        send_arm(&h);
    unsigned steps = 10 + below(chance(90) ? 60 : 400);
    for (unsigned k = 0; k < steps && s->n < STREAM_CAP - 256; k++) {
        put_time(s, h.lockstep);
        unsigned r = below(1000);
        if (r < 620)
            send_command(&h, limit);
        else if (r < 670)
            send_simple(&h, TRMS_MSG_PING);
        else if (r < 720)
            send_simple(&h, TRMS_MSG_GET_STATUS);
        else if (r < 750)
            send_simple(&h, TRMS_MSG_DISARM);
        else if (r < 820)
            send_arm(&h);
        else if (r < 840)
            send_configure(&h);
        else if (r < 880) {  /* a new session, or a reboot, and the host starts again */
            if (r < 860) {
                put8(s, FUZZ_OP_BOOT);
                put8(s, below(256));
            }
            send_hello(&h, chance(50));
            if (chance(80)) {
                send_configure(&h);
                send_arm(&h);
            }
        } else if (r < 910)
            put_readings(s);
        else if (r < 920) {
            put8(s, FUZZ_OP_REWIND);
            put8(s, below(256));
        } else {
            uint8_t junk[24];
            size_t n = 1 + below(sizeof junk);
            for (size_t i = 0; i < n; i++)
                junk[i] = chance(10) ? 0 : (uint8_t)rnd();
            put_wire(s, junk, n);
        }
    }
}

static void random_bytes(stream *s)
{
    size_t n = 1 + below(chance(90) ? 256 : 2048);
    for (size_t i = 0; i < n; i++)
        put8(s, (uint32_t)rnd());
}

static void noise(stream *s)
{
    host h = {s, 0, 0, 0, false, 0, 0};
    header(s, &h, chance(50));
    send_hello(&h, true);
    send_configure(&h);
    send_arm(&h);
    unsigned zeros = below(30);  /* percent of delimiters */
    for (unsigned k = 0, steps = 5 + below(40); k < steps; k++) {
        uint8_t junk[255];
        size_t n = 1 + below(chance(80) ? 64 : 255);
        for (size_t i = 0; i < n; i++)
            junk[i] = chance(zeros) ? 0 : (uint8_t)rnd();
        put_wire(s, junk, n);
        put_time(s, h.lockstep);
    }
}

/* Every type (and unknown ones) at every wrong length, each with a valid CRC. */
static void lengths(stream *s)
{
    static const uint8_t unknown[] = {0x00, 0x08, 0x7f, 0x80, 0x88, 0xff};
    host h = {s, 0, 0, 0, false, 0, 0};
    header(s, &h, chance(50));
    send_hello(&h, true);
    send_configure(&h);
    send_arm(&h);
    for (size_t t = 0; t < N_MESSAGES + sizeof unknown; t++) {
        uint8_t type = t < N_MESSAGES ? messages[t].id : unknown[t - N_MESSAGES];
        const msg_info *m = info_of(type);
        int exact = m ? m->body_len : 3;
        const int want[] = {1, 2, 3, exact - 1, exact + 1, exact + 4,
                            (int)(TRMS_MAX_FRAME - TRMS_CRC_LEN), (int)(TRMS_MAX_FRAME - TRMS_CRC_LEN) + 1,
                            (int)FUZZ_BODY_MAX};
        for (size_t i = 0; i < sizeof want / sizeof want[0]; i++) {
            uint8_t body[FUZZ_BODY_MAX + TRMS_CRC_LEN];
            if (want[i] < 1 || want[i] == exact)
                continue;
            for (int k = 0; k < want[i]; k++)
                body[k] = (uint8_t)rnd();
            body[TRMS_TYPE_OFF] = type;
            put_frame(s, FUZZ_FIX_SESSION | FUZZ_FIX_REF | FUZZ_FIX_SEQ, body, (size_t)want[i]);
            put_time(s, h.lockstep);
            if (chance(30))
                send_command(&h, 32767);
        }
    }
    put_frame(s, 0, NULL, 0);  /* and an empty body: only its CRC */
    put8(s, FUZZ_OP_POLL);
}

typedef enum { KIND_RANDOM, KIND_NOISE, KIND_LENGTHS, KIND_SCENARIO, N_KINDS } kind;
static const char *const kind_names[N_KINDS] = {"random", "noise", "lengths", "scenario"};

static kind make_stream(stream *s)
{
    unsigned r = below(100);
    s->n = 0;
    if (r < 8) {
        random_bytes(s);
        return KIND_RANDOM;
    }
    if (r < 16) {
        noise(s);
        return KIND_NOISE;
    }
    if (r < 20) {
        lengths(s);
        return KIND_LENGTHS;
    }
    scenario(s);
    return KIND_SCENARIO;
}

/* --- the seed corpus ---------------------------------------------------------------------- */

static size_t parse_hex(const char *p, uint8_t *out, size_t cap)
{
    size_t n = 0;
    unsigned v;
    while (n < cap && sscanf(p, "%2x", &v) == 1 && p[0] != '"' && p[1] != '"') {
        out[n++] = (uint8_t)v;
        p += 2;
    }
    return n;
}

static int write_seed(const char *dir, unsigned k, const stream *s)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/seed-%04u", dir, k);
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(s->b, 1, s->n, f) != s->n || fclose(f) != 0) {
        fprintf(stderr, "fuzz_device: cannot write %s\n", path);
        return 1;
    }
    return 0;
}

static void handshake(stream *s, bool lockstep)
{
    static const uint8_t conf[] = {TRMS_MSG_CONFIGURE, 1, 0, 0xcd, 0xab, 0x34, 0x12,
                                   0xe8, 3, 0, 0, 0, 0, 0, 0, 0, 0};
    static const uint8_t arm[] = {TRMS_MSG_ARM, 2, 0, 0xcd, 0xab, 0x34, 0x12, 1};
    static const uint8_t hello[] = {TRMS_MSG_HELLO, 0, 0, 1, 0, 0xcd, 0xab, 0x34, 0x12,
                                    0xc6, 0x9a, 0xaf, 0xc2};
    put8(s, lockstep ? 1 : 0);
    put8(s, 0);
    put_frame(s, FUZZ_FIX_HELLO, hello, sizeof hello);
    put_frame(s, 0, conf, sizeof conf);
    put_frame(s, 0, arm, sizeof arm);
    put8(s, FUZZ_OP_TO_DEADLINE);
    put8(s, 0);
}

static int make_seeds(const char *dir, const char *vectors)
{
    static char text[1 << 20];
    FILE *f = fopen(vectors, "rb");
    if (!f) {
        fprintf(stderr, "fuzz_device: cannot read %s\n", vectors);
        return 1;
    }
    size_t len = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    text[len] = 0;
    unsigned k = 0;
    static stream s;
    for (const char *p = text; (p = strstr(p, "\"")) != NULL; p++) {
        bool wire = strncmp(p, "\"wire\": \"", 9) == 0, frame = strncmp(p, "\"frame\": \"", 10) == 0;
        if (!wire && !frame)
            continue;
        uint8_t bytes[1024];
        size_t n = parse_hex(p + (wire ? 9 : 10), bytes, sizeof bytes);
        for (int lockstep = 0; lockstep < 2; lockstep++) {
            s.n = 0;
            handshake(&s, lockstep != 0);
            if (wire)
                put_wire(&s, bytes, n);
            else
                put_frame(&s, 0, bytes, n >= TRMS_CRC_LEN ? n - TRMS_CRC_LEN : n);
            put8(&s, FUZZ_OP_TO_DEADLINE);
            put8(&s, 0);
            put8(&s, FUZZ_OP_COMMAND);
            put8(&s, 0);
            put16(&s, 1500);
            put16(&s, (uint32_t)-2500);
            if (write_seed(dir, k++, &s))
                return 1;
        }
    }
    if (k == 0) {
        fprintf(stderr, "fuzz_device: no \"wire\" or \"frame\" in %s\n", vectors);
        return 1;
    }
    unsigned from_vectors = k;
    rng = 0x5eed;
    for (int i = 0; i < 64; i++) {
        s.n = 0;
        scenario(&s);
        if (write_seed(dir, k++, &s))
            return 1;
    }
    s.n = 0;
    lengths(&s);
    if (write_seed(dir, k++, &s))
        return 1;
    printf("fuzz_device: %u seeds in %s (%u from the golden vectors)\n", k, dir, from_vectors);
    return 0;
}

/* --- main --------------------------------------------------------------------------------- */

static double seconds(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static int run_files(int argc, char **argv)
{
    static uint8_t buf[1 << 20];
    for (int i = 0; i < argc; i++) {
        FILE *f = fopen(argv[i], "rb");
        if (!f) {
            fprintf(stderr, "fuzz_device: cannot read %s\n", argv[i]);
            return 1;
        }
        size_t n = fread(buf, 1, sizeof buf, f);
        fclose(f);
        LLVMFuzzerTestOneInput(buf, n);
    }
    printf("fuzz_device: %d inputs run, no finding\n", argc);
    return 0;
}

static void summary(const uint64_t *kinds, uint64_t streams, double took, uint64_t seed)
{
    const fuzz_stats *t = &fuzz_totals;
    printf("fuzz_device: %" PRIu64 " streams (seed %" PRIu64 ") in %.1f s:", streams, seed, took);
    for (int k = 0; k < N_KINDS; k++)
        printf(" %s=%" PRIu64, kind_names[k], kinds[k]);
    printf("\nreached: bytes_in=%" PRIu64 " frames_out=%" PRIu64 " samples=%" PRIu64
           " armed_samples=%" PRIu64 " ticks=%" PRIu64 " nacks=%" PRIu64 " expiries=%" PRIu64
           " clamped=%" PRIu64 " stale=%" PRIu64 " sensor_range=%" PRIu64 " slips=%" PRIu64
           " skipped=%" PRIu64 " boots=%" PRIu64 "\n",
           t->bytes_in, t->frames_out, t->samples, t->armed_samples, t->ticks_run, t->nacks,
           t->expiries, t->clamped, t->stale, t->sensor_range, t->slips, t->skipped, t->boots);
    printf("nacks by code:");
    for (unsigned c = TRMS_ERR_BAD_SESSION; c <= TRMS_ERR_STALE_SEQ; c++)
        printf(" %u=%" PRIu64, c, t->nack_codes[c]);
    printf("\n");
    printf("dropped: cobs=%" PRIu64 " length=%" PRIu64 " crc=%" PRIu64 " unknown=%" PRIu64
           " overflow=%" PRIu64 " (frames accepted %" PRIu64 ")\n",
           t->err_cobs, t->err_length, t->err_crc, t->err_unknown, t->err_overflow, t->frames_ok);
    printf("no finding\n");
}

static int usage(void)
{
    fprintf(stderr, "usage: fuzz_device [--streams N] [--seed S] [--sabotage counter|output|asan|"
                    "ubsan] | --seeds DIR VECTORS_JSON | --run FILE...\n");
    return 2;
}

int main(int argc, char **argv)
{
    uint64_t streams = 20000, seed = 1;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (strcmp(a, "--seeds") == 0)
            return argc == i + 3 ? make_seeds(argv[i + 1], argv[i + 2]) : usage();
        if (strcmp(a, "--run") == 0)
            return run_files(argc - i - 1, argv + i + 1);
        if (i + 1 >= argc)
            return usage();
        const char *v = argv[++i];
        char *end;
        if (strcmp(a, "--streams") == 0)
            streams = strtoull(v, &end, 10);
        else if (strcmp(a, "--seed") == 0)
            seed = strtoull(v, &end, 10);
        else if (strcmp(a, "--sabotage") == 0) {
            static const char *const names[] = {"", "counter", "output", "asan", "ubsan"};
            end = (char *)v;
            for (int k = 1; k < 5; k++)
                if (strcmp(v, names[k]) == 0) {
                    fuzz_sabotage = k;
                    end = (char *)v + strlen(v);
                }
        } else
            return usage();
        if (*v == 0 || *end != 0)
            return usage();
    }
    static stream s;
    uint64_t kinds[N_KINDS] = {0};
    rng = seed * 0x2545f4914f6cdd1dull;
    double t0 = seconds();
    for (uint64_t k = 0; k < streams; k++) {
        kinds[make_stream(&s)]++;
        LLVMFuzzerTestOneInput(s.b, s.n);
    }
    summary(kinds, streams, seconds() - t0, seed);
    return 0;
}
