"""What every command of ``sma-hil`` shares: the parser that says a usage error in one
line (exit 2), the options several commands take, the converters that check a value as
it is parsed, the bench a command names loaded and checked, its output paths checked.

A value is converted and checked by its option's ``type=`` (:func:`number`,
:func:`integer`): a bad one is argparse's usage error, one line, exit 2, before any
work.  No abbreviations (``allow_abbrev=False`` on every parser): ``--out`` is refused,
never taken for ``--output-col``.  Only argparse and the standard library here: the
parser is built for every call, so nothing heavy is imported (``sma-hil --help``).
"""
from __future__ import annotations

import argparse
import math

from drivers.errors import ConfigError

SET_HELP = ("override one bench value before validation, VALUE in TOML syntax "
            "(e.g. --set rig.command_timeout_s=0.1); repeatable")
BENCH_HELP = ("bench: a packaged bench by name (sma-hil benches lists them) or a TOML file "
              "(default: %(default)s)")
SCENARIO_S = (0.0, 1e6)      # --duration as scenario.duration_s: that key's own bounds
OWN_S = (0.0, 1e7)           # --duration of a process that runs until stopped


class Parser(argparse.ArgumentParser):
    """argparse, with usage errors on one line (exit 2) like every other bad input, and
    no abbreviated options."""

    def __init__(self, *args, **kw):
        kw["allow_abbrev"] = False
        super().__init__(*args, **kw)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def number(lo: float, hi: float, lo_open: bool = True, what: str = "a finite number",
           note: str = ""):
    """A ``type=`` converter: a finite number in (lo, hi] (``lo_open=False``: [lo, hi])."""
    def convert(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
            raise argparse.ArgumentTypeError(
                f"{text}: {what} in {'(' if lo_open else '['}{lo:g}, {hi:g}] is allowed{note}")
        return v
    return convert


def integer(lo: int, hi: int):
    """A ``type=`` converter: an integer in [lo, hi]."""
    def convert(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text}: an integer in [{lo:g}, {hi:g}] is allowed")
        return v
    return convert


def real(text: str) -> float:
    """A ``type=`` converter: any number (its range is the command's to judge)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


# options several commands share: flags, then argparse's keywords (help may be overridden)
OPTIONS = {
    "set": (("--set",), dict(action="append", metavar="SECTION.KEY=VALUE", help=SET_HELP)),
    "json": (("--json",), dict(metavar="PATH", help="write every figure and the verdict as JSON")),
    "plot": (("--plot",), dict(metavar="PATH", help="write a figure (PNG/PDF/SVG by suffix)")),
    "duration": (("--duration",), dict(metavar="SECONDS", type=number(*SCENARIO_S),
                                       help="override scenario.duration_s")),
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
# the --duration of a process that runs until it is stopped (rig, controller, sender)
OWN_DURATION = {"type": number(*OWN_S)}


def command(sub, name: str, main, options=(), bench: str | None = "virtual_rig", **kw):
    """A subcommand's parser, with its bench argument and the shared ``options`` (a name,
    or a (name, {overrides}) pair); ``main(args)`` runs it."""
    p = sub.add_parser(name, **kw)
    if bench is not None:
        p.add_argument("bench", nargs="?", default=bench, help=BENCH_HELP)
    add_options(p, options)
    p.set_defaults(fn=main)
    return p


def add_options(p, options) -> None:
    for o in options:
        o, over = (o, {}) if isinstance(o, str) else o
        flags, spec = OPTIONS[o]
        p.add_argument(*flags, **{**spec, **over})


# -- what a command does first ------------------------------------------------------------
def overrides(args, scenario_duration: bool = False) -> list[str]:
    """The ``--set`` overrides, and ``--duration`` as scenario.duration_s when it is that."""
    out = list(getattr(args, "set", None) or ())
    if scenario_duration and getattr(args, "duration", None) is not None:
        out.append(f"scenario.duration_s={args.duration!r}")
    return out


def load_bench(args, realtime: bool = False, scenario_duration: bool = False,
               starts_rig: bool = False):
    """The bench the command names, loaded and checked for what will run: (path, config).
    A command that starts the C rig has its firmware built (or found) here, before any
    work: a build that fails is exit 2."""
    from hil.bench import benches, checks, config
    bench = benches.resolve(args.bench)
    cfg = config.load(bench, overrides(args, scenario_duration))
    if realtime:
        checks.check_realtime(cfg)
        _check_bus_dir(cfg)
    if starts_rig and cfg.rig.implementation == "c-sil":
        from hil.sil import firmware
        firmware.binary(quiet=getattr(args, "quiet", False))
    return bench, cfg


def _check_bus_dir(cfg) -> None:
    """sma_local's runtime directory, before any work: refused is bad input (exit 2)."""
    if cfg.bus.interface != "sma_local":
        return
    from drivers.transports.local_dir import RefusedDirectory, check_runtime_dir
    try:
        check_runtime_dir()
    except RefusedDirectory as err:
        raise ConfigError("sma_local", "runtime directory",
                          str(err).removeprefix("sma_local: ")) from None


def check_outputs(args, **kinds) -> None:
    """Each output path option (``json="json"``: the option and its kind), before any work."""
    from hil.outcome.outputs import check
    for opt, kind in kinds.items():
        check("--" + opt.replace("_", "-"), getattr(args, opt, None), kind)


def scenario_reference(cfg, command: str) -> None:
    """``sim`` and ``run`` play and judge the bench's scenario: a bus reference is not it."""
    if cfg.reference.source != "scenario":
        raise ConfigError(cfg.path, "reference.source", f'"bus": sma-hil {command} plays and '
                          'judges the bench\'s scenario; a reference from the bus is for sma-hil '
                          'console and sma-hil controller (or set reference.source = "scenario")')
