"""Generate ``firmware_model/dbc_frames.py`` from the DBC: every message's encode and
decode in the subset of Python that numba compiles, so the firmware can check a report,
step and encode its command in one compiled call (``firmware_model.frames``).

The firmware cannot read a DBC (no files, no cantools on an MCU), so its codec is
generated into a plain module, the way a firmware build generates C from a DBC;
``tests/test_frames.py`` fails when the checked-in module and the DBC disagree, and holds
every generated function against :mod:`drivers.protocol.codec` (itself held against cantools).
Regenerate after editing the DBC::

    python -m drivers.tools.gen_frames            # rewrites firmware_model/dbc_frames.py
    python -m drivers.tools.gen_frames --check    # exit 1 if it is out of date

Per message ``M`` (names and indices from the DBC, nothing written by hand):

- ``M_ID``, ``M_LEN``, ``M_DATA_ID``, ``M_SIGNALS`` (how many) and ``M_<signal>``, the
  signal's index in DBC order;
- ``decode_M(data, out) -> int``: ``data`` of exactly ``M_LEN`` bytes (the caller checks
  the length); the physical values, in DBC order, into the float64 array ``out``; returns
  -1, or the index of the first value outside its DBC range (``out`` is then untouched);
- ``encode_M(out, v0, v1, ...) -> int``: the bytes into the uint8 array ``out`` (the CRC
  byte as given: ``firmware_model.frames`` fills it); returns -1, or the index of the first
  value outside its range (NaN included), ``out`` then untouched.

The arithmetic is :mod:`drivers.protocol.codec`'s (``round(v / scale)``, ``raw * scale``, the same
range bounds with cantools' slack), so the values are bit-identical.  Supported: Intel
byte order, identity and linear conversions, signals of at most 56 bits; anything else is
a ``ConfigError`` naming the signal (the compiled form would need a 64-bit word plan).
"""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import cantools.database.conversion as conv

from drivers.tools import generate
from drivers.protocol.codegen import physical_expr, raw_expr
from drivers.errors import ConfigError
from drivers.protocol import Protocol

TARGET = Path(__file__).resolve().parents[2] / "firmware_model" / "dbc_frames.py"
MAX_BITS = 56     # a signal's bits plus its offset in its first byte stay inside an int64

HEADER = ('"""Generated from drivers/sma_rig.dbc by ``python -m drivers.tools.gen_frames``: do not '
          'edit\n(tests/test_frames.py fails when the two disagree; what is here and why: '
          'drivers/tools/gen_frames.py).\n"""\nimport numpy as np\n\n'
          'from firmware_model.jit import njit\n')


def _span(s) -> range:
    return range(s.shift // 8, (s.shift + s.length - 1) // 8 + 1)


def _check(name: str, codec) -> None:
    for s in codec.layouts:
        where = f"BO_ {name}.{s.name}"
        if s.big_endian:
            raise ConfigError("drivers/tools/gen_frames.py", where, "Motorola byte order: the "
                              "compiled codec supports Intel signals only")
        if s.kind not in (conv.IdentityConversion, conv.LinearConversion):
            raise ConfigError("drivers/tools/gen_frames.py", where, f"{s.kind.__name__}: the "
                              "compiled codec supports identity and linear conversions")
        if s.length + s.shift % 8 > MAX_BITS:
            raise ConfigError("drivers/tools/gen_frames.py", where, f"{s.length} bits at bit "
                              f"{s.shift}: the compiled codec takes at most {MAX_BITS}")


def _raw(s) -> str:
    """The signal's raw integer out of ``data``, sign-extended."""
    span = _span(s)
    word = " | ".join(f"np.int64(data[{b}])" + (f" << {8 * k}" if k else "")
                      for k, b in enumerate(span))
    bit = s.shift % 8
    field = f"(({word}) >> {bit})" if bit else f"({word})"
    if bit + s.length != 8 * len(span):
        field = f"({field} & {s.mask:#x})"
    if s.signed:
        sign = 1 << (s.length - 1)
        field = f"(({field} ^ {sign:#x}) - {sign:#x})"
    return field


def _decoder(name: str, codec) -> list[str]:
    lines = ["", "", "@njit", f"def decode_{name}(data, out):"]
    for i, s in enumerate(codec.layouts):
        lines.append(f"    p{i} = {physical_expr(s, _raw(s))}")
    for i, s in enumerate(codec.layouts):
        if not s.raw_always_in_range:
            lines.append(f"    if not ({s.lo!r} <= p{i} <= {s.hi!r}):\n        return {i}")
    lines += [f"    out[{i}] = p{i}" for i in range(len(codec.layouts))]
    lines.append("    return -1")
    return lines


def _encoder(name: str, codec) -> list[str]:
    n = len(codec.layouts)
    lines = ["", "", "@njit", f"def encode_{name}(out, {', '.join(f'v{i}' for i in range(n))}):"]
    for i, s in enumerate(codec.layouts):     # NaN fails every comparison: refused too
        lines.append(f"    if not ({s.lo!r} <= v{i} <= {s.hi!r}):\n        return {i}")
    for i, s in enumerate(codec.layouts):
        lines.append(f"    x{i} = {raw_expr(i, s)} & {s.mask:#x}")
    for b in range(codec.length):
        parts = []
        for i, s in enumerate(codec.layouts):
            if b not in _span(s):
                continue
            d = 8 * b - s.shift        # where byte b starts, in the field's bits
            piece = f"(x{i} >> {d})" if d > 0 else f"(x{i} << {-d})" if d < 0 else f"x{i}"
            parts.append(f"({piece} & 0xff)")
        lines.append(f"    out[{b}] = {' | '.join(parts) or '0'}")
    lines.append("    return -1")
    return lines


def fingerprint(proto: Protocol) -> str:
    """What the generated module was made from (every message's ID, length, DataID and
    :mod:`drivers.protocol.codec` source): a node compares it with ``dbc_frames.FINGERPRINT`` and
    uses the compiled frames only for the DBC they were generated from."""
    h = hashlib.sha1()
    for name, c in proto.messages.items():
        h.update(f"{name}:{c.frame_id}:{c.length}:{c.e2e.data_id}:{c.source};".encode())
    return h.hexdigest()


def source(name: str, codec) -> str:
    """The two functions of one message (a :class:`drivers.protocol.codec.Codec`), ``@njit`` each."""
    _check(name, codec)
    return "\n".join(_decoder(name, codec) + _encoder(name, codec)) + "\n"


def render(proto: Protocol) -> str:
    out = [HEADER, f"\nFINGERPRINT = \"{fingerprint(proto)}\"\n"]
    for name, codec in proto.messages.items():
        _check(name, codec)
        out.append(f"\n{name}_ID = {codec.frame_id:#x}\n{name}_LEN = {codec.length}\n"
                   f"{name}_DATA_ID = {codec.e2e.data_id:#x}\n"
                   f"{name}_SIGNALS = {len(codec.signals)}\n")
        out += [f"{name}_{s} = {i}\n" for i, s in enumerate(codec.signals)]
    out += [source(name, codec) for name, codec in proto.messages.items()]
    return "".join(out)


def main(argv=None) -> int:
    return generate.main(argv, "drivers.tools.gen_frames", __doc__, TARGET, render)


if __name__ == "__main__":
    sys.exit(main())
