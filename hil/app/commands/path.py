"""``sma-hil path``: where an installed file is."""
from __future__ import annotations

from hil.app import options as o


def add_parser(sub) -> None:
    pa = o.command(sub, "path", main, bench=None,
                   help="print where an installed file is: the DBC, a bench, example data, a "
                        "campaign spec",
                   description="Print the installed path of a file the package carries, e.g. "
                               "cantools monitor -i sma_local -c CH \"$(sma-hil path dbc)\"; "
                               "sma-hil identify \"$(sma-hil path data flexinol_50MPa_isobaric)\" "
                               "... A bad NAME: exit 2 with the valid names.")
    pa.add_argument("kind", choices=("dbc", "bench", "data", "spec"),
                    help="dbc (the rig protocol), bench, data (sma-hil identify's example "
                         "records and fits), spec (campaign specs)")
    pa.add_argument("name", nargs="?", metavar="NAME", help="the file's name, without suffix")


def main(args) -> int:
    from hil.bench import benches
    print(benches.where(args.kind, args.name))
    return 0
