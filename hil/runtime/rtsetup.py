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
import gc
import logging
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Iterator

from hil.runtime.libc import libc

log = logging.getLogger(__name__)

_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4
_MADV_DONTNEED = 4
JIT_LIBRARY = "libllvmlite"


def _libc():
    return libc()


def _mlockall() -> str:
    """Lock the pages the process uses, so the loop never waits for one to come back.

    MCL_ONFAULT (Linux >= 4.4) locks pages as they are touched instead of faulting in
    every page of every mapping first: a plain mlockall would make the whole LLVM
    library (150 MB) resident and locked in each process, though the loop never runs
    it.  The loop's pages are touched in its first ticks and stay locked after that."""
    lib = _libc()
    if lib.mlockall(_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT) == 0:
        return "mlockall on fault"
    if lib.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))
    return "mlockall"


def release_jit_compiler() -> float:
    """Give back the pages of numba's compiler (LLVM) once the loop's functions are
    compiled or loaded from the cache: the machine code lives in memory of its own, so
    the compiler's ~50-70 MB of code pages are dead weight in a real-time process.
    Only the library's executable mappings (r-xp) are dropped, with MADV_DONTNEED: text
    is never written, so its pages are re-read from the file if a later compile needs
    them (nothing is lost; data and relocated mappings are left alone).  MADV_PAGEOUT
    would be gentler but skips pages another process maps too (the rig and the
    controller share them).  Returns the MB no longer resident (0 where unsupported)."""
    def rss():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    try:
        before, lib = rss(), _libc()
        with open("/proc/self/maps") as f:
            spans = [p[0] for p in (line.split() for line in f)
                     if len(p) > 5 and JIT_LIBRARY in p[5] and p[1] == "r-xp"]
        for span in spans:
            a, b = (int(x, 16) for x in span.split("-"))
            lib.madvise(a, b - a, _MADV_DONTNEED)
        return max(0.0, (before - rss()) / 2 ** 20)
    except (OSError, AttributeError, ValueError):
        return 0.0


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
    mlock_mode: str = "mlockall"  # "mlockall on fault" where the kernel has MCL_ONFAULT
    released_MB: float = 0.0      # the JIT compiler's code pages given back before locking
    _undo: _Undo = field(default_factory=_Undo, repr=False, compare=False)

    def describe(self) -> str:
        parts = [
            f"SCHED_FIFO {self.priority}" if self.sched_fifo else "SCHED_OTHER",
            f"pinned to CPU {','.join(map(str, self.affinity))}" if self.affinity else "not pinned",
            ((self.mlock_mode or "mlockall") + (f" (JIT compiler's {self.released_MB:.0f} MB "
                                                "released first)" if self.released_MB >= 1 else ""))
            if self.mlock else "memory not locked",
            "GC off" if self.gc_disabled else "GC on",
        ]
        line = "realtime: " + ", ".join(parts)
        return line + (f" ({'; '.join(self.notes)})" if self.notes else "")


def settle_memory() -> float:
    """The slow part of going real time, done before the peer starts: a full collection
    (then frozen: later collections skip it) and the JIT compiler's pages released.
    A collection of a process with numba loaded takes ~40 ms; done under SCHED_FIFO once
    the rig is running it stalled the loop's very first reports.  Returns the MB
    released."""
    gc.collect()
    gc.freeze()
    return release_jit_compiler()


@dataclass(frozen=True)
class RealtimeRequest:
    """What a loop asks of the machine (``runner.*``: the composition root makes it)."""
    priority: int | None = 80       # SCHED_FIFO priority; None: keep the policy
    cpu: int | None = None          # pin to this CPU; None: keep the affinity
    lock_memory: bool = True
    disable_gc: bool = True

    def apply(self) -> RtReport:
        return apply_realtime(self.priority, self.cpu, self.lock_memory, self.disable_gc)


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
    lock_kind, released = "mlockall", 0.0

    # The slow steps first, at the caller's ordinary priority: releasing the JIT's pages
    # and a collection take ~45 ms with numba loaded.  Done under SCHED_FIFO they held a
    # CPU from every other real-time loop on the machine: three benches starting at once
    # on two CPUs, two rigs doing this together starved a running bench's controller
    # past the rig's 20 ms command timeout (a CI failure, CMD_TIMEOUT).
    if lock_memory:
        released = release_jit_compiler()
        try:
            lock_kind = _mlockall()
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

    if cpu is not None:
        prev_aff = os.sched_getaffinity(0)
        try:
            os.sched_setaffinity(0, {cpu})
            undo.affinity, pinned = prev_aff, True
        except OSError as err:
            notes.append(f"affinity to CPU {cpu} refused: {err.strerror or err}")

    # last: from here on this thread is not preempted by ordinary work
    if priority is not None:
        prev = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            undo.sched, fifo = prev, True
        except OSError as err:  # PermissionError is an OSError
            notes.append(f"SCHED_FIFO refused: {err.strerror or err}")

    rep = RtReport(
        sched_fifo=fifo,
        priority=priority if fifo else None,
        affinity=(cpu,) if pinned else None,
        mlock=locked,
        mlock_mode=lock_kind,
        released_MB=released,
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
