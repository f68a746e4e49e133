"""``sma-hil compare``: several control laws on the same scenarios, offline
(``hil.app.compare``)."""
from __future__ import annotations

from hil.app import options as o

DESCRIPTION = (
    "Run every law of --laws on every scenario of the targets (benches, or scenario families "
    "such as families/paper_rig, which stand for their members) with the same plant and "
    "supervisor; print the verdict, then one table of every figure. A law other than a "
    "bench's own runs with its default parameters.")


def add_parser(sub) -> None:
    c = o.command(sub, "compare", main, ("json", "set"), bench=None,
                  help="several control laws on the same scenarios, offline: one table, "
                       "overlaid plots",
                  description=DESCRIPTION)
    c.add_argument("targets", nargs="+", metavar="BENCH",
                   help="packaged bench, bench file, or scenario family (name or file)")
    c.add_argument("--laws", default="paper,pid,relay",
                   help="comma-separated registered laws (default: %(default)s)")
    c.add_argument("--plots", metavar="DIR", help="write one PNG per scenario into DIR")


def main(args) -> int:
    o.check_outputs(args, json="json")
    from hil.app import compare
    compare.check_plot_dir(args.plots)
    laws = compare.parse_laws(args.laws)
    case_list = compare.cases(args.targets)
    extra = o.overrides(args)
    compare.validate(case_list, laws, extra)
    return compare.cmd_compare(args, laws, case_list, extra)
