"""Python source for one message's encode/decode, generated from its signal layouts.

Used by :mod:`drivers.protocol.codec`; nothing here knows any particular message.  Two plans:

* **struct plan** (Intel byte order, i.e. every message of the project DBC): one
  precompiled ``struct`` call packs or unpacks the payload.  A byte-aligned signal of
  whole bytes is a struct item itself (the top item signed for a signed signal, so sign
  extension is free); bytes holding bit fields form small unsigned runs from which the
  fields are cut.  CPython is fast on small integers, so this is about twice as fast as
  operating on one 64-bit integer.
* **word plan** (any message with Motorola signals): the payload as one little- and one
  big-endian integer, fields cut out with shift and mask.

Both apply the exact arithmetic of cantools' conversions (see :mod:`drivers.protocol.codec`).
"""
from __future__ import annotations

from typing import Any

import cantools.database.conversion as conv


def raw_expr(i: int, s: Any) -> str:
    """Raw integer of signal ``i`` from the physical value ``v{i}``, as cantools computes it."""
    v = f"v{i}"
    if s.kind is conv.IdentityConversion:
        return f"round({v})"
    if s.kind is conv.LinearConversion:
        return f"round({v} / {s.scale!r})" if s.offset == 0 else \
            f"round(({v} - {s.offset!r}) / {s.scale!r})"
    return f"_to_raw[{i}]({v})"  # LinearIntegerConversion: cantools' own code, rare


def physical_expr(s: Any, raw: str) -> str:
    """Physical value from a raw expression, as cantools computes it."""
    if s.kind is conv.IdentityConversion:
        return raw
    if s.offset == 0 and s.scale > 0:  # "+ 0" only changes the sign of a negative zero
        return f"({raw} * {s.scale!r})"
    return f"({raw} * {s.scale!r} + {s.offset!r})"


def cut(s: Any, word: str, shift: int, top: bool) -> str:
    """Raw signal value out of an unsigned integer that holds its bits at ``shift``."""
    field = f"({word} >> {shift})" if shift else word
    if not top:  # a field at the top of its word needs no mask
        field = f"({field} & {s.mask:#x})"
    if s.signed:
        sign = 1 << (s.length - 1)
        field = f"(({field} ^ {sign:#x}) - {sign:#x})"
    return field


def _sizes(n: int) -> list[int]:
    """A byte count as struct item sizes (8/4/2/1), low bytes first."""
    out = []
    for size in (8, 4, 2, 1):
        while n >= size:
            out.append(size)
            n -= size
    return out


class _Struct:
    """Accumulates the struct format and both directions' expressions, byte by byte."""

    def __init__(self) -> None:
        self.fmt = "<"
        self.items: list[str] = []      # decode: names bound by unpack
        self.pack_args: list[str] = []  # encode: one expression per item
        self.dec_lines: list[str] = []
        self.enc_lines: list[str] = []

    def add(self, nbytes: int, signed_top: bool, enc_value: str, name: str) -> str:
        """Items for ``nbytes`` bytes; returns the decode-side value expression."""
        sizes = _sizes(nbytes)
        if len(sizes) > 1 and not enc_value.isidentifier():
            self.enc_lines.append(f"    {name} = {enc_value}")
            enc_value = name
        parts, off = [], 0
        for j, size in enumerate(sizes):
            top = j == len(sizes) - 1
            code = {1: "B", 2: "H", 4: "I", 8: "Q"}[size]
            self.fmt += code.lower() if signed_top and top else code
            self.items.append(f"f{len(self.items)}")
            parts.append(f"{self.items[-1]} << {8 * off}" if off else self.items[-1])
            if len(sizes) == 1:
                self.pack_args.append(enc_value)
            else:  # arithmetic shift: the top item keeps the sign
                piece = f"({enc_value} >> {8 * off})" if off else enc_value
                self.pack_args.append(piece if top else f"({piece} & {(1 << 8 * size) - 1:#x})")
            off += size
        return parts[0] if len(parts) == 1 else "(" + " | ".join(parts) + ")"


def struct_plan(layouts: tuple, length: int) -> dict | None:
    if any(s.big_endian for s in layouts):
        return None
    direct = {s.shift // 8: i for i, s in enumerate(layouts)
              if s.shift % 8 == 0 and s.length % 8 == 0}
    fields = [i for i in range(len(layouts)) if i not in direct.values()]
    span = {i: range(layouts[i].shift // 8, (layouts[i].shift + layouts[i].length - 1) // 8 + 1)
            for i in fields}
    in_fields = {b for i in fields for b in span[i]}
    # Byte k joins byte k-1's run only if a field crosses that boundary (small runs).
    joined = {b for i in fields for b in span[i][1:]}
    st = _Struct()
    raws: list[str | None] = [None] * len(layouts)
    b = 0
    while b < length:
        if b in direct:
            i = direct[b]
            raws[i] = st.add(layouts[i].length // 8, layouts[i].signed, raw_expr(i, layouts[i]),
                             f"a{i}")
            b += layouts[i].length // 8
        elif b in in_fields:
            end = b + 1
            while end in joined:
                end += 1
            members = [i for i in fields if b <= span[i][0] < end]
            enc = " | ".join(
                f"(({raw_expr(i, layouts[i])} & {layouts[i].mask:#x})"
                + (f" << {layouts[i].shift - 8 * b})" if layouts[i].shift > 8 * b else ")")
                for i in members)
            value = st.add(end - b, False, enc if len(members) == 1 else f"({enc})", f"w{b}")
            if not value.isidentifier():
                st.dec_lines.append(f"    r{b} = {value}")
                value = f"r{b}"
            for i in members:
                s = layouts[i]
                raws[i] = cut(s, value, s.shift - 8 * b, top=s.shift + s.length == 8 * end)
            b = end
        else:
            st.fmt += "x"  # a byte no signal uses: zero on encode, ignored on decode
            b += 1
    return {"fmt": st.fmt, "items": st.items, "pack_args": st.pack_args,
            "dec_lines": st.dec_lines, "enc_lines": st.enc_lines, "raws": raws}


def _tuple(names: list[str]) -> str:
    return ", ".join(names) + ("," if len(names) == 1 else "")


def generate(layouts: tuple, length: int) -> tuple[str, str]:
    """Source of ``encode(values) -> bytes``, ``decode(data)`` and ``decode_checked(data)``;
    also returns the struct format the source expects as ``_pack``/``_unpack`` ("<" if none)."""
    n = len(layouts)
    values = _tuple([f"v{i}" for i in range(n)])
    checks = [f"    if not ({s.lo!r} <= v{i} <= {s.hi!r}): raise _range({i}, v{i})"
              for i, s in enumerate(layouts)]
    plan = struct_plan(layouts, length)
    if plan is not None:
        fmt = plan["fmt"]
        enc = [*plan["enc_lines"], f"    return _pack({', '.join(plan['pack_args'])})"]
        head = ["    try:", f"        {_tuple(plan['items'])} = _unpack(data)",
                "    except _struct_error:", "        raise _wrong_length(len(data)) from None",
                *plan["dec_lines"]]
        raws = plan["raws"]
    else:
        fmt = "<"
        le = [i for i, s in enumerate(layouts) if not s.big_endian]
        be = [i for i, s in enumerate(layouts) if s.big_endian]

        def word(idx: list[int]) -> str:
            return " | ".join(f"(({raw_expr(i, layouts[i])} & {layouts[i].mask:#x})"
                              f" << {layouts[i].shift})" for i in idx) or "0"
        # The big-endian word is mirrored into little-endian order before joining.
        enc = [f"    xl = {word(le)}", f"    xb = {word(be)}",
               f"    return (xl | _swap(xb)).to_bytes({length}, 'little')"]
        head = [f"    if len(data) != {length}: raise _wrong_length(len(data))",
                "    xl = _from_bytes(data, 'little')", "    xb = _from_bytes(data, 'big')"]
        raws = [cut(s, "xb" if s.big_endian else "xl", s.shift, top=False) for s in layouts]
    phys = [physical_expr(s, r) for s, r in zip(layouts, raws)]
    lines = ["def encode(values):", f"    {values} = values", *checks, *enc,
             "def decode(data):", *head, f"    return ({_tuple(phys)})",
             "def decode_checked(data):", *head,
             *[f"    p{i} = {p}" for i, p in enumerate(phys)],
             *[f"    if not ({s.lo!r} <= p{i} <= {s.hi!r}): raise _range({i}, p{i})"
               for i, s in enumerate(layouts) if not s.raw_always_in_range],
             f"    return ({_tuple([f'p{i}' for i in range(n)])})"]
    return "\n".join(lines), fmt
