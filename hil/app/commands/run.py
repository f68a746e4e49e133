"""``sma-hil run``: the main job, the closed loop in real time (``hil.app.run``)."""
from __future__ import annotations

import argparse

from hil.app import options as o
from hil.measure.endurance import DEFAULT_MAX_RSS_GROWTH_MB     # a plain module: nothing heavy


def add_parser(sub) -> None:
    r = o.command(
        sub, "run", main, ("duration", "json", "plot", "fault", "expect-fault", "join",
                           "verbose", "quiet", "set"),
        help="the main job: closed loop in real time against the (virtual) rig",
        description="Run the firmware controller in real time on the bench's bus. By default "
                    "the virtual rig is started as a separate process on a private embedded "
                    "virtual CAN bus and the paper's set-point scenario runs. Prints the verdict "
                    "first, then tracking, loop timing, end-to-end latency and frame counts.")
    r.add_argument("--trace", metavar="PATH", help="record every frame; format by suffix: "
                   ".log (candump), .asc, .blf, .csv, .trc")
    r.add_argument("--external-rig", action="store_true",
                   help="do not start the virtual rig: a physical rig (or another program) is on the bus")
    r.add_argument("--rig-wait-s", default="10", metavar="SECONDS", type=o.number(0.0, 3600.0),
                   help="give up when no encoder report arrives this long (default: %(default)s)")
    r.add_argument("--max-overrun-pct", metavar="PCT", type=o.number(0.0, 100.0, lo_open=False),
                   help="soak verdict: also check memory growth, trace completeness and "
                        "overruns <= PCT %% of ticks")
    r.add_argument("--max-rss-growth-MB", metavar="MB", default=str(DEFAULT_MAX_RSS_GROWTH_MB),
                   type=o.number(0.0, 1e6, lo_open=False),
                   help="soak verdict: resident-set growth allowed after the first minute "
                        "(default: %(default)s)")
    r.add_argument("--parent-pid", type=int, help=argparse.SUPPRESS)   # the pytest plugin's bench


def main(args) -> int:
    o.check_outputs(args, json="json", plot="plot", trace="trace")
    bench, cfg = o.load_bench(args, realtime=True, scenario_duration=True,
                                starts_rig=not args.external_rig)
    o.scenario_reference(cfg, "run")
    from hil.app import run
    return run.cmd_run(args, cfg, bench)
