"""``sma_local``: CAN frames among the processes of one user on one host, nowhere else.

``can.Bus(interface="sma_local", channel="NAME")`` (the ``can.interface`` entry point
``sma_local``) replaces python-can's ``udp_multicast``, which puts every frame on the LAN,
lets any local user read and forge frames, dies of one malformed datagram and cross-talks
between benches (docs/bus.md has the whole design and the figures).  Guarantees:

* **Nothing leaves the host**: only ``AF_UNIX`` sockets, never an ``AF_INET``/``AF_INET6``
  one, and never the abstract namespace (it has no permission check).
* **Only the same uid**: each bus listens on ``<pid>-<n>.sock`` in a channel directory of
  the per-user 0700 runtime directory (:mod:`drivers.transports.local_dir`), which no other uid can
  even traverse.  Root can, so each connection's ``SO_PEERCRED`` uid is checked once, when
  it is made (no cost per frame): a foreign one is closed, counted in ``peers_refused``.
* **A sender never blocks on a peer**: the members form a mesh of ``SOCK_SEQPACKET``
  connections, one per pair (a joining bus connects to every live member; members accept,
  also at each ``send``, so a frame sent after a peer's open returned reaches it).  Sends
  are ``MSG_DONTWAIT``: a peer whose queue is full misses the frame (``tx_dropped``).  Not
  ``SOCK_DGRAM``: Linux queues at most ``net.unix.max_dgram_qlen`` + 1 = 11 datagrams per
  receiving socket, all senders together, whatever ``SO_RCVBUF`` says (11 ms at 1 kHz).
  A connection's queue is bounded by the *sender's* ``SO_SNDBUF``: ``SNDBUF_REQUEST``
  (doubled by the kernel to 212992 B) holds ~278 frames per peer (measured), for at most
  ``MAX_PEERS`` peers.  Nothing is buffered in user space: a flood cannot grow memory.
* **Garbage is counted, never raised**: a record that is not exactly what
  :func:`drivers.transports.local_wire.encode_frame` makes is dropped and counted in
  ``rx_errors[reason]`` (``rx_malformed``: their sum).
* **Dead peers cost nothing**: a gone peer (EOF, ``EPIPE``) is forgotten; its socket file,
  if left (SIGKILL), refuses connections and is unlinked by the first member to notice or
  the next opener (``stale_removed``); opening any channel also sweeps away other
  channels that only hold files of dead pids (:meth:`ChannelDir.sweep`).

Carried: classic data frames with 11- or 29-bit IDs; remote, error and FD frames are
refused at ``send`` (``ValueError``).  Timestamps: receive time, never decreasing per bus.
``exclusive=True`` refuses a channel with live members and names their pids (a launcher's
own bus; its children join).  ``receive_own_messages=True`` also hands a bus its own
frames (``is_rx`` False).  Joining is serialised by ``flock`` on the channel directory so
two buses opening at once still link; a lock held over ``LOCK_WAIT_S`` is an error.
``send`` never waits; ``recv(0)`` returns a frame already queued, also one behind a
peer's hello or on a link not accepted yet; ``recv(None)`` waits in ``SLICE_S`` slices,
so a ``shutdown()`` from another thread ends it (closing an epoll does not wake a thread
waiting on it).
"""
from __future__ import annotations

import select
import socket
import struct
import threading
import time
from typing import Any

import can

from drivers.transports.local_dir import MEMBER, ChannelDir, list_channels
from drivers.transports.local_wire import (BAD, FRAME, HELLO, KIND_HELLO, MAGIC, RECORD, RECORD_SIZE, VERSION,
                         encode_data, encode_frame, parse_record)

SNDBUF_REQUEST = 106_496
MAX_PEERS = 64
SLICE_S = 0.25
_SEND = socket.MSG_DONTWAIT | socket.MSG_NOSIGNAL


def _peer(sock: socket.socket) -> tuple[int, int]:
    """(pid, uid) of the other end, as the kernel recorded them at connect/listen."""
    pid, uid, _ = struct.unpack("3i", sock.getsockopt(socket.SOL_SOCKET,
                                                      socket.SO_PEERCRED, 12))
    return pid, uid


class _Link:
    """One connection to one peer: ``name`` is its socket file, once known."""
    __slots__ = ("sock", "fd", "name", "first", "own")

    def __init__(self, sock: socket.socket, name: str | None = None, own: bool = False):
        sock.setblocking(False)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF_REQUEST)
        self.sock, self.fd, self.name, self.first, self.own = sock, sock.fileno(), name, True, own


class LocalBus(can.BusABC):
    """Classic CAN frames among the buses of one channel, one user, one host."""

    def __init__(self, channel: str | None = None, exclusive: bool = False,
                 receive_own_messages: bool = False, can_filters: Any = None, **kwargs: Any):
        self._closed = True                 # until fully open: shutdown() then only cleans
        self._lock = threading.Lock()       # link table: send and receive may be two threads
        self._links: dict[int, _Link] = {}
        self._peers: tuple[_Link, ...] = ()  # the links a frame goes out on (not our own):
        self._dir: ChannelDir | None = None
        self._listener: socket.socket | None = None
        self._lfd = -1
        self._name: str | None = None
        self._own_tx: socket.socket | None = None
        self.rx_errors: dict[str, int] = {}
        self.tx_dropped = self.peers_refused = self.peers_unreachable = 0
        self._last_ts = 0.0
        self._epoll = select.epoll()
        try:
            try:
                self._dir = ChannelDir(channel)     # returned locked
            except ValueError as err:
                raise can.CanInitializationError(str(err)) from err
            self.channel = channel
            self.channel_info = f"sma_local {channel} in {self._dir.path}"
            self._where = self._dir.where
            try:
                self._join(bool(exclusive))
            finally:
                self._dir.unlock()
            self._hello()
            if receive_own_messages:
                tx, rx = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
                self._own_tx = _Link(tx).sock
                self._add(_Link(rx, own=True))
            self._lpoll = select.poll()
            self._lpoll.register(self._lfd, select.POLLIN)
            self._epoll.register(self._lfd, select.EPOLLIN)
            self._qpoll = select.poll()                 # queued(): the epoll readable?
            self._qpoll.register(self._epoll.fileno(), select.POLLIN)
            super().__init__(channel, can_filters=can_filters, **kwargs)
        except BaseException:
            self._release()
            raise
        self._closed = False

    # -- joining (under the channel lock) ---------------------------------------------
    def _join(self, exclusive: bool) -> None:
        """Link to every live member, or refuse if ``exclusive``; then bind our file."""
        live = []
        for name, pid in self._dir.members():
            sock = self._dir.probe(name)
            if sock is None:
                continue
            if sock == "busy":          # live, but it has not accepted anyone for a while
                live.append(pid)
                self.peers_unreachable += 1
                continue
            pid, uid = _peer(sock)
            live.append(pid)
            if uid != self._dir.uid or len(self._links) >= MAX_PEERS or exclusive:
                self.peers_refused += not exclusive
                sock.close()
            else:
                self._add(_Link(sock, name))
        if exclusive and live:
            pids = ", ".join(str(p) for p in sorted(set(live)))
            raise can.CanInitializationError(
                f"{self._where} is in use by pid {pids}; exclusive=True refuses a channel "
                "with live members: use another channel (drivers.transports.local_dir.unique_channel())")
        self._listener = socket.socket(socket.AF_UNIX,
                                       socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
        self._listener.setblocking(False)
        self._name = self._dir.bind(self._listener)
        self._listener.listen(MAX_PEERS)
        self._lfd = self._listener.fileno()

    def _hello(self) -> None:
        """Tell the members we linked to which file is ours (for their stale check)."""
        pid, n = MEMBER.match(self._name).groups()
        hello = RECORD.pack(MAGIC, VERSION << 4 | KIND_HELLO, 0, 0, int(pid),
                            int(n).to_bytes(4, "little") + bytes(4))
        for link in tuple(self._links.values()):
            self._send_on(link, hello)

    # -- the link table ---------------------------------------------------------------
    def _add(self, link: _Link) -> None:
        self._links[link.fd] = link
        self._relinked()
        self._epoll.register(link.fd, select.EPOLLIN | select.EPOLLRDHUP)

    def _relinked(self) -> None:
        """After the table changed (under the lock): the tuple each send walks, rebuilt
        here rather than copied per frame (an allocation on a 1 kHz path)."""
        self._peers = tuple(link for link in self._links.values() if not link.own)

    def _accept(self) -> None:
        with self._lock:
            self._accept_locked()

    def _accept_locked(self) -> None:
        while True:
            try:
                sock, _ = self._listener.accept()
            except OSError:     # EAGAIN: none pending; ECONNABORTED: gone already
                return
            try:
                foreign = _peer(sock)[1] != self._dir.uid
            except OSError:
                foreign = True
            if foreign or len(self._links) >= MAX_PEERS:
                sock.close()
                self.peers_refused += 1
                continue
            self._add(_Link(sock))

    def _lost(self, link: _Link) -> None:
        with self._lock:
            if self._links.pop(link.fd, None) is None:
                return                                      # the other thread was first
            self._relinked()
            try:
                self._epoll.unregister(link.fd)
            except (OSError, ValueError):                   # closed by shutdown() meanwhile
                pass
            if link.first:      # never read: its hello may still be queued; it names the file
                try:
                    buf = link.sock.recv(RECORD_SIZE + 1, socket.MSG_DONTWAIT)
                    kind, value = parse_record(buf)
                    if kind == HELLO:
                        link.name = f"{value[0]}-{value[1]}.sock"
                except OSError:
                    pass
            link.sock.close()
        if link.name and self._dir.lock(0):                 # killed? remove its file
            try:
                self._dir.clean(link.name)
            finally:
                self._dir.unlock()

    def _send_on(self, link: _Link, record: bytes) -> None:
        try:
            link.sock.send(record, _SEND)
        except BlockingIOError:
            self.tx_dropped += 1
        except OSError:         # EPIPE, ECONNRESET, EBADF (closed by the other thread)
            self._lost(link)

    # -- python-can API ---------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Queue ``msg`` at every peer without waiting (``timeout`` is never needed)."""
        if self._closed:
            raise can.CanOperationError(f"{self._where}: the bus is shut down")
        self._send_record(encode_frame(msg))

    def send_data(self, frame_id: int, data: bytes) -> None:
        """``send`` of a classic 11-bit data frame given as its ID and payload, without a
        ``can.Message`` (a node's hot path: ``drivers.transports.bus.send_frame`` uses it)."""
        if self._closed:
            raise can.CanOperationError(f"{self._where}: the bus is shut down")
        self._send_record(encode_data(frame_id, data))

    def _send_record(self, record: bytes) -> None:
        with self._lock:    # a peer joined: link it before this frame goes out; the lock
            if self._lpoll.poll(0):     # also waits for an accept under way in a reader
                self._accept_locked()
        for link in self._peers:
            self._send_on(link, record)
        if self._own_tx is not None:
            try:
                self._own_tx.send(record, _SEND)
            except BlockingIOError:
                self.tx_dropped += 1

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        end = None if timeout is None else time.monotonic() + timeout
        wait = -1.0 if timeout is None else max(0.0, timeout)
        again = 2 * MAX_PEERS + 2      # passes past the timeout: an accept, a hello per peer
        while True:
            if self._closed:    # (also: shut down by another thread while this one waited)
                raise can.CanOperationError(f"{self._where}: the bus is shut down")
            try:     # in slices: closing an epoll does not wake a thread waiting on it
                events = self._wait(SLICE_S if wait < 0 else min(wait, SLICE_S))
            except (OSError, ValueError) as err:    # closed by shutdown() in another thread
                if self._closed:                    # (select woke, then the epoll was gone)
                    raise can.CanOperationError(f"{self._where}: the bus is shut down") from err
                raise can.CanOperationError(f"{self._where}: receive failed: {err}") from err
            for fd, _ in events:
                if fd == self._lfd:
                    self._accept()
                    continue
                link = self._links.get(fd)
                msg = None if link is None else self._read(link)
                if msg is not None:
                    return msg, False
            if end is not None:
                wait = end - time.monotonic()
                if wait <= 0:
                    if not events or again == 0:
                        return None, False
                    # this pass only accepted a link or read a record that is not a frame
                    # (a hello, garbage): a frame may be queued behind it, or on the link
                    # just accepted, and a recv(0) must not miss it (the controller's
                    # first drain did, and answered a report 10 ms old).  Look again, a
                    # bounded number of times (a peer sending only garbage must not hold
                    # a recv past its timeout for long).
                    again -= 1
                    wait = 0.0

    def _wait(self, timeout_s: float) -> list:
        """Events within ``timeout_s``, to the microsecond: ``epoll.poll`` rounds its
        timeout up to whole milliseconds (epoll_wait's unit), which made a 0.1 ms wait
        1 ms and put a 1 kHz loop a tick late; ``select`` on the epoll's own descriptor
        (readable when an event is pending) waits in microseconds."""
        fd = self._epoll.fileno()
        if timeout_s > 0 and fd < 1024:            # select's FD_SETSIZE
            ready, _, _ = select.select([fd], [], [], timeout_s)
            return self._epoll.poll(0, 16) if ready else []
        return self._epoll.poll(timeout_s, 16)

    def _read(self, link: _Link) -> can.Message | None:
        try:
            buf = link.sock.recv(RECORD_SIZE + 1, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return None
        except OSError:
            self._lost(link)
            return None
        if not buf:       # EOF, or an empty record: only a hang-up tells them apart
            hup = select.poll()
            hup.register(link.fd, select.POLLRDHUP)
            if hup.poll(0):
                self._lost(link)
                return None
        kind, value = parse_record(buf)
        first, link.first = link.first, False
        if kind == FRAME:
            ts = time.time()
            if ts < self._last_ts:      # the wall clock stepped back: keep the order
                ts = self._last_ts
            self._last_ts = ts
            ident, ext, data = value
            return can.Message(timestamp=ts, arbitration_id=ident, is_extended_id=ext,
                               dlc=len(data), data=data, channel=self.channel,
                               is_rx=not link.own, check=False)
        if kind == HELLO and first and not link.own:
            link.name = f"{value[0]}-{value[1]}.sock"
            return None
        reason = value if kind == BAD else "hello"
        self.rx_errors[reason] = self.rx_errors.get(reason, 0) + 1
        return None

    # -- state ------------------------------------------------------------------------
    @property
    def rx_malformed(self) -> int:
        """Records dropped as malformed, all reasons together."""
        return sum(self.rx_errors.values())

    @property
    def peers(self) -> int:
        """Live peers this bus currently sends to."""
        return sum(1 for link in self._links.values() if not link.own)

    @property
    def socket_path(self) -> str | None:
        """This bus's socket file (for diagnostics; the bus itself never uses the path)."""
        return None if self._name is None else f"{self._dir.path}/{self._name}"

    @property
    def stale_removed(self) -> int:
        return 0 if self._dir is None else self._dir.stale_removed

    def stats(self) -> dict[str, Any]:
        return {"peers": self.peers, "rx_malformed": self.rx_malformed,
                "rx_errors": dict(self.rx_errors), "tx_dropped": self.tx_dropped,
                "peers_refused": self.peers_refused, "peers_unreachable":
                self.peers_unreachable, "stale_removed": self.stale_removed}

    def fileno(self) -> int:
        return -1 if self._closed else self._epoll.fileno()

    def queued(self) -> bool:
        """Is anything readable now?  One poll(0) of the epoll descriptor: frames live
        only in the kernel's queues, never buffered in this process, so a loop that asks
        each tick (where nothing is queued almost always) saves a recv(0) through
        python-can.  Readable is a superset (a peer joining, a hello): the recv that
        follows sorts those out.  A closed bus answers True, so that recv says so."""
        return self._closed or bool(self._qpoll.poll(0))

    def flush_tx_buffer(self) -> None:
        pass  # frames already sent sit in the receivers' queues: not ours to discard

    def shutdown(self) -> None:
        if self._closed:
            return
        self._closed = True
        super().shutdown()
        self._release()

    def _release(self) -> None:
        """Unlink our file (rmdir the channel if we were last), close everything."""
        if self._dir is not None and self._name is not None:
            self._dir.leave(self._name, last=not self.peers)
        self._name = None
        with self._lock:
            for link in self._links.values():
                link.sock.close()
            self._links.clear()
            self._relinked()
        for sock in (self._listener, self._own_tx):
            if sock is not None:
                sock.close()
        self._epoll.close()
        if self._dir is not None:
            self._dir.close()

    @staticmethod
    def _detect_available_configs() -> list[dict[str, Any]]:
        return [{"interface": "sma_local", "channel": c} for c in list_channels()]
