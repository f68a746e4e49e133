/* The host port of the rig firmware (a Linux process): what its parts share.
 *
 *   main.c            options, real-time setup, the 1 kHz loop on absolute deadlines, the
 *                     orderly stop (heaters off), the echo mode of `sma-hil latency`
 *   hal_posix.c       hal.h: the clock, the receive ring (the board's CAN interrupt), the
 *                     links, the pins (through pins.c)
 *   link_socketcan.c  a raw CAN socket on any interface (vcan0, can0)
 *   link_local.c      sma_local, the project's private bus (docs/bus.md, "Wire format")
 *   link_serial.c     a tty or pty, COBS + CRC-16 (src/serial_frame.c)
 *   pins.c            the pin link client (pin_link.h)
 */
#ifndef PORT_POSIX_H
#define PORT_POSIX_H

#include <poll.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "pin_link.h"
#include "rig_frame.h"

#define PORT_MAX_FDS 72                 /* sma_local: the listener and 64 peers, and more */

/* one port-wide table of counters, carried on the pin link (pin_link.h) */
extern uint32_t port_counters[PIN_COUNTER_COUNT];
#define PORT_COUNT(name) (port_counters[PIN_C_##name])

/* exit statuses besides 0 and 128 + signal */
enum { PORT_EXIT_USAGE = 2, PORT_EXIT_LINK = 3, PORT_EXIT_PINS = 4, PORT_EXIT_PARENT = 5 };

void port_die(int status, const char *fmt, ...) __attribute__((format(printf, 2, 3), noreturn));
void port_warn(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

/* -- time (hal_posix.c): CLOCK_MONOTONIC, optionally skewed like a crystal ------------- */
void port_clock_init(double skew_ppm);
uint64_t port_now_us(void);
/* the CLOCK_MONOTONIC instant (ns) at which the firmware clock reads t_us */
int64_t port_mono_ns_at(uint64_t t_us);

/* -- the CAN-like links: one of them per process --------------------------------------- */
typedef struct {
    const char *name;
    int (*fds)(struct pollfd *fds, int cap);     /* what to wait on: POLLIN each */
    void (*service)(void);                       /* take what is readable, never waits */
    bool (*send)(const rig_frame_t *f);          /* never waits; false: not taken */
    void (*close)(void);
} port_link_t;

const port_link_t *link_socketcan_open(const char *ifname);
/* a kernel filter, python-can's can_filters entry {can_id, can_mask, extended}; call before
 * opening; false when there are too many */
bool link_socketcan_filter(uint32_t id, uint32_t mask, bool extended);
const port_link_t *link_local_open(const char *channel, bool exclusive);

/* a link hands each received frame here, stamped with its arrival (the receive ring) */
bool port_rx_room(void);
void port_rx_push(const rig_frame_t *f, uint64_t t_us);

/* -- serial ----------------------------------------------------------------------------- */
int link_serial_open(const char *path, unsigned baud);       /* the descriptor */

/* -- the HAL's setup and the per-iteration pin work (hal_posix.c) ----------------------- */
void hal_posix_use_can(const port_link_t *link);
void hal_posix_use_serial(int fd);
void hal_posix_use_pins(int fd, int timeout_ms);
int hal_posix_fds(struct pollfd *fds, int cap);             /* the links' descriptors */
void hal_posix_service(const struct pollfd *fds, int n);    /* after a poll: take input */
/* the firmware's state for the pin link's request (rig_main.h's app, as void: no cycle) */
void hal_posix_attach(const void *app);
bool hal_posix_pins_lost(void);                             /* the plant hung up or is silent */
void hal_posix_lateness(uint64_t us);                       /* the iteration's wake-up, late by */
/* the pins read for the instant t_us (the coming deadline), exchanged before it: the
 * iteration at t_us then reads them at once, as a board's latched counter */
void hal_posix_latch(uint64_t t_us);
void hal_posix_bye(void);                                   /* heaters off, BYE, close */
void hal_posix_close_links(void);

/* -- the pin link client (pins.c) --------------------------------------------------------- */
int pins_connect(const char *path);
bool pins_send(int fd, const uint8_t *req);
/* the reply to request `number`: 1 taken, 0 none yet, -1 the plant hung up or answered wrongly */
int pins_recv(int fd, uint8_t *reply, uint32_t number);

#endif
