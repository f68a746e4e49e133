"""The rig microcontroller's own safety logic, pure like the firmware's supervisor: no bus,
no plant, no clock (callers pass ``now_ns``).  ``hil.nodes.rig`` puts it on the bus in
front of the simulated hardware; a physical rig's MCU implements the same rules
(docs/protocol.md, docs/safety.md):

- DISARMED at start: heaters off until a valid ControllerStatus says ARMED;
- no valid HeaterCommand for ``command_timeout_ns`` -> LATCHED_OFF (CMD_TIMEOUT);
- a command with both duties non-zero -> LATCHED_OFF (BOTH_DUTIES);
- a wire at ``temp_limit_K``, or a wire whose temperature cannot be read (NaN: its
  thermistor open or shorted; the rig cannot protect what it cannot measure) ->
  LATCHED_OFF (OVERTEMP) and the main relay opens: no power reaches either wire, even
  through a heater stuck on; it stays open;
- no valid ControllerStatus for ``ctrl_status_timeout_ns``, or one saying FAULT ->
  LATCHED_OFF (CTRL_STATUS_TIMEOUT / CTRL_FAULT);
- a ControllerStatus saying IDLE while armed is the controller's orderly disarm (its
  shutdown, an operator's "disarm"): heaters off, DISARMED, nothing latched;
- a heating command answering a report older than ``max_command_age_ns`` (or a report it
  never sent) is refused; a zero-duty command is always applied.
Re-arming (DISARMED or LATCHED_OFF -> ARMED) only on a valid ControllerStatus ARMED, and
never with the relay open.  The first fault latched is kept for the run's verdict.
"""
from __future__ import annotations

from dataclasses import dataclass

from firmware_model.dbc_facts import ControllerState, RigFault, RigState

DISARMED, ARMED, LATCHED_OFF = RigState
F_NONE = RigFault.NONE


@dataclass(frozen=True)
class RigLimits:
    command_timeout_ns: int
    ctrl_status_timeout_ns: int
    max_command_age_ns: int
    temp_limit_K: float


class RigMcu:
    def __init__(self, limits: RigLimits):
        self.lim = limits
        self.state, self.fault, self.first_fault = DISARMED, F_NONE, F_NONE
        self.relay_open = False
        self.duty_pos = self.duty_neg = 0.0
        self.last_cmd_ns = 0
        self.last_status_ns = None
        self.commands_applied = self.timeouts = self.rejected_cmds = self.stale_commands = 0
        self.timeout_detect_ns = None      # last valid command -> heaters off, when it tripped
        self.heater_on_while_not_armed = 0

    def _off(self, fault: int) -> None:
        self.duty_pos = self.duty_neg = 0.0
        if self.first_fault == F_NONE:
            self.first_fault = fault
        if self.state != LATCHED_OFF or self.fault == F_NONE:
            self.fault = fault
        self.state = LATCHED_OFF
        if fault == RigFault.OVERTEMP:
            self.relay_open = True

    def command(self, now_ns: int, duty_pos: float, duty_neg: float, report_age_ns) -> bool:
        """A valid HeaterCommand; ``report_age_ns`` of the report it answers (None: not one
        this rig sent).  True when the duties were applied."""
        if self.state != ARMED:
            return False
        if duty_pos > 0.0 and duty_neg > 0.0:
            self.rejected_cmds += 1
            self._off(RigFault.BOTH_DUTIES)
            return False
        heating = duty_pos > 0.0 or duty_neg > 0.0
        if heating and (report_age_ns is None or report_age_ns > self.lim.max_command_age_ns):
            self.stale_commands += 1          # heating on an old (or unknown) report: refused;
            return False                      # "heaters off" is always taken
        self.duty_pos, self.duty_neg = duty_pos, duty_neg
        self.last_cmd_ns = now_ns
        self.commands_applied += 1
        return True

    def rejected_command(self) -> None:
        """A HeaterCommand that failed its E2E checks: counted, never applied."""
        self.rejected_cmds += 1

    def controller_status(self, now_ns: int, cstate: int) -> None:
        self.last_status_ns = now_ns
        if self.state in (DISARMED, LATCHED_OFF) and cstate == ControllerState.ARMED \
                and not self.relay_open:
            self.state, self.fault = ARMED, F_NONE
            self.last_cmd_ns = now_ns
        elif self.state == ARMED and cstate == ControllerState.FAULT:
            self._off(RigFault.CTRL_FAULT)
        elif self.state == ARMED and cstate == ControllerState.IDLE:
            self.state = DISARMED
            self.duty_pos = self.duty_neg = 0.0

    def check(self, now_ns: int, temp_pos_K: float, temp_neg_K: float,
              judged_ns: int | None = None) -> None:
        """The periodic checks: command and status timeouts, the temperature limit.
        ``judged_ns``: where the timeouts are judged, when every frame that had arrived by
        then was handled (the virtual rig's drain began; default ``now_ns``); the heaters go
        off at ``now_ns``, and that is what ``timeout_detect_ns`` reports."""
        at = now_ns if judged_ns is None else judged_ns
        if self.state == ARMED and at - self.last_cmd_ns > self.lim.command_timeout_ns:
            self.timeouts += 1
            self.timeout_detect_ns = now_ns - self.last_cmd_ns
            self._off(RigFault.CMD_TIMEOUT)
        if self.state == ARMED and self.last_status_ns is not None \
                and at - self.last_status_ns > self.lim.ctrl_status_timeout_ns:
            self._off(RigFault.CTRL_STATUS_TIMEOUT)
        # "not below" rather than ">=": an unreadable wire (NaN) latches too
        if not (temp_pos_K < self.lim.temp_limit_K and temp_neg_K < self.lim.temp_limit_K):
            self._off(RigFault.OVERTEMP)
        if self.state != ARMED and (self.duty_pos or self.duty_neg):
            self.heater_on_while_not_armed += 1      # must stay 0: checked by tests
            self.duty_pos = self.duty_neg = 0.0
