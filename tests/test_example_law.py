"""The example law of examples/example_law, installed as a user's package would be, runs by
name offline, in lock-step and in real time: the seam works without touching sma-hil."""
import json
import subprocess
import sys
import uuid
from pathlib import Path

import can

from drivers.protocol import load_protocol
from hil.bench import config
from hil.bench import assembly
from hil.runtime.lockstep import run_lockstep
from tests.helpers.stalls import rerun_on_stall

BENCH = Path(__file__).resolve().parent.parent / "examples" / "example_law" / "example_pd.toml"
CFG = config.load(BENCH)


def test_offline():
    m = assembly.simulate(CFG).metrics
    assert m["supervisor_first_fault"] == 0
    assert m["rise_time_s"] is not None and m["steady_state_error_deg"] < 1.5


def test_lockstep_and_its_telemetry():
    ch = uuid.uuid4().hex
    rb, cb = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    try:
        rig = assembly.rig_node(CFG, load_protocol(), assembly.send_port(rb))
        ctl = assembly.controller_node(CFG, load_protocol(), assembly.send_port(cb))
        run_lockstep(rig, ctl, rb, cb, 0.3)
    finally:
        rb.shutdown()
        cb.shutdown()
    s = ctl.series_dict()
    assert ctl.stats()["law"] == "example_pd" and ctl.first_fault == 0
    assert {"error_rad", "demand"} <= set(s)          # the law's own TELEMETRY columns
    assert abs(s["error_rad"][-1]) < 0.03


def test_real_time(tmp_path):
    r = rerun_on_stall(lambda: subprocess.run(
        [sys.executable, "-m", "hil", "run", str(BENCH), "--duration", "0.5", "--json",
         str(tmp_path / "x.json")], capture_output=True, text=True, timeout=120),
        tmp_path / "x.json", "the example law in real time")
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads((tmp_path / "x.json").read_text())
    assert m["controller"]["law"] == "example_pd" and m["verdict"]["held"]
