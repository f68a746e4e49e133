"""The flap reaches the bench's set-point, within the bounds of our specification.

Runs against whatever bench pytest is given: the virtual rig by default, in real time;
``pytest --sma-mode lockstep`` on simulated time; ``--sma-bench my_rig.toml --sma-rig
external`` against a physical rig (docs/testing.md).
"""
import math

RISE_TIME_MAX_S = 0.05              # our spec: 10-90 % within 50 ms
STEADY_STATE_ERROR_MAX_DEG = 0.5    # the paper's set-point tolerance


def test_flap_reaches_the_setpoint(sma_bench):
    target = math.radians(sma_bench.config.scenario.setpoint_deg)
    sma_bench.wait_for("ControllerStatus.state", "RUNNING", timeout_s=5.0)
    sma_bench.wait_for("EncoderReport.angle", lambda a: abs(a - target) < math.radians(0.5),
                       timeout_s=0.5)
    sma_bench.run_for(0.3)          # past the scenario's disturbance (0.05 .. 0.15 s)
    m = sma_bench.metrics()
    assert m["rise_time_s"] <= RISE_TIME_MAX_S
    assert m["steady_state_error_deg"] <= STEADY_STATE_ERROR_MAX_DEG
    assert sma_bench.controller_fault() == "NONE" and sma_bench.rig_fault() == "NONE"
