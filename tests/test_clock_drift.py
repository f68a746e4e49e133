"""A rig whose clock runs fast or slow costs the controller no latency (hil/runtime/loops.py,
docs/realtime.md "Clock drift"), on simulated time: ``run_controller`` itself, against a
fake rig bus that sends a report every rig period (its own crystal, +/- ppm) with a
seeded random delay, and a controller that wakes late now and then.  Deterministic.

The counterfactual that shows the measurement has teeth is the design this replaced:
a loop on its own periodic grid, aligned once to the first report."""
import math
import random

import pytest

from hil.runtime.clock import SimClock
from hil.runtime.loops import StopFlag, listen, run_controller, take_queued
from hil.runtime.scheduler import PeriodicScheduler

P = 1_000_000          # 1 kHz
STALL_P = 0.01         # share of reports the rig sends up to 3 ms late


class Msg:
    __slots__ = ("sent_ns",)
    is_extended_id = False
    arbitration_id = 0x110

    def __init__(self, sent_ns):
        self.sent_ns = sent_ns


class RigBus:
    """Reports at t0 + k * period * (1 - ppm 1e-6) plus a delay (mostly tens of us, 1 % of
    them a stall of the rig of up to 3 ms); ``recv`` moves the simulated clock."""

    def __init__(self, clock, ppm, seed=1, t0=123_456):
        self.clock, self.rng = clock, random.Random(seed)
        self.period = P * (1.0 - ppm * 1e-6)
        self.k, self.t0 = 0, t0
        self.next = self._arrival()

    def _arrival(self):
        sent = self.t0 + self.k * self.period
        d = self.rng.expovariate(1 / 40_000)
        if self.rng.random() < STALL_P:
            d += self.rng.uniform(0, 3_000_000)
        return int(sent), int(sent + d)

    def recv(self, timeout):
        now = self.clock.now_ns()
        sent, at = self.next
        if at <= now + timeout * 1e9:
            if at > now:
                self.clock.advance(at - now)
            self.k += 1
            self.next = self._arrival()
            return Msg(sent)
        self.clock.advance(int(timeout * 1e9))
        return None


class Node:
    """What run_controller drives (hil.runtime.loops.ControllerLoopNode): records report
    sent -> answered (the rig's latency); its whole tick is the command's part."""

    period_ns = P

    def __init__(self):
        self.fresh, self.last_report_ns, self.sent = False, None, None
        self.latency, self.missed, self.ticks = [], 0, 0

    def arm(self):
        return True

    def send_status(self):
        pass

    def handle(self, msg, now_ns):
        self.fresh, self.last_report_ns, self.sent = True, now_ns, msg.sent_ns

    def tick(self, now_ns):
        self.ticks += 1
        if self.fresh:
            self.latency.append(now_ns - self.sent)
            self.fresh = False
        else:
            self.missed += 1

    def command(self, now_ns):
        self.tick(now_ns)

    def finish(self, now_ns):
        pass

    def trip(self, code):
        pass

    def shutdown(self):
        pass


def grid_paced(node, bus, clock, seconds, lead=150_000):
    """The replaced design: a periodic grid aligned once, waking ``lead`` before a report."""
    while bus.recv(0.05) is None:
        pass
    first = clock.now_ns()
    sched = PeriodicScheduler(P, clock)
    sched.start(first + P - lead)
    while sched.deadline_ns < first + seconds * 1e9:
        sched.wait_next()
        listen(node, bus, clock, sched.deadline_ns + P - 100_000, until_fresh=True)
        take_queued(node, bus, clock, sched.deadline_ns + P - 100_000)
        node.tick(clock.now_ns())


def run(ppm, paced=True, seconds=20.0, seed=1):
    rng = random.Random(seed + 1)
    # the controller's own wake-ups: mostly 5-60 us late, sometimes 0.3 ms
    clock = SimClock(wake_latency_ns=lambda n: int(rng.uniform(5_000, 60_000)
                                                   + (300_000 if rng.random() < 0.005 else 0)))
    node, bus = Node(), RigBus(clock, ppm, seed)
    if paced:
        run_controller(node, bus, clock, StopFlag(), seconds)
    else:
        grid_paced(node, bus, clock, seconds)
    lat = sorted(node.latency)
    return {"p50": lat[len(lat) // 2], "p99": lat[int(len(lat) * 0.99)],
            "missed": node.missed, "ticks": node.ticks}


@pytest.fixture(scope="module", params=[0.0, 0.01])
def baseline(request):
    """No skew; without and with the rig's occasional stalls (1 % of reports)."""
    global STALL_P
    STALL_P = request.param
    yield run(0.0)
    STALL_P = 0.01


@pytest.mark.parametrize("ppm", [200.0, -200.0, 1000.0, -1000.0])
def test_a_drifting_rig_costs_no_latency(baseline, ppm):
    r = run(ppm)
    assert r["p99"] <= 1.5 * baseline["p99"] + 5_000, (r, baseline)
    assert r["p50"] <= baseline["p50"] + 5_000, (r, baseline)
    assert r["missed"] <= 1.05 * baseline["missed"] + 10, (r, baseline)
    # one tick per report: the rig's rate, not this machine's
    assert abs(r["ticks"] - 20_000 * (1 + ppm * 1e-6)) <= r["missed"] + 2, r


@pytest.mark.parametrize("ppm", [200.0, -200.0])
def test_a_grid_aligned_once_saws_through_the_period(baseline, ppm):
    """The measurement has teeth: the replaced design, on the same runs, is far worse."""
    r = run(ppm, paced=False)
    assert r["p50"] > 2.0 * baseline["p50"] and r["p99"] > 1.5 * baseline["p99"], (r, baseline)


def test_the_latency_is_the_transport_not_the_period(baseline):
    assert baseline["p50"] < 100_000, baseline
    if STALL_P == 0:
        assert baseline["p99"] < 300_000 and baseline["missed"] == 0, baseline


class SlowNode(Node):
    """A firmware whose every step takes 1.2 periods (simulated)."""

    def __init__(self, clock):
        super().__init__()
        self.clock, self.tripped = clock, []

    def tick(self, now_ns):
        super().tick(now_ns)
        self.clock.advance(int(1.2 * P))

    def trip(self, code):
        self.tripped.append(code)


def test_a_loop_that_cannot_keep_its_period_trips_overrun_once():
    from firmware_model.dbc_facts import ControllerFault
    from hil.runtime.loops import OVERRUN_TRIP_TICKS
    clock = SimClock()
    node = SlowNode(clock)
    sched = run_controller(node, RigBus(clock, 0.0), clock, StopFlag(), 0.5)
    assert node.tripped == [ControllerFault.OVERRUN]
    assert sched.overruns >= OVERRUN_TRIP_TICKS


def test_a_loop_that_keeps_up_never_trips_overrun():
    clock = SimClock()
    node = SlowNode(clock)
    node.tick = lambda now, t=Node.tick: t(node, now)       # instant steps
    run_controller(node, RigBus(clock, 0.0), clock, StopFlag(), 0.5)
    assert node.tripped == []


def test_a_long_tick_never_turns_a_queued_report_into_a_miss():
    """Every 10th step takes 1.6 periods, past the staleness deadline, while the next report
    waits in the queue: it is taken, not counted missing (no burst of false misses)."""
    global STALL_P
    saved, STALL_P = STALL_P, 0.0
    try:
        clock = SimClock()
        node = SlowNode(clock)

        def tick(now, base=Node.tick):
            base(node, now)
            if node.ticks % 10 == 0:
                clock.advance(int(1.6 * P))
        node.tick = tick
        run_controller(node, RigBus(clock, 0.0), clock, StopFlag(), 2.0)
    finally:
        STALL_P = saved
    assert node.missed == 0 and node.tripped == []


class ScriptBus:
    """Frames at scripted arrival times, in order; ``recv`` moves the simulated clock to
    the next arrival within its timeout.  ``queued`` is the backend's probe."""

    def __init__(self, clock, frames):
        self.clock, self.frames = clock, list(frames)      # (arrival_ns, kind, n)

    def queued(self):
        return bool(self.frames) and self.frames[0][0] <= self.clock.now_ns()

    def recv(self, timeout):
        now = self.clock.now_ns()
        if self.frames and self.frames[0][0] <= now + timeout * 1e9:
            at, kind, n = self.frames.pop(0)
            self.clock.advance(max(0, at - now))
            return (kind, n)
        self.clock.advance(int(timeout * 1e9))
        return None


class OrderNode(Node):
    """Records the order of what the loop did: ("report", n), ("status", n), ("tick", n)."""

    def __init__(self):
        super().__init__()
        self.events, self.seq = [], None

    def handle(self, msg, now_ns):
        kind, n = msg
        self.events.append(msg)
        if kind == "report":
            self.fresh, self.last_report_ns, self.seq = True, now_ns, n

    def tick(self, now_ns):
        self.events.append(("tick", self.seq if self.fresh else None))
        self.fresh = False
        self.ticks += 1


def _ordered(frames, seconds):
    clock = SimClock()
    node = OrderNode()
    run_controller(node, ScriptBus(clock, frames), clock, StopFlag(), seconds)
    return node.events


def test_an_on_time_report_is_answered_before_the_status_behind_it():
    """The rig sends its status right after a report every status period: the command
    must not wait for the status to be handled (hil/runtime/loops.py)."""
    frames = []
    for k in range(1, 40):
        frames.append((k * P, "report", k))
        if k % 10 == 0:
            frames.append((k * P, "status", k))  # queued behind it by the time it is read
    ev = _ordered(frames, 0.03)
    for k in (10, 20, 30):
        i = ev.index(("report", k))
        assert ev[i + 1] == ("tick", k) and ev[i + 2] == ("status", k), ev[i - 1:i + 4]


def test_after_reports_were_held_up_the_newest_queued_one_wins():
    """Reports 5-8 held up on their way and delivered together: ticks were missed, so the
    loop drains what is queued and answers only the newest, 8 (the same as after a stall
    of this process)."""
    frames = [(k * P, "report", k) for k in range(1, 5)]
    frames += [(8 * P, "report", k) for k in range(5, 9)]
    frames += [(k * P, "report", k) for k in range(9, 20)]
    ev = _ordered(frames, 0.015)
    ticks = [e[1] for e in ev if e[0] == "tick"]
    assert ticks[:4] == [1, 2, 3, 4] and None in ticks[4:8], ticks    # 5-7 not yet there
    answered = [t for t in ticks if t is not None]
    assert answered[:6] == [1, 2, 3, 4, 8, 9], answered               # 5, 6, 7: drained


def test_a_backlog_behind_an_on_time_report_is_drained_after_its_command():
    """Reports 5-8 delivered together, on time (as at the start, when the rig's first
    reports wait for the link to be accepted): 5 is answered at once, 6 and 7 are drained
    after its command, and 8, the newest, is the next answered."""
    frames = [(k * P, "report", k) for k in range(1, 5)]
    frames += [(5 * P, "report", k) for k in range(5, 9)]
    frames += [(k * P, "report", k) for k in range(9, 20)]
    answered = [e[1] for e in _ordered(frames, 0.015) if e[0] == "tick" and e[1] is not None]
    assert answered[:7] == [1, 2, 3, 4, 5, 8, 9], answered
