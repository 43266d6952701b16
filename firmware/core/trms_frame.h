/* Framing (docs/protocol.md §3): CRC-32, COBS, the frame encoder and the incremental
 * deframer with the receive counters of trms_link.codec.ErrorCounters.
 *
 * Portable C99, no heap; only <stdint.h>, <stddef.h>, <stdbool.h>.
 */
#ifndef TRMS_FRAME_H
#define TRMS_FRAME_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "trms_proto.h"

/* The directions a deframer delivers (the others count as unknown, §3.3). */
#define TRMS_ACCEPT_TO_DEVICE 0x01u
#define TRMS_ACCEPT_TO_HOST 0x02u
#define TRMS_ACCEPT_ALL (TRMS_ACCEPT_TO_DEVICE | TRMS_ACCEPT_TO_HOST)

/* CRC-32 of zlib, Ethernet and PNG (§3.1) of n bytes. */
uint32_t trms_crc32(const uint8_t *data, size_t n);

/* COBS-encode n bytes (any length) into out, which holds n + n / 254 + 1 bytes. Returns the
 * encoded length; no delimiter is written. */
size_t trms_cobs_encode(const uint8_t *in, size_t n, uint8_t *out);

/* Decode n COBS bytes (no delimiter) into out (n bytes suffice; out may be in). Returns
 * false, with out unspecified, when n is 0, a byte is 0x00 or a code points past the end. */
bool trms_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t *out_n);

/* Wire bytes of a frame: body holds type, seq and payload (body_len bytes) and room for the
 * CRC after them, which is written there. wire receives COBS(body, CRC) and the 0x00
 * delimiter: body_len + 6 bytes at most for a frame (TRMS_MAX_WIRE). Returns its length. */
size_t trms_frame_encode(uint8_t *body, size_t body_len, uint8_t *wire);

/* Payload length of a known message type of an accepted direction, else -1. */
int trms_payload_len(uint8_t type, uint8_t accept);

/* Receive counters, each a u32 that wraps (the STATUS fields rx_frames, err_*). */
typedef struct {
    uint32_t frames;   /* received intact */
    uint32_t cobs;     /* dropped: bad COBS */
    uint32_t length;   /* dropped: shorter than header + CRC, or than its type's payload */
    uint32_t crc;      /* dropped: bad CRC */
    uint32_t unknown;  /* dropped: unknown or wrong-direction type */
    uint32_t overflow; /* runs of bytes too long to be a frame, once each */
} trms_counters;

typedef struct {
    trms_counters counters;
    uint8_t accept;                 /* TRMS_ACCEPT_* */
    bool discarding;                /* an overflow: dropping bytes up to the next 0x00 */
    uint8_t len;                    /* bytes held */
    uint8_t buf[TRMS_MAX_ENCODED];  /* the frame being received; decoded in place */
} trms_deframer;

void trms_deframer_init(trms_deframer *d, uint8_t accept);

/* Consume one received byte. Returns the length of the frame it completed (type, seq,
 * payload, CRC: at least the type's full length), decoded in d->buf, or 0. The frame is
 * valid until the next call. Never fails: a bad frame is dropped and counted. */
size_t trms_deframer_push(trms_deframer *d, uint8_t byte);

#endif /* TRMS_FRAME_H */
