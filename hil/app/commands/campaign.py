"""``sma-hil campaign SPEC.toml``: parse, validate, run on Dask, write, print.

Only argparse at import time (the parser is built for every ``sma-hil`` call); numpy,
dask and pyarrow are imported inside ``run``.

Exit status: 0 the campaign held: every sample ran or was refused by the bench's own
validation (``invalid``: a drawn value outside a key's range, a design that fails
condition (31)), and the pass rate is at least ``--min-pass-rate`` when given; the pass
rate itself is a figure, not a verdict, unless that option asks.  1: a sample raised
(anything but the bench's ConfigError, or a batch lost with its worker), or the pass
rate is below ``--min-pass-rate``.  2: bad input (spec, options, outputs, missing
dependencies, an unreachable scheduler or mismatched workers), before any sample runs.
130/143: interrupted (the samples that finished are still written).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from drivers.errors import ConfigError
from hil.app import options as o

WAIT_WORKERS_S = 60.0
FRACTION = o.number(0.0, 1.0, lo_open=False, what="a fraction", note=" (0.95 means 95 %)")


def add_parser(sub) -> None:
    add_arguments(o.command(
        sub, "campaign", run, bench=None,
        help="Monte-Carlo draws and sweeps over any bench key, on Dask",
        description="Run one offline simulation per sample of a campaign spec (distributions "
                    "of bench keys, an optional grid) on a local Dask cluster or --scheduler; "
                    "write one Parquet row per sample and print the pass rate, the worst "
                    "samples with the command that reproduces each, and Spearman "
                    "sensitivities (docs/campaign.md). Exit 1 if a sample raised or the "
                    "pass rate is below --min-pass-rate."))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC", help="the campaign spec: a packaged one by name "
                   "(sma-hil path spec lists them) or a TOML file (docs/campaign.md)")
    p.add_argument("--parquet", metavar="PATH",
                   help="the results, one row per sample (default: SPEC's name .parquet, here)")
    p.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    p.add_argument("--plots", metavar="DIR", help="write histograms, scatter plots and a grid "
                   "heatmap (PNG) into DIR (created if missing)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=o.integer(1, 4096), metavar="N",
                       help="local worker processes, one thread each (default: the cores)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="use a running Dask scheduler, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--batch-size", type=o.integer(1, 100_000), metavar="N",
                   help="samples per task (default: about 16 tasks per worker, 20 to 1000 "
                        "samples each)")
    p.add_argument("--samples", type=o.integer(0, 1_000_000), metavar="N",
                   help="replace the spec's sample count (a quick trial of a spec)")
    p.add_argument("--min-pass-rate", type=FRACTION, metavar="FRACTION",
                   help="exit 1 unless at least this fraction of samples held the acceptance")
    p.add_argument("--wait-workers", type=o.integer(0, 3600), default=int(WAIT_WORKERS_S),
                   metavar="SECONDS", help="with --scheduler: wait this long for a first "
                   "worker (default: %(default)s)")
    bar = p.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="show a progress bar on stderr (default: when stderr is a terminal)")
    bar.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override one bench value for every sample (TOML syntax); repeatable")


def missing_modules() -> list[str]:
    """The requirements whose modules do not import."""
    import importlib.util
    from hil.campaign import MODULES
    out = []
    for mod, req in MODULES.items():
        try:
            found = importlib.util.find_spec(mod) is not None
        except (ImportError, ValueError):
            found = False
        if not found and req not in out:
            out.append(req)
    return out


def _check_outputs(args) -> None:
    from hil.outcome.outputs import check, check_dir
    check("--parquet", args.parquet, "parquet")
    check("--json", args.json, "json")
    check_dir("--plots", args.plots)


def _cluster(args):
    """(client, close, workers, startup_s)."""
    import logging

    from distributed import Client, LocalCluster
    t0 = time.perf_counter()
    if args.scheduler:
        try:
            client = Client(args.scheduler, timeout="10s")
        except Exception as err:          # noqa: BLE001 - dask raises OSError, TimeoutError, ...
            from hil.campaign.engine import one_line
            raise ConfigError("--scheduler", args.scheduler, f"cannot connect: {one_line(err)}") from None
        return client, client.close, None, time.perf_counter() - t0
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    n = args.workers or cores or 1
    # processes, one thread each: a sample is mostly Python (load, design, figures) around
    # its compiled loop, and holds the GIL.  The scheduler's HTTP routes on a free
    # loopback port: never a clash with a cluster on 8787
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0",
                           silence_logs=logging.ERROR)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()
    return client, close, n, time.perf_counter() - t0


def run(args) -> int:
    missing = missing_modules()
    if missing:
        raise ConfigError("sma-hil campaign", "dependencies", "not installed: "
                          + ", ".join(missing) + "; install them with: pip install "
                          "'sma-hil[campaign]' (or: pip install " + " ".join(
                              f"'{m}'" if "[" in m else m for m in missing) + ")")
    from hil.bench import benches, config
    from hil.campaign import spec as spec_mod
    args.spec = benches.resolve_spec(args.spec)
    spec = spec_mod.load(args.spec, args.set or (), args.samples)
    if args.parquet is None:
        args.parquet = Path(args.spec).stem + ".parquet"
    _check_outputs(args)
    acceptance = config.load(spec.bench_file, spec.sets).acceptance

    from hil.campaign import engine, results, sampling, summary
    client, close, workers, startup = _cluster(args)
    try:
        if args.scheduler:
            workers = engine.check_workers(client, spec, args.scheduler, args.wait_workers)
        progress = sys.stderr.isatty() if args.progress is None else args.progress
        out = engine.execute(spec, client, workers, args.batch_size, progress)
    finally:
        close()

    cols = results.columns(spec, out.rows)
    timing = {"wall_s": out.wall_s, "startup_s": startup, "workers": out.workers,
              "batch": out.batch, "tasks": out.tasks,
              "cluster": args.scheduler or f"LocalCluster({out.workers} processes)"}
    s = summary.compute(spec, cols, acceptance,
                        lambda i: sampling.command(spec, sampling.values(spec, i)),
                        timing, args.min_pass_rate, out.signal)
    outputs = [p for p in (args.parquet, args.json, args.plots) if p]
    s["outputs"] = outputs

    def plots():
        from hil.campaign import plots
        s["plots"] = plots.write(args.plots, spec, cols, acceptance)

    def json():
        from hil.outcome.report import write_json
        write_json(args.json, s)
    from hil.outcome import report, verdict as vd
    writers = [w for w in (("--parquet", args.parquet, lambda: results.write(args.parquet, spec, out.rows)),
                           ("--plots", args.plots, plots), ("--json", args.json, json)) if w[1]]
    status = vd.exit_status(out.signal, None) if out.signal is not None else \
        vd.EXIT_HELD if s["verdict"]["held"] else vd.EXIT_NOT_HELD
    # the verdict first, then the files (hil/outcome/report.py, deliver)
    return report.deliver([*summary.lines(s, outputs), "", summary.tables(s, spec.keys)],
                          writers, status)
