/* The device configuration of a simulated plant, shared by the builds that serve one. */
#include "host_plant.h"

#include <math.h>

void host_plant_config(const host_plant *plant, trms_dev_config *cfg)
{
    cfg->min_tick_period_us = cfg->max_tick_period_us = plant->tick_us;
    cfg->counts_per_rev = plant->counts_per_rev;
    double nrad = nearbyint(plant->tacho_rad_s_per_count * 1e9);
    cfg->tacho_nrad_s_per_count = nrad > 0 && nrad <= 4294967295.0 ? (uint32_t)nrad : 0;
    double mv = nearbyint(plant->voltage_limit_v * 1000.0);
    cfg->max_mv = mv >= 32767.0 ? 32767 : (mv > 0 ? (uint16_t)mv : 0);
}

const char *host_plant_config_error(trms_config_error bad)
{
    switch (bad) {
    case TRMS_CONFIG_OK: return "no error";
    case TRMS_CONFIG_BAD_ENCODER: return "an encoder of 0 counts per revolution";
    case TRMS_CONFIG_BAD_TACHO: return "a tacho scale outside (0, 4.29] rad/s";
    case TRMS_CONFIG_BAD_TICK_PERIODS: return "a tick period outside 1 us .. 1 s";
    case TRMS_CONFIG_BAD_VOLTAGE: return "a voltage limit of 0";
    case TRMS_CONFIG_BAD_LATE: return "a late-tick policy";
    }
    return "an unknown reason";
}
