"""``sma-hil faults``: the fault-injection matrix (``hil.app.faults_cmd``)."""
from __future__ import annotations

from hil.app import options as o


def add_parser(sub) -> None:
    fm = o.command(
        sub, "faults", main, (("json", {"help": 'write {"verdict": ..., "rows": [...]}'}), "set"),
        help="run the fault-injection matrix on the virtual rig",
        description="Inject every fault (bus, rig, processes killed, rig clock drift) and print "
                    "one row each: the fault it must latch, what latched, detection latency, "
                    "heaters off, peak wire temperature, recovery, frames. Exit status 1 if any "
                    "row is not as expected.")
    fm.add_argument("--no-processes", action="store_true",
                    help="skip the rows that run real processes (lock-step rows only)")


def main(args) -> int:
    o.check_outputs(args, json="json")
    bench, cfg = o.load_bench(args, realtime=True, starts_rig=True)
    from hil.app import faults_cmd
    return faults_cmd.run(args, cfg, bench)
