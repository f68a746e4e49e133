"""``sma-hil``: the command line.  Thin: parse, validate, call, print; one module per
command (``hil.app.commands``), shared options and converters in ``hil.app.options``.

Exit status, for every command: 0 the run held, 1 it ran and did not hold (the reason
is the first line printed), 2 bad input or a refused environment (one line on stderr,
before any work, never a traceback), 129/130/143 interrupted by SIGHUP/SIGINT/SIGTERM
(outputs still written), 141 the reader of the output went away (``| head``), as after
SIGPIPE.

Building the parser imports nothing heavy (no numpy, numba, matplotlib): a subcommand's
module is imported only when it runs, so ``sma-hil --help`` is instant.
"""
from __future__ import annotations

import argparse
import os
import sys

from drivers.errors import ConfigError, SmaHilError
from hil.app.commands import (bench_plant, benches, campaign, compare, console, controller,
                              faults, identify, latency, path, rig, run, schema, send_reference,
                              sim)
from hil.app.options import Parser

# in the order ``sma-hil --help`` lists them; each registers itself (its add_parser)
COMMANDS = (sim, run, rig, controller, send_reference, console, latency, faults, identify,
            compare, campaign, bench_plant, benches, path, schema)


def build_parser() -> Parser:
    p = Parser(prog="sma-hil", description="HIL controller bridge and virtual rig for an "
               "antagonistic SMA-wire flap.  Exit status: 0 held, 1 did not hold, 2 bad "
               "input, 129/130/143 interrupted.")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def main(argv=None) -> int:
    p = build_parser()
    args, extra = p.parse_known_args(argv)
    if extra:                       # said by the command's own parser: its usage, its --help
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        sub.choices[args.cmd].error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        rc = args.fn(args)
        sys.stdout.flush()          # a reader gone (| head) shows here, not at exit
        return rc
    except ConfigError as err:
        print(f"sma-hil: configuration error: {err}", file=sys.stderr)
        return 2
    except SmaHilError as err:
        print(f"sma-hil: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("sma-hil: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (| head): what was left to print is lost, and so is the
        # verdict it carried; exit as a process killed by SIGPIPE would (128 + 13)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
