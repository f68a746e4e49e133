"""``sma-hil send-reference``: Reference frames on a running bench's channel
(``hil.app.send_reference``)."""
from __future__ import annotations

from drivers.errors import ConfigError
from hil.app import options as o


def add_parser(sub) -> None:
    sr = sub.add_parser(
        "send-reference", help="send Reference frames (set-points) on a bench's channel",
        description="Send Reference frames (0x160) on a running bench's channel, as any CAN "
                    "tool could: DEG once (--once) or every --period (default the DBC's 10 ms, "
                    "so the controller's reference stays fresh) for --duration or until "
                    "interrupted. On sma_local name the channel: --set bus.channel=NAME.")
    sr.add_argument("deg", metavar="DEG", type=o.number(-90.0, 90.0, lo_open=False),
                    help="angle set-point, degrees")
    sr.add_argument("bench", nargs="?", default="virtual_rig", help=o.BENCH_HELP)
    o.add_options(sr, ("set", ("duration", {**o.OWN_DURATION,
                                            "help": "send this long (default: until interrupted)"})))
    sr.add_argument("--rate", metavar="DEG_S", type=o.number(-1e5, 1e5, lo_open=False),
                    help="a ramp: DEG + RATE t, in ANGLE_RATE mode")
    sr.add_argument("--period", metavar="SECONDS", type=o.number(0.0, 10.0),
                    help="between frames (default 0.01)")
    sr.add_argument("--once", action="store_true", help="one frame, then exit")
    sr.set_defaults(fn=main)


def main(args) -> int:
    bench, cfg = o.load_bench(args)
    if args.once and (args.period is not None or args.duration is not None):
        raise ConfigError("command line", "--once", "sends one frame: --period and --duration "
                          "are for periodic sending")
    from hil.app import send_reference
    send_reference.check_request(cfg, args.deg, args.rate or 0.0, args.period)
    return send_reference.run(args, cfg, bench)
