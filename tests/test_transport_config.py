"""BusConfig validation, open_bus and the error translation of send_frame/recv."""
from __future__ import annotations

import json
import re
import time
import uuid

import can
import pytest

from drivers.transports.bus import STRICT, BusConfig, backend_options, open_bus, recv, send_frame
from drivers.errors import ConfigError, TransportError

pytestmark = pytest.mark.usefixtures("no_leaked_buses")


def test_a_valid_table_becomes_a_frozen_hashable_config():
    cfg = BusConfig.from_table({"interface": "udp_multicast", "channel": "239.74.163.2",
                                "bitrate": 1_000_000, "kwargs": {"port": 43113}}, "bench.toml")
    assert cfg == BusConfig("udp_multicast", "239.74.163.2", 1_000_000, (("port", 43113),))
    assert hash(cfg) == hash(BusConfig.from_table(
        {"interface": "udp_multicast", "channel": "239.74.163.2", "bitrate": 1_000_000,
         "kwargs": {"port": 43113}}, "other.toml"))
    with pytest.raises(AttributeError):
        cfg.channel = "x"  # type: ignore[misc]
    # udp_multicast takes no bitrate: kept for bus-load arithmetic, not passed on.
    assert cfg.bus_kwargs() == {"port": 43113}
    slcan = BusConfig.from_table({"interface": "slcan", "channel": "/dev/ttyACM0",
                                  "bitrate": 500_000}, "bench.toml")
    assert slcan.bus_kwargs() == {"bitrate": 500_000}


@pytest.mark.parametrize("table, key, problem", [
    ({"interface": "virtual", "baudrate": 1}, "bus.baudrate",
     r"unknown key; allowed: interface, channel, bitrate, kwargs \(backend options go in "),
    ({"interface": "virtul"}, "bus.interface", r"'virtul' is not a python-can interface; "
                                               r"allowed: .*sma_serial.*udp_multicast.*virtual"),
    ({}, "bus.interface", "None is not a python-can interface"),
    ({"interface": "virtual", "bitrate": 0}, "bus.bitrate", "positive integer"),
    ({"interface": "virtual", "bitrate": True}, "bus.bitrate", "positive integer"),
    ({"interface": "virtual", "channel": 1.5}, "bus.channel", "string or integer"),
    ({"interface": "virtual", "kwargs": 3}, "bus.kwargs", "table of backend options"),
    ({"interface": "virtual", "kwargs": {"channel": "x"}}, "bus.kwargs.channel",
     "set it as bus.channel"),
    ({"interface": "udp_multicast", "kwargs": {"prt": 1}}, "bus.kwargs.prt",
     "unknown option for interface 'udp_multicast'; allowed: can_filters, fd, hop_limit, "
     "port, receive_own_messages"),
    ({"interface": "sma_serial", "kwargs": {"baud": 1}}, "bus.kwargs.baud",
     "allowed: baudrate, can_filters, rtscts, write_timeout"),
    ({"interface": "sma_local", "channel": 3}, "bus.channel", "needs a channel name"),
    ({"interface": "sma_local", "channel": "b", "kwargs": {"port": 1}}, "bus.kwargs.port",
     "allowed: can_filters, exclusive, receive_own_messages"),
    ({"interface": "sma_local", "channel": "b", "kwargs": {"exclusive": "yes"}},
     "bus.kwargs.exclusive", "expected true or false"),
    ({"interface": "udp_multicast", "kwargs": {"port": 70000}}, "bus.kwargs.port",
     "70000: allowed 1..65535"),
])
def test_bad_tables_name_file_key_and_what_is_allowed(table, key, problem):
    with pytest.raises(ConfigError) as info:
        BusConfig.from_table(table, "bench.toml")
    assert (info.value.path, info.value.key) == ("bench.toml", key)
    assert re.search(problem, info.value.problem), info.value.problem


def test_vendor_backends_take_free_form_options():
    assert "pcan" not in STRICT and backend_options("pcan") is None
    cfg = BusConfig.from_table({"interface": "pcan", "channel": "PCAN_USBBUS1",
                                "kwargs": {"f_clock_mhz": 80}}, "bench.toml")
    assert cfg.bus_kwargs() == {"f_clock_mhz": 80}


def test_open_bus_gives_a_python_can_bus_and_ignores_can_conf(monkeypatch):
    # If python-can's config loading were on, this would make the bus hear itself.
    monkeypatch.setenv("CAN_CONFIG", json.dumps({"receive_own_messages": True}))
    with open_bus(BusConfig("virtual", f"cfg-{uuid.uuid4()}")) as bus:
        assert isinstance(bus, can.BusABC)
        send_frame(bus, 1, b"x", 0.1)
        assert recv(bus, 0.05) is None


@pytest.mark.parametrize("cfg, problem", [
    (BusConfig("socketcan", "vcan-missing"), "cannot open socketcan bus on 'vcan-missing'"),
    (BusConfig("sma_serial", "/dev/nonexistent"), "No such file"),
    (BusConfig("udp_multicast", "not-a-group"), "cannot open udp_multicast"),
    # bypassing from_table: python-can's bind() raises a bare OverflowError
    (BusConfig("udp_multicast", "239.74.163.2", kwargs=(("port", 70000),)),
     "port must be 0-65535"),
    (BusConfig("sma_local", "../x"), "cannot open sma_local .*letter or digit"),
])
def test_open_failures_are_transport_errors_with_the_cause_kept(cfg, problem):
    with pytest.raises(TransportError, match=problem) as info:
        open_bus(cfg)
    assert info.value.__cause__ is not None


def test_full_receive_queue_of_a_peer_is_a_transport_error_within_the_timeout():
    channel = f"full-{uuid.uuid4()}"
    with open_bus(BusConfig("virtual", channel)) as tx, \
            open_bus(BusConfig("virtual", channel, kwargs=(("rx_queue_size", 1),))):
        send_frame(tx, 1, b"1", 0.05)  # fills the silent peer's queue
        t0 = time.monotonic()
        with pytest.raises(TransportError, match="send failed"):
            send_frame(tx, 1, b"2", 0.05)
        assert time.monotonic() - t0 < 0.5


def test_helpers_refuse_unbounded_waits_and_non_classic_frames():
    with open_bus(BusConfig("virtual", f"h-{uuid.uuid4()}")) as bus:
        with pytest.raises(ValueError, match="nothing blocks forever"):
            recv(bus, None)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="nothing blocks forever"):
            send_frame(bus, 1, b"", None)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="at most 8 data bytes"):
            send_frame(bus, 1, bytes(9), 0.1)
