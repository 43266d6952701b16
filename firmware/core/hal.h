/* The hardware abstraction: everything the core asks of a board, and nothing else.
 *
 * A port (a board, the host build, a test harness) implements these functions; the core
 * (trms_device.c, trms_bridge.c) calls no other. All are called from one context (the main
 * loop), never from an interrupt; none may block except where said.
 *
 * Times are microseconds on one monotonic clock of the port's, as int64_t (292 000 years);
 * the device reports them relative to its boot.
 */
#ifndef TRMS_HAL_H
#define TRMS_HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* --- clock and tick timer --------------------------------------------------------------- */

/* The monotonic clock (µs). On an MCU: a free-running timer extended to 64 bits. */
int64_t hal_now_us(void);

/* The core's next deadline (µs on hal_now_us's clock): the next tick boundary, or the
 * watchdog's expiry of an armed lockstep device. The port calls trms_bridge_service() again
 * at that time or before (a hardware timer's compare interrupt that wakes the main loop);
 * earlier calls are harmless. hal_deadline_clear(): no tick is due (not streaming). */
void hal_deadline_set(int64_t due_us);
void hal_deadline_clear(void);

/* --- sensors and outputs ---------------------------------------------------------------- */

/* The four readings of one tick, as the SAMPLE's fields (protocol.md §5: raw counts, no sign
 * or offset). Wider than the wire fields so that the core can saturate a reading that does
 * not fit and set SENSOR_RANGE: encoders as extended 64-bit counts since power-on (a narrow
 * hardware counter extended without losing edges), tachos as the converted ADC count. */
typedef struct {
    int64_t enc_yaw;
    int64_t enc_pitch;
    int32_t tacho_tail;
    int32_t tacho_main;
} trms_reading;

/* Latch and read the encoders and tachos at this tick (step 3 of §7.1). Best latched by the
 * tick timer in hardware (timer-triggered capture), else read at once. */
void hal_sensors_read(trms_reading *r);

/* The outputs of this tick (step 2 of §7.1), already clamped: tail and main in mV, held until
 * the next call. On a rig: the two DACs (or PWM shadow registers) driving the amplifiers. */
void hal_outputs_tick(int16_t tail_mv, int16_t main_mv);

/* The device disarmed between ticks (DISARM, a watchdog expiry, a new session, boot): 0 V
 * now. A rig drives both outputs to 0 V at once (and may disable its power stage); an
 * emulated plant keeps the tick's input to the end of the tick, as the Python emulator. */
void hal_outputs_off(void);

/* An ARM was accepted: the outputs go live from the next tick. A rig may enable its power
 * stage; an emulated plant starts its scenario (initial state, time 0; §7.3). */
void hal_outputs_start(void);

/* --- serial link ------------------------------------------------------------------------ */

/* Up to cap received bytes, without waiting; 0 when none are pending. */
size_t hal_serial_read(uint8_t *buf, size_t cap);

/* Queue n bytes (one whole wire frame, or a 0x00 delimiter) for sending, without waiting.
 * What does not fit is dropped; the port then starts its next write with a 0x00 so that the
 * host loses only the truncated frame (§3.2). */
void hal_serial_write(const uint8_t *data, size_t n);

/* --- system ----------------------------------------------------------------------------- */

/* Feed the MCU's own hardware watchdog (independent watchdog): called once per service. */
void hal_watchdog_kick(void);

/* Why the MCU last started: a TRMS_RESET_* value (IDENTIFY.reset_cause, §6.5). */
uint8_t hal_reset_cause(void);

#endif /* TRMS_HAL_H */
