"""What every node on the rig's bus shares: ``NodeBase``, with the receive prologue,
dispatch, sending and counters.

A node owns no bus.  The session that opened the bus owns it (``hil.runtime.session``):
its loop receives and hands each frame to ``handle``, and the node sends through the
``send`` port it was given, ``send(frame_id, data)`` raising ``TransportError``
(``drivers.transports.bus.frame_sender``: the backend's call, looked up once).  What a
loop needs of a node is declared where the loop is, one Protocol per loop
(``hil.runtime.loops``, ``hil.runtime.lockstep``).

Receiving, in ``NodeBase.handle``: a node's own frames coming back (udp_multicast echoes
a sender's frames) are dropped first; every other frame is counted and traced, checked
by the E2E dispatcher (length, CRC, counter, range) and handed to ``on_<Message>(values,
now_ns)``, where ``values`` is the decoded tuple in the DBC's signal order (each handler
unpacks it by name; the node checks at construction that the DBC's order is the one its
handlers unpack).  A frame outside the protocol is counted as unknown and dropped; a
rejected frame of the protocol's own IDs also counts as an E2E error (``on_rejected``).
A node never reads a clock: callers pass ``now_ns``.
"""
from __future__ import annotations

from typing import Callable

from drivers.errors import ProtocolError, TransportError, UnknownIdError

SEND_TIMEOUT_S = 0.005           # a node's port gives up on a full send queue after this
SendPort = Callable[[int, bytes], None]


class NodeBase:
    RECEIVES: dict[str, tuple[str, ...]] = {}   # message -> the signal order its handler unpacks
    SENDS: tuple[str, ...] = ()

    def __init__(self, protocol, send: SendPort, counter_tolerance: int, trace=None):
        self.trace = trace
        self._send_frame = send
        for name, order in self.RECEIVES.items():
            if protocol.codec(name).signals != order:
                raise ValueError(f"{type(self).__name__}.on_{name} unpacks {order}, but the DBC "
                                 f"orders {protocol.codec(name).signals}")
        self.rx = protocol.dispatcher(tuple(self.RECEIVES), counter_tolerance=counter_tolerance)
        self._on = {n: getattr(self, f"on_{n}") for n in self.RECEIVES}
        self.senders = {n: protocol.sender(n) for n in self.SENDS}    # their E2E counters
        self._tx = {n: (protocol.codec(n).frame_id, snd.encode) for n, snd in self.senders.items()}
        self.own_ids = frozenset(fid for fid, _ in self._tx.values())
        self.frames_sent = self.frames_received = self.frames_rejected = 0
        self.e2e_errors = 0            # rejected frames on the protocol's own IDs
        self.own_echoes = self.send_errors = 0

    def handle(self, msg, now_ns: int) -> None:
        """One received frame; never raises for a bad frame (it is counted)."""
        if msg.arbitration_id in self.own_ids and not msg.is_extended_id:
            self.own_echoes += 1       # udp_multicast hands a sender its own frames back
            return
        self.frames_received += 1
        if self.trace is not None:
            self.trace(msg)
        try:
            r = self.rx.dispatch(msg)
        except UnknownIdError:
            self.frames_rejected += 1  # another node's traffic on a shared bus: counted,
            return                     # but it is no evidence against our peer's frames
        except ProtocolError as err:
            self.frames_rejected += 1
            self.e2e_errors += 1
            self.on_rejected(msg, err)
            return
        if r is not None:
            self._on[r[0]](r[1], now_ns)

    def on_rejected(self, msg, err: ProtocolError) -> None:
        """A frame of the protocol that failed its checks (already counted)."""

    def send(self, name: str, values: tuple) -> bool:
        """Encode (counter and CRC filled in) and send; False if the wire failed (counted:
        the peer's timeouts are the backstop)."""
        fid, encode = self._tx[name]
        return self.transmit(fid, encode(values))

    def encode(self, name: str, values: tuple) -> tuple[int, bytes]:
        """``send``'s first half: the frame's ID and its bytes, counter and CRC filled in
        (the counter advances now); ``transmit`` sends them."""
        fid, encode = self._tx[name]
        return fid, encode(values)

    def transmit(self, fid: int, data: bytes) -> bool:
        """``send``'s second half: put encoded bytes on the bus."""
        try:
            self._send_frame(fid, data)
        except TransportError:
            self.send_errors += 1
            return False
        self.frames_sent += 1
        if self.trace is not None:
            self.trace.sent(fid, data)
        return True

    def frame_counts(self) -> dict:
        return {"frames_sent": self.frames_sent, "frames_received": self.frames_received,
                "frames_rejected": self.frames_rejected, "e2e_errors": self.e2e_errors,
                "send_errors": self.send_errors, "own_echoes": self.own_echoes,
                "rx_counts": self.rx.counts.as_dict()}
