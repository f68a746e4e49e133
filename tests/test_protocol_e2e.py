"""E2E profile 2: CRC, alive counter, receive-side checks, counts, dispatch, fuzzing."""
from __future__ import annotations

import itertools

import can
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given, settings, strategies as st

from helpers import fuzz
from drivers.protocol.e2e import E2EReceiver, E2ESender, crc8h2f, p02_crc
from drivers.errors import CounterError, CrcError, RangeError, UnknownIdError, WrongLengthError
from drivers.protocol import load_protocol

P = load_protocol()
NAMES = list(P.messages)


def frames(name: str, n: int, start: int = 0) -> list[bytes]:
    sender = P.sender(name, start_counter=start)
    zero = P.codec(name).decode(bytes(P.codec(name).length))[2:]
    return [sender.encode(zero) for _ in range(n)]


def test_crc8h2f_check_value():
    assert crc8h2f(b"123456789") == 0xDF  # the catalogue check value of CRC-8/AUTOSAR


@settings(max_examples=300)
@given(payload=st.binary(min_size=2, max_size=8), data_id=st.integers(0, 255))
def test_p02_crc_matches_cantools_autosar_profile2(payload, data_id):
    assert p02_crc(payload, data_id) == compute_profile2_crc(payload, data_id)


@pytest.mark.parametrize("name", NAMES)
def test_sender_fills_counter_and_crc_and_receiver_accepts_the_sequence(name):
    codec, rx = P.codec(name), P.receiver(name, counter_tolerance=0)
    seq = frames(name, 40)
    assert [f[1] & 0xF for f in seq] == [i % 16 for i in range(40)]
    for f in seq:
        assert f[0] == compute_profile2_crc(f, codec.e2e.data_id)
        rx.check(f)
    assert rx.counts.ok == 40 and rx.counts.rejected == 0


def test_named_payload_and_its_errors():
    sender = P.sender("HeaterCommand")
    assert sender.payload_signals == ("echo", "duty_pos", "duty_neg")
    a = sender.encode(echo=7, duty_pos=0.25, duty_neg=0.0)
    values = P.receiver("HeaterCommand").check(a)
    assert values[2:] == (7, 0.25, 0.0)
    with pytest.raises(ValueError, match="filled in by the E2E layer"):
        sender.encode(echo=7, duty_pos=0.25, duty_neg=0.0, counter=3)
    with pytest.raises(ValueError, match="2 values, expected 3: echo, duty_pos, duty_neg"):
        sender.encode((7, 0.25))
    counter = sender.counter
    with pytest.raises(RangeError, match=r"HeaterCommand\.duty_pos = 1.5 outside its range \[0, 1\]"):
        sender.encode((7, 1.5, 0.0))
    assert sender.counter == counter  # no frame, no counter step


@pytest.mark.parametrize("name", NAMES)
def test_every_error_of_up_to_three_bits_is_a_crc_error(name):
    # CRC-8H2F has Hamming distance 4 at these lengths: exhaustive, not sampled.
    frame = frames(name, 1)[0]
    rx = P.receiver(name)
    nbits = 8 * len(frame)
    flips = [c for w in (1, 2, 3) for c in itertools.combinations(range(nbits), w)]
    word = int.from_bytes(frame, "little")
    for bits in flips:
        bad = word
        for b in bits:
            bad ^= 1 << b
        try:
            rx.check(bad.to_bytes(len(frame), "little"))
        except CrcError:
            continue
        pytest.fail(f"bit errors {bits} not detected")
    assert rx.counts.crc == len(flips) and rx.counts.ok == 0


def test_repeated_and_skipped_counters_tolerance_and_resync():
    seq = frames("EncoderReport", 20)
    rx = P.receiver("EncoderReport", counter_tolerance=1)
    rx.check(seq[0])
    with pytest.raises(CounterError, match="counter 0 repeated"):
        rx.check(seq[0])
    rx.check(seq[2])                       # one lost: tolerated, counted as lost
    with pytest.raises(CounterError, match=r"counter 2 -> 5: 2 frames lost, tolerance 1"):
        rx.check(seq[5])
    rx.check(seq[6])                       # re-synchronised on 5
    assert (rx.counts.ok, rx.counts.repeated, rx.counts.skipped, rx.counts.lost) == (3, 1, 1, 1)
    strict = P.receiver("EncoderReport", counter_tolerance=0)
    strict.check(seq[0])
    with pytest.raises(CounterError):
        strict.check(seq[2])
    strict.reset()                         # after a timeout: the next frame is first
    strict.check(seq[9])
    with pytest.raises(ValueError, match="allowed 0..14"):
        P.receiver("EncoderReport", counter_tolerance=15)


def test_counter_wraps_from_15_to_0():
    rx = P.receiver("RigStatus", counter_tolerance=0)
    for f in frames("RigStatus", 3, start=14):
        rx.check(f)
    assert rx.last_counter == 0 and rx.counts.ok == 3


def test_range_error_after_a_valid_crc_still_advances_the_counter():
    codec = P.codec("RigStatus")
    raw = bytearray(codec.encode(codec.decode(bytes(8))))
    raw[1] = 0                               # counter 0
    raw[2] = 0b111                           # rig_state 7: the DBC allows 0..2
    raw[0] = p02_crc(raw, codec.e2e.data_id)
    rx = P.receiver("RigStatus")
    with pytest.raises(RangeError, match=r"rig_state = 7 outside its range \[0, 2\]"):
        rx.check(bytes(raw))
    assert rx.counts.range == 1 and rx.last_counter == 0
    rx.check(frames("RigStatus", 2)[1])      # counter 1 follows without a counter error


def test_wrong_length_is_counted():
    rx = P.receiver("ControllerStatus")
    with pytest.raises(WrongLengthError, match="3 data bytes, expected 4"):
        rx.check(b"\x00\x00\x00")
    assert rx.counts.wrong_length == 1


def test_receiver_refuses_unprotected_codec():
    from drivers.protocol.codec import Codec
    plain = Codec(P.codec("EncoderReport").message)  # same layout, no E2E spec attached
    with pytest.raises(ValueError, match="not E2E protected"):
        E2ESender(plain)
    with pytest.raises(ValueError, match="not E2E protected"):
        E2EReceiver(plain)


def _msg(frame_id, data, **kw):
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, **kw)


def test_dispatcher_maps_ids_and_counts_every_outcome():
    d = P.dispatcher(accept=["EncoderReport", "RigStatus"])
    enc = frames("EncoderReport", 2)
    assert d.dispatch(_msg(0x110, enc[0]))[0] == "EncoderReport"
    assert d.dispatch(_msg(0x120, frames("HeaterCommand", 1)[0])) is None  # own/other side
    with pytest.raises(UnknownIdError, match=r"standard frame 0x7ff is not in the protocol; "
                                             r"known standard IDs: 0x110, 0x120"):
        d.dispatch(_msg(0x7FF, b""))
    with pytest.raises(UnknownIdError, match="extended frame 0x110"):
        d.dispatch(can.Message(arbitration_id=0x110, data=enc[1], is_extended_id=True))
    with pytest.raises(WrongLengthError):
        d.dispatch(_msg(0x140, b"", is_remote_frame=True, dlc=8))
    with pytest.raises(CrcError):
        d.dispatch(_msg(0x110, bytes(8)))
    counts = d.counts
    assert (counts.ok, counts.ignored, counts.unknown_id, counts.wrong_length, counts.crc) == \
           (1, 1, 2, 1, 1)
    assert counts.rejected == 4
    with pytest.raises(KeyError, match="no message 'Encoder'"):
        P.dispatcher(accept=["Encoder"])


def test_protocol_dispatch_uses_its_own_dispatcher_state():
    proto = load_protocol()
    f = frames("Reference", 1)[0]
    assert proto.dispatch(_msg(0x160, f))[1][2:] == P.codec("Reference").decode(f)[2:]
    with pytest.raises(CounterError):
        proto.dispatch(_msg(0x160, f))  # the same frame again is a repeat


@settings(max_examples=600, deadline=None)
@given(frame_id=st.sampled_from([0x110, 0x120, 0x140, 0x150, 0x160]) | st.integers(0, 0x7FF),
       data=st.binary(max_size=9), extended=st.booleans())
def test_fuzz_random_frames_raise_only_protocol_errors_and_never_invent_values(
        frame_id, data, extended):
    d = P.dispatcher(accept=NAMES[:-1])
    fuzz.check_frame(P, d, frame_id, data, extended)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_fuzz_valid_frames_with_random_corruption(data):
    name = data.draw(st.sampled_from(NAMES))
    frame = bytearray(frames(name, 1)[0])
    for _ in range(data.draw(st.integers(1, 4))):
        frame[data.draw(st.integers(0, len(frame) - 1))] = data.draw(st.integers(0, 255))
    d = P.dispatcher()
    got = fuzz.check_frame(P, d, P.codec(name).frame_id, bytes(frame))
    assert got is not None or d.counts.rejected == 1


def test_fuzz_oracle_catches_a_decoder_that_alters_values():
    real = P.dispatcher()

    class Liar:  # decodes honestly, then nudges the angle by 1 mrad
        receivers = real.receivers

        def decode(self, frame_id, data, ext=False):
            name, values = real.decode(frame_id, data, ext)
            return name, values[:3] + (values[3] + 1e-3,) + values[4:]
    frame = P.sender("EncoderReport").encode((9, 0.1, 1.0))
    assert fuzz.check_frame(P, P.dispatcher(), 0x110, frame) is not None
    with pytest.raises(AssertionError, match="encodes differently"):
        fuzz.check_frame(P, Liar(), 0x110, frame)


@settings(max_examples=400, deadline=None)
@given(name=st.sampled_from(NAMES), payload=st.binary(min_size=8, max_size=8))
def test_fuzz_random_payloads_with_a_valid_crc_reach_counter_and_range_checks(name, payload):
    # Random bytes pass the CRC only 1 time in 256; fixing it up exercises what follows.
    codec = P.codec(name)
    frame = bytearray(payload[:codec.length])
    frame[0] = p02_crc(frame, codec.e2e.data_id)
    d = P.dispatcher(counter_tolerance=14)
    got = fuzz.check_frame(P, d, codec.frame_id, bytes(frame))
    assert (got is not None) == (d.counts.range == 0)
