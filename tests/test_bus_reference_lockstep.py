"""The reference from the bus and the operator's commands in lock-step: rig node and
controller node (``reference.source = "bus"``) on the in-process virtual bus, simulated
time (hil/runtime/loops.py ``lockstep_period``), an outer node sending Reference and
OperatorCommand frames, and a monitor recording every frame in bus order.  The flap angle
checked is the rig's plant state, which the controller never reads."""
import math
import uuid
from pathlib import Path

import can
import pytest

from drivers.protocol import load_protocol
from firmware_model import supervisor as sv
from firmware_model.dbc_facts import OperatorAction, ReferenceMode
from hil.bench import assembly
from hil.bench import config
from hil.nodes.rig import ARMED, DISARMED, F_CTRL_FAULT, LATCHED_OFF
from hil.runtime.lockstep import drain, lockstep_period

BENCH = Path(__file__).resolve().parent.parent / "bench_configs" / "virtual_rig.toml"
PROTO = load_protocol()
MS = 1_000_000
DEG = math.pi / 180
HC = PROTO.codec("HeaterCommand")


def cfg(*sets):
    return config.load(BENCH, ['reference.source="bus"', *sets])


class Outer:
    """An outer loop / operator node: its own E2E senders, like any CAN tool."""

    def __init__(self, bus):
        self.bus = bus
        self.ref = PROTO.sender("Reference")
        self.op = PROTO.sender("OperatorCommand")

    def reference(self, angle_rad, rate=0.0, mode=ReferenceMode.ANGLE):
        self.bus.send(can.Message(arbitration_id=0x160, is_extended_id=False,
                                  data=self.ref.encode((mode, angle_rad, rate))))

    def command(self, action):
        self.bus.send(can.Message(arbitration_id=0x170, is_extended_id=False,
                                  data=self.op.encode((action,))))


class Bench:
    def __init__(self, c):
        ch = uuid.uuid4().hex
        self.buses = [can.Bus(interface="virtual", channel=ch) for _ in range(4)]
        rb, cb, ob, mb = self.buses
        self.rig = assembly.rig_node(c, PROTO, assembly.send_port(rb))
        self.ctl = assembly.controller_node(c, PROTO, assembly.send_port(cb))
        self.outer, self.mon, self.cfg = Outer(ob), mb, c
        self.t = 0
        self.log = []                # (t, frame id, data): every frame, in bus order
        self.theta_d = []            # (t, the reference the controller used this tick)

    def close(self):
        for b in self.buses:
            b.shutdown()

    def period(self, plan=None):
        if plan is not None:
            plan(self.t, self.outer)
        lockstep_period(self.rig, self.ctl, self.buses[0], self.buses[1], self.t)
        self.log += [(self.t, m.arbitration_id, bytes(m.data)) for m in drain(self.mon)]
        self.theta_d.append((self.t, self.ctl.fw.theta_d))
        self.t += MS

    def run(self, seconds, plan=None):
        for _ in range(int(round(seconds * 1e3))):
            self.period(plan)

    @property
    def angle(self):
        return self.rig.hw.state[0]

    def commands_after(self, index):
        """(duty_pos, duty_neg) of every HeaterCommand after log entry ``index``."""
        i, j = HC.signals.index("duty_pos"), HC.signals.index("duty_neg")
        return [(v[i], v[j]) for _, fid, d in self.log[index + 1:] if fid == HC.frame_id
                for v in [HC.decode(d)]]


@pytest.fixture
def bench(request):
    b = Bench(cfg(*getattr(request, "param", ())))
    yield b
    b.close()


def every_10_ms(angle_rad, until_ns):
    def plan(t, outer):
        if t % (10 * MS) == 0 and t <= until_ns:
            outer.reference(angle_rad)
    return plan


def test_setpoint_from_the_bus_is_reached_then_held_then_ramped_to_safe_when_stale(bench):
    b = bench
    b.outer.command(OperatorAction.ARM)
    t_last = 1490 * MS                           # the last frame
    plan = every_10_ms(10 * DEG, t_last)
    b.run(1.0, plan)
    assert b.ctl.state == sv.RUNNING
    settled = []
    for _ in range(500):                         # 1.0 .. 1.5 s: settled at 10 deg
        b.period(plan)
        settled.append(b.angle)
    assert all(abs(a - 10 * DEG) <= 0.5 * DEG for a in settled), \
        (min(settled) / DEG, max(settled) / DEG)
    b.run(1.5, plan)                             # to 3.0 s: no frame after 1.49 s
    timeout = b.ctl.bus_ref.timeout_ticks        # 100 ticks of 1 ms
    ramp_per_tick = math.radians(b.cfg.reference.ramp_deg_s) * 1e-3
    sent = round(10 * DEG / 1e-7) * 1e-7          # the frame carries 0.1 urad steps
    for t, th in b.theta_d:
        if t_last <= t <= t_last + timeout * MS:
            assert th == pytest.approx(sent, abs=1e-12), t     # held for exactly the timeout
        elif t > t_last + timeout * MS:
            j = (t - t_last) // MS - timeout      # ticks into the ramp
            assert th == pytest.approx(max(0.0, sent - j * ramp_per_tick), abs=1e-9), t
    assert b.theta_d[-1][1] == 0.0
    assert abs(b.angle) <= 0.5 * DEG             # the flap followed it to the safe angle
    assert b.ctl.state == sv.RUNNING and b.ctl.first_fault == sv.F_NONE
    assert b.ctl.e2e_errors == 0 and b.ctl.bus_ref.timeouts == 1


@pytest.mark.parametrize("bench", [('reference.on_stale="latch"',)], indirect=True)
def test_latch_trips_reference_timeout_one_tick_after_the_timeout_and_cuts_the_heaters(bench):
    b = bench
    b.outer.command(OperatorAction.ARM)
    t_last = 400 * MS
    plan = every_10_ms(10 * DEG, t_last)
    while b.ctl.state != sv.FAULT:
        b.period(plan)
        assert b.t <= 2000 * MS
    # the tick that tripped ran at t_last + (timeout + 1) ms
    assert b.t - MS == t_last + (b.ctl.bus_ref.timeout_ticks + 1) * MS
    assert b.ctl.fault == sv.F_REFERENCE_TIMEOUT
    n = len(b.log)
    b.run(0.05)
    assert all(c == (0.0, 0.0) for c in b.commands_after(n - 1))
    assert b.rig.state == LATCHED_OFF and b.rig.fault == F_CTRL_FAULT
    assert b.rig.duty_pos == b.rig.duty_neg == 0.0


@pytest.mark.parametrize("bench", [('reference.on_stale="latch"',)], indirect=True)
def test_under_latch_arming_without_a_fresh_reference_trips_at_once(bench):
    b = bench
    b.outer.command(OperatorAction.ARM)
    b.run(0.005)
    assert b.ctl.state == sv.FAULT and b.ctl.fault == sv.F_REFERENCE_TIMEOUT


def _index_of_command(log, action):
    codec = PROTO.codec("OperatorCommand")
    return next(i for i, (_, f, d) in enumerate(log)
                if f == codec.frame_id and codec.decode(d)[2] == action)


def test_stop_cuts_the_heaters_on_the_next_command_then_clear_and_arm_run_again(bench):
    b = bench
    b.outer.command(OperatorAction.ARM)
    plan = every_10_ms(10 * DEG, 10_000 * MS)
    b.run(0.5, plan)
    assert b.ctl.state == sv.RUNNING and b.rig.state == ARMED
    assert any(c != (0.0, 0.0) for c in b.commands_after(len(b.log) - 200))   # it heats
    b.outer.command(OperatorAction.STOP)
    b.run(0.2, plan)
    stop = _index_of_command(b.log, OperatorAction.STOP)
    after = b.commands_after(stop)
    assert after and all(c == (0.0, 0.0) for c in after)      # the very next one, and all
    assert b.ctl.state == sv.FAULT and b.ctl.fault == sv.F_OPERATOR_STOP
    assert b.rig.state == LATCHED_OFF and b.rig.fault == F_CTRL_FAULT
    b.outer.command(OperatorAction.ARM)                       # refused: a fault is latched
    b.run(0.01, plan)
    assert b.ctl.state == sv.FAULT and b.ctl.operator_refused == 1
    b.outer.command(OperatorAction.CLEAR)
    b.run(0.01, plan)
    assert b.ctl.state == sv.IDLE
    b.outer.command(OperatorAction.ARM)
    b.run(1.0, plan)
    assert b.ctl.state == sv.RUNNING and b.rig.state == ARMED
    assert abs(b.angle - 10 * DEG) <= 0.5 * DEG
    b.outer.command(OperatorAction.DISARM)
    n = len(b.log)
    b.run(0.05, plan)
    assert all(c == (0.0, 0.0) for c in b.commands_after(n - 1))
    assert b.ctl.state == sv.IDLE and b.rig.state == DISARMED and b.rig.fault == 0
    assert b.ctl.operator == {"NONE": 0, "ARM": 3, "DISARM": 1, "STOP": 1, "CLEAR": 1}
    assert b.ctl.e2e_errors == 0


def test_frames_beyond_the_bounds_are_refused_and_do_not_refresh_the_reference(bench):
    b = bench
    b.outer.command(OperatorAction.ARM)
    b.run(0.3, every_10_ms(5 * DEG, 10_000 * MS))
    b.run(0.7, every_10_ms(16 * DEG, 10_000 * MS))           # beyond max_angle_deg = 15
    assert b.ctl.bus_ref.refused == 70 and b.ctl.stats()["reference_refused"] == 70
    # stale 0.1 s after the last 5 deg frame, then 0.5 s of ramp to 0
    assert b.theta_d[-1][1] == 0.0 and b.ctl.bus_ref.timeouts == 1
    assert b.ctl.state == sv.RUNNING and b.ctl.e2e_errors == 0


def test_a_new_sender_is_taken_at_once_after_a_receive_timeout_and_costs_one_frame_before(bench):
    """Its alive counter starts anew: after a silence longer than the timeout the receiver
    has forgotten the old one; while the old sender is live the first frame is a counter
    jump (rejected, one E2E error) and the receiver resynchronises on it."""
    b = bench
    b.outer.command(OperatorAction.ARM)
    b.run(0.3, every_10_ms(5 * DEG, 10_000 * MS))
    b.run(0.2)                                                # silence > timeout
    b.outer = Outer(b.buses[2])                               # a new sender: counter 0
    b.outer.ref.counter = 9
    b.run(0.3, every_10_ms(3 * DEG, 10_000 * MS))
    assert b.ctl.e2e_errors == 0 and b.theta_d[-1][1] == pytest.approx(3 * DEG, abs=1e-7)
    b.outer = Outer(b.buses[2])                               # another one, no silence
    b.run(0.3, every_10_ms(4 * DEG, 10_000 * MS))
    assert b.ctl.e2e_errors == 1 and b.theta_d[-1][1] == pytest.approx(4 * DEG, abs=1e-7)
    assert b.ctl.state == sv.RUNNING


def test_two_interleaved_senders_are_e2e_errors_and_trip_heaters_off(bench):
    b = bench
    b.outer.command(OperatorAction.ARM)
    other = Outer(b.buses[2])
    other.ref.counter = 8                                    # out of step with the first

    def plan(t, outer):
        if t % (10 * MS) == 0:
            outer.reference(5 * DEG)
        elif t % (10 * MS) == 5 * MS:
            other.reference(6 * DEG)
    b.run(0.5, plan)
    assert b.ctl.fault == sv.F_E2E_ERRORS


def test_a_scenario_bench_ignores_reference_frames_but_takes_operator_commands():
    b = Bench(config.load(BENCH))
    try:
        b.outer.command(OperatorAction.ARM)
        bad = PROTO.sender("Reference").encode((0, 0.1, 0.0))

        def plan(t, outer):
            outer.bus.send(can.Message(arbitration_id=0x160, is_extended_id=False,
                                       data=bytes([bad[0] ^ 0xFF]) + bad[1:]))
        b.run(0.3, plan)
        assert b.ctl.state == sv.RUNNING and b.ctl.e2e_errors == 0
        assert b.theta_d[-1][1] == math.radians(b.cfg.scenario.setpoint_deg)
        b.outer.command(OperatorAction.STOP)
        b.run(0.01)
        assert b.ctl.fault == sv.F_OPERATOR_STOP
    finally:
        b.close()
