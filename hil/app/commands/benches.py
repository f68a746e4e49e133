"""``sma-hil benches``: the packaged benches, or a copy of one to start from."""
from __future__ import annotations

from hil.app import options as o


def add_parser(sub) -> None:
    bl = o.command(sub, "benches", main, bench=None,
                   help="list the packaged benches, or copy one to start a bench of your own")
    bl.add_argument("--copy", nargs=2, metavar=("NAME", "DEST"),
                    help="copy packaged bench NAME to DEST (a .toml file or a directory), with "
                         "the files it names (KP weights) beside it; never overwrites")


def main(args) -> int:
    from hil.bench import benches
    if args.copy:
        name, dest = args.copy
        for p in benches.copy(name, dest):
            print(f"wrote {p}")
        print(f"run it with: sma-hil run {benches.copied_bench(name, dest)}  (every key is "
              "checked at load; sma-hil schema describes them)")
        return 0
    rows = benches.describe()
    w = max(len(n) for n, _ in rows)
    print(f"packaged benches ({benches.packaged_dir()}); use a name or a path of your own:")
    for n, d in rows:
        print(f"  {n:<{w}}  {d}")
    return 0
