"""sma_serial specifics: entry point, dirty wires, unplugging, full buffers, socket://."""
from __future__ import annotations

import socket
import threading
import time

import can
import pytest
import serial

from drivers.transports.bus import BusConfig, open_bus, recv, send_frame
from drivers.transports.cobs import encode_frame
from drivers.errors import TransportError, TransportTimeout
from helpers.pty_link import PtyLink
from drivers.transports.serial_bus import SerialFrameBus

pytestmark = pytest.mark.usefixtures("no_leaked_buses")


def _serial(channel: str, **kw) -> can.BusABC:
    return open_bus(BusConfig.from_table({"interface": "sma_serial", "channel": channel,
                                          "kwargs": kw}, "test"))


def test_registered_as_a_python_can_interface():
    assert can.interfaces.BACKENDS["sma_serial"] == ("drivers.transports.serial_bus", "SerialFrameBus")
    with can.Bus(interface="sma_serial", channel="loop://", ignore_config=True) as bus:
        assert isinstance(bus, SerialFrameBus)


def test_garbage_partial_and_corrupted_frames_are_skipped_over_a_pty():
    good = [(0x110, bytes(range(8))), (0x120, b""), (0x7FF, b"\x00\x00\x00")]
    corrupted = bytearray(encode_frame(0x140, b"\x01\x02"))
    corrupted[3] ^= 0x40
    wire = (b"\x13\x37garbage\xff" * 3 + b"\x00"             # noise, then a delimiter
            + encode_frame(*good[0])
            + encode_frame(0x150, b"\x09\x09")[:5] + b"\x00"  # a partial frame
            + bytes(corrupted)
            + encode_frame(*good[1])
            + b"\x01" * 200 + b"\x00"                          # overlong run
            + encode_frame(*good[2]))
    with PtyLink() as pty, _serial(pty.paths[0]) as bus, \
            serial.serial_for_url(pty.paths[1], baudrate=1_000_000) as raw:
        for i in range(0, len(wire), 7):  # arbitrary chunking on the wire
            raw.write(wire[i:i + 7])
        got = []
        while len(got) < len(good) and (m := recv(bus, 1.0)) is not None:
            got.append((m.arbitration_id, bytes(m.data)))
        assert got == good
        assert recv(bus, 0.05) is None
        counts = bus.deframer.counts
        # Noise, partial, corrupted, overlong: four errors.  A long run counts as overlong
        # or as one bad packet depending on whether its delimiter came in the same read.
        assert counts.frames == 3 and counts.bad_frames + counts.overlong == 4


def test_unplugging_raises_transport_error_promptly():
    pty = PtyLink()
    with _serial(pty.paths[0]) as bus:
        pty.close()
        t0 = time.monotonic()
        with pytest.raises(TransportError, match="read failed"):
            recv(bus, 5.0)
        with pytest.raises(TransportError):
            send_frame(bus, 1, b"x", 0.1)
        assert time.monotonic() - t0 < 1.0


def test_missing_device_is_a_transport_error_at_open():
    with pytest.raises(TransportError, match="cannot open sma_serial bus on '/dev/nonexistent'"):
        _serial("/dev/nonexistent")


def test_full_send_buffer_is_a_transport_timeout_not_a_hang():
    # loop:// holds 4096 bytes; nobody reads, so the write must time out.
    with _serial("loop://", write_timeout=0.02) as bus:
        t0 = time.monotonic()
        with pytest.raises(TransportTimeout, match="send buffer full"):
            for _ in range(1000):
                send_frame(bus, 1, bytes(8), 0.02)
        assert time.monotonic() - t0 < 2.0


def test_after_a_failed_write_the_next_frame_starts_with_a_delimiter():
    with _serial("loop://", write_timeout=0.02) as bus:
        assert bus._sync_needed  # set at open
        send_frame(bus, 1, b"a", 0.1)
        assert not bus._sync_needed
        assert recv(bus, 0.1).data == b"a"


def test_only_classic_11_bit_data_frames():
    with _serial("loop://") as bus:
        with pytest.raises(ValueError, match="11-bit IDs only"):
            bus.send(can.Message(arbitration_id=0x12345, is_extended_id=True, data=b""))
        with pytest.raises(ValueError):
            send_frame(bus, 0x800, b"", 0.1)


def test_socket_url_to_a_tcp_echo():
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def echo():
        conn, _ = server.accept()
        with conn:
            while data := conn.recv(4096):
                conn.sendall(data)
    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    try:
        with _serial(f"socket://127.0.0.1:{port}") as bus:
            assert bus.fileno() >= 0  # select() path, not pyserial timeouts
            for i in range(20):
                send_frame(bus, 0x100 + i, bytes([i] * (i % 9)), 0.1)
            got = [recv(bus, 1.0) for _ in range(20)]
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
               [(0x100 + i, bytes([i] * (i % 9))) for i in range(20)]
    finally:
        server.close()
        thread.join(timeout=2)
