"""The wire format of ``sma_local`` (:mod:`drivers.transports.local_bus`): one record per message.

Each record is one ``SOCK_SEQPACKET`` packet of exactly 16 bytes, little-endian::

    offset  size  field
    0       u8    magic 0x5A
    1       u8    version << 4 | kind     version 1; kind 0 = frame, 1 = hello
    2       u8    flags                   frame: 0x01 = 29-bit ID; no other bit is defined
    3       u8    dlc                     0..8
    4       u32   CAN ID                  <= 0x7FF, or <= 0x1FFFFFFF with flag 0x01
    8       8 B   data                    dlc bytes, the rest zero

A *hello* is the first record a joining bus sends on each new connection: flags and dlc
0, the ID field holds its pid (> 0) and data[0:4] the ``n`` of its socket file
``<pid>-<n>.sock`` (data[4:8] zero), so the member knows which file to check when the
connection dies.  A hello anywhere else is malformed.

One fixed size, one encoding per frame (padding must be zero): a receiver accepts a
record only if it is exactly what :func:`encode_frame` produces for some frame, and
anything else is a counted reason, never an exception.
"""
from __future__ import annotations

import struct
from typing import Any

import can

MAGIC, VERSION = 0x5A, 1
KIND_FRAME, KIND_HELLO = 0, 1
FLAG_EXTENDED = 0x01
RECORD = struct.Struct("<BBBBI8s")
RECORD_SIZE = RECORD.size  # 16
FRAME, HELLO, BAD = range(3)
_ZEROS = tuple(bytes(n) for n in range(9))


def encode_frame(msg: can.Message) -> bytes:
    """The 16-byte record of a classic data frame; ``ValueError`` for anything else."""
    if msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
        raise ValueError("sma_local carries classic CAN data frames only (11- or 29-bit "
                         "IDs, 0..8 bytes): remote, error and FD frames are not carried")
    data = msg.data[:msg.dlc] if msg.dlc < len(msg.data) else msg.data
    limit = 0x1FFFFFFF if msg.is_extended_id else 0x7FF
    if len(data) > 8 or not 0 <= msg.arbitration_id <= limit:
        raise ValueError(f"sma_local: ID 0x{msg.arbitration_id:x} with {len(data)} bytes: "
                         f"allowed IDs 0..0x{limit:x} and 0..8 data bytes")
    return RECORD.pack(MAGIC, VERSION << 4 | KIND_FRAME,
                       FLAG_EXTENDED if msg.is_extended_id else 0, len(data),
                       msg.arbitration_id, bytes(data))


def encode_data(frame_id: int, data: bytes) -> bytes:
    """The record of a classic 11-bit data frame from its ID and payload (no Message):
    the same bytes :func:`encode_frame` makes of it."""
    if len(data) > 8 or not 0 <= frame_id <= 0x7FF:
        raise ValueError(f"sma_local: ID 0x{frame_id:x} with {len(data)} bytes: allowed "
                         "11-bit IDs 0..0x7ff and 0..8 data bytes")
    return RECORD.pack(MAGIC, VERSION << 4 | KIND_FRAME, 0, len(data), frame_id, bytes(data))


def parse_record(buf: bytes) -> tuple[int, Any]:
    """``(FRAME, (id, extended, data))``, ``(HELLO, (pid, n))`` or ``(BAD, reason)``."""
    if len(buf) != RECORD_SIZE:
        return BAD, "size"
    magic, vk, flags, dlc, ident, data = RECORD.unpack(buf)
    if magic != MAGIC:
        return BAD, "magic"
    if vk >> 4 != VERSION:
        return BAD, "version"
    kind = vk & 0x0F
    if kind == KIND_FRAME:
        if flags & ~FLAG_EXTENDED:
            return BAD, "flags"
        if dlc > 8:
            return BAD, "dlc"
        if ident > (0x1FFFFFFF if flags else 0x7FF):
            return BAD, "id"
        if data[dlc:] != _ZEROS[8 - dlc]:
            return BAD, "padding"
        return FRAME, (ident, bool(flags), data[:dlc])
    if kind == KIND_HELLO:
        if flags or dlc or not ident or data[4:] != _ZEROS[4]:
            return BAD, "hello"
        return HELLO, (ident, int.from_bytes(data[:4], "little"))
    return BAD, "kind"
