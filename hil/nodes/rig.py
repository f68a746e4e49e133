"""The virtual rig: the rig MCU's logic (``hil.nodes.rig_mcu``) in front of simulated
hardware (``hil.nodes.rig_hw``), on the bus as the physical rig's MCU is
(docs/protocol.md): every rig period an EncoderReport, every status period a RigStatus,
and the latest valid HeaterCommand applied the moment it arrives (the plant is advanced
to that instant with the previous duties, then switched), as a PWM peripheral would.

The rig measures the end-to-end latency: report sent -> the command echoing its ``seq``
received (in real time from the instant the report goes out, after the tick's plant
step and sample: ``measure`` then ``publish``).  Rejected frames are counted and never
change the duties.  Injected faults act in the hardware (sensor, heater, heat) and in
the bus wrapper (``FaultyBus``, whose time this node sets each period through its
``FaultClock``).
"""
from __future__ import annotations

import operator
from dataclasses import dataclass

from firmware_model.dbc_facts import RANGE, ControllerState, RigFault, RigState
from hil.measure.series import DEFAULT_CAPACITY, SeriesBuffer
from hil.measure.timing_stats import LatencyRecorder
from hil.nodes.base import NodeBase
from hil.nodes.rig_hw import SimulatedRig
from hil.nodes.rig_mcu import RigMcu

DISARMED, ARMED, LATCHED_OFF = RigState
(F_NONE, F_CMD_TIMEOUT, F_BOTH_DUTIES, F_OVERTEMP, F_CTRL_STATUS_TIMEOUT,
 F_CTRL_FAULT) = RigFault
SERIES = ("t_s", "theta_rad", "omega_rad_s", "temp_pos_K", "temp_neg_K", "power_pos_W",
          "power_neg_W", "h_pos", "h_neg", "force_a_N")
ANGLE_LO, ANGLE_HI, _ = RANGE["EncoderReport.angle"]
RATE_LO, RATE_HI, _ = RANGE["EncoderReport.rate"]
TEMP_LO, TEMP_HI, _ = RANGE["RigStatus.temp_pos"]


@dataclass(frozen=True)
class RigParts:
    """What the virtual rig is made of, assembled from the bench (``hil.bench.assembly``)."""
    mcu: RigMcu                   # the MCU's safety logic, with the bench's limits
    hardware: SimulatedRig        # the plant behind the heaters, the encoder, the faults
    rate_Hz: float                # rig.rate_Hz (the hardware's period is this one's)
    counter_tolerance: int        # rig.counter_tolerance
    status_period_s: float        # rig.status_period_s


class RigNode(NodeBase):
    RECEIVES = {"HeaterCommand": ("crc", "counter", "echo", "duty_pos", "duty_neg"),
                "ControllerStatus": ("crc", "counter", "state", "fault_code")}
    SENDS = ("EncoderReport", "RigStatus")

    def __init__(self, parts: RigParts, protocol, send, series_capacity: int = DEFAULT_CAPACITY,
                 fault_clock=None):
        super().__init__(protocol, send, parts.counter_tolerance)
        self.mcu, self.hw = parts.mcu, parts.hardware
        self.period_ns = self.hw.period_ns
        self.fault_clock = fault_clock
        self.status_every = max(1, int(round(parts.status_period_s * parts.rate_Hz)))
        self.sent_at_ns = [0] * 256       # Python ints: the latency recorder takes ints
        self.latency = LatencyRecorder()
        self.series = SeriesBuffer(SERIES, series_capacity)
        self.seq = 0
        self.ticks = 0
        self._report, self._sample_ns = None, 0     # the last measure(): report, time
        self._heater_id = protocol.codec("HeaterCommand").frame_id

    def t_s(self, now_ns: int) -> float:
        """Scenario time (the first applied command is 0); -1 before it started."""
        return self.hw.t_s(now_ns)

    def _advance(self, now_ns: int) -> None:
        m = self.mcu
        self.hw.advance_to(now_ns, m.duty_pos, m.duty_neg, m.relay_open)

    # -- bus events -------------------------------------------------------------------
    def on_HeaterCommand(self, v, now_ns: int) -> None:
        _crc, _counter, echo, dp, dn = v
        sent = self.sent_at_ns[echo]
        if sent:
            self.latency.record(now_ns - sent)
            self.sent_at_ns[echo] = 0      # count each report's answer once
        if self.mcu.state != ARMED:
            return
        self._advance(now_ns)              # the old duties held until this instant
        if self.mcu.command(now_ns, dp, dn, now_ns - sent if sent else None):
            self.hw.start(now_ns)          # scenario time zero: the first applied command

    def on_ControllerStatus(self, v, now_ns: int) -> None:
        _crc, _counter, cstate, _fault = v
        if self.mcu.state == ARMED and cstate in (ControllerState.FAULT, ControllerState.IDLE):
            self._advance(now_ns)          # the duties are about to drop to 0: now
        self.mcu.controller_status(now_ns, cstate)

    def on_rejected(self, msg, err) -> None:
        if msg.arbitration_id == self._heater_id and not msg.is_extended_id:
            self.mcu.rejected_command()

    # -- the rig's period -------------------------------------------------------------
    def tick(self, now_ns: int) -> None:
        self.measure(now_ns)
        self.publish(now_ns)

    def measure(self, now_ns: int, drained_ns: int | None = None) -> None:
        """Advance the plant to now, apply the rig's safety, take the encoder's sample and
        encode its report (``publish`` sends it).  ``drained_ns``: the instant by which
        every frame that had arrived was handled (the loop's drain began); the command and
        status timeouts are judged there, so a stall of this process after the drain is
        not read as the controller's silence."""
        self._advance(now_ns)
        st = self.hw.state
        if self.fault_clock is not None:
            self.fault_clock.set(now_ns, self.hw.t_s(now_ns))
        self.mcu.check(now_ns, st[2], st[3], drained_ns)
        angle, rate, report = self.hw.sample(now_ns)
        self._sample_ns, self._report = now_ns, None
        if report:
            self.seq = (self.seq + 1) & 0xFF
            self._report = self.encode("EncoderReport", (
                self.seq, min(max(angle, ANGLE_LO), ANGLE_HI), min(max(rate, RATE_LO), RATE_HI)))

    def publish(self, sent_ns: int) -> None:
        """Send the report, timed from ``sent_ns`` (a real-time loop passes the instant
        it goes out, after ``measure``: the latency is the report's round trip, as a raw
        echo's is), the status every status period, the series row."""
        k = self.ticks
        if self._report is not None:
            self.sent_at_ns[self.seq] = sent_ns
            self.transmit(*self._report)
        if k % self.status_every == 0:
            self._send_status()
        self.series.append(self.hw.series_row(self._sample_ns))
        self.ticks = k + 1

    def _send_status(self) -> None:
        st, m, hw = self.hw.state, self.mcu, self.hw
        ok_pos, ok_neg = st[2] == st[2], st[3] == st[3]     # NaN: that thermistor is unreadable
        self.send("RigStatus", (      # heater bits read back the outputs themselves
            int(hw.p_pos > 0), int(hw.p_neg > 0), m.state, int(ok_pos), int(ok_neg),
            min(max(st[2], TEMP_LO), TEMP_HI) if ok_pos else 0.0,
            min(max(st[3], TEMP_LO), TEMP_HI) if ok_neg else 0.0, m.fault,
            min(m.rejected_cmds, 255)))

    def shutdown(self) -> None:
        """The rig sends nothing last: its heaters are its own (off unless armed)."""

    def stats(self) -> dict:
        m = self.mcu
        return {
            "rig_ticks": self.ticks, "rig_state": RigState(m.state).name,
            "rig_fault": RigFault(m.fault).name, "rig_first_fault": RigFault(m.first_fault).name,
            **self.frame_counts(), "commands_applied": m.commands_applied,
            "command_timeouts": m.timeouts, "rejected_commands": m.rejected_cmds,
            "timeout_heaters_off_after_s": None if m.timeout_detect_ns is None
            else m.timeout_detect_ns * 1e-9,
            "heater_on_while_not_armed": m.heater_on_while_not_armed,
            "stale_commands_refused": m.stale_commands, "relay_open": m.relay_open,
            "latency_us": self.latency.summary(), "series_stride": self.series.stride,
        }

    def series_dict(self) -> dict:
        return self.series.as_dict()


# the MCU's figures, read through the node (by the loops, the fault matrix, the tests):
# node attribute -> RigMcu attribute
MCU_FIGURES = {name: name for name in (
    "state", "fault", "first_fault", "relay_open", "duty_pos", "duty_neg", "last_status_ns",
    "last_cmd_ns", "stale_commands", "commands_applied", "rejected_cmds")}
MCU_FIGURES["heater_on_after_timeout"] = "heater_on_while_not_armed"
for _node_name, _mcu_name in MCU_FIGURES.items():
    setattr(RigNode, _node_name, property(operator.attrgetter(f"mcu.{_mcu_name}")))
