"""The firmware's two frames in compiled form: the EncoderReport it answers, checked (E2E
profile 2: CRC-8H2F, alive counter, ranges) and decoded, and the HeaterCommand it sends,
stepped and encoded with counter and CRC in the same call, as an MCU's receive interrupt
would do it.

Why: in the bridge, the Python protocol path (check, decode, encode, two CRCs over 7
bytes each) cost more than the compiled tick itself on a cold cache (docs/realtime.md,
"The bridge's own cost").  The codec is generated from the DBC (``dbc_frames``, by
``drivers/tools/gen_frames.py``); the E2E rules are ``drivers.protocol.e2e``'s, and tests/test_frames.py
holds both forms (compiled, and this source run as Python) against it and against cantools.

``report_in`` only *accepts*: a frame that is exactly right (length, CRC, the counter one
past ``last`` or the first, every value in range) is decoded into ``rx`` and its counter
returned; anything else returns -1 and changes nothing, and the caller hands the frame to
the checked Python path, which says what is wrong and counts it.  Frames lost within the
tolerance are the Python path's too (a rare case, and its counting is the receiver's).
"""
from __future__ import annotations

import numpy as np

from firmware_model import dbc_frames as db
from firmware_model.sliding_mode import firmware_tick
from firmware_model.jit import njit


def _crc8_table(poly: int) -> np.ndarray:
    """drivers.protocol.e2e's table once more: the firmware imports nothing of the drivers (an MCU
    has neither cantools nor python-can); tests/test_frames.py checks the two CRCs agree."""
    table = np.zeros(256, dtype=np.int64)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[byte] = crc
    return table


# the compiled tick ``command_out`` runs: a firmware whose law declares this one
# (``Firmware.compiled_tick``) can take this path
TICK = firmware_tick

CRC8H2F = _crc8_table(0x2F)         # AUTOSAR Crc_CalculateCRC8H2F's polynomial

# the received report the compiled command step reads: echo, angle, rate
RX_SEQ, RX_ANGLE, RX_RATE, RX_SIZE = range(4)
_SCRATCH = db.EncoderReport_SIGNALS  # a decode's values land here before they are accepted


def rx_array() -> np.ndarray:
    """``rx``: the report's values (RX_*), then room for one decode."""
    return np.zeros(RX_SIZE + _SCRATCH, dtype=np.float64)


@njit
def p02_crc(buf, n, data_id):
    """CRC-8H2F (init 0xFF, xor-out 0xFF) over ``buf[1:n]`` and the DataID byte."""
    crc = 0xFF
    for k in range(1, n):
        crc = CRC8H2F[crc ^ buf[k]]
    return CRC8H2F[crc ^ data_id] ^ 0xFF


@njit
def report_in(data, last, rx):
    """An EncoderReport exactly right (``last``: the previous counter, -1 for none) into
    ``rx``; its counter, or -1 for the checked path."""
    if len(data) != db.EncoderReport_LEN:
        return -1
    if p02_crc(data, db.EncoderReport_LEN, db.EncoderReport_DATA_ID) != data[0]:
        return -1
    counter = data[1] & 0xF
    if last >= 0 and counter != ((last + 1) & 0xF):
        return -1
    v = rx[RX_SIZE:]
    if db.decode_EncoderReport(data, v) >= 0:
        return -1
    rx[RX_SEQ] = v[db.EncoderReport_seq]
    rx[RX_ANGLE] = v[db.EncoderReport_angle]
    rx[RX_RATE] = v[db.EncoderReport_rate]
    return counter


@njit
def command_out(s, r, f, i, w, rx, tx, counter, fresh, age, e2e, temp_pos, temp_neg):
    """The firmware's tick on the report in ``rx`` (the paper's law), and its HeaterCommand
    into ``tx`` with ``counter`` and the CRC.  Returns the state after the tick, or -1 if a
    duty could not be encoded (then ``tx`` is untouched and the caller's checked encode
    says why)."""
    st, duty_pos, duty_neg = firmware_tick(s, r, f, i, w, fresh, age, e2e, rx[RX_ANGLE],
                                           rx[RX_RATE], temp_pos, temp_neg)
    if db.encode_HeaterCommand(tx, 0.0, float(counter), rx[RX_SEQ], duty_pos, duty_neg) >= 0:
        return -1
    tx[0] = p02_crc(tx, db.HeaterCommand_LEN, db.HeaterCommand_DATA_ID)
    return st
