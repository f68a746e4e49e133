"""Run a campaign's samples in batches on Dask distributed; one result row per sample.

Workers get (bench, [(index, overrides), ...]) and nothing else: the values were drawn by
the client (``sampling``), so a worker cannot change them.  Per batch a worker reads and
parses the bench file once and, per sample, applies the overrides and validates like
``config.load`` (``load_sample``); the KP operator's bounds, most of a design's cost,
are cached per process by ``hil.bench.build.affine_bounds`` while [hysteresis] is unchanged.

A sample never stops the campaign: a value the bench refuses (``ConfigError``: a key's
range, a combination, the design's condition (31)) is recorded as ``status = "invalid"``
with the error; anything else raised, or a batch lost with its worker, as ``"error"``.

Batch size (``batch_size``): about 16 tasks per worker (load balance: the last wave
idles at most ~1/16 of the run; the progress bar moves 16 times per worker), at least
20 samples a task (a task costs ~2 ms of scheduler, transfer and worker bookkeeping on
this 2-core machine, measured with 4000 empty tasks; 20 samples take ~0.1 s today) unless
that would leave workers without work, at most 1000 (a lost worker loses one batch;
rows come back in pieces a client holds easily).
"""
from __future__ import annotations

import copy
import hashlib
import math
import signal
import time
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import ConfigError

TASKS_PER_WORKER, MIN_BATCH, MAX_BATCH = 16, 20, 1000
#: columns that depend on the machine and the load, not on the spec: left out when
#: two campaigns' rows are compared
TIMING_COLUMNS = ("time_load_s", "time_simulate_s", "time_loop_s", "wall_time_s")


def batch_size(rows: int, workers: int) -> int:
    b = math.ceil(rows / (TASKS_PER_WORKER * max(1, workers)))
    floor = min(MIN_BATCH, math.ceil(rows / max(1, workers)))
    return max(1, min(MAX_BATCH, max(b, floor)))


# -- on the worker ----------------------------------------------------------------------
def parse_bench(bench: str) -> tuple[str, dict]:
    """(the bench file on this worker, its parsed TOML)."""
    from hil.bench import benches
    from hil.bench import config
    path = benches.resolve(bench)
    return path, config.read_toml(path)         # a ConfigError names any problem


def load_sample(bench_file: str, raw: dict, overrides):
    """``config.load(bench_file, overrides)`` from an already parsed file
    (``config.from_raw`` on a copy: the same --set rule, validation and path text).  A
    test holds the two equal."""
    from hil.bench import config
    return config.from_raw(copy.deepcopy(raw), bench_file, overrides)


def run_sample(bench_file: str, raw: dict, overrides) -> dict:
    """One sample's result columns (the client adds index and parameters)."""
    from firmware_model.dbc_facts import ControllerFault
    from hil.bench import assembly
    from hil.measure.metrics import SCALARS
    from hil.outcome.verdict import sim_verdict
    row: dict = {"status": "ok", "error": None, "held": False, "reason": None,
                 "failed_check": None, "supervisor_first_fault": None}
    row.update({k: None for k in SCALARS + TIMING_COLUMNS})
    t0 = time.perf_counter()
    try:
        cfg = load_sample(bench_file, raw, overrides)
        t1 = time.perf_counter()
        row["time_load_s"] = t1 - t0
        res = assembly.simulate(cfg)
        row["time_simulate_s"] = time.perf_counter() - t1
        m = res.metrics
        v = sim_verdict(cfg, m, None)
        row.update({k: None if m.get(k) is None else float(m[k]) for k in SCALARS})
        row["time_loop_s"] = float(m["wall_time_s"])
        row["supervisor_first_fault"] = ControllerFault(m["supervisor_first_fault"]).name
        row["held"] = v.held
        if v.held and v.not_judged:     # held, and what was not judged (a shortened scenario)
            row["reason"] = v.not_judged[0]
        if not v.held:
            row["reason"] = v.reasons[0]
            row["failed_check"] = next(c.name for c in v.checks if not c.ok)
    except ConfigError as err:
        row.update(status="invalid", error=f"{err.key}: {err.problem}")
    except Exception as err:          # noqa: BLE001 - recorded, never fatal: that is the contract
        row.update(status="error", error=one_line(err))
    if row["status"] != "ok":
        row["reason"] = f"{row['status']}: {row['error']}"
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def run_batch(bench: str, samples) -> list[dict]:
    """The task a worker runs: ``samples`` is ((index, overrides), ...)."""
    try:
        bench_file, raw = parse_bench(bench)
    except Exception as err:          # noqa: BLE001 - every sample of the batch says why
        msg = one_line(err)
        return [dict(lost_row(msg), index=i) for i, _ in samples]
    return [dict(run_sample(bench_file, raw, ov), index=i) for i, ov in samples]


def worker_identity(bench: str) -> dict:
    """What must match between the client and every worker."""
    try:
        from hil.bench import benches
        digest = hashlib.sha256(Path(benches.resolve(bench)).read_bytes()).hexdigest()
    except Exception as err:          # noqa: BLE001 - reported as the mismatch it is
        digest = f"unreadable: {one_line(err)}"
    return {"sma-hil": sma_hil_version(), "bench_sha256": digest}


def sma_hil_version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("sma-hil")
    except PackageNotFoundError:
        return "not installed as a package"


def one_line(err: BaseException) -> str:
    try:
        text = " ".join(str(err).split())
    except Exception:                 # noqa: BLE001 - an exception whose str() fails still has a type
        text = ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def lost_row(msg: str) -> dict:
    from hil.measure.metrics import SCALARS
    row = {"status": "error", "error": msg, "held": False, "reason": f"error: {msg}",
           "failed_check": None, "supervisor_first_fault": None}
    row.update({k: None for k in SCALARS + TIMING_COLUMNS})
    return row


# -- on the client ----------------------------------------------------------------------
class _Stop:
    """SIGINT/SIGTERM/SIGHUP set a flag the client's loop polls; the handlers are
    restored after."""

    def __init__(self):
        self.signal = None
        self._old = {}

    def __enter__(self):
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            self._old[s] = signal.signal(s, self._set)
        return self

    def _set(self, signum, _frame):
        self.signal = signum

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)


@dataclass
class Outcome:
    rows: list                       # sorted by index; only the samples that finished
    wall_s: float                    # from the first submission to the last result
    workers: int
    batch: int
    tasks: int
    signal: int | None = None        # the run was interrupted by this signal


def check_workers(client, spec, address: str, wait_s: float) -> int:
    """The number of workers, after checking each runs this sma-hil and this bench file."""
    try:
        client.wait_for_workers(1, timeout=wait_s)
    except Exception:                 # noqa: BLE001 - dask raises TimeoutError or its own
        raise ConfigError("--scheduler", address, f"no worker joined within {wait_s:g} s "
                          "(start some with: dask worker " + address + ")") from None
    mine = worker_identity(spec.bench)
    try:
        theirs = client.run(worker_identity, spec.bench)
    except Exception as err:          # noqa: BLE001 - a worker that cannot even answer
        raise ConfigError("--scheduler", address, f"a worker cannot run sma-hil: {one_line(err)}") from None
    for w, ident in theirs.items():
        for k, v in mine.items():
            if ident.get(k) != v:
                raise ConfigError("--scheduler", address, f"worker {w} has {k} {ident.get(k)}, "
                                  f"this machine {v}: workers need the same sma-hil and bench files")
    return len(client.scheduler_info()["workers"])


def execute(spec, client, workers: int, batch: int | None = None, progress: bool = False) -> Outcome:
    """Every sample of ``spec`` on ``client``'s cluster."""
    from distributed import as_completed

    from hil.campaign import sampling
    b = batch or batch_size(spec.rows, workers)
    chunks = [range(i, min(i + b, spec.rows)) for i in range(0, spec.rows, b)]
    rows: dict[int, dict] = {}
    params: dict[int, dict] = {}
    bar = _bar(spec.rows, progress)
    t0 = time.perf_counter()
    futures = {}
    with _Stop() as stop:
        for c in chunks:
            if stop.signal is not None:
                break
            vals = sampling.all_values(spec, c)
            params.update(zip(c, vals))
            work = tuple((i, tuple(sampling.overrides(spec, v))) for i, v in zip(c, vals))
            futures[client.submit(run_batch, spec.bench, work, pure=False)] = c
        ac = as_completed(futures)
        while not ac.is_empty() and stop.signal is None:
            done = ac.next_batch(block=False)
            if not done:
                time.sleep(0.05)
                continue
            for fut in done:
                if fut.status != "finished" and stop.signal is not None:
                    continue          # lost to the interrupt (a Ctrl-C reaches the workers too)
                c = futures.pop(fut)  # dropping the future frees its result on the worker
                for r in _results(fut, c):
                    rows[r["index"]] = r
                bar.update(len(c))
        if stop.signal is not None:
            client.cancel(list(futures))
    bar.close()
    wall = time.perf_counter() - t0
    out = [_full_row(spec, params[i], rows[i]) for i in sorted(rows)]
    return Outcome(out, wall, workers, b, len(chunks), stop.signal)


def _results(fut, indices) -> list[dict]:
    if fut.status == "finished":
        return fut.result()
    try:
        exc = fut.exception()
    except Exception as err:          # noqa: BLE001 - a cancelled future has no exception
        exc = err
    msg = "batch lost: " + one_line(exc)
    return [dict(lost_row(msg), index=i) for i in indices]


def _full_row(spec, vals: dict, res: dict) -> dict:
    g, d = divmod(res["index"], spec.draws)
    return {"index": res["index"], "seed": spec.seed, "grid_point": g, "draw": d, **vals,
            **{k: v for k, v in res.items() if k != "index"}}


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _bar(total: int, show: bool):
    if not show:
        return _NoBar()
    from tqdm import tqdm
    return tqdm(total=total, unit="sample", desc="campaign", smoothing=0.1, dynamic_ncols=True)
