"""``sma-hil controller``: the controller bridge operated from the bus
(``hil.app.controller_cmd``)."""
from __future__ import annotations

import argparse

from hil.app import options as o


def add_parser(sub) -> None:
    c = o.command(
        sub, "controller", main,
        (("duration", {**o.OWN_DURATION, "help": "stop after this long (default: never)"}),
         ("json", {"help": "write the bridge's figures as JSON at exit"}), "join", "quiet", "set"),
        help="run the controller bridge standalone, operated from the bus",
        description="Be the controller on the bench's bus, IDLE until an OperatorCommand ARM "
                    "frame (0x170; DISARM, STOP, CLEAR likewise); with reference.source = \"bus\" "
                    "follow Reference frames (0x160). Point the rig (sma-hil rig, a physical one) "
                    "at it. Heaters off last on every exit. Stops on SIGINT/SIGTERM or after "
                    "--duration (docs/console.md).")
    c.add_argument("--rig-wait-s", default="10", metavar="SECONDS", type=o.number(0.0, 1e6),
                   help="give up when no encoder report arrives this long (default: %(default)s)")
    c.add_argument("--live", action="store_true",
                   help="one JSON line of live figures per second on stdout (never blocks)")
    c.add_argument("--parent-pid", type=int, help=argparse.SUPPRESS)      # set by the console


def main(args) -> int:
    o.check_outputs(args, json="json")
    bench, cfg = o.load_bench(args, realtime=True)   # its --duration is its own, like the rig's
    from hil.app import controller_cmd
    return controller_cmd.cmd_controller(args, cfg, bench)
