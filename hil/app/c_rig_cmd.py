"""``sma-hil rig`` with ``rig.implementation = "c-sil"``: the C rig firmware as the bench's
rig.  This process is the simulated hardware (``hil.sil.plant_proc``); it starts the
firmware's host port (``hil.sil.firmware``) as its child on the bench's bus, serves its
pins, and writes the same results as the Python rig (``--json``: ``RigNode.stats``' keys,
from the firmware's own counters; ``--series``: the plant's series and the round trips
the firmware measured), so ``sma-hil run`` and everything that starts ``sma-hil rig``
(the latency blocks, the fault matrix's process rows, the console, the pytest plugin)
take either rig.

Lifecycle, as the Python rig's: with ``--parent-pid`` this process dies with its parent
(``hil.runtime.rigproc``) and the port with this process (PR_SET_PDEATHSIG on its side);
a port that dies or hangs up ends the rig at once, said on stderr, exit status 1; at the
end (duration, signal, a dead parent, silence) the port is stopped with SIGTERM and its
BYE awaited: its heaters go off at the pins, then the results are written.
"""
from __future__ import annotations

import dataclasses
import os
import select
import signal
import subprocess
import sys
import time

from drivers.transports.bus import claim
from drivers.errors import ConfigError, SmaHilError
from hil.app import rig_cmd
from hil.outcome import verdict as vd
from hil.bench import assembly
from hil.bench.checks import injectable_faults
from hil.nodes.faults import BUS_KINDS
from hil.runtime.loops import CONTROL_PERIOD_S, Memory, StopFlag
from hil.runtime.rigproc import PARENT_DIED, die_with_parent, orphaned
from hil.runtime.rtsetup import RealtimeRequest, restore
from hil.sil import firmware
from hil.sil.plant_proc import PinRig, PinServer, serve_one

READY_WAIT_S = 10.0
BYE_WAIT_S = 2.0
PORT_EXITS = {2: "bad usage", 3: "its link did not open", 4: "the pin link failed",
              5: "its parent died"}


class PortProcess:
    """The firmware's host port as a child of this process."""

    def __init__(self, argv: list[str]):
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     stdin=subprocess.DEVNULL, text=True)
        self.ready_line = ""

    def _how(self) -> str:
        rc = self.proc.returncode
        how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else \
            f"exit status {rc}" + (f", {PORT_EXITS[rc]}" if rc in PORT_EXITS else "")
        err = [ln for ln in (self.proc.stderr.read() or "").splitlines() if ln.strip()]
        return how + (f": {err[-1]}" if err else "")

    def wait_ready(self) -> str:
        ready, _, _ = select.select([self.proc.stdout], [], [], READY_WAIT_S)
        line = self.proc.stdout.readline() if ready else ""
        if line.startswith("READY"):
            self.ready_line = line.strip()
            return self.ready_line
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        rc, how = self.proc.returncode, self._how()
        if rc in (2, 3):          # the bench's (or the machine's) bad input, said by the port
            raise ConfigError("rig firmware", "start", how)
        raise SmaHilError(f"the rig firmware did not start ({how})")

    def exit_reason(self) -> str | None:
        if self.proc.poll() is None:
            return None
        return f"the rig firmware process died ({self._how()})"

    def stop(self, conn, rig) -> str | None:
        """SIGTERM, its last exchanges served until its BYE, then its exit; why it ended
        otherwise (None: stopped as asked)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            end = time.monotonic() + BYE_WAIT_S
            while conn is not None and not rig.bye and time.monotonic() < end:
                try:
                    if serve_one(conn, rig, 0.05) == "eof":
                        break
                except SmaHilError:
                    break
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return "the rig firmware did not stop within 7 s of SIGTERM: killed"
        rc = self.proc.returncode
        ok = rc in (0, 128 + signal.SIGTERM)
        return None if ok else f"the rig firmware ended with {self._how()}"


def port_argv(cfg, exe: str, pins_path: str, no_rt: bool) -> list[str]:
    skew = cfg.rig.clock_skew_ppm
    return [exe, *firmware.link_args(cfg.bus), "--pins", pins_path, *firmware.config_args(cfg),
            "--parent-pid", str(os.getpid()), *firmware.realtime_args(cfg, no_rt),
            *(["--skew-ppm", repr(skew)] if skew else [])]


def cmd_rig(args, cfg, bench: str) -> int:
    faults = injectable_faults(cfg, args.fault)
    if args.parent_pid is not None and not die_with_parent(args.parent_pid):
        rig_cmd.orphan_cleanup(args)
        return vd.EXIT_NOT_HELD
    exe = firmware.binary(quiet=args.quiet)
    bus_cfg, _ = claim(cfg.bus, join=args.join)
    cfg = dataclasses.replace(cfg, bus=bus_cfg)
    stop = StopFlag().install(*(() if args.parent_pid is None else (PARENT_DIED,)),
                              child=args.parent_pid is not None)
    rig = PinRig(assembly.simulated_rig(cfg, faults), cfg.sensor.counts_per_rev)
    pins = PinServer()
    port = conn = rt = None
    died = None
    mem = Memory()
    ended = None
    try:
        port = PortProcess(port_argv(cfg, exe, pins.path, args.no_rt))
        port.wait_ready()
        conn = pins.accept(port.exit_reason)
        control = None
        if args.control_stdin:
            from hil.nodes.rig_control import StdinControl
            control = StdinControl(PinFaults(rig))
        live = None
        if args.live:
            from hil.app.live import LiveWriter
            live = LiveWriter(sys.stdout.fileno())
        if not args.no_rt:                 # one below the port: its replies preempt us
            r = cfg.runner
            rt = RealtimeRequest(priority=max(1, r.priority - 1) if r.priority else None,
                                 cpu=None if r.rig_cpu < 0 else r.rig_cpu,
                                 lock_memory=r.lock_memory).apply()
        if serve_one(conn, rig, READY_WAIT_S) != "bye" and rig.last is None:
            raise SmaHilError(port.exit_reason() or "the rig firmware sent no first sample")
        print(f"READY rig (C firmware, c-sil) on {cfg.bus.describe()} at {cfg.rig.rate_Hz:g} Hz"
              f"{'; ' + rt.describe() if rt else ''}; port: {port.ready_line.split('; ', 1)[-1]}",
              flush=True)
        ended, died = _serve(args, cfg, rig, conn, port, stop, control, live, mem)
    finally:
        if port is not None:      # first, and served at once: a port kept waiting on its
            why = port.stop(conn, rig)        # pins would judge the wait as silence
            died = died or (why if not stop.signal == PARENT_DIED else None)
        if rt:
            restore(rt)
        pins.close()
    if stop.signal == PARENT_DIED or orphaned(args.parent_pid):
        rig_cmd.orphan_cleanup(args)
        return vd.EXIT_NOT_HELD
    return _report(args, cfg, bench, rig, port, stop, ended, died, mem)


def _serve(args, cfg, rig, conn, port, stop, control, live, mem):
    """The pins served until the duration, a signal, the port's end, or a reason from
    the once-a-second watch or the control channel; (why it ended, the port's death)."""
    start = time.monotonic_ns()
    end = None if args.duration is None else start + int(args.duration * 1e9)
    silence_ns = None if args.exit_when_silent is None else int(args.exit_when_silent * 1e9)
    next_watch = next_control = start
    control_ns = int(CONTROL_PERIOD_S * 1e9)
    while not stop.set:
        r = serve_one(conn, rig, 0.02)
        if r == "eof" or r == "bye":
            why = port.exit_reason()
            if why is None:
                try:
                    port.proc.wait(1.0)
                except subprocess.TimeoutExpired:
                    pass
                why = port.exit_reason() or "the rig firmware hung up the pin link"
            return "the rig firmware ended", why
        now = time.monotonic_ns()
        if end is not None and now >= end:
            return "duration", None
        if control is not None and now >= next_control:
            next_control = now + control_ns
            why = control.poll(now)
            if why:
                return why, None
        if now >= next_watch:
            next_watch = now + 1_000_000_000
            mem.sample()
            if live is not None:
                live.write({"state": _name(rig.state, "state"), "fault": _name(rig.fault, "fault"),
                            "latency": live.window(rig.latency),
                            "commands_applied": rig.commands_applied,
                            "stale_commands": rig.stale_commands})
            if orphaned(args.parent_pid):
                return "orphaned: the parent process died", None
            if silence_ns is not None:
                heard = max(rig.last_status_ns or 0, rig.last_cmd_ns or 0, start)
                if now - heard > silence_ns:
                    return f"the controller fell silent for {args.exit_when_silent:g} s", None
            why = port.exit_reason()
            if why:
                return "the rig firmware ended", why
    return f"interrupted by {signal.Signals(stop.signal).name}", None


def _name(value: int, what: str) -> str:
    from firmware_model.dbc_facts import RigFault, RigState
    return (RigState if what == "state" else RigFault)(value).name


def _report(args, cfg, bench, rig, port, stop, ended, died, mem) -> int:
    if died:
        # as the Python rig's crash: no results (nobody reads a dead rig's), and gone at
        # once, so the run's watch sees it within its 100 ms (this interpreter's orderly
        # teardown, numba's modules, takes 0.8 s here)
        print(f"sma-hil rig: {died}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(vd.EXIT_NOT_HELD)
    fw = rig.c
    loop = {"period_us": rig.period_ns / 1e3, "ticks": fw["iterations"],
            "skipped": fw["skipped_periods"], "overruns": fw["overruns"],
            "lateness": rig.lateness.summary()}
    return rig_cmd.outcome(
        args, rig, stop, dict(loop=loop, ended=ended, memory=mem.summary(),
                              realtime=port.ready_line.split("; ", 1)[-1] if port else "off"),
        title="C rig firmware (c-sil)",
        where=f"{bench} (C firmware, c-sil) on {cfg.bus.describe()}",
        latency_what="report -> command, firmware clock")


class PinFaults:
    """``hil.nodes.rig_control.LiveFaults`` for the C rig: the hardware faults go into the
    plant's ``RigFaults`` as on the Python rig; bus faults have no wrapper to go into (the
    C rig's links are its firmware's own)."""

    def __init__(self, rig: PinRig):
        from hil.nodes.rig_control import LiveFaults

        class _NoBus:
            faults: list = []
        self._live = LiveFaults(rig, _NoBus())
        self.node = rig

    def add(self, fault, now_ns: int):
        if fault.kind in BUS_KINDS:
            raise ConfigError("fault", fault.kind, "bus faults are injected by the Python "
                              "rig's bus wrapper; the C rig's links are its firmware's own "
                              '(rig.implementation = "c-sil")')
        return self._live.add(fault, now_ns)

    def end(self, n: int, now_ns: int) -> int:
        return self._live.end(n, now_ns)

    @property
    def live(self):
        return self._live.live
