"""The runner's logic on a simulated clock (no sleeping): rig node and controller node on
the in-process virtual bus, exactly the objects the real-time loops drive."""
import math
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from drivers.protocol import load_protocol
from hil.bench import config
from hil.bench import assembly
from firmware_model import supervisor as sv
from firmware_model.supervisor import FAULT
from hil.runtime.lockstep import drain, lockstep_period, run_lockstep
from hil.measure.metrics import tracking_metrics
from hil.nodes.rig import ARMED, DISARMED, F_BOTH_DUTIES, F_CMD_TIMEOUT, F_NONE, LATCHED_OFF

CFG = config.load(Path(__file__).resolve().parent.parent / "bench_configs" / "virtual_rig.toml")
PROTO = load_protocol()
MS = 1_000_000


@pytest.fixture
def pair():
    ch = uuid.uuid4().hex
    rb, cb = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    rig = assembly.rig_node(CFG, PROTO, assembly.send_port(rb))
    ctl = assembly.controller_node(CFG, PROTO, assembly.send_port(cb))
    yield rig, ctl, rb, cb
    rb.shutdown()
    cb.shutdown()


def metrics(rig, ctl):
    r, c = rig.series_dict(), ctl.series_dict()
    ok = np.isfinite(r["t_s"])
    t = r["t_s"][ok]
    theta_d = np.interp(t, c["t_s"], c["theta_d_rad"])
    return tracking_metrics(t, r["theta_rad"][ok], theta_d, kind="setpoint",
                            step_rad=math.radians(CFG.scenario.setpoint_deg),
                            disturbance=CFG.scenario.disturbance)


def test_closed_loop_reaches_the_setpoint_and_agrees_with_the_offline_sim(pair):
    rig, ctl, rb, cb = pair
    run_lockstep(rig, ctl, rb, cb, CFG.scenario.duration_s)
    m = metrics(rig, ctl)
    off = assembly.simulate(CFG).metrics
    # the bench adds 0.2 ms of transport per period; 10 ms is the tolerance
    assert abs(m["rise_time_s"] - off["rise_time_s"]) <= 0.010
    assert m["steady_state_error_deg"] < 0.5 and off["steady_state_error_deg"] < 0.5
    # the run ends with the controller's orderly disarm (ControllerStatus IDLE): nothing latched
    assert rig.state == DISARMED and rig.first_fault == F_NONE and ctl.steps == rig.ticks
    assert rig.frames_rejected == 0 and ctl.frames_rejected == 0


def test_lockstep_is_deterministic():
    runs = []
    for _ in range(2):
        ch = uuid.uuid4().hex
        rb, cb = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
        rig = assembly.rig_node(CFG, PROTO, assembly.send_port(rb))
        ctl = assembly.controller_node(CFG, PROTO, assembly.send_port(cb))
        run_lockstep(rig, ctl, rb, cb, 0.1)
        runs.append(rig.series_dict())
        rb.shutdown(); cb.shutdown()
    assert all(np.array_equal(runs[0][k], runs[1][k], equal_nan=True) for k in runs[0])


def step_both(rig, ctl, rb, cb, t, controller_alive=True, rig_alive=True):
    lockstep_period(rig, ctl, rb, cb, t, 100_000, rig_alive=rig_alive,
                    controller_alive=controller_alive)


def test_rig_turns_heaters_off_when_commands_stop_and_stays_latched(pair):
    rig, ctl, rb, cb = pair
    ctl.arm()
    for m in drain(rb):
        rig.handle(m, 0)
    t = 0
    while rig.duty_pos == 0.0:            # until the controller heats
        step_both(rig, ctl, rb, cb, t)
        t += MS
    t_last = t
    while rig.state == ARMED:             # the controller dies: no more frames
        step_both(rig, ctl, rb, cb, t, controller_alive=False)
        t += MS
        assert t - t_last <= CFG.rig.command_timeout_s * 1e9 + 2 * MS
    assert rig.state == LATCHED_OFF and rig.fault == F_CMD_TIMEOUT
    assert rig.duty_pos == rig.duty_neg == 0.0
    for _ in range(20):                   # the controller comes back: commands alone do not
        step_both(rig, ctl, rb, cb, t)    # re-arm the rig, and its status report makes the
        t += MS                           # controller latch RIG_FAULT
    assert rig.state == LATCHED_OFF and rig.duty_pos == rig.duty_neg == 0.0
    assert rig.heater_on_after_timeout == 0
    assert ctl.state == FAULT and ctl.fault == sv.F_RIG_FAULT
    assert ctl.clear_fault() and ctl.arm()  # the documented procedure: clear, then re-arm
    for m in drain(rb):
        rig.handle(m, t)
    assert rig.state == ARMED


def test_controller_watchdog_commands_heaters_off_when_reports_stop(pair):
    rig, ctl, rb, cb = pair
    ctl.arm()
    for m in drain(rb):
        rig.handle(m, 0)
    t = 0
    for _ in range(60):
        step_both(rig, ctl, rb, cb, t)
        t += MS
    t_last_report = t - MS
    while ctl.state != FAULT:              # the rig dies
        step_both(rig, ctl, rb, cb, t, rig_alive=False)
        t += MS
        assert t - t_last_report <= CFG.runner.watchdog_s * 1e9 + 3 * MS
    sent = []
    ctl.tick(t)
    for m in drain(rb):
        if m.arbitration_id == PROTO.codec("HeaterCommand").frame_id:
            sent.append(PROTO.codec("HeaterCommand").decode(m.data))
    hc = PROTO.codec("HeaterCommand").signals
    assert sent and all(v[hc.index("duty_pos")] == 0 and v[hc.index("duty_neg")] == 0 for v in sent)


def test_rig_refuses_both_duties_and_bad_frames(pair):
    rig, ctl, rb, cb = pair
    ctl.arm()
    for m in drain(rb):
        rig.handle(m, 0)
    rig.tick(500)                          # one report out: commands may answer it
    tx = PROTO.sender("HeaterCommand")
    fid = PROTO.codec("HeaterCommand").frame_id
    good = tx.encode((rig.seq, 0.5, 0.0))
    bad_crc = bytes([good[0] ^ 0xFF]) + good[1:]
    rig.handle(can.Message(arbitration_id=fid, data=bad_crc, is_extended_id=False), 1000)
    rig.handle(can.Message(arbitration_id=fid, data=good[:5], is_extended_id=False), 2000)
    rig.handle(can.Message(arbitration_id=0x7AA, data=good, is_extended_id=False), 3000)
    assert rig.duty_pos == 0.0 and rig.frames_rejected == 3
    stale = tx.encode((rig.seq, 0.5, 0.0))     # valid, but answers a report 10 ms old
    rig.handle(can.Message(arbitration_id=fid, data=stale, is_extended_id=False), 10_000_500)
    assert rig.duty_pos == 0.0 and rig.stale_commands == 1
    rig.handle(can.Message(arbitration_id=fid, data=tx.encode((rig.seq, 0.4, 0.3)),
                           is_extended_id=False), 10_001_000)
    assert rig.state == LATCHED_OFF and rig.fault == F_BOTH_DUTIES
    assert rig.duty_pos == rig.duty_neg == 0.0



def _run_with_a_third_node(frames, duration_s=0.3):
    """A lock-step run where a third node sends ``frames`` every rig period."""
    ch = uuid.uuid4().hex
    rb, cb, ob = (can.Bus(interface="virtual", channel=ch) for _ in range(3))
    rig = assembly.rig_node(CFG, PROTO, assembly.send_port(rb))
    ctl = assembly.controller_node(CFG, PROTO, assembly.send_port(cb))
    rig_tick = rig.tick

    def tick(now_ns):
        for m in frames:
            ob.send(m)
        rig_tick(now_ns)
    rig.tick = tick
    try:
        run_lockstep(rig, ctl, rb, cb, duration_s)
    finally:
        for b in (rb, cb, ob):
            b.shutdown()
    return rig, ctl


def test_unrelated_traffic_on_a_shared_bus_is_counted_but_faults_nothing():
    """Another node's frames (IDs outside the protocol, 11- and 29-bit, one of each per
    period) are rejected as unknown IDs by both nodes and never count as E2E errors."""
    rig, ctl = _run_with_a_third_node([
        can.Message(arbitration_id=0x0A5, data=b"\x01" * 8, is_extended_id=False),
        can.Message(arbitration_id=0x120, data=b"\xff" * 8, is_extended_id=True)])
    assert ctl.stats()["rx_counts"]["unknown_id"] >= 2 * (ctl.ticks - 1)
    assert rig.rx.counts.unknown_id >= 2 * (rig.ticks - 1)
    # the run ends with the controller's orderly disarm: the rig is DISARMED, nothing latched
    assert ctl.first_fault == sv.F_NONE and rig.first_fault == 0 and ctl.steps == rig.ticks
    assert ctl.e2e_errors == 0 and rig.mcu.rejected_cmds == 0


def test_corrupt_frames_on_the_protocols_ids_do_trip_e2e_errors():
    """The live counterpart: the same third node sending an EncoderReport with a bad CRC
    each period trips E2E_ERRORS within the supervisor's window."""
    fid = PROTO.codec("EncoderReport").frame_id
    good = PROTO.sender("EncoderReport").encode((0, 0.0, 0.0))
    rig, ctl = _run_with_a_third_node([
        can.Message(arbitration_id=fid, data=bytes([good[0] ^ 0x5A]) + good[1:],
                    is_extended_id=False)])
    assert ctl.fault == sv.F_E2E_ERRORS and ctl.e2e_errors > CFG.safety.e2e_error_tolerance


def test_taking_queued_frames_stops_at_the_deadline_under_an_endless_flood():
    """A bus that always has one more frame (a flood faster than the node): the drain
    returns once the clock passes ``until_ns``."""
    from hil.runtime.clock import SimClock
    from hil.runtime.loops import take_queued

    class Flood:
        """10 000 frames, then quiet: an unbounded drain takes them all (and fails below)
        instead of hanging the test."""
        left = 10_000

        def recv(self, timeout=None):
            if self.left == 0:
                return None
            self.left -= 1
            return can.Message(arbitration_id=0x0A5, data=b"\0" * 8, is_extended_id=False)

    class Node:
        handled = 0

        def handle(self, msg, now_ns):
            self.handled += 1
            clock.advance(20_000)                  # 20 us per rejected frame

    clock, node = SimClock(), Node()
    take_queued(node, Flood(), clock, until_ns=1_000_000)
    assert node.handled == 51                      # frames at t = 0, 20, ..., 1000 us
    assert clock.now_ns() == 1_020_000
