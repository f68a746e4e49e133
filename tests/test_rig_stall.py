"""A stall of the rig's own process after it drained its queue must not read as the
controller's silence: the rig judges its command timeout at the instant the drain began
(hil/runtime/loops.py run_rig, RigNode.measure).  Simulated clock, no real time."""
import uuid

import can

from drivers.protocol import load_protocol
from firmware_model.dbc_facts import ControllerState, RigFault, RigState
from hil.bench import assembly, benches, config
from hil.nodes.faults import FaultClock, FaultyBus
from hil.runtime.clock import SimClock
from hil.runtime.loops import StopFlag, run_rig

MS = 1_000_000
PROTO = load_protocol()
CFG = config.load(benches.resolve("virtual_rig"))
TIMEOUT_NS = int(CFG.rig.command_timeout_s * 1e9)


def armed_rig():
    inner = can.Bus(interface="virtual", channel=uuid.uuid4().hex)
    node = assembly.rig_node(CFG, PROTO,
                             assembly.send_port(FaultyBus(inner, (), FaultClock(), PROTO)))
    node.hw.start(0)
    node.mcu.controller_status(0, ControllerState.ARMED)
    assert node.mcu.command(MS, 0.0, 0.0, None)       # the last command (heaters off), at 1 ms
    return node, inner


def test_the_timeout_is_judged_where_the_drain_began_not_after_a_stall():
    late = MS + TIMEOUT_NS + 5 * MS                   # woke 5 ms past the timeout
    node, inner = armed_rig()
    try:
        node.measure(late, drained_ns=2 * MS)          # drained at 2 ms, then preempted
        assert node.mcu.state == RigState.ARMED
        node.measure(late + MS)                        # no drain time: judged at now
        assert (node.mcu.state, node.mcu.fault) == (RigState.LATCHED_OFF, RigFault.CMD_TIMEOUT)
    finally:
        inner.shutdown()


def test_a_real_silence_still_latches_at_the_drain_time():
    node, inner = armed_rig()
    try:
        t = MS + TIMEOUT_NS + MS
        node.measure(t + 3 * MS, drained_ns=t)         # silent until the drain began
        assert (node.mcu.state, node.mcu.fault) == (RigState.LATCHED_OFF, RigFault.CMD_TIMEOUT)
        # judged at the drain, but the heaters went off at t + 3 ms: the figure says so
        assert node.mcu.timeout_detect_ns == t + 3 * MS - MS   # the last command was at 1 ms
    finally:
        inner.shutdown()


def test_the_rig_loop_passes_the_instant_its_drain_began():
    clock = SimClock()

    class Node:
        period_ns = MS
        seen = []

        def handle(self, msg, now_ns):
            pass

        def measure(self, now_ns, drained_ns):
            self.seen.append((now_ns, drained_ns))

        def publish(self, now_ns):
            pass

    class StallingBus:                                 # each drain's empty poll takes 3 ms
        def recv(self, timeout=None):
            clock.advance(3 * MS)
            return None

    node = Node()
    run_rig(node, StallingBus(), clock, StopFlag(), duration_s=0.02)
    assert node.seen and all(now - drained >= 3 * MS for now, drained in node.seen)
