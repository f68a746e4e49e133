"""``sma-hil``: the command line.  Thin: parse, validate, call, print.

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
from hil.app.commands import (cmd_bench_plant, cmd_benches, cmd_compare, cmd_console,
                              cmd_controller, cmd_faults, cmd_latency, cmd_path, cmd_rig,
                              cmd_run, cmd_schema, cmd_send_reference, cmd_sim)
from hil.measure.endurance import DEFAULT_MAX_RSS_GROWTH_MB     # a plain module: nothing heavy

COMPARE_DESCRIPTION = (
    "Run every law of --laws on every scenario of the targets (benches, or scenario families "
    "such as families/paper_rig, which stand for their members) with the same plant and "
    "supervisor; print the verdict, then one table of every figure. A law other than a "
    "bench's own runs with its default parameters.")
SET_HELP = ("override one bench value before validation, VALUE in TOML syntax "
            "(e.g. --set rig.command_timeout_s=0.1); repeatable")
BENCH_HELP = ("bench: a packaged bench by name (sma-hil benches lists them) or a TOML file "
              "(default: %(default)s)")


class Parser(argparse.ArgumentParser):
    """argparse, with usage errors on one line (exit 2) like every other bad input."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# -- the parser -------------------------------------------------------------------------
# options several commands share: flags, then argparse's keywords (help may be overridden)
OPTIONS = {
    "set": (("--set",), dict(action="append", metavar="SECTION.KEY=VALUE", help=SET_HELP)),
    "json": (("--json",), dict(metavar="PATH", help="write every figure and the verdict as JSON")),
    "plot": (("--plot",), dict(metavar="PATH", help="write a figure (PNG/PDF/SVG by suffix)")),
    "duration": (("--duration",), dict(metavar="SECONDS", help="override scenario.duration_s")),
    "fault": (("--fault",), dict(action="append", metavar="SPEC", help=(
        "inject a fault into the virtual rig: kind@start+duration[:to_rig|to_controller]"
        "[=magnitude], times from the scenario's start; repeatable (kinds: docs/safety.md)"))),
    "expect-fault": (("--expect-fault",), dict(metavar="NAME", help=(
        "exit 0 only if this fault latched, and only this (e.g. ENCODER_TIMEOUT, "
        "rig:CMD_TIMEOUT)"))),
    "join": (("--join",), dict(action="store_true", help=(
        "share a named sma_local channel another bench already uses (a bench on a channel "
        "of its own is the default)"))),
    "verbose": (("--verbose",), dict(action="store_true", help="also print every figure")),
    "quiet": (("--quiet",), dict(action="store_true",
                                 help="print nothing unless the run did not hold")),
}


def _command(sub, name, fn, options=(), bench="virtual_rig", **kw):
    """A subcommand with its bench argument and the shared ``options`` (a name, or a
    (name, {overrides}) pair)."""
    p = sub.add_parser(name, **kw)
    if bench is not None:
        p.add_argument("bench", nargs="?", default=bench, help=BENCH_HELP)
    for o in options:
        o, over = (o, {}) if isinstance(o, str) else o
        flags, spec = OPTIONS[o]
        p.add_argument(*flags, **{**spec, **over})
    p.set_defaults(fn=fn)
    return p


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="sma-hil", description="HIL controller bridge and virtual rig for an "
               "antagonistic SMA-wire flap.  Exit status: 0 held, 1 did not hold, 2 bad "
               "input, 129/130/143 interrupted.")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    s = _command(sub, "sim", cmd_sim, ("json", "plot", "duration", "expect-fault", "verbose",
                                       "quiet", "set"), bench="paper_setpoint",
                 help="run the closed loop offline, as fast as it goes",
                 description="Run the firmware controller against the plant offline; print "
                             "the verdict, the design and the figures.")
    s.add_argument("--csv", metavar="PATH", help="write the time series as CSV")

    r = _command(
        sub, "run", cmd_run, ("duration", "json", "plot", "fault", "expect-fault", "join",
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
    r.add_argument("--rig-wait-s", default="10", metavar="SECONDS",
                   help="give up when no encoder report arrives this long (default: %(default)s)")
    r.add_argument("--max-overrun-pct", metavar="PCT", help="soak verdict: also check memory "
                   "growth, trace completeness and overruns <= PCT %% of ticks")
    r.add_argument("--max-rss-growth-MB", metavar="MB", default=str(DEFAULT_MAX_RSS_GROWTH_MB),
                   help="soak verdict: resident-set growth allowed after the first minute "
                        "(default: %(default)s)")
    r.add_argument("--parent-pid", type=int, help=argparse.SUPPRESS)   # the pytest plugin's bench

    g = _command(
        sub, "rig", cmd_rig, (("duration", {"help": "stop after this long (default: never)"}),
                              ("json", {"help": "write the rig's figures as JSON at exit"}),
                              "fault", "join", "verbose", "quiet", "set"),
        help="run the virtual rig standalone on the bench's bus",
        description="Behave on the bus as the rig's microcontroller: publish encoder reports at "
                    "rig.rate_Hz, apply heater commands, publish status; heaters off and latched "
                    "when no valid command arrives for rig.command_timeout_s. Point any controller "
                    "(or MCU firmware) at it. Stops on SIGINT/SIGTERM or after --duration.")
    g.add_argument("--series", metavar="PATH", help="write the rig's time series (.npz) at exit")
    g.add_argument("--no-rt", action="store_true", help="do not try SCHED_FIFO/affinity/mlock")
    g.add_argument("--parent-pid", type=int, help=argparse.SUPPRESS)      # set by sma-hil run
    g.add_argument("--workdir", help=argparse.SUPPRESS)
    # the pytest plugin's bench (hil.testing): faults injected while the rig runs
    g.add_argument("--control-stdin", action="store_true", help=argparse.SUPPRESS)
    g.add_argument("--exit-when-silent", metavar="SECONDS",
                   help="exit when no controller frame arrives this long")
    g.add_argument("--live", action="store_true",
                   help="one JSON line of live figures per second on stdout (never blocks)")

    c = _command(
        sub, "controller", cmd_controller,
        (("duration", {"help": "stop after this long (default: never)"}),
         ("json", {"help": "write the bridge's figures as JSON at exit"}), "join", "quiet", "set"),
        help="run the controller bridge standalone, operated from the bus",
        description="Be the controller on the bench's bus, IDLE until an OperatorCommand ARM "
                    "frame (0x170; DISARM, STOP, CLEAR likewise); with reference.source = \"bus\" "
                    "follow Reference frames (0x160). Point the rig (sma-hil rig, a physical one) "
                    "at it. Heaters off last on every exit. Stops on SIGINT/SIGTERM or after "
                    "--duration (docs/console.md).")
    c.add_argument("--rig-wait-s", default="10", metavar="SECONDS",
                   help="give up when no encoder report arrives this long (default: %(default)s)")
    c.add_argument("--live", action="store_true",
                   help="one JSON line of live figures per second on stdout (never blocks)")
    c.add_argument("--parent-pid", type=int, help=argparse.SUPPRESS)      # set by the console

    sr = sub.add_parser(
        "send-reference", help="send Reference frames (set-points) on a bench's channel",
        description="Send Reference frames (0x160) on a running bench's channel, as any CAN "
                    "tool could: DEG once (--once) or every --period (default the DBC's 10 ms, "
                    "so the controller's reference stays fresh) for --duration or until "
                    "interrupted. On sma_local name the channel: --set bus.channel=NAME.")
    sr.add_argument("deg", metavar="DEG", help="angle set-point, degrees")
    sr.add_argument("bench", nargs="?", default="virtual_rig", help=BENCH_HELP)
    for o in ("set", ("duration", {"help": "send this long (default: until interrupted)"})):
        o, over = (o, {}) if isinstance(o, str) else o
        sr.add_argument(*OPTIONS[o][0], **{**OPTIONS[o][1], **over})
    sr.add_argument("--rate", metavar="DEG_S", help="a ramp: DEG + RATE t, in ANGLE_RATE mode")
    sr.add_argument("--period", metavar="SECONDS", help="between frames (default 0.01)")
    sr.add_argument("--once", action="store_true", help="one frame, then exit")
    sr.set_defaults(fn=cmd_send_reference)

    co = _command(
        sub, "console", cmd_console, ("set",),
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

    lt = _command(
        sub, "latency", cmd_latency, ("json", ("plot", {"help": "histograms of the measurements"}),
                                      "verbose", "set"),
        help="benchmark: bridge round trip and loop lateness against the bus's and the "
             "machine's floors",
        description="Measure, in one run: a raw python-can echo round trip over the bench's bus "
                    "(the bus's floor), the bridge's end-to-end latency measured by the rig and its "
                    "own cost, and cyclictest at the same period when rt-tests is installed "
                    "(the machine's floor). Prints figures and ratios, the round-trip ratio with "
                    "its 95 % interval from the blocks. A 5 s run takes about a minute.")
    lt.add_argument("--seconds", default="5", help="each measurement's length (default %(default)s)")
    lt.add_argument("--max-ratio", metavar="R", help="judge the round trip: exit 1 unless the "
                    "bridge's p50 is at most R times the raw echo's (the goal is 1.3; without "
                    "this option the goals are figures, not judged)")
    lt.add_argument("--blocks", default=None,
                    help="interleave the bridge and the raw echo in this many blocks of the "
                         "bridge, each between two of the echo (default: four per second of "
                         "--seconds; each at least 0.1 s). The ratio's 95 %% interval comes "
                         "from the spread between the blocks")

    fm = _command(
        sub, "faults", cmd_faults, (("json", {"help": 'write {"verdict": ..., "rows": [...]}'}),
                                    "set"),
        help="run the fault-injection matrix on the virtual rig",
        description="Inject every fault (bus, rig, processes killed, rig clock drift) and print "
                    "one row each: the fault it must latch, what latched, detection latency, "
                    "heaters off, peak wire temperature, recovery, frames. Exit status 1 if any "
                    "row is not as expected.")
    fm.add_argument("--no-processes", action="store_true",
                    help="skip the rows that run real processes (lock-step rows only)")

    from hil.identify import cli as _id     # argparse only; numpy/scipy load in run_*
    for name, run_fn, add_args, help_, desc in (
            ("identify", _id.run_identify, _id.add_arguments_identify,
             "KP hysteresis weights from measured temperature/strain loops",
             "Fit the KP operator's weights theta_ij >= 0 and linear term m to measured loops "
             "(major loop, reversal curves) by non-negative least squares; write a weights CSV "
             "and the [hysteresis] section that uses it (docs/identify.md)."),
            ("identify-thermal", _id.run_thermal, _id.add_arguments_thermal,
             "a and b of eq. (3) from a heating/cooling record",
             "Fit dT/dt = -a T + b P (exact step, power held between samples) to a record of "
             "time, heater power and wire temperature; standard errors from the least-squares "
             "covariance (docs/identify.md).")):
        add_args(_command(sub, name, run_fn, bench=None, help=help_, description=desc))

    c = _command(
        sub, "compare", cmd_compare, ("json", "set"), bench=None,
        help="several control laws on the same scenarios, offline: one table, overlaid plots",
        description=COMPARE_DESCRIPTION)
    c.add_argument("targets", nargs="+", metavar="BENCH",
                   help="packaged bench, bench file, or scenario family (name or file)")
    c.add_argument("--laws", default="paper,pid,relay",
                   help="comma-separated registered laws (default: %(default)s)")
    c.add_argument("--plots", metavar="DIR", help="write one PNG per scenario into DIR")

    from hil.campaign import cli as _camp     # argparse only; dask/pyarrow load in run
    _camp.add_arguments(_command(
        sub, "campaign", _camp.run, bench=None,
        help="Monte-Carlo draws and sweeps over any bench key, on Dask",
        description="Run one offline simulation per sample of a campaign spec (distributions "
                    "of bench keys, an optional grid) on a local Dask cluster or --scheduler; "
                    "write one Parquet row per sample and print the pass rate, the worst "
                    "samples with the command that reproduces each, and Spearman "
                    "sensitivities (docs/campaign.md). Exit 1 if a sample raised or the "
                    "pass rate is below --min-pass-rate."))

    b = _command(sub, "bench-plant", cmd_bench_plant, ("json", "set"), bench="paper_setpoint",
                 help="benchmark: plant step cost (O(K), full, numpy) and offline real-time factor")
    b.add_argument("--levels", default="20", help="KP grid size K (default %(default)s)")
    b.add_argument("--steps", default="200000", help="plant steps to time (default %(default)s)")

    bl = _command(sub, "benches", cmd_benches, bench=None,
                  help="list the packaged benches, or copy one to start a bench of your own")
    bl.add_argument("--copy", nargs=2, metavar=("NAME", "DEST"),
                    help="copy packaged bench NAME to DEST (a .toml file or a directory), with "
                         "the files it names (KP weights) beside it; never overwrites")
    pa = _command(sub, "path", cmd_path, bench=None,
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
    _command(sub, "schema", cmd_schema, bench=None,
             help="print the bench file's JSON Schema (for editors)")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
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
