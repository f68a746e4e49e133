"""The C rig's host port under test: a fake plant on the pin link that records what the
pins drive and answers with fixed readings (no model: the oracle is what the firmware
was sent on the bus), and the port started against it."""
from __future__ import annotations

import os
import select
import socket
import subprocess
import tempfile
import threading
import time

from hil.sil import firmware, pin_link as pl


class FakePlant:
    """A pin-link server in a private directory: every request is kept (``requests``),
    answered with ``counts`` and the temperatures (mK, None: unreadable)."""

    def __init__(self, counts: int = 0, temp_mK=(20_000, 20_000), encoder: bool = True):
        self.dir = tempfile.mkdtemp(prefix="sma-hil-pins-")      # 0700, ours
        self.path = os.path.join(self.dir, "plant.sock")
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.listener.bind(self.path)
        self.listener.listen(1)
        self.counts, self.temp_mK, self.encoder = counts, list(temp_mK), encoder
        self.requests: list[pl.Request] = []
        self.wall_ns: list[int] = []            # CLOCK_MONOTONIC when each request came
        self.conn = None
        self.closed_by_port = False
        self._stop = False
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        ready, _, _ = select.select([self.listener], [], [], 30)
        if not ready:
            return
        self.conn, _ = self.listener.accept()
        while not self._stop:
            r, _, _ = select.select([self.conn], [], [], 0.05)
            if not r:
                continue
            buf = self.conn.recv(pl.REQUEST_SIZE + 1)
            if not buf:
                self.closed_by_port = True
                return
            req = pl.parse_request(buf)
            self.requests.append(req)
            self.wall_ns.append(time.monotonic_ns())
            if req.kind == pl.SAMPLE:
                tp, tn = self.temp_mK
                try:
                    self.conn.send(pl.reply(req.number, self.counts, tp or 0, tn or 0,
                                            tp is not None, tn is not None, self.encoder))
                except OSError:
                    self.closed_by_port = True
                    return

    def wait_for(self, pred, timeout_s: float = 5.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for r in reversed(self.requests):
                if pred(r):
                    return r
            time.sleep(0.005)
        return None

    def close(self):
        self._stop = True
        self._thread.join(2)
        for s in (self.conn, self.listener):
            if s is not None:
                s.close()
        try:
            os.unlink(self.path)
            os.rmdir(self.dir)
        except OSError:
            pass


def start_port(bus_args, pins_path: str, extra=()) -> subprocess.Popen:
    """The host port on ``bus_args`` (``--bus ... --channel ...``), its READY line read."""
    p = subprocess.Popen([firmware.binary(quiet=True), *bus_args, "--pins", pins_path, *extra],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    assert line.startswith("READY"), (line, p.stderr.read() if p.poll() is not None else "")
    return p
