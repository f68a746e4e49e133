"""The trace (hil/outcome/trace.py): every frame handed to it is in the file, read back by
python-can's own reader; its writer is another process, so the loop never formats; a
writer that cannot start or dies is said, never a crash of the loop."""
import os
import signal
import time

import can
import pytest

from hil.outcome.trace import Trace

SUFFIXES = (".log", ".asc", ".blf", ".csv", ".trc")


def frames(n):
    rx = [can.Message(timestamp=1_700_000_000 + k * 1e-3, arbitration_id=0x110 + k % 3,
                      data=bytes((k + i) & 0xFF for i in range(k % 9)), is_extended_id=False)
          for k in range(n)]
    tx = [(0x120, bytes((k & 0xFF, 0xA5, 0x5A))) for k in range(n)]
    return rx, tx


@pytest.mark.parametrize("suffix", SUFFIXES)
@pytest.mark.parametrize("channel", ["bench-4242-abcdef0e", "bench-4242-12345678"])
def test_every_frame_handed_is_in_the_file(tmp_path, suffix, channel):
    # a channel ending in 8 digits broke BLF's 16-bit channel field (a CI failure)
    path = str(tmp_path / f"t{suffix}")
    rx, tx = frames(300)
    t = Trace(path, channel=channel)
    for m, (fid, data) in zip(rx, tx):
        t(m)
        t.sent(fid, data)
    t.close()
    assert (t.recorded, t.dropped, t.error) == (600, 0, None)
    got = list(can.LogReader(path))
    assert len(got) == 600
    got_rx = [(g.arbitration_id, bytes(g.data)) for g in got[0::2]]
    got_tx = [(g.arbitration_id, bytes(g.data)) for g in got[1::2]]
    assert got_rx == [(m.arbitration_id, bytes(m.data)) for m in rx]
    assert got_tx == tx
    if suffix in (".asc", ".blf"):              # formats that keep the direction
        assert all(g.is_rx for g in got[0::2]) and not any(g.is_rx for g in got[1::2])
    t.close()                                   # idempotent
    assert t.recorded == 600


def test_a_path_it_cannot_write_is_an_error_at_once(tmp_path):
    with pytest.raises(OSError, match="directory 'missing' on the way does not exist"):
        Trace(str(tmp_path / "missing" / "t.log"))
    with pytest.raises(OSError, match="no write support"):
        Trace(str(tmp_path / "t.xyz"))


def test_a_writer_that_dies_is_counted_and_said_never_raised(tmp_path):
    t = Trace(str(tmp_path / "t.log"))
    rx, _ = frames(10)
    for m in rx:
        t(m)
    os.kill(t._proc.pid, signal.SIGKILL)
    t._proc.wait()
    for m in rx:                                # EPIPE now: counted, the loop goes on
        t(m)
    assert t.dropped == 10
    t.close()
    assert t.error is not None and "exited -9" in t.error
    assert t.recorded < 20


def test_a_full_pipe_drops_instead_of_waiting(tmp_path, monkeypatch):
    t = Trace(str(tmp_path / "t.log"))
    os.kill(t._proc.pid, signal.SIGSTOP)        # the writer reads nothing
    try:
        start = time.monotonic()
        big = can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False)
        for _ in range(200_000):                # 4.4 MB: more than any pipe holds
            t(big)
        assert time.monotonic() - start < 5.0   # no write ever waited for the reader
        assert t.dropped > 0 and t.handed + t.dropped == 200_000
    finally:
        os.kill(t._proc.pid, signal.SIGCONT)
    t.close()
    assert t.error is None and t.recorded == t.handed


def test_a_writer_started_by_a_real_time_process_runs_at_the_ordinary_priority(tmp_path):
    """The console's agent (SCHED_FIFO) starts a trace on demand: its writer must not
    format frames at real-time priority."""
    prev = (os.sched_getscheduler(0), os.sched_getparam(0))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except PermissionError:
        pytest.skip("SCHED_FIFO not permitted here (CI runs as root)")
    try:
        t = Trace(str(tmp_path / "t.log"))      # READY comes after the writer's reset
    finally:
        os.sched_setscheduler(0, prev[0], prev[1])
    assert os.sched_getscheduler(t._proc.pid) == os.SCHED_OTHER
    t.close()
    assert t.error is None


def test_not_waiting_for_the_writer_loses_nothing_and_still_says_a_bad_path(tmp_path):
    start = time.monotonic()
    t = Trace(str(tmp_path / "t.log"), wait=False)
    assert time.monotonic() - start < 0.2                  # the writer's import is not waited for
    rx, _ = frames(50)
    for m in rx:
        t(m)
    t.close()
    assert (t.recorded, t.error) == (50, None) and len(list(can.LogReader(str(tmp_path / "t.log")))) == 50
    bad = Trace(str(tmp_path / "missing" / "t.log"), wait=False)
    bad.close()
    assert bad.error is not None and "does not exist" in bad.error and bad.recorded == 0
