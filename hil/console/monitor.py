"""What the console sees on the bus: every frame checked and decoded with the protocol
(drivers/protocol/dbc.py), and the figures of the live view.  Pure bookkeeping: frames and
receive times in, no clock, no I/O (``hil.console.agent`` feeds it from the bus).

- the rig's reports (angle), its status (state, fault, wire temperatures, heater bits)
  and the controller's status (state, fault) as last seen, with every fault name seen
  latched since the start;
- frames per message, rejected frames (E2E, length, range) and unknown IDs;
- ``missed``: reports the controller never answered: no HeaterCommand echoing the
  report's seq seen within ``ANSWER_WITHIN`` reports of it, either side (the monitor
  reads its peers' links in turn, so a command may be read before the report it
  answers); counted from the controller's first command on (the rig reports before the
  controller's loop starts);
- no latency: the monitor timestamps a frame when it reads it, not when it arrived, and
  reads several links in turn, so its differences are not the bus's; the rig measures
  the round trip (``sma-hil rig --live``), the controller its own response;
- the emergency stop, from the moment it was sent: when the controller's status first
  said FAULT (OPERATOR_STOP, or a fault latched before: the first reason is kept), the
  duties of the first command after that, every heating command while it stays latched
  (must stay none), and when the controller left FAULT (cleared): the stop ends there, and
  the heating of a re-armed loop is not counted against it;
- the operator's ARM, DISARM and CLEAR (``asked``): taken or refused, as the statuses
  show it (``hil.console.answers``), said as events;
- plot samples every ``SAMPLE_NS``: angle, reference, both temperatures.
"""
from __future__ import annotations

import math

from drivers.errors import ProtocolError, UnknownIdError
from firmware_model.dbc_facts import (ControllerFault, ControllerState, OperatorAction, RigFault,
                                      RigState)
from hil.console.answers import Answers

# reports: beyond, an unanswered one is missed.  Half the 8-bit seq space: a monitor that
# is behind reads one peer's backlog before the other's (measured: 3 reports in a row
# under load), and within it an echo still names one report only
ANSWER_WITHIN = 128
SAMPLE_NS = 20_000_000        # plot resolution: 50 samples a second


def _name(enum, v) -> str:
    try:
        return enum(int(v)).name
    except ValueError:
        return f"code {v}"


class Stop:
    """One emergency stop, as seen on the bus."""

    def __init__(self, sent_ns: int, asked_ns: int | None = None):
        self.sent_ns = sent_ns
        self.asked_ns = asked_ns      # when the UI took the key (CLOCK_MONOTONIC, system-wide)
        self.ack_ns = None            # ControllerStatus FAULT OPERATOR_STOP first seen
        self.next_command = None      # (duty_pos, duty_neg) of the first command after it
        self.off_ns = None            # ... when it was seen
        self.heating_after = 0        # heating commands seen while it stayed latched
        self.cleared_ns = None        # the controller's first status out of FAULT after it

    @property
    def latched(self) -> bool:
        return self.ack_ns is not None and self.cleared_ns is None

    def as_dict(self) -> dict:
        ms = (lambda t: None if t is None else (t - self.sent_ns) / 1e6)
        return {"key_ms": None if self.asked_ns is None else (self.sent_ns - self.asked_ns) / 1e6,
                "ack_ms": ms(self.ack_ns), "off_ms": ms(self.off_ns),
                "next_command": self.next_command, "heating_after": self.heating_after,
                "cleared_ms": ms(self.cleared_ns)}


class BusMonitor:
    def __init__(self, protocol, counter_tolerance: int):
        self.rx = protocol.dispatcher(counter_tolerance=counter_tolerance)
        self._on = {n: getattr(self, f"_on_{n}") for n in protocol.messages}
        self.frames = {n: 0 for n in protocol.messages}
        self.rejected = {n: 0 for n in protocol.messages}
        self.unknown = 0
        self.t0_ns = None
        self.angle_deg = self.ref_deg = None
        self.ref_source = None                    # "console" or "bus" (another sender)
        self.temps_K = [None, None]
        self.heaters_on = (0, 0)
        self.duties = None                        # the last HeaterCommand's
        self.last_command_ns = None
        self.ctl = {"state": None, "fault": None}
        self.rig = {"state": None, "fault": None, "rejected_cmds": None}
        self.faults_seen: list[str] = []          # "controller OPERATOR_STOP", in order
        self.missed = self.answered = 0
        self._reports = 0
        self._waiting: dict[int, int] = {}        # seq -> report number, not answered yet
        self._early: dict[int, int] = {}          # echo -> report number, report not read yet
        self.stops: list[Stop] = []
        self.answers = Answers()                  # operator commands waiting for an answer
        self.samples: list[tuple] = []            # taken by the caller (``take_samples``)
        self._next_sample_ns = None
        self.events: list[str] = []               # taken by the caller

    # -- input --------------------------------------------------------------------------
    def frame(self, msg, now_ns: int) -> None:
        if self.t0_ns is None:
            self.t0_ns = now_ns
        try:
            r = self.rx.dispatch(msg)
        except UnknownIdError:
            self.unknown += 1
            return
        except ProtocolError:
            name = self._name_of(msg.arbitration_id)
            if name is not None:
                self.rejected[name] += 1
            return
        if r is None:
            return
        self.frames[r[0]] += 1
        self._on[r[0]](r[1], now_ns)
        self._sample(now_ns)

    def sent_reference(self, angle_rad: float, now_ns: int) -> None:
        """A Reference frame the console itself sent (the bus does not echo it back)."""
        self.ref_deg, self.ref_source = math.degrees(angle_rad), "console"

    def stopping(self, now_ns: int, asked_ns: int | None = None) -> None:
        """The console sent an emergency stop now (the key was taken at ``asked_ns``)."""
        if not self.stops or self.stops[-1].ack_ns is not None:
            self.stops.append(Stop(now_ns, asked_ns))

    def asked(self, action: int, now_ns: int) -> None:
        """The console sent ARM, DISARM or CLEAR now (the answer is the controller's status)."""
        self.events.extend(self.answers.asked(action, now_ns, self.ctl["state"]))

    def _name_of(self, frame_id: int) -> str | None:
        for n, rx in self.rx.receivers.items():
            if rx.codec.frame_id == frame_id:
                return n
        return None

    # -- the messages --------------------------------------------------------------------
    def _on_EncoderReport(self, v, now_ns):
        _crc, _ctr, seq, angle, _rate = v
        seq, k = int(seq), self._reports
        self.angle_deg = math.degrees(angle)
        if self.duties is None:
            return                                # no controller answering yet
        self._reports = k + 1
        if self._early.pop(seq, None) is not None:
            self.answered += 1                    # its command was read first
        else:
            self._waiting[seq] = k
        old = [s for s, n in self._waiting.items() if k - n >= ANSWER_WITHIN]
        for s in old:
            del self._waiting[s]
            self.missed += 1
        for s in [s for s, n in self._early.items() if k - n >= ANSWER_WITHIN]:
            del self._early[s]                    # answers a report this monitor never read

    def _on_HeaterCommand(self, v, now_ns):
        _crc, _ctr, echo, dp, dn = v
        echo = int(echo)
        if self._waiting.pop(echo, None) is not None:
            self.answered += 1
        elif echo not in self._early:             # the immediate 0/0 of a STOP repeats one
            self._early[echo] = self._reports
        self.duties, self.last_command_ns = (dp, dn), now_ns
        s = self.stops[-1] if self.stops else None
        if s is not None and s.latched:
            if s.next_command is None:
                s.next_command, s.off_ns = (dp, dn), now_ns
            elif dp > 0.0 or dn > 0.0:
                s.heating_after += 1

    def _on_RigStatus(self, v, now_ns):
        _crc, _ctr, hp, hn, state, tp_ok, tn_ok, tp, tn, fault, rejected = v
        self.heaters_on = (int(hp), int(hn))
        self.temps_K = [tp if tp_ok else None, tn if tn_ok else None]
        self._status(self.rig, "rig", _name(RigState, state), _name(RigFault, fault),
                     latched=int(state) == RigState.LATCHED_OFF)
        self.rig["rejected_cmds"] = int(rejected)
        self.events.extend(self.answers.judge(now_ns, self.ctl, self.rig))

    def _on_ControllerStatus(self, v, now_ns):
        _crc, _ctr, state, fault = v
        self._status(self.ctl, "controller", _name(ControllerState, state),
                     _name(ControllerFault, fault), latched=int(state) == ControllerState.FAULT)
        s = self.stops[-1] if self.stops else None
        if s is not None and s.ack_ns is None and int(state) == ControllerState.FAULT:
            s.ack_ns = now_ns           # latched: OPERATOR_STOP, or an earlier fault kept
        elif s is not None and s.latched and int(state) != ControllerState.FAULT:
            s.cleared_ns = now_ns       # cleared: what the loop does next is not the stop's
        self.events.extend(self.answers.judge(now_ns, self.ctl, self.rig))

    def _status(self, d, who, state, fault, latched):
        if d["state"] != state:
            self.events.append(f"{who} {state}" + (f" ({fault})" if latched else ""))
        if latched and (d["state"] != state or d["fault"] != fault):
            self.faults_seen.append(f"{who} {fault}")
        d["state"], d["fault"] = state, fault

    def _on_Reference(self, v, now_ns):
        _crc, _ctr, _mode, angle, _rate = v
        self.ref_deg, self.ref_source = math.degrees(angle), "bus"

    def _on_OperatorCommand(self, v, now_ns):
        self.events.append(f"another node sent OperatorCommand {_name(OperatorAction, v[2])}")

    # -- output ---------------------------------------------------------------------------
    def _sample(self, now_ns: int) -> None:
        if self._next_sample_ns is None:
            self._next_sample_ns = now_ns
        if now_ns < self._next_sample_ns:
            return
        self._next_sample_ns += SAMPLE_NS * (1 + (now_ns - self._next_sample_ns) // SAMPLE_NS)
        self.samples.append(((now_ns - self.t0_ns) * 1e-9, self.angle_deg, self.ref_deg,
                             self.temps_K[0], self.temps_K[1]))

    def take(self, name: str) -> list:
        """The ``samples`` or ``events`` gathered since the last call."""
        out = getattr(self, name)
        setattr(self, name, [])
        return out

    def snapshot(self) -> dict:
        return {"angle_deg": self.angle_deg, "ref_deg": self.ref_deg, "ref_source": self.ref_source,
                "temps_K": self.temps_K, "heaters_on": self.heaters_on, "duties": self.duties,
                "controller": dict(self.ctl), "rig": dict(self.rig),
                "faults_seen": self.faults_seen[-6:], "frames": sum(self.frames.values()),
                "frames_by_message": dict(self.frames), "rejected": sum(self.rejected.values()),
                "unknown": self.unknown, "missed": self.missed, "answered": self.answered,
                "stop": self.stops[-1].as_dict() if self.stops else None}
