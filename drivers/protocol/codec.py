"""Fast per-message encode/decode, generated at load time from a cantools message.

cantools reads the DBC; this module describes each signal's place and scaling
(:class:`SignalLayout`) and :mod:`drivers.protocol.codegen` turns those into three small Python
functions, ``compile``d once: encode, decode, decode with range check.  Nothing here is
written per message: change the DBC and the functions change with it.

Bit-exactness with cantools is the contract (tests/test_protocol_codec.py checks it with
Hypothesis): the generated code performs the very same float operations as cantools'
conversions (``round((v - offset) / scale)`` on encode, ``raw * scale + offset`` on
decode) and the same strict range check on encode (``min - |scale|*1e-6 <= v <=
max + |scale|*1e-6``).  Where cantools would raise ``EncodeError`` the codec raises
:class:`~drivers.errors.RangeError`; NaN is rejected too (cantools lets it reach
``round()``, which raises ``ValueError``).

Supported: integer signals of either byte order, signed or unsigned, any scale/offset,
value tables (decoded as numbers, never as strings).  Rejected with ``ConfigError``:
float signals, multiplexed and container messages.
"""
from __future__ import annotations

import collections
import math
import struct
from typing import Any, Callable

import cantools.database.conversion as conv

from drivers.protocol.codegen import generate
from drivers.errors import ConfigError, RangeError, WrongLengthError

# Same slack cantools grants on strict encode, in units of the signal's scale.
RANGE_SLACK = 1e-6


class SignalLayout:
    """Where one signal sits in the payload integer, and how to scale it (read-only)."""

    __slots__ = ("name", "shift", "mask", "signed", "big_endian", "scale", "offset",
                 "minimum", "maximum", "lo", "hi", "unit", "choices", "kind", "length",
                 "raw_always_in_range", "fits")

    def __init__(self, sig: Any, msg_length: int):
        self.name: str = sig.name
        self.length: int = sig.length
        self.mask = (1 << sig.length) - 1
        self.signed: bool = sig.is_signed
        self.big_endian = sig.byte_order == "big_endian"
        if self.big_endian:
            # cantools numbers Motorola bits in "sawtooth" order: start is the MSB.
            msb_network = 8 * (sig.start // 8) + (7 - sig.start % 8)
            self.shift = 8 * msg_length - msb_network - sig.length
        else:
            self.shift = sig.start
        c = sig.conversion
        self.kind = type(c._conversion if isinstance(c, conv.NamedSignalConversion) else c)
        self.scale, self.offset = c.scale, c.offset
        self.unit: str = sig.unit or ""
        self.choices: dict[int, str] = {int(k): str(v) for k, v in (c.choices or {}).items()}
        raw_lo = -(1 << (sig.length - 1)) if self.signed else 0
        raw_hi = (1 << (sig.length - 1)) - 1 if self.signed else self.mask
        ends = sorted((raw_lo * c.scale + c.offset, raw_hi * c.scale + c.offset))
        # A signal without DBC limits is still bounded by its bit width.
        self.minimum = sig.minimum if sig.minimum is not None else ends[0]
        self.maximum = sig.maximum if sig.maximum is not None else ends[1]
        # DBC limits beyond the bit width would make encode wrap silently.
        self.fits = min(ends) - abs(c.scale) / 2 <= self.minimum <= self.maximum <= \
            max(ends) + abs(c.scale) / 2
        slack = abs(c.scale) * RANGE_SLACK
        self.lo, self.hi = self.minimum - slack, self.maximum + slack
        if sig.length > 52 and self.kind is not conv.LinearConversion:
            # Beyond float precision the slack vanishes and 2**63 would pass as <= 2**63-1;
            # integer bounds compare exactly.
            self.lo, self.hi = int(self.minimum), int(self.maximum)
        # Decode-side check is dead code when every raw value is inside the limits.
        self.raw_always_in_range = self.lo <= ends[0] and ends[1] <= self.hi


def _check_supported(msg: Any, where: str) -> None:
    key = f"BO_ {msg.name}"
    if msg.is_container or msg.is_multiplexed():
        raise ConfigError(where, key, "multiplexed/container messages are not supported")
    for sig in msg.signals:
        if sig.conversion.is_float:
            raise ConfigError(where, f"{key}.{sig.name}", "float signals are not supported")
        if not sig.name.isidentifier() or sig.name.startswith("_"):
            raise ConfigError(where, f"{key}.{sig.name}",
                              "signal names must be Python identifiers not starting with '_'")
        s = SignalLayout(sig, msg.length)
        if not s.fits:
            raise ConfigError(where, f"{key}.{sig.name}", f"range [{s.minimum}, {s.maximum}] "
                              f"does not fit in {sig.length} {'signed ' if s.signed else ''}"
                              f"bits at scale {s.scale}, offset {s.offset}")


class Codec:
    """Encode/decode of one message: ``encode(values) -> bytes``, ``decode(data) -> tuple``.

    ``values`` is a tuple in DBC signal order (``signals``) or named keyword arguments.
    ``decode`` returns a plain tuple in the same order (``index`` maps names to positions;
    ``named(values)`` wraps it in the namedtuple ``Values`` off the hot path: a namedtuple
    costs more than the whole decode).  ``decode_checked`` additionally raises
    :class:`RangeError` for a value outside its DBC range.
    """

    def __init__(self, msg: Any, where: str = "<dbc>", e2e: Any = None):
        _check_supported(msg, where)
        self.e2e = e2e  # an E2ESpec when the protocol loader found E2E attributes
        self.timeout_ms: int | None = None  # receive timeout from the DBC, set by the loader
        self.message = msg  # the cantools object, for metadata and reference tests
        self.name: str = msg.name
        self.frame_id: int = msg.frame_id
        self.is_extended_id: bool = msg.is_extended_frame
        self.length: int = msg.length
        self.cycle_time_ms: int | None = msg.cycle_time
        self.layouts = tuple(SignalLayout(s, msg.length) for s in msg.signals)
        self.signals: tuple[str, ...] = tuple(s.name for s in self.layouts)
        self.index = {n: i for i, n in enumerate(self.signals)}
        self.minimum = tuple(s.minimum for s in self.layouts)
        self.maximum = tuple(s.maximum for s in self.layouts)
        try:
            self.Values = collections.namedtuple(msg.name, self.signals)
        except ValueError as err:
            raise ConfigError(where, f"BO_ {msg.name}", str(err)) from None
        self._encode, self.decode, self.decode_checked = self._generate(msg)
        # Used bits, for callers that compare frames modulo reserved bits.
        self.used_mask = self._pack_mask()

    def _generate(self, msg: Any) -> tuple[Callable, Callable, Callable]:
        source, fmt = generate(self.layouts, self.length)
        env = {
            "_pack": struct.Struct(fmt).pack, "_unpack": struct.Struct(fmt).unpack,
            "_struct_error": struct.error, "_from_bytes": int.from_bytes,
            "_swap": lambda x: int.from_bytes(x.to_bytes(self.length, "big"), "little"),
            "_range": self._range_error, "_wrong_length": self.length_error,
            "_to_raw": [sig.conversion.numeric_scaled_to_raw for sig in msg.signals],
        }
        exec(compile(source, f"<codec {self.name}>", "exec"), env)
        self.source = source  # kept for debugging: print(codec.source)
        return env["encode"], env["decode"], env["decode_checked"]

    def _pack_mask(self) -> int:
        xl = xb = 0
        for s in self.layouts:
            if s.big_endian:
                xb |= s.mask << s.shift
            else:
                xl |= s.mask << s.shift
        return xl | int.from_bytes(xb.to_bytes(self.length, "big"), "little")

    def _range_error(self, i: int, value: Any) -> RangeError:
        s = self.layouts[i]
        if isinstance(value, float) and math.isnan(value):
            value = "NaN"
        return RangeError(f"{self.name}.{s.name} = {value} outside its range "
                          f"[{s.minimum}, {s.maximum}] {s.unit}".rstrip())

    def length_error(self, n: int) -> WrongLengthError:
        return WrongLengthError(f"{self.name} (0x{self.frame_id:03x}): {n} data bytes, "
                                f"expected {self.length}")

    def encode(self, values: tuple | None = None, /, **named: float) -> bytes:
        """Encode a tuple in DBC signal order, or keyword arguments naming every signal."""
        if values is None:
            values = self.values_from_names(named)
        elif named:
            raise TypeError(f"{self.name}.encode: give a tuple or keywords, not both")
        elif len(values) != len(self.signals):
            raise ValueError(f"{self.name}.encode: {len(values)} values, expected "
                             f"{len(self.signals)}: {', '.join(self.signals)}")
        return self._encode(values)

    def values_from_names(self, named: dict[str, Any], skip: tuple[str, ...] = ()) -> tuple:
        """Order keyword values as ``signals``; ``skip`` names are filled with 0."""
        unknown = named.keys() - self.index.keys() - set(skip)
        wanted = [n for n in self.signals if n not in skip]
        missing = [n for n in wanted if n not in named]
        if unknown or missing or (named.keys() & set(skip)):
            problem = (f"unknown {sorted(unknown)}" if unknown else
                       f"missing {missing}" if missing else f"{sorted(named.keys() & set(skip))} "
                       "are filled in by the E2E layer")
            raise ValueError(f"{self.name}: {problem}; signals: {', '.join(wanted)}")
        return tuple(0 if n in skip else named[n] for n in self.signals)

    def named(self, values: tuple) -> Any:
        """The decoded tuple as a namedtuple, for logs and tests."""
        return self.Values._make(values)

    def __repr__(self) -> str:
        return f"<Codec {self.name} 0x{self.frame_id:03x} [{self.length}] {self.signals}>"
