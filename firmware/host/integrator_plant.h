/* The stand-in plant of trms_link/integrator_plant.py in C: a double integrator per axis,
 * for protocol work (`trms-bridge-host --plant integrator`). */
#ifndef TRMS_INTEGRATOR_PLANT_H
#define TRMS_INTEGRATOR_PLANT_H

#include "host_plant.h"

typedef struct {
    double tick_period_s;          /* one advance (s) */
    double gain;                   /* angular acceleration per volt (rad/s^2/V) */
    double rotor_gain;             /* rotor speed per volt (rad/s/V) */
    int32_t counts_per_rev;        /* encoders */
    double tacho_rad_s_per_count;  /* tachos */
    double voltage_limit_v;        /* the device's clamp (V) */
    double angles[2], rates[2], inputs[2];
} integrator_plant;

/* The Python defaults (1 ms, 1 rad/s^2/V, 100 rad/s/V, 4096 counts/rev, 0.1 rad/s per count,
 * 2.5 V), at rest, and its port. */
void integrator_plant_init(integrator_plant *p, host_plant *port);

#endif /* TRMS_INTEGRATOR_PLANT_H */
