"""Serial framing: COBS, CRC-16, frame layout, and a deframer that resynchronises."""
from __future__ import annotations

import crccheck
import pytest
from hypothesis import given, settings, strategies as st

from helpers import fuzz
from drivers.transports.cobs import (MAX_ENCODED, Deframer, cobs_decode, cobs_encode, crc16,
                          decode_packet, encode_frame)
from drivers.errors import FramingError

# The examples of the COBS Wikipedia article (which follows Cheshire & Baker 1999).
VECTORS = [
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
    (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255))),
    (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
    (bytes(range(2, 256)) + b"\x00", b"\xff" + bytes(range(2, 256)) + b"\x01\x01"),
    (bytes(range(3, 256)) + b"\x00\x01", b"\xfe" + bytes(range(3, 256)) + b"\x02\x01"),
]

frame_st = st.tuples(st.integers(0, 0x7FF), st.binary(max_size=8))


@pytest.mark.parametrize("raw, encoded", VECTORS)
def test_cobs_reference_vectors(raw, encoded):
    assert cobs_encode(raw) == encoded
    assert cobs_decode(encoded) == raw


@given(st.binary(max_size=600))
def test_cobs_round_trip_and_no_zero_bytes(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


def test_crc16_is_ibm_3740_alias_ccitt_false():
    assert crc16(b"123456789") == 0x29B1
    for data in (b"", b"\x00", bytes(range(13))):
        assert crc16(data) == crccheck.crc.Crc16CcittFalse().calc(data)


def test_frame_layout_is_as_documented():
    wire = encode_frame(0x110, bytes([1, 2, 3]))
    raw = cobs_decode(wire[:-1])
    crc = crc16(b"\x10\x01\x03\x01\x02\x03")
    assert raw == b"\x10\x01\x03\x01\x02\x03" + bytes((crc & 0xFF, crc >> 8))
    assert wire[-1] == 0 and 0 not in wire[:-1]
    assert len(encode_frame(0x7FF, bytes([0xFF] * 8))) == MAX_ENCODED + 1 == 15


@given(frame_st)
def test_frame_round_trip(frame):
    wire = encode_frame(*frame)
    assert decode_packet(wire[:-1]) == frame


def test_encode_frame_rejects_what_classic_can_cannot_carry():
    with pytest.raises(ValueError, match="11-bit IDs"):
        encode_frame(0x800, b"")
    with pytest.raises(ValueError, match="at most 8"):
        encode_frame(1, bytes(9))


@pytest.mark.parametrize("packet, problem", [
    (b"\x05\x01\x02", "runs past the packet end"),
    (b"\x02\x01", "frame of 1 bytes, at least 5"),
    (cobs_encode(b"\x01\x00\x09" + bytes(4)), "length byte 9 .*allowed 0..8"),
    (cobs_encode(b"\x01\x00\x02\x00\x00\x00"), "length byte 2 does not match"),
    (encode_frame(1, b"ab")[:-2] + b"\x01", "CRC-16"),
    (b"\x01" * (MAX_ENCODED + 1), f"at most {MAX_ENCODED}"),
])
def test_bad_packets_name_the_problem(packet, problem):
    with pytest.raises(FramingError, match=problem):
        decode_packet(packet)


def test_reserved_id_bits_are_refused():
    raw = b"\x01\x08\x00"  # ID field 0x0801: bit 11 set
    crc = crc16(raw)
    with pytest.raises(FramingError, match="bits 11..15 must be 0"):
        decode_packet(cobs_encode(raw + bytes((crc & 0xFF, crc >> 8))))


def _expected(pieces: list[tuple[bytes, bool, tuple | None]]) -> tuple[bytes, list]:
    """Stream and the frames a correct deframer yields: a frame survives iff it is intact
    and starts the stream or follows a 0x00 (anything else merges it with garbage)."""
    stream, out = b"", []
    for garbage, sync, frame in pieces:
        stream += garbage + (b"\x00" if sync else b"")
        if frame is not None:
            if not stream or stream.endswith(b"\x00"):
                out.append(frame)
            stream += encode_frame(*frame)
    return stream, out


piece_st = st.tuples(st.binary(max_size=40) | st.just(b""), st.booleans(), frame_st | st.none())


@settings(max_examples=300, deadline=None)
@given(pieces=st.lists(piece_st, max_size=12), cuts=st.lists(st.integers(0, 600), max_size=8))
def test_deframer_skips_garbage_and_resynchronises(pieces, cuts):
    stream, expected = _expected(pieces)
    bounds = sorted({0, len(stream), *(c % (len(stream) + 1) for c in cuts)})
    chunks = [stream[a:b] for a, b in zip(bounds, bounds[1:])]
    assert fuzz.check_stream(chunks) == expected


@settings(max_examples=300, deadline=None)
@given(frames=st.lists(frame_st, min_size=1, max_size=8), data=st.data())
def test_deframer_drops_corrupted_frames_and_keeps_the_rest(frames, data):
    wires = [bytearray(encode_frame(*f)) for f in frames]
    k = data.draw(st.integers(0, len(wires) - 1))
    pos = data.draw(st.integers(0, len(wires[k]) - 1))
    new = data.draw(st.integers(0, 255).filter(lambda b: b != wires[k][pos]))
    wires[k][pos] = new
    got = fuzz.check_stream([b"".join(wires)])
    # Frame k is lost; if its delimiter was hit, k+1 merged with it and is lost too.
    lost = {k, k + 1} if pos == len(wires[k]) - 1 else {k}
    assert got == [f for i, f in enumerate(frames) if i not in lost]


@settings(max_examples=500, deadline=None)
@given(chunks=st.lists(st.binary(max_size=64), max_size=10))
def test_fuzz_random_streams_raise_nothing_and_yield_only_sent_frames(chunks):
    fuzz.check_stream(chunks)


def test_fuzz_stream_oracle_can_fail(monkeypatch):
    class Inventive(Deframer):  # yields a frame nobody sent
        def next_frame(self):
            if not self._buf:
                return None
            self._buf.clear()
            return (1, b"x")
    monkeypatch.setattr(fuzz, "Deframer", Inventive)
    with pytest.raises(AssertionError, match="never sent"):
        fuzz.check_stream([b"garbage"])


def test_overlong_garbage_is_dropped_once_and_counted():
    d = Deframer()
    d.feed(b"\x55" * 100)
    with pytest.raises(FramingError, match="100 bytes without a 0x00 delimiter"):
        d.next_frame()
    d.feed(b"\x55" * 50)           # still the same run: no second error
    assert d.next_frame() is None
    d.feed(b"\x00" + encode_frame(5, b"ok"))
    assert d.next_frame() == (5, b"ok")
    assert d.counts.as_dict() == {"frames": 1, "bad_frames": 0, "overlong": 1,
                                  "dropped_bytes": 150}


def test_empty_packets_are_not_errors():
    d = Deframer()
    d.feed(b"\x00\x00\x00" + encode_frame(3, b"") + b"\x00")
    assert d.next_frame() == (3, b"") and d.next_frame() is None
    assert d.counts.bad_frames == 0
