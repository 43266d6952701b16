/* The STM32F446's vector table: the sixteen system exceptions of the Cortex-M4 (ARMv7-M ARM
 * B1.5.3) and its 97 interrupts (RM0390 §10.1.3, Table 38), at the start of flash (the boot
 * region at 0x08000000, aliased at 0). No interrupt is taken (cortex_m4.h): every handler but
 * reset is the default loop, which the independent watchdog ends. */
#include "cortex_m4.h"
#include "stm32f446.h"

#define D cm4_default_handler

__attribute__((section(".isr_vector"), used))
static void (*const vectors[16 + STM32F446_IRQS])(void) = {
    [0] = (void (*)(void))&_estack,  /* initial SP: the top of SRAM */
    [1] = cm4_reset,
    [2] = D, [3] = D, [4] = D, [5] = D, [6] = D,  /* NMI, HardFault, MemManage, BusFault, UsageFault */
    [11] = D, [12] = D,                           /* SVCall, DebugMonitor */
    [14] = D, [15] = D,                           /* PendSV, SysTick */
    [16 ... 16 + STM32F446_IRQS - 1] = D,
};
