"""The generated C codec (rig_firmware/generated/sma_rig.c, cantools --node Rig
--use-round) against cantools' own encode and decode: pack of the messages the rig sends
and unpack of those it receives over 10 000 random frames each, the bit-width edges and
the signed extremes included; every signal's scaling and range functions."""
from __future__ import annotations

import random

import pytest

from tests.helpers import rig_c
from tests.helpers.rig_oracle import PROTO

FRAMES = 10_000
SENT = ("EncoderReport", "RigStatus")
RECEIVED = ("HeaterCommand", "ControllerStatus")


@pytest.fixture(scope="module")
def kit(tmp_path_factory):
    return rig_c.build(tmp_path_factory)


def snake(name: str) -> str:
    return rig_c.gen()._snake(name)


def bit_range(sig) -> tuple[int, int]:
    return ((-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed
            else (0, (1 << sig.length) - 1))


def raw_values(rng: random.Random, msg, k: int) -> dict:
    """Frame k: the first ones at the edges (bit width, DBC limits, 0), then random."""
    out = {}
    for sig in msg.signals:
        lo, hi = bit_range(sig)
        lim = sorted(v for v in {lo, hi, 0, lo + 1, hi - 1,
                                 round((sig.minimum - sig.offset) / sig.scale),
                                 round((sig.maximum - sig.offset) / sig.scale)} if lo <= v <= hi)
        out[sig.name] = lim[k % len(lim)] if k < 4 * len(lim) else rng.randint(lo, hi)
    return out


@pytest.mark.parametrize("name", SENT)
def test_pack_equals_cantools_encode(kit, name):
    ffi, lib = kit
    msg = PROTO.db.get_message_by_name(name)
    pack = getattr(lib, f"sma_rig_{snake(name)}_pack")
    src = ffi.new(f"struct sma_rig_{snake(name)}_t *")
    buf = ffi.new("uint8_t[8]")
    rng = random.Random(name)
    for k in range(FRAMES):
        raw = raw_values(rng, msg, k)
        for sig, v in raw.items():
            setattr(src, sig, v)
        assert pack(buf, src, 8) == msg.length
        want = msg.encode(raw, scaling=False, strict=False)
        assert bytes(buf[0:msg.length]) == want, (k, raw)
        assert msg.decode(want, scaling=False, decode_choices=False) == raw


@pytest.mark.parametrize("name", RECEIVED)
def test_unpack_equals_cantools_decode(kit, name):
    ffi, lib = kit
    msg = PROTO.db.get_message_by_name(name)
    unpack = getattr(lib, f"sma_rig_{snake(name)}_unpack")
    dst = ffi.new(f"struct sma_rig_{snake(name)}_t *")
    rng = random.Random(name)
    edges = [bytes(msg.length), b"\xff" * msg.length] + [
        bytes(1 << (i % 8) if j == i // 8 else 0 for j in range(msg.length))
        for i in range(8 * msg.length)]
    for k in range(FRAMES):
        data = edges[k] if k < len(edges) else bytes(rng.randrange(256) for _ in range(msg.length))
        assert unpack(dst, data, msg.length) == 0
        want = msg.decode(data, scaling=False, decode_choices=False)
        assert {s: getattr(dst, s) for s in want} == want, data.hex()


def _conversions():
    for name in SENT + RECEIVED:
        for sig in PROTO.db.get_message_by_name(name).signals:
            yield name, sig


@pytest.mark.parametrize("name,sig", [pytest.param(n, s, id=f"{n}.{s.name}")
                                      for n, s in _conversions()])
def test_scaling_and_range_functions_equal_cantools(kit, name, sig):
    _, lib = kit
    base = f"sma_rig_{snake(name)}_{sig.name}"
    conv = sig.conversion
    lo, hi = bit_range(sig)
    raws = list(range(lo, hi + 1)) if hi - lo < 70_000 else \
        [lo, hi, 0, -1, 1] + [random.Random(base).randint(lo, hi) for _ in range(FRAMES)]
    in_range = getattr(lib, f"{base}_is_in_range")
    for raw in raws:
        phys = conv.raw_to_scaled(raw, decode_choices=False)
        assert in_range(raw) == (sig.minimum <= phys <= sig.maximum), raw
        if name in RECEIVED:
            assert getattr(lib, f"{base}_decode")(raw) == phys, raw
    phys_range = getattr(lib, f"{base}_is_in_phys_range")
    rng = random.Random(base + "phys")
    span = sig.maximum - sig.minimum
    values = [sig.minimum, sig.maximum, 0.0, sig.minimum - sig.scale, sig.maximum + sig.scale] + [
        rng.uniform(sig.minimum - span / 4, sig.maximum + span / 4) for _ in range(FRAMES)]
    for v in values:
        assert phys_range(v) == (sig.minimum <= v <= sig.maximum), v
    if name in SENT:                     # --use-round: rounds as cantools does ...
        encode = getattr(lib, f"{base}_encode")
        for v in values[:3] + [rng.uniform(sig.minimum, sig.maximum) for _ in range(FRAMES)]:
            assert encode(v) == conv.numeric_scaled_to_raw(v), v
        # ... except at an exact tie: C's round() goes away from zero, Python's round() to
        # even.  The core never calls these double functions (it rounds raw values itself,
        # rig_core.c), so the difference is only noted here.
        for k in (k for k in range(-5, 6) if lo <= k < hi):
            v = (k + 0.5) * sig.scale + sig.offset
            if (v - sig.offset) / sig.scale == k + 0.5:
                assert encode(v) == (k + 1 if k >= 0 else k), v
                assert conv.numeric_scaled_to_raw(v) == round(k + 0.5), v
