"""tests/helpers/stalls.py: only a run that failed on timing alone is started again."""
import json

import pytest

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


def test_rerun_on_stall_runs_again_only_while_the_failure_is_timing(tmp_path, recwarn):
    class R:
        def __init__(self, rc):
            self.returncode = rc
    stalled = {"fault": (False, "x")}
    results = []

    def run(outcomes):
        def once():
            rc, checks, cf = outcomes.pop(0)
            verdict(tmp_path, checks, cf, "NONE")
            results.append(rc)
            return R(rc)
        return once
    out = tmp_path / "m.json"
    r = rerun_on_stall(run([(1, stalled, "OVERRUN"), (0, {"fault": (True, "none")}, "NONE")]),
                       out, "x")
    ours = [w for w in recwarn if "failed on timing alone" in str(w.message)]
    assert r.returncode == 0 and results == [1, 0] and len(ours) == 1   # other libraries' too
    results.clear()
    r = rerun_on_stall(run([(1, {"trace_complete": (False, 1)}, "NONE"), (0, {}, "NONE")]), out, "x")
    assert r.returncode == 1 and results == [1]              # not timing: no second run
    results.clear()
    r = rerun_on_stall(run([(1, stalled, "OVERRUN")] * 5), out, "x")
    assert r.returncode == 1 and results == [1, 1, 1]        # ATTEMPTS, then the failure stands


def test_a_trace_stall_is_a_gap_of_a_periodic_frame_of_10_ms_or_more(tmp_path):
    from tests.helpers.stalls import candump, trace_stall
    assert trace_stall(candump(tmp_path / "a.log")) is None
    assert trace_stall(candump(tmp_path / "b.log", gap_at=20, gap_s=0.0085)) is None   # 9.5 ms
    why = trace_stall(candump(tmp_path / "c.log", gap_at=20, gap_s=0.0140))              # 15 ms
    assert why is not None and "15.0 ms" in why and "c.log" in why
    assert trace_stall(tmp_path / "missing.log") is None
