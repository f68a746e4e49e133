"""The encoder stops reporting: the controller latches ENCODER_TIMEOUT and commands the
heaters off within its configured watchdog time (runner.watchdog_s of the bench file)."""


def test_sensor_dropout_latches_encoder_timeout_with_heaters_off(sma_bench):
    sma_bench.wait_for("ControllerStatus.state", "RUNNING", timeout_s=5.0)
    sma_bench.run_for(0.2)                              # settled, holding the set-point
    with sma_bench.inject("sensor_dropout@0+0.5") as dropout:
        sma_bench.wait_for("ControllerStatus.fault_code", "ENCODER_TIMEOUT", timeout_s=0.5)
        sma_bench.run_for(0.05)
    sma_bench.run_for(0.05)                             # the reports are back ...
    assert sma_bench.controller_state() == "FAULT"      # ... and the fault stays latched
    off_pos = sma_bench.since("HeaterCommand.duty_pos", 0.0)
    off_neg = sma_bench.since("HeaterCommand.duty_neg", 0.0)
    assert off_pos is not None and off_neg is not None, "a heater is still commanded on"
    allowed = sma_bench.config.runner.watchdog_s + sma_bench.timing_allowance_s
    assert max(off_pos, off_neg) - dropout.start_s <= allowed
