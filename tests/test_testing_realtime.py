"""The real-time bench (hil.testing.realtime): the rig and the controller as processes of
the test on a private sma_local channel, faults through the rig's control channel, and
nothing left behind, even when the test process is killed.  Bounds are generous; the
loop's timeouts are the ones the soak and the drift rows use on this shared machine
(docs/realtime.md: its stalls would latch the default 20 ms ones)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers.transports.local_dir import runtime_dir, unique_channel
from hil.app.fault_process import DRIFT_SETTINGS
from hil.runtime.rigproc import RigProcess, RunDir
from hil.testing.spec import BenchError
from tests.helpers.procs import running

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "bench_configs" / "virtual_rig.toml"




def gone_within(pids, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if not any(running(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def test_a_bench_runs_on_a_private_channel_and_leaves_nothing_behind(sma_bench_factory):
    b = sma_bench_factory(overrides=DRIFT_SETTINGS)
    ch = b.bus_config["channel"]
    assert b.bus_config == {"interface": "sma_local", "channel": ch, "exclusive": False}
    channel_dir = Path(runtime_dir()[0], ch)
    pids, work = [b.rig_proc.proc.pid, b.ctl_proc.pid], Path(b._work)
    assert channel_dir.is_dir() and work.is_dir() and all(map(running, pids))
    b.wait_for("ControllerStatus.state", "RUNNING", timeout_s=10.0)
    b.run_for(0.3)
    before = b.time()
    with b.inject("sensor_dropout@0+0.5") as f:
        after = b.time()
        # scheduled by the rig at its next control-channel read (every 10 ms)
        assert before - 0.001 <= f.start_s <= after + 0.001, (before, f.start_s, after)
        b.wait_for("ControllerStatus.fault_code", "ENCODER_TIMEOUT", timeout_s=2.0)
    t, seq = b.history("EncoderReport.seq")
    assert not ((t > f.start_s + 0.05) & (t < b.time() - 0.05)).any()   # no report meanwhile
    m = b.metrics()
    assert m["latency_us"]["count"] > 100 and m["latency_us"]["p50_us"] < 5000
    assert m["rise_time_s"] is not None and m["max_wire_temp_K"] > 0
    b.close()
    assert b.problems == []
    assert not any(map(running, pids)) and not work.exists()
    assert not channel_dir.exists()


def test_a_child_that_dies_fails_the_test_with_its_reason(sma_bench_factory):
    b = sma_bench_factory(overrides=DRIFT_SETTINGS)
    b.wait_for("ControllerStatus.state", "RUNNING", timeout_s=10.0)
    os.kill(b.rig_proc.proc.pid, signal.SIGKILL)          # not injected: a crash
    with pytest.raises(BenchError, match=r"the virtual rig died \(killed by SIGKILL\)"):
        b.run_for(2.0)
    b.close()
    assert b.problems == [] and b.ctl_proc.returncode == 143   # stopped in order


KILLED_PARENT = """
import sys, time
from hil.testing.spec import BenchSpec
from hil.testing.realtime import RealtimeBench
b = RealtimeBench(BenchSpec(overrides=tuple(sys.argv[1:])))
print(b.rig_proc.proc.pid, b.ctl_proc.pid, b._work, flush=True)
time.sleep(120)
"""


def test_killing_the_test_process_ends_its_bench():
    p = subprocess.Popen([sys.executable, "-c", KILLED_PARENT, *DRIFT_SETTINGS],
                         stdout=subprocess.PIPE, text=True)
    try:
        rig, ctl, work = p.stdout.readline().split()
    finally:
        p.kill()
        p.wait()
    # the rig at once (PR_SET_PDEATHSIG), the controller after its orderly stop
    assert gone_within([int(rig), int(ctl)], 10.0)
    assert not Path(work).exists()                       # the rig child removed it


def test_an_external_rig_is_joined_and_not_injected_into(sma_bench_factory, tmp_path):
    """``rig="external"``: the bench starts only the controller, on the channel the bench
    file names, where a rig (here ``sma-hil rig``, standing in for a physical one) is."""
    ch = unique_channel("ext")
    bench = tmp_path / "bench.toml"
    bench.write_text(BENCH.read_text().replace('# channel = "mybench"', f'channel = "{ch}"'))
    with RunDir() as work:
        rig = RigProcess(str(bench), work, 60.0, [a for o in DRIFT_SETTINGS for a in ("--set", o)],
                         silence_exit_s=60.0)
        try:
            b = sma_bench_factory(bench, rig="external", overrides=DRIFT_SETTINGS)
            assert b.rig_proc is None and b.bus_config["channel"] == ch
            b.wait_for("RigStatus.rig_state", "ARMED", timeout_s=10.0)
            b.wait_for("ControllerStatus.state", "RUNNING", timeout_s=5.0)
            with pytest.raises(pytest.skip.Exception, match="needs the virtual rig"):
                with b.inject("sensor_dropout@0+1"):
                    pass
            assert b.metrics()["latency_us"] is None      # the rig's own figure: unknown
            b.close()
            assert b.problems == []                       # its RigStatus: heaters off
        finally:
            rig.stop()
