"""``sma-hil run``: the main job, the real-time closed loop against the virtual rig (a
child process) or a physical one (``--external-rig``), and its verdict.

Order of work, so that nothing is lost and nothing is left behind: every input and
output path is checked first (exit 2, before any work); the controller is built, then
the rig child started (tied to this process: ``hil.runtime.rigproc``); the loop runs until its
duration, a signal, a dead rig, or no report from the rig within ``--rig-wait-s``; then
the controller's own results are written whatever happened, and the verdict decides the
exit status (``hil.outcome.verdict``).
"""
from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np

from drivers.errors import ConfigError, TransportError
from drivers.protocol import load_protocol
from hil.outcome import summary, verdict as vd
from hil.outcome.report import deliver, plural, write_json
from hil.bench import assembly
from hil.measure import endurance
from hil.measure.metrics import tracking_metrics
from hil.runtime.loops import Memory, StopFlag, run_controller
from hil.runtime.scheduler import ReportPaced
from hil.runtime.rigproc import PARENT_DIED, RigProcess, die_with_parent, orphaned
from hil.runtime.rtsetup import settle_memory
from hil.runtime.session import Session

RIG_BACKSTOP_S = 60.0        # the child rig's own duration beyond the run's (a backstop)


def cmd_run(args, cfg, bench: str) -> int:
    """``cfg``, the outputs and every option were validated by the CLI (exit 2 there)."""
    from hil.bench.checks import injectable_faults
    expect = vd.expected_fault(args.expect_fault)
    injectable_faults(cfg, args.fault)
    parent = getattr(args, "parent_pid", None)      # a child of the pytest plugin's bench
    if parent is not None and not die_with_parent(parent):
        return vd.EXIT_NOT_HELD
    # from here on a signal is an orderly stop: the loop ends at once, the outputs are written
    stop = StopFlag().install(*(() if parent is None else (PARENT_DIED,)),
                              child=parent is not None)
    proto = load_protocol()
    duration = cfg.scenario.duration_s
    trace = None
    # a private channel by default; an external rig is on the channel already: join it
    s = Session(cfg.bus, join=args.join or args.external_rig)
    cfg = dataclasses.replace(cfg, bus=s.bus_cfg)
    # the rig sees the same bench: the same overrides and faults, on the same channel
    extra = [a for f in args.fault or () for a in ("--fault", f)] \
        + [a for o in (*(args.set or ()), *s.child_sets) for a in ("--set", o)]
    try:
        with s:
            open_bench_bus(s, cfg)
            if not args.quiet:
                print(f"sma-hil run: {s.monitor_hint()}", file=sys.stderr, flush=True)
            if args.trace:
                trace = _open_trace(args.trace, cfg)
            # the controller is built (the slow part: design, numba load) before the rig
            # starts, so the rig's run covers the whole loop
            node = assembly.controller_node(cfg, proto, s.send, trace=trace)
            settle_memory()                # before the rig runs: it is slow (docs/realtime.md)
            if not args.external_rig:
                s.start_rig(lambda work: RigProcess(bench, work, duration + RIG_BACKSTOP_S, extra))
            mem = Memory()
            sched = ReportPaced(node.period_ns)
            try:
                with s.realtime(assembly.realtime(cfg, cfg.runner.cpu)):
                    run_controller(
                        node, s.bus, assembly.loop_clock(cfg), stop, duration, memory=mem,
                        progress=_progress if duration > 3.0 and not args.quiet else None,
                        watch=_watch(s, parent), first_report_s=args.rig_wait_s,
                        on_wait=None if s.rig is not None or args.quiet else
                        (lambda w: print(f"waiting up to {w:g} s for the rig's first report on "
                                         f"{cfg.bus.describe()} ...", file=sys.stderr, flush=True)),
                        sched=sched)
            except TransportError as err:     # the bus failed under the loop: its verdict
                sched.ended = f"the bus failed: {err}"
            finally:
                if duration > 3.0 and not args.quiet:
                    print(file=sys.stderr)          # end the progress line
    finally:
        if trace is not None:
            trace.close()
    died = s.rig_died
    out = merge(cfg, node, sched, s.realtime_text(), s.rig_stats, s.rig_series, trace)
    out["bench"], out["ended"], out["memory"] = bench, sched.ended, mem.summary()
    out["rig_process"] = "external" if s.rig is None else "died" if died else "child"
    v = run_verdict(cfg, out, node, sched, expect, args, died, stop.signal)
    out["verdict"] = v.as_dict()
    out["outputs"] = [p for p in (args.json, args.plot, args.trace) if p]
    lines = summary.run_lines(out) if not args.quiet or not v.held else []
    if args.verbose:
        lines.append(summary.verbose(out, f"closed loop in real time ({bench})"))
    writers = []
    if args.json:
        writers.append(("--json", args.json, lambda: write_json(args.json, out)))
    if args.plot:
        def plot():
            from hil.outcome.plot import plot_run
            plot_run(_plot_series(node, s.rig_series, cfg.heater.max_power_W), args.plot,
                     title=cfg.description or bench,
                     latency_us=None if s.rig_series is None else s.rig_series["latency_ns"] / 1e3)
        writers.append(("--plot", args.plot, plot))
    # the verdict first, then the files (hil/outcome/report.py, deliver)
    return deliver(lines, writers, vd.exit_status(stop.signal, v))


def open_bench_bus(s: Session, cfg):
    """The bench's bus, before any work: one that cannot open (no such interface, a
    serial port that is not there) is the bench's, or the machine's, bad input (exit 2)."""
    try:
        return s.open()
    except TransportError as err:
        hint = "" if cfg.bus.interface == "sma_local" else \
            f" (is it there and up? the bench file says how: {cfg.file})"
        raise ConfigError(cfg.path, "bus", f"{err}{hint}") from err


def _open_trace(path: str, cfg):
    from hil.outcome.trace import Trace
    try:
        return Trace(path, channel=str(cfg.bus.channel))
    except (ValueError, OSError, ImportError) as err:
        raise ConfigError("--trace", path, f"cannot write this trace: {err}") from err


def run_verdict(cfg, out, node, sched, expect, args, died, signum) -> vd.Verdict:
    v = vd.Verdict("closed loop in real time", interrupted=vd.signal_name(signum))
    early = sched.ended not in ("duration", None) and not str(sched.ended).startswith("interrupted")
    if died:              # why the run ended early too: said once
        v.add("rig_process", False, "died", "alive until the end", died)
    elif early:
        v.add("run_completed", False, sched.ended, "duration", f"the run ended early: {sched.ended}")
    c, r = out["controller"], out.get("rig") or {}
    vd.check_faults(v, c["controller_first_fault"], r.get("rig_first_fault"), expect)
    ticks = c["controller_ticks"]
    faulted = c["controller_first_fault"] != "NONE" or r.get("rig_first_fault", "NONE") != "NONE"
    # a latched fault stops the stepping, a run cut short steps too few ticks: said above
    if expect is None and not faulted and not (died or early):
        frac = c["firmware_steps"] / ticks if ticks else 0.0
        v.add("stepped", frac >= vd.MIN_STEPPED_FRACTION, round(100 * frac, 2),
              f">= {100 * vd.MIN_STEPPED_FRACTION:g} %", f"the controller stepped on "
              f"{100 * frac:.1f} % of {plural(ticks, 'tick')} (at least "
              f"{100 * vd.MIN_STEPPED_FRACTION:g} % needed)", group="stepping")
        vd.check_acceptance(v, cfg.acceptance, out["tracking"], cfg.shortened())
    if "trace" in out:
        t = out["trace"]
        v.add("trace_complete", t["frames_recorded"] == t["frames_counted"],
              t["frames_recorded"], t["frames_counted"],
              f"trace incomplete: {t['frames_recorded']} of {t['frames_counted']} frames recorded"
              + (f" ({t['error']})" if t.get("error") else ""), group="trace completeness")
    if args.max_overrun_pct is not None:
        e = endurance.verdict(out, args.max_overrun_pct, args.max_rss_growth_MB)
        out["endurance"] = e
        for name, chk in e["checks"].items():
            v.add(f"soak.{name}", chk["ok"], chk["value"], chk["bound"],
                  f"soak: {name} {chk['value']} (bound {chk['bound']})", group="the soak's checks")
    return v


def _watch(s: Session, parent_pid):
    """What ends the loop early: a dead rig child, or (``--parent-pid``) a dead parent."""
    if parent_pid is None:
        return None if s.rig is None else s.rig_exit_reason

    def watch():
        if orphaned(parent_pid):
            return "orphaned: the parent process died"
        return s.rig_exit_reason()
    return watch


def _progress(second: int, node) -> None:
    print(f"\r  t = {second:4d} s  angle {math.degrees(node.angle):7.3f} deg  "
          f"steps {node.steps}  missed {node.missed_reports}", end="", file=sys.stderr, flush=True)


def _plot_series(node, rig_series, p_max_W: float) -> dict:
    c = node.series_dict()
    if rig_series is None:        # an external (or dead) rig: only what the controller saw
        z = np.zeros_like(c["t_s"])
        return {"t_s": c["t_s"], "theta_rad": c["theta_meas_rad"], "theta_d_rad": c["theta_d_rad"],
                "power_pos_W": c["duty_pos"] * p_max_W, "power_neg_W": c["duty_neg"] * p_max_W,
                "temp_pos_K": z, "temp_neg_K": z, "force_a_N": z}
    r = {k: v for k, v in rig_series.items() if k != "latency_ns"}
    t_end = c["t_s"][-1] if len(c["t_s"]) else 0.0
    ok = np.isfinite(r["t_s"]) & (r["t_s"] <= t_end)   # the rig outlives the controller
    r = {k: v[ok] for k, v in r.items()}
    r["theta_d_rad"] = np.interp(r["t_s"], c["t_s"], c["theta_d_rad"]) if len(c["t_s"]) else r["t_s"] * 0
    return r


def merge(cfg, node, sched, rt_desc, rig_stats, rig_series, trace) -> dict:
    sc = cfg.scenario
    s = _plot_series(node, rig_series, cfg.heater.max_power_W)
    m = tracking_metrics(s["t_s"], s["theta_rad"], s["theta_d_rad"], kind=sc.kind,
                         step_rad=math.radians(sc.setpoint_deg), freq_Hz=sc.freq_Hz,
                         amplitude_rad=math.radians(sc.amplitude_deg), disturbance=sc.disturbance)
    if rig_series is not None and len(s["t_s"]):
        m["max_wire_temp_K"] = float(max(s["temp_pos_K"].max(), s["temp_neg_K"].max()))
        m["energy_J"] = float((s["power_pos_W"].sum() + s["power_neg_W"].sum())
                              * rig_stats.get("series_stride", 1) / cfg.rig.rate_Hz)
    m["series_stride"] = node.series.stride
    st = sched.stats()
    c = node.stats()
    out = {
        "tracking": m,
        "loop": {"period_us": st["period_us"], "ticks": st["ticks"], "overruns": st["overruns"],
                 "skipped": st["skipped"], "lateness_us": st["lateness"], "work_us": st["work"],
                 "response_us": st["response"], "realtime": rt_desc},
        "stepped_pct": 100.0 * c["firmware_steps"] / c["controller_ticks"]
        if c["controller_ticks"] else 0.0,
        "latency_us": rig_stats.get("latency_us"),
        "controller": c,
        "rig": {k: v for k, v in rig_stats.items() if k != "latency_us"},
        "bus": cfg.bus.describe(),
    }
    if trace is not None:
        out["trace"] = {"path": trace.path, "frames_recorded": trace.recorded,
                        "frames_counted": node.frames_sent + node.frames_received,
                        "frames_dropped": trace.dropped, "error": trace.error}
    return out
