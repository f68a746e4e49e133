"""tests/helpers/stalls.py: only a run that failed on timing alone is started again."""
import json

import pytest

from hil.measure.runqueue import Hold
from tests.helpers import stalls
from tests.helpers.stalls import rerun_on_stall, stall_reason


def verdict(tmp_path, checks, cf="NONE", rf="NONE"):
    p = tmp_path / "m.json"
    held = all(ok for ok, _ in checks.values())
    p.write_text(json.dumps({
        "verdict": {"held": held, "headline": "HELD" if held else "NOT HELD: x",
                    "checks": {k: {"ok": ok, "value": v, "bound": "b"} for k, (ok, v) in checks.items()}},
        "controller": {"controller_first_fault": cf, "missed_reports": 3,
                       "max_missed_reports_in_a_row": 3},
        "rig": {"rig_first_fault": rf}, "loop": {"work_us": {"max_us": 1.0}}}))
    return p


@pytest.mark.parametrize("cf,rf", [("ENCODER_TIMEOUT", "CTRL_FAULT"), ("RIG_FAULT", "CMD_TIMEOUT"),
                                   ("OVERRUN", "CTRL_FAULT"), ("NONE", "CTRL_STATUS_TIMEOUT")])
def test_a_latched_timeout_or_overrun_reads_as_a_stall(tmp_path, cf, rf):
    assert stall_reason(1, verdict(tmp_path, {"fault": (False, "x")}, cf, rf)) is not None


def test_a_low_stepped_fraction_alone_reads_as_a_stall(tmp_path):
    assert stall_reason(1, verdict(tmp_path, {"stepped": (False, 93.4)})) is not None


def test_a_latency_measurement_short_of_samples_reads_as_a_stall(tmp_path):
    # a CI run: "udp_loopback: only 439 round trips of 500 expected"
    checks = {"raw_echo_samples": (True, 500), "udp_loopback_samples": (False, 439),
              "bridge_samples": (True, 502), "fault": (True, "none")}
    assert stall_reason(1, verdict(tmp_path, checks)) is not None
    checks["fault"] = (False, "x")                 # and a fault that is not timing: not
    assert stall_reason(1, verdict(tmp_path, checks, "NONE", "OVERTEMP")) is None


@pytest.mark.parametrize("checks,cf,rf", [
    ({"fault": (False, "x")}, "NONE", "OVERTEMP"),                 # not timing: a real fault
    ({"fault": (False, "x")}, "RIG_FAULT", "BOTH_DUTIES"),
    ({"fault": (False, "x")}, "OUT_OF_RANGE", "CMD_TIMEOUT"),      # two independent faults
    ({"trace_complete": (False, 10)}, "NONE", "NONE"),             # a wrong trace
    ({"stepped": (False, 90.0), "rise_time_s_max": (False, 1.0)}, "NONE", "NONE"),
    ({"fault": (True, "none")}, "NONE", "NONE"),                   # held
])
def test_anything_else_is_the_tests_failure(tmp_path, checks, cf, rf):
    assert stall_reason(1, verdict(tmp_path, checks, cf, rf)) is None


def test_a_crash_or_bad_input_or_no_figures_is_never_retried(tmp_path):
    p = verdict(tmp_path, {"fault": (False, "x")}, "ENCODER_TIMEOUT", "NONE")
    assert stall_reason(2, p) is None and stall_reason(0, p) is None
    assert stall_reason(1, tmp_path / "missing.json") is None


class FakeWatch:
    """A RunQueueWatch whose longest hold is set by the test (no thread, no /proc)."""
    hold_s = 0.0

    def __init__(self, *a, **k):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass

    def longest_hold(self, window_s):
        return Hold(FakeWatch.hold_s, "pid 1 (fake) task 1")


@pytest.fixture
def fake_watch(monkeypatch):
    monkeypatch.setattr(stalls, "RunQueueWatch", FakeWatch)
    monkeypatch.setattr(stalls, "_retries", 0)
    FakeWatch.hold_s = 1.0
    return FakeWatch


def scripted(tmp_path, outcomes, results):
    class R:
        def __init__(self, rc):
            self.returncode = rc

    def once():
        rc, checks, cf = outcomes.pop(0)
        verdict(tmp_path, checks, cf, "NONE")
        results.append(rc)
        return R(rc)
    return once


def test_rerun_on_stall_runs_again_only_while_the_failure_is_timing(tmp_path, recwarn, fake_watch):
    stalled = {"fault": (False, "x")}
    results = []
    out = tmp_path / "m.json"
    r = rerun_on_stall(scripted(tmp_path, [(1, stalled, "OVERRUN"), (0, {"fault": (True, "none")}, "NONE")],
                                results), out, "x")
    ours = [w for w in recwarn if "failed on timing alone" in str(w.message)]
    assert r.returncode == 0 and results == [1, 0] and len(ours) == 1   # other libraries' too
    results.clear()
    r = rerun_on_stall(scripted(tmp_path, [(1, {"trace_complete": (False, 1)}, "NONE"), (0, {}, "NONE")],
                                results), out, "x")
    assert r.returncode == 1 and results == [1]              # not timing: no second run
    results.clear()
    r = rerun_on_stall(scripted(tmp_path, [(1, stalled, "OVERRUN")] * 5, results), out, "x")
    assert r.returncode == 1 and results == [1, 1, 1]        # ATTEMPTS, then the failure stands


@pytest.mark.parametrize("fault,needed_s", [("OVERRUN", 0.010), ("ENCODER_TIMEOUT", 0.010),
                                            ("RIG_FAULT", 0.020)])   # rig CMD_TIMEOUT is the root below
def test_a_timing_failure_without_the_machines_hold_is_not_run_again(tmp_path, recwarn, fake_watch,
                                                                     fault, needed_s):
    """The evidence must reach the timeout that latched (the default bench's): a hold
    just short of it is the code's lateness, not the machine's."""
    results = []
    out = tmp_path / "m.json"

    def once():
        verdict(tmp_path, {"fault": (False, "x")}, fault, "CMD_TIMEOUT" if fault == "RIG_FAULT" else "NONE")
        results.append(1)

        class R:
            returncode = 1
        return R()
    fake_watch.hold_s = needed_s * 0.9
    assert rerun_on_stall(once, out, "x").returncode == 1 and results == [1]
    assert any("held back by the machine" in str(w.message) for w in recwarn)
    results.clear()
    fake_watch.hold_s = needed_s
    rerun_on_stall(once, out, "x")
    assert results == [1, 1, 1]


def test_the_session_budget_ends_the_retries(tmp_path, recwarn, fake_watch):
    results = []
    stalled = {"fault": (False, "x")}
    for _ in range(2):       # 2 retries in the first, then the budget of 3 allows one more
        rerun_on_stall(scripted(tmp_path, [(1, stalled, "OVERRUN")] * 3, results), tmp_path / "m.json", "x")
    assert stalls._retries == stalls.SESSION_RETRIES and len(results) == 3 + 2
    assert any("budget" in str(w.message) for w in recwarn)


SLOW_CONTROLLER = r"""
import sys, time
from hil.nodes import controller
command, n = controller.ControllerNode.command, [0]
def slow(self, now_ns):            # 15 ms of work per tick from the 200th on
    n[0] += 1
    if n[0] >= 200:
        time.sleep(0.015)
    return command(self, now_ns)
controller.ControllerNode.command = slow
from hil.app.cli import main
sys.exit(main(["run", "--duration", "0.5", "--json", sys.argv[1], "--quiet"]))
"""


def test_a_controller_slow_on_purpose_is_not_run_again_and_fails(tmp_path, recwarn, monkeypatch):
    """The regression the retries must not hide: a controller that takes 15 ms per tick
    latches the same timing faults as a stalled machine, but none of its processes waits
    to run: one attempt, and it fails."""
    import subprocess
    import sys
    monkeypatch.setattr(stalls, "_retries", 0)
    out, attempts = tmp_path / "slow.json", []

    def once():
        attempts.append(1)
        return subprocess.run([sys.executable, "-c", SLOW_CONTROLLER, str(out)], cwd=tmp_path,
                              capture_output=True, text=True, timeout=120)
    r = rerun_on_stall(once, out, "a slow controller")
    assert r.returncode == 1, r.stdout + r.stderr
    assert stall_reason(1, out) is not None          # it reads as timing...
    assert attempts == [1]                           # ...and was not started again
    assert any("held back by the machine" in str(w.message) for w in recwarn)


def test_a_trace_stall_is_a_gap_of_a_periodic_frame_of_10_ms_or_more(tmp_path):
    from tests.helpers.stalls import candump, trace_stall
    assert trace_stall(candump(tmp_path / "a.log")) is None
    assert trace_stall(candump(tmp_path / "b.log", gap_at=20, gap_s=0.0085)) is None   # 9.5 ms
    why = trace_stall(candump(tmp_path / "c.log", gap_at=20, gap_s=0.0140))              # 15 ms
    assert why is not None and "15.0 ms" in str(why) and "c.log" in str(why)
    assert why.needed_s == 0.010                     # the machine must show a hold that long
    assert trace_stall(tmp_path / "missing.log") is None


def test_a_console_arming_is_tried_again_only_on_a_timeout_the_machine_explains(recwarn, fake_watch):
    # ENCODER_TIMEOUT latches on the default bench's 10 ms watchdog
    fake_watch.hold_s = 0.012
    assert stalls.rearm_on_stall("arming", 1, "ENCODER_TIMEOUT", FakeWatch()) is True
    fake_watch.hold_s = 0.004                          # held back less than the timeout
    assert stalls.rearm_on_stall("arming", 1, "ENCODER_TIMEOUT", FakeWatch()) is False
    fake_watch.hold_s = 1.0                            # a fault that is not timing: never
    for fault in ("OPERATOR_STOP", "RIG_FAULT", "OUT_OF_RANGE", "NONE"):
        assert stalls.rearm_on_stall("arming", 1, fault, FakeWatch()) is False
    assert stalls.rearm_on_stall("arming", 3, "ENCODER_TIMEOUT", FakeWatch()) is False   # attempts
