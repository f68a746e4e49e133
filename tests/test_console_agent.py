"""The console's bus agent in this process: its loop on python-can's in-process virtual bus,
commands put in as the UI's pipe would, its frames read back by a second node and checked
with the protocol; the scenario player alone."""
import json
import math
import os
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from drivers.protocol import load_protocol
from hil.bench import config
from hil.console.agent import Agent, Player
from hil.runtime.loops import StopFlag

BENCH = Path(__file__).resolve().parent.parent / "bench_configs"
PROTO = load_protocol()
REF, OP = PROTO.codec("Reference"), PROTO.codec("OperatorCommand")


@pytest.fixture
def agent(tmp_path):
    ch = uuid.uuid4().hex
    mine, peer = (can.Bus(interface="virtual", channel=ch) for _ in range(2))
    r, w = os.pipe()
    a = Agent(config.load(BENCH / "virtual_rig.toml"), mine, PROTO, w)
    stop = StopFlag()
    th = threading.Thread(target=a.run, args=(stop, None), daemon=True)
    th.start()
    got, rx = [], PROTO.dispatcher()          # counters of its own: every frame checked

    def frames(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = peer.recv(0.01)
            if m is not None:
                got.append((time.monotonic(), m.arbitration_id, rx.dispatch(m)[1]))
        return got
    yield a, frames, peer, r
    stop.set = True
    th.join(5)
    for b in (mine, peer):
        b.shutdown()
    os.close(r)
    os.close(w)


def snaps(fd):
    os.set_blocking(fd, False)
    try:
        data = os.read(fd, 1 << 20).decode()
    except BlockingIOError:
        return []
    return [json.loads(x) for x in data.splitlines() if x]


def test_a_setpoint_is_sent_every_10_ms_and_stops_when_asked(agent):
    a, frames, _, fd = agent
    a.commands.put({"op": "setpoint", "deg": 7.5})
    got = frames(0.5)
    refs = [(t, v) for t, f, v in got if f == REF.frame_id]
    assert 40 <= len(refs) <= 52, len(refs)                     # 0.5 s of 10 ms, generous
    assert all(v[2] == 0 and abs(math.degrees(v[3]) - 7.5) < 1e-5 for _, v in refs)
    a.commands.put({"op": "setpoint", "deg": None})
    time.sleep(0.05)
    n = len([1 for _, f, _ in frames(0.3) if f == REF.frame_id])
    assert n <= len(refs) + 6                                    # at most the ones in flight
    s = snaps(fd)
    assert s and s[-1]["type"] == "snap" and s[-1]["sending"]["mode"] is None


def test_a_stop_is_resent_until_acknowledged_and_said_unacknowledged_after_half_a_second(agent):
    a, frames, _, fd = agent
    a.commands.put({"op": "stop", "t_ns": time.monotonic_ns()})
    got = frames(0.8)                                            # nobody answers it here
    stops = [t for t, f, v in got if f == OP.frame_id and v[2] == 3]
    assert 20 <= len(stops) <= 27, len(stops)                    # every 20 ms for 0.5 s
    msgs = snaps(fd)
    assert any(m["type"] == "stop_unacknowledged" for m in msgs)
    assert msgs[-1]["stop"]["ack_ms"] is None and msgs[-1]["stop"]["key_ms"] >= 0


def test_operator_commands_go_out_once_each(agent):
    a, frames, _, _ = agent
    for op in ("arm", "disarm", "clear"):
        a.commands.put({"op": op})
    got = [v[2] for _, f, v in frames(0.3) if f == OP.frame_id]
    assert got == [1, 2, 4]


def test_record_writes_what_the_agent_reads_and_sends(agent, tmp_path):
    a, frames, peer, _ = agent
    path = tmp_path / "t.log"
    a.commands.put({"op": "record", "path": str(path)})
    time.sleep(0.1)
    tx = PROTO.sender("EncoderReport")
    for k in range(20):
        peer.send(can.Message(arbitration_id=0x110, is_extended_id=False,
                              data=tx.encode((k, 0.0, 0.0))))
    a.commands.put({"op": "setpoint", "deg": 1.0})
    frames(0.2)
    a.commands.put({"op": "record", "path": None})
    time.sleep(0.2)
    lines = path.read_text().splitlines()
    assert sum(" 110#" in x for x in lines) == 20
    assert sum(" 160#" in x for x in lines) >= 10


def test_the_player_plays_the_sine_with_its_rate_once_then_returns_to_the_setpoint():
    p = Player(config.load(BENCH / "paper_sine_10hz.toml", ['reference.max_angle_deg=10.0']))
    assert p.playable() is None
    p.setpoint_deg = 2.0
    p.scenario_t0 = 0
    w, amp = 2 * math.pi * 10.0, math.radians(7.0)
    for t in (0.0, 0.013, 0.25, 0.49):
        mode, angle, rate = p.frame(int(t * 1e9))
        assert mode == 1 and angle == pytest.approx(amp * math.sin(w * t), abs=1e-12)
        assert rate == pytest.approx(amp * w * math.cos(w * t), abs=1e-9)
    assert p.frame(int(0.51 * 1e9)) == (0, math.radians(2.0), 0.0)     # duration 0.5 s: done
    assert p.scenario_t0 is None


def test_a_scenario_beyond_the_reference_limits_is_not_played():
    p = Player(config.load(BENCH / "paper_sine_10hz.toml", ['reference.max_angle_deg=5.0']))
    assert "reaches 7 deg" in p.playable()
    p = Player(config.load(BENCH / "virtual_rig.toml"))
    assert p.playable() is None and p.frame(0) is None                  # nothing to send


def test_a_scenario_whose_rate_the_controller_would_refuse_is_not_played():
    # the oracle is the controller's own reference: would it take the frames at all?
    from hil.bench import build
    cfg = config.load(BENCH / "paper_sine_10hz.toml", ["scenario.freq_Hz=20.0"])
    ref = build.bus_reference(cfg)
    p = Player(cfg)
    p.scenario_t0 = 0
    assert not ref.frame(*p.frame(0))             # the controller refuses the first frame
    assert "rate reaches" in p.playable() and "reference.max_rate_deg_s" in p.playable()
    cfg = config.load(BENCH / "paper_sine_10hz.toml")
    p = Player(cfg)
    p.scenario_t0 = 0
    assert build.bus_reference(cfg).frame(*p.frame(0)) and p.playable() is None
