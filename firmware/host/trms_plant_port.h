/* The C port of the TRMS plant (firmware/plant/) behind the host build's plant interface. */
#ifndef TRMS_PLANT_PORT_H
#define TRMS_PLANT_PORT_H

#include "host_plant.h"

/* Load the plant (params_path NULL: the built-in default preset) into port. Returns 0, or
 * -1 with the plant's reason for refusing the file in *error. */
int trms_plant_port_load(const char *params_path, host_plant *port, const char **error);

#endif /* TRMS_PLANT_PORT_H */
