"""One contract, every backend on this machine: what is sent comes back intact, timeouts are
bounded, a dead bus raises TransportError, protocol frames survive with E2E.

Each link has a peer running :func:`drivers.transports.echo.serve` (raw frames come back with
ID + 0x400; an EncoderReport is answered by a HeaterCommand echoing its seq): a thread
for ``virtual``, ``sma_local``, the serial pty pair and ``socketcan``, another *process*
for ``sma_local_process``, ``udp_multicast`` and ``sma_udp_loopback``.  ``loop://`` is its
own peer: frames come back unchanged.  The stock ``udp_multicast`` case runs with
``hop_limit = 0`` so that the tests put no frame on the LAN (docs/bus.md).

The socketcan cases skip without AF_CAN; with ``SMA_HIL_SOCKETCAN_CHANNEL`` (default
vcan0) they run unchanged on a real kernel stack, e.g. the VM of
docs/socketcan.md (tests/test_socketcan_vm.py runs them there):
``pytest -m socketcan tests/test_transport_contract.py``.
"""
from __future__ import annotations

import json
import random
import subprocess
import sys
import threading
import time
import uuid

import can
import pytest

from conftest import free_udp_port
from drivers.transports.bus import BusConfig, open_bus, recv, send_frame
from drivers.transports.echo import REPLY_OFFSET, serve
from drivers.errors import TransportError
from drivers.transports.local_dir import unique_channel
from drivers.protocol import load_protocol
from helpers.pty_link import PtyLink

pytestmark = pytest.mark.usefixtures("no_leaked_buses")
REPLIES_ONLY = [{"can_id": REPLY_OFFSET, "can_mask": REPLY_OFFSET},   # raw echoes
                {"can_id": 0x120, "can_mask": 0x7FF}]                 # HeaterCommand


class Link:
    """The side under test: ``open()`` a bus; ``peer`` says how frames come back."""

    def __init__(self, table: dict, peer: bool, reliable: bool = True):
        # udp_multicast is unordered and unreliable by design (datagrams, finite buffers).
        self.table, self.peer, self.ordered = table, peer, reliable
        self.reliable = reliable
        self.reply_offset = REPLY_OFFSET if peer else 0

    def open(self) -> can.BusABC:
        return open_bus(BusConfig.from_table(self.table, "contract test"))


def _echo_thread(table: dict):
    bus = open_bus(BusConfig.from_table(table, "echo peer"))
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(bus, 60.0, stop), daemon=True)
    thread.start()

    def close():
        stop.set()
        thread.join(timeout=5)
        bus.shutdown()
    return close


def _echo_process(table: dict):
    """An echo in another process; yields once its bus is open."""
    child = subprocess.Popen([sys.executable, "-m", "drivers.transports.echo", "--bus", json.dumps(table),
                              "--seconds", "120"], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        yield table
    finally:
        child.terminate()
        child.wait(timeout=10)


@pytest.fixture(scope="module")
def udp_peer():
    """udp_multicast, on a group/port no other test uses; TTL 0: nothing onto the LAN."""
    yield from _echo_process({"interface": "udp_multicast", "channel": "239.74.163.2",
                              "kwargs": {"port": free_udp_port(), "fd": False,
                                         "hop_limit": 0}})


@pytest.fixture(scope="module")
def udp_loopback_peer():
    yield from _echo_process({"interface": "sma_udp_loopback", "channel": "239.74.163.2",
                              "kwargs": {"port": free_udp_port(), "fd": False}})


@pytest.fixture(scope="module")
def local_process_peer():
    yield from _echo_process({"interface": "sma_local", "channel": unique_channel("contract")})


@pytest.fixture(params=["virtual", "sma_local", "sma_local_process", "udp_multicast",
                        "sma_udp_loopback", "serial_loop", "serial_pty",
                        pytest.param("socketcan", marks=pytest.mark.socketcan)])
def link(request):
    kind = request.param
    if kind == "virtual":
        table = {"interface": "virtual", "channel": f"contract-{uuid.uuid4()}"}
        close = _echo_thread(table)
        yield Link(table, peer=True)
        close()
    elif kind == "sma_local":
        table = {"interface": "sma_local", "channel": unique_channel("contract")}
        close = _echo_thread(table)
        yield Link(table, peer=True)
        close()
    elif kind == "sma_local_process":
        yield Link(request.getfixturevalue("local_process_peer"), peer=True)
    elif kind == "udp_multicast":
        table = request.getfixturevalue("udp_peer")
        # A udp_multicast bus hears its own frames too: listen to replies only.
        yield Link({**table, "kwargs": {**table["kwargs"], "can_filters": REPLIES_ONLY}},
                   peer=True, reliable=False)
    elif kind == "sma_udp_loopback":   # datagrams too: unreliable, but never hears itself
        yield Link(request.getfixturevalue("udp_loopback_peer"), peer=True, reliable=False)
    elif kind == "serial_loop":
        yield Link({"interface": "sma_serial", "channel": "loop://"}, peer=False)
    elif kind == "serial_pty":
        with PtyLink() as pty:
            close = _echo_thread({"interface": "sma_serial", "channel": pty.paths[1]})
            yield Link({"interface": "sma_serial", "channel": pty.paths[0]}, peer=True)
            close()
    else:
        channel = request.getfixturevalue("socketcan_channel")
        table = {"interface": "socketcan", "channel": channel}
        close = _echo_thread(table)
        yield Link(table, peer=True)
        close()


def _collect(bus, n: int, seconds: float = 3.0) -> list[can.Message]:
    got, end = [], time.monotonic() + seconds
    while len(got) < n and time.monotonic() < end:
        msg = recv(bus, 0.05)
        if msg is not None:
            got.append(msg)
    return got


def _wait_for_peer(bus, link: Link) -> None:
    """udp_multicast is unreliable until the group join settles: ping until an answer."""
    for _ in range(100):
        send_frame(bus, 0x0FF, b"ping", 0.1)
        if _collect(bus, 1, 0.05):
            while recv(bus, 0.02) is not None:
                pass
            return
    pytest.fail("echo peer never answered")


def test_frames_come_back_intact(link):
    rng = random.Random(7)
    sent = [(rng.randrange(0x100), bytes(rng.randrange(256) for _ in range(n)))
            for n in [*range(9), *(rng.randrange(9) for _ in range(41))]]
    with link.open() as bus:
        _wait_for_peer(bus, link)
        for fid, data in sent:
            send_frame(bus, fid, data, 0.1)
        got = [(m.arbitration_id - link.reply_offset, bytes(m.data), m.is_extended_id)
               for m in _collect(bus, len(sent))]
    expected = [(fid, data, False) for fid, data in sent]
    assert (got if link.ordered else sorted(got)) == \
           (expected if link.ordered else sorted(expected))


def test_protocol_frames_survive_with_e2e(link):
    proto = load_protocol()
    report = proto.sender("EncoderReport")
    dispatcher = proto.dispatcher(counter_tolerance=0)
    with link.open() as bus:
        _wait_for_peer(bus, link)
        for seq in range(20):
            data = report.encode((seq, 0.01 * seq, -0.5 * seq))
            send_frame(bus, 0x110, data, 0.1)
            reply = _collect(bus, 1)
            assert reply, f"no reply to report {seq}"
            name, values = dispatcher.dispatch(reply[0])
            if link.peer:   # the peer acted as controller: its command echoes our seq
                assert name == "HeaterCommand" and values[2:] == (seq, 0.0, 0.0)
            else:           # loop://: our own report, unchanged
                assert name == "EncoderReport" and bytes(reply[0].data) == data
    assert dispatcher.counts.rejected == 0


def test_recv_timeout_is_bounded_and_returns_none(link):
    with link.open() as bus:
        for timeout in (0.0, 0.05):
            t0 = time.monotonic()
            assert recv(bus, timeout) is None
            assert time.monotonic() - t0 < timeout + 0.25


def test_a_shut_down_bus_raises_transport_errors_without_blocking(link):
    bus = link.open()
    bus.shutdown()
    bus.shutdown()  # idempotent
    t0 = time.monotonic()
    with pytest.raises(TransportError):
        send_frame(bus, 0x01, b"x", 0.1)
    with pytest.raises(TransportError):
        recv(bus, 0.1)
    assert time.monotonic() - t0 < 1.0


def test_a_burst_of_a_thousand_frames_arrives_complete_or_only_loses(link):
    # As fast as the link goes, with at most WINDOW frames in flight: receive buffers are
    # finite on every backend (a SocketCAN socket drops silently when its buffer is full).
    n, window = 1000, 64
    with link.open() as bus:
        _wait_for_peer(bus, link)
        got: list[can.Message] = []
        for i in range(n):
            send_frame(bus, i % 0x100, i.to_bytes(2, "little"), 0.1)
            while (m := recv(bus, 0.1 if i + 1 - len(got) > window else 0.0)) is not None:
                got.append(m)
                if i + 1 - len(got) <= window // 2:
                    break
        got += _collect(bus, n - len(got), 3.0 if link.reliable else 1.0)
    numbers = [int.from_bytes(m.data, "little") for m in got]
    if link.reliable:
        assert numbers == list(range(n))
    else:  # losses only: nothing duplicated, corrupted or invented
        assert len(set(numbers)) == len(numbers) and set(numbers) <= set(range(n))
        assert all(m.arbitration_id == (k % 0x100) + REPLY_OFFSET for m, k in zip(got, numbers))


def test_frames_paced_at_1khz_arrive_complete(link):
    # The rate the control loop runs at: no backend, udp_multicast included, may lose here.
    n, period = 300, 0.001
    with link.open() as bus:
        _wait_for_peer(bus, link)
        got: list[can.Message] = []
        t0 = time.perf_counter()
        for i in range(n):
            time.sleep(max(0.0, t0 + i * period - time.perf_counter()))
            send_frame(bus, 0x42, i.to_bytes(2, "little"), 0.1)
            while (m := recv(bus, 0.0)) is not None:
                got.append(m)
        got += _collect(bus, n - len(got))
    numbers = [int.from_bytes(m.data, "little") for m in got]
    assert (numbers if link.ordered else sorted(numbers)) == list(range(n))


@pytest.mark.parametrize("link", ["sma_local", "sma_local_process"], indirect=True)
def test_sma_local_at_1khz_for_3_seconds_loses_nothing(link):
    """The bench's own bus, for longer than the suite's 0.3 s: the rate of the loop."""
    n, period = 3000, 0.001
    with link.open() as bus:
        _wait_for_peer(bus, link)
        got: list[can.Message] = []
        t0 = time.perf_counter()
        for i in range(n):
            time.sleep(max(0.0, t0 + i * period - time.perf_counter()))
            send_frame(bus, 0x42, i.to_bytes(2, "little"), 0.1)
            while (m := recv(bus, 0.0)) is not None:
                got.append(m)
        got += _collect(bus, n - len(got))
        dropped = bus.tx_dropped
    assert [int.from_bytes(m.data, "little") for m in got] == list(range(n))
    assert dropped == 0
