/* What the host build's HAL drives: a plant stepped once per tick, as trms_link.device's
 * PlantPort (reset, read, advance; start is a reset, as hil.sim_device.TrmsPlantPort's). */
#ifndef TRMS_HOST_PLANT_H
#define TRMS_HOST_PLANT_H

#include <stdint.h>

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

#endif /* TRMS_HOST_PLANT_H */
