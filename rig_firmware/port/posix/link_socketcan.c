/* A raw CAN socket (SocketCAN) on any interface: vcan0, can0.  Classic frames only; the
 * kernel does not hand a raw socket its own frames back (CAN_RAW_RECV_OWN_MSGS is off by
 * default).  `--can-filter ID:MASK` sets the socket's kernel filter like python-can's
 * can_filters of a bench (standard frames), so both rigs see the same traffic. */
#define _GNU_SOURCE
#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include "port.h"

static int fd = -1;
static struct can_filter filters[8];
static int filter_count;

bool link_socketcan_filter(uint32_t id, uint32_t mask, bool extended)
{
    if (filter_count == (int)(sizeof filters / sizeof filters[0])) {
        return false;
    }
    filters[filter_count].can_id = extended ? (id & CAN_EFF_MASK) | CAN_EFF_FLAG : id & CAN_SFF_MASK;
    filters[filter_count].can_mask = (extended ? mask & CAN_EFF_MASK : mask & CAN_SFF_MASK) | CAN_EFF_FLAG;
    filter_count++;
    return true;
}

static int can_fds(struct pollfd *fds, int cap)
{
    if (cap < 1) {
        return 0;
    }
    fds[0] = (struct pollfd){.fd = fd, .events = POLLIN};
    return 1;
}

static void can_service(void)
{
    struct can_frame cf;
    while (port_rx_room()) {
        ssize_t k = recv(fd, &cf, sizeof cf, MSG_DONTWAIT);
        if (k != (ssize_t)sizeof cf) {
            return;                        /* EAGAIN (or a short read, not classic CAN) */
        }
        if (cf.can_id & CAN_ERR_FLAG) {
            continue;
        }
        rig_frame_t f = {0};
        f.extended = (cf.can_id & CAN_EFF_FLAG) != 0u;
        f.id = cf.can_id & (f.extended ? CAN_EFF_MASK : CAN_SFF_MASK);
        f.len = (cf.can_id & CAN_RTR_FLAG) ? 0u : cf.can_dlc;
        memcpy(f.data, cf.data, f.len > 8u ? 8u : f.len);
        port_rx_push(&f, port_now_us());
    }
}

static bool can_send(const rig_frame_t *f)
{
    struct can_frame cf = {0};
    cf.can_id = f->extended ? (f->id & CAN_EFF_MASK) | CAN_EFF_FLAG : f->id & CAN_SFF_MASK;
    cf.can_dlc = f->len > 8u ? 8u : f->len;
    memcpy(cf.data, f->data, cf.can_dlc);
    return send(fd, &cf, sizeof cf, MSG_DONTWAIT) == (ssize_t)sizeof cf;
}

static void can_close(void)
{
    if (fd >= 0) {
        close(fd);
        fd = -1;
    }
}

static const port_link_t the_link = {"socketcan", can_fds, can_service, can_send, can_close};

const port_link_t *link_socketcan_open(const char *ifname)
{
    if (strlen(ifname) >= IFNAMSIZ) {
        port_die(PORT_EXIT_USAGE, "--channel %s: not a network interface name", ifname);
    }
    fd = socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC | SOCK_NONBLOCK, CAN_RAW);
    if (fd < 0) {
        port_die(PORT_EXIT_LINK, "socketcan: no CAN socket (%s): does this kernel have CAN?",
                 strerror(errno));
    }
    struct ifreq ifr = {0};
    strcpy(ifr.ifr_name, ifname);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) != 0) {
        port_die(PORT_EXIT_LINK, "socketcan: no interface %s (%s): is it there and up?", ifname,
                 strerror(errno));
    }
    if (filter_count > 0 &&
        setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters,
                   (socklen_t)(sizeof filters[0] * (size_t)filter_count)) != 0) {
        port_die(PORT_EXIT_LINK, "socketcan: cannot set the filters: %s", strerror(errno));
    }
    struct sockaddr_can addr = {.can_family = AF_CAN, .can_ifindex = ifr.ifr_ifindex};
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        port_die(PORT_EXIT_LINK, "socketcan: cannot bind to %s: %s", ifname, strerror(errno));
    }
    return &the_link;
}
