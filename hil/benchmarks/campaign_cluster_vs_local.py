"""A campaign on a separately started Dask cluster against the same campaign run locally.

Starts ``dask scheduler`` (a free port from the kernel, written to a scheduler file)
and N ``dask worker`` processes (one thread each) on 127.0.0.1, each in its own process
group; runs ``sma-hil campaign SPEC --scheduler ...`` and ``sma-hil campaign SPEC
--workers N``; compares the two Parquet files row for row (timing columns excluded);
prints both wall times; tears every group down (also on failure or Ctrl-C).

    .venv/bin/python -m hil.benchmarks.campaign_cluster_vs_local \
        paper_10k --samples 1000 --workers 2 --out /tmp/cmp

Exit status 0 when the rows are identical, 1 when they differ.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def start(args, log: Path) -> subprocess.Popen:
    with open(log, "w") as f:
        return subprocess.Popen([str(a) for a in args], stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)


def alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def stop(procs) -> None:
    for p in procs:
        if alive(p.pid):
            os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + 10
    for p in procs:
        while alive(p.pid) and time.monotonic() < deadline:
            p.poll()
            time.sleep(0.05)
        if alive(p.pid):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def campaign(spec: str, out: Path, name: str, *extra) -> float:
    t0 = time.perf_counter()
    r = subprocess.run([BIN / "sma-hil", "campaign", spec, "--parquet", out / f"{name}.parquet",
                        "--json", out / f"{name}.json", "--no-progress", *extra],
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    print(f"--- {name}: exit {r.returncode}, {wall:.1f} s for the whole command")
    print("\n".join(r.stdout.splitlines()[:5]))
    if r.returncode not in (0, 1):
        sys.exit(r.stderr)
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec")
    ap.add_argument("--samples", default="1000")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="campaign-cmp")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    procs = []
    try:
        info = out / "scheduler.json"
        info.unlink(missing_ok=True)
        procs.append(start([BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                            "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
                            "--scheduler-file", info], out / "scheduler.log"))
        while not (info.exists() and info.read_text().strip()):
            if procs[0].poll() is not None:
                sys.exit((out / "scheduler.log").read_text())
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        for i in range(a.workers):
            procs.append(start([BIN / "dask", "worker", address, "--host", "127.0.0.1",
                                "--nthreads", "1", "--no-dashboard", "--death-timeout", "60",
                                "--local-directory", out / f"w{i}"], out / f"worker{i}.log"))
        from distributed import Client
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(a.workers, timeout=120)
        print(f"scheduler {address}, {a.workers} workers")
        campaign(a.spec, out, "cluster", "--samples", a.samples, "--scheduler", address)
    finally:
        stop(procs)
    campaign(a.spec, out, "local", "--samples", a.samples, "--workers", str(a.workers))

    import pyarrow.parquet as pq
    from hil.campaign.engine import TIMING_COLUMNS
    x, y = (pq.read_table(out / f"{n}.parquet").drop_columns(list(TIMING_COLUMNS))
            for n in ("cluster", "local"))
    rows_x, rows_y = x.to_pylist(), y.to_pylist()
    diff = [i for i, (r, s) in enumerate(zip(rows_x, rows_y)) if r != s]
    same = x.schema.equals(y.schema) and len(rows_x) == len(rows_y) and not diff
    print(f"rows: cluster {len(rows_x)}, local {len(rows_y)}; columns compared {x.num_columns} "
          f"(timing excluded); identical: {same}" + (f"; first differing row {diff[0]}" if diff else ""))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
