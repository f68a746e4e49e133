"""Time series in fixed memory, whatever the run's length.

A run records one row per tick (the controller's view, the rig's physics, the offline
loop).  An hour at 1 kHz is 3.6 M rows: kept whole, each node would hold hundreds of MB
(and ``mlockall`` would lock them).  The rule here, stated in every result as
``series_stride``: every tick is kept until the buffer's ``capacity`` rows are full; then
every other kept row is dropped and from then on only every 2nd tick is kept; when full
again, every 4th; and so on.  So the series always spans the whole run at a uniform
spacing of ``stride`` ticks, in at most ``capacity`` rows; nothing is cut off at the end.

Cost: ``append`` is one array store (one row assignment) and a few int operations per
tick; a compaction (one half-size copy, once per doubling of the run) happens
log2(n/capacity) times in a run.  Figures computed from a decimated series (tracking
metrics of a soak) say so through ``series_stride``.

The rule is one function, :func:`series_offer`, over the counters ``meta``: this
object runs it in Python on a list, the compiled offline loop (hil/runtime/closed_loop.py)
compiled on an array it then hands back (``counters`` / ``set_counters``).
"""
from __future__ import annotations

import numpy as np

from hil.physics.jit import njit, py

DEFAULT_CAPACITY = 1 << 17      # 131 072 rows: 2.2 min of 1 kHz ticks at full rate
# the counters: rows held, ticks per row, ticks to skip before the next kept one, rows offered
N, STRIDE, SKIP, TICKS, META_SIZE = range(5)


@njit
def series_offer(meta, capacity):
    """One tick offered: the row it goes to (-1: not kept) and whether the buffer must be
    compacted first (every other row dropped: rows 2r move to r)."""
    meta[TICKS] += 1
    if meta[SKIP] > 0:
        meta[SKIP] -= 1
        return -1, False
    full = meta[N] == capacity
    if full:
        # rows were at ticks 0, s, ..., (capacity - 1) s; the even ones stay, and the tick
        # arriving now, capacity * s, is the next one at the doubled stride: keep it
        meta[N] = capacity // 2
        meta[STRIDE] *= 2
    row = meta[N]
    meta[N] += 1
    meta[SKIP] = meta[STRIDE] - 1
    return row, full


class SeriesBuffer:
    __slots__ = ("columns", "capacity", "_buf", "_meta")

    def __init__(self, columns: tuple[str, ...], capacity: int = DEFAULT_CAPACITY):
        if capacity < 2 or capacity % 2:
            raise ValueError(f"capacity must be an even number >= 2, got {capacity}")
        self.columns = tuple(columns)
        self.capacity = capacity
        # np.full touches every page now, not in the loop (np.zeros maps them lazily)
        self._buf = np.full((capacity, len(self.columns)), 0.0)
        self._meta = [0, 1, 0, 0]

    n = property(lambda self: self._meta[N], doc="rows held")
    stride = property(lambda self: self._meta[STRIDE], doc="ticks per row")
    ticks = property(lambda self: self._meta[TICKS], doc="rows offered")

    def append(self, row) -> None:
        """Offer one tick's row (a tuple in column order)."""
        i, full = py(series_offer)(self._meta, self.capacity)
        if full:
            self._buf[: self.capacity // 2] = self._buf[0:self.capacity:2]
        if i >= 0:
            self._buf[i] = row

    # -- for a compiled writer ------------------------------------------------------------
    @property
    def rows(self) -> np.ndarray:
        """The row array itself (capacity x columns), for a compiled loop that writes it."""
        return self._buf

    def counters(self) -> np.ndarray:
        return np.array(self._meta, dtype=np.int64)

    def set_counters(self, meta) -> None:
        self._meta = [int(x) for x in meta]

    # -- reading ------------------------------------------------------------------------
    def column(self, name: str) -> np.ndarray:
        return self._buf[: self.n, self.columns.index(name)].copy()

    def as_dict(self) -> dict[str, np.ndarray]:
        return {c: self._buf[: self.n, i].copy() for i, c in enumerate(self.columns)}

    def last(self, name: str) -> float | None:
        return float(self._buf[self.n - 1, self.columns.index(name)]) if self.n else None
