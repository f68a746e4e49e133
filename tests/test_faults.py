"""The fault matrix: every injected fault has its documented outcome (hil/fault_matrix.py)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil.bench import config
from hil.app import fault_matrix as fm, fault_process as fp
from hil.nodes.faults import Fault, parse

ROOT = Path(__file__).resolve().parent.parent
BASE = config.load(ROOT / "bench_configs" / "virtual_rig.toml")


# The outcome of each row, held here independently of hil.app.fault_matrix: the first fault
# each side latches.  A controller fault makes the rig latch CTRL_FAULT (the controller's
# status says FAULT); a rig latch makes the controller trip RIG_FAULT.
CTL_E2E, CTL_ENC = ("E2E_ERRORS", "CTRL_FAULT"), ("ENCODER_TIMEOUT", "CTRL_FAULT")
RIG_CMD, NO_FAULT = ("RIG_FAULT", "CMD_TIMEOUT"), ("NONE", "NONE")
LATCHED = {
    ("drop", "to_controller"): NO_FAULT,
    ("burst_drop", "to_controller"): CTL_ENC,
    ("burst_drop", "to_rig"): RIG_CMD,
    ("delay", "to_controller"): RIG_CMD,          # commands answer 5 ms-old reports: refused
    ("jitter", "to_controller"): CTL_E2E,         # 0-2 ms delays reorder 1 ms-spaced frames
    ("duplicate", "to_controller"): CTL_E2E,
    ("reorder", "to_controller"): CTL_E2E,
    ("bitflip", "to_controller"): CTL_E2E,
    ("bitflip", "to_rig"): RIG_CMD,
    ("wrong_length", "to_controller"): CTL_E2E,
    ("replay", "to_controller"): CTL_E2E,
    ("frozen_counter", "to_controller"): CTL_E2E,
    ("bus_down", "to_controller"): CTL_ENC,
    ("encoder_stuck", "to_controller"): NO_FAULT,
    ("encoder_glitch", "to_controller"): ("OUT_OF_RANGE", "CTRL_FAULT"),
    ("noise_burst", "to_controller"): NO_FAULT,
    ("sensor_dropout", "to_controller"): CTL_ENC,
    ("heater_stuck_on", "to_controller"): ("RIG_FAULT", "OVERTEMP"),
    ("over_temperature", "to_controller"): ("RIG_FAULT", "OVERTEMP"),
}


def test_the_table_covers_every_row_of_the_matrix():
    assert {(f.kind, f.direction) for f, _, _ in fm.ROWS} == set(LATCHED)


@pytest.mark.parametrize("fault,expected,expect", fm.ROWS,
                         ids=[f"{f.kind}-{f.direction}" for f, _, _ in fm.ROWS])
def test_each_fault_latches_what_this_table_says(fault, expected, expect):
    row = fm.run_lockstep_fault(BASE, fault, expected, expect)
    assert (row.controller_fault, row.rig_fault) == LATCHED[(fault.kind, fault.direction)], row
    assert row.passed, row
    # the rig reads the wire once a period, so a working rig lets it pass its limit by up
    # to one period of the fastest heating there: b P_max + a * mag (the injected driver's
    # extra, mag K of steady rise) - a T_limit = 2000 + 2250 - 1800 K/s, 2.45 K in 1 ms;
    # otherwise (full duty at most) 0.2 K, and 1 K is kept
    th = BASE.thermal
    past = 1.0
    if fault.kind == "over_temperature":
        past = (th.heating_gain_K_per_J * BASE.heater.max_power_W + th.cooling_rate_per_s
                * (fault.mag - th.temp_limit_K)) / BASE.rig.rate_Hz
        assert past == pytest.approx(2.45)          # the figure above, not only the formula
    assert row.peak_wire_temp_K < th.temp_limit_K + past
    assert row.frames_recorded == row.frames_counted
    if LATCHED[(fault.kind, fault.direction)] != NO_FAULT:
        assert row.heaters_off_after_s is not None


@pytest.mark.parametrize("kind,direction,wrong", [
    ("duplicate", "to_controller", "controller:ENCODER_TIMEOUT"),   # a fault, but not this one
    ("burst_drop", "to_rig", "controller:ENCODER_TIMEOUT"),
    ("drop", "to_controller", "controller:E2E_ERRORS"),              # no fault at all
    ("duplicate", "to_controller", ""),                              # expecting none
])
def test_a_row_passes_only_on_the_fault_it_names(kind, direction, wrong):
    fault = next(f for f, _, _ in fm.ROWS if (f.kind, f.direction) == (kind, direction))
    row = fm.run_lockstep_fault(BASE, fault, "deliberately wrong expectation", wrong)
    assert not row.passed and any("latched" in p for p in row.problems), row


def test_heaters_off_bounds_follow_the_configured_timeouts():
    """Detection within the configured threshold plus one period and one latency."""
    rows = {(r[0].kind, r[0].direction): r for r in fm.ROWS}
    enc = fm.run_lockstep_fault(BASE, *rows[("burst_drop", "to_controller")])
    assert enc.detection_latency_s <= BASE.runner.watchdog_s + 0.002
    assert enc.heaters_off_after_s <= BASE.runner.watchdog_s + 0.003
    cmd = fm.run_lockstep_fault(BASE, *rows[("burst_drop", "to_rig")])
    assert cmd.detection_latency_s <= BASE.rig.command_timeout_s + 0.002
    assert cmd.heaters_off_after_s <= BASE.rig.command_timeout_s + 0.003


def test_the_faults_command_writes_rows_and_exit_status(tmp_path):
    out = tmp_path / "faults.json"
    r = subprocess.run([sys.executable, "-m", "hil", "faults", "--json", str(out)],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.exists(), r.stderr[-2000:]
    data = json.loads(out.read_text())
    rows = data["rows"]
    assert r.returncode == (0 if all(x["passed"] for x in rows) else 1)
    assert data["verdict"]["held"] == (r.returncode == 0)
    # the verdict first, the table after (it printed the table first)
    assert r.stdout.splitlines()[0] == data["verdict"]["headline"], r.stdout[:300]
    assert len(rows) == len(fm.ROWS) + len(fp.KILLED) + 1 + len(fp.DRIFT_PPM)
    by_fault = {x["fault"]: x for x in rows}
    # the process rows, against this file's own expectations
    assert by_fault["controller_killed"]["rig_fault"] == "CMD_TIMEOUT", by_fault["controller_killed"]
    assert by_fault["rig_killed"]["controller_fault"] == "ENCODER_TIMEOUT", by_fault["rig_killed"]
    for ppm in ("+0", "+200", "-200"):
        row = by_fault[f"clock_skew {ppm} ppm"]
        assert (row["controller_fault"], row["rig_fault"]) == NO_FAULT, row
    assert all(x["passed"] for x in rows), [x for x in rows if not x["passed"]]


def test_fault_specs_parse_and_reject_nonsense():
    assert parse("burst_drop@0.1+0.02:to_rig") == Fault("burst_drop", 0.1, 0.02, "to_rig")
    assert parse("delay@0.2+0.05=0.003").magnitude == 0.003
    for bad in ("nope@0.1+0.1", "drop@x+1", "drop@0.1", "drop@0.1+0.1:sideways"):
        with pytest.raises(Exception) as e:
            parse(bad)
        assert "kind@start+duration" in str(e.value)


@pytest.mark.parametrize("status,settled", [(None, True), ("ControllerStatus", False),
                                             ("RigStatus", False)])
def test_a_process_row_starts_only_from_a_loop_that_has_not_faulted_on_its_own(status, settled):
    """The process rows kill a process of a settled loop; a loop that latched a fault
    before the kill (a stall of the machine) is reported as not settled and retried."""
    import threading
    import uuid

    import can
    from drivers.protocol import load_protocol
    from firmware_model import supervisor as sv
    ch = uuid.uuid4().hex
    cfg = config.load(ROOT / "bench_configs" / "virtual_rig.toml",
                      ["bus.interface=virtual", f'bus.channel="{ch}"', "bus.kwargs={}"])
    proto = load_protocol()
    frames = [("HeaterCommand", (0, 0.3, 0.0))]
    if status == "ControllerStatus":
        frames.append((status, (sv.FAULT, sv.F_ENCODER_TIMEOUT)))
    elif status == "RigStatus":
        frames.append((status, (0, 0, 2, 0, 0, 0.0, 0.0, 1, 0)))      # LATCHED_OFF
    stop = threading.Event()

    def talk():
        with can.Bus(interface="virtual", channel=ch) as bus:
            while not stop.is_set():
                for name, values in frames:
                    bus.send(can.Message(arbitration_id=proto.codec(name).frame_id,
                                         data=proto.sender(name).encode(values),
                                         is_extended_id=False))
                stop.wait(0.01)
    t = threading.Thread(target=talk, daemon=True)
    t.start()
    try:
        assert fp._settled(cfg.bus, timeout_s=5.0, settle_s=0.2) is settled
    finally:
        stop.set()
        t.join(5)


class FakeWatch:
    """hil.measure.runqueue.RunQueueWatch with a hold the test sets."""
    hold_s = 1.0

    def __init__(self, *a, **k):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass

    def longest_hold(self, window_s):
        from hil.measure.runqueue import Hold
        return Hold(FakeWatch.hold_s, "pid 1 (fake) task 1 (SCHED_FIFO)")


def test_a_drift_run_is_started_again_only_after_a_timing_latch_the_machine_explains(monkeypatch):
    """At most PROCESS_ATTEMPTS runs; a fault that is not timing is the row's at once, and
    so is a timing fault no process was held back for (a slow bridge)."""
    runs = []

    def fake(bench, ppm, extra):
        return {"controller": {"controller_first_fault": runs.pop(0)},
                "rig": {"rig_first_fault": "NONE"}}
    monkeypatch.setattr(fp, "_drift_run", fake)
    monkeypatch.setattr(fp, "RunQueueWatch", FakeWatch)
    FakeWatch.hold_s = 1.0
    runs[:] = ["OVERRUN", "NONE"]
    d = fp._drift_attempts(str(ROOT / "bench_configs" / "virtual_rig.toml"), 200.0, ())
    assert len(d["earlier_attempts"]) == 1 and not runs
    assert d["earlier_attempts"][0].startswith("controller:OVERRUN, pid 1 (fake)")
    runs[:] = ["OUT_OF_RANGE", "NONE"]
    d = fp._drift_attempts(str(ROOT / "bench_configs" / "virtual_rig.toml"), 200.0, ())
    assert d["earlier_attempts"] == [] and d["controller"]["controller_first_fault"] == "OUT_OF_RANGE"
    runs[:] = ["OVERRUN"] * fp.PROCESS_ATTEMPTS + ["NONE"]
    d = fp._drift_attempts(str(ROOT / "bench_configs" / "virtual_rig.toml"), 200.0, ())
    assert len(d["earlier_attempts"]) == fp.PROCESS_ATTEMPTS - 1 and runs == ["NONE"]
    assert d["controller"]["controller_first_fault"] == "OVERRUN"     # the last one counts
    # ten ticks over the period latch OVERRUN: a hold just short of 10 ms does not explain it
    FakeWatch.hold_s = 0.0099
    runs[:] = ["OVERRUN", "NONE"]
    d = fp._drift_attempts(str(ROOT / "bench_configs" / "virtual_rig.toml"), 200.0, ())
    assert d["earlier_attempts"] == [] and runs == ["NONE"]
    # the drift rows widen the timeouts: ENCODER_TIMEOUT there needs a 50 ms hold
    FakeWatch.hold_s = 0.049
    runs[:] = ["ENCODER_TIMEOUT", "NONE"]
    assert fp._drift_attempts(str(ROOT / "bench_configs" / "virtual_rig.toml"), 200.0, ())["earlier_attempts"] == []


def test_a_killed_row_whose_loop_latched_on_its_own_is_retried_only_on_the_machines_hold(monkeypatch):
    cfg, attempts = BASE, []

    def fake(bench, cfg, fault, expected, expect, extra):
        attempts.append(1)
        return "rig:CMD_TIMEOUT"
    monkeypatch.setattr(fp, "_killed_attempt", fake)
    monkeypatch.setattr(fp, "RunQueueWatch", FakeWatch)
    FakeWatch.hold_s = 0.019                         # CMD_TIMEOUT is 20 ms on this bench
    fault, expected, expect = fp.KILLED[0]
    row = fp.killed_row("virtual_rig", cfg, fault, expected, expect)
    assert attempts == [1] and not row.passed and "no process of it was held back" in row.observed
    attempts.clear()
    FakeWatch.hold_s = 0.020
    row = fp.killed_row("virtual_rig", cfg, fault, expected, expect)
    assert attempts == [1] * fp.PROCESS_ATTEMPTS and not row.passed and "all 3 attempts" in row.observed