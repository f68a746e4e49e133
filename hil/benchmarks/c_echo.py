"""The C echo: the rig firmware's host port answering each EncoderReport at once with a
zero-duty HeaterCommand echoing its seq, and nothing else (``rig_posix --echo``): what a
C process on the bench's bus costs, the floor beside the raw python-can echo in
``sma-hil latency``.  Measured like the raw echo (``hil.benchmarks.roundtrip``: an absolute 1 kHz
grid, late ticks skipped, 5 ms to answer): a report with valid E2E out, the command with
its seq in, timed in this process."""
from __future__ import annotations

import os
import select
import signal
import subprocess
import time

import can
import numpy as np

from drivers.transports.bus import open_bus
from drivers.errors import ConfigError, TransportError
from drivers.protocol import load_protocol
from hil.benchmarks.roundtrip import paced
from hil.sil import firmware


def start(cfg, exe: str) -> subprocess.Popen:
    """The port in echo mode on the bench's (claimed) bus, scheduled as the rig's."""
    bus = cfg.bus.replaced(exclusive=False) if cfg.bus.interface == "sma_local" else cfg.bus
    argv = [exe, *firmware.link_args(bus), "--echo", "--parent-pid", str(os.getpid()),
            *firmware.realtime_args(cfg)]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready, _, _ = select.select([p.stdout], [], [], 10.0)
    if not ready or not p.stdout.readline().startswith("READY"):
        p.kill()
        p.wait()
        raise TransportError(f"the C echo did not start: {p.stderr.read().strip()[-300:]}")
    return p


def stop(p: subprocess.Popen) -> None:
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(5)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
    for f in (p.stdout, p.stderr):
        f.close()


class _Pinger:
    def __init__(self, bus):
        proto = load_protocol()
        self.bus, self.sender = bus, proto.sender("EncoderReport")
        self.report_id = proto.codec("EncoderReport").frame_id
        self.command_id = proto.codec("HeaterCommand").frame_id

    def ping(self, seq: int, timeout_s: float) -> int | None:
        msg = can.Message(arbitration_id=self.report_id, is_extended_id=False,
                          data=self.sender.encode((seq, 0.0, 0.0)), check=False)
        t0 = time.perf_counter_ns()
        self.bus.send(msg, 0.01)
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            m = self.bus.recv(left)
            if m is not None and m.arbitration_id == self.command_id and m.data[2] == seq:
                return time.perf_counter_ns() - t0
        return None


def round_trips(cfg, exe: str, seconds: float, stop_flag=None,
                timeout_s: float = 0.005) -> tuple[np.ndarray, int]:
    """Round trips (ns) through the C echo for ``seconds`` at 1 kHz, and how many were sent."""
    child = start(cfg, exe)
    try:
        joined = cfg.bus.replaced(exclusive=False) if cfg.bus.interface == "sma_local" else cfg.bus
        with open_bus(joined) as bus:
            p = _Pinger(bus)
            end = time.monotonic() + 10.0
            while p.ping(0, 0.05) is None:          # until it answers (it joined the channel)
                if time.monotonic() > end:
                    raise TransportError("no answer from the C echo within 10 s")
            out: list[int] = []

            def one(k):
                r = p.ping((k + 1) & 0xFF, timeout_s)
                if r is not None:
                    out.append(r)
            sent = paced(seconds, 1000.0, one,
                         None if stop_flag is None else (lambda: stop_flag.set))
            return np.asarray(out, dtype=np.int64), sent
    finally:
        stop(child)


def binary_or_why() -> tuple[str | None, str | None]:
    """The host port's binary for the C echo, or (None, why it is not run)."""
    try:
        return firmware.binary(quiet=True), None
    except ConfigError as err:
        return None, f"not run: {err.problem}"


def measure(cfg, exe: str, seconds: float, stop_flag=None) -> tuple[np.ndarray, int]:
    """``round_trips`` with this end scheduled as for the raw echo (``sma-hil latency``)."""
    from hil.bench import assembly
    from hil.runtime.rtsetup import restore
    rt = assembly.realtime(cfg, cfg.runner.cpu).apply()
    try:
        return round_trips(cfg, exe, seconds, stop_flag)
    finally:
        restore(rt)
