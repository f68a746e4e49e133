"""Serial wire format: CAN frames as COBS packets with a CRC-16, delimited by 0x00.

One frame on the wire (docs/protocol.md, "Serial wire format")::

    COBS( id_lo id_hi | len | data[len] | crc_lo crc_hi )  0x00

* ``id``: u16 little-endian, the 11-bit CAN ID; bits 11..15 must be 0.
* ``len``: 0..8 data bytes.
* ``crc``: CRC-16/IBM-3740 (a.k.a. CRC-16/CCITT-FALSE): poly 0x1021, init 0xFFFF,
  not reflected, xor-out 0x0000, check value 0x29B1; over id, len and data; u16 LE.
* COBS (Cheshire & Baker 1999) removes every 0x00 from the packet, so 0x00 only ever
  delimits frames: a receiver that starts mid-stream, or sees garbage, drops bytes up to
  the next 0x00 and is back in sync.  Empty packets (0x00 0x00) are ignored, so a sender
  may emit a 0x00 at any time to flush a partial frame at the receiver.

A frame is at most 13 bytes before COBS, 14 after, 15 with its delimiter.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from drivers.errors import FramingError

MAX_DATA = 8
MAX_RAW = 2 + 1 + MAX_DATA + 2
MAX_ENCODED = MAX_RAW + 1  # COBS adds one byte per 254; our packets are shorter
CRC16_POLY, CRC16_INIT = 0x1021, 0xFFFF


def _crc16_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ CRC16_POLY) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return tuple(table)


_T16 = _crc16_table()


def crc16(data: bytes | bytearray) -> int:
    """CRC-16/IBM-3740: poly 0x1021, init 0xFFFF, no reflection, no final xor."""
    crc = CRC16_INIT
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _T16[(crc >> 8) ^ b]
    return crc


def cobs_encode(data: bytes | bytearray) -> bytes:
    """Canonical COBS: the result contains no 0x00 (the delimiter is not appended)."""
    out = bytearray()
    blocks = bytes(data).split(b"\x00")
    for k, block in enumerate(blocks):
        last = k == len(blocks) - 1
        while len(block) >= 254:
            out.append(0xFF)
            out += block[:254]
            block = block[254:]
            if not block and last:
                return bytes(out)  # an 0xFF block at the very end implies no zero
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def cobs_decode(data: bytes | bytearray) -> bytes:
    """Inverse of :func:`cobs_encode`; :class:`FramingError` if it is not valid COBS."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FramingError(f"COBS: 0x00 at offset {i} inside a packet")
        end = i + code
        if end > n:
            raise FramingError(f"COBS: code 0x{code:02x} at offset {i} runs past the "
                               f"packet end ({n} bytes)")
        out += data[i + 1:end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(frame_id: int, data: bytes | bytearray) -> bytes:
    """The wire bytes of one frame, delimiter included."""
    if not 0 <= frame_id <= 0x7FF:
        raise ValueError(f"CAN ID 0x{frame_id:x}: serial framing carries 11-bit IDs 0..0x7ff")
    if len(data) > MAX_DATA:
        raise ValueError(f"{len(data)} data bytes: classic CAN allows at most {MAX_DATA}")
    raw = bytes((frame_id & 0xFF, frame_id >> 8, len(data))) + bytes(data)
    crc = crc16(raw)
    return cobs_encode(raw + bytes((crc & 0xFF, crc >> 8))) + b"\x00"


def decode_packet(packet: bytes | bytearray) -> tuple[int, bytes]:
    """One COBS packet (no delimiter) to ``(frame_id, data)``; FramingError if invalid."""
    if len(packet) > MAX_ENCODED:
        raise FramingError(f"packet of {len(packet)} bytes, at most {MAX_ENCODED}")
    raw = cobs_decode(packet)
    if len(raw) < 5:
        raise FramingError(f"frame of {len(raw)} bytes, at least 5 (id, len, crc)")
    n = raw[2]
    if n > MAX_DATA or len(raw) != 5 + n:
        raise FramingError(f"length byte {n} does not match a frame of {len(raw)} bytes "
                           f"(allowed 0..{MAX_DATA} data bytes)")
    crc = crc16(raw[:-2])
    if crc != raw[-2] | raw[-1] << 8:
        raise FramingError(f"CRC-16 0x{raw[-2] | raw[-1] << 8:04x}, computed 0x{crc:04x}")
    if raw[1] & 0xF8:
        raise FramingError(f"ID field 0x{raw[0] | raw[1] << 8:04x}: bits 11..15 must be 0")
    return raw[0] | raw[1] << 8, raw[3:-2]


@dataclass(slots=True)
class DeframerCounts:
    frames: int = 0
    bad_frames: int = 0       # complete packets that failed COBS, length or CRC checks
    overlong: int = 0         # runs of more than MAX_ENCODED bytes without a delimiter
    dropped_bytes: int = 0    # bytes discarded by bad_frames and overlong

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class Deframer:
    """Byte stream in, frames out: ``feed(chunk)``, then ``next_frame()`` until ``None``.

    ``next_frame`` raises :class:`FramingError` for one bad packet (already dropped:
    the next call continues with the rest of the stream) and never anything else.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._skipping = False  # inside an overlong run: drop up to the next delimiter
        self.counts = DeframerCounts()

    def feed(self, chunk: bytes | bytearray) -> None:
        self._buf += chunk

    def next_frame(self) -> tuple[int, bytes] | None:
        buf = self._buf
        while True:
            end = buf.find(0)
            if end < 0:
                if len(buf) > MAX_ENCODED:
                    self.counts.dropped_bytes += len(buf)
                    n = len(buf)
                    del buf[:]
                    if not self._skipping:  # one error per run, however long it lasts
                        self._skipping = True
                        self.counts.overlong += 1
                        raise FramingError(f"{n} bytes without a 0x00 delimiter, dropped")
                return None
            packet = bytes(buf[:end])
            del buf[:end + 1]
            if self._skipping:  # tail of an overlong run, already reported
                self._skipping = False
                self.counts.dropped_bytes += len(packet)
                continue
            if not packet:
                continue
            try:
                frame = decode_packet(packet)
            except FramingError:
                self.counts.bad_frames += 1
                self.counts.dropped_bytes += len(packet)
                raise
            self.counts.frames += 1
            return frame
