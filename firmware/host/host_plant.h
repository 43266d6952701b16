/* What the host build's HAL drives: a plant stepped once per tick, as trms_link.device's
 * PlantPort (reset, read, advance; start is a reset, as hil.sim_device.TrmsPlantPort's). */
#ifndef TRMS_HOST_PLANT_H
#define TRMS_HOST_PLANT_H

#include <stdint.h>

#include "trms_device.h"

typedef struct {
    void *self;
    void (*reset)(void *self);                       /* power-on and ARM: x = x0, tick 0 */
    void (*read)(void *self, int32_t counts[4]);     /* enc_yaw, enc_pitch, tacho_tail, tacho_main */
    void (*advance)(void *self, double u_tail_v, double u_main_v);  /* one tick, input held */
    uint32_t tick_us;                 /* one advance (µs): the only tick period served */
    uint32_t counts_per_rev;          /* both encoders */
    double tacho_rad_s_per_count;     /* both tachos */
    double voltage_limit_v;           /* the device clamps its outputs to +- this */
    const char *what;                 /* a description for the log */
} host_plant;

/* The plant's part of a device configuration, the same in every build that serves a
 * simulated plant (the host build, the QEMU board): its tick as the only period, its encoder
 * counts per revolution, its tacho scale (nrad/s a count; 0 where it does not fit, which
 * trms_dev_init refuses) and its voltage limit (mV, at most 32767). */
void host_plant_config(const host_plant *plant, trms_dev_config *cfg);

/* Why trms_dev_init refused a configuration, for the log. */
const char *host_plant_config_error(trms_config_error bad);

#endif /* TRMS_HOST_PLANT_H */
