/* sma_local, the project's private bus (docs/bus.md), joined as a member the way
 * drivers/transports/local_bus.py joins it, so the C rig runs on any machine without root or a CAN
 * module:
 *
 * - the runtime directory: $SMA_HIL_BUS_DIR, else $XDG_RUNTIME_DIR/sma-hil-bus when that
 *   is an absolute path to a directory of this user's, else /tmp/sma-hil-bus-<uid>; it and
 *   the channel directory are created 0700 and each checked after lstat and again on the
 *   opened descriptor (a real directory, this uid's, no group or other bits, the same
 *   inode); every path after that goes through the descriptors (/proc/self/fd/N/name);
 * - joining under flock on the channel directory (at most 2 s): connect to every member
 *   file <pid>-<n>.sock (a refused one is stale and unlinked; a full backlog is a live
 *   member, not joined), check each connection's SO_PEERCRED uid, refuse a channel with
 *   live members when exclusive, bind our own <pid>-<n>.sock, listen, unlock, then a
 *   hello on every connection made (pid in the ID field, n in data[0:4]);
 * - members that join later are accepted (also before each send, so a frame sent after
 *   their open reaches them), their uid checked, at most 64 peers;
 * - records of exactly 16 bytes (drivers/transports/local_wire.py); anything else is dropped and
 *   counted (link_rx_malformed), never fatal; a hello is taken only as an accepted
 *   connection's first record;
 * - sends never wait: a peer whose queue is full misses the frame (link_tx_dropped); a
 *   peer gone (EOF, EPIPE) is forgotten and its file, known from its hello, unlinked if
 *   it refuses connections;
 * - at the end our file is unlinked, stale files cleared when we were alone, and the
 *   channel directory removed when empty.
 * Not done here: sweeping other channels of dead benches (any Python opener does it). */
#define _GNU_SOURCE
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <regex.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include "port.h"

#define MAGIC 0x5Au
#define VERSION 1u
#define KIND_FRAME 0u
#define KIND_HELLO 1u
#define RECORD 16
#define MAX_PEERS 64
#define SNDBUF 106496
#define NAME_MAX_LEN 40

typedef struct {
    int fd;
    bool first;                            /* no record read from it yet */
    char name[NAME_MAX_LEN];               /* its socket file, once known ("" before) */
} peer_t;

static peer_t peers[MAX_PEERS];
static int n_peers;
static int rfd = -1, cfd = -1, lfd = -1;
static char own[NAME_MAX_LEN], channel_name[65];
static unsigned own_n;

static bool private_dir(const struct stat *st)
{
    return S_ISDIR(st->st_mode) && st->st_uid == geteuid() && !(st->st_mode & 077u);
}

/* mkdir 0700 if missing, check, open; -1 with ENOENT if it vanished meanwhile */
static int open_private(int parent, const char *name, const char *shown)
{
    bool created = mkdirat(parent, name, 0700) == 0;
    if (!created && errno != EEXIST) {
        if (errno == ENOENT && parent != AT_FDCWD) {
            return -1;
        }
        port_die(PORT_EXIT_LINK, "sma_local: cannot create %s: %s", shown, strerror(errno));
    }
    struct stat st, fst;
    if (fstatat(parent, name, &st, AT_SYMLINK_NOFOLLOW) != 0) {
        if (errno == ENOENT) {
            return -1;
        }
        port_die(PORT_EXIT_LINK, "sma_local: cannot inspect %s: %s", shown, strerror(errno));
    }
    if (!private_dir(&st)) {
        port_die(PORT_EXIT_LINK, "sma_local: refusing %s: it must be a real directory of uid "
                 "%u with mode 0700; remove it or set $SMA_HIL_BUS_DIR to a private directory",
                 shown, (unsigned)geteuid());
    }
    int fd = openat(parent, name, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
    if (fd < 0) {
        if (errno == ENOENT) {
            return -1;
        }
        port_die(PORT_EXIT_LINK, "sma_local: cannot open %s: %s", shown, strerror(errno));
    }
    if (created) {
        fchmod(fd, 0700);                  /* our own new directory: undo a strict umask */
    }
    if (fstat(fd, &fst) != 0 || !private_dir(&fst) || fst.st_ino != st.st_ino ||
        fst.st_dev != st.st_dev) {
        port_die(PORT_EXIT_LINK, "sma_local: refusing %s: it was replaced while being opened", shown);
    }
    return fd;
}

static void runtime_dir(char *out, size_t cap, const char **why)
{
    const char *env = getenv("SMA_HIL_BUS_DIR");
    const char *xdg = getenv("XDG_RUNTIME_DIR");
    struct stat st;
    if (env != NULL && env[0] != '\0') {
        snprintf(out, cap, "%s", env);
        *why = "$SMA_HIL_BUS_DIR";
    } else if (xdg != NULL && xdg[0] == '/' && lstat(xdg, &st) == 0 && S_ISDIR(st.st_mode) &&
               st.st_uid == geteuid()) {
        snprintf(out, cap, "%s/sma-hil-bus", xdg);
        *why = "$XDG_RUNTIME_DIR";
    } else {
        snprintf(out, cap, "/tmp/sma-hil-bus-%u", (unsigned)geteuid());
        *why = "default";
    }
}

static bool lock_channel(double wait_s)
{
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        if (flock(cfd, LOCK_EX | LOCK_NB) == 0) {
            return true;
        }
        clock_gettime(CLOCK_MONOTONIC, &t);
        if ((double)(t.tv_sec - t0.tv_sec) + (t.tv_nsec - t0.tv_nsec) * 1e-9 >= wait_s) {
            return false;
        }
        nanosleep(&(struct timespec){0, 1000000}, NULL);
    }
}

static void sock_path(struct sockaddr_un *a, const char *name)
{
    *a = (struct sockaddr_un){.sun_family = AF_UNIX};
    snprintf(a->sun_path, sizeof a->sun_path, "/proc/self/fd/%d/%s", cfd, name);
}

static bool member_name(const char *name)
{
    static regex_t re;
    static bool compiled;
    if (!compiled) {
        compiled = regcomp(&re, "^[1-9][0-9]*-[0-9]+\\.sock$", REG_EXTENDED | REG_NOSUB) == 0;
    }
    return compiled && regexec(&re, name, 0, NULL, 0) == 0 && strlen(name) < NAME_MAX_LEN;
}

/* connect to a member: its descriptor, -2 when live but its backlog is full, -1 when it
 * is no live member (a socket file nobody listens on is unlinked: stale) */
static int probe(const char *name)
{
    int fd = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    if (fd < 0) {
        return -1;
    }
    struct sockaddr_un a;
    sock_path(&a, name);
    if (connect(fd, (struct sockaddr *)&a, sizeof a) == 0) {
        return fd;
    }
    int err = errno;
    close(fd);
    if (err == EAGAIN || err == EINPROGRESS) {
        return -2;
    }
    struct stat st;
    if (err == ECONNREFUSED && fstatat(cfd, name, &st, AT_SYMLINK_NOFOLLOW) == 0 &&
        S_ISSOCK(st.st_mode)) {
        unlinkat(cfd, name, 0);
    }
    return -1;
}

static void clean(const char *name)
{
    int fd = probe(name);
    if (fd >= 0) {
        close(fd);
    }
}

static bool peer_uid_ok(int fd)
{
    struct ucred cr;
    socklen_t len = sizeof cr;
    return getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cr, &len) == 0 && cr.uid == geteuid();
}

static void add_peer(int fd, const char *name)
{
    int sndbuf = SNDBUF;
    setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf);
    peers[n_peers] = (peer_t){.fd = fd, .first = true};
    snprintf(peers[n_peers].name, NAME_MAX_LEN, "%s", name ? name : "");
    n_peers++;
    PORT_COUNT(link_peers) = (uint32_t)n_peers;
}

static void lost(int i)
{
    peer_t p = peers[i];
    close(p.fd);
    peers[i] = peers[--n_peers];
    PORT_COUNT(link_peers) = (uint32_t)n_peers;
    if (p.name[0] && flock(cfd, LOCK_EX | LOCK_NB) == 0) {
        clean(p.name);                     /* killed? its file refuses: unlinked */
        flock(cfd, LOCK_UN);
    }
}

static void accept_pending(void)
{
    for (;;) {
        int fd = accept4(lfd, NULL, NULL, SOCK_CLOEXEC | SOCK_NONBLOCK);
        if (fd < 0) {
            return;                        /* EAGAIN: none pending */
        }
        if (!peer_uid_ok(fd) || n_peers >= MAX_PEERS) {
            close(fd);
            continue;
        }
        add_peer(fd, NULL);
    }
}

static void encode(uint8_t *r, uint8_t kind, uint8_t flags, uint8_t dlc, uint32_t id,
                   const uint8_t *data)
{
    memset(r, 0, RECORD);
    r[0] = MAGIC;
    r[1] = (uint8_t)(VERSION << 4 | kind);
    r[2] = flags;
    r[3] = dlc;
    for (int i = 0; i < 4; i++) {
        r[4 + i] = (uint8_t)(id >> (8 * i));
    }
    if (dlc) {
        memcpy(&r[8], data, dlc);
    }
}

static void send_on(int i, const uint8_t *r)
{
    if (send(peers[i].fd, r, RECORD, MSG_DONTWAIT | MSG_NOSIGNAL) == RECORD) {
        return;
    }
    if (errno == EAGAIN) {
        PORT_COUNT(link_tx_dropped)++;
    } else {
        lost(i);
    }
}

/* one record, checked field by field against drivers/transports/local_wire.py's table */
static void parse(peer_t *p, const uint8_t *r, ssize_t n)
{
    bool first = p->first;
    p->first = false;
    if (n != RECORD || r[0] != MAGIC || r[1] >> 4 != VERSION) {
        PORT_COUNT(link_rx_malformed)++;
        return;
    }
    uint32_t id = (uint32_t)r[4] | (uint32_t)r[5] << 8 | (uint32_t)r[6] << 16 | (uint32_t)r[7] << 24;
    uint8_t kind = r[1] & 0x0Fu, flags = r[2], dlc = r[3];
    if (kind == KIND_FRAME) {
        bool ok = !(flags & ~1u) && dlc <= 8u && id <= (flags ? 0x1FFFFFFFu : 0x7FFu);
        for (int i = 8 + dlc; ok && i < RECORD; i++) {
            ok = r[i] == 0u;
        }
        if (!ok) {
            PORT_COUNT(link_rx_malformed)++;
            return;
        }
        rig_frame_t f = {.id = id, .len = dlc, .extended = flags != 0u};
        memcpy(f.data, &r[8], dlc);
        port_rx_push(&f, port_now_us());
        return;
    }
    bool hello = kind == KIND_HELLO && !flags && !dlc && id && !r[12] && !r[13] && !r[14] && !r[15];
    if (hello && first) {
        uint32_t n = (uint32_t)r[8] | (uint32_t)r[9] << 8 | (uint32_t)r[10] << 16 | (uint32_t)r[11] << 24;
        snprintf(p->name, NAME_MAX_LEN, "%u-%u.sock", id, n);
        return;
    }
    PORT_COUNT(link_rx_malformed)++;        /* a hello anywhere else, or an unknown kind */
}

static int local_fds(struct pollfd *fds, int cap)
{
    int k = 0;
    if (k < cap) {
        fds[k++] = (struct pollfd){.fd = lfd, .events = POLLIN};
    }
    for (int i = 0; i < n_peers && k < cap; i++) {
        fds[k++] = (struct pollfd){.fd = peers[i].fd, .events = POLLIN | POLLRDHUP};
    }
    return k;
}

static void local_service(void)
{
    accept_pending();
    for (int i = 0; i < n_peers;) {
        uint8_t r[RECORD + 1];
        if (!port_rx_room()) {
            return;                        /* the rest stays queued in the kernel */
        }
        ssize_t k = recv(peers[i].fd, r, sizeof r, MSG_DONTWAIT);
        if (k < 0) {
            if (errno == EAGAIN) {
                i++;
            } else {
                lost(i);
            }
            continue;
        }
        if (k == 0) {                      /* EOF, or an empty record: a hang-up tells */
            struct pollfd p = {.fd = peers[i].fd, .events = POLLRDHUP};
            if (poll(&p, 1, 0) > 0 && (p.revents & (POLLRDHUP | POLLHUP))) {
                lost(i);
                continue;
            }
        }
        parse(&peers[i], r, k);
    }
}

static bool local_send(const rig_frame_t *f)
{
    uint8_t r[RECORD];
    if (f->len > 8u || f->id > (f->extended ? 0x1FFFFFFFu : 0x7FFu)) {
        return false;
    }
    struct pollfd p = {.fd = lfd, .events = POLLIN};
    if (poll(&p, 1, 0) > 0) {
        accept_pending();                  /* a member joined: link it before this frame */
    }
    encode(r, KIND_FRAME, f->extended ? 1u : 0u, f->len, f->id, f->data);
    for (int i = n_peers - 1; i >= 0; i--) {
        send_on(i, r);
    }
    return true;
}

static void local_close(void)
{
    if (cfd < 0) {
        return;
    }
    if (lock_channel(0.5)) {
        if (own[0]) {
            unlinkat(cfd, own, 0);
        }
        if (n_peers == 0) {
            DIR *d = fdopendir(dup(cfd));
            struct dirent *e;
            while (d != NULL && (e = readdir(d)) != NULL) {
                if (member_name(e->d_name)) {
                    clean(e->d_name);
                }
            }
            if (d != NULL) {
                closedir(d);
            }
        }
        unlinkat(rfd, channel_name, AT_REMOVEDIR);   /* fails while others are there */
        flock(cfd, LOCK_UN);
    }
    for (int i = 0; i < n_peers; i++) {
        close(peers[i].fd);
    }
    n_peers = 0;
    close(lfd);
    close(cfd);
    close(rfd);
    cfd = rfd = lfd = -1;
}

static const port_link_t the_link = {"sma_local", local_fds, local_service, local_send, local_close};

static bool channel_ok(const char *c)
{
    size_t n = strlen(c);
    if (n < 1 || n > 64) {
        return false;
    }
    for (size_t i = 0; i < n; i++) {
        char ch = c[i];
        bool alnum = (ch >= 'A' && ch <= 'Z') || (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9');
        if (!alnum && (i == 0 || (ch != '.' && ch != '_' && ch != '-'))) {
            return false;
        }
    }
    return true;
}

static void join(bool exclusive)
{
    DIR *d = fdopendir(dup(cfd));
    if (d == NULL) {
        port_die(PORT_EXIT_LINK, "sma_local: cannot list the channel: %s", strerror(errno));
    }
    int live = 0;
    struct dirent *e;
    while ((e = readdir(d)) != NULL) {
        if (!member_name(e->d_name)) {
            continue;
        }
        int fd = probe(e->d_name);
        if (fd == -1) {
            continue;
        }
        live++;
        if (fd == -2) {
            continue;                      /* live, but not accepting: unreachable */
        }
        if (!peer_uid_ok(fd) || n_peers >= MAX_PEERS || exclusive) {
            close(fd);
            continue;
        }
        add_peer(fd, e->d_name);
    }
    closedir(d);
    if (exclusive && live) {
        port_die(PORT_EXIT_LINK, "sma_local channel '%s' is in use; exclusive refuses a channel "
                 "with live members", channel_name);
    }
    lfd = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    for (own_n = 0; lfd >= 0 && own_n < 100000u; own_n++) {
        snprintf(own, sizeof own, "%d-%u.sock", (int)getpid(), own_n);
        struct sockaddr_un a;
        sock_path(&a, own);
        if (bind(lfd, (struct sockaddr *)&a, sizeof a) == 0) {
            break;
        }
        if (errno != EADDRINUSE) {
            port_die(PORT_EXIT_LINK, "sma_local: cannot bind: %s", strerror(errno));
        }
        clean(own);                        /* a file left by an earlier process with our pid */
    }
    if (lfd < 0 || listen(lfd, MAX_PEERS) != 0) {
        port_die(PORT_EXIT_LINK, "sma_local: cannot listen: %s", strerror(errno));
    }
}

const port_link_t *link_local_open(const char *channel, bool exclusive)
{
    if (!channel_ok(channel)) {
        port_die(PORT_EXIT_USAGE, "sma_local: channel '%s' is not allowed; a channel is 1 to 64 "
                 "characters from A-Z a-z 0-9 . _ -, the first a letter or digit", channel);
    }
    snprintf(channel_name, sizeof channel_name, "%s", channel);
    char root[4096], shown[4200];
    const char *why;
    runtime_dir(root, sizeof root, &why);
    snprintf(shown, sizeof shown, "runtime directory %s (from %s)", root, why);
    rfd = open_private(AT_FDCWD, root, shown);
    for (int attempt = 0; attempt < 20 && cfd < 0; attempt++) {
        snprintf(shown, sizeof shown, "channel directory %s/%s", root, channel);
        cfd = open_private(rfd, channel, shown);
        if (cfd < 0) {
            continue;                      /* the last member removed it meanwhile */
        }
        if (!lock_channel(2.0)) {
            port_die(PORT_EXIT_LINK, "sma_local channel '%s': another process has held the "
                     "channel lock for more than 2 s (stopped while joining?)", channel);
        }
        struct stat st;
        if (fstat(cfd, &st) == 0 && st.st_nlink > 0) {
            break;
        }
        close(cfd);                        /* removed while we waited for the lock */
        cfd = -1;
    }
    if (cfd < 0) {
        port_die(PORT_EXIT_LINK, "sma_local channel '%s': the directory keeps disappearing", channel);
    }
    join(exclusive);
    flock(cfd, LOCK_UN);
    uint8_t hello[RECORD], n_le[8] = {0};
    for (int i = 0; i < 4; i++) {
        n_le[i] = (uint8_t)(own_n >> (8 * i));
    }
    encode(hello, KIND_HELLO, 0, 0, (uint32_t)getpid(), NULL);
    memcpy(&hello[8], n_le, 4);
    for (int i = n_peers - 1; i >= 0; i--) {
        send_on(i, hello);
    }
    return &the_link;
}
