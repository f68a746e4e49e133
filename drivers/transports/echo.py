"""Echo peer for contract tests and the round-trip benchmark, on any configured bus.

    python -m drivers.transports.echo --bus '{"interface": "udp_multicast", "channel": "239.74.163.2",
                                   "kwargs": {"port": 43113}}' --seconds 30

* A frame with an ID below ``RAW_LIMIT`` comes back unchanged but for ``ID + REPLY_OFFSET``:
  the raw python-can echo (the received ``Message`` object is re-sent as is).
* An ``EncoderReport`` is E2E-checked and answered by a ``HeaterCommand`` whose ``echo``
  is the report's ``seq``: what the controller does each cycle, minus the control law.
* Anything else is ignored: replies use other IDs than requests because a
  ``udp_multicast`` bus also hears its own frames (IP multicast loopback), and the peer
  must not echo its own echoes.

Prints ``ready`` on stdout once the bus is open, so a parent waits for that instead of
sleeping; exits after ``--seconds``.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

import can

from drivers.transports.bus import BusConfig, open_bus, recv, send_frame
from drivers.errors import ProtocolError
from drivers.protocol import load_protocol

RAW_LIMIT = 0x100
REPLY_OFFSET = 0x400
SEND_TIMEOUT = 0.01


def serve(bus: can.BusABC, seconds: float,
          stop: threading.Event | None = None) -> dict[str, int]:
    """Echo until ``seconds`` have passed or ``stop`` is set; returns what was handled."""
    proto = load_protocol()
    report, command = proto.codec("EncoderReport"), proto.codec("HeaterCommand")
    dispatcher = proto.dispatcher(accept=["EncoderReport"], counter_tolerance=14)
    sender = proto.sender("HeaterCommand")
    seq_at, report_id = report.index["seq"], report.frame_id
    stats = {"raw": 0, "codec": 0, "rejected": 0}
    end = time.monotonic() + seconds
    while time.monotonic() < end and not (stop is not None and stop.is_set()):
        msg = recv(bus, 0.02)
        if msg is None:
            continue
        fid = msg.arbitration_id
        if fid < RAW_LIMIT and not msg.is_extended_id:
            msg.arbitration_id = fid + REPLY_OFFSET
            bus.send(msg, SEND_TIMEOUT)
            stats["raw"] += 1
        elif fid == report_id:
            try:
                values = dispatcher.dispatch(msg)[1]
            except ProtocolError:
                stats["rejected"] += 1
                continue
            send_frame(bus, command.frame_id, sender.encode((values[seq_at], 0.0, 0.0)),
                       SEND_TIMEOUT)
            stats["codec"] += 1
    return stats


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drivers.transports.echo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bus", required=True, help="the [bus] table as JSON")
    parser.add_argument("--seconds", type=float, default=30.0, help="lifetime (default 30)")
    parser.add_argument("--peer", action="store_true", help=argparse.SUPPRESS)  # a benchmark's child
    args = parser.parse_args(argv)
    cfg = BusConfig.from_table(json.loads(args.bus), "--bus")
    # terminate() from a parent: leave the bus cleanly (sma_local unlinks its file)
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(0))
    if args.peer:
        # Ctrl-C or a terminal hanging up reaches the whole process group: the parent's
        # to handle, which then terminates this peer (no traceback of its own on the way)
        for sig in (signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN)
    with open_bus(cfg) as bus:
        print("ready", flush=True)
        stats = serve(bus, args.seconds)
    print(json.dumps(stats), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
