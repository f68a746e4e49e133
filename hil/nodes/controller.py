"""The controller bridge: the firmware (``firmware_model.firmware.Firmware``: law,
reference, supervisor) behind the protocol, the same object whatever the bus (it only
ever sees a python-can ``BusABC``).

Per tick: age the encoder sample (ticks since its report arrived), update the firmware
(the law on a fresh sample, the supervisor always), send the HeaterCommand echoing the
report's ``seq``, and ControllerStatus (state, fault) every status period.

Start-up handshake: BOOT -> IDLE -> ARMED; ControllerStatus ARMED is repeated every tick
until the rig's RigStatus says ARMED, each report answered with 0/0 so the rig's command
timeout is fed; only then does the firmware see samples (and go RUNNING on the first
fresh one).  While running, a rig that is no longer ARMED, or no RigStatus for
``safety.rig_status_timeout_s``, trips RIG_FAULT / RIG_STATUS_TIMEOUT.  Faults latch
with their reason (docs/safety.md says how they clear).  ``shutdown()`` puts a zero-duty
command last on the bus.

From other nodes (docs/protocol.md): OperatorCommand frames (ARM, DISARM, STOP, CLEAR) in
every mode; DISARM and STOP send ControllerStatus and a 0/0 command at once, not at the
next tick.  Reference frames only with ``reference.source = "bus"``: they feed the
firmware's ``BusReference``, which this node ticks every tick (running or not) and whose
staleness under ``on_stale = "latch"`` it trips as REFERENCE_TIMEOUT.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.tools.gen_frames import fingerprint
from firmware_model import dbc_frames, frames, supervisor as sv
from firmware_model.jit import entry_point
from firmware_model.dbc_facts import (CYCLE_S, ControllerFault, ControllerState,
                                      OperatorAction, RigState)
from firmware_model.firmware import Firmware
from hil.measure.series import DEFAULT_CAPACITY, SeriesBuffer
from hil.nodes.base import NodeBase

SERIES = ("t_s", "theta_meas_rad", "omega_meas_rad_s", "theta_d_rad", "duty_pos", "duty_neg",
          "state")
AGE_NEVER = 1 << 30
# plain ints: a comparison with an IntEnum member costs its attribute lookup each tick
_RIG_ARMED, _ARMED, _RUNNING, _FAULT = (int(RigState.ARMED), int(sv.ARMED), int(sv.RUNNING),
                                        int(sv.FAULT))
_STATE, _REPORT_ID, _COMMAND_ID = sv.STATE, dbc_frames.EncoderReport_ID, dbc_frames.HeaterCommand_ID


@dataclass(frozen=True)
class ControllerParts:
    """What the bridge is made of, assembled from the bench (``hil.bench.assembly``)."""
    firmware: Firmware            # booted (IDLE); its reference a BusReference with a bus one
    rate_Hz: float                # controller.rate_Hz
    counter_tolerance: int        # runner.counter_tolerance: lost frames tolerated (E2E)
    rig_status_timeout_s: float   # safety.rig_status_timeout_s
    reference_from_bus: bool      # reference.source = "bus": Reference frames feed it
    law: str                      # controller.law, for the figures


class ControllerNode(NodeBase):
    RECEIVES = {"EncoderReport": ("crc", "counter", "seq", "angle", "rate"),
                "RigStatus": ("crc", "counter", "heater_pos_on", "heater_neg_on", "rig_state",
                              "temp_pos_valid", "temp_neg_valid", "temp_pos", "temp_neg",
                              "rig_fault", "rejected_cmds")}
    RECEIVES_ALWAYS = {"OperatorCommand": ("crc", "counter", "command")}
    RECEIVES_BUS_REFERENCE = {"Reference": ("crc", "counter", "mode", "angle", "rate")}
    SENDS = ("HeaterCommand", "ControllerStatus")

    def __init__(self, parts: ControllerParts, protocol, send, series_capacity: int = DEFAULT_CAPACITY,
                 trace=None, compiled_frames: bool = True):
        # what this node takes besides the rig's frames: a scenario-driven bridge does not
        # even check Reference frames (another bench's outer loop is none of its business)
        self.RECEIVES = {**self.RECEIVES, **self.RECEIVES_ALWAYS,
                         **(self.RECEIVES_BUS_REFERENCE if parts.reference_from_bus else {})}
        super().__init__(protocol, send, parts.counter_tolerance, trace)
        self.law = parts.law
        self.fw = parts.firmware
        self._sup_i = self.fw.supervisor.i     # the supervisor's integers (its state)
        rate = parts.rate_Hz
        self.period_ns = int(round(1e9 / rate))
        self.rig_timeout_ticks = max(1, int(round(parts.rig_status_timeout_s * rate)))
        self.status_every = max(1, int(round(CYCLE_S["ControllerStatus"] * rate)))
        self.series = SeriesBuffer(SERIES + self.fw.telemetry_columns(), series_capacity)
        self.fresh = False
        self._rx = frames.rx_array()           # the last accepted report: seq, angle, rate
        self.report_tick = -AGE_NEVER
        self.last_report_ns = None
        self.rig_state = None
        self.rig_status_tick = None
        self.temp_meas = [math.nan, math.nan]
        self.run_start_ns = None
        self.ticks = self.steps = self.missed_reports = 0
        self.missed_in_a_row = self.max_missed_in_a_row = 0
        self.watchdog_detect_ns = None
        self._handshake = False
        self.bus_ref = self.fw.reference if parts.reference_from_bus else None
        self.reference_rx_tick = -AGE_NEVER     # the last valid Reference frame (refused or not)
        self.operator = {a.name: 0 for a in OperatorAction}    # commands taken, by name
        self.operator_refused = 0                               # ... that changed nothing
        self._fast = None
        if compiled_frames:
            self._use_compiled_frames(protocol)

    def _use_compiled_frames(self, protocol) -> None:
        """The report checked and decoded, the firmware stepped and the command encoded in
        compiled code (``firmware_model.frames``): with the paper's law compiled, the DBC
        the frames were generated from, and no subclass taking reports its own way.  Both
        calls run once here, on copies, so their machine code is loaded now and not on the
        first report."""
        if self.fw.compiled_tick is not frames.TICK \
                or fingerprint(protocol) != dbc_frames.FINGERPRINT \
                or type(self).on_EncoderReport is not ControllerNode.on_EncoderReport:
            return
        self._tx_buf = np.zeros(dbc_frames.HeaterCommand_LEN, dtype=np.uint8)
        # called without numba's dispatch (firmware_model.jit.entry_point): on the types
        # given here, so every call passes these very arrays, and a report's payload
        # only when it is a bytearray (python-can's Message makes it one)
        self._report_in = entry_point(frames.report_in, bytearray(dbc_frames.EncoderReport_LEN),
                                      -1, self._rx.copy())
        self._command_out = entry_point(frames.command_out,
                                        *(a.copy() for a in self.fw.arrays()), self._rx.copy(),
                                        self._tx_buf.copy(), 0, False, 0, 0, math.nan, math.nan)
        self._fast = (self.rx.receivers["EncoderReport"], self.senders["HeaterCommand"],
                      self.fw.arrays())

    seq = property(lambda self: int(self._rx[frames.RX_SEQ]))
    angle = property(lambda self: float(self._rx[frames.RX_ANGLE]))
    rate = property(lambda self: float(self._rx[frames.RX_RATE]))
    state = property(lambda self: self.fw.state)
    fault = property(lambda self: self.fw.fault)
    first_fault = property(lambda self: self.fw.first_fault)

    # -- bus events -------------------------------------------------------------------
    def handle(self, msg, now_ns: int) -> None:
        """A report exactly right takes the compiled path; every other frame, and a report
        it did not accept, the checked one (``NodeBase.handle``), which says why."""
        fast = self._fast
        if fast is not None and msg.arbitration_id == _REPORT_ID \
                and not msg.is_extended_id:
            rcv, data = fast[0], msg.data
            last = rcv.last_counter
            counter = (self._report_in if type(data) is bytearray else frames.report_in)(
                data, -1 if last is None else last, self._rx)
            if counter >= 0:
                rcv.last_counter = counter
                rcv.counts.ok += 1
                self.frames_received += 1
                if self.trace is not None:
                    self.trace(msg)
                self.fresh = True
                self.report_tick = self.ticks
                self.last_report_ns = now_ns
                return
        NodeBase.handle(self, msg, now_ns)

    def on_EncoderReport(self, v, now_ns: int) -> None:
        rx = self._rx
        _crc, _counter, rx[frames.RX_SEQ], rx[frames.RX_ANGLE], rx[frames.RX_RATE] = v
        self.fresh = True
        self.report_tick = self.ticks
        self.last_report_ns = now_ns

    def on_RigStatus(self, v, now_ns: int) -> None:
        _crc, _ctr, _hp, _hn, self.rig_state, tp_ok, tn_ok, tp, tn, _fault, _rej = v
        self.rig_status_tick = self.ticks
        self.temp_meas[0] = tp if tp_ok else math.nan
        self.temp_meas[1] = tn if tn_ok else math.nan

    def on_Reference(self, v, now_ns: int) -> None:
        _crc, _ctr, mode, angle, rate = v
        self.reference_rx_tick = self.ticks
        self.bus_ref.frame(mode, angle, rate)

    def on_OperatorCommand(self, v, now_ns: int) -> None:
        # an event message from any tool, minutes apart: its counter says nothing, and every
        # command is idempotent, so the next frame is taken as a first one
        self.rx.receivers["OperatorCommand"].reset()
        self.operator_command(v[2])

    def operator_command(self, command: int) -> bool:
        """ARM, DISARM, STOP or CLEAR (docs/protocol.md); False when it changed nothing."""
        fw, act = self.fw, OperatorAction(command)
        if act == OperatorAction.ARM:
            ok = self.arm()
        elif act == OperatorAction.DISARM:
            ok = fw.state in (sv.ARMED, sv.RUNNING)
            fw.disarm()
            self._off_now()
        elif act == OperatorAction.STOP:
            ok = fw.state != sv.FAULT or fw.fault != sv.F_OPERATOR_STOP
            fw.trip(ControllerFault.OPERATOR_STOP)
            self._off_now()
        elif act == OperatorAction.CLEAR:
            ok = fw.clear_fault()
            self.send_status()
        else:
            ok = False                                  # NONE
        self.operator[act.name] += 1
        self.operator_refused += not ok
        return ok

    def _off_now(self) -> None:
        """Status, then heaters off: now, not at the next tick (the last frame is 0/0)."""
        try:
            self.send_status()
        finally:
            self.send("HeaterCommand", (self.seq, 0.0, 0.0))

    def send_status(self) -> None:
        self.send("ControllerStatus", (self.fw.state, self.fw.fault))

    def arm(self) -> bool:
        ok = self.fw.arm()
        if ok:
            self.send_status()
        return ok

    def clear_fault(self) -> bool:
        """The documented rule (docs/safety.md): only when every cause is gone; then IDLE."""
        return self.fw.clear_fault()

    def trip(self, code: int) -> None:
        """Latch a fault the loop detected (OVERRUN)."""
        self.fw.trip(code)

    # -- the controller's period ------------------------------------------------------
    def tick(self, now_ns: int) -> None:
        self.command(now_ns)
        self.finish(now_ns)

    def command(self, now_ns: int) -> None:
        """The part of the tick a report waits for, ending with the HeaterCommand sent:
        the loop times the bridge's own cost to here.  ``finish`` does the rest.  Written
        for few Python operations: on a shared machine each one costs a microsecond or
        more on a tick's first run after a millisecond of other processes' work (the
        state as a plain int, compared with plain ints: numpy converts an IntEnum on each
        comparison, microseconds)."""
        k = self.ticks
        if self.bus_ref is not None:           # may trip REFERENCE_TIMEOUT: before the state
            self._tick_reference()
        st = self._sup_i.item(_STATE)
        fresh, self.fresh = self.fresh, False
        rig_armed = self.rig_state == _RIG_ARMED
        self._handshake = st == _ARMED and not rig_armed
        if self._handshake:
            self.send_status()                 # until the rig says it is armed; answer each
            if fresh:                          # report with 0/0 so its command timeout is fed
                self.send("HeaterCommand", (self.seq, 0.0, 0.0))
            return
        if fresh:
            self.missed_in_a_row = 0
        else:
            self.missed_reports += 1
            self.missed_in_a_row += 1
            if self.missed_in_a_row > self.max_missed_in_a_row:
                self.max_missed_in_a_row = self.missed_in_a_row
        fw = self.fw
        if st == _RUNNING:
            if not rig_armed:
                fw.trip(ControllerFault.RIG_FAULT)
            elif self.rig_status_tick is not None and k - self.rig_status_tick > self.rig_timeout_ticks:
                fw.trip(ControllerFault.RIG_STATUS_TIMEOUT)
            st = self._sup_i.item(_STATE)
        fast = self._fast
        if fast is not None:
            snd = fast[1]
            after = self._command_out(*fast[2], self._rx, self._tx_buf, snd.counter, fresh,
                                      k - self.report_tick, self.e2e_errors, *self.temp_meas)
            if after >= 0:
                snd.counter = (snd.counter + 1) & 0xF
                self.transmit(_COMMAND_ID, self._tx_buf.tobytes())
            else:                               # the checked encode says what it refused
                after = fw.state
                self.send("HeaterCommand", (self.seq, fw.duty_pos, fw.duty_neg))
        else:   # the decoded values are floats, the counters ints already: step, not update
            after, duty_pos, duty_neg = fw.step(fresh, k - self.report_tick, self.e2e_errors,
                                                self.angle, self.rate, *self.temp_meas)
            self.send("HeaterCommand", (self.seq, duty_pos, duty_neg))
        if after == _FAULT and st != _FAULT and fw.fault == sv.F_ENCODER_TIMEOUT \
                and self.last_report_ns is not None:
            self.watchdog_detect_ns = now_ns - self.last_report_ns

    def finish(self, now_ns: int) -> None:
        """The rest of the tick: ControllerStatus every status period, the series row."""
        k, fw = self.ticks, self.fw
        self.ticks = k + 1
        if self._handshake:
            return
        if k % self.status_every == 0:
            self.send_status()
        if fw.ran:
            if self.run_start_ns is None:
                self.run_start_ns = now_ns
            rx = self._rx                      # item(): a float, not a numpy scalar
            self.series.append(((now_ns - self.run_start_ns) * 1e-9, rx.item(frames.RX_ANGLE),
                                rx.item(frames.RX_RATE), fw.theta_d, fw.duty_pos, fw.duty_neg,
                                fw.state)
                               + fw.telemetry_values())
            self.steps += 1

    def _tick_reference(self) -> None:
        ref = self.bus_ref
        ref.tick()
        if self.ticks - self.reference_rx_tick == ref.timeout_ticks + 1:
            self.rx.receivers["Reference"].reset()     # a receive timeout: the next
                                                       # sender's first frame is a first
        if ref.timed_out and self.fw.state in (sv.ARMED, sv.RUNNING):
            self.fw.trip(ControllerFault.REFERENCE_TIMEOUT)

    def shutdown(self) -> None:
        """Heaters off, as the very last frame this node sends."""
        self.fw.disarm()
        self._off_now()

    def stats(self) -> dict:
        s = self.fw.supervisor
        return {
            "controller_state": ControllerState(self.fw.state).name,
            "controller_fault": ControllerFault(self.fw.fault).name,
            "controller_first_fault": ControllerFault(self.fw.first_fault).name,
            "law": self.law,
            "controller_ticks": self.ticks, "firmware_steps": self.steps,
            "missed_reports": self.missed_reports,
            "max_missed_reports_in_a_row": self.max_missed_in_a_row,
            **self.frame_counts(),
            "watchdog_tripped_after_s": None if self.watchdog_detect_ns is None
            else self.watchdog_detect_ns * 1e-9,
            "observer_temps_K": [s.temp_pos_K, s.temp_neg_K],
            "operator_commands": dict(self.operator), "operator_refused": self.operator_refused,
            **({} if self.bus_ref is None else {"reference_frames": self.bus_ref.frames,
                                                "reference_refused": self.bus_ref.refused,
                                                "reference_timeouts": self.bus_ref.timeouts}),
        }

    def series_dict(self) -> dict:
        return self.series.as_dict()
