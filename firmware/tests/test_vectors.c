/* The C codec against the golden vectors: a filter that tests/test_firmware.py drives.
 *
 * One command per input line, one answer line per command (hex is lower case, values in
 * decimal):
 *   crc HEX                  -> the CRC-32 of the bytes, 8 hex digits
 *   cobs-encode HEX          -> the COBS encoding
 *   cobs-decode HEX          -> the decoded bytes, or "error"
 *   encode NAME k=v ...      -> the wire bytes of message NAME (fields not given are 0)
 *   deframe all|device|host HEX
 *                            -> each delivered message as "NAME seq=S k=v ...", then the
 *                               counters "counters frames=F cobs=C length=L crc=R
 *                               unknown=U overflow=O", separated by ";"
 *   schema                   -> the CRC-32 of TRMS_SCHEMA_TEXT and TRMS_SCHEMA_HASH
 * A line it cannot parse is answered with "bad: ..." and the exit status is 1.
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "trms_frame.h"
#include "trms_msg.h"

#define LINE_MAX_LEN 8192
#define BYTES_MAX 2048

#define IS_SIGNED_u8 0
#define IS_SIGNED_u16 0
#define IS_SIGNED_u32 0
#define IS_SIGNED_u64 0
#define IS_SIGNED_i16 1
#define IS_SIGNED_i32 1

static size_t parse_hex(const char *s, uint8_t *out)
{
    size_t n = 0;
    while (s[0] && s[1] && n < BYTES_MAX) {
        unsigned v;
        if (sscanf(s, "%2x", &v) != 1)
            break;
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static void print_hex(const uint8_t *b, size_t n)
{
    for (size_t i = 0; i < n; i++)
        printf("%02x", b[i]);
}

/* A field's value from "k=v" pairs: signed or not, by its wire type. */
static int field_value(char **keys, char **values, int n, const char *name, int is_signed,
                       uint64_t *u, int64_t *s)
{
    for (int i = 0; i < n; i++) {
        if (strcmp(keys[i], name) == 0) {
            if (is_signed)
                *s = strtoll(values[i], NULL, 0);
            else
                *u = strtoull(values[i], NULL, 0);
            return 1;
        }
    }
    *u = 0;
    *s = 0;
    return 0;
}

#define SET_FIELD(name, type, off)                                                     \
    {                                                                                  \
        uint64_t u;                                                                    \
        int64_t s;                                                                     \
        used += field_value(keys, values, nkv, #name, IS_SIGNED_##type, &u, &s);       \
        m.name = IS_SIGNED_##type ? (TRMS_CTYPE_##type)s : (TRMS_CTYPE_##type)u;       \
    }

static int encode(const char *name, char **keys, char **values, int nkv)
{
    uint8_t wire[TRMS_MAX_WIRE];
    int used = 0;
    uint64_t seq_u;
    int64_t seq_s;
    used += field_value(keys, values, nkv, "seq", 0, &seq_u, &seq_s);
#define ENCODE_CASE(NAME, lname, id, dir)                                              \
    if (strcmp(name, #NAME) == 0) {                                                    \
        trms_msg_##lname m;                                                            \
        m.seq = (uint16_t)seq_u;                                                       \
        TRMS_##NAME##_FIELDS(SET_FIELD)                                                \
        if (used != nkv) {                                                             \
            printf("bad: a field is not one of %s's\n", name);                         \
            return 1;                                                                  \
        }                                                                              \
        print_hex(wire, trms_encode_##lname(&m, wire));                                \
        printf("\n");                                                                  \
        return 0;                                                                      \
    }
    TRMS_MESSAGES(ENCODE_CASE)
#undef ENCODE_CASE
    printf("bad: no message %s\n", name);
    return 1;
}

#define PRINT_FIELD(name, type, off)                                                   \
    if (IS_SIGNED_##type)                                                              \
        printf(" %s=%" PRId64, #name, (int64_t)m.name);                                \
    else                                                                               \
        printf(" %s=%" PRIu64, #name, (uint64_t)m.name);

static void print_message(const uint8_t *frame)
{
    switch (frame[TRMS_TYPE_OFF]) {
#define DECODE_CASE(NAME, lname, id, dir)                                              \
    case id: {                                                                         \
        trms_msg_##lname m;                                                            \
        trms_decode_##lname(frame, &m);                                                \
        printf("%s seq=%u", #NAME, (unsigned)m.seq);                                   \
        TRMS_##NAME##_FIELDS(PRINT_FIELD)                                              \
        printf(";");                                                                   \
        break;                                                                         \
    }
        TRMS_MESSAGES(DECODE_CASE)
#undef DECODE_CASE
    default:
        printf("delivered an unknown type %02x;", frame[TRMS_TYPE_OFF]);
    }
}

static int deframe(const char *mode, const char *hex)
{
    static uint8_t bytes[BYTES_MAX];
    trms_deframer d;
    uint8_t accept;
    if (strcmp(mode, "all") == 0)
        accept = TRMS_ACCEPT_ALL;
    else if (strcmp(mode, "device") == 0)
        accept = TRMS_ACCEPT_TO_DEVICE;
    else if (strcmp(mode, "host") == 0)
        accept = TRMS_ACCEPT_TO_HOST;
    else {
        printf("bad: deframe mode %s\n", mode);
        return 1;
    }
    trms_deframer_init(&d, accept);
    size_t n = parse_hex(hex, bytes);
    for (size_t i = 0; i < n; i++) {
        if (trms_deframer_push(&d, bytes[i]))
            print_message(d.buf);
    }
    const trms_counters *c = &d.counters;
    printf("counters frames=%" PRIu32 " cobs=%" PRIu32 " length=%" PRIu32 " crc=%" PRIu32
           " unknown=%" PRIu32 " overflow=%" PRIu32 "\n",
           c->frames, c->cobs, c->length, c->crc, c->unknown, c->overflow);
    return 0;
}

int main(void)
{
    static char line[LINE_MAX_LEN];
    static uint8_t in[BYTES_MAX], out[BYTES_MAX + BYTES_MAX / 254 + 2];
    int status = 0;
    while (fgets(line, sizeof line, stdin)) {
        char *words[64];
        int nw = 0;
        for (char *w = strtok(line, " \t\r\n"); w && nw < 64; w = strtok(NULL, " \t\r\n"))
            words[nw++] = w;
        if (nw == 0)
            continue;
        const char *arg = nw > 1 ? words[1] : "";
        if (strcmp(words[0], "crc") == 0) {
            size_t n = parse_hex(arg, in);
            printf("%08" PRIx32 "\n", trms_crc32(in, n));
        } else if (strcmp(words[0], "cobs-encode") == 0) {
            size_t n = parse_hex(arg, in);
            print_hex(out, trms_cobs_encode(in, n, out));
            printf("\n");
        } else if (strcmp(words[0], "cobs-decode") == 0) {
            size_t n = parse_hex(arg, in), m;
            if (trms_cobs_decode(in, n, out, &m))
                print_hex(out, m);
            else
                printf("error");
            printf("\n");
        } else if (strcmp(words[0], "encode") == 0 && nw >= 2) {
            char *keys[64], *values[64];
            int nkv = 0;
            for (int i = 2; i < nw; i++) {
                char *eq = strchr(words[i], '=');
                if (!eq)
                    continue;
                *eq = 0;
                keys[nkv] = words[i];
                values[nkv++] = eq + 1;
            }
            status |= encode(words[1], keys, values, nkv);
        } else if (strcmp(words[0], "deframe") == 0 && nw == 3) {
            status |= deframe(words[1], words[2]);
        } else if (strcmp(words[0], "schema") == 0) {
            static const char text[] = TRMS_SCHEMA_TEXT;
            printf("%08" PRIx32 " %08" PRIx32 "\n",
                   trms_crc32((const uint8_t *)text, sizeof text - 1), (uint32_t)TRMS_SCHEMA_HASH);
        } else {
            printf("bad: %s\n", words[0]);
            status = 1;
        }
        fflush(stdout);
    }
    return status;
}
