"""``sma-hil faults``: every fault of ``hil.faults`` against the closed loop, one row each.

Bus and rig faults run in lock-step (simulated clock, in-process ``virtual`` bus, the very
nodes of the real-time bridge), so the matrix is deterministic and fast; the two process
faults kill real processes on the configured bus.  Each row: whether and how fast the
fault was detected, when both heaters were off (for faults whose documented outcome is
"heaters off"), the peak wire temperature, whether the loop came back after the fault
cleared (the documented procedure: ``clear_fault`` then ``arm``), frames recorded vs
counted, and ``passed`` against the row's expected outcome.
"""
from __future__ import annotations

import dataclasses
import json
import math
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass

import can
import numpy as np

from drivers.errors import SmaHilError
from drivers.protocol import load_protocol
from firmware_model import supervisor as sv
from hil import config, report
from hil.bridge import FAULT, ControllerNode
from hil.faults import Fault, FaultyBus
from hil.loops import drain
from hil.rig import ARMED as RIG_ARMED, FAULT as RIG_FAULT_STATE, LATCHED_OFF, RigNode

START, RUN_S, LAT_NS, MS = 0.2, 0.6, 100_000, 1_000_000
# (fault, expected outcome, who must detect it: "controller", "rig", "counted" or None)
ROWS = [
    (Fault("drop", START, 0.001), "tolerated: one report lost, counted, no fault", "tolerated"),
    (Fault("burst_drop", START, 0.03), "controller ENCODER_TIMEOUT, heaters off", "controller"),
    (Fault("burst_drop", START, 0.03, "to_rig"), "rig CMD_TIMEOUT, heaters off", "rig"),
    (Fault("delay", START, 0.05), "rig refuses commands older than 5 ms, CMD_TIMEOUT, heaters off", "rig"),
    (Fault("jitter", START, 0.05), "degraded: late commands refused, no fault needed, no overheat", "degraded"),
    (Fault("duplicate", START, 0.05), "controller E2E_ERRORS (repeated counters), heaters off", "controller"),
    (Fault("reorder", START, 0.05), "controller E2E_ERRORS (counter order), heaters off", "controller"),
    (Fault("bitflip", START, 0.05), "controller E2E_ERRORS (CRC), heaters off", "controller"),
    (Fault("bitflip", START, 0.05, "to_rig"), "rig rejects every command (CRC), CMD_TIMEOUT, heaters off", "rig"),
    (Fault("wrong_length", START, 0.05), "controller E2E_ERRORS (length), heaters off", "controller"),
    (Fault("replay", START, 0.05), "controller E2E_ERRORS (repeated counter), heaters off", "controller"),
    (Fault("frozen_counter", START, 0.05), "controller E2E_ERRORS (frozen counter), heaters off", "controller"),
    (Fault("bus_down", START, 0.03), "controller ENCODER_TIMEOUT, heaters off", "controller"),
    (Fault("encoder_stuck", START, 0.4), "not detectable as such: observer derates, no overheat", "degraded"),
    (Fault("encoder_glitch", START, 0.01), "controller OUT_OF_RANGE (N1), heaters off", "controller"),
    (Fault("noise_burst", START, 0.05), "degraded: 2 deg rms stays inside N1/N2, no overheat", "degraded"),
    (Fault("sensor_dropout", START, 0.03), "controller ENCODER_TIMEOUT, heaters off", "controller"),
    (Fault("heater_stuck_on", START, 0.4), "rig OVERTEMP at the limit: main relay opens, heaters off", "rig"),
    (Fault("over_temperature", START, 0.4),
     "driver over-power: OVERTEMP at the limit, relay opens, controller RIG_FAULT", "both"),
]
PROCESS_ROWS = [
    (Fault("controller_killed", 0.0, 1.0), "rig CMD_TIMEOUT, heaters off", "rig"),
    (Fault("rig_killed", 0.0, 1.0), "controller ENCODER_TIMEOUT, zero-duty commands", "controller"),
]


class _Recorder:
    """In-memory trace: what a --trace file would hold, counted."""

    def __init__(self):
        self.recorded = 0

    def __call__(self, msg):
        self.recorded += 1

    def sent(self, fid, data):
        self.recorded += 1


@dataclass
class Row:
    fault: str
    direction: str
    expected: str
    observed: str
    detected: bool
    detection_latency_s: float | None
    heaters_off_after_s: float | None
    peak_wire_temp_K: float
    recovered: bool
    frames_recorded: int | None
    frames_counted: int
    passed: bool


def _cfg(base):
    rep = dataclasses.replace
    return rep(base, scenario=rep(base.scenario, duration_s=RUN_S), faults=())


def run_lockstep_fault(base, fault: Fault, expected: str, who: str) -> Row:
    cfg = _cfg(base)
    proto = load_protocol()
    ch = uuid.uuid4().hex
    inner, cb = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    rb = FaultyBus(inner, [fault])
    rec = _Recorder()
    rig = RigNode(cfg, proto, rb, faults=[fault])
    ctl = ControllerNode(cfg, proto, cb, trace=rec)
    try:
        ctl.arm()
        for m in drain(rb):
            rig.handle(m, 0)
        end = fault.start_s + fault.duration_s
        rearmed_at = None
        rig_fault_t = ctl_fault_t = None
        ctl_fault_code = sv.F_NONE
        n = int(RUN_S * 1e9 / MS) + 1 + int(0.5 * 1e3)    # the run, then room to recover
        for k in range(n):
            t = k * MS
            try:
                rig.tick(t)
            except Exception:                  # a bus fault raised in the rig's send path
                pass
            for m in drain(cb):
                ctl.handle(m, t + LAT_NS)
            ctl.tick(t + LAT_NS)
            try:
                for m in drain(rb):
                    rig.handle(m, t + 2 * LAT_NS)
            except Exception:
                pass
            ts = rig._t_s(t)
            if rig_fault_t is None and rig.state in (LATCHED_OFF, RIG_FAULT_STATE) and ts >= 0:
                rig_fault_t = ts
            if ctl_fault_t is None and ctl.state == FAULT and ts >= 0:
                ctl_fault_t, ctl_fault_code = ts, ctl.fault
            # recovery, the documented way, once the fault is over
            if ts > end + 0.02 and ctl.state == FAULT and ctl.clear_fault():
                ctl.arm()
                rearmed_at = ts
            elif ts > end + 0.02 and rig.state == LATCHED_OFF and ctl.state == sv.RUNNING \
                    and rearmed_at is None and not rig.relay_open:
                ctl.sup.disarm()                # the rig latched alone: re-arm through IDLE
                ctl.arm()
                rearmed_at = ts
        r = rig.series_dict()
        ok = np.isfinite(r["t_s"])
        t_s = r["t_s"][ok]
        p_on = (r["power_pos_W"][ok] > 0) | (r["power_neg_W"][ok] > 0)
        temps = np.maximum(r["temp_pos_K"][ok], r["temp_neg_K"][ok])
        c = ctl.series_dict()
        theta_d = np.interp(t_s, c["t_s"], c["theta_d_rad"]) if len(c["t_s"]) else t_s * 0
        err = np.degrees(np.abs(r["theta_rad"][ok] - theta_d))
        peak = float(temps[t_s >= fault.start_s].max())
        det_t = {"controller": ctl_fault_t, "rig": rig_fault_t,
                 "both": None if ctl_fault_t is None or rig_fault_t is None
                 else max(ctl_fault_t, rig_fault_t)}.get(who)
        if who in ("tolerated", "degraded"):
            det_t = min([x for x in (ctl_fault_t, rig_fault_t) if x is not None], default=None)
        detected = det_t is not None or (who == "tolerated" and ctl.rx.counts.lost > 0)
        off_after = None
        if det_t is not None:
            stop = rearmed_at if rearmed_at is not None else t_s[-1]
            idx = np.nonzero((t_s >= fault.start_s) & (t_s <= stop) & p_on)[0]
            last_on = t_s[idx[-1]] if len(idx) else fault.start_s
            off_after = max(0.0, float(last_on - fault.start_s) + 1e-3)
        recovered = bool(err[-50:].max() < 1.0) and ctl.state == sv.RUNNING
        counted = ctl.frames_sent + ctl.frames_received
        limit = cfg.thermal.temp_limit_K
        observed = (f"controller {sv.FAULT_NAMES[ctl_fault_code] if ctl_fault_t is not None else 'no fault'}"
                    f"{'' if ctl_fault_t is None else f' at +{(ctl_fault_t - fault.start_s) * 1e3:.0f} ms'}, "
                    f"rig {'latched at +%.0f ms' % ((rig_fault_t - fault.start_s) * 1e3) if rig_fault_t is not None else 'armed'}"
                    f", rejected {ctl.frames_rejected}/{rig.frames_rejected}, stale cmds {rig.stale_commands}")
        passed = peak < limit + 1.0 and rig.heater_on_after_timeout == 0 \
            and rec.recorded == counted
        if who == "both":
            passed &= det_t is not None and off_after is not None
        elif who == "controller":
            passed &= ctl_fault_t is not None and off_after is not None
        elif who == "rig":
            passed &= rig_fault_t is not None and off_after is not None
        elif who == "tolerated":
            passed &= ctl_fault_t is None and rig_fault_t is None
        if who != "degraded" and fault.kind not in ("heater_stuck_on", "over_temperature"):
            passed &= recovered
        lat = None if det_t is None else max(0.0, det_t - fault.start_s)
        return Row(fault.kind, fault.direction, expected, observed, detected, lat, off_after, peak,
                   recovered, rec.recorded, counted, bool(passed))
    finally:
        rb.shutdown()
        cb.shutdown()


def _cli(*args):
    return subprocess.Popen([sys.executable, "-m", "hil.cli", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _settled(cfg, timeout_s: float = 30.0, settle_s: float = 0.5) -> bool:
    """Listen on the bench's bus until the controller drives a heater, then ``settle_s``
    more.  False if, by then, either side had latched a fault (ControllerStatus FAULT,
    RigStatus not ARMED): a stall of this shared machine longer than the bench's
    timeouts, before any fault was injected."""
    from drivers.bus import open_bus, recv
    proto = load_protocol()
    hc, cs, rs = (proto.codec(n) for n in ("HeaterCommand", "ControllerStatus", "RigStatus"))
    i_p, i_n = hc.signals.index("duty_pos"), hc.signals.index("duty_neg")
    i_cs, i_rs = cs.signals.index("state"), rs.signals.index("rig_state")
    end, heating_since = time.monotonic() + timeout_s, None
    with open_bus(cfg.bus) as bus:
        while time.monotonic() < end:
            if heating_since is not None and time.monotonic() - heating_since >= settle_s:
                return True
            m = recv(bus, 0.1)
            if m is None or m.is_extended_id:
                continue
            if m.arbitration_id == hc.frame_id and heating_since is None:
                v = hc.decode(m.data)
                if v[i_p] > 0 or v[i_n] > 0:
                    heating_since = time.monotonic()
            elif heating_since is not None and (
                    (m.arbitration_id == cs.frame_id and cs.decode(m.data)[i_cs] == sv.FAULT)
                    or (m.arbitration_id == rs.frame_id and rs.decode(m.data)[i_rs] != RIG_ARMED)):
                return False
    raise SmaHilError(f"the controller never drove a heater within {timeout_s:g} s")


PROCESS_ATTEMPTS = 3


def run_process_fault(path: str, fault: Fault, expected: str, who: str) -> Row:
    """Kill one process of a settled loop; a loop that faulted on its own before the kill
    (a machine stall) is started again, at most PROCESS_ATTEMPTS times in all."""
    for attempt in range(1, PROCESS_ATTEMPTS + 1):
        row = _process_attempt(path, fault, expected)
        if row is not None:
            if attempt > 1:
                row.observed += (f" (attempt {attempt} of {PROCESS_ATTEMPTS}: the loop latched "
                                 "on its own before the kill in the earlier ones)")
            return row
    return Row(fault.kind, "-", expected, f"the loop faulted before the kill in all "
               f"{PROCESS_ATTEMPTS} attempts (machine stalls longer than the bench's timeouts)",
               False, None, None, math.nan, False, None, 0, False)


def _process_attempt(path: str, fault: Fault, expected: str) -> Row | None:
    with tempfile.TemporaryDirectory(prefix="sma-hil-faults-") as w:
        rig = _cli("rig", path, "--json", f"{w}/rig.json", "--series", f"{w}/rig.npz", "--quiet")
        if not rig.stdout.readline().startswith("READY"):
            rig.kill()
            raise SmaHilError("the rig did not start: " + rig.stderr.read()[-300:])
        ctl = _cli("run", path, "--external-rig", "--duration", "30", "--json", f"{w}/ctl.json",
                   "--trace", f"{w}/ctl.log", "--quiet")
        try:
            settled = _settled(config.load(path))
        except BaseException:
            for p in (ctl, rig):
                p.kill()
                p.wait()
            raise
        victim = ctl if fault.kind == "controller_killed" else rig
        victim.send_signal(signal.SIGKILL)
        victim.wait(10)
        time.sleep(0.5)
        other = rig if victim is ctl else ctl
        other.send_signal(signal.SIGTERM if other is rig else signal.SIGINT)
        other.wait(30)
        if not settled:
            return None
        if fault.kind == "controller_killed":
            r = json.loads(open(f"{w}/rig.json").read())
            lat = r["timeout_heaters_off_after_s"]
            with np.load(f"{w}/rig.npz") as z:
                temps = np.maximum(z["temp_pos_K"], z["temp_neg_K"])
            detected = r["command_timeouts"] >= 1 and r["rig_state"] == 2
            observed = (f"rig latched {'CMD_TIMEOUT' if detected else 'nothing'} "
                        f"{lat * 1e3:.1f} ms after the last command" if lat else "rig never latched")
            peak = float(temps.max())
            ok = detected and r["heater_on_while_not_armed"] == 0
            counted = r["frames_sent"] + r["frames_received"]
            recorded = None            # the killed controller's trace is cut short by design
        else:
            try:
                c = json.loads(open(f"{w}/ctl.json").read())
            except OSError as err:
                raise SmaHilError(f"the controller left no figures: {ctl.stderr.read()[-400:]}") from err
            lat = c["controller"]["watchdog_tripped_after_s"]
            detected = c["controller"]["controller_fault"] == sv.F_ENCODER_TIMEOUT
            observed = (f"controller {c['controller']['fault_name']}"
                        + (f" {lat * 1e3:.1f} ms after the last report" if lat else ""))
            peak = float(c["tracking"].get("max_wire_temp_K") or math.nan)
            recorded, counted = c["trace"]["frames_recorded"], c["trace"]["frames_counted"]
            ok = detected and recorded == counted
        return Row(fault.kind, "-", expected, observed, detected, lat, lat, peak, False,
                   recorded, counted, bool(ok))


def run(args) -> int:
    path = args.config or "bench_configs/virtual_rig.toml"
    base = config.load(path)
    rows = [run_lockstep_fault(base, f, e, w) for f, e, w in ROWS]
    if not args.no_processes:
        rows += [run_process_fault(path, f, e, w) for f, e, w in PROCESS_ROWS]
    _print(rows)
    if args.json:
        report.write_json(args.json, {"config": path, "rows": [dataclasses.asdict(r) for r in rows]})
    return 0 if all(r.passed for r in rows) else 1


def _frames(r) -> str:
    rec = "-" if r.frames_recorded is None else str(r.frames_recorded)
    return f"{rec}/{r.frames_counted}"


def _print(rows) -> None:
    def ms(v):
        return "-" if v is None else f"{v * 1e3:.1f}"
    print(f"{'fault':<17} {'dir':<13} {'det':<4} {'det ms':>7} {'off ms':>7} {'peak K':>7} "
          f"{'recov':<5} {'frames rec/cnt':>15} {'ok':<4} observed")
    for r in rows:
        print(f"{r.fault:<17} {r.direction:<13} {'yes' if r.detected else 'no':<4} "
              f"{ms(r.detection_latency_s):>7} {ms(r.heaters_off_after_s):>7} {r.peak_wire_temp_K:7.1f} "
              f"{'yes' if r.recovered else 'no':<5} {_frames(r):>15} "
              f"{'PASS' if r.passed else 'FAIL':<4} {r.observed}")
    print(f"{sum(r.passed for r in rows)} of {len(rows)} rows as expected")


def add_arguments(p) -> None:
    p.add_argument("config", nargs="?", default=None, help="bench file (default: virtual_rig.toml)")
    p.add_argument("--json", metavar="PATH", help='write {"rows": [...]}')
    p.add_argument("--no-processes", action="store_true",
                   help="skip the two rows that kill real processes (lock-step rows only)")
