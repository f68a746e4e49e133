/* hal.h on a Linux process: the clock, the receive ring, the links, the pins.
 *
 * Received CAN frames are stamped when they arrive (the loop waits on the links between
 * its iterations and hands every frame to the ring, as the board's receive interrupt
 * does), serial bytes likewise go into a byte ring as they arrive and the firmware's own
 * drain stamps the frames it deframes (as on the board).  The pins are one exchange with
 * the plant process per iteration, when the firmware reads its encoder; the duties are
 * handed over in the next exchange with the instant they were set.
 *
 * The port also measures what the Python rig measures of itself: the round trip from an
 * EncoderReport sent to the HeaterCommand echoing its seq received (firmware clock, the
 * command's arrival, a frame with a valid CRC), and counts frames sent; neither changes
 * what the firmware does. */
#define _GNU_SOURCE
#include <errno.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "e2e.h"
#include "hal.h"
#include "port.h"
#include "rig_main.h"
#include "serial_frame.h"
#include "sma_rig_protocol.h"

uint32_t port_counters[PIN_COUNTER_COUNT];

/* -- the clock ------------------------------------------------------------------------- */
static int64_t clock_origin_ns;
static double clock_rate = 1.0;            /* firmware seconds per CLOCK_MONOTONIC second */

static int64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

void port_clock_init(double skew_ppm)
{
    clock_origin_ns = mono_ns();
    clock_rate = 1.0 + skew_ppm * 1e-6;
}

uint64_t port_now_us(void)
{
    int64_t t = mono_ns();
    if (clock_rate != 1.0) {
        t = clock_origin_ns + (int64_t)((double)(t - clock_origin_ns) * clock_rate);
    }
    return (uint64_t)(t / 1000);           /* CLOCK_MONOTONIC is never near 0 */
}

int64_t port_mono_ns_at(uint64_t t_us)
{
    int64_t t = (int64_t)t_us * 1000;
    return clock_rate == 1.0 ? t : clock_origin_ns + (int64_t)((double)(t - clock_origin_ns) / clock_rate);
}

uint64_t hal_time_us(void) { return port_now_us(); }

/* -- the receive ring ------------------------------------------------------------------ */
#define RING 256u
static rig_rx_t ring[RING];
static unsigned ring_head, ring_n;

bool port_rx_room(void) { return ring_n < RING; }

void port_rx_push(const rig_frame_t *f, uint64_t t_us)
{
    if (ring_n == RING) {
        PORT_COUNT(ring_overflow)++;
        return;
    }
    rig_rx_t *rx = &ring[(ring_head + ring_n++) % RING];
    rx->frame = *f;
    rx->t_us = t_us;
}

/* -- round trips (report sent -> command received) ------------------------------------ */
static uint64_t report_sent_us[256];
static uint32_t latency_us[PIN_LATENCY_MAX];
static unsigned latency_n;

static void report_sent(const rig_frame_t *f, uint64_t t_us)
{
    report_sent_us[f->data[2]] = t_us;     /* EncoderReport.seq: byte 2 (the DBC) */
}

static void command_received(const rig_frame_t *f, uint64_t t_us)
{
    if (f->extended || f->id != SMA_RIG_PROTO_HEATER_COMMAND_ID ||
        f->len != SMA_RIG_PROTO_HEATER_COMMAND_LENGTH ||
        e2e_p02_crc(f->data, f->len, SMA_RIG_PROTO_HEATER_COMMAND_DATA_ID) != f->data[0]) {
        return;
    }
    uint8_t echo = f->data[2];             /* HeaterCommand.echo: byte 2 */
    uint64_t sent = report_sent_us[echo];
    if (sent == 0u || t_us < sent) {
        return;
    }
    report_sent_us[echo] = 0;              /* each report's answer counted once */
    if (latency_n < PIN_LATENCY_MAX) {
        latency_us[latency_n++] = (uint32_t)(t_us - sent > UINT32_MAX ? UINT32_MAX : t_us - sent);
    } else {
        PORT_COUNT(latency_dropped)++;
    }
}

static bool is_report(const rig_frame_t *f)
{
    return !f->extended && f->id == SMA_RIG_PROTO_ENCODER_REPORT_ID && f->len >= 3u;
}

/* -- the links ------------------------------------------------------------------------- */
static const port_link_t *can_link;
static int serial_fd = -1;
static uint8_t ser_ring[4096];
static unsigned ser_head, ser_n;
static serial_deframer_t ser_watch;        /* the port's own view, for the round trips */
static bool encoder_reports = true;        /* false: the bench's sensor_dropout */

void hal_posix_use_can(const port_link_t *link) { can_link = link; }

void hal_posix_use_serial(int fd)
{
    serial_fd = fd;
    serial_deframer_init(&ser_watch);
}

int hal_posix_fds(struct pollfd *fds, int cap)
{
    if (can_link != NULL) {
        return port_rx_room() ? can_link->fds(fds, cap) : 0;
    }
    if (serial_fd >= 0 && cap > 0 && ser_n < sizeof ser_ring) {
        fds[0] = (struct pollfd){.fd = serial_fd, .events = POLLIN};
        return 1;
    }
    return 0;
}

static void serial_take(void)
{
    while (ser_n < sizeof ser_ring) {
        unsigned at = (ser_head + ser_n) % sizeof ser_ring;
        size_t room = at >= ser_head ? sizeof ser_ring - at : ser_head - at;
        ssize_t k = read(serial_fd, &ser_ring[at], room);
        if (k <= 0) {
            return;                        /* EAGAIN, or a hung-up pty: nothing more */
        }
        uint64_t t = port_now_us();
        for (ssize_t i = 0; i < k; i++) {
            rig_frame_t f;
            if (serial_deframer_push(&ser_watch, ser_ring[at + (size_t)i], &f) == DEFRAME_FRAME) {
                command_received(&f, t);
            }
        }
        ser_n += (unsigned)k;
    }
}

void hal_posix_service(const struct pollfd *fds, int n)
{
    (void)fds;
    (void)n;
    if (can_link != NULL) {
        can_link->service();
    } else if (serial_fd >= 0) {
        serial_take();
    }
}

bool hal_can_recv(rig_rx_t *rx)
{
    if (ring_n == 0u && can_link != NULL) {
        can_link->service();               /* what came in since the loop last looked */
    }
    if (ring_n == 0u) {
        return false;
    }
    *rx = ring[ring_head];
    ring_head = (ring_head + 1u) % RING;
    ring_n--;
    command_received(&rx->frame, rx->t_us);
    return true;
}

bool hal_can_send(const rig_frame_t *frame)
{
    if (is_report(frame) && !encoder_reports) {
        PORT_COUNT(reports_dropped)++;     /* sensor_dropout: the rig sends no EncoderReport */
        return true;
    }
    if (can_link == NULL || !can_link->send(frame)) {
        return false;
    }
    PORT_COUNT(frames_sent)++;
    if (is_report(frame)) {
        report_sent(frame, port_now_us());
    }
    return true;
}

size_t hal_serial_recv(uint8_t *buf, size_t cap)
{
    if (serial_fd < 0) {
        return 0;
    }
    if (ser_n == 0u) {
        serial_take();
    }
    size_t k = 0;
    for (; k < cap && ser_n > 0u; k++, ser_n--) {
        buf[k] = ser_ring[ser_head];
        ser_head = (ser_head + 1u) % sizeof ser_ring;
    }
    return k;
}

size_t hal_serial_send(const uint8_t *buf, size_t n)
{
    if (serial_fd < 0) {
        return 0;
    }
    /* the frame in the buffer: [0x00] COBS packet 0x00 (rig_main.c, send()) */
    size_t at = n > 0u && buf[0] == 0u ? 1u : 0u;
    rig_frame_t f;
    bool known = n > at + 1u && serial_decode_packet(&buf[at], n - at - 1u, &f);
    if (known && is_report(&f) && !encoder_reports) {
        PORT_COUNT(reports_dropped)++;
        return n;
    }
    ssize_t k = write(serial_fd, buf, n);
    if (k < 0) {
        return 0;
    }
    if ((size_t)k == n) {
        PORT_COUNT(frames_sent)++;
        if (known && is_report(&f)) {
            report_sent(&f, port_now_us());
        }
    }
    return (size_t)k;
}

/* -- the pins ----------------------------------------------------------------------------- */
static int pins_fd = -1, pins_timeout_ms = 1000;
static bool pins_lost;
static const rig_app_t *app;
static uint32_t exchange_number;
static uint16_t duty[RIG_WIRES];
static bool relay_open;
static uint64_t t_set_us, start_us;
static uint32_t lateness_us;
static int32_t counts_in, temp_in[RIG_WIRES];
static bool temp_valid_in[RIG_WIRES];
static bool latched;                       /* a sample was taken for this iteration */
static uint64_t latched_us;
#define PIN_LATE_US 200u                   /* a sample older than this when read: taken anew */

void hal_posix_use_pins(int fd, int timeout_ms)
{
    pins_fd = fd;
    pins_timeout_ms = timeout_ms;
}

void hal_posix_attach(const void *a) { app = a; }
void hal_posix_lateness(uint64_t us) { lateness_us = us > UINT32_MAX ? UINT32_MAX : (uint32_t)us; }
bool hal_posix_pins_lost(void) { return pins_lost; }

static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++) {
        p[i] = (uint8_t)(v >> (8 * i));
    }
}
static void put_u64(uint8_t *p, uint64_t v)
{
    for (int i = 0; i < 8; i++) {
        p[i] = (uint8_t)(v >> (8 * i));
    }
}
static int32_t get_i32(const uint8_t *p)
{
    return (int32_t)((uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24);
}

static void gather_counters(void)
{
    if (app == NULL) {
        return;
    }
    const rig_counts_t *c = &app->core.counts;
    const e2e_counts_t *a = &app->core.rx_command.counts, *b = &app->core.rx_ctrl_status.counts;
    PORT_COUNT(frames_received) = c->frames_received;
    PORT_COUNT(frames_rejected) = c->frames_rejected;
    PORT_COUNT(e2e_errors) = c->e2e_errors;
    PORT_COUNT(own_echoes) = c->own_echoes;
    PORT_COUNT(unknown_id) = c->unknown_id;
    PORT_COUNT(ignored) = c->ignored;
    PORT_COUNT(commands_applied) = c->commands_applied;
    PORT_COUNT(timeouts) = c->timeouts;
    PORT_COUNT(rejected_cmds) = c->rejected_cmds;
    PORT_COUNT(stale_commands) = c->stale_commands;
    PORT_COUNT(heater_on_while_not_armed) = c->heater_on_while_not_armed;
    PORT_COUNT(rx_ok) = a->ok + b->ok;
    PORT_COUNT(rx_lost) = a->lost + b->lost;
    PORT_COUNT(rx_wrong_length) = a->wrong_length + b->wrong_length;
    PORT_COUNT(rx_crc) = a->crc + b->crc;
    PORT_COUNT(rx_repeated) = a->repeated + b->repeated;
    PORT_COUNT(rx_skipped) = a->skipped + b->skipped;
    PORT_COUNT(rx_range) = a->range + b->range;
    PORT_COUNT(send_errors) = app->counts.send_errors;
    PORT_COUNT(rx_overflow) = app->counts.rx_overflow;
    PORT_COUNT(iterations) = app->counts.iterations;
    if (start_us == 0u && c->commands_applied > 0u) {
        start_us = app->core.last_cmd_us;  /* the first applied command's arrival */
    }
}

static void build_request(uint8_t *req, uint8_t kind, uint64_t t_us)
{
    memset(req, 0, PIN_REQUEST_SIZE);
    gather_counters();
    req[0] = PIN_MAGIC;
    req[1] = PIN_VERSION;
    req[2] = kind;
    req[3] = relay_open ? PIN_FLAG_RELAY_OPEN : 0u;
    put_u32(&req[4], ++exchange_number);
    put_u64(&req[8], t_us);
    put_u64(&req[16], t_set_us);
    put_u64(&req[24], start_us);
    if (app != NULL) {
        put_u64(&req[32], app->core.last_cmd_us);
        put_u64(&req[40], app->core.have_status ? app->core.last_status_us : 0u);
    }
    put_u16(&req[48], duty[RIG_WIRE_POS]);
    put_u16(&req[50], duty[RIG_WIRE_NEG]);
    if (app != NULL) {
        req[52] = app->core.state;
        req[53] = app->core.fault;
        req[54] = app->core.first_fault;
    }
    req[55] = (uint8_t)latency_n;
    for (unsigned i = 0; i < latency_n; i++) {
        put_u32(&req[56 + 4 * i], latency_us[i]);
    }
    latency_n = 0;
    put_u32(&req[88], lateness_us);
    for (unsigned i = 0; i < PIN_COUNTER_COUNT; i++) {
        put_u32(&req[92 + 4 * i], port_counters[i]);
    }
}

static int64_t ms_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* one exchange for the instant t_us; the links are served while the plant answers */
static void exchange_at(uint64_t t_us)
{
    uint8_t req[PIN_REQUEST_SIZE], reply[PIN_REPLY_SIZE];
    build_request(req, PIN_SAMPLE, t_us);
    if (!pins_send(pins_fd, req)) {
        pins_lost = true;
        return;
    }
    int64_t end = ms_now() + pins_timeout_ms;
    for (;;) {
        struct pollfd fds[PORT_MAX_FDS];
        fds[0] = (struct pollfd){.fd = pins_fd, .events = POLLIN};
        int n = 1 + hal_posix_fds(&fds[1], PORT_MAX_FDS - 1);
        int64_t left = end - ms_now();
        int r = poll(fds, (nfds_t)n, left < 0 ? 0 : (int)left);
        if (r < 0 && errno == EINTR) {
            continue;                      /* a stop signal: this exchange is finished first */
        }
        if (r <= 0) {
            port_warn("the plant did not answer within %d ms", pins_timeout_ms);
            pins_lost = true;
            return;
        }
        if (n > 1) {
            hal_posix_service(&fds[1], n - 1);
        }
        if (fds[0].revents) {
            int k = pins_recv(pins_fd, reply, exchange_number);
            if (k < 0) {
                pins_lost = true;
                return;
            }
            if (k > 0) {
                break;
            }
        }
    }
    counts_in = get_i32(&reply[8]);
    temp_in[RIG_WIRE_POS] = get_i32(&reply[12]);
    temp_in[RIG_WIRE_NEG] = get_i32(&reply[16]);
    temp_valid_in[RIG_WIRE_POS] = (reply[3] & PIN_FLAG_POS_VALID) != 0u;
    temp_valid_in[RIG_WIRE_NEG] = (reply[3] & PIN_FLAG_NEG_VALID) != 0u;
    encoder_reports = (reply[3] & PIN_FLAG_ENCODER) != 0u;
    latched = true;
    latched_us = t_us;
}

void hal_posix_latch(uint64_t t_us)
{
    if (pins_fd >= 0 && !pins_lost) {
        exchange_at(t_us);
    }
}

int32_t hal_encoder_counts(void)
{
    uint64_t now = port_now_us();
    /* woken late (a stall): the latched sample is old, read the pins again now */
    if (pins_fd >= 0 && !pins_lost && (!latched || now > latched_us + PIN_LATE_US)) {
        exchange_at(now);
    }
    latched = false;
    return counts_in;
}

bool hal_temperature_mK(int wire, int32_t *mK)
{
    *mK = temp_in[wire & 1];
    return temp_valid_in[wire & 1];
}

/* The pins change when a value changes, and t_set_us says when: between two samples the
 * plant runs the old duties to that instant and the new ones after it (plant_proc.py).
 * Setting the same value again (every iteration does) is no change.  Two changes within
 * one sample interval send only the last with its time: at most one command answers each
 * report. */
void hal_pwm_set(int wire, uint16_t duty_e4)
{
    if (duty[wire & 1] != duty_e4) {
        duty[wire & 1] = duty_e4;
        t_set_us = port_now_us();
    }
}

void hal_relay_set(bool open)
{
    if (relay_open != open) {
        relay_open = open;
        t_set_us = port_now_us();
    }
}

void hal_posix_bye(void)
{
    hal_pwm_set(RIG_WIRE_POS, 0);
    hal_pwm_set(RIG_WIRE_NEG, 0);
    if (pins_fd >= 0 && !pins_lost) {
        uint8_t req[PIN_REQUEST_SIZE];
        uint64_t now = port_now_us();
        t_set_us = now;
        build_request(req, PIN_BYE, now);
        (void)pins_send(pins_fd, req);
    }
    if (pins_fd >= 0) {
        close(pins_fd);
        pins_fd = -1;
    }
}

void hal_posix_close_links(void)
{
    if (can_link != NULL) {
        can_link->close();
        can_link = NULL;
    }
    if (serial_fd >= 0) {
        close(serial_fd);
        serial_fd = -1;
    }
}
