/* The fuzz target's input format, shared by the target (fuzz_device.c, the libFuzzer entry
 * point) and the stream generator of the own driver (fuzz_main.c).
 *
 * An input is a program for a test bench around one device: two header bytes, then
 * operations until the input ends (a cut operation takes zeros for its missing bytes).
 *
 *   header[0]  bit 0: lockstep; bits 1-2: late policy (mod 3); bits 3-4: tick period range;
 *              bits 5-6: the device's voltage maximum; bit 7: COMMANDs of FUZZ_OP_COMMAND and
 *              fixed frames go through trms_bridge_service rather than trms_dev_receive
 *   header[1]  the reset cause of the boot, and the clock's start (header[1] << 32 µs)
 * An input ends early once it has run 20000 ticks.
 *
 *   FUZZ_OP_RAW n bytes...         bytes received now (trms_dev_receive)
 *   FUZZ_OP_SERVICE chunk n bytes...  the same through trms_bridge_service, the port
 *                                  handing them over at most chunk % 62 + 1 at a time
 *   FUZZ_OP_FRAME flags n body...  a frame: type, seq, payload (n % 72 bytes, or the type's
 *                                  exact length with FUZZ_FIX_LENGTH), its CRC computed, COBS,
 *                                  the delimiter; so a mutated payload still has a valid CRC.
 *                                  The FUZZ_FIX_* flags put in what the bench knows (the
 *                                  session, the last SAMPLE, a newer seq, the protocol)
 *   FUZZ_OP_ADVANCE d              the clock moves d * 16 µs (0 .. 4 ms)
 *   FUZZ_OP_LEAP d16               the clock moves d16 * 16 µs (0 .. 1 s)
 *   FUZZ_OP_TO_DEADLINE j          to the device's next deadline plus (int8) j µs, then poll
 *   FUZZ_OP_POLL                   trms_dev_poll now (odd op count: trms_bridge_service)
 *   FUZZ_OP_READINGS s s s s       the sensors' next readings, each chosen by a selector byte
 *                                  (small, large, the extremes of int64 and int32)
 *   FUZZ_OP_BOOT cause             reboot
 *   FUZZ_OP_REWIND d               the clock goes back d µs (the core must not follow it)
 *   FUZZ_OP_COMMAND flags t16 m16  a COMMAND of the session answering the last SAMPLE with a
 *                                  newer seq (flags clear some of that), t and m mV
 */
#ifndef TRMS_FUZZ_DEVICE_H
#define TRMS_FUZZ_DEVICE_H

#include <stddef.h>
#include <stdint.h>

#include "trms_proto.h"

enum {
    FUZZ_OP_RAW,
    FUZZ_OP_SERVICE,
    FUZZ_OP_FRAME,
    FUZZ_OP_ADVANCE,
    FUZZ_OP_LEAP,
    FUZZ_OP_TO_DEADLINE,
    FUZZ_OP_POLL,
    FUZZ_OP_READINGS,
    FUZZ_OP_BOOT,
    FUZZ_OP_REWIND,
    FUZZ_OP_COMMAND,
    FUZZ_OP_COUNT
};

#define FUZZ_FIX_SESSION 0x01u  /* the session field: the device's open session */
#define FUZZ_FIX_REF 0x02u      /* COMMAND.sample_ref: the last SAMPLE's seq */
#define FUZZ_FIX_SEQ 0x04u      /* COMMAND seq: one newer than the command in effect */
#define FUZZ_FIX_LENGTH 0x08u   /* the type's exact frame length, n ignored */
#define FUZZ_FIX_HELLO 0x10u    /* HELLO: this protocol's version and schema hash */

#define FUZZ_BODY_MAX 72u       /* longest body FUZZ_OP_FRAME makes: past any frame */

/* The one bench, one input: 0, or abort() on a finding (an invariant broken, or a
 * sanitizer's report). */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* What the bench saw over all inputs so far (the own driver's summary). */
typedef struct {
    uint64_t inputs, bytes_in, frames_out, samples, armed_samples, ticks_run;
    uint64_t nacks, expiries, clamped, stale, sensor_range, slips, skipped;
    uint64_t frames_ok, err_cobs, err_length, err_crc, err_unknown, err_overflow;
    uint64_t boots;
    uint64_t nack_codes[TRMS_ERR_STALE_SEQ + 1];  /* NACKs by code */
} fuzz_stats;

extern fuzz_stats fuzz_totals;

/* A planted defect, to show that the bench and the sanitizers report one (the driver's
 * --sabotage, for its own tests): a receive counter going back, outputs left on at a stop,
 * a heap read past the end, a signed overflow. */
enum {
    FUZZ_SABOTAGE_NONE,
    FUZZ_SABOTAGE_COUNTER,
    FUZZ_SABOTAGE_OUTPUT,
    FUZZ_SABOTAGE_ASAN,
    FUZZ_SABOTAGE_UBSAN,
};
extern int fuzz_sabotage;

#endif /* TRMS_FUZZ_DEVICE_H */
