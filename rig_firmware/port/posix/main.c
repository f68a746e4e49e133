/* The rig firmware as a Linux process: rig_main_iteration() (rig_main.h, unchanged) once
 * per period on absolute deadlines, on hal.h's host port (hal_posix.c and the links).
 *
 *   rig_posix --bus sma_local --channel NAME --pins DIR/NAME [options]
 *   rig_posix --bus socketcan --channel vcan0 --pins DIR/NAME [options]
 *   rig_posix --bus serial --channel /dev/pts/3 --baud 1000000 --pins DIR/NAME [options]
 *   rig_posix --bus ... --echo        the latency floor: each EncoderReport answered at once
 *                                     by a zero-duty HeaterCommand, and nothing else
 *
 * A period: listen on the link (each frame stamped as it arrives, into the receive ring,
 * and handled at once by rig_main_receive(): a HeaterCommand sets the pins the moment it
 * arrives, as the Python rig applies it, and the plant switches the heaters at that stamp);
 * PIN_LEAD_NS before the deadline read the pins for the deadline's instant (one exchange
 * with the plant, which runs its model to that instant: the duties are the firmware's
 * until its next iteration, so nothing can change them meanwhile; the firmware then reads
 * them at once, like a counter latched at the tick, and the plant's own latency is never
 * the firmware's); listen again until MARGIN_NS before the deadline,
 * clock_nanosleep(TIMER_ABSTIME) to it, one main iteration (it drains the ring, reads the
 * latched pins, steps the core, sets the outputs, sends).  Woken over PIN_LATE_US late,
 * the iteration reads the pins anew at its own instant.  A deadline missed is skipped, never
 * made up in a burst.  SCHED_FIFO, a CPU and mlockall when asked and allowed (each said on
 * the READY line; a refusal costs that setting only, as in hil/runtime/rtsetup.py).
 *
 * Lifecycle: --parent-pid asks the kernel for SIGUSR1 when the parent dies
 * (PR_SET_PDEATHSIG) and checks getppid() at start and once a second; SIGTERM, SIGINT and
 * SIGHUP (ignored as group signals when a parent is named: it stops us) end the loop; the
 * heaters go off at the pins (a last BYE exchange) before exit, status 128 + signal.  A
 * plant that hangs up or does not answer ends the loop too (exit status 4). */
#define _GNU_SOURCE
#include <errno.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <time.h>
#include <unistd.h>

#include "e2e.h"
#include "hal.h"
#include "port.h"
#include "rig_config.h"
#include "rig_main.h"
#include "serial_frame.h"
#include "sma_rig_protocol.h"

#define MARGIN_NS 100000               /* stop listening this long before a deadline */
#define PIN_LEAD_NS 400000             /* read the pins for a deadline this long before it */
#define PARENT_DIED SIGUSR1

static volatile sig_atomic_t stop_signal;
static rig_app_t app;

static void on_signal(int sig) { stop_signal = sig; }

/* -- options ------------------------------------------------------------------------- */
typedef struct {
    const char *bus, *channel, *pins;
    unsigned baud;
    bool exclusive, echo, lock_memory;
    int priority, cpu, pins_timeout_ms;
    long parent_pid;
    double skew_ppm;
} options_t;

static const char USAGE[] =
    "usage: rig_posix --bus sma_local|socketcan|serial --channel NAME|IFACE|DEVICE\n"
    "                 (--pins DIR/NAME | --echo) [--baud N] [--exclusive]\n"
    "                 [--can-filter ID:MASK[:ext]]... [--cfg FIELD=VALUE]...\n"
    "                 [--parent-pid PID] [--priority P] [--cpu N] [--lock-memory]\n"
    "                 [--skew-ppm X] [--pins-timeout-ms MS]\n"
    "The rig firmware (rig_firmware/) as a process: docs/firmware.md, \"Running your firmware\n"
    "against the bridge\".  FIELD: a rig_config_t field (rig_core.h); default rig_config.h's.\n";

static long number(const char *opt, const char *text, long lo, long hi)
{
    char *end;
    errno = 0;
    long v = strtol(text, &end, 0);
    if (errno || *end || end == text || v < lo || v > hi) {
        port_die(PORT_EXIT_USAGE, "%s %s: an integer in [%ld, %ld] is allowed", opt, text, lo, hi);
    }
    return v;
}

static double real(const char *opt, const char *text, double lo, double hi)
{
    char *end;
    errno = 0;
    double v = strtod(text, &end);
    if (errno || *end || end == text || !(v >= lo && v <= hi)) {
        port_die(PORT_EXIT_USAGE, "%s %s: a number in [%g, %g] is allowed", opt, text, lo, hi);
    }
    return v;
}

/* --cfg FIELD=VALUE: one field of rig_config_t, by name */
static void set_config(rig_config_t *c, const char *arg)
{
    const char *eq = strchr(arg, '=');
    if (eq == NULL) {
        port_die(PORT_EXIT_USAGE, "--cfg %s: give FIELD=VALUE", arg);
    }
    size_t n = (size_t)(eq - arg);
    const char *v = eq + 1;
#define IS(name) (n == sizeof #name - 1u && strncmp(arg, #name, n) == 0)
    if (IS(period_us)) c->period_us = (uint32_t)number("--cfg period_us", v, 1, 1000000);
    else if (IS(status_every)) c->status_every = (uint32_t)number("--cfg status_every", v, 1, 1000000);
    else if (IS(command_timeout_us)) c->command_timeout_us = number("--cfg command_timeout_us", v, 1, 100000000);
    else if (IS(ctrl_status_timeout_us)) c->ctrl_status_timeout_us = number("--cfg ctrl_status_timeout_us", v, 1, 100000000);
    else if (IS(max_command_age_us)) c->max_command_age_us = number("--cfg max_command_age_us", v, 1, 100000000);
    else if (IS(counter_tolerance)) c->counter_tolerance = (uint32_t)number("--cfg counter_tolerance", v, 0, 14);
    else if (IS(temp_limit_mK)) c->temp_limit_mK = (int32_t)number("--cfg temp_limit_mK", v, 1, 1000000);
    else if (IS(angle_raw_per_count_q32)) c->angle_raw_per_count_q32 = strtoll(v, NULL, 0);
    else if (IS(count_limit)) c->count_limit = (int32_t)number("--cfg count_limit", v, 1, 0x7fffffff);
    else if (IS(rad_per_count)) c->rad_per_count = (float)real("--cfg rad_per_count", v, 1e-12, 10);
    else if (IS(rate_per_count_nominal)) c->rate_per_count_nominal = (float)real("--cfg rate_per_count_nominal", v, 1e-12, 1e9);
    else if (IS(rate_c1)) c->rate_c1 = (float)real("--cfg rate_c1", v, 0, 1);
    else if (IS(rate_c2)) c->rate_c2 = (float)real("--cfg rate_c2", v, 0, 1);
    else if (IS(rate_tau_s)) c->rate_tau_s = (float)real("--cfg rate_tau_s", v, 0, 1e3);
    else port_die(PORT_EXIT_USAGE, "--cfg %s: no such field of rig_config_t (rig_core.h)", arg);
#undef IS
}

static void add_filter(const char *arg)
{
    char *end;
    unsigned long id = strtoul(arg, &end, 0), mask = 0;
    bool ok = *end == ':';
    if (ok) {
        mask = strtoul(end + 1, &end, 0);
        ok = *end == '\0' || strcmp(end, ":ext") == 0;
    }
    if (!ok || !link_socketcan_filter((uint32_t)id, (uint32_t)mask, strcmp(end, ":ext") == 0)) {
        port_die(PORT_EXIT_USAGE, "--can-filter %s: give ID:MASK or ID:MASK:ext (at most 8)", arg);
    }
}

static void parse(int argc, char **argv, options_t *o, rig_config_t *cfg)
{
    *o = (options_t){.baud = 1000000, .cpu = -1, .pins_timeout_ms = 1000};
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
#define TAKES(opt) (strcmp(a, opt) == 0 && (v != NULL || (port_die(PORT_EXIT_USAGE, "%s needs a value", opt), 0)) && ++i)
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            fputs(USAGE, stdout);
            exit(0);
        } else if (TAKES("--bus")) o->bus = v;
        else if (TAKES("--channel")) o->channel = v;
        else if (TAKES("--pins")) o->pins = v;
        else if (TAKES("--baud")) o->baud = (unsigned)number(a, v, 1, 100000000);
        else if (TAKES("--cfg")) set_config(cfg, v);
        else if (TAKES("--can-filter")) add_filter(v);
        else if (TAKES("--parent-pid")) o->parent_pid = number(a, v, 1, 1 << 22);
        else if (TAKES("--priority")) o->priority = (int)number(a, v, 0, 99);
        else if (TAKES("--cpu")) o->cpu = (int)number(a, v, -1, 1023);
        else if (TAKES("--skew-ppm")) o->skew_ppm = real(a, v, -1000, 1000);
        else if (TAKES("--pins-timeout-ms")) o->pins_timeout_ms = (int)number(a, v, 1, 3600000);
        else if (strcmp(a, "--exclusive") == 0) o->exclusive = true;
        else if (strcmp(a, "--echo") == 0) o->echo = true;
        else if (strcmp(a, "--lock-memory") == 0) o->lock_memory = true;
        else port_die(PORT_EXIT_USAGE, "unknown option %s (--help lists them)", a);
#undef TAKES
    }
    if (o->bus == NULL || o->channel == NULL) {
        port_die(PORT_EXIT_USAGE, "--bus and --channel are needed (--help)");
    }
    if (!o->echo && o->pins == NULL) {
        port_die(PORT_EXIT_USAGE, "--pins DIR/NAME (the plant's socket) is needed, or --echo");
    }
}

/* -- real time ------------------------------------------------------------------------ */
static void realtime(const options_t *o, char *desc, size_t cap)
{
    size_t at = 0;
    desc[0] = '\0';
#define SAY(...) (at += (size_t)snprintf(desc + at, at < cap ? cap - at : 0, __VA_ARGS__))
    prctl(PR_SET_TIMERSLACK, 1UL, 0, 0, 0);       /* wake-ups to the microsecond */
    if (o->priority > 0) {
        struct sched_param sp = {.sched_priority = o->priority};
        if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0) {
            SAY("SCHED_FIFO %d", o->priority);
        } else {
            SAY("SCHED_FIFO refused (%s)", strerror(errno));
        }
    }
    if (o->cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(o->cpu, &set);
        SAY("%sCPU %d%s", at ? ", " : "", o->cpu,
            sched_setaffinity(0, sizeof set, &set) == 0 ? "" : " refused");
    }
    if (o->lock_memory) {
        bool ok = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
        SAY("%smlockall%s", at ? ", " : "", ok ? "" : " refused");
    }
    if (at == 0) {
        SAY("no real-time settings asked");
    }
#undef SAY
}

/* -- the loop -------------------------------------------------------------------------- */
static int64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static void sleep_until(int64_t t_ns)
{
    struct timespec ts = {.tv_sec = t_ns / 1000000000, .tv_nsec = t_ns % 1000000000};
    while (!stop_signal && clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
    }
}

/* frames as they arrive, until t_ns (a link that keeps signalling without data: sleep) */
static void listen_until(int64_t t_ns)
{
    for (;;) {
        int64_t left = t_ns - mono_ns();
        if (left <= 0 || stop_signal) {
            return;
        }
        struct pollfd fds[PORT_MAX_FDS];
        int n = hal_posix_fds(fds, PORT_MAX_FDS);
        struct timespec ts = {.tv_sec = left / 1000000000, .tv_nsec = left % 1000000000};
        int r = ppoll(fds, (nfds_t)n, &ts, NULL);
        if (r <= 0) {
            continue;
        }
        hal_posix_service(fds, n);
        rig_main_receive(&app);            /* a command drives the pins as it arrives */
        for (int i = 0; i < n; i++) {
            if (fds[i].revents & (POLLERR | POLLNVAL) ||
                (fds[i].revents & POLLHUP && !(fds[i].revents & POLLIN))) {
                sleep_until(t_ns);         /* a hung-up pty, a downed interface */
                return;
            }
        }
    }
}

static bool parent_gone(long parent_pid)
{
    return parent_pid != 0 && getppid() != (pid_t)parent_pid;
}

static int run_rig(const options_t *o, const rig_config_t *cfg, unsigned links)
{
    rig_app_init(&app, cfg, links);
    hal_posix_attach(&app);
    uint64_t period = cfg->period_us, t0 = port_now_us(), k = 1;
    int status = 0;
    while (!stop_signal) {
        int64_t due = port_mono_ns_at(t0 + k * period);
        listen_until(due - PIN_LEAD_NS);
        hal_posix_latch(t0 + k * period);  /* the plant's answer is not on the firmware's time */
        listen_until(due - MARGIN_NS);
        sleep_until(due);
        if (stop_signal) {
            break;
        }
        uint64_t woke = port_now_us();
        hal_posix_lateness(woke > t0 + k * period ? woke - (t0 + k * period) : 0u);
        rig_main_iteration(&app);
        if (hal_posix_pins_lost()) {
            port_warn("the plant on the pin link is gone: heaters off, stopping");
            status = PORT_EXIT_PINS;
            break;
        }
        if (app.counts.iterations % 1000u == 0u && parent_gone(o->parent_pid)) {
            status = PORT_EXIT_PARENT;
            break;
        }
        uint64_t now = port_now_us(), next = k + 1;
        if (now >= t0 + next * period) {   /* late: the deadlines already past are skipped */
            uint64_t late = (now - t0) / period + 1u;
            PORT_COUNT(overruns)++;
            PORT_COUNT(skipped_periods) += (uint32_t)(late - next);
            next = late;
        }
        k = next;
    }
    hal_posix_bye();                       /* heaters off at the pins, then the link closed */
    if (stop_signal == PARENT_DIED) {
        return PORT_EXIT_PARENT;
    }
    return stop_signal ? 128 + stop_signal : status;
}

/* the latency floor: each EncoderReport answered at once, zero duty, its seq echoed */
static void answer(const rig_frame_t *report, unsigned links, e2e_sender_t *tx)
{
    if (report->extended || report->id != SMA_RIG_PROTO_ENCODER_REPORT_ID || report->len < 3u) {
        return;
    }
    rig_frame_t c = {.id = SMA_RIG_PROTO_HEATER_COMMAND_ID, .len = SMA_RIG_PROTO_HEATER_COMMAND_LENGTH};
    c.data[2] = report->data[2];           /* HeaterCommand.echo = EncoderReport.seq */
    e2e_protect(tx, c.data, c.len);
    if (links & RIG_LINK_CAN) {
        (void)hal_can_send(&c);
    } else {
        uint8_t wire[SERIAL_MAX_WIRE];
        size_t n = serial_encode_frame(&c, wire);
        (void)hal_serial_send(wire, n);
    }
}

static int run_echo(const options_t *o, unsigned links)
{
    e2e_sender_t tx;
    e2e_sender_init(&tx, SMA_RIG_PROTO_HEATER_COMMAND_DATA_ID);
    serial_deframer_t d;
    serial_deframer_init(&d);
    int64_t next_check = mono_ns();
    while (!stop_signal) {
        struct pollfd fds[PORT_MAX_FDS];
        int n = hal_posix_fds(fds, PORT_MAX_FDS);
        struct timespec ts = {0, 100000000};
        if (ppoll(fds, (nfds_t)n, &ts, NULL) > 0) {
            hal_posix_service(fds, n);
        }
        rig_rx_t rx;
        while ((links & RIG_LINK_CAN) && hal_can_recv(&rx)) {
            answer(&rx.frame, links, &tx);
        }
        uint8_t buf[64];
        size_t k;
        while ((links & RIG_LINK_SERIAL) && (k = hal_serial_recv(buf, sizeof buf)) > 0u) {
            for (size_t i = 0; i < k; i++) {
                rig_frame_t f;
                if (serial_deframer_push(&d, buf[i], &f) == DEFRAME_FRAME) {
                    answer(&f, links, &tx);
                }
            }
        }
        if (mono_ns() >= next_check) {
            next_check = mono_ns() + 1000000000;
            if (parent_gone(o->parent_pid)) {
                return PORT_EXIT_PARENT;
            }
        }
    }
    return stop_signal == PARENT_DIED ? PORT_EXIT_PARENT : 128 + stop_signal;
}

int main(int argc, char **argv)
{
    static const rig_config_t defaults = RIG_CONFIG_INIT;
    rig_config_t cfg = defaults;
    options_t o;
    parse(argc, argv, &o, &cfg);
    struct sigaction sa = {.sa_handler = on_signal};
    sigemptyset(&sa.sa_mask);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(PARENT_DIED, &sa, NULL);
    if (o.parent_pid) {                    /* a terminal's group signals are the parent's */
        signal(SIGINT, SIG_IGN);
        signal(SIGHUP, SIG_IGN);
        prctl(PR_SET_PDEATHSIG, PARENT_DIED, 0, 0, 0);
        if (parent_gone(o.parent_pid)) {
            return PORT_EXIT_PARENT;
        }
    } else {
        sigaction(SIGINT, &sa, NULL);
        sigaction(SIGHUP, &sa, NULL);
    }
    signal(SIGPIPE, SIG_IGN);
    port_clock_init(o.skew_ppm);
    unsigned links;
    char where[200];
    if (strcmp(o.bus, "serial") == 0) {
        hal_posix_use_serial(link_serial_open(o.channel, o.baud));
        links = RIG_LINK_SERIAL;
        snprintf(where, sizeof where, "serial %s @ %u baud", o.channel, o.baud);
    } else if (strcmp(o.bus, "socketcan") == 0 || strcmp(o.bus, "sma_local") == 0) {
        bool local = strcmp(o.bus, "sma_local") == 0;
        hal_posix_use_can(local ? link_local_open(o.channel, o.exclusive)
                                : link_socketcan_open(o.channel));
        links = RIG_LINK_CAN;
        snprintf(where, sizeof where, "%s %s", local ? "sma_local channel" : "socketcan", o.channel);
    } else {
        port_die(PORT_EXIT_USAGE, "--bus %s: allowed sma_local, socketcan, serial", o.bus);
    }
    if (!o.echo) {
        hal_posix_use_pins(pins_connect(o.pins), o.pins_timeout_ms);
    }
    char rt[160];
    realtime(&o, rt, sizeof rt);
    printf("READY rig firmware (posix%s) on %s at %.6g Hz; %s\n", o.echo ? ", echo" : "", where,
           1e6 / cfg.period_us, rt);
    fflush(stdout);
    int status = o.echo ? run_echo(&o, links) : run_rig(&o, &cfg, links);
    hal_posix_close_links();
    return status;
}
