"""Several benches in one session, one per set-point (the factory's ``overrides``): each
on a channel of its own, so they may run at once (``pytest -n 2``, pytest-xdist)
without seeing each other's frames."""
import math

import numpy as np
import pytest


@pytest.mark.parametrize("setpoint_deg", [4.0, 8.0, 12.0])
def test_each_bench_holds_its_own_setpoint(sma_bench_factory, setpoint_deg):
    target = math.radians(setpoint_deg)
    bench = sma_bench_factory(overrides={"scenario.setpoint_deg": setpoint_deg})
    bench.wait_for("ControllerStatus.state", "RUNNING", timeout_s=20.0)
    bench.wait_for("EncoderReport.angle", lambda a: abs(a - target) < math.radians(0.5),
                   timeout_s=2.0)
    t0 = bench.time()
    bench.run_for(0.5)
    t, angle = bench.history("EncoderReport.angle")
    held = float(np.median(angle[t > t0]))     # a loaded machine's stall may kick it briefly
    assert abs(held - target) < math.radians(0.5)
    frames = bench.metrics()["frames"]
    # another bench's frames on this channel would break the CRCs or the alive counters
    assert not any(frames["rejected"].values()) and not any(frames["counter_anomalies"].values())
    assert frames["unknown_id"] == 0 and bench.signal("RigStatus.rejected_cmds") == 0
