"""The fault matrix: every injected fault has its documented outcome (hil/fault_matrix.py)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil import config, fault_matrix as fm
from hil.faults import Fault, parse

ROOT = Path(__file__).resolve().parent.parent
BASE = config.load(ROOT / "bench_configs" / "virtual_rig.toml")


@pytest.mark.parametrize("fault,expected,who", fm.ROWS, ids=[f"{f.kind}-{f.direction}" for f, _, _ in fm.ROWS])
def test_each_fault_has_its_documented_outcome(fault, expected, who):
    row = fm.run_lockstep_fault(BASE, fault, expected, who)
    assert row.passed, row
    assert row.peak_wire_temp_K < BASE.thermal.temp_limit_K + 1.0
    assert row.frames_recorded == row.frames_counted
    if who in ("controller", "rig", "both"):
        assert row.detected and row.heaters_off_after_s is not None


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
    import random
    port = random.randint(20000, 60000)     # a bus of its own: other runs may be on the default
    cfg = tmp_path / "bench.toml"
    cfg.write_text((ROOT / "bench_configs" / "virtual_rig.toml").read_text()
                   .replace("port = 43113", f"port = {port}"))
    out = tmp_path / "faults.json"
    r = subprocess.run([sys.executable, "-m", "hil.cli", "faults", str(cfg), "--json", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.exists(), r.stderr[-2000:]
    rows = json.loads(out.read_text())["rows"]
    assert r.returncode == (0 if all(x["passed"] for x in rows) else 1)
    assert len(rows) == len(fm.ROWS) + len(fm.PROCESS_ROWS)
    for x in rows:
        assert {"fault", "expected", "observed", "passed"} <= set(x)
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
        assert fm._settled(cfg, timeout_s=5.0, settle_s=0.2) is settled
    finally:
        stop.set()
        t.join(5)
