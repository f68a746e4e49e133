"""The lock-step session: the virtual rig's node and the controller's node, the very
objects the real-time processes run, in this process on python-can's in-process
``virtual`` bus and a simulated clock, one period at a time (no sleeping): deterministic,
and as fast as the machine computes.

One period (:func:`lockstep_period`): the rig ticks (reports) at t; the controller takes
every pending frame and ticks at t + latency; the rig takes the command at t + 2 latency.
The rig's side of the bus is wrapped in a ``FaultyBus`` (the injected bus faults, on the
session's ``FaultClock``), as in a real rig process.  Used by the pytest plugin's
lock-step bench (``hil.testing.lockstep``) and by the fault matrix's bus and rig rows.
"""
from __future__ import annotations

import itertools
import uuid
from typing import Protocol

from drivers.errors import TransportError
from drivers.transports.bus import BusConfig, frame_sender, open_bus
from hil.nodes.base import SEND_TIMEOUT_S
from hil.nodes.faults import FaultClock, FaultyBus
from hil.runtime.clock import SimClock

LATENCY_NS = 100_000          # each hop of a period: the rig -> the controller -> the rig


class LockstepNode(Protocol):
    """What a lock-step period uses of a node (the controller also arms and shuts down)."""
    period_ns: int

    def handle(self, msg, now_ns: int) -> None: ...
    def tick(self, now_ns: int) -> None: ...


class NoController:
    """A lock-step bench with no controller of its own: nothing answers the rig."""

    def handle(self, msg, now_ns: int) -> None:
        pass

    def tick(self, now_ns: int) -> None:
        pass


def drain(bus):
    while True:
        msg = bus.recv(0)
        if msg is None:
            return
        yield msg


def lockstep_period(rig: LockstepNode, ctl: LockstepNode, rig_bus, ctl_bus, t: int,
                    latency_ns: int = LATENCY_NS, rig_alive: bool = True,
                    controller_alive: bool = True) -> None:
    """One period of simulated time: the rig ticks (reports) at ``t``; the controller sees
    every pending frame and ticks at t + latency; the rig sees the command at t + 2
    latency.  An injected "bus down" on the rig's receive side loses those frames."""
    if rig_alive:
        rig.tick(t)
    for msg in drain(ctl_bus):
        ctl.handle(msg, t + latency_ns)
    if controller_alive:
        ctl.tick(t + latency_ns)
    try:
        for msg in drain(rig_bus):
            rig.handle(msg, t + 2 * latency_ns)
    except TransportError:
        pass


def run_lockstep(rig, ctl, rig_bus, ctl_bus, duration_s: float, latency_ns: int = LATENCY_NS,
                 on_period=None, shutdown: bool = True, clock: SimClock | None = None) -> None:
    """Both nodes, simulated time: the controller armed (the rig takes its status at 0),
    then :func:`lockstep_period` each period until ``duration_s`` (``on_period(t_ns)``
    after it).  Deterministic.  ``shutdown``: end as a real run does, the controller
    disarming (the rig then too)."""
    if rig.period_ns != ctl.period_ns:
        raise ValueError("lock-step needs rig.rate_Hz == controller.rate_Hz")
    clock = SimClock() if clock is None else clock
    ctl.arm()
    for msg in drain(rig_bus):
        rig.handle(msg, 0)
    period = rig.period_ns
    for k in itertools.count():
        t = k * period
        if t > duration_s * 1e9:
            break
        clock.advance(t - clock.now_ns())
        lockstep_period(rig, ctl, rig_bus, ctl_bus, t, latency_ns)
        if on_period is not None:
            on_period(t)
    if not shutdown:
        return
    ctl.shutdown()
    for msg in drain(rig_bus):
        rig.handle(msg, clock.now_ns() + 3 * latency_ns)


class LockstepSession:
    """The buses of a lock-step bench on a fresh ``virtual`` channel: the rig's (wrapped in a
    ``FaultyBus`` with ``faults``), the controller's, and with ``monitor`` a third for
    whoever watches.  The nodes are built on :attr:`rig_send` and :attr:`ctl_send` (the
    composition root's ``hil.bench.assembly.lockstep``), then :meth:`attach`\\ ed."""

    def __init__(self, protocol, faults=(), monitor: bool = False, prefix: str = "sma-lockstep"):
        self.channel = f"{prefix}-{uuid.uuid4().hex}"
        cfg = BusConfig("virtual", self.channel)
        self.fault_clock = FaultClock()
        raw = open_bus(cfg)
        self.ctl_bus = open_bus(cfg)
        self.monitor = open_bus(cfg) if monitor else None
        self.rig_bus = FaultyBus(raw, list(faults), self.fault_clock, protocol)  # the rig's side
        self.rig_send = frame_sender(self.rig_bus, SEND_TIMEOUT_S)
        self.ctl_send = frame_sender(self.ctl_bus, SEND_TIMEOUT_S)
        self.rig = self.ctl = None
        self.clock = SimClock()

    def attach(self, rig, ctl) -> None:
        self.rig, self.ctl = rig, ctl

    def arm(self) -> None:
        """The controller ARMED before the rig's first tick (its status taken at t = 0)."""
        self.ctl.arm()
        for msg in drain(self.rig_bus):
            self.rig.handle(msg, 0)

    def period(self, t: int, rig_alive: bool = True, controller_alive: bool = True) -> None:
        self.clock.advance(t - self.clock.now_ns())
        lockstep_period(self.rig, self.ctl, self.rig_bus, self.ctl_bus, t, LATENCY_NS,
                        rig_alive, controller_alive)

    def run(self, duration_s: float, on_period=None, shutdown: bool = True) -> None:
        """:func:`run_lockstep` on this session's nodes and buses."""
        run_lockstep(self.rig, self.ctl, self.rig_bus, self.ctl_bus, duration_s,
                     on_period=on_period, shutdown=shutdown, clock=self.clock)

    def close(self) -> None:
        for b in (self.rig_bus, self.ctl_bus, self.monitor):    # the FaultyBus closes its own
            if b is not None:
                b.shutdown()
