/* The TRMS plant of firmware/plant/ behind the host build's plant interface. */
#include "trms_plant_port.h"

#include <math.h>

#include "trms_plant.h"

static trms_plant plant;  /* one per process; its noise generator alone is 2.5 KiB */

static void reset(void *self)
{
    trms_plant_reset(self);
}

static void read_counts(void *self, int32_t counts[4])
{
    trms_plant_read(self, counts);
}

static void advance(void *self, double u_tail_v, double u_main_v)
{
    trms_plant_advance(self, u_tail_v, u_main_v);
}

int trms_plant_port_load(const char *params_path, host_plant *port, const char **error)
{
    if (trms_plant_load(&plant, params_path) != 0) {
        *error = plant.error;
        return -1;
    }
    port->self = &plant;
    port->reset = reset;
    port->read = read_counts;
    port->advance = advance;
    port->tick_us = (uint32_t)nearbyint(plant.prm.sample_time_s * 1e6);
    port->counts_per_rev = (uint32_t)plant.encoder_counts_per_rev;
    port->tacho_rad_s_per_count = plant.tacho_rad_s_per_count;
    port->voltage_limit_v = plant.voltage_limit_v;
    port->what = params_path ? "TRMS plant of the params file" : "TRMS plant, default preset";
    return 0;
}
