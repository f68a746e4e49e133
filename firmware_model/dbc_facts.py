"""Generated from drivers/sma_rig.dbc by ``python -m drivers.tools.gen_facts``: do not edit
(tests/test_protocol_facts.py fails when the two disagree; what is here: drivers/tools/gen_facts.py).
"""
from enum import IntEnum


class RigState(IntEnum):
    """RigStatus.rig_state"""
    DISARMED = 0
    ARMED = 1
    LATCHED_OFF = 2


class RigFault(IntEnum):
    """RigStatus.rig_fault"""
    NONE = 0
    CMD_TIMEOUT = 1
    BOTH_DUTIES = 2
    OVERTEMP = 4
    CTRL_STATUS_TIMEOUT = 6
    CTRL_FAULT = 7


class ControllerState(IntEnum):
    """ControllerStatus.state"""
    BOOT = 0
    IDLE = 1
    ARMED = 2
    RUNNING = 3
    FAULT = 4


class ControllerFault(IntEnum):
    """ControllerStatus.fault_code"""
    NONE = 0
    ENCODER_TIMEOUT = 1
    RIG_STATUS_TIMEOUT = 2
    E2E_ERRORS = 3
    RIG_FAULT = 4
    OVERRUN = 5
    REFERENCE_TIMEOUT = 6
    OUT_OF_RANGE = 7
    OVERTEMP = 8
    INTERLOCK = 9
    INVALID_REQUEST = 10
    OPERATOR_STOP = 11


class ReferenceMode(IntEnum):
    """Reference.mode"""
    ANGLE = 0
    ANGLE_RATE = 1


class OperatorAction(IntEnum):
    """OperatorCommand.command"""
    NONE = 0
    ARM = 1
    DISARM = 2
    STOP = 3
    CLEAR = 4


RANGE = {
    "EncoderReport.seq": (0.0, 255.0, ""),
    "EncoderReport.angle": (-0.6, 0.6, "rad"),
    "EncoderReport.rate": (-600.0, 600.0, "rad/s"),
    "HeaterCommand.echo": (0.0, 255.0, ""),
    "HeaterCommand.duty_pos": (0.0, 1.0, ""),
    "HeaterCommand.duty_neg": (0.0, 1.0, ""),
    "RigStatus.heater_pos_on": (0.0, 1.0, ""),
    "RigStatus.heater_neg_on": (0.0, 1.0, ""),
    "RigStatus.rig_state": (0.0, 2.0, ""),
    "RigStatus.temp_pos_valid": (0.0, 1.0, ""),
    "RigStatus.temp_neg_valid": (0.0, 1.0, ""),
    "RigStatus.temp_pos": (0.0, 250.0, "K above ambient"),
    "RigStatus.temp_neg": (0.0, 250.0, "K above ambient"),
    "RigStatus.rig_fault": (0.0, 255.0, ""),
    "RigStatus.rejected_cmds": (0.0, 255.0, ""),
    "ControllerStatus.state": (0.0, 4.0, ""),
    "ControllerStatus.fault_code": (0.0, 255.0, ""),
    "Reference.mode": (0.0, 1.0, ""),
    "Reference.angle": (-0.6, 0.6, "rad"),
    "Reference.rate": (-50.0, 50.0, "rad/s"),
    "OperatorCommand.command": (0.0, 4.0, ""),
}
CYCLE_S = {
    "EncoderReport": 0.001,
    "HeaterCommand": 0.001,
    "RigStatus": 0.01,
    "ControllerStatus": 0.01,
    "Reference": 0.01,
}
RX_TIMEOUT_S = {
    "EncoderReport": 0.01,
    "HeaterCommand": 0.02,
    "RigStatus": 0.05,
    "ControllerStatus": 0.05,
    "Reference": 0.1,
}
