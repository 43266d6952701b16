/* The Cortex-M4 core registers the boards use, and the start-up every board shares.
 *
 * Addresses and bits from the ARMv7-M Architecture Reference Manual (ARM DDI 0403E), each
 * cited by section; nothing else of CMSIS is needed.
 *
 * The boards run everything in one context and take no interrupt: PRIMASK stays set from
 * reset (cm4_start), the peripherals that must wake the main loop have their NVIC lines
 * enabled, and WFI returns when one of them becomes pending even though PRIMASK keeps it
 * from being taken (B1.5.19, "Wait For Interrupt"). The main loop then clears the pending
 * bits and the peripherals' flags before it looks at them again, so no event is lost between
 * a check and the WFI.
 */
#ifndef TRMS_CORTEX_M4_H
#define TRMS_CORTEX_M4_H

#include <stdint.h>

#define CM4_REG(addr) (*(volatile uint32_t *)(addr))

/* B3.2.2 System control block: VTOR (B3.2.5), CPACR (B3.2.20). */
#define SCB_VTOR CM4_REG(0xE000ED08u)
#define SCB_CPACR CM4_REG(0xE000ED88u)
#define SCB_CPACR_CP10_CP11_FULL (0xFu << 20)  /* CP10 and CP11: full access (the FPU) */

/* B3.4 Nested Vectored Interrupt Controller: ISER (B3.4.4) and ICPR (B3.4.7), one bit per
 * external interrupt, 32 to a register. */
#define NVIC_ISER(n) CM4_REG(0xE000E100u + 4u * (n))
#define NVIC_ICPR(n) CM4_REG(0xE000E280u + 4u * (n))

static inline void nvic_enable(unsigned irq)
{
    NVIC_ISER(irq / 32u) = 1u << (irq % 32u);
}

static inline void nvic_clear_pending(unsigned irq)
{
    NVIC_ICPR(irq / 32u) = 1u << (irq % 32u);
}

/* WFI (A7.7.261), with the memory accesses before it complete (DSB, A7.7.33). */
static inline void cm4_wait_for_interrupt(void)
{
    __asm volatile("dsb\n\twfi" ::: "memory");
}

/* The reset handler of every board (cm4_start.c): PRIMASK set, the FPU on, .data copied from
 * flash, .bss zeroed, then main(). The linker script gives the symbols below. */
void cm4_reset(void);
/* Where an unexpected exception ends: a loop, which the board's watchdog (if any) resets. */
void cm4_default_handler(void);

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;

#endif /* TRMS_CORTEX_M4_H */
