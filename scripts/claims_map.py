#!/usr/bin/env python3
"""Where do the paper's claims hold?  Gains tuned per cell and per claim, over the axes
that decide the claims, on the campaign engine (``hil.campaign.engine`` on Dask).

    nice -n 10 .venv/bin/python scripts/claims_map.py --work claims_work \\
        --parquet docs/data/claims_map.parquet --tables docs/data/claims_tables.md \\
        --plots docs/img

Two grids of cells (a cell: a rig and a timing; scripts/claims_search.py):

- the timing grid: loop rate (``--rates``) x actuation delay (``--delays-us``) x the
  encoder's rate-filter corner (``--filters``) x the transformation band sigma
  (``--sigmas``), on one rig (``--timing-rig GAP:A:P_MAX``);
- the rig grid: hysteresis gap (``--gaps``) x cooling rate a (``--coolings``) x heater
  power (``--powers``) x spring (``--stiffness``), at a few timings
  (``--rig-timings RATE:DELAY_US:FILTER:SIGMA,...``).

In every cell and for every claim (``--claims``) a seeded search tunes the gains on the
claim's own figure, nominally and as the worst over rigs a few % off, and checks the best
on the halved plant step and a longer record (scripts/claims_search.py says how).  The
searches of one chain (the delays of one rate, filter and sigma, ascending; the gaps of
one rig-grid column) start from the best of the cell before them; after every search,
``--polish-passes`` passes run each cell's grid neighbours' best in it (a neighbour's
gain set replaces the cell's where its checked figure is lower).  ``--cost`` measures
one simulation per loop rate first and estimates the map's CPU time.

Resumable: each finished search is written to ``--work``/cells/ (a polish pass's to
polish/, polish2/, ...) at once, and a run with the same settings reads those back
instead of running them again (a run with other settings in the same directory is
refused).  Outputs: ``--parquet`` one row per (cell,
claim, nominal / robust) with the figure, the checked figure, whether the claim holds,
the gains, the runs by cause, and the ``sma-hil sim`` command of the best; ``--tables``
the markdown tables of docs/model.md; ``--plots`` the heatmaps and delay budgets
(scripts/claims_report.py).  Prints the verdict first: HELD when every run ran (a claim
failing is a finding; runs the bench refused or that latched a fault are counted by
cause); NOT HELD (exit 1) when a run raised or was lost; exit 2 on bad input.  Needs the
campaign extra (pip install -e '.[campaign]').
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import claims_search as cs  # noqa: E402

FORMAT = 1                         # of the cache files: a change of layout refuses old ones


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def rig_timings(text: str) -> list[tuple]:
    out = []
    for part in text.split(","):
        f = [float(x) for x in part.split(":")]
        if len(f) != 4:
            raise ValueError(f"--rig-timings: {part!r} is not RATE:DELAY_US:FILTER:SIGMA")
        out.append((f[0], f[1] / 1e6, f[2], f[3]))
    return out


def chains_of(args) -> list[tuple[str, list]]:
    """(grid, cells) per chain: the timing grid's delays of one rate, filter and sigma,
    ascending; the rig grid's gaps of one timing, cooling rate, power and spring."""
    g, a, p = (float(x) for x in args.timing_rig.split(":"))
    out = []
    for rate, filt, sig in itertools.product(floats(args.rates), floats(args.filters),
                                             floats(args.sigmas)):
        out.append(("timing", [cs.Cell(rate, d / 1e6, filt, sig, g, a, p, args.timing_ks)
                               for d in sorted(floats(args.delays_us))]))
    for (rate, delay, filt, sig), a_, p_, ks in itertools.product(
            rig_timings(args.rig_timings), floats(args.coolings), floats(args.powers),
            floats(args.stiffness)):
        out.append(("rig", [cs.Cell(rate, delay, filt, sig, gap, a_, p_, ks)
                            for gap in sorted(floats(args.gaps))]))
    return out


def jobs_of(chains, claims_, budget, lib, seed, temp_limit_K):
    """The searches as (key, after, start) in dependency order: each waits for the one
    before it in its chain and starts from its best (``handover``)."""
    jobs, seen = [], set()
    for claim in claims_:
        for _grid, chain in chains:
            prev = None
            for c in chain:
                key = f"{claim}/{c.key}"
                if key not in seen:       # a cell in both grids is searched once
                    seen.add(key)

                    def start(before, c=c, claim=claim):
                        warm = before["handover"] if before else []
                        return cs.search(c, claim, budget, seed, lib, temp_limit_K, warm)
                    jobs.append((key, prev, start))
                prev = key
    return jobs


def neighbours(chains) -> dict:
    """Each cell's neighbours: the cells of its grid one step away along one axis (the
    timing grid: rate, delay, filter, sigma; the rig grid: gap, a, P_max, k_s)."""
    axes = {"timing": ("rate_Hz", "delay_s", "filter_Hz", "sigma_K"),
            "rig": ("gap_K", "a_per_s", "P_W", "k_s")}
    out: dict = {}
    for grid, names in axes.items():
        cells = {c for g, chain in chains if g == grid for c in chain}
        values = {n: sorted({getattr(c, n) for c in cells}) for n in names}
        for c in cells:
            for n in names:
                i = values[n].index(getattr(c, n))
                for j in (i - 1, i + 1):
                    if 0 <= j < len(values[n]):
                        other = dataclasses.replace(c, **{n: values[n][j]})
                        if other in cells:
                            out.setdefault(c, set()).add(other)
    return out


def polish_jobs(chains, claims_, results, temp_limit_K):
    """After every search: each cell runs its neighbours' best (scripts/claims_search.py,
    ``polish``)."""
    near = neighbours(chains)
    jobs, seen = [], set()
    for claim in claims_:
        for _g, chain in chains:
            for c in chain:
                key = f"{claim}/{c.key}"
                if key in seen:
                    continue
                seen.add(key)
                foreign = [(o.key, results[f"{claim}/{o.key}"][kind]["search"])
                           for o in sorted(near.get(c, ()), key=lambda o: o.key)
                           for kind in ("nominal", "robust")]

                def start(_before, c=c, claim=claim, key=key, foreign=foreign):
                    return cs.polish(c, claim, results[key], foreign, temp_limit_K)
                jobs.append((key, None, start))
    return jobs


def settings(args, budget, lib) -> dict:
    """What a cached search must have been made with to be used again."""
    return {"format": FORMAT, "seed": args.seed, "budget": budget.__dict__, "space": cs.SPACE,
            "variants": cs.VARIANTS, "claims": {k: [c.sets, c.long] for k, c in cs.CLAIMS.items()},
            "levels": cs.LEVELS, "library": lib}


def load_cache(cells_dir: Path, want: dict) -> dict:
    out = {}
    for f in sorted(cells_dir.glob("*/*.json")):
        d = json.loads(f.read_text())
        if json.loads(json.dumps(want)) != d.get("settings"):
            raise ValueError(f"{f}: made with other settings (seed, budget, search space or "
                             "scenarios); use another --work directory")
        out[f"{d['claim']}/{d['key']}"] = d
    return out


def write_cache(cells_dir: Path, key: str, result: dict, sets: dict) -> None:
    path = cells_dir / f"{key}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(dict(result, settings=sets), default=_finite))
    os.replace(tmp, path)              # a search interrupted mid-write leaves no half file


def _finite(x):
    raise TypeError(f"not JSON: {x!r}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--claims", default="disturbance,sine_10hz", help="of: "
                    + ", ".join(cs.CLAIMS) + " (default %(default)s)")
    ap.add_argument("--rates", default="1000,2000,5000,10000,20000", help="loop rates [Hz]")
    ap.add_argument("--delays-us", default="0,10,20,50,100,200,500", help="actuation delays [us]")
    ap.add_argument("--filters", default="300,500,2000", help="encoder rate-filter corners [Hz]")
    ap.add_argument("--sigmas", default="3,5", help="transformation band sigma [K]")
    ap.add_argument("--timing-rig", default="4:45:15",
                    help="the timing grid's rig, GAP_K:A_PER_S:P_MAX_W (default %(default)s)")
    ap.add_argument("--timing-ks", type=float, default=3850.0, help="its spring [N/m]")
    ap.add_argument("--gaps", default="2,4,8,14,26", help="rig grid: hysteresis gaps [K]")
    ap.add_argument("--coolings", default="15,45,120", help="rig grid: a [1/s]")
    ap.add_argument("--powers", default="5,15,40", help="rig grid: P_max [W]")
    ap.add_argument("--stiffness", default="3850", help="rig grid: k_s [N/m]")
    ap.add_argument("--rig-timings", default="1000:200:2000:5,10000:50:2000:5,20000:20:2000:5",
                    help="the rig grid's timings RATE_HZ:DELAY_US:FILTER_HZ:SIGMA_K,... "
                    "(default %(default)s)")
    ap.add_argument("--draws", type=int, default=cs.Budget.draws)
    ap.add_argument("--rounds", type=int, default=cs.Budget.rounds)
    ap.add_argument("--per-round", type=int, default=cs.Budget.per_round)
    ap.add_argument("--robust-top", type=int, default=cs.Budget.robust_top)
    ap.add_argument("--robust-rounds", type=int, default=cs.Budget.robust_rounds)
    ap.add_argument("--robust-per-round", type=int, default=cs.Budget.robust_per_round)
    ap.add_argument("--check-top", type=int, default=cs.Budget.check_top)
    ap.add_argument("--polish-passes", type=int, default=2, help="after the searches, passes in "
                    "which every cell runs its neighbours' best (default %(default)s)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default: the cores)")
    ap.add_argument("--work", help="directory of the per-cell results (resumable); required")
    ap.add_argument("--parquet", help="the map's rows; required")
    ap.add_argument("--tables", help="write the markdown tables here")
    ap.add_argument("--plots", help="directory for the heatmaps and delay budgets")
    ap.add_argument("--cost", action="store_true", help="measure one simulation per loop rate "
                    "and claim (the timing grid's rig, the packaged gains; median of 3) and "
                    "estimate the map's CPU time, then stop")
    args = ap.parse_args(argv)
    if args.cost:
        return cost(args)
    if not (args.work and args.parquet):
        ap.error("--work and --parquet are required (or --cost)")
    try:
        import distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        print("claims_map: needs the campaign extra: pip install -e '.[campaign]'", file=sys.stderr)
        return 2
    from campaign_runs import Cluster
    from claims_driver import Driver
    import claims_report as rep
    from drivers.errors import ConfigError
    from hil.bench import benches, config
    t0 = time.perf_counter()
    try:
        claims_ = [c.strip() for c in args.claims.split(",") if c.strip()]
        bad = [c for c in claims_ if c not in cs.CLAIMS]
        if bad or not claims_:
            raise ValueError(f"--claims: {', '.join(bad) or '(none)'} not allowed; allowed: "
                             + ", ".join(cs.CLAIMS))
        for name in ("draws", "rounds", "per_round", "robust_top", "robust_rounds",
                     "robust_per_round", "check_top"):
            if getattr(args, name) < (1 if name in ("robust_top", "check_top") else 0):
                raise ValueError(f"--{name.replace('_', '-')}: {getattr(args, name)} is too small")
        budget = cs.Budget(args.draws, args.rounds, args.per_round, args.robust_top,
                           args.robust_rounds, args.robust_per_round, args.check_top)
        base = config.load(benches.resolve(cs.BENCH))
        lib = cs.library([benches.resolve("paper_setpoint"),
                          benches.resolve("paper_sine_10hz_fast_wire")])
        chains = chains_of(args)
        grids: dict[str, set] = {}
        for grid, chain in chains:
            for c in chain:
                grids.setdefault(c.key, set()).add(grid)
        # every cell's bench is checked before any search runs (with a library gain set)
        for c in {c for _g, chain in chains for c in chain}:
            for claim in claims_:
                config.load(benches.resolve(cs.BENCH), c.sets() + cs.gain_sets(lib[0], c.P_W)
                            + list(cs.CLAIMS[claim].sets))
        jobs = jobs_of(chains, claims_, budget, lib, args.seed, base.thermal.temp_limit_K)
        sets = settings(args, budget, lib)
        if args.polish_passes < 0:
            raise ValueError(f"--polish-passes: {args.polish_passes} is negative")
        cells_dir = Path(args.work) / "cells"
        polish_dirs = [Path(args.work) / ("polish" if i == 0 else f"polish{i + 1}")
                       for i in range(args.polish_passes)]
        caches = [load_cache(d, sets) for d in [cells_dir] + polish_dirs]
    except (ValueError, OSError, KeyError, ConfigError) as err:
        print(f"claims_map: {err}", file=sys.stderr)
        return 2
    results = {}
    stages = [("searches", cells_dir, caches[0], lambda: jobs)] + [
        (f"polish passes ({i + 1} of {len(polish_dirs)})", d, caches[i + 1],
         lambda: polish_jobs(chains, claims_, results, base.thermal.temp_limit_K))
        for i, d in enumerate(polish_dirs)]
    for what, where, have, make in stages:
        these = make()
        todo = sum(1 for k, _a, _s in these if k not in have)
        print(f"claims_map: {len(these)} {what} ({len(these) - todo} on disk), "
              f"budget {budget.__dict__}", file=sys.stderr, flush=True)
        got = {k: have[k] for k, _a, _s in these if k in have}
        if todo:
            t_run, done_n = time.perf_counter(), [0]

            def done(key, result, where=where, got=got, todo=todo, t_run=t_run, done_n=done_n):
                write_cache(where, key, result, sets)
                got[key] = result
                done_n[0] += 1
                el = time.perf_counter() - t_run
                print(f"claims_map: {done_n[0]}/{todo} {key} ({el:.0f} s, ~"
                      f"{el / done_n[0] * (todo - done_n[0]):.0f} s left)", file=sys.stderr, flush=True)
            try:
                with Cluster(args.workers) as cl:
                    Driver(cl.client, cl.workers).run(these, have, done)
            except KeyboardInterrupt:
                print(f"INTERRUPTED: claims map, {done_n[0]} of {todo} {what} written to "
                      f"{where}; the same command continues", flush=True)
                return 130
        results = got                   # each polish pass's records replace the stage before
    rows = rep.rows([results[k] for k, _a, _s in jobs], grids)
    wall = time.perf_counter() - t0
    meta = {"command": " ".join(["scripts/claims_map.py"] + (argv if argv is not None else sys.argv[1:])),
            "settings": json.dumps(sets),
            "wall_s_of_this_invocation": f"{wall:.0f} (searches already on disk are not run again)"}
    rep.write_parquet(args.parquet, rows, meta)
    outputs = [args.parquet, f"{cells_dir}/ ({len(results)} searches)"]
    if args.tables:
        Path(args.tables).write_text(rep.tables(rows, args, meta))
        outputs.append(args.tables)
    if args.plots:
        Path(args.plots).mkdir(parents=True, exist_ok=True)
        outputs += rep.plots(rows, Path(args.plots), args)
    causes: dict[str, int] = {}
    for r in results.values():
        for part in (r["causes"], r.get("polish", {}).get("causes", {})):
            for k, n in part.items():
                causes[k] = causes.get(k, 0) + n
    broken = causes.get("error", 0)
    runs = sum(causes.values())
    print(("HELD" if not broken else "NOT HELD") + f": claims map, {len(results)} searches, "
          f"{runs} runs ({', '.join(f'{k} {n}' for k, n in sorted(causes.items()))})"
          + (f"; {broken} runs raised or were lost" if broken else "") + f"; {wall:.0f} s")
    for claim in claims_:
        for kind in ("nominal", "robust"):
            mine = [r for r in rows if r["claim"] == claim and r["kind"] == kind]
            held = [r for r in mine if r["holds"]]
            best = min(mine, key=lambda r: r["checked"])
            print(f"  {claim:<12} {kind:<8} holds in {len(held)} of {len(mine)} cells; best "
                  f"{best['checked']:.3g} (checked) at {best['key']}")
    print("outputs   " + ", ".join(outputs))
    return 0 if not broken else 1


def cost(args) -> int:
    """The cost of one simulation at each loop rate, for each claim's record, and what
    the map's searches would take on one core at that cost (a search runs about
    ``runs_per_search`` simulations: its draws, rounds, variants and checks; the checks'
    longer records and halved steps cost about twice a nominal run)."""
    import statistics
    from hil.bench import benches
    from hil.campaign import engine
    bench_file, raw = engine.parse_bench(cs.BENCH)
    lib = cs.library([benches.resolve("paper_setpoint")])
    b = cs.Budget(args.draws, args.rounds, args.per_round, args.robust_top, args.robust_rounds,
                  args.robust_per_round, args.check_top)
    variants = len(cs.VARIANTS)
    nominal = 2 + b.draws + b.rounds * b.per_round + 6          # the library, the previous cell's
    checks = b.check_top * 2 + b.check_top * (2 + variants)
    runs = nominal + b.robust_top * variants + b.robust_rounds * b.robust_per_round * (1 + variants)
    g, a, p = (float(x) for x in args.timing_rig.split(":"))
    claims_ = [c.strip() for c in args.claims.split(",") if c.strip()]
    per: dict = {}
    print(f"cost of one simulation (median of 3, wall), {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}:")
    for rate in floats(args.rates):
        cell = cs.Cell(rate, 2e-4, 2000.0, 5.0, g, a, p, args.timing_ks)
        for claim in claims_:
            sets = cell.sets() + cs.gain_sets(lib[0], cell.P_W) + list(cs.CLAIMS[claim].sets)
            engine.run_sample(bench_file, raw, sets)                   # compiled, cached
            w = statistics.median(engine.run_sample(bench_file, raw, sets)["wall_time_s"]
                                  for _ in range(3))
            per[rate, claim] = w
            print(f"  {rate / 1e3:g} kHz  {claim:<12} {w * 1e3:7.1f} ms")
    chains = chains_of(args)
    cells = {c for _g, chain in chains for c in chain}
    total = sum((runs + 2 * checks) * per.get((c.rate_Hz, claim), max(per.values()))
                for c in cells for claim in claims_)
    print(f"estimate: {len(cells)} cells x {len(claims_)} claims, ~{runs + checks} runs a search "
          f"({checks} checks at twice the cost): {total:.0f} s of one core at these costs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
