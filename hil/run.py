"""``sma-hil rig`` and ``sma-hil run``: the virtual rig as a process of its own, and the
main job (the real-time closed loop against it, or against a physical rig).

``run`` starts the rig (unless ``--external-rig``: a physical rig or someone else's) as a
separate process on the configured bus, runs the controller bridge in real time, stops
the rig, and merges both sides' figures: tracking (same names as ``sma-hil sim``), loop
timing, end-to-end latency measured by the rig, frames per side.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from drivers.bus import open_bus
from drivers.errors import SmaHilError, TransportError
from drivers.protocol import load_protocol
from hil import config, endurance, report
from hil.bridge import ControllerNode
from hil.clock import MonotonicClock
from hil.loops import Memory, StopFlag, run_controller, run_rig
from hil.metrics import tracking_metrics
from hil.rig import RigNode
from hil.rtsetup import apply_realtime, restore

DEFAULT_CONFIG = "bench_configs/virtual_rig.toml"


def _rt(cfg, cpu: int):
    r = cfg.runner
    return apply_realtime(priority=r.priority or None, cpu=None if cpu < 0 else cpu,
                          lock_memory=r.lock_memory, disable_gc=True)


def _clock(cfg) -> MonotonicClock:
    return MonotonicClock(spin_margin_ns=int(cfg.runner.spin_us * 1000))


# -- the rig process -------------------------------------------------------------------
def _faults(cfg, specs) -> tuple:
    from hil.faults import PROCESS_KINDS, parse
    faults = tuple(cfg.faults) + tuple(parse(f) for f in specs or ())
    for f in faults:
        if f.kind in PROCESS_KINDS:
            from drivers.errors import ConfigError
            raise ConfigError(cfg.path, f.kind, "process faults are run by `sma-hil faults`, "
                              "not injected into a rig")
    return faults


def cmd_rig(args) -> int:
    from hil.faults import BUS_KINDS, FaultyBus
    cfg = config.load(args.config, args.set or ())
    faults = _faults(cfg, args.fault)
    proto = load_protocol()
    bus = open_bus(cfg.bus)
    if any(f.kind in BUS_KINDS for f in faults):
        bus = FaultyBus(bus, faults)        # the rig's side of the wire
    stop = StopFlag().install()
    node = RigNode(cfg, proto, bus, faults=faults)
    rt = _rt(cfg, cfg.runner.rig_cpu) if not args.no_rt else None
    try:
        def ready():
            print(f"READY rig on {cfg.bus.describe()} at {cfg.rig.rate_Hz:g} Hz"
                  f"{'; ' + rt.describe() if rt else ''}", flush=True)
        sched = run_rig(node, bus, _clock(cfg), stop, args.duration, on_start=ready)
    finally:
        if rt:
            restore(rt)
        bus.shutdown()
    out = dict(node.stats(), loop=sched.stats(), realtime=rt.describe() if rt else "off")
    if args.json:
        report.write_json(args.json, out)
    if args.series:
        np.savez(args.series, latency_ns=node.latency.values_ns(), **node.series_dict())
    if not args.quiet:
        print(report.table(_flat(out), "virtual rig"))
    return 0


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


# -- the main job ---------------------------------------------------------------------
def start_rig(config_path: str, workdir: str, duration_s: float, extra=()) -> subprocess.Popen:
    """The virtual rig as a process of its own; returns once its loop runs."""
    cmd = [sys.executable, "-m", "hil.cli", "rig", config_path, "--quiet",
           "--json", os.path.join(workdir, "rig.json"),
           "--series", os.path.join(workdir, "rig.npz"), "--duration", str(duration_s), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()          # the rig prints READY once its loop runs
    if not line.startswith("READY"):
        proc.kill()
        err = proc.stderr.read().strip().splitlines()
        raise TransportError(f"the virtual rig did not start: {err[-1] if err else line!r}")
    return proc


def stop_rig(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def cmd_run(args) -> int:
    path = args.config or DEFAULT_CONFIG
    cfg = config.load(path, args.set or ())
    duration = args.duration if args.duration is not None else cfg.scenario.duration_s
    proto = load_protocol()
    trace = None
    with tempfile.TemporaryDirectory(prefix="sma-hil-") as work:
        _faults(cfg, args.fault)              # refuse bad specs before anything starts
        extra = [a for f in args.fault or () for a in ("--fault", f)] \
            + [a for o in args.set or () for a in ("--set", o)]     # the rig sees the same bench
        # the controller is built (the slow part: design, numba load) before the rig starts,
        # so the rig's run covers the whole loop; frames queued meanwhile are drained before
        # the controller aligns on the rig's next report (hil/loops.py)
        bus = open_bus(cfg.bus)
        rig = None
        try:
            if args.trace:
                from hil.trace import Trace
                trace = Trace(args.trace, channel=str(cfg.bus.channel))
            node = ControllerNode(cfg, proto, bus, trace=trace)
            stop = StopFlag().install()
            # the rig is stopped when the loop ends; its own duration is only a backstop
            rig = None if args.external_rig else start_rig(path, work, duration + 60.0, extra)
            rt = _rt(cfg, cfg.runner.cpu)
            try:
                show = _progress if duration > 3.0 and not args.quiet else None
                mem = Memory()
                sched = run_controller(node, bus, _clock(cfg), stop, duration, progress=show,
                                       memory=mem)
            finally:
                restore(rt)
        finally:
            bus.shutdown()
            if trace is not None:
                trace.close()
            if rig is not None:
                stop_rig(rig)
        rig_stats, rig_series = _read_rig(work) if rig is not None else ({}, None)
    out = merge(cfg, node, sched, rt.describe(), rig_stats, rig_series, trace)
    out["memory"] = mem.summary()
    if args.max_overrun_pct is not None:
        out["endurance"] = endurance.verdict(out, args.max_overrun_pct, args.max_rss_growth_MB)
    if not args.quiet:
        print(report.table(_flat(out), f"closed loop in real time ({path})"))
    if args.json:
        report.write_json(args.json, out)
    if args.plot:
        from hil.plot import plot_run
        plot_run(_plot_series(node, rig_series), args.plot, title=cfg.description or path,
                 latency_us=None if rig_series is None else rig_series["latency_ns"] / 1e3)
    if "endurance" in out:
        print(endurance.text(out["endurance"]))        # even with --quiet: it is the result
    if stop.signal is not None:
        return 130
    return 0 if out.get("endurance", {}).get("ok", True) else 1


def _progress(second: int, node) -> None:
    print(f"\r  t = {second:4d} s  angle {math.degrees(node.angle):7.3f} deg  "
          f"steps {node.steps}  missed {node.missed_reports}", end="", file=sys.stderr, flush=True)


def _read_rig(work: str):
    try:
        stats = json.loads(Path(work, "rig.json").read_text())
        with np.load(Path(work, "rig.npz")) as z:
            series = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        raise SmaHilError(f"the virtual rig left no results ({err}); did it crash?") from err
    return stats, series


def _plot_series(node, rig_series) -> dict:
    c = node.series_dict()
    if rig_series is None:        # an external rig: only what the controller saw
        z = np.zeros_like(c["t_s"])
        return {"t_s": c["t_s"], "theta_rad": c["theta_meas_rad"], "theta_d_rad": c["theta_d_rad"],
                "power_pos_W": c["duty_pos"] * node.cfg.heater.max_power_W,
                "power_neg_W": c["duty_neg"] * node.cfg.heater.max_power_W,
                "temp_pos_K": z, "temp_neg_K": z, "force_a_N": z}
    r = {k: v for k, v in rig_series.items() if k != "latency_ns"}
    t_end = c["t_s"][-1] if len(c["t_s"]) else 0.0
    ok = np.isfinite(r["t_s"]) & (r["t_s"] <= t_end)   # the rig outlives the controller
    r = {k: v[ok] for k, v in r.items()}
    r["theta_d_rad"] = np.interp(r["t_s"], c["t_s"], c["theta_d_rad"]) if len(c["t_s"]) else r["t_s"] * 0
    return r


def merge(cfg, node, sched, rt_desc, rig_stats, rig_series, trace) -> dict:
    sc = cfg.scenario
    if rig_series is not None:
        s = _plot_series(node, rig_series)
        t, theta, theta_d = s["t_s"], s["theta_rad"], s["theta_d_rad"]
    else:
        c = node.series_dict()
        t, theta, theta_d = c["t_s"], c["theta_meas_rad"], c["theta_d_rad"]
    m = tracking_metrics(t, theta, theta_d, kind=sc.kind, step_rad=math.radians(sc.setpoint_deg),
                         freq_Hz=sc.freq_Hz, amplitude_rad=math.radians(sc.amplitude_deg),
                         disturbance=sc.disturbance)
    if rig_series is not None and len(t) and len(s["temp_pos_K"]):
        m["max_wire_temp_K"] = float(max(s["temp_pos_K"].max(), s["temp_neg_K"].max()))
        m["energy_J"] = float((s["power_pos_W"].sum() + s["power_neg_W"].sum()) / cfg.rig.rate_Hz)
    st = sched.stats()
    out = {
        "tracking": m,
        "loop": {"period_us": st["period_us"], "ticks": st["ticks"], "overruns": st["overruns"],
                 "skipped": st["skipped"], "lateness_us": st["lateness"], "work_us": st["work"],
                 "realtime": rt_desc},
        "latency_us": rig_stats.get("latency_us"),
        "controller": node.stats(),
        "rig": {k: v for k, v in rig_stats.items() if k != "latency_us"},
        "bus": cfg.bus.describe(),
    }
    if trace is not None:
        out["trace"] = {"path": trace.path, "frames_recorded": trace.recorded,
                        "frames_counted": node.frames_sent + node.frames_received}
    return out
