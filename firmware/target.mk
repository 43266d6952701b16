# The cross-compiled bridge: the core for a Cortex-M4F with arm-none-eabi-gcc. Included by
# the Makefile (one line); its targets, all under build/arm/:
#
#   make target   trms-bridge-nucleo-f446re.elf (.bin)  the NUCLEO-F446RE port (boards/nucleo-f446re)
#                 trms-core-stub.elf                   the core against a HAL that does nothing
#                                                      (boards/stub): what the core alone takes
#                 then arm-none-eabi-size of both, and of the core's objects
#   make qemu     trms-bridge-qemu.elf                 the core with QEMU's mps2-an386 as its board
#                                                      and the C plant inside (boards/qemu-mps2-an386)
#
# Every object is built with -Wall -Wextra -Werror at -Os, one section per function and per
# object so that the link (--gc-sections) keeps only what is called.

ARM_PREFIX ?= arm-none-eabi-
ARM_CC := $(ARM_PREFIX)gcc
ARM_SIZE := $(ARM_PREFIX)size
ARM_OBJCOPY := $(ARM_PREFIX)objcopy
ARM_BUILD := $(BUILD)/arm
ARM_ARCH := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
ARM_CFLAGS := -std=c99 -Wall -Wextra -Werror -Os -g -ffunction-sections -fdata-sections \
              -fno-common $(ARM_ARCH) -Icore -Iboards/common -Ihost -Iplant -MMD -MP
ARM_LDFLAGS := $(ARM_ARCH) -nostartfiles -Wl,--gc-sections \
               -Lboards/common --specs=nano.specs

ARM_CORE_SRCS := $(CORE_SRCS) core/trms_bridge.c
ARM_START_SRCS := boards/common/cm4_start.c
STUB_SRCS := boards/stub/stub.c
NUCLEO_SRCS := $(wildcard boards/nucleo-f446re/*.c)
QEMU_SRCS := $(wildcard boards/qemu-mps2-an386/*.c) host/host_plant.c host/integrator_plant.c \
             host/trms_plant_port.c $(PLANT_SRCS)

arm_objs = $(patsubst %.c,$(ARM_BUILD)/%.o,$(1))
ARM_CORE_OBJS := $(call arm_objs,$(ARM_CORE_SRCS))
STUB_OBJS := $(call arm_objs,$(ARM_START_SRCS) $(STUB_SRCS)) $(ARM_CORE_OBJS)
NUCLEO_OBJS := $(call arm_objs,$(ARM_START_SRCS) $(NUCLEO_SRCS)) $(ARM_CORE_OBJS)
QEMU_OBJS := $(call arm_objs,$(ARM_START_SRCS) $(QEMU_SRCS)) $(ARM_CORE_OBJS)

STUB_ELF := $(ARM_BUILD)/trms-core-stub.elf
NUCLEO_ELF := $(ARM_BUILD)/trms-bridge-nucleo-f446re.elf
QEMU_ELF := $(ARM_BUILD)/trms-bridge-qemu.elf

.PHONY: target qemu

target: $(NUCLEO_ELF) $(NUCLEO_ELF:.elf=.bin) $(STUB_ELF)
	@echo "== the core's objects (before the link drops what is not called)"
	@$(ARM_SIZE) $(ARM_CORE_OBJS)
	@echo "== the core alone (a HAL that does nothing) and the NUCLEO-F446RE image"
	@$(ARM_SIZE) $(STUB_ELF) $(NUCLEO_ELF)

qemu: $(QEMU_ELF)
	@$(ARM_SIZE) $(QEMU_ELF)

# The plant keeps its arithmetic (PLANT_CFLAGS); so do the plants' ports beside it.
$(ARM_BUILD)/plant/%.o $(ARM_BUILD)/host/%.o: ARM_EXTRA := $(PLANT_CFLAGS)

$(ARM_BUILD)/%.o: %.c target.mk Makefile
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_CFLAGS) $(ARM_EXTRA) -c $< -o $@

$(STUB_ELF): $(STUB_OBJS) boards/stub/stub.ld boards/common/cm4_sections.ld
	$(ARM_CC) $(ARM_LDFLAGS) -T boards/stub/stub.ld -Wl,-Map=$@.map -o $@ $(STUB_OBJS)

$(NUCLEO_ELF): $(NUCLEO_OBJS) boards/nucleo-f446re/stm32f446re.ld boards/common/cm4_sections.ld
	$(ARM_CC) $(ARM_LDFLAGS) -T boards/nucleo-f446re/stm32f446re.ld -Wl,-Map=$@.map -o $@ \
	    $(NUCLEO_OBJS)

$(NUCLEO_ELF:.elf=.bin): $(NUCLEO_ELF)
	$(ARM_OBJCOPY) -O binary $< $@

# newlib's rdimon: stdio and file access over semihosting (the params file, QEMU's stderr).
$(QEMU_ELF): $(QEMU_OBJS) boards/qemu-mps2-an386/mps2_an386.ld boards/common/cm4_sections.ld
	$(ARM_CC) $(ARM_LDFLAGS) --specs=rdimon.specs -T boards/qemu-mps2-an386/mps2_an386.ld \
	    -Wl,-Map=$@.map -o $@ $(QEMU_OBJS) -lm

-include $(wildcard $(ARM_BUILD)/*/*.d $(ARM_BUILD)/*/*/*.d)
