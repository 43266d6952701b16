/* The bridge's main loop over the HAL: the device fed from the serial port and the clock.
 *
 * A port calls trms_bridge_boot() once after its hardware is up, then trms_bridge_service()
 * whenever a byte arrives or the deadline it set through hal_deadline_set() is reached (and
 * may call it more often), sleeping in between.
 */
#ifndef TRMS_BRIDGE_H
#define TRMS_BRIDGE_H

#include "trms_device.h"

/* Boot the device: the announcement, with the reset cause of hal_reset_cause(). */
void trms_bridge_boot(trms_dev *d);

/* Feed every pending received byte, run the due ticks, set the next deadline, kick the
 * hardware watchdog. */
void trms_bridge_service(trms_dev *d);

#endif /* TRMS_BRIDGE_H */
