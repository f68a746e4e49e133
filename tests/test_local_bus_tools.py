"""python-can's own tools attach to an sma_local channel as ordinary members.

python-can 4.6.1's ``can.logger`` takes the bus from ``-i``/``-c`` and backend options
from ``--bus-kwargs key=value`` (a bare ``--key=value`` goes to the log *writer*, not the
bus).  The viewer and cantools' monitor are checked by hand (docs/bus.md)."""
from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time

import can
import pytest

from drivers.transports.local_dir import unique_channel
from localbus_util import drain

pytestmark = pytest.mark.usefixtures("no_leaked_buses")


@pytest.fixture
def rt(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_HIL_BUS_DIR", str(tmp_path / "rt"))  # children inherit it
    return tmp_path / "rt"


def _logger(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "can.logger", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})  # lines as printed


def _wait_started(proc: subprocess.Popen) -> None:
    """can.logger prints "Connected to LocalBus: ..." once its bus is open, then
    "Can Logger (Started on ...)" just before its receive loop (and its Ctrl-C handler).
    Lines are read in a thread: select() cannot see what readline() already buffered."""
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in iter(proc.stdout.readline, "")],
                     daemon=True).start()
    seen = []
    while not (seen and seen[-1].startswith("Can Logger (Started")):
        try:
            seen.append(lines.get(timeout=20.0))
        except queue.Empty:
            pytest.fail(f"can.logger did not report its start: {seen} "
                        f"{proc.stderr.read()[-1500:] if proc.poll() is not None else ''}")
    assert any(x.startswith("Connected to LocalBus") for x in seen), seen


def test_can_logger_records_what_members_send(rt, tmp_path):
    channel = unique_channel("log")
    out = tmp_path / "out.log"
    proc = _logger("-i", "sma_local", "-c", channel, "-f", str(out))
    try:
        _wait_started(proc)
        sent = [can.Message(arbitration_id=0x100 + i, data=bytes([i] * (i % 9)),
                            is_extended_id=False) for i in range(30)]
        sent.append(can.Message(arbitration_id=0x1ABCDE, data=b"ext", is_extended_id=True))
        with can.Bus(interface="sma_local", channel=channel) as bus, \
                can.Bus(interface="sma_local", channel=channel) as check:
            for m in sent:
                bus.send(m)
            assert len(drain(check, len(sent))) == len(sent)   # delivered
        time.sleep(1.0)   # the logger's loop takes them in microseconds; then stop it
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 0, proc.stderr.read()[-1500:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    logged = [(m.arbitration_id, m.is_extended_id, bytes(m.data))
              for m in can.LogReader(str(out))]
    assert logged == [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent]


def test_can_logger_passes_bus_kwargs_exclusive_refuses_a_live_channel(rt, tmp_path):
    channel = unique_channel("logx")
    with can.Bus(interface="sma_local", channel=channel):
        proc = _logger("-i", "sma_local", "-c", channel, "--bus-kwargs", "exclusive=True",
                       "-f", str(tmp_path / "x.log"))
        try:
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode != 0
    assert "in use by pid" in err and "exclusive=True" in err
