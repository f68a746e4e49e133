"""The commands behind ``sma-hil``'s parser (hil/app/cli.py): validate the options like
the bench file, load the bench, hand over to the command's own module.

Each function imports its command's module only when it runs, so building the parser
(``sma-hil --help``) imports nothing heavy.
"""
from __future__ import annotations

import math

from drivers.errors import ConfigError


def _number(text: str, option: str, lo: float, hi: float, lo_open: bool = True,
            integer: bool = False):
    try:
        v = int(text) if integer else float(text)
    except ValueError:
        v = math.nan
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise ConfigError(option, text, f"{kind} in {'(' if lo_open else '['}{lo:g}, {hi:g}] "
                          "is allowed")
    return v


def _overrides(args) -> list[str]:
    out = list(getattr(args, "set", None) or ())
    if getattr(args, "duration", None) is not None:
        # validated like the file: scenario.duration_s's own bounds apply
        d = _number(args.duration, "--duration", 0.0, 1e6)
        out.append(f"scenario.duration_s={d!r}")
    return out


def _load(args, realtime: bool = False):
    from hil.bench import benches, checks, config
    bench = benches.resolve(args.bench)
    cfg = config.load(bench, _overrides(args))
    if realtime:
        checks.check_realtime(cfg)
        _check_bus_dir(cfg)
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


def _outputs(args, **kinds) -> None:
    from hil.app.outputs import check
    for opt, kind in kinds.items():
        check("--" + opt.replace("_", "-"), getattr(args, opt, None), kind)


# -- commands ---------------------------------------------------------------------------
def _scenario_reference(cfg, command: str) -> None:
    """``sim`` and ``run`` play and judge the bench's scenario: a bus reference is not it."""
    if cfg.reference.source != "scenario":
        raise ConfigError(cfg.path, "reference.source", f'"bus": sma-hil {command} plays and '
                          'judges the bench\'s scenario; a reference from the bus is for sma-hil '
                          'console and sma-hil controller (or set reference.source = "scenario")')


def cmd_sim(args) -> int:
    _outputs(args, json="json", csv="csv", plot="plot")
    bench, cfg = _load(args)
    _scenario_reference(cfg, "sim")
    from hil.app import sim_cmd
    return sim_cmd.cmd_sim(args, cfg, bench)


def cmd_run(args) -> int:
    _outputs(args, json="json", plot="plot", trace="trace")
    args.rig_wait_s = _number(args.rig_wait_s, "--rig-wait-s", 0.0, 3600.0)
    if args.max_overrun_pct is not None:
        args.max_overrun_pct = _number(args.max_overrun_pct, "--max-overrun-pct", 0.0, 100.0, False)
    args.max_rss_growth_MB = _number(args.max_rss_growth_MB, "--max-rss-growth-MB", 0.0, 1e6, False)
    bench, cfg = _load(args, realtime=True)
    _scenario_reference(cfg, "run")
    from hil.app import run
    return run.cmd_run(args, cfg, bench)


def cmd_rig(args) -> int:
    _outputs(args, json="json", series="series")
    if args.exit_when_silent is not None:
        args.exit_when_silent = _number(args.exit_when_silent, "--exit-when-silent", 0.0, 1e6)
    dur, args.duration = args.duration, None      # the rig's --duration is its own, not the scenario's
    bench, cfg = _load(args, realtime=True)
    args.duration = None if dur is None else _number(dur, "--duration", 0.0, 1e7)
    from hil.app import rig_cmd
    return rig_cmd.cmd_rig(args, cfg, bench)


def cmd_controller(args) -> int:
    _outputs(args, json="json")
    args.rig_wait_s = _number(args.rig_wait_s, "--rig-wait-s", 0.0, 1e6)
    dur, args.duration = args.duration, None      # its own --duration, like the rig's
    bench, cfg = _load(args, realtime=True)
    args.duration = None if dur is None else _number(dur, "--duration", 0.0, 1e7)
    from hil.app import controller_cmd
    return controller_cmd.cmd_controller(args, cfg, bench)


def cmd_send_reference(args) -> int:
    args.deg = _number(args.deg, "DEG", -90.0, 90.0, lo_open=False)
    args.rate = None if args.rate is None else _number(args.rate, "--rate", -1e5, 1e5, False)
    args.period = None if args.period is None else _number(args.period, "--period", 0.0, 10.0)
    dur, args.duration = args.duration, None
    bench, cfg = _load(args)
    args.duration = None if dur is None else _number(dur, "--duration", 0.0, 1e7)
    if args.once and (args.period is not None or args.duration is not None):
        raise ConfigError("command line", "--once", "sends one frame: --period and --duration "
                          "are for periodic sending")
    from hil.app import send_reference
    send_reference.check_request(cfg, args.deg, args.rate or 0.0, args.period)
    return send_reference.run(args, cfg, bench)


def cmd_console(args) -> int:
    from hil.app.outputs import check_dir
    check_dir("--record-dir", args.record_dir, create=False)
    args.set = [*(args.set or ()), 'reference.source="bus"']   # the console's controller
    bench, cfg = _load(args, realtime=True)
    from hil.bench import build
    build.law_design(cfg)                          # the design's checks: before any process starts
    from hil.console import command           # imports textual; says how to install it
    return command.run(args, cfg, bench)


def cmd_latency(args) -> int:
    _outputs(args, json="json", plot="plot")
    args.seconds = _number(args.seconds, "--seconds", 0.0, 3600.0)
    if args.max_ratio is not None:
        args.max_ratio = _number(args.max_ratio, "--max-ratio", 0.0, 1e3)
    from hil.app import latency
    args.blocks = latency.blocks_for(args.seconds, None if args.blocks is None else _number(
        args.blocks, "--blocks", 1, 36000, lo_open=False, integer=True))
    bench, cfg = _load(args, realtime=True)
    return latency.run(args, cfg, bench)


def cmd_faults(args) -> int:
    _outputs(args, json="json")
    bench, cfg = _load(args, realtime=True)
    from hil.app import faults_cmd
    return faults_cmd.run(args, cfg, bench)


def cmd_compare(args) -> int:
    _outputs(args, json="json")
    from hil.app import compare
    compare.check_plot_dir(args.plots)
    laws = compare.parse_laws(args.laws)
    case_list = compare.cases(args.targets)
    extra = _overrides(args)
    compare.validate(case_list, laws, extra)
    return compare.cmd_compare(args, laws, case_list, extra)


def cmd_bench_plant(args) -> int:
    _outputs(args, json="json")
    args.steps = _number(args.steps, "--steps", 1000, 1e8, False, integer=True)
    args.levels = _number(args.levels, "--levels", 2, 200, False, integer=True)
    args.set = [*(args.set or ()), f"hysteresis.levels={args.levels}"]
    bench, cfg = _load(args)
    from hil.app import bench_plant
    return bench_plant.run(args, cfg, bench)


def cmd_schema(args) -> int:
    import json
    from hil.bench.schema import json_schema
    print(json.dumps(json_schema(), indent=2))
    return 0


def cmd_path(args) -> int:
    from hil.bench import benches
    print(benches.where(args.kind, args.name))
    return 0


def cmd_benches(args) -> int:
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
