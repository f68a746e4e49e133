"""``sma-hil bench-plant``: what one plant step costs (the benchmark: ``hil.benchmarks.plant``)."""
from __future__ import annotations

from hil.app import options as o


def add_parser(sub) -> None:
    b = o.command(sub, "bench-plant", main, ("json", "set"), bench="paper_setpoint",
                  help="benchmark: plant step cost (O(K), full, numpy) and offline real-time "
                       "factor")
    b.add_argument("--levels", default="20", type=o.integer(2, 200),
                   help="KP grid size K (default %(default)s)")
    b.add_argument("--steps", default="200000", type=o.integer(1000, 10 ** 8),
                   help="plant steps to time (default %(default)s)")


def main(args) -> int:
    o.check_outputs(args, json="json")
    args.set = [*(args.set or ()), f"hysteresis.levels={args.levels}"]
    bench, cfg = o.load_bench(args)
    from hil.benchmarks import plant
    return plant.run(args, cfg, bench)
