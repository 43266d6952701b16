/* The NUCLEO-F446RE port's pin map and the rig's numbers: what a lab checks and sets before it
 * flashes (README.md explains the wiring and the analog front end these numbers assume).
 *
 * NOT YET RUN ON HARDWARE.
 *
 * Pin map (NUCLEO-64 connectors per UM1724; alternate functions per DS10693 Table 11):
 *
 *   signal            pin   function             NUCLEO connector
 *   enc_yaw A / B     PA0   TIM5_CH1 (AF2)       CN8 A0, CN7-28
 *                     PA1   TIM5_CH2 (AF2)       CN8 A1, CN7-30
 *   enc_pitch A / B   PA15  TIM2_CH1 (AF1)       CN7-17
 *                     PB3   TIM2_CH2 (AF1)       CN9 D3, CN10-31
 *   tacho_tail        PB0   ADC1_IN8 (analog)    CN8 A3, CN7-34
 *   tacho_main        PC1   ADC1_IN11 (analog)   CN8 A4, CN7-36
 *   out_tail          PA4   DAC_OUT1 (analog)    CN8 A2, CN7-32
 *   out_main          PA5   DAC_OUT2 (analog)    CN5 D13, CN10-11 (open SB21: LED LD2 is on it)
 *   amplifier enable  PA8   GPIO out, high = on  CN9 D7, CN10-23
 *   host link         PA2   USART2_TX (AF7)      to the ST-LINK's virtual COM port (SB13)
 *                     PA3   USART2_RX (AF7)      from it (SB14)
 */
#ifndef TRMS_BOARD_CONFIG_H
#define TRMS_BOARD_CONFIG_H

/* Clocks: SYSCLK 180 MHz from the PLL (HSE 8 MHz from the ST-LINK's MCO, or HSI 16 MHz where
 * HSE does not start), APB1 45 MHz (its timers 90 MHz), APB2 90 MHz. */
#define BOARD_SYSCLK_HZ 180000000u
#define BOARD_PCLK1_HZ 45000000u
#define BOARD_TIMCLK1_HZ 90000000u

/* The host link: USART2 through the ST-LINK/V2-1's virtual COM port (USB). 921600 baud from
 * 45 MHz: BRR 49, 918367 baud (-0.35 %). */
#define BOARD_BAUD 921600u

/* The encoders: counts per revolution at the 4x decoding of TIM5/TIM2 (both edges of A and
 * B): 4096 for encoders of 1024 lines, as the feedback-33-220 preset assumes. */
#define BOARD_COUNTS_PER_REV 4096u

/* The tachos: each tick two 12-bit conversions of each, summed (0..8190), less mid-scale
 * (4095): a signed count of VDDA / 8190 at the ADC pin. The front end maps the tacho's
 * +-10 V onto 1.65 V +- 1.5 V (gain BOARD_TACHO_FE_GAIN, README.md). The rig's tacho
 * constant, BOARD_TACHO_RAD_S_PER_V, is a PLACEHOLDER: measure yours (hil probe --bump shows
 * the speed a pulse gives) and set it. */
#define BOARD_VDDA_V 3.3
#define BOARD_TACHO_FE_GAIN 0.15
#define BOARD_TACHO_RAD_S_PER_V 50.0
#define BOARD_TACHO_MID 4095
#define BOARD_TACHO_NRAD_S_PER_COUNT \
    ((uint32_t)(BOARD_VDDA_V / 8190.0 / BOARD_TACHO_FE_GAIN * BOARD_TACHO_RAD_S_PER_V * 1e9 + 0.5))

/* The outputs: DAC code 2048 is 0 V at the amplifier's input; each code step is
 * BOARD_OUT_UV_PER_CODE µV there (VDDA / 4096 x the front end's gain of 2.2: 1772.5 µV). The
 * device clamps to BOARD_MAX_MV, the TRMS 33-220's +-2.5 V input range; the DAC's buffered
 * range (0.2 .. VDDA - 0.2 V) reaches +-3.19 V. */
#define BOARD_OUT_UV_PER_CODE 1773
#define BOARD_MAX_MV 2500u

/* The tick periods served: 1 ms and slower. A SAMPLE is 37 bytes on the wire, 0.40 ms at
 * 921600 baud: a faster tick would leave the link too little room for the rest. */
#define BOARD_MIN_TICK_PERIOD_US 1000u

/* The independent watchdog: LSI (32 kHz nominal, 17..47 kHz) / 32, reload 250: 250 ms
 * nominal, 170 ms at the fastest LSI. The main loop runs at least every 65.5 ms (TIM6's
 * wrap wakes it) and kicks it every pass. */
#define BOARD_IWDG_PRESCALER 3u
#define BOARD_IWDG_RELOAD 250u

#endif /* TRMS_BOARD_CONFIG_H */
