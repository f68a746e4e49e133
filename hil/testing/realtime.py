"""The bench in real time: what ``sma-hil run`` does, as processes of this test's own.

- The rig: ``sma-hil rig`` as a :class:`~hil.runtime.rigproc.RigProcess` child (dies with
  this process), with its control channel on stdin (``hil.nodes.rig_control``): faults are
  injected into the running rig, scheduled on its own clock.
- The controller: ``sma-hil run BENCH --external-rig`` as a second child on the same
  channel (``--parent-pid``: it stops, heaters off, when this process dies).  Not a thread
  of the test process: its loop would share the interpreter with pytest and the monitor,
  and its real-time settings (SCHED_FIFO, mlockall, GC off) would apply to pytest too.
- The monitor: a bus of this process on the channel, read by a thread that decodes and
  records every frame (``hil.testing.signals``) and writes the trace.

Channel: on ``sma_local`` (the default) each bench claims a private channel
(``drivers.transports.bus.claim``); the monitor opens it first, exclusively, so nothing else is on
it, and the children join it.  Other interfaces are what the bench file says (a shared
SocketCAN interface is shared: run benches on it one at a time).  ``sma_serial`` is a
point-to-point link with no room for a monitor: refused.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

from drivers.errors import ConfigError
from hil.runtime.rigproc import RigProcess
from hil.runtime.session import Session
from hil.testing.bench import Bench
from hil.testing.spec import BenchError, BenchSpec

BENCH_MAX_S = 86_400.0       # the children's own backstop: a bench lives as long as its test
START_TIMEOUT_S = 60.0       # a cold numba cache compiles the plant first (tens of seconds)
RIG_WAIT_S = 60.0            # the controller's wait for a report (an external rig's too)
STOP_TIMEOUT_S = 10.0
POLL_S = 0.002               # how often a wait_for looks at new frames
ALIVE_CHECK_S = 0.1          # how often the children are checked while waiting


def python_can_args(bus_cfg) -> dict:
    """``can.Bus(**args)`` joins the bench's bus (what ``Bench.bus_config`` gives)."""
    args = {"interface": bus_cfg.interface, "channel": bus_cfg.channel, **bus_cfg.bus_kwargs()}
    if bus_cfg.interface == "sma_local":
        args["exclusive"] = False
    return args


def fault_text(f) -> str:
    mag = "" if f.magnitude is None else f"={f.magnitude!r}"
    return f"{f.kind}@{f.start_s!r}+{f.duration_s!r}:{f.direction}{mag}"


class RealtimeBench(Bench):
    mode = "realtime"

    def __init__(self, spec: BenchSpec):
        super().__init__(spec)
        cfg = self.config
        if cfg.bus.interface == "sma_serial":
            raise ConfigError(cfg.path, "bus.interface", "sma_serial is a point-to-point link: "
                              "a bench cannot monitor it beside the rig or the controller; "
                              "use sma_local or SocketCAN")
        if not self.virtual_rig and cfg.bus.interface == "sma_local" and cfg.bus.channel is None:
            raise ConfigError(cfg.path, "bus.channel", "an external rig on sma_local is on a "
                              "channel of its own: name it (bus.channel, or --sma-set)")
        # an external rig is on the channel already: join it
        self._session = s = Session(cfg.bus, join=not self.virtual_rig)
        bus_cfg, child_sets = s.bus_cfg, s.child_sets
        self.bus_config = python_can_args(bus_cfg)
        self.rig_proc: RigProcess | None = None
        self.ctl_proc: subprocess.Popen | None = None
        self._ended: set[str] = set()    # processes ended on purpose (killed, stopped)
        self._timers: dict[int, threading.Timer] = {}
        self._next_kill = 1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._monitor_error: str | None = None
        self._ctl_log = None
        self._work = s.work()
        self.t0 = time.monotonic()
        try:
            self.bus = s.open()                  # first on a private channel: exclusive
            self.t0 = time.monotonic()
            self._open_trace(str(bus_cfg.channel))
            self._thread = threading.Thread(target=self._monitor, name="sma-bench-monitor",
                                            daemon=True)
            self._thread.start()
            sets = [a for o in (*spec.overrides, *child_sets) for a in ("--set", o)]
            if self.virtual_rig:
                self.rig_proc = s.start_rig(lambda work: RigProcess(
                    self.bench_path, work, BENCH_MAX_S, sets, silence_exit_s=BENCH_MAX_S,
                    control=True))
            if self.controller:
                self.ctl_proc = self._start_controller(sets)
            self._wait_started()
        except BaseException:
            self.closed = True
            self._shutdown()
            if self.trace is not None:
                self.trace.close()
            raise

    def _start_controller(self, sets) -> subprocess.Popen:
        self._ctl_log = open(os.path.join(self._work, "controller.log"), "w")
        cmd = [sys.executable, "-m", "hil", "run", self.bench_path, "--external-rig",
               "--quiet", "--duration", repr(BENCH_MAX_S), "--rig-wait-s", repr(RIG_WAIT_S),
               "--parent-pid", str(os.getpid()), *sets]
        return subprocess.Popen(cmd, stdout=self._ctl_log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)

    def _wait_started(self) -> None:
        """Until the controller's first ControllerStatus (or, without one, the rig's
        first EncoderReport) is on the bus."""
        name = "ControllerStatus" if self.controller else "EncoderReport" if self.virtual_rig else None
        if name is None:
            return
        ring = self.store.rings[name]
        if not self._advance(START_TIMEOUT_S, lambda: ring.count > 0):
            raise BenchError(f"no {name} on {self.bus_config} within {START_TIMEOUT_S:g} s "
                             "of the start")

    def _monitor(self) -> None:
        bus, store, trace = self.bus, self.store, self.trace
        try:
            while not self._stop.is_set():
                msg = bus.recv(0.05)
                if msg is None:
                    continue
                store.observe(msg, time.monotonic() - self.t0)
                if trace is not None:
                    trace.write(msg)
        except Exception as err:          # reported by the test's next wait (_check_alive)
            if not self._stop.is_set():
                self._monitor_error = f"the bench's monitor failed: {type(err).__name__}: {err}"

    # -- time -------------------------------------------------------------------------
    def time(self) -> float:
        return time.monotonic() - self.t0

    def _advance(self, seconds: float, until=None) -> bool:
        end = time.monotonic() + seconds
        next_check = 0.0
        while True:
            if until is not None and until():
                return True
            now = time.monotonic()
            if now >= next_check:
                self._check_alive()
                next_check = now + ALIVE_CHECK_S
            if now >= end:
                return False
            time.sleep(min(end - now, POLL_S if until is not None else ALIVE_CHECK_S))

    def _check_alive(self) -> None:
        if self.closed:
            return
        if self._monitor_error:
            raise BenchError(self._monitor_error)
        if self.rig_proc is not None and "rig" not in self._ended:
            why = self.rig_proc.exit_reason()
            if why:
                raise BenchError(why)
        p = self.ctl_proc
        if p is not None and "controller" not in self._ended and p.poll() is not None:
            how = (f"killed by {signal.Signals(-p.returncode).name}" if p.returncode < 0
                   else f"exit status {p.returncode}")
            raise BenchError(f"the controller process ended ({how}): {self._controller_tail()}")

    def _controller_tail(self) -> str:
        try:
            with open(os.path.join(self._work, "controller.log")) as f:
                lines = [ln.strip() for ln in f if ln.strip()]
        except OSError:
            lines = []
        return lines[-1] if lines else "no output"

    def _rig_latency(self) -> dict | None:
        if not self._rig_alive() or not self.virtual_rig:
            return None
        return json.loads(self._rig_command("stats", split=False)[3:])["latency_us"]

    # -- faults -----------------------------------------------------------------------
    def _rig_command(self, line: str, split: bool = True):
        answer = self.rig_proc.command(line)
        if not answer.startswith("OK "):
            raise BenchError(f"the virtual rig refused {line!r}: {answer}")
        return answer.split() if split else answer

    def _inject_live(self, fault):
        _ok, key, start_ns = self._rig_command(f"fault {fault_text(fault)}")
        start_ns = int(start_ns)
        return int(key), None if start_ns < 0 else start_ns * 1e-9 - self.t0

    def _clear_live(self, key) -> float | None:
        if not self._rig_alive():
            return None
        return int(self._rig_command(f"clear {key}")[2]) * 1e-9 - self.t0

    def _kill_at(self, which: str, at_s: float) -> int:
        key, self._next_kill = self._next_kill, self._next_kill + 1
        timer = threading.Timer(max(0.0, at_s - self.time()), self._kill, (which,))
        timer.daemon = True
        self._timers[key] = timer
        timer.start()
        return key

    def _kill(self, which: str) -> None:
        self._ended.add(which)               # before the kill: its death is expected
        proc = self.ctl_proc if which == "controller" else self.rig_proc.proc
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGKILL)

    def _cancel_kill(self, key) -> None:
        timer = self._timers.pop(key, None)
        if timer is not None:
            timer.cancel()

    # -- teardown ---------------------------------------------------------------------
    def _stop_controller(self) -> bool:
        p = self.ctl_proc
        if p is None or "controller" in self._ended or p.poll() is not None:
            return False
        self._ended.add("controller")
        p.send_signal(signal.SIGTERM)        # its orderly stop: IDLE, then heaters off last
        try:
            p.wait(STOP_TIMEOUT_S)
            return True
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            self.problems.append(f"the controller did not stop within {STOP_TIMEOUT_S:g} s "
                                 "of SIGTERM: killed")
            return False

    def _rig_alive(self) -> bool:
        if not self.virtual_rig:
            return True                      # an external rig: its RigStatus will tell
        return self.rig_proc is not None and self.rig_proc.proc.poll() is None

    def _shutdown(self) -> None:
        for timer in self._timers.values():
            timer.cancel()
        try:
            if self.ctl_proc is not None and self.ctl_proc.poll() is None:
                self.ctl_proc.kill()
                self.ctl_proc.wait()
            if self.rig_proc is not None:
                self.rig_proc.stop(STOP_TIMEOUT_S)
        finally:
            self._stop.set()
            if self._thread is not None:
                self._thread.join(5.0)
            if self._ctl_log is not None:
                self._ctl_log.close()
            self._session.close()         # the monitor's bus, the rig (stopped), the run dir
