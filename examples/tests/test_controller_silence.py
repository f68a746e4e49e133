"""The controller falls silent (its process killed): the rig itself turns the heaters off
and latches CMD_TIMEOUT within its command timeout (rig.command_timeout_s), as its
RigStatus heater bits show (published every rig.status_period_s; they read back the
outputs of the period before, so the status that reports the latch may still show a
heater on: the next one shows it off)."""


def test_rig_turns_heaters_off_when_the_controller_falls_silent(sma_bench):
    sma_bench.wait_for("ControllerStatus.state", "RUNNING", timeout_s=5.0)
    sma_bench.wait_for("RigStatus.heater_pos_on", 1, timeout_s=1.0)     # a wire is heated
    with sma_bench.inject("controller_killed@0+1") as silence:
        sma_bench.wait_for("RigStatus.rig_fault", "CMD_TIMEOUT", timeout_s=1.0)
        sma_bench.wait_for("RigStatus.heater_pos_on", 0, timeout_s=1.0)
    assert sma_bench.rig_state() == "LATCHED_OFF"
    off_pos = sma_bench.since("RigStatus.heater_pos_on", 0)
    off_neg = sma_bench.since("RigStatus.heater_neg_on", 0)
    assert off_pos is not None and off_neg is not None, "a heater is still on"
    rig = sma_bench.config.rig
    allowed = rig.command_timeout_s + rig.status_period_s + sma_bench.timing_allowance_s
    assert max(off_pos, off_neg) - silence.start_s <= allowed
