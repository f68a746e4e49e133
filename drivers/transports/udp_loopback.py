"""``sma_udp_loopback``: python-can's ``udp_multicast`` datagrams, kept on this host.

Kept for the latency comparison with :mod:`drivers.transports.local_bus` and for anyone who wants
the multicast wire (``can.Bus(interface="sma_udp_loopback", channel="239.74.163.2",
port=43113)``).  What python-can 4.6.1's ``udp_multicast`` does (its
``GeneralPurposeUdpMulticastBus._create_socket``) and what this bus does instead:

===============================  ===========================  ==============================
                                 udp_multicast                this bus
===============================  ===========================  ==============================
TTL                              ``hop_limit`` = 1: LAN       0: the kernel never transmits
                                                              it (``ip_mc_output``); only the
                                                              local loop-back copy exists
outgoing interface               default route (eth0)         ``IP_MULTICAST_IF`` 127.0.0.1
group membership                 ``INADDR_ANY`` (eth0): the   on lo only, and
                                 LAN's frames come in too     ``IP_MULTICAST_ALL`` = 0: what
                                                              arrives on other interfaces is
                                                              not delivered to this socket
bound to                         ``0.0.0.0:port``: unicast    ``group:port``: unicast junk to
                                 junk to 127.0.0.1:port is    127.0.0.1:port never reaches it
                                 received
malformed datagram               ``CanOperationError``:       counted in ``rx_errors``,
                                 ``recv`` raises, the         dropped
                                 program dies
own frames                       received (multicast loop)    not received (a separate send
                                                              socket; its source port tells
                                                              them apart), unless
                                                              ``receive_own_messages``
full socket buffer on send       blocks up to ``timeout``     dropped, ``tx_dropped``
===============================  ===========================  ==============================

Measured (docs/bus.md, in a network namespace whose default route is a veth "LAN"): 4 s
of 1 kHz frames moved the LAN interface's tx_packets by 4000+ with ``udp_multicast`` and by
0 with this bus.  The IGMP membership report is also sent on lo, not on the LAN.

**Not private.**  Any local user, any uid, can join the group on lo, read every frame and
send frames that every member accepts; E2E does not stop a forger (docs/safety.md).  For
isolation between users and benches use ``sma_local``.  Two benches on the same group and
port still cross-talk: give each its own port.  Not interoperable both ways with a stock
``udp_multicast`` bus on the same group (that one joins on eth0): use one kind per bench.
Receive buffer: the kernel default ``SO_RCVBUF`` (212992 B, ~256 frames measured); the
kernel drops the excess, nothing grows.  IPv4 groups only.
"""
from __future__ import annotations

import ipaddress
import select
import socket
import time
from typing import Any

import can
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

LOOPBACK = "127.0.0.1"
IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)  # Linux <linux/in.h>
MAX_DATAGRAM = 4096        # udp_multicast's receive size: a longer datagram is malformed


def _check(channel: Any, port: Any) -> tuple[str, int]:
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise can.CanInitializationError(f"sma_udp_loopback: port {port!r}: allowed "
                                         "1..65535")
    try:
        group = ipaddress.IPv4Address(channel)
    except (ipaddress.AddressValueError, ValueError, TypeError) as err:
        raise can.CanInitializationError(f"sma_udp_loopback: channel {channel!r}: give an "
                                         "IPv4 multicast group (224.0.0.0/4)") from err
    if not group.is_multicast:
        raise can.CanInitializationError(f"sma_udp_loopback: channel {channel!r} is not "
                                         "an IPv4 multicast group (224.0.0.0/4)")
    return str(group), port


class UdpLoopbackBus(can.BusABC):
    """udp_multicast's msgpack datagrams on one host's loopback, malformed input counted."""

    def __init__(self, channel: str = "239.74.163.2", port: int = 43113,
                 receive_own_messages: bool = False, fd: bool = True,
                 can_filters: Any = None, **kwargs: Any):
        self.group, self.port = _check(channel, port)
        self.fd_allowed = bool(fd)
        self.receive_own = bool(receive_own_messages)
        self.rx_errors: dict[str, int] = {}
        self.tx_dropped = 0
        self._last_ts = 0.0
        self._rx = self._tx = None
        try:
            self._rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            self._rx.setsockopt(socket.IPPROTO_IP, IP_MULTICAST_ALL, 0)
            self._rx.bind((self.group, self.port))
            self._rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                                socket.inet_aton(self.group) + socket.inet_aton(LOOPBACK))
            self._rx.setblocking(False)
            self._tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
            self._tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                                socket.inet_aton(LOOPBACK))
            self._tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            self._tx.bind((LOOPBACK, 0))
            self._own = self._tx.getsockname()
        except OSError as err:
            self._close()
            raise can.CanInitializationError(f"sma_udp_loopback: cannot open "
                                             f"{self.group}:{self.port}: {err}") from err
        self.channel_info = f"sma_udp_loopback {self.group}:{self.port} on lo, TTL 0"
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        super().__init__(channel, can_filters=can_filters, **kwargs)

    def _count(self, reason: str) -> None:
        self.rx_errors[reason] = self.rx_errors.get(reason, 0) + 1

    @property
    def rx_malformed(self) -> int:
        return sum(self.rx_errors.values())

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._tx is None:
            raise can.CanOperationError(f"{self.channel_info}: the bus is shut down")
        if msg.is_fd and not self.fd_allowed:
            raise can.CanOperationError("cannot send an FD frame on a bus with fd=False")
        try:
            self._tx.sendto(pack_message(msg), socket.MSG_DONTWAIT, (self.group, self.port))
        except BlockingIOError:
            self.tx_dropped += 1
        except OSError as err:
            if err.errno == 105:                     # ENOBUFS: the same, on some paths
                self.tx_dropped += 1
                return
            raise can.CanOperationError(f"{self.channel_info}: send failed: {err}") from err

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._rx is None:
            raise can.CanOperationError(f"{self.channel_info}: the bus is shut down")
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            wait = None if end is None else max(0.0, end - time.monotonic())
            try:
                ready, _, _ = select.select([self._rx], [], [], wait)
                if not ready:
                    return None, False
                data, source = self._rx.recvfrom(MAX_DATAGRAM + 1)
            except BlockingIOError:
                continue
            except (OSError, ValueError) as err:    # closed by shutdown() in another thread
                raise can.CanOperationError(f"{self.channel_info}: receive failed: "
                                            f"{err}") from err
            msg = self._decode(data, source)
            if msg is not None:
                return msg, False

    def _decode(self, data: bytes, source: Any) -> can.Message | None:
        own = source == self._own
        if own and not self.receive_own:
            return None
        if len(data) > MAX_DATAGRAM:
            self._count("size")
            return None
        ts = max(time.time(), self._last_ts)
        try:
            msg = unpack_message(data, replace={"timestamp": ts}, check=True)
        except Exception:           # msgpack's, TypeError, ValueError: all one verdict
            self._count("unpack")
            return None
        if msg.is_fd and not self.fd_allowed:
            self._count("fd")
            return None
        self._last_ts = ts
        msg.is_rx = not own
        return msg

    def fileno(self) -> int:
        return -1 if self._rx is None else self._rx.fileno()

    def _close(self) -> None:
        for sock in (self._rx, self._tx):
            if sock is not None:
                sock.close()
        self._rx = self._tx = None

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        self._close()
