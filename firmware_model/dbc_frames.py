"""Generated from drivers/sma_rig.dbc by ``python -m drivers.tools.gen_frames``: do not edit
(tests/test_frames.py fails when the two disagree; what is here and why: drivers/tools/gen_frames.py).
"""
import numpy as np

from firmware_model.jit import njit

FINGERPRINT = "4b8eb68c39253a61ce3917a753ec4fce51b225c5"

EncoderReport_ID = 0x110
EncoderReport_LEN = 8
EncoderReport_DATA_ID = 0x1a
EncoderReport_SIGNALS = 5
EncoderReport_crc = 0
EncoderReport_counter = 1
EncoderReport_seq = 2
EncoderReport_angle = 3
EncoderReport_rate = 4

HeaterCommand_ID = 0x120
HeaterCommand_LEN = 8
HeaterCommand_DATA_ID = 0x2b
HeaterCommand_SIGNALS = 5
HeaterCommand_crc = 0
HeaterCommand_counter = 1
HeaterCommand_echo = 2
HeaterCommand_duty_pos = 3
HeaterCommand_duty_neg = 4

RigStatus_ID = 0x140
RigStatus_LEN = 8
RigStatus_DATA_ID = 0x3c
RigStatus_SIGNALS = 11
RigStatus_crc = 0
RigStatus_counter = 1
RigStatus_heater_pos_on = 2
RigStatus_heater_neg_on = 3
RigStatus_rig_state = 4
RigStatus_temp_pos_valid = 5
RigStatus_temp_neg_valid = 6
RigStatus_temp_pos = 7
RigStatus_temp_neg = 8
RigStatus_rig_fault = 9
RigStatus_rejected_cmds = 10

ControllerStatus_ID = 0x150
ControllerStatus_LEN = 4
ControllerStatus_DATA_ID = 0x4d
ControllerStatus_SIGNALS = 4
ControllerStatus_crc = 0
ControllerStatus_counter = 1
ControllerStatus_state = 2
ControllerStatus_fault_code = 3

Reference_ID = 0x160
Reference_LEN = 8
Reference_DATA_ID = 0x5e
Reference_SIGNALS = 5
Reference_crc = 0
Reference_counter = 1
Reference_mode = 2
Reference_angle = 3
Reference_rate = 4

OperatorCommand_ID = 0x170
OperatorCommand_LEN = 4
OperatorCommand_DATA_ID = 0x6f
OperatorCommand_SIGNALS = 3
OperatorCommand_crc = 0
OperatorCommand_counter = 1
OperatorCommand_command = 2


@njit
def decode_EncoderReport(data, out):
    p0 = (np.int64(data[0]))
    p1 = ((np.int64(data[1])) & 0xf)
    p2 = (np.int64(data[2]))
    p3 = ((((np.int64(data[3]) | np.int64(data[4]) << 8 | np.int64(data[5]) << 16) ^ 0x800000) - 0x800000) * 1e-07)
    p4 = ((((np.int64(data[6]) | np.int64(data[7]) << 8) ^ 0x8000) - 0x8000) * 0.02)
    if not (-0.6000000000001 <= p3 <= 0.6000000000001):
        return 3
    if not (-600.00000002 <= p4 <= 600.00000002):
        return 4
    out[0] = p0
    out[1] = p1
    out[2] = p2
    out[3] = p3
    out[4] = p4
    return -1


@njit
def encode_EncoderReport(out, v0, v1, v2, v3, v4):
    if not (-1e-06 <= v0 <= 255.000001):
        return 0
    if not (-1e-06 <= v1 <= 15.000001):
        return 1
    if not (-1e-06 <= v2 <= 255.000001):
        return 2
    if not (-0.6000000000001 <= v3 <= 0.6000000000001):
        return 3
    if not (-600.00000002 <= v4 <= 600.00000002):
        return 4
    x0 = round(v0) & 0xff
    x1 = round(v1) & 0xf
    x2 = round(v2) & 0xff
    x3 = round(v3 / 1e-07) & 0xffffff
    x4 = round(v4 / 0.02) & 0xffff
    out[0] = (x0 & 0xff)
    out[1] = (x1 & 0xff)
    out[2] = (x2 & 0xff)
    out[3] = (x3 & 0xff)
    out[4] = ((x3 >> 8) & 0xff)
    out[5] = ((x3 >> 16) & 0xff)
    out[6] = (x4 & 0xff)
    out[7] = ((x4 >> 8) & 0xff)
    return -1


@njit
def decode_HeaterCommand(data, out):
    p0 = (np.int64(data[0]))
    p1 = ((np.int64(data[1])) & 0xf)
    p2 = (np.int64(data[2]))
    p3 = ((np.int64(data[3]) | np.int64(data[4]) << 8) * 0.0001)
    p4 = ((np.int64(data[5]) | np.int64(data[6]) << 8) * 0.0001)
    if not (-1e-10 <= p3 <= 1.0000000001):
        return 3
    if not (-1e-10 <= p4 <= 1.0000000001):
        return 4
    out[0] = p0
    out[1] = p1
    out[2] = p2
    out[3] = p3
    out[4] = p4
    return -1


@njit
def encode_HeaterCommand(out, v0, v1, v2, v3, v4):
    if not (-1e-06 <= v0 <= 255.000001):
        return 0
    if not (-1e-06 <= v1 <= 15.000001):
        return 1
    if not (-1e-06 <= v2 <= 255.000001):
        return 2
    if not (-1e-10 <= v3 <= 1.0000000001):
        return 3
    if not (-1e-10 <= v4 <= 1.0000000001):
        return 4
    x0 = round(v0) & 0xff
    x1 = round(v1) & 0xf
    x2 = round(v2) & 0xff
    x3 = round(v3 / 0.0001) & 0xffff
    x4 = round(v4 / 0.0001) & 0xffff
    out[0] = (x0 & 0xff)
    out[1] = (x1 & 0xff)
    out[2] = (x2 & 0xff)
    out[3] = (x3 & 0xff)
    out[4] = ((x3 >> 8) & 0xff)
    out[5] = (x4 & 0xff)
    out[6] = ((x4 >> 8) & 0xff)
    out[7] = 0
    return -1


@njit
def decode_RigStatus(data, out):
    p0 = (np.int64(data[0]))
    p1 = ((np.int64(data[1])) & 0xf)
    p2 = (((np.int64(data[1])) >> 4) & 0x1)
    p3 = (((np.int64(data[1])) >> 5) & 0x1)
    p4 = ((np.int64(data[2])) & 0x7)
    p5 = (((np.int64(data[2])) >> 3) & 0x1)
    p6 = (((np.int64(data[2])) >> 4) & 0x1)
    p7 = (((np.int64(data[3]) | np.int64(data[4]) << 8) & 0xfff) * 0.1)
    p8 = (((np.int64(data[4]) | np.int64(data[5]) << 8) >> 4) * 0.1)
    p9 = (np.int64(data[6]))
    p10 = (np.int64(data[7]))
    if not (-1e-06 <= p4 <= 2.000001):
        return 4
    if not (-1e-07 <= p7 <= 250.0000001):
        return 7
    if not (-1e-07 <= p8 <= 250.0000001):
        return 8
    out[0] = p0
    out[1] = p1
    out[2] = p2
    out[3] = p3
    out[4] = p4
    out[5] = p5
    out[6] = p6
    out[7] = p7
    out[8] = p8
    out[9] = p9
    out[10] = p10
    return -1


@njit
def encode_RigStatus(out, v0, v1, v2, v3, v4, v5, v6, v7, v8, v9, v10):
    if not (-1e-06 <= v0 <= 255.000001):
        return 0
    if not (-1e-06 <= v1 <= 15.000001):
        return 1
    if not (-1e-06 <= v2 <= 1.000001):
        return 2
    if not (-1e-06 <= v3 <= 1.000001):
        return 3
    if not (-1e-06 <= v4 <= 2.000001):
        return 4
    if not (-1e-06 <= v5 <= 1.000001):
        return 5
    if not (-1e-06 <= v6 <= 1.000001):
        return 6
    if not (-1e-07 <= v7 <= 250.0000001):
        return 7
    if not (-1e-07 <= v8 <= 250.0000001):
        return 8
    if not (-1e-06 <= v9 <= 255.000001):
        return 9
    if not (-1e-06 <= v10 <= 255.000001):
        return 10
    x0 = round(v0) & 0xff
    x1 = round(v1) & 0xf
    x2 = round(v2) & 0x1
    x3 = round(v3) & 0x1
    x4 = round(v4) & 0x7
    x5 = round(v5) & 0x1
    x6 = round(v6) & 0x1
    x7 = round(v7 / 0.1) & 0xfff
    x8 = round(v8 / 0.1) & 0xfff
    x9 = round(v9) & 0xff
    x10 = round(v10) & 0xff
    out[0] = (x0 & 0xff)
    out[1] = (x1 & 0xff) | ((x2 << 4) & 0xff) | ((x3 << 5) & 0xff)
    out[2] = (x4 & 0xff) | ((x5 << 3) & 0xff) | ((x6 << 4) & 0xff)
    out[3] = (x7 & 0xff)
    out[4] = ((x7 >> 8) & 0xff) | ((x8 << 4) & 0xff)
    out[5] = ((x8 >> 4) & 0xff)
    out[6] = (x9 & 0xff)
    out[7] = (x10 & 0xff)
    return -1


@njit
def decode_ControllerStatus(data, out):
    p0 = (np.int64(data[0]))
    p1 = ((np.int64(data[1])) & 0xf)
    p2 = ((np.int64(data[2])) & 0x7)
    p3 = (np.int64(data[3]))
    if not (-1e-06 <= p2 <= 4.000001):
        return 2
    out[0] = p0
    out[1] = p1
    out[2] = p2
    out[3] = p3
    return -1


@njit
def encode_ControllerStatus(out, v0, v1, v2, v3):
    if not (-1e-06 <= v0 <= 255.000001):
        return 0
    if not (-1e-06 <= v1 <= 15.000001):
        return 1
    if not (-1e-06 <= v2 <= 4.000001):
        return 2
    if not (-1e-06 <= v3 <= 255.000001):
        return 3
    x0 = round(v0) & 0xff
    x1 = round(v1) & 0xf
    x2 = round(v2) & 0x7
    x3 = round(v3) & 0xff
    out[0] = (x0 & 0xff)
    out[1] = (x1 & 0xff)
    out[2] = (x2 & 0xff)
    out[3] = (x3 & 0xff)
    return -1


@njit
def decode_Reference(data, out):
    p0 = (np.int64(data[0]))
    p1 = ((np.int64(data[1])) & 0xf)
    p2 = ((np.int64(data[1])) >> 4)
    p3 = ((((np.int64(data[2]) | np.int64(data[3]) << 8 | np.int64(data[4]) << 16) ^ 0x800000) - 0x800000) * 1e-07)
    p4 = ((((np.int64(data[5]) | np.int64(data[6]) << 8) ^ 0x8000) - 0x8000) * 0.002)
    if not (-1e-06 <= p2 <= 1.000001):
        return 2
    if not (-0.6000000000001 <= p3 <= 0.6000000000001):
        return 3
    if not (-50.000000002 <= p4 <= 50.000000002):
        return 4
    out[0] = p0
    out[1] = p1
    out[2] = p2
    out[3] = p3
    out[4] = p4
    return -1


@njit
def encode_Reference(out, v0, v1, v2, v3, v4):
    if not (-1e-06 <= v0 <= 255.000001):
        return 0
    if not (-1e-06 <= v1 <= 15.000001):
        return 1
    if not (-1e-06 <= v2 <= 1.000001):
        return 2
    if not (-0.6000000000001 <= v3 <= 0.6000000000001):
        return 3
    if not (-50.000000002 <= v4 <= 50.000000002):
        return 4
    x0 = round(v0) & 0xff
    x1 = round(v1) & 0xf
    x2 = round(v2) & 0xf
    x3 = round(v3 / 1e-07) & 0xffffff
    x4 = round(v4 / 0.002) & 0xffff
    out[0] = (x0 & 0xff)
    out[1] = (x1 & 0xff) | ((x2 << 4) & 0xff)
    out[2] = (x3 & 0xff)
    out[3] = ((x3 >> 8) & 0xff)
    out[4] = ((x3 >> 16) & 0xff)
    out[5] = (x4 & 0xff)
    out[6] = ((x4 >> 8) & 0xff)
    out[7] = 0
    return -1


@njit
def decode_OperatorCommand(data, out):
    p0 = (np.int64(data[0]))
    p1 = ((np.int64(data[1])) & 0xf)
    p2 = ((np.int64(data[2])) & 0xf)
    if not (-1e-06 <= p2 <= 4.000001):
        return 2
    out[0] = p0
    out[1] = p1
    out[2] = p2
    return -1


@njit
def encode_OperatorCommand(out, v0, v1, v2):
    if not (-1e-06 <= v0 <= 255.000001):
        return 0
    if not (-1e-06 <= v1 <= 15.000001):
        return 1
    if not (-1e-06 <= v2 <= 4.000001):
        return 2
    x0 = round(v0) & 0xff
    x1 = round(v1) & 0xf
    x2 = round(v2) & 0xf
    out[0] = (x0 & 0xff)
    out[1] = (x1 & 0xff)
    out[2] = (x2 & 0xff)
    out[3] = 0
    return -1
