"""Live figures from a real-time process, for whoever watches it (the console): one JSON
line at a time on a pipe, written without blocking.  When the reader lags and the pipe
is full the line is dropped and counted: the loop never waits for its watcher.  Window
figures cover what was recorded since the last line (about one second)."""
from __future__ import annotations

import json
import os

import numpy as np


class LiveWriter:
    def __init__(self, fd: int):
        # a file description of its own, non-blocking, for the same pipe: ``fd`` itself
        # stays blocking, so the process's other output (its summary at exit) is whole
        try:
            self.fd = os.open(f"/proc/self/fd/{fd}", os.O_WRONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError:                    # no /proc: share fd's description
            self.fd = os.dup(fd)
            os.set_blocking(self.fd, False)
        self.dropped = 0
        self._seen: dict[int, int] = {}
        # numpy's first percentile loads and builds what it needs (~20 ms, measured): here,
        # not in the loop's first live line
        np.percentile(np.arange(8, dtype=np.int64), [50.0, 99.0])

    def window(self, recorder) -> dict:
        """p50/p99 (us) of a ``LatencyRecorder``'s values since the last call for it."""
        key = id(recorder)
        n = min(recorder.count - self._seen.get(key, 0), recorder.capacity)
        self._seen[key] = recorder.count
        if n <= 0:
            return {"p50_us": None, "p99_us": None, "n": 0}
        p50, p99 = np.percentile(recorder.last_ns(n), [50.0, 99.0])
        return {"p50_us": float(p50) / 1e3, "p99_us": float(p99) / 1e3, "n": int(n)}

    def write(self, line: dict) -> None:
        data = (json.dumps(dict(line, dropped_lines=self.dropped)) + "\n").encode()
        try:
            if os.write(self.fd, data) != len(data):
                self.dropped += 1          # a partial line: the reader skips what it cannot parse
        except OSError:                    # BlockingIOError: full; others: the reader is gone
            self.dropped += 1
