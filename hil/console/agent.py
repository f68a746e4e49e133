"""The console's node on the bus: a process of its own (``python -m hil.console.agent``),
started beside the controller and the rig; it joins the channel the console holds for
them while they start (``hil.console.session``).

It watches every frame (``hil.console.monitor``), sends the operator's OperatorCommand
frames and the set-point's Reference frames (every 10 ms, the DBC's cycle, so the
controller's reference stays fresh), plays the bench's scenario as Reference frames,
and records a trace on request.  Why a process, not a thread of the UI: it is on the
emergency stop's path and sets the reference's cadence, and a thread would share the GIL
with Textual's rendering (up to a 5 ms switch interval); the UI may stall without either
suffering.  For the same reason it asks for SCHED_FIFO, ten below the loops'
(``runner.priority``; refused without the privilege, then it runs as any process).

Pipes, one JSON object a line: commands in on stdin (``{"op": "arm"}`` ...), and out on
stdout a ``ready`` line, a ``snap`` every 100 ms (new plot samples, events, the
monitor's figures), and a ``final`` line when told to quit.  Snapshots are written
without blocking: a UI that does not read loses snapshots (counted), never stalls this
loop.  An emergency stop is re-sent every 20 ms until the controller's status says
FAULT; not acknowledged within 0.5 s, the snapshot says so and the
console stops the controller process (whose shutdown puts 0/0 last on the bus).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import queue
import sys
import threading
import time

from drivers.transports.bus import open_bus, recv, send_frame
from drivers.errors import SmaHilError, TransportError
from drivers.protocol import load_protocol
from firmware_model.dbc_facts import CYCLE_S, OperatorAction, ReferenceMode
from hil.console.monitor import BusMonitor
from hil.runtime.loops import StopFlag
from hil.runtime.rigproc import PARENT_DIED, die_with_parent, orphaned

SNAP_NS = 100_000_000
WAIT_NS = 1_000_000
STOP_RESEND_NS = 20_000_000
STOP_GIVE_UP_NS = 500_000_000
SEND_TIMEOUT_S = 0.005
OPS = {"arm": OperatorAction.ARM, "disarm": OperatorAction.DISARM,
       "stop": OperatorAction.STOP, "clear": OperatorAction.CLEAR}


class Player:
    """What the console sends as the reference: nothing, a set-point, or the scenario."""

    def __init__(self, cfg):
        self.scn, self.max_deg = cfg.scenario, cfg.reference.max_angle_deg
        self.max_rate_deg_s = cfg.reference.max_rate_deg_s
        self.setpoint_deg = None         # the operator's; None: not sending
        self.scenario_t0 = None          # ns, while the scenario plays

    def frame(self, now_ns: int):
        """(mode, angle_rad, rate_rad_s) to send now, or None."""
        if self.scenario_t0 is not None:
            t = (now_ns - self.scenario_t0) * 1e-9
            if t > self.scn.duration_s:
                self.scenario_t0 = None          # played once: back to the set-point
            else:
                return self._scenario(t)
        if self.setpoint_deg is None:
            return None
        return ReferenceMode.ANGLE, math.radians(self.setpoint_deg), 0.0

    def _scenario(self, t: float):
        s = self.scn
        if s.kind == "setpoint":
            return ReferenceMode.ANGLE, math.radians(s.setpoint_deg), 0.0
        w, a = 2 * math.pi * s.freq_Hz, math.radians(s.amplitude_deg)
        return (ReferenceMode.ANGLE_RATE, math.radians(s.offset_deg) + a * math.sin(w * t),
                a * w * math.cos(w * t))

    def playable(self) -> str | None:
        """Why the scenario cannot be played on this bench's limits, or None."""
        s = self.scn
        peak = abs(s.setpoint_deg) if s.kind == "setpoint" else abs(s.offset_deg) + s.amplitude_deg
        if peak > self.max_deg:
            return (f"the scenario reaches {peak:g} deg, beyond reference.max_angle_deg = "
                    f"{self.max_deg:g}: the controller would refuse its frames")
        # the frames' rate too (BusReference.frame refuses |rate| > M2, as the angle)
        rate = 0.0 if s.kind == "setpoint" else 2 * math.pi * s.freq_Hz * abs(s.amplitude_deg)
        if rate > self.max_rate_deg_s:
            return (f"the scenario's rate reaches {rate:.4g} deg/s, beyond "
                    f"reference.max_rate_deg_s = {self.max_rate_deg_s:g}: the controller "
                    "would refuse its frames")
        return None


class Agent:
    def __init__(self, cfg, bus, protocol, out_fd: int):
        self.cfg, self.bus, self.out_fd = cfg, bus, out_fd
        self.monitor = BusMonitor(protocol, cfg.runner.counter_tolerance)
        self.player = Player(cfg)
        self.ref_id, self.ref_tx = protocol.codec("Reference").frame_id, protocol.sender("Reference")
        self.op_id, self.op_tx = (protocol.codec("OperatorCommand").frame_id,
                                  protocol.sender("OperatorCommand"))
        self.commands: queue.SimpleQueue = queue.SimpleQueue()
        self.trace = None
        self.dropped = self.send_errors = 0
        self.stop_resend_ns = self.stop_give_up_ns = None
        self.quitting = False

    # -- output ------------------------------------------------------------------------
    def emit(self, obj: dict, block: bool = False) -> None:
        data = (json.dumps(obj) + "\n").encode()
        try:
            os.set_blocking(self.out_fd, block)      # only the rare lines that must arrive
            if os.write(self.out_fd, data) != len(data):
                self.dropped += 1
        except BlockingIOError:
            self.dropped += 1
        except OSError:
            self.quitting = True            # nobody reads us any more
        finally:
            if block:
                os.set_blocking(self.out_fd, False)

    def event(self, text: str) -> None:
        self.monitor.events.append(text)

    # -- sending -------------------------------------------------------------------------
    def _send(self, fid: int, data: bytes) -> bool:
        try:
            send_frame(self.bus, fid, data, SEND_TIMEOUT_S)
        except TransportError as err:
            self.send_errors += 1
            self.event(f"send failed: {err}")
            return False
        if self.trace is not None:
            self.trace.sent(fid, data)
        return True

    def operator(self, action: int, now_ns: int, asked_ns: int | None = None) -> None:
        sent = self._send(self.op_id, self.op_tx.encode((action,)))
        if action != OperatorAction.STOP:
            if sent:                               # its answer (or refusal): an event
                self.monitor.asked(action, now_ns)
        else:                                      # sent or not: re-sent until acknowledged
            self.monitor.stopping(time.monotonic_ns(), asked_ns)
            self.stop_resend_ns = now_ns + STOP_RESEND_NS
            self.stop_give_up_ns = now_ns + STOP_GIVE_UP_NS

    def _stop_follow_up(self, now_ns: int) -> None:
        s = self.monitor.stops[-1]
        if s.ack_ns is not None:
            self.stop_resend_ns = None
        elif now_ns >= self.stop_give_up_ns:
            self.stop_resend_ns = None
            self.emit({"type": "stop_unacknowledged"}, block=True)
            self.event("STOP not acknowledged within 0.5 s: the console stops the controller")
        elif now_ns >= self.stop_resend_ns:
            self._send(self.op_id, self.op_tx.encode((OperatorAction.STOP,)))
            self.stop_resend_ns = now_ns + STOP_RESEND_NS

    def reference(self, now_ns: int) -> None:
        f = self.player.frame(now_ns)
        if f is not None and self._send(self.ref_id, self.ref_tx.encode(f)):
            self.monitor.sent_reference(f[1], now_ns)

    # -- commands from the UI -------------------------------------------------------------
    def command(self, c: dict, now_ns: int) -> None:
        op = c.get("op")
        if op in OPS:
            self.operator(OPS[op], now_ns, c.get("t_ns"))
        elif op == "setpoint":
            self.player.setpoint_deg = c.get("deg")
        elif op == "scenario":
            if self.player.scenario_t0 is not None:
                self.player.scenario_t0 = None
                self.event("scenario stopped")
            elif (why := self.player.playable()) is not None:
                self.event(f"scenario not played: {why}")
            else:
                self.player.scenario_t0 = now_ns
                self.event(f"scenario playing ({self.cfg.scenario.kind}, "
                           f"{self.cfg.scenario.duration_s:g} s)")
        elif op == "record":
            self._record(c.get("path"))
        elif op == "hold":
            self.player.setpoint_deg = self.player.scenario_t0 = None
        elif op == "quit":
            self.quitting = True

    def _record(self, path: str | None) -> None:
        from hil.outcome.trace import Trace
        if self.trace is not None:
            t, self.trace = self.trace, None
            t.close()
            self.event(f"recorded {t.recorded} frames to {t.path}"
                       + (f" ({t.error})" if t.error else ""))
        if path is not None:
            try:
                # not waiting for the writer's start (~0.3 s): this loop sends the
                # Reference frames and handles the e-stop
                self.trace = Trace(path, channel=str(self.cfg.bus.channel), wait=False)
                self.event(f"recording to {path}")
            except (ValueError, OSError, ImportError) as err:
                self.event(f"cannot record to {path}: {err}")

    # -- the loop ------------------------------------------------------------------------
    def snapshot(self, now_ns: int) -> dict:
        m, p = self.monitor, self.player
        mode = "scenario" if p.scenario_t0 is not None else (
            "setpoint" if p.setpoint_deg is not None else None)
        return {"type": "snap", "samples": m.take("samples"), "events": m.take("events"),
                **m.snapshot(), "sending": {"mode": mode, "setpoint_deg": p.setpoint_deg},
                "recording": None if self.trace is None else self.trace.path,
                "recorded": None if self.trace is None else self.trace.recorded,
                "dropped_snaps": self.dropped, "send_errors": self.send_errors}

    def run(self, stop: StopFlag, parent_pid: int | None) -> None:
        clock = time.monotonic_ns
        now = clock()
        next_ref, next_snap, next_check = now, now + SNAP_NS, now + 1_000_000_000
        period = int(CYCLE_S["Reference"] * 1e9)
        quit_at = None
        while not stop.set:
            now = clock()
            while not self.commands.empty():
                self.command(self.commands.get(), now)
            if self.quitting and quit_at is None:
                quit_at = now + 100_000_000          # the controller's last frames, then go
                self.player.setpoint_deg = self.player.scenario_t0 = None
            if quit_at is not None and now >= quit_at:
                break
            if now >= next_ref:
                self.reference(now)
                next_ref += period * (1 + (now - next_ref) // period)
            if self.stop_resend_ns is not None:
                self._stop_follow_up(now)
            if now >= next_snap:
                self.emit(self.snapshot(now))
                next_snap += SNAP_NS * (1 + (now - next_snap) // SNAP_NS)
            if now >= next_check:
                if orphaned(parent_pid):
                    break
                next_check += 1_000_000_000
            # at most 1 ms in the receive: a command from the UI (a STOP) waits no longer
            # than that when the bus is silent (a rig switched off)
            wait = min(next_ref, next_snap, clock() + WAIT_NS) - clock()
            msg = recv(self.bus, max(0, wait) * 1e-9)
            if msg is not None:
                self.monitor.frame(msg, clock())
                if self.trace is not None:
                    self.trace(msg)
        self._record(None)

    def final(self) -> dict:
        m = self.monitor
        return {"type": "final", "duties": m.duties, "heaters_on": m.heaters_on,
                "controller": m.ctl, "rig": m.rig, "faults_seen": m.faults_seen,
                "frames": sum(m.frames.values()), "rejected": sum(m.rejected.values()),
                "missed": m.missed, "stops": [s.as_dict() for s in m.stops],
                "dropped_snaps": self.dropped, "send_errors": self.send_errors}


def _read_commands(agent: Agent) -> None:
    """stdin, one JSON command a line; end of file (the console is gone) means quit."""
    for line in sys.stdin:
        try:
            agent.commands.put(json.loads(line))
        except ValueError:
            continue
    agent.commands.put({"op": "quit"})


def main(argv=None) -> int:
    from hil.bench import benches, config
    ap = argparse.ArgumentParser(prog="python -m hil.console.agent", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bench")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--parent-pid", type=int)
    a = ap.parse_args(argv)
    if a.parent_pid is not None and not die_with_parent(a.parent_pid):
        return 1
    stop = StopFlag().install(*(() if a.parent_pid is None else (PARENT_DIED,)),
                              child=a.parent_pid is not None)
    try:
        cfg = config.load(benches.resolve(a.bench), a.set)
        bus = open_bus(cfg.bus)
    except SmaHilError as err:
        print(json.dumps({"type": "error", "text": str(err)}), flush=True)
        return 2
    out = sys.stdout.fileno()
    if cfg.runner.priority:
        from hil.runtime.rtsetup import apply_realtime
        apply_realtime(priority=max(1, cfg.runner.priority - 10), cpu=None, lock_memory=False,
                       disable_gc=False)
    try:
        agent = Agent(cfg, bus, load_protocol(), out)
        print(json.dumps({"type": "ready", "channel": cfg.bus.channel, "pid": os.getpid(),
                          "scenario_unplayable": agent.player.playable()}), flush=True)
        os.set_blocking(out, False)
        threading.Thread(target=_read_commands, args=(agent,), daemon=True).start()
        agent.run(stop, a.parent_pid)
        agent.emit(agent.final(), block=True)
    finally:
        bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
