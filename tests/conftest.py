"""Bus fixtures: leak check, free UDP ports, SocketCAN availability."""
from __future__ import annotations

import os
import socket

import can
import pytest

SOCKETCAN_CHANNEL = os.environ.get("SMA_HIL_SOCKETCAN_CHANNEL", "vcan0")
pytest_plugins = ["pytester"]        # the sma_bench plugin's tests run users' test files


@pytest.fixture
def no_leaked_buses(monkeypatch):
    """Fail a test that leaves a bus from ``can.Bus`` open (python-can's tests do this).

    Wraps ``can.Bus`` rather than ``BusABC.__init__``: some backends run the base
    constructor before they fail, and a bus that never opened cannot leak."""
    created: list[can.BusABC] = []
    original = can.Bus

    def recording(*args, **kwargs):
        bus = original(*args, **kwargs)
        created.append(bus)
        return bus

    monkeypatch.setattr(can, "Bus", recording)
    yield
    leaked = [b for b in created if not b._is_shutdown]
    for bus in leaked:
        bus.shutdown()
    assert not leaked, f"buses left open: {leaked}"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return s.getsockname()[1]


def socketcan_skip_reason(channel: str = SOCKETCAN_CHANNEL) -> str | None:
    """Why SocketCAN tests cannot run here, or None if they can."""
    family = getattr(socket, "AF_CAN", None)
    if family is None:
        return "this Python has no socket.AF_CAN"
    try:
        sock = socket.socket(family, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as err:
        return f"kernel has no AF_CAN (socket() failed: {err}); run in the SocketCAN VM"
    try:
        sock.bind((channel,))
    except OSError as err:
        return f"CAN interface {channel!r} missing ({err}); set SMA_HIL_SOCKETCAN_CHANNEL"
    finally:
        sock.close()
    return None


@pytest.fixture
def socketcan_channel() -> str:
    reason = socketcan_skip_reason()
    if reason:
        pytest.skip(reason)
    return SOCKETCAN_CHANNEL
