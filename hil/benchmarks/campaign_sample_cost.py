"""Where one campaign sample's time goes, in one process (no Dask): what a worker does
per sample, piece by piece, so what remains after a faster simulator is visible.

    .venv/bin/python -m hil.benchmarks.campaign_sample_cost [BENCH] [--n 200]

Rows: config.load (read + parse + validate) against the campaign's load from an already
parsed file; the design (build.law_design) with the affine-bounds cache cold and warm; the
pieces of the simulation outside its loop; the loop itself; the verdict.  Medians in ms.
"""
from __future__ import annotations

import argparse
import statistics
import time

from hil.bench import benches, build, config
from hil.bench import assembly
from hil.runtime import offline
from hil.campaign import engine
from hil.measure.series import SeriesBuffer
from hil.outcome.verdict import sim_verdict


def med(fn, n: int) -> float:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("bench", nargs="?", default="paper_setpoint")
    ap.add_argument("--n", type=int, default=200)
    a = ap.parse_args()
    path = benches.resolve(a.bench)
    sets = ["thermal.cooling_rate_per_s=14.5", "heater.max_power_W=5.2", "plant.contraction_force_N=24.0"]
    bench_file, raw = engine.parse_bench(a.bench)
    cfg = config.load(path, sets)
    res = assembly.simulate(cfg)                      # numba: load the compiled code once
    rows = {
        "config.load (read, parse, validate)": med(lambda: config.load(path, sets), a.n),
        "campaign load (parsed once per batch)": med(lambda: engine.load_sample(bench_file, raw, sets), a.n),
        "design, bounds cache cold": med(lambda: (build.forget_operator_facts(), build.law_design(cfg)),
                                         max(10, a.n // 10)),
        "design, bounds cache warm": med(lambda: build.law_design(cfg), a.n),
        "plant + encoder + supervisor": med(lambda: (build.plant(cfg), build.encoder(cfg, 1e-3),
                                                     build.supervisor(cfg)), a.n),
        "series buffer (DEFAULT_CAPACITY rows)": med(lambda: SeriesBuffer(offline.COLUMNS), a.n),
        "simulate, whole (cache warm)": med(lambda: assembly.simulate(cfg), a.n),
        "verdict": med(lambda: sim_verdict(cfg, res.metrics, None), a.n),
    }
    loop = statistics.median(assembly.simulate(cfg).metrics["wall_time_s"] for _ in range(20)) * 1e3
    rows["simulate's loop (metrics wall_time_s)"] = loop
    w = max(map(len, rows))
    print(f"one sample of {a.bench} ({cfg.scenario.duration_s:g} s simulated), medians of {a.n}:")
    for k, v in rows.items():
        print(f"  {k:<{w}}  {v:8.3f} ms")


if __name__ == "__main__":
    main()
