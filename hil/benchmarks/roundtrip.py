"""Round trips through an echo peer in another process: the bus's own floor.

One implementation for every benchmark that needs it (``hil.benchmarks.protocol``,
``hil.benchmarks.local_bus``, ``sma-hil latency``): start ``drivers.transports.echo`` on a bus
table, wait until it answers, then send a raw frame at a fixed rate on an absolute grid
(late ticks are skipped, never bursted) and time each echo.  ``REPLY_OFFSET``: the echo
answers on ID + 0x400, since some buses hand a sender its own frames back.
"""
from __future__ import annotations

import json
import select
import socket
import subprocess
import sys
import time

import can
import numpy as np

from drivers.transports.echo import REPLY_OFFSET
from drivers.errors import TransportError

RAW_ID = 0x010
UDP_GROUP = "239.74.163.2"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return s.getsockname()[1]


def udp_loopback_table() -> dict:
    """python-can's multicast datagrams kept on this host (``sma_udp_loopback``)."""
    return {"interface": "sma_udp_loopback", "channel": UDP_GROUP,
            "kwargs": {"port": free_udp_port(), "fd": False}}


def start_peer(table: dict, seconds: float) -> subprocess.Popen:
    """``drivers.transports.echo`` on ``table`` for ``seconds``; returns once its bus is open."""
    child = subprocess.Popen([sys.executable, "-m", "drivers.transports.echo", "--bus", json.dumps(table),
                              "--seconds", str(seconds), "--peer"], stdout=subprocess.PIPE,
                             text=True)
    ready, _, _ = select.select([child.stdout], [], [], 20.0)
    if not ready or child.stdout.readline().strip() != "ready":
        child.kill()
        child.wait()
        raise TransportError(f"the echo peer on {table['interface']} did not start within 20 s")
    return child


def stop_peer(child: subprocess.Popen) -> None:
    child.terminate()
    try:
        child.wait(timeout=10)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()
    if child.stdout is not None:
        child.stdout.close()


def ping(bus: can.BusABC, seq: int, timeout_s: float) -> int | None:
    """One raw round trip in ns, or None if the echo did not come within ``timeout_s``."""
    msg = can.Message(arbitration_id=RAW_ID, data=bytes((seq, 0, 0, 0, 0, 0, 0, 0)),
                      is_extended_id=False, check=False)
    start = time.perf_counter_ns()
    bus.send(msg, 0.01)
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        reply = bus.recv(left)
        if reply is not None and reply.arbitration_id == RAW_ID + REPLY_OFFSET \
                and reply.data[0] == seq:
            return time.perf_counter_ns() - start
    return None


def wait_answered(bus: can.BusABC, what: str, timeout_s: float = 10.0) -> None:
    """Until the peer echoes (a multicast join settles); TransportError after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if ping(bus, 0, 0.05) is not None:
            return
    raise TransportError(f"no echo from the {what} peer within {timeout_s:g} s")


def paced(seconds: float, rate_hz: float, fn, stop=None) -> int:
    """Call ``fn(k)`` on an absolute grid at ``rate_hz`` for ``seconds`` (or until
    ``stop()`` is true); ticks already late are skipped (no catch-up burst).  Returns how
    many ticks ran."""
    period, n = 1.0 / rate_hz, int(seconds * rate_hz)
    t0, k, ran = time.perf_counter(), 0, 0
    while k < n and not (stop is not None and stop()):
        wait = t0 + k * period - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        fn(k)
        ran += 1
        k = max(k + 1, int((time.perf_counter() - t0) / period))
    return ran


def round_trips(bus: can.BusABC, seconds: float, rate_hz: float = 1000.0,
                timeout_s: float = 0.005, stop=None) -> tuple[np.ndarray, int]:
    """Raw round trips (ns) at ``rate_hz``, and how many were sent (``stop``: a callable,
    true to end early)."""
    out: list[int] = []

    def one(k):
        r = ping(bus, k & 0xFF, timeout_s)
        if r is not None:
            out.append(r)
    sent = paced(seconds, rate_hz, one, stop)
    return np.asarray(out, dtype=np.int64), sent


def summary_us(samples_ns, sent: int | None = None) -> dict:
    """count, p50/p99/p99.9/max in µs (None when empty), lost if ``sent`` is given."""
    a = np.asarray(samples_ns, dtype=float) / 1e3
    out = {"count": int(a.size)}
    for key, q in (("p50_us", 50), ("p99_us", 99), ("p99_9_us", 99.9)):
        out[key] = float(np.percentile(a, q)) if a.size else None
    out["max_us"] = float(a.max()) if a.size else None
    if sent is not None:
        out["lost"] = sent - int(a.size)
    return out
