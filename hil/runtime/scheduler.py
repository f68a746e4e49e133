"""Periodic scheduling on an absolute time grid, with skip-and-count overruns.

Tick ``k`` is due at ``t0 + k·period``.  Deadlines never drift, because they are never
derived from when the previous tick happened to run.  Per tick the runner does::

    sched.start()
    while running:
        k = sched.wait_next()      # int tick index; sleeps until its deadline
        rx = bus.recv(0)           # ... the tick's work ...
        sched.mark(0)              # optional: phase 0 (receive) done
        fw.step(rx)
        sched.mark(1)              # phase 1 (step) done
        bus.send(cmd)
        sched.mark(2)              # phase 2 (send) done

``wait_next`` returns a plain int and writes everything else into preallocated
:class:`~hil.measure.timing_stats.LatencyRecorder` arrays and int attributes
(``deadline_ns``, ``wake_ns``, ``lateness_ns``), so a tick allocates no containers and
logs nothing.

Overrun policy "skip": a tick is *skipped* when, by the time the loop wakes, the deadline
of the tick after it has passed too.  The loop then runs the most recent due tick once,
at once, and carries on with the grid: never a burst of catch-up ticks.  Skipped ticks
are counted (``skipped``) rather than silently dropped, and the lateness recorded for
the tick that does run is measured from the *first* deadline missed, so a 5 ms stall
shows up as 5 ms in the statistics (coordinated omission made visible).  This is the
quantity cyclictest reports for a late wake-up, so the two are comparable.

``python -m hil.runtime.scheduler --seconds 5`` benchmarks plain sleeping against the hybrid
sleep-then-spin wait on this machine.
"""
from __future__ import annotations

from hil.runtime.clock import Clock
from hil.measure.timing_stats import LatencyRecorder



class PeriodicScheduler:
    """Wake a loop every ``period_ns`` on the grid ``t0 + k·period_ns``.

    Counters (ints): ``ticks`` ticks returned, ``skipped`` grid ticks never run,
    ``overruns`` ticks whose work ended after the next tick's deadline (seen on entry
    to ``wait_next``, before sleeping — a late wake-up alone is not an overrun).
    Recorders (``LatencyRecorder``): ``lateness`` one value per tick run, ``work`` time
    from wake-up to the next ``wait_next`` call, ``phases[i]`` time since the previous
    mark (or the wake-up) for ``mark(i)``.
    """

    def __init__(
        self,
        period_ns: int,
        clock: Clock,
        *,
        phases: tuple[str, ...] = (),
        capacity: int = 1 << 18,
    ):
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        spin = getattr(clock, "spin_margin_ns", 0)
        if 2 * spin >= period_ns:
            # A spin of half a period or more is most of the CPU; under SCHED_FIFO that
            # invites RT throttling (hil/runtime/clock.py).  Refuse rather than degrade silently.
            raise ValueError(f"clock spins {spin} ns, must be under half the period ({period_ns} ns)")
        self.period_ns = period_ns
        self.clock = clock
        self.phase_names = phases
        self.lateness = LatencyRecorder(capacity)
        self.work = LatencyRecorder(capacity)
        self.phases = tuple(LatencyRecorder(capacity) for _ in phases)
        self._started = False
        # counters exist before start(): a loop stopped while waiting for its first
        # report still reports "0 ticks" rather than failing
        self.t0_ns = self.deadline_ns = self.wake_ns = 0
        self.tick, self.lateness_ns = -1, 0
        self.ticks = self.skipped = self.overruns = 0
        self.ended = None         # why the loop that owns this schedule stopped

    def start(self, t0_ns: int | None = None) -> None:
        """Reset counters and put tick 0 at ``t0_ns`` (default: one period from now)."""
        if t0_ns is None:
            t0_ns = self.clock.now_ns() + self.period_ns
        self.t0_ns = t0_ns
        self.tick = -1  # index of the tick most recently returned
        self.deadline_ns = t0_ns  # that tick's deadline (before start: tick 0's)
        self.wake_ns = t0_ns
        self.lateness_ns = 0
        self.ticks = self.skipped = self.overruns = 0
        self._next_k = 0
        self._next_deadline = t0_ns
        self._last_mark = t0_ns
        for r in (self.lateness, self.work, *self.phases):
            r.reset()
        self._started = True

    def wait_next(self) -> int:
        """Sleep until the next due tick and return its index (see module docstring)."""
        if not self._started:
            raise RuntimeError("call start() before wait_next()")
        clock = self.clock
        period = self.period_ns
        deadline = self._next_deadline
        if self.ticks:
            now = clock.now_ns()
            self.work.record(now - self.wake_ns)
            if now > deadline:
                self.overruns += 1
        clock.sleep_until_ns(deadline)
        woke = clock.now_ns()
        late = woke - deadline
        k = self._next_k
        if late >= period:
            missed = late // period  # ticks whose successor is already due
            self.skipped += missed
            k += missed
            deadline += missed * period
        self.lateness.record(late)
        self.tick = k
        self.deadline_ns = deadline
        self.wake_ns = self._last_mark = woke
        self.lateness_ns = late
        self.ticks += 1
        self._next_k = k + 1
        self._next_deadline = deadline + period
        return k

    def mark(self, phase: int) -> None:
        """Record the time since the previous mark (or the wake-up) as phase ``phase``."""
        now = self.clock.now_ns()
        self.phases[phase].record(now - self._last_mark)
        self._last_mark = now

    def stats(self) -> dict:
        """Counters and µs summaries; not for the hot path (allocates, sorts)."""
        elapsed = self.ticks + self.skipped
        return {
            "period_us": self.period_ns / 1e3,
            "ticks": self.ticks,
            "skipped": self.skipped,
            "overruns": self.overruns,
            "skipped_fraction": self.skipped / elapsed if elapsed else 0.0,
            "lateness": self.lateness.summary(),
            "work": self.work.summary(),
            "phases": {n: r.summary() for n, r in zip(self.phase_names, self.phases)},
        }


class ReportPaced:
    """Statistics of a loop paced by its peer's reports (the controller's), with the
    same ``stats()`` as :class:`PeriodicScheduler`.

    A tick is *due* when its report arrives (or, without one, at the staleness deadline);
    ``lateness`` is tick start minus due, ``work`` the tick's duration, ``response`` due
    to the command sent (``sent_ns``; tick end if not given): for a report, received ->
    command sent, the bridge's own cost;
    ``skipped`` counts ticks without a report, ``overruns`` ticks whose work exceeded a
    period."""

    def __init__(self, period_ns: int, capacity: int = 1 << 16):
        self.period_ns = period_ns
        self.lateness, self.work, self.response = (LatencyRecorder(capacity) for _ in range(3))
        self.ticks = self.skipped = self.overruns = 0
        self.overruns_in_a_row = 0
        self.ended = None

    def record(self, due_ns: int, start_ns: int, end_ns: int, missed: bool,
               sent_ns: int | None = None) -> None:
        self.ticks += 1
        self.lateness.record(start_ns - due_ns)
        work = end_ns - start_ns
        self.work.record(work)
        if missed:
            self.skipped += 1
        else:
            self.response.record((end_ns if sent_ns is None else sent_ns) - due_ns)
        if work > self.period_ns:
            self.overruns += 1
            self.overruns_in_a_row += 1
        else:
            self.overruns_in_a_row = 0

    def stats(self) -> dict:
        elapsed = self.ticks
        return {"period_us": self.period_ns / 1e3, "ticks": self.ticks, "skipped": self.skipped,
                "overruns": self.overruns,
                "skipped_fraction": self.skipped / elapsed if elapsed else 0.0,
                "lateness": self.lateness.summary(), "work": self.work.summary(),
                "response": self.response.summary(), "phases": {}}


def _bench(argv: list[str] | None = None) -> None:
    """Plain sleep vs hybrid spin, back to back in one process; prints figures only."""
    import argparse

    from hil.runtime.clock import MonotonicClock
    from hil.measure.cyclictest import run_cyclictest
    from hil.runtime.rtsetup import realtime

    ap = argparse.ArgumentParser(prog="python -m hil.runtime.scheduler", description=_bench.__doc__)
    ap.add_argument("--seconds", type=float, default=5.0, help="per mode")
    ap.add_argument("--rate-hz", type=float, default=1000.0)
    ap.add_argument("--hybrid-spin-us", type=int, default=200)
    ap.add_argument("--rt", action="store_true", help="SCHED_FIFO 80, pin, mlockall, GC off")
    ap.add_argument("--cpu", type=int, default=None, help="CPU to pin to with --rt")
    ap.add_argument("--cyclictest", action="store_true", help="also run cyclictest (same CPU)")
    a = ap.parse_args(argv)
    period = round(1e9 / a.rate_hz)
    n = round(a.seconds * a.rate_hz)
    rows = []
    with realtime(priority=80 if a.rt else None, cpu=a.cpu if a.rt else None,
                  lock_memory=a.rt, disable_gc=a.rt) as rep:
        print(rep.describe())
        for name, spin_us in (("sleep", 0), (f"hybrid {a.hybrid_spin_us}us", a.hybrid_spin_us)):
            s = PeriodicScheduler(period, MonotonicClock(spin_margin_ns=spin_us * 1000), capacity=n)
            s.start()
            while s.ticks < n:
                s.wait_next()
            rows.append((name, s.lateness.summary(), s.overruns, s.skipped))
    if a.cyclictest:
        ct = run_cyclictest(a.seconds, interval_us=round(period / 1e3), cpu=a.cpu)
        if ct is not None:
            rows.append(("cyclictest", ct, 0, 0))
    print(f"{'mode':<14}{'p50 us':>9}{'p99 us':>9}{'p99.9 us':>10}{'max us':>9}{'overruns':>9}{'skipped':>8}")
    def f(v, w, d):
        return f"{'-':>{w}}" if v is None else f"{v:>{w}.{d}f}"

    for name, m, ov, sk in rows:
        print(f"{name:<14}{f(m['p50_us'], 9, 2)}{f(m['p99_us'], 9, 1)}{f(m['p99_9_us'], 10, 1)}"
              f"{f(m['max_us'], 9, 0)}{ov:>9}{sk:>8}")


if __name__ == "__main__":
    _bench()
