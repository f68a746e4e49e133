"""Clocks for the loop runner: the real monotonic clock and a simulated one.

The scheduler only needs two operations, ``now_ns()`` and ``sleep_until_ns(t_ns)``, so
the same scheduling code runs against wall time on the rig and against a
:class:`SimClock` in lock-step tests, where time moves only when somebody sleeps or
calls :meth:`SimClock.advance` — deterministic and instant.

:class:`MonotonicClock` can run a *hybrid* wait: sleep until ``deadline - spin_margin``
then busy-wait the rest.  That buys sub-µs p50 lateness for up to ``spin_margin`` of CPU
per tick.  The margin is capped at :data:`MAX_SPIN_NS` because a SCHED_FIFO thread that
spins for a whole period starves the machine until RT throttling takes the CPU away for
~50 ms of each second (Linux: sched_rt_runtime_us 950 000 of sched_rt_period_us 1 000 000);
the default is 0, plain sleeping.
"""
from __future__ import annotations

import ctypes
import time
from typing import Callable, Protocol

from hil.runtime.libc import libc

#: Upper bound of the hybrid spin; a 1 kHz loop then sleeps at least 80 % of each period.
MAX_SPIN_NS = 200_000

_PR_SET_TIMERSLACK = 29


class Clock(Protocol):
    def now_ns(self) -> int:
        """Monotonic time in integer nanoseconds."""

    def sleep_until_ns(self, t_ns: int) -> None:
        """Return no earlier than ``t_ns`` (immediately if it has passed)."""


def _prctl() -> Callable[..., int] | None:
    try:
        return libc().prctl
    except (OSError, AttributeError, TypeError):
        return None


def set_timer_slack_ns(slack_ns: int) -> bool:
    """Set the calling *thread's* timer slack (PR_SET_TIMERSLACK); True on success.

    Linux defers timer wake-ups by up to the slack (50 µs by default) to batch them;
    SCHED_FIFO threads ignore it, normal ones do not.  Per thread: call it from the
    thread that will sleep.
    """
    prctl = _prctl()
    if prctl is None:
        return False
    return prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0) == 0


class MonotonicClock:
    """``time.monotonic_ns`` with sleep-to-deadline and an optional bounded spin.

    ``time.sleep`` in Python 3.11 sleeps with ``clock_nanosleep(CLOCK_MONOTONIC,
    TIMER_ABSTIME)`` on a deadline it computes from our relative value, so a few hundred
    ns of call overhead is all we lose against calling clock_nanosleep ourselves.

    ``timer_slack_ns`` (default 1 ns; None leaves it alone) is applied to the thread that
    constructs the clock; ``timer_slack_applied`` says whether it took.
    """

    def __init__(self, spin_margin_ns: int = 0, timer_slack_ns: int | None = 1):
        if not 0 <= spin_margin_ns <= MAX_SPIN_NS:
            raise ValueError(f"spin_margin_ns must be within 0..{MAX_SPIN_NS}, got {spin_margin_ns}")
        self.spin_margin_ns = spin_margin_ns
        self.timer_slack_applied = (
            set_timer_slack_ns(timer_slack_ns) if timer_slack_ns is not None else False
        )

    # The builtins themselves, not wrappers: one C call each on the hot path.
    now_ns = staticmethod(time.monotonic_ns)
    _sleep = staticmethod(time.sleep)

    def sleep_until_ns(self, t_ns: int) -> None:
        remaining = t_ns - self.now_ns() - self.spin_margin_ns
        if remaining > 0:
            # time.sleep rounds the timeout up, so it never returns before
            # t_ns - margin; the spin below is therefore bounded by the margin.
            self._sleep(remaining * 1e-9)
        while self.now_ns() < t_ns:
            pass


class SimClock:
    """Simulated clock for lock-step runs: no sleeping, fully deterministic.

    ``now_ns()`` changes only through ``sleep_until_ns`` (jumps to the deadline, plus an
    optional wake-up latency) and ``advance(ns)`` (simulated work: call it between ticks,
    e.g. ``advance(3_500_000)`` for a 3.5 ms stall).  ``wake_latency_ns`` is an int or a
    function of the sleep number (0, 1, 2, ...), to inject late wake-ups; it applies
    only to sleeps that actually wait, as a real timer would.
    """

    def __init__(self, start_ns: int = 0, wake_latency_ns: int | Callable[[int], int] = 0):
        self._now = start_ns
        self._latency = wake_latency_ns if callable(wake_latency_ns) else (lambda _n: wake_latency_ns)
        self.sleeps = 0  # number of sleep_until_ns calls that waited

    def now_ns(self) -> int:
        return self._now

    def advance(self, ns: int) -> None:
        if ns < 0:
            raise ValueError(f"time only moves forward, got advance({ns})")
        self._now += ns

    def sleep_until_ns(self, t_ns: int) -> None:
        if t_ns > self._now:
            self._now = t_ns + self._latency(self.sleeps)
            self.sleeps += 1
