/* The bridge on an ST NUCLEO-F446RE (STM32F446RE, Cortex-M4F at 180 MHz): clocks, the HAL of
 * core/hal.h on the chip's peripherals, and main.
 *
 * NOT YET RUN ON HARDWARE: it compiles (make -C firmware target, in CI); README.md lists what
 * bringing it up must check.
 *
 *   clock     TIM6, 1 MHz, 16 bits, extended to 64 bits; its wrap (65.5 ms) wakes the loop
 *   deadline  TIM7, one pulse at 1 MHz (at most 60 ms ahead; an early wake is harmless)
 *   encoders  TIM5 (yaw) and TIM2 (pitch): the chip's two 32-bit timers in encoder mode, so a
 *             count never wraps between two reads; extended to 64 bits all the same
 *   tachos    ADC1's injected group: IN8, IN11, IN8, IN11 started at the tick, summed pairwise
 *   outputs   DAC1 channels 1 and 2 (both at once through DHR12RD); PA8 enables the amplifiers
 *   link      USART2 at 921600 baud, both ways by DMA: a circular receive buffer and a transmit
 *             ring sent in one or two transfers
 *   watchdog  IWDG, 250 ms, kicked every pass of the main loop
 *
 * No interrupt is taken (cortex_m4.h): the main loop clears the flags of the sources that
 * wake it (USART2 receiving, DMA receive half/full, DMA transmit done, TIM6, TIM7), serves the
 * core, and sleeps in WFI. A received byte raises RXNE until the DMA takes it, a few cycles,
 * which the NVIC latches as pending: enough to wake the loop.
 */
#include "board_config.h"
#include "hal.h"
#include "stm32f446.h"
#include "trms_bridge.h"

#define FIRMWARE_VERSION ((0u << 16) | (1u << 8) | 0u)
#define UID_BASE 0x1FFF7A10u  /* RM0390 "Device electronic signature": 96-bit unique ID */
#define RX_SIZE 512u          /* a power of two: 5.5 ms of bytes at 921600 baud */
#define TX_SIZE 1024u         /* a power of two */
#define RX_STREAM 5u
#define TX_STREAM 6u
#define DMA_CHANNEL_USART2 4u
#define DEADLINE_MAX_US 60000
#define ADC_TIMEOUT_LOOPS 2000u  /* the four conversions take 12 µs; this is far more */

static uint8_t reset_cause;
static uint16_t clock_last;
static int64_t clock_us;
static bool deadline_passed;
static int64_t enc_yaw, enc_pitch;
static uint32_t enc_yaw_last, enc_pitch_last;
static uint8_t rx_buf[RX_SIZE];
static uint32_t rx_tail;                /* the next byte to read, 0..RX_SIZE-1 */
static uint8_t tx_ring[TX_SIZE];
static uint32_t tx_head, tx_tail;       /* free-running; the ring holds head - tail bytes */
static uint32_t tx_in_flight;           /* bytes of the transfer under way */
static bool need_delimiter;

/* --- pins -------------------------------------------------------------------------------- */

static void pin_mode(uint32_t port, unsigned pin, uint32_t mode)
{
    GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2 * pin))) | (mode << (2 * pin));
}

static void pin_af(uint32_t port, unsigned pin, uint32_t af)
{
    unsigned shift = 4u * (pin % 8u);
    GPIO_AFR(port, pin) = (GPIO_AFR(port, pin) & ~(0xFu << shift)) | (af << shift);
    pin_mode(port, pin, GPIO_MODE_AF);
}

static void pin_pull(uint32_t port, unsigned pin, uint32_t pull)
{
    GPIO_PUPDR(port) = (GPIO_PUPDR(port) & ~(3u << (2 * pin))) | (pull << (2 * pin));
}

static void amplifiers_enable(bool on)
{
    GPIO_BSRR(GPIOA_BASE) = on ? 1u << 8 : 1u << (8 + 16);
}

/* --- clocks (RM0390 §5.1.4, the over-drive sequence; §6.3) ------------------------------ */

static bool wait_set(volatile uint32_t *reg, uint32_t mask, uint32_t loops)
{
    while (!(*reg & mask))
        if (--loops == 0)
            return false;
    return true;
}

static void clocks_init(void)
{
    RCC_APB1ENR |= RCC_APB1ENR_PWREN;
    (void)RCC_APB1ENR;
    PWR_CR |= PWR_CR_VOS_SCALE1;
    /* HSE bypass: the ST-LINK's 8 MHz MCO on PH0 (the NUCLEO's default, UM1724 §6.7.1);
     * without it, the HSI's 16 MHz. PLL input 2 MHz, VCO 360 MHz, SYSCLK = VCO / 2. */
    RCC_CR |= RCC_CR_HSEBYP | RCC_CR_HSEON;
    bool hse = wait_set(&RCC_CR, RCC_CR_HSERDY, 200000u);
    uint32_t m = hse ? 4u : 8u;
    RCC_PLLCFGR = m | (180u << 6) | (0u << 16) | (hse ? RCC_PLLCFGR_SRC_HSE : 0u) |
                  (8u << 24) | (2u << 28);
    RCC_CR |= RCC_CR_PLLON;
    PWR_CR |= PWR_CR_ODEN;
    wait_set(&PWR_CSR, PWR_CSR_ODRDY, 1000000u);
    PWR_CR |= PWR_CR_ODSWEN;
    wait_set(&PWR_CSR, PWR_CSR_ODSWRDY, 1000000u);
    FLASH_ACR = FLASH_ACR_LATENCY_5WS | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    RCC_CFGR = RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2;  /* AHB = SYSCLK */
    wait_set(&RCC_CR, RCC_CR_PLLRDY, 1000000u);
    RCC_CFGR |= RCC_CFGR_SW_PLL;
    while ((RCC_CFGR & RCC_CFGR_SWS_MASK) != RCC_CFGR_SWS_PLL) {
    }
}

static uint8_t read_reset_cause(void)
{
    uint32_t csr = RCC_CSR;
    RCC_CSR |= RCC_CSR_RMVF;
    /* Every reset pulls NRST low, so PINRSTF comes with the others: it is looked at last. */
    if (csr & (RCC_CSR_IWDGRSTF | RCC_CSR_WWDGRSTF))
        return TRMS_RESET_WATCHDOG;
    if (csr & RCC_CSR_SFTRSTF)
        return TRMS_RESET_SOFTWARE;
    if (csr & RCC_CSR_PORRSTF)
        return TRMS_RESET_POWER_ON;
    if (csr & RCC_CSR_BORRSTF)
        return TRMS_RESET_BROWNOUT;
    if (csr & RCC_CSR_PINRSTF)
        return TRMS_RESET_EXTERNAL;
    return TRMS_RESET_POWER_ON;
}

/* --- peripherals ------------------------------------------------------------------------ */

static void watchdog_init(void)
{
    IWDG_KR = IWDG_KR_START;  /* starts the LSI too */
    IWDG_KR = IWDG_KR_UNLOCK;
    IWDG_PR = BOARD_IWDG_PRESCALER;
    IWDG_RLR = BOARD_IWDG_RELOAD;
    while (IWDG_SR & 3u) {  /* PVU, RVU: the new values reach the LSI domain */
    }
    IWDG_KR = IWDG_KR_RELOAD;
}

static void timers_init(void)
{
    /* TIM6: the µs clock. TIM7: the deadline (one pulse). PSC takes effect at an update. */
    TIM_PSC(TIM6_BASE) = BOARD_TIMCLK1_HZ / 1000000u - 1u;
    TIM_ARR(TIM6_BASE) = 0xFFFFu;
    TIM_EGR(TIM6_BASE) = TIM_EGR_UG;
    TIM_SR(TIM6_BASE) = 0;
    TIM_DIER(TIM6_BASE) = TIM_DIER_UIE;
    TIM_CR1(TIM6_BASE) = TIM_CR1_URS | TIM_CR1_CEN;
    TIM_PSC(TIM7_BASE) = BOARD_TIMCLK1_HZ / 1000000u - 1u;
    TIM_EGR(TIM7_BASE) = TIM_EGR_UG;
    TIM_SR(TIM7_BASE) = 0;
    TIM_DIER(TIM7_BASE) = TIM_DIER_UIE;
    /* TIM5, TIM2: encoder mode 3 (x4), inputs filtered over 8 samples at 90 MHz (89 ns). */
    const uint32_t encoders[2] = {TIM5_BASE, TIM2_BASE};
    for (unsigned i = 0; i < 2; i++) {
        uint32_t t = encoders[i];
        TIM_CCMR1(t) = TIM_CCMR1_CC1S_TI1 | TIM_CCMR1_IC1F(3) | TIM_CCMR1_CC2S_TI2 |
                       TIM_CCMR1_IC2F(3);
        TIM_CCER(t) = 0;
        TIM_SMCR(t) = TIM_SMCR_SMS_ENCODER3;
        TIM_ARR(t) = 0xFFFFFFFFu;
        TIM_CNT(t) = 0;
        TIM_CR1(t) = TIM_CR1_CEN;
    }
}

static void analog_init(void)
{
    /* DAC: both channels buffered, no trigger (DHR reaches the output one APB1 cycle after
     * the write): 0 V before the pins leave their reset state. */
    DAC_CR = DAC_CR_EN1 | DAC_CR_EN2;
    DAC_DHR12RD = 2048u | (2048u << 16);
    /* ADC1: 12 bits, scan, the injected group IN8, IN11, IN8, IN11 (JL = 3: four), 56
     * cycles of sampling each at 22.5 MHz: 12 µs for the four. */
    ADC_CCR = ADC_CCR_ADCPRE_DIV4;
    ADC_CR1(ADC1_BASE) = ADC_CR1_SCAN;
    ADC_SMPR2(ADC1_BASE) = ADC_SMP_56_CYCLES << (3 * 8);
    ADC_SMPR1(ADC1_BASE) = ADC_SMP_56_CYCLES << (3 * (11 - 10));
    ADC_JSQR(ADC1_BASE) = (3u << 20) | (11u << 15) | (8u << 10) | (11u << 5) | 8u;
    ADC_CR2(ADC1_BASE) = ADC_CR2_ADON;  /* stabilises (3 µs) long before the first tick */
}

static void serial_init(void)
{
    USART_BRR(USART2_BASE) = (BOARD_PCLK1_HZ + BOARD_BAUD / 2u) / BOARD_BAUD;
    USART_CR3(USART2_BASE) = USART_CR3_DMAR | USART_CR3_DMAT;
    DMA_SPAR(DMA1_BASE, RX_STREAM) = USART2_BASE + 0x04u;
    DMA_SM0AR(DMA1_BASE, RX_STREAM) = (uint32_t)rx_buf;
    DMA_SNDTR(DMA1_BASE, RX_STREAM) = RX_SIZE;
    DMA_SCR(DMA1_BASE, RX_STREAM) = DMA_SCR_CHSEL(DMA_CHANNEL_USART2) | DMA_SCR_MINC |
                                    DMA_SCR_CIRC | DMA_SCR_HTIE | DMA_SCR_TCIE | DMA_SCR_EN;
    DMA_SPAR(DMA1_BASE, TX_STREAM) = USART2_BASE + 0x04u;
    USART_CR1(USART2_BASE) = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
}

static void board_init(void)
{
    reset_cause = read_reset_cause();
    watchdog_init();  /* first: a clock that never locks ends in a reset, not a hang */
    clocks_init();
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN | RCC_AHB1ENR_GPIOBEN | RCC_AHB1ENR_GPIOCEN |
                   RCC_AHB1ENR_DMA1EN;
    RCC_APB1ENR |= RCC_APB1ENR_TIM2EN | RCC_APB1ENR_TIM5EN | RCC_APB1ENR_TIM6EN |
                   RCC_APB1ENR_TIM7EN | RCC_APB1ENR_USART2EN | RCC_APB1ENR_DACEN;
    RCC_APB2ENR |= RCC_APB2ENR_ADC1EN;
    (void)RCC_APB2ENR;

    amplifiers_enable(false);
    pin_mode(GPIOA_BASE, 8, GPIO_MODE_OUTPUT);
    pin_af(GPIOA_BASE, 0, 2);   /* TIM5_CH1 */
    pin_af(GPIOA_BASE, 1, 2);   /* TIM5_CH2 */
    pin_af(GPIOA_BASE, 15, 1);  /* TIM2_CH1 (was JTDI; SWD stays on PA13/PA14) */
    pin_af(GPIOB_BASE, 3, 1);   /* TIM2_CH2 (was SWO) */
    pin_pull(GPIOA_BASE, 0, GPIO_PULL_UP);
    pin_pull(GPIOA_BASE, 1, GPIO_PULL_UP);
    pin_pull(GPIOA_BASE, 15, GPIO_PULL_UP);
    pin_pull(GPIOB_BASE, 3, GPIO_PULL_UP);
    pin_af(GPIOA_BASE, 2, 7);   /* USART2_TX */
    pin_af(GPIOA_BASE, 3, 7);   /* USART2_RX */
    pin_pull(GPIOA_BASE, 3, GPIO_PULL_UP);
    GPIO_OSPEEDR(GPIOA_BASE) |= 2u << (2 * 2);  /* TX: fast */
    /* Analog pins before the DAC is enabled (RM0390 chapter 14: an enabled channel drives its
     * pin, whose digital input would otherwise draw current). */
    pin_mode(GPIOA_BASE, 4, GPIO_MODE_ANALOG);  /* DAC_OUT1 */
    pin_mode(GPIOA_BASE, 5, GPIO_MODE_ANALOG);  /* DAC_OUT2 */
    pin_mode(GPIOB_BASE, 0, GPIO_MODE_ANALOG);  /* ADC1_IN8 */
    pin_mode(GPIOC_BASE, 1, GPIO_MODE_ANALOG);  /* ADC1_IN11 */
    analog_init();
    timers_init();
    serial_init();

    nvic_enable(IRQ_DMA1_STREAM5);
    nvic_enable(IRQ_DMA1_STREAM6);
    nvic_enable(IRQ_USART2);
    nvic_enable(IRQ_TIM6_DAC);
    nvic_enable(IRQ_TIM7);
}

/* --- the HAL ---------------------------------------------------------------------------- */

int64_t hal_now_us(void)
{
    uint16_t c = (uint16_t)TIM_CNT(TIM6_BASE);
    clock_us += (uint16_t)(c - clock_last);
    clock_last = c;
    return clock_us;
}

void hal_deadline_set(int64_t due_us)
{
    TIM_CR1(TIM7_BASE) = 0;
    TIM_SR(TIM7_BASE) = 0;
    int64_t left = due_us - hal_now_us();
    if (left <= 1) {
        deadline_passed = true;
        return;
    }
    if (left > DEADLINE_MAX_US)
        left = DEADLINE_MAX_US;
    TIM_CNT(TIM7_BASE) = 0;
    TIM_ARR(TIM7_BASE) = (uint32_t)left - 1u;
    TIM_CR1(TIM7_BASE) = TIM_CR1_OPM | TIM_CR1_URS | TIM_CR1_CEN;
}

void hal_deadline_clear(void)
{
    TIM_CR1(TIM7_BASE) = 0;
    TIM_SR(TIM7_BASE) = 0;
}

void hal_sensors_read(trms_reading *r)
{
    ADC_SR(ADC1_BASE) = 0;
    ADC_CR2(ADC1_BASE) |= ADC_CR2_JSWSTART;
    /* The encoders while the ADC converts; a 32-bit difference never misses a wrap. */
    uint32_t yaw = TIM_CNT(TIM5_BASE), pitch = TIM_CNT(TIM2_BASE);
    enc_yaw += (int32_t)(yaw - enc_yaw_last);
    enc_pitch += (int32_t)(pitch - enc_pitch_last);
    enc_yaw_last = yaw;
    enc_pitch_last = pitch;
    r->enc_yaw = enc_yaw;
    r->enc_pitch = enc_pitch;
    if (!wait_set(&ADC_SR(ADC1_BASE), ADC_SR_JEOC, ADC_TIMEOUT_LOOPS)) {
        /* No conversion: a count no tacho gives, which the core reports as SENSOR_RANGE. */
        r->tacho_tail = r->tacho_main = INT32_MIN;
        return;
    }
    r->tacho_tail = (int32_t)(ADC_JDR(ADC1_BASE, 1) + ADC_JDR(ADC1_BASE, 3)) - BOARD_TACHO_MID;
    r->tacho_main = (int32_t)(ADC_JDR(ADC1_BASE, 2) + ADC_JDR(ADC1_BASE, 4)) - BOARD_TACHO_MID;
}

/* mV at the amplifier input to a DAC code, rounded half away from zero. */
static uint32_t dac_code(int16_t mv)
{
    int32_t uv = (int32_t)mv * 1000;
    int32_t half = BOARD_OUT_UV_PER_CODE / 2;
    int32_t code = 2048 + (uv >= 0 ? uv + half : uv - half) / BOARD_OUT_UV_PER_CODE;
    return code < 0 ? 0u : (code > 4095 ? 4095u : (uint32_t)code);
}

void hal_outputs_tick(int16_t tail_mv, int16_t main_mv)
{
    DAC_DHR12RD = dac_code(tail_mv) | (dac_code(main_mv) << 16);
}

void hal_outputs_off(void)
{
    DAC_DHR12RD = 2048u | (2048u << 16);
    amplifiers_enable(false);
}

void hal_outputs_start(void)
{
    amplifiers_enable(true);
}

size_t hal_serial_read(uint8_t *buf, size_t cap)
{
    uint32_t head = (RX_SIZE - DMA_SNDTR(DMA1_BASE, RX_STREAM)) % RX_SIZE;
    size_t n = 0;
    while (n < cap && rx_tail != head) {
        buf[n++] = rx_buf[rx_tail];
        rx_tail = (rx_tail + 1u) % RX_SIZE;
    }
    return n;
}

/* Start the next transmit transfer when the last is done: from the ring's tail to its head,
 * or to its end (the rest follows in a second transfer). */
static void tx_pump(void)
{
    if (DMA_SCR(DMA1_BASE, TX_STREAM) & DMA_SCR_EN)
        return;
    tx_tail += tx_in_flight;
    tx_in_flight = 0;
    if (tx_tail == tx_head)
        return;
    uint32_t start = tx_tail % TX_SIZE;
    uint32_t n = tx_head - tx_tail;
    if (n > TX_SIZE - start)
        n = TX_SIZE - start;
    DMA_HIFCR(DMA1_BASE) = DMA_HI_STREAM6_ALL;
    DMA_SM0AR(DMA1_BASE, TX_STREAM) = (uint32_t)&tx_ring[start];
    DMA_SNDTR(DMA1_BASE, TX_STREAM) = n;
    tx_in_flight = n;
    DMA_SCR(DMA1_BASE, TX_STREAM) = DMA_SCR_CHSEL(DMA_CHANNEL_USART2) | DMA_SCR_MINC |
                                    DMA_SCR_DIR_M2P | DMA_SCR_TCIE | DMA_SCR_EN;
}

void hal_serial_write(const uint8_t *data, size_t n)
{
    uint32_t room = TX_SIZE - (tx_head - tx_tail);
    if (n + (need_delimiter ? 1u : 0u) > room) {  /* the host reads too slowly */
        need_delimiter = true;
        return;
    }
    if (need_delimiter) {
        tx_ring[tx_head++ % TX_SIZE] = 0;
        need_delimiter = false;
    }
    for (size_t i = 0; i < n; i++)
        tx_ring[tx_head++ % TX_SIZE] = data[i];
    tx_pump();
}

void hal_watchdog_kick(void)
{
    IWDG_KR = IWDG_KR_RELOAD;
}

uint8_t hal_reset_cause(void)
{
    return reset_cause;
}

/* --- main -------------------------------------------------------------------------------- */

static uint64_t device_uid(void)
{
    const volatile uint32_t *uid = (const volatile uint32_t *)UID_BASE;
    return ((uint64_t)(uid[2] ^ uid[1]) << 32) | uid[0];
}

int main(void)
{
    static trms_dev dev;
    board_init();
    trms_dev_config cfg;
    trms_dev_config_default(&cfg);  /* free-run, late ticks skipped */
    cfg.device_uid = device_uid();
    cfg.firmware_version = FIRMWARE_VERSION;
    cfg.min_tick_period_us = BOARD_MIN_TICK_PERIOD_US;
    cfg.counts_per_rev = BOARD_COUNTS_PER_REV;
    cfg.tacho_nrad_s_per_count = BOARD_TACHO_NRAD_S_PER_COUNT;
    cfg.max_mv = BOARD_MAX_MV;
    if (trms_dev_init(&dev, &cfg) != TRMS_CONFIG_OK)
        cm4_default_handler();  /* a wrong board_config.h: the watchdog resets, again */
    trms_bridge_boot(&dev);
    tx_pump();
    for (;;) {
        /* Clear the wake-up flags first: what happens from here on wakes the next WFI. */
        TIM_SR(TIM6_BASE) = 0;
        TIM_SR(TIM7_BASE) = 0;
        DMA_HIFCR(DMA1_BASE) = DMA_HI_STREAM5_ALL | DMA_HI_STREAM6_ALL;  /* EN tells tx_pump */
        if (USART_SR(USART2_BASE) & USART_SR_ORE)  /* the DMA missed a byte: clear, go on */
            (void)USART_DR(USART2_BASE);
        nvic_clear_pending(IRQ_DMA1_STREAM5);
        nvic_clear_pending(IRQ_DMA1_STREAM6);
        nvic_clear_pending(IRQ_USART2);
        nvic_clear_pending(IRQ_TIM6_DAC);
        nvic_clear_pending(IRQ_TIM7);
        deadline_passed = false;
        trms_bridge_service(&dev);
        tx_pump();
        bool rx_waiting = rx_tail != (RX_SIZE - DMA_SNDTR(DMA1_BASE, RX_STREAM)) % RX_SIZE;
        bool tx_ready = tx_head != tx_tail + tx_in_flight &&
                        !(DMA_SCR(DMA1_BASE, TX_STREAM) & DMA_SCR_EN);
        if (!deadline_passed && !rx_waiting && !tx_ready)
            cm4_wait_for_interrupt();
    }
}
