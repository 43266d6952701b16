/* The bridge's main loop over the HAL (see trms_bridge.h). */
#include "trms_bridge.h"

#include "hal.h"

void trms_bridge_boot(trms_dev *d)
{
    trms_dev_boot(d, hal_now_us(), hal_reset_cause());
}

void trms_bridge_service(trms_dev *d)
{
    uint8_t buf[TRMS_MAX_WIRE];
    size_t n;
    int64_t due;
    while ((n = hal_serial_read(buf, sizeof buf)) > 0)
        trms_dev_receive(d, buf, n, hal_now_us());
    trms_dev_poll(d, hal_now_us());
    if (trms_dev_next_deadline(d, &due))
        hal_deadline_set(due);
    else
        hal_deadline_clear();
    hal_watchdog_kick();
}
