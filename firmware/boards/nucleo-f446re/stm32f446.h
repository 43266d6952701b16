/* The STM32F446 registers the NUCLEO-F446RE port uses, and only those.
 *
 * Written from the reference manual, RM0390 (Rev 6), "STM32F446xx advanced Arm-based 32-bit
 * MCUs": base addresses from §2.2.2 (memory map, Table 1), each register's offset and bits
 * from the section cited beside it, interrupt numbers from §10.1.3 (vector table, Table 38),
 * alternate functions from the STM32F446xC/E datasheet (DS10693, Table 11). No vendor header
 * or HAL: a register is added here when the port needs it, with its section.
 *
 * NOT YET CHECKED ON A BOARD: this port compiles (CI builds it) but has not run on hardware;
 * bringing it up includes checking each address and bit below against your copy of RM0390.
 */
#ifndef TRMS_STM32F446_H
#define TRMS_STM32F446_H

#include "cortex_m4.h"

/* --- base addresses (§2.2.2, Table 1) ------------------------------------------------------ */
#define TIM2_BASE 0x40000000u
#define TIM5_BASE 0x40000C00u
#define TIM6_BASE 0x40001000u
#define TIM7_BASE 0x40001400u
#define IWDG_BASE 0x40003000u
#define USART2_BASE 0x40004400u
#define PWR_BASE 0x40007000u
#define DAC_BASE 0x40007400u
#define ADC1_BASE 0x40012000u
#define ADC_COMMON_BASE 0x40012300u
#define GPIOA_BASE 0x40020000u
#define GPIOB_BASE 0x40020400u
#define GPIOC_BASE 0x40020800u
#define RCC_BASE 0x40023800u
#define FLASH_BASE 0x40023C00u
#define DMA1_BASE 0x40026000u

/* --- FLASH (§3.9.1 FLASH_ACR) -------------------------------------------------------------- */
#define FLASH_ACR CM4_REG(FLASH_BASE + 0x00u)
#define FLASH_ACR_LATENCY_5WS 5u           /* 150 < HCLK <= 180 MHz at 2.7..3.6 V (§3.4.1, Table 5) */
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)

/* --- PWR (§5.4.1 PWR_CR, §5.4.2 PWR_CSR; over-drive: §5.1.4) ------------------------------- */
#define PWR_CR CM4_REG(PWR_BASE + 0x00u)
#define PWR_CR_VOS_SCALE1 (3u << 14)
#define PWR_CR_ODEN (1u << 16)
#define PWR_CR_ODSWEN (1u << 17)
#define PWR_CSR CM4_REG(PWR_BASE + 0x04u)
#define PWR_CSR_ODRDY (1u << 16)
#define PWR_CSR_ODSWRDY (1u << 17)

/* --- RCC (§6.3) ------------------------------------------------------------------------- */
#define RCC_CR CM4_REG(RCC_BASE + 0x00u)         /* §6.3.1 */
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_HSEBYP (1u << 18)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR CM4_REG(RCC_BASE + 0x04u)    /* §6.3.2: M [5:0], N [14:6], P [17:16], */
#define RCC_PLLCFGR_SRC_HSE (1u << 22)           /* source [22], Q [27:24], R [30:28] */
#define RCC_CFGR CM4_REG(RCC_BASE + 0x08u)       /* §6.3.3 */
#define RCC_CFGR_SW_PLL 2u                       /* SW [1:0]: PLL_P */
#define RCC_CFGR_SWS_MASK (3u << 2)
#define RCC_CFGR_SWS_PLL (2u << 2)
#define RCC_CFGR_PPRE1_DIV4 (5u << 10)           /* APB1 = HCLK / 4 = 45 MHz */
#define RCC_CFGR_PPRE2_DIV2 (4u << 13)           /* APB2 = HCLK / 2 = 90 MHz */
#define RCC_AHB1ENR CM4_REG(RCC_BASE + 0x30u)    /* §6.3.10 */
#define RCC_AHB1ENR_GPIOAEN (1u << 0)
#define RCC_AHB1ENR_GPIOBEN (1u << 1)
#define RCC_AHB1ENR_GPIOCEN (1u << 2)
#define RCC_AHB1ENR_DMA1EN (1u << 21)
#define RCC_APB1ENR CM4_REG(RCC_BASE + 0x40u)    /* §6.3.13 */
#define RCC_APB1ENR_TIM2EN (1u << 0)
#define RCC_APB1ENR_TIM5EN (1u << 3)
#define RCC_APB1ENR_TIM6EN (1u << 4)
#define RCC_APB1ENR_TIM7EN (1u << 5)
#define RCC_APB1ENR_USART2EN (1u << 17)
#define RCC_APB1ENR_PWREN (1u << 28)
#define RCC_APB1ENR_DACEN (1u << 29)
#define RCC_APB2ENR CM4_REG(RCC_BASE + 0x44u)    /* §6.3.14 */
#define RCC_APB2ENR_ADC1EN (1u << 8)
#define RCC_CSR CM4_REG(RCC_BASE + 0x74u)        /* §6.3.21: reset flags */
#define RCC_CSR_RMVF (1u << 24)
#define RCC_CSR_BORRSTF (1u << 25)
#define RCC_CSR_PINRSTF (1u << 26)
#define RCC_CSR_PORRSTF (1u << 27)
#define RCC_CSR_SFTRSTF (1u << 28)
#define RCC_CSR_IWDGRSTF (1u << 29)
#define RCC_CSR_WWDGRSTF (1u << 30)

/* --- GPIO (§7.4) ------------------------------------------------------------------------ */
#define GPIO_MODER(b) CM4_REG((b) + 0x00u)       /* §7.4.1: 2 bits a pin */
#define GPIO_MODE_OUTPUT 1u
#define GPIO_MODE_AF 2u
#define GPIO_MODE_ANALOG 3u
#define GPIO_OSPEEDR(b) CM4_REG((b) + 0x08u)     /* §7.4.3 */
#define GPIO_PUPDR(b) CM4_REG((b) + 0x0Cu)       /* §7.4.4: 1 pull-up, 2 pull-down */
#define GPIO_PULL_UP 1u
#define GPIO_PULL_DOWN 2u
#define GPIO_BSRR(b) CM4_REG((b) + 0x18u)        /* §7.4.7: set [15:0], reset [31:16] */
#define GPIO_AFR(b, pin) CM4_REG((b) + ((pin) < 8u ? 0x20u : 0x24u))  /* §7.4.9-10: 4 bits */

/* --- DMA (§9.5; USART2 requests: DMA1 channel 4, RX on stream 5, TX on stream 6, §9.3.3
 * Table 28) -------------------------------------------------------------------------------- */
#define DMA_HISR(b) CM4_REG((b) + 0x04u)         /* §9.5.2 */
#define DMA_HIFCR(b) CM4_REG((b) + 0x0Cu)        /* §9.5.4 */
#define DMA_HI_STREAM5_ALL (0x3Du << 6)          /* FEIF5, DMEIF5, TEIF5, HTIF5, TCIF5 */
#define DMA_HI_STREAM6_ALL (0x3Du << 16)         /* FEIF6, DMEIF6, TEIF6, HTIF6, TCIF6 */
#define DMA_SCR(b, s) CM4_REG((b) + 0x10u + 0x18u * (s))    /* §9.5.5 */
#define DMA_SCR_EN (1u << 0)
#define DMA_SCR_HTIE (1u << 3)
#define DMA_SCR_TCIE (1u << 4)
#define DMA_SCR_DIR_M2P (1u << 6)
#define DMA_SCR_CIRC (1u << 8)
#define DMA_SCR_MINC (1u << 10)
#define DMA_SCR_CHSEL(c) ((uint32_t)(c) << 25)
#define DMA_SNDTR(b, s) CM4_REG((b) + 0x14u + 0x18u * (s))  /* §9.5.6 */
#define DMA_SPAR(b, s) CM4_REG((b) + 0x18u + 0x18u * (s))   /* §9.5.7 */
#define DMA_SM0AR(b, s) CM4_REG((b) + 0x1Cu + 0x18u * (s))  /* §9.5.8 */

/* --- ADC (§13.13) ------------------------------------------------------------------------ */
#define ADC_SR(b) CM4_REG((b) + 0x00u)           /* §13.13.1 */
#define ADC_SR_JEOC (1u << 2)
#define ADC_CR1(b) CM4_REG((b) + 0x04u)          /* §13.13.2 */
#define ADC_CR1_SCAN (1u << 8)
#define ADC_CR2(b) CM4_REG((b) + 0x08u)          /* §13.13.3 */
#define ADC_CR2_ADON (1u << 0)
#define ADC_CR2_JSWSTART (1u << 22)
#define ADC_SMPR1(b) CM4_REG((b) + 0x0Cu)        /* §13.13.4: channels 10..18, 3 bits each */
#define ADC_SMPR2(b) CM4_REG((b) + 0x10u)        /* §13.13.5: channels 0..9 */
#define ADC_SMP_56_CYCLES 3u
#define ADC_JSQR(b) CM4_REG((b) + 0x38u)         /* §13.13.12: JL [21:20], JSQ4..1 5 bits each */
#define ADC_JDR(b, n) CM4_REG((b) + 0x38u + 4u * (n))  /* §13.13.13: JDR1..JDR4 */
#define ADC_CCR CM4_REG(ADC_COMMON_BASE + 0x04u) /* §13.13.16 */
#define ADC_CCR_ADCPRE_DIV4 (1u << 16)           /* ADCCLK = PCLK2 / 4 = 22.5 MHz */

/* --- DAC (§14.5) ------------------------------------------------------------------------ */
#define DAC_CR CM4_REG(DAC_BASE + 0x00u)         /* §14.5.1 */
#define DAC_CR_EN1 (1u << 0)
#define DAC_CR_EN2 (1u << 16)
#define DAC_DHR12RD CM4_REG(DAC_BASE + 0x20u)    /* §14.5.9: channel 1 [11:0], channel 2 [27:16] */

/* --- TIM2..TIM5 (§17.4; encoder interface mode: §17.3.12) --------------------------------- */
#define TIM_CR1(b) CM4_REG((b) + 0x00u)          /* §17.4.1, §19.4.1 */
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_URS (1u << 2)
#define TIM_CR1_OPM (1u << 3)
#define TIM_SMCR(b) CM4_REG((b) + 0x08u)         /* §17.4.3 */
#define TIM_SMCR_SMS_ENCODER3 3u                 /* count on every edge of TI1 and TI2 */
#define TIM_DIER(b) CM4_REG((b) + 0x0Cu)         /* §17.4.4, §19.4.3 */
#define TIM_DIER_UIE (1u << 0)
#define TIM_SR(b) CM4_REG((b) + 0x10u)           /* §17.4.5, §19.4.4 */
#define TIM_EGR(b) CM4_REG((b) + 0x14u)          /* §17.4.6, §19.4.5 */
#define TIM_EGR_UG (1u << 0)
#define TIM_CCMR1(b) CM4_REG((b) + 0x18u)        /* §17.4.7 (input capture mode) */
#define TIM_CCMR1_CC1S_TI1 (1u << 0)
#define TIM_CCMR1_IC1F(f) ((uint32_t)(f) << 4)
#define TIM_CCMR1_CC2S_TI2 (1u << 8)
#define TIM_CCMR1_IC2F(f) ((uint32_t)(f) << 12)
#define TIM_CCER(b) CM4_REG((b) + 0x20u)         /* §17.4.9: CC1E/CC2E off, CCxP/CCxNP 0 */
#define TIM_CNT(b) CM4_REG((b) + 0x24u)          /* §17.4.10, §19.4.6 */
#define TIM_PSC(b) CM4_REG((b) + 0x28u)          /* §17.4.11, §19.4.7 */
#define TIM_ARR(b) CM4_REG((b) + 0x2Cu)          /* §17.4.12, §19.4.8 */

/* --- IWDG (§20.4) ------------------------------------------------------------------------ */
#define IWDG_KR CM4_REG(IWDG_BASE + 0x00u)       /* §20.4.1 */
#define IWDG_KR_UNLOCK 0x5555u
#define IWDG_KR_RELOAD 0xAAAAu
#define IWDG_KR_START 0xCCCCu
#define IWDG_PR CM4_REG(IWDG_BASE + 0x04u)       /* §20.4.2: 3 is LSI / 32 */
#define IWDG_RLR CM4_REG(IWDG_BASE + 0x08u)      /* §20.4.3 */
#define IWDG_SR CM4_REG(IWDG_BASE + 0x0Cu)       /* §20.4.4: PVU, RVU */

/* --- USART (§25.6; baud rate: §25.4.4) ----------------------------------------------------- */
#define USART_SR(b) CM4_REG((b) + 0x00u)         /* §25.6.1 */
#define USART_SR_ORE (1u << 3)
#define USART_DR(b) CM4_REG((b) + 0x04u)         /* §25.6.2 */
#define USART_BRR(b) CM4_REG((b) + 0x08u)        /* §25.6.3: 16 x USARTDIV at OVER8 = 0 */
#define USART_CR1(b) CM4_REG((b) + 0x0Cu)        /* §25.6.4 */
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_UE (1u << 13)
#define USART_CR3(b) CM4_REG((b) + 0x14u)        /* §25.6.6 */
#define USART_CR3_DMAR (1u << 6)
#define USART_CR3_DMAT (1u << 7)

/* --- interrupts (§10.1.3, Table 38): the ones that wake the main loop -------------------- */
#define IRQ_DMA1_STREAM5 16u
#define IRQ_DMA1_STREAM6 17u
#define IRQ_USART2 38u
#define IRQ_TIM6_DAC 54u
#define IRQ_TIM7 55u
#define STM32F446_IRQS 97u

#endif /* TRMS_STM32F446_H */
