/* The start-up every Cortex-M4F board shares (see cortex_m4.h); the vector table is the
 * board's own (its interrupt count differs). */
#include "cortex_m4.h"

int main(void);

void cm4_reset(void)
{
    /* No interrupt is ever taken (cortex_m4.h): PRIMASK from the first instruction. */
    __asm volatile("cpsid i" ::: "memory");
    /* The FPU before any floating-point instruction: the code is built for the hard-float
     * ABI (B3.2.20; the ISB makes the new access rights apply to what follows, A7.7.37). */
    SCB_CPACR |= SCB_CPACR_CP10_CP11_FULL;
    __asm volatile("dsb\n\tisb" ::: "memory");
    const uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;)
        *dst++ = *src++;
    for (uint32_t *dst = &_sbss; dst < &_ebss;)
        *dst++ = 0;
    main();
    for (;;)
        cm4_wait_for_interrupt();
}

void cm4_default_handler(void)
{
    for (;;) {
    }
}
