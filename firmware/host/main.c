/* trms-bridge-host: the bridge firmware's core with a host HAL on a pseudo-terminal.
 *
 *   trms-bridge-host [--pty] [--lockstep | --free-run] [--plant trms|integrator] [--params FILE]
 *                    [--rt-priority N]
 *
 * Prints the pty's path on the first stdout line (a host opens it as a serial port, like
 * `hil emulate`'s), a description on stderr, and serves until SIGINT or SIGTERM: then the
 * outputs go to 0 V, the port closes and it exits 0. Usage errors: one line, exit 2.
 *
 * The HAL: the clock is CLOCK_MONOTONIC; the sensors and outputs are a plant stepped once per
 * tick (the C TRMS plant of firmware/plant/, or the double integrator); the serial link is
 * the pty's master end. Free-run ticks follow the clock, and when this process is scheduled
 * late its clock slips as the Python emulator's does (protocol.md §7.2: its plant steps once
 * per tick and has no real time to keep). Lockstep is the Python emulator's lockstep.
 * A free-running device keeps real time, as the rig's microcontroller does: it runs at
 * SCHED_FIFO (--rt-priority, default 50 as runtime.rt_priority; 0: normal) with its memory
 * locked where the system allows, as `hil emulate` does; lockstep time is simulated and
 * needs no priority.
 */
#define _XOPEN_SOURCE 700

#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <sched.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/select.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>
#ifdef __linux__
#include <sys/prctl.h>
#endif

#include "hal.h"
#include "integrator_plant.h"
#include "trms_bridge.h"
#ifdef TRMS_HOST_HAVE_PLANT
#include "trms_plant_port.h"
#endif

#define PROG "trms-bridge-host"
#define DEVICE_UID 0x54534f484d525454ull   /* "TTRMHOST" read as a little-endian u64 */
#define FIRMWARE_VERSION ((0u << 16) | (1u << 8) | 0u)
#define TX_BUFFER 16384
#define DEADLINE_SPIN_US 200  /* poll, not sleep, this close to a tick (a sleep wakes late) */
#define DEFAULT_RT_PRIORITY 50

/* --- the HAL ---------------------------------------------------------------------------- */

static int master_fd = -1;
static uint8_t tx[TX_BUFFER];
static size_t tx_len;
static int need_delimiter;      /* the last write was cut short: start the next with 0x00 */
static uint64_t dropped_bytes;
static int has_deadline;
static int64_t deadline_us;
static host_plant plant;
static int pending;             /* a tick's input not yet integrated */
static double pending_tail_v, pending_main_v;

int64_t hal_now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
}

void hal_deadline_set(int64_t due_us)
{
    has_deadline = 1;
    deadline_us = due_us;
}

void hal_deadline_clear(void)
{
    has_deadline = 0;
}

/* Integrate the last tick with its input held (Python's DeviceCore.settle): after its
 * SAMPLE went out, so the integration stays off the host's round trip. */
static void settle(void)
{
    if (pending) {
        pending = 0;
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
    settle();  /* the previous tick first, if the loop has not yet */
    pending = 1;
    pending_tail_v = tail_mv / 1000.0;
    pending_main_v = main_mv / 1000.0;
}

void hal_outputs_off(void)
{
    /* The emulated plant keeps the tick's input to the end of the tick (protocol.md §8.3:
     * the emulator zeroes from the next tick), so its samples match the Python emulator's. */
}

void hal_outputs_start(void)
{
    settle();
    plant.reset(plant.self);  /* the scenario starts at every ARM (§7.3) */
}

size_t hal_serial_read(uint8_t *buf, size_t cap)
{
    ssize_t n = read(master_fd, buf, cap);
    return n > 0 ? (size_t)n : 0;  /* EAGAIN: nothing; EIO cannot happen while we hold the slave */
}

void hal_serial_write(const uint8_t *data, size_t n)
{
    if (tx_len == 0 && need_delimiter)
        tx[tx_len++] = 0;
    if (n > sizeof tx - tx_len) {  /* more than a host leaves unread for long: dropped */
        dropped_bytes += n;
        need_delimiter = 1;
        return;
    }
    memcpy(tx + tx_len, data, n);
    tx_len += n;
}

void hal_watchdog_kick(void)
{
    /* No hardware watchdog on a host. */
}

uint8_t hal_reset_cause(void)
{
    return TRMS_RESET_POWER_ON;
}

/* Send what the core queued; what the pty does not take is dropped, like a full USB FIFO. */
static void flush_tx(void)
{
    if (tx_len == 0)
        return;
    ssize_t sent = write(master_fd, tx, tx_len);
    if (sent < 0)
        sent = 0;
    need_delimiter = (size_t)sent < tx_len;
    dropped_bytes += tx_len - (size_t)sent;
    tx_len = 0;
}

/* --- the process ------------------------------------------------------------------------ */

static int stop_pipe[2] = {-1, -1};

static void on_signal(int sig)
{
    (void)sig;
    int saved = errno;
    ssize_t ignored = write(stop_pipe[1], "x", 1);
    (void)ignored;
    errno = saved;
}

static int usage(const char *fmt, const char *arg)
{
    fprintf(stderr, PROG ": ");
    fprintf(stderr, fmt, arg);
    fprintf(stderr, " (usage: " PROG " [--pty] [--lockstep | --free-run] [--plant trms|integrator]"
                    " [--params FILE] [--rt-priority N])\n");
    return 2;
}

/* A raw pty pair (no echo, no line discipline), master non-blocking; the slave stays open
 * here too, so reads never fail while no host is attached. Returns the slave's fd. */
static int open_pty(void)
{
    master_fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (master_fd < 0 || grantpt(master_fd) != 0 || unlockpt(master_fd) != 0)
        return -1;
    const char *name = ptsname(master_fd);
    int slave = name ? open(name, O_RDWR | O_NOCTTY) : -1;
    if (slave < 0)
        return -1;
    struct termios t;
    if (tcgetattr(slave, &t) == 0) {
        t.c_iflag &= ~(tcflag_t)(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON);
        t.c_oflag &= ~(tcflag_t)OPOST;
        t.c_lflag &= ~(tcflag_t)(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
        t.c_cflag &= ~(tcflag_t)(CSIZE | PARENB);
        t.c_cflag |= CS8;
        t.c_cc[VMIN] = 1;
        t.c_cc[VTIME] = 0;
        tcsetattr(slave, TCSANOW, &t);
    }
    fcntl(master_fd, F_SETFL, fcntl(master_fd, F_GETFL) | O_NONBLOCK);
    return slave;
}

/* Wait for input, a stop request or the deadline. Returns 1 to stop. */
static int wait_event(void)
{
    fd_set fds;
    struct timespec timeout, *tp = NULL;
    int64_t now = hal_now_us();
    int spin = 0;
    if (has_deadline) {
        int64_t left = deadline_us - now - DEADLINE_SPIN_US;
        spin = left <= 0;
        if (left < 0)
            left = 0;
        timeout.tv_sec = (time_t)(left / 1000000);
        timeout.tv_nsec = (long)(left % 1000000) * 1000;
        tp = &timeout;
    }
    for (;;) {
        FD_ZERO(&fds);
        FD_SET(master_fd, &fds);
        FD_SET(stop_pipe[0], &fds);
        int maxfd = master_fd > stop_pipe[0] ? master_fd : stop_pipe[0];
        int n = pselect(maxfd + 1, &fds, NULL, NULL, tp, NULL);
        if (n < 0 && errno == EINTR)
            continue;
        if (n > 0 && FD_ISSET(stop_pipe[0], &fds))
            return 1;
        if (n != 0 || !spin || hal_now_us() >= deadline_us)
            return 0;
        /* Close to the deadline: poll without sleeping until it (or input) comes. */
        timeout.tv_sec = 0;
        timeout.tv_nsec = 0;
    }
}

int main(int argc, char **argv)
{
    int lockstep = 0, use_integrator = 0, rt_priority = DEFAULT_RT_PRIORITY;
    const char *params = NULL;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (strcmp(a, "--pty") == 0) {
            continue;
        } else if (strcmp(a, "--lockstep") == 0) {
            lockstep = 1;
        } else if (strcmp(a, "--free-run") == 0) {
            lockstep = 0;
        } else if (strcmp(a, "--plant") == 0 || strcmp(a, "--params") == 0 ||
                   strcmp(a, "--rt-priority") == 0) {
            if (i + 1 >= argc)
                return usage("%s needs a value", a);
            const char *v = argv[++i];
            if (strcmp(a, "--rt-priority") == 0) {
                char *end;
                long prio = strtol(v, &end, 10);
                if (*v == 0 || *end != 0 || prio < 0 || prio > 99)
                    return usage("--rt-priority %s: expected an integer within 0..99", v);
                rt_priority = (int)prio;
            } else if (strcmp(a, "--params") == 0)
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
#ifdef TRMS_HOST_HAVE_PLANT
        const char *error = "";
        if (trms_plant_port_load(params, &plant, &error) != 0) {
            fprintf(stderr, PROG ": --params %s: %s\n", params ? params : "(built-in)", error);
            return 2;
        }
#else
        return usage("%s: this build has no TRMS plant (firmware/plant/); use --plant integrator",
                     "--plant trms");
#endif
    }

    static trms_dev dev;
    trms_dev_config cfg;
    trms_dev_config_default(&cfg);
    cfg.lockstep = lockstep != 0;
    cfg.late = TRMS_LATE_SLIP;
    cfg.device_uid = DEVICE_UID;
    cfg.firmware_version = FIRMWARE_VERSION;
    cfg.min_tick_period_us = cfg.max_tick_period_us = plant.tick_us;
    cfg.counts_per_rev = plant.counts_per_rev;
    double nrad = nearbyint(plant.tacho_rad_s_per_count * 1e9);
    cfg.tacho_nrad_s_per_count = nrad > 0 && nrad <= 4294967295.0 ? (uint32_t)nrad : 0;
    double mv = nearbyint(plant.voltage_limit_v * 1000.0);
    cfg.max_mv = mv >= 32767.0 ? 32767 : (mv > 0 ? (uint16_t)mv : 0);
    trms_config_error bad = trms_dev_init(&dev, &cfg);
    if (bad != TRMS_CONFIG_OK) {
        static const char *const why[] = {
            "", "an encoder of 0 counts per revolution", "a tacho scale outside (0, 4.29] rad/s",
            "a tick period outside 1 us .. 1 s", "a voltage limit of 0", "a late-tick policy"};
        fprintf(stderr, PROG ": the plant cannot be served: %s\n", why[bad]);
        return 2;
    }

    int slave = open_pty();
    if (slave < 0) {
        fprintf(stderr, PROG ": cannot open a pseudo-terminal (%s)\n", strerror(errno));
        return 1;
    }
    if (pipe(stop_pipe) != 0) {
        fprintf(stderr, PROG ": cannot make a pipe (%s)\n", strerror(errno));
        return 1;
    }
    fcntl(stop_pipe[1], F_SETFL, fcntl(stop_pipe[1], F_GETFL) | O_NONBLOCK);
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
#ifdef __linux__
    prctl(PR_SET_TIMERSLACK, 1UL, 0UL, 0UL, 0UL);  /* wake at each tick, not 50 us after it */
#endif

    const char *scheduling = "normal scheduling";
    char refused[120];
    if (!lockstep && rt_priority > 0) {
        struct sched_param sp;
        memset(&sp, 0, sizeof sp);
        sp.sched_priority = rt_priority;
        if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) {
            snprintf(refused, sizeof refused, "normal scheduling (SCHED_FIFO refused: %s)",
                     strerror(errno));
            scheduling = refused;
        } else {
            snprintf(refused, sizeof refused, "SCHED_FIFO %d%s", rt_priority,
                     mlockall(MCL_CURRENT | MCL_FUTURE) == 0 ? ", memory locked" : "");
            scheduling = refused;
        }
    }

    printf("%s\n", ptsname(master_fd));
    fflush(stdout);
    fprintf(stderr, PROG ": %s device, %s, %" PRIu32 " us ticks, %s, on %s (Ctrl-C to stop)\n",
            lockstep ? "lockstep" : "free-run", plant.what, plant.tick_us, scheduling,
            ptsname(master_fd));

    trms_bridge_boot(&dev);
    flush_tx();
    while (!wait_event()) {
        trms_bridge_service(&dev);
        flush_tx();
        settle();
    }

    hal_outputs_off();
    close(master_fd);
    close(slave);
    if (dev.slips)
        fprintf(stderr, PROG ": its clock slipped %" PRIu32 " times, %.1f ms in all (this process "
                "was scheduled late)\n", dev.slips, dev.slipped_us / 1000.0);
    fprintf(stderr, PROG ": stopped at 0 V (%" PRIu64 " bytes dropped while no host read)\n",
            dropped_bytes);
    return 0;
}
