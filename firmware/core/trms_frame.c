/* Framing: CRC-32, COBS, the frame encoder, the deframer (docs/protocol.md §3). */
#include "trms_frame.h"

/* CRC-32 four bits at a time: a 64-byte table. A 1 KiB byte table halves the work per byte;
 * the bitwise loop saves the 64 bytes but takes about four times as long (README.md). */
static const uint32_t crc_nibble[16] = {
    0x00000000u, 0x1db71064u, 0x3b6e20c8u, 0x26d930acu, 0x76dc4190u, 0x6b6b51f4u,
    0x4db26158u, 0x5005713cu, 0xedb88320u, 0xf00f9344u, 0xd6d6a3e8u, 0xcb61b38cu,
    0x9b64c2b0u, 0x86d3d2d4u, 0xa00ae278u, 0xbdbdf21cu,
};

uint32_t trms_crc32(const uint8_t *data, size_t n)
{
    uint32_t crc = 0xffffffffu;
    while (n--) {
        crc ^= *data++;
        crc = (crc >> 4) ^ crc_nibble[crc & 0x0fu];
        crc = (crc >> 4) ^ crc_nibble[crc & 0x0fu];
    }
    return ~crc;
}

size_t trms_cobs_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t code_at = 0;  /* where the current block's code byte goes */
    size_t o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
            continue;
        }
        out[o++] = in[i];
        if (++code == 0xffu && i + 1 < n) {  /* 254 bytes: a 0xFF block, no implied zero */
            out[code_at] = code;
            code_at = o++;
            code = 1;
        }
    }
    out[code_at] = code;
    return o;
}

bool trms_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t *out_n)
{
    size_t i = 0, o = 0;
    if (n == 0)
        return false;
    while (i < n) {
        uint8_t code = in[i];
        size_t end = i + code;
        if (code == 0 || end > n)
            return false;
        for (i++; i < end; i++) {
            if (in[i] == 0)
                return false;
            out[o++] = in[i];
        }
        if (code != 0xffu && end < n)
            out[o++] = 0;
    }
    *out_n = o;
    return true;
}

size_t trms_frame_encode(uint8_t *body, size_t body_len, uint8_t *wire)
{
    uint32_t crc = trms_crc32(body, body_len);
    body[body_len] = (uint8_t)crc;
    body[body_len + 1] = (uint8_t)(crc >> 8);
    body[body_len + 2] = (uint8_t)(crc >> 16);
    body[body_len + 3] = (uint8_t)(crc >> 24);
    size_t n = trms_cobs_encode(body, body_len + TRMS_CRC_LEN, wire);
    wire[n] = 0;
    return n + 1;
}

int trms_payload_len(uint8_t type, uint8_t accept)
{
    switch (type) {
#define TRMS_PAYLOAD_CASE(NAME, name, id, dir)                                          \
    case id:                                                                             \
        return (accept & TRMS_ACCEPT_##dir) ? (int)TRMS_##NAME##_PAYLOAD_LEN : -1;
        TRMS_MESSAGES(TRMS_PAYLOAD_CASE)
#undef TRMS_PAYLOAD_CASE
    default:
        return -1;
    }
}

void trms_deframer_init(trms_deframer *d, uint8_t accept)
{
    d->counters = (trms_counters){0, 0, 0, 0, 0, 0};
    d->accept = accept;
    d->discarding = false;
    d->len = 0;
}

/* The checks of §3.3 in their order; the frame is counted in the first that fails. */
static size_t check_frame(trms_deframer *d)
{
    size_t n;
    if (!trms_cobs_decode(d->buf, d->len, d->buf, &n)) {
        d->counters.cobs++;
        return 0;
    }
    if (n < TRMS_MIN_FRAME) {
        d->counters.length++;
        return 0;
    }
    if (trms_crc32(d->buf, n) != TRMS_CRC_RESIDUE) {
        d->counters.crc++;
        return 0;
    }
    int payload = trms_payload_len(d->buf[TRMS_TYPE_OFF], d->accept);
    if (payload < 0) {
        d->counters.unknown++;
        return 0;
    }
    if (n < TRMS_MIN_FRAME + (size_t)payload) {
        d->counters.length++;
        return 0;
    }
    d->counters.frames++;
    return n;
}

size_t trms_deframer_push(trms_deframer *d, uint8_t byte)
{
    if (byte == 0) {
        size_t n = 0;
        if (!d->discarding && d->len > 0)  /* an empty frame counts nowhere */
            n = check_frame(d);
        d->discarding = false;
        d->len = 0;
        return n;
    }
    if (d->discarding)
        return 0;
    if (d->len == TRMS_MAX_ENCODED) {  /* the 62nd byte: longer than any frame */
        d->counters.overflow++;
        d->discarding = true;
        d->len = 0;
        return 0;
    }
    d->buf[d->len++] = byte;
    return 0;
}
