"""``sma-hil sim``: the closed loop offline (``hil.app.sim_cmd``)."""
from __future__ import annotations

from hil.app import options as o


def add_parser(sub) -> None:
    p = o.command(sub, "sim", main, ("json", "plot", "duration", "expect-fault", "verbose",
                                     "quiet", "set"), bench="paper_setpoint",
                  help="run the closed loop offline, as fast as it goes",
                  description="Run the firmware controller against the plant offline; print "
                              "the verdict, the design and the figures.")
    p.add_argument("--csv", metavar="PATH", help="write the time series as CSV")


def main(args) -> int:
    o.check_outputs(args, json="json", csv="csv", plot="plot")
    bench, cfg = o.load_bench(args, scenario_duration=True)
    o.scenario_reference(cfg, "sim")
    from hil.app import sim_cmd
    return sim_cmd.cmd_sim(args, cfg, bench)
