/* plant-driver: the C plant driven by a script, for tests/test_firmware_plant.py.
 *
 *     plant-driver [PARAMS] < SCRIPT
 *
 * Loads PARAMS (a file written by `hil export-plant`; without it the built-in preset) and
 * runs SCRIPT, one command a line, as a device would call the plant:
 *     reset                 trms_plant_reset
 *     read                  trms_plant_read; prints "read ENC_YAW ENC_PITCH TACHO_TAIL TACHO_MAIN"
 *     advance U_TAIL U_MAIN trms_plant_advance (V)
 *     state                 prints "state TICK YAW PITCH YAW_RATE PITCH_RATE U_TAIL U_MAIN"
 * Doubles are printed with %.17g, so they read back as the same doubles.
 * Exit 0; 2 when PARAMS does not load or a command is malformed (the reason on stderr).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "trms_plant.h"

static trms_plant plant; /* static: the struct holds the noise generator's 2.5 KiB */

static int volts(const char *tok, double *out)
{
    char *end;
    if (tok == NULL)
        return -1;
    *out = strtod(tok, &end);
    return end == tok || *end != '\0' ? -1 : 0;
}

int main(int argc, char **argv)
{
    char line[256];
    long n = 0;
    if (argc > 2) {
        fprintf(stderr, "usage: plant-driver [PARAMS] < SCRIPT\n");
        return 2;
    }
    if (trms_plant_load(&plant, argc == 2 ? argv[1] : NULL) != 0) {
        fprintf(stderr, "plant-driver: %s\n", plant.error);
        return 2;
    }
    while (fgets(line, sizeof line, stdin) != NULL) {
        char *cmd = strtok(line, " \t\r\n");
        n++;
        if (cmd == NULL)
            continue;
        if (strcmp(cmd, "reset") == 0) {
            trms_plant_reset(&plant);
        } else if (strcmp(cmd, "read") == 0) {
            int32_t c[4];
            trms_plant_read(&plant, c);
            printf("read %ld %ld %ld %ld\n", (long)c[0], (long)c[1], (long)c[2], (long)c[3]);
        } else if (strcmp(cmd, "advance") == 0) {
            double ut, um;
            if (volts(strtok(NULL, " \t\r\n"), &ut) || volts(strtok(NULL, " \t\r\n"), &um)) {
                fprintf(stderr, "plant-driver: script line %ld: expected 'advance U_TAIL "
                        "U_MAIN' (V)\n", n);
                return 2;
            }
            trms_plant_advance(&plant, ut, um);
        } else if (strcmp(cmd, "state") == 0) {
            const double *x = plant.x;
            printf("state %llu %.17g %.17g %.17g %.17g %.17g %.17g\n",
                   (unsigned long long)plant.tick, x[0], x[1], x[2], x[3], x[4], x[5]);
        } else {
            fprintf(stderr, "plant-driver: script line %ld: unknown command '%.40s'\n", n, cmd);
            return 2;
        }
    }
    return 0;
}
