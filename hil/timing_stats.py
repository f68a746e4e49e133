"""Timing statistics for the real-time loop: record in O(1), summarise afterwards.

The loop records one value per tick (wake-up lateness, phase durations) into a
:class:`LatencyRecorder`: a preallocated ``int64`` numpy ring buffer.  Recording is a
few attribute updates and one array store, with no new containers, so nothing reaches
the garbage collector.  Percentiles are computed only when asked, after (or beside) the run.

Ring, not drop: when more than ``capacity`` values arrive, the oldest are overwritten, so
percentiles describe the most recent ``capacity`` ticks of a long soak.  ``count``,
``max`` and ``mean`` are kept as running scalars and always cover the whole run, so a
stall early in a soak is never lost from the maximum.
"""
from __future__ import annotations

import numpy as np

#: Percentiles reported by :meth:`LatencyRecorder.summary` (key suffix, q in percent).
PERCENTILES = (("p50", 50.0), ("p99", 99.0), ("p99_9", 99.9))


class LatencyRecorder:
    """Fixed-capacity recorder of nanosecond values (a ring buffer; see module docstring)."""

    def __init__(self, capacity: int = 1 << 18):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        # np.full writes every element: the pages are faulted in here, not in the loop
        # (np.zeros would hand back lazily-mapped calloc pages).
        self._buf = np.full(capacity, 0, dtype=np.int64)
        self._cap = capacity
        self.reset()

    def reset(self) -> None:
        self._i = 0  # next slot to write
        self.count = 0  # values recorded over the whole run (may exceed capacity)
        self._max = -(1 << 63)  # a sentinel, not None: one comparison per record
        self._sum = 0

    @property
    def capacity(self) -> int:
        return self._cap

    def record(self, value_ns: int) -> None:
        """Store one value. O(1); called once per tick, so keep it to a few bytecodes."""
        i = self._i
        self._buf[i] = value_ns
        i += 1
        self._i = 0 if i == self._cap else i
        self.count += 1
        self._sum += value_ns
        if value_ns > self._max:
            self._max = value_ns

    def values_ns(self) -> np.ndarray:
        """The retained values, oldest first (a copy)."""
        if self.count <= self._cap:
            return self._buf[: self.count].copy()
        return np.concatenate((self._buf[self._i :], self._buf[: self._i]))

    def summary(self) -> dict:
        """count, retained, min/p50/p99/p99.9/max/mean in µs (None when empty).

        Percentiles and min use numpy's default (linear) interpolation over the retained
        window; ``max_us``/``mean_us`` cover every value ever recorded.
        """
        v = self.values_ns()
        out: dict = {"count": self.count, "retained": int(v.size)}
        if v.size == 0:
            out.update({"min_us": None, **{f"{k}_us": None for k, _ in PERCENTILES}})
            out.update({"max_us": None, "mean_us": None})
            return out
        qs = np.percentile(v, [q for _, q in PERCENTILES])
        out["min_us"] = float(v.min()) / 1e3
        for (key, _), val in zip(PERCENTILES, qs):
            out[f"{key}_us"] = float(val) / 1e3
        out["max_us"] = self._max / 1e3
        out["mean_us"] = self._sum / self.count / 1e3
        return out

    def histogram(self, bins: int | np.ndarray = 100) -> tuple[np.ndarray, np.ndarray]:
        """``(counts, edges_us)`` of the retained values, as ``numpy.histogram`` gives them."""
        return np.histogram(self.values_ns() / 1e3, bins=bins)


def safe_ratio(value: float | None, baseline: float | None) -> float | None:
    """``value / baseline``, or None when either is missing or the baseline is zero.

    Used for ``lateness_ratio_p99`` (loop ÷ cyclictest): no baseline, no ratio, rather
    than a misleading inf or 0.
    """
    if value is None or baseline is None or baseline == 0:
        return None
    return value / baseline
