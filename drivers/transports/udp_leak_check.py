"""Does a bus send anything off the host?  Packets counted by the kernel, per interface.

    python -m drivers.transports.udp_leak_check [--bus sma_udp_loopback|udp_multicast|sma_local|idle]
                                     [--seconds 4] [--rate-hz 1000] [--hop-limit 1]
                                     [--netns] [--json]

Opens two buses of the kind (one sends ``--rate-hz`` frames per second for ``--seconds``,
the other receives) and prints how far each interface's ``tx_packets`` in
/proc/net/dev moved meanwhile, and how many frames arrived.  ``idle`` sends nothing: the
background of the machine over the same time.

``--netns`` runs the same inside a new network namespace (``unshare -n``, needs root and
iproute2) whose default route is a veth pair standing for the LAN, IPv6 off: nothing in
there makes traffic of its own, so the LAN count is exactly what the bus sent.  Use it
to compare with stock ``udp_multicast``, whose frames would otherwise go onto the real LAN.
"""
from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time

import can

GROUP = "239.74.163.2"
NETNS_SETUP = ("sysctl -qw net.ipv6.conf.all.disable_ipv6=1 "
               "net.ipv6.conf.default.disable_ipv6=1 && ip link set lo up && "
               "ip link add lan0 type veth peer name lan1 && ip link set lan0 up && "
               "ip link set lan1 up && ip addr add 198.51.100.1/24 dev lan0 && "
               "ip route add default dev lan0")


def tx_packets() -> dict[str, int]:
    out = {}
    with open("/proc/net/dev") as f:
        for line in f.read().splitlines()[2:]:
            name, rest = line.split(":", 1)
            out[name.strip()] = int(rest.split()[9])
    return out


def _buses(kind: str, hop_limit: int) -> tuple[can.BusABC, can.BusABC]:
    if kind == "sma_local":
        from drivers.transports.local_dir import unique_channel
        name = unique_channel("leak")
        return (can.Bus(interface="sma_local", channel=name),
                can.Bus(interface="sma_local", channel=name))
    kw = {"channel": GROUP, "port": 43119, "fd": False}
    if kind == "udp_multicast":
        kw["hop_limit"] = hop_limit
    return can.Bus(interface=kind, **kw), can.Bus(interface=kind, **kw)


def measure(kind: str, seconds: float, rate_hz: float, hop_limit: int) -> dict:
    buses = _buses(kind, hop_limit) if kind != "idle" else None
    time.sleep(0.5)                      # let the group joins (IGMP reports) go first
    before = tx_packets()
    sent = received = 0
    n, period, t0 = int(seconds * rate_hz), 1.0 / rate_hz, time.perf_counter()
    try:
        for i in range(n):
            time.sleep(max(0.0, t0 + i * period - time.perf_counter()))
            if buses:
                buses[0].send(can.Message(arbitration_id=0x42, data=i.to_bytes(4, "little"),
                                          is_extended_id=False))
                sent += 1
                while buses[1].recv(0) is not None:
                    received += 1
        if buses:
            while buses[1].recv(0.2) is not None:
                received += 1
    finally:
        for bus in buses or ():
            bus.shutdown()
    time.sleep(0.5)
    after = tx_packets()
    return {"bus": kind, "seconds": seconds, "rate_hz": rate_hz, "sent": sent,
            "received": received,
            "tx_packets": {k: after[k] - before.get(k, 0) for k in after}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m drivers.transports.udp_leak_check", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bus", default="sma_udp_loopback",
                   choices=["sma_udp_loopback", "udp_multicast", "sma_local", "idle"])
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--rate-hz", type=float, default=1000.0)
    p.add_argument("--hop-limit", type=int, default=1, help="udp_multicast's (default 1)")
    p.add_argument("--netns", action="store_true", help="in a new network namespace")
    p.add_argument("--json", action="store_true", help="print one JSON line")
    args = p.parse_args(argv)
    if args.netns:
        inner = [sys.executable, "-m", "drivers.transports.udp_leak_check", "--bus", args.bus,
                 "--seconds", str(args.seconds), "--rate-hz", str(args.rate_hz),
                 "--hop-limit", str(args.hop_limit)] + (["--json"] if args.json else [])
        cmd = ["unshare", "-n", "sh", "-c", f"{NETNS_SETUP} && exec {shlex.join(inner)}"]
        return subprocess.run(cmd).returncode
    r = measure(args.bus, args.seconds, args.rate_hz, args.hop_limit)
    if args.json:
        print(json.dumps(r))
    else:
        print(f"{r['bus']}: {r['sent']} frames sent, {r['received']} received in "
              f"{r['seconds']} s; tx_packets moved by: "
              + ", ".join(f"{k} {v}" for k, v in sorted(r["tx_packets"].items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
