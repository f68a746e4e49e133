"""sma_udp_loopback: udp_multicast's datagrams kept on the host, malformed input counted."""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys

import can
import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import free_udp_port
from drivers.transports.bus import BusConfig
from drivers.errors import ConfigError
from localbus_util import drain, msg, number

pytestmark = pytest.mark.usefixtures("no_leaked_buses")
GROUP = "239.74.163.2"


def loop(port: int, **kw) -> can.BusABC:
    return can.Bus(interface="sma_udp_loopback", channel=GROUP, port=port, **kw)


def _to_group(port: int, payload: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
        s.sendto(payload, (GROUP, port))


def test_frames_flow_and_a_bus_does_not_hear_itself_unless_asked():
    port = free_udp_port()
    with loop(port) as a, loop(port) as b, loop(port, receive_own_messages=True) as c:
        a.send(msg(1))
        c.send(msg(2))
        assert sorted(number(m) for m in drain(b)) == [1, 2]
        assert [number(m) for m in drain(a)] == [2]
        own = {number(m): m.is_rx for m in drain(c)}
    assert own == {1: True, 2: False}


def test_malformed_datagrams_are_counted_and_never_raised():
    port = free_udp_port()
    fd_frame = msgpack.packb({"arbitration_id": 1, "is_fd": True, "data": bytes(12)})
    junk = [b"", b"\x01\x02\x03\x04\x05", b"\xc1", msgpack.packb([1, 2]),
            msgpack.packb({"no_such_field": 1}), msgpack.packb({"arbitration_id": -1}),
            msgpack.packb({"arbitration_id": 1, "dlc": 9, "data": bytes(9)}),
            fd_frame, bytes(5000)]
    with loop(port, fd=False) as rx, loop(port) as tx:
        for i, payload in enumerate(junk):
            _to_group(port, payload)
            tx.send(msg(i))
        got = [number(m) for m in drain(rx)]
        errors = dict(rx.rx_errors)
    assert got == list(range(len(junk)))
    assert errors == {"unpack": 7, "fd": 1, "size": 1}


def test_unicast_junk_to_the_port_never_reaches_the_bus():
    port = free_udp_port()
    with loop(port) as rx:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"\x01\x02\x03\x04\x05", ("127.0.0.1", port))
        assert rx.recv(0.2) is None and rx.rx_malformed == 0


def test_stock_udp_multicast_dies_of_one_short_datagram():
    """The finding of docs/bus.md, python-can 4.6.1: why this bus exists.  If python-can
    fixes it, this fails: update docs/bus.md."""
    port = free_udp_port()
    with can.Bus(interface="udp_multicast", channel=GROUP, port=port, hop_limit=0) as stock:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"\x01\x02\x03\x04\x05", ("127.0.0.1", port))
        with pytest.raises(can.CanOperationError, match="could not unpack"):
            stock.recv(1.0)


@pytest.mark.parametrize("kw, problem", [({"port": 70000}, "port 70000: allowed 1..65535"),
                                         ({"port": 0}, "allowed 1..65535"),
                                         ({"channel": "127.0.0.1"}, "not an IPv4 multicast"),
                                         ({"channel": "ff15::1"}, "IPv4 multicast group")])
def test_bad_ports_and_groups_are_refused(kw, problem):
    # ignore_config as open_bus does: python-can's config loading would reject port 70000
    # with its own ValueError first (and never checks it with ignore_config=True)
    with pytest.raises(can.CanInitializationError, match=problem):
        can.Bus(interface="sma_udp_loopback", ignore_config=True, **{"channel": GROUP, **kw})


@pytest.mark.parametrize("iface", ["udp_multicast", "sma_udp_loopback"])
@pytest.mark.parametrize("port", [0, 70000, -1, True, "43113"])
def test_bench_files_with_bad_ports_are_config_errors(iface, port):
    with pytest.raises(ConfigError) as info:
        BusConfig.from_table({"interface": iface, "channel": GROUP, "kwargs": {"port": port}},
                             "bench.toml")
    assert info.value.key == "bus.kwargs.port" and "1..65535" in info.value.problem


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=200) | st.builds(msgpack.packb, st.dictionaries(
    st.sampled_from(["arbitration_id", "data", "dlc", "is_fd", "is_extended_id", "channel",
                     "is_remote_frame", "x"]),
    st.one_of(st.integers(-5, 2**30), st.binary(max_size=70), st.booleans(), st.none()))))
def test_any_datagram_is_a_frame_or_one_count(payload):
    bus = can.Bus(interface="sma_udp_loopback", channel=GROUP, port=free_udp_port(), fd=False)
    try:
        before = bus.rx_malformed
        got = bus._decode(payload, ("127.0.0.1", 1))     # the receive path after recvfrom
        assert (got is None) == (bus.rx_malformed == before + 1)
        if got is not None:
            assert not got.is_fd and len(got.data) <= 8
    finally:
        bus.shutdown()


def _netns_reason() -> str | None:
    if os.geteuid() != 0:
        return "needs root for a network namespace (unshare -n)"
    if not (shutil.which("unshare") and shutil.which("ip")):
        return "needs unshare (util-linux) and ip (iproute2)"
    probe = subprocess.run(["unshare", "-n", "ip", "link", "add", "t0", "type", "veth",
                            "peer", "name", "t1"], capture_output=True, text=True)
    return None if probe.returncode == 0 else f"no veth in a netns: {probe.stderr.strip()}"


def _leak(bus: str) -> dict:
    run = subprocess.run([sys.executable, "-m", "drivers.transports.udp_leak_check", "--netns", "--json",
                          "--bus", bus, "--seconds", "1"], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.splitlines()[-1])


def test_nothing_reaches_the_lan_while_stock_udp_multicast_floods_it():
    reason = _netns_reason()
    if reason:
        pytest.skip(reason)
    ours, stock, local = _leak("sma_udp_loopback"), _leak("udp_multicast"), _leak("sma_local")
    assert stock["tx_packets"]["lan0"] >= stock["sent"] == 1000   # the count sees a leak
    for r in (ours, local):
        assert r["sent"] == r["received"] == 1000
        assert r["tx_packets"]["lan0"] == 0, r
