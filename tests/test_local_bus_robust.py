"""sma_local under abuse: garbage records, floods, stalled and killed members, fuzzing.

The oracles are the documented wire format (tests/localbus_util.py's own reference) and
what the OS shows (the channel directory's listing, /proc/<pid>/status)."""
from __future__ import annotations

import os
import random
import signal
import socket
import struct
import time

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.transports.local_wire import BAD, FRAME, HELLO, parse_record
from localbus_util import (channel_dir, deadline, drain, members, msg, number, raw_link,
                           ref_frame, ref_hello, ref_record, start_member)

pytestmark = pytest.mark.usefixtures("no_leaked_buses")


@pytest.fixture
def rt(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_HIL_BUS_DIR", str(tmp_path / "rt"))
    return tmp_path / "rt"


def local(channel: str, **kw) -> can.BusABC:
    return can.Bus(interface="sma_local", channel=channel, **kw)


def _bad_records() -> list[bytes]:
    """Every size from 0 to 40 bytes and a 100 kB one, plus each documented rule broken
    once in a 16-byte record; none of them is a valid frame by the reference."""
    rng = random.Random(3)
    good = ref_record(0x123, b"\x01\x02")
    out = [bytes(rng.randrange(256) for _ in range(n)) for n in range(41)] + [bytes(100_000)]
    out[16] = b"\x00" * 16
    broken = {0: 0x00, 1: 0x20}                        # magic, version
    out += [good[:i] + bytes([v]) + good[i + 1:] for i, v in broken.items()]
    out += [good[:1] + b"\x17" + good[2:],             # kind 7
            good[:2] + b"\x02" + good[3:],             # flags: remote bit
            good[:3] + b"\x09" + good[4:],             # dlc 9
            ref_record(0x800, b""),                    # 12-bit ID without the extended flag
            ref_record(0x2000_0000, b"", extended=True),
            good[:12] + b"\x01" + good[13:],           # non-zero padding
            bytes([0x5A, 0x11, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])]  # late hello
    assert all(ref_frame(r) is None for r in out)
    return out


def test_garbage_of_every_size_is_counted_and_valid_frames_keep_coming(rt):
    with local("g") as bus, local("g") as sender:
        link = raw_link(bus.socket_path)
        link.send(ref_record(0x010, b"first"))          # a raw client needs no hello
        bad = _bad_records()
        for i, rec in enumerate(bad):
            link.send(rec)
            sender.send(msg(i))
        got = drain(bus, len(bad) + 1)
        assert drain(bus) == []
        link.close()
        errors = dict(bus.rx_errors)
    raw = [m for m in got if m.arbitration_id == 0x010]
    assert [bytes(m.data) for m in raw] == [b"first"]
    assert [number(m) for m in got if m.arbitration_id == 0x42] == list(range(len(bad)))
    assert sum(errors.values()) == len(bad)
    assert set(errors) == {"size", "magic", "version", "kind", "flags", "dlc", "id",
                           "padding", "hello"}
    assert errors["size"] == 41      # sizes 0..40 but 16, and 100 kB


def test_only_seqpacket_clients_can_talk_to_a_member(rt):
    with local("t") as bus:
        path = bus.socket_path
        for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
            with socket.socket(socket.AF_UNIX, kind) as s, pytest.raises(OSError):
                s.connect(path)
                s.send(ref_record(1, b"x"))
        assert bus.recv(0.05) is None


def test_a_flood_into_a_stalled_member_never_blocks_and_stays_bounded(rt):
    n = 100_000
    with local("fl") as stalled, local("fl") as healthy, local("fl") as tx, deadline(60):
        worst, t0 = 0.0, time.perf_counter()
        for i in range(n):
            t = time.perf_counter()
            tx.send(msg(i))
            worst = max(worst, time.perf_counter() - t)
            if i % 50 == 49:                 # the healthy member keeps up in bursts
                drain(healthy, 50, 2.0)
        total = time.perf_counter() - t0
        drained = drain(stalled, n, 5.0)
        dropped = tx.tx_dropped
    k = len(drained)
    # delivered: exactly the first k frames, in order; everything after was dropped and
    # counted; k is a few hundred (the per-peer queue), not the flood
    assert [number(m) for m in drained] == list(range(k))
    assert 64 <= k <= 1000 and k + dropped == n
    assert worst < 0.5 and total < 60, (worst, total)


def _rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def test_a_flooded_process_does_not_grow(rt):
    child = start_member("mem")
    try:
        before = _rss_kb(child.pid)
        with local("mem") as tx, deadline(60):
            for i in range(50_000):
                tx.send(msg(i))
            assert tx.tx_dropped >= 50_000 - 1000
        after = _rss_kb(child.pid)
    finally:
        child.kill()
        child.wait()
    assert after - before < 2048, (before, after)   # nothing buffered in user space


@pytest.mark.parametrize("order", ["killed_joined_last", "killed_joined_first"])
def test_a_killed_member_costs_nothing_and_its_file_is_removed(rt, order):
    first = start_member("k") if order == "killed_joined_first" else None
    with local("k") as bus, local("k") as other:
        child = first or start_member("k")
        path = channel_dir(bus)
        dead = [n for n in members(path) if n.startswith(f"{child.pid}-")]
        assert len(dead) == 1
        child.send_signal(signal.SIGKILL)
        child.wait()
        assert dead[0] in members(path)                 # SIGKILL leaves the file
        for i in range(20):
            with deadline(5):
                bus.send(msg(i))                        # no error, no wait
            bus.recv(0.01)
        assert [number(m) for m in drain(other, 20)] == list(range(20))
        assert dead[0] not in members(path)
        assert bus.stale_removed + other.stale_removed == 1


def test_an_opener_removes_stale_files_of_a_channel_nobody_is_on(rt):
    children = [start_member("st") for _ in range(3)]
    for c in children:
        c.send_signal(signal.SIGKILL)
        c.wait()
    assert len(members(str(rt / "st"))) == 3
    with local("st") as bus:
        assert bus.stale_removed == 3
        assert members(str(rt / "st")) == [os.path.basename(bus.socket_path)]
    assert not (rt / "st").exists()


# -- fuzzing ---------------------------------------------------------------------------
def _near_valid():
    """Records built field by field around the valid ones: every rule at its boundary."""
    return st.builds(lambda m, vk, f, d, i, data: struct.pack("<BBBBI8s", m, vk, f, d, i, data),
                     st.sampled_from([0x5A, 0x5A, 0x5A, 0x00, 0xA5]),
                     st.sampled_from([0x10, 0x10, 0x11, 0x20, 0x12, 0x00]),
                     st.sampled_from([0, 0, 1, 2, 0x80]), st.integers(0, 12),
                     st.sampled_from([0, 1, 0x7FF, 0x800, 0x1FFFFFFF, 0x20000000, 2**32 - 1]),
                     st.binary(min_size=8, max_size=8) | st.just(bytes(8)))


RECORDS = st.binary(max_size=40) | _near_valid()


@settings(max_examples=3000, deadline=None)
@given(RECORDS)
def test_the_parser_accepts_exactly_the_documented_records(rec):
    kind, value = parse_record(rec)                   # never raises
    want = ref_frame(rec)
    if want is not None:
        assert (kind, value) == (FRAME, want)
    elif ref_hello(rec):
        assert kind == HELLO and value[0] == int.from_bytes(rec[4:8], "little")
    else:
        assert kind == BAD and isinstance(value, str)


def test_the_receive_path_delivers_exactly_the_valid_records(rt):
    """Arbitrary records on a raw connection: the bus delivers the valid frames, in
    order, counts every other record once (a hello only counts when not first), and
    never raises."""
    with local("fz") as bus:
        path = bus.socket_path
        sentinel = ref_record(0x7FE, b"end")

        @settings(max_examples=150, deadline=None,
                  suppress_health_check=[HealthCheck.too_slow])
        @given(st.lists(RECORDS, max_size=30))
        def check(records):
            before = bus.rx_malformed
            with raw_link(path) as link:
                for rec in records:
                    link.send(rec)
                link.send(sentinel)
                got = []
                while not got or got[-1].arbitration_id != 0x7FE:
                    m = bus.recv(2.0)
                    assert m is not None, "the sentinel never came"
                    got.append(m)
            frames = [ref_frame(r) for r in records]
            want = [f for f in frames if f is not None]
            hello_first = bool(records) and ref_hello(records[0])
            bad = sum(f is None for f in frames) - hello_first
            assert [(m.arbitration_id, m.is_extended_id, bytes(m.data))
                    for m in got[:-1]] == want
            assert bus.rx_malformed - before == bad

        check()


def test_opening_any_channel_removes_channels_left_by_killed_processes(rt):
    dead = start_member("dead-bench")
    dead.send_signal(signal.SIGKILL)
    dead.wait()
    assert len(members(str(rt / "dead-bench"))) == 1          # left behind by SIGKILL
    with local("live-bench") as live:
        assert not (rt / "dead-bench").exists()               # swept: only a dead file in it
        assert live.stale_removed == 1
        with local("another"):                                # a live channel is not swept
            assert members(str(rt / "live-bench")) == [os.path.basename(live.socket_path)]
        with local("live-bench") as joiner:
            joiner.send(msg(3))
            assert [number(m) for m in drain(live, 1)] == [3]
        assert live.peers_refused == 0
