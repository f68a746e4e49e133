"""Where ``sma_local`` keeps its socket files, and the checks that keep that place private.

The runtime directory is the access control of the bus (docs/bus.md): a 0700 directory
owned by the user means no other uid can even reach a socket path inside it, so it can
neither connect to a member nor list who is there.  It is, in this order of preference:

* ``$SMA_HIL_BUS_DIR`` if set (created if missing; its parent must exist);
* ``$XDG_RUNTIME_DIR/sma-hil-bus`` when ``XDG_RUNTIME_DIR`` is an absolute path to a
  directory owned by the user (systemd's ``/run/user/<uid>``);
* ``/tmp/sma-hil-bus-<uid>``.  In the sticky ``/tmp`` only its owner (or root) can
  rename or remove it; another user can squat the name first, which is refused loudly
  (``owned by uid ...``), never used.

Every directory is checked after ``lstat`` and again on the opened descriptor (same
inode, a real directory and not a symlink, owned by the effective uid, no group or other
permission bits).  The bus then works only through those descriptors (``dir_fd=`` and
``/proc/self/fd/N/...`` socket paths), so renaming or replacing a path after the check
cannot redirect it.
"""
from __future__ import annotations

import errno
import fcntl
import itertools
import os
import re
import secrets
import socket
import stat
import time

import can

ENV_DIR = "SMA_HIL_BUS_DIR"
_CHANNEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}\Z")
CHANNEL_RULE = ("1 to 64 characters from A-Z a-z 0-9 . _ -, the first a letter or digit "
                "(it names a directory: no '/', no '..', no leading '.' or '-')")
_OPEN_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC
MEMBER = re.compile(r"([1-9][0-9]*)-([0-9]+)\.sock\Z")     # <pid>-<n>.sock
LOCK_WAIT_S = 2.0
_COUNTER = itertools.count()


def check_channel(channel: object) -> str:
    """The channel name if it is a safe directory name, else ``ValueError`` saying why."""
    if not isinstance(channel, str) or not _CHANNEL.match(channel):
        raise ValueError(f"sma_local: channel {channel!r} is not allowed; a channel is "
                         f"{CHANNEL_RULE}")
    return channel


def unique_channel(prefix: str = "bench") -> str:
    """A channel name no other bench uses: ``<prefix>-<pid>-<8 hex digits>``.

    For launchers that want a private channel: pass it to the child processes, which
    join it; the launcher itself opens it with ``exclusive=True``."""
    return check_channel(f"{prefix}-{os.getpid()}-{secrets.token_hex(4)}")


def users_runtime_dir() -> str | None:
    """``$XDG_RUNTIME_DIR`` when it is an absolute path to a directory of this user's own
    (not a link), else None."""
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if not (xdg and os.path.isabs(xdg)):
        return None
    try:
        st = os.lstat(xdg)
    except OSError:
        return None
    return xdg if stat.S_ISDIR(st.st_mode) and st.st_uid == os.geteuid() else None


def runtime_dir() -> tuple[str, str]:
    """``(path, what chose it)`` of the runtime directory; not created or checked here."""
    env = os.environ.get(ENV_DIR)
    if env:
        return env, f"${ENV_DIR}"
    xdg = users_runtime_dir()
    if xdg is not None:
        return os.path.join(xdg, "sma-hil-bus"), "$XDG_RUNTIME_DIR"
    return f"/tmp/sma-hil-bus-{os.geteuid()}", "default"


class RefusedDirectory(can.CanInitializationError):
    """A runtime or channel directory refused by the checks above: the environment is
    wrong (another user's, a link, open to others), not the bus; ``drivers.transports.bus`` makes it
    a ConfigError (exit status 2)."""


def _problem(st: os.stat_result) -> str | None:
    if stat.S_ISLNK(st.st_mode):
        return "is a symbolic link, not a directory"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a directory"
    if st.st_uid != os.geteuid():
        return f"is owned by uid {st.st_uid}, not by you (uid {os.geteuid()})"
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        return (f"has mode {mode:04o}: group and other permission bits must be clear "
                "(expected 0700)")
    return None


def private_dir_problem(st: os.stat_result) -> str | None:
    """Why ``st`` is not a private directory of this user's (None: it is one)."""
    return _problem(st)


def open_private_dir(name: str, shown: str, parent_fd: int | None = None) -> int:
    """Create ``name`` (mode 0700) if missing, check it, return an open descriptor.

    ``FileNotFoundError`` if it vanished between create and open (a last member removed
    a channel directory meanwhile: the caller retries); ``CanInitializationError`` naming
    ``shown`` and what is wrong for everything else."""
    created = False
    try:
        os.mkdir(name, 0o700, dir_fd=parent_fd)
        created = True
    except FileExistsError:
        pass
    except FileNotFoundError as err:
        if parent_fd is not None:
            raise
        raise RefusedDirectory(
            f"sma_local: cannot create {shown}: its parent directory does not exist") from err
    except OSError as err:
        raise RefusedDirectory(
            f"sma_local: cannot create {shown}: {err.strerror}") from err
    try:
        st = os.stat(name, dir_fd=parent_fd, follow_symlinks=False)
    except FileNotFoundError:
        raise
    except OSError as err:
        raise RefusedDirectory(f"sma_local: cannot inspect {shown}: {err.strerror}") from err
    problem = _problem(st)
    if problem:
        raise RefusedDirectory(f"sma_local: refusing {shown}: it {problem}; "
                               f"remove it or set ${ENV_DIR} to a private directory")
    try:
        fd = os.open(name, _OPEN_FLAGS, dir_fd=parent_fd)
    except FileNotFoundError:
        raise
    except OSError as err:
        what = "was replaced by a symbolic link" if err.errno == errno.ELOOP else err.strerror
        raise RefusedDirectory(f"sma_local: cannot open {shown}: {what}") from err
    fst = os.fstat(fd)
    if created:
        os.fchmod(fd, 0o700)  # our own new directory: undo what a strict umask took away
        fst = os.fstat(fd)
    problem = _problem(fst)
    if problem is None and (fst.st_dev, fst.st_ino) != (st.st_dev, st.st_ino):
        problem = "was replaced while being opened"
    if problem:
        os.close(fd)
        raise RefusedDirectory(f"sma_local: refusing {shown}: it {problem}")
    return fd


def check_runtime_dir() -> str:
    """Create (0700) and check the runtime directory, as a bus opening would: a launcher
    calls it before any work, so that a refused directory is bad input, said first."""
    root, why = runtime_dir()
    os.close(open_private_dir(root, f"runtime directory {root} (from {why})"))
    return root


class ChannelDir:
    """An opened and checked channel directory: member files, join lock, stale files.

    Returned *locked* (``flock`` on the directory): the caller links to the members and
    binds its own file, then calls :meth:`unlock`, so joins never interleave.  All paths
    go through the descriptor: ``/proc/self/fd/N/<name>`` for sockets, ``dir_fd`` else."""

    def __init__(self, channel: str):
        self.channel = check_channel(channel)
        root, why = runtime_dir()
        self.path = os.path.join(root, channel)
        self.where = f"sma_local channel {channel!r} ({self.path})"
        self.stale_removed = 0
        self.uid = os.geteuid()
        self.cfd = self.rfd = -1
        if not os.path.isdir("/proc/self/fd"):
            raise can.CanInitializationError("sma_local needs Linux with /proc mounted")
        self.rfd = open_private_dir(root, f"runtime directory {root} (from {why})")
        self.sweep()
        try:
            for _ in range(20):   # the last member may remove the channel directory meanwhile
                try:
                    self.cfd = open_private_dir(channel, f"channel directory {self.path}",
                                                self.rfd)
                except FileNotFoundError:
                    continue
                if not self.lock(LOCK_WAIT_S):
                    raise can.CanInitializationError(
                        f"{self.where}: another process has held the channel lock for more "
                        f"than {LOCK_WAIT_S} s (stopped while joining?)")
                if os.fstat(self.cfd).st_nlink > 0:
                    return
                os.close(self.cfd)     # removed while we waited for the lock: make it anew
                self.cfd = -1
            raise can.CanInitializationError(f"{self.where}: the channel directory keeps "
                                              "disappearing while opening")
        except BaseException:
            self.close()
            raise

    def sweep(self, limit: int = 64) -> None:
        """Remove other channels that only hold files of dead processes.

        A unique channel is never opened again, so nobody else would clean up after a
        killed bench.  A file counts as stale only if its pid is gone (``kill(pid, 0)``)
        *and* connecting to it is refused: live members are never connected to here,
        and a pid reused by another process only delays the cleanup."""
        try:
            names = [e.name for e in os.scandir(self.rfd)
                     if e.name != self.channel and _CHANNEL.match(e.name)
                     and e.is_dir(follow_symlinks=False)][:limit]
        except OSError:
            return
        for name in names:
            try:
                other = _Swept(name, self.rfd)
            except OSError:
                continue
            try:
                if not other.lock(0):
                    continue                   # someone is joining it right now
                for member, pid in other.members():
                    if not pid_alive(pid):
                        other.clean(member)
                self.stale_removed += other.stale_removed
                try:
                    os.rmdir(name, dir_fd=self.rfd)    # fails while anything is left
                except OSError:
                    pass
                other.unlock()
            finally:
                other.close()

    def lock(self, wait_s: float) -> bool:
        """The join lock within ``wait_s`` (a stopped holder must not hang anyone)."""
        end = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(self.cfd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return True
            except BlockingIOError:
                if time.monotonic() >= end:
                    return False
                time.sleep(0.001)

    def unlock(self) -> None:
        fcntl.flock(self.cfd, fcntl.LOCK_UN)

    def sockpath(self, name: str) -> str:
        return f"/proc/self/fd/{self.cfd}/{name}"   # the checked directory, not its path

    def members(self) -> list[tuple[str, int]]:
        """``(file name, pid from the name)`` of every member file, live or stale."""
        out = []
        for entry in os.scandir(self.cfd):
            m = MEMBER.match(entry.name)
            if m:
                out.append((entry.name, int(m.group(1))))
        return out

    def probe(self, name: str) -> socket.socket | str | None:
        """Connect to a member: the socket if live, ``"busy"`` if live with a full
        backlog, None if not a live member (a stale socket file is unlinked)."""
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
        sock.setblocking(False)
        try:
            sock.connect(self.sockpath(name))
            return sock
        except BlockingIOError:
            sock.close()
            return "busy"
        except ConnectionRefusedError:      # a socket file nobody listens on: stale
            sock.close()
            try:
                if stat.S_ISSOCK(os.stat(name, dir_fd=self.cfd, follow_symlinks=False).st_mode):
                    os.unlink(name, dir_fd=self.cfd)
                    self.stale_removed += 1
            except OSError:
                pass
        except OSError:
            sock.close()
        return None

    def clean(self, name: str) -> None:
        """Unlink ``name`` if it is stale; a live member is left alone."""
        probe = self.probe(name)
        if isinstance(probe, socket.socket):
            probe.close()

    def bind(self, sock: socket.socket) -> str:
        """Bind ``sock`` to a fresh ``<pid>-<n>.sock``; returns the name."""
        for _ in range(100):
            name = f"{os.getpid()}-{next(_COUNTER)}.sock"
            try:
                sock.bind(self.sockpath(name))
                return name
            except OSError as err:
                if err.errno != errno.EADDRINUSE:
                    raise can.CanInitializationError(f"{self.where}: cannot bind: "
                                                     f"{err.strerror}") from err
                self.clean(name)      # a file left by an earlier process with our pid
        raise can.CanInitializationError(f"{self.where}: no free socket name")

    def leave(self, name: str, last: bool) -> None:
        """Unlink our file; if we seem ``last``, clear stale files; rmdir if empty."""
        if self.cfd < 0 or not self.lock(0.5):
            return                     # a stale file then: the next opener removes it
        try:
            os.unlink(name, dir_fd=self.cfd)
            if last:
                for other, _ in self.members():
                    self.clean(other)
            os.rmdir(self.channel, dir_fd=self.rfd)
        except OSError:
            pass                       # ENOTEMPTY: others are still there
        finally:
            self.unlock()

    def close(self) -> None:
        for fd in (self.cfd, self.rfd):
            if fd >= 0:
                os.close(fd)
        self.cfd = self.rfd = -1


def pid_alive(pid: int) -> bool:
    """The process exists (a zombie counts; EPERM: another uid's, alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True     # EPERM: alive, another uid's (or another pid namespace's)
    return True


class _Swept(ChannelDir):
    """Another channel of the runtime directory, opened only to remove dead files."""

    def __init__(self, name: str, rfd: int):       # no sweep, no lock, no retries
        self.channel, self.path, self.where = name, name, name
        self.stale_removed, self.uid, self.rfd = 0, os.geteuid(), -1
        st = os.stat(name, dir_fd=rfd, follow_symlinks=False)
        if _problem(st):
            raise OSError(f"{name}: not a private directory")
        self.cfd = os.open(name, _OPEN_FLAGS, dir_fd=rfd)


def list_channels() -> list[str]:
    """Channel directories in the runtime directory (for ``detect_available_configs``)."""
    path, _ = runtime_dir()
    try:
        st = os.lstat(path)
        if _problem(st):
            return []
        return sorted(e.name for e in os.scandir(path)
                      if _CHANNEL.match(e.name) and e.is_dir(follow_symlinks=False))
    except OSError:
        return []
