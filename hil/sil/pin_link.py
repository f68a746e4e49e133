"""The pin link's records, as ``rig_firmware/port/posix/pin_link.h`` lays them out (that
header is the reference; ``tests/test_sil_pins.py`` reads it and fails on any difference).

The port sends a request per iteration (what the pins drive, stamped with the firmware's
clock, and the rig's state for the bench) and waits for the reply (what the pins read).
Every field has one meaning and one unit; times are the firmware's µs.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

MAGIC, VERSION = 0x50, 1
SAMPLE, BYE = 1, 2                 # request kinds
READING = 1                        # reply kind
FLAG_RELAY_OPEN = 0x01             # request
FLAG_POS_VALID, FLAG_NEG_VALID, FLAG_ENCODER = 0x01, 0x02, 0x04     # reply
LATENCY_MAX = 8
COUNTERS = (
    "frames_received", "frames_rejected", "e2e_errors", "own_echoes", "unknown_id",
    "ignored", "commands_applied", "timeouts", "rejected_cmds", "stale_commands",
    "heater_on_while_not_armed", "rx_ok", "rx_lost", "rx_wrong_length", "rx_crc",
    "rx_repeated", "rx_skipped", "rx_range", "frames_sent", "send_errors", "rx_overflow",
    "iterations", "overruns", "skipped_periods", "ring_overflow", "link_tx_dropped",
    "link_rx_malformed", "link_peers", "latency_dropped", "reports_dropped")
HEAD = struct.Struct("<BBBBI")                              # magic, version, kind, flags, number
REQUEST = struct.Struct(f"<BBBBIQQQQQHHBBBB{LATENCY_MAX}II{len(COUNTERS)}I")
REPLY = struct.Struct("<BBBBIiiiI")
REQUEST_SIZE, REPLY_SIZE = REQUEST.size, REPLY.size         # 212, 24
_LAT0 = 16                                                  # index of latency_us[0]
_LATE = _LAT0 + LATENCY_MAX                                 # lateness_us
_CNT0 = _LATE + 1


@dataclass(frozen=True, slots=True)
class Request:
    kind: int
    relay_open: bool
    number: int
    t_sample_us: int
    t_set_us: int                  # when the duties and relay were set (0: not yet)
    start_us: int                  # the first applied command's arrival (0: none yet)
    last_cmd_us: int
    last_status_us: int
    duty_pos_e4: int
    duty_neg_e4: int
    state: int
    fault: int
    first_fault: int
    latency_us: tuple
    lateness_us: int               # how late the iteration before woke
    counters: tuple                # in COUNTERS' order


class BadRecord(ValueError):
    """A record that is not a request of this version (the link is then closed)."""


def parse_request(buf: bytes) -> Request:
    if len(buf) != REQUEST_SIZE:
        raise BadRecord(f"a pin-link request of {len(buf)} bytes (expected {REQUEST_SIZE})")
    v = REQUEST.unpack(buf)
    if v[0] != MAGIC or v[1] != VERSION or v[2] not in (SAMPLE, BYE):
        raise BadRecord(f"not a pin-link request of version {VERSION} (magic 0x{v[0]:02x}, "
                        f"version {v[1]}, kind {v[2]})")
    n = min(v[15], LATENCY_MAX)
    return Request(v[2], bool(v[3] & FLAG_RELAY_OPEN), v[4], v[5], v[6], v[7], v[8], v[9],
                   v[10], v[11], v[12], v[13], v[14], v[_LAT0:_LAT0 + n], v[_LATE], v[_CNT0:])


def reply(number: int, counts: int, temp_pos_mK: int, temp_neg_mK: int, pos_valid: bool,
          neg_valid: bool, encoder: bool) -> bytes:
    flags = (FLAG_POS_VALID if pos_valid else 0) | (FLAG_NEG_VALID if neg_valid else 0) \
        | (FLAG_ENCODER if encoder else 0)
    return REPLY.pack(MAGIC, VERSION, READING, flags, number & 0xFFFFFFFF, counts,
                      temp_pos_mK, temp_neg_mK, 0)


def counters(req: Request) -> dict:
    return dict(zip(COUNTERS, req.counters))
