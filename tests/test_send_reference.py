"""``sma-hil send-reference``: what reaches the bus (this test is the other node on the
channel and checks every frame with the protocol), and its bad inputs."""
import math
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from drivers.protocol import load_protocol

ROOT = Path(__file__).resolve().parent.parent
PROTO = load_protocol()
REF = PROTO.codec("Reference")


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "hil", "send-reference", *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60, **kw)


@pytest.fixture
def listener():
    """A node on a channel of its own, reading as frames come (receive times are read
    times on sma_local); yields (channel, frames()), every frame checked."""
    channel = f"ref-{uuid.uuid4().hex[:10]}"
    bus = can.Bus(interface="sma_local", channel=channel)
    rx = PROTO.dispatcher(["Reference"], counter_tolerance=0)
    got, errors, stop = [], [], threading.Event()

    def read():
        while not stop.is_set():
            m = bus.recv(0.05)
            if m is not None:
                try:
                    got.append((time.monotonic(), rx.dispatch(m)[1]))
                except Exception as err:           # a bad frame: E2E, length, range
                    errors.append(err)
    th = threading.Thread(target=read, daemon=True)
    th.start()

    def frames():
        time.sleep(0.2)
        assert errors == []
        return list(got)
    yield channel, frames
    stop.set()
    th.join()
    bus.shutdown()


def on(channel):
    return ("--set", f'bus.channel="{channel}"')


def test_once_sends_one_angle_frame(listener):
    channel, frames = listener
    r = cli("5", *on(channel), "--once")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("HELD: send Reference frames")
    (_, v), = frames()
    mode, angle, rate = v[2:]
    assert mode == 0 and angle == pytest.approx(math.radians(5), abs=1e-7) and rate == 0


def test_periodic_frames_keep_the_dbc_cycle_with_consecutive_counters(listener):
    channel, frames = listener
    r = cli("-3", *on(channel), "--duration", "0.3")
    assert r.returncode == 0, r.stderr
    got = frames()                                 # counter_tolerance 0: none lost either
    assert 25 <= len(got) <= 32, len(got)          # 0.3 s of 10 ms, and the first at t = 0
    gaps = sorted(b[0] - a[0] for a, b in zip(got, got[1:]))
    assert 0.005 < gaps[len(gaps) // 2] < 0.02     # the median gap, generous
    assert all(v[3] == pytest.approx(math.radians(-3), abs=1e-7) for _, v in got)


def test_a_ramp_climbs_at_its_rate_and_holds_at_the_benchs_limit(listener):
    channel, frames = listener
    r = cli("10", *on(channel), "--rate", "100", "--duration", "0.12")
    assert r.returncode == 0, r.stderr
    got = [v[2:] for _, v in frames()]
    for k, (mode, angle, rate) in enumerate(got):
        want = min(10 + 100 * 0.01 * k, 15.0)     # 1 deg per 10 ms frame, held at 15
        assert math.degrees(angle) == pytest.approx(want, abs=1e-5), k
        assert (mode, math.degrees(rate)) == ((1, pytest.approx(100, abs=0.2)) if want < 15 else (0, 0.0))
    assert len(got) >= 12 and got[-1][0] == 0


def test_interrupted_periodic_sending_exits_130(listener):
    channel, frames = listener
    p = subprocess.Popen([sys.executable, "-m", "hil", "send-reference", "2", *on(channel)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(3)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    assert out.startswith("INTERRUPTED") and len(frames()) > 10


@pytest.mark.parametrize("args, says", [
    (("20",), "reference.max_angle_deg = 15"),
    (("abc",), "DEG: abc"),
    (("5", "--period", "0.2"), "must be below reference.timeout_s"),
    (("5", "--rate", "600"), "reference.max_rate_deg_s = 500"),
    (("5", "--once", "--duration", "1"), "--once"),
])
def test_bad_input_is_one_line_and_exit_2(listener, args, says):
    channel, _ = listener
    r = cli(*args, *on(channel))
    assert r.returncode == 2 and says in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr


def test_no_channel_named_is_bad_input_and_an_empty_channel_is_not_held():
    r = cli("5")
    assert r.returncode == 2 and "bus.channel" in r.stderr
    r = cli("5", *on(f"nobody-{uuid.uuid4().hex[:8]}"), "--once")
    assert r.returncode == 1 and "nobody is on sma_local channel" in r.stderr
