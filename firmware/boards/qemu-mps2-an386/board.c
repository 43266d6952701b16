/* trms-bridge-qemu: the bridge firmware built for a Cortex-M4F, on QEMU's mps2-an386, with a
 * plant inside: the cross-compiled core run as a lab's board runs it, over a serial port.
 *
 *   qemu-system-arm -M mps2-an386 -display none -monitor none -serial pty \
 *       -semihosting-config enable=on,target=native,arg=trms-bridge-qemu[,arg=OPTION...] \
 *       -kernel trms-bridge-qemu.elf
 *
 * OPTIONs are the host build's (firmware/host/main.c): [--lockstep | --free-run]
 * [--plant trms|integrator] [--params FILE]; lockstep is the default here. They come in by
 * semihosting (SYS_GET_CMDLINE), a params file is read by semihosting (newlib's rdimon), and
 * the description and usage errors go to QEMU's stderr; a usage error exits QEMU with 2.
 * QEMU prints where the pty is ("char device redirected to /dev/pts/N").
 *
 * The HAL: the µs clock is TIMER0 (25 MHz, extended to 64 bits), the deadline TIMER1, the
 * serial link UART0 (QEMU's pty), the sensors and outputs a plant stepped once per tick as the
 * host build steps it (the input of a tick integrated after its SAMPLE went out, the scenario
 * restarted at every ARM). No interrupt is taken (cortex_m4.h): the main loop sleeps in WFI
 * until UART0 receives or can send again or TIMER1 reaches the deadline.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cmsdk.h"
#include "hal.h"
#include "integrator_plant.h"
#include "trms_bridge.h"
#include "trms_plant_port.h"

#define PROG "trms-bridge-qemu"
#define DEVICE_UID 0x554d45514d525454ull  /* "TTRMQEMU" read as a little-endian u64 */
#define FIRMWARE_VERSION ((0u << 16) | (1u << 8) | 0u)
#define BAUD 921600u                      /* QEMU moves bytes at its own pace; for the record */
#define TX_RING 4096u                     /* a power of two */
#define TICKS_PER_US (MPS2_PCLK_HZ / 1000000u)

/* --- semihosting (ARM IHI 0073, "Semihosting for AArch32 and AArch64") ------------------- */

#define SYS_GET_CMDLINE 0x15
#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATION_EXIT 0x20026

static int semihost(int op, void *arg)
{
    register int r0 __asm("r0") = op;
    register void *r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static void semihost_exit(int code)
{
    uint32_t block[2] = {ADP_STOPPED_APPLICATION_EXIT, (uint32_t)code};
    semihost(SYS_EXIT_EXTENDED, block);
    for (;;)
        cm4_wait_for_interrupt();
}

extern void initialise_monitor_handles(void);  /* newlib's rdimon: stdio over semihosting */

/* --- the HAL ---------------------------------------------------------------------------- */

static uint32_t clock_last = 0xFFFFFFFFu;  /* TIMER0's VALUE at the last read */
static uint64_t clock_ticks;                /* PCLK periods since TIMER0 started */
static bool deadline_passed;                /* set when hal_deadline_set got a time gone by */
static uint8_t tx_ring[TX_RING];
static uint32_t tx_head, tx_tail;           /* free-running; the ring holds head - tail bytes */
static bool need_delimiter;
static uint32_t dropped_bytes;
static host_plant plant;
static bool pending;                        /* a tick's input not yet integrated */
static double pending_tail_v, pending_main_v;

int64_t hal_now_us(void)
{
    uint32_t v = TIMER_VALUE(TIMER0_BASE);
    clock_ticks += (uint32_t)(clock_last - v);  /* a down-counter over 2^32 values */
    clock_last = v;
    return (int64_t)(clock_ticks / TICKS_PER_US);
}

void hal_deadline_set(int64_t due_us)
{
    TIMER_CTRL(TIMER1_BASE) = 0;
    TIMER_INTCLEAR(TIMER1_BASE) = 1;
    int64_t left = due_us - hal_now_us();
    if (left <= 0) {
        deadline_passed = true;
        return;
    }
    uint64_t ticks = (uint64_t)left * TICKS_PER_US;
    TIMER_RELOAD(TIMER1_BASE) = 0xFFFFFFFFu;  /* after the deadline: quiet for 171 s */
    TIMER_VALUE(TIMER1_BASE) = ticks < 0xFFFFFFFFu ? (uint32_t)ticks : 0xFFFFFFFFu;
    TIMER_CTRL(TIMER1_BASE) = TIMER_CTRL_EN | TIMER_CTRL_IRQ_EN;
}

void hal_deadline_clear(void)
{
    TIMER_CTRL(TIMER1_BASE) = 0;
    TIMER_INTCLEAR(TIMER1_BASE) = 1;
}

/* Integrate the last tick with its input held, after its SAMPLE went out (the host build's
 * order, so that both send the Python emulator's samples). */
static void settle(void)
{
    if (pending) {
        pending = false;
        plant.advance(plant.self, pending_tail_v, pending_main_v);
    }
}

void hal_sensors_read(trms_reading *r)
{
    int32_t counts[4];
    plant.read(plant.self, counts);
    r->enc_yaw = counts[0];
    r->enc_pitch = counts[1];
    r->tacho_tail = counts[2];
    r->tacho_main = counts[3];
}

void hal_outputs_tick(int16_t tail_mv, int16_t main_mv)
{
    settle();
    pending = true;
    pending_tail_v = tail_mv / 1000.0;
    pending_main_v = main_mv / 1000.0;
}

void hal_outputs_off(void)
{
    /* The emulated plant keeps the tick's input to the end of the tick, as the host build. */
}

void hal_outputs_start(void)
{
    settle();
    plant.reset(plant.self);  /* the scenario starts at every ARM (protocol.md §7.3) */
}

size_t hal_serial_read(uint8_t *buf, size_t cap)
{
    size_t n = 0;
    while (n < cap && (UART_STATE(UART0_BASE) & UART_STATE_RXFULL))
        buf[n++] = (uint8_t)UART_DATA(UART0_BASE);
    return n;
}

/* Move queued bytes to the UART while it takes them; when some are left, its transmit
 * interrupt (pending, never taken) wakes the main loop to send the rest. */
static void tx_pump(void)
{
    while (tx_tail != tx_head && !(UART_STATE(UART0_BASE) & UART_STATE_TXFULL))
        UART_DATA(UART0_BASE) = tx_ring[tx_tail++ % TX_RING];
    uint32_t ctrl = UART_CTRL_TX_EN | UART_CTRL_RX_EN | UART_CTRL_RX_INTEN;
    UART_CTRL(UART0_BASE) = tx_tail != tx_head ? ctrl | UART_CTRL_TX_INTEN : ctrl;
}

void hal_serial_write(const uint8_t *data, size_t n)
{
    uint32_t room = TX_RING - (tx_head - tx_tail);
    if (n + (need_delimiter ? 1u : 0u) > room) {  /* the host leaves too much unread */
        dropped_bytes += n;
        need_delimiter = true;
        return;
    }
    if (need_delimiter) {
        tx_ring[tx_head++ % TX_RING] = 0;
        need_delimiter = false;
    }
    for (size_t i = 0; i < n; i++)
        tx_ring[tx_head++ % TX_RING] = data[i];
    tx_pump();
}

void hal_watchdog_kick(void)
{
    /* The MPS2 has no independent watchdog that QEMU's mps2-an386 models. */
}

uint8_t hal_reset_cause(void)
{
    return TRMS_RESET_POWER_ON;
}

/* --- the board -------------------------------------------------------------------------- */

static int usage(const char *fmt, const char *arg)
{
    fprintf(stderr, PROG ": ");
    fprintf(stderr, fmt, arg);
    fprintf(stderr, " (usage: " PROG " [--lockstep | --free-run] [--plant trms|integrator]"
                    " [--params FILE])\n");
    return 2;
}

/* The semihosting command line split at spaces (QEMU joins its arg= values with one). */
static int split_args(char *line, char **argv, int max)
{
    int argc = 0;
    for (char *p = line; *p && argc < max;) {
        while (*p == ' ')
            *p++ = 0;
        if (!*p)
            break;
        argv[argc++] = p;
        while (*p && *p != ' ')
            p++;
    }
    return argc;
}

static int setup(trms_dev *dev)
{
    static char line[512];
    struct {
        char *buf;
        int len;
    } cmdline = {line, (int)sizeof line - 1};
    char *argv[16];
    int argc = semihost(SYS_GET_CMDLINE, &cmdline) == 0 ? split_args(line, argv, 16) : 0;
    int lockstep = 1, use_integrator = 0;
    const char *params = NULL;
    for (int i = 1; i < argc; i++) {  /* argv[0]: the program's name */
        const char *a = argv[i];
        if (strcmp(a, "--lockstep") == 0) {
            lockstep = 1;
        } else if (strcmp(a, "--free-run") == 0) {
            lockstep = 0;
        } else if (strcmp(a, "--plant") == 0 || strcmp(a, "--params") == 0) {
            if (i + 1 >= argc)
                return usage("%s needs a value", a);
            const char *v = argv[++i];
            if (strcmp(a, "--params") == 0)
                params = v;
            else if (strcmp(v, "integrator") == 0)
                use_integrator = 1;
            else if (strcmp(v, "trms") == 0)
                use_integrator = 0;
            else
                return usage("--plant %s: expected trms or integrator", v);
        } else {
            return usage("unknown argument %s", a);
        }
    }

    static integrator_plant integrator;
    if (use_integrator) {
        if (params)
            return usage("--plant integrator takes no --params (%s)", params);
        integrator_plant_init(&integrator, &plant);
    } else {
        const char *error = "";
        if (trms_plant_port_load(params, &plant, &error) != 0) {
            fprintf(stderr, PROG ": --params %s: %s\n", params ? params : "(built-in)", error);
            return 2;
        }
    }

    trms_dev_config cfg;
    trms_dev_config_default(&cfg);
    cfg.lockstep = lockstep != 0;
    /* The plant steps once per tick and QEMU runs when the host lets it: a late tick slips
     * the clock, as the host build's (protocol.md §7.2). */
    cfg.late = TRMS_LATE_SLIP;
    cfg.device_uid = DEVICE_UID;
    cfg.firmware_version = FIRMWARE_VERSION;
    host_plant_config(&plant, &cfg);
    trms_config_error bad = trms_dev_init(dev, &cfg);
    if (bad != TRMS_CONFIG_OK) {
        fprintf(stderr, PROG ": the plant cannot be served: %s\n", host_plant_config_error(bad));
        return 2;
    }
    fprintf(stderr, PROG ": %s device, %s, %lu us ticks, Cortex-M4F on QEMU mps2-an386, UART0\n",
            lockstep ? "lockstep" : "free-run", plant.what, (unsigned long)plant.tick_us);
    return 0;
}

static void peripherals_init(void)
{
    TIMER_CTRL(TIMER0_BASE) = 0;
    TIMER_RELOAD(TIMER0_BASE) = 0xFFFFFFFFu;
    TIMER_VALUE(TIMER0_BASE) = 0xFFFFFFFFu;
    /* Its wrap (every 171.8 s) wakes the main loop, which reads the clock: the extension to
     * 64 bits never misses one. */
    TIMER_CTRL(TIMER0_BASE) = TIMER_CTRL_EN | TIMER_CTRL_IRQ_EN;
    hal_deadline_clear();
    UART_BAUDDIV(UART0_BASE) = MPS2_PCLK_HZ / BAUD;
    UART_CTRL(UART0_BASE) = UART_CTRL_TX_EN | UART_CTRL_RX_EN | UART_CTRL_RX_INTEN;
    nvic_enable(UART0_RX_IRQ);
    nvic_enable(UART0_TX_IRQ);
    nvic_enable(TIMER0_IRQ);
    nvic_enable(TIMER1_IRQ);
}

int main(void)
{
    static trms_dev dev;
    initialise_monitor_handles();
    int bad = setup(&dev);
    if (bad)
        semihost_exit(bad);
    peripherals_init();
    trms_bridge_boot(&dev);
    tx_pump();
    for (;;) {
        /* Clear the wake-up flags first: what happens from here on wakes the next WFI. */
        UART_INTCLEAR(UART0_BASE) = UART_INT_RX | UART_INT_TX;
        TIMER_INTCLEAR(TIMER0_BASE) = 1;
        nvic_clear_pending(UART0_RX_IRQ);
        nvic_clear_pending(UART0_TX_IRQ);
        nvic_clear_pending(TIMER0_IRQ);
        nvic_clear_pending(TIMER1_IRQ);
        deadline_passed = false;
        trms_bridge_service(&dev);
        tx_pump();
        settle();
        uint32_t state = UART_STATE(UART0_BASE);
        bool can_send = tx_tail != tx_head && !(state & UART_STATE_TXFULL);
        if (!deadline_passed && !(state & UART_STATE_RXFULL) && !can_send)
            cm4_wait_for_interrupt();
    }
}
