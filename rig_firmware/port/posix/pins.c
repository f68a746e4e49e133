/* The pin link's client (pin_link.h): a connection to the plant process's socket.
 *
 * The socket lives in a directory of the user's own (the plant makes it in sma_local's
 * private runtime directory): it is opened without following a link and checked (a real
 * directory, this uid's, no group or other permission bits) before the connect, which then
 * goes through the checked descriptor (/proc/self/fd/N/name), as sma_local's own do. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include "port.h"

int pins_connect(const char *path)
{
    const char *slash = strrchr(path, '/');
    if (slash == NULL || slash[1] == '\0' || (size_t)(slash - path) >= 4096u) {
        port_die(PORT_EXIT_USAGE, "--pins %s: give the plant's socket as DIRECTORY/NAME", path);
    }
    char dir[4096];
    memcpy(dir, path, (size_t)(slash - path));
    dir[slash - path] = '\0';
    int dfd = open(dir[0] ? dir : "/", O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
    if (dfd < 0) {
        port_die(PORT_EXIT_PINS, "cannot open the pin link's directory %s: %s", dir, strerror(errno));
    }
    struct stat st;
    if (fstat(dfd, &st) != 0 || st.st_uid != geteuid() || (st.st_mode & 077u)) {
        port_die(PORT_EXIT_PINS, "refusing the pin link's directory %s: it must be yours with "
                 "mode 0700 (no group or other bits)", dir);
    }
    struct sockaddr_un addr = {.sun_family = AF_UNIX};
    int n = snprintf(addr.sun_path, sizeof addr.sun_path, "/proc/self/fd/%d/%s", dfd, slash + 1);
    if (n < 0 || (size_t)n >= sizeof addr.sun_path) {
        port_die(PORT_EXIT_USAGE, "--pins %s: the socket's name is too long", path);
    }
    int fd = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
    if (fd < 0 || connect(fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        port_die(PORT_EXIT_PINS, "cannot connect to the plant on %s: %s", path, strerror(errno));
    }
    close(dfd);
    return fd;
}

bool pins_send(int fd, const uint8_t *req)
{
    ssize_t k = send(fd, req, PIN_REQUEST_SIZE, MSG_NOSIGNAL);
    return k == (ssize_t)PIN_REQUEST_SIZE;
}

int pins_recv(int fd, uint8_t *reply, uint32_t number)
{
    ssize_t k = recv(fd, reply, PIN_REPLY_SIZE + 1u, MSG_DONTWAIT);
    if (k < 0) {
        return errno == EAGAIN || errno == EINTR ? 0 : -1;
    }
    if (k == 0) {
        return -1;                         /* the plant hung up */
    }
    uint32_t got = (uint32_t)reply[4] | (uint32_t)reply[5] << 8 | (uint32_t)reply[6] << 16 |
                   (uint32_t)reply[7] << 24;
    if (k != (ssize_t)PIN_REPLY_SIZE || reply[0] != PIN_MAGIC || reply[1] != PIN_VERSION ||
        reply[2] != PIN_READING || got != number) {
        port_warn("a malformed reply on the pin link (%zd bytes)", k);
        return -1;
    }
    return 1;
}
