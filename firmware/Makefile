# The bridge firmware. `make host` builds, under build/:
#   trms-bridge-host    the core with a host HAL on a pseudo-terminal (host/main.c)
#   test_vectors        the C codec as a filter, for the golden-vector tests
#   libtrms_harness.so  the core on an injected clock, for the Python conformance tests
# The TRMS plant (plant/, its own plant.mk) is linked in when it is there; without it the
# host build serves only --plant integrator.

CC ?= cc
CFLAGS_STRICT := -std=c99 -Wall -Wextra -Werror -O2
BUILD := build

CODEC_SRCS := core/trms_frame.c core/trms_msg.c
CORE_SRCS := $(CODEC_SRCS) core/trms_device.c
CORE_HDRS := $(wildcard core/*.h)
HOST_SRCS := core/trms_bridge.c host/main.c host/host_plant.c host/integrator_plant.c
HOST_HDRS := $(wildcard host/*.h)
HOST_CFLAGS := -Icore -Ihost
HOST_LIBS := -lm

# The plant engineer's: PLANT_SRCS (paths from this directory) and PLANT_CFLAGS.
-include plant/plant.mk
ifneq ($(strip $(PLANT_SRCS)),)
HOST_SRCS += host/trms_plant_port.c $(PLANT_SRCS)
HOST_HDRS += $(wildcard plant/*.h)
HOST_CFLAGS += -Iplant -DTRMS_HOST_HAVE_PLANT=1 $(PLANT_CFLAGS)
endif

.PHONY: host clean

host: $(BUILD)/trms-bridge-host $(BUILD)/test_vectors $(BUILD)/libtrms_harness.so

$(BUILD):
	mkdir -p $@

$(BUILD)/trms-bridge-host: $(CORE_SRCS) $(HOST_SRCS) $(CORE_HDRS) $(HOST_HDRS) Makefile | $(BUILD)
	$(CC) $(CFLAGS_STRICT) $(HOST_CFLAGS) -o $@ $(CORE_SRCS) $(HOST_SRCS) $(HOST_LIBS)

$(BUILD)/test_vectors: tests/test_vectors.c $(CODEC_SRCS) $(CORE_HDRS) Makefile | $(BUILD)
	$(CC) $(CFLAGS_STRICT) -Icore -o $@ tests/test_vectors.c $(CODEC_SRCS)

$(BUILD)/libtrms_harness.so: tests/harness.c $(CORE_SRCS) $(CORE_HDRS) Makefile | $(BUILD)
	$(CC) $(CFLAGS_STRICT) -Icore -fPIC -shared -o $@ tests/harness.c $(CORE_SRCS)

clean:
	rm -rf $(BUILD)
include fuzz.mk
include target.mk
