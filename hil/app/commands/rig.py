"""``sma-hil rig``: the virtual rig as a process of its own (``hil.app.rig_cmd``)."""
from __future__ import annotations

import argparse

from hil.app import options as o


def add_parser(sub) -> None:
    g = o.command(
        sub, "rig", main, (("duration", {**o.OWN_DURATION,
                                         "help": "stop after this long (default: never)"}),
                           ("json", {"help": "write the rig's figures as JSON at exit"}),
                           "fault", "join", "verbose", "quiet", "set"),
        help="run the virtual rig standalone on the bench's bus",
        description="Behave on the bus as the rig's microcontroller: publish encoder reports at "
                    "rig.rate_Hz, apply heater commands, publish status; heaters off and latched "
                    "when no valid command arrives for rig.command_timeout_s. Point any controller "
                    "(or MCU firmware) at it. Stops on SIGINT/SIGTERM or after --duration.")
    g.add_argument("--series", metavar="PATH", help="write the rig's time series (.npz) at exit")
    g.add_argument("--no-rt", action="store_true", help="do not try SCHED_FIFO/affinity/mlock")
    g.add_argument("--parent-pid", type=int, help=argparse.SUPPRESS)      # set by sma-hil run
    g.add_argument("--workdir", help=argparse.SUPPRESS)
    # the pytest plugin's bench (hil.testing): faults injected while the rig runs
    g.add_argument("--control-stdin", action="store_true", help=argparse.SUPPRESS)
    g.add_argument("--exit-when-silent", metavar="SECONDS", type=o.number(0.0, 1e6),
                   help="exit when no controller frame arrives this long")
    g.add_argument("--live", action="store_true",
                   help="one JSON line of live figures per second on stdout (never blocks)")


def main(args) -> int:
    o.check_outputs(args, json="json", series="series")
    # its --duration is its own, not the scenario's
    bench, cfg = o.load_bench(args, realtime=True, starts_rig=True)
    if cfg.rig.implementation == "c-sil":        # the C firmware behind the same pins
        from hil.app import c_rig_cmd
        return c_rig_cmd.cmd_rig(args, cfg, bench)
    from hil.app import rig_cmd
    return rig_cmd.cmd_rig(args, cfg, bench)
