"""E2E in C (rig_firmware/src/e2e.c) against the published check value, cantools' own
profile-2 CRC and the project's Python E2E (drivers/protocol/e2e.py): protect, and the receiver's
checks in their order (length, CRC, repeated, skipped, range) with the same counts."""
from __future__ import annotations

import random

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc

from drivers.protocol import e2e as py_e2e
from drivers.errors import CounterError, CrcError, RangeError, WrongLengthError
from tests.helpers import rig_c
from tests.helpers.rig_oracle import PROTO
from tests.helpers.rig_scripts import frame


@pytest.fixture(scope="module")
def kit(tmp_path_factory):
    return rig_c.build(tmp_path_factory)


def test_crc8h2f_has_the_published_check_value(kit):
    _, lib = kit
    assert lib.e2e_crc8h2f(b"123456789", 9) == 0xDF          # CRC-8/AUTOSAR
    assert lib.e2e_crc8h2f(b"", 0) == 0x00                   # init 0xFF, xor-out 0xFF


def test_crc_equals_python_and_cantools(kit):
    _, lib = kit
    rng = random.Random(1)
    for _ in range(3000):
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 40)))
        assert lib.e2e_crc8h2f(data, len(data)) == py_e2e.crc8h2f(data)
        if len(data) >= 2:
            data_id = rng.randrange(256)
            want = compute_profile2_crc(data, data_id)
            assert lib.e2e_p02_crc(data, len(data), data_id) == want == py_e2e.p02_crc(data, data_id)


def test_the_data_ids_compiled_in_are_the_dbcs(kit):
    ffi, lib = kit
    got = [(m.id, m.length, m.data_id) for m in
           (lib.sma_rig_proto_messages[i] for i in range(lib.SMA_RIG_PROTO_MESSAGE_COUNT))]
    assert got == [(c.frame_id, c.length, c.message.dbc.attributes["E2EDataID"].value)
                   for c in PROTO.messages.values()]


@pytest.mark.parametrize("name", list(PROTO.messages))
def test_protect_equals_the_python_sender(kit, name):
    ffi, lib = kit
    codec = PROTO.codec(name)
    sender = PROTO.sender(name, start_counter=7)
    tx = ffi.new("e2e_sender_t *")
    lib.e2e_sender_init(tx, codec.e2e.data_id)
    tx.counter = 7
    rng = random.Random(name)
    buf = ffi.new("uint8_t[8]")
    for _ in range(500):
        values = tuple(rng.choice((lo, hi, rng.uniform(lo, hi)))
                       for lo, hi in zip(codec.minimum[2:], codec.maximum[2:]))
        want = sender.encode(values)
        payload = bytearray(want)
        payload[0], payload[1] = rng.randrange(256), (payload[1] & 0xF0) | rng.randrange(16)
        buf[0:codec.length] = bytes(payload)
        lib.e2e_protect(tx, buf, codec.length)
        assert bytes(buf[0:codec.length]) == want


STATUS = {"E2E_OK": None, "E2E_WRONG_LENGTH": WrongLengthError, "E2E_CRC": CrcError,
          "E2E_REPEATED": CounterError, "E2E_SKIPPED": CounterError, "E2E_RANGE": RangeError}


def _stream(rng: random.Random, name: str, n: int):
    """Frames of ``name`` as a sender with troubles would send them."""
    codec = PROTO.codec(name)
    counter = rng.randrange(16)
    for _ in range(n):
        r = rng.random()
        raw = {s.name: rng.randint(0, min(s.mask, 4)) for s in codec.layouts[2:]}
        if name == "HeaterCommand":
            raw = {"echo": rng.randrange(256), "duty_pos": rng.choice((0, rng.randint(0, 10_000))),
                   "duty_neg": rng.randint(0, 10_000)}
        if r < 0.1:                                         # out of range
            key = "duty_pos" if name == "HeaterCommand" else "state"
            raw[key] = rng.randint(10_001, 65_535) if key == "duty_pos" else rng.randint(5, 7)
        skip = 0 if r > 0.3 else rng.choice((-1, 1, 2, 3, 5, 15))
        counter = (counter + skip) & 0xF
        data = bytearray(frame(name, counter, **raw))
        counter = (counter + 1) & 0xF
        if 0.9 < r < 0.95:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        elif r >= 0.95:
            data = (data[:rng.randrange(len(data))] + bytes(rng.choice((0, 1, 2, 5))))[:8]
        yield bytes(data)


@pytest.mark.parametrize("name", ("HeaterCommand", "ControllerStatus"))
@pytest.mark.parametrize("tolerance", (0, 1, 3))
def test_the_receiver_checks_as_the_python_one(kit, name, tolerance):
    ffi, lib = kit
    codec = PROTO.codec(name)
    py = PROTO.receiver(name, tolerance)
    rx = ffi.new("e2e_receiver_t *")
    in_range = getattr(lib, f"sma_rig_{rig_c.gen()._snake(name)}_in_range")
    lib.e2e_receiver_init(rx, codec.e2e.data_id, codec.length, tolerance, in_range)
    statuses = {getattr(lib, k): k for k in STATUS}
    seen = set()
    for k, data in enumerate(_stream(random.Random(name + str(tolerance)), name, 3000)):
        buf = ffi.new("uint8_t[8]", data)
        got = statuses[lib.e2e_check(rx, buf, len(data))]
        try:
            py.check(data)
            want = None
        except (WrongLengthError, CrcError, CounterError, RangeError) as err:
            want = type(err)
        assert STATUS[got] is want, (k, data.hex(), got, want)
        assert {f: getattr(rx.counts, f) for f in py_e2e.RxCounts.__slots__
                if hasattr(rx.counts, f)} == {f: v for f, v in py.counts.as_dict().items()
                                               if f not in ("unknown_id", "ignored")}, k
        seen.add(got)
    assert seen == set(STATUS)
