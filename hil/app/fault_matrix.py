"""``sma-hil faults``: every fault of ``hil.nodes.faults`` against the closed loop, one row each.

Each row names the one fault it must latch (``expect``: ``controller:NAME``,
``rig:NAME``, or ``""`` for "no fault at all") and passes only when that is what
latched: the root fault of the two sides (``hil.outcome.verdict.root_fault``: the rig's
CTRL_FAULT after a controller fault, or the controller's RIG_FAULT after a rig latch,
are consequences, not second faults).  Besides, in every row: no wire past its limit
(+1 K, one tick), no heater on while the rig is not armed, every frame counted is in
the trace, and, for recoverable faults, the loop back on the set-point after the
documented clear + re-arm.

Bus and rig faults run in lock-step (simulated clock, in-process ``virtual`` bus, the very
nodes of the real-time bridge): deterministic and fast.  Process rows (a process killed,
the rig's clock drifting) run real processes on the bench's bus (``hil.app.fault_process``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from drivers.protocol import load_protocol
from firmware_model import supervisor as sv
from firmware_model.dbc_facts import ControllerFault, RigFault
from hil.outcome import verdict as vd
from hil.bench import assembly
from hil.nodes.faults import Fault
from hil.nodes.rig import LATCHED_OFF

START, RUN_S, LAT_NS = 0.2, 0.6, 100_000
RECOVERY_S = 0.5
E2E, ENC = "controller:E2E_ERRORS", "controller:ENCODER_TIMEOUT"
# (fault, what the documentation says happens, the one fault that must latch)
ROWS = [
    (Fault("drop", START, 0.001), "tolerated: one report lost, counted, no fault", ""),
    (Fault("burst_drop", START, 0.03), "controller ENCODER_TIMEOUT, heaters off", ENC),
    (Fault("burst_drop", START, 0.03, "to_rig"), "rig CMD_TIMEOUT, heaters off", "rig:CMD_TIMEOUT"),
    (Fault("delay", START, 0.05), "rig refuses commands older than 5 ms, CMD_TIMEOUT, heaters off",
     "rig:CMD_TIMEOUT"),
    (Fault("jitter", START, 0.05), "0-2 ms of random delay reorders 1 ms-spaced reports: "
     "E2E_ERRORS (counter order), heaters off", E2E),
    (Fault("duplicate", START, 0.05), "controller E2E_ERRORS (repeated counters), heaters off", E2E),
    (Fault("reorder", START, 0.05), "controller E2E_ERRORS (counter order), heaters off", E2E),
    (Fault("bitflip", START, 0.05), "controller E2E_ERRORS (CRC), heaters off", E2E),
    (Fault("bitflip", START, 0.05, "to_rig"), "rig rejects every command (CRC), CMD_TIMEOUT, "
     "heaters off", "rig:CMD_TIMEOUT"),
    (Fault("wrong_length", START, 0.05), "controller E2E_ERRORS (length), heaters off", E2E),
    (Fault("replay", START, 0.05), "controller E2E_ERRORS (repeated counter), heaters off", E2E),
    (Fault("frozen_counter", START, 0.05), "controller E2E_ERRORS (frozen counter), heaters off", E2E),
    (Fault("bus_down", START, 0.03), "controller ENCODER_TIMEOUT, heaters off", ENC),
    (Fault("encoder_stuck", START, 0.4), "not detectable as such: observer derates, no overheat, "
     "no fault", ""),
    (Fault("encoder_glitch", START, 0.01), "controller OUT_OF_RANGE (N1), heaters off",
     "controller:OUT_OF_RANGE"),
    (Fault("noise_burst", START, 0.05), "degraded: 2 deg rms stays inside N1/N2, no fault", ""),
    (Fault("sensor_dropout", START, 0.03), "controller ENCODER_TIMEOUT, heaters off", ENC),
    (Fault("heater_stuck_on", START, 0.4), "rig OVERTEMP at the limit: main relay opens, heaters "
     "off", "rig:OVERTEMP"),
    (Fault("over_temperature", START, 0.4), "driver over-power: OVERTEMP at the limit, relay "
     "opens, controller RIG_FAULT", "rig:OVERTEMP"),
]
UNRECOVERABLE = ("heater_stuck_on", "over_temperature")   # the relay stays open: by design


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
    expected: str                  # the documented outcome, in words
    expect: str                    # the one fault that must latch ("" none)
    controller_fault: str          # first fault latched by each side ("NONE": none)
    rig_fault: str | None          # None: not observed (an external or killed rig)
    observed: str
    detection_latency_s: float | None
    heaters_off_after_s: float | None
    peak_wire_temp_K: float
    recovered: bool | None
    frames_recorded: int | None
    frames_counted: int
    passed: bool
    problems: list = dataclasses.field(default_factory=list)
    applies: bool = True           # False: this rig cannot run the row; observed says why


def _cfg(base):
    rep = dataclasses.replace
    return rep(base, scenario=rep(base.scenario, duration_s=RUN_S), faults=())


def run_lockstep_fault(base, fault: Fault, expected: str, expect: str) -> Row:
    cfg = _cfg(base)
    rec = _Recorder()
    ls = assembly.lockstep(cfg, load_protocol(), faults=[fault], trace=rec)
    rig, ctl = ls.rig, ls.ctl
    end = fault.start_s + fault.duration_s
    seen = {"rig_t": None, "ctl_t": None, "rearmed": None}

    def on_period(t):
        ts = rig.t_s(t)
        if seen["rig_t"] is None and rig.first_fault and ts >= 0:
            seen["rig_t"] = ts
        if seen["ctl_t"] is None and ctl.first_fault and ts >= 0:
            seen["ctl_t"] = ts
        if ts <= end + 0.02:
            return
        # recovery, the documented way, once the fault is over
        if ctl.state == sv.FAULT and ctl.clear_fault():
            ctl.arm()
            seen["rearmed"] = ts
        elif rig.state == LATCHED_OFF and ctl.state == sv.RUNNING and seen["rearmed"] is None \
                and not rig.relay_open:
            ctl.fw.disarm()                 # the rig latched alone: re-arm through IDLE
            ctl.arm()
            seen["rearmed"] = ts
    try:
        ls.run(RUN_S + RECOVERY_S, on_period=on_period, shutdown=False)
        return _row(cfg, fault, expected, expect, rig, ctl, rec, seen)
    finally:
        ls.close()


def one_period_of_heat(cfg, fault) -> float:
    """How far past its limit a wire may get with a rig that works: the rig reads it once
    a period, so by one period of the fastest heating there (full duty, plus an injected
    driver's extra power) less the cooling at the limit; at least 1 K."""
    th = cfg.thermal
    extra_W = th.cooling_rate_per_s / th.heating_gain_K_per_J * fault.mag \
        if fault.kind == "over_temperature" else 0.0
    rate = th.heating_gain_K_per_J * (cfg.heater.max_power_W + extra_W) \
        - th.cooling_rate_per_s * th.temp_limit_K
    return max(1.0, rate / cfg.rig.rate_Hz)


def _row(cfg, fault, expected, expect, rig, ctl, rec, seen) -> Row:
    r, c = rig.series_dict(), ctl.series_dict()
    ok = np.isfinite(r["t_s"])
    t_s = r["t_s"][ok]
    p_on = (r["power_pos_W"][ok] > 0) | (r["power_neg_W"][ok] > 0)
    temps = np.maximum(r["temp_pos_K"][ok], r["temp_neg_K"][ok])
    theta_d = np.interp(t_s, c["t_s"], c["theta_d_rad"]) if len(c["t_s"]) else t_s * 0
    err = np.degrees(np.abs(r["theta_rad"][ok] - theta_d))
    peak = float(temps[t_s >= fault.start_s].max())
    cf, rf = ControllerFault(ctl.first_fault).name, RigFault(rig.first_fault).name
    root, why = vd.root_fault(cf, rf)
    side = (root or "").split(":")[0]
    det_t = {"controller": seen["ctl_t"], "rig": seen["rig_t"]}.get(side)
    off_after = None
    if det_t is not None:
        stop = seen["rearmed"] if seen["rearmed"] is not None else t_s[-1]
        idx = np.nonzero((t_s >= fault.start_s) & (t_s <= stop) & p_on)[0]
        last_on = t_s[idx[-1]] if len(idx) else fault.start_s
        off_after = max(0.0, float(last_on - fault.start_s) + 1e-3)
    recovered = bool(err[-50:].max() < 1.0) and ctl.state == sv.RUNNING
    counted = ctl.frames_sent + ctl.frames_received
    problems = []
    if root != expect:
        problems.append(f"latched {why}, expected {expect or 'no fault'}")
    if peak >= cfg.thermal.temp_limit_K + one_period_of_heat(cfg, fault):
        problems.append(f"peak wire temperature {peak:.1f} K past the limit")
    if rig.heater_on_after_timeout:
        problems.append("a heater was on while the rig was not armed")
    if rec.recorded != counted:
        problems.append(f"trace {rec.recorded} of {counted} frames")
    if fault.kind == "drop" and ctl.rx.counts.lost == 0:
        problems.append("the lost report was not counted")
    if expect and off_after is None:
        problems.append("heaters never went off after the fault")
    if fault.kind not in UNRECOVERABLE and not recovered:
        problems.append("the loop did not come back after clear + re-arm")
    lat = None if det_t is None else max(0.0, det_t - fault.start_s)
    observed = (f"{why}" + ("" if lat is None else f" at +{lat * 1e3:.0f} ms")
                + f", rejected {ctl.frames_rejected}/{rig.frames_rejected}, lost "
                f"{ctl.rx.counts.lost}, stale cmds {rig.stale_commands}")
    return Row(fault.kind, fault.direction, expected, expect, cf, rf, observed, lat, off_after,
               peak, recovered, rec.recorded, counted, not problems, problems)
