/* The messages (docs/protocol.md §5): one struct per type, packed to and unpacked from the
 * wire with explicit little-endian byte access (no struct casts: any alignment, any
 * endianness). The structs, the encoders and the decoders are all expanded from the field
 * lists of the generated trms_proto.h, so a layout exists in one place only.
 */
#ifndef TRMS_MSG_H
#define TRMS_MSG_H

#include <stddef.h>
#include <stdint.h>

#include "trms_frame.h"
#include "trms_proto.h"

/* The C type of each wire type. */
#define TRMS_CTYPE_u8 uint8_t
#define TRMS_CTYPE_u16 uint16_t
#define TRMS_CTYPE_u32 uint32_t
#define TRMS_CTYPE_u64 uint64_t
#define TRMS_CTYPE_i16 int16_t
#define TRMS_CTYPE_i32 int32_t

static inline void trms_put_u8(uint8_t *p, uint8_t v) { p[0] = v; }
static inline void trms_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static inline void trms_put_u32(uint8_t *p, uint32_t v)
{
    trms_put_u16(p, (uint16_t)v);
    trms_put_u16(p + 2, (uint16_t)(v >> 16));
}
static inline void trms_put_u64(uint8_t *p, uint64_t v)
{
    trms_put_u32(p, (uint32_t)v);
    trms_put_u32(p + 4, (uint32_t)(v >> 32));
}
/* Two's complement by arithmetic on unsigned values: defined for every value in C99. */
static inline void trms_put_i16(uint8_t *p, int16_t v) { trms_put_u16(p, (uint16_t)v); }
static inline void trms_put_i32(uint8_t *p, int32_t v) { trms_put_u32(p, (uint32_t)v); }

static inline uint8_t trms_get_u8(const uint8_t *p) { return p[0]; }
static inline uint16_t trms_get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (uint16_t)p[1] << 8);
}
static inline uint32_t trms_get_u32(const uint8_t *p)
{
    return (uint32_t)trms_get_u16(p) | (uint32_t)trms_get_u16(p + 2) << 16;
}
static inline uint64_t trms_get_u64(const uint8_t *p)
{
    return (uint64_t)trms_get_u32(p) | (uint64_t)trms_get_u32(p + 4) << 32;
}
/* Unsigned to signed without the implementation-defined conversion of C99 §6.3.1.3. */
static inline int16_t trms_get_i16(const uint8_t *p)
{
    uint16_t u = trms_get_u16(p);
    return u < 0x8000u ? (int16_t)u : (int16_t)(-(int16_t)(0xffffu - u) - 1);
}
static inline int32_t trms_get_i32(const uint8_t *p)
{
    uint32_t u = trms_get_u32(p);
    return u < 0x80000000u ? (int32_t)u : (int32_t)(-(int32_t)(0xffffffffu - u) - 1);
}

/* typedef struct { uint16_t seq; <the fields> } trms_msg_<name>; for every message. */
#define TRMS_MSG_MEMBER(name, type, off) TRMS_CTYPE_##type name;
#define TRMS_MSG_STRUCT(NAME, name, id, dir)                                            \
    typedef struct {                                                                   \
        uint16_t seq;                                                                  \
        TRMS_##NAME##_FIELDS(TRMS_MSG_MEMBER)                                          \
    } trms_msg_##name;
TRMS_MESSAGES(TRMS_MSG_STRUCT)
#undef TRMS_MSG_STRUCT

/* size_t trms_encode_<name>(const trms_msg_<name> *m, uint8_t wire[TRMS_MAX_WIRE]):
 * the wire bytes (COBS frame and delimiter); returns their count.
 * void trms_decode_<name>(const uint8_t *frame, trms_msg_<name> *m): the fields of a frame
 * the deframer delivered (its length is checked there; extra payload bytes are ignored). */
#define TRMS_MSG_PROTOTYPES(NAME, name, id, dir)                                        \
    size_t trms_encode_##name(const trms_msg_##name *m, uint8_t *wire);                \
    void trms_decode_##name(const uint8_t *frame, trms_msg_##name *m);
TRMS_MESSAGES(TRMS_MSG_PROTOTYPES)
#undef TRMS_MSG_PROTOTYPES

#endif /* TRMS_MSG_H */
