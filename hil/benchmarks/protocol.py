"""Benchmark: codec µs per frame next to cantools', and the round trip across processes.

    python -m hil.benchmarks.protocol [--seconds 3] [--json out.json]

1. Codec: for every message, encode and decode of the same random in-range frames by the
   generated codec and by cantools (``encode(strict=True)``, ``decode(decode_choices=False)``,
   i.e. the outputs the codec is bit-exact with), interleaved in ``--repeats`` passes: µs
   of the best pass, speed-up as the median of per-pass ratios.  Plus the E2E sender
   (encode + counter + CRC) and receiver (length, CRC, counter, range, decode).
2. Round trip across two processes on ``--interface`` (default ``sma_udp_loopback``:
   udp_multicast's datagrams on loopback only; ``udp_multicast`` runs the stock bus with
   ``hop_limit = 0`` so that no frame leaves the host; ``sma_local``): this process pings a
   ``drivers.transports.echo`` child at ``--rate-hz`` on an absolute time grid, alternating tick by
   tick between a raw python-can echo (a frame sent back as received) and the protocol
   path (E2E EncoderReport -> checked, answered by an E2E HeaterCommand echoing its
   seq -> checked here).  Alternation exposes both to the same machine noise.  Plain
   ``recv()`` with timeouts on both sides, no Notifier.  p50/p99 in µs; a reply later
   than ``--reply-timeout-ms`` counts as lost.
"""
from __future__ import annotations

import argparse
import json
import random
import subprocess
import sys
import time
from typing import Any

import can
import numpy as np

from drivers.transports.bus import BusConfig, open_bus, recv, send_frame
from drivers.transports.echo import REPLY_OFFSET
from hil.benchmarks.roundtrip import RAW_ID, free_udp_port, paced, ping, start_peer, stop_peer, summary_us, wait_answered
from drivers.errors import ProtocolError, TransportError
from drivers.protocol import Protocol, load_protocol



def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=3.0,
                        help="duration of the round-trip measurement (default 3)")
    parser.add_argument("--frames", type=int, default=256,
                        help="distinct frames per message in the codec timing (default 256)")
    parser.add_argument("--repeats", type=int, default=7,
                        help="codec timing passes: best µs and median speed-up (default 7)")
    parser.add_argument("--rate-hz", type=float, default=1000.0,
                        help="round-trip ping rate (default 1000)")
    parser.add_argument("--reply-timeout-ms", type=float, default=2.0,
                        help="a reply later than this is lost (default 2)")
    parser.add_argument("--interface", default="sma_udp_loopback",
                        choices=["sma_udp_loopback", "udp_multicast", "sma_local"],
                        help="bus of the round trip (default sma_udp_loopback; docs/bus.md)")
    parser.add_argument("--group", default="239.74.163.2", help="IPv4 multicast group")
    parser.add_argument("--port", type=int, default=0, help="UDP port (default: a free one)")
    parser.add_argument("--no-roundtrip", action="store_true", help="codec timing only")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")


# -- codec ------------------------------------------------------------------------------
def _random_values(codec: Any, rng: random.Random) -> tuple:
    out = []
    for s in codec.layouts:
        if s.scale == 1 and s.offset == 0:
            out.append(rng.randint(int(s.minimum), int(s.maximum)))
        else:
            out.append(rng.uniform(s.minimum, s.maximum))
    return tuple(out)


def _per_frame_us(fn: Any, items: list, repeats: int) -> float:
    for item in items:  # warm-up pass, untimed
        fn(item)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for item in items:
            fn(item)
        best = min(best, time.perf_counter_ns() - t0)
    return best / len(items) / 1e3


def bench_codec(proto: Protocol, frames: int, repeats: int) -> dict[str, dict[str, float]]:
    """µs per frame: the best pass; speed-ups: the median over passes of the ratio of
    cantools to ours measured back to back, which survives a noisy neighbour."""
    rng = random.Random(1)
    frames -= frames % 16  # whole counter cycles, so the E2E receiver sees no jumps
    results = {}
    for name, codec in proto.messages.items():
        msg = codec.message
        values = [_random_values(codec, rng) for _ in range(frames)]
        dicts = [dict(zip(codec.signals, v)) for v in values]
        data = [codec.encode(v) for v in values]
        sender, receiver = proto.sender(name), proto.receiver(name)
        payloads = [v[2:] for v in values]
        protected = [sender.encode(p) for p in payloads]
        cases = (("encode", codec.encode, values),
                 ("cantools_encode", msg.encode, dicts),
                 ("decode", codec.decode, data),
                 ("cantools_decode", lambda d: msg.decode(d, decode_choices=False), data),
                 ("e2e_send", sender.encode, payloads),
                 ("e2e_check", receiver.check, protected))
        passes = [{key: _per_frame_us(fn, items, 3) for key, fn, items in cases}
                  for _ in range(max(1, repeats))]
        row = {key: min(p[key] for p in passes) for key, _, _ in cases}
        for what in ("encode", "decode"):
            row[f"{what}_speedup"] = float(np.median(
                [p[f"cantools_{what}"] / p[what] for p in passes]))
        results[name] = row
    return results


# -- round trip -------------------------------------------------------------------------
def bench_roundtrip(proto: Protocol, args: argparse.Namespace) -> dict[str, Any]:
    port = args.port or free_udp_port()
    if args.interface == "sma_local":
        from drivers.transports.local_dir import unique_channel
        table: dict[str, Any] = {"interface": "sma_local", "channel": unique_channel("bench"),
                                 "kwargs": {}}
    else:   # stock udp_multicast: TTL 0 keeps its frames off the LAN (docs/bus.md)
        extra = {"hop_limit": 0} if args.interface == "udp_multicast" else {}
        table = {"interface": args.interface, "channel": args.group,
                 "kwargs": {"port": port, "fd": False, **extra}}
    child = start_peer(table, args.seconds + 30)
    report, command = proto.codec("EncoderReport"), proto.codec("HeaterCommand")
    # A udp_multicast bus hears its own frames: accept only the replies.
    filters = [{"can_id": RAW_ID + REPLY_OFFSET, "can_mask": 0x7FF},   # raw echoes
               {"can_id": command.frame_id, "can_mask": 0x7FF}]
    cfg = BusConfig.from_table({**table, "kwargs": {**table["kwargs"], "can_filters": filters}},
                               "bench")
    sender = proto.sender("EncoderReport")
    dispatcher = proto.dispatcher(accept=["HeaterCommand"], counter_tolerance=14)
    echo_at = command.index["echo"]
    raw_rtt: list[float] = []
    codec_rtt: list[float] = []
    ticks = {"raw": 0, "codec": 0}
    timeout = args.reply_timeout_ms / 1e3
    try:
        with open_bus(cfg) as bus:
            wait_answered(bus, args.interface)   # the child's group join is done

            def one(k):             # alternate raw and protocol round trips tick by tick
                seq = (k >> 1) & 0xFF
                if k & 1 == 0:
                    ticks["raw"] += 1
                    got = ping(bus, seq, timeout)
                    if got is not None:
                        raw_rtt.append(got)
                else:
                    ticks["codec"] += 1
                    start = time.perf_counter_ns()
                    send_frame(bus, report.frame_id, sender.encode((seq, 0.1, -2.0)), 0.01)
                    while (reply := recv(bus, timeout)) is not None:
                        try:
                            got = dispatcher.dispatch(reply)
                        except ProtocolError:
                            continue
                        if got is not None and got[1][echo_at] == seq:
                            codec_rtt.append(time.perf_counter_ns() - start)
                            break
            paced(args.seconds, args.rate_hz, one)
    finally:
        stop_peer(child)
    return {"interface": args.interface, "channel": table["channel"], "port": port,
            "rate_hz": args.rate_hz, "seconds": args.seconds,
            "raw": summary_us(raw_rtt, ticks["raw"]),
            "codec": summary_us(codec_rtt, ticks["codec"]),
            "rx_counts": dispatcher.counts.as_dict()}


# -- report -----------------------------------------------------------------------------
def _print_codec(results: dict[str, dict[str, float]]) -> None:
    import cantools
    print(f"codec, µs per frame (best pass; × = median speed-up; cantools {cantools.__version__})")
    print(f"{'message':<18}{'encode':>8}{'cantools':>10}{'×':>6}{'decode':>9}{'cantools':>10}"
          f"{'×':>6}{'E2E send':>10}{'E2E check':>11}")
    for name, r in results.items():
        print(f"{name:<18}{r['encode']:>8.2f}{r['cantools_encode']:>10.2f}"
              f"{r['encode_speedup']:>6.1f}{r['decode']:>9.2f}{r['cantools_decode']:>10.2f}"
              f"{r['decode_speedup']:>6.1f}{r['e2e_send']:>10.2f}{r['e2e_check']:>11.2f}")


def _print_roundtrip(rt: dict[str, Any]) -> None:
    print(f"\nround trip, {rt['interface']} across two processes, {rt['rate_hz']:.0f} Hz "
          f"alternating, {rt['seconds']} s")
    print(f"{'path':<34}{'p50 µs':>9}{'p99 µs':>9}{'samples':>9}{'lost':>6}")
    for key, label in (("raw", "raw python-can echo"), ("codec", "codec + E2E both sides")):
        r = rt[key]
        print(f"{label:<34}{r['p50_us'] or float('nan'):>9.0f}{r['p99_us'] or float('nan'):>9.0f}"
              f"{r['count']:>9}{r['lost']:>6}")


def run(args: argparse.Namespace) -> int:
    proto = load_protocol()
    out: dict[str, Any] = {"codec": bench_codec(proto, args.frames, args.repeats)}
    _print_codec(out["codec"])
    if not args.no_roundtrip:
        out["roundtrip"] = bench_roundtrip(proto, args)
        _print_roundtrip(out["roundtrip"])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.benchmarks.protocol",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
