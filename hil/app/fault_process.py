"""The fault matrix's real-process rows: a process killed, and the rig's clock drifting.

Killed: rig and controller run as two commands (``sma-hil rig`` + ``sma-hil run
--external-rig``) on one channel of the bench's bus; once the loop is settled one is
SIGKILLed and the other must latch the named fault.  A loop that latched on its own
before the kill is started again, at most ``PROCESS_ATTEMPTS`` times, and the row says
so, only when the machine is seen to have held one of its processes back as long as the
timeout that latched (a stall of this shared machine: hil/measure/runqueue.py); without
that evidence the row fails, since a slow bridge latches the same faults.

Drift: ``sma-hil run`` for ``DRIFT_S`` with the virtual rig's crystal off by
``rig.clock_skew_ppm`` (+200, -200) against the no-skew row measured just before, in the
same matrix run: no fault, report -> command latency p99 within ``DRIFT_P99_RATIO`` of
the no-skew row's, and no burst of missed reports (see the bounds below).  The design
this replaced (a grid aligned once to the first report) measured 2.0-2.2x the no-skew
row's latency p99 on these rows: the bound has teeth (tests/test_clock_drift.py shows
the same on simulated time).  A drift run whose loop latched a timing fault on its own
(OVERRUN, a timeout) is started again like a killed row's, on the same evidence.
"""
from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

from drivers.transports.bus import claim
from drivers.errors import SmaHilError
from drivers.protocol import load_protocol
from firmware_model import supervisor as sv
from hil.outcome import verdict as vd
from hil.outcome.report import plural
from hil.app.fault_matrix import Row
from hil.bench.benches import SHARED_MACHINE_SETTINGS
from hil.nodes.faults import Fault
from hil.nodes.rig import ARMED as RIG_ARMED
from hil.measure.runqueue import RunQueueWatch, machine_late
from hil.runtime.rigproc import RunDir

PROCESS_ATTEMPTS = 3
# what a stall of this shared machine latches in a drift run (the timeouts are widened)
STALL_FAULTS = {"OVERRUN", "ENCODER_TIMEOUT", "CMD_TIMEOUT", "CTRL_STATUS_TIMEOUT",
                "RIG_STATUS_TIMEOUT"}
DRIFT_S, DRIFT_PPM = 10.0, (200.0, -200.0)
# the drift rows measure the controller's phase tracking, not this shared machine's
# stalls: like the soak (docs/realtime.md), they widen the timeouts
DRIFT_SETTINGS = SHARED_MACHINE_SETTINGS
# a "burst": more than 1 % of reports missed, or more in a row than the longest stall of
# either process this machine kind has shown (22 ms in an hour's soak: docs/realtime.md)
DRIFT_P99_RATIO, DRIFT_MAX_MISSED_PCT, DRIFT_MAX_MISSED_IN_A_ROW = 1.5, 1.0, 25
KILLED = [
    (Fault("controller_killed", 0.0, 1.0), "rig CMD_TIMEOUT, heaters off", "rig:CMD_TIMEOUT"),
    (Fault("rig_killed", 0.0, 1.0), "controller ENCODER_TIMEOUT, zero-duty commands",
     "controller:ENCODER_TIMEOUT"),
]


def latched_timeout_s(fault: str, cfg) -> float:
    """How long a process must have been held back for ``fault`` (one of STALL_FAULTS)
    to latch on the bench ``cfg``: the timeout it names (OVERRUN: its ticks in a row)."""
    from hil.runtime.loops import OVERRUN_TRIP_TICKS
    return {"OVERRUN": OVERRUN_TRIP_TICKS / cfg.controller.rate_Hz,
            "ENCODER_TIMEOUT": cfg.runner.watchdog_s,
            "CMD_TIMEOUT": cfg.rig.command_timeout_s,
            "CTRL_STATUS_TIMEOUT": cfg.rig.ctrl_status_timeout_s,
            "RIG_STATUS_TIMEOUT": cfg.safety.rig_status_timeout_s}[fault]


def _cli(*args):
    return subprocess.Popen([sys.executable, "-m", "hil", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def shared_channel(cfg) -> tuple[list[str], object]:
    """``--set`` arguments that put two separately started commands on one channel, and
    the bus for a third party (this matrix, watching) to join it."""
    bus, child_sets = claim(cfg.bus)
    return [a for o in child_sets for a in ("--set", o)], bus.replaced(exclusive=False)


def process_rows(bench: str, cfg, extra=(), stop=None) -> list[Row]:
    """The rows with real processes; ``stop`` (a StopFlag): no further row once it is set."""
    rows = []
    for f, e, x in KILLED:
        if stop is not None and stop.set:
            return rows
        rows.append(killed_row(bench, cfg, f, e, x, extra))
    if stop is not None and stop.set:
        return rows
    return rows + drift_rows(bench, extra)


def _settled(bus_cfg, timeout_s: float = 30.0, settle_s: float = 0.5) -> bool:
    """Listen on the bench's bus until the controller drives a heater, then ``settle_s``
    more.  False if, by then, either side had latched a fault (ControllerStatus FAULT,
    RigStatus not ARMED)."""
    from drivers.transports.bus import open_bus, recv
    proto = load_protocol()
    hc, cs, rs = (proto.codec(n) for n in ("HeaterCommand", "ControllerStatus", "RigStatus"))
    i_p, i_n = hc.signals.index("duty_pos"), hc.signals.index("duty_neg")
    i_cs, i_rs = cs.signals.index("state"), rs.signals.index("rig_state")
    end, heating_since = time.monotonic() + timeout_s, None
    with open_bus(bus_cfg) as bus:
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


def killed_row(bench, cfg, fault: Fault, expected: str, expect: str, extra=()) -> Row:
    earlier = []
    for attempt in range(1, PROCESS_ATTEMPTS + 1):
        with RunQueueWatch() as watch:
            row = _killed_attempt(bench, cfg, fault, expected, expect, extra)
        if isinstance(row, Row):
            if earlier:
                row.observed += (f" (attempt {attempt} of {PROCESS_ATTEMPTS}: the loop latched "
                                 f"on its own before the kill in the earlier ones: {'; '.join(earlier)})")
            return row
        why = machine_stalled(row, cfg, watch)
        if why is None:
            return Row(fault.kind, "-", expected, expect, "-", None, f"the loop latched {row or 'a fault'} "
                       "on its own before the kill, and no process of it was held back by the "
                       "machine that long: the code, not the machine, was late", None, None,
                       math.nan, None, None, 0, False, ["latched before the kill"])
        earlier.append(why)
    return Row(fault.kind, "-", expected, expect, "-", None, f"the loop faulted before the kill "
               f"in all {PROCESS_ATTEMPTS} attempts (machine stalls longer than the bench's "
               f"timeouts: {'; '.join(earlier)})", None, None, math.nan, None, None, 0, False,
               ["never settled"])


def machine_stalled(root: str, cfg, watch) -> str | None:
    """Why a loop that latched ``root`` on its own reads as the machine's stall: a timing
    fault, and a process held back at least its timeout (hil/measure/runqueue.py); None
    otherwise (the row then fails: a retry must not hide a slow bridge)."""
    fault = root.split(":")[-1]
    if fault not in STALL_FAULTS:
        return None
    t = latched_timeout_s(fault, cfg)
    hold = machine_late(watch, t, t)
    return None if hold is None else f"{root}, {hold}"


def _killed_attempt(bench, cfg, fault, expected, expect, extra) -> Row | None:
    ch, watch_bus = shared_channel(cfg)
    with RunDir() as w:
        rig = _cli("rig", bench, "--json", f"{w}/rig.json", "--series", f"{w}/rig.npz",
                   "--quiet", *extra, *ch)
        if not rig.stdout.readline().startswith("READY"):
            rig.kill()
            raise SmaHilError("the rig did not start: " + rig.stderr.read()[-300:])
        ctl = _cli("run", bench, "--external-rig", "--duration", "30", "--json",
                   f"{w}/ctl.json", "--trace", f"{w}/ctl.log", "--quiet", *extra, *ch)
        try:
            settled = _settled(watch_bus)
        except BaseException:
            for p in (ctl, rig):
                p.kill()
                p.wait()
            raise
        if not settled:
            for p in (ctl, rig):
                p.send_signal(signal.SIGTERM)
            for p in (ctl, rig):
                p.wait(30)
            return _latched(w)
        victim = ctl if fault.kind == "controller_killed" else rig
        victim.send_signal(signal.SIGKILL)
        victim.wait(10)
        time.sleep(0.5)
        other = rig if victim is ctl else ctl
        other.send_signal(signal.SIGTERM if other is rig else signal.SIGINT)
        other.wait(30)
        problems = []
        if fault.kind == "controller_killed":
            r = json.loads(open(f"{w}/rig.json").read())
            lat = r["timeout_heaters_off_after_s"]
            cf, rf = "-", r["rig_first_fault"]
            root, why = (f"rig:{rf}" if rf != "NONE" else ""), f"rig {rf}"
            if r["heater_on_while_not_armed"]:
                problems.append("a heater was on while the rig was not armed")
            counted, recorded = r["frames_sent"] + r["frames_received"], None
            peak = math.nan
        else:
            try:
                c = json.loads(open(f"{w}/ctl.json").read())
            except OSError as err:
                raise SmaHilError(f"the controller left no figures: {ctl.stderr.read()[-400:]}") from err
            lat = c["controller"]["watchdog_tripped_after_s"]
            cf, rf = c["controller"]["controller_first_fault"], None
            root, why = (f"controller:{cf}" if cf != "NONE" else ""), f"controller {cf}"
            recorded, counted = c["trace"]["frames_recorded"], c["trace"]["frames_counted"]
            if recorded != counted:
                problems.append(f"trace {recorded} of {counted} frames")
            peak = float(c["tracking"].get("max_wire_temp_K") or math.nan)
        if root != expect:
            problems.append(f"latched {why}, expected {expect}")
        observed = why + ("" if not lat else f" {lat * 1e3:.1f} ms after the victim's last frame")
        return Row(fault.kind, "-", expected, expect, cf, rf, observed, lat, lat, peak, None,
                   recorded, counted, not problems, problems)


def _latched(w: str) -> str:
    """The root fault the two commands of an attempt latched on their own ("" if none
    could be read)."""
    def first(name, key):
        try:
            m = json.loads(open(f"{w}/{name}").read())
        except (OSError, ValueError):
            return None
        return (m.get("controller") or {}).get(key) if name == "ctl.json" else m.get(key)
    root, _ = vd.root_fault(first("ctl.json", "controller_first_fault") or "NONE",
                            first("rig.json", "rig_first_fault"))
    return root or ""


def drift_rows(bench, extra=()) -> list[Row]:
    base = _drift_attempts(bench, 0.0, extra)
    rows = [_drift_row(base, None)]
    for ppm in DRIFT_PPM:
        rows.append(_drift_row(_drift_attempts(bench, ppm, extra), base))
    return rows


def _drift_attempts(bench, ppm, extra) -> dict:
    """A drift run, started again (at most ``PROCESS_ATTEMPTS`` times) when its loop
    latched a timing fault the widened timeouts do not cover (OVERRUN: ten ticks in a row
    over the period, which the controller's ~70 us of work per tick does not do unless
    the machine stalls it) AND a process of it was held back by the machine that long,
    as the process rows are; the row names the earlier ones."""
    from hil.bench import config
    sets = [*DRIFT_SETTINGS, *(v for k, v in zip(extra[::2], extra[1::2]) if k == "--set")]
    cfg = config.load(bench, sets)
    latched = []
    while True:
        with RunQueueWatch() as watch:
            d = _drift_run(bench, ppm, extra)
        root, _ = vd.root_fault(d["controller"]["controller_first_fault"],
                                (d.get("rig") or {}).get("rig_first_fault"))
        why = machine_stalled(root or "", cfg, watch) if root else None
        if why is None or len(latched) >= PROCESS_ATTEMPTS - 1:
            break
        latched.append(why)
    d["earlier_attempts"] = latched
    return d


def _drift_run(bench, ppm, extra) -> dict:
    with RunDir() as w:
        sets = [a for o in (*DRIFT_SETTINGS, f"rig.clock_skew_ppm={ppm!r}") for a in ("--set", o)]
        p = _cli("run", bench, "--duration", DRIFT_S, "--json", f"{w}/d.json", "--quiet",
                 *sets, *extra)
        _out, err = p.communicate(timeout=DRIFT_S + 120)
        try:
            d = json.loads(open(f"{w}/d.json").read())
        except OSError as e:
            raise SmaHilError(f"the drift run at {ppm:+g} ppm left no figures: {err[-400:]}") from e
    d["ppm"] = ppm
    return d


def _drift_row(d, base) -> Row:
    c, r, lat = d["controller"], d.get("rig") or {}, d.get("latency_us") or {}
    root, why = vd.root_fault(c["controller_first_fault"], r.get("rig_first_fault"))
    problems = [] if root == "" else [f"latched {why}"]
    p99 = lat.get("p99_us")
    ratio = None
    if base is not None:
        b99 = (base.get("latency_us") or {}).get("p99_us")
        ratio = p99 / b99 if p99 and b99 else None
        if ratio is None or ratio > DRIFT_P99_RATIO:
            problems.append(f"latency p99 {p99} us vs {b99} us without skew (allowed "
                            f"{DRIFT_P99_RATIO:g}x)")
    burst = c["max_missed_reports_in_a_row"]
    if burst > DRIFT_MAX_MISSED_IN_A_ROW:
        problems.append(f"{burst} reports missed in a row (allowed {DRIFT_MAX_MISSED_IN_A_ROW})")
    missed_pct = 100.0 * c["missed_reports"] / max(1, c["controller_ticks"])
    if missed_pct > DRIFT_MAX_MISSED_PCT:
        problems.append(f"{missed_pct:.2f} % of reports missed (allowed {DRIFT_MAX_MISSED_PCT:g} %)")
    earlier = d.get("earlier_attempts") or []
    observed = (f"{why}; latency p50 {lat.get('p50_us') or 0:.0f} / p99 {p99 or 0:.0f} us"
                + ("" if ratio is None else f" ({ratio:.2f}x the no-skew row)")
                + f", missed {c['missed_reports']} (at most {burst} in a row), "
                f"{plural(d['loop']['ticks'] or 0, 'tick')}"
                + ("" if not earlier else f" (attempt {len(earlier) + 1} of {PROCESS_ATTEMPTS}: "
                   f"the earlier latched {'; '.join(earlier)} on their own)"))
    return Row(f"clock_skew {d['ppm']:+g} ppm", "-", "no fault; latency p99 within "
               f"{DRIFT_P99_RATIO:g}x of the no-skew row; no burst of missed reports", "",
               c["controller_first_fault"], r.get("rig_first_fault"), observed, None, None,
               float(d["tracking"].get("max_wire_temp_K") or math.nan), None, None,
               c["frames_sent"] + c["frames_received"], not problems, problems)
