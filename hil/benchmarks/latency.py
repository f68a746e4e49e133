"""``sma-hil latency``: how much the bridge adds to what the bus and the machine cost anyway.

Measured in one run, each for ``--seconds`` in all:
1. the bus's floor: a raw python-can echo over the bench's bus (a frame -> ``drivers.transports.echo``
   in another process -> back), at 1 kHz, scheduled as the bridge is; and
2. the bridge: the real closed loop (virtual rig process + controller bridge): the
   end-to-end latency measured by the rig (EncoderReport sent -> matching HeaterCommand
   received: a round trip through another process, like the raw echo), and the bridge's
   own cost, report received -> command sent, measured in the controller, with the part
   of it spent in the command's send call (the kernel wakes the rig there);
   the two interleaved in ``--blocks`` (default: four per second of ``--seconds``):
   floor, bridge, floor, ..., bridge, floor, each side's blocks pooled.  A shared
   machine's background moves the floor by 30 % within seconds (docs/realtime.md):
   measured once before the bridge, or in halves before and after it, the ratio moved
   with that.  One block's median differs from the next's by 15-20 %, independently of
   the one before, so the round-trip ratio is given with a 95 % interval from a
   bootstrap over the blocks (``pooled_ratio_interval``), and the printout says whether
   that interval is below the goal, above it or across it;
3. on the default ``sma_local`` bus, the same raw echo over ``sma_udp_loopback`` (the bus
   it replaced), after the first floor block;
3a. the C echo (``hil.benchmarks.c_echo``): the rig firmware's host port answering each report
   with a command and nothing else, in blocks beside the raw echo's (when the firmware can
   be built; else its line says why): the bridge's round trip against a C peer too;
4. the machine's floor: cyclictest at the same period and CPU (rt-tests installed).
Ratios (bridge / floor) are what to read: absolute figures move with the machine's load.
Verdict: held when every measurement is valid (at least 90 % of the expected samples)
and neither the controller nor the rig latched a fault in any block; the goals are
figures, printed with their bounds, and judged only when asked: ``--max-ratio R`` holds
the run to a round-trip ratio p50 of at most R (the headline says "not judged" without it).
A block whose rig died is a failed check, not an exception.  SIGINT, SIGTERM or SIGHUP
end the measurement in order: what was measured is printed and written
(``INTERRUPTED: ...`` first, exit status 130/143/129) and the block's run directory
removed.
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np

from drivers.transports.bus import BusConfig, claim, open_bus
from drivers.errors import ConfigError
from drivers.protocol import load_protocol
from hil.benchmarks.roundtrip import round_trips, start_peer, stop_peer, summary_us, udp_loopback_table, \
    wait_answered
from firmware_model import dbc_frames
from hil.outcome import report, summary, verdict as vd
from hil.bench import assembly
from hil.measure.cyclictest import run_cyclictest, unavailable_reason
from hil.measure.timing_stats import LatencyRecorder, pooled_ratio_interval, safe_ratio
from hil.runtime.loops import StopFlag, run_controller
from hil.runtime.scheduler import ReportPaced
from hil.runtime.rigproc import RigProcess
from hil.runtime.rtsetup import restore, settle_memory
from hil.runtime.session import Session
from hil.benchmarks.c_echo import binary_or_why as c_echo_binary, measure as c_echo

MIN_SAMPLE_FRACTION = 0.9    # a measurement with fewer round trips than this is not valid
GOAL_RATIO_P50, GOAL_RESPONSE_P50_US = 1.3, 15.0
BLOCK_S = 0.25               # the default blocks: one per this many seconds.  Block medians
                             # vary independently, so more blocks narrow the ratio's interval:
                             # a 5 s run's was 0.35-0.54 wide with 20 blocks, 0.42-0.71 with 5
                             # (docs/realtime.md, "How precisely one run knows the ratio")
MIN_BLOCK_S = 0.1            # shorter, a bridge block is mostly its start-up handshake


def blocks_for(seconds: float, blocks: int | None) -> int:
    """How many bridge blocks ``seconds`` are split in (``blocks``: asked for, checked)."""
    if blocks is None:
        return max(1, int(seconds / BLOCK_S + 0.5))
    if seconds / blocks < MIN_BLOCK_S:
        raise ConfigError("--blocks", str(blocks), f"at most {int(seconds / MIN_BLOCK_S)} for "
                          f"--seconds {seconds:g}: a block of the bridge lasts at least "
                          f"{MIN_BLOCK_S:g} s")
    return blocks


def _table(bc: BusConfig) -> dict:
    t = {"interface": bc.interface, "kwargs": dict(bc.kwargs)}
    if bc.channel is not None:
        t["channel"] = bc.channel
    if bc.bitrate is not None:
        t["bitrate"] = bc.bitrate
    return t


def raw_echo(cfg, table: dict, seconds: float, stop=None) -> tuple[np.ndarray, int]:
    """Raw round trips (ns) through an echo peer on ``table``, and how many were sent
    (ended early when ``stop``, a StopFlag, is set)."""
    child = start_peer(table, seconds + 20)
    rt = None
    try:
        _same_rt_as_rig(cfg, child.pid)    # a fair floor: both ends scheduled as the bridge's
        rt = assembly.realtime(cfg, cfg.runner.cpu).apply()
        joined = dict(table, kwargs={**table.get("kwargs", {}),
                                     **({"exclusive": False} if table["interface"] == "sma_local" else {})})
        with open_bus(BusConfig.from_table(joined, "latency")) as bus:
            wait_answered(bus, table["interface"])
            return round_trips(bus, seconds,
                               stop=None if stop is None else (lambda: stop.set))
    finally:
        if rt is not None:
            restore(rt)
        stop_peer(child)


def _same_rt_as_rig(cfg, pid: int) -> None:
    try:
        if cfg.runner.priority:
            os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(cfg.runner.priority))
        if cfg.runner.rig_cpu >= 0:
            os.sched_setaffinity(pid, {cfg.runner.rig_cpu})
    except OSError:
        pass        # not permitted: both floors then run unprivileged, as the bridge would


def _time_the_command_send(node, clock, rec: LatencyRecorder) -> None:
    """The part of the bridge's own cost spent handing the HeaterCommand to the bus (the
    backend's send and its kernel call, which wakes the rig's process), recorded in
    ``rec`` from the node's ``transmit``: two clock reads per command more than a plain
    run makes.  The figure is kept in a cell and recorded by the tick's ``finish``, after
    the loop has stamped the command sent, so that recording it is not on the report's
    way (a command sent outside a tick, heaters off at the end, is not counted)."""
    transmit, finish, command_id = node.transmit, node.finish, dbc_frames.HeaterCommand_ID
    now, cell = clock.now_ns, [None]

    def timed(fid: int, data: bytes) -> bool:
        if fid != command_id:
            return transmit(fid, data)
        t0 = now()
        ok = transmit(fid, data)
        cell[0] = now() - t0
        return ok

    def finished(now_ns: int) -> None:
        took, cell[0] = cell[0], None
        if took is not None:
            rec.record(took)
        finish(now_ns)
    node.transmit, node.finish = timed, finished


@dataclasses.dataclass
class Bridge:
    """The bridge's blocks, pooled: the rig's round trips (ns) per block, the loop's
    timing and the send calls over all of them, the first fault each side latched."""
    round_trips_ns: list = dataclasses.field(default_factory=list)
    sched: ReportPaced | None = None
    send: LatencyRecorder = dataclasses.field(default_factory=LatencyRecorder)
    rt_desc: str = ""
    controller_first_fault: str = "NONE"
    rig_first_fault: str | None = None
    died: str | None = None                  # a block's rig process died (or left no results)
    node: object = None                      # the last block's controller (ControllerNode)

    def faulted(self) -> bool:
        return self.controller_first_fault != "NONE" or self.rig_first_fault not in (None, "NONE")


def bridge(cfg, path: str, seconds: float, extra=(), into: Bridge | None = None,
           stop: StopFlag | None = None, compiled_frames: bool = True) -> Bridge:
    """One block of the closed loop, ``seconds`` long, added to ``into`` (a new Bridge if
    None): a rig process and a controller of its own, the loop's figures pooled
    (``compiled_frames=False``: the checked Python path for every report, to compare)."""
    out = Bridge() if into is None else into
    proto = load_protocol()
    with Session(cfg.bus, claim=False) as s:        # the channel the benchmark claimed
        s.open()
        node = assembly.controller_node(cfg, proto, s.send, compiled_frames=compiled_frames)
        clock = assembly.loop_clock(cfg)
        _time_the_command_send(node, clock, out.send)
        settle_memory()                # before the rig runs (hil/runtime/rtsetup.py)
        s.start_rig(lambda work: RigProcess(path, work, seconds + 5.0, extra))
        with s.realtime(assembly.realtime(cfg, cfg.runner.cpu)):
            out.sched = run_controller(node, s.bus, clock, stop or StopFlag(), seconds,
                                       watch=s.rig_exit_reason, sched=out.sched)
    out.rt_desc, out.node = s.realtime_text(), node
    if s.rig_died:                          # the verdict's, not a traceback's
        out.died = s.rig_died
        return out
    out.round_trips_ns.append(s.rig_series["latency_ns"])
    if not out.faulted():                    # the first block's fault is the root
        out.controller_first_fault = node.stats()["controller_first_fault"]
        out.rig_first_fault = s.rig_stats.get("rig_first_fault")
    return out


def run(args, cfg, bench: str) -> int:
    stop = StopFlag().install()                     # an orderly stop from here on
    bus_cfg, child_sets = claim(cfg.bus)            # a channel of this benchmark's own:
                                                    # every block's session is on it
    cfg = dataclasses.replace(cfg, bus=bus_cfg)
    n = args.blocks                                 # blocks_for's, checked by the CLI
    table, echo_s, bridge_s = _table(cfg.bus), args.seconds / (n + 1), args.seconds / n
    extra = [a for o in (*(args.set or ()), *child_sets) for a in ("--set", o)]
    floor = [raw_echo(cfg, table, echo_s, stop)]
    exe, c_note = c_echo_binary()               # the C echo beside it, interleaved alike
    cfloor = [] if exe is None or stop.set else [c_echo(cfg, exe, echo_s, stop)]
    udp = udp_sent = None
    if cfg.bus.interface == "sma_local" and not stop.set:     # beside the bus it replaced
        udp, udp_sent = raw_echo(cfg, udp_loopback_table(), args.seconds, stop)
    br = Bridge()
    for _ in range(n):
        if stop.set:
            break
        bridge(cfg, bench, bridge_s, extra, br, stop)
        if stop.set:
            break
        floor.append(raw_echo(cfg, table, echo_s, stop))
        if exe is not None and not stop.set:
            cfloor.append(c_echo(cfg, exe, echo_s, stop))
        if br.faulted() or br.died:                 # NOT HELD already: no more blocks
            break
    raw, raw_sent = np.concatenate([r for r, _ in floor]), sum(k for _, k in floor)
    e2e = np.concatenate([np.zeros(0, np.int64), *br.round_trips_ns])
    sched = br.sched or ReportPaced(int(round(1e9 / cfg.controller.rate_Hz)))
    st = sched.stats()
    cpu = cfg.runner.cpu if cfg.runner.cpu >= 0 else None
    ct = None if stop.set else run_cyclictest(args.seconds, interval_us=1000,
                                              priority=cfg.runner.priority or 80, cpu=cpu)
    raw_s, e2e_s = summary_us(raw, raw_sent), summary_us(e2e)
    c_s = None if not cfloor else summary_us(np.concatenate([r for r, _ in cfloor]),
                                             sum(k for _, k in cfloor))
    udp_s = None if udp is None else summary_us(udp, udp_sent)
    late_s, resp_s = st["lateness"], st["response"]
    out = {
        "bench": bench, "bus": cfg.bus.describe(), "seconds": args.seconds, "realtime": br.rt_desc,
        "blocks": n, "blocks_run": len(br.round_trips_ns),
        "raw_echo_round_trip_us": raw_s,
        "raw_echo_blocks_us": [summary_us(r, k) for r, k in floor],
        "udp_loopback_raw_echo_round_trip_us": udp_s,
        "c_echo_round_trip_us": c_s,
        "c_echo_blocks_us": [summary_us(r, k) for r, k in cfloor],
        "c_echo_note": c_note if c_s is None else None,
        "round_trip_ratio_p50_vs_c_echo": None if c_s is None
        else safe_ratio(e2e_s["p50_us"], c_s["p50_us"]),
        "bridge_round_trip_us": e2e_s,
        "bridge_blocks_us": [summary_us(r) for r in br.round_trips_ns],
        "bridge_response_us": resp_s,
        "bridge_command_send_us": br.send.summary(),
        "loop_lateness_us": late_s, "loop_overruns": st["overruns"], "loop_skipped": st["skipped"],
        "cyclictest_us": ct if ct else None,
        "cyclictest_note": None if ct else ("not run: interrupted" if stop.set else
                                            unavailable_reason() or "cyclictest failed"),
        "round_trip_ratio_p50": safe_ratio(e2e_s["p50_us"], raw_s["p50_us"]),
        "round_trip_ratio_p50_interval95": pooled_ratio_interval(br.round_trips_ns,
                                                                 [r for r, _ in floor]),
        "round_trip_ratio_p99": safe_ratio(e2e_s["p99_us"], raw_s["p99_us"]),
        "bus_ratio_p50_vs_udp_loopback": None if udp_s is None
        else safe_ratio(raw_s["p50_us"], udp_s["p50_us"]),
        "lateness_ratio_p99": safe_ratio(late_s["p99_us"], ct["p99_us"]) if ct else None,
    }
    out["goal_round_trip_p50_within_30pct"] = None if out["round_trip_ratio_p50"] is None \
        else out["round_trip_ratio_p50"] <= GOAL_RATIO_P50
    out["goal_response_p50_within_15us"] = None if resp_s["p50_us"] is None \
        else resp_s["p50_us"] <= GOAL_RESPONSE_P50_US
    # 1 kHz over the blocks that ran (a fault ends the run early: that is its verdict)
    expected = {"raw_echo_samples": len(floor) * echo_s * 1000.0,
                "c_echo_samples": len(cfloor) * echo_s * 1000.0,
                "bridge_samples": len(br.round_trips_ns) * bridge_s * 1000.0,
                "udp_loopback_samples": args.seconds * 1000.0}
    v = vd.Verdict("latency measurement", interrupted=vd.signal_name(stop.signal))
    if br.died:                              # it ended the run: the first reason
        v.add("rig_process", False, "died", "alive until the end",
              f"block {len(br.round_trips_ns) + 1}'s rig: {br.died}")
    # the root fault of the two sides (a rig's CMD_TIMEOUT, not the RIG_FAULT that
    # follows) first: a faulted block ends the run, and its fault is what the verdict says
    vd.check_faults(v, br.controller_first_fault, br.rig_first_fault, None)
    for name, d in (("raw_echo_samples", raw_s), ("bridge_samples", e2e_s),
                    *((("udp_loopback_samples", udp_s),) if udp_s else ()),
                    *((("c_echo_samples", c_s),) if c_s else ())):
        want = MIN_SAMPLE_FRACTION * expected[name]
        v.add(name, d["count"] >= want, d["count"], f">= {want:.0f}",
              f"{name.split('_samples')[0]}: only {d['count']} round trips of "
              f"{expected[name]:.0f} expected: the measurement is not valid",
              group="measurement validity")
    ratio, iv = out["round_trip_ratio_p50"], out["round_trip_ratio_p50_interval95"]
    if args.max_ratio is None:
        v.note("goals not judged: --max-ratio R judges the round trip")
    else:
        v.add("round_trip_ratio_p50", ratio is not None and ratio <= args.max_ratio, ratio,
              f"<= {args.max_ratio:g}", f"the round-trip ratio p50 {summary.figure(ratio)} is above "
              f"--max-ratio {args.max_ratio:g}" + ("" if iv is None else
                                                   f" (95 % interval {iv[0]:.3g}-{iv[1]:.3g})")
              if ratio is not None else "no round-trip ratio: a side has no samples",
              group=f"the round-trip ratio p50 <= {args.max_ratio:g}")
    out["controller"] = {"controller_first_fault": br.controller_first_fault}
    out["rig"] = {"rig_first_fault": br.rig_first_fault}
    out["verdict"] = v.as_dict()
    writers = [w for w in (("--json", args.json, lambda: report.write_json(args.json, out)),
                           ("--plot", args.plot, lambda: _plot(args.plot, raw, e2e,
                                                               sched.lateness.values_ns(), ct,
                                                               f"sma-hil latency: {os.path.basename(bench)} "
                                                               f"on {out['bus']}, {args.seconds:g} s of each")))
               if w[1]]
    # the verdict first, then the files (hil/outcome/report.py, deliver)
    return report.deliver(_lines(out, args, br.rt_desc, ct), writers, vd.exit_status(stop.signal, v))


def _against_goal(iv) -> str:
    """Whether a run's 95 % interval decides the ratio goal."""
    if iv is None:
        return "one block a side: no interval"
    if iv[1] <= GOAL_RATIO_P50:
        return "below the goal"
    return "above the goal" if iv[0] > GOAL_RATIO_P50 else "across the goal: undecided"


def _by_block(blocks, listed: int = 12) -> str:
    """Each block's p50, or with more than ``listed`` blocks their range and quartiles (the
    JSON has every block)."""
    f, p50 = summary.figure, [h["p50_us"] for h in blocks if h["p50_us"] is not None]
    if len(blocks) <= listed or not p50:
        return "p50 by block " + " / ".join(f(h["p50_us"]) for h in blocks)
    q1, q2, q3 = np.percentile(p50, (25, 50, 75))
    return (f"p50 of its {len(blocks)} blocks {f(min(p50))} to {f(max(p50))}, "
            f"quartiles {f(q1)} / {f(q2)} / {f(q3)}")


def _lines(out, args, rt_desc, ct) -> list[str]:
    f, lat = summary.figure, summary.latency_text
    udp = out["udp_loopback_raw_echo_round_trip_us"]
    iv = out["round_trip_ratio_p50_interval95"]
    interval = "-" if iv is None else f"{f(iv[0])}-{f(iv[1])}"
    lines = summary.verdict_lines(out["verdict"]) + [
        f"bench     {out['bench']} on {out['bus']}, {args.seconds:g} s of each; {rt_desc}",
        f"          the bridge in {out['blocks']} block(s), between "
        f"{len(out['raw_echo_blocks_us'])} of the raw echo" + (
            "" if out["blocks_run"] == out["blocks"] else
            f"; {out['blocks_run']} ran: a block "
            + ("lost its rig" if out["verdict"]["checks"].get("rig_process") else "latched a fault")
            + ", which ended the run"),
        "raw echo  " + lat(out["raw_echo_round_trip_us"], "round trip") + "; "
        + _by_block(out["raw_echo_blocks_us"]),
        *(["udp       " + lat(udp, "round trip, sma_udp_loopback")
           + f"; this bus / udp p50 {f(out['bus_ratio_p50_vs_udp_loopback'])}"] if udp else []),
        ("c echo    " + lat(out["c_echo_round_trip_us"], "round trip, the C rig's port answering "
                            "each report") + "; " + _by_block(out["c_echo_blocks_us"])
         if out["c_echo_round_trip_us"] else f"c echo    {out['c_echo_note']}"),
        "bridge    " + lat(out["bridge_round_trip_us"], "round trip (report -> command, by the rig)")
        + "; " + _by_block(out["bridge_blocks_us"]),
        "          " + lat(out["bridge_response_us"], "own cost, report received -> command sent"),
        "          " + lat(out["bridge_command_send_us"], "of which the command's send call"),
        "loop      " + lat(out["loop_lateness_us"], "lateness") + f", overruns {out['loop_overruns']}",
        "machine   " + (lat(ct, "cyclictest lateness") if ct else f"cyclictest: {out['cyclictest_note']}"),
        f"ratios    round trip p50 {f(out['round_trip_ratio_p50'])} (goal <= {GOAL_RATIO_P50:g}), "
        f"95 % interval from the blocks {interval}: {_against_goal(iv)}; " + (
            "not judged" if args.max_ratio is None else f"judged against --max-ratio {args.max_ratio:g}"),
        f"          against the C echo: round trip p50 {f(out['round_trip_ratio_p50_vs_c_echo'])}"
        " (bridge / C echo)",
        f"          round trip p99 {f(out['round_trip_ratio_p99'])}; bridge's own cost p50 goal <= "
        f"{GOAL_RESPONSE_P50_US:g} us: {'met' if out['goal_response_p50_within_15us'] else 'not met'}"
        " (not judged)"]
    if getattr(args, "verbose", False):
        lines.append(report.table(summary.flat({k: x for k, x in out.items() if k != "verdict"}),
                                  "latency and jitter"))
    return lines


def latency_figure(raw_ns, e2e_ns, lateness_ns, ct, title: str):
    """The round trips (raw echo, bridge) and the loop's lateness (with cyclictest's p99):
    log axes reaching each largest sample, p50 / p99 / max marked (``hil.outcome.plot``)."""
    from hil.outcome import plot
    fig = plot.new_figure(10.5, 6.5)
    ax = fig.subplots(2, 1, squeeze=False)[:, 0]
    us = (lambda a: np.asarray(a, dtype=float) / 1e3)
    plot.latency_hist(ax[0], [(us(raw_ns), "raw python-can echo (bus floor)", "C0"),
                              (us(e2e_ns), "bridge: report sent → command received", "C3")], bins=80)
    ax[0].set_xlabel("round trip [µs, log scale]")
    plot.latency_hist(ax[1], [(us(lateness_ns), "bridge loop lateness", "C2")], bins=80)
    if ct:
        ax[1].axvline(ct["p99_us"], color="k", ls="--", label=f"cyclictest p99 {ct['p99_us']:.0f} µs "
                      "(machine floor)")
    ax[1].set_xlabel("lateness, tick start after its due time [µs, log scale]")
    for a in ax:
        a.set_ylabel("count")
        a.grid(alpha=0.3, which="both")
        plot.legend_outside(a)
    ax[0].set_title(title)
    return fig


def _plot(path, raw, e2e, lateness, ct, title: str) -> None:
    from hil.outcome import plot
    plot.save(latency_figure(raw, e2e, lateness, ct, title), path)
