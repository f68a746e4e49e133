"""``sma-hil rig``: the virtual rig as a process of its own, standalone or as the child of
``sma-hil run`` (``--parent-pid``: it then dies with its parent, ``hil.runtime.rigproc``).

Verdict: held when the rig ran to its ``--duration`` with no fault latched; a rig
stopped by SIGINT/SIGTERM exits 130/143 after writing its results, as every command.
The controller's orderly disarm (ControllerStatus IDLE) is not a fault.
"""
from __future__ import annotations

import dataclasses
import sys

import numpy as np

from drivers.protocol import load_protocol
from firmware_model.dbc_facts import RigFault, RigState
from hil.outcome import summary, verdict as vd
from hil.outcome.outputs import replacing
from hil.outcome.report import deliver, write_json
from hil.bench import assembly
from hil.runtime.loops import Memory, StopFlag, run_rig
from hil.runtime.rigproc import PARENT_DIED, die_with_parent, orphaned, remove_run_dir
from hil.runtime.session import Session


def cmd_rig(args, cfg, bench: str) -> int:
    from hil.bench.checks import injectable_faults
    from hil.nodes.faults import BUS_KINDS, FaultClock, FaultyBus
    faults = injectable_faults(cfg, args.fault)
    if args.parent_pid is not None and not die_with_parent(args.parent_pid):
        orphan_cleanup(args)
        return vd.EXIT_NOT_HELD
    proto = load_protocol()
    with Session(cfg.bus, join=args.join) as s:
        cfg = dataclasses.replace(cfg, bus=s.bus_cfg)
        s.open()
        fault_clock = None
        # faults injected while it runs (--control-stdin) need the bus wrapper from the start
        if args.control_stdin or any(f.kind in BUS_KINDS for f in faults):
            fault_clock = FaultClock()
            s.wrap(lambda bus: FaultyBus(bus, faults, fault_clock, proto))  # the rig's side
        stop = StopFlag().install(*(() if args.parent_pid is None else (PARENT_DIED,)),
                                  child=args.parent_pid is not None)
        node = assembly.rig_node(cfg, proto, s.send, faults=faults, fault_clock=fault_clock)
        control = None
        if args.control_stdin:
            from hil.nodes.rig_control import LiveFaults, StdinControl
            control = StdinControl(LiveFaults(node, s.bus)).poll
        clock = assembly.loop_clock(cfg)
        if cfg.rig.clock_skew_ppm:
            from hil.runtime.clock_skew import SkewedClock
            clock = SkewedClock(clock, cfg.rig.clock_skew_ppm)
        with s.realtime(None if args.no_rt else assembly.realtime(cfg, cfg.runner.rig_cpu)) as rt:
            start_ns = clock.now_ns()
            mem = Memory()
            silence_ns = None if args.exit_when_silent is None else int(args.exit_when_silent * 1e9)

            live = None
            if args.live:                   # the console's figures (hil.app.live: never blocks)
                from hil.app.live import LiveWriter
                live = LiveWriter(sys.stdout.fileno())

            def watch(now_ns):              # once a second
                mem.sample()
                if live is not None:
                    live.write({"state": RigState(node.state).name, "fault": RigFault(node.fault).name,
                                "latency": live.window(node.latency), "commands_applied":
                                node.mcu.commands_applied, "stale_commands": node.stale_commands})
                if orphaned(args.parent_pid):
                    return "orphaned: the parent process died"
                if silence_ns is not None:
                    heard = max(node.last_status_ns or 0, node.last_cmd_ns or 0, start_ns)
                    if now_ns - heard > silence_ns:
                        return f"the controller fell silent for {args.exit_when_silent:g} s"
                return None

            def ready():
                print(f"READY rig on {cfg.bus.describe()} at {cfg.rig.rate_Hz:g} Hz"
                      f"{'; ' + rt.describe() if rt else ''}", flush=True)
            sched = run_rig(node, s.bus, clock, stop, args.duration, on_start=ready, watch=watch,
                            control=control)
    if stop.signal == PARENT_DIED or orphaned(args.parent_pid):   # PDEATHSIG, or watch()
        orphan_cleanup(args)             # nobody will read the results
        return vd.EXIT_NOT_HELD
    return outcome(args, node, stop, dict(loop=sched.stats(), ended=sched.ended,
                                          memory=mem.summary(), realtime=s.realtime_text()),
                   title="virtual rig", where=f"{bench} on {cfg.bus.describe()}",
                   latency_what="report -> command")


def outcome(args, node, stop, figures: dict, title: str, where: str, latency_what: str) -> int:
    """Either rig's verdict, lines and files (the C rig's too: ``hil.app.c_rig_cmd``):
    ``node`` has ``RigNode``'s ``stats()``, ``latency`` and ``series_dict()``."""
    v = vd.Verdict(title, interrupted=vd.signal_name(stop.signal))
    st = node.stats()
    v.add("fault", st["rig_first_fault"] == "NONE", st["rig_first_fault"], "NONE",
          f"rig fault latched: {st['rig_first_fault']}")
    v.add("heater_on_while_not_armed", st["heater_on_while_not_armed"] == 0,
          st["heater_on_while_not_armed"], 0)
    out = dict(st, **figures, verdict=v.as_dict())
    lines = [] if args.quiet else summary.verdict_lines(out["verdict"]) + [
        f"rig       {where}; ended: {figures['ended']}",
        f"state     {st['rig_state']} (first fault {st['rig_first_fault']}), commands "
        f"applied {st['commands_applied']}, timeouts {st['command_timeouts']}",
        f"frames    sent {st['frames_sent']}, received {st['frames_received']}, rejected "
        f"{st['frames_rejected']}, stale commands refused {st['stale_commands_refused']}",
        "latency   " + summary.latency_text(st["latency_us"], latency_what)]
    if args.verbose:
        lines.append(summary.verbose(out, title))
    writers = [w for w in (
        ("--json", args.json, lambda: write_json(args.json, out)),
        ("--series", args.series, lambda: write_series(args.series, node))) if w[1]]
    # the verdict first, then the files (hil/outcome/report.py, deliver)
    return deliver(lines, writers, vd.exit_status(stop.signal, v))


def write_series(path: str, node) -> None:
    with replacing(path, binary=True) as f:
        np.savez(f, latency_ns=node.latency.values_ns(), **node.series_dict())


def orphan_cleanup(args) -> None:
    if args.workdir:
        remove_run_dir(args.workdir)
    try:
        print("sma-hil rig: the parent process died; exiting", file=sys.stderr, flush=True)
    except OSError:
        pass                # the parent held our stderr: nobody to tell
