"""Faults injected into a running rig (hil.nodes.rig_control): the live fault lists, the
control channel's commands on a pipe, the loop's control hook, and the real child."""
import json
import os
import random
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from drivers.transports.bus import claim
from drivers.errors import ConfigError
from drivers.protocol import load_protocol
from hil.bench import assembly
from hil.bench import config
from hil.measure.timing_stats import HIST_REL_ERROR, LatencyRecorder
from hil.nodes.faults import FaultClock, FaultyBus, parse
from hil.nodes.rig_control import LiveFaults, StdinControl
from hil.runtime.clock import SimClock
from hil.runtime.loops import StopFlag, run_rig
from hil.runtime.rigproc import RigProcess, RunDir

ROOT = Path(__file__).resolve().parent.parent
BENCH = str(ROOT / "bench_configs" / "virtual_rig.toml")
CFG = config.load(BENCH)
PROTO = load_protocol()
MS = 1_000_000
REPORT = PROTO.codec("EncoderReport").frame_id


@pytest.fixture
def rig():
    """A rig node on a virtual bus, its scenario started at t = 0, and a listener."""
    ch = uuid.uuid4().hex
    inner, listener = (can.Bus(interface="virtual", channel=ch) for _ in range(2))
    clock = FaultClock()
    bus = FaultyBus(inner, (), clock, PROTO)
    node = assembly.rig_node(CFG, PROTO, assembly.send_port(bus), fault_clock=clock)
    node.hw.start(0)
    yield node, LiveFaults(node, bus), bus, listener
    bus.shutdown()
    listener.shutdown()


def reports_at(node, listener, ticks_ms):
    """Tick the rig at these times (ms); the times at which an EncoderReport went out."""
    out = []
    for t in ticks_ms:
        node.tick(t * MS)
        while (m := listener.recv(0)) is not None:
            if m.arbitration_id == REPORT:
                out.append(t)
    return out


def test_a_live_fault_starts_from_now_and_ends_when_ended(rig):
    node, live, _bus, listener = rig
    assert reports_at(node, listener, range(0, 50)) == list(range(0, 50))
    n, start_ns = live.add(parse("sensor_dropout@0.005+1.0"), 50 * MS)
    assert start_ns == 55 * MS                          # 5 ms after it was added
    sent = reports_at(node, listener, range(50, 80))
    assert sent == list(range(50, 55))                  # none from 55 ms on
    assert live.end(n, 80 * MS) == 80 * MS
    assert reports_at(node, listener, range(80, 90)) == list(range(80, 90))
    assert not live.live
    assert [f.duration_s for f in node.hw.faults.faults] == [pytest.approx(0.025)]  # 55 .. 80 ms


def test_ending_a_fault_before_it_starts_means_it_never_starts(rig):
    node, live, _bus, listener = rig
    n, _ = live.add(parse("sensor_dropout@0.02+1.0"), 0)
    live.end(n, 10 * MS)
    assert node.hw.faults.faults == []
    assert reports_at(node, listener, range(0, 40)) == list(range(0, 40))


def test_bus_faults_go_to_the_bus_wrapper_and_process_faults_are_refused(rig):
    node, live, bus, listener = rig
    live.add(parse("burst_drop@0+0.01"), 0)            # to_controller: what the rig sends
    assert [f.kind for f in bus.faults] == ["burst_drop"] and not node.hw.faults.faults
    assert reports_at(node, listener, range(0, 20)) == list(range(10, 20))
    with pytest.raises(ConfigError, match="process faults"):
        live.add(parse("rig_killed@0+1"), 0)
    with pytest.raises(ConfigError, match="no live fault 7"):
        live.end(7, 0)


def test_before_the_scenario_starts_a_fault_counts_from_its_start():
    ch = uuid.uuid4().hex
    inner = can.Bus(interface="virtual", channel=ch)
    clock = FaultClock()
    bus = FaultyBus(inner, (), clock, PROTO)
    node = assembly.rig_node(CFG, PROTO, assembly.send_port(bus), fault_clock=clock)
    try:
        n, start = LiveFaults(node, bus).add(parse("sensor_dropout@0.01+0.02"), 500 * MS)
        assert start is None                            # pending: no command applied yet
        assert node.hw.faults.faults[0].start_s == 0.01   # scenario time
    finally:
        bus.shutdown()


def test_the_control_channel_answers_each_line_and_ends_on_end_of_file(rig, tmp_path):
    node, live, _bus, _listener = rig
    r, w = os.pipe()
    out = open(tmp_path / "answers", "w+")
    ctl = StdinControl(live, fd=r, out=out)
    try:
        assert ctl.poll(0) is None                      # nothing sent: one empty read
        os.write(w, b"fault sensor_dropout@0.1+0.5\nclear 1\nstats\nfault nope\nhello\nclear x\n")
        assert ctl.poll(3 * MS) is None
        out.seek(0)
        answers = out.read().splitlines()
        assert answers[0] == f"OK 1 {103 * MS}"
        assert answers[1] == f"OK 1 {3 * MS}"
        assert answers[2].startswith("OK {")
        stats = json.loads(answers[2][3:])
        assert stats["latency_us"]["count"] == 0 and stats["rig_ticks"] == node.ticks
        assert answers[3].startswith("ERR --fault: nope")
        assert answers[4].startswith("ERR unknown command 'hello'")
        assert answers[5].startswith("ERR clear: x")
        os.write(w, b"clear ")                          # half a line: kept for the next poll
        assert ctl.poll(4 * MS) is None
        os.close(w)
        w = None
        assert ctl.poll(5 * MS) == "the control channel was closed"
    finally:
        os.close(r)
        if w is not None:
            os.close(w)
        out.close()


def test_the_rig_loop_reads_its_control_channel_every_10_ms():
    class Node:                          # hil.runtime.loops.RigLoopNode
        period_ns = MS

        def handle(self, msg, now_ns):
            pass

        def measure(self, now_ns, drained_ns=None):
            pass

        def publish(self, sent_ns):
            pass

    class Quiet:
        def recv(self, timeout=None):
            return None

    calls = []

    def control(now_ns):
        calls.append(now_ns)
        return "asked to stop" if len(calls) == 5 else None

    clock = SimClock()
    sched = run_rig(Node(), Quiet(), clock, StopFlag(), duration_s=1.0, control=control)
    assert sched.ended == "asked to stop"
    assert np.diff(calls).tolist() == [10 * MS] * 4


def test_histogram_summary_agrees_with_the_exact_percentiles():
    rng = random.Random(5)
    rec = LatencyRecorder(capacity=1 << 16)
    values = [int(rng.lognormvariate(12, 0.5)) for _ in range(20_000)]
    for v in values:
        rec.record(v)
    h, exact = rec.histogram_summary(), np.percentile(values, [50, 99, 99.9])
    for key, want in zip(("p50_us", "p99_us", "p99_9_us"), exact):
        assert abs(h[key] * 1e3 - want) <= 2 * HIST_REL_ERROR * want, (key, h[key], want)
    assert h["max_us"] == max(values) / 1e3 and h["count"] == len(values)
    assert LatencyRecorder(8).histogram_summary()["p50_us"] is None


def test_the_rig_child_takes_faults_on_its_control_channel():
    """The real ``sma-hil rig --control-stdin``: commands answered, a bad one refused,
    the answers' times on this process's monotonic clock."""
    import time
    bus, sets = claim(CFG.bus)
    with RunDir() as work:
        rig = RigProcess(BENCH, work, 60.0, [a for o in sets for a in ("--set", o)],
                         silence_exit_s=60.0, control=True)
        try:
            ok, n, start = rig.command("fault burst_drop@0.2+0.1:to_rig").split()
            after = time.monotonic_ns()
            assert ok == "OK" and n == "1" and start == "-1"   # no controller: pending
            assert rig.command("fault rig_killed@0+1").startswith("ERR ")
            ok, n, end = rig.command("clear 1").split()
            assert ok == "OK" and after <= int(end) <= time.monotonic_ns()
        finally:
            rig.stop()
        assert rig.proc.returncode in (0, 143), rig.proc.returncode
