"""The generated codec is bit-exact with cantools, for the project DBC and a synthetic one.

The synthetic DBC exercises what the project DBC does not: Motorola (big-endian) signals
(the word plan), offsets, a negative scale, an integer scale (cantools'
LinearIntegerConversion), signals without limits, short messages, unused bytes, 8-, 24-,
32- and 64-bit aligned signals (the struct plan), so the generator is shown to be generic.
"""
from __future__ import annotations

import math

import cantools
import pytest
from hypothesis import given, settings, strategies as st

from drivers.protocol.codec import Codec
from drivers.errors import ConfigError, RangeError, WrongLengthError
from drivers.protocol import load_protocol

SYNTHETIC_DBC = """VERSION ""
BS_:
BU_: A B
BO_ 100 Mixed: 8 A
 SG_ be_signed : 7|12@0- (0.5,-3) [-1000|1000] "u" B
 SG_ le_unsigned : 16|9@1+ (2,10) [10|1032] "" B
 SG_ be_small : 31|3@0+ (1,0) [0|7] "" B
 SG_ neg_scale : 32|16@1- (-0.01,1.5) [-300|300] "" B
 SG_ no_limits : 55|16@0+ (0.25,0) [0|0] "" B
BO_ 101 Short: 3 A
 SG_ tiny : 0|5@1- (1,0) [-16|15] "" B
 SG_ across : 5|19@1+ (1e-3,-100) [-100|424.287] "" B
BO_ 102 One: 1 A
 SG_ only : 0|8@1+ (1,0) [0|200] "" B
BO_ 103 Aligned: 8 A
 SG_ s8 : 0|8@1- (1,0) [-128|127] "" B
 SG_ u24 : 8|24@1+ (0.5,0) [0|8388607.5] "" B
 SG_ s16 : 40|16@1- (0.01,0) [-327.68|327.67] "" B
 SG_ bits : 56|3@1- (1,0) [-4|3] "" B
BO_ 104 Wide: 8 A
 SG_ s64 : 0|64@1- (1,0) [0|0] "" B
BO_ 105 Gap: 6 A
 SG_ u32 : 16|32@1+ (1,0) [0|4294967295] "" B
VAL_ 102 only 0 "ZERO" 200 "MAX" ;
"""

PROTOCOL = load_protocol()
SYNTHETIC = cantools.database.load_string(SYNTHETIC_DBC, database_format="dbc")
CODECS = [*PROTOCOL.messages.values(), *(Codec(m) for m in SYNTHETIC.messages)]
IDS = [c.name for c in CODECS]


def value_strategy(codec: Codec) -> st.SearchStrategy[tuple]:
    """Values a strict cantools encode accepts: on the raw grid and anywhere in range."""
    parts = []
    for s in codec.layouts:
        lo, hi = sorted((s.minimum, s.maximum))
        raw_lo = math.ceil(min((lo - s.offset) / s.scale, (hi - s.offset) / s.scale) - 1e-9)
        raw_hi = math.floor(max((lo - s.offset) / s.scale, (hi - s.offset) / s.scale) + 1e-9)
        grid = st.integers(raw_lo, raw_hi).map(lambda r, s=s: r * s.scale + s.offset)
        grid = grid.filter(lambda v, lo=lo, hi=hi: lo <= v <= hi)
        if s.scale == 1 and s.offset == 0:
            parts.append(st.integers(math.ceil(lo), math.floor(hi)))
        else:
            parts.append(grid | st.floats(lo, hi, allow_nan=False))
    return st.tuples(*parts)


def cantools_decode(codec: Codec, data: bytes) -> tuple:
    d = codec.message.decode(data, decode_choices=False)
    return tuple(d[n] for n in codec.signals)


@pytest.mark.parametrize("codec", CODECS, ids=IDS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_encode_is_bit_exact_with_cantools(codec, data):
    values = data.draw(value_strategy(codec))
    expected = codec.message.encode(dict(zip(codec.signals, values)), strict=True)
    assert codec.encode(values) == expected
    assert codec.encode(**dict(zip(codec.signals, values))) == expected


@pytest.mark.parametrize("codec", CODECS, ids=IDS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_decode_is_bit_exact_with_cantools(codec, data):
    frame = data.draw(st.binary(min_size=codec.length, max_size=codec.length))
    ours, theirs = codec.decode(frame), cantools_decode(codec, frame)
    assert ours == theirs
    # Same types too (int stays int): bit-exact means identical values, not close ones.
    assert [type(v) for v in ours] == [type(v) for v in theirs]
    assert [math.copysign(1, v) for v in ours] == [math.copysign(1, v) for v in theirs]


@pytest.mark.parametrize("codec", CODECS, ids=IDS)
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_decode_checked_accepts_what_encode_produced(codec, data):
    values = data.draw(value_strategy(codec))
    decoded = codec.decode_checked(codec.encode(values))
    for s, v, d in zip(codec.layouts, values, decoded):
        assert abs(v - d) <= abs(s.scale) / 2 + 1e-9, s.name


@pytest.mark.parametrize("codec", CODECS, ids=IDS)
def test_out_of_range_is_a_range_error_where_cantools_refuses(codec):
    for i, s in enumerate(codec.layouts):
        values = list(codec.decode(bytes(codec.length)))
        for bad in (s.maximum + abs(s.scale), s.minimum - abs(s.scale), float("nan")):
            values[i] = bad
            with pytest.raises(RangeError, match=rf"{codec.name}\.{s.name} = "):
                codec.encode(tuple(values))
            if not math.isnan(bad):
                # cantools checks DBC limits (EncodeError); without limits bitstruct
                # overflows (OverflowError).  Either way it refuses.
                with pytest.raises((cantools.database.EncodeError, OverflowError)):
                    codec.message.encode(dict(zip(codec.signals, values)), strict=True)


def test_decode_checked_rejects_raw_values_outside_the_dbc_range():
    rig = PROTOCOL.codec("RigStatus")
    frame = bytearray(8)
    frame[2] = 0b101  # rig_state = 5, the DBC allows 0..2
    assert rig.decode(bytes(frame))[rig.index["rig_state"]] == 5
    with pytest.raises(RangeError, match=r"RigStatus\.rig_state = 5 outside its range \[0, 2\]"):
        rig.decode_checked(bytes(frame))


@pytest.mark.parametrize("codec", CODECS, ids=IDS)
def test_wrong_length_is_typed(codec):
    for n in (0, codec.length - 1, codec.length + 1):
        with pytest.raises(WrongLengthError, match=f"{n} data bytes, expected {codec.length}"):
            codec.decode(bytes(n))
        with pytest.raises(WrongLengthError):
            codec.decode_checked(bytes(n))


def test_named_encode_names_missing_and_unknown_signals():
    enc = PROTOCOL.codec("EncoderReport")
    with pytest.raises(ValueError, match=r"missing \['rate'\]; signals: crc, counter, seq"):
        enc.encode(crc=0, counter=0, seq=0, angle=0.0)
    with pytest.raises(ValueError, match=r"unknown \['angel'\]"):
        enc.encode(crc=0, counter=0, seq=0, angle=0.0, rate=0.0, angel=1.0)
    with pytest.raises(ValueError, match="4 values, expected 5"):
        enc.encode((0, 0, 0, 0.0))


def test_named_view_and_index():
    enc = PROTOCOL.codec("EncoderReport")
    values = enc.decode(enc.encode((1, 2, 3, 0.25, -1.5)))
    assert enc.named(values).angle == values[enc.index["angle"]] == 0.25


def test_float_and_multiplexed_messages_are_refused():
    dbc32 = 'VERSION ""\nBS_:\nBU_: A\nBO_ 1 F: 4 A\n SG_ f : 0|32@1- (1,0) [0|0] "" A\n' \
            'SIG_VALTYPE_ 1 f : 1;\n'
    with pytest.raises(ConfigError, match="float signals are not supported"):
        Codec(cantools.database.load_string(dbc32, database_format="dbc").messages[0])
    mux = 'VERSION ""\nBS_:\nBU_: A\nBO_ 2 M: 2 A\n SG_ sel M : 0|8@1+ (1,0) [0|1] "" A\n' \
          ' SG_ a m0 : 8|8@1+ (1,0) [0|1] "" A\n'
    with pytest.raises(ConfigError, match="multiplexed"):
        Codec(cantools.database.load_string(mux, database_format="dbc").messages[0])
