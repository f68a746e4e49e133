"""End-to-end protection: AUTOSAR E2E profile 2 (P02) layout, CRC and alive counter.

Every message of the rig protocol carries, in the manner of AUTOSAR E2E profile 2:

* byte 0: ``crc``, CRC-8H2F (poly 0x2F, init 0xFF, xor-out 0xFF, not reflected; check
  value 0xDF for ``b"123456789"``) over bytes 1..len-1 followed by the message's 8-bit
  DataID (``E2EDataID`` in the DBC).  The same value for all 16 counter values, i.e. a
  P02 DataIDList with 16 equal entries.  ``cantools.autosar.end_to_end.compute_profile2_crc``
  computes the same CRC; the tests check it.
* byte 1, bits 0..3: ``counter``, +1 per frame, 15 wraps to 0.

The receiver accepts a frame only if length, CRC, counter and every value's physical range
are right.  Counter rule: ``delta = (counter - last) mod 16``; 0 is a repeat; ``delta - 1``
lost frames are tolerated up to ``counter_tolerance`` (AUTOSAR's MaxDeltaCounter is
``counter_tolerance + 1``).  A frame beyond the tolerance is rejected and the receiver
re-synchronises on it, so the next in-sequence frame is accepted again.  The first frame
after construction or :meth:`E2EReceiver.reset` sets the reference.  A 4-bit counter
cannot see the loss of 16 frames: freshness (timeouts) is the caller's watchdog's job.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Iterable

from drivers.errors import CounterError, CrcError, RangeError

CRC8H2F_POLY = 0x2F
COUNTER_MODULO = 16
DEFAULT_COUNTER_TOLERANCE = 1


def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_T = _crc8_table(CRC8H2F_POLY)
_BYTE = tuple(bytes((i,)) for i in range(256))


def crc8h2f(data: bytes | bytearray | memoryview) -> int:
    """CRC-8H2F as AUTOSAR ``Crc_CalculateCRC8H2F`` (first call): init 0xFF, xor-out 0xFF."""
    crc = 0xFF
    for b in data:
        crc = _T[crc ^ b]
    return crc ^ 0xFF


def p02_crc(payload: bytes | bytearray, data_id: int) -> int:
    """The P02 CRC of a payload: over ``payload[1:]``, then the DataID byte."""
    crc = 0xFF
    for b in payload[1:]:
        crc = _T[crc ^ b]
    return _T[crc ^ data_id] ^ 0xFF


@dataclass(frozen=True)
class E2ESpec:
    """How one message is protected; filled from the DBC by the protocol loader."""

    data_id: int
    profile: str = "P02"


@dataclass(slots=True)
class RxCounts:
    """Receive-side outcomes; every rejected frame increments exactly one error field."""

    ok: int = 0
    lost: int = 0          # frames missing inside the counter tolerance (not an error)
    wrong_length: int = 0
    crc: int = 0
    repeated: int = 0
    skipped: int = 0
    range: int = 0
    unknown_id: int = 0
    ignored: int = 0       # known frames a dispatcher was told not to accept

    @property
    def rejected(self) -> int:
        return (self.wrong_length + self.crc + self.repeated + self.skipped + self.range
                + self.unknown_id)

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def total(cls, parts: Iterable["RxCounts"]) -> "RxCounts":
        out = cls()
        for p in parts:
            for f in fields(cls):
                setattr(out, f.name, getattr(out, f.name) + getattr(p, f.name))
        return out


def _spec(codec: Any) -> E2ESpec:
    spec = getattr(codec, "e2e", None)
    if spec is None:
        raise ValueError(f"{codec.name} is not E2E protected (no E2EProfile in the DBC)")
    return spec


class E2ESender:
    """Fills counter and CRC: ``encode(payload_tuple)`` or ``encode(**payload_values)``.

    The payload is every signal except ``crc`` and ``counter``, in DBC order
    (``payload_signals``).  The counter advances only when a frame was produced.
    """

    __slots__ = ("codec", "data_id", "counter", "payload_signals", "_encode")

    def __init__(self, codec: Any, start_counter: int = 0):
        self.codec = codec
        self.data_id = _spec(codec).data_id
        self.counter = start_counter % COUNTER_MODULO
        self.payload_signals: tuple[str, ...] = codec.signals[2:]
        self._encode = codec._encode

    def encode(self, values: tuple | None = None, /, **named: float) -> bytes:
        if values is None:
            values = self.codec.values_from_names(named, skip=("crc", "counter"))[2:]
        elif named:
            raise TypeError(f"{self.codec.name}: give a tuple or keywords, not both")
        elif len(values) != len(self.payload_signals):
            raise ValueError(f"{self.codec.name}: {len(values)} values, expected "
                             f"{len(self.payload_signals)}: {', '.join(self.payload_signals)}")
        c = self.counter
        tail = self._encode((0, c, *values))[1:]  # bytes 1.. do not depend on the CRC
        crc = 0xFF
        for b in tail:
            crc = _T[crc ^ b]
        self.counter = (c + 1) & 0xF
        return _BYTE[_T[crc ^ self.data_id] ^ 0xFF] + tail


class E2EReceiver:
    """``check(data) -> Values``: length, CRC, counter, range; typed error and a count."""

    __slots__ = ("codec", "data_id", "counter_tolerance", "last_counter", "counts",
                 "_decode", "_len")

    def __init__(self, codec: Any, counter_tolerance: int = DEFAULT_COUNTER_TOLERANCE):
        if not 0 <= counter_tolerance <= COUNTER_MODULO - 2:
            raise ValueError(f"counter_tolerance {counter_tolerance}: allowed 0..14 lost frames")
        self.codec = codec
        self.data_id = _spec(codec).data_id
        self.counter_tolerance = counter_tolerance
        self.last_counter: int | None = None
        self.counts = RxCounts()
        self._decode = codec.decode_checked
        self._len = codec.length

    def reset(self) -> None:
        """Forget the counter history (after a timeout, on re-arm): next frame is first."""
        self.last_counter = None

    def check(self, data: bytes | bytearray) -> Any:
        counts = self.counts
        if len(data) != self._len:
            counts.wrong_length += 1
            raise self.codec.length_error(len(data))
        crc = 0xFF
        for b in data[1:]:
            crc = _T[crc ^ b]
        crc = _T[crc ^ self.data_id] ^ 0xFF
        if crc != data[0]:
            counts.crc += 1
            raise CrcError(f"{self.codec.name}: CRC 0x{data[0]:02x}, expected 0x{crc:02x} "
                           f"(CRC-8H2F over bytes 1..{self._len - 1} + DataID 0x{self.data_id:02x})")
        counter = data[1] & 0xF
        last = self.last_counter
        if last is not None and counter != (last + 1) & 0xF:
            delta = (counter - last) & 0xF
            if delta == 0:
                counts.repeated += 1
                raise CounterError(f"{self.codec.name}: counter {counter} repeated")
            self.last_counter = counter  # re-synchronise either way
            if delta - 1 > self.counter_tolerance:
                counts.skipped += 1
                raise CounterError(f"{self.codec.name}: counter {last} -> {counter}: "
                                   f"{delta - 1} frames lost, tolerance {self.counter_tolerance}")
            counts.lost += delta - 1
        self.last_counter = counter
        try:
            values = self._decode(data)
        except RangeError:
            counts.range += 1
            raise
        counts.ok += 1
        return values
