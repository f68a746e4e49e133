/* The serial link: a tty or a pty, raw, non-blocking; the framing is the firmware's own
 * (src/serial_frame.c, the same as the sma_serial bus's). */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#include "port.h"

static speed_t speed_of(unsigned baud)
{
    static const struct { unsigned baud; speed_t speed; } table[] = {
        {9600, B9600}, {19200, B19200}, {38400, B38400}, {57600, B57600}, {115200, B115200},
        {230400, B230400}, {460800, B460800}, {500000, B500000}, {921600, B921600},
        {1000000, B1000000}, {2000000, B2000000}, {3000000, B3000000}, {4000000, B4000000},
    };
    for (size_t i = 0; i < sizeof table / sizeof table[0]; i++) {
        if (table[i].baud == baud) {
            return table[i].speed;
        }
    }
    port_die(PORT_EXIT_USAGE, "--baud %u: allowed 9600, 19200, 38400, 57600, 115200, 230400, "
             "460800, 500000, 921600, 1000000, 2000000, 3000000, 4000000", baud);
}

int link_serial_open(const char *path, unsigned baud)
{
    speed_t speed = speed_of(baud);
    int fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        port_die(PORT_EXIT_LINK, "serial: cannot open %s: %s", path, strerror(errno));
    }
    struct termios t;
    if (tcgetattr(fd, &t) != 0) {
        port_die(PORT_EXIT_LINK, "serial: %s is not a terminal: %s", path, strerror(errno));
    }
    cfmakeraw(&t);
    t.c_cflag |= CLOCAL | CREAD;
    t.c_cc[VMIN] = 0;
    t.c_cc[VTIME] = 0;
    cfsetispeed(&t, speed);
    cfsetospeed(&t, speed);
    if (tcsetattr(fd, TCSANOW, &t) != 0) {
        port_die(PORT_EXIT_LINK, "serial: cannot set %s raw at %u baud: %s", path, baud,
                 strerror(errno));
    }
    tcflush(fd, TCIFLUSH);
    return fd;
}
