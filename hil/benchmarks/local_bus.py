"""Benchmark: sma_local against loopback UDP multicast, round trip across two processes.

    python -m hil.benchmarks.local_bus [--seconds 3] [--rate-hz 1000] [--passes 10] [--json PATH]

1. Round trip: one ``drivers.transports.echo`` child per bus kind (``sma_local`` on a unique channel,
   ``sma_udp_loopback`` on a free port; the same echo code on both).  Ticks on an absolute
   ``--rate-hz`` grid alternate between the two kinds, so both see the same machine noise;
   each tick sends one raw frame and waits for its echo (``bus.recv`` with a timeout, no
   Notifier).  The run is cut into ``--passes`` passes: the ratio of medians is taken per
   pass and its median reported, with p50/p99 over the whole run.  A reply later than
   ``--reply-timeout-ms`` counts as lost.
2. Send cost: µs per ``LocalBus.send`` to 1, 2 and 4 peers (the receivers are drained
   between bursts, untimed), next to one ``sma_udp_loopback`` send.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import can
import numpy as np

from drivers.transports.local_dir import unique_channel
from hil.benchmarks.roundtrip import (paced, ping, start_peer, stop_peer, summary_us, udp_loopback_table,
                        wait_answered)

KINDS = ("sma_local", "sma_udp_loopback")


def _tables() -> dict[str, dict]:
    return {"sma_local": {"interface": "sma_local", "channel": unique_channel("bench")},
            "sma_udp_loopback": udp_loopback_table()}


def _open(table: dict) -> can.BusABC:
    return can.Bus(interface=table["interface"], channel=table["channel"], ignore_config=True,
                   **table.get("kwargs", {}))


def bench_roundtrip(args: argparse.Namespace) -> dict[str, Any]:
    tables = _tables()
    children = [start_peer(t, args.seconds + 30) for t in tables.values()]
    buses: dict[str, can.BusABC] = {}
    timeout = args.reply_timeout_ms / 1e3
    try:
        for kind, table in tables.items():
            buses[kind] = _open(table)
            wait_answered(buses[kind], kind)
        n = int(args.seconds * args.rate_hz)
        per_pass = max(2, n // args.passes)
        rtt: dict[str, list[list[float]]] = {k: [[] for _ in range(args.passes)] for k in KINDS}
        ticks = dict.fromkeys(KINDS, 0)

        def one(k):             # alternate the two buses tick by tick: the same load on both
            kind = KINDS[k & 1]
            ticks[kind] += 1
            got = ping(buses[kind], (k >> 1) & 0xFF, timeout)
            if got is not None:
                rtt[kind][min(k // per_pass, args.passes - 1)].append(got / 1e3)
        paced(args.seconds, args.rate_hz, one)
    finally:
        for bus in buses.values():
            bus.shutdown()
        for child in children:
            stop_peer(child)
    ratios = [float(np.median(a) / np.median(b)) for a, b in zip(rtt["sma_local"],
                                                                  rtt["sma_udp_loopback"])
              if a and b]
    return {"seconds": args.seconds, "rate_hz": args.rate_hz, "passes": args.passes,
            **{kind: summary_us([x * 1e3 for p in rtt[kind] for x in p], ticks[kind])
               for kind in KINDS},
            "ratio_of_medians": float(np.median(ratios)) if ratios else float("nan"),
            "ratio_range": [min(ratios), max(ratios)] if ratios else []}


def bench_send(repeats: int = 2000) -> dict[str, float]:
    """µs per send, best of 5 bursts; receivers drained between bursts (untimed)."""
    out = {}
    for peers in (1, 2, 4):
        name = unique_channel("sendcost")
        tx = can.Bus(interface="sma_local", channel=name)
        rx = [can.Bus(interface="sma_local", channel=name) for _ in range(peers)]
        out[f"sma_local_{peers}_peers"] = _time_sends(tx, rx, repeats)
        for bus in (tx, *rx):
            bus.shutdown()
    udp = udp_loopback_table()
    tx, rx = _open(udp), _open(udp)
    out["sma_udp_loopback_1_peer"] = _time_sends(tx, [rx], repeats)
    tx.shutdown()
    rx.shutdown()
    return out


def _time_sends(tx: can.BusABC, rx: list[can.BusABC], repeats: int) -> float:
    msg = can.Message(arbitration_id=0x42, data=bytes(8), is_extended_id=False)
    burst, best = 200, float("inf")       # 200 < every receive queue: nothing dropped
    for _ in range(5):
        total = 0
        for _ in range(repeats // burst):
            t = time.perf_counter_ns()
            for _ in range(burst):
                tx.send(msg)
            total += time.perf_counter_ns() - t
            for bus in rx:
                while bus.recv(0.0) is not None:
                    pass
        best = min(best, total / (repeats // burst * burst) / 1e3)
    return best


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.benchmarks.local_bus", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=3.0, help="round-trip run (default 3)")
    p.add_argument("--rate-hz", type=float, default=1000.0, help="tick rate (default 1000)")
    p.add_argument("--passes", type=int, default=10, help="ratio passes (default 10)")
    p.add_argument("--reply-timeout-ms", type=float, default=2.0,
                   help="a later echo is lost (default 2)")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = p.parse_args(argv)
    rt = bench_roundtrip(args)
    print(f"round trip, raw echo across two processes, {rt['rate_hz']:.0f} Hz alternating, "
          f"{rt['seconds']} s")
    print(f"{'bus':<20}{'p50 µs':>9}{'p99 µs':>9}{'samples':>9}{'lost':>6}")
    for kind in KINDS:
        r = rt[kind]
        print(f"{kind:<20}{r['p50_us'] or math.nan:>9.1f}{r['p99_us'] or math.nan:>9.1f}"
              f"{r['count']:>9}{r['lost']:>6}")
    lo, hi = rt["ratio_range"] or [float("nan")] * 2
    print(f"sma_local / udp loopback, median of {rt['passes']} per-pass ratios of medians: "
          f"{rt['ratio_of_medians']:.2f} (passes {lo:.2f}..{hi:.2f})")
    sends = bench_send()
    print("send cost, µs per frame (best of 5):  "
          + ", ".join(f"{k} {v:.2f}" for k, v in sends.items()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"roundtrip": rt, "send_us": sends}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
