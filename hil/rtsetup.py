"""Real-time process settings, each tried on its own and reported honestly.

:func:`apply_realtime` tries SCHED_FIFO, CPU affinity, ``mlockall`` and turning the
garbage collector off, independently: a refused privilege costs that one setting, never
the run.  The returned :class:`RtReport` says what took and why the rest did not;
:func:`restore` (or the :func:`realtime` context manager) puts back what was changed.

Scheduling policy and affinity are set with pid 0, i.e. for the *calling thread* on
Linux: call this from the thread that runs the loop, before starting it.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Iterator

log = logging.getLogger(__name__)

_MCL_CURRENT, _MCL_FUTURE = 1, 2


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)


def _mlockall() -> None:
    """mlockall(MCL_CURRENT|MCL_FUTURE): no page faults in the loop, ever."""
    if _libc().mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def _munlockall() -> None:
    if _libc().munlockall() != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


@dataclass
class _Undo:
    """What apply_realtime changed, so restore() can put exactly that back."""

    sched: tuple[int, int] | None = None  # previous (policy, priority)
    affinity: set[int] | None = None
    mlock: bool = False
    gc_was_enabled: bool | None = None
    done: bool = False


@dataclass(frozen=True)
class RtReport:
    sched_fifo: bool
    priority: int | None  # the SCHED_FIFO priority in effect, None if not RT
    affinity: tuple[int, ...] | None  # CPUs we pinned to, None if not pinned
    mlock: bool
    gc_disabled: bool
    notes: tuple[str, ...] = ()  # why a requested setting was not applied
    _undo: _Undo = field(default_factory=_Undo, repr=False, compare=False)

    def describe(self) -> str:
        parts = [
            f"SCHED_FIFO {self.priority}" if self.sched_fifo else "SCHED_OTHER",
            f"pinned to CPU {','.join(map(str, self.affinity))}" if self.affinity else "not pinned",
            "mlockall" if self.mlock else "memory not locked",
            "GC off" if self.gc_disabled else "GC on",
        ]
        line = "realtime: " + ", ".join(parts)
        return line + (f" ({'; '.join(self.notes)})" if self.notes else "")


def apply_realtime(
    priority: int | None = 80,
    cpu: int | None = None,
    lock_memory: bool = True,
    disable_gc: bool = True,
) -> RtReport:
    """Try each requested setting; never raises for a refused privilege.

    ``priority=None`` keeps the current policy; ``cpu=None`` keeps the affinity.
    Out-of-range arguments are a ``ValueError``; the kernel's refusals become notes.
    """
    if priority is not None:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if not lo <= priority <= hi:
            raise ValueError(f"SCHED_FIFO priority must be within {lo}..{hi}, got {priority}")
    undo, notes = _Undo(), []
    fifo = pinned = locked = gc_off = False

    if priority is not None:
        prev = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            undo.sched, fifo = prev, True
        except OSError as err:  # PermissionError is an OSError
            notes.append(f"SCHED_FIFO refused: {err.strerror or err}")

    if cpu is not None:
        prev_aff = os.sched_getaffinity(0)
        try:
            os.sched_setaffinity(0, {cpu})
            undo.affinity, pinned = prev_aff, True
        except OSError as err:
            notes.append(f"affinity to CPU {cpu} refused: {err.strerror or err}")

    if lock_memory:
        try:
            _mlockall()
            undo.mlock = locked = True
        except OSError as err:
            notes.append(f"mlockall refused: {err.strerror or err}")

    if disable_gc:
        undo.gc_was_enabled = gc.isenabled()
        # Collect once, then freeze the survivors into the permanent generation: an
        # explicit collect later does not rescan the whole heap, and with the loop
        # allocating no containers nothing accumulates while the GC is off.
        gc.collect()
        gc.freeze()
        gc.disable()
        gc_off = True

    rep = RtReport(
        sched_fifo=fifo,
        priority=priority if fifo else None,
        affinity=(cpu,) if pinned else None,
        mlock=locked,
        gc_disabled=gc_off,
        notes=tuple(notes),
        _undo=undo,
    )
    log.info("%s", rep.describe())
    return rep


def restore(report: RtReport) -> None:
    """Undo what ``report``'s apply_realtime changed, in reverse order. Idempotent.

    Each step is attempted even if another fails; failures are logged, not raised,
    because restore typically runs in a ``finally`` where a raise would mask the cause.
    """
    u = report._undo
    if u.done:
        return
    u.done = True
    if u.gc_was_enabled is not None:
        gc.unfreeze()
        if u.gc_was_enabled:
            gc.enable()
    steps = []
    if u.mlock:
        steps.append(("munlockall", _munlockall))
    if u.affinity is not None:
        steps.append(("affinity", lambda: os.sched_setaffinity(0, u.affinity)))
    if u.sched is not None:
        policy, prio = u.sched
        steps.append(("scheduler", lambda: os.sched_setscheduler(0, policy, os.sched_param(prio))))
    for name, fn in steps:
        try:
            fn()
        except OSError as err:
            log.warning("restore %s failed: %s", name, err)


@contextmanager
def realtime(
    priority: int | None = 80,
    cpu: int | None = None,
    lock_memory: bool = True,
    disable_gc: bool = True,
) -> Iterator[RtReport]:
    """``with realtime(...) as report:`` — apply_realtime, then restore on the way out."""
    rep = apply_realtime(priority, cpu, lock_memory, disable_gc)
    try:
        yield rep
    finally:
        restore(rep)
