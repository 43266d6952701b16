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
#include <sys/epoll.h>
#include <sys/prctl.h>
#include <sys/timerfd.h>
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
/* How long before a tick the loop stops sleeping and polls (µs): where idle CPUs may halt, a
 * sleep wakes late (a halted virtual CPU: a median 80 µs, at times ms). Where they poll (our
 * 0 µs CPU latency request holds) it sleeps to the tick: it then wakes within 100 µs 99 times
 * in 100 at load 3 to 5, and a SCHED_FIFO spin would keep its CPU from the normal-priority
 * kernel worker that carries the host's COMMAND, which arrives in just that window (measured
 * at load 3 to 5, two 60 s runs each: the host's p99 sample lateness 180-200 µs without the
 * spin, 450-720 µs with it). As hil emulate chooses its spin by the same rule. */
#define DEADLINE_SPIN_US 200
static int64_t deadline_spin_us = DEADLINE_SPIN_US;
#define DEFAULT_RT_PRIORITY 50
#define DEFAULT_CPU_LATENCY_US 0  /* runtime.cpu_latency_us's default, as hil emulate asks */
#define RX_BUFFER 4096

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

/* Receiving. The pty is read only once the wait said it has bytes (rx_ready), one read of up
 * to RX_BUFFER, which the core then drains: hal_serial_read never calls read() on an empty
 * pty. On Linux a read (or a poll) that finds a pty empty waits for the kernel worker that
 * carries the host's bytes to finish (n_tty's tty_buffer_flush_work); that worker runs at
 * normal priority, so under load a SCHED_FIFO device would wait for it behind every busy
 * process, for milliseconds (measured at load 2: 1 empty read in 1700 took 0.2 to 4.8 ms, and
 * about half of the device's clock slips came from them). */
static uint8_t rx[RX_BUFFER];
static size_t rx_len, rx_pos;
static int rx_ready;            /* the pty has bytes that were not read yet */

size_t hal_serial_read(uint8_t *buf, size_t cap)
{
    if (rx_pos == rx_len && rx_ready) {
        ssize_t n = read(master_fd, rx, sizeof rx);
        rx_pos = 0;
        rx_len = n > 0 ? (size_t)n : 0;  /* EIO cannot happen while we hold the slave */
        rx_ready = rx_len == sizeof rx;  /* a full buffer: more may be waiting */
    }
    size_t n = rx_len - rx_pos < cap ? rx_len - rx_pos : cap;
    memcpy(buf, rx + rx_pos, n);
    rx_pos += n;
    return n;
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
                    " [--params FILE] [--rt-priority N] [--cpu-latency-us N])\n");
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

#ifdef __linux__
/* Waiting, on Linux: epoll, edge-triggered on the pty, so that no poll of an empty pty waits
 * for the kernel worker (see hal_serial_read); a timerfd wakes the loop deadline_spin_us
 * before a tick, and from there epoll is polled without sleeping until the tick. */
static int epoll_fd = -1, timer_fd = -1;

static int wait_setup(void)
{
    struct epoll_event ev;
    epoll_fd = epoll_create1(EPOLL_CLOEXEC);
    timer_fd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
    if (epoll_fd < 0 || timer_fd < 0)
        return -1;
    memset(&ev, 0, sizeof ev);
    ev.events = EPOLLIN | EPOLLET;
    ev.data.fd = master_fd;
    if (epoll_ctl(epoll_fd, EPOLL_CTL_ADD, master_fd, &ev) != 0)
        return -1;
    ev.events = EPOLLIN;
    ev.data.fd = stop_pipe[0];
    if (epoll_ctl(epoll_fd, EPOLL_CTL_ADD, stop_pipe[0], &ev) != 0)
        return -1;
    ev.data.fd = timer_fd;
    return epoll_ctl(epoll_fd, EPOLL_CTL_ADD, timer_fd, &ev);
}

static void wait_close(void)
{
    close(epoll_fd);
    close(timer_fd);
}

/* Wake at due_us (CLOCK_MONOTONIC µs), or never (due_us < 0). */
static void timer_at(int64_t due_us)
{
    struct itimerspec at;
    memset(&at, 0, sizeof at);
    if (due_us >= 0) {
        at.it_value.tv_sec = (time_t)(due_us / 1000000);
        at.it_value.tv_nsec = (long)(due_us % 1000000) * 1000;
        if (at.it_value.tv_sec == 0 && at.it_value.tv_nsec == 0)
            at.it_value.tv_nsec = 1;  /* 0 would disarm it */
    }
    timerfd_settime(timer_fd, TFD_TIMER_ABSTIME, &at, NULL);
}

/* Wait for input, a stop request or the deadline. Returns 1 to stop. */
static int wait_event(void)
{
    struct epoll_event ev[4];
    int spin = 0;
    if (rx_ready)
        return 0;  /* bytes left from a full read */
    if (has_deadline) {
        if (hal_now_us() >= deadline_us)
            return 0;
        spin = deadline_us - hal_now_us() <= deadline_spin_us;
        timer_at(spin ? -1 : deadline_us - deadline_spin_us);
    } else {
        timer_at(-1);
    }
    for (;;) {
        int n = epoll_wait(epoll_fd, ev, 4, spin ? 0 : -1);
        if (n < 0 && errno != EINTR)
            return 1;
        for (int i = 0; i < n; i++) {
            if (ev[i].data.fd == stop_pipe[0])
                return 1;
            if (ev[i].data.fd == master_fd) {
                rx_ready = 1;
            } else if (ev[i].data.fd == timer_fd) {
                uint64_t expired;
                ssize_t ignored = read(timer_fd, &expired, sizeof expired);
                (void)ignored;
                spin = 1;  /* close to the tick: poll, do not sleep */
            }
        }
        if (rx_ready || (spin && hal_now_us() >= deadline_us))
            return 0;
    }
}
#else
/* Elsewhere: pselect, and the pty read only when it reported bytes. */
static int wait_setup(void) { return 0; }
static void wait_close(void) {}

static int wait_event(void)
{
    fd_set fds;
    struct timespec timeout, *tp = NULL;
    int spin = 0;
    if (rx_ready)
        return 0;
    if (has_deadline) {
        int64_t left = deadline_us - hal_now_us() - deadline_spin_us;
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
        if (n > 0 && FD_ISSET(master_fd, &fds))
            rx_ready = 1;
        if (n != 0 || !spin || hal_now_us() >= deadline_us)
            return 0;
        timeout.tv_sec = 0;  /* close to the deadline: poll without sleeping */
        timeout.tv_nsec = 0;
    }
}
#endif

/* Ask that idle CPUs poll rather than halt while we serve (PM QoS, as hil emulate does with
 * runtime.cpu_latency_us): a halted CPU, a virtual one above all, wakes late. The request
 * holds while the returned descriptor stays open; -1: refused (or not Linux). */
static int cpu_latency_request(int latency_us)
{
#ifdef __linux__
    int fd = open("/dev/cpu_dma_latency", O_WRONLY | O_CLOEXEC);
    int32_t value = latency_us;
    if (fd >= 0 && write(fd, &value, sizeof value) != (ssize_t)sizeof value) {
        close(fd);
        fd = -1;
    }
    return fd;
#else
    (void)latency_us;
    return -1;
#endif
}

int main(int argc, char **argv)
{
    int lockstep = 0, use_integrator = 0, rt_priority = DEFAULT_RT_PRIORITY;
    int cpu_latency_us = DEFAULT_CPU_LATENCY_US, cpu_latency_given = 0;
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
                   strcmp(a, "--rt-priority") == 0 || strcmp(a, "--cpu-latency-us") == 0) {
            if (i + 1 >= argc)
                return usage("%s needs a value", a);
            const char *v = argv[++i];
            if (strcmp(a, "--cpu-latency-us") == 0) {
                char *end;
                long us = strtol(v, &end, 10);
                if (*v == 0 || *end != 0 || us < -1 || us > 2000000000L)
                    return usage("--cpu-latency-us %s: expected -1 (no request) or an integer "
                                 "of us >= 0", v);
                cpu_latency_us = (int)us;
                cpu_latency_given = 1;
            } else if (strcmp(a, "--rt-priority") == 0) {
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
    host_plant_config(&plant, &cfg);
    trms_config_error bad = trms_dev_init(&dev, &cfg);
    if (bad != TRMS_CONFIG_OK) {
        fprintf(stderr, PROG ": the plant cannot be served: %s\n", host_plant_config_error(bad));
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
    if (wait_setup() != 0) {
        fprintf(stderr, PROG ": cannot set up the wait (%s)\n", strerror(errno));
        return 1;
    }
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
    /* As hil emulate: the TRMS plant's runtime.cpu_latency_us (0), none for the stand-in. */
    if (use_integrator && !cpu_latency_given)
        cpu_latency_us = -1;
    int latency_fd = cpu_latency_us >= 0 ? cpu_latency_request(cpu_latency_us) : -1;
    char latency[80] = "";
    if (cpu_latency_us >= 0)
        snprintf(latency, sizeof latency, latency_fd >= 0 ? ", CPU latency %d us" :
                 ", CPU latency request refused", cpu_latency_us);
    if (latency_fd >= 0 && cpu_latency_us == 0)
        deadline_spin_us = 0;  /* idle CPUs poll: sleep to each tick */

    printf("%s\n", ptsname(master_fd));
    fflush(stdout);
    fprintf(stderr, PROG ": %s device, %s, %" PRIu32 " us ticks, %s%s, on %s (Ctrl-C to stop)\n",
            lockstep ? "lockstep" : "free-run", plant.what, plant.tick_us, scheduling, latency,
            ptsname(master_fd));

    trms_bridge_boot(&dev);
    flush_tx();
    while (!wait_event()) {
        trms_bridge_service(&dev);
        flush_tx();
        settle();
    }

    hal_outputs_off();
    wait_close();
    if (latency_fd >= 0)
        close(latency_fd);
    close(master_fd);
    close(slave);
    if (dev.slips)
        fprintf(stderr, PROG ": its clock slipped %" PRIu32 " times, %.1f ms in all (this process "
                "was scheduled late)\n", dev.slips, dev.slipped_us / 1000.0);
    fprintf(stderr, PROG ": stopped at 0 V (%" PRIu64 " bytes dropped while no host read)\n",
            dropped_bytes);
    return 0;
}
