"""Timing statistics for the real-time loop: record in O(1), summarise afterwards.

The loop records one value per tick (wake-up lateness, phase durations) into a
:class:`LatencyRecorder`: a preallocated ``int64`` numpy ring buffer.  Recording is a
few attribute updates and one array store, with no new containers, so nothing reaches
the garbage collector.  Percentiles are computed only when asked, after (or beside) the run.

Whole run, fixed memory: every value also goes into a log-linear histogram (the
HdrHistogram layout: 64 sub-buckets per power of two, 2 048 buckets up to 2**37 ns), so
percentiles always cover *every* value recorded.  While the run fits the ring
(``capacity`` values) they are exact (numpy, linear interpolation); beyond, they come
from the histogram, nearest rank, within ``HIST_REL_ERROR`` (0.8 %) of the exact value.
The ring keeps the most recent ``capacity`` raw values for histograms and plots.
``count``, ``max`` and ``mean`` are running scalars over the whole run.
"""
from __future__ import annotations

import numpy as np

#: Percentiles reported by :meth:`LatencyRecorder.summary` (key suffix, q in percent).
PERCENTILES = (("p50", 50.0), ("p99", 99.0), ("p99_9", 99.9))
SUB_BITS = 7                                # 2**(SUB_BITS-1) = 64 sub-buckets per octave
HALF = 1 << (SUB_BITS - 1)
N_BUCKETS = (37 - SUB_BITS + 1) * HALF + HALF   # up to 2**37 ns (137 s); larger: last bucket
HIST_REL_ERROR = 0.5 / HALF                 # midpoint of a bucket 1/64 wide


def bucket_of(v: int) -> int:
    """Histogram bucket of a value >= 0 (exact below 128)."""
    shift = v.bit_length() - SUB_BITS
    if shift <= 0:
        return v
    i = (shift << (SUB_BITS - 1)) + (v >> shift)
    return i if i < N_BUCKETS else N_BUCKETS - 1


def bucket_mid(i: int) -> float:
    """The value a bucket stands for: the middle of its range."""
    if i < 2 * HALF:
        return float(i)
    shift = (i >> (SUB_BITS - 1)) - 1
    mant = i - (shift << (SUB_BITS - 1))
    return ((mant << shift) + ((mant + 1) << shift) - 1) / 2.0


def hist_percentiles(counts, qs) -> list[float]:
    """Nearest-rank percentiles (q in %) of a bucket histogram."""
    c = np.cumsum(np.asarray(counts, dtype=np.int64))
    total = int(c[-1])
    out = []
    for q in qs:
        rank = max(1, int(np.ceil(q / 100.0 * total)))
        out.append(bucket_mid(int(np.searchsorted(c, rank))))
    return out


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
        self._hist = [0] * N_BUCKETS   # a list: one indexed add per record, no numpy scalar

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
        if value_ns < 0:
            value_ns = 0
        shift = value_ns.bit_length() - SUB_BITS      # bucket_of, inlined: hot path
        b = value_ns if shift <= 0 else (shift << (SUB_BITS - 1)) + (value_ns >> shift)
        self._hist[b if b < N_BUCKETS else N_BUCKETS - 1] += 1

    def values_ns(self) -> np.ndarray:
        """The retained values, oldest first (a copy)."""
        if self.count <= self._cap:
            return self._buf[: self.count].copy()
        return np.concatenate((self._buf[self._i :], self._buf[: self._i]))

    def last_ns(self, n: int) -> np.ndarray:
        """The newest ``n`` values (at most the retained ones), oldest first (a copy of
        just those: cheap enough for a live figure once a second beside the loop)."""
        n = min(n, self.count, self._cap)
        if n <= 0:
            return self._buf[:0].copy()
        i = self._i
        if n <= i:
            return self._buf[i - n:i].copy()
        return np.concatenate((self._buf[self._cap - (n - i):], self._buf[:i]))

    def summary(self) -> dict:
        """count, retained, min/p50/p99/p99.9/max/mean in µs (None when empty).

        Every figure covers every value recorded: exact while the ring holds them all,
        from the histogram beyond (``percentiles`` says which).
        """
        v = self.values_ns()
        out: dict = {"count": self.count, "retained": int(v.size)}
        if v.size == 0:
            out.update({"min_us": None, **{f"{k}_us": None for k, _ in PERCENTILES}})
            out.update({"max_us": None, "mean_us": None, "percentiles": None})
            return out
        if self.count <= self._cap:
            qs = np.percentile(v, [q for _, q in PERCENTILES])
            out["percentiles"] = "exact"
            out["min_us"] = float(v.min()) / 1e3
        else:
            qs = hist_percentiles(self._hist, [q for _, q in PERCENTILES])
            out["percentiles"] = f"histogram (within {HIST_REL_ERROR:.1%})"
            out["min_us"] = bucket_mid(next(i for i, c in enumerate(self._hist) if c)) / 1e3
        for (key, _), val in zip(PERCENTILES, qs):
            out[f"{key}_us"] = float(val) / 1e3
        out["max_us"] = self._max / 1e3
        out["mean_us"] = self._sum / self.count / 1e3
        return out

    def histogram_summary(self) -> dict:
        """count, percentiles, max and mean in µs from the whole-run histogram alone
        (nearest rank, within ``HIST_REL_ERROR``): cheap enough to answer a query from
        inside a running loop, where :meth:`summary` would sort the ring."""
        out: dict = {"count": self.count, "percentiles": None, "max_us": None, "mean_us": None,
                     **{f"{k}_us": None for k, _ in PERCENTILES}}
        if self.count:
            qs = hist_percentiles(self._hist, [q for _, q in PERCENTILES])
            out.update({f"{k}_us": float(v) / 1e3 for (k, _), v in zip(PERCENTILES, qs)})
            out.update(percentiles=f"histogram (within {HIST_REL_ERROR:.1%})",
                       max_us=self._max / 1e3, mean_us=self._sum / self.count / 1e3)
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


def pooled_ratio_interval(numerator_blocks, denominator_blocks, q: float = 50.0,
                          level: float = 0.95, resamples: int = 2000,
                          seed: int = 0) -> tuple[float, float] | None:
    """How precisely a ratio of pooled percentiles is known, from the spread between the
    blocks it was pooled from: a block bootstrap (resample whole blocks of each side with
    replacement, pool, take the ``q`` percentile of each side, divide), its central
    ``level`` interval by the percentile method.  Blocks, not samples, are resampled
    because on a shared machine the samples of one block move together (one block's
    median differs from the next by 15-20 %, docs/realtime.md) and are not independent.
    None when a side has fewer than two non-empty blocks: one block says nothing about
    the spread.  Deterministic for a given ``seed``."""
    num = [np.asarray(b, dtype=float) for b in numerator_blocks if len(b)]
    den = [np.asarray(b, dtype=float) for b in denominator_blocks if len(b)]
    if len(num) < 2 or len(den) < 2:
        return None
    rng = np.random.default_rng(seed)
    ratios = np.empty(resamples)
    for k in range(resamples):
        a = np.concatenate([num[i] for i in rng.integers(0, len(num), len(num))])
        b = np.concatenate([den[i] for i in rng.integers(0, len(den), len(den))])
        ratios[k] = np.percentile(a, q) / np.percentile(b, q)
    tail = 50.0 * (1.0 - level)
    lo, hi = np.percentile(ratios, (tail, 100.0 - tail))
    return float(lo), float(hi)
