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
one rig-grid column) start from the best of the cell before them.

Resumable: each finished search is written to ``--work``/cells/ at once, and a run with
the same settings reads those back instead of running them again (a run with other
settings in the same directory is refused).  Outputs: ``--parquet`` one row per (cell,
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
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default: the cores)")
    ap.add_argument("--work", required=True, help="directory of the per-cell results (resumable)")
    ap.add_argument("--parquet", required=True)
    ap.add_argument("--tables", help="write the markdown tables here")
    ap.add_argument("--plots", help="directory for the heatmaps and delay budgets")
    args = ap.parse_args(argv)
    try:
        import distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        print("claims_map: needs the campaign extra: pip install -e '.[campaign]'", file=sys.stderr)
        return 2
    from campaign_runs import Cluster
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
        cells_dir = Path(args.work) / "cells"
        cached = load_cache(cells_dir, sets)
    except (ValueError, OSError, KeyError, ConfigError) as err:
        print(f"claims_map: {err}", file=sys.stderr)
        return 2
    todo = sum(1 for k, _a, _s in jobs if k not in cached)
    print(f"claims_map: {len(jobs)} searches ({len(jobs) - todo} on disk), "
          f"budget {budget.__dict__}", file=sys.stderr, flush=True)
    results = {k: cached[k] for k, _a, _s in jobs if k in cached}
    if todo:
        t_run = time.perf_counter()
        done_n = [0]

        def done(key, result):
            write_cache(cells_dir, key, result, sets)
            results[key] = result
            done_n[0] += 1
            el = time.perf_counter() - t_run
            print(f"claims_map: {done_n[0]}/{todo} {key} ({el:.0f} s, "
                  f"~{el / done_n[0] * (todo - done_n[0]):.0f} s left)", file=sys.stderr, flush=True)
        try:
            with Cluster(args.workers) as cl:
                cs.Driver(cl.client, cl.workers).run(jobs, cached, done)
        except KeyboardInterrupt:
            print(f"INTERRUPTED: claims map, {done_n[0]} of {todo} searches written to "
                  f"{cells_dir}; the same command continues", flush=True)
            return 130
    rows = rep.rows([results[k] for k, _a, _s in jobs], grids)
    wall = time.perf_counter() - t0
    meta = {"command": " ".join(["scripts/claims_map.py"] + (argv if argv is not None else sys.argv[1:])),
            "settings": json.dumps(sets), "wall_s_this_run": f"{wall:.0f}"}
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
        for k, n in r["causes"].items():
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


if __name__ == "__main__":
    sys.exit(main())
