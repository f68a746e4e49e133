"""``sma-hil latency``: the bridge's round trip against the bus's and the machine's floors
(the benchmark: ``hil.benchmarks.latency``)."""
from __future__ import annotations

from hil.app import options as o


def add_parser(sub) -> None:
    lt = o.command(
        sub, "latency", main, ("json", ("plot", {"help": "histograms of the measurements"}),
                               "verbose", "set"),
        help="benchmark: bridge round trip and loop lateness against the bus's and the "
             "machine's floors",
        description="Measure, in one run: a raw python-can echo round trip over the bench's bus "
                    "(the bus's floor), the bridge's end-to-end latency measured by the rig and its "
                    "own cost, and cyclictest at the same period when rt-tests is installed "
                    "(the machine's floor). Prints figures and ratios, the round-trip ratio with "
                    "its 95 % interval from the blocks. A 5 s run takes about a minute.")
    lt.add_argument("--seconds", default="5", type=o.number(0.0, 3600.0),
                    help="each measurement's length (default %(default)s)")
    lt.add_argument("--max-ratio", metavar="R", type=o.number(0.0, 1e3),
                    help="judge the round trip: exit 1 unless the bridge's p50 is at most R "
                         "times the raw echo's (the goal is 1.3; without this option the goals "
                         "are figures, not judged)")
    lt.add_argument("--blocks", default=None, type=o.integer(1, 36000),
                    help="interleave the bridge and the raw echo in this many blocks of the "
                         "bridge, each between two of the echo (default: four per second of "
                         "--seconds; each at least 0.1 s). The ratio's 95 %% interval comes "
                         "from the spread between the blocks")


def main(args) -> int:
    o.check_outputs(args, json="json", plot="plot")
    from hil.benchmarks import latency
    args.blocks = latency.blocks_for(args.seconds, args.blocks)     # the two together
    bench, cfg = o.load_bench(args, realtime=True, starts_rig=True)
    return latency.run(args, cfg, bench)
