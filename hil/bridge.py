"""The controller bridge: firmware_model behind the protocol, the same object whatever
the bus (it only ever sees a python-can ``BusABC``).

Per tick: take the EncoderReport that arrived for this period, step the firmware on it,
send the HeaterCommand echoing the report's ``seq``.  State (ControllerStatus.state):
BOOT -> ARMED (announced, zero duties) -> RUNNING (first valid report) -> FAULT.

Watchdog: no fresh, valid EncoderReport for ``runner.watchdog_s`` -> FAULT
(ENCODER_TIMEOUT), latched: heaters are commanded off from then on.  A stale report is
never fed to the firmware: a tick without a new report sends nothing new (the rig's
own command timeout backs this up).  ``shutdown()`` puts a zero-duty command last on
the bus.  Like the rig node, it never reads a clock: callers pass ``now_ns``.
"""
from __future__ import annotations

import math

import numpy as np

from drivers.bus import send_frame
from drivers.errors import ProtocolError
from hil import build
from hil.config import BenchConfig

BOOT, IDLE, ARMED, RUNNING, FAULT = range(5)
F_NONE, F_ENCODER_TIMEOUT = 0, 1
SERIES = ("t_s", "theta_meas_rad", "omega_meas_rad_s", "theta_d_rad", "duty_pos", "duty_neg",
          "z", "u", "w_W")
SEND_TIMEOUT_S = 0.005


class ControllerNode:
    def __init__(self, cfg: BenchConfig, protocol, bus, series_capacity: int = 600_000,
                 trace=None):
        self.cfg, self.bus, self.trace = cfg, bus, trace
        self.bench = build.bench(cfg)
        self.fw = build.controller(self.bench)
        self.ref = build.reference(cfg)
        self.period_ns = int(round(1e9 / cfg.controller.rate_Hz))
        self.watchdog_ns = int(cfg.runner.watchdog_s * 1e9)
        self.tx_cmd = protocol.sender("HeaterCommand")
        self.tx_status = protocol.sender("ControllerStatus")
        self.id_cmd = protocol.codec("HeaterCommand").frame_id
        self.id_status = protocol.codec("ControllerStatus").frame_id
        self.rx = protocol.dispatcher(("EncoderReport", "RigStatus"),
                                      counter_tolerance=cfg.runner.counter_tolerance)
        er = protocol.codec("EncoderReport").signals
        self.i_seq, self.i_angle, self.i_rate = (er.index(n) for n in ("seq", "angle", "rate"))
        self.status_every = max(1, int(round(0.01 * cfg.controller.rate_Hz)))
        self.series = np.zeros((series_capacity, len(SERIES)))
        self.state, self.fault = BOOT, F_NONE
        self.fresh = False
        self.seq = 0
        self.angle = self.rate = 0.0
        self.last_report_ns = None
        self.start_ns = None
        self.ticks = self.steps = self.missed_reports = 0
        self.frames_sent = self.frames_received = self.frames_rejected = 0
        self.own_ids = frozenset(protocol.codec(n).frame_id for n in ('HeaterCommand', 'ControllerStatus'))
        self.own_echoes = 0
        self.rig_status = None
        self.watchdog_detect_ns = None    # last fresh report -> fault, when it tripped

    # -- bus events -------------------------------------------------------------------
    def handle(self, msg, now_ns: int) -> None:
        if msg.arbitration_id in self.own_ids:
            self.own_echoes += 1       # udp_multicast hands a sender its own frames back
            return
        self.frames_received += 1
        if self.trace is not None:
            self.trace(msg)
        try:
            r = self.rx.dispatch(msg)
        except ProtocolError:
            self.frames_rejected += 1
            return
        if r is None:
            return
        name, v = r
        if name == "EncoderReport":
            self.seq, self.angle, self.rate = v[self.i_seq], v[self.i_angle], v[self.i_rate]
            self.fresh = True
            self.last_report_ns = now_ns
        else:
            self.rig_status = v

    def _send(self, frame_id: int, data: bytes) -> None:
        send_frame(self.bus, frame_id, data, SEND_TIMEOUT_S)
        self.frames_sent += 1
        if self.trace is not None:
            self.trace.sent(frame_id, data)

    def send_status(self) -> None:
        self._send(self.id_status, self.tx_status.encode((self.state, self.fault)))

    def arm(self) -> None:
        self.state = ARMED
        self.send_status()

    # -- the controller's period ------------------------------------------------------
    def tick(self, now_ns: int) -> None:
        k = self.ticks
        self.ticks = k + 1
        if self.state in (ARMED, RUNNING) and self.last_report_ns is not None \
                and now_ns - self.last_report_ns > self.watchdog_ns:
            self.state, self.fault = FAULT, F_ENCODER_TIMEOUT
            self.watchdog_detect_ns = now_ns - self.last_report_ns
        if self.state == ARMED and self.last_report_ns is None and self.start_ns is not None \
                and now_ns - self.start_ns > self.watchdog_ns:
            self.state, self.fault = FAULT, F_ENCODER_TIMEOUT
        if self.start_ns is None:
            self.start_ns = now_ns
        if k % self.status_every == 0:
            self.send_status()
        if self.state == FAULT:
            self.fresh = False
            self._send(self.id_cmd, self.tx_cmd.encode((self.seq, 0.0, 0.0)))
            return
        if not self.fresh:
            self.missed_reports += 1
            return
        self.fresh = False
        if self.state == ARMED:
            self.state = RUNNING
            self.run_start_ns = now_ns
        fw, ref = self.fw, self.ref
        fw.step(self.angle, self.rate, ref.theta_d, ref.theta_d_dot, ref.theta_d_ddot)
        self._send(self.id_cmd, self.tx_cmd.encode((self.seq, fw.duty_pos, fw.duty_neg)))
        s = self.steps
        if s < len(self.series):
            self.series[s] = ((now_ns - self.run_start_ns) * 1e-9, self.angle, self.rate,
                              ref.theta_d, fw.duty_pos, fw.duty_neg, fw.z, fw.u, fw.w)
        self.steps = s + 1
        ref.step()

    def shutdown(self) -> None:
        """Heaters off, as the very last frame this node sends."""
        if self.state != FAULT:
            self.state = IDLE
        try:
            self.send_status()
        finally:
            self._send(self.id_cmd, self.tx_cmd.encode((self.seq, 0.0, 0.0)))

    def stats(self) -> dict:
        return {
            "controller_state": self.state, "controller_fault": self.fault,
            "controller_ticks": self.ticks, "firmware_steps": self.steps,
            "missed_reports": self.missed_reports, "frames_sent": self.frames_sent,
            "frames_received": self.frames_received, "frames_rejected": self.frames_rejected,
            "rx_counts": self.rx.counts.as_dict(), "own_echoes": self.own_echoes,
            "watchdog_tripped_after_s": None if self.watchdog_detect_ns is None
            else self.watchdog_detect_ns * 1e-9,
        }

    def series_dict(self) -> dict:
        n = min(self.steps, len(self.series))
        return {c: self.series[:n, i].copy() for i, c in enumerate(SERIES)}
