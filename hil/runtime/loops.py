"""Who owns time: the real-time loops of the rig and the controller (the lock-step runner,
both nodes on a simulated clock, is ``hil.runtime.lockstep``).

Real time: the rig runs on an absolute grid (``hil.runtime.scheduler``): after its tick
it listens until just before its next deadline, so a command is timestamped when it
arrives.  The controller runs on the rig's reports: it ticks the moment a report
arrives and answers it, so a rig with its own oscillator, fast or slow, costs no
latency (docs/realtime.md, "Clock drift"); a report that does not come is a tick at a
staleness deadline (``ReportPaced``).

Each loop receives on the bus its session owns and hands the frames to its node; the
node sends through its port.  What a loop uses of its node is declared below, one
Protocol per loop (:class:`RigLoopNode`, :class:`ControllerLoopNode`).
"""
from __future__ import annotations

import os
import signal
from typing import Protocol

from drivers.transports.bus import queued_probe, recv
from firmware_model.dbc_facts import ControllerFault
from hil.runtime.scheduler import PeriodicScheduler, ReportPaced

MARGIN_NS = 100_000          # stop listening this long before the next deadline
CONTROL_PERIOD_S = 0.01      # a rig's control channel is read at most this often


class RigLoopNode(Protocol):
    """What :func:`run_rig` uses of the rig's node."""
    period_ns: int

    def handle(self, msg, now_ns: int) -> None: ...     # one frame; never raises for a bad one
    def measure(self, now_ns: int, drained_ns: int | None = None) -> None: ...  # sample, encode
    def publish(self, sent_ns: int) -> None: ...        # send what ``measure`` made, status


class ControllerLoopNode(Protocol):
    """What :func:`run_controller` uses of the controller's node."""
    period_ns: int
    fresh: bool                    # a report arrived since the last tick
    last_report_ns: int | None     # when (the loop aligns its staleness deadline to it)

    def handle(self, msg, now_ns: int) -> None: ...
    def arm(self) -> bool: ...
    def send_status(self) -> None: ...
    def command(self, now_ns: int) -> None: ...   # the tick up to the command sent (timed)
    def finish(self, now_ns: int) -> None: ...    # the rest of the tick: status, series
    def trip(self, code: int) -> None: ...        # latch a fault the loop saw (OVERRUN)
    def shutdown(self) -> None: ...               # the last frames: heaters off


class StopFlag:
    """Set by SIGINT, SIGTERM or SIGHUP (a terminal hanging up: the same orderly stop,
    exit status 129), or by code; the loops check it every period."""

    def __init__(self):
        self.set = False
        self.signal = None

    def __call__(self, signum, _frame):
        self.set, self.signal = True, signum

    def install(self, *extra, child: bool = False):
        """Catch SIGINT, SIGTERM, SIGHUP and ``extra``.  ``child``: a process another
        sma-hil process started (``--parent-pid``): the signals a terminal sends to the
        whole process group (SIGINT, SIGHUP) are its parent's, which stops it with SIGTERM
        once it has stopped itself (and reads its results then), so they are ignored."""
        for sig in (signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN if child else self)
        for sig in (signal.SIGTERM, *extra):
            signal.signal(sig, self)
        return self


def listen(node: ControllerLoopNode | RigLoopNode, bus, clock, until_ns: int,
           until_fresh: bool = False) -> None:
    """Hand frames to ``node`` as they arrive, until ``until_ns`` (or a fresh report)."""
    while not (until_fresh and node.fresh):
        left = until_ns - clock.now_ns()
        if left <= 0:
            return
        msg = recv(bus, left * 1e-9)
        if msg is None:
            return
        node.handle(msg, clock.now_ns())


def take_queued(node, bus, clock, until_ns: int | None = None) -> bool:
    """Whatever is already queued, without waiting; never past ``until_ns`` (a flood the
    node cannot keep up with must not stop the loop): False if that bound ended it.  A
    loop that drains every tick asks the bus's ``drivers.transports.bus.queued_probe`` first, itself
    (cheaper than a recv when nothing is queued, and than this call)."""
    msg = recv(bus, 0.0)
    while msg is not None:
        now = clock.now_ns()
        node.handle(msg, now)
        if until_ns is not None and now >= until_ns:
            return False
        msg = recv(bus, 0.0)
    return True


def run_rig(node: RigLoopNode, bus, clock, stop: StopFlag, duration_s: float | None = None,
            on_start=None, watch=None, control=None) -> PeriodicScheduler:
    """The rig's loop until ``duration_s``, a signal, or ``watch(now)`` (called once a
    second) or ``control(now)`` (called every ``CONTROL_PERIOD_S``: a control channel,
    kept off the other ticks) returns a reason; why it ended is ``sched.ended``."""
    sched = PeriodicScheduler(node.period_ns, clock)
    sched.start()
    end = None if duration_s is None else sched.t0_ns + int(duration_s * 1e9)
    if on_start:
        on_start()
    period = node.period_ns
    every = max(1, int(round(1e9 / period)))
    control_every = max(1, int(round(CONTROL_PERIOD_S * 1e9 / period)))
    probe = queued_probe(bus)
    while not stop.set:
        k = sched.wait_next()
        now = clock.now_ns()
        if end is not None and now >= end:
            sched.ended = "duration"
            break
        why = watch(now) if watch is not None and k % every == 0 else None
        if why is None and control is not None and k % control_every == 0:
            why = control(now)
        if why is not None:
            sched.ended = why
            break
        # frames that arrived while this process was not running are taken before the
        # rig's safety checks: a stall of the rig's own process (an MCU's CAN interrupt
        # would not stall) must not read as the controller's silence.  Nothing queued:
        # the bus's probe says so (or one non-blocking recv).
        # The timeouts are judged at the instant the drain began: whatever had arrived by
        # then was taken, even if this process is preempted after the drain (a stall of
        # 20 ms there latched a false CMD_TIMEOUT with three benches on two vCPUs).
        drained = clock.now_ns()
        if probe is None or probe():
            take_queued(node, bus, clock, now + period)
        # a tick split in sample, then report: its latency runs from when it goes out
        node.measure(clock.now_ns(), drained)
        node.publish(clock.now_ns())
        listen(node, bus, clock, sched.deadline_ns + period - MARGIN_NS)
    if sched.ended is None:
        sched.ended = _signal_reason(stop) or "stopped"
    return sched


class Memory:
    """Resident set size, sampled once a second: a soak must not grow."""

    PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096
    WARMUP = 60                 # samples (s) of start-up allocations not counted as growth

    def __init__(self):
        self.samples_MB = []
        self.sample()

    def sample(self):
        try:
            with open("/proc/self/statm") as f:
                pages = int(f.read().split()[1])
            self.samples_MB.append(pages * self.PAGE / 2 ** 20)
        except OSError:
            pass

    def summary(self) -> dict:
        s = self.samples_MB
        if not s:
            return {}
        later = s[self.WARMUP:]
        # growth needs two samples after the first minute; None (n/a) otherwise
        growth = later[-1] - later[0] if len(later) >= 2 else None
        return {"rss_start_MB": s[0], "rss_end_MB": s[-1], "rss_max_MB": max(s),
                "rss_growth_after_first_minute_MB": growth, "samples": len(s)}


WATCH_EVERY = 100                 # ticks between two calls of a loop's ``watch``
# the firmware cannot keep its period: this many ticks in a row each took longer than a
# period (the default staleness limit, 10 periods: as long as a missing sample is borne)
OVERRUN_TRIP_TICKS = 10
def _wait_first_report(node, bus, clock, stop, wait_s, watch):
    """The rig's next report, or None (stopped, watch said stop, or ``wait_s`` passed)."""
    deadline = clock.now_ns() + int(wait_s * 1e9)
    resend = clock.now_ns() + int(2e9)
    while not stop.set:
        msg = recv(bus, 0.05)
        now = clock.now_ns()
        if msg is not None:
            node.handle(msg, now)
            if node.fresh:
                return node.last_report_ns
        if watch is not None and watch() is not None:
            return None
        if now > deadline:
            return None
        if now > resend:
            node.send_status()                        # the rig may have missed it
            resend = now + int(2e9)
    return None


def run_controller(node: ControllerLoopNode, bus, clock, stop: StopFlag, duration_s: float | None,
                   progress=None, memory: Memory | None = None, watch=None,
                   first_report_s: float = 10.0, on_wait=None, arm: bool = True,
                   sched: ReportPaced | None = None) -> ReportPaced:
    """Arm, run ``duration_s`` on the rig's reports; always ends with heaters off.
    (``arm=False``: start IDLE, an operator arms it from the bus; ``duration_s`` None:
    until stopped; ``sched``: the timing recorder to fill, for a caller's live figures.)

    The controller ticks on each report's arrival (a receive interrupt on an MCU), so
    whatever the rig's clock does, a report is answered at once; without one for
    ``period * 1.5`` after the last it ticks anyway (the firmware ages the sample and
    trips its staleness fault in due time), then once a period until one arrives.
    ``watch()`` is called every ``WATCH_EVERY`` ticks (and while waiting): a non-None
    return ends the loop with that reason (a dead rig process).  No report within
    ``first_report_s`` ends it too.  Why it ended is ``sched.ended``."""
    period = node.period_ns
    sched = ReportPaced(period) if sched is None else sched
    try:
        if arm:
            node.arm()
        # frames queued while we were starting are old: the first report we answer must be
        # one that arrives now
        take_queued(node, bus, clock)
        node.fresh = False
        if on_wait is not None:
            on_wait(first_report_s)
        first = _wait_first_report(node, bus, clock, stop, first_report_s, watch)
        if first is None:
            sched.ended = (_signal_reason(stop) or (watch() if watch else None)
                           or f"no encoder report within {first_report_s:g} s")
            return sched
        end = None if duration_s is None else first + int(duration_s * 1e9)
        probe = queued_probe(bus)
        command, finish = node.command, node.finish     # looked up once, not per tick
        # the first report is answered by the loop's first pass (listen returns at once:
        # it is fresh), as an on-time one, then what queued behind it is drained
        deadline, on_time = first + period + period // 2, True
        next_progress = first + 1_000_000_000
        while not stop.set:
            listen(node, bus, clock, deadline, until_fresh=True)
            now = clock.now_ns()
            if end is not None and now >= end:
                sched.ended = "duration"
                break
            # A report on time (before the staleness deadline, the tick before answered a
            # report too) is answered at once, and what is queued is taken after the
            # command: the rig's status that follows a report every status period cost
            # those ticks ~35 us when it was decoded first.  Reports queued behind it (read
            # quickly, a backlog looks on time: at the start, or held up on the way for
            # less than the deadline) are drained then too, so the next one answered is the
            # newest (or, if that drain ran out of time, taken first at the next report).
            # After missed ticks or a late return here (a stall of this process), what is
            # queued is taken first: a backlog's newest report wins at once.
            if not (node.fresh and on_time and now < deadline) and (probe is None or probe()):
                take_queued(node, bus, clock, now + period // 4)
                now = clock.now_ns()
            on_time = node.fresh
            if on_time:
                deadline = _tick(node, command, finish, sched, clock, now, node.last_report_ns,
                                 period, False)
                if probe is None or probe():
                    on_time = take_queued(node, bus, clock, clock.now_ns() + period // 4)
            else:
                _tick(node, command, finish, sched, clock, now, deadline, period, True)
                # the next report's slot, then one a period; never a burst after a stall
                deadline = max(deadline + period, clock.now_ns() + period // 2)
            if watch is not None and sched.ticks % WATCH_EVERY == 0:
                why = watch()
                if why is not None:
                    sched.ended = why
                    break
            if now >= next_progress:              # once a second, not per tick
                if memory is not None:
                    memory.sample()
                if progress is not None:
                    progress((now - first) // 1_000_000_000, node)
                next_progress += 1_000_000_000
        if sched.ended is None:
            sched.ended = _signal_reason(stop) or "stopped"
    finally:
        node.shutdown()
    return sched


def _tick(node, command, finish, sched, clock, start: int, due_ns: int, period: int,
          missed: bool) -> int:
    """One controller tick from ``start``, timed; returns the staleness deadline after a
    fresh report.  The tick is ``command`` (what the report waits for: the command sent)
    then ``finish`` (status, series): its response is timed to the end of the first.  A
    loop that has not kept its period for ``OVERRUN_TRIP_TICKS`` ticks trips OVERRUN."""
    command(start)
    sent = clock.now_ns()
    finish(start)
    sched.record(due_ns, start, clock.now_ns(), missed, sent)
    if sched.overruns_in_a_row == OVERRUN_TRIP_TICKS:
        node.trip(ControllerFault.OVERRUN)
    return due_ns + period + period // 2


def _signal_reason(stop) -> str | None:
    return None if stop.signal is None else f"interrupted by {signal.Signals(stop.signal).name}"
