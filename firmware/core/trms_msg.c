/* Message encoders and decoders, expanded from the generated field lists. A target links
 * only those it calls (-ffunction-sections, --gc-sections): a device encodes the device to
 * host types and decodes the others. */
#include "trms_msg.h"

#define TRMS_PUT_FIELD(name, type, off) trms_put_##type(frame + (off), m->name);
#define TRMS_GET_FIELD(name, type, off) m->name = trms_get_##type(frame + (off));

#define TRMS_MSG_CODEC(NAME, name, id, dir)                                             \
    size_t trms_encode_##name(const trms_msg_##name *m, uint8_t *wire)                 \
    {                                                                                  \
        uint8_t frame[TRMS_##NAME##_FRAME_LEN];                                        \
        frame[TRMS_TYPE_OFF] = id;                                                     \
        trms_put_u16(frame + TRMS_SEQ_OFF, m->seq);                                    \
        TRMS_##NAME##_FIELDS(TRMS_PUT_FIELD)                                           \
        return trms_frame_encode(frame, TRMS_##NAME##_FRAME_LEN - TRMS_CRC_LEN, wire); \
    }                                                                                  \
    void trms_decode_##name(const uint8_t *frame, trms_msg_##name *m)                  \
    {                                                                                  \
        m->seq = trms_get_u16(frame + TRMS_SEQ_OFF);                                   \
        TRMS_##NAME##_FIELDS(TRMS_GET_FIELD)                                           \
    }
TRMS_MESSAGES(TRMS_MSG_CODEC)
