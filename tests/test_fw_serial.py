"""Serial framing in C (rig_firmware/src/serial_frame.c) against sma_serial's
(drivers/transports/cobs.py), both ways: CRC-16, COBS, one frame's wire bytes, and a byte stream of
frames and garbage through each side's deframer (the same frames, the same counts)."""
from __future__ import annotations

import random

import pytest

from drivers.transports import cobs as py
from drivers.errors import FramingError
from tests.helpers import rig_c


@pytest.fixture(scope="module")
def kit(tmp_path_factory):
    return rig_c.build(tmp_path_factory)


def c_frame(ffi, fid: int, data: bytes):
    f = ffi.new("rig_frame_t *")
    f.id, f.len, f.extended = fid, len(data), False
    f.data[0:len(data)] = data
    return f


def test_crc16_has_the_published_check_value_and_equals_python(kit):
    _, lib = kit
    assert lib.serial_crc16(b"123456789", 9) == 0x29B1              # CRC-16/IBM-3740
    rng = random.Random(2)
    for _ in range(2000):
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 30)))
        assert lib.serial_crc16(data, len(data)) == py.crc16(data)


def _payloads(rng: random.Random):
    for n in list(range(0, 20)) + [253, 254, 255, 508, 509, 600]:
        yield bytes(n)                                   # all zeros
        yield bytes(rng.randint(1, 255) for _ in range(n))   # no zero
        for _ in range(20):
            yield bytes(rng.choice((0, rng.randint(1, 255))) for _ in range(n))


def test_cobs_equals_python_both_ways(kit):
    ffi, lib = kit
    rng = random.Random(3)
    out = ffi.new("uint8_t[1024]")
    for data in _payloads(rng):
        k = lib.cobs_encode(data, len(data), out)
        enc = bytes(out[0:k])
        assert enc == py.cobs_encode(data) and b"\0" not in enc
        assert lib.cobs_decode(enc, len(enc), out, 1024) == len(data)
        assert bytes(out[0:len(data)]) == data
    for _ in range(5000):                                # garbage: valid or not, the same
        junk = bytes(rng.choice((0, 1, 2, 3, 255, rng.randrange(256)))
                     for _ in range(rng.randint(0, 20)))
        n = lib.cobs_decode(junk, len(junk), out, 1024)
        try:
            want = py.cobs_decode(junk)
        except FramingError:
            assert n == -1, junk.hex()
            continue
        assert n == len(want) and bytes(out[0:n]) == want, junk.hex()


def test_a_frame_on_the_wire_equals_sma_serial(kit):
    ffi, lib = kit
    out = ffi.new("uint8_t[]", lib.SERIAL_MAX_WIRE)
    # the wire bytes of docs/protocol.md, "Serial wire format": an EncoderReport (counter 0,
    # seq 42, angle 0.1234567 rad, rate -3.5 rad/s), read from the doc itself
    import re
    doc = (rig_c.FW.parent / "docs" / "protocol.md").read_text()
    assert "`A3 00 2A 87 D6 12 51 FF`" in doc
    wire = re.search(r"the EncoderReport above on the wire:\s*`([0-9A-F ]+)`", doc).group(1)
    report = bytes.fromhex("A3002A87D61251FF")
    k = lib.serial_encode_frame(c_frame(ffi, 0x110, report), out)
    assert bytes(out[0:k]) == bytes.fromhex(wire)
    rng = random.Random(4)
    f = ffi.new("rig_frame_t *")
    for _ in range(5000):
        fid = rng.choice((0, 0x7FF, rng.randrange(0x800)))
        data = bytes(rng.choice((0, rng.randrange(256))) for _ in range(rng.randint(0, 8)))
        k = lib.serial_encode_frame(c_frame(ffi, fid, data), out)
        wire = bytes(out[0:k])
        assert wire == py.encode_frame(fid, data)
        assert lib.serial_decode_packet(wire[:-1], k - 1, f)
        assert (f.id, bytes(f.data[0:f.len])) == (fid, data) == py.decode_packet(wire[:-1])
    for bad in (c_frame(ffi, 0x800, b""), c_frame(ffi, 0x120, b"")):
        if bad.id == 0x120:
            bad.extended = True
        assert lib.serial_encode_frame(bad, out) == 0    # serial carries 11-bit IDs only


def _stream(rng: random.Random) -> bytes:
    parts = []
    for _ in range(400):
        r = rng.random()
        fid, data = rng.randrange(0x800), bytes(rng.randrange(256) for _ in range(rng.randint(0, 8)))
        wire = py.encode_frame(fid, data)
        if r < 0.6:
            parts.append(wire)
        elif r < 0.7:                                    # a corrupted byte
            i = rng.randrange(len(wire) - 1)
            parts.append(wire[:i] + bytes([wire[i] ^ (1 << rng.randrange(8)) or 1]) + wire[i + 1:])
        elif r < 0.8:
            parts.append(wire[:rng.randrange(len(wire))])   # cut short, the next one joins it
        elif r < 0.9:
            parts.append(bytes(rng.randint(1, 255) for _ in range(rng.randint(10, 60))))
        else:
            parts.append(bytes(rng.randint(0, 3)))       # delimiters only
    return b"".join(parts)


def test_deframing_a_stream_equals_sma_serial_fed_byte_by_byte(kit):
    ffi, lib = kit
    rng = random.Random(5)
    results = {getattr(lib, n): n for n in ("DEFRAME_NONE", "DEFRAME_FRAME", "DEFRAME_BAD",
                                            "DEFRAME_OVERLONG")}
    for _ in range(10):
        stream = _stream(rng)
        d = ffi.new("serial_deframer_t *")
        lib.serial_deframer_init(d)
        f = ffi.new("rig_frame_t *")
        deframer = py.Deframer()
        got, want = [], []
        for b in stream:
            r = results[lib.serial_deframer_push(d, b, f)]
            if r == "DEFRAME_FRAME":
                got.append((f.id, bytes(f.data[0:f.len])))
            elif r != "DEFRAME_NONE":
                got.append(r)
            deframer.feed(bytes([b]))
            try:
                frame = deframer.next_frame()
                if frame is not None:
                    want.append(frame)
            except FramingError as err:
                want.append("DEFRAME_OVERLONG" if "delimiter" in str(err) else "DEFRAME_BAD")
        assert got == want
        assert {k: getattr(d.counts, k) for k in deframer.counts.as_dict()} == \
            deframer.counts.as_dict()
        assert sum(isinstance(x, tuple) for x in got) > 100
