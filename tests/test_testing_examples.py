"""examples/tests, what a user writes, run as a user runs them (pytester: a directory
outside the repository, pytest in a process of its own) in both modes; and three bench
tests in parallel (pytest-xdist, two workers) that must not disturb each other."""
import shutil
from pathlib import Path

import pytest

from hil.app.fault_process import DRIFT_SETTINGS

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "tests"
# this shared machine's stalls would latch the default 20 ms timeouts (docs/realtime.md);
# the examples bound their detection times by whatever the bench configures
SHARED_MACHINE = [a for o in DRIFT_SETTINGS for a in ("--sma-set", o)]


def copy_examples(pytester) -> int:
    files = sorted(EXAMPLES.glob("*.py"))
    for f in files:
        shutil.copy(f, pytester.path / f.name)
    return sum(f.name.startswith("test_") for f in files)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_examples_pass(pytester, mode):
    n = copy_examples(pytester)
    assert n == 4
    r = pytester.runpytest_subprocess("--sma-mode", mode, "-p", "no:xdist",
                                      *(SHARED_MACHINE if mode == "realtime" else ()))
    r.assert_outcomes(passed=n)


PARALLEL = """
import math
import os
import numpy as np
from pathlib import Path
import pytest

OUT = Path(os.environ["CHANNELS_DIR"])

@pytest.mark.parametrize("setpoint_deg", [4.0, 8.0, 12.0])
def test_each_bench_reaches_its_own_setpoint(sma_bench_factory, setpoint_deg):
    b = sma_bench_factory(overrides={"scenario.setpoint_deg": setpoint_deg})
    (OUT / str(setpoint_deg)).write_text(b.bus_config["channel"] + " " + os.environ["PYTEST_XDIST_WORKER"])
    b.wait_for("ControllerStatus.state", "RUNNING", timeout_s=20)
    b.wait_for("EncoderReport.angle",
               lambda a: abs(a - math.radians(setpoint_deg)) < math.radians(0.5), timeout_s=2)
    t0 = b.time()
    b.run_for(0.5)
    t, angle = b.history("EncoderReport.angle")
    # the median: a stall of this shared machine may kick the flap for a moment
    held = float(np.median(angle[t > t0]))
    assert abs(held - math.radians(setpoint_deg)) < math.radians(0.5)   # 4 deg apart each
    frames = b.metrics()["frames"]
    # another bench's frames on this channel would break the alive counters or the CRC
    assert not any(frames["rejected"].values()) and not any(frames["counter_anomalies"].values())
    assert frames["unknown_id"] == 0 and b.signal("RigStatus.rejected_cmds") == 0
    assert b.controller_fault() == "NONE" and b.rig_fault() == "NONE"
"""


def test_three_benches_in_parallel_do_not_disturb_each_other(pytester, monkeypatch):
    out = pytester.path / "channels"
    out.mkdir()
    monkeypatch.setenv("CHANNELS_DIR", str(out))
    pytester.makepyfile(test_parallel=PARALLEL)
    r = pytester.runpytest_subprocess("-n", "2", *SHARED_MACHINE)
    r.assert_outcomes(passed=3)
    seen = [p.read_text().split() for p in out.iterdir()]
    assert len({ch for ch, _worker in seen}) == 3          # a channel of its own each
    assert len({worker for _ch, worker in seen}) == 2      # on both workers: in parallel
