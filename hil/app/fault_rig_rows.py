"""The fault matrix's rig-side rows in real time, against a rig process of either
implementation (``rig.implementation``: the Python rig or the C firmware behind the same
simulated hardware): what the rig itself must catch, with the same oracles for both.

Each row starts ``sma-hil rig`` (``hil.runtime.rigproc.RigProcess``, its control channel
for the hardware faults) on a channel of its own, and a scripted controller in this
process on that channel: it arms the rig (ControllerStatus ARMED every 10 ms) and answers
each EncoderReport with a HeaterCommand at ``DUTY`` on the positive wire; from ``WARM_S``
it misbehaves as the row says, for ``WINDOW_S``.  Its status says ARMED until a RigStatus
shows the rig armed, RUNNING after (as the controller's); once a RigStatus shows the rig latched,
it answers as the controller's supervisor does (ControllerStatus FAULT, zero duty), so it
never re-arms a latched rig.  The oracles are what the bus shows and what the rig's own
results say:

- the first rig fault in a RigStatus on the bus is the one the row names ("" none), and
  the rig's JSON agrees; once latched, a RigStatus a status period later has both heater
  bits off; no heater on while the rig is not armed;
- a row that names CMD_TIMEOUT: the heaters went off within the command timeout plus one
  tick of the last applied command (``timeout_heaters_off_after_s``: on the C rig measured
  at the pins, on the Python rig where its MCU turned them off), plus ``JITTER_S``;
- a row that names OVERTEMP: the relay open, no wire past the limit by more than one
  period of heating (as ``hil.app.fault_matrix``);
- the rows whose frames must change nothing (corrupted, forged, repeated, flood): no
  fault, the wire never driven above ``DUTY`` (the bad frames ask ``BAD_DUTY``), and every
  bad frame counted by the rig (rejected, refused as stale, or unknown).
"""
from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass

import can
import numpy as np

from drivers.transports.bus import claim, open_bus
from drivers.errors import SmaHilError
from drivers.protocol import load_protocol
from firmware_model.dbc_facts import ControllerState, RigFault, RigState
from hil.app.fault_matrix import Row, one_period_of_heat
from hil.nodes.faults import Fault
from hil.runtime.rigproc import RigProcess, RunDir

DUTY, BAD_DUTY = 0.2, 0.9
WARM_S, WINDOW_S, TAIL_S = 0.4, 0.1, 0.3
JITTER_S = 0.001             # the rig's loop waking late by this much is not a failure
FLOOD_PER_MS, FLOOD_ID = 5, 0x7A0
RIG_ARMED, RIG_LATCHED = int(RigState.ARMED), int(RigState.LATCHED_OFF)


@dataclass(frozen=True)
class RigRow:
    name: str
    expected: str            # the documented outcome, in words
    expect: str              # the one fault that must latch ("" none)
    hardware: str | None = None     # a fault for the rig's control channel, from WARM_S


ROWS = [
    RigRow("controller_silent", "no frame from the controller: rig CMD_TIMEOUT, heaters off "
           "within the timeout plus one tick", "rig:CMD_TIMEOUT"),
    RigRow("status_lost", "commands go on, no ControllerStatus: rig CTRL_STATUS_TIMEOUT, "
           "heaters off", "rig:CTRL_STATUS_TIMEOUT"),
    RigRow("status_fault", "ControllerStatus FAULT: rig CTRL_FAULT, heaters off",
           "rig:CTRL_FAULT"),
    RigRow("both_duties", "a command with both duties on: rig BOTH_DUTIES, heaters off",
           "rig:BOTH_DUTIES"),
    RigRow("stale_commands", "every command answers a report 10 ms old: refused (stale), "
           "rig CMD_TIMEOUT, heaters off", "rig:CMD_TIMEOUT"),
    RigRow("over_temperature", "the driver's extra power: OVERTEMP at the limit, relay open",
           "rig:OVERTEMP", "over_temperature@0+0.4"),
    RigRow("heater_stuck_on", "full power whatever is commanded: OVERTEMP at the limit, relay "
           "open", "rig:OVERTEMP", "heater_stuck_on@0+0.4"),
    RigRow("sensor_dropout", "no EncoderReport for 30 ms, so no command answers one: rig "
           "CMD_TIMEOUT, heaters off", "rig:CMD_TIMEOUT", "sensor_dropout@0+0.03"),
    RigRow("corrupted", f"beside each command one with a bad CRC asking {BAD_DUTY:g}: "
           "rejected, counted, nothing changes", ""),
    RigRow("forged", f"beside each command one with valid E2E, answering no report the rig "
           f"sent, asking {BAD_DUTY:g}: refused, counted, nothing changes", ""),
    RigRow("repeated", "each command sent twice (its counter repeated): rejected, counted, "
           "nothing changes", ""),
    RigRow("flood", f"{FLOOD_PER_MS} frames of an unknown ID per ms beside the loop: counted, "
           "nothing changes", ""),
]


class ScriptedController:
    """The controller's side of the protocol, scripted (module docstring)."""

    def __init__(self, bus, row: RigRow, proto):
        self.bus, self.row = bus, row
        self.cs, self.hc = proto.codec("ControllerStatus"), proto.codec("HeaterCommand")
        self.er, self.rs = proto.codec("EncoderReport"), proto.codec("RigStatus")
        self.status, self.command = proto.sender("ControllerStatus"), proto.sender("HeaterCommand")
        self.t0 = None
        self.seqs: list[int] = []
        self.rig_statuses: list[tuple[float, tuple]] = []   # (s since t0, values)
        self.reports: list[float] = []
        self.bad_sent = 0
        self.latched = self.rig_armed = False
        self.stop = threading.Event()
        self.error: str | None = None
        self.thread = threading.Thread(target=self._run, name=f"rig-row-{row.name}", daemon=True)

    def start(self):
        self.t0 = time.monotonic()
        self.thread.start()

    def _send(self, codec, data: bytes):
        self.bus.send(can.Message(arbitration_id=codec.frame_id, is_extended_id=False,
                                  data=data, check=False))

    def _phase(self, t: float) -> str:
        if t < WARM_S:
            return "warm"
        return "window" if t < WARM_S + WINDOW_S else "after"

    def _run(self):
        name, next_status, next_flood = self.row.name, 0.0, WARM_S
        rs_id, er_id = self.rs.frame_id, self.er.frame_id
        try:
            while not self.stop.is_set():
                t = time.monotonic() - self.t0
                misbehaving = self._phase(t) == "window"
                silent = misbehaving and name == "controller_silent"
                if t >= next_status and not silent and not (misbehaving and name == "status_lost"):
                    fault = (misbehaving and name == "status_fault") or self.latched
                    # ARMED until the rig says it is, then RUNNING (as the controller: an
                    # ARMED status would re-arm a latched rig before anyone saw the latch)
                    state = ControllerState.FAULT if fault else \
                        ControllerState.RUNNING if self.rig_armed else ControllerState.ARMED
                    self._send(self.cs, self.status.encode((int(state), 0)))
                    next_status = t + 0.01
                if name == "flood" and misbehaving and t >= next_flood:
                    for _ in range(FLOOD_PER_MS):
                        self.bus.send(can.Message(arbitration_id=FLOOD_ID, is_extended_id=False,
                                                  data=bytes(8), check=False))
                        self.bad_sent += 1
                    next_flood = t + 0.001
                m = self.bus.recv(0.0005)
                if m is None or m.is_extended_id:
                    continue
                if m.arbitration_id == rs_id:
                    v = self.rs.decode(m.data)
                    self.rig_statuses.append((t, v))
                    # as the controller's supervisor: a latched rig is its RIG_FAULT, heaters
                    # off from then on (never re-armed by an ARMED status)
                    self.latched = self.latched or v[4] == RIG_LATCHED
                    self.rig_armed = self.rig_armed or v[4] == RIG_ARMED
                elif m.arbitration_id == er_id and not silent:
                    self.reports.append(t)
                    self._answer(self.er.decode(m.data)[2], misbehaving)
        except Exception as err:                  # said in the row, never a hang
            self.error = f"{type(err).__name__}: {err}"

    def _answer(self, seq: int, misbehaving: bool):
        name = self.row.name
        self.seqs.append(seq)
        echo = seq
        if misbehaving and name == "stale_commands" and len(self.seqs) > 10:
            echo = self.seqs[-11]                     # a report 10 periods old
        both = misbehaving and name == "both_duties"
        duty = 0.0 if self.latched else DUTY
        data = self.command.encode((echo, duty, duty if both else 0.0))
        self._send(self.hc, data)
        if not misbehaving or self.row.name not in ("corrupted", "forged", "repeated"):
            return
        if name == "corrupted":
            bad = bytearray(self.command.encode((echo, BAD_DUTY, 0.0)))
            bad[0] ^= 0x5A                            # the CRC no longer matches
            self._send(self.hc, bytes(bad))
        elif name == "forged":                        # E2E valid, a report never sent
            self._send(self.hc, self.command.encode(((seq + 128) & 0xFF, BAD_DUTY, 0.0)))
        else:
            self._send(self.hc, data)                 # the very same frame: counter repeated
        self.bad_sent += 1


def run_row(bench: str, cfg, row: RigRow, extra=()) -> Row:
    proto = load_protocol()
    bus_cfg, child_sets = claim(cfg.bus)
    sets = [*extra, *(a for o in child_sets for a in ("--set", o))]
    total = WARM_S + WINDOW_S + TAIL_S + (0.4 if row.hardware else 0.0)
    with RunDir() as work:
        bus = open_bus(bus_cfg)
        rig = ctl = None
        try:
            rig = RigProcess(bench, work, total + 30.0, sets, silence_exit_s=total + 30.0,
                             control=True)
            if rig.died:
                raise SmaHilError(rig.died)
            ctl = ScriptedController(bus, row, proto)
            ctl.start()
            if row.hardware:
                time.sleep(max(0.0, WARM_S - (time.monotonic() - ctl.t0)))
                answer = rig.command(f"fault {row.hardware}")
                if not answer.startswith("OK"):
                    raise SmaHilError(f"the rig refused {row.hardware!r}: {answer}")
            time.sleep(max(0.0, total - (time.monotonic() - ctl.t0)))
        finally:                  # the rig first: the controller's silence is no fault here
            if rig is not None:
                rig.stop()
            if ctl is not None:
                ctl.stop.set()
                ctl.thread.join(2)
            bus.shutdown()
        if rig.died:
            raise SmaHilError(rig.died)
        stats = json.loads(open(f"{work}/rig.json").read())
        with np.load(f"{work}/rig.npz") as z:
            series = {k: z[k] for k in z.files}
    return judge(cfg, row, ctl, stats, series)


def _fault_name(value: int) -> str:
    return RigFault(value).name if value in RigFault._value2member_map_ else f"fault {value}"


def judge(cfg, row: RigRow, ctl: ScriptedController, stats: dict, series: dict) -> Row:
    problems = [] if ctl.error is None else [f"the scripted controller failed: {ctl.error}"]
    seen = next(((t, _fault_name(v[9])) for t, v in ctl.rig_statuses if v[9]), None)
    fault = seen[1] if seen else "NONE"
    root = f"rig:{fault}" if seen else ""
    if root != row.expect:
        problems.append(f"the bus showed {root or 'no fault'}, expected {row.expect or 'no fault'}")
    if stats["rig_first_fault"] != fault:
        problems.append(f"the rig's results say {stats['rig_first_fault']}, its RigStatus {fault}")
    if stats["heater_on_while_not_armed"]:
        problems.append("a heater was on while the rig was not armed")
    period_s = 1.0 / cfg.rig.rate_Hz
    status_s = cfg.rig.status_period_s
    if seen:
        later = [v for t, v in ctl.rig_statuses if t >= seen[0] + status_s + period_s]
        if not later or later[0][2] or later[0][3]:
            problems.append("a heater bit was still on a status period after the latch")
    det = None if not seen else max(0.0, seen[0] - WARM_S)   # 0: before the fault began
    off = stats.get("timeout_heaters_off_after_s")
    if row.expect == "rig:CMD_TIMEOUT":
        bound = cfg.rig.command_timeout_s + period_s + JITTER_S
        if off is None or not cfg.rig.command_timeout_s < off <= bound:
            problems.append(f"heaters off {off} s after the last command (allowed "
                            f"({cfg.rig.command_timeout_s:g}, {bound:g}] s)")
    ok = np.isfinite(series["t_s"])
    temps = np.maximum(series["temp_pos_K"][ok], series["temp_neg_K"][ok])
    peak = float(temps.max()) if temps.size else math.nan
    if row.expect == "rig:OVERTEMP":
        if not stats["relay_open"]:
            problems.append("the relay did not open")
        extra = Fault("over_temperature", 0.0, 1.0) if row.name == "over_temperature" else \
            Fault("heater_stuck_on", 0.0, 1.0)
        if peak >= cfg.thermal.temp_limit_K + one_period_of_heat(cfg, extra):
            problems.append(f"peak wire temperature {peak:.1f} K past the limit")
    if row.name in ("corrupted", "forged", "repeated", "flood"):
        p_max = cfg.heater.max_power_W
        top = float(series["power_pos_W"][ok].max()) / p_max if ok.any() else 0.0
        if top > DUTY + 1e-3:
            problems.append(f"the positive wire was driven at {top:.3g} (only {DUTY:g} was "
                            "commanded validly)")
        counted = {"corrupted": stats["rx_counts"]["crc"],
                   "repeated": stats["rx_counts"]["repeated"],
                   "forged": stats["stale_commands_refused"],
                   "flood": stats["rx_counts"]["unknown_id"]}[row.name]
        if counted < ctl.bad_sent:
            problems.append(f"{ctl.bad_sent} bad frames sent, {counted} counted by the rig")
        if ctl.bad_sent == 0:
            problems.append("no bad frame was sent")
    observed = (f"{'rig ' + fault if seen else 'no fault'}"
                + ("" if det is None else f" at +{det * 1e3:.0f} ms")
                + f", rejected {stats['frames_rejected']}, stale cmds "
                f"{stats['stale_commands_refused']}" + (f", bad frames sent {ctl.bad_sent}"
                                                        if ctl.bad_sent else "")
                + f" ({stats.get('rig_implementation', 'python')} rig)")
    return Row(row.name, "rig-side", row.expected, row.expect, "-", stats["rig_first_fault"],
               observed, det, off if row.expect == "rig:CMD_TIMEOUT" else None, peak, None,
               None, stats["frames_sent"] + stats["frames_received"], not problems, problems)


def run_rows(bench: str, cfg, extra=(), stop=None, rows=ROWS) -> list[Row]:
    """Every row; one whose rig latched a timeout before the row's fault began (this
    shared machine held a process back that long: ``hil.app.fault_process``'s evidence
    rule, ``RunQueueWatch``) is run again, at most ``PROCESS_ATTEMPTS`` times, and says so;
    without that evidence it fails (a slow rig latches the same faults)."""
    from hil.app.fault_process import PROCESS_ATTEMPTS, machine_stalled
    from hil.measure.runqueue import RunQueueWatch
    out = []
    for row in rows:
        if stop is not None and stop.set:
            break
        earlier = []
        for attempt in range(1, PROCESS_ATTEMPTS + 1):
            try:
                with RunQueueWatch() as watch:
                    r = run_row(bench, cfg, row, extra)
            except SmaHilError as err:
                r = Row(row.name, "rig-side", row.expected, row.expect, "-", None,
                        f"the row did not run: {err}", None, None, math.nan, None, None, 0,
                        False, [str(err)])
                break
            early = r.detection_latency_s == 0.0 and r.rig_fault not in (None, "NONE") \
                and f"rig:{r.rig_fault}" != row.expect
            why = machine_stalled(f"rig:{r.rig_fault}", cfg, watch) if early else None
            if why is None or attempt == PROCESS_ATTEMPTS:
                break
            earlier.append(why)
        if earlier:
            r.observed += (f" (attempt {len(earlier) + 1} of {PROCESS_ATTEMPTS}: the rig "
                           f"latched on its own before the fault in the earlier ones: "
                           f"{'; '.join(earlier)})")
        out.append(r)
    return out


def not_applicable(fault: Fault, expected: str, expect: str, why: str) -> Row:
    """A lock-step row the C rig cannot run, and why: in the table, not judged."""
    return Row(fault.kind, fault.direction, expected, expect, "-", None, f"n/a: {why}", None,
               None, math.nan, None, None, 0, False, [], applies=False)
