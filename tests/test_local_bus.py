"""sma_local: the runtime directory and its checks, channel names, mesh semantics,
exclusive channels, isolation between channels."""
from __future__ import annotations

import os
import signal
import stat
import threading
import time

import can
import pytest

from drivers.transports.bus import BusConfig, open_bus
from drivers.errors import ConfigError, TransportError
from drivers.transports.local_dir import runtime_dir, unique_channel
from localbus_util import channel_dir, drain, members, msg, number, start_member

pytestmark = pytest.mark.usefixtures("no_leaked_buses")
ROOT = os.geteuid() == 0


@pytest.fixture
def rt(tmp_path, monkeypatch):
    """A runtime directory of this test's own."""
    path = tmp_path / "rt"
    monkeypatch.setenv("SMA_HIL_BUS_DIR", str(path))
    return path


def local(channel: str, **kw) -> can.BusABC:
    return can.Bus(interface="sma_local", channel=channel, **kw)


# -- runtime directory ------------------------------------------------------------------
def test_directories_are_created_private_and_the_member_file_is_named_by_pid(rt):
    with local("ch") as bus:
        for path in (rt, rt / "ch"):
            st = os.lstat(path)
            assert stat.S_ISDIR(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o700
            assert st.st_uid == os.geteuid()
        (name,) = members(str(rt / "ch"))
        assert name.startswith(f"{os.getpid()}-") and name.endswith(".sock")
        assert stat.S_ISSOCK(os.lstat(rt / "ch" / name).st_mode)
        assert channel_dir(bus) == str(rt / "ch")
    assert not (rt / "ch").exists(), "the last member removes the channel directory"
    assert rt.is_dir()


def test_runtime_dir_prefers_the_env_then_an_owned_xdg_dir_then_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_HIL_BUS_DIR", "/some/where")
    assert runtime_dir()[0] == "/some/where"
    monkeypatch.delenv("SMA_HIL_BUS_DIR")
    xdg = tmp_path / "xdg"
    xdg.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(xdg))
    assert runtime_dir()[0] == str(xdg / "sma-hil-bus")
    monkeypatch.setenv("XDG_RUNTIME_DIR", "relative/path")
    assert runtime_dir()[0] == f"/tmp/sma-hil-bus-{os.geteuid()}"
    if ROOT:  # an XDG_RUNTIME_DIR owned by someone else is not ours to use
        os.chown(xdg, 65534, 65534)
        monkeypatch.setenv("XDG_RUNTIME_DIR", str(xdg))
        assert runtime_dir()[0] == f"/tmp/sma-hil-bus-{os.geteuid()}"


def _refusal(path) -> str:
    with pytest.raises(can.CanInitializationError) as info:
        local("ch")
    assert str(path) in str(info.value)
    return str(info.value)


def test_a_symlinked_runtime_dir_is_refused(tmp_path, monkeypatch):
    real = tmp_path / "real"
    real.mkdir(mode=0o700)
    (tmp_path / "link").symlink_to(real)
    monkeypatch.setenv("SMA_HIL_BUS_DIR", str(tmp_path / "link"))
    assert "symbolic link" in _refusal(tmp_path / "link")
    assert list(real.iterdir()) == []


def test_a_runtime_dir_open_to_others_is_refused_and_left_as_it_is(rt):
    rt.mkdir(mode=0o700)
    os.chmod(rt, 0o755)
    assert "mode 0755" in _refusal(rt) and "group and other" in _refusal(rt)
    assert stat.S_IMODE(os.lstat(rt).st_mode) == 0o755 and list(rt.iterdir()) == []


def test_a_regular_file_or_a_missing_parent_is_refused(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("x")
    monkeypatch.setenv("SMA_HIL_BUS_DIR", str(tmp_path / "file"))
    assert "not a directory" in _refusal(tmp_path / "file")
    monkeypatch.setenv("SMA_HIL_BUS_DIR", str(tmp_path / "no" / "rt"))
    assert "parent directory does not exist" in _refusal(tmp_path / "no" / "rt")


@pytest.mark.skipif(not ROOT, reason="chown to another uid needs root")
def test_a_runtime_or_channel_dir_owned_by_another_uid_is_refused(rt):
    rt.mkdir(mode=0o700)
    os.chown(rt, 65534, 65534)
    assert "owned by uid 65534" in _refusal(rt)
    os.chown(rt, 0, 0)
    (rt / "ch").mkdir(mode=0o700)
    os.chown(rt / "ch", 65534, 65534)
    assert "owned by uid 65534" in _refusal(rt / "ch")


@pytest.mark.parametrize("name", ["", "../x", "a/b", "..", ".hidden", "-x", "x" * 65,
                                  "sp ace", "nul\0", 5, None])
def test_bad_channel_names_are_refused_naming_what_is_allowed(rt, name):
    with pytest.raises(can.CanInitializationError, match="letter or digit"):
        local(name)
    assert not rt.exists() or list(rt.iterdir()) == []
    if name is None:        # in a bench file: no channel means a private one per run
        assert BusConfig.from_table({"interface": "sma_local"}, "bench.toml").channel is None
        return
    with pytest.raises(ConfigError) as info:
        BusConfig.from_table({"interface": "sma_local", "channel": name}, "bench.toml")
    assert info.value.key == "bus.channel" and "A-Z a-z 0-9" in info.value.problem


def test_unique_channels_are_valid_and_distinct():
    names = {unique_channel("bench") for _ in range(200)}
    assert len(names) == 200
    assert all(n.startswith(f"bench-{os.getpid()}-") for n in names)


# -- mesh semantics ---------------------------------------------------------------------
def test_every_frame_reaches_every_other_member_once_and_never_its_sender(rt):
    with local("m") as a, local("m") as b, local("m") as c:
        for i, bus in enumerate((a, b, c)):
            bus.send(msg(i, fid=0x100 + i))
        got = {name: sorted(m.arbitration_id for m in drain(bus))
               for name, bus in (("a", a), ("b", b), ("c", c))}
    assert got == {"a": [0x101, 0x102], "b": [0x100, 0x102], "c": [0x100, 0x101]}


def test_queued_says_whether_a_recv_would_find_something(rt):
    with local("q") as a, local("q") as b:
        drain(a)                                  # b's hello, if any
        assert not a.queued() and a.recv(0) is None
        b.send(msg(1))
        deadline = time.monotonic() + 2.0
        while not a.queued() and time.monotonic() < deadline:
            time.sleep(0.001)
        assert a.queued() and a.recv(0).arbitration_id == msg(1).arbitration_id
        assert not a.queued()
    assert a.queued()                             # closed: let the recv say so


def test_a_frame_sent_right_after_a_peer_opened_reaches_it(rt):
    with local("j") as a:
        for i in range(30):
            with local("j") as b:
                a.send(msg(i))
                got = drain(b, 1, 1.0)
                assert [number(m) for m in got] == [i]


def test_a_recv_without_wait_finds_a_frame_from_a_peer_that_just_joined(rt):
    """``recv(0)`` returns what is queued, even on a link still to be accepted whose first
    record is the peer's hello: a drain must not leave the frame for a later call (the
    controller's drain before its first report did, and answered a report 10 ms old)."""
    with local("n") as a:
        for i in range(10):
            with local("n") as b:                 # the last one's link: gone, not a frame
                b.send(msg(i))                    # in a's kernel queue once send returns
                m = a.recv(0)
                assert m is not None and number(m) == i
                assert a.recv(0) is None


def test_receive_own_messages_hands_the_sender_its_frames_marked_tx(rt):
    with local("own", receive_own_messages=True) as a, local("own") as b:
        a.send(msg(7))
        (mine,) = drain(a, 1)
        (theirs,) = drain(b, 1)
    assert number(mine) == number(theirs) == 7
    assert mine.is_rx is False and theirs.is_rx is True


def test_classic_frames_with_both_id_kinds_are_carried_and_others_refused(rt):
    with local("k") as a, local("k") as b:
        a.send(can.Message(arbitration_id=0x1ABCDEF0, data=b"\x01", is_extended_id=True))
        a.send(can.Message(arbitration_id=0x7FF, data=bytes(range(8)), is_extended_id=False))
        a.send(can.Message(arbitration_id=0x0, data=b"", is_extended_id=False))
        got = [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.dlc) for m in drain(b, 3)]
        for bad in (can.Message(arbitration_id=1, is_remote_frame=True, dlc=2),
                    can.Message(arbitration_id=1, is_error_frame=True),
                    can.Message(arbitration_id=1, is_fd=True, data=bytes(12)),
                    can.Message(arbitration_id=0x800, is_extended_id=False, check=False),
                    can.Message(arbitration_id=1, data=bytes(9), check=False)):
            with pytest.raises(ValueError, match="sma_local"):
                a.send(bad)
        assert drain(b) == []
    assert got == [(0x1ABCDEF0, True, b"\x01", 1), (0x7FF, False, bytes(range(8)), 8),
                   (0, False, b"", 0)]


def test_timestamps_are_receive_times_and_never_decrease(rt):
    with local("t") as a, local("t") as b:
        before = time.time()
        for i in range(200):
            a.send(msg(i))
        got = drain(b, 200)
        after = time.time()
    stamps = [m.timestamp for m in got]
    assert len(got) == 200 and stamps == sorted(stamps)
    assert before <= stamps[0] and stamps[-1] <= after


def test_can_filters_pass_only_matching_frames(rt):
    with local("f", can_filters=[{"can_id": 0x120, "can_mask": 0x7F0}]) as a, local("f") as b:
        for fid in (0x11F, 0x120, 0x125, 0x12F, 0x130, 0x520):
            b.send(msg(fid, fid=fid))
        assert [m.arbitration_id for m in drain(a)] == [0x120, 0x125, 0x12F]


def test_nothing_blocks_and_a_shut_down_bus_raises(rt):
    bus = local("d")
    t0 = time.monotonic()
    assert bus.recv(0.05) is None
    assert time.monotonic() - t0 < 0.5
    fd = bus.fileno()
    assert fd >= 0
    bus.shutdown()
    bus.shutdown()
    assert bus.fileno() == -1
    with pytest.raises(can.CanOperationError, match="shut down"):
        bus.send(msg(1))
    with pytest.raises(can.CanOperationError, match="shut down"):
        bus.recv(0.1)
    assert not (rt / "d").exists()


def test_shutdown_from_another_thread_ends_a_receive_without_timeout(rt):
    bus = local("w")
    raised = []

    def wait_forever():
        try:
            bus.recv(None)
        except can.CanOperationError as err:
            raised.append(err)

    reader = threading.Thread(target=wait_forever, daemon=True)
    reader.start()
    time.sleep(0.1)
    bus.shutdown()
    reader.join(5.0)
    assert not reader.is_alive() and raised and "shut down" in str(raised[0])


def test_a_notifier_thread_and_a_sending_thread_share_one_bus(rt):
    """python-can's Notifier reads in a thread while the program sends in another."""
    with local("n") as a, local("n") as b:
        reader = can.BufferedReader()
        notifier = can.Notifier(a, [reader], timeout=0.05)
        at_a, at_b = [], []
        try:
            for i in range(500):
                a.send(msg(i))
                b.send(msg(i))
                at_b += drain(b, 1, 1.0)
                while (m := reader.get_message(0)) is not None:
                    at_a.append(m)
            end = time.monotonic() + 2.0
            while len(at_a) < 500 and time.monotonic() < end:
                if (m := reader.get_message(0.05)) is not None:
                    at_a.append(m)
        finally:
            notifier.stop()
    assert [number(m) for m in at_b] == list(range(500))   # sent while a reader ran
    # The reader thread can be starved of the GIL for longer than its queue lasts (278
    # frames at this unpaced rate): then frames are dropped *and counted*, never mixed up.
    numbers = [number(m) for m in at_a]
    assert numbers == sorted(set(numbers)) and len(numbers) + b.tx_dropped == 500


def test_detect_available_configs_lists_open_channels(rt):
    with local("visible"):
        found = can.detect_available_configs(interfaces=["sma_local"])
    assert {"interface": "sma_local", "channel": "visible"} in found


# -- exclusive and isolation -----------------------------------------------------------
def test_exclusive_refuses_a_live_channel_naming_its_pids(rt):
    child = start_member("x")
    try:
        with local("x"):
            with pytest.raises(can.CanInitializationError) as info:
                local("x", exclusive=True)
        text = str(info.value)
        assert "'x'" in text and str(child.pid) in text and str(os.getpid()) in text
        assert "exclusive=True" in text
        with pytest.raises(TransportError, match=f"in use by pid .*{child.pid}"):
            open_bus(BusConfig.from_table({"interface": "sma_local", "channel": "x",
                                           "kwargs": {"exclusive": True}}, "t"))
    finally:
        child.kill()
        child.wait()


def test_exclusive_takes_a_channel_with_only_stale_files_and_removes_them(rt):
    child = start_member("s")
    stale = members(str(rt / "s"))
    child.send_signal(signal.SIGKILL)
    child.wait()
    assert members(str(rt / "s")) == stale and len(stale) == 1   # left behind by SIGKILL
    with local("s", exclusive=True) as bus:
        assert stale[0] not in members(str(rt / "s"))
        assert bus.stale_removed == 1
        with local("s") as joiner:   # children of a launcher join as usual
            bus.send(msg(5))
            assert [number(m) for m in drain(joiner, 1)] == [5]


def test_three_channels_at_1khz_at_once_never_cross(rt):
    names = [unique_channel("iso") for _ in range(3)]
    pairs = [(local(n), local(n)) for n in names]
    n_frames, got = 1000, {}

    def run(k: int) -> None:
        tx, rx = pairs[k]
        t0, frames = time.perf_counter(), []
        for i in range(n_frames):
            time.sleep(max(0.0, t0 + i * 0.001 - time.perf_counter()))
            tx.send(msg(i, fid=0x10 + k))
            while (m := rx.recv(0)) is not None:
                frames.append(m)
        frames += drain(rx, n_frames - len(frames))
        frames += drain(rx)            # anything more would be from elsewhere
        got[k] = frames

    threads = [threading.Thread(target=run, args=(k,)) for k in range(3)]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
    finally:
        for tx, rx in pairs:
            tx.shutdown()
            rx.shutdown()
    for k in range(3):
        assert {m.arbitration_id for m in got[k]} == {0x10 + k}
        assert [number(m) for m in got[k]] == list(range(n_frames))


def test_a_short_receive_timeout_is_kept_to_well_under_a_millisecond():
    """recv(0.2 ms) on an idle bus returns after about 0.2 ms, not the 1 ms epoll_wait's
    millisecond timeout would round it to (which put a 1 kHz loop a tick late and bunched
    its reports).  Generous: the median of 50 under 0.9 ms on a loaded machine."""
    import statistics
    name = unique_channel("timeout")
    a, b = local(name), local(name)
    try:
        took = []
        for _ in range(50):
            t = time.perf_counter()
            assert b.recv(0.0002) is None
            took.append(time.perf_counter() - t)
        assert 0.0002 <= statistics.median(took) < 0.0009, statistics.median(took)
    finally:
        a.shutdown()
        b.shutdown()
