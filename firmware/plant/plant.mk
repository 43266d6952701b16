# The C port of the TRMS plant. The firmware's Makefile includes this file
# (`-include plant/plant.mk`), compiles $(PLANT_SRCS) with $(PLANT_CFLAGS) and links -lm;
# it also works alone: make -C firmware -f plant/plant.mk plant-test
#
# PLANT_CFLAGS keep the compiler from changing the arithmetic, which must stay the Python's
# operation for operation (hil/plant.py): no fused multiply-add (-ffp-contract=off), no
# sin+cos pair turned into one sincos call, no pow(x, 2.0) turned into x * x (CPython calls
# libm's sin, cos and pow).

PLANT_DIR := $(patsubst %/,%,$(dir $(lastword $(MAKEFILE_LIST))))
PLANT_SRCS := $(PLANT_DIR)/trms_plant.c
PLANT_HDRS := $(PLANT_DIR)/trms_plant.h $(PLANT_DIR)/default_preset.h
PLANT_CFLAGS := -I$(PLANT_DIR) -ffp-contract=off -fno-builtin-sin -fno-builtin-cos \
                -fno-builtin-pow
PLANT_BUILD := $(PLANT_DIR)/../build
PLANT_DRIVER := $(PLANT_BUILD)/plant-driver

# Included before the firmware's own targets, this file must not become its default goal.
plant_default_goal := $(.DEFAULT_GOAL)

.PHONY: plant-test
plant-test: $(PLANT_DRIVER)

$(PLANT_DRIVER): $(PLANT_SRCS) $(PLANT_DIR)/plant_driver.c $(PLANT_HDRS) $(PLANT_DIR)/plant.mk
	@mkdir -p $(@D)
	$(CC) -std=c99 -Wall -Wextra -Werror -O2 $(PLANT_CFLAGS) -o $@ $(PLANT_SRCS) \
	    $(PLANT_DIR)/plant_driver.c -lm

.DEFAULT_GOAL := $(plant_default_goal)
