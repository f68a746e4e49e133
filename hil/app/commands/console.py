"""``sma-hil console``: the bench console (``hil.console``)."""
from __future__ import annotations

from hil.app import options as o


def add_parser(sub) -> None:
    co = o.command(
        sub, "console", main, ("set",),
        help="the bench console: live view and operator keys (Textual)",
        description="Start the controller bridge and the virtual rig (or join a physical one: "
                    "--external-rig) as processes, watch the bus, and operate: a arm, d disarm, "
                    "space emergency stop, c clear, s set-point, p scenario, r record, q quit. "
                    "Heaters off on every exit path (docs/console.md). Needs the console extra: "
                    "pip install 'sma-hil[console]'.")
    co.add_argument("--external-rig", action="store_true",
                    help="do not start the virtual rig: a physical rig (or another program) is on the bus")
    co.add_argument("--record-dir", metavar="DIR", default=".",
                    help="where r writes its traces (default: the current directory)")


def main(args) -> int:
    from hil.outcome.outputs import check_dir
    check_dir("--record-dir", args.record_dir, create=False)
    args.set = [*(args.set or ()), 'reference.source="bus"']   # the console's controller
    bench, cfg = o.load_bench(args, realtime=True, starts_rig=not args.external_rig)
    from hil.bench import build
    build.law_design(cfg)                     # the design's checks: before any process starts
    from hil.console import command           # imports textual; says how to install it
    return command.run(args, cfg, bench)
