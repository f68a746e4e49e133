"""Who owns time: the real-time loops of the rig and the controller, and the lock-step
runner that drives both nodes on a simulated clock (no sleeping) for deterministic tests.

Real time: both loops run on absolute grids (``hil.scheduler``).  After its tick the rig
listens until just before its next deadline, so a command is timestamped when it
arrives.  The controller aligns its grid once to the rig's first report (then waits at
most ``ALIGN_LEAD_NS`` for each period's report) so a command answers its report within
the transport latency instead of up to one period later.  Both sides share
CLOCK_MONOTONIC on one machine; against a rig with its own oscillator the phase drifts
slowly and the latency grows until re-aligned (not done yet; see docs/realtime.md).
"""
from __future__ import annotations

import itertools
import signal

from drivers.bus import recv
from hil.clock import SimClock
from hil.scheduler import PeriodicScheduler

MARGIN_NS = 100_000          # stop listening this long before the next deadline
ALIGN_LEAD_NS = 150_000      # the controller wakes this long before the report is due


class StopFlag:
    """Set by SIGINT/SIGTERM (or by code); the loops check it every period."""

    def __init__(self):
        self.set = False
        self.signal = None

    def __call__(self, signum, _frame):
        self.set, self.signal = True, signum

    def install(self):
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)
        return self


def listen(node, bus, clock, until_ns: int, until_fresh: bool = False) -> None:
    """Hand frames to ``node`` as they arrive, until ``until_ns`` (or a fresh report)."""
    while not (until_fresh and node.fresh):
        left = until_ns - clock.now_ns()
        if left <= 0:
            return
        msg = recv(bus, left * 1e-9)
        if msg is None:
            return
        node.handle(msg, clock.now_ns())


def take_queued(node, bus, clock, until_ns: int | None = None) -> None:
    """Whatever is already queued, without waiting; never past ``until_ns`` (a flood the
    node cannot keep up with must not stop the loop)."""
    msg = recv(bus, 0.0)
    while msg is not None:
        now = clock.now_ns()
        node.handle(msg, now)
        if until_ns is not None and now >= until_ns:
            return
        msg = recv(bus, 0.0)


def run_rig(node, bus, clock, stop: StopFlag, duration_s: float | None = None,
            on_start=None) -> PeriodicScheduler:
    sched = PeriodicScheduler(node.period_ns, clock)
    sched.start()
    end = None if duration_s is None else sched.t0_ns + int(duration_s * 1e9)
    if on_start:
        on_start()
    period = node.period_ns
    while not stop.set:
        sched.wait_next()
        now = clock.now_ns()
        if end is not None and now >= end:
            break
        # frames that arrived while this process was not running are taken before the
        # rig's safety checks: a stall of the rig's own process (an MCU's CAN interrupt
        # would not stall) must not read as the controller's silence.  Nothing queued:
        # one non-blocking recv.
        take_queued(node, bus, clock, now + period)
        node.tick(clock.now_ns())
        listen(node, bus, clock, sched.deadline_ns + period - MARGIN_NS)
    return sched


class Memory:
    """Resident set size, sampled once a second: a soak must not grow."""

    def __init__(self):
        self.samples_MB = []
        self.sample()

    def sample(self):
        try:
            with open("/proc/self/statm") as f:
                pages = int(f.read().split()[1])
            self.samples_MB.append(pages * 4096 / 2 ** 20)
        except OSError:
            pass

    def summary(self) -> dict:
        s = self.samples_MB
        if not s:
            return {}
        # growth after the first minute (allocations of start-up excluded)
        later = s[min(len(s) - 1, 60):]
        return {"rss_start_MB": s[0], "rss_end_MB": s[-1], "rss_max_MB": max(s),
                "rss_growth_after_first_minute_MB": later[-1] - later[0], "samples": len(s)}


def run_controller(node, bus, clock, stop: StopFlag, duration_s: float,
                   progress=None, memory: Memory | None = None) -> PeriodicScheduler:
    """Arm, align to the first report, run ``duration_s``; always ends with heaters off."""
    period = node.period_ns
    sched = PeriodicScheduler(period, clock)
    try:
        node.arm()
        # frames queued while we were starting are old: their arrival time is unknown, so
        # aligning the grid on one of them would put it at a random phase
        take_queued(node, bus, clock)
        node.fresh = False
        first = None
        t_give_up = clock.now_ns() + int(2e9)
        while first is None and not stop.set:           # wait for the rig's next report
            msg = recv(bus, 0.05)
            if msg is not None:
                node.handle(msg, clock.now_ns())
                if node.fresh:
                    first = node.last_report_ns
            elif clock.now_ns() > t_give_up:
                node.send_status()                        # the rig may have missed it
                t_give_up = clock.now_ns() + int(2e9)
        if stop.set:
            return sched
        node.tick(clock.now_ns())                         # answer the first report now
        sched.start(first + period - ALIGN_LEAD_NS)
        end = first + int(duration_s * 1e9)
        next_progress = 1
        while not stop.set:
            k = sched.wait_next()
            if sched.deadline_ns >= end:
                break
            listen(node, bus, clock, sched.deadline_ns + period - MARGIN_NS, until_fresh=True)
            # take whatever else is queued, so the newest report wins and no backlog of
            # stale reports can build up after a hiccup
            take_queued(node, bus, clock, sched.deadline_ns + period - MARGIN_NS)
            node.tick(clock.now_ns())
            if k * period >= next_progress * 1_000_000_000:     # once a second, not per tick
                if memory is not None:
                    memory.sample()
                if progress is not None:
                    progress(next_progress, node)
                next_progress += 1
    finally:
        node.shutdown()
    return sched


def drain(bus):
    while True:
        msg = bus.recv(0)
        if msg is None:
            return
        yield msg


def run_lockstep(rig, ctl, rig_bus, ctl_bus, duration_s: float, latency_ns: int = 100_000):
    """Both nodes in one process on the in-process ``virtual`` bus, simulated time.

    Each period: the rig ticks (reports) at t; the controller sees every pending frame and
    ticks at t + latency; the rig sees the command at t + 2 latency.  Deterministic.
    """
    if rig.period_ns != ctl.period_ns:
        raise ValueError("lock-step needs rig.rate_Hz == controller.rate_Hz")
    clock = SimClock()
    ctl.arm()
    for msg in drain(rig_bus):
        rig.handle(msg, 0)
    period = rig.period_ns
    for k in itertools.count():
        t = k * period
        if t > duration_s * 1e9:
            break
        clock.advance(t - clock.now_ns())
        rig.tick(t)
        for msg in drain(ctl_bus):
            ctl.handle(msg, t + latency_ns)
        ctl.tick(t + latency_ns)
        for msg in drain(rig_bus):
            rig.handle(msg, t + 2 * latency_ns)
    ctl.shutdown()
    for msg in drain(rig_bus):
        rig.handle(msg, clock.now_ns() + 3 * latency_ns)
