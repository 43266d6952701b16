/* The vector table of QEMU's mps2-an386: the sixteen system exceptions of the Cortex-M4
 * (ARMv7-M ARM B1.5.3, "The vector table") and the 32 external interrupts of the AN386
 * image. No interrupt is taken (cortex_m4.h): every handler but reset is the default loop. */
#include "cortex_m4.h"

#define D cm4_default_handler

__attribute__((section(".isr_vector"), used)) static void (*const vectors[16 + 32])(void) = {
    (void (*)(void))&_estack, /* initial SP: the top of RAM */
    cm4_reset,                /* reset */
    D, D, D, D, D,            /* NMI, HardFault, MemManage, BusFault, UsageFault */
    0, 0, 0, 0,               /* reserved */
    D, D,                     /* SVCall, DebugMonitor */
    0,                        /* reserved */
    D, D,                     /* PendSV, SysTick */
    D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, /* IRQ 0..15 */
    D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, /* IRQ 16..31 */
};
