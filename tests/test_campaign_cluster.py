"""A campaign on a separately started cluster gives the local run's rows.

``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, each in its own
process group (torn down by group, checked gone, even when the test fails).  The
scheduler takes a free port from the kernel (``--port 0``) and says which in its
scheduler file, so there is no race for a port; workers pick their own the same way.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hil.app import cli
from hil.campaign import engine

DASK = Path(sys.executable).parent / "dask"
SPEC = """
bench = "paper_setpoint"
samples = 40
seed = 12
set = ["scenario.duration_s=0.2"]
[vary."thermal.cooling_rate_per_s"]
dist = "normal"
mean = 15.0
sd = 1.5
[vary."heater.max_power_W"]
dist = "normal"
mean = 5.0
sd = 0.5
[vary."plant.contraction_force_N"]
dist = "uniform"
low = 20.0
high = 30.0
"""


def _start(args, log: Path) -> subprocess.Popen:
    f = open(log, "w")
    try:
        return subprocess.Popen([str(a) for a in args], stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)     # its own group: torn down whole
    finally:
        f.close()


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stop(procs) -> list[int]:
    """SIGTERM each group, SIGKILL what is left after 10 s; the groups still alive."""
    for p in procs:
        if _group_alive(p.pid):
            os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + 10
    for p in procs:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        while _group_alive(p.pid) and time.monotonic() < deadline:
            time.sleep(0.05)                # a nanny's worker child leaves after its parent
        if _group_alive(p.pid):
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)
    time.sleep(0.2)
    return [p.pid for p in procs if _group_alive(p.pid)]


@pytest.fixture
def scheduler(tmp_path):
    if not DASK.exists():
        pytest.skip(f"no dask command next to {sys.executable}")
    procs, logs = [], []
    try:
        info = tmp_path / "scheduler.json"
        logs.append(tmp_path / "scheduler.log")
        procs.append(_start([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                             "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
                             "--scheduler-file", info,
                             "--idle-timeout", "300"], logs[-1]))      # a backstop, never reached
        deadline = time.monotonic() + 60
        while not (info.exists() and info.read_text().strip()):
            assert procs[0].poll() is None and time.monotonic() < deadline, logs[0].read_text()
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        for i in range(2):
            logs.append(tmp_path / f"worker{i}.log")
            procs.append(_start([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                 "--no-dashboard", "--name", f"w{i}", "--death-timeout", "60",
                                 "--local-directory", tmp_path / f"w{i}"], logs[-1]))
        from distributed import Client
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
        yield address
    finally:
        left = _stop(procs)
        assert not left, f"process groups still alive: {left}; logs: " + \
            "\n".join(p.read_text()[-2000:] for p in logs if p.exists())


def _run(tmp: Path, name: str, *extra) -> tuple[int, dict]:
    import contextlib
    import io
    spec = tmp / "spec.toml"
    spec.write_text(textwrap.dedent(SPEC))
    with contextlib.redirect_stdout(io.StringIO()):
        rc = cli.main(["campaign", str(spec), "--parquet", str(tmp / f"{name}.parquet"),
                       "--json", str(tmp / f"{name}.json"), *extra])
    return rc, json.loads((tmp / f"{name}.json").read_text())


def test_a_separate_scheduler_and_two_workers_give_the_local_rows(scheduler, tmp_path):
    import pyarrow.parquet as pq
    rc_c, s_c = _run(tmp_path, "cluster", "--scheduler", scheduler)
    rc_l, s_l = _run(tmp_path, "local", "--workers", "2")
    assert rc_c == rc_l == 0
    assert s_c["timing"]["cluster"] == scheduler and s_c["timing"]["workers"] == 2
    drop = list(engine.TIMING_COLUMNS)
    a = pq.read_table(tmp_path / "cluster.parquet").drop_columns(drop)
    b = pq.read_table(tmp_path / "local.parquet").drop_columns(drop)
    assert a.schema.equals(b.schema) and a.num_rows == b.num_rows == 40
    for i, (x, y) in enumerate(zip(a.to_pylist(), b.to_pylist())):
        assert x == y, f"row {i} differs"
    assert s_c["ran"] == 40 and s_c["pass_rate"] == s_l["pass_rate"]
