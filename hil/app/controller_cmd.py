"""``sma-hil controller``: the controller bridge as a bus node of its own, operated from the
bus: it starts IDLE, OperatorCommand frames arm, disarm, stop and clear it, and with
``reference.source = "bus"`` Reference frames are its reference (docs/protocol.md).  The
console runs it as a child (``--parent-pid``: it then dies with its parent, as the rig
child of ``sma-hil run`` does, ``hil.runtime.rigproc``); a physical rig, ``sma-hil rig``
or any CAN tool can be its peers.

``--live``: once a second, one JSON line of live figures on stdout (state, fault, frames,
missed reports, loop lateness, work and response over the last second, the reference),
written without blocking (``hil.app.live``): the real-time loop never waits for whoever
watches it.

Verdict: held when it ran to its ``--duration`` with no fault latched (an operator's STOP
is a latched fault); stopped by SIGINT/SIGTERM it exits 130/143 after writing its results,
as every command.  Whatever ended it, its last frame is the heaters-off command.
"""
from __future__ import annotations

import dataclasses
import math
import sys

from drivers.protocol import load_protocol
from firmware_model.dbc_facts import ControllerFault, ControllerState
from hil.outcome import summary, verdict as vd
from hil.app.live import LiveWriter
from hil.outcome.report import deliver, write_json
from hil.bench import assembly
from hil.runtime.loops import StopFlag, run_controller
from hil.runtime.rigproc import PARENT_DIED, die_with_parent, orphaned
from hil.runtime.scheduler import ReportPaced
from hil.runtime.session import Session


def live_line(writer: LiveWriter, sched: ReportPaced):
    """The controller's once-a-second line (``run_controller``'s ``progress``)."""
    def line(second: int, node) -> None:
        ref = node.bus_ref
        writer.write({
            "t_s": int(second), "state": ControllerState(node.state).name,
            "fault": ControllerFault(node.fault).name, "ticks": node.ticks, "steps": node.steps,
            "missed_reports": node.missed_reports, "max_missed_in_a_row": node.max_missed_in_a_row,
            "frames_rejected": node.frames_rejected, "e2e_errors": node.e2e_errors,
            "overruns": sched.overruns, "lateness": writer.window(sched.lateness),
            "work": writer.window(sched.work), "response": writer.window(sched.response),
            "theta_d_deg": math.degrees(node.fw.theta_d),
            "reference": None if ref is None else {"fresh": ref.fresh, "frames": ref.frames,
                                                   "refused": ref.refused, "timeouts": ref.timeouts},
            "operator_refused": node.operator_refused})
    return line


def cmd_controller(args, cfg, bench: str) -> int:
    if args.parent_pid is not None and not die_with_parent(args.parent_pid):
        return vd.EXIT_NOT_HELD
    proto = load_protocol()
    with Session(cfg.bus, join=args.join) as s:
        cfg = dataclasses.replace(cfg, bus=s.bus_cfg)
        s.open()
        stop = StopFlag().install(*(() if args.parent_pid is None else (PARENT_DIED,)),
                                  child=args.parent_pid is not None)
        node = assembly.controller_node(cfg, proto, s.send)
        sched = ReportPaced(node.period_ns)
        print(f"READY controller on {cfg.bus.describe()}, reference from the "
              f"{cfg.reference.source}; IDLE until an OperatorCommand ARM", flush=True)
        live = LiveWriter(sys.stdout.fileno()) if args.live else None
        if not args.quiet:
            print(f"sma-hil controller: {s.monitor_hint()}", file=sys.stderr, flush=True)
        with s.realtime(assembly.realtime(cfg, cfg.runner.cpu)):
            run_controller(node, s.bus, assembly.loop_clock(cfg), stop, args.duration,
                           progress=None if live is None else live_line(live, sched),
                           watch=lambda: ("orphaned: the parent process died"
                                          if orphaned(args.parent_pid) else None),
                           first_report_s=args.rig_wait_s, arm=False, sched=sched)
    if stop.signal == PARENT_DIED or orphaned(args.parent_pid):
        return vd.EXIT_NOT_HELD           # nobody to report to
    st = node.stats()
    v = vd.Verdict("controller bridge", interrupted=vd.signal_name(stop.signal))
    if sched.ended != "duration" and not str(sched.ended).startswith("interrupted"):
        v.add("run_completed", False, sched.ended, "duration", f"it ended early: {sched.ended}")
    v.add("fault", st["controller_first_fault"] == "NONE", st["controller_first_fault"], "NONE",
          f"controller fault latched: {st['controller_first_fault']}")
    loop = sched.stats()
    out = dict(st, bench=bench, bus=cfg.bus.describe(), ended=sched.ended, realtime=s.realtime_text(),
               loop={k: loop[k] for k in ("ticks", "skipped", "overruns", "lateness", "work",
                                          "response")},
               live_lines_dropped=None if live is None else live.dropped, verdict=v.as_dict())
    if not args.quiet or not v.held:       # the verdict first, then the file
        print("\n".join(_lines(out)), file=sys.stderr if args.live else sys.stdout, flush=True)
    writers = [("--json", args.json, lambda: write_json(args.json, out))] if args.json else []
    return deliver([], writers, vd.exit_status(stop.signal, v))


def _lines(out: dict) -> list[str]:
    ops = ", ".join(f"{k} {n}" for k, n in out["operator_commands"].items() if n) or "none"
    lines = summary.verdict_lines(out["verdict"]) + [
        f"bridge    {out['bench']} on {out['bus']}; ended: {out['ended']}",
        f"state     {out['controller_state']} (first fault {out['controller_first_fault']}), "
        f"ticks {out['controller_ticks']}, stepped {out['firmware_steps']}",
        f"frames    sent {out['frames_sent']}, received {out['frames_received']}, rejected "
        f"{out['frames_rejected']}, missed reports {out['missed_reports']}",
        "loop      " + summary.latency_text(out["loop"]["lateness"], "lateness"),
        f"operator  {ops} ({out['operator_refused']} changed nothing)"]
    if "reference_frames" in out:
        lines.append(f"reference {out['reference_frames']} frames, {out['reference_refused']} "
                     f"refused, stale {out['reference_timeouts']} times")
    return lines
