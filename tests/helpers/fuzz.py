"""Fuzz oracles for the receive paths, shared by the Hypothesis tests and an atheris target.

    pip install atheris && (cd tests && python -m helpers.fuzz -max_total_time=60)

Two contracts, checked on any input:

* :func:`check_frame` -- a frame (ID, bytes) into a :class:`~drivers.protocol.dbc.Dispatcher`
  either raises a :class:`~drivers.errors.ProtocolError` or yields values that (a) carry a
  correct CRC and (b) re-encode to exactly the received bytes, reserved bits aside.  So
  the decoder never invents, alters or clips a value; nothing else is ever raised.
* :func:`check_stream` -- a byte stream, in arbitrary chunks, into a
  :class:`~drivers.transports.cobs.Deframer` only ever raises ``FramingError`` and yields only
  frames whose exact wire encoding, delimited, is in the stream.
"""
from __future__ import annotations

import sys
from typing import Any, Iterable

from drivers.transports.cobs import Deframer, encode_frame
from drivers.protocol.e2e import p02_crc
from drivers.errors import FramingError, ProtocolError


def check_frame(protocol: Any, dispatcher: Any, frame_id: int, data: bytes,
                is_extended_id: bool = False) -> tuple[str, tuple] | None:
    try:
        got = dispatcher.decode(frame_id, data, is_extended_id)
    except ProtocolError:
        return None
    if got is None:  # a protocol message the dispatcher was told to ignore
        assert protocol.by_id(frame_id).name not in dispatcher.receivers
        return None
    name, values = got
    codec = protocol.codec(name)
    assert codec.frame_id == frame_id and not is_extended_id
    assert p02_crc(data, codec.e2e.data_id) == data[0], "accepted a frame with a bad CRC"
    used = codec.used_mask
    again = int.from_bytes(codec.encode(values), "little")
    assert again & used == int.from_bytes(data, "little") & used, \
        f"{name}: {bytes(data).hex()} decoded to {values}, which encodes differently"
    return got


def check_stream(chunks: Iterable[bytes]) -> list[tuple[int, bytes]]:
    deframer, stream, frames = Deframer(), b"\x00", []
    for chunk in chunks:
        stream += chunk
        deframer.feed(chunk)
        while True:
            try:
                frame = deframer.next_frame()
            except FramingError:
                continue
            if frame is None:
                break
            frames.append(frame)
            assert b"\x00" + encode_frame(*frame) in stream, f"frame {frame} was never sent"
    return frames


def one_input(data: bytes) -> None:
    """atheris entry point: byte 0 chooses the contract, the rest is its input."""
    if not data:
        return
    if data[0] & 1:
        rest = data[1:]
        cuts = sorted({b % (len(rest) + 1) for b in rest[:4]})
        check_stream([rest[a:b] for a, b in zip([0, *cuts], [*cuts, len(rest)])])
    elif len(data) >= 3:
        frame_id = (data[1] | data[2] << 8) & 0x7FF
        if data[0] & 2:  # aim at a real ID half of the time
            frame_id = sorted(_PROTOCOL._by_id)[data[1] % len(_PROTOCOL._by_id)]
        check_frame(_PROTOCOL, _DISPATCHER, frame_id, data[3:11], bool(data[0] & 4))


def main() -> int:
    global _PROTOCOL, _DISPATCHER
    try:
        import atheris  # type: ignore[import-not-found]
    except ImportError:
        print("atheris is not installed: pip install atheris", file=sys.stderr)
        return 2
    from drivers.protocol import load_protocol
    _PROTOCOL = load_protocol()
    _DISPATCHER = _PROTOCOL.dispatcher(accept=list(_PROTOCOL.messages)[:-1])
    atheris.instrument_all()  # coverage feedback for the already imported decoder code
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()
    return 0


_PROTOCOL: Any = None
_DISPATCHER: Any = None

if __name__ == "__main__":
    sys.exit(main())
