"""Evidence that the machine, not the code, made a real-time run late.

A run that latched a timeout (or overran) is started again only when this says that a
process of the run was held back by the machine for at least that timeout: it sat
runnable on a run queue (``/proc/<pid>/task/<tid>/schedstat``, field 2: time spent
waiting to run, ns), or its virtual CPU was taken away by the host (``steal`` in
``/proc/stat``).  Neither figure comes from the product: a controller that is slow
(computes too long, sleeps, stops answering) is not waiting to run, so its failure is
never retried.

:class:`RunQueueWatch` samples, while a run's processes live, the loop tasks of every
descendant of this process, and each CPU's steal time, every ``period_s``;
:meth:`RunQueueWatch.longest_hold` is the most any one task (or CPU) was held back within
any window of a given length.  Which tasks: a bench's loops run at a real-time priority
(SCHED_FIFO, hil/runtime/rtsetup.py), so a task counts while it has one; its start-up
before that (imports, the compiled code loading) can wait long on a busy machine, and
no timeout runs then.  Steal counts while such a task is watched.  Where no task of
the run gets a real-time priority (no privilege), the processes' main threads count,
start-up included: weaker evidence, and said so in the hold.
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass

PERIOD_S = 0.005          # a stall of 10 ms spans at least one whole sample interval
RESCAN_S = 0.05           # new processes (the rig child) are found this often
USER_HZ = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


@dataclass(frozen=True)
class Hold:
    seconds: float        # held back this long within the window
    who: str              # "pid 123 (python) task 125" or "cpu1 steal"

    def __str__(self) -> str:
        return f"{self.who} held back {self.seconds * 1e3:.1f} ms"


def _read(path: str) -> str | None:
    try:
        with open(path, "rb") as f:
            return f.read(4096).decode("ascii", "replace")
    except OSError:
        return None


def _children(pid: int) -> list[int]:
    out = []
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tasks:
        text = _read(f"/proc/{pid}/task/{tid}/children")
        if text:
            out += [int(c) for c in text.split()]
    return out


def descendants(root: int) -> list[int]:
    seen, todo = [], [root]
    while todo and len(seen) < 4096:           # bounded: a fork bomb is not our business
        for c in _children(todo.pop()):
            if c not in seen:
                seen.append(c)
                todo.append(c)
    return seen


RT_POLICIES = {"1": "SCHED_FIFO", "2": "SCHED_RR"}


def _policy(pid: int, tid: str) -> str | None:
    text = _read(f"/proc/{pid}/task/{tid}/stat")
    if not text or ")" not in text:
        return None
    fields = text.rsplit(")", 1)[1].split()
    return fields[38] if len(fields) > 38 else None      # field 41 of proc(5): policy


def _steal_s() -> list[float]:
    text = _read("/proc/stat") or ""
    out = []
    for line in text.splitlines():
        f = line.split()
        if f and f[0].startswith("cpu") and f[0] != "cpu" and len(f) > 8:
            out.append(int(f[8]) / USER_HZ)
    return out


class RunQueueWatch:
    """Context manager: samples the run-queue wait of this process's descendants."""

    def __init__(self, period_s: float = PERIOD_S, root: int | None = None):
        self.period_s = period_s
        self.root = os.getpid() if root is None else root
        self.series: dict[str, list[tuple[float, float]]] = {}   # who -> [(t, held_s)]
        self._mains: dict[str, list[tuple[float, float]]] = {}   # used if series stays empty
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="runqueue-watch", daemon=True)

    def __enter__(self) -> "RunQueueWatch":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        rt: list[tuple[str, str]] = []           # (who, schedstat path) of real-time tasks
        mains: list[tuple[str, str]] = []        # main threads, for a run without any
        next_scan = 0.0
        while True:
            t = time.monotonic()
            if t >= next_scan:
                rt, mains = [], []
                for pid in descendants(self.root):
                    comm = (_read(f"/proc/{pid}/comm") or "?").strip()
                    try:
                        tids = os.listdir(f"/proc/{pid}/task")
                    except OSError:
                        continue
                    for tid in tids:
                        path = f"/proc/{pid}/task/{tid}/schedstat"
                        policy = RT_POLICIES.get(_policy(pid, tid))
                        if policy:
                            rt.append((f"pid {pid} ({comm}) task {tid} ({policy})", path))
                        elif tid == str(pid):
                            mains.append((f"pid {pid} ({comm}) main thread (no real-time "
                                          "priority: start-up included)", path))
                next_scan = t + RESCAN_S
            self._sample(t, rt, self.series)
            self._sample(t, mains, self._mains)
            if rt:
                for cpu, s in enumerate(_steal_s()):
                    self.series.setdefault(f"cpu{cpu} steal", []).append((t, s))
            if self._stop.wait(self.period_s):
                return

    @staticmethod
    def _sample(t: float, tasks, into: dict) -> None:
        for who, path in tasks:
            text = _read(path)
            if text:
                into.setdefault(who, []).append((t, int(text.split()[1]) / 1e9))

    def longest_hold(self, window_s: float) -> Hold | None:
        """The most one task or CPU was held back within any ``window_s`` (widened by
        one sample interval each side, the resolution of the samples); None if nothing
        was sampled."""
        w = window_s + 2 * self.period_s
        best = None
        for who, s in (self.series or self._mains).items():
            j = 0
            for i in range(len(s)):
                while s[i][0] - s[j][0] > w:
                    j += 1
                held = s[i][1] - s[j][1]
                if best is None or held > best.seconds:
                    best = Hold(held, who)
        return best


def machine_late(watch: RunQueueWatch, needed_s: float, window_s: float) -> Hold | None:
    """The hold that shows the machine made the run late: one task or CPU held back at
    least ``needed_s`` within ``window_s``; None if there was no such hold."""
    h = watch.longest_hold(window_s)
    return h if h is not None and h.seconds >= needed_s else None
