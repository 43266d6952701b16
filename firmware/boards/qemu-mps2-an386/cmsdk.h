/* The peripherals of QEMU's mps2-an386 that the QEMU board uses: only these registers.
 *
 * Addresses and interrupt numbers: Arm Application Note AN386 (the MPS2+ image for the
 * Cortex-M4), "memory map" and "interrupts", as QEMU's hw/arm/mps2.c models them (UART0 at
 * 0x40004000 with its receive interrupt on IRQ 0 and transmit on IRQ 1; TIMER0 at 0x40000000
 * on IRQ 8, TIMER1 at 0x40001000 on IRQ 9; every APB peripheral clocked at 25 MHz).
 * Registers: Cortex-M System Design Kit Technical Reference Manual (ARM DDI 0479C), "APB
 * UART" (DATA, STATE, CTRL, INTSTATUS/INTCLEAR, BAUDDIV) and "APB timer" (CTRL, VALUE,
 * RELOAD, INTSTATUS/INTCLEAR).
 */
#ifndef TRMS_CMSDK_H
#define TRMS_CMSDK_H

#include "cortex_m4.h"

#define MPS2_PCLK_HZ 25000000u

/* APB UART */
#define UART0_BASE 0x40004000u
#define UART_DATA(b) CM4_REG((b) + 0x00u)
#define UART_STATE(b) CM4_REG((b) + 0x04u)
#define UART_STATE_TXFULL (1u << 0)
#define UART_STATE_RXFULL (1u << 1)
#define UART_CTRL(b) CM4_REG((b) + 0x08u)
#define UART_CTRL_TX_EN (1u << 0)
#define UART_CTRL_RX_EN (1u << 1)
#define UART_CTRL_TX_INTEN (1u << 2)
#define UART_CTRL_RX_INTEN (1u << 3)
#define UART_INTCLEAR(b) CM4_REG((b) + 0x0Cu)
#define UART_INT_TX (1u << 0)
#define UART_INT_RX (1u << 1)
#define UART_BAUDDIV(b) CM4_REG((b) + 0x10u)  /* PCLK / baud, at least 16 */
#define UART0_RX_IRQ 0u
#define UART0_TX_IRQ 1u

/* APB timer: a 32-bit down-counter at PCLK that reloads at 0 and then raises its interrupt. */
#define TIMER0_BASE 0x40000000u
#define TIMER1_BASE 0x40001000u
#define TIMER_CTRL(b) CM4_REG((b) + 0x00u)
#define TIMER_CTRL_EN (1u << 0)
#define TIMER_CTRL_IRQ_EN (1u << 3)
#define TIMER_VALUE(b) CM4_REG((b) + 0x04u)
#define TIMER_RELOAD(b) CM4_REG((b) + 0x08u)
#define TIMER_INTCLEAR(b) CM4_REG((b) + 0x0Cu)
#define TIMER0_IRQ 8u
#define TIMER1_IRQ 9u

#endif /* TRMS_CMSDK_H */
