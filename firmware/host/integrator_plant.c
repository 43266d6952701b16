/* A double integrator per axis, operation for operation as trms_link/integrator_plant.py, so
 * that the C and Python devices send the same samples for the same commands. */
#include "integrator_plant.h"

#include <math.h>

#define PI 3.141592653589793  /* math.pi */

static void reset(void *self)
{
    integrator_plant *p = self;
    for (int i = 0; i < 2; i++)
        p->angles[i] = p->rates[i] = p->inputs[i] = 0.0;
}

/* round() of Python (halves to even, the default rounding mode), as a count; a count that
 * int32 cannot hold reads as INT32_MIN, which the device reports as SENSOR_RANGE. */
static int32_t count(double x)
{
    double r = nearbyint(x);
    return (r >= -2147483647.0 && r <= 2147483647.0) ? (int32_t)r : INT32_MIN;
}

static void read_counts(void *self, int32_t counts[4])
{
    integrator_plant *p = self;
    double per_rad = p->counts_per_rev / (2.0 * PI);
    double per_rad_s = p->rotor_gain / p->tacho_rad_s_per_count;
    counts[0] = count(p->angles[0] * per_rad);
    counts[1] = count(p->angles[1] * per_rad);
    counts[2] = count(p->inputs[0] * per_rad_s);
    counts[3] = count(p->inputs[1] * per_rad_s);
}

static void advance(void *self, double u_tail_v, double u_main_v)
{
    integrator_plant *p = self;
    double dt = p->tick_period_s;
    double u[2] = {u_tail_v, u_main_v};
    for (int axis = 0; axis < 2; axis++) {
        double a = p->gain * u[axis];
        p->angles[axis] += p->rates[axis] * dt + 0.5 * a * dt * dt;
        p->rates[axis] += a * dt;
    }
    p->inputs[0] = u_tail_v;
    p->inputs[1] = u_main_v;
}

void integrator_plant_init(integrator_plant *p, host_plant *port)
{
    p->tick_period_s = 0.001;
    p->gain = 1.0;
    p->rotor_gain = 100.0;
    p->counts_per_rev = 4096;
    p->tacho_rad_s_per_count = 0.1;
    p->voltage_limit_v = 2.5;
    reset(p);
    port->self = p;
    port->reset = reset;
    port->read = read_counts;
    port->advance = advance;
    port->tick_us = 1000;
    port->counts_per_rev = (uint32_t)p->counts_per_rev;
    port->tacho_rad_s_per_count = p->tacho_rad_s_per_count;
    port->voltage_limit_v = p->voltage_limit_v;
    port->what = "double-integrator plant";
}
