"""The lock-step bench (hil.testing.lockstep) through the plugin's own fixture: the same
nodes as the real-time processes, on simulated time.  Oracles: the offline simulation
of the same bench file, and the rig node's own state (not what the monitor decoded)."""
import math
import time

import numpy as np
import pytest

from hil.bench import benches, config
from hil.bench import assembly
from hil.testing.spec import BenchSpec
from hil.testing.lockstep import LockstepBench

CFG = config.load(benches.resolve(None))
PERIOD_S = 1.0 / CFG.controller.rate_Hz


@pytest.fixture
def lockstep(sma_bench_factory):
    return lambda **kw: sma_bench_factory(mode="lockstep", **kw)


def test_the_closed_loop_agrees_with_the_offline_simulation(lockstep):
    b = lockstep()
    b.run_for(CFG.scenario.duration_s + 0.002)
    m, off = b.metrics(), assembly.simulate(CFG).metrics
    # the bench adds 0.2 ms of transport per period: the 10 ms tolerance
    # (tests/test_lockstep.py makes the same comparison from the rig's own series)
    assert abs(m["rise_time_s"] - off["rise_time_s"]) <= 0.010
    assert m["steady_state_error_deg"] < 0.5 and off["steady_state_error_deg"] < 0.5
    assert m["latency_us"]["p50_us"] == 200.0          # report at t, command at t + 200 us
    assert m["frames"]["rejected"] == dict.fromkeys(m["frames"]["rejected"], 0)
    # the monitor's angles are the encoder's: the rig's true angle within one count
    rig = b.rig.series_dict()
    t, angle = b.history("EncoderReport.angle")
    step = 2 * math.pi / CFG.sensor.counts_per_rev
    assert abs(angle[-1] - rig["theta_rad"][-1]) <= step + 1e-7


def test_lockstep_is_deterministic_and_faster_than_real_time(lockstep):
    runs, cpu = [], []
    for _ in range(2):
        b = lockstep()
        t0 = time.process_time()       # this process's CPU: other processes' load aside
        b.run_for(2.0)
        cpu.append(time.process_time() - t0)
        runs.append([b.history(s) for s in ("EncoderReport.angle", "HeaterCommand.duty_pos")])
    for (ta, va), (tb, vb) in zip(*runs):
        assert np.array_equal(ta, tb) and np.array_equal(va, vb)
    assert min(cpu) < 2.0, cpu           # 2 s simulated; measured CPU: see the print
    print(f"lock-step: 2 s simulated in {min(cpu):.2f} s of CPU")


def test_sensor_dropout_latches_encoder_timeout_and_heaters_off_in_time(lockstep):
    b = lockstep()
    b.wait_for("ControllerStatus.state", "RUNNING", timeout_s=0.1)
    b.run_for(0.2)
    t_inject = b.time()
    with b.inject("sensor_dropout@0.01+0.2") as f:
        assert f.start_s == pytest.approx(t_inject + 0.01)
        fault = b.wait_for("ControllerStatus.fault_code", lambda v: v != "NONE", timeout_s=0.1)
    assert fault == "ENCODER_TIMEOUT" and f.end_s == pytest.approx(b.time())
    off = max(b.since("HeaterCommand.duty_pos", 0), b.since("HeaterCommand.duty_neg", 0))
    assert off - f.start_s <= CFG.runner.watchdog_s + b.timing_allowance_s
    assert b.ctl.fw.duty_pos == b.ctl.fw.duty_neg == 0.0      # the firmware's own outputs
    t_end = b.time()
    b.run_for(0.02)                                    # the fault ended with the block:
    t, _ = b.history("EncoderReport.seq")              # reports again
    assert (t > t_end).sum() >= 19


def test_a_bus_fault_to_the_rig_reads_as_controller_silence(lockstep):
    b = lockstep()
    b.wait_for("ControllerStatus.state", "RUNNING", timeout_s=0.1)
    b.run_for(0.1)
    with b.inject("burst_drop@0+0.5:to_rig"):
        b.wait_for("RigStatus.rig_fault", "CMD_TIMEOUT", timeout_s=0.2)
    assert b.rig.first_fault == 1 and b.rig.duty_pos == b.rig.duty_neg == 0.0


def test_a_killed_controller_leaves_the_rig_to_latch_and_teardown_confirms_off(lockstep):
    b = lockstep()
    b.wait_for("RigStatus.heater_pos_on", 1, timeout_s=0.2)
    with b.inject("controller_killed@0.005+1") as f:
        b.wait_for("RigStatus.rig_state", "LATCHED_OFF", timeout_s=0.2)
    assert b.rig_fault() == "CMD_TIMEOUT"
    sent = b.history("HeaterCommand.echo")[0]
    assert sent[-1] <= f.start_s + 1e-9                # nothing from the controller after
    with pytest.raises(ValueError, match="no controller of its own"):
        with lockstep(controller=False).inject("controller_killed@0+1"):
            pass


def test_the_test_as_the_controller_arms_the_rig_and_drives_a_heater(lockstep):
    b = lockstep(controller=False)
    b.run_for(0.005)
    assert b.rig_state() == "DISARMED" and b.controller_state() is None
    b.send("ControllerStatus", state="ARMED", fault_code="NONE")
    b.wait_for("RigStatus.rig_state", "ARMED", timeout_s=0.05)
    for _ in range(30):                                # answer each report, as a controller
        seq = b.signal("EncoderReport.seq")
        b.send("HeaterCommand", echo=seq, duty_pos=0.5, duty_neg=0.0)
        if _ % 10 == 0:
            b.send("ControllerStatus", state="ARMED", fault_code="NONE")
        b.run_for(PERIOD_S)
    assert b.rig.duty_pos == 0.5 and b.rig.mcu.rejected_cmds == 0   # every counter in sequence
    assert b.signal("RigStatus.heater_pos_on") == 1
    b.wait_for("RigStatus.rig_fault", "CMD_TIMEOUT", timeout_s=0.1)  # the test fell silent
    with pytest.raises(ValueError, match=r"ControllerStatus.state = 'ON'; allowed: BOOT"):
        b.send("ControllerStatus", state="ON", fault_code="NONE")


def test_a_second_sender_of_the_controllers_message_is_an_e2e_error_for_the_rig(lockstep):
    b = lockstep()
    b.wait_for("ControllerStatus.state", "RUNNING", timeout_s=0.1)
    b.run_for(0.02)
    before = b.rig.mcu.rejected_cmds
    b.send("HeaterCommand", echo=b.signal("EncoderReport.seq"), duty_pos=0.0, duty_neg=0.0)
    b.run_for(0.002)
    assert b.rig.mcu.rejected_cmds == before + 1       # the controller's next one repeats ours
    b.send_raw(0x120, bytes(8))                         # a bad CRC
    b.run_for(0.002)
    assert b.rig.mcu.rejected_cmds == before + 2


def test_wait_for_and_signal_fail_with_the_history(lockstep):
    b = lockstep()
    with pytest.raises(LookupError, match="no frame of EncoderReport seen yet"):
        b.signal("EncoderReport.angle")
    assert b.signal("EncoderReport.angle", default=None) is None
    with pytest.raises(AssertionError) as e:
        b.wait_for("EncoderReport.angle", lambda a: a > 0.5, timeout_s=0.05)
    text = str(e.value)
    assert "EncoderReport.angle never satisfied" in text and "lambda a: a > 0.5" in text
    assert "values held" in text and "last 10:" in text and "RigStatus.rig_state = ARMED" in text
    assert b.time() == pytest.approx(0.05)
    with pytest.raises(ValueError, match="no signal"):
        b.wait_for("Encoder.angle", 0, timeout_s=0.01)


def test_teardown_reports_heaters_it_cannot_confirm_off():
    """A heater stuck on: the controller's heaters-off does not turn it off, and teardown
    says so (until the rig's temperature latch opens the relay, ~60 ms later)."""
    b = LockstepBench(BenchSpec(mode="lockstep"))
    b.wait_for("RigStatus.heater_pos_on", 1, timeout_s=0.2)
    b.HEATERS_OFF_WAIT_S = 0.02
    with b.inject("heater_stuck_on@0+5"):
        b.close()
    assert len(b.problems) == 1 and "heaters not confirmed off" in b.problems[0]
    ok = LockstepBench(BenchSpec(mode="lockstep"))
    ok.run_for(0.1)
    ok.close()
    assert ok.problems == [] and ok.rig.duty_pos == ok.rig.duty_neg == 0.0
    assert ok.rig.hw.p_pos == ok.rig.hw.p_neg == 0.0


@pytest.mark.parametrize("kw, says", [
    ({"history": 1}, "history: 1: frames kept per message, an integer >= 2"),
    ({"overrides": 5}, "overrides: 5: give a list of"),
    ({"overrides": ["rig.rate_Hz=fast"]}, "rig.rate_Hz: must be of type float"),
    ({"rig": "external"}, "lock-step runs the virtual rig in this process"),
    ({"controller": "yes"}, "controller: 'yes': True or False"),
])
def test_bad_factory_arguments_fail_the_test_in_one_line(lockstep, kw, says):
    with pytest.raises(pytest.fail.Exception, match="sma_bench: configuration error: ") as e:
        lockstep(**kw)
    assert says in str(e.value) and "\n" not in str(e.value)
