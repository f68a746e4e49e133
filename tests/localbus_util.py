"""Helpers of the sma_local tests, with a reference of the wire format of their own.

The reference here is written from the table in drivers/transports/local_wire.py's docstring, not
from its code, so the tests check the implementation against the documented format."""
from __future__ import annotations

import contextlib
import os
import select
import signal
import socket
import subprocess
import sys
import time

import can

MAGIC = 0x5A


def ref_record(fid: int, data: bytes, extended: bool = False) -> bytes:
    """A frame record as documented: magic, version 1 kind 0, flags, dlc, id, data."""
    return (bytes([MAGIC, 0x10, 0x01 if extended else 0x00, len(data)])
            + fid.to_bytes(4, "little") + bytes(data).ljust(8, b"\0"))


def ref_frame(rec: bytes) -> tuple[int, bool, bytes] | None:
    """(id, extended, data) if ``rec`` is a valid frame record by the documented rules."""
    if len(rec) != 16 or rec[0] != MAGIC or rec[1] != 0x10 or rec[2] not in (0, 1):
        return None
    dlc, fid, ext = rec[3], int.from_bytes(rec[4:8], "little"), rec[2] == 1
    if dlc > 8 or fid > (0x1FFFFFFF if ext else 0x7FF) or any(rec[8 + dlc:]):
        return None
    return fid, ext, rec[8:8 + dlc]


def ref_hello(rec: bytes) -> bool:
    return (len(rec) == 16 and rec[0] == MAGIC and rec[1] == 0x11 and rec[2] == 0
            and rec[3] == 0 and int.from_bytes(rec[4:8], "little") > 0 and not any(rec[12:]))


def msg(i: int, fid: int = 0x42) -> can.Message:
    return can.Message(arbitration_id=fid, data=i.to_bytes(4, "little"), is_extended_id=False)


def number(m: can.Message) -> int:
    return int.from_bytes(m.data, "little")


def drain(bus: can.BusABC, n: int | None = None, seconds: float = 2.0) -> list[can.Message]:
    """Up to ``n`` frames (all that come, if None) within ``seconds``."""
    got, end = [], time.monotonic() + seconds
    while (n is None or len(got) < n) and time.monotonic() < end:
        m = bus.recv(0.05 if n is not None else 0.2)
        if m is not None:
            got.append(m)
        elif n is None:
            break
    return got


def channel_dir(bus: can.BusABC) -> str:
    return bus._dir.path  # the one private attribute the tests read: where to look


def members(path: str) -> list[str]:
    return sorted(n for n in os.listdir(path) if n.endswith(".sock"))


def raw_link(path: str) -> socket.socket:
    """A plain seqpacket connection to a member file: what any same-uid program can do."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.connect(path)
    return s


_MEMBER = """
import sys, time, can
bus = can.Bus(interface="sma_local", channel=sys.argv[1])
print("ready", flush=True)
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    time.sleep(0.05)            # a member that never reads: its queues fill
bus.shutdown()
"""


def start_member(channel: str, seconds: float = 60.0) -> subprocess.Popen:
    """A member in another process that opens the channel and then only sleeps."""
    child = subprocess.Popen([sys.executable, "-c", _MEMBER, channel, str(seconds)],
                             stdout=subprocess.PIPE, text=True)
    ready, _, _ = select.select([child.stdout], [], [], 20.0)
    assert ready and child.stdout.readline().strip() == "ready", "member did not start"
    return child


@contextlib.contextmanager
def deadline(seconds: float, error: type[BaseException] = TimeoutError):
    """Fail instead of hanging: a blocking call in the block is interrupted by SIGALRM,
    raising ``error``."""
    def expired(signum, frame):
        raise error(f"still blocked after {seconds:g} s")
    old = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
