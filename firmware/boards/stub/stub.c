/* The core alone, for measuring what it takes in flash and RAM (make target prints it): the
 * core linked with a HAL whose functions do nothing, the shared start-up and a vector table of
 * the sixteen system exceptions. Built, never run.
 *
 * What the functions return comes from volatile variables, so that the compiler cannot fold
 * the core's work away: the link keeps everything a real board's link keeps. */
#include "cortex_m4.h"
#include "hal.h"
#include "trms_bridge.h"

static volatile int64_t stub_clock;
static volatile uint8_t stub_byte;
static volatile size_t stub_pending;
static volatile int16_t stub_out;

int64_t hal_now_us(void)
{
    return stub_clock;
}

void hal_deadline_set(int64_t due_us)
{
    stub_clock = due_us;
}

void hal_deadline_clear(void)
{
}

void hal_sensors_read(trms_reading *r)
{
    r->enc_yaw = r->enc_pitch = stub_clock;
    r->tacho_tail = r->tacho_main = stub_out;
}

void hal_outputs_tick(int16_t tail_mv, int16_t main_mv)
{
    stub_out = (int16_t)(tail_mv + main_mv);
}

void hal_outputs_off(void)
{
    stub_out = 0;
}

void hal_outputs_start(void)
{
}

size_t hal_serial_read(uint8_t *buf, size_t cap)
{
    size_t n = stub_pending < cap ? stub_pending : cap;
    for (size_t i = 0; i < n; i++)
        buf[i] = stub_byte;
    return n;
}

void hal_serial_write(const uint8_t *data, size_t n)
{
    for (size_t i = 0; i < n; i++)
        stub_byte = data[i];
}

void hal_watchdog_kick(void)
{
}

uint8_t hal_reset_cause(void)
{
    return TRMS_RESET_POWER_ON;
}

int main(void)
{
    static trms_dev dev;
    trms_dev_config cfg;
    trms_dev_config_default(&cfg);
    cfg.counts_per_rev = 4096;
    cfg.tacho_nrad_s_per_count = 100000000u;
    cfg.max_mv = 2500;
    cfg.lockstep = stub_byte != 0;
    if (trms_dev_init(&dev, &cfg) != TRMS_CONFIG_OK)
        return 1;
    trms_bridge_boot(&dev);
    for (;;) {
        trms_bridge_service(&dev);
        cm4_wait_for_interrupt();
    }
}

__attribute__((section(".isr_vector"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))&_estack, cm4_reset, cm4_default_handler, cm4_default_handler,
    cm4_default_handler, cm4_default_handler, cm4_default_handler, 0, 0, 0, 0,
    cm4_default_handler, cm4_default_handler, 0, cm4_default_handler, cm4_default_handler,
};
